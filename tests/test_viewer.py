"""The replay viewer's data packing and its command (no browser: see test_viewer_browser.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from swarmsearch.cli import main
from swarmsearch.io import load_trace, write_json, write_trace
from swarmsearch.runner import run_episode
from swarmsearch.viewer import replay_html, write_replay
from swarmsearch.viewer.pack import (
    CODE_MAX,
    LOG_MIN,
    active_rule_by_step,
    count_by_step,
    decode_frames,
    decode_links,
    dequantise_log,
    encode_codes,
    encode_frames,
    encode_links,
    pack,
    pack_run,
    quantise_log,
    readings_of,
)


def cli(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def page_data(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', html, re.S)
    assert m, "no data block"
    return json.loads(m.group(1).replace("<\\/", "</"))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 30-step episode of the small scenario with a contact and rules (written as `run` does)."""
    from swarmsearch.config import scenario_from_dict
    from tests.conftest import small_dict

    sc = scenario_from_dict(small_dict(steps=30))
    d = tmp_path_factory.mktemp("run")
    # the first seed whose episode has a contact and a rule firing (the checks below need
    # both; which seed that is changes whenever the world or the planner does)
    for seed in range(1, 40):
        res = run_episode(sc, "ri-mac", seed=seed)
        if res.sim.contacts and res.sim.rule_events:
            break
    assert res.sim.contacts and res.sim.rule_events
    write_json(d / "summary.json", res.summary())
    write_trace(d / "trace.npz", res)
    return d


# ------------------------------------------------------------------ quantisation
def test_quantise_hand_values():
    q = quantise_log(np.array([0.0, 1e-12, 1e-9 * 1.0000001, 1e-3, 1.0]))
    assert q[0] == 0 and q[1] == 0  # below the floor: code 0
    assert q[2] == 1  # the floor itself
    assert q[4] == CODE_MAX  # p = 1
    # 1e-3 is 6 of 9 decades up: code 1 + 6/9 * 65534
    assert q[3] == 1 + round(6 / 9 * (CODE_MAX - 1))
    assert dequantise_log(np.array([0]))[0] == 0.0
    assert dequantise_log(np.array([CODE_MAX]))[0] == pytest.approx(1.0)


@given(st.floats(min_value=10 ** (LOG_MIN + 1e-6), max_value=1.0))
def test_quantise_relative_error_small(p):
    back = dequantise_log(quantise_log(np.array([p])))[0]
    # half a code is 9 / 65534 / 2 decades: a relative error below 0.016 %
    assert abs(back - p) / p < 1.6e-4


@given(st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=2, max_size=30))
def test_quantise_monotone(ps):
    ps = np.sort(np.array(ps))
    assert (np.diff(quantise_log(ps).astype(int)) >= 0).all()


def test_frames_roundtrip_through_wrapping_deltas():
    rng = np.random.default_rng(0)
    f = rng.random((7, 2, 5, 4)) ** 8  # values over many decades, deltas that wrap in uint16
    f[3] = 0.0
    f[4, 0, 0, 0] = 1.0
    enc = encode_frames(f)
    assert enc["shape"] == [7, 2, 5, 4]
    back = decode_frames(enc)
    ok = f > 10**LOG_MIN
    assert np.allclose(back[ok], f[ok], rtol=2e-4)
    assert (back[~ok] == 0).all()


def test_encode_codes_keeps_distinct_frames_once():
    a = np.zeros((2, 3, 3), np.int8)
    b = a.copy()
    b[1, 1, 1] = 3
    enc = encode_codes(np.stack([a, a, b, b, a]))
    assert enc["index"] == [0, 0, 1, 1, 0]
    assert enc["shape"] == [2, 2, 3, 3]


# ------------------------------------------------------------------ derived series
def test_count_by_step_and_active_rule_by_hand():
    contacts = [
        {"kind": "false", "step": 2},
        {"kind": "true", "step": 3},
        {"kind": "false", "step": 3},
    ]
    assert count_by_step(contacts, "false", 5) == [0, 0, 1, 2, 2]
    assert count_by_step(contacts, "true", 5) == [0, 0, 0, 1, 1]
    # rule_id[t] is the rule selected at step t+1; it stays active until the next selection
    trace = {"rule_id": np.array([-1, 0, -1, 1, -1])}
    assert active_rule_by_step(trace, {}, 6) == [-1, -1, 0, 0, 1, 1]
    # without rule_id, from summary.json's rule_events and the rule names
    summary = {
        "params": {"association": {"rules": [{"name": "a"}, {"name": "b"}]}},
        "rule_events": [{"step": 2, "rule": "b"}, {"step": 4, "rule": "a"}],
    }
    assert active_rule_by_step({}, summary, 6) == [-1, -1, 1, 1, 0, 0]


def test_readings_by_hand():
    sensed = np.full((2, 2, 1, 2), -1)
    sensed[0, 0, 0] = (3, 4)
    sensed[1, 1, 0] = (5, 6)
    reading = np.full((2, 2, 1, 2), -1, dtype=np.int8)
    reading[0, 0, 0] = (1, 0)
    reading[1, 1, 0, 1] = 1
    rows = readings_of({"sensed": sensed, "reading": reading})
    # [step, uav, i, j, class, value]; step t+1 for recorder index t
    assert sorted(rows) == [[1, 0, 3, 4, 0, 1], [1, 0, 3, 4, 1, 0], [2, 1, 5, 6, 1, 1]]


def test_pack_agrees_with_summary_and_trace(run_dir):
    trace = load_trace(run_dir / "trace.npz")
    summary = json.loads((run_dir / "summary.json").read_text())
    d = pack_run(trace, summary)
    T = summary["steps"]
    assert d["steps"] == T and len(d["found_by_step"]) == T + 1
    assert d["found_by_step"] == summary["found_by_step"]
    assert d["detected_by_step"] == summary["detected_by_step"]
    assert d["false_by_step"][-1] == summary["false_contacts"]
    assert d["duplicate_by_step"][-1] == summary["duplicate_contacts"]
    assert [c["step"] for c in d["contacts"]] == [c["step"] for c in summary["contacts"]]
    assert [c["kind"] for c in d["contacts"]] == [c["kind"] for c in summary["contacts"]]
    assert np.allclose(decode_frames(d["tpm"]), trace["tpm"], rtol=2e-4, atol=1e-9)
    assert len(d["readings"]) == int((trace["reading"] >= 0).sum())
    assert d["planned_paths"] is not None and len(d["planned_paths"]) == T
    assert d["rules"] == [r["name"] for r in summary["params"]["association"]["rules"]]
    for e in summary["rule_events"]:  # the rule an event names is active from that step
        assert d["rules"][d["rule_by_step"][e["step"]]] == e["rule"]


def test_pack_tolerates_missing_optional_and_extra_keys(run_dir):
    trace = load_trace(run_dir / "trace.npz")
    summary = json.loads((run_dir / "summary.json").read_text())
    optional = (
        "planned_paths",
        "regions",
        "tpm_predicted",
        "rule_id",
        "sensed",
        "reading",
        "convergence",
        "target_xy",
        "contact_kind",
        "action",
        "turns_rad",
        "uav_alive",
    )
    slim = {k: v for k, v in trace.items() if k not in optional}
    slim["compiled_extra"] = np.zeros((3, 3))
    d = pack_run(slim, summary)
    assert d["planned_paths"] is None and d["regions"] is None and d["tpm_predicted"] is None
    assert d["readings"] == [] and d["target_xy"] is None
    assert d["found_by_step"] == summary["found_by_step"]


# ------------------------------------------------------------------ own beliefs: a map per UAV
@pytest.fixture(scope="module")
def own_trace():
    """A 5-step paper-s2-comms episode whose UAVs disagree: half the messages are lost, so the
    maps differ and some links are one way."""
    from swarmsearch.config import load_scenario
    from swarmsearch.io import trace_arrays

    sc = load_scenario("paper-s2-comms").with_updates(**{"comms.loss": 0.5})
    res = run_episode(sc, "greedy", 0, 0, steps=5)
    return trace_arrays(res), res.summary()


def test_links_roundtrip_by_hand():
    lk = np.zeros((3, 3, 3), dtype=bool)
    lk[0, 0, 1] = lk[0, 1, 0] = True
    lk[2, 2, 0] = True  # one way
    enc = encode_links(lk)
    assert enc["shape"] == [3, 3, 3] and enc["enc"] == "bits-deflate"
    assert np.array_equal(decode_links(enc), lk)
    assert not decode_links(encode_links(np.zeros((0, 4, 4), bool))).size


def test_pack_own_beliefs_every_uav_map_and_the_links(own_trace):
    trace, summary = own_trace
    tu, lk = trace["tpm_uav"], trace["links"]
    n = trace["uav_xy"].shape[1]
    assert tu.shape == (6, n) + trace["tpm"].shape[1:] and lk.shape == (5, n, n)
    # the episode is worth packing: the maps differ and the links are neither all nor none
    assert all(np.abs(tu[-1, u] - tu[-1, 0]).max() > 1e-4 for u in range(1, n))
    assert 0 < lk.sum() < lk.size and (lk != lk.transpose(0, 2, 1)).any()
    d = pack_run(trace, summary)
    back = decode_frames(d["tpm_uav"])
    assert back.shape == tu.shape
    assert np.allclose(back, tu, rtol=2e-4, atol=1e-9)
    for u in range(n):  # each UAV's own map, not another's
        others = [v for v in range(n) if v != u]
        assert all(not np.allclose(back[-1, u], tu[-1, v], rtol=2e-4) for v in others), u
    assert np.array_equal(decode_links(d["links"]), lk)
    # the shared keys are packed as before: tpm is UAV 0's map
    assert np.allclose(decode_frames(d["tpm"]), tu[:, 0], rtol=2e-4, atol=1e-9)
    json.dumps(d, allow_nan=False)  # JSON-ready


def test_pack_shared_beliefs_unchanged_without_the_own_keys(run_dir, own_trace):
    trace = load_trace(run_dir / "trace.npz")
    summary = json.loads((run_dir / "summary.json").read_text())
    d = pack_run(trace, summary)
    assert "tpm_uav" not in d and "links" not in d
    # an own-belief trace stripped of its per-UAV arrays packs to the keys a shared one has
    own, own_summary = own_trace
    slim = {k: v for k, v in own.items() if k not in ("tpm_uav", "links")}
    full, bare = pack_run(own, own_summary), pack_run(slim, own_summary)
    assert set(full) - set(bare) == {"tpm_uav", "links"}
    assert all(full[k] == bare[k] for k in bare)
    # per-UAV arrays that do not fit the trace are left out rather than drawn wrong
    bad = dict(own, links=own["links"][:-1])
    assert "tpm_uav" not in pack_run(bad, own_summary)


# ------------------------------------------------------------------ the page and the command
def test_page_is_self_contained(run_dir):
    html = replay_html([run_dir])
    assert "__DATA__" not in html and "__JS__" not in html and "__TITLE__" not in html
    low = html.lower()
    for bad in ("<script src", "<link", "@import", "url(", "http://", "https://"):
        assert bad not in low, bad
    assert "default-src 'none'" in html  # the page may not load anything
    data = page_data(html)
    assert len(data["runs"]) == 1 and data["world"] is None


def test_view_command_writes_and_compares(run_dir, tmp_path):
    r = cli("view", str(run_dir), "--out", str(tmp_path / "one.html"))
    assert r.exit_code == 0, r.output
    assert page_data((tmp_path / "one.html").read_text())["runs"][0]["planner"] == "ri-mac"
    r = cli("view", str(run_dir), str(run_dir), "-q")
    assert r.exit_code == 0 and r.output == ""
    data = page_data((run_dir / f"compare-{run_dir.name}.html").read_text())
    assert len(data["runs"]) == 2 and data["world"]["same"]


def test_view_open_hands_the_file_to_the_browser(run_dir, tmp_path, monkeypatch):
    opened = []
    monkeypatch.setattr("webbrowser.open", lambda url: opened.append(url) or True)
    r = cli("view", str(run_dir), "--out", str(tmp_path / "o.html"), "--open", "-q")
    assert r.exit_code == 0
    assert opened == [(tmp_path / "o.html").resolve().as_uri()]


def test_two_worlds_are_flagged(run_dir, tmp_path):
    from swarmsearch.config import scenario_from_dict
    from tests.conftest import small_dict

    other = tmp_path / "other"
    res = run_episode(scenario_from_dict(small_dict(steps=10)), "greedy", seed=5)
    write_json(other / "summary.json", res.summary())
    write_trace(other / "trace.npz", res)
    data = pack([run_dir, other])
    assert not data["world"]["same"] and "targets" in data["world"]["note"]
    out = write_replay([run_dir, other], tmp_path / "x.html")
    assert page_data(out.read_text())["runs"][1]["steps"] == 10


def test_view_bad_input_exit_2(tmp_path, run_dir):
    r = CliRunner().invoke(main, ["view", str(tmp_path / "nope")])
    assert r.exit_code == 2 and "RUN_DIR" in r.output and "nope" in r.output
    assert "Traceback" not in r.output
    r = CliRunner().invoke(main, ["view", str(tmp_path)])
    assert r.exit_code == 2 and "trace.npz" in r.output
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "trace.npz").write_bytes(b"not a zip")
    (bad / "summary.json").write_text("{}")
    r = CliRunner().invoke(main, ["view", str(bad)])
    assert r.exit_code == 2 and "not an .npz archive" in r.output
    (bad / "trace.npz").write_bytes((run_dir / "trace.npz").read_bytes())
    (bad / "summary.json").write_text("{oops")
    r = CliRunner().invoke(main, ["view", str(bad)])
    assert r.exit_code == 2 and "summary.json" in r.output and "JSON" in r.output
    r = CliRunner().invoke(main, ["view", str(run_dir), "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--out" in r.output


def test_run_view_writes_replay_and_respects_force(tmp_path):
    out = tmp_path / "o"
    r = cli("run", "paper-s2", "-p", "greedy", "--steps", "8", "--out", str(out), "--view", "-q")
    assert r.exit_code == 0, r.output
    assert (out / "replay.html").is_file()
    r = CliRunner().invoke(main, ["run", "paper-s2", "--steps", "8", "--out", str(out), "-q"])
    assert r.exit_code == 2 and "replay.html" in r.output


def test_paper_s2_200_steps_under_5_mb(tmp_path):
    """The size bound of the issue: a 200-step paper-s2 run gives a page of at most 5 MB."""
    out = tmp_path / "r"
    r = cli("run", "paper-s2", "-p", "greedy", "--steps", "200", "--out", str(out), "--view", "-q")
    assert r.exit_code == 0, r.output
    size = (out / "replay.html").stat().st_size
    assert size <= 5_000_000, size


# ------------------------------------------------------------------ colours (no browser needed)
_JS = (Path(__file__).parents[1] / "src/swarmsearch/viewer/replay.js").read_text()


def _js_hexes(name: str) -> list[str]:
    m = re.search(name + r"\s*=\s*(\[[^\]]*\]|\{[^}]*\}|\"#[0-9a-fA-F]{6}\")", _JS, re.S)
    assert m, name
    return re.findall(r'"#([0-9a-fA-F]{6})"', m.group(1))


def _lab(hex6: str, cvd: np.ndarray) -> np.ndarray:
    """CIELAB (D65) of an sRGB colour as seen through a colour-vision matrix (on linear RGB)."""
    c = np.array([int(hex6[i : i + 2], 16) for i in (0, 2, 4)]) / 255
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    lin = np.clip(cvd @ lin, 0, 1)
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    x = (xyz @ lin) / np.array([0.95047, 1.0, 1.08883])
    f = np.where(x > 0.008856, np.cbrt(x), 7.787 * x + 16 / 116)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


# Machado, Oliveira & Fernandes (2009), severity 1.0, on linear RGB
CVD = {
    "normal": np.eye(3),
    "protan": np.array(
        [[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216],
         [-0.003882, -0.048116, 1.051998]]
    ),
    "deutan": np.array(
        [[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413],
         [-0.011820, 0.042940, 0.968881]]
    ),
}  # fmt: skip


def test_lab_by_hand():
    assert np.allclose(_lab("ffffff", CVD["normal"]), [100, 0, 0], atol=0.05)
    assert np.allclose(_lab("000000", CVD["normal"]), [0, 0, 0], atol=1e-9)
    # sRGB red: L* 53.24, a* 80.09, b* 67.20
    assert np.allclose(_lab("ff0000", CVD["normal"]), [53.24, 80.09, 67.20], atol=0.1)
    # a deuteranope cannot tell this red from this green apart by hue: far closer than normal
    red_green = {k: np.linalg.norm(_lab("ff3b30", m) - _lab("3ddc4a", m)) for k, m in CVD.items()}
    assert red_green["deutan"] < 0.5 * red_green["normal"]


def test_uav_palette_is_disjoint_from_the_meaning_colours_for_colour_blind_readers_too():
    import colorsys

    uavs = _js_hexes("UAV_COLOURS")
    meanings = (
        _js_hexes("KIND_COLOURS")
        + _js_hexes("THREAT_COLOUR")
        + _js_hexes("REGION_COLOUR")
        + ["ffffff"]  # truth, reports, mask
    )
    assert len(uavs) >= 8 and len(meanings) == 6
    for u in uavs:  # cool hues only: the warm ones mean something
        rgb = [int(u[i : i + 2], 16) / 255 for i in (0, 2, 4)]
        assert 185 <= colorsys.rgb_to_hls(*rgb)[0] * 360 <= 335, u
        assert _lab(u, CVD["normal"])[0] >= 50, f"{u} too dark on the dark map"
    for name, m in CVD.items():
        for u in uavs:
            for c in meanings:
                d = np.linalg.norm(_lab(u, m) - _lab(c, m))
                assert d >= 15, (
                    f"UAV colour #{u} too close to meaning colour #{c} ({name}: {d:.1f})"
                )
        for a, b in [(a, b) for i, a in enumerate(uavs[:4]) for b in uavs[i + 1 : 4]]:
            d = np.linalg.norm(_lab(a, m) - _lab(b, m))
            assert d >= 15, f"UAV colours #{a} and #{b} too close ({name}: {d:.1f})"


# ------------------------------------------------------------------ compile time, apart
def test_kernel_time_measures_a_first_call_compile_and_nothing_after():
    from numba import njit

    from swarmsearch.runner import kernel_time

    @njit(cache=False)
    def fresh(x):  # a new dispatcher: its first call compiles
        return x * 2 + 1

    with kernel_time() as first:
        assert fresh(3) == 7
    with kernel_time() as second:
        assert fresh(4) == 9
    with kernel_time() as plain:
        sum(range(1000))
    assert first.ms > 1.0  # compiling even a tiny kernel takes milliseconds
    assert second.ms == 0.0 and plain.ms == 0.0


def test_compile_ms_recorded_per_decision_and_packed(run_dir):
    from numba import njit

    from swarmsearch.config import scenario_from_dict
    from swarmsearch.io import trace_arrays
    from swarmsearch.planners.base import Decision, Planner
    from tests.conftest import small_dict

    @njit(cache=False)
    def straight(n):
        return np.zeros(n, dtype=np.int64) + n // n - 1

    class Compiles(Planner):
        name = "compiles-once"

        def _plan(self, obs):
            acts = straight(self.model.n_uavs)  # compiles on the first decision only
            mid = self.model.n_actions // 2
            return Decision(actions=acts + mid)

    sc = scenario_from_dict(small_dict(steps=4))
    from swarmsearch.core.model import SearchModel

    pl = Compiles(SearchModel.from_scenario(sc))
    res = run_episode(sc, pl, seed=1)
    assert res.compile_ms is not None and res.compile_ms.shape == (4,)
    assert res.compile_ms[0] > 1.0 and (res.compile_ms[1:] == 0).all()
    assert (res.compile_ms <= res.plan_ms).all()
    assert res.summary()["compile_ms"] == pytest.approx(res.compile_ms.sum())
    tr = trace_arrays(res)
    assert np.array_equal(tr["compile_ms"], res.compile_ms)
    d = pack_run(tr, res.summary())
    assert d["compile_ms"][0] == pytest.approx(res.compile_ms[0], abs=1e-3)
    assert d["compile_ms"][1:] == [0.0, 0.0, 0.0]
