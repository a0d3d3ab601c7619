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

    def __init__(self, browser, path: Path):
        self.errors: list[str] = []
        self.blocked: list[str] = []
        self.requests: list[str] = []
        self.ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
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
