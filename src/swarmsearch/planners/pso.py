"""``pso``: motion-encoded particle swarm optimisation (Phung & Ha 2020, Appl. Soft Comput. 97).

A particle is a sequence of H motion vectors m_h = (m_x, m_y) in the map's frame, each
component in [-1, 1] (Phung & Ha's encoding: the authors decode a motion vector by the octant
of its angle).  Here step h asks for the heading atan2(m_y, m_x): the requested action is the
turn nearest to the heading change that takes the UAV's heading (after the requested turns of
the steps before) to it, clipped to the largest turn; the plan is then flown out with the
repair of :mod:`swarmsearch.core.paths`.  With a grid's stay action (``allow_stay``), a motion
vector shorter than 0.5 asks to stay on the cell.  One sub-swarm per UAV; the standard velocity
update per component::

    v <- w·v + c1·r1·(pbest - x) + c2·r2·(gbest - x),   |v| <= vmax,   x <- clip(x + v, -1, 1)

with the inertia damped w <- w·w_damp after each iteration (reset every decision).  The defaults
are those of the authors' public implementation (w = 1, w_damp = 0.98, c1 = c2 = 2.5,
vmax = 2 x the range).  Particles move synchronously (all velocities from the bests at the
start of the iteration), so the compiled kernel and the NumPy reference are the same algorithm.
A random initial particle asks for a uniformly random heading at every step (the authors'
random octants).

Why the map frame and not heading changes (the encoding before issue 8): a heading change
rotates every later step of the path, so one component's move scrambles the rest of the plan;
and a component clipped at its bound asks for the largest turn, which with wide turn sets
(``max_turn_deg=180``) is a U-turn: the swarm returned U-turn-heavy plans of detection ~0.  In
the map frame a component changes one step's direction, and a clipped component asks for a
diagonal heading.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from pydantic import Field

from ..core.paths import decode_many_nb, decode_np
from ..core.utility import Context, utility_batch_np, utility_many_nb, utility_scratch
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


class PSOParams(SwarmParams):
    particles: int | None = Field(default=None, ge=1, le=1000)
    """Particles per UAV sub-swarm; default: :func:`auto_size` of the budget (10 before
    issue 8, too few to search 19 moves with 10^4 evaluations)."""
    w: float = Field(default=1.0, ge=0.0)
    """Inertia weight at the first iteration of a decision."""
    w_damp: float = Field(default=0.98, gt=0.0, le=1.0)
    """Inertia damping per iteration."""
    c1: float = Field(default=2.5, ge=0.0)
    """Personal learning coefficient."""
    c2: float = Field(default=2.5, ge=0.0)
    """Global learning coefficient."""
    vmax: float = Field(default=4.0, gt=0.0)
    """Velocity bound per component (2 x the range [-1, 1])."""
    init_turn_sd_deg: float = Field(default=30.0, ge=0.0, le=360.0)
    """Initial particles: random walks whose heading turns by N(0, this) degrees per step; 0:
    a uniform heading at every step (the authors' random octants)."""


class PsoConfig(NamedTuple):
    particles: int
    iters: int
    w: float
    w_damp: float
    c1: float
    c2: float
    vmax: float


@njit(cache=True)
def pso_search_nb(ctx, cfg, warm_u, init_u, r1, r2, warm):
    """The motion-encoded PSO of one decision (see the module docstring).

    Args:
        warm_u: [N, 2H] the warm start as motion vectors.  init_u: [N, S, 2H] the other initial
            particles.  r1, r2: [T, N, S, 2H] uniforms.  warm: [N, H] actions.
    """
    n, h_len = warm.shape
    s_n = cfg.particles
    dim = 2 * h_len
    acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
    vis = utility_scratch(ctx, ctx.horizon)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    one_j = np.empty(1)
    one_t = np.empty((1, 4))
    x = np.zeros((n, s_n, dim))
    v = np.zeros((n, s_n, dim))
    pb = np.zeros((n, s_n, dim))
    pbj = np.full((n, s_n), -np.inf)
    g = np.zeros((n, dim))
    gj = np.full(n, -np.inf)
    c_in = np.empty((s_n, h_len), dtype=np.int64)
    c_acts = np.empty((s_n, h_len), dtype=np.int64)
    c_pos = np.empty((s_n, h_len, 2))
    c_hid = np.empty((s_n, h_len), dtype=np.int64)
    cj = np.empty(s_n)
    ct = np.empty((s_n, 4))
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
        for s in range(s_n):
            for d in range(dim):
                x[i, s, d] = warm_u[i, d] if s == 0 else init_u[i, s, d]
        motion_actions_nb(ctx, i, x[i], c_in)
        occ_add_nb(ctx, occ, pos, hid, i, np.int64(-1), buf)
        decode_many_nb(ctx, i, c_in, c_acts, c_pos, c_hid)
        utility_many_nb(
            ctx, i, c_pos, c_hid, c_acts, occ, pos, oon[i], vis, buf, cj, ct
        )
        evals += s_n
        best = 0
        for s in range(s_n):
            pb[i, s, :] = x[i, s]
            pbj[i, s] = cj[s]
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
    w = cfg.w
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
            for s in range(s_n):
                for d in range(dim):
                    vv = (
                        w * v[i, s, d]
                        + cfg.c1 * r1[t, i, s, d] * (pb[i, s, d] - x[i, s, d])
                        + cfg.c2 * r2[t, i, s, d] * (g[i, d] - x[i, s, d])
                    )
                    vv = min(max(vv, -cfg.vmax), cfg.vmax)
                    v[i, s, d] = vv
                    x[i, s, d] = min(max(x[i, s, d] + vv, -1.0), 1.0)
            motion_actions_nb(ctx, i, x[i], c_in)
            decode_many_nb(ctx, i, c_in, c_acts, c_pos, c_hid)
            utility_many_nb(
                ctx, i, c_pos, c_hid, c_acts, occ, pos, oon[i], vis, buf, cj, ct
            )
            evals += s_n
            best = -1
            for s in range(s_n):
                if cj[s] > pbj[i, s]:
                    pbj[i, s] = cj[s]
                    pb[i, s, :] = x[i, s]
                if cj[s] > gj[i] and (best < 0 or cj[s] > cj[best]):
                    best = s
            if best >= 0:
                g[i, :] = x[i, best]
                gj[i] = cj[best]
                acts[i, :] = c_acts[best]
                pos[i, :, :] = c_pos[best]
                hid[i, :] = c_hid[best]
                tick += 1
                changed[i] = tick
                scored[i] = tick
            occ_add_nb(ctx, occ, pos, hid, i, np.int64(1), buf)
        w = w * cfg.w_damp
        tot = 0.0
        for i in range(n):
            if ctx.alive[i]:
                tot += gj[i]
        conv[t] = tot / max(1, n_alive)
    util, terms = final_pass_nb(ctx, acts, pos, hid, occ, vis, buf)
    evals += n_alive
    return acts, pos, util, terms, conv, evals


def pso_search_np(ctx: Context, cfg: PsoConfig, warm_u, init_u, r1, r2, warm):
    """NumPy reference of :func:`pso_search_nb` (same inputs, same results)."""
    n, h_len = warm.shape
    s_n = cfg.particles
    dim = 2 * h_len
    acts, pos, hid, occ = init_incumbents_np(ctx, warm)
    x = np.zeros((n, s_n, dim))
    v = np.zeros((n, s_n, dim))
    pb = np.zeros((n, s_n, dim))
    pbj = np.full((n, s_n), -np.inf)
    g = np.zeros((n, dim))
    gj = np.full(n, -np.inf)
    conv = np.zeros(cfg.iters)
    evals = 0
    alive = np.flatnonzero(ctx.alive)

    def score(i):
        ca, cp, ch = decode_np(ctx, i, motion_actions_np(ctx, i, x[i]))
        cj, _ = utility_batch_np(ctx, i, cp, ch, ca, occ, pos, others_mask_np(ctx, i))
        return ca, cp, ch, cj

    for i in alive:
        x[i] = init_u[i]
        x[i, 0] = warm_u[i]
        occ_update_np(ctx, occ, pos, hid, i, -1)
        ca, cp, ch, cj = score(i)
        evals += s_n
        pb[i], pbj[i] = x[i], cj
        b = int(np.argmax(cj))
        g[i], gj[i] = x[i, b], cj[b]
        acts[i], pos[i], hid[i] = ca[b], cp[b], ch[b]
        occ_update_np(ctx, occ, pos, hid, i, 1)
    w = cfg.w
    for t in range(cfg.iters):
        for i in alive:
            gj[i], _ = score_one_np(ctx, i, acts, pos, hid, occ)
            evals += 1
            vv = (
                w * v[i]
                + cfg.c1 * r1[t, i] * (pb[i] - x[i])
                + cfg.c2 * r2[t, i] * (g[i][None, :] - x[i])
            )
            v[i] = np.minimum(np.maximum(vv, -cfg.vmax), cfg.vmax)
            x[i] = np.minimum(np.maximum(x[i] + v[i], -1.0), 1.0)
            ca, cp, ch, cj = score(i)
            evals += s_n
            imp = cj > pbj[i]
            pbj[i] = np.where(imp, cj, pbj[i])
            pb[i] = np.where(imp[:, None], x[i], pb[i])
            better = np.flatnonzero(cj > gj[i])
            if better.size:
                b = int(better[np.argmax(cj[better])])
                g[i], gj[i] = x[i, b], cj[b]
                acts[i], pos[i], hid[i] = ca[b], cp[b], ch[b]
            occ_update_np(ctx, occ, pos, hid, i, 1)
        w = w * cfg.w_damp
        tot = 0.0
        for i in alive:
            tot += gj[i]
        conv[t] = tot / max(1, alive.size)
    util, terms = final_pass_np(ctx, acts, pos, hid, occ)
    evals += alive.size
    return acts, pos, util, terms, conv, evals


@register
class PSOPlanner(SwarmPlanner):
    """Motion-encoded PSO (Phung & Ha 2020): the paper's PSO rival."""

    name = "pso"
    description = "motion-encoded particle swarm (per-step motion vectors to feasible moves)"
    Params = PSOParams

    def population(self) -> int:
        p = self.params.particles  # type: ignore[attr-defined]
        return int(p) if p else auto_size(self.planning.budget, self.model.n_uavs)

    def costs(self, pop: int) -> tuple[int, int]:
        return pop, pop + 1  # the initial swarm; each iteration the swarm and the gbest re-scoring

    def _search(self, ctx, obs, warm, pop, iters) -> SearchResult:
        p: PSOParams = self.params  # type: ignore[assignment]
        nb = p.backend == "numba"
        if pop == 0:
            final = self.planning.budget >= self.model.n_uavs
            acts, pos, util, terms = (score_warm_nb if nb else score_warm_np)(ctx, warm, final)
            return SearchResult(
                acts, pos, util, terms, np.zeros(0), int(ctx.alive.sum()) if final else 0
            )
        n, h = warm.shape
        cfg = PsoConfig(
            int(pop),
            int(iters),
            float(p.w),
            float(p.w_damp),
            float(p.c1),
            float(p.c2),
            float(p.vmax),
        )
        init_u = random_motion(
            self.rng.random((n, pop, h)),
            self.rng.standard_normal((n, pop, h)),
            math.radians(p.init_turn_sd_deg),
        )
        r1 = self.rng.random((iters, n, pop, 2 * h))
        r2 = self.rng.random((iters, n, pop, 2 * h))
        init_u = with_stays(ctx, init_u, self.rng)
        warm_u = warm_motion(ctx, warm)
        fn = pso_search_nb if nb else pso_search_np
        acts, pos, util, terms, conv, ev = fn(ctx, cfg, warm_u, init_u, r1, r2, warm)
        return SearchResult(acts, pos, util, terms, conv, int(ev))
