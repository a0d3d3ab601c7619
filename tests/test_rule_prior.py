"""Eq 4's c₀(S), the rule-driven initial map, and rule selection that never masks a specific
rule (issue 9)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.config import AssociationSpec, ScenarioError, load_scenario, scenario_from_dict
from swarmsearch.core.model import SearchModel
from swarmsearch.core.rules import apply_rule, initial_rule_map, rule_regions
from swarmsearch.core.sim import Simulator
from swarmsearch.core.tpm import rule_prior
from swarmsearch.runner import run_episode

S2 = load_scenario("paper-s2")
RING = S2.association.rules[0]  # guard-ring: hp 1-2.5 km, lp < 0.75 km, mp 2.5-4 km
BG = 0.001


def _delta(nx: int, ny: int, i: int, j: int) -> np.ndarray:
    w = np.zeros((nx, ny))
    w[i, j] = 1.0
    return w


@pytest.mark.parametrize("mode", ["mass", "paper"])
@pytest.mark.parametrize("cell", [(20, 20), (1, 3), (39, 0)])
def test_point_report_is_the_rule_fired_on_a_contact(mode, cell):
    spec = S2.association.model_copy(update={"mode": mode})
    rng = np.random.default_rng(1)
    p = rng.uniform(0.0, 0.02, size=(2, 40, 40))
    centre = (np.array(cell) + 0.5) * 0.5
    codes = rule_regions(RING, centre, None, 40, 40, 0.5)
    want = apply_rule(p, RING, codes, 0.9, spec)
    got = initial_rule_map(p, RING, spec, _delta(40, 40, *cell), 0.9, 0.5)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def _hand_mass_added() -> float:
    """Subsurface mass the guard ring adds around one interior contact on a background of BG
    (mass reading, tau_hp = 1, tau_lp = 0.5, tau2 = 0.9, p_c = 0.9), counted cell by cell."""
    off = (np.arange(-10, 11) * 0.5)
    d = np.hypot(*np.meshgrid(off, off, indexing="ij"))
    hp = (d >= 1.0) & (d <= 2.5)
    lp = d <= 0.75
    mp = (d > 2.5) & (d <= 4.0)  # hp wins on the shared 2.5 km circle
    s = int(hp.sum())
    deficit = 0.9 - BG * s
    return s * (1 - BG) * deficit / s - lp.sum() * 0.5 * BG - mp.sum() * 0.1 * BG


def test_rule_prior_mass_hand_computed():
    m = SearchModel.from_scenario(S2)
    base = np.full((2, 40, 40), BG)
    report = np.array([[10.1, 9.7]])
    out = rule_prior(S2, m, base, report)
    np.testing.assert_array_equal(out[0], base[0])  # the ring acts on the submarine layer only
    added = out[1].sum() - base[1].sum()
    assert added == pytest.approx(_hand_mass_added(), rel=1e-9)
    # about 0.9 expected submarines (tau_hp * p_c) less the background the ring already held
    assert 0.8 < added < 0.9
    # spread over where the warship may be: the ring's mass-weighted centre is the report
    xy = (np.indices((40, 40)) + 0.5) * 0.5
    extra = out[1] - base[1]
    centre = (xy * extra).sum(axis=(1, 2)) / extra.sum()
    np.testing.assert_allclose(centre, report[0], atol=0.05)
    # and it is a ring: its peak lies 1-2.5 km from the report, the report's cell is lowered
    i, j = np.unravel_index(np.argmax(out[1]), out[1].shape)
    assert 0.75 <= np.hypot(*(xy[:, i, j] - report[0])) <= 2.75
    assert out[1][20, 19] < 0.8 * out[1][i, j]  # blurred by the 0.75 km report noise


@settings(max_examples=25, deadline=None)
@given(x=st.floats(8.0, 12.0), y=st.floats(8.0, 12.0), sigma=st.floats(0.1, 1.0))
def test_rule_prior_conserves_the_rule_mass_in_the_interior(x, y, sigma):
    """Averaging the rule over where the warship may be does not change how many submarines
    it asserts (away from the edges): the same total as one contact at a cell centre."""
    sc = S2.with_updates(**{"prior.surface.sigma_km": sigma})
    m = SearchModel.from_scenario(sc)
    base = np.full((2, 40, 40), BG)
    out = rule_prior(sc, m, base, np.array([[x, y]]))
    assert out[1].sum() - base[1].sum() == pytest.approx(_hand_mass_added(), rel=1e-6)
    assert out.min() >= 0 and out.max() <= 1


def test_s1_and_s2_share_worlds_and_differ_only_in_the_submarine_layer():
    s1 = load_scenario("paper-s1")
    assert s1.world_key() == S2.world_key()
    n = 40 * 40
    for ep in range(3):
        a, b = Simulator(s1, 5, ep, record=False), Simulator(S2, 5, ep, record=False)
        np.testing.assert_array_equal(a.targets.xy, b.targets.xy)
        np.testing.assert_array_equal(a.reports, b.reports)
        np.testing.assert_array_equal(a.prior[0], b.prior[0])
        # rules off: the submarine layer knows nothing of the warships
        assert np.ptp(a.prior[1]) == 0.0
        assert a.prior[1].sum() == pytest.approx(BG * n + 2 * 0.9)
        # rules on: c0(S) from the *reports*, not the truth
        m = SearchModel.from_scenario(S2)
        want = rule_prior(S2, m, np.clip(np.stack([b.prior[0], np.full((40, 40), BG)]), 0, 1),
                          b.reports)
        np.testing.assert_allclose(b.prior[1], want[1], rtol=0, atol=1e-15)
        assert b.prior[1].max() > 4 * a.prior[1].max()


def test_reports_source_keeps_the_blob_prior():
    sc = S2.with_updates(**{"prior.subsurface_source": "reports"})
    sim = Simulator(sc, 0, 0, record=False)
    assert sim.prior[1].sum() == pytest.approx(BG * 1600 + 1.8, abs=0.05)
    assert sc.world_key() != S2.world_key()


def test_rules_source_needs_reports():
    data = S2.to_dict()
    data["prior"] = {**data["prior"], "kind": "uniform"}
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(data)
    assert "prior" in str(e.value) and "subsurface_source" in str(e.value)


def test_paper_mode_initial_map_is_the_expected_literal_rule():
    spec = AssociationSpec(mode="paper", tau_hp=1.0, tau_lp=0.5, tau2=0.9)
    p = np.full((2, 40, 40), BG)
    w = np.zeros((40, 40))
    w[20, 20] = w[21, 20] = 0.5
    got = initial_rule_map(p, RING, spec, w, 0.9, 0.5)
    halves = [apply_rule(p, RING, rule_regions(RING, (np.array(c) + 0.5) * 0.5, None, 40, 40,
                                               0.5), 0.9, spec) for c in ((20, 20), (21, 20))]
    np.testing.assert_allclose(got, 0.5 * (halves[0] + halves[1]), atol=1e-12)


# --------------------------------------------------------------------------- selection in use
@pytest.mark.parametrize("planner", ["greedy", "oracle", "lawnmower", "ri-mac"])
def test_every_true_warship_contact_fires_the_guard_ring(planner):
    tot = second = 0
    for seed, ep in ((0, 0), (1, 3), (2, 5)):
        sim = run_episode(S2, planner, seed=seed, episode=ep, steps=160).sim
        fired = {(e["contact"], e["rule"]) for e in sim.rule_events}
        for k, c in enumerate(sim.contacts):
            if c.kind == "true" and c.cls == 0:
                tot += 1
                second += k > 0
                assert (k, "guard-ring") in fired, (seed, ep, k)
            if k > 0:  # every contact after the first draws the line to its predecessor
                assert (k, "line-bisector") in fired
    if planner == "oracle":
        assert tot >= 4 and second >= 2  # the case that main got wrong is exercised


# ---------------------------------------------------------------- the convolutions, bit for bit
def test_same_conv_is_scipys_fftconvolve_bit_for_bit():
    """The rule prior's convolution with kept transforms (rules._SameConv) gives SciPy's
    fftconvolve(mode="same") bits, over random grids, masks and operands."""
    from scipy.signal import fftconvolve

    from swarmsearch.core.rules import _SameConv

    rng = np.random.default_rng(0)
    for _ in range(60):
        nx, ny = (int(v) for v in rng.integers(3, 70, 2))
        k = 2 * int(rng.integers(1, 14)) + 1
        a = rng.random((nx, ny)) * (rng.random((nx, ny)) < 0.4)
        m = rng.random((k, k)) < 0.5
        plan = _SameConv((nx, ny), k)
        got = plan.conv(plan.fft(a), plan.mask_fft(m))
        np.testing.assert_array_equal(got, fftconvolve(a, m.astype(float), mode="same"))
        np.testing.assert_array_equal(plan.conv(plan.fft(a), plan.mask_fft(m)), got)  # kept
        # a stack of operands in one call: the same bits as one call each
        b = rng.random((3, nx, ny))
        many = plan.conv(plan.fft(np.stack([a, *b])), plan.mask_fft(m))
        for x, y in zip(many, [a, *b], strict=True):
            np.testing.assert_array_equal(x, fftconvolve(y, m.astype(float), mode="same"))
        np.testing.assert_array_equal(plan.ones_conv(m),
                                      fftconvolve(np.ones((nx, ny)), m.astype(float), "same"))


class _ScipyConv:
    """initial_rule_map's convolutions by scipy.signal.fftconvolve itself (the reference), one
    operand at a time: a stack [n, nx, ny] is convolved slice by slice."""

    def __init__(self, shape, k):
        self.shape = shape

    def fft(self, a):
        return np.asarray(a, dtype=float)

    def mask_fft(self, mask):
        return np.asarray(mask, dtype=float)

    def conv(self, a, m):
        from scipy.signal import fftconvolve

        if a.ndim == 2:
            return fftconvolve(a, m, mode="same")
        return np.stack([fftconvolve(x, y, mode="same") for x, y in zip(a, m, strict=True)])

    def ones_conv(self, mask):
        return self.conv(np.ones(self.shape), self.mask_fft(mask))


@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "paper-s3"])
def test_every_scenarios_prior_equals_the_one_scipys_fftconvolve_gives(name, monkeypatch):
    from swarmsearch.config import load_scenario
    from swarmsearch.core import rules
    from swarmsearch.core.sim import Simulator

    sc = load_scenario(name)
    fast = [Simulator(sc, 7, e, record=False).prior for e in range(3)]
    monkeypatch.setattr(rules, "_SameConv", _ScipyConv)
    for e, p in enumerate(fast):
        np.testing.assert_array_equal(p, Simulator(sc, 7, e, record=False).prior)
