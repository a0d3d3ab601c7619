"""The sensitivity's figures (tornado per count and step, a panel per planner) and its page."""

from __future__ import annotations

import io as _io
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

if TYPE_CHECKING:
    from .sensitivity import Design

COUNT_WORDS = {"declared": "declared (found)", "detected": "first detected"}


def _png(fig: Any) -> bytes:
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _order(rows: pd.DataFrame, score: str) -> list[str]:
    """Factors by their largest absolute effect over every planner (largest on top)."""
    s = rows.assign(_a=rows[score].abs()).groupby("factor", sort=False)["_a"].max()
    return list(s.sort_values(ascending=True, kind="mergesort").index)


def _outcome_label(design: Design, count: str, step: int) -> str:
    return f"{design.outcome_name}: {COUNT_WORDS[count]} count by step {step}"


def tornado(table: pd.DataFrame, design: Design, count: str, step: int) -> bytes | None:
    """One figure: a panel per planner, a row per factor, the effect of each level (OAT) or the
    elementary effects (Morris) on the outcome (count, step)."""
    rows = table[(table["count"] == count) & (table["step"] == step)
                 & (table["scenario"] == design.outcome_name)]
    if rows.empty:
        return None
    planners = [p for p in design.planners if p in set(rows["planner"])]
    morris = design.kind == "morris"
    score = "mu_star" if morris else "diff"
    factors = _order(rows[~rows["baseline"].astype(bool)] if not morris else rows, score)
    if not factors:
        return None
    ncol = min(3, len(planners))
    nrow = math.ceil(len(planners) / ncol)
    lines = sum(max(1.0, 0.45 * (f.count("&") + 1)) for f in factors)  # joint factors' keys
    height = max(2.4, 0.55 * lines + 1.2)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol + 0.6, height * nrow),
                             squeeze=False, sharey=True)
    for i, planner in enumerate(planners):
        ax = axes[i // ncol][i % ncol]
        g = rows[rows["planner"] == planner]
        for yi, f in enumerate(factors):
            gf = g[g["factor"] == f]
            if gf.empty:
                continue
            if morris:
                r = gf.iloc[0]
                ax.barh(yi, r["mu_star"], color="0.8", height=0.6)
                ax.errorbar(r["diff"], yi,
                            xerr=[[r["diff"] - r["ci_lo"]], [r["ci_hi"] - r["diff"]]],
                            fmt="o", color="tab:blue", ms=4, capsize=2, lw=1)
                ax.plot(r["sigma"], yi, "x", color="tab:red", ms=6)
                continue
            lv = gf[~gf["baseline"].astype(bool)]
            if lv.empty:
                continue
            lo, hi = float(lv["diff"].min()), float(lv["diff"].max())
            ax.barh(yi, hi - lo if hi > lo else 0.0, left=lo, color="0.85", height=0.6)
            k = len(lv)
            cmap = plt.get_cmap("viridis")
            for j, (_, r) in enumerate(lv.iterrows()):
                c = cmap(0.85 * j / max(1, k - 1))
                yy = yi + (0.0 if k == 1 else 0.5 * (j / (k - 1) - 0.5))
                sig = bool(np.isfinite(r["p"]) and r["p"] < 0.05)
                ax.errorbar(r["diff"], yy, xerr=[[r["diff"] - r["ci_lo"]],
                                                 [r["ci_hi"] - r["diff"]]],
                            fmt="o", mfc=c if sig else "white", mec=c, color=c, ms=4.5,
                            capsize=1.5, lw=1)
                ax.annotate(str(r["level"]), (r["ci_hi"], yy), xytext=(3, 0),
                            textcoords="offset points", ha="left", va="center", fontsize=7,
                            color="0.15")
        ax.margins(x=0.12)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(range(len(factors)))
        # a joint factor: a key a line
        ax.set_yticklabels([f.replace("&", " &\n") for f in factors], fontsize=8)
        ax.set_ylim(-0.6, len(factors) - 0.4)
        ax.set_title(planner + (f" - best of {','.join(design.versus)}" if design.versus
                                else ""), fontsize=9)
        ax.set_xlabel("elementary effect (targets per whole range)" if morris
                      else "paired difference vs own value (targets)", fontsize=8)
        ax.tick_params(axis="x", labelsize=8)
        ax.grid(axis="x", alpha=0.3)
    for j in range(len(planners), nrow * ncol):
        axes[j // ncol][j % ncol].axis("off")
    if morris:
        handles = [Patch(color="0.8", label="mu* (mean |effect|)"),
                   Line2D([], [], marker="o", ls="-", color="tab:blue", ms=4,
                          label="mu (signed) and its 95% CI"),
                   Line2D([], [], marker="x", ls="", color="tab:red", ms=6,
                          label="sigma (spread of effects)")]
    else:
        handles = [Patch(color="0.85", label="range of the levels' effects"),
                   Line2D([], [], marker="o", ls="-", color="tab:green", ms=5,
                          label="a level (labelled): paired diff, 95% CI"),
                   Line2D([], [], marker="o", ls="", mfc="white", mec="tab:green", ms=5,
                          label="hollow: Holm p >= 0.05")]
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3,
               fontsize=8, frameon=False)
    fig.suptitle(f"{_outcome_label(design, count, step)} "
                 f"({design.runs} paired episodes per point, seed {design.seed})", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def _num(x: Any, nd: int = 2) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "–"
    return f"{v:+.{nd}f}" if nd else f"{v:.0f}"


def _p(x: Any) -> str:
    v = float(x)
    if not math.isfinite(v):
        return "–"
    return "< 0.001" if v < 0.001 else f"{v:.3f}"


def page(design: Design, table: pd.DataFrame, figures: Sequence[tuple[str, int, str]],
         command: str | None) -> str:
    """``sensitivity.md``: the design, the largest effects per count, the figures."""
    morris = design.kind == "morris"
    out = [f"# Sensitivity of {design.outcome_name}", ""]
    if command:
        out += ["```", command, "```", ""]
    what = ("the per-episode difference " + design.outcome_name
            if len(design.bases) == 2 else "the count")
    if design.versus:
        what += f", minus the best (highest mean) of {', '.join(design.versus)} at each point"
    out += [
        f"- Design: **{'Morris screening' if morris else 'one factor at a time'}**; "
        f"{len(design.points)} design points, each on episodes 0..{design.runs - 1} of root seed "
        f"{design.seed} (common random numbers: every point flies the same episodes, its world "
        "streams pinned to its scenario's).",
        f"- Outcome: {what}, under both counts (declared, first detected), at steps "
        f"{', '.join(str(s) for s in design.at)}.",
        f"- Planners: {', '.join(design.planners)}.",
        "- Factors:",
    ]
    for f in design.factors:
        own = [f"{b.name}: `{_own(b, f.key)}`" for b in design.bases]
        out.append(f"  - `{f.key}` = {f.describe()} (own value {'; '.join(own)})")
    out.append("")
    if morris:
        out += ["Morris: per factor the elementary effects (the change of the outcome per whole "
                "range of the factor, between points that differ in that factor only) over "
                f"{len(design.points) // (len(design.factors) + 1)} trajectories: mu (signed "
                "mean, its Student-t 95% CI, and the Wilcoxon signed-rank p against 0, Holm-"
                "corrected over the factors), mu* (mean absolute effect: the importance) and "
                "sigma (spread: interactions or non-linearity), from SALib.", ""]
    else:
        out += ["Each level against the scenario's own value on the same episodes: the mean of "
                "the paired differences, its Student-t 95% CI, and the Wilcoxon signed-rank p, "
                "Holm-corrected over every (factor, level) of one planner, count and step.", ""]
    last = max(design.at)
    for sc in design.outcome_labels:
        for count in ("declared", "detected"):
            g = table[(table["count"] == count) & (table["step"] == last)
                      & (table["scenario"] == sc)]
            if g.empty:
                continue
            out += [f"## {sc}: {COUNT_WORDS[count]} count by step {last}", ""]
            out += _table(g, table, design, sc, count, last)
            out.append("")
    if figures:
        out += ["## Figures", ""]
        for count, s, name in figures:
            out += [f"### {_outcome_label(design, count, s)}", "", f"![tornado]({name})", ""]
    out += ["Every row (each planner, factor, level, count and step) is in `sensitivity.csv`; "
            "the design, with each point's scenario in the store, in `sensitivity.json`. See "
            "docs/experiments.md, *Sensitivity*.", ""]
    return "\n".join(out)


def _table(g: pd.DataFrame, table: pd.DataFrame, design: Design, sc: str, count: str,
           last: int) -> list[str]:
    out: list[str] = []
    vs = " (minus the best rival)" if design.versus else ""
    if design.kind == "morris":
        out += [f"| planner{vs} | factor | range | mu* | mu [95% CI] | sigma | p (Holm) |",
                "|---|---|---|---|---|---|---|"]
        g = g.sort_values(["planner", "mu_star"], ascending=[True, False])
        for _, r in g.iterrows():
            out.append(f"| {r['planner']} | `{r['factor']}` | {r['level']} | "
                       f"{float(r['mu_star']):.2f} | {_num(r['diff'])} [{_num(r['ci_lo'])}, "
                       f"{_num(r['ci_hi'])}] | {float(r['sigma']):.2f} | {_p(r['p'])} |")
        return out
    out += [f"| planner{vs} | factor | level | mean | diff [95% CI] | n | p (Holm) |",
            "|---|---|---|---|---|---|---|"]
    lv = g[~g["baseline"].astype(bool)]
    lv = lv.assign(_a=lv["diff"].abs()).sort_values(["planner", "_a"], ascending=[True, False])
    base = g[g["baseline"].astype(bool)]
    for planner in design.planners:
        b = base[base["planner"] == planner]
        if not b.empty:
            rival = f" (vs {b.iloc[0]['versus']})" if b.iloc[0]["versus"] else ""
            out.append(f"| {planner}{rival} | (own values) | | {float(b.iloc[0]['mean']):+.2f} | "
                       f"| {int(b.iloc[0]['n'])} | |")
        for _, r in lv[lv["planner"] == planner].iterrows():
            out.append(f"| {planner} | `{r['factor']}` | {r['level']} | "
                       f"{float(r['mean']):+.2f} | {_num(r['diff'])} [{_num(r['ci_lo'])}, "
                       f"{_num(r['ci_hi'])}] | {int(r['n'])} | {_p(r['p'])} |")
    return out


def _own(sc: Any, key: str) -> str:
    from .sensitivity import _fmt, get_path

    vals = [get_path(sc.to_dict(), k.strip()) for k in key.split("&")]
    return "&".join("unset (its default)" if v is None else _fmt(v) for v in vals)
