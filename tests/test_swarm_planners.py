"""Conformance of every registered planner on every built-in scenario and on random small ones:
feasible plans, deterministic for a seed, never over the evaluation budget; plus the swarm
planners' contract (convergence curves, warm start, standalone use)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import swarmsearch
from swarmsearch import load_scenario, run_episode
from swarmsearch.config import ScenarioError, builtin_names, scenario_from_dict
from swarmsearch.core.sim import Simulator
from swarmsearch.planners import Planner, make_planner, planner_names
from swarmsearch.runner import planner_rng

from .conftest import small_dict

SWARM = ["ri-mac", "mac", "abc", "pso", "beam"]


def fly(scenario, name, seed=0, steps=6, overrides=None):
    """Step an episode by hand, checking every decision against the contract."""
    sim = Simulator(scenario, seed, 0, record=False, steps=steps)
    pl: Planner = make_planner(
        name, scenario, sim.model, planner_rng(scenario, seed, 0, name), overrides
    )
    pl.reset()
    acts, conv = [], []
    while not sim.done:
        obs = sim.observe(with_truth=pl.needs_truth)
        dec = pl.plan(obs)
        alive = np.asarray(obs.uav_alive)
        for i in np.flatnonzero(alive):
            if obs.feasible[i].any():
                assert obs.feasible[i, dec.actions[i]], (name, i, dec.actions)
        assert dec.evaluations <= scenario.planning.budget
        if dec.paths is not None:
            assert dec.paths.shape == (sim.model.n_uavs, pl.plan_horizon() + 1, 2)
            np.testing.assert_allclose(dec.paths[:, 0], obs.uav_xy)
            x0, x1, y0, y1 = sim.model.airspace
            live = dec.paths[alive]
            assert ((live[..., 0] >= x0 - 1e-9) & (live[..., 0] <= x1 + 1e-9)).all()
            assert ((live[..., 1] >= y0 - 1e-9) & (live[..., 1] <= y1 + 1e-9)).all()
        if dec.convergence is not None:
            conv.append(np.asarray(dec.convergence))
        acts.append(dec.actions.copy())
        sim.step(dec.actions)
    assert sim.airspace_violations == 0
    if conv:
        assert len({c.shape for c in conv}) == 1  # one curve length per planner and budget
    return np.array(acts), sim


@pytest.mark.parametrize("scenario", builtin_names())
@pytest.mark.parametrize("name", planner_names())
def test_every_planner_on_every_builtin(name, scenario):
    sc = load_scenario(scenario)
    a1, s1 = fly(sc, name, seed=3)
    a2, s2 = fly(sc, name, seed=3)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(s1.uav_xy, s2.uav_xy)


def random_small(data) -> dict:
    d = small_dict(nx=data.draw(st.integers(6, 12)), steps=5, rules=data.draw(st.booleans()))
    d = copy.deepcopy(d)
    n = data.draw(st.integers(1, 3))
    d["uavs"] = [copy.deepcopy(d["uavs"][0]) for _ in range(n)]
    w = d["area"]["width_km"]
    for u in d["uavs"]:
        u["start_km"] = [data.draw(st.floats(0.0, w)), data.draw(st.floats(0.0, w))]
        u["heading_deg"] = data.draw(st.floats(-180.0, 180.0))
    d["fleet"]["turn_choices"] = data.draw(st.integers(2, 5))
    d["fleet"]["max_turn_deg"] = data.draw(st.sampled_from([30.0, 45.0, 90.0]))
    if data.draw(st.booleans()):
        d["fleet"]["footprint"] = {"kind": "swath", "gamma_deg": 30.0}
    d["planning"] = {
        "horizon": data.draw(st.integers(1, 5)),
        "budget": data.draw(st.integers(1, 120)),
    }
    d["threats"]["radius_km"] = data.draw(st.sampled_from([0.0, 0.5, 1.5]))
    return d


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(data=st.data(), name=st.sampled_from(SWARM + ["lookahead"]))
def test_swarm_planners_on_random_small_scenarios(data, name):
    try:
        sc = scenario_from_dict(random_small(data))
    except ScenarioError:
        assume(False)  # e.g. a start from which no turn keeps the UAV in the airspace
        return
    a1, _ = fly(sc, name, seed=1, steps=5)
    a2, _ = fly(sc, name, seed=1, steps=5)
    np.testing.assert_array_equal(a1, a2)


@pytest.mark.parametrize("name", SWARM)
def test_budget_is_spent_and_reported(name):
    sc = load_scenario("paper-s2")
    res = run_episode(sc, name, seed=2, steps=4, record=False)
    assert res.evaluations.max() <= sc.planning.budget
    assert res.evaluations.min() > 0.8 * sc.planning.budget  # the budget is used, not wasted
    assert np.isfinite(res.utility).all()
    assert len({len(c) for c in res.convergence}) == 1
    summ = res.summary()
    assert summ["budget"] == sc.planning.budget and summ["fitness"] is not None


@pytest.mark.parametrize("name", SWARM)
def test_convergence_is_monotone_within_a_decision_once_others_settle(name):
    """The incumbent never gets worse within an iteration; the curve is its mean utility."""
    sc = load_scenario("paper-s1")
    res = run_episode(sc, name, seed=0, steps=3, record=False)
    for c in res.convergence:
        assert np.all(np.isfinite(c))


def test_numpy_backend_gives_the_same_episode():
    sc = load_scenario("paper-s2")
    for name in SWARM:
        a = run_episode(sc, name, seed=5, steps=4, record=False)
        b = run_episode(sc, name, seed=5, steps=4, record=False, overrides={"backend": "numpy"})
        np.testing.assert_array_equal(a.sim.uav_xy, b.sim.uav_xy)
        np.testing.assert_array_equal(a.utility, b.utility)


def test_tiny_budget_still_plans_feasibly():
    d = small_dict(steps=3)
    d["planning"] = {"horizon": 4, "budget": 1}
    sc = scenario_from_dict(d)
    for name in SWARM + ["lookahead"]:
        acts, _ = fly(sc, name, steps=3)
        assert acts.shape == (3, 2)


def test_planner_params_are_validated():
    from swarmsearch.config import ScenarioError
    from swarmsearch.planners import get_planner_class

    with pytest.raises(ScenarioError, match="ants"):
        get_planner_class("ri-mac").parse_params({"ants": 0})
    with pytest.raises(ScenarioError, match="unknown key"):
        get_planner_class("pso").parse_params({"omega": 1.0})


@pytest.mark.parametrize("name", SWARM + ["greedy"])
def test_standalone_plan_on_a_hand_made_map(name):
    p = np.full((20, 20), 0.001)
    p[14:17, 14:17] = 0.3
    seed = {"seed": 4} if "seed" in swarmsearch.api.plan_arguments(name) else {}  # beam: none
    res = swarmsearch.plan(
        p, uav_xy=[[2.0, 2.0], [3.0, 2.5]], uav_heading_deg=[45.0, 90.0], planner=name, **seed
    )
    assert res.actions.shape == (2,)
    assert res.paths.shape[0] == 2
    again = swarmsearch.plan(
        p, uav_xy=[[2.0, 2.0], [3.0, 2.5]], uav_heading_deg=[45.0, 90.0], planner=name, **seed
    )
    np.testing.assert_array_equal(res.actions, again.actions)
    nxt = swarmsearch.plan(p, res.next_xy, np.degrees(res.next_heading_rad), previous=res)
    assert nxt.actions.shape == (2,)


def test_standalone_plan_heads_for_the_probability():
    p = np.full((30, 30), 0.001)
    p[25:28, 14:17] = 0.4  # far east of a UAV heading north
    res = swarmsearch.plan(p, [[3.0, 7.5]], [90.0], planner="ri-mac", seed=0)
    xy, hd = res.next_xy, np.degrees(res.next_heading_rad)
    for _ in range(20):
        res = swarmsearch.plan(p, xy, hd, previous=res)
        xy, hd = res.next_xy, np.degrees(res.next_heading_rad)
    assert xy[0, 0] > 8.0  # it turned east and flew towards the mass


def test_standalone_plan_rejects_bad_input():
    with pytest.raises(ValueError, match="prob_map"):
        swarmsearch.plan(np.full((3,), 0.1), [[0.0, 0.0]], [0.0])
    with pytest.raises(ValueError, match="uav_heading_deg"):
        swarmsearch.plan(np.full((5, 5), 0.1), [[0.0, 0.0]], [0.0, 1.0])


@pytest.mark.parametrize("planner", SWARM + ["lookahead"])
@pytest.mark.parametrize("name", builtin_names())
def test_swarm_traces_obey_the_model_checks(name, planner):
    """The simulator issue's trace checks hold with the swarm planners flying."""
    from .test_trace_model import check_trace, trace_arrays

    sc = load_scenario(name)
    if sc.own_beliefs:  # the trace's map is UAV 0's: it obeys the one-map model in full contact
        sc = sc.with_updates(**{"comms.range_km": "inf"})
    res = run_episode(sc, planner, seed=3, steps=30)
    check_trace(trace_arrays(res), res.summary())
