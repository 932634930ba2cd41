"""The language-neutral exports: JSON (every default filled in) and Mitsuba XML (the reference's translation)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest

import scenes
from scenes.export import SCHEMA_FILE, export_schema, to_dict, write_json

ROOT = Path(__file__).resolve().parents[1]
ALL = scenes.canonical() + scenes.stress()


def test_export_schema_file_is_in_sync():
    assert json.loads(SCHEMA_FILE.read_text()) == export_schema(), \
        "regenerate: python -m scenes schema --export > scenes/export.schema.json"


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_every_shipped_scene_exports_to_valid_json(path, tmp_path):
    scene = scenes.load(path)
    out = tmp_path / "s.json"
    write_json(scene, out)
    data = json.loads(out.read_text())
    # The schema, item by item, on everything but the bulk of a mesh's arrays (jsonschema takes seconds over
    # 28.8k triangles); the arrays in full by what the schema's items say: triples of numbers, of indices >= 0.
    head = {**data, "shapes": [{**sh, "vertices": sh["vertices"][:64], "faces": sh["faces"][:64]}
                               if sh["type"] == "mesh" else sh for sh in data["shapes"]]}
    jsonschema.validate(head, export_schema())
    for sh in data["shapes"]:
        if sh["type"] == "mesh":
            assert all(len(v) == 3 and all(type(x) in (int, float) for x in v) for v in sh["vertices"])
            assert all(len(f) == 3 and all(type(i) is int and i >= 0 for i in f) for f in sh["faces"])
    assert data["scene_digest"] == scene.digest
    assert len(data["shapes"]) == len(scene.shapes)
    for exported, shape in zip(data["shapes"], scene.shapes):
        if shape.kind == "mesh":  # world space, exactly the loader's arrays
            assert np.array_equal(np.array(exported["vertices"]), shape.vertices)
            assert np.array_equal(np.array(exported["faces"]), shape.faces)


def test_the_schema_rejects_a_wrong_export():
    data = to_dict(scenes.load(ROOT / "scenes/canonical/glass_sphere.toml"))
    for mutate in (lambda d: d["camera"].pop("tan_x"), lambda d: d["render"].update(pattern="halton"),
                   lambda d: d["shapes"][0].update(radius=-1) if d["shapes"][0]["type"] == "sphere"
                   else d["shapes"][0].update(type="disc"),
                   lambda d: d.update(version=2), lambda d: d["lights"].append({"type": "spot"})):
        bad = json.loads(json.dumps(data))
        mutate(bad)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, export_schema())


def test_camera_basis_follows_the_spec():
    scene = scenes.load(ROOT / "scenes/canonical/whitted_1980.toml")
    cam = to_dict(scene)["camera"]
    f, r, u = (np.array(cam[k]) for k in ("forward", "right", "up"))
    assert np.allclose([f @ f, r @ r, u @ u], 1) and abs(f @ r) < 1e-12 and abs(f @ u) < 1e-12
    assert np.allclose(np.cross(r, f), u)
    assert cam["tan_x"] == pytest.approx(cam["tan_y"] * cam["width"] / cam["height"])


@pytest.mark.slow
def test_export_command_and_its_errors(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "scenes", "export", *a], cwd=ROOT,  # noqa: E731
                                    capture_output=True, text=True, timeout=120)
    out = tmp_path / "k.json"
    r = run("scenes/canonical/mesh_knot.toml", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["shapes"][1]["type"] == "mesh"
    r = run("scenes/canonical/mesh_knot.toml", "--json", str(out))  # never overwritten unasked
    assert r.returncode == 2 and "exists" in r.stderr and "Traceback" not in r.stderr
    r = run(str(tmp_path / "missing.toml"), "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "missing.toml" in r.stderr and "Traceback" not in r.stderr
    r = run("scenes/canonical/mesh_knot.toml", "--json", "/proc/nowhere/x.json")
    assert r.returncode == 2 and "/proc/nowhere/x.json" in r.stderr and "Traceback" not in r.stderr
    r = run("scenes/canonical/mesh_knot.toml")
    assert r.returncode == 2 and "--json" in r.stderr


@pytest.mark.parametrize("name", ["mesh_knot", "whitted_1980", "directional_sun"])
def test_mitsuba_xml_renders_what_the_reference_renders(name, tmp_path):
    from reference import integrator
    from reference.render import render_whitted
    from reference.variant import mitsuba
    from reference.mitsuba_xml import write_mitsuba_xml
    mi = mitsuba()
    scene = scenes.load(ROOT / f"scenes/canonical/{name}.toml")
    files = write_mitsuba_xml(scene, tmp_path / f"{name}.xml")
    assert all(f.exists() for f in files)
    mi_scene = mi.load_file(str(files[0]))
    integ = integrator.make(scene, mi_scene)
    img = np.array(mi.render(mi_scene, integrator=integ, spp=scene.render.spp), dtype=np.float32)[..., :3]
    ref = render_whitted(scene).image
    # Same translation, so the same image, up to Embree's order on ties (conditioning's edge pixels).
    differ = (np.abs(img - ref) > 1e-4 + 1e-3 * np.abs(ref)).any(-1)
    assert differ.mean() < 1e-3, f"{differ.sum()} pixels differ"
