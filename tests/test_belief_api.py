"""BeliefMap on a peer's world (issue 26): a known drift, a known target count and "found"
removal, priors above one per cell, and look-ahead without mutation; by hand and as properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarmsearch import BeliefMap
from swarmsearch.core.tpm import drift_cells, shift_drift, spread_excess


def _dot(nx=9, ny=9, m=4, n=4, v=1.0):
    p = np.zeros((nx, ny))
    p[m, n] = v
    return p


# ---------------------------------------------------------------- known drift
def test_drift_of_one_kmh_over_an_hour_moves_a_blob_two_half_km_cells_east():
    p = np.zeros((9, 9))
    p[2:5, 3:6] = [[0.1, 0.2, 0.1], [0.2, 0.4, 0.2], [0.1, 0.2, 0.1]]
    b = BeliefMap(p, prediction="none", dt_s=3600.0, cell_km=0.5)  # dt_s on its own
    b.predict(drift_kmh=(1.0, 0.0))
    want = np.zeros((9, 9))
    want[4:7, 3:6] = p[2:5, 3:6]  # 1 km/h x 1 h / 0.5 km = 2 cells along x (axis 0, east)
    np.testing.assert_array_equal(b.map, want)
    assert drift_cells(1.0, 0.0, 3600.0, 0.5) == (2.0, 0.0)


def test_sub_cell_drift_is_linear_interpolation_by_hand():
    b = BeliefMap(_dot(), prediction="none", dt_s=3600.0, cell_km=0.5)
    b.predict(drift_kmh=(0.35, -0.6))  # 0.7 cells east, 1.2 cells south
    m = b.map
    # x: 0.3 stays on column 4, 0.7 to 5; y: whole cell to 3, then 0.2 of that on to 2
    assert m[4, 3] == pytest.approx(0.3 * 0.8)
    assert m[5, 3] == pytest.approx(0.7 * 0.8)
    assert m[4, 2] == pytest.approx(0.3 * 0.2)
    assert m[5, 2] == pytest.approx(0.7 * 0.2)
    assert m.sum() == pytest.approx(1.0)
    assert np.count_nonzero(m) == 4


def test_drift_against_the_edge_keeps_the_targets_on_the_map():
    p = np.zeros((4, 3))
    p[2, 1], p[3, 1] = 0.6, 0.7
    b = BeliefMap(p, prediction="none", dt_s=3600.0, cell_km=1.0)
    b.predict(drift_kmh=(1.0, 0.0))  # one cell east: both land on the edge column, 1.3 > 1
    m = b.map
    assert m.sum() == pytest.approx(1.3)
    assert m.max() <= 1.0
    assert m[3, 1] == 1.0
    # the 0.3 over goes to the ring around (3, 1): (2, 0), (2, 1), (2, 2), (3, 0), (3, 2)
    np.testing.assert_allclose([m[2, 0], m[2, 1], m[2, 2], m[3, 0], m[3, 2]], 0.06)


@settings(max_examples=60, deadline=None)
@given(
    p=arrays(np.float64, (2, 7, 5), elements=st.floats(0.0, 1.0)),
    sx=st.floats(-9.0, 9.0), sy=st.floats(-9.0, 9.0),
)
def test_shift_drift_conserves_the_total_and_stays_non_negative(p, sx, sy):
    out = shift_drift(p, sx, sy)
    np.testing.assert_allclose(out.sum(axis=(1, 2)), p.sum(axis=(1, 2)), rtol=1e-12, atol=1e-12)
    assert (out >= 0).all()


@settings(max_examples=40, deadline=None)
@given(m=st.integers(3, 8), n=st.integers(3, 8), sx=st.floats(-2.5, 2.5),
       sy=st.floats(-2.5, 2.5))
def test_shift_drift_moves_the_centroid_by_the_drift_away_from_the_edge(m, n, sx, sy):
    p = np.zeros((1, 12, 12))
    p[0, m, n] = 1.0
    out = shift_drift(p, sx, sy)[0]
    ii, jj = np.meshgrid(np.arange(12), np.arange(12), indexing="ij")
    assert (out * ii).sum() == pytest.approx(m + sx)
    assert (out * jj).sum() == pytest.approx(n + sy)


def test_drift_combines_with_diffusion_by_hand():
    b = BeliefMap(_dot(), prediction="diffusion", diffusion=0.2, dt_s=1800.0, cell_km=0.5)
    b.predict(drift_kmh=(0.0, 2.0))  # diffuse, then 2 cells north
    m = b.map
    assert m[4, 6] == pytest.approx(0.8)
    for c in ((3, 6), (5, 6), (4, 5), (4, 7)):
        assert m[c] == pytest.approx(0.05)
    assert m.sum() == pytest.approx(1.0)


def test_drift_combines_with_headings_and_paper():
    p = np.zeros((21, 21))
    p[10, 10] = 0.5
    b = BeliefMap(p, prediction="headings", target_speed_kmh=0.5, dt_s=3600.0, cell_km=1.0,
                  drift_kmh=(2.0, -1.0))
    b.predict().predict()
    m = b.map
    ii, jj = np.meshgrid(np.arange(21), np.arange(21), indexing="ij")
    assert m.sum() == pytest.approx(0.5)  # the headings spread symmetrically: the mean drifts
    assert (m * ii).sum() / m.sum() == pytest.approx(10 + 4.0)
    assert (m * jj).sum() / m.sum() == pytest.approx(10 - 2.0)
    q = BeliefMap(_dot(v=0.5), prediction="paper", tau1=0.9, dt_s=3600.0, cell_km=0.5)
    q.predict(drift_kmh=(0.5, 0.0))  # eq 6 decay (unsensed), then one cell east
    assert q.map[5, 4] == pytest.approx(0.45)


def test_a_per_step_drift_array_and_callable():
    b = BeliefMap(_dot(), prediction="none", dt_s=3600.0, cell_km=1.0,
                  drift_kmh=[[1.0, 0.0], [0.0, 2.0]])
    b.predict()
    assert b.map[5, 4] == 1.0
    b.predict()
    assert b.map[5, 6] == 1.0
    with pytest.raises(ValueError, match="drift_kmh holds 2 steps; this is prediction 2"):
        b.predict()
    seen = []

    def current(step):
        seen.append(step)
        return (-1.0, 0.0) if step % 2 else (1.0, 1.0)

    c = BeliefMap(_dot(), prediction="none", dt_s=3600.0, cell_km=1.0, drift_kmh=current)
    c.predict().predict().predict()
    assert seen == [0, 1, 2]
    assert c.map[5, 6] == 1.0  # (4, 4) + (1, 1) + (-1, 0) + (1, 1)
    c.predict(drift_kmh=(0.0, -1.0))  # the call's own drift overrides the callable
    assert c.map[5, 5] == 1.0 and seen == [0, 1, 2]


def test_drift_and_step_arguments_refused_with_their_names():
    with pytest.raises(ValueError, match="drift_kmh needs dt_s"):
        BeliefMap(_dot(), drift_kmh=(1.0, 0.0))
    with pytest.raises(ValueError, match="drift_kmh needs dt_s"):
        BeliefMap(_dot()).predict(drift_kmh=(1.0, 0.0))
    with pytest.raises(ValueError, match=r"drift_kmh must be \(vx, vy\)"):
        BeliefMap(_dot(), dt_s=10.0, drift_kmh=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match=r"drift_kmh\(0\) must be"):
        BeliefMap(_dot(), dt_s=10.0, drift_kmh=lambda s: "east").predict()
    with pytest.raises(ValueError, match="target_speed_kmh needs dt_s"):
        BeliefMap(_dot(), target_speed_kmh=10.0)
    with pytest.raises(ValueError, match="dt_s must be a number >= 0"):
        BeliefMap(_dot(), dt_s=float("nan"))
    b = BeliefMap(_dot(), dt_s=60.0)  # dt_s alone: no diffusion share derived
    assert b.diffusion == 0.0


# ---------------------------------------------------------------- priors above one per cell
def test_spread_excess_by_hand():
    p = _dot(5, 5, 2, 2, 2.5)
    out = spread_excess(p)
    assert out[2, 2] == 1.0
    ring = np.ones((5, 5), bool)
    ring[2, 2] = False
    ring[0, :] = ring[4, :] = ring[:, 0] = ring[:, 4] = False
    np.testing.assert_allclose(out[ring], 1.5 / 8)  # ring 1 has room 8: 0.1875 each
    assert out.sum() == pytest.approx(2.5)
    corner = spread_excess(_dot(5, 5, 0, 0, 10.0))  # ring 1 (3 cells) full, 6 to ring 2 (5)
    assert corner[:2, :2].min() == 1.0
    np.testing.assert_allclose(corner[:3, :3][corner[:3, :3] < 1], 6.0 / 5)


def test_spread_excess_fills_by_room():
    p = np.zeros((3, 3))
    p[1, 1], p[0, 0] = 1.4, 0.6  # ring 1 of (1, 1): room 0.4 at (0, 0), 1 elsewhere (7 cells)
    out = spread_excess(p)
    assert out[0, 0] == pytest.approx(0.6 + 0.4 * 0.4 / 7.4)
    assert out[2, 2] == pytest.approx(0.4 * 1.0 / 7.4)


@settings(max_examples=60, deadline=None)
@given(p=arrays(np.float64, (6, 5), elements=st.floats(0.0, 3.0)))
def test_spread_excess_conserves_and_caps(p):
    if p.sum() > 30:
        with pytest.raises(ValueError, match="expected targets on 30 cells"):
            spread_excess(p)
        return
    out = spread_excess(p)
    assert out.max() <= 1.0 and out.min() >= 0.0
    assert out.sum() == pytest.approx(p.sum(), rel=1e-9, abs=1e-9)
    assert (out >= np.minimum(p, 1.0) - 1e-12).all()  # a cell only gains, up to 1


def test_a_prior_above_one_is_refused_unless_spread_is_asked_for():
    p = _dot(5, 5, 2, 3, 2.5)
    with pytest.raises(ValueError, match=r"prior\[2, 3\] = 2.5 is above 1.*above_one='spread'"):
        BeliefMap(p)
    b = BeliefMap(p, above_one="spread")
    np.testing.assert_array_equal(b.map, spread_excess(p))
    with pytest.raises(ValueError, match="above_one must be one of refuse, spread"):
        BeliefMap(p, above_one="clip")


# ---------------------------------------------------------------- a known count
def test_set_expected_count_scales_and_spreads():
    p = np.zeros((5, 5))
    p[2, 2], p[0, 0] = 0.5, 0.25  # sums to 0.75
    b = BeliefMap(p, pd=0.9, pf=0.0, prediction="none")
    b.set_expected_count(2)
    m = b.map
    assert m[0, 0] == pytest.approx(2 / 3)  # 0.25 x 2 / 0.75
    assert m[2, 2] == 1.0  # 0.5 x 8/3 = 1.333: the 1/3 over goes to ring 1 (8 cells, room 1)
    assert m[1, 1] == pytest.approx((1 / 3) / 8)
    assert m.sum() == pytest.approx(2.0)
    assert b.expected_count.tolist() == [2.0]
    with pytest.raises(ValueError, match="n = 26 targets do not fit on the 5 x 5 map"):
        b.set_expected_count(26)
    with pytest.raises(ValueError, match="n must be a number >= 0"):
        b.set_expected_count(-1)


def test_remove_target_with_a_known_count_by_hand():
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1], p[2, 2], p[3, 3] = 0.2, 0.3, 0.5, 1.0
    b = BeliefMap(p, pd=0.9, pf=0.0, prediction="none").set_expected_count(2)
    b.remove_target((3, 3))
    m = b.map
    assert m[3, 3] == 0.0
    # one target left in the other cells (0.2 : 0.3 : 0.5): scaled to sum 1
    assert (m[0, 0], m[1, 1], m[2, 2]) == pytest.approx((0.2, 0.3, 0.5))
    assert b.expected_count[0] == 1.0
    b.remove_target(xy=(1.2, 1.7), cls=0)  # cell (2, 3) km-wise with cell_km 0.5
    assert b.expected_count[0] == 0.0 and b.map.sum() == 0.0


def test_remove_target_renormalises_to_the_targets_left():
    p = np.full((2, 2), 0.5)  # 2 expected targets
    b = BeliefMap(p, pd=0.9, pf=0.0, prediction="none").set_expected_count(2)
    b.update([[0, 0]], [1])  # pf = 0: a detection confirms the cell, p = 1
    assert b.map[0, 0] == 1.0
    # the count holds: the unread cells (1.5) were scaled to the 1 target not at (0, 0)
    assert b.map[0, 1] == pytest.approx(1 / 3) and b.map.sum() == pytest.approx(2.0)
    b.remove_target([0, 0])
    assert b.map[0, 0] == 0.0
    np.testing.assert_allclose(b.map.ravel()[1:], 1 / 3)  # one target left, equally likely
    free = BeliefMap(p, pd=0.9, pf=0.0, prediction="none")  # no count: only the cell changes
    free.remove_target([1, 1])
    np.testing.assert_array_equal(free.map, [[0.5, 0.5], [0.5, 0.0]])


@settings(max_examples=80, deadline=None)
@given(
    w=arrays(np.float64, (9,), elements=st.floats(0.01, 1.0)),
    a=st.integers(0, 8), det=st.integers(0, 1),
    pd=st.floats(0.3, 1.0), pf=st.floats(0.0, 0.25),
)
def test_a_count_of_one_makes_the_update_single_target_bayes(w, a, det, pd, pf):
    """With set_expected_count(1) one reading is Bayes' rule over "the target is at cell i"."""
    w = w / w.sum()
    b = BeliefMap(w.reshape(3, 3), pd=pd, pf=pf, prediction="none").set_expected_count(1)
    b.update([divmod(a, 3)], [det])
    like = np.full(9, pf if det else 1 - pf)
    like[a] = pd if det else 1 - pd
    post = w * like / (w * like).sum()
    np.testing.assert_allclose(b.map.ravel(), post, rtol=1e-9, atol=1e-12)


def test_count_arguments_refused_with_their_names():
    b = BeliefMap(np.full((2, 3, 3), 0.1))
    with pytest.raises(ValueError, match="the map has 2 layers: give cls="):
        b.set_expected_count(1)
    with pytest.raises(ValueError, match="cls must be a layer index 0..1"):
        b.remove_target((0, 0), cls=2)
    with pytest.raises(ValueError, match="needs the cell"):
        b.remove_target()
    with pytest.raises(ValueError, match="off the map"):
        b.remove_target(xy=(9.0, 0.2))
    with pytest.raises(ValueError, match="is empty"):
        BeliefMap(np.zeros((3, 3))).set_expected_count(1)
    b.set_expected_count(1, cls=1).set_expected_count(None, cls=1)
    assert np.isnan(b.expected_count).all()


# ---------------------------------------------------------------- look-ahead without mutation
def test_copy_and_predicted_leave_the_belief_unchanged():
    p = np.zeros((15, 15))
    p[5:8, 5:8] = 0.3
    b = BeliefMap(p, prediction="headings", target_speed_kmh=1.0, dt_s=1800.0, cell_km=0.5,
                  drift_kmh=[[1.0, 0.0]] * 5)
    b.update([[6, 6]], [0]).set_expected_count(2.0)
    before, shares, steps = b.layers.copy(), b._headings.copy(), b.steps
    ahead = b.predicted(steps=3)
    np.testing.assert_array_equal(b.layers, before)
    np.testing.assert_array_equal(b._headings, shares)
    assert b.steps == steps
    c = b.copy()
    c.predict().predict().predict()
    np.testing.assert_array_equal(ahead, c.map)  # the same three steps, on the copy
    np.testing.assert_array_equal(b.layers, before)
    c.update([[7, 7]], [1]).remove_target((7, 7))
    np.testing.assert_array_equal(b.layers, before)
    assert b.expected_count[0] == 2.0 and c.expected_count[0] == 1.0
    np.testing.assert_array_equal(b.predicted(steps=0), b.map)
    b.predict().predict().predict()
    np.testing.assert_array_equal(b.map, ahead)  # predicting for real gives the look-ahead
    with pytest.raises(ValueError, match="steps must be an integer >= 0"):
        b.predicted(steps=-1)
