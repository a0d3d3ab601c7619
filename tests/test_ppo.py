"""PPO fine-tuning of a `learned` checkpoint (swarmsearch.train.ppo, sb3-contrib MaskablePPO):
the actor is the checkpoint, the export is what PPO flies, the run is deterministic, resumes to
the same bits, and the CLI refuses what does not apply."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from swarmsearch.cli import main
from swarmsearch.env.learned import (
    IMITATION,
    SHIPPED,
    FeatureGeometry,
    agent_features,
    load_checkpoint,
)

pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")


def _cfg(**kw):
    from swarmsearch.train import PPOConfig

    base = dict(steps=64, episode_steps=3, num_envs=2, rollout=4, chunk=1, epochs=1, batch=16,
                lr=1e-3, critic_warmup=1, eval_episodes=1)
    base.update(kw)
    return PPOConfig(**base).check()


def test_the_actor_is_the_checkpoint_and_exports_back():
    import torch
    from sb3_contrib import MaskablePPO

    from swarmsearch.env.sb3 import SB3VecEnv
    from swarmsearch.train.ppo import FeatureVecEnv, export_actor, load_actor

    net = load_checkpoint(SHIPPED)
    base = SB3VecEnv("paper-s2", 2)
    geo = FeatureGeometry(base.venv.model)
    venv = FeatureVecEnv(base, net, geo)
    hidden = [int(w.shape[1]) for w in net.weights[:-1]]
    model = MaskablePPO("MlpPolicy", venv, n_steps=4, batch_size=8, seed=0, device="cpu",
                        policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden},
                                       "activation_fn": torch.nn.ReLU, "ortho_init": False})
    load_actor(model.policy, net)
    back = export_actor(model.policy, net, net.meta)
    for x, y in zip(net.weights + net.biases, back.weights + back.biases, strict=True):
        np.testing.assert_array_equal(x, y)
    # what PPO sees and flies: the normalised features of each agent's planes, the masked argmax
    venv.seed(3)
    obs = venv.reset()
    planes = base.venv._obs.reshape(-1, *base.venv.obs_shape)
    masks = base._masks
    raw = agent_features(planes, masks, geo, net.features)
    np.testing.assert_allclose(obs, (raw - net.mean) / net.std, rtol=0, atol=0)
    with torch.no_grad():
        lat = model.policy.mlp_extractor.forward_actor(torch.from_numpy(obs))
        z = model.policy.action_net(lat).numpy()
    np.testing.assert_allclose(z, net.logits(raw), rtol=1e-5, atol=1e-4)
    act, _ = model.predict(obs, deterministic=True, action_masks=masks)
    np.testing.assert_array_equal(act, net.act(raw, masks))
    # a step: rewards per entry, masks refreshed, features again
    obs2, rew, dones, infos = venv.step(act)
    assert obs2.shape == obs.shape and rew.shape == (8,) and not dones.any()
    venv.close()


def test_ppo_warms_the_critic_is_deterministic_and_resumes_to_the_same_bits(tmp_path,
                                                                         monkeypatch):
    import tempfile

    from swarmsearch.train import train_ppo

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3 would leave a folder
    cfg = _cfg()
    row = train_ppo(cfg, tmp_path / "a")
    assert not list(tmp_path.glob("SB3-*"))  # no logger folder left in the temp dir
    assert row["chunk"] == 1 and row["agent_steps"] == 64
    net = load_checkpoint(IMITATION)  # the default --init
    warm = load_checkpoint(tmp_path / "a" / "checkpoints" / "chunk-000.npz")
    for x, y in zip(net.weights + net.biases, warm.weights + warm.biases, strict=True):
        np.testing.assert_array_equal(x, y)  # chunk 0 trains the critic only
    ref = load_checkpoint(tmp_path / "a" / "policy.npz")
    assert any(not np.array_equal(x, y) for x, y in zip(net.weights, ref.weights, strict=True))
    assert ref.meta["trained"]["config"]["algo"] == "ppo"
    cmd = ref.meta["trained"]["command"]  # every option off its default, as the CLI spells it
    assert cmd.startswith("swarmsearch train paper-s2 --algo ppo --steps 64 ")
    assert "--episode-steps 3" in cmd and "--rollout 4" in cmd and cmd.endswith("--seed 0")
    assert "--clip" not in cmd
    assert ref.meta["trained"]["init"] == net.meta["trained"]  # where it started
    train_ppo(cfg, tmp_path / "b")

    class Stop(Exception):
        pass

    def stop(row):
        raise Stop

    with pytest.raises(Stop):
        train_ppo(cfg, tmp_path / "c", progress=stop)  # killed after chunk 0
    assert json.loads((tmp_path / "c" / "state.json").read_text())["done"] == 0
    train_ppo(cfg, tmp_path / "c")
    for d in ("b", "c"):
        got = load_checkpoint(tmp_path / d / "policy.npz")
        for x, y in zip(ref.weights + ref.biases, got.weights + got.biases, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=d)
    rows = (tmp_path / "c" / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 2
    assert "nan" not in rows[1]  # 3-step episodes end in a 4-step chunk: counts logged
    assert (tmp_path / "a" / "learning_curve.png").stat().st_size > 1000
    other = _cfg(seed=1)
    train_ppo(other, tmp_path / "d")
    got = load_checkpoint(tmp_path / "d" / "policy.npz")
    assert any(not np.array_equal(x, y) for x, y in zip(ref.weights, got.weights, strict=True))


def test_ppo_cli_trains_plays_and_refuses_what_does_not_apply(tmp_path):
    run = CliRunner()
    out = tmp_path / "p"
    args = ["train", "paper-s2", "--algo", "ppo", "--steps", "32", "--episode-steps", "6",
            "--num-envs", "2", "--rollout", "4", "--chunk", "1", "--batch", "16",
            "--critic-warmup", "0", "--eval-episodes", "1", "--out", str(out), "-q"]
    r = run.invoke(main, args)
    assert r.exit_code == 0, r.output
    r = run.invoke(main, ["run", "paper-s2", "-p", "learned", "--steps", "5", "-q", "--out",
                          str(tmp_path / "r"), "--set",
                          f'planners.learned.checkpoint="{out / "policy.npz"}"'])
    assert r.exit_code == 0, r.output
    bad_ckpt = tmp_path / "bad.npz"
    bad_ckpt.write_bytes(b"not a checkpoint")
    for bad, field in ((["--expert", "greedy"], "--expert"),
                       (["--init", str(tmp_path / "nosuch.npz")], "--init"),
                       (["--init", str(bad_ckpt)], "--init"),
                       (["--steps", "33"], "differs in")):
        r = run.invoke(main, args[:-3] + bad + args[-3:])
        assert r.exit_code == 2 and field in r.output, (bad, r.output)
        assert "Traceback" not in r.output
    r = run.invoke(main, ["train", "paper-s2", "--init", str(SHIPPED), "--out",
                          str(tmp_path / "x"), "-q"])
    assert r.exit_code == 2 and "--init" in r.output
    assert not (tmp_path / "x").exists()
