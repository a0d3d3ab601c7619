"""The compiled utility (eq 17-21) of a batch of plans: :func:`utility_many_nb`, and the cell
and footprint helpers the planners' kernels share (:func:`cell_at`, :func:`swath_cells`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from .context import FOOT_SWATH, OBJ_DECLARE, THREAT_HINGE

NO_REFCOUNT: dict[str, Any] = {"_nrt": False}
"""numba's option for a kernel compiled without NRT, i.e. without reference counting (see
:func:`njit_norc`)."""


def njit_norc(fn: Any) -> Any:
    """``njit(cache=True)`` without reference counting, for a kernel that allocates nothing and
    keeps no array beyond the call (its callers own every array it touches).  A call that passes
    the Context (24 arrays) then costs ~80 cycles instead of ~2 000 for their reference counts,
    which was a third of a swarm decision (measured, docs/performance.md)."""
    return njit(cache=True, **NO_REFCOUNT)(fn)


# Inner helpers take scalars only: numba reference-counts every array argument of a call, which
# would cost more than the arithmetic here.  Arrays are read into locals once per batch.
@njit(cache=True)
def cell_at(x, y, cell, nx, ny):
    """Flat cell index of a position, -1 outside the search area (the turning margin)."""
    m = math.floor(x / cell)
    n = math.floor(y / cell)
    if m < 0 or m >= nx or n < 0 or n >= ny:
        return -1
    return m * ny + n


@njit(cache=True)
def cell_of(x, y, cell, inv, nx, ny):
    """:func:`cell_at` multiplying by ``inv`` = 1 / cell when that is exact (``Context.cell_inv``
    > 0: cell a power of two, e.g. 0.5 km), else dividing: the same cell, without two
    divisions."""
    m, n = grid_index(x, y, cell, inv)
    if m < 0 or m >= nx or n < 0 or n >= ny:
        return -1
    return m * ny + n


@njit(cache=True)
def grid_index(x, y, cell, inv):
    """(row, column) of a position: x · inv when ``inv`` = 1 / cell is exact, else x / cell."""
    if inv > 0.0:
        return math.floor(x * inv), math.floor(y * inv)
    return math.floor(x / cell), math.floor(y / cell)


@njit(cache=True)
def cell_index(ctx, x, y):
    """:func:`cell_at` with the grid of a context (for code outside the hot loops)."""
    return cell_at(x, y, ctx.cell, ctx.nx, ctx.ny)


@njit(cache=True)
def clamped_at(x, y, cell, nx, ny):
    """Flat index of the area cell nearest to a position (for reading the smoothed map)."""
    m = min(max(math.floor(x / cell), 0), nx - 1)
    n = min(max(math.floor(y / cell), 0), ny - 1)
    return m * ny + n


@njit(cache=True)
def clamped_of(x, y, cell, inv, nx, ny):
    """:func:`clamped_at` multiplying by an exact ``inv`` = 1 / cell, as :func:`cell_of`."""
    m, n = grid_index(x, y, cell, inv)
    m = min(max(m, 0), nx - 1)
    n = min(max(n, 0), ny - 1)
    return m * ny + n


@njit(cache=True)
def swath_cells(x, y, ux, uy, cell, nx, ny, r, half_swath, buf):
    """Cells of the swath footprint (eq 16) at (x, y), heading (ux, uy), into ``buf``.

    Same selection as :func:`swarmsearch.core.sensing.footprints`; returns how many.
    """
    bm = math.floor(x / cell)
    bn = math.floor(y / cell)
    nf = 0
    for dm in range(-r, r + 1):
        mm = bm + dm
        for dn in range(-r, r + 1):
            nn = bn + dn
            if mm < 0 or mm >= nx or nn < 0 or nn >= ny:
                continue
            cx = (mm + 0.5) * cell - x
            cy = (nn + 0.5) * cell - y
            along = cx * ux + cy * uy
            across = -cx * uy + cy * ux
            if (abs(across) <= half_swath and abs(along) <= cell / 2.0) or (dm == 0 and dn == 0):
                buf[nf] = mm * ny + nn
                nf += 1
    return nf


# The per-step terms of eq 19-20 and the utility of eq 21, shared by utility_many_nb and the
# ants' construction, which scores each plan as it grows (issue 25).  They take arrays but
# allocate nothing, so they are compiled without reference counts (njit_norc).
@njit_norc
def others_bits_nb(opos, oon, cell, inv, nx, ny, vis, ocl):
    """For the time-aware overlap: for each cell the steps at which another UAV's plan is
    there, as bits (``vis[ncell + c]``), and each of their cells in ``ocl`` [N·H] (-1: off the
    area or not counted) for :func:`clear_bits_nb`."""
    ncell = nx * ny
    o_len = opos.shape[1]
    for j in range(opos.shape[0]):
        for h2 in range(o_len):
            oc = -1
            if oon[j]:
                oc = cell_of(opos[j, h2, 0], opos[j, h2, 1], cell, inv, nx, ny)
            ocl[j * o_len + h2] = oc
            if oc >= 0:
                vis[ncell + oc] |= np.int64(1) << h2


@njit_norc
def clear_bits_nb(vis, ncell, ocl, n):
    """Undo :func:`others_bits_nb` (``n`` = N·H entries of ``ocl``)."""
    for e in range(n):
        if ocl[e] >= 0:
            vis[ncell + ocl[e]] = 0


@njit_norc
def step_overlap(c, h, w, timed, ovmask, occ, vis, ncell, o_len):
    """1 when a plan's cell c at step h counts as overlap (eq 19): another UAV's plan has it
    (``w`` < 0) or has it within ``w`` steps (``timed``, the bits of :func:`others_bits_nb`)."""
    if c < 0 or not ovmask[c]:
        return 0
    if timed:
        lo = max(0, h - w)
        hi = min(o_len, h + w + 1)
        if hi > lo and (vis[ncell + c] >> lo) & ((np.int64(1) << (hi - lo)) - 1) != 0:
            return 1
        return 0
    return 1 if occ[c] > 0 else 0


@njit_norc
def step_sep(x, y, h, opos, oon, sep2, comm2):
    """How many counted UAVs are closer than the separation or beyond the comm range of
    (x, y) at step h of their plans (eq 15, 19)."""
    n = 0
    for j in range(opos.shape[0]):
        if oon[j]:
            dx = x - opos[j, h, 0]
            dy = y - opos[j, h, 1]
            d2 = dx * dx + dy * dy
            if d2 < sep2 or d2 > comm2:
                n += 1
    return n


@njit_norc
def step_threat(x, y, th, hinge):
    """A step's threat term of eq 20, at most 1: the hinge 1 - L/L_safe summed over the disks
    it is inside, or (``paper``) L_safe / (L + L_safe) of the nearest."""
    s = 0.0
    for m in range(th.shape[0]):
        dx = x - th[m, 0]
        dy = y - th[m, 1]
        d2 = dx * dx + dy * dy
        ls = th[m, 2]
        if hinge:  # far outside the disk: no square root (it adds nothing)
            if ls > 0.0 and d2 < ls * ls * 1.000001:
                dist = math.sqrt(d2)
                if dist < ls:
                    s += 1.0 - dist / ls
            continue
        dist = math.sqrt(d2)
        if ls > 0.0:
            s = max(s, ls / (dist + ls))
    return min(s, 1.0)


@njit_norc
def plan_utility(ctx, i, rev, tail, turn, nov, nsep, wsum, h_len, n_oth):
    """(J, J_p, E_c, C_c, W_c) of one plan from its sums: eq 17's revenue ``rev`` and the value
    to go ``tail``, eq 18's turning, eq 19's overlap and separation counts, eq 20's threats."""
    declare = ctx.objective == OBJ_DECLARE
    if declare:
        jp = rev + tail
    else:
        jp = (1.0 - ctx.zeta) * rev / ctx.vnorm[i] + ctx.zeta * tail
    ec = 1.0 - ctx.turn_share
    if ctx.max_turn > 0.0:
        ec += ctx.turn_share * turn / (h_len * ctx.max_turn)
    cc = ctx.c_coll * nov / h_len + ctx.c_sep * nsep / (h_len * max(1, n_oth))
    wc = ctx.w_threat * wsum / h_len
    if declare:
        cost = ctx.omega2 * ec + ctx.omega3 * cc + ctx.omega4 * wc
        j = ctx.omega1 * jp - ctx.cost_scale * cost
    else:
        j = ctx.omega1 * jp - ctx.omega2 * ec - ctx.omega3 * cc - ctx.omega4 * wc
    return j, jp, ec, cc, wc


@njit(cache=True)
def utility_scratch(ctx, h_len=-1):
    """The zeroed scratch :func:`utility_many_nb` needs (its ``vis``) for plans of ``h_len``
    steps (default ``ctx.horizon``): per cell the looks of the plan being scored, then per cell
    the other UAVs' planned steps as bits, then room for the plan's cells and the others'."""
    h = ctx.horizon if h_len < 0 else h_len
    ncell = ctx.nx * ctx.ny
    return np.zeros(2 * ncell + h * (max(1, ctx.foot_size) + 1) + ctx.n_uavs * h, dtype=np.int64)


@njit_norc  # no reference counts: it allocates nothing
def utility_many_nb(ctx, i, pos, hid, acts, occ, opos, oon, vis, buf, out_j, out_t):
    """Utility J_i (eq 21) of P plans of UAV i into out_j [P]; terms J_p, E_c, C_c, W_c into
    out_t [P, 4].

    Args:
        pos: [P, H, 2] planned positions.  hid: [P, H] heading indices.  acts: [P, H] actions.
        occ: [ncell] how many (UAV, step) entries of the other UAVs' plans fall in each cell.
        opos: [N, H, 2] the other UAVs' planned positions; oon: [N] which of them count.
        vis: [2·ncell] zeros (scratch, left zero: :func:`utility_scratch`).  buf: [F] scratch.
    """
    n_p, h_len = acts.shape
    cell = ctx.cell
    inv = ctx.cell_inv
    nx = ctx.nx
    ny = ctx.ny
    val = ctx.val
    disc = ctx.disc_pow
    carr = ctx.carries[i]
    ncls = val.shape[0]
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    swath = ctx.foot_kind == FOOT_SWATH
    r = ctx.foot_r
    hs = ctx.half_swath[i]
    phi = ctx.phi[i]
    turn_abs = ctx.turn_abs
    ovmask = ctx.ovmask
    th = ctx.threats
    nth = th.shape[0]
    hinge = ctx.threat_form == THREAT_HINGE
    declare = ctx.objective == OBJ_DECLARE
    vtab = ctx.vtab
    nl = ctx.n_looks
    sep2 = ctx.sep2
    comm2 = ctx.comm2
    ncell = nx * ny
    n_oth = np.int64(0)  # typed, not literals (also nov, nsep): one plan_utility specialisation
    for j in range(oon.shape[0]):
        if oon[j]:
            n_oth += 1
    # once per batch, what the other UAVs' plans imply for the time-aware overlap: for each cell
    # the steps at which one of them is there, as bits (vis[ncell + c]; cleared at the end)
    w = ctx.ov_window
    timed = not declare and w >= 0
    n_o = opos.shape[0]
    o_len = opos.shape[1]
    if timed and o_len > 62:
        raise ValueError("utility_many_nb: the time-aware overlap needs plans of <= 62 steps")
    fs = buf.shape[0]
    n_tmp = h_len * fs + h_len + n_o * o_len
    if vis.shape[0] < 2 * ncell + n_tmp:
        raise ValueError("utility_many_nb: vis too short for these plans (utility_scratch)")
    tmp = vis[2 * ncell : 2 * ncell + n_tmp]
    seen = tmp[: h_len * fs]  # the cells the plan being scored looked at, to clean vis
    pcell = tmp[h_len * fs : h_len * fs + h_len]  # its cell at each step
    ocl = tmp[h_len * fs + h_len :]  # the others' cells at each step (-1: off the area)
    if timed:
        others_bits_nb(opos, oon, cell, inv, nx, ny, vis, ocl)
    for q in range(n_p):
        # J_p: eq 17's revenue of every sensed cell, discounted by earlier looks within the plan;
        # declare: the change in expected declarations (and first detections) this plan's looks
        # make on top of the other UAVs' planned looks at the same cells
        rev = 0.0
        n_seen = 0
        for h in range(h_len):
            x = pos[q, h, 0]
            y = pos[q, h, 1]
            pc = cell_of(x, y, cell, inv, nx, ny)
            pcell[h] = pc
            if swath:
                nf = swath_cells(x, y, cos_r[hid[q, h]], sin_r[hid[q, h]], cell, nx, ny, r, hs, buf)
            else:
                nf = 0
                if pc >= 0:
                    buf[0] = pc
                    nf = 1
            for f in range(nf):
                c = buf[f]
                seen[n_seen] = c
                n_seen += 1
                nlook = vis[c]
                for k in range(ncls):
                    if carr[k]:
                        if declare:
                            n0 = occ[(1 + k) * ncell + c] + nlook
                            rev += vtab[k, c, min(n0 + 1, nl)] - vtab[k, c, min(n0, nl)]
                        else:
                            rev += val[k, c] * disc[k, nlook]
                vis[c] = nlook + 1
        for e in range(n_seen):  # leave the scratch clean for the next plan
            vis[seen[e]] = 0
        tail = phi[clamped_of(pos[q, h_len - 1, 0], pos[q, h_len - 1, 1], cell, inv, nx, ny)]
        # E_c, eq 18: flight time (constant at constant speed) and turning
        turn = 0.0
        for h in range(h_len):
            turn += turn_abs[acts[q, h]]
        # C_c, eq 19: cells the others also plan to visit (declare: coordination is in J_p);
        # separation / comm range (eq 15).  W_c, eq 20: threat disks of radius kappa·R_T
        nov = np.int64(0)
        nsep = np.int64(0)
        wsum = 0.0
        for h in range(h_len):
            x = pos[q, h, 0]
            y = pos[q, h, 1]
            if not declare:
                nov += step_overlap(pcell[h], h, w, timed, ovmask, occ, vis, ncell, o_len)
            nsep += step_sep(x, y, h, opos, oon, sep2, comm2)
            if nth > 0:
                wsum += step_threat(x, y, th, hinge)
        jj, jp, ec, cc, wc = plan_utility(ctx, i, rev, tail, turn, nov, nsep, wsum, h_len, n_oth)
        out_t[q, 0] = jp
        out_t[q, 1] = ec
        out_t[q, 2] = cc
        out_t[q, 3] = wc
        out_j[q] = jj
    if timed:  # leave the scratch clean
        clear_bits_nb(vis, ncell, ocl, n_o * o_len)


@njit(cache=True)
def utility_batch_nb(ctx, i, pos, hid, acts, occ, opos, oon):
    """Compiled twin of :func:`utility_batch_np`: ([P] J, [P, 4] terms)."""
    p = pos.shape[0]
    out = np.empty(p)
    terms = np.empty((p, 4))
    vis = utility_scratch(ctx, max(pos.shape[1], opos.shape[1]))
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    utility_many_nb(ctx, i, pos, hid, acts, occ, opos, oon, vis, buf, out, terms)
    return out, terms
