"""Exact references at any k x k sub-pixel centres, made on demand and cached under ``out/refcache``.

An external tracer that traces 4 x 4 centres needs a reference traced at those very points, with its own
conditioning mask; the store holds each scene's own spp only. Mitsuba's llvm variant makes one in about a
second or two (twenty renders with the conditioning). A cache entry is a folder named by everything it depends on
(scene digest, spp, integrator, translator and conditioning versions, Mitsuba's variant), written in a
private temporary folder and renamed into place in one step, so that parallel workers (pytest-xdist) and
interrupted runs never see half an entry: the first rename wins and the others are discarded.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from scenes import Scene
from scenes.images import ImageError

from . import conditioning, integrator, store


def cache_root() -> Path:
    return Path(os.environ.get("WHITTED_CACHE") or Path.cwd() / "out" / "refcache")


def _entry(scene: Scene, spp: int) -> Path:
    from .variant import choose
    tag = (f"{scene.digest[:16]}-c{spp}-i{integrator.VERSION}-t{store.TRANSLATOR_VERSION}"
           f"-k{conditioning.VERSION}-{choose().variant}")
    return cache_root() / store.scene_key(scene.path) / tag


def exact_reference(scene: Scene, spp: int) -> store.Reference:
    """The exact reference of ``scene`` at spp = k^2 centres: the stored one when spp is the scene's own,
    else a cached (or newly made) one."""
    if spp == scene.render.spp:
        return store.load(scene, kinds=("exact",))
    entry = _entry(scene, spp)
    if not (entry / "meta.json").exists():
        _make(scene, spp, entry)
    try:
        return _read(scene, entry)
    except (ImageError, OSError, ValueError, KeyError):  # damaged: make it again, once
        shutil.rmtree(entry, ignore_errors=True)
        _make(scene, spp, entry)
        return _read(scene, entry)


def _make(scene: Scene, spp: int, entry: Path) -> None:
    from .render import render_whitted
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=entry.parent))
    try:
        r = render_whitted(scene, spp=spp, pattern="centers")
        cond, info = store.measure_conditioning(scene, r.image, spp, r.components)
        store.write_exact(tmp / "exact.exr", r)
        cond.write(tmp / "conditioning.exr")
        meta = {"scene_digest": scene.digest, "cache": True, **store._versions(),
                "images": {"exact": {"spp": spp, "pattern": "centers", "seed": 0, "seconds": r.seconds,
                                     "aovs": list(r.aovs), "components": list(r.components)},
                           "conditioning": info}}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2))
        try:
            os.rename(tmp, entry)  # atomic; fails if another worker got there first
        except OSError:
            if not (entry / "meta.json").exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _read(scene: Scene, entry: Path) -> store.Reference:
    meta = json.loads((entry / "meta.json").read_text())
    if not isinstance(meta, dict) or meta.get("scene_digest") != scene.digest:
        raise ValueError(f"{entry}: not this scene's reference")
    ref = store.Reference(key=store.scene_key(scene.path), meta=meta)
    store.read_exact(ref, entry / "exact.exr", entry / "conditioning.exr")
    return ref
