"""Step rate of DSSE's DroneSwarmSearch (the PettingZoo search-and-rescue environment) on the
paper-s2 grid and fleet: 40 x 40 cells, 4 drones, 200 steps, random actions.

DSSE is not a swarmsearch dependency; to compare (docs/performance.md), install it beside us::

    python -m venv /tmp/dsse && /tmp/dsse/bin/pip install dsse==1.1.9 pygame
    /tmp/dsse/bin/python examples/sar_env_step_rate.py

and compare with ``swarmsearch bench --no-planners --no-scaling``.  Prints the median CPU
microseconds per ``env.step`` over 5 episodes.
"""

from __future__ import annotations

import json
import time

import numpy as np
from DSSE import DroneSwarmSearch


def main() -> None:
    env = DroneSwarmSearch(
        grid_size=40, render_mode="ansi", render_grid=False, timestep_limit=200, person_amount=4,
        person_initial_position=(20, 20), drone_amount=4, drone_speed=10,
        probability_of_detection=0.89, pre_render_time=0,
    )
    rng = np.random.default_rng(0)
    per_step = []
    for rep in range(5):
        env.reset(seed=rep, options={"drones_positions": [(0, 10), (0, 20), (0, 30), (0, 35)]})
        n, t0 = 0, time.process_time()
        while env.agents and n < 200:
            env.step({a: int(rng.integers(0, 8)) for a in env.agents})
            n += 1
        per_step.append((time.process_time() - t0) / n)
    us = float(np.median(per_step)) * 1e6
    print(json.dumps({"dsse_us_per_step": round(us, 1), "steps_per_s": round(1e6 / us)}))


if __name__ == "__main__":
    main()
