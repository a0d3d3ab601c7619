"""The report's communication section: targets declared and detected against the comm range.

Drawn when the store holds scenarios with a ``[comms]`` table (docs/comms.md: a
``swarmsearch sensitivity`` run over ``comms.range_km``, ``comms.belief`` and ``comms.fusion``).
Every level flies the same episodes (common random numbers: the sensitivity pins the world
streams), so each level is compared with the shared belief episode by episode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from ...config import Scenario
from ..spec import SweepSpec
from ..stats import mean_ci

COMMS_CSV = "tables/comms.csv"
COMMS_FIGURE = "figures/comms_range.png"


def level_of(sc: Scenario) -> tuple[float, str, str]:
    """(range in km for the x axis, with inf for "shared" and "inf" and 0 for "none"; the
    level's label; the fusion, or "shared")."""
    cm = sc.comms
    if cm is None or cm.belief == "shared":
        return math.inf, "shared", "shared"
    r = cm.link_range_km(sc.fleet.comm_range_km)
    label = "∞" if math.isinf(r) else ("none" if r == 0 else f"{r:g} km")
    extra = [x for x, on in (("relay", cm.relay), (f"loss {cm.loss:g}", cm.loss > 0),
                             (f"every {cm.period}", cm.period > 1)) if on]
    if cm.fusion == "consensus":
        extra.insert(0, "consensus")
    if extra:
        label += " (" + ", ".join(extra) + ")"
    return r, label, cm.fusion


def _order(r: float, label: str) -> tuple[int, float, str]:
    if label == "shared":
        return (0, 0.0, label)
    return (1, -r, label)


def comms_table(spec: SweepSpec, episodes: pd.DataFrame) -> pd.DataFrame:
    """One row per (comms scenario, planner): the end-of-episode declared and detected counts
    (mean, t 95 % CI), their paired difference against the shared level of the same world
    when the store holds one, and the comms measures, over the episodes that every level of
    the planner holds (all of them in a complete store).  Empty when no scenario has own
    beliefs."""
    scen = {n: sc for n, sc in spec.scenarios.items() if sc.comms is not None}
    if not any(sc.own_beliefs for sc in scen.values()) or not len(episodes):
        return pd.DataFrame()
    shared = {sc.world_key(): n for n, sc in scen.items() if not sc.own_beliefs}
    # the paired set: per planner, the episodes every level holds (a partial store's levels
    # may hold different episodes; a level is compared on the same episodes as the others)
    common: dict[str, set[int]] = {}
    for planner in spec.planners:
        sets = [set(episodes.loc[(episodes["scenario"] == n) & (episodes["planner"] == planner),
                                 "episode"]) for n in scen if planner in spec.planners_of(n)]
        sets = [x for x in sets if x]
        if sets:
            common[planner] = set.intersection(*sets)
    episodes = episodes[[e in common.get(p, set()) for p, e in
                         zip(episodes["planner"], episodes["episode"], strict=True)]]
    rows: list[dict[str, Any]] = []
    for name, sc in scen.items():
        r, label, fusion = level_of(sc)
        base = shared.get(sc.world_key())
        for planner in spec.planners_of(name):
            g = episodes[(episodes["scenario"] == name) & (episodes["planner"] == planner)]
            if not len(g):
                continue
            row: dict[str, Any] = {"scenario": name, "planner": planner, "level": label,
                                   "range_km": r, "fusion": fusion, "steps": sc.steps}
            for count, col in (("declared", "found"), ("detected", "detected")):
                n, mean, _, lo, hi = mean_ci(g[col])
                row.update({"n": n, count: mean, f"{count}_lo": lo, f"{count}_hi": hi})
                d_mean = d_lo = d_hi = math.nan
                if base is not None and base != name:
                    b = episodes[(episodes["scenario"] == base)
                                 & (episodes["planner"] == planner)]
                    pair = g.set_index("episode")[col].sub(b.set_index("episode")[col])
                    _, d_mean, _, d_lo, d_hi = mean_ci(pair.dropna())
                row.update({f"{count}_diff": d_mean, f"{count}_diff_lo": d_lo,
                            f"{count}_diff_hi": d_hi})
            for col in ("messages_per_uav_step", "bytes_per_uav_step", "disagreement_mean",
                        "staleness_mean", "plan_ms_median"):
                row[col] = float(g[col].mean()) if col in g else math.nan
            rows.append(row)
    if not rows:
        return pd.DataFrame()
    df = pd.DataFrame(rows)
    key = [_order(r, lab) for r, lab in zip(df["range_km"], df["level"], strict=True)]
    df["_k"] = key
    order = {p: i for i, p in enumerate(spec.planners)}
    df["_p"] = df["planner"].map(order)
    return df.sort_values(["_k", "_p"]).drop(columns=["_k", "_p"]).reset_index(drop=True)


def comms_figure(table: pd.DataFrame, colours: Mapping[str, str], title: str) -> bytes:
    """Small multiples, one panel per count: the end-of-episode count (t 95 % CI) of each
    planner against the readings levels (shared, ∞, then the ranges falling, none), other
    fusions as hollow markers at their range; one legend outside the panels."""
    from .. import figures as F

    levels = table[table["fusion"].isin(["shared", "readings"])
                   & ~table["level"].str.contains(r"\(")]
    labels = list(dict.fromkeys(levels["level"]))
    xpos = {lab: i for i, lab in enumerate(labels)}
    fig, axes = F.small_multiples(2, 2, panel=(4.2, 2.8), sharey=False,
                                  titles=["targets declared", "targets first detected"],
                                  suptitle=title)
    planners = list(dict.fromkeys(table["planner"]))
    shift = {p: (i - (len(planners) - 1) / 2) * 0.08 for i, p in enumerate(planners)}
    for ax, count in zip(axes, ("declared", "detected"), strict=True):
        for p in planners:
            g = levels[levels["planner"] == p]
            x = np.array([xpos[lab] for lab in g["level"]], dtype=float) + shift[p]
            y = g[count].to_numpy()
            err = np.vstack([y - g[f"{count}_lo"].to_numpy(), g[f"{count}_hi"].to_numpy() - y])
            ax.errorbar(x, y, yerr=err, color=colours.get(p, "black"), marker="o", ms=3,
                        lw=1, capsize=2, label=p)
            other = table[(table["planner"] == p) & ~table.index.isin(levels.index)]
            for _, r in other.iterrows():
                base = next((lab for lab in labels if lab != "shared"
                             and lab.split(" (")[0] == r["level"].split(" (")[0]), None)
                if base is None:
                    continue
                yo = r[count]
                ax.errorbar([xpos[base] + shift[p] + 0.25], [yo],
                            yerr=[[yo - r[f"{count}_lo"]], [r[f"{count}_hi"] - yo]],
                            color=colours.get(p, "black"), marker="s", mfc="white", ms=4,
                            lw=1, capsize=2, ls="none",
                            label=f"{p}, {r['level'].split('(')[1].rstrip(')')}")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, fontsize=7)
        ax.set_xlabel("communication range (readings fusion)", fontsize=7)
        ax.set_ylabel("targets by the last step", fontsize=7)
    return F.finish_multiples(fig, axes, ncol=3)


def _ci(m: float, lo: float, hi: float) -> str:
    if not np.isfinite(m):
        return "—"
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{m:.2f}"
    return f"{m:.2f} [{lo:.2f}, {hi:.2f}]"


def _diff(m: float, lo: float, hi: float) -> str:
    if not np.isfinite(m):
        return "—"
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{m:+.2f}"
    return f"{m:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def comms_section(table: pd.DataFrame, figure: str | None,
                  md_table: Any) -> str:
    """The Markdown section (``## Communication range``) of :func:`comms_table`."""
    if not len(table):
        return ""
    steps = int(table["steps"].max())
    L = ["## Communication range: a map per UAV", ""]
    L.append(
        "Each UAV keeps its own map and hears the readings of the UAVs within the range "
        "(docs/model.md, \"Communication\"); *shared* is the single map every reading updates "
        f"at once. Counts are after the last step ({steps}); each level flies the same "
        "episodes, so *vs shared* is the mean per-episode difference against the shared level "
        "(Student-t 95% CI). Messages and bytes are sent per UAV per step; disagreement is the "
        "mean L1 distance of a UAV's map to the fleet's mean map (expected targets); staleness "
        "the mean steps since a UAV last heard another; plan ms the median fleet step's "
        "planning (every UAV plans on its own map).")
    L.append("")
    rows = []
    for _, r in table.iterrows():
        rows.append([
            r["level"], r["planner"], str(int(r["n"])),
            _ci(r["declared"], r["declared_lo"], r["declared_hi"]),
            _diff(r["declared_diff"], r["declared_diff_lo"], r["declared_diff_hi"]),
            _ci(r["detected"], r["detected_lo"], r["detected_hi"]),
            _diff(r["detected_diff"], r["detected_diff_lo"], r["detected_diff_hi"]),
            "—" if not np.isfinite(r["messages_per_uav_step"])
            else f"{r['messages_per_uav_step']:.2f}",
            "—" if not np.isfinite(r["bytes_per_uav_step"])
            else f"{r['bytes_per_uav_step']:.0f}",
            "—" if not np.isfinite(r["disagreement_mean"]) else f"{r['disagreement_mean']:.2f}",
            "—" if not np.isfinite(r["staleness_mean"]) else f"{r['staleness_mean']:.1f}",
            f"{r['plan_ms_median']:.2f}",
        ])
    L.append(md_table(["range", "planner", "n", "declared", "vs shared", "detected",
                       "vs shared", "msgs", "bytes", "disagree", "stale", "plan ms"], rows))
    L.append("")
    if figure:
        L.append(f"![declared and detected against the communication range]({figure})")
        L.append("")
    L += fusion_lines(table)
    L.append(f"CSV: `{COMMS_CSV}`.")
    L.append("")
    return "\n".join(L)


def fusion_lines(table: pd.DataFrame) -> list[str]:
    """What another fusion costs and gains against readings at the same range, per planner."""
    out: list[str] = []
    read = table[table["fusion"] == "readings"]
    for _, r in table[table["fusion"] == "consensus"].iterrows():
        same = read[(read["planner"] == r["planner"]) & (read["range_km"] == r["range_km"])
                    & ~read["level"].str.contains(r"\(")]
        if not len(same):
            continue
        s = same.iloc[0]
        out.append(
            f"- {r['planner']}, {r['level']}: declared {r['declared']:.2f} against "
            f"{s['declared']:.2f} with readings ({r['declared'] - s['declared']:+.2f}), "
            f"detected {r['detected']:.2f} against {s['detected']:.2f}; "
            f"{r['bytes_per_uav_step']:.0f} bytes per UAV per step against "
            f"{s['bytes_per_uav_step']:.0f}.")
    if out:
        out = ["Readings against consensus at the same range:", "", *out, ""]
    return out


def comms_report(spec: SweepSpec, episodes: pd.DataFrame, colours: Mapping[str, str],
                 md_table: Any) -> tuple[pd.DataFrame, bytes | None, str]:
    """The table, the figure's PNG (None without readings levels) and the section's text."""
    table = comms_table(spec, episodes)
    if not len(table):
        return table, None, ""
    png = comms_figure(table, colours, "targets against the communication range "
                       "(mean, 95% CI)")
    return table, png, comms_section(table, COMMS_FIGURE, md_table)


__all__: Sequence[str] = ("comms_figure", "comms_report", "comms_section", "comms_table",
                          "level_of")
