"""Stored references: ``reference/images/<set>/<scene>/`` with what made them (a scene outside this package:
``references/<scene>/`` beside its file; ``folder``).

- ``exact.exr``: the Whitted-like integrator on the scene's own deterministic sub-pixel centres (the
  tracer's points), RGB plus the region AOVs as extra channels.
- ``converged.exr``: the mean of 64 independent jittered passes of 16 spp (1024 spp; 16 passes, 256 spp,
  for a scene outside this package: ``converged_passes``), with ``mvar_R/G/B``: the variance of that mean
  (from the spread of the passes, passes - 1 degrees of freedom), and ``var_R/G/B``:
  the per-sample variance of plain independent sampling, from 64 one-sample passes. An N-sample estimate
  by any sampler at least as good as independent sampling has a variance of at most var / N; stratified
  passes cannot give that number (stratification helps more as spp grows).
- ``conditioning.exr``: the exact reference's ill-conditioned pixels (``reference.conditioning``): channels
  ``offset``, ``edge`` and ``cutoff`` (0 or 1), ``spread``, and the layers ``lo`` and ``hi``; made and
  required together with ``exact.exr``.
- ``meta.json``: scene digest, integrator/translator versions, Mitsuba and Dr.Jit versions, variant,
  spp, pattern, seeds, render time, and the sha256 of each image file. Written last.

An update is atomic as a set: each image is stored under a name made from its content
(``exact-<sha256 prefix>.exr``), ``meta.json`` names the files of one set and is replaced in one rename,
and files no ``meta.json`` names are deleted only after that. Killed at any moment, an update leaves
either the old set or the new one, whole (tests/test_reliability.py kills it at random moments).
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import scenes
from scenes import Scene
from scenes.images import read_exr, write_exr

from . import conditioning, integrator
from .render import render_whitted

STORE = Path(__file__).resolve().parent / "images"
TRANSLATOR_VERSION = 2  # bump when translate.py changes what Mitsuba renders
STORE_FORMAT = 5  # bump when the files' layout or channels change (or what conditioning.exr marks)
CONVERGED_PASSES = 64  # this package's canonical scenes: the speed-accuracy sweeps measure errors to 1024 spp
AUTHOR_PASSES = 16  # any other scene: what its statistical gate needs (converged_passes)
CONVERGED_SPP_PER_PASS = 16
IID_PASSES = 64
KINDS = ("exact", "converged")


def scene_key(path: Path) -> str:
    """'canonical/mirror_sphere' for scenes/canonical/mirror_sphere.toml; a scene file elsewhere is keyed by
    its full path ('other/glass-1a2b3c4d5e6f'), so that two files of one name never share a reference."""
    path = Path(path).resolve()
    try:
        rel = path.relative_to(scenes.ROOT)
        return str(rel.with_suffix(""))
    except ValueError:
        import hashlib
        return f"other/{path.stem}-{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"


def store_root() -> Path:
    """reference/images, or WHITTED_REFERENCE_STORE (tests that damage or kill references use a copy)."""
    return Path(os.environ.get("WHITTED_REFERENCE_STORE") or STORE)


def folder(scene: Scene) -> Path:
    """Where a scene's references live: ``reference/images/<set>/<name>/`` for the scenes of this package,
    ``references/<name>/`` beside the scene file for any other (an author's own folder: the references
    travel and are committed with the scene; nothing is written into the installed package), and
    ``$WHITTED_REFERENCE_STORE/<key>/`` for every scene when that is set."""
    path = Path(scene.path).resolve()
    if os.environ.get("WHITTED_REFERENCE_STORE") or path.is_relative_to(scenes.ROOT):
        return store_root() / scene_key(path)
    return path.parent / "references" / path.stem


def image_path(scene: Scene, meta: dict, kind: str) -> Path:
    """The file that ``meta.json`` names for one kind of image."""
    return folder(scene) / meta["images"][kind].get("file", f"{kind}.exr")


@dataclass
class Status:
    key: str
    state: str  # fresh, missing, stale
    why: str = ""


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_meta(scene: Scene) -> dict | None:
    """meta.json as a dict with an ``images`` table, or None when it is missing or damaged."""
    p = folder(scene) / "meta.json"
    try:
        meta = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or not isinstance(meta.get("images", {}), dict) or not all(
            isinstance(v, dict) for v in meta.get("images", {}).values()):
        return None
    return meta


def _files(kinds) -> tuple[str, ...]:
    """The stored images behind ``kinds``: the exact reference always comes with its conditioning mask."""
    out = []
    for kind in kinds:
        out.append(kind)
        if kind == "exact":
            out.append("conditioning")
    return tuple(out)


def status(scene: Scene, kinds=KINDS) -> Status:
    key = scene_key(scene.path)
    meta = read_meta(scene)
    if meta is None:
        why = "meta.json is damaged" if (folder(scene) / "meta.json").exists() else "no meta.json"
        return Status(key, "missing", why)
    for kind in _files(kinds):
        if kind not in meta.get("images", {}):
            return Status(key, "missing", f"no {kind} reference")
        f = image_path(scene, meta, kind)
        if not f.is_file():
            return Status(key, "missing", f"{f.name} is missing")
        if _sha(f) != meta["images"][kind].get("sha256"):
            return Status(key, "stale", f"{f.name} does not match its record (interrupted or edited)")
    if meta.get("store_format") != STORE_FORMAT:
        return Status(key, "stale", f"stored in format {meta.get('store_format', 1)}, now {STORE_FORMAT}")
    if meta.get("scene_digest") != scene.digest:
        return Status(key, "stale", "the scene changed since the reference was made")
    if meta.get("integrator_version") != integrator.VERSION or meta.get("translator_version") != TRANSLATOR_VERSION:
        return Status(key, "stale", "the integrator or the translation changed since")
    if "converged" in kinds and "converged" in meta["images"] and "near" not in meta["images"]["converged"]:
        return Status(key, "stale", "the converged reference has no near-surface map (python -m reference update --kind converged)")
    if "conditioning" in meta["images"] and "exact" in kinds and \
            meta["images"]["conditioning"].get("version", 1) != conditioning.VERSION:
        return Status(key, "stale", "the conditioning probes changed since (python -m reference update --kind exact)")
    return Status(key, "fresh")


@dataclass
class Reference:
    """A stored reference as the checks use it."""

    key: str
    meta: dict
    exact: np.ndarray | None = None
    aovs: dict | None = None
    converged: np.ndarray | None = None
    converged_variance: np.ndarray | None = None  # variance of the stored converged mean (H x W x 3)
    sample_variance: np.ndarray | None = None  # per-sample variance of independent sampling (H x W x 3)
    converged_spp: int = 0
    conditioning: "conditioning.Conditioning | None" = None  # the exact image's ill-conditioned pixels
    # The image's components (integrator.COMPONENTS -> H x W x 3): the exact ones, and the converged ones
    # with the variance of their mean and their per-sample variance (as for the image).
    components: dict = field(default_factory=dict)
    converged_components: dict = field(default_factory=dict)
    converged_component_variance: dict = field(default_factory=dict)
    component_sample_variance: dict = field(default_factory=dict)
    # The share of the converged reference's samples whose tree has a ray that a tracer's t_min along the
    # ray may skip (integrator.NEAR_T): where the mean itself depends on that choice.
    converged_near: np.ndarray | None = None


class MissingReference(LookupError):
    pass


def load(scene: Scene, kinds=KINDS) -> Reference:
    st = status(scene, kinds)
    if st.state != "fresh":
        raise MissingReference(f"{st.key}: reference is {st.state} ({st.why}); make it with: "
                               f"python -m reference update {scene.path}")
    meta = read_meta(scene)
    ref = Reference(key=st.key, meta=meta)
    if "exact" in kinds:
        read_exact(ref, image_path(scene, meta, "exact"), image_path(scene, meta, "conditioning"))
    if "converged" in kinds:
        conv = image_path(scene, meta, "converged")
        ref.converged = read_exr(conv)
        ref.sample_variance = np.stack([read_exr(conv, f"var_{c}") for c in "RGB"], axis=-1)
        ref.converged_variance = np.stack([read_exr(conv, f"mvar_{c}") for c in "RGB"], axis=-1)
        ref.converged_spp = meta["images"]["converged"]["spp"]
        for c in meta["images"]["converged"].get("components", []):
            ref.converged_components[c] = read_exr(conv, c)
            ref.converged_component_variance[c] = read_exr(conv, f"mvar_{c}")  # layers mvar_c.R, .G, .B
            ref.component_sample_variance[c] = read_exr(conv, f"var_{c}")
        ref.converged_near = read_exr(conv, "near")
    return ref


def write_exact(path, r) -> None:
    """An exact reference (a MiRender): RGB, the region AOVs as channels, the components as layers."""
    from scenes.images import component_channels
    write_exr(path, r.image, extra={**r.aovs, **component_channels(r.components)})


def read_exact(ref: Reference, exact: Path, cond: Path) -> None:
    """Fills in ``ref``'s exact image, its AOVs and components (named in ref.meta) and its conditioning mask."""
    ref.exact = read_exr(exact)
    ref.aovs = {n: read_exr(exact, n) for n in ref.meta["images"]["exact"]["aovs"]}
    ref.components = {c: read_exr(exact, c) for c in ref.meta["images"]["exact"].get("components", [])}
    ref.conditioning = conditioning.Conditioning.read(cond)


def _versions() -> dict:
    import drjit
    import mitsuba

    from .variant import choose
    c = choose()
    return {"mitsuba": mitsuba.__version__, "drjit": drjit.__version__, "variant": c.variant,
            "variant_reason": c.reason, "python": platform.python_version(), "machine": platform.machine()}


def converged_passes(scene: Scene) -> int:
    """Passes of the converged reference. The canonical scenes take 64 (1024 spp): the report's speed-accuracy
    sweeps measure a tracer's error down to 64 spp and the bench's further, and the reference's own noise
    must stay below that. Another scene is gated statistically at 16 spp (gate.toml), where the Welch test
    adds the reference's variance of its mean to the candidate's: at 16 passes (256 spp) that is 1/16 of the
    candidate's, so the test's spread is at most sqrt(1 + 1/16) = 1.03 x what a noiseless reference would
    give, at a quarter of the time."""
    canonical = Path(scene.path).resolve().parent == scenes.CANONICAL_DIR
    return CONVERGED_PASSES if canonical else AUTHOR_PASSES


def render_converged(scene: Scene, passes: int = CONVERGED_PASSES, spp: int = CONVERGED_SPP_PER_PASS,
                     iid_passes: int = IID_PASSES, seed0: int = 1000, progress=None):
    """Mean of independent jittered passes, the variance of that mean, and the i.i.d. per-sample variance,
    each a dict over ``image`` and the components (integrator.COMPONENTS); the mean's dict also has
    ``near`` (H x W): the share of the samples with a ray that meets its surface nearer than a t_min a
    tracer may choose (integrator.NEAR_T)."""
    keys = ("image",) + tuple(integrator.COMPONENTS)
    seconds = 0.0
    total = passes + iid_passes

    def planes(r):
        return {"image": r.image, **r.components}

    near = []

    def moments(n_passes, pass_spp, seed):
        nonlocal seconds
        s1 = {k: 0.0 for k in keys}
        s2 = {k: 0.0 for k in keys}
        for q in range(n_passes):
            r = render_whitted(scene, spp=pass_spp, pattern="jittered", seed=seed + q)
            if pass_spp > 1:
                near.append(r.aovs["near"])
            for k, a in planes(r).items():
                a = a.astype(np.float64)
                s1[k] = s1[k] + a
                s2[k] = s2[k] + a * a
            seconds += r.seconds
            if progress:
                progress(q + 1 + (seed - seed0), total)
        mean = {k: s1[k] / n_passes for k in keys}
        var = {k: np.maximum(0.0, s2[k] - s1[k] * mean[k]) / (n_passes - 1) for k in keys}  # ddof = 1
        return mean, var

    def iid_variance(n, seed):
        """The per-sample variance from n = m x m samples a pixel, in one render: a film m times wider and
        higher at one jittered sample a pixel, each pixel's m x m block its n samples. A point drawn in a
        random one of the blocks is uniform over the pixel, so their spread (ddof = 1) estimates the i.i.d.
        variance; their stratification can only raise that estimate (by at most n / (n - 1)). One render
        instead of n: most of the time of n one-sample renders was their setting up."""
        nonlocal seconds
        import math
        m = math.isqrt(n)
        h, w = scene.camera.height, scene.camera.width
        if m * m != n or h * w * n > 16_000_000:  # a big film: the passes, one render each
            return moments(n, 1, seed)[1]
        r = render_whitted(conditioning.finer(scene, m), spp=1, pattern="jittered", seed=seed, aovs=False)
        seconds += r.seconds
        out = {}
        for k, a in planes(r).items():
            a = np.asarray(a, np.float64).reshape(h, m, w, m, 3)
            out[k] = ((a - a.mean((1, 3), keepdims=True)) ** 2).sum((1, 3)) / (n - 1)
        if progress:
            progress(total, total)
        return out

    mean, pass_var = moments(passes, spp, seed0)
    single_var = iid_variance(iid_passes, seed0 + passes)  # independent samples, 64 a pixel
    # 64 single samples can all miss a small bright feature; stratified 16-spp passes cannot have more
    # variance than independent ones, so 16 x their spread bounds the i.i.d. variance from below too.
    sample_var = {k: np.maximum(single_var[k], pass_var[k] * spp).astype(np.float32) for k in keys}
    mean_var = {k: (pass_var[k] / passes).astype(np.float32) for k in keys}
    info = {"spp": passes * spp, "passes": passes, "spp_per_pass": spp, "pattern": "jittered",
            "iid_passes": iid_passes, "seeds": [seed0, seed0 + total - 1], "seconds": seconds}
    mean = {k: mean[k].astype(np.float32) for k in keys}
    mean["near"] = np.mean(near, axis=0).astype(np.float32)
    return mean, mean_var, sample_var, info


def measure_conditioning(scene: Scene, exact: np.ndarray, spp: int, components: dict | None = None):
    """The conditioning mask of an exact image (and its components), at the exact gate's default
    tolerance, and its record."""
    from .thresholds import thresholds
    t = thresholds(scene.name, "exact")
    cond = conditioning.measure(scene, exact, spp=spp, atol=t["atol"], rtol=t["rtol"], components=components)
    info = {"version": conditioning.VERSION, "spp": spp, "atol": t["atol"], "rtol": t["rtol"],
            "ray_starts": [list(r) for r in conditioning.RAY_STARTS], "shift_pixels": conditioning.SHIFT,
            "shift_ray_starts": [list(r) for r in conditioning.SHIFT_STARTS], "cutoff_probe_min_weight": 0.0,
            "fractions": {c: float(getattr(cond, c).mean()) for c in conditioning.CAUSES},
            "ill_fraction": float(cond.ill.mean())}
    return cond, info


def _write_json(path: Path, data: dict) -> None:
    fd, tmp = tempfile.mkstemp(suffix=".json", dir=path.parent, prefix=".meta-")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.write("\n")
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _store_image(d: Path, kind: str, write) -> dict:
    """Writes one image (``write(path)``) under a name made from its content; returns its record."""
    fd, tmp = tempfile.mkstemp(suffix=".exr", dir=d, prefix=f".{kind}-")
    os.close(fd)
    try:
        write(tmp)
        sha = _sha(Path(tmp))
        name = f"{kind}-{sha[:16]}.exr"
        os.replace(tmp, d / name)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return {"file": name, "sha256": sha}


def _render_set(scene: Scene, kinds, images: dict, d: Path, progress) -> None:
    """Renders and stores the new images of ``kinds``, recording each in ``images``."""
    if "exact" in kinds:
        r = render_whitted(scene)
        images["exact"] = {"spp": r.spp, "pattern": r.pattern, "seed": r.seed, "seconds": r.seconds,
                           "aovs": list(r.aovs), "components": list(r.components),
                           **_store_image(d, "exact", lambda p: write_exact(p, r))}
        t1 = time.perf_counter()
        cond, info = measure_conditioning(scene, r.image, r.spp, r.components)
        images["conditioning"] = {**info, "seconds": time.perf_counter() - t1,
                                  **_store_image(d, "conditioning", cond.write)}
    if "converged" in kinds:
        mean, mean_var, var, info = render_converged(scene, passes=converged_passes(scene), progress=progress)
        extra = {f"var_{c}": var["image"][..., i] for i, c in enumerate("RGB")}
        extra["near"] = mean["near"]
        extra.update({f"mvar_{c}": mean_var["image"][..., i] for i, c in enumerate("RGB")})
        for c in integrator.COMPONENTS:  # layers c.R, mvar_c.R and var_c.R, ...
            for i, ch in enumerate("RGB"):
                extra[f"{c}.{ch}"] = mean[c][..., i]
                extra[f"mvar_{c}.{ch}"] = mean_var[c][..., i]
                extra[f"var_{c}.{ch}"] = var[c][..., i]
        info["components"] = list(integrator.COMPONENTS)
        info["near"] = {"t_min": list(integrator.near_t(scene)), "fraction": float((mean["near"] > 0).mean())}
        images["converged"] = {**info, **_store_image(d, "converged",
                                                      lambda p: write_exr(p, mean["image"], extra=extra))}


def update(scene: Scene, kinds=KINDS, progress=None) -> dict:
    """Renders and stores the reference: new images under new names, then meta.json in one rename (the
    switch to the new set), then the files of the old set."""
    d = folder(scene)
    d.mkdir(parents=True, exist_ok=True)
    old = read_meta(scene) or {}
    images = dict(old.get("images", {})) if (old.get("scene_digest") == scene.digest
                                              and old.get("store_format") == STORE_FORMAT) else {}
    t0 = time.perf_counter()
    keep_old = {v["file"] for v in images.values() if "file" in v}
    try:
        _render_set(scene, kinds, images, d, progress)
    except BaseException:  # Ctrl-C or a failure: the old set stays, the new files go
        for v in images.values():
            f = d / v.get("file", "")
            if "file" in v and v["file"] not in keep_old and f.is_file():
                f.unlink()
        raise
    meta = {"scene": str(Path(scene.path).resolve().relative_to(scenes.ROOT.parent))
            if Path(scene.path).resolve().is_relative_to(scenes.ROOT.parent) else str(scene.path),
            "scene_digest": scene.digest, "store_format": STORE_FORMAT, "integrator_version": integrator.VERSION,
            "translator_version": TRANSLATOR_VERSION, **_versions(), "images": images,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "update_seconds": time.perf_counter() - t0}
    _write_json(d / "meta.json", meta)
    keep = {v["file"] for v in images.values() if "file" in v} | {"meta.json"}
    for f in d.iterdir():  # the old set, and leftovers of interrupted updates
        if f.is_file() and f.name not in keep and (f.suffix == ".exr" or f.name.startswith(".")):
            f.unlink()
    return meta
