"""The suite as a tool: the ``whitted`` command and its subcommands, the gate's seeds and variance layer,
the defaults for another tracer, and the ``whitted`` fixture of the pytest plugin."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
WHITTED = str(Path(PY).parent / "whitted")
SCENE = ROOT / "scenes/canonical/hard_shadow.toml"
BUILTIN = f"{PY} -m tracer render {{scene}} -o {{out}} --spp {{spp}} --pattern {{pattern}} --seed {{seed}} --force"
NUMPY = f"{PY} {ROOT}/examples/numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}} --pattern {{pattern}} --seed {{seed}}"


def run_whitted(*args, cwd=ROOT, env=None, timeout=600):
    return subprocess.run([WHITTED, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


@pytest.mark.slow
def test_the_command_lists_its_subcommands_and_each_has_help():
    from reports.cli import COMMANDS
    r = run_whitted("--help")
    assert r.returncode == 0 and all(f"  {c} " in r.stdout for c in COMMANDS), r.stdout
    for c in COMMANDS:
        h = run_whitted(c, "--help")
        assert h.returncode == 0 and h.stdout.startswith("usage: whitted"), (c, h.stdout[:300], h.stderr[-500:])
        assert "python -m" not in h.stdout.splitlines()[0], (c, h.stdout.splitlines()[0])
    gate_help = " ".join(run_whitted("gate", "--help").stdout.split())
    assert "whitted explain" in gate_help and "--seeds" in gate_help and "exit codes" in gate_help
    assert "0 (none) for --tracer-cmd" in gate_help  # the default that differs for another tracer, said


@pytest.mark.slow
def test_usage_errors_exit_2_and_a_failed_check_exits_1(tmp_path):
    r = run_whitted("expalin")
    assert r.returncode == 2 and "did you mean 'explain'" in r.stderr
    assert run_whitted("gate", "--bogus").returncode == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 'whitted-scene'\nversion = 1\n[camera]\nwidth = 0\n")
    r = run_whitted("check", bad)
    assert r.returncode == 1 and "bad.toml" in r.stdout
    assert run_whitted("check", SCENE).returncode == 0
    r = run_whitted("gate", SCENE, "--tracer-cmd", BUILTIN, "--pattern", "centers", "--seeds", "0,1")
    assert r.returncode == 2 and "--seeds: only a jittered tracer" in r.stderr
    r = run_whitted("gate", SCENE, "--tracer-cmd", BUILTIN, "--pattern", "jittered", "--seeds", "3-1")
    assert r.returncode == 2 and "--seeds" in r.stderr and "Traceback" not in r.stderr
    r = run_whitted("gate", SCENE, "--tracer-cmd", BUILTIN, "--path-spp", "-1")
    assert r.returncode == 2 and "--path-spp: from 0 to 65536" in r.stderr
    assert run_whitted("references", "status", SCENE).returncode == 0


@pytest.mark.slow
def test_export_writes_json_and_the_mitsuba_scene_in_one_command(tmp_path):
    import xml.etree.ElementTree as ET
    r = run_whitted("export", SCENE, "--json", tmp_path / "s.json", "--mitsuba-xml", tmp_path / "s.xml")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "s.json").read_text())["camera"]["width"] == 256
    assert ET.parse(tmp_path / "s.xml").getroot().tag == "scene"
    r = subprocess.run([PY, "-m", "reference", "xml", SCENE, tmp_path / "s.xml"], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and "exists; pass --force" in r.stderr


@pytest.mark.slow
def test_each_seed_is_gated_and_the_verdict_covers_them_all(tmp_path):
    """A jittered tracer that is wrong for seed 1 only: the scene fails, and the record says which seed."""
    wrong_for_1 = (f"if [ {{seed}} = 1 ]; then {PY} {ROOT}/tests/tracers/scaled.py 1.3 render {{scene}} -o {{out}} "
                   f"--spp {{spp}} --pattern {{pattern}} --seed {{seed}} --force; else {BUILTIN}; fi")
    out = tmp_path / "r"
    r = run_whitted("gate", SCENE, "--out", out, "--tracer-cmd", wrong_for_1, "--pattern", "jittered", "--seeds", "0-2",
                env={"WHITTED_CACHE": str(tmp_path / "cache")})
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    (s,) = results["scenes"]
    assert s["seeds"]["failing"] == [1] and [x["passed"] for x in s["seeds"]["per_seed"]] == [True, False, True]
    assert "1 of 3 seeds fail" in s["headline"] and "1 of 3 seeds fail" in r.stdout
    assert results["tracer"]["seeds"] == [0, 1, 2]
    # another tracer's run is the gate alone: no Mitsuba timing, no path-traced comparison
    assert "mitsuba" not in s and "path_traced" not in s
    assert results["suite_seconds"]["suite"] > 0 and "of which the tracer" in r.stdout


@pytest.mark.slow
def test_the_variance_layer_is_read_and_used_by_the_welch_test(tmp_path):
    import numpy as np
    import scenes
    from reference import external
    scene = scenes.load(SCENE)
    t = external.Tracer(NUMPY, pattern="jittered")
    img, _, _ = t.run(scene, tmp_path / "a", spp=16, seed=0)
    assert t.last_variance is not None and t.last_variance.shape == img.shape and (t.last_variance >= 0).all()
    assert float(t.last_variance.max()) > 0
    t2 = external.Tracer(NUMPY + " --no-variance", pattern="jittered")
    t2.run(scene, tmp_path / "b", spp=16, seed=0)
    assert t2.last_variance is None
    from reports.build import external_candidate
    cand, _, _ = external_candidate(t, scene, "statistical", tmp_path / "c")
    assert cand.variance is not None
    # a variance layer that cannot be one is refused in one line
    from scenes.images import read_exr, write_exr
    bad = tmp_path / "bad.exr"
    v = -np.ones_like(img)
    write_exr(bad, img, extra={"variance.R": v[..., 0], "variance.G": v[..., 1], "variance.B": v[..., 2]})
    with pytest.raises(external.TracerError, match="variance layer has .* negative pixels"):
        external.read_variance(bad, scene)
    assert read_exr(bad).shape == img.shape


def test_the_fixture_gates_an_image_and_fails_with_the_diagnosis(whitted):
    """The plugin's fixture, in this repository's own test: the built-in tracer passes, and with its
    shadows planted out the failure's first line names the step."""
    import tracer
    scene = whitted.scene("hard_shadow")
    assert scene.data["camera"]["width"] == scene.width == 256
    r = tracer.render(scene.scene)
    v = whitted.check(scene, r.image, components=r.components)
    assert v.passed
    bad = tracer.render(scene.scene, faults=tracer.FAULTS["no_shadows"])
    v = whitted.verdict(scene, bad.image)
    assert not v.passed and v.message().splitlines()[0].startswith("hard_shadow (exact): FAILED: most likely wrong: shadow rays")
    with pytest.raises(pytest.fail.Exception, match="shadow rays"):
        whitted.check(scene, bad.image)
    with pytest.raises(pytest.fail.Exception, match="no canonical scene 'nope'"):
        whitted.scene("nope")
    with pytest.raises(pytest.fail.Exception, match="hard_shadow"):
        whitted.check(scene, bad.image[:10])


# ---- an author's own scene, in the author's own folder ---------------------------------------------------

AUTHOR_SCENE = """# Checks: a glass sphere on a mirror, two coloured lights (an author's scene, outside this package)
format = 1
[camera]
eye = [0.0, 1.5, 5.0]
look_at = [0.0, 0.8, 0.0]
fov_y = 40.0
width = 80
height = 60
[render]
max_depth = 6
spp = 4
background = [0.1, 0.1, 0.15]
[[lights]]
type = "point"
position = [-2.5, 4.0, 3.0]
intensity = [40.0, 20.0, 10.0]
[[lights]]
type = "point"
position = [2.5, 3.0, 2.0]
intensity = [10.0, 20.0, 40.0]
[materials.mirror]
type = "mirror"
reflectance = [0.9, 0.9, 0.9]
[materials.glass]
type = "glass"
ior_inside = 1.5
[[shapes]]
type = "rectangle"
material = "mirror"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
u_axis = [1.0, 0.0, 0.0]
size = [8.0, 8.0]
[[shapes]]
type = "sphere"
material = "glass"
center = [0.0, 0.8, 0.0]
radius = 0.8
"""


@pytest.mark.slow
def test_an_authors_scene_keeps_its_references_beside_it_and_is_gated_from_there(tmp_path):
    folder = tmp_path / "my_scenes"
    folder.mkdir()
    scene = folder / "glass_on_mirror.toml"
    scene.write_text(AUTHOR_SCENE)
    env = {"WHITTED_REFERENCE_STORE": "", "WHITTED_CACHE": str(tmp_path / "cache")}
    package_store = sorted(p.name for p in (ROOT / "reference/images").iterdir())
    r = run_whitted("references", "status", scene, cwd=tmp_path, env=env)
    assert r.returncode == 1 and "missing" in r.stdout
    r = run_whitted("references", "update", "--kind", "exact", "--kind", "converged", scene, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    meta = json.loads((folder / "references/glass_on_mirror/meta.json").read_text())
    assert set(meta["images"]) == {"exact", "conditioning", "converged"}
    assert meta["images"]["converged"]["passes"] == 16  # the gate's need, not the canonical scenes' 64
    assert sorted(p.name for p in (ROOT / "reference/images").iterdir()) == package_store  # nothing written there
    assert run_whitted("references", "status", scene, cwd=tmp_path, env=env).returncode == 0
    for spp in ("4", "16"):  # its own spp, and 4 x 4 centres (an on-demand reference), default thresholds
        r = run_whitted("gate", scene, "--no-sweeps", "--out", tmp_path / f"report{spp}", "--tracer-cmd", BUILTIN,
                        "--pattern", "centers", "--spp", spp, cwd=tmp_path, env=env)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-1000:]
    r = run_whitted("gate", scene, "--no-sweeps", "--out", tmp_path / "report-builtin", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout[-2000:]  # the built-in tracer, both modes, from the same references


@pytest.mark.slow
def test_preview_writes_one_png_of_the_regions_lights_and_camera(tmp_path):
    from PIL import Image
    scene = tmp_path / "s.toml"
    scene.write_text(AUTHOR_SCENE)
    out = tmp_path / "p.png"
    r = run_whitted("preview", scene, "-o", out, cwd=tmp_path)
    assert r.returncode == 0 and "reflection" in r.stdout and "refraction" in r.stdout, r.stdout + r.stderr
    im = Image.open(out)
    assert im.size[0] > 2 * 80 and im.size[1] > 2 * 60  # the render, zoomed, beside the two views
    colours = {c for _, c in im.getcolors(1 << 20)}
    assert (255, 235, 60) in colours  # the lights, marked
    r = run_whitted("preview", scene, "-o", out, cwd=tmp_path)
    assert r.returncode == 2 and "exists" in r.stderr  # never overwritten unasked
    bad = tmp_path / "bad.toml"
    bad.write_text(AUTHOR_SCENE.replace('material = "glass"', 'material = "glas"'))
    r = run_whitted("preview", bad, "-o", tmp_path / "b.png", cwd=tmp_path)
    assert r.returncode == 2 and "did you mean 'glass'?" in r.stderr and "Traceback" not in r.stderr
    assert run_whitted("preview", scene, cwd=tmp_path).returncode == 0  # the default: out/preview/s.png
    assert (tmp_path / "out/preview/s.png").is_file()


@pytest.mark.slow
def test_a_command_run_from_another_checkout_says_which_suite_it_runs(tmp_path):
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "whitted-suite"\n')
    (tmp_path / "sub").mkdir()
    r = run_whitted("--version", cwd=tmp_path / "sub")
    assert r.returncode == 0 and f"{tmp_path} is another checkout of this suite" in r.stderr, r.stderr
    assert str(ROOT) in r.stderr and "make build" in r.stderr
    assert "another checkout" not in run_whitted("--version", cwd=ROOT).stderr  # its own: nothing said
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "someone-else"\n')
    assert "another checkout" not in run_whitted("--version", cwd=tmp_path).stderr


@pytest.mark.slow
def test_preview_and_references_refuse_outputs_they_cannot_write_in_one_line(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(AUTHOR_SCENE)
    (tmp_path / "folder.png").mkdir()
    for out, says in ((tmp_path / "folder.png", "is a folder"), (tmp_path / "p.txt", "give a .png file")):
        r = run_whitted("preview", scene, "-o", out, cwd=tmp_path)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, r.stderr
    (tmp_path / "references").write_text("a file where the references' folder would go")
    r = run_whitted("references", "update", scene, cwd=tmp_path, env={"WHITTED_REFERENCE_STORE": ""})
    assert r.returncode == 2 and "cannot write the references" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert (tmp_path / "references").read_text().startswith("a file")  # left as it was
