"""Pure aggregation of sweep rows: confidence intervals, Holm, Wilcoxon, censoring, task plans."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from swarmsearch.config import load_scenario
from swarmsearch.experiments import stats
from swarmsearch.experiments.rows import mean_convergence
from swarmsearch.experiments.sweep import Task, auto_task_size, plan_tasks


def test_mean_ci_is_student_t():
    x = [1.0, 2.0, 4.0, 7.0]
    n, mean, std, lo, hi = stats.mean_ci(x)
    s = np.std(x, ddof=1)
    half = sps.t.ppf(0.975, 3) * s / 2.0
    assert n == 4 and mean == pytest.approx(3.5) and std == pytest.approx(s)
    assert (lo, hi) == (pytest.approx(3.5 - half), pytest.approx(3.5 + half))


def test_mean_ci_small_and_constant_samples():
    assert stats.mean_ci([])[0] == 0 and math.isnan(stats.mean_ci([])[1])
    n, mean, std, lo, hi = stats.mean_ci([2.0])
    assert (n, mean) == (1, 2.0) and math.isnan(lo) and math.isnan(hi)
    n, mean, std, lo, hi = stats.mean_ci([3.0, 3.0, 3.0, float("nan")])
    assert (n, mean, std, lo, hi) == (3, 3.0, 0.0, 3.0, 3.0)


def test_holm_step_down():
    adj = stats.holm([0.01, 0.04, 0.03, 0.005])
    # sorted 0.005*4=0.02, 0.01*3=0.03, 0.03*2=0.06, max(0.04*1, 0.06)=0.06
    assert adj.tolist() == pytest.approx([0.03, 0.06, 0.06, 0.02])
    adj = stats.holm([0.5, float("nan"), 0.9])
    assert adj[0] == pytest.approx(1.0) and math.isnan(adj[1]) and adj[2] == pytest.approx(1.0)
    assert stats.holm([]).size == 0


def test_wilcoxon_matches_scipy_and_handles_ties():
    a = np.array([3, 4, 2, 4, 3, 4, 1, 3, 4, 2], dtype=float)
    b = np.array([2, 3, 2, 1, 3, 2, 0, 1, 3, 3], dtype=float)
    stat, p = stats.wilcoxon_paired(a, b)
    ref = sps.wilcoxon(a, b, zero_method="wilcox")
    assert stat == pytest.approx(ref.statistic) and p == pytest.approx(ref.pvalue)
    assert stats.wilcoxon_paired(a, a) == (0.0, 1.0)
    assert all(math.isnan(v) for v in stats.wilcoxon_paired(np.array([]), np.array([])))


def _steps_frame() -> pd.DataFrame:
    rows = []
    found = {"g": [[0, 1, 1], [1, 1, 2], [0, 0, 2]], "r": [[0, 0, 0], [0, 0, 1], [0, 0, 0]]}
    for p, eps in found.items():
        for e, series in enumerate(eps):
            for t, f in enumerate(series, start=1):
                rows.append({"scenario": "s", "planner": p, "episode": e, "step": t, "found": f,
                             "false_contacts": 0, "fitness": np.nan, "evaluations": 0})
    return pd.DataFrame(rows)


def test_discovery_means_and_clipped_ci():
    d = stats.discovery(_steps_frame(), at_steps=[2, 3])
    g3 = d[(d.planner == "g") & (d.step == 3)].iloc[0]
    n, mean, std, lo, hi = stats.mean_ci([1, 2, 2])
    assert (g3.n, g3["mean"], g3.ci_low, g3.ci_high) == (3, mean, lo, hi)
    r3 = d[(d.planner == "r") & (d.step == 3)].iloc[0]
    assert r3["mean"] == pytest.approx(1 / 3) and r3.ci_low == 0.0  # t interval clipped at 0
    assert sorted(d.step.unique()) == [2, 3]


def _episodes_frame() -> pd.DataFrame:
    return pd.DataFrame({
        "scenario": ["s"] * 8,
        "planner": ["a"] * 4 + ["b"] * 4,
        "episode": [0, 1, 2, 3] * 2,
        "steps": [50] * 8,
        "found": [4, 3, 4, 2, 2, 1, 4, 1],
        "all_found_step": [10, -1, 30, -1, -1, -1, 20, -1],
        "first_target_step": [3, 5, 2, 9, 7, -1, 4, 8],
    })


def test_time_to_all_censoring():
    t = stats.time_to_all(_episodes_frame()).set_index("planner")
    assert t.loc["a", "all_found"] == 0.5
    assert t.loc["a", "median_steps"] == math.inf  # [10, 30, inf, inf] -> (30 + inf) / 2
    assert t.loc["a", "mean_steps_found"] == 20.0
    assert t.loc["a", "first_target_median"] == 4.0
    assert t.loc["b", "all_found"] == 0.25 and t.loc["b", "median_steps"] == math.inf
    assert t.loc["b", "first_target_median"] == 7.5  # [4, 7, 8, inf]


def test_paired_tests_match_scipy_with_holm():
    ep = _episodes_frame()
    extra = ep[ep.planner == "a"].assign(planner="c", found=[1, 1, 1, 0],
                                         all_found_step=[-1, -1, -1, -1])
    ep = pd.concat([ep, extra], ignore_index=True)
    pt = stats.paired_tests(ep, ["a", "b", "c"])
    assert len(pt) == 6 and set(pt.metric) == {"found", "time_to_all"}
    f = pt[pt.metric == "found"].set_index(["a", "b"])
    vals = {p: ep[ep.planner == p].sort_values("episode") for p in "abc"}
    raw = {}
    for a, b in (("a", "b"), ("a", "c"), ("b", "c")):
        raw[(a, b)] = sps.wilcoxon(vals[a].found, vals[b].found, zero_method="wilcox").pvalue
        assert f.loc[(a, b), "p"] == pytest.approx(raw[(a, b)])
        diff = vals[a].found.to_numpy() - vals[b].found.to_numpy()
        assert f.loc[(a, b), "mean_diff"] == pytest.approx(diff.mean())
    adj = stats.holm(list(raw.values()))
    for (key, q) in zip(raw, adj, strict=True):
        assert f.loc[key, "p_holm"] == pytest.approx(q)
    t = pt[(pt.metric == "time_to_all") & (pt.a == "a") & (pt.b == "b")].iloc[0]
    a_t = np.array([10, 51, 30, 51.0])  # censored at T + 1 = 51
    b_t = np.array([51, 51, 20, 51.0])
    assert t.p == pytest.approx(sps.wilcoxon(a_t, b_t, zero_method="wilcox").pvalue)
    assert t.mean_a == pytest.approx(a_t.mean())


def test_paired_tests_use_only_shared_episodes():
    ep = _episodes_frame()
    ep = ep[~((ep.planner == "b") & (ep.episode == 3))]
    pt = stats.paired_tests(ep, ["a", "b"], metrics=("found",))
    assert pt.iloc[0].n == 3


def test_convergence_means_and_padding():
    assert mean_convergence([]).size == 0
    m = mean_convergence([np.array([1.0, 2.0, 3.0]), np.array([2.0])])
    assert m.tolist() == [1.5, 2.0, 2.5]
    conv = pd.DataFrame({"scenario": "s", "planner": "p", "episode": [0, 0, 1, 1],
                         "iteration": [0, 1, 0, 1], "fitness": [1.0, 2.0, 3.0, 4.0],
                         "decisions": 5})
    c = stats.convergence(conv)
    assert c["mean"].tolist() == [2.0, 3.0] and c["n"].tolist() == [2, 2]
    assert stats.convergence(conv.iloc[:0]).empty


def test_rules_pairs_of_the_builtin_scenarios():
    scs = {n: load_scenario(n).to_dict()
           for n in ("paper-s1", "paper-s2", "paper-s3", "paper-s3-norules")}
    assert sorted(stats.rules_pairs(scs)) == [("paper-s1", "paper-s2"),
                                              ("paper-s3-norules", "paper-s3")]
    scs["paper-s2"]["steps"] = 10
    assert stats.rules_pairs(scs) == [("paper-s3-norules", "paper-s3")]


def test_plan_tasks_contiguous_balanced_round_robin():
    missing = {("s", "a"): [0, 1, 2, 3, 4, 5, 9], ("s", "b"): [2, 3]}
    tasks = plan_tasks(missing, 4)
    assert tasks[0] == Task("s", "a", (0, 1, 2)) and tasks[1] == Task("s", "b", (2, 3))
    eps = [e for t in tasks if t.planner == "a" for e in t.episodes]
    assert sorted(eps) == missing[("s", "a")] and len(set(eps)) == len(eps)
    assert all(len(t.episodes) <= 4 for t in tasks)
    for t in tasks:
        assert list(t.episodes) == list(range(t.episodes[0], t.episodes[-1] + 1))
    assert len({t.stem for t in tasks}) == len(tasks)
    assert auto_task_size(8000, 2) == 20 and auto_task_size(10, 2) == 1
    assert auto_task_size(0, 4) == 1


# ---------------------------------------------------------------------- Kaplan-Meier
KM_T = [2, 3, 3, 5, 6]
KM_OBS = [True, False, True, True, False]
"""A tiny censored sample: events at 2, 3 and 5; censored at 3 (with an event at 3) and 6."""


def test_kaplan_meier_by_hand():
    km = stats.kaplan_meier(KM_T, KM_OBS, range(8)).set_index("step")
    # S(2) = 1 - 1/5; at 3 four are at risk (the one censored at 3 still is), one event:
    # S(3) = 0.8 * 3/4; at 5 two at risk, one event: S(5) = 0.6 * 1/2
    assert km["survival"].tolist() == pytest.approx([1, 1, 0.8, 0.6, 0.6, 0.3, 0.3, 0.3])
    assert km.loc[3, "at_risk"] == 4 and km.loc[3, "events"] == 1
    assert km.loc[6, "at_risk"] == 1 and km.loc[6, "events"] == 0
    # Greenwood on the log(-log) scale at t = 3: v = sum d/(n(n-d)) / log(S)^2
    g = 1 / (5 * 4) + 1 / (4 * 3)
    v = g / math.log(0.6) ** 2
    z = sps.norm.ppf(0.975)
    lo, hi = 0.6 ** math.exp(z * math.sqrt(v)), 0.6 ** math.exp(-z * math.sqrt(v))
    assert (lo, hi) == pytest.approx((0.12572, 0.88176), abs=1e-4)
    assert km.loc[3, "ci_low"] == pytest.approx(lo) and km.loc[3, "ci_high"] == pytest.approx(hi)
    assert km.loc[0, "ci_low"] == km.loc[0, "ci_high"] == 1.0  # nothing yet: S = 1 exactly


def test_restricted_mean_by_hand():
    km = stats.kaplan_meier(KM_T, KM_OBS, range(7))
    # S is 1, 1, 0.8, 0.6, 0.6, 0.3 on [0,1), ..., [5,6)
    assert stats.km_area(km, 6) == pytest.approx(4.3)
    assert stats.km_area(km, 2) == pytest.approx(2.0)
    # per episode, min(t, T) averaged over its targets; -1 (never) counts T
    r = stats.restricted_mean_time([[2, -1], [3, 5], []], 6)
    assert r[:2].tolist() == [4.0, 4.0] and np.isnan(r[2])
    assert stats.restricted_mean_time([[9]], 6).tolist() == [6.0]  # beyond T counts T


def test_kaplan_meier_without_events_and_empty():
    km = stats.kaplan_meier([10, 10], [False, False], [0, 5, 10])
    assert km["survival"].tolist() == [1.0, 1.0, 1.0]
    assert stats.kaplan_meier([], [], [0, 1])["survival"].isna().all()


@given(st.lists(st.tuples(st.integers(1, 30), st.booleans()), min_size=1, max_size=40))
@settings(max_examples=40, deadline=None)
def test_km_with_censoring_only_at_the_end_is_the_empirical_survival(rows):
    """Every subject watched to T: KM = the share with time > t, its area = mean of min(t, T)."""
    T = 30
    times = [t if ev else T for t, ev in rows]
    obs = [ev for _, ev in rows]
    km = stats.kaplan_meier(times, obs, range(T + 1))
    a = np.array([t if o else T + 1 for t, o in zip(times, obs, strict=True)])
    for s in (0, 7, 15, 29, 30):
        assert km.set_index("step").loc[s, "survival"] == pytest.approx((a > s).mean())
    ep = [[t if o else -1] for t, o in zip(times, obs, strict=True)]
    assert stats.km_area(km, T) == pytest.approx(np.nanmean(stats.restricted_mean_time(ep, T)))


# ---------------------------------------------------------------------- calibration log score
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_belief_log_score_by_hand(backend):
    from functools import partial

    from swarmsearch.runner import LOG_SCORE_FLOOR
    from swarmsearch.runner import belief_log_score as score

    belief_log_score = partial(score, backend=backend)
    tpm = np.zeros((2, 2, 2))
    tpm[0] = [[0.1, 0.5], [0.2, 0.0]]
    tpm[1] = [[0.0, 0.3], [0.4, 0.0]]
    cells = np.array([[0, 1], [1, 1]])
    cls = np.array([0, 1])  # a surface target on (0, 1) at p = 0.5; a submarine on (1, 1) at 0
    targets, empty = belief_log_score(tpm, cells, cls)
    assert LOG_SCORE_FLOOR == 1e-6
    assert targets == pytest.approx((math.log(0.5) + math.log(1e-6)) / 2)  # sure and wrong
    # the six other (class, cell) pairs: log(1 - p)
    rest = [0.1, 0.2, 0.0, 0.0, 0.3, 0.4]
    assert empty == pytest.approx(np.mean([math.log(1 - p) for p in rest]))
    # a map sure of the truth scores 0 on both
    perfect = np.zeros((2, 2, 2))
    perfect[0, 0, 1] = perfect[1, 1, 1] = 1.0
    assert belief_log_score(perfect, cells, cls) == pytest.approx((0.0, 0.0))
    # two targets of one class on one cell: each counts; the cell is not an empty one
    t2, e2 = belief_log_score(perfect, np.array([[0, 1], [0, 1]]), np.array([0, 0]))
    assert t2 == 0.0 and e2 == pytest.approx(math.log(1e-6) / 7)
    # no targets: the target term is NaN
    t0, e0 = belief_log_score(tpm, np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64))
    assert math.isnan(t0) and e0 == pytest.approx(np.mean(np.log(1 - tpm)))


def test_compiled_log_score_adds_as_the_numpy_reference():
    """Random maps of the paper's shape, targets on random cells (some shared): the compiled
    score equals the NumPy one; bit for bit where NumPy's log is the C library's (as on x86-64
    without AVX-512), else to rounding."""
    from swarmsearch.runner import belief_log_score

    rng = np.random.default_rng(3)
    for trial in range(20):
        tpm = rng.random((2, 40, 40)) ** rng.uniform(1, 30)
        tpm[:, rng.integers(40), :] = 1.0  # floored cells
        k = int(rng.integers(0, 21))
        cells = rng.integers(0, 40, (k, 2))
        if k > 2:
            cells[1] = cells[0]
        cls = rng.integers(0, 2, k)
        fast = belief_log_score(tpm, cells, cls)
        ref = belief_log_score(tpm, cells, cls, backend="numpy")
        x = np.maximum(1.0 - tpm.ravel(), 1e-6)
        libm = all(np.log(v) == math.log(v) for v in x[:200])
        for a, b in zip(fast, ref, strict=True):
            if math.isnan(b):
                assert math.isnan(a), trial
            elif libm:
                assert a == b, trial
            else:
                assert a == pytest.approx(b, rel=1e-12, abs=1e-15), trial


def test_episode_rows_record_the_log_score_and_classes():
    from swarmsearch.config import load_scenario
    from swarmsearch.experiments.rows import episode_rows
    from swarmsearch.runner import run_episode

    res = run_episode(load_scenario("paper-s2"), "greedy", seed=3, episode=1, steps=12,
                      record=False)
    rows = episode_rows(res, "paper-s2")
    ls = np.array(rows["steps"]["log_score"])
    assert ls.shape == (12,) and np.all(np.isfinite(ls)) and np.all(ls <= 0)
    assert np.all(ls >= math.log(1e-6))
    assert rows["episodes"]["target_class"] == [res.sim.targets.cls.tolist()]
    assert sorted(set(rows["episodes"]["target_class"][0])) == [0, 1]
