"""``swarmsearch sensitivity``: how an outcome moves with a scenario's values (one factor at a
time, or Morris screening), on the resumable store.  A thin caller of
:func:`swarmsearch.experiments.sensitivity.run_sensitivity`."""

from __future__ import annotations

import shlex
import sys
import time

import click

from ..experiments import sensitivity as S
from .common import (
    MAX_RUNS,
    MAX_SEED,
    MAX_WORKERS,
    BadInput,
    check_output_dir,
    check_scheduler,
    parse_planners,
    positive_ints,
    resolve_scenario,
    sweep_into,
)


def _steps_list(text: str | None, option: str) -> list[int] | None:
    return None if text is None else positive_ints(text, option, "steps like 40,120")


@click.command()
@click.argument("scenarios", nargs=-1, required=True, metavar="SCENARIO [SCENARIO_B]")
@click.option("--planners", "-p", "planners", required=True, metavar="P1,P2,...",
              help="comma-separated registered planners")
@click.option("--runs", "-n", type=click.IntRange(min=1, max=MAX_RUNS), required=True,
              help="paired episodes per design point (episodes 0..N-1 at every point)")
@click.option("--factor", "-f", "factors", multiple=True, required=True,
              metavar="KEY=V1,V2,...|KEY=LO:HI",
              help="a --set key and its levels (oat), or a range or choices (morris); repeat")
@click.option("--design", type=click.Choice(S.DESIGNS), default="oat", show_default=True,
              help="oat: each level against the scenario's own value; morris: screening")
@click.option("--store", "store", required=True, type=click.Path(file_okay=False),
              help="store directory (an existing store of the same sensitivity is resumed)")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="directory for sensitivity.csv / .json / .md and figures/")
@click.option("--steps", type=click.IntRange(min=1), help="override every scenario's steps")
@click.option("--at", "at", metavar="T1,T2,...",
              help="steps whose counts are the outcomes [default: every 20 steps and the last]")
@click.option("--versus", metavar="P1,P2,...",
              help="the outcome of each other planner is it minus the best of these planners")
@click.option("--trajectories", type=click.IntRange(min=2, max=1000), default=10,
              show_default=True, help="morris: trajectories r (r (k + 1) design points)")
@click.option("--levels", "morris_levels", type=click.IntRange(min=2, max=100), default=4,
              show_default=True, help="morris: grid levels p (even)")
@click.option("--seed", default=S.REPORTING_SEED, show_default=True,
              type=click.IntRange(min=0, max=MAX_SEED),
              help="root seed (the reporting seed; 0 is the tuning seed)")
@click.option("--workers", "-w", type=click.IntRange(min=1, max=MAX_WORKERS),
              help="local worker processes [default: all cores]")
@click.option("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster")
@click.option("--new", is_flag=True,
              help="discard the results of a different sweep in --store and start again")
@click.option("--quiet", "-q", is_flag=True, help="no progress bar or result line")
def sensitivity(scenarios: tuple[str, ...], planners: str, runs: int, factors: tuple[str, ...],
                design: str, store: str, out: str, steps: int | None, at: str | None,
                versus: str | None, trajectories: int, morris_levels: int, seed: int,
                workers: int | None, scheduler: str | None, new: bool, quiet: bool) -> None:
    """How PLANNERS' counts on SCENARIO move with its values.

    Each --factor is a key that --set accepts with its levels. With SCENARIO_B the outcome is
    the per-episode difference SCENARIO - SCENARIO_B (e.g. paper-s2 paper-s1: the rules'
    effect). Every design point flies the same episodes (common random numbers). Writes
    OUT/sensitivity.csv, OUT/sensitivity.md and OUT/figures/tornado_*.png; rerunning the same
    command resumes the store. See docs/experiments.md, "Sensitivity".
    """
    check_scheduler(scheduler, workers)
    if len(scenarios) > 2:
        raise BadInput(f"SCENARIO: at most two scenarios (A and B for A - B), got "
                       f"{len(scenarios)}: {' '.join(scenarios)}")
    names = parse_planners(planners)
    rivals = parse_planners(versus) if versus else []
    bases = [resolve_scenario(s) for s in scenarios]
    try:
        facs = [S.parse_factor(f) for f in factors]
        d = S.build_design(bases, names, facs, runs, design=design, seed=seed, steps=steps,
                           at=_steps_list(at, "--at"), versus=rivals,
                           trajectories=trajectories, morris_levels=morris_levels)
    except S.SensitivityError as exc:
        raise BadInput(str(exc)) from None
    check_output_dir(store, "--store")
    check_output_dir(out, "--out")
    t0 = time.perf_counter()
    outcome = sweep_into(d.spec(), store, workers=workers, scheduler=scheduler, task_size=None,
                         new=new, quiet=quiet)
    t1 = time.perf_counter()
    from ..experiments.store import StoreError, open_store

    try:
        table = S.analyse(d, open_store(store).read_steps())
    except StoreError as exc:
        raise BadInput(str(exc)) from None
    command = "swarmsearch sensitivity " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 2 and sys.argv[1] == "sensitivity" else None
    paths = S.write_outputs(d, table, out, command=command)
    if not quiet:
        click.echo(
            f"sensitivity: {len(d.points)} design points × {len(d.bases)} scenario(s) × "
            f"{len(names)} planner(s) × {runs} episodes; {outcome.computed} computed "
            f"({outcome.already} already stored) in {t1 - t0:.1f} s -> {paths['md']}"
        )
