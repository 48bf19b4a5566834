"""Training of the sparse non-linear pose correctives: gradients, accuracy, sparsity, storage."""

import numpy as np
import pytest

from atlas_addon.core import model_format as fmt
from atlas_addon.core.model import Model, default_model_path
from atlas_addon.core.testing import make_test_model
from tools.correctives.pipeline import train_correctives, with_correctives
from tools.correctives.reference import ReferenceDeformer, ReferenceSettings
from tools.correctives.regions import dense_skin, side_of_joints
from tools.correctives.training import GroupParams, TrainSettings, loss_and_grads

SMALL = TrainSettings(num_train=320, num_holdout=40, steps=450, batch=32, hidden=8, seed=3)


def test_gradients_match_finite_differences():
    rng = np.random.default_rng(0)
    B, U, c = 5, 9, 4
    params = []
    for k, n in ((12, 5), (6, 4)):
        loc = np.sort(rng.choice(U, n, replace=False))
        params.append(
            GroupParams(
                W=rng.normal(size=(c, k)),
                P=rng.normal(size=(n, 3, c)),
                A=rng.uniform(-0.3, 1.0, n),
                loc=loc,
                vertices=loc.copy(),
            )
        )
    # a group whose mask lost every vertex must still work (L1 can empty a mask)
    params.append(
        GroupParams(
            W=rng.normal(size=(c, 6)),
            P=np.zeros((0, 3, c)),
            A=np.zeros(0),
            loc=np.zeros(0, dtype=np.int64),
            vertices=np.zeros(0, dtype=np.int64),
        )
    )
    xs = [rng.normal(size=(B, 12)), rng.normal(size=(B, 6)), rng.normal(size=(B, 6))]
    target = rng.normal(size=(U, 3, B))
    l1, l2 = 0.05, 0.01
    _loss, _, grads = loss_and_grads(params, xs, target, l1, l2)
    eps = 1e-6
    assert not grads[2][0].any() and grads[2][1].size == 0
    for g, prm in enumerate(params[:2]):
        for name, arr, grad in (("W", prm.W, grads[g][0]), ("P", prm.P, grads[g][1]), ("A", prm.A, grads[g][2])):
            flat = arr.reshape(-1)
            for i in rng.choice(flat.size, min(flat.size, 12), replace=False):
                if name == "A" and abs(flat[i]) < 1e-3:
                    continue  # ReLU kink
                old = flat[i]
                flat[i] = old + eps
                lp = loss_and_grads(params, xs, target, l1, l2, need_grads=False)[0]
                flat[i] = old - eps
                lm = loss_and_grads(params, xs, target, l1, l2, need_grads=False)[0]
                flat[i] = old
                num = (lp - lm) / (2 * eps)
                assert grad.reshape(-1)[i] == pytest.approx(num, rel=1e-5, abs=1e-8), (name, g, i)


@pytest.fixture(scope="module")
def trained():
    model = make_test_model(correctives=False)
    result = train_correctives(model, SMALL, ReferenceSettings(), log=lambda *a: None)
    arrays, meta = with_correctives(model, result)
    return model, result, Model.from_arrays(arrays, meta)


def test_training_reduces_heldout_error(trained):
    _model, result, corrected = trained
    d = result.deformer
    e_lbs, e_cor = [], []
    for pose in result.holdout_poses:
        ref = d.reference(pose)
        e_lbs.append(np.linalg.norm(d.lbs(pose) - ref, axis=1).mean())
        x = corrected.forward(d.params(pose)).vertices
        e_cor.append(np.linalg.norm(x - ref, axis=1).mean())
    assert np.mean(e_cor) < 0.6 * np.mean(e_lbs), (np.mean(e_lbs), np.mean(e_cor))


def test_rest_pose_gives_exact_zero(trained):
    _, result, corrected = trained
    zero = np.zeros((corrected.num_joints, 3))
    assert np.all(corrected.correctives.evaluate(zero) == 0.0)
    assert np.all(result.folded.evaluate(zero) == 0.0)
    state = corrected.correctives.new_state()
    pose = result.holdout_poses[0]
    state.update(pose)
    assert np.abs(state.delta).max() > 0
    state.update(zero)
    assert np.all(state.delta == 0.0)
    out = corrected.forward()
    assert np.array_equal(out.rest_vertices, corrected.template)


def test_bending_one_side_does_not_move_the_other(trained):
    _, _, corrected = trained
    side = side_of_joints(corrected)
    dom = np.argmax(dense_skin(corrected), axis=1)
    right = side[dom] == -1
    for name in ("elbow_l", "knee_l", "shoulder_l", "hip_l", "wrist_l"):
        for ax in range(3):
            pose = np.zeros((corrected.num_joints, 3))
            pose[corrected.joint_index(name), ax] = 1.2
            delta = np.linalg.norm(corrected.correctives.evaluate(pose), axis=1)
            assert delta[right].max() <= 1e-4, (name, ax)
            assert delta.max() > 0 or ax == 1


def test_network_is_sparse_and_stored_per_joint(trained):
    model, result, corrected = trained
    net = corrected.correctives
    joints = [g.joint for g in net.groups]
    assert len(set(joints)) == len(joints) and 0 not in joints and 1 not in joints
    for g in net.groups:
        assert g.w1.shape[0] <= SMALL.hidden
        assert not g.b1.any()
        assert g.vertices.size < model.num_vertices // 3
    assert "corrective_layer1_bias" not in corrected.arrays
    assert corrected.arrays["corrective_group_weights"].dtype == np.float16
    assert result.info["quantisation_max_error_m"] < 1e-4


def test_file_roundtrip_equals_training_side_forward(trained, tmp_path):
    _model, result, corrected = trained
    path = tmp_path / "m.npz"
    fmt.write_npz(path, corrected.arrays, corrected.metadata)
    loaded = Model.from_file(path)
    assert loaded.metadata["correctives"]["training"]["seed"] == SMALL.seed
    d = result.deformer
    for pose in result.holdout_poses[:10]:
        stored = result.stored.evaluate(pose)
        assert np.abs(loaded.correctives.evaluate(pose) - stored).max() < 1e-7
        assert np.abs(result.folded.evaluate(pose) - stored).max() < 1e-4  # float16 quantisation
        # the engine's forward = LBS of rest + stored correctives
        x = loaded.forward(d.params(pose)).vertices
        assert np.abs(x - d.lbs(pose, rest=d.rest + stored)).max() < 2e-5
        st = loaded.correctives.new_state()
        st.update(pose)
        assert np.abs(st.delta - loaded.correctives.evaluate(pose)).max() < 1e-7


def test_training_is_deterministic():
    model = make_test_model(correctives=False)
    s = TrainSettings(num_train=40, num_holdout=5, steps=20, batch=8, hidden=4, seed=7)
    a = train_correctives(model, s, ReferenceSettings(), log=lambda *x: None)
    b = train_correctives(model, s, ReferenceSettings(), log=lambda *x: None)
    assert a.info["data_hash"] == b.info["data_hash"]
    for ga, gb in zip(a.folded.groups, b.folded.groups):
        assert np.array_equal(ga.W, gb.W) and np.array_equal(ga.Q, gb.Q)


# --------------------------------------------------------------------------- the shipped default body
def _default_with_correctives():
    path = default_model_path()
    if not path.is_file():
        pytest.skip("no default model file")
    model = Model.from_file(path)
    if not model.has_correctives or "correctives" not in model.metadata:
        pytest.skip("default model has no trained correctives")
    return model


def test_shipped_correctives_rest_and_locality():
    from tools.correctives.metrics import locality

    model = _default_with_correctives()
    assert np.all(model.correctives.evaluate(np.zeros((model.num_joints, 3))) == 0.0)
    loc = locality(model, model.correctives.evaluate, "elbow_l")
    assert loc["max_opposite_side_mm"] <= 0.1 and loc["max_head_mm"] <= 0.1, loc


def test_shipped_correctives_reduce_heldout_error():
    from tools.correctives.pipeline import strip_correctives
    from tools.correctives.report import posed_with, settings_from_metadata

    model = _default_with_correctives()
    ref_s, _tr_s = settings_from_metadata(model)
    base = Model.from_arrays(strip_correctives(model.arrays), model.metadata)
    d = ReferenceDeformer(base, ref_s)
    J = model.num_joints
    poses = []
    for name, ax, deg in (
        ("elbow_l", 0, 110),
        ("knee_r", 0, 100),
        ("shoulder_l", 2, 40),
        ("hip_l", 0, 70),
        ("forearm_twist_r", 1, 60),
        ("spine_02", 0, 25),
        ("index_01_l", 0, 70),
        ("neck_02", 0, 20),
    ):
        if name in model.joint_names:
            p = np.zeros((J, 3))
            j = model.joint_index(name)
            p[j, ax] = np.clip(
                np.radians(deg), base.arrays["pose_limit_min"][j, ax], base.arrays["pose_limit_max"][j, ax]
            )
            poses.append(p)
    e_lbs = e_cor = 0.0
    for pose in poses:
        ref = d.reference(pose)
        e_lbs += np.linalg.norm(d.lbs(pose) - ref, axis=1).mean()
        e_cor += np.linalg.norm(posed_with(d, model, pose) - ref, axis=1).mean()
    assert e_cor <= 0.4 * e_lbs, (e_lbs, e_cor)
