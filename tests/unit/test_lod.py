"""Levels of detail as data (core.lod): mapped template/keys/correctives, blended skin, UVs (bpy-free)."""

import numpy as np
import pytest

from atlas_addon.core import lod as L
from atlas_addon.core.skinning import skin_matrices


def _lbs(model, lod, rest, state):
    dense = np.zeros((lod.num_vertices, model.num_joints))
    for j, (v, w) in enumerate(lod.skin):
        dense[v, j] = w
    M = skin_matrices(state.matrices, model.inverse_bind)
    per_joint = np.einsum("jab,nb->nja", M[:, :3, :3], rest) + M[None, :, :3, 3]
    return np.einsum("nj,nja->na", dense, per_joint)


def test_full_is_the_model_mesh(any_model):
    full = L.lod_mesh(any_model, None)
    assert full is L.lod_mesh(any_model, "full") and full.name == L.FULL and full.index is None
    np.testing.assert_array_equal(full.template, any_model.template)
    assert full.num_vertices == any_model.num_vertices
    with pytest.raises(ValueError, match="no level of detail"):
        L.lod_mesh(any_model, "ultra")


def test_lods_map_linear_data_exactly_and_skin_closely(any_model):
    rng = np.random.default_rng(0)
    lo = np.asarray(any_model.arrays["pose_limit_min"], dtype=np.float64)
    hi = np.asarray(any_model.arrays["pose_limit_max"], dtype=np.float64)
    for name in any_model.lod_names:
        lod = L.lod_mesh(any_model, name)
        n = lod.num_vertices
        assert lod.template.shape == (n, 3) and lod.corners.size == lod.sizes.sum() and lod.corners.max() < n
        # skin: every vertex's weights sum to 1 with at most 8 influences
        total = np.zeros(n)
        count = np.zeros(n, dtype=int)
        for v, w in lod.skin:
            total[v] += w
            count[v] += 1
        np.testing.assert_allclose(total, 1.0, atol=1e-5)
        assert count.max() <= L.MAX_INFLUENCES
        exact = bool(np.all(lod.weights.max(axis=1) > 1 - 1e-6))
        errs = []
        for k in range(3):
            p = any_model.sample_params(k).resolved(any_model)
            p.pose = np.clip(rng.normal(0, 0.4, p.pose.shape), lo, hi)
            p.pose[:2] = 0.0
            out = any_model.forward(p, correctives=True)
            rest = lod.map(out.rest_vertices.astype(np.float64))
            # linear data map exactly: the LOD template + mapped shape keys == mapped rest surface
            no_corr = any_model.rest_surface(p, correctives=False)[0].astype(np.float64)
            ref = lod.template.astype(np.float64) + lod.map(no_corr - any_model.template)
            np.testing.assert_allclose(lod.map(no_corr), ref, atol=2e-6)
            np.testing.assert_allclose(
                lod.map(out.correctives), lod.map(out.rest_vertices - no_corr), atol=1e-5
            )  # corrective offsets map like positions
            got = _lbs(any_model, lod, rest, out.skeleton)
            errs.append(np.linalg.norm(got - lod.map(out.vertices.astype(np.float64)), axis=1))
        e = np.concatenate(errs)
        if exact:  # a vertex subset: the LOD is the full body at those vertices
            assert e.max() < 1e-6, name
        else:  # blended skin weights: second-order differences only
            assert e.max() < 0.006 and e.mean() < 3e-4, (name, e.max(), e.mean())


def test_lod_uvs(any_model):
    if any_model.polygon_uvs is None:
        pytest.skip("no UVs")
    _sizes, corners = any_model.polygons
    uvs = np.asarray(any_model.polygon_uvs)
    for name in any_model.lod_names:
        lod = L.lod_mesh(any_model, name)
        assert lod.uvs.shape == (lod.corners.size, 2) and np.isfinite(lod.uvs).all()
        if np.all(lod.weights.max(axis=1) > 1 - 1e-6):
            # a vertex subset: every corner's UV is one of its vertex's UVs in the full mesh, and
            # (almost) every triangle stays inside one full polygon's UVs (no seam stretching)
            src = lod.index[:, 0][lod.corners]
            full = {}
            for v, uv in zip(corners.tolist(), uvs):
                full.setdefault(v, []).append(uv)
            for v, uv in zip(src[:500].tolist(), lod.uvs[:500]):
                assert min(np.abs(np.asarray(full[v]) - uv).max(axis=1)) < 1e-6
            tri = lod.uvs.reshape(-1, 3, 2)
            long = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1) > 0.1
            assert long.sum() <= max(5, 0.001 * long.size), long.sum()


def test_map_offsets_dtype():
    idx = np.array([[0, 1, 2]])
    w = np.array([[0.5, 0.25, 0.25]])
    x = np.arange(9, dtype=np.float32).reshape(3, 3)
    out = L.map_offsets(idx, w, x)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out[0], 0.5 * x[0] + 0.25 * x[1] + 0.25 * x[2])
