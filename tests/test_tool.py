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
