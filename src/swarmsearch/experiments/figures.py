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


def discovery_curves(curves: pd.DataFrame, planners: Sequence[str], colours: Mapping[str, str],
                     title: str, n_targets: int,
                     paper: Mapping[str, Sequence[tuple[int, float]]] | None = None,
                     detected: pd.DataFrame | None = None) -> bytes:
    """Fig. 7 analogue: mean targets found against step with 95 % CI bands, one line per
    planner (solid: declared contacts; dotted: first true detections, when ``detected`` is
    given); the paper's table values as markers where it has them."""
    fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
    for p in planners:
        g = curves[curves["planner"] == p].sort_values("step")
        if g.empty:
            continue
        _band(ax, g["step"], g["mean"], g["ci_low"], g["ci_high"], colours[p],
              f"{p} (declared)" if detected is not None else p)
        if detected is not None:
            h = detected[detected["planner"] == p].sort_values("step")
            if len(h):
                _band(ax, h["step"], h["mean"], h["ci_low"], h["ci_high"], colours[p],
                      f"{p} (detected)", ":")
        if paper and paper.get(p):
            xs, ys = zip(*paper[p], strict=True)
            ax.plot(xs, ys, "o", color=colours[p], mfc="white", ms=5, label=f"{p} (paper)")
    ax.axhline(n_targets, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("step")
    ax.set_ylabel("targets found (mean, 95% CI)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return _png(fig)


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


def rules_on_off(curves: pd.DataFrame, off: str, on: str, planners: Sequence[str],
                 colours: Mapping[str, str], n_targets: int, title: str,
                 paper: Mapping[str, Mapping[int, float]] | None = None,
                 detected: pd.DataFrame | None = None) -> bytes:
    """Fig. 9 analogue: targets found with the rules on (solid) and off (dashed) per planner;
    with ``detected``, a second panel counts first true detections."""
    panels = [("declared", curves)] + ([("detected", detected)] if detected is not None else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(7.5 * len(panels), 4.6),
                             constrained_layout=True, squeeze=False)
    for ax, (count, frame) in zip(axes[0], panels, strict=True):
        for p in planners:
            for sc, ls, tag in ((on, "-", "rules on"), (off, "--", "rules off")):
                g = frame[(frame["scenario"] == sc) & (frame["planner"] == p)].sort_values("step")
                if g.empty:
                    continue
                _band(ax, g["step"], g["mean"], g["ci_low"], g["ci_high"], colours[p],
                      f"{p} ({tag})", ls)
        if paper:
            for sc, mk, tag in ((on, "o", "rules on"), (off, "s", "rules off")):
                pts = paper.get(sc)
                if pts:
                    ax.plot(list(pts), list(pts.values()), mk, color="k", mfc="white", ms=6,
                            label=f"paper, RI-MAC ({tag})")
        ax.axhline(n_targets, color="0.6", lw=0.8, ls=":")
        ax.set_xlabel("step")
        ax.set_ylabel(f"targets {count} (mean, 95% CI)")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"{title} ({count})" if len(panels) > 1 else title, fontsize=10)
        ax.grid(alpha=0.3)
    return _png(fig)
