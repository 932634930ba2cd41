"""A misbehaving tracer cannot hurt the run: each misbehaviour gated through the documented command
(``python -m reports --tracer-cmd``) on one scene, with the built-in tracer doing the real work."""
from __future__ import annotations

import os
import signal
import struct
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from test_external import BUILTIN, PY, ROOT, main_job

SCENE = ROOT / "scenes/canonical/hard_shadow.toml"


def alive(marker: str, but: int | None = None) -> list[int]:
    """Processes whose command line holds ``marker`` (other than ``but``)."""
    out = []
    for e in os.listdir("/proc"):
        if e.isdigit() and int(e) != but:
            try:
                with open(f"/proc/{e}/cmdline", "rb") as f:
                    if marker.encode() in f.read():
                        out.append(int(e))
            except OSError:
                pass
    return out


def default_sigint():
    """For a child that must see Ctrl-C as a user's terminal sends it: a run started in the background by a
    non-interactive shell (as a CI script may be) inherits SIGINT ignored, and Python then never raises
    KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def marker_sleep(seconds: int) -> tuple[str, str]:
    """A sleep that can be found again: a shell loop named by a fresh marker."""
    m = f"hostile-{uuid.uuid4().hex[:12]}"
    return m, f"sh -c 'sleep {seconds}' {m}"


@pytest.mark.slow
def test_a_child_that_keeps_the_pipes_open_does_not_hold_the_run(tmp_path):
    """The tracer exits 0 with a good image and leaves a background child holding its stdout and stderr:
    judged when it exits, not when the pipes close, and the child is gone after the scene."""
    m, sleeper = marker_sleep(300)
    t0 = time.monotonic()
    r, results = main_job(tmp_path, f"({sleeper} &); {BUILTIN}", "--pattern", "centers", "--no-sweeps",
                          "--tracer-timeout", "200", scenes_=[SCENE])
    took = time.monotonic() - t0
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert results["scenes"][0]["passed"] and took < 150, took  # the job itself: 10 to 30 s
    assert not alive(m), "the background child outlived its scene"


@pytest.mark.slow
def test_the_timeout_bounds_the_scene_even_when_a_child_leaves_the_group(tmp_path):
    """setsid puts a child in a session of its own, out of reach of the group kill: the scene still ends
    within the timeout (plus a second), as a timeout, and nothing is left running."""
    m, sleeper = marker_sleep(300)
    t0 = time.monotonic()
    r, results = main_job(tmp_path, f"setsid {sleeper} & sleep 300; {BUILTIN}", "--pattern", "centers",
                          "--no-sweeps", "--tracer-timeout", "3", scenes_=[SCENE])
    took = time.monotonic() - t0
    assert r.returncode == 1 and "timed out after 3 s" in r.stdout, r.stdout[-2000:]
    scene_s = results["scenes"][0]
    assert any("timed out" in e for e in scene_s["errors"])
    assert took < 3 + 100, took  # the timeout, a second, and the job's own start and report (10 to 30 s)
    assert not alive(m)


@pytest.mark.slow
def test_a_detached_child_is_killed_when_its_scene_ends(tmp_path):
    m, sleeper = marker_sleep(77)
    r, _ = main_job(tmp_path, f"({sleeper} >/dev/null 2>&1 </dev/null &); {BUILTIN}", "--pattern", "centers",
                    "--no-sweeps", scenes_=[SCENE])
    assert r.returncode == 0, r.stderr[-2000:]
    assert not alive(m)


@pytest.mark.slow
def test_ctrl_c_stops_the_tracer_too(tmp_path):
    m, sleeper = marker_sleep(120)
    p = subprocess.Popen([PY, "-m", "reports", str(SCENE), "--out", str(tmp_path / "r"), "--path-spp", "0",
                          "--no-sweeps", "--tracer-cmd", f"{sleeper}; {BUILTIN}"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint,
                         env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})
    # The job starts the tracer within 2 s here, 15 s with the machine loaded three times over; the wait is
    # long because a CI machine shared with other work has been slower still, and it ends when the job does.
    deadline = time.monotonic() + 300
    while not alive(m, but=p.pid) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)  # (the job's own command line holds the marker too, hence but=)
    if not alive(m, but=p.pid):
        p.kill()
        out, err = p.communicate(timeout=30)
        pytest.fail(f"the tracer never started (job exit {p.returncode}):\n{out[-2000:]}\n{err[-2000:]}")
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "Traceback" not in err, err[-2000:]
    time.sleep(0.5)
    assert not alive(m), "the tracer outlived Ctrl-C"


@pytest.mark.slow
def test_megabytes_of_output_are_not_kept(tmp_path):
    """200 MB on stdout and 200 MB on stderr: the run's memory does not grow with them, and the error line
    holds only the tail."""
    flood = f"{PY} -c \"import sys; b = b'x' * (1 << 20); [sys.stdout.buffer.write(b) or sys.stderr.buffer.write(b) for _ in range(200)]\""
    code = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], capture_output=True); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
    out = tmp_path / "r"
    r = subprocess.run([PY, "-c", code, PY, "-m", "reports", str(SCENE), "--out", str(out), "--path-spp", "0",
                        "--no-sweeps", "--tracer-cmd", f"{flood}; {BUILTIN}"], cwd=ROOT, capture_output=True,
                       text=True, timeout=600, env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr[-2000:]
    peak_mb = int(r.stdout.strip().splitlines()[-1]) / 1024
    # measured: the job peaks at 243 MB with the output discarded, 803 MB when it kept the 400 MB
    assert peak_mb < 500, f"peak RSS {peak_mb:.0f} MB"


@pytest.mark.slow
def test_control_characters_from_the_tracer_never_reach_the_console(tmp_path):
    r, results = main_job(tmp_path, "printf 'bad \\033[31mred\\007 \\000nul\\n' >&2; exit 3 # {out} {scene}", "--pattern",
                          "centers", "--no-sweeps", scenes_=[SCENE])
    assert r.returncode == 1
    assert "\x1b" not in r.stdout + r.stderr and "\x07" not in r.stdout + r.stderr
    assert "command exited 3" in r.stdout and "red" in r.stdout


def exr_declaring(path, width, height):
    """A real, small EXR whose header then declares another size (only the dataWindow is changed)."""
    import numpy as np
    from scenes.images import write_exr
    write_exr(path, np.zeros((4, 4, 3), np.float32))
    data = bytearray(open(path, "rb").read())
    i = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    data[i:i + 16] = struct.pack("<4i", 0, 0, width - 1, height - 1)
    open(path, "wb").write(bytes(data))


@pytest.mark.slow
@pytest.mark.parametrize("w,h", [(8000, 6000), (100000, 100000)])
def test_an_exr_that_declares_a_huge_size_is_refused_from_its_header(w, h, tmp_path):
    bad = tmp_path / "huge.exr"
    exr_declaring(bad, w, h)
    t0 = time.monotonic()
    r, results = main_job(tmp_path, f"cp {bad} {{out}} # {{scene}}", "--pattern", "centers", "--no-sweeps",
                          scenes_=[SCENE])
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"is {w} x {h} pixels; the scene is 256 x 192" in r.stdout, r.stdout[-2000:]
    assert time.monotonic() - t0 < 60


@pytest.mark.slow
def test_layers_the_gate_cannot_read_are_one_line_each(tmp_path):
    """A subsampled component layer, UINT radiance, a second part: each refused by name, the report whole."""
    import numpy as np
    import OpenEXR
    from scenes.images import write_exr
    img = np.full((192, 256, 3), 0.1, np.float32)
    cases = {}
    sub = tmp_path / "sub.exr"
    write_exr(sub, img, extra={"direct.R": img[..., 0], "direct.G": img[..., 0], "direct.B": img[..., 0]})
    data = bytearray(open(sub, "rb").read())
    i = data.index(b"direct.R\0") + len(b"direct.R\0")
    data[i + 8:i + 16] = struct.pack("<2i", 2, 2)  # x and y sampling of direct.R
    open(sub, "wb").write(bytes(data))
    cases[sub] = "channel direct.R is subsampled"
    uint = tmp_path / "uint.exr"
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {c: np.ones((192, 256), np.uint32) for c in "RGB"}) as f:
        f.write(str(uint))
    cases[uint] = "channel B holds uint values"
    two = tmp_path / "two.exr"
    p0 = OpenEXR.Part({"type": OpenEXR.scanlineimage}, {"RGB": img}, name="image")
    p1 = OpenEXR.Part({"type": OpenEXR.scanlineimage}, {"direct.R": img[..., 0]}, name="direct")
    with OpenEXR.File([p0, p1]) as f:
        f.write(str(two))
    cases[two] = "has 2 parts"
    for bad, says in cases.items():
        r, results = main_job(tmp_path / bad.stem, f"cp {bad} {{out}} # {{scene}}", "--pattern", "centers",
                              "--no-sweeps", scenes_=[SCENE])
        assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
        assert says in r.stdout, (bad.name, r.stdout[-1500:])
        assert (tmp_path / bad.stem / "report" / "index.html").is_file()


@pytest.mark.parametrize("cmd,says", [
    (f"{BUILTIN} }}", "Single '}' encountered"),
    (f"{BUILTIN} {{", "Single '{' encountered"),
    (f"{BUILTIN} {{spp:q}}", "takes no format or conversion"),
    (f"{BUILTIN} {{spp:>999999999}}", "takes no format or conversion"),
])
def test_a_malformed_placeholder_is_one_line_and_exit_2_before_anything_runs(cmd, says, tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    (out / "keep.txt").write_text("the old report")
    r = subprocess.run([PY, "-m", "reports", str(SCENE), "--out", str(out), "--tracer-cmd", cmd], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr and says in r.stderr, r.stderr[-1500:]
    assert len(r.stderr.strip().splitlines()) == 1
    assert (out / "keep.txt").read_text() == "the old report"


@pytest.mark.slow
@pytest.mark.parametrize("value", ["inf", "nan", "-1", "1e9"])
def test_a_timeout_that_bounds_nothing_is_refused(value, tmp_path):
    r = subprocess.run([PY, "-m", "reports", str(SCENE), "--out", str(tmp_path / "r"), "--tracer-cmd", BUILTIN,
                        "--tracer-timeout", value], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--tracer-timeout" in r.stderr, r.stderr[-1500:]


@pytest.mark.slow
def test_two_scenes_of_one_file_name_keep_their_own_reference_and_page(tmp_path):
    """The same file name in two folders: two references (keyed by the full path), two pages, two rows."""
    from reference import store
    a, b = tmp_path / "a" / "scene.toml", tmp_path / "b" / "scene.toml"
    for p, src in ((a, "hard_shadow"), (b, "mirror_sphere")):
        p.parent.mkdir()
        p.write_text((ROOT / f"scenes/canonical/{src}.toml").read_text())
    assert store.scene_key(a) != store.scene_key(b)
    images = tmp_path / "images"
    r = subprocess.run([PY, "-m", "reports", str(a), str(b), "--out", str(tmp_path / "r"), "--path-spp", "0",
                        "--no-sweeps", "--tracer-cmd", f"case {{scene}} in */a/*) exit 3;; esac; {BUILTIN}",
                        "--pattern", "centers"], cwd=ROOT, capture_output=True, text=True, timeout=900,
                       env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache"),
                            "WHITTED_REFERENCE_STORE": str(images)})
    assert r.returncode == 1, r.stderr[-2000:]
    results = __import__("json").loads((tmp_path / "r" / "results.json").read_text())
    names = [s["name"] for s in results["scenes"]]
    assert len(set(names)) == 2 and [s["passed"] for s in results["scenes"]] == [False, True], names
    pages = sorted((tmp_path / "r" / "scenes").glob("*.html"))
    assert len(pages) == 2
    by_name = {s["name"]: s for s in results["scenes"]}
    for page in pages:
        says = "FAIL" if not by_name[page.stem]["passed"] else "pass"
        assert f'id="status">{says}<' in page.read_text()
    assert sorted(p.name for p in (images / "other").iterdir()) == sorted(
        Path(store.scene_key(p)).name for p in (a, b))


def report_with(tmp_path, out, *args):
    return subprocess.run([PY, "-m", "reports", str(SCENE), "--out", str(out), "--path-spp", "0", "--no-sweeps",
                           "--tracer-cmd", BUILTIN, "--pattern", "centers", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})


@pytest.mark.slow
def test_an_out_that_cannot_be_a_report_folder_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "file").write_text("mine")
    (tmp_path / "target").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "target")
    locked = tmp_path / "locked"
    locked.mkdir()
    (locked / "old").mkdir()
    (locked / "old" / ".whitted-report").write_text("")
    (tmp_path / "thesis").mkdir()
    (tmp_path / "thesis" / "thesis.tex").write_text("precious")
    cases = {tmp_path / "file": "is a file", tmp_path / "link": "is a symbolic link",
             tmp_path / "thesis": "pass --force", tmp_path / "file" / "sub": "cannot be made"}
    if os.geteuid() != 0:  # root writes anywhere: the permission case is then beyond a test's reach
        os.chmod(locked, 0o555)
        cases[locked / "old"] = "is not writable"
    try:
        for out, says in cases.items():
            r = report_with(tmp_path, out)
            assert r.returncode == 2 and "Traceback" not in r.stderr and says in r.stderr, (out, r.stderr[-1500:])
            assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    finally:
        os.chmod(locked, 0o755)
    assert (tmp_path / "file").read_text() == "mine" and (tmp_path / "thesis" / "thesis.tex").read_text() == "precious"
    # --force is the documented way to replace a folder that is not a report
    r = report_with(tmp_path, tmp_path / "thesis", "--force")
    assert r.returncode == 0 and (tmp_path / "thesis" / "index.html").is_file(), r.stderr[-1500:]


@pytest.mark.slow
def test_the_old_report_stays_whole_until_the_new_one_is_complete(tmp_path):
    """A run interrupted by Ctrl-C, or killed outright, leaves the earlier report as it was; the next run
    sweeps what the killed one left beside it."""
    out = tmp_path / "r"
    assert report_with(tmp_path, out).returncode == 0
    before = (out / "results.json").read_text()
    m, sleeper = marker_sleep(120)
    for how in (signal.SIGINT, signal.SIGKILL):
        p = subprocess.Popen([PY, "-m", "reports", str(SCENE), "--out", str(out), "--path-spp", "0", "--no-sweeps",
                              "--tracer-cmd", f"{sleeper}; {BUILTIN}"], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint,
                             env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})
        deadline = time.monotonic() + 180  # a bound on the wait, not a speed test: loaded machines are slow
        while not alive(m, but=p.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert alive(m, but=p.pid), "the tracer never started"
        # mid-run: the old report is still complete
        assert (out / "results.json").read_text() == before and (out / "index.html").is_file()
        p.send_signal(how)
        p.communicate(timeout=30)
        assert (out / "results.json").read_text() == before and (out / "index.html").is_file()
        for pid in alive(m):
            os.kill(pid, signal.SIGKILL)
    assert [q.name for q in tmp_path.iterdir() if q.name.startswith(".r.new-")], "kill -9 leaves its build"
    assert report_with(tmp_path, out).returncode == 0
    assert not [q.name for q in tmp_path.iterdir() if q.name.startswith(".r.")]
    assert (out / "results.json").read_text() != before


@pytest.mark.slow
@pytest.mark.parametrize("seed", ["-1", "1e20", "18446744073709551616"])
def test_explain_refuses_a_seed_out_of_range_in_one_line(seed):
    r = subprocess.run([PY, "-m", "reports", "explain", str(SCENE), "10", "10", "--pattern", "jittered", "--seed",
                        seed], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-1500:]
    assert "--seed" in r.stderr.strip().splitlines()[-1]  # argparse's usage line may come first for 1e20


@pytest.mark.slow
@pytest.mark.parametrize("label", ["../../victim", "a/b", "", "x" * 65, "é"])
def test_the_plugin_refuses_a_tracer_label_that_is_a_path(label, tmp_path):
    victim = tmp_path / "victim.exr"
    victim.write_bytes(b"keep")
    r = subprocess.run([PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--whitted-tracer-cmd", BUILTIN,
                        "--whitted-label", label], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 4 and "--whitted-label" in r.stdout + r.stderr, (r.stdout[-1500:], r.stderr[-1500:])
    assert "Traceback" not in r.stdout + r.stderr
    assert victim.read_bytes() == b"keep"


@pytest.mark.slow
def test_a_damaged_cache_entry_is_remade_and_never_fails_a_correct_tracer(tmp_path):
    """Entries carry sha256s and are checked on use: a wrong value, a half-size image, a file for a
    folder, a malformed meta.json are each remade once; a killed run's temporary folder is swept; the
    entry's mode is an ordinary folder's."""
    import json
    import types

    import scenes
    from reference import store
    cache_dir = tmp_path / "cache"

    def run():
        r = subprocess.run([PY, "-m", "reports", str(SCENE), "--out", str(tmp_path / "r"), "--path-spp", "0",
                            "--no-sweeps", "--tracer-cmd", BUILTIN, "--pattern", "centers", "--spp", "9"], cwd=ROOT,
                           capture_output=True, text=True, timeout=600, env={**os.environ, "WHITTED_CACHE": str(cache_dir)})
        assert r.returncode == 0 and "Traceback" not in r.stderr, (r.stdout[-2000:], r.stderr[-2000:])

    def entry():
        (e,) = [p for p in cache_dir.glob("canonical/hard_shadow/*") if not p.name.startswith(".")]
        return e

    run()
    umask = os.umask(0)
    os.umask(umask)
    assert entry().stat().st_mode & 0o777 == 0o777 & ~umask
    scene = scenes.load(SCENE)
    e = entry()
    ref = store.Reference(key="x", meta=json.loads((e / "meta.json").read_text()))
    store.read_exact(ref, e / "exact.exr", e / "conditioning.exr")
    good = (e / "exact.exr").read_bytes()

    def wrong_value(e):  # a valid EXR whose values are off: only its hash tells
        store.write_exact(e / "exact.exr", types.SimpleNamespace(image=ref.exact * 1.5, aovs=ref.aovs,
                                                                 components=ref.components))

    def half_size(e):  # and the same with its hash recorded: the size check tells
        half = types.SimpleNamespace(image=ref.exact[::2, ::2], aovs={k: v[::2, ::2] for k, v in ref.aovs.items()},
                                     components={k: v[::2, ::2] for k, v in ref.components.items()})
        store.write_exact(e / "exact.exr", half)
        meta = json.loads((e / "meta.json").read_text())
        meta["files"]["exact.exr"] = store._sha(e / "exact.exr")
        (e / "meta.json").write_text(json.dumps(meta))

    def a_file(e):
        import shutil
        shutil.rmtree(e)
        e.write_text("not a folder")

    def aovs_5(e):
        meta = json.loads((e / "meta.json").read_text())
        meta["images"]["exact"]["aovs"] = 5
        (e / "meta.json").write_text(json.dumps(meta))

    for damage in (wrong_value, half_size, a_file, aovs_5):
        damage(entry())
        run()
        assert entry().is_dir() and (entry() / "exact.exr").read_bytes() == good, damage.__name__
    dead = subprocess.Popen(["true"])
    dead.wait()
    left = entry().parent / f".tmp-{dead.pid}-abc123"
    left.mkdir()
    (left / "exact.exr").write_bytes(b"half")
    run()
    assert not left.exists()
    assert scene.digest  # the scene itself untouched


WHITTED = str(Path(PY).parent / "whitted")  # the installed command


def export(tmp_path, *args):
    return subprocess.run([WHITTED, "export", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.slow
def test_mitsuba_xml_escapes_every_name_and_overwrites_nothing_unasked(tmp_path):
    import xml.etree.ElementTree as ET
    knot = ROOT / "scenes/canonical/mesh_knot.toml"
    evil_scene = tmp_path / "c--><evil>.toml"
    evil_scene.write_text(knot.read_text())
    import shutil
    shutil.copy(knot.parent / "knot.ply", tmp_path / "knot.ply")
    out = tmp_path / "new folder" / 'a"b&c<d.xml'  # a missing folder, and a name XML must escape
    r = export(tmp_path, evil_scene, "--mitsuba-xml", out)
    assert r.returncode == 0, r.stderr
    root = ET.parse(out).getroot()  # well-formed
    assert root.tag == "scene" and not root.findall(".//evil")
    (ply,) = [s.get("value") for s in root.iter("string") if s.get("name") == "filename"]
    assert ply == 'a"b&c<d_mesh_shape_00001.ply' and (out.parent / ply).is_file()
    # the PLY beside it is the user's file too: no overwrite without --force
    (out.parent / ply).write_bytes(b"mine")
    out2 = out.with_name("other.xml")
    (out.parent / "other_mesh_shape_00001.ply").write_bytes(b"mine")
    r = export(tmp_path, knot, "--mitsuba-xml", out2)
    assert r.returncode == 2 and "other_mesh_shape_00001.ply: exists; pass --force" in r.stderr, r.stderr
    assert (out.parent / "other_mesh_shape_00001.ply").read_bytes() == b"mine" and not out2.exists()
    assert export(tmp_path, knot, "--mitsuba-xml", out2, "--force").returncode == 0
    # one path for both outputs would lose one of them
    both = tmp_path / "both.out"
    r = export(tmp_path, knot, "--json", both, "--mitsuba-xml", both)
    assert r.returncode == 2 and "both --json and --mitsuba-xml" in r.stderr and not both.exists()


@pytest.mark.slow
def test_junit_xml_stays_well_formed_whatever_the_tracer_prints(tmp_path):
    import xml.etree.ElementTree as ET
    j = tmp_path / "j.xml"
    r, _ = main_job(tmp_path, "printf '\\033[31merror\\033[0m \\001\\002 & <b> \\377\\n' >&2; exit 3 # {out} {scene}",
                    "--pattern", "centers", "--no-sweeps", "--junit-xml", str(j), scenes_=[SCENE])
    assert r.returncode == 1
    suite = ET.parse(j).getroot()
    (err,) = suite.iter("error")
    assert "error" in err.get("message") and "& <b>" in err.get("message")
    from reports.junit import _xml_text
    ET.fromstring(f"<a b=\"{_xml_text(chr(27) + chr(0) + chr(0xFFFE))}\"/>")  # what the tracer cannot get past


FUZZ_SCENES = ("hard_shadow", "two_lights", "directional_sun")
FUZZ_TIMEOUT = 5.0
FUZZ_PEAK_MB = 600  # the job alone peaks near 250 MB; a kept flood or a decoded huge EXR is far above
FUZZ_SLACK_S = 120  # the job's own start, references and report on a loaded 2-core machine (10 to 40 s)


@pytest.mark.slow
def test_hostile_tracers_picked_at_random_never_hurt_the_run(tmp_path):
    """Every behaviour of tests/hostile_tracer.py, dealt at random three to a run (a fixed deal in CI, a
    fresh one otherwise, printed on failure): each run ends within its bound with the documented exit code,
    leaves no process, stays below FUZZ_PEAK_MB, and writes a whole report with a verdict per scene."""
    import json
    import random
    import xml.etree.ElementTree as ET

    import hostile_tracer as H
    deal_seed = 2026 if os.environ.get("CI") else random.SystemRandom().randrange(1 << 30)
    rng = random.Random(deal_seed)
    names = sorted(H.BEHAVIOURS)
    rng.shuffle(names)
    runs = int(os.environ.get("FUZZ_RUNS", (len(names) + len(FUZZ_SCENES) - 1) // len(FUZZ_SCENES)))
    code = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
            "sys.stderr.write(r.stderr); sys.stdout.write(r.stdout); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
    for run in range(runs):
        # this run's behaviour per scene: the next three of the deal (then drawn at random past the end)
        plan = {s: names[(run * len(FUZZ_SCENES) + i)] if run * len(FUZZ_SCENES) + i < len(names)
                else rng.choice(names) for i, s in enumerate(FUZZ_SCENES)}
        marker = f"hostile-{uuid.uuid4().hex[:12]}"
        planfile = tmp_path / f"plan{run}.json"
        planfile.write_text(json.dumps(plan))
        out, junit = tmp_path / f"r{run}", tmp_path / f"r{run}.xml"
        cmd = f"{PY} {ROOT}/tests/hostile_tracer.py {planfile} {marker} {{scene}} {{out}} {{spp}} {{pattern}}"
        t0 = time.monotonic()
        r = subprocess.run([PY, "-c", code, PY, "-m", "reports", *(ROOT / f"scenes/canonical/{s}.toml" for s in plan),
                            "--out", str(out), "--path-spp", "0", "--no-sweeps", "--pattern", "centers",
                            "--tracer-timeout", str(FUZZ_TIMEOUT), "--junit-xml", str(junit), "--tracer-cmd", cmd],
                           cwd=ROOT, capture_output=True, text=True, timeout=900,
                           env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})
        took = time.monotonic() - t0
        why = f"deal {deal_seed}, run {run}, plan {plan}: exit {r.returncode}\n{r.stdout[-2500:]}\n{r.stderr[-2500:]}"
        time.sleep(0.3)
        left = alive(marker)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
        assert not left, "processes outlived the run: " + why
        want_exit = 0 if all(H.BEHAVIOURS[b] for b in plan.values()) else 1
        assert r.returncode == want_exit and "Traceback" not in r.stderr + r.stdout, why
        assert took < len(plan) * (FUZZ_TIMEOUT + 1) + FUZZ_SLACK_S, f"{took:.0f} s: " + why
        peak_mb = int(r.stdout.strip().splitlines()[-1]) / 1024
        assert peak_mb < FUZZ_PEAK_MB, f"peak RSS {peak_mb:.0f} MB: " + why
        results = json.loads((out / "results.json").read_text())
        assert (out / "index.html").is_file()
        for s in results["scenes"]:
            assert s["passed"] == H.BEHAVIOURS[plan[s["name"]]], f"{s['name']} ({plan[s['name']]}): {s['errors']} " + why
            assert s["passed"] or s["errors"] or s["verdicts"], why
            assert (out / "scenes" / f"{s['name']}.html").is_file()
            assert not any(c in json.dumps(s["errors"]) for c in ("\\u001b", "\\u0007", "\\u0000")), s["errors"]
        suite = ET.parse(junit).getroot()
        assert suite.get("tests") == str(len(plan))
        print(f"run {run}: {plan} exit {r.returncode} {took:.1f} s peak {peak_mb:.0f} MB")
