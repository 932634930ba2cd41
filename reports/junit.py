"""The main job's results as JUnit XML, for CI systems: one test case per scene and mode."""
from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

# XML 1.0 cannot hold these at all, escaped or not (an ANSI colour code's ESC is one): they are shown as \xNN.
_BAD = {c: f"\\x{c:02x}" for c in range(0x20) if c not in (0x09, 0x0A, 0x0D)}
_BAD.update({0xFFFE: "\\ufffe", 0xFFFF: "\\uffff"})


def _xml_text(text) -> str:
    """Text for an attribute or element: ElementTree escapes markup; this removes what XML cannot carry."""
    text = str(text).translate(_BAD)
    return "".join(c if not 0xD800 <= ord(c) <= 0xDFFF else f"\\u{ord(c):04x}" for c in text)


def to_xml(results: dict) -> ET.ElementTree:
    label = results.get("tracer", {}).get("label", "tracer")
    modes = results.get("tracer", {}).get("modes", ["exact", "statistical"])
    suite = ET.Element("testsuite", name=_xml_text(f"whitted-gate.{label}"))
    tests = failures = errors = 0
    for s in results["scenes"]:
        for mode in modes:
            tests += 1
            case = ET.SubElement(suite, "testcase", classname=_xml_text(f"whitted.{label}.{s['name']}"), name=mode)
            v = s.get("verdicts", {}).get(mode)
            if v is None:  # the scene never got as far as this mode (bad scene, missing reference)
                errors += 1
                ET.SubElement(case, "error", message=_xml_text("; ".join(s.get("errors") or ["not run"])))
                continue
            if v.get("error"):
                errors += 1
                ET.SubElement(case, "error", message=_xml_text(v["error"]))
            elif not v.get("passed"):
                failures += 1
                d = v.get("diagnosis") or {}
                f = ET.SubElement(case, "failure", message=_xml_text(d.get("headline") or "; ".join(v.get("failures") or ["failed"])))
                f.text = _xml_text("\n".join(list(d.get("evidence", [])) + [""] + list(v.get("failures") or [])))
            secs = (v.get("render_stats") or {}).get("seconds")
            if secs is not None:
                case.set("time", f"{secs:.3f}")
    suite.set("tests", str(tests))
    suite.set("failures", str(failures))
    suite.set("errors", str(errors))
    return ET.ElementTree(suite)


def write(results: dict, path: Path) -> None:
    tree = to_xml(results)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".xml", dir=path.parent)
    os.close(fd)
    try:
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
