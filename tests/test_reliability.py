"""Hostile input, as a hostile user would give it: every case ends in one clear error (the file and the
field named, a non-zero exit, no traceback), no valid scene runs unbounded, no interruption loses a
reference, and no overflow passes silently."""
from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import scenes
import tracer
from reference import store

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

BASE = """format = 1
[camera]
eye = [0, 1, 4]
look_at = [0, 1, 0]
fov_y = 40
width = {w}
height = {h}
[render]
max_depth = {depth}
spp = {spp}
[[lights]]
type = "point"
position = [1, 3, 2]
intensity = [10, 10, 10]
[materials.white]
type = "diffuse"
albedo = [0.7, 0.7, 0.7]
"""


def scene_text(shapes: str, w=8, h=8, depth=5, spp=1, extra="") -> str:
    return BASE.format(w=w, h=h, depth=depth, spp=spp) + extra + shapes


SPHERE = '[[shapes]]\ntype = "sphere"\nmaterial = "white"\ncenter = [0, 1, 0]\nradius = {r}\n'


def refused(text_or_path, *needles):
    """The loader refuses with one SceneError whose message holds every needle (no other exception)."""
    with pytest.raises(scenes.SceneError) as info:
        if isinstance(text_or_path, Path):
            scenes.load(text_or_path)
        else:
            scenes.loads(text_or_path)
    msg = str(info.value)
    for n in needles:
        assert n in msg, msg
    return msg


# ---- the loader --------------------------------------------------------------------------------------------

def test_integers_beyond_float_range_are_refused():
    refused(scene_text(SPHERE.format(r="1" + "0" * 400)), "shapes[0].radius", "401 digits")
    inline = ('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nvertices = [[0,0,0],[1,0,0],[0,1,0]]\n'
              f"faces = [[0, 1, {2 ** 64}]]\n")
    refused(scene_text(inline), "shapes[0].faces", "2^31")
    refused(scene_text(SPHERE.format(r=1) + 'intensity_typo = 1'), "unknown key")


@pytest.mark.parametrize("body,needle", [
    (b"ply\nformat ascii 1.0\nelement vertex 1" + b"0" * 30 + b"\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n", "claims a 31-digit number of entries"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
     b"property float z\nelement face -1\nproperty list uchar int vertex_indices\nend_header\n", "claims -1"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
     b"property float z\nelement face 6000000\nproperty list uchar int vertex_indices\nend_header\n"
     + b"\0" * 36, "claims 6000000 entries"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty list uchar float x\nproperty float y\n"
     b"property float z\nend_header\n", "vertex element has a list property"),
])
def test_bad_ply_headers_are_refused_before_reading(tmp_path, body, needle):
    (tmp_path / "m.ply").write_bytes(body)
    (tmp_path / "s.toml").write_text(scene_text('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "m.ply"\n'))
    t0 = time.perf_counter()
    refused(tmp_path / "s.toml", "shapes[0].file", needle)
    assert time.perf_counter() - t0 < 5


def test_an_obj_index_beyond_any_integer_is_refused(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n")
    (tmp_path / "s.toml").write_text(scene_text('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "m.obj"\n'))
    refused(tmp_path / "s.toml", "shapes[0].file", "out of range")


def test_an_ascii_ply_face_with_a_scalar_first_loads_like_binary(tmp_path):
    ply = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
           b"element face 1\nproperty uchar flags\nproperty list uchar int vertex_indices\nend_header\n"
           b"0 0 0\n1 0 0\n0 1 0\n7 3 0 1 2\n")
    (tmp_path / "m.ply").write_bytes(ply)
    (tmp_path / "s.toml").write_text(scene_text('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "m.ply"\n'))
    s = scenes.load(tmp_path / "s.toml")
    assert s.shapes[0].faces.tolist() == [[0, 1, 2]]


def test_file_names_with_nul_or_too_long_are_refused(tmp_path):
    refused(scene_text('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "nul\\u0000.ply"\n'.replace(
        "nul", "nul")), "shapes[0].file")
    (tmp_path / "s.toml").write_text(scene_text('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "nul\\u0000.ply"\n'))
    refused(tmp_path / "s.toml", "shapes[0].file", "NUL")
    (tmp_path / "t.toml").write_text(scene_text(f'[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "{"a" * 300}.ply"\n'))
    refused(tmp_path / "t.toml", "shapes[0].file")
    refused(tmp_path / ("b" * 300 + ".toml"), "b" * 20)


def test_deep_nesting_is_refused():
    refused("format = 1\nx = " + "[" * 600 + "]" * 600 + "\n", "nested too deeply")
    refused("format = 1\nx = " + "{a = " * 600 + "1" + "}" * 600 + "\n", "nested too deeply")


def test_inline_meshes_are_bounded():
    faces = ",".join("[0,1,2]" for _ in range(100_001))
    inline = f'[[shapes]]\ntype = "mesh"\nmaterial = "white"\nvertices = [[0,0,0],[1,0,0],[0,1,0]]\nfaces = [{faces}]\n'
    refused(scene_text(inline), "shapes[0].faces", "limit of 100000")


@pytest.mark.slow
def test_a_fifo_a_device_and_a_folder_are_refused_at_once(tmp_path):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero")):
        r = subprocess.run([PY, "-m", "scenes", "check", str(path)], cwd=ROOT, capture_output=True, text=True,
                           timeout=30)
        assert r.returncode == 1 and "not a regular file" in r.stdout and "Traceback" not in r.stderr, r.stdout
    r = subprocess.run([PY, "-m", "tracer", "render", str(fifo), "-o", str(tmp_path / "x.exr")], cwd=ROOT,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "FIFO" in r.stderr
    (tmp_path / "m.ply").mkdir()
    (tmp_path / "s.toml").write_text(scene_text('[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "m.ply"\n'))
    refused(tmp_path / "s.toml", "shapes[0].file", "is a folder")


# ---- the tracer's API and command line ----------------------------------------------------------------------

def test_render_refuses_a_zero_spp_and_an_empty_pattern():
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    with pytest.raises(scenes.SceneError, match="render.spp"):
        tracer.render(s, spp=0)
    with pytest.raises(scenes.SceneError, match="render.pattern"):
        tracer.render(s, pattern="")


def cli(*args, timeout=120):
    return subprocess.run([PY, "-m", "tracer", "render", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.slow
def test_cli_refuses_bad_seeds_and_output_names(tmp_path):
    scene = ROOT / "scenes/canonical/hard_shadow.toml"
    for args, needle in (((scene, "-o", tmp_path / "a.exr", "--seed", 2 ** 63), "--seed"),
                         ((scene, "-o", ""), "empty file name"),
                         ((scene, "-o", tmp_path / "x.exr", "--png", tmp_path / "x.exr"), "the same file as -o")):
        r = cli(*args)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not list(tmp_path.iterdir())


def test_a_failed_second_output_leaves_no_first_one(tmp_path):
    scene = ROOT / "scenes/canonical/hard_shadow.toml"
    (tmp_path / "ro").mkdir()
    r = cli(scene, "-o", tmp_path / "a.exr", "--png", "/proc/self/p.png")
    assert r.returncode == 2 and r.stderr.startswith("/proc/self/p.png") and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "a.exr").exists() and not list(tmp_path.glob("*.exr"))


@pytest.mark.slow
def test_ctrl_c_stops_the_render_at_once(tmp_path):
    scene = ROOT / "scenes/canonical/mesh_knot.toml"
    p = subprocess.Popen([PY, "-m", "tracer", "render", str(scene), "-o", str(tmp_path / "k.exr"), "--spp", "40000",
                          "--pattern", "jittered"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as a terminal would
    assert "rendering" in p.stderr.readline()  # the render has begun: about a minute of work
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    t0 = time.perf_counter()
    out, err = p.communicate(timeout=30)
    assert time.perf_counter() - t0 < 5, "the render went on after Ctrl-C"
    assert p.returncode == 130 and "interrupted: nothing written" in err, err[-2000:]
    assert "leaked" not in err and "Traceback" not in err
    assert not (tmp_path / "k.exr").exists()


# ---- values that overflow ---------------------------------------------------------------------------------

def test_radiance_beyond_float32_is_refused_not_passed_as_inf(tmp_path):
    hot = scene_text(SPHERE.format(r=1e-6).replace("center = [0, 1, 0]", "center = [0, 1, 0]"),
                     extra="").replace("intensity = [10, 10, 10]", "intensity = [1e30, 1e30, 1e30]").replace(
        "position = [1, 3, 2]", "position = [0, 1, 2e-6]").replace('eye = [0, 1, 4]', 'eye = [0, 1, 1e-5]').replace(
        "fov_y = 40", "fov_y = 20")
    s = scenes.loads(hot)
    with pytest.raises(tracer.RenderError, match="overflow float32"):
        tracer.render(s)
    bright = scene_text(SPHERE.format(r=0.5), spp=4).replace("spp = 4", 'spp = 4\npattern = "jittered"\n'
                                                            "background = [1e30, 1e30, 1e30]")
    with pytest.raises(tracer.RenderError, match="overflow float32"):  # the variance overflows
        tracer.render(scenes.loads(bright))
    (tmp_path / "hot.toml").write_text(hot)
    r = cli(tmp_path / "hot.toml", "-o", tmp_path / "hot.exr")
    assert r.returncode == 2 and "overflow float32" in r.stderr and not (tmp_path / "hot.exr").exists()


def test_the_gate_refuses_a_non_finite_variance():
    from reference import gate
    from reference.metrics import MetricInputError
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    r = tracer.render(s, spp=16, pattern="jittered")
    var = r.variance.copy()
    var[3, 3] = np.inf
    with pytest.raises(MetricInputError, match="variance"):
        gate.evaluate(s, gate.Candidate(r.image, 16, "jittered", var), store.load(s), mode="statistical",
                      perceptual=False)


def test_a_checker_of_tiny_squares_renders_without_integer_overflow():
    text = scene_text('[[shapes]]\ntype = "rectangle"\nmaterial = "c"\ncenter = [0, 0, 0]\nnormal = [0, 1, 0]\n'
                      'u_axis = [1, 0, 0]\nsize = [1e9, 1e9]\n',
                      extra='[materials.c]\ntype = "checker"\nalbedo0 = [0.8, 0.8, 0.8]\nalbedo1 = [0.1, 0.1, 0.1]\n'
                            'square = 1e-300\n').replace('albedo = [0.7, 0.7, 0.7]\n', 'albedo = [0.7, 0.7, 0.7]\n')
    r = tracer.render(scenes.loads(text))
    assert np.isfinite(r.image).all()


# ---- the work a valid scene can ask for -------------------------------------------------------------------

GLASS_IN_MIRROR = """format = 1
[camera]
eye = [0, 0, 0.5]
look_at = [0, 0, -1]
fov_y = 30
width = {w}
height = {h}
[render]
max_depth = {depth}
spp = {spp}
[[lights]]
type = "point"
position = [0, 0.5, 0]
intensity = [1, 1, 1]
[materials.mirror]
type = "mirror"
[materials.glass]
type = "glass"
[[shapes]]
type = "sphere"
material = "mirror"
center = [0, 0, 0]
radius = 2
[[shapes]]
type = "sphere"
material = "glass"
center = [-0.3, 0, -0.6]
radius = 0.25
[[shapes]]
type = "sphere"
material = "glass"
center = [0.3, 0, -0.6]
radius = 0.25
"""


def test_glass_in_a_mirror_sphere_at_depth_64_is_bounded_in_both_renderers():
    from reference.render import render_whitted
    s = scenes.loads(GLASS_IN_MIRROR.format(w=4, h=4, depth=64, spp=1))
    t0 = time.perf_counter()
    r = tracer.render(s)
    st = r.stats
    specular = st["reflection_rays"] + st["refraction_rays"]
    assert specular <= 16 * tracer._core.MAX_SPECULAR_RAYS and time.perf_counter() - t0 < 30
    t0 = time.perf_counter()
    m = render_whitted(s)
    assert time.perf_counter() - t0 < 120
    assert np.isfinite(m.image).all()
    bad = (np.abs(m.image.astype(np.float64) - r.image) > 1e-4 + 1e-3 * np.abs(m.image)).any(-1)
    assert bad.mean() <= 0.25, f"{bad.sum()} of 16 pixels differ"  # the same bounded tree on both sides


# The same mirror sphere with the camera inside one of its glass spheres, of index 5: leaving the glass
# multiplies a branch's weight by (1 - F) x 25 and entering it divides by 25, so both branches of every
# interface stay above MIN_WEIGHT and every sample's tree grows until the per-sample budget stops it.
BUDGET_SCENE = (GLASS_IN_MIRROR.format(w=2, h=2, depth=64, spp=1).replace("eye = [0, 0, 0.5]", "eye = [0.3, 0, -0.6]")
                .replace('type = "glass"\n', 'type = "glass"\nior_inside = 5.0\n'))


def test_a_tree_that_reaches_the_ray_budget_stops_there_in_the_render_and_its_ray_tree():
    s = scenes.loads(BUDGET_SCENE)
    budget = tracer._core.MAX_SPECULAR_RAYS
    for threads in (1, 2):
        st = tracer.render(s, threads=threads).stats
        assert st["truncated_samples"] == 4  # each sample counted once
        assert st["reflection_rays"] + st["refraction_rays"] == 4 * budget  # and none past its budget
    nodes = tracer.ray_tree(s, 1, 0)["nodes"]
    assert len(nodes) == 1 + budget  # the camera ray and the budget's specular rays (no diffuse: no shadows)
    assert any("budget" in (n["no_reflect"], n["no_refract"]) for n in nodes)


def test_a_scene_that_could_trace_too_many_rays_is_refused_with_an_estimate():
    msg = refused(GLASS_IN_MIRROR.format(w=1024, h=1024, depth=64, spp=16), "render.max_depth",
                  "may trace up to", "1e+11")
    assert "lower max_depth" in msg


# ---- references: interruptions and damage ----------------------------------------------------------------

def copy_store(tmp_path, *names):
    dst = tmp_path / "store"
    for n in names:
        shutil.copytree(ROOT / "reference/images" / n, dst / n)
    return dst


@pytest.mark.slow
def test_kill_9_during_an_update_leaves_a_whole_reference(tmp_path):
    dst = copy_store(tmp_path, "stress/scale_1")
    env = {**os.environ, "WHITTED_REFERENCE_STORE": str(dst)}
    scene = ROOT / "scenes/stress/scale_1.toml"
    rng = random.Random(20261216)
    for _ in range(8):
        p = subprocess.Popen([PY, "-m", "reference", "update", "--force", str(scene)], cwd=ROOT, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.5, 6.0))
        p.kill()
        p.wait()
        r = subprocess.run([PY, "-m", "reference", "status", str(scene)], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0 and "fresh" in r.stdout, r.stdout + r.stderr
    r = subprocess.run([PY, "-m", "reference", "update", "--force", str(scene)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    meta = json.loads((dst / "stress/scale_1/meta.json").read_text())
    named = {v["file"] for v in meta["images"].values()} | {"meta.json"}
    assert {f.name for f in (dst / "stress/scale_1").iterdir()} == named  # nothing left over


@pytest.mark.slow
def test_damaged_references_fail_alone_and_the_report_is_still_written(tmp_path):
    dst = copy_store(tmp_path, "canonical/hard_shadow", "canonical/two_lights", "canonical/directional_sun")
    # a truncated exact image whose record matches it
    d = dst / "canonical/hard_shadow"
    meta = json.loads((d / "meta.json").read_text())
    f = d / meta["images"]["exact"]["file"]
    f.write_bytes(f.read_bytes()[:2000])
    meta["images"]["exact"]["sha256"] = store._sha(f)
    (d / "meta.json").write_text(json.dumps(meta))
    # a converged image without its per-sample variance
    d = dst / "canonical/two_lights"
    meta = json.loads((d / "meta.json").read_text())
    from scenes.images import read_exr, write_exr
    f = d / meta["images"]["converged"]["file"]
    write_exr(f, read_exr(f))
    meta["images"]["converged"]["sha256"] = store._sha(f)
    (d / "meta.json").write_text(json.dumps(meta))
    env = {**os.environ, "WHITTED_REFERENCE_STORE": str(dst)}
    out = tmp_path / "report"
    r = subprocess.run([PY, "-m", "reports", "--out", str(out), "--path-spp", "0", "--no-sweeps",
                        *(str(ROOT / f"scenes/canonical/{n}.toml") for n in ("hard_shadow", "two_lights",
                                                                             "directional_sun"))],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    by = {s["name"]: s for s in results["scenes"]}
    for name in ("hard_shadow", "two_lights"):
        assert not by[name]["passed"]
        assert any("python -m reference update --force" in e for e in by[name]["errors"]), by[name]["errors"]
    assert by["directional_sun"]["passed"] and (out / "index.html").exists()


def test_a_meta_json_that_is_not_a_table_is_reported_not_raised(tmp_path):
    dst = copy_store(tmp_path, "canonical/hard_shadow")
    (dst / "canonical/hard_shadow/meta.json").write_text("[]")
    env = {**os.environ, "WHITTED_REFERENCE_STORE": str(dst)}
    r = subprocess.run([PY, "-m", "reference", "status", "scenes/canonical/hard_shadow.toml"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "meta.json is damaged" in r.stdout and "Traceback" not in r.stderr


# ---- the report -------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_scene_names_with_url_characters_link_correctly(tmp_path):
    src = tmp_path / "a#b?c%d.toml"
    src.write_text((ROOT / "scenes/canonical/hard_shadow.toml").read_text())
    env = {**os.environ, "WHITTED_REFERENCE_STORE": str(tmp_path / "store")}
    out = tmp_path / "report"
    r = subprocess.run([PY, "-m", "reports", "--out", str(out), "--path-spp", "0", "--no-sweeps", str(src)],
                       cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    from urllib.parse import unquote
    import re
    index = (out / "index.html").read_text()
    links = re.findall(r'(?:href|src)="([^"]+)"', index)
    assert "scenes/a%23b%3Fc%25d.html" in links
    for link in links:
        assert (out / unquote(link)).exists(), link
    page = (out / "scenes" / "a#b?c%d.html").read_text()
    for link in re.findall(r'src="([^"]+)"', page):
        assert (out / "scenes" / unquote(link)).resolve().exists(), link


# ---- fuzz: random valid scenes at the extremes ---------------------------------------------------------------

def random_scene(rng: np.random.Generator) -> str:
    """A scene at the format's extremes: scales from 1e-6 to 1e6, depths to 64, radiances to 1e30, glass in
    mirrors, tiny and huge shapes."""
    scale = 10.0 ** rng.choice([-6, -3, 0, 3, 6])
    off = rng.choice([0.0, 1e3 * scale, 1e5 * scale]) if scale <= 1e3 else 0.0
    v = lambda a: "[" + ", ".join(f"{x:.17g}" for x in a) + "]"  # noqa: E731
    eye = rng.normal(size=3) * 3 * scale + off
    eye[2] = abs(eye[2]) + 3 * scale
    look = np.array([off, off, off]) + rng.normal(size=3) * 0.1 * scale
    k = int(rng.integers(1, 3))
    pattern = rng.choice(["centers", "jittered"])
    out = [f"format = 1\n[camera]\neye = {v(eye)}\nlook_at = {v(look)}\nfov_y = {rng.uniform(5, 170):.6g}\n"
           f"width = {int(rng.integers(1, 17))}\nheight = {int(rng.integers(1, 17))}\n"
           f"[render]\nmax_depth = {int(rng.choice([0, 1, 5, 20, 40, 64]))}\nspp = {k * k}\n"
           f'pattern = "{pattern}"\n']
    if rng.random() < 0.3:
        out.append(f"background = {v(10.0 ** rng.uniform(-3, 30, 3))}\n")
    if rng.random() < 0.2:
        out.append(f"ambient = {v(10.0 ** rng.uniform(-3, 30, 3))}\n")
    for _ in range(int(rng.integers(0, 4))):
        if rng.random() < 0.7:
            out.append(f'[[lights]]\ntype = "point"\nposition = {v(rng.normal(size=3) * 2 * scale + off)}\n'
                       f"intensity = {v(10.0 ** rng.uniform(-30, 30, 3))}\n")
        else:
            out.append(f'[[lights]]\ntype = "directional"\ndirection = {v(rng.normal(size=3))}\n'
                       f"irradiance = {v(10.0 ** rng.uniform(-30, 30, 3))}\n")
    out.append('[materials.d]\ntype = "diffuse"\nalbedo = [0.5, 0.6, 0.7]\n[materials.m]\ntype = "mirror"\n'
               f'[materials.g]\ntype = "glass"\nior_inside = {rng.uniform(1.01, 3):.4g}\n'
               f'ior_outside = {rng.choice([1.0, 1.33, 1.5])}\n'
               f'[materials.c]\ntype = "checker"\nalbedo0 = [0.9, 0.9, 0.9]\nalbedo1 = [0.1, 0.1, 0.1]\n'
               f"square = {10.0 ** rng.uniform(-12, 3) * scale:.6g}\n")
    for _ in range(int(rng.integers(1, 6))):
        kind = rng.choice(["sphere", "rectangle", "mesh"])
        mat = rng.choice(["d", "m", "g"])
        c = rng.normal(size=3) * scale + off
        if kind == "sphere":
            out.append(f'[[shapes]]\ntype = "sphere"\nmaterial = "{mat}"\ncenter = {v(c)}\n'
                       f"radius = {10.0 ** rng.uniform(-4, 1) * scale:.6g}\n")
        elif kind == "rectangle":
            n = rng.normal(size=3)
            out.append(f'[[shapes]]\ntype = "rectangle"\nmaterial = "{rng.choice(["d", "m", "g", "c"])}"\n'
                       f"center = {v(c)}\nnormal = {v(n)}\nu_axis = {v(np.cross(n, rng.normal(size=3)))}\n"
                       f"size = {v(10.0 ** rng.uniform(-3, 2, 2) * scale)}\n")
        else:
            pts = c + rng.normal(size=(4, 3)) * scale
            out.append(f'[[shapes]]\ntype = "mesh"\nmaterial = "{mat}"\nvertices = [{", ".join(v(p) for p in pts)}]\n'
                       "faces = [[0, 1, 2], [0, 2, 3], [1, 3, 2], [0, 3, 1]]\n")
    return "".join(out)


@pytest.mark.slow
def test_fuzz_random_valid_scenes_at_the_extremes(tmp_path):
    rng = np.random.default_rng(20261216)
    texts = [random_scene(rng) for _ in range(40)]
    (tmp_path / "scenes.json").write_text(json.dumps(texts))
    per_scene = 30.0
    p = subprocess.run([PY, str(ROOT / "tests/tracers/fuzz_worker.py"), str(tmp_path / "scenes.json"), "--mitsuba"],
                       cwd=ROOT, capture_output=True, text=True, timeout=per_scene * 2 * len(texts))
    assert p.returncode == 0, p.stderr[-3000:]  # no crash
    rows = [json.loads(line) for line in p.stdout.splitlines() if line.startswith("{")]
    assert len(rows) == len(texts)
    outcomes = [r["outcome"] for r in rows]
    assert "nonfinite" not in outcomes, [r for r in rows if r["outcome"] == "nonfinite"]
    assert outcomes.count("ok") >= len(texts) // 2, outcomes  # most are rendered, not refused
    for r in rows:
        assert r["seconds"] < per_scene, r  # no hang
        if r["outcome"] == "ok":
            assert r["mitsuba_finite"] and r["mitsuba_seconds"] < per_scene, r
