"""``swarmsearch sweep``: a resumable Monte Carlo sweep into a store (and the registration of the
experiment commands: sweep, report, reproduce)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import click

from .. import resources
from ..experiments.spec import SweepSpec
from ..experiments.store import StoreError, open_for_sweep
from ..experiments.sweep import SweepError, SweepOutcome, make_backend, run_sweep
from ..planners import get_planner_class
from .common import (
    MAX_RUNS,
    MAX_SEED,
    MAX_WORKERS,
    BadInput,
    check_output_dir,
    refuse_duplicates,
    resolve_scenario,
)

_ADDRESS = re.compile(r"^[a-z][a-z0-9+.-]*://[^\s/:]+(:\d+)?/?$")


def parse_planners(text: str) -> list[str]:
    """``--planners a,b,c`` -> names (each must be registered, and named once)."""
    names = [p.strip() for p in text.split(",") if p.strip()]
    if not names:
        raise BadInput(f"--planners: expected a comma-separated list of planners, got {text!r}")
    for n in names:
        get_planner_class(n)  # unknown -> ScenarioError -> exit 2
    refuse_duplicates("--planners", names)
    return names


def check_scheduler(address: str | None, workers: int | None) -> None:
    if address is None:
        return
    if not _ADDRESS.match(address):
        raise BadInput(f"--scheduler: expected an address like tcp://host:port, got {address!r}")
    if workers is not None:
        raise BadInput(
            f"--workers: {workers} cannot be used with --scheduler (the cluster's workers run "
            "the tasks)"
        )


def execute_sweep(
    spec: SweepSpec,
    store_dir: str | Path,
    *,
    workers: int | None,
    scheduler: str | None,
    task_size: int | None,
    new: bool,
    quiet: bool,
) -> SweepOutcome:
    """Connect the backend, open the store, run the sweep with a progress bar; CLI errors.

    Raises:
        BadInput: the store refuses this configuration, or the scheduler cannot be reached.
        click.ClickException: a task failed (exit 1); finished episodes stay in the store.
    """
    backend = make_backend(workers, scheduler)
    bar = None
    try:
        try:
            be = backend.__enter__()
        except SweepError as exc:
            raise BadInput(f"--scheduler: {exc}") from None
        except (OSError, TimeoutError) as exc:
            raise BadInput(f"--scheduler: cannot reach {scheduler!r}: {exc}") from None
        try:
            with open_for_sweep(store_dir, spec, new=new) as store:
                show = not quiet and sys.stderr.isatty()
                if store.repaired and not quiet:
                    stems = sorted({d.stem for d in store.repaired})
                    click.echo(
                        f"repair: {len(stems)} damaged task(s) deleted, their episodes are "
                        "recomputed:\n" + "\n".join(f"  {d.path}: {d.reason}"
                                                    for d in store.repaired[:10]), err=True)

                def start(todo: int, already: int) -> None:
                    nonlocal bar
                    if show and todo:
                        from tqdm import tqdm

                        bar = tqdm(total=todo, unit="ep", desc="episodes", file=sys.stderr,
                                   dynamic_ncols=True, smoothing=0.1)

                def task(n: int) -> None:
                    if bar is not None:
                        bar.update(n)

                try:
                    outcome = run_sweep(store, be, task_size, on_start=start, on_task=task)
                except KeyboardInterrupt:
                    if bar is not None:
                        bar.close()
                    done = store.status().n_done
                    click.echo(f"interrupted: {done} finished episodes are safe in {store_dir}; "
                               "rerun the same command to resume", err=True)
                    sys.exit(130)
        except StoreError as exc:
            raise BadInput(str(exc)) from None
        except SweepError as exc:
            raise click.ClickException(f"{exc} (finished episodes are kept; fix and rerun to "
                                       "resume)") from None
    finally:
        if bar is not None:
            bar.close()
        backend.__exit__(None, None, None)
    return outcome


@click.command()
@click.argument("scenarios", nargs=-1, required=True)
@click.option("--planners", "-p", "planners", required=True, metavar="P1,P2,...",
              help="comma-separated registered planners (see `swarmsearch planners`)")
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
    out = execute_sweep(spec, store, workers=workers, scheduler=scheduler, task_size=task_size,
                        new=new, quiet=quiet)
    if not quiet:
        total = out.computed + out.already
        click.echo(
            f"sweep: {out.computed} episodes computed in {out.tasks} tasks on the {out.backend} "
            f"backend ({out.already} were already stored); {total} episodes in {store}"
        )


def register(group: click.Group) -> None:
    """Add the experiment commands (sweep, report, reproduce) to the CLI group."""
    from .report import report
    from .reproduce import reproduce

    group.add_command(sweep)
    group.add_command(report)
    group.add_command(reproduce)
