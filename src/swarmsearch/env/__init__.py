"""swarmsearch as standard RL environments (the optional ``rl`` extra: gymnasium, pettingzoo).

A thin adapter over :class:`swarmsearch.core.sim.Simulator`: nothing is simulated twice, and
``reset(seed=N)`` flies the episode of ``swarmsearch run SCENARIO --seed N``.

* :func:`parallel_env` — PettingZoo ``ParallelEnv``, one agent per UAV (``uav_0`` …).
* :func:`aec_env` (alias :func:`raw_env`) — the same as a PettingZoo AEC env.
* :class:`SearchEnv` — Gymnasium single-agent env for centralised control, registered as
  ``"swarmsearch/Search-v0"`` when this package is imported.
* :class:`PlannerPolicy` — any registered planner as a policy; :class:`RandomPolicy`.
* :class:`PolicyPlanner` — any policy of the env as a planner (a contestant in sweeps).
* :class:`VectorSearchEnv` — E episodes stepped per call, observations ``[E, A, ...]`` built in
  one compiled call (full view or an egocentric window, float32 or uint8), Gymnasium's
  ``VectorEnv`` API with an agent axis; :class:`swarmsearch.env.sb3.SB3VecEnv` (the ``train``
  extra) shows it to Stable-Baselines3 as E·A one-agent environments.
* :func:`episode_trace` — the ``swarmsearch run`` trace of an env episode (``record=True``),
  for :mod:`swarmsearch.viz`.

See docs/rl.md.
"""

from __future__ import annotations

try:
    import gymnasium
    import pettingzoo  # noqa: F401
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        "swarmsearch.env needs the optional RL extra: pip install 'swarmsearch[rl]' "
        f"(missing: {exc.name})"
    ) from exc

from .observations import AGENT_CHANNELS, CHANNEL_NAMES, ObservationBuilder, state_channels
from .options import EnvOptions, parse_options
from .parallel import SwarmSearchParallelEnv, aec_env, agent_name, parallel_env, raw_env
from .policy import PlannerPolicy, PolicyPlanner, RandomPolicy
from .render import episode_trace
from .rewards import RewardContext, contact_shares, expected_revenue, rule_weighted
from .session import Session
from .single import SearchEnv
from .vector import VectorSearchEnv

ENV_ID = "swarmsearch/Search-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="swarmsearch.env.single:SearchEnv")

__all__ = [
    "AGENT_CHANNELS",
    "CHANNEL_NAMES",
    "ENV_ID",
    "EnvOptions",
    "ObservationBuilder",
    "PlannerPolicy",
    "PolicyPlanner",
    "RandomPolicy",
    "RewardContext",
    "SearchEnv",
    "Session",
    "SwarmSearchParallelEnv",
    "VectorSearchEnv",
    "aec_env",
    "agent_name",
    "contact_shares",
    "episode_trace",
    "expected_revenue",
    "parallel_env",
    "parse_options",
    "raw_env",
    "rule_weighted",
    "state_channels",
]
