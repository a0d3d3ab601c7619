"""What the four swarm planners (ri-mac, mac, abc, pso) share: the receding-horizon loop.

Every optimiser searches, for each UAV, over action sequences of H = ``planning.horizon`` steps
(indices into ``model.turns``), decoded into feasible paths (:mod:`swarmsearch.core.paths`) and
scored by the one utility (:mod:`swarmsearch.core.utility`).  The fleet is optimised by
cooperating sub-populations, one per UAV (the paper's sub-colonies): a UAV's candidates are
scored against the other UAVs' current best plans, updated in turn (Gauss-Seidel).

Budget accounting (``planning.budget`` utility evaluations per decision, one evaluation = one
UAV plan scored): each iteration re-scores each UAV's incumbent against the others' latest
plans (its old score is stale once they move) and scores the new candidates; a final pass
re-scores the returned plans so that ``Decision.utility`` is exact.  The number of iterations
follows from the budget and the population size, so a planner's convergence curve has the same
length at every decision.

Warm start: the previous decision's plan shifted by one step (its first move has been flown),
padded with the straight action, is every UAV's first incumbent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from ..core.state import Observation
from ..core.utility import Context, build_context
from .base import Decision, Planner, PlannerParams


class SwarmParams(PlannerParams):
    """Parameters every swarm planner has."""

    backend: Literal["numba", "numpy"] = "numba"
    """``numba``: the compiled kernels; ``numpy``: the plain NumPy reference (same results)."""
    max_iterations: int | None = Field(default=None, ge=1)
    """Cap on optimiser iterations per decision; default: as many as the budget allows."""


@dataclass
class SearchResult:
    """What an optimiser returns for one decision."""

    plan: np.ndarray  # [N, H] action indices
    pos: np.ndarray  # [N, H, 2]
    utility: np.ndarray  # [N] J_i of the final plans (exact)
    terms: np.ndarray  # [N, 4] J_p, E_c, C_c, W_c
    convergence: np.ndarray  # [T] mean incumbent utility after each iteration
    evaluations: int


def shift_plan(prev: np.ndarray, straight: int) -> np.ndarray:
    """The previous plan with its first (flown) action dropped, padded with ``straight``."""
    out = np.empty_like(prev)
    out[:, :-1] = prev[:, 1:]
    out[:, -1] = straight
    return out


class SwarmPlanner(Planner):
    """Base of the swarm planners: context, schedule, warm start and the Decision.

    Subclasses define :meth:`population`, :meth:`costs` and :meth:`_search`.
    """

    Params: ClassVar[type[PlannerParams]] = SwarmParams

    def reset(self) -> None:
        super().reset()
        self._prev_plan: np.ndarray | None = None
        self._schedule: tuple[tuple, tuple[int, int]] | None = None

    # ----------------------------------------------------------------- hooks
    def population(self) -> int:
        """Candidates per UAV per iteration (ants, particles, food sources)."""
        raise NotImplementedError

    def costs(self, pop: int) -> tuple[int, int]:
        """(evaluations per UAV before the first iteration, evaluations per UAV per iteration)."""
        raise NotImplementedError

    def _search(
        self, ctx: Context, obs: Observation, warm: np.ndarray, pop: int, iters: int
    ) -> SearchResult:
        raise NotImplementedError

    # ----------------------------------------------------------------- schedule
    def schedule(self) -> tuple[int, int]:
        """(population, iterations) that fit the budget with the final scoring pass.

        The population shrinks when the budget cannot pay for one iteration at full size.
        It depends on the parameters only, so it is worked out once an episode.
        """
        key = (self.planning.budget, self.model.n_uavs, id(self.params))
        got = getattr(self, "_schedule", None)
        if got is None or got[0] != key:
            got = self._schedule = (key, self._work_out_schedule())
        return got[1]

    def _work_out_schedule(self) -> tuple[int, int]:
        n = self.model.n_uavs
        budget = self.planning.budget
        pop = self.population()
        while pop >= 1:
            init, per_iter = self.costs(pop)
            spare = budget - n - n * init
            if spare >= n * per_iter:
                iters = spare // (n * per_iter)
                cap = self.params.max_iterations  # type: ignore[attr-defined]
                return pop, int(min(iters, cap) if cap else iters)
            pop -= 1
        return 0, 0

    # ----------------------------------------------------------------- the hook
    def _plan(self, obs: Observation) -> Decision:
        m = self.model
        h = self.planning.horizon
        ctx = build_context(m, obs, self.planning.utility, h, m.tau_hp, m.tau_lp)
        if self._prev_plan is None:
            warm = np.full((m.n_uavs, h), m.straight_action, dtype=np.int64)
        else:
            warm = shift_plan(self._prev_plan, m.straight_action)
        pop, iters = self.schedule()
        res = self._search(ctx, obs, warm, pop, iters)
        self._prev_plan = res.plan.copy()
        alive = np.asarray(obs.uav_alive, dtype=bool)
        xy0 = np.asarray(obs.uav_xy, dtype=float)
        paths = np.concatenate([xy0[:, None, :], res.pos], axis=1)
        if alive.all():  # the common case, without the masks (the same arrays and numbers)
            acts = res.plan[:, 0].copy()
            util = float(res.utility.mean()) if res.evaluations else None
        else:
            paths[~alive] = xy0[~alive][:, None, :]
            acts = np.where(alive, res.plan[:, 0], m.straight_action)
            util = float(res.utility[alive].mean()) if res.evaluations and alive.any() else None
        return Decision(
            actions=acts,
            paths=paths,
            convergence=res.convergence,
            evaluations=int(res.evaluations),
            utility=util,
            extras={"plan": res.plan, "terms": res.terms},
        )
