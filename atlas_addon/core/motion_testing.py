"""Synthetic motion sources for tests and benchmarks (numpy only): a small BVH writer and a
T-posed "foreign" skeleton whose limbs follow a known ATLAS motion.

The add-on never writes BVH for users (Blender's exporter does); these exist so that the
retargeting can be checked against ground truth: the source here has its own names, axes, units,
rest pose (a T-pose) and arbitrary twists about the limbs, yet its limb directions are those of a
known ATLAS pose sequence, which the retargeted character must reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .params import Params
from .posing import pose_preset
from .rotation import axis_angle_to_matrix, matrix_to_euler_xyz

__all__ = ["CMU_TEST_NAMES", "SyntheticSource", "tposed_source", "write_bvh"]

# ATLAS joint of the test model / default body -> CMU-style name
CMU_TEST_NAMES = {
    "pelvis": "Hips",
    "spine": "LowerBack",
    "chest": "Spine1",
    "neck": "Neck",
    "head": "Head",
    "shoulder_l": "LeftArm",
    "elbow_l": "LeftForeArm",
    "wrist_l": "LeftHand",
    "shoulder_r": "RightArm",
    "elbow_r": "RightForeArm",
    "wrist_r": "RightHand",
    "hip_l": "LeftUpLeg",
    "knee_l": "LeftLeg",
    "ankle_l": "LeftFoot",
    "hip_r": "RightUpLeg",
    "knee_r": "RightLeg",
    "ankle_r": "RightFoot",
}


def write_bvh(
    path,
    names: list[str],
    parents: np.ndarray,
    offsets: np.ndarray,
    local_rotations: np.ndarray,
    root_positions: np.ndarray,
    frame_time: float = 1 / 30,
    end_sites: list | None = None,
    all_positions: np.ndarray | None = None,
) -> str:
    """Write a BVH with ``Zrotation Yrotation Xrotation`` channels (R = Rz·Ry·Rx) and positions on
    the roots (on every joint when ``all_positions`` (F, J, 3) local positions are given, as Mixamo
    files have). ``local_rotations`` (F, J, 3, 3) are relative to the parent (BVH joints have no
    rest rotation). Parents must precede children. Returns the text."""
    names = list(names)
    parents = np.asarray(parents)
    F = local_rotations.shape[0]
    children = {i: [c for c in range(len(names)) if parents[c] == i] for i in range(len(names))}
    lines = ["HIERARCHY"]
    order: list[int] = []

    def rec(j: int, depth: int) -> None:
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {offsets[j][0]:.6f} {offsets[j][1]:.6f} {offsets[j][2]:.6f}")
        if parents[j] < 0 or all_positions is not None:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Yrotation Xrotation")
        order.append(j)
        for c in children[j]:
            rec(c, depth + 1)
        if not children[j]:
            e = end_sites[j] if end_sites is not None and end_sites[j] is not None else np.array([0.0, 0.05, 0.0])
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}"])
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    for r in [i for i in range(len(names)) if parents[i] < 0]:
        rec(r, 0)
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {frame_time:.6f}"]
    eul = np.degrees(matrix_to_euler_xyz(local_rotations))
    for f in range(F):
        vals: list[float] = []
        for j in order:
            if parents[j] < 0:
                vals += list(root_positions[f])
            elif all_positions is not None:
                vals += list(all_positions[f, j])
            vals += [eul[f, j, 2], eul[f, j, 1], eul[f, j, 0]]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    text = "\n".join(lines) + "\n"
    Path(path).write_text(text)
    return text


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


@dataclass
class SyntheticSource:
    reference: np.ndarray  # (F, J, 3) ATLAS joint positions of the motion (armature space, m)
    poses: np.ndarray  # (F, J, 3) the ATLAS poses
    joints: list[int]  # ATLAS joint of each source joint
    parents: np.ndarray  # source parents
    children: dict[int, list[int]]  # source children
    rest: np.ndarray  # (Js, 3) source rest positions (T-pose), ATLAS axes, m
    deltas: np.ndarray  # (F, Js, 3, 3) source world rotation deltas, ATLAS axes
    root: np.ndarray  # (F, 3) source root positions, ATLAS axes, m

    def limb_pairs(self) -> list[tuple[int, int]]:
        """(ATLAS joint, ATLAS joint of its source child) for every source joint with exactly one
        child: the limbs whose direction a retargeting must reproduce (a joint with several
        children, like a pelvis, is aimed at one of them only)."""
        return [(self.joints[i], self.joints[c[0]]) for i, c in self.children.items() if len(c) == 1]


def tposed_source(
    model,
    path=None,
    names: dict[str, str] = CMU_TEST_NAMES,
    frames: int = 6,
    scale: float = 100.0,
    axes: np.ndarray | None = None,
    seed: int = 0,
    root_shift: np.ndarray | None = None,
    twist: float = 0.0,
    pose_scale: float = 0.35,
    frame_time: float = 1 / 30,
    params: Params | None = None,
    positions_on_all: bool = False,
    poses: np.ndarray | None = None,
) -> SyntheticSource:
    """A T-posed source skeleton (the model's T-pose joint positions for ``params``, renamed by
    ``names``, in file axes ``axes`` (file -> ATLAS, default Y up), ``scale`` units per metre) whose
    limbs follow an ATLAS motion (``poses`` (F, J, 3), default random), with a growing twist about
    every limb; written to ``path``
    as BVH when given (``positions_on_all``: position channels on every joint, as Mixamo writes)."""
    M = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) if axes is None else np.asarray(axes)
    if poses is None:
        rng = np.random.default_rng(seed)
        poses = rng.normal(0, pose_scale, (frames, model.num_joints, 3))
        poses[:, 0] = 0.0
    else:
        poses = np.asarray(poses, dtype=np.float64)
        frames = poses.shape[0]
    base = (params or Params()).resolved(model)

    def posed(pose):
        p = base.copy()
        p.pose = pose
        return model.skeleton(p).translations

    ref = np.stack([posed(poses[f]) for f in range(frames)])
    if root_shift is not None:
        ref = ref + np.asarray(root_shift)[:, None, :]
    tj = [model.joint_index(n) for n in names]
    tpose = posed(pose_preset(model, base, "T_POSE"))[tj]
    par = np.full(len(tj), -1, dtype=np.int64)
    for i, j in enumerate(tj):  # nearest named ancestor (the source skips unnamed ATLAS joints)
        a = int(model.joint_parents[j])
        while a >= 0 and a not in tj:
            a = int(model.joint_parents[a])
        par[i] = tj.index(a) if a >= 0 else -1
    if any(par[i] >= i for i in range(len(tj)) if par[i] >= 0):
        raise ValueError("names must list parents before children (in the model's joint order)")
    kids = {i: [c for c in range(len(tj)) if par[c] == i] for i in range(len(tj))}
    D = np.zeros((frames, len(tj), 3, 3))
    for f in range(frames):
        for i, j in enumerate(tj):
            if kids[i]:
                c = kids[i][0]
                d0, d1 = tpose[c] - tpose[i], ref[f, tj[c]] - ref[f, j]
                D[f, i] = axis_angle_to_matrix(d1, np.asarray(twist * (f + 1))) @ _swing(d0, d1)
            else:
                D[f, i] = D[f, par[i]]
    root = ref[:, tj[0]].copy()
    src = SyntheticSource(ref, poses, tj, par, kids, tpose, D, root)
    if path is not None:
        to_file = M.T
        fpos = tpose @ to_file.T * scale
        offs = np.array([fpos[i] - (fpos[par[i]] if par[i] >= 0 else 0) for i in range(len(tj))])
        Df = np.einsum("ij,fnjk,kl->fnil", to_file, D, to_file.T)
        local = np.array(Df)
        for i in range(len(tj)):
            if par[i] >= 0:
                local[:, i] = np.swapaxes(Df[:, par[i]], -1, -2) @ Df[:, i]
        ends: list = [None] * len(tj)
        for i, j in enumerate(tj):  # anatomical End Sites where the model has one (head top), else short stubs
            if not kids[i]:
                sites = [s for s, p in enumerate(model.end_site_parents) if p == j]
                e = model.rest.rotations[j] @ model.end_site_offsets[sites[0]] if sites else np.array([0, 0, 0.02])
                ends[i] = e @ to_file.T * scale
        allpos = np.broadcast_to(offs, (frames, *offs.shape)) if positions_on_all else None
        write_bvh(path, list(names.values()), par, offs, local, root @ to_file.T * scale, frame_time, ends, allpos)
    return src
