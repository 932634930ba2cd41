"""``python -m tracer render SCENE.toml -o OUT.exr [--spp N] [--threads N] [--png OUT.png]``"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C before or after the render itself: nothing was written
        print("interrupted: nothing written", file=sys.stderr)
        return 130


def _main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tracer", description="The Whitted tracer's command line.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render a scene to a linear EXR")
    r.add_argument("scene")
    r.add_argument("-o", "--output", required=True, help="linear RGB EXR to write")
    r.add_argument("--png", help="also write an sRGB PNG for people")
    r.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    r.add_argument("--pattern", choices=("centers", "jittered"), help="sample pattern (default: the scene's)")
    r.add_argument("--threads", type=int, help="render threads (default: all cores)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    args = ap.parse_args(argv)

    import scenes
    from scenes.images import srgb_encode, write_exr, write_png

    try:
        scene = scenes.load(args.scene)
        if args.spp is not None or args.pattern is not None:
            scene = scene.with_overrides(spp=args.spp, pattern=args.pattern)
    except scenes.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    for out in filter(None, (args.output, args.png)):
        if Path(out).exists() and not args.force:
            print(f"{out}: exists; pass --force to overwrite it", file=sys.stderr)
            return 2
    if args.threads is not None and not 1 <= args.threads <= 1024:
        print(f"--threads: must be from 1 to 1024 (got {args.threads})", file=sys.stderr)
        return 2
    if args.seed < 0:
        print(f"--seed: must not be negative (got {args.seed})", file=sys.stderr)
        return 2

    from tqdm import tqdm

    from . import render

    bar = tqdm(total=scene.camera.width * scene.camera.height, unit="px", unit_scale=True, leave=False,
               desc=scene.name, disable=None, mininterval=0.25)

    def progress(done, total):
        bar.update(done - bar.n)

    print(f"{scene.name}: rendering {scene.camera.width}x{scene.camera.height} at {scene.render.spp} spp "
          f"({scene.render.pattern})", file=sys.stderr, flush=True)
    try:
        result = render(scene, threads=args.threads, seed=args.seed, progress=progress)
    except KeyboardInterrupt:
        bar.close()
        print("interrupted: nothing written", file=sys.stderr)
        return 130
    bar.close()
    try:
        write_exr(args.output, result.image)
        if args.png:
            write_png(args.png, srgb_encode(result.image))
    except OSError as exc:
        print(f"{exc.filename or args.output}: cannot write ({exc.strerror or exc})", file=sys.stderr)
        return 2
    s = result.stats
    print(f"{scene.name}: {scene.camera.width}x{scene.camera.height} at {result.spp} spp in {s['seconds']:.3f} s, "
          f"{s['rays_per_second'] / 1e6:.1f} Mrays/s on {s['threads']} threads -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
