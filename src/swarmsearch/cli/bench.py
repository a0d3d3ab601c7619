"""``swarmsearch bench``: planning speed of the swarm planners on this machine."""

from __future__ import annotations

import json

import click

from ..bench import SWARM, format_report, run_bench
from ..planners import get_planner_class


@click.command()
@click.option("--json", "as_json", is_flag=True, help="print one JSON object instead of a table")
@click.option(
    "--planner",
    "-p",
    "planners",
    multiple=True,
    help=f"planner to time (repeatable; default: {', '.join(SWARM)})",
)
@click.option(
    "--decisions",
    default=60,
    show_default=True,
    type=click.IntRange(min=1),
    help="decisions timed per planner",
)
@click.option(
    "--reference-decisions",
    default=8,
    show_default=True,
    type=click.IntRange(min=0),
    help="decisions timed with the NumPy reference (0: skip the speed-up)",
)
@click.option("--scenario", default="paper-s2", show_default=True, help="scenario to time on")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@click.option(
    "--no-planners", is_flag=True, help="skip the planners (time only the simulator and envs)"
)
@click.option(
    "--simulator/--no-simulator",
    default=True,
    show_default=True,
    help="time Simulator.step (compiled and NumPy reference) and the RL environments",
)
@click.option(
    "--scaling/--no-scaling",
    default=True,
    show_default=True,
    help="time the step on grids 40²..320² with 1..64 UAVs",
)
@click.option(
    "--cold",
    is_flag=True,
    help="also time a fresh process compiling the simulator with an empty numba cache (~20 s)",
)
def bench(
    as_json: bool,
    planners: tuple[str, ...],
    decisions: int,
    reference_decisions: int,
    scenario: str,
    seed: int,
    no_planners: bool,
    simulator: bool,
    scaling: bool,
    cold: bool,
) -> None:
    """Time the planners (ms per decision, median and p90; ns per candidate-path step; the
    compiled kernels against the NumPy reference) and the simulator (µs per step, the RL
    environments' step rates, the grid × fleet scaling table, optionally the cold start),
    with the machine."""
    names = () if no_planners else (planners or SWARM)
    for n in names:
        get_planner_class(n)  # unknown names: exit 2 with the registered list
    rep = run_bench(names, scenario, decisions, reference_decisions, seed, simulator=simulator,
                    scaling=scaling, cold=cold)
    if as_json:
        click.echo(json.dumps(rep))
    else:
        click.echo(format_report(rep))
