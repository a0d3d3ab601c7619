"""Sensor footprints (eq 16), Bernoulli readings, and the Bayes update (eq 7, eq 11).

Cell (m, n) holds x in [m·cell, (m+1)·cell) and y in [n·cell, (n+1)·cell).  A reading of a cell
for a class is a Bernoulli draw: 1 with probability pd if the cell holds a target of that class,
pf otherwise.  Several readings of one cell in one step multiply their likelihood ratios.
"""

from __future__ import annotations

import numpy as np

from .counter_rng import sensor_uniforms_np
from .model import SearchModel


def cell_of(xy: np.ndarray, cell_km: float, nx: int, ny: int) -> np.ndarray:
    """[..., 2] integer cell indices of positions; (-1, -1) outside the area."""
    ij = np.floor(xy / cell_km).astype(np.int64)
    ok = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
    ij[~ok] = -1
    return ij


def footprints(
    model: SearchModel,
    xy: np.ndarray,
    heading: np.ndarray,
    alive: np.ndarray,
    uav: np.ndarray | None = None,
    width: int | None = None,
) -> np.ndarray:
    """Cells sensed by each UAV: [N, F, 2] int, padded with -1.

    Rows may also be candidate poses: ``uav`` gives the UAV index of each row (default: row i
    is UAV i), whose swath width is used.  ``width`` is F: the simulator passes
    ``model.footprint_cells`` (the compact bound); the default ``model.footprint_size`` is the
    planners' padding to the searched square.

    ``cell``: the cell under the UAV.  ``swath`` (eq 16): the cell under the UAV plus every cell
    whose centre lies within d/2 of the UAV across the track and within half a cell along it.
    Cells outside the area (the turning margin) are never sensed; a lost UAV senses nothing.
    Cells are listed in row-major order of the searched square.
    """
    n = xy.shape[0]
    f = model.footprint_size if width is None else int(width)
    out = np.full((n, f, 2), -1, dtype=np.int64)
    under = cell_of(xy, model.cell_km, model.nx, model.ny)
    if model.footprint_kind == "cell":
        out[:, 0, :] = under
        out[~alive] = -1
        return out
    c = model.cell_km
    uav = np.arange(n) if uav is None else np.asarray(uav)
    r = model.footprint_radius
    off = np.arange(-r, r + 1)
    for i in range(n):
        if not alive[i]:
            continue
        base = np.floor(xy[i] / c).astype(np.int64)
        mm, nn = np.meshgrid(base[0] + off, base[1] + off, indexing="ij")
        cx, cy = (mm + 0.5) * c - xy[i, 0], (nn + 0.5) * c - xy[i, 1]
        ux, uy = np.cos(heading[i]), np.sin(heading[i])
        along = cx * ux + cy * uy
        across = -cx * uy + cy * ux
        sel = (np.abs(across) <= model.swath_km[uav[i]] / 2.0) & (np.abs(along) <= c / 2.0)
        sel |= (mm == base[0]) & (nn == base[1])
        sel &= (mm >= 0) & (mm < model.nx) & (nn >= 0) & (nn < model.ny)
        cells = np.stack([mm[sel], nn[sel]], axis=-1)
        if len(cells) > f:
            raise RuntimeError(f"footprint of {len(cells)} cells exceeds its capacity {f}")
        out[i, : len(cells)] = cells
    return out


def draw_readings(
    model: SearchModel,
    cells: np.ndarray,
    occupied: np.ndarray,
    key: np.ndarray,
    step: int,
) -> np.ndarray:
    """Bernoulli readings: [N, F, C] int8, 1 detection, 0 none, -1 not sensed for that class.

    Args:
        cells: [N, F, 2] from :func:`footprints` (row i is UAV i).
        occupied: [C, nx, ny] bool, the cell holds a target of that class now.
        key: [2] uint64, the episode's sensor key (:func:`swarmsearch.rng.counter_key`).
        step: the step being simulated (1 for the first).

    The uniform of the reading of cell (m, n) for class k by UAV i is the counter-based
    :func:`~swarmsearch.core.counter_rng.sensor_uniforms_np` of (step, i, k, m·ny + n), so it
    does not depend on which other cells were sensed (common random numbers across planners)
    and costs nothing for the cells nobody senses.
    """
    n, f, _ = cells.shape
    c = model.n_classes
    out = np.full((n, f, c), -1, dtype=np.int8)
    valid = cells[..., 0] >= 0
    ui, fi = np.nonzero(valid)
    if ui.size == 0:
        return out
    m, q = cells[ui, fi, 0], cells[ui, fi, 1]
    for k in range(c):
        carry = model.carries[ui, k]
        occ = occupied[k, m, q]
        prob = np.where(occ, model.pd[k], model.pf[k])
        u = sensor_uniforms_np(key, step, ui, k, m * model.ny + q)
        val = (u < prob).astype(np.int8)
        out[ui[carry], fi[carry], k] = val[carry]
    return out


def likelihood_powers(pd: np.ndarray, pf: np.ndarray, n: int) -> np.ndarray:
    """[C, 4, n + 1] pd^j, (1-pd)^j, pf^j, (1-pf)^j for j = 0..n, by repeated multiplication.

    The Bayes update reads its likelihoods from this table, in NumPy and in the compiled step
    alike, so the two agree bit for bit (``pow`` differs between NumPy and libm in the last bit).
    """
    base = np.stack([pd, 1.0 - pd, pf, 1.0 - pf], axis=1).astype(float)  # [C, 4]
    rep = np.broadcast_to(base[..., None], base.shape + (n + 1,)).copy()
    rep[..., 0] = 1.0
    return np.cumprod(rep, axis=-1)


def reading_counts(
    cells: np.ndarray, readings: np.ndarray, nx: int, ny: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell counts of detections and of non-detections: two [C, nx, ny] int arrays."""
    c = readings.shape[-1]
    det = np.zeros((c, nx, ny), dtype=np.int64)
    miss = np.zeros((c, nx, ny), dtype=np.int64)
    for k in range(c):
        r = readings[..., k]
        hit = r == 1
        no = r == 0
        np.add.at(det[k], (cells[..., 0][hit], cells[..., 1][hit]), 1)
        np.add.at(miss[k], (cells[..., 0][no], cells[..., 1][no]), 1)
    return det, miss


def exclusive_update(
    p: np.ndarray, det: np.ndarray, miss: np.ndarray, powers: np.ndarray, r: int
) -> None:
    """The exclusive Bayes update of one class layer, in place (``tpm.update = "exclusive"``).

    For each cell a with readings, in increasing ``m * ny + n`` order: with the step's
    likelihoods L1 = pd^d (1-pd)^m (a target at a) and L0 = pf^d (1-pf)^m (none there) and
    Z = p_a L1 + (1 - p_a) L0, the cell becomes p_a L1 / Z (eq 7 / 11) and every other cell c of
    the (2r + 1)² block around a becomes min(p_c L0 / Z, 1 - p_a'): Bayes' rule when the block
    holds at most one target, so that "the target is at a" and "it is at c" exclude each other
    (the cap keeps that exclusion where the map's cells sum to more than one, and keeps a
    neighbour off the absorbing value 1).  A miss on a hot cell moves its belief to the
    neighbours the target may have moved to; a detection takes it from them.  Z = 0 (a reading
    impossible under the map) leaves the block as it was.

    Args:
        p: [nx, ny] the predicted layer, updated in place.  det, miss: [nx, ny] counts.
        powers: [4, n + 1] the class's :func:`likelihood_powers` row.
    """
    nx, ny = p.shape
    for lin in np.flatnonzero((det + miss).ravel() > 0).tolist():
        m, q = divmod(lin, ny)
        d, ms = int(det[m, q]), int(miss[m, q])
        l1 = powers[0, d] * powers[1, ms]
        l0 = powers[2, d] * powers[3, ms]
        pa = p[m, q]
        z = pa * l1 + (1.0 - pa) * l0
        if not z > 0.0:
            continue
        f = l0 / z
        own = min(max(pa * l1 / z, 0.0), 1.0)
        blk = p[max(0, m - r):min(nx, m + r + 1), max(0, q - r):min(ny, q + r + 1)]
        np.minimum(blk * f, 1.0 - own, out=blk)
        p[m, q] = own


def bayes_update(
    p: np.ndarray, det: np.ndarray, miss: np.ndarray, pd: np.ndarray, pf: np.ndarray
) -> np.ndarray:
    """Posterior TPM after the step's readings (eq 7 for a detection, eq 11 for none).

    With d detections and m non-detections of a cell in one step the likelihoods multiply:
    ``p' = p·pd^d·(1-pd)^m / (p·pd^d·(1-pd)^m + (1-p)·pf^d·(1-pf)^m)``; d=1, m=0 is eq 7 and
    d=0, m=1 is eq 11.  Cells without readings are returned unchanged.

    Args:
        p: [C, nx, ny] prior for this step (the predicted map).
        det, miss: [C, nx, ny] counts.  pd, pf: [C].
    """
    pd_ = pd[:, None, None]
    pf_ = pf[:, None, None]
    l1 = pd_**det * (1.0 - pd_) ** miss
    l0 = pf_**det * (1.0 - pf_) ** miss
    num = p * l1
    den = num + (1.0 - p) * l0
    out = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), p)
    return np.clip(out, 0.0, 1.0)


def bayes_update_sparse(
    p: np.ndarray,
    cells: np.ndarray,
    readings: np.ndarray,
    pd: np.ndarray,
    pf: np.ndarray,
    powers: np.ndarray | None = None,
    exclusion: int = 0,
) -> np.ndarray:
    """:func:`bayes_update` computed only on the cells that got readings.

    The likelihoods come from :func:`likelihood_powers` (``powers``, built here when not given),
    so the result equals the compiled step's bit for bit, and :func:`bayes_update` to a few ulp.

    ``exclusion = r > 0`` is the ``tpm.update = "exclusive"`` reading (docs/model.md): a sensed
    cell's readings are weighed as if at most one target of the class lies in the
    (2r + 1) x (2r + 1) block around it, so the block's other cells are scaled by L0 / Z
    (:func:`exclusive_update`).  The sensed cells are taken one after another in increasing
    ``m * ny + n`` order, each on the values the ones before it left (sequential Bayes).

    Args:
        p: [C, nx, ny] predicted map.  cells: [N, F, 2].  readings: [N, F, C].
    """
    out = p.copy()
    c = readings.shape[-1]
    if powers is None:
        powers = likelihood_powers(pd, pf, cells.shape[0] * cells.shape[1])
    if exclusion > 0:
        det, miss = reading_counts(cells, readings, p.shape[1], p.shape[2])
        for k in range(c):
            exclusive_update(out[k], det[k], miss[k], powers[k], exclusion)
        return out
    for k in range(c):
        r = readings[..., k]
        sel = r >= 0
        if not sel.any():
            continue
        m, n = cells[..., 0][sel], cells[..., 1][sel]
        lin = m * p.shape[2] + n
        uniq, inv = np.unique(lin, return_inverse=True)
        hit = r[sel] == 1
        det = np.bincount(inv, weights=hit, minlength=uniq.size).astype(np.int64)
        miss = np.bincount(inv, weights=~hit, minlength=uniq.size).astype(np.int64)
        um, un = np.divmod(uniq, p.shape[2])
        pk = p[k, um, un]
        l1 = powers[k, 0, det] * powers[k, 1, miss]
        l0 = powers[k, 2, det] * powers[k, 3, miss]
        num = pk * l1
        den = num + (1.0 - pk) * l0
        v = np.where(den > 0.0, num / np.where(den > 0, den, 1.0), pk)
        out[k, um, un] = np.minimum(np.maximum(v, 0.0), 1.0)
    return out
