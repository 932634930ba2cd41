"""Runs the built-in tracer's command line, then scales its image: a wrong tracer for the gate's tests.

    python tests/tracers/scaled.py FACTOR render SCENE -o OUT ...
"""
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from scenes.images import read_exr, write_exr  # noqa: E402

factor, args = float(sys.argv[1]), sys.argv[2:]
subprocess.run([sys.executable, "-m", "tracer", *args], check=True)
out = args[args.index("-o") + 1]
write_exr(out, read_exr(out) * factor)
