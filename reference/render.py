"""Mitsuba renders of a scene: the Whitted-like integrator (image + AOVs), or Mitsuba's own `path`."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from scenes import Scene

from . import integrator, translate
from .variant import choose, mitsuba

AOV_BASE = ["refl", "refr", "diffuse", "shape", "shape2"]
COMPONENTS = integrator.COMPONENTS


@dataclass
class MiRender:
    image: np.ndarray  # H x W x 3 float32
    aovs: dict[str, np.ndarray] = field(default_factory=dict)  # H x W float32 each
    components: dict[str, np.ndarray] = field(default_factory=dict)  # COMPONENTS -> H x W x 3, adding up to image
    seconds: float = 0.0
    variant: str = ""
    spp: int = 1
    pattern: str = "centers"
    seed: int = 0
    film: np.ndarray | None = None  # with aovs=False: H x W x 12, the image and the components, as rendered


def render_whitted(scene: Scene, *, spp: int | None = None, pattern: str | None = None, seed: int = 0,
                   ray_start=integrator.MITSUBA_START, min_weight: float = integrator.MIN_WEIGHT,
                   shift: tuple[float, float] = (0.0, 0.0), aovs: bool = True) -> MiRender:
    """The Whitted-like integrator's image and AOVs. ``ray_start`` replaces Mitsuba's ray-start rule
    (integrator.RULES), ``min_weight`` the tree's weight cutoff (0: the tree is limited by max_depth alone),
    and ``shift`` moves every sample point by (dx, dy) pixels: perturbations for reference/conditioning.py."""
    mi = mitsuba()
    spp = spp or scene.render.spp
    pattern = pattern or scene.render.pattern
    mi_scene = translate.load(scene, pattern=pattern, spp=spp, seed=seed, shift=shift)
    integ = integrator.make(scene, mi_scene, ray_start=ray_start, min_weight=min_weight, components_only=not aovs)
    t0 = time.perf_counter()
    out = np.array(mi.render(mi_scene, integrator=integ, spp=spp, seed=seed), dtype=np.float32)
    seconds = time.perf_counter() - t0
    names = integ.aov_names()
    if out.shape[2] != 3 + len(names):
        raise RuntimeError(f"unexpected film channels: {out.shape[2]} for {3 + len(names)}")
    if not aovs:  # the image and its components alone, as views of the film (the conditioning's many renders)
        at = {n: 3 + i for i, n in enumerate(names)}
        components = {c: out[..., at[f"{c}_R"]:at[f"{c}_R"] + 3] for c in COMPONENTS}
        return MiRender(image=out[..., :3], components=components, seconds=seconds, variant=choose().variant,
                        spp=spp, pattern=pattern, seed=seed, film=out)
    aovs = {n: np.ascontiguousarray(out[..., 3 + i]) for i, n in enumerate(names)}
    components = {c: np.stack([aovs.pop(f"{c}_{ch}") for ch in "RGB"], axis=-1) for c in COMPONENTS}
    return MiRender(image=np.ascontiguousarray(out[..., :3]), aovs=aovs, components=components, seconds=seconds,
                    variant=choose().variant, spp=spp, pattern=pattern, seed=seed)



def render_path(scene: Scene, *, spp: int = 256, seed: int = 0, max_depth: int | None = None,
                area_lights: bool = True, environment: bool = True) -> MiRender:
    """Mitsuba's path tracer on the same scene: the background as a constant environment emitter and,
    with ``area_lights``, each point light as a small sphere light (radius 1 % of the view distance) so
    that caustics appear (a point light makes none in a path tracer)."""
    mi = mitsuba()
    radius = None
    if area_lights:
        import numpy as np
        radius = 0.01 * float(np.linalg.norm(np.subtract(scene.camera.look_at, scene.camera.eye)))
    mi_scene = translate.load(scene, pattern="jittered", spp=spp, seed=seed, environment=environment,
                              area_light_radius=radius)
    depth = max_depth if max_depth is not None else scene.render.max_depth + 2  # Whitted depth k ~ path k + 2
    integ = mi.load_dict({"type": "path", "max_depth": int(depth), "hide_emitters": False})
    t0 = time.perf_counter()
    out = np.array(mi.render(mi_scene, integrator=integ, spp=spp, seed=seed), dtype=np.float32)
    return MiRender(image=np.ascontiguousarray(out[..., :3]), seconds=time.perf_counter() - t0,
                    variant=choose().variant, spp=spp, pattern="jittered", seed=seed)
