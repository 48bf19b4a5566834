"""Read exported files back with readers that are not Blender's exporters (tests, benchmarks, docs).

* USD: ``pxr.UsdSkel.BakeSkinning`` (the USD reference implementation of skinning + blend shapes)
  evaluated at each frame's time code;
* glTF: the Khronos validator (npm ``gltf-validator``, run with node) and a numpy skinning of the
  file's own accessors read with ``pygltflib`` (nodes, skin, inverse bind matrices, JOINTS_n /
  WEIGHTS_n, sparse morph targets, animation samplers);
* FBX: ``ufbx`` (skin from the clusters: ``p = Σ w · node_to_world · geometry_to_bone · p₀``, blend
  shapes from the evaluated channel weights), converted to Blender axes from the file's header.

Every reader returns a :class:`ReadBack` in Blender's world space (Z up, metres). The readers are
development dependencies (requirements.txt), not needed by the add-on; they are imported inside
the functions that use them so that importing this module never fails in a user's Blender.
"""

from __future__ import annotations

import gc
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ReadBack",
    "find_gltf_validator",
    "match_vertices",
    "max_error",
    "read_fbx",
    "read_gltf",
    "read_usd",
    "validate_gltf",
    "vertex_normals",
]

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class ReadBack:
    """What a reader sees. ``points[i]`` (N, 3) is frame ``frames[i]`` in Blender world space;
    ``vertex_map`` (N,) maps file vertices to model vertices (identity for USD and FBX, whose points
    are Blender's vertices; matched on the bind positions for glTF, which splits vertices at seams)."""

    reader: str
    frames: list[int]
    points: list[np.ndarray]
    vertex_map: np.ndarray
    joint_names: list[str]
    morph_names: list[str]
    morph_weights: list[np.ndarray] = field(default_factory=list)  # per frame (T,)
    info: dict[str, Any] = field(default_factory=dict)
    alternatives: dict[int, list[int]] = field(default_factory=dict)  # file vertex -> coincident model vertices


def max_error(readback: ReadBack, references: list[np.ndarray]) -> float:
    """Worst vertex distance (m) between the file and reference vertices (V, 3) per frame. A file
    vertex whose bind position is shared by several model vertices that nothing else tells apart
    (``alternatives``) counts with the closest of them."""
    err = 0.0
    for pts, ref in zip(readback.points, references, strict=True):
        ref = np.asarray(ref)
        d = np.linalg.norm(pts - ref[readback.vertex_map], axis=1)
        for i, cands in readback.alternatives.items():
            d[i] = min(float(np.linalg.norm(pts[i] - ref[c])) for c in cands)
        err = max(err, float(d.max()))
    return err


# ------------------------------------------------------------------------------------------ USD
def read_usd(path: str | os.PathLike, frames: list[int]) -> ReadBack:
    """Bake skinning + blend shapes with UsdSkel and read the mesh points at each frame."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(path))
    up = UsdGeom.GetStageUpAxis(stage)
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    skels = [UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    joints = [str(j).split("/")[-1] for j in skels[0].GetJointsAttr().Get()] if skels else []
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if len(meshes) != 1:
        raise ValueError(f"expected one mesh in {path}, found {len(meshes)}")
    mesh_prim = meshes[0]
    binding = UsdSkel.BindingAPI(mesh_prim)
    shapes = list(binding.GetBlendShapesAttr().Get() or [])
    anim_src = []
    bound_weights: list[np.ndarray] = []
    if skels:
        anim_src = UsdSkel.BindingAPI(skels[0].GetPrim()).GetAnimationSourceRel().GetTargets()
        if anim_src:
            anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_src[0]))
            names = list(anim.GetBlendShapesAttr().Get() or [])
            for f in frames:
                w = anim.GetBlendShapeWeightsAttr().Get(Usd.TimeCode(f))
                full = np.zeros(len(shapes))
                if w is not None:
                    lookup = dict(zip(names, np.asarray(w, dtype=np.float64)))
                    full = np.array([lookup.get(s, 0.0) for s in shapes])
                bound_weights.append(full)
    sparse = []
    for t in binding.GetBlendShapeTargetsRel().GetTargets():
        bs = UsdSkel.BlendShape(stage.GetPrimAtPath(t))
        idx = bs.GetPointIndicesAttr().Get()
        sparse.append(len(idx) if idx is not None else -1)
    default_pose = None
    if skels and anim_src:  # a static export must also show its pose at the default time
        anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_src[0]))
        default_pose = anim.GetRotationsAttr().Get(Usd.TimeCode.Default()) is not None
    UsdSkel.BakeSkinning(stage.Traverse())
    mesh = UsdGeom.Mesh(mesh_prim)
    conv = _axes_to_blender(up)
    points = []
    for f in frames:
        tc = Usd.TimeCode(f)
        pts = np.asarray(mesh.GetPointsAttr().Get(tc), dtype=np.float64)
        xf = np.asarray(UsdGeom.Xformable(mesh_prim).ComputeLocalToWorldTransform(tc), dtype=np.float64)
        world = (pts @ xf[:3, :3] + xf[3, :3]) * mpu
        points.append(world @ conv.T)
    return ReadBack(
        reader="usd-core UsdSkel.BakeSkinning",
        frames=list(frames),
        points=points,
        vertex_map=np.arange(points[0].shape[0]),
        joint_names=joints,
        morph_names=[str(s) for s in shapes],
        morph_weights=bound_weights,
        info={
            "up_axis": str(up),
            "meters_per_unit": float(mpu),
            "skeletons": len(skels),
            "animation_bound": bool(anim_src),
            "blend_shape_entries": sparse,
            "default_time_pose": default_pose,
            "time_codes": (stage.GetStartTimeCode(), stage.GetEndTimeCode()),
        },
    )


def _axes_to_blender(up: str) -> np.ndarray:
    """Rotation taking a file's world (Y or Z up, right-handed) to Blender's (Z up)."""
    if str(up).upper() == "Y":
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    return np.eye(3)


# ------------------------------------------------------------------------------------------ glTF
_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZED_MAX = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


class _Gltf:
    def __init__(self, path: str | os.PathLike):
        from pygltflib import GLTF2

        self.path = Path(path)
        self.g = GLTF2().load(str(path))
        self.buffers: list[bytes] = []
        for k, b in enumerate(self.g.buffers):
            if b.uri is None:
                self.buffers.append(self.g.binary_blob() if k == 0 else b"")
            else:
                self.buffers.append((self.path.parent / b.uri).read_bytes())

    def _view(self, view: int, offset: int, dtype, ncomp: int, count: int) -> np.ndarray:
        bv = self.g.bufferViews[view]
        item = np.dtype(dtype).itemsize * ncomp
        stride = bv.byteStride or item
        start = (bv.byteOffset or 0) + offset
        raw = np.frombuffer(self.buffers[bv.buffer], dtype=np.uint8)
        if stride == item:
            return np.frombuffer(raw[start : start + count * item].tobytes(), dtype=dtype).reshape(count, ncomp)
        rows = np.stack([raw[start + i * stride : start + i * stride + item] for i in range(count)])
        return np.frombuffer(rows.tobytes(), dtype=dtype).reshape(count, ncomp)

    def accessor(self, index: int) -> np.ndarray:
        a = self.g.accessors[index]
        dtype = _COMPONENT[a.componentType]
        n = _NCOMP[a.type]
        if a.bufferView is not None:
            out = self._view(a.bufferView, a.byteOffset or 0, dtype, n, a.count).astype(np.float64)
        else:
            out = np.zeros((a.count, n))
        if a.sparse is not None and a.sparse.count:
            s = a.sparse
            idx = self._view(
                s.indices.bufferView, s.indices.byteOffset or 0, _COMPONENT[s.indices.componentType], 1, s.count
            )
            vals = self._view(s.values.bufferView, s.values.byteOffset or 0, dtype, n, s.count).astype(np.float64)
            out[idx[:, 0].astype(np.int64)] = vals
        if a.normalized and np.issubdtype(dtype, np.integer):
            out = out / float(_NORMALIZED_MAX[a.componentType])
        return out


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _trs(t, r, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = _quat_matrix(np.asarray(r, dtype=np.float64)) * np.asarray(s, dtype=np.float64)
    m[:3, 3] = t
    return m


def _sample(times: np.ndarray, values: np.ndarray, t: float, interpolation: str) -> np.ndarray:
    if interpolation == "CUBICSPLINE":
        values = values.reshape(times.size, 3, -1)[:, 1]
    k = int(np.searchsorted(times, t - 1e-9))
    if k <= 0:
        return values[0]
    if k >= times.size:
        return values[-1]
    t0, t1 = times[k - 1], times[k]
    if interpolation == "STEP" or t1 <= t0:
        return values[k - 1]
    a = (t - t0) / (t1 - t0)
    return (1 - a) * values[k - 1] + a * values[k]


def read_gltf(
    path: str | os.PathLike,
    bind_reference: np.ndarray,
    frames: list[int] | None = None,
    skin: tuple[list[str], np.ndarray] | None = None,
    faces: np.ndarray | None = None,
) -> ReadBack:
    """Skin the file's mesh with numpy from its own accessors.

    ``bind_reference`` (V, 3): the model's bind vertices in Blender space, used to map the file's
    vertices (split at UV seams) to model vertices; ``skin`` = (joint names, dense (V, J) weights)
    and ``faces`` (triangles, for normals) of the model tell coincident vertices apart.
    ``frames``: the exported frames; an animated file is evaluated at its animation's sample times
    (one per frame, in order), a static file once."""
    gl = _Gltf(path)
    g = gl.g
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    mesh_nodes = [i for i, n in enumerate(g.nodes) if n.mesh is not None]
    if len(mesh_nodes) != 1:
        raise ValueError(f"expected one mesh node in {path}, found {len(mesh_nodes)}")
    mn = g.nodes[mesh_nodes[0]]
    mesh = g.meshes[mn.mesh]
    if len(mesh.primitives) != 1:
        raise ValueError("expected one primitive")
    prim = mesh.primitives[0]
    attrs = prim.attributes
    pos = gl.accessor(attrs.POSITION)
    joint_sets, weight_sets = [], []
    for k in range(4):
        j = getattr(attrs, f"JOINTS_{k}", None)
        if j is None:
            break
        joint_sets.append(gl.accessor(j).astype(np.int64))
        weight_sets.append(gl.accessor(getattr(attrs, f"WEIGHTS_{k}")))
    joints = np.concatenate(joint_sets, axis=1)
    weights = np.concatenate(weight_sets, axis=1)
    targets = [gl.accessor(t["POSITION"]) for t in (prim.targets or [])]
    names = list((mesh.extras or {}).get("targetNames", [])) if isinstance(mesh.extras, dict) else []
    gskin = g.skins[mn.skin]
    ibm = gl.accessor(gskin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_names = [g.nodes[j].name for j in gskin.joints]
    base: dict[int, tuple[str, Any]] = {}
    for i, n in enumerate(g.nodes):
        if n.matrix is not None:
            base[i] = ("M", np.asarray(n.matrix, dtype=np.float64).reshape(4, 4).T)
        else:
            base[i] = (
                "TRS",
                [
                    np.asarray(n.translation or [0, 0, 0], dtype=np.float64),
                    np.asarray(n.rotation or [0, 0, 0, 1], dtype=np.float64),
                    np.asarray(n.scale or [1, 1, 1], dtype=np.float64),
                ],
            )
    default_weights = np.asarray(mesh.weights or [0.0] * len(targets), dtype=np.float64)
    anims = g.animations or []
    times = np.zeros(1)
    channels = []
    if anims:
        if len(anims) != 1:
            raise ValueError(f"expected one animation, found {len(anims)}")
        an = anims[0]
        all_t = set()
        for ch in an.channels:
            smp = an.samplers[ch.sampler]
            tt = gl.accessor(smp.input)[:, 0]
            vv = gl.accessor(smp.output)
            channels.append((ch.target.node, ch.target.path, tt, vv, smp.interpolation or "LINEAR"))
            all_t.update(np.round(tt, 6).tolist())
        times = np.array(sorted(all_t))
    scales = []
    points, morph_w = [], []
    for t in times:
        local = {i: [v.copy() for v in b[1]] if b[0] == "TRS" else b[1].copy() for i, b in base.items()}
        w = default_weights.copy()
        for node, pth, tt, vv, interp in channels:
            val = _sample(tt, vv, float(t), interp)
            if pth == "weights":
                w = _sample(tt, vv.reshape(tt.size, -1) if interp != "CUBICSPLINE" else vv, float(t), interp)
                continue
            k = {"translation": 0, "rotation": 1, "scale": 2}[pth]
            local[node][k] = val
        mats = {i: (_trs(*v) if isinstance(v, list) else v) for i, v in local.items()}
        scales.append(max(float(np.abs(np.asarray(v[2]) - 1).max()) for v in local.values() if isinstance(v, list)))

        def world(i, mats=mats):
            m = mats[i]
            while i in parent:
                i = parent[i]
                m = mats[i] @ m
            return m

        jm = np.stack([world(j) for j in gskin.joints]) @ ibm
        x = pos.copy()
        for wt, tg in zip(w, targets):
            if wt:
                x += wt * tg
        blend = np.einsum("vk,vkij->vij", weights, jm[joints])
        out = np.einsum("vij,vj->vi", blend[:, :3, :3], x) + blend[:, :3, 3]
        points.append(out @ _axes_to_blender("Y").T)
        morph_w.append(w)
    bind_blender = pos @ _axes_to_blender("Y").T
    features = []
    if skin is not None:
        skin_names, ref_w = skin
        col = {n: i for i, n in enumerate(skin_names)}
        point_w = np.zeros((pos.shape[0], len(skin_names)))
        rows = np.repeat(np.arange(pos.shape[0]), joints.shape[1])
        cols = np.array([col[joint_names[j]] for j in joints.reshape(-1)])
        np.add.at(point_w, (rows, cols), weights.reshape(-1))
        features.append((point_w, ref_w, 1e-4))
    normal = getattr(attrs, "NORMAL", None)
    if faces is not None and normal is not None:
        normals = gl.accessor(normal) @ _axes_to_blender("Y").T
        features.append((normals, vertex_normals(bind_reference, faces), 0.2))  # clearly other surfaces
    vmap, ambiguous = match_vertices(bind_blender, bind_reference, features=features)
    info = {
        "influence_sets": len(joint_sets),
        "max_influences": int(np.count_nonzero(weights > 0, axis=1).max()),
        "weight_sum_error": float(np.abs(weights.sum(axis=1) - 1).max()),
        "sparse_targets": sum(1 for t in (prim.targets or []) if g.accessors[t["POSITION"]].sparse is not None),
        "mesh_node_is_root": mesh_nodes[0] not in parent,
        "max_node_scale_deviation": max(scales) if scales else 0.0,
        "times": times.tolist(),
        "num_vertices": int(pos.shape[0]),
        "ambiguous_vertices": len(ambiguous),
    }
    return ReadBack(
        reader="pygltflib + numpy LBS",
        frames=list(frames) if frames is not None else list(range(len(times))),
        points=points,
        vertex_map=vmap,
        joint_names=joint_names,
        morph_names=names,
        morph_weights=morph_w,
        info=info,
        alternatives=ambiguous,
    )


def match_vertices(
    points: np.ndarray,
    reference: np.ndarray,
    tolerance: float = 1e-5,
    features: Sequence[tuple[np.ndarray, np.ndarray, float]] = (),
) -> tuple[np.ndarray, dict[int, list[int]]]:
    """Index of the reference vertex at each point (exact positions up to ``tolerance``, via a grid).

    Reference vertices that coincide (same bind position) are told apart by ``features``: triples of
    per-point rows, per-reference rows and the margin by which the best candidate must beat the
    others (skin weights, normals), tried in order. Returns (map, ambiguous) where ``ambiguous``
    lists, for points that no feature separates (duplicate vertices of the model), every candidate;
    :func:`max_error` then accepts the closest of them."""
    ref = np.asarray(reference, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    cell = 10 * tolerance
    keys = np.floor(ref / cell).astype(np.int64)
    grid: dict[tuple[int, int, int], list[int]] = {}
    for i, k in enumerate(map(tuple, keys)):
        grid.setdefault(k, []).append(i)
    out = np.full(pts.shape[0], -1, dtype=np.int64)
    pk = np.floor(pts / cell).astype(np.int64)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    ambiguous: dict[int, list[int]] = {}
    for i, (p, k) in enumerate(zip(pts, map(tuple, pk))):
        cands = [
            j
            for o in offsets
            for j in grid.get((k[0] + o[0], k[1] + o[1], k[2] + o[2]), ())
            if float(np.abs(ref[j] - p).max()) <= tolerance
        ]
        for point_f, ref_f, margin in features:
            if len(cands) < 2:
                break
            diff = np.array([float(np.abs(ref_f[j] - point_f[i]).sum()) for j in cands])
            keep = [c for c, d in zip(cands, diff) if d < diff.min() + margin]
            cands = keep
        if not cands:
            continue
        out[i] = cands[0]
        if len(cands) > 1:
            ambiguous[i] = cands
    if np.any(out < 0):
        raise ValueError(f"{int(np.sum(out < 0))} file vertices match no model vertex")
    return out, ambiguous


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of a triangle mesh (for telling coincident vertices apart)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for c in range(3):
        np.add.at(n, f[:, c], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def find_gltf_validator() -> Path | None:
    """The npm ``gltf-validator`` package directory (``ATLAS_GLTF_VALIDATOR`` or the project's
    ``.cache/gltf-validator``), or None when it or node is not installed."""
    if shutil.which("node") is None:
        return None
    cands = [os.environ.get("ATLAS_GLTF_VALIDATOR", ""), str(ROOT / ".cache" / "gltf-validator")]
    for c in cands:
        if c and (Path(c) / "node_modules" / "gltf-validator").is_dir():
            return Path(c) / "node_modules" / "gltf-validator"
    return None


_VALIDATE_JS = """
const fs = require('fs');
const v = require(process.argv[1]);
v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[2])), {maxIssues: 200}).then((r) => {
  process.stdout.write(JSON.stringify(r));
}).catch((e) => { process.stderr.write(String(e)); process.exit(2); });
"""


def validate_gltf(path: str | os.PathLike, validator: Path | None = None) -> dict[str, Any]:
    """Run the Khronos validator; returns its report (``issues.numErrors``, ``numWarnings``, ``messages``)."""
    validator = validator or find_gltf_validator()
    if validator is None:
        raise FileNotFoundError("node or the npm package gltf-validator is not installed (bash scripts/setup.sh)")
    proc = subprocess.run(
        ["node", "-e", _VALIDATE_JS, str(validator), str(path)], capture_output=True, text=True, timeout=300
    )
    if proc.returncode != 0:
        raise RuntimeError(f"gltf-validator failed: {proc.stderr.strip()}")
    return json.loads(proc.stdout)


# ------------------------------------------------------------------------------------------ FBX
def _fbx_axes_to_blender(axes) -> np.ndarray:
    """Rotation from a file's (right, up, front) axes to Blender's (+X right, +Z up, -Y front)."""
    vec = [np.array(v, dtype=np.float64) for v in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))]
    right, up, front = (vec[int(a)] for a in (axes.right, axes.up, axes.front))
    return np.stack([right, -front, up])  # rows: Blender x, y, z as functions of the file's vector


def _vec3s(seq) -> np.ndarray:
    return np.array([(v.x, v.y, v.z) for v in seq], dtype=np.float64).reshape(-1, 3)


def _ints(seq) -> np.ndarray:
    """A ufbx index list as int64 (one wrapper, read once: two live wrappers of one list crash 0.0.5)."""
    return np.array(list(seq), dtype=np.int64)


def _mat(m) -> np.ndarray:
    out = np.eye(4)
    for k, c in enumerate((m.c0, m.c1, m.c2, m.c3)):
        out[:3, k] = (c.x, c.y, c.z)
    return out


_UFBX_SCENES: list = []


def _fbx_frame(scene) -> tuple[np.ndarray, np.ndarray, list[str], float]:
    """Skinned points (file space), channel weights and names of one (evaluated) ufbx scene.

    ufbx 0.0.5's Python lists are read once each into Python lists (two live wrappers of the same
    list, e.g. ``len(x.items)`` while iterating ``x.items``, corrupt memory); everything returned
    is plain numpy/Python data."""
    meshes = list(scene.meshes)
    mesh = meshes[0]
    p0 = _vec3s(mesh.vertices)
    blends = list(mesh.blend_deformers)
    channels = [ch for bd in blends for ch in list(bd.channels)]
    names = [ch.name for ch in channels]
    weights = []
    for ch in channels:
        w = float(ch.weight)
        weights.append(w)
        if w == 0.0:
            continue
        keyframes = list(ch.keyframes)
        for kf in keyframes:  # one full-weight keyframe per channel (no in-betweens)
            shape = kf.shape
            p0[_ints(shape.offset_vertices)] += kf.effective_weight * _vec3s(shape.position_offsets)
    out = np.zeros_like(p0)
    total = np.zeros(p0.shape[0])
    skins = list(mesh.skin_deformers)  # keep every parent wrapper referenced while its lists are used
    clusters = list(skins[0].clusters)
    for cl in clusters:
        idx = _ints(cl.vertices)
        if idx.size == 0:
            continue
        cw = np.array(list(cl.weights), dtype=np.float64)
        m = _mat(cl.bone_node.node_to_world) @ _mat(cl.geometry_to_bone)
        out[idx] += cw[:, None] * (p0[idx] @ m[:3, :3].T + m[:3, 3])
        total[idx] += cw
    return out, np.array(weights), names, float(np.abs(total - 1).max())


def _fbx_header(scene) -> dict[str, Any]:
    nodes = list(scene.nodes)
    info = {
        "axes": (int(scene.settings.axes.right), int(scene.settings.axes.up), int(scene.settings.axes.front)),
        "unit_meters": float(scene.settings.unit_meters),
        "max_node_scale_deviation": max(
            float(np.abs(np.array(tuple(n.local_transform.scale)) - 1).max()) for n in nodes
        ),
        "root_rotations": {
            n.name: tuple(n.local_transform.rotation) for n in nodes if n.parent is not None and n.parent.is_root
        },
        "bones": [n.name for n in nodes if n.bone is not None],
        "anim_stacks": [(a.name, a.time_begin, a.time_end) for a in list(scene.anim_stacks)],
        "num_meshes": len(scene.meshes),
    }
    return info


def read_fbx(path: str | os.PathLike, frames: list[int], fps: float, animated: bool) -> ReadBack:
    """Skin the file's mesh from its clusters with ufbx at each frame (time = frame / fps).

    ufbx 0.0.5's Python bindings are fragile (element wrappers are cached without being owned, the
    garbage collector and interpreter teardown can crash on them), so the reader runs in a child
    Python process that writes plain arrays and leaves with ``os._exit``; a crash there can never
    take the caller down."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fbx.npz"
        code = (
            "import sys, os; sys.path.insert(0, sys.argv[1]);"
            "from atlas_addon.export.verify import _fbx_child; _fbx_child(*sys.argv[2:]); os._exit(0)"
        )
        args = [
            str(ROOT),
            str(path),
            json.dumps(list(map(int, frames))),
            repr(float(fps)),
            str(int(animated)),
            str(out),
        ]
        proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=600)
        if proc.returncode != 0 or not out.is_file():
            raise RuntimeError(f"ufbx reader failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
        data = np.load(out, allow_pickle=False)
        info = json.loads(str(data["info"]))
        return ReadBack(
            reader="ufbx clusters",
            frames=list(frames),
            points=[data[f"points_{k}"] for k in range(len(frames))],
            vertex_map=np.arange(data["points_0"].shape[0]),
            joint_names=info.pop("bones"),
            morph_names=info.pop("morph_names"),
            morph_weights=[data[f"weights_{k}"] for k in range(len(frames))],
            info=info,
        )


def _fbx_child(path: str, frames_json: str, fps: str, animated: str, out: str) -> None:
    import ufbx

    gc.disable()
    frames = json.loads(frames_json)
    scene = ufbx.load_file(path)
    _UFBX_SCENES.append(_pin(scene))
    info = _fbx_header(scene)
    conv = _fbx_axes_to_blender(scene.settings.axes) * info["unit_meters"]
    arrays: dict[str, np.ndarray] = {}
    wsum = 0.0
    names: list[str] = []
    for k, f in enumerate(frames):
        ev = ufbx.evaluate_scene(scene, scene.anim, f / float(fps)) if animated == "1" else scene
        if ev is not scene:
            _UFBX_SCENES.append(_pin(ev))
        pts, w, names, err = _fbx_frame(ev)
        arrays[f"points_{k}"] = pts @ conv.T
        arrays[f"weights_{k}"] = w
        wsum = max(wsum, err)
    info["weight_sum_error"] = wsum
    info["num_bones"] = len(info["bones"])
    info["morph_names"] = names
    np.savez(out, info=np.array(json.dumps(info)), **arrays)


def _pin(scene) -> list:
    """Wrappers of every element the reader touches, kept alive with the scene: ufbx 0.0.5 caches
    element wrappers without owning them, so a wrapper that dies (e.g. a deleted list of nodes)
    leaves a dangling cache entry that crashes the next access to that element."""
    keep: list = [scene]
    nodes = list(scene.nodes)
    keep += nodes
    keep += [n.bone for n in nodes]
    keep += [n.parent for n in nodes]
    keep += list(scene.anim_stacks)
    for mesh in list(scene.meshes):
        keep.append(mesh)
        for sk in list(mesh.skin_deformers):
            keep.append(sk)
            for cl in list(sk.clusters):
                keep += [cl, cl.bone_node]
        for bd in list(mesh.blend_deformers):
            keep.append(bd)
            for ch in list(bd.channels):
                keep.append(ch)
                for kf in list(ch.keyframes):
                    keep += [kf, kf.shape]
    return keep
