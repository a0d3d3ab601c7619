"""Planners as policies in the environments (experts, baselines), and policies as planners.

:class:`PlannerPolicy` asks a planner for the current simulator observation, built exactly as
:func:`swarmsearch.runner.run_episode` builds it (:func:`swarmsearch.runner.build_planner`: the
scenario's ``[planners.<name>]`` table, the planner's own random stream keyed by the episode's
seed, episode and the planner's name), so stepping an environment with its actions flies the
episode of ``swarmsearch run SCENARIO --planner NAME --seed N``; under own beliefs each UAV
plans on its own observation (:func:`swarmsearch.runner.decide_own`), as there.

:class:`RandomPolicy` draws uniformly among the actions the simulator takes as given (the action
masks), from a generator it owns.

:class:`PolicyPlanner` goes the other way: any callable that maps the PettingZoo env's per-agent
observation to an action becomes a planner, a contestant in ``sweep`` and ``report``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np

from ..core import kinematics as kin
from ..core.state import Observation
from ..planners import Decision, Planner, PlanningError, resolve
from ..runner import build_planner, decide_own, own_planners
from .observations import ObservationBuilder
from .session import Session


def _session(env: Any) -> Session:
    base = getattr(env, "unwrapped", env)
    sess = getattr(base, "session", None)
    if not isinstance(sess, Session):
        raise TypeError(f"{env!r} is not a swarmsearch environment (no .session)")
    return sess


def _is_parallel(env: Any) -> bool:
    return hasattr(getattr(env, "unwrapped", env), "possible_agents")


class PlannerPolicy:
    """A registered planner driving a swarmsearch environment.

    The planner is (re)built at the start of each episode from the environment's current seed
    and episode index, and asked once per simulator step (the decision is cached, so the AEC
    env's per-agent calls share it).  For the episode to equal ``run_episode`` the policy must be
    asked at every step of the episode.

    Args:
        name: registered planner name (:func:`swarmsearch.planners.planner_names`), or a
            ``module:Class`` / ``path/to/file.py:Class`` spec (docs/plugins.md).
        env: a :class:`SwarmSearchParallelEnv`, its AEC form, or a :class:`SearchEnv`
            (wrappers are looked through via ``.unwrapped``).
        overrides: planner parameters over the scenario's ``[planners.<name>]`` table.

    Example::

        env = swarmsearch.env.parallel_env("paper-s2")
        policy = swarmsearch.env.PlannerPolicy("greedy", env)
        obs, infos = env.reset(seed=3)
        while env.agents:
            obs, rew, term, trunc, infos = env.step(policy(obs))
    """

    def __init__(self, name: str, env: Any, overrides: Mapping[str, Any] | None = None):
        self.name = resolve(name)  # a spec is loaded here: unknown or broken -> ScenarioError
        self.env = env
        self.overrides = dict(overrides or {})
        self._session = _session(env)
        self._parallel = _is_parallel(env)
        self.planner: Planner | None = None
        self._built_for = -1
        self._decided_at: tuple[int, int] | None = None
        self._decision: Decision | None = None
        self._fleet: list[Planner] = []

    def _sync(self) -> None:
        sess = self._session
        if sess.sim is None:
            raise RuntimeError("reset the environment before asking the policy")
        if self._built_for != sess.resets:
            assert sess.seed is not None
            self.planner = build_planner(
                sess.scenario, self.name, sess.seed, sess.episode, self.overrides, sess.sim
            )
            self._fleet = own_planners(sess.sim, self.planner)
            self._built_for = sess.resets
            self._decided_at = None

    def decision(self) -> Decision:
        """The planner's :class:`Decision` for the current state (planned once per step)."""
        self._sync()
        sess = self._session
        assert sess.sim is not None and self.planner is not None
        key = (sess.resets, sess.sim.t)
        if self._decided_at != key:
            if self._fleet:  # own beliefs: each UAV plans on its own map, as run_episode does
                self._decision = decide_own(sess.sim, self._fleet, sess.sim.t)
            else:
                obs = sess.core_observation(with_truth=self.planner.needs_truth)
                self._decision = self.planner.plan(obs)
            self._decided_at = key
        assert self._decision is not None
        return self._decision

    def actions(self) -> np.ndarray:
        """[N] int64 fleet actions for the current state."""
        return np.asarray(self.decision().actions, dtype=np.int64).copy()

    def action(self, agent: str) -> int:
        """The action of one agent (``"uav_i"``) for the current state (AEC use)."""
        return int(self.actions()[int(agent.rsplit("_", 1)[1])])

    def __call__(self, observations: Any = None) -> dict[str, int] | np.ndarray:
        """Actions for the current state: ``{agent: action}`` for the live agents of a
        PettingZoo env, the [N] array for the Gymnasium env.  ``observations`` is not read
        (the planner plans from the simulator's observation)."""
        acts = self.actions()
        if self._parallel:
            agents = getattr(self.env, "agents", None) or []
            return {a: int(acts[int(a.rsplit("_", 1)[1])]) for a in agents}
        return acts


class RandomPolicy:
    """Uniform random choice among the actions the simulator takes as given (a floor).

    Args:
        env: a swarmsearch environment (see :class:`PlannerPolicy`).
        seed: seed of the policy's own generator.
    """

    def __init__(self, env: Any, seed: int = 0):
        self.env = env
        self._session = _session(env)
        self._parallel = _is_parallel(env)
        self.rng = np.random.default_rng(seed)

    def actions(self) -> np.ndarray:
        """[N] int64 fleet actions for the current state."""
        masks = self._session.action_masks()
        out = np.empty(masks.shape[0], dtype=np.int64)
        for i, row in enumerate(masks):
            ok = np.flatnonzero(row)
            out[i] = ok[self.rng.integers(ok.size)]
        return out

    def __call__(self, observations: Any = None) -> dict[str, int] | np.ndarray:
        acts = self.actions()
        if self._parallel:
            agents = getattr(self.env, "agents", None) or []
            return {a: int(acts[int(a.rsplit("_", 1)[1])]) for a in agents}
        return acts


class PolicyPlanner(Planner):
    """A policy of the RL environments as a contestant: a planner that asks a policy.

    The policy maps one UAV's observation of the PettingZoo env (the ``[15, nx, ny]`` float32
    planes of :mod:`swarmsearch.env.observations`, built by the same
    :class:`~swarmsearch.env.observations.ObservationBuilder` from the same core
    :class:`~swarmsearch.core.state.Observation`) to an action index.  An action the simulator
    would not take as given is replaced as :meth:`Simulator.step` replaces it in the env (the
    nearest feasible one), so the planner flies the env's episode: a policy trained in
    ``parallel_env(SCENARIO)`` then plays, in ``sweep`` and ``report``, the same episodes as
    every planner (same seeds, common random numbers, the same paired tests).

    Make one with :meth:`wrap`, at module level so that sweep workers can import it::

        # my_policies.py
        import swarmsearch.env as se
        Straight = se.PolicyPlanner.wrap(lambda obs: 1, name="straight")

    then ``swarmsearch sweep paper-s2 -p my_policies:Straight,greedy ...`` (or declare it as an
    entry point, docs/plugins.md).  Or subclass it: set ``name`` and override
    :meth:`make_policy` (built once per episode: cache a loaded network yourself), or
    :meth:`act` for a policy that takes the whole fleet at once or draws from ``self.rng``.

    Class attributes:
        policy: ``f(observation) -> action`` (or ``f(observation, action_mask)`` when
            ``masked``); used by the default :meth:`make_policy`.
        masked: also pass the agent's action mask (``infos[agent]["action_mask"]`` of the env).

    ``decision.extras["repaired"]`` counts the actions replaced at each step.
    """

    description = "an RL policy of the PettingZoo env as a contestant"
    policy: ClassVar[Callable[..., Any] | None] = None
    masked: ClassVar[bool] = False

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.builder = ObservationBuilder(self.model, self.model.steps)
        self._policy: Callable[..., Any] | None = None

    @classmethod
    def wrap(cls, policy: Callable[..., Any], name: str, description: str = "",
             masked: bool = False) -> type[PolicyPlanner]:
        """A PolicyPlanner class named ``name`` that asks ``policy`` (see the class doc)."""
        if not callable(policy):
            raise TypeError(f"policy must be callable, got {policy!r}")
        module = getattr(policy, "__module__", None) or __name__
        attrs = {
            "name": name,
            "description": description or cls.description,
            "policy": staticmethod(policy),
            "masked": bool(masked),
            "__module__": module,
            "__qualname__": f"PolicyPlanner[{name}]",
        }
        return type(f"PolicyPlanner_{name}", (cls,), attrs)

    def make_policy(self) -> Callable[..., Any]:
        """The callable asked for actions (default: the class's ``policy``)."""
        pol = type(self).policy
        if pol is None:
            raise PlanningError(f"planner {self.name!r}: a PolicyPlanner needs a policy (set "
                                "`policy`, override make_policy, or use PolicyPlanner.wrap)")
        return pol

    def reset(self) -> None:
        super().reset()
        self.builder.reset()
        reset = getattr(self._policy, "reset", None)
        if callable(reset):
            reset()

    def action_masks(self, obs: Observation) -> np.ndarray:
        """[N, K] int8, the env's action masks (:meth:`Session.action_masks`)."""
        m = self.model
        mask = np.asarray(obs.feasible).astype(np.int8)
        for i in np.flatnonzero(~mask.any(axis=1)):
            a = kin.fallback_action(
                np.asarray(obs.uav_xy)[i], float(np.asarray(obs.uav_heading)[i]),
                m.step_km[i], m.turns, m.airspace, m.motion, m.allow_stay,
            )
            mask[i, a] = 1
        return mask

    def act(self, observations: np.ndarray, masks: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """[N] actions from [N, 15, nx, ny] observations and [N, K] masks; UAVs not ``alive``
        are not asked (the env has no agent for them)."""
        if self._policy is None:
            self._policy = self.make_policy()
        pol = self._policy
        out = np.zeros(len(alive), dtype=np.int64)
        for i in np.flatnonzero(alive):
            a = pol(observations[i], masks[i]) if self.masked else pol(observations[i])
            try:
                out[i] = int(np.asarray(a).reshape(()))
            except (TypeError, ValueError):
                raise PlanningError(f"planner {self.name!r}: the policy returned {a!r} for "
                                    f"UAV {i}, not one action index") from None
        return out

    def _plan(self, obs: Observation) -> Decision:
        alive = np.asarray(obs.uav_alive, dtype=bool)
        acts = self.act(self.builder.agents(obs), self.action_masks(obs), alive)
        acts = np.asarray(acts, dtype=np.int64).reshape(-1)
        feas = np.asarray(obs.feasible)
        repaired = 0
        for i in np.flatnonzero(alive):
            a = acts[i]
            if 0 <= a < self.model.n_actions and feas[i].any() and not feas[i, a]:
                ok = np.flatnonzero(feas[i])  # as Simulator.step repairs it in the env
                acts[i] = ok[np.argmin(np.abs(ok - a))]
                repaired += 1
        return Decision(actions=acts, evaluations=0, extras={"repaired": repaired})
