"""Shared CLI plumbing: error reporting (exit 2, no traceback) and scenario options."""

from __future__ import annotations

import os
import re
import sys
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ..config import Scenario, ScenarioError, load_scenario
from ..planners import PlanningError, resolve, validate_planner_tables

if TYPE_CHECKING:
    from ..experiments.spec import SweepSpec
    from ..experiments.sweep import SweepOutcome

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
        except PlanningError as exc:  # a planner (a plugin) broke the contract of docs/plugins.md
            click.echo(f"error: {exc} (the planner contract: docs/plugins.md)", err=True)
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


def positive_ints(text: str, option: str, what: str) -> list[int]:
    """Comma-separated whole numbers >= 1, e.g. ``40,120``; BadInput naming ``option`` and the
    item otherwise (``what``: the message's example, e.g. ``steps like 40,120``)."""
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item.isdigit() or int(item) < 1:
            raise BadInput(f"{option}: expected {what}, got {item!r} in {text!r}")
        out.append(int(item))
    return out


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


_ADDRESS = re.compile(r"^[a-z][a-z0-9+.-]*://[^\s/:]+(:\d+)?/?$")


def parse_planners(text: str) -> list[str]:
    """``--planners a,b,c`` -> registered names, each given once.  An item is a registered
    name (a built-in or an installed plugin) or a spec, ``module:Class`` or
    ``path/to/file.py:Class``, loaded here (docs/plugins.md)."""
    refs = [p.strip() for p in text.split(",") if p.strip()]
    if not refs:
        raise BadInput(f"--planners: expected a comma-separated list of planners, got {text!r}")
    names = [resolve(r) for r in refs]  # unknown or broken -> ScenarioError -> exit 2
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


def sweep_into(
    spec: SweepSpec,
    store_dir: str | Path,
    *,
    workers: int | None,
    scheduler: str | None,
    task_size: int | None,
    new: bool,
    quiet: bool,
) -> SweepOutcome:
    """:func:`~swarmsearch.experiments.sweep.execute_sweep` with the CLI's progress bar, messages
    and exit codes.

    Raises:
        BadInput: the store refuses this configuration, or the scheduler cannot be reached.
        click.ClickException: a task failed (exit 1); finished episodes stay in the store.
        SystemExit: 130 on Ctrl-C, after saying how to resume.
    """
    from ..experiments.store import StoreError
    from ..experiments.sweep import BackendError, SweepError, SweepInterrupted, execute_sweep

    def log(msg: str) -> None:
        click.echo(msg, err=True)

    try:
        return execute_sweep(spec, store_dir, workers=workers, scheduler=scheduler,
                             task_size=task_size, new=new,
                             progress=not quiet and sys.stderr.isatty(),
                             log=None if quiet else log)
    except BackendError as exc:
        raise BadInput(f"--scheduler: {exc}") from None
    except StoreError as exc:
        raise BadInput(str(exc)) from None
    except PlanningError as exc:  # a planner broke the contract: the planner is bad input
        raise BadInput(f"{exc} (the planner contract: docs/plugins.md; finished episodes are "
                       "kept)") from None
    except SweepError as exc:
        raise click.ClickException(f"{exc} (finished episodes are kept; fix and rerun to "
                                   "resume)") from None
    except SweepInterrupted as exc:
        click.echo(f"interrupted: {exc.done} finished episodes are safe in {store_dir}; "
                   "rerun the same command to resume", err=True)
        sys.exit(130)
