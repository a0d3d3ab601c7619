"""``swarmsearch bench``: planning speed of the swarm planners on this machine."""

from __future__ import annotations

import json

import click

from ..bench import (
    BENCH_DEFAULT,
    bench_comms,
    bench_vector,
    format_comms,
    format_report,
    format_vector,
    run_bench,
)
from ..optimality import CONTESTANTS, format_optimality, run_optimality
from ..planners import resolve


@click.command()
@click.option("--json", "as_json", is_flag=True, help="print one JSON object instead of a table")
@click.option(
    "--planner",
    "-p",
    "planners",
    multiple=True,
    help=f"planner to time: a name or module:Class (repeatable; default: "
    f"{', '.join(BENCH_DEFAULT)})",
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
    help="also time, with an empty numba cache, a fresh process's first simulator step and the "
    "tiny reproduction that compiles every kernel (`reproduce --runs 2 --s3-runs 2 --steps 5`), "
    "then both warm (~3 min)",

)
@click.option(
    "--comms",
    is_flag=True,
    help="also time Simulator.step under own beliefs ([comms] belief = 'own') against the "
    "shared map, the memory per UAV map, and the scaling in UAVs on 160² (about a minute)",
)
@click.option(
    "--vector",
    is_flag=True,
    help="also time the vectorised RL env (agent-steps/s, observations included) for the full "
    "and the 11x11 window observation, 1..64 envs, one and two worker processes (~2 minutes)",
)
@click.option(
    "--optimality",
    is_flag=True,
    help="instead of timing: each optimiser's plan as a fraction of the beam reference on "
    "single-UAV static maps (see docs/performance.md)",
)
@click.option(
    "--budget",
    default=10_000,
    show_default=True,
    type=click.IntRange(min=1, max=10_000_000),
    help="--optimality: evaluations per decision of the contestants",
)
@click.option(
    "--ref-budget",
    default=1_000_000,
    show_default=True,
    type=click.IntRange(min=1, max=10_000_000),
    help="--optimality: evaluations of the beam reference",
)
@click.option(
    "--horizon",
    default=19,
    show_default=True,
    type=click.IntRange(min=1, max=50),
    help="--optimality: moves per plan",
)
@click.option(
    "--seeds",
    default=3,
    show_default=True,
    type=click.IntRange(min=1),
    help="--optimality: seeds per randomised planner",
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
    comms: bool,
    vector: bool,
    optimality: bool,
    budget: int,
    ref_budget: int,
    horizon: int,
    seeds: int,
) -> None:
    """Time the planners (ms per decision, median and p90; ns per candidate-path step; the
    compiled kernels against the NumPy reference) and the simulator (µs per step, the RL
    environments' step rates, the grid × fleet scaling table, optionally the cold start),
    with the machine.  With --optimality: how close each optimiser gets to the best plan
    instead."""
    names = () if no_planners else (planners or (CONTESTANTS if optimality else BENCH_DEFAULT))
    names = tuple(resolve(n) for n in names)  # unknown names or bad specs: exit 2
    if optimality:
        rep = run_optimality(
            names, budget=budget, ref_budget=ref_budget, horizon=horizon, seeds=seeds
        )
        click.echo(json.dumps(rep) if as_json else format_optimality(rep))
        return
    rep = run_bench(names, scenario, decisions, reference_decisions, seed, simulator=simulator,
                    scaling=scaling, cold=cold)
    if comms:
        rep["comms"] = bench_comms(scenario)
    if vector:
        rep["vector"] = bench_vector(scenario)
    if as_json:
        click.echo(json.dumps(rep))
    else:
        click.echo(format_report(rep))
        if comms:
            click.echo(format_comms(rep["comms"]))
        if vector:
            click.echo(format_vector(rep["vector"]) if rep["vector"] else
                       "vectorised env: not timed (needs the rl extra)")
