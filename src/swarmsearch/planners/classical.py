"""Classical reference planners: lawnmower, greedy, myopic, random, and the oracle bounds.

These need no utility optimiser; they are the baselines a reader asks for beside the swarm
planners, and they work on any scenario.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydantic import Field

from ..core import kinematics as kin
from ..core.model import SearchModel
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
    feas = np.asarray(obs.feasible[i])
    d = np.hypot(*(new_xy[i] - goal).T)
    d = np.where(feas, d, np.inf) + 1e-9 * np.abs(model.turns)
    if not np.isfinite(d).any():
        return model.straight_action
    return int(np.argmin(d))


def manoeuvre_to(model: SearchModel, obs: Observation, i: int, goal: np.ndarray, depth: int) -> int:
    """First action of UAV ``i``'s feasible manoeuvre that enters the goal's cell soonest
    (exhaustive over ``K**depth`` sequences; ties: the sequence ending nearest the goal)."""
    m = model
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

    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        k = m.n_actions
        h = self.planning.horizon
        ctx = build_context(m, obs, self.planning.utility, h, m.tau_hp, m.tau_lp)
        warm = np.full((m.n_uavs, h), m.straight_action, dtype=np.int64)
        acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
        every = continuations(k, h, m.straight_action)
        if m.n_uavs * every.shape[0] > self.planning.budget:  # tiny budgets: straight on only
            every = every[every[:, -1] == m.straight_action] if h > 1 else every
        if m.n_uavs * every.shape[0] > self.planning.budget:
            return MyopicPlanner._plan(self, obs)  # type: ignore[arg-type]
        evals = 0
        for i in range(m.n_uavs):
            if not ctx.alive[i]:
                continue
            a, p, hh, j = greedy_scores_nb(ctx, i, every, occ, pos, hid)
            evals += every.shape[0]
            best = np.flatnonzero(j >= j.max() - 1e-15)
            b = int(best[self.rng.integers(best.size)]) if best.size > 1 else int(best[0])
            greedy_commit_nb(ctx, occ, acts, pos, hid, i, a[b], p[b], hh[b])
        xy0 = np.asarray(obs.uav_xy, dtype=float)
        paths = np.concatenate([xy0[:, None, :], pos], axis=1)
        return Decision(
            acts[:, 0].copy(), paths=paths, evaluations=evals, extras={"plan": acts.copy()}
        )


@njit(cache=True)
def greedy_scores_nb(ctx, i, every, occ, pos, hid):
    """Greedy's scoring of UAV i in one compiled call: take its incumbent out of the occupancy,
    decode and score every continuation against the others' plans; an infeasible first move
    scores -inf (unless none is feasible).  Returns (actions, positions, headings, utility)."""
    occ_update_nb(ctx, occ, pos, hid, i, -1)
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
    occ_update_nb(ctx, occ, pos, hid, i, 1)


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
        ncls = value.shape[0]  # the map's layers (one for a single-sensor model), not CLASSES
        acts = np.full(n, m.straight_action, dtype=np.int64)
        alive = np.ones(n * k, dtype=bool)
        rows = np.repeat(np.arange(n), k)
        cells = footprints(m, new_xy.reshape(-1, 2), new_h.reshape(-1), alive, rows).reshape(
            n, k, m.footprint_size, 2
        )
        for i in range(n):
            if not obs.uav_alive[i]:
                continue
            gains = np.full(k, -np.inf)
            for a in range(k):
                if not obs.feasible[i, a] and obs.feasible[i].any():
                    continue
                cc = cells[i, a]
                cc = cc[cc[:, 0] >= 0]
                g = 0.0
                for c in range(ncls):
                    if m.carries[i, c] and len(cc):
                        g += m.pd[c] * float(
                            (value[c, cc[:, 0], cc[:, 1]] * claimed[c, cc[:, 0], cc[:, 1]]).sum()
                        )
                gains[a] = g
            best = np.flatnonzero(gains >= gains.max() - 1e-15)
            a = int(best[self.rng.integers(best.size)]) if best.size > 1 else int(best[0])
            acts[i] = a
            cc = cells[i, a]
            cc = cc[cc[:, 0] >= 0]
            for c in range(ncls):
                if m.carries[i, c] and len(cc):
                    claimed[c, cc[:, 0], cc[:, 1]] *= 1.0 - m.pd[c]
        return Decision(acts)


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
        for i in range(m.n_uavs):
            if not obs.uav_alive[i]:
                continue
            suspect = self._suspect(obs, i)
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

    def _suspect(self, obs: Observation, i: int) -> np.ndarray | None:
        """Centre of the most probable undeclared cell above the confirm threshold near UAV i."""
        p: LawnmowerParams = self.params  # type: ignore[assignment]
        if p.confirm_threshold >= 1.0:
            return None
        m = self.model
        val = (np.asarray(obs.tpm) * np.asarray(obs.search_mask) * m.carries[i][:, None, None]).max(
            0
        )
        idx = np.argwhere(val >= p.confirm_threshold)
        if idx.size == 0:
            return None
        centres = (idx + 0.5) * m.cell_km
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
        taken: set[int] = set()
        for i in range(m.n_uavs):
            if not obs.uav_alive[i]:
                continue
            sensed = [k for k in todo if m.carries[i, cls[k]]] or list(todo)
            pool = [k for k in sensed if k not in taken] or sensed
            d = [np.hypot(*(truth.target_xy[k] - obs.uav_xy[i])) for k in pool]
            out[i] = k = int(pool[int(np.argmin(d))])
            taken.add(k)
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
