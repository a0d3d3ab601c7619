"""Where a planner's gap to the oracle comes from: counterfactual worlds on paired episodes.

Runs one planner on the same episodes (common random numbers: the same reports, target draws and
sensor readings) of a scenario in several worlds that each remove one cause of lost targets, and
prints targets declared and first detected by step T, the median step at which all are declared,
and the paired change against the scenario as it is (mean, 95% CI):

* ``as-is``: the scenario.
* ``freeze``: every target stops where it is at its first true detection (the belief is not
  told).  What the target's motion costs *after* it has been seen: confirming a target that leaves
  its cell between looks.
* ``static``: every formation's speed is 0, and so the belief's motion model (its diffusion speed
  follows the fastest formation).  What the motion costs in all: searching for, and confirming,
  targets that move.
* ``static-belief``: the targets are static but the belief diffuses as if they moved at the
  scenario's speed.  What the belief's motion model costs by itself when there is no motion.

    python examples/gap_decomposition.py paper-s2 --planner lookahead --runs 200

The oracle is the bound the planner is compared with; it sees the truth, so the targets' motion
costs it nothing.  ``--worlds`` picks the rows (comma-separated); ``--set KEY=VALUE`` changes the
scenario in every row (e.g. ``--set tpm.update=independent --set tpm.prediction=diffusion``, the
belief before issue 8's belief work).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from swarmsearch import load_scenario
from swarmsearch.cli.common import parse_set
from swarmsearch.core.sim import Simulator
from swarmsearch.experiments.stats import mean_ci
from swarmsearch.runner import build_planner

WORLDS = ("as-is", "freeze", "static", "static-belief")


class FreezeAtDetection(Simulator):
    """A simulator whose targets stop moving at their first true detection."""

    def step(self, actions):  # noqa: D102 - the parent's step, then the seen targets put back
        seen = np.flatnonzero(self.first_detected >= 0)
        keep = self.targets.xy[seen].copy()
        info = super().step(actions)
        if seen.size:
            ts = self.targets
            ts.offset[seen] = keep - ts.ref_xy[ts.group[seen]]
        return info


def _world(scenario: str, world: str, sets: dict):
    sc = load_scenario(scenario)
    if sets:
        sc = sc.with_updates(**sets)
    if world in ("static", "static-belief"):
        d = sc.model_dump(by_alias=True)
        speed = max(float(f["speed_kmh"]) for f in d["formations"])
        for f in d["formations"]:
            f["speed_kmh"] = 0.0
        if world == "static-belief" and d["tpm"].get("diffusion_speed_kmh") is None:
            d["tpm"]["diffusion_speed_kmh"] = speed
        sc = type(sc).model_validate(d)
    return sc, (FreezeAtDetection if world == "freeze" else Simulator)


def _one(args: tuple) -> tuple[float, float, float]:
    scenario, world, planner, seed, episode, step, sets = args
    sc, sim_cls = _world(scenario, world, sets)
    sim = sim_cls(sc, seed, episode, record=False)
    p = build_planner(sc, planner, seed, episode, None, sim)
    for _ in range(sim.steps):
        sim.step(p.plan(sim.observe(with_truth=p.needs_truth)).actions)
    ff, fd = sim.first_found, sim.first_detected
    all_found = float(ff.max()) if (ff >= 0).all() else float("inf")
    return (float(((ff >= 0) & (ff <= step)).sum()), float(((fd >= 0) & (fd <= step)).sum()),
            all_found)


def _ci(x: np.ndarray) -> str:
    _, mean, _, lo, hi = mean_ci(x)  # the report's Student-t interval
    return f"{mean:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--planner", default="lookahead")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--step", type=int, default=180)
    ap.add_argument("--worlds", default=",".join(WORLDS))
    ap.add_argument("--oracle", action="store_true", help="add the oracle's row (as-is world)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario change for every row, e.g. tpm.update=independent")
    a = ap.parse_args()
    sets = parse_set(tuple(a.set))  # the CLI's own --set reading (TOML values)
    worlds = [w.strip() for w in a.worlds.split(",") if w.strip()]
    for w in worlds:
        if w not in WORLDS:
            ap.error(f"--worlds: unknown world {w!r}; choose from {', '.join(WORLDS)}")
    rows = [(w, a.planner) for w in worlds] + ([("as-is", "oracle")] if a.oracle else [])
    base = None
    print(f"{a.scenario}, {a.runs} paired episodes (seed {a.seed}), by step {a.step}")
    print(f"{'world':14s} {'planner':10s} {'declared':>9s} {'detected':>9s} {'median all':>10s}"
          "  declared - as-is (95% CI)")
    with ProcessPoolExecutor(a.workers) as ex:
        for world, planner in rows:
            out = np.array(list(ex.map(_one, [(a.scenario, world, planner, a.seed, e, a.step,
                                               sets) for e in range(a.runs)])))
            med = np.median(out[:, 2])
            line = (f"{world:14s} {planner:10s} {out[:, 0].mean():9.2f} {out[:, 1].mean():9.2f} "
                    f"{(f'{med:.0f}' if np.isfinite(med) else 'never'):>10s}")
            if base is None and planner == a.planner and world == "as-is":
                base = out[:, 0]
            elif base is not None:
                line += "  " + _ci(out[:, 0] - base)
            print(line, flush=True)


if __name__ == "__main__":
    main()
