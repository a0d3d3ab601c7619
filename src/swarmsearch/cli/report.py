"""``swarmsearch report``: report.md, figures and CSV tables from a store."""

from __future__ import annotations

from pathlib import Path

import click

from ..experiments.report import write_report
from ..experiments.store import StoreError, open_store
from .common import BadInput, check_output_dir


@click.command()
@click.argument("store", type=click.Path(file_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False),
              help="output directory [default: STORE/report]")
@click.option("--force", is_flag=True, help="replace an earlier report in --out")
@click.option("--partial", is_flag=True,
              help="report on an incomplete store (the report says so at the top)")
@click.option("--no-examples", is_flag=True,
              help="skip the prior maps and example trajectories (no episode is rerun)")
@click.option("--quiet", "-q", is_flag=True, help="no result line")
def report(store: str, out: str | None, force: bool, partial: bool, no_examples: bool,
           quiet: bool) -> None:
    """Write report.md (paper's tables beside ours), figures/*.png and tables/*.csv for STORE.

    STORE is a directory written by `swarmsearch sweep` or `swarmsearch reproduce`. An
    incomplete store (a sweep that was killed) is refused unless --partial.
    """
    out_dir = Path(out) if out else Path(store) / "report"
    check_output_dir(out_dir, "--out")
    if (out_dir / "report.md").exists() and not force:
        raise BadInput(f"--out: {out_dir} already holds report.md; choose another directory or "
                       "pass --force to replace it")
    try:
        st = open_store(store)
        damage = st.status()
        if damage.damaged:
            raise BadInput(
                f"{store}: damaged store: {len(damage.damaged)} committed file(s) do not match "
                f"the manifest:\n{damage.describe_damage()}\nrerun the sweep that wrote it (the "
                "same command) to recompute exactly the damaged tasks"
            )
        path = write_report(st, out_dir, partial=partial, examples=not no_examples)
    except StoreError as exc:
        raise BadInput(str(exc)) from None
    if not quiet:
        click.echo(f"report: {path}")
