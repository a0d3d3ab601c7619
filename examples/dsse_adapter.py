"""swarmsearch driving a peer's search-and-rescue env through its public API alone.

The peer is DSSE (the PettingZoo drone search-and-rescue env, ``pip install DSSE``): drones on a
grid of cells, castaways that start near a known point and drift with the sea current, a
probability matrix that the env hands every drone, and actions 0-7 (the 8 king moves: LEFT,
RIGHT, UP, DOWN, UP_LEFT, UP_RIGHT, DOWN_LEFT, DOWN_RIGHT; UP is row - 1) and 8 SEARCH, which
finds a castaway on the drone's cell with probability pd (reward > 0) and takes it out.

:class:`SwarmsearchAdapter` is the whole adapter: nothing but :class:`swarmsearch.BeliefMap` and
:func:`swarmsearch.plan`, no private import and no edit of the map by hand:

- the env's first matrix (sums to 1) times the number of castaways is the prior: expected
  castaways per cell, above one on the peak cells, so ``above_one="spread"`` and
  ``set_expected_count(n)``;
- the current is known: ``drift_kmh`` with ``cell_km=1`` and ``dt_s=3600`` is "cells per step";
- a SEARCH that finds nobody is a miss (``update``), one that rewards is a find: the castaway
  leaves (``remove_target``), the rest is renormalised to the castaways left;
- a planning step is one move then one SEARCH (DSSE senses only on SEARCH), the belief predicted
  after each env step.

``DriftingCastaways`` is a stand-in with DSSE's interface and rules (40 x 40 cells, 4 drones, 4
castaways starting within 2 cells of the centre and drifting with a known current plus a random
walk, pd 0.9, 200 steps), which the measurement and the tests run (DSSE itself pins an old
matplotlib, so it is not a dependency); ``env_greedy`` is the env's own greedy (each drone climbs
the env's matrix and searches on a local peak).  For DSSE itself, give the adapter its
``person_amount``, its pd and its current in cells per step (``vector`` over the matrix's
time-step relation).

    PYTHONPATH=src python examples/dsse_adapter.py --episodes 60

prints castaways found of 4 in 200 env steps per policy over paired episodes (the same castaway
starts, drift noise and detection draws for every policy), with 95% CIs of the difference from
the env's greedy.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

import swarmsearch
from swarmsearch.experiments.stats import mean_ci

SEARCH = 8
OFFSETS = {0: (-1, 0), 1: (1, 0), 2: (0, -1), 3: (0, 1), 4: (-1, -1), 5: (1, -1), 6: (-1, 1),
           7: (1, 1)}
"""DSSE's moves as (dx, dy) cells: x the column, y the row (UP is y - 1)."""
ACTION_OF = {v: k for k, v in OFFSETS.items()}


class DriftingCastaways:
    """A stand-in for DSSE's ``DroneSwarmSearch`` with its interface: ``reset(seed, options)``
    → (observations, infos), ``step({agent: action})`` → (observations, rewards, terminations,
    truncations, infos); ``observations[agent] = ((x, y), matrix)`` with ``matrix[y, x]``
    summing to 1; ``agents``, ``agents_positions``, ``get_persons()``.

    Castaways start on distinct cells within 2 of ``person_initial_position`` and each step move
    by the current ``vector`` (cells per step, x and y) plus a Gaussian random walk of ``noise``
    cells per axis (their cell is the floor of their position, kept on the grid).  The matrix is
    a Gaussian centred on the drifted start, its spread growing by ``dispersion_inc`` per step.
    Detection draws come from a stream of their own, one per drone and step whatever it does,
    so episodes of one seed are paired across policies.
    """

    def __init__(self, grid_size: int = 40, drone_amount: int = 4, person_amount: int = 4,
                 vector: tuple[float, float] = (0.06, 0.04), noise: float = 0.15,
                 probability_of_detection: float = 0.9, timestep_limit: int = 200,
                 dispersion_start: float = 1.0, dispersion_inc: float = 0.05,
                 person_initial_position: tuple[int, int] | None = None) -> None:
        self.grid_size = grid_size
        self.n_drones, self.n_persons = drone_amount, person_amount
        self.vector = np.asarray(vector, dtype=float)
        self.noise, self.pod, self.timestep_limit = noise, probability_of_detection, timestep_limit
        self.dispersion_start, self.dispersion_inc = dispersion_start, dispersion_inc
        c = grid_size // 2
        self.start = person_initial_position or (c, c)
        self.possible_agents = [f"drone{i}" for i in range(drone_amount)]
        self.agents: list[str] = []

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        ss = np.random.SeedSequence(seed)
        start_rng, self._walk, self._detect = (np.random.default_rng(s) for s in ss.spawn(3))
        g = self.grid_size
        pos = (options or {}).get("drones_positions")
        if pos is None:
            pos = [tuple(int(v) for v in start_rng.integers(0, g, 2)) for _ in range(self.n_drones)]
        self.agents_positions = [tuple(p) for p in pos]
        cells: set[tuple[int, int]] = {tuple(self.start)}  # type: ignore[arg-type]
        while len(cells) < self.n_persons:
            d = start_rng.integers(-2, 3, 2)
            cells.add((int(self.start[0] + d[0]), int(self.start[1] + d[1])))
        self._persons = np.array(sorted(cells), dtype=float) + 0.5
        self._alive = np.ones(self.n_persons, dtype=bool)
        self.timestep = 0
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {"Found": False} for a in self.agents}

    def get_persons(self) -> list[tuple[int, int]]:
        return [tuple(int(v) for v in p) for p in np.floor(self._persons[self._alive])]

    def matrix(self) -> np.ndarray:
        g = np.arange(self.grid_size) + 0.5
        cx, cy = np.asarray(self.start, dtype=float) + 0.5 + self.vector * self.timestep
        s = self.dispersion_start + self.dispersion_inc * self.timestep
        w = np.exp(-((g[None, :] - cx) ** 2 + (g[:, None] - cy) ** 2) / (2 * s * s))
        return w / w.sum()  # [y, x]

    def _observations(self) -> dict[str, Any]:
        m = self.matrix()
        return {a: (self.agents_positions[i], m) for i, a in enumerate(self.agents)}

    def step(self, actions: dict[str, int]):
        rewards = {a: 0.0 for a in self.agents}
        draws = self._detect.random(self.n_drones)
        found_now = False
        for i, a in enumerate(self.agents):
            act = int(actions[a])
            x, y = self.agents_positions[i]
            if act == SEARCH:
                here = np.flatnonzero(self._alive & (np.floor(self._persons[:, 0]) == x)
                                      & (np.floor(self._persons[:, 1]) == y))
                if here.size and draws[i] <= self.pod:
                    self._alive[here[0]] = False
                    rewards[a] = 1.0 + (1.0 - self.timestep / self.timestep_limit)
                    found_now = True
            elif act in OFFSETS:
                dx, dy = OFFSETS[act]
                if 0 <= x + dx < self.grid_size and 0 <= y + dy < self.grid_size:
                    self.agents_positions[i] = (x + dx, y + dy)
            else:
                raise ValueError(f"invalid action {act!r} for {a}")
        self.timestep += 1
        walk = self._walk.normal(0.0, self.noise, self._persons.shape)
        self._persons = np.clip(self._persons + self.vector + walk, 0.0, self.grid_size - 1e-9)
        done = not self._alive.any()
        out = self.timestep >= self.timestep_limit
        obs = self._observations()
        term = {a: done or out for a in self.agents}
        trunc = {a: out for a in self.agents}
        infos = {a: {"Found": found_now} for a in self.agents}
        if done or out:
            self.agents = []
        return obs, rewards, term, trunc, infos


class SwarmsearchAdapter:
    """Steers a DSSE-style env's drones with a swarmsearch planner on a :class:`BeliefMap`.

    Args:
        planner: a swarmsearch planner name.
        n_persons: the number of castaways (the env's ``person_amount``).
        current: the known current, cells per env step (x, y) (DSSE's ``vector`` over its
            time-step relation).
        pd: the env's probability of detection.
        diffusion: the share of a cell that the castaways' random walk moves per env step.
        plan_kw: more :func:`swarmsearch.plan` arguments (``budget``, ``params``, ...).
    """

    def __init__(self, planner: str, n_persons: int, current: tuple[float, float], pd: float,
                 diffusion: float = 0.05, seed: int = 0, **plan_kw: Any) -> None:
        self.planner, self.n, self.current, self.pd = planner, n_persons, current, pd
        self.diffusion, self.seed, self.plan_kw = diffusion, seed, plan_kw

    def reset(self, observations: dict[str, Any]) -> None:
        first = next(iter(observations.values()))[1]  # [y, x], sums to 1
        # x east along axis 0: the env's [row=y, col=x] matrix transposed (its UP, row - 1, is
        # our south; nothing below depends on which way is north)
        self.belief = swarmsearch.BeliefMap(
            self.n * np.asarray(first, dtype=float).T, pd=self.pd, pf=0.0,
            prediction="diffusion", diffusion=self.diffusion, cell_km=1.0, dt_s=3600.0,
            drift_kmh=self.current, above_one="spread",
        ).set_expected_count(self.n)
        self.res: swarmsearch.PlanResult | None = None
        self.decisions = 0

    def moves(self, positions: list[tuple[int, int]]) -> list[int]:
        """The env actions of the planning step's move (one per drone)."""
        xy = np.asarray(positions, dtype=float) + 0.5  # cell centres, km
        # the sensor and the seed go to the planners that read them (plan() refuses the others)
        kw = {"pd": self.pd, "pf": 0.0, "seed": self.seed + self.decisions}
        reads = swarmsearch.api.plan_arguments(self.planner, self.plan_kw.get("params"))
        self.res = swarmsearch.plan(
            self.belief.map, xy, None, planner=self.planner, motion="grid8", cell_km=1.0,
            speed_kmh=1.0, **{k: v for k, v in kw.items() if k in reads}, **self.plan_kw,
        )
        self.decisions += 1
        assert self.res.moves is not None
        return [ACTION_OF[(int(dx), int(dy))] for dx, dy in self.res.moves[self.res.actions]]

    def searched(self, positions: list[tuple[int, int]], found: list[bool]) -> None:
        """One SEARCH per drone at ``positions``: a miss or a find (the castaway leaves)."""
        cells = np.asarray(positions, dtype=np.int64)
        self.belief.update(cells, np.asarray(found, dtype=np.int64))
        for c, f in zip(cells, found, strict=True):
            if f:
                self.belief.remove_target(c)

    def run(self, env: Any, seed: int) -> int:
        """One episode; returns the castaways found."""
        obs, _ = env.reset(seed=seed)
        self.reset(obs)
        found = 0
        while env.agents:
            agents = list(env.agents)
            acts = self.moves(list(env.agents_positions))
            obs, rew, term, trunc, _ = env.step(dict(zip(agents, acts, strict=True)))
            self.belief.predict()
            if not env.agents:
                break
            agents = list(env.agents)
            pos = list(env.agents_positions)
            obs, rew, term, trunc, _ = env.step({a: SEARCH for a in agents})
            hits = [rew[a] > 0 for a in agents]
            found += sum(hits)
            self.searched(pos, hits)
            self.belief.predict()
        return found


def env_greedy(env: Any, seed: int) -> int:
    """The env's own greedy: each drone moves to its highest neighbour on the env's matrix and
    searches when its own cell is the highest of its 3 x 3 block.  Returns castaways found."""
    obs, _ = env.reset(seed=seed)
    found = 0
    while env.agents:
        acts = {}
        for a in env.agents:
            (x, y), m = obs[a]
            best, act = m[y, x], SEARCH
            for k, (dx, dy) in OFFSETS.items():
                if 0 <= x + dx < m.shape[1] and 0 <= y + dy < m.shape[0] and \
                        m[y + dy, x + dx] > best:
                    best, act = m[y + dy, x + dx], k
            acts[a] = act
        obs, rew, *_ = env.step(acts)
        found += sum(r > 0 for r in rew.values())
    return found


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--root-seed", type=int, default=2026)
    ap.add_argument("--planners", default="greedy,ri-mac,lookahead,beam")
    ap.add_argument("--no-drift", action="store_true",
                    help="plan as if the current were unknown (the belief only diffuses)")
    a = ap.parse_args(argv)
    env = DriftingCastaways()
    current = (0.0, 0.0) if a.no_drift else tuple(float(v) for v in env.vector)
    seeds = [a.root_seed * 1000 + e for e in range(a.episodes)]
    t0 = time.perf_counter()
    base = np.array([env_greedy(env, s) for s in seeds], dtype=float)
    print(f"{'policy':<22} {'found of 4':>10} {'vs env greedy (95% CI)':>24} {'time':>8}")
    print(f"{'env greedy':<22} {base.mean():>10.2f} {'':>24} {time.perf_counter() - t0:>7.1f}s")
    for name in a.planners.split(","):
        t0 = time.perf_counter()
        ad = SwarmsearchAdapter(name, env.n_persons, current, env.pod)
        got = np.array([ad.run(env, s) for s in seeds], dtype=float)
        _, mean, _, lo, hi = mean_ci(got - base)
        print(f"{'swarmsearch ' + name:<22} {got.mean():>10.2f} "
              f"{f'{mean:+.2f} ± {(hi - lo) / 2:.2f}':>24} {time.perf_counter() - t0:>7.1f}s",
              flush=True)


if __name__ == "__main__":
    main()
