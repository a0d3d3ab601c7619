"""swarmsearch as a single-agent Gymnasium env: one controller for the whole fleet.

``gymnasium.make("swarmsearch/Search-v0", scenario="paper-s2", max_steps=50)``.  The action is
``MultiDiscrete([K] * N)``, one heading change index per UAV; the observation is the centralised
float32 ``Box(0, 1, (8 + 6N, nx, ny))`` of :mod:`swarmsearch.env.observations`; the reward is the
fleet's total of the per-UAV rewards (:mod:`swarmsearch.env.rewards`).  The episode terminates
when every target is found or every UAV is lost, and is truncated at the scenario's ``steps``.
A scenario with ``[comms] belief = "own"`` (a map per UAV) is refused with a ValueError: use
the PettingZoo env, whose agents each observe their own map.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..config import Scenario
from ..core.sim import Simulator
from .observations import state_channels
from .options import RENDER_MODES, parse_options
from .session import Session, check_reset_args, refuse_own_beliefs


class SearchEnv(gym.Env):
    """Centralised control of the whole fleet over the same Simulator as the PettingZoo env.

    Args:
        scenario: built-in name, TOML path or :class:`Scenario`.
        render_mode: ``None`` or ``"rgb_array"``.
        **options: see :class:`swarmsearch.env.options.EnvOptions`.

    Attributes:
        session: the shared adapter; ``session.sim`` is the current :class:`Simulator`.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper-s2",
        render_mode: str | None = None,
        **options: Any,
    ):
        if render_mode is not None:
            options["render_mode"] = render_mode
        self.options = parse_options(options)
        self.session = Session(scenario, self.options)
        refuse_own_beliefs(self.session.scenario, "the Gymnasium env (one controller, one map)")
        self.render_mode = self.options.render_mode
        m = self.session.model
        self.action_space = spaces.MultiDiscrete(np.full(m.n_uavs, m.n_actions, dtype=np.int64))
        self.observation_space = spaces.Box(
            0.0, 1.0, (state_channels(m.n_uavs), m.nx, m.ny), dtype=np.float32
        )

    @property
    def scenario(self) -> Scenario:
        return self.session.scenario

    @property
    def sim(self) -> Simulator | None:
        """The current episode's :class:`~swarmsearch.core.sim.Simulator`."""
        return self.session.sim

    def _info(self) -> dict[str, Any]:
        sim = self.session.sim
        assert sim is not None
        masks = self.session.action_masks()
        masks[~np.asarray(sim.uav_alive)] = 1
        return {
            "action_mask": tuple(masks[i].copy() for i in range(masks.shape[0])),
            "step": int(sim.t),
            "found": int(sim.n_found),
            "false_contacts": int(sim.false_contacts),
            "alive": np.asarray(sim.uav_alive, dtype=bool).copy(),
        }

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: ``reset(seed=N)`` is ``swarmsearch run SCENARIO --seed N``.

        Args:
            seed: root seed; None continues with the next episode index under the last one.
            options: ``{"episode": e}`` picks episode ``e`` of the root seed; other keys are
                ignored.
        """
        check_reset_args(seed, options)
        super().reset(seed=None if seed is None else int(seed))
        self.session.reset(seed, options, self.np_random)
        return self.session.builder.state(self.session.core_observation()), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance the fleet one step with ``action`` ([N] heading change indices)."""
        sess = self.session
        sim = sess.sim
        if sim is None:
            raise RuntimeError("call reset() before step()")
        if sim.done or sim.all_found or not sim.uav_alive.any():
            raise RuntimeError("the episode is over: call reset()")
        m = sess.model
        acts = np.asarray(action)
        if (
            acts.shape != (m.n_uavs,)
            or not np.issubdtype(acts.dtype, np.integer)
            or (acts < 0).any()
            or (acts >= m.n_actions).any()
        ):
            raise ValueError(
                f"action must be {m.n_uavs} integers in [0, {m.n_actions}), got {action!r}"
            )
        _, rewards, _ = sess.step(acts.astype(np.int64))
        reward = float(rewards[0]) if self.options.team_reward else float(rewards.sum())
        terminated = bool(sim.all_found or not sim.uav_alive.any())
        truncated = bool(sim.done and not terminated)
        obs = sess.builder.state(sess.core_observation())
        return obs, reward, terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """An RGB frame [H, W, 3] uint8 of the current state (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        return self.session.render()
