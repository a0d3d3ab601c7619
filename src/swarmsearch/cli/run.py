"""``swarmsearch run``: one episode, written to a directory."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ..io import write_json, write_trace
from ..planners import get_planner_class
from ..runner import run_episode
from .common import BadInput, resolve_scenario

OUTPUTS = ("summary.json", "trace.npz", "map.png", "search.gif", "replay.html")


@click.command()
@click.argument("scenario")
@click.option("--planner", "-p", default="lawnmower", show_default=True, help="registered planner")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="root seed")
@click.option("--steps", type=click.IntRange(min=1), help="override the scenario's steps")
@click.option("--out", "out", type=click.Path(file_okay=False), help="output directory")
@click.option("--animate", is_flag=True, help="also write search.gif")
@click.option("--view", "view", is_flag=True, help="also write replay.html (swarmsearch view)")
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
    no_rules: bool,
    sets: tuple[str, ...],
    force: bool,
    quiet: bool,
) -> None:
    """Fly PLANNER through SCENARIO (a built-in name or a TOML path) and write the results.

    Writes summary.json, trace.npz and map.png (and search.gif with --animate, replay.html with
    --view) into --out (default runs/<scenario>-<planner>-seed<seed>).
    """
    sc = resolve_scenario(scenario, sets, no_rules, steps)
    get_planner_class(planner)  # unknown planner -> exit 2 before anything is written
    out_dir = Path(out) if out else Path("runs") / f"{sc.name}-{planner}-seed{seed}"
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
    res = run_episode(sc, planner, seed=seed, record=True, on_step=on_step)
    if bar is not None:
        bar.close()
    summary = res.summary()
    write_json(out_dir / "summary.json", summary)
    write_trace(out_dir / "trace.npz", res)
    from ..io import load_trace
    from ..viz import save_gif, save_map

    trace = load_trace(out_dir / "trace.npz")
    found = summary["found_by_step"][-1]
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
