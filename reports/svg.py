"""Small, dependency-free SVG charts (log or linear axes, lines with markers, a legend)."""
from __future__ import annotations

import math
from html import escape

PALETTE = ["#059669", "#d97706", "#7c3aed", "#0891b2", "#db2777", "#4b5563"]
# One colour per renderer on every chart, whatever the series is called (matched in this order).
RENDERER_COLOURS = (("scalar", "#f97316"), ("mitsuba", "#dc2626"), ("embree", "#059669"), ("numpy", "#7c3aed"),
                    ("traversal", "#0891b2"), ("tracer", "#2563eb"))  # the tracer's traversal alone: its own colour


def colour_for(label: str, i: int) -> str:
    low = label.lower()
    if " vs " in low:  # a comparison of two renderers is neither's colour
        return "#6b7280"
    for key, colour in RENDERER_COLOURS:
        if key in low:
            return colour
    return PALETTE[i % len(PALETTE)]


def _ticks(lo: float, hi: float, log: bool) -> list[float]:
    if log:
        a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
        step = max(1, (b - a) // 6)
        ticks = [10.0 ** k for k in range(a, b + 1, step)]
        if sum(lo <= t <= hi for t in ticks) < 2:  # under a decade or two: 1, 2, 5 of each decade
            ticks = [m * 10.0 ** k for k in range(a, b + 1) for m in (1, 2, 5)]
        if sum(lo <= t <= hi for t in ticks) < 2:  # still too narrow: plain linear ticks
            return _ticks(lo, hi, False)
        return ticks
    span = hi - lo or 1.0
    step = 10 ** math.floor(math.log10(span / 5))
    for m in (1, 2, 5, 10):
        if span / (step * m) <= 6:
            step *= m
            break
    start = math.ceil(lo / step) * step
    return [start + i * step for i in range(int((hi - start) / step) + 1)]


def _fmt(v: float) -> str:
    if v == 0:
        return "0"
    if abs(v) >= 1e4 or abs(v) < 1e-2:
        e = int(math.floor(math.log10(abs(v))))
        m = v / 10 ** e
        return f"1e{e}" if abs(m - 1) < 1e-9 else f"{m:.1f}e{e}"
    return f"{v:g}"


def line_chart(series: list[dict], *, title: str, xlabel: str, ylabel: str, logx=False, logy=False,
               width=560, height=340, marks: list[dict] | None = None) -> str:
    """series: [{"label": str, "x": [...], "y": [...], "dash": bool}]; marks: [{"x": v, "label": str}]."""
    pts = [(x, y) for s in series for x, y in zip(s["x"], s["y"])
           if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)
           and (not logx or x > 0) and (not logy or y > 0)]
    # the legend sits right of the plot: wide enough for its longest label (about 6 px a character)
    L, T, B = 64, 30, 46
    R = max(150, 44 + int(6.2 * max((len(s["label"]) for s in series), default=0)))
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" width="{width}" '
           f'height="{height}" role="img" aria-label="{escape(title)}" class="chart">',
           f'<text x="{L}" y="18" font-size="13" font-weight="bold">{escape(title)}</text>']
    if not pts:
        out.append(f'<text x="{L}" y="{height / 2}" font-size="12">no data</text></svg>')
        return "".join(out)
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    if logx:
        x0, x1 = x0 / 1.3, x1 * 1.3
    elif x0 == x1:
        x0, x1 = x0 - 1, x1 + 1
    if logy:
        y0, y1 = y0 / 1.5, y1 * 1.5
    else:
        pad = (y1 - y0) * 0.08 or abs(y1) * 0.1 or 1.0
        y0, y1 = y0 - pad, y1 + pad
    pw, ph = width - L - R, height - T - B

    def tx(x):
        return L + pw * ((math.log10(x) - math.log10(x0)) / (math.log10(x1) - math.log10(x0)) if logx else (x - x0) / (x1 - x0))

    def ty(y):
        return T + ph * (1 - ((math.log10(y) - math.log10(y0)) / (math.log10(y1) - math.log10(y0)) if logy else (y - y0) / (y1 - y0)))

    out.append(f'<rect x="{L}" y="{T}" width="{pw}" height="{ph}" fill="none" stroke="#999"/>')
    for v in _ticks(x0, x1, logx):
        if x0 <= v <= x1:
            X = tx(v)
            out.append(f'<line x1="{X:.1f}" y1="{T}" x2="{X:.1f}" y2="{T + ph}" stroke="#eee"/>'
                       f'<text x="{X:.1f}" y="{T + ph + 14}" font-size="10" text-anchor="middle">{_fmt(v)}</text>')
    for v in _ticks(y0, y1, logy):
        if y0 <= v <= y1:
            Y = ty(v)
            out.append(f'<line x1="{L}" y1="{Y:.1f}" x2="{L + pw}" y2="{Y:.1f}" stroke="#eee"/>'
                       f'<text x="{L - 4}" y="{Y + 3:.1f}" font-size="10" text-anchor="end">{_fmt(v)}</text>')
    out.append(f'<text x="{L + pw / 2}" y="{height - 8}" font-size="11" text-anchor="middle">{escape(xlabel)}</text>'
               f'<text x="14" y="{T + ph / 2}" font-size="11" text-anchor="middle" '
               f'transform="rotate(-90 14 {T + ph / 2})">{escape(ylabel)}</text>')
    for m in marks or []:
        if m.get("x") is not None and x0 <= m["x"] <= x1:
            X = tx(m["x"])
            out.append(f'<line x1="{X:.1f}" y1="{T}" x2="{X:.1f}" y2="{T + ph}" stroke="{m.get("colour", "#dc2626")}" '
                       f'stroke-dasharray="4 3"/><text x="{X + 3:.1f}" y="{T + 12}" font-size="10" '
                       f'fill="{m.get("colour", "#dc2626")}">{escape(m["label"])}</text>')
    for i, s in enumerate(series):
        colour = s.get("colour") or colour_for(s["label"], i)
        p = [(tx(x), ty(y)) for x, y in zip(s["x"], s["y"]) if x is not None and y is not None
             and math.isfinite(x) and math.isfinite(y) and (not logx or x > 0) and (not logy or y > 0)]
        if len(p) > 1:
            d = " ".join(f"{a:.1f},{b:.1f}" for a, b in p)
            dash = ' stroke-dasharray="5 3"' if s.get("dash") else ""
            out.append(f'<polyline points="{d}" fill="none" stroke="{colour}" stroke-width="1.8"{dash}/>')
        raw = [(x, y) for x, y in zip(s["x"], s["y"]) if x is not None and y is not None
               and math.isfinite(x) and math.isfinite(y) and (not logx or x > 0) and (not logy or y > 0)]
        for (a, b), (x, y) in zip(p, raw):  # hover: the point's values
            out.append(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="3" fill="{colour}"><title>{escape(s["label"])}: '
                       f'{escape(xlabel)} {x:.4g}, {escape(ylabel)} {y:.4g}</title></circle>')
        ly = T + 14 + 16 * i
        dash = ' stroke-dasharray="5 3"' if s.get("dash") else ""  # the legend's line as the series draws it
        out.append(f'<line x1="{L + pw + 10}" y1="{ly - 4}" x2="{L + pw + 28}" y2="{ly - 4}" stroke="{colour}" '
                   f'stroke-width="2"{dash}/><text x="{L + pw + 32}" y="{ly}" font-size="10">{escape(s["label"])}</text>')
    out.append("</svg>")
    return "".join(out)
