"""Live pose correctives in Blender vs the SMPL-X add-on mechanism, on the same default body.

    .venv/bin/python benchmarks/correctives_blender.py [--repeat 30] [--frames 40] [--model PATH]

Three configurations of one ATLAS character (bpy module, background mode):

(a) armature only: live correctives switched off (corrective key zero);
(b) ATLAS live correctives: the @persistent handlers evaluate the sparse network incrementally
    and rewrite the single corrective key;
(c) SMPL-X replica: 486 linear pose-corrective shape keys (54 joints x 9 entries of R - I, dense
    random deltas of the same magnitude as a real posedirs basis) added to the same body. Pose
    change: a depsgraph_update_pre handler computes the 486 weights from the pose bones and
    writes them (foreach_set + update_tag, the fastest variant; the add-on itself writes through
    RNA by name, slower). Playback: the weights are keyframed per frame, as the add-on does at
    animation import.

Prints the median ms per pose change (one bone rotated through RNA, then the evaluated mesh is read
back with foreach_get) and per played frame (every bone animated), and the ratios. Goals from the
issue: (b) <= 3 ms per update; (c)/(b) >= 10. The machine is shared (2 cores): read the absolute
numbers as upper bounds; the ratios are the robust figures.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--model", type=str, default="")
    args = ap.parse_args()

    import bpy
    from bpy.app.handlers import persistent

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core import load_model
    from atlas_addon.core.rotation import euler_xyz_to_matrix
    from atlas_addon.drivers.correctives import evaluator

    atlas_addon.register()
    model = load_model(args.model or None)
    if not model.has_correctives:
        sys.exit(f"{model.name} has no correctives block")
    bpy.ops.wm.read_homefile(use_empty=True)
    rig = api.create_human(bpy.context, model=args.model or None, preset=(model.preset_names or [None])[0])
    body = api.body_of(rig)
    scene = bpy.context.scene
    rng = np.random.default_rng(0)
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((model.num_joints, 3), -0.5)))
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((model.num_joints, 3), 0.5)))

    def random_pose(scale=0.6):
        p = rng.uniform(lo, hi) * scale
        p[:2] = 0.0
        return p

    base = api.get_params(rig)
    base.pose = random_pose()
    api.set_params(rig, base)
    bpy.context.view_layer.update()
    n_v = len(body.data.vertices)
    buf = np.empty(n_v * 3, dtype=np.float32)
    pbs = rig.pose.bones
    movable = [pb for pb in pbs if pb.name not in ("root", "pelvis")]

    def read_mesh():
        ev = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
        ev.data.vertices.foreach_get("co", buf)

    def pose_change_ms() -> float:
        times = []
        for i in range(args.repeat):
            pb = movable[(7 * i) % len(movable)]
            t0 = time.perf_counter()
            pb.rotation_euler.x += 0.05 if i % 2 == 0 else -0.05
            bpy.context.view_layer.update()
            read_mesh()
            times.append(time.perf_counter() - t0)
        return 1e3 * statistics.median(times)

    # animation: every bone keyed on every frame (random poses within limits)
    order = [model.joint_index(pb.name) for pb in pbs]
    frames = list(range(1, args.frames + 1))
    poses = {f: random_pose() for f in frames}
    for f in frames:
        for pb, j in zip(pbs, order):
            pb.rotation_euler = [float(x) for x in poses[f][j]]
            pb.keyframe_insert("rotation_euler", frame=f)
    scene.frame_start, scene.frame_end = frames[0], frames[-1]

    def playback_ms() -> float:
        times = []
        for f in frames * max(1, args.repeat // len(frames) + 1):
            t0 = time.perf_counter()
            scene.frame_set(f)
            read_mesh()
            times.append(time.perf_counter() - t0)
        return 1e3 * statistics.median(times[len(frames) :] or times)

    def clear_animation():
        rig.animation_data.action = None
        api.set_params(rig, base)
        bpy.context.view_layer.update()

    results = {}
    action = rig.animation_data.action

    # ---------------------------------------------------------------- (a) armature only
    api.set_correctives_enabled(rig, False)
    rig.animation_data.action = None
    bpy.context.view_layer.update()
    results["a_pose"] = pose_change_ms()
    rig.animation_data.action = action
    results["a_play"] = playback_ms()
    # ---------------------------------------------------------------- (b) live correctives
    clear_animation()
    api.set_correctives_enabled(rig, True)
    bpy.context.view_layer.update()
    results["b_pose"] = pose_change_ms()
    st = evaluator.stats(rig)
    rig.animation_data.action = action
    results["b_play"] = playback_ms()
    st2 = evaluator.stats(rig)
    # correctness spot check while we are here
    scene.frame_set(frames[len(frames) // 2])
    out = model.forward(api.get_params(rig), correctives=True)
    parity = float(np.abs(api.evaluated_vertices(rig) - out.vertices).max())
    # core evaluation alone (what the handler adds on top of Blender's own work)
    net = model.correctives
    state = net.new_state()
    state.update(poses[1])
    t_full = []
    t_one = []
    for f in frames:
        t0 = time.perf_counter()
        net.evaluate(poses[f])
        t_full.append(time.perf_counter() - t0)
        p = poses[1].copy()
        p[order[7 * f % len(order)]] += 0.05
        t0 = time.perf_counter()
        state.update(p)
        t_one.append(time.perf_counter() - t0)
    # ---------------------------------------------------------------- (c) SMPL-X replica
    clear_animation()
    api.set_correctives_enabled(rig, False)
    n_joints_smplx = 54
    joints = [j for j in range(model.num_joints) if j not in (0, 1)][:n_joints_smplx]
    host = [order.index(j) for j in joints]  # pose-bone indices of those joints
    basis_co = np.empty(n_v * 3, dtype=np.float32)
    body.data.shape_keys.key_blocks[0].points.foreach_get("co", basis_co)
    first = len(body.data.shape_keys.key_blocks)
    for k in range(9 * n_joints_smplx):
        kb = body.shape_key_add(name=f"Pose{k:03d}", from_mix=False)
        kb.slider_min, kb.slider_max = -10.0, 10.0
        kb.points.foreach_set("co", basis_co + rng.normal(0, 2e-3, n_v * 3).astype(np.float32))
    key = body.data.shape_keys
    n_keys = len(key.key_blocks)
    values = np.empty(n_keys, dtype=np.float32)
    mb = np.empty(len(pbs) * 16, dtype=np.float32)

    def smplx_weights_from(mats_host):
        r = mats_host[host, :3, :3]
        r = r / np.cbrt(np.linalg.det(r))[:, None, None]
        return (r - np.eye(3)).reshape(-1)

    busy = [False]

    @persistent
    def replica_pre(_scene, _dg=None):
        if busy[0]:
            return
        busy[0] = True
        try:
            pbs.foreach_get("matrix_basis", mb)
            mats = mb.reshape(-1, 4, 4).transpose(0, 2, 1)
            key.key_blocks.foreach_get("value", values)
            values[first:] = smplx_weights_from(mats)
            key.key_blocks.foreach_set("value", values)
            key.update_tag()
        finally:
            busy[0] = False

    bpy.app.handlers.depsgraph_update_pre.append(replica_pre)
    try:
        bpy.context.view_layer.update()
        results["c_pose"] = pose_change_ms()
    finally:
        bpy.app.handlers.depsgraph_update_pre.remove(replica_pre)
    # playback: keyframed weights per frame (what the add-on does at animation import)
    rig.animation_data.action = action
    for f in frames:
        mats = np.tile(np.eye(4), (len(pbs), 1, 1))
        mats[:, :3, :3] = euler_xyz_to_matrix(np.array([poses[f][j] for j in order]))
        w = smplx_weights_from(mats)
        for k in range(w.size):
            kbk = key.key_blocks[first + k]
            kbk.value = float(w[k])
        key.key_blocks.foreach_get("value", values)
        for k in range(w.size):
            key.key_blocks[first + k].keyframe_insert("value", frame=f)
    results["c_play"] = playback_ms()

    # ---------------------------------------------------------------- report
    print(
        f"ATLAS live correctives vs SMPL-X mechanism on '{model.name}': {n_v} vertices, "
        f"{model.num_joints} bones, {len(key.key_blocks) - 9 * n_joints_smplx} keys on the ATLAS body "
        f"(+{9 * n_joints_smplx} for the replica)"
    )
    print(
        f"network: {net.num_groups} groups, {net.num_hidden} hidden units, {net.active_vertices.size} vertices touched"
    )
    print(
        f"core evaluation alone: full {1e3 * statistics.median(t_full):.2f} ms, "
        f"incremental one joint {1e3 * statistics.median(t_one):.2f} ms"
    )
    print(f"{'':40}{'pose change':>14}{'played frame':>14}")
    for tag, label in (
        ("a", "(a) armature only"),
        ("b", "(b) ATLAS live correctives"),
        ("c", "(c) SMPL-X replica (486 keys)"),
    ):
        print(f"{label:40}{results[tag + '_pose']:11.2f} ms{results[tag + '_play']:11.2f} ms")
    for kind in ("pose", "play"):
        a, b, c = results["a_" + kind], results["b_" + kind], results["c_" + kind]
        print(
            f"{kind:>5}: (c)/(b) = {c / b:5.1f}   overhead over (a): (b) {b - a:+.2f} ms, (c) {c - a:+.2f} ms, "
            f"ratio of overheads {(c - a) / max(b - a, 1e-6):5.1f}"
        )
    print(f"handler statistics during the pose test: {st}; after playback: {st2}")
    print(f"parity during playback (Blender vs Model.forward with correctives): {parity:.2e} m")


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
