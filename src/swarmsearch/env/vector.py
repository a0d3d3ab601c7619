"""A vectorised environment: E episodes stepped per call, every agent's observation in one
compiled call.

:class:`VectorSearchEnv` follows Gymnasium's ``VectorEnv`` API with an agent axis:
``reset(seed=s)`` returns observations ``[E, A, 15, W, H]``; ``step(actions [E, A])`` returns
``(obs, rewards [E, A], terminated [E, A], truncated [E, A], infos)``.  Environment k is one
:class:`~swarmsearch.env.session.Session` (its seeding, its :class:`Simulator`): a reset with seed
s flies episode 0 of root seed ``s + k``, the episode of ``swarmsearch run SCENARIO --seed s+k``
and of the PettingZoo env's ``reset(seed=s + k)``, and each auto-reset moves env k to the next
episode of its root seed, as the single env's unseeded ``reset()`` does.  The physics and the
association rules are :meth:`Simulator.step`'s (one compiled call per environment and step; the
rules in Python, when a contact is declared); the rewards are the single env's (eq 17's J_p
gathered for all environments at once, the event bonuses by
:func:`~swarmsearch.env.rewards.step_events` on the rare steps with a contact or a loss); the
observations of all environments and agents are one call of
:func:`~swarmsearch.env.vector_nb.fill_views_nb`.

Observations (``observation=``):

* ``"full"``: the PettingZoo env's 15 planes over the whole grid, ``[15, nx, ny]`` per agent;
* ``"window"``: the same 15 planes over an egocentric ``window`` × ``window`` square (odd, 11 by
  default) centred on the agent's cell: plane ``[c, u, w]`` is the full view's
  ``[c, cx - r + u, cy - r + w]`` with r = (window - 1) / 2; outside the area, planes 0-8 are 0
  and planes 9-14 (the agent's scalars) keep their value.

``dtype="uint8"`` stores ``round(255 · v)`` (half up) of each float32 value v ∈ [0, 1]: the
error is at most 1/510, and probabilities below 1/510 read 0 (a map's background cells).

:class:`SB3VecEnv` presents the agents as Stable-Baselines3's flat batch of E·A one-agent
environments (the shape SuperSuit's ``pettingzoo_env_to_vec_env_v1`` gives), for PPO with
parameter sharing.

With ``workers=W > 1`` the environments are split into W contiguous blocks, each stepped by a
worker process of its own (the Python loop over the simulators holds the GIL, so threads would
not use the second core); the observations come back through shared memory.  The episodes,
observations and rewards are those of ``workers=1`` (tested).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Mapping, Sequence
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numba.typed import List

from ..config import Scenario
from ..core import kinematics as kin
from ..core.sim import SimBatch
from .observations import AGENT_CHANNELS
from .options import EnvOptions, parse_options
from .rewards import step_events
from .session import Session, check_reset_args, resolve_scenario
from .vector_nb import fill_views_nb, gather_nb, gather_poses_nb, jp_rewards_nb

OBSERVATIONS = ("full", "window")
DTYPES = ("float32", "uint8")
AUTORESET_MODES = ("next_step", "same_step")


def _check_seeds(seed: Any, n: int) -> list[int] | None:
    """None, or the n root seeds of a reset: an int s gives s, s+1, ..., a sequence one each."""
    if seed is None:
        return None
    if isinstance(seed, Sequence) and not isinstance(seed, str | bytes):
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"reset: {len(seeds)} seeds for {n} environments")
        for s in seeds:
            check_reset_args(s, None)
        return [int(s) for s in seeds]
    check_reset_args(seed, None)
    return [int(seed) + k for k in range(n)]


class VectorSearchEnv(VectorEnv):
    """E episodes of one scenario, every UAV an agent, stepped together.

    Args:
        scenario: built-in name, TOML path or :class:`Scenario` (shared belief only).
        num_envs: E, the number of episodes stepped per call.
        observation: ``"full"`` (15 planes over the grid) or ``"window"`` (an egocentric square).
        window: the window's side in cells (odd, ≥ 1), with ``observation="window"``.
        dtype: ``"float32"`` or ``"uint8"`` (``round(255 · v)``).
        autoreset_mode: ``"next_step"`` (Gymnasium's default: the step after an episode ends
            resets that environment, ignores its actions and returns its first observation with
            reward 0) or ``"same_step"`` (the step that ends it resets it at once and returns the
            new episode's observation, the last one in ``infos["final_obs"]``, as SB3 expects).
        copy: return new observation arrays each call (default); ``False`` returns one of two
            buffers that alternate: a call's observations stay valid through the next call
            and are overwritten by the one after (what SB3's rollout loop needs; no copy).
        workers: processes stepping the environments (1: this process), each owning a
            contiguous block of them.
        start_method: how the workers start (``multiprocessing``'s: ``"fork"``,
            ``"forkserver"``, ``"spawn"``; None: the platform's default, as Gymnasium's
            ``AsyncVectorEnv``).  ``"fork"`` starts in well under a second with the compiled
            kernels loaded; ``"spawn"`` imports and loads them again in each worker.
        **options: the single env's options (:class:`~swarmsearch.env.options.EnvOptions`);
            ``render_mode`` is not offered.

    Attributes:
        sessions: one :class:`Session` per environment (``workers=1``); ``sessions[k].sim`` is
            env k's :class:`Simulator`.
        num_agents: A, the UAVs of the scenario.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper-s2",
        num_envs: int = 8,
        *,
        observation: str = "full",
        window: int = 11,
        dtype: str = "float32",
        autoreset_mode: str = "next_step",
        copy: bool = True,
        workers: int = 1,
        start_method: str | None = None,
        _out: np.ndarray | None = None,
        **options: Any,
    ):
        self.options: EnvOptions = parse_options(options)
        if self.options.render_mode is not None:
            raise ValueError("the vectorised env does not render: use the PettingZoo env")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1 (got {num_envs!r})")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS} (got {observation!r})")
        if isinstance(window, bool) or not isinstance(window, int) or window < 1 \
                or window % 2 == 0:
            raise ValueError(f"window must be an odd int >= 1 (got {window!r})")
        if dtype not in DTYPES:
            raise ValueError(f"dtype must be one of {DTYPES} (got {dtype!r})")
        if autoreset_mode not in AUTORESET_MODES:
            raise ValueError(
                f"autoreset_mode must be one of {AUTORESET_MODES} (got {autoreset_mode!r})")
        if isinstance(workers, bool) or not isinstance(workers, int) or not \
                1 <= workers <= num_envs:
            raise ValueError(f"workers must be an int in [1, num_envs] (got {workers!r})")
        if callable(self.options.reward) or self.options.rule_weights:
            raise ValueError(
                "the vectorised env offers the built-in rewards ('jp', 'sparse') without "
                "rule_weights; use the PettingZoo env for a callable reward or rule_weights")
        self.scenario = resolve_scenario(scenario, self.options.max_steps)
        if self.scenario.own_beliefs:
            raise ValueError(
                f"{self.scenario.name}: the vectorised env flies the shared belief only "
                "(comms.belief = 'own' gives a map per UAV): use the PettingZoo env")
        self.num_envs = num_envs
        self.observation = observation
        self.window = window
        self.dtype = dtype
        self.autoreset_mode = (AutoresetMode.NEXT_STEP if autoreset_mode == "next_step"
                               else AutoresetMode.SAME_STEP)
        self.metadata = {"autoreset_mode": self.autoreset_mode}
        self.copy = copy
        self.workers = workers
        self.render_mode = None
        self._spec = {"observation": observation, "window": window, "dtype": dtype,
                      "autoreset_mode": autoreset_mode, **options}
        self.sessions: list[Session] = []
        self._pool: _WorkerPool | None = None
        self.np_random, _ = seeding.np_random(None)
        self._seeded = False

        sc = self.scenario
        first = Session(sc, self.options)
        m = self.model = first.model
        e, a = num_envs, m.n_uavs
        self.num_agents = a
        radius = -1 if observation == "full" else (window - 1) // 2
        self._radius = radius
        side = (m.nx, m.ny) if radius < 0 else (window, window)
        self.obs_shape = (AGENT_CHANNELS, *side)
        np_dtype = np.float32 if dtype == "float32" else np.uint8
        high = 1.0 if dtype == "float32" else 255
        self.single_agent_observation_space = spaces.Box(0, high, self.obs_shape, dtype=np_dtype)
        """One agent's observation (what a shared policy sees)."""
        self.single_observation_space = spaces.Box(0, high, (a, *self.obs_shape), dtype=np_dtype)
        self.single_action_space = spaces.MultiDiscrete(np.full(a, m.n_actions, dtype=np.int64))
        self.observation_space = spaces.Box(0, high, (e, a, *self.obs_shape), dtype=np_dtype)
        self.action_space = spaces.MultiDiscrete(np.full((e, a), m.n_actions, dtype=np.int64))
        # two observation buffers, alternating call by call (copy=False hands them out)
        self._bufs = np.zeros((2, e, a, *self.obs_shape), dtype=np_dtype) if _out is None \
            else _out
        self._pair = [self._bufs[0], self._bufs[1]]
        self._b = 1
        self._obs = self._pair[self._b]
        if workers > 1:
            self._pool = _WorkerPool(self, self._spec, start_method)
            return
        self.sessions = [first] + [Session(sc, self.options) for _ in range(e - 1)]
        self._batch = SimBatch(e)  # every env's simulator, stepped in one call
        c = m.n_classes
        self._cur = 0
        self._tpm = np.zeros((2, e, c, m.nx, m.ny))
        self._static = np.zeros((e, 5, m.nx, m.ny), dtype=np.float32)
        self._xy = np.zeros((e, a, 2))
        self._heading = np.zeros((e, a))
        self._alive = np.zeros((e, a), dtype=bool)
        self._tfrac = np.zeros(e)
        self._t = np.zeros(e, dtype=np.int64)
        self._cells = np.full((e, a, m.footprint_cells, 2), -1, dtype=np.int64)
        self._feas = np.zeros((e, a, m.n_actions), dtype=np.int8)
        self._autoreset = np.zeros(e, dtype=bool)
        self._found = np.zeros(e, dtype=np.int64)
        self._false = np.zeros(e, dtype=np.int64)
        self._all_found = np.zeros(e, dtype=bool)
        self._lo = np.array(first.builder._lo, dtype=float)
        self._span = np.array(first.builder._span, dtype=float)
        self._all = np.arange(e, dtype=np.int64)
        self._steps = self.scenario.steps
        self._cell = float(m.cell_km)
        # each simulator's pose, alive and feasibility arrays, updated in place by its steps
        # (bound at every reset): gathered for all envs in one call after the step loop
        self._lxy = List([np.zeros((a, 2)) for _ in range(e)])
        self._lh = List([np.zeros(a) for _ in range(e)])
        self._lal = List([np.zeros(a, dtype=bool) for _ in range(e)])
        self._lfeas = List([np.zeros((a, m.n_actions), dtype=bool) for _ in range(e)])

    # ----------------------------------------------------------------- state into buffers
    def _sync(self, k: int, buf: int) -> None:
        """Copy env k's simulator state (after a reset or a step) into the batch buffers."""
        sim = self.sessions[k].sim
        assert sim is not None
        gather_nb(k, self._tpm[buf], sim.tpm, self._xy, sim.uav_xy, self._heading,
                  sim.uav_heading, self._alive, sim.uav_alive, self._feas, sim.feasible(),
                  self._cells, sim.sensed_cells)

    def _bind(self, k: int) -> None:
        """Point env k's entries of the pose lists at its new simulator's arrays (which its
        steps update in place: tests/test_env_vector.py checks that they stay the same)."""
        sim = self.sessions[k].sim
        assert sim is not None
        self._lxy[k] = sim.uav_xy
        self._lh[k] = sim.uav_heading
        self._lal[k] = sim.uav_alive
        self._lfeas[k] = sim.feasible()

    def _sync_static(self, k: int) -> None:
        """Planes 2-6 of env k (search mask, regions, threat) and its counts, after a reset or
        a contact (nothing else changes them)."""
        sess = self.sessions[k]
        sim = sess.sim
        assert sim is not None
        self._static[k] = sess.builder.static_planes(sim.observe())
        self._found[k] = sim.n_found
        self._all_found[k] = sim.all_found
        self._false[k] = sim.false_contacts

    def _reset_env(self, k: int, seed: int | None, options: Mapping[str, Any] | None,
                   buf: int) -> None:
        """Start env k's next episode (the Session's seeding) into map buffer ``buf``."""
        self.sessions[k].reset(seed, options, self.np_random)
        sim = self.sessions[k].sim
        assert sim is not None
        self._batch.set(k, sim)  # before _bind: the simulator's arrays move into the batch
        self._t[k] = 0
        self._bind(k)
        self._sync(k, buf)
        self._sync_static(k)
        self._autoreset[k] = False

    def _views(self, envs: np.ndarray) -> None:
        np.minimum(1.0, self._t / self._steps, out=self._tfrac)
        fill_views_nb(self._obs, envs, self._tpm[self._cur], self._static, self._xy,
                      self._heading, self._alive, self._tfrac, self._lo, self._span,
                      self._cell, self._radius, self.dtype == "uint8")

    def _masks(self) -> np.ndarray:
        """[E, A, K] int8 action masks (the single env's: a UAV with no feasible action gets
        the fallback the simulator would fly)."""
        out = self._feas.copy()
        for k, i in zip(*np.nonzero(~out.any(axis=2)), strict=True):
            sim = self.sessions[int(k)].sim
            assert sim is not None
            m = self.model
            a = kin.fallback_action(sim.uav_xy[i], sim.uav_heading[i], m.step_km[i], m.turns,
                                    m.airspace, m.motion, m.allow_stay)
            out[k, i, a] = 1
        return out

    def _infos(self) -> dict[str, Any]:
        return {
            "action_mask": self._masks(),
            "step": self._t.copy(),
            "found": self._found.copy(),
            "false_contacts": self._false.copy(),
            "alive": self._alive.copy(),
            "seed": np.array([s.seed for s in self.sessions], dtype=np.int64),
            "episode": np.array([s.episode for s in self.sessions], dtype=np.int64),
        }

    def _flip(self, keep: np.ndarray | None = None) -> None:
        """Move to the other observation buffer; ``keep`` [E] bool: rows to carry over (the
        envs a partial reset leaves as they are)."""
        old = self._obs
        self._b ^= 1
        self._obs = self._pair[self._b]
        if keep is not None and keep.any():
            self._obs[keep] = old[keep]

    def _out(self) -> np.ndarray:
        return self._obs.copy() if self.copy else self._obs

    # ----------------------------------------------------------------- API
    def reset(
        self,
        *,
        seed: int | Sequence[int] | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every environment (or in ``options["reset_mask"]``'s).

        Args:
            seed: s: env k flies root seed s + k (``swarmsearch run --seed s+k``); a sequence:
                one root seed per env; None: each env's next episode under its root seed (the
                first time, s is drawn from the env's own generator, seeded from OS entropy).
            options: ``{"episode": e}`` starts episode e of each root seed; ``{"reset_mask":
                [E] bool}`` resets only those envs.
        """
        seeds = _check_seeds(seed, self.num_envs)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        check_reset_args(None, options)
        if seeds is not None:
            self.np_random, _ = seeding.np_random(seeds[0])
        elif not self._seeded:
            s0 = int(self.np_random.integers(0, 2**31 - 1 - self.num_envs))
            seeds = [s0 + k for k in range(self.num_envs)]
        self._seeded = True
        which = np.ones(self.num_envs, dtype=bool) if mask is None else \
            np.asarray(mask, dtype=bool).reshape(self.num_envs)
        if self._pool is not None:  # the workers flip their blocks of the same buffers
            self._b ^= 1
            self._obs = self._pair[self._b]
            infos = self._pool.reset(seeds, options, which)
            return self._out(), infos
        self._flip(~which)
        for k in np.flatnonzero(which).tolist():
            self._reset_env(k, None if seeds is None else seeds[k], options, self._cur)
        self._views(np.flatnonzero(which).astype(np.int64))
        return self._out(), self._infos()

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every environment one step.

        Args:
            actions: [E, A] integers in [0, K) (infeasible ones are repaired as
                :meth:`Simulator.step` repairs them; the actions of an environment being
                auto-reset, and of lost UAVs, are ignored).

        Returns:
            observations [E, A, ...], rewards [E, A] float64 (0 for a UAV lost before the
            step), terminated [E, A] (on the step every target is found, or the UAV is lost),
            truncated [E, A] (the live UAVs at the episode's last step), infos (arrays over the
            envs: ``action_mask`` [E, A, K], ``step``, ``found``, ``false_contacts``, ``alive``
            [E, A], ``seed``, ``episode``; in ``same_step`` mode also ``final_obs`` and
            ``final_info`` with their masks ``_final_obs``, ``_final_info``).
        """
        acts = np.asarray(actions)
        e, a = self.num_envs, self.num_agents
        k_act = self.model.n_actions
        if acts.shape != (e, a) or not np.issubdtype(acts.dtype, np.integer) \
                or (acts < 0).any() or (acts >= k_act).any():
            raise ValueError(
                f"actions must be an [{e}, {a}] array of integers in [0, {k_act}), got "
                f"shape {acts.shape} dtype {acts.dtype}")
        acts = acts.astype(np.int64, copy=False)
        if self._pool is not None:
            self._b ^= 1
            self._obs = self._pair[self._b]
            rew, term, trunc, infos = self._pool.step(acts)
            return self._out(), rew, term, trunc, infos
        if not self.sessions or any(s.sim is None for s in self.sessions):
            raise RuntimeError("call reset() before step()")
        cur, nxt = self._cur, 1 - self._cur
        acted = self._alive.copy()
        ev = np.zeros((e, a))
        stepped = np.ones(e, dtype=bool)
        contacts: list[int] = []
        opts = self.options
        for k in np.flatnonzero(self._autoreset).tolist():  # next_step mode: a new episode
            self._reset_env(k, None, None, nxt)
            stepped[k] = False
            acted[k] = False
        envs = np.flatnonzero(stepped)
        # every other env's simulator steps in one compiled call, its new map into row k of
        # the next map buffer and its footprints into self._cells
        infos_k = self._batch.step(envs, np.ascontiguousarray(acts), self._tpm[cur],
                                   self._tpm[nxt], self._cells)
        for k, info in zip(envs.tolist(), infos_k, strict=True):
            if info is not None and (info.new_contacts or info.lost):
                sim = self.sessions[k].sim
                assert sim is not None
                ev[k] = step_events(sim, info, self._cells[k], opts)
                if info.new_contacts:
                    contacts.append(k)
        gather_poses_nb(self._lxy, self._lh, self._lal, self._lfeas, self._xy, self._heading,
                        self._alive, self._feas)
        self._t[stepped] += 1
        rew = self._rewards(ev, cur, stepped)
        rew[~acted] = 0.0
        # planes 2-6 change only with a contact: after the rewards, which read the old mask
        for k in contacts:
            self._sync_static(k)
        self._cur = nxt
        found = self._all_found & stepped
        done = (self._t >= self._steps) & stepped
        alive = self._alive
        term = acted & (found[:, None] | ~alive)
        trunc = acted & alive & (done & ~found)[:, None]
        over = stepped & (found | done | ~alive.any(axis=1))
        self._flip()
        self._views(self._all)
        infos = self._infos()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset[:] = over
            return self._out(), rew, term, trunc, infos
        # same_step: keep the last observation and info of the finished envs, start the next
        ends = np.flatnonzero(over)
        infos["final_obs"] = np.full(e, None, dtype=object)
        infos["_final_obs"] = over.copy()
        infos["final_info"] = {key: np.copy(v) for key, v in infos.items()
                               if not key.startswith(("final", "_final"))}
        infos["_final_info"] = over.copy()
        for k in ends.tolist():
            infos["final_obs"][k] = self._obs[k].copy()
            self._reset_env(k, None, None, self._cur)
        if ends.size:
            self._views(ends.astype(np.int64))
            fresh = self._infos()
            for key, v in fresh.items():
                infos[key] = v
        return self._out(), rew, term, trunc, infos

    def _rewards(self, ev: np.ndarray, cur: int, stepped: np.ndarray) -> np.ndarray:
        """[E, A] the single env's rewards: ``ev`` (the event bonuses, changed in place) plus
        jp_weight · J_p, J_p of every env at once (:func:`jp_rewards_nb`) from its
        decision-time map (``self._tpm[cur]``, the map its last observation showed) and search
        mask (planes 2-3 of the static buffer, not yet updated for this step's contacts) at
        the step's footprints."""
        o = self.options
        m = self.model
        r = ev
        if o.reward == "jp" and o.jp_weight:
            jp_rewards_nb(r, np.flatnonzero(stepped), self._tpm[cur], self._static, self._cells,
                          m.carries, m.pd, m.pf, float(o.jp_weight))
        if o.team_reward:
            r = np.repeat(r.sum(axis=1, keepdims=True), self.num_agents, axis=1)
        return r

    def close_extras(self, **kwargs: Any) -> None:
        """Stop the worker processes (``workers > 1``)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.close()


# ---------------------------------------------------------------------- worker processes
_INFO_KEYS = ("action_mask", "step", "found", "false_contacts", "alive", "seed", "episode")
_FINAL_KEYS = ("final_obs", "_final_obs", "final_info", "_final_info")


def _small_layout(e: int, a: int, k: int) -> list[tuple[str, tuple[int, ...], str]]:
    """The per-step arrays a worker pool passes through shared memory (name, shape, dtype)."""
    return [
        ("acts", (e, a), "i8"), ("rew", (e, a), "f8"), ("step", (e,), "i8"),
        ("found", (e,), "i8"), ("false_contacts", (e,), "i8"), ("seed", (e,), "i8"),
        ("episode", (e,), "i8"), ("action_mask", (e, a, k), "i1"), ("term", (e, a), "?"),
        ("trunc", (e, a), "?"), ("alive", (e, a), "?"),
    ]


def _small_views(buf: Any, layout: list[tuple[str, tuple[int, ...], str]]
                 ) -> dict[str, np.ndarray]:
    out = {}
    off = 0
    for name, shape, dt in layout:
        arr = np.ndarray(shape, dtype=dt, buffer=buf, offset=off)
        out[name] = arr
        off += -(-arr.nbytes // 8) * 8
    return out


def _small_bytes(layout: list[tuple[str, tuple[int, ...], str]]) -> int:
    return sum(-(-int(np.prod(shape)) * np.dtype(dt).itemsize // 8) * 8
               for _, shape, dt in layout)


def _worker(conn: Any, spec: dict[str, Any], scenario: Scenario, lo: int, hi: int,
            names: tuple[str, str], shape: tuple[int, ...], dtype: str) -> None:
    """One worker: a :class:`VectorSearchEnv` over envs [lo, hi) of the parent's, reading its
    actions from and writing its observations, rewards, flags and infos into the shared
    segments; only the commands, and the final observations of episodes that ended
    (``same_step``), go over ``conn``."""
    shm = SharedMemory(name=names[0])
    small = SharedMemory(name=names[1])
    try:
        _serve(conn, spec, scenario, lo, hi, shm, small, shape, dtype)
    except Exception as exc:  # report to the parent rather than leave it waiting
        conn.send(("error", repr(exc)))
    finally:
        shm.close()
        small.close()
        conn.close()


def _serve(conn: Any, spec: dict[str, Any], scenario: Scenario, lo: int, hi: int,
           shm: SharedMemory, small: SharedMemory, shape: tuple[int, ...], dtype: str) -> None:
    full = np.ndarray(shape, dtype=dtype, buffer=shm.buf)
    env = VectorSearchEnv(scenario, hi - lo, copy=False, workers=1, _out=full[:, lo:hi], **spec)
    sv = _small_views(small.buf, _small_layout(shape[1], env.num_agents, env.model.n_actions))
    conn.send(("ready", None))
    while True:
        cmd, arg = conn.recv()
        if cmd == "step":
            _, rew, term, trunc, infos = env.step(sv["acts"][lo:hi])
            sv["rew"][lo:hi] = rew
            sv["term"][lo:hi] = term
            sv["trunc"][lo:hi] = trunc
            for key in _INFO_KEYS:
                sv[key][lo:hi] = infos[key]
            ended = infos.get("_final_obs")
            extra = {key: infos[key] for key in _FINAL_KEYS} if ended is not None \
                and ended.any() else None
            conn.send(("ok", extra))
        elif cmd == "reset":
            seeds, options, which = arg
            _, infos = env.reset(seed=seeds, options={**options, "reset_mask": which})
            conn.send(("ok", infos))
        else:
            break
        del arg


def _merge(parts: list[Any]) -> Any:
    """Concatenate the workers' results along the env axis (arrays, dicts of them)."""
    first = parts[0]
    if isinstance(first, dict):
        return {key: _merge([p[key] for p in parts]) for key in first}
    return np.concatenate(parts, axis=0)


class _WorkerPool:
    """W processes, each a :class:`VectorSearchEnv` over a contiguous block of the envs,
    sharing the observation buffers and the per-step arrays with this process."""

    def __init__(self, env: VectorSearchEnv, spec: dict[str, Any], start_method: str | None):
        e, w = env.num_envs, env.workers
        self.bounds = [(e * j // w, e * (j + 1) // w) for j in range(w)]
        self.same_step = env.autoreset_mode == AutoresetMode.SAME_STEP
        bufs = env._bufs
        self.shm = SharedMemory(create=True, size=max(1, bufs.nbytes))
        self.obs = np.ndarray(bufs.shape, dtype=bufs.dtype, buffer=self.shm.buf)
        env._bufs = self.obs
        env._pair = [self.obs[0], self.obs[1]]
        env._obs = env._pair[env._b]
        layout = _small_layout(e, env.num_agents, env.model.n_actions)
        self.small_shm = SharedMemory(create=True, size=_small_bytes(layout))
        self.small = _small_views(self.small_shm.buf, layout)
        ctx: Any = mp.get_context(start_method)
        self.conns = []
        self.procs = []
        opts = dict(spec)
        names = (self.shm.name, self.small_shm.name)
        for lo, hi in self.bounds:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, opts, env.scenario, lo, hi, names,
                                                  bufs.shape, bufs.dtype.str), daemon=True)
            p.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(p)
        for c in self.conns:
            self._answer(c)

    @staticmethod
    def _answer(conn: Any) -> Any:
        kind, val = conn.recv()
        if kind == "error":
            raise RuntimeError(f"vector env worker failed: {val}")
        return val

    def reset(self, seeds: list[int] | None, options: dict[str, Any], which: np.ndarray
              ) -> dict[str, Any]:
        for c, (lo, hi) in zip(self.conns, self.bounds, strict=True):
            c.send(("reset", (None if seeds is None else seeds[lo:hi], options, which[lo:hi])))
        return _merge([self._answer(c) for c in self.conns])

    def step(self, acts: np.ndarray) -> tuple[Any, ...]:
        sv = self.small
        sv["acts"][:] = acts
        for c in self.conns:
            c.send(("step", None))
        extras = [self._answer(c) for c in self.conns]
        infos: dict[str, Any] = {key: sv[key].copy() for key in _INFO_KEYS}
        if self.same_step:
            e = len(sv["step"])
            infos["final_obs"] = np.full(e, None, dtype=object)
            infos["_final_obs"] = np.zeros(e, dtype=bool)
            infos["final_info"] = {key: np.copy(v) for key, v in infos.items()
                                   if not key.startswith(("final", "_final"))}
            infos["_final_info"] = np.zeros(e, dtype=bool)
            for (lo, hi), extra in zip(self.bounds, extras, strict=True):
                if extra is None:
                    continue
                for key in ("final_obs", "_final_obs", "_final_info"):
                    infos[key][lo:hi] = extra[key]
                for key, v in extra["final_info"].items():
                    infos["final_info"][key][lo:hi] = v
        return sv["rew"].copy(), sv["term"].copy(), sv["trunc"].copy(), infos

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(("close", None))
            except (OSError, BrokenPipeError):
                pass
        for p in self.procs:
            p.join(timeout=5)
        for c in self.conns:
            c.close()
        self.conns = []
        del self.obs
        self.small = {}
        for seg in (self.shm, self.small_shm):
            seg.close()
            seg.unlink()
