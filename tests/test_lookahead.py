"""The ``lookahead`` planner: its look value against hand-computed values, the others' looks
record, exactness against brute force at the exhaustive width, the cluster allocation, and the
planner's contract (budget, determinism, feasibility)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch import load_scenario, run_episode
from swarmsearch.api import build_model, build_observation
from swarmsearch.config import UtilitySpec
from swarmsearch.core.utility import build_context
from swarmsearch.planners.lookahead import (
    NEVER,
    SLOTS,
    add_looks_nb,
    assign_clusters,
    beam_uav_nb,
    declare_marginals,
    find_clusters,
    look_value,
    own_tail_acc,
    score_plan_nb,
)


def small(seed: int, n_uavs: int = 2, horizon: int = 4, k: int = 3, pd: float = 0.8):
    rng = np.random.default_rng(seed)
    model = build_model(
        8, 8, n_uavs, cell_km=0.5, turn_choices=k, max_turn_deg=45.0, pd=(pd,), pf=(0.05,)
    )
    tpm = rng.random((1, 8, 8)) * 0.4
    obs = build_observation(model, tpm, 1.0 + rng.random((n_uavs, 2)) * 2.0, rng.random(n_uavs) * 6)
    ctx = build_context(model, obs, UtilitySpec(), horizon)
    val = np.ascontiguousarray(tpm.reshape(1, -1))
    pdv = np.array([pd])
    dpow = np.ascontiguousarray(pdv[:, None] * (1.0 - pdv)[:, None] ** np.arange(64)[None])
    return model, obs, ctx, val, dpow


def empty_record(ncls: int, ncell: int):
    return np.zeros((ncls, ncell), np.int64), np.full((ncls, ncell, SLOTS), NEVER, np.int64)


def test_look_gain_is_the_chance_of_the_first_detection():
    """look_value's first term, p·pd·(1 - pd)^(looks before), by hand; its second, the
    declaration table at the same count, only when asked for."""
    _, _, ctx, val, dpow = small(0, pd=0.8)
    c = 9
    val[0, c] = 0.5
    occ_n, occ_t = empty_record(1, 64)
    dtab = np.zeros((1, 64, 8))
    dtab[0, c] = np.arange(8) + 0.5  # a declaration value per count of looks before

    def gain(n_self, t, decl=False):
        return look_value(val, dpow, dtab, occ_t, ctx.carries[0], c, n_self, t, decl)

    assert gain(0, 2) == (0.5 * 0.8, 0.0)
    assert abs(gain(1, 2)[0] - 0.5 * 0.8 * 0.2) < 1e-15
    # another UAV looks at step 3: it counts for looks at steps >= 3 only (time-aware)
    add_looks_nb(ctx, occ_n, occ_t, 1, np.array([c]), np.array([3]), 1, 1)
    assert gain(0, 2)[0] == 0.5 * 0.8
    assert abs(gain(0, 3)[0] - 0.08) < 1e-15
    assert abs(gain(1, 5)[0] - 0.5 * 0.8 * 0.04) < 1e-15
    assert gain(1, 5, True) == (gain(1, 5)[0], 2.5)  # two looks before: dtab[.., 2]
    assert gain(0, 2, True)[1] == 0.5
    # an uncarried class and a cold cell add nothing to the first term
    assert look_value(val, dpow, dtab, occ_t, np.zeros(1, np.bool_), c, 0, 2, True) == (0, 0)
    val[0, c] = 0.0
    assert gain(0, 2, True) == (0.0, 0.5)  # a cold cell still counts its declarations


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 9)), min_size=1, max_size=12),
       st.randoms(use_true_random=False))
def test_adding_then_removing_looks_restores_the_record(looks, rnd):
    _, _, ctx, _, _ = small(1)
    occ_n, occ_t = empty_record(1, 64)
    cells = np.array([c for c, _ in looks], dtype=np.int64)
    times = np.array([t for _, t in looks], dtype=np.int64)
    add_looks_nb(ctx, occ_n, occ_t, 0, cells, times, len(looks), 1)
    for c in set(cells.tolist()):  # slots hold the earliest looks, sorted
        ts = sorted(times[cells == c].tolist())[:SLOTS]
        assert occ_t[0, c, : len(ts)].tolist() == ts
        assert occ_n[0, c] == (cells == c).sum()
    order = list(range(len(looks)))
    rnd.shuffle(order)
    for e in order:
        add_looks_nb(ctx, occ_n, occ_t, 0, cells[e : e + 1], times[e : e + 1], 1, -1)
    assert (occ_n == 0).all() and (occ_t == NEVER).all()


def test_score_counts_own_revisits_with_diminishing_value():
    model, obs, ctx, val, dpow = small(2, n_uavs=1, horizon=3)
    occ_n, occ_t = empty_record(1, 64)
    buf = np.empty(1, np.int64)
    cells = np.empty(3, np.int64)
    times = np.empty(3, np.int64)
    thr = np.zeros(64, bool)
    acts = np.array([1, 1, 1])
    z = np.zeros(64)
    s, nc = score_plan_nb(ctx, 0, acts, 3, val, dpow, occ_t, z, z, np.ones(16), 0.0, 1.0, thr,
                          0.0, np.zeros((1, 1, 1)), 0.0, buf, cells, times)
    by_hand = 0.0
    for e in range(nc):
        before = int((cells[:e] == cells[e]).sum())
        by_hand += val[0, cells[e]] * 0.8 * 0.2**before
    assert nc == 3 and abs(s - by_hand) < 1e-12
    assert times.tolist() == [0, 1, 2]


def test_own_tail_is_the_kernel_sum_of_the_plans_looks():
    ktab = np.exp(-np.arange(16) * 0.5 / 2.0)
    cells = np.array([9, 18, 9])  # (1, 1), (2, 2), (1, 1) on an 8 x 8 map
    gains = np.array([0.2, 0.1, 0.05])
    # read at cell (3, 1) = 25: L1 distances 2, 2, 2
    want = (0.2 + 0.1 + 0.05) * np.exp(-2 * 0.5 / 2.0)
    c2, g2 = cells.reshape(1, -1), gains.reshape(1, -1)
    rows = np.repeat(np.arange(8), 8)  # the row table the beam passes: the same sums
    for row in (None, rows):
        assert abs(own_tail_acc(0.0, c2, g2, 0, 3, 25, 8, ktab, row) - want) < 1e-15
        assert abs(own_tail_acc(0.0, c2, g2, 0, 1, 9, 8, ktab, row) - 0.2) < 1e-15
        assert abs(own_tail_acc(1.0, c2, g2, 0, 1, 9, 8, ktab, row) - 1.2) < 1e-15  # adds on


def beam_case(seed: int, draws: int):
    """A 5-step beam problem on :func:`small`'s map: the others' looks, a tail, the own-tail
    shares and kernel, threatened cells (random from ``draws``), the dedup stamp and the plan."""
    _, _, ctx, val, dpow = small(seed, n_uavs=2, horizon=5)
    occ_n, occ_t = empty_record(1, 64)
    rng = np.random.default_rng(draws)
    add_looks_nb(ctx, occ_n, occ_t, 1, rng.integers(0, 64, 6), rng.integers(0, 5, 6), 6, 1)
    tail = rng.random(64) * 0.3
    kp = (rng.random(64) < 0.7).astype(float)
    ktab = np.exp(-np.arange(16) * 0.5 / 2.0)
    thr = np.zeros(64, bool)
    thr[rng.integers(0, 64, 5)] = True
    stamp = np.zeros((64 + 1) * (2 * ctx.joff + 1) + 2 * ctx.joff + 1, np.int64)
    return ctx, val, dpow, occ_t, tail, kp, ktab, thr, stamp, np.empty(5, np.int64)


@pytest.mark.parametrize("w_dec", [0.0, 2.0])
def test_beam_is_exact_at_the_exhaustive_width_without_dedup(w_dec):
    for seed in range(4):
        ctx, val, dpow, occ_t, tail, kp, ktab, thr, stamp, out = beam_case(seed, seed)
        dtab = declare_marginals(val, np.ones_like(val, bool), np.array([0.8]), np.array([0.05]),
                                 0.9, 4, 1.0)
        args = (val, dpow, occ_t, tail, kp, ktab, 0.5, 0.9, thr, 0.05, dtab, w_dec)
        s, _ = beam_uav_nb(ctx, 0, 5, 3**4, *args, False, stamp, out)
        buf = np.empty(1, np.int64)
        cells = np.empty(5, np.int64)
        times = np.empty(5, np.int64)
        best = max(
            score_plan_nb(ctx, 0, np.array(a), 5, *args, buf, cells, times)[0]
            for a in itertools.product(range(3), repeat=5)
        )
        assert abs(s - best) < 1e-12
        again = score_plan_nb(ctx, 0, out, 5, *args, buf, cells, times)[0]
        assert abs(again - s) < 1e-12
        assert (stamp == 0).all()
        # dedup and narrow beams prune: never above the optimum, and the plan they return
        # scores what they say it scores
        for w, dd in ((3**4, True), (3, True), (1, False)):
            s_p, _ = beam_uav_nb(ctx, 0, 5, w, *args, dd, stamp, out)
            assert s_p <= s + 1e-12
            assert abs(score_plan_nb(ctx, 0, out, 5, *args, buf, cells, times)[0] - s_p) < 1e-12
        assert (stamp == 0).all()


def _beam_reference(ctx, h_len, width, args, dedup):
    """The beam written plainly: every partial plan scored by score_plan_nb, each level's
    children (beam order, then action order) kept one per end state (cell, heading index; the
    first best) when ``dedup``, then the first ``width`` of a stable sort by descending score."""
    from swarmsearch.core.utility import cell_of

    buf = np.empty(1, np.int64)
    cells = np.empty(h_len, np.int64)
    times = np.empty(h_len, np.int64)
    beam = [((), float(ctx.xy0[0, 0]), float(ctx.xy0[0, 1]), int(ctx.joff))]
    best = (-np.inf, ())
    for lev in range(h_len):
        kids = []
        for acts, x, y, hid in beam:
            for k in range(ctx.n_actions):
                a = (*acts, k)
                s = score_plan_nb(ctx, 0, np.array(a), lev + 1, *args, buf, cells, times)[0]
                if not np.isfinite(s):
                    continue
                nh = hid + int(ctx.hu[k])
                nx_ = x + ctx.step_a[0, k] * ctx.cos_t[0, nh]
                ny_ = y + ctx.step_a[0, k] * ctx.sin_t[0, nh]
                ce = cell_of(nx_, ny_, ctx.cell, ctx.cell_inv, ctx.nx, ctx.ny)
                kids.append((s, a, nx_, ny_, nh, (ce, nh)))
        if not kids:
            break
        if dedup:
            first: dict = {}
            for q, kid in enumerate(kids):
                if kid[5] not in first or kid[0] > kids[first[kid[5]]][0]:
                    first[kid[5]] = q
            kids = [kid for q, kid in enumerate(kids) if first[kid[5]] == q]
        kids = sorted(kids, key=lambda kid: -kid[0])[:width]  # stable: ties keep their order
        beam = [(a, x, y, nh) for _, a, x, y, nh, _ in kids]
        best = (kids[0][0], kids[0][1])
    return best


@pytest.mark.parametrize("seed", range(8))
def test_beam_keeps_what_the_plain_beam_keeps(seed):
    """The compiled beam against :func:`_beam_reference` with and without the end-state dedup,
    at widths that prune: the same best score and plan (children in one cell share their
    parent's looks and score, so the kernel scores one and copies it to its siblings)."""
    ctx, val, dpow, occ_t, tail, kp, ktab, thr, stamp, out = beam_case(seed, 10 + seed)
    dtab = np.zeros((1, 1, 1))
    args = (val, dpow, occ_t, tail, kp, ktab, 2.0, 0.9, thr, 0.05, dtab, 0.0)
    for width in (2, 4, 9):
        for dedup in (True, False):
            s, _ = beam_uav_nb(ctx, 0, 5, width, *args, dedup, stamp, out)
            s_ref, plan_ref = _beam_reference(ctx, 5, width, args, dedup)
            assert s == s_ref, (width, dedup)
            assert tuple(out.tolist()) == plan_ref, (width, dedup)
    assert (stamp == 0).all()


def test_clusters_are_found_and_shared_out():
    g = np.zeros((40, 40))
    g[10, 10] = g[30, 30] = 1.0
    peaks, mass = find_clusters(g, 0.5, 1.0, 3.0, 6)
    assert len(peaks) == 2
    assert {tuple(np.round(p, 2)) for p in peaks} == {(5.25, 5.25), (15.25, 15.25)}
    assert np.allclose(mass, 1.0)
    # two equal clusters, four UAVs: two each (the second UAV on a cluster counts half)
    score = np.array([[1.0, 0.9], [1.0, 0.9], [0.9, 1.0], [0.9, 1.0]])
    owner = assign_clusters(score, np.ones(4, bool))
    assert sorted(owner.tolist()) == [0, 0, 1, 1]
    # a far cluster is worth a UAV only when the near one is crowded
    score = np.array([[1.0, 0.3]] * 3)
    assert sorted(assign_clusters(score, np.ones(3, bool)).tolist()) == [0, 0, 1]
    assert assign_clusters(score, np.array([True, False, True])).tolist()[1] == -1


def test_lookahead_episode_is_deterministic_and_within_budget():
    sc = load_scenario("paper-s2").with_updates(steps=30)
    a = run_episode(sc, "lookahead", seed=3, episode=1, record=False)
    b = run_episode(sc, "lookahead", seed=3, episode=1, record=False)
    assert a.summary()["found_by_step"] == b.summary()["found_by_step"]
    assert np.array_equal(a.sim.uav_xy, b.sim.uav_xy)
    assert a.evaluations.max() <= sc.planning.budget
    assert a.evaluations.min() > 0.6 * sc.planning.budget  # mostly used (early levels are narrow)


def test_width_follows_the_budget_and_a_cap():
    from swarmsearch.runner import build_planner

    sc = load_scenario("paper-s2")
    assert build_planner(sc, "lookahead", 0).width() == 48  # (600 - 8) // 4 - 2 = 146 // 3
    assert build_planner(sc, "lookahead", 0, overrides={"width": 10}).width() == 10
    tiny = sc.with_updates(**{"planning.budget": 20})
    assert build_planner(tiny, "lookahead", 0).width() == 0
    res = run_episode(tiny.with_updates(steps=5), "lookahead", seed=0, record=False)
    assert (res.evaluations == 0).all()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.booleans(), st.sampled_from([0.0, 0.5]))
def test_tail_kernel_equals_its_numpy_reading(seed, tail_sum, local_w):
    """tail_nb against the formula in NumPy: g = sum_k pd·p·(1 - pd)^(others' looks), kept
    share, seen through smooth_value (sum kernel, or the old peaks form)."""
    from swarmsearch.core.utility import smooth_value
    from swarmsearch.planners.lookahead import tail_nb

    _, _, ctx, val, _ = small(seed)
    rng = np.random.default_rng(seed)
    pd = np.array([0.8])
    miss_pow = (1.0 - pd)[:, None] ** np.arange(6)[None]
    occ_n = rng.integers(0, 8, (1, 64))
    keep = (rng.random((2, 64)) < 0.7).astype(float)
    ktab = np.exp(-np.arange(16) * 0.5 / 4.0)

    def r(km):
        return float(np.exp(-0.5 / km))

    tail, kp, kt, self_w = tail_nb(ctx, 1, val, pd, miss_pow, occ_n, keep, 0.5, tail_sum,
                                   r(4.0), ktab, r(0.75), r(5.0), local_w, r(1.0))
    g = (pd[0] * val[0] * miss_pow[0][np.minimum(occ_n[0], 5)]).reshape(8, 8)
    gk = g * keep[1].reshape(8, 8)
    if tail_sum:
        want = 0.5 * smooth_value(gk, 0.5, 4.0, "sum").reshape(-1)
        np.testing.assert_allclose(tail, want, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(kp, keep[1])
        assert self_w == 0.5 and np.array_equal(kt, ktab)
    else:
        far = smooth_value(smooth_value(gk, 0.5, 0.75, "sum"), 0.5, 5.0, "max")
        want = 0.5 * far + local_w * smooth_value(g, 0.5, 1.0, "max")
        np.testing.assert_allclose(tail, want.reshape(-1), rtol=1e-12, atol=1e-15)
        assert self_w == 0.0 and not kp.any()
    zero = tail_nb(ctx, 1, val, pd, miss_pow, occ_n, keep, 0.0, tail_sum, r(4.0), ktab, r(0.75),
                   r(5.0), local_w, r(1.0))
    assert not zero[0].any() and zero[3] == 0.0


def test_cluster_shares_keep_the_own_disk_and_poach_the_others():
    from swarmsearch.planners.lookahead import cluster_shares_nb

    peaks = np.array([[1.0, 1.0], [3.0, 3.0]])
    owner = np.array([0, 1, -1])
    keep = np.ones((3, 64))
    wval = np.ones((3, 64))
    cluster_shares_nb(owner, peaks, 8, 8, 0.5, 0.5**2, 0.3, keep, wval)
    cx = (np.arange(8) + 0.5) * 0.5
    d2 = [((cx[:, None] - q[0]) ** 2 + (cx[None, :] - q[1]) ** 2 <= 0.25).reshape(-1)
          for q in peaks]
    np.testing.assert_array_equal(keep[0], d2[0].astype(float))
    np.testing.assert_array_equal(keep[1], d2[1].astype(float))
    np.testing.assert_array_equal(wval[0], np.where(d2[1] & ~d2[0], 0.3, 1.0))
    np.testing.assert_array_equal(wval[1], np.where(d2[0] & ~d2[1], 0.3, 1.0))
    assert (keep[2] == 1.0).all() and (wval[2] == 1.0).all()  # no cluster: untouched
    assert keep[0].sum() == 4  # the four cells around (1, 1) km


def test_model_tables_are_built_once_and_match_the_model():
    """build_context's model-only arrays are cached on the model, and a changed model (a new
    instance) gets its own."""
    import dataclasses
    import math

    from swarmsearch.core.utility import model_tables

    model, obs, ctx, _, _ = small(3)
    tb = model_tables(model)
    assert model_tables(model) is tb
    ctx2 = build_context(model, obs, UtilitySpec(), 4)
    assert ctx2.step_a is ctx.step_a and ctx2.disc_pow is ctx.disc_pow
    loop = model.step_km / (2 * math.sin(model.max_turn_rad / 2))
    np.testing.assert_array_equal(ctx.loop_r, loop)
    np.testing.assert_allclose(ctx.disc_pow[0], 0.2 ** np.arange(ctx.disc_pow.shape[1]))
    faster = dataclasses.replace(model, step_km=model.step_km * 2.0)
    assert model_tables(faster) is not tb
    np.testing.assert_array_equal(build_context(faster, obs, UtilitySpec(), 4).step, faster.step_km)


def test_declare_marginals_by_hand():
    """pd 0.8, pf 0.05, threshold 0.9: from p = 0.5 one detection (odds 16) declares, so the
    first look adds p·pd - (1 - p)·pf = 0.375 declarations net of false ones; from p = 0.05 one
    detection gives 0.457 and two give 0.931 (declared), so the first look adds nothing and the
    second p·pd² - (1 - p)·pf² = 0.029625."""
    val = np.array([[0.5, 0.05, 0.0]])
    mask = np.array([[True, True, False]])
    d = declare_marginals(val, mask, np.array([0.8]), np.array([0.05]), 0.9, 3, 1.0)
    assert d.shape == (1, 3, 4)
    assert abs(d[0, 0, 0] - (0.5 * 0.8 - 0.5 * 0.05)) < 1e-12
    assert abs(d[0, 1, 0]) < 1e-15
    assert abs(d[0, 1, 1] - (0.05 * 0.64 - 0.95 * 0.0025)) < 1e-12
    assert not d[0, 2].any() and not d[0, :, 3].any()


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 2), st.booleans(), st.booleans(),
       st.sampled_from([0.0, 1.5]))
def test_fleet_plan_is_the_uav_after_uav_loop_of_its_kernels(seed, passes, warm, use_w, w_dec):
    """fleet_plan_nb against the same allocation written as Python calls of its kernels (the
    planner's loop before it was compiled): same plans, scores, children and work."""
    from swarmsearch.planners.lookahead import fleet_plan_nb, tail_nb

    _, _, ctx, val, dpow = small(seed, n_uavs=3, horizon=5)
    rng = np.random.default_rng(seed)
    h, width, n, ncell = 5, 4, 3, 64
    plans0 = rng.integers(0, 3, (n, h))
    alive = np.array([True, rng.random() < 0.7, True])
    pd = np.array([0.8])
    miss_pow = (1.0 - pd)[:, None] ** np.arange(n * h + 2)[None]
    keep = (rng.random((n, ncell)) < 0.8).astype(float)
    wval = np.where(rng.random((n, ncell)) < 0.3, 0.3, 1.0)
    ktab = np.exp(-np.arange(16) * 0.5 / 4.0)
    tl = (0.5, True, float(np.exp(-0.5 / 4.0)), ktab, 0.5, 0.9, 0.0, 0.6)
    thr = np.zeros(ncell, bool)
    thr[rng.integers(0, ncell, 4)] = True
    dtab = declare_marginals(val, np.ones_like(val, bool), pd, np.array([0.05]), 0.9, 4, 1.0)
    nst = ncell * (2 * ctx.joff + 1) + 2 * ctx.joff + 1

    plans = plans0.copy()
    best = np.full(n, np.nan)
    got = fleet_plan_nb(ctx, plans, alive, h, width, passes, warm, 1, val, use_w, wval, keep, pd,
                        dpow, miss_pow, *tl, 0.95, thr, 0.05, dtab, w_dec, True,
                        np.zeros(nst, np.int64), best)

    # the reference: the same steps, one kernel call at a time
    ref = plans0.copy()
    cells = np.full((n, h), -1, np.int64)
    times = np.zeros((n, h), np.int64)
    ncells = np.zeros(n, np.int64)
    occ_n, occ_t = empty_record(1, ncell)
    buf = np.empty(1, np.int64)
    z = np.zeros(ncell)
    work = 0

    def record(i, plan):
        sc, nc = score_plan_nb(ctx, i, plan, h, val, dpow, occ_t, z, z, np.ones(16), 0.0, 1.0,
                               thr, 0.0, dtab, 0.0, buf, cells[i], times[i])
        return int(nc) if np.isfinite(sc) else -1

    for i in range(n):
        if alive[i]:
            work += h
            nc = record(i, ref[i])
            if nc < 0:
                ref[i] = 1
                work += h
                nc = max(0, record(i, ref[i]))
            ncells[i] = nc
            add_looks_nb(ctx, occ_n, occ_t, i, cells[i], times[i], nc, 1)
    scored = 0
    ref_best = np.full(n, np.nan)
    out = np.empty(h, np.int64)
    stamp = np.zeros(nst, np.int64)
    for _ in range(passes):
        for i in range(n):
            if not alive[i]:
                continue
            add_looks_nb(ctx, occ_n, occ_t, i, cells[i], times[i], ncells[i], -1)
            vi = val * wval[i][None, :] if use_w else val
            tail, kp, kt, sw = tail_nb(ctx, i, vi, pd, miss_pow, occ_n, keep, *tl)
            s_b, k_b = beam_uav_nb(ctx, i, h, width, vi, dpow, occ_t, tail, kp, kt, sw, 0.95, thr,
                                   0.05, dtab, w_dec, True, stamp, out)
            scored += k_b
            choice, s_best = out.copy(), s_b
            if warm:
                s_w, _ = score_plan_nb(ctx, i, ref[i], h, vi, dpow, occ_t, tail, kp, kt, sw, 0.95,
                                       thr, 0.05, dtab, w_dec, buf, cells[i], times[i])
                scored += h
                if s_w >= s_b:
                    choice, s_best = ref[i].copy(), s_w
            work += h
            ncells[i] = max(0, record(i, choice))
            ref[i] = choice
            ref_best[i] = s_best
            add_looks_nb(ctx, occ_n, occ_t, i, cells[i], times[i], ncells[i], 1)
    np.testing.assert_array_equal(plans, ref)
    np.testing.assert_array_equal(best, ref_best)
    assert got == (scored, work)
