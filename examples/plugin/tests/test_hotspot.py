"""The template's own tests: the planner keeps the contract on every built-in scenario, is found
through its entry point, is deterministic, and beats a random walk on paired episodes."""

from __future__ import annotations

from importlib import metadata

import numpy as np
import pytest
from swarmsearch_hotspot import HotspotPlanner

from swarmsearch import load_scenario, run_episode
from swarmsearch.config import builtin_names
from swarmsearch.planners import get_planner_class, origin


def test_the_entry_point_finds_the_class():
    eps = [ep for ep in metadata.entry_points(group="swarmsearch.planners") if ep.name == "hotspot"]
    assert eps, "install the package first: pip install -e examples/plugin"
    assert get_planner_class("hotspot") is HotspotPlanner
    assert origin("hotspot").distribution == "swarmsearch-hotspot"


@pytest.mark.parametrize("scenario", builtin_names())
def test_keeps_the_contract_on_every_builtin_scenario(scenario):
    # Planner.plan raises PlanningError on an infeasible action or over budget
    sc = load_scenario(scenario).with_updates(steps=25)
    res = run_episode(sc, "hotspot", seed=1, record=False)
    assert res.planner == "hotspot" and len(res.plan_ms) == 25
    assert res.evaluations.max() <= sc.planning.budget


def test_same_seed_same_episode_also_when_exploring():
    sc = load_scenario("paper-s2").with_updates(steps=40)
    over = {"explore": 0.3}
    a = run_episode(sc, "hotspot", seed=3, overrides=over)
    b = run_episode(sc, "hotspot", seed=3, overrides=over)
    c = run_episode(sc, "hotspot", seed=4, overrides=over)
    assert np.array_equal(a.sim.uav_xy, b.sim.uav_xy)
    assert not np.array_equal(a.sim.uav_xy, c.sim.uav_xy)


def test_bad_parameters_are_refused_by_name():
    from swarmsearch.config import ScenarioError

    with pytest.raises(ScenarioError, match="planners.hotspot.distance_km"):
        HotspotPlanner.parse_params({"distance_km": 0})
    with pytest.raises(ScenarioError, match="planners.hotspot.speed"):
        HotspotPlanner.parse_params({"speed": 1})


def test_finds_more_than_a_random_walk_on_paired_episodes():
    sc = load_scenario("paper-s2").with_updates(steps=120)
    diff = []
    for e in range(6):
        ours = run_episode(sc, "hotspot", seed=11, episode=e, record=False)
        rand = run_episode(sc, "random", seed=11, episode=e, record=False)
        diff.append(ours.sim.detected_series[-1] - rand.sim.detected_series[-1])
    assert np.mean(diff) > 0, diff
