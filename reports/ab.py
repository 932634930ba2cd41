"""A/B of two builds of the tracer, for ``python -m reports.bench``: the core with and without the ray-tree
recorder (part "recorder"), and this checkout against another git revision (``--against REV``).

Each side runs in a warm worker process of its own (reports/anchors/core_worker.py, rev_worker.py); the
two alternate A, B, B, A, ... on the same requests, and the ratios of their medians are reported.
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORKER = ROOT / "reports" / "anchors" / "core_worker.py"
RECORDER_SCENES = ("whitted_1980", "mesh_knot", "glass_sphere", "cornell_box")


def build_ab_cores(optimise: str = "-O3") -> tuple[Path | None, Path | None, str]:
    """One CMake build (this CMakeLists.txt) of the core with the recorder and of the same render
    objects linked without it (TRACER_AB_NORECORDER), into build/bench-ab (incremental): (with, without, "")
    or (None, None, why). ``optimise`` -O0 is a quick build for checking the A/B itself; its ratios mean
    nothing."""
    import shutil
    import sysconfig
    cmake = shutil.which("cmake", path=str(Path(sys.executable).parent)) or shutil.which("cmake")
    if cmake is None:
        return None, None, "cmake not found"
    d = ROOT / "build" / ("bench-ab" if optimise == "-O3" else f"bench-ab{optimise}")
    # Makefiles whatever CMAKE_GENERATOR says: render_objects_shared reads their link command.
    # A quick build is a Debug one without -g, so that nanobind's own files are not optimised for size either.
    kind = ["-DCMAKE_BUILD_TYPE=Release"] if optimise == "-O3" else ["-DCMAKE_BUILD_TYPE=Debug", "-DCMAKE_CXX_FLAGS_DEBUG="]
    cfg = [cmake, "-S", str(ROOT), "-B", str(d), "-G", "Unix Makefiles", *kind,
           f"-DPython_EXECUTABLE={sys.executable}", "-DTRACER_RECORDER=ON", "-DTRACER_AB_NORECORDER=ON",
           f"-DTRACER_OPT={optimise}"]
    for cmd in (cfg, [cmake, "--build", str(d), "--target", "_core", "_core_norecorder", "-j", "2"]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=ROOT)
        if r.returncode != 0:
            return None, None, f"{' '.join(cmd[:3])} failed: {(r.stderr or r.stdout).strip()[-300:]}"
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    so = [d / f"{n}{suffix}" for n in ("_core", "_core_norecorder")]
    missing = [p.name for p in so if not p.is_file()]
    return (so[0], so[1], "") if not missing else (None, None, f"no {', '.join(missing)} in {d}")


def render_objects_shared(without_so: Path) -> bool:
    """Whether the module without the recorder links the render's own objects (the tracer_render library)
    rather than a compile of its own: read from its link command in the build folder."""
    link = without_so.parent / "CMakeFiles" / "_core_norecorder.dir" / "link.txt"
    text = link.read_text() if link.is_file() else ""
    return all(f"tracer_render.dir/tracer/src/{f}.cpp.o" in text for f in ("render", "packet", "bvh", "primary"))


def ab_cores(a_so, b_so, requests: list[dict], repeats: int) -> list[dict]:
    """Each request rendered by two builds of the core, alternating A, B, B, A, ... in two warm workers;
    the median of each side's core time and their ratio B / A per request. A side is a core module's path,
    or a worker's whole command line (another revision: rev_worker.py)."""
    cmd = lambda so: so if isinstance(so, list) else [sys.executable, str(WORKER), str(so)]  # noqa: E731
    procs = {k: subprocess.Popen(cmd(so), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
             for k, so in (("a", a_so), ("b", b_so))}

    def ask(k, req):
        procs[k].stdin.write(json.dumps(req) + "\n")
        procs[k].stdin.flush()
        return json.loads(procs[k].stdout.readline())

    rows = []
    try:
        for req in requests:
            ask("a", req), ask("b", req)  # warm-up (BVH build, first-touch of buffers)
            times = {"a": [], "b": []}
            sums = set()
            for i in range(repeats):
                for k in (("a", "b") if i % 2 == 0 else ("b", "a")):
                    r = ask(k, req)
                    times[k].append(r["seconds"])
                    sums.add(round(r["sum"], 6))
            ta, tb = statistics.median(times["a"]), statistics.median(times["b"])
            rows.append({**req, "a_seconds": ta, "b_seconds": tb, "ratio": tb / ta, "same_image": len(sums) == 1})
    finally:
        for p in procs.values():
            p.stdin.close()
            p.wait(timeout=60)
    return rows


def part_recorder(args, optimise: str = "-O3") -> dict:
    """The cost of the recorder when it is not recording: the core with the recorder compiled in against
    the same render objects linked without it, on the same renders. Ratios are with / without (1.0: it
    costs nothing)."""
    with_so, so, why = build_ab_cores(optimise)
    if so is None:
        print(f"\n== recorder A/B skipped: {why} ==")
        return {"skipped": why}
    print(f"\n== Render time with the recorder compiled in / without it (median of {args.repeats}, alternating) ==")
    size = [args.size * 3 // 2, args.size * 9 // 8]  # 768 x 576 by default: renders of 0.1 s and more
    reqs = [{"scene": str(ROOT / f"scenes/canonical/{n}.toml"), "spp": 16, "threads": 2, "size": size}
            for n in RECORDER_SCENES]
    # One compile of the render's code, linked into both: the render's machine code is the same bytes.
    shared = render_objects_shared(so)
    print(f"  the render's objects shared by both modules: {'yes' if shared else 'NO'}")
    rows = ab_cores(so, with_so, reqs, args.repeats)
    for r in rows:
        print(f"  {Path(r['scene']).stem:16s} without {r['a_seconds']:.4f} s  with {r['b_seconds']:.4f} s  "
              f"ratio {r['ratio']:.3f}{'' if r['same_image'] else '  (images differ!)'}")
    ratios = [r["ratio"] for r in rows]
    # The control: one build against itself, in two processes, the same way: the noise of the comparison.
    control = [r["ratio"] for r in ab_cores(so, so, reqs, args.repeats)]
    print(f"  median ratio {statistics.median(ratios):.3f}; control (one build against itself) "
          + ", ".join(f"{c:.3f}" for c in control))
    return {"rows": rows, "median_ratio": statistics.median(ratios), "without": str(so), "with": str(with_so),
            "render_objects_shared": shared, "control_ratios": control}


def part_against(rev: str, args) -> dict:
    """``--against REV``, or one line saying why it could not run (an unknown revision, a failed build)."""
    out = _against(rev, args)
    if "skipped" in out:
        print(f"\n== against {rev} skipped: {out['skipped']} ==")
    return out


def rev_tree(rev: str) -> tuple[Path | None, str]:
    """The worktree folder for git revision REV, named by its commit (build/rev-HASH), so that a name that
    moves (HEAD, a branch) is never served by an older checkout of it; (None, why) for an unknown one."""
    r = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"], cwd=ROOT,
                       capture_output=True, text=True)
    if r.returncode != 0 or not r.stdout.strip():
        return None, f"{rev!r} is not a commit of this repository"
    return ROOT / "build" / f"rev-{r.stdout.strip()[:12]}", ""


def rev_worker(rev: str) -> tuple[list[str] | None, str]:
    """The command of a render worker (reports/anchors/rev_worker.py) for git revision REV: its own Python
    package and its core, built in a worktree under build/ as this checkout's is; (None, why) on failure."""
    import shutil
    import sysconfig
    tree, why = rev_tree(rev)
    if tree is None:
        return None, why
    if not (tree / "tracer").is_dir():
        r = subprocess.run(["git", "worktree", "add", "--detach", "-f", str(tree), tree.name.removeprefix("rev-")], cwd=ROOT,
                           capture_output=True, text=True)
        if r.returncode != 0:
            return None, f"git worktree add {rev} failed: {r.stderr.strip()[-300:]}"
    cmake = shutil.which("cmake")
    d = tree / "build-bench"
    for c in ([cmake, "-S", str(tree), "-B", str(d), "-DCMAKE_BUILD_TYPE=Release", f"-DPython_EXECUTABLE={sys.executable}"],
              [cmake, "--build", str(d), "--target", "_core", "-j", "2"]):
        r = subprocess.run(c, capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            return None, f"building {rev}'s core failed: {(r.stderr or r.stdout).strip()[-300:]}"
    old_so = sorted(d.glob("_core*" + sysconfig.get_config_var("EXT_SUFFIX")))[0]
    site = sysconfig.get_paths()["purelib"]
    return [sys.executable, "-S", str(ROOT / "reports" / "anchors" / "rev_worker.py"), str(tree), str(old_so), site], ""


def _against(rev: str, args) -> dict:
    """The whole tracer of this checkout against another git revision's (its own Python package and core,
    built the same way), on every canonical scene at 512 x 512 and 16 spp, 2 threads: ratios this / REV."""
    old, why = rev_worker(rev)
    if old is None:
        return {"skipped": why}
    tree = rev_tree(rev)[0]
    new_so, _, why = build_ab_cores()
    if new_so is None:
        return {"skipped": why}
    import scenes
    reqs = [{"scene": str(p), "spp": 16, "threads": 2, "size": [args.size, args.size]} for p in scenes.canonical()]
    print(f"\n== This checkout against {rev} (median of {args.repeats}, alternating) ==")
    rows = ab_cores(old, Path(new_so), reqs, args.repeats)
    for r in rows:
        print(f"  {Path(r['scene']).stem:16s} {rev} {r['a_seconds']:.4f} s  this {r['b_seconds']:.4f} s  "
              f"ratio {r['ratio']:.3f}")
    med = statistics.median(r["ratio"] for r in rows)
    print(f"  median ratio this / {rev}: {med:.3f}")
    single = _single_process(tree, rev, reqs, args)
    return {"rev": rev, "rows": rows, "median_ratio": med, "single_process": single}


# The flags the core's CMake build uses (CMakeLists.txt, TRACER_NATIVE=ON), so that the single-process
# A/B times the code the module runs.
CORE_FLAGS = ["-O3", "-march=native", "-mprefer-vector-width=512", "-fno-math-errno", "-std=c++17", "-pthread", "-w"]
CORE_SOURCES = ("render.cpp", "bvh.cpp", "packet.cpp")


def write_scene_file(scene, path: Path) -> None:
    """A scene as reports/anchors/ab_side.cpp reads it (the arrays of tracer.render.flatten)."""
    import struct

    import numpy as np

    from tracer.render import flatten
    f = flatten(scene)
    f["triangles"] = f["vertices"][f["faces"]].reshape(-1, 9)  # ab_side.cpp takes them gathered, at every revision
    keys = ["camera", "materials", "lights", "spheres", "sphere_shape", "rects", "rect_shape", "triangles",
            "tri_shape", "shape_material"]
    bg = np.array([scene.render.background, scene.render.ambient], np.float64)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<iii", f["width"], f["height"], scene.render.max_depth))
        fh.write(bg.tobytes())
        for k in keys:
            a = np.ascontiguousarray(f[k])
            is_int = a.dtype.kind in "iu"
            a = a.astype(np.int32 if is_int else np.float64)
            fh.write(struct.pack("<qi", a.size, 1 if is_int else 0))
            fh.write(a.tobytes())


def build_single_process(old_src: Path, new_src: Path, out: Path, optimise: str = "-O3") -> tuple[Path | None, str]:
    """Links the core of old_src (side A) and of new_src (side B) into one A/B program at out/ab;
    (None, why) on failure. The eight compilations run side by side. ``optimise``: the bench's -O3 (timings
    mean nothing at another level; the tests build at -O0, a tenth of the time, to check the program)."""
    import shutil
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        return None, "no C++ compiler"
    anchors = ROOT / "reports" / "anchors"
    flags = [optimise if f == "-O3" else f for f in CORE_FLAGS]
    jobs = []
    for side, src in (("A", old_src), ("B", new_src)):
        d = out / side
        d.mkdir(parents=True, exist_ok=True)
        for cpp in [src / f for f in CORE_SOURCES] + [anchors / "ab_side.cpp"]:
            obj = d / cpp.with_suffix(".o").name
            cmd = [cxx, *flags, f"-Dwt=wt{side}", f"-DAB_SIDE={side}", f"-I{src}", "-c", str(cpp), "-o", str(obj)]
            jobs.append((side, cpp, obj, subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                                          text=True)))
    failed = ""
    for side, cpp, obj, proc in jobs:
        err = proc.communicate(timeout=900)[1]
        if proc.returncode != 0 and not failed:
            failed = f"compiling {cpp.name} of side {side} failed: {err.strip()[-300:]}"
    if failed:
        return None, failed
    exe = out / "ab"
    r = subprocess.run([cxx, *flags, str(anchors / "ab_main.cpp"), *(str(j[2]) for j in jobs), "-o", str(exe)],
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        return None, f"linking failed: {r.stderr.strip()[-300:]}"
    return exe, ""


def run_single_process(exe: Path, scene_file: Path, spp: int, threads: int, repeats: int) -> dict:
    """One scene through the A/B program: {"a_seconds", "b_seconds", "ratio" (median of B / A per pair),
    "same_image"}; raises RuntimeError with the program's message on failure."""
    r = subprocess.run([str(exe), str(scene_file), str(spp), str(threads), str(repeats)],
                       capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip()[-300:] or f"exit status {r.returncode}")
    return json.loads(r.stdout)


def _single_process(tree: Path, rev: str, reqs: list[dict], args) -> dict:
    """The same comparison with both cores linked into one program (reports/anchors/ab_side.cpp), which
    alternates them render by render: the film and BVH build are the core's own, the Python layer is not
    timed. Far steadier than two processes on a noisy machine."""
    import dataclasses

    import scenes
    out = ROOT / "build" / f"ab-{rev}"
    exe, why = build_single_process(tree / "tracer" / "src", ROOT / "tracer" / "src", out)
    if exe is None:
        print(f"  single-process A/B skipped: {why}")
        return {"skipped": why}
    reps = max(args.repeats, 11)
    print(f"\n== The same, both cores in one process, alternating (median of {reps}) ==")
    rows = []
    for req in reqs:
        s = scenes.load(req["scene"])
        w, h = req["size"]
        s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=w, height=h))
        path = out / f"{s.name}_{w}x{h}.scene"
        write_scene_file(s, path)
        try:
            row = {**req, "scene_file": str(path), **run_single_process(exe, path, req["spp"], req["threads"], reps)}
        except RuntimeError as exc:
            print(f"  {s.name}: failed: {exc}")
            continue
        rows.append(row)
        print(f"  {s.name:16s} {rev} {row['a_seconds']:.4f} s  this {row['b_seconds']:.4f} s  ratio {row['ratio']:.3f}"
              f"{'' if row['same_image'] else '  (images differ)'}")
    if not rows:
        return {"skipped": "no scene ran"}
    med = statistics.median(r["ratio"] for r in rows)
    # The control: this checkout against itself, the same way, on three of the scenes.
    ctl_exe, why = build_single_process(ROOT / "tracer" / "src", ROOT / "tracer" / "src", ROOT / "build" / "ab-control")
    control = []
    if ctl_exe is not None:
        control = [run_single_process(ctl_exe, Path(row["scene_file"]), row["spp"], row["threads"], reps)["ratio"]
                   for row in rows[:3]]
    print(f"  median ratio this / {rev}: {med:.3f}; control (this checkout against itself) "
          + (", ".join(f"{c:.3f}" for c in control) or f"skipped: {why}"))
    return {"rows": rows, "median_ratio": med, "control_ratios": control}


