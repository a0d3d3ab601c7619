"""The belief's exclusive update and its headings prediction (docs/model.md), by hand and as
properties; the simulator and BeliefMap use them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import swarmsearch
from swarmsearch.config import load_scenario
from swarmsearch.core.sensing import bayes_update_sparse, exclusive_update, likelihood_powers
from swarmsearch.core.sim import Simulator
from swarmsearch.core.tpm import (
    heading_courant,
    heading_substeps,
    predict_diffusion,
    predict_headings,
)

PD, PF = 0.89, 0.05


def _powers(n=4):
    return likelihood_powers(np.array([PD]), np.array([PF]), n)[0]


def _one(layer, m, q, det, miss, r=1):
    d = np.zeros(layer.shape, np.int64)
    ms = np.zeros(layer.shape, np.int64)
    d[m, q], ms[m, q] = det, miss
    out = layer.copy()
    exclusive_update(out, d, ms, _powers(), r)
    return out


def test_exclusive_miss_on_a_hot_cell_raises_its_neighbours_by_hand():
    p = np.full((5, 5), 0.05)
    p[2, 2] = 0.76
    out = _one(p, 2, 2, 0, 1)
    z = 0.76 * 0.11 + 0.24 * 0.95  # 0.3116
    assert out[2, 2] == pytest.approx(0.76 * 0.11 / z)  # 0.268, eq 11
    assert out[2, 2] == pytest.approx(0.2683, abs=1e-4)
    assert out[1, 1] == pytest.approx(0.05 * 0.95 / z)  # x 3.05: the target has moved
    assert out[3, 3] == pytest.approx(0.1524, abs=1e-4)
    assert out[0, 0] == 0.05 and out[4, 2] == 0.05  # outside the 3 x 3 block


def test_exclusive_detection_lowers_the_neighbours_by_hand():
    p = np.full((3, 3), 0.1)
    out = _one(p, 1, 1, 1, 0)
    z = 0.1 * 0.89 + 0.9 * 0.05  # 0.134
    assert out[1, 1] == pytest.approx(0.089 / z)  # 0.664, eq 7
    np.testing.assert_allclose(np.delete(out.ravel(), 4), 0.1 * 0.05 / z)  # 0.0373


def test_exclusive_cap_keeps_a_neighbour_off_one():
    p = np.full((3, 3), 0.0)
    p[1, 1], p[1, 2] = 0.76, 0.6  # the two sum past one: not a single target
    out = _one(p, 1, 1, 0, 1)
    own = 0.76 * 0.11 / (0.76 * 0.11 + 0.24 * 0.95)
    assert out[1, 2] == pytest.approx(1.0 - own)  # 0.6 x 3.05 would be 1.83
    assert out[1, 1] == pytest.approx(own)


@settings(max_examples=60, deadline=None)
@given(
    w=arrays(np.float64, (10,), elements=st.floats(0.0, 1.0)),
    a=st.integers(0, 8), det=st.integers(0, 2), miss=st.integers(0, 2),
)
def test_exclusive_is_single_target_bayes_on_a_block(w, a, det, miss):
    """On a 3 x 3 map whose cells sum to at most one (at most one target in it), the update with
    a block that covers the map (r = 2 from any cell) is Bayes' rule over the hypotheses "no
    target" and "the target is at c"."""
    if w.sum() <= 0:
        return
    w = w / w.sum()  # w[9] is "no target"
    p = w[:9].reshape(3, 3)
    m, q = divmod(a, 3)
    out = _one(p, m, q, det, miss, r=2)
    like = np.full(10, PF**det * (1 - PF) ** miss)
    like[a] = PD**det * (1 - PD) ** miss
    post = w * like / (w * like).sum()
    np.testing.assert_allclose(out.ravel(), post[:9], rtol=1e-9, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    p=arrays(np.float64, (2, 6, 5), elements=st.floats(0.0, 1.0)),
    cells=st.lists(st.tuples(st.integers(0, 5), st.integers(0, 4)), min_size=1, max_size=8),
    reads=st.lists(st.sampled_from([-1, 0, 1]), min_size=16, max_size=16),
    r=st.integers(1, 3),
)
def test_exclusive_update_stays_a_probability(p, cells, reads, r):
    cl = np.array(cells, np.int64)[None]
    rd = np.array(reads[: 2 * len(cells)], np.int8).reshape(1, len(cells), 2)
    pd, pf = np.array([0.89, 1.0]), np.array([0.05, 0.0])  # a perfect second sensor
    out = bayes_update_sparse(p, cl, rd, pd, pf, likelihood_powers(pd, pf, 8), exclusion=r)
    assert np.isfinite(out).all() and (out >= 0).all() and (out <= 1).all()
    # no reading, no change: cells farther than r from every read cell keep their value
    far = np.ones(p.shape[1:], bool)
    for m, q in cells:
        far[max(0, m - r):m + r + 1, max(0, q - r):q + r + 1] = False
    np.testing.assert_array_equal(out[:, far], p[:, far])


def test_independent_update_is_the_default_of_bayes_update_sparse():
    p = np.full((1, 4, 4), 0.2)
    cl = np.array([[[1, 1]]])
    rd = np.array([[[0]]], np.int8)
    out = bayes_update_sparse(p, cl, rd, np.array([PD]), np.array([PF]))
    assert out[0, 1, 1] == pytest.approx(0.2 * 0.11 / (0.2 * 0.11 + 0.8 * 0.95))
    assert (np.delete(out.ravel(), 5) == 0.2).all()


# ------------------------------------------------------------------ headings
def test_heading_courant_by_hand():
    c = heading_courant(3.0, 18.0, 0.5, 4)  # 0.015 km a step = 0.03 cells
    np.testing.assert_allclose(np.hypot(c[:, 0], c[:, 1]), 0.03)
    np.testing.assert_allclose(c[0], [0.03 * math.cos(math.pi / 4), 0.03 * math.sin(math.pi / 4)])
    assert heading_substeps(c) == 1 and heading_substeps(np.array([[2.5, 0.0]])) == 3


def test_headings_one_step_by_hand():
    """A cell's probability p on one heading moving (0.3, 0.2) cells a step: bilinear shares."""
    p = np.zeros((1, 5, 5))
    p[0, 2, 2] = 0.5
    layers = np.zeros((1, 2, 5, 5))  # two headings, the second empty
    layers[0, 0, 2, 2] = 1.0  # shares are rescaled to p
    out = predict_headings(p, layers, np.array([[0.3, 0.2], [-1.0, 0.0]]))
    expect = np.zeros((5, 5))
    expect[2, 2], expect[3, 2] = 0.5 * 0.7 * 0.8, 0.5 * 0.3 * 0.8
    expect[2, 3], expect[3, 3] = 0.5 * 0.7 * 0.2, 0.5 * 0.3 * 0.2
    np.testing.assert_allclose(out[0], expect, atol=1e-15)
    np.testing.assert_allclose(layers[0, 1], 0.0)


def test_headings_fresh_mass_is_split_evenly_and_shares_follow_bayes():
    p = np.zeros((1, 6, 6))
    p[0, 3, 3] = 0.4
    layers = np.zeros((1, 4, 6, 6))
    predict_headings(p, layers, np.zeros((4, 2)))
    np.testing.assert_allclose(layers[0, :, 3, 3], 0.1)  # no shares yet: p / K each
    layers[0, :, 3, 3] = [0.1, 0.2, 0.3, 0.4]
    p[0, 3, 3] = 0.5  # the Bayes update halved... doubled it: the shares keep their ratios
    predict_headings(p, layers, np.zeros((4, 2)))
    np.testing.assert_allclose(layers[0, :, 3, 3], [0.05, 0.1, 0.15, 0.2])


def test_headings_move_each_share_by_its_velocity():
    """Away from the edges, the centroid of a heading's share moves n x its Courant numbers
    (the upwind shift is exact in the mean), and the map keeps its mass."""
    nx = ny = 41
    p = np.zeros((1, nx, ny))
    p[0, 20, 20] = 0.01
    c = heading_courant(3.0, 18.0, 0.5, 8) * 10  # 0.3 cells a step
    layers = np.repeat(p[:, None] / 8, 8, axis=1)
    for _ in range(30):
        p = predict_headings(p, layers, c)
    assert p.sum() == pytest.approx(0.01, rel=1e-12)
    xs, ys = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    for k in range(8):
        lk = layers[0, k]
        cen = np.array([(lk * xs).sum(), (lk * ys).sum()]) / lk.sum()
        np.testing.assert_allclose(cen - 20, 30 * c[k], atol=1e-4)  # the far edge: 1e-6
    # the mixture spreads as a ring: the mean distance from the start is about 30 x 0.3 = 9
    r = np.hypot(xs - 20, ys - 20)
    assert 8.0 < (p[0] * r).sum() / p.sum() < 10.0


@settings(max_examples=40, deadline=None)
@given(
    p=arrays(np.float64, (2, 5, 4), elements=st.floats(0.0, 1.0)),
    speed=st.floats(0.0, 200.0), bins=st.integers(2, 9), steps=st.integers(1, 4),
)
def test_headings_prediction_stays_a_probability_and_keeps_mass(p, speed, bins, steps):
    c = heading_courant(speed, 18.0, 0.5, bins)
    layers = np.repeat(p[:, None] / bins, bins, axis=1)
    out = p
    for _ in range(steps):
        out = predict_headings(out, layers, c)
        assert np.isfinite(out).all() and (out >= 0).all() and (out <= 1).all()
    if p.max() <= 0.1:  # no cell reaches the cap of 1: the edges keep what would leave
        np.testing.assert_allclose(out.sum(), p.sum(), rtol=1e-9, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    nx=st.integers(1, 9), ny=st.integers(1, 9), speed=st.floats(0.0, 400.0),
    bins=st.integers(1, 9), seed=st.integers(0, 2**31 - 1),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_compiled_headings_equal_the_reference_across_steps(nx, ny, speed, bins, seed, dtype):
    """predict_headings_nb (in place, blocks, offset views, shares synced only where the map
    changed) gives the reference's bits, step after step, while Bayes-like edits, zeros, fresh
    mass and the cap at 1 change the map between the calls."""
    from swarmsearch.core import step_nb as nb

    rng = np.random.default_rng(seed)
    c = heading_courant(speed, 18.0, 0.5, bins)
    p = rng.uniform(0.0, 0.05, (2, nx, ny))
    p[rng.random(p.shape) < 0.2] = 0.0
    ref_layers = np.repeat(p[:, None] / bins, bins, axis=1).astype(dtype)
    layers = ref_layers.copy()
    usum = np.full(p.shape, np.nan, dtype=dtype)
    p_ref, p_nb = p.copy(), p.copy()
    for step in range(6):
        want = predict_headings(p_ref, ref_layers, c)
        got = np.empty_like(p)
        nb.predict_headings_nb(p_nb, layers, usum, c, heading_substeps(c), got)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(layers, ref_layers)
        post = want.copy()
        edits = rng.integers(0, 4, 3)
        for k, e in enumerate(edits):
            m, q = rng.integers(nx), rng.integers(ny)
            post[k % 2, m, q] = (rng.random(), 0.0, 1.0, post[k % 2, m, q] * 0.3)[e]
        if step == 2:
            post[:] = rng.uniform(0.0, 0.5, post.shape)  # a rule rewrites the map
        p_ref, p_nb = post.copy(), post.copy()


@pytest.mark.parametrize("shape", [(150, 30), (50, 60), (4500, 1), (3, 2100)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_compiled_headings_equal_the_reference_over_several_blocks(shape, dtype):
    """Grids of more than ``BLOCK_CELLS`` cells move their shares block of rows by block of rows,
    in place, the headings towards +x reading the row before from the halo: the reference's bits
    there too (three and two blocks, a one-column grid of three blocks, one row a block), at 3 and
    at 400 km/h (four substeps), with 8 and 5 headings."""
    from swarmsearch.core import step_nb as nb

    nx, ny = shape
    assert nx * ny > nb.BLOCK_CELLS
    rng = np.random.default_rng(nx * ny)
    for speed, bins in ((3.0, 8), (400.0, 5)):
        c = heading_courant(speed, 18.0, 0.5, bins)
        p = rng.uniform(0.0, 0.05, (2, nx, ny))
        ref_layers = np.repeat(p[:, None] / bins, bins, axis=1).astype(dtype)
        layers = ref_layers.copy()
        usum = np.full(p.shape, np.nan, dtype=dtype)
        for _ in range(3):
            want = predict_headings(p, ref_layers, c)
            got = np.empty_like(p)
            nb.predict_headings_nb(p, layers, usum, c, heading_substeps(c), got)
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(layers, ref_layers)
            p = want.copy()
            p[0, rng.integers(nx), rng.integers(ny)] *= 0.3


def test_zero_speed_headings_and_diffusion_leave_the_map_alone():
    p = np.random.default_rng(0).uniform(0, 0.2, (2, 6, 6))
    layers = np.repeat(p[:, None] / 8, 8, axis=1)
    np.testing.assert_allclose(predict_headings(p, layers, heading_courant(0.0, 18, 0.5, 8)), p,
                               rtol=1e-14)
    np.testing.assert_array_equal(predict_diffusion(p, 0.0), p)


# ------------------------------------------------------------------ in the simulator and the API
def test_simulator_keeps_heading_shares_that_sum_to_the_map():
    sc = load_scenario("paper-s2")
    assert sc.tpm.prediction == "headings" and sc.tpm.update == "exclusive"
    sim = Simulator(sc, 0, 0, record=True)  # the prediction is kept for the record
    rng = np.random.default_rng(0)
    for _ in range(30):
        sim.step(rng.integers(0, sim.model.n_actions, sim.model.n_uavs))
    # the shares are the last prediction's: the map is their sum, then Bayes, rules, hand-off
    assert sim._layers.shape == (2, 8, 40, 40)
    np.testing.assert_allclose(np.minimum(sim._layers.sum(1), 1.0), sim._pred, rtol=1e-12)


def test_belief_map_headings_and_exclusive_match_the_core():
    prior = np.full((12, 12), 0.01)
    prior[5, 5] = 0.6
    b = swarmsearch.BeliefMap(prior, prediction="headings", target_speed_kmh=30.0, dt_s=18.0,
                              update="exclusive")
    b.update([[5, 5]], [0])
    z = 0.6 * 0.11 + 0.4 * 0.95
    assert b.map[5, 5] == pytest.approx(0.066 / z) and b.map[4, 5] == pytest.approx(0.0095 / z)
    before = b.map.sum()
    b.predict()
    assert b.map.sum() == pytest.approx(before)
    with pytest.raises(ValueError, match="needs target_speed_kmh"):
        swarmsearch.BeliefMap(prior, prediction="headings")
    with pytest.raises(ValueError, match="update must be one of"):
        swarmsearch.BeliefMap(prior, update="joint")
