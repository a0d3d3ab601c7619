"""Fleet bookkeeping shared by the optimisers: incumbent plans, the others' occupancy grid,
and the exact final scoring pass.  Compiled helpers (``*_nb``) beside NumPy twins (``*_np``).

``occ[c]`` counts the (UAV, step) entries of the current incumbent plans whose cell is c; while
UAV i's candidates are scored, i's own incumbent is taken out so ``occ`` holds the others only
(the overlap term of eq 19).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..core.paths import decode_many_nb, decode_np
from ..core.utility import (
    FOOT_SWATH,
    OBJ_DECLARE,
    Context,
    cell_at,
    cells_np,
    footprints_np,
    njit_norc,
    swath_cells,
    utility_batch_np,
    utility_many_nb,
    utility_scratch,
)


@njit(cache=True)
def occ_update_nb(ctx, occ, pos, hid, i, sign):
    """Add (sign=+1) or remove (-1) UAV i's plan (pos[i] [H, 2]) from the occupancy grid.

    ``occ[:ncell]`` counts the plan's cells (eq 19's overlap); for the declare objective
    ``occ[(1 + k)·ncell + c]`` counts the looks at cell c for class k (every footprint cell, for
    the classes UAV i carries).  The search loops call :func:`occ_add_nb` with their scratch."""
    occ_add_nb(ctx, occ, pos, hid, i, sign, np.empty(max(1, ctx.foot_size), dtype=np.int64))


@njit_norc  # allocates nothing: no reference counts
def occ_add_nb(ctx, occ, pos, hid, i, sign, buf):
    """:func:`occ_update_nb` with a footprint scratch ``buf`` [F]: it allocates nothing, so it
    is compiled without reference counting (see :data:`swarmsearch.core.utility.kernel`)."""
    ncell = ctx.nx * ctx.ny
    declare = ctx.objective == OBJ_DECLARE
    for h in range(pos.shape[1]):
        x = pos[i, h, 0]
        y = pos[i, h, 1]
        c = cell_at(x, y, ctx.cell, ctx.nx, ctx.ny)
        if c >= 0:
            occ[c] += sign
        if not declare:
            continue
        if ctx.foot_kind == FOOT_SWATH:
            nf = swath_cells(
                x, y, ctx.cos_t[i, hid[i, h]], ctx.sin_t[i, hid[i, h]], ctx.cell, ctx.nx, ctx.ny,
                ctx.foot_r, ctx.half_swath[i], buf,
            )
        else:
            nf = 0
            if c >= 0:
                buf[0] = c
                nf = 1
        for f in range(nf):
            for k in range(ctx.carries.shape[1]):
                if ctx.carries[i, k]:
                    occ[(1 + k) * ncell + buf[f]] += sign


@njit(cache=True)
def init_incumbents_nb(ctx, warm):
    """Decode the warm-start plans of the living UAVs and fill the occupancy grid."""
    n, h_len = warm.shape
    acts = warm.copy()
    pos = np.zeros((n, h_len, 2))
    hid = np.full((n, h_len), ctx.joff, dtype=np.int64)
    occ = np.zeros(ctx.occ_len, dtype=np.int64)
    for i in range(n):
        for h in range(h_len):
            pos[i, h, 0] = ctx.xy0[i, 0]
            pos[i, h, 1] = ctx.xy0[i, 1]
        if ctx.alive[i]:
            decode_many_nb(ctx, i, warm[i : i + 1], acts[i : i + 1], pos[i : i + 1], hid[i : i + 1])
            occ_update_nb(ctx, occ, pos, hid, i, np.int64(1))
    return acts, pos, hid, occ


@njit(cache=True)
def others_mask_nb(ctx, i):
    """Mask of the living UAVs other than i."""
    oon = ctx.alive.copy()
    oon[i] = False
    return oon


@njit(cache=True)
def others_masks_nb(alive):
    """[N, N]: row i the mask of the living UAVs other than i (:func:`others_mask_nb` for
    every UAV at once, so the search loops make no call for it)."""
    n = alive.shape[0]
    out = np.zeros((n, n), dtype=np.bool_)
    for i in range(n):
        for j in range(n):
            out[i, j] = alive[j] and j != i
    return out


@njit(cache=True)
def is_stale(changed, scored, i):
    """True when UAV i's incumbent score must be recomputed: never computed (``scored[i]`` < 0)
    or another UAV's plan changed since (``changed[j]`` > ``scored[i]``; both are values of a
    counter the search bumps at every change of plan).  Otherwise re-scoring it would
    recompute the same number from the same plans: the searches skip it (and still count it,
    so the budget and the schedule are unchanged)."""
    if scored[i] < 0:
        return True
    for j in range(changed.shape[0]):
        if j != i and changed[j] > scored[i]:
            return True
    return False


@njit_norc  # allocates nothing: no reference counts
def rescore_nb(ctx, i, acts, pos, hid, occ, oon, vis, buf, one_j, one_t):
    """Take UAV i's incumbent out of ``occ`` and score it against the others ``oon`` [N] (the
    caller re-adds it)."""
    occ_add_nb(ctx, occ, pos, hid, i, np.int64(-1), buf)
    utility_many_nb(
        ctx, i, pos[i : i + 1], hid[i : i + 1], acts[i : i + 1], occ, pos, oon, vis, buf, one_j,
        one_t,
    )
    return one_j[0]


@njit(cache=True)
def final_pass_nb(ctx, acts, pos, hid, occ, vis, buf):
    """Score every living UAV's plan against the others' final plans: ([N] J, [N, 4] terms)."""
    n = acts.shape[0]
    util = np.zeros(n)
    terms = np.zeros((n, 4))
    one_j = np.empty(1)
    one_t = np.empty((1, 4))
    oon = others_masks_nb(ctx.alive)
    for i in range(n):
        if not ctx.alive[i]:
            continue
        util[i] = rescore_nb(ctx, i, acts, pos, hid, occ, oon[i], vis, buf, one_j, one_t)
        terms[i, :] = one_t[0]
        occ_add_nb(ctx, occ, pos, hid, i, np.int64(1), buf)
    return util, terms


@njit(cache=True)
def score_warm_nb(ctx, warm, final):
    """No optimisation (budget too small): decode the warm start, score it if ``final``."""
    acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
    vis = utility_scratch(ctx, ctx.horizon)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    if final:
        util, terms = final_pass_nb(ctx, acts, pos, hid, occ, vis, buf)
    else:
        util = np.zeros(acts.shape[0])
        terms = np.zeros((acts.shape[0], 4))
    return acts, pos, util, terms


# --------------------------------------------------------------------------- NumPy twins
def occ_update_np(
    ctx: Context, occ: np.ndarray, pos: np.ndarray, hid: np.ndarray, i: int | np.integer, sign: int
) -> None:
    c = cells_np(ctx, pos[i, :, 0], pos[i, :, 1])
    np.add.at(occ, c[c >= 0], sign)
    if ctx.objective != OBJ_DECLARE:
        return
    ncell = ctx.nx * ctx.ny
    cells = footprints_np(ctx, i, pos[i, :, 0], pos[i, :, 1], hid[i]).reshape(-1)
    cells = cells[cells >= 0]
    for k in range(ctx.carries.shape[1]):
        if ctx.carries[i, k]:
            np.add.at(occ, (1 + k) * ncell + cells, sign)


def init_incumbents_np(ctx: Context, warm: np.ndarray):
    n, h_len = warm.shape
    acts = warm.copy()
    pos = np.broadcast_to(ctx.xy0[:, None, :], (n, h_len, 2)).copy()
    hid = np.full((n, h_len), ctx.joff, dtype=np.int64)
    occ = np.zeros(ctx.occ_len, dtype=np.int64)
    for i in range(n):
        if ctx.alive[i]:
            a, p, hh = decode_np(ctx, i, warm[i : i + 1])
            acts[i], pos[i], hid[i] = a[0], p[0], hh[0]
            occ_update_np(ctx, occ, pos, hid, i, 1)
    return acts, pos, hid, occ


def others_mask_np(ctx: Context, i: int | np.integer) -> np.ndarray:
    oon = ctx.alive.copy()
    oon[i] = False
    return oon


def score_one_np(ctx, i, acts, pos, hid, occ):
    """Re-score UAV i's incumbent (taking it out of ``occ`` first; the caller puts it back)."""
    occ_update_np(ctx, occ, pos, hid, i, -1)
    j, t = utility_batch_np(
        ctx, i, pos[i : i + 1], hid[i : i + 1], acts[i : i + 1], occ, pos, others_mask_np(ctx, i)
    )
    return float(j[0]), t[0]


def final_pass_np(ctx: Context, acts, pos, hid, occ):
    n = acts.shape[0]
    util = np.zeros(n)
    terms = np.zeros((n, 4))
    for i in range(n):
        if not ctx.alive[i]:
            continue
        util[i], terms[i] = score_one_np(ctx, i, acts, pos, hid, occ)
        occ_update_np(ctx, occ, pos, hid, i, 1)
    return util, terms


def score_warm_np(ctx: Context, warm: np.ndarray, final: bool):
    acts, pos, hid, occ = init_incumbents_np(ctx, warm)
    if final:
        util, terms = final_pass_np(ctx, acts, pos, hid, occ)
    else:
        util, terms = np.zeros(acts.shape[0]), np.zeros((acts.shape[0], 4))
    return acts, pos, util, terms
