"""End-to-end corrective training: model -> trained, folded network + arrays + metadata."""

from __future__ import annotations

import datetime as _dt
import time
from dataclasses import dataclass

import numpy as np

from atlas_addon.core import model_format as fmt
from atlas_addon.core.model import Model

from .reference import ReferenceDeformer, ReferenceSettings
from .training import (
    CM,
    CorrectiveProblem,
    FoldedNetwork,
    PoseSampler,
    Trainer,
    TrainSettings,
    build_problem,
    data_hash,
    generate_dataset,
)

__all__ = [
    "HOLDOUT_SEED_OFFSET",
    "TrainResult",
    "holdout_poses",
    "model_hash",
    "strip_correctives",
    "train_correctives",
    "with_correctives",
]

HOLDOUT_SEED_OFFSET = 1000


@dataclass
class TrainResult:
    problem: CorrectiveProblem
    deformer: ReferenceDeformer
    trainer: Trainer
    folded: FoldedNetwork  # float64 training-side network
    stored: FoldedNetwork  # the same after quantisation (what the file holds)
    train_poses: np.ndarray
    holdout_poses: np.ndarray
    info: dict


def strip_correctives(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    block = {k.name for k in fmt.KEYS if k.block == "correctives"}
    return {k: v for k, v in arrays.items() if k not in block and k != "metadata"}


def model_hash(model: Model) -> str:
    keys = [
        "template",
        "faces",
        "joint_parents",
        "joint_offsets",
        "joint_prerotations",
        "skin_indices",
        "skin_weights",
        "pose_limit_min",
        "pose_limit_max",
    ]
    return data_hash(*[np.asarray(model.arrays[k]) for k in keys if k in model.arrays])


def holdout_poses(problem: CorrectiveProblem, settings: TrainSettings) -> np.ndarray:
    return PoseSampler(problem, settings).sample(
        np.random.default_rng(settings.seed + HOLDOUT_SEED_OFFSET), settings.num_holdout
    )


def train_correctives(
    model: Model, settings: TrainSettings | None = None, reference: ReferenceSettings | None = None, log=print
) -> TrainResult:
    settings = settings or TrainSettings()
    reference = reference or ReferenceSettings()
    t0 = time.time()
    base = Model.from_arrays(strip_correctives(model.arrays), model.metadata)
    deformer = ReferenceDeformer(base, reference)
    problem = build_problem(base, deformer, settings)
    log(
        f"[correctives] {len(problem.joints)} corrective joints, {problem.feature_joints.size} feature joints, "
        f"support {sum(r.vertices.size for r in problem.regions)} (union "
        f"{np.unique(np.concatenate([r.vertices for r in problem.regions])).size}) vertices, {time.time() - t0:.1f}s"
    )
    sampler = PoseSampler(problem, settings)
    train_poses = sampler.sample(np.random.default_rng(settings.seed), settings.num_train)
    hold = holdout_poses(problem, settings)
    trainer = Trainer(problem, settings)
    t1 = time.time()
    targets = generate_dataset(
        deformer, train_poses, trainer.support, progress=lambda i, n: log(f"[correctives] reference poses {i}/{n}")
    )
    log(
        f"[correctives] training targets {targets.shape} in {time.time() - t1:.1f}s "
        f"(max |δ| {np.abs(targets).max() / CM * 1000:.1f} mm)"
    )
    params, tinfo = trainer.train(train_poses, targets, log=lambda s: log("[correctives] " + s))
    folded, fstats = FoldedNetwork.fold(
        problem, trainer, params, np.concatenate([train_poses, hold]), settings.prune_offset
    )
    stored = folded.quantised(settings.weights_dtype)
    # quantisation error on the held-out poses
    qerr = 0.0
    for pose in hold[: min(50, hold.shape[0])]:
        qerr = max(qerr, float(np.abs(folded.evaluate(pose) - stored.evaluate(pose)).max()))
    info = {
        "generator": "tools/train_correctives.py",
        "date": _dt.date.today().isoformat(),
        "reference": reference.to_dict(),
        "training": settings.to_dict(),
        "model_hash": model_hash(base),
        "data_hash": data_hash(train_poses, targets),
        "num_groups": len(folded.groups),
        "num_hidden": int(sum(g.W.shape[0] for g in folded.groups)),
        "num_group_vertices": int(sum(g.vertices.size for g in folded.groups)),
        "fold": fstats,
        "quantisation_max_error_m": qerr,
        "train_seconds": tinfo["seconds"],
        "total_seconds": round(time.time() - t0, 1),
        "loss_history": tinfo["history"],
        "holdout_seed": settings.seed + HOLDOUT_SEED_OFFSET,
        "excluded_joints": [base.joint_names[j] for j in problem.excluded],
    }
    log(
        f"[correctives] folded: {info['num_groups']} groups, {info['num_hidden']} hidden units, "
        f"{info['num_group_vertices']} group vertices; {settings.weights_dtype} quantisation max error "
        f"{qerr * 1000:.4f} mm; total {info['total_seconds']:.0f}s"
    )
    return TrainResult(problem, deformer, trainer, folded, stored, train_poses, hold, info)


def with_correctives(model: Model, result: TrainResult, metrics: dict | None = None) -> tuple[dict, dict]:
    """(arrays, metadata) of ``model`` with its corrective block replaced by the trained one."""
    arrays = strip_correctives(model.arrays)
    arrays.update(result.folded.to_arrays(result.info["training"]["weights_dtype"]))
    meta = dict(model.metadata)
    info = dict(result.info)
    if metrics is not None:
        info["metrics"] = metrics
    meta["correctives"] = info
    return arrays, meta
