"""Is a rebuilt default body the committed one? Compared by what matters, never by bytes across machines.

Why not bytes: numpy's OpenBLAS picks a different kernel per CPU (AVX-512, AVX2, Haswell, Prescott...), and
matrix products and eigendecompositions round differently with each. The build is deterministic on one
machine (``tests/unit/test_build_default_model.py::test_build_is_deterministic`` compares two builds byte for
byte), but across CPUs its float64 results move in the last digits (measured: ~1e-9 m in the joint offsets,
1 float32 ulp in the template, 1 float16 ulp in 0.24 % of the shape basis) and the eigenvectors of the shape
PCA may come out with the other sign. Measured on one Intel machine: with ``OPENBLAS_CORETYPE=Prescott`` the
rebuild is byte-identical to the committed file; with the AVX-512 kernel OpenBLAS picks by default, shape
components 19 and 45 flip sign (their largest entries are x coordinates of mirrored vertex pairs, a tie the
build's sign rule breaks by rounding).

The rules (``compare_arrays``, ``compare_forward``):

* **exact**: integer, bool and string arrays; the metadata except ``provenance.build_date``,
  ``provenance.numpy``, ``provenance.correctives_kept_from`` and the ``correctives`` block
  (``comparable_metadata``).
* **float arrays**: ``max |rebuilt - committed| <= rtol * scale``, ``scale = max |committed|`` unless stated
  (``RULES``): ``storage`` (a float64 value rounded once into float32: 2 ulps), ``geometry`` (joint offsets,
  frames, template: 1e-6, i.e. 1 um per metre), ``statistics`` (PCA of 1,000 bodies, least-squares preset
  fits: 1e-5 of the latents' scale).
* **eigen-bases**: ``shape_basis`` (eigendecomposition of the surfaces' Gram matrix) and ``skeleton_basis``
  (eigendecomposition in the surface metric) are compared after aligning the rebuilt components to the
  committed ones (``align_basis``: a sign per component, or, if components of a near-degenerate subspace
  mixed, the least-squares change of basis, then the ``mixed`` rule: 1e-4 plus a float16 ulp for the basis);
  the arrays whose coordinates live in those bases (``preset_skeleton``, ``preset_shape``, ``prior_mean``,
  ``prior_covariance``) go through the same alignment. A sign-aligned float16 shape basis must agree to 1
  float16 ulp per element (a float64 value near a rounding boundary may round either way).
* **forward pass** (what a user sees): the rebuilt body and the committed body, both with the committed
  corrective block, on random parameters (skeleton latents, attributes, expressions, large poses, global
  transform; correctives on): vertices, joints and keypoints within 1e-6 m. With random shape latents too,
  the vertices may in addition differ by the float16 ulps above, ``sum_k |c_k| |dB_k|`` (times the largest
  joint scale); that bound is computed per vertex and checked (measured: 4.8e-6 m at N(0, 1) latents).

``exact_content_sha256`` hashes what any correct rebuild reproduces on any machine (the exact part above);
``tools/build_default_model.py`` records it in ``atlas_default.provenance.json`` next to the file's own
``sha256`` (which identifies the committed bytes and is reproduced only on the same machine and numpy).

    python -m tools.mh.equivalence /tmp/rebuilt.npz            # against the committed file: prints the table
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from atlas_addon.core import Model, Params
from atlas_addon.core import model_format as fmt

EXACT_KINDS = "biuSU"
VOLATILE_PROVENANCE = ("build_date", "numpy", "correctives_kept_from")
FORWARD_TOL = 1e-6  # m

# rule -> (rtol, why); the scale is max |committed| unless SCALE names another reference
RULES: dict[str, tuple[float, str]] = {
    "storage": (2.0 * float(np.finfo(np.float32).eps), "copied or derived from the wheel, rounded once to float32"),
    "geometry": (1e-6, "fitted joints/frames/template in metres or unit quaternions: 1 um per metre"),
    "statistics": (1e-5, "PCA of the training bodies, least-squares preset fits (latent units)"),
    "mixed": (1e-4, "as statistics, through a basis mix estimated from float16 bases (+1 float16 ulp for the basis)"),
}
IN_SHAPE_BASIS = ("shape_basis", "preset_shape", "prior_mean", "prior_covariance")
IN_SKELETON_BASIS = ("skeleton_basis", "preset_skeleton", "prior_mean", "prior_covariance")
FLOAT_RULES: dict[str, str] = {
    "template": "geometry",
    "joint_offsets": "geometry",
    "joint_prerotations": "geometry",
    "end_site_offsets": "geometry",
    "attribute_translation_vectors": "geometry",
    "skeleton_basis": "statistics",
    "preset_skeleton": "statistics",
    "preset_shape": "statistics",
    "preset_attributes": "statistics",
    "prior_mean": "statistics",
    "prior_covariance": "statistics",
    # hand-pose basis (issue 14): PCA of training poses made on the fitted skeleton
    "hand_pca_left_mean": "statistics",
    "hand_pca_right_mean": "statistics",
    "hand_pca_left_components": "statistics",
    "hand_pca_right_components": "statistics",
}
HAND_COMPONENTS = ("hand_pca_left_components", "hand_pca_right_components")
SCALE_NOTE = {
    "prior_mean": "1 (unit-variance latents; the mean is zero by construction)",
    "preset_attributes": "max |preset attribute vector| (this array is the small remainder after the basis)",
    "joint_prerotations": "1 (compared as rotations: q and -q are the same)",
}


@dataclass
class Row:
    key: str
    rule: str
    error: float
    tolerance: float
    note: str = ""

    @property
    def ok(self) -> bool:
        return bool(self.error <= self.tolerance)

    def __str__(self) -> str:
        flag = "ok  " if self.ok else "FAIL"
        return f"{flag} {self.key:34s} {self.rule:11s} {self.error:10.3e} <= {self.tolerance:10.3e} {self.note}"


# ------------------------------------------------------------------------------------------------ exact part
def comparable_metadata(meta: dict[str, Any]) -> dict[str, Any]:
    """Metadata without what legitimately differs between builds (date, numpy version, the corrective block),
    as it reads back from a file (a JSON round trip: tuples become lists)."""
    out = {k: v for k, v in json.loads(json.dumps(meta)).items() if k != "correctives"}
    if isinstance(out.get("provenance"), dict):
        out["provenance"] = {k: v for k, v in out["provenance"].items() if k not in VOLATILE_PROVENANCE}
    return out


def is_exact(arr: np.ndarray) -> bool:
    return np.asarray(arr).dtype.kind in EXACT_KINDS


def body_keys(arrays: dict[str, np.ndarray]) -> list[str]:
    """The arrays the body build writes (the ``corrective_*`` block is trained later by another tool)."""
    return sorted(k for k in arrays if k != "metadata" and not k.startswith("corrective_"))


def exact_content_sha256(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> str:
    """sha256 of every integer/bool/string body array (key, dtype, shape, little-endian bytes, sorted by key)
    and of ``comparable_metadata(meta)`` as canonical JSON. Float arrays are not in it (see the module doc)."""
    h = hashlib.sha256()
    for k in body_keys(arrays):
        a = np.asarray(arrays[k])
        if not is_exact(a):
            continue
        a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(json.dumps(comparable_metadata(meta), sort_keys=True, ensure_ascii=True, separators=(",", ":")).encode())
    return h.hexdigest()


# ------------------------------------------------------------------------------------------------ bases
def align_basis(rebuilt: np.ndarray, committed: np.ndarray, tie: float = 1e-3) -> np.ndarray:
    """(k, k) T with ``T @ rebuilt ~ committed`` (rows are components, any trailing shape).

    Components are matched one to one up to sign (T a signed identity, applied exactly, so a float16 basis stays
    float16-exact); where a rebuilt component is not close to a committed one (a near-degenerate eigenvalue pair
    mixes), T is the least-squares map between the two sets (an exact change of basis when they span the same
    subspace). A real difference does not hide in T: the aligned arrays are compared afterwards.
    """
    A = rebuilt.reshape(rebuilt.shape[0], -1).astype(np.float64)
    C = committed.reshape(committed.shape[0], -1).astype(np.float64)
    signs = np.where((A * C).sum(axis=1) < 0, -1.0, 1.0)
    rel = np.linalg.norm(A * signs[:, None] - C, axis=1) / np.maximum(np.linalg.norm(C, axis=1), 1e-300)
    if rel.max() < tie:
        return np.diag(signs)
    return np.linalg.lstsq(A.T, C.T, rcond=None)[0].T  # min |T A - C|


def _apply(T: np.ndarray, basis: np.ndarray) -> np.ndarray:
    if np.array_equal(np.abs(T), np.eye(T.shape[0])):
        return basis * np.diag(T).reshape((-1,) + (1,) * (basis.ndim - 1)).astype(basis.dtype)
    return np.tensordot(T, basis.astype(np.float64), axes=(1, 0))


def aligned(rebuilt: dict[str, np.ndarray], committed: dict[str, np.ndarray]) -> tuple[dict, np.ndarray, np.ndarray]:
    """Copy of ``rebuilt`` expressed in the committed bases, and the (skeleton, shape) alignments."""
    Tk = align_basis(rebuilt["skeleton_basis"], committed["skeleton_basis"])
    Ts = align_basis(rebuilt["shape_basis"], committed["shape_basis"])
    K = Tk.shape[0]
    T = np.zeros((K + Ts.shape[0],) * 2)
    T[:K, :K], T[K:, K:] = Tk, Ts
    out = dict(rebuilt)
    out["skeleton_basis"] = _apply(Tk, rebuilt["skeleton_basis"])
    out["shape_basis"] = _apply(Ts, rebuilt["shape_basis"])
    # coefficients c with x = c @ B  ->  c' = c @ T^T in the aligned basis T B
    out["preset_skeleton"] = rebuilt["preset_skeleton"].astype(np.float64) @ Tk.T
    out["preset_shape"] = rebuilt["preset_shape"].astype(np.float64) @ Ts.T
    out["prior_mean"] = T @ rebuilt["prior_mean"]
    out["prior_covariance"] = T @ rebuilt["prior_covariance"] @ T.T
    return out, Tk, Ts


# ------------------------------------------------------------------------------------------------ arrays
def _scale(key: str, committed: dict[str, np.ndarray]) -> float:
    if key in ("prior_mean", "joint_prerotations"):
        return 1.0
    if key == "preset_attributes":
        ell = committed["preset_skeleton"].astype(np.float64) @ committed["skeleton_basis"].astype(np.float64)
        return float(np.abs(ell + committed["preset_attributes"]).max())
    return float(np.abs(committed[key].astype(np.float64)).max()) if committed[key].size else 0.0


def compare_array(key: str, rebuilt: np.ndarray, committed: np.ndarray, scale: float | None = None) -> Row:
    """One array by its rule (exact for integer/string arrays; see RULES for floats). ``rebuilt`` may be the
    aligned (float64) version of a float array; dtypes and shapes are checked by ``compare_arrays``."""
    a, c = np.asarray(rebuilt), np.asarray(committed)
    if is_exact(c) or is_exact(a):
        same = a.dtype == c.dtype and a.shape == c.shape and a.tobytes() == c.tobytes()
        return Row(key, "exact", 0.0 if same else 1.0, 0.0, "" if same else "differs")
    if a.shape != c.shape:
        return Row(key, "shape", 1.0, 0.0, f"{a.shape} vs {c.shape}")
    af, cf = a.astype(np.float64), c.astype(np.float64)
    if key == "shape_basis" and a.dtype == np.float16:  # sign-aligned float16: one ulp of each committed element
        ulp = np.spacing(np.abs(c).astype(np.float16)).astype(np.float64)
        return Row(key, "float16", float((np.abs(af - cf) / ulp).max()), 1.0, "ulps, after sign alignment")
    if key == "joint_prerotations":  # unit quaternions: q and -q are the same rotation
        err = np.minimum(np.abs(af - cf).max(axis=1), np.abs(af + cf).max(axis=1))
        return Row(key, "geometry", float(err.max()), RULES["geometry"][0], SCALE_NOTE[key])
    rule = FLOAT_RULES.get(key, "storage")
    s = _scale(key, {key: c}) if scale is None else scale
    err = float(np.abs(af - cf).max()) if c.size else 0.0
    return Row(key, rule, err, RULES[rule][0] * s, SCALE_NOTE.get(key, ""))


def compare_arrays(
    rebuilt: dict[str, np.ndarray], committed: dict[str, np.ndarray], keys: list[str] | None = None
) -> list[Row]:
    """Every body array (or only ``keys``); bases and the coefficients in them after alignment."""
    rows = []
    if keys is None:
        keys = body_keys(committed)
        rows += [Row(k, "present", 1.0, 0.0, "only in one file") for k in sorted(set(keys) ^ set(body_keys(rebuilt)))]
    al, mixed = rebuilt, set()
    if {"shape_basis", "skeleton_basis"} <= set(rebuilt):
        al, Tk, Ts = aligned(rebuilt, committed)
        for T, affected in ((Tk, IN_SKELETON_BASIS), (Ts, IN_SHAPE_BASIS)):
            if not np.array_equal(np.abs(T), np.eye(T.shape[0])):
                mixed.update(affected)
    for k in HAND_COMPONENTS:  # PCA components: equal up to sign (or a mix of a near-degenerate pair)
        if k in rebuilt and k in committed and rebuilt[k].shape == committed[k].shape:
            T = align_basis(rebuilt[k], committed[k])
            al = dict(al)
            al[k] = _apply(T, rebuilt[k])
            if not np.array_equal(np.abs(T), np.eye(T.shape[0])):
                mixed.add(k)
    for k in keys:
        if k not in rebuilt or k not in committed:
            rows.append(Row(k, "present", 1.0, 0.0, "only in one file"))
        elif rebuilt[k].dtype != committed[k].dtype or rebuilt[k].shape != committed[k].shape:
            note = f"{rebuilt[k].dtype}{rebuilt[k].shape} vs {committed[k].dtype}{committed[k].shape}"
            rows.append(Row(k, "dtype", 1.0, 0.0, note))
        else:
            scale = None if is_exact(committed[k]) else _scale(k, committed)
            row = compare_array(k, al[k], committed[k], scale)
            if k in mixed:
                row.rule, row.tolerance = "mixed", RULES["mixed"][0] * scale
                if committed[k].dtype == np.float16:
                    row.tolerance += float(np.spacing(np.float16(scale)))
                row.note = "after a basis mix (near-degenerate components)"
            rows.append(row)
    return rows


def compare_metadata(rebuilt: dict[str, Any], committed: dict[str, Any]) -> Row:
    a, c = comparable_metadata(rebuilt), comparable_metadata(committed)
    diff = sorted(k for k in set(a) | set(c) if a.get(k) != c.get(k))
    return Row("metadata", "exact", float(len(diff)), 0.0, ", ".join(diff))


# ------------------------------------------------------------------------------------------------ forward
def _models(rebuilt: dict[str, np.ndarray], committed: dict[str, np.ndarray]) -> tuple[Model, Model]:
    meta = fmt.parse_metadata(committed)
    body = {k: v for k, v in committed.items() if k != "metadata"}
    mine = {k: v for k, v in rebuilt.items() if k != "metadata" and not k.startswith("corrective_")}
    mine.update({k: v for k, v in body.items() if k.startswith("corrective_")})  # the same network on both
    return Model.from_arrays(mine, meta), Model.from_arrays(body, meta)


def random_params(model: Model, rng: np.random.Generator, shape: bool) -> Params:
    """Parameters across the documented ranges: latents N(0, 1) (x2 for some), attributes, large poses."""
    return Params(
        skeleton=rng.normal(0.0, 1.5, model.num_skeleton),
        shape=rng.normal(0.0, 1.0, model.num_shape) if shape else None,
        skeletal_attributes=rng.normal(0.0, 0.05, model.num_attributes),
        expression=rng.uniform(0.0, 1.0, model.num_expression),
        pose=rng.normal(0.0, 0.6, (model.num_joints, 3)),
        global_rotation=rng.normal(0.0, 1.0, 3),
        global_translation=rng.normal(0.0, 1.0, 3),
    )


def compare_forward(
    rebuilt: dict[str, np.ndarray], committed: dict[str, np.ndarray], samples: int = 6, seed: int = 0
) -> list[Row]:
    """The rebuilt body against the committed one on random parameters and the presets (correctives on)."""
    mr, mc = _models(rebuilt, committed)
    Tk = align_basis(rebuilt["skeleton_basis"], committed["skeleton_basis"])
    Ts = align_basis(rebuilt["shape_basis"], committed["shape_basis"])
    dB = np.abs(_apply(Ts, rebuilt["shape_basis"]).astype(np.float64) - committed["shape_basis"].astype(np.float64))
    rng = np.random.default_rng(seed)
    cases = [(f"random {i}", random_params(mc, rng, shape=False)) for i in range(samples)]
    cases += [(f"random {i} + shape", random_params(mc, rng, shape=True)) for i in range(samples)]
    cases += [(f"preset {n}", p) for n, p in mc.presets.items()]
    worst: dict[str, Row] = {}

    def keep(row: Row) -> None:
        old = worst.get(row.key)
        if old is None or row.error - row.tolerance > old.error - old.tolerance:
            worst[row.key] = row

    for name, pc in cases:
        pc = pc.resolved(mc)
        pr = pc.copy()
        pr.skeleton = pc.skeleton @ Tk  # committed latents c -> rebuilt latents c T (c B_c = c T B_r)
        pr.shape = pc.shape @ Ts
        oc, orr = mc.forward(pc), mr.forward(pr)
        # the float16 ulps of the shape basis, skinned (a blend of scaled rotations stretches by <= max scale)
        ulp_term = 1.01 * float(oc.skeleton.scales.max()) * np.tensordot(np.abs(pc.shape), dB, axes=(0, 0))
        ulp_term = np.linalg.norm(ulp_term, axis=1)
        dv = np.linalg.norm(orr.vertices.astype(np.float64) - oc.vertices.astype(np.float64), axis=1)
        dj = np.linalg.norm(orr.joint_matrices[:, :3, 3] - oc.joint_matrices[:, :3, 3], axis=1).max()
        dk = 0.0 if oc.keypoints is None else np.linalg.norm(orr.keypoints - oc.keypoints, axis=1).max()
        note = f"worst: {name}"
        keep(Row("forward vertices", "forward", float((dv - ulp_term).max()), FORWARD_TOL, note + ", beyond f16 ulps"))
        keep(Row("forward joints", "forward", float(dj), FORWARD_TOL, note))
        keep(Row("forward keypoints", "forward", float(dk), FORWARD_TOL + float(ulp_term.max()), note))
        raw = Row("forward vertices, raw", "info", float(dv.max()), float(FORWARD_TOL + ulp_term.max()), note)
        if "raw" not in worst or raw.error > worst["raw"].error:
            worst["raw"] = raw
    return [worst[k] for k in ("forward vertices", "forward joints", "forward keypoints", "raw")]


def compare(rebuilt_path: Path, committed_path: Path) -> list[Row]:
    rebuilt, committed = fmt.read_npz(rebuilt_path), fmt.read_npz(committed_path)
    rows = compare_arrays(rebuilt, committed)
    rows.append(compare_metadata(fmt.parse_metadata(rebuilt), fmt.parse_metadata(committed)))
    return rows + compare_forward(rebuilt, committed)


def main(argv: list[str] | None = None) -> int:
    from atlas_addon.core.model import default_model_path

    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if args else 2
    committed = Path(args[1]) if len(args) > 1 else default_model_path()
    rows = compare(Path(args[0]), committed)
    for r in rows:
        print(r)
    bad = [r for r in rows if not r.ok]
    print(f"{'EQUIVALENT' if not bad else 'DIFFERENT'}: {len(rows) - len(bad)}/{len(rows)} checks pass")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
