"""Every output of the tracer, bit for bit, against another git revision's.

    python -m reports.identity REV [--quick]

Each canonical and stress scene at its own size is rendered by both revisions (each its own Python package
and core, built alike: reports/ab.py rev_worker) at spp 1, 2, 4, 5, 16 and 32 in both patterns, and every
output (image, variance, each AOV, each component and its variance) is compared by sha256. A change meant
to leave the images alone (a faster film, a cheaper traversal) must print "identical" here; exit status 1
lists the outputs that differ. Both sides run on this machine: the core is compiled for its chip (simd.h),
so the digests are compared, never stored.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = [(1, "centers"), (1, "jittered"), (2, "jittered"), (4, "centers"), (4, "jittered"), (5, "jittered"),
         (16, "centers"), (16, "jittered"), (32, "jittered")]


def requests(quick: bool) -> list[dict]:
    import scenes
    paths = scenes.canonical() + sorted((ROOT / "scenes" / "stress").glob("*.toml"))
    cases = CASES[::3] if quick else CASES
    return [{"digests": True, "scene": str(p), "spp": spp, "pattern": pat, "seed": 7, "threads": 2}
            for p in paths for spp, pat in cases]


def run_worker(cmd: list[str], reqs: list[dict]) -> list[dict]:
    proc = subprocess.run(cmd, input="".join(json.dumps(r) + "\n" for r in reqs), capture_output=True, text=True,
                          timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"the render worker failed: {proc.stderr.strip()[-500:]}")
    return [json.loads(line)["digests"] for line in proc.stdout.splitlines()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m reports.identity", description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the git revision to compare this checkout with (e.g. HEAD, main~3)")
    ap.add_argument("--quick", action="store_true", help="a third of the spp and pattern cases")
    args = ap.parse_args(argv)
    from .ab import rev_worker
    old, why = rev_worker(args.rev)
    if old is None:
        print(f"error: {why}", file=sys.stderr)
        return 2
    from tracer import _core
    this = [sys.executable, str(ROOT / "reports" / "anchors" / "core_worker.py"), _core.__file__]
    reqs = requests(args.quick)
    theirs, ours = run_worker(old, reqs), run_worker(this, reqs)
    differ = []
    for req, a, b in zip(reqs, theirs, ours):
        for name in sorted(set(a) | set(b)):
            if a.get(name) != b.get(name):
                differ.append(f"{Path(req['scene']).stem} spp {req['spp']} {req['pattern']}: {name}")
    n = sum(len(a) for a in ours)
    if differ:
        print(f"{len(differ)} of {n} outputs differ from {args.rev}'s:")
        print("\n".join("  " + d for d in differ[:50]))
        return 1
    print(f"identical: {n} outputs of {len(reqs)} renders, bit for bit the same as {args.rev}'s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
