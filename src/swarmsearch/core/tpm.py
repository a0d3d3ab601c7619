"""TPM prediction (eq 6 and the motion-model alternative) and the prior map (eq 4, Fig. 4)."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erf

from ..config import CLASSES, Scenario
from .model import SearchModel
from .rules import Contact, initial_rule_map, select_rules

SHARES_TINY = 1e-300
"""A cell whose heading shares sum to no more than this has none (p / sum would overflow)."""


def predict_paper(p: np.ndarray, sensed: np.ndarray, tau1: float) -> np.ndarray:
    """Eq 6: every cell not sensed this step decays, p <- tau1·p; sensed cells are kept.

    Args:
        p: [C, nx, ny].  sensed: [C, nx, ny] bool, the cell gets a reading of that class this step.
    """
    return np.where(sensed, p, tau1 * p)


def diffusion_rate(speed_kmh: float, dt_s: float, cell_km: float) -> float:
    """Fraction of a cell's probability that leaves it per step for a target moving at
    ``speed_kmh`` in a uniformly random direction: (4/pi)·v·dt/cell (Cauchy-Crofton: the mean
    chance that a uniformly placed point crosses the boundary of a unit square when it moves a
    short distance delta in a random direction is perimeter·delta/(pi·area))."""
    delta = speed_kmh * dt_s / 3600.0 / cell_km
    return float(min(1.0, 4.0 / math.pi * delta))


def predict_diffusion(p: np.ndarray, q: float) -> np.ndarray:
    """Motion-model prediction: a share ``q`` of each cell moves, a quarter to each 4-neighbour.

    The edge reflects (a neighbour outside the area is replaced by the cell itself), so the
    expected number of targets in the area is conserved; values stay in [0, 1] because each new
    value is a convex combination of old ones.
    """
    if q <= 0.0:
        return p.copy()
    nb = 4.0 * p  # edge neighbours default to the cell itself (reflection)
    nb[:, 1:, :] += p[:, :-1, :] - p[:, 1:, :]
    nb[:, :-1, :] += p[:, 1:, :] - p[:, :-1, :]
    nb[:, :, 1:] += p[:, :, :-1] - p[:, :, 1:]
    nb[:, :, :-1] += p[:, :, 1:] - p[:, :, :-1]
    # the neighbour differences can leave an isolated cell's sum a rounding below zero
    return np.maximum((1.0 - q) * p + 0.25 * q * nb, 0.0)


def heading_courant(speed_kmh: float, dt_s: float, cell_km: float, bins: int) -> np.ndarray:
    """[K, 2] the cells a target moves per step along x and y on each of ``bins`` headings
    (k + 1/2)·2π/K, at ``speed_kmh`` (the ``headings`` prediction's Courant numbers)."""
    delta = speed_kmh * dt_s / 3600.0 / cell_km
    th = (np.arange(bins) + 0.5) * (2.0 * math.pi / bins)
    return np.stack([delta * np.cos(th), delta * np.sin(th)], axis=1)


def _advect(layer: np.ndarray, c: float, axis: int) -> np.ndarray:
    """Shift a share |c| <= 1 of every cell one cell along ``axis`` (towards the sign of c); the
    edge keeps what would leave the area (the formation reflects), so mass is conserved."""
    if c == 0.0:
        return layer
    a = abs(c)
    out = (1.0 - a) * layer
    lo = [slice(None)] * layer.ndim
    hi = [slice(None)] * layer.ndim
    edge: list[slice | int] = [slice(None)] * layer.ndim
    lo[axis], hi[axis] = slice(None, -1), slice(1, None)
    if c > 0.0:
        out[tuple(hi)] += a * layer[tuple(lo)]
        edge[axis] = -1
    else:
        out[tuple(lo)] += a * layer[tuple(hi)]
        edge[axis] = 0
    out[tuple(edge)] += a * layer[tuple(edge)]
    return out


def heading_substeps(courant: np.ndarray) -> int:
    """Substeps per step that keep every |Courant number| <= 1."""
    return max(1, int(math.ceil(float(np.abs(courant).max(initial=0.0)) - 1e-12)))


def predict_headings(p: np.ndarray, layers: np.ndarray, courant: np.ndarray) -> np.ndarray:
    """The ``headings`` motion model: returns the predicted map, updating ``layers`` in place.

    ``layers`` [C, K, nx, ny] splits each cell's probability by the heading its target keeps
    (targets move straight at their formation's speed, in a direction unknown to the searcher):
    first the layers are brought in line with ``p`` (each cell's layers are scaled by p / their
    sum — the Bayes update and the rules change a cell's probability, not which way its target
    heads — and a cell that had none, a sum <= ``SHARES_TINY``, gets p / K on every heading); then
    layer k is moved by its Courant numbers ``courant[k]`` (x, then y, in
    :func:`heading_substeps` substeps); the map is the sum of the layers.  Sums run over k in
    order, as in the compiled step.

    ``layers`` may be float32 (``tpm.shares = "float32"``): the sums and the moves then run in
    float32 (NumPy's arithmetic of a float32 array with a Python float), the ratio p / sum in
    float64 and rounded to float32 when stored; the map returned has ``p``'s type.
    """
    k_n = layers.shape[1]
    s = layers[:, 0].copy()
    for k in range(1, k_n):
        s += layers[:, k]
    has = s > SHARES_TINY
    ratio = np.where(has, p / np.where(has, s, 1.0), 0.0)
    fresh = ~has & (p > 0.0)
    share = p / k_n
    for k in range(k_n):
        layers[:, k] = np.where(fresh, share, layers[:, k] * ratio)
    n_sub = heading_substeps(courant)
    for k in range(k_n):
        # Python floats: with float32 shares the moves then run in float32 (NumPy's rule for a
        # Python scalar), as in the compiled step
        cx, cy = float(courant[k, 0] / n_sub), float(courant[k, 1] / n_sub)
        lay = layers[:, k]
        for _ in range(n_sub):
            lay = _advect(_advect(lay, cx, 1), cy, 2)
        layers[:, k] = lay
    out = layers[:, 0].copy()
    for k in range(1, k_n):
        out += layers[:, k]
    return np.minimum(out, 1.0).astype(p.dtype, copy=False)


def drift_cells(vx_kmh: float, vy_kmh: float, dt_s: float, cell_km: float) -> tuple[float, float]:
    """The cells a known current of (vx, vy) km/h carries a target in one step of ``dt_s``:
    (vx, vy)·dt/3600/cell (x east, y north)."""
    f = dt_s / 3600.0 / cell_km
    return vx_kmh * f, vy_kmh * f


def _shift_whole(a: np.ndarray, k: int, axis: int) -> np.ndarray:
    """Move every cell ``k`` whole cells along ``axis``; what would cross the edge stays on the
    edge cell (the targets stay in the area), so the total is conserved."""
    if k == 0:
        return a
    n = a.shape[axis]
    src = np.moveaxis(a, axis, 0)
    out = np.zeros_like(src)
    if abs(k) >= n:
        out[-1 if k > 0 else 0] = src.sum(axis=0)
    elif k > 0:
        out[k:] = src[: n - k]
        out[-1] += src[n - k:].sum(axis=0)
    else:
        out[: n + k] = src[-k:]
        out[0] += src[:-k].sum(axis=0)
    return np.moveaxis(out, 0, axis)


def shift_drift(p: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """The known-drift prediction: the map carried (sx, sy) cells along x and y (the last two
    axes of ``p``, any leading axes).

    Each axis in turn: the whole part of |s| moves every cell that many cells; the fraction f
    moves a share f of every cell one cell further (linear, "cloud in cell" interpolation: a
    blob at x carried to x + s lands (1 - f) on its cell and f on the next).  What would cross
    the edge stays on the edge cell, so the total is conserved exactly; an edge cell can then
    hold more than one expected target (see :func:`spread_excess`).
    """
    out = p
    for axis, s in ((p.ndim - 2, sx), (p.ndim - 1, sy)):
        if s == 0.0:
            continue
        sign = 1 if s > 0 else -1
        whole = int(math.floor(abs(s)))
        out = _shift_whole(out, sign * whole, axis)
        out = _advect(out, sign * (abs(s) - whole), axis)
    return out if out is not p else p.copy()


def spread_excess(p: np.ndarray) -> np.ndarray:
    """Cells holding more than one expected target: cap them at 1 and spread the excess over the
    nearest cells below 1 (the "clip and spread" rule of docs/api.md).

    For each [nx, ny] slice of ``p`` (any leading axes), the cells above 1 are taken in order of
    their value (largest first; ties by flat index).  A cell's excess e = p - 1 goes ring by ring
    (Chebyshev distance r = 1, 2, ...; cells on the map only) to the cells with room 1 - p > 0:
    if the ring's room R >= e, each of its cells gets e·room/R; otherwise each is filled to 1 and
    e - R moves on to the next ring.  The total is conserved and no cell ends above 1.

    Raises:
        ValueError: a slice holds more expected targets than it has cells.
    """
    out = np.array(p, dtype=float, copy=True)
    nx, ny = out.shape[-2:]
    flat = out.reshape(-1, nx, ny)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    for q in flat:
        if not (q > 1.0).any():
            continue
        total = float(q.sum())
        if total > nx * ny * (1.0 + 1e-12):
            raise ValueError(f"the map holds {total:g} expected targets on {nx * ny} cells: "
                             "more than one per cell everywhere, nothing to spread onto")
        over = np.flatnonzero(q.ravel() > 1.0)
        over = over[np.lexsort((over, -q.ravel()[over]))]
        for f in over:
            m, n = divmod(int(f), ny)
            e = q[m, n] - 1.0
            if e <= 0.0:
                continue
            q[m, n] = 1.0
            d = np.maximum(np.abs(ii - m), np.abs(jj - n))
            for r in range(1, max(nx, ny)):
                ring = d == r
                room = np.where(ring, np.maximum(1.0 - q, 0.0), 0.0)
                big_r = float(room.sum())
                if big_r <= 0.0:
                    continue
                got = room > 0.0
                if big_r >= e:
                    # a share can round a hair above 1: cap the receiving cells only (a cell
                    # still above 1 waits for its own turn)
                    q[got] = np.minimum(q[got] + e * room[got] / big_r, 1.0)
                    e = 0.0
                    break
                q[got] = 1.0
                e -= big_r
    return out


def gaussian_blob(
    model: SearchModel, centre: np.ndarray, mass: float, sigma_km: float
) -> np.ndarray:
    """[nx, ny] expected targets per cell of an isotropic Gaussian carrying ``mass`` targets,
    integrated over each cell (exact per axis via the error function)."""
    c = model.cell_km
    ex = np.arange(model.nx + 1) * c
    ey = np.arange(model.ny + 1) * c
    s = sigma_km * math.sqrt(2.0)
    px = np.diff(0.5 * (1 + erf((ex - centre[0]) / s)))
    py = np.diff(0.5 * (1 + erf((ey - centre[1]) / s)))
    return mass * np.outer(px, py)


def build_prior(
    sc: Scenario,
    model: SearchModel,
    surface_xy: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The prior TPM [C, nx, ny] and the intelligence reports used [R, 2] (eq 4).

    ``reports``: each formation's surface member is reported at its true start plus Gaussian
    noise (σ = report_noise_km per axis, drawn from the prior stream); each report adds a surface
    blob.  The subsurface layer (``prior.subsurface_source``):

    * ``reports``: a wider subsurface blob per report (the guard is somewhere around the warship);
    * ``rules``: eq 4's c₀(S).  Rules on: the background, then for each report every one-contact
      rule a surface contact would fire (:func:`~swarmsearch.core.rules.select_rules`) applied
      by :func:`~swarmsearch.core.rules.initial_rule_map`, the warship's position distributed as
      the report's surface blob and p_c = min(1, surface.mass).  Rules off: the background plus
      ``subsurface.mass`` per report spread evenly (the same expected number of submarines, no
      idea where).  Only the reports (what the searcher is told) are used, never the truth.
    """
    pr = sc.prior
    c = len(CLASSES)
    if pr.kind == "file":
        arr = np.load(pr.path or "", allow_pickle=False)
        if arr.shape != (c, model.nx, model.ny):
            raise ValueError(f"prior.path: array shape {arr.shape} != (2, {model.nx}, {model.ny})")
        if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
            raise ValueError("prior.path: values must be finite and in [0, 1]")
        return arr.astype(float), np.zeros((0, 2))
    p = np.full((c, model.nx, model.ny), pr.background)
    reports = np.zeros((0, 2))
    if pr.kind == "reports" and len(surface_xy):
        noise = rng.normal(0.0, 1.0, size=surface_xy.shape) * pr.report_noise_km
        reports = surface_xy + noise
        reports[:, 0] = np.clip(reports[:, 0], 0.0, model.width_km)
        reports[:, 1] = np.clip(reports[:, 1], 0.0, model.height_km)
        for r in reports:
            p[0] += gaussian_blob(model, r, pr.surface.mass, pr.surface.sigma_km)
            if pr.subsurface_source == "reports":
                p[1] += gaussian_blob(model, r, pr.subsurface.mass, pr.subsurface.sigma_km)
        if pr.subsurface_source == "rules":
            p = np.clip(p, 0.0, 1.0)
            if sc.association.enabled:
                p = rule_prior(sc, model, p, reports)
            else:
                p[1] += len(reports) * pr.subsurface.mass / (model.nx * model.ny)
    if pr.background_mode == "calibrated":
        p = calibrate_background(sc, p, pr.background)
    return np.clip(p, 0.0, 1.0), reports


def calibrate_background(sc: Scenario, p: np.ndarray, background: float) -> np.ndarray:
    """Replace the fixed background by the mass the blobs leave unplaced, per layer.

    The scenario says how many targets of each class its formations hold; the reports' blobs
    (and rules) place most of that mass.  What is left, max(0, n_k − placed_k), is spread evenly,
    so the map's sum is the expected number of targets (a fixed 0.001 on 1 600 cells alone adds
    1.6 phantom targets per layer, and every false alarm in empty water then looks worth chasing).
    """
    ncell = p.shape[1] * p.shape[2]
    out = p.copy()
    for k, name in enumerate(CLASSES):
        n_k = sum(1 for f in sc.formations for mb in f.members if mb.target_class == name)
        placed = float(p[k].sum()) - background * ncell
        out[k] += max(0.0, n_k - placed) / ncell - background
    return out


def rule_prior(
    sc: Scenario, model: SearchModel, p: np.ndarray, reports: np.ndarray
) -> np.ndarray:
    """Eq 4's c₀(S): the map ``p`` after the rule base fires on each reported warship.

    Each report is treated as a surface contact of confidence p_c = min(1, surface.mass) whose
    position is distributed as the report's surface blob; the one-contact rules it would fire
    (eq 3's selection, :func:`~swarmsearch.core.rules.select_rules`) are applied in expectation
    over that position (:func:`~swarmsearch.core.rules.initial_rule_map`), report by report.
    """
    spec = sc.association
    pr = sc.prior
    p_c = min(1.0, pr.surface.mass)
    out = p.copy()
    for r in reports:
        probe = Contact(0, (-1, -1), (float(r[0]), float(r[1])), 0, p_c, -1, "report")
        where = gaussian_blob(model, r, 1.0, pr.surface.sigma_km)
        for idx, _ in select_rules(spec.rules, [], probe):
            out = initial_rule_map(out, spec.rules[idx], spec, where, p_c, model.cell_km)
    return out
