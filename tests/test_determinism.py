"""Same seed, same trace; streams are owned and keyed by the episode, not by the planner."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsearch import rng
from swarmsearch.config import load_scenario
from swarmsearch.io import trace_arrays
from swarmsearch.runner import run_episode


@pytest.mark.parametrize("planner", ["lawnmower", "greedy", "random", "oracle"])
def test_same_seed_same_trace(planner):
    sc = load_scenario("paper-s2")
    a = trace_arrays(run_episode(sc, planner, seed=11, steps=40))
    b = trace_arrays(run_episode(sc, planner, seed=11, steps=40))
    for key in a:
        if key in ("plan_ms", "compile_ms"):  # wall-clock timings
            continue
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_different_seeds_differ():
    sc = load_scenario("paper-s2")
    a = run_episode(sc, "random", seed=1, steps=20).sim
    b = run_episode(sc, "random", seed=2, steps=20).sim
    assert not np.allclose(a.targets.xy, b.targets.xy)
    assert not np.allclose(a.uav_xy, b.uav_xy)


def test_common_random_numbers_across_planners_and_rule_settings():
    s1, s2 = load_scenario("paper-s1"), load_scenario("paper-s2")
    runs = [
        run_episode(s, p, seed=5, episode=3, steps=30)
        for s in (s1, s2)
        for p in ("greedy", "random")
    ]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.sim.rec["target_xy"], runs[0].sim.rec["target_xy"])
        np.testing.assert_array_equal(r.sim.reports, runs[0].sim.reports)
        # the intelligence is the same; the submarine layer is what the rules make of it (eq 4)
        np.testing.assert_array_equal(r.sim.prior[0], runs[0].sim.prior[0])
    np.testing.assert_array_equal(runs[1].sim.prior, runs[0].sim.prior)
    np.testing.assert_array_equal(runs[3].sim.prior, runs[2].sim.prior)
    assert not np.array_equal(runs[2].sim.prior[1], runs[0].sim.prior[1])


def test_episode_index_is_a_separate_stream():
    sc = load_scenario("paper-s1")
    a = run_episode(sc, "random", seed=0, episode=0, steps=5).sim
    b = run_episode(sc, "random", seed=0, episode=1, steps=5).sim
    assert not np.allclose(a.targets.xy, b.targets.xy)


def test_streams_independent_of_global_state():
    np.random.seed(123)
    g1 = rng.stream(1, 2, 3, "sensor").random(4)
    np.random.seed(999)
    g2 = rng.stream(1, 2, 3, "sensor").random(4)
    assert np.array_equal(g1, g2)
    assert not np.array_equal(g1, rng.stream(1, 2, 3, "targets").random(4))
    with pytest.raises(ValueError):
        rng.stream(-1, 0, 0, "sensor")


def test_run_does_not_touch_global_numpy_state():
    np.random.seed(42)
    before = np.random.get_state()[1].copy()
    run_episode(load_scenario("paper-s2"), "greedy", seed=0, steps=10)
    assert np.array_equal(np.random.get_state()[1], before)


def test_compile_time_is_charged_to_the_decision_that_compiled():
    """run_episode's compile_ms: a planner whose third decision compiles a fresh kernel (never
    cached: defined here) has compile time at that decision only, none elsewhere, and never
    more than the decision took."""
    from numba import njit

    from swarmsearch.planners import Decision
    from swarmsearch.planners.classical import RandomPlanner

    class CompilesOnce(RandomPlanner):
        name = "compiles-once"

        def _plan(self, obs):
            if obs.step == 2:
                f = njit(lambda x: x * 2 + 1)  # a new function: numba compiles it now
                assert f(3) == 7
            return Decision(super()._plan(obs).actions)

    sc = load_scenario("paper-s2")
    from swarmsearch.core.model import SearchModel

    pl = CompilesOnce(SearchModel.from_scenario(sc), {}, sc.planning, np.random.default_rng(0))
    run_episode(sc, pl, seed=11, steps=2)  # the simulator's and the planner's kernels loaded
    res = run_episode(sc, pl, seed=11, steps=6)
    c = res.compile_ms
    assert c[2] > 1.0  # a compile takes milliseconds
    assert (np.delete(c, 2) == 0.0).all()
    assert (c <= res.plan_ms).all()
