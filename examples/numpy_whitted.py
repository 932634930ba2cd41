#!/usr/bin/env python3
"""A Whitted ray tracer in plain NumPy: the worked example of a tracer gated by this suite.

It was written from ``scenes/SPEC.md`` alone, not from the C++ core, and it reads the JSON export
(``python -m scenes export SCENE --json scene.json``), so it needs no TOML, PLY or OBJ parser and does not
import this project. It writes a linear RGB EXR (OpenEXR's Python package), with the image's three
components as layers (direct.R/G/B, reflection.R/G/B, refraction.R/G/B: SPEC.md, "Image components"), so
that the gate can say which effect's light is wrong; --no-components leaves them out.

    python examples/numpy_whitted.py scene.json out.exr --spp 4 --pattern centers
    python examples/numpy_whitted.py scene.json out.exr --spp 16 --pattern jittered --seed 3

Gate it (README, "Gate your own tracer"):

    python -m reports --tracer-cmd "python examples/numpy_whitted.py {scene_json} {out} --spp {spp} \
        --pattern centers" --pattern centers --label numpy

How it works: all camera samples are traced together, one wavefront per depth. A wavefront is a batch of
rays (origin, direction, the weight it carries, the sample it belongs to); intersecting it gives, per ray,
the nearest hit; diffuse hits add their direct light (one shadow wavefront per light), mirror and glass
hits make the next wavefront. Triangle meshes sit in a small bounding-volume hierarchy that whole
wavefronts traverse together, so Python only loops over tree nodes, never over rays.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

LEAF = 16  # triangles per BVH leaf


class Choices:
    """Choices two correct Whitted tracers make differently (SPEC.md, "Choices left to the tracer"). The
    defaults are typical; every combination of the command-line switches that set them must pass the gate."""
    offset = 1e-4  # how far a secondary ray starts off the surface (--offset)
    relative = True  # ... times max(1, |p|) (--offset-rule relative), or a fixed distance (fixed)
    along = "normal"  # ... along the surface normal, or along the ray itself, as a t_min (--offset-along ray)
    shadow_short = False  # shadow rays stop `offset` before the light (--shadow-end short)
    min_weight = 1e-4  # reflected and refracted rays of less weight are not traced; 0: none (--min-weight)
    float32 = False  # rays and hit points stored in float32 (--float32)
    ties_last = False  # of two hits at the same distance, the later shape wins (--ties last)
    tir_strict = False  # total internal reflection when sin^2 > 1, not >= 1 (--tir strict)


OPT = Choices()
# Bugs a student might write, planted on request (--fault) so that the suite's tests can show the gate
# catching them and its diagnosis naming the right step of the lecture; never set by default.
FAULTS = ("half_pixel", "fov_wide", "flip_y",  # camera and ray generation
          "sphere_far_root", "mesh_holes", "rect_wide",  # intersection
          "no_cosine", "no_falloff", "albedo_no_pi", "checker_swapped",  # Lambert shading
          "ambient_missing", "ambient_shadowed",  # ambient
          "no_shadows", "shadow_offset", "shadow_unbounded", "shadow_no_offset",  # shadow rays
          "reflect_off_axis", "mirror_no_reflectance",  # mirror reflection
          "eta_inverted", "no_eta2", "refract_no_bend",  # refraction
          "fresnel_constant", "fresnel_schlick", "fresnel_rs_only",  # Fresnel
          "tir_dropped", "tir_half",  # total internal reflection
          "depth_short", "depth_long",  # the depth limit
          "centers_corner", "jitter_half",  # the sample pattern
          "srgb_output", "bgr_channels",  # output encoding and channels
          # A second set, written after the diagnosis's rules (tests/faults.py's HELD_BACK)
          "flip_x", "aspect_ignored", "sphere_near_only", "triangle_culled", "albedo_grey", "shadow_first_light",
          "shadow_unit_tmax", "reflect_sign", "mirror_plus_diffuse", "refract_normal_unflipped", "fresnel_swapped",
          "tir_refracts", "depth_background", "jitter_shared", "gamma_22", "clamp_output",
          # A third set, written after the rules' second round
          "pixel_y_offset", "rect_v_ignored", "sphere_radius_squared", "checker_scale_double", "ambient_squared",
          "shadow_ignores_spheres", "reflect_about_up", "refract_cos_signed", "fresnel_rp_only", "tir_early",
          "depth_mirror_only", "centers_jittered", "jitter_one_stratum", "luma_only",
          # A fourth set, written after the rules' third round
          "eye_shifted", "rect_u_half", "albedo_squared", "shadow_light_offset", "mirror_reflectance_half",
          "refract_eta_squared", "fresnel_no_square", "depth_off_by_two", "jitter_x_only", "gamma_18",
          "ambient_times_two",
          # A fifth set, each confined to pixels the conditioning mask used to cover wholesale
          "fresnel_grazing_clamp", "tir_near_critical", "shadow_near_ignored")
FAULT = set()
VARIANCE = []  # the last render's variance of each pixel's mean (jittered, spp > 1), or empty


def normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def stored(a):
    """A ray's or a hit's coordinates as the tracer keeps them (float32 with --float32)."""
    return a.astype(np.float32).astype(np.float64) if OPT.float32 else a


def offset(p):
    """How far a ray leaving p starts from it (a column, for broadcasting)."""
    e = np.full(len(p), OPT.offset)
    if OPT.relative:
        e = e * np.maximum(1.0, np.abs(p).max(1))
    return e[:, None]


def leave(p, side, d):
    """The start of a ray leaving p in direction d, on the side of the surface that ``side`` points to."""
    return stored(p + (d if OPT.along == "ray" else side) * offset(p))


def cross(a, b):
    """np.cross of the last axis, the same products and differences without its axis shuffling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)


# ---- intersection: each returns t (inf for a miss) and what is needed to shade ------------------------------

def hit_sphere(o, d, center, radius):
    oc = o - center
    b = dot(oc, d)
    c = dot(oc, oc) - (radius if "sphere_radius_squared" in FAULT else radius * radius)
    disc = b * b - c
    t = np.full(len(o), np.inf)
    ok = disc >= 0
    s = np.sqrt(np.where(ok, disc, 0))
    t0, t1 = -b - s, -b + s
    if "sphere_far_root" in FAULT:
        return np.where(ok & (t1 > 0), t1, np.inf)
    if "sphere_near_only" in FAULT:  # the near root alone: a ray from inside misses
        return np.where(ok & (t0 > 0), t0, np.inf)
    t = np.where(ok & (t0 > 0), t0, np.where(ok & (t1 > 0), t1, np.inf))
    return t


def hit_rectangle(o, d, rect):
    n, c = np.array(rect["normal"]), np.array(rect["center"])
    dn = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((c - o) @ n) / dn
    p = o + d * t[:, None]
    a, b = (p - c) @ np.array(rect["u"]), (p - c) @ np.array(rect["v"])
    hu, hv = rect["half_size"]
    if "rect_wide" in FAULT:  # the size taken for the half size along u
        hu = 2 * hu
    if "rect_u_half" in FAULT:  # the half size halved again
        hu = hu / 2
    inside = (np.abs(a) <= hu) & ((np.abs(b) <= hv) | ("rect_v_ignored" in FAULT)) & (t > 0) & np.isfinite(t)
    return np.where(inside, t, np.inf)


class MeshBVH:
    """Triangles in a binary tree of boxes (median split on the longest axis)."""

    def __init__(self, vertices, faces):
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        self.v0 = v[f[:, 0]]
        self.e1 = v[f[:, 1]] - self.v0
        self.e2 = v[f[:, 2]] - self.v0
        self.normals = np.cross(self.e1, self.e2)
        self.normals /= np.maximum(np.linalg.norm(self.normals, axis=1, keepdims=True), 1e-300)
        lo = np.minimum(np.minimum(v[f[:, 0]], v[f[:, 1]]), v[f[:, 2]])
        hi = np.maximum(np.maximum(v[f[:, 0]], v[f[:, 1]]), v[f[:, 2]])
        self.nodes = []  # (lo, hi, left, right, triangle indices or None)
        self.root = self._build(np.arange(len(f)), lo, hi)

    def _build(self, idx, lo, hi):
        box_lo, box_hi = lo[idx].min(0), hi[idx].max(0)
        node = len(self.nodes)
        self.nodes.append(None)
        if len(idx) <= LEAF:
            self.nodes[node] = (box_lo, box_hi, -1, -1, idx)
            return node
        centre = (lo[idx] + hi[idx]) / 2
        axis = int(np.argmax(box_hi - box_lo))
        order = idx[np.argsort(centre[:, axis], kind="stable")]
        half = len(order) // 2
        left = self._build(order[:half], lo, hi)
        right = self._build(order[half:], lo, hi)
        self.nodes[node] = (box_lo, box_hi, left, right, None)
        return node

    def intersect(self, o, d, t_best):
        """Nearest hits closer than t_best (updated in place); returns (hit mask, triangle index)."""
        tri = np.full(len(o), -1)
        inv = 1.0 / np.where(d == 0, 1e-300, d)
        self._visit(self.root, np.arange(len(o)), o, inv, o, d, t_best, tri)
        return tri >= 0, tri

    def _visit(self, node, rays, ro, ri, o, d, t_best, tri):
        """``ro`` and ``ri``: the origins and inverse directions of ``rays`` (handed down, not gathered again)."""
        lo, hi, left, right, idx = self.nodes[node]
        t0 = (lo - ro) * ri
        t1 = (hi - ro) * ri
        a, b = np.minimum(t0, t1), np.maximum(t0, t1)
        near = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
        far = np.minimum(np.minimum(b[:, 0], b[:, 1]), b[:, 2])
        keep = (near <= far) & (far > 0) & (near < t_best[rays])
        rays = rays[keep]
        if len(rays) == 0:
            return
        if idx is None:
            ro, ri = ro[keep], ri[keep]
            self._visit(left, rays, ro, ri, o, d, t_best, tri)
            self._visit(right, rays, ro, ri, o, d, t_best, tri)
            return
        # Moller-Trumbore, rays x triangles of the leaf
        ro, rd = o[rays][:, None, :], d[rays][:, None, :]
        if "mesh_holes" in FAULT:  # the last triangle of every leaf is skipped
            idx = idx[:-1]
        e1, e2, v0 = self.e1[idx][None], self.e2[idx][None], self.v0[idx][None]
        pv = cross(rd, e2)
        det = np.einsum("rtk,rtk->rt", e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_det = 1.0 / det
            tv = ro - v0
            u = np.einsum("rtk,rtk->rt", tv, pv) * inv_det
            qv = cross(tv, e1)
            w = np.einsum("rtk,rtk->rt", rd, qv) * inv_det
            t = np.einsum("rtk,rtk->rt", e2, qv) * inv_det
        ok = (det > 0 if "triangle_culled" in FAULT else det != 0) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        tk = t[np.arange(len(rays)), k]
        closer = (tk <= t_best[rays]) & np.isfinite(tk) if OPT.ties_last else tk < t_best[rays]
        t_best[rays[closer]] = tk[closer]
        tri[rays[closer]] = idx[k[closer]]


class Scene:
    def __init__(self, data):
        self.data = data
        self.shapes = data["shapes"]
        self.materials = data["materials"]
        self.bvh = {i: MeshBVH(s["vertices"], s["faces"]) for i, s in enumerate(self.shapes) if s["type"] == "mesh"}

    def intersect(self, o, d, tmax=None):
        """Per ray: t (inf: a miss), the shape index and the geometric normal at the hit."""
        n_rays = len(o)
        t = np.full(n_rays, np.inf) if tmax is None else tmax.copy()
        shape = np.full(n_rays, -1)
        normal = np.zeros((n_rays, 3))
        for i, s in enumerate(self.shapes):
            if s["type"] == "sphere":
                ti = hit_sphere(o, d, np.array(s["center"]), s["radius"])
            elif s["type"] == "rectangle":
                ti = hit_rectangle(o, d, s)
            else:
                hit, tri = self.bvh[i].intersect(o, d, t)  # updates t itself
                shape[hit] = i
                normal[hit] = self.bvh[i].normals[tri[hit]]
                continue
            closer = ((ti <= t) & np.isfinite(ti)) if OPT.ties_last else ti < t
            t[closer] = ti[closer]
            shape[closer] = i
            if s["type"] == "sphere":
                p = o[closer] + d[closer] * ti[closer, None]
                normal[closer] = (p - np.array(s["center"])) / s["radius"]
            else:
                normal[closer] = s["normal"]
        return t, shape, normal

    def occluded(self, o, d, dist):
        t, shape, _ = self.intersect(o, d, tmax=dist)
        if "shadow_near_ignored" in FAULT:  # a blocker nearer than 0.005 taken for the surface itself
            return (t < dist) & (t > 0.005)
        if "shadow_ignores_spheres" in FAULT:  # the shadow test written for planes and meshes alone
            blocked = (t < dist) & np.array([self.shapes[i]["type"] != "sphere" if i >= 0 else False for i in shape],
                                            dtype=bool)
            return blocked
        return t < dist


# ---- shading: the lecture's Whitted tree, one wavefront per depth ------------------------------------------

def albedo_at(scene, shape_idx, p):
    """Diffuse albedo of each hit (checkerboards are looked up on their rectangle)."""
    out = np.zeros((len(p), 3))
    for i in np.unique(shape_idx):
        sel = shape_idx == i
        s = scene.shapes[i]
        m = scene.materials[s["material"]]
        if m["type"] == "diffuse":
            out[sel] = m["albedo"]
        elif m["type"] == "mirror":  # mirror_plus_diffuse only
            out[sel] = m["reflectance"]
        else:
            q = p[sel] - np.array(s["center"])
            a = q @ np.array(s["u"]) + s["half_size"][0]
            b = q @ np.array(s["v"]) + s["half_size"][1]
            sq = m["square"] * (2.0 if "checker_scale_double" in FAULT else 1.0)
            odd = (np.floor(a / sq) + np.floor(b / sq)) % 2 == 1
            if "checker_swapped" in FAULT:
                odd = ~odd
            out[sel] = np.where(odd[:, None], m["albedo1"], m["albedo0"])
    if "albedo_grey" in FAULT:  # one number per albedo, its colour lost
        out = np.repeat(out.mean(1, keepdims=True), 3, 1)
    if "albedo_squared" in FAULT:  # the albedo applied twice
        out = out * out
    return out


class Recorder:
    """The ray tree of one camera sample, as SPEC.md's "Your own ray tree" asks for it: one node per ray,
    parents before children, filled in as the wavefronts trace it."""

    def __init__(self):
        self.nodes = []

    def add(self, kind, parent, depth, origin, direction, weight, factor, light=-1):
        self.nodes.append({"kind": kind, "parent": int(parent), "depth": int(depth), "origin": list(map(float, origin)),
                           "direction": list(map(float, direction)), "weight": list(map(float, weight)),
                           "factor": list(map(float, factor)), "light": int(light), "shape": -1})
        return len(self.nodes) - 1

    def set(self, i, **kw):
        self.nodes[i].update({k: (list(map(float, v)) if isinstance(v, np.ndarray) else v) for k, v in kw.items()})

    def tree(self, point):
        """Each node's radiance, leaves first: what it adds itself plus its children's, each times its factor."""
        rad = [np.asarray(n.get("local", [0.0] * 3), float) for n in self.nodes]
        for i in range(len(self.nodes) - 1, 0, -1):
            n = self.nodes[i]
            f = np.ones(3) if n["kind"] == "shadow" else np.asarray(n["factor"])
            rad[n["parent"]] = rad[n["parent"]] + f * rad[i]
        for n, r in zip(self.nodes, rad):
            n["radiance"] = [float(c) for c in r]
        return {"point": [float(c) for c in point], "value": self.nodes[0]["radiance"], "nodes": self.nodes}


def direct_light(scene, p, nf, albedo, weight, lights, ambient, rec=None, nid=None):
    """Ambient plus every light through its shadow ray, for diffuse hits p with normals nf facing the viewer."""
    amb = albedo * ambient * (0.0 if "ambient_missing" in FAULT else 1.0)
    if "ambient_squared" in FAULT:
        amb = albedo * ambient * ambient
    if "ambient_times_two" in FAULT:  # added once per side of the surface
        amb = 2 * albedo * ambient
    L = amb
    unlit = np.ones(len(p), bool)
    # The light's geometry (cos, r^2) is that of the hit point itself; only the shadow ray starts off the
    # surface (measuring cos and r from the moved point biases every lit pixel, by 2e-5 on two_lights).
    for k_light, light in enumerate(lights):
        if light["type"] == "point":
            to = np.array(light["position"]) - p
            dist = np.linalg.norm(to, axis=1)
            l = to / dist[:, None]
            power = np.array(light["intensity"])[None] / (1.0 if "no_falloff" in FAULT else (dist * dist)[:, None])
        else:
            l = np.broadcast_to(-np.array(light["direction"]), p.shape).copy()
            power = np.broadcast_to(np.array(light["irradiance"]), p.shape)
        origin = leave(p, nf, l) if "shadow_no_offset" not in FAULT else p
        if "shadow_offset" in FAULT:
            origin = origin + nf * 0.05  # starts far off the surface
        if light["type"] == "point":
            shadow_to = np.array(light["position"]) - origin
            if "shadow_light_offset" in FAULT:  # aimed at a point 0.1 beside the light
                shadow_to = shadow_to + np.array([0.1, 0.0, 0.0])
            shadow_dist = np.linalg.norm(shadow_to, axis=1)
            shadow_d = shadow_to / shadow_dist[:, None]
            if OPT.shadow_short:
                shadow_dist = shadow_dist - offset(p)[:, 0]
            if "shadow_unbounded" in FAULT:  # anything beyond the light blocks it too
                shadow_dist = np.full(len(p), np.inf)
            if "shadow_unit_tmax" in FAULT:  # t < 1 kept from an unnormalised direction
                shadow_dist = np.ones(len(p))
        else:
            shadow_d, shadow_dist = l, np.full(len(p), np.inf)
        cos = dot(nf, l)
        facing = cos > 0
        lit = facing.copy()
        if "no_shadows" not in FAULT:
            lit[facing] = ~scene.occluded(origin[facing], shadow_d[facing], shadow_dist[facing])
        if "shadow_first_light" in FAULT:  # the first light's shadow test reused for the others
            if k_light == 0:
                first_blocked = facing & ~lit
            lit = facing & ~first_blocked
        unlit &= ~lit
        brdf = albedo if "albedo_no_pi" in FAULT else albedo / np.pi
        term = np.where(lit[:, None], brdf * power * (1.0 if "no_cosine" in FAULT else cos[:, None]), 0)
        L = L + term
        if rec is not None:
            for j in range(len(p)):
                s = rec.add("shadow", nid[j], rec.nodes[nid[j]]["depth"] + 1, origin[j], shadow_d[j], weight[j],
                            np.ones(3), light=k_light)
                status = "behind" if not facing[j] else ("lit" if lit[j] else "occluded")
                blocker = -1
                if status == "occluded":
                    _, sh, _ = scene.intersect(origin[j:j + 1], shadow_d[j:j + 1], tmax=shadow_dist[j:j + 1])
                    blocker = int(sh[0])
                rec.set(s, status=status, shape=blocker, cos=float(abs(cos[j])), local=term[j])
    if "ambient_shadowed" in FAULT:  # ambient only where some light reaches
        L = L - np.where(unlit[:, None], amb, 0)
        amb = amb - np.where(unlit[:, None], amb, 0)
    if rec is not None:
        for j in range(len(p)):
            rec.set(nid[j], albedo=albedo[j], local=amb[j])
    return L * weight


def render(data, spp, pattern, seed, rec=None, pick=None):
    """The image and its components; with ``rec`` (a Recorder), one camera sample alone, ``pick`` = (x, y,
    sample index), its tree recorded (and its raster point in ``rec.point``)."""
    scene = Scene(data)
    cam, st = data["camera"], data["render"]
    W, H = cam["width"], cam["height"]
    k = int(round(spp ** 0.5))
    # Sample points: pixel-major, sample index s = b k + a inside each pixel.
    j, i = np.divmod(np.arange(W * H), W)
    s = np.arange(spp)
    if pattern == "centers":
        if k * k != spp:
            raise SystemExit(f"--spp {spp}: the centers pattern needs a perfect square")
        fx, fy = ((s % k) + 0.5) / k, ((s // k) + 0.5) / k
        if "centers_jittered" in FAULT:  # the jittered points drawn for the centres too
            jit = np.random.default_rng(seed).random((2, spp))
            fx, fy = ((s % k) + jit[0]) / k, ((s // k) + jit[1]) / k
        if "centers_corner" in FAULT:  # the strata's corners, not their centres
            fx, fy = (s % k) / k, (s // k) / k
        px = (i[:, None] + fx[None]).ravel()
        py = (j[:, None] + fy[None]).ravel()
    else:
        rng = np.random.default_rng(seed)
        u = rng.random((W * H, spp, 2))
        if "jitter_x_only" in FAULT:  # jittered across, the stratum's centre down
            u[..., 1] = 0.5
        if "jitter_shared" in FAULT:  # one pixel's offsets drawn for all
            u = np.broadcast_to(u[:1], u.shape)
        if "jitter_half" in FAULT:  # jitter over half of each stratum
            u = u * 0.5
        if k * k == spp and "jitter_one_stratum" not in FAULT:  # one point in each of k x k strata
            u = (np.stack([s % k, s // k], -1)[None] + u) / k
        elif k * k == spp:  # every point in the first stratum
            u = u / k
        px = (i[:, None] + u[..., 0]).ravel()
        py = (j[:, None] + u[..., 1]).ravel()
    if rec is not None:
        at = (pick[1] * W + pick[0]) * spp + pick[2]
        px, py = px[at:at + 1], py[at:at + 1]
        rec.point = (float(px[0]), float(py[0]))
    f, r, up = (np.array(cam[x]) for x in ("forward", "right", "up"))
    if "half_pixel" in FAULT:  # pixel corners taken for pixel centres
        px, py = px + 0.5, py + 0.5
    if "pixel_y_offset" in FAULT:  # half a pixel added to the row only
        py = py + 0.5
    tan_x, tan_y = cam["tan_x"], cam["tan_y"]
    if "fov_wide" in FAULT:  # the field of view 5 % too wide
        tan_x, tan_y = tan_x * 1.05, tan_y * 1.05
    if "aspect_ignored" in FAULT:  # the image taken for square
        tan_x = tan_y
    sx = (2 * px / W - 1) * tan_x
    sy = (1 - 2 * py / H) * tan_y
    if "flip_y" in FAULT:  # row 0 taken for the bottom
        sy = -sy
    if "flip_x" in FAULT:  # right = forward x up, the other handedness
        sx = -sx
    d = stored(normalize(f[None] + sx[:, None] * r[None] + sy[:, None] * up[None]))
    o = np.broadcast_to(np.array(cam["eye"]), d.shape).copy()
    if "eye_shifted" in FAULT:  # the eye 0.02 off along the camera's right
        o = o + 0.02 * r[None]
    n_samples = len(d)
    # Per component (0 direct, 1 via reflection, 2 via refraction: the first specular event of the path).
    radiance = np.zeros((3, n_samples, 3))
    background, ambient = np.array(st["background"]), np.array(st["ambient"])

    # A wavefront: origins, directions, weights, the sample each ray adds to, its component and (when a tree
    # is recorded) its node.
    nid = np.zeros(n_samples, int)
    if rec is not None:
        rec.add("camera", -1, 0, o[0], d[0], np.ones(3), np.ones(3))
    wave = (o, d, np.ones((n_samples, 3)), np.arange(n_samples), np.zeros(n_samples, int), nid)
    max_depth = st["max_depth"] + (-1 if "depth_short" in FAULT else 1 if "depth_long" in FAULT else 0)
    if "depth_off_by_two" in FAULT:
        max_depth = st["max_depth"] - 2
    glass_extra = 2 if "depth_mirror_only" in FAULT else 0  # the limit applied to mirrors alone
    for depth in range(max(0, max_depth) + 1 + glass_extra):
        o, d, w, sample, comp, nid = wave
        if len(o) == 0:
            break
        t, shape, n = scene.intersect(o, d)
        t = stored(t)
        miss = shape < 0
        np.add.at(radiance, (comp[miss], sample[miss]), w[miss] * background)
        if rec is not None:
            for j in np.nonzero(miss)[0]:
                rec.set(nid[j], status="missed", local=background)
        hit = ~miss
        o, d, w, sample, t, shape, n, comp = o[hit], d[hit], w[hit], sample[hit], t[hit], shape[hit], n[hit], comp[hit]
        nid = nid[hit]
        p = stored(o + d * t[:, None])
        cos_d = dot(d, n)
        front = cos_d < 0
        nf = np.where(front[:, None], n, -n)  # faces the incoming ray
        kind = np.array([scene.materials[scene.shapes[x]["material"]]["type"] for x in shape], dtype=object)
        diffuse = (kind == "diffuse") | (kind == "checker")
        if rec is not None:
            for j in range(len(o)):
                rec.set(nid[j], shape=int(shape[j]), t=float(t[j]), point=p[j], normal=n[j], cos=float(abs(cos_d[j])),
                        entering=bool(front[j]), status="diffuse" if diffuse[j] else
                        ("depth_limit" if depth >= max_depth else "specular"))
        if "mirror_plus_diffuse" in FAULT:  # a mirror shaded as a diffuse surface too
            m_hit = kind == "mirror"
            if m_hit.any():
                Lm = direct_light(scene, p[m_hit], nf[m_hit], albedo_at(scene, shape[m_hit], p[m_hit]), w[m_hit],
                                  data["lights"], ambient)
                np.add.at(radiance, (comp[m_hit], sample[m_hit]), Lm)
        if diffuse.any():
            alb = albedo_at(scene, shape[diffuse], p[diffuse])
            Ld = direct_light(scene, p[diffuse], nf[diffuse], alb, w[diffuse], data["lights"], ambient, rec,
                              nid[diffuse])
            np.add.at(radiance, (comp[diffuse], sample[diffuse]), Ld)
        if depth >= max_depth + glass_extra:
            if "depth_background" in FAULT:  # the ray past the limit taken for a miss
                np.add.at(radiance, (comp[~diffuse], sample[~diffuse]), w[~diffuse] * background)
            break  # a mirror or glass hit at the depth limit is black
        spec = ~diffuse
        if depth >= max_depth:  # depth_mirror_only: past the limit, glass goes on and mirrors are black
            spec &= kind == "glass"
        p, d, nf, w, sample, shape, front = p[spec], d[spec], nf[spec], w[spec], sample[spec], shape[spec], front[spec]
        comp, nid = comp[spec], nid[spec]
        kind = kind[spec]
        refl_d = normalize(d - 2 * dot(d, nf)[:, None] * nf)
        if "reflect_about_up" in FAULT:  # every mirror taken for a floor: reflected about +y
            up = np.array([0.0, 1.0, 0.0])
            refl_d = np.where((kind == "mirror")[:, None], normalize(d - 2 * (d @ up)[:, None] * up), refl_d)
        if "reflect_sign" in FAULT:  # d + 2 (d.n) n
            refl_d = normalize(d + 2 * dot(d, nf)[:, None] * nf)
        if "reflect_off_axis" in FAULT:  # the mirror direction tilted by about 3 degrees
            refl_d = normalize(refl_d + 0.05 * np.cross(nf, [0.0, 0.0, 1.0]) + 0.05 * np.cross(nf, [1.0, 0.0, 0.0]))
        refl_w = w.copy()
        mirror = kind == "mirror"
        for x in np.unique(shape[mirror]):
            sel = mirror & (shape == x)
            if "mirror_no_reflectance" not in FAULT:
                refl_w[sel] *= scene.materials[scene.shapes[x]["material"]]["reflectance"]
            if "mirror_reflectance_half" in FAULT:
                refl_w[sel] *= 0.5
        glass = kind == "glass"
        ior_in = np.array([scene.materials[scene.shapes[x]["material"]].get("ior_inside", 1.0) for x in shape])
        ior_out = np.array([scene.materials[scene.shapes[x]["material"]].get("ior_outside", 1.0) for x in shape])
        n1, n2 = np.where(front, ior_out, ior_in), np.where(front, ior_in, ior_out)
        eta = n1 / n2 if "eta_inverted" not in FAULT else n2 / n1
        cos_i = np.minimum(1.0, np.abs(dot(d, nf)))
        sin2_t = eta * eta * (1 - cos_i * cos_i)
        eta_dir = eta
        if "refract_eta_squared" in FAULT:  # Snell's law with eta^2 (the direction alone)
            eta_dir = eta * eta
            sin2_t_dir = eta_dir * eta_dir * (1 - cos_i * cos_i)
        tir = sin2_t > 1 if OPT.tir_strict else sin2_t >= 1
        if "tir_early" in FAULT:  # the critical angle taken too soon
            tir = sin2_t >= 0.8
        if "tir_near_critical" in FAULT:  # "numerically safe": total reflection from sin^2 = 0.99
            tir = sin2_t >= 0.99
        cos_t = np.sqrt(np.maximum(0.0, 1 - sin2_t))
        cf = cos_i
        if "fresnel_grazing_clamp" in FAULT:  # the cosine kept from 0 "to avoid the grazing singularity"
            cf = np.maximum(cos_i, 0.05)
            cos_t = np.sqrt(np.maximum(0.0, 1 - eta * eta * (1 - cf * cf)))
        rs = (n1 * cf - n2 * cos_t) / (n1 * cf + n2 * cos_t)
        rp = (n2 * cf - n1 * cos_t) / (n2 * cf + n1 * cos_t)
        F = 0.5 * (rs * rs + rp * rp)
        if "fresnel_constant" in FAULT:
            F = np.full(len(F), 0.1)
        elif "fresnel_rs_only" in FAULT:  # the s-polarised term alone
            F = rs * rs
        elif "fresnel_rp_only" in FAULT:  # the p-polarised term alone
            F = rp * rp
        elif "fresnel_no_square" in FAULT:  # the amplitudes averaged, not their squares
            F = np.clip(0.5 * (np.abs(rs) + np.abs(rp)), 0, 1)
        elif "fresnel_schlick" in FAULT:  # Schlick's approximation, not the exact Fresnel equations
            r0 = ((n1 - n2) / (n1 + n2)) ** 2
            c = np.where(n1 > n2, cos_t, cos_i)
            F = r0 + (1 - r0) * (1 - c) ** 5
        if "fresnel_swapped" in FAULT:  # the reflected and the transmitted share exchanged
            F = 1 - F
        F = np.where(tir, 0.0 if "tir_dropped" in FAULT or "tir_refracts" in FAULT else 0.5 if "tir_half" in FAULT
                     else 1.0, F)
        refl_w[glass] *= F[glass, None]
        refr = glass & (~tir if "tir_refracts" not in FAULT else True)
        refr_d = normalize(eta[:, None] * d + (eta * cos_i - cos_t)[:, None] * nf)
        if "refract_eta_squared" in FAULT:
            cos_td = np.sqrt(np.maximum(0.0, 1 - sin2_t_dir))
            refr_d = normalize(eta_dir[:, None] * d + (eta_dir * cos_i - cos_td)[:, None] * nf)
        if "refract_cos_signed" in FAULT:  # d . n (negative) taken for cos(theta_i)
            c_s = dot(d, nf)
            refr_d = normalize(eta[:, None] * d + (eta * c_s - cos_t)[:, None] * nf)
        if "tir_refracts" in FAULT:  # past the critical angle, on through the surface unbent
            refr_d = np.where(tir[:, None], d, refr_d)
        if "refract_normal_unflipped" in FAULT:  # leaving glass, the outward normal kept
            n_out = np.where(front[:, None], nf, -nf)
            refr_d = normalize(eta[:, None] * d + (eta * cos_i - cos_t)[:, None] * n_out)
        if "refract_no_bend" in FAULT:  # the refracted ray goes straight on
            refr_d = d.copy()
        refr_w = w * ((1 - F) * (1.0 if "no_eta2" in FAULT else eta * eta))[:, None]
        # Whitted's adaptive tree depth (SPEC.md): a branch lighter than min_weight is not traced. (The
        # per-sample budget of 65,536 specular rays is never reached by the canonical scenes; this tracer
        # does not count it.)
        refl = refl_w.max(1) >= OPT.min_weight
        refr = refr & (refr_w.max(1) >= OPT.min_weight)
        comp_r = comp if depth > 0 else np.full(len(comp), 1)
        comp_t = comp if depth > 0 else np.full(len(comp), 2)
        o_r, o_t = leave(p[refl], nf[refl], refl_d[refl]), leave(p[refr], -nf[refr], refr_d[refr])
        nid_r, nid_t = np.zeros(int(refl.sum()), int), np.zeros(int(refr.sum()), int)
        if rec is not None:
            for j in range(len(p)):
                lost_r = None if refl[j] else "below_min_weight"
                lost_t = ("not_applicable" if not glass[j] else "total_internal_reflection" if tir[j] else
                          None if refr[j] else "below_min_weight")
                rec.set(nid[j], no_reflect=lost_r, no_refract=lost_t,
                        **({"F": float(F[j]), "eta": float(eta[j])} if glass[j] else {}))
            for out_ids, sel, origin, dirs, weights, kind_name in (
                    (nid_r, refl, o_r, refl_d, refl_w, "reflected"), (nid_t, refr, o_t, refr_d, refr_w, "refracted")):
                for m, j in enumerate(np.nonzero(sel)[0]):
                    out_ids[m] = rec.add(kind_name, nid[j], depth + 1, origin[m], dirs[j], weights[j],
                                         weights[j] / np.where(w[j] == 0, 1, w[j]))
        wave = (np.concatenate([o_r, o_t]),
                stored(np.concatenate([refl_d[refl], refr_d[refr]])),
                np.concatenate([refl_w[refl], refr_w[refr]]),
                np.concatenate([sample[refl], sample[refr]]),
                np.concatenate([comp_r[refl], comp_t[refr]]),
                np.concatenate([nid_r, nid_t]))
    if rec is not None:
        return None, None
    comps = radiance.reshape(3, H, W, spp, 3).mean(axis=3)
    image = radiance.sum(0).reshape(H, W, spp, 3).mean(axis=2)
    if "srgb_output" in FAULT:  # written for a screen, not as linear radiance
        enc = lambda x: np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.clip(x, 0, None) ** (1 / 2.4) - 0.055)
        image, comps = enc(image), enc(comps)
    if "bgr_channels" in FAULT:
        image, comps = image[..., ::-1], comps[..., ::-1]
    if "gamma_18" in FAULT:  # a display gamma of 1.8
        image, comps = np.clip(image, 0, None) ** (1 / 1.8), np.clip(comps, 0, None) ** (1 / 1.8)
    if "gamma_22" in FAULT:  # a display gamma of 2.2
        image, comps = np.clip(image, 0, None) ** (1 / 2.2), np.clip(comps, 0, None) ** (1 / 2.2)
    if "clamp_output" in FAULT:  # clipped to [0, 1] as for an 8-bit file
        image, comps = np.clip(image, 0, 1), np.clip(comps, 0, 1)
    if "luma_only" in FAULT:  # a grey image: the luminance in every channel
        grey = lambda x: np.repeat((x @ np.array([0.2126, 0.7152, 0.0722]))[..., None], 3, -1)
        image, comps = grey(image), grey(comps)
    comps, image = comps.astype(np.float32), image.astype(np.float32)
    # The variance of each pixel's mean (sample variance / spp): what the statistical gate's Welch test
    # takes from the EXR's variance layer. Only random samples have one; the centres are not a sample.
    per_sample = radiance.sum(0).reshape(H, W, spp, 3)
    VARIANCE[:] = [per_sample.var(axis=2, ddof=1).astype(np.float32) / spp] if pattern == "jittered" and spp > 1 else []
    return image, dict(zip(("direct", "reflection", "refraction"), comps))


def write_exr(path, image, components=None, variance=None):
    import OpenEXR
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    channels = {"RGB": np.ascontiguousarray(image, dtype=np.float32)}
    layers = dict(components or {})
    if variance is not None:
        layers["variance"] = variance
    for name, c in layers.items():  # layers: direct.R, direct.G, direct.B, ..., variance.R, ...
        for i, ch in enumerate("RGB"):
            channels[f"{name}.{ch}"] = np.ascontiguousarray(c[..., i], dtype=np.float32)
    with OpenEXR.File(header, channels) as f:
        f.write(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", help="a scene exported as JSON (python -m scenes export SCENE --json FILE)")
    ap.add_argument("out", help="linear RGB EXR to write")
    ap.add_argument("--spp", type=int, default=None, help="samples per pixel (default: the scene's)")
    ap.add_argument("--pattern", choices=("centers", "jittered"), default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-components", action="store_true", help="write no component layers")
    ap.add_argument("--no-variance", action="store_true",
                    help="write no variance layer (jittered: the variance of each pixel's mean, for the Welch test)")
    g = ap.add_argument_group("choices a correct tracer may make either way (all pass the gate)")
    g.add_argument("--offset", type=float, default=Choices.offset, help="ray-start offset (default 1e-4)")
    g.add_argument("--offset-rule", choices=("relative", "fixed"), default="relative",
                   help="relative: the offset times max(1, |p|); fixed: the offset itself")
    g.add_argument("--offset-along", choices=("normal", "ray"), default="normal",
                   help="move the start along the surface normal, or along the ray (a t_min)")
    g.add_argument("--shadow-end", choices=("light", "short"), default="light",
                   help="shadow rays end at the light, or the offset before it")
    g.add_argument("--min-weight", type=float, default=Choices.min_weight,
                   help="weight below which a reflected or refracted ray is not traced; 0: no cutoff")
    g.add_argument("--float32", action="store_true", help="keep rays and hit points in float32")
    g.add_argument("--ties", choices=("first", "last"), default="first",
                   help="which of two shapes at the same distance is hit")
    g.add_argument("--tir", choices=("geq", "strict"), default="geq",
                   help="total internal reflection at sin^2 >= 1 (geq) or only > 1 (strict)")
    t = ap.add_argument_group("one sample's ray tree (SPEC.md, \"Your own ray tree\"), instead of the image")
    t.add_argument("--tree", metavar="FILE", help="write the ray tree of one camera sample to FILE (JSON); "
                   "`out` is then not written")
    t.add_argument("--pixel", type=int, nargs=2, metavar=("X", "Y"), help="the sample's pixel")
    t.add_argument("--sample", type=int, default=0, help="the sample's index in its pixel (default 0)")
    ap.add_argument("--fault", action="append", choices=FAULTS, default=[], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not (0 < args.offset < 1) or not (0 <= args.min_weight < 1):
        ap.error("--offset must be in (0, 1) and --min-weight in [0, 1)")
    OPT.offset, OPT.relative, OPT.along = args.offset, args.offset_rule == "relative", args.offset_along
    OPT.shadow_short, OPT.min_weight, OPT.float32 = args.shadow_end == "short", args.min_weight, args.float32
    OPT.ties_last, OPT.tir_strict = args.ties == "last", args.tir == "strict"
    FAULT.update(args.fault)
    with open(args.scene) as fh:
        data = json.load(fh)
    spp = args.spp or data["render"]["spp"]
    pattern = args.pattern or data["render"]["pattern"]
    if args.tree:
        W, H = data["camera"]["width"], data["camera"]["height"]
        if args.pixel is None or not (0 <= args.pixel[0] < W and 0 <= args.pixel[1] < H) or not 0 <= args.sample < spp:
            ap.error(f"--tree needs --pixel X Y inside the {W} x {H} image and --sample from 0 to {spp - 1}")
        rec = Recorder()
        render(data, spp, pattern, args.seed, rec=rec, pick=(args.pixel[0], args.pixel[1], args.sample))
        with open(args.tree, "w") as fh:
            json.dump(rec.tree(rec.point), fh)
        return 0
    image, components = render(data, spp, pattern, args.seed)
    write_exr(args.out, image, None if args.no_components else components,
              None if args.no_variance or not VARIANCE else VARIANCE[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
