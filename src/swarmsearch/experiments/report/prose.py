"""The report's words: tables + figure paths -> the text of ``report.md`` (pure, no I/O)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ...config import CLASSES, ScenarioError, builtin_names, load_scenario
from .. import paper as P
from .. import stats
from ..spec import SweepSpec, describe_plugin, safe_name
from ..store import StoreStatus
from .figures import Examples
from .tables import (
    CALIBRATION_STEPS,
    COUNT_BOUND,
    COUNTS,
    EFFECT_STEPS,
    TOTALS,
    ReportTables,
    own_bound,
    paper_match,
    paper_match_by_step,
    table_steps,
)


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


def missing_bounds(spec: SweepSpec, scenario: str) -> list[str]:
    """A plain line per count whose own bound is not in ``scenario``'s planners."""
    out: list[str] = []
    for count, b in COUNT_BOUND.items():
        if own_bound(spec, scenario, count) is None:
            out.append(f"No bound for the {count} count in `{scenario}`: `{b}` is not in this "
                       f"store (sweep it with `--planners ...,{b}` to add it).")
    return out


def bound_statements(spec: SweepSpec, tables: ReportTables) -> list[str]:
    """What the bound's curve means, in particular for the paper's 'all 20 by step 120'."""
    out: list[str] = []
    b = tables.bounds
    if not len(b):
        return out
    b = b[b["own_bound"].astype(bool)]
    for name, g in b.groupby("scenario", sort=False):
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
        txt = "; ".join(f"{c} {m:.1f} of {n_t} by `{COUNT_BOUND[c]}` (all {n_t} in "
                        f"{100 * a:.0f}% of episodes)" for c, (m, a) in vals.items())
        line = f"`{name}`: by step {step} each count's own bound reaches {txt}."
        gone = [c for c in COUNTS if c not in vals]
        if gone:
            line += " " + " ".join(f"The {c} count has no bound here (`{COUNT_BOUND[c]}` is "
                                   "not in this store)." for c in gone)
        complete = P.S3_COMPLETE.get(name)
        if complete is not None and step == complete:
            reach = {c: m >= 0.95 * n_t for c, (m, _) in vals.items()}
            rules = "with" if spec.scenarios[name].association.enabled else "without"
            ok = [c for c, r in reach.items() if r]
            no = [c for c, r in reach.items() if not r]
            if ok:
                line += (f" The paper's all {n_t} by step {complete} ({rules} the rules) is "
                         f"within its bound's reach under the {' and '.join(ok)} count.")
            if no:
                line += (f" Under the {' and '.join(no)} count even a searcher that knows where "
                         "the targets are averages only "
                         + " / ".join(f"{vals[c][0]:.1f} ({c})" for c in no)
                         + f" of {n_t} by step {complete}, so the paper's figure is out of reach "
                         "for any planner here under that count.")
        out.append(line)
    return out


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
    extra_sections: Sequence[str] = (),
) -> str:
    """The whole ``report.md``.

    Args:
        extra_sections: Markdown sections (each starting with its ``## `` heading) placed after
            the report's own tables and before "Where we differ from the paper": the place for
            what other commands add (a sensitivity analysis, a claims audit).
    """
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
             "paper's value (500 runs) is on the line below where it has one. The last rows "
             "give each count its own bound: `oracle` (it stays on a target until it is "
             "declared) for the declared count, `oracle-detect` (it moves on at a target's "
             "first true detection) for the detected count.")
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
        bounds_here = set(COUNT_BOUND.values())
        for p in [q for q in order if q in set(d["planner"]) and q not in bounds_here] + [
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
        for count, frame in (("declared", d), ("detected", dd)):
            b = own_bound(spec, name, count)
            g = frame[frame["planner"] == b].set_index("step") if b else frame.iloc[0:0]
            if len(g):
                rows.append([f"**bound, {count}**: {b}",
                             *[_ci(g.at[s, "mean"], g.at[s, "ci_low"], g.at[s, "ci_high"], 2)
                               if s in g.index else "—" for s in at]])
        L.append(md_table(["planner (count)", *[f"step {s}" for s in at]], rows))
        L.append("")
        for line in missing_bounds(spec, name):
            L.append(line)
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
        L.append("The bound planners fly to the true targets (they still have to see them: the "
                 "sensor's pd = 0.89 and the confirmation threshold apply). Mean targets after "
                 "each step with 95% CIs, and the share of episodes with every target counted by "
                 "then.")
        L.append("")
        rows = []
        own = tables.bounds[tables.bounds["own_bound"].astype(bool)]
        for (sc_name, step), g in own.groupby(["scenario", "step"], sort=False):
            row = [f"`{sc_name}`", str(step)]
            for count in COUNTS:
                r = g[g["count"] == count]
                if not len(r):
                    row += [f"— (no `{COUNT_BOUND[count]}`)", "—", "—"]
                    continue
                r = r.iloc[0]
                row += [r.planner, f"{_ci(r['mean'], r.ci_low, r.ci_high, 2)} of "
                        f"{int(r.n_targets)}", f"{100 * r.all_by_step:.0f}%"]
            rows.append(row)
        L.append("Each count beside its own bound (`oracle` for the declared count, "
                 "`oracle-detect` for the detected count; the other count of each bound planner "
                 "is in `tables/bounds.csv`):")
        L.append("")
        L.append(md_table(["scenario", "step", "declared bound", "declared [95% CI]",
                           "all declared", "detected bound", "detected [95% CI]",
                           "all detected"], rows))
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
    L.append("Steps until every target of the episode was declared (and first detected). The "
             "median counts an episode that never got them all as never (> T); the mean is over "
             "the episodes that did. Each count's bound median is its own bound's: `oracle` for "
             "declared, `oracle-detect` for detected (— when that bound is not in the store).")
    L.append("")
    rows = []
    for r in tables.time_to_all.itertuples():
        T = spec.scenarios[r.scenario].steps
        rows.append([f"`{r.scenario}`", r.planner, str(r.n), f"{100 * r.all_found:.0f}%",
                     _steps_text(r.median_steps, T), _f(r.mean_steps_found, 1),
                     _steps_text(r.first_target_median, T),
                     _steps_text(r.bound_median_steps, T),
                     f"{100 * r.all_detected:.0f}%" if np.isfinite(r.all_detected) else "—",
                     _steps_text(r.median_detect_steps, T),
                     _steps_text(r.bound_median_detect_steps, T)])
    L.append(md_table(["scenario", "planner", "n", "all declared", "median steps",
                       "mean steps (when all declared)", "first target (median)",
                       "bound (oracle) median", "all detected", "median steps to detect all",
                       "bound (oracle-detect) median"], rows))
    L.append("")
    L.append("CSV: `tables/time_to_all.csv`.")
    L.append("")
    L += time_to_count_section(spec, tables, figures)
    L += calibration_section(spec, tables, figures)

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

    # ---- sections other commands add (e.g. a sensitivity analysis), before the comparison
    for section in extra_sections:
        L.append(section.rstrip("\n"))
        L.append("")

    # ---- differences
    L.append("## Where we differ from the paper")
    L.append("")
    for line in differences(spec, tables, status):
        L.append(f"- {line}")
    L.append("")
    L.append("Which of the choices the paper leaves unstated could explain these differences, "
             "and whether any reading reproduces its three claims, is tested claim by claim "
             "with `swarmsearch sensitivity` in docs/reproduction.md (*Which reading reproduces "
             "the paper*).")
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


def _figure(figures: Mapping[str, str], key: str, alt: str) -> list[str]:
    """The Markdown lines of figure ``key`` when the report drew it."""
    return [f"![{alt}]({figures[key]})", ""] if key in figures else []


def _steps_or_never(x: float, T: int) -> str:
    return _steps_text(x, T) if np.isfinite(x) else f"> {T}"


def time_to_count_section(spec: SweepSpec, tables: ReportTables,
                          figures: Mapping[str, str]) -> list[str]:
    """Kaplan-Meier curves of the time to declaration and to first detection, and the
    restricted mean time to each count with its CI (docs/model.md, "Time to detection")."""
    ks = tables.km_summary
    if not len(ks):
        return []
    L = ["## Time to each count as a distribution (Kaplan-Meier)", ""]
    L.append("Every target of every episode is one subject: its time is the step it was first "
             "declared (or first detected), censored at the episode's end T when it never was. "
             "The Kaplan-Meier curve S(t) is the share of targets not yet counted after step t "
             "(scipy's censored ECDF, Greenwood's pointwise 95% band on the log-log scale). The "
             "restricted mean time is the area under S up to T: a target never counted adds T, "
             "so it is the mean time to count a target *within the episode*; its 95% CI is "
             "Student's t over the episodes (the targets of one episode stay together: they "
             "share the planner's path). Median: the first step with S <= 0.5; never: S(T).")
    L.append("")
    classes = list(dict.fromkeys(ks["class"]))
    for name, g in ks.groupby("scenario", sort=False):
        T = int(g["horizon"].max())
        L.append(f"`{name}` (T = {T}):")
        L.append("")
        rows = []
        for p, gp in g.groupby("planner", sort=False):
            for count in COUNTS:
                row = [p, count]
                for c in classes:
                    r = gp[(gp["count"] == count) & (gp["class"] == c)]
                    if not len(r):
                        row.append("—")
                        continue
                    r = r.iloc[0]
                    row.append(f"{_ci(r.rmst, r.rmst_ci_low, r.rmst_ci_high, 1)}; median "
                               f"{_steps_or_never(r['median'], T)}; never "
                               f"{100 * r.never:.0f}%")
                rows.append(row)
        L.append(md_table(["planner", "count", *[f"{c}: restricted mean [95% CI]"
                                                  for c in classes]], rows))
        L.append("")
        L += _figure(figures, f"km:{name}", f"time to each count, {name}")
    L.append("CSV: `tables/km.csv` (S(t) at every step), `tables/km_summary.csv`.")
    L.append("")
    return L


def calibration_section(spec: SweepSpec, tables: ReportTables,
                        figures: Mapping[str, str]) -> list[str]:
    """The map's calibration: the mean log score of the true targets' cells, step by step."""
    cal = tables.calibration
    if not len(cal):
        return []
    L = ["## The belief's calibration: log score of the true targets' cells", ""]
    if not (cal["n"] > 0).any():
        L.append("This store does not record the map's log score (it was swept before the "
                 "`log_score` column existed); sweep it again with `--new` to get it.")
        L.append("")
        return L
    L.append("After each step, the mean over the true targets of log max(p, 10⁻⁶), p the map's "
             "probability of the target's class on the cell it occupies (0 is a map sure of "
             "every target; a map sure and wrong scores about −13.8), averaged over episodes "
             "with its 95% t CI. Declared targets stay in the score: the map keeps their mass "
             "and spreads it as they move unwatched. Beside it, the mean of log max(1 − p, "
             "10⁻⁶) over the cells that hold no target (0 when the map puts nothing where "
             "nothing is). Definitions in docs/model.md.")
    L.append("")
    for name, g in cal.groupby("scenario", sort=False):
        T = int(g["step"].max())
        at = sorted({s for s in CALIBRATION_STEPS if s <= T} | {T})
        rows = []
        for p, gp in g.groupby("planner", sort=False):
            gp = gp.set_index("step")
            if not (gp["n"] > 0).any():
                continue
            rows.append([p, *[_ci(gp.at[s, "mean"], gp.at[s, "ci_low"], gp.at[s, "ci_high"], 2)
                              if s in gp.index else "—" for s in at],
                         _f(float(gp.at[T, "empty_mean"]) * 1e3, 2) if T in gp.index else "—"])
        L.append(f"`{name}`, mean log score of the true targets' cells [95% CI]:")
        L.append("")
        L.append(md_table(["planner", *[f"step {s}" for s in at],
                           f"empty cells at step {T} (×10⁻³)"], rows))
        L.append("")
        L += _figure(figures, f"cal:{name}", f"calibration, {name}")
    L.append("CSV: `tables/calibration.csv` (every step).")
    L.append("")
    return L
