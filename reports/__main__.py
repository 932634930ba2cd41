"""``python -m reports`` (``whitted gate``): gate a tracer over the canonical scenes and write the HTML report.

With no --tracer-cmd, the built-in tracer is gated in both modes, and the report adds the path-traced
comparison and the speed-accuracy sweeps. Renders every scene, checks it against its stored reference
(making missing ones), writes ``out/report/index.html`` with ``results.json`` beside it, prints a
summary, and exits 1 when any scene fails."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

EPILOG = """\
another tracer:
  --tracer-cmd "prog {scene_json} {out} --spp {spp}" --pattern centers|jittered gates that program instead.
  The command runs through /bin/sh with every placeholder already shell-quoted (do not quote them again):
    {scene} the scene file (TOML)      {scene_json} its JSON export (scenes/export.schema.json)
    {out}   the EXR to write           {spp} {seed} {pattern} {width} {height}
  {{ and }} are literal braces. Its EXR: linear RGB, optionally the components as layers direct.R ...
  refraction.B and, for jittered tracers, the variance of each pixel's mean as variance.R/G/B.

one camera sample's ray tree:
  {explain} SCENE X Y [--sample I] [--tree-cmd CMD]   ({explain} --help)
a scene's framing, before its reference is made (a PNG of its regions, lights and camera):
  {preview} SCENE [-o PNG]

exit codes: 0 every check passed, 1 a check failed (or the tracer failed on a scene), 2 a usage or set-up
error, 130 interrupted (the earlier report is left as it was)."""


def main(argv=None, prog: str = "python -m reports") -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["explain"]:  # python -m reports explain SCENE X Y (reports/explain.py)
        from . import explain
        return explain.main(argv[1:], prog=f"{prog} explain")
    if argv[:1] == ["preview"]:  # python -m reports preview SCENE (reports/preview.py)
        from . import preview
        return preview.main(argv[1:], prog=f"{prog} preview")
    from .quick import SPPS
    explain_prog = "whitted explain" if prog.startswith("whitted") else f"{prog} explain"
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0],
                                 epilog=EPILOG.replace("{explain}", explain_prog).replace(
                                     "{preview}", "whitted preview" if prog.startswith("whitted") else f"{prog} preview"),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", help="scene files (default: every canonical scene)")
    ap.add_argument("--out", default=str(Path("out") / "report"),
                    help="report folder (default: out/report); the new report is built beside it and replaces it "
                         "whole when complete")
    ap.add_argument("--force", action="store_true",
                    help="replace --out even when it holds something other than an earlier report")
    ap.add_argument("--update-references", action="store_true", help="re-render stale references first")
    ap.add_argument("--path-spp", type=int, default=None,
                    help="spp of the path-traced comparison, information only (default: 64 for the built-in tracer, "
                         "0 (none) for --tracer-cmd)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--no-sweeps", action="store_true",
                    help="skip the quick speed-accuracy sweep and the stability sweeps (the gate only)")
    ap.add_argument("--sweep-spps", default=",".join(map(str, SPPS)), metavar="SPPS",
                    help="the quick sweep's spp, comma-separated (default: %(default)s; `make bench` is the "
                         "thorough sweep)")
    g = ap.add_argument_group("another tracer")
    g.add_argument("--tracer-cmd", help='gate this command instead of the built-in tracer, e.g. '
                   '"prog {scene_json} {out} --spp {spp}": run through /bin/sh with the placeholders already '
                   'shell-quoted (do not quote them again; {{ and }} are literal braces)')
    g.add_argument("--pattern", choices=("centers", "jittered"),
                   help="its sample pattern: centers (gated exact) or jittered (gated statistically); "
                        "undeclared: centers is assumed and the report says so")
    g.add_argument("--label", default="external", help="its name in the report (letters, digits, - and _)")
    g.add_argument("--spp", type=int, help="samples per pixel asked of it (default: the scene's own for "
                   "centers, gate.toml's for jittered)")
    g.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="jittered only: gate each of these seeds ({seed}), as 0,1,2 or 0-7; a scene passes when "
                        "every seed does (default: 0)")
    g.add_argument("--tracer-timeout", type=float, default=600.0,
                   help="seconds per scene before it and everything it started are killed (default 600)")
    g.add_argument("--tree-cmd", help='its ray tree of one camera sample, e.g. "prog {scene_json} --tree {tree} '
                                      '--pixel {x} {y} --sample {sample}": the report compares it node by node with '
                                      "the reference's at each failing check's worst pixels (SPEC.md, \"Your own ray tree\")")
    ap.add_argument("--junit-xml", help="also write a JUnit XML file: one test case per scene and mode")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse's own usage errors already exit 2
        return int(exc.code or 0)

    from reference import external

    tracer = None
    if args.tracer_cmd is not None:
        try:
            seeds = external.parse_seeds(args.seeds) if args.seeds is not None else (0,)
            tracer = external.Tracer(args.tracer_cmd, pattern=args.pattern, label=args.label, spp=args.spp,
                                     timeout=args.tracer_timeout, tree_command=args.tree_cmd, seeds=seeds)
        except external.UsageError as exc:
            print(exc, file=sys.stderr)
            return 2
    elif args.pattern or args.spp or args.tree_cmd or args.seeds:
        print("--pattern, --spp, --seeds and --tree-cmd describe a tracer given with --tracer-cmd", file=sys.stderr)
        return 2
    path_spp = args.path_spp if args.path_spp is not None else (64 if tracer is None else 0)
    if not 0 <= path_spp <= 65536:
        print(f"--path-spp: from 0 to 65536 (got {path_spp})", file=sys.stderr)
        return 2

    try:
        sweep_spps = tuple(sorted({int(x) for x in args.sweep_spps.split(",")}))
        if not sweep_spps or not all(1 <= x <= 4096 for x in sweep_spps):
            raise ValueError
    except ValueError:
        print(f"--sweep-spps {args.sweep_spps}: whole numbers from 1 to 4096, comma-separated, e.g. 1,4,16",
              file=sys.stderr)
        return 2

    import scenes  # here: a usage error is refused before the scene format, the gate and the report load
    from . import build, html, junit

    paths = [Path(p) for p in args.scenes] or scenes.canonical()
    missing = [p for p in paths if not p.is_file()]
    if missing:
        print(f"{missing[0]}: file does not exist", file=sys.stderr)
        return 2
    bad = []
    for p in paths:  # an invalid scene is a set-up error: every problem of every file, then exit 2
        try:
            scenes.load(p)
        except scenes.SceneError as exc:
            bad.append(str(exc))
    if bad:
        print("\n".join(bad), file=sys.stderr)
        return 2
    out = Path(args.out)
    if args.junit_xml and Path(args.junit_xml).is_dir():
        print(f"--junit-xml {args.junit_xml}: is a folder, not a file", file=sys.stderr)
        return 2
    try:
        with build.staged(out, force=args.force) as stage:
            results = build.run(paths, build.Options(out=stage, update_references=args.update_references,
                                                     path_spp=path_spp, threads=args.threads, tracer=tracer,
                                                     sweeps=not args.no_sweeps, sweep_spps=sweep_spps))
            html.write(results, stage)
    except build.ReportError as exc:
        print(exc, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the earlier report, if any, is left as it was", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"--out {out}: cannot write the report ({exc.strerror or exc})", file=sys.stderr)
        return 2
    index = out / "index.html"
    if args.junit_xml:
        try:
            junit.write(results, Path(args.junit_xml))
        except OSError as exc:
            print(f"{args.junit_xml}: cannot write ({exc.strerror or exc})", file=sys.stderr)
            return 2
    print(summary_table(results))
    print(f"\nreport: {index}")
    return 0 if results["summary"]["failed"] == 0 else 1


def summary_table(results: dict) -> str:
    rows = [("scene", "exact", "statistical", "tracer s", "Mrays/s", "Mitsuba s", "diagnosis")]

    def verdict(v, mode):
        if mode not in v:
            return "-" if mode not in results.get("tracer", {}).get("modes", [mode]) else "FAIL"
        return "pass" if v[mode].get("passed") else "FAIL"

    for s in sorted(results["scenes"], key=lambda s: (s["passed"], s["name"])):
        v = s.get("verdicts", {})
        worst = "-" if s.get("passed") else ("error (below)" if s.get("errors") and not s.get("verdicts")
                                             else s.get("headline", "fails"))
        rows.append((s["name"], verdict(v, "exact"), verdict(v, "statistical"),
                     f"{s['tracer']['seconds']:.3f}" if (s.get("tracer") or {}).get("seconds") else "-",
                     f"{s['tracer']['rays_per_second'] / 1e6:.1f}" if (s.get("tracer") or {}).get("rays_per_second")
                     else "-",
                     f"{s['mitsuba']['seconds']:.3f}" if s.get("mitsuba") else "-", worst))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    d = results.get("diagnosis")
    if d and d.get("step"):
        # The first line: the step of the lecture most likely wrong, and the facts under it.
        lines[:0] = [d["headline"]] + [f"  {e}" for e in d.get("evidence", [])] + [""]
    errors = [f"{s['name']}: {e}" for s in results["scenes"] for e in s["errors"]]
    if errors:
        lines.append("\nerrors:")
        lines += [f"  {e}" for e in errors]
    sm = results["summary"]
    t = results.get("tracer", {})
    if t.get("external"):
        lines.append(f"\ntracer under test: {t['label']} ({t['command']}), pattern {t['pattern']}")
        if t.get("note"):
            lines.append(f"note: {t['note']}")
    sp = results.get("speed")
    if sp:
        lines.append(f"\nspeed against accuracy: {'quick sweep of this run' if sp['source'] == 'quick' else 'make bench of ' + str(sp['generated'])}")
    if results.get("phases"):
        lines.append("phases: " + ", ".join(f"{k.split(':')[0]} {v:.1f} s" for k, v in results["phases"].items()))
    if results.get("suite_seconds"):
        ss = results["suite_seconds"]
        lines.append(f"time: {ss['total']:.1f} s, of which the tracer {ss['tracer']:.1f} s and the suite {ss['suite']:.1f} s")
    v = results["versions"]
    mitsuba = f"Mitsuba {v['variant']} ({v['variant_reason']})" if v["variant"] else f"Mitsuba {v['variant_reason']}"
    lines.append(f"\n{sm['passed']} of {sm['scenes']} scenes pass; {mitsuba}; {results['seconds']:.1f} s")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
