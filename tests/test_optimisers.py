"""Issue 8's optimiser defects, pinned: PSO's motion decoding, the ant colonies' pheromone that
steers, populations that grow with the budget, and (slow) each optimiser near the beam optimum."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarmsearch
from swarmsearch.api import build_model, build_observation
from swarmsearch.config import UtilitySpec
from swarmsearch.core.utility import build_context
from swarmsearch.optimality import PURE_DETECTION, optimality_maps, plan_utility
from swarmsearch.planners.motion import (
    auto_size,
    motion_actions_nb,
    motion_actions_np,
    random_motion,
    random_motion_np,
    warm_motion,
)


def wide_context(horizon=3):
    model = build_model(10, 10, 1, cell_km=1.0, turn_choices=9, max_turn_deg=180.0, margin_km=3.0)
    obs = build_observation(model, np.zeros((1, 10, 10)), np.array([[5.0, 5.0]]), [math.pi / 2])
    return model, build_context(model, obs, UtilitySpec(), horizon)


def test_motion_vectors_ask_for_headings_in_the_map_frame():
    """Heading north with turns -180..180 in 45° steps (index 4 straight): east is a -90° turn
    (index 2); then, heading east, north-east is +45° (index 5); then (0, 0) keeps the heading."""
    model, ctx = wide_context()
    x = np.array([[1.0, 0.0, 0.7, 0.7, 0.0, 0.0]])
    out = np.empty((1, 3), dtype=np.int64)
    motion_actions_nb(ctx, 0, x, out)
    assert out.tolist() == [[2, 5, 4]]
    np.testing.assert_array_equal(motion_actions_np(ctx, 0, x), out)
    # a bound-clipped component asks for a diagonal, never for a U-turn by itself
    x = np.array([[1.0, 1.0, -1.0, 1.0, -1.0, -1.0]])
    motion_actions_nb(ctx, 0, x, out)
    assert out.tolist() == [[3, 6, 6]]  # NE (-45°), NW (+90°), SW (+90°)


def test_warm_motion_round_trips_a_plan():
    model, ctx = wide_context(5)
    acts = np.array([[4, 2, 6, 5, 3]])
    out = np.empty((1, 5), dtype=np.int64)
    motion_actions_nb(ctx, 0, warm_motion(ctx, acts), out)
    np.testing.assert_array_equal(out, acts)


def test_random_motion_walks_turn_gradually():
    rng = np.random.default_rng(0)
    m = random_motion(rng.random((200, 6)), rng.standard_normal((200, 6)), math.radians(10.0))
    ang = np.arctan2(m[:, 1::2], m[:, 0::2])
    turn = np.abs((np.diff(ang, axis=1) + np.pi) % (2 * np.pi) - np.pi)
    assert np.median(turn) < math.radians(15.0)  # N(0, 10°) per step, not uniform headings
    np.testing.assert_allclose(np.hypot(m[:, 0::2], m[:, 1::2]), 1.0)
    flat = random_motion(rng.random((200, 6)))
    turn_u = np.abs((np.diff(np.arctan2(flat[:, 1::2], flat[:, 0::2]), axis=1) + np.pi) % 6.2832)
    assert np.median(turn_u) > math.radians(45.0)


def test_random_motion_by_hand_and_as_its_numpy_reference():
    """Headings 2π·u, or a walk from the first by turn_sd·z (the first step's z unused):
    u = (1/4, 1/2), z = (9, 1), sd 0.1 gives north then north turned 0.1 rad left; uniform
    headings give north then west.  The compiled kernel and the NumPy reference agree bit for
    bit on random shapes."""
    u = np.array([[0.25, 0.5]])
    z = np.array([[9.0, 1.0]])
    walk = random_motion(u, z, 0.1)
    np.testing.assert_allclose(walk, [[0.0, 1.0, -math.sin(0.1), math.cos(0.1)]], atol=1e-15)
    np.testing.assert_allclose(random_motion(u, z, 0.0), [[0.0, 1.0, -1.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(random_motion(u), [[0.0, 1.0, -1.0, 0.0]], atol=1e-15)
    rng = np.random.default_rng(5)
    for shape in [(3, 4, 6), (2, 1), (7, 5), (1, 2, 3, 1)]:
        uu, zz = rng.random(shape), rng.standard_normal(shape)
        for args in ((uu, zz, 0.3), (uu, None, 0.3), (uu, zz, 0.0), (uu,)):
            got, want = random_motion(*args), random_motion_np(*args)
            assert got.shape == want.shape == shape[:-1] + (2 * shape[-1],)
            ang = np.arctan2(want[..., 1::2], want[..., 0::2]).ravel()
            libm = (np.array_equal(np.cos(ang), [math.cos(a) for a in ang])
                    and np.array_equal(np.sin(ang), [math.sin(a) for a in ang]))
            if libm:
                np.testing.assert_array_equal(got, want)
            else:
                np.testing.assert_array_max_ulp(got, want, maxulp=1)


def test_turn_thresholds_by_hand():
    """The heading changes where the nearest action changes: ±22.5° for 3 turns of ±45°,
    ±11.25° and ±33.75° for 5; none (decode by atan2) once one reaches 90°."""
    from swarmsearch.core.utility.context import turn_thresholds

    def deg(t):
        return np.degrees(np.arctan2(t[:, 1], t[:, 0]))

    np.testing.assert_allclose(deg(turn_thresholds(math.radians(45.0), 3)), [-22.5, 22.5])
    np.testing.assert_allclose(deg(turn_thresholds(math.radians(45.0), 5)),
                               [-33.75, -11.25, 11.25, 33.75])
    assert turn_thresholds(math.pi, 3).shape == (0, 2)  # ±90°: the sign test cannot order them
    assert turn_thresholds(0.0, 3).shape == (0, 2)
    assert turn_thresholds(math.radians(45.0), 1).shape == (0, 2)


def test_turn_action_by_hand():
    """Heading changes of 30° and 10° left, 100° right and 170° left with thresholds ±22.5°:
    actions 2, 1, 0 and 2; a vector on a threshold, at 90° or a zero vector: -1 (atan2
    decides)."""
    from swarmsearch.core.utility.context import turn_thresholds
    from swarmsearch.planners.motion import turn_action

    thr = turn_thresholds(math.radians(45.0), 3)

    def act(deg):
        a = math.radians(deg)
        return turn_action(math.sin(a), math.cos(a), thr, 3)  # cross, dot in the UAV's frame

    assert (act(30.0), act(10.0), act(-100.0), act(170.0), act(-170.0)) == (2, 1, 0, 2, 0)
    assert act(22.5) == -1 and act(-22.5) == -1 and act(90.0) == -1 and act(180.0) == -1
    assert turn_action(0.0, 0.0, thr, 3) == -1


@pytest.mark.parametrize("kind", ["turns", "wide", "grid8"])
def test_motion_actions_without_atan2_are_the_written_formula(kind):
    """motion_actions_nb decides by cross products where it can: the same actions as the arc
    tangent formula (the context without thresholds) on random vectors, rounded vectors and
    vectors a hair from each threshold, ±90° and ±180°; and as the NumPy reference."""
    if kind == "wide":
        model, ctx = wide_context(6)  # 9 turns of ±180° max: thresholds past 90°, none kept
        assert ctx.turn_thr.shape == (0, 2)
    else:
        model = build_model(10, 10, 2, cell_km=1.0, turn_choices=5 if kind == "turns" else 3,
                            margin_km=3.0, **({"motion": "grid8", "allow_stay": True}
                                              if kind == "grid8" else {}))
        obs = build_observation(model, np.zeros((1, 10, 10)), np.array([[5.0, 5.0], [4, 6.0]]),
                                [0.3, 2.0])
        ctx = build_context(model, obs, UtilitySpec(), 6)
    slow = ctx._replace(turn_thr=np.zeros((0, 2)))
    rng = np.random.default_rng(7)
    thr = np.arctan2(ctx.turn_thr[:, 1], ctx.turn_thr[:, 0]) if ctx.turn_thr.size else []
    edges = np.array([*thr, math.pi / 2, -math.pi / 2, math.pi, 0.0])
    for trial in range(60):
        x = rng.uniform(-1, 1, (16, 12))
        if trial % 3 == 1:  # a hair from an edge, in the frame of the first step's heading
            ang = rng.choice(edges, (16, 6)) + rng.choice([0.0, 1e-13, -1e-13, 1e-8, -1e-8],
                                                          (16, 6))
            ang = ang + np.arctan2(ctx.sin_t[0, ctx.joff], ctx.cos_t[0, ctx.joff])
            x[:, 0::2], x[:, 1::2] = np.cos(ang), np.sin(ang)
        elif trial % 3 == 2:
            x = np.round(x, 1)
        a = np.empty((16, 6), np.int64)
        b = np.empty((16, 6), np.int64)
        motion_actions_nb(ctx, 0, x, a)
        motion_actions_nb(slow, 0, x, b)
        np.testing.assert_array_equal(a, b)
        if trial % 3 != 1:  # off the edges, where an ulp of NumPy's own arctan2 cannot matter
            np.testing.assert_array_equal(a, motion_actions_np(ctx, 0, x))


def test_populations_grow_with_the_budget():
    assert auto_size(600, 4) == 12
    assert auto_size(10_000, 1) == 100
    assert auto_size(10, 4) == 10 and auto_size(10**7, 1) == 1000


def two_blobs():
    prob, start, hd = optimality_maps()["two-gaussian"]
    return prob, start, hd


@pytest.mark.parametrize("name", ["mac", "ri-mac"])
def test_the_pheromone_steers_the_ants(name):
    """alpha = 0 (pheromone ignored) and alpha = 1 give different plans, and after a decision
    the incumbent's cells hold far more pheromone than tau_min."""
    prob, start, hd = two_blobs()
    kw = dict(max_turn_deg=180.0, turn_choices=9, horizon=10, budget=3000, utility=PURE_DETECTION)
    a = swarmsearch.plan(prob, [start], [hd], planner=name, params={"alpha": 0.0}, **kw)
    b = swarmsearch.plan(prob, [start], [hd], planner=name, **kw)
    assert not np.array_equal(a.plan, b.plan)
    tau = b.planner._tau[0]
    assert tau.max() > 5 * b.planner.params.tau_min
    # more ants change the result too (each ant's path is not a function of its random numbers
    # alone)
    c = swarmsearch.plan(prob, [start], [hd], planner=name, params={"ants": 20}, **kw)
    assert not np.array_equal(c.plan, b.plan)


def test_pso_plans_are_not_u_turn_heavy_with_wide_turn_sets():
    prob, start, hd = two_blobs()
    res = swarmsearch.plan(
        prob,
        [start],
        [hd],
        planner="pso",
        max_turn_deg=180.0,
        turn_choices=9,
        horizon=19,
        budget=10_000,
        utility=PURE_DETECTION,
    )
    u_turns = np.isin(res.plan[0], [0, 8]).sum()
    assert u_turns <= 2, res.plan
    beam = swarmsearch.plan(
        prob,
        [start],
        [hd],
        planner="beam",
        max_turn_deg=180.0,
        turn_choices=9,
        horizon=19,
        budget=10_000,
        utility=PURE_DETECTION,
    )
    assert res.utility > 0.75 * beam.utility  # 0.36 before issue 8


@pytest.mark.slow
@pytest.mark.parametrize(
    "name,target", [("pso", 0.9), ("abc", 0.85), ("mac", 0.9), ("ri-mac", 0.8)]
)
def test_each_optimiser_near_the_beam_optimum_at_1e4_evaluations(name, target):
    """The optimality benchmark's hardest case (two blobs, all 8 headings), 3 seeds."""
    prob, start, hd = two_blobs()
    turn = (180.0, 9)
    ref = max(plan_utility("beam", prob, start, hd, turn, 19, b)[0] for b in (10_000, 200_000))
    got = [plan_utility(name, prob, start, hd, turn, 19, 10_000, seed=s)[0] for s in range(3)]
    assert np.mean(got) / ref >= target, (np.array(got) / ref).round(3)
