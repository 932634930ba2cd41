"""``python -m scenes check FILE...``: one line per problem; exit 1 when any is an error.

``python -m scenes schema`` prints the JSON Schema generated from the format's declarations.
``python -m scenes export SCENE --json OUT [--mitsuba-xml OUT]`` writes the scene for other programs: JSON
with every default filled in and meshes inline (``scenes/export.schema.json``), and the reference's own
Mitsuba 3 translation as an XML scene file (meshes as PLY files beside it).
"""
import argparse
import json
import sys

from . import check
from .schema import schema


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenes", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check", help="validate scene files")
    c.add_argument("files", nargs="+")
    sc = sub.add_parser("schema", help="print the JSON Schema of the format")
    sc.add_argument("--export", action="store_true", help="the schema of the JSON export instead")
    e = sub.add_parser("export", help="write a scene as JSON (any language) and/or as a Mitsuba XML scene")
    e.add_argument("scene")
    e.add_argument("--json", dest="json_out", help="JSON file to write")
    e.add_argument("--mitsuba-xml", dest="xml_out", help="Mitsuba 3 XML scene file to write")
    e.add_argument("--spp", type=int, help="the XML's sample count (default: the scene's)")
    e.add_argument("--force", action="store_true", help="overwrite existing files")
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
    from pathlib import Path

    from . import SceneError, load
    from .export import write_json, write_mitsuba_xml
    if not args.json_out and not args.xml_out:
        ap.error("export: give --json OUT and/or --mitsuba-xml OUT")
    if args.json_out and args.xml_out and Path(args.json_out).absolute() == Path(args.xml_out).absolute():
        print(f"{args.json_out}: given to both --json and --mitsuba-xml; give two files", file=sys.stderr)
        return 2
    try:
        scene = load(args.scene)
        if args.spp is not None:
            scene = scene.with_overrides(spp=args.spp)
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    from .export import mesh_files
    outs = [Path(o) for o in filter(None, (args.json_out, args.xml_out))]
    outs += mesh_files(scene, Path(args.xml_out)) if args.xml_out else []
    for out in outs:
        if out.is_dir():
            print(f"{out}: is a folder; give a file name", file=sys.stderr)
            return 2
        if out.exists() and not args.force:
            print(f"{out}: exists; pass --force to overwrite it", file=sys.stderr)
            return 2
    target = args.json_out
    try:
        if args.json_out:
            write_json(scene, Path(args.json_out))
            print(f"{args.json_out}: written")
        target = args.xml_out
        if args.xml_out:
            for p in write_mitsuba_xml(scene, Path(args.xml_out)):
                print(f"{p}: written")
    except OSError as exc:  # the user's path, not a temporary file's
        print(f"{target}: cannot write ({exc.strerror or exc})", file=sys.stderr)
        return 2
    except ValueError as exc:  # a file name XML cannot carry
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
