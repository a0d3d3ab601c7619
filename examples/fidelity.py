"""Fidelity of an objective: does optimising it harder find more targets?

Runs one planner on paired episodes (common random numbers) of a scenario at several planning
horizons and budgets, under each objective (``planning.utility.objective``), and prints mean
targets declared (and first detected) at step T with a paired 95% CI against the first setting.

    python examples/fidelity.py paper-s2 --planner mac --runs 30 --horizons 4,6,8,12 \
        --budgets 1 --objectives paper,declare

An objective is faithful when the rows do not fall as the horizon or the budget grows.  A planner
with a horizon of its own (``lookahead``) gets --horizons as that; the objective switch is the
swarm planners' utility and does not change ``lookahead``'s (give ``--objectives paper``):

    python examples/fidelity.py paper-s2 --planner lookahead --runs 100 --horizons 8,12,16,20,24 \
        --budgets 1 --objectives paper

Exhaustive on a small case (``--set`` changes every row): at H = 6 with dedup off, 5x the budget
pays for the width 3^5, every UAV's exact optimum against the others' plans:

    python examples/fidelity.py paper-s2 --planner lookahead --runs 100 --horizons 6 \
        --budgets 1,5 --objectives paper --set planners.lookahead.dedup=false
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from swarmsearch import load_scenario, run_episode
from swarmsearch.cli.common import parse_set
from swarmsearch.experiments.stats import mean_ci
from swarmsearch.planners import get_planner_class


def _one(args: tuple) -> tuple[float, float]:
    scen, planner, objective, horizon, budget_x, episode, step, sets = args
    sc = load_scenario(scen)
    if sets:
        sc = sc.with_updates(**sets)
    d = sc.model_dump(by_alias=True)
    d["planning"]["horizon"] = horizon
    d["planning"]["budget"] = int(d["planning"]["budget"] * budget_x)
    d["planning"]["utility"]["objective"] = objective
    if "horizon" in get_planner_class(planner).Params.model_fields:  # its own (lookahead)
        d.setdefault("planners", {}).setdefault(planner, {})["horizon"] = horizon
    sc = type(sc).model_validate(d)
    s = run_episode(sc, planner, seed=0, episode=episode, record=False).summary()
    return float(s["found_by_step"][step]), float(s["detected_by_step"][step])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--planner", default="mac")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--horizons", default="4,6,8,12")
    ap.add_argument("--budgets", default="1", help="multiples of the scenario's budget")
    ap.add_argument("--objectives", default="paper,declare")
    ap.add_argument("--step", type=int, default=180)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario change for every row, e.g. planners.lookahead.dedup=false")
    a = ap.parse_args()
    sets = parse_set(tuple(a.set))  # the CLI's own --set reading (TOML values)
    confs = [
        (o, int(h), float(b))
        for o in a.objectives.split(",")
        for h in a.horizons.split(",")
        for b in a.budgets.split(",")
    ]
    print(f"{a.scenario}, {a.planner}, {a.runs} paired episodes, targets at step {a.step}")
    print(f"{'objective':10s} {'H':>3s} {'budget':>7s} {'declared':>9s} {'detected':>9s}  "
          "declared minus the first row of its objective (95% CI)")
    with ProcessPoolExecutor(a.workers) as ex:
        base: dict[str, np.ndarray] = {}
        for o, h, b in confs:
            jobs = [(a.scenario, a.planner, o, h, b, e, a.step, sets) for e in range(a.runs)]
            out = np.array(list(ex.map(_one, jobs)))
            found = out[:, 0]
            line = f"{o:10s} {h:3d} {b:6.1f}x {found.mean():9.2f} {out[:, 1].mean():9.2f}"
            if o in base:
                _, mean, _, lo, hi = mean_ci(found - base[o])  # the report's t interval
                line += f"  {mean:+.2f} ± {(hi - lo) / 2:.2f}"
            else:
                base[o] = found
            print(line, flush=True)


if __name__ == "__main__":
    main()
