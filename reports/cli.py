"""``whitted``: the suite's command, one subcommand per thing a user does. Each is also a ``python -m`` form;
exit codes are the same everywhere: 0 done (every check passed), 1 a check failed, 2 a usage or set-up
error, 130 interrupted."""
from __future__ import annotations

import sys

PROG = "whitted"

# name -> (what it does, the python -m form)
COMMANDS = {
    "gate": ("gate a tracer (yours with --tracer-cmd, or the built-in one) over the canonical scenes; "
             "write the HTML report", "python -m reports"),
    "explain": ("one camera sample's ray tree, the tracer's and the reference's side by side",
                "python -m reports explain"),
    "render": ("render a scene with the built-in tracer to a linear EXR", "python -m tracer render"),
    "preview": ("a quick PNG of a scene's effect regions, lights and camera, for framing it",
                "python -m reports preview"),
    "check": ("validate scene files against the format (scenes/SPEC.md)", "python -m scenes check"),
    "export": ("write a scene as JSON for your tracer (--json) and/or as a Mitsuba 3 XML scene (--mitsuba-xml)",
               "python -m scenes export / python -m reference xml"),
    "references": ("status, update: the stored Mitsuba references; xml: a scene's Mitsuba 3 file",
                   "python -m reference"),
    "schema": ("print the JSON Schema of the scene format (--export: of the JSON export)", "python -m scenes schema"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"usage: {PROG} COMMAND [ARGS...]   ({PROG} COMMAND --help for each)", "",
             "A Whitted ray tracer's test suite: scenes, Mitsuba 3 references, and the gate between them.", "",
             "commands:"]
    lines += [f"  {name:<{width}}  {what}" for name, (what, _) in COMMANDS.items()]
    lines += ["", "exit codes: 0 done (every check passed), 1 a check failed, 2 a usage or set-up error, "
                  "130 interrupted", "",
              f"first steps:  {PROG} gate --tracer-cmd \"prog {{scene_json}} {{out}} --spp {{spp}}\" --pattern centers",
              f"              {PROG} explain scenes/canonical/glass_sphere.toml 128 96"]
    return "\n".join(lines)


def other_checkout(cwd=None):
    """The checkout of this project that the current folder is in, when it is not the one being run (a
    second clone used with the first one's .venv: its editable install imports the first clone's files,
    whatever PYTHONPATH says), else None."""
    from pathlib import Path
    import scenes
    here = Path(cwd or Path.cwd()).resolve()
    running = scenes.ROOT.parent.resolve()
    for d in (here, *here.parents):
        pp = d / "pyproject.toml"
        if pp.is_file():
            try:
                named = 'name = "whitted-suite"' in pp.read_text(errors="replace")
            except OSError:
                return None
            return d if named and d != running else None
    return None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    other = other_checkout()
    if other is not None:
        import scenes
        print(f"{PROG}: note: {other} is another checkout of this suite; this command runs the one installed from "
              f"{scenes.ROOT.parent} (run `make build` in {other} for its own .venv)", file=sys.stderr)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] == "--version":
        from importlib.metadata import PackageNotFoundError, version
        try:
            print(f"{PROG} {version('whitted-suite')}")
        except PackageNotFoundError:
            print(f"{PROG} (not installed)")
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        import difflib
        near = difflib.get_close_matches(cmd, COMMANDS, n=1)
        print(f"{PROG}: no command {cmd!r}" + (f"; did you mean {near[0]!r}?" if near else "")
              + f" (commands: {', '.join(COMMANDS)})", file=sys.stderr)
        return 2
    try:
        return _run(cmd, rest)
    except SystemExit as exc:  # argparse's own --help (0) and usage errors (2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except KeyboardInterrupt:
        print(f"{PROG} {cmd}: interrupted", file=sys.stderr)
        return 130


def _run(cmd: str, rest: list[str]) -> int:
    prog = f"{PROG} {cmd}"
    if cmd == "gate":
        from reports.__main__ import main as gate_main
        return gate_main(rest, prog=prog)
    if cmd == "explain":
        from reports.explain import main as explain_main
        return explain_main(rest, prog=prog)
    if cmd == "preview":
        from reports.preview import main as preview_main
        return preview_main(rest, prog=prog)
    if cmd == "render":
        from tracer.__main__ import main as tracer_main
        return tracer_main(["render", *rest], prog=PROG)
    if cmd in ("check", "schema"):
        from scenes.__main__ import main as scenes_main
        return scenes_main([cmd, *rest], prog=PROG)
    if cmd == "references":
        from reference.__main__ import main as reference_main
        return reference_main(rest, prog=prog)
    return export(rest, prog)


def export(argv: list[str], prog: str) -> int:
    """JSON (the scene side) and the Mitsuba XML (the reference side) in one command: every output is
    checked before any is written."""
    import argparse
    from pathlib import Path
    ap = argparse.ArgumentParser(prog=prog, description=COMMANDS["export"][0])
    ap.add_argument("scene")
    ap.add_argument("--json", dest="json_out", help="JSON file to write (scenes/export.schema.json)")
    ap.add_argument("--mitsuba-xml", dest="xml_out", help="Mitsuba 3 XML scene file to write (meshes as PLY beside it)")
    ap.add_argument("--spp", type=int, help="the sample count written (default: the scene's)")
    ap.add_argument("--force", action="store_true", help="overwrite existing files")
    args = ap.parse_args(argv)
    if not args.json_out and not args.xml_out:
        ap.error("give --json OUT and/or --mitsuba-xml OUT")
    import scenes
    from scenes.export import refuse_outputs
    try:
        scene = scenes.load(args.scene)
        if args.spp is not None:
            scene = scenes.with_overrides(scene, spp=args.spp)
    except scenes.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    outs = [Path(o) for o in (args.json_out, args.xml_out) if o]
    if args.xml_out:
        from reference.mitsuba_xml import mesh_files
        outs += mesh_files(scene, Path(args.xml_out))
    if args.json_out and args.xml_out and Path(args.json_out).absolute() == Path(args.xml_out).absolute():
        print(f"{args.json_out}: given to both --json and --mitsuba-xml; give two files", file=sys.stderr)
        return 2
    why = refuse_outputs(outs, args.force)
    if why:
        print(why, file=sys.stderr)
        return 2
    if args.json_out:
        from scenes.__main__ import write_export
        if write_export(scene, args.json_out):
            return 2
    if args.xml_out:  # its outputs checked above, with the JSON's
        from reference.__main__ import write_xml
        return write_xml(args.scene, args.xml_out, spp=args.spp, force=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
