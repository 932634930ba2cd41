"""The HTML report, built from real verdicts and driven in Debian's headless Chromium through Playwright."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import scenes
import tracer
from reference import gate, store

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "out" / "screenshots"
CHROMIUM = "/usr/bin/chromium"
INJECTED = '<script>window.__injected = 1</script><img src=x onerror="window.__injected = 2">'


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A report of three scenes: one failing (shadows planted out), one passing, one whose description
    tries to inject markup."""
    from reports import build, html
    tmp = tmp_path_factory.mktemp("report")
    images = tmp / "images"
    for name in ("hard_shadow", "mirror_sphere"):
        shutil.copytree(ROOT / f"reference/images/canonical/{name}", images / f"canonical/{name}")
    evil = tmp / "scenes" / "injected.toml"
    evil.parent.mkdir()
    text = (ROOT / "scenes/canonical/mirror_sphere.toml").read_text()
    evil.write_text(text.replace('description = "A mirror sphere over a checkerboard: reflection only"',
                                 f"description = '{INJECTED}'"))
    # The same geometry as mirror_sphere, so its references are the injected scene's too: recorded as made
    # for this scene's digest (the description is part of it), which spares the fixture a new set of renders.
    injected = store.folder(scenes.load(evil))  # an author's scene: its references beside it
    shutil.copytree(ROOT / "reference/images/canonical/mirror_sphere", injected)
    meta = json.loads((injected / "meta.json").read_text())
    meta["scene_digest"] = scenes.load(evil).digest
    (injected / "meta.json").write_text(json.dumps(meta, indent=2))

    def candidate(scene, mode):
        faults = tracer.FAULTS["no_shadows"] if scene.name == "hard_shadow" else 0
        if mode == "exact":
            r = tracer.render(scene, faults=faults)
        else:
            r = tracer.render(scene, spp=16, pattern="jittered", faults=faults)
        return gate.Candidate(r.image, r.spp, r.pattern, r.variance, r.aovs, r.stats["seconds"], r.stats["rays_per_second"],
                              components=r.components, component_variance=r.component_variance)

    mp = pytest.MonkeyPatch()
    mp.setattr(store, "STORE", images)
    try:
        out = tmp / "out"
        paths = [ROOT / "scenes/canonical/hard_shadow.toml", ROOT / "scenes/canonical/mirror_sphere.toml", evil]
        results = build.run(paths, build.Options(
            out=out, path_spp=4, candidate_fn=candidate, sweeps=False,
            faults_for=lambda s: tracer.FAULTS["no_shadows"] if s.name == "hard_shadow" else 0))
        index = html.write(results, out)
    finally:
        mp.undo()
    return index, results


@pytest.mark.slow
def test_results_json_is_the_data_behind_the_page(report):
    index, results = report
    data = json.loads((index.parent / "results.json").read_text())
    assert data["summary"] == {"scenes": 3, "passed": 2, "failed": 1}
    failing = [s for s in data["scenes"] if not s["passed"]]
    assert [s["name"] for s in failing] == ["hard_shadow"]
    assert failing[0]["worst"]["region"] == "direct component"  # the effect whose light is wrong
    v = failing[0]["verdicts"]["exact"]
    assert {c["region"] for c in v["checks"] if not c["passed"]} >= {"shadow", "direct component"}
    # The worst pixels of each failing check, with both ray trees, written beside the page.
    trees = v["trees"]
    assert 1 <= len(trees) <= 12 and all((index.parent / t["json"]).is_file() for t in trees)
    assert any("shadow ray to light 0: lit here, occluded by" in t["reading"] for t in trees), trees
    passing = [s for s in data["scenes"] if s["passed"]]
    assert all("trees" not in m for s in passing for m in s["verdicts"].values())
    html = index.read_text()
    assert "http://" not in html.replace('xmlns="http://www.w3.org/2000/svg"', "") and "https://" not in html
    assert INJECTED not in html and "&lt;script&gt;" in html


def test_refuses_to_replace_a_folder_it_did_not_make(tmp_path):
    from reports.build import ReportError, prepare_folder
    (tmp_path / "thesis.tex").write_text("precious")
    with pytest.raises(ReportError, match="not empty"):
        prepare_folder(tmp_path)
    assert (tmp_path / "thesis.tex").read_text() == "precious"


@pytest.mark.slow
@pytest.mark.browser
def test_report_in_a_real_browser(report):
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (.ci/run does)")
    from playwright.sync_api import sync_playwright
    index, results = report
    SHOTS.mkdir(parents=True, exist_ok=True)
    pages = [index] + sorted((index.parent / "scenes").glob("*.html"))
    assert len(pages) == 4
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors = []
        page.on("console", lambda m: errors.append(f"{page.url}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(f"{page.url}: {e}"))
        requests = []
        page.on("request", lambda r: requests.append(r.url))
        for url in pages:
            page.goto(url.as_uri())
            page.wait_for_load_state("load")
            broken = page.evaluate("Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
            assert broken == [], f"{url.name}: images that did not decode: {broken}"
            assert page.evaluate("document.images.length") >= (3 if url == index else 6)
            assert page.evaluate("window.__injected === undefined"), "markup from a scene file ran"
        assert not [r for r in requests if not r.startswith("file://")], "the report reached for the network"

        page.goto(index.as_uri())
        rows = page.locator("#scenes tr.scene")
        assert rows.count() == 3
        assert rows.first.get_attribute("data-status") == "fail"  # failures first
        page.screenshot(path=str(SHOTS / "index.png"), full_page=True)
        page.click("#filter-failures")
        assert page.locator("#scenes tr.scene:visible").count() == 1
        assert page.inner_text("#shown") == "showing 1 of 3"
        page.click("#filter-all")
        assert page.locator("#scenes tr.scene:visible").count() == 3

        page.goto((index.parent / "scenes" / "hard_shadow.html").as_uri())
        img = page.locator("#cand-exact")
        assert img.get_attribute("src").endswith("candidate.png")
        page.click("button[data-target=cand-exact]")
        assert img.get_attribute("src").endswith("reference.png")
        assert page.inner_text("#cap-cand-exact").startswith("reference")
        page.mouse.move(0, 0)
        page.click("button[data-target=cand-exact]")
        assert img.get_attribute("src").endswith("candidate.png")
        assert "shadow: mismatch_fraction" in page.inner_text("body")
        # the components side by side, the failing one marked
        assert page.locator("table.components tr.failrow").first.inner_text().startswith("direct")
        assert page.locator(".components-grid img").count() >= 3
        # a click on the failing-pixel map shows the tree of the nearest explained pixel
        trees = page.locator('pre.tree[data-mode="exact"]')
        assert trees.count() >= 1
        t0 = results["scenes"][0]["verdicts"]["exact"]["trees"][-1]
        page.locator("#fail-exact").scroll_into_view_if_needed()
        g = page.evaluate("""() => { const i = document.getElementById('fail-exact'), r = i.getBoundingClientRect();
            return [r.left + i.clientLeft, r.top + i.clientTop, i.clientWidth, i.clientHeight, i.naturalWidth,
                    i.naturalHeight]; }""")  # the content box, inside the image's border
        page.mouse.click(g[0] + (t0["pixel"][0] + 0.5) * g[2] / g[4], g[1] + (t0["pixel"][1] + 0.5) * g[3] / g[5])
        shown = page.locator('pre.tree[data-mode="exact"]:visible')
        assert shown.count() == 1 and shown.get_attribute("data-x") == str(t0["pixel"][0])
        assert "first divergence" in shown.inner_text() and "reference" in shown.inner_text()
        page.locator('a.treelink[data-mode="exact"]').first.click()
        assert page.locator('pre.tree[data-mode="exact"]:visible').count() == 1
        page.screenshot(path=str(SHOTS / "scene_failing.png"), full_page=True)
        browser.close()
    assert errors == []


# ---- the whole picture in the first report ---------------------------------------------------------------

def test_charts_have_ticks_whole_legends_one_colour_per_renderer_and_hover_values():
    import re
    from reports.svg import colour_for, line_chart
    svg = line_chart([{"label": "tracer (2 threads), a long label for the legend", "x": [1, 2], "y": [0.021, 0.034]},
                      {"label": "Mitsuba llvm", "x": [1, 2], "y": [0.025, 0.04]}],
                     title="t", xlabel="threads", ylabel="seconds", logy=True)
    width = float(re.search(r'viewBox="0 0 (\d+)', svg).group(1))
    ticks = re.findall(r'text-anchor="end">([^<]+)</text>', svg)  # the y axis's labels
    assert len(ticks) >= 2, ticks  # a range inside one decade still gets labelled ticks
    legend = re.findall(r'<text x="([\d.]+)" y="[\d.]+" font-size="10">([^<]+)</text>', svg)
    for x, text in legend:  # about 6 px a character must fit
        assert float(x) + 6.2 * len(text) <= width, (x, text, width)
    assert colour_for("tracer (2 threads)", 0) == colour_for("tracer", 3) != colour_for("Mitsuba llvm", 0)
    assert colour_for("Mitsuba", 5) == colour_for("Mitsuba llvm", 0)
    assert svg.count("<title>") == 4 and "seconds 0.021" in svg
    # The tracer's traversal alone (the Embree chart) is told apart from its render by colour, and a dashed
    # series (one thread) has a dashed line in the legend too.
    assert colour_for("tracer (traversal alone) (1 thread)", 0) != colour_for("tracer (render) (1 thread)", 0)
    dashed = line_chart([{"label": "one", "x": [1, 2], "y": [1, 2], "dash": True},
                         {"label": "two", "x": [1, 2], "y": [1, 3]}], title="t", xlabel="x", ylabel="y")
    lines = re.findall(r'<line [^>]*stroke-width="2"[^>]*/><text', dashed)
    assert len(lines) == 2 and "dasharray" in lines[0] and "dasharray" not in lines[1], lines


def test_a_current_thorough_run_is_shown_instead_of_the_quick_one(tmp_path):
    import os
    import time as _time
    from reports.build import _current
    f = tmp_path / "bench.json"
    f.write_text(json.dumps({"generated": "then", "scenes": {}}))
    assert _current(f)["generated"] == "then"  # newer than the compiled core and gate.toml
    old = _time.time() - 10 * 365 * 86400
    os.utime(f, (old, old))
    assert _current(f) is None  # made before the code it measured: the quick sweep is shown


@pytest.mark.slow
@pytest.mark.browser
def test_a_fresh_main_job_shows_speed_accuracy_stability_and_the_gate(tmp_path):
    import re
    import subprocess
    import sys
    out = tmp_path / "report"
    # the main job as `make report` runs it, lighter: the quick sweep at 1 and 4 spp (not 1 to 64) and the
    # path-traced comparison at 4 spp (not 64). The same phases and pages in about a third of the time.
    r = subprocess.run([sys.executable, "-m", "reports", "--out", str(out), "--sweep-spps", "1,4", "--path-spp", "4"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert re.search(r"phases: gate [\d.]+ s, quick speed-accuracy sweep [\d.]+ s, stability sweeps", r.stdout)
    for phase in ("== gate", "== quick speed-accuracy sweep", "== stability sweeps"):
        assert phase in r.stderr
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--headless", "--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto((out / "index.html").as_uri())
        assert page.locator("#scenes tr.scene").count() == 10
        assert page.locator("#scenes .badge.pass").count() >= 20
        src = page.inner_text("#speed-source")  # a fresh clone has no make bench data: the quick sweep
        assert "quick" in src or "make bench" in src
        speed = page.locator("h2#speed ~ div.charts svg")
        assert speed.count() >= 11  # the summary and one chart per scene
        assert page.locator("h2#speed ~ div.charts svg").first.locator("circle").count() >= 4  # 2 spp x 2 renderers
        stab = page.locator("h2#stability ~ div.charts svg")
        assert stab.count() >= 5 and all(stab.nth(i).locator("circle").count() > 0 for i in range(stab.count()))
        assert re.search("Made by this run|make stability", page.inner_text("#stability-source"))
        for i in range(stab.count()):  # every axis labelled
            assert stab.nth(i).locator("text[text-anchor=end]").count() >= 2
        page.locator("#speed").scroll_into_view_if_needed()
        page.screenshot(path=str(SHOTS / "speed_accuracy.png"), full_page=True)
        browser.close()
