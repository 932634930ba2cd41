"""The reference's own translation of a scene (``translate.scene_dict``) as a Mitsuba 3 XML scene file,
meshes as binary PLY files beside it, for Mitsuba's own tools (``python -m reference xml``,
``whitted export --mitsuba-xml``)."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from scenes import Scene
from scenes.export import atomic_file, atomic_write
from scenes.meshio import write_ply

from .translate import bsdf_dict, scene_dict, shape_name


def mesh_files(scene: Scene, path: Path) -> list[Path]:
    """The PLY files that ``write_mitsuba_xml(scene, path)`` writes beside the XML, one per mesh."""
    path = Path(path)
    return [_ply(path, shape_name(i)) for i, s in enumerate(scene.shapes) if s.kind == "mesh"]


def _ply(path: Path, key: str) -> Path:
    return path.with_name(f"{path.stem}_mesh_{key}.ply")


def _xml_safe(text: str) -> str:
    """Text for an XML comment: characters XML 1.0 cannot hold dropped, and no '--' to close it early."""
    text = "".join(c for c in text if c in "\t\n" or (ord(c) >= 0x20 and not 0xD800 <= ord(c) <= 0xDFFF
                                                       and c not in "\ufffe\uffff"))
    while "--" in text:
        text = text.replace("--", "-")
    return text.rstrip("-")


def write_mitsuba_xml(scene: Scene, path: Path, *, pattern: str | None = None, spp: int | None = None) -> list[Path]:
    """The reference's own translation (``reference.translate``) as a Mitsuba 3 XML scene, meshes as
    binary PLY files beside it (``<stem>_mesh_shape_<i>.ply``). Returns every file written. The XML is
    built with ElementTree, which escapes every attribute: a name with quotes, '&' or '<' stays a name."""
    path = Path(path)
    if _xml_safe(path.stem) != path.stem:
        raise ValueError(f"{path}: the file name holds characters an XML attribute cannot carry")
    d = scene_dict(scene, pattern=pattern or scene.render.pattern, spp=spp or scene.render.spp)
    path.parent.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    root = ET.Element("scene", version="3.0.0")
    root.append(ET.Comment(_xml_safe(
        f" {scene.name}: made by whitted export (python -m reference xml) from {Path(scene.path).name}; "
        "render it with this project's Whitted-like integrator (reference/integrator.py) to get the reference, or with any "
        "Mitsuba integrator ")))
    for key, value in d.items():
        if key == "type":
            continue
        if not isinstance(value, dict):  # a mitsuba.Mesh object
            ply = _ply(path, key)
            shape = scene.shapes[int(key.split("_")[-1])]
            atomic_file(ply, lambda f, s=shape: write_ply(f, s.vertices, s.faces))
            written.append(ply)
            el = ET.SubElement(root, "shape", type="ply", id=key)
            ET.SubElement(el, "string", name="filename", value=ply.name)
            ET.SubElement(el, "boolean", name="face_normals", value="true")
            _xml_object(el, "bsdf", bsdf_dict(scene, shape))
            continue
        _xml_object(root, _tag(value["type"], key), value, key)
    ET.indent(root, "  ")
    text = ET.tostring(root, encoding="unicode", xml_declaration=False)
    atomic_write(path, '<?xml version="1.0" encoding="utf-8"?>\n' + text + "\n")
    written.insert(0, path)
    return written


_SHAPES = {"sphere", "rectangle", "ply"}
_EMITTERS = {"point", "directional", "area", "constant"}


def _tag(kind: str, key: str) -> str:
    if key == "sensor":
        return "sensor"
    if kind in _SHAPES:
        return "shape"
    if kind in _EMITTERS:
        return "emitter"
    return "shape"


def _xml_object(parent, tag: str, d: dict, oid: str | None = None):
    el = ET.SubElement(parent, tag, type=str(d["type"]))
    if oid:
        el.set("id", oid)
    for name, v in d.items():
        if name != "type":
            _xml_value(el, name, v)
    return el


_CHILD_TAGS = {"film": "film", "sampler": "sampler", "rfilter": "rfilter", "bsdf": "bsdf", "emitter": "emitter"}


def _xml_value(parent, name: str, v) -> None:
    def leaf(tag, value):
        ET.SubElement(parent, tag, name=name, value=value)

    if isinstance(v, dict) and v.get("type") == "rgb":
        return leaf("rgb", ", ".join(repr(float(c)) for c in v["value"]))
    if isinstance(v, dict):
        if name in _CHILD_TAGS:
            _xml_object(parent, _CHILD_TAGS[name], v)
            return
        tex = ET.SubElement(parent, "texture", name=name, type=str(v["type"]))
        for k, x in v.items():
            if k != "type":
                _xml_value(tex, k, x)
        return
    if isinstance(v, bool):
        return leaf("boolean", str(v).lower())
    if isinstance(v, int):
        return leaf("integer", str(v))
    if isinstance(v, float):
        return leaf("float", repr(v))
    if isinstance(v, str):
        return leaf("string", v)
    if isinstance(v, (list, tuple)):
        return leaf("point", ", ".join(repr(float(c)) for c in v))
    m = np.array(v.matrix, dtype=np.float64)  # a ScalarTransform4f
    t = ET.SubElement(parent, "transform", name=name)
    ET.SubElement(t, "matrix", value=" ".join(repr(float(x)) for x in m.ravel()))
