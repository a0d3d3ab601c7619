"""The adapter both environments share: one :class:`Simulator` episode, seeded the CLI's way.

:class:`Session` owns the scenario, the options, the current simulator and the cached core
observation; it turns fleet actions into a simulator step and rewards.  It simulates nothing
itself: every state change is :meth:`Simulator.step`, every picture :meth:`Simulator.observe`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, load_scenario
from ..core import kinematics as kin
from ..core.model import SearchModel
from ..core.sim import Simulator, StepInfo
from ..core.state import Observation
from .observations import ObservationBuilder
from .options import EnvOptions
from .render import render_rgb
from .rewards import RewardContext, step_rewards


def resolve_scenario(scenario: str | Path | Scenario, max_steps: int | None) -> Scenario:
    """A validated scenario from a built-in name, a TOML path or a :class:`Scenario`, with
    ``max_steps`` applied as ``swarmsearch run --steps`` applies it."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if max_steps is not None and max_steps != sc.steps:
        sc = sc.with_updates(steps=int(max_steps))
    return sc


def refuse_own_beliefs(sc: Scenario, what: str) -> None:
    """ValueError for a part of the environments that needs one map (own beliefs give a map
    per UAV): the Gymnasium env's centralised controller and ``ParallelEnv.state()``."""
    if sc.own_beliefs:
        raise ValueError(
            f"{sc.name}: {what} is not supported under comms.belief = 'own' (a map per UAV: "
            "a centralised view would have to choose one UAV's map or invent a fleet map); use "
            "the PettingZoo env, whose agents each observe their own map, or set "
            "comms.belief = 'shared'")


def check_reset_args(seed: Any, options: Mapping[str, Any] | None) -> None:
    """Raise ValueError for a seed that is not an int >= 0 or a bad ``options["episode"]``."""
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
    ):
        raise ValueError(f"reset: seed must be an int >= 0 (got {seed!r})")
    ep = (options or {}).get("episode")
    if ep is not None and (isinstance(ep, bool) or not isinstance(ep, int | np.integer) or ep < 0):
        raise ValueError(f"reset options: episode must be an int >= 0 (got {ep!r})")


class Session:
    """One environment's simulator, seeding and reward bookkeeping.

    Args:
        scenario: built-in name, TOML path or :class:`Scenario`.
        options: validated environment options.

    Attributes:
        scenario: the scenario flown (``max_steps`` applied).
        sim: the current episode's simulator (None before the first reset).
        seed, episode: the current episode's identity: ``Simulator(scenario, seed, episode)``.
        resets: how many episodes were started (lets policies notice a new episode).
    """

    def __init__(self, scenario: str | Path | Scenario, options: EnvOptions):
        self.options = options
        self.scenario = resolve_scenario(scenario, options.max_steps)
        self.sim: Simulator | None = None
        self.seed: int | None = None
        self.episode = 0
        self.resets = 0
        self._obs: Observation | None = None
        self.model = SearchModel.from_scenario(self.scenario)
        self.builder = ObservationBuilder(self.model, self.scenario.steps)

    # ----------------------------------------------------------------- episodes
    def reset(
        self,
        seed: int | None,
        options: Mapping[str, Any] | None,
        entropy: np.random.Generator,
    ) -> None:
        """Start an episode.

        ``seed`` given: episode ``options["episode"]`` (default 0) of that root seed, i.e.
        ``swarmsearch run SCENARIO --seed seed``.  No seed: the next episode index under the
        current root seed (or ``options["episode"]``); before any seed was ever given, a root
        seed is drawn from ``entropy`` (the environment's own generator).
        """
        check_reset_args(seed, options)
        ep = (options or {}).get("episode")
        if seed is not None:
            self.seed = int(seed)
            self.episode = int(ep) if ep is not None else 0
        elif self.seed is None:
            self.seed = int(entropy.integers(0, 2**31 - 1))
            self.episode = int(ep) if ep is not None else 0
        else:
            self.episode = int(ep) if ep is not None else self.episode + 1
        self.sim = Simulator(self.scenario, self.seed, self.episode, record=self.options.record)
        self.builder.reset()
        self._obs = self.sim.observe()
        self.resets += 1

    def _require(self) -> Simulator:
        if self.sim is None:
            raise RuntimeError("call reset() before step() or observe")
        return self.sim

    # ----------------------------------------------------------------- queries
    def core_observation(self, with_truth: bool = False) -> Observation:
        """The simulator's observation of the current state (cached; with truth on demand).

        Under own beliefs it is UAV 0's (:meth:`Simulator.observe`); the agents' views are
        :meth:`agent_views`."""
        sim = self._require()
        if with_truth:
            return sim.observe(with_truth=True)
        assert self._obs is not None
        return self._obs

    def agent_views(self) -> np.ndarray:
        """[N, 15, nx, ny] float32: every agent's observation; under own beliefs each from its
        own UAV's belief (:meth:`ObservationBuilder.agents_own`)."""
        sim = self._require()
        if sim.own is not None:
            return self.builder.agents_own(sim)
        return self.builder.agents(self.core_observation())

    def action_masks(self) -> np.ndarray:
        """[N, K] int8: 1 on the actions the simulator takes as given.

        The feasible actions (inside the airspace and safe); where none is feasible, the one
        fallback action the simulator would fly instead.
        """
        sim = self._require()
        # under own beliefs the observation holds the others' feasible actions as UAV 0
        # believes them: the masks are the simulator's own
        feasible = sim.feasible() if sim.own is not None else self.core_observation().feasible
        mask = np.asarray(feasible).astype(np.int8)
        m = self.model
        for i in np.flatnonzero(~mask.any(axis=1)):
            a = kin.fallback_action(
                sim.uav_xy[i], sim.uav_heading[i], m.step_km[i], m.turns, m.airspace, m.motion,
                m.allow_stay,
            )
            mask[i, a] = 1
        return mask

    def render(self) -> np.ndarray:
        """[H, W, 3] uint8 frame of the current state (see :mod:`swarmsearch.env.render`)."""
        sim = self._require()
        threat = self.builder.threat_cells(self.core_observation())
        return render_rgb(sim, threat, self.options.render_scale, self.options.render_truth)

    @property
    def all_found(self) -> bool:
        return self._require().all_found

    @property
    def done(self) -> bool:
        return self._require().done

    # ----------------------------------------------------------------- the step
    def step(self, actions: np.ndarray) -> tuple[StepInfo, np.ndarray, np.ndarray]:
        """One simulator step with the fleet's actions ([N] indices into ``model.turns``).

        Infeasible actions are repaired by :meth:`Simulator.step` exactly as for planners.

        Under own beliefs each UAV's J_p is scored on its own decision-time map and mask
        (``value`` and ``regions`` of the :class:`RewardContext` are [N, C, nx, ny]).

        Returns:
            (the simulator's StepInfo, [N] rewards, [N] bool UAVs that were alive and acted).
        """
        sim = self._require()
        before = self.core_observation()
        regions: np.ndarray | None = None
        if sim.own is not None:
            own = sim.own
            value = own.tpm * own.search_mask  # a new array: the step moves the maps
            regions = own.regions.copy()
            acted = np.array(sim.uav_alive, dtype=bool)  # before: UAV 0's belief of the others
        else:
            # the search mask is updated in place by the step: score on a copy of the old one
            value = np.asarray(before.tpm) * np.asarray(before.search_mask)
            acted = np.array(before.uav_alive, dtype=bool)
        info = sim.step(actions)
        cells = sim.sensed_cells  # the step's footprints (of the UAVs alive before it)
        ctx = RewardContext(sim, before, value, cells, info, acted, self.options, regions)
        rewards = step_rewards(ctx)
        self._obs = sim.observe()
        return info, rewards, acted
