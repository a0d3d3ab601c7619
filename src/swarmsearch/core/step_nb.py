"""The compiled simulator step: one call per step does everything but the association rules.

:func:`sim_step_nb` is the twin of :meth:`swarmsearch.core.sim.Simulator._step_numpy` (the
NumPy reference, kept selectable as ``Simulator(..., backend="numpy")``).  In the reference's
order it repairs infeasible actions, moves the UAVs (eq 15) and the formations, lists the
footprints (eq 16), predicts the map (eq 6, the diffusion or the heading shares), hands last
step's contacts off, draws the readings from the counter-based uniforms, applies Bayes (eq 7,
11), notes first detections, declares contacts, checks the threat disks (eq 20), counts
separations, and finally computes the next state's feasible actions.  It performs the same
floating-point operations in the same order as the reference (likelihood powers from the same
table, libm's ``cos``/``sin``/``hypot``, which NumPy's agree with on this platform), so the two
give the same bits; tests/test_step_kernel.py checks whole episodes.

Rules stay in Python: the call returns the contacts it declared (class, cell, target, kind, p)
and the simulator applies the rules to them in order.  Declarations never read the map a rule
writes (they use this step's posterior), so the order change is exact.

The step's arrays are packed in three pools (:func:`build_pools`; scalars in the ``parf`` and
``pari`` slots, see :data:`PAR_F`, :data:`PAR_I`, :data:`CNT`), so the call takes nine arguments
(numba unboxes each argument, ≈ 60 ns an array).  The pieces of the belief step (the three
predictions, :func:`hand_off_nb`, :func:`read_cells_nb`, :func:`bayes_update_nb`) are kernels of
their own on plain arrays, for callers that keep other maps.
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
         "excl", "headings", "hsub", "n", "nact", "ngroups", "ntargets", "cap", "steps", "npow",
         "record", "physics_only")
# int64 state counters
CNT = (
    "t", "false", "duplicate", "steps_in_threat", "uavs_lost", "separation", "comm",
    "airspace", "n_threats", "n_handoff", "n_new",
)
(F_CELL, F_W, F_H, F_X0, F_X1, F_Y0, F_Y1, F_DT, F_Q, F_TAU1, F_THR, F_BG, F_MINSEP, F_COMM,
 F_MAXTURN, F_LOSS, F_THREATR) = range(len(PAR_F))
(I_NX, I_NY, I_PAPER, I_SWATH, I_FR, I_FF, I_THREATS, I_GRID, I_STAY, I_EXCL, I_HEADINGS,
 I_HSUB, I_N, I_NACT, I_NGRP, I_NTG, I_CAP, I_STEPS, I_NPOW, I_REC,
 I_PHYS) = range(len(PAR_I))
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


@njit(cache=True, inline="always")
def _heading_block(s, t, halo, m0, m1, nx, ny, ax, bx, px, ay, by, py):
    """Rows m0..m1-1 of one heading's share ``s`` (flat [nx·ny]) moved in place by Courant
    numbers of magnitude (ax, ay) towards +x when ``px`` and +y when ``py`` (bx = 1 − ax,
    by = 1 − ay): the reference's x pass (:func:`swarmsearch.core.tpm._advect` along x: the first
    row has no upwind row, the last keeps what would flow out) into ``t`` (scratch, the block's
    cells from 0), then its y pass from ``t`` back into the block (the edge columns likewise), the
    same operations in the same order, so the same bits.  Each pass is one loop over the block's
    flat range through offset views (it vectorises), the edges after it.

    In place: the x pass of a row reads its upwind row's values from before the move.  Blocks go
    in increasing m, so for +x motion the upwind row m0 − 1 belongs to the block before, already
    moved: ``halo`` [ny] holds its old values (written here for the next block); for −x motion the
    upwind row m1 belongs to the next block, not yet moved."""
    b0 = m0 * ny
    nb_ = (m1 - m0) * ny
    if px:
        if nb_ > ny:
            o = t[ny:nb_]
            a0 = s[b0 + ny:b0 + nb_]
            a1 = s[b0:b0 + nb_ - ny]
            for i in range(nb_ - ny):
                o[i] = bx * a0[i] + ax * a1[i]
        if m0 == 0:
            for q in range(ny):
                t[q] = bx * s[q]
        else:
            for q in range(ny):
                t[q] = bx * s[b0 + q] + ax * halo[q]
        j = nb_ - ny
        if m1 < nx:
            for q in range(ny):
                halo[q] = s[b0 + j + q]
        else:
            for q in range(ny):
                t[j + q] += ax * s[b0 + j + q]
    else:
        hi = nb_ if m1 < nx else nb_ - ny
        if hi > 0:
            o = t[0:hi]
            a0 = s[b0:b0 + hi]
            a1 = s[b0 + ny:b0 + ny + hi]
            for i in range(hi):
                o[i] = bx * a0[i] + ax * a1[i]
        if m1 == nx:
            j = nb_ - ny
            for q in range(ny):
                t[j + q] = bx * s[b0 + j + q]
        if m0 == 0:
            for q in range(ny):
                t[q] += ax * s[q]
    o = s[b0:b0 + nb_]
    if py:
        if nb_ > 1:
            o1 = o[1:nb_]
            a0 = t[1:nb_]
            a1 = t[0:nb_ - 1]
            for i in range(nb_ - 1):
                o1[i] = by * a0[i] + ay * a1[i]
        for r in range(m1 - m0):
            i = r * ny
            o[i] = by * t[i]
            j = i + ny - 1
            o[j] += ay * t[j]
    else:
        if nb_ > 1:
            a0 = t[0:nb_ - 1]
            a1 = t[1:nb_]
            for i in range(nb_ - 1):
                o[i] = by * a0[i] + ay * a1[i]
        for r in range(m1 - m0):
            j = r * ny + ny - 1
            o[j] = by * t[j]
            i = r * ny
            o[i] += ay * t[i]


BLOCK_CELLS = 2048  # predict_headings_nb moves the shares in row blocks of about this many cells


@njit(cache=True)
def predict_headings_nb(tpm, layers, usum, courant, n_sub, pred):
    """The compiled :func:`swarmsearch.core.tpm.predict_headings`, the same bits.

    The heading shares ``layers`` [C, K, nx, ny] (C-contiguous) are synced to ``tpm`` where the
    map changed (:func:`_sync_shares_nb`), then moved ``n_sub`` times by ``courant / n_sub``
    **in place** (:func:`_heading_block`), block of rows by block of rows (≈ ``BLOCK_CELLS``
    cells), every heading of a block before the next block, so that a block's shares and its sum
    stay in cache.  ``pred`` [C, nx, ny] gets the sum over headings (in order) capped at 1, and
    ``usum`` [C, nx, ny] the uncapped sum (the next call's record of which cells changed; NaN
    before the first call).  ``pred`` may be ``tpm`` itself: the sync reads the whole map before
    any move writes ``pred`` (own beliefs predict each map in place; the shared step passes the
    step's new map).

    The shares and ``usum`` may be float64 or float32 (``tpm.shares``): the moves and the sums
    then run in that type (the coefficients |c| and 1 − |c| rounded to it), the sync's ratio
    p / sum in float64, rounded to the shares' type when stored — as the reference does with
    NumPy's float32 arithmetic.

    Signature since issue 25: no ``out`` array (the shares move in place; before, the caller
    passed a second set of shares and swapped the two)."""
    ncls, kn, nx, ny = layers.shape
    n = nx * ny
    _sync_shares_nb(tpm, layers, usum)
    div = float(n_sub)
    flat = layers.reshape(ncls * kn, n)
    rows = max(1, BLOCK_CELLS // ny)
    t = np.empty(min(rows, nx) * ny, dtype=layers.dtype)
    halo = np.empty((kn, ny), dtype=layers.dtype)
    coef = np.empty((kn, 4), dtype=layers.dtype)  # |c|, 1 - |c| per axis, in the shares' type
    for k in range(kn):
        ax = abs(courant[k, 0] / div)
        ay = abs(courant[k, 1] / div)
        coef[k, 0] = ax
        coef[k, 1] = 1.0 - ax
        coef[k, 2] = ay
        coef[k, 3] = 1.0 - ay
    for sub in range(n_sub):
        last = sub == n_sub - 1
        for c in range(ncls):
            acc = usum[c].reshape(n)
            p_c = pred[c].reshape(n)
            for m0 in range(0, nx, rows):
                m1 = min(nx, m0 + rows)
                i0 = m0 * ny
                i1 = m1 * ny
                a_b = acc[i0:i1]  # views, not offset indices: the loops vectorise
                for k in range(kn):
                    _heading_block(flat[c * kn + k], t, halo[k], m0, m1, nx, ny, coef[k, 0],
                                   coef[k, 1], courant[k, 0] > 0.0, coef[k, 2], coef[k, 3],
                                   courant[k, 1] > 0.0)
                if last:
                    # the sum over headings in order, four headings a loop (a store per four)
                    k = 0
                    while k < kn:
                        s0 = flat[c * kn + k][i0:i1]
                        if k + 4 <= kn:
                            s1 = flat[c * kn + k + 1][i0:i1]
                            s2 = flat[c * kn + k + 2][i0:i1]
                            s3 = flat[c * kn + k + 3][i0:i1]
                            if k == 0:
                                for i in range(i1 - i0):
                                    a_b[i] = ((s0[i] + s1[i]) + s2[i]) + s3[i]
                            else:
                                for i in range(i1 - i0):
                                    a_b[i] = (((a_b[i] + s0[i]) + s1[i]) + s2[i]) + s3[i]
                            k += 4
                        else:
                            if k == 0:
                                for i in range(i1 - i0):
                                    a_b[i] = s0[i]
                            else:
                                for i in range(i1 - i0):
                                    a_b[i] += s0[i]
                            k += 1
                    p_b = p_c[i0:i1]
                    for i in range(i1 - i0):
                        v = a_b[i]
                        p_b[i] = 1.0 if v > 1.0 else v  # np.minimum(v, 1.0) of a number


# ------------------------------------------------------------------ the step's pieces
# Each takes the arrays it works on as arguments (no simulator state), so a caller that keeps
# other maps (one per UAV, say) can run them on its own arrays.


@njit(cache=True)
def predict_paper_nb(tpm, cells, carries, tau1, pred):
    """Eq 6 into ``pred``: every cell decays by τ₁ but the cells sensed this step (``cells``
    [N, F, 2], -1 padded, for the classes their UAV carries, ``carries`` [N, C]) keep ``tpm``."""
    ncls, nx, ny = tpm.shape
    for k in range(ncls):
        for m in range(nx):
            for q in range(ny):
                pred[k, m, q] = tau1 * tpm[k, m, q]
    for i in range(cells.shape[0]):
        for f in range(cells.shape[1]):
            m = cells[i, f, 0]
            if m < 0:
                continue
            for k in range(ncls):
                if carries[i, k]:
                    pred[k, m, cells[i, f, 1]] = tpm[k, m, cells[i, f, 1]]


@njit(cache=True)
def predict_diffusion_nb(tpm, qq, pred):
    """:func:`swarmsearch.core.tpm.predict_diffusion` into ``pred``, the same bits."""
    ncls, nx, ny = tpm.shape
    if qq <= 0.0:
        pred[:] = tpm
        return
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


@njit(cache=True)
def hand_off_nb(pred, handoff, nho, bg):
    """The hand-off of last step's contacts (``handoff`` [H, 3] rows (class, m, n), ``nho`` of
    them): their cell and its 8 neighbours drop to at most the background ``bg``."""
    ncls, nx, ny = pred.shape
    for h_ in range(nho):
        k, ci, cj = handoff[h_, 0], handoff[h_, 1], handoff[h_, 2]
        for m in range(max(0, ci - 1), min(nx, ci + 2)):
            for q in range(max(0, cj - 1), min(ny, cj + 2)):
                pred[k, m, q] = min(pred[k, m, q], bg)


@njit(cache=True)
def read_cells_nb(cells, carries, tcell, tgt_cls, powers, key, step, ny, reads):
    """The readings [N, F, C] (1 detection, 0 none, -1 not sensed for the class) of the sensed
    ``cells`` from the counter-based uniforms (:mod:`swarmsearch.core.counter_rng`): a reading
    is 1 with probability pd (``powers[k, 0, 1]``) on a cell that holds a target of the class
    (``tcell`` [T, 2] the targets' cells, ``tgt_cls`` [T] their classes), pf otherwise."""
    ncls = reads.shape[2]
    sk = step_key(key, step)
    for i in range(cells.shape[0]):
        for f in range(cells.shape[1]):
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


@njit(cache=True)
def exclusive_cells_nb(post, seen, ns, det, miss, powers, excl):
    """The exclusive update (``tpm.update = "exclusive"``) of the read cells ``seen[:ns]``
    (linear m·ny + n, increasing; a repeat finds its counts cleared and is skipped) in place in
    ``post`` [C, nx, ny], from their detection and miss counts ``det``, ``miss`` [C, nx·ny]
    (cleared as they are used): eq 7 / 11 on the cell, the rest of its (2·excl + 1)² block
    scaled as if the block held at most one target.  Shared by the simulator's step and each
    UAV's map under own beliefs (:mod:`.comms_nb`)."""
    ncls, nx, ny = post.shape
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


@njit(cache=True)
def bayes_update_nb(post, cells, reads, powers, det, miss, excl):
    """The step's Bayes update (eq 7, 11) of ``post`` [C, nx, ny] in place (it holds the
    prediction on entry), the compiled :func:`swarmsearch.core.sensing.bayes_update_sparse`:
    a cell's readings of a class in one step multiply their likelihoods (``powers``
    [C, 4, L], :func:`~swarmsearch.core.sensing.likelihood_powers`); with ``excl`` = r > 0 the
    exclusive update over the (2r + 1)² block, the read cells taken in increasing m·ny + n
    order.  ``det``, ``miss`` [C, nx·ny] int64 scratch, zero on entry and on return."""
    ncls, nx, ny = post.shape
    n = cells.shape[0]
    ff = cells.shape[1]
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
    if excl > 0:  # tpm.update = "exclusive": sequential, in m * ny + n order (sensing.py)
        seen = np.empty(n * ff, dtype=np.int64)  # the read cells, sorted: no pass over the map
        ns = np.int64(0)  # typed, not a literal: one exclusive_cells_nb specialisation
        for i in range(n):
            for f in range(ff):
                if cells[i, f, 0] >= 0:
                    lin = cells[i, f, 0] * ny + cells[i, f, 1]
                    z_ = ns  # insertion sort (a few cells)
                    while z_ > 0 and seen[z_ - 1] > lin:
                        seen[z_] = seen[z_ - 1]
                        z_ -= 1
                    seen[z_] = lin
                    ns += 1
        exclusive_cells_nb(post, seen, ns, det, miss, powers, excl)
        return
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
                    continue  # not sensed for this class, or already updated
                pk = post[k, m, q]  # still the prediction: each cell is updated once
                l1 = powers[k, 0, d] * powers[k, 1, ms]
                l0 = powers[k, 2, d] * powers[k, 3, ms]
                num = pk * l1
                den = num + (1.0 - pk) * l0
                v = num / den if den > 0.0 else pk
                post[k, m, q] = min(max(v, 0.0), 1.0)
                det[k, lin] = 0
                miss[k, lin] = 0


# ------------------------------------------------------------------ the packed state
# The step's arrays live in three pools (float64, int64, int8; the booleans are bool views of the
# int8 pool), so the call has nine arguments instead of 45 (numba unboxes every argument,
# ≈ 60 ns an array).  The int pool opens with the table of slot offsets: slot j of a pool is
# pool[ip[base + j]:ip[base + j + 1]].  The simulator's public arrays (uav_xy, search_mask, the
# series, ...) are views of the pools, so nothing is copied per step.
F_SLOTS = ("parf", "turns", "step_km", "half_swath", "powers", "courant", "uav_xy", "uav_h",
           "path_km", "tgt_ref", "tgt_vel", "tgt_off", "min_sep", "new_p", "threat_u", "pred")
I_SLOTS = ("pari", "cnt", "key", "tgt_group", "tgt_cls", "first_found", "first_detected",
           "handoff", "found_s", "det_s", "false_s", "acts", "cells", "new_c", "tcell", "det",
           "miss")
B_SLOTS = ("carries", "threat_cls", "alive", "search_mask", "feas", "lost", "reads")
(S_PARF, S_TURNS, S_STEPKM, S_HALFSW, S_POWERS, S_COURANT, S_UAVXY, S_UAVH, S_PATH, S_TREF,
 S_TVEL, S_TOFF, S_MINSEP, S_NEWP, S_THREATU, S_PRED) = range(len(F_SLOTS))
(S_PARI, S_CNT, S_KEY, S_TGROUP, S_TCLS, S_FFOUND, S_FDET, S_HANDOFF, S_FOUNDS, S_DETS,
 S_FALSES, S_ACTS, S_CELLS, S_NEWC, S_TCELL, S_DET, S_MISS) = range(len(I_SLOTS))
(S_CARRIES, S_THREATCLS, S_ALIVE, S_SMASK, S_FEAS, S_LOST, S_READS) = range(len(B_SLOTS))
OFF_F = 0
OFF_I = OFF_F + len(F_SLOTS) + 1
OFF_B = OFF_I + len(I_SLOTS) + 1
N_OFF = OFF_B + len(B_SLOTS) + 1
BAD_ACTIONS, GROW_THREATS = -1, -2
LOST_BIT = 1 << 32  # set in sim_step_nb's return value when a UAV was lost this step


def pool_views(fp: np.ndarray, ip: np.ndarray, bp: np.ndarray, kinds: dict) -> dict:
    """A view of every slot of the pools, shaped and typed as ``kinds`` says (name ->
    (shape, dtype), from :func:`build_pools`): how a simulator restored from a pickle (which
    copies views apart from their pool) points its arrays at its pools again."""
    views = {}
    for base, names, pool in ((OFF_F, F_SLOTS, fp), (OFF_I, I_SLOTS, ip), (OFF_B, B_SLOTS, bp)):
        for j, name in enumerate(names):
            shape, dtype = kinds[name]
            v: np.ndarray = pool[ip[base + j]:ip[base + j + 1]]
            if dtype != pool.dtype:
                v = v.view(dtype)
            views[name] = v.reshape(shape)
    return views


def build_pools(
    f_parts: dict, i_parts: dict, b_parts: dict
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, dict]:
    """The three pools holding ``*_parts`` (name -> array, every slot of ``F_SLOTS``,
    ``I_SLOTS``, ``B_SLOTS``), a view of each slot shaped (and typed: bool for a bool part)
    as its part, holding its values, and the slots' (shape, dtype) for :func:`pool_views`."""
    sizes = [int(np.asarray(f_parts[k]).size) for k in F_SLOTS]
    isz = [int(np.asarray(i_parts[k]).size) for k in I_SLOTS]
    bsz = [int(np.asarray(b_parts[k]).size) for k in B_SLOTS]
    offs = np.zeros(N_OFF, dtype=np.int64)
    offs[OFF_F:OFF_F + len(F_SLOTS) + 1] = np.concatenate([[0], np.cumsum(sizes)])
    offs[OFF_I:OFF_I + len(I_SLOTS) + 1] = N_OFF + np.concatenate([[0], np.cumsum(isz)])
    offs[OFF_B:OFF_B + len(B_SLOTS) + 1] = np.concatenate([[0], np.cumsum(bsz)])
    fp = np.zeros(int(offs[OFF_F + len(F_SLOTS)]))
    ip = np.zeros(int(offs[OFF_I + len(I_SLOTS)]), dtype=np.int64)
    bp = np.zeros(int(offs[OFF_B + len(B_SLOTS)]), dtype=np.int8)
    ip[:N_OFF] = offs
    kinds = {}
    for names, pool, parts in ((F_SLOTS, fp, f_parts), (I_SLOTS, ip, i_parts),
                               (B_SLOTS, bp, b_parts)):
        for name in names:
            a = np.asarray(parts[name])
            kinds[name] = (a.shape, a.dtype if a.dtype in (np.bool_, np.uint64) else pool.dtype)
    views = pool_views(fp, ip, bp, kinds)
    for parts in (f_parts, i_parts, b_parts):
        for name, a in parts.items():
            views[name][...] = a
    return fp, ip, bp, views, kinds


@njit(cache=True)
def _first_detections_nb(first_detected, tgt_cls, tcell, cells, reads, step):
    """The first true detections: a detection of the target's class on its cell."""
    n, ff = cells.shape[0], cells.shape[1]
    for j in range(first_detected.shape[0]):
        if first_detected[j] >= 0:
            continue
        k = tgt_cls[j]
        for i in range(n):
            for f in range(ff):
                if (cells[i, f, 0] == tcell[j, 0] and cells[i, f, 1] == tcell[j, 1]
                        and reads[i, f, k] == 1):
                    first_detected[j] = step


@njit(cache=True)
def _separation_nb(uav_xy, alive, parf, cnt, min_sep):
    """The separation and communication-range counts between live UAVs (squared distances) and
    the smallest distance so far (``min_sep[0]``)."""
    n = uav_xy.shape[0]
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


@njit(cache=True, inline="always")
def _slot(pool, ip, j):
    return pool[ip[j]:ip[j + 1]]


@njit(cache=True)
def sim_step_nb(acts_in, tpm, post, layers, usum, threats, fp, ip, bp):
    """One simulator step in place (the twin of the NumPy reference step).

    Returns the number of contacts declared (rows of the ``new_c`` slot), plus ``LOST_BIT`` when
    a UAV was lost this step; or, changing nothing, ``BAD_ACTIONS`` when an action is out of
    range and ``GROW_THREATS`` when ``threats`` may lack room for this step's disks.

    Args:
        acts_in: [N] requested actions.  tpm: [C, nx, ny] the map before the step (read).
        post: [C, nx, ny] out, the new map.  layers: [C, K, nx, ny] the heading shares (moved in
            place) and usum [C, nx, ny] their last sums (:func:`predict_headings_nb`), float64
            or float32; any 4-d and 3-d arrays when ``tpm.prediction`` is not ``headings``.
        threats: [M, 3] the threat disks (count cnt[C_NTH]), with room for this step's.
        fp, ip, bp: the pools of :func:`build_pools` (slots ``F_SLOTS``, ``I_SLOTS``,
            ``B_SLOTS``; shapes as in :class:`~swarmsearch.core.sim.Simulator`).  The ``pred``
            slot gets the prediction (after the hand-off) when ``pari[I_REC]``.

    Signature since issue 25: the pools replace the 45 separate arrays, and the headings
    prediction runs inside (before, the caller ran :func:`predict_headings_nb` first)."""
    pari = _slot(ip, ip, OFF_I + S_PARI)
    n = pari[I_N]
    nact = pari[I_NACT]
    ncls, nx, ny = tpm.shape
    ff = pari[I_FF]
    ntg = pari[I_NTG]
    cap = pari[I_CAP]
    for i in range(n):
        if acts_in[i] < 0 or acts_in[i] >= nact:
            return BAD_ACTIONS  # nothing changed; the caller raises
    cnt = _slot(ip, ip, OFF_I + S_CNT)
    if pari[I_PHYS] == 0 and cnt[C_NTH] + cap > threats.shape[0]:
        return GROW_THREATS
    parf = _slot(fp, ip, OFF_F + S_PARF)
    turns = _slot(fp, ip, OFF_F + S_TURNS)
    step_km = _slot(fp, ip, OFF_F + S_STEPKM)
    half_swath = _slot(fp, ip, OFF_F + S_HALFSW)
    powers = _slot(fp, ip, OFF_F + S_POWERS).reshape((ncls, 4, pari[I_NPOW]))
    uav_xy = _slot(fp, ip, OFF_F + S_UAVXY).reshape((n, 2))
    uav_h = _slot(fp, ip, OFF_F + S_UAVH)
    path_km = _slot(fp, ip, OFF_F + S_PATH)
    tgt_ref = _slot(fp, ip, OFF_F + S_TREF).reshape((pari[I_NGRP], 2))
    tgt_vel = _slot(fp, ip, OFF_F + S_TVEL).reshape((pari[I_NGRP], 2))
    tgt_off = _slot(fp, ip, OFF_F + S_TOFF).reshape((ntg, 2))
    min_sep = _slot(fp, ip, OFF_F + S_MINSEP)
    new_p = _slot(fp, ip, OFF_F + S_NEWP)
    threat_u = _slot(fp, ip, OFF_F + S_THREATU).reshape((pari[I_STEPS], n))
    key = _slot(ip, ip, OFF_I + S_KEY).view(np.uint64)
    tgt_group = _slot(ip, ip, OFF_I + S_TGROUP)
    tgt_cls = _slot(ip, ip, OFF_I + S_TCLS)
    first_found = _slot(ip, ip, OFF_I + S_FFOUND)
    first_detected = _slot(ip, ip, OFF_I + S_FDET)
    handoff = _slot(ip, ip, OFF_I + S_HANDOFF).reshape((cap, 3))
    found_s = _slot(ip, ip, OFF_I + S_FOUNDS)
    det_s = _slot(ip, ip, OFF_I + S_DETS)
    false_s = _slot(ip, ip, OFF_I + S_FALSES)
    acts = _slot(ip, ip, OFF_I + S_ACTS)
    cells = _slot(ip, ip, OFF_I + S_CELLS).reshape((n, ff, 2))
    new_c = _slot(ip, ip, OFF_I + S_NEWC).reshape((cap, 5))
    tcell = _slot(ip, ip, OFF_I + S_TCELL).reshape((ntg, 2))
    det = _slot(ip, ip, OFF_I + S_DET).reshape((ncls, nx * ny))
    miss = _slot(ip, ip, OFF_I + S_MISS).reshape((ncls, nx * ny))
    carries = _slot(bp, ip, OFF_B + S_CARRIES).view(np.bool_).reshape((n, ncls))
    threat_cls = _slot(bp, ip, OFF_B + S_THREATCLS).view(np.bool_)
    alive = _slot(bp, ip, OFF_B + S_ALIVE).view(np.bool_)
    search_mask = _slot(bp, ip, OFF_B + S_SMASK).view(np.bool_).reshape((ncls, nx, ny))
    feas = _slot(bp, ip, OFF_B + S_FEAS).view(np.bool_).reshape((n, nact))
    lost = _slot(bp, ip, OFF_B + S_LOST).view(np.bool_)
    reads = _slot(bp, ip, OFF_B + S_READS).reshape((n, ff, ncls))
    cell = parf[F_CELL]
    t = cnt[C_T]
    step = t + 1

    # --- repair infeasible actions (feas holds the current state's mask)
    for i in range(n):
        a = acts_in[i]
        if not feas[i, a]:
            best, arg = -1, -1
            for b in range(nact):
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
            ga = acts[i] if alive[i] else nact // 2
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
            for k in range(ntg):
                if tgt_group[k] == g:
                    v = base + tgt_off[k, ax]
                    if v < 0.0 or v >= hi - eps:
                        flip = True
            if flip:
                tgt_vel[g, ax] = -tgt_vel[g, ax]
        for ax in range(2):
            tgt_ref[g, ax] += tgt_vel[g, ax] * dt_h
    for k in range(ntg):
        for ax in range(2):
            lim = nx - 1 if ax == 0 else ny - 1
            v = np.int64(math.floor((tgt_ref[tgt_group[k], ax] + tgt_off[k, ax]) / cell))
            tcell[k, ax] = min(max(v, 0), lim)

    # --- footprints (eq 16)
    for i in range(n):
        footprint_nb(uav_xy[i, 0], uav_xy[i, 1], uav_h[i], alive[i], half_swath[i], pari, parf,
                     cells[i])

    if pari[I_PHYS] > 0:  # own beliefs (:mod:`.comms`): the physics only, the maps elsewhere
        read_cells_nb(cells, carries, tcell, tgt_cls, powers, key, step, ny, reads)
        _first_detections_nb(first_detected, tgt_cls, tcell, cells, reads, step)
        cnt[C_NEW] = 0
        for i in range(n):
            lost[i] = False
        if pari[I_PHYS] == 1:  # 2: the caller counts them after its beliefs
            _separation_nb(uav_xy, alive, parf, cnt, min_sep)
        cnt[C_T] = step
        nd = 0
        for j in range(ntg):
            if first_detected[j] >= 0:
                nd += 1
        det_s[step] = nd
        feasible_nb(uav_xy, uav_h, step_km, turns, parf, feas, pari[I_GRID], pari[I_STAY])
        return 0

    # --- prediction (eq 6, the diffusion or the headings) into post, then the hand-off
    if pari[I_PAPER] == 1:
        predict_paper_nb(tpm, cells, carries, parf[F_TAU1], post)
    elif pari[I_HEADINGS] == 1:
        courant = _slot(fp, ip, OFF_F + S_COURANT).reshape((layers.shape[1], 2))
        predict_headings_nb(tpm, layers, usum, courant, pari[I_HSUB], post)
    else:
        predict_diffusion_nb(tpm, parf[F_Q], post)
    hand_off_nb(post, handoff, cnt[C_NHO], parf[F_BG])
    cnt[C_NHO] = 0
    if pari[I_REC] == 1:
        pred = _slot(fp, ip, OFF_F + S_PRED).reshape((ncls, nx, ny))
        pred[:] = post

    # --- readings from the counter-based uniforms, then Bayes (eq 7, 11) in post
    read_cells_nb(cells, carries, tcell, tgt_cls, powers, key, step, ny, reads)
    bayes_update_nb(post, cells, reads, powers, det, miss, pari[I_EXCL])

    # --- first true detections: a detection of the target's class on its cell
    _first_detections_nb(first_detected, tgt_cls, tcell, cells, reads, step)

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
                    lin = (k * nx + m) * ny + q
                    z_ = ncand  # insertion sort (a few candidates)
                    while z_ > 0 and new_c[z_ - 1, 0] > lin:
                        new_c[z_, 0] = new_c[z_ - 1, 0]
                        z_ -= 1
                    new_c[z_, 0] = lin
                    ncand += 1
    nnew = 0
    last = -1
    for z in range(ncand):
        lin = new_c[z, 0]  # rows before z are rewritten below, rows from z on still sorted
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
        for j in range(ntg):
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
    anylost = False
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
                    anylost = True
                    cnt[C_LOST] += 1

    # --- separation and communication range between live UAVs (squared distances)
    _separation_nb(uav_xy, alive, parf, cnt, min_sep)

    # --- bookkeeping and the next state's feasible actions
    cnt[C_T] = step
    nf = 0
    nd = 0
    for j in range(ntg):
        if first_found[j] >= 0:
            nf += 1
        if first_detected[j] >= 0:
            nd += 1
    found_s[step] = nf
    det_s[step] = nd
    false_s[step] = cnt[C_FALSE]
    feasible_nb(uav_xy, uav_h, step_km, turns, parf, feas, pari[I_GRID], pari[I_STAY])
    return nnew + (LOST_BIT if anylost else 0)



@njit(cache=True)
def sim_step_many_nb(envs, acts, tpm_b, post_b, layers, usum, threats, fp, ip, bp, cells_b,
                     rets):
    """:func:`sim_step_nb` for several simulators of one scenario in one call (a batch of
    episodes, as the vectorised RL env steps them): simulator k = ``envs[z]`` steps with
    ``acts[k]`` from map ``tpm_b[k]`` into ``post_b[k]`` on row k of the shares ``layers``
    [E, C, K, nx, ny] and ``usum``, the threat disks ``threats`` [E, M, 3] and the pools ``fp``,
    ``ip``, ``bp`` [E, capacity] (:class:`~swarmsearch.core.sim.SimBatch`); its footprints are
    copied into ``cells_b[k]`` [N, F, 2] and its return value goes to ``rets[z]``.  The same
    bits as one call per simulator: each step touches only its own row."""
    for z in range(envs.shape[0]):
        k = envs[z]
        ipk = ip[k]
        ret = sim_step_nb(acts[k], tpm_b[k], post_b[k], layers[k], usum[k], threats[k], fp[k],
                          ipk, bp[k])
        rets[z] = ret
        if ret >= 0:
            src = _slot(ipk, ipk, OFF_I + S_CELLS)
            dst = cells_b[k].reshape(src.shape[0])
            for j in range(src.shape[0]):
                dst[j] = src[j]
