"""``python -m scenes check FILE...``: one line per problem; exit 1 when any is an error.

``python -m scenes schema`` prints the JSON Schema generated from the format's declarations.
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
    sub.add_parser("schema", help="print the JSON Schema of the format")
    args = ap.parse_args(argv)
    if args.cmd == "schema":
        print(json.dumps(schema(), indent=2))
        return 0
    errors = 0
    for f in args.files:
        problems = check(f)
        for p in problems:
            print(p)
        errors += sum(p.severity == "error" for p in problems)
        if not problems:
            print(f"{f}: ok")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
