"""A render worker for the bench's A/B of two builds of the core (reports/bench.py, part "recorder").

    python reports/anchors/core_worker.py CORE_SO

Loads the tracer with ``tracer._core`` taken from CORE_SO (another build of the same sources), then reads
JSON requests from stdin, one per line ({"scene": path, "spp": n, "threads": t, "size": [w, h]}), renders,
and answers each with the core's own render time. One process per build, so both stay loaded and warm.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import json
import sys


def load_core(so: str):
    """Puts the core module at ``so`` in place of tracer._core (before ``import tracer``: its
    ``from . import _core`` then takes this one)."""
    spec = importlib.util.spec_from_file_location("tracer._core", so)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["tracer._core"] = mod
    spec.loader.exec_module(mod)
    return mod


def output_digests(r) -> dict:
    """A sha256 of each output of render ``r`` (its bytes, dtype and shape): reports/identity.py."""
    import hashlib

    import numpy as np
    named = {"image": r.image, "variance": r.variance, **{f"aov {k}": v for k, v in r.aovs.items()},
             **{f"component {k}": v for k, v in r.components.items()},
             **{f"component variance {k}": v for k, v in r.component_variance.items()}}
    out = {}
    for name, a in named.items():
        a = np.ascontiguousarray(a)
        out[name] = hashlib.sha256(f"{a.dtype}{a.shape}".encode() + a.tobytes()).hexdigest()
    return out


def serve(tracer, scenes) -> int:
    """Answers render requests from stdin with the given tracer package, until stdin closes. A request
    with "digests" renders the scene as it is (its own size, the given spp, pattern and seed) and answers
    with output_digests."""
    cores = {}
    for line in sys.stdin:
        req = json.loads(line)
        if req.get("digests"):
            s = scenes.load(req["scene"])
            r = tracer.render(s, spp=req["spp"], pattern=req["pattern"], seed=req["seed"], threads=req["threads"])
            print(json.dumps({"digests": output_digests(r)}), flush=True)
            continue
        s = scenes.load(req["scene"])
        w, h = req["size"]
        s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=w, height=h))
        key = (req["scene"], w, h)
        if key not in cores:
            cores[key] = tracer.prepare(s)
        r = tracer.render(s, spp=req["spp"], pattern="jittered", threads=req["threads"], core=cores[key])
        print(json.dumps({"seconds": r.stats["seconds"], "sum": float(r.image.astype("float64").sum())}), flush=True)
    return 0


def main() -> int:
    mod = load_core(sys.argv[1])
    import scenes
    import tracer
    assert sys.modules["tracer.render"]._core is mod  # the build under test, not the installed one
    return serve(tracer, scenes)


if __name__ == "__main__":
    sys.exit(main())
