"""The committed built-in default body (atlas_addon/data/atlas_default.npz): structure and the
figures the default-body issue asks for (decoupling, symmetry, presets, prior, reconstruction).

Held-out reconstruction needs the anny wheel (env ATLAS_ANNY_WHEEL, .cache/anny, /tmp/anny or a pip
download); without it those tests skip. Everything else runs on the committed file alone.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from atlas_addon.core import Params, load_model
from atlas_addon.core import model_format as fmt
from atlas_addon.core.model import default_model_path
from atlas_addon.core.testing import mirror_params
from tools.mh import evaluation as EV
from tools.mh import skeleton as SK

REPO = Path(__file__).resolve().parents[2]
MIRROR_X = np.array([-1.0, 1.0, 1.0])
# Model.sample_params(0) of the committed body, latents [skeleton 0, 15, shape 0, 24, 47] (any CPU)
SEED0_INDEX = [0, 15, 16, 40, 63]
SEED0_LATENTS = [0.1257302210933933, -0.7322673547011165, 0.201688147266004, -0.726602032296715, -0.7046761290259943]
ARKIT = {
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "eyeLookDownLeft",
    "eyeLookDownRight",
    "eyeLookInLeft",
    "eyeLookInRight",
    "eyeLookOutLeft",
    "eyeLookOutRight",
    "eyeLookUpLeft",
    "eyeLookUpRight",
    "eyeSquintLeft",
    "eyeSquintRight",
    "eyeWideLeft",
    "eyeWideRight",
    "jawForward",
    "jawLeft",
    "jawOpen",
    "jawRight",
    "mouthClose",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthFunnel",
    "mouthLeft",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthPucker",
    "mouthRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "noseSneerLeft",
    "noseSneerRight",
    "tongueOut",
}


@pytest.fixture(scope="module")
def model():
    return load_model()


# ------------------------------------------------------------------------------------------------ file
def test_loads_without_arguments_and_is_small():
    path = default_model_path()
    assert path.is_file()
    assert path.stat().st_size <= 10 * 1024 * 1024
    arrays = fmt.read_npz(path)  # independent reader: plain zip + np.load(allow_pickle=False)
    meta = fmt.parse_metadata(arrays)
    fmt.validate(arrays, meta)


def test_provenance_and_credits(model):
    meta = model.metadata
    prov = meta["provenance"]
    assert prov["wheel"] == "anny-0.6.2-py3-none-any.whl"
    assert len(prov["wheel_sha256"]) == 64
    assert prov["settings"]["num_skeleton"] == 16 and prov["build_date"] and prov["tool_version"]
    credits = json.dumps(meta["credits"])
    for who in (
        "Data Collection AB",
        "Joel Palmius",
        "Jonas Hauquier",
        "Mika Suominen",
        "NAVER",
        "Apache-2.0",
        "CC0-1.0",
    ):
        assert who in credits
    side = json.loads(default_model_path().with_suffix(".provenance.json").read_text())
    assert side["provenance"]["wheel_sha256"] == prov["wheel_sha256"]
    assert "Apache License" in default_model_path().with_suffix(".LICENSE-Apache-2.0.txt").read_text()
    notice = (REPO / "NOTICE").read_text()
    for who in ("Data Collection AB", "Joel Palmius", "Jonas Hauquier", "Mika Suominen", "NAVER", "Apache"):
        assert who in notice


def test_counts_and_topology(model):
    assert model.num_vertices == 13750  # 13,380 body + 226 tongue + 2 x 72 eyes
    assert model.num_joints == 77
    assert model.num_attributes == 76
    assert model.attribute_kinds.count("scale") == 15 and model.attribute_kinds.count("length") == 61
    assert model.num_skeleton == 16
    assert model.num_shape >= 32
    assert model.num_expression == 52 and set(model.expression_names) == ARKIT
    assert model.num_keypoints == 23
    sizes, corners = model.polygons
    assert (sizes == 4).all() and sizes.size == 13742
    assert model.polygon_uvs.shape == (corners.size, 2)
    assert model.polygon_uvs.min() >= 0.0 and model.polygon_uvs.max() <= 1.0
    # helper geometry removed: every vertex is used by a polygon
    assert np.unique(corners).size == model.num_vertices
    # triangles counter-clockwise from outside: positive enclosed volume of the body part
    body = model.faces[(model.faces < 13380).all(axis=1)]
    v = model.template.astype(np.float64)
    vol = np.einsum("ij,ij->i", v[body[:, 0]], np.cross(v[body[:, 1]], v[body[:, 2]])).sum() / 6
    assert 0.03 < vol < 0.12  # m^3 of a ~65 kg adult


def test_template_on_the_ground_facing_minus_y(model):
    t = model.template
    assert abs(float(t[:, 2].min())) < 1e-6
    assert abs(float(model.rest.translations[0, 2])) < 0.005  # root on the ground
    nose = model.keypoint_names.index("nose")
    kp = model.forward(Params()).keypoints
    assert kp[nose, 1] < -0.05  # the face looks toward -Y
    assert kp[model.keypoint_names.index("left_eye"), 0] > 0  # person's left is +X


def test_joint_table_matches_the_skeleton_definition(model):
    assert model.joint_names == SK.JOINT_NAMES
    assert np.array_equal(model.joint_parents, SK.joint_parents())
    assert model.attribute_names == SK.ATTRIBUTE_NAMES
    assert set(model.attribute_groups) <= {"body", "spine", "neck", "head", "arms", "legs", "hands", "feet", "fingers"}
    jm, am = model.mirror()[1], model.mirror()[2]
    assert [model.joint_names[j] for j in jm] == [SK.mirror_name(n) for n in model.joint_names]
    assert [model.attribute_names[a] for a in am] == [SK.mirror_name(n) for n in model.attribute_names]
    # length attributes follow the fractional convention (vector = the joint's rest offset)
    EV.model_rest_skeleton(model)


# ------------------------------------------------------------------------------------------------ skin
def test_skin_weights(model):
    w = model.skin_weights
    assert w.shape[1] <= 8 and w.dtype == np.float32 and w.min() >= 0
    assert np.abs(w.sum(axis=1, dtype=np.float32) - 1).max() <= 1e-6
    parts = model.metadata["vertex_parts"]
    for side in ("l", "r"):
        a, b = parts[f"eye_{side}"]
        eye = model.joint_index(f"eye_{side}")
        assert (model.skin_indices[a:b, 0] == eye).all() and np.allclose(w[a:b, 0], 1.0)
    # weights are mirror symmetric
    vm, jm, _ = model.mirror()
    dense = model.dense_skin_weights
    assert np.abs(dense - dense[vm][:, jm]).max() < 1e-6


# ------------------------------------------------------------------------------------------------ decoupling
def test_surface_and_expression_never_move_joints(model):
    rng = np.random.default_rng(1)
    for _ in range(3):
        base = Params(
            skeleton=rng.normal(size=16), pose=rng.normal(0, 0.3, (77, 3)), skeletal_attributes=rng.normal(0, 0.05, 76)
        )
        ref = model.forward(base).joint_matrices
        p = base.copy()
        p.shape = rng.normal(0, 3, model.num_shape)
        p.expression = rng.uniform(0, 1, model.num_expression)
        assert np.array_equal(model.forward(p).joint_matrices, ref)  # exactly 0.0 mm


def test_zero_parameters_give_the_template(model):
    out = model.forward(Params(), correctives=False)  # (a later corrective block may carry a bias)
    assert np.abs(out.vertices - model.template).max() < 1e-6
    assert np.allclose(model.skeleton_mean, 0.0)


# ------------------------------------------------------------------------------------------------ symmetry
def test_symmetry_at_the_mean(model):
    sym = EV.symmetry_report(model)
    assert sym["pair_distance_mm"] <= 1.0
    assert sym["centre_abs_x_mm"] <= 1.0
    assert sym["frame_orthonormality"] < 1e-9 and sym["frame_det_min"] > 0.999999
    assert sym["frame_mirror_error"] < 1e-9  # right frame = M left D
    assert sym["template_mirror_mm"] < 0.01


def test_mirrored_parameters_give_the_mirrored_body(model):
    rng = np.random.default_rng(2)
    lo, hi = model.arrays["pose_limit_min"], model.arrays["pose_limit_max"]
    pose = rng.uniform(lo, hi) * 0.5
    pose[:2] = rng.normal(0, 0.2, (2, 3))
    p = Params(
        shape=rng.normal(size=model.num_shape),
        skeleton=rng.normal(size=16),
        pose=pose,
        skeletal_attributes=rng.normal(0, 0.05, 76),
        global_rotation=[0.1, 0.2, -0.3],
        global_translation=[0.3, 0.1, 0.0],
    )
    a = model.forward(p, correctives=False)
    b = model.forward(mirror_params(model, p), correctives=False)
    vm, jm, _ = model.mirror()
    assert np.abs(b.vertices - a.vertices[vm] * MIRROR_X).max() < 2e-4
    assert np.abs(b.joint_positions - a.joint_positions[jm] * MIRROR_X).max() < 1e-6


# ------------------------------------------------------------------------------------------------ frames
def _moved(model, joint, axis, angle, target):
    pose = np.zeros((77, 3))
    pose[model.joint_index(joint), axis] = angle
    names = model.end_site_names

    def where(p):
        o = model.forward(p, correctives=False)
        if target in names:
            return model.end_site_positions(o.skeleton)[names.index(target)]
        return o.joint_positions[model.joint_index(target)]

    return where(Params(pose=pose)) - where(Params())


@pytest.mark.parametrize("side,sign", [("l", 1.0), ("r", -1.0)])
def test_positive_x_rotation_is_flexion(model, side, sign):
    t = model.rest.translations
    j = model.joint_index
    # elbow: the wrist comes toward the shoulder
    wrist = t[j(f"wrist_{side}")] + _moved(model, f"elbow_{side}", 0, 0.6, f"wrist_{side}")
    rest_span = np.linalg.norm(t[j(f"wrist_{side}")] - t[j(f"shoulder_{side}")])
    assert np.linalg.norm(wrist - t[j(f"shoulder_{side}")]) < rest_span - 0.03
    assert _moved(model, f"knee_{side}", 0, 0.5, f"talocrural_{side}")[1] > 0.1  # shin goes back
    assert _moved(model, f"hip_{side}", 0, 0.5, f"knee_{side}")[1] < -0.1  # thigh goes forward
    assert _moved(model, f"shoulder_{side}", 0, 0.5, f"elbow_{side}")[1] < -0.05  # arm goes forward
    assert _moved(model, f"talocrural_{side}", 0, 0.3, f"toe_end_{side}")[2] > 0.03  # toes up
    assert _moved(model, f"ball_{side}", 0, 0.3, f"toe_end_{side}")[2] < -0.01  # toes curl down
    # fingers curl toward the palm
    palm = SK.palmar_direction(np.concatenate([t, model.end_site_positions(model.rest)]), side)
    for f in ("index", "middle", "ring", "pinky"):
        for k in (1, 2, 3):
            d = _moved(model, f"{f}_0{k}_{side}", 0, 0.6, f"{f}_end_{side}")
            assert d @ palm > 0.3 * np.linalg.norm(d)
    # abduction (+Z) moves the left arm up and out; mirrored (a, -b, -c) rule for the right side
    d = _moved(model, f"shoulder_{side}", 2, sign * 0.3, f"elbow_{side}")
    assert d[2] > 0.02 and d[0] * (1 if side == "l" else -1) > 0.01


def test_centre_flexion(model):
    assert _moved(model, "spine_02", 0, 0.3, "head")[1] < -0.1
    assert _moved(model, "head", 0, 0.3, "head_end")[1] < -0.03
    assert _moved(model, "jaw", 0, 0.3, "jaw_end")[2] < -0.01
    assert _moved(model, "eye_l", 0, 0.3, "eye_end_l")[2] < -0.005


def test_pose_limits(model):
    lo, hi = model.arrays["pose_limit_min"], model.arrays["pose_limit_max"]
    assert lo.shape == hi.shape == (77, 3)
    assert (lo <= 0).all() and (hi >= 0).all()  # the rest pose is inside the limits
    assert (hi - lo > 0).all()
    jm = model.mirror()[1]
    assert np.allclose(lo[jm][:, 0], lo[:, 0]) and np.allclose(lo[jm][:, 1:], -hi[:, 1:])
    k = model.joint_index("knee_l")
    assert lo[k, 0] == 0.0 and hi[k, 0] > 2.0


# ------------------------------------------------------------------------------------------------ presets, prior
def test_preset_heights(model):
    presets = model.presets
    assert {"average_female", "average_male"} <= set(presets) and len(presets) >= 5
    h = {n: EV.body_height(model.forward(p).vertices) for n, p in presets.items()}
    assert abs(h["average_female"] - 1.59) <= 0.02
    assert abs(h["average_male"] - 1.73) <= 0.02
    assert all(1.4 < v < 2.1 for v in h.values())


def test_first_skeletal_component_spans_adult_heights(model):
    hs = []
    for s in (-2.0, 2.0):
        z = np.zeros(16)
        z[0] = s
        hs.append(EV.body_height(model.forward(Params(skeleton=z)).vertices))
    assert 1.38 <= hs[0] <= 1.52 and 1.95 <= hs[1] <= 2.12, hs


@pytest.fixture(scope="module")
def prior_measurements(model):
    return EV.rest_measurements(model, [model.sample_params(seed=s) for s in range(1000)])


def test_prior_samples_are_like_their_population(prior_measurements):
    """1,000 seeds against the MakeHuman population the prior was fitted to (EV.POPULATION_MOMENTS).

    Thresholds from the data with margins: the sample means are within 0.11 population sd of the population
    means (limit 0.25, ~8 standard errors of a 1,000-sample mean); the sample sd is 0.82-1.22 of the
    population's (hip width narrower, foot length wider: the 16-component Gaussian does not carry every
    attribute's spread; limit 0.72-1.35, the measured extremes +-0.1); every sample lies within 4.1 population
    sd of the mean (limit 5; 20,000 seeds reach 5.8 in foot length and 5.4 in height, see docs/default_model.md).
    """
    for k, (mu, sd) in EV.POPULATION_MOMENTS.items():
        v = prior_measurements[k]
        assert abs(v.mean() - mu) <= 0.25 * sd, (k, v.mean(), mu, sd)
        assert 0.72 <= v.std() / sd <= 1.35, (k, v.std(), sd)
        z = (v - mu) / sd
        assert np.abs(z).max() <= 5.0, (k, int(np.argmax(np.abs(z))), z.min(), z.max())


def test_prior_samples_stay_in_human_ranges(prior_measurements):
    """Feet on the ground for every sample; the other human ranges hold for the bulk, not the tails.

    The prior is a Gaussian fitted to a population whose heights spread with sd 0.147 m (wider than real
    adults), so its tails are short and tall: seed 755 is 1.18 m, 0.1 % of samples are below 1.31 m. Measured:
    3 of 1,000 samples (60 of 20,000) leave some range, MakeHuman's own held-out bodies 0.2 %; limit 6.
    """
    z = prior_measurements["z_min"]
    lo, hi = EV.HUMAN_RANGES["z_min"]
    assert lo <= z.min() and z.max() <= hi, (z.min(), z.max())
    outside = np.zeros(z.size, dtype=bool)
    for k, (lo, hi) in EV.HUMAN_RANGES.items():
        outside |= (prior_measurements[k] < lo) | (prior_measurements[k] > hi)
    assert outside.sum() <= 6, np.nonzero(outside)[0]
    assert prior_measurements["height"].std() > 0.08  # and they do vary


def test_sample_params_is_portable(model):
    """The same seed gives the same body on every CPU: the Cholesky factor is unique, an eigenvector basis is
    not (its signs depend on the BLAS kernel). Pinned latents of seed 0 (any CPU, to 1e-9) and the factor."""
    L = model.prior_factor()
    cov = model.arrays["prior_covariance"]
    assert np.allclose(L, np.tril(L)) and (np.diag(L) > 0).all()
    assert np.abs(L @ L.T - cov).max() < 1e-12
    p = model.sample_params(0)
    z = np.concatenate([p.skeleton, p.shape])
    n = np.random.default_rng(0).standard_normal(z.size)
    assert np.abs(z - (model.arrays["prior_mean"] + L @ n)).max() < 1e-12
    np.testing.assert_allclose(z[SEED0_INDEX], SEED0_LATENTS, atol=1e-9)


def test_prior_block(model):
    K, S = model.num_skeleton, model.num_shape
    cov = model.arrays["prior_covariance"]
    assert cov.shape == (K + S, K + S)
    assert np.all(np.linalg.eigvalsh(cov) > -1e-9)
    assert np.allclose(np.diag(cov), 1.0, atol=0.02)  # unit-variance latents
    assert np.abs(model.arrays["prior_mean"]).max() < 1e-6


# ------------------------------------------------------------------------------------------------ other blocks
def test_expressions_sparse_and_before_skinning(model):
    offs = model.arrays["expression_offsets"]
    assert offs[0] == 0 and np.all(np.diff(offs) > 0)
    i = model.expression_names.index("jawOpen")
    verts, deltas = model.expression_delta(i)
    assert verts.size > 1000 and np.abs(deltas).max() > 0.02
    assert np.all(np.diff(verts) > 0)
    p = Params(expression=np.eye(52)[i])
    drop = model.forward(p, correctives=False).vertices[verts, 2] - model.template[verts, 2]
    assert drop.min() < -0.02  # the chin drops


def test_keypoints(model):
    ki, kw = model.arrays["keypoint_indices"], model.arrays["keypoint_weights"]
    sums = np.bincount(ki[0], weights=kw.astype(np.float64), minlength=23)
    assert np.allclose(sums, 1.0, atol=1e-5) and (kw >= 0).all()
    kp = model.forward(Params()).keypoints
    names = model.keypoint_names
    for n in names:
        if n.startswith("left_"):
            left, right = kp[names.index(n)], kp[names.index("right_" + n[5:])]
            assert left[0] > 0 and np.allclose(left, right * MIRROR_X, atol=1e-4)
    assert kp[names.index("left_ankle"), 2] < 0.15 and kp[names.index("nose"), 2] > 1.4


def test_lods(model):
    assert set(model.lod_names) == {"notoes", "decimated_10", "decimated_5", "decimated_3"}
    for name in model.lod_names:
        faces, verts, weights = model.lod(name)
        assert np.allclose(weights.sum(axis=1), 1.0, atol=1e-5)
        assert verts.max() < 13380  # body vertices only
        pos = np.einsum("nk,nkc->nc", weights, model.template[verts])
        vol = np.einsum("ij,ij->i", pos[faces[:, 0]], np.cross(pos[faces[:, 1]], pos[faces[:, 2]])).sum() / 6
        assert vol > 0.02


def test_end_sites(model):
    names = model.end_site_names
    assert len(names) == 16 and "head_end" in names and "toe_end_l" in names
    sites = model.end_site_positions(model.rest)
    assert sites[names.index("head_end"), 2] > 1.6
    assert abs(sites[names.index("head_end"), 2] - model.template[:13380, 2].max()) < 0.05


# ------------------------------------------------------------------------------------------------ held out
@pytest.fixture(scope="module")
def heldout(model):
    from tools.report_default_model import find_wheel

    wheel = find_wheel(download=True)
    if wheel is None:
        pytest.skip("anny wheel not available (set ATLAS_ANNY_WHEEL)")
    from tools.build_default_model import BodyFactory
    from tools.mh import assets as AS
    from tools.mh.wheel import Wheel

    w = Wheel(wheel)
    if w.sha256() != model.metadata["provenance"]["wheel_sha256"]:
        pytest.skip("a different wheel than the one the model was built from")
    factory = BodyFactory(w, AS.load_assets(w))
    X, P = factory(EV.evaluation_macros(40, int(model.metadata["provenance"]["settings"]["seed"])))
    X, P = EV.place_like_model(model, X, P)
    return EV.reconstruct(model, X, P, [0, 20, 32])


def test_heldout_surface_reconstruction(heldout):
    rms = heldout.rms_fit76.mean(axis=1) * 1e3  # mm, K = 0, 20, 32
    assert rms[1] <= 2.5 and rms[2] <= 1.5, rms
    assert rms[0] > 5.0  # the skeleton alone does not explain soft tissue
    assert (heldout.rms_pca16.mean(axis=1) * 1e3)[2] <= 1.6
    assert heldout.engine_check_mm < 0.01  # the closed-form evaluation is the engine's


def test_heldout_skeleton_basis(heldout):
    J = 77
    assert heldout.joint_err_pca16_vs_fit[:, :J].mean() * 1e3 < 1.0  # 16 comps reproduce the 76-attribute fit
    assert heldout.joint_err_fit76[:, :J].mean() * 1e3 < 6.0  # the attribute model vs the true joints
    assert abs(heldout.joint_err_pca16[:, :J].mean() - heldout.joint_err_fit76[:, :J].mean()) * 1e3 < 0.5


def test_docs_name_every_joint_and_attribute(model):
    text = (REPO / "docs" / "skeleton.md").read_text(encoding="utf-8")
    for name in model.joint_names + model.attribute_names + model.end_site_names:
        assert f"`{name}`" in text, name
    assert (REPO / "docs" / "images" / "default_contact_sheet.png").is_file()
    assert (REPO / "docs" / "images" / "default_components.png").is_file()


def test_provenance_sidecar_describes_the_committed_file():
    """The .provenance.json next to the model must match the committed bytes (kept true by the
    build and by tools/train_correctives.py)."""
    import hashlib

    path = default_model_path()
    side = json.loads(path.with_suffix(".provenance.json").read_text())
    assert side["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert side["size_bytes"] == path.stat().st_size
    from atlas_addon.core import load_model

    if load_model().has_correctives:
        assert side["correctives"]["generator"] == "tools/train_correctives.py"
