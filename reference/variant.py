"""Chooses the Mitsuba variant before Mitsuba is imported, and says why.

Order: ``cuda_ad_rgb`` where a GPU works, ``llvm_ad_rgb`` where LLVM 16 or newer is found
(``DRJIT_LIBLLVM_PATH``, then the usual library paths; LLVM 14/15 crash Dr.Jit with "Cannot select:
fminimum"), else ``scalar_rgb``. ``WHITTED_MI_VARIANT`` forces one.
"""
from __future__ import annotations

import contextlib
import glob
import os
import re
import threading
from dataclasses import dataclass

_SEARCH = ["/usr/lib/x86_64-linux-gnu/libLLVM.so.*", "/usr/lib/x86_64-linux-gnu/libLLVM-*.so*",
           "/usr/lib/llvm-*/lib/libLLVM.so*", "/usr/lib64/libLLVM*.so*", "/usr/local/lib/libLLVM*.so*",
           "/opt/homebrew/opt/llvm/lib/libLLVM.dylib"]


@dataclass(frozen=True)
class Choice:
    variant: str
    reason: str
    llvm_path: str | None = None


def _llvm_major(path: str) -> int | None:
    m = re.search(r"libLLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path)) or re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def find_llvm() -> tuple[str | None, str]:
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env:
        major = _llvm_major(env)
        if os.path.exists(env) and (major is None or major >= 16):
            return env, f"DRJIT_LIBLLVM_PATH={env}"
        why = "does not exist" if not os.path.exists(env) else f"is LLVM {major} (16 or newer needed)"
        note = f"DRJIT_LIBLLVM_PATH={env} {why}; "
    else:
        note = ""
    # one name per library file (libLLVM-19.so is a link to libLLVM.so.19.1): its real path, in a fixed order,
    # so that the reason recorded in a reference's meta.json is the same from run to run
    found = sorted({os.path.realpath(p) for pat in _SEARCH for p in glob.glob(pat)},
                   key=lambda p: (-(_llvm_major(p) or 0), p))
    for p in found:
        if (_llvm_major(p) or 0) >= 16:
            return p, note + f"found {p}"
    seen = ", ".join(f"LLVM {_llvm_major(p)}" for p in found) or "none"
    return None, note + f"no LLVM 16+ library found (seen: {seen}; install Debian's libllvm19)"


def _gpu_present() -> bool:
    return os.path.exists("/dev/nvidia0") or os.path.exists("/dev/nvidiactl")


_chosen: Choice | None = None
_lock = threading.RLock()  # threads that render at once must not import Mitsuba half-way for each other


def choose() -> Choice:
    """Sets the variant (once per process) and returns it with the reason."""
    if _chosen is not None:
        return _chosen
    with _lock:
        return _choose()


def _choose() -> Choice:
    global _chosen
    if _chosen is not None:
        return _chosen
    forced = os.environ.get("WHITTED_MI_VARIANT")
    llvm, llvm_why = find_llvm()
    if llvm:
        os.environ["DRJIT_LIBLLVM_PATH"] = llvm  # must be set before drjit is imported
    import mitsuba as mi

    candidates = []
    if forced:
        candidates = [(forced, f"forced by WHITTED_MI_VARIANT={forced}")]
    else:
        if _gpu_present() and "cuda_ad_rgb" in mi.variants():
            candidates.append(("cuda_ad_rgb", "an NVIDIA GPU is present"))
        if llvm and "llvm_ad_rgb" in mi.variants():
            candidates.append(("llvm_ad_rgb", llvm_why))
        candidates.append(("scalar_rgb", f"fallback: {llvm_why}"))
    errors = []
    for variant, why in candidates:
        try:
            mi.set_variant(variant)
            if variant != "scalar_rgb":  # a first kernel proves the backend works
                import drjit as dr
                dr.eval(dr.arange(mi.Float, 4) * 2)
            _chosen = Choice(variant, why + ("; " + "; ".join(errors) if errors else ""), llvm)
            break
        except Exception as exc:  # an unusable backend: note it and fall back
            errors.append(f"{variant} failed: {exc}")
    else:
        raise RuntimeError("no Mitsuba variant works: " + "; ".join(errors))
    mi.set_log_level(mi.LogLevel.Error)
    return _chosen


def mitsuba():
    """The ``mitsuba`` module with the chosen variant set (inside ``scalar()``, on its thread: scalar_rgb)."""
    choose()
    import mitsuba as mi
    if _scalar_depth or mi.variant() != _chosen.variant:
        with _lock:  # another thread's scalar() block ends first
            if not _scalar_depth and mi.variant() != _chosen.variant:
                mi.set_variant(_chosen.variant)
    return mi


_scalar_depth = 0


@contextlib.contextmanager
def scalar():
    """Mitsuba switched to ``scalar_rgb`` for the duration (the ray-tree recorder walks one ray at a time).
    Objects made inside belong to scalar_rgb and must not leave. The chosen variant comes back when
    ``mitsuba()`` is next called, not on leaving: switching back reloads Mitsuba's Python modules (0.3 s
    each time), and a gate that explains many scenes would pay it twice a scene."""
    global _scalar_depth
    choose()
    import mitsuba as mi
    with _lock:
        _scalar_depth += 1
        try:
            if mi.variant() != "scalar_rgb":
                mi.set_variant("scalar_rgb")
            yield mi
        finally:
            _scalar_depth -= 1
