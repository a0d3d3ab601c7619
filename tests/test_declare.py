"""The declare objective (planning.utility.objective = "declare"): hand-computed crossing
probabilities, compiled == NumPy, coordination through the others' looks, and the planners'
kernels equal to their references under it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.api import build_model, build_observation
from swarmsearch.config import UtilitySpec, load_scenario
from swarmsearch.core.paths import decode_batch_nb
from swarmsearch.core.utility import (
    build_context,
    crossing_probs_nb,
    declare_table_nb,
    declare_table_np,
    utility_batch_nb,
    utility_batch_np,
)
from swarmsearch.planners.fleet import (
    init_incumbents_nb,
    init_incumbents_np,
    occ_update_nb,
    occ_update_np,
)
from swarmsearch.planners.motion import (
    random_motion,
    warm_motion,
)
from swarmsearch.planners.pso import (
    PsoConfig,
    pso_search_nb,
    pso_search_np,
)
from swarmsearch.runner import run_episode

DECLARE = UtilitySpec(objective="declare")
PD, PF, THR = 0.89, 0.05, 0.9


def crossing(p, n):
    a_p, a_a = np.zeros(n + 1), np.zeros(n + 1)
    l0 = math.log(p / (1 - p))
    crossing_probs_nb(
        l0, math.log(PD / PF), math.log((1 - PD) / (1 - PF)), math.log(THR / (1 - THR)),
        PD, PF, n, a_p, a_a,
    )  # fmt: skip
    return a_p, a_a


def test_crossing_probabilities_by_hand():
    # p = 0.064: one detection gives 0.55, two 0.956 >= 0.9; det-miss-det gives 0.715 < 0.9
    a_p, a_a = crossing(0.064, 3)
    assert a_p[0] == 0.0 and a_p[1] == 0.0
    assert a_p[2] == pytest.approx(PD * PD)
    assert a_p[3] == pytest.approx(PD * PD)  # no third-look path crosses from here
    assert a_a[2] == pytest.approx(PF * PF)
    # p = 0.55 (after one detection): one more detection crosses
    a_p, a_a = crossing(0.55, 2)
    assert a_p[1] == pytest.approx(PD)
    assert a_a[1] == pytest.approx(PF)
    # miss then detect: log-odds 0.2 - 2.156 + 2.879 -> 0.715 < 0.9; detect-detect after a miss
    assert a_p[2] == pytest.approx(PD)  # only the first look's detection crosses within 2
    # p = 0.016 (a submarine blob's peak) needs three detections
    a_p, _ = crossing(0.016, 3)
    assert a_p[2] == 0.0 and a_p[3] == pytest.approx(PD**3)


@settings(max_examples=25, deadline=None)
@given(p=st.floats(1e-6, 0.999), n=st.integers(1, 10))
def test_crossing_is_a_probability_and_grows_with_looks(p, n):
    a_p, a_a = crossing(p, n)
    assert np.all(np.diff(a_p) >= -1e-15) and np.all(np.diff(a_a) >= -1e-15)
    assert 0.0 <= a_p[-1] <= 1.0 + 1e-12 and 0.0 <= a_a[-1] <= a_p[-1] + 1e-12


def test_declare_table_compiled_equals_numpy_and_masks():
    rng = np.random.default_rng(4)
    p = rng.random((2, 50)) ** 3
    mask = rng.random((2, 50)) > 0.2
    pd, pf = np.array([0.89, 0.8]), np.array([0.05, 0.1])
    a = declare_table_nb(p, mask, pd, pf, 0.9, 6, 1.0, 0.2, 1.0)
    b = declare_table_np(p, mask, pd, pf, 0.9, 6, 1.0, 0.2, 1.0)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert (a[~mask] == 0).all()
    # V(n) = p A(n) - (1-p) B(n) + 0.2 p (1 - (1-pd)^n), checked at one cell
    k, c = 0, int(np.flatnonzero(mask[0])[0])
    a_p, a_a = crossing(p[k, c], 6) if pd[k] == PD else (None, None)
    v = p[k, c] * a_p - (1 - p[k, c]) * a_a + 0.2 * p[k, c] * (1 - (1 - PD) ** np.arange(7))
    np.testing.assert_allclose(a[k, c], v, rtol=1e-12, atol=1e-15)


def one_cell_ctx(n_uavs=2, p_cell=0.064, spec=DECLARE):
    """A 5 x 5 map of 1 km cells, background 0 but one warm cell (2, 3); UAVs at (2.5, 2.5)
    heading north, so the straight move lands on the warm cell."""
    model = build_model(5, 5, n_uavs, cell_km=1.0, pd=(PD,), pf=(PF,), margin_km=3.0)
    p = np.zeros((1, 5, 5))
    p[0, 2, 3] = p_cell
    xy = np.tile((2.5, 2.5), (n_uavs, 1))
    obs = build_observation(model, p, xy, np.full(n_uavs, math.pi / 2))
    return model, build_context(model, obs, spec, 1, model.tau_hp, model.tau_lp)


def test_a_confirming_look_is_worth_more_than_a_first_one():
    model, ctx = one_cell_ctx(spec=UtilitySpec(objective="declare", tail_weight=0.0,
                                               follow_share=0.0, cost_scale=0.0))
    straight = np.full((2, 1), model.straight_action, dtype=np.int64)
    acts, pos, hid, occ = init_incumbents_nb(ctx, straight)
    # UAV 0 alone over the warm cell: V(1) = 0.2 p pd (no declaration from one look)
    occ_update_nb(ctx, occ, pos, hid, 0, -1)  # score UAV 0 against the others only
    occ_update_nb(ctx, occ, pos, hid, 1, -1)
    oon = np.array([False, False])
    j0, _ = utility_batch_nb(ctx, 0, pos[:1], hid[:1], acts[:1], occ, pos, oon)
    assert j0[0] == pytest.approx(0.8 * 0.2 * 0.064 * PD)
    # with UAV 1 looking at the same cell at the same step, UAV 0's look adds V(2) - V(1)
    occ_update_nb(ctx, occ, pos, hid, 1, 1)
    oon = np.array([False, True])
    j1, _ = utility_batch_nb(ctx, 0, pos[:1], hid[:1], acts[:1], occ, pos, oon)
    v1 = 0.2 * 0.064 * PD
    # two detections confirm a present target (pd^2) and, with two false alarms (pf^2), an empty
    # cell: a false contact, counted against
    v2 = 0.064 * PD * PD - (1 - 0.064) * PF * PF + 0.2 * 0.064 * (1 - (1 - PD) ** 2)
    assert j1[0] == pytest.approx(0.8 * (v2 - v1))
    assert j1[0] > j0[0]


def declare_random_context(seed, n_uavs, horizon, k, swath=False):
    rng = np.random.default_rng(seed)
    kw = dict(footprint="swath", swath_km=1.6) if swath else {}
    try:
        model = build_model(8, 8, n_uavs, cell_km=0.5, turn_choices=k, pd=(0.89, 0.85),
                            pf=(0.05, 0.08), **kw)
    except TypeError:
        model = build_model(8, 8, n_uavs, cell_km=0.5, turn_choices=k, pd=(0.89, 0.85),
                            pf=(0.05, 0.08))
    obs = build_observation(
        model,
        rng.random((2, 8, 8)) * 0.5,
        rng.random((n_uavs, 2)) * 4,
        rng.random(n_uavs) * 6,
        threats=np.array([[2.0, 2.0, 0.6]]),
        alive=np.array([True] + [bool(b) for b in rng.random(n_uavs - 1) < 0.8]),
    )
    return rng, model, obs, build_context(model, obs, DECLARE, horizon)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), h=st.integers(1, 5), k=st.integers(2, 4))
def test_declare_utility_and_occupancy_compiled_equal_numpy(seed, n, h, k):
    rng, model, obs, ctx = declare_random_context(seed, n, h, k)
    warm = rng.integers(0, k, (n, h))
    a1, p1, h1, o1 = init_incumbents_nb(ctx, warm)
    a2, p2, h2, o2 = init_incumbents_np(ctx, warm)
    np.testing.assert_array_equal(o1, o2)
    assert o1.shape == (ctx.occ_len,)
    # the looks part counts every alive UAV's planned cells inside the area, per carried class
    ncell = ctx.nx * ctx.ny
    assert o1[ncell : 2 * ncell].sum() == o1[:ncell].sum() == o1[2 * ncell :].sum()
    assert o1[:ncell].sum() <= h * int(np.count_nonzero(ctx.alive))
    occ_update_nb(ctx, o1, p1, h1, 0, -1)
    occ_update_np(ctx, o2, p2, h2, 0, -1)
    np.testing.assert_array_equal(o1, o2)
    acts = rng.integers(0, k, (7, h))
    a, pos, hid = decode_batch_nb(ctx, 0, acts)
    oon = ctx.alive.copy()
    oon[0] = False
    jn, tn = utility_batch_nb(ctx, 0, pos, hid, a, o1, p1, oon)
    jp, tp = utility_batch_np(ctx, 0, pos, hid, a, o2, p2, oon)
    np.testing.assert_array_equal(jn, jp)
    np.testing.assert_array_equal(tn, tp)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), h=st.integers(1, 4), k=st.integers(2, 4))
def test_pso_kernel_equals_reference_under_declare(seed, n, h, k):
    rng, model, obs, ctx = declare_random_context(seed, n, h, k)
    warm = rng.integers(0, k, (n, h))
    c = PsoConfig(4, 3, 1.0, 0.98, 2.5, 2.5, 4.0)
    args = (warm_motion(ctx, warm), random_motion(rng.random((n, 4, h))),
            rng.random((3, n, 4, 2 * h)), rng.random((3, n, 4, 2 * h)), warm)
    for x, y in zip(pso_search_np(ctx, c, *args), pso_search_nb(ctx, c, *args), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_declare_episode_numba_equals_numpy_for_every_swarm_planner():
    sc = load_scenario("paper-s2")
    d = sc.model_dump(by_alias=True)
    d["planning"]["utility"]["objective"] = "declare"
    sc = type(sc).model_validate(d)
    for name in ("ri-mac", "mac", "abc", "pso"):
        a = run_episode(sc, name, seed=5, steps=4, record=False)
        b = run_episode(sc, name, seed=5, steps=4, record=False, overrides={"backend": "numpy"})
        np.testing.assert_array_equal(a.sim.uav_xy, b.sim.uav_xy)
        np.testing.assert_array_equal(a.utility, b.utility)


def test_declared_contacts_explain_the_cells_their_target_can_reach():
    from swarmsearch.core.rules import Contact
    from swarmsearch.core.utility import explained_cells

    model = build_model(20, 20, 1, cell_km=0.5, pd=(PD, PD), pf=(PF, PF))
    model = type(model)(**{**model.__dict__, "target_speed_kmh": 3.0})
    obs = build_observation(model, np.full((2, 20, 20), 0.01), [[1.0, 1.0]], [0.0])
    ct = Contact(0, (10, 10), (5.25, 5.25), 0, 0.95, -1, "true")
    obs = obs._replace(contacts=(ct,), step=200) if hasattr(obs, "_replace") else obs
    import dataclasses

    if dataclasses.is_dataclass(obs):
        obs = dataclasses.replace(obs, contacts=(ct,), step=200)
    ex = explained_cells(model, obs, 1.0, 2, 20, 20)
    # 200 steps at 3 km/h with dt = 18 s: 3 km, plus 1 km: radius 4 km = 8 cells
    r = 1.0 + 3.0 * 200 * model.dt_s / 3600.0
    cx = (np.arange(20) + 0.5) * 0.5
    expect = (cx[:, None] - 5.25) ** 2 + (cx[None, :] - 5.25) ** 2 <= r * r
    np.testing.assert_array_equal(ex[0], expect)
    assert not ex[1].any()  # another class's layer is untouched


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 3), h=st.integers(1, 6), w=st.integers(0, 3))
def test_time_aware_overlap_compiled_equals_numpy(seed, n, h, w):
    rng = np.random.default_rng(seed)
    model = build_model(8, 8, n, cell_km=0.5, pd=(0.89, 0.85), pf=(0.05, 0.08))
    obs = build_observation(model, rng.random((2, 8, 8)) * 0.3, rng.random((n, 2)) * 4,
                            rng.random(n) * 6)
    ctx = build_context(model, obs, UtilitySpec(overlap_window=w), h)
    warm = rng.integers(0, 3, (n, h))
    _, p1, h1, o1 = init_incumbents_nb(ctx, warm)
    occ_update_nb(ctx, o1, p1, h1, 0, -1)
    a, pos, hid = decode_batch_nb(ctx, 0, rng.integers(0, 3, (9, h)))
    oon = ctx.alive.copy()
    oon[0] = False
    jn, tn = utility_batch_nb(ctx, 0, pos, hid, a, o1, p1, oon)
    jp, tp = utility_batch_np(ctx, 0, pos, hid, a, o1, p1, oon)
    np.testing.assert_array_equal(jn, jp)
    np.testing.assert_array_equal(tn, tp)


def test_time_aware_overlap_counts_only_near_in_time():
    """UAV 1 flies east along y = 2.25 through cells (1..4, 4) at steps 1..4; UAV 0's plan visits
    cell (4, 4) at step 1 only: overlap for w >= 3, none for w < 3; any-time overlap counts it."""
    model = build_model(10, 10, 2, cell_km=0.5, pd=(0.89,), pf=(0.05,), margin_km=2.0)
    for w, expect in ((-1, 1), (0, 0), (2, 0), (3, 1)):
        obs = build_observation(model, np.full((1, 10, 10), 0.01), [[2.25, 1.75], [0.25, 2.25]],
                                [math.pi / 2, 0.0])
        ctx = build_context(model, obs, UtilitySpec(overlap_window=w, separation_coef=0.0,
                                                    collision_coef=1.0), 4)
        straight = np.full((2, 4), model.straight_action, dtype=np.int64)
        acts, pos, hid, occ = init_incumbents_nb(ctx, straight)
        occ_update_nb(ctx, occ, pos, hid, 0, -1)
        oon = np.array([False, True])
        # UAV 0 flies north from (2.25, 1.75): cells (4, 4), (4, 5), (4, 6), (4, 7)
        _, t = utility_batch_nb(ctx, 0, pos[:1], hid[:1], acts[:1], occ, pos, oon)
        assert t[0, 2] == pytest.approx(expect / 4), w
