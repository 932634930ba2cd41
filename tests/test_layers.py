"""The house's layering: each room (package) imports only the rooms below it, and the files of one room
import each other without a circle. Every import counts, those inside functions too."""
from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# room -> the rooms it may import: the scene format at the bottom, the tracer and the reference side on it
# (neither needs the other), the reports (the gate's front end, the plugin, the command) on top.
ROOMS = {"scenes": set(), "tracer": {"scenes"}, "reference": {"scenes"},
         "reports": {"scenes", "tracer", "reference"}}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports(path: Path, known: set[str]) -> set[str]:
    """The modules of the four rooms (``known``) that one file imports."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out = set()
    for level, module, names in import_statements(path.read_text()):
        if level:
            base = package.split(".")
            base = base[:len(base) - (level - 1)]
            mod = ".".join(base + ([module] if module else []))
        elif names is None:  # import a, b
            out.add(module)
            continue
        else:
            mod = module
        out.add(mod)
        out |= {f"{mod}.{a}" for a in names}  # `from . import quick` names a module
    return {m for m in out if m in known and m != me}


@functools.lru_cache(maxsize=None)
def import_statements(text: str) -> tuple:
    """(level, module, names or None for a plain import) of every import in a file's text, parsed once per
    text (parsing is most of the check's time, and the copies in the last test are the same texts)."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out += [(0, a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module, tuple(a.name for a in node.names)))
    return tuple(out)


def graph() -> dict[str, set[str]]:
    files = [p for room in ROOMS for p in (ROOT / room).rglob("*.py")]
    known = {module_name(p) for p in files}
    return {module_name(p): imports(p, known) for p in files}


def test_each_room_imports_only_the_rooms_below_it():
    wrong = [f"{m} imports {d}" for m, deps in graph().items() for d in sorted(deps)
             if d.split(".")[0] != m.split(".")[0] and d.split(".")[0] not in ROOMS[m.split(".")[0]]]
    assert not wrong, "\n".join(wrong)


def test_no_circle_among_the_files_of_a_room():
    g = graph()
    # a package's __init__ is its room's front door, not one of its files: edges to it are not a circle
    inner = {m: {d for d in deps if d.split(".")[0] == m.split(".")[0] and "." in d}
             for m, deps in g.items() if "." in m}
    circles, state = [], {}

    def visit(m, stack):
        state[m] = "open"
        for d in sorted(inner.get(m, ())):
            if state.get(d) == "open":
                circles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, stack + [d])
        state[m] = "done"

    for m in sorted(inner):
        if m not in state:
            visit(m, [m])
    assert not circles, "\n".join(circles)


def test_the_check_sees_a_circle_and_an_upward_import(tmp_path, monkeypatch):
    """The two checks fail on a house that breaks them (a copy with one file changed each way)."""
    import shutil
    for room in ROOMS:
        shutil.copytree(ROOT / room, tmp_path / room, ignore=shutil.ignore_patterns("*.so", "images", "__pycache__"))
    (tmp_path / "scenes" / "zz_up.py").write_text("from reference import gate\n")
    (tmp_path / "reference" / "zz_a.py").write_text("from . import zz_b\n")
    (tmp_path / "reference" / "zz_b.py").write_text("from .zz_a import x\n")
    import sys
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    import pytest
    with pytest.raises(AssertionError, match="scenes.zz_up imports reference.gate"):
        test_each_room_imports_only_the_rooms_below_it()
    with pytest.raises(AssertionError, match="reference.zz_a -> reference.zz_b -> reference.zz_a"):
        test_no_circle_among_the_files_of_a_room()
