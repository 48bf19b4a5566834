"""Where a pose change of an ATLAS character spends its time, against a bare armature deform (issue 13).

    python benchmarks/rig_speed.py [--repeat 12] [--rounds 3] [--frames 24] [--characters 10] [--model PATH]

Every configuration lives in its own scene of one Blender session (bpy module, background), so all
rows are measured in the same run, **interleaved** (round after round, every configuration in
every round): load changes on the shared machine hit every row alike, and the ratios are the
robust figures. Rows (all on the same body, same pose and animation):

1. the character as built, live correctives off;
2. the character as built, live correctives on (the real configuration);
3. the Geometry Nodes corrective modifier hidden (correctives off: the evaluator idles);
4. + every shape key of the character muted;
5. + every driver of the character muted;
6. the bare reference: a copy of the body mesh with only an Armature modifier (no shape keys, no
   drivers, no Geometry Nodes) on a copy of the armature whose shaped pose channels are static.

Measured per row:

* **pose change**: one pose-bone rotation set through RNA (as when posing; a different bone each
  time, so live correctives recompute), then the depsgraph evaluated and the evaluated body's
  vertices read back with ``foreach_get``;
* **played frame**: ``scene.frame_set`` on an action that keys *every* bone on every frame
  (random poses within the model's limits), then the vertices read back. The animation loops, as
  playback does, so from the second pass on the live correctives find each pose in their memo; the
  extra row "first pass" measures row 2 with nothing remembered (an animation played the first
  time, a render).

Then, on the character as built (correctives on): **slider -> evaluated mesh** for a surface shape,
an expression, a skeleton latent and an attribute (goal <= 16 ms); and a scene of N characters
(default 10, correctives on, all animated): one pose change on one of them, and a played frame of
all of them divided by N (per-character cost; goal: flat, i.e. ratio ~1 to the single character),
with N bare copies in another scene as the reference for what Blender's own depsgraph adds when a
scene grows.

Ratios are to row 6 (goal: row 2 <= 2.0x for both pose change and played frame). The parity of
row 2 with ``Model.forward`` (correctives on) is printed as a sanity check. Medians over every
sample of every round; the first samples of each block are dropped (warm-up).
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

WARMUP = 2


def _median_ms(samples: list, k: int = 0) -> float:
    """Median in ms of a list of (wall, cpu) samples (k = 0 wall, 1 cpu) or of plain floats."""
    if not samples:
        return float("nan")
    return 1e3 * statistics.median(s[k] if isinstance(s, tuple) else s for s in samples)


class _Clock:
    """Wall time and process CPU time (all threads) of one sample."""

    def __enter__(self):
        self.t, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.sample = (time.perf_counter() - self.t, time.process_time() - self.c)


class Config:
    """One scene holding one measured setup (a character, a stripped character or the bare copy)."""

    def __init__(self, label: str, scene, rig, body):
        self.label = label
        self.scene = scene
        self.rig = rig
        self.body = body
        self.pose: list[float] = []
        self.frame: list[float] = []
        self.movable = [pb.name for pb in rig.pose.bones][2:]  # not the root/pelvis (global-ish)
        self.buf = np.empty(len(body.data.vertices) * 3, dtype=np.float32)
        self.i = 0

    def override(self):
        import bpy

        return bpy.context.temp_override(scene=self.scene, view_layer=self.scene.view_layers[0])

    def read_mesh(self) -> None:
        import bpy

        dg = bpy.context.evaluated_depsgraph_get()
        self.body.evaluated_get(dg).data.vertices.foreach_get("co", self.buf)


def character_ids(rig) -> list:
    """Every datablock of a character that can hold drivers or shape keys: the rig, its armature,
    every child object (body, helpers, identity stages), their data and Key datablocks."""
    out = [rig, rig.data]
    for child in rig.children_recursive:
        out.append(child)
        data = getattr(child, "data", None)
        if data is not None:
            out.append(data)
            key = getattr(data, "shape_keys", None)
            if key is not None:
                out.append(key)
    return out


def mute_shape_keys(rig) -> int:
    n = 0
    for idv in character_ids(rig):
        if hasattr(idv, "key_blocks"):
            for kb in idv.key_blocks:
                if kb != idv.reference_key:
                    kb.mute = True
                    n += 1
            idv.update_tag()
    return n


def mute_drivers(rig) -> int:
    n = 0
    for idv in character_ids(rig):
        ad = getattr(idv, "animation_data", None)
        if ad is not None:
            for fc in ad.drivers:
                fc.mute = True
                n += 1
        idv.update_tag()
    return n


def hide_corrective_modifiers(rig) -> int:
    n = 0
    for child in rig.children_recursive:
        for mod in getattr(child, "modifiers", ()):
            if mod.type == "NODES" and "Correctives" in mod.name:
                mod.show_viewport = False
                n += 1
    return n


def bare_copy(rig, body, scene):
    """A copy of the armature without drivers (the shaped pose channels made static) and a copy of
    the body mesh without shape keys, deformed only by an Armature modifier."""
    import bpy

    dg = bpy.context.evaluated_depsgraph_get()
    rig_ev = rig.evaluated_get(dg)
    arm = rig.data.copy()
    bare = bpy.data.objects.new("bare_rig", arm)
    scene.collection.objects.link(bare)
    bare.matrix_world = rig.matrix_world
    scene.view_layers[0].update()  # gives the new object its pose
    for pb, src in zip(bare.pose.bones, rig_ev.pose.bones):
        pb.rotation_mode = src.rotation_mode
        pb.location = src.location
        pb.scale = src.scale
        pb.rotation_euler = src.rotation_euler
    me = body.data.copy()
    bare_body = bpy.data.objects.new("bare_body", me)
    scene.collection.objects.link(bare_body)
    if me.shape_keys is not None:
        bare_body.shape_key_clear()
    for vg in body.vertex_groups:  # names live on the mesh since Blender 3.0; older versions need them
        if vg.name not in bare_body.vertex_groups:
            bare_body.vertex_groups.new(name=vg.name)
    bare_body.parent = bare
    mod = bare_body.modifiers.new("armature", "ARMATURE")
    mod.object = bare
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False
    mod.use_deform_preserve_volume = False
    return bare, bare_body


def random_poses(model, frames: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((model.num_joints, 3), -0.5)))
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((model.num_joints, 3), 0.5)))
    poses = rng.uniform(lo, hi, size=(frames, model.num_joints, 3)) * 0.6
    poses[:, :2] = 0.0
    return poses


def make_action(rig, model, poses: np.ndarray):
    """Key every bone on every frame (frames 1..F) and return the action."""
    from atlas_addon import character

    order = character.bone_order(rig, model)
    pbs = rig.pose.bones
    for f in range(poses.shape[0]):
        for pb, j in zip(pbs, order):
            pb.rotation_euler = [float(x) for x in poses[f, j]]
            pb.keyframe_insert("rotation_euler", frame=f + 1)
    return rig.animation_data.action


def assign_action(obj, action) -> None:
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = action
    if hasattr(ad, "action_slot") and ad.action_slot is None and len(action.slots):
        ad.action_slot = action.slots[0]


def measure_pose(cfg: Config, repeat: int) -> None:
    rig = cfg.rig
    with cfg.override():
        samples = []
        for _ in range(repeat + WARMUP):
            name = cfg.movable[(7 * cfg.i) % len(cfg.movable)]
            delta = 0.05 if cfg.i % 2 == 0 else -0.05
            cfg.i += 1
            pb = rig.pose.bones[name]
            with _Clock() as clock:
                e = pb.rotation_euler
                pb.rotation_euler = (e[0] + delta, e[1], e[2])  # RNA set tags the pose, as the UI does
                cfg.read_mesh()
            samples.append(clock.sample)
        cfg.pose += samples[WARMUP:]


def measure_frames(cfg: Config, frames: int, repeat: int, configs: list[Config] | None = None) -> list[tuple]:
    scene = cfg.scene
    out = []
    with cfg.override():
        scene.frame_set(1)
        for k in range(repeat + WARMUP):
            f = 1 + (k % frames)
            with _Clock() as clock:
                scene.frame_set(f)
                for c in configs or [cfg]:
                    c.read_mesh()
            out.append(clock.sample)
    return out[WARMUP:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=12, help="samples per configuration and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=24, help="animated frames (every bone keyed)")
    ap.add_argument("--characters", type=int, default=10, help="characters in the crowd scene (0 = skip)")
    ap.add_argument("--model", type=str, default="", help="model file (default: the built-in body)")
    args = ap.parse_args(argv)

    import bpy

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core import load_model
    from atlas_addon.core.correctives import CorrectiveState
    from atlas_addon.drivers.correctives import evaluator

    has_memo = hasattr(CorrectiveState, "MEMO_BYTES")  # (the script also runs on older versions)

    atlas_addon.register()
    model = load_model(args.model or None)
    preset = (model.preset_names or [None])[0]
    poses = random_poses(model, args.frames)
    bpy.ops.wm.read_homefile(use_empty=True)
    print(
        f"Blender {bpy.app.version_string} (bpy module), numpy {np.__version__}; model '{model.name}': "
        f"{model.num_vertices} vertices, {model.num_joints} joints, correctives {model.has_correctives}"
    )

    def new_character(label: str):
        scene = bpy.data.scenes.new(label)
        with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
            rig = api.create_human(bpy.context, model=args.model or None, preset=preset)
            body = api.body_of(rig)
            p = api.get_params(rig)
            p.pose = poses[0]
            api.set_params(rig, p)
            bpy.context.view_layer.update()
        return scene, rig, body

    t_build = time.perf_counter()
    labels = [
        "as built, live correctives off",
        "as built, live correctives on",
        "GN corrective modifier hidden",
        "  + shape keys muted",
        "  + drivers muted",
        "bare mesh + Armature modifier",
    ]
    configs: list[Config] = []
    action = None
    for k, label in enumerate(labels[:5]):
        scene, rig, body = new_character(label)
        with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
            if action is None:
                action = make_action(rig, model, poses)
            else:
                assign_action(rig, action)
            api.set_correctives_enabled(rig, k == 1)
            if k >= 2:
                hide_corrective_modifiers(rig)
            if k >= 3:
                mute_shape_keys(rig)
            if k >= 4:
                mute_drivers(rig)
            bpy.context.view_layer.update()
        configs.append(Config(label, scene, rig, body))
    # the bare reference, from the as-built character's evaluated skeleton
    src = configs[1]
    scene = bpy.data.scenes.new(labels[5])
    with src.override():
        bare, bare_body = bare_copy(src.rig, src.body, scene)
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        assign_action(bare, action)
        bpy.context.view_layer.update()
    configs.append(Config(labels[5], scene, bare, bare_body))

    # row 2 again in its own scene, measured with nothing remembered (the first-pass row)
    scene, rig, body = new_character("first pass")
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        assign_action(rig, action)
        bpy.context.view_layer.update()
    first = Config("first pass", scene, rig, body)

    crowd: list[Config] = []
    bare_crowd: list[Config] = []
    if args.characters > 0:
        cscene = bpy.data.scenes.new("crowd")
        names = list(model.preset_names) or [None]
        with bpy.context.temp_override(scene=cscene, view_layer=cscene.view_layers[0]):
            for n in range(args.characters):
                rig = api.create_human(bpy.context, model=args.model or None, preset=names[n % len(names)])
                rig.location = (1.0 * n, 0.0, 0.0)
                assign_action(rig, action)
                crowd.append(Config(f"crowd {n}", cscene, rig, api.body_of(rig)))
            bpy.context.view_layer.update()
        # the reference crowd: as many bare copies in a scene of their own (what Blender itself adds)
        bscene = bpy.data.scenes.new("bare crowd")
        for n, c in enumerate(crowd):
            with c.override():
                b, bb = bare_copy(c.rig, c.body, bscene)
            b.location = (1.0 * n, 0.0, 0.0)
            bare_crowd.append(Config(f"bare crowd {n}", bscene, b, bb))
        bscene.view_layers[0].update()
    print(f"set-up {time.perf_counter() - t_build:.1f} s; measuring {args.rounds} rounds x {args.repeat} samples")

    # parity sanity check of the real configuration (correctives on), on a posed frame
    with src.override():
        src.scene.frame_set(max(1, args.frames // 2))
        p = api.get_params(src.rig)
        out = model.forward(p, correctives=True)
        parity = float(np.abs(api.evaluated_vertices(src.rig) - out.vertices).max())

    # interleaved rounds: every configuration measured in every round
    frame_samples: dict[str, list[float]] = {c.label: [] for c in configs}
    crowd_pose: list[float] = []
    bare_crowd_pose: list[float] = []
    crowd_frame: list[float] = []
    first_pass: list[tuple] = []
    for _round in range(args.rounds):
        for cfg in configs:  # pose changes need the action off (else the pose is the action's)
            ad = cfg.rig.animation_data
            ad.action = None
            measure_pose(cfg, args.repeat)
            assign_action(cfg.rig, action)
            frame_samples[cfg.label] += measure_frames(cfg, args.frames, args.repeat)
        # the correctives on a first pass: nothing remembered (an animation played the first time, a render)
        keep = getattr(CorrectiveState, "MEMO_BYTES", 0)
        if has_memo:
            CorrectiveState.MEMO_BYTES = 0
            evaluator.clear_memos(first.rig)
        try:
            first_pass += measure_frames(first, args.frames, args.repeat)
        finally:
            if has_memo:
                CorrectiveState.MEMO_BYTES = keep
        if crowd:
            for c in crowd:
                c.rig.animation_data.action = None
            for k in range(args.repeat):
                for group, out in ((crowd, crowd_pose), (bare_crowd, bare_crowd_pose)):
                    c = group[k % len(group)]
                    before = len(c.pose)
                    measure_pose(c, 1)
                    out += c.pose[before:]
            for c in crowd:
                assign_action(c.rig, action)
            n = len(crowd)
            crowd_frame += [(w / n, c / n) for w, c in measure_frames(crowd[0], args.frames, args.repeat, crowd)]

    # ------------------------------------------------------------------ sliders (correctives on)
    slider_rows = []
    with src.override():
        src.rig.animation_data.action = None
        a = src.rig.atlas
        for name, coll in (
            ("surface shape", a.shape),
            ("expression", a.expression),
            ("skeleton latent", a.skeleton),
            ("attribute", a.attributes),
        ):
            if not len(coll):
                continue
            samples = []
            for i in range(args.repeat * args.rounds + WARMUP):
                with _Clock() as clock:
                    coll[0].value = 0.3 + 0.01 * (i % 7)  # the update callback tags, as in the UI
                    src.read_mesh()
                samples.append(clock.sample)
            slider_rows.append((name, samples[WARMUP:]))

    # ------------------------------------------------------------------ report
    bare = configs[-1]
    print(
        "\nmedians; wall = elapsed time (what the user waits for), cpu = process CPU time of all threads "
        "(the work, less sensitive to other processes on a shared machine); ratio = to the bare row"
    )
    head = f"{'configuration':34}{'pose change (wall / cpu)':>30}{'played frame (wall / cpu)':>32}"
    print(head)
    rows = {}
    for cfg in configs:
        vals = [_median_ms(cfg.pose, 0), _median_ms(cfg.pose, 1)]
        vals += [_median_ms(frame_samples[cfg.label], 0), _median_ms(frame_samples[cfg.label], 1)]
        rows[cfg.label] = vals
    ref = rows[bare.label]
    for label, v in rows.items():
        print(
            f"{label:34}{v[0]:7.2f} /{v[1]:6.2f} ms {v[0] / ref[0]:5.2f}x /{v[1] / ref[1]:5.2f}x"
            f"{v[2]:8.2f} /{v[3]:6.2f} ms {v[2] / ref[2]:5.2f}x /{v[3] / ref[3]:5.2f}x"
        )
    on = rows[configs[1].label]
    fp = [_median_ms(first_pass, 0), _median_ms(first_pass, 1)]
    print(
        f"{'  on, played frame, first pass':34}{'':30}{fp[0]:8.2f} /{fp[1]:6.2f} ms {fp[0] / ref[2]:5.2f}x /"
        f"{fp[1] / ref[3]:5.2f}x   (nothing remembered: each pose evaluated by the network)"
    )
    print(
        f"\ngoal: live correctives on <= 2.0x bare: pose change {on[0] / ref[0]:.2f}x wall / "
        f"{on[1] / ref[1]:.2f}x cpu, "
        f"played frame {on[2] / ref[2]:.2f}x wall / {on[3] / ref[3]:.2f}x cpu"
    )
    if crowd:
        cp = [_median_ms(crowd_pose, k) for k in (0, 1)]
        cf = [_median_ms(crowd_frame, k) for k in (0, 1)]
        bp = [_median_ms(bare_crowd_pose, k) for k in (0, 1)]
        print(
            f"{len(crowd)} characters in one scene (correctives on): pose change of one {cp[0]:.2f} / {cp[1]:.2f} ms "
            f"({cp[0] / on[0]:.2f}x / {cp[1] / on[1]:.2f}x the single character); played frame of all, per "
            f"character {cf[0]:.2f} / {cf[1]:.2f} ms ({cf[0] / on[2]:.2f}x / {cf[1] / on[3]:.2f}x the single character)"
        )
        print(
            f"{len(bare_crowd)} bare copies in one scene (reference): pose change of one {bp[0]:.2f} / {bp[1]:.2f} ms "
            f"({bp[0] / ref[0]:.2f}x / {bp[1] / ref[1]:.2f}x the single bare copy: Blender's own growth)"
        )
    print("\nslider -> evaluated mesh (as built, correctives on; goal <= 16 ms), wall / cpu:")
    for name, samples in slider_rows:
        print(
            f"  {name:18}{_median_ms(samples, 0):8.2f} / {_median_ms(samples, 1):5.2f} ms"
            f"   (slowest {1e3 * max(s[0] for s in samples):.2f} ms)"
        )
    print(f"\nparity (correctives on, played frame) with Model.forward: {parity:.2e} m")
    print(f"live correctives of row 2: {evaluator.stats(src.rig)}")
    print(f"add-on: {Path(atlas_addon.__file__).resolve().parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
