"""Reads a scene file, validates every key against ``scenes.fields`` and builds the model.

Every problem becomes a ``Problem`` naming the file, the key path and (where it can be found) the line;
the loader collects them all and raises one ``SceneError``. Nothing but ``SceneError`` escapes.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from . import fields as FD
from .errors import Problem, SceneError
from .meshio import MeshReadError, read_mesh
from .model import (Camera, Checker, Diffuse, DirectionalLight, Glass, Mesh, Mirror, PointLight,
                    Rectangle, RenderSettings, Scene, Sphere)

MAX_SCENE_BYTES = 64 << 20
_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\"'.-]+)\s*=")


def _line_index(text: str) -> dict[str, int]:
    """Best-effort map from key path to line number, for the usual layout of tables and [[arrays]]."""
    index: dict[str, int] = {}
    counters: dict[str, int] = {}
    prefix = ""
    for lineno, line in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line)
        if m:
            name = m.group(2).replace('"', "").replace("'", "").strip()
            if m.group(1) == "[[":
                counters[name] = counters.get(name, -1) + 1
                prefix = f"{name}[{counters[name]}]"
            else:
                prefix = name
            index.setdefault(prefix, lineno)
            continue
        m = _KEY.match(line)
        if m:
            key = m.group(1).replace('"', "").replace("'", "")
            index.setdefault(f"{prefix}.{key}" if prefix else key, lineno)
    return index


class _Ctx:
    def __init__(self, file: str, text: str):
        self.file = file
        self.problems: list[Problem] = []
        self._lines = _line_index(text)

    def line(self, key: str) -> int | None:
        while key:
            if key in self._lines:
                return self._lines[key]
            key = key.rsplit(".", 1)[0] if "." in key else (key.rsplit("[", 1)[0] if "[" in key else "")
        return None

    def error(self, key: str, message: str) -> None:
        self.problems.append(Problem("error", self.file, key, message, self.line(key)))

    def warn(self, key: str, message: str) -> None:
        self.problems.append(Problem("warning", self.file, key, message, self.line(key)))


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _typename(x: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(x), type(x).__name__)


def _show(x) -> str:
    """A number for a message; integers too large for a float are shown by their size."""
    if isinstance(x, int) and abs(x) > 1e300:
        return f"an integer of {len(str(abs(x)))} digits"
    return f"{x:g}"


def _bounds(ctx: _Ctx, key: str, x: float, f: FD.F, what: str = "") -> bool:
    if f.lo is not None and (x < f.lo or (f.lo_open and x == f.lo)):
        if f.lo == 0 and not f.lo_open:
            ctx.error(key, f"{what}must not be negative (got {_show(x)})")
        else:
            ctx.error(key, f"{what}must be {'>' if f.lo_open else '>='} {f.lo:g} (got {_show(x)})")
        return False
    if f.hi is not None and x > f.hi:
        ctx.error(key, f"{what}must be <= {f.hi:g} (got {_show(x)})")
        return False
    return True


def _number(ctx: _Ctx, key: str, x: Any, what: str = "", limit: float = FD.MAX_COORD) -> float | None:
    if not _is_num(x):
        ctx.error(key, f"{what}must be a number, not {_typename(x)}")
        return None
    if isinstance(x, int) and abs(x) > limit:  # before float(): a 400-digit integer overflows it
        ctx.error(key, f"{what}must be within +-{limit:g} (got {_show(x)})")
        return None
    x = float(x)
    if not math.isfinite(x):
        ctx.error(key, f"{what}must be finite (got {x})")
        return None
    if abs(x) > limit:
        ctx.error(key, f"{what}must be within +-{limit:g} (got {x:g})")
        return None
    return x


def _vector(ctx: _Ctx, key: str, x: Any, n: int, limit: float = FD.MAX_COORD) -> list[float] | None:
    if not isinstance(x, list) or len(x) != n:
        ctx.error(key, f"must be an array of {n} numbers, not {_typename(x)}"
                  + (f" of length {len(x)}" if isinstance(x, list) else ""))
        return None
    out = [_number(ctx, key, c, f"component {i} ", limit) for i, c in enumerate(x)]
    return None if any(c is None for c in out) else out


def _value(ctx: _Ctx, key: str, x: Any, f: FD.F) -> Any:
    """Checks one value against its declaration; returns the converted value, or None after an error."""
    k = f.kind
    if k in ("float",):
        v = _number(ctx, key, x)
        return v if v is not None and _bounds(ctx, key, v, f) else None
    if k == "int":
        if not isinstance(x, int) or isinstance(x, bool):
            ctx.error(key, f"must be an integer, not {_typename(x)}")
            return None
        return x if _bounds(ctx, key, x, f) else None
    if k == "str":
        if not isinstance(x, str):
            ctx.error(key, f"must be a string, not {_typename(x)}")
            return None
        return x
    if k == "enum":
        if x not in f.choices:
            ctx.error(key, f"must be one of {', '.join(map(repr, f.choices))} (got {x!r})")
            return None
        return x
    if k in ("vec3", "rgb", "size2"):
        v = _vector(ctx, key, x, 2 if k == "size2" else 3, FD.MAX_RADIOMETRIC if k == "rgb" else FD.MAX_COORD)
        if v is None:
            return None
        if k != "vec3" and not all(_bounds(ctx, key, c, f, f"component {i} ") for i, c in enumerate(v)):
            return None
        if f.nonzero and math.sqrt(sum(c * c for c in v)) < 1e-12:
            ctx.error(key, "must not have zero length")
            return None
        return tuple(v)
    if k == "vec3list":
        if not isinstance(x, list) or not x:
            ctx.error(key, "must be a non-empty array of [x, y, z] arrays")
            return None
        if len(x) > FD.MAX_INLINE:
            ctx.error(key, f"{len(x)} inline vertices exceed the limit of {FD.MAX_INLINE} (use a mesh file)")
            return None
        try:
            a = np.asarray(x, dtype=np.float64)
        except (ValueError, TypeError, OverflowError):
            a = None
        if a is None or a.ndim != 2 or a.shape[1] != 3 or any(isinstance(c, bool) for r in x
                                                              for c in (r if isinstance(r, list) else [r])):
            ctx.error(key, "must be an array of [x, y, z] number arrays")
            return None
        if not np.isfinite(a).all() or np.abs(a).max() > FD.MAX_COORD:
            ctx.error(key, "vertex coordinates must be finite and within +-1e9")
            return None
        return a
    if k == "facelist":
        if isinstance(x, list) and len(x) > FD.MAX_INLINE:
            ctx.error(key, f"{len(x)} inline faces exceed the limit of {FD.MAX_INLINE} (use a mesh file)")
            return None
        if not isinstance(x, list) or not x or not all(
                isinstance(r, list) and len(r) == 3 and all(isinstance(i, int) and not isinstance(i, bool)
                                                           for i in r) for r in x):
            ctx.error(key, "must be a non-empty array of [i, j, k] integer arrays")
            return None
        if any(not 0 <= i < 2 ** 31 for r in x for i in r):
            ctx.error(key, "face indices must be from 0 to 2^31 - 1")
            return None
        return np.asarray(x, dtype=np.int64)
    raise AssertionError(k)


def _table(ctx: _Ctx, key: str, raw: Any, spec: dict[str, FD.F], skip=("type",)) -> dict | None:
    if not isinstance(raw, dict):
        ctx.error(key, f"must be a table, not {_typename(raw)}")
        return None
    out: dict[str, Any] = {}
    ok = True
    for name in raw:
        if name not in spec and name not in skip:
            near = [s for s in spec if s[:2] == name[:2]]
            hint = f" (did you mean {near[0]!r}?)" if near else f" (known: {', '.join(spec)})"
            ctx.error(f"{key}.{name}" if key else name, f"unknown key{hint}")
            ok = False
    for name, f in spec.items():
        sub = f"{key}.{name}" if key else name
        if name not in raw:
            if f.required:
                ctx.error(sub, f"missing (required: {f.doc})")
                ok = False
            else:
                out[name] = f.default
            continue
        v = _value(ctx, sub, raw[name], f)
        if v is None:
            ok = False
        out[name] = v
    return out if ok else None


def _typed(ctx: _Ctx, key: str, raw: Any, specs: dict[str, dict]) -> tuple[str, dict] | None:
    if not isinstance(raw, dict):
        ctx.error(key, f"must be a table, not {_typename(raw)}")
        return None
    kind = raw.get("type")
    if not isinstance(kind, str) or kind not in specs:
        ctx.error(f"{key}.type", ("missing" if kind is None else f"unknown type {kind!r}")
                  + f" (one of {', '.join(map(repr, specs))})")
        return None
    t = _table(ctx, key, raw, specs[kind])
    return None if t is None else (kind, t)


def _unit(v) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    return tuple(float(c) for c in a / np.linalg.norm(a))


def _camera(ctx: _Ctx, raw: Any) -> Camera | None:
    t = _table(ctx, "camera", raw, FD.CAMERA)
    if t is None:
        return None
    f = np.subtract(t["look_at"], t["eye"])
    if np.linalg.norm(f) < 1e-9 * max(1.0, float(np.abs(t["eye"]).max())):
        ctx.error("camera.look_at", "is the same point as camera.eye (no view direction)")
        return None
    if np.linalg.norm(np.cross(f / np.linalg.norm(f), _unit(t["up"]))) < 1e-6:
        ctx.error("camera.up", "is parallel to the view direction (look_at - eye)")
        return None
    if t["width"] * t["height"] > FD.MAX_PIXELS:
        ctx.error("camera.width", f"width x height = {t['width'] * t['height']} exceeds the limit of "
                  f"{FD.MAX_PIXELS} pixels")
        return None
    return Camera(eye=t["eye"], look_at=t["look_at"], up=_unit(t["up"]), fov_y=t["fov_y"],
                  width=t["width"], height=t["height"])


def check_render_settings(ctx, t: dict, camera: Camera | None) -> bool:
    ok = True
    if t["pattern"] == "centers" and math.isqrt(t["spp"]) ** 2 != t["spp"]:
        ctx.error("render.spp", f"must be a perfect square (1, 4, 9, 16, ...) for the 'centers' pattern "
                  f"(got {t['spp']})")
        ok = False
    if camera is not None and camera.width * camera.height * t["spp"] > FD.MAX_SAMPLES:
        ctx.error("render.spp", f"pixels x spp = {camera.width * camera.height * t['spp']} exceeds the limit "
                  f"of {FD.MAX_SAMPLES} samples per render")
        ok = False
    return ok


def check_work(ctx, camera: Camera, render: RenderSettings, lights, materials) -> bool:
    """Refuses a scene whose worst-case ray count (fields.ray_bound) is beyond fields.MAX_RAYS."""
    kinds = {m.kind for m in materials.values()}
    n = FD.ray_bound(camera.width * camera.height, render.spp, render.max_depth, len(lights), "glass" in kinds,
                     "mirror" in kinds)
    if n > FD.MAX_RAYS:
        ctx.error("render.max_depth", f"the scene may trace up to {n:.3g} rays (pixels x spp x ray-tree nodes x "
                  f"(1 + lights)), over the limit of {FD.MAX_RAYS:.0e}: lower max_depth, spp or the resolution")
        return False
    return True


def _mesh(ctx: _Ctx, key: str, t: dict, folder: Path | None) -> Mesh | None:
    has_file, has_inline = t["file"] is not None, t["vertices"] is not None or t["faces"] is not None
    if has_file == has_inline:
        ctx.error(key, "needs either 'file' or both 'vertices' and 'faces'")
        return None
    if has_file:
        rel = Path(t["file"])
        if folder is None:
            ctx.error(f"{key}.file", "a scene given as text cannot refer to mesh files")
            return None
        if "\x00" in t["file"]:
            ctx.error(f"{key}.file", "contains a NUL character")
            return None
        if rel.is_absolute() or ".." in rel.parts:
            ctx.error(f"{key}.file", f"{t['file']!r} must be a relative path inside the scene's folder")
            return None
        try:
            path = (folder / rel).resolve()
            if not path.is_relative_to(folder.resolve()):
                ctx.error(f"{key}.file", f"{t['file']!r} resolves outside the scene's folder")
                return None
            data, why = read_regular(path, FD.MAX_MESH_BYTES)
        except (OSError, ValueError) as exc:
            ctx.error(f"{key}.file", f"cannot read {t['file']!r}: {getattr(exc, 'strerror', None) or exc}")
            return None
        if data is None:
            ctx.error(f"{key}.file", f"mesh file {str(path)!r} {why}")
            return None
        try:
            verts, faces = read_mesh(data, path.suffix.lower())
        except MeshReadError as exc:
            ctx.error(f"{key}.file", f"{path.name}: {exc}")
            return None
        source = str(rel)
    else:
        if t["vertices"] is None or t["faces"] is None:
            ctx.error(key, "inline meshes need both 'vertices' and 'faces'")
            return None
        verts, faces, source = t["vertices"], t["faces"], "inline"
    where = f"{key}.{'file' if has_file else 'faces'}"
    if len(faces) == 0 or len(verts) == 0:
        ctx.error(where, "mesh has no triangles")
        return None
    if len(faces) > FD.MAX_TRIANGLES:
        ctx.error(where, f"mesh has {len(faces)} triangles, over the limit of {FD.MAX_TRIANGLES}")
        return None
    if not np.isfinite(verts).all():
        ctx.error(where, "mesh has non-finite vertex coordinates")
        return None
    if faces.min() < 0 or faces.max() >= len(verts):
        ctx.error(where, f"face index out of range (mesh has {len(verts)} vertices)")
        return None
    verts = verts * t["scale"] + np.asarray(t["translate"])
    if np.abs(verts).max() > FD.MAX_COORD:
        ctx.error(where, "vertex coordinates must be within +-1e9 after scale and translate")
        return None
    tri = verts[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not (area2 > 0).any():
        ctx.error(where, "mesh is degenerate: every triangle has zero area")
        return None
    verts.setflags(write=False)
    faces = faces.astype(np.int32)
    faces.setflags(write=False)
    return Mesh(material=t["material"], vertices=verts, faces=faces, source=source)


def _check_winding(ctx: _Ctx, key: str, mesh: Mesh) -> None:
    """A closed glass mesh (every edge shared by two triangles, once in each direction) whose signed volume
    is negative is wound inside out: its normals point inward, so every ray that enters it is taken to
    leave, and it renders as a different object. Warned, not refused: the file may mean it."""
    f = np.asarray(mesh.faces, np.int64)
    v = np.asarray(mesh.vertices, np.float64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = len(v)
    fwd = np.sort(edges[:, 0] * n + edges[:, 1])
    rev = np.sort(edges[:, 1] * n + edges[:, 0])
    if len(np.unique(fwd)) != len(fwd) or not np.array_equal(fwd, rev):
        return  # open, or not consistently wound: no inside to speak of
    c = v.mean(0)  # about the centroid: the sum is exact for any origin, and better conditioned here
    a, b, d = v[f[:, 0]] - c, v[f[:, 1]] - c, v[f[:, 2]] - c
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)
    if volume < 0:
        ctx.warn(f"{key}.{'file' if mesh.source != 'inline' else 'faces'}",
                 f"this closed glass mesh is wound inside out (signed volume {volume:.3g}): its normals point "
                 "inward, so rays that enter it are taken to leave; reverse each face's vertex order")


def _shape(ctx: _Ctx, key: str, kind: str, t: dict, folder: Path | None):
    if kind == "sphere":
        return Sphere(material=t["material"], center=t["center"], radius=t["radius"])
    if kind == "rectangle":
        n = np.asarray(_unit(t["normal"]))
        u = np.asarray(t["u_axis"], dtype=np.float64)
        u = u - n * np.dot(u, n)
        if np.linalg.norm(u) < 1e-9 * np.linalg.norm(t["u_axis"]):
            ctx.error(f"{key}.u_axis", "is parallel to the normal")
            return None
        u = u / np.linalg.norm(u)
        v = np.cross(n, u)
        return Rectangle(material=t["material"], center=t["center"], normal=tuple(map(float, n)),
                         u=tuple(map(float, u)), v=tuple(map(float, v)), size=t["size"])
    return _mesh(ctx, key, t, folder)


def _digest(content: dict, shapes) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(content, sort_keys=True, default=str).encode())
    for s in shapes:
        if isinstance(s, Mesh):
            h.update(np.ascontiguousarray(s.vertices).tobytes())
            h.update(np.ascontiguousarray(s.faces).tobytes())
    return h.hexdigest()


def _parse(text: str, file: str, folder: Path | None) -> tuple[Scene | None, list[Problem]]:
    ctx = _Ctx(file, text)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"at line (\d+)", str(exc))
        ctx.problems.append(Problem("error", file, "", f"TOML syntax error: {exc}",
                                    int(m.group(1)) if m else None))
        return None, ctx.problems
    except RecursionError:  # hundreds of nested arrays or inline tables
        ctx.problems.append(Problem("error", file, "", "TOML nested too deeply (arrays or inline tables)"))
        return None, ctx.problems
    top_spec = dict(FD.TOP)
    known = set(top_spec) | {"camera", "render", "lights", "materials", "shapes"}
    for k in raw:
        if k not in known:
            ctx.error(k, f"unknown key (known: {', '.join(sorted(known))})")
    if "format" not in raw:
        ctx.error("format", f"missing: the first key must be 'format = {FD.FORMAT_VERSION}'")
    top = _table(ctx, "", {k: raw[k] for k in top_spec if k in raw}, top_spec) or {}
    camera = _camera(ctx, raw["camera"]) if "camera" in raw else ctx.error("camera", "missing [camera] table")
    render_t = _table(ctx, "render", raw.get("render", {}), FD.RENDER)
    render = None
    if render_t is not None and check_render_settings(ctx, render_t, camera):
        render = RenderSettings(**render_t)

    lights = []
    raw_lights = raw.get("lights", [])
    if not isinstance(raw_lights, list):
        ctx.error("lights", "must be an array of tables ([[lights]])")
        raw_lights = []
    if len(raw_lights) > FD.MAX_LIGHTS:
        ctx.error("lights", f"{len(raw_lights)} lights exceed the limit of {FD.MAX_LIGHTS}")
        raw_lights = []
    for i, rl in enumerate(raw_lights):
        r = _typed(ctx, f"lights[{i}]", rl, FD.LIGHTS)
        if r:
            kind, t = r
            lights.append(PointLight(**t) if kind == "point" else
                          DirectionalLight(direction=_unit(t["direction"]), irradiance=t["irradiance"]))

    materials = {}
    raw_mats = raw.get("materials", {})
    if not isinstance(raw_mats, dict):
        ctx.error("materials", "must be a table of named materials ([materials.NAME])")
        raw_mats = {}
    classes = {"diffuse": Diffuse, "checker": Checker, "mirror": Mirror, "glass": Glass}
    for name, rm in raw_mats.items():
        r = _typed(ctx, f"materials.{name}", rm, FD.MATERIALS)
        if r:
            materials[name] = classes[r[0]](**r[1])

    shapes = []
    raw_shapes = raw.get("shapes", [])
    if not isinstance(raw_shapes, list) or not raw_shapes:
        ctx.error("shapes", "must be a non-empty array of tables ([[shapes]])")
        raw_shapes = []
    if len(raw_shapes) > FD.MAX_SHAPES:
        ctx.error("shapes", f"{len(raw_shapes)} shapes exceed the limit of {FD.MAX_SHAPES}")
        raw_shapes = []
    used = set()
    n_tri = 0
    for i, rs in enumerate(raw_shapes):
        key = f"shapes[{i}]"
        if isinstance(rs, dict) and isinstance(rs.get("material"), str):
            used.add(rs["material"])  # even when the shape itself is invalid: its material is not unused
        r = _typed(ctx, key, rs, FD.SHAPES)
        if not r:
            continue
        kind, t = r
        mat = t["material"]
        used.add(mat)
        if mat not in raw_mats:
            near = difflib.get_close_matches(mat, list(raw_mats), n=1, cutoff=0.6)
            hint = ([f"did you mean {near[0]!r}?"] if near else []) + \
                ([f"defined: {', '.join(sorted(raw_mats))}"] if raw_mats else [])
            ctx.error(f"{key}.material", f"material {mat!r} does not exist" + (f" ({' '.join(hint)})" if hint else ""))
            continue
        if isinstance(materials.get(mat), Checker) and kind != "rectangle":
            ctx.error(f"{key}.material", f"checker material {mat!r} can only be used on rectangles")
            continue
        s = _shape(ctx, key, kind, t, folder)
        if s is not None:
            if isinstance(s, Mesh):
                if isinstance(materials.get(mat), Glass):
                    _check_winding(ctx, key, s)
                n_tri += len(s.faces)
                if n_tri > FD.MAX_TRIANGLES:
                    ctx.error(key, f"the scene has more than {FD.MAX_TRIANGLES} triangles")
                    continue
            shapes.append(s)
    for name in raw_mats:
        if name not in used:
            ctx.warn(f"materials.{name}", "is defined but no shape uses it")
    if not lights and all(render_t and c == 0 for c in (render_t or {}).get("ambient", (0, 0, 0))):
        ctx.warn("lights", "the scene has no lights and no ambient term: it renders black")

    if not any(p.severity == "error" for p in ctx.problems):
        check_work(ctx, camera, render, lights, materials)
    if any(p.severity == "error" for p in ctx.problems):
        return None, ctx.problems
    content = {"camera": dataclasses.asdict(camera), "render": dataclasses.asdict(render),
               "lights": [dataclasses.asdict(l) for l in lights],
               "materials": {k: dataclasses.asdict(m) for k, m in sorted(materials.items())},
               "shapes": [dataclasses.asdict(s) if not isinstance(s, Mesh) else
                          {"kind": "mesh", "material": s.material} for s in shapes]}
    name = Path(file).stem
    scene = Scene(path=Path(file), name=name, description=top.get("description", ""), camera=camera,
                  render=render, lights=tuple(lights), materials=materials, shapes=tuple(shapes),
                  digest=_digest(content, shapes), source_text=text,
                  warnings=tuple(p for p in ctx.problems if p.severity == "warning"))
    return scene, ctx.problems


def read_regular(path: Path, limit: int) -> tuple[bytes | None, str]:
    """A regular file's bytes, at most ``limit`` of them, or (None, why not). Never blocks on a FIFO or
    reads a device forever: the file is opened without blocking and must be a regular file."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        return None, "does not exist"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
            return None, f"is {kind}, not a regular file"
        if st.st_size > limit:
            return None, f"is larger than {limit >> 20} MiB"
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        return None, f"is larger than {limit >> 20} MiB"
    return data, ""


def _read(path: Path) -> tuple[str | None, list[Problem]]:
    """The file's text, or the one problem that stops it being read."""
    try:
        if "\x00" in str(path):
            return None, [Problem("error", str(path).replace("\x00", "\\0"), "", "file name contains a NUL character")]
        data, why = read_regular(path, MAX_SCENE_BYTES)
    except OSError as exc:
        return None, [Problem("error", str(path), "", f"cannot read the file: {exc.strerror or exc}")]
    if data is None:
        return None, [Problem("error", str(path), "", f"file {why}")]
    try:
        return data.decode("utf-8"), []
    except UnicodeDecodeError as exc:
        return None, [Problem("error", str(path), "", f"not UTF-8 text (byte {exc.start})")]


def check(path) -> list[Problem]:
    """Every problem in the scene file, errors and warnings; never raises."""
    path = Path(path)
    text, problems = _read(path)
    return problems if text is None else _parse(text, str(path), path.parent)[1]


def load(path) -> Scene:
    """Loads and validates a scene file. Raises ``SceneError`` (listing every problem) on bad input."""
    path = Path(path)
    text, problems = _read(path)
    if text is None:
        raise SceneError(problems)
    scene, problems = _parse(text, str(path), path.parent)
    if scene is None:
        raise SceneError(problems)
    return scene


def loads(text: str, name: str = "<string>") -> Scene:
    """Loads a scene from TOML text (no mesh files). Raises ``SceneError`` on bad input."""
    if not isinstance(text, str):
        raise SceneError([Problem("error", name, "", "scene text must be a string")])
    scene, problems = _parse(text, name, None)
    if scene is None:
        raise SceneError(problems)
    return scene


def with_overrides(scene: Scene, **render_overrides) -> Scene:
    """A copy of ``scene`` with some render settings replaced (spp, pattern, max_depth, ...), validated as
    the file's own are."""
    return override_render(scene, render_overrides)


def override_render(scene: Scene, overrides: dict) -> Scene:
    ctx = _Ctx(str(scene.path), "")
    t = dataclasses.asdict(scene.render)
    for k, v in overrides.items():
        if k not in FD.RENDER:
            raise SceneError([Problem("error", str(scene.path), f"render.{k}", "unknown render setting")])
        if v is not None:
            t[k] = _value(ctx, f"render.{k}", list(v) if isinstance(v, tuple) else v, FD.RENDER[k])
    if ctx.problems or not check_render_settings(ctx, t, scene.camera):
        raise SceneError(ctx.problems)
    render = RenderSettings(**t)
    if not check_work(ctx, scene.camera, render, scene.lights, scene.materials):
        raise SceneError(ctx.problems)
    return dataclasses.replace(scene, render=render)
