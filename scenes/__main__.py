"""``python -m scenes check FILE...``: one line per problem; exit 1 when any is an error.

``python -m scenes schema`` prints the JSON Schema generated from the format's declarations.
``python -m scenes export SCENE --json OUT`` writes the scene for other programs: JSON with every default
filled in and meshes inline (``scenes/export.schema.json``). The reference's Mitsuba 3 XML is written by
``python -m reference xml`` (or ``whitted export --mitsuba-xml``).
"""
import argparse
import json
import sys

from . import check
from .schema import schema


CHECK_HELP = """Checks scene files against the format (scenes/SPEC.md) without rendering anything. One line per
problem, FILE:LINE: error|warning: KEY: MESSAGE, every problem of a file at once. It checks:

  the file       TOML syntax, the format version, no key it does not know (with a "did you mean")
  each value     its type, its range (sizes, spp, depth, colours non-negative and finite), required keys
  the camera     look_at differs from eye, up is not along the view, the image size within the limits
  the sampling   spp a perfect square for the centres pattern
  materials      each one a shape uses exists (with a "did you mean"), each defined one is used (warning)
  shapes         radii and sizes > 0, a rectangle's u_axis not along its normal
  meshes         the file inside the scene's folder, readable PLY or OBJ, face indices in range (with the
                 face and its line), not every triangle degenerate, the triangle limit; a closed glass mesh
                 wound inside out (warning)
  lights         a light or an ambient term (warning: it renders black)
  the work       the scene's worst-case ray count within the limit (1e11 rays)

Exit 0 when no problem is an error (warnings are printed), 1 when one is."""


def main(argv=None, prog: str = "python -m scenes") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check", help="validate scene files", formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=CHECK_HELP)
    c.add_argument("files", nargs="+", metavar="FILE", help="scene files (TOML)")
    sc = sub.add_parser("schema", help="print the JSON Schema of the format")
    sc.add_argument("--export", action="store_true", help="the schema of the JSON export instead")
    e = sub.add_parser("export", help="write a scene as JSON, for a tracer in any language")
    e.add_argument("scene")
    e.add_argument("--json", dest="json_out", required=True, help="JSON file to write")
    e.add_argument("--spp", type=int, help="the export's sample count (default: the scene's)")
    e.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = ap.parse_args(argv)
    if args.cmd == "schema":
        from .export import export_schema
        print(json.dumps(export_schema() if args.export else schema(), indent=2))
        return 0
    if args.cmd == "export":
        return _export(ap, args)
    errors = 0
    for f in args.files:
        problems = check(f)
        for p in problems:
            print(p)
        errors += sum(p.severity == "error" for p in problems)
        if not problems:
            print(f"{f}: ok")
    return 1 if errors else 0


def _export(ap, args) -> int:
    from . import SceneError, load, with_overrides
    from .export import refuse_outputs
    try:
        scene = load(args.scene)
        if args.spp is not None:
            scene = with_overrides(scene, spp=args.spp)
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    why = refuse_outputs([args.json_out], args.force)
    if why:
        print(why, file=sys.stderr)
        return 2
    return write_export(scene, args.json_out)


def write_export(scene, out) -> int:
    """Writes the JSON export of ``scene`` to ``out`` (checked by the caller): 0, or 2 with one line."""
    from pathlib import Path

    from .export import write_json
    try:
        write_json(scene, Path(out))
    except OSError as exc:
        print(f"{out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
        return 2
    print(f"{out}: written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
