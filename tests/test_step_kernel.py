"""The compiled simulator step against the NumPy reference step, and its random numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.config import builtin_names, load_scenario
from swarmsearch.core.counter_rng import sensor_uniform, sensor_uniforms_np
from swarmsearch.core.model import SearchModel, compact_footprint_capacity
from swarmsearch.core.sensing import footprints, likelihood_powers
from swarmsearch.core.sim import Simulator
from swarmsearch.rng import counter_key
from swarmsearch.runner import run_episode

REC = ("uav_xy", "uav_heading", "uav_alive", "target_xy", "sensed", "reading", "action",
       "rule_update", "rule_id", "regions")
COUNTS = ("false_contacts", "duplicate_contacts", "steps_in_threat", "uavs_lost",
          "separation_violations", "comm_violations", "airspace_violations", "t")


def assert_same_episode(a: Simulator, b: Simulator) -> None:
    """Two simulators ran the same episode: trajectories, readings, maps, contacts, counts.

    The maps are compared exactly: both steps perform the same floating-point operations in
    the same order (docs/performance.md, "The compiled step")."""
    for k in REC:
        np.testing.assert_array_equal(a.rec[k], b.rec[k], err_msg=k)
    np.testing.assert_array_equal(a.rec["tpm"], b.rec["tpm"])
    np.testing.assert_array_equal(a.rec["tpm_predicted"], b.rec["tpm_predicted"])
    assert a.contacts == b.contacts
    assert a.rule_events == b.rule_events
    for k in COUNTS:
        assert getattr(a, k) == getattr(b, k), k
    assert a.min_separation == b.min_separation
    np.testing.assert_array_equal(a.path_km, b.path_km)
    for k in ("first_found", "first_detected", "found_series", "detected_series",
              "false_series", "search_mask"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


@pytest.mark.parametrize("planner", ["greedy", "random", "lawnmower", "oracle"])
@pytest.mark.parametrize("name", builtin_names())
def test_compiled_step_equals_reference(name, planner):
    sc = load_scenario(name)
    steps = 120 if name.startswith("paper-s3") else 200
    a = run_episode(sc, planner, seed=7, episode=1, steps=steps, backend="numba").sim
    b = run_episode(sc, planner, seed=7, episode=1, steps=steps, backend="numpy").sim
    assert_same_episode(a, b)


@pytest.mark.parametrize("planner", ["ri-mac", "pso"])
def test_compiled_step_equals_reference_swarm(planner):
    sc = load_scenario("paper-s2")
    a = run_episode(sc, planner, seed=2, steps=60, backend="numba").sim
    b = run_episode(sc, planner, seed=2, steps=60, backend="numpy").sim
    assert_same_episode(a, b)


def test_compiled_step_equals_reference_variants():
    """Paper prediction (eq 6), a swath footprint, threats that down UAVs, a tight separation,
    a 6-UAV fleet moved by random actions (infeasible ones repaired)."""
    variants = [
        {"tpm.prediction": "paper", "tpm.tau1": 0.98,
         "fleet.footprint": {"kind": "swath", "alpha_deg": 70.0, "gamma_deg": 25.0}},
        {"threats.loss_prob": 0.5, "threats.radius_km": 3.0, "fleet.min_separation_km": 2.0},
        {"tpm.diffusion_speed_kmh": 0.0, "threats.enabled": False},
        {"tpm.confirm_threshold": 0.2},  # false and duplicate contacts, many rule firings
        {"tpm.prediction": "diffusion", "tpm.update": "independent"},  # before issue 8's belief
        # fast targets (several substeps), a wide exclusion block, 5 headings
        {"tpm.diffusion_speed_kmh": 150.0, "tpm.exclusion_cells": 2, "tpm.heading_bins": 5},
        {"tpm.shares": "float32"},  # the float32 shares, also with substeps
        {"tpm.shares": "float32", "tpm.diffusion_speed_kmh": 150.0},
    ]
    kinds: set[str] = set()
    lost = 0
    for seed in (5, 6, 7, 8):  # until every path is exercised (which seed does it drifts)
        for v in variants:
            sc = load_scenario("paper-s2").with_updates(**v)
            for planner in ("oracle", "greedy", "random"):
                a = run_episode(sc, planner, seed=seed, steps=200, backend="numba").sim
                b = run_episode(sc, planner, seed=seed, steps=200, backend="numpy").sim
                assert_same_episode(a, b)
                kinds.update(c.kind for c in a.contacts)
                lost += a.uavs_lost
        if kinds == {"true", "false", "duplicate"} and lost > 0:
            break
    assert kinds == {"true", "false", "duplicate"} and lost > 0  # every path was exercised


def test_raw_actions_any_value_repaired_identically():
    sc = load_scenario("paper-s1")
    a = Simulator(sc, 3, 0, backend="numba")
    b = Simulator(sc, 3, 0, backend="numpy")
    rng = np.random.default_rng(0)
    while not a.done:
        acts = rng.integers(0, a.model.n_actions, a.model.n_uavs)
        ia, ib = a.step(acts), b.step(acts)
        assert ia.new_contacts == ib.new_contacts and ia.lost == ib.lost
        assert ia.rule == ib.rule and ia.rule_update == ib.rule_update
        np.testing.assert_array_equal(a.feasible(), b.feasible())
    assert_same_episode(a, b)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_bad_actions_refused_and_nothing_changes(backend):
    sim = Simulator(load_scenario("paper-s2"), 0, 0, backend=backend, record=False)
    sim.step(np.array([1, 1, 1, 1]))
    xy, tpm, shares = sim.uav_xy.copy(), sim.tpm.copy(), sim._layers.copy()
    with pytest.raises(ValueError, match="actions must be in"):
        sim.step(np.array([0, 1, 99, 0]))
    with pytest.raises(ValueError, match="actions must be in"):
        sim.step(np.array([0, -1, 1, 0]))
    with pytest.raises(ValueError, match="expected 4 actions"):
        sim.step(np.array([0, 1]))
    assert sim.t == 1
    np.testing.assert_array_equal(sim.uav_xy, xy)
    np.testing.assert_array_equal(sim.tpm, tpm)
    np.testing.assert_array_equal(sim._layers, shares)  # the headings prediction did not run


def test_unknown_backend():
    with pytest.raises(ValueError, match="backend must be one of"):
        Simulator(load_scenario("paper-s2"), backend="fortran")


def test_observations_are_snapshots():
    """The compiled step updates state in place; an observation taken before keeps its values."""
    sim = Simulator(load_scenario("paper-s2"), 0, 0, record=False)
    obs = sim.observe()
    tpm, feas = np.array(obs.tpm), np.array(obs.feasible)
    xy = np.array(obs.uav_xy)
    for _ in range(5):
        sim.step(np.full(4, sim.model.straight_action))
    np.testing.assert_array_equal(obs.tpm, tpm)
    np.testing.assert_array_equal(obs.feasible, feas)
    np.testing.assert_array_equal(obs.uav_xy, xy)


# ------------------------------------------------------------------ counter-based uniforms
def test_counter_uniforms_compiled_equal_numpy():
    key = counter_key(11, 22, 3, "sensor")
    cells = np.arange(0, 102_400, 997)
    for step in (1, 2, 200):
        for uav in (0, 5, 63):
            for cls in (0, 1):
                got = np.array([sensor_uniform(key, step, uav, cls, int(c)) for c in cells])
                np.testing.assert_array_equal(got, sensor_uniforms_np(key, step, uav, cls, cells))


def test_counter_uniforms_are_uniform_and_independent():
    """Kolmogorov-Smirnov against U(0, 1) and lag correlations over cells, steps and UAVs."""
    from scipy import stats

    key = counter_key(0, 1, 0, "sensor")
    cells = np.arange(40 * 40)
    u = np.stack([sensor_uniforms_np(key, s, np.arange(4)[:, None], 0, cells[None])
                  for s in range(1, 26)])  # [25, 4, 1600]
    assert stats.kstest(u.ravel(), "uniform").pvalue > 1e-3
    assert 0.0 <= u.min() and u.max() < 1.0
    for a, b in ((u[:, :, 1:], u[:, :, :-1]), (u[1:], u[:-1]), (u[:, 1:], u[:, :-1])):
        r = np.corrcoef(a.ravel(), b.ravel())[0, 1]
        assert abs(r) < 5.0 / math.sqrt(a.size), r
    # another class, another episode, another seed: other numbers
    other = [sensor_uniforms_np(key, 1, 0, 1, cells),
             sensor_uniforms_np(counter_key(0, 1, 1, "sensor"), 1, 0, 0, cells),
             sensor_uniforms_np(counter_key(1, 1, 0, "sensor"), 1, 0, 0, cells)]
    for o in other:
        assert abs(np.corrcoef(o, u[0, 0])[0, 1]) < 0.15


def test_same_cell_same_step_same_reading_whatever_else_is_sensed():
    """Common random numbers: UAV 0's reading of a cell does not depend on the other UAVs."""
    sc = load_scenario("paper-s2")
    m = SearchModel.from_scenario(sc)
    from swarmsearch.core.sensing import draw_readings

    key = counter_key(0, sc.world_key(), 0, "sensor")
    occ = np.zeros((2, m.nx, m.ny), dtype=bool)
    a = np.array([[[5, 5]], [[6, 6]], [[7, 7]], [[8, 8]]])
    b = np.array([[[5, 5]], [[30, 1]], [[-1, -1]], [[2, 9]]])
    ra, rb = draw_readings(m, a, occ, key, 9), draw_readings(m, b, occ, key, 9)
    np.testing.assert_array_equal(ra[0], rb[0])


# ------------------------------------------------------------------ footprints and powers
@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(0.0, 20.0), y=st.floats(0.0, 20.0), h=st.floats(-math.pi, math.pi),
    alt=st.floats(0.2, 3.0), gamma=st.floats(5.0, 60.0), alpha=st.floats(30.0, 90.0),
)
def test_compact_swath_capacity_holds_every_footprint(x, y, h, alt, gamma, alpha):
    sc = load_scenario("paper-s2").with_updates(
        **{"fleet.footprint": {"kind": "swath", "alpha_deg": alpha, "gamma_deg": gamma},
           "uavs": [{"start_km": (1.0, 1.0), "heading_deg": 0.0, "altitude_km": alt}]}
    )
    m = SearchModel.from_scenario(sc)
    full = footprints(m, np.array([[x, y]]), np.array([h]), np.array([True]))
    n_cells = int((full[0, :, 0] >= 0).sum())
    assert n_cells <= m.footprint_cells <= m.footprint_size
    compact = footprints(m, np.array([[x, y]]), np.array([h]), np.array([True]),
                         width=m.footprint_cells)
    np.testing.assert_array_equal(compact[0], full[0, : m.footprint_cells])


def test_compact_capacity_values():
    c = np.array([0.5])
    assert compact_footprint_capacity("cell", c, 0.5) == 1
    # a 1.5-cell swath: at most 2·1.5 + 2 = 5 centres, plus the cell under the UAV
    assert compact_footprint_capacity("swath", np.array([0.75]), 0.5) == 6


def test_likelihood_powers_by_multiplication():
    pw = likelihood_powers(np.array([0.89, 0.8]), np.array([0.05, 0.1]), 5)
    assert pw.shape == (2, 4, 6)
    np.testing.assert_array_equal(pw[:, :, 0], 1.0)
    assert pw[0, 0, 3] == 0.89 * 0.89 * 0.89
    assert pw[0, 3, 2] == (1.0 - 0.05) * (1.0 - 0.05)
    np.testing.assert_allclose(pw[1, 2], 0.1 ** np.arange(6), rtol=1e-15)


@settings(max_examples=25, deadline=None)
@given(
    nx=st.integers(6, 30), ny=st.integers(6, 30), n=st.integers(1, 7),
    seed=st.integers(0, 10_000), thr=st.floats(0.15, 0.95), swath=st.booleans(),
    paper=st.sampled_from(["paper", "diffusion", "headings"]),
    excl=st.integers(0, 2), xs=st.lists(st.floats(0.1, 0.9), min_size=7, max_size=7),
)
def test_compiled_step_equals_reference_on_random_worlds(nx, ny, n, seed, thr, swath, paper, excl,
                                                         xs):
    """Odd grids, crowded fleets (several looks at a cell in one step), swaths, eq 6, random
    thresholds: the two steps stay identical under random actions."""
    from hypothesis import assume

    from swarmsearch.config import ScenarioError

    cell = 0.5
    w, h = nx * cell, ny * cell
    upd = {
        "area.nx": nx, "area.ny": ny, "area.width_km": w, "area.height_km": h,
        "tpm.confirm_threshold": thr, "tpm.prediction": paper,
        "tpm.update": "exclusive" if excl else "independent", "tpm.exclusion_cells": max(1, excl),
        "formations": [{"start_km": (0.5 * w, 0.5 * h), "speed_kmh": 3.0,
                        "members": [{"target_class": "surface"},
                                    {"target_class": "subsurface", "distance_km": 0.5,
                                     "bearing_deg": [0.0, 360.0]}]}],
        "uavs": [{"start_km": (xs[i] * w, 0.5 * h), "heading_deg": 90.0 * (i % 4)}
                 for i in range(n)],
    }
    if swath:
        upd["fleet.footprint"] = {"kind": "swath", "alpha_deg": 60.0, "gamma_deg": 30.0}
    try:
        sc = load_scenario("paper-s2").with_updates(**upd)
        a = Simulator(sc, seed, 0, steps=30, backend="numba")
    except (ScenarioError, ValueError):
        assume(False)
        return
    b = Simulator(sc, seed, 0, steps=30, backend="numpy")
    rng = np.random.default_rng(seed)
    while not a.done:
        acts = rng.integers(0, a.model.n_actions, n)
        a.step(acts)
        b.step(acts)
    assert_same_episode(a, b)


def test_a_pickled_simulator_steps_on_as_the_original():
    """The compiled step's state arrays are views of its pools; a pickle (or deepcopy) copies
    them apart, and the restored simulator must point them back, or it would step its pools
    while reporting frozen positions, counters and series."""
    import copy
    import pickle

    sc = load_scenario("paper-s2")
    a = Simulator(sc, 4, 0, steps=60)
    rng = np.random.default_rng(4)
    acts = rng.integers(0, a.model.n_actions, (60, a.model.n_uavs))
    for x in acts[:20]:
        a.step(x)
    b = pickle.loads(pickle.dumps(a))
    c = copy.deepcopy(a)
    for x in acts[20:]:
        for s in (a, b, c):
            s.step(x)
    for s in (b, c):
        assert_same_episode(a, s)
        np.testing.assert_array_equal(s.uav_xy, a.rec["uav_xy"][-1])
        assert s.t == 60 and s.found_series[60] == a.found_series[60]
