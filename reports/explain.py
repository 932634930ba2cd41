"""``python -m reports explain SCENE X Y``: one camera sample's ray tree, as the built-in tracer traced it
and as the reference traces it, aligned node by node, with the first node where they part.

Both trees are recorded by the code that renders: the tracer's by a recording build of its core
(``tracer.ray_tree``), the reference's by the integrator's scalar recursion in Mitsuba's scalar_rgb
variant (``reference.raytree``). Both start from the tracer's raster point for the sample.

Nodes are matched by their place in the tree: the camera ray, then under each hit its shadow ray to light
k, its reflected ray and its refracted ray. A node *diverges* when something of its own differs (its
kind or status, the shape it hits, its direction, where it hits, the Fresnel term, its factor, or what it
adds itself); a radiance that differs only because a child's does is not the node's divergence. The first
diverging node in pre-order is marked, with a one-line reading.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

import scenes
from reference.gate import jsonable

# What "differs" means, per quantity, for a node at depth d. Mitsuba computes in float32 and starts every
# secondary ray up to 1.5e-4 (1 + |p|) off its surface, so two correct trees drift apart with depth (curved
# glass turns a moved origin into a turned ray). Measured on every canonical scene (sample 0 of every ninth
# pixel that is well-conditioned, 14,151 aligned nodes, tests/test_explain.py repeats a part of it): no
# status, hit or structure difference at all; the largest angle 6.4e-4 rad at depth 2 and 3.6e-3 at depth
# 4, F 4.9e-4 at depth 1 and 2.5e-3 at depth 5, factors 1.1e-2 relative at depth 5, hit points 3.2e-3
# (1 + |p|) at depth 5. The tolerances grow as (1 + d) and hold those with a margin; planted faults are
# 10x to 100x beyond them (a tilted mirror 5e-2 rad, Snell's eta inverted 0.2 rad, a constant Fresnel 6e-2).
ANGLE_TOL = 2e-3  # radians, times (1 + d)
POINT_TOL = 1e-3  # times (1 + |p|) (1 + d)
F_TOL = 1e-3  # times (1 + d)
FACTOR_RTOL = 5e-3  # times (1 + d)
ATOL, RTOL = 1e-4, 1e-3  # what a node adds to the pixel (its weight times its own term), times (1 + d)


def _grow(d: int) -> float:
    return 1.0 + d


KIND_WORDS = {"camera": "camera", "reflected": "reflected", "refracted": "refracted", "shadow": "shadow"}


class ExplainError(ValueError):
    """A request explain cannot answer (a pixel outside the image, a sample index out of range...)."""


def _eta_text(eta: float) -> str:
    if not eta:
        return "-"
    return f"1/{1 / eta:.4g}" if eta < 1 else f"{eta:.4g}"


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))
    return math.acos(max(-1.0, min(1.0, c)))


def _differs(a, b, atol=ATOL, rtol=RTOL) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return bool((np.abs(a - b) > atol + rtol * np.abs(b)).any())


def _key(node: dict) -> tuple:
    return (node["kind"], node["light"]) if node["kind"] == "shadow" else (node["kind"], -1)


def _children(nodes: list[dict]) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {i: [] for i in range(len(nodes))}
    for i, n in enumerate(nodes):
        if n["parent"] >= 0:
            out[n["parent"]].append(i)
    return out


def _label(node: dict) -> str:
    if node["kind"] == "shadow":
        return f"shadow ray to light {node['light']}"
    return f"{KIND_WORDS[node['kind']]} ray"


def _skip_words(why: str | None) -> str:
    return {"below_min_weight": "its weight is below MIN_WEIGHT", "budget": "the sample's ray budget is spent",
            "total_internal_reflection": "total internal reflection", "not_applicable": "no such branch",
            None: "it is traced"}.get(why, str(why))


def node_differences(t: dict, r: dict) -> list[dict]:
    """What of a node's own differs between the tracer (t) and the reference (r), most telling first."""
    d: list[dict] = []
    g = _grow(r["depth"])
    if t["status"] != r["status"]:
        d.append({"what": "status", "tracer": t["status"], "reference": r["status"]})
    if t["shape"] != r["shape"] and t["kind"] != "shadow":
        d.append({"what": "hit", "tracer": t.get("shape_name") or "nothing", "reference": r.get("shape_name") or "nothing"})
    if t["kind"] == "shadow" and t["status"] == r["status"] == "occluded" and t["shape"] != r["shape"]:
        d.append({"what": "blocker", "tracer": t.get("shape_name"), "reference": r.get("shape_name")})
    ang = _angle(t["direction"], r["direction"])
    if ang > ANGLE_TOL * g:
        d.append({"what": "direction", "degrees": math.degrees(ang)})
    if t["status"] in ("diffuse", "specular", "depth_limit") and t["shape"] == r["shape"]:
        p, q = np.asarray(t["point"]), np.asarray(r["point"])
        if np.linalg.norm(p - q) > POINT_TOL * g * (1 + np.abs(q).max()):
            d.append({"what": "point", "distance": float(np.linalg.norm(p - q))})
    if abs(t["F"] - r["F"]) > F_TOL * g:
        d.append({"what": "F", "tracer": t["F"], "reference": r["F"]})
    if _differs(t["factor"], r["factor"], atol=1e-7, rtol=FACTOR_RTOL * g):
        d.append({"what": "factor", "tracer": list(t["factor"]), "reference": list(r["factor"])})
    w = np.asarray(r["weight"], float)  # what the node's own term is worth in the pixel
    if _differs(w * np.asarray(t["local"]), w * np.asarray(r["local"]), atol=ATOL * g, rtol=RTOL * g):
        d.append({"what": "local", "tracer": list(t["local"]), "reference": list(r["local"])})
    for side in ("no_reflect", "no_refract"):
        if t["status"] == r["status"] == "specular" and t.get(side) != r.get(side):
            d.append({"what": side, "tracer": t.get(side), "reference": r.get(side)})
    return d


def align(tn: list[dict], rn: list[dict]) -> list[dict]:
    """The two trees merged in pre-order: one row per place in the tree, with either side's node index
    (None where that side has no such ray) and the node's own differences."""
    tc, rc = _children(tn), _children(rn)
    rows: list[dict] = []

    def visit(ti, ri, depth, parent_row):
        t = tn[ti] if ti is not None else None
        r = rn[ri] if ri is not None else None
        node = t or r
        row = {"depth": depth, "kind": node["kind"], "light": node["light"], "label": _label(node),
               "tracer": ti, "reference": ri, "parent": parent_row, "differences": []}
        # What the node's subtree is worth in the pixel on each side: its weight times its radiance.
        worth = lambda n: np.asarray(n["weight"], float) * np.asarray(n["radiance"], float) if n else np.zeros(3)  # noqa
        row["matters"] = _differs(worth(t), worth(r))
        if t is not None and r is not None:
            row["differences"] = node_differences(t, r)
            row["radiance_differs"] = _differs(t["radiance"], r["radiance"])
        else:
            row["differences"] = [{"what": "missing", "side": "tracer" if t is None else "reference"}]
            row["radiance_differs"] = True
        rows.append(row)
        me = len(rows) - 1
        kids_t = {_key(tn[i]): i for i in tc[ti]} if ti is not None else {}
        kids_r = {_key(rn[i]): i for i in rc[ri]} if ri is not None else {}
        order = sorted(set(kids_t) | set(kids_r),
                       key=lambda k: ({"shadow": 0, "reflected": 1, "refracted": 2}[k[0]], k[1]))
        for k in order:
            visit(kids_t.get(k), kids_r.get(k), depth + 1, me)

    visit(0 if tn else None, 0 if rn else None, 0, None)
    return rows


def reading(row: dict, tn: list[dict], rn: list[dict]) -> str:
    """One line on a diverging row, e.g. 'depth 1 refracted ray: directions differ by 3.1 deg (...)'."""
    head = f"depth {row['depth']} {row['label']}"
    t = tn[row["tracer"]] if row["tracer"] is not None else None
    r = rn[row["reference"]] if row["reference"] is not None else None
    diff = row["differences"][0]
    what = diff["what"]
    if what == "missing":
        by, other = ("the reference", "the tracer") if t is None else ("the tracer", "the reference")
        why = f" ({row['why']})" if row.get("why") else ""
        return f"{head}: traced by {by}, not by {other}{why}"
    if what == "status":
        def st(n):
            if n["status"] == "occluded":
                return f"occluded by {n.get('shape_name') or 'something'}"
            return {"depth_limit": "stopped at the depth limit (black)", "missed": "missed everything",
                    "behind": "light behind the surface"}.get(n["status"], n["status"])
        return f"{head}: {st(t)} here, {st(r)} in the reference"
    if what == "hit":
        return f"{head}: hits {diff['tracer']} here, {diff['reference']} in the reference"
    if what == "blocker":
        return f"{head}: blocked by {diff['tracer']} here, by {diff['reference']} in the reference"
    if what == "direction":
        ctx = ""
        if t["kind"] == "refracted" and t["parent"] >= 0 and r["parent"] >= 0:
            et, er = tn[t["parent"]]["eta"], rn[r["parent"]]["eta"]
            ctx = (f" (eta {_eta_text(et)} here, {_eta_text(er)} in the reference)" if abs(et - er) > 1e-6
                   else f" (eta {_eta_text(et)} on both sides: Snell's law itself differs)")
        elif t["kind"] == "reflected":
            ctx = " (same hit and normal: the mirror direction itself differs)" if t["parent"] >= 0 and \
                _angle(tn[t["parent"]]["normal"], rn[r["parent"]]["normal"]) < ANGLE_TOL else ""
        return f"{head}: directions differ by {diff['degrees']:.3g} deg{ctx}"
    if what == "point":
        return f"{head}: hit points {diff['distance']:.3g} apart"
    if what == "F":
        return (f"{head}: Fresnel F {diff['tracer']:.4g} here, {diff['reference']:.4g} in the reference "
                f"(eta {_eta_text(t['eta'])} here, {_eta_text(r['eta'])})")
    if what == "factor":
        return (f"{head}: weight factor {_fmt(diff['tracer'])} here, {_fmt(diff['reference'])} in the reference")
    if what == "local":
        return f"{head}: adds {_fmt(diff['tracer'])} here, {_fmt(diff['reference'])} in the reference"
    if what in ("no_reflect", "no_refract"):
        branch = "reflected" if what == "no_reflect" else "refracted"
        return (f"{head}: its {branch} ray: {_skip_words(diff['tracer'])} here, {_skip_words(diff['reference'])} "
                "in the reference")
    return f"{head}: {what} differs"


def _fmt(v) -> str:
    v = [float(x) for x in v]
    if len(set(v)) == 1:
        return f"{v[0]:.4g}"
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def _why_missing(row: dict, rows: list[dict], tn, rn) -> str | None:
    """Why the side without a row's ray has none, from that side's parent node."""
    par = rows[row["parent"]] if row["parent"] is not None else None
    if par is None:
        return None
    side = "tracer" if row["tracer"] is None else "reference"
    idx = par[side]
    if idx is None:
        return None
    n = (tn if side == "tracer" else rn)[idx]
    if n["status"] == "depth_limit":
        return f"the {side} stops at the depth limit there"
    if n["status"] != "specular" and row["kind"] != "shadow":
        return f"the {side}'s ray there is {n['status']}"
    key = "no_reflect" if row["kind"] == "reflected" else ("no_refract" if row["kind"] == "refracted" else None)
    if key and n.get(key):
        return f"the {side} skips it: {_skip_words(n[key])}"
    return None


def compare(tracer_tree: dict | None, reference_tree: dict) -> dict:
    """The aligned rows, the first divergence (or None) and the two sample values."""
    tn = tracer_tree["nodes"] if tracer_tree else []
    rn = reference_tree["nodes"]
    if not tracer_tree:
        return {"rows": None, "first_divergence": None}
    rows = align(tn, rn)
    for row in rows:
        if row["differences"] and row["differences"][0]["what"] == "missing":
            row["why"] = _why_missing(row, rows, tn, rn)
    # The first node that differs and whose subtree is worth a different amount in the pixel; failing that,
    # the first that differs at all, marked minor (deep in glass, offsets alone part two correct trees).
    first = next((i for i, r in enumerate(rows) if r["differences"] and r["matters"]), None)
    minor = False
    if first is None:
        first = next((i for i, r in enumerate(rows) if r["differences"]), None)
        minor = first is not None
    if first is None and rows and rows[0]["radiance_differs"]:
        # Nothing local differs but the value does: the deepest row whose radiance differs with agreeing children.
        cand = [i for i, r in enumerate(rows) if r["radiance_differs"]
                and not any(c["parent"] == i and c["radiance_differs"] for c in rows)]
        first = cand[-1] if cand else 0
        rows[first]["differences"] = [{"what": "local", "tracer": tn[rows[first]["tracer"]]["radiance"],
                                       "reference": rn[rows[first]["reference"]]["radiance"]}]
    fd = None
    if first is not None:
        row = rows[first]
        fd = {"row": first, "depth": row["depth"], "kind": row["kind"], "light": row["light"],
              "what": row["differences"][0]["what"], "minor": minor,
              "reading": reading(row, tn, rn) + (" (minor: what it leads to is within the pixel's tolerance)"
                                                 if minor else "")}
        rows[first]["first"] = True
    return {"rows": rows, "first_divergence": fd}


def explain(scene, x: int, y: int, *, sample: int | None = 0, spp: int | None = None, pattern: str | None = None,
            seed: int = 0, faults: int = 0, tracer_scene=None, with_tracer: bool = True) -> dict:
    """Both trees of one camera sample and their comparison, as plain data (what --json prints).

    ``sample=None`` picks the pixel's sample whose two values differ most (the first one on a tie).
    ``tracer_scene`` lets the tracer trace a different scene from the reference's (a planted fault made by
    editing the scene); ``with_tracer=False`` gives the reference's tree alone (an external tracer's
    report: what should happen at that sample)."""
    return explain_many(scene, [(x, y)], sample=sample, spp=spp, pattern=pattern, seed=seed, faults=faults,
                        tracer_scene=tracer_scene, with_tracer=with_tracer)[0]


def explain_many(scene, pixels, *, sample: int | None = 0, spp: int | None = None, pattern: str | None = None,
                 seed: int = 0, faults: int = 0, tracer_scene=None, with_tracer: bool = True) -> list[dict]:
    """``explain`` for several pixels, with each renderer's scene prepared once (the report's worst pixels)."""
    import tracer
    from reference.raytree import ray_trees

    if spp is not None or pattern is not None:
        scene = scenes.with_overrides(scene, spp=spp, pattern=pattern)
        if tracer_scene is not None:
            tracer_scene = scenes.with_overrides(tracer_scene, spp=spp, pattern=pattern)
    spp, pattern = scene.render.spp, scene.render.pattern
    w, h = scene.camera.width, scene.camera.height
    for x, y in pixels:
        for name, v, hi in (("X", x, w), ("Y", y, h)):
            if not 0 <= v < hi:
                raise ExplainError(f"{scene.name}: {name} must be from 0 to {hi - 1} (got {v})")
    if sample is not None and not 0 <= sample < spp:
        raise ExplainError(f"{scene.name}: --sample must be from 0 to {spp - 1} (got {sample})")
    samples = list(range(spp)) if sample is None else [sample]
    ts = tracer_scene or scene
    core = tracer.prepare(ts)
    # The tracer's trees (or, for the reference alone, just the points its sampler draws there).
    ttrees = {(x, y, i): tracer.ray_tree(ts, x, y, sample=i, seed=seed, faults=faults if with_tracer else 0, core=core)
              for x, y in pixels for i in samples}
    keys = list(ttrees)
    rtrees = dict(zip(keys, ray_trees(scene, [ttrees[k]["point"] for k in keys])))
    cond = _conditioning(scene, spp, pattern)
    results = []
    for x, y in pixels:
        def gap(i):
            a, b = np.asarray(ttrees[(x, y, i)]["value"]), np.asarray(rtrees[(x, y, i)]["value"])
            return float(np.abs(a - b).max())
        i = samples[0] if len(samples) == 1 or not with_tracer else max(samples, key=lambda k: (gap(k), -k))
        tt, rt = ttrees[(x, y, i)], rtrees[(x, y, i)]
        cmp = compare(tt if with_tracer else None, rt)
        results.append(jsonable({"scene": scene.name, "pixel": [x, y], "sample": i, "spp": spp, "pattern": pattern,
                               "seed": seed, "point": list(tt["point"]), "tracer": tt if with_tracer else None,
                               "reference": rt, "chosen": "given" if sample is not None else "most divergent",
                               "conditioning": _pixel_conditioning(cond, x, y), **cmp}))
    return results


def explain_yours(scene, x: int, y: int, tracer, folder, *, spp: int, sample: int | None = None,
                  tries: int = 4) -> dict:
    """Another tracer's own tree (its --tree-cmd, reference.usertree) against the reference's, at the raster
    point that tracer traced. ``sample=None`` tries the pixel's samples in order (at most ``tries``) and keeps
    the first whose trees part, else the first."""
    pattern = tracer.effective_pattern
    w, h = scene.camera.width, scene.camera.height
    for name, v, hi in (("X", x, w), ("Y", y, h)):
        if not 0 <= v < hi:
            raise ExplainError(f"{scene.name}: {name} must be from 0 to {hi - 1} (got {v})")
    if sample is not None and not 0 <= sample < spp:
        raise ExplainError(f"{scene.name}: --sample must be from 0 to {spp - 1} (got {sample})")
    samples = [sample] if sample is not None else list(range(min(spp, tries)))
    cond = _conditioning(scene, spp, pattern)
    first = None
    for i in samples:
        yours = tracer.tree(scene, Path(folder), x=x, y=y, sample=i, spp=spp)
        res = _against_reference(scene, x, y, i, spp, pattern, yours, tracer.label,
                                 "given" if sample is not None else "first that parts", cond)
        first = first or res
        if res["first_divergence"] is not None:
            return res
    return first


def _against_reference(scene, x, y, sample, spp, pattern, yours, label, chosen, cond) -> dict:
    """Another tracer's tree of one sample beside the reference's at the same raster point, compared."""
    from reference.raytree import ray_trees
    ref = ray_trees(scene, [yours["point"]])[0]
    return jsonable({"scene": scene.name, "pixel": [x, y], "sample": sample, "spp": spp, "pattern": pattern,
                     "seed": 0, "point": list(yours["point"]), "tracer": yours, "reference": ref, "renderer": label,
                     "chosen": chosen, "conditioning": _pixel_conditioning(cond, x, y), **compare(yours, ref)})


def _conditioning(scene, spp: int, pattern: str):
    """The exact reference's conditioning mask when these are its points (the scene's own centres)."""
    if pattern != "centers":
        return None
    from reference import store
    try:
        ref = store.load(scene, kinds=("exact",))
    except Exception:  # no stored reference (a scene of one's own): nothing to say
        return None
    return ref.conditioning if ref.meta["images"]["exact"]["spp"] == spp else None


def _pixel_conditioning(cond, x: int, y: int) -> dict | None:
    if cond is None:
        return None
    causes = [c for c in ("offset", "edge", "cutoff") if bool(getattr(cond, c)[y, x])]
    return {"ill": bool(causes), "causes": causes, "spread": float(cond.spread[y, x])}


# ---- text -----------------------------------------------------------------------------------------------

def _vec(v, digits=4) -> str:
    if v is None or isinstance(v, str):
        return str(v)
    return "(" + ", ".join(f"{float(c):.{digits}g}" for c in v) + ")"


def node_lines(n: dict | None) -> list[str]:
    """What one node says, a few short lines."""
    if n is None:
        return ["(no such ray)"]
    # Positions with 7 digits: far from the origin (1e5) a start offset only shows in the last ones.
    lines = [f"o={_vec(n['origin'], 7)} d={_vec(n['direction'])}"]
    st = n["status"]
    if n["kind"] == "shadow":
        tmax = n["tmax"]
        what = {"lit": "reaches the light", "occluded": f"occluded by {n.get('shape_name')}",
                "behind": "light behind the surface: not traced"}[st]
        lines.append(f"{what}; cos {n['cos']:.4g}" + (f"; tmax {tmax:.4g}" if isinstance(tmax, float) else ""))
        lines.append(f"adds {_vec(n['local'])}")
        return lines
    if st == "missed":
        lines.append(f"misses: background {_vec(n['local'])}")
    else:
        side = "entering" if n["entering"] else "leaving"
        lines.append(f"hits {n.get('shape_name')} [{n.get('material_kind')}] t={n['t']:.6g} {side}, cos {n['cos']:.4g}")
        lines.append(f"p={_vec(n['point'], 7)} n={_vec(n['normal'])}")
        if st == "diffuse":
            lines.append(f"albedo {_vec(n['albedo'])}, ambient term {_vec(n['local'])}")
        elif st == "depth_limit":
            lines.append("specular at the depth limit: black")
        else:
            if n.get("material_kind") == "glass":
                lines.append(f"F {n['F']:.5g}, eta {_eta_text(n['eta'])}")
            for side_key, branch in (("no_reflect", "reflected"), ("no_refract", "refracted")):
                if n.get(side_key) and n[side_key] != "not_applicable":
                    lines.append(f"no {branch} ray: {_skip_words(n[side_key])}")
    lines.append(f"weight {_vec(n['weight'])}, factor {_vec(n['factor'])}, returns {_vec(n['radiance'], 6)}")
    return lines


def _indent(depth: int) -> str:
    """Two spaces a level, up to 12 levels (a fifty-bounce corridor would push the columns off the page)."""
    return "  " * min(depth, 12)


def format_text(res: dict) -> str:
    x, y = res["pixel"]
    px, py = res["point"]
    out = [f"{res['scene']}: pixel ({x}, {y}), sample {res['sample']} of {res['spp']} ({res['pattern']}), "
           f"raster point ({px:.6g}, {py:.6g})"]
    tt, rt = res["tracer"], res["reference"]
    who = res.get("renderer") or "tracer"
    if tt:
        out.append(f"  sample value: {who} {_vec(tt['value'], 7)}, reference {_vec(rt['value'], 7)}")
    else:
        out.append(f"  the reference alone (what should happen here): value {_vec(rt['value'], 7)}")
    fd = res.get("first_divergence")
    if tt:
        out.append(f"  first divergence: {fd['reading']}" if fd else "  the two trees agree node by node")
    c = res.get("conditioning")
    if c and c["ill"]:
        why = {"offset": "the ray-start offset", "edge": "where on an edge its samples fall",
               "cutoff": "whether branches of little weight are pruned"}
        out.append(f"  this pixel is ill-conditioned ({', '.join(c['causes'])}): its value depends on "
                   f"{' and '.join(why[k] for k in c['causes'])}, a choice two correct renderers make "
                   "differently; exact mode does not require it to match")
    out.append("")
    width = 66
    if res.get("rows") is None:  # the reference's tree alone
        for i, n in enumerate(rt["nodes"]):
            pre = _indent(n["depth"])
            out.append(f"{pre}[{i}] depth {n['depth']} {_label(n)}")
            out += [f"{pre}    {s}" for s in node_lines(n)]
        return "\n".join(out)
    out.append(f"{'':4}{who:<{width}} | reference")
    for i, row in enumerate(res["rows"]):
        pre = _indent(row["depth"])
        mark = ">> " if row.get("first") else ("!  " if row["differences"] else "   ")
        out.append(f"{mark}{pre}depth {row['depth']} {row['label']}"
                   + (f"   <-- first divergence: {fd['reading']}" if row.get("first") else ""))
        a = node_lines(tt["nodes"][row["tracer"]] if row["tracer"] is not None else None)
        b = node_lines(rt["nodes"][row["reference"]] if row["reference"] is not None else None)
        for k in range(max(len(a), len(b))):
            la = a[k] if k < len(a) else ""
            lb = b[k] if k < len(b) else ""
            out.append(f"   {pre} {la[:width - len(pre)]:<{width - len(pre)}} | {lb}")
    return "\n".join(out)


# ---- command line ---------------------------------------------------------------------------------------

def main(argv=None, prog: str = "python -m reports explain") -> int:
    ap = argparse.ArgumentParser(prog=prog,
                                 description="One camera sample's ray tree in the tracer and in the reference, "
                                             "aligned, with the first node where they part.")
    ap.add_argument("scene", help="a scene file")
    ap.add_argument("x", type=int, help="pixel column (0 is the left)")
    ap.add_argument("y", type=int, help="pixel row (0 is the top)")
    ap.add_argument("--sample", type=int, default=None,
                    help="which of the pixel's samples (default: the one whose two values differ most)")
    ap.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    ap.add_argument("--pattern", choices=("centers", "jittered"), help="sample pattern (default: the scene's)")
    ap.add_argument("--seed", type=int, default=0, help="the jittered pattern's seed (default 0)")
    ap.add_argument("--reference-only", action="store_true",
                    help="the reference's tree alone (for a pixel of another tracer's report)")
    ap.add_argument("--fault", action="append", default=[],
                    help="plant one of tracer.FAULTS in the built-in tracer (to see explain work)")
    ap.add_argument("--tree-cmd", help="your tracer's command that writes one sample's ray tree to {tree} "
                                       "(placeholders {scene} {scene_json} {tree} {x} {y} {sample} {spp} {pattern} "
                                       "{seed}; SPEC.md, \"Your own ray tree\"): compared with the reference's")
    ap.add_argument("--tree", help="a ray tree your tracer already wrote (JSON, SPEC.md), for pixel X Y's "
                                   "--sample: compared with the reference's")
    ap.add_argument("--json", action="store_true", help="print the trees and their comparison as JSON")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if not 0 <= args.seed < 2 ** 63:  # the core's seed is an unsigned 64-bit integer, as tracer render checks
        print(f"--seed: must be from 0 to 2^63 - 1 (got {args.seed})", file=sys.stderr)
        return 2
    import scenes
    import tracer
    path = Path(args.scene)
    try:
        scene = scenes.load(path)
    except scenes.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    faults = 0
    for f in args.fault:
        if f not in tracer.FAULTS:
            print(f"--fault: one of {', '.join(sorted(tracer.FAULTS))} (got {f!r})", file=sys.stderr)
            return 2
        faults |= tracer.FAULTS[f]
    from reference import external, usertree
    if sum(map(bool, (args.tree_cmd, args.tree, args.reference_only or args.fault))) > 1:
        print("--tree-cmd, --tree and --reference-only/--fault are alternatives: give one", file=sys.stderr)
        return 2
    try:
        if args.spp is not None or args.pattern is not None:
            scene = scenes.with_overrides(scene, spp=args.spp, pattern=args.pattern)
        if args.tree_cmd:
            t = external.Tracer("prog {scene} {out}", pattern=scene.render.pattern, label="yours",
                                tree_command=args.tree_cmd)
            import tempfile
            with tempfile.TemporaryDirectory(prefix="whitted-tree-") as tmp:
                res = explain_yours(scene, args.x, args.y, t, tmp, spp=scene.render.spp, sample=args.sample)
        elif args.tree:
            if args.sample is None:
                print("--tree: give the tree's --sample too", file=sys.stderr)
                return 2
            st = scene.render
            yours = usertree.with_point(usertree.read(args.tree, scene), scene, args.x, args.y, args.sample, st.spp,
                                        st.pattern, args.tree)
            res = _against_reference(scene, args.x, args.y, args.sample, st.spp, st.pattern, yours, "yours", "given",
                                     _conditioning(scene, st.spp, st.pattern))
        else:
            res = explain(scene, args.x, args.y, sample=args.sample, seed=args.seed, faults=faults,
                          with_tracer=not args.reference_only)
    except (ExplainError, scenes.SceneError, ValueError, external.TracerError, external.UsageError) as exc:
        print(f"{path}: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(res, indent=1) if args.json else format_text(res))
    return 0
