"""``swarmsearch view``: a run directory (or two) as one self-contained HTML replay."""

from __future__ import annotations

import webbrowser
from pathlib import Path

import click

from ..viewer import RunDirError, write_replay
from .common import BadInput


def default_out(run_dirs: list[Path]) -> Path:
    """RUN_DIR/replay.html, or RUN_DIR/compare-<name of RUN_DIR_B>.html for two runs."""
    if len(run_dirs) == 1:
        return run_dirs[0] / "replay.html"
    return run_dirs[0] / f"compare-{run_dirs[1].resolve().name}.html"


@click.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.argument("run_dir_b", required=False, type=click.Path(path_type=Path))
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="HTML file to write [default: RUN_DIR/replay.html, or RUN_DIR/compare-<B>.html]",
)
@click.option("--open", "open_", is_flag=True, help="open the page in the default browser")
@click.option("--quiet", "-q", is_flag=True, help="no result line")
def view(run_dir: Path, run_dir_b: Path | None, out: Path | None, open_: bool, quiet: bool) -> None:
    """Write an HTML replay of RUN_DIR (a `swarmsearch run --out` directory).

    With RUN_DIR_B too (e.g. another planner on the same seed), both runs play side by side on one
    slider. The page is one self-contained file (no network): scrub the steps, switch TPM layers,
    hover a cell for its probability and readings. An existing file at --out is replaced.
    """
    dirs = [run_dir] + ([run_dir_b] if run_dir_b is not None else [])
    target = out if out is not None else default_out(dirs)
    if target.exists() and target.is_dir():
        raise BadInput(f"--out: {target} is a directory; give a file name such as replay.html")
    try:
        path = write_replay(dirs, target)
    except RunDirError as exc:
        raise BadInput(str(exc)) from None
    if not quiet:
        size = path.stat().st_size / 1e6
        click.echo(f"replay of {' and '.join(str(d) for d in dirs)} -> {path} ({size:.1f} MB)")
    if open_:
        webbrowser.open(path.resolve().as_uri())
