"""``swarmsearch sweep``: a resumable Monte Carlo sweep into a store.

A thin caller of :func:`swarmsearch.experiments.sweep.execute_sweep` (through
:func:`.common.sweep_into`, which turns its errors into exit codes)."""

from __future__ import annotations

import click

from .. import resources
from ..experiments.spec import SweepSpec
from .common import (
    MAX_RUNS,
    MAX_SEED,
    MAX_WORKERS,
    check_output_dir,
    check_scheduler,
    parse_planners,
    refuse_duplicates,
    resolve_scenario,
    sweep_into,
)


@click.command()
@click.argument("scenarios", nargs=-1, required=True)
@click.option("--planners", "-p", "planners", required=True, metavar="P1,P2,...",
              help="comma-separated planners: registered names (see `swarmsearch planners`), "
                   "module:Class or path/to/file.py:Class")
@click.option("--runs", "-n", type=click.IntRange(min=1, max=MAX_RUNS), default=100,
              show_default=True,
              help="episodes per scenario × planner (episodes 0..N-1)")
@click.option("--store", "store", required=True, type=click.Path(file_okay=False),
              help="store directory (created; an existing store of the same sweep is resumed)")
@click.option("--workers", "-w", type=click.IntRange(min=1, max=MAX_WORKERS),
              help="local worker processes [default: all cores]")
@click.option("--scheduler", metavar="ADDRESS",
              help="run on an existing Dask cluster, e.g. tcp://127.0.0.1:8786")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0, max=MAX_SEED),
              help="root seed")
@click.option("--steps", type=click.IntRange(min=1), help="override every scenario's steps")
@click.option("--no-rules", is_flag=True, help="switch the association rules off")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="override a scenario value by dotted path (every scenario)")
@click.option("--task-size", type=click.IntRange(min=1),
              help="episodes per task [default: about 8 tasks per worker, at most 20]")
@click.option("--new", is_flag=True,
              help="discard the results of a different sweep in --store and start again")
@click.option("--quiet", "-q", is_flag=True, help="no progress bar or result line")
def sweep(
    scenarios: tuple[str, ...], planners: str, runs: int, store: str, workers: int | None,
    scheduler: str | None, seed: int, steps: int | None, no_rules: bool, sets: tuple[str, ...],
    task_size: int | None, new: bool, quiet: bool,
) -> None:
    """Run every PLANNER on episodes 0..N-1 of every SCENARIO into the store --store.

    SCENARIO is a built-in name or a TOML path. Episode e of a scenario is the same world for
    every planner (common random numbers). Rerunning the same command resumes: only missing
    episodes are computed. A different configuration against an existing store is refused
    unless --new. See docs/experiments.md.
    """
    check_scheduler(scheduler, workers)
    names = parse_planners(planners)
    resolved = [resolve_scenario(s, sets, no_rules, steps) for s in scenarios]
    refuse_duplicates("SCENARIO", [sc.name for sc in resolved])
    for sc in resolved:
        resources.check(sc, record=False)
    check_output_dir(store, "--store")
    spec = SweepSpec.build(seed, [(resolved, names, runs)])
    out = sweep_into(spec, store, workers=workers, scheduler=scheduler, task_size=task_size,
                        new=new, quiet=quiet)
    if not quiet:
        total = out.computed + out.already
        click.echo(
            f"sweep: {out.computed} episodes computed in {out.tasks} tasks on the {out.backend} "
            f"backend ({out.already} were already stored); {total} episodes in {store}"
        )

