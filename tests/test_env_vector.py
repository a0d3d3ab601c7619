"""The vectorised env (issue 22): episode for episode the single env, the window, uint8, workers,
the SB3 adapter."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

import swarmsearch.env as E  # noqa: E402
from swarmsearch import load_scenario  # noqa: E402
from swarmsearch.env.vector import VectorSearchEnv  # noqa: E402
from swarmsearch.env.vector_nb import fill_views_nb  # noqa: E402


def _names(a: int) -> list[str]:
    return [E.agent_name(i) for i in range(a)]


class _Singles:
    """E single PettingZoo envs played as the vector env's rule says: env k from root seed
    s + k, then its unseeded resets; each driven by a planner so contacts and rules happen."""

    def __init__(self, scenario, n: int, seed: int, planner: str | None, **options):
        self.envs = [E.parallel_env(scenario, **options) for _ in range(n)]
        self.pols = [E.PlannerPolicy(planner, env) if planner else None for env in self.envs]
        self.obs = [env.reset(seed=seed + k)[0] for k, env in enumerate(self.envs)]
        self.rng = np.random.default_rng(seed)

    def actions(self) -> np.ndarray:
        rows = []
        for env, pol, obs in zip(self.envs, self.pols, self.obs, strict=True):
            a = env.possible_agents
            if not env.agents:  # the vector env ignores the actions of an env it resets
                rows.append(self.rng.integers(0, 3, len(a)))
            elif pol is None:
                rows.append(self.rng.integers(0, 3, len(a)))
            else:
                act = pol(obs)
                rows.append([act.get(n, 1) for n in a])
        return np.array(rows, dtype=np.int64)


def _check_same(vec_out, singles: _Singles, acts: np.ndarray, mode: str, t: int) -> None:
    obs, rew, term, trunc, infos = vec_out
    for k, env in enumerate(singles.envs):
        names = env.possible_agents
        if mode == "next_step" and not env.agents:
            o, inf = env.reset()
            singles.obs[k] = o
            assert (rew[k] == 0).all() and not term[k].any() and not trunc[k].any()
            for i, n in enumerate(names):
                assert np.array_equal(obs[k, i], o[n]), (t, k, i)
                assert np.array_equal(infos["action_mask"][k, i], inf[n]["action_mask"])
            continue
        live = list(env.agents)
        o, r, te, tr, inf = env.step({n: int(acts[k, i]) for i, n in enumerate(names)
                                      if n in live})
        for i, n in enumerate(names):
            if n not in live:  # lost before this step
                assert rew[k, i] == 0.0 and not term[k, i] and not trunc[k, i]
                continue
            assert rew[k, i] == r[n], (t, k, i, rew[k, i], r[n])
            assert term[k, i] == te[n] and trunc[k, i] == tr[n], (t, k, i)
        ended = not env.agents
        if mode == "same_step" and ended:
            assert infos["_final_obs"][k]
            for i, n in enumerate(names):
                if n in o:
                    assert np.array_equal(infos["final_obs"][k][i], o[n]), (t, k, i)
            o, inf = env.reset()
            live = list(names)
        for i, n in enumerate(names):
            if n in o and n in inf:
                assert np.array_equal(obs[k, i], o[n]), (t, k, i)
                assert np.array_equal(infos["action_mask"][k, i], inf[n]["action_mask"]), (t, k)
        assert infos["found"][k] == env.sim.n_found and infos["step"][k] == env.sim.t
        assert (infos["seed"][k], infos["episode"][k]) == (env.session.seed, env.session.episode)
        singles.obs[k] = o


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
@pytest.mark.parametrize(("planner", "steps", "options"), [
    ("greedy", 14, {}),
    # long enough for the oracle to declare targets (found bonus, rules, new static planes)
    ("oracle", 45, {"team_reward": True, "false_penalty": 0.5}),
    (None, 14, {"reward": "sparse"}),
])
def test_vector_env_is_the_single_env_episode_for_episode(mode, planner, steps, options) -> None:
    # every env ends and auto-resets at least twice
    n, seed = 3, 11
    vec = VectorSearchEnv("paper-s2", n, max_steps=steps, autoreset_mode=mode, **options)
    singles = _Singles("paper-s2", n, seed, planner, max_steps=steps, **options)
    obs, infos = vec.reset(seed=seed)
    for k, env in enumerate(singles.envs):
        for i, name in enumerate(env.possible_agents):
            assert np.array_equal(obs[k, i], singles.obs[k][name])
    assert list(infos["seed"]) == [seed + k for k in range(n)]
    found = 0
    for t in range(2 * steps + 4):
        acts = singles.actions()
        out = vec.step(acts)
        _check_same(out, singles, acts, mode, t)
        found += int(out[4]["found"].sum())
    assert (vec.sessions[0].episode >= 2) and (planner != "oracle" or found > 0)


def test_lost_uavs_terminate_and_stay_in_the_batch() -> None:
    sc = load_scenario("paper-s2").with_updates(**{"threats.loss_prob": 1.0, "steps": 120})
    opts = {"loss_penalty": 10.0, "found_bonus": 0.0}
    vec = VectorSearchEnv(sc, 2, **opts)
    singles = _Singles(sc, 2, 0, "oracle", **opts)
    vec.reset(seed=0)
    lost = 0
    for t in range(120):
        acts = singles.actions()
        before = vec._alive.copy()
        out = vec.step(acts)
        _check_same(out, singles, acts, "next_step", t)
        gone = before & ~out[4]["alive"]
        assert (out[2][gone]).all() and (out[1][gone] < -9.0).all()
        lost += int(gone.sum())
        if all(not env.agents for env in singles.envs):
            break
    assert lost > 0


def test_the_simulators_update_the_bound_arrays_in_place() -> None:
    """The vector env gathers poses, alive flags and feasible actions from each simulator's own
    arrays, bound at reset: they must stay the arrays the steps write."""
    vec = VectorSearchEnv("paper-s2", 2, max_steps=30)
    vec.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(30):
        vec.step(rng.integers(0, 3, (2, 4)))
        for k, sess in enumerate(vec.sessions):
            sim = sess.sim
            assert np.shares_memory(vec._lxy[k], sim.uav_xy)
            assert np.shares_memory(vec._lfeas[k], sim.feasible())
            assert np.shares_memory(vec._lal[k], sim.uav_alive)
            assert np.shares_memory(vec._lh[k], sim.uav_heading)
            assert np.array_equal(vec._xy[k], sim.uav_xy)


def test_reset_seeds_and_episodes() -> None:
    vec = VectorSearchEnv("paper-s2", 3, max_steps=5)
    _, inf = vec.reset(seed=[4, 9, 2])
    assert list(inf["seed"]) == [4, 9, 2] and list(inf["episode"]) == [0, 0, 0]
    _, inf = vec.reset()
    assert list(inf["episode"]) == [1, 1, 1]
    _, inf = vec.reset(seed=7, options={"episode": 3})
    assert list(inf["seed"]) == [7, 8, 9] and list(inf["episode"]) == [3, 3, 3]
    _, inf = vec.reset(options={"reset_mask": np.array([False, True, False])})
    assert list(inf["episode"]) == [3, 4, 3]
    # never seeded: a root seed drawn from the env's own generator, then s + k
    _, inf = VectorSearchEnv("paper-s2", 3, max_steps=5).reset()
    assert np.array_equal(np.diff(inf["seed"]), [1, 1])


def test_spaces_and_bad_arguments() -> None:
    vec = VectorSearchEnv("paper-s2", 2, observation="window", window=7, dtype="uint8")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, 4, 15, 7, 7) and obs.dtype == np.uint8
    assert vec.observation_space.contains(obs)
    assert vec.single_observation_space.shape == (4, 15, 7, 7)
    assert vec.action_space.shape == (2, 4)
    assert vec.metadata["autoreset_mode"].value == "NextStep"
    for kw in ({"num_envs": 0}, {"window": 4}, {"dtype": "float16"}, {"observation": "cone"},
               {"autoreset_mode": "never"}, {"workers": 3}, {"reward": lambda ctx: 0},
               {"rule_weights": True}, {"render_mode": "rgb_array"}, {"max_stpes": 3}):
        args = {"num_envs": 2, **kw}
        with pytest.raises(ValueError):
            VectorSearchEnv("paper-s2", **args)
    with pytest.raises(ValueError, match="shared belief"):
        VectorSearchEnv("paper-s2-comms", 2)
    with pytest.raises(ValueError, match="actions"):
        vec.step(np.ones((2, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="actions"):
        vec.step(np.full((2, 4), 3))
    with pytest.raises(RuntimeError):
        VectorSearchEnv("paper-s2", 2).step(np.ones((2, 4), dtype=np.int64))


# --------------------------------------------------------------------------- the window
def _padded_slice(full: np.ndarray, cx: int, cy: int, r: int) -> np.ndarray:
    """The window by NumPy: a slice of the full view zero-padded outside the area on planes
    0-8; planes 9-14 (the agent's scalars) constant."""
    p = r + 8  # the turning margin is 2 cells: a UAV's cell is never further out
    pad = np.pad(full, ((0, 0), (p, p), (p, p)))
    out = pad[:, cx - r + p: cx + r + 1 + p, cy - r + p: cy + r + 1 + p].copy()
    out[9:] = full[9:, :1, :1]
    return out


@pytest.mark.parametrize("window", [1, 11, 15])
def test_window_is_a_slice_of_the_full_view(window: int) -> None:
    r = (window - 1) // 2
    full = VectorSearchEnv("paper-s2", 2, max_steps=40)
    win = VectorSearchEnv("paper-s2", 2, max_steps=40, observation="window", window=window)
    fo, _ = full.reset(seed=3)
    wo, _ = win.reset(seed=3)
    rng = np.random.default_rng(0)
    cell = full.model.cell_km
    edges = 0
    for t in range(41):
        for k in range(2):
            for i in range(4):
                x, y = full._xy[k, i]
                cx, cy = int(np.floor(x / cell)), int(np.floor(y / cell))
                edges += not (r <= cx < 40 - r and r <= cy < 40 - r)
                assert np.array_equal(wo[k, i], _padded_slice(fo[k, i], cx, cy, r)), (t, k, i)
        a = rng.integers(0, 3, (2, 4))
        fo = full.step(a)[0]
        wo = win.step(a)[0]
    assert window == 1 or edges > 0  # paper-s2's UAVs start at the edges and in the margin


def test_window_values_at_the_borders_by_hand() -> None:
    # one env, two agents on a 6 x 5 grid of 1 km cells, radius 1 (3 x 3 windows)
    nx, ny = 6, 5
    tpm = np.zeros((1, 2, nx, ny))
    tpm[0, 0] = np.arange(nx * ny).reshape(nx, ny) / 100.0
    static = np.ones((1, 5, nx, ny), dtype=np.float32)
    xy = np.array([[[0.5, 0.5], [-0.3, 4.5]]])  # cell (0, 0); x in the margin (cell -1, 4)
    heading = np.zeros((1, 2))
    alive = np.ones((1, 2), dtype=bool)
    out = np.full((1, 2, 15, 3, 3), 7.0, dtype=np.float32)
    lo, span = np.array([-1.0, -1.0]), np.array([8.0, 7.0])
    fill_views_nb(out, np.array([0]), tpm, static, xy, heading, alive, np.array([0.5]),
                  lo, span, 1.0, 1, False)
    a = out[0, 0]
    f32 = np.float32
    # row u = 0 and column w = 0 are outside the area (x = -1 or y = -1): zero
    assert (a[:9, 0, :] == 0).all() and (a[:9, :, 0] == 0).all()
    assert a[0, 1, 1] == f32(0.0) and a[0, 1, 2] == f32(0.01) and a[0, 2, 1] == f32(0.05)
    assert a[0, 2, 2] == f32(0.06) and a[2, 2, 2] == 1.0 and a[1, 1, 1] == 0.0
    assert a[7, 1, 1] == 1.0 and a[7].sum() == 1.0  # own cell at the centre
    assert (a[8] == 0).all()  # the other UAV is in the margin: on no cell
    assert (a[9] == f32(1.5 / 8.0)).all() and (a[14] == f32(0.5)).all()
    b = out[0, 1]  # centred on (-1, 4): columns u = 0, 1 are x = -2, -1; w = 2 is y = 5
    assert (b[:9, :2, :] == 0).all() and (b[:9, :, 2] == 0).all()
    assert b[0, 2, 0] == f32(0.03) and b[0, 2, 1] == f32(0.04)
    assert (b[7] == 0).all()  # in the margin: no own cell
    assert (b[9] == f32((-0.3 - -1.0) / 8.0)).all() and (b[13] == 1.0).all()


def test_uint8_is_the_rounded_float_view() -> None:
    f = VectorSearchEnv("paper-s2", 2, observation="window", window=9)
    q = VectorSearchEnv("paper-s2", 2, observation="window", window=9, dtype="uint8")
    fo, _ = f.reset(seed=1)
    qo, _ = q.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(30):
        want = np.floor(fo * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)
        assert np.array_equal(qo, want)
        a = rng.integers(0, 3, (2, 4))
        fo, qo = f.step(a)[0], q.step(a)[0]
    assert np.abs(qo / 255.0 - fo).max() <= 1 / 510 + 1e-7


def test_copy_false_alternates_two_buffers() -> None:
    ref = VectorSearchEnv("paper-s2", 2, max_steps=4)
    vec = VectorSearchEnv("paper-s2", 2, max_steps=4, copy=False)
    r1, _ = ref.reset(seed=0)
    o1, _ = vec.reset(seed=0)
    a = np.ones((2, 4), dtype=np.int64)
    o2, r2 = vec.step(a)[0], ref.step(a)[0]
    assert o1 is not o2 and np.array_equal(o1, r1) and np.array_equal(o2, r2)  # o1 still valid
    o3 = vec.step(a)[0]
    assert o3 is o1 and np.array_equal(o3, ref.step(a)[0])  # the call after next reuses it
    # a partial reset carries the other envs' rows over into the new buffer
    o4, _ = vec.reset(options={"reset_mask": np.array([True, False])})
    assert np.array_equal(o4[1], o3[1]) and o4 is o2
    fresh = VectorSearchEnv("paper-s2", 2, max_steps=4)
    assert np.array_equal(o4[0], fresh.reset(seed=0, options={"episode": 1})[0][0])
    # copy=True: new arrays every call
    p1, _ = ref.reset(seed=0)
    p2 = ref.step(a)[0]
    assert not np.shares_memory(p1, p2)


# --------------------------------------------------------------------------- workers
def test_two_workers_give_the_same_batches() -> None:
    kw = {"max_steps": 8, "observation": "window", "autoreset_mode": "same_step"}
    one = VectorSearchEnv("paper-s2", 3, **kw)
    two = VectorSearchEnv("paper-s2", 3, workers=2, **kw)
    try:
        a1, i1 = one.reset(seed=5)
        a2, i2 = two.reset(seed=5)
        assert np.array_equal(a1, a2) and np.array_equal(i1["seed"], i2["seed"])
        rng = np.random.default_rng(0)
        for _ in range(20):
            acts = rng.integers(0, 3, (3, 4))
            r1, r2 = one.step(acts), two.step(acts)
            for x, y in zip(r1[:4], r2[:4], strict=True):
                assert np.array_equal(x, y)
            assert np.array_equal(r1[4]["action_mask"], r2[4]["action_mask"])
            assert np.array_equal(r1[4]["_final_obs"], r2[4]["_final_obs"])
            for k in np.flatnonzero(r1[4]["_final_obs"]):
                assert np.array_equal(r1[4]["final_obs"][k], r2[4]["final_obs"][k])
    finally:
        two.close()


# --------------------------------------------------------------------------- SB3
_SB3_CHECK = """
import numpy as np
from stable_baselines3 import PPO

from swarmsearch.env.sb3 import SB3VecEnv
from swarmsearch.env.vector import VectorSearchEnv

env = SB3VecEnv("paper-s2", 2, observation="window", max_steps=6)
ref = VectorSearchEnv("paper-s2", 2, observation="window", max_steps=6,
                      autoreset_mode="same_step")
env.seed(4)
obs = env.reset()
robs, _ = ref.reset(seed=4)
assert obs.shape == (8, 15, 11, 11) and np.array_equal(obs, robs.reshape(8, 15, 11, 11))
for t in range(6):
    acts = np.full(8, 1)
    obs, rew, dones, infos = env.step(acts)
    ro, rr, rte, rtr, rinf = ref.step(acts.reshape(2, 4))
    assert np.array_equal(obs, ro.reshape(8, 15, 11, 11))
    assert np.array_equal(rew, rr.reshape(8).astype(np.float32))
    assert list(dones) == [t == 5] * 8
    if t == 5:
        assert all(inf["TimeLimit.truncated"] for inf in infos)
        assert np.array_equal(infos[5]["terminal_observation"], rinf["final_obs"][1][1])
assert len(env.env_method("action_masks")) == 8
model = PPO("MlpPolicy", env, n_steps=8, batch_size=32, n_epochs=1, seed=0, device="cpu")
model.learn(64)
assert model.num_timesteps >= 64
print("ok")
"""


def test_sb3_vec_env_flattens_the_agents() -> None:
    """SB3's view: E·A one-agent envs, entry k·A + i is agent i of env k, the same batches as
    the vector env in same_step mode, and PPO trains on it.  In a fresh process: importing
    torch here would load its OpenMP pool into the test worker, which other tests count."""
    pytest.importorskip("stable_baselines3")
    res = subprocess.run([sys.executable, "-c", _SB3_CHECK], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stderr[-2000:]


# --------------------------------------------------------------------------- bench
def test_bench_vector_section_shape() -> None:
    from swarmsearch.bench import VECTOR_VARIANTS, bench_vector, format_vector

    rep = bench_vector(envs=(1, 2), workers=(1,), repeats=1)
    assert rep is not None and rep["uavs"] == 4 and rep["episode_steps"] == 200
    assert {r["observation"] for r in rep["rows"]} == set(VECTOR_VARIANTS)
    assert [(r["envs"], r["workers"]) for r in rep["rows"][:2]] == [(1, 1), (2, 1)]
    assert all(r["agent_steps_per_s"] > 0 and r["us_per_agent_step"] > 0 for r in rep["rows"])
    assert rep["new_episode_ms"] > 0 and "agent-steps/s" in format_vector(rep)
