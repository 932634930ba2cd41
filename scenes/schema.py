"""JSON Schema of the scene format, generated from ``scenes.fields`` (checked in as scene.schema.json)."""
from __future__ import annotations

from . import fields as FD

_NUM = {"type": "number"}


def _field(f: FD.F) -> dict:
    def num(extra=None):
        s = {"type": "number"}
        if f.lo is not None:
            s["exclusiveMinimum" if f.lo_open else "minimum"] = f.lo
        if f.hi is not None:
            s["maximum"] = f.hi
        return s
    k = f.kind
    if k == "float":
        s = num()
    elif k == "int":
        s = num()
        s["type"] = "integer"
    elif k == "str":
        s = {"type": "string"}
    elif k == "enum":
        s = {"enum": list(f.choices)}
    elif k in ("vec3", "rgb", "size2"):
        n = 2 if k == "size2" else 3
        s = {"type": "array", "items": num() if k != "vec3" else dict(_NUM), "minItems": n, "maxItems": n}
    elif k == "vec3list":
        s = {"type": "array", "items": {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}}
    elif k == "facelist":
        s = {"type": "array", "items": {"type": "array", "items": {"type": "integer"}, "minItems": 3,
                                         "maxItems": 3}}
    else:
        raise AssertionError(k)
    s["description"] = f.doc
    if f.default is not None:
        s["default"] = list(f.default) if isinstance(f.default, tuple) else f.default
    return s


def _object(spec: dict, type_name: str | None = None) -> dict:
    props = {k: _field(f) for k, f in spec.items()}
    req = [k for k, f in spec.items() if f.required]
    if type_name is not None:
        props = {"type": {"const": type_name}, **props}
        req = ["type", *req]
    return {"type": "object", "properties": props, "required": req, "additionalProperties": False}


def _typed(specs: dict) -> dict:
    return {"oneOf": [_object(spec, name) for name, spec in specs.items()]}


def schema() -> dict:
    top = _object(FD.TOP)
    top["properties"].update({
        "camera": _object(FD.CAMERA),
        "render": _object(FD.RENDER),
        "lights": {"type": "array", "items": _typed(FD.LIGHTS), "maxItems": FD.MAX_LIGHTS},
        "materials": {"type": "object", "additionalProperties": _typed(FD.MATERIALS)},
        "shapes": {"type": "array", "items": _typed(FD.SHAPES), "minItems": 1},
    })
    top["required"] = ["format", "camera", "shapes"]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "whitted-suite/scene.schema.json",
            "title": f"Whitted suite scene, format {FD.FORMAT_VERSION}",
            **top}
