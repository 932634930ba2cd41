"""``pip install whitted-suite`` into another project's environment gates its tracer without this repository:
the wheel carries the scenes, the stored references and the checks. Built and installed into a fresh venv,
then run from an empty folder, as a user of the package would."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_wheel_in_a_fresh_venv_gates_a_tracer_from_an_empty_folder(tmp_path):
    wheels = tmp_path / "wheels"
    # Without build isolation the wheel reuses the install's CMake build (build/{wheel_tag}): a few seconds,
    # not a second compile of the core. The wheel's contents are the same either way.
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                        str(wheels), str(ROOT)], capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    wheel = next(wheels.glob("whitted_suite-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    meta = json.loads(zipfile.ZipFile(wheel).read("reference/images/canonical/whitted_1980/meta.json"))
    stored = [f"reference/images/canonical/whitted_1980/{meta['images'][k]['file']}"
              for k in ("exact", "conditioning", "converged")]
    for needed in ("scenes/canonical/whitted_1980.toml", "scenes/canonical/knot.ply", "scenes/export.schema.json",
                   "reference/gate.toml", "reports/templates/index.html.j2", *stored):
        assert needed in names, needed
    venv = tmp_path / "venv"
    # A venv of its own, filled by this environment's pip (--python): the wheel and every dependency it
    # declares, from the index or pip's cache. No bytecode is compiled, which halves the install's time.
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-compile",
                        f"{wheel}[reference,report]", "pytest"], capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    work = tmp_path / "elsewhere"
    work.mkdir()
    (work / "numpy_whitted.py").write_text((ROOT / "examples" / "numpy_whitted.py").read_text())
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "WHITTED_CACHE")}
    whitted = str(venv / "bin" / "whitted")  # the command, as a user calls it
    r = subprocess.run([whitted, "gate", "--label", "numpy", "--pattern", "centers",
                        "--tracer-cmd", f"{py} numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}}",
                        "--junit-xml", "junit.xml"], cwd=work, capture_output=True, text=True, timeout=1800, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    results = json.loads((work / "out" / "report" / "results.json").read_text())
    assert results["summary"]["passed"] == 10 and (work / "junit.xml").exists()
    assert not (ROOT / "out" / "report" / "numpy_whitted.py").exists()

    # The pytest plugin, from the same empty folder: the gate's tests for a program ...
    pytest_ = [str(py), "-m", "pytest", "-p", "no:cacheprovider", "-q"]
    r = subprocess.run([*pytest_, "-k", "hard_shadow or mirror_sphere", "--whitted-pattern", "centers",
                        "--whitted-tracer-cmd", f"{py} numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}}"],
                       cwd=work, capture_output=True, text=True, timeout=1800, env=env)
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    r = subprocess.run([*pytest_, "-k", "hard_shadow", "--whitted-pattern", "centers", "--whitted-tracer-cmd",
                        f"{py} numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}} --fault no_shadows"],
                       cwd=work, capture_output=True, text=True, timeout=1800, env=env)
    assert r.returncode == 1 and "hard_shadow (exact): FAILED: most likely wrong: shadow rays" in r.stdout, r.stdout[-3000:]
    # ... and the fixture, in a user's own ten-line test of a Python renderer
    (work / "test_mine.py").write_text(USER_TEST)
    r = subprocess.run([*pytest_, "test_mine.py"], cwd=work, capture_output=True, text=True, timeout=1800, env=env)
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    r = subprocess.run([*pytest_, "test_mine.py"], cwd=work, capture_output=True, text=True, timeout=1800,
                       env={**env, "PLANT": "no_shadows"})
    # the message's first line names the step of the lecture
    assert r.returncode == 1 and "hard_shadow (exact): FAILED: most likely wrong: shadow rays" in r.stdout, r.stdout[-3000:]


USER_TEST = """\
import os, pytest
import numpy_whitted as mine

@pytest.mark.parametrize("name", ["hard_shadow", "mirror_sphere"])
def test_my_renderer(whitted, name):
    mine.FAULT.update(filter(None, os.environ.get("PLANT", "").split(",")))
    scene = whitted.scene(name)
    image, components = mine.render(scene.data, scene.spp, "centers", 0)
    whitted.check(scene, image, components=components)
"""
