"""swarmsearch as a PettingZoo ``ParallelEnv``: one agent per UAV, over the same Simulator.

Agents are ``uav_0 … uav_{N-1}``.  Each acts with ``Discrete(K)``, an index into the model's
discrete heading changes (``model.turns``, ascending, ``K = fleet.turn_choices``; with a grid
``fleet.motion`` K = D + 1 turns of 360°/D, whose action 0 duplicates the reverse and is masked,
unless ``fleet.allow_stay``, where action 0 is the stay: hover and sense the cell again), and
observes a float32 ``Box(0, 1, (15, nx, ny))`` (layout in :mod:`swarmsearch.env.observations`).
An infeasible action is repaired exactly as :meth:`Simulator.step` repairs it; the actions it
takes as given are ``infos[agent]["action_mask"]``.  A UAV lost to a threat is terminated (and
leaves ``agents``); all agents terminate when every target is found; all are truncated at the
scenario's ``steps`` (or ``max_steps``).

Under own beliefs (``[comms] belief = "own"``) agent ``uav_i`` observes UAV i's own map, mask,
regions and threats and the others where it last heard them (:mod:`.observations`); the
rewards keep the fleet's definitions (:mod:`.rewards`); :meth:`state` is refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from ..config import Scenario
from ..core.sim import Simulator
from .observations import AGENT_CHANNELS, state_channels
from .options import RENDER_MODES, parse_options
from .session import Session, check_reset_args, refuse_own_beliefs


def agent_name(i: int) -> str:
    """PettingZoo name of UAV ``i``."""
    return f"uav_{i}"


class SwarmSearchParallelEnv(ParallelEnv):
    """Cooperative multi-UAV search, one PettingZoo agent per UAV.

    Args:
        scenario: built-in name (``"paper-s2"``), TOML path or :class:`Scenario`.
        **options: see :class:`swarmsearch.env.options.EnvOptions` (``max_steps``, ``reward``,
            ``found_bonus``, ``render_mode``, …).

    Attributes:
        session: the shared adapter; ``session.sim`` is the current :class:`Simulator`.
    """

    metadata = {
        "name": "swarmsearch_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, scenario: str | Path | Scenario = "paper-s2", **options: Any):
        self.options = parse_options(options)
        self.session = Session(scenario, self.options)
        self.render_mode = self.options.render_mode
        m = self.session.model
        self.possible_agents = [agent_name(i) for i in range(m.n_uavs)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        box = (AGENT_CHANNELS, m.nx, m.ny)
        self.observation_spaces = {
            a: spaces.Box(0.0, 1.0, box, dtype=np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(m.n_actions) for a in self.possible_agents}
        self.state_space = spaces.Box(
            0.0, 1.0, (state_channels(m.n_uavs), m.nx, m.ny), dtype=np.float32
        )
        self.np_random, _ = seeding.np_random(None)

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object on every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """The agent's action space (the same object on every call, so seeding it sticks)."""
        return self.action_spaces[agent]

    @property
    def scenario(self) -> Scenario:
        return self.session.scenario

    @property
    def sim(self) -> Simulator | None:
        """The current episode's :class:`~swarmsearch.core.sim.Simulator`."""
        return self.session.sim

    # ----------------------------------------------------------------- helpers
    def _observations(self, names: list[str]) -> dict[str, np.ndarray]:
        views = self.session.agent_views()
        return {a: views[self._index[a]] for a in names}

    def _infos(self, names: list[str]) -> dict[str, dict[str, Any]]:
        sim = self.session.sim
        assert sim is not None
        masks = self.session.action_masks()
        step, found, false = int(sim.t), int(sim.n_found), int(sim.false_contacts)
        alive = sim.uav_alive.tolist()
        return {
            a: {
                "action_mask": masks[self._index[a]].copy(),
                "step": step,
                "found": found,
                "false_contacts": false,
                "alive": bool(alive[self._index[a]]),
            }
            for a in names
        }

    # ----------------------------------------------------------------- API
    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode: ``reset(seed=N)`` is ``swarmsearch run SCENARIO --seed N``.

        Args:
            seed: root seed; None continues with the next episode index under the last one.
            options: ``{"episode": e}`` picks episode ``e`` of the root seed (a sweep's
                episode); other keys are ignored.
        """
        check_reset_args(seed, options)
        if seed is not None:
            self.np_random, _ = seeding.np_random(int(seed))
        self.session.reset(seed, options, self.np_random)
        self.agents = list(self.possible_agents)
        return self._observations(self.agents), self._infos(self.agents)

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]
    ]:
        """Advance every UAV one step.

        Args:
            actions: ``{agent: action}`` for every agent in ``self.agents`` (entries for agents
                that are gone are ignored).

        Raises:
            ValueError: an agent in ``self.agents`` has no action, or an action is out of range.
        """
        sess = self.session
        sim = sess.sim
        if sim is None or not self.agents:
            raise RuntimeError("the episode is over (or was never started): call reset()")
        m = sess.model
        acts = np.full(m.n_uavs, m.straight_action, dtype=np.int64)
        for a in self.agents:
            if a not in actions or actions[a] is None:
                raise ValueError(f"no action for live agent {a!r}")
            acts[self._index[a]] = _as_action(actions[a], m.n_actions, a)
        live = list(self.agents)
        _, rewards, _ = sess.step(acts)
        all_found = sim.all_found
        truncate = sim.done and not all_found
        alive = np.asarray(sim.uav_alive)
        terminations = {a: bool(all_found or not alive[self._index[a]]) for a in live}
        truncations = {a: bool(truncate and not terminations[a]) for a in live}
        rew = {a: float(rewards[self._index[a]]) for a in live}
        observations = self._observations(live)
        infos = self._infos(live)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rew, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The centralised observation (the Gymnasium env's), ``state_space``.

        Raises:
            ValueError: under own beliefs (a map per UAV: no one map to show).
        """
        refuse_own_beliefs(self.session.scenario, "ParallelEnv.state() (the centralised view)")
        return self.session.builder.state(self.session.core_observation())

    def render(self) -> np.ndarray | None:
        """An RGB frame [H, W, 3] uint8 of the current state (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        return self.session.render()

    def close(self) -> None:
        """Nothing to release (no windows, no files)."""


def _as_action(a: Any, k: int, who: str) -> int:
    if isinstance(a, int | np.integer) and not isinstance(a, bool | np.bool_):
        v = int(a)
    else:
        arr = np.asarray(a)
        if arr.size != 1 or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"action of {who!r} must be one integer in [0, {k}), got {a!r}")
        v = int(arr.reshape(-1)[0])
    if not 0 <= v < k:
        raise ValueError(f"action of {who!r} must be in [0, {k}), got {v}")
    return v


def parallel_env(
    scenario: str | Path | Scenario = "paper-s2", **options: Any
) -> SwarmSearchParallelEnv:
    """The PettingZoo ``ParallelEnv`` of a scenario (see :class:`SwarmSearchParallelEnv`)."""
    return SwarmSearchParallelEnv(scenario, **options)


def aec_env(scenario: str | Path | Scenario = "paper-s2", **options: Any):
    """The same environment as a PettingZoo AEC env (``parallel_to_aec``): agents act in turn,
    the simulator steps once every live agent has acted."""
    return parallel_to_aec(parallel_env(scenario, **options))


raw_env = aec_env
