"""`swarmsearch sensitivity`: factors and their refusal, the paired statistics against hand
values, Morris' elementary effects against SALib, common random numbers across levels, and the
command end to end (resumed after kill -9 to the uninterrupted CSV)."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from swarmsearch.cli import main
from swarmsearch.config import load_scenario
from swarmsearch.core.sim import Simulator
from swarmsearch.experiments import sensitivity as S

from .test_sweep import committed

BIN = Path(sys.executable).parent


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


# ---------------------------------------------------------------------- factors
def test_parse_factor_levels_ranges_and_lists():
    f = S.parse_factor("tpm.confirm_threshold=0.5,0.7")
    assert (f.key, f.levels, f.is_range) == ("tpm.confirm_threshold", (0.5, 0.7), False)
    f = S.parse_factor("formations.*.members.1.distance_km=[0.5,1.5],[2,3.5]")
    assert f.levels == ([0.5, 1.5], [2, 3.5])
    f = S.parse_factor("tpm.update=exclusive,independent")
    assert f.levels == ("exclusive", "independent")
    f = S.parse_factor("fleet.max_turn_deg=30:90")
    assert f.is_range and (f.low, f.high) == (30.0, 90.0)
    assert f.value(0.0) == 30.0 and f.value(1.0) == 90.0 and f.value(0.5) == 60.0
    assert S.parse_factor("fleet.turn_choices=3:7").value(1 / 3, integer=True) == 4
    c = S.parse_factor("tpm.prediction=headings,diffusion,paper")
    assert [c.value(u) for u in (0.0, 1 / 3, 2 / 3, 1.0)] == [
        "headings", "diffusion", "paper", "paper"]
    for bad, needle in [("tpm.tau1", "KEY=V1"), ("=1", "KEY=V1"), ("a.b=1,,2", "empty level"),
                        ("a.b=1,1", "given twice"), ("a.b=3:1", "LO < HI")]:
        with pytest.raises(S.SensitivityError, match=needle):
            S.parse_factor(bad)


def test_star_expands_over_every_entry_that_has_the_rest_of_the_path():
    d = load_scenario("paper-s3").to_dict()
    keys = S.expand_key(d, "formations.*.members.1.distance_km")
    assert keys == [f"formations.{i}.members.1.distance_km" for i in range(10)]
    assert S.expand_key(d, "formations.*.members.5.distance_km") == []
    assert S.expand_key(d, "tpm.tau1") == ["tpm.tau1"]


def test_bad_factors_exit_2_naming_factor_and_value_before_any_work(tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"
    base = ["sensitivity", "paper-s2", "-p", "greedy", "-n", "2", "--store", store,
            "--out", out]
    cases = {
        ("-f", "tpm.nope=1"): ["tpm.nope", "unknown key"],
        ("-f", "tpm.confirm_threshold=0.5,1.5"): ["tpm.confirm_threshold=1.5", "must be < 1"],
        ("-f", "fleet.turn_choices=1"): ["fleet.turn_choices=1", ">= 2"],
        ("-f", "tpm.confirm_threshold=0.2:0.8"): ["a range is for --design morris"],
        ("-f", "tpm=1"): ["--factor tpm", "is a table"],
        ("-f", "fleet.min_separation_km=40"): ["fleet.min_separation_km=40"],
        ("-f", "tpm.tau1=0.9", "-f", "tpm.tau1=0.8"): ["'tpm.tau1' is given twice"],
        ("-f", "tpm.tau1=0.9", "--at", "500"): ["--at", "500"],
        ("-f", "tpm.tau1=0.9", "--versus", "greedy"): ["--versus"],
        ("-f", "tpm.tau1=0.9", "--design", "morris"): ["tpm.tau1", "Morris needs"],
        ("-f", "tpm.tau1=0.9:1.5", "--design", "morris"): ["tpm.tau1=1.5"],
        ("-f", "formations.*.members.7.distance_km=[1,2]"): ["matches no entry"],
        ("-f", "tpm.tau1=0.9", "--planners", "nope"): ["'nope'"],
    }
    for extra, needles in cases.items():
        args = list(base)
        if "--planners" in extra:
            args[args.index("-p"):args.index("-p") + 2] = []
        r = invoke(*args, *extra)
        assert r.exit_code == 2, (extra, r.output)
        assert "Traceback" not in r.output
        for n in needles:
            assert n in r.output, (extra, r.output)
    r = invoke("sensitivity", "paper-s2", "paper-s1", "paper-s3", "-p", "greedy", "-n", "1",
               "-f", "tpm.tau1=0.9", "--store", store, "--out", out)
    assert r.exit_code == 2 and "at most two" in r.output
    assert not store.exists() and not out.exists()


# ---------------------------------------------------------------------- common random numbers
def test_every_level_flies_its_baseline_worlds():
    """A factor inside the world (the report noise) keeps the targets of episode e; without the
    pinned world streams its targets would be other draws."""
    base = load_scenario("paper-s2")
    d = S.build_design([base], ["greedy"], [S.parse_factor("prior.report_noise_km=0.3"),
                                            S.parse_factor("tpm.confirm_threshold=0.9,0.6")], 2)
    lvl = d.scenarios[("paper-s2", "f0l0")]
    assert lvl.name == "paper-s2+f0l0" and lvl.prior.report_noise_km == 0.3
    assert lvl.world_key() == base.world_key()
    assert d.scenarios[("paper-s2", "f1l0")] is base  # the scenario's own value
    for e in (0, 1, 2):
        a = Simulator(base, 11, e, record=False)
        b = Simulator(lvl, 11, e, record=False)
        np.testing.assert_array_equal(a.targets.xy, b.targets.xy)
        assert not np.allclose(a.reports, b.reports)  # the same draws, scaled noise
    unpinned = base.with_updates(**{"prior.report_noise_km": 0.3})
    assert not np.array_equal(Simulator(unpinned, 11, 0, record=False).targets.xy,
                              Simulator(base, 11, 0, record=False).targets.xy)


# ---------------------------------------------------------------------- statistics by hand
def _steps(rows: dict[tuple[str, str], dict[int, list[float]]]) -> pd.DataFrame:
    """A steps table: (scenario, planner) -> {step: per-episode counts (found = detected)}."""
    recs = []
    for (sc, pl), by_step in rows.items():
        for step, vals in by_step.items():
            for e, v in enumerate(vals):
                recs.append({"scenario": sc, "planner": pl, "episode": e, "step": step,
                             "found": v, "detected": v + 1})
    return pd.DataFrame(recs)


def test_oat_paired_difference_ci_and_holm_against_hand_values():
    base = load_scenario("paper-s2")
    d = S.build_design([base], ["greedy"], [S.parse_factor("tpm.confirm_threshold=0.5,0.7")],
                       4, at=[10])
    steps = _steps({
        ("paper-s2", "greedy"): {10: [1, 2, 0, 1]},
        ("paper-s2+f0l0", "greedy"): {10: [2, 3, 2, 1]},   # differences 1, 1, 2, 0
        ("paper-s2+f0l1", "greedy"): {10: [1, 2, 0, 2]},   # differences 0, 0, 0, 1
    })
    t = S.analyse(d, steps)
    assert set(t.columns) >= {"factor", "level", "planner", "count", "step", "mean", "diff",
                              "ci_lo", "ci_hi", "p"}
    r = t[(t["count"] == "declared") & (t["level"] == "0.5")].iloc[0]
    half = 3.182446305284263 * math.sqrt(2 / 3) / 2  # t_{.975,3} s / sqrt(4), s^2 = 2/3
    assert r["mean"] == pytest.approx(2.0) and r["diff"] == pytest.approx(1.0)
    assert (r["ci_lo"], r["ci_hi"]) == (pytest.approx(1 - half), pytest.approx(1 + half))
    # exact signed-rank p of (1, 1, 2) (zero dropped): 0.25; of (1): 1.0; Holm over the two
    assert r["p_raw"] == pytest.approx(0.25) and r["p"] == pytest.approx(0.5)
    r2 = t[(t["count"] == "declared") & (t["level"] == "0.7")].iloc[0]
    assert r2["diff"] == pytest.approx(0.25) and r2["p"] == pytest.approx(1.0)
    b = t[(t["count"] == "declared") & t["baseline"]].iloc[0]
    assert b["level"] == "0.9 (own)" and b["mean"] == pytest.approx(1.0) and b["diff"] == 0
    # the base's own values (1, 2, 0, 1) have the same s^2 = 2/3 as the first level's differences
    assert (b["mean_lo"], b["mean_hi"]) == (pytest.approx(1 - half), pytest.approx(1 + half))
    assert len(t) == 2 * 3  # two counts x (own + two levels)


def test_two_scenarios_give_the_paired_difference_and_versus_the_best_rival():
    s2, s1 = load_scenario("paper-s2"), load_scenario("paper-s1")
    d = S.build_design([s2, s1], ["ri-mac", "mac", "abc"], [S.parse_factor("tpm.tau1=0.99")],
                       3, at=[5], versus=["mac", "abc"])
    assert d.outcome_labels == ["paper-s2 - paper-s1", "paper-s2", "paper-s1"]
    v = {  # ri-mac, mac, abc per scenario (base, level)
        ("paper-s2", "ri-mac"): [3, 3, 3], ("paper-s2", "mac"): [1, 2, 3],
        ("paper-s2", "abc"): [2, 2, 1],
        ("paper-s1", "ri-mac"): [1, 1, 1], ("paper-s1", "mac"): [0, 0, 0],
        ("paper-s1", "abc"): [1, 0, 2],
        ("paper-s2+f0l0", "ri-mac"): [4, 4, 4], ("paper-s2+f0l0", "mac"): [0, 0, 0],
        ("paper-s2+f0l0", "abc"): [3, 3, 3],
        ("paper-s1+f0l0", "ri-mac"): [1, 1, 1], ("paper-s1+f0l0", "mac"): [1, 1, 1],
        ("paper-s1+f0l0", "abc"): [0, 0, 0],
    }
    t = S.analyse(d, _steps({k: {5: x} for k, x in v.items()}))
    t = t[t["count"] == "declared"]
    assert set(t["planner"]) == {"ri-mac"}  # the rivals are the reference, not rows
    g = t.set_index(["scenario", "baseline"])
    # paper-s2: the best rival at base is mac (2.0 against abc's 1.67): ri-mac - mac = (2, 1, 0);
    # at the level abc (3) is best: ri-mac - abc = (1, 1, 1), paired diff (-1, 0, 1)
    base2 = g.loc[("paper-s2", True)]
    assert base2["mean"] == pytest.approx(1.0) and base2["versus"] == "mac"
    lvl2 = g.loc[("paper-s2", False)]
    assert lvl2["versus"] == "abc" and lvl2["diff"] == pytest.approx(0.0)
    # the difference A - B per episode, then minus the best rival's A - B
    # base: ri-mac (2, 2, 2); mac (1, 2, 3); abc (1, 2, -1) -> best mac (2.0): (1, 0, -1)
    base_d = g.loc[("paper-s2 - paper-s1", True)]
    assert base_d["mean"] == pytest.approx(0.0) and base_d["versus"] == "mac"
    # level: ri-mac (3, 3, 3); mac (-1, -1, -1); abc (3, 3, 3) -> best abc: (0, 0, 0)
    lvl_d = g.loc[("paper-s2 - paper-s1", False)]
    assert lvl_d["mean"] == pytest.approx(0.0) and lvl_d["diff"] == pytest.approx(0.0)
    assert lvl_d["versus"] == "abc"


def test_elementary_effects_are_salibs_on_a_known_linear_outcome():
    """y = 3 x0 - 2 x1 (in the unit cube): every effect of x0 is 3, of x1 -2, of x2 0."""
    from SALib.analyze import morris as ma

    k, r = 3, 6
    unit = S.morris_sample(k, r, 4, seed=5)
    y = 3 * unit[:, 0] - 2 * unit[:, 1] + 0 * unit[:, 2]
    ee = S.elementary_effects(unit, y, k)
    np.testing.assert_allclose(ee, np.tile([3.0, -2.0, 0.0], (r, 1)), atol=1e-12)
    res = ma.analyze({"num_vars": k, "names": ["a", "b", "c"], "bounds": [[0, 1]] * 3},
                     unit, y, num_levels=4, print_to_console=False)
    np.testing.assert_allclose(ee.mean(axis=0), res["mu"], atol=1e-12)
    np.testing.assert_allclose(np.abs(ee).mean(axis=0), res["mu_star"], atol=1e-12)


def test_morris_design_maps_the_unit_grid_to_ranges_and_choices():
    d = S.build_design([load_scenario("paper-s2")], ["greedy"],
                       [S.parse_factor("tpm.confirm_threshold=0.5:0.8"),
                        S.parse_factor("fleet.turn_choices=3,5"),
                        S.parse_factor("tpm.update=exclusive,independent")],
                       2, design="morris", trajectories=3)
    assert d.unit is not None and d.unit.shape == (12, 3) and len(d.points) == 12
    for p, u in zip(d.points, d.unit, strict=True):
        sc = d.scenarios[("paper-s2", p.label)]
        assert sc.tpm.confirm_threshold == pytest.approx(0.5 + 0.3 * u[0])
        assert sc.fleet.turn_choices == (3 if u[1] < 0.5 else 5)
        assert sc.tpm.update == ("exclusive" if u[2] < 0.5 else "independent")
    again = S.build_design([load_scenario("paper-s2")], ["greedy"], d.factors, 2,
                           design="morris", trajectories=3)
    np.testing.assert_array_equal(again.unit, d.unit)  # seeded: a rerun resumes the same points


# ---------------------------------------------------------------------- end to end
ARGS = ["sensitivity", "paper-s2", "paper-s1", "-p", "greedy,random", "-n", "4",
        "--steps", "20", "--at", "10,20", "-f", "tpm.confirm_threshold=0.6,0.9",
        "-f", "fleet.max_turn_deg=90"]


def _csv(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "sensitivity.csv")


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run, from the library (what the CLI must reproduce)."""
    d = tmp_path_factory.mktemp("sens")
    res = S.run_sensitivity(["paper-s2", "paper-s1"], ["greedy", "random"],
                            ["tpm.confirm_threshold=0.6,0.9", "fleet.max_turn_deg=90"], 4,
                            d / "store", d / "out", steps=20, at=[10, 20], workers=1)
    assert res.computed == 3 * 2 * 2 * 4 and res.already == 0
    return d / "out"


@pytest.mark.slow
def test_library_outputs(reference):
    t = _csv(reference)
    # 3 outcome scenarios x 2 planners x 2 counts x 2 steps x (2 factors' own rows + 2 levels)
    assert len(t) == 3 * 2 * 2 * 2 * 4
    assert set(t["scenario"]) == {"paper-s2 - paper-s1", "paper-s2", "paper-s1"}
    assert set(t["count"]) == {"declared", "detected"}
    assert not t.duplicated(["scenario", "planner", "factor", "level", "count", "step"]).any()
    page = (reference / "sensitivity.md").read_text()
    assert "fleet.max_turn_deg" in page and "tornado" in page
    pngs = sorted((reference / "figures").glob("tornado_*.png"))
    assert [p.name for p in pngs] == ["tornado_declared_step10.png", "tornado_declared_step20.png",
                                      "tornado_detected_step10.png", "tornado_detected_step20.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


@pytest.mark.slow
def test_sigkill_then_resume_gives_the_uninterrupted_csv(reference, tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"
    p = subprocess.Popen([str(BIN / "swarmsearch"), *ARGS, "--store", str(store), "--out",
                          str(out), "-w", "2", "-q"], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300
        while committed(store) < 2 and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
    from swarmsearch.experiments import open_store

    st = open_store(store).status()
    assert not st.complete and st.n_done >= 2, "killed too late (or too early)"
    assert not (out / "sensitivity.csv").exists()
    r = invoke(*ARGS, "--store", store, "--out", out, "-w", "1")
    assert r.exit_code == 0, r.output
    assert f"({st.n_done} already stored)" in r.output
    pd.testing.assert_frame_equal(_csv(out), _csv(reference))
    r = invoke(*ARGS, "--store", store, "--out", out, "-w", "1")
    assert r.exit_code == 0 and "; 0 computed" in r.output
    pd.testing.assert_frame_equal(_csv(out), _csv(reference))


def test_a_combination_sets_every_key_of_a_level():
    f = S.parse_factor("tpm.confirm_threshold&fleet.max_turn_deg=[0.5,90],[0.7,60]")
    assert f.keys == ["tpm.confirm_threshold", "fleet.max_turn_deg"]
    d = S.build_design([load_scenario("paper-s3")], ["greedy"], [f], 2, at=[5])
    sc = d.scenarios[("paper-s3", "f0l0")]
    assert (sc.tpm.confirm_threshold, sc.fleet.max_turn_deg) == (0.5, 90.0)
    sc = d.scenarios[("paper-s3", "f0l1")]
    assert (sc.tpm.confirm_threshold, sc.fleet.max_turn_deg) == (0.7, 60.0)
    assert S.own_value(load_scenario("paper-s3").to_dict(), f) == [0.9, 45.0]
    with pytest.raises(S.SensitivityError, match="lists of 2 values"):
        S.parse_factor("tpm.confirm_threshold&fleet.max_turn_deg=0.5")
    with pytest.raises(S.SensitivityError, match="combination is for --design oat"):
        S.build_design([load_scenario("paper-s3")], ["greedy"],
                       [S.parse_factor("tpm.tau1&tpm.confirm_threshold=[0.9,0.5],[1,0.6]")],
                       2, design="morris")
