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

EPS = 1e-4  # how far a secondary ray starts off the surface, relative to max(1, |p|): a typical choice
LEAF = 16  # triangles per BVH leaf
MIN_WEIGHT = 1e-4  # reflected and refracted rays of less weight are not traced (SPEC.md)
# Bugs a student might write, planted on request (--fault) so that the suite's tests can show the gate
# catching them and naming the right region; never set by default.
FAULTS = ("eta_inverted", "no_shadows", "fresnel_constant", "reflect_off_axis", "shadow_offset")
FAULT = set()


def normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)


# ---- intersection: each returns t (inf for a miss) and what is needed to shade ------------------------------

def hit_sphere(o, d, center, radius):
    oc = o - center
    b = dot(oc, d)
    c = dot(oc, oc) - radius * radius
    disc = b * b - c
    t = np.full(len(o), np.inf)
    ok = disc >= 0
    s = np.sqrt(np.where(ok, disc, 0))
    t0, t1 = -b - s, -b + s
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
    inside = (np.abs(a) <= hu) & (np.abs(b) <= hv) & (t > 0) & np.isfinite(t)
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
        self._visit(self.root, np.arange(len(o)), o, d, inv, t_best, tri)
        return tri >= 0, tri

    def _visit(self, node, rays, o, d, inv, t_best, tri):
        lo, hi, left, right, idx = self.nodes[node]
        t0 = (lo - o[rays]) * inv[rays]
        t1 = (hi - o[rays]) * inv[rays]
        near = np.minimum(t0, t1).max(1)
        far = np.maximum(t0, t1).min(1)
        rays = rays[(near <= far) & (far > 0) & (near < t_best[rays])]
        if len(rays) == 0:
            return
        if idx is None:
            self._visit(left, rays, o, d, inv, t_best, tri)
            self._visit(right, rays, o, d, inv, t_best, tri)
            return
        # Moller-Trumbore, rays x triangles of the leaf
        ro, rd = o[rays][:, None, :], d[rays][:, None, :]
        e1, e2, v0 = self.e1[idx][None], self.e2[idx][None], self.v0[idx][None]
        pv = np.cross(rd, e2)
        det = np.einsum("rtk,rtk->rt", e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_det = 1.0 / det
            tv = ro - v0
            u = np.einsum("rtk,rtk->rt", tv, pv) * inv_det
            qv = np.cross(tv, e1)
            w = np.einsum("rtk,rtk->rt", rd, qv) * inv_det
            t = np.einsum("rtk,rtk->rt", e2, qv) * inv_det
        ok = (det != 0) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        tk = t[np.arange(len(rays)), k]
        closer = tk < t_best[rays]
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
            closer = ti < t
            t[closer] = ti[closer]
            shape[closer] = i
            if s["type"] == "sphere":
                p = o[closer] + d[closer] * ti[closer, None]
                normal[closer] = (p - np.array(s["center"])) / s["radius"]
            else:
                normal[closer] = s["normal"]
        return t, shape, normal

    def occluded(self, o, d, dist):
        t, _, _ = self.intersect(o, d, tmax=dist)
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
        else:
            q = p[sel] - np.array(s["center"])
            a = q @ np.array(s["u"]) + s["half_size"][0]
            b = q @ np.array(s["v"]) + s["half_size"][1]
            odd = (np.floor(a / m["square"]) + np.floor(b / m["square"])) % 2 == 1
            out[sel] = np.where(odd[:, None], m["albedo1"], m["albedo0"])
    return out


def direct_light(scene, p, nf, albedo, weight, lights, ambient):
    """Ambient plus every light through its shadow ray, for diffuse hits p with normals nf facing the viewer."""
    L = albedo * ambient
    # The light's geometry (cos, r^2) is that of the hit point itself; only the shadow ray starts off the
    # surface (measuring cos and r from the moved point biases every lit pixel, by 2e-5 on two_lights).
    origin = p + nf * (EPS * np.maximum(1.0, np.abs(p).max(1)))[:, None]
    if "shadow_offset" in FAULT:
        origin = origin + nf * 0.05  # starts far off the surface
    for light in lights:
        if light["type"] == "point":
            to = np.array(light["position"]) - p
            dist = np.linalg.norm(to, axis=1)
            l = to / dist[:, None]
            power = np.array(light["intensity"])[None] / (dist * dist)[:, None]
            shadow_to = np.array(light["position"]) - origin
            shadow_dist = np.linalg.norm(shadow_to, axis=1)
            shadow_d = shadow_to / shadow_dist[:, None]
        else:
            l = np.broadcast_to(-np.array(light["direction"]), p.shape).copy()
            power = np.broadcast_to(np.array(light["irradiance"]), p.shape)
            shadow_d, shadow_dist = l, np.full(len(p), np.inf)
        cos = dot(nf, l)
        facing = cos > 0
        lit = facing.copy()
        if "no_shadows" not in FAULT:
            lit[facing] = ~scene.occluded(origin[facing], shadow_d[facing], shadow_dist[facing])
        L = L + np.where(lit[:, None], albedo / np.pi * power * cos[:, None], 0)
    return L * weight


def render(data, spp, pattern, seed):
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
        px = (i[:, None] + fx[None]).ravel()
        py = (j[:, None] + fy[None]).ravel()
    else:
        rng = np.random.default_rng(seed)
        u = rng.random((W * H, spp, 2))
        if k * k == spp:  # one point in each of k x k strata
            u = (np.stack([s % k, s // k], -1)[None] + u) / k
        px = (i[:, None] + u[..., 0]).ravel()
        py = (j[:, None] + u[..., 1]).ravel()
    f, r, up = (np.array(cam[x]) for x in ("forward", "right", "up"))
    sx = (2 * px / W - 1) * cam["tan_x"]
    sy = (1 - 2 * py / H) * cam["tan_y"]
    d = normalize(f[None] + sx[:, None] * r[None] + sy[:, None] * up[None])
    o = np.broadcast_to(np.array(cam["eye"]), d.shape).copy()
    n_samples = len(d)
    # Per component (0 direct, 1 via reflection, 2 via refraction: the first specular event of the path).
    radiance = np.zeros((3, n_samples, 3))
    background, ambient = np.array(st["background"]), np.array(st["ambient"])

    # A wavefront: origins, directions, weights, the sample each ray adds to, and its component.
    wave = (o, d, np.ones((n_samples, 3)), np.arange(n_samples), np.zeros(n_samples, int))
    for depth in range(st["max_depth"] + 1):
        o, d, w, sample, comp = wave
        if len(o) == 0:
            break
        t, shape, n = scene.intersect(o, d)
        miss = shape < 0
        np.add.at(radiance, (comp[miss], sample[miss]), w[miss] * background)
        hit = ~miss
        o, d, w, sample, t, shape, n, comp = o[hit], d[hit], w[hit], sample[hit], t[hit], shape[hit], n[hit], comp[hit]
        p = o + d * t[:, None]
        cos_d = dot(d, n)
        front = cos_d < 0
        nf = np.where(front[:, None], n, -n)  # faces the incoming ray
        kind = np.array([scene.materials[scene.shapes[x]["material"]]["type"] for x in shape], dtype=object)
        diffuse = (kind == "diffuse") | (kind == "checker")
        if diffuse.any():
            Ld = direct_light(scene, p[diffuse], nf[diffuse], albedo_at(scene, shape[diffuse], p[diffuse]),
                              w[diffuse], data["lights"], ambient)
            np.add.at(radiance, (comp[diffuse], sample[diffuse]), Ld)
        if depth == st["max_depth"]:
            break  # a mirror or glass hit at the depth limit is black
        eps = (EPS * np.maximum(1.0, np.abs(p).max(1)))[:, None]
        spec = ~diffuse
        p, d, nf, w, sample, shape, front = p[spec], d[spec], nf[spec], w[spec], sample[spec], shape[spec], front[spec]
        comp = comp[spec]
        kind = kind[spec]
        refl_d = normalize(d - 2 * dot(d, nf)[:, None] * nf)
        if "reflect_off_axis" in FAULT:  # the mirror direction tilted by about 3 degrees
            refl_d = normalize(refl_d + 0.05 * np.cross(nf, [0.0, 0.0, 1.0]) + 0.05 * np.cross(nf, [1.0, 0.0, 0.0]))
        refl_w = w.copy()
        mirror = kind == "mirror"
        for x in np.unique(shape[mirror]):
            sel = mirror & (shape == x)
            refl_w[sel] *= scene.materials[scene.shapes[x]["material"]]["reflectance"]
        glass = kind == "glass"
        ior_in = np.array([scene.materials[scene.shapes[x]["material"]].get("ior_inside", 1.0) for x in shape])
        ior_out = np.array([scene.materials[scene.shapes[x]["material"]].get("ior_outside", 1.0) for x in shape])
        n1, n2 = np.where(front, ior_out, ior_in), np.where(front, ior_in, ior_out)
        eta = n1 / n2 if "eta_inverted" not in FAULT else n2 / n1
        cos_i = np.minimum(1.0, np.abs(dot(d, nf)))
        sin2_t = eta * eta * (1 - cos_i * cos_i)
        tir = sin2_t >= 1
        cos_t = np.sqrt(np.maximum(0.0, 1 - sin2_t))
        rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
        rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t)
        F = np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp) if "fresnel_constant" not in FAULT else 0.1)
        refl_w[glass] *= F[glass, None]
        refr = glass & ~tir
        refr_d = normalize(eta[:, None] * d + (eta * cos_i - cos_t)[:, None] * nf)
        refr_w = w * ((1 - F) * eta * eta)[:, None]
        # Whitted's adaptive tree depth (SPEC.md): a branch lighter than MIN_WEIGHT is not traced. (The
        # per-sample budget of 65,536 specular rays is never reached by the canonical scenes; this tracer
        # does not count it.)
        refl = refl_w.max(1) >= MIN_WEIGHT
        refr = refr & (refr_w.max(1) >= MIN_WEIGHT)
        spec_eps = eps[spec]
        comp_r = comp if depth > 0 else np.full(len(comp), 1)
        comp_t = comp if depth > 0 else np.full(len(comp), 2)
        wave = (np.concatenate([(p + nf * spec_eps)[refl], (p - nf * spec_eps)[refr]]),
                np.concatenate([refl_d[refl], refr_d[refr]]),
                np.concatenate([refl_w[refl], refr_w[refr]]),
                np.concatenate([sample[refl], sample[refr]]),
                np.concatenate([comp_r[refl], comp_t[refr]]))
    comps = radiance.reshape(3, H, W, spp, 3).mean(axis=3).astype(np.float32)
    image = radiance.sum(0).reshape(H, W, spp, 3).mean(axis=2).astype(np.float32)
    return image, dict(zip(("direct", "reflection", "refraction"), comps))


def write_exr(path, image, components=None):
    import OpenEXR
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    channels = {"RGB": np.ascontiguousarray(image, dtype=np.float32)}
    for name, c in (components or {}).items():  # layers: direct.R, direct.G, direct.B, ...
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
    ap.add_argument("--no-components", action="store_true", help="write the RGB image only")
    ap.add_argument("--fault", action="append", choices=FAULTS, default=[], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    FAULT.update(args.fault)
    with open(args.scene) as fh:
        data = json.load(fh)
    spp = args.spp or data["render"]["spp"]
    image, components = render(data, spp, args.pattern or data["render"]["pattern"], args.seed)
    write_exr(args.out, image, None if args.no_components else components)
    return 0


if __name__ == "__main__":
    sys.exit(main())
