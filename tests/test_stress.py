"""Stress scenes: where renderers usually break. What must hold is tested; what one renderer gets wrong
is recorded in reference/gate.toml as an expected difference, tested to still be there, and shown."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import scenes
import tracer
from reference import gate, store

ROOT = Path(__file__).resolve().parents[1]
STRESS = scenes.stress()


@pytest.mark.parametrize("path", STRESS, ids=lambda p: p.stem)
def test_every_stress_image_is_finite(path):
    s = scenes.load(path)
    r = tracer.render(s)
    assert np.isfinite(r.image).all() and np.isfinite(r.variance).all()
    assert r.stats["nonfinite_samples"] == 0


@pytest.mark.parametrize("name", ["scale_1e-4", "scale_1e4", "translated_1e5"])
def test_invariance_under_scale_and_translation(name):
    base = tracer.render(scenes.load(ROOT / "scenes/stress/scale_1.toml")).image
    other = tracer.render(scenes.load(ROOT / f"scenes/stress/{name}.toml")).image
    # Same scene, same rays up to rounding: every pixel matches to 1e-4 + 1e-3 relative but for a rare
    # edge-grazing sample, at most 0.1 % of the image (measured: none, with offsets of 1e-11 |p|).
    bad = (np.abs(other - base) > 1e-4 + 1e-3 * np.abs(base)).any(-1)
    assert bad.mean() <= 0.001, f"{name}: {bad.mean():.2%} of pixels differ from scale_1"


def test_light_inside_a_closed_sphere_lights_nothing_outside():
    s = scenes.load(ROOT / "scenes/stress/light_in_sphere.toml")
    r = tracer.render(s)
    # Pixels whose every sample hit a diffuse surface with the light facing it but blocked: all of them black.
    blocked = r.aovs["occluded"] == 1.0
    assert blocked.sum() > 5000 and (r.image[blocked] == 0).all()
    lit = (r.aovs["material"] == 0) & (r.image.max(-1) > 0)
    assert (r.aovs["occluded"][lit] < 1).all()  # any light seen comes from the background mixing in


def test_mirror_corridor_reaches_the_depth_limit_without_drift():
    s = scenes.load(ROOT / "scenes/stress/mirror_corridor.toml")
    r = tracer.render(s)
    assert r.stats["reflection_rays"] > 10 * s.camera.width * s.camera.height
    shallower = tracer.render(scenes.with_overrides(s, max_depth=40)).image
    assert not np.array_equal(shallower, r.image)  # rays really went 50 deep


def test_tangent_ray_counts_as_a_hit():
    s = scenes.load(ROOT / "scenes/stress/tangent_ray.toml")
    r = tracer.render(s)
    centre = r.aovs["shape_id"][s.camera.height // 2, s.camera.width // 2]
    assert centre == 0  # the ray touching the sphere at one point hits it (discriminant exactly 0)
    assert np.isfinite(r.image).all()


@pytest.mark.parametrize("path", STRESS, ids=lambda p: p.stem)
def test_stress_scene_against_mitsuba(path):
    """Gated like a canonical scene (exact mode); a documented expected difference must still show."""
    s = scenes.load(path)
    try:
        ref = store.load(s, kinds=("exact",))
    except store.MissingReference as exc:
        pytest.fail(str(exc), pytrace=False)
    r = tracer.render(s)
    v = gate.evaluate(s, gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs), ref, mode="exact",
                      perceptual=False)
    expected = gate.expected_difference(s.name)
    if expected:
        assert not v.passed, (f"{s.name} now agrees with Mitsuba: remove its expected_difference from "
                              f"reference/gate.toml ({expected})")
    else:
        assert v.passed, v.message()
