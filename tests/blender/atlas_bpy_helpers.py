"""Helpers shared by the Blender tests (a uniquely named module: ``conftest`` is not importable
reliably when several test folders have one)."""

import numpy as np

from atlas_addon.core import Params


def random_params(model, rng, pose_scale=0.4) -> Params:
    """Random parameters covering every field (within the property ranges)."""
    return Params(
        shape=rng.normal(0, 1.5, model.num_shape),
        expression=rng.uniform(-0.2, 1.2, model.num_expression),
        skeleton=rng.normal(0, 1.2, model.num_skeleton),
        skeletal_attributes=rng.normal(0, 0.12, model.num_attributes),
        pose=rng.normal(0, pose_scale, (model.num_joints, 3)),
        global_rotation=rng.normal(0, 0.6, 3),
        global_translation=rng.normal(0, 1.0, 3),
    )


def read_vertex_weights(obj) -> np.ndarray:
    """Dense (V, G) float32 deform weights (per-vertex loop: Blender has no bulk access to vertex
    group weights; test-only, never in the add-on)."""
    me = obj.data
    out = np.zeros((len(me.vertices), len(obj.vertex_groups)), dtype=np.float32)
    for v in me.vertices:
        for g in v.groups:
            out[v.index, g.group] = g.weight
    return out
