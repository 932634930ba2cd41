"""The diagnosis (reference/diagnosis.py): the first line names the step of the lecture that is broken.

Faults the issue of a trustworthy verdict named are held to their step here: Snell's ratio inverted is
refraction, no shadows is shadow rays, an sRGB-encoded image is the output encoding. The whole table of
planted faults (tests/faults.py) runs through the documented external route.
"""
from __future__ import annotations

import numpy as np
import pytest

import refs
import scenes
import tracer
from reference import diagnosis, evidence, gate

import faults
from test_gate import ROOT, builtin_candidate


def verdict(scene_name, mode, faults):
    s = scenes.load(ROOT / f"scenes/canonical/{scene_name}.toml")
    ref = refs.load(s)
    return gate.evaluate(s, builtin_candidate(s, mode, faults=faults), ref, mode=mode, perceptual=False)


@pytest.mark.parametrize("fault,scene_name,mode,step", [
    ("snell_inverted", "glass_sphere", "exact", "refraction"),
    ("snell_inverted", "whitted_1980", "exact", "refraction"),
    ("no_shadows", "hard_shadow", "exact", "shadows"),
    ("no_shadows", "two_lights", "statistical", "shadows"),
])
def test_core_faults_are_headlined_by_their_step(fault, scene_name, mode, step):
    v = verdict(scene_name, mode, tracer.FAULTS[fault])
    d = v.diagnosis()
    assert not v.passed and d.step == step, (d.headline, d.evidence)
    first = v.message().splitlines()[0]
    assert diagnosis.STEPS[step] in first and "FAILED" in first


def test_a_passing_verdict_has_no_step_and_a_run_of_passes_says_so():
    v = verdict("hard_shadow", "exact", 0)
    assert v.passed and v.diagnosis().step is None
    assert diagnosis.diagnose_run([{"name": "hard_shadow", "verdicts": {"exact": v.to_dict()}}]).step is None


def test_an_srgb_encoded_image_is_the_encoding_step():
    s = scenes.load(ROOT / "scenes/canonical/directional_sun.toml")
    ref = refs.load(s)
    from scenes.images import srgb_encode
    img = (srgb_encode(ref.exact) / 255.0).astype(np.float32)
    v = gate.evaluate(s, gate.Candidate(img, 4), ref, mode="exact", perceptual=False)
    assert v.diagnosis().step == "encoding" and "sRGB" in v.diagnosis().why


def test_the_shift_estimate_finds_a_half_pixel_and_a_zoom():
    y, x = np.mgrid[0:96, 0:128].astype(np.float64)
    pic = lambda dx, s=0.0: np.repeat((0.5 + 0.4 * np.sin((x - 63.5) * (1 + s) / 7 + dx / 7)
                                        * np.cos((y - 47.5) * (1 + s) / 9))[..., None], 3, -1)
    ref = pic(0.0)
    moved = evidence.shift(pic(0.5), ref, np.ones(ref.shape[:2], bool))
    assert abs(abs(moved["dx"]) - 0.5) < 0.05 and abs(moved["dy"]) < 0.05 and moved["explained"] > 0.9
    zoom = evidence.shift(pic(0.0, 0.004), ref, np.ones(ref.shape[:2], bool))
    assert abs(abs(zoom["scale"]) - 0.004) < 0.001


def _misdiagnosed(rows):
    problems = []
    for r in rows:
        if r["name"] in faults.UNSEEN:
            ok = not r["failing"]
        elif r["name"] in faults.MISNAMED:
            ok = r["got"] == faults.MISNAMED[r["name"]]
        else:
            ok = r["got"] == r["want"] and r["failing"]
        if not ok:
            problems.append((r["name"], r["want"], r["got"], r["headline"]))
    return problems


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory):
    """One on-demand reference cache for every fault of the table, shared by the xdist workers (the cache is
    safe under concurrency: test_external's xdist test)."""
    import os
    base = tmp_path_factory.getbasetemp()
    return (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "faults-cache"


@pytest.mark.exhaustive
@pytest.mark.parametrize("name", [f[0] for f in faults.FAULTS])
def test_every_planted_fault_is_diagnosed_as_its_step(name, tmp_path, shared_cache):
    """tests/faults.py's table through the documented route, one fault per test: each named as the step it
    breaks; those the gate cannot see (UNSEEN) pass every scene, those named wrongly today (MISNAMED) still
    get that step. ``python tests/faults.py OUT`` prints the whole table."""
    rows = faults.table(tmp_path, workers=1, only={name}, env={"WHITTED_CACHE": str(shared_cache)})
    assert len(rows) == 1
    problems = _misdiagnosed(rows)
    assert not problems, problems


@pytest.mark.slow
def test_a_sample_of_the_planted_faults_is_diagnosed_as_its_step(tmp_path):
    """The table's route in `make test`: faults.SAMPLE (the core in both modes, the example in exact mode,
    one of them held back) gated over every canonical scene, each named as its step. The whole table is
    `make test-all`'s."""
    assert {(f[1], f[3]) for f in faults.FAULTS if f[0] in faults.SAMPLE} == {
        ("core", "exact"), ("core", "statistical"), ("example", "exact")}
    assert faults.SAMPLE & faults.HELD_BACK
    rows = faults.table(tmp_path, only=faults.SAMPLE, env={"WHITTED_CACHE": str(tmp_path / "cache")})
    assert len(rows) == len(faults.SAMPLE)
    problems = _misdiagnosed(rows)
    assert not problems, problems


@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["centers", "jittered"])
def test_shadow_rays_past_the_light_are_the_shadow_step_and_leave_the_background_alone(pattern, tmp_path):
    """The worked example with shadow rays not limited to the light's distance fails only cornell_box (the
    ceiling beyond its light blocks it), headlined as the shadow step; its background, right, passes in both
    modes (in statistical mode a background pixel next to a wall once took the wall's jittered samples)."""
    from test_external import NUMPY, main_job
    r, results = main_job(tmp_path, NUMPY + " --fault shadow_unbounded", "--pattern", pattern,
                          scenes_=[ROOT / "scenes/canonical/cornell_box.toml", ROOT / "scenes/canonical/hard_shadow.toml"])
    assert r.returncode == 1
    cb, hs = results["scenes"]
    v = cb["verdicts"]["exact" if pattern == "centers" else "statistical"]
    assert not cb["passed"] and hs["passed"]
    assert v["diagnosis"]["step"] == "shadows" and results["diagnosis"]["step"] == "shadows"
    assert not any(c["region"] == "background" and not c["passed"] for c in v["checks"])
    assert r.stdout.lstrip().startswith("most likely wrong: shadow rays")


def test_light_brighter_by_other_causes_is_not_read_as_srgb():
    """sRGB decodes back to the reference itself; light made brighter by a fault (here by its distance
    squared, as a point light without its 1/r^2 falloff) only comes closer when decoded."""
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    ref = refs.load(s, kinds=("exact",)).exact.astype(np.float64)
    from scenes.images import srgb_encode
    y, x = np.mgrid[0:ref.shape[0], 0:ref.shape[1]]
    r2 = (1 + ((x - 128.0) ** 2 + (y - 40.0) ** 2) / 4000.0)[..., None]
    assert not evidence.encoding((ref * r2).astype(np.float32), ref)["srgb"]
    assert evidence.encoding((srgb_encode(ref) / 255.0).astype(np.float32), ref)["srgb"]


def test_outlines_name_the_kind_of_shape_whose_outline_fails():
    """Failing pixels on the background next to the rectangles, none next to the sphere: the rectangles'
    outlines (a rectangle too wide); the same next to the sphere: the sphere's."""
    from scipy import ndimage
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    aovs = refs.load(s, kinds=("exact",)).aovs
    k, pure = evidence._first_shape(aovs)
    kinds = np.array([sh.kind for sh in s.shapes])
    for kind in ("rectangle", "sphere"):
        of_kind = pure & (k >= 0) & (kinds[np.maximum(k, 0)] == kind)
        ring = ndimage.binary_dilation(of_kind, iterations=2) & pure & (k < 0)
        ol = evidence.outlines(s, aovs, ring)
        assert ol["share"] == 1.0
        other = next(o for n, o in ol["kinds"].items() if n != kind)
        # (a background pixel as near to the sphere as to the floor may go to either)
        assert ol["kinds"][kind]["failing_pixels"] >= 0.95 * ring.sum() and other["failing_pixels"] <= 0.05 * ring.sum(), ol
