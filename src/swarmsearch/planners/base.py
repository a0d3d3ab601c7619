"""One planner interface, one public method, one hook (the registry: :mod:`.registry`).

A planner is built once per episode from the static :class:`~swarmsearch.core.model.SearchModel`,
its validated parameters, the shared planning settings (horizon H and evaluation budget) and its
own random generator.  :meth:`Planner.plan` validates and times; subclasses implement only
:meth:`Planner._plan`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from ..config import (
    PlanningSpec,
    ScenarioError,
    refuse_bool_for_numbers,
    validation_problems,
)
from ..core.model import SearchModel
from ..core.state import Observation


class PlannerParams(BaseModel):
    """Base of every planner's parameter schema: frozen, unknown keys are errors, and every
    number finite (NaN and ±inf refused, ``true`` is not a number) - inherited by all planners."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    _no_bool = field_validator("*", mode="before")(classmethod(refuse_bool_for_numbers))


@dataclass
class Decision:
    """A planner's answer for one step.

    Attributes:
        actions: [N] indices into ``model.turns``; the first move of each UAV's plan.
        paths: [N, H+1, 2] planned positions (km), index 0 the current position, H the
            planner's horizon (:meth:`Planner.plan_horizon`); optional.
        convergence: best utility after each optimiser iteration; optional (Fig. 8).
        evaluations: utility evaluations spent (never more than the budget).
        utility: the utility of the chosen plan, when the planner computes one.
        plan_ms: wall time of the decision (set by :meth:`Planner.plan`).
    """

    actions: np.ndarray
    paths: np.ndarray | None = None
    convergence: np.ndarray | None = None
    evaluations: int = 0
    utility: float | None = None
    plan_ms: float = 0.0
    extras: dict[str, Any] = field(default_factory=dict)


class PlanningError(RuntimeError):
    """A planner broke its contract (an infeasible action, or over budget)."""


class Planner:
    """Base class.  Subclasses set ``name`` and ``Params`` and implement :meth:`_plan`.

    Attributes:
        name: registry name.
        needs_truth: the planner sees ground truth (the oracle): a bound, never a contestant.
        Params: the pydantic schema of its ``[planners.<name>]`` table.
    """

    name: ClassVar[str] = ""
    needs_truth: ClassVar[bool] = False
    description: ClassVar[str] = ""
    Params: ClassVar[type[PlannerParams]] = PlannerParams
    plan_unread: ClassVar[dict[str, str]] = {}
    """:func:`swarmsearch.plan` arguments this planner does not read, each with the reason and
    the parameter to use instead; ``plan()`` refuses them rather than ignoring them."""

    @classmethod
    def unread_arguments(cls, params: PlannerParams) -> dict[str, str]:
        """:attr:`plan_unread` for these parameters (a planner may read an argument only under
        some of its parameters)."""
        return dict(cls.plan_unread)

    def __init__(
        self,
        model: SearchModel,
        params: Mapping[str, Any] | PlannerParams | None = None,
        planning: PlanningSpec | None = None,
        rng: np.random.Generator | None = None,
    ):
        self.model = model
        self.params = self.parse_params(params)
        self.planning = planning or PlanningSpec()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.decisions = 0

    @classmethod
    def parse_params(cls, params: Mapping[str, Any] | PlannerParams | None) -> PlannerParams:
        if isinstance(params, PlannerParams):
            return params
        try:
            return cls.Params.model_validate(dict(params or {}))
        except ValidationError as exc:
            problems = validation_problems(exc, prefix=f"planners.{cls.name}.")
            raise ScenarioError(f"planner {cls.name!r} parameters", problems) from None

    def reset(self) -> None:
        """Forget per-episode state (warm starts).  Called by the runner before an episode."""
        self.decisions = 0

    def plan_horizon(self) -> int:
        """Steps of the plans this planner makes: ``planning.horizon`` unless it has its own."""
        return int(self.planning.horizon)

    def plan(self, obs: Observation) -> Decision:
        """Plan the fleet's next moves: the one public method.  Validates and times ``_plan``."""
        t0 = time.perf_counter()
        dec = self._plan(obs)
        dec.plan_ms = (time.perf_counter() - t0) * 1e3
        where = f"planner {self.name!r} broke the planner contract at step {obs.step}"
        try:
            acts = np.asarray(dec.actions, dtype=np.int64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise PlanningError(f"{where}: actions are not integers ({exc})") from None
        n = self.model.n_uavs
        if acts.shape[0] != n:
            raise PlanningError(f"{where}: {acts.shape[0]} actions for {n} UAVs")
        bad = first_broken_nb(acts, np.asarray(obs.uav_alive), np.asarray(obs.feasible),
                              self.model.n_actions)
        if bad >= 0:  # the messages of the first live UAV whose action breaks the contract
            i = bad
            a = acts[i]
            if not (0 <= a < self.model.n_actions):
                raise PlanningError(
                    f"{where}: action {a} of UAV {i} out of range [0, {self.model.n_actions})"
                )
            if obs.feasible[i].any() and not obs.feasible[i, a]:
                raise PlanningError(
                    f"{where}: infeasible action {a} for UAV {i} (obs.feasible[{i}] allows "
                    f"{np.flatnonzero(obs.feasible[i]).tolist()})"
                )
        if dec.evaluations > self.planning.budget:
            raise PlanningError(
                f"{where}: {dec.evaluations} utility evaluations over the budget "
                f"{self.planning.budget}"
            )
        dec.actions = acts
        self.decisions += 1
        return dec

    def successors(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Where each action takes each UAV in one step: ([N, K, 2] positions km, [N, K]
        headings rad), the simulator's own kinematics (eq 15, or the grid moves) - a helper for
        planners that reason about the next cell (docs/plugins.md)."""
        from ..core import kinematics as kin

        m = self.model
        n, k = m.n_uavs, m.n_actions
        xy = np.broadcast_to(np.asarray(obs.uav_xy, dtype=float)[:, None, :], (n, k, 2))
        hd = np.broadcast_to(np.asarray(obs.uav_heading, dtype=float)[:, None], (n, k))
        step = np.broadcast_to(np.asarray(m.step_km, dtype=float).reshape(-1, 1), (n, k))
        acts = np.broadcast_to(np.arange(k)[None, :], (n, k))
        if m.grid:
            nxy, nh = kin.grid_step(xy, hd, acts, step, m.motion, m.allow_stay)
        else:
            nxy, nh = kin.step_pose(xy, hd, np.asarray(m.turns)[acts], step)
        return np.asarray(nxy, dtype=float), np.asarray(nh, dtype=float)

    def _plan(self, obs: Observation) -> Decision:  # pragma: no cover - abstract
        raise NotImplementedError


@njit(cache=True)
def first_broken_nb(acts, alive, feasible, k):
    """The first live UAV whose action is out of [0, k), or infeasible while some action is
    feasible for it; -1 when every action keeps the planner contract."""
    for i in range(acts.shape[0]):
        if not alive[i]:
            continue
        a = acts[i]
        if a < 0 or a >= k:
            return i
        if not feasible[i, a]:
            for b in range(feasible.shape[1]):
                if feasible[i, b]:
                    return i
    return -1


# The registry lives in :mod:`swarmsearch.planners.registry`; these names stay importable from
# here (``from swarmsearch.planners.base import register``), looked up on first use so that this
# module imports no planner and the registry module imports this one, not the reverse.
_REGISTRY_NAMES = frozenset({
    "REGISTRY", "register", "planner_names", "get_planner_class", "make_planner",
    "validate_planner_tables",
})

if TYPE_CHECKING:
    from .registry import (  # noqa: F401
        REGISTRY,
        get_planner_class,
        make_planner,
        planner_names,
        register,
        validate_planner_tables,
    )


def __getattr__(name: str) -> Any:
    if name in _REGISTRY_NAMES:
        from . import registry

        return getattr(registry, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
