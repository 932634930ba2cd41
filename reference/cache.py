"""Exact references at any k x k sub-pixel centres, made on demand and cached under ``out/refcache``.

An external tracer that traces 4 x 4 centres needs a reference traced at those very points, with its own
conditioning mask; the store holds each scene's own spp only. Mitsuba's llvm variant makes one in 7 to 25 s
for a canonical scene at 16 spp on two cores (twenty renders of 786k samples with the conditioning). A
cache entry is a folder named by everything it depends on
(scene digest, spp, integrator, translator and conditioning versions, Mitsuba's variant), written in a
private temporary folder and renamed into place in one step, so that parallel workers (pytest-xdist) and
interrupted runs never see half an entry: the first rename wins and the others are discarded.

An entry is trusted only as far as it checks: meta.json records the sha256 of each file, and the images'
sizes and the named layers are checked on use. A damaged entry (edited, truncated, a file where a folder
should be) is made again, once. Temporary folders of runs killed outright (``.tmp-<pid>-*`` of a process
that is gone) are removed by the next run.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from scenes import Scene
from scenes.images import ImageError

from . import conditioning, integrator, store
from .supervise import pid_alive

CACHE_FORMAT = 2  # bump when an entry's files or meta.json change
FILES = ("exact.exr", "conditioning.exr")


class DamagedEntry(ValueError):
    pass


def cache_root() -> Path:
    return Path(os.environ.get("WHITTED_CACHE") or Path.cwd() / "out" / "refcache")


def _entry(scene: Scene, spp: int) -> Path:
    from .variant import choose
    tag = (f"{scene.digest[:16]}-c{spp}-i{integrator.VERSION}-t{store.TRANSLATOR_VERSION}"
           f"-k{conditioning.VERSION}-f{CACHE_FORMAT}-{choose().variant}")
    return cache_root() / store.scene_key(scene.path) / tag


def exact_reference(scene: Scene, spp: int) -> store.Reference:
    """The exact reference of ``scene`` at spp = k^2 centres: the stored one when spp is the scene's own,
    else a cached (or newly made) one."""
    if spp == scene.render.spp:
        return store.load(scene, kinds=("exact",))
    entry = _entry(scene, spp)
    _sweep(entry.parent)
    if not entry.is_dir() or entry.is_symlink() or not (entry / "meta.json").is_file():
        _discard(entry)
        _make(scene, spp, entry)
    try:
        return _read(scene, spp, entry)
    except (DamagedEntry, ImageError, OSError, ValueError, KeyError, TypeError, AttributeError, IndexError):
        _discard(entry)  # damaged: make it again, once (a second failure is the cache's own fault: it raises)
        _make(scene, spp, entry)
        return _read(scene, spp, entry)


def _discard(entry: Path) -> None:
    if entry.is_symlink() or entry.is_file():
        entry.unlink()
    elif entry.exists():
        shutil.rmtree(entry, ignore_errors=True)


def _sweep(parent: Path) -> None:
    """Removes the temporary folders of runs that were killed while they made an entry."""
    if not parent.is_dir():
        return
    for p in parent.glob(".tmp-*"):
        parts = p.name.split("-")
        if len(parts) >= 3 and parts[1].isdigit() and not pid_alive(int(parts[1])):
            shutil.rmtree(p, ignore_errors=True)


def _make(scene: Scene, spp: int, entry: Path) -> None:
    from .render import render_whitted
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{os.getpid()}-", dir=entry.parent))
    try:
        r = render_whitted(scene, spp=spp, pattern="centers")
        cond, info = store.measure_conditioning(scene, r.image, spp, r.components)
        store.write_exact(tmp / "exact.exr", r)
        cond.write(tmp / "conditioning.exr")
        meta = {"scene_digest": scene.digest, "cache": True, "cache_format": CACHE_FORMAT, **store._versions(),
                "files": {f: store._sha(tmp / f) for f in FILES},
                "images": {"exact": {"spp": spp, "pattern": "centers", "seed": 0, "seconds": r.seconds,
                                     "aovs": list(r.aovs), "components": list(r.components)},
                           "conditioning": info}}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's folder is private; an entry is an ordinary folder
        try:
            os.rename(tmp, entry)  # atomic; fails if another worker got there first
        except OSError:
            if not (entry / "meta.json").exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _read(scene: Scene, spp: int, entry: Path) -> store.Reference:
    meta = json.loads((entry / "meta.json").read_text())
    if not isinstance(meta, dict) or meta.get("scene_digest") != scene.digest:
        raise DamagedEntry(f"{entry}: not this scene's reference")
    files, images = meta.get("files"), meta.get("images")
    if not isinstance(files, dict) or not isinstance(images, dict) or not isinstance(images.get("exact"), dict):
        raise DamagedEntry(f"{entry}/meta.json: no files or images table")
    ex = images["exact"]
    if ex.get("spp") != spp or not all(isinstance(ex.get(k), list) and all(isinstance(n, str) for n in ex[k])
                                       for k in ("aovs", "components")):
        raise DamagedEntry(f"{entry}/meta.json: images.exact is malformed")
    for f in FILES:
        if store._sha(entry / f) != files.get(f):
            raise DamagedEntry(f"{entry}/{f}: does not match its recorded sha256")
    ref = store.Reference(key=store.scene_key(scene.path), meta=meta)
    store.read_exact(ref, entry / "exact.exr", entry / "conditioning.exr")
    h, w = scene.camera.height, scene.camera.width
    shapes = [("exact.exr", np.shape(ref.exact), (h, w, 3)), ("conditioning.exr", np.shape(ref.conditioning.ill), (h, w))]
    shapes += [(f"exact.exr {n}", np.shape(a)[:2], (h, w)) for n, a in {**ref.aovs, **ref.components}.items()]
    for what, got, want in shapes:
        if tuple(got) != want:
            raise DamagedEntry(f"{entry}: {what} is {got}, the scene needs {want}")
    return ref
