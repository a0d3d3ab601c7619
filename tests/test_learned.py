"""The learned contestant: its features by hand, its NumPy forward pass against torch's, the
checkpoint format, the planner in the registry, and ``swarmsearch train`` (deterministic,
resumable, bad input)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from swarmsearch.cli import main
from swarmsearch.config import load_scenario
from swarmsearch.core.model import SearchModel
from swarmsearch.env.learned import (
    DEFAULT_FEATURES,
    SHIPPED,
    FeatureGeometry,
    MLPPolicy,
    agent_features,
    feature_count,
    load_checkpoint,
    save_checkpoint,
)
from swarmsearch.env.observations import AGENT_CHANNELS

SPEC = {"patch_behind": 1, "patch_ahead": 4, "patch_side": 3, "sectors": 4,
        "ring_edges": [0.0, 2.0]}


def _geo() -> FeatureGeometry:
    return FeatureGeometry(SearchModel.from_scenario(load_scenario("paper-s2")))


def _planes(geo: FeatureGeometry, x: float, y: float, h: float, t: float = 0.25) -> np.ndarray:
    p = np.zeros((1, AGENT_CHANNELS, geo.nx, geo.ny), dtype=np.float32)
    p[0, 2:4] = 1.0  # search mask: everything counts
    p[0, 9] = (x - geo.lo[0]) / geo.span[0]
    p[0, 10] = (y - geo.lo[1]) / geo.span[1]
    p[0, 11] = (math.cos(h) + 1) / 2
    p[0, 12] = (math.sin(h) + 1) / 2
    p[0, 13] = 1.0
    p[0, 14] = t
    return p


def test_features_patch_and_rings_by_hand():
    """A UAV at the centre of cell (10, 10) heading north (+y).  The patch: rows from one cell
    behind to two ahead, columns lateral -1..1 with +1 to the left of the heading (-x): a hot
    cell two ahead is [3, 1], one to the left (west) [1, 2], one to the right (east) [1, 0].
    The rings: four sectors centred ahead (0), left (1), behind (2), right (3); ring 0 below
    2 cells, ring 1 from 2 on."""
    geo = _geo()
    c = geo.cell
    x, y = 10.5 * c, 10.5 * c
    p = _planes(geo, x, y, math.pi / 2)
    p[0, 0, 10, 12] = 0.5  # two cells ahead (north)
    p[0, 1, 9, 10] = 0.25  # one cell to the left (west), subsurface
    p[0, 0, 10, 13] = 0.125  # three ahead (ring 1)
    p[0, 8, 11, 10] = 1.0  # another UAV one cell to the right (east)
    f = agent_features(p, np.array([[1, 0, 1]]), geo, SPEC)[0]
    assert f.shape == (feature_count(SPEC, 3),) == (4 * 3 * 5 + 2 * 4 * 2 + 6 + 3,)
    patch = f[:60].reshape(5, 4, 3)  # [plane, ahead (-1..2), lateral (-1..1)]
    assert patch[0, 3, 1] == pytest.approx(0.5)  # surface revenue two ahead
    assert patch[0, 1, 1] == 0.0  # the UAV's own cell is cold
    assert patch[1, 1, 2] == pytest.approx(0.25)  # lateral +1 = left of the heading (west)
    assert patch[2, 1, 0] == 1.0  # the other UAV, lateral -1 = right (east)
    assert not patch[4].any()  # all inside the area
    rings = f[60:76].reshape(2, 4, 2)  # [revenue / others, sector, ring]
    assert rings[0, 0, 1] == pytest.approx(0.5 + 0.125)  # two and three ahead: ring 1
    assert rings[0, 1, 0] == pytest.approx(0.25)  # one to the left: ring 0
    assert rings[1, 3, 0] == pytest.approx(1.0)  # the other UAV, to the right
    assert rings[0].sum() == pytest.approx(0.875)
    np.testing.assert_allclose(f[76:82], [p[0, k, 0, 0] for k in range(9, 15)], rtol=1e-6)
    np.testing.assert_array_equal(f[82:], [1, 0, 1])


def test_features_mark_the_outside_and_read_uint8_planes():
    """At the west edge heading west, the points ahead are outside: flagged 1, revenue 0; the
    uint8 observation (255·v) gives the float one's features to 1/510."""
    geo = _geo()
    c = geo.cell
    p = _planes(geo, 0.5 * c, 5.5 * c, math.pi)
    p[0, 0] = 0.2
    f = agent_features(p, np.ones((1, 3)), geo, SPEC)[0]
    patch = f[:60].reshape(5, 4, 3)
    assert patch[4, 2:].all() and not patch[4, :2].any()  # ahead of x = 0: outside
    assert (patch[0, 2:] == 0).all() and (patch[0, :2] == pytest.approx(0.2))
    q = np.round(p * 255).astype(np.uint8)
    fq = agent_features(q, np.ones((1, 3)), geo, SPEC)[0]
    np.testing.assert_allclose(fq[:60], f[:60], atol=1 / 510 + 1e-6)


class _FlatGeo:
    """A feature geometry whose positions decode exactly from float32 planes (span 16 km, cell
    0.5 km): a UAV on a cell centre sees cells exactly on its rings' and sectors' edges."""

    def __init__(self, n: int = 32):
        self.lo = np.array([0.0, 0.0])
        self.span = np.array([16.0, 16.0])
        self.cell = 0.5
        self.nx = self.ny = n
        m, k = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        self.centres = np.stack([(m.ravel() + 0.5) * 0.5, (k.ravel() + 0.5) * 0.5], axis=1)


def test_compiled_features_equal_the_numpy_reference_bit_for_bit():
    """agent_features_nb against the NumPy reference: the shipped layout on paper-s2 planes at
    random poses, and a geometry where cells lie exactly on the ring edges (3 and 5 cells: the
    3-4-5 triangle) and on the sector edges (4 sectors: the diagonals), where the compiled
    pass must fall back to the written formula."""
    geo = _geo()
    rng = np.random.default_rng(4)
    for trial in range(60):
        p = rng.random((3, AGENT_CHANNELS, geo.nx, geo.ny)).astype(np.float32)
        p[:, 9:15] = rng.random((3, 6, 1, 1)).astype(np.float32)
        masks = rng.integers(0, 2, (3, 3))
        fast = agent_features(p, masks, geo, DEFAULT_FEATURES)
        ref = agent_features(p, masks, geo, DEFAULT_FEATURES, backend="numpy")
        assert fast.dtype == ref.dtype == np.float32
        np.testing.assert_array_equal(fast, ref, err_msg=str(trial))
    flat = _FlatGeo()
    edges = {"patch_behind": 1, "patch_ahead": 3, "patch_side": 3, "sectors": 4,
             "ring_edges": [0.0, 3.0, 5.0]}
    on_edge = 0
    for cx, cy in ((10, 10), (3, 20), (0, 0), (16, 5)):
        for cs in ((1.0, 0.5), (0.5, 1.0), (0.0, 0.5), (0.5, 0.0)):  # E, N, W, S
            p = np.zeros((1, AGENT_CHANNELS, 32, 32), dtype=np.float32)
            p[0, :9] = rng.random((9, 32, 32)).astype(np.float32)
            p[0, 9] = (cx + 0.5) * 0.5 / 16.0
            p[0, 10] = (cy + 0.5) * 0.5 / 16.0
            p[0, 11], p[0, 12] = cs
            fast = agent_features(p, np.ones((1, 3)), flat, edges)
            ref = agent_features(p, np.ones((1, 3)), flat, edges, backend="numpy")
            np.testing.assert_array_equal(fast, ref, err_msg=f"{cx, cy, cs}")
            on_edge += 1
    assert on_edge == 16


def _tiny_policy(k: int = 3, n_in: int = 10, seed: int = 0) -> MLPPolicy:
    rng = np.random.default_rng(seed)
    sizes = [n_in, 7, 5, k]
    ws = [rng.normal(size=(a, b)).astype(np.float32)
          for a, b in zip(sizes, sizes[1:], strict=False)]
    bs = [rng.normal(size=b).astype(np.float32) for b in sizes[1:]]
    return MLPPolicy(ws, bs, rng.normal(size=n_in), rng.uniform(0.5, 2, n_in),
                     {"features": DEFAULT_FEATURES})


def test_numpy_forward_by_hand():
    """One hidden layer by hand: relu((x - m)/s · W0 + b0) · W1 + b1."""
    pol = MLPPolicy([np.array([[1.0, -1.0]]), np.array([[2.0, 0.0, 1.0], [1.0, 1.0, -1.0]])],
                    [np.array([0.5, 0.0]), np.array([0.0, 0.0, 0.25])], np.array([1.0]),
                    np.array([2.0]), {})
    # x = 3: (3 - 1)/2 = 1 -> hidden (1.5, -1) -> relu (1.5, 0) -> (3, 0, 1.75)
    np.testing.assert_allclose(pol.logits(np.array([[3.0]])), [[3.0, 0.0, 1.75]])
    assert pol.act(np.array([[3.0]]), np.array([[0, 1, 1]]))[0] == 2  # 0 masked off
    assert pol.act(np.array([[3.0]]), np.array([[0, 0, 0]]))[0] == 0  # none allowed: best


def test_numpy_forward_equals_torch():
    torch = pytest.importorskip("torch")
    from swarmsearch.train.dagger import torch_model

    pol = _tiny_policy()
    x = np.random.default_rng(1).normal(size=(64, 10)).astype(np.float32)
    with torch.no_grad():
        want = torch_model(pol)(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(pol.logits(x), want, rtol=1e-5, atol=1e-5)


def test_checkpoint_round_trip_and_refusals(tmp_path):
    pol = _tiny_policy()
    path = tmp_path / "p.npz"
    save_checkpoint(path, pol)
    back = load_checkpoint(path)
    for a, b in zip(pol.weights + pol.biases, back.weights + back.biases, strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.meta["format"] == "swarmsearch-mlp-1"
    bad = tmp_path / "pickled.npz"
    np.savez(bad, meta=np.array(json.dumps({"format": "swarmsearch-mlp-1"})),
             W0=np.array([object()], dtype=object))
    with pytest.raises(ValueError, match="pickled.npz"):
        load_checkpoint(bad)
    other = tmp_path / "other.npz"
    np.savez(other, meta=np.array(json.dumps({"format": "something-else"})))
    with pytest.raises(ValueError, match="format 'something-else'"):
        load_checkpoint(other)
    with pytest.raises(ValueError, match="cannot read"):
        load_checkpoint(tmp_path / "missing.npz")


def test_the_shipped_checkpoint_is_small_plain_and_for_paper_s2():
    assert SHIPPED.stat().st_size <= 5 * 2**20
    with np.load(SHIPPED, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)
    pol = load_checkpoint(SHIPPED)
    assert pol.meta["scenario"] == "paper-s2"
    assert "swarmsearch train" in pol.meta["trained"]["command"]


def test_learned_plays_a_sweep_episode_and_refuses_a_bad_checkpoint(tmp_path):
    from swarmsearch.planners import planner_names
    from swarmsearch.runner import run_episode

    assert "learned" in planner_names()
    sc = load_scenario("paper-s2")
    a = run_episode(sc, "learned", seed=3, episode=0, steps=30)
    b = run_episode(sc, "learned", seed=3, episode=0, steps=30)
    np.testing.assert_array_equal(a.sim.rec["uav_xy"], b.sim.rec["uav_xy"])
    r = CliRunner().invoke(main, ["run", "paper-s2", "-p", "learned", "--steps", "5", "--out",
                                  str(tmp_path / "r"), "--set",
                                  'planners.learned.checkpoint="/no/such.npz"'])
    assert r.exit_code == 2 and "/no/such.npz" in r.output


def _cfg(**kw):
    from swarmsearch.train import TrainConfig

    base = dict(scenario="paper-s2", expert="greedy", steps=60, episode_steps=15,
                episodes_per_iter=2, hidden=(8,), epochs=2, eval_episodes=1, features=SPEC)
    base.update(kw)
    return TrainConfig(**base)


def test_train_is_deterministic_and_resumes_to_the_same_bits(tmp_path):
    pytest.importorskip("torch")
    from swarmsearch.train import train

    cfg = _cfg()
    train(cfg, tmp_path / "a")
    train(cfg, tmp_path / "b")

    class Stop(Exception):
        pass

    def stop(row):
        raise Stop

    with pytest.raises(Stop):
        train(cfg, tmp_path / "c", progress=stop)  # killed after iteration 0
    assert json.loads((tmp_path / "c" / "state.json").read_text())["done"] == 0
    train(cfg, tmp_path / "c")
    ref = load_checkpoint(tmp_path / "a" / "policy.npz")
    for d in ("b", "c"):
        got = load_checkpoint(tmp_path / d / "policy.npz")
        for x, y in zip(ref.weights + ref.biases, got.weights + got.biases, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=d)
    rows = (tmp_path / "c" / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 2  # header, iterations 0 and 1
    assert (tmp_path / "a" / "learning_curve.png").stat().st_size > 1000


def test_train_cli_runs_and_refuses_bad_arguments(tmp_path):
    pytest.importorskip("torch")
    run = CliRunner()
    out = tmp_path / "t"
    args = ["train", "paper-s2", "--expert", "greedy", "--steps", "30", "--episode-steps", "15",
            "--episodes-per-iter", "2", "--hidden", "8", "--eval-episodes", "1", "--out",
            str(out), "-q"]
    r = run.invoke(main, args)
    assert r.exit_code == 0, r.output
    assert (out / "policy.npz").exists() and (out / "checkpoints" / "iter-000.npz").exists()
    pol = load_checkpoint(out / "policy.npz")
    r = run.invoke(main, ["run", "paper-s2", "-p", "learned", "--steps", "5", "-q", "--out",
                          str(tmp_path / "r"), "--set",
                          f'planners.learned.checkpoint="{out / "policy.npz"}"'])
    assert r.exit_code == 0, r.output  # the trained policy plays as `learned`
    assert pol.meta["trained"]["config"]["expert"] == "greedy"
    for bad, field in ((["--expert", "oracle"], "--expert"), (["--hidden", "0"], "--hidden"),
                       (["--expert", "nosuch"], "--expert"), (["--steps", "31"], "differs in")):
        r = run.invoke(main, args[:-3] + bad + args[-3:])
        assert r.exit_code == 2 and field in r.output, (bad, r.output)
