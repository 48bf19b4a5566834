"""The ATLAS body model: one generic numpy engine for any model file in the format.

``X = LBS( X̄ + Σ β^s_n S_n + Σ β^f_m F_m + B^p(θ),  skeleton(ℓ, θ) )``  with
``ℓ = ℓ̄ + Σ β^k_n K_n + ℓ_direct`` (paper eq. 1, 2, 6, 7). Surface parameters never touch the
skeleton; the skeleton comes only from ``ℓ`` and the pose.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import caches
from . import model_format as fmt
from .correctives import CorrectiveNetwork
from .errors import AtlasModelError, DefaultModelMissingError, FileReadError, ModelFormatError, ParamsError
from .kinematics import SkeletonState, depth_levels, forward_kinematics
from .params import Params
from .rotation import euler_xyz_to_matrix, quat_xyzw_to_matrix
from .skinning import SkinSlots, linear_blend_skinning, skin_matrices

__all__ = ["Model", "Output", "default_model_path", "load_model"]

DEFAULT_MODEL_FILENAME = "atlas_default.npz"


def default_model_path() -> Path:
    """Location of the built-in default body inside the add-on package."""
    return Path(__file__).resolve().parent.parent / "data" / DEFAULT_MODEL_FILENAME


@dataclass
class Output:
    """Result of :meth:`Model.forward`.

    vertices : (V, 3) float32 posed world-space surface (m)
    joint_matrices : (J, 4, 4) float64 world matrices ``[s R | t]`` of the posed joints
    keypoints : (Q, 3) float64 or None
    rest_vertices : (V, 3) float32 surface before skinning X̃ (template frame, incl. correctives)
    correctives : (V, 3) float64 corrective offsets added to X̃, or None when not evaluated
    skeleton : posed :class:`SkeletonState`
    attributes : (A,) skeletal attributes ℓ actually used
    """

    vertices: np.ndarray
    joint_matrices: np.ndarray
    keypoints: np.ndarray | None
    rest_vertices: np.ndarray
    correctives: np.ndarray | None
    skeleton: SkeletonState
    attributes: np.ndarray

    @property
    def joint_positions(self) -> np.ndarray:
        return self.skeleton.translations


class Model:
    """An ATLAS-format body model. Construct with :func:`load_model` or :meth:`from_arrays`.

    Construction validates the arrays exactly once (:func:`model_format.validate`: layout, values,
    bounds) and then builds every derived structure once, in the stages below; nothing derived is
    recomputed per call except what is documented as built on first use (dense analysis matrices).
    """

    def __init__(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any], path: Path | None = None):
        self.layout = fmt.validate(arrays, metadata)  # the one validation of this model's data
        self.path = path
        self.metadata = metadata
        self.arrays = arrays  # as stored (save() writes them back unchanged)
        self._build_surface(arrays)
        self._build_skeleton(arrays, metadata)
        self._build_attributes(arrays, metadata)
        self._build_expressions(arrays, metadata)
        self._build_skinning(arrays)
        self.correctives = CorrectiveNetwork.from_arrays(arrays, self.num_vertices)
        self._build_keypoints(arrays, metadata)
        self._build_optional_blocks(arrays, metadata)

    # ------------------------------------------------------------------ construction stages
    def _build_surface(self, a: dict[str, np.ndarray]) -> None:
        self.template = np.ascontiguousarray(a["template"], dtype=np.float32)
        self.faces = np.ascontiguousarray(a["faces"], dtype=np.int32)
        self.shape_basis = np.ascontiguousarray(a["shape_basis"], dtype=np.float32)

    def _build_skeleton(self, a: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        """Joint tables and the template skeleton: FK of the stored offsets and rest rotations
        with unit scales, no pose, no global transform — skeletal attributes ℓ = 0, *not*
        ``skeleton_mean`` (paper eq. 6: the inverse bind is T(θ̄, t̄, 0, 0, 0)⁻¹)."""
        self.joint_names: list[str] = list(metadata["joint_names"])
        self.joint_parents = np.asarray(a["joint_parents"], dtype=np.int64)
        self.joint_offsets = np.asarray(a["joint_offsets"], dtype=np.float64)
        q = np.asarray(a["joint_prerotations"], dtype=np.float64)
        self.joint_prerotations = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.prerotation_matrices = quat_xyzw_to_matrix(self.joint_prerotations)
        self._levels = depth_levels(self.joint_parents)
        self.rest = forward_kinematics(
            self.joint_parents,
            self.joint_offsets,
            self.prerotation_matrices,
            np.ones(self.num_joints),
            levels=self._levels,
        )
        self.joint_rest_matrices = self.rest.matrices
        self.inverse_bind = np.linalg.inv(self.joint_rest_matrices)

    def _build_attributes(self, a: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        """Dense attribute transforms: translation (J·3, A) and log2 scale (J, A); duplicate table
        rows add up (the format says so)."""
        self.attribute_names: list[str] = list(metadata["attribute_names"])
        self.attribute_kinds: list[str] = list(metadata["attribute_kinds"])
        self.attribute_groups: list[str] = list(metadata.get("attribute_groups", ["" for _ in self.attribute_names]))
        self.skeleton_mean = np.asarray(a["skeleton_mean"], dtype=np.float64)
        self.skeleton_basis = np.asarray(a["skeleton_basis"], dtype=np.float64)
        J, A = self.num_joints, self.num_attributes
        tj = np.asarray(a["attribute_translation_joints"], dtype=np.int64)
        ta = np.asarray(a["attribute_translation_attributes"], dtype=np.int64)
        tv = np.asarray(a["attribute_translation_vectors"], dtype=np.float64)
        translation = np.zeros((J, 3, A))
        np.add.at(translation, (tj, slice(None), ta), tv)  # type: ignore[arg-type]  # stubs: no slice in an index
        self.attribute_translation = translation.reshape(J * 3, A)
        self.attribute_scale = np.zeros((J, A))
        np.add.at(
            self.attribute_scale,
            (
                np.asarray(a["attribute_scale_joints"], dtype=np.int64),
                np.asarray(a["attribute_scale_attributes"], dtype=np.int64),
            ),
            np.asarray(a["attribute_scale_weights"], dtype=np.float64),
        )

    def _build_expressions(self, a: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        """Sparse expression deltas (float32); a vertex appears at most once per expression."""
        self.expression_names: list[str] = list(metadata.get("expression_names", []))
        if "expression_offsets" in a:
            self._expr_offsets = np.asarray(a["expression_offsets"], dtype=np.int64)
            self._expr_vertices = np.asarray(a["expression_vertices"], dtype=np.int64)
            self._expr_deltas = np.asarray(a["expression_deltas"], dtype=np.float32)
        else:
            self._expr_offsets = np.zeros(1, dtype=np.int64)
            self._expr_vertices = np.zeros(0, dtype=np.int64)
            self._expr_deltas = np.zeros((0, 3), dtype=np.float32)

    def _build_skinning(self, a: dict[str, np.ndarray]) -> None:
        """Skin weights renormalised on load: stored rows may sum to 1 ± 1e-3 and every reader
        (this engine, Blender's Armature modifier, an exporter) must use the same weights."""
        self.skin_indices = np.asarray(a["skin_indices"], dtype=np.int64)
        w = np.asarray(a["skin_weights"], dtype=np.float64)
        self.skin_weights = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
        self._skin_slots = SkinSlots(self.skin_indices, self.skin_weights)

    def _build_keypoints(self, a: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        """The regressor kept sparse (memory ∝ stored entries); duplicate entries add up."""
        self.keypoint_names: list[str] = list(metadata.get("keypoint_names", []))
        self._kp = None
        if "keypoint_indices" in a:
            ki = np.asarray(a["keypoint_indices"], dtype=np.int64)
            kw = np.asarray(a["keypoint_weights"], dtype=np.float64)
            on_vertex = ki[1] < self.num_vertices
            joint_w = np.zeros((self.num_keypoints, self.num_joints))
            np.add.at(joint_w, (ki[0][~on_vertex], ki[1][~on_vertex] - self.num_vertices), kw[~on_vertex])
            self._kp = (ki[0][on_vertex], ki[1][on_vertex], kw[on_vertex], joint_w)

    def _build_optional_blocks(self, a: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        self.end_site_names: list[str] = list(metadata.get("end_site_names", []))
        self.end_site_parents = np.asarray(a.get("end_site_parents", np.zeros(0)), dtype=np.int64)
        self.end_site_offsets = np.asarray(a.get("end_site_offsets", np.zeros((0, 3))), dtype=np.float64)
        self.preset_names: list[str] = list(metadata.get("preset_names", []))
        self.lod_names: list[str] = list(metadata.get("lod_names", []))
        self._polygons = None
        if "polygon_sizes" in a:
            self._polygons = (
                np.asarray(a["polygon_sizes"], dtype=np.int32),
                np.asarray(a["polygon_vertices"], dtype=np.int32),
            )
        uv = a.get("polygon_uvs")
        self._polygon_uvs = None if uv is None else np.asarray(uv, dtype=np.float32)
        self._mirror = None
        if "vertex_mirror" in a:
            self._mirror = tuple(
                np.asarray(a[k], dtype=np.int64) for k in ("vertex_mirror", "joint_mirror", "attribute_mirror")
            )
        self._build_lods_and_hands(a)

    def _build_lods_and_hands(self, a: dict[str, np.ndarray]) -> None:
        self._lods = {
            name: tuple(np.asarray(a[fmt.lod_key(name, k)]) for k in ("faces", "vertices", "weights"))
            for name in self.lod_names
        }
        self._hands = {}
        for side in fmt.HAND_SIDES:
            if fmt.hand_key(side, "joints") in a:
                self._hands[side] = (
                    np.asarray(a[fmt.hand_key(side, "joints")], dtype=np.int64),
                    np.asarray(a[fmt.hand_key(side, "mean")], dtype=np.float64),
                    np.asarray(a[fmt.hand_key(side, "components")], dtype=np.float64),
                )

    @property
    def dense_skin_weights(self) -> np.ndarray:
        """Dense (V, J) float32 skin-weight matrix (built on first use; for analysis and tools)."""
        dense = getattr(self, "_dense_cache", None)
        if dense is None:
            dense = np.zeros((self.num_vertices, self.num_joints), dtype=np.float32)
            rows = np.repeat(np.arange(self.num_vertices), self.skin_indices.shape[1])
            np.add.at(dense, (rows, self.skin_indices.reshape(-1)), self.skin_weights.reshape(-1))
            self._dense_cache = dense
        return dense

    @property
    def keypoint_regressor(self) -> np.ndarray | None:
        """Dense (Q, V + J) float64 regressor (built on first use; evaluation uses the sparse form)."""
        if self._kp is None:
            return None
        dense = getattr(self, "_kp_dense", None)
        if dense is None:
            rows, cols, w, joint_w = self._kp
            dense = np.zeros((self.num_keypoints, self.num_vertices + self.num_joints))
            np.add.at(dense, (rows, cols), w)
            dense[:, self.num_vertices :] = joint_w
            self._kp_dense = dense
        return dense

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> Model:
        arrays = {k: v for k, v in arrays.items() if k != "metadata"}
        return cls(arrays, metadata)

    @classmethod
    def from_file(cls, path: str | Path) -> Model:
        """Read and validate a model file; every failure is a :class:`ModelFormatError` subclass."""
        path = Path(path)
        try:
            arrays, meta = fmt.read_model_file(path)
            return cls(arrays, meta, path=path)
        except AtlasModelError:
            raise
        except Exception as exc:  # noqa: BLE001 - last resort: a file must never crash the caller
            raise ModelFormatError("<file>", f"could not be interpreted ({type(exc).__name__}: {exc})") from None

    def save(self, path: str | Path, compress: bool = True) -> None:
        fmt.write_npz(path, self.arrays, self.metadata, compress=compress)

    # ------------------------------------------------------------------ sizes and names
    @property
    def name(self) -> str:
        return str(self.metadata.get("name", ""))

    @property
    def num_vertices(self) -> int:
        return int(self.template.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.joint_parents.shape[0])

    @property
    def num_shape(self) -> int:
        return int(self.shape_basis.shape[0])

    @property
    def num_expression(self) -> int:
        return int(self._expr_offsets.size - 1)

    @property
    def num_skeleton(self) -> int:
        return int(self.skeleton_basis.shape[0])

    @property
    def num_attributes(self) -> int:
        return len(self.attribute_names)

    @property
    def num_keypoints(self) -> int:
        return len(self.keypoint_names)

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"model has no joint named {name!r}") from None

    def attribute_index(self, name: str) -> int:
        try:
            return self.attribute_names.index(name)
        except ValueError:
            raise KeyError(f"model has no skeletal attribute named {name!r}") from None

    @property
    def has_correctives(self) -> bool:
        return self.correctives is not None and not self.correctives.is_empty

    @property
    def polygons(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(sizes (P,), corner vertices (C,)) of the authored polygons (e.g. quads), or None."""
        return self._polygons

    @property
    def polygon_uvs(self) -> np.ndarray | None:
        return self._polygon_uvs

    def mirror(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(vertex, joint, attribute) mirror permutations, or None."""
        return self._mirror  # type: ignore[return-value]

    def expression_delta(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(vertex indices, (n, 3) float32 deltas) of one expression."""
        o0, o1 = self._expr_offsets[index], self._expr_offsets[index + 1]
        return self._expr_vertices[o0:o1], self._expr_deltas[o0:o1]

    def lod(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(faces, base-vertex indices (Vl,3), barycentric weights (Vl,3)) of a LOD."""
        if name not in self._lods:
            raise KeyError(f"model has no LOD named {name!r}")
        return self._lods[name]  # type: ignore[return-value]

    def lod_vertices(self, name: str, vertices: np.ndarray) -> np.ndarray:
        """Map full-resolution vertices (V, 3) onto LOD ``name`` (barycentric)."""
        _, idx, w = self.lod(name)
        return np.einsum("nk,nkc->nc", w.astype(np.float64), np.asarray(vertices, dtype=np.float64)[idx])

    def hand_pca(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(joints (n,), mean (3n,), components (c, 3n)) of a hand-pose PCA block, or None."""
        return self._hands.get(side)

    def apply_hand_pca(self, params: Params, side: str, coefficients: np.ndarray) -> Params:
        """Copy of ``params`` whose ``side`` hand joints take the pose mean + coefficients · components."""
        block = self.hand_pca(side)
        if block is None:
            raise KeyError(f"model has no hand_pca_{side} block")
        joints, mean, comps = block
        c = np.asarray(coefficients, dtype=np.float64)
        out = Params.coerce(params).resolved(self)
        out.pose[joints] = (mean + c @ comps[: c.size]).reshape(-1, 3)
        return out

    # ------------------------------------------------------------------ presets and sampling
    @property
    def presets(self) -> dict[str, Params]:
        """Named presets (name -> Params with skeleton/shape latents and attribute offsets)."""
        out: dict[str, Params] = {}
        if "preset_skeleton" not in self.arrays:
            return out
        attrs = self.arrays.get("preset_attributes")
        for i, name in enumerate(self.preset_names):
            out[name] = Params(
                skeleton=np.asarray(self.arrays["preset_skeleton"][i], dtype=np.float64),
                shape=np.asarray(self.arrays["preset_shape"][i], dtype=np.float64),
                skeletal_attributes=(
                    np.zeros(self.num_attributes) if attrs is None else np.asarray(attrs[i], dtype=np.float64)
                ),
            )
        return out

    def sample_params(self, seed: int | None = None, temperature: float = 1.0) -> Params:
        """Draw a random identity (skeleton + shape latents) from the model's joint Gaussian prior.

        ``z = mean + temperature · L n`` with ``n = default_rng(seed).standard_normal(K + S)`` and ``L`` the
        Cholesky factor of the prior covariance (:meth:`prior_factor`). Portable: the same seed gives the same
        body on every CPU (to ~1e-12 in the latents). An eigen- or SVD-based factor (what
        ``Generator.multivariate_normal`` uses) is not: each eigenvector's sign is arbitrary and BLAS kernels
        resolve it differently, so the same seed gave different bodies on different machines.
        """
        rng = np.random.default_rng(seed)
        K, S = self.num_skeleton, self.num_shape
        n = rng.standard_normal(K + S)
        factor = self.prior_factor()
        if factor is None:
            z = temperature * n
        else:
            z = np.asarray(self.arrays["prior_mean"], dtype=np.float64) + temperature * (factor @ n)
        return Params(skeleton=z[:K], shape=z[K:])

    def prior_factor(self) -> np.ndarray | None:
        """Lower-triangular L with ``L Lᵀ = prior_covariance`` (None when the model has no prior block).

        The Cholesky factor is unique for a positive-definite covariance, so it leaves no sign or rotation for a
        BLAS kernel to choose. A covariance that is only positive semi-definite (a latent that never varies, or
        rounding of an exactly singular matrix) has no Cholesky factor; it is factored after adding the smallest
        ``jitter = 1e-12 · mean(diag) · 10^k`` (k = 0..6) that succeeds — still unique, and a change of the
        covariance far below its sampling noise. A matrix that needs more is not a covariance: ModelFormatError.
        """
        cached = getattr(self, "_prior_factor_cache", None)
        if cached is not None or "prior_covariance" not in self.arrays:
            return cached
        cov = np.asarray(self.arrays["prior_covariance"], dtype=np.float64)
        cov = 0.5 * (cov + cov.T)
        base = float(np.mean(np.abs(np.diag(cov)))) or 1.0
        for k in range(-1, 7):
            jitter = 0.0 if k < 0 else 1e-12 * base * 10.0**k
            try:
                factor = np.linalg.cholesky(cov + jitter * np.eye(cov.shape[0]))
            except np.linalg.LinAlgError:
                continue
            if np.isfinite(factor).all():
                self._prior_factor_cache = factor
                return factor
        raise ModelFormatError("prior_covariance", "is not positive semi-definite (no Cholesky factor)")

    # ------------------------------------------------------------------ evaluation
    # The public methods take Params or a dict and check it (Params.resolved); the ``_..._of`` versions take
    # parameters this model has just resolved, so Model.forward checks its input once, not four times.
    def skeletal_attributes(self, params: Params | dict) -> np.ndarray:
        """ℓ = ℓ̄ + Σ β^k_n K_n + ℓ_direct, shape (A,)."""
        return self._attributes_of(Params.coerce(params).resolved(self))

    def _attributes_of(self, p: Params) -> np.ndarray:
        return self.skeleton_mean + p.skeleton @ self.skeleton_basis + p.skeletal_attributes

    def local_skeleton(self, attributes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Attribute effect per joint: (translation (J, 3) in the parent frame, log2 scale (J,))."""
        ell = np.asarray(attributes, dtype=np.float64)
        return (self.attribute_translation @ ell).reshape(-1, 3), self.attribute_scale @ ell

    def skeleton(self, params: Params | dict, attributes: np.ndarray | None = None) -> SkeletonState:
        """Posed world skeleton (including the global transform)."""
        return self._skeleton_of(Params.coerce(params).resolved(self), attributes)

    def _skeleton_of(self, p: Params, attributes: np.ndarray | None = None) -> SkeletonState:
        ell = self._attributes_of(p) if attributes is None else attributes
        dt, log2s = self.local_skeleton(ell)
        rot = self.prerotation_matrices @ euler_xyz_to_matrix(p.pose)
        return forward_kinematics(
            self.joint_parents,
            self.joint_offsets + dt,
            rot,
            np.exp2(log2s),
            euler_xyz_to_matrix(p.global_rotation),
            p.global_translation,
            levels=self._levels,
        )

    def rest_surface(self, params: Params | dict, correctives: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """X̃ (V, 3) float32 in the template frame, and the corrective offsets (or None)."""
        return self._rest_surface_of(Params.coerce(params).resolved(self), correctives)

    def _rest_surface_of(self, p: Params, correctives: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        x = self.template.copy()
        if self.num_shape and p.shape.any():
            nz = np.nonzero(p.shape)[0]
            if nz.size == self.num_shape:
                x += np.tensordot(p.shape.astype(np.float32), self.shape_basis, axes=(0, 0))
            else:
                x += np.tensordot(p.shape[nz].astype(np.float32), self.shape_basis[nz], axes=(0, 0))
        for m in np.nonzero(p.expression)[0]:
            verts, deltas = self.expression_delta(int(m))
            x[verts] += np.float32(p.expression[m]) * deltas
        delta = None
        if correctives and self.correctives is not None:
            delta = self.correctives.evaluate(p.pose)
            x += delta.astype(np.float32)
        return x, delta

    def skin(self, rest_vertices: np.ndarray, state: SkeletonState) -> np.ndarray:
        return linear_blend_skinning(rest_vertices, skin_matrices(state.matrices, self.inverse_bind), self._skin_slots)

    def regress_keypoints(self, vertices: np.ndarray, joint_positions: np.ndarray) -> np.ndarray | None:
        if self._kp is None:
            return None
        rows, cols, w, joint_w = self._kp
        x = np.asarray(vertices, dtype=np.float64)[cols] * w[:, None]
        Q = self.num_keypoints
        on_vertices = np.stack([np.bincount(rows, weights=x[:, c], minlength=Q) for c in range(3)], axis=1)
        return on_vertices + joint_w @ joint_positions

    def forward(self, params: Params | dict | None = None, correctives: bool = True) -> Output:
        """Evaluate the posed, shaped body. ``correctives=False`` skips the pose correctives.

        ``params``: :class:`Params`, a dict of its fields, or None (zeros); anything malformed or non-finite
        raises :class:`ParamsError` naming the field. Inside the documented ranges (``params.RANGES``) the
        result is finite for every combination; a finite value far outside them that overflows raises
        ParamsError instead of returning a NaN/inf body.
        """
        p = Params.coerce(params, allow_none=True).resolved(self)
        ell = self._attributes_of(p)
        state = self._skeleton_of(p, ell)
        rest, delta = self._rest_surface_of(p, correctives)
        verts = self.skin(rest, state)
        if not (np.isfinite(verts).all() and np.isfinite(state.matrices).all()):
            outside = p.outside_ranges()
            raise ParamsError(
                "these parameters give a non-finite body: "
                + ("; ".join(outside) if outside else "no value is outside the documented ranges (a model defect)"),
                outside[0].split(" ")[0] if outside else None,
            )
        return Output(
            vertices=verts,
            joint_matrices=state.matrices,
            keypoints=self.regress_keypoints(verts, state.translations),
            rest_vertices=rest,
            correctives=delta,
            skeleton=state,
            attributes=ell,
        )

    def end_site_positions(self, state: SkeletonState) -> np.ndarray:
        """World positions (Y, 3) of the end sites for a skeleton state."""
        p = self.end_site_parents
        return state.translations[p] + state.scales[p, None] * np.einsum(
            "nij,nj->ni", state.rotations[p], self.end_site_offsets
        )

    def rest_joint_matrices_for(self, params: Params | dict) -> np.ndarray:
        """World matrices of the shaped skeleton with zero pose and no global transform."""
        p = Params.coerce(params).resolved(self)
        p.pose[:] = 0.0
        p.global_rotation[:] = 0.0
        p.global_translation[:] = 0.0
        return self._skeleton_of(p).matrices

    def __repr__(self) -> str:
        return (
            f"<ATLAS Model {self.name!r}: V={self.num_vertices} J={self.num_joints} S={self.num_shape} "
            f"E={self.num_expression} K={self.num_skeleton} A={self.num_attributes}"
            f"{' correctives' if self.has_correctives else ''}>"
        )


# ---------------------------------------------------------------------- loading with a cache
_CACHE = caches.cache("models", caches.Lifetime.MODEL, "loaded models by (resolved path, mtime_ns, size)")
_CACHE_LOCK = threading.Lock()


def load_model(path: str | Path | None = None, cache: bool = True) -> Model:
    """Load a model file (``None`` = the built-in default body). Cached by path, mtime and size."""
    if path is None:
        path = default_model_path()
        if not path.is_file():
            raise DefaultModelMissingError(
                f"the built-in default model is not installed ({path}); build it with "
                "'python tools/build_default_model.py' or pass the path of an ATLAS model file"
            )
    try:
        path = Path(path).resolve()
    except (OSError, RuntimeError, ValueError) as exc:  # RuntimeError: a symlink loop (3.11); ValueError: NUL
        raise FileReadError("<file>", f"cannot resolve {path}: {exc}") from None
    if not cache:
        return Model.from_file(path)
    try:
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
    except OSError:
        return Model.from_file(path)  # raises the typed "no such file" error
    with _CACHE_LOCK:
        model = _CACHE.get(key)
    if model is None:
        model = Model.from_file(path)
        with _CACHE_LOCK:
            _CACHE[key] = model
    return model
