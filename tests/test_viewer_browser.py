"""The replay page in a real browser: headless Debian Chromium driven by Playwright.

Playwright drives the system browser (``/usr/bin/chromium``, or ``$SWARMSEARCH_CHROMIUM``); it
never downloads one.  Locally the module is skipped when no Chromium is installed; under CI
(``CI`` set; ``.ci/run`` installs Chromium) a missing browser is a failure.  Every request that
is not the page itself is aborted and recorded, and the tests assert there was none.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from swarmsearch.cli import main
from swarmsearch.io import load_trace


def _chromium() -> str | None:
    for c in (os.environ.get("SWARMSEARCH_CHROMIUM"), "chromium", "chromium-browser"):
        if c and (path := shutil.which(c) or (c if os.path.isfile(c) else None)):
            return path
    return "/usr/bin/chromium" if os.path.isfile("/usr/bin/chromium") else None


CHROMIUM = _chromium()
try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the view-test extra is not installed
    sync_playwright = None

_missing = (
    "Chromium not found (apt-get install chromium, or set SWARMSEARCH_CHROMIUM)"
    if CHROMIUM is None
    else "playwright not installed (pip install -e .[view-test])"
    if sync_playwright is None
    else None
)
if _missing:
    if os.environ.get("CI"):
        pytest.fail(f"browser tests must run in CI: {_missing}", pytrace=False)
    pytestmark = pytest.mark.skip(reason=_missing)

# a noisy world with a low confirmation threshold: within 40 steps RI-MAC declares true and false
# contacts and selects rules, so the panel's counts are put to the test (seed 3: with issue 8's
# optimiser fixes, seed 1's RI-MAC declares only false contacts by step 40)
NOISY = (
    "--set", "prior.background=0.1", "--set", "sensors.camera.pf=0.2",
    "--set", "sensors.mad.pf=0.2", "--set", "tpm.confirm_threshold=0.6",
)  # fmt: skip
STEPS = 40


def _run(out: Path, planner: str, seed: int) -> Path:
    r = CliRunner().invoke(
        main,
        ["run", "paper-s2", "-p", planner, "--seed", str(seed), "--steps", str(STEPS), *NOISY,
         "--out", str(out), "--view", "-q", "--force"],
        catch_exceptions=False,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    return out


def _exercises_contacts(summary: dict) -> bool:
    kinds = {c["kind"] for c in summary["contacts"]}
    return {"true", "false"} <= kinds and bool(summary["rule_events"])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("view")
    # the first seed whose world makes RI-MAC declare true and false contacts and fire rules
    # (worlds change with the scenario's content, so no fixed seed stays right for ever)
    for seed in range(20):
        a = _run(base / "ri-mac", "ri-mac", seed)
        if _exercises_contacts(json.loads((a / "summary.json").read_text())):
            break
    b = _run(base / "greedy", "greedy", seed)
    r = CliRunner().invoke(main, ["view", str(a), str(b), "--out", str(base / "both.html"), "-q"])
    assert r.exit_code == 0, r.output
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    kinds = {c["kind"] for c in sa["contacts"]}
    assert {"true", "false"} <= kinds and sa["rule_events"], "the world must exercise contacts"
    return {"a": a, "b": b, "both": base / "both.html", "sa": sa, "sb": sb}


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=[
                "--no-sandbox",  # CI runs as root
                "--disable-gpu",
                "--disable-dev-shm-usage",  # containers often have a tiny /dev/shm
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
            ],
        )
        yield b
        b.close()


class Page:
    """A page with its console errors and every request it attempted recorded."""

    def __init__(self, browser, path: Path, viewport: tuple[int, int] = (1400, 1000)):
        self.errors: list[str] = []
        self.blocked: list[str] = []
        self.requests: list[str] = []
        self.ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
        self.page = self.ctx.new_page()
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.url = path.resolve().as_uri()

        def guard(route):
            if route.request.url.startswith("file://"):
                route.continue_()
            else:
                self.blocked.append(route.request.url)
                route.abort()

        self.page.route("**/*", guard)
        self.page.goto(self.url)
        self.page.wait_for_function("() => window.replay && window.replay.ready", timeout=20000)

    def js(self, expr: str, arg=None):
        # the page's Content-Security-Policy forbids eval: pass functions, not expression strings
        return self.page.evaluate(expr, arg)

    def state(self) -> dict:
        return self.js("() => window.replay.state()")

    def set_step(self, k: int) -> None:
        self.js("k => window.replay.setStep(k)", k)

    def canvas(self, i: int = 0) -> np.ndarray:
        """The map canvas's pixels [H, W, 4] (as PNG: far faster than a pixel array in JSON)."""
        url = self.js("i => document.getElementById('map-' + i).toDataURL('image/png')", i)
        png = base64.b64decode(url.split(",", 1)[1])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"))

    def close(self) -> None:
        self.ctx.close()

    def assert_clean(self) -> None:
        assert self.errors == [], self.errors
        assert self.blocked == [], self.blocked
        assert all(u == self.url for u in self.requests), self.requests


@pytest.fixture(scope="module")
def one(browser, runs):
    pg = Page(browser, runs["a"] / "replay.html")
    yield pg
    pg.close()


def _expected(summary: dict, k: int) -> dict:
    return {
        "declared": summary["found_by_step"][k],
        "detected": summary["detected_by_step"][k],
        "false_contacts": sum(c["kind"] == "false" and c["step"] <= k for c in summary["contacts"]),
    }


def test_opens_clean_and_reports_time_to_interactive(one, runs):
    api = one.js("() => ({steps: window.replay.steps, runs: window.replay.runs, "
                 "ms: window.replay.readyMs})")  # fmt: skip
    assert api["steps"] == STEPS and api["runs"] == 1
    print(f"\nreplay interactive after {api['ms']:.0f} ms")  # a figure, not an assert
    assert one.state()["step"] == 0
    one.assert_clean()


def test_state_matches_summary_at_every_event_and_more(one, runs):
    s = runs["sa"]
    events = {c["step"] for c in s["contacts"]} | {e["step"] for e in s["rule_events"]}
    steps = sorted(events | {e - 1 for e in events} | {0, 1, 17, STEPS})
    for k in steps:
        one.set_step(k)
        st = one.state()
        assert st["step"] == k
        assert {key: st[key] for key in ("declared", "detected", "false_contacts")} == _expected(
            s, k
        ), k
    assert one.state()["false_contacts"] == s["false_contacts"] > 0
    last_rule = s["rule_events"][-1]
    one.set_step(last_rule["step"])
    assert one.state()["active_rule"] == last_rule["rule"]
    one.set_step(0)
    assert one.state()["active_rule"] is None
    # setStep clamps, as the slider does
    one.set_step(10_000)
    assert one.state()["step"] == STEPS
    one.assert_clean()


def test_canvas_drawn_and_changes_between_steps(one):
    one.set_step(0)
    a = one.canvas()
    assert len(np.unique(a[..., :3].reshape(-1, 3), axis=0)) > 50, "map looks blank"
    one.set_step(25)
    b = one.canvas()
    assert (np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > 0).mean() > 0.005
    one.js("() => window.replay.setLayer('subsurface')")
    c = one.canvas()
    assert one.state()["layer"] == "subsurface" and not np.array_equal(b, c)
    one.page.click("input[name=layer][value='0']")
    assert one.state()["layer"] == "surface"
    assert np.array_equal(one.canvas(), b)  # the same step and layer draw the same picture
    one.assert_clean()


def test_keyboard_navigation(one):
    one.set_step(5)
    one.page.click("h1")  # focus the page, not a control
    kb = one.page.keyboard
    kb.press("ArrowRight")
    assert one.state()["step"] == 6
    kb.press("ArrowLeft")
    kb.press("ArrowLeft")
    assert one.state()["step"] == 4
    kb.press("Shift+ArrowRight")
    assert one.state()["step"] == 14
    kb.press("End")
    assert one.state()["step"] == STEPS
    kb.press("Home")
    assert one.state()["step"] == 0
    kb.press("t")
    assert one.state()["overlays"]["truth"] is True
    kb.press("t")
    one.page.select_option("#speed", "50")
    one.page.click("h1")
    kb.press(" ")
    one.page.wait_for_function("() => window.replay.state().step >= 5", timeout=10000)
    kb.press(" ")
    st = one.state()
    assert st["playing"] is False and st["step"] >= 5
    # the slider's own arrow keys do not double the step
    one.set_step(3)
    one.page.focus("#slider")
    kb.press("ArrowRight")
    assert one.state()["step"] == 4
    one.assert_clean()


def test_hover_shows_cell_probability_and_readings(one, runs):
    trace = load_trace(runs["a"] / "trace.npz")
    k = 20
    one.set_step(k)
    # the cell under UAV 1 after step k: it was read at step k
    x, y = trace["uav_xy"][k, 0]
    cell = float(trace["cell_km"])
    i, j = int(x // cell), int(y // cell)
    info = one.js("([i, j]) => window.replay.cell(i, j)", [i, j])["runs"][0]
    assert np.allclose(info["p"], trace["tpm"][k, :, i, j], rtol=2e-4)
    assert np.allclose(info["predicted"], trace["tpm_predicted"][k - 1, :, i, j], rtol=2e-4)
    got = {(r["step"], r["uav"], r["cls"], r["value"]) for r in info["readings"]}
    sensed, reading = trace["sensed"], trace["reading"]
    want = {
        (t + 1, n, c, int(reading[t, n, f, c]))
        for t, n, f, c in zip(*np.nonzero(reading[:k] >= 0), strict=True)
        if tuple(sensed[t, n, f]) == (i, j)
    }
    assert got == want and any(r[0] == k for r in want)
    # the same through the mouse: move over that cell and read the tooltip
    geo = one.js("() => { const c = document.getElementById('map-0').getBoundingClientRect();"
                 " return [c.left, c.top, c.width, c.height]; }")  # fmt: skip
    x0, x1, y0, y1 = trace["airspace_km"]
    px = geo[0] + ((i + 0.5) * cell - x0) / (x1 - x0) * geo[2]
    py = geo[1] + (y1 - (j + 0.5) * cell) / (y1 - y0) * geo[3]
    one.page.mouse.move(px, py)
    tip = one.page.inner_text("#tip")
    assert f"cell ({i}, {j})" in tip and "surface: p =" in tip and "subsurface: p =" in tip
    assert "reading" in tip
    one.page.mouse.move(1, 1)
    one.assert_clean()


def test_two_runs_share_one_slider(browser, runs):
    pg = Page(browser, runs["both"])
    try:
        assert pg.js("() => window.replay.runs") == 2
        for k in (0, 12, 30, STEPS):
            pg.set_step(k)
            st = pg.state()
            for run, summary in zip(st["runs"], (runs["sa"], runs["sb"]), strict=True):
                assert run["step"] == k
                assert {key: run[key] for key in ("declared", "detected", "false_contacts")} == (
                    _expected(summary, k)
                )
        assert [r["planner"] for r in pg.state()["runs"]] == ["ri-mac", "greedy"]
        assert "same world" in pg.page.inner_text("#subtitle")
        assert pg.canvas(0).shape == pg.canvas(1).shape
        pg.page.keyboard.press("Home")
        assert pg.state()["step"] == 0
        pg.assert_clean()
    finally:
        pg.close()


# ------------------------------------------------------------------ the slider and the hover box
def _slider_x(pg: Page, step: int) -> tuple[float, float]:
    """Where the slider's thumb sits at ``step`` (the thumb is 14 px wide: its centre travels from
    7 px to width - 7 px)."""
    x, y, w, h = pg.js("() => { const r = document.getElementById('slider')"
                       ".getBoundingClientRect();"
                       " return [r.left, r.top, r.width, r.height]; }")  # fmt: skip
    return x + 7 + (w - 14) * step / STEPS, y + h / 2


def test_slider_follows_a_mouse_click_and_drag(one):
    one.set_step(5)
    x, y = _slider_x(one, 5)
    one.page.mouse.move(x, y)
    one.page.mouse.down()
    for s in (8, 14, 20, 27):  # a drag: the step follows the mouse while the button is held
        one.page.mouse.move(*_slider_x(one, s), steps=3)
        assert abs(one.state()["step"] - s) <= 1, s
    one.page.mouse.up()
    assert abs(one.state()["step"] - 27) <= 1
    # a click elsewhere on the track jumps there
    one.page.mouse.click(*_slider_x(one, 33))
    assert abs(one.state()["step"] - 33) <= 1
    assert one.js("() => Number(document.getElementById('slider').value)") == one.state()["step"]
    # and a drag stops playback
    one.js("() => window.replay.play()")
    one.page.mouse.click(*_slider_x(one, 10))
    st = one.state()
    assert st["playing"] is False and abs(st["step"] - 10) <= 1
    one.assert_clean()


def _shown(tip: str, layer: str) -> float:
    """The probability the hover box shows for a layer."""
    m = re.search(rf"(?m)^{layer}: p = ([0-9.e+-]+)", tip)
    assert m, tip
    return float(m.group(1))


def _close(shown: float, p: float) -> bool:
    # 4 decimals for p >= 0.01, else 4 significant digits; the code's own error is 2e-4 relative
    return abs(shown - p) <= (6e-5 if p >= 0.01 else 6e-4 * p) + 2e-4 * p


def test_hover_box_follows_a_keyboard_step_change(one, runs):
    trace = load_trace(runs["a"] / "trace.npz")
    cell = float(trace["cell_km"])
    x0, x1, y0, y1 = trace["airspace_km"]
    tpm = trace["tpm"]
    # a cell whose surface probability changes between step 20 and 30 (one a UAV reads)
    k = 20
    x, y = trace["uav_xy"][k + 5, 0]
    i, j = int(x // cell), int(y // cell)
    assert not _close(tpm[k, 0, i, j], tpm[k + 10, 0, i, j])
    one.set_step(k)
    geo = one.js("() => { const c = document.getElementById('map-0').getBoundingClientRect();"
                 " return [c.left, c.top, c.width, c.height]; }")  # fmt: skip
    px = geo[0] + ((i + 0.5) * cell - x0) / (x1 - x0) * geo[2]
    py = geo[1] + (y1 - (j + 0.5) * cell) / (y1 - y0) * geo[3]
    one.page.mouse.move(px, py)
    tip = one.page.inner_text("#tip")
    assert f"cell ({i}, {j})" in tip and f"step {k}" in tip
    assert _close(_shown(tip, "surface"), tpm[k, 0, i, j]), tip
    one.page.keyboard.press("Shift+ArrowRight")  # the mouse does not move
    assert one.state()["step"] == k + 10
    tip = one.page.inner_text("#tip")
    assert f"step {k + 10}" in tip, tip
    assert _close(_shown(tip, "surface"), tpm[k + 10, 0, i, j]), tip
    assert _close(_shown(tip, "subsurface"), tpm[k + 10, 1, i, j]), tip
    one.page.keyboard.press("ArrowLeft")
    assert f"step {k + 9}" in one.page.inner_text("#tip")
    one.page.mouse.move(1, 1)
    assert not one.page.is_visible("#tip")
    one.assert_clean()


# ------------------------------------------------------------------ the tick rows under the slider
def test_one_tick_row_per_run_contacts_clear_of_rules_and_under_the_thumb(browser, runs):
    pg = Page(browser, runs["both"])
    try:
        for ri, s in enumerate((runs["sa"], runs["sb"])):
            row = f"#ticks-{ri}"
            contacts = pg.page.query_selector_all(f"{row} span.c")
            rules = pg.page.query_selector_all(f"{row} span.r")
            assert len(contacts) == len(s["contacts"]) and len(rules) == len(s["rule_events"])
            label = pg.page.get_attribute(row, "title")
            assert label and s["planner"] in label  # the row says which run it belongs to
            for c in contacts:
                assert label in c.get_attribute("title")
            # contact ticks and rule ticks lie in separate bands: neither hides the other
            cb = [c.bounding_box() for c in contacts]
            rb = [r.bounding_box() for r in rules]
            for a in cb:
                for b in rb:
                    assert a["y"] + a["height"] <= b["y"] + 0.01, (a, b)
        rows = [pg.page.query_selector(f"#ticks-{ri}").bounding_box() for ri in (0, 1)]
        assert rows[0]["y"] + rows[0]["height"] <= rows[1]["y"] + 0.01
        # a tick sits where the thumb is at its step: a click on the slider above it goes there
        c0 = runs["sa"]["contacts"][0]
        tick = pg.page.query_selector("#ticks-0 span.c").bounding_box()
        x = tick["x"] + tick["width"] / 2
        assert abs(x - _slider_x(pg, c0["step"])[0]) < 1.5
        pg.page.mouse.click(x, _slider_x(pg, 0)[1])
        assert pg.state()["step"] == c0["step"]
        pg.assert_clean()
    finally:
        pg.close()


# ------------------------------------------------------------------ the layout
LAYOUT_IDS = ("card-0", "card-1", "panel-0", "panel-1", "chart-box", "legend", "controls")


@pytest.mark.parametrize("size", [(1280, 720), (1400, 900)], ids=["1280x720", "1400x900"])
@pytest.mark.parametrize("n_runs", [1, 2], ids=["one-run", "two-runs"])
def test_layout_fits_the_window_without_overlap(browser, runs, size, n_runs, tmp_path):
    w, h = size
    pg = Page(browser, runs["a"] / "replay.html" if n_runs == 1 else runs["both"], viewport=size)
    try:
        pg.set_step(STEPS // 2)
        boxes = pg.js(
            "ids => Object.fromEntries(ids.filter(i => document.getElementById(i)).map(i => {"
            " const r = document.getElementById(i).getBoundingClientRect();"
            " return [i, [r.left, r.top, r.right, r.bottom]]; }))",
            list(LAYOUT_IDS),
        )
        want = {"card-0", "panel-0", "chart-box", "legend", "controls"}
        if n_runs == 2:
            want |= {"card-1", "panel-1"}
        assert set(boxes) == want
        for name, (left, top, right, bottom) in boxes.items():
            assert left >= 0 and top >= 0 and right <= w + 0.5 and bottom <= h + 0.5, (name, boxes)
            assert right - left > 100 and bottom - top > 40, (name, boxes)
        names = sorted(boxes)
        for a in names:
            for b in names:
                if a < b:
                    la, ta, ra, ba = boxes[a]
                    lb, tb, rb, bb = boxes[b]
                    overlap = min(ra, rb) - max(la, lb) > 0.5 and min(ba, bb) - max(ta, tb) > 0.5
                    assert not overlap, (a, b, boxes)
        # nothing below the fold or off to the side
        scroll = pg.js(
            "() => [document.documentElement.scrollWidth, document.documentElement.scrollHeight]"
        )
        assert scroll[0] <= w and scroll[1] <= h, scroll
        # the maps use the height: at most a few px of the window are left under them
        maps = pg.js("n => [...Array(n).keys()].map(i => document.getElementById('map-' + i)"
                     ".getBoundingClientRect().height)", n_runs)  # fmt: skip
        chart = pg.js("() => document.getElementById('chart').getBoundingClientRect().height")
        assert chart >= 100
        if n_runs == 1:
            assert h - boxes["card-0"][3] <= 20 and maps[0] >= h - 140
        else:
            assert maps[0] == maps[1] and maps[0] >= 0.5 * (h - 140)
        # the panel's rows are all there
        text = pg.page.inner_text("#panel-0")
        for row in ("step", "declared", "first detected", "false contacts", "rule", "plan", "UAV"):
            assert row in text, row
        shot = tmp_path / f"replay-{n_runs}-run-{w}x{h}.png"
        pg.page.screenshot(path=str(shot))
        assert Image.open(shot).size == (w, h)
        print(f"\nscreenshot: {shot}")
        pg.assert_clean()
    finally:
        pg.close()


def test_maps_scale_with_the_window_height(browser, runs):
    heights = []
    for size in ((1280, 720), (1400, 900), (1600, 1000)):
        pg = Page(browser, runs["a"] / "replay.html", viewport=size)
        heights.append(
            pg.js("() => document.getElementById('map-0').getBoundingClientRect().height")
        )
        pg.close()
    assert heights[0] < heights[1] < heights[2], heights
    # and a resize redraws at the new size
    pg = Page(browser, runs["a"] / "replay.html", viewport=(1280, 720))
    try:
        pg.page.set_viewport_size({"width": 1400, "height": 900})
        pg.page.wait_for_function(
            "h => document.getElementById('map-0').getBoundingClientRect().height > h",
            arg=heights[0],
        )
        pg.assert_clean()
    finally:
        pg.close()


# ------------------------------------------------------------------ panel: rules, compile, course
@pytest.fixture(scope="module")
def edited(runs, tmp_path_factory):
    """Run a with a step-0 decision of 27 s compiling + 12.5 ms planning, UAV 1 on a course of
    -0.4 degrees at step 3 (0 degrees, not 360), and a second rule applied at a rule's step."""
    d = tmp_path_factory.mktemp("edited")
    trace = load_trace(runs["a"] / "trace.npz")
    trace["plan_ms"] = trace["plan_ms"].copy()
    trace["plan_ms"][0] = 27_012.5
    trace["compile_ms"] = np.zeros_like(trace["plan_ms"])
    trace["compile_ms"][0] = 27_000.0
    trace["uav_heading"] = trace["uav_heading"].copy()
    trace["uav_heading"][3, 0] = np.radians(90.4)
    np.savez_compressed(d / "trace.npz", **trace)
    summary = json.loads((runs["a"] / "summary.json").read_text())
    first = summary["rule_events"][0]
    names = [r["name"] for r in summary["params"]["association"]["rules"]]
    other = next(n for n in names if n != first["rule"])
    summary["rule_events"].insert(1, {"step": first["step"], "rule": other, "contact": 0})
    (d / "summary.json").write_text(json.dumps(summary))
    r = CliRunner().invoke(main, ["view", str(d), "-q"])
    assert r.exit_code == 0, r.output
    return {"dir": d, "summary": summary, "first": first, "other": other}


def _panel(pg: Page) -> dict[str, str]:
    rows = pg.js("() => [...document.querySelectorAll('#panel-0 table:first-of-type tr')]"
                 ".map(tr => [...tr.children].map(td => td.innerText))")  # fmt: skip
    return {r[0]: r[1] for r in rows if len(r) == 2}


def test_panel_shows_compile_time_apart_from_planning(browser, edited):
    pg = Page(browser, edited["dir"] / "replay.html")
    try:
        pg.set_step(0)
        st = pg.state()
        assert st["compile_ms"] == 27_000.0 and st["plan_ms"] == pytest.approx(12.5)
        rows = _panel(pg)
        assert rows["plan (step k)"].startswith("12.50 ms"), rows
        assert rows["compile"].startswith("27.0 s compiling"), rows
        pg.set_step(1)
        assert "compile" not in _panel(pg) and pg.state()["compile_ms"] == 0
        pg.assert_clean()
    finally:
        pg.close()


def test_course_reads_0_not_360(browser, edited):
    pg = Page(browser, edited["dir"] / "replay.html")
    try:
        pg.set_step(3)
        cells = pg.js("() => [...document.querySelectorAll('#panel-0 table.uavs tr')][1]"
                      ".children[2].innerText")  # fmt: skip
        assert cells == "0°"
        pg.assert_clean()
    finally:
        pg.close()


def test_every_rule_applied_at_a_step_is_named(browser, edited, one, runs):
    first, other = edited["first"], edited["other"]
    pg = Page(browser, edited["dir"] / "replay.html")
    try:
        pg.set_step(first["step"])
        st = pg.state()
        assert st["rules_applied"] == [first["rule"], other]
        rule = _panel(pg)["rule"]
        assert first["rule"] in rule and other in rule and "at this step" in rule
        events = pg.page.inner_text("#panel-0 .events")
        assert f"rule {first['rule']} applied" in events and f"rule {other} applied" in events
        pg.assert_clean()
    finally:
        pg.close()
    # unedited run a: after each step with rules, the panel names the step they were applied at
    # (the latest such step, also when the same rule was selected again)
    ev = runs["sa"]["rule_events"]
    for k in range(ev[0]["step"], STEPS + 1):
        since = max(e["step"] for e in ev if e["step"] <= k)
        one.set_step(k)
        rule = _panel(one)["rule"]
        names = [e["rule"] for e in ev if e["step"] == since]
        if since == k:
            assert "applied at this step" in rule, (k, rule)
        else:
            assert f"(applied at step {since})" in rule, (k, rule)
        assert all(n in rule for n in names), (k, rule)
    one.assert_clean()


# ------------------------------------------------------------------ tracks and layers
def test_tail_control_and_layer_order(one, runs):
    one.set_step(STEPS)
    assert one.state()["tail"] == 25  # the default: a fading recent tail
    full = one.js("() => window.replay.setTail('all')")
    assert full == -1 and one.page.input_value("#tail") == "-1"
    a = one.canvas()
    one.page.select_option("#tail", "0")
    assert one.state()["tail"] == 0
    b = one.canvas()
    one.page.select_option("#tail", "10")
    c = one.canvas()
    diff = lambda x, y: (np.abs(x.astype(int) - y.astype(int)).sum(axis=2) > 0).sum()  # noqa: E731
    assert diff(a, b) > 200 and diff(c, b) > 20 and diff(a, c) > 100  # all > 10 > none
    one.js("() => window.replay.setTail(25)")
    order = one.js("() => window.replay.layerOrder")
    want = ["map", "regions", "mask", "tracks", "plans", "threats", "contacts", "truth"]
    assert [x for x in order if x in want] == want and order.index("truth") > order.index("uavs")
    # truth on top: the centre of a true target's marker is white whatever lies beneath
    trace = load_trace(runs["a"] / "trace.npz")
    one.set_step(STEPS)
    one.js("() => window.replay.setOverlay('truth', true)")
    px = one.canvas()
    geo = one.js(
        "() => { const c = document.getElementById('map-0'); return [c.width, c.height]; }"
    )
    x0, x1, y0, y1 = trace["airspace_km"]
    white = (255, 255, 255)
    for (x, y), cls in zip(trace["target_xy"][STEPS], trace["target_class"], strict=True):
        u = round((x - x0) / (x1 - x0) * geo[0])
        v = round((y1 - y) / (y1 - y0) * geo[1])
        if cls == 0:  # a warship: a white diamond
            assert tuple(px[v, u, :3]) == white, (x, y)
        else:  # a submarine: a white diamond with a black centre
            ring = px[v - 1 : v + 2, u + 3 : u + 5, :3].min(axis=2).max()  # inside the white band
            assert tuple(px[v, u, :3]) == (0, 0, 0) and ring >= 240, (x, y)
    one.js("() => window.replay.setOverlay('truth', false)")
    with pytest.raises(Exception, match="tail"):
        one.js("() => window.replay.setTail(-5)")
    one.errors.clear()  # the thrown error above is the one expected
    one.assert_clean()


# ------------------------------------------------------------------ own beliefs: a map per UAV
OWN_STEPS = 20


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    """paper-s2-comms with 70 % of the messages lost: the UAVs' maps differ, some links one way."""
    out = tmp_path_factory.mktemp("own") / "run"
    r = CliRunner().invoke(
        main,
        ["run", "paper-s2-comms", "-p", "greedy", "--seed", "0", "--steps", str(OWN_STEPS),
         "--set", "comms.loss=0.7", "--out", str(out), "--view", "-q", "--force"],
        catch_exceptions=False,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    html = (out / "replay.html").read_text()
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', html, re.S)
    assert m
    return {"dir": out, "trace": load_trace(out / "trace.npz"),
            "data": json.loads(m.group(1).replace("<\\/", "</"))}  # fmt: skip


def _lut_index(p: np.ndarray, log_range: list[float]) -> np.ndarray:
    """The page's colour index of each probability (as it decodes it: through the log codes)."""
    from swarmsearch.viewer.pack import dequantise_log, quantise_log

    q = dequantise_log(quantise_log(p))
    lo, hi = log_range
    with np.errstate(divide="ignore"):
        u = (np.log10(q) - lo) / (hi - lo)
    return np.where(q > 0, np.clip(np.rint(u * 255), 0, 255), 0).astype(int)


def _cell_pixels(pg: Page, trace: dict):
    """Canvas pixel (u, v) of every cell's centre [Lx, Ly], the mask of the cells clear of the
    label box and of the UAV markers at step k, and km -> canvas pixels."""
    w, h = pg.js("() => [document.getElementById('map-0').width,"
                 " document.getElementById('map-0').height]")  # fmt: skip
    x0, x1, y0, y1 = trace["airspace_km"]
    cell = float(trace["cell_km"])
    nx, ny = trace["tpm"].shape[2:]

    def px(x, y):
        return (np.asarray(x) - x0) / (x1 - x0) * w, (y1 - np.asarray(y)) / (y1 - y0) * h

    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    u, v = (np.rint(a).astype(int) for a in px((ii + 0.5) * cell, (jj + 0.5) * cell))
    clear = (u >= 0) & (v >= 30) & (u < w) & (v < h)
    return u, v, clear, px


def test_own_beliefs_map_of_one_uav_and_the_links(browser, own):
    trace, data = own["trace"], own["data"]
    tu, lk = trace["tpm_uav"], trace["links"]
    n = tu.shape[1]
    lut = np.array([[int(c[i : i + 2], 16) for i in (0, 2, 4)] for c in data["colour"]["lut"]])
    rng = data["colour"]["log_range"]
    alive = trace["uav_alive"]
    # the step with links at which UAV 2's map differs most from the fleet view (the live mean)
    fleet = np.stack([tu[k][alive[k]].mean(axis=0) for k in range(OWN_STEPS + 1)])
    differ = [(np.abs(_lut_index(tu[k, 1, 0], rng) - _lut_index(fleet[k, 0], rng)) >= 3).sum()
              if lk[k - 1].any() else -1 for k in range(1, OWN_STEPS + 1)]  # fmt: skip
    k = 1 + int(np.argmax(differ))
    assert differ[k - 1] >= 12, differ  # enough cells to tell the two maps apart
    pg = Page(browser, own["dir"] / "replay.html")
    try:
        assert pg.page.is_visible("#mapof") and pg.page.is_visible("#o-links")
        labels = pg.js("() => [...document.querySelectorAll('#mapof option')].map(o => o.text)")
        assert labels == ["fleet view"] + [f"UAV {u + 1}" for u in range(n)]
        for name in ("regions", "mask", "reports", "tracks", "plans", "threats", "contacts"):
            pg.js("n => window.replay.setOverlay(n, false)", name)
        pg.js("() => window.replay.setOverlay('links', false)")
        pg.set_step(k)
        st = pg.state()
        assert st["map"] == "fleet" and st["shown_map"] == "fleet" and st["belief"] == "own"
        u, v, clear, px = _cell_pixels(pg, trace)
        xy = trace["uav_xy"][k]
        for x, y in xy:  # keep away from the UAV markers and their numbers
            pu, pv = px(x, y)
            clear &= np.hypot(u - pu, v - pv) > 24

        def drawn_index(px: np.ndarray) -> np.ndarray:
            rgb = px[v, u, :3].astype(int)  # [nx, ny, 3] -> the nearest LUT entry
            return np.abs(rgb[:, :, None, :] - lut[None, None]).sum(axis=3).argmin(axis=2)

        before = drawn_index(pg.canvas())
        want_fleet = _lut_index(fleet[k, 0], rng)
        assert (np.abs(before - want_fleet)[clear] <= 1).mean() > 0.995
        # select UAV 2 as a reader would: the picker, by keyboard
        pg.page.focus("#mapof")
        pg.page.keyboard.press("ArrowDown")
        pg.page.keyboard.press("ArrowDown")
        st = pg.state()
        assert st["map"] == 1 and st["shown_map"] == 1, st["map"]
        assert pg.page.input_value("#mapof") == "1"
        after = drawn_index(pg.canvas())
        want = _lut_index(tu[k, 1, 0], rng)
        apart = clear & (np.abs(want - want_fleet) >= 3)
        assert apart.sum() >= 10
        # UAV 2's map is drawn where it differs from the fleet's, and everywhere else
        assert (np.abs(after - want)[apart] <= 1).all()
        assert (np.abs(after - want)[clear] <= 1).mean() > 0.995
        i, j = np.argwhere(apart)[0]
        info = pg.js("([i, j]) => window.replay.cell(i, j)", [int(i), int(j)])["runs"][0]
        assert np.allclose(info["p"], tu[k, 1, :, i, j], rtol=2e-4)
        assert np.allclose(info["p_uav"], tu[k, :, :, i, j], rtol=2e-4)
        # the slider keeps the choice: another step draws UAV 2's map of that step
        pg.set_step(k - 1)
        prev = drawn_index(pg.canvas())
        assert (np.abs(prev - _lut_index(tu[k - 1, 1, 0], rng))[clear] <= 1).mean() > 0.995
        # the links: at step s the messages delivered at step s (links[s - 1]), none at step 0
        for s in range(OWN_STEPS + 1):
            pg.set_step(s)
            want_pairs = sorted(np.argwhere(lk[s - 1]).tolist()) if s else []
            assert sorted(pg.state()["links"]) == want_pairs, s
        pg.set_step(k)
        # drawn: lines between the UAVs whose messages arrived at step k, and nothing else
        pairs = sorted(np.argwhere(lk[k - 1]).tolist())
        assert pairs
        off = pg.canvas()
        pg.page.check("#o-links")
        assert pg.state()["overlays"]["links"] is True
        on = pg.canvas()
        changed = np.argwhere(np.abs(on.astype(int) - off.astype(int)).sum(axis=2) > 0)
        assert len(changed) > 30
        ends = [(np.array(px(*xy[a])), np.array(px(*xy[b]))) for a, b in pairs]

        def to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
            d = b - a
            t = np.clip(((p - a) @ d) / max(d @ d, 1e-9), 0, 1)
            return np.linalg.norm(p - (a + t[:, None] * d), axis=1)

        pts = changed[:, ::-1].astype(float)  # (x, y) pixels
        near = np.min([to_segment(pts, a, b) for a, b in ends], axis=0)
        assert near.max() <= 9, near.max()  # every changed pixel lies on a link's line
        for a, b in ends:  # and every link is drawn along its length
            mid = (a + b) / 2
            assert np.hypot(*(pts - mid).T).min() <= 2.5
        assert "links" in pg.page.inner_text("#panel-0")
        # step 0 has no exchange: the switch draws nothing there
        pg.set_step(0)
        a0 = pg.canvas()
        pg.page.uncheck("#o-links")
        assert np.array_equal(a0, pg.canvas()) and pg.state()["links"] == []
        # M cycles the maps: UAV 2 -> UAV 3 -> ... -> fleet view
        pg.page.click("h1")
        pg.page.keyboard.press("m")
        assert pg.state()["map"] == 2
        for _ in range(n - 2):
            pg.page.keyboard.press("m")
        assert pg.state()["map"] == "fleet"
        with pytest.raises(Exception, match="map"):
            pg.js(f"() => window.replay.setMap({n})")
        pg.errors.clear()  # the thrown error above is the one expected
        pg.assert_clean()
    finally:
        pg.close()


def test_shared_run_has_no_map_picker(one):
    assert not one.page.is_visible("#mapof") and not one.page.is_visible("#o-links")
    st = one.state()
    assert st["map"] == "fleet" and st["shown_map"] == "shared" and st["links"] is None
    one.assert_clean()


@pytest.mark.parametrize("which", ["shared", "own"])
def test_chart_title_keeps_its_height_after_a_resize(browser, runs, own, which):
    """The chart box is a flex column: a canvas still sized for the larger window squeezed the
    title when the layout measured it after a resize to a smaller one, and the chart came out
    too tall.  An own-belief page (its panel a row longer) at 1366 x 768 as well."""
    path = runs["a"] / "replay.html" if which == "shared" else own["dir"] / "replay.html"
    pg = Page(browser, path, viewport=(1400, 1000))
    try:
        pg.set_step(10)
        pg.page.set_viewport_size({"width": 1366, "height": 768})
        pg.page.wait_for_function(
            "() => document.getElementById('chart-box').getBoundingClientRect().bottom <= 768"
        )
        box = pg.js(
            "() => { const r = e => { const q = e.getBoundingClientRect();"
            " return [q.top, q.bottom]; }, b = document.getElementById('chart-box');"
            " return [r(b), r(b.querySelector('h3')), r(document.getElementById('chart'))]; }"
        )
        (top, bottom), (h3_top, h3_bottom), (c_top, c_bottom) = box
        assert h3_bottom - h3_top >= 14 and h3_bottom <= c_top + 0.5, box
        assert c_bottom <= bottom + 0.5, box
        scroll = pg.js(
            "() => [document.documentElement.scrollWidth, document.documentElement.scrollHeight]"
        )
        assert scroll[0] <= 1366 and scroll[1] <= 768, scroll
        pg.assert_clean()
    finally:
        pg.close()
