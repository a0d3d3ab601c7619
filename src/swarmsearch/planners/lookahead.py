"""``lookahead``: our own non-myopic fleet planner — sequential allocation of long-horizon plans.

Why: the paper's planners optimise H = 6 steps of eq 17-21 with a few hundred evaluations per
decision.  Six steps of 0.5 km are too short to plan the thing that declares a target — going
back over a cell that just gave a detection (with turns of at most 45° the shortest loop back is
eight steps) — and the swarm optimisers, scoring every candidate plan from scratch, cannot
afford a much longer horizon (issue 8: MAC at H = 12 found fewer targets than at H = 8).

What it plans (docs/model.md, "lookahead — our own fleet planner"):

* **Objective: expected first detections, exactly per look.**  A look of class k at cell c that
  is the n-th look at c in the fleet's plans (this UAV's earlier looks and the other UAVs'
  looks) detects a target there for the first time with probability p_kc·pd_k·(1 - pd_k)^(n-1)
  (p the current posterior, zero where a declared contact explains the cell).  The sum over a
  plan is the expected number of detections it makes; it is submodular over looks, so the fleet's
  plans can be allocated UAV after UAV.  A cell that just gave one detection has p ≈ 0.5 and is
  worth ten cold ones: the planner goes back to it as soon as the loop fits in the horizon (H =
  16 by default), which is how a single detection becomes a declaration.  Looks are discounted by
  gamma^t (sooner is better: targets move away and the clock runs).
* **Beyond the horizon**: the residual value (after every other UAV's planned looks) of the
  UAV's own cluster, summed through exp(-L1 distance / ``tail_km``) from the plan's end, less
  what the plan's own looks took (so a cell is not counted as a look and again as value to go),
  weighted by ``tail_weight``.  The fleet's clusters — peaks of the residual value — are assigned
  to the UAVs greedily by value, share and distance (the k-th UAV on a cluster counting half the
  (k-1)-th's share), and another UAV's cluster counts ``poach_share`` of its value, so the fleet
  divides the map instead of flying as a pack.
* **Costs**: a step inside a threat disk (eq 20) costs ``threat_penalty`` detections.  Plans are
  feasible by construction (the decoder's rules of :mod:`swarmsearch.core.paths`).

How: for each living UAV in turn (against the other UAVs' current plans, the previous decision's
plans shifted by one at first: Gauss-Seidel) a beam search over action sequences, scored
*incrementally* — a child's value is its parent's plus that of its one new look (the tail's
correction for the plan's own looks adds one pass over them) — so the beam can be wide and
long.  Children are ranked by their value so far plus the tail at their end; of the children
that end in the same state (cell, heading) only the best is kept (``dedup``).  The previous
plan, shifted, competes with the beam's best (the plan does not flip-flop between equal
choices).

Budget: one evaluation = H path steps scored, the work of scoring one whole plan (so
``planning.budget`` bounds the work as for the other optimisers, though this planner's plans are
longer): a UAV's beam scores W·K children at each of H levels = W·K evaluations, plus two whole
plans (the warm plan, the choice) per pass and at most two warm plans per decision: at most
2N + N·passes·(W·K + 2).  The width W is the widest ``planning.budget`` pays for (48 at the
default 600 with 4 UAVs and 3 turns), or ``width``.  Deterministic: same inputs, same plan.

Exactness: with ``dedup = false`` and W >= K^(H-1) nothing is pruned and the plan is the best
action sequence of the UAV against the others' plans (tested against brute force).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from ..config import UtilitySpec
from ..core.paths import circle_inside, decode_many_nb, later_ok
from ..core.state import Observation
from ..core.utility import (
    FOOT_SWATH,
    build_context,
    cell_at,
    cell_of,
    declare_table_nb,
    explained_cells,
    njit_norc,
    region_weights,
    smooth_l1_nb,
    smooth_value,
    swath_cells,
    tail_claims,
)
from .base import Decision, Planner, PlannerParams, register
from .swarm import shift_plan


class LookaheadParams(PlannerParams):
    """Sequential allocation of long-horizon beam plans."""

    horizon: int = Field(default=16, ge=1, le=64)
    """Steps per plan (its own; ``planning.horizon`` is the swarm planners')."""
    width: int | None = Field(default=None, ge=1, le=100_000)
    """Cap on the beam width W; W is the widest ``planning.budget`` pays for, at most this."""
    passes: int = Field(default=1, ge=1, le=8)
    """Rounds of the UAV-after-UAV allocation per decision."""
    discount: float = Field(default=0.95, gt=0.0, le=1.0)
    """gamma: a look t steps ahead counts gamma^t."""
    tail_kernel: Literal["sum", "peaks"] = "sum"
    """The value beyond the horizon.  ``sum``: the residual value summed through
    exp(-L1 distance / ``tail_km``) from the plan's end, less what the plan's own looks took
    (consistent with the looks: a plan cannot count a cell twice).  ``peaks``: the best cluster
    (value summed over ``tail_near_km``) discounted by exp(-distance / ``tail_far_km``) plus
    ``local_weight`` x the best single look value discounted over ``local_km`` (the first
    version: not consistent, and a wider beam found plans that end beside a hot cell)."""
    tail_km: float = Field(default=8.0, gt=0.0, le=1e4)
    tail_weight: float = Field(default=0.5, ge=0.0, le=1e6)
    tail_near_km: float = Field(default=0.75, gt=0.0, le=1e4)
    tail_far_km: float = Field(default=5.0, gt=0.0, le=1e4)
    local_weight: float = Field(default=1.0, ge=0.0, le=1e6)
    """Weight of the local part of the tail: the best single residual look value, discounted by
    exp(-distance / ``local_km``) (come back to a cell that just gave a detection)."""
    local_km: float = Field(default=1.0, gt=0.0, le=1e4)
    claim_km: float = Field(default=1.5, gt=0.0, le=1e4)
    """``allocation = "claims"``: sd of the Gaussian a UAV's tail claims around its best cell."""
    allocation: Literal["clusters", "claims", "none"] = "clusters"
    """How the fleet divides the map beyond the horizon.  ``clusters``: the residual value's
    clusters (peaks of the map summed over ``cluster_km``, at least ``cluster_radius_km`` apart)
    are assigned to UAVs greedily by value x share x discount^(steps to reach), the k-th UAV on
    one cluster counting half the share of the (k-1)-th; a UAV's tail points at its own cluster
    and the clusters of the others count ``poach_share`` of their value to it.  ``claims``: the
    tails leave out the other UAVs' claims (:func:`~swarmsearch.core.utility.tail_claims`).
    ``none``: every tail sees the whole map."""
    cluster_km: float = Field(default=1.0, gt=0.0, le=1e4)
    cluster_radius_km: float = Field(default=3.0, gt=0.0, le=1e4)
    cluster_discount: float = Field(default=0.97, gt=0.0, le=1.0)
    poach_share: float = Field(default=0.3, ge=0.0, le=1.0)
    stickiness: float = Field(default=0.25, ge=0.0, le=10.0)
    """A UAV's cluster of the previous decision counts (1 + stickiness) in the assignment."""
    explain_km: float = Field(default=0.0, ge=0.0, le=1e4)
    """A declared contact explains the value of its class within this distance (plus the
    distance its target can have covered since): the map's cells are independent, so a found
    guard submarine leaves the rest of its ring's prior mass on the map, and the fleet would
    keep searching it for a second one (0: only the search mask's one cell)."""
    rule_terms: Literal["none", "paper", "weight"] = "none"
    """Weight the look values by the selected rule's regions as eq 17 does
    (:func:`~swarmsearch.core.utility.region_weights`); ``none``: the posterior alone (the rules
    act through the map)."""
    threat_penalty: float = Field(default=0.05, ge=0.0, le=1e6)
    declare_weight: float = Field(default=0.0, ge=0.0, le=1e6)
    """Value of one expected declaration, on top of the first detections: a look that is the
    (n+1)-th at its cell adds ``declare_weight`` x the declarations it makes more likely (exact
    sequential Bayes over the readings of n + 1 looks against n, :func:`declare_marginals`), less
    ``false_weight`` x the false contacts (0: first detections only)."""
    false_weight: float = Field(default=1.0, ge=0.0, le=1e6)
    declare_looks: int = Field(default=6, ge=1, le=32)
    """Looks per cell the declaration term counts; later ones add nothing."""
    dedup: bool = True
    """Keep only the best prefix per end state (cell, heading) at each level."""
    warm: bool = True
    """Let the previous plan, shifted by one step, compete with the beam's best."""


# --------------------------------------------------------------------------- compiled kernels
@njit_norc  # allocates nothing: no reference counts
def looks_at_nb(ctx, i, x, y, nh, buf):
    """Cells UAV i senses at (x, y) with heading index nh into ``buf``; returns how many."""
    if ctx.foot_kind == FOOT_SWATH:
        return swath_cells(
            x, y, ctx.cos_t[i, nh], ctx.sin_t[i, nh], ctx.cell, ctx.nx, ctx.ny, ctx.foot_r,
            ctx.half_swath[i], buf,
        )
    c = cell_at(x, y, ctx.cell, ctx.nx, ctx.ny)
    if c < 0:
        return 0
    buf[0] = c
    return 1


SLOTS = 4  # others' looks remembered per cell and class: (1 - pd)^4 of a later one is ~1e-4


@njit_norc  # allocates nothing: no reference counts
def add_looks_nb(ctx, occ_n, occ_t, i, cells, times, n_cells, sign):
    """Add (sign +1) or remove (-1) UAV i's looks ``cells[:n_cells]`` (made at steps ``times``)
    to the others' record: per class and cell the number of looks and the steps of the first
    ``SLOTS`` of them (``occ_t`` [C, ncell, SLOTS], unused slots hold a step past any plan)."""
    slots = occ_t.shape[2]
    for e in range(n_cells):
        c = cells[e]
        t = times[e]
        for k in range(occ_n.shape[0]):
            if not ctx.carries[i, k]:
                continue
            if sign > 0:
                occ_n[k, c] += 1
                for s in range(slots):
                    if occ_t[k, c, s] > t:  # keep the slots sorted, drop the latest
                        for r in range(slots - 1, s, -1):
                            occ_t[k, c, r] = occ_t[k, c, r - 1]
                        occ_t[k, c, s] = t
                        break
            else:
                occ_n[k, c] -= 1
                for s in range(slots):
                    if occ_t[k, c, s] == t:
                        for r in range(s, slots - 1):
                            occ_t[k, c, r] = occ_t[k, c, r + 1]
                        occ_t[k, c, slots - 1] = NEVER
                        break


NEVER = 1 << 30


@njit(cache=True, inline="always")
def look_value(val, dpow, dtab, occ_t, carr, c, n_self, t, decl):
    """The value of a look at cell c at step t by a UAV carrying ``carr`` [C], after
    ``n_self`` earlier looks of its own plan there: (gf, gd) with
    gf = Σ over carried classes k with p = val[k, c] > 0 of p·dpow[k, n] (p·pd·(1 - pd)^n, the
    chance it is the first to detect a target there) and, when ``decl``,
    gd = Σ over carried classes of dtab[k, c, n] (:func:`declare_marginals`, the declarations
    it adds); n = the plan's own earlier looks + the other UAVs' recorded looks at steps <= t
    (``occ_t`` slots are sorted), capped at the tables' last column.  The one scoring of a look
    that the beam (:func:`beam_uav_nb`) and a fixed plan's score (:func:`score_plan_nb`) share;
    inlined, so it costs no call and no reference counts."""
    gf = 0.0
    gd = 0.0
    top = dpow.shape[1] - 1
    dtop = dtab.shape[2] - 1
    slots = occ_t.shape[2]
    for k in range(val.shape[0]):
        if carr[k]:
            v = val[k, c]
            if v > 0.0 or decl:
                n = n_self
                for sl in range(slots):
                    if occ_t[k, c, sl] <= t:
                        n += 1
                    else:
                        break
                if v > 0.0:
                    gf += v * dpow[k, min(n, top)]
                if decl:
                    gd += dtab[k, c, min(n, dtop)]
    return gf, gd


@njit(cache=True, inline="always")
def own_tail_acc(s, cells, gains, r, n, ce, ny, ktab, row):
    """``s`` plus the part of the tail map at cell ``ce`` that looks ``cells[r, :n]`` (value
    ``gains[r, :n]``) have taken: Σ_e gains[e]·exp(-L1(ce, c_e) / L) (``ktab`` [d] =
    exp(-d·cell / L)), added one look after the other.  ``row`` [ncell] a cell's row (c // ny
    by table), or None to divide.  Shared by the beam and :func:`score_plan_nb`; inlined."""
    ix = ce // ny if row is None else row[ce]
    iy = ce - ix * ny
    for e in range(n):
        c = cells[r, e]
        jx = c // ny if row is None else row[c]
        s += gains[r, e] * ktab[abs(jx - ix)] * ktab[abs(c - jx * ny - iy)]
    return s


@njit(cache=True)
def cell_rows(nx, ny):
    """[nx·ny] each cell's row c // ny, as a table (the beam's inner loops divide by none)."""
    row = np.empty(nx * ny, dtype=np.int64)
    for ix in range(nx):
        for iy in range(ny):
            row[ix * ny + iy] = ix
    return row


@njit(cache=True)
def score_plan_nb(ctx, i, acts, h_len, val, dpow, occ_t, tail, kp, ktab, self_w, gamma, thrcell,
                  thr_pen, dtab, w_dec, buf, cells_out, times_out, row=None):
    """Score an action sequence of UAV i the way the beam does (value so far + tail at the end):
    each look by :func:`look_value`, the own tail by :func:`own_tail_acc`, the helpers
    :func:`beam_uav_nb` scores its children with.  ``row``: the cells' rows (c // ny) as a
    table, or None.

    Returns (score, number of look cells written to ``cells_out``); -inf when the plan breaks
    the decoder's rules (first action infeasible, a later step unsafe)."""
    kk = ctx.n_actions
    st = ctx.step[i]
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    x = ctx.xy0[i, 0]
    y = ctx.xy0[i, 1]
    hidx = ctx.joff
    anyf = False
    for k in range(kk):
        if ctx.feasible0[i, k]:
            anyf = True
    v = 0.0
    nc = 0
    ce = -1
    gl = 1.0
    gains = np.zeros((1, max(1, cells_out.shape[0])))
    cells2 = cells_out.reshape(1, -1)
    carr = ctx.carries[i]
    decl = w_dec > 0.0
    for h in range(h_len):
        a = acts[h]
        nh = hidx + ctx.hu[a]
        nxp = x + ctx.step_a[i, a] * cos_r[nh]
        nyp = y + ctx.step_a[i, a] * sin_r[nh]
        if h == 0:
            if anyf and not ctx.feasible0[i, a]:
                return -np.inf, 0
        elif not later_ok(nxp, nyp, nh, ctx.kmax, cos_r, sin_r, st, ctx.loop_r[i],
                          ctx.loop_rc[i], ctx.x0, ctx.x1, ctx.y0, ctx.y1):
            return -np.inf, 0
        x, y, hidx = nxp, nyp, nh
        nf = looks_at_nb(ctx, i, x, y, nh, buf)
        g = 0.0
        for f in range(nf):
            c = buf[f]
            ns = 0
            for e in range(nc):
                if cells_out[e] == c:
                    ns += 1
            gf, gd = look_value(val, dpow, dtab, occ_t, carr, c, ns, h, decl)
            gains[0, nc + f] = gf * kp[c]
            g += gf
            if decl:
                g += w_dec * gd
        ce = cell_at(x, y, ctx.cell, ctx.nx, ctx.ny)
        if ce >= 0 and thrcell[ce]:
            g -= thr_pen
        for f in range(nf):
            cells_out[nc] = buf[f]
            times_out[nc] = h
            nc += 1
        v += gl * g
        gl *= gamma
    if ce >= 0:
        v += gl * (tail[ce] - self_w * own_tail_acc(0.0, cells2, gains, 0, nc, ce, ctx.ny, ktab,
                                                    row))
    return v, nc


@njit(cache=True)
def beam_uav_nb(ctx, i, h_len, width, val, dpow, occ_t, tail, kp, ktab, self_w, gamma, thrcell,
                thr_pen, dtab, w_dec, dedup, stamp, out_acts, row=None):
    """Beam search of UAV i's plan (see the module docstring) into ``out_acts`` [H].

    Scores exactly as :func:`score_plan_nb`: the same helpers, :func:`look_value` for each
    look and :func:`own_tail_acc` for the own tail (inlined: no calls, no reference counts).
    ``row``: the cells' rows as a table (:func:`fleet_plan_nb` makes it once), or None.  ``stamp``
    [(ncell + 1)·(2·joff + 1)] int64 scratch of zeros for the end-state dedup (a level writes
    each end state's best child + 1 and clears them again, so it is left zero).  With the cell
    footprint, a child that ends in the same cell as an earlier sibling has that sibling's looks
    and score (they depend on the parent and the cell only), so they are copied, not recomputed
    (13 % of the children from the poses of a paper-s2 episode, where a step is one cell).
    Returns (score, children scored).
    """
    kk = ctx.n_actions
    fs = max(1, ctx.foot_size)
    st = ctx.step[i]
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    sa = ctx.step_a[i]
    hu = ctx.hu
    feas = ctx.feasible0[i]
    carr = ctx.carries[i]
    rr = ctx.loop_r[i]
    rc = ctx.loop_rc[i]
    km = ctx.kmax
    x0, x1, y0, y1 = ctx.x0, ctx.x1, ctx.y0, ctx.y1
    cell, nx, ny = ctx.cell, ctx.nx, ctx.ny
    swath = ctx.foot_kind == FOOT_SWATH
    foot_r = ctx.foot_r
    hs = ctx.half_swath[i]
    decl = w_dec > 0.0
    nst = 2 * ctx.joff + 1
    anyf = False
    for k in range(kk):
        if feas[k]:
            anyf = True
    lcap = h_len * fs
    # two beams (the current one and the next), swapped each level
    bx = np.empty((2, width))
    by = np.empty((2, width))
    bh = np.empty((2, width), dtype=np.int64)
    bv = np.empty((2, width))
    bs = np.empty((2, width))
    bnc = np.zeros((2, width), dtype=np.int64)
    bcells = np.empty((2, width, lcap), dtype=np.int64)
    bgain = np.empty((2, width, lcap))
    bacts = np.empty((2, width, h_len), dtype=np.int64)
    m_max = width * kk
    c_par = np.empty(m_max, dtype=np.int64)
    c_act = np.empty(m_max, dtype=np.int64)
    c_x = np.empty(m_max)
    c_y = np.empty(m_max)
    c_h = np.empty(m_max, dtype=np.int64)
    c_v = np.empty(m_max)
    c_s = np.empty(m_max)
    c_key = np.empty(m_max, dtype=np.int64)
    c_nf = np.empty(m_max, dtype=np.int64)
    c_ce = np.empty(m_max, dtype=np.int64)  # each child's end cell
    c_cells = np.empty((m_max, fs), dtype=np.int64)
    c_gain = np.empty((m_max, fs))
    keep = np.empty(m_max, dtype=np.int64)
    buf = np.empty(fs, dtype=np.int64)
    if row is None:
        row = cell_rows(nx, ny)
    bcells2 = bcells.reshape(2 * width, lcap)  # a beam entry's looks by row (cur·width + b)
    bgain2 = bgain.reshape(2 * width, lcap)
    inv = ctx.cell_inv
    deep = 0.5 * st + rc + rr + 1e-9  # paths.later_ok's depth beyond which no circle leaves
    cur = 0
    n_b = 1
    bx[0, 0] = ctx.xy0[i, 0]
    by[0, 0] = ctx.xy0[i, 1]
    bh[0, 0] = ctx.joff
    bv[0, 0] = 0.0
    bs[0, 0] = 0.0
    depth = 0
    scored = 0
    gl = 1.0
    for lev in range(h_len):
        g_tail = gl * gamma
        m = 0
        for b in range(n_b):
            pnc = bnc[cur, b]
            m_b = m  # this parent's first child
            for k in range(kk):
                nh = bh[cur, b] + hu[k]
                x = bx[cur, b] + sa[k] * cos_r[nh]
                y = by[cur, b] + sa[k] * sin_r[nh]
                if lev == 0:
                    if anyf and not feas[k]:
                        continue
                else:  # paths.later_ok, written out (deep inside: no circle tests)
                    if not (x0 <= x and x <= x1 and y0 <= y and y <= y1):
                        continue
                    if not (x - x0 > deep and x1 - x > deep and y - y0 > deep
                            and y1 - y > deep):
                        if not circle_inside(x, y, cos_r[nh + km], sin_r[nh + km], st, rr, rc,
                                             1.0, x0, x1, y0, y1):
                            if not circle_inside(x, y, cos_r[nh - km], sin_r[nh - km], st, rr,
                                                 rc, -1.0, x0, x1, y0, y1):
                                continue
                ce = cell_of(x, y, cell, inv, nx, ny)
                twin = -1  # a sibling in the same cell has this child's looks and score
                if not swath:
                    for q in range(m_b, m):
                        if c_ce[q] == ce:
                            twin = q
                            break
                if twin >= 0:
                    nf = c_nf[twin]
                    for f in range(nf):
                        c_cells[m, f] = c_cells[twin, f]
                        c_gain[m, f] = c_gain[twin, f]
                    cv = c_v[twin]
                    cs = c_s[twin]
                else:
                    if swath:
                        nf = swath_cells(x, y, cos_r[nh], sin_r[nh], cell, nx, ny, foot_r, hs,
                                         buf)
                    else:
                        nf = 0
                        if ce >= 0:
                            buf[0] = ce
                            nf = 1
                    g = 0.0
                    for f in range(nf):
                        c = buf[f]
                        ns = 0
                        for e in range(pnc):
                            if bcells[cur, b, e] == c:
                                ns += 1
                        gf, gd = look_value(val, dpow, dtab, occ_t, carr, c, ns, lev, decl)
                        g += gf
                        if decl:
                            g += w_dec * gd
                        c_cells[m, f] = c
                        c_gain[m, f] = gf * kp[c]
                    if ce >= 0 and thrcell[ce]:
                        g -= thr_pen
                    cv = bv[cur, b] + gl * g
                    tl = 0.0
                    if ce >= 0:
                        tl = tail[ce]
                        if self_w > 0.0:  # the parent's looks, then this move's
                            own = own_tail_acc(0.0, bcells2, bgain2, cur * width + b, pnc, ce,
                                               ny, ktab, row)
                            own = own_tail_acc(own, c_cells, c_gain, m, nf, ce, ny, ktab, row)
                            tl -= self_w * own
                    cs = cv + g_tail * tl
                c_par[m] = b
                c_act[m] = k
                c_x[m] = x
                c_y[m] = y
                c_h[m] = nh
                c_v[m] = cv
                c_s[m] = cs
                c_key[m] = (ce + 1) * nst + nh
                c_nf[m] = nf
                c_ce[m] = ce
                m += 1
        scored += m
        if m == 0:
            break
        # the beam's next level: the first ``width`` children of a stable sort by descending
        # score, skipping a child whose end state an earlier one already has (dedup).  The
        # same children in the same order, without the sort: per end state the best child (the
        # first in that order), then those best children inserted in index order into the
        # kept list, which stays sorted (a tie goes after: the stable order) and drops its last
        if dedup:
            for q in range(m):
                k = c_key[q]
                s0 = stamp[k]  # 0: no child in this state yet, else its best child + 1
                if s0 == 0 or c_s[q] > c_s[s0 - 1]:
                    stamp[k] = q + 1
        n_new = 0
        for q in range(m):
            if dedup and stamp[c_key[q]] != q + 1:
                continue
            v = c_s[q]
            if n_new == width:
                if not v > c_s[keep[width - 1]]:
                    continue
                j = width - 1
            else:
                j = n_new
                n_new += 1
            while j > 0 and c_s[keep[j - 1]] < v:
                keep[j] = keep[j - 1]
                j -= 1
            keep[j] = q
        if dedup:  # leave the scratch clean for the next level and the next call
            for r in range(m):
                stamp[c_key[r]] = 0
        nxt = 1 - cur
        for r in range(n_new):
            q = keep[r]
            b = c_par[q]
            bx[nxt, r] = c_x[q]
            by[nxt, r] = c_y[q]
            bh[nxt, r] = c_h[q]
            bv[nxt, r] = c_v[q]
            bs[nxt, r] = c_s[q]
            for h in range(lev):
                bacts[nxt, r, h] = bacts[cur, b, h]
            bacts[nxt, r, lev] = c_act[q]
            nc = bnc[cur, b]
            for e in range(nc):
                bcells[nxt, r, e] = bcells[cur, b, e]
                bgain[nxt, r, e] = bgain[cur, b, e]
            for f in range(c_nf[q]):
                bcells[nxt, r, nc + f] = c_cells[q, f]
                bgain[nxt, r, nc + f] = c_gain[q, f]
            bnc[nxt, r] = nc + c_nf[q]
        cur = nxt
        n_b = n_new
        depth = lev + 1
        gl *= gamma
    straight = (kk - 1) // 2
    if depth == 0:
        for h in range(h_len):
            out_acts[h] = straight
        return -np.inf, scored
    best = 0
    for b in range(n_b):
        if bs[cur, b] > bs[cur, best]:
            best = b
    for h in range(h_len):
        out_acts[h] = bacts[cur, best, h] if h < depth else straight
    return bs[cur, best], scored


@njit(cache=True)
def tail_nb(ctx, i, val, pd, miss_pow, occ_n, keep, lam, tail_sum, r_tail, ktab, r_near, r_far,
            local_w, r_local):
    """UAV i's value beyond the horizon: (tail [ncell] read at a plan's end, kp [ncell] the
    share of the plan's own looks taken out of it, ktab [nx + ny] the kernel by L1 cell distance,
    self_w the weight of the own looks; 0 when the tail is not a sum).  The residual first-look
    value g = sum over carried classes of pd·p·(1 - pd)^(others' looks) (``miss_pow`` [C, L]),
    seen through :func:`~swarmsearch.core.utility.smooth_l1_nb` with the per-cell factors r."""
    ncls, ncell = val.shape
    nx = ctx.nx
    ny = ctx.ny
    if lam == 0.0:
        return np.zeros(ncell), np.zeros(ncell), np.ones(nx + ny), 0.0
    top = miss_pow.shape[1] - 1
    g = np.zeros(ncell)
    for k in range(ncls):
        if ctx.carries[i, k]:
            for c in range(ncell):
                g[c] += pd[k] * val[k, c] * miss_pow[k, min(occ_n[k, c], top)]
    kp = keep[i]
    gk = np.empty(ncell)
    for c in range(ncell):
        gk[c] = g[c] * kp[c]
    if tail_sum:
        sm = smooth_l1_nb(gk.reshape(nx, ny), r_tail, np.bool_(False))
        tail = np.empty(ncell)
        f = sm.reshape(-1)
        for c in range(ncell):
            tail[c] = lam * f[c]
        return tail, kp, ktab, lam
    near = smooth_l1_nb(gk.reshape(nx, ny), r_near, np.bool_(False))
    far = smooth_l1_nb(near, r_far, np.bool_(True)).reshape(-1)
    out = np.empty(ncell)
    for c in range(ncell):
        out[c] = lam * far[c]
    if local_w > 0.0:
        loc = smooth_l1_nb(g.reshape(nx, ny), r_local, np.bool_(True)).reshape(-1)
        for c in range(ncell):
            out[c] = out[c] + local_w * loc[c]
    return out, np.zeros(ncell), np.ones(nx + ny), 0.0


@njit(cache=True)
def fleet_plan_nb(ctx, plans, alive, h, width, passes, warm, straight, val, use_w, wval, keep,
                  pd, dpow, miss_pow, lam, tail_sum, r_tail, ktab, r_near, r_far, local_w,
                  r_local, gamma, thrcell, thr_pen, dtab, w_dec, dedup, stamp, best_scores):
    """One decision of the fleet, UAV after UAV (Gauss-Seidel), in one compiled call.

    ``plans`` [N, H] holds the warm plans (the previous decision's, shifted) and receives the
    chosen ones; ``best_scores`` [N] their scores.  First the warm plans' looks are recorded
    (a warm plan the decoder's rules now refuse is replaced by straight on); then for each pass
    and each living UAV its looks are taken out, its tail built (:func:`tail_nb`) against the
    others' looks, its beam searched (:func:`beam_uav_nb`), the warm plan competes if ``warm``,
    and the choice's looks go back in.  ``wval`` [N, ncell] weights each UAV's look values
    (``use_w``; the clusters' poaching share).  Returns (children scored, path steps rescored).
    """
    n = plans.shape[0]
    ncls, ncell = val.shape
    fs = max(1, ctx.foot_size)
    cells = np.full((n, h * fs), -1, dtype=np.int64)
    times = np.zeros((n, h * fs), dtype=np.int64)
    ncells = np.zeros(n, dtype=np.int64)
    occ_n = np.zeros((ncls, ncell), dtype=np.int64)
    occ_t = np.full((ncls, ncell, SLOTS), NEVER, dtype=np.int64)
    buf = np.empty(fs, dtype=np.int64)
    zero_tail = np.zeros(ncell)
    ktab0 = np.ones(ctx.nx + ctx.ny)
    row = cell_rows(ctx.nx, ctx.ny)
    work = 0
    for i in range(n):  # the warm plans' looks
        if not alive[i]:
            continue
        work += h
        sc, nc = score_plan_nb(ctx, i, plans[i], h, val, dpow, occ_t, zero_tail, zero_tail,
                               ktab0, 0.0, 1.0, thrcell, 0.0, dtab, 0.0, buf, cells[i], times[i],
                               row)
        if not np.isfinite(sc):
            plans[i, :] = straight
            work += h
            sc, nc = score_plan_nb(ctx, i, plans[i], h, val, dpow, occ_t, zero_tail, zero_tail,
                                   ktab0, 0.0, 1.0, thrcell, 0.0, dtab, 0.0, buf, cells[i],
                                   times[i], row)
            if not np.isfinite(sc):
                nc = 0
        ncells[i] = nc
        add_looks_nb(ctx, occ_n, occ_t, i, cells[i], times[i], nc, np.int64(1))
    scored = 0
    out = np.empty(h, dtype=np.int64)
    choice = np.empty(h, dtype=np.int64)
    vi = val.copy() if use_w else val  # the UAV's poach-weighted look values
    for _ in range(passes):
        for i in range(n):
            if not alive[i]:
                continue
            add_looks_nb(ctx, occ_n, occ_t, i, cells[i], times[i], ncells[i], np.int64(-1))
            if use_w:
                for k in range(ncls):
                    for c in range(ncell):
                        vi[k, c] = val[k, c] * wval[i, c]
            tail, kp, ktab_i, self_w = tail_nb(ctx, i, vi, pd, miss_pow, occ_n, keep, lam,
                                               tail_sum, r_tail, ktab, r_near, r_far, local_w,
                                               r_local)
            s_beam, sc_n = beam_uav_nb(ctx, i, h, width, vi, dpow, occ_t, tail, kp, ktab_i,
                                       self_w, gamma, thrcell, thr_pen, dtab, w_dec, dedup, stamp,
                                       out, row)
            scored += sc_n
            choice[:] = out
            s_best = s_beam
            if warm:
                s_warm, _ = score_plan_nb(ctx, i, plans[i], h, vi, dpow, occ_t, tail, kp, ktab_i,
                                          self_w, gamma, thrcell, thr_pen, dtab, w_dec, buf,
                                          cells[i], times[i], row)
                scored += h
                if s_warm >= s_beam:
                    choice[:] = plans[i]
                    s_best = s_warm
            work += h
            sc, nc = score_plan_nb(ctx, i, choice, h, val, dpow, occ_t, zero_tail, zero_tail,
                                   ktab0, 0.0, 1.0, thrcell, 0.0, dtab, 0.0, buf, cells[i],
                                   times[i], row)
            if not np.isfinite(sc):
                nc = 0
            plans[i, :] = choice
            ncells[i] = nc
            best_scores[i] = s_best
            add_looks_nb(ctx, occ_n, occ_t, i, cells[i], times[i], nc, np.int64(1))
    return scored, work


# --------------------------------------------------------------------------- the planner
@register
class LookaheadPlanner(Planner):
    """Sequential allocation of long-horizon beam plans on expected first detections."""

    name = "lookahead"
    description = (
        "ours: UAV-after-UAV 16-step beam plans on expected first detections, time-aware, "
        "formations shared out"
    )
    Params = LookaheadParams
    plan_unread = {
        "horizon": "lookahead plans its own horizon: pass params={'horizon': n} (default 16); "
                   "plan(horizon=) is the swarm planners' H",
        "utility": "lookahead scores expected first detections with its own parameters, not "
                   "the eq 17-21 utility: pass params= (declare_weight, threat_penalty, "
                   "discount, tail_weight, ...; docs/cli.md)",
        "min_separation_km": "lookahead keeps the UAVs apart by its claims, not a minimum "
                             "separation: pass params={'claim_km': d}",
        "seed": "lookahead is deterministic: it draws no random numbers, so the seed changes "
                "nothing",
    }

    @classmethod
    def unread_arguments(cls, params: PlannerParams) -> dict[str, str]:
        out = dict(cls.plan_unread)
        if params.rule_terms == "none":  # type: ignore[attr-defined]
            out["regions"] = ("lookahead reads rule regions only with params={'rule_terms': "
                              "'paper'} or 'weight' (default 'none')")
        if params.declare_weight <= 0.0:  # type: ignore[attr-defined]
            out["pf"] = ("lookahead reads pf only in its declaration term: pass params="
                         "{'declare_weight': w} with w > 0 (default 0)")
        return out

    def reset(self) -> None:
        super().reset()
        self._prev: np.ndarray | None = None
        self._stamp: np.ndarray | None = None
        self._assigned: np.ndarray | None = None
        self._consts: tuple | None = None
        self._spec: UtilitySpec | None = None
        self._threats: tuple[bytes, np.ndarray] | None = None

    def plan_horizon(self) -> int:
        return int(self.params.horizon)  # type: ignore[attr-defined]

    def width(self) -> int:
        """The beam width: the widest the budget pays for, at most ``width``; 0 when the budget
        cannot pay for a beam of one (then the previous plan is flown, unscored)."""
        p = self.params
        n = max(1, self.model.n_uavs)
        k = self.model.n_actions
        # at most 2 scorings per UAV of the warm plans, then per pass W·K children + 2 scorings
        per_pass = (self.planning.budget - 2 * n) // (n * p.passes) - 2  # type: ignore[attr-defined]
        w = max(0, per_pass // k)
        return min(w, int(p.width)) if p.width is not None else w  # type: ignore[attr-defined]

    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        p = self.params
        h = int(p.horizon)  # type: ignore[attr-defined]
        # the context's kinematics only: none of the eq 17-21 maps (values=False)
        if self._spec is None:
            self._spec = self.planning.utility.model_copy(update={"terminal_share": 0.0,
                                                                  "objective": "paper"})
        ctx = build_context(m, obs, self._spec, h, m.tau_hp, m.tau_lp, values=False)
        n = m.n_uavs
        width = self.width()
        if width == 0:
            return self._unscored(obs, ctx, h)
        ncls, ncell = ctx.val.shape
        tpm = np.asarray(obs.tpm, dtype=float).reshape(ncls, -1)
        mask = np.asarray(obs.search_mask, dtype=bool)
        if p.explain_km > 0.0 and obs.contacts:  # type: ignore[attr-defined]
            mask = mask & ~explained_cells(m, obs, p.explain_km, ncls, ctx.nx, ctx.ny)  # type: ignore[attr-defined]
        mask = mask.reshape(ncls, -1)
        val = np.where(mask, tpm, 0.0)
        if p.rule_terms != "none":  # type: ignore[attr-defined]
            w = region_weights(np.asarray(obs.regions), m.tau_hp, m.tau_lp, p.rule_terms)  # type: ignore[attr-defined]
            val = val * w.reshape(ncls, -1)
        val = np.ascontiguousarray(val)
        pd, miss_pow, dpow, tail = self._constants(ctx, ncls)
        lam, tail_sum, r_tail, ktab, r_near, r_far, local_w, r_local = tail
        key = np.asarray(obs.threats, dtype=float).tobytes()  # they change with a declaration
        if self._threats is None or self._threats[0] != key:
            self._threats = (key, threat_cells(obs.threats, m.cell_km, ctx.nx, ctx.ny))
        thrcell = self._threats[1]
        nst = ncell * (2 * ctx.joff + 1) + 2 * ctx.joff + 1
        if self._stamp is None or self._stamp.shape[0] < nst:
            self._stamp = np.zeros(nst, dtype=np.int64)
        if self._prev is None or self._prev.shape[1] != h:
            plans = np.full((n, h), m.straight_action, dtype=np.int64)
        else:
            plans = shift_plan(self._prev, m.straight_action)
        alive = np.asarray(obs.uav_alive, dtype=bool)
        keep, wval = self._allocate(ctx, obs, val, pd, alive)
        w_dec = float(p.declare_weight)  # type: ignore[attr-defined]
        dtab = (declare_marginals(val, mask, pd, np.asarray(m.pf, dtype=float)[:ncls],
                                  m.confirm_threshold, int(p.declare_looks),  # type: ignore[attr-defined]
                                  float(p.false_weight))  # type: ignore[attr-defined]
                if w_dec > 0.0 else np.zeros((ncls, 1, 1)))
        best_scores = np.full(n, np.nan)
        warm = bool(p.warm and self._prev is not None)  # type: ignore[attr-defined]
        scored, work = fleet_plan_nb(
            ctx, plans, alive, h, width, int(p.passes), warm, m.straight_action,  # type: ignore[attr-defined]
            val, wval is not None, keep if wval is None else wval, keep, pd, dpow, miss_pow,
            lam, tail_sum, r_tail, ktab, r_near, r_far, local_w, r_local,
            float(p.discount), thrcell, float(p.threat_penalty), dtab, w_dec, bool(p.dedup),  # type: ignore[attr-defined]
            self._stamp, best_scores,
        )
        self._prev = plans.copy()
        acts = np.where(alive, plans[:, 0], m.straight_action)
        paths = decode_paths(ctx, plans, np.asarray(obs.uav_xy, dtype=float))
        evals = int(math.ceil((scored + work) / h))
        # its scores are expected first detections, not eq 21's normalised utility: reported in
        # extras, not as Decision.utility (the report's fitness column compares eq 21 values)
        return Decision(
            actions=acts,
            paths=paths,
            evaluations=evals,
            extras={"plan": plans.copy(), "width": width, "children": scored,
                    "score": best_scores.copy()},
        )

    def _unscored(self, obs: Observation, ctx, h: int) -> Decision:
        """A budget too small for a beam of one: fly the previous plan shifted (straight on at
        first), repaired by the decoder (:mod:`swarmsearch.core.paths`); no evaluation."""
        m = self.model
        if self._prev is None or self._prev.shape[1] != h:
            plans = np.full((m.n_uavs, h), m.straight_action, dtype=np.int64)
        else:
            plans = shift_plan(self._prev, m.straight_action)
        for i in range(m.n_uavs):  # the decoder's repair: allowed first move, safe later ones
            if obs.uav_alive[i]:
                out = np.empty((1, h), dtype=np.int64)
                decode_many_nb(ctx, i, plans[i : i + 1].copy(), out, np.empty((1, h, 2)),
                               np.empty((1, h), dtype=np.int64))
                plans[i] = out[0]
        self._prev = plans.copy()
        acts = np.where(np.asarray(obs.uav_alive, dtype=bool), plans[:, 0], m.straight_action)
        paths = decode_paths(ctx, plans, np.asarray(obs.uav_xy, dtype=float))
        return Decision(actions=acts, paths=paths, evaluations=0, extras={"plan": plans.copy()})

    # ----------------------------------------------------------------- beyond the horizon
    def _allocate(self, ctx, obs, val, pd, alive):
        """(keep [N, ncell] the share of each cell's value in UAV i's tail, wval [N, ncell] or
        None: the weight of each cell's value in UAV i's plan)."""
        p = self.params
        n = self.model.n_uavs
        ncell = val.shape[1]
        if p.allocation == "none" or n <= 1:  # type: ignore[attr-defined]
            return np.ones((n, ncell)), None
        if p.allocation == "clusters":  # type: ignore[attr-defined]
            return self._clusters(ctx, obs, val, pd, alive)
        carries = np.asarray(ctx.carries, dtype=float)
        g = np.einsum("nk,kc->nc", carries, pd[:, None] * val)
        xy = np.asarray(obs.uav_xy, dtype=float)
        cx = (np.arange(ctx.nx) + 0.5) * ctx.cell
        cy = (np.arange(ctx.ny) + 0.5) * ctx.cell
        d2 = (cx[None, :, None] - xy[:, 0, None, None]) ** 2 + (
            cy[None, None, :] - xy[:, 1, None, None]
        ) ** 2
        d2 = np.where(alive[:, None, None], d2, np.inf).reshape(n, -1)
        near = np.stack(
            [
                smooth_value(g[i].reshape(ctx.nx, ctx.ny), ctx.cell, p.tail_near_km).reshape(-1)  # type: ignore[attr-defined]
                for i in range(n)
            ]
        )
        return tail_claims(near, d2, alive, cx, cy, p.tail_far_km, p.claim_km), None  # type: ignore[attr-defined]

    def _clusters(self, ctx, obs, val, pd, alive):
        p = self.params
        n = self.model.n_uavs
        nx, ny, cell = ctx.nx, ctx.ny, ctx.cell
        g = carried_value_nb(val, pd, ctx.carries)
        peaks, mass = find_clusters(g.reshape(nx, ny), cell, p.cluster_km, p.cluster_radius_km,  # type: ignore[attr-defined]
                                    n + 2)
        keep = np.ones((n, g.shape[0]))
        wval = np.ones((n, g.shape[0]))
        if not len(peaks):
            self._assigned = None
            return keep, wval
        xy = np.asarray(obs.uav_xy, dtype=float)
        step = np.maximum(np.asarray(self.model.step_km, dtype=float), 1e-9)
        d = peak_distances_nb(xy, peaks, step)
        score = mass[None, :] * float(p.cluster_discount) ** d  # type: ignore[attr-defined]
        prev = self._assigned
        if prev is not None:
            sticky_scores_nb(score, prev, peaks, float(p.cluster_radius_km),  # type: ignore[attr-defined]
                             1.0 + p.stickiness)  # type: ignore[attr-defined]
        owner = assign_clusters(score, np.asarray(alive, dtype=np.bool_))
        self._assigned = owned_peaks_nb(owner, peaks)
        r2 = float(p.cluster_radius_km) ** 2  # type: ignore[attr-defined]
        cluster_shares_nb(owner, peaks, nx, ny, cell, r2, float(p.poach_share), keep, wval)  # type: ignore[attr-defined]
        return keep, wval

    def _constants(self, ctx, ncls: int) -> tuple:
        """What a decision reads that depends on the model and the parameters only, built on
        the first decision and kept: (pd [C], miss_pow [C, L] = (1 - pd)^n, dpow = pd·miss_pow,
        :meth:`_tail_spec`), L = N·H·F + 2 the most looks a cell can get in one decision."""
        if self._consts is None:
            m = self.model
            pd = np.asarray(m.pd, dtype=float)[:ncls]
            looks = m.n_uavs * int(self.params.horizon) * max(1, m.footprint_size) + 2  # type: ignore[attr-defined]
            miss_pow = (1.0 - pd)[:, None] ** np.arange(looks)[None]
            self._consts = (pd, miss_pow, np.ascontiguousarray(pd[:, None] * miss_pow),
                            self._tail_spec(ctx))
        return self._consts

    def _tail_spec(self, ctx) -> tuple:
        """The value beyond the horizon, as :func:`tail_nb` reads it: (lam, sum kernel?, r of
        ``tail_km``, ktab [nx + ny] exp(-d·cell / ``tail_km``), r of ``tail_near_km``, r of
        ``tail_far_km``, ``local_weight``, r of ``local_km``), r = exp(-cell / scale) the
        per-cell factor of :func:`~swarmsearch.core.utility.smooth_value`."""
        p = self.params
        cell = ctx.cell

        def r(km: float) -> float:
            return math.exp(-cell / km)

        km = float(p.tail_km)  # type: ignore[attr-defined]
        ktab = np.exp(-np.arange(ctx.nx + ctx.ny) * cell / km)
        return (float(p.tail_weight), p.tail_kernel == "sum", r(km), ktab,  # type: ignore[attr-defined]
                r(p.tail_near_km), r(p.tail_far_km), float(p.local_weight), r(p.local_km))  # type: ignore[attr-defined]


def declare_marginals(val, mask, pd, pf, thr: float, looks: int, false_weight: float):
    """[C, ncell, looks + 1]: the expected declarations the (n+1)-th look at a cell adds to n
    looks (n = 0..looks-1; the last entry 0): p·ΔA(n) - false_weight·(1 - p)·ΔB(n), with A and
    B the chances that n looks' readings take the cell's posterior across the confirmation
    threshold with a target there and without (:func:`~swarmsearch.core.utility.declare_table_nb`,
    the declare objective's exact sequential Bayes), p the cell's look value ``val``."""
    v = declare_table_nb(np.ascontiguousarray(val), np.ascontiguousarray(mask), pd, pf, float(thr),
                         int(looks), 1.0, 0.0, float(false_weight))
    out = np.zeros((v.shape[0], v.shape[1], looks + 1))
    out[:, :, :looks] = np.diff(v, axis=2)
    return out


def find_clusters(g: np.ndarray, cell_km: float, scale_km: float, radius_km: float, most: int):
    """Peaks of the value map summed over ``scale_km`` (an exp(-L1/scale) kernel), each at least
    ``radius_km`` from the ones before it, best first, at most ``most``, and the value within
    ``radius_km`` of each (not shared: a cell counts for the first peak near it).

    Returns (peaks [J, 2] km, mass [J])."""
    sm = smooth_value(g, cell_km, scale_km, "sum")
    return peaks_nb(np.ascontiguousarray(g, dtype=float), sm, cell_km, radius_km, most)


@njit(cache=True)
def carried_value_nb(val, pd, carries):
    """[ncell] sum over the classes some UAV carries of pd·val, in class order (the clusters'
    value map; ``(pd[union, None] * val[union]).sum(axis=0)`` without its temporaries)."""
    ncls, ncell = val.shape
    g = np.zeros(ncell)
    first = True
    for k in range(ncls):
        used = False
        for i in range(carries.shape[0]):
            if carries[i, k]:
                used = True
        if not used:
            continue
        for c in range(ncell):
            v = pd[k] * val[k, c]
            g[c] = v if first else g[c] + v
        first = False
    return g


@njit(cache=True)
def peak_distances_nb(xy, peaks, step):
    """[N, J] distance from each UAV to each peak, in steps of that UAV (``step`` [N] km)."""
    n = xy.shape[0]
    nj = peaks.shape[0]
    d = np.empty((n, nj))
    for i in range(n):
        for j in range(nj):
            dx = xy[i, 0] - peaks[j, 0]
            dy = xy[i, 1] - peaks[j, 1]
            d[i, j] = math.sqrt(dx * dx + dy * dy) / step[i]
    return d


@njit(cache=True)
def sticky_scores_nb(score, prev, peaks, radius, factor):
    """Multiply in place the score of each UAV for the peaks within ``radius`` of its previous
    cluster (``prev`` [N, 2], NaN: none) by ``factor`` (1 + stickiness)."""
    for i in range(score.shape[0]):
        for j in range(score.shape[1]):
            dx = prev[i, 0] - peaks[j, 0]
            dy = prev[i, 1] - peaks[j, 1]
            f = factor if math.sqrt(dx * dx + dy * dy) <= radius else 1.0
            score[i, j] = score[i, j] * f


@njit(cache=True)
def owned_peaks_nb(owner, peaks):
    """[N, 2] each UAV's cluster's peak (NaN for a UAV without one)."""
    out = np.full((owner.shape[0], 2), np.nan)
    for i in range(owner.shape[0]):
        if owner[i] >= 0:
            out[i, 0] = peaks[owner[i], 0]
            out[i, 1] = peaks[owner[i], 1]
    return out


@njit(cache=True)
def box_rows(p, radius, cell, n):
    """[lo, hi): the rows whose centres (a + 0.5)·cell can lie within ``radius`` of p, with a
    row of margin each side, clipped to [0, n)."""
    lo = int(math.floor((p - radius) / cell - 0.5)) - 1
    hi = int(math.ceil((p + radius) / cell - 0.5)) + 2
    return max(lo, 0), min(hi, n)


@njit(cache=True)
def peaks_nb(g, sm, cell_km, radius_km, most):
    """:func:`find_clusters` after the smoothing: greedy peaks, none under 5 % of the best, a
    peak's disk of ``radius_km`` its mass, nothing within 2 x ``radius_km`` of it a later peak."""
    nx, ny = g.shape
    free = np.ones((nx, ny), dtype=np.bool_)
    peaks = np.zeros((most, 2))
    mass = np.zeros(most)
    top = sm.max()
    r2 = radius_km * radius_km
    j = 0
    while j < most and top > 0.0:
        best = -1.0
        bx = 0
        by = 0
        for a in range(nx):
            for b in range(ny):
                if free[a, b] and sm[a, b] > best:
                    best = sm[a, b]
                    bx = a
                    by = b
        if best <= 0.05 * top:
            break
        px = (bx + 0.5) * cell_km
        py = (by + 0.5) * cell_km
        peaks[j, 0] = px
        peaks[j, 1] = py
        # the disks' cells lie in their bounding boxes (one cell of margin each side; the
        # test is the same, so the same cells are summed in the same order)
        tot = 0.0
        a0, a1 = box_rows(px, radius_km, cell_km, nx)
        b0, b1 = box_rows(py, radius_km, cell_km, ny)
        for a in range(a0, a1):
            dx = (a + 0.5) * cell_km - px
            for b in range(b0, b1):
                dy = (b + 0.5) * cell_km - py
                d2 = dx * dx + dy * dy
                if d2 <= r2 and free[a, b]:
                    tot += g[a, b]
        a0, a1 = box_rows(px, 2.0 * radius_km, cell_km, nx)
        b0, b1 = box_rows(py, 2.0 * radius_km, cell_km, ny)
        for a in range(a0, a1):
            dx = (a + 0.5) * cell_km - px
            for b in range(b0, b1):
                dy = (b + 0.5) * cell_km - py
                if dx * dx + dy * dy <= 4.0 * r2:
                    free[a, b] = False
        mass[j] = tot
        j += 1
    return peaks[:j].copy(), mass[:j].copy()


@njit(cache=True)
def assign_clusters(score, alive):
    """Greedy assignment of UAVs to clusters: repeatedly the (UAV, cluster) pair with the best
    score among the UAVs still free takes it (the first such pair on a tie); a cluster's later
    UAVs count half the share of the one before (diminishing returns).  Returns owner [N]
    (cluster index, -1: none)."""
    n, nj = score.shape
    owner = np.full(n, -1, dtype=np.int64)
    share = np.ones(nj)
    free = alive.copy()
    for _ in range(n):
        bi = -1
        bc = -1
        bs = 0.0
        for i in range(n):
            if not free[i]:
                continue
            for c in range(nj):
                v = score[i, c] * share[c]
                if v > bs:
                    bs = v
                    bi = i
                    bc = c
        if bi < 0:
            break
        owner[bi] = bc
        free[bi] = False
        share[bc] *= 0.5
    return owner


@njit(cache=True)
def cluster_shares_nb(owner, peaks, nx, ny, cell, r2, poach, keep, wval):
    """Fill keep [N, ncell] and wval [N, ncell] (both ones on entry) from the clusters'
    owners: a UAV's tail keeps only the disk (radius² ``r2``) of its own cluster, and in its
    plan the cells of the other UAVs' clusters (outside its own) count ``poach`` of their value."""
    n = owner.shape[0]
    nj = peaks.shape[0]
    ncell = nx * ny
    inside = np.zeros((nj, ncell), dtype=np.bool_)
    for j in range(nj):
        for a in range(nx):
            dx = (a + 0.5) * cell - peaks[j, 0]
            for b in range(ny):
                dy = (b + 0.5) * cell - peaks[j, 1]
                inside[j, a * ny + b] = dx * dx + dy * dy <= r2
    # another UAV's cluster (owner[o] != owner[i], so o != i) covers a cell outside UAV i's
    # own exactly when some owned cluster covers it: count them once per cell
    owned = np.zeros(nj, dtype=np.bool_)
    for o in range(n):
        if owner[o] >= 0:
            owned[owner[o]] = True
    covered = np.zeros(ncell, dtype=np.bool_)
    for j in range(nj):
        if owned[j]:
            for c in range(ncell):
                if inside[j, c]:
                    covered[c] = True
    for i in range(n):
        j = owner[i]
        if j < 0:
            continue
        for c in range(ncell):
            mine = inside[j, c]
            theirs = not mine and covered[c]
            keep[i, c] = 1.0 if mine else 0.0
            wval[i, c] = poach if theirs else 1.0


def threat_cells(threats, cell_km: float, nx: int, ny: int) -> np.ndarray:
    """[ncell] bool: the cell's centre lies inside a threat disk (x, y, radius)."""
    th = np.asarray(threats, dtype=float).reshape(-1, 3)
    out = np.zeros((nx, ny), dtype=bool)
    if th.shape[0]:
        cx = (np.arange(nx) + 0.5) * cell_km
        cy = (np.arange(ny) + 0.5) * cell_km
        for x, y, r in th:
            out |= (cx[:, None] - x) ** 2 + (cy[None, :] - y) ** 2 <= r * r
    return out.reshape(-1)


def decode_paths(ctx, plans, xy0):
    """[N, H+1, 2] the planned positions (index 0 the current one), for the trace and viewer."""
    return decode_paths_nb(plans, xy0, ctx.joff, ctx.hu, ctx.step_a, ctx.cos_t, ctx.sin_t)


@njit(cache=True)
def decode_paths_nb(plans, xy0, joff, hu, step_a, cos_t, sin_t):
    """:func:`decode_paths` with the few arrays it reads (a Context costs ~6 µs a call)."""
    n, h = plans.shape
    out = np.zeros((n, h + 1, 2))
    for i in range(n):
        x = xy0[i, 0]
        y = xy0[i, 1]
        hidx = joff
        out[i, 0, 0] = x
        out[i, 0, 1] = y
        for t in range(h):
            a = plans[i, t]
            hidx += hu[a]
            x += step_a[i, a] * cos_t[i, hidx]
            y += step_a[i, a] * sin_t[i, hidx]
            out[i, t + 1, 0] = x
            out[i, t + 1, 1] = y
    return out
