"""Pure aggregation over the store's flat rows: means with confidence intervals, paired tests.

Nothing here reads or writes files; every function takes DataFrames (the store's tables, see
:mod:`swarmsearch.experiments.rows`) and returns DataFrames.  The statistics:

* a mean's 95 % confidence interval is Student's t interval, mean ± t_{0.975, n-1} · s / √n
  (s the sample standard deviation, ddof = 1); NaN for n < 2, zero width when s = 0;
* planners are compared on the same episodes (common random numbers), so tests are paired:
  Wilcoxon's signed-rank test (two-sided; zero differences dropped, ``zero_method="wilcox"``;
  exact for small samples without ties, else the normal approximation), per scenario and metric
  over every pair of contestants, with Holm's step-down correction over the pairs of that family;
* time to find all targets is right-censored at the episode's length: an episode that did not
  find every target counts as T + 1 in the rank test (worst rank) and as +∞ in the median.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import stats as sps

LEVEL = 0.95


def mean_ci(
    values: Iterable[float], level: float = LEVEL
) -> tuple[int, float, float, float, float]:
    """Mean and Student-t confidence interval of a sample (NaNs dropped).

    Returns:
        (n, mean, std, ci_low, ci_high); std with ddof = 1.
    """
    x = np.asarray(list(values), dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return 0, math.nan, math.nan, math.nan, math.nan
    mean = float(x.mean())
    if n < 2:
        return n, mean, math.nan, math.nan, math.nan
    std = float(x.std(ddof=1))
    half = float(sps.t.ppf(0.5 + level / 2.0, n - 1)) * std / math.sqrt(n)
    return n, mean, std, mean - half, mean + half


def summary_frame(groups: Any, column: str, keys: list[str]) -> pd.DataFrame:
    """n, mean, std and the 95 % t CI of ``column`` per group of a pandas groupby."""
    rows = []
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        n, mean, std, lo, hi = mean_ci(g[column])
        rows.append({**dict(zip(keys, key, strict=True)), "n": n, "mean": mean, "std": std,
                     "ci_low": lo, "ci_high": hi})
    return pd.DataFrame(rows, columns=[*keys, "n", "mean", "std", "ci_low", "ci_high"])


def discovery(steps: pd.DataFrame, at_steps: Sequence[int] | None = None,
              column: str = "found") -> pd.DataFrame:
    """Mean targets found after each step per scenario and planner, with 95 % CIs.

    Args:
        steps: the steps table.
        at_steps: keep only these steps (the paper's 20, 40, ..., 180); default every step.
        column: ``found`` (declared; Tables 4-5, Figs 7, 9), ``detected`` (first true
            detections) or ``false_contacts``.

    Returns:
        Columns scenario, planner, step, n, mean, std, ci_low, ci_high (the t interval's
        lower end clipped at 0: counts are never negative).
    """
    df = steps
    if at_steps is not None:
        df = df[df["step"].isin(list(at_steps))]
    keys = ["scenario", "planner", "step"]
    out = summary_frame(df.groupby(keys, sort=True), column, keys)
    out["ci_low"] = out["ci_low"].clip(lower=0.0)  # a count is never negative
    return out


def paired_difference(steps: pd.DataFrame, a: str, b: str, planner: str, at: Sequence[int],
                      column: str = "found") -> pd.DataFrame:
    """Mean of the per-episode differences a - b of a steps-table count, with a 95 % t CI.

    Episodes are paired by index: two scenarios that share their world key (e.g. rules on and
    off) fly the same targets, reports and sensor draws in episode e, so the difference of the
    pair is the effect of what differs between the scenarios.  Only episodes present in both
    are used.

    Returns:
        Columns step, n, mean_a, mean_b, diff, std, ci_low, ci_high.
    """
    cols = ["step", "n", "mean_a", "mean_b", "diff", "std", "ci_low", "ci_high"]
    rows = []
    ga = steps[(steps["scenario"] == a) & (steps["planner"] == planner)]
    gb = steps[(steps["scenario"] == b) & (steps["planner"] == planner)]
    for s in at:
        va = ga[ga["step"] == s].set_index("episode")[column]
        vb = gb[gb["step"] == s].set_index("episode")[column]
        idx = va.index.intersection(vb.index)
        if not len(idx):
            continue
        d = va.loc[idx].to_numpy(dtype=float) - vb.loc[idx].to_numpy(dtype=float)
        n, mean, std, lo, hi = mean_ci(d)
        rows.append({"step": int(s), "n": n, "mean_a": float(va.loc[idx].mean()),
                     "mean_b": float(vb.loc[idx].mean()), "diff": mean, "std": std,
                     "ci_low": lo, "ci_high": hi})
    return pd.DataFrame(rows, columns=cols)


def area_under_curve(steps: pd.DataFrame, column: str = "found",
                     upto: int | None = None) -> pd.DataFrame:
    """Area under each episode's discovery curve: the count summed over steps 1..``upto``.

    In target-steps; divided by ``upto`` it is the mean count over those steps, and it equals
    sum over targets of (upto + 1 - the step it was counted), 0 for one never counted, so it
    rewards finding sooner as well as finding more (the whole curve in one number).

    Args:
        steps: the steps table (every step of each episode).
        column: ``found`` (declared) or ``detected`` (first detected).
        upto: the last step; default each episode's last.

    Returns:
        Columns scenario, planner, episode, steps (the number summed), area.

    Raises:
        ValueError: an episode lacks one of the steps 1..upto.
    """
    df = steps if upto is None else steps[steps["step"] <= upto]
    keys = ["scenario", "planner", "episode"]
    g = df[df["step"] >= 1].groupby(keys, sort=True)
    out = g.agg(steps=("step", "size"), last=("step", "max"), area=(column, "sum")).reset_index()
    want = out["last"] if upto is None else upto
    bad = (out["steps"] != want) | (out["last"] != want)
    if bad.any():
        r = out[bad].iloc[0]
        raise ValueError(f"area_under_curve: episode {int(r.episode)} of {r.planner} on "
                         f"{r.scenario} has {int(r.steps)} of the steps 1..{int(r['last'])}"
                         + (f" (wanted 1..{upto})" if upto is not None else ""))
    out["area"] = out["area"].astype(float)
    return out[[*keys, "steps", "area"]]


def planner_difference(table: pd.DataFrame, scenario: str, a: str, b: str,
                       value: str) -> dict[str, float]:
    """Paired difference a - b of two planners' per-episode ``value`` on one scenario.

    The planners fly the same episodes (common random numbers), so the difference is taken
    episode by episode on the episodes both have, with a Student-t 95 % interval (mean_ci).

    Args:
        table: one row per (scenario, planner, episode), e.g. the steps table at one step or
            :func:`area_under_curve`'s output.

    Returns:
        {n, mean_a, mean_b, diff, std, ci_low, ci_high}.
    """
    t = table[table["scenario"] == scenario]
    va = t[t["planner"] == a].set_index("episode")[value]
    vb = t[t["planner"] == b].set_index("episode")[value]
    idx = va.index.intersection(vb.index)
    xa = va.loc[idx].to_numpy(dtype=float)
    xb = vb.loc[idx].to_numpy(dtype=float)
    n, mean, std, lo, hi = mean_ci(xa - xb)
    return {"n": n, "mean_a": float(xa.mean()) if n else math.nan,
            "mean_b": float(xb.mean()) if n else math.nan, "diff": mean, "std": std,
            "ci_low": lo, "ci_high": hi}


def per_episode(episodes: pd.DataFrame, column: str) -> pd.DataFrame:
    """Mean, std and CI of an episodes-table column per scenario and planner."""
    keys = ["scenario", "planner"]
    return summary_frame(episodes.groupby(keys, sort=True), column, keys)


def time_to_all(episodes: pd.DataFrame) -> pd.DataFrame:
    """Time to find all targets per scenario and planner (censored at the episode length).

    Returns:
        Columns scenario, planner, n, all_found (fraction of episodes that found every target),
        median_steps (+inf when fewer than half did), mean_steps_found (mean over the episodes
        that found all; NaN if none), first_target_median (median step of the first target,
        +inf when fewer than half found one).
    """
    rows = []
    for (s, p), g in episodes.groupby(["scenario", "planner"], sort=True):
        t = censored(g["all_found_step"])
        f = censored(g["first_target_step"])
        ok = g["all_found_step"].to_numpy() >= 0
        d = censored(g["all_detected_step"]) if "all_detected_step" in g else np.zeros(0)
        rows.append({
            "scenario": s, "planner": p, "n": len(g),
            "all_found": float(ok.mean()) if len(g) else math.nan,
            "median_steps": float(np.median(t)) if len(t) else math.nan,
            "mean_steps_found": float(g["all_found_step"][ok].mean()) if ok.any() else math.nan,
            "first_target_median": float(np.median(f)) if len(f) else math.nan,
            "all_detected": float(np.isfinite(d).mean()) if len(d) else math.nan,
            "median_detect_steps": float(np.median(d)) if len(d) else math.nan,
        })
    return pd.DataFrame(rows, columns=["scenario", "planner", "n", "all_found", "median_steps",
                                       "mean_steps_found", "first_target_median",
                                       "all_detected", "median_detect_steps"])


def censored(steps: pd.Series | np.ndarray, at: float = math.inf) -> np.ndarray:
    """Step columns with -1 (never) replaced by ``at`` (+inf, or T + 1 for rank tests)."""
    a = np.asarray(steps, dtype=float)
    return np.where(a < 0, at, a)


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (NaNs stay NaN and do not count in the family)."""
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="mergesort")]
    running = 0.0
    for rank, idx in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[idx]))
        out[idx] = running
    return out


def wilcoxon_paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test of paired samples.

    Returns:
        (statistic, p); (0.0, 1.0) when every difference is zero; NaNs when n < 1.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    d = a - b
    if not np.any(d != 0):
        return 0.0, 1.0
    res = sps.wilcoxon(a, b, zero_method="wilcox", alternative="two-sided")
    return float(res.statistic), float(res.pvalue)


METRICS: dict[str, str] = {
    "found": "targets found at the last step",
    "time_to_all": "steps to find all targets (censored at T+1)",
}


def metric_values(g: pd.DataFrame, metric: str) -> pd.Series:
    """Per-episode values of a paired-test metric, indexed by episode."""
    if metric == "found":
        v = g["found"].astype(float)
    elif metric == "time_to_all":
        v = pd.Series(censored(g["all_found_step"], at=float(g["steps"].max()) + 1.0),
                      index=g.index)
    else:
        v = g[metric].astype(float)
    return pd.Series(v.to_numpy(), index=g["episode"].to_numpy())


def paired_tests(
    episodes: pd.DataFrame,
    planners: Sequence[str],
    metrics: Sequence[str] = ("found", "time_to_all"),
    alpha: float = 0.05,
) -> pd.DataFrame:
    """Wilcoxon signed-rank tests between every pair of ``planners`` on shared episodes.

    One family per (scenario, metric); Holm's correction within it.  Only episodes present for
    both planners are paired.

    Returns:
        Columns scenario, metric, a, b, n, mean_a, mean_b, mean_diff (a - b), median_diff,
        statistic, p, p_holm, significant (p_holm < alpha).
    """
    cols = ["scenario", "metric", "a", "b", "n", "mean_a", "mean_b", "mean_diff", "median_diff",
            "statistic", "p", "p_holm", "significant"]
    rows: list[dict] = []
    for s, gs in episodes.groupby("scenario", sort=True):
        present = [p for p in planners if p in set(gs["planner"])]
        for metric in metrics:
            fam: list[dict] = []
            vals = {p: metric_values(gs[gs["planner"] == p], metric) for p in present}
            for a, b in itertools.combinations(present, 2):
                common = vals[a].index.intersection(vals[b].index)
                va, vb = vals[a].loc[common].to_numpy(), vals[b].loc[common].to_numpy()
                stat, p = wilcoxon_paired(va, vb)
                d = va - vb
                fam.append({
                    "scenario": s, "metric": metric, "a": a, "b": b, "n": int(len(common)),
                    "mean_a": float(va.mean()) if len(va) else math.nan,
                    "mean_b": float(vb.mean()) if len(vb) else math.nan,
                    "mean_diff": float(d.mean()) if len(d) else math.nan,
                    "median_diff": float(np.median(d)) if len(d) else math.nan,
                    "statistic": stat, "p": p,
                })
            adj = holm([r["p"] for r in fam])
            for r, q in zip(fam, adj, strict=True):
                r["p_holm"] = float(q)
                r["significant"] = bool(np.isfinite(q) and q < alpha)
            rows += fam
    return pd.DataFrame(rows, columns=cols)


def convergence(conv: pd.DataFrame) -> pd.DataFrame:
    """Mean convergence curve (best fitness per optimiser iteration) per scenario and planner.

    Returns:
        Columns scenario, planner, iteration, n, mean, std, ci_low, ci_high.
    """
    keys = ["scenario", "planner", "iteration"]
    if conv.empty:
        return pd.DataFrame(columns=[*keys, "n", "mean", "std", "ci_low", "ci_high"])
    return summary_frame(conv.groupby(keys, sort=True), "fitness", keys)


def rules_pairs(scenarios: dict[str, dict]) -> list[tuple[str, str]]:
    """Pairs (rules off, rules on) of scenarios that differ only in ``association.enabled``
    (and their name, description, version).

    Args:
        scenarios: name -> resolved scenario dict (``run.json``'s ``scenarios``).
    """
    def core(d: dict) -> str:
        d = {k: v for k, v in d.items() if k not in ("name", "description", "version")}
        assoc = dict(d.get("association", {}))
        assoc.pop("enabled", None)
        d["association"] = assoc
        return repr(sorted((k, repr(v)) for k, v in d.items()))

    out = []
    names = list(scenarios)
    for a, b in itertools.permutations(names, 2):
        da, db = scenarios[a], scenarios[b]
        if (not da.get("association", {}).get("enabled", False)
                and db.get("association", {}).get("enabled", False)
                and core(da) == core(db)):
            out.append((a, b))
    return out


# ---------------------------------------------------------------------- time to detection
def kaplan_meier(times: ArrayLike, observed: ArrayLike, at: Iterable[int],
                 level: float = LEVEL) -> pd.DataFrame:
    """Kaplan-Meier estimate of the survival S(t) = P(time > t) at the steps ``at``.

    scipy's censored ECDF (:func:`scipy.stats.ecdf` on :class:`scipy.stats.CensoredData`):
    S(t) = prod over event times t_j <= t of (1 - d_j / n_j), d_j the events at t_j and n_j
    the subjects still at risk just before it (a subject censored at t_j is still at risk at
    t_j).  The pointwise interval is Greenwood's, on the log(-log) scale (it stays in [0, 1]).

    Args:
        times: per subject, its event step (``observed``) or the step it was last watched.
        observed: per subject, whether the event happened at ``times``.
        at: the steps to evaluate S at.

    Returns:
        Columns step, at_risk (subjects with time >= step), events (events at step),
        survival, ci_low, ci_high.  Empty sample -> NaN survival.
    """
    t = np.asarray(times, dtype=float)
    ev = np.asarray(observed, dtype=bool)
    steps = np.asarray(list(at), dtype=float)
    cols = ["step", "at_risk", "events", "survival", "ci_low", "ci_high"]
    at_risk = [(t >= s).sum() for s in steps]
    events = [((t == s) & ev).sum() for s in steps]
    if t.size == 0:
        nan = np.full(steps.size, math.nan)
        return pd.DataFrame(dict(zip(cols, [steps.astype(int), at_risk, events, nan, nan, nan],
                                     strict=True)))
    if not ev.any():  # nothing happened: S = 1 wherever anyone was watched
        surv = np.ones(steps.size)
        lo, hi = surv.copy(), surv.copy()
    else:
        res = sps.ecdf(sps.CensoredData(uncensored=t[ev], right=t[~ev]))
        surv = np.asarray(res.sf.evaluate(steps), dtype=float)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # undefined where S is 0 or 1
            ci = res.sf.confidence_interval(level, method="log-log")
            lo = np.asarray(ci.low.evaluate(steps), dtype=float)
            hi = np.asarray(ci.high.evaluate(steps), dtype=float)
        # Greenwood's interval is degenerate where S is 1 (nothing yet) or 0 (everything)
        lo = np.where(surv >= 1.0, 1.0, np.where(surv <= 0.0, 0.0, lo))
        hi = np.where(surv >= 1.0, 1.0, np.where(surv <= 0.0, 0.0, hi))
    return pd.DataFrame({"step": steps.astype(int), "at_risk": np.asarray(at_risk, dtype=int),
                         "events": np.asarray(events, dtype=int), "survival": surv,
                         "ci_low": lo, "ci_high": hi}, columns=cols)


def km_area(curve: pd.DataFrame, tau: int) -> float:
    """The area under a Kaplan-Meier step curve from 0 to ``tau``: the restricted mean time.

    ``curve`` must hold S at every integer step 0..tau (as :func:`kaplan_meier` returns with
    ``at = range(tau + 1)``); events happen at integer steps, so S is constant on [s, s + 1)
    and the area is the sum of S(s) over s = 0..tau-1.
    """
    s = curve.set_index("step")["survival"]
    return float(sum(float(s.loc[k]) for k in range(tau)))


def restricted_mean_time(times: Sequence[ArrayLike], horizon: int) -> np.ndarray:
    """Per episode, the mean over its targets of min(time, horizon).

    Args:
        times: per episode, its targets' event steps (-1: never within the episode).
        horizon: T, the episode's length: every target is watched until T, so a target not
            found by T is censored at T and contributes T.

    Returns:
        [E] restricted times (NaN for an episode with no target in the selection).  Their mean
        over episodes equals the area under the pooled Kaplan-Meier curve up to T when every
        episode holds the same number of targets (censoring happens only at T, so the KM
        estimate is the empirical survival); its Student-t interval over episodes keeps the
        targets of one episode together (they share the planner's path).
    """
    out = np.full(len(times), math.nan)
    for i, ts in enumerate(times):
        a = np.asarray(ts, dtype=float).reshape(-1)
        if a.size:
            out[i] = float(np.where(a < 0, horizon, np.minimum(a, horizon)).mean())
    return out
