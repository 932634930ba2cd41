"""The scene format: every shipped scene loads, bad input gives one clear message, the schema is in sync."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import scenes
from scenes.meshio import write_ply
from scenes.schema import schema

ROOT = Path(__file__).resolve().parents[1]

BASE = textwrap.dedent("""\
    format = 1
    [camera]
    eye = [0.0, 1.0, 4.0]
    look_at = [0.0, 0.5, 0.0]
    fov_y = 40.0
    width = 32
    height = 24
    [render]
    max_depth = 3
    spp = 4
    [[lights]]
    type = "point"
    position = [1.0, 3.0, 1.0]
    intensity = [10.0, 10.0, 10.0]
    [materials.white]
    type = "diffuse"
    albedo = [0.8, 0.8, 0.8]
    [[shapes]]
    type = "sphere"
    material = "white"
    center = [0.0, 0.5, 0.0]
    radius = 0.5
    """)


def test_every_shipped_scene_loads():
    paths = scenes.canonical() + scenes.stress()
    assert len(scenes.canonical()) >= 10
    for p in paths:
        s = scenes.load(p)
        assert s.shapes and s.camera.width > 0
        first = p.read_text().splitlines()[0]
        assert first.startswith("# "), f"{p.name} must open with a line on what it checks"
        assert not [w for w in s.warnings], f"{p.name}: {s.warnings}"


def test_scene_is_immutable():
    s = scenes.loads(BASE)
    with pytest.raises(Exception):
        s.camera.width = 3
    with pytest.raises(TypeError):
        s.materials["x"] = None


def test_digest_follows_meaning_not_bytes():
    a = scenes.loads(BASE)
    b = scenes.loads("# a comment\n" + BASE.replace("radius = 0.5", "radius    =   0.50"))
    c = scenes.loads(BASE.replace("radius = 0.5", "radius = 0.51"))
    assert a.digest == b.digest != c.digest


def sub(old, new):
    assert old in BASE, old
    return BASE.replace(old, new)


# (case, scene text, key path in the message, words the message must contain)
MALFORMED = [
    ("syntax", BASE + "oops = [1, 2\n", "", "TOML syntax error"),
    ("no_format", sub("format = 1\n", ""), "format", "missing"),
    ("wrong_format", sub("format = 1", "format = 2"), "format", "<= 1"),
    ("unknown_top_key", "colour = 3\n" + BASE, "colour", "unknown key"),
    ("unknown_camera_key", sub("fov_y = 40.0", "fov_y = 40.0\nfocus = 2.0"), "camera.focus", "unknown key"),
    ("missing_camera", sub("[camera]\neye = [0.0, 1.0, 4.0]\nlook_at = [0.0, 0.5, 0.0]\nfov_y = 40.0\nwidth = 32\nheight = 24\n", ""),
     "camera", "missing"),
    ("missing_fov", sub("fov_y = 40.0\n", ""), "camera.fov_y", "missing"),
    ("wrong_type", sub("width = 32", 'width = "32"'), "camera.width", "must be an integer"),
    ("float_width", sub("width = 32", "width = 32.5"), "camera.width", "must be an integer"),
    ("nan", sub("radius = 0.5", "radius = nan"), "shapes[0].radius", "finite"),
    ("inf", sub("eye = [0.0, 1.0, 4.0]", "eye = [0.0, inf, 4.0]"), "camera.eye", "finite"),
    ("radius_zero", sub("radius = 0.5", "radius = 0.0"), "shapes[0].radius", "> 0"),
    ("radius_negative", sub("radius = 0.5", "radius = -1.0"), "shapes[0].radius", "> 0"),
    ("short_vector", sub("center = [0.0, 0.5, 0.0]", "center = [0.0, 0.5]"), "shapes[0].center", "3 numbers"),
    ("eye_is_look_at", sub("look_at = [0.0, 0.5, 0.0]", "look_at = [0.0, 1.0, 4.0]"), "camera.look_at", "same point"),
    ("up_parallel", sub("fov_y = 40.0", "up = [0.0, -0.5, -4.0]\nfov_y = 40.0"), "camera.up", "parallel"),
    ("zero_up", sub("fov_y = 40.0", "up = [0.0, 0.0, 0.0]\nfov_y = 40.0"), "camera.up", "zero length"),
    ("negative_intensity", sub("intensity = [10.0, 10.0, 10.0]", "intensity = [10.0, -1.0, 10.0]"),
     "lights[0].intensity", "negative"),
    ("negative_albedo", sub("albedo = [0.8, 0.8, 0.8]", "albedo = [-0.1, 0.8, 0.8]"), "materials.white.albedo", "negative"),
    ("albedo_above_one", sub("albedo = [0.8, 0.8, 0.8]", "albedo = [1.2, 0.8, 0.8]"), "materials.white.albedo", "<= 1"),
    ("ior_zero", BASE + '[materials.g]\ntype = "glass"\nior_inside = 0.0\n', "materials.g.ior_inside", "> 0"),
    ("unknown_material", sub('material = "white"', 'material = "chalk"'), "shapes[0].material", "does not exist"),
    ("unknown_light_type", sub('type = "point"', 'type = "spot"'), "lights[0].type", "unknown type"),
    ("unknown_shape_type", sub('type = "sphere"', 'type = "torus"'), "shapes[0].type", "unknown type"),
    ("no_shapes", BASE.split("[[shapes]]")[0], "shapes", "non-empty"),
    ("huge_resolution", sub("width = 32", "width = 100000"), "camera.width", "<= 8192"),
    ("too_many_pixels", sub("width = 32\nheight = 24", "width = 8192\nheight = 8192"), "camera.width", "exceeds the limit"),
    ("spp_not_square", sub("spp = 4", "spp = 5"), "render.spp", "perfect square"),
    ("spp_huge", sub("spp = 4", "spp = 1000000"), "render.spp", "<= 65536"),
    ("depth_huge", sub("max_depth = 3", "max_depth = 1000"), "render.max_depth", "<= 64"),
    ("bad_pattern", sub("spp = 4", 'spp = 4\npattern = "sobol"'), "render.pattern", "one of"),
    ("checker_on_sphere", BASE.replace('material = "white"', 'material = "c"') +
     '[materials.c]\ntype = "checker"\nalbedo0 = [1.0, 1.0, 1.0]\nalbedo1 = [0.0, 0.0, 0.0]\nsquare = 1.0\n'
     '[materials.white]\n', "", ""),  # replaced below: duplicate tables are a TOML error
    ("rect_u_parallel", BASE + '[[shapes]]\ntype = "rectangle"\nmaterial = "white"\ncenter = [0.0, 0.0, 0.0]\n'
     'normal = [0.0, 1.0, 0.0]\nu_axis = [0.0, 2.0, 0.0]\nsize = [1.0, 1.0]\n', "shapes[1].u_axis", "parallel"),
    ("rect_zero_normal", BASE + '[[shapes]]\ntype = "rectangle"\nmaterial = "white"\ncenter = [0.0, 0.0, 0.0]\n'
     'normal = [0.0, 0.0, 0.0]\nu_axis = [1.0, 0.0, 0.0]\nsize = [1.0, 1.0]\n', "shapes[1].normal", "zero length"),
    ("directional_zero", BASE + '[[lights]]\ntype = "directional"\ndirection = [0.0, 0.0, 0.0]\n'
     'irradiance = [1.0, 1.0, 1.0]\n', "lights[1].direction", "zero length"),
    ("mesh_bad_index", BASE + '[[shapes]]\ntype = "mesh"\nmaterial = "white"\nvertices = [[0.0, 0.0, 0.0], '
     '[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]\nfaces = [[0, 1, 7]]\n', "shapes[1].faces", "out of range"),
    ("mesh_degenerate", BASE + '[[shapes]]\ntype = "mesh"\nmaterial = "white"\nvertices = [[0.0, 0.0, 0.0], '
     '[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]\nfaces = [[0, 1, 2]]\n', "shapes[1].faces", "degenerate"),
    ("mesh_both", BASE + '[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "a.ply"\nvertices = [[0.0, 0.0, 0.0]]\n'
     'faces = [[0, 0, 0]]\n', "shapes[1]", "either 'file' or"),
]
MALFORMED[[c[0] for c in MALFORMED].index("checker_on_sphere")] = (
    "checker_on_sphere", sub('material = "white"', 'material = "c"').replace(
        '[materials.white]\ntype = "diffuse"', '[materials.c]\ntype = "checker"\nalbedo0 = [1.0, 1.0, 1.0]\n'
        'albedo1 = [0.0, 0.0, 0.0]\nsquare = 1.0\n[materials.white]\ntype = "diffuse"'),
    "shapes[0].material", "only be used on rectangles")


@pytest.mark.parametrize("case,text,key,words", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_scene_gives_its_message(tmp_path, case, text, key, words):
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(scenes.SceneError) as info:
        scenes.load(path)
    errors = [p for p in info.value.problems if p.severity == "error"]
    assert errors, info.value.problems
    hit = [p for p in errors if p.key == key and words in p.message]
    assert hit, f"expected {key!r} with {words!r}, got: {[str(p) for p in errors]}"
    assert str(path) in str(info.value)
    if key and case != "syntax":
        assert hit[0].line is not None or key in ("camera", "shapes", "format"), hit[0]


def test_corpus_is_large_enough():
    assert len(MALFORMED) >= 25


def test_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(BASE + "\n\nbroken = \n")
    with pytest.raises(scenes.SceneError) as info:
        scenes.load(p)
    assert info.value.line == BASE.count("\n") + 3


def test_unused_material_is_a_warning_not_an_error():
    s = scenes.loads(BASE + '[materials.spare]\ntype = "mirror"\n')
    assert [w.key for w in s.warnings] == ["materials.spare"]


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(scenes.SceneError, match="does not exist"):
        scenes.load(tmp_path / "nope.toml")
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(scenes.SceneError, match="not UTF-8"):
        scenes.load(p)


def _mesh_scene(tmp_path, file_line):
    p = tmp_path / "m.toml"
    p.write_text(BASE + f'[[shapes]]\ntype = "mesh"\nmaterial = "white"\n{file_line}\n')
    return p


def test_mesh_files(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    write_ply(tmp_path / "tet.ply", v, f)
    (tmp_path / "tet.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1/1 4/4 3/3\nf 2 3 4\n")
    a = scenes.load(_mesh_scene(tmp_path, 'file = "tet.ply"\nscale = 2.0\ntranslate = [1.0, 0.0, 0.0]'))
    b = scenes.load(_mesh_scene(tmp_path, 'file = "tet.obj"\nscale = 2.0\ntranslate = [1.0, 0.0, 0.0]'))
    np.testing.assert_allclose(a.shapes[1].vertices, v * 2 + [1, 0, 0], rtol=1e-6)
    np.testing.assert_array_equal(a.shapes[1].faces, b.shapes[1].faces)
    assert not a.shapes[1].vertices.flags.writeable


@pytest.mark.parametrize("line,words", [
    ('file = "../outside.ply"', "inside the scene's folder"),
    ('file = "/etc/passwd"', "inside the scene's folder"),
    ('file = "missing.ply"', "does not exist"),
    ('file = "garbage.ply"', "garbage.ply"),
    ('file = "mesh.stl"', "unsupported"),
])
def test_bad_mesh_files(tmp_path, line, words):
    (tmp_path / "garbage.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n"
                                            b"property float x\nend_header\n\x00\x01")
    (tmp_path / "mesh.stl").write_text("solid x\n")
    with pytest.raises(scenes.SceneError) as info:
        scenes.load(_mesh_scene(tmp_path, line))
    assert any(p.key == "shapes[1].file" and words in p.message for p in info.value.problems), info.value


def test_symlink_out_of_folder_is_refused(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    write_ply(outside / "t.ply", np.eye(3), np.array([[0, 1, 2]]))
    inner = tmp_path / "inner"
    inner.mkdir()
    (inner / "t.ply").symlink_to(outside / "t.ply")
    p = inner / "m.toml"
    p.write_text(BASE + '[[shapes]]\ntype = "mesh"\nmaterial = "white"\nfile = "t.ply"\n')
    with pytest.raises(scenes.SceneError, match="outside the scene's folder"):
        scenes.load(p)


@pytest.mark.slow
def test_check_cli(tmp_path):
    good = scenes.canonical()[0]
    bad = tmp_path / "bad.toml"
    bad.write_text(sub("radius = 0.5", "radius = -2.0").replace("spp = 4", "spp = 3"))
    r = subprocess.run([sys.executable, "-m", "scenes", "check", str(good), str(bad)], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 1
    lines = r.stdout.strip().splitlines()
    assert lines[0].endswith(": ok")
    assert any("shapes[0].radius" in l for l in lines) and any("render.spp" in l for l in lines)
    assert "Traceback" not in r.stdout + r.stderr
    r = subprocess.run([sys.executable, "-m", "scenes", "check", str(good)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0


def test_schema_file_is_in_sync():
    checked_in = json.loads((ROOT / "scenes" / "scene.schema.json").read_text())
    assert checked_in == schema(), "regenerate: python -m scenes schema > scenes/scene.schema.json"


def test_schema_accepts_every_shipped_scene_and_rejects_bad_ones():
    import tomllib
    import jsonschema
    validator = jsonschema.Draft202012Validator(schema())
    for p in scenes.canonical() + scenes.stress():
        validator.validate(tomllib.loads(p.read_text()))
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(tomllib.loads(sub("fov_y = 40.0", "fov_y = 40.0\nfocus = 1.0")))


def test_render_overrides_are_validated():
    s = scenes.loads(BASE)
    assert scenes.with_overrides(s, spp=9).render.spp == 9
    with pytest.raises(scenes.SceneError, match="perfect square"):
        scenes.with_overrides(s, spp=8)
    assert scenes.with_overrides(s, spp=8, pattern="jittered").render.spp == 8


# Hypothesis is imported when its tests run, not when the suite is collected (its import is most of a
# second and a half of the collection's time).

def hypothesis_profile():
    """Fuzzing explores new inputs on every local run; in CI (CI=true) it replays a fixed sequence, so that
    a submission's fate never rests on the draw. Failures found locally are kept in .hypothesis/."""
    import os

    from hypothesis import HealthCheck, settings
    settings.register_profile("ci", derandomize=True, print_blob=True)
    settings.register_profile("local")
    settings.load_profile("ci" if os.environ.get("CI") else "local")
    return settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_fuzz_text_never_raises_anything_but_scene_error():
    from hypothesis import given
    from hypothesis import strategies as st

    @hypothesis_profile()
    @given(st.text(max_size=400))
    def check(text):
        try:
            scenes.loads(text)
        except scenes.SceneError:
            pass
    check()


def _mutate(base: dict, path, value):
    d = json.loads(json.dumps(base))
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return d


def _to_toml(value) -> str:
    """A tiny TOML writer for the fuzzer's documents (values that TOML cannot hold are dropped)."""
    def scalar(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v if x is not None) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {scalar(x)}" for k, x in v.items() if x is not None) + "}"
        return '""'
    return "\n".join(f"{json.dumps(k)} = {scalar(v)}" for k, v in value.items() if v is not None) + "\n"


def test_fuzz_structure_never_raises_anything_but_scene_error():
    import tomllib

    from hypothesis import given
    from hypothesis import strategies as st
    toml_values = st.recursive(
        st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) | st.text(max_size=8),
        lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
        max_leaves=12)
    paths = st.sampled_from([("camera", "width"), ("camera", "eye"), ("camera", "fov_y"), ("render", "spp"),
                             ("render", "background"), ("lights", 0, "intensity"), ("lights", 0, "type"),
                             ("materials", "white", "albedo"), ("materials", "white", "type"),
                             ("shapes", 0, "radius"), ("shapes", 0, "type"), ("shapes", 0, "material"), ("shapes",),
                             ("camera",), ("format",)])

    @hypothesis_profile()
    @given(paths, toml_values)
    def check(path, value):
        doc = _mutate(tomllib.loads(BASE), path, value)
        try:
            text = _to_toml(doc)
            tomllib.loads(text)
        except Exception:
            return
        try:
            scenes.loads(text)
        except scenes.SceneError:
            pass
    check()


# ---- authoring checks: each message says where and what, and only what is true -------------------------

def test_a_misspelt_material_gets_a_did_you_mean():
    with pytest.raises(scenes.SceneError) as info:
        scenes.loads(sub('material = "white"', 'material = "whit"'))
    (p,) = [p for p in info.value.problems if p.key == "shapes[0].material"]
    assert "did you mean 'white'?" in p.message and "defined: white" in p.message
    with pytest.raises(scenes.SceneError) as info:  # nothing near: the defined names alone
        scenes.loads(sub('material = "white"', 'material = "zzz"'))
    assert "did you mean" not in str(info.value) and "defined: white" in str(info.value)


def test_a_misspelt_shape_key_does_not_call_its_material_unused():
    with pytest.raises(scenes.SceneError) as info:
        scenes.loads(sub("radius = 0.5", "raduis = 0.5"))
    keys = [p.key for p in info.value.problems]
    assert "shapes[0].raduis" in keys and "shapes[0].radius" in keys
    assert not any(k.startswith("materials.") for k in keys), info.value.problems


@pytest.mark.parametrize("name,text,words", [
    ("f.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
     "element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 7\n",
     "line 14: face 1: vertex index 7 is out of range (3 vertices)"),
    ("f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n\nf 1 2 9\n",
     "line 6: face 1: vertex index 9 is out of range"),
    ("g.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
     "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
     "line 13: face 0: a face needs 3 or more vertices"),
])
def test_mesh_face_errors_name_the_face_and_its_line(tmp_path, name, text, words):
    (tmp_path / name).write_text(text)
    with pytest.raises(scenes.SceneError) as info:
        scenes.load(_mesh_scene(tmp_path, f'file = "{name}"'))
    assert any(p.key == "shapes[1].file" and words in p.message for p in info.value.problems), info.value


def test_a_binary_ply_face_out_of_range_names_the_face(tmp_path):
    write_ply(tmp_path / "b.ply", np.eye(3), np.array([[0, 1, 2], [2, 1, 0], [0, 1, 5]]))
    with pytest.raises(scenes.SceneError, match="face 2: vertex index 5 is out of range"):
        scenes.load(_mesh_scene(tmp_path, 'file = "b.ply"'))


TET_V = "[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"


@pytest.mark.parametrize("faces,material,warned", [
    ("[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]", "glass", False),  # outward: positive volume
    ("[[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]", "glass", True),  # inside out
    ("[[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]", "white", False),  # a diffuse mesh has no inside
    ("[[0, 1, 2], [0, 3, 1], [0, 2, 3]]", "glass", False),  # open: no volume to speak of
])
def test_a_closed_glass_mesh_wound_inside_out_is_warned(faces, material, warned):
    s = scenes.loads(BASE + '[materials.glass]\ntype = "glass"\nior_inside = 1.5\n'
                     f'[[shapes]]\ntype = "mesh"\nmaterial = "{material}"\nvertices = {TET_V}\nfaces = {faces}\n')
    got = [w for w in s.warnings if w.key == "shapes[1].faces"]
    assert bool(got) == warned, s.warnings
    if warned:
        assert "inside out" in got[0].message and "signed volume -0.167" in got[0].message


def test_check_help_says_what_it_checks():
    r = subprocess.run([sys.executable, "-m", "scenes", "check", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0
    for words in ("did you mean", "face indices in range", "inside out", "perfect square", "1e11 rays"):
        assert words in r.stdout, words
