"""``hotspot``: every UAV flies to the best hot cell of its own share of the map.

The map is shared out by distance: a cell belongs to the nearest live UAV (a Voronoi split), so
the UAVs spread out instead of chasing one peak together.  Each UAV scores the cells of its share
by their remaining value (the probability that still counts, ``tpm * search_mask``, summed over
the target classes it can sense) discounted by distance, ``value / (1 + d / distance_km)``,
keeps the best as its goal until it reaches it or the goal's value falls below ``drop`` of what it
was (a miss there lowered it), and takes the feasible move that ends nearest its goal.  With
``explore`` > 0 it takes a random feasible move that often, from the planner's own generator.

It spends no utility evaluations (it does not use swarmsearch's utility), so the budget is never
a concern; ``reset`` forgets the goals between episodes.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from swarmsearch.planners import Decision, Observation, Planner, PlannerParams


class HotspotParams(PlannerParams):
    """Parameters: the ``[planners.hotspot]`` table of a scenario (unknown keys are errors)."""

    distance_km: float = Field(2.0, gt=0.0, description="distance at which a cell's value halves")
    drop: float = Field(0.5, ge=0.0, le=1.0,
                        description="give a goal up when its value falls below this share")
    explore: float = Field(0.0, ge=0.0, le=1.0,
                           description="chance of a random feasible move instead")


class HotspotPlanner(Planner):
    """Each UAV to the best discounted hot cell of its Voronoi share of the map."""

    name = "hotspot"
    description = "example plugin: each UAV to the best hot cell of its own share of the map"
    Params = HotspotParams

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        m = self.model
        c = (np.arange(m.nx) + 0.5) * m.cell_km, (np.arange(m.ny) + 0.5) * m.cell_km
        self._centres = np.stack(np.meshgrid(*c, indexing="ij"), axis=-1)  # [nx, ny, 2] km
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._goal: dict[int, tuple[int, int, float]] = {}  # UAV -> (m, n, value when chosen)

    def _plan(self, obs: Observation) -> Decision:
        p: HotspotParams = self.params  # type: ignore[assignment]
        m = self.model
        alive = np.asarray(obs.uav_alive, dtype=bool)
        xy = np.asarray(obs.uav_xy, dtype=float)
        live = np.flatnonzero(alive)
        # distance of every cell centre to every UAV: [N, nx, ny]
        dist = np.linalg.norm(self._centres[None] - xy[:, None, None, :], axis=-1)
        owner = live[np.argmin(dist[live], axis=0)] if live.size else None
        nxt, _ = self.successors(obs)  # [N, K, 2] where each move ends
        acts = np.zeros(m.n_uavs, dtype=np.int64)
        for i in live:
            ok = np.flatnonzero(obs.feasible[i])
            if not ok.size:  # boxed in: the simulator flies its own fallback
                continue
            if p.explore > 0 and self.rng.random() < p.explore:
                acts[i] = ok[self.rng.integers(ok.size)]
                continue
            carried = np.asarray(m.carries[i], dtype=bool)
            value = (np.asarray(obs.tpm)[carried] * np.asarray(obs.search_mask)[carried]).sum(0)
            goal = self._goal.get(int(i))
            if goal is not None:
                gm, gn, v0 = goal
                reached = np.hypot(*(self._centres[gm, gn] - xy[i])) < 0.5 * m.cell_km
                if reached or value[gm, gn] < p.drop * v0:
                    goal = None
            if goal is None:
                score = value / (1.0 + dist[i] / p.distance_km)
                score = np.where(owner == i, score, -1.0)
                gm, gn = np.unravel_index(int(np.argmax(score)), score.shape)
                goal = (int(gm), int(gn), float(value[gm, gn]))
                self._goal[int(i)] = goal
            target = self._centres[goal[0], goal[1]]
            d = np.linalg.norm(nxt[i, ok] - target, axis=-1)
            acts[i] = ok[int(np.argmin(d))]
        return Decision(actions=acts, evaluations=0)
