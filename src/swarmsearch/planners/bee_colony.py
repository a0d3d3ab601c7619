"""``abc``: artificial bee colony with the distribution-based update rule (Babaoglu 2015,
Appl. Soft Comput. 34:851-861).

A food source is a plan encoded as H motion vectors in the map's frame (2H values in [-1, 1],
as for ``pso``; the encoding of heading changes before issue 8 asked for U-turns at the bounds
with wide turn sets), decoded into feasible discrete moves.  One colony of SN sources per UAV.
Each cycle:

* employed bees: for source s, a random partner k != s and a random step j; each component of
  step j's motion vector takes x ~ N(mu, sd) with mu = (x_sj + x_kj)/2 and sd = |x_sj - x_kj|,
  floored at the threshold ``tsd`` so that a converged pair still moves (Babaoglu's TSD); greedy
  replacement.  (A dimension of the problem is a step; drawing one component at a time, or a
  heading change as before issue 8, moved a plan too little or, with wide turn sets, to U-turns);
* onlooker bees: SN onlookers pick sources in proportion to their (shifted) utility and draw the
  candidate from N((x_sj + g_j)/2, max(|x_sj - g_j|, tsd)), g the colony's global best
  (the global-best guidance of the onlooker phase); greedy replacement;
* scout: the source with the most failed trials is abandoned for a random one once its trials
  exceed ``limit``.

Candidates of a phase are drawn from the population at the phase's start; replacements are then
applied in order, so the compiled kernel and the NumPy reference are the same algorithm.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from pydantic import Field

from ..core.paths import decode_many_nb, decode_np
from ..core.utility import (
    Context,
    utility_batch_np,
    utility_floor,
    utility_many_nb,
    utility_scratch,
)
from .base import register
from .fleet import (
    final_pass_nb,
    final_pass_np,
    init_incumbents_nb,
    init_incumbents_np,
    is_stale,
    occ_add_nb,
    occ_update_np,
    others_mask_np,
    others_masks_nb,
    rescore_nb,
    score_one_np,
    score_warm_nb,
    score_warm_np,
)
from .motion import (
    auto_size,
    motion_actions_nb,
    motion_actions_np,
    random_motion,
    warm_motion,
    with_stays,
)
from .swarm import SearchResult, SwarmParams, SwarmPlanner


class ABCParams(SwarmParams):
    food_sources: int | None = Field(default=None, ge=2, le=1000)
    """Food sources (= employed bees = onlooker bees) per UAV colony (SN); default: half of
    :func:`~swarmsearch.planners.motion.auto_size` of the budget, at least 8 (each cycle scores
    2·SN candidates); 8 before issue 8."""
    limit: int = Field(default=5, ge=1)
    """Failed trials after which a source is abandoned to a scout."""
    tsd: float = Field(default=0.1, gt=0.0)
    """Threshold on the standard deviation of the distribution (motion-vector units)."""
    init_turn_sd_deg: float = Field(default=30.0, ge=0.0, le=360.0)
    """Initial and scout sources: random walks whose heading turns by N(0, this) degrees per
    step (see :func:`~swarmsearch.planners.motion.random_motion`); 0: uniform headings."""


class AbcConfig(NamedTuple):
    sources: int
    iters: int
    limit: int
    tsd: float
    j_floor: float


@njit(cache=True)
def _adopt(x, fit, trials, i, s, cand, cj):
    """Greedy replacement of source s by a candidate; True when it was better."""
    if cj > fit[i, s]:
        x[i, s, :] = cand
        fit[i, s] = cj
        trials[i, s] = 0
        return True
    trials[i, s] += 1
    return False


@njit(cache=True)
def abc_search_nb(ctx, cfg, warm_u, init_u, emp_u, emp_z, onl_u, onl_z, scout_u, warm):
    """The bee colony search of one decision (see the module docstring).

    Args:
        warm_u: [N, H].  init_u: [N, SN, H].  emp_u: [T, N, SN, 2] (partner, dimension);
        emp_z: [T, N, SN, 2] standard normals; onl_u: [T, N, SN, 2] (source, step); onl_z;
        scout_u: [T, N, H].  warm: [N, H] actions.
    """
    n, h_len = warm.shape
    dim = 2 * h_len
    sn = cfg.sources
    acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
    vis = utility_scratch(ctx, ctx.horizon)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    one_j = np.empty(1)
    one_t = np.empty((1, 4))
    x = np.zeros((n, sn, dim))
    fit = np.full((n, sn), -np.inf)
    trials = np.zeros((n, sn), dtype=np.int64)
    g = np.zeros((n, dim))
    gj = np.full(n, -np.inf)
    cand = np.empty((sn, dim))
    c_in = np.empty((sn, h_len), dtype=np.int64)
    c_acts = np.empty((sn, h_len), dtype=np.int64)
    c_pos = np.empty((sn, h_len, 2))
    c_hid = np.empty((sn, h_len), dtype=np.int64)
    cj = np.empty(sn)
    ct = np.empty((sn, 4))
    sel = np.empty(sn, dtype=np.int64)
    other2 = np.empty(2)
    conv = np.zeros(cfg.iters)
    evals = 0
    oon = others_masks_nb(ctx.alive)
    tick = 0
    changed = np.zeros(n, dtype=np.int64)
    scored = np.full(n, -1, dtype=np.int64)
    n_alive = 0
    for i in range(n):
        if not ctx.alive[i]:
            continue
        n_alive += 1
        for s in range(sn):
            for d in range(dim):
                x[i, s, d] = warm_u[i, d] if s == 0 else init_u[i, s, d]
        motion_actions_nb(ctx, i, x[i], c_in)
        occ_add_nb(ctx, occ, pos, hid, i, np.int64(-1), buf)
        decode_many_nb(ctx, i, c_in, c_acts, c_pos, c_hid)
        utility_many_nb(
            ctx, i, c_pos, c_hid, c_acts, occ, pos, oon[i], vis, buf, cj, ct
        )
        evals += sn
        best = 0
        for s in range(sn):
            fit[i, s] = cj[s]
            if cj[s] > cj[best]:
                best = s
        g[i, :] = x[i, best]
        gj[i] = cj[best]
        acts[i, :] = c_acts[best]
        pos[i, :, :] = c_pos[best]
        hid[i, :] = c_hid[best]
        tick += 1
        changed[i] = tick
        scored[i] = tick
        occ_add_nb(ctx, occ, pos, hid, i, np.int64(1), buf)
    for t in range(cfg.iters):
        for i in range(n):
            if not ctx.alive[i]:
                continue
            if is_stale(changed, scored, i):
                gj[i] = rescore_nb(ctx, i, acts, pos, hid, occ, oon[i], vis, buf, one_j, one_t)
                scored[i] = tick
            else:  # the others' plans are those it was scored against: the same number
                occ_add_nb(ctx, occ, pos, hid, i, np.int64(-1), buf)
            evals += 1
            oon_i = oon[i]
            for phase in range(2):
                for s in range(sn):
                    if phase == 0:  # employed bee of source s with a random partner
                        src = s
                        k = min(int(emp_u[t, i, s, 0] * (sn - 1)), sn - 2)
                        if k >= s:
                            k += 1
                        j = min(int(emp_u[t, i, s, 1] * h_len), h_len - 1)
                        for c in range(2):
                            other2[c] = x[i, k, 2 * j + c]
                    else:  # onlooker: a source by roulette on the shifted utility, and gbest
                        tot = 0.0
                        for q in range(sn):
                            tot += fit[i, q] - cfg.j_floor
                        target = onl_u[t, i, s, 0] * tot
                        acc = 0.0
                        src = sn - 1
                        for q in range(sn):
                            acc += fit[i, q] - cfg.j_floor
                            if acc >= target:
                                src = q
                                break
                        j = min(int(onl_u[t, i, s, 1] * h_len), h_len - 1)
                        for c in range(2):
                            other2[c] = g[i, 2 * j + c]
                    sel[s] = src
                    for d in range(dim):
                        cand[s, d] = x[i, src, d]
                    for c in range(2):  # both components of step j's motion vector
                        mine = x[i, src, 2 * j + c]
                        mu = (mine + other2[c]) / 2.0
                        sd = max(abs(mine - other2[c]), cfg.tsd)
                        z = emp_z[t, i, s, c] if phase == 0 else onl_z[t, i, s, c]
                        cand[s, 2 * j + c] = min(max(mu + sd * z, -1.0), 1.0)
                motion_actions_nb(ctx, i, cand, c_in)
                decode_many_nb(ctx, i, c_in, c_acts, c_pos, c_hid)
                utility_many_nb(ctx, i, c_pos, c_hid, c_acts, occ, pos, oon_i, vis, buf, cj, ct)
                evals += sn
                best = -1
                for s in range(sn):
                    _adopt(x, fit, trials, i, sel[s], cand[s], cj[s])
                    if cj[s] > gj[i] and (best < 0 or cj[s] > cj[best]):
                        best = s
                if best >= 0:
                    g[i, :] = cand[best]
                    gj[i] = cj[best]
                    acts[i, :] = c_acts[best]
                    pos[i, :, :] = c_pos[best]
                    hid[i, :] = c_hid[best]
                    tick += 1
                    changed[i] = tick
                    scored[i] = tick
            worst = 0
            for s in range(1, sn):
                if trials[i, s] > trials[i, worst]:
                    worst = s
            if trials[i, worst] > cfg.limit:  # scout: abandon the source for a random one
                for d in range(dim):
                    x[i, worst, d] = scout_u[t, i, d]
                motion_actions_nb(ctx, i, x[i, worst : worst + 1], c_in[:1])
                decode_many_nb(ctx, i, c_in[:1], c_acts[:1], c_pos[:1], c_hid[:1])
                utility_many_nb(
                    ctx,
                    i,
                    c_pos[:1],
                    c_hid[:1],
                    c_acts[:1],
                    occ,
                    pos,
                    oon_i,
                    vis,
                    buf,
                    cj[:1],
                    ct[:1],
                )
                evals += 1
                fit[i, worst] = cj[0]
                trials[i, worst] = 0
                if cj[0] > gj[i]:
                    g[i, :] = x[i, worst]
                    gj[i] = cj[0]
                    acts[i, :] = c_acts[0]
                    pos[i, :, :] = c_pos[0]
                    hid[i, :] = c_hid[0]
                    tick += 1
                    changed[i] = tick
                    scored[i] = tick
            occ_add_nb(ctx, occ, pos, hid, i, np.int64(1), buf)
        tot = 0.0
        for i in range(n):
            if ctx.alive[i]:
                tot += gj[i]
        conv[t] = tot / max(1, n_alive)
    util, terms = final_pass_nb(ctx, acts, pos, hid, occ, vis, buf)
    evals += n_alive
    return acts, pos, util, terms, conv, evals


def abc_search_np(
    ctx: Context, cfg: AbcConfig, warm_u, init_u, emp_u, emp_z, onl_u, onl_z, scout_u, warm
):
    """NumPy reference of :func:`abc_search_nb` (same inputs, same results)."""
    n, h_len = warm.shape
    dim = 2 * h_len
    sn = cfg.sources
    acts, pos, hid, occ = init_incumbents_np(ctx, warm)
    x = np.zeros((n, sn, dim))
    fit = np.full((n, sn), -np.inf)
    trials = np.zeros((n, sn), dtype=np.int64)
    g = np.zeros((n, dim))
    gj = np.full(n, -np.inf)
    conv = np.zeros(cfg.iters)
    evals = 0
    alive = np.flatnonzero(ctx.alive)
    rows = np.arange(sn)

    def score(i, cand):
        ca, cp, ch = decode_np(ctx, i, motion_actions_np(ctx, i, cand))
        cj, _ = utility_batch_np(ctx, i, cp, ch, ca, occ, pos, others_mask_np(ctx, i))
        return ca, cp, ch, cj

    def take_best(i, cand, ca, cp, ch, cj):
        better = np.flatnonzero(cj > gj[i])
        if better.size:
            b = int(better[np.argmax(cj[better])])
            g[i], gj[i] = cand[b], cj[b]
            acts[i], pos[i], hid[i] = ca[b], cp[b], ch[b]

    for i in alive:
        x[i] = init_u[i]
        x[i, 0] = warm_u[i]
        occ_update_np(ctx, occ, pos, hid, i, -1)
        ca, cp, ch, cj = score(i, x[i])
        evals += sn
        fit[i] = cj
        b = int(np.argmax(cj))
        g[i], gj[i] = x[i, b], cj[b]
        acts[i], pos[i], hid[i] = ca[b], cp[b], ch[b]
        occ_update_np(ctx, occ, pos, hid, i, 1)
    for t in range(cfg.iters):
        for i in alive:
            gj[i], _ = score_one_np(ctx, i, acts, pos, hid, occ)
            evals += 1
            for phase in range(2):
                if phase == 0:
                    src = rows.copy()
                    k = np.minimum((emp_u[t, i, :, 0] * (sn - 1)).astype(np.int64), sn - 2)
                    k = np.where(k >= rows, k + 1, k)
                    j = np.minimum((emp_u[t, i, :, 1] * h_len).astype(np.int64), h_len - 1)
                    other = np.stack([x[i, k, 2 * j], x[i, k, 2 * j + 1]], axis=1)
                    z = emp_z[t, i]
                else:
                    w = fit[i] - cfg.j_floor
                    cum = np.cumsum(w)
                    target = onl_u[t, i, :, 0] * cum[-1]
                    hit = cum[None, :] >= target[:, None]
                    src = np.where(hit.any(axis=1), np.argmax(hit, axis=1), sn - 1)
                    j = np.minimum((onl_u[t, i, :, 1] * h_len).astype(np.int64), h_len - 1)
                    other = np.stack([g[i, 2 * j], g[i, 2 * j + 1]], axis=1)
                    z = onl_z[t, i]
                cand = x[i, src].copy()
                for c in range(2):
                    mine = x[i, src, 2 * j + c]
                    mu = (mine + other[:, c]) / 2.0
                    sd = np.maximum(np.abs(mine - other[:, c]), cfg.tsd)
                    cand[rows, 2 * j + c] = np.minimum(np.maximum(mu + sd * z[:, c], -1.0), 1.0)
                ca, cp, ch, cj = score(i, cand)
                evals += sn
                for s in range(sn):
                    if cj[s] > fit[i, src[s]]:
                        x[i, src[s]] = cand[s]
                        fit[i, src[s]] = cj[s]
                        trials[i, src[s]] = 0
                    else:
                        trials[i, src[s]] += 1
                take_best(i, cand, ca, cp, ch, cj)
            worst = int(np.argmax(trials[i]))
            if trials[i, worst] > cfg.limit:
                x[i, worst] = scout_u[t, i]
                ca, cp, ch, cj = score(i, x[i, worst : worst + 1])
                evals += 1
                fit[i, worst] = cj[0]
                trials[i, worst] = 0
                take_best(i, x[i, worst : worst + 1], ca, cp, ch, cj)
            occ_update_np(ctx, occ, pos, hid, i, 1)
        tot = 0.0
        for i in alive:
            tot += gj[i]
        conv[t] = tot / max(1, alive.size)
    util, terms = final_pass_np(ctx, acts, pos, hid, occ)
    evals += alive.size
    return acts, pos, util, terms, conv, evals


@register
class ABCPlanner(SwarmPlanner):
    """Artificial bee colony with the distribution-based update rule: the paper's ABC rival."""

    name = "abc"
    description = "artificial bee colony, distribution-based update (Babaoglu 2015)"
    Params = ABCParams

    def population(self) -> int:
        p = self.params.food_sources  # type: ignore[attr-defined]
        if p:
            return int(p)
        return max(8, auto_size(self.planning.budget, self.model.n_uavs) // 2)

    def costs(self, pop: int) -> tuple[int, int]:
        # the initial sources; per cycle the gbest re-scoring, employed, onlookers, one scout
        return pop, 2 * pop + 2

    def schedule(self) -> tuple[int, int]:
        pop, iters = super().schedule()
        return (pop, iters) if pop >= 2 else (0, 0)  # a partner needs two sources

    def _search(self, ctx, obs, warm, pop, iters) -> SearchResult:
        p: ABCParams = self.params  # type: ignore[assignment]
        nb = p.backend == "numba"
        if pop == 0:
            final = self.planning.budget >= self.model.n_uavs
            acts, pos, util, terms = (score_warm_nb if nb else score_warm_np)(ctx, warm, final)
            return SearchResult(
                acts, pos, util, terms, np.zeros(0), int(ctx.alive.sum()) if final else 0
            )
        n, h = warm.shape
        cfg = AbcConfig(int(pop), int(iters), int(p.limit), float(p.tsd), float(utility_floor(ctx)))
        r = self.rng
        sd = math.radians(p.init_turn_sd_deg)
        init_u = random_motion(r.random((n, pop, h)), r.standard_normal((n, pop, h)), sd)
        emp_u = r.random((iters, n, pop, 2))
        emp_z = r.standard_normal((iters, n, pop, 2))
        onl_u = r.random((iters, n, pop, 2))
        onl_z = r.standard_normal((iters, n, pop, 2))
        scout_u = random_motion(r.random((iters, n, h)), r.standard_normal((iters, n, h)), sd)
        init_u, scout_u = with_stays(ctx, init_u, r), with_stays(ctx, scout_u, r)
        fn = abc_search_nb if nb else abc_search_np
        acts, pos, util, terms, conv, ev = fn(
            ctx, cfg, warm_motion(ctx, warm), init_u, emp_u, emp_z, onl_u, onl_z, scout_u, warm
        )
        return SearchResult(acts, pos, util, terms, conv, int(ev))
