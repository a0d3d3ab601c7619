"""The ``beam`` planner: exact at the exhaustive width (against brute force), its budget, and
its compiled kernel against the NumPy reference."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmsearch
from swarmsearch.api import build_model, build_observation
from swarmsearch.config import PlanningSpec, UtilitySpec
from swarmsearch.core.paths import decode_np
from swarmsearch.core.utility import build_context, utility_batch_np, utility_scratch
from swarmsearch.planners.beam import (
    BeamPlanner,
    beam_cost,
    beam_one_nb,
    beam_one_np,
    beam_search_nb,
    beam_search_np,
    exhaustive_width,
    greedy_tail_nb,
    greedy_tail_np,
    width_for_budget,
)
from swarmsearch.planners.fleet import init_incumbents_np, occ_update_np


def context(seed: int, n_uavs: int, horizon: int, k: int, max_turn: float = 45.0):
    rng = np.random.default_rng(seed)
    model = build_model(
        8, 8, n_uavs, cell_km=0.5, turn_choices=k, max_turn_deg=max_turn, pd=(0.89,), pf=(0.05,)
    )
    obs = build_observation(
        model,
        rng.random((1, 8, 8)) * 0.4,
        rng.random((n_uavs, 2)) * 4,
        rng.random(n_uavs) * 6,
        threats=np.array([[2.0, 2.0, 0.6]]),
    )
    return rng, model, obs, build_context(model, obs, UtilitySpec(), horizon)


def brute_force(ctx, i, warm):
    """The best utility of UAV i over every action sequence, against the others' warm plans."""
    acts, pos, hid, occ = init_incumbents_np(ctx, warm)
    occ_update_np(ctx, occ, pos, hid, i, -1)
    h = warm.shape[1]
    every = np.array(list(itertools.product(range(ctx.n_actions), repeat=h)), dtype=np.int64)
    ra, rp, rh = decode_np(ctx, i, every)
    oon = ctx.alive.copy()
    oon[i] = False
    j, _ = utility_batch_np(ctx, i, rp, rh, ra, occ, pos, oon)
    return float(j.max()), occ, pos


def test_beam_cost_and_width_by_hand():
    # K = 3, H = 3, W = 2: incumbent 1 + level 1: 3 + level 2: 2·3 + level 3: 2·3 = 16
    assert beam_cost(2, 3, 3) == 16
    assert beam_cost(1, 1, 5) == 6
    assert exhaustive_width(3, 3) == 9
    # 2 UAVs, budget 2 (final pass) + 2·16 = 34 pays W = 2, one less does not
    assert width_for_budget(34, 2, 3, 3, None) == 2
    assert width_for_budget(33, 2, 3, 3, None) == 1
    assert width_for_budget(10**6, 2, 3, 3, None) == 9  # never wider than exhaustive
    assert width_for_budget(10**6, 2, 3, 3, 4) == 4  # a given width is a cap
    assert width_for_budget(5, 2, 3, 3, None) == 0  # not even W = 1


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 3),
    h=st.integers(1, 4),
    k=st.integers(2, 4),
    wide=st.booleans(),
)
def test_exhaustive_width_is_the_brute_force_optimum(seed, n, h, k, wide):
    rng, model, obs, ctx = context(seed, n, h, k, 180.0 if wide else 45.0)
    warm = rng.integers(0, k, (n, h))
    best, occ, pos = brute_force(ctx, 0, warm)
    vis = utility_scratch(ctx)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    w = exhaustive_width(h, k)
    big = 10**9
    _, _, _, j_nb, ev = beam_one_nb(ctx, 0, w, big, h, occ, pos, vis, buf)
    _, _, _, j_np, ev_np = beam_one_np(ctx, 0, w, big, h, occ, pos)
    assert j_nb == pytest.approx(best, abs=1e-12)
    assert j_np == j_nb and ev_np == ev
    assert ev <= beam_cost(w, h, k) - 1  # duplicates from repairs are skipped, never extra


def test_planner_at_exhaustive_budget_finds_the_optimum_of_a_single_uav():
    rng, model, obs, ctx = context(3, 1, 4, 3)
    h = 4
    best, _, _ = brute_force(ctx, 0, np.full((1, h), model.straight_action))
    budget = 1 + beam_cost(exhaustive_width(h, 3), h, 3)
    pl = BeamPlanner(model, {}, PlanningSpec(horizon=h, budget=budget), np.random.default_rng(0))
    pl.reset()
    dec = pl.plan(obs)
    assert dec.evaluations <= budget
    assert dec.utility == pytest.approx(best, abs=1e-12)
    # a narrow beam can do no better than the optimum
    pl2 = BeamPlanner(model, {"width": 1}, PlanningSpec(horizon=h, budget=budget), None)
    pl2.reset()
    assert pl2.plan(obs).utility <= best + 1e-12


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 3),
    h=st.integers(1, 5),
    k=st.integers(2, 5),
    width=st.integers(1, 6),
    budget=st.integers(10, 400),
)
def test_beam_kernel_equals_reference(seed, n, h, k, width, budget):
    rng, model, obs, ctx = context(seed, n, h, k, 90.0)
    warm = rng.integers(0, k, (n, h))
    budget = max(budget, n * (1 + beam_cost(1, h, k)))  # what the planner checks first
    a = beam_search_np(ctx, width, budget, warm)
    b = beam_search_nb(ctx, width, budget, warm)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert a[-1] <= budget


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), h=st.integers(2, 6), k=st.integers(2, 5), ln=st.integers(1, 5))
def test_greedy_tail_kernel_equals_reference(seed, h, k, ln):
    ln = min(ln, h)
    rng, model, obs, ctx = context(seed, 1, h, k)
    acts, pos, hid = decode_np(ctx, 0, rng.integers(0, k, (7, ln)))
    out = np.empty((7, h), dtype=np.int64)
    seen = np.zeros(ctx.nx * ctx.ny, dtype=np.int64)
    greedy_tail_nb(ctx, 0, acts, pos, hid, ln, seen, out)
    assert not seen.any()  # the scratch is left clean
    np.testing.assert_array_equal(out, greedy_tail_np(ctx, 0, acts, pos, hid, h))
    np.testing.assert_array_equal(out[:, :ln], acts)


def test_greedy_tail_takes_the_best_next_cell():
    """1 km cells; a UAV at the centre of cell (4, 5) heading north flies straight to (4.5, 6.5);
    its next moves reach cells (5, 7) (the -45° turn, index 0), (4, 7) and (3, 7): only (5, 7)
    holds value, so the tail turns right."""
    model = build_model(10, 10, 1, cell_km=1.0, turn_choices=3, max_turn_deg=45.0, margin_km=3.0)
    p = np.zeros((1, 10, 10))
    p[0, 5, 7] = 0.5
    obs = build_observation(model, p, np.array([[4.5, 5.5]]), np.array([np.pi / 2]))
    ctx = build_context(model, obs, UtilitySpec(), 2)
    acts, pos, hid = decode_np(ctx, 0, np.array([[1]]))
    np.testing.assert_allclose(pos[0, 0], [4.5, 6.5])
    out = greedy_tail_np(ctx, 0, acts, pos, hid, 2)
    assert out.tolist() == [[1, 0]]
    seen = np.zeros(100, dtype=np.int64)
    out_nb = np.empty((1, 2), dtype=np.int64)
    greedy_tail_nb(ctx, 0, acts, pos, hid, 1, seen, out_nb)
    assert out_nb.tolist() == [[1, 0]]


def test_beam_is_deterministic_and_never_over_budget_standalone():
    p = np.full((20, 20), 0.01)
    p[14:17, 4:7] = 0.4
    kw = dict(planner="beam", max_turn_deg=180.0, turn_choices=9, horizon=8, budget=3000)
    a = swarmsearch.plan(p, [[5.0, 5.0], [6.0, 5.0]], [90.0, 0.0], **kw)
    b = swarmsearch.plan(p, [[5.0, 5.0], [6.0, 5.0]], [90.0, 0.0], **kw)
    np.testing.assert_array_equal(a.plan, b.plan)  # no randomness: the seed does not matter
    with pytest.raises(ValueError, match="seed does not apply to planner 'beam'"):
        swarmsearch.plan(p, [[5.0, 5.0], [6.0, 5.0]], [90.0, 0.0], seed=2, **kw)
    assert a.evaluations <= 3000
    assert a.planner.width() == width_for_budget(3000, 2, 8, 9, None)
