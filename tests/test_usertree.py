"""A tracer's own ray tree (SPEC.md, "Your own ray tree"): written by the worked example, checked against
the schema, compared node by node with the reference's, and refused with one line when it is malformed."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import scenes
from reference import external, store, usertree
from reference.raytree import ray_trees
from reports import explain

from test_external import NUMPY, PY, ROOT, main_job, sampled

TREE = (f"{PY} {ROOT}/examples/numpy_whitted.py {{scene_json}} /dev/null --spp {{spp}} --pattern {{pattern}} "
        f"--tree {{tree}} --pixel {{x}} {{y}} --sample {{sample}}")


def example_tree(scene, x, y, sample, tmp_path, fault=None):
    t = external.Tracer(NUMPY, pattern="centers", tree_command=TREE + (f" --fault {fault}" if fault else ""))
    return t.tree(scene, tmp_path, x=x, y=y, sample=sample, spp=scene.render.spp)


def pixels_of(scene, aov, n=3):
    ref = store.load(scene, kinds=("exact",))
    m = (ref.aovs[aov] > 0.99) & ~ref.conditioning.ill if aov else ~ref.conditioning.ill
    ys, xs = np.nonzero(m)
    pick = np.linspace(0, len(xs) - 1, n).astype(int)
    return [(int(xs[i]), int(ys[i])) for i in pick]


@pytest.mark.parametrize("name,aov", [("glass_sphere", "refr"), ("mirror_sphere", "refl"), ("two_lights", "diffuse"),
                                      ("whitted_1980", "refr")])
@pytest.mark.slow
def test_a_correct_tracers_tree_agrees_with_the_reference(name, aov, tmp_path):
    scene = scenes.load(ROOT / f"scenes/canonical/{name}.toml")
    for x, y in pixels_of(scene, aov):
        yours = example_tree(scene, x, y, 0, tmp_path)
        assert yours["point"] == usertree.sample_point(scene, x, y, 0, scene.render.spp)
        ref = ray_trees(scene, [yours["point"]])[0]
        fd = explain.compare(yours, ref)["first_divergence"]
        assert fd is None or fd["minor"], (x, y, fd)
        assert np.allclose(yours["value"], ref["value"], rtol=1e-3, atol=1e-4)


@pytest.mark.slow
def test_the_examples_trees_follow_the_schema(tmp_path):
    import jsonschema  # the test extra (whitted-suite[test])
    schema = json.loads((ROOT / "scenes/raytree.schema.json").read_text())
    scene = scenes.load(ROOT / "scenes/canonical/whitted_1980.toml")
    (x, y), = pixels_of(scene, "refr", 1)
    subprocess.run([PY, "-m", "scenes", "export", str(scene.path), "--json", str(tmp_path / "s.json")], check=True,
                   capture_output=True)
    subprocess.run([PY, str(ROOT / "examples/numpy_whitted.py"), str(tmp_path / "s.json"), "/dev/null", "--tree",
                    str(tmp_path / "t.json"), "--pixel", str(x), str(y)], check=True, capture_output=True)
    data = json.loads((tmp_path / "t.json").read_text())
    jsonschema.validate(data, schema)
    assert len(data["nodes"]) > 3 and {n["kind"] for n in data["nodes"]} >= {"camera", "reflected", "refracted"}


GOOD = {"nodes": [{"kind": "camera", "parent": -1, "depth": 0, "origin": [0, 0, 0], "direction": [0, 0, -1]}]}


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.update(nodes=[]), "nodes: must hold 1 to"),
    (lambda t: t["nodes"][0].update(kind="laser"), "nodes[0].kind: must be one of"),
    (lambda t: t["nodes"][0].update(direction=[0, 0, 0]), "nodes[0].direction: must not be zero"),
    (lambda t: t["nodes"][0].update(origin=[0, "x", 0]), "nodes[0].origin: must be 3 finite numbers"),
    (lambda t: t["nodes"][0].update(shape=99), "nodes[0].shape: must be an integer from -1"),
    (lambda t: t["nodes"][0].update(raduis=1), "nodes[0].raduis: unknown field"),
    (lambda t: t["nodes"].append({"kind": "reflected", "parent": 5, "depth": 1, "origin": [0, 0, 0],
                                  "direction": [1, 0, 0]}), "nodes[1].parent: must be an integer from -1 to 0"),
    (lambda t: t["nodes"].append({"kind": "reflected", "parent": 0, "depth": 3, "origin": [0, 0, 0],
                                  "direction": [1, 0, 0]}), "nodes[1].depth: must be 1"),
    (lambda t: t.update(point=[1e9, 0]), "point: (1e+09, 0) is outside"),
])
def test_a_malformed_tree_is_refused_with_one_line(edit, message):
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    t = json.loads(json.dumps(GOOD))
    edit(t)
    with pytest.raises(usertree.TreeError) as info:
        usertree.normalise(t, scene, "mine.json")
    assert message in str(info.value) and "\n" not in str(info.value) and "mine.json" in str(info.value)


def test_a_tree_command_that_writes_garbage_is_one_tracer_error(tmp_path):
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    t = external.Tracer(NUMPY, pattern="centers", tree_command="echo '{{\"nodes\": 3}}' > {tree} # {scene} {x} {y} {sample}")
    with pytest.raises(external.TracerError, match="must be an object with a list 'nodes'"):
        t.tree(scene, tmp_path, x=1, y=2, sample=0, spp=4)
    with pytest.raises(external.UsageError, match=r"must contain \{sample\}"):
        external.Tracer(NUMPY, tree_command="prog {scene} {tree} {x} {y}")


# fault, scene, the node the fault breaks: (kind, what differs first)
TREE_FAULTS = [
    ("eta_inverted", "glass_sphere", {("camera", "F"), ("refracted", "direction")}),
    ("fresnel_constant", "glass_sphere", {("camera", "F")}),
    ("reflect_off_axis", "mirror_sphere", {("reflected", "direction")}),
    ("mirror_no_reflectance", "mirror_sphere", {("reflected", "factor")}),
    ("no_shadows", "hard_shadow", {("shadow", "status")}),
    ("no_cosine", "two_lights", {("shadow", "local")}),
    ("albedo_no_pi", "directional_sun", {("shadow", "local")}),
    ("ambient_missing", "whitted_1980", {("camera", "local"), ("reflected", "local"), ("refracted", "local")}),
    ("half_pixel", "hard_shadow", {("camera", "direction")}),
    ("depth_short", "facing_mirrors", {("reflected", "status")}),
]


# `make test`: one fault for each kind of node (camera, reflected, refracted, shadow); the rest are test-all's
TREE_SAMPLE = {"half_pixel", "reflect_off_axis", "eta_inverted", "no_shadows"}


@pytest.mark.slow
@pytest.mark.parametrize("fault,scene_name,node", sampled(TREE_FAULTS, [f[0] for f in TREE_FAULTS], TREE_SAMPLE))
def test_the_first_divergence_of_your_own_tree_lands_on_the_broken_node(fault, scene_name, node, tmp_path):
    r, results = main_job(tmp_path, NUMPY + f" --fault {fault}", "--pattern", "centers", "--label", "numpy",
                          "--tree-cmd", TREE + f" --fault {fault}",
                          scenes_=[ROOT / f"scenes/canonical/{scene_name}.toml"])
    assert r.returncode == 1, r.stderr[-2000:]
    trees = results["scenes"][0]["verdicts"]["exact"]["trees"]
    assert trees and not any("error" in t for t in trees), trees
    got = []
    for t in trees:
        e = json.loads((tmp_path / "report" / t["json"]).read_text())
        fd = e["first_divergence"]
        got.append((fd["kind"], fd["what"]) if fd else None)
    assert set(got) & node, (fault, got)
    page = (tmp_path / "report" / "scenes" / f"{scene_name}.html").read_text()
    assert "--tree-cmd" in page and "The reference&#39;s ray tree alone" not in page
