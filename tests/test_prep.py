"""A decision's preparation in few compiled calls (issue 25): each fused helper against the plain
NumPy expressions it replaced, bit for bit, and the shortcuts against the tests they skip."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.config import UtilitySpec
from swarmsearch.core.paths import circle_inside, later_ok
from swarmsearch.core.utility import (
    blend_heuristic_nb,
    look_tables_nb,
    look_weights,
    region_weights,
    smooth_norm_nb,
    smooth_value,
    smooth_value_dense,
)
from swarmsearch.planners.aco_search import AcoConfig, typed_config


def numpy_look_values(tpm, mask, regions, pd, pf, spec, tau_hp, tau_lp, weighted):
    """:func:`swarmsearch.core.utility.look_values` written out (it takes a model)."""
    w = region_weights(regions, tau_hp, tau_lp, spec.rule_terms) if weighted else 1.0
    v = (pd - pf)[:, None, None] * tpm * w
    if spec.revenue == "paper":
        n_sums = 1.0
        if weighted and spec.rule_terms == "paper":
            n_sums = 1.0 + ((regions == 1) | (regions == 2))
        v = v + pf[:, None, None] * n_sums
    return np.where(mask, v, 0.0)


@pytest.mark.parametrize("revenue", ["detection", "paper"])
@pytest.mark.parametrize("rule_terms", ["weight", "paper", "none"])
@pytest.mark.parametrize("seed", [0, 1])
def test_look_tables_equal_the_numpy_expressions(revenue, rule_terms, seed):
    rng = np.random.default_rng(seed)
    c, nx, ny = 2, 7, 5
    tpm = rng.random((c, nx, ny))
    mask_raw = rng.random((c, nx, ny)) > 0.2
    mask = mask_raw & (rng.random((c, nx, ny)) > 0.2)  # a declare objective's explained cells
    regions = rng.integers(0, 4, size=(c, nx, ny)).astype(np.int8)
    pd = np.array([0.89, 0.7])
    pf = np.array([0.05, 0.1])
    carries = np.array([[True, False], [True, True], [True, False]])
    cf = carries.astype(float)
    spec = UtilitySpec(revenue=revenue, rule_terms=rule_terms)
    w_hp, w_lp, two = look_weights(spec, 1.0, 0.5)
    looks = 6.0 * np.array([1.0, 3.0, 1.0])
    val, vsum, vraw, hp, rule, vmax, vnorm = look_tables_nb(
        tpm.reshape(c, -1), mask.reshape(c, -1), mask_raw.reshape(c, -1),
        regions.reshape(c, -1), pd, pf, cf, w_hp, w_lp, two, revenue == "paper", looks,
    )
    ref = numpy_look_values(tpm, mask, regions, pd, pf, spec, 1.0, 0.5, True).reshape(c, -1)
    raw = numpy_look_values(
        tpm, mask_raw, np.zeros_like(regions), pd, pf, spec, 0.0, 0.0, False
    ).reshape(c, -1)
    np.testing.assert_array_equal(val, ref)
    np.testing.assert_array_equal(vsum, np.einsum("nk,kc->nc", cf, ref))
    np.testing.assert_array_equal(vraw, np.einsum("nk,kc->nc", cf, raw))
    layers = carries.any(axis=0)
    reg = regions.reshape(c, -1)[layers]
    np.testing.assert_array_equal(hp, (reg == 1).any(axis=0))
    np.testing.assert_array_equal(rule, ((reg == 1) | (reg == 2)).any(axis=0))
    np.testing.assert_array_equal(vmax, vsum.max(axis=1))
    np.testing.assert_array_equal(vnorm, looks * np.maximum(vsum.max(axis=1), 1e-12))
    # a hand-computed cell: class 0, hp, unmasked, weight 1 + tau_hp
    k, cell = 0, int(np.flatnonzero((regions[0].reshape(-1) == 1) & mask[0].reshape(-1))[0])
    expect = (0.89 - 0.05) * tpm[0].reshape(-1)[cell] * (2.0 if rule_terms != "none" else 1.0)
    if revenue == "paper":
        expect += 0.05 * (2.0 if rule_terms == "paper" else 1.0)
    assert val[k, cell] == pytest.approx(expect, rel=1e-15)


def test_look_tables_uncarried_layers_have_no_rule_cells():
    tpm = np.full((2, 4), 0.5)
    regions = np.array([[0, 0, 0, 0], [1, 2, 0, 0]], dtype=np.int8)
    ones = np.ones((2, 4), dtype=bool)
    cf = np.array([[1.0, 0.0]])  # the subsurface layer's regions are not carried
    out = look_tables_nb(tpm, ones, ones, regions, np.array([0.9, 0.9]), np.array([0.1, 0.1]),
                         cf, 2.0, 0.5, False, False, np.array([6.0]))
    assert not out[3].any() and not out[4].any()
    cf = np.array([[0.0, 1.0]])
    out = look_tables_nb(tpm, ones, ones, regions, np.array([0.9, 0.9]), np.array([0.1, 0.1]),
                         cf, 2.0, 0.5, False, False, np.array([6.0]))
    assert out[3].tolist() == [True, False, False, False]
    assert out[4].tolist() == [True, True, False, False]
    assert out[1][0].tolist() == pytest.approx([0.8, 0.2, 0.4, 0.4])  # 0.8·0.5·(2, 0.5, 1, 1)


@pytest.mark.parametrize("use_max", [False, True])
def test_smooth_norm_is_the_normalised_dense_smoothing(use_max):
    rng = np.random.default_rng(3)
    v = rng.random((9, 6))
    got = smooth_norm_nb(v, math.exp(-0.5 / 2.0), use_max)
    dense = smooth_value_dense(v, 0.5, 2.0, "max" if use_max else "sum")
    np.testing.assert_allclose(got, dense / dense.max(), rtol=1e-12)
    fast = smooth_value(v, 0.5, 2.0, "max" if use_max else "sum")
    np.testing.assert_array_equal(got, fast / fast.max())
    np.testing.assert_array_equal(smooth_norm_nb(np.zeros((3, 3)), 0.5, use_max), 0.0)


@pytest.mark.parametrize("share", [0.0, 0.3])
def test_blend_heuristic_is_the_numpy_expression(share):
    rng = np.random.default_rng(4)
    nx, ny = 8, 5
    vrow = rng.random(nx * ny)
    r = math.exp(-0.5 / 4.0)
    got = blend_heuristic_nb(vrow, nx, ny, r, 0.05, share)
    v = vrow / vrow.max()
    sm = smooth_value(vrow.reshape(nx, ny), 0.5, 4.0, "sum").reshape(-1)
    sm = sm / sm.max() if share > 0 else np.zeros_like(v)
    np.testing.assert_array_equal(got, 0.05 + (1.0 - share) * v + share * sm)


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(-1.0, 21.0),
    y=st.floats(-1.0, 21.0),
    ang=st.floats(0.0, 2 * math.pi),
    st_km=st.floats(0.05, 2.0),
    turn=st.sampled_from([math.pi / 8, math.pi / 4, math.pi / 2]),
)
def test_later_ok_deep_shortcut_agrees_with_the_circle_tests(x, y, ang, st_km, turn):
    """later_ok answers deep inside without the two circle tests: it must answer as they do."""
    r = st_km / (2.0 * math.sin(turn / 2.0))
    rc = st_km / (2.0 * math.tan(turn / 2.0))
    cos_r = np.array([math.cos(ang - turn), math.cos(ang), math.cos(ang + turn)])
    sin_r = np.array([math.sin(ang - turn), math.sin(ang), math.sin(ang + turn)])
    box = (0.0, 20.0, 0.0, 20.0)
    inside = 0.0 <= x <= 20.0 and 0.0 <= y <= 20.0
    exact = inside and (
        circle_inside(x, y, cos_r[2], sin_r[2], st_km, r, rc, 1.0, *box)
        or circle_inside(x, y, cos_r[0], sin_r[0], st_km, r, rc, -1.0, *box)
    )
    assert later_ok(x, y, 1, 1, cos_r, sin_r, st_km, r, rc, *box) == exact


def test_typed_config_keeps_types_apart():
    base = dict(zip(AcoConfig._fields, [1] * len(AcoConfig._fields), strict=True))
    a = typed_config(AcoConfig(**base))
    b = typed_config(AcoConfig(**{**base, "alpha": 1.5}))
    assert isinstance(a.ants, int) and isinstance(a.alpha, float) and isinstance(a.inhibit, bool)
    assert b.alpha == 1.5 and a.alpha == 1.0
    assert typed_config(AcoConfig(**base)) is a  # kept


@pytest.mark.parametrize("use_max", [False, True])
@pytest.mark.parametrize("shape", [(7, 5), (1, 4), (6, 1), (8, 9), (13, 40)])
def test_smooth_without_transposes_is_the_filter_of_the_transposed_rows(use_max, shape):
    """smooth_l1_nb runs down the columns in place of filtering the transpose's rows, and along
    y four rows' recursions interleaved (and the rest one by one): the same numbers, bit for
    bit."""
    from swarmsearch.core.utility import smooth_l1_nb, smooth_rows_nb

    v = np.random.default_rng(5).random(shape)
    along_y = smooth_rows_nb(v, 0.7, use_max)
    ref = smooth_rows_nb(np.ascontiguousarray(along_y.T), 0.7, use_max).T
    np.testing.assert_array_equal(smooth_l1_nb(v, 0.7, use_max), ref)


def _peaks_reference(g, sm, cell, radius, most):
    """The greedy peaks written plainly: every cell tested at every step."""
    nx, ny = g.shape
    cx = (np.arange(nx) + 0.5) * cell
    cy = (np.arange(ny) + 0.5) * cell
    free = np.ones((nx, ny), dtype=bool)
    top = sm.max()
    peaks, mass = [], []
    while len(peaks) < most and top > 0.0:
        cand = np.where(free, sm, -1.0)
        a, b = np.unravel_index(int(np.argmax(cand)), cand.shape)  # the first maximum
        if cand[a, b] <= 0.05 * top:
            break
        px, py = cx[a], cy[b]
        d2 = (cx[:, None] - px) * (cx[:, None] - px) + (cy[None, :] - py) * (cy[None, :] - py)
        tot = 0.0
        for aa in range(nx):  # the kernel's order of the sum
            for bb in range(ny):
                if d2[aa, bb] <= radius * radius and free[aa, bb]:
                    tot += g[aa, bb]
        free &= ~(d2 <= 4.0 * radius * radius)
        peaks.append((px, py))
        mass.append(tot)
    return np.array(peaks).reshape(-1, 2), np.array(mass)


@pytest.mark.parametrize("seed", range(6))
def test_peaks_in_bounding_boxes_equal_the_full_scans(seed):
    from swarmsearch.planners.lookahead import peaks_nb

    rng = np.random.default_rng(seed)
    nx, ny = int(rng.integers(5, 30)), int(rng.integers(5, 30))
    g = rng.random((nx, ny)) ** 4
    sm = smooth_value(g, 0.5, 1.0, "sum")
    radius = float(rng.choice([0.3, 1.0, 2.2, 3.0]))
    got = peaks_nb(g, sm, 0.5, radius, 6)
    ref = _peaks_reference(g, sm, 0.5, radius, 6)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])


def test_cluster_shares_equal_their_definition():
    from swarmsearch.planners.lookahead import cluster_shares_nb

    rng = np.random.default_rng(7)
    nx = ny = 12
    peaks = rng.random((4, 2)) * 6.0
    owner = np.array([0, 2, 2, -1, 3])
    keep = np.ones((5, nx * ny))
    wval = np.ones((5, nx * ny))
    cluster_shares_nb(owner, peaks, nx, ny, 0.5, 1.5**2, 0.3, keep, wval)
    cx = ((np.arange(nx) + 0.5) * 0.5)[:, None].repeat(ny, 1).reshape(-1)
    cy = ((np.arange(ny) + 0.5) * 0.5)[None, :].repeat(nx, 0).reshape(-1)
    inside = (cx[None] - peaks[:, :1]) ** 2 + (cy[None] - peaks[:, 1:]) ** 2 <= 1.5**2
    for i, j in enumerate(owner):
        if j < 0:
            assert (keep[i] == 1).all() and (wval[i] == 1).all()
            continue
        theirs = np.zeros(nx * ny, dtype=bool)
        for o, jo in enumerate(owner):
            if o != i and jo >= 0 and jo != j:
                theirs |= inside[jo]
        np.testing.assert_array_equal(keep[i], inside[j].astype(float))
        np.testing.assert_array_equal(wval[i], np.where(~inside[j] & theirs, 0.3, 1.0))


@pytest.mark.parametrize("stay", [-1, 0])
def test_warm_motion_is_the_table_lookup(stay):
    """The compiled warm start reads the heading tables as the NumPy expression did."""
    from swarmsearch.planners.motion import warm_motion_nb

    rng = np.random.default_rng(8)
    n, h, k, joff = 3, 5, 3, 12
    hu = np.array([-1, 0, 1]) if stay < 0 else np.array([0, -1, 1])
    acts = rng.integers(0, k, size=(n, h))
    ang = rng.random((n, 1)) + np.arange(2 * joff + 1)[None, :] * 0.3
    cos_t, sin_t = np.cos(ang), np.sin(ang)
    hid = joff + np.cumsum(hu[acts], axis=1)
    ref = np.empty((n, 2 * h))
    for i in range(n):
        ref[i, 0::2] = cos_t[i, hid[i]]
        ref[i, 1::2] = sin_t[i, hid[i]]
    if stay >= 0:
        ref[:, 0::2][acts == stay] = 0.0
        ref[:, 1::2][acts == stay] = 0.0
    np.testing.assert_array_equal(warm_motion_nb(acts, joff, hu, cos_t, sin_t, stay), ref)


def test_cluster_glue_equals_the_numpy_expressions():
    """lookahead's cluster assignment inputs, compiled, against the NumPy lines they replaced."""
    from swarmsearch.planners.lookahead import (
        carried_value_nb,
        owned_peaks_nb,
        peak_distances_nb,
        sticky_scores_nb,
    )

    rng = np.random.default_rng(9)
    val = rng.random((3, 50))
    pd = np.array([0.9, 0.8, 0.7])
    carries = np.array([[True, False, True], [True, False, False]])
    union = carries.any(axis=0)
    np.testing.assert_array_equal(carried_value_nb(val, pd, carries),
                                  (pd[union, None] * val[union]).sum(axis=0))
    xy = rng.random((4, 2)) * 10
    peaks = rng.random((5, 2)) * 10
    step = np.array([0.5, 0.5, 0.4, 0.6])
    d = peak_distances_nb(xy, peaks, step)
    np.testing.assert_array_equal(
        d, np.sqrt(((xy[:, None, :] - peaks[None, :, :]) ** 2).sum(axis=2)) / step[:, None]
    )
    score = rng.random((4, 5))
    prev = xy.copy()
    prev[2] = np.nan
    near = np.sqrt(((prev[:, None, :] - peaks[None, :, :]) ** 2).sum(axis=2))
    ref = score * np.where(near <= 3.0, 1.25, 1.0)
    sticky_scores_nb(score, prev, peaks, 3.0, 1.25)
    np.testing.assert_array_equal(score, ref)
    owner = np.array([1, -1, 4, 0])
    np.testing.assert_array_equal(
        owned_peaks_nb(owner, peaks),
        np.where(owner[:, None] >= 0, peaks[np.maximum(owner, 0)], np.nan),
    )


def test_heading_tables_by_hand_and_as_their_numpy_reference():
    """Heading 0, three turns of ±90° max, horizon 1: J = (1 + 1)·2 = 4 half-turns of 45° each
    side, so the table runs -180°..180° in 45° steps; the compiled tables equal the NumPy
    reference's bit for bit where NumPy's cos and sin are the C library's, else to an ulp."""
    from swarmsearch.core.utility.context import heading_tables, heading_tables_np

    cos_t, sin_t, joff = heading_tables(np.array([0.0]), math.pi / 2, 3, 1)
    assert joff == 4
    r = math.sqrt(0.5)
    np.testing.assert_allclose(cos_t[0], [-1, -r, 0, r, 1, r, 0, -r, -1], atol=1e-15)
    np.testing.assert_allclose(sin_t[0], [0, -r, -1, -r, 0, r, 1, r, 0], atol=1e-15)
    rng = np.random.default_rng(2)
    for _ in range(50):
        h = rng.uniform(-math.pi, math.pi, int(rng.integers(1, 7)))
        args = (h, float(rng.uniform(0.1, math.pi)), int(rng.integers(2, 10)),
                int(rng.integers(1, 12)))
        (c1, s1, j1), (c2, s2, j2) = heading_tables(*args), heading_tables_np(*args)
        assert j1 == j2 and c1.shape == c2.shape == (h.shape[0], 2 * j1 + 1)
        ang = np.arctan2(s2, c2).ravel()
        libm = (np.array_equal(np.cos(ang), [math.cos(a) for a in ang])
                and np.array_equal(np.sin(ang), [math.sin(a) for a in ang]))
        for got, want in ((c1, c2), (s1, s2)):
            if libm:
                np.testing.assert_array_equal(got, want)
            else:
                np.testing.assert_array_max_ulp(got, want, maxulp=1)
