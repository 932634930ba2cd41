"""``Scene`` to a Mitsuba 3 scene dictionary, construct by construct, with the conventions of SPEC.md.

Every construct of the format has an exact Mitsuba counterpart; anything else raises
``TranslationError`` rather than being approximated.
"""
from __future__ import annotations

import math

import numpy as np

from scenes import Scene

from .variant import mitsuba


class TranslationError(ValueError):
    pass


def _rgb(v) -> dict:
    return {"type": "rgb", "value": [float(c) for c in v]}


def camera_clip(scene: Scene) -> tuple[float, float]:
    # Mitsuba's default near clip (0.01) would cut away scenes at small scales: scale it with the view.
    dist = float(np.linalg.norm(np.subtract(scene.camera.look_at, scene.camera.eye)))
    return 1e-5 * dist, 1e6 * dist


def sensor_dict(scene: Scene, sampler: dict, shift: tuple[float, float] = (0.0, 0.0)) -> dict:
    """The camera; ``shift`` moves every sample point by (dx, dy) pixels (the conditioning renders)."""
    mi = mitsuba()
    c = scene.camera
    near, far = camera_clip(scene)
    extra = {}
    if shift != (0.0, 0.0):
        # Mitsuba's principal point offset is a fraction of the film: a sample at raster x then sees what
        # lies at x + offset_x * width (measured with Sensor.sample_ray).
        extra = {"principal_point_offset_x": shift[0] / c.width, "principal_point_offset_y": shift[1] / c.height}
    return {
        "type": "perspective", "fov": float(c.fov_y), "fov_axis": "y", "near_clip": near, "far_clip": far, **extra,
        "to_world": mi.ScalarTransform4f().look_at(origin=list(c.eye), target=list(c.look_at), up=list(c.up)),
        "film": {"type": "hdrfilm", "width": c.width, "height": c.height, "rfilter": {"type": "box"},
                 "pixel_format": "rgb", "component_format": "float32"},
        "sampler": sampler,
    }


def sampler_dict(pattern: str, spp: int, seed: int = 0) -> dict:
    if pattern == "centers":
        k = math.isqrt(spp)
        if k * k != spp:
            raise TranslationError(f"the 'centers' pattern needs a square spp (got {spp})")
        # Unjittered stratified samples sit at the k x k sub-pixel centres: the tracer's points exactly.
        return {"type": "stratified", "sample_count": spp, "jitter": False, "seed": seed}
    if pattern == "jittered":
        k = math.isqrt(spp)
        if k * k == spp:
            return {"type": "stratified", "sample_count": spp, "jitter": True, "seed": seed}
        return {"type": "independent", "sample_count": spp, "seed": seed}
    raise TranslationError(f"unknown sample pattern {pattern!r}")


def bsdf_dict(scene: Scene, shape) -> dict:
    mi = mitsuba()
    m = scene.material_of(shape)
    if m.kind == "diffuse":
        return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _rgb(m.albedo)}}
    if m.kind == "checker":
        if shape.kind != "rectangle":
            raise TranslationError("checker materials exist only on rectangles")
        hu, hv = shape.size[0] / 2, shape.size[1] / 2
        # Mitsuba's checkerboard has 2 x 2 squares per uv unit, uv = ((x + 1) / 2, (y + 1) / 2) on the
        # rectangle; scaling uv by half-size / square makes each square `square` wide, from the (-u, -v) corner.
        tex = {"type": "checkerboard", "color0": _rgb(m.albedo0), "color1": _rgb(m.albedo1),
               "to_uv": mi.ScalarTransform4f().scale([hu / m.square, hv / m.square, 1.0])}
        return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": tex}}
    if m.kind == "mirror":
        # material 'none' is a perfect reflector; the scene's reflectance scales it.
        return {"type": "twosided", "bsdf": {"type": "conductor", "material": "none",
                                             "specular_reflectance": _rgb(m.reflectance)}}
    if m.kind == "glass":
        return {"type": "dielectric", "int_ior": float(m.ior_inside), "ext_ior": float(m.ior_outside)}
    raise TranslationError(f"material kind {m.kind!r} has no Mitsuba counterpart")


def _mesh(mi, name: str, shape, bsdf: dict):
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(name, len(shape.vertices), len(shape.faces), props)
    params = mi.traverse(mesh)
    params["vertex_positions"] = type(params["vertex_positions"])(
        np.asarray(shape.vertices, dtype=np.float32).ravel())
    params["faces"] = type(params["faces"])(np.asarray(shape.faces, dtype=np.uint32).ravel())
    params.update()
    return mesh


def shape_name(i: int) -> str:
    return f"shape_{i:05d}"


def scene_dict(scene: Scene, *, pattern: str, spp: int, seed: int = 0, environment: bool = False,
               area_light_radius: float | None = None, shift: tuple[float, float] = (0.0, 0.0)) -> dict:
    """The Mitsuba scene. ``environment`` adds the background as a constant emitter, and
    ``area_light_radius`` turns each point light into a small sphere light of the same intensity
    (radiance I / (pi r^2)): both only for Mitsuba's `path` comparison, where they make indirect light
    and caustics visible. The Whitted reference never uses them."""
    mi = mitsuba()
    d: dict = {"type": "scene", "sensor": sensor_dict(scene, sampler_dict(pattern, spp, seed), shift)}
    for i, light in enumerate(scene.lights):
        if light.kind == "point" and area_light_radius:
            r = float(area_light_radius)
            radiance = [c / (math.pi * r * r) for c in light.intensity]
            d[f"light_{i:03d}"] = {"type": "sphere", "center": list(light.position), "radius": r,
                                   "emitter": {"type": "area", "radiance": _rgb(radiance)},
                                   "bsdf": {"type": "diffuse", "reflectance": _rgb((0, 0, 0))}}
        elif light.kind == "point":
            d[f"light_{i:03d}"] = {"type": "point", "position": list(light.position),
                                   "intensity": _rgb(light.intensity)}
        elif light.kind == "directional":
            d[f"light_{i:03d}"] = {"type": "directional", "direction": list(light.direction),
                                   "irradiance": _rgb(light.irradiance)}
        else:
            raise TranslationError(f"light kind {light.kind!r} has no Mitsuba counterpart")
    if environment and any(c > 0 for c in scene.render.background):
        d["environment"] = {"type": "constant", "radiance": _rgb(scene.render.background)}
    for i, s in enumerate(scene.shapes):
        bsdf = bsdf_dict(scene, s)
        if s.kind == "sphere":
            d[shape_name(i)] = {"type": "sphere", "center": list(s.center), "radius": float(s.radius), "bsdf": bsdf}
        elif s.kind == "rectangle":
            hu, hv = s.size[0] / 2, s.size[1] / 2
            cols = [np.multiply(s.u, hu), np.multiply(s.v, hv), np.asarray(s.normal), np.asarray(s.center)]
            m = np.eye(4)
            for j, col in enumerate(cols):
                m[:3, j] = col
            d[shape_name(i)] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist()), "bsdf": bsdf}
        elif s.kind == "mesh":
            d[shape_name(i)] = _mesh(mi, shape_name(i), s, bsdf)
        else:
            raise TranslationError(f"shape kind {s.kind!r} has no Mitsuba counterpart")
    return d


def load(scene: Scene, *, pattern: str, spp: int, seed: int = 0, environment: bool = False,
         area_light_radius: float | None = None, shift: tuple[float, float] = (0.0, 0.0)):
    mi = mitsuba()
    # optimize=False: Mitsuba 3.9 merges shapes that share a BSDF into one unnamed shape, and then no hit
    # can be told apart by shape (the shape AOV behind the edges region, explain's trees). Unmerged, every
    # scene shape is its own Mitsuba shape, named shape_NNNNN (measured: the same image on facing_mirrors,
    # whitted_1980 and mesh_knot; 21 pixels of cornell_box move, every one of them ill-conditioned).
    return mi.load_dict(scene_dict(scene, pattern=pattern, spp=spp, seed=seed, environment=environment,
                                   area_light_radius=area_light_radius, shift=shift), optimize=False)
