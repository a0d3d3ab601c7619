"""swarmsearch's planners steering agents in a grid world of your own.

``GridSearchWorld`` is a small multi-agent search world written the way grid-world RL
environments are (a PettingZoo ``ParallelEnv``-style ``reset`` / ``step`` with dicts keyed by
agent): agents move with the 8 king moves on a grid of 1 km cells, targets wander (each step a
target moves to a random 4-neighbour with probability ``wander``), and an agent reads its own
cell every step (a detection with probability pd on a target, pf on an empty cell).  A target is
captured when an agent on its cell detects it.  The world ships its own baseline, ``greedy``:
each agent steps to the neighbouring cell of highest belief.

swarmsearch plugs in from outside: a :class:`swarmsearch.BeliefMap` turns the readings into a
target probability map (the simulator's Bayes update and motion prediction) and
:func:`swarmsearch.plan` (``motion="grid8"``) picks the next king move of every agent.  The loop
is observe → ``belief.update`` → ``plan`` → act → ``belief.predict``.

    PYTHONPATH=src python examples/gridworld.py --seeds 20 --steps 120

prints the mean targets captured per policy over paired episodes (the same worlds for every
policy), with a 95% confidence interval of the difference from the world's greedy.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

import swarmsearch
from swarmsearch.experiments.stats import mean_ci

MOVES = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])
"""The world's moves: 0 east, 1 north-east, ..., 7 south-east (swarmsearch's grid8 order)."""
ACTIONS = np.vstack([MOVES, [[0, 0]]])
"""The world's actions: the 8 moves, then 8 = stay on the cell (swarmsearch's grid8 with
``allow_stay``: ``res.moves``)."""


class GridSearchWorld:
    """A ParallelEnv-style search world: ``reset(seed)`` → observations, ``step(actions)`` →
    (observations, rewards, terminations, truncations, infos)."""

    def __init__(self, size: int = 20, n_agents: int = 3, n_targets: int = 4,
                 wander: float = 0.2, pd: float = 0.9, pf: float = 0.05,
                 max_steps: int = 120) -> None:
        self.size, self.n_targets, self.wander = size, n_targets, wander
        self.pd, self.pf, self.max_steps = pd, pf, max_steps
        self.agents = [f"uav_{i}" for i in range(n_agents)]
        self.centre = np.array([0.65, 0.6]) * size  # where the intelligence puts the targets
        self.spread = 0.12 * size

    def prior(self) -> np.ndarray:
        """[size, size] the intelligence: targets near ``centre`` (what the agents are told)."""
        g = np.arange(self.size) + 0.5
        d2 = (g[:, None] - self.centre[0]) ** 2 + (g[None, :] - self.centre[1]) ** 2
        w = np.exp(-d2 / (2 * self.spread**2))
        return np.clip(self.n_targets * w / w.sum(), 1e-4, 0.9)

    def reset(self, seed: int) -> dict[str, dict[str, Any]]:
        self.rng = np.random.default_rng(seed)
        p = self.prior().reshape(-1)
        cells = self.rng.choice(p.size, size=self.n_targets, replace=False, p=p / p.sum())
        self.targets = np.stack(np.divmod(cells, self.size), axis=1)
        self.alive = np.ones(self.n_targets, dtype=bool)
        self.pos = np.array([[1 + 2 * i, 1] for i in range(len(self.agents))])
        self.t = 0
        return self._observe()

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        for i, a in enumerate(self.agents):
            self.pos[i] = np.clip(self.pos[i] + ACTIONS[int(actions[a])], 0, self.size - 1)
        move = self.rng.random(self.n_targets) < self.wander
        d = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])[self.rng.integers(4, size=self.n_targets)]
        nxt = self.targets + d * move[:, None]
        out = (nxt < 0) | (nxt >= self.size)
        self.targets = np.where(out, self.targets, nxt)  # reflect: stay
        self.t += 1
        obs = self._observe()
        rewards = {a: 0.0 for a in self.agents}
        captured = []
        for i, a in enumerate(self.agents):
            if obs[a]["reading"]:
                hit = np.flatnonzero(self.alive & (self.targets == self.pos[i]).all(axis=1))
                if hit.size:
                    self.alive[hit] = False
                    rewards[a] += float(hit.size)
                    captured.append(tuple(self.pos[i]))
        done = not self.alive.any()
        term = {a: done for a in self.agents}
        trunc = {a: self.t >= self.max_steps for a in self.agents}
        return obs, rewards, term, trunc, {a: {"captured": captured} for a in self.agents}

    def _observe(self) -> dict[str, dict[str, Any]]:
        out = {}
        for i, a in enumerate(self.agents):
            here = (self.alive & (self.targets == self.pos[i]).all(axis=1)).any()
            p = self.pd if here else self.pf
            out[a] = {"pos": self.pos[i].copy(), "reading": int(self.rng.random() < p)}
        return out


# --------------------------------------------------------------------------- policies
def world_greedy(world: GridSearchWorld, belief: swarmsearch.BeliefMap, rng) -> np.ndarray:
    """The world's own baseline: each agent steps to the neighbour of highest belief."""
    p = belief.map
    acts = np.zeros(len(world.agents), dtype=np.int64)
    for i in range(len(world.agents)):
        nb = np.clip(world.pos[i] + MOVES, 0, world.size - 1)
        v = p[nb[:, 0], nb[:, 1]]
        best = np.flatnonzero(v >= v.max() - 1e-15)
        acts[i] = best[rng.integers(best.size)]
    return acts


class SwarmsearchPolicy:
    """swarmsearch.plan on the belief map, grid8 motion, continuing the planner each step."""

    def __init__(self, planner: str, horizon: int = 6, budget: int = 600,
                 allow_stay: bool = False) -> None:
        self.planner, self.horizon, self.budget = planner, horizon, budget
        self.allow_stay = allow_stay
        self.previous: swarmsearch.PlanResult | None = None

    def __call__(self, world: GridSearchWorld, belief: swarmsearch.BeliefMap, seed: int):
        xy = world.pos + 0.5  # cell centres, km (1 km cells)
        kw: dict[str, Any] = {}
        if self.previous is None:
            given = dict(horizon=self.horizon, budget=self.budget, pd=world.pd, pf=world.pf,
                         seed=seed)  # to the planners that read them (plan() refuses others)
            reads = swarmsearch.api.plan_arguments(self.planner)
            kw = dict(planner=self.planner, motion="grid8", cell_km=1.0,
                      allow_stay=self.allow_stay,
                      **{k: v for k, v in given.items() if k in reads})
        res = swarmsearch.plan(belief.map, xy, None, previous=self.previous, **kw)
        self.previous = res
        return res.actions  # grid8 directions (8: the stay): the world's action ids


def run(policy: str, seed: int, steps: int = 120, **world_kw: Any) -> int:
    """Targets captured in one episode of ``policy`` (``world-greedy`` or a planner name;
    ``name+stay``: that planner with the stay action)."""
    world = GridSearchWorld(max_steps=steps, **world_kw)
    obs = world.reset(seed)
    belief = swarmsearch.BeliefMap(world.prior(), pd=world.pd, pf=world.pf,
                                   diffusion=world.wander, cell_km=1.0)
    rng = np.random.default_rng(seed + 1)
    name, _, opt = policy.partition("+")
    act = None if policy == "world-greedy" else SwarmsearchPolicy(name, allow_stay=opt == "stay")
    total = 0
    for _ in range(steps):
        # observe -> update: every agent read its own cell
        cells = np.array([obs[a]["pos"] for a in world.agents])
        belief.update(cells, [obs[a]["reading"] for a in world.agents])
        acts = world_greedy(world, belief, rng) if act is None else act(world, belief, seed)
        obs, rew, term, trunc, info = world.step(dict(zip(world.agents, acts, strict=True)))
        total += int(sum(rew.values()))
        layers = belief.layers
        for m, n in info[world.agents[0]]["captured"]:
            layers[:, m, n] = 0.0  # a captured target leaves the search
        belief.predict()  # the targets wander
        if any(term.values()) or any(trunc.values()):
            break
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--policies", default="world-greedy,greedy,ri-mac,beam")
    a = ap.parse_args()
    pols = a.policies.split(",")
    res = {p: [] for p in pols}
    for p in pols:
        t0 = time.perf_counter()
        res[p] = [run(p, s, a.steps) for s in range(a.seeds)]
        print(f"{p:13s} mean captured {np.mean(res[p]):.2f} of 4  "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    base = np.array(res[pols[0]], dtype=float)
    for p in pols[1:]:
        d = np.array(res[p], dtype=float) - base
        _, mean, _, lo, hi = mean_ci(d)  # the report's Student-t interval
        print(f"{p} - {pols[0]}: {mean:+.2f} ± {(hi - lo) / 2:.2f} (95% CI, {len(d)} paired "
              "episodes)")


if __name__ == "__main__":
    main()
