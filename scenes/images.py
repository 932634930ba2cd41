"""Image files shared by every part: linear float32 EXR in and out, and sRGB PNG copies for people."""
from __future__ import annotations

import os
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np


class ImageError(ValueError):
    pass


def write_exr(path, image: np.ndarray, extra: dict[str, np.ndarray] | None = None) -> None:
    """Writes an H x W x 3 float32 linear image (plus optional H x W float channels) atomically."""
    import OpenEXR

    image = np.ascontiguousarray(image, dtype=np.float32)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageError(f"expected an H x W x 3 image, got shape {image.shape}")
    channels = {"RGB": image}
    for name, a in (extra or {}).items():
        channels[name] = np.ascontiguousarray(a, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".exr", dir=path.parent)
    os.close(fd)
    try:
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_exr(path, channel: str = "RGB") -> np.ndarray:
    """Reads the RGB channels of an EXR file as H x W x 3 float32 (or a named single channel)."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: file does not exist")
    try:
        with OpenEXR.File(str(path), separate_channels=False) as f:
            chans = f.channels()
            if channel in chans:
                a = np.asarray(chans[channel].pixels, dtype=np.float32)
            elif channel == "RGB" and all(c in chans for c in ("R", "G", "B")):
                a = np.stack([np.asarray(chans[c].pixels, np.float32) for c in "RGB"], axis=-1)
            elif channel == "RGB" and "RGBA" in chans:
                a = np.asarray(chans["RGBA"].pixels, dtype=np.float32)[..., :3]
            else:
                raise ImageError(f"{path}: no channel {channel!r} (has {', '.join(chans)})")
    except ImageError:
        raise
    except Exception as exc:  # OpenEXR raises plain exceptions for corrupt files
        raise ImageError(f"{path}: not a readable EXR file ({exc})") from None
    return np.ascontiguousarray(a)


def component_channels(components: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """An image's components (SPEC.md, "Image components") as EXR layers: ``direct.R``, ``direct.G`` ..."""
    return {f"{c}.{ch}": components[c][..., i] for c in components for i, ch in enumerate("RGB")}


def exr_channel_names(path) -> set[str]:
    """The names of every channel of an EXR file ('R', 'direct.R', ...)."""
    import OpenEXR
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            return set(f.channels())
    except Exception as exc:
        raise ImageError(f"{path}: not a readable EXR file ({exc})") from None


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear radiance to 8-bit sRGB (clipped to [0, 1] first)."""
    x = np.clip(np.nan_to_num(linear, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255).astype(np.uint8)


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    x = np.asarray(encoded, dtype=np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def write_png(path, rgb8: np.ndarray) -> None:
    """Writes an H x W x 3 (or H x W) uint8 array as PNG; no imaging library needed."""
    a = np.asarray(rgb8, dtype=np.uint8)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    h, w, _ = a.shape
    raw = b"".join(b"\x00" + a[y].tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
