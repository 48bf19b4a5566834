"""Runtime caches: one registry, one policy (docs/architecture.md, "Caches").

Every runtime cache of the add-on is created here, by name, with its lifetime and a line saying what
it holds; :func:`clear` is the only way they are emptied, and :mod:`atlas_addon.registration` owns
the only handlers that call it. The policy:

* **Nothing in a cache is the truth.** Every value can be recomputed from the .blend data or a model
  file, so dropping a cache costs only time; persistent state lives on the objects (``Object.atlas``).
* **BLEND** caches hold what is derived from Blender data (a rig's bone order, a character's live
  corrective state, the Create panel's enum items). They are keyed by the datablock's
  ``session_uid`` — unique per datablock for the session and unchanged by renames, unlike names or
  ``as_pointer()`` (an address Blender reuses after undo) — and each entry also keeps a cheap
  signature of what it was derived from, checked on use. They are dropped on ``load_pre``,
  ``load_post``, ``undo_post``, ``redo_post`` and unregister: undo/redo and loads replace datablocks.
* **MODEL** caches hold what is derived from a model file's contents (loaded models, rig
  fingerprints, measurers). They are keyed by the file's identity (resolved path, mtime, size) or
  by the :class:`~atlas_addon.core.model.Model` object itself (weakly: the entry goes with the
  model). A model never changes once loaded, so undo cannot make them stale; they are dropped on
  unregister only (which frees the models' memory when the add-on is disabled).

bpy-free on purpose: the core's own caches (models, measurers) are in the registry too.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Iterator
from enum import StrEnum
from typing import Any

__all__ = ["Cache", "Lifetime", "ModelCache", "cache", "clear", "model_cache", "registered"]


class Lifetime(StrEnum):
    BLEND = "blend"  # derived from Blender data: dropped on load, undo, redo and unregister
    MODEL = "model"  # derived from a model file's contents: dropped on unregister


class Cache(dict):
    """A registered cache keyed by a datablock's ``session_uid`` (BLEND) or a file identity (MODEL)."""

    def __init__(self, name: str, lifetime: Lifetime, doc: str):
        super().__init__()
        self.name, self.lifetime, self.doc = name, lifetime, doc

    def __repr__(self) -> str:
        return f"<Cache {self.name!r} ({self.lifetime}, {len(self)} entries)>"


class ModelCache(weakref.WeakKeyDictionary):
    """A registered MODEL cache keyed by :class:`~atlas_addon.core.model.Model` objects (weakly)."""

    def __init__(self, name: str, doc: str):
        super().__init__()
        self.name, self.lifetime, self.doc = name, Lifetime.MODEL, doc

    def __repr__(self) -> str:
        return f"<ModelCache {self.name!r} ({len(self)} entries)>"


_REGISTRY: dict[str, Cache | ModelCache] = {}
_LOCK = threading.Lock()


def _register(c: Any) -> Any:
    with _LOCK:
        old = _REGISTRY.get(c.name)
        if old is not None:  # a module reloaded (add-on reload): keep one cache per name
            old.clear()
        _REGISTRY[c.name] = c
    return c


def cache(name: str, lifetime: Lifetime, doc: str) -> Cache:
    """A new registered dict cache (module level, once per name)."""
    return _register(Cache(name, Lifetime(lifetime), doc))


def model_cache(name: str, doc: str) -> ModelCache:
    """A new registered cache keyed weakly by model objects."""
    return _register(ModelCache(name, doc))


def clear(lifetime: Lifetime | None = None) -> None:
    """Empty every registered cache of ``lifetime`` (all of them when None)."""
    with _LOCK:
        targets = list(_REGISTRY.values())
    for c in targets:
        if lifetime is None or c.lifetime == lifetime:
            c.clear()


def registered() -> Iterator[Cache | ModelCache]:
    """The registered caches (for docs, diagnostics and tests)."""
    with _LOCK:
        return iter(list(_REGISTRY.values()))
