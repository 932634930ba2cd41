"""A tracer that misbehaves on purpose, one way per MODE, for the external route's tests.

    python tests/tracers/bad_tracer.py MODE SCENE_JSON OUT

Modes that write an image first render the scene correctly with the NumPy example, then spoil it.
"""
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
mode, scene_json, out = sys.argv[1], sys.argv[2], sys.argv[3]


def write_exr(path, channels):
    import OpenEXR
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels) as f:
        f.write(path)


def good_image():
    tmp = out + ".good.exr"
    subprocess.run([sys.executable, str(ROOT / "examples" / "numpy_whitted.py"), scene_json, tmp], check=True)
    import OpenEXR
    with OpenEXR.File(tmp, separate_channels=False) as f:
        return np.array(f.channels()["RGB"].pixels, dtype=np.float32)


cam = json.load(open(scene_json))["camera"]
H, W = cam["height"], cam["width"]
if mode == "exit":
    print("bad_tracer: cannot open the scene (planted)", file=sys.stderr)
    sys.exit(3)
elif mode == "sleep":
    time.sleep(60)
elif mode == "nothing":
    pass
elif mode == "text":
    Path(out).write_text("P3 this is not an image\n")
elif mode == "png":  # an sRGB-encoded 8-bit PNG under the EXR's name
    sys.path.insert(0, str(ROOT))
    from scenes.images import srgb_encode, write_png
    write_png(out, srgb_encode(good_image()))
elif mode == "resolution":
    write_exr(out, {"RGB": np.zeros((H // 2, W // 2, 3), np.float32)})
elif mode == "channels":
    write_exr(out, {"Y": np.zeros((H, W), np.float32)})
elif mode == "nan":
    img = good_image()
    img[3, 4] = np.nan
    img[5, 6, 1] = np.inf
    write_exr(out, {"RGB": img})
elif mode == "srgb":  # linear radiance replaced by its sRGB encoding, still in an EXR
    sys.path.insert(0, str(ROOT))
    from scenes.images import srgb_encode
    write_exr(out, {"RGB": (srgb_encode(good_image()) / 255.0).astype(np.float32)})
elif mode.startswith("component_"):  # a good image with a bad component layer beside it
    img = good_image()
    ch = {"RGB": img}
    if mode == "component_partial":
        ch.update({"direct.R": np.ascontiguousarray(img[..., 0]), "direct.G": np.ascontiguousarray(img[..., 1])})
    else:
        name = "refraction" if mode == "component_nan" else "reflection"
        layer = np.zeros_like(img)
        layer[2, 3, 0] = np.nan if mode == "component_nan" else -1.0
        ch.update({f"{name}.{c}": np.ascontiguousarray(layer[..., i]) for i, c in enumerate("RGB")})  # OpenEXR
        # reads an array's memory as it lies: a strided view would be written scrambled
    write_exr(out, ch)
else:
    sys.exit(f"unknown mode {mode}")
