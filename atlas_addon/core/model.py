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
from .errors import AtlasModelError, DefaultModelMissingError, ModelFormatError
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
    """An ATLAS-format body model. Construct with :func:`load_model` or :meth:`from_arrays`."""

    def __init__(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any], path: Path | None = None):
        fmt.validate({**arrays, "metadata": fmt.metadata_array(metadata)}, metadata)
        self.path = path
        self.metadata = metadata
        self.arrays = arrays
        a = arrays
        self.template = np.ascontiguousarray(a["template"], dtype=np.float32)
        self.faces = np.ascontiguousarray(a["faces"], dtype=np.int32)
        self.joint_names: list[str] = list(metadata["joint_names"])
        self.joint_parents = np.asarray(a["joint_parents"], dtype=np.int64)
        self.joint_offsets = np.asarray(a["joint_offsets"], dtype=np.float64)
        q = np.asarray(a["joint_prerotations"], dtype=np.float64)
        self.joint_prerotations = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.prerotation_matrices = quat_xyzw_to_matrix(self.joint_prerotations)
        self.attribute_names: list[str] = list(metadata["attribute_names"])
        self.attribute_kinds: list[str] = list(metadata["attribute_kinds"])
        self.attribute_groups: list[str] = list(metadata.get("attribute_groups", ["" for _ in self.attribute_names]))
        self.skin_indices = np.asarray(a["skin_indices"], dtype=np.int64)
        self.skin_weights = np.asarray(a["skin_weights"], dtype=np.float32)
        self.shape_basis = np.ascontiguousarray(a["shape_basis"], dtype=np.float32)
        self.skeleton_mean = np.asarray(a["skeleton_mean"], dtype=np.float64)
        self.skeleton_basis = np.asarray(a["skeleton_basis"], dtype=np.float64)
        self._levels = depth_levels(self.joint_parents)
        J, A = self.num_joints, self.num_attributes
        # dense attribute transforms: translation (J*3, A), log2 scale (J, A)
        tj = np.asarray(a["attribute_translation_joints"], dtype=np.int64)
        ta = np.asarray(a["attribute_translation_attributes"], dtype=np.int64)
        tv = np.asarray(a["attribute_translation_vectors"], dtype=np.float64)
        self.attribute_translation = np.zeros((J, 3, A))
        np.add.at(self.attribute_translation, (tj, slice(None), ta), tv)  # type: ignore[arg-type]  # numpy stubs: no slice in an index tuple
        self.attribute_translation = self.attribute_translation.reshape(J * 3, A)
        self.attribute_scale = np.zeros((J, A))
        np.add.at(
            self.attribute_scale,
            (
                np.asarray(a["attribute_scale_joints"], dtype=np.int64),
                np.asarray(a["attribute_scale_attributes"], dtype=np.int64),
            ),
            np.asarray(a["attribute_scale_weights"], dtype=np.float64),
        )
        # expressions (sparse, float32)
        self.expression_names: list[str] = list(metadata.get("expression_names", []))
        if "expression_offsets" in a:
            self._expr_offsets = np.asarray(a["expression_offsets"], dtype=np.int64)
            self._expr_vertices = np.asarray(a["expression_vertices"], dtype=np.int64)
            self._expr_deltas = np.asarray(a["expression_deltas"], dtype=np.float32)
        else:
            self._expr_offsets = np.zeros(1, dtype=np.int64)
            self._expr_vertices = np.zeros(0, dtype=np.int64)
            self._expr_deltas = np.zeros((0, 3), dtype=np.float32)
        # rest skeleton and inverse bind (paper eq. 6: inverse of T(θ̄, t̄, 0, 0, 0))
        self.rest = forward_kinematics(
            self.joint_parents, self.joint_offsets, self.prerotation_matrices, np.ones(J), levels=self._levels
        )
        self.joint_rest_matrices = self.rest.matrices
        self.inverse_bind = np.linalg.inv(self.joint_rest_matrices)
        self._skin_slots = SkinSlots(self.skin_indices, self.skin_weights)
        self.correctives = CorrectiveNetwork.from_arrays(a, self.num_vertices)
        # keypoints
        self.keypoint_names: list[str] = list(metadata.get("keypoint_names", []))
        self.keypoint_regressor: np.ndarray | None = None
        if "keypoint_indices" in a:
            kp = np.zeros((len(self.keypoint_names), self.num_vertices + J))
            ki = np.asarray(a["keypoint_indices"], dtype=np.int64)
            np.add.at(kp, (ki[0], ki[1]), np.asarray(a["keypoint_weights"], dtype=np.float64))
            self.keypoint_regressor = kp
            used = np.nonzero(np.any(kp[:, : self.num_vertices] != 0, axis=0))[0]
            self._kp_vertex_cols = used
            self._kp_vertex_weights = np.ascontiguousarray(kp[:, used], dtype=np.float32)
            self._kp_joint_weights = kp[:, self.num_vertices :]
        self.end_site_names: list[str] = list(metadata.get("end_site_names", []))
        self.end_site_parents = np.asarray(a.get("end_site_parents", np.zeros(0)), dtype=np.int64)
        self.end_site_offsets = np.asarray(a.get("end_site_offsets", np.zeros((0, 3))), dtype=np.float64)
        self.preset_names: list[str] = list(metadata.get("preset_names", []))
        self.lod_names: list[str] = list(metadata.get("lod_names", []))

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

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> Model:
        arrays = {k: v for k, v in arrays.items() if k != "metadata"}
        return cls(arrays, metadata)

    @classmethod
    def from_file(cls, path: str | Path) -> Model:
        path = Path(path)
        arrays = fmt.read_npz(path)
        meta = fmt.parse_metadata(arrays)
        try:
            fmt.validate(arrays, meta)
            arrays.pop("metadata")
            return cls(arrays, meta, path=path)
        except AtlasModelError:
            raise
        except Exception as exc:  # noqa: BLE001 - defensive: a file must never crash the caller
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
        if "polygon_sizes" not in self.arrays:
            return None
        return (
            np.asarray(self.arrays["polygon_sizes"], dtype=np.int32),
            np.asarray(self.arrays["polygon_vertices"], dtype=np.int32),
        )

    @property
    def polygon_uvs(self) -> np.ndarray | None:
        uv = self.arrays.get("polygon_uvs")
        return None if uv is None else np.asarray(uv, dtype=np.float32)

    def mirror(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(vertex, joint, attribute) mirror permutations, or None."""
        if "vertex_mirror" not in self.arrays:
            return None
        return tuple(
            np.asarray(self.arrays[k], dtype=np.int64) for k in ("vertex_mirror", "joint_mirror", "attribute_mirror")
        )  # type: ignore[return-value]

    def expression_delta(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(vertex indices, (n, 3) float32 deltas) of one expression."""
        o0, o1 = self._expr_offsets[index], self._expr_offsets[index + 1]
        return self._expr_vertices[o0:o1], self._expr_deltas[o0:o1]

    def lod(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(faces, base-vertex indices (Vl,3), barycentric weights (Vl,3)) of a LOD."""
        if name not in self.lod_names:
            raise KeyError(f"model has no LOD named {name!r}")
        return tuple(np.asarray(self.arrays[fmt.lod_key(name, k)]) for k in ("faces", "vertices", "weights"))  # type: ignore[return-value]

    def lod_vertices(self, name: str, vertices: np.ndarray) -> np.ndarray:
        """Map full-resolution vertices (V, 3) onto LOD ``name`` (barycentric)."""
        _, idx, w = self.lod(name)
        return np.einsum("nk,nkc->nc", w.astype(np.float64), np.asarray(vertices, dtype=np.float64)[idx])

    def hand_pca(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(joints (n,), mean (3n,), components (c, 3n)) of a hand-pose PCA block, or None."""
        k = fmt.hand_key(side, "joints")
        if k not in self.arrays:
            return None
        return (
            np.asarray(self.arrays[k], dtype=np.int64),
            np.asarray(self.arrays[fmt.hand_key(side, "mean")], dtype=np.float64),
            np.asarray(self.arrays[fmt.hand_key(side, "components")], dtype=np.float64),
        )

    def apply_hand_pca(self, params: Params, side: str, coefficients: np.ndarray) -> Params:
        """Copy of ``params`` whose ``side`` hand joints take the pose mean + coefficients · components."""
        block = self.hand_pca(side)
        if block is None:
            raise KeyError(f"model has no hand_pca_{side} block")
        joints, mean, comps = block
        c = np.asarray(coefficients, dtype=np.float64)
        out = params.resolved(self)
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
        """Draw a random identity (skeleton + shape latents) from the model's joint Gaussian prior."""
        rng = np.random.default_rng(seed)
        K, S = self.num_skeleton, self.num_shape
        if "prior_mean" in self.arrays:
            mean = np.asarray(self.arrays["prior_mean"], dtype=np.float64)
            cov = np.asarray(self.arrays["prior_covariance"], dtype=np.float64)
            w, v = np.linalg.eigh(cov)
            chol = v * np.sqrt(np.clip(w, 0.0, None))
            z = mean + temperature * (chol @ rng.standard_normal(K + S))
        else:
            z = temperature * rng.standard_normal(K + S)
        return Params(skeleton=z[:K], shape=z[K:])

    # ------------------------------------------------------------------ evaluation
    def skeletal_attributes(self, params: Params) -> np.ndarray:
        """ℓ = ℓ̄ + Σ β^k_n K_n + ℓ_direct, shape (A,)."""
        p = params.resolved(self)
        return self.skeleton_mean + p.skeleton @ self.skeleton_basis + p.skeletal_attributes

    def local_skeleton(self, attributes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Attribute effect per joint: (translation (J, 3) in the parent frame, log2 scale (J,))."""
        ell = np.asarray(attributes, dtype=np.float64)
        return (self.attribute_translation @ ell).reshape(-1, 3), self.attribute_scale @ ell

    def skeleton(self, params: Params, attributes: np.ndarray | None = None) -> SkeletonState:
        """Posed world skeleton (including the global transform)."""
        p = params.resolved(self)
        ell = self.skeletal_attributes(p) if attributes is None else attributes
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

    def rest_surface(self, params: Params, correctives: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """X̃ (V, 3) float32 in the template frame, and the corrective offsets (or None)."""
        p = params.resolved(self)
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
        if self.keypoint_regressor is None:
            return None
        gathered = np.take(np.asarray(vertices, dtype=np.float32), self._kp_vertex_cols, axis=0)
        return (self._kp_vertex_weights @ gathered).astype(np.float64) + self._kp_joint_weights @ joint_positions

    def forward(self, params: Params | None = None, correctives: bool = True) -> Output:
        """Evaluate the posed, shaped body. ``correctives=False`` skips the pose correctives."""
        p = (params or Params()).resolved(self)
        ell = self.skeletal_attributes(p)
        state = self.skeleton(p, ell)
        rest, delta = self.rest_surface(p, correctives)
        verts = self.skin(rest, state)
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

    def rest_joint_matrices_for(self, params: Params) -> np.ndarray:
        """World matrices of the shaped skeleton with zero pose and no global transform."""
        p = params.resolved(self)
        p.pose[:] = 0.0
        p.global_rotation[:] = 0.0
        p.global_translation[:] = 0.0
        return self.skeleton(p).matrices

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
    path = Path(path).resolve()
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
