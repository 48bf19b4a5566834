"""Fixtures shared by the unit tests (no bpy)."""

import pytest

from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module", params=["test_model", "default_body"])
def any_model(request):
    if request.param == "default_body":
        from atlas_addon.core.model import default_model_path, load_model

        if not default_model_path().is_file():
            pytest.skip("DEFAULT BODY MISSING: atlas_addon/data/atlas_default.npz not built")
        return load_model()
    return make_test_model()


@pytest.fixture(scope="module")
def default_body():
    """The built-in default body alone, for properties only a realistic body has."""
    from atlas_addon.core.model import default_model_path, load_model

    if not default_model_path().is_file():
        pytest.skip("DEFAULT BODY MISSING: atlas_addon/data/atlas_default.npz not built")
    return load_model()
