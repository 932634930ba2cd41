"""A tracer's own ray tree for one camera sample, as it writes it (``scenes/raytree.schema.json``), checked and
put in the form the reference's tree has (``reference.raytree``), so that ``reports.explain.compare`` can
align the two node by node.

The file is JSON: ``{"point": [px, py], "value": [r, g, b], "nodes": [...]}``, the nodes in pre-order (a
node's children after it: its shadow rays, then its reflected ray, then its refracted ray), node 0 the
camera ray. What a student's ``trace()`` naturally knows, per node (SPEC.md, "Your own ray tree"):
``kind`` (camera, reflected, refracted, shadow), ``parent`` (the index of the node that spawned it, -1 for
the camera ray), ``depth``, ``origin`` and ``direction``; what it hit (``shape``: the index in the scene's
``shapes`` list, -1 for nothing; ``t``, ``point``, ``normal``, ``entering``); at glass ``F`` and ``eta``;
``weight`` (the product of the specular factors from the camera), ``factor`` (its own: F, (1 - F) eta^2 or
a reflectance), ``local`` (what it adds itself: the background, albedo x ambient, a light's term) and
``radiance`` (what it returns). A shadow ray gives ``light`` (the light's index) and ``status``: lit,
occluded or behind. Fields left out take neutral values and are then not compared.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

MAX_BYTES = 16 * 2 ** 20
MAX_NODES = 65536 * 4
KINDS = ("camera", "reflected", "refracted", "shadow")
STATUSES = ("missed", "diffuse", "specular", "depth_limit", "lit", "occluded", "behind")
SKIPS = (None, "not_applicable", "total_internal_reflection", "below_min_weight", "budget")


class TreeError(ValueError):
    """A tree file that cannot be compared: one line, naming the file and the field."""


def _vec(v, n, where, *, nonzero=False):
    if not isinstance(v, (list, tuple)) or len(v) != n or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v):
        raise TreeError(f"{where}: must be {n} finite numbers (got {json.dumps(v)[:60]})")
    if nonzero and not any(v):
        raise TreeError(f"{where}: must not be zero")
    return tuple(float(c) for c in v)


def _num(v, where, lo=-math.inf, hi=math.inf):
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not lo <= v <= hi:
        raise TreeError(f"{where}: must be a finite number from {lo:g} to {hi:g} (got {json.dumps(v)[:40]})")
    return float(v)


def _int(v, where, lo, hi):
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        raise TreeError(f"{where}: must be an integer from {lo} to {hi} (got {json.dumps(v)[:40]})")
    return v


def normalise(data, scene, name: str = "tree") -> dict:
    """Checks a parsed tree and returns it with every field the comparison reads."""
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list):
        raise TreeError(f"{name}: must be an object with a list 'nodes'")
    nodes_in = data["nodes"]
    if not nodes_in or len(nodes_in) > MAX_NODES:
        raise TreeError(f"{name}: nodes: must hold 1 to {MAX_NODES} nodes (got {len(nodes_in)})")
    w, h = scene.camera.width, scene.camera.height
    point = data.get("point")
    if point is not None:
        point = _vec(point, 2, f"{name}: point")
        if not (0 <= point[0] <= w and 0 <= point[1] <= h):
            raise TreeError(f"{name}: point: ({point[0]:g}, {point[1]:g}) is outside the {w} x {h} image")
    n_shapes, n_lights = len(scene.shapes), len(scene.lights)
    out = []
    for i, n in enumerate(nodes_in):
        where = f"{name}: nodes[{i}]"
        if not isinstance(n, dict):
            raise TreeError(f"{where}: must be an object")
        unknown = sorted(set(n) - FIELDS)
        if unknown:
            raise TreeError(f"{where}.{unknown[0]}: unknown field (known: {', '.join(sorted(FIELDS))})")
        kind = n.get("kind")
        if kind not in KINDS:
            raise TreeError(f"{where}.kind: must be one of {', '.join(KINDS)} (got {json.dumps(kind)[:40]})")
        parent = _int(n.get("parent", -1 if i == 0 else None), f"{where}.parent", -1, i - 1)
        if (parent == -1) != (i == 0) or (kind == "camera") != (i == 0):
            raise TreeError(f"{where}: only node 0 is the camera ray, with parent -1")
        if parent >= 0 and out[parent]["kind"] == "shadow":
            raise TreeError(f"{where}.parent: node {parent} is a shadow ray, which spawns nothing")
        depth = _int(n.get("depth", 0 if i == 0 else None), f"{where}.depth", 0, 64)
        want = 0 if i == 0 else out[parent]["depth"] + 1  # a shadow ray too: one level below its hit
        if depth != want:
            raise TreeError(f"{where}.depth: must be {want} (its parent's depth + 1)")
        node = {"parent": parent, "depth": depth, "kind": kind,
                "origin": _vec(n.get("origin"), 3, f"{where}.origin"),
                "direction": _vec(n.get("direction"), 3, f"{where}.direction", nonzero=True)}
        shape = _int(n.get("shape", -1), f"{where}.shape", -1, n_shapes - 1)
        light = _int(n.get("light", -1), f"{where}.light", -1, n_lights - 1)
        if kind == "shadow" and light < 0:
            raise TreeError(f"{where}.light: a shadow ray names its light (0 to {n_lights - 1})")
        status = n.get("status")
        if status is None:
            status = ("lit" if shape < 0 else "occluded") if kind == "shadow" else ("missed" if shape < 0 else None)
        if status is None or status not in STATUSES:
            raise TreeError(f"{where}.status: must be one of {', '.join(STATUSES)} (got {json.dumps(status)[:40]})")
        if (kind == "shadow") != (status in ("lit", "occluded", "behind")):
            raise TreeError(f"{where}.status: {status!r} is not a status of a {kind} ray")
        node.update(status=status, shape=shape, light=light,
                    entering=bool(n.get("entering", False)),
                    tmax=_num(n.get("tmax", 0.0), f"{where}.tmax", 0),
                    t=_num(n.get("t", 0.0), f"{where}.t", 0), point=_vec(n.get("point", [0, 0, 0]), 3, f"{where}.point"),
                    normal=_vec(n.get("normal", [0, 0, 0]), 3, f"{where}.normal"),
                    cos=_num(n.get("cos", 0.0), f"{where}.cos", -1, 1),
                    F=_num(n.get("F", 0.0), f"{where}.F", 0, 1), eta=_num(n.get("eta", 0.0), f"{where}.eta", 0),
                    weight=_vec(n.get("weight", [1, 1, 1]), 3, f"{where}.weight"),
                    factor=_vec(n.get("factor", [1, 1, 1]), 3, f"{where}.factor"),
                    albedo=_vec(n.get("albedo", [0, 0, 0]), 3, f"{where}.albedo"),
                    local=_vec(n.get("local", [0, 0, 0]), 3, f"{where}.local"),
                    radiance=_vec(n.get("radiance", [0, 0, 0]), 3, f"{where}.radiance"))
        for side in ("no_reflect", "no_refract"):
            v = n.get(side)
            if v not in SKIPS:
                raise TreeError(f"{where}.{side}: must be null or one of {', '.join(s for s in SKIPS if s)}")
            node[side] = v
        node.update(scene.describe_shape(shape))
        out.append(node)
    value = _vec(data["value"], 3, f"{name}: value") if data.get("value") is not None else out[0]["radiance"]
    return {"point": point, "value": value, "nodes": out, "renderer": "yours"}


FIELDS = {"kind", "parent", "depth", "origin", "direction", "shape", "light", "status", "entering", "tmax", "t",
          "point", "normal", "cos", "F", "eta", "weight", "factor", "albedo", "local", "radiance",
          "no_reflect", "no_refract"}


def read(path, scene) -> dict:
    """A tree file, checked (TreeError names the file and the field)."""
    p = Path(path)
    try:
        if not p.is_file():
            raise TreeError(f"{p}: no tree was written there")
        if p.stat().st_size > MAX_BYTES:
            raise TreeError(f"{p}: {p.stat().st_size} bytes; a tree file may hold {MAX_BYTES} at most")
        data = json.loads(p.read_text(errors="replace"))
    except (OSError, ValueError) as exc:
        raise TreeError(f"{p}: not a JSON tree ({str(exc)[:120]})") from None
    return normalise(data, scene, p.name)


def with_point(tree: dict, scene, x: int, y: int, sample: int, spp: int, pattern: str, name: str = "tree") -> dict:
    """``tree`` with its raster point: its own, or the centres' for that sample (a jittered tree must give one)."""
    if tree["point"] is None:
        if pattern != "centers":
            raise TreeError(f"{name}: point: a jittered tracer's tree must give its raster point")
        tree["point"] = sample_point(scene, x, y, sample, spp)
    return tree


def sample_point(scene, x: int, y: int, sample: int, spp: int) -> tuple[float, float]:
    """The raster point of a centres sample (SPEC.md, section 1): index b k + a at ((a + 0.5) / k, (b + 0.5) / k)."""
    k = round(spp ** 0.5)
    a, b = sample % k, sample // k
    return (x + (a + 0.5) / k, y + (b + 0.5) / k)
