"""``tracer.render``: flattens a validated ``Scene`` into arrays, runs the C++ core, returns a ``Render``."""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field

import numpy as np

import scenes
from scenes import Scene
from scenes.export import camera_basis
from scenes.fields import MAX_SPP

from . import _core

MATERIAL_KINDS = {"diffuse": 0, "checker": 1, "mirror": 2, "glass": 3}
FAULTS = {"no_shadows": _core.FAULT_NO_SHADOWS, "constant_fresnel": _core.FAULT_CONSTANT_FRESNEL,
          "correlated_jitter": _core.FAULT_CORRELATED_JITTER, "half_stratum": _core.FAULT_HALF_STRATUM,
          "shared_sequence": _core.FAULT_SHARED_SEQUENCE, "snell_inverted": _core.FAULT_SNELL_INVERTED,
          "reflection_tilt": _core.FAULT_REFLECTION_TILT, "shadow_no_offset": _core.FAULT_SHADOW_NO_OFFSET,
          "frustum_drop_leaf": _core.FAULT_FRUSTUM_DROP_LEAF, "falloff_linear": _core.FAULT_FALLOFF_LINEAR,
          "mirror_squared": _core.FAULT_MIRROR_SQUARED, "ambient_no_albedo": _core.FAULT_AMBIENT_NO_ALBEDO,
          "fresnel_cos_i": _core.FAULT_FRESNEL_COS_I}
# The image's components (SPEC.md, "Image components"): each sample's radiance split by the first specular
# event of its path. They add up to the image.
COMPONENTS = ("direct", "reflection", "refraction")
# What a render can make besides the image; tracer.render(outputs=...) names the ones wanted, and the core
# neither sums nor writes the others. "components" brings their variances when "variance" is asked too.
OUTPUTS = ("image", "variance", "aovs", "components")


class RenderError(ValueError):
    """A render whose result would be wrong: pixels that overflow float32 (radiance above 3.4e38)."""


@dataclass
class Render:
    """What one render produced. ``image`` is H x W x 3 float32 linear RGB radiance."""

    image: np.ndarray
    variance: np.ndarray | None  # variance of each pixel's mean, per channel (None: not asked for)
    aovs: dict[str, np.ndarray]  # shape_id, material, reflection, refraction, occluded ({}: not asked for)
    stats: dict = field(default_factory=dict)
    components: dict[str, np.ndarray] = field(default_factory=dict)  # COMPONENTS -> H x W x 3, adding up to image
    component_variance: dict[str, np.ndarray] = field(default_factory=dict)  # the variance of each one's mean
    spp: int = 1
    pattern: str = "centers"
    seed: int = 0


def _camera_array(scene: Scene) -> np.ndarray:
    b = camera_basis(scene)  # the basis SPEC.md states, as the JSON export gives it to other tracers
    return np.concatenate([np.asarray(scene.camera.eye, dtype=np.float64), b["forward"], b["right"], b["up"],
                           [b["tan_x"], b["tan_y"]]])[None, :]


def flatten(scene: Scene) -> dict:
    """The scene as the plain arrays the core takes (shape ids follow ``scene.shapes``)."""
    names = list(scene.materials)
    mats = np.zeros((len(names), 10))
    for i, name in enumerate(names):
        m = scene.materials[name]
        row = mats[i]
        row[0] = MATERIAL_KINDS[m.kind]
        if m.kind == "diffuse":
            row[1:4] = m.albedo
        elif m.kind == "checker":
            row[1:4], row[4:7], row[7] = m.albedo0, m.albedo1, m.square
        elif m.kind == "mirror":
            row[1:4] = m.reflectance
        else:
            row[8], row[9] = m.ior_inside, m.ior_outside
    lights = np.zeros((len(scene.lights), 7))
    for i, l in enumerate(scene.lights):
        if l.kind == "point":
            lights[i] = [0, *l.position, *l.intensity]
        else:
            lights[i] = [1, *l.direction, *l.irradiance]
    spheres, sphere_shape, rects, rect_shape = [], [], [], []
    verts, faces, tri_shape, offset = [], [], [], 0
    for sid, s in enumerate(scene.shapes):
        if s.kind == "sphere":
            spheres.append([*s.center, s.radius])
            sphere_shape.append(sid)
        elif s.kind == "rectangle":
            rects.append([*s.center, *s.u, *s.v, *s.normal, s.size[0] / 2, s.size[1] / 2])
            rect_shape.append(sid)
        else:  # indexed, as the scene holds it: the core gathers the triangles (one mesh: no copy here)
            verts.append(s.vertices)
            faces.append(s.faces + np.int32(offset) if offset else s.faces)
            tri_shape.append(np.full(len(s.faces), sid, dtype=np.int32))
            offset += len(s.vertices)
    if offset > np.iinfo(np.int32).max:
        raise ValueError(f"the scene's meshes have {offset} vertices in all, over the core's limit of 2^31 - 1")
    as2 = lambda rows, n: np.ascontiguousarray(np.asarray(rows, dtype=np.float64).reshape(-1, n))
    ids = lambda x: np.ascontiguousarray(np.asarray(x, dtype=np.int32).reshape(-1))
    one = lambda parts, empty: parts[0] if len(parts) == 1 else (np.concatenate(parts) if parts else empty)
    return dict(camera=_camera_array(scene), materials=mats, lights=lights,
                spheres=as2(spheres, 4), sphere_shape=ids(sphere_shape),
                rects=as2(rects, 14), rect_shape=ids(rect_shape),
                vertices=as2(one(verts, []), 3),
                faces=np.ascontiguousarray(np.asarray(one(faces, np.zeros((0, 3))), dtype=np.int32).reshape(-1, 3)),
                tri_shape=ids(one(tri_shape, [])),
                shape_material=ids([names.index(s.material) for s in scene.shapes]),
                width=scene.camera.width, height=scene.camera.height)


def prepare(scene: Scene, *, _build_threads: int = 0) -> "_core.Scene":
    """Flattens the scene and builds its BVH once (reuse it for several renders of one scene).

    ``_build_threads`` (for the tests) builds on that many threads instead of every hardware thread: the
    same tree, node for node (``bvh_digest``)."""
    if not isinstance(scene, Scene):
        raise TypeError("tracer.render takes a scenes.Scene (use scenes.load(path))")
    if not isinstance(_build_threads, int) or isinstance(_build_threads, bool) or not 0 <= _build_threads <= 1024:
        raise ValueError(f"_build_threads must be an integer from 0 to 1024 (got {_build_threads!r})")
    return _core.Scene(**flatten(scene), build_threads=_build_threads)


def render(scene: Scene, *, spp: int | None = None, pattern: str | None = None, threads: int | None = None,
           seed: int = 0, progress=None, core: "_core.Scene | None" = None, faults: int = 0,
           outputs=OUTPUTS, _points: np.ndarray | None = None, _frustum_lists: bool = True) -> Render:
    """Renders ``scene``; ``spp`` and ``pattern`` default to the scene's render settings.

    ``outputs`` names what to make (``tracer.OUTPUTS``; the image always): the others are not computed,
    and come back as None (variance) or empty (aovs, components, component_variance). Every output made
    is the same, bit for bit, whatever else is asked.

    ``progress`` is called as progress(pixels_done, pixels_total) from the calling thread while the core
    renders with the GIL released. Ctrl-C cancels the render (the core stops before its next pixel or packet) and
    re-raises KeyboardInterrupt. The image is bit-identical for any ``threads``. ``faults`` plants known
    bugs (``tracer.FAULTS``) for the gate's own tests; leave it 0. ``_frustum_lists=False`` (for the tests)
    sends camera packets through the tree walk instead of their frustum lists: the same outputs, bit for bit.
    """
    if not isinstance(scene, Scene):
        raise TypeError("tracer.render takes a scenes.Scene (use scenes.load(path))")
    if spp is not None or pattern is not None:  # spp=0 or pattern="" is refused there, never ignored
        scene = scenes.with_overrides(scene, spp=spp, pattern=pattern)
    st = scene.render
    if threads is None:
        threads = os.cpu_count() or 1
    if not isinstance(threads, int) or not 1 <= threads <= 1024:
        raise ValueError(f"threads must be an integer from 1 to 1024 (got {threads!r})")
    if not isinstance(seed, int) or not 0 <= seed < 2 ** 63:
        raise ValueError(f"seed must be a non-negative integer (got {seed!r})")
    if not isinstance(_frustum_lists, bool):
        raise ValueError(f"_frustum_lists must be True or False (got {_frustum_lists!r})")
    wanted = _outputs(outputs)
    assert 1 <= st.spp <= MAX_SPP
    core = core or prepare(scene)
    h, w = scene.camera.height, scene.camera.width
    # np.zeros: pages the core never writes (a zero plane) are never touched; the core writes each output
    # once, in this layout.
    image = np.zeros((h, w, 3), np.float32)
    variance = np.zeros((h, w, 3), np.float32) if "variance" in wanted else None
    aovs = {"shape_id": np.zeros((h, w), np.int32), "material": np.zeros((h, w), np.int32),
            "reflection": np.zeros((h, w), np.float32), "refraction": np.zeros((h, w), np.float32),
            "occluded": np.zeros((h, w), np.float32)} if "aovs" in wanted else {}
    comps = np.zeros((len(COMPONENTS), h, w, 3), np.float32) if "components" in wanted else None
    comp_var = np.zeros((len(COMPONENTS), h, w, 3), np.float32) if comps is not None and variance is not None else None
    control = _core.Control()
    bg_amb = np.array([st.background, st.ambient], dtype=np.float64)
    result: dict = {}

    done = threading.Event()  # set by the worker itself: Thread.join and is_alive cannot be trusted after
    # a KeyboardInterrupt inside join() on CPython 3.11 (the thread then looks finished while it runs on)

    def run():
        try:
            result["stats"] = core.render(st.max_depth, st.spp, st.pattern == "jittered", bg_amb, seed, threads,
                                          image, variance, aovs.get("shape_id"), aovs.get("material"),
                                          aovs.get("reflection"), aovs.get("refraction"), aovs.get("occluded"),
                                          comps, comp_var, control, faults, _points, _frustum_lists)
        except BaseException as exc:  # surfaced in the calling thread
            result["error"] = exc
        finally:
            done.set()

    # Not a daemon: a daemon thread still inside the core at interpreter exit is unwound by force and
    # aborts the process. Whatever interrupts us (even inside start()), the core is cancelled and waited for.
    worker = threading.Thread(target=run, name="tracer-render")
    started = False
    try:
        worker.start()
        started = True
        while not done.wait(0.05):
            if progress is not None:
                progress(control.pixels_done, w * h)
    finally:
        started = started or worker.ident is not None  # (Ctrl-C inside start() after the thread began)
        if started and not done.is_set():
            control.cancel()
        while started and not done.is_set():
            try:
                done.wait(0.1)
            except KeyboardInterrupt:  # a second Ctrl-C: still cancelled, still waited for
                control.cancel()
        if started:
            worker.join()
    if "error" in result:
        raise result["error"]
    stats = dict(result["stats"])
    if stats.get("overflowed_pixels"):
        raise RenderError(f"{stats['overflowed_pixels']} pixels overflow float32 (a value or its variance above "
                          "3.4e38): the scene's radiances are too large for a float image")
    rays = sum(stats[k] for k in ("camera_rays", "shadow_rays", "reflection_rays", "refraction_rays"))
    stats.update(rays=rays, threads=threads, bvh_seconds=core.build_seconds, primitives=core.primitives,
                 rays_per_second=rays / stats["seconds"] if stats["seconds"] > 0 else float("nan"),
                 samples_per_second=stats["camera_rays"] / stats["seconds"] if stats["seconds"] > 0 else float("nan"))
    if progress is not None:
        progress(w * h, w * h)
    return Render(image=image, variance=variance, aovs=aovs, stats=stats, spp=st.spp, pattern=st.pattern, seed=seed,
                  components=dict(zip(COMPONENTS, comps)) if comps is not None else {},
                  component_variance=dict(zip(COMPONENTS, comp_var)) if comp_var is not None else {})


def _outputs(outputs) -> frozenset:
    try:
        names = None if isinstance(outputs, str) else list(outputs)
    except TypeError:
        names = None
    if names is None or not all(isinstance(o, str) for o in names):
        raise ValueError(f"outputs must be a collection of names from {OUTPUTS} (got {outputs!r})")
    unknown = sorted(set(names) - set(OUTPUTS))
    if unknown:
        raise ValueError(f"unknown output {unknown[0]!r}: outputs are {', '.join(OUTPUTS)}")
    return frozenset(names) | {"image"}


def sample_points(scene: Scene, *, spp: int, pattern: str = "jittered", seed: int = 0, threads: int | None = None,
                  faults: int = 0) -> np.ndarray:
    """The raster points the core traces for every camera sample: an H x W x spp x 2 array of (x, y).

    Recorded by the renderer itself while it renders (a debug output of the same code path), so tests of
    the sampler test the sampler that renders, not a Python copy of it.
    """
    scene = scenes.with_overrides(scene, spp=spp, pattern=pattern)
    h, w = scene.camera.height, scene.camera.width
    points = np.full((h, w, spp, 2), np.nan)
    render(scene, threads=threads, seed=seed, faults=faults, _points=points)
    return points


NODE_KINDS = ("camera", "reflected", "refracted", "shadow")
NODE_STATUS = ("missed", "diffuse", "specular", "depth_limit", "lit", "occluded", "behind")
SKIPS = (None, "not_applicable", "total_internal_reflection", "below_min_weight", "budget")


def ray_tree(scene: Scene, x: int, y: int, *, sample: int = 0, spp: int | None = None, pattern: str | None = None,
             seed: int = 0, faults: int = 0, core: "_core.Scene | None" = None) -> dict:
    """The ray tree of one camera sample of pixel (x, y), recorded by the core while it traces that sample
    with the render's own code (a recording build of the same functions, never used by ``render``).

    Returns ``{"point": (px, py), "value": (r, g, b), "nodes": [...]}``: the sample's raster point, its
    radiance as the render sums it into the pixel, and the nodes in pre-order (each node's shadow rays,
    then its reflected subtree, then its refracted one), each with its parent's index, kind, status, the
    ray, the hit (shape and material by name), the cosine, Fresnel F and eta = n1 / n2, the weight from the
    camera, the factor from its parent, its own contribution (``local``) and the radiance it returns.
    """
    if not isinstance(scene, Scene):
        raise TypeError("tracer.ray_tree takes a scenes.Scene (use scenes.load(path))")
    if spp is not None or pattern is not None:
        scene = scenes.with_overrides(scene, spp=spp, pattern=pattern)
    st = scene.render
    w, h = scene.camera.width, scene.camera.height
    for name, v, hi in (("x", x, w), ("y", y, h), ("sample", sample, st.spp)):
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < hi:
            raise ValueError(f"{name} must be an integer from 0 to {hi - 1} (got {v!r})")
    core = core or prepare(scene)
    bg_amb = np.array([st.background, st.ambient], dtype=np.float64)
    out = core.explain(st.max_depth, st.spp, st.pattern == "jittered", bg_amb, seed, faults, x, y, sample)
    for n in out["nodes"]:
        n["kind"] = NODE_KINDS[n["kind"]]
        n["status"] = NODE_STATUS[n["status"]]
        n["no_reflect"], n["no_refract"] = SKIPS[n["no_reflect"]], SKIPS[n["no_refract"]]
        n.update(scene.describe_shape(n["shape"]))
    out.update(pixel=(x, y), sample=sample, spp=st.spp, pattern=st.pattern, seed=seed, renderer="tracer")
    return out

