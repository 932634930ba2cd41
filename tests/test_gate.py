"""The gate over every canonical scene, and the proof that it fails on wrong images.

The tracer under test is the built-in one; another program is gated by the package's plugin
(``pytest --whitted-tracer-cmd``, reports/plugin.py).
On failure the message names the scene, region, metric, value and threshold, and the artifacts
(candidate, reference, difference and failing-pixel maps, EXR and PNG) are in out/gate/<scene>/<mode>/.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import refs
import scenes
import tracer
from reference import gate, store
from scenes.images import srgb_encode

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "gate"
CANONICAL = scenes.canonical()


@pytest.fixture(scope="module", autouse=True)
def fresh_references(update_references):
    if update_references:
        from reference.__main__ import main
        assert main(["update", *map(str, CANONICAL)]) == 0


def load_reference(scene):
    try:
        return refs.load(scene)
    except store.MissingReference as exc:
        pytest.fail(str(exc), pytrace=False)  # a missing baseline fails, never skips


def builtin_candidate(scene, mode, *, seed=0, faults=0):
    if mode == "exact":
        r = tracer.render(scene, faults=faults)
    else:
        r = tracer.render(scene, spp=gate.thresholds(scene.name, mode)["spp"], pattern="jittered", seed=seed,
                          faults=faults)
    return gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs, r.stats["seconds"],
                          r.stats["rays_per_second"], components=r.components,
                          component_variance=r.component_variance)


def check(scene, candidate, mode, artifacts=True):
    ref = load_reference(scene)
    return gate.evaluate(scene, candidate, ref, mode=mode, artifacts_dir=OUT / scene.name / mode if artifacts else None,
                         artifacts_when="failing", perceptual=False)


@pytest.mark.parametrize("mode", ["exact", "statistical"])
@pytest.mark.parametrize("path", CANONICAL, ids=lambda p: p.stem)
def test_gate(path, mode):
    scene = scenes.load(path)
    v = check(scene, builtin_candidate(scene, mode), mode)
    assert v.passed, v.message()
    assert v.summary["evidence"] is None  # gathered for the diagnosis of a failing verdict only


def _with_glass_ior(scene, ior):
    mats = {k: (dataclasses.replace(m, ior_inside=ior) if m.kind == "glass" else m) for k, m in scene.materials.items()}
    return dataclasses.replace(scene, materials=mats)


def _half_pixel_shift(scene):
    c = scene.camera
    eye, at = np.array(c.eye), np.array(c.look_at)
    f = at - eye
    dist = np.linalg.norm(f)
    r = np.cross(f / dist, c.up)
    r /= np.linalg.norm(r)
    pixel = 2 * math.tan(math.radians(c.fov_y) / 2) / c.height * dist  # one pixel at the look-at distance
    return dataclasses.replace(scene, camera=dataclasses.replace(c, look_at=tuple(at + r * 0.5 * pixel)))


def _shift_region(cand, ref, region):
    from reference.regions import regions
    m = regions(ref.aovs)[region]
    img = cand.image.copy()
    img[m] = np.roll(cand.image, 1, axis=1)[m]
    return dataclasses.replace(cand, image=img)


def _srgb_twice(cand, ref):
    once = srgb_encode(cand.image) / 255.0
    twice = srgb_encode(once) / 255.0
    return dataclasses.replace(cand, image=twice.astype(np.float32))


# name, scene, how to make the wrong candidate, the region whose failure must be named
FAULTS = [
    ("ior_1.33_instead_of_1.5", "glass_sphere", lambda s, m, ref: builtin_candidate(_with_glass_ior(s, 1.33), m), "refraction"),
    ("shadows_removed", "hard_shadow", lambda s, m, ref: builtin_candidate(s, m, faults=tracer.FAULTS["no_shadows"]), "shadow"),
    ("shadows_removed_two_lights", "two_lights", lambda s, m, ref: builtin_candidate(s, m, faults=tracer.FAULTS["no_shadows"]), "shadow"),
    ("reflection_shifted_one_pixel", "mirror_sphere", lambda s, m, ref: _shift_region(builtin_candidate(s, m), ref, "reflection"), "reflection"),
    ("fresnel_constant", "glass_sphere", lambda s, m, ref: builtin_candidate(s, m, faults=tracer.FAULTS["constant_fresnel"]), "refraction"),
    ("srgb_applied_twice", "directional_sun", lambda s, m, ref: _srgb_twice(builtin_candidate(s, m), ref), "lit_diffuse"),
    # A camera shift moves everything: it must fail in several regions, whichever they are.
    ("half_pixel_camera_shift", "whitted_1980", lambda s, m, ref: builtin_candidate(_half_pixel_shift(s), m), None),
    ("max_depth_one_too_small", "facing_mirrors", lambda s, m, ref: builtin_candidate(scenes.with_overrides(s, max_depth=s.render.max_depth - 1), m), "reflection"),
]


@pytest.mark.parametrize("mode", ["exact", "statistical"])
@pytest.mark.parametrize("name,scene_name,make,region", FAULTS, ids=[f[0] for f in FAULTS])
def test_gate_fails_on_a_planted_fault_and_names_the_region(name, scene_name, make, region, mode):
    scene = scenes.load(ROOT / f"scenes/canonical/{scene_name}.toml")
    ref = load_reference(scene)
    v = gate.evaluate(scene, make(scene, mode, ref), ref, mode=mode, perceptual=False)
    assert not v.passed, f"{name}: the gate passed a wrong image\n{v.message()}"
    failed = {c.region for c in v.failures}
    if region is None:
        # Several regions in exact mode. In statistical mode the camera shift fails lit_diffuse alone since the
        # background stopped holding the pixels next to a surface (their jittered samples see it, shifted or not).
        want = 2 if mode == "exact" else 1
        assert len(failed) >= want, f"{name}: expected several regions to fail, got {sorted(failed)}\n{v.message()}"
        region = sorted(failed)[0]
    assert region in failed, f"{name}: expected the {region} region to fail, got {sorted(failed)}\n{v.message()}"
    msg = v.message()
    assert scene_name in msg and region in msg and "FAIL" in msg
    ev = v.summary["evidence"]  # the diagnosis' facts, gathered because it fails
    assert region in ev["regions"] or region.split()[0] in ev["components"], sorted(ev["regions"])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 22, 33, 44, 55])
@pytest.mark.parametrize("path", CANONICAL, ids=lambda p: p.stem)
def test_no_false_alarms_in_statistical_mode(path, seed):
    scene = scenes.load(path)
    v = check(scene, builtin_candidate(scene, "statistical", seed=seed), "statistical", artifacts=False)
    assert v.passed, v.message()


def test_failure_writes_artifacts_and_a_useful_message(tmp_path):
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    ref = load_reference(scene)
    cand = builtin_candidate(scene, "exact", faults=tracer.FAULTS["no_shadows"])
    v = gate.evaluate(scene, cand, ref, mode="exact", artifacts_dir=tmp_path)
    for key in ("candidate_exr", "reference_exr", "diff_exr", "fail_exr", "candidate_png", "diff_png", "fail_png",
                "flip_png", "regions_png"):
        assert Path(v.artifacts[key]).stat().st_size > 0, key
    msg = v.message()
    assert "hard_shadow (exact): FAILED" in msg and "shadow: mismatch_fraction" in msg and str(tmp_path) in msg
    d = v.to_dict()
    import json
    json.dumps(d)  # plain data
    assert d["passed"] is False and d["worst"]["region"] == "direct component"  # the effect whose light is wrong
    assert "light that is wrong: direct component" in msg
    # only when failing: the same failure writes them, a passing image writes nothing
    v = gate.evaluate(scene, cand, ref, mode="exact", artifacts_dir=tmp_path / "f", artifacts_when="failing")
    assert Path(v.artifacts["fail_png"]).is_file()
    v = gate.evaluate(scene, builtin_candidate(scene, "exact"), ref, mode="exact", artifacts_dir=tmp_path / "p",
                      artifacts_when="failing")
    assert v.passed and not v.artifacts and not (tmp_path / "p").exists()
    with pytest.raises(ValueError, match="artifacts_when must be"):
        gate.evaluate(scene, cand, ref, mode="exact", artifacts_dir=tmp_path, artifacts_when="sometimes")


@pytest.mark.parametrize("mode", ["exact", "statistical"])
def test_the_verdict_without_perceptual_metrics_is_the_same_verdict(mode, tmp_path):
    """perceptual=False leaves SSIM and FLIP out of the regions' metrics and changes nothing else: every check,
    the evidence and the diagnosis' inputs are the same; artifacts still include the FLIP map."""
    scene = scenes.load(ROOT / "scenes/canonical/glass_sphere.toml")
    ref = load_reference(scene)
    cand = builtin_candidate(scene, mode, faults=tracer.FAULTS["constant_fresnel"])
    full = gate.evaluate(scene, cand, ref, mode=mode).to_dict()
    lean = gate.evaluate(scene, cand, ref, mode=mode, perceptual=False, artifacts_dir=tmp_path).to_dict()
    assert not full["passed"] and full["checks"] == lean["checks"] and full["summary"] == lean["summary"]
    for name, region in full["regions"].items():
        assert "ssim" in region["metrics"] and "flip" in region["metrics"]
        assert lean["regions"][name]["metrics"] == {k: v for k, v in region["metrics"].items() if k not in ("ssim", "flip")}
    assert Path(lean["artifacts"]["flip_png"]).stat().st_size > 0


def test_gate_refuses_a_nan_image():
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    ref = load_reference(scene)
    cand = builtin_candidate(scene, "exact")
    cand.image[5, 7] = np.nan
    from reference.metrics import MetricInputError
    with pytest.raises(MetricInputError, match="hard_shadow tracer image has 1 non-finite pixels"):
        gate.evaluate(scene, cand, ref, mode="exact")


