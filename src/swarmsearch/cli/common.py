"""Shared CLI plumbing: error reporting (exit 2, no traceback) and scenario options."""

from __future__ import annotations

import os
import sys
import tomllib
from pathlib import Path
from typing import Any

import click

from ..config import Scenario, ScenarioError, load_scenario
from ..planners import validate_planner_tables

EXIT_BAD_INPUT = 2
MAX_RUNS = 1_000_000
"""Most episodes per scenario × planner a sweep accepts (``--runs``)."""
MAX_WORKERS = 64
"""Most local worker processes (``--workers``); use a Dask ``--scheduler`` beyond that."""
MAX_SEED = 2**63 - 1
"""Largest root seed (it is stored as a 64-bit integer)."""


class SwarmGroup(click.Group):
    """A click group that turns :class:`ScenarioError` (and other bad input) into exit 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ScenarioError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)
        except BadInput as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)


class BadInput(click.ClickException):
    """Bad input detected by a command: message to stderr, exit 2."""

    exit_code = EXIT_BAD_INPUT


def parse_set(values: tuple[str, ...]) -> dict[str, Any]:
    """``--set key.path=VALUE`` pairs; VALUE is read as a TOML value (bare words as strings)."""
    out: dict[str, Any] = {}
    for item in values:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise BadInput(f"--set: expected KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def resolve_scenario(
    name: str, sets: tuple[str, ...] = (), no_rules: bool = False, steps: int | None = None
) -> Scenario:
    """Load a scenario by name or path, apply ``--set`` overrides, and validate everything."""
    sc = load_scenario(name)
    changes = parse_set(sets)
    if no_rules:
        changes["association.enabled"] = False
    if steps is not None:
        changes["steps"] = steps
    if changes:
        sc = sc.with_updates(**changes)
    validate_planner_tables(sc)
    return sc


def check_output_dir(path: str | Path, option: str) -> Path:
    """Refuse an output directory that cannot be created or written, before any work starts.

    Nothing is created: the first existing ancestor must be a writable directory.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise BadInput(f"{option}: {p} exists and is not a directory")
    probe = p
    while not probe.exists():
        if probe.is_symlink():
            raise BadInput(f"{option}: {p} cannot be created: {probe} is a dangling link")
        probe = probe.parent
    if not probe.is_dir():
        raise BadInput(f"{option}: {p} cannot be created: {probe} is a file, not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise BadInput(f"{option}: {p} cannot be written: no write permission on {probe}")
    return p


def refuse_duplicates(option: str, names: list[str]) -> None:
    """``--planners greedy,greedy`` is a mistake, not a wish for twice the work."""
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BadInput(f"{option}: {dup[0]!r} is given twice; name each once")
