"""The main job: render every canonical scene with the tracer, check it against its reference with the
gate's own ``evaluate``, and gather everything the report shows into one results record (JSON)."""
from __future__ import annotations

import contextlib
import datetime as _dt
import glob
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import scenes
from reference import diagnosis, external
from reference.supervise import pid_alive

from . import quick
from .runinfo import git_commit, machine, versions
from .stability import run as stability_run
from scenes.images import ImageError, srgb_encode, write_png

MARKER = ".whitted-report"
ROOT = Path(__file__).resolve().parents[1]


class ReportError(RuntimeError):
    pass


def prepare_folder(out: Path, force: bool = False) -> None:
    """Empties ``out`` if it holds an earlier report; refuses a folder with anything else in it."""
    check_folder(out, force)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("made by python -m reports; replaced on every run\n")


def check_folder(out: Path, force: bool = False) -> None:
    """Everything about ``--out`` that can be refused before anything runs, each as one line."""
    if out.is_symlink():
        raise ReportError(f"--out {out}: is a symbolic link; give the folder itself")
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out}: is a file, not a folder")
    if out.is_dir():
        try:
            contents = any(out.iterdir())
        except OSError as exc:
            raise ReportError(f"--out {out}: cannot be read ({exc.strerror or exc})") from None
        if contents and not (out / MARKER).exists() and not force:
            raise ReportError(f"--out {out}: is not empty and holds no earlier report: choose another --out "
                              f"(or pass --force to replace its contents)")
    parent = out.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"--out {out}: its folder {parent} cannot be made ({exc.strerror or exc})") from None
    if not parent.is_dir():
        raise ReportError(f"--out {out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ReportError(f"--out {out}: {parent} is not writable (the report is built beside the old one)")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise ReportError(f"--out {out}: is not writable, so the old report cannot be replaced")


def _exchange(a: Path, b: Path) -> bool:
    """Swaps two paths in one step (Linux renameat2 RENAME_EXCHANGE); False where that is not available."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        f = libc.renameat2
    except (OSError, AttributeError):
        return False
    f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    return f(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def put_in_place(new: Path, out: Path) -> None:
    """Replaces ``out`` with the finished ``new`` whole: the old report stays readable until the new one
    is complete, and a reader never sees a folder in between (an atomic exchange where the system has one)."""
    if not out.exists():
        os.rename(new, out)
        return
    if _exchange(new, out):
        shutil.rmtree(new, ignore_errors=True)  # now the old report
        return
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    os.rename(out, old)
    os.rename(new, out)
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def staged(out: Path, force: bool = False):
    """A fresh folder beside ``out`` to build the report in, put in place when the block ends well and
    removed when it does not (an error, Ctrl-C). Leftovers of runs killed outright are swept first."""
    check_folder(out, force)
    parent = out.absolute().parent
    for kind in ("new", "old"):
        for p in parent.glob(f".{glob.escape(out.name)}.{kind}-*"):
            pid = p.name.rsplit("-", 1)[-1]
            if pid.isdigit() and not pid_alive(int(pid)):
                shutil.rmtree(p, ignore_errors=True)
    new = parent / f".{out.name}.new-{os.getpid()}"
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir()
    try:
        yield new
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    put_in_place(new, out)


@dataclass
class Options:
    out: Path
    update_references: bool = False
    path_spp: int = 64
    threads: int | None = None
    candidate_fn: object = None  # (scene, mode) -> gate.Candidate; the built-in tracer when None
    tracer: object = None  # a reference.external.Tracer: gate that program instead of the built-in tracer
    sweeps: bool = True  # the quick speed-accuracy sweep and the stability sweeps (built-in tracer only)
    sweep_spps: tuple = quick.SPPS  # the quick sweep's spp
    # With candidate_fn: the faults it planted in the built-in tracer, per scene, so that the report's ray
    # trees trace the same tracer (None: no trees for a candidate_fn's failures).
    faults_for: object = None


def tracer_info(opts: Options) -> dict:
    """Who is under test, for the report's header and results.json."""
    t = opts.tracer
    if t is None:
        return {"label": "built-in tracer", "command": None, "pattern": "centers (exact) and jittered (statistical)",
                "modes": ["exact", "statistical"], "note": None, "external": False}
    return {"label": t.label, "command": t.command, "pattern": t.effective_pattern, "declared_pattern": t.pattern,
            "modes": [t.mode], "note": t.note(), "external": True, "spp": t.spp, "timeout": t.timeout,
            "seeds": list(t.seeds),
            "tree_command": t.tree_command}


def _error_verdict(scene_name: str, mode: str, message: str) -> dict:
    """A mode that could not be compared (the tracer failed): a failed verdict with one line saying why."""
    return {"scene": scene_name, "mode": mode, "passed": False, "error": message, "checks": [], "regions": {},
            "summary": {"mode": mode}, "artifacts": {}, "failures": [message],
            "worst": {"region": "tracer", "metric": "error", "value": None, "threshold": None, "op": message}}


def builtin_candidate(scene, mode: str, threads=None, progress=None):
    import tracer
    from reference import gate
    if mode == "exact":
        r = tracer.render(scene, threads=threads, progress=progress)
    else:
        spp = gate.thresholds(scene.name, mode)["spp"]
        r = tracer.render(scene, spp=spp, pattern="jittered", seed=0, threads=threads, progress=progress)
    return gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs, r.stats["seconds"],
                          r.stats["rays_per_second"], components=r.components,
                          component_variance=r.component_variance), r.stats


def _path_comparison(scene, whitted: np.ndarray, masks: dict, folder: Path, spp: int) -> dict:
    """Mitsuba's path tracer twice: with the background as a light (full illumination) and with the
    lights alone (where caustics under glass are not washed out by the sky)."""
    from reference.render import render_path
    info = {"spp": spp, "max_depth": scene.render.max_depth + 2, "gap_scale": 4, "variants": {}}
    for key, env in (("full", True), ("lights", False)):
        p = render_path(scene, spp=spp, environment=env)
        write_png(folder / f"path_{key}.png", srgb_encode(p.image))
        gap = p.image.astype(np.float64) - whitted
        pos, neg = np.clip(gap, 0, None).mean(-1), np.clip(-gap, 0, None).mean(-1)
        # blue where full light is brighter than Whitted, red where darker
        write_png(folder / f"path_{key}_gap.png", srgb_encode(np.stack([neg, np.zeros_like(pos), pos], -1) * info["gap_scale"]))
        regions = {}
        for name in ("image", "lit_diffuse", "shadow", "reflection", "refraction"):
            m = masks.get(name)
            if m is not None and m.any():
                w, q = whitted[m].mean(), p.image[m].mean()
                regions[name] = {"whitted": float(w), "path": float(q),
                                 "relative_gap": float((q - w) / w) if w > 0 else None}
        info["variants"][key] = {"seconds": p.seconds, "regions": regions}
    return info


def _mitsuba_timing(scene) -> dict:
    """Mitsuba's Whitted-like integrator on the exact configuration: first call (with JIT) and warm."""
    from reference.render import render_whitted
    first = render_whitted(scene)
    warm = render_whitted(scene)
    return {"first_seconds": first.seconds, "seconds": warm.seconds, "variant": warm.variant,
            "samples_per_second": scene.camera.width * scene.camera.height * warm.spp / warm.seconds}


def page_names(paths: list[Path]) -> list[str]:
    """Each scene's name in the report, and its page's: the file name, unless two scenes of the run share
    it (the same file name in two folders), when it is the scene's reference key, which tells them apart."""
    from reference.store import scene_key
    stems = [Path(p).stem for p in paths]
    return [stem if stems.count(stem) == 1 else scene_key(p).replace("/", "-") for p, stem in zip(paths, stems)]


def run_scene(path: Path, opts: Options, bar=None, page: str | None = None) -> dict:
    from reference import gate, regions, store
    rp = path.resolve()
    page = page or path.stem
    entry: dict = {"path": str(rp.relative_to(ROOT)) if rp.is_relative_to(ROOT) else str(path),
                   "name": page, "passed": False, "errors": [], "verdicts": {}}
    try:
        scene = scenes.load(path)
    except scenes.SceneError as exc:
        entry["errors"].append(str(exc))
        return entry
    entry.update(description=scene.description, source=scene.source_text,
                 resolution=[scene.camera.width, scene.camera.height], max_depth=scene.render.max_depth)
    st = store.status(scene)
    if st.state == "missing" or (st.state == "stale" and opts.update_references):
        store.update(scene)
    elif st.state == "stale":
        entry["errors"].append(f"reference is stale ({st.why}): run python -m reference update {entry['path']}")
        return entry
    try:
        ref = store.load(scene)
    except (store.MissingReference, ImageError, OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        entry["errors"].append(f"the stored reference cannot be read ({exc}); repair it with: "
                               f"python -m reference update --force {entry['path']}")
        return entry
    entry["reference"] = {k: ref.meta.get(k) for k in ("mitsuba", "drjit", "variant", "created")}
    entry["reference"]["exact_spp"] = ref.meta["images"]["exact"]["spp"]
    entry["reference"]["converged_spp"] = ref.meta["images"]["converged"]["spp"]
    folder = opts.out / "scenes" / page
    passed = True
    modes = ("exact", "statistical") if opts.tracer is None else (opts.tracer.mode,)
    for mode in modes:
        ref_m, note = ref, None
        try:
            if opts.tracer is not None and len(opts.tracer.seeds) > 1:
                cand, stats, ref_m, entry["seeds"] = several_seeds(opts.tracer, scene, mode, folder / "tracer" / mode,
                                                                    stored=ref)
            elif opts.tracer is not None:
                cand, stats, ref_m = external_candidate(opts.tracer, scene, mode, folder / "tracer" / mode, stored=ref)
            elif opts.candidate_fn is not None:
                cand, stats = opts.candidate_fn(scene, mode), {}
            else:
                def progress(done, total):
                    if bar is not None:
                        bar.set_postfix_str(f"{scene.name} {mode} {100 * done // max(total, 1)}%")
                cand, stats = builtin_candidate(scene, mode, opts.threads, progress)
        except external.TracerError as exc:
            msg = f"{opts.tracer.label}: {exc}"
            entry["errors"].append(f"{mode}: {msg}")
            entry["verdicts"][mode] = _error_verdict(scene.name, mode, msg)
            passed = False
            continue
        v = gate.evaluate(scene, cand, ref_m, mode=mode, artifacts_dir=folder / mode)
        d = v.to_dict()
        if not v.passed:
            note = diagnosis.diagnose_verdict(d).to_dict()
        if not v.passed and (opts.candidate_fn is None or opts.faults_for is not None):
            faults = opts.faults_for(scene) if opts.faults_for is not None else 0
            d["trees"] = explain_failures(scene, v, mode, cand, opts, folder / mode / "trees", faults)
        d["artifacts"] = {k: os.path.relpath(p, opts.out) for k, p in v.artifacts.items()}
        d["render_stats"] = stats
        d["diagnosis"] = note
        entry["verdicts"][mode] = d
        passed &= v.passed
    try:
        # Information beside the gate, for the built-in tracer or when asked (--path-spp): Mitsuba's own
        # time on the scene and the path-traced comparison. Another tracer's run is the gate alone.
        if opts.tracer is None or opts.path_spp:
            entry["mitsuba"] = _mitsuba_timing(scene)
        if opts.path_spp:
            masks = regions.regions(ref.aovs, len(scene.lights))
            pt = _path_comparison(scene, ref.exact, masks, folder, opts.path_spp)
            for key, v in pt["variants"].items():
                v["png"] = os.path.relpath(folder / f"path_{key}.png", opts.out)
                v["gap_png"] = os.path.relpath(folder / f"path_{key}_gap.png", opts.out)
            entry["path_traced"] = pt
    except Exception as exc:  # information only: never hides the gate's verdict
        entry["errors"].append(f"Mitsuba comparison failed: {exc}")
    first = entry["verdicts"][modes[0]].get("render_stats") or {}
    entry["tracer"] = {"seconds": first.get("seconds"), "rays_per_second": first.get("rays_per_second"),
                       "threads": first.get("threads"), "rays": first.get("rays")}
    entry["passed"] = passed
    worst = [entry["verdicts"][m]["worst"] for m in modes if not entry["verdicts"][m]["passed"]]
    entry["worst"] = worst[0] if worst else entry["verdicts"][modes[0]]["worst"]
    # The line a user reads first: the step of the lecture most likely wrong (reference/diagnosis.py).
    notes = [entry["verdicts"][m].get("diagnosis") for m in modes if not entry["verdicts"][m].get("passed")]
    notes = [n for n in notes if n]
    errs = [entry["verdicts"][m]["error"] for m in modes if entry["verdicts"][m].get("error")]
    entry["headline"] = (notes[0]["headline"] if notes else f"the tracer failed: {errs[0]}" if errs
                         else "passes" if passed else "fails")
    if entry.get("seeds") and not errs:
        entry["headline"] += f" ({entry['seeds']['verdict']})"
    return entry


def several_seeds(t, scene, mode: str, folder: Path, stored=None):
    """Each of the tracer's seeds gated; the candidate the report shows is the first that fails (or the
    first seed's when all pass), and the record lists every seed's verdict."""
    from reference import gate
    shown, record = None, []
    for seed in t.seeds:
        try:
            cand, stats, ref = external_candidate(t, scene, mode, folder / f"seed{seed}", seed=seed, stored=stored)
        except external.TracerError as exc:
            raise external.TracerError(f"seed {seed}: {exc}") from None
        v = gate.evaluate(scene, cand, ref, mode=mode)
        record.append({"seed": seed, "passed": v.passed, "worst": v.to_dict()["worst"] if not v.passed else None,
                       "seconds": stats["seconds"]})
        if shown is None or (not v.passed and shown[3]):
            shown = (cand, {**stats, "seed": seed}, ref, v.passed)
    failing = [r["seed"] for r in record if not r["passed"]]
    summary = {"seeds": list(t.seeds), "failing": failing, "per_seed": record,
               "verdict": (f"all {len(record)} seeds pass" if not failing else
                           f"{len(failing)} of {len(record)} seeds fail ({', '.join(map(str, failing[:8]))}"
                           f"{', ...' if len(failing) > 8 else ''}); the report shows seed {shown[1]['seed']}")}
    return shown[0], shown[1], shown[2], summary


def external_candidate(t, scene, mode: str, folder: Path, seed: int = 0, stored=None):
    """Runs an external tracer for one mode: its Candidate, its stats, and the reference to compare with
    (exact: the reference at the tracer's own k x k centres, made on demand; ``stored``: the scene's stored
    reference when the caller has it loaded already)."""
    from reference import cache, gate
    spp = t.spp_for(scene)
    if mode == "exact":
        ref = stored if stored is not None and spp == scene.render.spp else cache.exact_reference(scene, spp)
    else:
        ref = stored
    img, components, seconds = t.run(scene, folder, spp=spp, seed=seed)
    variance = t.last_variance if mode == "statistical" else None  # the variance layer (external.read_variance)
    cand = gate.Candidate(img, spp, t.effective_pattern, variance, label=t.label, seconds=seconds,
                          components=components)
    if ref is None:
        from reference import store
        ref = store.load(scene)
    return cand, {"seconds": seconds, "spp": spp}, ref


MAX_TREES = 12  # per scene and mode: the worst pixels of each failing check, a handful each


def explain_failures(scene, v, mode: str, cand, opts: Options, folder: Path, faults: int = 0) -> list[dict]:
    """Both ray trees (for another tracer: the reference's alone, "what should happen here") of the worst
    pixels of each failing check, written as JSON and text for the report's static pages."""
    from . import explain
    pixels: dict[tuple, list[str]] = {}
    for region, pts in v.worst_pixels.items():
        for x, y in pts:
            if len(pixels) >= MAX_TREES and (x, y) not in pixels:
                break
            pixels.setdefault((x, y), []).append(region)
    if not pixels:
        return []
    external_tracer = opts.tracer is not None
    own_trees = external_tracer and opts.tracer.tree_command is not None
    try:
        if own_trees:
            res = [explain.explain_yours(scene, x, y, opts.tracer, folder, spp=cand.spp) for x, y in pixels]
        else:
            res = explain.explain_many(scene, list(pixels), sample=None, spp=cand.spp,
                                       pattern="centers" if external_tracer else cand.pattern, seed=0,
                                       faults=faults, with_tracer=not external_tracer)
    except Exception as exc:  # information only: never hides the gate's verdict
        return [{"error": f"explain failed: {exc}"}]
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for (x, y), e in zip(pixels, res):
        stem = f"x{x}_y{y}"
        (folder / f"{stem}.json").write_text(json.dumps(e, indent=1))
        text = explain.format_text(e)
        (folder / f"{stem}.txt").write_text(text + "\n")
        fd = e.get("first_divergence")
        out.append({"pixel": [x, y], "checks": pixels[(x, y)], "sample": e["sample"],
                    "reading": fd["reading"] if fd else ("the reference alone" if external_tracer and not own_trees
                                                         else "the two trees agree on this sample"),
                    "text": text, "json": os.path.relpath(folder / f"{stem}.json", opts.out),
                    "txt": os.path.relpath(folder / f"{stem}.txt", opts.out)})
    return out


def load_optional(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _current(path: Path) -> dict | None:
    """A thorough run's data (make bench / make stability) when it is newer than the code it measured: the
    compiled tracer and the gate's thresholds."""
    data = load_optional(path)
    if not data or not path.exists():
        return None
    try:
        import tracer
        from reference.gate import GATE_FILE
        code = max(Path(tracer._core.__file__).stat().st_mtime, GATE_FILE.stat().st_mtime)
    except (OSError, AttributeError):
        return None
    return data if path.stat().st_mtime > code else None


@contextlib.contextmanager
def _phase(name: str, phases: dict):
    """Times one phase of the main job and says on the console when it starts."""
    print(f"== {name} ==", file=sys.stderr, flush=True)
    t = time.perf_counter()
    try:
        yield
    finally:
        phases[name] = time.perf_counter() - t


def run(paths: list[Path], opts: Options) -> dict:
    from tqdm import tqdm
    prepare_folder(opts.out)
    t0 = time.perf_counter()
    phases: dict[str, float] = {}
    results = {"generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
               "git_commit": git_commit(), "machine": machine(), "versions": None,
               "tracer": tracer_info(opts), "scenes": []}
    with _phase(f"gate: {len(paths)} scenes, tracer and references", phases):
        bar = tqdm(paths, desc="scenes", unit="scene", disable=None, file=sys.stderr)
        for p, page in zip(bar, page_names(paths)):
            bar.set_postfix_str(page)
            results["scenes"].append(run_scene(Path(p), opts, bar, page))
        bar.close()
    results["summary"] = {"scenes": len(results["scenes"]), "passed": sum(s["passed"] for s in results["scenes"]),
                          "failed": sum(not s["passed"] for s in results["scenes"])}
    run_diagnosis = diagnosis.diagnose_run(results["scenes"])
    results["diagnosis"] = run_diagnosis.to_dict()
    results["ladder"] = diagnosis.ladder(results["scenes"], run_diagnosis)
    ok = [Path(p) for p, s in zip(paths, results["scenes"]) if s.get("verdicts")]
    bench_file, stab_file = ROOT / "out" / "bench" / "bench.json", ROOT / "out" / "stability" / "stability.json"
    thorough = _current(bench_file)
    results["speed"] = None
    if thorough is not None:
        results["speed"] = {"source": "make bench", "generated": thorough.get("generated"), "data": thorough}
    elif opts.sweeps and opts.tracer is None and ok:
        with _phase(f"quick speed-accuracy sweep: {len(ok)} scenes x {len(opts.sweep_spps)} spp x 2 renderers", phases):
            qbar = tqdm(total=len(ok), desc="sweep", unit="scene", disable=None, file=sys.stderr)
            data = quick.sweep(ok, spps=opts.sweep_spps, progress=lambda i, n, name: (qbar.update(1), qbar.set_postfix_str(name)))
            qbar.close()
        data["generated"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        results["speed"] = {"source": "quick", "generated": data["generated"], "data": data}
    stability = _current(stab_file)
    results["stability"] = None
    if stability is not None:
        results["stability"] = {**stability, "source": "make stability"}
    elif opts.sweeps and opts.tracer is None:
        with _phase("stability sweeps and stress scenes", phases), contextlib.redirect_stdout(sys.stderr):
            results["stability"] = {**stability_run(), "source": "this run"}
    results["bench"] = results["speed"]["data"] if results["speed"] else None
    results["versions"] = versions(load=False)  # after the run: what it loaded, if it loaded Mitsuba at all
    results["seconds"] = time.perf_counter() - t0
    results["phases"] = phases
    if opts.tracer is not None:  # what the suite itself took: the whole run less the tracer's own runs
        def tracer_seconds(sc):
            if sc.get("seeds"):
                return sum(float(r.get("seconds") or 0) for r in sc["seeds"]["per_seed"])
            return sum(float((v.get("render_stats") or {}).get("seconds") or 0) for v in sc.get("verdicts", {}).values())
        tracer_s = sum(tracer_seconds(sc) for sc in results["scenes"])
        results["suite_seconds"] = {"total": results["seconds"], "tracer": tracer_s,
                                    "suite": results["seconds"] - tracer_s}
    (opts.out / "results.json").write_text(json.dumps(results, indent=2))
    return results
