"""``python -m tracer render SCENE.toml -o OUT.exr [--spp N] [--threads N] [--png OUT.png]``"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None, prog: str = "python -m tracer") -> int:
    try:
        return _main(argv, prog)
    except KeyboardInterrupt:  # Ctrl-C before or after the render itself: nothing was written
        print("interrupted: nothing written", file=sys.stderr)
        return 130


def _main(argv=None, prog: str = "python -m tracer") -> int:
    ap = argparse.ArgumentParser(prog=prog, description="The Whitted tracer's command line.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render a scene to a linear EXR")
    r.add_argument("scene")
    r.add_argument("-o", "--output", required=True,
                   help="linear RGB EXR to write, with the image's components as layers direct.R ... refraction.B")
    r.add_argument("--no-components", action="store_true", help="write R, G and B only")
    r.add_argument("--png", help="also write an sRGB PNG for people")
    r.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    r.add_argument("--pattern", choices=("centers", "jittered"), help="sample pattern (default: the scene's)")
    r.add_argument("--threads", type=int, help="render threads (default: all cores)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    # planted bugs (tracer.FAULTS), for the suite's own tests of its diagnosis; never for real use
    r.add_argument("--fault", action="append", default=[], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    import os

    import scenes
    from scenes.images import ImageError, srgb_encode, write_exr, write_png

    try:
        scene = scenes.load(args.scene)
        if args.spp is not None or args.pattern is not None:
            scene = scenes.with_overrides(scene, spp=args.spp, pattern=args.pattern)
    except scenes.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    outs = [o for o in (args.output, args.png) if o is not None]
    if any(o == "" for o in outs):
        print(f"{'-o' if args.output == '' else '--png'}: an empty file name", file=sys.stderr)
        return 2
    if args.png is not None and Path(args.png).resolve() == Path(args.output).resolve():
        print(f"--png {args.png}: the same file as -o; give the PNG its own name", file=sys.stderr)
        return 2
    for out in outs:
        p = Path(out)
        if p.exists() and not args.force:
            print(f"{out}: exists; pass --force to overwrite it", file=sys.stderr)
            return 2
        if p.exists() and not p.is_file():
            print(f"{out}: is not a regular file", file=sys.stderr)
            return 2
        parent = p.resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            print(f"{out}: cannot write there (folder {parent} {'is not writable' if parent.is_dir() else 'does not exist'})",
                  file=sys.stderr)
            return 2
    if args.threads is not None and not 1 <= args.threads <= 1024:
        print(f"--threads: must be from 1 to 1024 (got {args.threads})", file=sys.stderr)
        return 2
    if not 0 <= args.seed < 2 ** 63:
        print(f"--seed: must be from 0 to 2^63 - 1 (got {args.seed})", file=sys.stderr)
        return 2

    from tqdm import tqdm

    from . import FAULTS, RenderError, render
    unknown = [f for f in args.fault if f not in FAULTS]
    if unknown:
        print(f"--fault {unknown[0]}: not one of {', '.join(FAULTS)}", file=sys.stderr)
        return 2
    faults = 0
    for f in args.fault:
        faults |= FAULTS[f]

    bar = tqdm(total=scene.camera.width * scene.camera.height, unit="px", unit_scale=True, leave=False,
               desc=scene.name, disable=None, mininterval=0.25)

    def progress(done, total):
        bar.update(done - bar.n)

    print(f"{scene.name}: rendering {scene.camera.width}x{scene.camera.height} at {scene.render.spp} spp "
          f"({scene.render.pattern})", file=sys.stderr, flush=True)
    result = None
    try:
        # What is written and nothing more: the image, and its components unless --no-components.
        outputs = ("image",) if args.no_components else ("image", "components")
        result = render(scene, threads=args.threads, seed=args.seed, progress=progress, faults=faults, outputs=outputs)
    except KeyboardInterrupt:
        pass
    except RenderError as exc:
        bar.close()
        print(f"{args.scene}: {exc}; nothing written", file=sys.stderr)
        return 2
    if result is None:  # interrupted: out of the except block, the traceback and its frames are gone
        bar.close()
        import gc
        gc.collect()  # the core objects those frames held, before nanobind's leak check at exit
        print("interrupted: nothing written", file=sys.stderr)
        return 130
    bar.close()
    # Both files are made under temporary names first and renamed only when both exist, so a failure
    # leaves neither (and never half of a pair).
    import tempfile
    done: list[tuple[str, str]] = []
    try:
        from scenes.images import component_channels
        layers = {} if args.no_components else component_channels(result.components)
        for out, write in ((args.output, lambda t: write_exr(t, result.image, extra=layers)),
                           (args.png, lambda t: write_png(t, srgb_encode(result.image)))):
            if out is None:
                continue
            target = out
            fd, tmp = tempfile.mkstemp(suffix=Path(out).suffix, dir=Path(out).resolve().parent)
            os.close(fd)
            done.append((tmp, out))
            write(tmp)
            os.chmod(tmp, 0o644)
        for tmp, out in done:
            target = out
            os.replace(tmp, out)
    except (OSError, ImageError) as exc:
        for tmp, _ in done:
            if os.path.exists(tmp):
                os.unlink(tmp)
        print(f"{target}: cannot write ({getattr(exc, 'strerror', None) or exc})", file=sys.stderr)
        return 2
    s = result.stats
    print(f"{scene.name}: {scene.camera.width}x{scene.camera.height} at {result.spp} spp in {s['seconds']:.3f} s, "
          f"{s['rays_per_second'] / 1e6:.1f} Mrays/s on {s['threads']} threads -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
