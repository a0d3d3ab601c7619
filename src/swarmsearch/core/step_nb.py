"""The compiled simulator step: one call per step does everything but the association rules.

:func:`sim_step_nb` is the twin of :meth:`swarmsearch.core.sim.Simulator._step_numpy` (the
NumPy reference, kept selectable as ``Simulator(..., backend="numpy")``).  In the reference's
order it repairs infeasible actions, moves the UAVs (eq 15) and the formations, lists the
footprints (eq 16), predicts the map (eq 6 or the diffusion), hands last step's contacts off,
draws the readings from the counter-based uniforms, applies Bayes (eq 7, 11), notes first
detections, declares contacts, checks the threat disks (eq 20), counts separations, and
finally computes the next state's feasible actions.  It performs the same floating-point
operations in the same order as the reference (likelihood powers from the same table, libm's
``cos``/``sin``/``hypot``, which NumPy's agree with on this platform), so the two give the same
bits; tests/test_step_kernel.py checks whole episodes.

Rules stay in Python: the call returns the contacts it declared (class, cell, target, kind, p)
and the simulator applies the rules to them in order.  Declarations never read the map a rule
writes (they use this step's posterior), so the order change is exact.

Packed scalars (see :data:`PAR_F`, :data:`PAR_I`, :data:`CNT`): they keep the call to a few
dozen arguments (numba unboxes each argument, ≈ 60 ns per array).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .counter_rng import cell_uniform, step_key
from .tpm import SHARES_TINY
from .utility import swath_cells

# float parameters
PAR_F = (
    "cell", "width", "height", "x0", "x1", "y0", "y1", "dt_h", "q", "tau1", "thr", "bg",
    "min_sep", "comm", "max_turn", "loss_prob", "threat_r",
)
# int parameters
PAR_I = ("nx", "ny", "paper_pred", "swath", "foot_r", "foot_f", "threats_on", "grid", "stay",
         "excl", "headings", "hsub")
# int64 state counters
CNT = (
    "t", "false", "duplicate", "steps_in_threat", "uavs_lost", "separation", "comm",
    "airspace", "n_threats", "n_handoff", "n_new",
)
(F_CELL, F_W, F_H, F_X0, F_X1, F_Y0, F_Y1, F_DT, F_Q, F_TAU1, F_THR, F_BG, F_MINSEP, F_COMM,
 F_MAXTURN, F_LOSS, F_THREATR) = range(len(PAR_F))
(I_NX, I_NY, I_PAPER, I_SWATH, I_FR, I_FF, I_THREATS, I_GRID, I_STAY, I_EXCL, I_HEADINGS,
 I_HSUB) = range(len(PAR_I))
(C_T, C_FALSE, C_DUP, C_INTHREAT, C_LOST, C_SEP, C_COMM, C_AIR, C_NTH, C_NHO,
 C_NEW) = range(len(CNT))
KIND_TRUE, KIND_DUPLICATE, KIND_FALSE = 0, 1, 2
KINDS = ("true", "duplicate", "false")


@njit(cache=True, inline="always")
def wrap(a):
    """:func:`swarmsearch.core.kinematics.wrap_angle` of a scalar."""
    return -((-a + math.pi) % (2.0 * math.pi) - math.pi)


@njit(cache=True)
def safe_nb(x, y, h, step, max_turn, r, rc, x0, x1, y0, y1):
    """:func:`swarmsearch.core.kinematics.safe` of one state; r, rc: the loop circle's radius
    and centre offset, step / (2 sin(max_turn/2)) and step / (2 tan(max_turn/2))."""
    for side in (1.0, -1.0):
        h1 = h + side * max_turn
        c = math.cos(h1)
        s = math.sin(h1)
        cx = x + 0.5 * step * c - side * rc * s
        cy = y + 0.5 * step * s + side * rc * c
        if (x0 <= cx - r) and (cx + r <= x1) and (y0 <= cy - r) and (cy + r <= y1):
            return True
    return False


@njit(cache=True)
def grid_move_nb(x, y, h, a, dist, nd, stay=0):
    """:func:`swarmsearch.core.kinematics.grid_step` of one UAV on a grid of ``nd``
    directions: (x, y, heading before wrapping) after turn action ``a`` from the grid-aligned
    heading ``h``.  With ``stay``, action 0 (``kinematics.STAY_ACTION``) moves by 0 and keeps
    ``h`` (the caller does not wrap it again)."""
    if stay and a == 0:
        return x + dist * 0.0, y + dist * 0.0, h
    unit = 2.0 * math.pi / nd
    d0 = np.int64(np.rint(h / unit)) % nd
    d = (d0 + a - nd // 2) % nd
    ang = d * unit
    return x + dist * np.rint(math.cos(ang)), y + dist * np.rint(math.sin(ang)), ang


@njit(cache=True)
def grid_feasible_nb(uav_xy, uav_h, step_km, n_act, nd, parf, feas, stay=0):
    """:func:`swarmsearch.core.kinematics.grid_feasible` into ``feas`` [N, K]."""
    x0, x1, y0, y1 = parf[F_X0], parf[F_X1], parf[F_Y0], parf[F_Y1]
    for i in range(uav_xy.shape[0]):
        feas[i, 0] = False
        for a in range(0 if stay else 1, n_act):
            px, py, _ = grid_move_nb(uav_xy[i, 0], uav_xy[i, 1], uav_h[i], a, step_km[i], nd,
                                     stay)
            feas[i, a] = (px >= x0) and (px <= x1) and (py >= y0) and (py <= y1)


@njit(cache=True)
def feasible_nb(uav_xy, uav_h, step_km, turns, parf, feas, nd=0, stay=0):
    """:func:`swarmsearch.core.kinematics.feasible_mask` into ``feas`` [N, K] (a grid of
    ``nd`` directions when nd > 0, with the stay action when ``stay``)."""
    if nd > 0:
        grid_feasible_nb(uav_xy, uav_h, step_km, turns.shape[0], nd, parf, feas, stay)
        return
    x0, x1, y0, y1 = parf[F_X0], parf[F_X1], parf[F_Y0], parf[F_Y1]
    mt = parf[F_MAXTURN]
    s2 = 2.0 * math.sin(mt / 2.0)
    t2 = 2.0 * math.tan(mt / 2.0)
    for i in range(uav_xy.shape[0]):
        r = step_km[i] / s2
        rc = step_km[i] / t2
        for a in range(turns.shape[0]):
            h = uav_h[i] + turns[a]
            nx_ = uav_xy[i, 0] + step_km[i] * math.cos(h)
            ny_ = uav_xy[i, 1] + step_km[i] * math.sin(h)
            ok = (nx_ >= x0) and (nx_ <= x1) and (ny_ >= y0) and (ny_ <= y1)
            feas[i, a] = ok and safe_nb(nx_, ny_, wrap(h), step_km[i], mt, r, rc, x0, x1, y0, y1)


@njit(cache=True)
def fallback_nb(x, y, h, step, turns, parf, nd=0, stay=0):
    """:func:`swarmsearch.core.kinematics.fallback_action` of one UAV."""
    best, arg = -np.inf, 0
    for a in range(turns.shape[0]):
        if nd > 0:
            px, py, _ = grid_move_nb(x, y, h, a, step, nd, stay)
        else:
            hh = h + turns[a]
            px = x + step * math.cos(hh)
            py = y + step * math.sin(hh)
        d = min(px - parf[F_X0], parf[F_X1] - px, py - parf[F_Y0], parf[F_Y1] - py)
        if d > best:
            best, arg = d, a
    return arg


@njit(cache=True)
def footprint_nb(x, y, h, alive, half_swath, pari, parf, out):
    """:func:`swarmsearch.core.sensing.footprints` of one UAV into ``out`` [F, 2] (-1 padded)."""
    out[:] = -1
    if not alive:
        return
    c = parf[F_CELL]
    nx, ny = pari[I_NX], pari[I_NY]
    bm = np.int64(math.floor(x / c))
    bn = np.int64(math.floor(y / c))
    if pari[I_SWATH] == 0:
        if 0 <= bm < nx and 0 <= bn < ny:
            out[0, 0] = bm
            out[0, 1] = bn
        return
    r = pari[I_FR]
    buf = np.empty((2 * r + 1) ** 2, dtype=np.int64)
    nf = swath_cells(x, y, math.cos(h), math.sin(h), c, nx, ny, r, half_swath, buf)
    if nf > out.shape[0]:
        raise RuntimeError("footprint exceeds its capacity")
    for f in range(nf):
        out[f, 0] = buf[f] // ny
        out[f, 1] = buf[f] % ny


@njit(cache=True)
def _sync_shares_nb(tpm, layers, usum):
    """Bring the heading shares in line with the map (the first step of
    :func:`swarmsearch.core.tpm.predict_headings`) where it changed: a cell whose map value is not
    bit for bit the sum its shares had at the last prediction (``usum``, NaN before the first)
    gets its shares scaled by p / (their sum), or p / K each when it had none.  Elsewhere that
    ratio is exactly 1 and the scaling a no-op, so skipping those cells keeps the reference's
    bits (but for a sum in (0, ``SHARES_TINY``], which the reference resets to p / K); the Bayes
    update, the rules and the cap at 1 all show up as such a mismatch."""
    ncls, kn, nx, ny = layers.shape
    n = nx * ny
    flat = layers.reshape(ncls * kn * n)
    for c in range(ncls):
        p_c = tpm[c].reshape(n)
        u_c = usum[c].reshape(n)
        base = c * kn * n
        for j0 in range(0, n, 64):  # a branch-free test per chunk of 64 cells (it vectorises)
            j1 = min(n, j0 + 64)
            p_j = p_c[j0:j1]
            u_j = u_c[j0:j1]
            same = True
            for i in range(j1 - j0):
                same &= (p_j[i] == u_j[i]) & ((p_j[i] > SHARES_TINY) | (p_j[i] == 0.0))
            if same:
                continue
            for i in range(j0, j1):
                p = p_c[i]
                if p == u_c[i] and (p > SHARES_TINY or p == 0.0):
                    continue
                s = flat[base + i]
                for k in range(1, kn):
                    s += flat[base + k * n + i]
                if s > SHARES_TINY:
                    r = p / s
                    for k in range(kn):
                        flat[base + k * n + i] = flat[base + k * n + i] * r
                else:
                    v = p / kn if p > 0.0 else 0.0
                    for k in range(kn):
                        flat[base + k * n + i] = v


@njit(cache=True)
def _advect_row_nb(src, dst, m, nx, ny, ax, bx, px, ay, by, py, row):
    """Row m of :func:`_advect_rows_nb`, exactly as the reference: its x pass (the outflow kept
    on the edge row) into ``row`` [ny], then its y pass (the outflow kept on the edge column)."""
    i0 = m * ny
    up = m - 1 if px else m + 1  # the upwind row
    if 0 <= up < nx:
        j0 = up * ny
        for q in range(ny):
            row[q] = bx * src[i0 + q] + ax * src[j0 + q]
    else:
        for q in range(ny):
            row[q] = bx * src[i0 + q]
    if (px and m == nx - 1) or (not px and m == 0):
        for q in range(ny):
            row[q] += ax * src[i0 + q]
    if py:
        dst[i0] = by * row[0]
        for q in range(1, ny):
            dst[i0 + q] = by * row[q] + ay * row[q - 1]
        dst[i0 + ny - 1] += ay * row[ny - 1]
    else:
        for q in range(ny - 1):
            dst[i0 + q] = by * row[q] + ay * row[q + 1]
        dst[i0 + ny - 1] = by * row[ny - 1]
        dst[i0] += ay * row[0]


@njit(cache=True)
def _advect_rows_nb(src, dst, m0, m1, nx, ny, cx, cy, row):
    """Rows m0..m1-1 of one heading's share ``src`` (flat [nx·ny]) moved by Courant numbers
    (cx, cy), into the same rows of ``dst``: the reference's x pass then y pass
    (:func:`swarmsearch.core.tpm._advect`), the same bits.  Off the area's edge a cell is
    by·(bx·src[i] + ax·src[i+dx]) + ay·(bx·src[i+dy] + ax·src[i+dx+dy]) — the x pass's value at
    the cell and at its upwind neighbour, combined as the y pass combines them — in one loop over
    offset views (it vectorises; offset indices src[i - ny] do not); the edge rows
    (:func:`_advect_row_nb`) and the edge columns, where the reference keeps the outflow, after.
    ``row`` [ny] is scratch."""
    n = nx * ny
    ax = abs(cx)
    bx = 1.0 - ax
    px = cx > 0.0
    ay = abs(cy)
    by = 1.0 - ay
    py = cy > 0.0
    if nx < 3 or ny < 3:
        for m in range(m0, m1):
            _advect_row_nb(src, dst, m, nx, ny, ax, bx, px, ay, by, py, row)
        return
    dx = -ny if px else ny
    dy = -1 if py else 1
    lo = max(0, -dx, -dy, -dx - dy, m0 * ny)
    hi = min(n - max(0, dx, dy, dx + dy), m1 * ny)
    if hi > lo:
        o = dst[lo:hi]
        a0 = src[lo:hi]
        a1 = src[lo + dx:hi + dx]
        a2 = src[lo + dy:hi + dy]
        a3 = src[lo + dx + dy:hi + dx + dy]
        for i in range(hi - lo):
            o[i] = by * (bx * a0[i] + ax * a1[i]) + ay * (bx * a2[i] + ax * a3[i])
    if m0 == 0:
        _advect_row_nb(src, dst, 0, nx, ny, ax, bx, px, ay, by, py, row)
    if m1 == nx:
        _advect_row_nb(src, dst, nx - 1, nx, ny, ax, bx, px, ay, by, py, row)
    # the edge columns of the other rows (their x pass has an upwind row: no edge term)
    if py:
        for m in range(max(m0, 1), min(m1, nx - 1)):
            i = m * ny
            dst[i] = by * (bx * src[i] + ax * src[i + dx])
            j = i + ny - 1
            t = bx * src[j] + ax * src[j + dx]
            dst[j] = (by * t + ay * (bx * src[j - 1] + ax * src[j - 1 + dx])) + ay * t
    else:
        for m in range(max(m0, 1), min(m1, nx - 1)):
            j = m * ny + ny - 1
            dst[j] = by * (bx * src[j] + ax * src[j + dx])
            i = m * ny
            t = bx * src[i] + ax * src[i + dx]
            dst[i] = (by * t + ay * (bx * src[i + 1] + ax * src[i + 1 + dx])) + ay * t


BLOCK_CELLS = 4096  # predict_headings_nb moves the shares in row blocks of about this many cells


@njit(cache=True)
def predict_headings_nb(tpm, layers, out, usum, courant, n_sub, pred):
    """The compiled :func:`swarmsearch.core.tpm.predict_headings`, the same bits.

    The heading shares ``layers`` [C, K, nx, ny] (C-contiguous) are synced to ``tpm`` where the
    map changed (:func:`_sync_shares_nb`), then moved ``n_sub`` times by ``courant / n_sub``
    (:func:`_advect_rows_nb`) into ``out`` (same shape: the caller swaps the two; ``layers`` is
    scratch after).  The last move runs block of rows by block of rows, every heading of a block
    before the next block, so a block's shares and its sums stay in cache.  ``pred`` gets the sum
    over headings (in order) capped at 1, and ``usum`` [C, nx, ny] the uncapped sum (the next
    call's record of which cells changed; NaN at first)."""
    ncls, kn, nx, ny = layers.shape
    n = nx * ny
    _sync_shares_nb(tpm, layers, usum)
    row = np.empty(ny)
    div = float(n_sub)
    src = layers.reshape(ncls * kn, n)
    dst = out.reshape(ncls * kn, n)
    for _ in range(n_sub - 1):
        for j in range(ncls * kn):
            k = j % kn
            _advect_rows_nb(src[j], dst[j], 0, nx, nx, ny, courant[k, 0] / div,
                            courant[k, 1] / div, row)
            s_j = src[j]
            d_j = dst[j]
            for i in range(n):
                s_j[i] = d_j[i]
    rows = max(1, BLOCK_CELLS // ny)
    for c in range(ncls):
        acc = usum[c].reshape(n)
        p_c = pred[c].reshape(n)
        for m0 in range(0, nx, rows):
            m1 = min(nx, m0 + rows)
            i0 = m0 * ny
            i1 = m1 * ny
            a_b = acc[i0:i1]  # views, not offset indices: the loops vectorise
            for k in range(kn):
                d_k = dst[c * kn + k]
                _advect_rows_nb(src[c * kn + k], d_k, m0, m1, nx, ny, courant[k, 0] / div,
                                courant[k, 1] / div, row)
                d_b = d_k[i0:i1]
                if k == 0:
                    for i in range(i1 - i0):
                        a_b[i] = d_b[i]
                else:
                    for i in range(i1 - i0):
                        a_b[i] += d_b[i]
            p_b = p_c[i0:i1]
            for i in range(i1 - i0):
                v = a_b[i]
                p_b[i] = 1.0 if v > 1.0 else v  # np.minimum(v, 1.0) of a number


@njit(cache=True)
def sim_step_nb(
    acts_in, turns, step_km, carries, powers, half_swath, threat_cls, key, parf, pari,
    uav_xy, uav_h, alive, path_km, tgt_ref, tgt_vel, tgt_off, tgt_group, tgt_cls,
    tpm, pred, post, search_mask, feas, first_found, first_detected,
    handoff, threats, threat_u, cnt, min_sep, found_s, det_s, false_s,
    acts, cells, reads, new_c, new_p, lost, tcell, det, miss,
):
    """One simulator step in place; returns the number of contacts declared (rows of new_c),
    or -1 (and changes nothing) when an action is out of range.

    Args (state arrays are updated in place; shapes as in :class:`~swarmsearch.core.sim.Simulator`):
        acts_in: [N] requested actions (validated).  turns [K], step_km [N], carries [N, C],
            powers [C, 4, L] (:func:`~swarmsearch.core.sensing.likelihood_powers`),
            half_swath [N], threat_cls [C] bool, key [2] uint64, parf / pari (PAR_F / PAR_I).
        tpm: [C, nx, ny] the map before the step (read).  pred, post: outputs [C, nx, ny].
        handoff: [H, 3] cells of last step's contacts (count cnt[C_NHO]), replaced by this
            step's.  threats: [M, 3] disks (count cnt[C_NTH]), room for this step's.
        threat_u: [T, N] the threat stream's uniforms.  min_sep: [1].
        found_s, det_s, false_s: [T + 1] series.  acts: [N] flown actions (out).
        cells [N, F, 2], reads [N, F, C] (out).  new_c [H, 5] (class, m, n, target, kind),
        new_p [H] (out).  lost: [N] bool (out).  tcell: [K, 2] scratch.
        det, miss: [C, nx·ny] int64 scratch, zero on entry and on return.
        With ``tpm.prediction = "headings"`` (``pari[I_HEADINGS]``) ``pred`` must hold the
        prediction on entry: the caller runs :func:`predict_headings_nb` first (a kernel of its
        own, so this one stays small to compile; the prediction reads only ``tpm``).
    """
    n = uav_xy.shape[0]
    ncls, nx, ny = tpm.shape
    ff = cells.shape[1]
    cell = parf[F_CELL]
    t = cnt[C_T]
    step = t + 1
    for i in range(n):
        if acts_in[i] < 0 or acts_in[i] >= turns.shape[0]:
            return -1  # nothing changed; the caller raises

    # --- repair infeasible actions (feas holds the current state's mask)
    for i in range(n):
        a = acts_in[i]
        if not feas[i, a]:
            best, arg = -1, -1
            for b in range(turns.shape[0]):
                if feas[i, b]:
                    d = abs(b - a)
                    if arg < 0 or d < best:
                        best, arg = d, b
            if arg < 0:
                arg = fallback_nb(uav_xy[i, 0], uav_xy[i, 1], uav_h[i], step_km[i], turns, parf,
                                  pari[I_GRID], pari[I_STAY])
            a = arg
        acts[i] = a

    # --- pose (eq 15), airspace and path
    for i in range(n):
        turn = turns[acts[i]] if alive[i] else 0.0
        dist = step_km[i] if alive[i] else 0.0
        hover = False  # a grid's stay keeps the heading bit for bit (no wrap)
        if pari[I_GRID] > 0:
            ga = acts[i] if alive[i] else turns.shape[0] // 2
            hover = pari[I_STAY] > 0 and ga == 0
            x, y, h = grid_move_nb(uav_xy[i, 0], uav_xy[i, 1], uav_h[i], ga, dist,
                                   pari[I_GRID], pari[I_STAY])
        else:
            h = uav_h[i] + turn
            x = uav_xy[i, 0] + dist * math.cos(h)
            y = uav_xy[i, 1] + dist * math.sin(h)
        ins = (x >= parf[F_X0]) and (x <= parf[F_X1]) and (y >= parf[F_Y0]) and (y <= parf[F_Y1])
        if alive[i] and not ins:
            cnt[C_AIR] += 1
        path_km[i] += math.hypot(x - uav_xy[i, 0], y - uav_xy[i, 1])
        uav_xy[i, 0] = x
        uav_xy[i, 1] = y
        uav_h[i] = h if hover else wrap(h)

    # --- formations move, reflecting at the edges
    eps = 1e-9
    dt_h = parf[F_DT]
    for g in range(tgt_ref.shape[0]):
        for ax in range(2):
            hi = parf[F_W] if ax == 0 else parf[F_H]
            base = tgt_ref[g, ax] + tgt_vel[g, ax] * dt_h
            flip = False
            for k in range(tgt_off.shape[0]):
                if tgt_group[k] == g:
                    v = base + tgt_off[k, ax]
                    if v < 0.0 or v >= hi - eps:
                        flip = True
            if flip:
                tgt_vel[g, ax] = -tgt_vel[g, ax]
        for ax in range(2):
            tgt_ref[g, ax] += tgt_vel[g, ax] * dt_h
    for k in range(tgt_off.shape[0]):
        for ax in range(2):
            lim = nx - 1 if ax == 0 else ny - 1
            v = np.int64(math.floor((tgt_ref[tgt_group[k], ax] + tgt_off[k, ax]) / cell))
            tcell[k, ax] = min(max(v, 0), lim)

    # --- footprints (eq 16)
    for i in range(n):
        footprint_nb(uav_xy[i, 0], uav_xy[i, 1], uav_h[i], alive[i], half_swath[i], pari, parf,
                     cells[i])

    # --- prediction (eq 6 or the diffusion), then the hand-off of last step's contacts
    if pari[I_PAPER] == 1:
        tau1 = parf[F_TAU1]
        for k in range(ncls):
            for m in range(nx):
                for q in range(ny):
                    pred[k, m, q] = tau1 * tpm[k, m, q]
        for i in range(n):
            for f in range(ff):
                m = cells[i, f, 0]
                if m < 0:
                    continue
                for k in range(ncls):
                    if carries[i, k]:
                        pred[k, m, cells[i, f, 1]] = tpm[k, m, cells[i, f, 1]]
    elif pari[I_HEADINGS] == 1:
        pass  # pred is already the headings prediction (predict_headings_nb, called before)
    else:
        qq = parf[F_Q]
        if qq <= 0.0:
            pred[:] = tpm
        else:
            a1 = 1.0 - qq
            a2 = 0.25 * qq
            for k in range(ncls):
                for m in range(nx):
                    for q in range(ny):
                        p = tpm[k, m, q]
                        v = 4.0 * p
                        if m > 0:
                            v += tpm[k, m - 1, q] - p
                        if m < nx - 1:
                            v += tpm[k, m + 1, q] - p
                        if q > 0:
                            v += tpm[k, m, q - 1] - p
                        if q < ny - 1:
                            v += tpm[k, m, q + 1] - p
                        pred[k, m, q] = max(a1 * p + a2 * v, 0.0)
    bg = parf[F_BG]
    for h_ in range(cnt[C_NHO]):
        k, ci, cj = handoff[h_, 0], handoff[h_, 1], handoff[h_, 2]
        for m in range(max(0, ci - 1), min(nx, ci + 2)):
            for q in range(max(0, cj - 1), min(ny, cj + 2)):
                pred[k, m, q] = min(pred[k, m, q], bg)
    cnt[C_NHO] = 0

    # --- readings from the counter-based uniforms, then Bayes (eq 7, 11) into post
    sk = step_key(key, step)
    for i in range(n):
        for f in range(ff):
            m = cells[i, f, 0]
            for k in range(ncls):
                reads[i, f, k] = -1
            if m < 0:
                continue
            q = cells[i, f, 1]
            for k in range(ncls):
                if not carries[i, k]:
                    continue
                occ = False
                for j in range(tgt_cls.shape[0]):
                    if tgt_cls[j] == k and tcell[j, 0] == m and tcell[j, 1] == q:
                        occ = True
                        break
                prob = powers[k, 0, 1] if occ else powers[k, 2, 1]
                u = cell_uniform(sk, i, k, m * ny + q)
                reads[i, f, k] = 1 if u < prob else 0
    post[:] = pred
    for i in range(n):
        for f in range(ff):
            m = cells[i, f, 0]
            if m < 0:
                continue
            lin = m * ny + cells[i, f, 1]
            for k in range(ncls):
                r = reads[i, f, k]
                if r == 1:
                    det[k, lin] += 1
                elif r == 0:
                    miss[k, lin] += 1
    excl = pari[I_EXCL]
    if excl > 0:  # tpm.update = "exclusive": sequential, in m * ny + n order (sensing.py)
        seen = np.empty(n * ff, dtype=np.int64)  # the read cells, sorted: no pass over the map
        ns = 0
        for i in range(n):
            for f in range(ff):
                if cells[i, f, 0] >= 0:
                    seen[ns] = cells[i, f, 0] * ny + cells[i, f, 1]
                    ns += 1
        seen = np.sort(seen[:ns])
        for k in range(ncls):
            for z_ in range(ns):
                lin = seen[z_]
                d = det[k, lin]
                ms = miss[k, lin]
                if d == 0 and ms == 0:
                    continue
                det[k, lin] = 0
                miss[k, lin] = 0
                m = lin // ny
                q = lin % ny
                l1 = powers[k, 0, d] * powers[k, 1, ms]
                l0 = powers[k, 2, d] * powers[k, 3, ms]
                pa = post[k, m, q]
                z = pa * l1 + (1.0 - pa) * l0
                if not z > 0.0:
                    continue
                fz = l0 / z
                own = min(max(pa * l1 / z, 0.0), 1.0)
                cap = 1.0 - own
                for mm in range(max(0, m - excl), min(nx, m + excl + 1)):
                    for qq_ in range(max(0, q - excl), min(ny, q + excl + 1)):
                        post[k, mm, qq_] = min(post[k, mm, qq_] * fz, cap)
                post[k, m, q] = own
    for i in range(n):
        for f in range(ff):
            m = cells[i, f, 0]
            if m < 0:
                continue
            q = cells[i, f, 1]
            lin = m * ny + q
            for k in range(ncls):
                d = det[k, lin]
                ms = miss[k, lin]
                if d == 0 and ms == 0:
                    continue  # not sensed for this class, already updated, or exclusive
                pk = pred[k, m, q]
                l1 = powers[k, 0, d] * powers[k, 1, ms]
                l0 = powers[k, 2, d] * powers[k, 3, ms]
                num = pk * l1
                den = num + (1.0 - pk) * l0
                v = num / den if den > 0.0 else pk
                post[k, m, q] = min(max(v, 0.0), 1.0)
                det[k, lin] = 0
                miss[k, lin] = 0

    # --- first true detections: a detection of the target's class on its cell
    for j in range(tgt_cls.shape[0]):
        if first_detected[j] >= 0:
            continue
        k = tgt_cls[j]
        for i in range(n):
            for f in range(ff):
                if (cells[i, f, 0] == tcell[j, 0] and cells[i, f, 1] == tcell[j, 1]
                        and reads[i, f, k] == 1):
                    first_detected[j] = step

    # --- contacts: sensed cells over the threshold, in (class, m, n) order
    thr = parf[F_THR]
    ncand = 0
    for i in range(n):
        for f in range(ff):
            m = cells[i, f, 0]
            if m < 0:
                continue
            q = cells[i, f, 1]
            for k in range(ncls):
                if carries[i, k] and post[k, m, q] >= thr and search_mask[k, m, q]:
                    new_c[ncand, 0] = (k * nx + m) * ny + q
                    ncand += 1
    order = np.sort(new_c[:ncand, 0].copy())
    nnew = 0
    last = -1
    for z in range(ncand):
        lin = order[z]
        if lin == last:
            continue
        last = lin
        k = lin // (nx * ny)
        m = (lin // ny) % nx
        q = lin % ny
        if not search_mask[k, m, q]:
            continue
        cxk = (m + 0.5) * cell
        cyk = (q + 0.5) * cell
        target, kind = -1, KIND_FALSE
        anysame = False
        bestd = np.inf
        for j in range(tgt_cls.shape[0]):
            if tgt_cls[j] == k and abs(tcell[j, 0] - m) <= 1 and abs(tcell[j, 1] - q) <= 1:
                anysame = True
                if first_found[j] < 0:
                    dx = tgt_ref[tgt_group[j], 0] + tgt_off[j, 0] - cxk
                    dy = tgt_ref[tgt_group[j], 1] + tgt_off[j, 1] - cyk
                    d = math.hypot(dx, dy)
                    if d < bestd:
                        bestd, target = d, j
        if target >= 0:
            first_found[target] = step
            if first_detected[target] < 0:
                first_detected[target] = step
            kind = KIND_TRUE
        elif anysame:
            kind = KIND_DUPLICATE
            cnt[C_DUP] += 1
        else:
            cnt[C_FALSE] += 1
        new_c[nnew, 0] = k
        new_c[nnew, 1] = m
        new_c[nnew, 2] = q
        new_c[nnew, 3] = target
        new_c[nnew, 4] = kind
        new_p[nnew] = post[k, m, q]
        nnew += 1
        nh = cnt[C_NHO]
        handoff[nh, 0] = k
        handoff[nh, 1] = m
        handoff[nh, 2] = q
        cnt[C_NHO] = nh + 1
        for mm in range(max(0, m - 1), min(nx, m + 2)):
            for qq_ in range(max(0, q - 1), min(ny, q + 2)):
                search_mask[k, mm, qq_] = False
        if pari[I_THREATS] == 1 and threat_cls[k]:
            nt = cnt[C_NTH]
            threats[nt, 0] = cxk
            threats[nt, 1] = cyk
            threats[nt, 2] = parf[F_THREATR]
            cnt[C_NTH] = nt + 1
    cnt[C_NEW] = nnew

    # --- threats (eq 20): steps inside, optional loss
    for i in range(n):
        lost[i] = False
    if pari[I_THREATS] == 1 and cnt[C_NTH] > 0:
        for i in range(n):
            if not alive[i]:
                continue
            inside = False
            for z in range(cnt[C_NTH]):
                d = math.hypot(uav_xy[i, 0] - threats[z, 0], uav_xy[i, 1] - threats[z, 1])
                if d <= threats[z, 2]:
                    inside = True
                    break
            if inside:
                cnt[C_INTHREAT] += 1
                if threat_u[t, i] < parf[F_LOSS]:
                    alive[i] = False
                    lost[i] = True
                    cnt[C_LOST] += 1

    # --- separation and communication range between live UAVs (squared distances)
    npair = 0
    pmin2 = np.inf
    sep2 = parf[F_MINSEP] * parf[F_MINSEP]
    comm2 = parf[F_COMM] * parf[F_COMM]
    for a in range(n):
        if not alive[a]:
            continue
        xa = uav_xy[a, 0]
        ya = uav_xy[a, 1]
        for b in range(a + 1, n):
            if not alive[b]:
                continue
            dx = xa - uav_xy[b, 0]
            dy = ya - uav_xy[b, 1]
            d2 = dx * dx + dy * dy
            npair += 1
            pmin2 = min(pmin2, d2)
            if d2 < sep2:
                cnt[C_SEP] += 1
            if d2 > comm2:
                cnt[C_COMM] += 1
    if npair > 0:
        min_sep[0] = min(min_sep[0], math.sqrt(pmin2))

    # --- bookkeeping and the next state's feasible actions
    cnt[C_T] = step
    nf = 0
    nd = 0
    for j in range(first_found.shape[0]):
        if first_found[j] >= 0:
            nf += 1
        if first_detected[j] >= 0:
            nd += 1
    found_s[step] = nf
    det_s[step] = nd
    false_s[step] = cnt[C_FALSE]
    feasible_nb(uav_xy, uav_h, step_km, turns, parf, feas, pari[I_GRID], pari[I_STAY])
    return nnew
