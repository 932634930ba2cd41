"""A fake tracer that misbehaves at random, for the hostile-tracer fuzz (tests/test_hostile.py).

    hostile_tracer.py PLAN MARKER {scene} {out} {spp} {pattern}

picks one behaviour per scene: PLAN is a JSON file {scene name: behaviour} (the fuzz deals them), or a
number, a seed for ``pick`` (to try one by hand). Some behaviours end with the correct image (made by the
built-in tracer) after misbehaving on the side, the others never give one. Every process it leaves
behind carries MARKER in its command line, so that the test can look for survivors.
"""
from __future__ import annotations

import hashlib
import os
import signal
import struct
import subprocess
import sys
import time

# behaviour -> does the scene end with the correct image (the gate then passes it)?
BEHAVIOURS = {
    "good": True,
    "slow": True,  # writes after a while, within the timeout
    "fork": True,  # a background child keeps the pipes open
    "detach": True,  # a child in a session of its own, its output closed
    "flood": True,  # 40 MB on stdout and on stderr
    "control": False,  # control characters on stderr, then exit 3
    "crash": False,  # SIGSEGV
    "exit": False,  # exit 1
    "hang": False,  # sleeps past the timeout, its child with it
    "huge": False,  # an EXR declaring 60000 x 60000 pixels
    "odd_size": False,  # a valid EXR of another size
    "partial": False,  # the first half of a good EXR
    "wrong_file": False,  # writes beside {out}, not to it
    "nan_layer": False,  # a good image with a NaN in it
    "bad_component": False,  # a component layer of another size
}


def pick(seed: int, scene: str) -> str:
    h = hashlib.sha256(f"{seed}:{scene}".encode()).digest()
    names = sorted(BEHAVIOURS)
    return names[int.from_bytes(h[:4], "little") % len(names)]


def sleeper(marker: str, seconds: int, **kw) -> subprocess.Popen:
    return subprocess.Popen(["sh", "-c", f"sleep {seconds}", marker], **kw)


def good_image(scene: str, out: str, spp: str, pattern: str) -> None:
    subprocess.run([sys.executable, "-m", "tracer", "render", scene, "-o", out, "--spp", spp, "--pattern", pattern,
                    "--force"], check=True, stdout=subprocess.DEVNULL)


def main() -> int:
    plan, marker, scene, out, spp, pattern = sys.argv[1:7]
    name = os.path.splitext(os.path.basename(scene))[0]
    if plan.isdigit():
        b = pick(int(plan), name)
    else:
        import json
        with open(plan) as f:
            b = json.load(f)[name]
    print(f"hostile tracer: {b}", file=sys.stderr, flush=True)
    if b == "slow":
        time.sleep(1.5)
    elif b == "fork":
        sleeper(marker, 300)  # inherits stdout and stderr
    elif b == "detach":
        sleeper(marker, 300, start_new_session=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL)
    elif b == "flood":
        chunk = b"y" * (1 << 20)
        for _ in range(40):
            sys.stdout.buffer.write(chunk)
            sys.stderr.buffer.write(chunk)
    elif b == "control":
        sys.stderr.write("\x1b[31mfatal\x1b[0m \x07\x00 bell\n")
        return 3
    elif b == "crash":
        sys.stderr.flush()
        os.kill(os.getpid(), signal.SIGSEGV)
    elif b == "exit":
        return 1
    elif b == "hang":
        sleeper(marker, 300)
        time.sleep(300)
    if BEHAVIOURS[b]:
        good_image(scene, out, spp, pattern)
        return 0
    import numpy as np

    from scenes.images import read_exr, write_exr
    good_image(scene, out, spp, pattern)
    img = read_exr(out)
    if b == "huge":
        data = bytearray(open(out, "rb").read())
        i = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
        data[i:i + 16] = struct.pack("<4i", 0, 0, 59999, 59999)
        open(out, "wb").write(bytes(data))
    elif b == "odd_size":
        write_exr(out, img[:-3, :-5])
    elif b == "partial":
        data = open(out, "rb").read()
        open(out, "wb").write(data[:len(data) // 2])
    elif b == "wrong_file":
        os.replace(out, out + ".mine.exr")
    elif b == "nan_layer":
        img = img.copy()
        img[3, 4, 1] = np.nan
        write_exr(out, img)
    elif b == "bad_component":
        small = img[::2, ::2, 0].astype(np.float32)
        write_exr(out, img, extra={"direct.R": small, "direct.G": small, "direct.B": small})
    return 1 if b == "exit" else 0


if __name__ == "__main__":
    sys.exit(main())
