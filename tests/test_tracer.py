"""The tracer against closed forms, edge cases of intersection, determinism, and its command line."""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import analytic
import scenes
import tracer

ROOT = Path(__file__).resolve().parents[1]


def camera_dirs(scene, spp_offsets=((0.5, 0.5),)):
    """Pixel-centre ray directions from SPEC.md's camera model (written out independently here)."""
    c = scene.camera
    f = np.subtract(c.look_at, c.eye)
    f = f / np.linalg.norm(f)
    r = np.cross(f, c.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    ty = math.tan(math.radians(c.fov_y) / 2)
    tx = ty * c.width / c.height
    ox, oy = spp_offsets[0]
    px = np.arange(c.width) + ox
    py = np.arange(c.height) + oy
    sx = (2 * px / c.width - 1) * tx
    sy = (1 - 2 * py / c.height) * ty
    d = f[None, None] + sx[None, :, None] * r[None, None] + sy[:, None, None] * u[None, None]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_lit_plane_matches_closed_form_pixel_by_pixel():
    light, I, albedo = np.array([0.3, 2.0, -0.2]), 10.0, 0.5
    s = scenes.loads(analytic.lit_plane(light=tuple(light), intensity=I, albedo=albedo))
    img = tracer.render(s, spp=1).image
    eye = np.array(s.camera.eye)
    d = camera_dirs(s)
    t = -eye[1] / d[..., 1]
    p = eye + d * t[..., None]
    to = light - p
    r2 = (to ** 2).sum(-1)
    cos = to[..., 1] / np.sqrt(r2)
    expected = albedo / math.pi * I * cos / r2
    np.testing.assert_allclose(img[..., 0], expected, rtol=1e-6)


def test_directional_light_matches_closed_form():
    img = tracer.render(scenes.loads(analytic.sun_plane())).image
    np.testing.assert_allclose(img, analytic.sun_plane_radiance(), rtol=1e-6)


def test_closed_sphere_is_half_everywhere():
    # pbrt-v4's analytic test: radiance 0.5 inside a diffuse sphere (albedo 0.5) around a light of intensity pi.
    img = tracer.render(scenes.loads(analytic.closed_sphere()), spp=4).image
    np.testing.assert_allclose(img, 0.5, atol=1e-6)


@pytest.mark.parametrize("ior", [1.5, 1.33, 2.4])
def test_fresnel_at_normal_incidence(ior):
    refl = tracer.render(scenes.loads(analytic.fresnel_reflection(ior)), spp=1).image[1, 1, 0]
    trans = tracer.render(scenes.loads(analytic.fresnel_transmission(ior)), spp=1).image[1, 1, 0]
    F = analytic.normal_fresnel(ior)
    assert refl == pytest.approx(F, rel=1e-6)  # 0.04 for IOR 1.5
    assert trans == pytest.approx((1 - F) / ior ** 2, rel=1e-6)  # 0.4267 for IOR 1.5, as Mitsuba


def test_fresnel_04_for_glass():
    assert tracer.render(scenes.loads(analytic.fresnel_reflection(1.5)), spp=1).image[1, 1, 0] == pytest.approx(0.04)


def test_total_internal_reflection_at_the_critical_angle():
    ior = 1.5
    critical = math.degrees(math.asin(1 / ior))  # 41.81 degrees
    for angle in (10.0, 30.0, critical - 0.05):
        v = tracer.render(scenes.loads(analytic.inside_glass(angle, ior))).image[0, 0, 0]
        F = analytic.fresnel(math.cos(math.radians(angle)), ior, 1.0)
        assert v == pytest.approx((1 - F) * ior ** 2, rel=1e-5), angle  # leaving glass: radiance x n^2
    for angle in (critical + 0.05, 60.0, 85.0):
        assert tracer.render(scenes.loads(analytic.inside_glass(angle, ior))).image[0, 0, 0] == 0.0, angle


@pytest.mark.parametrize("theta", [20.0, 45.0, 60.0])
def test_glass_slab_lateral_offset(theta):
    t, n = 0.5, 1.5
    th = math.radians(theta)
    # Where the unrefracted ray would meet the wall, minus the analytic lateral offset along the wall.
    straight_x = math.tan(th) * (t + 1.0)
    shift = analytic.slab_offset(theta, t, n) / math.cos(th)
    hit = tracer.render(scenes.loads(analytic.slab(theta, t, n, straight_x - shift)), spp=1).image[0, 0, 0]
    miss = tracer.render(scenes.loads(analytic.slab(theta, t, n, straight_x)), spp=1).image[0, 0, 0]
    cos_t = math.sqrt(1 - (math.sin(th) / n) ** 2)
    F1 = analytic.fresnel(math.cos(th), 1.0, n)
    F2 = analytic.fresnel(cos_t, n, 1.0)
    assert hit == pytest.approx((1 - F1) * (1 - F2), rel=1e-5)  # the n^2 factors cancel across the slab
    assert miss == 0.0


def test_mirror_shows_the_mirrored_view():
    a = tracer.render(scenes.loads(analytic.mirror_view(True, 0.8)), spp=1).image
    b = tracer.render(scenes.loads(analytic.mirror_view(False)), spp=1).image[:, ::-1]
    close = np.isclose(a, 0.8 * b, rtol=1e-6, atol=1e-7).all(-1)
    assert close.mean() > 0.995  # a sample exactly on a checker edge may fall either way


def scene_text(shapes: str, camera: str, extra: str = "") -> str:
    return textwrap.dedent(f"""
        format = 1
        [camera]
        {camera}
        [render]
        background = [0.25, 0.5, 1.0]
        ambient = [1.0, 1.0, 1.0]
        [materials.white]
        type = "diffuse"
        albedo = [1.0, 1.0, 1.0]
        {extra}
    """) + textwrap.dedent(shapes)


def _floor(y):
    return f"""
        [[shapes]]
        type = "rectangle"
        material = "white"
        center = [0.0, {y}, -5.0]
        normal = [0.0, 1.0, 0.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [10.0, 10.0]
    """


def test_ray_parallel_to_a_rectangle_misses_it():
    cam = "eye = [0.0, 0.0, 0.0]\nlook_at = [0.0, 0.0, -1.0]\nfov_y = 30.0\nwidth = 5\nheight = 5"
    img = tracer.render(scenes.loads(scene_text(_floor(-1.0), cam)), spp=1).image
    assert np.isfinite(img).all()
    np.testing.assert_array_equal(img[2, 2], [0.25, 0.5, 1.0])  # the centre row is parallel: background
    assert (img[4, :, 0] == 1.0).all()  # below the horizon: the floor (ambient x albedo 1)
    # Camera in the plane itself: every ray is parallel or starts on it, and none may hit it.
    img = tracer.render(scenes.loads(scene_text(_floor(0.0), cam)), spp=4).image
    assert (img == np.array([0.25, 0.5, 1.0], np.float32)).all()


def test_tangent_ray_and_camera_inside_a_sphere():
    tangent = scenes.loads(scene_text("""
        [[shapes]]
        type = "sphere"
        material = "white"
        center = [1.0, 0.0, -5.0]
        radius = 1.0
    """, "eye = [0.0, 0.0, 0.0]\nlook_at = [0.0, 0.0, -1.0]\nfov_y = 0.001\nwidth = 1\nheight = 1"))
    v = tracer.render(tangent).image[0, 0]
    assert np.isfinite(v).all() and (np.allclose(v, 1.0) or np.allclose(v, [0.25, 0.5, 1.0]))
    inside = scenes.loads(scene_text("""
        [[shapes]]
        type = "sphere"
        material = "white"
        center = [0.0, 0.0, 0.0]
        radius = 3.0
    """, "eye = [0.5, 0.2, 0.1]\nlook_at = [0.0, 0.0, -1.0]\nfov_y = 120.0\nwidth = 16\nheight = 12"))
    r = tracer.render(inside)
    np.testing.assert_allclose(r.image, 1.0)  # every ray hits the inside: no hole, no self-hit at the origin
    assert (r.aovs["shape_id"] == 0).all()


@pytest.mark.parametrize("scale, shift", [(1.0, 0.0), (1e-4, 0.0), (1e4, 0.0), (1.0, 1e5), (0.1, 1e7)])
def test_rays_through_shared_triangle_edges_and_vertices_never_slip_through(scale, shift):
    # A fan of 8 triangles around the point the centre pixel looks at. Scaled and moved far from the origin
    # too: the BVH's single-precision box test must stay conservative there (its slack grows with |o|).
    n = 8
    verts = [[0.0, 0.0, -3.0]] + [[2 * math.cos(2 * math.pi * k / n), 2 * math.sin(2 * math.pi * k / n), -3.0]
                                   for k in range(n)]
    verts = [[c * scale + shift for c in v] for v in verts]
    faces = [[0, 1 + k, 1 + (k + 1) % n] for k in range(n)]
    eye, at = [shift] * 3, [shift, shift, shift - scale]
    s = scenes.loads(scene_text(f"""
        [[shapes]]
        type = "mesh"
        material = "white"
        vertices = {verts}
        faces = {faces}
    """, f"eye = {eye}\nlook_at = {at}\nfov_y = 30.0\nwidth = 65\nheight = 65"))
    img = tracer.render(s, spp=1).image
    assert (img[32, :, 0] == 1.0)[20:45].all() and (img[:, 32, 0] == 1.0)[20:45].all()
    assert img[32, 32, 0] == 1.0  # the ray through the fan's centre vertex
    disk = np.hypot(*np.meshgrid(np.arange(65) - 32, np.arange(65) - 32)) < 20
    assert (img[disk, 0] == 1.0).all()


def test_degenerate_triangles_are_never_hit():
    s = scenes.loads(scene_text("""
        [[shapes]]
        type = "mesh"
        material = "white"
        vertices = [[-1.0, -1.0, -3.0], [1.0, -1.0, -3.0], [0.0, 1.0, -3.0], [0.0, 0.0, -2.0], [0.0, 0.0, -2.0]]
        faces = [[0, 1, 2], [3, 4, 3], [0, 3, 4]]
    """, "eye = [0.0, 0.0, 0.0]\nlook_at = [0.0, 0.0, -1.0]\nfov_y = 50.0\nwidth = 32\nheight = 32"))
    img = tracer.render(s, spp=1).image
    assert np.isfinite(img).all() and set(np.unique(img[..., 0])) == {0.25, 1.0}


@pytest.mark.parametrize("pattern", ["centers", "jittered"])
def test_image_is_bit_identical_for_any_thread_count(pattern):
    s = scenes.load(ROOT / "scenes/canonical/whitted_1980.toml")
    for spp in (4, 16):  # the general path and the whole-pixel path
        base = tracer.render(s, spp=spp, pattern=pattern, threads=1, seed=3)
        for threads in (2, 3, 8):
            other = tracer.render(s, spp=spp, pattern=pattern, threads=threads, seed=3)
            assert other.image.tobytes() == base.image.tobytes()
            assert other.variance.tobytes() == base.variance.tobytes()
            for k in base.aovs:
                np.testing.assert_array_equal(other.aovs[k], base.aovs[k])


@pytest.mark.parametrize("spp", [4, 9, 16, 64])
def test_packet_layouts_agree_sample_for_sample(spp):
    """The k x k centres of a pixel are exactly the pixel centres of a k times larger image rendered with
    spp 1, which the core packs 4 x 4 pixels to a packet. spp 16 and 64 take the whole-pixel path, spp 4
    packs 2 x 2 pixels, and spp 9 splits pixels across packets: block means must match, AOVs and the
    variance of the mean too."""
    k = int(math.isqrt(spp))
    s = scenes.load(ROOT / "scenes/canonical/whitted_1980.toml")
    s = scenes.with_overrides(s, spp=spp, pattern="centers")
    small = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=64, height=48))
    big = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=64 * k, height=48 * k))
    a = tracer.render(small, spp=spp)
    b = tracer.render(big, spp=1)
    blocks = lambda x: x.reshape(48, k, 64, k, *x.shape[2:]).swapaxes(1, 2).reshape(48, 64, k * k, *x.shape[2:])
    np.testing.assert_allclose(a.image, blocks(b.image).mean(2), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.variance, blocks(b.image.astype(np.float64)).var(2, ddof=1) / spp, rtol=1e-3,
                               atol=1e-9)
    for aov in ("reflection", "refraction", "occluded"):
        np.testing.assert_allclose(a.aovs[aov], blocks(b.aovs[aov]).mean(2), atol=1e-6)
    np.testing.assert_array_equal(a.aovs["shape_id"], blocks(b.aovs["shape_id"])[:, :, 0])
    assert a.stats["camera_rays"] == b.stats["camera_rays"] and a.stats["shadow_rays"] == b.stats["shadow_rays"]


def _same_outputs(a, b) -> bool:
    arrays = lambda r: [r.image, r.variance, *r.aovs.values(), *r.components.values(), *r.component_variance.values()]
    counts = lambda r: {k: v for k, v in r.stats.items() if k.endswith(("_rays", "_samples", "_pixels"))}
    return all(x.tobytes() == y.tobytes() for x, y in zip(arrays(a), arrays(b), strict=True)) and counts(a) == counts(b)


def _with_camera(s, **cam):
    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, **cam))


KNOT = ROOT / "scenes/canonical/mesh_knot.toml"
# Cameras that stress the frustum lists: the centre column and row of tiles straddle a sign change of the
# directions, a camera inside the knot's box, a far narrow one, a wide one, one looking straight down.
KNOT_CAMERAS = {
    "default": {}, "odd_size": dict(width=37, height=29), "axis_aligned": dict(eye=(0.0, 0.9, 4.2), look_at=(0.0, 0.9, 0.0)),
    "inside_the_box": dict(eye=(0.0, 0.9, 0.0), look_at=(1.0, 0.8, 0.3)),
    "far_and_narrow": dict(eye=(0.3, 1.0, 400.0), look_at=(0.0, 0.9, 0.0), fov_y=0.6),
    "wide": dict(eye=(0.0, 1.2, 1.6), fov_y=160.0), "straight_down": dict(eye=(0.0, 5.0, 0.0), look_at=(0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0)),
}


@pytest.mark.parametrize("camera", KNOT_CAMERAS, ids=list(KNOT_CAMERAS))
def test_frustum_lists_give_the_tree_walks_image_bit_for_bit(camera):
    """Camera packets of whole pixels walk their cell's list of frustum leaves instead of the tree
    (pixels.h): every output must be the tree walk's, bit for bit, here and on every scene below."""
    s = _with_camera(scenes.load(KNOT), **{"width": 64, "height": 48, **KNOT_CAMERAS[camera]})
    for spp, pattern in ((16, "jittered"), (32, "jittered"), (16, "centers")):
        listed = tracer.render(s, spp=spp, pattern=pattern, seed=5)
        walked = tracer.render(s, spp=spp, pattern=pattern, seed=5, _frustum_lists=False)
        assert _same_outputs(listed, walked), (camera, spp, pattern)


@pytest.mark.parametrize("path", sorted((ROOT / "scenes/canonical").glob("*.toml")) + sorted(
    (ROOT / "scenes/stress").glob("*.toml")), ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_frustum_lists_agree_on_every_scene(path):
    s = scenes.load(path)
    s = _with_camera(s, width=48, height=int(48 * s.camera.height / s.camera.width) or 1)
    listed = tracer.render(s, spp=16, pattern="jittered", seed=1)
    assert _same_outputs(listed, tracer.render(s, spp=16, pattern="jittered", seed=1, _frustum_lists=False))


def test_a_frustum_list_missing_a_leaf_is_seen():
    """The comparison above can fail: lists that each lose their last leaf change the knot's image."""
    s = _with_camera(scenes.load(KNOT), width=64, height=48)
    broken = tracer.render(s, spp=16, seed=5, faults=tracer.FAULTS["frustum_drop_leaf"])
    walked = tracer.render(s, spp=16, seed=5, faults=tracer.FAULTS["frustum_drop_leaf"], _frustum_lists=False)
    assert not _same_outputs(broken, walked)
    assert _same_outputs(walked, tracer.render(s, spp=16, seed=5))  # the tree walk has no lists to break


# Each way the film works: one pixel a packet (1), whole pixels a packet (2, 4), pixels across packets (5),
# whole packets a pixel (16, 32).
@pytest.mark.parametrize("spp", [1, 2, 4, 5, 16, 32])
def test_outputs_not_asked_for_leave_the_others_bit_for_bit(spp):
    """tracer.render(outputs=...) skips the sums and writes of what is not asked for; what is made is the
    full render's own, bit for bit (a scene with every kind of material, so every component is used)."""
    s = _with_camera(scenes.load(ROOT / "scenes/canonical/whitted_1980.toml"), width=40, height=30)
    full = tracer.render(s, spp=spp, pattern="jittered", seed=3)
    for asked in [("image",), ("variance",), ("aovs",), ("components",), ("components", "variance"), ()]:
        r = tracer.render(s, spp=spp, pattern="jittered", seed=3, outputs=asked)
        assert r.image.tobytes() == full.image.tobytes(), asked
        assert (r.variance is None) == ("variance" not in asked), asked
        if r.variance is not None:
            assert r.variance.tobytes() == full.variance.tobytes(), asked
        assert set(r.aovs) == (set(full.aovs) if "aovs" in asked else set()), asked
        for k, v in r.aovs.items():
            assert v.tobytes() == full.aovs[k].tobytes(), (asked, k)
        assert set(r.components) == (set(tracer.COMPONENTS) if "components" in asked else set()), asked
        for k, v in r.components.items():
            assert v.tobytes() == full.components[k].tobytes(), (asked, k)
        assert set(r.component_variance) == (set(tracer.COMPONENTS) if {"components", "variance"} <= set(asked)
                                             else set()), asked
        for k, v in r.component_variance.items():
            assert v.tobytes() == full.component_variance[k].tobytes(), (asked, k)
    assert np.any(full.components["refraction"]) and np.any(full.components["reflection"])


@pytest.mark.parametrize("bad", ["image", ("image", "normals"), 3, [1]])
def test_outputs_must_be_known_names(bad):
    s = _with_camera(scenes.load(ROOT / "scenes/canonical/hard_shadow.toml"), width=8, height=6)
    with pytest.raises(ValueError, match="outputs"):
        tracer.render(s, outputs=bad)


def test_seeds_change_jittered_images_only():
    s = scenes.load(ROOT / "scenes/canonical/glass_sphere.toml")
    a, b = (tracer.render(s, spp=4, pattern="jittered", seed=k).image for k in (1, 2))
    assert not np.array_equal(a, b)
    c, d = (tracer.render(s, spp=4, pattern="centers", seed=k).image for k in (1, 2))
    assert np.array_equal(c, d)


def test_depth_limit_returns_black_and_aovs_and_stats():
    s = scenes.load(ROOT / "scenes/canonical/facing_mirrors.toml")
    deep = tracer.render(s)
    shallow = tracer.render(scenes.with_overrides(s, max_depth=0))
    mirror = deep.aovs["material"] == 2
    inner = mirror.copy()  # pixels whose neighbours are mirror too: all their samples hit the mirror
    inner[1:-1, 1:-1] &= mirror[:-2, 1:-1] & mirror[2:, 1:-1] & mirror[1:-1, :-2] & mirror[1:-1, 2:]
    inner[0], inner[-1], inner[:, 0], inner[:, -1] = False, False, False, False
    assert inner.sum() > 1000 and (shallow.image[inner] == 0).all()
    assert deep.stats["reflection_rays"] > 0 and deep.stats["camera_rays"] == 256 * 192 * 4
    assert deep.aovs["reflection"][inner].min() == 1.0
    assert set(np.unique(deep.aovs["shape_id"])) <= set(range(-1, len(s.shapes)))
    hs = tracer.render(scenes.load(ROOT / "scenes/canonical/hard_shadow.toml"))
    assert (hs.aovs["occluded"] > 0).mean() > 0.01


def test_variance_is_the_variance_of_the_pixel_mean():
    import dataclasses
    s = scenes.load(ROOT / "scenes/canonical/glass_sphere.toml")  # at half size: a quarter of the time
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=s.camera.width // 2, height=s.camera.height // 2))
    means = np.stack([tracer.render(s, spp=16, pattern="jittered", seed=k).image for k in range(40)])
    r = tracer.render(s, spp=16, pattern="jittered", seed=99)
    noisy = r.variance.max(-1) > 1e-5
    ratio = np.median(means.var(0, ddof=1)[noisy] / r.variance[noisy])
    assert 0.1 < ratio < 1.5  # stratification makes the iid estimate conservative, never far too small


def test_bad_arguments_are_refused():
    s = scenes.loads(analytic.closed_sphere())
    with pytest.raises(ValueError, match="threads"):
        tracer.render(s, threads=0)
    with pytest.raises(scenes.SceneError, match="perfect square"):
        tracer.render(s, spp=7)
    with pytest.raises(TypeError, match="scenes.Scene"):
        tracer.render("scene.toml")
    with pytest.raises(ValueError, match="_frustum_lists"):
        tracer.render(s, _frustum_lists="no")
    for bad in (-1, 1025, "2", 2.0, True):
        with pytest.raises(ValueError, match="_build_threads"):
            tracer.prepare(s, _build_threads=bad)


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tracer", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_cli_renders_exr_and_png(tmp_path):
    from scenes.images import read_exr
    exr, png = tmp_path / "o.exr", tmp_path / "o.png"
    r = run_cli("render", ROOT / "scenes/canonical/hard_shadow.toml", "-o", exr, "--png", png, "--spp", 1)
    assert r.returncode == 0, r.stderr
    img = read_exr(exr)
    direct = tracer.render(scenes.load(ROOT / "scenes/canonical/hard_shadow.toml"), spp=1).image
    np.testing.assert_array_equal(img, direct)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = run_cli("render", ROOT / "scenes/canonical/hard_shadow.toml", "-o", exr)
    assert again.returncode == 2 and "--force" in again.stderr  # nothing overwritten unasked


@pytest.mark.slow
def test_cli_bad_scene_gets_the_loaders_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(analytic.closed_sphere().replace("radius = 1.0", "radius = -1.0"))
    r = run_cli("render", bad, "-o", tmp_path / "o.exr")
    assert r.returncode == 2
    assert "shapes[0].radius" in r.stderr and str(bad) in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o.exr").exists()
    r = run_cli("render", tmp_path / "missing.toml", "-o", tmp_path / "o.exr")
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr


def test_the_core_uses_the_widest_vectors_of_the_chip_it_was_built_on():
    # A native build (the default) on a chip with AVX2 and FMA but not AVX-512 once fell back to plain
    # arrays, several times slower (simd.h); the build must pick the chip's own vectors.
    from tracer import _core
    if not _core.NATIVE:
        pytest.skip("built with TRACER_NATIVE=OFF: for other machines, the plain arrays by design")
    flags = set()
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            break
    want = ("avx512" if {"avx512f", "avx512dq"} <= flags else "avx2" if {"avx2", "fma"} <= flags
            else "plain arrays")
    assert _core.SIMD == want, (_core.SIMD, want)


def test_core_releases_the_gil():
    import threading
    import time
    s = scenes.load(ROOT / "scenes/canonical/mesh_knot.toml")
    ticks = []
    stop = threading.Event()

    def ticker():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=ticker)
    th.start()
    t0 = time.perf_counter()
    core = tracer.prepare(s)
    r = core.render(1, 64, True, np.zeros((2, 3)), 0, 1, *(np.zeros((192, 256, 3), np.float32) for _ in range(2)),
                    *(np.zeros((192, 256), np.int32) for _ in range(2)),
                    *(np.zeros((192, 256), np.float32) for _ in range(3)),
                    *(np.zeros((3, 192, 256, 3), np.float32) for _ in range(2)), tracer.render.__globals__["_core"].Control())
    t1 = time.perf_counter()
    stop.set()
    th.join()
    during = [t for t in ticks if t0 < t < t1]
    assert r["seconds"] > 0.05 and len(during) > 10  # Python ran while the core rendered


@pytest.mark.slow
def test_cli_ctrl_c_stops_cleanly_and_writes_nothing(tmp_path):
    import signal
    import time
    out = tmp_path / "long.exr"
    # SIGINT as a terminal gives it: a parent started in the background (a CI runner's `cmd &`) passes it on
    # ignored, and Python then never raises KeyboardInterrupt (seen: the render ran to its end, exit 0).
    proc = subprocess.Popen([sys.executable, "-m", "tracer", "render", str(ROOT / "scenes/canonical/mesh_knot.toml"),
                             "-o", str(out), "--spp", "4096", "--threads", "1"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert "rendering" in proc.stderr.readline()  # the render has started (it takes 5-8 s)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    t0 = time.perf_counter()
    stdout, stderr = proc.communicate(timeout=60)
    assert time.perf_counter() - t0 < 10, "the core did not stop at once"
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists()


def _knot(n, width=96, height=72):
    from reports.bench import primary_scene
    s = primary_scene(n)
    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=width, height=height))


@pytest.mark.parametrize("n", [4000, 28800])
def test_intersect_primary_hits_the_pixels_the_render_hits(n):
    # The bench's traversal-alone measure (core.intersect_primary) must trace the render's own camera rays:
    # one centred ray per pixel, closest hits. It hits exactly the pixels whose first hit is a shape.
    s = _knot(n)
    core = tracer.prepare(s)
    r = tracer.render(s, threads=2, core=core)
    seen = int((r.aovs["shape_id"] >= 0).sum())
    assert 0 < seen < s.camera.width * s.camera.height
    for threads in (1, 2, 3):
        assert core.intersect_primary(threads)["hits"] == seen
    with pytest.raises(ValueError):
        core.intersect_primary(0)


def test_bvh_is_at_least_as_good_as_the_previous_builders():
    # The SAH cost of the tree (inner nodes 1, primitives 1) on the bench's knot: the binned builder of
    # 6667d09 made 54.085 at 28.8k triangles; the float-record builder with 32 bins above 128 records
    # makes 53.884 (bvh.cpp). A builder that makes a worse tree fails here before any timing shows it.
    core = tracer.prepare(_knot(28800))
    assert 40 < core.sah_cost <= 54.085
    # Deterministic: the same tree every build, node for node.
    again = tracer.prepare(_knot(28800))
    assert (again.bvh_digest, again.sah_cost, again.bvh_nodes) == (core.bvh_digest, core.sah_cost, core.bvh_nodes)


@pytest.mark.parametrize("n", [28800, 100_000])
def test_bvh_build_is_the_same_tree_on_any_number_of_threads(n):
    # The build's subtrees are tasks that whichever thread is free takes (bvh.cpp), so which thread builds
    # what changes from build to build; their nodes are put together in the serial build's depth-first
    # order. One thread builds the whole tree as one task, never put together: the reference. Two, three
    # and eight threads (more than this machine's cores, so the schedule is the operating system's) must
    # give it node for node, the prims in the same order.
    s = _knot(n)
    serial = tracer.prepare(s, _build_threads=1)
    for k in (2, 3, 8, 0, 0):
        core = tracer.prepare(s, _build_threads=k)
        assert (core.bvh_digest, core.bvh_nodes) == (serial.bvh_digest, serial.bvh_nodes), k
    assert serial.bvh_digest != tracer.prepare(_knot(4000)).bvh_digest  # the digest does tell trees apart


def test_bvh_build_fits_a_small_thread_stack():
    # Triangles at exponentially spaced positions: every binned split peels off the outermost one or two, so
    # the build goes down to kMedianDepth (48) and splits at medians below. Built from a Python thread with
    # a 128 KiB stack (musl's default for threads): each level of the recursion must stay small (bvh.cpp
    # keeps the bins out of the recursion's frames; with them inside, 8.3 KB a level, this test crashed).
    # Run in a child: an overflow kills the process.
    n = 1000
    code = textwrap.dedent(f"""
        import dataclasses, threading
        import numpy as np, tracer
        from reports.bench import primary_scene
        from scenes.model import Mesh
        x = 1.02 ** np.arange({n}) * 1e-3
        v = np.stack([np.stack([x, 0 * x, 0 * x], 1), np.stack([x, 0 * x + 1e-4, 0 * x], 1),
                      np.stack([x, 0 * x, 0 * x + 1e-4], 1)], 1).reshape(-1, 3)
        f = np.arange(3 * {n}, dtype=np.int32).reshape(-1, 3)
        s = primary_scene(4000)
        s = dataclasses.replace(s, shapes=(Mesh(material=s.shapes[0].material, vertices=v, faces=f, source="x"),))
        out = {{}}
        threading.stack_size({128 * 1024})
        t = threading.Thread(target=lambda: out.update(nodes=tracer.prepare(s).bvh_nodes))
        t.start(); t.join()
        print(out["nodes"])
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-500:])
    assert int(r.stdout) >= 2 * n // 4  # a whole tree was built


def test_the_core_checks_the_face_indices_it_is_handed():
    """Meshes reach the core indexed (tracer.render.flatten): an index past the vertices is refused there,
    whatever the caller, before any triangle is read."""
    from tracer import _core
    from tracer.render import flatten
    f = flatten(scenes.load(KNOT))
    assert f["faces"].dtype == np.int32 and f["vertices"].shape[1] == 3 and len(f["tri_shape"]) == len(f["faces"])
    for bad in (len(f["vertices"]), -1):
        faces = f["faces"].copy()
        faces[7, 2] = bad
        with pytest.raises(ValueError, match="face index out of range"):
            _core.Scene(**{**f, "faces": faces})
    assert _core.Scene(**f).primitives == len(f["faces"]) + len(f["rects"]) + len(f["spheres"])


def test_several_meshes_reach_the_core_with_their_own_vertices():
    """Each mesh's faces are offset into the scene's one vertex array (flatten): two meshes render as the
    one mesh holding both their triangles, bit for bit, with each triangle's own shape id."""
    tri = lambda x0: ([[x0, -1.0, -4.0], [x0 + 1.5, -1.0, -4.0], [x0, 1.0, -4.5], [x0 + 1.5, 1.0, -5.0]],  # noqa: E731
                      [[0, 1, 2], [1, 3, 2]])
    (va, fa), (vb, fb) = tri(-1.6), tri(0.2)
    mesh = lambda v, f: f'[[shapes]]\ntype = "mesh"\nmaterial = "white"\nvertices = {v}\nfaces = {f}\n'  # noqa: E731
    cam = 'eye = [0.0, 0.0, 0.0]\nlook_at = [0.0, 0.0, -1.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 60.0\nwidth = 24\nheight = 16'
    light = '[[lights]]\ntype = "point"\nposition = [0.0, 2.0, 0.0]\nintensity = [5.0, 5.0, 5.0]\n'
    two = scenes.loads(scene_text(mesh(va, fa) + mesh(vb, fb) + light, cam))
    one = scenes.loads(scene_text(mesh(va + vb, fa + [[a + 4 for a in f] for f in fb]) + light, cam))
    r2, r1 = tracer.render(two, spp=4), tracer.render(one, spp=4)
    assert r2.image.tobytes() == r1.image.tobytes() and np.count_nonzero(r2.image.sum(-1) != 0.25 + 0.5 + 1.0) > 50
    assert set(np.unique(r2.aovs["shape_id"])) == {-1, 0, 1} and set(np.unique(r1.aovs["shape_id"])) == {-1, 0}
