"""The reference's ray tree for one camera sample: what should happen there.

Mitsuba's ``scalar_rgb`` variant walks the scene with the reference integrator's own scalar recursion
(``integrator._trace``, the code that renders scalar_rgb and agrees with the vectorised one, see
tests/test_reference.py), through ``scene.ray_intersect`` and the BSDFs that translate.py built, and
records every ray. The camera ray comes from the perspective sensor, through the tracer's raster point for
that sample, so both trees start from the same camera sample.
"""
from __future__ import annotations

from scenes import Scene

from . import integrator, translate
from .variant import scalar


def ray_tree(scene: Scene, point: tuple[float, float], *, ray_start=integrator.MITSUBA_START) -> dict:
    """The reference's tree through raster point ``point`` = (px, py) in pixels (x right, y down), in the
    format of ``tracer.ray_tree``: ``{"point", "value", "nodes"}``. ``ray_start``: integrator.RULES."""
    return ray_trees(scene, [point], ray_start=ray_start)[0]


def ray_trees(scene: Scene, points, *, ray_start=integrator.MITSUBA_START) -> list[dict]:
    """``ray_tree`` for several raster points, with the scene translated once."""
    w, h = scene.camera.width, scene.camera.height
    pts = [(float(px), float(py)) for px, py in points]
    for px, py in pts:
        if not (0 <= px <= w and 0 <= py <= h):
            raise ValueError(f"raster point ({px}, {py}) is outside the {w} x {h} image")
    out = []
    with scalar() as mi:
        mi_scene = translate.load(scene, pattern="centers", spp=1)
        integ = integrator.make(scene, mi_scene, ray_start=ray_start)
        sensor = mi_scene.sensors()[0]
        for px, py in pts:
            # As SamplingIntegrator::render forms it: the raster position times 1 / film size, in float32.
            pos = mi.Point2f(px, py) * mi.ScalarVector2f(1.0 / w, 1.0 / h)
            ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
            L, nodes = integ.record(mi_scene, ray)
            out.append({"point": (px, py), "value": (float(L[0]), float(L[1]), float(L[2])), "nodes": nodes,
                        "renderer": "reference", "variant": "scalar_rgb", "ray_start": list(ray_start)})
    for tree in out:
        for n in tree["nodes"]:
            n.update(scene.describe_shape(n["shape"]))
    return out
