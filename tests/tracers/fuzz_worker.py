"""Renders each scene text of a JSON list with the tracer and the reference; one JSON line per scene.

    python tests/tracers/fuzz_worker.py scenes.json [--mitsuba]

outcome: "ok" (a finite image), "refused" (a SceneError: the scene is not valid after all, e.g. over the
ray budget), "overflow" (RenderError: refused, not passed on), or "nonfinite" (an Inf or NaN reached the
image silently: a bug).
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
import scenes  # noqa: E402
import tracer  # noqa: E402

texts = json.loads(Path(sys.argv[1]).read_text())
with_mitsuba = "--mitsuba" in sys.argv
for i, text in enumerate(texts):
    row = {"i": i}
    t0 = time.perf_counter()
    try:
        s = scenes.loads(text, f"fuzz_{i}.toml")
    except scenes.SceneError as exc:
        row.update(outcome="refused", why=str(exc)[:300], seconds=time.perf_counter() - t0)
        print(json.dumps(row), flush=True)
        continue
    try:
        r = tracer.render(s, threads=2)
        row["outcome"] = "ok" if np.isfinite(r.image).all() and np.isfinite(r.variance).all() else "nonfinite"
        row["rays"] = r.stats["rays"]
    except tracer.RenderError as exc:
        row.update(outcome="overflow", why=str(exc))
    row["seconds"] = time.perf_counter() - t0
    if with_mitsuba and row["outcome"] == "ok":
        from reference.render import render_whitted
        t1 = time.perf_counter()
        m = render_whitted(s)
        row["mitsuba_seconds"] = time.perf_counter() - t1
        row["mitsuba_finite"] = bool(np.isfinite(m.image).all())
    print(json.dumps(row), flush=True)
