"""``whitted preview SCENE`` (``python -m reports preview``): one quick PNG for framing a scene before its
reference is made.

Left: Mitsuba's render at the scene's own centres, each pixel tinted by its effect region (the regions the
gate checks: reflection, refraction, shadow, lit diffuse, edges, background; reference/regions.py) and each
light in view marked with its number. Right: the scene seen from above (x, z) and from the side (z, y):
the shapes' outlines, the camera with its field of view, the lights, look_at. It renders once (about a
second at 256 x 192 once Mitsuba's kernels are compiled) and writes nothing else.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

LIGHT = (255, 235, 60)
CAMERA = (255, 255, 255)
SHAPE = (170, 170, 170)
PANEL = 300  # pixels of each view from outside


def _project(scene, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (x, y) of world points and whether each is in front of the camera."""
    from scenes.export import camera_basis
    b = camera_basis(scene)
    c = scene.camera
    v = np.atleast_2d(points) - np.asarray(c.eye, np.float64)
    z = v @ np.asarray(b["forward"])
    with np.errstate(divide="ignore", invalid="ignore"):
        sx = (v @ np.asarray(b["right"])) / z / b["tan_x"]
        sy = (v @ np.asarray(b["up"])) / z / b["tan_y"]
    return np.stack([(sx + 1) / 2 * c.width, (1 - sy) / 2 * c.height], -1), z > 0


def _outline(shape) -> list[np.ndarray]:
    """World-space polylines that draw a shape from outside."""
    if shape.kind == "sphere":
        t = np.linspace(0, 2 * np.pi, 49)
        c, r = np.asarray(shape.center), shape.radius
        circ = np.stack([np.cos(t), np.sin(t)], -1) * r
        return [c + np.stack([circ[:, 0], np.zeros_like(t), circ[:, 1]], -1),  # horizontal great circle
                c + np.stack([np.zeros_like(t), circ[:, 0], circ[:, 1]], -1)]  # the one seen from the side
    if shape.kind == "rectangle":
        c, u, v = (np.asarray(x, np.float64) for x in (shape.center, shape.u, shape.v))
        hu, hv = shape.size[0] / 2, shape.size[1] / 2
        corners = [c + a * hu * u + b * hv * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]
        return [np.array(corners)]
    v = np.asarray(shape.vertices)
    lo, hi = v.min(0), v.max(0)  # a mesh: its bounding box's edges
    box = [(lo[0], lo[1], lo[2]), (hi[0], lo[1], lo[2]), (hi[0], lo[1], hi[2]), (lo[0], lo[1], hi[2])]
    bottom = np.array(box + box[:1])
    top = bottom.copy()
    top[:, 1] = hi[1]
    return [bottom, top] + [np.array([bottom[k], top[k]]) for k in range(4)]


def _view(draw, scene, axes: tuple[int, int], origin: tuple[int, int], title: str, flip_h: bool) -> None:
    """One orthographic view in a PANEL x PANEL square at ``origin``: world axes (a, b) to (right, up)."""
    a, b = axes
    c = scene.camera
    pts = [np.asarray(c.eye), np.asarray(c.look_at)]
    for s in scene.shapes:
        pts += list(np.concatenate(_outline(s)))
    for li in scene.lights:
        if li.kind == "point":
            pts.append(np.asarray(li.position))
    pts = np.array(pts, np.float64)
    lo, hi = pts[:, [a, b]].min(0), pts[:, [a, b]].max(0)
    span = max(float((hi - lo).max()), 1e-9) * 1.15
    mid = (lo + hi) / 2
    ox, oy = origin

    def to_px(p):
        p = np.atleast_2d(p)
        x = (p[:, a] - mid[0]) / span
        y = (p[:, b] - mid[1]) / span
        if flip_h:
            x = -x
        return np.stack([ox + PANEL / 2 + x * PANEL, oy + PANEL / 2 - y * PANEL], -1)

    draw.rectangle([ox, oy, ox + PANEL - 1, oy + PANEL - 1], outline=(90, 90, 90))
    draw.text((ox + 6, oy + 4), title, fill=(220, 220, 220))
    for s in scene.shapes:
        for line in _outline(s):
            draw.line([tuple(q) for q in to_px(line)], fill=SHAPE, width=1)
    from scenes.export import camera_basis
    bas = camera_basis(scene)
    eye = np.asarray(c.eye, np.float64)
    f, r, u = (np.asarray(bas[k]) for k in ("forward", "right", "up"))
    reach = np.linalg.norm(np.subtract(c.look_at, eye)) * 1.3
    for sx, sy in ((-1, 0), (1, 0), (0, -1), (0, 1)):  # the frustum's four edge mid-lines
        d = f + sx * bas["tan_x"] * r + sy * bas["tan_y"] * u
        draw.line([tuple(q) for q in to_px(np.array([eye, eye + d / np.linalg.norm(d) * reach]))],
                  fill=(120, 120, 200), width=1)
    (ex, ey), = to_px(eye)
    draw.ellipse([ex - 4, ey - 4, ex + 4, ey + 4], fill=CAMERA)
    draw.text((ex + 6 if ex < ox + PANEL - 60 else ex - 50, ey - 14), "camera", fill=CAMERA)
    (lx, ly), = to_px(np.asarray(c.look_at))
    draw.line([lx - 4, ly, lx + 4, ly], fill=CAMERA)
    draw.line([lx, ly - 4, lx, ly + 4], fill=CAMERA)
    for k, li in enumerate(scene.lights):
        if li.kind == "point":
            (px, py), = to_px(np.asarray(li.position))
            draw.regular_polygon((px, py, 6), 5, fill=LIGHT)
            draw.text((px + 8 if px < ox + PANEL - 60 else px - 52, py - 6), f"light {k}", fill=LIGHT)
        else:  # a directional light: an arrow along its direction, in the corner
            d = np.asarray(li.direction, np.float64)
            vx, vy = (-d[a] if flip_h else d[a]), d[b]
            n = max(np.hypot(vx, vy), 1e-9)
            x0, y0 = ox + PANEL - 40, oy + 40
            x1, y1 = x0 + 25 * vx / n, y0 - 25 * vy / n
            draw.line([x0, y0, x1, y1], fill=LIGHT, width=2)
            draw.ellipse([x1 - 3, y1 - 3, x1 + 3, y1 + 3], fill=LIGHT)
            draw.text((x0 - 30, y0 - 30), f"light {k} (sun)", fill=LIGHT)


def preview(scene, out: Path) -> dict:
    """Renders ``scene`` once in Mitsuba and writes the preview PNG; returns what it found."""
    from PIL import Image, ImageDraw

    from reference import regions as R
    from reference.gate import REGION_COLOURS
    from reference.render import render_whitted
    from scenes.images import srgb_encode
    t0 = time.perf_counter()
    r = render_whitted(scene, pattern="centers", spp=scene.render.spp if scene.render.pattern == "centers" else 4)
    masks = R.regions(r.aovs, len(scene.lights))
    img = srgb_encode(r.image).astype(np.float64)
    tint = np.zeros_like(img)
    for name in ("lit_diffuse", "background", "reflection", "refraction", "shadow", "edges"):
        if name in masks:
            tint[masks[name]] = REGION_COLOURS[name]
    shown = (0.55 * img + 0.45 * tint).clip(0, 255).astype(np.uint8)
    h, w = shown.shape[:2]
    zoom = max(1, int(2 * PANEL // max(h, w)))
    render = Image.fromarray(shown).resize((w * zoom, h * zoom), Image.NEAREST)
    width = render.width + PANEL + 30
    height = max(render.height + 70, 2 * PANEL + 30)
    canvas = Image.new("RGB", (width, height), (24, 24, 24))
    canvas.paste(render, (10, 10))
    draw = ImageDraw.Draw(canvas)
    xy, front = _project(scene, np.array([li.position for li in scene.lights if li.kind == "point"] or
                                         np.zeros((0, 3))))
    k_point = [k for k, li in enumerate(scene.lights) if li.kind == "point"]
    off_screen = []
    for (px, py), ahead, k in zip(xy, front, k_point):
        if ahead and 0 <= px < w and 0 <= py < h:
            cx, cy = 10 + px * zoom, 10 + py * zoom
            draw.regular_polygon((cx, cy, 7), 5, fill=LIGHT, outline=(0, 0, 0))
            draw.text((cx + 9, cy - 6), str(k), fill=LIGHT)
        else:
            off_screen.append(k)
    shares = {n: float(m.mean()) for n, m in masks.items() if n != "image"}
    legend_y = 10 + render.height + 8
    x = 10
    for name in ("reflection", "refraction", "shadow", "lit_diffuse", "edges", "background"):
        if name not in shares:
            continue
        label = f"{name} {100 * shares[name]:.1f}%"
        if x + 14 + 6 * len(label) > 10 + render.width:  # the next row
            x, legend_y = 10, legend_y + 16
        draw.rectangle([x, legend_y, x + 10, legend_y + 10], fill=REGION_COLOURS[name])
        draw.text((x + 14, legend_y - 1), label, fill=(220, 220, 220))
        x += 22 + 6 * len(label)
    lights_note = "lights in view: numbered stars" + (
        f"; not in view: {', '.join(map(str, off_screen))}" if off_screen else "")
    draw.text((10, legend_y + 18), f"{scene.name}: {w} x {h}, {r.spp} centres (Mitsuba, "
                                   f"{r.seconds:.2f} s). {lights_note}", fill=(200, 200, 200))
    ox = render.width + 20
    _view(draw, scene, (0, 2), (ox, 10), "from above (x right, z up)", flip_h=False)
    _view(draw, scene, (2, 1), (ox, 20 + PANEL), "from the side (z right, y up)", flip_h=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(out)
    return {"regions": shares, "off_screen_lights": off_screen, "seconds": time.perf_counter() - t0}


def main(argv=None, prog: str = "python -m reports preview") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0].replace("``", "")
                                 + " It shows the effect regions, the lights and the camera.")
    ap.add_argument("scene")
    ap.add_argument("-o", "--output", help="PNG to write (default: out/preview/NAME.png)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing file given with -o")
    args = ap.parse_args(argv)
    import scenes
    try:
        scene = scenes.load(args.scene)
    except scenes.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    out = Path(args.output) if args.output else Path("out") / "preview" / f"{scene.name}.png"
    if out.is_dir():
        print(f"{out}: is a folder, not a file", file=sys.stderr)
        return 2
    if args.output and out.exists() and not args.force:  # out/preview/ is the suite's own: replaced
        print(f"{out}: exists (--force overwrites it)", file=sys.stderr)
        return 2
    if out.suffix.lower() != ".png":
        print(f"{out}: give a .png file", file=sys.stderr)
        return 2
    try:
        got = preview(scene, out)
    except OSError as exc:
        print(f"{out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
        return 2
    shares = ", ".join(f"{k} {100 * v:.1f}%" for k, v in got["regions"].items() if v > 0)
    print(f"{out}: written in {got['seconds']:.1f} s; regions: {shares}")
    if got["off_screen_lights"]:
        print(f"lights not in view: {', '.join(map(str, got['off_screen_lights']))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
