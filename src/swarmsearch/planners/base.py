"""One planner interface, one public method, one hook; and the registry of planners.

A planner is built once per episode from the static :class:`~swarmsearch.core.model.SearchModel`,
its validated parameters, the shared planning settings (horizon H and evaluation budget) and its
own random generator.  :meth:`Planner.plan` validates and times; subclasses implement only
:meth:`Planner._plan`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from ..config import (
    PlanningSpec,
    Scenario,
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
        acts = np.asarray(dec.actions, dtype=np.int64).reshape(-1)
        n = self.model.n_uavs
        if acts.shape[0] != n:
            raise PlanningError(f"{self.name}: {acts.shape[0]} actions for {n} UAVs")
        alive = np.asarray(obs.uav_alive)
        for i in range(n):
            if not alive[i]:
                continue
            a = acts[i]
            if not (0 <= a < self.model.n_actions):
                raise PlanningError(f"{self.name}: action {a} of UAV {i} out of range")
            if obs.feasible[i].any() and not obs.feasible[i, a]:
                raise PlanningError(f"{self.name}: infeasible action {a} for UAV {i}")
        if dec.evaluations > self.planning.budget:
            raise PlanningError(
                f"{self.name}: {dec.evaluations} evaluations over the budget {self.planning.budget}"
            )
        dec.actions = acts
        self.decisions += 1
        return dec

    def _plan(self, obs: Observation) -> Decision:  # pragma: no cover - abstract
        raise NotImplementedError


REGISTRY: dict[str, type[Planner]] = {}


def register(cls: type[Planner]) -> type[Planner]:
    """Class decorator: add a planner to the registry under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    REGISTRY[cls.name] = cls
    return cls


def planner_names() -> list[str]:
    _load_builtin()
    return sorted(REGISTRY)


def get_planner_class(name: str) -> type[Planner]:
    _load_builtin()
    try:
        return REGISTRY[name]
    except KeyError:
        raise ScenarioError(
            "planner", [("planner", name, f"unknown planner; registered: {sorted(REGISTRY)}")]
        ) from None


def make_planner(
    name: str,
    scenario: Scenario,
    model: SearchModel,
    rng: np.random.Generator,
    overrides: Mapping[str, Any] | None = None,
) -> Planner:
    """Build a registered planner from the scenario's ``[planners.<name>]`` table + overrides."""
    cls = get_planner_class(name)
    params = dict(scenario.planners.get(name, {}))
    params.update(overrides or {})
    return cls(model, params, scenario.planning, rng)


def validate_planner_tables(scenario: Scenario) -> None:
    """Check every ``[planners.X]`` table of a scenario: X registered, parameters valid."""
    problems: list[tuple[str, Any, str]] = []
    _load_builtin()
    for name, table in scenario.planners.items():
        if name not in REGISTRY:
            problems.append(
                (f"planners.{name}", table, f"unknown planner; registered: {sorted(REGISTRY)}")
            )
            continue
        try:
            REGISTRY[name].parse_params(table)
        except ScenarioError as exc:
            problems.extend(exc.problems)
    if problems:
        raise ScenarioError(scenario.name, problems)


def _load_builtin() -> None:
    """Import the modules that register the built-in planners (each module registers its own)."""
    from . import aco, beam, bee_colony, classical, lookahead, pso  # noqa: F401
