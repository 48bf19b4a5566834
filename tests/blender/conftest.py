"""Blender tests on the bpy module: the add-on is registered once at import (shared by the whole
session); an autouse fixture gives every test an empty file. Tests run on the synthetic test model
(saved to a temporary .npz, so the model-file path is always exercised) and on the built-in default
body. If the default body file is missing the default-body cases are SKIPPED WITH A LOUD REASON
(set ATLAS_REQUIRE_DEFAULT=1 to make them fail instead): the default body is meant to be committed.
``ATLAS_TEST_DEFAULT_MODEL=PATH`` runs the default-body cases on another file (a fresh build).
"""

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import atlas_addon  # noqa: E402
from atlas_addon.core import load_model  # noqa: E402
from atlas_addon.core.model import default_model_path  # noqa: E402
from atlas_addon.core.testing import make_test_model  # noqa: E402
from atlas_addon.operators import base as op_base  # noqa: E402

atlas_addon.register()
op_base.RERAISE = True  # operators re-raise in tests (the reporting path is tested explicitly)

DEFAULT_MISSING = (
    "DEFAULT BODY MISSING: atlas_addon/data/atlas_default.npz is not built yet; "
    "default-body cases skipped (ATLAS_REQUIRE_DEFAULT=1 turns this into a failure)"
)


@pytest.fixture(scope="session")
def test_model_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("models") / "atlas_test_model.npz"
    make_test_model().save(path)
    return str(path)


def _default_path_or_skip():
    override = os.environ.get("ATLAS_TEST_DEFAULT_MODEL")  # e.g. a fresh build not yet committed
    if override:
        return override
    path = default_model_path()
    if not path.is_file():
        if os.environ.get("ATLAS_REQUIRE_DEFAULT") == "1":
            pytest.fail(DEFAULT_MISSING)
        pytest.skip(DEFAULT_MISSING)
    return str(path)


@pytest.fixture(scope="session")
def default_body_path():
    """Path of the default body alone, for properties only it has (fingers, hand basis, LODs) and
    for module-scoped fixtures (skipped / failed loudly when missing, as above)."""
    return _default_path_or_skip()


@pytest.fixture(params=["test_model", "default_body"])
def model_path(request, test_model_path):
    """Path of each model the Blender layer is checked on."""
    if request.param == "default_body":
        return _default_path_or_skip()
    return test_model_path


@pytest.fixture
def model(model_path):
    return load_model(model_path)


@pytest.fixture(autouse=True)
def empty_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    op_base.RERAISE = True


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
