"""A render worker for another revision of the whole tracer (reports/bench.py --against REV).

    python -S reports/anchors/rev_worker.py WORKTREE CORE_SO SITE_PACKAGES

``-S``: no .pth files, so the editable install's import hook does not send ``import tracer`` to this
checkout; the revision's own package (WORKTREE/tracer) and its core (CORE_SO) are used, with this venv's
site-packages for numpy and the rest. The protocol is core_worker.py's.
"""
import importlib.util
import json
import sys

tree, so, site = sys.argv[1:4]
sys.path[:0] = [tree]
sys.path.append(site)
spec = importlib.util.spec_from_file_location("tracer._core", so)
mod = importlib.util.module_from_spec(spec)
sys.modules["tracer._core"] = mod
spec.loader.exec_module(mod)
import dataclasses  # noqa: E402

import scenes  # noqa: E402
import tracer  # noqa: E402

assert tracer.__file__.startswith(tree) and sys.modules["tracer.render"]._core is mod, tracer.__file__
cores = {}
for line in sys.stdin:
    req = json.loads(line)
    s = scenes.load(req["scene"])
    w, h = req["size"]
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=w, height=h))
    key = (req["scene"], w, h)
    if key not in cores:
        cores[key] = tracer.prepare(s)
    r = tracer.render(s, spp=req["spp"], pattern="jittered", threads=req["threads"], core=cores[key])
    print(json.dumps({"seconds": r.stats["seconds"], "sum": float(r.image.astype("float64").sum())}), flush=True)
