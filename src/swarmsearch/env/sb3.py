"""The vectorised env as a Stable-Baselines3 ``VecEnv``: E·A one-agent environments.

Parameter sharing the way SB3 does it with SuperSuit's ``pettingzoo_env_to_vec_env_v1``: every
agent of every episode is one entry of SB3's batch, ``j = k·A + i`` for agent i of env k, so one
policy flies every UAV.  Needs the optional ``train`` extra (``pip install -e .[train]``;
install PyTorch's CPU build first, docs/rl.md).

* ``reset()`` returns ``[E·A, 15, W, H]``; ``seed(s)`` (SB3's) makes the next reset fly root
  seed s + k in env k, the vector env's rule; without it, each env's next episode.
* ``step`` returns ``dones = terminated | truncated`` per agent, and each entry's info dict:
  ``TimeLimit.truncated``, ``action_mask``, and, where the episode ended (the env resets at
  once, SB3's convention), ``terminal_observation`` and ``episode_found`` (the targets the
  episode declared).  A UAV lost to a threat is done on that
  step; until its episode ends it stays in the batch with reward 0 and its alive plane 0.
* ``env_method("action_masks")`` gives each entry's mask (what sb3-contrib's ``MaskablePPO``
  asks for).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        "swarmsearch.env.sb3 needs the optional train extra: pip install 'swarmsearch[train]' "
        f"(missing: {exc.name})"
    ) from exc

from .vector import VectorSearchEnv


class SB3VecEnv(VecEnv):
    """A :class:`VectorSearchEnv` seen by Stable-Baselines3 as E·A one-agent environments.

    Args:
        scenario, num_envs, **kwargs: as for :class:`VectorSearchEnv` (``autoreset_mode`` is
            ``"same_step"``, SB3's convention).
    """

    def __init__(self, scenario: Any = "paper-s2", num_envs: int = 8, **kwargs: Any):
        if kwargs.get("autoreset_mode", "same_step") != "same_step":
            raise ValueError("SB3VecEnv resets in the same step (SB3's convention)")
        kwargs["autoreset_mode"] = "same_step"
        self.venv = VectorSearchEnv(scenario, num_envs, **kwargs)
        v = self.venv
        self.n_agents = v.num_agents
        super().__init__(num_envs * v.num_agents, v.single_agent_observation_space,
                         spaces.Discrete(v.model.n_actions))
        self._actions: np.ndarray | None = None
        self._masks = np.zeros((self.num_envs, v.model.n_actions), dtype=bool)

    def _flat(self, obs: np.ndarray) -> np.ndarray:
        return obs.reshape(self.num_envs, *obs.shape[2:])

    def reset(self) -> np.ndarray:
        s = self._seeds[0]
        obs, infos = self.venv.reset(seed=None if s is None else int(s))
        self._reset_seeds()
        self._reset_options()
        self._masks = infos["action_mask"].reshape(self.num_envs, -1).astype(bool)
        return self._flat(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.venv.num_envs, self.n_agents)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None, "step_async first"
        obs, rew, term, trunc, infos = self.venv.step(self._actions.astype(np.int64))
        self._actions = None
        n = self.num_envs
        dones = (term | trunc).reshape(n)
        masks = infos["action_mask"].reshape(n, -1)
        self._masks = masks.astype(bool)
        flat_trunc = (trunc & ~term).reshape(n)
        out: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(flat_trunc[j]), "action_mask": masks[j]}
            for j in range(n)
        ]
        ended = infos.get("_final_obs")
        a_n = self.n_agents
        flat_obs = self._flat(obs)
        for j in np.flatnonzero(dones).tolist():
            k, i = divmod(j, a_n)
            if ended is not None and ended[k]:
                out[j]["terminal_observation"] = infos["final_obs"][k][i]
                out[j]["episode_found"] = int(infos["final_info"]["found"][k])
            else:  # a UAV lost while its episode goes on
                out[j]["terminal_observation"] = flat_obs[j].copy()
        return flat_obs, rew.reshape(n).astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    # ----------------------------------------------------------------- SB3's attribute API
    def _indices(self, indices: Any) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self.venv, attr_name, None) if attr_name != "render_mode" else None
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(f"SB3VecEnv: cannot set {attr_name!r} on the agents of a vector env")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        if method_name == "action_masks":
            return [self._masks[j] for j in self._indices(indices)]
        raise AttributeError(f"SB3VecEnv has no per-agent method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """SB3's seeding: the next reset flies root seed ``seed + k`` in env k (None: each env's
        next episode; never global ``np.random``, which SB3's own ``seed(None)`` would draw)."""
        self._seeds = [None if seed is None else int(seed) + j for j in range(self.num_envs)]
        return self._seeds
