"""A Whitted-like Mitsuba integrator written for this project.

Per camera sample: at a diffuse hit, ambient times albedo plus every emitter through one shadow ray each;
at a mirror, the reflected ray; at glass, both the reflected and the refracted ray, weighted by Mitsuba's
own Fresnel (deterministic splitting through ``BSDFContext.component``); black when a specular hit is at
the depth limit; the background on a miss.

Two implementations, which the tests compare against each other:
- vectorised variants (llvm, cuda): one symbolic ``dr.while_loop`` walks the ray tree depth-first with a
  per-lane stack kept as plain loop variables updated by ``dr.select`` (``dr.alloc_local`` with masked
  writes gave wrong pixels in drjit 1.5.0);
- ``scalar_rgb``: a plain recursive ``trace(ray, depth)``.

AOVs, per sample (the film averages them per pixel): ``refl`` and ``refr`` (a reflected or refracted ray
was spawned with non-zero weight anywhere in the tree), ``diffuse`` (the camera ray's first hit is
diffuse), ``shape`` and ``shape2`` (first-hit shape index + 1, 0 for a miss, and its square: a pixel whose
samples hit different shapes has a non-zero variance), ``occ_K`` per light (at that first diffuse hit the
light faces the surface but its shadow ray is blocked), and the image's components ``direct_R`` ..
``refraction_B`` (COMPONENTS: the radiance split by the first specular event of each path, SPEC.md).

The scalar walk can also record the ray tree of one camera ray (``record``), for explain.
"""
from __future__ import annotations

from .variant import mitsuba

VERSION = 3  # bump when the integrator's output changes: stored references record it

# Mitsuba's ray-start rule (mitsuba/core/math.h and render/interaction.h, 3.9.1): a secondary ray starts
# (1 + max_i |p_i|) * RAY_EPSILON along the geometric normal, on the side it leaves by, and a shadow ray
# stops short of its light by a relative SHADOW_EPSILON. The conditioning renders (reference/conditioning.py)
# replace it by other rules a correct tracer may follow (RULES), to find the pixels whose value depends on
# that choice:
# - ("mitsuba", k): Mitsuba's rule with both epsilons scaled by k;
# - ("normal", e): a fixed distance e along the normal, shadow rays not shortened;
# - ("ray", e): the ray starts e along its own direction (a t_min of e), shadow rays stop e short;
# - ("normal_rel", e), ("ray_rel", e): the same with e x max(1, |p|) (p the hit point): the relative rules.
RAY_EPSILON = 2.0 ** -24 * 1500
SHADOW_EPSILON = 10 * RAY_EPSILON
RULES = ("mitsuba", "normal", "ray", "normal_rel", "ray_rel")
MITSUBA_START = ("mitsuba", 1.0)
# The ray tree's bounds, the tracer's own (tracer/src/geometry.h, SPEC.md): a reflected or refracted ray
# whose weight (largest channel) is below MIN_WEIGHT is not traced, and a camera sample spawns at most
# MAX_SPECULAR_RAYS of them, counted in pre-order, reflection first.
MIN_WEIGHT = 1e-4
MAX_SPECULAR_RAYS = 65536
# The largest t_min along the ray a tracer may choose (SPEC.md, "Choices left to the tracer"): 1e-3 at unit
# scale (unit_scale), 1e-4 x max(1, |p|) at any. A reflected or refracted ray whose surface
# lies nearer than that skips it in such a tracer: at the edges of glass, the next face (glass_prism, pixel
# (126, 93): 2 of 144 sub-pixel points reach it at t = 9.3e-5 and leave the prism instead of reflecting
# totally). The AOV ``near`` marks the samples that have such a ray.
NEAR_T = (1e-3, 1e-4)
# The image's components, as the tracer names them (tracer.COMPONENTS): 0 is the camera ray's own hit (or
# the background it sees), 1 everything below its reflected ray (a mirror, or glass's F branch), 2 below its
# refracted ray.
COMPONENTS = ("direct", "reflection", "refraction")
COMPONENT_AOVS = [f"{c}_{ch}" for c in COMPONENTS for ch in "RGB"]

_classes: dict[str, type] = {}


def _define(mi, dr):
    def _not(x):  # ~ on a Python bool is an int; scalar variants get plain bools
        return ~x if dr.is_jit_v(mi.Float) else not x

    def _v(x):
        try:
            return (float(x[0]), float(x[1]), float(x[2]))
        except TypeError:
            return (float(x),) * 3

    def _node(parent, depth, kind, ray, thr, factor):
        """A ray-tree node with tracer.ray_tree's fields (the scalar walk fills in the rest)."""
        return {"parent": parent, "depth": depth, "kind": kind, "status": "missed", "light": -1, "shape": -1,
                "entering": False, "no_reflect": None, "no_refract": None, "origin": _v(ray.o),
                "direction": _v(ray.d), "tmax": float(ray.maxt), "t": 0.0, "point": (0.0, 0.0, 0.0),
                "normal": (0.0, 0.0, 0.0), "cos": 0.0, "F": 0.0, "eta": 0.0,
                "weight": _v(thr) if thr is not None else (1.0, 1.0, 1.0),
                "factor": _v(factor) if factor is not None else (1.0, 1.0, 1.0),
                "albedo": (0.0, 0.0, 0.0), "local": (0.0, 0.0, 0.0), "radiance": (0.0, 0.0, 0.0)}

    def split_flags(bsdf_flags):
        glass = mi.has_flag(bsdf_flags, mi.BSDFFlags.DeltaTransmission)
        delta = mi.has_flag(bsdf_flags, mi.BSDFFlags.Delta)
        return glass, delta

    class Whitted(mi.SamplingIntegrator):
        def __init__(self, props=None):
            super().__init__(props if props is not None else mi.Properties())
            self.max_depth = 5
            self.background = mi.ScalarColor3f(0.0)
            self.ambient = mi.ScalarColor3f(0.0)
            self.n_lights = 0
            self.stack_size = 0
            self.shapes = []
            self.ray_start = MITSUBA_START
            self.min_weight = MIN_WEIGHT
            self.shape_eta = []
            self.near_abs, self.near_rel = NEAR_T
            self.components_only = False

        def configure(self, *, max_depth, background, ambient, n_lights, has_glass, shapes,
                      ray_start=MITSUBA_START, min_weight=MIN_WEIGHT, shape_eta=(), near=NEAR_T,
                      components_only=False):
            self.max_depth = int(max_depth)
            self.background = mi.ScalarColor3f(*background)
            self.ambient = mi.ScalarColor3f(*ambient)
            self.n_lights = n_lights
            # Depth-first over a binary tree: at most one pending refraction per level.
            self.stack_size = self.max_depth if has_glass else 0
            self.shapes = list(shapes)
            rule, size = ray_start
            if rule not in RULES or not size > 0:
                raise ValueError(f"ray_start must be (one of {RULES}, a positive size), not {ray_start!r}")
            self.ray_start = (rule, float(size))
            self.min_weight = float(min_weight)
            self.shape_eta = list(shape_eta)
            self.near_abs, self.near_rel = float(near[0]), float(near[1])
            self.components_only = bool(components_only)
            return self

        def aov_names(self):
            if self.components_only:
                return list(COMPONENT_AOVS)
            return (["refl", "refr", "diffuse", "shape", "shape2", "near"] + [f"occ_{k}" for k in range(self.n_lights)]
                    + COMPONENT_AOVS)

        def _outputs(self, aovs):
            """The AOVs a render asked for: every one, or the components alone (the conditioning's renders:
            a film of 12 channels develops in half the time of one of 20+)."""
            return aovs[-len(COMPONENT_AOVS):] if self.components_only else aovs

        def _near(self, o, t):
            """Does a secondary ray from ``o`` meet its surface nearer than a t_min a tracer may choose?"""
            a = dr.abs(o)
            return t < dr.maximum(self.near_abs, self.near_rel * dr.maximum(1.0, dr.maximum(dr.maximum(a.x, a.y), a.z)))

        def to_string(self):
            return f"Whitted[max_depth={self.max_depth}]"

        # ---- shared pieces ------------------------------------------------------------------------
        def _constants(self, jit: bool) -> dict:
            """The ray-start rule's sizes and the weight cutoff, each the float it always was. In the JIT
            variants they are opaque (kernel parameters, not literals), so that the conditioning's renders,
            which differ only in these values, share compiled kernels: most of a reference's first-run time
            was LLVM compiling one kernel set per value."""
            rule, size = self.ray_start
            vals = {"size": size, "eps_size": RAY_EPSILON * size,
                    "keep": 1.0 - (SHADOW_EPSILON * size if rule == "mitsuba" else 0.0), "min_weight": self.min_weight}
            if jit:
                vals = {k: dr.opaque(mi.Float, v) for k, v in vals.items()}
            self._k = vals
            return vals

        def _size(self, si):
            """The rule's distance at ``si``: e, or e x max(1, |p|) for the relative rules."""
            rule, _ = self.ray_start
            if rule.endswith("_rel"):
                return self._k["size"] * dr.maximum(1.0, dr.norm(si.p))
            return mi.Float(self._k["size"])

        def _offset_p(self, si, d):
            rule, _ = self.ray_start
            k = self._k
            if rule in ("ray", "ray_rel"):
                return dr.fma(d, self._size(si), si.p)
            if rule == "mitsuba":
                a = dr.abs(si.p)
                mag = (1.0 + dr.maximum(dr.maximum(a.x, a.y), a.z)) * k["eps_size"]
            else:
                mag = self._size(si)
            return dr.fma(dr.mulsign(mag, dr.dot(si.n, d)), si.n, si.p)

        def _spawn(self, si, d):
            """``si.spawn_ray`` under the ray-start rule (Mitsuba's own: the same ray)."""
            if self.ray_start == MITSUBA_START:
                return si.spawn_ray(d)
            return mi.Ray3f(self._offset_p(si, d), d)

        def _spawn_to(self, si, target):
            """``si.spawn_ray_to`` under the ray-start rule."""
            if self.ray_start == MITSUBA_START:
                return si.spawn_ray_to(target)
            rule, _ = self.ray_start
            k = self._k
            if rule in ("ray", "ray_rel"):
                to = target - si.p
                dist = dr.norm(to)
                d = to / dist
                size = self._size(si)
                return mi.Ray3f(mi.Ray3f(dr.fma(d, size, si.p), d), dr.maximum(dist - 2.0 * size, 0.0))
            o = self._offset_p(si, target - si.p)
            d = target - o
            dist = dr.norm(d)
            # (ray, maxt): Ray3f(o, d, x) would take x for the time, not the distance
            return mi.Ray3f(mi.Ray3f(o, d / dist), dist * k["keep"])

        def _shape_index(self, si, active):
            idx = mi.Float(0.0)
            for k, shape in enumerate(self.shapes):
                idx = dr.select(active & (si.shape == mi.ShapePtr(shape)), k + 1.0, idx)
            return idx

        def _direct(self, scene, si, bsdf, active, rec=None, parent=-1, depth=0, thr=None):
            """Ambient plus every emitter through its shadow ray; also each light's occlusion flag. With
            ``rec`` (scalar only), each shadow ray is recorded as a node."""
            ctx = mi.BSDFContext()
            L = dr.select(active, mi.Spectrum(self.ambient) * bsdf.eval_diffuse_reflectance(si, active),
                          mi.Spectrum(0.0))
            occluded = []
            for em in scene.emitters():
                ds, w = em.sample_direction(si, mi.Point2f(0.5), active)
                wo = si.to_local(ds.d)
                facing = active & (wo.z * si.wi.z > 0) & (ds.pdf > 0)
                ray = self._spawn_to(si, ds.p)
                blocked = scene.ray_test(ray, facing)
                lit = facing & _not(blocked)
                Le = dr.select(lit, w * bsdf.eval(ctx, si, wo, lit), mi.Spectrum(0.0))
                L += Le
                occluded.append(facing & blocked)
                if rec is not None:
                    n = _node(parent, depth + 1, "shadow", ray, thr, None)
                    n.update(light=int(em.id().rsplit("_", 1)[1]), cos=float(wo.z if si.wi.z > 0 else -wo.z),
                             local=_v(Le), radiance=_v(Le),
                             status="behind" if not facing else ("occluded" if blocked else "lit"))
                    if blocked:
                        b = scene.ray_intersect(ray)
                        if b.is_valid():
                            n.update(shape=self._index_of(b.shape), t=float(b.t), point=_v(b.p))
                    rec.append(n)
            return L, occluded

        # ---- vectorised: one loop over the ray tree ----------------------------------------------
        def _sample_vector(self, scene, ray, active):
            self._constants(jit=True)
            D, K = self.stack_size, self.n_lights
            ctx_any, ctx_refl, ctx_refr = mi.BSDFContext(), mi.BSDFContext(), mi.BSDFContext()
            ctx_refl.component, ctx_refr.component = 0, 1
            zero = mi.Spectrum(0.0)
            state = (mi.Point3f(ray.o), mi.Vector3f(ray.d), mi.Spectrum(1.0), mi.UInt32(0), mi.Bool(active),
                     mi.Spectrum(0.0), mi.UInt32(0), mi.UInt32(0),
                     [mi.Point3f(0.0) for _ in range(D)], [mi.Vector3f(0.0) for _ in range(D)],
                     [mi.Spectrum(0.0) for _ in range(D)], [mi.UInt32(0) for _ in range(D)],
                     mi.Bool(False), mi.Bool(False), mi.Bool(False), mi.Float(0.0),
                     [mi.Bool(False) for _ in range(K)],
                     mi.UInt32(0), [mi.UInt32(0) for _ in range(D)], [mi.Spectrum(0.0) for _ in range(3)],
                     mi.Bool(False))

            def cond(o, d, thr, depth, alive, L, sp, *rest):
                return alive | (sp > 0)

            def body(o, d, thr, depth, alive, L, sp, spent, so, sd, sw, sdepth, refl, refr, diffuse0, shape0, occ0,
                     comp, scomp, C, near):
                pop = ~alive & (sp > 0)
                for k in range(D):
                    sel = pop & (sp == k + 1)
                    o = dr.select(sel, so[k], o)
                    d = dr.select(sel, sd[k], d)
                    thr = dr.select(sel, sw[k], thr)
                    depth = dr.select(sel, sdepth[k], depth)
                    comp = dr.select(sel, scomp[k], comp)
                sp = dr.select(pop, sp - 1, sp)
                alive = alive | pop

                r = mi.Ray3f(o, d)
                si = scene.ray_intersect(r, alive)
                hit = alive & si.is_valid()
                near = near | (hit & (depth > 0) & self._near(o, si.t))
                Lb = dr.select(alive & ~si.is_valid(), thr * self.background, zero)
                L += Lb
                bsdf = si.bsdf(r)
                glass, delta = split_flags(bsdf.flags())
                diffuse = hit & ~delta
                first = hit & (depth == 0)
                shape0 = dr.select(first, self._shape_index(si, first), shape0)
                diffuse0 = diffuse0 | (first & diffuse)

                Ld, occluded = self._direct(scene, si, bsdf, diffuse)
                L += thr * Ld
                C = [C[c] + dr.select(comp == c, Lb + thr * Ld, zero) for c in range(3)]
                occ0 = [occ0[k] | (occluded[k] & first) for k in range(K)]

                spec = hit & delta & (depth < self.max_depth)  # at the limit a specular hit is black
                mirror, is_glass = spec & ~glass, spec & glass
                bs_m, w_m = bsdf.sample(ctx_any, si, 0.5, mi.Point2f(0.5), mirror)
                bs_r, w_r = bsdf.sample(ctx_refl, si, 0.5, mi.Point2f(0.5), is_glass)
                bs_t, w_t = bsdf.sample(ctx_refr, si, 0.5, mi.Point2f(0.5), is_glass)
                w_m = dr.select(mirror & (bs_m.pdf > 0), w_m, zero)
                w_r = dr.select(is_glass & (bs_r.pdf > 0), w_r, zero)
                w_t = dr.select(is_glass & (bs_t.pdf > 0), w_t, zero)

                # The tree's bounds (MIN_WEIGHT, MAX_SPECULAR_RAYS), in the tracer's order: reflection first.
                w_next = dr.select(mirror, w_m, w_r)
                cont = spec & (dr.max(thr * w_next) >= self._k["min_weight"]) & (spent < MAX_SPECULAR_RAYS)
                spent = dr.select(cont, spent + 1, spent)
                push = is_glass & (dr.max(thr * w_t) >= self._k["min_weight"]) & (spent < MAX_SPECULAR_RAYS)
                spent = dr.select(push, spent + 1, spent)
                if D > 0:
                    rt = self._spawn(si, si.to_world(bs_t.wo))
                    for k in range(D):
                        sel = push & (sp == k)
                        so[k] = dr.select(sel, rt.o, so[k])
                        sd[k] = dr.select(sel, rt.d, sd[k])
                        sw[k] = dr.select(sel, thr * w_t, sw[k])
                        sdepth[k] = dr.select(sel, depth + 1, sdepth[k])
                        scomp[k] = dr.select(sel, dr.select(depth == 0, mi.UInt32(2), comp), scomp[k])
                    sp = dr.select(push, sp + 1, sp)
                refr = refr | push

                refl = refl | cont
                wo_next = dr.select(mirror, bs_m.wo, bs_r.wo)
                rn = self._spawn(si, si.to_world(wo_next))
                o = dr.select(cont, rn.o, o)
                d = dr.select(cont, rn.d, d)
                thr = dr.select(cont, thr * w_next, thr)
                # The first specular event names the component (COMPONENTS); deeper rays inherit it.
                comp = dr.select(cont & (depth == 0), mi.UInt32(1), comp)
                depth = dr.select(cont, depth + 1, depth)
                alive = cont
                return (o, d, thr, depth, alive, L, sp, spent, so, sd, sw, sdepth, refl, refr, diffuse0, shape0, occ0,
                        comp, scomp, C, near)

            out = dr.while_loop(state, cond, body, label="whitted")
            L, refl, refr, diffuse0, shape0, occ0 = out[5], out[12], out[13], out[14], out[15], out[16]
            aovs = [mi.Float(dr.select(refl, 1.0, 0.0)), mi.Float(dr.select(refr, 1.0, 0.0)),
                    mi.Float(dr.select(diffuse0, 1.0, 0.0)), shape0, shape0 * shape0, mi.Float(dr.select(out[20], 1.0, 0.0))]
            aovs += [mi.Float(dr.select(b, 1.0, 0.0)) for b in occ0]
            aovs += [mi.Float(c[ch]) for c in out[19] for ch in range(3)]
            return L, self._outputs(aovs)

        # ---- scalar: the lecture's recursion -------------------------------------------------------
        def _trace(self, scene, ray, depth, info, thr, rec=None, parent=-1, kind="camera", factor=None):
            """The radiance along ``ray``. With ``rec`` (a list), each ray is also recorded as a node (the
            fields of tracer.ray_tree), in the same pre-order: shadow rays, then reflected, then refracted."""
            node = None
            if rec is not None:
                node = _node(parent, depth, kind, ray, thr, factor)
                rec.append(node)
                parent = len(rec) - 1
            si = scene.ray_intersect(ray)
            if not si.is_valid():
                if node is not None:
                    node.update(status="missed", local=_v(self.background), radiance=_v(self.background))
                if depth == 0:
                    info["C"][0] = mi.Spectrum(self.background)
                return mi.Spectrum(self.background)
            if depth > 0 and bool(self._near(ray.o, si.t)):
                info["near"] = 1.0
            bsdf = si.bsdf(ray)
            glass, delta = split_flags(bsdf.flags())
            shape = self._index_of(si.shape)
            if depth == 0:
                info["shape"] = float(shape + 1)
            if node is not None:
                cos_d = float(dr.dot(ray.d, si.n))
                node.update(shape=shape, t=float(si.t), point=_v(si.p), normal=_v(si.n), cos=abs(cos_d),
                            entering=cos_d < 0)
            if not delta:
                L, occluded = self._direct(scene, si, bsdf, True, rec=rec, parent=parent, depth=depth, thr=thr)
                if depth == 0:
                    info["diffuse"] = 1.0
                    info["occ"] = [1.0 if b else 0.0 for b in occluded]
                    info["C"][0] = L
                if node is not None:
                    albedo = bsdf.eval_diffuse_reflectance(si)
                    node.update(status="diffuse", albedo=_v(albedo), local=_v(mi.Spectrum(self.ambient) * albedo),
                                radiance=_v(L))
                return L
            if depth >= self.max_depth:
                if node is not None:
                    node.update(status="depth_limit", radiance=(0.0, 0.0, 0.0))
                return mi.Spectrum(0.0)
            if node is not None:
                node["status"] = "specular"
                if glass:  # Mitsuba's own Fresnel term and relative index at this hit, for the record
                    F, _, _, eta_ti = mi.fresnel(si.wi.z, self._eta(si))
                    node.update(F=float(F), eta=float(eta_ti))
            # Both children are sampled and counted first (pre-order, reflection first), then traced.
            children = []
            for comp in ((0, 1) if glass else (None,)):
                ctx = mi.BSDFContext()
                if comp is not None:
                    ctx.component = comp
                bs, w = bsdf.sample(ctx, si, 0.5, mi.Point2f(0.5), True)
                skip = ("total_internal_reflection" if comp == 1 else "not_applicable") if bs.pdf <= 0 or \
                    dr.max(w) <= 0 else ("below_min_weight" if dr.max(thr * w) < self.min_weight else
                                         ("budget" if info["spent"] >= MAX_SPECULAR_RAYS else None))
                if node is not None:
                    node["no_refract" if comp == 1 else "no_reflect"] = skip
                    if comp is None:
                        node["no_refract"] = "not_applicable"  # a mirror has no refracted branch
                if skip is not None:
                    continue
                info["spent"] += 1
                info["refr" if comp == 1 else "refl"] = 1.0
                children.append((w, self._spawn(si, si.to_world(bs.wo)), "refracted" if comp == 1 else "reflected"))
            L = mi.Spectrum(0.0)
            for w, r, child in children:
                Lc = w * self._trace(scene, r, depth + 1, info, thr * w, rec, parent, child, w)
                if depth == 0:
                    info["C"][2 if child == "refracted" else 1] = Lc
                L += Lc
            if node is not None:
                node["radiance"] = _v(L)
            return L

        def _sample_scalar(self, scene, ray, rec=None):
            self._constants(jit=False)
            zero = mi.Spectrum(0.0)
            info = {"refl": 0.0, "refr": 0.0, "diffuse": 0.0, "shape": 0.0, "near": 0.0, "occ": [0.0] * self.n_lights,
                    "spent": 0, "C": [zero, zero, zero]}
            L = self._trace(scene, mi.Ray3f(ray), 0, info, mi.Spectrum(1.0), rec)
            aovs = [info["refl"], info["refr"], info["diffuse"], info["shape"], info["shape"] ** 2, info["near"]] + info["occ"]
            aovs += [float(c[ch]) for c in info["C"] for ch in range(3)]
            return L, self._outputs([mi.Float(a) for a in aovs])

        def _index_of(self, shape):
            return [s.id() for s in self.shapes].index(shape.id())

        def _eta(self, si):
            """The glass's int_ior / ext_ior (the dielectric's eta), from the scene."""
            return self.shape_eta[self._index_of(si.shape)]

        def record(self, scene, ray):
            """The ray tree of one camera ray, walked by the scalar recursion that renders scalar_rgb:
            (radiance, nodes)."""
            nodes: list = []
            L, _ = self._sample_scalar(scene, ray, rec=nodes)
            return L, nodes

        def sample(self, scene, sampler, ray, medium=None, active=True):
            if dr.is_jit_v(mi.Float):
                L, aovs = self._sample_vector(scene, ray, active)
            else:
                L, aovs = self._sample_scalar(scene, ray)
            return L, mi.Bool(active), aovs

    return Whitted


def unit_scale(scene) -> bool:
    """Is the scene at unit scale (the camera 0.1 to 100 from what it looks at), where fixed offsets are fine?"""
    import numpy as np
    d = float(np.linalg.norm(np.subtract(scene.camera.look_at, scene.camera.eye)))
    return 0.1 <= d <= 100.0


def near_t(scene) -> tuple[float, float]:
    """NEAR_T for ``scene``: a fixed t_min is a choice only at unit scale."""
    return (NEAR_T[0] if unit_scale(scene) else 0.0, NEAR_T[1])


def make(scene, mi_scene, ray_start=MITSUBA_START, min_weight: float = MIN_WEIGHT, components_only: bool = False):
    """A configured Whitted integrator for ``scene`` (a scenes.Scene) and its loaded Mitsuba scene."""
    mi = mitsuba()
    import drjit as dr

    variant = mi.variant()
    if variant not in _classes:  # the base class is per variant
        _classes[variant] = _define(mi, dr)
    shapes = sorted(mi_scene.shapes(), key=lambda s: s.id())
    return _classes[variant]().configure(
        max_depth=scene.render.max_depth, background=scene.render.background, ambient=scene.render.ambient,
        n_lights=len(scene.lights), has_glass=any(m.kind == "glass" for m in scene.materials.values()),
        shapes=shapes, ray_start=ray_start, min_weight=min_weight, near=near_t(scene), components_only=components_only,
        shape_eta=[m.ior_inside / m.ior_outside if m.kind == "glass" else 1.0 for m in map(scene.material_of, scene.shapes)])
