"""Language-neutral scenes: a ``Scene`` as one JSON document that needs nothing but a JSON parser.

Every default is filled in, meshes are resolved to world-space vertex and face arrays, rectangles carry
their full frame, the camera carries its basis and the pixel-to-ray formula, and every material parameter
is explicit. ``export.schema.json`` (JSON Schema 2020-12, from ``export_schema()``) describes it; a test
keeps the two in sync and validates every shipped scene against it.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .model import Scene

EXPORT_FORMAT = "whitted-scene-export"
EXPORT_VERSION = 1
SCHEMA_FILE = Path(__file__).resolve().parent / "export.schema.json"

RAY_FORMULA = ("direction(px, py) = normalize(forward + (2 px / width - 1) tan_x right + (1 - 2 py / height) "
               "tan_y up), origin = eye; (px, py) in raster pixels from the top-left corner; pixel (i, j) "
               "covers [i, i+1) x [j, j+1); 'centers' with spp = k^2 samples ((a + 0.5) / k, (b + 0.5) / k) "
               "inside each pixel, a = column of the stratum, b = its row, sample index = b k + a")


def camera_basis(scene: Scene) -> dict:
    c = scene.camera
    eye = np.asarray(c.eye, dtype=np.float64)
    f = np.subtract(c.look_at, eye)
    f /= np.linalg.norm(f)
    r = np.cross(f, c.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    ty = math.tan(math.radians(c.fov_y) / 2)
    return {"forward": f.tolist(), "right": r.tolist(), "up": u.tolist(), "tan_x": ty * c.width / c.height,
            "tan_y": ty}


def _floats(v) -> list[float]:
    return [float(x) for x in v]


def to_dict(scene: Scene) -> dict:
    """The scene as plain JSON data (see the module docstring)."""
    c, st = scene.camera, scene.render
    lights = []
    for light in scene.lights:
        if light.kind == "point":
            lights.append({"type": "point", "position": _floats(light.position), "intensity": _floats(light.intensity)})
        else:
            lights.append({"type": "directional", "direction": _floats(light.direction),
                           "irradiance": _floats(light.irradiance)})
    materials = {}
    for name, m in scene.materials.items():
        if m.kind == "diffuse":
            materials[name] = {"type": "diffuse", "albedo": _floats(m.albedo)}
        elif m.kind == "checker":
            materials[name] = {"type": "checker", "albedo0": _floats(m.albedo0), "albedo1": _floats(m.albedo1),
                               "square": float(m.square)}
        elif m.kind == "mirror":
            materials[name] = {"type": "mirror", "reflectance": _floats(m.reflectance)}
        else:
            materials[name] = {"type": "glass", "ior_inside": float(m.ior_inside), "ior_outside": float(m.ior_outside)}
    shapes = []
    for s in scene.shapes:
        if s.kind == "sphere":
            shapes.append({"type": "sphere", "material": s.material, "center": _floats(s.center),
                           "radius": float(s.radius)})
        elif s.kind == "rectangle":
            shapes.append({"type": "rectangle", "material": s.material, "center": _floats(s.center),
                           "normal": _floats(s.normal), "u": _floats(s.u), "v": _floats(s.v),
                           "size": _floats(s.size), "half_size": [float(s.size[0]) / 2, float(s.size[1]) / 2]})
        else:
            shapes.append({"type": "mesh", "material": s.material, "source": s.source,
                           "vertices": np.asarray(s.vertices, dtype=np.float64).tolist(),
                           "faces": np.asarray(s.faces, dtype=np.int64).tolist()})
    return {
        "format": EXPORT_FORMAT, "version": EXPORT_VERSION, "name": scene.name, "description": scene.description,
        "scene_digest": scene.digest,
        "camera": {"eye": _floats(c.eye), "look_at": _floats(c.look_at), "up_hint": _floats(c.up),
                   "fov_y": float(c.fov_y), "width": int(c.width), "height": int(c.height),
                   **camera_basis(scene), "ray": RAY_FORMULA},
        "render": {"max_depth": int(st.max_depth), "spp": int(st.spp), "pattern": st.pattern,
                   "background": _floats(st.background), "ambient": _floats(st.ambient)},
        "lights": lights, "materials": materials, "shapes": shapes,
    }


def write_json(scene: Scene, path: Path) -> None:
    """Writes the export atomically (a reader never sees half a file)."""
    atomic_write(Path(path), json.dumps(to_dict(scene), separators=(",", ":"), allow_nan=False) + "\n")


def atomic_write(path: Path, text: str) -> None:
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    atomic_file(path, write)


def atomic_file(path: Path, write) -> None:
    """Calls ``write(tmp)`` on a temporary file beside ``path`` and renames it into place: a reader never
    sees half a file, and an error leaves the old one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# ---- the schema -----------------------------------------------------------------------------------------

def _vec(desc: str, minimum=None) -> dict:
    item = {"type": "number"} if minimum is None else {"type": "number", "minimum": minimum}
    return {"type": "array", "items": item, "minItems": 3, "maxItems": 3, "description": desc}


def _obj(props: dict, desc: str = "") -> dict:
    out = {"type": "object", "properties": props, "required": sorted(props), "additionalProperties": False}
    if desc:
        out["description"] = desc
    return out


def export_schema() -> dict:
    """JSON Schema of the export, written by hand from ``to_dict`` (the test checks each field is used)."""
    rgb = lambda d: _vec(d, 0)  # noqa: E731
    material = {"oneOf": [
        _obj({"type": {"const": "diffuse"}, "albedo": rgb("Lambertian albedo; BRDF albedo / pi")}),
        _obj({"type": {"const": "checker"}, "albedo0": rgb("albedo of the corner square"),
              "albedo1": rgb("albedo of the other squares"),
              "square": {"type": "number", "exclusiveMinimum": 0,
                         "description": "side of a square, counted from the rectangle's (-u, -v) corner"}}),
        _obj({"type": {"const": "mirror"}, "reflectance": rgb("L = reflectance * L(reflected)")}),
        _obj({"type": {"const": "glass"},
              "ior_inside": {"type": "number", "exclusiveMinimum": 0, "description": "IOR on the side opposite the normal"},
              "ior_outside": {"type": "number", "exclusiveMinimum": 0, "description": "IOR on the normal's side"}}),
    ]}
    shape = {"oneOf": [
        _obj({"type": {"const": "sphere"}, "material": {"type": "string"}, "center": _vec("centre"),
              "radius": {"type": "number", "exclusiveMinimum": 0}}, "normal points outward"),
        _obj({"type": {"const": "rectangle"}, "material": {"type": "string"}, "center": _vec("centre"),
              "normal": _vec("unit front normal"), "u": _vec("unit axis of size[0]"),
              "v": _vec("unit axis of size[1]: normal x u"),
              "size": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
              "half_size": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}},
             "points center + a u + b v with |a| <= half_size[0], |b| <= half_size[1]"),
        _obj({"type": {"const": "mesh"}, "material": {"type": "string"}, "source": {"type": "string"},
              "vertices": {"type": "array", "items": _vec("world-space vertex (scale and translate applied)")},
              "faces": {"type": "array", "items": {"type": "array", "items": {"type": "integer", "minimum": 0},
                                                   "minItems": 3, "maxItems": 3},
                        "description": "0-based vertex indices; normal (v1 - v0) x (v2 - v0)"}}),
    ]}
    light = {"oneOf": [
        _obj({"type": {"const": "point"}, "position": _vec("position"), "intensity": rgb("radiant intensity I")}),
        _obj({"type": {"const": "directional"}, "direction": _vec("unit, the way the light travels"),
              "irradiance": rgb("irradiance E")}),
    ]}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "whitted-scene-export.schema.json",
        "title": "Whitted suite scene export, version 1",
        "description": "A scene with every default filled in (python -m scenes export SCENE --json OUT); "
                       "the conventions are scenes/SPEC.md's.",
        **_obj({
            "format": {"const": EXPORT_FORMAT}, "version": {"const": EXPORT_VERSION}, "name": {"type": "string"},
            "description": {"type": "string"}, "scene_digest": {"type": "string"},
            "camera": _obj({"eye": _vec("eye"), "look_at": _vec("image centre"),
                            "up_hint": _vec("the scene's up vector, as given"),
                            "fov_y": {"type": "number"}, "width": {"type": "integer", "minimum": 1},
                            "height": {"type": "integer", "minimum": 1}, "forward": _vec("unit view direction"),
                            "right": _vec("unit, normalize(forward x up_hint)"), "up": _vec("unit, right x forward"),
                            "tan_x": {"type": "number"}, "tan_y": {"type": "number", "description": "tan(fov_y / 2)"},
                            "ray": {"type": "string", "description": "the pixel-to-ray formula"}}),
            "render": _obj({"max_depth": {"type": "integer", "minimum": 0}, "spp": {"type": "integer", "minimum": 1},
                            "pattern": {"enum": ["centers", "jittered"]},
                            "background": rgb("radiance of a miss"), "ambient": rgb("ambient * albedo at diffuse hits")}),
            "lights": {"type": "array", "items": light},
            "materials": {"type": "object", "additionalProperties": material},
            "shapes": {"type": "array", "items": shape, "minItems": 1},
        }),
    }


def refuse_outputs(paths, force: bool) -> str | None:
    """The one line that refuses an export's outputs (a folder, an existing file without ``force``, one path
    given twice), or None when they can all be written."""
    seen = set()
    for out in map(Path, paths):
        key = out.absolute()
        if key in seen:
            return f"{out}: given twice; give each output its own file"
        seen.add(key)
        if out.is_dir():
            return f"{out}: is a folder; give a file name"
        if out.exists() and not force:
            return f"{out}: exists; pass --force to overwrite it"
    return None
