"""A render worker for another revision of the whole tracer (reports/bench.py --against REV).

    python -S reports/anchors/rev_worker.py WORKTREE CORE_SO SITE_PACKAGES

``-S``: no .pth files, so the editable install's import hook does not send ``import tracer`` to this
checkout; the revision's own package (WORKTREE/tracer) and its core (CORE_SO) are used, with this venv's
site-packages for numpy and the rest. The protocol is core_worker.py's.
"""
import sys

from core_worker import load_core, serve  # beside this file (sys.path[0])

tree, so, site = sys.argv[1:4]
sys.path[1:1] = [tree]
sys.path.append(site)
mod = load_core(so)
import scenes  # noqa: E402
import tracer  # noqa: E402

assert tracer.__file__.startswith(tree) and sys.modules["tracer.render"]._core is mod, tracer.__file__
sys.exit(serve(tracer, scenes))
