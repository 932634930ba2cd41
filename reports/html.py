"""Renders the results record into HTML with Jinja2 (autoescaped: a scene name cannot inject markup).

It computes nothing the gate would disagree with: every number comes from ``results.json``.
"""
from __future__ import annotations

from pathlib import Path
from urllib.parse import quote

from jinja2 import Environment, FileSystemLoader, Undefined, select_autoescape
from markupsafe import Markup

from .svg import colour_for, line_chart

TEMPLATES = Path(__file__).resolve().parent / "templates"


def _env() -> Environment:
    env = Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(["html", "j2"]),
                      trim_blocks=True, lstrip_blocks=True)

    def num(v, digits=4):
        if v is None or isinstance(v, Undefined):
            return "–"
        if isinstance(v, str):
            return v
        if isinstance(v, bool):
            return "yes" if v else "no"
        return f"{v:.{digits}g}"

    env.filters["num"] = num
    # Every href and src: a scene named "a#b?c%d" must still link (autoescaping alone does not do that).
    env.filters["urlpath"] = lambda p: quote(str(p), safe="/")
    env.filters["pct"] = lambda v: "–" if v is None or isinstance(v, Undefined) else f"{100 * v:.2f} %"
    return env


def bench_charts(bench: dict | None) -> dict:
    """SVG charts from the benchmark's JSON: error against time per scene and in summary, and scaling."""
    if not bench:
        return {}
    out = {"scenes": [], "summary": None, "scaling": [], "table": bench.get("table", []),
           "equal_spp": bench.get("equal_spp", []), "equal_spp_controls": bench.get("equal_spp_controls", []),
           "targets": bench.get("targets", []),
           "settings": bench.get("settings", {})}
    summary = []
    for name, data in sorted(bench.get("scenes", {}).items()):
        series = []
        for label, rows in data.get("series", {}).items():
            series.append({"label": label, "x": [r["seconds"] for r in rows], "y": [r["relative_mse"] for r in rows],
                           "dash": "scalar" in label})
        out["scenes"].append({"name": name, "svg": Markup(line_chart(
            series, title=f"{name}: error against time", xlabel="seconds (median)",
            ylabel="relative MSE vs converged", logx=True, logy=True, width=460, height=300))})
    for label in bench.get("summary", {}):
        rows = bench["summary"][label]
        summary.append({"label": label, "x": [r["seconds"] for r in rows], "y": [r["relative_mse"] for r in rows],
                        "dash": "scalar" in label})
    if summary:
        out["summary"] = Markup(line_chart(summary, title="All canonical scenes: geometric-mean error against total time",
                                           xlabel="seconds (sum over scenes, median runs)", ylabel="relative MSE (geometric mean)",
                                           logx=True, logy=True, width=640, height=360))
    for key, title, xlabel in (("triangles", "Render time against triangle count", "triangles"),
                               ("spheres", "Render time against sphere count", "spheres"),
                               ("threads", "Render time against thread count", "threads")):
        data = bench.get("scaling", {}).get(key)
        if data:
            series = [{"label": label, "x": [r["n"] for r in rows], "y": [r["seconds"] for r in rows]}
                      for label, rows in data.items()]
            out["scaling"].append(Markup(line_chart(series, title=title, xlabel=xlabel, ylabel="seconds",
                                                    logx=key != "threads", logy=True, width=460, height=300)))
    emb = bench.get("embree") or {}
    if emb.get("primary"):
        series = []
        whos = [("tracer (render)", "tracer_mrays"), ("tracer (traversal alone)", "intersect_mrays"),
                ("Embree-16", "embree_mrays")]
        for who, key in whos:
            for threads in (1, 2):
                rows = [r for r in emb["primary"] if r["threads"] == threads and key in r]
                if not rows:  # a bench.json from before the traversal-alone measure
                    continue
                series.append({"label": f"{who} ({threads} thread{'s' if threads > 1 else ''})", "dash": threads == 1,
                               "x": [r["triangles"] for r in rows], "y": [r[key] for r in rows]})
        out["scaling"].append(Markup(line_chart(series, title="Primary rays against Embree 3 (rtcIntersect16)",
                                                xlabel="triangles", ylabel="Mrays/s", logx=True, logy=True,
                                                width=560, height=300)))  # six series: a wider legend
    if emb.get("build"):
        series = [{"label": who, "x": [r["triangles"] for r in emb["build"]], "y": [r[key] for r in emb["build"]]}
                  for who, key in (("tracer BVH build", "tracer_seconds"), ("Embree build (default)", "embree_seconds"))]
        out["scaling"].append(Markup(line_chart(series, title="BVH build time", xlabel="triangles", ylabel="seconds",
                                                logx=True, logy=True, width=460, height=300)))
    out["embree_skipped"] = emb.get("skipped")
    return out


def stability_charts(stab: dict | None) -> list:
    if not stab:
        return []
    charts = []
    for name, sw in stab.get("sweeps", {}).items():
        series = [{"label": label, "x": [r["x"] for r in rows], "y": [max(r["error"], 1e-12) for r in rows]}
                  for label, rows in sw["series"].items()]
        marks = [{"x": x, "label": f"{label} fails", "colour": colour_for(label, i)}
                 for i, (label, x) in enumerate(sw.get("fails_at", {}).items()) if x is not None]
        charts.append({"name": name, "note": sw.get("note", ""), "svg": Markup(line_chart(
            series, title=sw.get("title", name), xlabel=sw.get("xlabel", "x"), ylabel=sw.get("ylabel", "error"),
            logx=sw.get("logx", False), logy=True, width=460, height=300, marks=marks))})
    return charts


def write(results: dict, out: Path) -> Path:
    env = _env()
    scenes = sorted(results["scenes"], key=lambda s: (s["passed"], s["name"]))  # failures first
    charts = bench_charts(results.get("bench"))
    stab = stability_charts(results.get("stability"))
    common = {"results": results, "versions": results["versions"], "machine": results["machine"]}
    index = out / "index.html"
    index.write_text(env.get_template("index.html.j2").render(scenes=scenes, charts=charts, stability=stab,
                                                               stability_data=results.get("stability"), **common))
    for s in scenes:
        page = out / "scenes" / f"{s['name']}.html"
        page.parent.mkdir(parents=True, exist_ok=True)
        page.write_text(env.get_template("scene.html.j2").render(s=s, **common))
    return index
