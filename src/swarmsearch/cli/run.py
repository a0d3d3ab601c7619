"""``swarmsearch run``: one episode, written to a directory."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from .. import resources
from ..io import write_json, write_trace
from ..planners import resolve
from ..runner import run_episode
from .common import MAX_SEED, BadInput, check_output_dir, resolve_scenario

OUTPUTS = ("summary.json", "trace.npz", "map.png", "search.gif", "replay.html")


@click.command()
@click.argument("scenario")
@click.option("--planner", "-p", default="lawnmower", show_default=True,
              help="registered planner, module:Class or path/to/file.py:Class")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0, max=MAX_SEED),
              help="root seed")
@click.option("--steps", type=click.IntRange(min=1), help="override the scenario's steps")
@click.option("--out", "out", type=click.Path(file_okay=False), help="output directory")
@click.option("--animate", is_flag=True, help="also write search.gif")
@click.option("--view", "view", is_flag=True, help="also write replay.html (swarmsearch view)")
@click.option("--no-trace", is_flag=True,
              help="keep no flight recorder: write summary.json only (for large grids)")
@click.option("--no-rules", is_flag=True, help="switch the association rules off")
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="override a scenario value by dotted path, e.g. --set tpm.prediction=paper",
)
@click.option("--force", is_flag=True, help="overwrite the outputs of an earlier run in --out")
@click.option("--quiet", "-q", is_flag=True, help="no progress bar or result line")
def run(
    scenario: str,
    planner: str,
    seed: int,
    steps: int | None,
    out: str | None,
    animate: bool,
    view: bool,
    no_trace: bool,
    no_rules: bool,
    sets: tuple[str, ...],
    force: bool,
    quiet: bool,
) -> None:
    """Fly PLANNER through SCENARIO (a built-in name or a TOML path) and write the results.

    Writes summary.json, trace.npz and map.png (and search.gif with --animate, replay.html with
    --view) into --out (default runs/<scenario>-<planner>-seed<seed>); with --no-trace,
    summary.json only.
    """
    if no_trace and (animate or view):
        flag = "--animate" if animate else "--view"
        raise BadInput(f"{flag}: needs the flight recorder; drop --no-trace")
    planner = resolve(planner)  # unknown planner or bad spec -> exit 2 before anything is written
    sc = resolve_scenario(scenario, sets, no_rules, steps)
    resources.check(sc, record=not no_trace)  # memory and time, before any work
    out_dir = Path(out) if out else Path("runs") / f"{sc.name}-{planner}-seed{seed}"
    check_output_dir(out_dir, "--out")
    existing = [f for f in OUTPUTS if (out_dir / f).exists()]
    if existing and not force:
        raise BadInput(
            f"--out: {out_dir} already holds {', '.join(existing)}; "
            "choose another directory or pass --force to overwrite"
        )
    bar = None
    on_step = None
    if not quiet and sys.stderr.isatty() and sc.steps >= 50:
        from tqdm import tqdm

        bar = tqdm(total=sc.steps, desc=f"{sc.name} {planner}", unit="step", file=sys.stderr)
        on_step = lambda t: bar.update(1)  # noqa: E731
    res = run_episode(sc, planner, seed=seed, record=not no_trace, on_step=on_step)
    if bar is not None:
        bar.close()
    summary = res.summary()
    try:
        write_json(out_dir / "summary.json", summary)
        if not no_trace:
            write_trace(out_dir / "trace.npz", res)
    except OSError as exc:
        raise BadInput(f"--out: cannot write to {out_dir}: {exc}") from None
    found = summary["found_by_step"][-1]
    if no_trace:
        for stale in OUTPUTS[1:]:  # --force: outputs of the earlier run would not match
            (out_dir / stale).unlink(missing_ok=True)
        if not quiet:
            click.echo(f"{sc.name} {planner} seed {seed}: {found}/{summary['n_targets']} targets "
                       f"found, {summary['false_contacts']} false contacts -> {out_dir}")
        return
    from ..io import load_trace
    from ..viz import save_gif, save_map

    trace = load_trace(out_dir / "trace.npz")
    title = (
        f"{sc.name} · {planner} · seed {seed} · {found}/{summary['n_targets']} found "
        f"in {sc.steps} steps · {summary['false_contacts']} false contacts"
    )
    save_map(trace, out_dir / "map.png", title)
    if animate:
        save_gif(trace, out_dir / "search.gif", f"{sc.name} · {planner}")
    if view:
        from ..viewer import write_replay

        write_replay([out_dir], out_dir / "replay.html")
    if not quiet:
        click.echo(
            f"{sc.name} {planner} seed {seed}: {found}/{summary['n_targets']} targets found, "
            f"{summary['false_contacts']} false contacts, median plan {summary['plan_ms']:.2f} ms "
            f"-> {out_dir}"
        )
