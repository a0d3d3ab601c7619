"""Every equation of Sections 2.2-2.4 pinned against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmsearch.config import AssociationSpec, RuleSpec, load_scenario, scenario_from_dict
from swarmsearch.core import kinematics as kin
from swarmsearch.core.model import SearchModel
from swarmsearch.core.rules import (
    Contact,
    apply_rule,
    merge_codes,
    rule_regions,
    select_rules,
)
from swarmsearch.core.sensing import bayes_update, cell_of, footprints
from swarmsearch.core.tpm import diffusion_rate, gaussian_blob, predict_diffusion, predict_paper

from .conftest import small_dict

PD, PF = np.array([0.89, 0.89]), np.array([0.05, 0.05])


def one(v: float) -> np.ndarray:
    return np.full((2, 1, 1), v)


def test_eq7_detection():
    # p = 0.2: 0.89*0.2 / (0.05*0.8 + 0.89*0.2) = 0.178 / 0.218
    out = bayes_update(one(0.2), one(1).astype(int), one(0).astype(int), PD, PF)
    assert out[0, 0, 0] == pytest.approx(0.178 / 0.218, rel=1e-12)


def test_eq11_no_detection():
    # p = 0.2: 0.11*0.2 / (0.95*0.8 + 0.11*0.2) = 0.022 / 0.782
    out = bayes_update(one(0.2), one(0).astype(int), one(1).astype(int), PD, PF)
    assert out[0, 0, 0] == pytest.approx(0.022 / 0.782, rel=1e-12)


def test_two_readings_multiply_likelihood_ratios():
    # one detection and one miss in a step = eq 7 then eq 11 (order irrelevant)
    p = one(0.3)
    both = bayes_update(p, one(1).astype(int), one(1).astype(int), PD, PF)
    z = np.zeros_like(p, dtype=int)
    seq = bayes_update(bayes_update(p, z + 1, z, PD, PF), z, z + 1, PD, PF)
    assert both[0, 0, 0] == pytest.approx(seq[0, 0, 0], rel=1e-12)
    odds = 0.3 / 0.7 * (0.89 / 0.05) * (0.11 / 0.95)
    assert both[0, 0, 0] == pytest.approx(odds / (1 + odds), rel=1e-12)


def test_bayes_unsensed_unchanged_and_extremes():
    p = np.array([[[0.0, 1.0, 0.4]], [[0.5, 0.5, 0.5]]])
    z = np.zeros_like(p, dtype=int)
    assert np.array_equal(bayes_update(p, z, z, PD, PF), p)
    out = bayes_update(p, z + 3, z + 2, PD, PF)
    assert out[0, 0, 0] == 0.0 and out[0, 0, 1] == 1.0


def test_eq6_tau1_decay_only_unsensed():
    p = np.full((2, 2, 2), 0.5)
    sensed = np.zeros((2, 2, 2), dtype=bool)
    sensed[0, 1, 1] = True
    out = predict_paper(p, sensed, 0.9)
    assert (
        out[0, 1, 1] == 0.5
        and out[0, 0, 0] == pytest.approx(0.45)
        and out[1, 1, 1] == pytest.approx(0.45)
    )


def test_diffusion_rate_and_mass():
    # 3 km/h for 18 s is 0.015 km = 0.03 cells; leaving share = 4/pi * 0.03
    assert diffusion_rate(3.0, 18.0, 0.5) == pytest.approx(4 / math.pi * 0.03)
    p = np.zeros((2, 5, 5))
    p[0, 2, 2] = 1.0
    p[1, 0, 0] = 0.8
    q = 0.2
    out = predict_diffusion(p, q)
    assert out[0, 2, 2] == pytest.approx(0.8) and out[0, 1, 2] == pytest.approx(0.05)
    assert out.sum(axis=(1, 2)) == pytest.approx(p.sum(axis=(1, 2)))  # the edge reflects
    assert out[1, 0, 0] == pytest.approx(0.8 * (1 - q) + 0.25 * q * 0.8 * 2)


def test_eq15_kinematics_step():
    xy, h = kin.step_pose(
        np.array([[1.0, 2.0]]), np.array([0.0]), np.array([math.pi / 4]), np.array([0.5])
    )
    assert xy[0] == pytest.approx(
        [1 + 0.5 * math.cos(math.pi / 4), 2 + 0.5 * math.sin(math.pi / 4)]
    )
    assert h[0] == pytest.approx(math.pi / 4)
    _, h2 = kin.step_pose(
        np.array([[0.0, 0.0]]), np.array([math.pi]), np.array([math.pi / 4]), np.array([0.5])
    )
    assert h2[0] == pytest.approx(-3 * math.pi / 4)  # wrapped to (-pi, pi]


def test_paper_dt_and_turns():
    m = SearchModel.from_scenario(load_scenario("paper-s1"))
    assert m.dt_s == pytest.approx(18.0)  # 0.5 km at 100 km/h
    assert m.step_km == pytest.approx([0.5] * 4)
    assert np.degrees(m.turns) == pytest.approx([-45.0, 0.0, 45.0])
    assert m.airspace == (-1.0, 21.0, -1.0, 21.0)


def test_safe_and_feasible():
    box = (-1.0, 21.0, -1.0, 21.0)
    # heading straight out at the margin's edge: no full circle fits
    assert not kin.safe(np.array([[-0.9, 10.0]]), np.array([math.pi]), 0.5, math.pi / 4, box)[0]
    # Table 2's UAV 3: at (0, 0.7) heading west, it can still circle inside the margin
    assert kin.safe(np.array([[0.0, 0.7]]), np.array([math.pi]), 0.5, math.pi / 4, box)[0]
    feas = kin.feasible_mask(
        np.array([[0.0, 0.7]]),
        np.array([math.pi]),
        np.array([0.5]),
        np.radians([-45.0, 0.0, 45.0]),
        math.pi / 4,
        box,
    )
    assert feas.any()


def test_eq16_swath_width():
    d = small_dict()
    d["fleet"]["footprint"] = {"kind": "swath", "alpha_deg": 60.0, "gamma_deg": 30.0}
    d["uavs"][0]["altitude_km"] = 1.0
    sc = scenario_from_dict(d)
    m = SearchModel.from_scenario(sc)
    expect = 2 * 1.0 * math.tan(math.radians(30)) / math.sin(math.radians(60))
    assert m.swath_km[0] == pytest.approx(expect)  # 1.3333 km
    # flying east along the middle of a row: cells across the track within d/2 = 0.667 km
    cells = footprints(
        m, np.array([[3.25, 3.25], [3.25, 3.25]]), np.array([0.0, 0.0]), np.array([True, True])
    )[0]
    got = {tuple(c) for c in cells if c[0] >= 0}
    assert got == {(6, 5), (6, 6), (6, 7)}  # centres at 0.0 and ±0.5 km across, same column


def test_cell_of():
    assert cell_of(np.array([[0.0, 0.49], [19.99, 0.5], [-0.1, 3.0]]), 0.5, 40, 40).tolist() == [
        [0, 0],
        [39, 1],
        [-1, -1],
    ]


def test_member_cells_floor_and_clip_to_the_grid():
    """A member's cell is floor(xy / cell), clipped into the grid: on a 40 × 40 grid of 0.5 km,
    (7.2, 5.0) is cell (14, 10), (20.0, 19.99) on the far edge (40 → 39, 39), and a position a
    hair outside the near edge clips to 0 (the targets never leave the area; the clip guards
    the edge)."""
    from types import SimpleNamespace

    from swarmsearch.core.targets import member_cells

    ts = SimpleNamespace(xy=np.array([[7.2, 5.0], [20.0, 19.99], [-1e-9, 0.26]]))
    ij = member_cells(ts, 0.5, 40, 40)
    assert ij.dtype == np.int64 and ij.tolist() == [[14, 10], [39, 39], [0, 0]]
    assert member_cells(ts, 0.5, 10, 50).tolist() == [[9, 10], [9, 39], [0, 0]]


def test_gaussian_blob_mass():
    m = SearchModel.from_scenario(load_scenario("paper-s1"))
    b = gaussian_blob(m, np.array([10.0, 10.0]), 0.9, 1.0)
    assert b.sum() == pytest.approx(0.9, rel=1e-6)
    assert b[19, 19] == pytest.approx(b[20, 20])  # symmetric around a cell corner


# --------------------------------------------------------------------------- rules (eq 8-10)
RING = RuleSpec.model_validate(
    {
        "name": "ring",
        "trigger": ["surface"],
        "regions": [
            {
                "kind": "hp",
                "layer": "subsurface",
                "shape": "ring",
                "inner_km": 0.6,
                "outer_km": 1.1,
            },
            {"kind": "lp", "layer": "subsurface", "shape": "disk", "outer_km": 0.4},
            {
                "kind": "mp",
                "layer": "subsurface",
                "shape": "ring",
                "inner_km": 1.2,
                "outer_km": 1.6,
            },
        ],
    }
)


def _ring_codes():
    # 7 x 7 grid of 0.5 km cells, contact at the centre cell (3, 3) = (1.75, 1.75) km
    return rule_regions(RING, np.array([1.75, 1.75]), None, 7, 7, 0.5)


def test_ring_regions():
    codes = _ring_codes()
    assert codes[0].max() == 0  # surface layer untouched
    sub = codes[1]
    assert sub[3, 3] == 2  # lp: the contact's own cell (distance 0)
    assert sub[3, 4] == sub[4, 3] == sub[2, 3] == 0  # 0.5 km: between lp and hp
    assert sub[3, 5] == 1 and sub[4, 4] == 1  # 1.0 km and 0.707 km: hp
    assert sub[3, 6] == 3  # 1.5 km: mp
    assert (sub == 1).sum() == 8  # the 4 diagonal (0.707) and 4 axial (1.0) neighbours


def test_eq8_10_paper_literal():
    spec = AssociationSpec(mode="paper", tau_hp=0.8, tau_lp=0.2, tau2=0.5)
    p = np.full((2, 7, 7), 0.1)
    out = apply_rule(p, RING, _ring_codes(), 0.95, spec)
    assert out[1, 3, 5] == pytest.approx(0.8 * 0.95)  # eq 8: (1/s) sum tau_hp p_c = tau_hp p_c
    assert out[1, 3, 3] == pytest.approx(0.2 * 0.95)  # eq 9
    assert out[1, 3, 6] == pytest.approx(0.5 * 0.95)  # eq 10
    assert out[1, 3, 4] == 0.1 and np.array_equal(out[0], p[0])


def test_eq8_10_mass_reading():
    spec = AssociationSpec(mode="mass", tau_hp=1.0, tau_lp=0.5, tau2=0.9)
    p = np.full((2, 7, 7), 0.05)
    out = apply_rule(p, RING, _ring_codes(), 0.96, spec)
    # hp: 8 cells already hold 0.4 targets; topped up to 0.96: deficit 0.56 over 8 cells
    assert out[1, 3, 5] == pytest.approx(0.05 + 0.95 * 0.56 / 8)
    assert out[1, 3, 3] == pytest.approx(0.025)  # lp: tau_lp * p
    assert out[1, 3, 6] == pytest.approx(0.045)  # mp: tau2 * p
    # a region that already holds the asserted mass is left as it is
    full = np.full((2, 7, 7), 0.2)
    assert apply_rule(full, RING, _ring_codes(), 0.96, spec)[1, 3, 5] == pytest.approx(0.2)


def test_segment_and_bisector():
    rule = RuleSpec.model_validate(
        {
            "name": "lb",
            "trigger": ["any", "any"],
            "regions": [
                {"kind": "hp", "layer": "both", "shape": "segment", "width_km": 0.5},
                {"kind": "hp", "layer": "both", "shape": "bisector", "width_km": 0.5},
            ],
        }
    )
    # contacts at cell centres (1, 3) and (5, 3) of a 7 x 7 grid: segment along row 3
    codes = rule_regions(rule, np.array([2.75, 1.75]), np.array([0.75, 1.75]), 7, 7, 0.5)
    hp = codes[0] == 1
    assert all(hp[m, 3] for m in range(1, 6)) and not hp[0, 3] and not hp[6, 3]
    assert all(hp[3, n] for n in range(1, 6))  # bisector: column 3, half-length 1 km
    assert not hp[3, 0] and not hp[2, 2]
    assert np.array_equal(codes[0], codes[1])


def _c(cls, step):
    return Contact(cls, (0, 0), (0.25, 0.25), step, 0.95, -1, "false")


def test_eq3_selection_never_masks_a_specific_rule():
    sc = load_scenario("paper-s2")
    rules = sc.association.rules  # 0 guard-ring (surface), 1 line-bisector (any, any; prio 2)
    a = _c(0, 1)
    assert select_rules(rules, [a], a) == [(0, None)]  # first contact: guard ring alone
    b = _c(0, 2)
    # a second warship: its guard ring AND the line to the first, the higher priority last
    assert select_rules(rules, [a, b], b) == [(0, None), (1, a)]
    s = _c(1, 3)
    assert select_rules(rules, [a, b, s], s) == [(1, b)]  # a submarine: the line only
    assert select_rules(rules[:1], [a, s], s) == []  # ... and never the ring


def test_eq3_one_hot_per_arity_specific_first():
    base = {"regions": [{"kind": "hp", "layer": "subsurface", "shape": "disk"}]}
    generic = RuleSpec.model_validate({**base, "name": "g", "trigger": ["any"], "priority": 9})
    specific = RuleSpec.model_validate({**base, "name": "s", "trigger": ["surface"]})
    other = RuleSpec.model_validate({**base, "name": "o", "trigger": ["surface"], "priority": 1})
    a = _c(0, 1)
    assert select_rules((generic, specific), [a], a) == [(1, None)]  # specificity beats priority
    assert select_rules((generic, specific, other), [a], a) == [(2, None)]  # then priority
    assert select_rules((specific, RuleSpec.model_validate({**base, "name": "t",
                                                            "trigger": ["surface"]})),
                        [a], a) == [(0, None)]  # then the first listed
    assert select_rules((generic, specific), [_c(1, 1)], _c(1, 1)) == [(0, None)]


def test_merge_codes_precedence():
    a = np.array([0, 1, 2, 3, 3, 0], dtype=np.int8)
    b = np.array([2, 3, 3, 1, 0, 0], dtype=np.int8)
    assert merge_codes(a, b).tolist() == [2, 1, 2, 1, 3, 0]


def test_sparse_bayes_matches_dense():
    from swarmsearch.core.sensing import bayes_update_sparse, reading_counts

    rng = np.random.default_rng(3)
    p = rng.random((2, 6, 6))
    cells = rng.integers(0, 6, size=(5, 3, 2))
    cells[1, 2] = -1
    readings = rng.integers(-1, 2, size=(5, 3, 2)).astype(np.int8)
    readings[1, 2] = -1
    cells[0, 0] = cells[2, 1]  # two readings of one cell
    det, miss = reading_counts(cells, readings, 6, 6)
    np.testing.assert_allclose(
        bayes_update_sparse(p, cells, readings, PD, PF), bayes_update(p, det, miss, PD, PF),
        rtol=1e-13, atol=0,
    )
