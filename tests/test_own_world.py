"""Planning in a user's own world: grid motions, perfect sensors, BeliefMap, the oracle on a map,
safe defaults of plan(), and the grid-world example (issue 12)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmsearch
from swarmsearch.config import ScenarioError, load_scenario
from swarmsearch.core import kinematics as kin
from swarmsearch.core import sensing
from swarmsearch.core.tpm import predict_diffusion, predict_paper
from swarmsearch.core.utility import declare_table_nb, declare_table_np
from swarmsearch.runner import run_episode

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- grid motion
def test_grid8_offsets_and_a_diagonal_is_sqrt2_cells():
    off = kin.grid_offsets("grid8")
    assert off.tolist() == [[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]]
    assert kin.grid_offsets("grid4").tolist() == [[1, 0], [0, 1], [-1, 0], [0, -1]]
    # from heading east (direction 0), turn action a reaches direction a - 4 (mod 8)
    xy, h = kin.grid_step(np.array([[1.25, 1.25]] * 9), np.zeros(9), np.arange(9),
                          np.full(9, 0.5), "grid8")
    d = xy - 1.25
    assert d[5].tolist() == [0.5, 0.5]  # north-east
    assert math.isclose(float(np.hypot(*d[5])), 0.5 * math.sqrt(2.0))
    assert d[4].tolist() == [0.5, 0.0] and d[6].tolist() == [0.0, 0.5]
    assert d[0].tolist() == d[8].tolist() == [-0.5, 0.0]  # ±180°: the same move
    assert kin.grid_absolute(np.arange(9), np.zeros(9), "grid8").tolist() == [
        4, 5, 6, 7, 0, 1, 2, 3, 4]


def test_grid_feasible_keeps_the_map_and_one_action_per_move():
    ok = kin.grid_feasible(np.array([[0.25, 0.25]]), np.zeros(1), np.full(1, 0.5), 9, "grid8",
                           (0.0, 5.0, 0.0, 5.0))
    # from the corner cell only east, north-east and north stay on the map
    moves = sorted(int(kin.grid_absolute(a, 0.0, "grid8")) for a in np.flatnonzero(ok[0]))
    assert moves == [0, 1, 2]
    assert not ok[0, 0]


@pytest.mark.parametrize("planner", ["greedy", "ri-mac", "beam", "pso"])
def test_plan_grid8_takes_the_diagonal_to_the_mass(planner):
    p = np.full((10, 10), 0.001)
    p[3:6, 3:6] = 0.5  # north-east of the UAV
    seed = {"seed": 1} if "seed" in swarmsearch.api.plan_arguments(planner) else {}
    res = swarmsearch.plan(p, [[1.25, 1.25]], None, planner=planner, motion="grid8",
                           horizon=4, budget=400, **seed)
    assert int(res.actions[0]) == 1  # north-east
    np.testing.assert_allclose(res.next_xy, [[1.75, 1.75]])
    assert res.moves.tolist() == kin.grid_offsets("grid8").tolist()
    step = np.diff(res.paths[0], axis=0)
    np.testing.assert_allclose(step, 0.5 * res.moves[res.plan[0]])  # plan = absolute moves
    centres = (res.paths[0] / 0.5) - 0.5
    np.testing.assert_allclose(centres, np.round(centres), atol=1e-12)  # on cell centres


@given(st.integers(0, 9), st.integers(0, 9), st.sampled_from(["grid4", "grid8"]),
       st.integers(0, 3))
@settings(max_examples=15, deadline=None)
def test_grid_plans_stay_on_the_map_and_on_cell_centres(m, n, motion, seed):
    p = np.random.default_rng(seed).random((10, 10)) * 0.3
    res = swarmsearch.plan(p, [[m * 0.5 + 0.25, n * 0.5 + 0.25]], None, planner="ri-mac",
                           motion=motion, horizon=5, budget=200, seed=seed)
    pts = res.paths.reshape(-1, 2)
    assert (pts >= 0).all() and (pts <= 5.0).all()
    steps = np.hypot(*np.diff(res.paths[0], axis=0).T)
    allowed = [0.5] if motion == "grid4" else [0.5, 0.5 * math.sqrt(2.0)]
    assert all(min(abs(s - a) for a in allowed) < 1e-12 for s in steps)


def test_turn_plans_stay_on_the_map_by_default():
    p = np.zeros((20, 20))
    p[0:3, 0:3] = 0.6  # mass in the corner, where a turning UAV is tempted to overshoot
    res = swarmsearch.plan(p, [[0.75, 0.75]], [200.0], planner="pso", seed=0)
    assert (res.paths >= 0).all() and (res.paths <= 10.0).all()


def test_grid_motion_refuses_turn_arguments():
    p = np.full((8, 8), 0.1)
    with pytest.raises(ValueError, match="max_turn_deg applies to motion='turns' only"):
        swarmsearch.plan(p, [[1.25, 1.25]], None, motion="grid8", max_turn_deg=90)
    with pytest.raises(ValueError, match="motion must be one of"):
        swarmsearch.plan(p, [[1.25, 1.25]], None, motion="king")
    with pytest.raises(ValueError, match="uav_heading_deg is needed"):
        swarmsearch.plan(p, [[1.25, 1.25]], None)


def test_scenario_grid_motion_compiled_step_equals_reference():
    from tests.test_step_kernel import assert_same_episode

    sc = load_scenario("paper-s2").with_updates(**{"fleet.motion": "grid8"})
    a = run_episode(sc, "greedy", seed=3, steps=40, backend="numba").sim
    b = run_episode(sc, "greedy", seed=3, steps=40, backend="numpy").sim
    assert_same_episode(a, b)
    d = np.hypot(*np.diff(a.rec["uav_xy"], axis=0).reshape(-1, 2).T)
    assert set(np.round(d, 9)) <= {0.5, round(0.5 * math.sqrt(2.0), 9)}
    assert a.airspace_violations == 0


def test_scenario_grid_motion_refuses_turn_limits():
    with pytest.raises(ScenarioError, match="max_turn_deg applies to motion = 'turns' only"):
        load_scenario("paper-s2").with_updates(
            **{"fleet.motion": "grid4", "fleet.max_turn_deg": 90.0})


def test_turns_scenario_unchanged_by_the_motion_field():
    sc = load_scenario("paper-s2")
    assert "motion" not in sc.to_dict()["fleet"]  # the digest of every scenario is unchanged


# --------------------------------------------------------------------------- perfect sensors
def test_perfect_sensor_bayes_is_exact():
    p = np.full((1, 3, 3), 0.3)
    cells = np.array([[[0, 0], [1, 1], [2, 2], [2, 2]]])
    reads = np.array([[[0], [1], [1], [0]]], dtype=np.int8)
    out = sensing.bayes_update_sparse(p, cells, reads, np.array([1.0]), np.array([0.0]))
    assert out[0, 0, 0] == 0.0  # a miss with pd = 1 empties the cell
    assert out[0, 1, 1] == 1.0  # a detection with pf = 0 confirms it
    assert out[0, 2, 2] == 0.3  # both at once is impossible: left as it was
    pd1 = sensing.bayes_update_sparse(p, cells[:, :2], reads[:, :2], np.array([1.0]),
                                      np.array([0.2]))
    assert pd1[0, 0, 0] == 0.0 and math.isclose(pd1[0, 1, 1], 0.3 / (0.3 + 0.7 * 0.2))


def test_declare_table_at_the_limits_is_finite_and_exact():
    p = np.array([[0.3, 0.0, 1e-3]])
    mask = np.ones_like(p, dtype=bool)
    for pd, pf in ((1.0, 0.0), (0.8, 0.0), (1.0, 0.1)):
        a = declare_table_nb(p, mask, np.array([pd]), np.array([pf]), 0.9, 3, 1.0, 0.5, 1.0)
        b = declare_table_np(p, mask, np.array([pd]), np.array([pf]), 0.9, 3, 1.0, 0.5, 1.0)
        assert np.isfinite(a).all()
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    # pf = 0: the first detection declares a true target; P(declared within n looks) = 1-(1-pd)^n
    a = declare_table_nb(p, mask, np.array([0.8]), np.array([0.0]), 0.9, 3, 1.0, 0.0, 1.0)
    np.testing.assert_allclose(a[0, 0], 0.3 * (1 - 0.2 ** np.arange(4)), rtol=1e-12)


def test_plan_accepts_a_perfect_sensor_and_says_bad_ones_in_user_terms():
    p = np.full((8, 8), 0.1)
    res = swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner="ri-mac", pd=1.0, pf=0.0,
                           utility={"objective": "declare"}, budget=200)
    assert res.actions.shape == (1,)
    with pytest.raises(ValueError) as e:
        swarmsearch.plan(p, [[2.0, 2.0]], [0.0], pd=0.5, pf=0.6)
    assert "pd=0.5 pf=0.6" in str(e.value) and "[" not in str(e.value)
    with pytest.raises(ValueError, match="pd must be a probability in"):
        swarmsearch.plan(p, [[2.0, 2.0]], [0.0], pd=1.5)


def test_scenario_accepts_a_perfect_sensor():
    sc = load_scenario("paper-s1").with_updates(
        **{"sensors.camera.pd": 1.0, "sensors.camera.pf": 0.0})
    res = run_episode(sc, "greedy", seed=1, steps=30)
    tpm = res.sim.tpm
    assert np.isfinite(tpm).all() and tpm.min() >= 0 and tpm.max() <= 1


# --------------------------------------------------------------------------- BeliefMap
def test_belief_map_update_is_the_simulators_bayes():
    rng = np.random.default_rng(0)
    prior = rng.random((2, 6, 5)) * 0.5
    bm = swarmsearch.BeliefMap(prior, pd=[0.9, 0.8], pf=[0.05, 0.1])
    cells = np.array([[1, 2], [1, 2], [4, 0], [0, 4]])
    reads = np.array([[1, 0], [1, -1], [0, 1], [-1, 0]])
    bm.update(cells, reads)
    want = sensing.bayes_update_sparse(prior, cells[None], reads[None].astype(np.int8),
                                       np.array([0.9, 0.8]), np.array([0.05, 0.1]))
    np.testing.assert_array_equal(bm.layers, want)
    # hand check of eq 7 twice on layer 0: p·pd² / (p·pd² + (1-p)·pf²)
    p0 = prior[0, 1, 2]
    assert math.isclose(bm.layers[0, 1, 2], p0 * 0.81 / (p0 * 0.81 + (1 - p0) * 0.0025))


def test_belief_map_predict_is_the_simulators_prediction():
    prior = np.random.default_rng(1).random((7, 7)) * 0.4
    bm = swarmsearch.BeliefMap(prior, diffusion=0.3).predict()
    np.testing.assert_array_equal(bm.map, predict_diffusion(prior[None], 0.3)[0])
    assert math.isclose(bm.map.sum(), prior.sum())  # mass conserved
    bp = swarmsearch.BeliefMap(prior, prediction="paper", tau1=0.9).predict(sensed=[[2, 3]])
    mask = np.zeros((1, 7, 7), bool)
    mask[0, 2, 3] = True
    np.testing.assert_array_equal(bp.map, predict_paper(prior[None], mask, 0.9)[0])
    speed = swarmsearch.BeliefMap(prior, target_speed_kmh=3.0, dt_s=18.0, cell_km=0.5)
    assert math.isclose(speed.diffusion, 4 / math.pi * 3.0 * 18 / 3600 / 0.5)


def test_belief_map_refuses_bad_input():
    with pytest.raises(ValueError, match="cells\\[0\\] = \\[9, 0\\] is off the 5 x 5 map"):
        swarmsearch.BeliefMap(np.zeros((5, 5))).update([[9, 0]], [1])
    with pytest.raises(ValueError, match="readings must be 1"):
        swarmsearch.BeliefMap(np.zeros((5, 5))).update([[1, 1]], [2])
    with pytest.raises(ValueError, match=r"prior\[0, 0\] = 2 is above 1.*above_one='spread'"):
        swarmsearch.BeliefMap(np.full((5, 5), 2.0))
    with pytest.raises(ValueError, match="prior values must be finite and >= 0"):
        swarmsearch.BeliefMap(np.full((5, 5), -0.1))
    with pytest.raises(ValueError, match="pd must exceed pf"):
        swarmsearch.BeliefMap(np.zeros((5, 5)), pd=0.1, pf=0.2)


# --------------------------------------------------------------------------- oracle, previous=
def test_oracle_plans_on_a_map_with_truth():
    p = np.full((20, 20), 0.01)
    res = swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner="oracle", truth=[[2.0, 8.0]])
    assert res.next_xy[0, 1] > 2.0  # it turned north, towards the target
    with pytest.raises(ValueError, match="pass truth="):
        swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner="oracle")
    with pytest.raises(ValueError, match="truth must be"):
        swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner="oracle", truth=[[1, 2, 3, 4]])


def test_previous_refuses_changed_motion_and_continues_defaults():
    p = np.full((12, 12), 0.05)
    first = swarmsearch.plan(p, [[1.25, 1.25]], None, planner="beam", motion="grid8",
                             cell_km=0.5, horizon=3, budget=100)
    nxt = swarmsearch.plan(p, first.next_xy, None, previous=first)  # grid8, beam, h 3 continue
    assert nxt.planner is first.planner and nxt.moves.shape == (8, 2)
    for kw in ({"motion": "grid4"}, {"horizon": 5}, {"pd": 0.7}, {"cell_km": 0.25}):
        with pytest.raises(ValueError, match="previous was planned with"):
            swarmsearch.plan(p, first.next_xy, None, previous=first, **kw)
    turns = swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner="greedy", max_turn_deg=30)
    with pytest.raises(ValueError, match="max_turn_deg=30"):
        swarmsearch.plan(p, turns.next_xy, [0.0], previous=turns, max_turn_deg=60)


def test_transposed_map_is_named():
    with pytest.raises(ValueError, match="prob_map.T"):
        swarmsearch.plan(np.zeros((10, 30)), [[12.0, 2.0]], [0.0])


# --------------------------------------------------------------------------- the example
def _example():
    spec = importlib.util.spec_from_file_location("gridworld", ROOT / "examples" / "gridworld.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gridworld"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_gridworld_example_runs_and_is_deterministic():
    g = _example()
    a = [g.run(pol, seed=0, steps=25) for pol in ("world-greedy", "greedy")]
    b = [g.run(pol, seed=0, steps=25) for pol in ("world-greedy", "greedy")]
    assert a == b and all(0 <= x <= 4 for x in a)
    w = g.GridSearchWorld()
    obs = w.reset(0)
    assert set(obs) == set(w.agents) and set(obs["uav_0"]) == {"pos", "reading"}
    # the world's action ids are swarmsearch's grid8 directions
    assert g.MOVES.tolist() == kin.grid_offsets("grid8").tolist()


def test_cold_start_warns_once_when_the_kernels_are_not_cached(tmp_path, monkeypatch):
    import numba.core.config

    from swarmsearch import api

    monkeypatch.setattr(numba.core.config, "CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(api, "_WARNED", set())
    cls = swarmsearch.planners.get_planner_class("beam")
    with pytest.warns(api.CompileWarning, match="compiles its kernels"):
        api._warn_cold_start(cls)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        api._warn_cold_start(cls)  # once per planner and process


def test_cli_runs_a_grid8_scenario_and_refuses_bad_motion(tmp_path):
    from click.testing import CliRunner

    from swarmsearch.cli import main

    r = CliRunner().invoke(main, ["run", "paper-s1", "--planner", "ri-mac", "--set",
                                  "fleet.motion=grid8", "--set", "steps=20", "--out",
                                  str(tmp_path / "g8")])
    assert r.exit_code == 0, r.output
    assert "targets found" in r.output
    r = CliRunner().invoke(main, ["run", "paper-s1", "--set", "fleet.motion=hex",
                                  "--out", str(tmp_path / "bad")])
    assert r.exit_code == 2 and "fleet.motion" in r.output and "Traceback" not in r.output


def test_grid8_refuses_a_swath_footprint():
    with pytest.raises(ScenarioError, match="not supported with motion = 'grid8'"):
        load_scenario("paper-s2").with_updates(
            **{"fleet.motion": "grid8", "fleet.footprint.kind": "swath"})
