"""``python -m reports``: the main job. Renders every canonical scene with the tracer, checks it against
its stored reference (making missing ones), writes ``out/report/index.html`` with ``results.json`` beside
it, prints a summary, and exits 1 when any scene fails."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m reports", description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help="scene files (default: every canonical scene)")
    ap.add_argument("--out", default=str(ROOT / "out" / "report"), help="report folder (default: out/report)")
    ap.add_argument("--update-references", action="store_true", help="re-render stale references first")
    ap.add_argument("--path-spp", type=int, default=64, help="spp of the path-traced comparison (0: skip it)")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)

    import scenes
    from . import build, html

    paths = [Path(p) for p in args.scenes] or scenes.canonical()
    missing = [p for p in paths if not p.is_file()]
    if missing:
        print(f"{missing[0]}: file does not exist", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        results = build.run(paths, build.Options(out=out, update_references=args.update_references,
                                                 path_spp=args.path_spp, threads=args.threads))
    except build.ReportError as exc:
        print(exc, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    index = html.write(results, out)
    print(summary_table(results))
    print(f"\nreport: {index}")
    return 0 if results["summary"]["failed"] == 0 else 1


def summary_table(results: dict) -> str:
    rows = [("scene", "exact", "statistical", "tracer s", "Mrays/s", "Mitsuba s", "worst check")]
    for s in sorted(results["scenes"], key=lambda s: (s["passed"], s["name"])):
        v = s.get("verdicts", {})
        w = s.get("worst")
        worst = (f"{w['region']}: {w['metric']} {w['value']:.3g} ({w['op']} {w['threshold']:.3g})" if w
                 else "error (below)")
        rows.append((s["name"], "pass" if v.get("exact", {}).get("passed") else "FAIL",
                     "pass" if v.get("statistical", {}).get("passed") else "FAIL",
                     f"{s['tracer']['seconds']:.3f}" if s.get("tracer") else "-",
                     f"{s['tracer']['rays_per_second'] / 1e6:.1f}" if s.get("tracer") else "-",
                     f"{s['mitsuba']['seconds']:.3f}" if s.get("mitsuba") else "-", worst))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    errors = [f"{s['name']}: {e}" for s in results["scenes"] for e in s["errors"]]
    if errors:
        lines.append("\nerrors:")
        lines += [f"  {e}" for e in errors]
    sm = results["summary"]
    lines.append(f"\n{sm['passed']} of {sm['scenes']} scenes pass; Mitsuba {results['versions']['variant']}"
                 f" ({results['versions']['variant_reason']}); {results['seconds']:.1f} s")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
