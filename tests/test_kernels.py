"""Eq 22-30 pinned on hand-computed cases; compiled kernels == NumPy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.api import build_model, build_observation
from swarmsearch.config import PlanningSpec, UtilitySpec
from swarmsearch.core.paths import decode_batch_nb, decode_np
from swarmsearch.core.utility import build_context, utility_floor
from swarmsearch.planners.aco import RIMACPlanner, threatened_cells
from swarmsearch.planners.aco_search import (
    AcoConfig,
    AcoMaps,
    aco_search_nb,
    aco_search_np,
    construct_ants_nb,
    construct_ants_np,
    next_rho,
    next_rho_nb,
    prefix_scratch,
    update_pheromone_nb,
    update_pheromone_np,
)
from swarmsearch.planners.bee_colony import AbcConfig, abc_search_nb, abc_search_np
from swarmsearch.planners.motion import (
    random_motion,
    warm_motion,
)
from swarmsearch.planners.pso import (
    PsoConfig,
    pso_search_nb,
    pso_search_np,
)


def ctx_3x3(n_uavs=1, threats=None, regions=None, xy=(1.5, 0.5), heading=math.pi / 2):
    """3 x 3 map of 1 km cells; UAV at the centre of cell (1, 0) heading north; 3 turns."""
    model = build_model(3, 3, n_uavs, cell_km=1.0, pd=(0.9,), pf=(0.1,), margin_km=3.0)
    p = np.array([[[0.1, 0.2, 0.3], [0.1, 0.4, 0.5], [0.1, 0.6, 0.7]]])
    obs = build_observation(
        model,
        p,
        np.tile(xy, (n_uavs, 1)),
        np.full(n_uavs, heading),
        threats=threats,
        regions=regions,
    )
    return model, obs, build_context(model, obs, UtilitySpec(), 2, model.tau_hp, model.tau_lp)


def cfg(**kw):
    base = dict(
        ants=4,
        iters=2,
        alpha=1.0,
        beta=2.0,
        gamma=1.0,
        inhibit=False,
        use_lambda=False,
        rho0=0.5,
        rho_adaptive=False,
        rho_min=0.1,
        rho_max=0.9,
        q=1.0,
        r=1.0,
        delta0=1.0,
        delta1=1.0,
        all_ants=True,
        rule_deposit=False,
        tau_min=0.01,
        tau_max=10.0,
        phi_min=0.1,
        phi_max=10.0,
        j_floor=-1.0,
        rel_deposit=False,
        scale_deposit=False,
        elite=0.0,
    )
    base.update(kw)
    return AcoConfig(**base)


def maps(ctx, eta, lam=None, thr=None):
    ncell = ctx.nx * ctx.ny
    cells, fac, mask = (
        thr if thr is not None else (np.zeros(0, np.int64), np.zeros(0), np.zeros(ncell, bool))
    )
    return AcoMaps(
        eta_b=eta,
        eta_margin_b=0.01,
        disc_eta=np.ones(8),
        lam_s=np.ones((ctx.n_uavs, ncell)) if lam is None else lam,
        thr_cells=cells,
        thr_fac=fac,
        thr_mask=mask,
    )


def test_eq22_pheromone_initialised_from_the_prior():
    model, obs, ctx = ctx_3x3()
    pl = RIMACPlanner(model, {"tau0": 2.0, "tau_floor": 0.1}, PlanningSpec(horizon=2))
    tau = pl._init_tau(ctx)
    v = (0.9 - 0.1) * np.array([0.1, 0.2, 0.3, 0.1, 0.4, 0.5, 0.1, 0.6, 0.7])
    np.testing.assert_allclose(tau[0], 2.0 * (0.1 + 0.9 * v / v.max()))


def test_eq23_transition_one_ant_one_step():
    """From cell (1,0) heading north the moves reach (2,1) right, (1,1) ahead, (0,1) left."""
    _, _, ctx = ctx_3x3(n_uavs=2)
    ncell = 9
    tau = np.ones((2, ncell))
    tau[0, 2 * 3 + 1], tau[0, 1 * 3 + 1], tau[0, 0 * 3 + 1] = 1.0, 2.0, 4.0
    tau[1, 1 * 3 + 1] = 4.0  # the other colony likes the cell ahead: inhibition
    eta = np.ones((2, ncell))
    eta[0, 2 * 3 + 1] = 3.0
    lam = np.ones((2, ncell))
    lam[0, 0 * 3 + 1] = 0.5
    c = cfg(ants=1, inhibit=True, use_lambda=True, alpha=1.0, gamma=1.0)
    m = maps(ctx, eta, lam)
    # weights tau^a eta^b (phi)^-g lambda^s; phi = tau_other / tau_own (clipped)
    w_right = 1.0 * 3.0 * (1.0 / 1.0) ** -1
    w_ahead = 2.0 * 1.0 * (4.0 / 2.0) ** -1
    w_left = 4.0 * 1.0 * (1.0 / 4.0) ** -1 * 0.5
    tot = w_right + w_ahead + w_left
    assert ctx.n_actions == 3
    # action 0 turns right (-45 deg): the cumulative thresholds of the roulette
    edges = [w_right / tot, (w_right + w_ahead) / tot]
    for u, expect in [
        (edges[0] - 1e-9, 0),
        (edges[0] + 1e-9, 1),
        (edges[1] - 1e-9, 1),
        (edges[1] + 1e-9, 2),
    ]:
        uu = np.array([[u, 0.5]])
        a_np, _, _ = construct_ants_np(ctx, c, m, tau, 0, uu)
        a_nb = np.empty((1, 2), np.int64)
        construct_ants_nb(
            ctx,
            c,
            m,
            tau,
            0,
            uu,
            a_nb,
            np.empty((1, 2, 2)),
            np.empty((1, 2), np.int64),
            np.empty((1, 2), np.int64),
            np.zeros(ncell, np.int64),
            np.empty((3, 3)),
            np.empty(3, np.int64),
            prefix_scratch(3, 2),
            np.empty((3, ncell)),
            np.zeros(ncell, np.int64),
            1,
            False,
            np.zeros(ncell, np.int64),
            np.zeros((1, 2, 2)),
            np.zeros(1, np.bool_),
            np.empty(1),
            np.empty((1, 4)),
        )
        assert a_np[0, 0] == expect == a_nb[0, 0]


def test_eq26_adaptive_evaporation():
    # (T / (T + s)) ** exp(1 - rho)
    assert next_rho(0.5, 10, 10, 0.0, 1.0) == pytest.approx(0.5 ** math.exp(0.5))
    assert next_rho_nb(0.5, 10, 10, 0.0, 1.0) == next_rho(0.5, 10, 10, 0.0, 1.0)
    assert next_rho(0.3, 0, 10, 0.1, 0.9) == 0.9  # no rule cells: 1, clipped to rho_max


def test_eq25_27_28_deposit_and_evaporation():
    regions = np.zeros((1, 3, 3), np.int8)
    regions[0, 1, 1] = 1
    _, _, ctx = ctx_3x3(regions=regions)
    tau = np.ones((1, 9))
    ant_cells = np.array([[4, 5], [4, -1]])  # ant 0: (1,1) hp then (1,2); ant 1: (1,1) then margin
    ant_j = np.array([0.5, 0.2])
    no_inc = np.array([-1, -1])  # no elitist deposit (elite = 0 in cfg)
    c = cfg(rule_deposit=True, r=2.0, q=1.5, delta0=1.0, delta1=0.5, j_floor=-0.5)
    for fn in (update_pheromone_np, update_pheromone_nb):
        t = tau.copy()
        fn(ctx, c, maps(ctx, np.ones((1, 9))), t, 0, ant_cells, ant_j, 0.25, 0.5, no_inc)
        f0, f1 = 0.5 + 0.5, 0.2 + 0.5
        base0, base1 = 2 * 1.5 * 1.0 * f0 / 2, 2 * 1.5 * 1.0 * f1 / 2
        rule0, rule1 = 2 * 1.5 * 0.5 * f0 / 1, 2 * 1.5 * 0.5 * f1 / 1
        assert t[0, 4] == pytest.approx(0.75 + base0 + base1 + rule0 + rule1)
        assert t[0, 5] == pytest.approx(0.75 + base0)
        assert t[0, 0] == pytest.approx(0.75)
    # relative deposit: f = J - the worst ant's J, so the worst ant deposits nothing
    c = cfg(rel_deposit=True, delta0=1.0)
    for fn in (update_pheromone_np, update_pheromone_nb):
        t = tau.copy()
        fn(ctx, c, maps(ctx, np.ones((1, 9))), t, 0, ant_cells, ant_j, 0.25, 0.5, no_inc)
        assert t[0, 4] == pytest.approx(0.75 + (0.5 - 0.2) / 2)
        assert t[0, 5] == pytest.approx(0.75 + (0.5 - 0.2) / 2)
    # MAC: the best ant only, no rule share
    c = cfg(all_ants=False, rule_deposit=False, j_floor=-0.5)
    t = tau.copy()
    m1 = maps(ctx, np.ones((1, 9)))
    update_pheromone_nb(ctx, c, m1, t, 0, ant_cells, ant_j, 0.25, 0.5, no_inc)
    assert t[0, 4] == pytest.approx(0.75 + 1.0 / 2) and t[0, 5] == pytest.approx(0.75 + 1.0 / 2)


def test_eq29_30_threat_decrement():
    threats = np.array([[1.5, 1.5, 1.0]])  # centre of cell (1,1), L_safe = 1 km
    _, _, ctx = ctx_3x3(threats=threats)
    cells, fac, mask = threatened_cells(ctx, 0.4, "linear")
    assert cells.tolist() == [4]  # only the centre cell's centre is strictly inside
    assert fac[0] == pytest.approx(0.4)  # dtau0 (1 - L / L_safe) at L = 0
    cells_p, fac_p, _ = threatened_cells(ctx, 0.4, "paper")
    assert fac_p[0] == pytest.approx(0.4 * 1.0)  # dtau0 L_safe
    tau = np.full((1, 9), 2.0)
    t = tau.copy()
    update_pheromone_nb(
        ctx,
        cfg(),
        maps(ctx, np.ones((1, 9)), thr=(cells, fac, mask)),
        t,
        0,
        np.array([[4, 4]]),
        np.array([0.0]),
        0.5,
        0.0,
        np.array([-1, -1]),
    )
    # evaporated to 1.0, no deposit on the threatened cell, then decreased by 40 %
    assert t[0, 4] == pytest.approx(1.0 * (1 - 0.4))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(2, 5), h=st.integers(1, 6))
def test_decode_kernel_equals_reference(seed, k, h):
    rng = np.random.default_rng(seed)
    model = build_model(6, 6, 2, cell_km=0.5, turn_choices=k, margin_km=0.5)
    obs = build_observation(
        model, rng.random((1, 6, 6)), rng.random((2, 2)) * 4 - 0.5, rng.random(2) * 7
    )
    ctx = build_context(model, obs, UtilitySpec(), h)
    acts = rng.integers(0, k, (9, h))
    for i in range(2):
        out_np = decode_np(ctx, i, acts)
        out_nb = decode_batch_nb(ctx, i, acts)
        for a, b in zip(out_np, out_nb, strict=True):
            np.testing.assert_array_equal(a, b)
        if obs.feasible[i].any():
            assert obs.feasible[i][out_np[0][:, 0]].all()


def random_context(seed, n_uavs, horizon, k):
    rng = np.random.default_rng(seed)
    model = build_model(8, 8, n_uavs, cell_km=0.5, turn_choices=k, pd=(0.89, 0.85), pf=(0.05, 0.08))
    regions = rng.integers(0, 3, (2, 8, 8)).astype(np.int8)
    obs = build_observation(
        model,
        rng.random((2, 8, 8)) * 0.3,
        rng.random((n_uavs, 2)) * 4,
        rng.random(n_uavs) * 6,
        regions=regions,
        threats=np.array([[2.0, 2.0, 0.6]]),
        alive=np.array([True] + [bool(b) for b in rng.random(n_uavs - 1) < 0.8]),
    )
    return rng, model, obs, build_context(model, obs, UtilitySpec(), horizon)


def assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 3),
    h=st.integers(1, 5),
    k=st.integers(2, 4),
    rimac=st.booleans(),
)
def test_aco_kernel_equals_reference(seed, n, h, k, rimac):
    rng, model, obs, ctx = random_context(seed, n, h, k)
    c = cfg(
        ants=3,
        iters=3,
        inhibit=rimac,
        use_lambda=rimac,
        rho_adaptive=rimac,
        all_ants=rimac,
        rule_deposit=rimac,
        j_floor=utility_floor(ctx),
    )
    ncell = 64
    thr = threatened_cells(ctx, 0.5, "linear") if rimac else None
    m = maps(ctx, rng.random((n, ncell)) + 0.05, rng.random((n, ncell)) + 0.5, thr)
    warm = rng.integers(0, k, (n, h))
    unif = rng.random((3, n, 3, h))
    tau0 = rng.random((n, ncell)) + 0.1
    t_np, t_nb = tau0.copy(), tau0.copy()
    assert_same(
        aco_search_np(ctx, c, m, t_np, warm, unif), aco_search_nb(ctx, c, m, t_nb, warm, unif)
    )
    np.testing.assert_array_equal(t_np, t_nb)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), h=st.integers(1, 5), k=st.integers(2, 4))
def test_pso_kernel_equals_reference(seed, n, h, k):
    rng, model, obs, ctx = random_context(seed, n, h, k)
    c = PsoConfig(4, 3, 1.0, 0.98, 2.5, 2.5, 4.0)
    warm = rng.integers(0, k, (n, h))
    args = (
        warm_motion(ctx, warm),
        random_motion(rng.random((n, 4, h))),
        rng.random((3, n, 4, 2 * h)),
        rng.random((3, n, 4, 2 * h)),
        warm,
    )
    assert_same(pso_search_np(ctx, c, *args), pso_search_nb(ctx, c, *args))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), h=st.integers(1, 5), k=st.integers(2, 4))
def test_abc_kernel_equals_reference(seed, n, h, k):
    rng, model, obs, ctx = random_context(seed, n, h, k)
    c = AbcConfig(4, 3, 1, 0.1, utility_floor(ctx))
    warm = rng.integers(0, k, (n, h))
    args = (
        warm_motion(ctx, warm),
        random_motion(rng.random((n, 4, h))),
        rng.random((3, n, 4, 2)),
        rng.standard_normal((3, n, 4, 2)),
        rng.random((3, n, 4, 2)),
        rng.standard_normal((3, n, 4, 2)),
        random_motion(rng.random((3, n, h))),
        warm,
    )
    assert_same(abc_search_np(ctx, c, *args), abc_search_nb(ctx, c, *args))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 5), f=st.integers(1, 9))
def test_sparse_bayes_equals_the_dense_update(seed, n, f):
    from swarmsearch.core.sensing import bayes_update, bayes_update_sparse, reading_counts

    rng = np.random.default_rng(seed)
    p = rng.random((2, 5, 4))
    cells = np.stack([rng.integers(-1, 5, (n, f)), rng.integers(0, 4, (n, f))], axis=-1)
    cells[cells[..., 0] < 0] = -1
    readings = rng.integers(-1, 2, (n, f, 2)).astype(np.int8)
    readings[cells[..., 0] < 0] = -1
    pd, pf = np.array([0.89, 0.8]), np.array([0.05, 0.1])
    got = bayes_update_sparse(p, cells, readings, pd, pf)
    det, miss = reading_counts(cells, readings, 5, 4)
    np.testing.assert_allclose(got, bayes_update(p, det, miss, pd, pf), rtol=1e-14, atol=0)


def test_eq22_reapplied_to_a_new_rule_region():
    """When a rule's regions appear, each hp cell gets at least the region's mean seed."""
    regions = np.zeros((1, 3, 3), np.int8)
    regions[0, 0, :] = 1  # hp: cells (0,0), (0,1), (0,2)
    model, obs, ctx = ctx_3x3(regions=regions)
    pl = RIMACPlanner(model, {"tau0": 1.0, "tau_floor": 0.1}, PlanningSpec(horizon=2))
    pl.reset()
    pl._tau = np.full((1, 9), 0.01)
    pl._on_rule(ctx, obs)
    v = ctx.vsum[0]
    seed = 0.1 + 0.9 * v[[0, 1, 2]].mean() / v.max()
    np.testing.assert_allclose(pl._tau[0, :3], seed)
    np.testing.assert_allclose(pl._tau[0, 3:], 0.01)
