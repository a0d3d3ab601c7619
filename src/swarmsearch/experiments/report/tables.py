"""The report's numbers: the store's rows -> every table of the report (pure, no I/O).

:func:`compute_tables` returns a :class:`ReportTables` of plain DataFrames; the report writes
each as CSV into ``tables/`` and :mod:`.prose` turns them into ``report.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ...config import CLASSES
from .. import paper as P
from .. import stats
from ..spec import SweepSpec

TOTALS: dict[str, str] = {
    "false_contacts": "false contacts",
    "duplicate_contacts": "duplicate contacts",
    "violations": "constraint violations (all)",
    "separation_violations": "separation violations",
    "comm_violations": "comm-range violations",
    "airspace_violations": "airspace violations",
    "uavs_lost": "UAVs lost",
    "steps_in_threat": "UAV-steps inside a threat",
    "path_km": "path length, all UAVs (km)",
    "evaluations_mean": "utility evaluations per decision",
    "plan_ms_mean": "planning time per decision (ms)",
    "plan_ms_max": "slowest decision (ms)",
}
"""Episode totals summarised per planner (mean ± std over episodes)."""


COUNTS: dict[str, str] = {"declared": "found", "detected": "detected"}
"""The two ways of counting a target as found, and their steps-table columns: at its first
declared true contact (``found``), or at its first true detection reading (``detected``)."""

EFFECT_STEPS: tuple[int, ...] = (40, 80, 120, 180)
"""Steps of the rules-effect table in report.md (every 20 steps in ``tables/rules_effect.csv``)."""

BOUND_STEPS: tuple[int, ...] = (40, 80, 120, 160, 200)
"""Steps of the bounds table (the oracle's curve)."""

COUNT_BOUND: dict[str, str] = {"declared": "oracle", "detected": "oracle-detect"}
"""Each count's own bound: ``oracle`` stays on a target until it is declared, so it bounds the
declared count; ``oracle-detect`` moves on at a target's first true detection, so it bounds the
first-detected count."""

CALIBRATION_STEPS: tuple[int, ...] = (1, 20, 40, 80, 120, 160, 200)
"""Steps of the calibration table in report.md (every step in ``tables/calibration.csv``)."""

KM_CLASSES: tuple[str, ...] = ("all", *CLASSES)
"""The target classes of the Kaplan-Meier tables: every target, then each class alone."""


def own_bound(spec: SweepSpec, scenario: str, count: str) -> str | None:
    """The bound planner of ``count`` in ``scenario`` (:data:`COUNT_BOUND`), None if absent."""
    b = COUNT_BOUND[count]
    return b if b in spec.planners_of(scenario) else None


def table_steps(steps: int) -> list[int]:
    """The steps of the discovery tables: the paper's 20..180 that fit, and the last step."""
    out = [s for s in P.TABLE_STEPS if s <= steps]
    if not out or out[-1] < steps:
        out.append(steps)
    return out


@dataclass
class ReportTables:
    """Every table of the report (all DataFrames are plain data, written as CSV)."""

    discovery: dict[str, pd.DataFrame]
    curves: pd.DataFrame
    fitness: pd.DataFrame
    time_to_all: pd.DataFrame
    totals: pd.DataFrame
    paired: pd.DataFrame
    convergence: pd.DataFrame
    rules: pd.DataFrame
    rules_tests: pd.DataFrame
    rules_pairs: list[tuple[str, str]] = field(default_factory=list)
    discovery_detected: dict[str, pd.DataFrame] = field(default_factory=dict)
    """Tables 4-5 analogues counting first true detections (``discovery`` counts declarations)."""
    curves_detected: pd.DataFrame = field(default_factory=pd.DataFrame)
    rules_effect: pd.DataFrame = field(default_factory=pd.DataFrame)
    """Rules on minus off, paired per episode, with 95 % CIs, per pair, planner, count, step."""
    bounds: pd.DataFrame = field(default_factory=pd.DataFrame)
    """The bound planners' curves at :data:`BOUND_STEPS`, both counts; ``own_bound`` marks the
    rows where the planner is that count's own bound (:data:`COUNT_BOUND`)."""
    rules_by_class: pd.DataFrame = field(default_factory=pd.DataFrame)
    """Rules on minus off at the last step per target class, paired, both counts."""
    km: pd.DataFrame = field(default_factory=pd.DataFrame)
    """Kaplan-Meier survival of the time to each count, per scenario, planner, count, class and
    step 0..T."""
    km_summary: pd.DataFrame = field(default_factory=pd.DataFrame)
    """Per scenario, planner, count and class: the restricted mean time (to T) with its 95 % CI,
    the KM median and the share never counted by T."""
    calibration: pd.DataFrame = field(default_factory=pd.DataFrame)
    """The map's mean log score of the true targets' cells per scenario, planner and step."""


def _ordered(df: pd.DataFrame, order: Sequence[str], key: str = "planner") -> pd.DataFrame:
    rank = {p: i for i, p in enumerate(order)}
    if df.empty:
        return df
    return df.assign(_r=df[key].map(lambda p: rank.get(p, len(rank)))).sort_values(
        ["scenario", "_r"] + [c for c in ("step", "iteration") if c in df.columns],
        kind="mergesort").drop(columns="_r").reset_index(drop=True)


def compute_tables(
    spec: SweepSpec,
    steps: pd.DataFrame,
    episodes: pd.DataFrame,
    conv: pd.DataFrame,
) -> ReportTables:
    """All the report's numbers from the store's rows (no I/O)."""
    order = spec.planners
    bound = {c.planner for c in spec.cells if c.bound}

    discovery = {name: _ordered(_discovery_table(steps, name, sc.steps, "found",
                                                 own_bound(spec, name, "declared")), order)
                 for name, sc in spec.scenarios.items()}
    discovery_detected = {
        name: _ordered(_discovery_table(steps, name, sc.steps, "detected",
                                        own_bound(spec, name, "detected")), order)
        for name, sc in spec.scenarios.items()}

    curves = _ordered(stats.discovery(steps), order)
    curves_detected = _ordered(stats.discovery(steps, column="detected"), order)

    fit = stats.per_episode(episodes, "fitness_mean")
    fit["paper_mean"] = [P.TABLE6.get(s, {}).get(p, (math.nan, math.nan))[0]
                         for s, p in zip(fit["scenario"], fit["planner"], strict=True)]
    fit["paper_std"] = [P.TABLE6.get(s, {}).get(p, (math.nan, math.nan))[1]
                        for s, p in zip(fit["scenario"], fit["planner"], strict=True)]
    fitness = _ordered(fit, order)

    tta = stats.time_to_all(episodes)
    for count, col, out_col in (("declared", "median_steps", "bound_median_steps"),
                                ("detected", "median_detect_steps", "bound_median_detect_steps")):
        med = {}
        for s, g in tta.groupby("scenario"):
            b = g[g["planner"] == COUNT_BOUND[count]]
            med[s] = float(b[col].iloc[0]) if len(b) else math.nan
        tta[out_col] = tta["scenario"].map(med)
    time_to_all = _ordered(tta, order)

    parts = []
    for col in TOTALS:
        t = stats.per_episode(episodes, col)[["scenario", "planner", "n", "mean", "std"]]
        parts.append(t.rename(columns={"mean": f"{col}_mean", "std": f"{col}_std"})
                     .set_index(["scenario", "planner", "n"]))
    totals = _ordered(pd.concat(parts, axis=1).reset_index(), order) if parts else pd.DataFrame()

    paired_parts = []
    for name in spec.scenarios:
        contestants = [p for p in spec.planners_of(name) if p not in bound]
        paired_parts.append(stats.paired_tests(episodes[episodes["scenario"] == name], contestants))
    paired = pd.concat(paired_parts, ignore_index=True) if paired_parts else pd.DataFrame()

    convergence = _ordered(stats.convergence(conv), order)

    pairs = stats.rules_pairs({n: sc.to_dict() for n, sc in spec.scenarios.items()})
    rules_rows, test_rows = [], []
    for off, on in pairs:
        common = [p for p in spec.planners_of(on) if p in spec.planners_of(off)]
        T = min(spec.scenarios[off].steps, spec.scenarios[on].steps)
        at = sorted({*range(20, T + 1, 20), *[s for s in (30, 40) if s <= T], T})
        for p in common:
            a = curves[(curves["scenario"] == off) & (curves["planner"] == p)].set_index("step")
            b = curves[(curves["scenario"] == on) & (curves["planner"] == p)].set_index("step")
            for s in at:
                if s not in a.index or s not in b.index:
                    continue
                rules_rows.append({
                    "off": off, "on": on, "planner": p, "step": s,
                    "mean_off": a.at[s, "mean"], "ci_off_low": a.at[s, "ci_low"],
                    "ci_off_high": a.at[s, "ci_high"],
                    "mean_on": b.at[s, "mean"], "ci_on_low": b.at[s, "ci_low"],
                    "ci_on_high": b.at[s, "ci_high"],
                    "diff": b.at[s, "mean"] - a.at[s, "mean"],
                    "paper_off": P.S3_POINTS.get(off, {}).get(s, math.nan)
                    if p == "ri-mac" else math.nan,
                    "paper_on": P.S3_POINTS.get(on, {}).get(s, math.nan)
                    if p == "ri-mac" else math.nan,
                })
        fam: list[dict[str, Any]] = []
        for metric in ("found", "time_to_all"):
            for p in common:
                ea = episodes[(episodes["scenario"] == off) & (episodes["planner"] == p)]
                eb = episodes[(episodes["scenario"] == on) & (episodes["planner"] == p)]
                va, vb = stats.metric_values(ea, metric), stats.metric_values(eb, metric)
                idx = va.index.intersection(vb.index)
                stat, pv = stats.wilcoxon_paired(vb.loc[idx].to_numpy(), va.loc[idx].to_numpy())
                fam.append({"off": off, "on": on, "planner": p, "metric": metric,
                            "n": int(len(idx)),
                            "mean_off": float(va.loc[idx].mean()) if len(idx) else math.nan,
                            "mean_on": float(vb.loc[idx].mean()) if len(idx) else math.nan,
                            "statistic": stat, "p": pv})
        adj = stats.holm([r["p"] for r in fam])
        for r, q in zip(fam, adj, strict=True):
            r["p_holm"] = float(q)
            r["significant"] = bool(np.isfinite(q) and q < 0.05)
        test_rows += fam
    rules = pd.DataFrame(rules_rows, columns=[
        "off", "on", "planner", "step", "mean_off", "ci_off_low", "ci_off_high", "mean_on",
        "ci_on_low", "ci_on_high", "diff", "paper_off", "paper_on"])
    rules_tests = pd.DataFrame(test_rows, columns=[
        "off", "on", "planner", "metric", "n", "mean_off", "mean_on", "statistic", "p",
        "p_holm", "significant"])
    effect_rows = []
    for off, on in pairs:
        T = min(spec.scenarios[off].steps, spec.scenarios[on].steps)
        at = sorted({*range(20, T + 1, 20), *[s for s in EFFECT_STEPS if s <= T], T})
        for p in [q for q in spec.planners_of(on) if q in spec.planners_of(off)]:
            for count, col in COUNTS.items():
                d = stats.paired_difference(steps, on, off, p, at, col)
                for r in d.itertuples():
                    effect_rows.append({
                        "off": off, "on": on, "planner": p, "count": count, "step": r.step,
                        "n": r.n, "mean_off": r.mean_b, "mean_on": r.mean_a, "diff": r.diff,
                        "ci_low": r.ci_low, "ci_high": r.ci_high})
    rules_effect = pd.DataFrame(effect_rows, columns=[
        "off", "on", "planner", "count", "step", "n", "mean_off", "mean_on", "diff", "ci_low",
        "ci_high"])

    class_rows = []
    for off, on in pairs:
        for p in [q for q in spec.planners_of(on) if q in spec.planners_of(off)]:
            ea = episodes[(episodes["scenario"] == on) & (episodes["planner"] == p)]
            eb = episodes[(episodes["scenario"] == off) & (episodes["planner"] == p)]
            ea, eb = ea.set_index("episode"), eb.set_index("episode")
            idx = ea.index.intersection(eb.index)
            for count, prefix in COUNTS.items():
                for c in CLASSES:
                    col = f"{prefix}_{c}"
                    if col not in ea or not len(idx):
                        continue
                    a = ea.loc[idx, col].to_numpy(dtype=float)
                    b = eb.loc[idx, col].to_numpy(dtype=float)
                    n, mean, _, lo, hi = stats.mean_ci(a - b)
                    class_rows.append({"off": off, "on": on, "planner": p, "count": count,
                                       "class": c, "n": n, "mean_on": float(a.mean()),
                                       "mean_off": float(b.mean()), "diff": mean,
                                       "ci_low": lo, "ci_high": hi})
    rules_by_class = pd.DataFrame(class_rows, columns=[
        "off", "on", "planner", "count", "class", "n", "mean_on", "mean_off", "diff", "ci_low",
        "ci_high"])

    bound_rows = []
    for name, sc in spec.scenarios.items():
        complete = P.S3_COMPLETE.get(name)
        extra = {complete} if complete is not None and complete <= sc.steps else set()
        at = sorted({s for s in BOUND_STEPS if s <= sc.steps} | {sc.steps} | extra)
        for p in [q for q in spec.planners_of(name) if q in bound]:
            for count, frame in (("declared", curves), ("detected", curves_detected)):
                g = frame[(frame["scenario"] == name) & (frame["planner"] == p)]
                g = g[g["step"].isin(at)]
                col = COUNTS[count]
                sel = steps[(steps["scenario"] == name) & (steps["planner"] == p)]
                for r in g.itertuples():
                    at_s = sel[sel["step"] == r.step][col].to_numpy()
                    bound_rows.append({
                        "scenario": name, "planner": p, "count": count, "step": int(r.step),
                        "n": int(r.n), "mean": r.mean, "ci_low": r.ci_low,
                        "ci_high": r.ci_high, "n_targets": sc.n_targets,
                        "all_by_step": float((at_s >= sc.n_targets).mean())
                        if len(at_s) else math.nan,
                        "own_bound": COUNT_BOUND[count] == p})
    bounds = pd.DataFrame(bound_rows, columns=[
        "scenario", "planner", "count", "step", "n", "mean", "ci_low", "ci_high", "n_targets",
        "all_by_step", "own_bound"])
    km, km_summary = _km_tables(spec, episodes)
    calibration = _calibration(steps)
    return ReportTables(discovery, curves, fitness, time_to_all, totals, paired, convergence,
                        rules, rules_tests, pairs, discovery_detected, curves_detected,
                        rules_effect, bounds, rules_by_class, _ordered(km, order),
                        _ordered(km_summary, order), _ordered(calibration, order))


KM_COLUMNS: dict[str, str] = {"declared": "first_found_step", "detected": "first_detected_step"}
"""The episodes-table column holding each target's step for each count (-1: never)."""


def _km_tables(spec: SweepSpec, episodes: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Kaplan-Meier curves and restricted mean times per scenario, planner, count and class.

    Each target of each episode is one subject: its time is the step of its first declaration
    (or detection), censored at the episode's end T when it never was.  Per class only when the
    store records ``target_class`` (stores written before it get the "all" rows only).
    """
    curve_cols = ["scenario", "planner", "count", "class", "step", "at_risk", "events",
                  "survival", "ci_low", "ci_high"]
    sum_cols = ["scenario", "planner", "count", "class", "horizon", "n_episodes", "n_targets",
                "rmst", "rmst_ci_low", "rmst_ci_high", "km_area", "median", "never"]
    curves, summary = [], []
    has_cls = ("target_class" in episodes
               and episodes["target_class"].map(lambda v: v is not None).all())
    for (s, p), g in episodes.groupby(["scenario", "planner"], sort=False):
        if s not in spec.scenarios:
            continue
        T = int(g["steps"].max())
        cls_lists = [np.asarray(v, dtype=np.int64) for v in g["target_class"]] if has_cls \
            else [None] * len(g)
        for count, col in KM_COLUMNS.items():
            firsts = [np.asarray(v, dtype=np.int64) for v in g[col]]
            for c in KM_CLASSES if has_cls else ("all",):
                sel = []
                for f, k in zip(firsts, cls_lists, strict=True):
                    sel.append(f if c == "all" or k is None else f[k == CLASSES.index(c)])
                times = np.concatenate(sel) if sel else np.zeros(0, dtype=np.int64)
                if not times.size:
                    continue
                observed = times >= 0
                t = np.where(observed, times, T)
                km = stats.kaplan_meier(t, observed, range(T + 1))
                km.insert(0, "class", c)
                km.insert(0, "count", count)
                km.insert(0, "planner", p)
                km.insert(0, "scenario", s)
                curves.append(km)
                per_ep = stats.restricted_mean_time(sel, T)
                n, mean, _, lo, hi = stats.mean_ci(per_ep)
                surv = km.set_index("step")["survival"]
                below = surv[surv <= 0.5]
                summary.append({
                    "scenario": s, "planner": p, "count": count, "class": c, "horizon": T,
                    "n_episodes": n, "n_targets": int(times.size), "rmst": mean,
                    "rmst_ci_low": lo, "rmst_ci_high": hi, "km_area": stats.km_area(km, T),
                    "median": float(below.index[0]) if len(below) else math.inf,
                    "never": float(surv.loc[T])})
    km_all = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame(columns=curve_cols)
    return km_all[curve_cols], pd.DataFrame(summary, columns=sum_cols)


def _calibration(steps: pd.DataFrame) -> pd.DataFrame:
    """Mean log score (targets' cells, and cells without a target) per scenario, planner, step.

    Columns scenario, planner, step, n, mean, std, ci_low, ci_high (of ``log_score``) and
    empty_mean (of ``log_score_empty``); n = 0 where the store did not record the scores.
    """
    keys = ["scenario", "planner", "step"]
    if "log_score" not in steps:
        return pd.DataFrame(columns=[*keys, "n", "mean", "std", "ci_low", "ci_high",
                                     "empty_mean"])
    groups = steps.groupby(keys, sort=True)
    out = stats.summary_frame(groups, "log_score", keys)  # no clipping: a log score is <= 0
    out["empty_mean"] = groups["log_score_empty"].mean().to_numpy()
    return out


def _discovery_table(steps: pd.DataFrame, name: str, n_steps: int, column: str,
                     bound: str | None = None) -> pd.DataFrame:
    """One scenario's discovery table (mean, CI at the table steps) with the paper's values and,
    with ``bound``, that bound planner's mean and CI at the same step (its own count's bound)."""
    at = table_steps(n_steps)
    d = stats.discovery(steps[steps["scenario"] == name], at, column=column)
    ptab = P.DISCOVERY_TABLES.get(name, (None, {}))[1]
    pv = []
    for p, s in zip(d["planner"], d["step"], strict=True):
        vals = ptab.get(p)
        pv.append(vals[P.TABLE_STEPS.index(s)] if vals and s in P.TABLE_STEPS else math.nan)
    d["paper"] = pv
    d["diff"] = d["mean"] - d["paper"]
    inside = (d["paper"] >= d["ci_low"]) & (d["paper"] <= d["ci_high"])
    d["paper_in_ci"] = inside.astype(object).where(d["paper"].notna(), None)
    b = d[d["planner"] == bound].set_index("step") if bound else d.iloc[0:0].set_index("step")
    d["bound_planner"] = bound if bound else None
    for k in ("mean", "ci_low", "ci_high"):
        d[f"bound_{k}"] = [float(b.at[s, k]) if s in b.index else math.nan for s in d["step"]]
    return d


def paper_match(tables: ReportTables) -> dict[str, tuple[float, int, int]]:
    """How close each count comes to the paper's Tables 4-5.

    Returns:
        count -> (mean |ours - paper| over the (scenario, planner, step) cells where the paper
        has a value, the number of those cells, how many hold the paper's value in our 95 % CI).
    """
    out = {}
    for count, d in _paper_cells(tables).items():
        out[count] = (float(np.abs(d["diff"]).mean()), int(len(d)),
                      int(d["paper_in_ci"].astype(bool).sum()))
    return out


def paper_match_by_step(tables: ReportTables) -> dict[int, dict[str, float]]:
    """Per step of Tables 4-5: count -> mean |ours - paper| over the planners and scenarios."""
    out: dict[int, dict[str, float]] = {}
    for count, d in _paper_cells(tables).items():
        for s, g in d.groupby("step"):
            out.setdefault(int(s), {})[count] = float(np.abs(g["diff"]).mean())
    return dict(sorted(out.items()))


def _paper_cells(tables: ReportTables) -> dict[str, pd.DataFrame]:
    out = {}
    for count, disc in (("declared", tables.discovery), ("detected", tables.discovery_detected)):
        parts = [d[np.isfinite(d["paper"])] for d in disc.values() if len(d)]
        parts = [d for d in parts if len(d)]
        if parts:
            out[count] = pd.concat(parts, ignore_index=True)
    return out
