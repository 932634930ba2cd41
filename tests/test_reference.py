"""The Mitsuba side: each construct's translation against a closed form, the integrator's two
implementations against each other, and the store."""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import analytic
import scenes
from reference import gate, store, translate
from reference.render import render_whitted
from reference.variant import mitsuba

ROOT = Path(__file__).resolve().parents[1]


def mi_pixel(text, spp=1, y=None, x=None):
    s = scenes.loads(text)
    img = render_whitted(s, spp=spp).image
    return img if y is None else img[y, x]


def test_lit_plane_pixel_matches_closed_form(mi_variant):
    light, I = np.array([0.3, 2.0, -0.2]), 10.0
    s = scenes.loads(analytic.lit_plane(light=tuple(light), intensity=I, albedo=0.5))
    img = render_whitted(s, spp=1).image
    from test_tracer import camera_dirs
    eye = np.array(s.camera.eye)
    d = camera_dirs(s)
    p = eye + d * (-eye[1] / d[..., 1])[..., None]
    to = light - p
    r2 = (to ** 2).sum(-1)
    expected = 0.5 / math.pi * I * (to[..., 1] / np.sqrt(r2)) / r2
    np.testing.assert_allclose(img[..., 0], expected, rtol=2e-5)  # float32


def test_directional_light_matches_closed_form(mi_variant):
    np.testing.assert_allclose(mi_pixel(analytic.sun_plane()), analytic.sun_plane_radiance(), rtol=2e-5)


def test_closed_sphere_is_half_everywhere(mi_variant):
    np.testing.assert_allclose(mi_pixel(analytic.closed_sphere(), spp=4), 0.5, atol=2e-6)


def test_fresnel_weights_at_normal_incidence(mi_variant):
    assert mi_pixel(analytic.fresnel_reflection(1.5), 1, 1, 1)[0] == pytest.approx(0.04, rel=1e-5)
    assert mi_pixel(analytic.fresnel_transmission(1.5), 1, 1, 1)[0] == pytest.approx(0.96 / 2.25, rel=1e-5)
    # The scene's IORs are used, never Mitsuba's defaults (bk7 1.5046 over air 1.000277).
    assert mi_pixel(analytic.fresnel_reflection(2.4), 1, 1, 1)[0] == pytest.approx(analytic.normal_fresnel(2.4), rel=1e-5)


def test_total_internal_reflection_past_the_critical_angle(mi_variant):
    critical = math.degrees(math.asin(1 / 1.5))
    assert mi_pixel(analytic.inside_glass(critical - 1.0), 1, 0, 0)[0] > 0.1
    assert mi_pixel(analytic.inside_glass(critical + 1.0), 1, 0, 0)[0] == 0.0


def test_corner_pixel_direction(mi_variant):
    mi = mitsuba()
    s = scenes.load(ROOT / "scenes/canonical/whitted_1980.toml")
    mis = translate.load(s, pattern="centers", spp=1)
    sensor = mis.sensors()[0]
    w, h = s.camera.width, s.camera.height
    from test_tracer import camera_dirs
    expected = camera_dirs(s)
    for py, px in ((0, 0), (h - 1, w - 1), (0, w - 1), (h // 2, w // 3)):
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f((px + 0.5) / w, (py + 0.5) / h), mi.Point2f(0.5))
        d = np.array(ray.d).ravel()
        np.testing.assert_allclose(d, expected[py, px], atol=2e-6)


def test_checkerboard_and_rectangle_orientation_match_the_spec(mi_variant):
    # albedo0 at the rectangle's (-u, -v) corner square; squares `square` wide along u and along v.
    text = analytic.lit_plane(width=40, height=30).replace(
        '[materials.floor]\ntype = "diffuse"\nalbedo = [0.5, 0.5, 0.5]',
        '[materials.floor]\ntype = "checker"\nalbedo0 = [0.9, 0.9, 0.9]\nalbedo1 = [0.1, 0.1, 0.1]\nsquare = 0.3')
    text = text.replace("size = [100.0, 100.0]", "size = [3.0, 2.1]").replace("u_axis = [1.0, 0.0, 0.0]",
                                                                           "u_axis = [1.0, 0.0, 0.3]")
    import tracer
    s = scenes.loads(text)
    a = tracer.render(s).image
    b = render_whitted(s).image
    assert (np.abs(a - b).max(-1) < 1e-4).mean() > 0.97  # only squares' edges may fall either way


def test_untranslatable_constructs_are_errors(mi_variant):
    s = scenes.loads(analytic.closed_sphere())
    bad = dataclasses.replace(s, render=dataclasses.replace(s.render, pattern="sobol"))
    with pytest.raises(translate.TranslationError):
        translate.scene_dict(bad, pattern="sobol", spp=1)
    with pytest.raises(translate.TranslationError, match="square"):
        translate.sampler_dict("centers", 8)


@pytest.mark.slow  # two Mitsuba programs
def test_scalar_and_vectorised_integrators_agree(mi_variant, tmp_path):
    # The image, the region AOVs and the components: the two implementations of the integrator.
    if not mi_variant.variant.startswith(("llvm", "cuda")):
        pytest.skip("no vectorised Mitsuba variant on this machine (needs LLVM 16+); nothing to compare")
    code = (
        "import os, sys, dataclasses, numpy as np\n"
        "os.environ['WHITTED_MI_VARIANT'] = sys.argv[1]\n"
        "import scenes\n"
        "from reference.render import render_whitted\n"
        "out = []\n"
        "for n in ('cornell_box', 'glass_prism', 'two_lights', 'whitted_1980'):\n"
        "    s = scenes.load(f'scenes/canonical/{n}.toml')\n"
        "    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=40, height=30))\n"
        "    m = render_whitted(s, spp=1)\n"
        "    out.append(np.concatenate([m.image, np.stack(list(m.aovs.values()), -1), *m.components.values()],\n"
        "                              -1).ravel())\n"
        "np.save(sys.argv[2], np.concatenate(out))\n")
    res = {}
    for v in ("scalar_rgb", mi_variant.variant):
        p = tmp_path / f"{v}.npy"
        r = subprocess.run([sys.executable, "-c", code, v, str(p)], cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-3000:]
        res[v] = np.load(p)
    d = np.abs(res["scalar_rgb"] - res[mi_variant.variant])
    # Identical but for samples landing exactly on an edge shared by two shapes (float rounding differs).
    assert (d > 1e-5).mean() < 0.01
    assert np.median(d) < 1e-7


@pytest.mark.parametrize("path", scenes.canonical(), ids=lambda p: p.stem)
def test_every_canonical_scene_has_a_fresh_reference(path):
    s = scenes.load(path)
    st = store.status(s)
    assert st.state == "fresh", f"{st.key}: {st.state} ({st.why}); run: python -m reference update {path}"
    meta = store.read_meta(s)
    for k in ("mitsuba", "drjit", "variant", "scene_digest", "integrator_version", "translator_version", "created"):
        assert meta.get(k) is not None, k
    assert meta["images"]["converged"]["spp"] >= 1024 and meta["images"]["exact"]["pattern"] == "centers"


@pytest.mark.parametrize("path", scenes.canonical() + scenes.stress(), ids=lambda p: p.stem)
def test_every_stored_conditioning_mask_is_within_its_cap(path):
    """The mask's size is a property of the reference (what exact mode cannot test): held to gate.toml's cap
    here, where references are made, and never failed against a tracer."""
    s = scenes.load(path)
    if gate.expected_difference(s.name):
        pytest.skip("a documented breakdown of Mitsuba (gate.toml): its offsets decide most pixels there")
    cond = store.load(s, kinds=("exact",)).conditioning
    cap = gate.thresholds(s.name, "exact")["max_ill_conditioned_fraction"]
    assert cond.ill.mean() <= cap, f"{s.name}: {cond.ill.mean():.2%} of the image is ill-conditioned, cap {cap:.0%}"
    # the range a correct tracer may give holds the reference itself, and is wider than the tolerance only in the mask
    for p in cond.below:
        assert (cond.below[p] <= 0).all() and (cond.above[p] >= 0).all(), p
    # what statistical mode leaves out (the choices' pixels and the converged reference's near-surface map)
    if path in scenes.canonical():
        ref = store.load(s)
        out = cond.offset | cond.cutoff | (ref.converged_near > 0)
        cap = gate.thresholds(s.name, "statistical")["max_left_out_fraction"]
        assert out.mean() <= cap, f"{s.name}: statistical mode leaves out {out.mean():.2%} of the image, cap {cap:.0%}"


def test_the_near_map_marks_rays_that_a_t_min_along_the_ray_skips(mi_variant):
    """glass_prism's pixel (126, 93): one of its sub-pixel points has an internal ray that meets the next face
    of the prism at t = 9.3e-5, and with a t_min of 1e-3 along the ray it leaves the prism instead. The near
    AOV marks that pixel, and only pixels with secondary rays."""
    from reference import integrator
    from reference.raytree import ray_trees
    s = scenes.load(ROOT / "scenes/canonical/glass_prism.toml")
    point = (126.875, 93.375)
    tree, skipped = ray_trees(s, [point]), ray_trees(s, [point], ray_start=("ray", 1e-3))
    assert min(n["t"] for n in tree[0]["nodes"] if n["depth"] > 0 and n["t"] > 0) < 1e-3
    assert abs(tree[0]["value"][2] - skipped[0]["value"][2]) > 1e-4  # it matters
    r = render_whitted(s, spp=16, pattern="centers")
    near = r.aovs["near"]
    assert near[93, 126] > 0 and near.max() <= 1
    assert ((r.aovs["refl"] + r.aovs["refr"])[near > 0] > 0).all()  # only where secondary rays are
    assert integrator.near_t(s) == (1e-3, 1e-4)


def test_the_cutoff_probe_brackets_every_cutoff(mi_variant):
    """Light below a pruned branch is non-negative, so a cutoff between 0 and MIN_WEIGHT gives a value between
    the reference's and the no-cutoff render's: cornell_box's glass, where the cutoff moves pixels most."""
    from reference import integrator
    s = scenes.load(ROOT / "scenes/canonical/cornell_box.toml")
    ref = store.load(s, kinds=("exact",))
    none = render_whitted(s, min_weight=0.0).image.astype(np.float64)
    mid = render_whitted(s, min_weight=integrator.MIN_WEIGHT / 10).image.astype(np.float64)
    # The bracket is a property of one machine's renders: the stored image was made on another CPU, and a
    # few of cornell_box's ill-conditioned pixels (0.03 % here, on an AMD EPYC) differ from a fresh render
    # by up to 0.11 there, so the fresh render at the default cutoff is the base.
    base = render_whitted(s).image.astype(np.float64)
    lo, hi = np.minimum(base, none), np.maximum(base, none)
    assert ((mid >= lo - 1e-6 * (1 + lo)) & (mid <= hi + 1e-6 * (1 + hi))).all()
    assert (none >= base - 1e-6 * (1 + base)).all()  # more of the tree is never less light
    # The stored mask brackets the cutoff's moves: no-cutoff pixels leave the stored ranges only where this
    # machine's own default render does (1 pixel of cornell_box on the EPYC, none where it was made).
    stored = ref.exact.astype(np.float64)
    machine = ref.conditioning.outside("image", base, stored, 1e-4, 1e-3)
    assert ref.conditioning.cutoff.sum() > 0 and machine.mean() < 1e-3
    assert not (ref.conditioning.outside("image", none, stored, 1e-4, 1e-3) & ~machine).any()


@pytest.mark.parametrize("name", ["glass_sphere", "cornell_box", "directional_sun"])
def test_fresh_mitsuba_render_agrees_with_stored_converged(name, mi_variant):
    """Catches a stale store or a translation change: a new low-spp Mitsuba image is tested against the
    stored converged reference (z-test with the reference's own variance)."""
    s = scenes.load(ROOT / f"scenes/canonical/{name}.toml")
    ref = store.load(s)
    m = render_whitted(s, spp=16, pattern="jittered", seed=4242)
    v = gate.evaluate(s, gate.Candidate(m.image, 16, "jittered", None, label="mitsuba"), ref, mode="statistical",
                      perceptual=False)
    assert v.passed, v.message()


def test_a_changed_scene_is_reported_stale(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "STORE", tmp_path / "images")
    src = ROOT / "scenes/canonical/hard_shadow.toml"
    s = scenes.load(src)
    shutil.copytree(ROOT / "reference/images/canonical/hard_shadow", tmp_path / "images/canonical/hard_shadow")
    assert store.status(s).state == "fresh"
    changed = dataclasses.replace(s, digest="0" * 64)
    st = store.status(changed)
    assert st.state == "stale" and "scene changed" in st.why
    with pytest.raises(store.MissingReference, match="python -m reference update"):
        store.load(changed)


def test_interrupted_update_keeps_the_old_reference(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "STORE", tmp_path / "images")
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    d = tmp_path / "images/canonical/hard_shadow"
    shutil.copytree(ROOT / "reference/images/canonical/hard_shadow", d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(store, "render_converged", interrupted)
    with pytest.raises(KeyboardInterrupt):
        store.update(s)  # the exact image is rewritten, then Ctrl-C during the converged passes
    assert store.status(s).state == "fresh"  # the same scene: the rewritten exact image is as valid
    assert {p.name for p in d.iterdir()} == set(before)  # no temporary files left behind
    conv = json.loads(before["meta.json"])["images"]["converged"]["file"]
    assert (d / conv).read_bytes() == before[conv]
    assert json.loads((d / "meta.json").read_text()) == json.loads(before["meta.json"])
    assert store.load(s).exact.shape == (192, 256, 3)


@pytest.mark.slow
def test_update_refuses_to_overwrite_fresh_references():
    r = subprocess.run([sys.executable, "-m", "reference", "update", "scenes/canonical/hard_shadow.toml"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "fresh, kept" in r.stdout
    r = subprocess.run([sys.executable, "-m", "reference", "status"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout


def test_path_integrator_renders_on_request(mi_variant):
    from reference.render import render_path
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    p = render_path(s, spp=16)
    w = render_whitted(s)
    assert p.image.shape == w.image.shape and np.isfinite(p.image).all()
    # Indirect light: the path tracer is brighter, most of all inside the shadow.
    assert p.image.mean() > w.image.mean()


# ---- the conditioning mask, sample by sample -------------------------------------------------------------

def test_two_samples_that_jump_apart_under_one_offset_leave_their_pixel_ill_conditioned(mi_variant):
    """whitted_1980 (84, 83): at Mitsuba's offsets x 10 one sample jumps by +3.52e-3 in green and another by
    -3.59e-3, and the pixel's sum moves by 4e-5 (under the tolerance); at x 6 to 8 only the first has jumped.
    A per-pixel probe saw nothing there, and a tracer with an offset of 1e-3 x max(1, |p|) failed the pixel.
    Sample by sample the pixel is ill-conditioned, and its range (the sum of its samples' ranges) holds the
    value at x 7."""
    s = scenes.load(ROOT / "scenes/canonical/whitted_1980.toml")
    ref = store.load(s, kinds=("exact",))
    c = ref.conditioning
    x, y = 84, 83
    assert c.ill[y, x] and c.offset[y, x]
    seven = render_whitted(s, ray_start=("mitsuba", 7.0)).image[y, x].astype(np.float64)
    d = seven - ref.exact[y, x]
    assert d[1] > 3e-3  # the jump itself, far beyond the tolerance (1.5e-4)
    tol = 1e-4 + 1e-3 * np.abs(ref.exact[y, x])
    assert (d >= c.below["image"][y, x] - tol).all() and (d <= c.above["image"][y, x] + tol).all()


def test_a_pixel_that_moves_in_proportion_to_the_offset_is_judged_in_its_range_not_masked(mi_variant):
    """cornell_box's smooth pixels (a mirror or glass showing a gradient) are not ill-conditioned: the value
    an offset between the probed ones gives (Mitsuba's x 3) lies in each one's range, and a value moved twice
    as far as the range reaches fails the gate as a well-conditioned mismatch."""
    s = scenes.load(ROOT / "scenes/canonical/cornell_box.toml")
    ref = store.load(s, kinds=("exact",))
    c = ref.conditioning
    smooth = c.smooth & ~c.ill
    assert smooth.mean() > 0.02  # most of what the old mask covered there
    three = render_whitted(s, ray_start=("mitsuba", 3.0)).image.astype(np.float64)
    assert not c.outside("image", three, ref.exact, 1e-4, 1e-3)[smooth].any()
    ys, xs = np.nonzero(smooth & (np.abs(c.above["image"]).max(-1) + np.abs(c.below["image"]).max(-1) > 5e-4))
    y, x = ys[0], xs[0]
    wrong = ref.exact.copy()
    span = np.maximum(-c.below["image"][y, x], c.above["image"][y, x])
    wrong[y, x] = ref.exact[y, x] + 2 * span + 2 * (1e-4 + 1e-3 * np.abs(ref.exact[y, x]))
    v = gate.evaluate(s, gate.Candidate(image=wrong), ref, mode="exact")
    assert not v.passed and v.summary["mismatched_well_conditioned"] == 1
    assert any(ch.metric == "mismatch_fraction" and ch.region == "image" and not ch.passed for ch in v.checks)
