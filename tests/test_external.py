"""Any tracer through the external route, tested as a user would: a separate program, the documented
commands (``python -m reports --tracer-cmd``, ``pytest --whitted-tracer-cmd``), and every way its output can be bad.

Three renderers must agree: the built-in tracer, the NumPy example (examples/numpy_whitted.py, written from
SPEC.md alone) and Mitsuba.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import scenes
from reference import cache, external, gate

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
NUMPY = f"{PY} {ROOT}/examples/numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}} --pattern {{pattern}} --seed {{seed}}"
BUILTIN = f"{PY} -m tracer render {{scene}} -o {{out}} --spp {{spp}} --pattern {{pattern}} --seed {{seed}} --force"
BAD = f"{PY} {ROOT}/tests/tracers/bad_tracer.py {{mode}} {{scene_json}} {{out}}"


def main_job(tmp_path, cmd, *args, scenes_=()):
    out = tmp_path / "report"
    r = subprocess.run([PY, "-m", "reports", *map(str, scenes_), "--out", str(out), "--path-spp", "0",
                        "--tracer-cmd", cmd, *args], cwd=ROOT, capture_output=True, text=True, timeout=1800,
                       env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})
    results = json.loads((out / "results.json").read_text()) if (out / "results.json").exists() else None
    return r, results


@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["centers", "jittered"])
def test_the_numpy_example_passes_every_canonical_scene(pattern, tmp_path):
    r, results = main_job(tmp_path, NUMPY, "--pattern", pattern, "--label", "numpy",
                          "--junit-xml", str(tmp_path / "junit.xml"))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    mode = "exact" if pattern == "centers" else "statistical"
    assert results["summary"] == {"scenes": 10, "passed": 10, "failed": 0}
    assert results["tracer"]["label"] == "numpy" and results["tracer"]["modes"] == [mode]
    for s in results["scenes"]:
        v = s["verdicts"][mode]
        assert v["passed"] and v["candidate"]["label"] == "numpy"
        if mode == "exact":  # agreement everywhere but the ill-conditioned pixels
            assert v["summary"]["mismatched_well_conditioned"] == 0
    suite = ET.parse(tmp_path / "junit.xml").getroot()
    assert suite.get("tests") == "10" and suite.get("failures") == "0"
    assert "Traceback" not in r.stderr


# Choices two correct tracers make differently (SPEC.md, "Choices left to the tracer"): the worked example with
# each switch must pass every canonical scene in both modes, through the documented route.
VARIANTS = {
    "no-cutoff": "--min-weight 0",  # the ray tree limited by max_depth alone
    "offset-1e-3": "--offset 1e-3 --offset-rule fixed",
    "offset-1e-5": "--offset 1e-5 --offset-rule fixed",
    "offset-1e-3-relative": "--offset 1e-3",  # 1e-3 x max(1, |p|) along the normal: the widest the spec accepts
    "tmin-1e-3-relative": "--offset 1e-3 --offset-along ray --shadow-end short",
    "tmin-1e-3": "--offset 1e-3 --offset-rule fixed --offset-along ray --shadow-end short",  # a t_min of 0.001
    "tmin-relative": "--offset-along ray",
    "shadow-short": "--shadow-end short",
    "float32": "--float32",
    "ties-last": "--ties last",
    "tir-strict": "--tir strict",
}
# Open false alarms, kept visible (strict: a fix is noticed). None is open. The t_min along the ray, which
# failed glass_prism's statistical check, is accepted since the converged reference's near map (SPEC.md); a
# 1e-3 offset along the normal, which failed cornell_box's refraction component where glass shows a pixel
# moved smoothly by far more than its noise, since the per-pixel test judges what lies beyond each pixel's
# range (test_a_smooth_move_passes_in_its_range_and_fails_beyond_it).
VARIANT_OPEN: set[tuple[str, str]] = set()


@pytest.mark.exhaustive
@pytest.mark.parametrize("pattern", ["centers", "jittered"])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_legitimate_choice_passes_every_canonical_scene(variant, pattern, tmp_path, request):
    if (variant, pattern) in VARIANT_OPEN:
        request.applymarker(pytest.mark.xfail(strict=True, reason="an open false alarm (VARIANT_OPEN)"))
    _passes_every_scene(tmp_path, VARIANTS[variant], pattern, variant)


@pytest.mark.slow
def test_a_smooth_move_passes_in_its_range_and_fails_beyond_it(tmp_path):
    """cornell_box through the glass sphere, jittered: a fixed 1e-3 ray-start offset (the widest the spec accepts)
    moves a few nearly noiseless pixels' refraction by 0.5 % (159, 124), inside the range the conditioning
    probes give them, and passes; 1e-2, ten times the widest accepted, fails the refraction component."""
    cb = [ROOT / "scenes/canonical/cornell_box.toml"]
    for offset, passes in (("1e-3", True), ("1e-2", False)):
        r, results = main_job(tmp_path / offset, f"{NUMPY} --offset {offset} --offset-rule fixed", "--pattern", "jittered",
                              "--no-sweeps", scenes_=cb)
        v = results["scenes"][0]["verdicts"]["statistical"]
        failed = {c["region"] for c in v["checks"] if not c["passed"]}
        assert (r.returncode == 0) == passes and v["passed"] == passes, (offset, sorted(failed))
        if not passes:
            assert "refraction component" in failed, sorted(failed)
        assert "Traceback" not in r.stderr


# `make test`'s sample of the table: a tracer may make several of the choices at once. Together the two
# make every choice but tmin-relative (whose t_min along the ray contradicts offset-1e-5's along the normal).
COMBINED = {
    "centers": ("no-cutoff", "tmin-1e-3", "float32", "ties-last", "tir-strict"),
    "jittered": ("offset-1e-5", "shadow-short", "no-cutoff", "float32", "ties-last"),
}


@pytest.mark.parametrize("pattern", [pytest.param("centers", marks=pytest.mark.slow),
                                     pytest.param("jittered", marks=pytest.mark.exhaustive)])  # a minute of NumPy
def test_legitimate_choices_made_together_pass_every_canonical_scene(pattern, tmp_path):
    _passes_every_scene(tmp_path, " ".join(VARIANTS[v] for v in COMBINED[pattern]), pattern, "choices")


def _passes_every_scene(tmp_path, options, pattern, label):
    r, results = main_job(tmp_path, f"{NUMPY} {options}", "--pattern", pattern, "--label", label, "--no-sweeps")
    failing = [(s["name"], s.get("headline")) for s in results["scenes"] if not s["passed"]]
    assert r.returncode == 0 and not failing, failing or r.stderr[-2000:]


# fault, scene, mode, the region that must fail, and the components (the EXR layers the example writes)
# that must fail: exactly these
NUMPY_FAULTS = [
    ("eta_inverted", "glass_sphere", "exact", "refraction", {"reflection", "refraction"}),
    ("no_shadows", "hard_shadow", "exact", "shadow", {"direct"}),
    ("fresnel_constant", "glass_sphere", "exact", "refraction", {"reflection", "refraction"}),
    ("reflect_off_axis", "mirror_sphere", "exact", "reflection", {"reflection"}),
    ("shadow_offset", "two_lights", "exact", "shadow", {"direct"}),
    ("no_shadows", "hard_shadow", "statistical", "shadow", {"direct"}),
    ("eta_inverted", "glass_sphere", "statistical", "refraction", {"reflection", "refraction"}),
    # confined to pixels the old conditioning mask covered wholesale (a glass rim at grazing incidence, the
    # critical angle inside the glass, a contact shadow): each is judged in its range now
    ("fresnel_grazing_clamp", "glass_sphere", "exact", "image", set()),  # 0.1 px of the rim: in the mask only
    ("tir_near_critical", "glass_sphere", "exact", "refraction", {"refraction"}),
    ("shadow_near_ignored", "mesh_knot", "exact", "shadow", {"direct"}),
]


# `make test` runs a sample of the table (each region, both modes, the three confined faults); the rest are
# test-all's, as the fault table's are (docs/testing.md)
NUMPY_SAMPLE = {"reflect_off_axis-exact", "no_shadows-statistical", "eta_inverted-statistical",
                "fresnel_grazing_clamp-exact", "tir_near_critical-exact", "shadow_near_ignored-exact"}


def sampled(rows, ids, sample):
    """The table's rows as parameters, those outside ``sample`` marked exhaustive."""
    assert sample <= set(ids), sample - set(ids)
    return [pytest.param(*r, id=i, marks=() if i in sample else pytest.mark.exhaustive) for r, i in zip(rows, ids)]


@pytest.mark.parametrize("fault,scene_name,mode,region,components",
                         sampled(NUMPY_FAULTS, [f"{f[0]}-{f[2]}" for f in NUMPY_FAULTS], NUMPY_SAMPLE))
@pytest.mark.slow
def test_planted_faults_in_the_numpy_example_fail_in_the_right_region(fault, scene_name, mode, region, components,
                                                                       tmp_path):
    pattern = "centers" if mode == "exact" else "jittered"
    r, results = main_job(tmp_path, NUMPY + f" --fault {fault}", "--pattern", pattern, "--label", "numpy",
                          scenes_=[ROOT / f"scenes/canonical/{scene_name}.toml"])
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    v = results["scenes"][0]["verdicts"][mode]
    failed = {c["region"] for c in v["checks"] if not c["passed"]}
    assert not v["passed"] and region in failed, f"{fault}: {sorted(failed)}"
    assert f"{scene_name}" in r.stdout and "FAIL" in r.stdout
    assert v["candidate"]["has_components"]
    comps = {c["region"][:-len(" component")] for c in v["checks"] if not c["passed"] and c["region"].endswith(" component")}
    assert comps == components, f"{fault}: components failing {sorted(comps)}"
    # for another tracer, the report explains its worst pixels with the reference's tree alone
    trees = v["trees"]
    assert trees and all(t["reading"] == "the reference alone" for t in trees), trees
    page = (tmp_path / "report" / "scenes" / f"{scene_name}.html").read_text()
    assert "The reference&#39;s ray tree alone" in page or "The reference's ray tree alone" in page


@pytest.mark.slow
def test_the_builtin_tracer_gets_the_same_verdicts_through_the_external_route(tmp_path):
    """python -m tracer render as an external program: same verdicts and counts as in-process."""
    import tracer
    from reference import store
    t = external.Tracer(BUILTIN, pattern="centers", label="builtin")
    for path in scenes.canonical():
        scene = scenes.load(path)
        img, comps, _ = t.run(scene, tmp_path / scene.name, spp=scene.render.spp)
        ref = store.load(scene)
        outside = gate.evaluate(scene, gate.Candidate(img, scene.render.spp, "centers", components=comps), ref,
                                mode="exact")
        r = tracer.render(scene)
        inside = gate.evaluate(scene, gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs,
                                                     components=r.components), ref, mode="exact")
        assert np.array_equal(img, r.image)
        # the CLI writes the components as EXR layers: the same arrays, compared the same way
        assert set(comps) == set(tracer.COMPONENTS)
        assert all(np.array_equal(comps[c], r.components[c]) for c in comps)
        assert outside.passed == inside.passed and outside.components.keys() == inside.components.keys()
        assert outside.summary["mismatched_pixels"] == inside.summary["mismatched_pixels"]


@pytest.mark.slow
def test_the_pytest_plugin_gates_a_program_in_its_mode_and_fails_a_wrong_one():
    """pytest --whitted-tracer-cmd: one test per scene in the declared mode, none of this repository's own."""
    def run(*args):
        return subprocess.run([PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=1200)
    r = run("-k", "glass_prism or hard_shadow", "--whitted-tracer-cmd", BUILTIN, "--whitted-pattern", "centers")
    assert r.returncode == 0 and "2 passed" in r.stdout and "skipped" not in r.stdout, r.stdout[-3000:]
    r = run("-k", "glass_prism", "--whitted-tracer-cmd", BUILTIN, "--whitted-pattern", "jittered", "--whitted-spp", "16")
    assert r.returncode == 0 and "1 passed" in r.stdout, r.stdout[-3000:]
    wrong = BUILTIN.replace(f"{PY} -m tracer", f"{PY} {ROOT}/tests/tracers/scaled.py 1.05")
    r = run("-k", "glass_prism", "--whitted-tracer-cmd", wrong, "--whitted-pattern", "jittered")
    assert r.returncode == 1 and "glass_prism (statistical): FAILED" in r.stdout, r.stdout[-3000:]
    r = run("-k", "glass_prism", "--whitted-tracer-cmd", wrong, "--whitted-pattern", "centers")
    assert r.returncode == 1 and "glass_prism (exact): FAILED" in r.stdout, r.stdout[-3000:]
    # every canonical scene and nothing else: the suite's own tests stay out of a user's run
    r = run("--collect-only", "--whitted-tracer-cmd", BUILTIN, "--whitted-pattern", "centers")
    ids = [l for l in r.stdout.splitlines() if "::" in l]
    assert len(ids) == len(scenes.canonical()) and all(i.startswith("whitted-gate::") for i in ids), r.stdout[-2000:]


@pytest.mark.slow
def test_the_gate_runs_under_xdist_without_races(tmp_path):
    """Many workers, one reference cache and one out/: entries are renamed into place whole. Four of the
    quicker scenes at 9 spp, whose exact references the workers make at once."""
    env = {**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")}
    some = "hard_shadow or two_lights or mirror_sphere or directional_sun"
    r = subprocess.run([PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "2", "-k", some,
                        "--whitted-tracer-cmd", NUMPY, "--whitted-pattern", "centers", "--whitted-spp", "9"],
                       cwd=ROOT, capture_output=True, text=True, timeout=1800, env=env)
    assert r.returncode == 0 and "4 passed" in r.stdout, r.stdout[-3000:]
    entries = list((tmp_path / "cache").glob("canonical/*/*"))
    assert len(entries) == 4 and not list((tmp_path / "cache").glob("canonical/*/.tmp-*"))


# mode of bad_tracer.py, what the one-line message must say
BAD_OUTPUTS = [
    ("exit", "exited 3: bad_tracer: cannot open the scene (planted)"),
    ("nothing", "wrote nothing to"),
    ("text", "is not an EXR file"),
    ("png", "wrote a PNG"),
    ("resolution", "is 128 x 96 pixels; the scene is 256 x 192"),
    ("channels", "no channel 'RGB' (has Y): write R, G and B channels"),
    ("nan", "has 1 NaN and 1 infinite pixels"),
    ("component_partial", "component layer 'direct' has only direct.R, direct.G; write R, G and B"),
    ("component_nan", "component 'refraction' has 1 NaN and 0 infinite pixels"),
    ("component_negative", "component 'reflection' has 1 pixels of negative radiance"),
]


@pytest.mark.slow
@pytest.mark.parametrize("mode,message", BAD_OUTPUTS, ids=[b[0] for b in BAD_OUTPUTS])
def test_each_bad_output_is_one_clear_line(mode, message, tmp_path):
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    t = external.Tracer(BAD.replace("{mode}", mode), pattern="centers")
    with pytest.raises(external.TracerError) as info:
        t.render(scene, tmp_path, spp=4)
    assert message in str(info.value) and "\n" not in str(info.value)


@pytest.mark.slow
def test_a_missing_command_and_a_timeout(tmp_path):
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    with pytest.raises(external.TracerError, match="command not found"):
        external.Tracer("no-such-tracer-xyz {scene} {out}").render(scene, tmp_path, spp=4)
    t = external.Tracer(BAD.replace("{mode}", "sleep"), timeout=1.5)
    with pytest.raises(external.TracerError, match=r"timed out after 1.5 s"):
        t.render(scene, tmp_path, spp=4)


@pytest.mark.slow
def test_an_srgb_encoded_image_is_named_as_such(tmp_path):
    scene = scenes.load(ROOT / "scenes/canonical/directional_sun.toml")
    t = external.Tracer(BAD.replace("{mode}", "srgb"), pattern="centers")
    img, _ = t.render(scene, tmp_path, spp=4)
    ref = cache.exact_reference(scene, 4)
    v = gate.evaluate(scene, gate.Candidate(img, 4), ref, mode="exact", perceptual=False)
    assert not v.passed and v.diagnosis().step == "encoding" and "sRGB-encoded" in v.diagnosis().why
    from reference import evidence
    assert not evidence.encoding(ref.exact * 1.01, ref.exact)["srgb"]


@pytest.mark.slow
def test_bad_tracers_fail_their_scenes_and_the_report_is_still_written(tmp_path):
    scene_files = [ROOT / "scenes/canonical/hard_shadow.toml", ROOT / "scenes/canonical/two_lights.toml"]
    for mode, message in BAD_OUTPUTS[:3] + BAD_OUTPUTS[4:5]:
        r, results = main_job(tmp_path, BAD.replace("{mode}", mode), "--pattern", "centers",
                              "--junit-xml", str(tmp_path / "j.xml"), scenes_=scene_files)
        assert r.returncode == 1, (mode, r.stderr[-2000:])
        assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
        assert (tmp_path / "report" / "index.html").exists()
        for s in results["scenes"]:
            assert any(message.split(":")[0] in e for e in s["errors"]), (mode, s["errors"])
            assert s["verdicts"]["exact"]["error"]
        page = (tmp_path / "report" / "scenes" / "hard_shadow.html").read_text()
        assert "tracer-error" in page
        suite = ET.parse(tmp_path / "j.xml").getroot()
        assert suite.get("errors") == "2"


def test_an_invalid_scene_is_a_setup_error_named_before_anything_runs(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "scenes/canonical/hard_shadow.toml").read_text().replace("radius", "raduis", 1))
    r = subprocess.run([PY, "-m", "reports", str(ROOT / "scenes/canonical/mirror_sphere.toml"), str(bad),
                        "--out", str(tmp_path / "r"), "--no-sweeps"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, r.stdout[-1000:] + r.stderr
    assert f"{bad}:" in r.stderr and "raduis: unknown key (did you mean 'radius'?)" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "r").exists()  # nothing rendered, nothing written


@pytest.mark.parametrize("args,message", [
    (["--tracer-cmd", "prog {scene} {out} {bogus}"], "unknown placeholder {bogus}"),
    (["--tracer-cmd", "prog {scene}"], "must contain {out}"),
    (["--tracer-cmd", "prog {scene} {out}", "--pattern", "centers", "--spp", "8"], "perfect square"),
    (["--tracer-cmd", "prog {scene} {out}", "--label", "a b"], "--label"),
    (["--pattern", "centers"], "--tracer-cmd"),
    (["--tracer-cmd", "prog {scene} {out}", "--pattern", "halton"], "invalid choice"),
    (["--tracer-cmd", "prog {scene} {out}", "--tracer-timeout", "-1"], "--tracer-timeout: seconds, more than 0"),
    (["--tracer-cmd", "prog {scene} {out}", "--spp", "0"], "--spp: must be from 1"),
    (["--sweep-spps", "1,x"], "--sweep-spps 1,x: whole numbers from 1 to 4096"),
    (["--sweep-spps", "0,4"], "--sweep-spps 0,4: whole numbers"),
])
def test_usage_errors_exit_2_with_one_line(args, message, tmp_path):
    r = subprocess.run([PY, "-m", "reports", "--out", str(tmp_path / "r"), *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.slow
def test_an_undeclared_pattern_is_assumed_and_said(tmp_path):
    r, results = main_job(tmp_path, BUILTIN.replace("--pattern {pattern}", "--pattern centers"),
                          scenes_=[ROOT / "scenes/canonical/hard_shadow.toml"])
    assert r.returncode == 0, r.stdout[-2000:]
    assert "not declared: assumed 'centers'" in results["tracer"]["note"]
    assert "not declared" in (tmp_path / "report" / "index.html").read_text()
    assert "not declared" in r.stdout


@pytest.mark.slow
def test_exact_references_at_other_spp_are_made_once_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("WHITTED_CACHE", str(tmp_path))
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    maker = ("import sys, hashlib, scenes; from reference import cache; "
             "r = cache.exact_reference(scenes.load(sys.argv[1]), 9); print(hashlib.sha256(r.exact.tobytes()).hexdigest())")
    procs = [subprocess.Popen([PY, "-c", maker, str(scene.path)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "WHITTED_CACHE": str(tmp_path)}) for _ in range(3)]
    shas = {p.communicate(timeout=300)[0].strip() for p in procs}  # racing makers: one entry, all see it whole
    assert all(p.returncode == 0 for p in procs) and len(shas) == 1
    refs = [cache.exact_reference(scene, 9)]
    entries = list(tmp_path.glob("canonical/hard_shadow/*"))
    assert len(entries) == 1 and entries[0].name.startswith(scene.digest[:16]) and "-c9-" in entries[0].name
    for ref in refs:
        assert ref.exact.shape == (192, 256, 3) and ref.meta["images"]["exact"]["spp"] == 9
        assert np.array_equal(ref.exact, refs[0].exact)
    (entries[0] / "exact.exr").write_bytes(b"garbage")  # a damaged entry is made again
    assert np.array_equal(cache.exact_reference(scene, 9).exact, refs[0].exact)
    import tracer
    r = tracer.render(scene, spp=9)
    v = gate.evaluate(scene, gate.Candidate(r.image, 9), refs[0], mode="exact", perceptual=False)
    assert v.passed and v.reference["spp"] == 9, v.message()


@pytest.mark.slow
def test_an_unwritable_junit_file_is_a_setup_error(tmp_path):
    r, results = main_job(tmp_path, BUILTIN, "--pattern", "centers", "--junit-xml", "/proc/nowhere/j.xml",
                          scenes_=[ROOT / "scenes/canonical/hard_shadow.toml"])
    assert r.returncode == 2 and "/proc/nowhere/j.xml: cannot write" in r.stderr, r.stderr[-1000:]
    assert "Traceback" not in r.stderr and results is not None  # the report itself was written


@pytest.mark.parametrize("args,says", [
    (["--whitted-tracer-cmd", "prog {scene} {out} {bogus}"], "unknown placeholder {bogus}"),
    (["--whitted-tracer-cmd", "prog {scene} {out}", "--whitted-pattern", "centers", "--whitted-seeds", "0,1"],
     "--whitted-seeds: only a jittered tracer"),
    (["--whitted-tracer-cmd", "prog {scene} {out}", "--whitted-timeout", "inf"], "--whitted-timeout: seconds"),
    (["--whitted-tracer-cmd", "prog {scene} {out}", "--whitted-scene", "nowhere.toml"], "nowhere.toml: file does not exist"),
])
def test_the_plugin_refuses_a_bad_tracer_declaration_with_one_line(args, says):
    r = subprocess.run([PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 4 and says in r.stderr + r.stdout, r.stdout[-1500:] + r.stderr[-1500:]
    assert "Traceback" not in r.stderr
