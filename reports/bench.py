"""``python -m reports.bench``: speed against accuracy, tracer and Mitsuba side by side in one run.

Three parts, all medians of several runs (these machines are noisy; compare ratios taken in one run):
1. equal spp: every canonical scene at 512 x 512 and 16 jittered spp, tracer on 1 and 2 threads, Mitsuba's
   Whitted-like integrator on the same threads (its first, kernel-compiling call reported apart);
2. error against time: each canonical scene at its own size, 1 to 256 jittered spp, error against the
   stored converged reference (relative MSE and FLIP, whole image and per region), with the
   time-to-equal-error ratio; Mitsuba's scalar_rgb as a second row with --scalar;
3. scaling: render time against triangle count (1e2 to 1e6) and sphere count (1 to 1e4), and threads;
4. Embree: primary rays and BVH builds against Embree 3's 16-wide packets;
5. recorder: the render with the ray-tree recorder compiled in (explain) against the same render objects
   linked without it (CMake TRACER_AB_NORECORDER), two worker processes alternating on the same scenes.

Results go to out/bench/bench.json (with the machine, versions and settings); ``make report`` charts them.
Targets are printed as measured ratios, never asserted.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import math
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from .ab import part_against, part_recorder

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench"


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, last = [], None
    for _ in range(repeats):
        t, last = fn()
        times.append(t)
    return statistics.median(times), last


def resized(scene, w, h):
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=w, height=h))


def tracer_run(scene, spp, threads, core, seed=0, pattern="jittered"):
    import tracer
    r = tracer.render(scene, spp=spp, pattern=pattern, threads=threads, seed=seed, core=core)
    return r.stats["seconds"], r


def mitsuba_run(scene, spp, seed=0, pattern="jittered"):
    from reference.render import render_whitted
    r = render_whitted(scene, spp=spp, pattern=pattern, seed=seed)
    return r.seconds, r


def set_mi_threads(n):
    import drjit as dr
    dr.set_thread_count(n)


EQUAL_HEADER = (f"{'scene':23s} {'thr':>3s} {'tracer s':>9s} {'Mrays/s':>8s} {'camera':>7s} {'shadow':>7s} {'refl':>6s} "
                f"{'refr':>6s} {'Mitsuba s':>9s} {'1st call':>8s} {'speed-up':>8s} {'best-of':>8s}")


def _equal_row(s, threads, args, core, label=None) -> dict:
    """One scene at equal spp on ``threads`` threads, the two renderers alternated run by run (so that both
    see the same spells of noise from the machine's neighbours), then the median of each; printed.
    Beside the medians' ratio (the speed-up the targets judge), the ratio of each side's fastest run
    (best-of): this machine's noise only ever slows a run down, so the fastest runs estimate the undisturbed
    ratio, and a target whose two figures disagree is decided by the noise, not by the code."""
    set_mi_threads(threads)
    first, _ = mitsuba_run(s, args.spp, seed=99)
    tt, mt, r = [], [], None
    for _ in range(args.repeats):
        ti, r = tracer_run(s, args.spp, threads, core)
        mi_, _ = mitsuba_run(s, args.spp)
        tt.append(ti)
        mt.append(mi_)
    t, m = statistics.median(tt), statistics.median(mt)
    st = r.stats
    row = {"scene": label or s.name, "threads": threads, "tracer_seconds": t, "mitsuba_seconds": m,
           "mitsuba_first_call_seconds": first, "speedup": m / t, "rays_per_second": st["rays"] / t,
           "tracer_seconds_runs": tt, "mitsuba_seconds_runs": mt, "speedup_best_of": min(mt) / min(tt),
           "rays": {k: st[f"{k}_rays"] for k in ("camera", "shadow", "reflection", "refraction")},
           "bvh_seconds": st["bvh_seconds"], "primitives": st["primitives"]}
    rk = {k: v / t / 1e6 for k, v in row["rays"].items()}
    print(f"{row['scene']:23s} {threads:3d} {t:9.3f} {row['rays_per_second'] / 1e6:8.1f} {rk['camera']:7.1f} "
          f"{rk['shadow']:7.1f} {rk['reflection']:6.1f} {rk['refraction']:6.1f} {m:9.3f} {first:8.3f} "
          f"{row['speedup']:7.2f}x {row['speedup_best_of']:7.2f}x", flush=True)
    return row


def part_equal_spp(paths, args) -> list[dict]:
    import scenes
    import tracer
    rows = []
    print(f"\n== Equal spp: {args.size} x {args.size}, {args.spp} jittered spp, median of {args.repeats} ==")
    print(EQUAL_HEADER)
    for p in paths:
        s = resized(scenes.load(p), args.size, args.size)
        core = tracer.prepare(s)
        for threads in (1, 2):
            rows.append(_equal_row(s, threads, args, core))
    set_mi_threads(2)
    return rows


def part_controls(paths, args) -> list[dict]:
    """Each scene with meshes or spheres, timed again without them (two threads, as the 3x target): how much
    of each renderer's time, and of the ratio, those shapes account for. Not canonical scenes, not gated."""
    import scenes
    import tracer
    from scenes.model import Mesh, Sphere
    rows = []
    for p in paths:
        s = resized(scenes.load(p), args.size, args.size)
        for kind, cls in (("mesh", Mesh), ("spheres", Sphere)):
            rest = tuple(sh for sh in s.shapes if not isinstance(sh, cls))
            if len(rest) == len(s.shapes) or not rest:
                continue
            if not rows:
                print(f"\n== Control: scenes without their meshes or spheres (two threads, median of {args.repeats}) ==")
                print(EQUAL_HEADER)
            c = dataclasses.replace(s, shapes=rest)
            row = _equal_row(c, 2, args, tracer.prepare(c), label=f"{s.name}-{kind}")
            rows.append({**row, "of": s.name, "without": kind})
    set_mi_threads(2)
    return rows


def _errors(scene, img, ref) -> dict:
    from reference import metrics as M
    from reference.regions import regions
    masks = regions(ref.aovs, len(scene.lights))
    fm = M.flip_map(ref.converged, img)
    out = {"relative_mse": M.relative_mse(ref.converged, img), "flip": float(fm.mean()), "regions": {}}
    for name in ("reflection", "refraction", "shadow", "lit_diffuse"):
        if masks[name].any():
            out["regions"][name] = {"relative_mse": M.relative_mse(ref.converged, img, mask=masks[name]),
                                    "flip": float(fm[masks[name]].mean())}
    return out


SCALAR_WORKER = textwrap.dedent("""
    import json, os, sys, time
    os.environ["WHITTED_MI_VARIANT"] = "scalar_rgb"
    import numpy as np, scenes
    from reference.render import render_whitted
    s = scenes.load(sys.argv[1]); out = {}
    for spp in map(int, sys.argv[3].split(",")):
        r = render_whitted(s, spp=spp, pattern="jittered", seed=0)
        np.save(f"{sys.argv[2]}_{spp}.npy", r.image); out[spp] = r.seconds
    print(json.dumps(out))
""")


def part_error_time(paths, args) -> tuple[dict, list[dict]]:
    import scenes
    import tracer
    from reference import store
    data, table = {}, []
    print(f"\n== Error against time: jittered spp {args.spps}, median of {args.repeats}, vs the converged reference ==")
    for p in paths:
        s = scenes.load(p)
        ref = store.load(s, kinds=("exact", "converged"))
        core = tracer.prepare(s)
        series = {"tracer (2 threads)": [], "Mitsuba llvm": []}
        mitsuba_run(s, 1, seed=99)  # compile the kernel once; reported in the equal-spp part
        for spp in args.spps:
            t, r = median_time(lambda: tracer_run(s, spp, 2, core, seed=spp), args.repeats)
            series["tracer (2 threads)"].append({"spp": spp, "seconds": t, **_errors(s, r.image, ref)})
            m, mr = median_time(lambda: mitsuba_run(s, spp, seed=spp), args.repeats)
            series["Mitsuba llvm"].append({"spp": spp, "seconds": m, **_errors(s, mr.image, ref)})
        if args.scalar:
            tmp = OUT / f"scalar_{s.name}"
            spps = [x for x in args.spps if x <= 4]
            res = subprocess.run([sys.executable, "-c", SCALAR_WORKER, str(p), str(tmp), ",".join(map(str, spps))],
                                 cwd=ROOT, capture_output=True, text=True, timeout=1800)
            if res.returncode == 0:
                secs = json.loads(res.stdout.strip().splitlines()[-1])
                series["Mitsuba scalar_rgb"] = [
                    {"spp": spp, "seconds": secs[str(spp)], **_errors(s, np.load(f"{tmp}_{spp}.npy"), ref)}
                    for spp in spps]
                for spp in spps:
                    Path(f"{tmp}_{spp}.npy").unlink()
        tr, mi = series["tracer (2 threads)"], series["Mitsuba llvm"]
        ratio = time_to_equal_error(tr, mi)
        table.append(table_row(s.name, tr, mi, ratio))
        data[s.name] = {"series": series, "time_to_equal_error_ratio": ratio}
        print(f"{s.name:16s} " + "  ".join(f"{a['spp']:>3d}spp t {a['seconds']:.3f}/{b['seconds']:.3f}s "
                                             f"relMSE {a['relative_mse']:.2e}/{b['relative_mse']:.2e}"
                                             for a, b in zip(tr, mi) if a["spp"] in (1, 16, 256)), flush=True)
        print(f"{'':16s} time to equal error: Mitsuba / tracer = {ratio:.2f}x" if ratio else "", flush=True)
    return data, table


def table_row(name: str, tr: list[dict], mi: list[dict], ratio) -> dict:
    """One scene's line of the speed table: equal spp (16, or the last) and equal error."""
    eq = next((a for a in tr if a["spp"] == 16), tr[-1]), next((b for b in mi if b["spp"] == 16), mi[-1])
    return {"scene": name, "tracer_seconds": eq[0]["seconds"], "mitsuba_seconds": eq[1]["seconds"],
            "equal_spp_speedup": eq[1]["seconds"] / eq[0]["seconds"], "equal_error_ratio": ratio,
            "tracer_error_at_equal_time": _error_at_time(tr, eq[1]["seconds"]),
            "mitsuba_error_at_equal_time": eq[1]["relative_mse"]}


def summarize(err: dict, spps, labels=("tracer (2 threads)", "Mitsuba llvm")) -> dict:
    """Per renderer and spp: the total time over scenes and the geometric-mean error."""
    summary = {}
    for label in labels:
        rows = []
        for spp in spps:
            pts = [next(r for r in d["series"][label] if r["spp"] == spp) for d in err.values()]
            if pts:
                rows.append({"spp": spp, "seconds": sum(p["seconds"] for p in pts),
                             "relative_mse": math.exp(statistics.fmean(math.log(max(p["relative_mse"], 1e-12))
                                                                       for p in pts))})
        summary[label] = rows
    return summary


def _loglog_interp(rows, key_x, key_y, x):
    pts = sorted((r[key_x], r[key_y]) for r in rows if r[key_x] > 0 and r[key_y] > 0)
    if not pts:
        return None
    lx = [math.log(a) for a, _ in pts]
    ly = [math.log(b) for _, b in pts]
    v = math.log(x)
    if v <= lx[0]:
        i = 0
    elif v >= lx[-1]:
        i = len(lx) - 2
    else:
        i = max(j for j in range(len(lx) - 1) if lx[j] <= v)
    if len(lx) < 2:
        return math.exp(ly[0])
    f = (v - lx[i]) / (lx[i + 1] - lx[i]) if lx[i + 1] != lx[i] else 0
    return math.exp(ly[i] + f * (ly[i + 1] - ly[i]))


def _error_at_time(rows, t):
    return _loglog_interp(rows, "seconds", "relative_mse", t)


def time_to_equal_error(tracer_rows, mitsuba_rows, at_spp: int = 64):
    """Mitsuba's time over the tracer's time to reach the error Mitsuba has at ``at_spp`` (log-log)."""
    target = next((r for r in mitsuba_rows if r["spp"] == at_spp), mitsuba_rows[-1])
    # error falls as time grows: interpolate time as a function of error on the tracer's curve
    t_tracer = _loglog_interp(tracer_rows, "relative_mse", "seconds", target["relative_mse"])
    return target["seconds"] / t_tracer if t_tracer else None


def knot_mesh(n_tris: int):
    from scenes.procedural import torus_knot
    seg = max(4, int(round(math.sqrt(n_tris / 2 * 6.25))))
    sides = max(3, int(round(n_tris / 2 / seg)))
    return torus_knot(segments=seg, sides=sides)


def scaling_scene(kind: str, n: int):
    """A scene with n triangles (a torus knot) or n spheres (a grid), diffuse, one light, 256 x 192."""
    import scenes
    head = textwrap.dedent("""
        format = 1
        [camera]
        eye = [0.0, 1.2, 4.0]
        look_at = [0.0, 0.0, 0.0]
        fov_y = 40.0
        width = 256
        height = 192
        [render]
        max_depth = 1
        spp = 4
        [[lights]]
        type = "point"
        position = [2.0, 4.0, 3.0]
        intensity = [30.0, 30.0, 30.0]
        [materials.white]
        type = "diffuse"
        albedo = [0.8, 0.8, 0.8]
    """)
    if kind == "spheres":
        k = max(1, int(math.ceil(n ** (1 / 3))))
        r = 0.9 / k
        body = []
        count = 0
        for i in range(k):
            for j in range(k):
                for l in range(k):
                    if count == n:
                        break
                    c = [(-1 + (2 * i + 1) / k) * 1.2, (-1 + (2 * j + 1) / k) * 1.2, (-1 + (2 * l + 1) / k) * 1.2]
                    body.append(f'[[shapes]]\ntype = "sphere"\nmaterial = "white"\ncenter = {c}\nradius = {r * 0.8}\n')
                    count += 1
        return scenes.loads(head + "\n".join(body), name=f"spheres_{n}")
    v, f = knot_mesh(n)
    s = scenes.loads(head + '[[shapes]]\ntype = "sphere"\nmaterial = "white"\ncenter = [0.0, 0.0, 0.0]\nradius = 0.01\n',
                     name=f"triangles_{len(f)}")
    from scenes.model import Mesh
    v = v.copy()
    f = f.astype(np.int32)
    v.setflags(write=False)
    f.setflags(write=False)
    return dataclasses.replace(s, shapes=(Mesh(material="white", vertices=v, faces=f, source="generated"),))


def part_scaling(args) -> dict:
    import tracer
    out = {"triangles": {"tracer (2 threads)": [], "tracer BVH build": [], "Mitsuba llvm": []},
           "spheres": {"tracer (2 threads)": [], "Mitsuba llvm": []},
           "threads": {"tracer": []}}
    print(f"\n== Scaling: 256 x 192, 4 centred spp, median of {args.repeats} ==")
    for kind, counts in (("triangles", args.tri_counts), ("spheres", args.sphere_counts)):
        for n in counts:
            s = scaling_scene(kind, n)
            t0 = time.perf_counter()
            core = tracer.prepare(s)
            prep = time.perf_counter() - t0
            t, r = median_time(lambda: tracer_run(s, 4, 2, core, pattern="centers"), args.repeats)
            mitsuba_run(s, 4, pattern="centers")
            m, _ = median_time(lambda: mitsuba_run(s, 4, pattern="centers"), args.repeats)
            real_n = r.stats["primitives"]
            out[kind]["tracer (2 threads)"].append({"n": real_n, "seconds": t, "rays_per_second": r.stats["rays"] / t,
                                                    "prepare_seconds": prep})
            out[kind]["Mitsuba llvm"].append({"n": real_n, "seconds": m})
            if kind == "triangles":
                out[kind]["tracer BVH build"].append({"n": real_n, "seconds": r.stats["bvh_seconds"]})
            print(f"{kind:9s} {real_n:>8d}: tracer {t:.4f} s ({r.stats['rays'] / t / 1e6:.1f} Mrays/s, "
                  f"BVH {r.stats['bvh_seconds']:.3f} s)  Mitsuba {m:.4f} s", flush=True)
    s = scaling_scene("triangles", args.tri_counts[len(args.tri_counts) // 2])
    core = tracer.prepare(s)
    for threads in (1, 2):
        t, r = median_time(lambda: tracer_run(s, 16, threads, core), args.repeats)
        out["threads"]["tracer"].append({"n": threads, "seconds": t, "rays_per_second": r.stats["rays"] / t})
        print(f"threads {threads}: {t:.4f} s, {r.stats['rays'] / t / 1e6:.1f} Mrays/s ({r.stats['primitives']} triangles)")
    return out


ANCHOR_SRC = ROOT / "reports" / "anchors" / "embree_primary.cpp"
EMBREE_SIZES = (28_800, 100_000, 1_000_000)


def build_embree_anchor() -> tuple[Path | None, str]:
    """Compiles the Embree anchor against Debian's libembree-dev (cached by source hash); (None, why) if absent."""
    import hashlib
    import shutil
    if not Path("/usr/include/embree3/rtcore.h").exists():
        return None, "Embree 3 headers not found (apt-get install libembree-dev)"
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        return None, "no C++ compiler"
    tag = hashlib.sha256(ANCHOR_SRC.read_bytes()).hexdigest()[:12]
    exe = OUT / "anchors" / f"embree_primary-{tag}"
    if not exe.exists():
        exe.parent.mkdir(parents=True, exist_ok=True)
        r = subprocess.run([cxx, "-O3", "-march=native", "-std=c++17", str(ANCHOR_SRC), "-o", str(exe), "-lembree3",
                            "-lpthread"], capture_output=True, text=True, timeout=300)
        if r.returncode != 0:
            return None, f"the anchor did not compile: {r.stderr.strip()[-300:]}"
    return exe, ""


def primary_scene(n: int):
    """The bench's torus knot alone, 1024 x 768, no lights, depth 0, one centred sample: primary rays."""
    s = scaling_scene("triangles", n)
    import scenes
    s = dataclasses.replace(s, lights=(), camera=dataclasses.replace(s.camera, width=1024, height=768))
    return scenes.with_overrides(s, max_depth=0, spp=1, pattern="centers")


def part_embree(args) -> dict:
    """The tracer against Embree's 16-wide packets on the same primary rays, and the two BVH builds, each
    pair measured alternately; ratios are Embree's time over the tracer's (above 1: the tracer is faster)."""
    import tracer
    from scenes.export import camera_basis
    exe, why = build_embree_anchor()
    if exe is None:
        print(f"\n== Embree anchor skipped: {why} ==")
        return {"skipped": why}
    print(f"\n== Primary rays and BVH builds against Embree 3 (rtcIntersect16, 4 x 4 tiles), median of {args.repeats} ==")
    out = {"primary": [], "build": [], "embree": subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libembree3-3"],
                                                               capture_output=True, text=True).stdout or "3"}
    for n in args.embree_sizes:
        s = primary_scene(n)
        mesh = s.shapes[0]
        blob = OUT / "anchors" / f"knot_{n}.bin"
        with open(blob, "wb") as fh:
            fh.write(np.array([len(mesh.vertices), len(mesh.faces)], "<u4").tobytes())
            fh.write(np.asarray(mesh.vertices, "<f4").tobytes())
            fh.write(np.asarray(mesh.faces, "<u4").tobytes())
        b = camera_basis(s)
        cam = [*s.camera.eye, *b["forward"], *b["right"], *b["up"], b["tan_x"], b["tan_y"]]

        def embree(threads):
            r = subprocess.run([str(exe), str(blob), "1024", "768", str(threads), "1", *map(repr, cam)],
                               capture_output=True, text=True, timeout=600, check=True)
            return json.loads(r.stdout)

        builds_t, builds_e, prepares = [], [], []
        core = None
        # Builds, alternating, each on both cores (Embree given two threads, the tracer's builder every
        # hardware thread). tracer.prepare end to end, as a user calls it: the scene's arrays handed to the
        # core, its own copies, and the build (Embree's build_seconds likewise start from its loaded arrays).
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            core = tracer.prepare(s)
            prepares.append(time.perf_counter() - t0)
            builds_t.append(core.build_seconds)
            builds_e.append(embree(2)["build_seconds"])
        bt, be, bp = statistics.median(builds_t), statistics.median(builds_e), statistics.median(prepares)
        out["build"].append({"triangles": len(mesh.faces), "tracer_seconds": bt, "embree_seconds": be,
                             "ratio": be / bt, "tracer_seconds_runs": builds_t, "embree_seconds_runs": builds_e,
                             "ratio_best_of": min(builds_e) / min(builds_t), "tracer_sah_cost": core.sah_cost,
                             "tracer_nodes": core.bvh_nodes, "prepare_seconds": bp, "prepare_seconds_runs": prepares,
                             "prepare_ratio": bp / be, "prepare_ratio_best_of": min(prepares) / min(builds_e)})
        for threads in (1, 2):
            # Four measures of the same rays, alternating: the tracer's whole render as a caller who wants
            # the picture makes it (outputs=("image",): camera rays, shading, the film), the same with every
            # output (variance, AOVs, components: what the gate asks for), its traversal alone
            # (core.intersect_primary: the camera rays in 4 x 4 packets, closest hits, nothing else), and
            # Embree's rtcIntersect16, which only intersects.
            tt, ta, ti, te, hits, t_hits = [], [], [], [], None, None
            for _ in range(args.repeats):
                r = tracer.render(s, threads=threads, core=core, outputs=("image",))
                tt.append(r.stats["seconds"])
                ta.append(tracer.render(s, threads=threads, core=core).stats["seconds"])
                q = core.intersect_primary(threads)
                ti.append(q["seconds"])
                t_hits = q["hits"]
                e = embree(threads)
                te.append(e["trace_seconds"])
                hits = e["hits"]
            t, a, i, e = (statistics.median(x) for x in (tt, ta, ti, te))
            rays = 1024 * 768
            out["primary"].append({"triangles": len(mesh.faces), "threads": threads, "tracer_seconds": t,
                                   "embree_seconds": e, "ratio": e / t, "tracer_mrays": rays / t / 1e6,
                                   "all_outputs_seconds": a, "all_outputs_ratio": e / a,
                                   "ratio_best_of": min(te) / min(tt),
                                   "embree_mrays": rays / e / 1e6, "embree_hits": hits,
                                   "intersect_seconds": i, "intersect_ratio": e / i, "intersect_mrays": rays / i / 1e6,
                                   "tracer_hits": t_hits})
            print(f"{len(mesh.faces):>8d} triangles, {threads} thread(s): tracer {rays / t / 1e6:6.1f} Mrays/s "
                  f"(every output {rays / a / 1e6:6.1f}, traversal alone {rays / i / 1e6:6.1f}), Embree "
                  f"{rays / e / 1e6:6.1f} Mrays/s: {e / t:.2f}x (best-of {min(te) / min(tt):.2f}x; every output "
                  f"{e / a:.2f}x, traversal alone {e / i:.2f}x; hits {t_hits} and {hits})", flush=True)
        print(f"{len(mesh.faces):>8d} triangles, BVH build: tracer {bt:.3f} s, Embree {be:.3f} s: {be / bt:.2f}x "
              f"(best-of {min(builds_e) / min(builds_t):.2f}x); tracer.prepare end to end {bp:.3f} s, "
              f"{bp / be:.2f}x Embree's build (best-of {min(prepares) / min(builds_e):.2f}x)", flush=True)
    return out


def best_of(rows, key) -> str:
    """The 3x target's worst case by the fastest runs (_equal_row), for its measured line; the verdict stays
    with the medians, as issue 16's rule has it."""
    if not rows or not all(key in r for r in rows):
        return ""
    worst = min(rows, key=lambda r: r[key])
    return f"; best-of: worst {worst[key]:.2f}x ({worst['scene']})"


def targets(eq_rows, table, scaling, embree=None, recorder=None, controls=()) -> list[dict]:
    out = []
    two = [r for r in eq_rows if r["threads"] == 2]
    spheres = [r for r in two if r["scene"] not in ("mesh_knot", "glass_prism")]
    if spheres:
        worst = min(spheres, key=lambda r: r["rays_per_second"])
        out.append({"target": ">= 25 Mrays/s on two threads for sphere scenes", "measured":
                    f"{worst['rays_per_second'] / 1e6:.1f} Mrays/s (slowest: {worst['scene']})",
                    "met": worst["rays_per_second"] >= 25e6})
    if two:
        worst = min(two, key=lambda r: r["speedup"])
        med = statistics.median(r["speedup"] for r in two)
        out.append({"target": ">= 4x Mitsuba llvm at equal spp on every canonical scene, median >= 5x (two threads)",
                    "measured": f"worst {worst['speedup']:.2f}x ({worst['scene']}), median {med:.2f}x"
                    + "".join(f"; {c['of']} without its {c['without']} {c['speedup']:.2f}x" for c in controls
                              if c["without"] == "mesh") + best_of(two, "speedup_best_of"),
                    "met": worst["speedup"] >= 4 and med >= 5})
    if table:
        ok = [r for r in table if r["tracer_error_at_equal_time"] is not None]
        lower = sum(r["tracer_error_at_equal_time"] < r["mitsuba_error_at_equal_time"] for r in ok)
        out.append({"target": "at equal time, the tracer's error is lower on every canonical scene",
                    "measured": f"{lower} of {len(ok)} scenes", "met": lower == len(ok) and ok != []})
    tri = scaling.get("triangles", {}).get("tracer (2 threads)", []) if scaling else []
    if tri:
        near = min(tri, key=lambda r: abs(math.log10(r["n"]) - 5))
        out.append({"target": ">= 5 Mrays/s per thread on a 100k-triangle mesh", "measured":
                    f"{near['rays_per_second'] / 2e6:.1f} Mrays/s per thread at {near['n']} triangles",
                    "met": near["rays_per_second"] / 2 >= 5e6})
    # (The old "at most 2x render time from 1e4 to 1e6 triangles" is withdrawn: Embree itself grows
    # 1.8-2.4x there. Ratios against Embree at each size replace it.)
    if embree and embree.get("primary"):
        worst = min(embree["primary"], key=lambda r: r["ratio"])
        out.append({"target": ">= 1.5x Embree-16 on coherent primary rays, the whole render (the image), at every "
                              "size, 1 and 2 threads",
                    "measured": f"worst {worst['ratio']:.2f}x ({worst['triangles']} triangles, {worst['threads']} "
                                f"thread(s)); " + ", ".join(f"{r['ratio']:.2f}x" for r in embree["primary"])
                                + ("; with every output " + ", ".join(f"{r['all_outputs_ratio']:.2f}x"
                                                                       for r in embree["primary"])
                                   if all("all_outputs_ratio" in r for r in embree["primary"]) else ""),
                    "met": worst["ratio"] >= 1.5})
        if all("intersect_ratio" in r for r in embree["primary"]):
            worst = min(embree["primary"], key=lambda r: r["intersect_ratio"])
            out.append({"target": ">= 1.0x Embree-16 on coherent primary rays, the tracer's traversal alone "
                                  "(the like-for-like measure: neither side shades or writes a film)",
                        "measured": f"worst {worst['intersect_ratio']:.2f}x ({worst['triangles']} triangles, "
                                    f"{worst['threads']} thread(s)); "
                                    + ", ".join(f"{r['intersect_ratio']:.2f}x" for r in embree["primary"]),
                        "met": worst["intersect_ratio"] >= 1.0})
    if embree and embree.get("build"):
        big = [r for r in embree["build"] if r["triangles"] >= 90_000 and "prepare_seconds" in r]
        if big:
            out.append({"target": "tracer.prepare end to end within 1.25x of Embree's default-quality build at 100k "
                                  "and 1M triangles",
                        "measured": ", ".join(f"{r['triangles']}: prepare {r['prepare_seconds']:.3f} s (its build "
                                              f"{r['tracer_seconds']:.3f} s), Embree {r['embree_seconds']:.3f} s, "
                                              f"{r['prepare_ratio']:.2f}x (best-of {r['prepare_ratio_best_of']:.2f}x)"
                                              for r in big),
                        "met": all(r["prepare_ratio"] <= 1.25 for r in big)})
    if recorder and recorder.get("rows"):
        m = recorder["median_ratio"]
        # 2 %: below this machine's run-to-run noise on one render (medians of alternating runs)
        same = recorder.get("render_objects_shared")
        ctl = recorder.get("control_ratios") or [1.0]
        noise = max(abs(c - 1) for c in ctl)
        # A timing alone cannot show "nothing" on this machine (the control, one build against itself, moves
        # by several per cent): the decisive measure is the render's object code, one compile linked twice.
        out.append({"target": "the ray-tree recorder costs nothing when off (the render's object code shared "
                              "by the builds with and without it; the time ratio within the control's noise)",
                    "measured": f"object code {'shared' if same else 'NOT shared'}; time ratio median {m:.3f} ("
                                + ", ".join(f"{Path(r['scene']).stem} {r['ratio']:.3f}" for r in recorder["rows"])
                                + f"); control {min(ctl):.3f} to {max(ctl):.3f}",
                    "met": bool(same) and abs(m - 1) <= max(0.02, noise)
                           and all(r["same_image"] for r in recorder["rows"])})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m reports.bench", description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help="scene files (default: every canonical scene)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", type=int, default=512, help="resolution of the equal-spp part")
    ap.add_argument("--spp", type=int, default=16, help="spp of the equal-spp part")
    ap.add_argument("--spps", type=lambda s: [int(x) for x in s.split(",")], default=[1, 4, 16, 64, 256])
    ap.add_argument("--tri-counts", type=lambda s: [int(float(x)) for x in s.split(",")],
                    default=[100, 1000, 10000, 100000, 1000000])
    ap.add_argument("--sphere-counts", type=lambda s: [int(float(x)) for x in s.split(",")],
                    default=[1, 10, 100, 1000, 10000])
    ap.add_argument("--embree-sizes", type=lambda s: [int(float(x)) for x in s.split(",")], default=list(EMBREE_SIZES),
                    help="triangle counts of the Embree comparison")
    ap.add_argument("--scalar", action="store_true", help="also time Mitsuba's scalar_rgb variant (slow)")
    ap.add_argument("--skip", action="append", default=[], choices=("equal", "error", "scaling", "embree", "recorder"))
    ap.add_argument("--against", metavar="REV", help="also time the whole tracer of git revision REV against this "
                    "checkout's (both cores built alike), alternating, and print the ratios")
    ap.add_argument("--out", default=str(OUT / "bench.json"))
    args = ap.parse_args(argv)

    import scenes
    from reports.runinfo import machine, versions
    paths = [Path(p) for p in args.scenes] or scenes.canonical()
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    eq = part_equal_spp(paths, args) if "equal" not in args.skip else []
    controls = part_controls(paths, args) if "equal" not in args.skip else []
    err, table = part_error_time(paths, args) if "error" not in args.skip else ({}, [])
    scaling = part_scaling(args) if "scaling" not in args.skip else {}
    embree = part_embree(args) if "embree" not in args.skip else {}
    recorder = part_recorder(args) if "recorder" not in args.skip else {}
    against = part_against(args.against, args) if args.against else {}
    summary = summarize(err, args.spps)
    result = {"generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "machine": machine(),
              "versions": versions(), "settings": {k: v for k, v in vars(args).items() if k not in ("out",)},
              "equal_spp": eq, "equal_spp_controls": controls, "scenes": err, "table": table, "summary": summary if err else {},
              "scaling": scaling, "embree": embree, "recorder": recorder, "against": against,
              "seconds": time.perf_counter() - t0}
    result["targets"] = targets(eq, table, scaling, embree, recorder, controls)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print("\n== Targets (measured, not asserted) ==")
    for t in result["targets"]:
        print(f"[{'met' if t['met'] else 'NOT MET'}] {t['target']}: {t['measured']}")
    print(f"\nwrote {args.out} in {result['seconds']:.0f} s; `make report` charts it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
