"""`swarmsearch report` on a hand-built store (numbers checked), and `reproduce` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from click.testing import CliRunner
from PIL import Image
from scipy import stats as sps

from swarmsearch.cli import main
from swarmsearch.config import CLASSES, load_scenario
from swarmsearch.experiments import open_for_sweep, open_store
from swarmsearch.experiments.reproduce import (
    REPORTING_SEED,
    TUNING_SEED,
    default_s3_planners,
    reproduce_planners,
    s3_planner,
)
from swarmsearch.experiments.rows import SCHEMAS, merge_columns
from swarmsearch.experiments.spec import Cell, SweepSpec
from swarmsearch.experiments.stats import holm

T = 40
NEVER = -1
FIRST: dict[tuple[str, str], list[list[int]]] = {
    ("paper-s1", "ri-mac"): [[5, 12, 30, NEVER], [8, 20, 25, 38], [NEVER] * 4, [15, 15, 39, NEVER]],
    ("paper-s1", "greedy"): [[10] + [NEVER] * 3, [22, 30, NEVER, NEVER], [NEVER] * 4,
                             [3, 18, 33, 40]],
    ("paper-s1", "random"): [[NEVER] * 4, [35] + [NEVER] * 3, [NEVER] * 4, [NEVER] * 4],
    ("paper-s1", "oracle"): [[2, 4, 6, 8]] * 4,
    ("paper-s2", "ri-mac"): [[5, 9, 14, 20], [6, 12, 18, 26], [30] + [NEVER] * 3,
                             [4, 10, 16, 22]],
    ("paper-s2", "greedy"): [[10, 25] + [NEVER] * 2, [22, 30, NEVER, NEVER], [NEVER] * 4,
                             [3, 18, 33, 40]],
    ("paper-s2", "random"): [[NEVER] * 4, [35] + [NEVER] * 3, [NEVER] * 4, [NEVER] * 4],
    ("paper-s2", "oracle"): [[2, 4, 6, 8]] * 4,
    ("paper-s2", "oracle-detect"): [[4, 6, 8, 10]] * 4,  # detections [1, 3, 5, 7]
}
"""Per (scenario, planner) and episode: the step each of the 4 targets was found (-1 never).
The detected count's bound, oracle-detect, is in paper-s2 only (paper-s1 lacks it)."""
BOUNDS = ("oracle", "oracle-detect")
CLS = [0, 1, 0, 1]
"""Targets in scenario order: surface, subsurface, surface, subsurface."""


def log_score_of(e: int, t: int) -> float:
    """The hand store's map log score after step t of episode e."""
    return -0.5 * (e + 1) - 0.01 * t
FITNESS = {"paper-s1": [0.30, 0.32, 0.34, 0.36], "paper-s2": [0.50, 0.55, 0.45, 0.60]}
"""Per-episode constant utility of ri-mac's decisions."""


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def found_at(first: list[int], t: int) -> int:
    return sum(1 for s in first if 0 <= s <= t)


LEAD = 3
"""A found target's first true detection comes LEAD steps before it is declared (step >= 1)."""


def detected_of(first: list[int]) -> list[int]:
    return [max(1, s - LEAD) if s >= 0 else NEVER for s in first]


def episode_columns(s: str, p: str, e: int, first: list[int]) -> dict[str, dict[str, list]]:
    fit = FITNESS[s][e] if p == "ri-mac" else math.nan
    steps = {"scenario": [s] * T, "planner": [p] * T, "episode": [e] * T,
             "step": list(range(1, T + 1)),
             "found": [found_at(first, t) for t in range(1, T + 1)],
             "detected": [found_at(detected_of(first), t) for t in range(1, T + 1)],
             "false_contacts": [t // 10 for t in range(1, T + 1)],
             "fitness": [fit] * T, "evaluations": [600 if p == "ri-mac" else 0] * T,
             "log_score": [log_score_of(e, t) for t in range(1, T + 1)],
             "log_score_empty": [-0.001 * (e + 1)] * T,
             "disagreement": [math.nan] * T, "staleness": [math.nan] * T}  # shared beliefs
    f = [x for x in first if x >= 0]
    row = {c: 0 for c in SCHEMAS["episodes"].names}
    row.update({
        "scenario": s, "planner": p, "episode": e, "seed": 0, "steps": T, "n_targets": 4,
        "found": len(f),
        # targets in scenario order: surface, subsurface, surface, subsurface
        **{f"{k}_{c}": sum(1 for x in first[i::2] if x >= 0)
           for k in ("found", "detected") for i, c in enumerate(CLASSES)},
        "first_found_step": first, "first_target_step": min(f) if f else -1,
        "all_found_step": max(first) if len(f) == 4 else -1,
        "detected": len(f), "first_detected_step": detected_of(first),
        "all_detected_step": max(detected_of(first)) if len(f) == 4 else -1,
        "false_contacts": 4, "path_km": 80.0, "min_separation_km": 0.1, "budget": 600,
        "horizon": 6, "evaluations_mean": 0.0, "fitness_mean": fit, "fitness_final": fit,
        "target_class": CLS, "violations": e, "plan_ms_mean": 1.0, "plan_ms_median": 1.0,
        "plan_ms_max": 2.0,
    })
    conv = {"scenario": [], "planner": [], "episode": [], "iteration": [], "fitness": [],
            "decisions": []}
    if p == "ri-mac":
        for i in range(3):
            for k, v in (("scenario", s), ("planner", p), ("episode", e), ("iteration", i),
                         ("fitness", 0.1 * i + 0.01 * e), ("decisions", T)):
                conv[k].append(v)
    return {"steps": steps, "episodes": {k: [v] for k, v in row.items()}, "convergence": conv}


def hand_spec() -> SweepSpec:
    scs = {n: load_scenario(n).with_updates(steps=T) for n in ("paper-s1", "paper-s2")}
    cells = tuple(Cell(s, p, 4, {}, p in BOUNDS) for (s, p) in FIRST)
    return SweepSpec(0, scs, cells)


def build_store(root: Path, skip: tuple[str, str, int] | None = None,
                drop: tuple[str, ...] = ()) -> Path:
    """The hand store; ``drop`` leaves columns out of its files (a store of an older version)."""
    schemas = {n: pa.schema([f for f in SCHEMAS[n] if f.name not in drop]) for n in SCHEMAS}
    with open_for_sweep(root, hand_spec()) as st:
        for (s, p), eps in FIRST.items():
            for e, first in enumerate(eps):
                if skip == (s, p, e):
                    continue
                cols = episode_columns(s, p, e, first)
                st.commit(f"{s}__{p}__e{e:06d}-{e:06d}",
                          {n: merge_columns([cols[n]], schemas[n]) for n in SCHEMAS})
    return root


@pytest.fixture(scope="module")
def hand_report(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("hand")
    store = build_store(d / "store")
    r = invoke("report", store, "--out", d / "out", "--no-examples")
    assert r.exit_code == 0, r.output
    return d / "out"


def test_discovery_tables_numbers_and_paper_values(hand_report):
    d = pd.read_csv(hand_report / "tables" / "discovery_paper-s1.csv")
    assert sorted(d.step.unique()) == [20, 40]
    for p in ("ri-mac", "greedy", "random", "oracle"):
        for t in (20, 40):
            vals = [found_at(f, t) for f in FIRST[("paper-s1", p)]]
            row = d[(d.planner == p) & (d.step == t)].iloc[0]
            assert row.n == 4 and row["mean"] == pytest.approx(np.mean(vals))
            s = np.std(vals, ddof=1)
            half = sps.t.ppf(0.975, 3) * s / 2
            assert row.ci_high == pytest.approx(np.mean(vals) + half)
            assert row.ci_low == pytest.approx(max(0.0, np.mean(vals) - half))
    rm = d[d.planner == "ri-mac"].set_index("step")
    assert rm.loc[20, "paper"] == 0.0369 and rm.loc[40, "paper"] == 0.2161  # Table 4
    assert rm.loc[20, "diff"] == pytest.approx(1.5 - 0.0369)
    assert d[d.planner == "greedy"].paper.isna().all()
    d2 = pd.read_csv(hand_report / "tables" / "discovery_paper-s2.csv").set_index(
        ["planner", "step"])
    assert d2.loc[("ri-mac", 40), "paper"] == 1.2171  # Table 5
    on20 = [found_at(f, 20) for f in FIRST[("paper-s2", "ri-mac")]]
    assert on20 == [4, 3, 0, 3]
    assert d2.loc[("ri-mac", 20), "mean"] == pytest.approx(np.mean(on20))


def test_fitness_time_to_all_totals(hand_report):
    f = pd.read_csv(hand_report / "tables" / "fitness.csv").set_index(["scenario", "planner"])
    assert f.loc[("paper-s1", "ri-mac"), "mean"] == pytest.approx(0.33)
    assert f.loc[("paper-s1", "ri-mac"), "std"] == pytest.approx(np.std(FITNESS["paper-s1"],
                                                                          ddof=1))
    assert f.loc[("paper-s2", "ri-mac"), "paper_mean"] == 0.5412
    assert f.loc[("paper-s2", "ri-mac"), "paper_std"] == 0.0034
    assert np.isnan(f.loc[("paper-s1", "greedy"), "mean"])
    t = pd.read_csv(hand_report / "tables" / "time_to_all.csv").set_index(
        ["scenario", "planner"])
    assert t.loc[("paper-s1", "ri-mac"), "all_found"] == 0.25
    assert t.loc[("paper-s1", "ri-mac"), "mean_steps_found"] == 38
    assert np.isinf(t.loc[("paper-s1", "ri-mac"), "median_steps"])
    assert t.loc[("paper-s2", "ri-mac"), "median_steps"] == 24.0  # [20, 22, 26, never]
    assert t.loc[("paper-s1", "oracle"), "median_steps"] == 8
    assert (t.bound_median_steps == 8).all()
    assert t.loc[("paper-s1", "greedy"), "first_target_median"] == 16.0  # [3, 10, 22, never]
    tot = pd.read_csv(hand_report / "tables" / "totals.csv").set_index(["scenario", "planner"])
    assert tot.loc[("paper-s1", "greedy"), "violations_mean"] == pytest.approx(1.5)
    assert tot.loc[("paper-s1", "greedy"), "false_contacts_mean"] == 4


def test_paired_tests_numbers(hand_report):
    pt = pd.read_csv(hand_report / "tables" / "paired_tests.csv")
    assert set(pt.a) | set(pt.b) == {"ri-mac", "greedy", "random"}  # the oracle is a bound
    fam = pt[(pt.scenario == "paper-s2") & (pt.metric == "found")].set_index(["a", "b"])
    final = {p: [sum(1 for x in f if x >= 0) for f in FIRST[("paper-s2", p)]]
             for p in ("ri-mac", "greedy", "random")}
    raw = {}
    for a, b in (("ri-mac", "greedy"), ("ri-mac", "random"), ("greedy", "random")):
        raw[(a, b)] = sps.wilcoxon(final[a], final[b], zero_method="wilcox").pvalue
        assert fam.loc[(a, b), "p"] == pytest.approx(raw[(a, b)])
        assert fam.loc[(a, b), "mean_diff"] == pytest.approx(np.mean(final[a]) - np.mean(final[b]))
    for key, q in zip(raw, holm(list(raw.values())), strict=True):
        assert fam.loc[key, "p_holm"] == pytest.approx(q)
    tt = pt[(pt.scenario == "paper-s2") & (pt.metric == "time_to_all")].set_index(["a", "b"])
    a = [20, 26, T + 1, 22]  # ri-mac, censored at T + 1
    b = [T + 1, T + 1, T + 1, 40]  # greedy
    assert tt.loc[("ri-mac", "greedy"), "p"] == pytest.approx(
        sps.wilcoxon(a, b, zero_method="wilcox").pvalue)


def test_detected_tables(hand_report):
    d = pd.read_csv(hand_report / "tables" / "discovery_detected_paper-s1.csv")
    for p in ("ri-mac", "greedy", "random", "oracle"):
        for t in (20, 40):
            vals = [found_at(detected_of(f), t) for f in FIRST[("paper-s1", p)]]
            row = d[(d.planner == p) & (d.step == t)].iloc[0]
            assert row["mean"] == pytest.approx(np.mean(vals))
    rm = d[d.planner == "ri-mac"].set_index("step")
    # ri-mac s1 detections [2, 9, 27, -], [5, 17, 22, 35], [-]*4, [12, 12, 36, -]
    assert rm.loc[20, "mean"] == pytest.approx((2 + 2 + 0 + 2) / 4)
    assert rm.loc[20, "paper"] == 0.0369
    c = pd.read_csv(hand_report / "tables" / "discovery_curves_detected.csv")
    assert len(c) == len(FIRST) * T
    t = pd.read_csv(hand_report / "tables" / "time_to_all.csv").set_index(
        ["scenario", "planner"])
    assert t.loc[("paper-s1", "oracle"), "median_detect_steps"] == 5  # 8 - LEAD
    assert t.loc[("paper-s1", "ri-mac"), "all_detected"] == 0.25


def test_rules_effect_is_paired(hand_report):
    e = pd.read_csv(hand_report / "tables" / "rules_effect.csv")
    assert set(e["count"]) == {"declared", "detected"}
    assert sorted(e.step.unique()) == [20, 40]
    for count, shift in (("declared", False), ("detected", True)):
        row = e[(e.planner == "ri-mac") & (e["count"] == count) & (e.step == 20)].iloc[0]
        conv = detected_of if shift else (lambda f: f)
        on = [found_at(conv(f), 20) for f in FIRST[("paper-s2", "ri-mac")]]
        off = [found_at(conv(f), 20) for f in FIRST[("paper-s1", "ri-mac")]]
        d = np.array(on) - np.array(off)
        half = sps.t.ppf(0.975, 3) * np.std(d, ddof=1) / 2
        assert row.n == 4 and row["diff"] == pytest.approx(d.mean())
        assert row.ci_low == pytest.approx(d.mean() - half)
        assert row.ci_high == pytest.approx(d.mean() + half)
        assert row.mean_on == pytest.approx(np.mean(on))
    # the oracle flies the same either way: zero effect, zero-width interval
    o = e[(e.planner == "oracle") & (e["count"] == "declared")]
    assert (o["diff"] == 0).all() and (o.ci_low == 0).all()
    c = pd.read_csv(hand_report / "tables" / "rules_by_class.csv").set_index(
        ["planner", "count", "class"])
    # ri-mac subsurface (targets 1 and 3) found by the end: on [2, 2, 0, 2], off [1, 2, 0, 1]
    d = np.array([2, 2, 0, 2]) - np.array([1, 2, 0, 1])
    row = c.loc[("ri-mac", "declared", "subsurface")]
    assert row["diff"] == pytest.approx(d.mean())
    assert row.ci_high == pytest.approx(d.mean() + sps.t.ppf(0.975, 3) * np.std(d, ddof=1) / 2)
    # surface: on [2, 2, 1, 2], off [2, 2, 0, 2]
    assert c.loc[("ri-mac", "declared", "surface"), "diff"] == pytest.approx(0.25)
    b = pd.read_csv(hand_report / "tables" / "bounds.csv")
    assert set(b.planner) == set(BOUNDS) and sorted(b.step.unique()) == [40]  # T = 40
    assert (b["mean"] == 4).all() and (b.all_by_step == 1.0).all()
    own = b[b.own_bound].set_index(["scenario", "count"])
    assert own.loc[("paper-s1", "declared"), "planner"] == "oracle"
    assert own.loc[("paper-s2", "declared"), "planner"] == "oracle"
    assert own.loc[("paper-s2", "detected"), "planner"] == "oracle-detect"
    assert ("paper-s1", "detected") not in own.index  # no oracle-detect in paper-s1


def test_rules_and_convergence(hand_report):
    r = pd.read_csv(hand_report / "tables" / "rules.csv")
    assert set(zip(r.off, r.on, strict=True)) == {("paper-s1", "paper-s2")}
    row = r[(r.planner == "ri-mac") & (r.step == 20)].iloc[0]
    assert row.mean_on == pytest.approx(2.5)  # [4, 3, 0, 3]
    assert row.mean_off == pytest.approx(1.5)  # [2, 2, 0, 2]
    assert row["diff"] == pytest.approx(1.0)
    assert sorted(r.step.unique()) == [20, 30, 40]
    rt = pd.read_csv(hand_report / "tables" / "rules_tests.csv")
    assert len(rt) == 2 * 4
    c = pd.read_csv(hand_report / "tables" / "convergence.csv")
    g = c[(c.scenario == "paper-s1") & (c.planner == "ri-mac")].sort_values("iteration")
    assert g["mean"].tolist() == pytest.approx([0.1 * i + 0.015 for i in range(3)])


def test_report_markdown_and_figures(hand_report):
    md = (hand_report / "report.md").read_text()
    for needle in ("Table 4 analogue", "Table 5 analogue", "Table 6 analogue",
                   "| ri-mac (declared) | 1.50 [", "| ri-mac (detected) | 1.50 [",
                   "| RI-MAC (paper) | 0.0369 | 0.2161 |",
                   "## The rules' effect: rules on minus off, paired",
                   "## Bounds: what a searcher that knows the targets achieves",
                   "count matches the paper's curves more closely",
                   "0.3300 ± 0.0258 (paper 0.3618 ± 0.0016)",
                   "## Paired significance tests", "## Time to find all targets",
                   "## Where we differ from the paper", "Fig. 8 analogue",
                   "figures/discovery_paper-s1.png", "figures/convergence_paper-s1.png",
                   "figures/rules_paper-s2_vs_paper-s1.png", "not in this store",
                   "The paper's value lies inside our 95% CI"):
        assert needle in md, needle
    assert "INCOMPLETE" not in md
    for name in ("discovery_paper-s1", "discovery_paper-s2", "convergence_paper-s1",
                 "rules_paper-s2_vs_paper-s1", "km_paper-s1", "calibration_paper-s2"):
        with Image.open(hand_report / "figures" / f"{name}.png") as im:
            assert im.format == "PNG" and im.size[0] > 400


def test_each_count_beside_its_own_bound(hand_report):
    # Tables 4-5: the declared table carries oracle's curve, the detected one oracle-detect's
    d2 = pd.read_csv(hand_report / "tables" / "discovery_detected_paper-s2.csv")
    row = d2[(d2.planner == "ri-mac") & (d2.step == 20)].iloc[0]
    assert row.bound_planner == "oracle-detect"
    assert row.bound_mean == 4  # oracle-detect detects at [1, 3, 5, 7] in every episode
    d1 = pd.read_csv(hand_report / "tables" / "discovery_detected_paper-s1.csv")
    assert d1.bound_planner.isna().all() and d1.bound_mean.isna().all()
    dec = pd.read_csv(hand_report / "tables" / "discovery_paper-s2.csv")
    row = dec[(dec.planner == "greedy") & (dec.step == 20)].iloc[0]
    assert row.bound_planner == "oracle" and row.bound_mean == 4  # oracle declares by step 8
    t = pd.read_csv(hand_report / "tables" / "time_to_all.csv").set_index(
        ["scenario", "planner"])
    assert t.loc[("paper-s2", "ri-mac"), "bound_median_steps"] == 8  # oracle, declared
    assert t.loc[("paper-s2", "ri-mac"), "bound_median_detect_steps"] == 7  # oracle-detect
    assert np.isnan(t.loc[("paper-s1", "ri-mac"), "bound_median_detect_steps"])
    md = (hand_report / "report.md").read_text()
    assert "| **bound, detected**: oracle-detect | 4.00 [4.00, 4.00] | 4.00 [4.00, 4.00] |" in md
    assert "| **bound, declared**: oracle | 4.00 [4.00, 4.00] | 4.00 [4.00, 4.00] |" in md
    assert ("No bound for the detected count in `paper-s1`: `oracle-detect` is not in this "
            "store") in md
    assert "| `paper-s1` | 40 | oracle | 4.00 [4.00, 4.00] of 4 | 100% | — (no `oracle-detect`)" \
        in md
    assert "| `paper-s2` | 40 | oracle | 4.00 [4.00, 4.00] of 4 | 100% | oracle-detect |" in md
    # the bounds are bands in the figures, not contestants, and never in the paired tests
    pt = pd.read_csv(hand_report / "tables" / "paired_tests.csv")
    assert not (set(pt.a) | set(pt.b)) & set(BOUNDS)


def test_kaplan_meier_and_restricted_mean_from_the_rows(hand_report):
    k = pd.read_csv(hand_report / "tables" / "km_summary.csv").set_index(
        ["scenario", "planner", "count", "class"])
    # ri-mac, paper-s1, declared: [5, 12, 30, -], [8, 20, 25, 38], [-]*4, [15, 15, 39, -];
    # a target never declared is censored at T = 40 and adds 40
    per_ep = [(5 + 12 + 30 + 40) / 4, (8 + 20 + 25 + 38) / 4, 40.0, (15 + 15 + 39 + 40) / 4]
    r = k.loc[("paper-s1", "ri-mac", "declared", "all")]
    assert r.rmst == pytest.approx(np.mean(per_ep)) == pytest.approx(27.9375)
    half = sps.t.ppf(0.975, 3) * np.std(per_ep, ddof=1) / 2
    assert r.rmst_ci_low == pytest.approx(27.9375 - half)
    assert r.km_area == pytest.approx(27.9375)  # no censoring before T: KM area = the mean
    # 10 of 16 declared; S <= 0.5 once 8 are: the 8th smallest is 30
    assert r["median"] == 30 and r.never == pytest.approx(6 / 16)
    # surface targets are 0 and 2: [5, 30], [8, 25], [-, -], [15, 39]
    s = k.loc[("paper-s1", "ri-mac", "declared", "surface")]
    assert s.rmst == pytest.approx(np.mean([17.5, 16.5, 40.0, 27.0]))
    sub = k.loc[("paper-s1", "ri-mac", "declared", "subsurface")]  # [12, -], [20, 38], -, [15, -]
    assert sub.rmst == pytest.approx(np.mean([26.0, 29.0, 40.0, 27.5]))
    # detections come LEAD steps earlier
    det = k.loc[("paper-s1", "ri-mac", "detected", "all")]
    assert det.rmst == pytest.approx(np.mean([(2 + 9 + 27 + 40) / 4, (5 + 17 + 22 + 35) / 4,
                                              40.0, (12 + 12 + 36 + 40) / 4]))
    c = pd.read_csv(hand_report / "tables" / "km.csv")
    g = c[(c.scenario == "paper-s1") & (c.planner == "ri-mac") & (c["count"] == "declared")
          & (c["class"] == "all")].set_index("step")
    assert list(g.index) == list(range(T + 1))
    assert g.loc[4, "survival"] == 1.0 and g.loc[5, "survival"] == pytest.approx(15 / 16)
    assert g.loc[15, "survival"] == pytest.approx(11 / 16) and g.loc[15, "events"] == 2
    assert g.loc[15, "at_risk"] == 13
    assert g.loc[40, "survival"] == pytest.approx(6 / 16)
    md = (hand_report / "report.md").read_text()
    assert "## Time to each count as a distribution (Kaplan-Meier)" in md
    assert "| ri-mac | declared | 27.9 [" in md and "median 30; never 38%" in md
    assert "figures/km_paper-s1.png" in md


def test_calibration_table_from_the_rows(hand_report):
    c = pd.read_csv(hand_report / "tables" / "calibration.csv").set_index(
        ["scenario", "planner", "step"])
    vals = [log_score_of(e, 10) for e in range(4)]  # -0.6, -1.1, -1.6, -2.1
    r = c.loc[("paper-s1", "ri-mac", 10)]
    assert r.n == 4 and r["mean"] == pytest.approx(-1.35)
    half = sps.t.ppf(0.975, 3) * np.std(vals, ddof=1) / 2
    assert r.ci_low == pytest.approx(-1.35 - half) and r.ci_high == pytest.approx(-1.35 + half)
    assert r.empty_mean == pytest.approx(-0.0025)
    md = (hand_report / "report.md").read_text()
    assert "## The belief's calibration: log score of the true targets' cells" in md
    assert "| ri-mac | -1.26 [" in md  # step 1: mean of -0.5 (e + 1) - 0.01
    assert "figures/calibration_paper-s1.png" in md


def test_old_store_without_the_new_columns(tmp_path, hand_report):
    """A store written before log_score and target_class: the report says so, no crash."""
    store = build_store(tmp_path / "store", drop=("log_score", "log_score_empty", "target_class"))
    r = invoke("report", store, "--out", tmp_path / "out", "--no-examples")
    assert r.exit_code == 0, r.output
    md = (tmp_path / "out" / "report.md").read_text()
    assert "does not record the map's log score" in md
    k = pd.read_csv(tmp_path / "out" / "tables" / "km_summary.csv")
    assert set(k["class"]) == {"all"}  # no per-class curves without target_class


def test_examples_rerun_is_checked_against_the_store(tmp_path):
    store = build_store(tmp_path / "store")
    r = invoke("report", store, "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    md = (tmp_path / "out" / "report.md").read_text()
    assert "do NOT match the stored rows" in md  # hand-made rows are not what greedy does
    assert (tmp_path / "out" / "figures" / "prior_paper-s1.png").exists()
    # rules on and off share a world but not the submarine layer (eq 4's c0(S)): two priors
    assert (tmp_path / "out" / "figures" / "prior_paper-s2.png").exists()
    assert (tmp_path / "out" / "figures" / "trajectories_paper-s1.png").exists()
    r = invoke("report", store, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "--force" in r.output
    assert invoke("report", store, "--out", tmp_path / "out", "--force").exit_code == 0


def test_incomplete_store_refused_unless_partial(tmp_path):
    store = build_store(tmp_path / "store", skip=("paper-s2", "greedy", 2))
    r = invoke("report", store, "--out", tmp_path / "out", "--no-examples")
    assert r.exit_code == 2 and "1 of 36 episodes missing" in r.output
    assert not (tmp_path / "out").exists()
    r = invoke("report", store, "--out", tmp_path / "out", "--no-examples", "--partial")
    assert r.exit_code == 0, r.output
    md = (tmp_path / "out" / "report.md").read_text()
    assert md.splitlines()[2].startswith("> **INCOMPLETE**")
    f = pd.read_csv(tmp_path / "out" / "tables" / "time_to_all.csv").set_index(
        ["scenario", "planner"])
    assert f.loc[("paper-s2", "greedy"), "n"] == 3
    r = invoke("report", tmp_path / "nothing", "--out", tmp_path / "o2")
    assert r.exit_code == 2 and "not a swarmsearch store" in r.output


@pytest.mark.slow
def test_reproduce_end_to_end_on_tiny_settings(tmp_path):
    out = tmp_path / "repro"
    args = ["reproduce", "--runs", "30", "--s3-runs", "4", "--steps", "30",
            "--planners", "greedy,random,oracle", "--workers", "2", "--out", out, "-q"]
    r = invoke(*args)
    assert r.exit_code == 0, r.output
    st = open_store(out / "store")
    status = st.status()
    p3 = s3_planner()
    assert status.complete
    assert status.expected == {
        **{(s, p): 30 for s in ("paper-s1", "paper-s2") for p in ("greedy", "random", "oracle")},
        **{(s, p): 4 for s in ("paper-s3", "paper-s3-norules") for p in default_s3_planners()},
    }
    assert default_s3_planners() == [p3, "lookahead", "oracle", "oracle-detect"]
    assert default_s3_planners(["greedy", "oracle"]) == ["greedy", "oracle"]
    steps = st.read_steps()
    episodes = st.read_episodes()
    d = pd.read_csv(out / "tables" / "discovery_paper-s1.csv")
    assert sorted(d.step.unique()) == [20, 30]
    for p in ("greedy", "random", "oracle"):
        direct = steps[(steps.scenario == "paper-s1") & (steps.planner == p) & (steps.step == 20)]
        row = d[(d.planner == p) & (d.step == 20)].iloc[0]
        assert row.n == 30 and row["mean"] == pytest.approx(direct.found.mean())
    t = pd.read_csv(out / "tables" / "time_to_all.csv").set_index(["scenario", "planner"])
    g = episodes[(episodes.scenario == "paper-s3") & (episodes.planner == p3)]
    assert t.loc[("paper-s3", p3), "all_found"] == pytest.approx((g.all_found_step >= 0).mean())
    figs = {p.name for p in (out / "figures").iterdir()}
    assert {"prior_paper-s1.png", "prior_paper-s3.png",
            "rules_paper-s2_vs_paper-s1.png", "rules_paper-s3_vs_paper-s3-norules.png"} <= figs
    for s in ("paper-s1", "paper-s2", "paper-s3", "paper-s3-norules"):
        assert f"trajectories_{s}.png" in figs and f"discovery_{s}.png" in figs
    md = (out / "report.md").read_text()
    assert "all reruns reproduce the stored rows exactly" in md
    assert "Scenario 3" in md and "paper 1.912" in md
    # the bound on scenario 3 and the paired rules effect, for every planner of each pair
    b = pd.read_csv(out / "tables" / "bounds.csv")
    assert {"paper-s3", "paper-s3-norules"} <= set(b.scenario)
    e = pd.read_csv(out / "tables" / "rules_effect.csv")
    assert set(e[e.on == "paper-s2"].planner) == {"greedy", "random", "oracle"}
    assert set(e[e.on == "paper-s3"].planner) == {p3, "lookahead", "oracle", "oracle-detect"}
    assert "`paper-s3`: by step" in md
    run = json.loads((out / "store" / "run.json").read_text())
    assert run["scenarios"]["paper-s3"]["steps"] == 30
    assert run["seed"] == REPORTING_SEED != TUNING_SEED  # reported on episodes never tuned on
    r = CliRunner().invoke(main, [str(a) for a in args[:-1]])
    assert r.exit_code == 0 and "0 episodes computed" in r.output


@pytest.mark.slow
def test_reproduce_uses_every_registered_planner(tmp_path):
    out = tmp_path / "all"
    r = invoke("reproduce", "--runs", "2", "--steps", "12", "--workers", "2", "--out", out)
    assert r.exit_code == 0, r.output
    run = json.loads((out / "store" / "run.json").read_text())
    s12 = [c["planner"] for c in run["cells"] if c["scenario"] == "paper-s1"]
    assert s12 == reproduce_planners()
    md = (out / "report.md").read_text()
    missing = [p for p in ("ri-mac", "mac", "abc", "pso") if p not in s12]
    if missing:
        assert "not registered" in r.output and "Not in this store" in md


def test_the_report_is_the_same_drawn_in_worker_processes(tmp_path):
    """write_report's figures and reruns in two worker processes give the files of one process,
    byte for byte (figures, tables, report.md), examples included."""
    from swarmsearch.experiments.report import write_report
    from swarmsearch.experiments.store import open_store

    store = open_store(build_store(tmp_path / "store"))
    one = write_report(store, tmp_path / "one", workers=1).parent
    two = write_report(store, tmp_path / "two", workers=2).parent
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    assert any(f.suffix == ".png" and f.name.startswith("trajectories") for f in files)
    assert sum(f.suffix == ".png" for f in files) >= 8
    for f in files:
        assert (one / f).read_bytes() == (two / f).read_bytes(), f
