"""The two bounds, ``oracle`` (declared count) and ``oracle-detect`` (first-detected count), and
tests that pin how good they are (issue 20, items 1 and 5).

A bound that gets worse passes every contract test (feasible actions, determinism, the budget)
and silently lowers the line the report sets each planner against.  So the pins below fly each
bound over a fixed set of episodes (root seed 0, the first ``N_PIN`` episodes of paper-s2, and a
few of paper-s3) and require the curves measured when the pins were written, with a margin:

==========================  ========  ==========  ===================================
paper-s2, 8 episodes        measured  pinned at   planted bug -> value
==========================  ========  ==========  ===================================
oracle, time to all 4       62.25     <= 70       rollout off by one step -> 81.6
  declared (mean, 100 -> 101 if never)
oracle, declared by 60      3.00      >= 2.75     rollout off by one -> 2.25
oracle-detect, time to all  39.6      <= 41.5     rollout -> 49.25; moves on at
  4 detected (mean)                               declaration -> 42.25
oracle-detect, detected     3.75      >= 3.5      rollout -> 3.375; declaration -> 3.375
  by step 40
==========================  ========  ==========  ===================================

The planted bugs were run in a scratch copy of the package (see the report of issue 20).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import swarmsearch
from swarmsearch.config import load_scenario
from swarmsearch.core.sim import Simulator
from swarmsearch.planners import get_planner_class, make_planner
from swarmsearch.planners.classical import manoeuvre_to
from swarmsearch.runner import run_episode

N_PIN = 8
STEPS = 100


def curves(scenario: str, planner: str, n: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """[n, steps + 1] declared and detected counts of episodes 0..n-1 under root seed 0."""
    sc = load_scenario(scenario)
    dec, det = [], []
    for e in range(n):
        sim = run_episode(sc, planner, seed=0, episode=e, steps=steps, record=False).sim
        dec.append(sim.found_series.copy())
        det.append(sim.detected_series.copy())
    return np.array(dec), np.array(det)


def time_to_all(series: np.ndarray, k: int) -> np.ndarray:
    """First step at which all k targets are counted; steps + 1 when never (censored)."""
    done = series >= k
    return np.where(done.any(axis=1), done.argmax(axis=1), series.shape[1])


@pytest.fixture(scope="module")
def s2_pins() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {p: curves("paper-s2", p, N_PIN, STEPS) for p in ("oracle", "oracle-detect")}


# --------------------------------------------------------------------------- the pins
def test_time_to_all_helper_by_hand():
    s = np.array([[0, 1, 2, 4, 4], [0, 0, 1, 2, 3]])
    assert time_to_all(s, 4).tolist() == [3, 5]


def test_oracle_pins_the_declared_count(s2_pins):
    dec, _ = s2_pins["oracle"]
    tta = time_to_all(dec, 4)
    assert tta.mean() <= 70.0, tta.tolist()  # measured 62.25
    assert dec[:, 60].mean() >= 2.75, dec[:, 60].tolist()  # measured 3.0
    assert (tta <= STEPS).all(), tta.tolist()  # every episode: all 4 declared by step 100


def test_oracle_detect_pins_the_detected_count(s2_pins):
    _, det = s2_pins["oracle-detect"]
    tta = time_to_all(det, 4)
    assert tta.mean() <= 41.5, tta.tolist()  # measured 39.6
    assert det[:, 40].mean() >= 3.5, det[:, 40].tolist()  # measured 3.75
    assert (tta <= 60).all(), tta.tolist()  # every episode: all 4 detected by step 60


def test_each_bound_is_the_better_one_on_its_own_count(s2_pins):
    """On the same episodes, oracle-detect detects sooner than oracle, and oracle declares
    sooner than oracle-detect (which does not wait for the declarations)."""
    o_dec, o_det = s2_pins["oracle"]
    d_dec, d_det = s2_pins["oracle-detect"]
    assert time_to_all(d_det, 4).mean() < time_to_all(o_det, 4).mean()
    assert d_det[:, 40].mean() > o_det[:, 40].mean()
    assert time_to_all(o_dec, 4).mean() < time_to_all(d_dec, 4).mean()
    assert o_dec[:, 80].mean() > d_dec[:, 80].mean()


@pytest.mark.slow
def test_oracle_detect_finds_all_20_of_paper_s3_by_step_120():
    """The issue's done-when: >= 19.5 of 20 detected by step 120 (measured: 20.0 in each of
    the 3 episodes, all 20 by steps 76, 94 and 70; 13.7 by step 60)."""
    dec, det = curves("paper-s3", "oracle-detect", 3, 120)
    assert det[:, 120].mean() >= 19.5, det[:, 120].tolist()
    assert det[:, 60].mean() >= 12.0, det[:, 60].tolist()
    assert (det >= dec).all()


# --------------------------------------------------------------------------- behaviour
def with_truth(obs, *, found, detected):
    t = dataclasses.replace(obs.truth, found=np.asarray(found), detected=np.asarray(detected))
    return dataclasses.replace(obs, truth=t)


def assignment(sim, obs, planner) -> list[int]:
    pl = make_planner(planner, sim.scenario, sim.model, np.random.default_rng(0))
    pl.reset()
    return pl.assign(obs).tolist()


def test_oracle_detect_goes_for_the_undetected_target_oracle_for_the_undeclared():
    sc = load_scenario("paper-s2")
    sim = Simulator(sc, seed=0, episode=0, record=False)
    obs = sim.observe(with_truth=True)
    # target 0 not yet detected; 1-3 detected; only 3 declared... and so on
    o = with_truth(obs, found=[False, False, False, True], detected=[False, True, True, True])
    assert assignment(sim, o, "oracle-detect") == [0, 0, 0, 0]
    assert set(assignment(sim, o, "oracle")) == {0, 1, 2}
    o = with_truth(obs, found=[True, True, False, True], detected=[True] * 4)
    assert assignment(sim, o, "oracle") == [2, 2, 2, 2]
    assert assignment(sim, o, "oracle-detect") == [-1, -1, -1, -1]  # nothing left: myopic
    o = with_truth(obs, found=[False] * 4, detected=[False] * 4)
    for p in ("oracle", "oracle-detect"):  # four UAVs, four targets: one each
        assert sorted(assignment(sim, o, p)) == [0, 1, 2, 3]
    # and the flight follows the assignment: each UAV manoeuvres to its own target
    pl = make_planner("oracle-detect", sc, sim.model, np.random.default_rng(0))
    pl.reset()
    acts = pl.plan(o).actions
    goal = pl.assign(o)
    for i in range(sim.model.n_uavs):
        assert acts[i] == manoeuvre_to(sim.model, o, i, np.asarray(o.truth.target_xy[goal[i]]), 4)


def test_a_uav_goes_for_a_class_it_can_sense():
    sc = load_scenario("paper-s2")
    sim = Simulator(sc, seed=0, episode=0, record=False)
    obs = sim.observe(with_truth=True)
    cls = np.asarray(obs.truth.target_class)
    only = sim.model.carries.copy()
    only[:, 1:] = False  # every UAV: the camera only
    model = dataclasses.replace(sim.model, carries=only)
    pl = get_planner_class("oracle-detect")(model, None, sc.planning, np.random.default_rng(0))
    goal = pl.assign(obs)
    assert (cls[goal] == 0).all(), (goal, cls)


def test_truth_carries_both_counts_and_a_declared_target_is_detected():
    sc = load_scenario("paper-s2")
    sim = Simulator(sc, seed=0, episode=2, record=False, steps=90)
    pl = make_planner("oracle", sc, sim.model, np.random.default_rng(0))
    pl.reset()
    seen_gap = False
    while not sim.done:
        obs = sim.observe(with_truth=True)
        t = obs.truth
        np.testing.assert_array_equal(t.found, sim.first_found >= 0)
        np.testing.assert_array_equal(t.detected, sim.first_detected >= 0)
        assert not (t.found & ~t.detected).any()
        seen_gap |= bool((t.detected & ~t.found).any())
        assert not t.detected.flags.writeable
        sim.step(pl.plan(obs).actions)
    assert seen_gap  # detected before declared happens, so the two bounds differ
    assert sim.observe().truth is None  # no truth for a planner that does not ask


def test_both_bounds_are_registered_bounds_and_plan_on_a_users_map():
    for name in ("oracle", "oracle-detect"):
        assert get_planner_class(name).needs_truth
        p = np.full((12, 12), 0.01)
        res = swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner=name, truth=[[2.0, 5.0]])
        assert res.next_xy[0, 1] > 2.0  # heads north, to the target
        with pytest.raises(ValueError, match="needs ground truth"):
            swarmsearch.plan(p, [[2.0, 2.0]], [0.0], planner=name)


def test_the_compiled_manoeuvre_search_picks_the_numpy_reference_move():
    """manoeuvre_nb against the sequences flown out by NumPy (backend="numpy"): random poses
    near and far from the goal, random feasibility (none feasible included), depths 1-4."""
    sc = load_scenario("paper-s2")
    sim = Simulator(sc, seed=0, episode=0, record=False)
    m = sim.model
    obs = sim.observe()
    rng = np.random.default_rng(8)
    x0, x1, y0, y1 = m.airspace
    hits = 0
    for trial in range(300):
        xy = np.column_stack([rng.uniform(x0, x1, m.n_uavs), rng.uniform(y0, y1, m.n_uavs)])
        head = rng.uniform(-np.pi, np.pi, m.n_uavs)
        feas = rng.random((m.n_uavs, m.n_actions)) < (0.0 if trial % 25 == 0 else 0.7)
        o = dataclasses.replace(obs, uav_xy=xy, uav_heading=head, feasible=feas)
        i = int(rng.integers(m.n_uavs))
        goal = xy[i] + rng.normal(0, 2.0 if trial % 2 else 8.0, 2)
        depth = int(rng.integers(1, 5))
        a = manoeuvre_to(m, o, i, goal, depth)
        assert a == manoeuvre_to(m, o, i, goal, depth, backend="numpy"), trial
        hits += a != m.straight_action
    assert hits > 50  # the cases are not all "fly straight"


def test_the_manoeuvre_enters_the_goal_cell_first_then_ends_nearest():
    """By hand: a UAV heading east at the centre of a cell; the goal one step ahead is entered at
    the first step by flying straight; a goal behind it cannot be reached in one step, so the
    move whose end is nearest to it (the sharpest turn towards it) wins."""
    sc = load_scenario("paper-s2")
    sim = Simulator(sc, seed=0, episode=0, record=False)
    m = sim.model
    obs = sim.observe()
    c = m.cell_km
    xy = np.tile([10 * c + c / 2, 10 * c + c / 2], (m.n_uavs, 1))
    o = dataclasses.replace(obs, uav_xy=xy, uav_heading=np.zeros(m.n_uavs),
                            feasible=np.ones((m.n_uavs, m.n_actions), dtype=bool))
    ahead = xy[0] + [float(m.step_km[0]), 0.0]
    assert manoeuvre_to(m, o, 0, ahead, 1) == m.straight_action
    assert manoeuvre_to(m, o, 0, ahead, 3) == m.straight_action
    behind_left = xy[0] + [-3 * c, 0.5 * c]  # left of the track: the largest left turn
    assert m.turns[manoeuvre_to(m, o, 0, behind_left, 1)] == m.turns.max()
    behind_right = xy[0] + [-3 * c, -0.5 * c]
    assert m.turns[manoeuvre_to(m, o, 0, behind_right, 1)] == m.turns.min()
