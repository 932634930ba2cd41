"""A misbehaving tracer cannot hurt the run: each misbehaviour gated through the documented command
(``python -m reports --tracer-cmd``) on one scene, with the built-in tracer doing the real work."""
from __future__ import annotations

import os
import signal
import struct
import subprocess
import time
import uuid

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


def marker_sleep(seconds: int) -> tuple[str, str]:
    """A sleep that can be found again: a shell loop named by a fresh marker."""
    m = f"hostile-{uuid.uuid4().hex[:12]}"
    return m, f"sh -c 'sleep {seconds}' {m}"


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


def test_a_detached_child_is_killed_when_its_scene_ends(tmp_path):
    m, sleeper = marker_sleep(77)
    r, _ = main_job(tmp_path, f"({sleeper} >/dev/null 2>&1 </dev/null &); {BUILTIN}", "--pattern", "centers",
                    "--no-sweeps", scenes_=[SCENE])
    assert r.returncode == 0, r.stderr[-2000:]
    assert not alive(m)


def test_ctrl_c_stops_the_tracer_too(tmp_path):
    m, sleeper = marker_sleep(120)
    p = subprocess.Popen([PY, "-m", "reports", str(SCENE), "--out", str(tmp_path / "r"), "--path-spp", "0",
                          "--no-sweeps", "--tracer-cmd", f"{sleeper}; {BUILTIN}"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "WHITTED_CACHE": str(tmp_path / "cache")})
    deadline = time.monotonic() + 60
    while not alive(m, but=p.pid) and time.monotonic() < deadline:  # the job's own command line holds it too
        time.sleep(0.2)
    assert alive(m, but=p.pid), "the tracer never started"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "Traceback" not in err, err[-2000:]
    time.sleep(0.5)
    assert not alive(m), "the tracer outlived Ctrl-C"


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


@pytest.mark.parametrize("value", ["inf", "nan", "-1", "1e9"])
def test_a_timeout_that_bounds_nothing_is_refused(value, tmp_path):
    r = subprocess.run([PY, "-m", "reports", str(SCENE), "--out", str(tmp_path / "r"), "--tracer-cmd", BUILTIN,
                        "--tracer-timeout", value], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--tracer-timeout" in r.stderr, r.stderr[-1500:]
