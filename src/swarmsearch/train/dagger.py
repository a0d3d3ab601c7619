"""Imitation of a planner in the PettingZoo env: behaviour cloning, then DAgger.

Iteration i flies ``episodes_per_iter`` training episodes in ``parallel_env(SCENARIO)``; at every
step each live agent's observation is turned into its features
(:func:`swarmsearch.env.learned.agent_features`) and labelled with the action the **expert**
planner takes there (:class:`~swarmsearch.env.PlannerPolicy`, which plans from the simulator's
observation: no truth unless the expert is the oracle, which is refused).  The fleet then flies
the expert's actions with probability β_i = ``beta_decay`` ** i, else the learner's (β_0 = 1:
iteration 0 is behaviour cloning; ``algo="bc"`` keeps β = 1).  The network is refitted on all
the data so far (cross-entropy over the allowed actions, Adam), and the learner alone flies
``eval_episodes`` held-out episodes: the learning curve.  DAgger: Ross, Gordon and Bagnell,
AISTATS 2011.

Seeds: training episode k flies root seed ``TRAIN_SEED0 + 1000·seed + k`` (episode 0 of it, as
``swarmsearch run --seed``), the evaluation episodes ``EVAL_SEED0 + k``: neither meets the
reporting sweeps' episodes (root seed 11, episodes 0..N-1), nor the tuning seed's.  torch runs
on ``threads`` threads with deterministic algorithms; the same configuration gives the same
checkpoint bits.

Files in ``out``: ``train.json`` (the configuration; a different one refuses to resume),
``expert_eval.json`` (the expert's targets declared on the held-out episodes, the curve's line),
``state.json`` (the last finished iteration), ``data/iter-NNN.npz`` (that iteration's features,
labels and masks), ``checkpoints/iter-NNN.npz`` and ``policy.npz`` (the latest, the format of
:func:`swarmsearch.env.learned.save_checkpoint`), ``progress.csv`` and ``learning_curve.png``.
Every file is written whole and renamed into place, ``state.json`` last, so a run killed at any
moment (even ``kill -9``) resumes from its last finished iteration with the same result.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .. import __version__
from ..env.learned import (
    DEFAULT_FEATURES,
    FeatureGeometry,
    MLPPolicy,
    agent_features,
    check_feature_spec,
    feature_count,
    save_checkpoint,
)
from ..io import atomic_write_bytes, write_json

ALGOS = ("dagger", "bc")
TRAIN_SEED0 = 100_000
EVAL_SEED0 = 900_000


class TrainError(ValueError):
    """Bad training input or state (the CLI exits 2 with the message)."""


@dataclass(frozen=True)
class TrainConfig:
    """A training run (every field is recorded in ``train.json``).

    Attributes:
        scenario: a built-in name or a scenario file.  algo: ``dagger`` or ``bc``.
        expert: the planner imitated.  steps: environment steps of data collection in all
        (a step labels every live agent); iterations = ceil(steps / (episodes_per_iter ·
        episode steps)).  episode_steps: override the scenario's steps (None: its own).
        hidden: the hidden layers' widths.  epochs, batch, lr: each refit's passes over the
        data, minibatch and Adam step.  beta_decay: β_i = beta_decay ** i (DAgger).
        eval_episodes: held-out episodes the learner flies after each iteration.
        seed: the run's seed.  threads: torch's threads.  features: the feature layout.
    """

    scenario: str = "paper-s2"
    algo: str = "dagger"
    expert: str = "lookahead"
    steps: int = 16_000
    episode_steps: int | None = None
    episodes_per_iter: int = 8
    hidden: tuple[int, ...] = (256, 256)
    epochs: int = 4
    batch: int = 256
    lr: float = 1e-3
    beta_decay: float = 0.5
    eval_episodes: int = 4
    seed: int = 0
    threads: int = 1
    features: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_FEATURES))

    def check(self) -> TrainConfig:
        from ..planners import get_planner_class

        if self.algo not in ALGOS:
            raise TrainError(f"--algo: must be one of {ALGOS}, got {self.algo!r}")
        try:
            cls = get_planner_class(self.expert)
        except ValueError as exc:
            raise TrainError(f"--expert: {exc}") from None
        if cls.needs_truth:
            raise TrainError(f"--expert: {self.expert!r} sees the truth; imitate a planner that "
                             "does not")
        if cls.name == "learned":
            raise TrainError("--expert: 'learned' cannot be its own expert")
        for name, v, lo in (("--steps", self.steps, 1), ("--episodes-per-iter",
                            self.episodes_per_iter, 1), ("--epochs", self.epochs, 1),
                            ("--batch", self.batch, 1), ("--threads", self.threads, 1),
                            ("--eval-episodes", self.eval_episodes, 0), ("--seed", self.seed, 0)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise TrainError(f"{name}: must be an integer >= {lo}, got {v!r}")
        if self.episode_steps is not None and (not isinstance(self.episode_steps, int)
                                               or self.episode_steps < 1):
            raise TrainError(f"--episode-steps: must be an integer >= 1, got "
                             f"{self.episode_steps!r}")
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1
                                  for h in self.hidden):
            raise TrainError(f"--hidden: widths must be integers >= 1, got {self.hidden!r}")
        if not (isinstance(self.lr, float) and 0.0 < self.lr < 1.0):
            raise TrainError(f"--lr: must be in (0, 1), got {self.lr!r}")
        if not (0.0 <= self.beta_decay <= 1.0):
            raise TrainError(f"--beta-decay: must be in [0, 1], got {self.beta_decay!r}")
        try:
            check_feature_spec(self.features)
        except ValueError as exc:
            raise TrainError(str(exc)) from None
        return self

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["features"] = check_feature_spec(self.features)
        return d


def _torch() -> Any:
    try:
        import torch
    except ImportError:
        raise TrainError("swarmsearch train needs the train extra (torch): pip install "
                         "'swarmsearch[train]'") from None
    return torch


def torch_model(policy: MLPPolicy) -> Any:
    """The torch module of a policy's network (its weights copied in): the forward pass the
    trainer optimises, tested equal to :meth:`MLPPolicy.logits`.  Normalisation included."""
    torch = _torch()
    nn = torch.nn

    class Net(nn.Module):  # type: ignore[misc, name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("mean", torch.from_numpy(policy.mean.copy()))
            self.register_buffer("std", torch.from_numpy(policy.std.copy()))
            layers = []
            for k, (w, b) in enumerate(zip(policy.weights, policy.biases, strict=True)):
                lin = nn.Linear(w.shape[0], w.shape[1])
                with torch.no_grad():
                    lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(w.T)))
                    lin.bias.copy_(torch.from_numpy(b.copy()))
                layers.append(lin)
                if k < len(policy.weights) - 1:
                    layers.append(nn.ReLU())
            self.body = nn.Sequential(*layers)

        def forward(self, x: Any) -> Any:
            return self.body((x - self.mean) / self.std)

    return Net()


def _export(net: Any, meta: dict[str, Any]) -> MLPPolicy:
    lins = [m for m in net.body if hasattr(m, "weight")]
    return MLPPolicy([m.weight.detach().numpy().T.copy() for m in lins],
                     [m.bias.detach().numpy().copy() for m in lins],
                     net.mean.numpy().copy(), net.std.numpy().copy(), meta)


def _init_policy(n_in: int, hidden: tuple[int, ...], k: int, mean: np.ndarray, std: np.ndarray,
                 seed: int, meta: dict[str, Any]) -> MLPPolicy:
    """He-uniform initial weights from the run's own generator, zero biases."""
    rng = np.random.default_rng([seed, 7])
    sizes = [n_in, *hidden, k]
    ws, bs = [], []
    for a, b in zip(sizes, sizes[1:], strict=False):
        lim = math.sqrt(6.0 / a)
        ws.append(rng.uniform(-lim, lim, (a, b)).astype(np.float32))
        bs.append(np.zeros(b, dtype=np.float32))
    return MLPPolicy(ws, bs, mean, std, meta)


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    atomic_write_bytes(path, buf.getvalue())


def _episode(env: Any, expert: Any, seed: int, geo: FeatureGeometry, spec: dict[str, Any],
             learner: MLPPolicy | None, beta: float, rng: np.random.Generator,
             label: bool) -> dict[str, Any]:
    """One episode in ``env`` from root seed ``seed``: per step each live agent's features and
    the expert's action (``label``), the fleet flying the expert's actions with probability
    ``beta``, else the learner's.  Returns the samples, the summed reward and the targets
    declared."""
    sess = env.session
    env.reset(seed=seed)
    feats, labels, masks = [], [], []
    reward = 0.0
    steps = 0
    while env.agents:
        steps += 1
        alive = np.asarray(sess.sim.uav_alive, dtype=bool)
        live = np.flatnonzero(alive)
        views = sess.agent_views()[live]
        mk = sess.action_masks()[live]
        f = agent_features(views, mk, geo, spec)
        exp = expert.actions()[live] if (label or learner is None or beta >= 1.0) else None
        if label:
            assert exp is not None
            feats.append(f)
            labels.append(exp.astype(np.int64))
            masks.append(mk.astype(np.int8))
        if learner is None or (beta > 0.0 and rng.random() < beta):
            assert exp is not None
            acts = exp
        else:
            acts = learner.act(f, mk)
        names = [a for a in env.agents]
        act_of = dict(zip(live.tolist(), acts.tolist(), strict=True))
        _, rew, _, _, infos = env.step({a: act_of[int(a.rsplit("_", 1)[1])] for a in names})
        reward += float(sum(rew.values())) / max(1, len(rew))
    n_found = int(sess.sim.n_found)
    out: dict[str, Any] = {"reward": reward, "found": n_found, "steps": steps}
    if label:
        out["x"] = np.concatenate(feats)
        out["y"] = np.concatenate(labels)
        out["m"] = np.concatenate(masks)
    return out


def _fit(net: Any, x: np.ndarray, y: np.ndarray, m: np.ndarray, cfg: TrainConfig,
         it: int) -> tuple[float, float]:
    torch = _torch()
    xt = torch.from_numpy(x)
    yt = torch.from_numpy(y)
    neg = torch.from_numpy(np.where(m.astype(bool), 0.0, -1e9).astype(np.float32))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + it)
    n = len(x)
    loss_sum, count = 0.0, 0
    for _ in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen)
        loss_sum, count = 0.0, 0
        for s in range(0, n, cfg.batch):
            idx = perm[s:s + cfg.batch]
            logits = net(xt[idx]) + neg[idx]
            loss = torch.nn.functional.cross_entropy(logits, yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += float(loss.detach()) * len(idx)
            count += len(idx)
    with torch.no_grad():
        pred = (net(xt) + neg).argmax(dim=1)
        acc = float((pred == yt).float().mean())
    return loss_sum / max(1, count), acc


PROGRESS_FIELDS = ("iteration", "beta", "episodes", "env_steps", "samples", "train_loss",
                   "train_accuracy", "rollout_found", "rollout_reward", "eval_found",
                   "eval_reward", "cpu_s")


def _plot(rows: list[dict[str, Any]], path: Path, cfg: TrainConfig,
          expert_found: float | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2), dpi=110)
    xs = [int(r["env_steps"]) for r in rows]
    ax[0].plot(xs, [float(r["eval_found"]) for r in rows], "o-", label="learner, held-out")
    ax[0].plot(xs, [float(r["rollout_found"]) for r in rows], "s--", alpha=0.7,
               label="training rollouts (β mixture)")
    if expert_found is not None:
        ax[0].axhline(expert_found, color="0.3", ls=":",
                      label=f"{cfg.expert} (the expert), the same held-out episodes")
    ax[0].set_xlabel("environment steps of data")
    ax[0].set_ylabel("targets declared per episode")
    ax[0].legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2,
                 frameon=False)
    ax[0].grid(alpha=0.3)
    ax[1].plot(xs, [float(r["train_accuracy"]) for r in rows], "o-", color="C2")
    ax[1].set_xlabel("environment steps of data")
    ax[1].set_ylabel(f"agreement with {cfg.expert} (training data)")
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"swarmsearch train {cfg.scenario} --algo {cfg.algo} --expert {cfg.expert} "
                 f"(seed {cfg.seed})", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def eval_means(ev: list[dict[str, Any]]) -> dict[str, float]:
    """The held-out episodes' mean targets declared and return (NaN without episodes)."""
    return {"eval_found": float(np.mean([r["found"] for r in ev])) if ev else math.nan,
            "eval_reward": round(float(np.mean([r["reward"] for r in ev])), 6) if ev
            else math.nan}


def read_progress(out: Path, unit: str) -> tuple[int, list[dict[str, Any]]]:
    """A run directory's last finished ``unit`` (iteration or chunk; -1: none) from
    ``state.json``, and its progress rows up to it (a kill after the log, before the state,
    leaves one row too many: it is dropped and redone)."""
    state = out / "state.json"
    done = json.loads(state.read_text())["done"] if state.exists() else -1
    rows: list[dict[str, Any]] = []
    if (out / "progress.csv").exists() and done >= 0:
        with open(out / "progress.csv", newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r[unit]) <= done]
    return done, rows


def write_progress(path: Path, rows: list[dict[str, Any]], fields: tuple[str, ...]) -> None:
    """The progress log, rewritten whole and atomically (a kill leaves the old one)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


class _RunConfig(Protocol):
    def to_json(self) -> dict[str, Any]: ...


def check_resume(cfg: _RunConfig, out: str | Path) -> bool:
    """True when ``out`` holds a run of this configuration (it will be resumed), False when it
    holds none; TrainError when it holds another one (a :class:`TrainConfig` or a PPO one)."""
    cfg_file = Path(out) / "train.json"
    if not cfg_file.exists():
        return False
    try:
        old = json.loads(cfg_file.read_text()).get("config", {})
    except (OSError, ValueError, AttributeError):
        raise TrainError(f"--out: {str(out)!r} holds an unreadable train.json") from None
    new = cfg.to_json()
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise TrainError(f"--out: {str(out)!r} holds a different training run (differs in "
                         f"{', '.join(diff)}); give another --out")
    return True


def train(cfg: TrainConfig, out: str | Path, *,
          progress: Callable[[dict[str, Any]], None] | None = None,
          on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) a training run into ``out``; returns the last progress row.

    ``progress`` gets each iteration's row, ``on_episode`` each training episode's
    ``{"iteration", "episode", "found", "reward"}`` (the CLI's progress bar).

    Raises:
        TrainError: bad configuration, a different run in ``out``, or torch missing.
    """
    cfg.check()
    torch = _torch()
    from ..config import load_scenario
    from ..env import PlannerPolicy, parallel_env

    out = Path(out)
    cfg_json = cfg.to_json()
    cfg_file = out / "train.json"
    if not check_resume(cfg, out):
        out.mkdir(parents=True, exist_ok=True)
        write_json(cfg_file, {"config": cfg_json, "version": __version__})
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    sc = load_scenario(cfg.scenario)
    if cfg.episode_steps is not None:
        sc = sc.with_updates(steps=cfg.episode_steps)
    env = parallel_env(sc)
    eval_env = parallel_env(sc)
    model = env.session.model
    geo = FeatureGeometry(model)
    spec = check_feature_spec(cfg.features)
    k = model.n_actions
    n_in = feature_count(spec, k)
    iters = math.ceil(cfg.steps / (cfg.episodes_per_iter * sc.steps))
    state_file = out / "state.json"
    done, rows = read_progress(out, "iteration")
    meta = {"scenario": sc.name, "n_actions": k, "features": spec, "trained": {
        "command": f"swarmsearch train {cfg.scenario} --algo {cfg.algo} --expert {cfg.expert} "
                   f"--steps {cfg.steps} --seed {cfg.seed}", "config": cfg_json,
        "version": __version__}}
    expert_file = out / "expert_eval.json"
    if not expert_file.exists() and cfg.eval_episodes:
        ref = PlannerPolicy(cfg.expert, eval_env)
        found_ref = [_episode(eval_env, ref, EVAL_SEED0 + j, geo, spec, None, 1.0,
                              np.random.default_rng(0), label=False)["found"]
                     for j in range(cfg.eval_episodes)]
        write_json(expert_file, {"expert": cfg.expert, "found": found_ref})
    expert_found = (float(np.mean(json.loads(expert_file.read_text())["found"]))
                    if expert_file.exists() else None)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    ms: list[np.ndarray] = []
    for i in range(done + 1):
        with np.load(out / "data" / f"iter-{i:03d}.npz", allow_pickle=False) as z:
            xs.append(z["x"])
            ys.append(z["y"])
            ms.append(z["m"])
    learner: MLPPolicy | None = None
    if done >= 0:
        from ..env.learned import load_checkpoint

        learner = load_checkpoint(out / "checkpoints" / f"iter-{done:03d}.npz")
    cpu0 = time.process_time() - (float(rows[-1]["cpu_s"]) if rows else 0.0)
    row: dict[str, Any] = rows[-1] if rows else {}
    for it in range(done + 1, iters):
        beta = 1.0 if (cfg.algo == "bc" or it == 0) else cfg.beta_decay ** it
        expert = PlannerPolicy(cfg.expert, env)
        found, rewards, n_steps = [], [], 0
        xi, yi, mi = [], [], []
        for e in range(cfg.episodes_per_iter):
            kk = it * cfg.episodes_per_iter + e
            rng = np.random.default_rng([cfg.seed, it, e])
            ep = _episode(env, expert, TRAIN_SEED0 + 1000 * cfg.seed + kk, geo, spec, learner,
                          beta, rng, label=True)
            xi.append(ep["x"])
            yi.append(ep["y"])
            mi.append(ep["m"])
            found.append(ep["found"])
            rewards.append(ep["reward"])
            n_steps += ep["steps"]
            if on_episode:
                on_episode({"iteration": it, "episode": kk, "found": ep["found"],
                            "reward": ep["reward"]})
        x_it, y_it, m_it = np.concatenate(xi), np.concatenate(yi), np.concatenate(mi)
        _save_npz(out / "data" / f"iter-{it:03d}.npz", x=x_it, y=y_it, m=m_it)
        xs.append(x_it)
        ys.append(y_it)
        ms.append(m_it)
        if learner is None:
            mean = xs[0].mean(axis=0).astype(np.float32)
            std = xs[0].std(axis=0).astype(np.float32)
            std[std < 1e-3] = 1.0
            learner = _init_policy(n_in, tuple(cfg.hidden), k, mean, std, cfg.seed, meta)
        net = torch_model(learner)
        loss, acc = _fit(net, np.concatenate(xs), np.concatenate(ys), np.concatenate(ms), cfg,
                         it)
        learner = _export(net, meta)
        ev = [_episode(eval_env, None, EVAL_SEED0 + j, geo, spec, learner, 0.0,
                       np.random.default_rng(0), label=False) for j in range(cfg.eval_episodes)]
        save_checkpoint(out / "checkpoints" / f"iter-{it:03d}.npz", learner)
        save_checkpoint(out / "policy.npz", learner)
        row = {
            "iteration": it, "beta": round(beta, 6), "episodes": (it + 1) * cfg.episodes_per_iter,
            "env_steps": (int(rows[-1]["env_steps"]) if rows else 0) + n_steps,
            "samples": int(sum(len(y) for y in ys)), "train_loss": round(loss, 6),
            "train_accuracy": round(acc, 6), "rollout_found": float(np.mean(found)),
            "rollout_reward": round(float(np.mean(rewards)), 6),
            **eval_means(ev),
            "cpu_s": round(time.process_time() - cpu0, 2),
        }
        rows.append(row)
        write_progress(out / "progress.csv", rows, PROGRESS_FIELDS)
        _plot(rows, out / "learning_curve.png", cfg, expert_found)
        write_json(state_file, {"done": it, "iterations": iters})
        if progress:
            progress(row)
    return dict(row)
