"""Minimal PLY (ASCII and binary) and OBJ readers: positions and polygon faces, nothing else.

Counts are checked against the format's limits from the header, before anything is read, so a file that
claims a billion vertices costs nothing.
"""
from __future__ import annotations

import numpy as np

from .fields import MAX_TRIANGLES, MAX_VERTICES


class MeshReadError(ValueError):
    pass


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _fan(polys: list[list[int]]) -> np.ndarray:
    tris = [(p[0], p[k], p[k + 1]) for p in polys for k in range(1, len(p) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def read_ply(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshReadError("not a PLY file (no 'ply' magic or no 'end_header')")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[end + len("end_header"):]
    body = body[1:] if body[:1] == b"\n" else body[2:] if body[:2] == b"\r\n" else body
    fmt, elements = None, []
    for line in header[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "element" and len(tok) == 3:
            try:
                count = int(tok[2])
            except ValueError:
                raise MeshReadError(f"PLY element {tok[1]!r} has a count that is not an integer ({tok[2][:40]!r})") from None
            limit = MAX_VERTICES if tok[1] == "vertex" else MAX_TRIANGLES
            if not 0 <= count <= limit:
                raise MeshReadError(f"PLY element {tok[1]!r} claims {_count(count)} entries; "
                                    f"the limit is 0 to {limit}")
            elements.append((tok[1], count, []))
        elif tok[0] == "property" and elements:
            if tok[1] == "list" and len(tok) == 5:
                elements[-1][2].append((tok[4], "list", _PLY_TYPES.get(tok[2]), _PLY_TYPES.get(tok[3])))
            elif len(tok) == 3:
                elements[-1][2].append((tok[2], "scalar", _PLY_TYPES.get(tok[1]), None))
            else:
                raise MeshReadError(f"cannot parse PLY header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshReadError(f"unsupported PLY format {fmt!r}")
    for name, _, props in elements:
        for p in props:
            if p[2] is None or (p[1] == "list" and p[3] is None):
                raise MeshReadError(f"unknown property type in PLY element {name!r}")
        if name == "vertex" and any(p[1] == "list" for p in props):
            raise MeshReadError("the PLY vertex element has a list property; only scalar x, y, z are read")
        if name == "vertex" and not all(c in [p[0] for p in props] for c in "xyz"):
            raise MeshReadError("the PLY vertex element has no x, y and z properties")
        if name == "face" and [p[1] for p in props].count("list") != 1:
            raise MeshReadError("the PLY face element needs exactly one list property (vertex_indices)")
    verts, faces, triangles = None, [], None
    face_lines = None  # ASCII: each face's line in the file
    if fmt == "ascii":
        tokens, token_line = [], []
        first = len(header) + 2  # the body's first line: after the header and its end_header line
        for i, text in enumerate(body.split(b"\n")):
            tok = text.split()
            tokens += tok
            token_line += [first + i] * len(tok)
        pos = 0
        for name, count, props in elements:
            rows, lines = [], []
            for _ in range(count):
                lines.append(token_line[pos] if pos < len(token_line) else None)
                row = []
                for pname, pkind, _, _ in props:
                    if pkind == "list":
                        n = int(tokens[pos]); pos += 1
                        row.append([int(t) for t in tokens[pos:pos + n]]); pos += n
                    else:
                        row.append(float(tokens[pos])); pos += 1
                rows.append(row)
            if name == "vertex":
                names = [p[0] for p in props]
                verts = np.array([[r[names.index(c)] for c in "xyz"] for r in rows], dtype=np.float64)
            elif name == "face":
                li = [p[1] for p in props].index("list")
                faces = [r[li] for r in rows]
                face_lines = lines
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        off = 0
        for name, count, props in elements:
            if all(p[1] == "scalar" for p in props):
                dt = np.dtype([(p[0], endian + p[2]) for p in props])
                if off + dt.itemsize * count > len(body):
                    raise MeshReadError(f"PLY file is shorter than its {count} {name} entries")
                arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
                off += dt.itemsize * count
                if name == "vertex":
                    verts = np.stack([arr[c].astype(np.float64) for c in "xyz"], axis=1)
            else:
                rows = None
                if len(props) == 1:  # the usual face element: try all-triangles in one read
                    _, _, ct, it = props[0]
                    dt = np.dtype([("n", endian + ct), ("i", endian + it, (3,))])
                    if off + dt.itemsize * count <= len(body):
                        arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
                        if (arr["n"] == 3).all():
                            rows = []
                            off += dt.itemsize * count
                            if name == "face":  # stays an array: no Python list per triangle
                                triangles = arr["i"].astype(np.int64)
                if rows is None:
                    rows = []
                    for _ in range(count):
                        row = []
                        for pname, pkind, ct, it in props:
                            if pkind == "list":
                                cdt = np.dtype(endian + ct)
                                n = int(np.frombuffer(body, cdt, 1, off)[0]); off += cdt.itemsize
                                idt = np.dtype(endian + it)
                                row.append(np.frombuffer(body, idt, n, off).tolist()); off += idt.itemsize * n
                            else:
                                sdt = np.dtype(endian + ct)
                                row.append(np.frombuffer(body, sdt, 1, off)[0]); off += sdt.itemsize
                        rows.append(row)
                if name == "face" and triangles is None:
                    faces = [r[[p[1] for p in props].index("list")] for r in rows]
    if verts is None:
        raise MeshReadError("PLY file has no vertex element with x, y, z")
    n = len(verts)
    if triangles is not None:
        bad = np.nonzero(((triangles < 0) | (triangles >= n)).any(1))[0]
        if len(bad):
            k = int(bad[0])
            i = next(int(v) for v in triangles[k] if not 0 <= v < n)
            raise MeshReadError(f"face {k}: vertex index {_count(i)} is out of range ({n} vertices)")
    else:
        for k, f in enumerate(faces):
            for v in f:
                if not 0 <= v < n:
                    line = f"line {face_lines[k]}: " if face_lines and face_lines[k] else ""
                    raise MeshReadError(f"{line}face {k}: vertex index {_count(int(v))} is out of range ({n} vertices)")
            if len(f) < 3:
                line = f"line {face_lines[k]}: " if face_lines and face_lines[k] else ""
                raise MeshReadError(f"{line}face {k}: a face needs 3 or more vertices (got {len(f)})")
    return verts, (triangles if triangles is not None else _fan(faces))


def _count(n: int) -> str:
    return str(n) if abs(n) < 10 ** 15 else f"a {len(str(abs(n)))}-digit number of"


def read_obj(text: str) -> tuple[np.ndarray, np.ndarray]:
    verts, polys = [], []
    for lineno, line in enumerate(text.splitlines(), 1):
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            if len(tok) < 4:
                raise MeshReadError(f"line {lineno}: a vertex needs x y z")
            verts.append([float(t) for t in tok[1:4]])
            if len(verts) > MAX_VERTICES:
                raise MeshReadError(f"OBJ file has more than {MAX_VERTICES} vertices")
        elif tok[0] == "f":
            idx = []
            for t in tok[1:]:
                i = int(t.split("/")[0])
                if i == 0 or abs(i) > len(verts):
                    raise MeshReadError(f"line {lineno}: face {len(polys)}: vertex index {_count(i)} is out of "
                                        f"range ({len(verts)} vertices so far)")
                idx.append(i - 1 if i > 0 else len(verts) + i)
            if len(idx) < 3:
                raise MeshReadError(f"line {lineno}: face {len(polys)}: a face needs 3 or more vertices")
            polys.append(idx)
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), _fan(polys)


def read_mesh(data: bytes, suffix: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        if suffix == ".ply":
            return read_ply(data)
        if suffix == ".obj":
            return read_obj(data.decode("utf-8", "replace"))
    except MeshReadError:
        raise
    except (ValueError, IndexError, TypeError, UnicodeError, OverflowError) as exc:  # truncated or garbled file
        raise MeshReadError(f"cannot parse the mesh file ({exc})") from None
    raise MeshReadError(f"unsupported mesh file type {suffix!r} (use .ply or .obj)")


def write_ply(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY, as the scene tools write them."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    f["n"], f["i"] = 3, faces
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(head.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(f.tobytes())
