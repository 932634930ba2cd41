"""The commands people run: the main job, the benchmark and the stability sweeps (small settings)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(*args, timeout=600):
    return subprocess.run([sys.executable, *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_main_job_prints_a_summary_and_exits_by_verdict(tmp_path):
    out = tmp_path / "report"
    r = run("-m", "reports", "scenes/canonical/hard_shadow.toml", "scenes/canonical/mirror_sphere.toml",
            "--out", out, "--path-spp", "0", "--no-sweeps")  # the sweeps: test_report's fresh main job
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 of 2 scenes pass" in r.stdout and f"report: {out / 'index.html'}" in r.stdout
    assert (out / "index.html").exists() and json.loads((out / "results.json").read_text())["summary"]["passed"] == 2


@pytest.mark.slow
def test_main_job_with_a_broken_scene_is_a_setup_error_with_its_message(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text((ROOT / "scenes/canonical/hard_shadow.toml").read_text().replace("radius = 0.6", "radius = -0.6"))
    r = run("-m", "reports", bad, "--out", tmp_path / "report", "--path-spp", "0", "--no-sweeps")
    assert r.returncode == 2
    assert "shapes[1].radius" in r.stderr and "Traceback" not in r.stdout + r.stderr
    r = run("-m", "reports", tmp_path / "missing.toml", "--out", tmp_path / "report2")
    assert r.returncode == 2 and "does not exist" in r.stderr


@pytest.mark.slow
def test_benchmark_runs_and_records_its_targets(tmp_path):
    out = tmp_path / "bench.json"
    r = run("-m", "reports.bench", "scenes/canonical/hard_shadow.toml", "--repeats", "1", "--size", "64", "--spps", "1,4",
            "--tri-counts", "100,1000", "--sphere-counts", "1,8", "--embree-sizes", "1000,4000", "--out", out,
            "--skip", "recorder")  # the recorder's A/B builds the core twice at -O3: the test below, at -O0
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(out.read_text())
    assert {"equal_spp", "scenes", "scaling", "targets", "machine", "versions", "settings"} <= set(data)
    assert "time to equal error" in r.stdout and "Targets (measured, not asserted)" in r.stdout
    assert data["scenes"]["hard_shadow"]["series"]["Mitsuba llvm"][0]["relative_mse"] > 0
    for row in data["equal_spp"]:  # every run kept, and the best-of ratio made from them
        assert len(row["tracer_seconds_runs"]) == len(row["mitsuba_seconds_runs"]) == 1
        assert row["speedup_best_of"] == min(row["mitsuba_seconds_runs"]) / min(row["tracer_seconds_runs"])
    emb = data["embree"]  # the anchor runs where libembree-dev is installed (.ci/run installs it), else says why
    if "skipped" in emb:
        assert "libembree-dev" in emb["skipped"] or "compile" in emb["skipped"]
    else:
        assert [(r["triangles"] > 0, r["threads"]) for r in emb["primary"]] == [(True, 1), (True, 2)] * 2
        assert all(r["embree_hits"] > 0 and r["ratio"] > 0 for r in emb["primary"]) and len(emb["build"]) == 2
        assert all(r["ratio_best_of"] == min(r["embree_seconds_runs"]) / min(r["tracer_seconds_runs"])
                   for r in emb["build"])
        assert any("Embree-16" in t["target"] for t in data["targets"])
    assert data["recorder"] == {} and not any("recorder" in t["target"] for t in data["targets"])


@pytest.mark.slow
def test_the_recorder_ab_links_one_render_compile_twice_and_renders_the_same_images():
    # The bench's recorder part: one CMake build whose two modules differ only in explain.cpp, alternating in
    # two workers. At -O0 (a quick build): this checks the A/B, not the recorder's cost (make bench does).
    import argparse

    from reports.ab import part_recorder
    from reports.bench import targets
    rec = part_recorder(argparse.Namespace(repeats=1, size=32), optimise="-O0")
    assert "skipped" not in rec, rec
    assert rec["render_objects_shared"] is True and Path(rec["with"]).name.startswith("_core.")
    assert Path(rec["without"]).name.startswith("_core_norecorder.")
    assert len(rec["rows"]) == 4 and all(r["ratio"] > 0 and r["same_image"] for r in rec["rows"])
    assert len(rec["control_ratios"]) == 4
    (row,) = [t for t in targets([], {}, {}, recorder=rec) if "recorder costs nothing" in t["target"]]
    assert row["measured"].startswith("object code shared")
    # The module without the recorder refuses to record, in one clear line.
    code = ("import sys; sys.path.insert(0, 'reports/anchors'); import core_worker; core_worker.load_core(sys.argv[1]);"
            " import scenes, tracer; s = scenes.load('scenes/canonical/hard_shadow.toml');"
            " tracer.ray_tree(s, 10, 10)")
    r = subprocess.run([sys.executable, "-c", code, rec["without"]], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode != 0 and "built without the recorder" in r.stderr, r.stderr[-1500:]


@pytest.mark.slow
def test_benchmark_against_an_unknown_revision_says_so_in_one_line(tmp_path):
    out = tmp_path / "bench.json"
    r = run("-m", "reports.bench", "--skip", "equal", "--skip", "error", "--skip", "scaling", "--skip", "embree",
            "--skip", "recorder", "--against", "no-such-revision-xyz", "--out", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "against no-such-revision-xyz skipped: 'no-such-revision-xyz' is not a commit of this repository" in r.stdout
    assert "skipped" in json.loads(out.read_text())["against"]


@pytest.mark.slow
def test_single_process_ab_links_two_cores_and_tells_their_images_apart(tmp_path):
    # The bench's one-process A/B (--against): this core against a copy whose spawn offset is changed, so
    # that its shadows start elsewhere. Both render in one program; the images must be told apart.
    import shutil

    import scenes
    from reports.ab import build_single_process, run_single_process, write_scene_file
    other = tmp_path / "src"
    shutil.copytree(ROOT / "tracer" / "src", other)
    geo = other / "geometry.h"
    text = geo.read_text()
    assert "kRelativeOffset = 1e-11;" in text
    geo.write_text(text.replace("kRelativeOffset = 1e-11;", "kRelativeOffset = 1e-3;"))
    exe, why = build_single_process(ROOT / "tracer" / "src", other, tmp_path / "ab", optimise="-O0")
    assert exe is not None, why
    scene = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    write_scene_file(scene, tmp_path / "hard_shadow.scene")
    row = run_single_process(exe, tmp_path / "hard_shadow.scene", 1, 1, 3)
    assert row["a_seconds"] > 0 and row["b_seconds"] > 0 and row["ratio"] > 0
    assert row["same_image"] is False
    # Garbage: a missing file, random bytes, a valid file cut short, one with a shape id out of range.
    good = (tmp_path / "hard_shadow.scene").read_bytes()
    (tmp_path / "noise.scene").write_bytes(bytes(range(256)) * 40)
    (tmp_path / "short.scene").write_bytes(good[:-8])
    bad_id = bytearray(good)
    bad_id[-4:] = (1000).to_bytes(4, "little")  # the last shape's material
    (tmp_path / "bad_id.scene").write_bytes(bytes(bad_id))
    for name in ("missing", "noise", "short", "bad_id"):
        with pytest.raises(RuntimeError, match="cannot read"):
            run_single_process(exe, tmp_path / f"{name}.scene", 1, 1, 3)
    same, why = build_single_process(ROOT / "tracer" / "src", ROOT / "tracer" / "src", tmp_path / "ab-same", optimise="-O0")
    assert same is not None, why
    assert run_single_process(same, tmp_path / "hard_shadow.scene", 1, 2, 3)["same_image"] is True


@pytest.mark.slow
def test_stability_sweeps_run_and_mark_failures(tmp_path):
    out = tmp_path / "stability.json"
    r = run("-m", "reports.stability", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(out.read_text())
    assert set(data["sweeps"]) == {"scale", "distance", "depth", "spp", "ior"}
    # The tracer (double precision, relative offsets) holds over the whole distance sweep; every stress
    # scene is finite and gated as gate.toml documents.
    assert "tracer" not in data["sweeps"]["distance"]["fails_at"]
    assert all(row["finite"] and row["as_documented"] for row in data["stress"]), data["stress"]


def test_controls_render_scenes_without_their_meshes_or_spheres():
    """The bench's control rows: each scene with meshes or spheres, again without them, both renderers timed;
    a scene with neither (or with nothing else) gets none, and the rows stay out of the 3x target's worst case."""
    import argparse

    from reports.bench import part_controls, targets
    args = argparse.Namespace(size=24, spp=1, repeats=1)
    paths = [ROOT / "scenes/canonical" / f"{n}.toml" for n in ("glass_prism", "hard_shadow", "mesh_knot")]
    rows = part_controls([*paths, ROOT / "scenes/stress/tangent_ray.toml"], args)  # a sphere alone: no control
    assert [(r["of"], r["without"]) for r in rows] == [("glass_prism", "mesh"), ("hard_shadow", "spheres"),
                                                       ("mesh_knot", "mesh")]
    assert [r["primitives"] for r in rows] == [1, 1, 1]  # the floor alone
    assert all(r["threads"] == 2 and r["tracer_seconds"] > 0 and r["mitsuba_seconds"] > 0 for r in rows)
    assert all(r["rays"]["camera"] == 24 * 24 for r in rows)
    fast = {"scene": "x", "threads": 2, "speedup": 10.0, "rays_per_second": 1e9}
    slow = [{**r, "speedup": 0.5} for r in rows]
    (t3,) = [t for t in targets([fast], [], {}, controls=slow) if "4x Mitsuba" in t["target"]]
    assert t3["met"] and "glass_prism without its mesh 0.50x" in t3["measured"]
    assert "hard_shadow" not in t3["measured"]


def test_targets_are_judged_by_the_medians_and_show_the_best_of_beside_them():
    """The fastest runs' ratio is printed beside each speed target, never in its place: a median under the
    line fails the target whatever the best-of says, and one over it passes."""
    from reports.bench import targets
    row = lambda name, med, best: {"scene": name, "threads": 2, "speedup": med, "speedup_best_of": best,  # noqa: E731
                                   "rays_per_second": 1e9}
    (t4,) = [t for t in targets([row("mesh_knot", 3.95, 4.2), row("cornell_box", 6.0, 4.1)], [], {})
             if "4x Mitsuba" in t["target"]]
    assert not t4["met"] and "worst 3.95x (mesh_knot)" in t4["measured"]
    assert "best-of: worst 4.10x (cornell_box)" in t4["measured"]
    (t4,) = [t for t in targets([row("mesh_knot", 4.05, 3.9), row("cornell_box", 6.0, 5.0)], [], {})
             if "4x Mitsuba" in t["target"]]
    assert t4["met"] and "best-of: worst 3.90x" in t4["measured"] and "median 5.03x" in t4["measured"]
    (t4,) = [t for t in targets([row("mesh_knot", 4.05, 5.0), row("cornell_box", 4.5, 5.0)], [], {})
             if "4x Mitsuba" in t["target"]]
    assert not t4["met"]  # every scene over 4x, but the median under 5x
    build = lambda n, prep, e, best: {"triangles": n, "tracer_seconds": 0.8 * prep, "embree_seconds": e,  # noqa: E731
                                      "ratio": e / (0.8 * prep), "ratio_best_of": 1.0, "prepare_seconds": prep,
                                      "prepare_ratio": prep / e, "prepare_ratio_best_of": best}
    emb = {"build": [build(100_000, 0.026, 0.020, 1.2), build(1_000_000, 0.24, 0.2, 1.15)]}
    (tb,) = [t for t in targets([], [], {}, embree=emb) if "tracer.prepare end to end" in t["target"]]
    assert not tb["met"] and "100000: prepare 0.026 s" in tb["measured"] and "1.30x (best-of 1.20x)" in tb["measured"]
    emb["build"][0] = build(100_000, 0.024, 0.020, 1.3)
    (tb,) = [t for t in targets([], [], {}, embree=emb) if "tracer.prepare end to end" in t["target"]]
    assert tb["met"] and "1.20x (best-of 1.30x)" in tb["measured"]
    prim = lambda ratio, every: {"triangles": 28_800, "threads": 1, "ratio": ratio, "all_outputs_ratio": every,  # noqa: E731
                                 "intersect_ratio": 2.0}
    (tp,) = [t for t in targets([], [], {}, embree={"primary": [prim(1.6, 1.1), prim(1.45, 1.0)]})
             if "the whole render" in t["target"]]
    assert not tp["met"] and "worst 1.45x" in tp["measured"] and "with every output 1.10x, 1.00x" in tp["measured"]
    (tp,) = [t for t in targets([], [], {}, embree={"primary": [prim(1.6, 1.1)]}) if "the whole render" in t["target"]]
    assert tp["met"]


@pytest.mark.slow
def test_identity_check_names_the_outputs_that_differ(tmp_path, monkeypatch, capsys):
    """python -m reports.identity REV through its real worker protocol, against a "revision" whose renders
    square every mirror's reflectance: mirror_sphere's outputs are listed, hard_shadow (no mirror) is not,
    and the exit status is 1; against itself, "identical" and 0."""
    from reports import identity
    faulty = tmp_path / "faulty_worker.py"
    faulty.write_text(textwrap.dedent(f"""
        import functools, sys
        sys.path.insert(0, {str(ROOT / "reports" / "anchors")!r})
        import scenes, tracer
        from core_worker import serve
        tracer.render = functools.partial(tracer.render, faults=tracer.FAULTS["mirror_squared"])
        sys.exit(serve(tracer, scenes))
        """))
    reqs = [{"digests": True, "scene": str(ROOT / "scenes/canonical" / f"{n}.toml"), "spp": 1, "pattern": "centers",
             "seed": 0, "threads": 1} for n in ("mirror_sphere", "hard_shadow")]
    monkeypatch.setattr(identity, "requests", lambda quick: reqs)
    monkeypatch.setattr("reports.ab.rev_worker", lambda rev: ([sys.executable, str(faulty)], ""))
    assert identity.main(["FAULTY"]) == 1
    out = capsys.readouterr().out
    assert "mirror_sphere spp 1 centers: image" in out and "hard_shadow" not in out, out
    monkeypatch.setattr("reports.ab.rev_worker", lambda rev: ([sys.executable, str(ROOT / "reports/anchors/core_worker.py"),
                                                               __import__("tracer")._core.__file__], ""))
    assert identity.main(["SELF"]) == 0
    assert "identical: 26 outputs of 2 renders" in capsys.readouterr().out


def test_another_revision_is_checked_out_by_its_commit():
    """The identity check and the bench's --against build a worktree per revision: named by the commit, so
    that HEAD after a new commit is the new commit, never the tree made for the old one."""
    from reports.ab import rev_tree
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert rev_tree("HEAD") == (ROOT / "build" / f"rev-{head[:12]}", "")
    assert rev_tree(head[:12])[0] == rev_tree("HEAD")[0]
    tree, why = rev_tree("no-such-revision")
    assert tree is None and "no-such-revision" in why
