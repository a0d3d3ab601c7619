"""RL fine-tuning of a ``learned`` checkpoint with Stable-Baselines3: masked PPO over the
vectorised env, one policy shared by every UAV.

The policy starts from a checkpoint (:func:`swarmsearch.env.learned.load_checkpoint`; by default
the shipped imitation one, :data:`~swarmsearch.env.learned.IMITATION`, trained by :mod:`.dagger`):
its layers become the actor of an
sb3-contrib ``MaskablePPO`` ``MlpPolicy`` (the same widths, ReLU), whose critic is fresh.  The
env is :class:`~swarmsearch.env.sb3.SB3VecEnv` (``num_envs`` episodes of the vectorised env,
E·A entries, SuperSuit's parameter-sharing layout) behind :class:`FeatureVecEnv`, which turns
each entry's observation planes into the checkpoint's features, normalised with its mean and
std (fixed: the exported policy needs no new normalisation).  PPO samples only allowed actions
(``action_masks``), as ``learned`` plays.  The first ``critic_warmup`` chunks train the critic
alone, so that a random critic does not undo the imitation before it has learnt the returns.

Training runs in **chunks** of ``chunk`` rollouts (``rollout`` vector steps each).  Chunk c
starts a fresh batch of episodes, env k flying root seed ``PPO_SEED0 + 1000·seed + c·E + k``
(none of the reporting or tuning seeds, nor DAgger's), and after it the actor is exported
(``checkpoints/chunk-NNN.npz`` and ``policy.npz``, the format ``learned`` plays), flown alone on
the held-out episodes ``EVAL_SEED0 + j`` (the curve, comparable with DAgger's), and the whole
PPO state is saved (``ppo/model.zip``: SB3's policy, critic and Adam state; ``ppo/rng.npz``:
torch's and NumPy's generators), then ``state.json`` last.  Because every chunk starts from a
reset with its own seeds and the generators are restored, a run killed at any moment (even
``kill -9``) resumes from its last finished chunk with the same bits as a run never killed.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..env.learned import (
    IMITATION,
    FeatureGeometry,
    MLPPolicy,
    agent_features,
    feature_count,
    load_checkpoint,
    save_checkpoint,
)
from ..io import atomic_write_bytes, write_json
from .dagger import (
    EVAL_SEED0,
    TrainError,
    _episode,
    _torch,
    check_resume,
    eval_means,
    read_progress,
    write_progress,
)

PPO_SEED0 = 500_000
"""Chunk c's env k flies root seed ``PPO_SEED0 + 1000·seed + c·num_envs + k``."""

REWARDS = ("jp", "sparse")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


@dataclass(frozen=True)
class PPOConfig:
    """A PPO fine-tuning run (every field is recorded in ``train.json``).

    Attributes:
        scenario: a built-in name or a scenario file.  init: the checkpoint to start from
        (empty: the shipped imitation checkpoint, ``IMITATION``).  steps: agent-steps in all
        (SB3's timesteps: one per UAV per env step); chunks = ceil(steps / (chunk · rollout ·
        num_envs · UAVs)).
        episode_steps: override the scenario's steps (None: its own).  num_envs: episodes
        stepped together.  rollout: vector steps per PPO rollout.  chunk: rollouts between
        checkpoints.  epochs, batch, lr, clip, ent, vf_coef, gamma, gae_lambda: PPO's.
        critic_warmup: chunks that train the critic only.  reward, found_bonus, jp_weight:
        the env's reward (docs/rl.md).  eval_episodes: held-out episodes after each chunk.
        seed: the run's seed.  threads: torch's threads.
    """

    scenario: str = "paper-s2"
    algo: str = "ppo"
    init: str = ""
    steps: int = 200_000
    episode_steps: int | None = None
    num_envs: int = 8
    rollout: int = 50
    chunk: int = 4
    epochs: int = 4
    batch: int = 512
    lr: float = 3e-5
    clip: float = 0.1
    ent: float = 0.0
    vf_coef: float = 0.5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    critic_warmup: int = 1
    reward: str = "jp"
    found_bonus: float = 1.0
    jp_weight: float = 1.0
    eval_episodes: int = 8
    seed: int = 0
    threads: int = 1

    @property
    def init_path(self) -> Path:
        return Path(self.init) if self.init else IMITATION

    def check(self) -> PPOConfig:
        if self.algo != "ppo":
            raise TrainError(f"--algo: PPOConfig is for 'ppo', got {self.algo!r}")
        if not self.init_path.is_file():
            raise TrainError(f"--init: no such file: {self.init!r}")
        try:
            load_checkpoint(self.init_path)
        except ValueError as exc:
            raise TrainError(f"--init: {exc}") from None
        ints: tuple[tuple[str, int, int], ...] = (
                            ("--steps", self.steps, 1), ("--num-envs", self.num_envs, 1),
                            ("--rollout", self.rollout, 2), ("--chunk", self.chunk, 1),
                            ("--epochs", self.epochs, 1), ("--batch", self.batch, 2),
                            ("--critic-warmup", self.critic_warmup, 0),
                            ("--eval-episodes", self.eval_episodes, 0),
                            ("--threads", self.threads, 1), ("--seed", self.seed, 0))
        for name, v, lo in ints:
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise TrainError(f"{name}: must be an integer >= {lo}, got {v!r}")
        if self.episode_steps is not None and (not isinstance(self.episode_steps, int)
                                               or self.episode_steps < 1):
            raise TrainError(f"--episode-steps: must be an integer >= 1, got "
                             f"{self.episode_steps!r}")
        for fname, x, top in (("--lr", self.lr, 1.0), ("--clip", self.clip, 1.0),
                              ("--gamma", self.gamma, 1.0), ("--gae-lambda", self.gae_lambda, 1.0)):
            shut = fname == "--lr"  # a step size of 1 is not one
            if not (isinstance(x, float) and 0.0 < x <= top) or (shut and x >= top):
                raise TrainError(f"{fname}: must be in (0, {top:g}{')' if shut else ']'}, "
                                 f"got {x!r}")
        for fname, x in (("--ent", self.ent), ("--vf-coef", self.vf_coef),
                         ("--found-bonus", self.found_bonus), ("--jp-weight", self.jp_weight)):
            if not (isinstance(x, float) and 0.0 <= x < math.inf):
                raise TrainError(f"{fname}: must be a number >= 0, got {x!r}")
        if self.reward not in REWARDS:
            raise TrainError(f"--reward: must be one of {REWARDS}, got {self.reward!r}")
        return self

    def command(self) -> str:
        """The ``swarmsearch train`` command of this run (every option not at its default)."""
        parts = [f"swarmsearch train {self.scenario} --algo ppo"]
        if self.init:
            parts.append(f"--init {self.init}")
        parts.append(f"--steps {self.steps}")
        default = PPOConfig()
        for f in fields(self):
            if f.name in ("scenario", "algo", "init", "steps", "seed"):
                continue
            v = getattr(self, f.name)
            if v != getattr(default, f.name):
                parts.append(f"--{f.name.replace('_', '-')} {v}")
        parts.append(f"--seed {self.seed}")
        return " ".join(parts)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["init_sha256"] = _sha(self.init_path)  # another file under the same name: another run
        return d


class FeatureVecEnv:
    """An SB3 ``VecEnvWrapper`` factory: the planes of each entry → a checkpoint's normalised
    features (:func:`agent_features`), terminal observations included.  Built lazily so that
    importing this module needs no SB3."""

    def __new__(cls, venv: Any, net: MLPPolicy, geo: FeatureGeometry) -> Any:
        base = venv  # an SB3VecEnv: its action masks and agents per episode
        from gymnasium import spaces
        from stable_baselines3.common.vec_env import VecEnvWrapper

        n_in = net.n_inputs
        space = spaces.Box(-np.inf, np.inf, (n_in,), dtype=np.float32)

        class _Features(VecEnvWrapper):  # type: ignore[misc]
            def __init__(self) -> None:
                super().__init__(venv, observation_space=space)
                self.net, self.geo = net, geo
                self.finished: list[dict[str, Any]] = []
                self._ret = np.zeros(venv.num_envs)

            def feats(self, planes: Any, masks: np.ndarray) -> np.ndarray:
                f = agent_features(planes, masks, self.geo, self.net.features)
                return ((f - self.net.mean) / self.net.std).astype(np.float32)

            def reset(self) -> np.ndarray:
                obs = self.venv.reset()
                self._ret[:] = 0.0
                return self.feats(obs, base._masks)

            def step_wait(self) -> Any:
                obs, rew, dones, infos = self.venv.step_wait()
                self._ret += rew
                a_n = base.n_agents
                done_j = np.flatnonzero(dones).tolist()
                if done_j:  # the bootstrap values of truncated entries read these
                    term = np.stack([infos[j]["terminal_observation"] for j in done_j])
                    tf = self.feats(term, np.ones((len(done_j), net.n_actions), dtype=np.int8))
                    for j, f in zip(done_j, tf, strict=True):
                        infos[j]["terminal_observation"] = f
                ends = [j for j in done_j if "episode_found" in infos[j]]
                for j in ends:
                    if j % a_n == 0:  # once per episode: the fleet's mean return per agent
                        k = j // a_n
                        self.finished.append({
                            "found": int(infos[j]["episode_found"]),
                            "reward": float(self._ret[k * a_n:(k + 1) * a_n].mean())})
                for j in ends:
                    self._ret[j] = 0.0
                return self.feats(obs, base._masks), rew, dones, infos

        return _Features()


def actor_layers(policy: Any) -> list[Any]:
    """The Linear layers of an SB3 actor-critic's actor, in order (its action head last)."""
    import torch

    lins = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    return [*lins, policy.action_net]


def load_actor(policy: Any, net: MLPPolicy) -> None:
    """Copy a checkpoint's layers into an SB3 actor of the same widths."""
    torch = _torch()
    lins = actor_layers(policy)
    if len(lins) != len(net.weights):
        raise TrainError(f"--init: the checkpoint has {len(net.weights)} layers, the actor "
                         f"{len(lins)}")
    with torch.no_grad():
        for lin, w, b in zip(lins, net.weights, net.biases, strict=True):
            lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(w.T)))
            lin.bias.copy_(torch.from_numpy(b.copy()))


def export_actor(policy: Any, net: MLPPolicy, meta: dict[str, Any]) -> MLPPolicy:
    """The SB3 actor as a ``learned`` checkpoint (the normalisation of ``net``, the one the
    features were scaled with)."""
    lins = actor_layers(policy)
    return MLPPolicy([m.weight.detach().numpy().T.copy() for m in lins],
                     [m.bias.detach().numpy().copy() for m in lins], net.mean.copy(),
                     net.std.copy(), meta)


PROGRESS_FIELDS = ("chunk", "agent_steps", "episodes", "rollout_found", "rollout_reward",
                   "eval_found", "eval_reward", "critic_only", "cpu_s")


def _plot(rows: list[dict[str, Any]], path: Path, cfg: PPOConfig, init_found: float | None
          ) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2), dpi=110)
    xs = np.array([int(r["agent_steps"]) for r in rows])
    win = max(1, min(10, len(rows) // 5))  # 8 episodes a chunk are noisy: a running mean too

    def smooth(v: np.ndarray) -> np.ndarray:
        c = np.cumsum(np.insert(np.nan_to_num(v), 0, 0.0))
        n = np.arange(1, len(v) + 1)
        lo = np.maximum(0, n - win)
        return (c[n] - c[lo]) / (n - lo)

    series = (("eval_found", "C0", "o", "PPO actor, held-out episodes"),
              ("rollout_found", "C1", "s", "training episodes (sampled actions)"))
    for key, colour, mark, label in series:
        v = np.array([float(r[key]) for r in rows])
        ax[0].plot(xs, v, mark, color=colour, alpha=0.3, ms=3.5)
        ax[0].plot(xs, smooth(v), "-", color=colour, lw=2,
                   label=f"{label}, mean of the last {win} chunks")
    if init_found is not None:
        ax[0].axhline(init_found, color="0.3", ls=":",
                      label="the initial checkpoint, the same held-out episodes")
    ax[0].set_xlabel("agent-steps of PPO")
    ax[0].set_ylabel("targets declared per episode")
    ax[0].legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=1,
                 frameon=False)
    ax[0].grid(alpha=0.3)
    ret = np.array([float(r["rollout_reward"]) for r in rows])
    ax[1].plot(xs, ret, "o", color="C2", alpha=0.3, ms=3.5)
    ax[1].plot(xs, smooth(ret), "-", color="C2", lw=2)
    ax[1].set_xlabel("agent-steps of PPO")
    ax[1].set_ylabel("return per agent (training episodes)")
    ax[1].grid(alpha=0.3)
    from matplotlib.ticker import FuncFormatter

    for a in ax:  # 100k, not 100000 (the labels ran together)
        a.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:.0f}k"))
    fig.suptitle(f"swarmsearch train {cfg.scenario} --algo ppo --steps {cfg.steps} "
                 f"--reward {cfg.reward} (seed {cfg.seed}; from {cfg.init_path.name})",
                 fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _save_rng(path: Path) -> None:
    torch = _torch()
    st = np.random.get_state()
    buf = io.BytesIO()
    key, pos, has_gauss, gauss = st[1], st[2], st[3], st[4]  # type: ignore[misc,index]
    np.savez(buf, torch=torch.get_rng_state().numpy(), np_key=key,
             np_rest=np.array([pos, has_gauss], dtype=np.int64), np_gauss=np.array([gauss]))
    atomic_write_bytes(path, buf.getvalue())


def _load_rng(path: Path) -> None:
    torch = _torch()
    with np.load(path, allow_pickle=False) as z:
        torch.set_rng_state(torch.from_numpy(z["torch"].copy()))
        rest = z["np_rest"]
        np.random.set_state(("MT19937", z["np_key"], int(rest[0]), int(rest[1]),
                             float(z["np_gauss"][0])))


def train_ppo(cfg: PPOConfig, out: str | Path, *,
              progress: Callable[[dict[str, Any]], None] | None = None,
              on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) a PPO fine-tuning run into ``out``; returns the last progress row.

    Raises:
        TrainError: bad configuration, a different run in ``out``, or the extra missing.
    """
    cfg.check()
    torch = _torch()
    try:
        from sb3_contrib import MaskablePPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.logger import Logger
    except ImportError as exc:
        raise TrainError(f"--algo ppo needs the train extra (missing: {exc.name}): pip install "
                         "'swarmsearch[train]'") from None
    from ..config import load_scenario
    from ..env import parallel_env
    from ..env.sb3 import SB3VecEnv

    out = Path(out)
    cfg_json = cfg.to_json()
    if not check_resume(cfg, out):
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "train.json", {"config": cfg_json, "version": __version__})
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    sc = load_scenario(cfg.scenario)
    if cfg.episode_steps is not None:
        sc = sc.with_updates(steps=cfg.episode_steps)
    net0 = load_checkpoint(cfg.init_path)
    env_opts = {"reward": cfg.reward, "found_bonus": cfg.found_bonus, "jp_weight": cfg.jp_weight}
    base = SB3VecEnv(sc, cfg.num_envs, **env_opts)
    model_w = base.venv.model
    k = model_w.n_actions
    if net0.n_inputs != feature_count(net0.features, k) or net0.n_actions != k:
        raise TrainError(f"--init: the checkpoint takes {net0.n_inputs} features and "
                         f"{net0.n_actions} actions; {sc.name}'s UAVs have {k} actions")
    geo = FeatureGeometry(model_w)
    venv = FeatureVecEnv(base, net0, geo)
    a_n = base.n_agents
    per_chunk = cfg.chunk * cfg.rollout * cfg.num_envs * a_n
    chunks = math.ceil(cfg.steps / per_chunk)
    eval_env = parallel_env(sc)
    hidden = [int(w.shape[1]) for w in net0.weights[:-1]]
    meta = {**{k_: v for k_, v in net0.meta.items() if k_ not in ("format",)},
            "scenario": sc.name, "n_actions": k, "features": net0.features, "trained": {
                "command": cfg.command(),
                "config": cfg_json, "version": __version__,
                "init": net0.meta.get("trained")}}
    state_file = out / "state.json"
    done, rows = read_progress(out, "chunk")

    def evaluate(pol: MLPPolicy) -> list[dict[str, Any]]:
        return [_episode(eval_env, None, EVAL_SEED0 + j, geo, net0.features, pol, 0.0,
                         np.random.default_rng(0), label=False)
                for j in range(cfg.eval_episodes)]

    init_file = out / "init_eval.json"
    if not init_file.exists() and cfg.eval_episodes:
        write_json(init_file, {"init": str(cfg.init_path),
                               "found": [r["found"] for r in evaluate(net0)]})
    init_found = (float(np.mean(json.loads(init_file.read_text())["found"]))
                  if init_file.exists() else None)
    kw: dict[str, Any] = dict(n_steps=cfg.rollout, batch_size=cfg.batch, n_epochs=cfg.epochs,
              learning_rate=cfg.lr, clip_range=cfg.clip, ent_coef=cfg.ent, vf_coef=cfg.vf_coef,
              gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, device="cpu", verbose=0)
    if done >= 0:
        model = MaskablePPO.load(out / "ppo" / "model.zip", env=venv, device="cpu")
        _load_rng(out / "ppo" / "rng.npz")
    else:
        model = MaskablePPO("MlpPolicy", venv, seed=cfg.seed, policy_kwargs={
            "net_arch": {"pi": hidden, "vf": hidden}, "activation_fn": torch.nn.ReLU,
            "ortho_init": False}, **kw)
        load_actor(model.policy, net0)
    # no logger outputs: without one, SB3 makes an empty SB3-<time> folder in the temp dir
    model.set_logger(Logger(None, []))

    seen: list[dict[str, Any]] = []

    class _Episodes(BaseCallback):  # type: ignore[misc]
        """Each finished training episode into ``seen`` and the progress bar."""

        def __init__(self, chunk_i: int) -> None:
            super().__init__()
            self.chunk_i = chunk_i

        def _on_step(self) -> bool:
            self.drain()
            return True

        def drain(self) -> None:
            while venv.finished:
                ev = {"chunk": self.chunk_i, **venv.finished.pop(0)}
                seen.append(ev)
                if on_episode is not None:
                    on_episode(ev)

    cpu0 = time.process_time() - (float(rows[-1]["cpu_s"]) if rows else 0.0)
    row: dict[str, Any] = rows[-1] if rows else {}
    actor = [p for lin in actor_layers(model.policy) for p in lin.parameters()]
    for c in range(done + 1, chunks):
        critic_only = c < cfg.critic_warmup
        for p in actor:
            p.requires_grad_(not critic_only)
        venv.seed(PPO_SEED0 + 1000 * cfg.seed + c * cfg.num_envs)
        model._last_obs = None  # every chunk starts a fresh batch of episodes (resumable)
        venv.finished.clear()
        seen.clear()
        cb = _Episodes(c)
        model.learn(total_timesteps=per_chunk, reset_num_timesteps=False, callback=cb,
                    progress_bar=False)
        cb.drain()
        pol = export_actor(model.policy, net0, meta)
        ev = evaluate(pol)
        save_checkpoint(out / "checkpoints" / f"chunk-{c:03d}.npz", pol)
        save_checkpoint(out / "policy.npz", pol)
        (out / "ppo").mkdir(exist_ok=True)
        buf = io.BytesIO()
        model.save(buf)
        atomic_write_bytes(out / "ppo" / "model.zip", buf.getvalue())
        _save_rng(out / "ppo" / "rng.npz")
        row = {
            "chunk": c, "agent_steps": (c + 1) * per_chunk,
            "episodes": (int(rows[-1]["episodes"]) if rows else 0) + len(seen),
            "rollout_found": float(np.mean([s["found"] for s in seen])) if seen else math.nan,
            "rollout_reward": (round(float(np.mean([s["reward"] for s in seen])), 6)
                               if seen else math.nan),
            **eval_means(ev),
            "critic_only": int(critic_only),
            "cpu_s": round(time.process_time() - cpu0, 2),
        }
        rows.append(row)
        write_progress(out / "progress.csv", rows, PROGRESS_FIELDS)
        _plot(rows, out / "learning_curve.png", cfg, init_found)
        write_json(state_file, {"done": c, "chunks": chunks})
        if progress:
            progress(row)
    base.close()
    return dict(row)
