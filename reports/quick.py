"""The main job's quick speed-against-accuracy sweep: every canonical scene at its own size, the tracer and
Mitsuba's Whitted-like integrator at a few spp, runs alternating (tracer, Mitsuba, tracer, ...) so that both
see the machine's noise alike, error against the stored converged reference.

It has the shape of ``make bench``'s error-against-time part (``scenes``, ``summary``, ``table``), so the
report charts either; ``make bench`` is the thorough run (512 x 512, 1 to 256 spp, five runs, scaling).
"""
from __future__ import annotations

import statistics
import time

SPPS = (1, 4, 16, 64)
REPEATS = 3
TRACER, MITSUBA = "tracer (2 threads)", "Mitsuba llvm"


def sweep(paths, spps=SPPS, repeats: int = REPEATS, progress=None) -> dict:
    import scenes
    import tracer
    from reference import store

    from .bench import _errors, mitsuba_run, set_mi_threads, summarize, table_row, time_to_equal_error, tracer_run
    set_mi_threads(2)
    t0 = time.perf_counter()
    data, table = {}, []
    for i, p in enumerate(paths):
        s = scenes.load(p)
        ref = store.load(s, kinds=("exact", "converged"))
        core = tracer.prepare(s)
        mitsuba_run(s, 1, seed=99)  # compiles the kernel: the first call is not a measurement
        series = {TRACER: [], MITSUBA: []}
        for spp in spps:
            tt, mt = [], []
            for _ in range(repeats):  # alternating, so that both renderers see the same noise
                t, r = tracer_run(s, spp, 2, core, seed=spp)
                tt.append(t)
                m, mr = mitsuba_run(s, spp, seed=spp)
                mt.append(m)
            series[TRACER].append({"spp": spp, "seconds": statistics.median(tt), **_errors(s, r.image, ref)})
            series[MITSUBA].append({"spp": spp, "seconds": statistics.median(mt), **_errors(s, mr.image, ref)})
        tr, mi = series[TRACER], series[MITSUBA]
        ratio = time_to_equal_error(tr, mi, at_spp=max(spps))
        table.append(table_row(s.name, tr, mi, ratio))
        data[s.name] = {"series": series, "time_to_equal_error_ratio": ratio}
        if progress:
            progress(i + 1, len(paths), s.name)
    summary = summarize(data, spps, (TRACER, MITSUBA))
    return {"kind": "quick", "settings": {"spps": list(spps), "repeats": repeats, "size": "each scene's own",
                                          "alternating": True},
            "scenes": data, "summary": summary, "table": table, "seconds": time.perf_counter() - t0}
