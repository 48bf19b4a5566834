"""A model file that would break the build is refused at load, before Blender is touched.

Issue 8: joint names longer than Blender's 63 bytes made ``create_human`` fail with a raw
``KeyError`` after half an armature was built (Blender truncated the bone names). The format now
refuses such files (docs/model_format.md §3), so nothing is created.
"""

import json

import bpy
import numpy as np
import pytest

from atlas_addon import api
from atlas_addon.core import errors as E
from atlas_addon.core import model_format as fmt
from atlas_addon.core.testing import make_test_model


def _write(path, arrays, meta):
    """Write without validation (write_npz would refuse), like a third-party converter."""
    import io
    import zipfile

    with zipfile.ZipFile(path, "w") as zf:
        for key, arr in {**arrays, "metadata": fmt.metadata_array(meta)}.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arr))
            zf.writestr(key + ".npy", buf.getvalue())
    return str(path)


@pytest.mark.parametrize(
    "change",
    [
        lambda m: m["joint_names"].__setitem__(3, "spine_" + "x" * 60),  # 66 bytes: truncated by Blender
        lambda m: m["joint_names"].__setitem__(3, ""),
        lambda m: m["expression_names"].__setitem__(0, "é" * 40),  # shape-key names have the same limit
    ],
    ids=["joint name over 63 bytes", "empty joint name", "expression name over 63 bytes"],
)
def test_bad_names_are_refused_before_anything_is_built(tmp_path, change):
    model = make_test_model(ring=8, rings_per_tube=3)
    meta = json.loads(json.dumps(model.metadata))
    change(meta)
    path = _write(tmp_path / "bad.npz", dict(model.arrays), meta)
    before = (len(bpy.data.objects), len(bpy.data.armatures), len(bpy.data.meshes))
    with pytest.raises(E.MetadataError):
        api.create_human(bpy.context, model=path)
    assert (len(bpy.data.objects), len(bpy.data.armatures), len(bpy.data.meshes)) == before
