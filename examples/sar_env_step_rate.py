"""Step rate of DSSE's DroneSwarmSearch (the PettingZoo search-and-rescue environment) on the
paper-s2 grid and fleet: 40 x 40 cells, 4 drones, 200 steps, random actions.

DSSE is not a swarmsearch dependency; to compare (docs/performance.md), install it in a
throw-away venv that can also import swarmsearch::

    python -m venv /tmp/dsse && /tmp/dsse/bin/pip install dsse==1.1.9 pygame -e .
    /tmp/dsse/bin/python examples/sar_env_step_rate.py            # DSSE alone
    /tmp/dsse/bin/python examples/sar_env_step_rate.py --vs-swarmsearch --rounds 15

Prints the median CPU microseconds per ``env.step`` over the episodes.  With
``--vs-swarmsearch`` each round times one DSSE episode and then one 200-step ``paper-s2``
episode of ``swarmsearch``'s ``Simulator.step`` (record off, random actions drawn beforehand,
the default belief), in the same process, and prints both medians, their ratio and the median
of the ratios round by round (interleaved, so a machine whose speed drifts disturbs both alike).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from DSSE import DroneSwarmSearch


def dsse_episode(env: DroneSwarmSearch, rep: int, rng: np.random.Generator) -> float:
    """CPU seconds per step of one 200-step DSSE episode with random actions."""
    env.reset(seed=rep, options={"drones_positions": [(0, 10), (0, 20), (0, 30), (0, 35)]})
    n, t0 = 0, time.process_time()
    while env.agents and n < 200:
        env.step({a: int(rng.integers(0, 8)) for a in env.agents})
        n += 1
    return (time.process_time() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="episodes of each (default 5)")
    ap.add_argument("--vs-swarmsearch", action="store_true",
                    help="interleave swarmsearch's Simulator.step on paper-s2, round by round")
    args = ap.parse_args()
    env = DroneSwarmSearch(
        grid_size=40, render_mode="ansi", render_grid=False, timestep_limit=200, person_amount=4,
        person_initial_position=(20, 20), drone_amount=4, drone_speed=10,
        probability_of_detection=0.89, pre_render_time=0,
    )
    rng = np.random.default_rng(0)
    ours = None
    if args.vs_swarmsearch:
        from swarmsearch.bench import _actions, _step_cost
        from swarmsearch.config import load_scenario

        sc = load_scenario("paper-s2")
        acts = _actions(sc, 200, 0)
        _step_cost(sc, "numba", 2, 0, acts[:2])  # load the compiled kernels
        dsse_episode(env, 0, rng)  # and DSSE's
        ours = []
    theirs = []
    for rep in range(args.rounds):
        theirs.append(dsse_episode(env, rep, rng))
        if ours is not None:
            ours.append(_step_cost(sc, "numba", 200, rep, acts))
    us = float(np.median(theirs)) * 1e6
    out = {"dsse_us_per_step": round(us, 1), "steps_per_s": round(1e6 / us)}
    if ours is not None:
        us_ours = float(np.median(ours)) * 1e6
        out.update({
            "swarmsearch_us_per_step": round(us_ours, 2),
            "ratio_of_medians": round(us / us_ours, 2),
            "median_of_ratios": round(float(np.median(np.array(theirs) / np.array(ours))), 2),
            "rounds": args.rounds,
        })
    print(json.dumps(out))


if __name__ == "__main__":
    main()
