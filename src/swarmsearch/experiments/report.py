"""``swarmsearch report``: the paper's tables and figures, and ours beside them, from a store.

Three layers:

* :func:`compute_tables`: pure, the store's rows -> every table of the report (DataFrames);
* :func:`render_markdown`: pure, tables + figure paths -> ``report.md`` text;
* :func:`write_report`: the I/O: reads the store, reruns one example episode per
  scenario × planner with the flight recorder (trajectory figures), draws the figures, writes
  ``report.md``, ``figures/*.png`` and ``tables/*.csv`` into the output directory.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..config import CLASSES, ScenarioError, builtin_names, load_scenario
from ..io import atomic_write_bytes
from . import paper as P
from . import stats
from .spec import SweepSpec, describe_plugin, safe_name
from .store import Store, StoreError, StoreStatus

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


# ---------------------------------------------------------------------- pure: tables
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
    """The bound planners' (oracle's) curves at :data:`BOUND_STEPS`, both counts."""
    rules_by_class: pd.DataFrame = field(default_factory=pd.DataFrame)
    """Rules on minus off at the last step per target class, paired, both counts."""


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

    discovery = {name: _ordered(_discovery_table(steps, name, sc.steps, "found"), order)
                 for name, sc in spec.scenarios.items()}
    discovery_detected = {
        name: _ordered(_discovery_table(steps, name, sc.steps, "detected"), order)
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
    bound_median = {}
    for s, g in tta.groupby("scenario"):
        b = g[g["planner"].isin(bound)]
        bound_median[s] = float(b["median_steps"].iloc[0]) if len(b) else math.nan
    tta["bound_median_steps"] = tta["scenario"].map(bound_median)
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
                        if len(at_s) else math.nan})
    bounds = pd.DataFrame(bound_rows, columns=[
        "scenario", "planner", "count", "step", "n", "mean", "ci_low", "ci_high", "n_targets",
        "all_by_step"])
    return ReportTables(discovery, curves, fitness, time_to_all, totals, paired, convergence,
                        rules, rules_tests, pairs, discovery_detected, curves_detected,
                        rules_effect, bounds, rules_by_class)


def _discovery_table(steps: pd.DataFrame, name: str, n_steps: int, column: str) -> pd.DataFrame:
    """One scenario's discovery table (mean, CI at the table steps) with the paper's values."""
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


# ---------------------------------------------------------------------- pure: markdown
def _f(x: Any, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "never" if x > 0 else "-inf"
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return str(int(x))
    return f"{float(x):.{nd}f}"


def _ci(mean: float, lo: float, hi: float, nd: int = 3) -> str:
    if not np.isfinite(lo):
        return _f(mean, nd)
    return f"{_f(mean, nd)} [{_f(lo, nd)}, {_f(hi, nd)}]"


def _steps_text(x: float, steps: int) -> str:
    if isinstance(x, float) and math.isnan(x):
        return "—"
    if not np.isfinite(x):
        return f"> {steps}"
    return f"{x:.0f}"


def rules_md_steps(steps: int) -> set[int]:
    """Steps of the rules-on/off table in report.md: the paper's 30 and 40, 100, and the end."""
    return {s for s in (30, 40, 100, 120, steps) if s <= steps}


def _p(p: float) -> str:
    """``p=0.073`` or ``p<0.001``."""
    if not np.isfinite(p):
        return "p=—"
    return f"p={p:.2g}" if p >= 0.001 else "p<0.001"


def md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] * len(headers)) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def match_statement(tables: ReportTables) -> str:
    """Which count comes closer to the paper's Tables 4-5 (computed, '' when nothing compares)."""
    m = paper_match(tables)
    if not m:
        return ""
    parts = [f"{c}: mean |ours − paper| = {v[0]:.2f}, paper inside our 95% CI in {v[2]} of {v[1]}"
             for c, v in m.items()]
    text = ("Against the paper's Tables 4-5 (every planner and step the paper reports): "
            + "; ".join(parts) + ".")
    if len(m) == 2:
        by_step = paper_match_by_step(tables)
        closer = {c: [s for s, v in by_step.items() if len(v) == 2 and v[c] < min(v.values())
                      + 1e-12 and v[c] < max(v.values())] for c in m}
        best = min(m, key=lambda c: m[c][0])
        other = "detected" if best == "declared" else "declared"
        text += (f" Over all cells the **{best}** count matches the paper's curves more closely "
                 f"than the {other} count.")
        steps_txt = [f"the {c} count at steps {', '.join(map(str, v))}"
                     for c, v in closer.items() if v]
        if steps_txt:
            text += " Step by step, the closer one is " + "; ".join(steps_txt) + "."
    return text


def effect_statements(tables: ReportTables) -> list[str]:
    """Plain lines on the rules' effect per pair and count: where the paired CI is above 0."""
    out = []
    e = tables.rules_effect
    for (off, on, count), g in e.groupby(["off", "on", "count"], sort=False):
        T = int(g["step"].max())
        shown = g[g["step"].isin([x for x in EFFECT_STEPS if x <= T] or [T])]
        pos, neg, none = [], [], []
        for p, gp in shown.groupby("planner", sort=False):
            up = [int(x) for x in gp[gp["ci_low"] > 0]["step"]]
            down = [int(x) for x in gp[gp["ci_high"] < 0]["step"]]
            if up:
                pos.append(f"{p} (steps {', '.join(map(str, up))})")
            if down:
                neg.append(f"{p} (steps {', '.join(map(str, down))})")
            if not up and not down:
                none.append(p)
        line = f"`{on}` − `{off}`, {count}: "
        bits = []
        if pos:
            bits.append("positive (95% CI above 0) for " + ", ".join(pos))
        if neg:
            bits.append("negative (95% CI below 0) for " + ", ".join(neg))
        if none:
            bits.append("not resolved at any shown step for " + ", ".join(none))
        if not pos:
            bits.append("no planner shows a positive effect of the rules")
        out.append(line + "; ".join(bits) + ".")
    return out


def bound_statements(spec: SweepSpec, tables: ReportTables) -> list[str]:
    """What the bound's curve means, in particular for the paper's 'all 20 by step 120'."""
    out = []
    b = tables.bounds
    for (name, p), g in b.groupby(["scenario", "planner"], sort=False):
        n_t = int(g["n_targets"].iloc[0])
        complete = P.S3_COMPLETE.get(name)
        step = complete if (g["step"] == complete).any() else int(g["step"].max())
        vals = {}
        for count in COUNTS:
            r = g[(g["count"] == count) & (g["step"] == step)]
            if len(r):
                vals[count] = (float(r["mean"].iloc[0]), float(r["all_by_step"].iloc[0]))
        if not vals:
            continue
        txt = "; ".join(f"{c} {m:.1f} of {n_t} (all {n_t} in {100 * a:.0f}% of episodes)"
                        for c, (m, a) in vals.items())
        line = f"`{name}`: by step {step} the bound (`{p}`) reaches {txt}."
        complete = P.S3_COMPLETE.get(name)
        if complete is not None and step == complete:
            reach = {c: m >= 0.95 * n_t for c, (m, _) in vals.items()}
            if not any(reach.values()):
                line += (f" The paper reports all {n_t} found by step {complete} "
                         f"({'with' if spec.scenarios[name].association.enabled else 'without'} "
                         "the rules); in this world even a searcher that knows where the "
                         "targets are averages only "
                         + " / ".join(f"{m:.1f} ({c})" for c, (m, _) in vals.items())
                         + f" of {n_t} by then, so that figure is out of reach for any planner "
                         "here.")
            else:
                ok = [c for c, r in reach.items() if r]
                line += (f" The paper's all {n_t} by step {complete} is within the bound's reach "
                         f"under the {' and '.join(ok)} count.")
        out.append(line)
    return out


@dataclass
class Examples:
    """What the example reruns produced (for the report's text)."""

    figures: dict[str, str] = field(default_factory=dict)
    """figure key -> relative path."""
    checked: list[tuple[str, str, bool]] = field(default_factory=list)
    """(scenario, planner, rerun matches the stored episode 0)."""
    skipped: list[str] = field(default_factory=list)


def _paper_rank(tab: Mapping[str, Sequence[float]], idx: int) -> list[str]:
    return sorted(tab, key=lambda p: -tab[p][idx])


def differences(spec: SweepSpec, tables: ReportTables, status: StoreStatus) -> list[str]:
    """Plain statements of where our numbers and set-up differ from the paper's."""
    out: list[str] = []
    paper_planners = list(P.PLANNER_LABELS)
    present = set(spec.planners)
    missing = [p for p in paper_planners if p not in present]
    if missing:
        out.append(
            "The paper's algorithms " + ", ".join(f"{P.PLANNER_LABELS[p]} (`{p}`)" for p in missing)
            + " are not in this store (not registered when the sweep ran), so their rows show "
            "only the paper's values."
        )
    fewer = []
    for name, want in P.PAPER_RUNS.items():
        have = sorted({c.runs for c in spec.cells if c.scenario == name})
        if have and min(have) < want:
            fewer.append(f"{name} {'/'.join(map(str, have))} (paper {want})")
    if fewer:
        out.append(
            "Fewer runs than the paper: " + ", ".join(fewer) + "; confidence intervals are "
            "correspondingly wider."
        )
    for name, (label, ptab) in P.DISCOVERY_TABLES.items():
        d = tables.discovery.get(name)
        if d is None:
            continue
        d = d[np.isfinite(d["paper"])]
        if d.empty:
            continue
        last = int(d["step"].max())
        idx = P.TABLE_STEPS.index(last)
        at = d[d["step"] == last]
        ours = ", ".join(
            f"{r.planner} {r.mean:.2f} (paper {r.paper:.2f})" for r in at.itertuples()
        )
        inside = int(d["paper_in_ci"].astype(bool).sum())
        out.append(
            f"{label} ({name}) at step {last}: {ours}. The paper's value lies inside our 95% CI "
            f"in {inside} of {len(d)} (planner, step) cells."
        )
        ours_rank = list(at.sort_values("mean", ascending=False)["planner"])
        paper_rank = [p for p in _paper_rank(ptab, idx) if p in ours_rank]
        if len(ours_rank) > 1:
            same = "the same as" if ours_rank == paper_rank else "unlike"
            out.append(
                f"Ranking at step {last} in {name}: ours {' > '.join(ours_rank)}, {same} the "
                f"paper's {' > '.join(paper_rank)}."
            )
    match = match_statement(tables)
    if match:
        out.append(match.replace("**", ""))
    f = tables.fitness
    orders = []
    for s in P.TABLE6:
        g = f[(f["scenario"] == s) & np.isfinite(f["paper_mean"]) & np.isfinite(f["mean"])]
        if len(g):
            ours = " > ".join(g.sort_values("mean", ascending=False)["planner"])
            paper = " > ".join(g.sort_values("paper_mean", ascending=False)["planner"])
            orders.append(f"{s}: ours {ours}, paper {paper}")
    if orders:
        out.append(
            "Table 6: our fitness is the utility J (eq 17) of the chosen plan averaged over an "
            "episode's decisions, with our normalisation of its terms; the paper's is 'the "
            "probability of finding the target' of its best plan, so only the order is "
            "comparable (" + "; ".join(orders) + ")."
        )
    for off, on in tables.rules_pairs:
        if on in P.S3_POINTS:
            r = tables.rules[(tables.rules["on"] == on) & (tables.rules["planner"] == "ri-mac")]
            src = "RI-MAC"
            if r.empty:
                planners = list(tables.rules[tables.rules["on"] == on]["planner"].unique())
                if not planners:
                    continue
                src = planners[0]
                r = tables.rules[(tables.rules["on"] == on) & (tables.rules["planner"] == src)]
            pts = []
            for step in (30, 40):
                row = r[r["step"] == step]
                if len(row):
                    pts.append(
                        f"step {step}: rules on {row['mean_on'].iloc[0]:.2f} (paper "
                        f"{P.S3_POINTS[on][step]:.3f}), off {row['mean_off'].iloc[0]:.2f} (paper "
                        f"{P.S3_POINTS[off][step]:.3f})"
                    )
            tta = tables.time_to_all
            med = {sc: tta[(tta["scenario"] == sc) & (tta["planner"] == r["planner"].iloc[0])]
                   for sc in (on, off)}
            comp = []
            for sc in (on, off):
                if len(med[sc]):
                    m = _steps_text(med[sc]["median_steps"].iloc[0], spec.scenarios[sc].steps)
                    comp.append(f"{sc} median {m} (paper ~{P.S3_COMPLETE[sc]})")
            note = "" if src == "RI-MAC" else f" (with `{src}`: RI-MAC is not in the store)"
            out.append(
                f"Scenario 3{note}: " + "; ".join(pts)
                + (". Steps to find all 20: " + "; ".join(comp) if comp else "") + "."
            )
    preds = sorted({sc.tpm.prediction for sc in spec.scenarios.values()})
    if preds != ["paper"]:
        out.append(
            f"TPM prediction: we use `{', '.join(preds)}` (a motion model matching the targets' "
            "speed) where the paper decays unsensed cells by τ₁ (eq 6); contacts are declared "
            "when a cell's posterior crosses a threshold and only then drive rules and threats "
            "(the paper is not explicit). See docs/model.md."
        )
    if any(sc.tpm.update == "exclusive" for sc in spec.scenarios.values()):
        out.append(
            "Bayes update: `exclusive` — eq 7 / 11 on the read cell, and the other cells of the "
            "block of `tpm.exclusion_cells` around it (3 x 3 by default) weighed as if the block "
            "held at most one target (a miss on a hot cell raises them: "
            "the target has likely moved); `tpm.update = \"independent\"` is the paper's cell-by-"
            "cell reading. See docs/model.md."
        )
    out.append(
        "The paper's 'iterations' in Tables 4-5 and Fig. 9 are read as simulation steps (one "
        "decision and one move of every UAV per step)."
    )
    rep = P.repeated_values()
    if rep:
        out.append(
            f"The paper's Table 5 PSO row repeats its Table 4 ABC row at steps "
            f"{', '.join(map(str, rep))} (identical to four decimals), which suggests a "
            "transcription error in the paper; we print both as published."
        )
    out.append(
        "Fig. 7's 'search performance' values (38.6, 36.2, ...) have no stated definition or "
        "unit, so they are not compared; our Fig. 7 analogue shows targets found against step."
    )
    for name, scn in spec.scenarios.items():
        if name in builtin_names():
            try:
                if load_scenario(name).digest() != scn.digest():
                    out.append(f"Scenario `{name}` in this store differs from the built-in of "
                               "that name (e.g. shorter episodes or --set overrides); its "
                               "comparison with the paper is indicative only.")
            except ScenarioError:
                continue
    if not status.complete:
        out.append(f"INCOMPLETE STORE: {status.n_missing} of {status.n_expected} episodes are "
                   "missing; every number here covers only the finished episodes.")
    return out


def render_markdown(
    spec: SweepSpec,
    run: Mapping[str, Any],
    store_path: str,
    status: StoreStatus,
    tables: ReportTables,
    figures: Mapping[str, str],
    examples: Examples,
) -> str:
    """The whole ``report.md``."""
    L: list[str] = []
    order = spec.planners
    bound = list(dict.fromkeys(c.planner for c in spec.cells if c.bound))
    L.append("# swarmsearch report")
    L.append("")
    if not status.complete:
        L.append(f"> **INCOMPLETE**: {status.n_missing} of {status.n_expected} episodes are "
                 f"missing ({status.describe_missing()}). Rerun the sweep command to finish.")
        L.append("")
    versions = run.get("versions", {})
    L.append(
        f"Monte Carlo comparison of multi-UAV search planners after {P.PAPER}. Store "
        f"`{store_path}` (configuration hash `{str(run.get('config_hash', ''))[:16]}`), root seed "
        f"{spec.seed}, {status.n_done} episodes, swarmsearch {versions.get('swarmsearch', '?')} "
        f"(numpy {versions.get('numpy', '?')}, Python {versions.get('python', '?')})."
    )
    L.append("")
    L.append(
        "Every planner flies the same episodes: episode *e* of a scenario draws its targets, "
        "prior reports and sensor readings from streams derived from (root seed, scenario, *e*) "
        "alone (common random numbers), so differences between planners are paired. Figures "
        "are in `figures/`, every table as CSV in `tables/`."
    )
    L.append("")
    L.append("## Set-up")
    L.append("")
    rows = []
    for name, sc in spec.scenarios.items():
        runs = sorted({c.runs for c in spec.cells if c.scenario == name})
        rows.append([f"`{name}`", sc.description or "—", str(sc.n_targets), str(sc.steps),
                     "on" if sc.association.enabled else "off",
                     f"{sc.tpm.prediction} / {sc.tpm.update}",
                     f"{sc.planning.budget} / {sc.planning.horizon}",
                     "/".join(map(str, runs)), ", ".join(spec.planners_of(name))])
    L.append(md_table(["scenario", "description", "targets", "steps", "rules",
                       "prediction / update", "budget / horizon", "runs", "planners"], rows))
    L.append("")
    if bound:
        L.append(f"`{'`, `'.join(bound)}` sees the true targets: it is a bound, never a "
                 "contestant, and is left out of the significance tests.")
        L.append("")
    plugins = {c.planner: describe_plugin(c.plugin) for c in spec.cells if c.plugin}
    if plugins:
        L.append("Planners from outside swarmsearch (docs/plugins.md): " + ", ".join(
            f"`{p}` ({w})" for p, w in plugins.items()) + ".")
        L.append("")
    missing = [p for p in P.PLANNER_LABELS if p not in order]
    if missing:
        L.append(f"Not in this store (not registered when it was swept): "
                 f"{', '.join(f'`{p}`' for p in missing)}.")
        L.append("")

    # ---- Tables 4-5
    L.append("## Targets found against step (Tables 4 and 5 analogues)")
    L.append("")
    L.append("Mean targets found after each step over the episodes, with 95% t confidence "
             "intervals, counted two ways: *declared* (a declared true contact: the cell's "
             "posterior crossed the confirmation threshold) and *detected* (the target's first "
             "true detection: a detection reading of its class on the cell it occupies). The "
             "paper's value (500 runs) is on the line below where it has one.")
    L.append("")
    for name, d in tables.discovery.items():
        label = P.DISCOVERY_TABLES.get(name, (None, None))[0]
        sc = spec.scenarios[name]
        at = table_steps(sc.steps)
        dd = tables.discovery_detected.get(name, d.iloc[0:0])
        title = f"### `{name}`" + (f" — {label} analogue" if label else "")
        L.append(title + f" ({sc.n_targets} targets)")
        L.append("")
        rows = []
        ptab = P.DISCOVERY_TABLES.get(name, (None, {}))[1]
        for p in [q for q in order if q in set(d["planner"])] + [
                q for q in ptab if q not in set(d["planner"])]:
            for count, frame in (("declared", d), ("detected", dd)):
                g = frame[frame["planner"] == p].set_index("step")
                if len(g):
                    rows.append([f"{p} ({count})",
                                 *[_ci(g.at[s, "mean"], g.at[s, "ci_low"], g.at[s, "ci_high"], 2)
                                   if s in g.index else "—" for s in at]])
            if p in ptab:
                rows.append([f"{P.PLANNER_LABELS[p]} (paper)",
                             *[f"{ptab[p][P.TABLE_STEPS.index(s)]:.4f}" if s in P.TABLE_STEPS
                               else "—" for s in at]])
        L.append(md_table(["planner (count)", *[f"step {s}" for s in at]], rows))
        L.append("")
        L.append(f"CSV: `tables/discovery_{safe_name(name)}.csv` (declared), "
                 f"`tables/discovery_detected_{safe_name(name)}.csv` (detected).")
        L.append("")
    match = match_statement(tables)
    if match:
        L.append(match)
        L.append("")

    # ---- Table 6
    L.append("## Fitness of the chosen plans (Table 6 analogue)")
    L.append("")
    L.append("Per episode, the mean utility J (eq 17) of the plans the planner chose; then mean ± "
             "std over episodes. Planners without a utility (lawnmower, random, ...) show —. The "
             "paper's values are its best-plan fitness; the scales differ (see below).")
    L.append("")
    f = tables.fitness
    names = list(spec.scenarios)
    rows = []
    for p in order + [q for q in P.PLANNER_LABELS if q not in order]:
        row = [p]
        for s in names:
            g = f[(f["scenario"] == s) & (f["planner"] == p)]
            ours = (f"{_f(g['mean'].iloc[0], 4)} ± {_f(g['std'].iloc[0], 4)}"
                    if len(g) and np.isfinite(g["mean"].iloc[0]) else "—")
            pv = P.TABLE6.get(s, {}).get(p)
            row.append(ours + (f" (paper {pv[0]:.4f} ± {pv[1]:.4f})" if pv else ""))
        rows.append(row)
    L.append(md_table(["planner", *[f"`{s}`" for s in names]], rows))
    L.append("")
    L.append("CSV: `tables/fitness.csv`.")
    L.append("")

    # ---- Figures
    L.append("## Figures")
    L.append("")
    for key, label in (("prior", "Prior map (Fig. 4 analogue)"),
                       ("traj", "Example trajectories, episode 0 (Figs 5-6 analogues)"),
                       ("disc", "Discovery curves with 95% CI bands (Fig. 7 analogue)"),
                       ("conv", "Fitness convergence (Fig. 8 analogue)"),
                       ("rules", "Rules on versus off (Fig. 9 analogue)")):
        figs = [(k, v) for k, v in figures.items() if k.startswith(key + ":")]
        L.append(f"### {label}")
        L.append("")
        if key == "conv" and not figs:
            L.append("No planner in this store returns convergence curves "
                     "(`Decision.convergence`), so there is no Fig. 8 analogue.")
            L.append("")
        if key == "rules" and not figs:
            L.append("This store has no pair of scenarios that differ only in the rules.")
            L.append("")
        if key == "traj" and examples.skipped:
            L.append("Not rerun: " + "; ".join(examples.skipped) + ".")
            L.append("")
        for k, v in figs:
            L.append(f"![{k.split(':', 1)[1]}]({v})")
            L.append("")
        if key == "traj" and examples.checked:
            bad = [f"{s} × {p}" for s, p, ok in examples.checked if not ok]
            L.append(
                "Each example is episode 0 rerun with the flight recorder; "
                + ("all reruns reproduce the stored rows exactly." if not bad else
                   f"the reruns of {', '.join(bad)} do NOT match the stored rows (the store was "
                   "made by other code).")
            )
            L.append("")
    if len(tables.rules):
        L.append("Rules on versus off at selected steps (mean targets found, 95% CI; every "
                 "20 steps in `tables/rules.csv`):")
        L.append("")
        rows = []
        for r in tables.rules.itertuples():
            T = min(spec.scenarios[r.on].steps, spec.scenarios[r.off].steps)
            if r.step not in rules_md_steps(T):
                continue
            rows.append([f"`{r.on}` vs `{r.off}`", r.planner, str(r.step),
                         _ci(r.mean_on, r.ci_on_low, r.ci_on_high, 2),
                         _ci(r.mean_off, r.ci_off_low, r.ci_off_high, 2), _f(r.diff, 2),
                         "—" if not np.isfinite(r.paper_on) else
                         f"{r.paper_on:.3f} / {r.paper_off:.3f}"])
        L.append(md_table(["pair", "planner", "step", "rules on", "rules off", "on − off",
                           "paper on / off"], rows))
        L.append("")
        if len(tables.rules_tests):
            rows = [[f"`{r.on}` vs `{r.off}`", r.planner, stats.METRICS[r.metric], str(r.n),
                     _f(r.mean_on, 2), _f(r.mean_off, 2), _f(r.p, 4), _f(r.p_holm, 4),
                     "yes" if r.significant else "no"]
                    for r in tables.rules_tests.itertuples()]
            L.append("Paired Wilcoxon signed-rank tests, rules on versus off on the same episodes "
                     "(the two scenarios share their worlds), Holm-corrected per pair:")
            L.append("")
            L.append(md_table(["pair", "planner", "metric", "n", "mean on", "mean off", "p",
                               "p (Holm)", "significant"], rows))
            L.append("")
        L.append("CSV: `tables/rules.csv`, `tables/rules_tests.csv`.")
        L.append("")

    # ---- the rules' effect, paired
    if len(tables.rules_effect):
        L.append("## The rules' effect: rules on minus off, paired")
        L.append("")
        L.append("Per episode, targets found with the rules on minus with them off on the same "
                 "world (the two scenarios share their targets, reports and sensor draws); mean "
                 "over the episodes with its 95% t CI. Both counts; every 20 steps in "
                 "`tables/rules_effect.csv`.")
        L.append("")
        rows = []
        eff = tables.rules_effect
        for (on, off, p, step), g in eff.groupby(["on", "off", "planner", "step"], sort=False):
            T = min(spec.scenarios[on].steps, spec.scenarios[off].steps)
            if step not in ({x for x in EFFECT_STEPS if x <= T} or {T}):
                continue
            row = [f"`{on}` − `{off}`", p, str(step), str(int(g["n"].iloc[0]))]
            for count in COUNTS:
                r = g[g["count"] == count]
                if not len(r):
                    row += ["—", "—"]
                    continue
                r = r.iloc[0]
                mark = " ↑" if r.ci_low > 0 else " ↓" if r.ci_high < 0 else ""
                row += [f"{_f(r.mean_on, 2)} / {_f(r.mean_off, 2)}",
                        _ci(r["diff"], r.ci_low, r.ci_high, 2) + mark]
            rows.append(row)
        L.append(md_table(["pair", "planner", "step", "n", "declared on / off",
                           "declared on − off [95% CI]", "detected on / off",
                           "detected on − off [95% CI]"], rows))
        L.append("")
        L.append("↑ / ↓: the 95% CI lies above / below 0.")
        L.append("")
        for line in effect_statements(tables):
            L.append(f"- {line}")
        L.append("")
        rbc = tables.rules_by_class
        if len(rbc):
            L.append("By target class at the end of the episode (rules on − off, paired):")
            L.append("")
            rows = []
            for (on, off, p), g in rbc.groupby(["on", "off", "planner"], sort=False):
                row = [f"`{on}` − `{off}`", p]
                for count in COUNTS:
                    for c in CLASSES:
                        r = g[(g["count"] == count) & (g["class"] == c)]
                        row.append(_ci(r["diff"].iloc[0], r["ci_low"].iloc[0],
                                       r["ci_high"].iloc[0], 2) if len(r) else "—")
                rows.append(row)
            L.append(md_table(["pair", "planner",
                               *[f"{count} {c}" for count in COUNTS for c in CLASSES]], rows))
            L.append("")
        L.append("CSV: `tables/rules_effect.csv`, `tables/rules_by_class.csv`.")
        L.append("")

    # ---- bounds
    if len(tables.bounds):
        L.append("## Bounds: what a searcher that knows the targets achieves")
        L.append("")
        L.append("The bound planner flies to the true targets (it still has to see them: the "
                 "sensor's pd = 0.89 and the confirmation threshold apply). Mean targets after "
                 "each step with 95% CIs, and the share of episodes with every target counted by "
                 "then.")
        L.append("")
        rows = []
        for (sc_name, p, step), g in tables.bounds.groupby(["scenario", "planner", "step"],
                                                           sort=False):
            row = [f"`{sc_name}`", p, str(step), str(int(g["n"].iloc[0]))]
            for count in COUNTS:
                r = g[g["count"] == count]
                if not len(r):
                    row += ["—", "—"]
                    continue
                r = r.iloc[0]
                row += [f"{_ci(r['mean'], r.ci_low, r.ci_high, 2)} of {int(r.n_targets)}",
                        f"{100 * r.all_by_step:.0f}%"]
            rows.append(row)
        L.append(md_table(["scenario", "planner", "step", "n", "declared [95% CI]",
                           "all declared", "detected [95% CI]", "all detected"], rows))
        L.append("")
        for line in bound_statements(spec, tables):
            L.append(f"- {line}")
        L.append("")
        L.append("CSV: `tables/bounds.csv`.")
        L.append("")

    # ---- paired tests
    L.append("## Paired significance tests between planners")
    L.append("")
    L.append("Wilcoxon signed-rank tests (two-sided) on the same episodes, one family per scenario "
             "and metric with Holm's correction; Δ = a − b. For time to find all targets an "
             "episode that did not find them all counts as T + 1 (worst rank).")
    L.append("")
    pt = tables.paired
    if pt.empty:
        L.append("Fewer than two contestants per scenario: no tests.")
        L.append("")
    else:
        L.append("Each cell: mean difference Δ = row − column over the shared episodes and the "
                 "Holm-adjusted p; **bold** when p (Holm) < 0.05. Raw p, statistics and medians "
                 "are in the CSV.")
        L.append("")
        for (s, metric), fam in pt.groupby(["scenario", "metric"], sort=False):
            names = list(dict.fromkeys([*fam["a"], *fam["b"]]))
            cell = {(r.a, r.b): r for r in fam.itertuples()}
            n = int(fam["n"].min())
            L.append(f"`{s}`, {stats.METRICS[metric]} (n = {n} paired episodes):")
            L.append("")
            rows = []
            for i, a in enumerate(names[:-1]):
                row = [f"**{a}**"]
                for b in names[1:]:
                    r = cell.get((a, b))
                    if r is None or names.index(b) <= i:
                        row.append("")
                        continue
                    txt = f"{r.mean_diff:+.2f} ({_p(r.p_holm)})"
                    row.append(f"**{txt}**" if r.significant else txt)
                rows.append(row)
            L.append(md_table(["row − column", *names[1:]], rows))
            L.append("")
    L.append("CSV: `tables/paired_tests.csv`.")
    L.append("")

    # ---- time to all
    L.append("## Time to find all targets")
    L.append("")
    L.append("Steps until every target of the episode was found. The median counts an episode "
             "that never found them all as never (> T); the mean is over the episodes that did."
             + (f" The bound (`{bound[0]}`) knows where the targets are." if bound else ""))
    L.append("")
    rows = []
    for r in tables.time_to_all.itertuples():
        T = spec.scenarios[r.scenario].steps
        rows.append([f"`{r.scenario}`", r.planner, str(r.n), f"{100 * r.all_found:.0f}%",
                     _steps_text(r.median_steps, T), _f(r.mean_steps_found, 1),
                     _steps_text(r.first_target_median, T),
                     _steps_text(r.bound_median_steps, T) if bound else "—"])
    L.append(md_table(["scenario", "planner", "n", "all found", "median steps",
                       "mean steps (when all found)", "first target (median)",
                       "bound median"], rows))
    L.append("")
    L.append("CSV: `tables/time_to_all.csv`.")
    L.append("")

    # ---- totals
    L.append("## False contacts, violations, threat exposure and planning time")
    L.append("")
    L.append("Mean ± std over episodes. Planning time is wall-clock on the machine that ran the "
             "sweep (it depends on the load and is left out of the store's identity checks).")
    L.append("")
    keys = ["false_contacts", "violations", "uavs_lost", "steps_in_threat", "path_km",
            "evaluations_mean", "plan_ms_mean"]
    rows = []
    for r in tables.totals.to_dict("records"):
        rows.append([f"`{r['scenario']}`", r["planner"],
                     *[f"{_f(r[k + '_mean'], 2)} ± {_f(r[k + '_std'], 2)}" for k in keys]])
    L.append(md_table(["scenario", "planner", *[TOTALS[k] for k in keys]], rows))
    L.append("")
    L.append("CSV (with every violation kind and duplicate contacts): `tables/totals.csv`.")
    L.append("")

    # ---- differences
    L.append("## Where we differ from the paper")
    L.append("")
    for line in differences(spec, tables, status):
        L.append(f"- {line}")
    L.append("")

    # ---- method
    L.append("## Definitions and statistics")
    L.append("")
    L.append(
        "- *Targets found after step t* (declared): targets with a declared true contact by the "
        "end of step t (a contact within one cell of an unfound target of its class).\n"
        "- *Targets detected after step t*: targets that got a detection reading of their class "
        "on the cell they occupied, from any UAV, by the end of step t (a declaration counts as "
        "a detection, so detected ≥ declared).\n"
        "- *Rules effect*: the per-episode difference rules on − off on paired episodes, its "
        "mean and Student's t 95% CI.\n"
        "- *95% CI*: Student's t interval of the mean over episodes.\n"
        "- *Paired tests*: Wilcoxon signed-rank, two-sided, zero differences dropped; Holm "
        "step-down correction within each (scenario, metric) family.\n"
        "- *Fitness*: utility J of the plan chosen at each decision (eq 17), averaged over the "
        "decisions of an episode. Convergence: best J after each optimiser iteration, averaged "
        "over decisions, then episodes.\n"
        f"- Classes: {', '.join(CLASSES)}; time to find all targets is right-censored at T."
    )
    L.append("")
    groups: dict[tuple[tuple[str, ...], int], list[str]] = {}
    for name in spec.scenarios:
        cells = [c for c in spec.cells if c.scenario == name]
        group = (tuple(c.planner for c in cells), max(c.runs for c in cells))
        groups.setdefault(group, []).append(name)
    cmds = [f"`swarmsearch sweep {' '.join(names)} --planners {','.join(ps)} --runs {n} "
            f"--seed {spec.seed} --store DIR`" for (ps, n), names in groups.items()]
    L.append(
        "The store's `run.json` holds everything that determines these numbers (root seed, the "
        "resolved scenarios with any --steps/--set overrides, planner parameters, versions). "
        "The same episodes come from " + " and ".join(cmds)
        + (" (`swarmsearch reproduce` puts these into one store)" if len(cmds) > 1 else "")
        + "; then `swarmsearch report DIR`."
    )
    L.append("")
    return "\n".join(L)


# ---------------------------------------------------------------------- I/O
def _write(path: Path, data: bytes) -> None:
    atomic_write_bytes(path, data)


def _csv(df: pd.DataFrame) -> bytes:
    return df.to_csv(index=False, float_format="%.10g").encode()


def _examples(spec: SweepSpec, steps: pd.DataFrame, out: Path, colours: Mapping[str, str],
              figs: dict[str, str]) -> Examples:
    from ..core.sim import Simulator
    from ..io import trace_arrays
    from ..runner import run_episode
    from . import figures as F

    ex = Examples()
    # one prior figure per distinct prior map (rules on and off share a world but, with
    # prior.subsurface_source = "rules", not the submarine layer)
    priors: dict[bytes, tuple[Any, list[str]]] = {}
    for name, sc in spec.scenarios.items():
        try:
            sim = Simulator(sc, spec.seed, 0, record=False)
        except (ValueError, OSError) as exc:
            ex.skipped.append(f"prior of {name} ({exc})")
            continue
        key = sc.world_key().to_bytes(4, "little") + sim.prior.tobytes()
        priors.setdefault(key, (sim, []))[1].append(name)
    for sim, names in priors.values():
        rel = f"figures/prior_{safe_name(names[0])}.png"
        _write(out / rel, F.prior_map(sim.prior, sim.model.cell_km, sim.reports,
                                      sim.targets.xy, sim.targets.cls,
                                      f"prior TPM, episode 0 — {', '.join(names)}"))
        figs[f"prior:prior {', '.join(names)}"] = rel
    for name, sc in spec.scenarios.items():
        traces = {}
        for p in spec.planners_of(name):
            why = spec.cell(name, p).unavailable()  # resolves the stored spec (a plugin too)
            if why:
                ex.skipped.append(f"{name} × {p} ({why})")
                continue
            try:
                res = run_episode(sc, p, seed=spec.seed, episode=0, record=True)
            except Exception as exc:  # a broken planner must not cost the whole report
                ex.skipped.append(f"{name} × {p} ({type(exc).__name__}: {exc})")
                continue
            traces[p] = trace_arrays(res)
            stored = steps[(steps["scenario"] == name) & (steps["planner"] == p)
                           & (steps["episode"] == 0)].sort_values("step")
            if len(stored):
                ok = (np.array_equal(stored["found"].to_numpy(), res.sim.found_series[1:])
                      and np.array_equal(stored["detected"].to_numpy(),
                                         res.sim.detected_series[1:])
                      and np.array_equal(stored["false_contacts"].to_numpy(),
                                         res.sim.false_series[1:]))
                ex.checked.append((name, p, bool(ok)))
        if traces:
            rel = f"figures/trajectories_{safe_name(name)}.png"
            _write(out / rel, F.trajectories(traces, f"{name}: episode 0, seed {spec.seed}"))
            figs[f"traj:trajectories {name}"] = rel
    return ex


def write_report(store: Store, out: str | Path, *, partial: bool = False,
                 examples: bool = True) -> Path:
    """Read ``store``, compute every table, draw every figure, write the report into ``out``.

    Args:
        store: an opened store.
        out: output directory (created; files of an earlier report are replaced).
        partial: allow an incomplete store (the report says so at the top).
        examples: rerun episode 0 of each scenario × planner for the trajectory figures and the
            prior maps (they need the planners registered).

    Returns:
        The path of ``report.md``.

    Raises:
        StoreError: the store is incomplete and ``partial`` is False, or holds no episode.
    """
    from . import figures as F

    status = store.status()
    if not status.complete and not partial:
        raise StoreError(
            f"{store.root}: incomplete store: {status.n_missing} of {status.n_expected} episodes "
            f"missing ({status.describe_missing()}); rerun the sweep to finish it, or pass "
            "--partial to report on the finished episodes"
        )
    if status.n_done == 0:
        raise StoreError(f"{store.root}: the store holds no finished episode yet")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = store.spec
    steps = store.read_steps()
    episodes = store.read_episodes()
    conv = store.read_convergence()
    tables = compute_tables(spec, steps, episodes, conv)
    colours = F.colour_map(spec.planners)
    figs: dict[str, str] = {}
    ex = _examples(spec, steps, out, colours, figs) if examples else Examples()
    for name, sc in spec.scenarios.items():
        c = tables.curves[tables.curves["scenario"] == name]
        ptab = P.DISCOVERY_TABLES.get(name, (None, {}))[1]
        paper_pts = {p: [(s, v) for s, v in zip(P.TABLE_STEPS, vals, strict=True)
                         if s <= sc.steps] for p, vals in ptab.items()}
        rel = f"figures/discovery_{safe_name(name)}.png"
        cd = tables.curves_detected[tables.curves_detected["scenario"] == name]
        _write(out / rel, F.discovery_curves(
            c, spec.planners_of(name), colours, f"{name}: targets found ({sc.n_targets} targets)",
            sc.n_targets, paper_pts, detected=cd))
        figs[f"disc:discovery {name}"] = rel
        cv = tables.convergence[tables.convergence["scenario"] == name]
        if len(cv):
            rel = f"figures/convergence_{safe_name(name)}.png"
            _write(out / rel, F.convergence_curves(
                cv, spec.planners_of(name), colours, f"{name}: fitness convergence"))
            figs[f"conv:convergence {name}"] = rel
    for off, on in tables.rules_pairs:
        common = [p for p in spec.planners_of(on) if p in spec.planners_of(off)]
        rel = f"figures/rules_{safe_name(on)}_vs_{safe_name(off)}.png"
        n_t = spec.scenarios[on].n_targets
        s3_pts = {k: v for k, v in P.S3_POINTS.items() if k in (on, off)}
        _write(out / rel, F.rules_on_off(
            tables.curves, off, on, common, colours, n_t,
            f"rules on ({on}) vs off ({off}): targets found", s3_pts or None,
            detected=tables.curves_detected))
        figs[f"rules:rules {on} vs {off}"] = rel
    # tables
    for name, d in tables.discovery.items():
        _write(out / f"tables/discovery_{safe_name(name)}.csv", _csv(d))
    for name, d in tables.discovery_detected.items():
        _write(out / f"tables/discovery_detected_{safe_name(name)}.csv", _csv(d))
    _write(out / "tables/discovery_curves.csv", _csv(tables.curves))
    _write(out / "tables/discovery_curves_detected.csv", _csv(tables.curves_detected))
    _write(out / "tables/rules_effect.csv", _csv(tables.rules_effect))
    _write(out / "tables/bounds.csv", _csv(tables.bounds))
    _write(out / "tables/rules_by_class.csv", _csv(tables.rules_by_class))
    _write(out / "tables/fitness.csv", _csv(tables.fitness))
    _write(out / "tables/time_to_all.csv", _csv(tables.time_to_all))
    _write(out / "tables/totals.csv", _csv(tables.totals))
    _write(out / "tables/paired_tests.csv", _csv(tables.paired))
    _write(out / "tables/convergence.csv", _csv(tables.convergence))
    _write(out / "tables/rules.csv", _csv(tables.rules))
    _write(out / "tables/rules_tests.csv", _csv(tables.rules_tests))
    text = render_markdown(spec, store.run, str(store.root), status, tables, figs, ex)
    path = out / "report.md"
    _write(path, text.encode())
    return path
