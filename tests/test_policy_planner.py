"""Policies as contestants: a PolicyPlanner sees exactly the PettingZoo env's per-agent
observation, flies the env's episode (infeasible actions repaired as the simulator repairs
them), and enters a sweep on any number of workers like every planner."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

pytest.importorskip("pettingzoo")

import swarmsearch.env as se  # noqa: E402
from swarmsearch import load_scenario, run_episode  # noqa: E402
from swarmsearch.cli import main  # noqa: E402
from swarmsearch.core.sim import Simulator  # noqa: E402
from swarmsearch.experiments import open_store  # noqa: E402
from swarmsearch.planners import PlanningError, registry  # noqa: E402
from swarmsearch.runner import build_planner  # noqa: E402

SEEN: list[np.ndarray] = []


def looking(obs: np.ndarray) -> int:
    """A deterministic function of the whole observation (map, own position, time)."""
    SEEN.append(obs.copy())
    return int(round(float(obs[0].sum() * 997 + obs[9].mean() * 13 + obs[14].mean() * 7))) % 3


Looking = se.PolicyPlanner.wrap(looking, name="looking-test")
Straight = se.PolicyPlanner.wrap(lambda obs: 1, name="straight-test")


@pytest.fixture(autouse=True)
def forget():
    registry.load_builtins()
    before = dict(registry.REGISTRY), dict(registry.ORIGINS)
    yield
    for d, old in zip((registry.REGISTRY, registry.ORIGINS), before, strict=True):
        d.clear()
        d.update(old)


def fly_env(scenario, seed: int, episode: int, policy) -> se.SwarmSearchParallelEnv:
    env = se.parallel_env(scenario)
    obs, _ = env.reset(seed=seed, options={"episode": episode})
    while env.agents:
        obs, *_ = env.step({a: policy(obs[a]) for a in env.agents})
    return env


def test_it_sees_the_env_observation_and_flies_the_env_episode():
    sc = load_scenario("paper-s2").with_updates(steps=40)
    SEEN.clear()
    res = run_episode(sc, f"{__name__}:Looking", seed=5, episode=2)
    in_sweep = list(SEEN)
    SEEN.clear()
    env = fly_env(sc, 5, 2, looking)
    in_env = list(SEEN)
    assert len(in_sweep) == len(in_env) == 40 * 4
    assert all(np.array_equal(a, b) for a, b in zip(in_sweep, in_env, strict=True))
    assert np.array_equal(env.sim.found_series, res.sim.found_series)
    assert np.array_equal(env.sim.uav_xy, res.sim.uav_xy)
    assert res.planner == "looking-test"


def test_known_actions_are_repaired_as_the_simulator_repairs_them():
    sc = load_scenario("paper-s2").with_updates(steps=80)
    SEEN.clear()
    sim = Simulator(sc, 1, 0, record=False)
    pl = build_planner(sc, f"{__name__}:Looking", 1, 0, sim=sim)
    repaired = expected = nearest_not_first = 0
    for _ in range(sim.steps):
        obs = sim.observe()
        n_seen = len(SEEN)
        dec = pl.plan(obs)  # the base class checks feasibility: a repair it missed would raise
        asked = [looking(o) for o in SEEN[n_seen:]]  # what the policy said, UAV by UAV
        del SEEN[n_seen:]
        for k, i in enumerate(np.flatnonzero(obs.uav_alive)):
            ok = np.flatnonzero(obs.feasible[i])
            if ok.size and asked[k] not in ok:
                expected += 1
                want = ok[np.argmin(np.abs(ok - asked[k]))]  # the nearest feasible index
                assert dec.actions[i] == want
                nearest_not_first += int(want != ok[0])
            else:
                assert dec.actions[i] == asked[k]
        repaired += dec.extras["repaired"]
        sim.step(dec.actions)
    assert repaired == expected > 0
    assert nearest_not_first > 0  # the case where "nearest" is not just "first feasible"
    env = fly_env(sc, 1, 0, looking)  # the env hands the raw actions to the simulator
    assert np.array_equal(env.sim.uav_xy, sim.uav_xy)


def test_bad_policies_are_refused_clearly():
    with pytest.raises(TypeError, match="must be callable"):
        se.PolicyPlanner.wrap(3, name="x")  # type: ignore[arg-type]
    sc = load_scenario("paper-s2").with_updates(steps=2)
    Words = se.PolicyPlanner.wrap(lambda obs: "left", name="words-test")  # noqa: N806
    registry.register(Words)
    with pytest.raises(PlanningError, match="planner 'words-test': the policy returned 'left'"):
        run_episode(sc, "words-test", seed=0)
    Far = se.PolicyPlanner.wrap(lambda obs: 7, name="far-test")  # noqa: N806
    registry.register(Far)
    with pytest.raises(PlanningError, match="action 7 of UAV 0 out of range"):
        run_episode(sc, "far-test", seed=0)


@pytest.mark.slow
def test_a_policy_in_a_sweep_on_two_workers_like_one(tmp_path):
    # spawned workers import this test module by its spec, as they would a user's module
    spec = f"{__file__}:Straight"
    stores = []
    for w in ("1", "2"):
        store = tmp_path / f"w{w}"
        r = CliRunner().invoke(main, ["sweep", "paper-s2", "--planners", f"{spec},greedy",
                                      "--runs", "3", "--steps", "20", "-w", w, "-q",
                                      "--store", str(store)])
        assert r.exit_code == 0, r.output
        stores.append(store)
    a, b = (open_store(s).read_episodes(timing=False) for s in stores)
    for df in (a, b):
        df["first_found_step"] = df["first_found_step"].map(tuple)
    pd.testing.assert_frame_equal(a, b)
    assert sorted(a["planner"].unique()) == ["greedy", "straight-test"]
    r = CliRunner().invoke(main, ["report", str(stores[1]), "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    assert "`straight-test` (sha256 " in (tmp_path / "rep" / "report.md").read_text()
