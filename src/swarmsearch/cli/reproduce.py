"""``swarmsearch reproduce``: the paper's experiments and the report, in one command."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..experiments import reproduce as R
from ..experiments.report import write_report
from ..experiments.store import StoreError, open_store
from .common import (
    MAX_RUNS,
    MAX_SEED,
    MAX_WORKERS,
    BadInput,
    check_output_dir,
    check_scheduler,
    parse_planners,
    sweep_into,
)


@click.command()
@click.option("--runs", "-n", type=click.IntRange(min=1, max=MAX_RUNS),
              help=f"episodes per planner of paper-s1/s2 [default: {R.RUNS}; --quick: "
                   f"{R.QUICK_RUNS}]")
@click.option("--s3-runs", type=click.IntRange(min=1, max=MAX_RUNS),
              help=f"episodes of paper-s3 and paper-s3-norules [default: min({R.S3_RUNS}, runs)]")
@click.option("--quick", is_flag=True,
              help=f"a few dozen runs ({R.QUICK_RUNS}) of everything: minutes, not the full size")
@click.option("--out", "out", type=click.Path(file_okay=False), default="runs/reproduce",
              show_default=True, help="directory for the store (OUT/store) and the report")
@click.option("--planners", "-p", metavar="P1,P2,...",
              help="planners for paper-s1/s2: names, module:Class or file.py:Class [default: "
                   "every built-in planner]")
@click.option("--workers", "-w", type=click.IntRange(min=1, max=MAX_WORKERS),
              help="local worker processes [default: all cores]")
@click.option("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster")
@click.option("--seed", default=R.REPORTING_SEED, show_default=True,
              type=click.IntRange(min=0, max=MAX_SEED),
              help=f"root seed: the reporting seed by default; the planners were tuned on "
                   f"{R.TUNING_SEED}")
@click.option("--steps", type=click.IntRange(min=1),
              help="shorten every episode (for trials; the paper's are 200 steps)")
@click.option("--new", is_flag=True,
              help="discard the results of a different sweep in OUT/store and start again")
@click.option("--quiet", "-q", is_flag=True, help="no progress bar or result lines")
def reproduce(runs: int | None, s3_runs: int | None, quick: bool, out: str, planners: str | None,
              workers: int | None, scheduler: str | None, seed: int, steps: int | None,
              new: bool, quiet: bool) -> None:
    """Sweep paper-s1 and paper-s2 (every built-in planner, or --planners) and paper-s3 with
    its rules-off twin (RI-MAC if registered, else greedy, lookahead and both bounds, oracle
    and oracle-detect), then write OUT/report.md.  The episodes come from the reporting root seed
    (11) unless --seed says otherwise.

    Rerunning resumes the store; the report is rewritten from it each time.
    """
    check_scheduler(scheduler, workers)
    n = runs if runs is not None else (R.QUICK_RUNS if quick else R.RUNS)
    names = parse_planners(planners) if planners else None
    spec = R.reproduce_spec(runs=n, s3_runs=s3_runs, seed=seed, steps=steps, planners=names)
    store_dir = check_output_dir(Path(out) / "store", "--out")
    t0 = time.perf_counter()
    outcome = sweep_into(spec, store_dir, workers=workers, scheduler=scheduler,
                            task_size=None, new=new, quiet=quiet)
    t1 = time.perf_counter()
    try:
        path = write_report(open_store(store_dir), out)
    except StoreError as exc:
        raise BadInput(str(exc)) from None
    t2 = time.perf_counter()
    if not quiet:
        missing = R.missing_paper_planners()
        click.echo(
            f"reproduce: {outcome.computed} episodes computed ({outcome.already} already stored) "
            f"in {t1 - t0:.1f} s, report in {t2 - t1:.1f} s -> {path}"
        )
        if missing:
            click.echo(f"reproduce: not registered, so not in the report: {', '.join(missing)}")
