"""``python -m reports.stability``: where methods break down, for the tracer and for Mitsuba.

Sweeps (each renderer against its own unperturbed image, so the curve shows where that method fails):
scale (1e-6 to 1e6), distance from the origin (10 to 1e7), max depth (against depth 20), spp (against the
converged reference) and IOR (tracer against Mitsuba). Then every stress scene: the tracer's image is
finite, and the exact gate against its stored reference passes, or fails the way gate.toml documents.
Writes out/stability/stability.json; ``make report`` charts it.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "stability"
FAIL_RELMSE = 1e-3  # a sweep point "fails" when its relative MSE against the baseline exceeds this


def _rel(a, b):
    from reference.metrics import relative_mse
    return relative_mse(b, a)


def _base(s, t=(0.0, 0.0, 0.0)):
    import scenes
    sys.path.insert(0, str(ROOT / "scenes" / "tools"))
    from make_stress import base_scene, to_toml
    return scenes.loads(to_toml(base_scene(s, t), "sweep", "sweep"), name=f"sweep_{s:g}_{t[0]:g}")


def _render_both(scene, spp=4, pattern="centers"):
    import tracer
    from reference.render import render_whitted
    return (tracer.render(scene, spp=spp, pattern=pattern, outputs=("image",)).image,
            render_whitted(scene, spp=spp, pattern=pattern).image)


def _fails(xs, errs, baseline_x):
    """The failing x nearest the baseline on each side (None where none fails)."""
    lo = [x for x, e in zip(xs, errs) if x < baseline_x and e > FAIL_RELMSE]
    hi = [x for x, e in zip(xs, errs) if x > baseline_x and e > FAIL_RELMSE]
    return (max(lo) if lo else None), (min(hi) if hi else None)


def sweep_geometry(kind: str) -> dict:
    if kind == "scale":
        xs = [1e-6, 1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6]
        make = lambda x: _base(x)
        base_x = 1.0
    else:
        xs = [10.0, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7]
        make = lambda x: _base(1.0, (x, x, x))
        base_x = 0.0
    t0, m0 = _render_both(_base(1.0))
    series = {"tracer": [], "Mitsuba": []}
    for x in xs:
        t, m = _render_both(make(x))
        series["tracer"].append({"x": x, "error": _rel(t, t0)})
        series["Mitsuba"].append({"x": x, "error": _rel(m, m0)})
        print(f"{kind} {x:g}: tracer {series['tracer'][-1]['error']:.2e}  Mitsuba {series['Mitsuba'][-1]['error']:.2e}",
              flush=True)
    fails = {}
    for label, rows in series.items():
        lo, hi = _fails([r["x"] for r in rows], [r["error"] for r in rows], base_x)
        for v, side in ((lo, "small"), (hi, "large")):
            if v is not None:
                fails[f"{label} ({side})" if kind == "scale" else label] = v
    title = "Error against scene scale" if kind == "scale" else "Error against distance from the origin"
    return {"title": title, "xlabel": "scale factor" if kind == "scale" else "translation along (1, 1, 1)",
            "ylabel": "relative MSE vs own unperturbed image", "logx": True, "series": series, "fails_at": fails,
            "note": f"A point fails above relative MSE {FAIL_RELMSE:g}. "
                    + ("Both scale every offset with the scene." if kind == "scale" else
                       "Mitsuba computes in float32: at 1e5 its ulp is 0.008, and hit points, offsets and shadow rays drift.")}


def sweep_depth() -> dict:
    import scenes
    import tracer
    from reference.render import render_whitted
    s = scenes.load(ROOT / "scenes/canonical/facing_mirrors.toml")
    deep_t = tracer.render(scenes.with_overrides(s, max_depth=20), outputs=("image",)).image
    deep_m = render_whitted(scenes.with_overrides(s, max_depth=20)).image
    series = {"tracer": [], "Mitsuba": [], "tracer vs Mitsuba": []}
    for d in range(0, 11):
        sd = scenes.with_overrides(s, max_depth=d)
        t, m = tracer.render(sd, outputs=("image",)).image, render_whitted(sd).image
        series["tracer"].append({"x": d, "error": _rel(t, deep_t)})
        series["Mitsuba"].append({"x": d, "error": _rel(m, deep_m)})
        series["tracer vs Mitsuba"].append({"x": d, "error": _rel(t, m)})
    return {"title": "Error against max depth (facing mirrors)", "xlabel": "max depth", "logx": False,
            "ylabel": "relative MSE vs depth 20", "series": series, "fails_at": {},
            "note": "Both converge to the depth-20 image at the same rate; their mutual error stays at float32 level."}


def sweep_spp() -> dict:
    import scenes
    import tracer
    from reference import store
    from reference.render import render_whitted
    s = scenes.load(ROOT / "scenes/canonical/glass_sphere.toml")
    ref = store.load(s)
    series = {"tracer": [], "Mitsuba": []}
    for spp in (1, 4, 16, 64, 256):
        img = tracer.render(s, spp=spp, pattern="jittered", seed=spp, outputs=("image",)).image
        series["tracer"].append({"x": spp, "error": _rel(img, ref.converged)})
        series["Mitsuba"].append({"x": spp, "error": _rel(render_whitted(s, spp=spp, pattern="jittered", seed=spp).image, ref.converged)})
    return {"title": "Error against spp (glass sphere)", "xlabel": "samples per pixel", "logx": True,
            "ylabel": "relative MSE vs converged", "series": series, "fails_at": {},
            "note": "Both fall as 1/spp until the 1024-spp reference's own noise is reached."}


def sweep_ior() -> dict:
    import dataclasses
    import scenes
    s = scenes.load(ROOT / "scenes/canonical/glass_sphere.toml")
    series = {"tracer vs Mitsuba (relative MSE)": [], "mismatched pixel fraction": []}
    fails = {}
    for ior in (1.0, 1.1, 1.33, 1.5, 1.8, 2.0, 2.4, 3.0, 4.0):
        mats = {k: (dataclasses.replace(m, ior_inside=ior) if m.kind == "glass" else m) for k, m in s.materials.items()}
        t, m = _render_both(dataclasses.replace(s, materials=mats))
        frac = float((np.abs(t - m) > 1e-4 + 1e-3 * np.abs(m)).any(-1).mean())
        series["tracer vs Mitsuba (relative MSE)"].append({"x": ior, "error": _rel(t, m)})
        series["mismatched pixel fraction"].append({"x": ior, "error": frac})
        if frac > 0.01 and "tracer vs Mitsuba" not in fails:
            fails["tracer vs Mitsuba"] = ior
    return {"title": "Tracer against Mitsuba as the IOR grows", "xlabel": "IOR", "logx": False,
            "ylabel": "difference", "series": series, "fails_at": fails,
            "note": "The mark is where more than 1 % of pixels differ: grazing rays inside glass bounce more as the IOR grows."}


def stress_table() -> list[dict]:
    import scenes
    import tracer
    from reference import gate, store
    rows = []
    for p in scenes.stress():
        s = scenes.load(p)
        r = tracer.render(s)
        row = {"scene": s.name, "finite": bool(np.isfinite(r.image).all() and r.stats["nonfinite_samples"] == 0)}
        expected = gate.expected_difference(s.name)
        try:
            ref = store.load(s, kinds=("exact",))
            v = gate.evaluate(s, gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs), ref, mode="exact")
            row.update(gated=True, result="pass" if v.passed else f"fail: {v.worst}",
                       note=expected or "", as_documented=(v.passed != bool(expected)))
        except store.MissingReference as exc:
            row.update(gated=False, result=str(exc), note=expected or "", as_documented=False)
        rows.append(row)
        print(f"{s.name:22s} finite {row['finite']}  {row['result']}", flush=True)
    return rows


def run() -> dict:
    """Every sweep and the stress table (the main job calls this too)."""
    t0 = time.perf_counter()
    from reports.runinfo import machine, versions
    sweeps = {"scale": sweep_geometry("scale"), "distance": sweep_geometry("distance"), "depth": sweep_depth(),
              "spp": sweep_spp(), "ior": sweep_ior()}
    return {"generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "machine": machine(),
            "versions": versions(), "fail_relative_mse": FAIL_RELMSE, "sweeps": sweeps, "stress": stress_table(),
            "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m reports.stability", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(OUT / "stability.json"))
    args = ap.parse_args(argv)
    result = run()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    for name, sw in result["sweeps"].items():
        print(f"{name}: fails at {sw['fails_at'] or 'nowhere in range'}")
    print(f"wrote {args.out} in {result['seconds']:.0f} s; `make report` charts it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
