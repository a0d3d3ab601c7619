"""``swarmsearch train``: train a policy for the planner ``learned`` (imitation of a planner in
the RL env, :mod:`swarmsearch.train`); resumable, deterministic for a seed."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

import click

from .common import MAX_SEED, BadInput, positive_ints, resolve_scenario


@click.command()
@click.argument("scenario")
@click.option("--algo", type=click.Choice(("dagger", "bc", "ppo")), default="dagger",
              show_default=True,
              help="dagger: behaviour cloning, then the learner flies (DAgger); bc: the expert "
                   "always flies; ppo: fine-tune a checkpoint with sb3-contrib's masked PPO")
@click.option("--expert", default=None,
              help="dagger/bc: the planner imitated, never one that sees the truth "
                   "[default: lookahead]")
@click.option("--init", "init", type=click.Path(dir_okay=False),
              help="ppo: the checkpoint to fine-tune [default: the shipped imitation one]")
@click.option("--steps", type=click.IntRange(min=1), default=64_000, show_default=True,
              help="dagger/bc: environment steps of data in all; ppo: agent-steps (one per UAV "
                   "per env step)")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="run directory (a run with the same options there is resumed)")
@click.option("--episode-steps", type=click.IntRange(min=1),
              help="override the scenario's steps for the training episodes")
@click.option("--episodes-per-iter", type=click.IntRange(min=1), default=8, show_default=True,
              help="dagger/bc: training episodes per iteration")
@click.option("--hidden", default="256,256", show_default=True,
              help="dagger/bc: hidden layer widths (ppo keeps the checkpoint's)")
@click.option("--epochs", type=click.IntRange(min=1), default=4, show_default=True,
              help="passes over the data per refit")
@click.option("--batch", type=click.IntRange(min=2), default=None,
              help="minibatch [default: 256 for dagger/bc, 512 for ppo]")
@click.option("--lr", type=click.FloatRange(min=0.0, max=1.0, min_open=True, max_open=True),
              default=None, help="Adam's step size [default: 1e-3 for dagger/bc, 3e-5 for ppo]")
@click.option("--beta-decay", type=click.FloatRange(0.0, 1.0), default=0.5, show_default=True,
              help="DAgger: the expert flies with probability beta_decay ** iteration")
@click.option("--num-envs", type=click.IntRange(min=1), default=8, show_default=True,
              help="ppo: episodes stepped together (the vectorised env)")
@click.option("--rollout", type=click.IntRange(min=2), default=50, show_default=True,
              help="ppo: vector steps per rollout (4 × 50: a chunk is one paper-s2 episode)")
@click.option("--chunk", type=click.IntRange(min=1), default=4, show_default=True,
              help="ppo: rollouts between checkpoints and held-out evaluations")
@click.option("--clip", type=click.FloatRange(0.0, 1.0, min_open=True), default=0.1,
              show_default=True, help="ppo: the clip range")
@click.option("--ent", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="ppo: the entropy bonus")
@click.option("--critic-warmup", type=click.IntRange(min=0), default=1, show_default=True,
              help="ppo: chunks that train the critic only")
@click.option("--reward", type=click.Choice(("jp", "sparse")), default="jp", show_default=True,
              help="ppo: the env's reward (docs/rl.md)")
@click.option("--found-bonus", type=click.FloatRange(min=0.0), default=1.0, show_default=True,
              help="ppo: the reward of a target declared")
@click.option("--eval-episodes", type=click.IntRange(min=0), default=8, show_default=True,
              help="held-out episodes the learner flies after each iteration")
@click.option("--seed", type=click.IntRange(min=0, max=MAX_SEED), default=0, show_default=True)
@click.option("--threads", type=click.IntRange(min=1, max=64), default=1, show_default=True,
              help="torch threads (fixed: the run is deterministic for a seed)")
@click.option("--quiet", "-q", is_flag=True, help="no progress bar")
def train(scenario: str, algo: str, expert: str | None, init: str | None, steps: int, out: str,
          episode_steps: int | None, episodes_per_iter: int, hidden: str, epochs: int,
          batch: int | None, lr: float | None, beta_decay: float, num_envs: int, rollout: int,
          chunk: int, clip: float, ent: float, critic_warmup: int, reward: str,
          found_bonus: float, eval_episodes: int, seed: int, threads: int, quiet: bool) -> None:
    """Train a policy for the planner `learned` by imitating EXPERT in SCENARIO's RL env.

    With --algo ppo, fine-tunes a checkpoint (--init; the shipped imitation one by default) with
    sb3-contrib's MaskablePPO over the vectorised env, one policy for every UAV.

    Writes DIR/policy.npz (play it with `--set 'planners.learned.checkpoint="DIR/policy.npz"'`),
    a checkpoint per iteration, progress.csv and learning_curve.png; killed at any point, the
    same command resumes from the last finished iteration (docs/rl.md, "The learned
    contestant").
    """
    from ..train import TrainConfig, TrainError, check_resume
    from ..train import train as run_train

    sc = resolve_scenario(scenario)
    if algo == "ppo":
        if expert is not None:
            raise BadInput("--expert: ppo learns from the env's reward, not from an expert "
                           "(give --init a checkpoint trained by imitation)")
        _ppo(scenario, sc, init, steps, out, episode_steps, epochs, batch, lr, num_envs, rollout,
             chunk, clip, ent, critic_warmup, reward, found_bonus, eval_episodes, seed, threads,
             quiet)
        return
    if init is not None:
        raise BadInput(f"--init: only --algo ppo starts from a checkpoint (got --algo {algo})")
    expert = expert or "lookahead"
    batch = 256 if batch is None else batch
    lr = 1e-3 if lr is None else lr
    widths = tuple(positive_ints(hidden, "--hidden", "widths like 256,256"))
    try:
        cfg = TrainConfig(scenario=scenario, algo=algo, expert=expert, steps=steps,
                          episode_steps=episode_steps, episodes_per_iter=episodes_per_iter,
                          hidden=widths, epochs=epochs, batch=batch, lr=float(lr),
                          beta_decay=float(beta_decay), eval_episodes=eval_episodes, seed=seed,
                          threads=threads).check()
        check_resume(cfg, out)
    except TrainError as exc:
        raise BadInput(str(exc)) from None
    per = episodes_per_iter * (episode_steps or sc.steps)
    iters = math.ceil(steps / per)
    bar = _progress_bar(quiet, iters * episodes_per_iter, "ep", f"train {sc.name}", out,
                        episodes_per_iter)

    def on_episode(ev: dict) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(it=ev["iteration"], found=ev["found"],
                            reward=f"{ev['reward']:.1f}")

    def on_row(row: dict) -> None:
        if bar is not None:
            bar.write(f"iteration {row['iteration']}: held-out declared {row['eval_found']:.2f}, "
                      f"agreement {row['train_accuracy']:.3f}, {row['samples']} samples, "
                      f"{row['cpu_s']:.0f} CPU-s")

    _run(lambda: run_train(cfg, out, progress=on_row, on_episode=on_episode), bar, quiet, out,
         "iteration")


def _progress_bar(quiet: bool, total: int, unit: str, desc: str, out: str,
                  per_done: int) -> Any:
    """A tqdm bar on stderr (None when quiet), advanced past the units a resumed run in ``out``
    has done (``per_done`` a finished iteration or chunk)."""
    if quiet:
        return None
    import json
    from pathlib import Path

    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, file=sys.stderr, desc=desc, dynamic_ncols=True)
    state = Path(out) / "state.json"
    if state.exists():
        bar.update(min(total, (json.loads(state.read_text())["done"] + 1) * per_done))
    return bar


def _run(train_fn: Callable[[], dict[str, Any]], bar: Any, quiet: bool, out: str,
         unit: str) -> None:
    """Run a training (its errors exit 2), close the bar, and say where the policy is."""
    from ..train import TrainError

    try:
        row = train_fn()
    except TrainError as exc:
        raise BadInput(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    if not quiet:
        click.echo(f"{out}/policy.npz: {unit} {row.get(unit)}, held-out declared "
                   f"{row.get('eval_found')}, {row.get('cpu_s')} CPU-s")


def _ppo(scenario: str, sc: Any, init: str | None, steps: int, out: str,
         episode_steps: int | None, epochs: int, batch: int | None, lr: float | None,
         num_envs: int, rollout: int, chunk: int, clip: float, ent: float, critic_warmup: int,
         reward: str, found_bonus: float, eval_episodes: int, seed: int, threads: int,
         quiet: bool) -> None:
    from ..train import PPOConfig, TrainError, check_resume, train_ppo

    try:
        cfg = PPOConfig(scenario=scenario, init=init or "", steps=steps,
                        episode_steps=episode_steps, num_envs=num_envs, rollout=rollout,
                        chunk=chunk, epochs=epochs, batch=512 if batch is None else batch,
                        lr=3e-5 if lr is None else float(lr), clip=float(clip), ent=float(ent),
                        critic_warmup=critic_warmup, reward=reward,
                        found_bonus=float(found_bonus), eval_episodes=eval_episodes, seed=seed,
                        threads=threads).check()
        check_resume(cfg, out)
    except TrainError as exc:
        raise BadInput(str(exc)) from None
    per = chunk * rollout * num_envs * len(sc.uavs)
    chunks = math.ceil(steps / per)
    bar = _progress_bar(quiet, chunks, "chunk", f"ppo {sc.name}", out, 1)

    def on_episode(ev: dict) -> None:
        if bar is not None:
            bar.set_postfix(found=ev["found"], reward=f"{ev['reward']:.1f}")

    def on_row(row: dict) -> None:
        if bar is not None:
            bar.update(1)
            bar.write(f"chunk {row['chunk']}: {row['agent_steps']} agent-steps, training "
                      f"episodes declared {row['rollout_found']:.2f}, held-out declared "
                      f"{row['eval_found']:.2f}, {row['cpu_s']:.0f} CPU-s")

    _run(lambda: train_ppo(cfg, out, progress=on_row, on_episode=on_episode), bar, quiet, out,
         "chunk")
