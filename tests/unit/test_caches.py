"""The runtime-cache registry (core/caches.py): one policy for every cache of the add-on."""

import gc

from atlas_addon.core import caches, load_model
from atlas_addon.core import measure as measure_mod
from atlas_addon.core.testing import make_test_model


def test_core_caches_are_registered_with_a_lifetime_and_a_description():
    by_name = {c.name: c for c in caches.registered()}
    assert by_name["models"].lifetime == caches.Lifetime.MODEL
    assert by_name["measurers"].lifetime == caches.Lifetime.MODEL
    for c in by_name.values():
        assert c.lifetime in tuple(caches.Lifetime) and c.doc


def test_clear_by_lifetime():
    blend = caches.cache("test_blend", caches.Lifetime.BLEND, "test")
    model = caches.cache("test_model", caches.Lifetime.MODEL, "test")
    try:
        blend[1] = model[1] = "x"
        caches.clear(caches.Lifetime.BLEND)
        assert not blend and model
        caches.clear()
        assert not model
    finally:
        caches._REGISTRY.pop("test_blend")
        caches._REGISTRY.pop("test_model")


def test_model_caches_are_keyed_weakly_by_the_model():
    c = caches.model_cache("test_weak", "test")
    try:
        m = make_test_model(ring=8, rings_per_tube=3)
        c[m] = "fingerprint"
        assert c[m] == "fingerprint"
        del m
        gc.collect()
        assert len(c) == 0
    finally:
        caches._REGISTRY.pop("test_weak")


def test_measurers_and_models_live_in_the_registry(tmp_path):
    path = tmp_path / "m.npz"
    make_test_model(ring=8, rings_per_tube=3).save(path)
    m = load_model(path)
    measure_mod.measure(m)
    assert m in measure_mod._MEASURERS
    assert load_model(path) is m  # cached by file identity
    caches.clear(caches.Lifetime.BLEND)
    assert load_model(path) is m  # BLEND resets (undo, load) never drop models
    caches.clear(caches.Lifetime.MODEL)
    assert load_model(path) is not m and m not in measure_mod._MEASURERS
