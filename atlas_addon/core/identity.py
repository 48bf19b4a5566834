"""The identity plan: how a character's identity reaches Blender outside the per-pose path (no bpy).

Measured facts that decide the layout (bpy 5.0.1, default body; ``benchmarks/rig_speed.py`` and
docs/rig.md, "Evaluation path"):

* Blender re-runs **every driver of a datablock** as soon as one of its drivers reads an ID that a
  pose change touches. A pose change (an RNA edit, a transform, a played frame) re-evaluates the
  armature *object* and its *armature datablock* as a whole, so a driver anywhere that reads the
  rig's parameters (``Object.atlas``) or its armature datablock re-runs on every pose change, with
  everything downstream of it: the Key's drivers, then the blend of every non-zero shape key.
* Blender caches nothing inside a modifier stack: the posed body re-blends its shape keys on every
  evaluation, before its Armature modifier.
* A shaped rest skeleton (edit bones rebuilt from the identity) cannot reproduce ``Model.forward``:
  the model skins the template surface with the template inverse bind, and linear blend skinning
  does not commute with re-binding (measured: 8 mm on random poses of the default presets).

So the identity is applied where pose changes do not reach, and only when it changes:

* **surface shape and expressions** are mirrored into array custom properties of the body's Key
  (:data:`MIRROR_PROPERTIES`), which the shape-key drivers read (a driver on the Key reading the Key
  is not re-run by pose changes). The shape keys are blended on a hidden **identity stage**: an
  object sharing the body's mesh (so its Key) without modifiers, whose evaluation Blender keeps
  until the Key changes; the body reads the stage's evaluated surface through a Geometry Nodes
  *Object Info* modifier and evaluates only the Basis itself (``show_only_shape_key``).
* **skeleton latents and skeletal attributes** become static pose-bone location/scale values
  (:class:`BoneChannels`), written when they change, instead of drivers the pose re-runs: the
  armature rest stays the template skeleton, which is what makes the deform exact.

A linked duplicate (Alt+D) shares the body's mesh: it recognises the original's mesh through the
identity stage pointer it copied (:func:`atlas_addon.character.key_owner`) and never writes into
the original's mirror.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import caches
from .kinds import ParamGroup

__all__ = [
    "LEGACY_KEY_PROPERTIES",
    "MIRROR_PROPERTIES",
    "RIG_VERSION",
    "BoneChannels",
    "bone_channels",
    "mirror_path",
    "plan_bone_channels",
]

#: ``Object.atlas.rig_version`` of characters built by this code. 1 = drivers on the pose bones and
#: level-1 attribute drivers on the Key, shape keys blended on the body (files before issue 13).
RIG_VERSION = 2

#: Key custom properties the shape-key drivers read: the identity the body shows (applied values)
MIRROR_PROPERTIES = {
    ParamGroup.SHAPE: "atlas_shape",
    ParamGroup.EXPRESSION: "atlas_expression",
}
#: Key custom properties of version-1 characters (level-1 attribute values, partial sums), removed by migration
LEGACY_KEY_PROPERTIES = ("atlas_attributes", "atlas_partial_")


def mirror_path(group: ParamGroup | str, index: int) -> str:
    """Driver-variable path (on the Key) of parameter ``index`` of ``group``'s mirror."""
    return f'["{MIRROR_PROPERTIES[ParamGroup(group)]}"][{int(index)}]'


@dataclass(frozen=True)
class BoneChannels:
    """Pose-bone location and scale of every joint as linear maps of the skeletal attributes ℓ.

    Blender evaluates ``pose(j) = pose(p) · rest(p)⁻¹ · rest(j) · T(loc) · R · S`` and the core
    ``world(j) = world(p) · T(offset_j + t_attr(j)) · PreRot_j · R(θ) · S(2^σ)``; with the template
    rest they agree when ``loc_j = PreRot_jᵀ · t_attr(j)`` and ``S_j = 2^σ_j`` (``inherit_scale``
    FULL). Only channels some attribute reaches are *planned* (``location_mask``, ``scale_mask``):
    the others (e.g. an unattributed root's location) stay the user's.
    """

    location_map: np.ndarray  # (J, 3, A): loc_j = location_map[j] @ ℓ
    location_mask: np.ndarray  # (J, 3) bool: planned location channels
    log2_scale_map: np.ndarray  # (J, A): log2 s_j = log2_scale_map[j] @ ℓ
    scale_mask: np.ndarray  # (J,) bool: planned scale channels (all three axes)
    skeleton_mean: np.ndarray  # (A,)
    skeleton_basis: np.ndarray  # (K, A)

    @property
    def num_joints(self) -> int:
        return int(self.location_mask.shape[0])

    def attributes(self, skeleton: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """ℓ = ℓ̄ + Σ_k β_k B_k + ℓ_direct (exactly :meth:`Model.skeletal_attributes`)."""
        beta = np.asarray(skeleton, dtype=np.float64).reshape(-1)
        ell = self.skeleton_mean + (beta @ self.skeleton_basis if beta.size else 0.0)
        return ell + np.asarray(offsets, dtype=np.float64).reshape(-1)

    def channels(self, skeleton: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(location (J, 3), scale (J,)) in joint order for skeleton latents and attribute offsets.
        Unplanned channels come out as 0 (location) and 1 (scale)."""
        ell = self.attributes(skeleton, offsets)
        loc = self.location_map @ ell
        loc[~self.location_mask] = 0.0
        scale = np.exp2(self.log2_scale_map @ ell)
        scale[~self.scale_mask] = 1.0
        return loc, scale


_ZERO = 1e-12


def plan_bone_channels(model) -> BoneChannels:
    """The :class:`BoneChannels` of a model (coefficients below 1e-12 are not planned)."""
    J, A, K = model.num_joints, model.num_attributes, model.num_skeleton
    trans = np.asarray(model.attribute_translation, dtype=np.float64).reshape(J, 3, A)
    prerot = np.asarray(model.prerotation_matrices, dtype=np.float64)
    loc_map = np.einsum("jba,jbn->jan", prerot, trans)  # PreRotᵀ · attribute translation
    loc_map[np.abs(loc_map) <= _ZERO] = 0.0
    scale_map = np.asarray(model.attribute_scale, dtype=np.float64).reshape(J, A).copy()
    scale_map[np.abs(scale_map) <= _ZERO] = 0.0
    return BoneChannels(
        location_map=loc_map,
        location_mask=np.any(loc_map != 0.0, axis=2),
        log2_scale_map=scale_map,
        scale_mask=np.any(scale_map != 0.0, axis=1),
        skeleton_mean=np.asarray(model.skeleton_mean, dtype=np.float64).reshape(A),
        skeleton_basis=np.asarray(model.skeleton_basis, dtype=np.float64).reshape(K, A),
    )


_BONE_CHANNELS = caches.model_cache("bone_channels", "the BoneChannels plan of each model")


def bone_channels(model) -> BoneChannels:
    """:func:`plan_bone_channels` of a model, cached per model object."""
    plan = _BONE_CHANNELS.get(model)
    if plan is None:
        plan = _BONE_CHANNELS[model] = plan_bone_channels(model)
    return plan
