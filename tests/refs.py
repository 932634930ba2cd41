"""The stored references of the shipped scenes, read once per test process: they are read-only here, and
reading one (its EXR files decoded) took a tenth of a second, as long as a verdict's own checks."""
from __future__ import annotations

from reference import store

_loaded: dict = {}


def load(scene, kinds=None):
    """store.load(scene, kinds), the same object for the same scene file and kinds (do not modify it)."""
    key = (str(scene.path), scene.digest, None if kinds is None else tuple(kinds))
    if key not in _loaded:
        _loaded[key] = store.load(scene) if kinds is None else store.load(scene, kinds=kinds)
    return _loaded[key]
