"""Why a pixel fails: the image's components and both renderers' ray trees.

- Components (direct, via reflection, via refraction) add up to the image in both renderers, and the gate
  compares each one: a planted fault fails the component whose light it breaks, and only that one where
  the fault touches one effect.
- The ray trees are recorded by the code that renders, and their radiance is the rendered sample value.
- ``python -m reports explain`` marks the first node where the trees part: for a pixel the gate names as
  failing, the node of the planted fault (its kind and depth).
"""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import refs
import scenes
import tracer
from reference import gate
from reports.explain import explain, explain_many

ROOT = Path(__file__).resolve().parents[1]
F = tracer.FAULTS


def load(name, kind="canonical"):
    return scenes.load(ROOT / f"scenes/{kind}/{name}.toml")


def candidate(scene, mode, faults=0, seed=0):
    if mode == "exact":
        r = tracer.render(scene, faults=faults)
    else:
        r = tracer.render(scene, spp=gate.thresholds(scene.name, mode)["spp"], pattern="jittered", seed=seed,
                          faults=faults)
    return gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs, components=r.components,
                          component_variance=r.component_variance)


def with_ior(scene, ior):
    mats = {k: (dataclasses.replace(m, ior_inside=ior) if m.kind == "glass" else m) for k, m in scene.materials.items()}
    return dataclasses.replace(scene, materials=mats)


# ---- components ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["glass_sphere", "whitted_1980", "facing_mirrors", "hard_shadow"])
def test_components_add_up_to_the_image_in_both_renderers(name):
    s = load(name)
    r = tracer.render(s)
    ref = refs.load(s)
    for label, image, comps in (("tracer", r.image, r.components), ("reference exact", ref.exact, ref.components),
                                ("reference converged", ref.converged, ref.converged_components)):
        assert set(comps) == set(tracer.COMPONENTS), label
        total = sum(comps[c].astype(np.float64) for c in tracer.COMPONENTS)
        assert np.abs(total - image).max() <= 1e-6 * max(1.0, float(np.abs(image).max())), label
        assert all((comps[c] >= 0).all() for c in comps), label
    # and each has light where the scene's effects are
    has = {c: bool(r.components[c].any()) for c in tracer.COMPONENTS}
    glass = any(m.kind == "glass" for m in s.materials.values())
    specular = any(m.kind in ("glass", "mirror") for m in s.materials.values())
    assert has == {"direct": True, "reflection": specular, "refraction": glass}


def test_the_split_follows_the_first_specular_event():
    # A camera ray onto glass: its reflected subtree is 'reflection', its refracted one 'refraction', and
    # the glass hit adds nothing of its own ('direct' is black there).
    s = load("glass_sphere")
    r = tracer.render(s, spp=1)
    t = tracer.ray_tree(s, 128, 96, spp=1)
    assert t["nodes"][0]["status"] == "specular" and t["nodes"][0]["material_kind"] == "glass"
    kids = {n["kind"]: n for n in t["nodes"] if n["parent"] == 0}
    for comp, kind in (("reflection", "reflected"), ("refraction", "refracted")):
        want = np.asarray(kids[kind]["factor"]) * np.asarray(kids[kind]["radiance"])
        np.testing.assert_allclose(r.components[comp][96, 128], want, rtol=1e-6)
    assert r.components["direct"][96, 128].max() == 0.0


def test_components_stay_bit_identical_across_thread_counts():
    s = load("whitted_1980")
    a, b = tracer.render(s, threads=1), tracer.render(s, threads=3)
    for c in tracer.COMPONENTS:
        assert np.array_equal(a.components[c], b.components[c])
        assert np.array_equal(a.component_variance[c], b.component_variance[c])


# Planted faults: the scene, how to make the tracer wrong, the components that must fail (exactly these),
# the one that must fail worst, and the node explain must mark first (kind, depth) for the gate's worst pixel.
FAULTS = [
    ("snell_inverted", "glass_sphere", dict(faults=F["snell_inverted"]), {"refraction"}, "refraction", ("refracted", 1)),
    ("reflection_tilt", "mirror_sphere", dict(faults=F["reflection_tilt"]), {"reflection"}, "reflection", ("reflected", 1)),
    ("no_shadows", "hard_shadow", dict(faults=F["no_shadows"]), {"direct"}, "direct", ("shadow", 1)),
    ("shadow_no_offset", "two_lights", dict(faults=F["shadow_no_offset"]), {"direct"}, "direct", ("shadow", 1)),
    ("constant_fresnel", "glass_sphere", dict(faults=F["constant_fresnel"]), {"reflection", "refraction"},
     "reflection", ("camera", 0)),
    ("ior_1.33", "glass_sphere", dict(edit=lambda s: with_ior(s, 1.33)), {"reflection", "refraction"}, "refraction",
     ("camera", 0)),
    ("max_depth_one_too_small", "facing_mirrors",
     dict(edit=lambda s: scenes.with_overrides(s, max_depth=s.render.max_depth - 1)), {"reflection"}, "reflection", None),
]
IDS = [f[0] for f in FAULTS]


def _planted(scene_name, how, mode):
    s = load(scene_name)
    ts = how["edit"](s) if "edit" in how else s
    return s, ts, candidate(ts, mode, faults=how.get("faults", 0))


@pytest.mark.parametrize("mode", ["exact", "statistical"])
@pytest.mark.parametrize("name,scene_name,how,failing,worst,node", FAULTS, ids=IDS)
def test_a_planted_fault_fails_the_component_whose_light_it_breaks(name, scene_name, how, failing, worst, node, mode):
    s, _, cand = _planted(scene_name, how, mode)
    v = gate.evaluate(s, cand, refs.load(s), mode=mode, perceptual=False)
    assert not v.passed
    got = {c.component for c in v.failures if c.component}
    assert got == failing, f"{name}: components failing {sorted(got)}, expected {sorted(failing)}\n{v.message()}"
    # the one whose light is most wrong, by the gate's own measure in that mode
    key = "relative_mse"
    assert max(v.components, key=lambda c: v.components[c]["metrics"][key]) == worst
    assert v.worst.component in failing  # the headline names an effect, not just a region
    assert f"{v.worst.component} component" in v.message()


def test_a_correct_tracer_passes_every_component_check():
    for name in ("glass_sphere", "whitted_1980", "facing_mirrors"):
        s = load(name)
        for mode in ("exact", "statistical"):
            v = gate.evaluate(s, candidate(s, mode), refs.load(s), mode=mode, perceptual=False)
            comp = [c for c in v.checks if c.component]
            assert comp and all(c.passed for c in comp), v.message()


def test_components_that_do_not_add_up_fail_the_gate():
    s = load("glass_sphere")
    cand = candidate(s, "exact")
    cand.components = dict(cand.components, direct=cand.components["direct"] * 1.5 + 0.01)
    v = gate.evaluate(s, cand, refs.load(s), mode="exact", perceptual=False)
    assert not v.passed
    names = {(c.region, c.metric) for c in v.failures}
    assert ("image", "component_sum_mismatch_fraction") in names and ("direct component", "mismatch_fraction") in names


def test_a_component_with_nan_is_refused_with_one_line():
    s = load("glass_sphere")
    cand = candidate(s, "exact")
    cand.components["refraction"][3, 4, 1] = np.nan
    from reference.metrics import MetricInputError
    with pytest.raises(MetricInputError, match="refraction component has 1 non-finite pixels"):
        gate.evaluate(s, cand, refs.load(s), mode="exact")


# ---- the recorded trees are what renders -------------------------------------------------------------------

def test_the_tracers_recorded_radiance_is_the_rendered_sample_value():
    rng = np.random.default_rng(5)
    for name in ("whitted_1980", "cornell_box", "mesh_knot"):
        s = load(name)
        r1 = tracer.render(s, spp=1)
        for x, y in rng.integers(0, [s.camera.width, s.camera.height], size=(12, 2)):
            t = tracer.ray_tree(s, int(x), int(y), spp=1)
            assert np.array_equal(np.float32(t["value"]), r1.image[y, x]), (name, x, y)
            np.testing.assert_allclose(t["nodes"][0]["radiance"], t["value"], rtol=1e-12, atol=1e-15)
        # every sample of a jittered pixel, averaged as the render averages them
        rj = tracer.render(s, spp=4, pattern="jittered", seed=9)
        x, y = s.camera.width // 2, s.camera.height // 2
        vals = [tracer.ray_tree(s, x, y, sample=i, spp=4, pattern="jittered", seed=9)["value"] for i in range(4)]
        assert np.allclose(np.float32(np.sum(vals, 0) / 4), rj.image[y, x], rtol=1e-6, atol=1e-7)


def test_the_references_recorded_radiance_is_its_rendered_value():
    from reference.raytree import ray_trees
    for name in ("whitted_1980", "cornell_box", "glass_sphere"):
        s = load(name)
        ref = refs.load(s)
        k = 2  # the stored exact reference: 2 x 2 centres per pixel
        assert s.render.spp == k * k
        rng = np.random.default_rng(3)
        pix = [(int(x), int(y)) for x, y in rng.integers(0, [s.camera.width, s.camera.height], size=(10, 2))
               if not ref.conditioning.ill[y, x]]
        pts = [(x + (i % k + 0.5) / k, y + (i // k + 0.5) / k) for x, y in pix for i in range(k * k)]
        trees = ray_trees(s, pts)
        for j, (x, y) in enumerate(pix):
            vals = np.array([trees[j * 4 + i]["value"] for i in range(4)])
            roots = np.array([trees[j * 4 + i]["nodes"][0]["radiance"] for i in range(4)])
            np.testing.assert_allclose(roots, vals, rtol=1e-6, atol=1e-7)
            # the scalar walk against the llvm render of the same four points (float32 both)
            np.testing.assert_allclose(vals.mean(0), ref.exact[y, x], rtol=1e-5, atol=1e-6, err_msg=f"{name} {x},{y}")


def test_a_correct_tracer_and_the_reference_have_the_same_tree():
    for name, px in (("glass_sphere", (128, 96)), ("whitted_1980", (100, 80)), ("two_lights", (128, 150))):
        e = explain(load(name), *px, sample=0)
        assert e["first_divergence"] is None, (name, e["first_divergence"])
        assert len(e["tracer"]["nodes"]) == len(e["reference"]["nodes"]) > 1


@pytest.mark.parametrize("name,scene_name,how,failing,worst,node", FAULTS, ids=IDS)
def test_explain_marks_the_faults_node_on_a_pixel_the_gate_names(name, scene_name, how, failing, worst, node):
    s, ts, cand = _planted(scene_name, how, "exact")
    v = gate.evaluate(s, cand, refs.load(s), mode="exact", perceptual=False)
    pixels = v.worst_pixels[gate.component_region(worst)]
    assert pixels, v.message()
    e = explain(s, *pixels[0], sample=None, faults=how.get("faults", 0), tracer_scene=ts)
    fd = e["first_divergence"]
    assert fd is not None, f"{name}: the trees agree at {pixels[0]}"
    if node is None:  # the depth limit: the tracer stops one level early, where the reference goes on
        node = ("reflected", s.render.max_depth - 1)
        assert fd["what"] == "status" and "depth limit" in fd["reading"], fd
    assert (fd["kind"], fd["depth"]) == node, f"{name}: {fd['reading']}"


# ---- the command ---------------------------------------------------------------------------------------------

def run(*args):
    return subprocess.run([sys.executable, "-m", "reports", "explain", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_explain_command_prints_both_trees_and_the_first_divergence():
    r = run("scenes/canonical/glass_sphere.toml", "128", "96", "--fault", "snell_inverted", "--sample", "0")
    assert r.returncode == 0, r.stderr
    assert "first divergence: depth 1 refracted ray: directions differ by" in r.stdout
    assert "Snell's law itself differs" in r.stdout
    assert "tracer" in r.stdout and "reference" in r.stdout and ">>" in r.stdout
    j = run("scenes/canonical/glass_sphere.toml", "128", "96", "--json", "--spp", "1")
    assert j.returncode == 0, j.stderr
    data = json.loads(j.stdout)
    assert data["first_divergence"] is None and data["pixel"] == [128, 96] and data["spp"] == 1
    assert data["tracer"]["nodes"][0]["kind"] == "camera" and data["reference"]["nodes"][0]["kind"] == "camera"
    ro = run("scenes/canonical/glass_sphere.toml", "128", "96", "--reference-only")
    assert ro.returncode == 0 and "the reference alone" in ro.stdout


@pytest.mark.parametrize("args,needle", [
    (["scenes/canonical/glass_sphere.toml", "999", "5"], "X must be from 0 to 255"),
    (["scenes/canonical/glass_sphere.toml", "5", "5", "--sample", "9"], "--sample must be from 0 to 3"),
    (["scenes/canonical/glass_sphere.toml", "5", "5", "--fault", "nope"], "--fault: one of"),
    (["scenes/canonical/nothing.toml", "5", "5"], "nothing.toml"),
    (["scenes/canonical/glass_sphere.toml", "5", "5", "--spp", "3", "--pattern", "centers"], "spp"),
])
@pytest.mark.slow
def test_explain_refuses_bad_input_with_one_line(args, needle):
    r = run(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_explain_many_shares_the_work_and_agrees_with_explain():
    s = load("whitted_1980")
    many = explain_many(s, [(100, 80), (30, 40)], sample=1)
    one = explain(s, 30, 40, sample=1)
    assert many[1]["reference"]["value"] == one["reference"]["value"]
    assert many[1]["tracer"]["value"] == one["tracer"]["value"]


@pytest.mark.parametrize("path", sorted((ROOT / "scenes/stress").glob("*.toml")), ids=lambda p: p.stem)
def test_explain_reads_every_stress_scene(path):
    # Where methods break down the trees are deepest (fifty mirror bounces, nested glass, 1e5 from the origin):
    # explain must still align them, print them and find no divergence on a well-conditioned pixel of a
    # scene the gate passes.
    from reports.explain import format_text
    s = scenes.load(path)
    ref = refs.load(s, kinds=("exact",))
    rng = np.random.default_rng(7)
    pix = [(int(x), int(y)) for x, y in rng.integers(0, [s.camera.width, s.camera.height], size=(6, 2))]
    for e in explain_many(s, pix, sample=None):
        text = format_text(e)
        assert text.count("\n") >= 3 and ("first divergence" in text or "agree" in text)
        fd = e["first_divergence"]
        x, y = e["pixel"]
        if gate.expected_difference(s.name) is None and not ref.conditioning.ill[y, x]:
            assert fd is None or fd["minor"], (s.name, e["pixel"], fd)


def test_explain_says_when_a_pixel_is_ill_conditioned():
    s = load("whitted_1980")
    cond = refs.load(s, kinds=("exact",)).conditioning
    ys, xs = np.nonzero(cond.offset)
    e = explain(s, int(xs[0]), int(ys[0]), sample=None)
    assert e["conditioning"]["ill"] and "offset" in e["conditioning"]["causes"]
    from reports.explain import format_text
    assert "this pixel is ill-conditioned (offset" in format_text(e)
    ok = explain(s, 128, 150, sample=0)
    assert ok["conditioning"] == {"ill": False, "causes": [], "spread": ok["conditioning"]["spread"]}
    assert explain(s, 128, 150, sample=0, spp=16)["conditioning"] is None  # not the stored reference's points
