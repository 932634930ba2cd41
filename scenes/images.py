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
    """Reads the RGB channels of an EXR file as H x W x 3 float32 (or a named single channel or layer)."""
    path = Path(path)
    chans = _decoded(path)
    if channel in chans:
        a = chans[channel]
    elif channel == "RGB" and all(c in chans for c in ("R", "G", "B")):
        a = np.stack([chans[c] for c in "RGB"], axis=-1)
    elif channel == "RGB" and "RGBA" in chans:
        a = chans["RGBA"][..., :3]
    else:
        raise ImageError(f"{path}: no channel {channel!r} (has {', '.join(chans)})")
    return np.array(a, dtype=np.float32, order="C")  # a copy: the decoded file is kept for the next channel


_DECODED: dict = {}  # the last file decoded, by (path, inode, size, mtime): its channels


def _decoded(path: Path) -> dict:
    """Every channel of one EXR file, decoded once: reading a reference's image, AOVs, components and
    conditioning channels one by one decoded the whole file each time (most of a gate run's own time)."""
    import OpenEXR
    try:
        st = path.stat()
    except OSError:
        raise ImageError(f"{path}: file does not exist") from None
    if not path.is_file():
        raise ImageError(f"{path}: file does not exist")
    key = (str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    if key in _DECODED:
        return _DECODED[key]
    try:
        with OpenEXR.File(str(path), separate_channels=False) as f:
            chans = {name: np.asarray(c.pixels) for name, c in f.channels().items()}
    except Exception as exc:  # OpenEXR raises plain exceptions for corrupt files
        raise ImageError(f"{path}: not a readable EXR file ({exc})") from None
    _DECODED.clear()
    _DECODED[key] = chans
    return chans


EXR_PIXEL_TYPES = {0: "uint", 1: "half", 2: "float"}
MAX_HEADER = 1 << 20  # bytes of attributes read at most


def exr_header(path) -> dict:
    """The first part's header of an EXR file, read from its bytes without decoding any pixel: ``width``,
    ``height``, ``channels`` ({name: "uint" | "half" | "float"}), and the layout flags ``tiled``,
    ``multipart`` and ``deep``. Raises ImageError for a file that is not an EXR or whose header is cut."""
    import struct
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(8)
        if len(head) < 8 or head[:4] != b"\x76\x2f\x31\x01":
            raise ImageError(f"{path}: not an EXR file")
        flags = struct.unpack("<I", head[4:])[0]
        data = f.read(MAX_HEADER)
    out = {"tiled": bool(flags & 0x200), "deep": bool(flags & 0x800), "multipart": bool(flags & 0x1000),
           "channels": {}, "width": None, "height": None}
    pos = 0

    def cstr():
        nonlocal pos
        end = data.find(b"\0", pos)
        if end < 0:
            raise ImageError(f"{path}: the EXR header is cut short")
        s = data[pos:end].decode("latin-1")
        pos = end + 1
        return s

    while True:
        name = cstr()
        if not name:
            break
        kind = cstr()
        if pos + 4 > len(data):
            raise ImageError(f"{path}: the EXR header is cut short")
        size = struct.unpack_from("<i", data, pos)[0]
        pos += 4
        if size < 0 or pos + size > len(data):
            raise ImageError(f"{path}: the EXR header is cut short")
        value = data[pos:pos + size]
        pos += size
        if name == "dataWindow" and kind == "box2i" and size == 16:
            x0, y0, x1, y1 = struct.unpack("<4i", value)
            out["width"], out["height"] = x1 - x0 + 1, y1 - y0 + 1
        elif name == "channels" and kind == "chlist":
            q = 0
            while q < len(value) and value[q] != 0:
                end = value.index(b"\0", q)
                ch = value[q:end].decode("latin-1")
                q = end + 1
                ptype, _, xs, ys = struct.unpack_from("<iiii", value, q)  # pLinear + 3 reserved in the second
                q += 16
                out["channels"][ch] = EXR_PIXEL_TYPES.get(ptype, f"type {ptype}")
                if (xs, ys) != (1, 1):
                    out.setdefault("subsampled", []).append(ch)
    if out["width"] is None:
        raise ImageError(f"{path}: the EXR header has no dataWindow")
    if out["multipart"]:  # further headers follow the first, up to an empty one
        parts = 1
        try:
            while pos < len(data) and data[pos] != 0:
                while cstr():
                    cstr()
                    pos += 4 + struct.unpack_from("<i", data, pos)[0]
                parts += 1
        except struct.error:
            raise ImageError(f"{path}: the EXR header is cut short") from None
        out["parts"] = parts
    else:
        out["parts"] = 1
    return out


def component_channels(components: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """An image's components (SPEC.md, "Image components") as EXR layers: ``direct.R``, ``direct.G`` ..."""
    return {f"{c}.{ch}": components[c][..., i] for c in components for i, ch in enumerate("RGB")}


def exr_channel_names(path) -> set[str]:
    """The names of every channel of an EXR file ('R', 'direct.R', ...), from its header alone."""
    return set(exr_header(path)["channels"])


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
    raw = np.concatenate([np.zeros((h, 1), np.uint8), a.reshape(h, -1)], axis=1).tobytes()  # filter 0 a row

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 1)) + chunk(b"IEND", b""))  # level 1: half of 6's time, 1/5 more bytes
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
