"""The default-body build pipeline (tools/build_default_model.py, tools/mh/*).

What the rebuild tests prove (byte identity is a same-machine property only; across CPUs numpy's
BLAS rounds differently, so a rebuild is compared with the committed file by the rules of
``tools.mh.equivalence``: integer/string arrays and metadata exactly, floats within tolerances derived
from their scale, eigen-bases up to sign/subspace, and the forward pass)
----------------------------------------------------------------------------------------------------
* ``test_build_is_deterministic``: two builds in one process give byte-identical arrays (metadata
  differs only in the build date).
* ``test_reduced_rebuild_matches_committed``: a reduced build (the first 120 of the committed build's
  1,000 training bodies) reproduces every sample-independent array of the committed file (integer arrays
  exactly, float arrays to 2 float32 ulps of their scale); the sample-dependent arrays (template, rest
  skeleton, bases) agree within the sampling noise of 120 vs 1,000 bodies and the reduced PCA spans the
  committed bases' leading subspace.
* ``test_full_rebuild_matches_committed`` (``ATLAS_FULL_REBUILD=1``, on in ``scripts/test.sh``, ~1-2 min):
  the full build is equivalent to the committed file: every array by its rule, the metadata, the forward
  pass on random parameters and presets to 1e-6 m (vertices, joints, keypoints, correctives on; plus the
  float16 ulps of the shape basis where shape latents are set), and the provenance's
  ``exact_content_sha256``. ``corrective_*`` is trained later by another tool and taken from the committed
  file for the forward comparison.

All of these need the anny wheel (env ATLAS_ANNY_WHEEL, .cache/anny, /tmp/anny or pip download).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import tools.build_default_model as B
from atlas_addon.core import Params, load_model
from atlas_addon.core import model_format as fmt
from atlas_addon.core.model import default_model_path
from tools.mh import equivalence as EQ
from tools.mh import evaluation as EV
from tools.mh import fitting as FT
from tools.mh import macros as MC
from tools.mh import skeleton as SK

SAMPLE_INDEPENDENT = (
    "faces",
    "polygon_sizes",
    "polygon_vertices",
    "polygon_uvs",
    "skin_indices",
    "skin_weights",
    "expression_offsets",
    "expression_vertices",
    "expression_deltas",
    "keypoint_indices",
    "keypoint_weights",
    "vertex_mirror",
    "joint_mirror",
    "attribute_mirror",
    "joint_parents",
    "pose_limit_min",
    "pose_limit_max",
    "attribute_translation_joints",
    "attribute_translation_attributes",
    "attribute_scale_joints",
    "attribute_scale_attributes",
    "attribute_scale_weights",
    "end_site_parents",
    "skeleton_mean",
)


@pytest.fixture(scope="module")
def wheel_path():
    from tools.report_default_model import find_wheel

    path = find_wheel(download=True)
    if path is None:
        pytest.skip("anny wheel not available (set ATLAS_ANNY_WHEEL)")
    return path


@pytest.fixture(scope="module")
def wheel(wheel_path):
    from tools.mh.wheel import Wheel

    return Wheel(wheel_path)


@pytest.fixture(scope="module")
def reduced(wheel_path):
    arrays, meta, _diag = B.build(wheel_path, B.BuildConfig(train=120), log=lambda *a: None)
    return arrays, meta


@pytest.fixture(scope="module")
def committed():
    return fmt.read_npz(default_model_path())


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ------------------------------------------------------------------------------------------------ reading
def test_wheel_reader(wheel):
    obj = wheel.base_obj()
    assert obj.vertices.shape == (19158, 3) and obj.uvs.shape == (21334, 2) and len(obj.face_vertices) == 18486
    assert sum(g == "body" for g in obj.face_groups) == 13378
    kp = wheel.torch_load("anny/data/keypoints/coco.pth")  # torch-free
    assert len(kp) == 23 and all(np.isclose(v.sum(), 1.0, atol=1e-5) and v.shape == (19158,) for v in kp.values())
    assert len(wheel.faceunit_names()) == 52
    idx, d = wheel.target("macrodetails/height/female-young-averagemuscle-averageweight-maxheight")
    assert idx.size > 19000 and d.shape == (idx.size, 3)
    m = wheel.mirror_pairs()
    assert np.array_equal(m[m], np.arange(m.size))


def test_macro_rule_reproduces_mpfb_heights(wheel):
    from tools.mh import assets as AS

    factory = B.BodyFactory(wheel, AS.load_assets(wheel))
    X, P = factory([MC.Macro(gender=0.0), MC.Macro(gender=1.0), MC.Macro()])
    h = [EV.body_height(x) for x in X]
    assert abs(h[0] - 1.590) < 0.001 and abs(h[1] - 1.730) < 0.001 and abs(h[2] - 1.659) < 0.001
    assert np.abs(X[:, :13380, 2].min(axis=1)).max() < 1e-9  # bodies stand on the ground (root = sole)
    assert np.abs(P[:, 0]).max() < 1e-12


# ------------------------------------------------------------------------------------------------ maths
def test_closed_form_rest_skeleton_is_the_engine():
    model = load_model()
    skel = EV.model_rest_skeleton(model)
    rng = np.random.default_rng(3)
    for _ in range(3):
        ell = rng.normal(0, 0.08, 76)
        st = model.skeleton(Params(skeletal_attributes=ell))
        want = np.concatenate([st.translations, model.end_site_positions(st)])
        assert np.abs(skel.points(ell)[0] - want).max() < 1e-12
        assert np.abs(skel.scales(ell)[0, :77] - st.scales).max() < 1e-12


def test_attribute_fit_recovers_known_skeletons():
    model = load_model()
    skel = EV.model_rest_skeleton(model)
    rng = np.random.default_rng(4)
    ell = rng.normal(size=(5, 16)) @ model.skeleton_basis.astype(np.float64)
    target = skel.points(ell)
    fit = skel.fit(target)  # the weak ridge (1e-6) costs at most a few micrometres
    assert np.abs(skel.points(fit) - target).max() < 2e-5
    assert np.abs(skel.points(skel.fit(target, ridge=1e-12)) - target).max() < 1e-9


def test_lbs_inversion_is_exact():
    model = load_model()
    skel = EV.model_rest_skeleton(model)
    rng = np.random.default_rng(5)
    ell = rng.normal(0, 0.06, (1, 76))
    shape = rng.normal(size=model.num_shape)
    x = model.forward(Params(shape=shape, skeletal_attributes=ell[0])).vertices.astype(np.float64)
    a, b = FT.lbs_rest_coefficients(skel, ell, model.dense_skin_weights, 77)
    x0 = (x - b[0]) / a[0][:, None]
    want = model.rest_surface(Params(shape=shape))[0]
    assert np.abs(x0 - want).max() < 1e-5


# ------------------------------------------------------------------------------------------------ rebuild
def test_reduced_rebuild_matches_committed(reduced, committed):
    arrays, meta = reduced
    assert set(arrays) == {k for k in committed if k != "metadata" and not k.startswith("corrective_")}
    keys = list(SAMPLE_INDEPENDENT) + [k for k in arrays if k.startswith("lod_")]
    bad = [str(r) for r in EQ.compare_arrays(arrays, committed, keys) if not r.ok]
    assert not bad, "\n".join(bad)
    # sample-dependent parts: 120 vs 1,000 bodies of the same random sequence; the mean of 120 bodies
    # is off by sigma/sqrt(120) ~ 1.3 cm in height, so centimetre tolerances are the sampling noise
    assert np.abs(arrays["template"] - committed["template"]).max() < 0.04
    assert np.sqrt(((arrays["template"] - committed["template"]) ** 2).sum(axis=1).mean()) < 0.02
    assert np.abs(arrays["joint_offsets"] - committed["joint_offsets"]).max() < 0.025
    for key, k, tol in (("shape_basis", 10, 0.98), ("skeleton_basis", 6, 0.98)):
        qa, _ = np.linalg.qr(arrays[key].reshape(arrays[key].shape[0], -1)[:k].astype(np.float64).T)
        qb, _ = np.linalg.qr(committed[key].reshape(committed[key].shape[0], -1).astype(np.float64).T)
        cos = np.linalg.svd(qa.T @ qb, compute_uv=False)
        assert cos.min() > tol, (key, cos)
    cm = fmt.parse_metadata(committed)
    for field in (
        "joint_names",
        "attribute_names",
        "attribute_kinds",
        "attribute_groups",
        "expression_names",
        "keypoint_names",
        "preset_names",
        "end_site_names",
        "lod_names",
        "license",
        "credits",
    ):
        assert meta[field] == cm[field], field


def test_build_is_deterministic(reduced, wheel_path):
    again, meta, _ = B.build(wheel_path, B.BuildConfig(train=120), log=lambda *a: None)
    first, meta0 = reduced
    assert set(again) == set(first)
    for k in first:
        assert _same(first[k], again[k]), k
    meta0 = {k: v for k, v in meta0.items() if k != "provenance"}
    assert meta0 == {k: v for k, v in meta.items() if k != "provenance"}


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("ATLAS_FULL_REBUILD") != "1", reason="set ATLAS_FULL_REBUILD=1 (~1-2 min)")
def test_full_rebuild_matches_committed(wheel_path, committed):
    import json

    meta_c = fmt.parse_metadata(committed)
    s = meta_c["provenance"]["settings"]
    cfg = B.BuildConfig(
        train=s["train"],
        seed=s["seed"],
        num_shape=s["num_shape"],
        num_skeleton=s["num_skeleton"],
        ridge=s["ridge"],
        template_iterations=s["template_iterations"],
    )
    arrays, meta, _ = B.build(wheel_path, cfg, log=lambda *a: None)
    rows = EQ.compare_arrays(arrays, committed)
    rows.append(EQ.compare_metadata(meta, meta_c))
    rows += EQ.compare_forward(arrays, committed)
    bad = [str(r) for r in rows if not r.ok]
    assert not bad, "\n".join(bad)
    # the portable provenance hash: reproduced by this rebuild, recorded next to the committed file
    side = json.loads(default_model_path().with_suffix(".provenance.json").read_text())
    assert EQ.exact_content_sha256(arrays, meta) == side["exact_content_sha256"]


# ------------------------------------------------------------------------------------------------ writing
def _fake_correctives(V: int) -> dict[str, np.ndarray]:
    return {
        "corrective_feature_joints": np.array([2], dtype=np.int32),
        "corrective_layer1_indices": np.array([[0], [0]], dtype=np.int32),
        "corrective_layer1_weights": np.array([1.0], dtype=np.float32),
        "corrective_group_hidden_offsets": np.array([0, 1], dtype=np.int32),
        "corrective_group_vertex_offsets": np.array([0, 2], dtype=np.int32),
        "corrective_group_vertices": np.array([0, 1], dtype=np.int32),
        "corrective_group_weights": np.full(6, 1e-3, dtype=np.float32),
    }


def test_rebuild_never_drops_correctives_silently(reduced, tmp_path):
    arrays, meta = reduced
    out = tmp_path / "m.npz"
    B.write_model(out, dict(arrays), dict(meta, provenance=dict(meta["provenance"])), None, False)
    trained = dict(fmt.read_npz(out))
    tmeta = fmt.parse_metadata(trained)
    trained.pop("metadata")
    trained.update(_fake_correctives(arrays["template"].shape[0]))
    tmeta["correctives"] = {"trainer": "test"}
    fmt.write_npz(out, trained, tmeta)
    with pytest.raises(SystemExit, match="correctives"):
        B.write_model(out, dict(arrays), dict(meta, provenance=dict(meta["provenance"])), None, False)
    # carry the block over
    keep = tmp_path / "trained_copy.npz"
    keep.write_bytes(out.read_bytes())
    B.write_model(out, dict(arrays), dict(meta, provenance=dict(meta["provenance"])), keep, False)
    got = fmt.read_npz(out)
    for k, v in _fake_correctives(0).items():
        assert _same(got[k], v)
    assert fmt.parse_metadata(got)["correctives"] == {"trainer": "test"}
    # or drop it explicitly
    B.write_model(out, dict(arrays), dict(meta, provenance=dict(meta["provenance"])), None, True)
    assert not [k for k in fmt.read_npz(out) if k.startswith("corrective_")]


# ------------------------------------------------------------------------------------------------ definitions
def test_skeleton_definition():
    assert len(SK.JOINTS) == 77 and len(set(SK.JOINT_NAMES)) == 77
    assert len(SK.ATTRIBUTES) == 76
    assert sum(a.kind == "scale" for a in SK.ATTRIBUTES) == 15
    assert sum(a.kind == "length" for a in SK.ATTRIBUTES) == 61
    # every joint offset can change: a length attribute or a scaled parent space
    _S, T = SK.attribute_matrices()
    no_length = {SK.JOINT_NAMES[j] for j in np.nonzero(T.sum(axis=1) == 0)[0]}
    assert no_length == {"root", "jaw", "eye_l", "eye_r", "subtalar_l", "subtalar_r"}
    for side in ("l", "r"):
        hand = [
            j
            for j in SK.JOINT_NAMES
            if j.endswith("_" + side) and j.split("_")[0] in ("thumb", "index", "middle", "ring", "pinky")
        ]
        assert len(hand) == 19
    lo, hi = SK.pose_limits()
    assert (lo <= hi).all()


# ------------------------------------------------------------------------------------------------ hands
def test_hand_basis_is_what_the_pipeline_makes(committed, tmp_path):
    """The committed hand_pca blocks are the build's: recomputing them from the committed file's own
    skeleton (``--hands-only``) gives the same arrays (float tolerance: portable), and nothing else
    in the file changes."""
    import shutil

    path = tmp_path / "m.npz"
    shutil.copy(default_model_path(), path)
    B.update_hands(path, B.BuildConfig(), log=lambda *a: None)
    again = fmt.read_npz(path)
    hand = [k for k in committed if k.startswith("hand_pca_")]
    assert len(hand) == 6
    for k in hand:
        assert again[k].shape == committed[k].shape and again[k].dtype == committed[k].dtype, k
        np.testing.assert_allclose(again[k], committed[k], rtol=1e-5, atol=1e-6, err_msg=k)
    for k in committed:
        if k != "metadata" and not k.startswith("hand_pca_"):
            assert _same(again[k], committed[k]), k


def test_reduced_build_hand_basis(reduced, committed):
    """The reduced build's hand basis (its own template skeleton) spans the committed one's."""
    arrays, meta = reduced
    assert meta["hand_pca"]["components"] == committed["hand_pca_left_components"].shape[0]
    for side in ("left", "right"):
        assert np.array_equal(arrays[f"hand_pca_{side}_joints"], committed[f"hand_pca_{side}_joints"])
        assert np.abs(arrays[f"hand_pca_{side}_mean"] - committed[f"hand_pca_{side}_mean"]).max() < 0.02
        qa, _ = np.linalg.qr(arrays[f"hand_pca_{side}_components"][:5].astype(np.float64).T)
        qb, _ = np.linalg.qr(committed[f"hand_pca_{side}_components"].astype(np.float64).T)
        assert np.linalg.svd(qa.T @ qb, compute_uv=False).min() > 0.98
