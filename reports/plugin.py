"""The pytest plugin of whitted-suite (entry point ``pytest11``: ``whitted``), loaded by any pytest in an
environment where the package is installed.

Gate a program over every canonical scene, from any folder::

    pytest --whitted-tracer-cmd "prog {scene_json} {out} --spp {spp}" --whitted-pattern centers

adds one test per scene (``whitted-gate::<scene>[<mode>]``; ``-k glass_prism`` picks one), whose failure
message is the diagnosis first, then the failing checks. This repository's own tests are not collected
then. Gate a Python renderer inside your own test with the ``whitted`` fixture::

    def test_mirror(whitted):
        scene = whitted.scene("mirror_sphere")          # a canonical scene, or a scene file's path
        image = my_render(scene.data, scene.spp)         # scene.data: the JSON export, as a dict
        whitted.check(scene, image)                      # fails with the diagnosis; returns the verdict
"""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUITE_TESTS = ROOT / "tests"  # this repository's own tests (absent from the wheel)


def canonical() -> list[str]:
    """The canonical scenes' names, for ``pytest.mark.parametrize``."""
    import scenes
    return [p.stem for p in scenes.canonical()]


def pytest_addoption(parser):
    g = parser.getgroup("whitted", "whitted-suite: gate a ray tracer against Mitsuba 3 references")
    g.addoption("--whitted-tracer-cmd", default=None, metavar="CMD",
                help='gate this program over the canonical scenes, e.g. "prog {scene_json} {out} --spp {spp}" '
                     "(run through /bin/sh, placeholders already quoted; whitted gate --help lists them)")
    g.addoption("--whitted-pattern", default=None, choices=("centers", "jittered"),
                help="its sample pattern: centers is gated exactly, jittered statistically (default: centers, "
                     "said in the header)")
    g.addoption("--whitted-spp", type=int, default=None, metavar="N",
                help="samples per pixel asked of it (default: the scene's for centers, gate.toml's for jittered)")
    g.addoption("--whitted-seeds", default=None, metavar="SEEDS",
                help="jittered only: gate each of these seeds ({seed}), as 0,1,2 or 0-7; a scene passes when "
                     "every seed does (default: 0)")
    g.addoption("--whitted-timeout", type=float, default=600.0, metavar="S",
                help="seconds per scene before it and all it started are killed (default 600)")
    g.addoption("--whitted-label", default="external", metavar="NAME",
                help="its name in messages and artifact folders (letters, digits, - and _)")
    g.addoption("--whitted-scene", action="append", default=None, metavar="FILE",
                help="gate this scene file instead (repeatable; default: every canonical scene)")
    g.addoption("--whitted-out", default=str(Path("out") / "gate"), metavar="DIR",
                help="artifacts of failing scenes (default: out/gate)")
    g.addoption("--whitted-update-references", action="store_true",
                help="make missing or stale stored references before gating")


def pytest_configure(config):
    """A bad declaration is one usage error before anything runs (pytest exits 4), not an error per test."""
    config.addinivalue_line("markers", "whitted_gate: one scene gated by whitted-suite's plugin")
    config._whitted_tracer = None
    cmd = config.getoption("--whitted-tracer-cmd", None)
    if not cmd:
        return
    from reference.external import LABEL, Tracer, UsageError, parse_seeds
    o = config.getoption
    if not LABEL.fullmatch(o("--whitted-label")):  # it names folders: never a path
        raise pytest.UsageError(f"--whitted-label: letters, digits, '-' and '_' only, at most 64 "
                                f"(got {o('--whitted-label')!r})")
    try:
        seeds = parse_seeds(o("--whitted-seeds"), "--whitted-seeds") if o("--whitted-seeds") else (0,)
        config._whitted_tracer = Tracer(cmd, pattern=o("--whitted-pattern"), label=o("--whitted-label"),
                                        spp=o("--whitted-spp"), timeout=o("--whitted-timeout"), seeds=seeds)
    except UsageError as exc:  # the messages name the main job's flags: here they are --whitted-*
        msg = str(exc)
        for flag in ("--tracer-timeout", "--pattern", "--spp", "--label", "--seeds"):
            msg = msg.replace(f"{flag}:", f"--whitted-{flag.removeprefix('--tracer-').removeprefix('--')}:")
        raise pytest.UsageError(msg.replace("--whitted-tracer-timeout", "--whitted-timeout")) from None
    for f in o("--whitted-scene") or []:
        if not Path(f).is_file():
            raise pytest.UsageError(f"--whitted-scene {f}: file does not exist")


def pytest_ignore_collect(collection_path, config):
    """With a tracer to gate, this repository's own tests stay out of the run."""
    if getattr(config, "_whitted_tracer", None) is not None:
        p = Path(collection_path).resolve()
        if p == SUITE_TESTS or SUITE_TESTS in p.parents:
            return True
    return None


class GateFailure(Exception):
    pass


class GateItem(pytest.Item):
    """One scene gated in the tracer's mode: the documented external route, as ``whitted gate`` runs it."""

    def __init__(self, *, scene_path: Path, **kw):
        super().__init__(**kw)
        self.scene_path = scene_path
        self.add_marker("whitted_gate")

    def runtest(self):
        import scenes
        from reference import gate
        from reference.external import TracerError
        from reports.build import external_candidate, several_seeds
        t = self.config._whitted_tracer
        folder = Path(self.config.getoption("--whitted-out")) / self.scene_path.stem / t.label / t.mode
        scene = scenes.load(self.scene_path)
        seeds = None
        try:
            if len(t.seeds) > 1:  # every seed gated; the candidate is the first failing one
                cand, _, ref, seeds = several_seeds(t, scene, t.mode, folder)
            else:
                cand, _, ref = external_candidate(t, scene, t.mode, folder, seed=t.seeds[0])
        except TracerError as exc:
            raise GateFailure(f"{scene.name} ({t.mode}): {t.label}: {exc}") from None
        v = gate.evaluate(scene, cand, ref, mode=t.mode, artifacts_dir=folder, artifacts_when="failing",
                          perceptual=False)
        if not v.passed:  # the message names the files
            raise GateFailure(v.message() if seeds is None else f"{seeds['verdict']}:\n{v.message()}")

    def repr_failure(self, excinfo):
        if isinstance(excinfo.value, GateFailure):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.scene_path, None, f"whitted gate: {self.scene_path.stem}"


class GateCollector(pytest.Collector):
    def collect(self):
        import scenes
        t = self.config._whitted_tracer
        paths = [Path(p) for p in (self.config.getoption("--whitted-scene") or [])] or scenes.canonical()
        if self.config.getoption("--whitted-update-references"):
            from reference.__main__ import main as reference_main
            if reference_main(["update", *map(str, paths)]) != 0:
                raise pytest.UsageError("--whitted-update-references: the references could not be made")
        for p in paths:
            yield GateItem.from_parent(self, name=f"{p.stem}[{t.mode}]", scene_path=p)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(session, config, items):
    """The gate's items join the run before -k and -m select from it."""
    if getattr(config, "_whitted_tracer", None) is None:
        return
    col = GateCollector.from_parent(session, name="whitted-gate", nodeid="whitted-gate")
    items.extend(session.genitems(col))


def pytest_report_header(config):
    t = getattr(config, "_whitted_tracer", None)
    if t is None:
        return None
    lines = [f"whitted: gating {t.label} ({t.command}), pattern {t.effective_pattern}, {t.mode} mode"]
    if t.note():
        lines.append(f"whitted: {t.note()}")
    return lines


# ---- the fixture for Python renderers --------------------------------------------------------------------

class GateScene:
    """A scene to render: ``scene`` (scenes.Scene), ``data`` (the JSON export, SPEC.md), size and spp."""

    def __init__(self, scene):
        from scenes.export import to_dict
        self.scene = scene
        self.name = scene.name
        self.data = to_dict(scene)
        self.width, self.height = scene.camera.width, scene.camera.height
        self.spp, self.pattern = scene.render.spp, scene.render.pattern

    def __repr__(self):
        return f"GateScene({self.name!r}, {self.width} x {self.height}, spp {self.spp})"


class Whitted:
    """What the ``whitted`` fixture gives: canonical scenes, and the gate for an image you rendered."""

    def __init__(self, out: Path):
        self.out = out

    def scene(self, name_or_path) -> GateScene:
        import scenes
        p = Path(name_or_path)
        if not p.suffix:
            known = {q.stem: q for q in scenes.canonical()}
            if str(name_or_path) not in known:
                pytest.fail(f"whitted.scene: no canonical scene {name_or_path!r} (there are {', '.join(known)})",
                            pytrace=False)
            p = known[str(name_or_path)]
        try:
            return GateScene(scenes.load(p))
        except scenes.SceneError as exc:
            pytest.fail(str(exc), pytrace=False)

    def verdict(self, scene: GateScene, image, *, spp: int | None = None, pattern: str = "centers",
                components: dict | None = None, variance=None, label: str = "yours"):
        """The gate's verdict (reference.gate.Verdict) on ``image`` (H x W x 3 linear radiance), without
        failing the test: centers are gated exactly against a reference at the same k x k points, jittered
        statistically (``variance``: the per-pixel variance of the image's mean, when you have it). Its
        regions' metrics leave out SSIM and FLIP, which no check reads (the report shows them); a failing
        verdict writes its images, the FLIP map included, under --whitted-out."""
        import numpy as np

        from reference import cache, gate, store
        from reference.metrics import MetricInputError
        if pattern not in ("centers", "jittered"):
            pytest.fail(f"whitted.check: pattern must be 'centers' or 'jittered' (got {pattern!r})", pytrace=False)
        s = scene.scene
        spp = spp or (s.render.spp if pattern == "centers" else int(gate.thresholds(s.name, "statistical")["spp"]))
        mode = "exact" if pattern == "centers" else "statistical"
        try:
            ref = cache.exact_reference(s, spp) if mode == "exact" else store.load(s)
            cand = gate.Candidate(np.asarray(image, dtype=np.float32), spp, pattern,
                                  None if variance is None else np.asarray(variance, dtype=np.float32),
                                  label=label, components=components)
            v = gate.evaluate(s, cand, ref, mode=mode, artifacts_dir=self.out / s.name / label / mode,
                              artifacts_when="failing", perceptual=False)
        except (MetricInputError, ValueError, store.MissingReference) as exc:
            pytest.fail(f"{s.name}: {exc}", pytrace=False)
        return v

    def check(self, scene: GateScene, image, **kw):
        """Fails the test when the gate fails, with the diagnosis as the message's first line."""
        v = self.verdict(scene, image, **kw)
        if not v.passed:
            pytest.fail(v.message(), pytrace=False)
        return v


@pytest.fixture(scope="session")
def whitted(request) -> Whitted:
    return Whitted(Path(request.config.getoption("--whitted-out")))


@pytest.fixture(scope="session")
def whitted_tracer(request):
    """The program given with --whitted-tracer-cmd (a reference.external.Tracer), or None."""
    return request.config._whitted_tracer
