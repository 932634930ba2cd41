"""Where and with what a run was made: the commit, the machine, the versions (every results file records them)."""
from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def git_commit() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return (r.stdout.strip() + ("+dirty" if dirty else "")) if r.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from tracer import _core
    return {"cpu": cpu, "cores": os.cpu_count(), "system": platform.platform(), "python": platform.python_version(),
            "simd": _core.SIMD}


NOT_LOADED = "not loaded: every reference this run used was stored"


def versions(load: bool = True) -> dict:
    """The versions and the Mitsuba variant. ``load=False``: a run that never needed Mitsuba (its references
    all stored) is not made to import it only to name it (a second or more): the versions then come from
    the installed packages, and the variant is None."""
    from reference import integrator, store
    common = {"integrator_version": integrator.VERSION, "translator_version": store.TRANSLATOR_VERSION,
              "numpy": np.__version__}
    if not load and "mitsuba" not in sys.modules:
        from importlib.metadata import PackageNotFoundError, version
        try:
            mv, dv = version("mitsuba"), version("drjit")
        except PackageNotFoundError:
            mv = dv = None
        return {"mitsuba": mv, "drjit": dv, "variant": None, "variant_reason": NOT_LOADED, **common}
    import drjit
    import mitsuba

    from reference.variant import choose
    c = choose()
    return {"mitsuba": mitsuba.__version__, "drjit": drjit.__version__, "variant": c.variant,
            "variant_reason": c.reason, **common}
