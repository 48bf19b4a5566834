"""Every panel's draw() runs against a recording layout (no UI needed) and shows what it should."""

from types import SimpleNamespace

import bpy

from atlas_addon import api
from atlas_addon.core.measure import measure
from atlas_addon.ui.panels import PANEL_CLASSES


class Recorder:
    """A fake ``UILayout``: records every call; containers return child recorders."""

    CONTAINERS = ("row", "column", "box", "split", "column_flow", "grid_flow")

    def __init__(self, log=None, path="layout"):
        self.log = log if log is not None else []
        self.path = path
        self.enabled = True
        self.active = True
        self.alert = False
        self.scale_y = 1.0

    def __getattr__(self, name):
        def call(*args, **kwargs):
            entry = SimpleNamespace(kind=name, args=args, kwargs=kwargs, path=self.path, result=None)
            self.log.append(entry)
            if name in self.CONTAINERS:
                entry.result = Recorder(self.log, f"{self.path}.{name}")
            elif name == "operator":
                entry.result = SimpleNamespace(idname=args[0])
            return entry.result

        return call

    # helpers for assertions
    def calls(self, kind):
        return [e for e in self.log if e.kind == kind]

    def props(self, attr=None):
        return [e for e in self.calls("prop") if attr is None or e.args[1] == attr]

    def labels(self):
        return [e.kwargs.get("text", "") for e in self.calls("label")]

    def operators(self):
        return [e.result for e in self.calls("operator")]


def _draw(panel_cls, context):
    self = SimpleNamespace(layout=Recorder())
    panel_cls.draw(self, context)
    return self.layout


def _context(obj=None):
    return SimpleNamespace(active_object=obj, scene=bpy.context.scene, view_layer=bpy.context.view_layer)


def test_all_panels_in_the_sidebar():
    parent = {c.bl_idname: getattr(c, "bl_parent_id", "") for c in PANEL_CLASSES}
    for cls in PANEL_CLASSES:
        assert cls.bl_space_type == "VIEW_3D" and cls.bl_region_type == "UI" and cls.bl_category == "ATLAS"
        assert cls.bl_idname.startswith("ATLAS_PT_")
        # top level, a section of it, or a sub-section of a section (Pose > Hands)
        p = cls.bl_parent_id if cls.bl_idname != "ATLAS_PT_main" else ""
        assert cls.bl_idname == "ATLAS_PT_main" or p == "ATLAS_PT_main" or parent.get(p) == "ATLAS_PT_main"


def test_panels_without_character(test_model_path):
    ctx = _context(None)
    lay = _draw(PANEL_CLASSES[0], ctx)
    assert any("No ATLAS character" in t for t in lay.labels())
    create = next(c for c in PANEL_CLASSES if c.bl_idname == "ATLAS_PT_create")
    lay = _draw(create, ctx)
    ops = lay.operators()
    assert [o.idname for o in ops] == ["atlas.add_human"] and ops[0].use_scene_settings is True
    assert {e.args[1] for e in lay.props()} >= {"model_path", "use_random", "preset"}
    for cls in PANEL_CLASSES:
        if cls.bl_idname not in ("ATLAS_PT_main", "ATLAS_PT_create", "ATLAS_PT_fit"):  # Fit can make a new one
            assert not cls.poll(ctx), cls.bl_idname


def test_character_panels(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    model = api.model_of(rig)
    api.set_params(rig, api.get_params(rig))
    for obj in (rig, rig.atlas.body):  # the body mesh selects its character too
        ctx = _context(obj)
        for cls in PANEL_CLASSES:
            if hasattr(cls, "poll"):
                assert cls.poll(ctx), cls.bl_idname
            lay = _draw(cls, ctx)
            assert lay.log, cls.bl_idname

    ctx = _context(rig)
    by_id = {c.bl_idname: c for c in PANEL_CLASSES}
    main = _draw(by_id["ATLAS_PT_main"], ctx)
    assert rig.name in main.labels()

    # Body: first min(S, 10) sliders, then all when "show all"
    body = _draw(by_id["ATLAS_PT_body"], ctx)
    assert len(body.props("value")) == min(model.num_shape, 10)
    assert any(o.idname == "atlas.reset_params" and o.group == "SHAPE" for o in body.operators())
    rig.atlas.show_all_shapes = True
    assert len(_draw(by_id["ATLAS_PT_body"], ctx).props("value")) == model.num_shape

    # Skeleton: every latent; attribute groups collapsed with a reset button each; expanded shows sliders
    sk = _draw(by_id["ATLAS_PT_skeleton"], ctx)
    assert len(sk.props("value")) == model.num_skeleton
    groups = list(dict.fromkeys(model.attribute_groups))
    resets = [o for o in sk.operators() if o.idname == "atlas.reset_params" and o.group == "ATTRIBUTE_GROUP"]
    assert [o.name for o in resets] == groups
    for ui in rig.atlas.attribute_groups_ui:
        ui.expanded = True
    sk = _draw(by_id["ATLAS_PT_skeleton"], ctx)
    assert len(sk.props("value")) == model.num_skeleton + model.num_attributes

    # Face: grouped expressions
    for ui in rig.atlas.expression_groups_ui:
        ui.expanded = True
    face = _draw(by_id["ATLAS_PT_face"], ctx)
    assert len(face.props("value")) == model.num_expression
    assert {o.name for o in face.operators() if o.group == "EXPRESSION_GROUP"} == {"jaw", "mouth"}

    # Measurements: four values in cm that equal core.measure
    ms = _draw(by_id["ATLAS_PT_measurements"], ctx)
    want = measure(model, api.get_params(rig)).cm()
    labels = ms.labels()
    assert f"{want['height']:.1f} cm" in labels and f"{want['arm_span']:.1f} cm" in labels
    assert f"{want['leg_length']:.1f} cm" in labels and f"{want['shoulder_width']:.1f} cm" in labels
    rig.atlas.skeleton[0].value = 2.0
    want2 = measure(model, api.get_params(rig)).cm()
    assert f"{want2['height']:.1f} cm" in _draw(by_id["ATLAS_PT_measurements"], ctx).labels()
    assert want2["height"] > want["height"]

    # Pose: presets and zero pose; correctives toggle only when the model has them
    pose = _draw(by_id["ATLAS_PT_pose"], ctx)
    kinds = [o.kind for o in pose.operators() if o.idname == "atlas.pose_preset"]
    assert kinds == ["REST", "A_POSE", "T_POSE", "DEMO"]
    assert any(o.idname == "atlas.clear_pose" for o in pose.operators())
    assert bool(pose.props("correctives")) == model.has_correctives
    rig.atlas.has_correctives = False
    pose = _draw(by_id["ATLAS_PT_pose"], ctx)
    assert not pose.props("correctives") and any("No pose correctives" in t for t in pose.labels())


def test_panels_survive_a_missing_model(test_model_path, tmp_path):
    import shutil

    path = tmp_path / "moved.npz"
    shutil.copy(test_model_path, path)
    rig = api.create_human(bpy.context, model=str(path))
    path.unlink()
    ctx = _context(rig)
    for cls in PANEL_CLASSES:
        _draw(cls, ctx)  # never raises
    main = _draw(PANEL_CLASSES[0], ctx)
    assert any("Model not available" in t for t in main.labels())
