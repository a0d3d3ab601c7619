"""Classical reference planners: lawnmower, greedy, myopic, random, and the oracle bounds.

These need no utility optimiser; they are the baselines a reader asks for beside the swarm
planners, and they work on any scenario.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from pydantic import Field

from ..core import kinematics as kin
from ..core.model import SearchModel
from ..core.npsum import np_sum_prefix_nb
from ..core.paths import decode_batch_nb
from ..core.sensing import footprints
from ..core.state import Observation, Truth
from ..core.utility import build_context, utility_batch_nb
from .base import Decision, Planner, PlannerParams, register
from .fleet import init_incumbents_nb, occ_update_nb, others_mask_nb


def candidate_moves(model: SearchModel, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """Next positions and headings of every (UAV, action): ([N, K, 2], [N, K])."""
    turns = model.turns
    if model.grid:
        return kin.grid_step(
            np.asarray(obs.uav_xy)[:, None, :], np.asarray(obs.uav_heading)[:, None],
            np.arange(len(turns))[None, :], model.step_km[:, None], model.motion,
            model.allow_stay,
        )
    xy, h = kin.step_pose(
        np.asarray(obs.uav_xy)[:, None, :],
        np.asarray(obs.uav_heading)[:, None],
        turns[None, :],
        model.step_km[:, None],
    )
    return xy, np.asarray(h)


def steer_towards(
    model: SearchModel, obs: Observation, i: int, goal: np.ndarray, new_xy: np.ndarray
) -> int:
    """The feasible action of UAV ``i`` whose next position is nearest to ``goal``
    (ties: the smallest heading change)."""
    return int(steer_nb(new_xy[i], float(goal[0]), float(goal[1]), np.asarray(obs.feasible[i]),
                        model.turns, int(model.straight_action)))


@njit(cache=True)
def steer_nb(new_xy, gx, gy, feasible, turns, straight):
    """:func:`steer_towards` compiled: argmin over the moves of hypot(next - goal), +inf where
    infeasible, + 1e-9·|turn| (the same operations); ``straight`` when none is feasible."""
    best = np.inf
    arg = -1
    for a in range(new_xy.shape[0]):
        d = math.hypot(new_xy[a, 0] - gx, new_xy[a, 1] - gy) if feasible[a] else np.inf
        d = d + 1e-9 * abs(turns[a])
        if d < best:
            best = d
            arg = a
    return straight if arg < 0 else arg


def manoeuvre_to(model: SearchModel, obs: Observation, i: int, goal: np.ndarray, depth: int,
                 backend: str = "numba") -> int:
    """First action of UAV ``i``'s feasible manoeuvre that enters the goal's cell soonest
    (exhaustive over ``K**depth`` sequences; ties: the sequence ending nearest the goal).
    The turning motion runs compiled (:func:`manoeuvre_nb`); ``backend="numpy"`` and the grid
    motions fly the sequences out with NumPy (the reference the compiled search is tested
    against)."""
    m = model
    if not m.grid and backend == "numba":
        x0, x1, y0, y1 = m.airspace
        return int(manoeuvre_nb(
            float(obs.uav_xy[i][0]), float(obs.uav_xy[i][1]), float(obs.uav_heading[i]),
            float(m.step_km[i]), m.turns, int(depth), float(goal[0]), float(goal[1]),
            float(m.cell_km), np.asarray(obs.feasible[i]), float(x0), float(x1), float(y0),
            float(y1), int(m.straight_action),
        ))
    seqs, pos, _ = kin.rollout_sequences(
        np.asarray(obs.uav_xy[i]), float(obs.uav_heading[i]), float(m.step_km[i]), m.turns, depth,
        m.motion, m.allow_stay,
    )
    cell = np.floor(goal / m.cell_km)
    hit = (np.floor(pos / m.cell_km) == cell).all(axis=-1)
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), depth)
    dist = np.hypot(*(pos[:, -1] - goal).T)
    feas = np.asarray(obs.feasible[i])[seqs[:, 0]]
    inside = kin.inside(pos, m.airspace).all(axis=1)
    score = np.where(feas & inside, first * 1e6 + dist, np.inf)
    if not np.isfinite(score).any():
        score = np.where(feas, first * 1e6 + dist, np.inf)
    if not np.isfinite(score).any():
        return m.straight_action
    return int(seqs[int(np.argmin(score)), 0])


@njit(cache=True)
def manoeuvre_nb(x, y, heading, step, turns, depth, gx, gy, cell, feasible, x0, x1, y0, y1,
                 straight):
    """:func:`manoeuvre_to` for the turning motion in one compiled call: the ``K**depth``
    sequences in :func:`~swarmsearch.core.kinematics.rollout_sequences`'s order (the first
    action the most significant digit), each flown with its operations (the turns and the
    steps added up from the start, as ``cumsum`` adds them, a prefix shared by the sequences
    that share it), scored ``first_hit · 1e6 + distance to the goal at the end`` among the
    feasible first moves that stay inside the airspace (else among the feasible ones), the
    first minimum kept (``argmin``)."""
    k = turns.shape[0]
    total = 1
    for _ in range(depth):
        total *= k
    digits = np.zeros(depth, dtype=np.int64)
    ang_sum = np.empty(depth)  # cumsum of the turns
    sx = np.empty(depth)  # cumsum of step·cos(heading + turns so far)
    sy = np.empty(depth)
    hit = np.empty(depth, dtype=np.bool_)
    out_ = np.empty(depth, dtype=np.bool_)  # left the airspace at or before t
    cgx = math.floor(gx / cell)
    cgy = math.floor(gy / cell)
    best_in = np.inf
    arg_in = -1
    best_f = np.inf
    arg_f = -1
    start = 0  # the first position whose digit changed
    for r in range(total):
        if r:  # the next sequence: add one to the last digit, carrying
            t = depth - 1
            digits[t] += 1
            while digits[t] == k:
                digits[t] = 0
                t -= 1
                digits[t] += 1
            start = t
        for t in range(start, depth):
            tr = turns[digits[t]]
            ang_sum[t] = tr if t == 0 else ang_sum[t - 1] + tr
            a = heading + ang_sum[t]
            cx = step * math.cos(a)
            cy = step * math.sin(a)
            sx[t] = cx if t == 0 else sx[t - 1] + cx
            sy[t] = cy if t == 0 else sy[t - 1] + cy
            px = x + sx[t]
            py = y + sy[t]
            hit[t] = math.floor(px / cell) == cgx and math.floor(py / cell) == cgy
            gone = not (px >= x0 and px <= x1 and py >= y0 and py <= y1)
            out_[t] = gone if t == 0 else (out_[t - 1] or gone)
        if not feasible[digits[0]]:
            continue
        first = depth
        for t in range(depth):
            if hit[t]:
                first = t
                break
        score = first * 1e6 + math.hypot(x + sx[depth - 1] - gx, y + sy[depth - 1] - gy)
        if not out_[depth - 1] and score < best_in:
            best_in = score
            arg_in = r
        if score < best_f:
            best_f = score
            arg_f = r
    pick = arg_in if arg_in >= 0 else arg_f
    if pick < 0:
        return straight
    for _ in range(depth - 1):
        pick //= k
    return pick


def _unread(name: str, what: str, *args: str, **extra: str) -> dict[str, str]:
    """:attr:`Planner.plan_unread` of a planner that ``what`` and reads none of ``args``."""
    why = {
        "horizon": f"{name} {what}: it plans one move, so there is no horizon",
        "budget": f"{name} {what}: it scores no plans, so there is no evaluation budget",
        "pd": f"{name} {what}: it reads no sensor model",
        "pf": f"{name} {what}: it reads no false-alarm rate",
        "min_separation_km": f"{name} {what}: it keeps no separation between UAVs",
        "threats": f"{name} {what}: it does not avoid threats (greedy, beam, lookahead and the "
                   "swarm planners do)",
        "regions": f"{name} {what}: it reads no rule regions (greedy, beam and the swarm planners "
                   "do)",
        "search_mask": f"{name} {what}: it reads no search mask",
        "utility": f"{name} {what}: it scores no plans with the utility",
        "seed": f"{name} {what}: it draws no random numbers, so the seed changes nothing",
    }
    out = {k: why[k] for k in args}
    out.update(extra)
    return out


# --------------------------------------------------------------------------- random
class RandomParams(PlannerParams):
    pass


@register
class RandomPlanner(Planner):
    """A random walk: each UAV picks a feasible heading change uniformly."""

    name = "random"
    description = "uniform random feasible heading change per UAV (a floor)"
    Params = RandomParams
    plan_unread = _unread("random", "draws a feasible move uniformly", "horizon", "budget",
                          "pd", "pf", "min_separation_km", "threats", "regions", "search_mask",
                          "utility")

    def _plan(self, obs: Observation) -> Decision:
        acts = np.full(self.model.n_uavs, self.model.straight_action, dtype=np.int64)
        for i in range(self.model.n_uavs):
            ok = np.flatnonzero(obs.feasible[i])
            if ok.size:
                acts[i] = ok[self.rng.integers(ok.size)]
        return Decision(acts)


# --------------------------------------------------------------------------- greedy
class GreedyParams(PlannerParams):
    pass


@register
class GreedyPlanner(Planner):
    """Greedy with value-to-go: each UAV in turn takes the feasible next move whose *simple
    continuation* scores best under the planners' own utility (``planning.utility``, horizon H):
    the move, then either straight on or the same turn held (a loop), H steps in all — so the
    value of the looks and the same value beyond the horizon the optimisers see are counted, and
    the costs are spread over H steps as theirs are.  Against the plans the UAVs before it chose
    (the others' straight lines).  At most 2K - 1 evaluations per UAV.  Ties break at random.
    The one-step form without value-to-go is ``myopic``."""

    name = "greedy"
    description = "best next move under the shared utility incl. its value-to-go, UAVs in turn"
    Params = GreedyParams
    _every_key: tuple[int, int, int, int] | None = None
    _every: np.ndarray | None = None

    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        k = m.n_actions
        h = self.planning.horizon
        ctx = build_context(m, obs, self.planning.utility, h, m.tau_hp, m.tau_lp)
        every = self._continuations(k, h, m.straight_action)
        if every is None:
            return MyopicPlanner._plan(self, obs)  # type: ignore[arg-type]
        warm = np.full((m.n_uavs, h), m.straight_action, dtype=np.int64)
        acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
        evals = every.shape[0] * int(np.count_nonzero(ctx.alive))
        i, pick = 0, -1
        while True:  # one compiled call, back in Python only to break a tie at random
            i, j = greedy_fleet_nb(ctx, every, occ, acts, pos, hid, i, pick)
            if i < 0:
                break
            best = np.flatnonzero(j >= j.max() - 1e-15)
            pick = int(best[self.rng.integers(best.size)])
        xy0 = np.asarray(obs.uav_xy, dtype=float)
        paths = np.concatenate([xy0[:, None, :], pos], axis=1)
        return Decision(
            acts[:, 0].copy(), paths=paths, evaluations=evals, extras={"plan": acts.copy()}
        )

    def _continuations(self, k: int, h: int, straight: int) -> np.ndarray | None:
        """The continuations the budget allows (all, or those ending straight on; None: not
        even those, myopic plans instead), kept for the episode."""
        key = (k, h, straight, self.planning.budget)
        if self._every_key != key:
            every = continuations(k, h, straight)
            n = self.model.n_uavs
            if n * every.shape[0] > self.planning.budget:  # tiny budgets: straight on only
                every = every[every[:, -1] == straight] if h > 1 else every
            self._every = None if n * every.shape[0] > self.planning.budget else every
            self._every_key = key
        return self._every


@njit(cache=True)
def greedy_fleet_nb(ctx, every, occ, acts, pos, hid, start, pick):
    """Greedy's UAVs in turn from UAV ``start`` in one compiled call: each live UAV's
    continuations scored (:func:`greedy_scores_nb`) and the best committed, until one has
    more than one best (within 1e-15): then (that UAV, its scores) go back to Python, which
    draws the tie's winner and calls again with ``start`` that UAV and ``pick`` the winner
    (its scores are not recomputed into the occupancy twice).  (-1, scores) when every UAV
    has committed."""
    n = acts.shape[0]
    j = np.empty(0)
    for i in range(start, n):
        if not ctx.alive[i]:
            continue
        if i == start and pick >= 0:  # the tie Python broke: decode again, commit its pick
            a, p, hh = decode_batch_nb(ctx, i, every)
            greedy_commit_nb(ctx, occ, acts, pos, hid, i, a[pick], p[pick], hh[pick])
            continue
        a, p, hh, j = greedy_scores_nb(ctx, i, every, occ, pos, hid)
        ties, first = best_ties(j)
        if ties > 1:
            return i, j
        greedy_commit_nb(ctx, occ, acts, pos, hid, i, a[first], p[first], hh[first])
    return -1, j


@njit(cache=True)
def greedy_scores_nb(ctx, i, every, occ, pos, hid):
    """Greedy's scoring of UAV i in one compiled call: take its incumbent out of the occupancy,
    decode and score every continuation against the others' plans; an infeasible first move
    scores -inf (unless none is feasible).  Returns (actions, positions, headings, utility)."""
    occ_update_nb(ctx, occ, pos, hid, i, np.int64(-1))
    a, p, hh = decode_batch_nb(ctx, i, every)
    j, _ = utility_batch_nb(ctx, i, p, hh, a, occ, pos, others_mask_nb(ctx, i))
    feas = ctx.feasible0[i]
    if feas.any():
        for r in range(a.shape[0]):
            if not feas[a[r, 0]]:
                j[r] = -np.inf
    return a, p, hh, j


@njit(cache=True)
def greedy_commit_nb(ctx, occ, acts, pos, hid, i, a, p, hh):
    """Make (a, p, hh) UAV i's incumbent and put it into the occupancy."""
    acts[i] = a
    pos[i] = p
    hid[i] = hh
    occ_update_nb(ctx, occ, pos, hid, i, np.int64(1))


def continuations(k: int, h: int, straight: int) -> np.ndarray:
    """[P, h] every first action followed by straight flight, or by the same turn held."""
    rows = []
    for a in range(k):
        rows.append([a] + [straight] * (h - 1))
        if a != straight and h > 1:
            rows.append([a] * h)
    return np.array(rows, dtype=np.int64)


class MyopicParams(PlannerParams):
    pass


@register
class MyopicPlanner(Planner):
    """One-step greedy: each UAV in turn takes the feasible move whose footprint has the highest
    expected detection, sum over carried classes and sensed cells of pd·p (cells explained by a
    declared contact count zero).  Cells already claimed this step by an earlier UAV count with
    (1 - pd) of their value, the chance the earlier reading missed.  Ties break at random.  No
    value beyond the next cell: across empty water it random-walks (a floor, not a reference)."""

    name = "myopic"
    description = "best expected detection on the next step only, UAVs in turn"
    Params = MyopicParams
    plan_unread = _unread("myopic", "scores the next cell only (pd·p)", "horizon", "budget",
                          "pf", "min_separation_km", "threats", "regions", "utility")

    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        new_xy, new_h = candidate_moves(m, obs)
        n, k = new_h.shape
        value = np.asarray(obs.tpm) * np.asarray(obs.search_mask)
        claimed = np.ones_like(value)
        acts = np.full(n, m.straight_action, dtype=np.int64)
        alive = np.ones(n * k, dtype=bool)
        rows = np.repeat(np.arange(n), k)
        cells = footprints(m, new_xy.reshape(-1, 2), new_h.reshape(-1), alive, rows).reshape(
            n, k, m.footprint_size, 2
        )
        feas = np.asarray(obs.feasible)
        for i in range(n):
            if not obs.uav_alive[i]:
                continue
            gains, ties, a = myopic_gains_nb(value, claimed, cells[i], m.carries[i], m.pd,
                                             feas[i])
            if ties > 1:
                best = np.flatnonzero(gains >= gains.max() - 1e-15)
                a = int(best[self.rng.integers(best.size)])
            acts[i] = a
            myopic_claim_nb(claimed, cells[i, a], m.carries[i], m.pd)
        return Decision(acts)


@njit(cache=True)
def myopic_gains_nb(value, claimed, cells, carries, pd, feasible):
    """One UAV's myopic gains: for each move a (its footprint ``cells[a]``, -1 padded), the sum
    over the map's layers c it carries of pd_c · Σ_f value·claimed over the footprint (added as
    NumPy adds it); -inf for an infeasible move unless none is feasible.

    Returns (gains [K], ties, first): how many moves are within 1e-15 of the best, and the
    first of them."""
    k, f_n = cells.shape[0], cells.shape[1]
    gains = np.full(k, -np.inf)
    any_ok = False
    for a in range(k):
        any_ok |= feasible[a]
    buf = np.empty(f_n)
    for a in range(k):
        if any_ok and not feasible[a]:
            continue
        g = 0.0
        for c in range(value.shape[0]):
            if not carries[c]:
                continue
            n = np.int64(0)  # typed, not a literal: one np_sum_prefix_nb specialisation
            for j in range(f_n):
                x = cells[a, j, 0]
                if x >= 0:
                    y = cells[a, j, 1]
                    buf[n] = value[c, x, y] * claimed[c, x, y]
                    n += 1
            if n:
                g += pd[c] * np_sum_prefix_nb(buf, n)
        gains[a] = g
    ties, first = best_ties(gains)
    return gains, ties, first


@njit(cache=True, inline="always")
def best_ties(score):
    """(how many entries of ``score`` are within 1e-15 of its best, the first of them): the
    tie test ``flatnonzero(score >= score.max() - 1e-15)`` of myopic's and greedy's random
    tie-break, without the array."""
    top = score.max()
    ties = 0
    first = 0
    for r in range(score.shape[0]):
        if score[r] >= top - 1e-15:
            if ties == 0:
                first = r
            ties += 1
    return ties, first


@njit(cache=True)
def myopic_claim_nb(claimed, cells, carries, pd):
    """The chosen move's footprint cells keep (1 - pd_c) of their value in every layer c the
    UAV carries (each cell once)."""
    for c in range(claimed.shape[0]):
        if not carries[c]:
            continue
        for j in range(cells.shape[0]):
            x = cells[j, 0]
            if x >= 0:
                claimed[c, x, cells[j, 1]] *= 1.0 - pd[c]


# --------------------------------------------------------------------------- lawnmower
class LawnmowerParams(PlannerParams):
    lane_spacing_km: float | None = Field(default=None, gt=0.0)
    """Distance between sweep lanes; default: the swath width (one cell for the 1x1 footprint)."""
    orientation: str = Field(default="vertical", pattern="^(vertical|horizontal)$")
    confirm_threshold: float = Field(default=0.3, gt=0.0, le=1.0)
    """Detect-then-confirm: a UAV leaves its lane to re-check an undeclared cell whose
    probability reaches this value (1.0: never) within ``confirm_radius_km``, then resumes."""
    confirm_radius_km: float = Field(default=3.0, ge=0.0)


@register
class LawnmowerPlanner(Planner):
    """Parallel sweep split among the UAVs.

    The area is cut into N equal strips (UAV i takes strip i); each strip is swept by lanes one
    swath apart.  Lanes are flown in an interleaved order (0, L/2, 1, L/2+1, ...) so that every
    transition spans about half a strip, wide enough for the bounded turn rate; the UAV follows
    the lane end points by steering to the feasible move nearest the next waypoint.  When a strip
    is done the pattern starts again.  A single pass cannot confirm a contact (one detection of a
    prior-level cell gives a posterior well below the confirmation threshold), so, as a real
    sweep does, a UAV breaks off to re-check a cell that reached ``confirm_threshold`` nearby and
    then resumes its lanes.
    """

    name = "lawnmower"
    description = "parallel sweep, one strip per UAV, turn-limited lane following"
    Params = LawnmowerParams
    plan_unread = _unread("lawnmower", "follows its lanes (params lane_spacing_km, "
                          "orientation, confirm_threshold)", "horizon", "budget", "pd", "pf",
                          "min_separation_km", "threats", "regions", "utility", "seed")

    def reset(self) -> None:
        super().reset()
        self._waypoints: list[np.ndarray] = []
        self._wp_index = np.zeros(self.model.n_uavs, dtype=np.int64)
        self._build()

    def _build(self) -> None:
        m = self.model
        p: LawnmowerParams = self.params  # type: ignore[assignment]
        vertical = p.orientation == "vertical"
        span = m.width_km if vertical else m.height_km
        length = m.height_km if vertical else m.width_km
        spacing = p.lane_spacing_km or max(float(m.swath_km.max()), m.cell_km)
        n = m.n_uavs
        self._waypoints = []
        for i in range(n):
            x0, x1 = span * i / n, span * (i + 1) / n
            lanes = max(1, int(math.floor((x1 - x0) / spacing + 1e-9)))
            xs = x0 + (np.arange(lanes) + 0.5) * ((x1 - x0) / lanes)
            half = (lanes + 1) // 2
            order = []
            for j in range(half):
                order.append(j)
                if j + half < lanes:
                    order.append(j + half)
            lo, hi = m.cell_km / 2.0, length - m.cell_km / 2.0
            pts = []
            for r, j in enumerate(order):
                a, b = (lo, hi) if r % 2 == 0 else (hi, lo)
                pts += [(xs[j], a), (xs[j], b)]
            arr = np.array(pts, dtype=float)
            if not vertical:
                arr = arr[:, ::-1]
            self._waypoints.append(arr)

    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        if not self._waypoints:
            self.reset()
        new_xy, _ = candidate_moves(m, obs)
        acts = np.full(m.n_uavs, m.straight_action, dtype=np.int64)
        reach = 0.75 * m.step_km
        peaks: dict[bytes, Any] = {}  # this decision's cells above the confirm threshold
        for i in range(m.n_uavs):
            if not obs.uav_alive[i]:
                continue
            suspect = self._suspect(obs, i, peaks)
            if suspect is not None:
                acts[i] = manoeuvre_to(m, obs, i, suspect, 4)
                continue
            wps = self._waypoints[i]
            goal = wps[self._wp_index[i] % len(wps)]
            if np.hypot(*(obs.uav_xy[i] - goal)) <= reach[i]:
                self._wp_index[i] += 1
                goal = wps[self._wp_index[i] % len(wps)]
            acts[i] = steer_towards(m, obs, i, goal, new_xy)
        return Decision(acts)

    def _suspect(self, obs: Observation, i: int, peaks: dict[bytes, Any]) -> np.ndarray | None:
        """Centre of the most probable undeclared cell above the confirm threshold near UAV i
        (``peaks``: the decision's cells above it per sensor set, filled on first use)."""
        p: LawnmowerParams = self.params  # type: ignore[assignment]
        if p.confirm_threshold >= 1.0:
            return None
        m = self.model
        key = m.carries[i].tobytes()  # the cells above the threshold, once per sensor set
        if key not in peaks:
            val = (np.asarray(obs.tpm) * np.asarray(obs.search_mask)
                   * m.carries[i][:, None, None]).max(0)
            idx = np.argwhere(val >= p.confirm_threshold)
            peaks[key] = (val, idx, (idx + 0.5) * m.cell_km) if idx.size else None
        if peaks[key] is None:
            return None
        val, idx, centres = peaks[key]
        d = np.hypot(*(centres - np.asarray(obs.uav_xy[i])).T)
        near = d <= p.confirm_radius_km
        if not near.any():
            return None
        j = np.flatnonzero(near)[np.argmax(val[idx[near, 0], idx[near, 1]])]
        return centres[j]


# --------------------------------------------------------------------------- oracle
class OracleParams(PlannerParams):
    lookahead: int = Field(default=4, ge=1, le=6)
    """Depth of the exhaustive manoeuvre search used to reach the assigned target's cell."""


@register
class OraclePlanner(Planner):
    """Knows where every target is: each UAV flies to the nearest target not yet declared
    (distinct targets where possible, of a class it carries a sensor for) and circles over its
    cell until it is declared.  It bounds the **declared** count; ``oracle-detect`` bounds the
    first-detected one.  A bound for the reports, never a contestant.  With nothing left to
    find it behaves as ``myopic``."""

    name = "oracle"
    needs_truth = True
    description = "knows the true targets, stays on each until declared (bounds the declared count)"
    Params = OracleParams
    plan_unread = _unread(
        "oracle", "flies to the true targets (truth=)", "budget", "pd", "pf",
        "min_separation_km", "threats", "regions", "search_mask", "utility", "seed",
        horizon="oracle flies to the true targets (truth=): its manoeuvre search is "
                "params={'lookahead': n} steps deep, not horizon",
    )

    def _pending(self, truth: Truth) -> np.ndarray:
        """[M] bool, the targets this bound still goes for: those not yet declared."""
        return ~np.asarray(truth.found)

    def assign(self, obs: Observation) -> np.ndarray:
        """[N] the target each UAV goes for (-1: a lost UAV, or nothing left to go for): the
        nearest pending one of a class it senses, distinct targets where possible, UAVs in
        index order."""
        m = self.model
        truth = obs.truth
        if truth is None:
            raise RuntimeError(f"{self.name} needs ground truth (needs_truth=True)")
        out = np.full(m.n_uavs, -1, dtype=np.int64)
        todo = np.flatnonzero(self._pending(truth))
        if todo.size == 0:
            return out
        cls = np.asarray(truth.target_class)
        txy = np.asarray(truth.target_xy, dtype=float)
        uxy = np.asarray(obs.uav_xy, dtype=float)
        taken = np.zeros(len(cls), dtype=bool)
        for i in range(m.n_uavs):
            if not obs.uav_alive[i]:
                continue
            sensed = todo[m.carries[i, cls[todo]]]
            sensed = sensed if sensed.size else todo
            pool = sensed[~taken[sensed]]
            pool = pool if pool.size else sensed
            diff = txy[pool] - uxy[i]
            out[i] = k = int(pool[int(np.argmin(np.hypot(diff[:, 0], diff[:, 1])))])
            taken[k] = True
        return out

    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        goal = self.assign(obs)
        if (goal < 0).all():
            return MyopicPlanner._plan(self, obs)  # type: ignore[arg-type]
        assert obs.truth is not None
        acts = np.full(m.n_uavs, m.straight_action, dtype=np.int64)
        depth = self.params.lookahead  # type: ignore[attr-defined]
        for i in np.flatnonzero(goal >= 0):
            xy = np.asarray(obs.truth.target_xy[goal[i]])
            acts[i] = manoeuvre_to(m, obs, int(i), xy, depth)
        return Decision(acts)


@register
class OracleDetectPlanner(OraclePlanner):
    """The oracle of the first-detected count: as ``oracle``, but each UAV goes for the nearest
    target not yet *detected* and moves on at the target's first true detection (a detection
    reading of its class on its cell, by any UAV), without waiting for the map to declare it.
    So it bounds the first-detected count as ``oracle`` bounds the declared count.  A bound,
    never a contestant."""

    name = "oracle-detect"
    description = (
        "knows the true targets, moves on at each one's first detection (bounds the detected count)"
    )

    def _pending(self, truth: Truth) -> np.ndarray:
        return ~np.asarray(truth.detected)
