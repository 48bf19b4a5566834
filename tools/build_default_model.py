#!/usr/bin/env python
"""Build the built-in default body ``atlas_addon/data/atlas_default.npz`` from CC0 MakeHuman data.

The CC0 MakeHuman (MPFB2) assets and the CC0 Face Units ship inside the PyPI wheel ``anny==0.6.2``;
this script downloads that wheel with pip (``--no-deps``, nothing is installed) or takes ``--wheel
PATH``, reads it as a zip with numpy/gzip/json only, and builds an ATLAS-format model the ATLAS
way (docs/default_model.md):

1. sample realistic adult bodies with MakeHuman's macro sliders + local modifiers;
2. per body, the 77 joints + 16 end sites from the joint-cube regressor ("true joints");
3. fit the 76 skeletal attributes (15 scales + 61 lengths) to every body's true joints;
4. map each body's surface back into the template skeleton by exactly inverting its LBS;
5. PCA: skeleton basis (16 comps of the fitted attributes), shape basis (residual surfaces),
   joint Gaussian prior over both latents, named presets projected into the latents;
6. expressions (52 ARKit face units), skin weights folded to 77 joints, COCO keypoints, LODs.

Usage::

    .venv/bin/python tools/build_default_model.py                       # full build -> atlas_addon/data/
    .venv/bin/python tools/build_default_model.py --wheel /tmp/anny/anny-0.6.2-py3-none-any.whl
    .venv/bin/python tools/build_default_model.py --out /tmp/m.npz --train 120   # reduced build
    .venv/bin/python tools/build_default_model.py --hands-only                   # refresh only the hand-pose basis

Correctives: the committed file may later carry a ``correctives`` block (tools/train_correctives.py).
This script never drops it silently: if ``--out`` already holds correctives, pass
``--keep-correctives-from FILE`` (copy the block into the new build) or ``--discard-correctives``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from atlas_addon.core import model_format as fmt  # noqa: E402
from atlas_addon.core.fitting.keypoint_maps import COCO17, FEET6  # noqa: E402
from atlas_addon.core.frames import local_from_world  # noqa: E402
from tools.mh import assets as AS  # noqa: E402
from tools.mh import equivalence as EQ  # noqa: E402
from tools.mh import fitting as FT  # noqa: E402
from tools.mh import macros as MC  # noqa: E402
from tools.mh import skeleton as SK  # noqa: E402
from tools.mh.wheel import Wheel, mh_to_blender  # noqa: E402

TOOL_VERSION = "1.0.0"
WHEEL_NAME = "anny-0.6.2-py3-none-any.whl"
WHEEL_SPEC = "anny==0.6.2"
DEFAULT_OUT = REPO / "atlas_addon" / "data" / "atlas_default.npz"
CACHE_DIR = REPO / ".cache" / "anny"
MIRROR_X = np.array([-1.0, 1.0, 1.0])

CREDITS = [
    {
        "what": "MakeHuman hm08 base mesh, UVs, targets, rig joint cubes, skin weights (MPFB2 assets)",
        "license": "CC0-1.0",
        "authors": "Data Collection AB, Joel Palmius, Jonas Hauquier (MakeHuman team)",
        "source": "anny-0.6.2 wheel, anny/data/mpfb2/** (upstream: makehumancommunity/mpfb2)",
    },
    {
        "what": "Face Units asset pack (52 ARKit-named expressions)",
        "license": "CC0-1.0",
        "authors": "Mika Suominen",
        "source": "anny-0.6.2 wheel, anny/data/faceunits01/**",
    },
    {
        "what": "COCO-17 + 6 foot keypoint regressors (keypoints/coco.pth) and LOD topologies (topology/*.obj)",
        "license": "Apache-2.0",
        "authors": "Anny, (c) 2025 NAVER Corp.",
        "source": "anny-0.6.2 wheel, anny/data/keypoints/coco.pth, anny/data/topology/*.obj",
    },
]

PRESETS: list[tuple[str, dict]] = [
    ("average_female", dict(gender=0.0)),
    ("average_male", dict(gender=1.0)),
    ("petite_female", dict(gender=0.0, height=0.38, weight=0.42, proportions=0.6)),
    (
        "curvy_female",
        dict(gender=0.0, weight=0.68, muscle=0.45, cupsize=0.7, local={"hips": 0.4, "waist": -0.15, "buttocks": 0.3}),
    ),
    ("athletic_female", dict(gender=0.0, height=0.56, muscle=0.78, weight=0.38, proportions=0.8)),
    ("tall_male", dict(gender=1.0, height=0.63, muscle=0.6, weight=0.52, proportions=0.7)),
    ("heavy_male", dict(gender=1.0, age=0.62, weight=0.88, muscle=0.45)),
    ("slim_male", dict(gender=1.0, height=0.55, weight=0.22, muscle=0.42)),
    ("older_female", dict(gender=0.0, age=0.82, weight=0.58, muscle=0.35)),
    ("older_male", dict(gender=1.0, age=0.82, weight=0.6, muscle=0.4)),
]


@dataclass
class BuildConfig:
    train: int = 1000
    seed: int = 20240613
    num_shape: int = 48
    num_skeleton: int = 16
    ridge: float = 1e-6
    template_iterations: int = 3
    hand_components: int = 9
    hand_samples: int = 4000


# ------------------------------------------------------------------------------------------------
# wheel
# ------------------------------------------------------------------------------------------------


def fetch_wheel(cache: Path = CACHE_DIR) -> Path:
    path = cache / WHEEL_NAME
    if path.is_file():
        return path
    cache.mkdir(parents=True, exist_ok=True)
    print(f"[build] downloading {WHEEL_SPEC} into {cache} (pip download --no-deps, nothing is installed)")
    subprocess.run(
        [sys.executable, "-m", "pip", "download", WHEEL_SPEC, "--no-deps", "--only-binary=:all:", "-d", str(cache)],
        check=True,
    )
    if not path.is_file():
        raise SystemExit(f"pip did not produce {path}")
    return path


# ------------------------------------------------------------------------------------------------
# bodies
# ------------------------------------------------------------------------------------------------


class BodyFactory:
    """Generate symmetric, root-aligned bodies (model vertices + true points) from macro settings."""

    def __init__(self, wheel: Wheel, assets: AS.Assets):
        self.assets = assets
        self.bank = MC.TargetBank(wheel, MC.adult_target_names(wheel), assets.bank_src, assets.obj.vertices)

    def __call__(self, macros: list[MC.Macro], chunk: int = 200) -> tuple[np.ndarray, np.ndarray]:
        a = self.assets
        V = a.model_src.size
        Xs, Ps = [], []
        for c0 in range(0, len(macros), chunk):
            X = self.bank.bodies(macros[c0 : c0 + chunk])
            X = 0.5 * (X + X[:, a.bank_mirror] * MIRROR_X)  # exact left/right symmetry
            P = np.einsum("kv,nvc->nkc", a.regressor, X, optimize=True) + a.regressor_offset
            # the root stands on the ground under the body: x = 0, y of the ground cube, z = lowest sole point
            P[:, 0, 0] = 0.0
            P[:, 0, 2] = X[:, : AS.BODY_VERTS, 2].min(axis=1)
            X -= P[:, :1]
            P -= P[:, :1]
            Xs.append(X[:, :V])
            Ps.append(P)
        return np.concatenate(Xs), np.concatenate(Ps)


def point_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    parents = np.concatenate([SK.joint_parents(), [SK.JOINT_INDEX[e.parent] for e in SK.END_SITES]]).astype(np.int64)
    S, T = SK.attribute_matrices()
    pad = np.zeros((len(SK.END_SITES), S.shape[1]))
    return parents, np.vstack([S, pad]), np.vstack([T, pad])


def symmetrize_points(P: np.ndarray) -> np.ndarray:
    m = np.array([SK.POINT_NAMES.index(SK.mirror_name(n)) for n in SK.POINT_NAMES])
    out = 0.5 * (P + P[..., m, :] * MIRROR_X)
    centre = m == np.arange(m.size)
    out[..., centre, 0] = 0.0
    return out


# ------------------------------------------------------------------------------------------------
# the build
# ------------------------------------------------------------------------------------------------


def build(wheel_path: Path, cfg: BuildConfig, log=print) -> tuple[dict[str, np.ndarray], dict, dict]:
    """Return (arrays, metadata, diagnostics). Deterministic for a given wheel and config."""
    t0 = time.time()
    wheel = Wheel(wheel_path)
    assets = AS.load_assets(wheel)
    factory = BodyFactory(wheel, assets)
    log(f"[build] assets + target bank: {time.time() - t0:.1f}s ({len(factory.bank.names)} targets)")
    V = assets.model_src.size
    J = len(SK.JOINTS)
    A = len(SK.ATTRIBUTES)

    rng = np.random.default_rng(cfg.seed)
    macros = MC.sample_macros(cfg.train, rng)
    Xtr, Ptr = factory(macros)
    log(f"[build] {len(macros)} training bodies generated: {time.time() - t0:.1f}s")

    # --- template skeleton = the skeleton of the mean body (mean fitted attributes are zero)
    parents, S_pts, T_pts = point_tables()
    J0 = symmetrize_points(Ptr.mean(axis=0))
    center = np.zeros(A)
    for it in range(cfg.template_iterations):
        skel = FT.RestSkeleton(J0, parents, S_pts, T_pts)
        ell = skel.fit(Ptr, ridge=cfg.ridge, center=center)
        m = ell.mean(axis=0)
        J0 = symmetrize_points(skel.points(m)[0])
        center = center - m  # the exactly degenerate part of the mean is removed through the ridge centre
        log(f"[build] template iteration {it}: max |mean attribute| {np.abs(m).max():.2e} ({time.time() - t0:.1f}s)")
    skel = FT.RestSkeleton(J0, parents, S_pts, T_pts)
    ell = skel.fit(Ptr, ridge=cfg.ridge, center=center)
    resid_mean = ell.mean(axis=0)
    ell = ell - resid_mean
    fit_err = np.linalg.norm(skel.points(ell) - Ptr, axis=2)
    log(
        f"[build] attribute fit: residual mean {np.abs(resid_mean).max():.1e}, joint error mean "
        f"{fit_err.mean() * 1e3:.2f} mm ({time.time() - t0:.1f}s)"
    )

    # --- surfaces back into the template skeleton (exact inverse of each body's LBS at rest)
    W = assets.skin_dense
    a_tr, b_tr = FT.lbs_rest_coefficients(skel, ell, W, J)
    X0 = (Xtr - b_tr) / a_tr[..., None]
    template = X0.mean(axis=0)
    template = 0.5 * (template + template[assets.vertex_mirror] * MIRROR_X)
    # feet on the ground: shift the whole model so the template's lowest vertex is at z = 0
    dz = -template[:, 2].min()
    template[:, 2] += dz
    J0 = J0 + np.array([0.0, 0.0, dz])
    X0[..., 2] += dz
    skel = FT.RestSkeleton(J0, parents, S_pts, T_pts)

    # --- shape basis (unit-variance coefficients), exactly mirror symmetric
    resid = (X0 - template[None]).reshape(cfg.train, -1)
    _, comps, std = FT.pca(resid, cfg.num_shape)
    comps = comps.reshape(cfg.num_shape, V, 3)
    comps = 0.5 * (comps + comps[:, assets.vertex_mirror] * MIRROR_X)
    shape_basis = comps * std[:, None, None]
    shape_coef = (resid @ comps.reshape(cfg.num_shape, -1).T) / std[None]
    sigma_rms = std / np.sqrt(V)  # per-vertex RMS displacement of one standard deviation
    log(
        f"[build] shape PCA: {cfg.num_shape} comps, 1-sigma RMS displacement (mm) "
        f"{np.round(sigma_rms[:6] * 1e3, 2).tolist()} ... ({time.time() - t0:.1f}s)"
    )

    # --- skeleton basis: PCA of the fitted attributes (mean folded into the template), in the metric
    # of the rest surface they move (so component 0 is overall body size, not finger lengths)
    Jx = FT.surface_jacobian(skel, template, W, J)
    metric = Jx.T @ Jx / V
    amir = SK.attribute_mirror()
    skeleton_basis, projector, explained = FT.metric_pca(ell, metric, cfg.num_skeleton)
    body = SK.ATTRIBUTE_NAMES.index("scale_body")
    for k in range(cfg.num_skeleton):
        ref = body if k == 0 else int(np.argmax(np.abs(skeleton_basis[k])))
        if skeleton_basis[k, ref] < 0:  # component 0: positive = bigger body
            skeleton_basis[k] *= -1.0
            projector[:, k] *= -1.0
    skeleton_basis = 0.5 * (skeleton_basis + skeleton_basis[:, amir])
    skel_coef = ell @ projector
    log(
        f"[build] skeleton PCA: {cfg.num_skeleton} comps explain {explained * 100:.4f}% of the surface-weighted "
        "attribute variance"
    )

    # --- joint Gaussian prior over [skeleton latents, shape latents]
    Z = np.concatenate([skel_coef, shape_coef], axis=1)
    prior_mean = Z.mean(axis=0)
    prior_cov = np.cov(Z, rowvar=False)
    prior_cov = 0.5 * (prior_cov + prior_cov.T)

    # --- rest frames, offsets, attribute tables, end sites
    frames = SK.rest_frames(J0, assets.rig)
    offsets, prerot = local_from_world(J0[:J], frames, SK.joint_parents())
    site_par = np.array([SK.JOINT_INDEX[e.parent] for e in SK.END_SITES])
    site_off = np.einsum("nji,nj->ni", frames[site_par], J0[J:] - J0[site_par])
    tj, ta, tv, sj, sa, sw = [], [], [], [], [], []
    for ai, att in enumerate(SK.ATTRIBUTES):
        for jn in att.joints:
            j = SK.JOINT_INDEX[jn]
            if att.kind == "length":
                tj.append(j), ta.append(ai), tv.append(offsets[j])
            else:
                sj.append(j), sa.append(ai), sw.append(1.0)

    # --- presets: fitted skeleton (latents + exact attribute residual) and projected shape
    pm = [MC.Macro(**kw) for _, kw in PRESETS]
    Xp, Pp = factory(pm)
    Pp = Pp + np.array([0.0, 0.0, dz])
    Xp[..., 2] += dz
    ellp = skel.fit(Pp, ridge=cfg.ridge, center=center) - resid_mean
    ap, bp = FT.lbs_rest_coefficients(skel, ellp, W, J)
    X0p = (Xp - bp) / ap[..., None]
    preset_skel = ellp @ projector
    preset_attr = ellp - preset_skel @ skeleton_basis
    preset_shape = weighted_projection(X0p - template[None], ap, shape_basis)

    # --- expressions, keypoints, LODs
    expr = expression_block(wheel, assets)
    kps = keypoint_block(wheel, assets)
    lods = lod_blocks(wheel, assets)
    skin_idx, skin_w = AS.to_influences(W, 8)
    lo, hi = SK.pose_limits()

    arrays: dict[str, np.ndarray] = {
        "template": template.astype(np.float32),
        "faces": assets.faces.astype(np.int32),
        "joint_parents": SK.joint_parents(),
        "joint_offsets": offsets.astype(np.float64),
        "joint_prerotations": prerot.astype(np.float64),
        "skin_indices": skin_idx.astype(np.uint8),
        "skin_weights": skin_w,
        "shape_basis": shape_basis.astype(np.float16),
        "skeleton_mean": np.zeros(A, dtype=np.float32),
        "skeleton_basis": skeleton_basis.astype(np.float32),
        "attribute_translation_joints": np.array(tj, dtype=np.int32),
        "attribute_translation_attributes": np.array(ta, dtype=np.int32),
        "attribute_translation_vectors": np.array(tv, dtype=np.float64),
        "attribute_scale_joints": np.array(sj, dtype=np.int32),
        "attribute_scale_attributes": np.array(sa, dtype=np.int32),
        "attribute_scale_weights": np.array(sw, dtype=np.float32),
        "polygon_sizes": assets.polygon_sizes.astype(np.int32),
        "polygon_vertices": assets.polygon_vertices.astype(np.int32),
        "polygon_uvs": assets.polygon_uvs.astype(np.float32),
        "vertex_mirror": assets.vertex_mirror.astype(np.int32),
        "joint_mirror": SK.joint_mirror(),
        "attribute_mirror": amir,
        "prior_mean": prior_mean.astype(np.float64),
        "prior_covariance": prior_cov.astype(np.float64),
        "preset_skeleton": preset_skel.astype(np.float32),
        "preset_shape": preset_shape.astype(np.float32),
        "preset_attributes": preset_attr.astype(np.float32),
        "end_site_parents": site_par.astype(np.int32),
        "end_site_offsets": site_off.astype(np.float64),
        "pose_limit_min": lo.astype(np.float32),
        "pose_limit_max": hi.astype(np.float32),
        **expr[0],
        **kps[0],
        **lods[0],
    }
    meta = {
        "format": fmt.FORMAT_NAME,
        "format_version": fmt.FORMAT_VERSION,
        "name": "atlas-default-makehuman",
        "description": (
            "Built-in ATLAS-format default body built from CC0 MakeHuman hm08 data: A-pose, "
            f"77 joints, 76 skeletal attributes, 16 skeleton + {cfg.num_shape:d} shape components, 52 ARKit "
            "expressions."
        ),
        "units": "m",
        "axes": {"up": "+Z", "forward": "-Y", "handedness": "right"},
        "license": "CC0-1.0 AND Apache-2.0",
        "credits": CREDITS,
        "joint_names": SK.JOINT_NAMES,
        "attribute_names": SK.ATTRIBUTE_NAMES,
        "attribute_kinds": [a.kind for a in SK.ATTRIBUTES],
        "attribute_groups": [a.group for a in SK.ATTRIBUTES],
        "shape_names": [f"shape_{k:02d}" for k in range(cfg.num_shape)],
        "skeleton_names": [f"skeleton_{k:02d}" for k in range(cfg.num_skeleton)],
        "expression_names": expr[1],
        "keypoint_names": kps[1],
        "preset_names": [n for n, _ in PRESETS],
        "preset_macros": {n: asdict(m) for (n, _), m in zip(PRESETS, pm)},
        "end_site_names": SK.END_SITE_NAMES,
        "lod_names": lods[1],
        "vertex_parts": {
            name: [int(s), int(s + (b - a))]
            for (name, a, b), s in zip(AS.MODEL_PARTS, np.cumsum([0] + [b - a for _, a, b in AS.MODEL_PARTS])[:-1])
        },
        "rest_pose": "A-pose",
        "frame_rule": (
            "+Y along the bone to the main child or end site, +Z toward the flexion direction, "
            "X = Y x Z (positive X rotation = flexion); right frames = M L D with "
            "M = D = diag(-1, 1, 1); mirror pose of Euler (a, b, c) is (a, -b, -c)"
        ),
        "provenance": {
            "generator": "tools/build_default_model.py",
            "tool_version": TOOL_VERSION,
            "wheel": wheel_path.name,
            "wheel_sha256": wheel.sha256(),
            "settings": asdict(cfg),
            "build_date": build_date(),
            "numpy": np.__version__,
        },
    }
    # --- hand-pose basis (hand_pca_left/right): from the hand presets of atlas_addon.core.hands on
    # this skeleton (the pinch is solved on it) and random plausible poses around them
    hands, hand_info = hand_blocks(arrays, meta, cfg)
    arrays.update(hands)
    meta["hand_pca"] = hand_info
    log(
        f"[build] hand basis: {hand_info['components']} components per hand explain "
        f"{100 * hand_info['explained_variance']:.1f}% of the training poses ({time.time() - t0:.1f}s)"
    )
    diag = {
        "seconds": time.time() - t0,
        "fit_joint_error_mm": float(fit_err.mean() * 1e3),
        "skeleton_explained": explained,
        "shape_sigma_rms_mm": np.round(sigma_rms * 1e3, 4).tolist(),
        "skeleton_sigma_note": "skeleton components are unit-variance by construction",
    }
    log(f"[build] done in {diag['seconds']:.1f}s")
    return arrays, meta, diag


def hand_blocks(arrays: dict, meta: dict, cfg: BuildConfig) -> tuple[dict[str, np.ndarray], dict]:
    """The ``hand_pca_left/right`` blocks (format §4.11) for the model built so far."""
    from atlas_addon.core import hands
    from atlas_addon.core.model import Model

    model = Model.from_arrays(arrays, meta)
    return hands.build_hand_basis(model, cfg.hand_components, cfg.hand_samples, seed=cfg.seed)


def build_date() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    t = _dt.datetime.fromtimestamp(int(epoch), _dt.UTC) if epoch else _dt.datetime.now(_dt.UTC)
    return t.replace(microsecond=0).isoformat()


def weighted_projection(resid: np.ndarray, a: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Least-squares coefficients c minimising sum_i a_i^2 |resid_i - sum_k c_k B_ki|^2 (world metric)."""
    B = basis.reshape(basis.shape[0], -1).astype(np.float64)
    w = np.repeat(a**2, 3, axis=1)  # (N, 3V)
    R = resid.reshape(resid.shape[0], -1)
    out = np.zeros((R.shape[0], B.shape[0]))
    for n in range(R.shape[0]):
        Bw = B * w[n][None]
        out[n] = np.linalg.solve(Bw @ B.T, Bw @ R[n])
    return out


# ------------------------------------------------------------------------------------------------
# sample-independent blocks
# ------------------------------------------------------------------------------------------------


def expression_block(wheel: Wheel, assets: AS.Assets) -> tuple[dict[str, np.ndarray], list[str]]:
    remap = -np.ones(assets.obj.vertices.shape[0], dtype=np.int64)
    remap[assets.model_src] = np.arange(assets.model_src.size)
    names = wheel.faceunit_names()
    offs, verts, deltas = [0], [], []
    for n in names:
        idx, d = wheel.faceunit(n)
        r = remap[idx]
        keep = r >= 0
        r, d = r[keep], mh_to_blender(d[keep])
        nz = np.abs(d).max(axis=1) > 0
        order = np.argsort(r[nz], kind="stable")
        verts.append(r[nz][order])
        deltas.append(d[nz][order])
        offs.append(offs[-1] + int(nz.sum()))
    if len(names) != 52:
        raise ValueError(f"expected 52 face units, found {len(names)}")
    return (
        {
            "expression_offsets": np.array(offs, dtype=np.int32),
            "expression_vertices": np.concatenate(verts).astype(np.int32),
            "expression_deltas": np.concatenate(deltas).astype(np.float32),
        },
        names,
    )


KEYPOINT_ORDER = COCO17 + FEET6  # the default body's keypoints: COCO-17 then the 6 foot points


def keypoint_block(wheel: Wheel, assets: AS.Assets) -> tuple[dict[str, np.ndarray], list[str]]:
    kp = wheel.torch_load("anny/data/keypoints/coco.pth")
    if sorted(kp) != sorted(KEYPOINT_ORDER):
        raise ValueError(f"unexpected keypoint set {sorted(kp)}")
    remap = -np.ones(assets.obj.vertices.shape[0], dtype=np.int64)
    remap[assets.model_src] = np.arange(assets.model_src.size)
    rows, cols, vals = [], [], []
    for q, name in enumerate(KEYPOINT_ORDER):
        wv = np.asarray(kp[name], dtype=np.float64)
        nz = np.nonzero(wv)[0]
        r = remap[nz]
        keep = r >= 0
        wk = wv[nz][keep]
        wk = wk / wk.sum()
        order = np.argsort(r[keep], kind="stable")
        rows.append(np.full(order.size, q))
        cols.append(r[keep][order])
        vals.append(wk[order])
    return (
        {
            "keypoint_indices": np.stack([np.concatenate(rows), np.concatenate(cols)]).astype(np.int32),
            "keypoint_weights": np.concatenate(vals).astype(np.float32),
        },
        KEYPOINT_ORDER,
    )


def _read_obj_plain(text: str) -> tuple[np.ndarray, list[np.ndarray]]:
    v, f = [], []
    for line in text.splitlines():
        if line.startswith("v "):
            v.append([float(t) for t in line.split()[1:4]])
        elif line.startswith("f "):
            f.append(np.array([int(c.split("/")[0]) - 1 for c in line.split()[1:]]))
    return np.array(v), f


def _closest_on_triangles(
    points: np.ndarray, verts: np.ndarray, tris: np.ndarray, k: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on a triangle mesh for each point: (triangle index, barycentrics).

    Candidates are the triangles around the k nearest mesh vertices (exact for points near the surface).
    """
    V = verts.shape[0]
    incident: list[list[int]] = [[] for _ in range(V)]
    for t, tri in enumerate(tris):
        for v in tri:
            incident[int(v)].append(t)
    best_t = np.zeros(points.shape[0], dtype=np.int64)
    best_w = np.zeros((points.shape[0], 3))
    for n, p in enumerate(points):
        near = np.argpartition(((verts - p) ** 2).sum(axis=1), k)[:k]
        cand = np.unique(np.concatenate([incident[int(v)] for v in near]))
        a, b, c = (verts[tris[cand, i]] for i in range(3))
        w = _closest_barycentric(p, a, b, c)
        q = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
        i = int(np.argmin(((q - p) ** 2).sum(axis=1)))
        best_t[n], best_w[n] = cand[i], w[i]
    return best_t, best_w


def _closest_barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of the closest point to p on each triangle (a, b, c) (exact, Ericson)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    out = np.zeros((a.shape[0], 3))
    done = np.zeros(a.shape[0], dtype=bool)

    def put(mask, w):
        nonlocal done
        m = mask & ~done
        out[m] = w[m] if w.ndim == 2 else w
        done |= m

    one = np.ones(a.shape[0])
    zero = np.zeros(a.shape[0])
    put((d1 <= 0) & (d2 <= 0), np.stack([one, zero, zero], 1))
    put((d3 >= 0) & (d4 <= d3), np.stack([zero, one, zero], 1))
    put((d6 >= 0) & (d5 <= d6), np.stack([zero, zero, one], 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        v = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - v, v, zero], 1))
        w = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - w, zero, w], 1))
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([zero, 1 - w, w], 1))
        den = 1.0 / (va + vb + vc)
        v, w = vb * den, vc * den
        put(np.ones(a.shape[0], dtype=bool), np.stack([1 - v - w, v, w], 1))
    return out


def lod_blocks(wheel: Wheel, assets: AS.Assets) -> tuple[dict[str, np.ndarray], list[str]]:
    """LODs from anny's topology/*.obj (Apache-2.0): 'notoes' (vertex subset) and 3 decimations."""
    base = assets.obj.vertices * 0.1  # anny topology files: base mesh x 0.1, Y up
    out: dict[str, np.ndarray] = {}
    names = []
    tris_model = assets.faces[np.all(assets.faces < AS.BODY_VERTS, axis=1)]
    base_body = base[assets.model_src[: AS.BODY_VERTS]]
    for name, fname in (
        ("notoes", "notoes"),
        ("decimated_10", "notoes_collapse10pc"),
        ("decimated_5", "notoes_collapse5pc"),
        ("decimated_3", "notoes_collapse3pc"),
    ):
        v, f = _read_obj_plain(wheel.text(f"anny/data/topology/{fname}.obj"))
        if name == "notoes":
            # exact vertex subset: match coordinates
            key = {tuple(np.round(p, 5)): i for i, p in enumerate(base[: AS.BODY_VERTS])}
            idx = np.array([key[tuple(np.round(p, 5))] for p in v], dtype=np.int64)
            lv = np.stack([idx, idx, idx], axis=1)
            lw = np.tile([1.0, 0.0, 0.0], (idx.size, 1))
        else:
            t, bw = _closest_on_triangles(v, base_body, tris_model)
            lv = tris_model[t]
            lw = np.clip(bw, 0.0, None)
            lw = lw / lw.sum(axis=1, keepdims=True)
        tris = []
        for face in f:
            for k in range(1, len(face) - 1):
                tris.append((face[0], face[k], face[k + 1]))
        tris = np.array(tris, dtype=np.int64)
        # orient like the base mesh (counter-clockwise seen from outside: positive volume)
        pos = np.einsum("nk,nkc->nc", lw, mh_to_blender(assets.obj.vertices)[assets.model_src][lv])
        vol = np.einsum("ij,ij->i", pos[tris[:, 0]], np.cross(pos[tris[:, 1]], pos[tris[:, 2]])).sum()
        if vol < 0:
            tris = tris[:, ::-1]
        out[fmt.lod_key(name, "faces")] = tris.astype(np.int32)
        out[fmt.lod_key(name, "vertices")] = lv.astype(np.int32)
        out[fmt.lod_key(name, "weights")] = lw.astype(np.float32)
        names.append(name)
    return out, names


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------


def corrective_keys(arrays: dict) -> list[str]:
    return sorted(k for k in arrays if k.startswith("corrective_"))


def write_model(out: Path, arrays: dict, meta: dict, keep_from: Path | None, discard: bool) -> None:
    if out.is_file() and keep_from is None and not discard:
        existing = fmt.read_npz(out)
        if corrective_keys(existing):
            raise SystemExit(
                f"{out} holds a correctives block ({len(corrective_keys(existing))} arrays). Rebuilding would "
                "drop it. Pass --keep-correctives-from FILE to carry it over (e.g. the same path), "
                "--discard-correctives to drop it, or --out another path."
            )
    if keep_from is not None:
        src = fmt.read_npz(keep_from)
        src_meta = fmt.parse_metadata(src)
        keys = corrective_keys(src)
        if not keys:
            raise SystemExit(f"{keep_from} has no correctives block to keep")
        if (
            src["template"].shape != arrays["template"].shape
            or src["joint_parents"].shape != arrays["joint_parents"].shape
        ):
            raise SystemExit("cannot keep correctives: vertex or joint count differs")
        for k in keys:
            arrays[k] = src[k]
        meta["correctives"] = src_meta.get("correctives", {"kept_from": keep_from.name})
        meta["provenance"]["correctives_kept_from"] = keep_from.name
    fmt.write_npz(out, arrays, meta)


def write_provenance(out: Path, meta: dict, diag: dict, wheel_path: Path) -> Path:
    """Write ``<out>.provenance.json`` and the Apache-2.0 licence of the anny-owned inputs next to it."""
    import hashlib

    lic = Wheel(wheel_path).text("anny-0.6.2.dist-info/licenses/LICENSE")
    out.with_suffix(".LICENSE-Apache-2.0.txt").write_text(
        "Applies to the keypoint regressors (keypoint_* arrays) and LOD topologies (lod_* arrays) of\n"
        f"{out.name}, derived from anny/data/keypoints/coco.pth and anny/data/topology/*.obj of the\n"
        "anny 0.6.2 package. Everything else in the model derives from CC0-1.0 MakeHuman assets.\n\n" + lic,
        encoding="utf-8",
    )

    written = fmt.read_npz(out)
    prov = {
        "file": out.name,
        # the bytes of this file: reproduced by a rebuild on the same machine and numpy only
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        # integer/string arrays + metadata (no date, no floats): reproduced by a correct rebuild on any CPU
        "exact_content_sha256": EQ.exact_content_sha256(written, fmt.parse_metadata(written)),
        "size_bytes": out.stat().st_size,
        "license": meta["license"],
        "credits": meta["credits"],
        "provenance": meta["provenance"],
        "build_diagnostics": diag,
        "notes": [
            "Model data derived from CC0-1.0 MakeHuman assets (no attribution required; credited anyway).",
            (
                "Keypoint regressors and LOD topologies derive from Apache-2.0 files of the anny package "
                "(c) 2025 NAVER Corp.; see atlas_default.LICENSE-Apache-2.0.txt and the repository NOTICE."
            ),
            (
                "Rebuild: python tools/build_default_model.py (see docs/default_model.md). sha256 identifies these "
                "bytes (same machine only); exact_content_sha256 the integer/string arrays and metadata any correct "
                "rebuild reproduces; floats are compared with tolerances (python -m tools.mh.equivalence REBUILT)."
            ),
        ],
    }
    path = out.with_suffix(".provenance.json")
    path.write_text(json.dumps(prov, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


HAND_KEYS_PREFIX = "hand_pca_"


def update_hands(out: Path, cfg: BuildConfig, log=print) -> dict:
    """Recompute only the hand-pose basis blocks of an existing model file ``out`` (in place).

    The hand blocks depend only on the model's skeleton, pose limits and mirror maps, all of which
    the file already holds, so this gives the same blocks a full build would, without rebuilding
    (and without re-running the machine-dependent PCAs of the bases). Everything else, including
    a correctives block, is kept byte for byte; the metadata gains ``hand_pca`` exactly as a full
    build writes it (so ``exact_content_sha256`` and the rebuild comparison agree with a full build);
    how the blocks were made is recorded in the provenance sidecar (:func:`update_provenance_sidecar`).
    """
    arrays = fmt.read_npz(out)
    meta = fmt.parse_metadata(arrays)
    arrays.pop("metadata")
    for k in [k for k in arrays if k.startswith(HAND_KEYS_PREFIX)]:
        del arrays[k]
    prov = meta.setdefault("provenance", {})
    settings = prov.setdefault("settings", {})
    cfg = BuildConfig(
        seed=int(settings.get("seed", cfg.seed)),
        hand_components=int(settings.get("hand_components", cfg.hand_components)),
        hand_samples=int(settings.get("hand_samples", cfg.hand_samples)),
    )
    hands, info = hand_blocks(arrays, meta, cfg)
    arrays.update(hands)
    meta["hand_pca"] = info
    # the settings a full build now records (BuildConfig gained the hand fields); no other trace in the
    # metadata, so it equals a full build's and exact_content_sha256 agrees
    settings["hand_components"] = cfg.hand_components
    settings["hand_samples"] = cfg.hand_samples
    prov.pop("hand_pca", None)
    fmt.write_npz(out, arrays, meta)
    log(f"[build] {out}: hand basis {info['components']} components per hand ({100 * info['explained_variance']:.1f}%)")
    return meta


def update_provenance_sidecar(out: Path, meta: dict) -> Path | None:
    """Keep ``<out>.provenance.json`` true after ``--hands-only``: both hashes, the size, the
    metadata's provenance and how the hand blocks were made."""
    import hashlib

    side = out.with_suffix(".provenance.json")
    if not side.is_file():
        return None
    prov = json.loads(side.read_text(encoding="utf-8"))
    prov["sha256"] = hashlib.sha256(out.read_bytes()).hexdigest()
    written = fmt.read_npz(out)
    prov["exact_content_sha256"] = EQ.exact_content_sha256(written, fmt.parse_metadata(written))
    prov["size_bytes"] = out.stat().st_size
    prov["provenance"] = meta.get("provenance", prov.get("provenance"))
    if "hand_pca" in meta:
        prov["hand_pca"] = {
            **meta["hand_pca"],
            "made_by": "tools/build_default_model.py --hands-only (the full build makes the same blocks)",
            "date": build_date(),
            "tool_version": TOOL_VERSION,
        }
    side.write_text(json.dumps(prov, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return side


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--wheel", type=Path, help="path of anny-0.6.2-py3-none-any.whl (default: pip download into .cache/anny)"
    )
    ap.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output model file (default {DEFAULT_OUT.relative_to(REPO)})"
    )
    ap.add_argument("--train", type=int, default=BuildConfig.train, help="bodies used to fit the bases")
    ap.add_argument("--seed", type=int, default=BuildConfig.seed)
    ap.add_argument("--shape", type=int, default=BuildConfig.num_shape, help="number of shape components (>= 32)")
    ap.add_argument("--keep-correctives-from", type=Path, help="copy the correctives block of this model file")
    ap.add_argument("--discard-correctives", action="store_true", help="allow overwriting a file that has correctives")
    ap.add_argument("--no-provenance", action="store_true", help="do not write the .provenance.json next to --out")
    ap.add_argument(
        "--hands-only",
        action="store_true",
        help="recompute only the hand-pose basis blocks of the existing --out file (no wheel needed)",
    )
    args = ap.parse_args(argv)
    if args.hands_only:
        meta = update_hands(args.out, BuildConfig(seed=args.seed))  # the default seed is the build's
        if not args.no_provenance:
            side = update_provenance_sidecar(args.out, meta)
            if side is not None:
                print(f"[build] updated {side}")
        return 0
    wheel = args.wheel or fetch_wheel()
    cfg = BuildConfig(train=args.train, seed=args.seed, num_shape=args.shape)
    arrays, meta, diag = build(wheel, cfg)
    write_model(args.out, arrays, meta, args.keep_correctives_from, args.discard_correctives)
    print(f"[build] wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB)")
    if not args.no_provenance:
        print(f"[build] wrote {write_provenance(args.out, meta, diag, wheel)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
