"""The stored Mitsuba 3 references: their status, their update, and a scene's Mitsuba 3 XML file.

``python -m reference update [SCENES...] [--force]`` and ``python -m reference status [SCENES...]``; ``python
-m reference xml SCENE OUT.xml`` writes the reference's Mitsuba 3 scene (meshes as PLY files beside it).

With no scenes: every canonical scene (exact and converged references) and every stress scene (exact). A
scene of your own (outside this package) keeps its references in ``references/<name>/`` beside its file.
``update`` regenerates missing or stale references only; a fresh one is kept unless ``--force``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _targets(paths):
    import scenes
    if paths:
        return [Path(p) for p in paths]
    return scenes.canonical() + scenes.stress()


def kinds_for(path: Path):
    import scenes
    return ("exact", "converged") if Path(path).resolve().parent == scenes.CANONICAL_DIR else ("exact",)


def _label(scene) -> str:
    """A reference's name as the user knows it: canonical/NAME for this package's scenes, else its folder."""
    import os

    from . import store
    key = store.scene_key(scene.path)
    if not key.startswith("other/") or os.environ.get("WHITTED_REFERENCE_STORE"):
        return key
    d = store.folder(scene)
    try:
        return str(d.relative_to(Path.cwd()))
    except ValueError:
        return str(d)


def main(argv=None, prog: str = "python -m reference") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    u = sub.add_parser("update", help="render missing or stale references", description=(
        "Renders the missing or stale references of the scenes given (default: every scene of this package). "
        "A canonical scene gets its exact reference (with its conditioning mask) and its converged one, kept in "
        "reference/images/canonical/NAME/; any other scene its exact one (--kind converged adds the one "
        "statistical mode needs), kept in references/NAME/ beside the scene's file, or under "
        "WHITTED_REFERENCE_STORE when that is set. A fresh reference is kept unless --force."))
    u.add_argument("scenes", nargs="*")
    u.add_argument("--force", action="store_true", help="also re-render fresh references")
    u.add_argument("--kind", choices=("exact", "converged"), action="append",
                   help="only this kind (repeatable; default: both for canonical scenes, exact for stress)")
    s = sub.add_parser("status", help="list each reference as fresh, stale or missing (exit 1 if any is not fresh)")
    s.add_argument("scenes", nargs="*")
    x = sub.add_parser("xml", help="write the reference's Mitsuba 3 XML scene (meshes as PLY beside it)")
    x.add_argument("scene")
    x.add_argument("out", help="the .xml file to write")
    x.add_argument("--spp", type=int, help="the XML's sample count (default: the scene's)")
    x.add_argument("--force", action="store_true", help="overwrite existing files (the XML and its PLY files)")
    args = ap.parse_args(argv)
    if args.cmd == "xml":
        return write_xml(args.scene, args.out, spp=args.spp, force=args.force)

    import scenes
    from tqdm import tqdm

    from . import store
    from .variant import choose

    loaded = []
    bad = 0
    for p in _targets(args.scenes):
        try:
            loaded.append((p, scenes.load(p)))
        except scenes.SceneError as exc:
            print(exc, file=sys.stderr)
            bad += 1
    if bad:
        return 2
    if args.cmd == "status":
        stale = 0
        for p, sc in loaded:
            st = store.status(sc, kinds_for(p))
            stale += st.state != "fresh"
            print(f"{_label(sc):32s} {st.state}{': ' + st.why if st.why else ''}")
        return 1 if stale else 0

    c = choose()
    print(f"Mitsuba variant {c.variant} ({c.reason})")
    todo = []
    for p, sc in loaded:
        kinds = tuple(args.kind) if args.kind else kinds_for(p)
        st = store.status(sc, kinds)
        if st.state == "fresh" and not args.force:
            print(f"{_label(sc):32s} fresh, kept (--force re-renders it)")
            continue
        if st.state != "fresh":
            print(f"{_label(sc):32s} {st.state}: {st.why}")
        todo.append((sc, kinds))
    try:
        for sc, kinds in tqdm(todo, desc="references", unit="scene", disable=None):
            meta = store.update(sc, kinds)
            took = meta["update_seconds"]
            tqdm.write(f"{_label(sc):32s} written in {took:.1f} s")
    except KeyboardInterrupt:
        print("interrupted: references not yet rewritten keep their old files", file=sys.stderr)
        return 130
    except OSError as exc:  # a read-only folder beside an author's scene, a full disk
        print(f"{exc.filename or store.folder(sc)}: cannot write the references ({exc.strerror or exc}); "
              "WHITTED_REFERENCE_STORE=DIR puts them elsewhere", file=sys.stderr)
        return 2
    return 0


def write_xml(scene_file: str, out: str, *, spp: int | None = None, force: bool = False) -> int:
    """The XML and its PLY files, each refused in one line when it exists (unless ``force``) or is a folder."""
    import scenes
    from scenes.export import refuse_outputs

    from .mitsuba_xml import mesh_files, write_mitsuba_xml
    try:
        scene = scenes.load(scene_file)
        if spp is not None:
            scene = scenes.with_overrides(scene, spp=spp)
    except scenes.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    why = refuse_outputs([out, *mesh_files(scene, Path(out))], force)
    if why:
        print(why, file=sys.stderr)
        return 2
    try:
        for p in write_mitsuba_xml(scene, Path(out)):
            print(f"{p}: written")
    except OSError as exc:
        print(f"{out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
        return 2
    except ValueError as exc:  # a file name XML cannot carry
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
