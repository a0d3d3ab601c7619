"""The utility of Section 2.5 (eq 17-21) on hand-computed cases, and kernel == reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.api import build_model, build_observation
from swarmsearch.config import UtilitySpec
from swarmsearch.core.utility import (
    build_context,
    smooth_value,
    smooth_value_dense,
    utility_batch_nb,
    utility_batch_np,
    utility_floor,
)

PD, PF = 0.9, 0.1


def tiny(n_uavs=1, prob=None, regions=None, threats=None, mask=None, spec=None, horizon=3, **kw):
    """A 3 x 3 map of 1 km cells, one sensor class, and its utility context."""
    model = build_model(
        3, 3, n_uavs, cell_km=1.0, speed_kmh=100.0, pd=(PD,), pf=(PF,), min_separation_km=0.5, **kw
    )
    p = np.array([[[0.2, 0.1, 0.0], [0.4, 0.0, 0.0], [0.0, 0.0, 0.05]]]) if prob is None else prob
    obs = build_observation(
        model,
        p,
        np.full((n_uavs, 2), 1.5),
        np.zeros(n_uavs),
        regions=regions,
        threats=threats,
        search_mask=mask,
    )
    spec = spec or UtilitySpec(terminal_share=0.0, omega1=1.0, omega2=0.0, omega3=0.0, omega4=0.0)
    return model, obs, build_context(model, obs, spec, horizon, model.tau_hp, model.tau_lp)


# the plan: cells (0,0) -> (1,0) -> (0,0) again, flying straight, left 45 deg, right 45 deg
POS = np.array([[[0.5, 0.5], [1.5, 0.5], [0.5, 0.5]]])
ACTS = np.array([[1, 2, 0]])


def score(ctx, i=0, pos=POS, acts=ACTS, occ=None, opos=None, oon=None):
    n = ctx.n_uavs
    occ = np.zeros(ctx.nx * ctx.ny, dtype=np.int64) if occ is None else occ
    opos = np.zeros((n, pos.shape[1], 2)) if opos is None else opos
    oon = np.zeros(n, dtype=bool) if oon is None else oon
    hid = np.full(acts.shape, ctx.joff, dtype=np.int64)
    j_np, t_np = utility_batch_np(ctx, i, pos, hid, acts, occ, opos, oon)
    j_nb, t_nb = utility_batch_nb(ctx, i, pos, hid, acts, occ, opos, oon)
    np.testing.assert_array_equal(j_np, j_nb)
    np.testing.assert_array_equal(t_np, t_nb)
    return j_np[0], t_np[0]


def test_revenue_eq17_with_revisit_discount():
    _, _, ctx = tiny()
    _, t = score(ctx)
    d = PD - PF
    # first look at (0,0), first at (1,0), second look at (0,0) worth (1 - pd) of its value
    rev = d * 0.2 + d * 0.4 + d * 0.2 * (1 - PD)
    assert t[0] == pytest.approx(rev / (3 * d * 0.4))


def test_revenue_paper_reading_adds_pf_per_look():
    spec = UtilitySpec(terminal_share=0.0, revenue="paper")
    _, _, ctx = tiny(spec=spec)
    _, t = score(ctx)
    d = PD - PF
    v00, v10 = d * 0.2 + PF, d * 0.4 + PF
    assert t[0] == pytest.approx((v00 + v10 + v00 * (1 - PD)) / (3 * v10))


def test_rule_terms_hp_and_lp():
    regions = np.zeros((1, 3, 3), dtype=np.int8)
    regions[0, 1, 0] = 1  # hp
    regions[0, 0, 0] = 2  # lp
    _, _, ctx = tiny(regions=regions, tau_hp=1.0, tau_lp=0.5)
    _, t = score(ctx)
    d = PD - PF
    v00, v10 = 0.5 * d * 0.2, 2.0 * d * 0.4  # lp: tau_lp x; hp: (1 + tau_hp) x
    assert t[0] == pytest.approx((v00 + v10 + v00 * (1 - PD)) / (3 * v10))
    spec = UtilitySpec(terminal_share=0.0, rule_terms="paper")
    _, _, ctx = tiny(regions=regions, tau_hp=1.0, tau_lp=0.5, spec=spec)
    _, t = score(ctx)
    v00, v10 = 1.5 * d * 0.2, 2.0 * d * 0.4  # literal eq 17: both extra sums add
    assert t[0] == pytest.approx((v00 + v10 + v00 * (1 - PD)) / (3 * v10))


def test_explained_cells_and_uncarried_classes_count_zero():
    mask = np.ones((1, 3, 3), dtype=bool)
    mask[0, 0, 0] = False
    _, _, ctx = tiny(mask=mask)
    _, t = score(ctx)
    assert t[0] == pytest.approx(1 / 3)  # only the look at (1,0), the best cell
    _, _, ctx = tiny(carries=np.zeros((1, 1), dtype=bool))
    _, t = score(ctx)
    assert t[0] == 0.0


def test_terminal_share_reads_the_smoothed_map_at_the_end():
    spec = UtilitySpec(terminal_share=1.0, terminal_scale_km=2.0)
    _, _, ctx = tiny(spec=spec)
    _, t = score(ctx)
    v = (PD - PF) * np.array([[0.2, 0.1, 0.0], [0.4, 0.0, 0.0], [0.0, 0.0, 0.05]])
    sm = smooth_value(v, 1.0, 2.0)
    assert t[0] == pytest.approx(sm[0, 0] / sm.max())
    k = lambda a, b: math.exp(-(abs(a[0] - b[0]) + abs(a[1] - b[1])) / 2.0)  # noqa: E731
    by_hand = sum(v[m, n] * k((0, 0), (m, n)) for m in range(3) for n in range(3))
    assert sm[0, 0] == pytest.approx(by_hand)


def test_execution_cost_eq18():
    spec = UtilitySpec(turn_share=0.5)
    _, _, ctx = tiny(spec=spec)
    _, t = score(ctx)
    # flight time H·dt over H·dt = 1, plus turning: |0| + 45 + 45 deg over 3 x 45 deg
    assert t[1] == pytest.approx(0.5 * 1.0 + 0.5 * 2 / 3)


def test_collision_cost_eq19_overlap_and_separation():
    spec = UtilitySpec(collision_coef=1.0, separation_coef=1.0)
    _, _, ctx = tiny(n_uavs=2, spec=spec)
    occ = np.zeros(9, dtype=np.int64)
    occ[1 * 3 + 0] = 1  # the other UAV plans to visit cell (1,0)
    opos = np.zeros((2, 3, 2))
    opos[1] = [[0.5, 0.6], [2.5, 2.5], [0.5, 2.5]]  # 0.1 km from us at step 0 (< b = 0.5)
    oon = np.array([False, True])
    _, t = score(ctx, occ=occ, opos=opos, oon=oon)
    assert t[2] == pytest.approx(1 / 3 + 1 / 3)
    spec = UtilitySpec(overlap_cells="rules")  # eq 19 literally: only hp / lp cells count
    _, _, ctx = tiny(n_uavs=2, spec=spec)
    _, t = score(ctx, occ=occ, opos=opos, oon=oon)
    assert t[2] == pytest.approx(1 / 3)


def test_threat_cost_eq20_hinge_and_paper():
    threats = np.array([[0.5, 0.5, 1.0]])  # L_safe = kappa R_T = 1 km
    _, _, ctx = tiny(threats=threats)
    _, t = score(ctx)
    assert t[3] == pytest.approx((1.0 + 0.0 + 1.0) / 3)  # distances 0, 1, 0
    _, _, ctx = tiny(threats=threats, spec=UtilitySpec(threat_form="paper"))
    _, t = score(ctx)
    assert t[3] == pytest.approx((1.0 + 0.5 + 1.0) / 3)  # L_safe / (L + kappa R_T)


def test_weighted_sum_eq21_and_floor():
    spec = UtilitySpec(omega1=0.7, omega2=0.1, omega3=0.2, omega4=0.3, terminal_share=0.0)
    threats = np.array([[0.5, 0.5, 1.0]])
    _, _, ctx = tiny(threats=threats, spec=spec)
    j, t = score(ctx)
    assert j == pytest.approx(0.7 * t[0] - 0.1 * t[1] - 0.2 * t[2] - 0.3 * t[3])
    assert utility_floor(ctx) == pytest.approx(-(0.1 + 0.2 * 2 + 0.3))


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n_uavs=st.integers(1, 3),
    horizon=st.integers(1, 6),
    swath=st.booleans(),
    paper=st.booleans(),
)
def test_kernel_equals_reference_on_random_plans(seed, n_uavs, horizon, swath, paper):
    rng = np.random.default_rng(seed)
    nx = 6
    kw = {"footprint": "swath", "swath_km": 1.6} if swath else {}
    model = build_model(nx, nx, n_uavs, cell_km=0.5, pd=(0.89, 0.8), pf=(0.05, 0.1), **kw)
    p = rng.random((2, nx, nx)) * 0.5
    regions = rng.integers(0, 4, (2, nx, nx)).astype(np.int8)
    threats = np.array([[1.0, 1.5, 0.6], [2.0, 2.0, 0.8]])
    obs = build_observation(
        model,
        p,
        rng.random((n_uavs, 2)) * 3,
        rng.random(n_uavs) * 6,
        regions=regions,
        threats=threats,
    )
    spec = UtilitySpec(
        revenue="paper" if paper else "detection", threat_form="paper" if paper else "hinge"
    )
    ctx = build_context(model, obs, spec, horizon)
    pp = 7
    pos = rng.random((pp, horizon, 2)) * 4 - 0.5
    acts = rng.integers(0, model.n_actions, (pp, horizon))
    hid = rng.integers(0, 2 * ctx.joff + 1, (pp, horizon))
    occ = rng.integers(0, 2, nx * nx)
    opos = rng.random((n_uavs, horizon, 2)) * 3
    oon = rng.random(n_uavs) < 0.7
    j_np, t_np = utility_batch_np(ctx, 0, pos, hid, acts, occ, opos, oon)
    j_nb, t_nb = utility_batch_nb(ctx, 0, pos, hid, acts, occ, opos, oon)
    np.testing.assert_array_equal(j_np, j_nb)
    np.testing.assert_array_equal(t_np, t_nb)


@settings(max_examples=30, deadline=None)
@given(
    nx=st.integers(1, 30),
    ny=st.integers(1, 30),
    scale=st.floats(0.1, 50.0),
    kernel=st.sampled_from(["sum", "max"]),
    seed=st.integers(0, 1000),
)
def test_recursive_smoothing_equals_the_kernel_matrices(nx, ny, scale, kernel, seed):
    v = np.random.default_rng(seed).random((nx, ny)) ** 3
    np.testing.assert_allclose(
        smooth_value(v, 0.5, scale, kernel), smooth_value_dense(v, 0.5, scale, kernel),
        rtol=1e-10, atol=1e-13,
    )  # fmt: skip


def test_exact_inverse_only_for_powers_of_two():
    from swarmsearch.core.utility import exact_inverse

    assert exact_inverse(0.5) == 2.0 and exact_inverse(1.0) == 1.0 and exact_inverse(0.25) == 4.0
    for cell in (0.4, 0.3, 3.0, 0.7, 1.5):
        assert exact_inverse(cell) == 0.0


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-3.0, 30.0, allow_nan=False),
    y=st.floats(-3.0, 30.0, allow_nan=False),
    cell=st.sampled_from([0.5, 0.25, 1.0, 2.0, 0.4, 0.3, 0.7, 1.5]),
)
def test_cell_of_is_cell_at(x, y, cell):
    """The multiplying cell lookup gives the dividing one's cell for every position, grid
    steps that are powers of two (multiplied) and others (divided)."""
    from swarmsearch.core.utility import cell_at, cell_of, exact_inverse

    assert cell_of(x, y, cell, exact_inverse(cell), 40, 40) == cell_at(x, y, cell, 40, 40)
    # on the cell edges too, where a rounded reciprocal would flip the floor
    k = int(abs(x) / cell)
    xe = k * cell
    assert cell_of(xe, y, cell, exact_inverse(cell), 40, 40) == cell_at(xe, y, cell, 40, 40)
