"""The report's figures (analogues of the paper's Figs 4-9), drawn from aggregated frames.

Each function takes already-aggregated data (see :mod:`swarmsearch.experiments.stats`) or
trace arrays and returns PNG bytes; the caller writes them.
"""

from __future__ import annotations

import io as _io
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..viz import CLASS_MARKERS, CONTACT_COLOURS, LAYER_NAMES, UAV_COLOURS  # noqa: E402

PLANNER_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown",
                   "tab:pink", "tab:gray", "tab:olive", "tab:cyan", "black", "gold", "navy",
                   "lime", "maroon")
"""Distinct for the first 15 planners (a full reproduction draws 11)."""


def colour_map(planners: Sequence[str]) -> dict[str, str]:
    """A fixed colour per planner (in the given order), the same in every figure."""
    return {p: PLANNER_COLOURS[i % len(PLANNER_COLOURS)] for i, p in enumerate(planners)}


def _png(fig) -> bytes:
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def prior_map(prior: np.ndarray, cell_km: float, reports: np.ndarray, targets_xy: np.ndarray,
              targets_cls: np.ndarray, title: str) -> bytes:
    """Fig. 4 analogue: both prior TPM layers, the intelligence reports and the true targets."""
    c, nx, ny = prior.shape
    ext = (0.0, nx * cell_km, 0.0, ny * cell_km)
    axes: Any  # one Axes when c == 1, else an array of them
    fig, axes = plt.subplots(1, c, figsize=(5.2 * c, 4.6), constrained_layout=True)
    axes = np.atleast_1d(axes)
    for k, ax in enumerate(axes):
        im = ax.imshow(prior[k].T, origin="lower", extent=ext, cmap="Blues", vmin=0.0)
        fig.colorbar(im, ax=ax, shrink=0.8, label="p (target in cell)")
        if len(reports):
            ax.plot(reports[:, 0], reports[:, 1], "x", color="tab:red", ms=7, label="report")
        for j, (xy, cls) in enumerate(zip(targets_xy, targets_cls, strict=True)):
            ax.plot(xy[0], xy[1], CLASS_MARKERS[int(cls)], color="k",
                    mfc="yellow" if int(cls) == 0 else "white", ms=6,
                    label=("target (truth)" if j == 0 else None))
        ax.set_title(f"prior: {LAYER_NAMES[k]}", fontsize=9)
        ax.set_xlabel("x (km, east)")
        ax.set_ylabel("y (km, north)")
        ax.set_aspect("equal")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def trajectories(traces: Mapping[str, dict], title: str) -> bytes:
    """Figs 5-6 analogue: one panel per planner with the final TPM (both layers summed), the UAV
    tracks, the true target tracks and the declared contacts of one episode."""
    names = list(traces)
    n = len(names)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.9 * cols, 3.9 * rows + 0.4),
                             constrained_layout=True, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, name in zip(axes.ravel(), names, strict=False):
        tr = traces[name]
        cell = float(tr["cell_km"])
        tpm = tr["tpm"][-1].sum(axis=0)
        nx, ny = tpm.shape
        ax.imshow(tpm.T, origin="lower", extent=(0, nx * cell, 0, ny * cell), cmap="Blues",
                  vmin=0.0, vmax=max(1e-6, float(tpm.max())))
        xy = tr["uav_xy"]
        for i in range(xy.shape[1]):
            ax.plot(xy[:, i, 0], xy[:, i, 1], "-", color=UAV_COLOURS[i % len(UAV_COLOURS)], lw=0.8)
        txy = tr["target_xy"]
        for k in range(txy.shape[1]):
            cls = int(tr["target_class"][k])
            ax.plot(txy[:, k, 0], txy[:, k, 1], "-", color="k", lw=0.7)
            ax.plot(txy[-1, k, 0], txy[-1, k, 1], CLASS_MARKERS[cls], color="k", ms=5,
                    mfc="yellow" if cls == 0 else "white")
        for (m, q), kind in zip(tr["contact_cell"], tr["contact_kind"], strict=True):
            ax.plot((m + 0.5) * cell, (q + 0.5) * cell, "s", ms=7, mfc="none",
                    mec=CONTACT_COLOURS[int(kind)], mew=1.3)
        air = tr["airspace_km"]
        ax.set_xlim(air[0], air[1])
        ax.set_ylim(air[2], air[3])
        found = int(tr["found_by_step"][-1])
        ax.set_title(f"{name}: {found}/{txy.shape[1]} found", fontsize=9)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def _band(ax, x, mean, lo, hi, colour, label, ls="-") -> None:
    ax.plot(x, mean, ls, color=colour, lw=1.4, label=label)
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        ax.fill_between(np.asarray(x)[ok], np.asarray(lo)[ok], np.asarray(hi)[ok],
                        color=colour, alpha=0.15, lw=0)


def convergence_curves(curves: pd.DataFrame, planners: Sequence[str],
                       colours: Mapping[str, str], title: str) -> bytes:
    """Fig. 8 analogue: mean best fitness against optimiser iteration, 95 % CI bands."""
    fig, ax = plt.subplots(figsize=(7.0, 4.4), constrained_layout=True)
    for p in planners:
        g = curves[curves["planner"] == p].sort_values("iteration")
        if g.empty:
            continue
        _band(ax, g["iteration"], g["mean"], g["ci_low"], g["ci_high"], colours[p], p)
    ax.set_xlabel("optimiser iteration")
    ax.set_ylabel("best fitness J (mean over decisions and episodes)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return _png(fig)


# ---------------------------------------------------------------------- small multiples
COUNT_COLOURS: dict[str, str] = {"declared": "tab:blue", "detected": "tab:orange"}
"""One colour per count in the small-multiples figures (the panel names the planner)."""

CLASS_COLOURS: dict[str, str] = {"all": "black", "surface": "tab:blue",
                                 "subsurface": "tab:green"}

BOUND_GREY = "0.55"


def small_multiples(n: int, ncols: int, panel: tuple[float, float] = (2.6, 2.0), *,
                    sharex: bool = True, sharey: bool = True,
                    titles: Sequence[str] | None = None, suptitle: str = "") -> tuple[Any, list]:
    """A grid of ``n`` small panels (``ncols`` per row), the unused ones hidden.

    The reusable frame of the report's figures (and of any figure with one panel per planner,
    factor or level): draw into the returned axes, then call :func:`finish_multiples` to put
    one legend outside the panels and get the PNG.

    Returns:
        (figure, the first ``n`` axes in reading order).
    """
    ncols = max(1, min(ncols, n))
    nrows = max(1, int(np.ceil(n / ncols)))
    fig, axes = plt.subplots(nrows, ncols, figsize=(panel[0] * ncols, panel[1] * nrows + 0.9),
                             sharex=sharex, sharey=sharey, squeeze=False,
                             constrained_layout=True)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.axis("off")
    for i, ax in enumerate(flat[:n]):
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7, labelbottom=True, labelleft=True)
        if titles is not None:
            ax.set_title(titles[i], fontsize=8)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig, flat[:n]


def finish_multiples(fig: Any, axes: Sequence[Any], ncol: int = 4) -> bytes:
    """One legend for the whole figure, below the panels (never over a curve); PNG bytes.

    Entries are collected from every panel, the first of each label kept."""
    seen: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if not lab.startswith("_") and lab not in seen:
                seen[lab] = h
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center", fontsize=8,
                   ncol=min(ncol, len(seen)), frameon=False)
    return _png(fig)


def bound_band(ax: Any, g: pd.DataFrame, label: str, x: str = "step", y: str = "mean",
               lo: str = "ci_low", hi: str = "ci_high") -> None:
    """A bound's curve as a grey band (its 95 % CI) with a thin grey line (its mean)."""
    g = g.sort_values(x)
    ax.fill_between(g[x], g[lo], g[hi], color=BOUND_GREY, alpha=0.3, lw=0)
    ax.plot(g[x], g[y], "-", color=BOUND_GREY, lw=0.9, label=label)


def tornado(ax: Any, labels: Sequence[str], diff: Sequence[float], lo: Sequence[float],
            hi: Sequence[float], xlabel: str = "difference against the baseline") -> None:
    """A tornado panel: one horizontal bar per row (largest |diff| on top) with its CI whisker
    and a zero line; a row whose CI excludes 0 is drawn dark."""
    d = np.asarray(diff, dtype=float)
    order = np.argsort(-np.abs(np.nan_to_num(d)), kind="mergesort")[::-1]
    y = np.arange(len(order))
    lo_a, hi_a = np.asarray(lo, dtype=float)[order], np.asarray(hi, dtype=float)[order]
    sig = (lo_a > 0) | (hi_a < 0)
    ax.barh(y, d[order], color=np.where(sig, "tab:blue", "lightsteelblue"), height=0.6)
    ax.errorbar(d[order], y, xerr=[d[order] - lo_a, hi_a - d[order]], fmt="none", ecolor="k",
                elinewidth=0.8, capsize=2)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(y, [labels[i] for i in order], fontsize=7)
    ax.set_xlabel(xlabel, fontsize=8)


OWN_BOUND_LABEL = "own bound: oracle (declared), oracle-detect (detected)"


def _own_bound(ax: Any, bounds: Mapping[str, tuple[str, pd.DataFrame | None]], count: str,
               label: str, y: str = "mean") -> None:
    """The count's own bound as a grey band, or a note in the corner when it is missing."""
    name, b = bounds.get(count, ("", None))
    if b is not None and len(b):
        bound_band(ax, b, label, y=y)
    elif name:
        ax.text(0.98, 0.04, f"no bound: {name} not in store", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=6, color="0.4")


def discovery_panels(curves: Mapping[str, pd.DataFrame], planners: Sequence[str],
                     n_targets: int, title: str,
                     bounds: Mapping[str, tuple[str, pd.DataFrame | None]],
                     paper: Mapping[str, Sequence[tuple[int, float]]] | None = None) -> bytes:
    """Fig. 7 analogue as small multiples: per planner two panels side by side, declared and
    first detected, each with its 95 % CI band, its own bound as a grey band and the paper's
    values (where the paper has the planner) as open markers.

    Args:
        curves: count -> discovery curves (:func:`stats.discovery`) of one scenario.
        planners: the contestants, one pair of panels each.
        bounds: count -> (the bound's name, its curve or None when it is not in the store).
    """
    counts = list(curves)
    titles = [f"{p}: {c}" for p in planners for c in counts]
    fig, axes = small_multiples(len(titles), 2 * len(counts), titles=titles, suptitle=title)
    for i, p in enumerate(planners):
        for j, count in enumerate(counts):
            ax = axes[i * len(counts) + j]
            _own_bound(ax, bounds, count, OWN_BOUND_LABEL)
            g = curves[count][curves[count]["planner"] == p].sort_values("step")
            _band(ax, g["step"], g["mean"], g["ci_low"], g["ci_high"], COUNT_COLOURS[count],
                  count)
            if paper and paper.get(p):
                xs, ys = zip(*paper[p], strict=True)
                ax.plot(xs, ys, "o", color="k", mfc="white", ms=3.5, label="paper (Tables 4-5)")
            ax.axhline(n_targets, color="0.6", lw=0.8, ls=":")
            ax.set_ylim(0, n_targets * 1.05)
    for ax in axes[-2 * len(counts):]:
        ax.set_xlabel("step", fontsize=8)
    for ax in axes[:: 2 * len(counts)]:
        ax.set_ylabel("targets (mean, 95% CI)", fontsize=8)
    return finish_multiples(fig, axes)


def rules_panels(curves: Mapping[str, pd.DataFrame], effect: pd.DataFrame, off: str, on: str,
                 planners: Sequence[str], n_targets: int, title: str,
                 bounds: Mapping[str, tuple[str, pd.DataFrame | None]],
                 paper: Mapping[str, Mapping[int, float]] | None = None,
                 paper_planner: str = "ri-mac") -> bytes:
    """Fig. 9 analogue as small multiples: per planner a row of panels, one per count with the
    rules on (solid) against off (dashed), then the paired difference on − off of each count
    with its 95 % CI band; each count's own bound (rules on) as a grey band; the paper's points
    on ``paper_planner``'s panels.

    Args:
        curves: count -> discovery curves of both scenarios.
        effect: the report's ``rules_effect`` table (rows of this pair).
        bounds: count -> (bound name, its curve with the rules on, or None).
    """
    counts = list(curves)
    cols = len(counts) + 1
    titles = [t for p in planners for t in [*(f"{p}: {c}" for c in counts),
                                           f"{p}: on − off (paired)"]]
    fig, axes = small_multiples(len(titles), cols, panel=(3.0, 2.0), sharey=False,
                                titles=titles, suptitle=title)
    ymax = n_targets * 1.05
    for i, p in enumerate(planners):
        for j, count in enumerate(counts):
            ax = axes[i * cols + j]
            _own_bound(ax, bounds, count, OWN_BOUND_LABEL)
            fr = curves[count]
            for sc, ls, tag in ((on, "-", "rules on"), (off, "--", "rules off")):
                g = fr[(fr["scenario"] == sc) & (fr["planner"] == p)].sort_values("step")
                _band(ax, g["step"], g["mean"], g["ci_low"], g["ci_high"], COUNT_COLOURS[count],
                      f"{count}, {tag}", ls)
            if paper and p == paper_planner:
                for sc, mk, tag in ((on, "o", "on"), (off, "s", "off")):
                    pts = paper.get(sc)
                    if pts:
                        ax.plot(list(pts), list(pts.values()), mk, color="k", mfc="white",
                                ms=4, label=f"paper, RI-MAC (rules {tag})")
            ax.axhline(n_targets, color="0.6", lw=0.8, ls=":")
            ax.set_ylim(0, ymax)
            if j == 0:
                ax.set_ylabel("targets (mean, 95% CI)", fontsize=8)
        ax = axes[i * cols + len(counts)]
        for count in counts:
            e = effect[(effect["planner"] == p) & (effect["count"] == count)].sort_values("step")
            _band(ax, e["step"], e["diff"], e["ci_low"], e["ci_high"], COUNT_COLOURS[count],
                  f"{count}: on − off")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel("on − off (95% CI)", fontsize=8)
    for ax in axes[-cols:]:
        ax.set_xlabel("step", fontsize=8)
    return finish_multiples(fig, axes)


def km_panels(km: pd.DataFrame, planners: Sequence[str], title: str,
              bounds: Mapping[str, tuple[str, pd.DataFrame | None]]) -> bytes:
    """Kaplan-Meier curves as small multiples: per planner two panels side by side (time to
    declaration, time to first detection), one curve per target class with its Greenwood band;
    each count's own bound (every target) as a grey band.

    Args:
        km: the report's ``km`` table for one scenario.
        bounds: count -> (bound name, its ``km`` rows of class ``all``, or None).
    """
    counts = [c for c in ("declared", "detected") if (km["count"] == c).any()]
    classes = [c for c in CLASS_COLOURS if c != "all" and (km["class"] == c).any()] or ["all"]
    titles = [f"{p}: to {'declaration' if c == 'declared' else 'first detection'}"
              for p in planners for c in counts]
    fig, axes = small_multiples(len(titles), 2 * len(counts), titles=titles, suptitle=title)
    for i, p in enumerate(planners):
        for j, count in enumerate(counts):
            ax = axes[i * len(counts) + j]
            _own_bound(ax, bounds, count, "own bound, every target: oracle (declaration), "
                       "oracle-detect (detection)", y="survival")
            for c in classes:
                g = km[(km["planner"] == p) & (km["count"] == count) & (km["class"] == c)]
                g = g.sort_values("step")
                ax.step(g["step"], g["survival"], where="post", color=CLASS_COLOURS[c], lw=1.3,
                        label=f"{c} targets")
                ax.fill_between(g["step"], g["ci_low"], g["ci_high"], step="post",
                                color=CLASS_COLOURS[c], alpha=0.15, lw=0)
            ax.set_ylim(0, 1.02)
    for ax in axes[-2 * len(counts):]:
        ax.set_xlabel("step", fontsize=8)
    for ax in axes[:: 2 * len(counts)]:
        ax.set_ylabel("share not yet counted", fontsize=8)
    return finish_multiples(fig, axes)


def calibration_panels(cal: pd.DataFrame, planners: Sequence[str], title: str) -> bytes:
    """The map's mean log score of the true targets' cells against step, a panel per planner
    with its 95 % CI band and every other planner's curve as a thin grey line behind it."""
    fig, axes = small_multiples(len(planners), 4, titles=list(planners), suptitle=title)
    for ax, p in zip(axes, planners, strict=True):
        for q in planners:
            if q != p:
                g = cal[cal["planner"] == q].sort_values("step")
                ax.plot(g["step"], g["mean"], "-", color="0.8", lw=0.7, label="other planners")
        g = cal[cal["planner"] == p].sort_values("step")
        _band(ax, g["step"], g["mean"], g["ci_low"], g["ci_high"], "tab:purple",
              "this planner (mean, 95% CI)")
    for ax in axes[-4:]:
        ax.set_xlabel("step", fontsize=8)
    for ax in axes[::4]:
        ax.set_ylabel("mean log p (targets' cells)", fontsize=8)
    return finish_multiples(fig, axes)
