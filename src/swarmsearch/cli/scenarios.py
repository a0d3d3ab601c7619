"""``swarmsearch scenarios | show | validate | planners``."""

from __future__ import annotations

import click

from .. import resources
from ..config import builtin_names, load_scenario
from ..planners import REGISTRY, origin, planner_names, plugin_errors
from .common import resolve_scenario


@click.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    for name in builtin_names():
        sc = load_scenario(name)
        click.echo(f"{name:<18} {sc.description}")


@click.command()
@click.argument("scenario")
def show(scenario: str) -> None:
    """Print the resolved TOML of SCENARIO (a built-in name or a path), ready to copy and edit."""
    click.echo(resolve_scenario(scenario).to_toml(), nl=False)


@click.command()
@click.argument("file")
def validate(file: str) -> None:
    """Validate a scenario FILE; prints every problem with its dotted path (exit 2 if any)."""
    sc = resolve_scenario(file)
    est = resources.estimate(sc)
    click.echo(
        f"ok: {sc.name}: {len(sc.uavs)} UAVs, {sc.n_targets} targets, {sc.steps} steps, "
        f"{sc.area.nx}x{sc.area.ny} cells, rules {'on' if sc.association.enabled else 'off'}; "
        f"{resources.describe(est, record=True)}"
    )
    for field, _, msg in resources.problems(sc, record=True):
        click.echo(f"note: {field}: {msg}", err=True)


@click.command()
def planners() -> None:
    """List the registered planners: the built-ins, then the installed plugins with the
    distribution they come from (group swarmsearch.planners; docs/plugins.md).

    A plugin that cannot be used is named on stderr with the reason; the others still work.
    """
    names = planner_names()
    builtin = [n for n in names if origin(n).builtin]
    others = [n for n in names if not origin(n).builtin]
    for name in builtin + others:
        cls = REGISTRY[name]
        tag = " [bound]" if cls.needs_truth else ""
        where = origin(name)
        src = "" if where.builtin else f"  ({where.kind}: {where.describe()})"
        click.echo(f"{name:<14} {cls.description}{tag}{src}")
    for _, why in sorted(plugin_errors().items()):
        click.echo(f"warning: {why}", err=True)
    click.echo("note: `greedy` plans with value-to-go since 2026-12-14; the one-step greedy of "
               "earlier scripts and stores is now `myopic` (CHANGELOG.md)", err=True)
