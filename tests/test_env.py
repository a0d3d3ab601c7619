"""The RL adapter (issue 5): PettingZoo and Gymnasium conformance, seeding, planner policies."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402

import swarmsearch  # noqa: E402
import swarmsearch.env as E  # noqa: E402
from swarmsearch import Simulator, builtin_names, load_scenario, run_episode  # noqa: E402
from swarmsearch.planners import planner_names  # noqa: E402

SCENARIOS = [n for n in builtin_names() if not load_scenario(n).own_beliefs]  # one map
PZ_SCENARIOS = builtin_names()  # the PettingZoo env also flies own beliefs
SHORT = 25


def _no_user_warnings(caught: list[warnings.WarningMessage]) -> None:
    bad = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert not bad, bad


# --------------------------------------------------------------------------- conformance
@pytest.mark.parametrize("scenario", PZ_SCENARIOS)
def test_pettingzoo_parallel_api(scenario: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(E.parallel_env(scenario, max_steps=SHORT), num_cycles=1000)
    _no_user_warnings(caught)


@pytest.mark.parametrize("scenario", PZ_SCENARIOS)
def test_pettingzoo_parallel_seed(scenario: str) -> None:
    parallel_seed_test(lambda: E.parallel_env(scenario, max_steps=SHORT), num_cycles=SHORT)


@pytest.mark.parametrize("scenario", PZ_SCENARIOS)
def test_pettingzoo_aec_api(scenario: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(E.aec_env(scenario, max_steps=SHORT), num_cycles=1000)
    _no_user_warnings(caught)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_gymnasium_check_env(scenario: str) -> None:
    env = gymnasium.make(E.ENV_ID, scenario=scenario, max_steps=SHORT, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    _no_user_warnings(caught)
    assert isinstance(env.unwrapped, E.SearchEnv)
    n, k = len(env.unwrapped.scenario.uavs), env.unwrapped.scenario.fleet.turn_choices
    assert env.action_space == gymnasium.spaces.MultiDiscrete([k] * n)
    assert env.observation_space.shape == (E.state_channels(n), 40, 40)


def test_gymnasium_make_default_scenario_length() -> None:
    env = gymnasium.make(E.ENV_ID, scenario="paper-s2")
    env.reset(seed=0)
    assert env.unwrapped.sim.steps == load_scenario("paper-s2").steps


def test_import_swarmsearch_needs_no_rl_extra() -> None:
    code = (
        "import sys\n"
        "sys.modules['gymnasium'] = None\n"
        "sys.modules['pettingzoo'] = None\n"
        "import swarmsearch\n"
        "from swarmsearch import run_episode, load_scenario\n"
        "assert 'swarmsearch.env' not in sys.modules\n"
        "try:\n"
        "    import swarmsearch.env\n"
        "except ImportError as e:\n"
        "    assert 'swarmsearch[rl]' in str(e), e\n"
        "else:\n"
        "    raise SystemExit('imported without gymnasium')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- seeding
def test_reset_seed_is_the_cli_episode() -> None:
    sc = load_scenario("paper-s2")
    env = E.parallel_env("paper-s2")
    for seed, episode in ((0, 0), (11, 0), (11, 3)):
        opts = {"episode": episode} if episode else None
        env.reset(seed=seed, options=opts)
        ref = Simulator(sc, seed, episode, record=False)
        assert (env.session.seed, env.session.episode) == (seed, episode)
        assert np.array_equal(env.sim.tpm, ref.tpm)
        assert np.array_equal(env.sim.targets.xy, ref.targets.xy)
        assert np.array_equal(env.sim.uav_xy, ref.uav_xy)
    env.reset(seed=5)
    env.reset()
    assert (env.session.seed, env.session.episode) == (5, 1)
    assert np.array_equal(env.sim.targets.xy, Simulator(sc, 5, 1, record=False).targets.xy)


def test_reset_rejects_bad_seed_and_episode() -> None:
    env = E.parallel_env("paper-s2")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="episode"):
        env.reset(seed=0, options={"episode": -2})


def test_unknown_option_is_an_error() -> None:
    with pytest.raises(ValueError, match="max_stpes"):
        E.parallel_env("paper-s2", max_stpes=10)
    with pytest.raises(ValueError, match="reward"):
        E.SearchEnv("paper-s2", reward="dense")


# --------------------------------------------------------------------------- planners
def _assert_same_step(sim: Simulator, ref: Simulator, t: int) -> None:
    rec = ref.rec
    assert np.array_equal(sim.uav_xy, rec["uav_xy"][t]), f"UAV positions differ at step {t}"
    assert np.array_equal(sim.uav_heading, rec["uav_heading"][t])
    assert np.array_equal(sim.tpm, rec["tpm"][t]), f"TPM differs at step {t}"
    assert sim.n_found == ref.found_series[t], f"found count differs at step {t}"
    assert sim.false_contacts == ref.false_series[t]


EQUIV_STEPS = 60


@pytest.mark.parametrize("planner", planner_names())
def test_planner_policy_flies_the_run_episode(planner: str) -> None:
    seed = 7
    sc = load_scenario("paper-s2").with_updates(steps=EQUIV_STEPS)
    ref = run_episode(sc, planner, seed=seed, record=True).sim
    env = E.parallel_env("paper-s2", max_steps=EQUIV_STEPS)
    policy = E.PlannerPolicy(planner, env)
    obs, _ = env.reset(seed=seed)
    t = 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        t += 1
        _assert_same_step(env.sim, ref, t)
    assert t == EQUIV_STEPS or env.sim.all_found


def test_env_matches_the_swarmsearch_run_command(tmp_path) -> None:
    from click.testing import CliRunner

    from swarmsearch.cli import main
    from swarmsearch.io import load_trace

    out = tmp_path / "run"
    args = ["run", "paper-s1", "--planner", "lawnmower", "--seed", "9", "--steps", "30"]
    result = CliRunner().invoke(main, [*args, "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    trace = load_trace(out / "trace.npz")
    env = E.parallel_env("paper-s1", max_steps=30)
    policy = E.PlannerPolicy("lawnmower", env)
    obs, _ = env.reset(seed=9)
    t = 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        t += 1
        assert np.array_equal(env.sim.uav_xy, trace["uav_xy"][t])
        assert np.array_equal(env.sim.tpm, trace["tpm"][t])
        assert env.sim.n_found == trace["found_by_step"][t]
    assert t == 30


def test_planner_policy_in_gym_and_aec_envs() -> None:
    seed, steps = 3, 40
    sc = load_scenario("paper-s3").with_updates(steps=steps)
    ref = run_episode(sc, "greedy", seed=seed, record=True).sim

    genv = E.SearchEnv("paper-s3", max_steps=steps)
    gpol = E.PlannerPolicy("greedy", genv)
    obs, _ = genv.reset(seed=seed)
    for t in range(1, steps + 1):
        obs, _, term, trunc, _ = genv.step(gpol(obs))
        _assert_same_step(genv.sim, ref, t)
        if term or trunc:
            break
    assert trunc

    aenv = E.aec_env("paper-s3", max_steps=steps)
    apol = E.PlannerPolicy("greedy", aenv)
    aenv.reset(seed=seed)
    for agent in aenv.agent_iter():
        _, _, term, trunc, _ = aenv.last()
        aenv.step(None if term or trunc else apol.action(agent))
    _assert_same_step(aenv.unwrapped.sim, ref, steps)


def test_planner_policy_rebuilds_per_episode() -> None:
    env = E.parallel_env("paper-s2", max_steps=20)
    policy = E.PlannerPolicy("random", env)
    firsts = []
    for seed in (1, 1, 2):
        obs, _ = env.reset(seed=seed)
        firsts.append(tuple(policy(obs).values()))
        while env.agents:
            obs, *_ = env.step(policy(obs))
    ref = run_episode(load_scenario("paper-s2").with_updates(steps=20), "random", seed=2).sim
    assert firsts[0] == firsts[1]
    assert np.array_equal(env.sim.uav_xy, ref.uav_xy)


# --------------------------------------------------------------------------- actions
def test_infeasible_action_is_repaired_like_the_simulator() -> None:
    env = E.parallel_env("paper-s2", max_steps=60)
    twin = E.parallel_env("paper-s2", max_steps=60)
    obs, infos = env.reset(seed=4)
    twin.reset(seed=4)
    repaired = 0
    while env.agents:
        acts, fixed = {}, {}
        for a in env.agents:
            mask = infos[a]["action_mask"]
            bad = np.flatnonzero(mask == 0)
            acts[a] = int(bad[0]) if bad.size else 0
            ok = np.flatnonzero(mask)
            fixed[a] = int(ok[np.argmin(np.abs(ok - acts[a]))])
            repaired += int(bad.size > 0)
        obs, _, _, _, infos = env.step(acts)
        twin.step(fixed)
        assert np.array_equal(env.sim.uav_xy, twin.sim.uav_xy)
        assert np.array_equal(env.sim.tpm, twin.sim.tpm)
    assert repaired > 0
    assert env.sim.airspace_violations == 0


def test_bad_actions_are_rejected() -> None:
    env = E.parallel_env("paper-s2", max_steps=5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="uav_0"):
        env.step({a: 7 for a in env.agents})
    with pytest.raises(ValueError, match="no action"):
        env.step({"uav_0": 1})
    genv = E.SearchEnv("paper-s2", max_steps=5)
    genv.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        genv.step(np.array([1, 1]))


def test_random_policy_follows_the_masks() -> None:
    env = E.parallel_env("paper-s2", max_steps=80)
    pol = E.RandomPolicy(env, seed=1)
    obs, infos = env.reset(seed=2)
    while env.agents:
        acts = pol(obs)
        for a, v in acts.items():
            assert infos[a]["action_mask"][v] == 1
        obs, _, _, _, infos = env.step(acts)


# --------------------------------------------------------------------------- rewards
def test_expected_revenue_kernel() -> None:
    value = np.zeros((2, 3, 3))
    value[0, 1, 1], value[1, 1, 1], value[1, 2, 0] = 0.5, 0.2, 0.4
    cells = np.array([[[1, 1], [-1, -1]], [[2, 0], [1, 1]]])
    carries = np.array([[True, True], [False, True]])
    pd, pf = np.array([0.9, 0.8]), np.array([0.1, 0.05])
    got = E.expected_revenue(value, cells, carries, pd, pf)
    want0 = (0.8 * 0.5 + 0.1) + (0.75 * 0.2 + 0.05)
    want1 = (0.75 * 0.4 + 0.05) + (0.75 * 0.2 + 0.05)
    assert np.allclose(got, [want0, want1])


def test_jp_reward_is_eq17_on_the_decision_map() -> None:
    env = E.parallel_env("paper-s2", max_steps=30, found_bonus=0.0)
    obs, _ = env.reset(seed=1)
    m = env.session.model
    for _ in range(30):
        before = env.session.core_observation()
        value = np.asarray(before.tpm) * np.asarray(before.search_mask)
        obs, rew, *_ = env.step({a: 1 for a in env.agents})
        sim = env.sim
        for i, a in enumerate(env.possible_agents):
            ij = np.floor(sim.uav_xy[i] / m.cell_km).astype(int)
            inside = (0 <= ij[0] < m.nx) and (0 <= ij[1] < m.ny)
            want = (
                sum(
                    (m.pd[c] - m.pf[c]) * value[c, ij[0], ij[1]] + m.pf[c]
                    for c in range(2)
                    if m.carries[i, c]
                )
                if inside
                else 0.0
            )
            assert rew[a] == pytest.approx(want)
        if not env.agents:
            break


def test_rule_weights_follow_eq17_regions() -> None:
    value = np.full((2, 2, 2), 0.5)
    regions = np.array([[[1, 2], [0, 3]], [[0, 0], [1, 1]]], dtype=np.int8)
    got = E.rule_weighted(value, regions, 2.0, 0.25)
    assert np.array_equal(got, [[[1.0, 0.125], [0.5, 0.5]], [[0.5, 0.5], [1.0, 1.0]]])
    # on a rules-on scenario the weighted reward differs once a rule has fired
    kw = {"max_steps": 150, "found_bonus": 0.0}
    plain = E.parallel_env("paper-s2", **kw)
    weighted = E.parallel_env("paper-s2", rule_weights=True, **kw)
    pol = E.PlannerPolicy("oracle", plain)
    wpol = E.PlannerPolicy("oracle", weighted)
    obs, _ = plain.reset(seed=0)
    weighted.reset(seed=0)
    differ = False
    while plain.agents:
        fired = plain.sim.active_rule >= 0
        _, r1, *_ = plain.step(pol(obs))
        _, r2, *_ = weighted.step(wpol())
        same = all(r1[a] == pytest.approx(r2[a]) for a in r1)
        assert same or fired
        differ |= not same
    assert differ


def test_sparse_rewards_count_targets_and_false_contacts() -> None:
    # paper-s1: greedy finds targets sooner without the rules (docs/model.md, "Association rules")
    env = E.parallel_env("paper-s1", max_steps=150, reward="sparse", false_penalty=1.0)
    pol = E.PlannerPolicy("greedy", env)
    total = 0.0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        episode = 0.0
        while env.agents:
            obs, rew, *_ = env.step(pol(obs))
            episode += sum(rew.values())
        assert episode == pytest.approx(env.sim.n_found - env.sim.false_contacts)
        total += env.sim.n_found
    assert total > 0


def test_team_and_callable_rewards() -> None:
    env = E.parallel_env("paper-s2", max_steps=10, team_reward=True)
    env.reset(seed=0)
    _, rew, *_ = env.step({a: 1 for a in env.agents})
    assert len(set(rew.values())) == 1

    seen = []

    def my_reward(ctx: E.RewardContext) -> np.ndarray:
        seen.append(ctx.sim.t)
        return np.arange(ctx.sim.model.n_uavs, dtype=float)

    env = E.parallel_env("paper-s2", max_steps=10, reward=my_reward)
    env.reset(seed=0)
    _, rew, *_ = env.step({a: 1 for a in env.agents})
    assert rew == {"uav_0": 0.0, "uav_1": 1.0, "uav_2": 2.0, "uav_3": 3.0} and seen == [1]


# --------------------------------------------------------------------------- terminations
def test_lost_uav_terminates_and_leaves() -> None:
    sc = load_scenario("paper-s2").with_updates(**{"threats.loss_prob": 1.0, "steps": 120})
    env = E.parallel_env(sc, loss_penalty=10.0, found_bonus=0.0, jp_weight=0.0)
    pol = E.PlannerPolicy("oracle", env)
    obs, _ = env.reset(seed=0)
    lost_seen = 0
    while env.agents:
        live = list(env.agents)
        alive_before = env.sim.uav_alive.copy()
        obs, rew, term, trunc, infos = env.step(pol(obs))
        assert set(rew) == set(term) == set(trunc) == set(obs) == set(infos) == set(live)
        for a in live:
            i = int(a.split("_")[1])
            if alive_before[i] and not env.sim.uav_alive[i]:
                assert term[a] and not trunc[a] and rew[a] == -10.0 and a not in env.agents
                assert infos[a]["alive"] is False
                lost_seen += 1
    assert lost_seen == env.sim.uavs_lost > 0


def test_all_found_terminates_everyone() -> None:
    env = E.SearchEnv("paper-s2")
    pol = E.PlannerPolicy("oracle", env)
    obs, info = env.reset(seed=0)
    term = trunc = False
    while not (term or trunc):
        obs, _, term, trunc, info = env.step(pol(obs))
    assert term and not trunc and env.sim.all_found and env.sim.t < env.sim.steps
    with pytest.raises(RuntimeError, match="over"):
        env.step(np.ones(4, dtype=np.int64))


def test_truncation_at_the_scenario_steps() -> None:
    env = E.parallel_env("paper-s2", max_steps=12)
    obs, _ = env.reset(seed=0)
    for _ in range(12):
        obs, _, term, trunc, _ = env.step({a: 1 for a in env.agents})
    assert all(trunc.values()) and not any(term.values()) and env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


# --------------------------------------------------------------------------- observations
def test_observation_layout() -> None:
    env = E.parallel_env("paper-s2", max_steps=40)
    obs, _ = env.reset(seed=2)
    for _ in range(15):
        obs, *_ = env.step({a: 1 for a in env.agents})
    sim, m = env.sim, env.session.model
    names = E.CHANNEL_NAMES
    for i, a in enumerate(env.possible_agents):
        o = obs[a]
        assert o.dtype == np.float32 and o.shape == (E.AGENT_CHANNELS, m.nx, m.ny)
        assert np.allclose(o[names.index("tpm_surface")], sim.tpm[0].astype(np.float32))
        assert np.array_equal(o[names.index("mask_subsurface")], sim.search_mask[1])
        ij = np.floor(sim.uav_xy[i] / m.cell_km).astype(int)
        own = o[names.index("own_cell")]
        if 0 <= ij[0] < m.nx and 0 <= ij[1] < m.ny:
            assert own[ij[0], ij[1]] == 1.0 and own.sum() == 1.0
        assert o[names.index("time")].max() == pytest.approx(15 / 40)
        h = sim.uav_heading[i]
        assert o[names.index("own_cos")][0, 0] == pytest.approx((np.cos(h) + 1) / 2, abs=1e-6)
    others = obs["uav_0"][names.index("others")]
    assert others.sum() == pytest.approx(
        sum(
            1.0
            for j in range(1, 4)
            if (0 <= sim.uav_xy[j, 0] < m.width_km and 0 <= sim.uav_xy[j, 1] < m.height_km)
        )
        / 3
    )
    state = env.state()
    assert state.shape == env.state_space.shape and state in env.state_space


def test_render_frames() -> None:
    env = E.parallel_env("paper-s2", max_steps=10, render_mode="rgb_array", render_scale=4)
    env.reset(seed=0)
    env.step({a: 1 for a in env.agents})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (160, 2 * 160 + 4, 3)
    assert E.parallel_env("paper-s2").render() is None
    genv = gymnasium.make(E.ENV_ID, scenario="paper-s1", render_mode="rgb_array")
    genv.reset(seed=0)
    assert genv.render().shape == (320, 644, 3)


def test_recorded_episode_feeds_viz() -> None:
    from swarmsearch.viz import render_frames

    env = E.parallel_env("paper-s2", max_steps=30, record=True)
    pol = E.PlannerPolicy("greedy", env)
    obs, _ = env.reset(seed=0)
    for _ in range(6):
        obs, *_ = env.step(pol(obs))
    trace = E.episode_trace(env.sim)
    assert trace["tpm"].shape[0] == 7 and trace["action"].shape[0] == 6
    frames = render_frames(trace, every=6)
    assert len(frames) == 2 and frames[0].dtype == np.uint8
    with pytest.raises(ValueError, match="record=True"):
        E.episode_trace(Simulator(load_scenario("paper-s2"), record=False))


def test_env_does_not_touch_global_numpy_random() -> None:
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    env = E.SearchEnv("paper-s2", max_steps=10)
    env.reset(seed=0)
    pol = E.RandomPolicy(env, seed=0)
    for _ in range(10):
        env.step(pol())
    assert np.array_equal(np.random.get_state()[1], before)
    assert swarmsearch.__version__


def test_compiled_agent_views_equal_the_numpy_reference() -> None:
    """fill_agents_nb writes exactly the reference's float32 planes; the static-plane cache
    follows contacts, rules and lost UAVs, and a reset forgets it."""
    sc = load_scenario("paper-s2").with_updates(
        **{"tpm.confirm_threshold": 0.3, "threats.loss_prob": 0.3, "threats.radius_km": 2.0}
    )
    env = E.parallel_env(sc)
    b = env.session.builder
    policy = E.PlannerPolicy("oracle", env)
    changes = lost = 0
    for seed in (0, 1):
        obs_d, _ = env.reset(seed=seed)
        n_contacts = 0
        while env.agents:
            obs = env.session.core_observation()
            ref = b.agents_numpy(obs)
            np.testing.assert_array_equal(b.agents(obs), ref)
            for a, o in obs_d.items():  # what the env handed out is the reference too
                np.testing.assert_array_equal(o, ref[env.possible_agents.index(a)])
            if len(obs.contacts) != n_contacts:
                changes += 1
                n_contacts = len(obs.contacts)
            obs_d, *_ = env.step(policy(obs_d))
        lost += env.sim.uavs_lost
    assert changes >= 2 and lost >= 1


# --------------------------------------------------------------------------- own beliefs
def _fixed_actions(env, t: int) -> dict[str, int]:
    k = env.session.model.n_actions
    return {a: (t + 2 * i) % k for i, a in enumerate(env.possible_agents) if a in env.agents}


def test_own_beliefs_in_full_contact_observe_and_reward_as_the_shared_env() -> None:
    """paper-s2-comms with links wider than the area and readings fusion is the shared belief
    bit for bit (docs/model.md): every agent's planes and every reward equal paper-s2's."""
    kw = {"tpm.confirm_threshold": 0.3}  # declarations early: the mask planes move too
    own_sc = load_scenario("paper-s2-comms").with_updates(
        **{**kw, "comms.range_km": 100.0, "comms.fusion": "readings"})
    assert own_sc.own_beliefs
    for opts in ({}, {"rule_weights": True, "false_penalty": 0.5}):
        own = E.parallel_env(own_sc, max_steps=12, **opts)
        shared = E.parallel_env(load_scenario("paper-s2").with_updates(**kw), max_steps=12,
                                **opts)
        o1, _ = own.reset(seed=4)
        o2, _ = shared.reset(seed=4)
        for t in range(12):
            assert o1.keys() == o2.keys()
            for a in o1:
                assert o1[a].dtype == o2[a].dtype
                np.testing.assert_array_equal(o1[a], o2[a], err_msg=f"{a} step {t}")
            acts = _fixed_actions(own, t)
            o1, r1, *_ = own.step(acts)
            o2, r2, *_ = shared.step(acts)
            assert r1 == r2, (t, r1, r2)
            if not own.agents:
                break
        assert own.sim.own is not None and own.sim.own.heard.min() == own.sim.t
        assert np.array_equal(own.sim.uav_xy, shared.sim.uav_xy)


def test_own_beliefs_agents_observe_their_own_maps() -> None:
    """Out of contact each agent's map planes are its own UAV's map (as the builder transforms
    the shared one: float32), they differ between agents, and the others are where last heard."""
    sc = load_scenario("paper-s2-comms").with_updates(**{"comms.range_km": 0.01})
    env = E.parallel_env(sc, max_steps=20)
    obs, _ = env.reset(seed=2)
    b = env.session.builder
    names = list(E.CHANNEL_NAMES)
    others = names.index("others")
    for t in range(20):
        obs, *_ = env.step(_fixed_actions(env, t))
    sim = env.sim
    own = sim.own
    assert own is not None and (own.heard[~np.eye(4, dtype=bool)] == 0).all()
    for i, a in enumerate(env.possible_agents):
        o = obs[a]
        np.testing.assert_array_equal(o[0:2], own.tpm[i].astype(np.float32))
        np.testing.assert_array_equal(o[2:4], own.search_mask[i].astype(np.float32))
        # the others as last heard (step 0), not where they are now
        seen = np.zeros((40, 40), dtype=np.float32)
        for v in range(4):
            if v != i:
                ij = np.floor(own.pose_log[0, v, :2] / sim.model.cell_km).astype(int)
                if (0 <= ij).all() and (ij < 40).all():
                    seen[ij[0], ij[1]] += np.float32(1 / 3)
        np.testing.assert_allclose(o[others], seen, atol=1e-6)
    assert not np.array_equal(obs["uav_0"][0:2], obs["uav_1"][0:2])
    np.testing.assert_array_equal(b.agents_own(sim), b.agents_own_numpy(sim))


def test_own_beliefs_compiled_views_equal_the_reference() -> None:
    """agents_own is row i of the builder on sim.observe(uav=i), over episodes whose UAVs link
    now and then, lose messages, declare, fire rules and move along the plans they sent (greedy
    under own beliefs: PlannerPolicy flies decide_own); the fleet's bonuses still sum to one
    per target."""
    sc = load_scenario("paper-s2-comms").with_updates(**{
        "comms.range_km": 3.0, "comms.loss": 0.3, "tpm.confirm_threshold": 0.3})
    env = E.parallel_env(sc, max_steps=80, reward="sparse", false_penalty=1.0)
    b = env.session.builder
    policy = E.PlannerPolicy("greedy", env)
    contacts = 0
    for seed in (0, 1):
        obs_d, _ = env.reset(seed=seed)
        ret = 0.0
        while env.agents:
            ref = b.agents_own_numpy(env.sim)
            for a, o in obs_d.items():
                np.testing.assert_array_equal(o, ref[env.possible_agents.index(a)])
            obs_d, rew, *_ = env.step(policy(obs_d))
            ret += sum(rew.values())
        own = env.sim.own
        assert own is not None and own.plans_noted
        assert ret == pytest.approx(env.sim.n_found - env.sim.false_contacts)
        contacts += sum(len(c) for c in own.contacts)
    assert contacts >= 2


def test_planner_policy_flies_the_run_episode_under_own_beliefs() -> None:
    sc = load_scenario("paper-s2-comms").with_updates(steps=30)
    ref = run_episode(sc, "greedy", seed=5, record=True).sim
    env = E.parallel_env(sc)
    policy = E.PlannerPolicy("greedy", env)
    obs, _ = env.reset(seed=5)
    for t in range(1, 31):
        obs, *_ = env.step(policy(obs))
        _assert_same_step(env.sim, ref, t)
        assert np.array_equal(env.sim.own.tpm, ref.rec["tpm_uav"][t])


def test_own_beliefs_refused_where_one_map_is_needed() -> None:
    with pytest.raises(ValueError, match="Gymnasium env"):
        E.SearchEnv("paper-s2-comms")
    env = E.parallel_env("paper-s2-comms", max_steps=5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="state"):
        env.state()
