"""``beam``: deterministic beam search over action sequences, the strong reference optimiser.

For each living UAV in turn (Gauss-Seidel, against the other UAVs' incumbent plans, as the
swarm planners do), plans are grown one step at a time: every kept prefix of length l is
extended by every one of the K actions and the children are decoded into feasible paths
(:mod:`swarmsearch.core.paths`).  Each child is completed to H steps by a greedy tail (at each
later step the allowed move whose cell adds the most look value, earlier looks of the plan
discounted: :func:`greedy_tail_nb`) and the completed plan is scored, so prefixes are ranked by
the utility of a whole plan they can lead to: a lower bound on their best completion, in the
same units at every length, whatever the utility.  The W best children (W the beam width) are
kept, the best child of each end state (cell, heading) first (:func:`distinct_first_nb`) so that
the beam holds diverse prefixes rather than near-copies.  The best completed plan scored at any
level is the result, kept when it beats the incumbent (the warm start).

Ranking a prefix by the utility of the prefix alone (the kernel scores plans of any length with
the same normalisers, so equal lengths are comparable) was the first version: it kept the
prefixes that grabbed value early and missed plans that cross empty water first (0.39 of a 0.47
optimum even at 10^6 evaluations on the two-Gaussian map of ``bench --optimality``).

With W >= K^(H-1) nothing is pruned and the search is exhaustive: the result is the best plan
of the UAV against the others' plans (exact; tested against brute force).

A child whose last action the decoder had to repair decodes to the same path as its sibling with
the repaired action; it is skipped and not scored (nor counted).

Budget (``planning.budget`` evaluations per decision, one evaluation = one plan or prefix
scored, as for the other optimisers): per UAV 1 (the incumbent) + sum over l = 1..H of
min(W, K^(l-1))·K children, plus the final pass of one evaluation per UAV.  The width is
derived from the budget: at each level, as wide as the evaluations left to this UAV pay for at
the worst case of the levels still to grow (so never over budget), at most ``width`` when given
and at most K^(H-1), the exhaustive width.  Duplicates skipped at one level widen the next; what
one UAV leaves unspent goes to the next.  :meth:`BeamPlanner.width` is the width the worst case
guarantees at every level (0: the budget cannot pay for a beam of 1, and the warm start is
flown).  Same inputs, same plan: beam search has no randomness.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from ..core.paths import decode_many_nb, decode_np, later_ok, later_ok_np
from ..core.utility import (
    Context,
    cell_at,
    cells_np,
    clamped_at,
    utility_batch_np,
    utility_many_nb,
    utility_scratch,
)
from .base import PlannerParams, register
from .fleet import (
    final_pass_nb,
    final_pass_np,
    init_incumbents_nb,
    init_incumbents_np,
    occ_add_nb,
    occ_update_np,
    others_mask_nb,
    others_mask_np,
    others_masks_nb,
    rescore_nb,
    score_one_np,
    score_warm_nb,
    score_warm_np,
)
from .swarm import SearchResult, SwarmPlanner


class BeamParams(PlannerParams):
    """Beam search over action sequences."""

    backend: Literal["numba", "numpy"] = "numba"
    """``numba``: the compiled kernel; ``numpy``: the plain NumPy reference (same results)."""
    width: int | None = Field(default=None, ge=1, le=1_000_000)
    """Beam width W (prefixes kept per step); default: the widest the budget pays for."""


def beam_cost(width: int, horizon: int, k: int) -> int:
    """Evaluations of one UAV's beam search at most (incumbent + every child scored)."""
    cost, kept = 1, 1
    for _ in range(horizon):
        cost += kept * k
        kept = min(width, kept * k)
    return cost


def exhaustive_width(horizon: int, k: int) -> int:
    """The width from which the beam keeps every prefix: K^(H-1)."""
    return int(k ** (horizon - 1))


@njit(cache=True)
def next_width(cap, left, levels, k):
    """The width of the next level: as wide as the evaluations ``left`` pay for over the
    ``levels`` still to grow (K children per kept prefix each), at most ``cap``, at least 1."""
    if levels <= 0:
        return cap
    return max(1, min(cap, left // (levels * k)))


def width_for_budget(budget: int, n_uavs: int, horizon: int, k: int, cap: int | None) -> int:
    """The widest beam (<= cap, <= K^(H-1)) whose worst-case cost fits the budget; 0: none."""
    top = exhaustive_width(horizon, k) if cap is None else min(cap, exhaustive_width(horizon, k))
    per_uav = (budget - n_uavs) // max(1, n_uavs)  # the final pass costs one per UAV
    if beam_cost(1, horizon, k) > per_uav:
        return 0
    lo, hi = 1, max(1, top)
    while lo < hi:  # beam_cost is non-decreasing in the width
        mid = (lo + hi + 1) // 2
        if beam_cost(mid, horizon, k) <= per_uav:
            lo = mid
        else:
            hi = mid - 1
    return lo


# --------------------------------------------------------------------------- compiled kernel
@njit(cache=True)
def distinct_first_nb(order, pos, hid, cell, nx, ny, joff):
    """``order`` (children, best first) rearranged: the best child of each end state first (in
    their order), then the others (in their order).

    The end state of a prefix is the cell of its last position and its heading index: two
    prefixes that end in one state differ only in the cells they have seen, so a beam that
    keeps the better one first keeps diverse prefixes instead of near-copies.
    """
    m = order.shape[0]
    ln = pos.shape[1]
    keys = np.empty(m, dtype=np.int64)
    for r in range(m):
        q = order[r]
        c = clamped_at(pos[q, ln - 1, 0], pos[q, ln - 1, 1], cell, nx, ny)
        keys[r] = c * (2 * joff + 1) + hid[q, ln - 1]
    by_key = np.argsort(keys, kind="mergesort")  # stable: within a key, best first
    first = np.zeros(m, dtype=np.bool_)
    for r in range(m):
        if r == 0 or keys[by_key[r]] != keys[by_key[r - 1]]:
            first[by_key[r]] = True
    out = np.empty(m, dtype=np.int64)
    j = 0
    for r in range(m):
        if first[r]:
            out[j] = order[r]
            j += 1
    for r in range(m):
        if not first[r]:
            out[j] = order[r]
            j += 1
    return out


@njit(cache=True)
def greedy_tail_nb(ctx, i, acts, pos, hid, ln, seen, out):
    """Complete each prefix of length ``ln`` (acts/pos/hid [P, ln]) to H actions in ``out``
    [P, H]: at each later step the allowed move whose cell has the best look value, discounted
    by the earlier looks of the plan (the revenue it adds), the lower index on a tie; straight
    (repaired by the decoder) when no move is allowed.  ``seen`` [ncell] zeros, left zero."""
    n_p = acts.shape[0]
    h_len = out.shape[1]
    kk = ctx.n_actions
    hu = ctx.hu
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    st = ctx.step[i]
    sa = ctx.step_a[i]
    rr = ctx.loop_r[i]
    rc = ctx.loop_rc[i]
    km = ctx.kmax
    x0, x1, y0, y1 = ctx.x0, ctx.x1, ctx.y0, ctx.y1
    cell, nx, ny = ctx.cell, ctx.nx, ctx.ny
    val = ctx.val
    disc = ctx.disc_pow
    carr = ctx.carries[i]
    ncls = val.shape[0]
    straight = (kk - 1) // 2
    for q in range(n_p):
        for h in range(ln):
            out[q, h] = acts[q, h]
            c = cell_at(pos[q, h, 0], pos[q, h, 1], cell, nx, ny)
            if c >= 0:
                seen[c] += 1
        x = pos[q, ln - 1, 0]
        y = pos[q, ln - 1, 1]
        hidx = hid[q, ln - 1]
        for h in range(ln, h_len):
            best = -1
            bv = -np.inf
            for k in range(kk):
                nh = hidx + hu[k]
                cx = x + sa[k] * cos_r[nh]
                cy = y + sa[k] * sin_r[nh]
                if not later_ok(cx, cy, nh, km, cos_r, sin_r, st, rr, rc, x0, x1, y0, y1):
                    continue
                c = cell_at(cx, cy, cell, nx, ny)
                v = 0.0
                if c >= 0:
                    nl = seen[c]
                    for kc in range(ncls):
                        if carr[kc]:
                            v += val[kc, c] * disc[kc, nl]
                if v > bv:
                    bv = v
                    best = k
            if best < 0:  # nothing allowed: the tail ends here, padded straight
                for hh in range(h, h_len):
                    out[q, hh] = straight
                break
            out[q, h] = best
            hidx = hidx + hu[best]
            x = x + sa[best] * cos_r[hidx]
            y = y + sa[best] * sin_r[hidx]
            c = cell_at(x, y, cell, nx, ny)
            if c >= 0:
                seen[c] += 1
        # leave the scratch clean: replay the cells counted above
        for h in range(ln):
            c = cell_at(pos[q, h, 0], pos[q, h, 1], cell, nx, ny)
            if c >= 0:
                seen[c] = 0
        x = pos[q, ln - 1, 0]
        y = pos[q, ln - 1, 1]
        hidx = hid[q, ln - 1]
        for h in range(ln, h_len):
            hidx = hidx + hu[out[q, h]]
            x = x + sa[out[q, h]] * cos_r[hidx]
            y = y + sa[out[q, h]] * sin_r[hidx]
            c = cell_at(x, y, cell, nx, ny)
            if c >= 0:
                seen[c] = 0


@njit(cache=True)
def beam_one_nb(ctx, i, cap, budget, h_len, occ, opos, vis, buf):
    """Beam search of UAV i's plan against ``occ``/``opos`` (i's own plan taken out), with at
    most ``budget`` evaluations and widths at most ``cap`` (see :func:`next_width`).

    Returns (acts [H], pos [H, 2], hid [H], J, evaluations).
    """
    kk = ctx.n_actions
    oon = others_mask_nb(ctx, i)
    seen = np.zeros(ctx.nx * ctx.ny, dtype=np.int64)
    beam = np.zeros((1, h_len), dtype=np.int64)
    n_b = 1
    evals = 0
    best_a = np.zeros(h_len, dtype=np.int64)
    best_p = np.zeros((h_len, 2))
    best_h = np.zeros(h_len, dtype=np.int64)
    best_j = -np.inf
    for ln in range(1, h_len + 1):
        p = n_b * kk
        c_in = np.empty((p, ln), dtype=np.int64)
        for b in range(n_b):
            for k in range(kk):
                q = b * kk + k
                for h in range(ln - 1):
                    c_in[q, h] = beam[b, h]
                c_in[q, ln - 1] = k
        c_acts = np.empty((p, ln), dtype=np.int64)
        c_pos = np.empty((p, ln, 2))
        c_hid = np.empty((p, ln), dtype=np.int64)
        decode_many_nb(ctx, i, c_in, c_acts, c_pos, c_hid)
        m = 0
        for q in range(p):  # a repaired child duplicates its sibling: compact it away
            if c_acts[q, ln - 1] == c_in[q, ln - 1]:
                if m != q:
                    c_acts[m, :] = c_acts[q]
                    c_pos[m, :, :] = c_pos[q]
                    c_hid[m, :] = c_hid[q]
                m += 1
        # each child is scored as a whole plan: completed by the greedy tail
        f_in = np.empty((m, h_len), dtype=np.int64)
        greedy_tail_nb(ctx, i, c_acts[:m], c_pos[:m], c_hid[:m], ln, seen, f_in)
        f_acts = np.empty((m, h_len), dtype=np.int64)
        f_pos = np.empty((m, h_len, 2))
        f_hid = np.empty((m, h_len), dtype=np.int64)
        decode_many_nb(ctx, i, f_in, f_acts, f_pos, f_hid)
        cj = np.empty(m)
        ct = np.empty((m, 4))
        utility_many_nb(ctx, i, f_pos, f_hid, f_acts, occ, opos, oon, vis, buf, cj, ct)
        evals += m
        order = np.argsort(-cj, kind="mergesort")  # stable: ties keep the lower index
        if m > 0 and cj[order[0]] > best_j:
            q = order[0]
            best_j = cj[q]
            best_a[:] = f_acts[q]
            best_p[:, :] = f_pos[q]
            best_h[:] = f_hid[q]
        width = next_width(cap, budget - evals, h_len - ln, kk)
        if m > width:  # pruning: keep the best prefix per end state (cell, heading) first
            order = distinct_first_nb(
                order, c_pos[:m], c_hid[:m], ctx.cell, ctx.nx, ctx.ny, ctx.joff
            )
        n_b = min(width, m)
        beam = np.empty((n_b, h_len), dtype=np.int64)
        for b in range(n_b):
            q = order[b]
            for h in range(ln):
                beam[b, h] = c_acts[q, h]
    return best_a, best_p, best_h, best_j, evals


@njit(cache=True)
def beam_search_nb(ctx, cap, budget, warm):
    """The beam search of one decision with at most ``budget`` evaluations (see the module
    docstring); the evaluations one UAV leaves unspent go to the next ones.

    Returns (plan [N, H], pos [N, H, 2], J [N], terms [N, 4], convergence [1], evaluations).
    """
    n, h_len = warm.shape
    acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
    vis = utility_scratch(ctx, ctx.horizon)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    one_j = np.empty(1)
    one_t = np.empty((1, 4))
    evals = 0
    n_alive = 0
    for i in range(n):
        if ctx.alive[i]:
            n_alive += 1
    left = n_alive
    tot = 0.0
    oon = others_masks_nb(ctx.alive)
    for i in range(n):
        if not ctx.alive[i]:
            continue
        mine = (budget - n_alive - evals) // left - 1  # the final pass, then the incumbent
        left -= 1
        inc_j = rescore_nb(ctx, i, acts, pos, hid, occ, oon[i], vis, buf, one_j, one_t)
        evals += 1
        b_acts, b_pos, b_hid, bj, ev = beam_one_nb(
            ctx, i, cap, mine, h_len, occ, pos, vis, buf
        )
        evals += ev
        if bj >= inc_j:
            acts[i, :] = b_acts
            pos[i, :, :] = b_pos
            hid[i, :] = b_hid
            tot += bj
        else:
            tot += inc_j
        occ_add_nb(ctx, occ, pos, hid, i, np.int64(1), buf)
    conv = np.full(1, tot / max(1, n_alive))
    util, terms = final_pass_nb(ctx, acts, pos, hid, occ, vis, buf)
    evals += n_alive
    return acts, pos, util, terms, conv, evals


# --------------------------------------------------------------------------- NumPy reference
def distinct_first_np(ctx: Context, order: np.ndarray, pos: np.ndarray, hid: np.ndarray):
    """NumPy reference of :func:`distinct_first_nb`."""
    m = np.clip(np.floor(pos[order, -1, 0] / ctx.cell).astype(np.int64), 0, ctx.nx - 1)
    n = np.clip(np.floor(pos[order, -1, 1] / ctx.cell).astype(np.int64), 0, ctx.ny - 1)
    keys = (m * ctx.ny + n) * (2 * ctx.joff + 1) + hid[order, -1]
    _, first_at = np.unique(keys, return_index=True)
    first = np.zeros(order.shape[0], dtype=bool)
    first[first_at] = True
    return np.concatenate([order[first], order[~first]])


def greedy_tail_np(ctx: Context, i: int | np.integer, acts, pos, hid, h_len: int) -> np.ndarray:
    """NumPy reference of :func:`greedy_tail_nb`: the completed plans [P, H]."""
    n_p, ln = acts.shape
    kk = ctx.n_actions
    rows = np.arange(n_p)
    out = np.empty((n_p, h_len), dtype=np.int64)
    out[:, :ln] = acts
    seen = np.zeros((n_p, ctx.nx * ctx.ny), dtype=np.int64)
    for h in range(ln):
        c = cells_np(ctx, pos[:, h, 0], pos[:, h, 1])
        seen[rows[c >= 0], c[c >= 0]] += 1
    x, y, hidx = pos[:, -1, 0].copy(), pos[:, -1, 1].copy(), hid[:, -1].copy()
    done = np.zeros(n_p, dtype=bool)
    straight = (kk - 1) // 2
    for h in range(ln, h_len):
        nh = hidx[:, None] + ctx.hu[None, :]
        cx = x[:, None] + ctx.step_a[i][None, :] * ctx.cos_t[i, nh]
        cy = y[:, None] + ctx.step_a[i][None, :] * ctx.sin_t[i, nh]
        ok = later_ok_np(ctx, i, cx, cy, nh)
        c = cells_np(ctx, cx, cy)
        cs = np.where(c >= 0, c, 0)
        nl = seen[rows[:, None], cs]
        v = np.zeros((n_p, kk))
        for kc in range(ctx.val.shape[0]):
            if ctx.carries[i, kc]:
                v = v + ctx.val[kc, cs] * ctx.disc_pow[kc, nl]
        v = np.where(c >= 0, v, 0.0)
        v = np.where(ok, v, -np.inf)
        best = np.argmax(v, axis=1)
        done = done | ~ok.any(axis=1)
        best = np.where(done, straight, best)
        out[:, h] = best
        hidx = np.where(done, hidx, nh[rows, best])
        x = np.where(done, x, cx[rows, best])
        y = np.where(done, y, cy[rows, best])
        cc = cells_np(ctx, x, y)
        live = ~done & (cc >= 0)
        seen[rows[live], cc[live]] += 1
    return out


def beam_one_np(ctx: Context, i: int | np.integer, cap: int, budget: int, h_len: int, occ, opos):
    """NumPy reference of :func:`beam_one_nb`."""
    kk = ctx.n_actions
    oon = others_mask_np(ctx, i)
    beam = np.zeros((1, 0), dtype=np.int64)
    evals = 0
    best = None
    best_j = -np.inf
    for ln in range(1, h_len + 1):
        c_in = np.concatenate(
            [np.repeat(beam, kk, axis=0), np.tile(np.arange(kk), beam.shape[0])[:, None]], axis=1
        )
        c_acts, c_pos, c_hid = decode_np(ctx, i, c_in)
        keep = c_acts[:, -1] == c_in[:, -1]
        c_acts, c_pos, c_hid = c_acts[keep], c_pos[keep], c_hid[keep]
        f_acts, f_pos, f_hid = decode_np(
            ctx, i, greedy_tail_np(ctx, i, c_acts, c_pos, c_hid, h_len)
        )
        cj, _ = utility_batch_np(ctx, i, f_pos, f_hid, f_acts, occ, opos, oon)
        evals += cj.shape[0]
        order = np.argsort(-cj, kind="stable")
        if order.size and cj[order[0]] > best_j:
            q = order[0]
            best_j = float(cj[q])
            best = (f_acts[q].copy(), f_pos[q].copy(), f_hid[q].copy())
        width = next_width(cap, budget - evals, h_len - ln, kk)
        if order.shape[0] > width:
            order = distinct_first_np(ctx, order, c_pos, c_hid)
        beam = c_acts[order[:width]]
    assert best is not None
    return best[0], best[1], best[2], best_j, evals


def beam_search_np(ctx: Context, cap: int, budget: int, warm: np.ndarray):
    """NumPy reference of :func:`beam_search_nb` (same inputs, same results)."""
    n, h_len = warm.shape
    acts, pos, hid, occ = init_incumbents_np(ctx, warm)
    evals = 0
    alive = np.flatnonzero(ctx.alive)
    left = alive.size
    tot = 0.0
    for i in alive:
        mine = (budget - alive.size - evals) // left - 1
        left -= 1
        inc_j, _ = score_one_np(ctx, i, acts, pos, hid, occ)
        evals += 1
        b_acts, b_pos, b_hid, bj, ev = beam_one_np(ctx, i, cap, mine, h_len, occ, pos)
        evals += ev
        if bj >= inc_j:
            acts[i], pos[i], hid[i] = b_acts, b_pos, b_hid
            tot += bj
        else:
            tot += inc_j
        occ_update_np(ctx, occ, pos, hid, i, 1)
    conv = np.full(1, tot / max(1, alive.size))
    util, terms = final_pass_np(ctx, acts, pos, hid, occ)
    evals += alive.size
    return acts, pos, util, terms, conv, evals


@register
class BeamPlanner(SwarmPlanner):
    """Deterministic beam search over action sequences: the strong reference (exact when the
    width reaches K^(H-1)).  Width from the budget unless given; see the module docstring."""

    name = "beam"
    plan_unread = {"seed": "beam is deterministic: it draws no random numbers, so the seed "
                           "changes nothing"}
    description = "beam search over action sequences (exhaustive at width K^(H-1)); a reference"
    Params = BeamParams

    def width(self) -> int:
        """The beam width this planner uses at its budget (0: the budget pays for none)."""
        m = self.model
        return width_for_budget(
            self.planning.budget,
            m.n_uavs,
            self.planning.horizon,
            m.n_actions,
            self.params.width,  # type: ignore[attr-defined]
        )

    def cap(self) -> int:
        """The widest beam this planner may use: ``width``, else K^(H-1)."""
        top = exhaustive_width(self.planning.horizon, self.model.n_actions)
        w = self.params.width  # type: ignore[attr-defined]
        return min(w, top) if w else top

    def schedule(self) -> tuple[int, int]:
        w = self.width()
        return w, 1 if w else 0

    def _search(self, ctx, obs, warm, pop, iters) -> SearchResult:
        nb = self.params.backend == "numba"  # type: ignore[attr-defined]
        if pop == 0:
            final = self.planning.budget >= self.model.n_uavs
            acts, pos, util, terms = (score_warm_nb if nb else score_warm_np)(ctx, warm, final)
            return SearchResult(
                acts, pos, util, terms, np.zeros(0), int(ctx.alive.sum()) if final else 0
            )
        fn = beam_search_nb if nb else beam_search_np
        acts, pos, util, terms, conv, ev = fn(ctx, self.cap(), int(self.planning.budget), warm)
        return SearchResult(acts, pos, util, terms, conv, int(ev))
