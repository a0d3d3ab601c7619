"""The motion encoding the swarm planners share: a plan as H motion vectors in the map's frame.

PSO (Phung & Ha 2020) and ABC move candidates as real vectors; step h of a candidate is the
motion vector m_h = (m_x, m_y), each component in [-1, 1], and asks for the heading
atan2(m_y, m_x): the requested action is the turn nearest to the heading change that takes the
UAV's heading (after the requested turns of the steps before) to it, clipped to the largest
turn (:func:`motion_actions_nb`); the plan is then flown out with the repair of
:mod:`swarmsearch.core.paths`.  With a grid's stay action a vector shorter than 0.5 asks to stay.
:func:`warm_motion` writes a plan as such vectors, :func:`random_motion` and :func:`with_stays`
draw random ones, and :func:`auto_size` is the population every swarm planner (the ants too)
derives from the budget.  See :mod:`swarmsearch.planners.pso` for why the map frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.paths import to_action_nb, to_action_np
from ..core.utility import Context, njit_norc


def auto_size(budget: int, n_uavs: int, lo: int = 10, hi: int = 1000) -> int:
    """A population that grows with the budget: sqrt(evaluations per UAV), within [lo, hi].

    As many candidates per iteration as iterations: 12 at paper-s2's 600 evaluations for 4
    UAVs, 100 at 10^4 for one (Phung & Ha run 1000 particles x 100 iterations).
    """
    return int(min(max(round(math.sqrt(max(1, budget) / max(1, n_uavs))), lo), hi))


STAY_R2 = 0.25
"""With a grid's stay action: a motion vector shorter than 0.5 (squared length below this) asks
to stay; :func:`warm_motion` writes a stay as (0, 0)."""


def warm_motion(ctx: Context, acts: np.ndarray) -> np.ndarray:
    """[N, 2H] plans as motion vectors: the unit vector of the heading after each step ((0, 0)
    for a grid's stay)."""
    acts = np.ascontiguousarray(acts, dtype=np.int64)
    return warm_motion_nb(acts, ctx.joff, ctx.hu, ctx.cos_t, ctx.sin_t, ctx.stay_action)


@njit(cache=True)
def warm_motion_nb(acts, joff, hu, cos_t, sin_t, stay):
    """:func:`warm_motion` compiled (table lookups only: the same numbers)."""
    n, h = acts.shape
    out = np.empty((n, 2 * h))
    for i in range(n):
        hid = joff
        for t in range(h):
            a = acts[i, t]
            hid += hu[a]
            if stay >= 0 and a == stay:
                out[i, 2 * t] = 0.0
                out[i, 2 * t + 1] = 0.0
            else:
                out[i, 2 * t] = cos_t[i, hid]
                out[i, 2 * t + 1] = sin_t[i, hid]
    return out


def random_motion(u: np.ndarray, z: np.ndarray | None = None, turn_sd: float = 0.0) -> np.ndarray:
    """[..., 2H] motion vectors of random headings.

    With ``turn_sd`` = 0, the heading of every step is uniform (from the uniforms u [..., H];
    the authors' random octants).  Otherwise a correlated random walk: the first heading is
    uniform and each later one turns by z·turn_sd (radians) from the one before (z [..., H]
    standard normals), so a random plan goes somewhere instead of milling about its start.

    Compiled (:func:`random_motion_nb`); :func:`random_motion_np` is the NumPy reference, the
    same numbers.
    """
    u = np.asarray(u, dtype=float)
    h = u.shape[-1]
    walk = turn_sd > 0.0 and z is not None and h > 1
    u2 = np.ascontiguousarray(u.reshape(-1, h))
    z2 = np.ascontiguousarray(np.asarray(z, dtype=float).reshape(-1, h)) if walk else u2
    return random_motion_nb(u2, z2, float(turn_sd), walk).reshape(u.shape[:-1] + (2 * h,))


@njit(cache=True)
def random_motion_nb(u, z, turn_sd, walk):
    """:func:`random_motion` of the rows of u [R, H] (and z [R, H] when ``walk``): the NumPy
    reference's operations in its order (2π·u, the turns added up from the second step as
    ``cumsum`` adds them, then added to the first heading; cos and sin), so the same bits."""
    rows, h = u.shape
    tau = 2.0 * math.pi
    out = np.empty((rows, 2 * h))
    for r in range(rows):
        a0 = tau * u[r, 0]
        cs = 0.0
        for t in range(h):
            if walk:
                if t == 1:
                    cs = turn_sd * z[r, 1]
                elif t > 1:
                    cs = cs + turn_sd * z[r, t]
                ang = a0 + cs
            else:
                ang = tau * u[r, t]
            out[r, 2 * t] = math.cos(ang)
            out[r, 2 * t + 1] = math.sin(ang)
    return out


def random_motion_np(u: np.ndarray, z: np.ndarray | None = None,
                     turn_sd: float = 0.0) -> np.ndarray:
    """NumPy reference of :func:`random_motion`."""
    ang = 2.0 * np.pi * u
    if turn_sd > 0.0 and z is not None and u.shape[-1] > 1:
        ang = ang[..., :1] + np.concatenate(
            [np.zeros(u.shape[:-1] + (1,)), np.cumsum(turn_sd * z[..., 1:], axis=-1)], axis=-1
        )
    out = np.empty(u.shape[:-1] + (2 * u.shape[-1],))
    out[..., 0::2] = np.cos(ang)
    out[..., 1::2] = np.sin(ang)
    return out


def with_stays(ctx: Context, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random motion vectors [..., 2H] with a grid's stay among them: each step hovers ((0, 0))
    with probability 1/K, the stay's share of the K actions.  Without a stay action ``u`` is
    returned as it is and nothing is drawn (the default path keeps its random numbers)."""
    if ctx.stay_action < 0:
        return u
    hover = rng.random(u.shape[:-1] + (u.shape[-1] // 2,)) < 1.0 / ctx.n_actions
    u = u.copy()
    u[..., 0::2][hover] = 0.0
    u[..., 1::2][hover] = 0.0
    return u


TURN_MARGIN = 1e-9
""":func:`turn_action` decides only when the heading change is farther than this (relative to
the vector's size) from every threshold; the floating-point path is off by ~1e-15."""


@njit(cache=True, inline="always")
def turn_action(cr, dt, thr, kk):
    """The action :func:`~swarmsearch.core.paths.to_action_nb` gives the heading change
    d = atan2(cr, dt), without the arc tangent, or -1 when d is within :data:`TURN_MARGIN` of a
    threshold (``thr`` [K-1, 2], :func:`~swarmsearch.core.utility.context.turn_thresholds`, all
    inside ±90°), of ±90° or of ±180° (then the caller computes it).

    In the front half-plane (dt > 0) d > θ_j exactly when cos θ_j·cr − sin θ_j·dt > 0 (both
    angles in (−90°, 90°)), and the action is the number of thresholds below d; behind
    (dt < 0) d is beyond every threshold, so the action is the last (cr > 0) or the first."""
    eps = TURN_MARGIN * (abs(cr) + abs(dt))
    if not eps > 0.0:  # a zero vector (or NaN): atan2 decides
        return -1
    if dt > eps:
        a = 0
        for j in range(kk - 1):
            t = thr[j, 0] * cr - thr[j, 1] * dt
            if abs(t) <= eps:
                return -1
            if t > 0.0:
                a += 1
        return a
    if dt < -eps:
        if cr > eps:
            return kk - 1
        if cr < -eps:
            return 0
    return -1


@njit_norc  # allocates nothing: no reference counts
def motion_actions_nb(ctx, i, x, out):
    """Requested actions out [P, H] of the motion vectors x [P, 2H] of UAV i (see the module
    docstring); the heading is tracked along the requested turns, before any repair."""
    n_p, h_len = out.shape
    kk = ctx.n_actions
    hu = ctx.hu
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    mt = ctx.max_turn
    thr = ctx.turn_thr
    fast = thr.shape[0] == kk - 1 and kk >= 2
    for q in range(n_p):
        hidx = ctx.joff
        for h in range(h_len):
            mx = x[q, 2 * h]
            my = x[q, 2 * h + 1]
            c = cos_r[hidx]
            s = sin_r[hidx]
            cr = c * my - s * mx
            dt = mx * c + my * s
            a = turn_action(cr, dt, thr, kk) if fast else -1
            if a < 0:  # too near a threshold to call, or no thresholds: the written formula
                d = math.atan2(cr, dt)
                u = min(max(d / mt, -1.0), 1.0) if mt > 0.0 else 0.0
                a = to_action_nb(u, kk)
            if ctx.stay_action >= 0:  # -180° is the reverse move K-1; a short vector stays
                if a == ctx.stay_action:
                    a = kk - 1
                if mx * mx + my * my < STAY_R2:
                    a = ctx.stay_action
            out[q, h] = a
            hidx = hidx + hu[a]


def motion_actions_np(ctx: Context, i: int, x: np.ndarray) -> np.ndarray:
    """NumPy reference of :func:`motion_actions_nb`: [P, H] from x [P, 2H]."""
    n_p = x.shape[0]
    h_len = x.shape[1] // 2
    out = np.empty((n_p, h_len), dtype=np.int64)
    hidx = np.full(n_p, ctx.joff, dtype=np.int64)
    for h in range(h_len):
        mx, my = x[:, 2 * h], x[:, 2 * h + 1]
        c, s = ctx.cos_t[i, hidx], ctx.sin_t[i, hidx]
        d = np.arctan2(c * my - s * mx, mx * c + my * s)
        if ctx.max_turn > 0.0:
            u = np.minimum(np.maximum(d / ctx.max_turn, -1.0), 1.0)
        else:
            u = np.zeros(n_p)
        a = to_action_np(u, ctx.n_actions)
        if ctx.stay_action >= 0:
            a = np.where(a == ctx.stay_action, ctx.n_actions - 1, a)
            a = np.where(mx * mx + my * my < STAY_R2, ctx.stay_action, a)
        out[:, h] = a
        hidx = hidx + ctx.hu[a]
    return out
