"""The grid motions' optional stay action (``allow_stay``, issue 12): a zero-length move that
keeps the heading, in the kinematics, the simulator (compiled == NumPy), every planner's
decoder and kernels, plan(), scenario files, the CLI and the RL env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmsearch
from swarmsearch.api import build_model, build_observation
from swarmsearch.config import ScenarioError, UtilitySpec, load_scenario
from swarmsearch.core import kinematics as kin
from swarmsearch.core import step_nb
from swarmsearch.core.model import SearchModel
from swarmsearch.core.paths import decode_batch_nb, decode_np
from swarmsearch.core.sim import Simulator
from swarmsearch.core.utility import build_context, utility_batch_np, utility_floor
from swarmsearch.planners.aco_search import aco_search_nb, aco_search_np
from swarmsearch.planners.beam import (
    beam_cost,
    beam_search_nb,
    beam_search_np,
    greedy_tail_nb,
    greedy_tail_np,
)
from swarmsearch.planners.bee_colony import AbcConfig, abc_search_nb, abc_search_np
from swarmsearch.planners.fleet import init_incumbents_np, occ_update_np, others_mask_np
from swarmsearch.planners.motion import (
    motion_actions_nb,
    motion_actions_np,
    random_motion,
    warm_motion,
)
from swarmsearch.planners.pso import (
    PsoConfig,
    pso_search_nb,
    pso_search_np,
)
from swarmsearch.runner import run_episode
from tests.test_kernels import cfg, maps
from tests.test_step_kernel import assert_same_episode

GRIDS = ["grid4", "grid8"]


# --------------------------------------------------------------------------- kinematics
def test_action_tables_default_and_stay():
    hu, f = kin.action_tables(9, False)
    assert hu.tolist() == [-8, -6, -4, -2, 0, 2, 4, 6, 8] and f.tolist() == [1.0] * 9
    hu, f = kin.action_tables(5, True)
    assert hu.tolist() == [0, -2, 0, 2, 4]  # action 0 keeps the heading ...
    assert f.tolist() == [0.0, 1.0, 1.0, 1.0, 1.0]  # ... and does not move


@pytest.mark.parametrize("kind", GRIDS)
def test_stay_keeps_position_and_heading_bit_for_bit(kind):
    d = kin.GRID_DIRECTIONS[kind]
    k = d + 1
    xy = np.array([[1.25, 0.75]] * k)
    h0 = 3 * 2.0 * math.pi / d - 2.0 * math.pi  # a grid heading, not in wrapped form
    xs, hs = kin.grid_step(xy, np.full(k, h0), np.arange(k), np.full(k, 0.5), kind, True)
    xn, hn = kin.grid_step(xy, np.full(k, h0), np.arange(k), np.full(k, 0.5), kind)
    assert xs[0].tolist() == [1.25, 0.75] and hs[0] == h0  # stay: same cell, same heading
    np.testing.assert_array_equal(xs[1:], xn[1:])  # every other action is the same move
    np.testing.assert_array_equal(hs[1:], hn[1:])
    assert kin.grid_absolute(np.arange(k), np.full(k, h0), kind, True)[0] == d
    off = kin.grid_offsets(kind, True)
    assert off.shape == (d + 1, 2) and off[-1].tolist() == [0, 0]
    np.testing.assert_array_equal(off[:d], kin.grid_offsets(kind))
    # the compiled move is the same operation
    for a in range(k):
        x, y, hh = step_nb.grid_move_nb(1.25, 0.75, h0, a, 0.5, d, 1)
        assert [x, y] == xs[a].tolist()
        assert (hh if a == 0 else step_nb.wrap(hh)) == hs[a]


def test_stay_is_feasible_inside_and_not_outside():
    box = (0.0, 5.0, 0.0, 5.0)
    ok = kin.grid_feasible(np.array([[0.25, 0.25], [-0.25, 0.25]]), np.zeros(2), np.full(2, 0.5),
                           9, "grid8", box, True)
    # from the corner cell: the stay, east, north-east, north; outside the map: no stay
    moves = sorted(int(kin.grid_absolute(a, 0.0, "grid8", True)) for a in np.flatnonzero(ok[0]))
    assert moves == [0, 1, 2, 8]
    assert ok[0, kin.STAY_ACTION] and not ok[1, kin.STAY_ACTION]
    feas = np.zeros((2, 9), dtype=bool)
    parf = np.zeros(len(step_nb.PAR_F))
    parf[[step_nb.F_X0, step_nb.F_X1, step_nb.F_Y0, step_nb.F_Y1]] = box
    step_nb.grid_feasible_nb(np.array([[0.25, 0.25], [-0.25, 0.25]]), np.zeros(2),
                             np.full(2, 0.5), 9, 8, parf, feas, 1)
    np.testing.assert_array_equal(feas, ok)


def test_model_with_stay_turns_and_straight_action():
    m = build_model(5, 5, 1, motion="grid4", allow_stay=True)
    assert m.n_actions == 5 and m.turns[kin.STAY_ACTION] == 0.0  # the stay turns by 0
    assert m.straight_action == 2  # the straight move, not the stay
    with pytest.raises(ValueError, match="allow_stay applies to the grid motions"):
        build_model(5, 5, 1, allow_stay=True)


# --------------------------------------------------------------------------- simulator
def hover_scenario(allow_stay=True, pd=1.0, pf=0.0):
    """One UAV at the centre of cell (12, 16) on a stationary warship; a grid4 fleet."""
    return load_scenario("paper-s1").with_updates(**{
        "fleet.motion": "grid4", "fleet.allow_stay": allow_stay, "steps": 6,
        "sensors.camera.pd": pd, "sensors.camera.pf": pf,
        "uavs": [{"start_km": [6.25, 8.25], "heading_deg": 90.0, "speed_kmh": 100.0,
                  "altitude_km": 1.0, "sensors": ["camera", "mad"]}],
        "formations": [{"name": "A", "start_km": [6.25, 8.25], "speed_kmh": 0.0,
                        "heading_deg": 0.0,
                        "members": [{"class": "surface", "distance_km": 0.0}]}],
    })


def test_a_perfect_sensor_hovering_confirms_and_both_steps_agree():
    sc = hover_scenario()
    sims = [Simulator(sc, 0, 0, backend=b) for b in ("numba", "numpy")]
    for sim in sims:
        for _ in range(6):
            sim.step(np.array([kin.STAY_ACTION]))
        xy = sim.rec["uav_xy"][:, 0]
        assert (xy == [6.25, 8.25]).all()  # never moved
        assert (sim.rec["uav_heading"][:, 0] == sim.rec["uav_heading"][0, 0]).all()
        assert sim.path_km[0] == 0.0 and sim.airspace_violations == 0
        assert (sim.rec["sensed"][:, 0, 0] == [12, 16]).all()  # the same cell, every step
        assert (sim.rec["reading"][:, 0, 0, 0] == 1).all()  # pd = 1: detected every look
        # pd = 1, pf = 0: the first look confirms (posterior exactly 1), declared at step 1
        assert [(c.step, c.cell, c.kind, c.p) for c in sim.contacts] == [
            (1, (12, 16), "true", 1.0)]
    assert_same_episode(*sims)


def test_without_allow_stay_action_0_is_repaired_to_a_move():
    sim = Simulator(hover_scenario(allow_stay=False), 0, 0)
    assert not sim.feasible()[0, 0]
    sim.step(np.array([0]))
    assert math.isclose(float(np.hypot(*(sim.uav_xy[0] - [6.25, 8.25]))), 0.5)


@pytest.mark.parametrize("kind", GRIDS)
def test_scenario_with_stay_compiled_step_equals_reference(kind):
    sc = load_scenario("paper-s2").with_updates(
        **{"fleet.motion": kind, "fleet.allow_stay": True})
    for planner in ("greedy", "random"):
        a = run_episode(sc, planner, seed=3, steps=40, backend="numba").sim
        b = run_episode(sc, planner, seed=3, steps=40, backend="numpy").sim
        assert_same_episode(a, b)
        assert a.airspace_violations == 0


def test_stays_with_a_swath_footprint_compiled_step_equals_reference():
    """grid4 with a swath: a stay keeps the heading, so the swath keeps its orientation."""
    sc = load_scenario("paper-s2").with_updates(**{
        "fleet.motion": "grid4", "fleet.allow_stay": True,
        "fleet.footprint": {"kind": "swath", "alpha_deg": 70.0, "gamma_deg": 25.0}})
    for planner in ("greedy", "ri-mac"):
        a = run_episode(sc, planner, seed=4, steps=30, backend="numba").sim
        b = run_episode(sc, planner, seed=4, steps=30, backend="numpy").sim
        assert_same_episode(a, b)
        d = np.hypot(*np.diff(a.rec["uav_xy"], axis=0).reshape(-1, 2).T)
        assert (d == 0).any() and set(np.round(d, 9)) <= {0.0, 0.5}


def test_raw_actions_with_stays_repaired_identically():
    sc = load_scenario("paper-s1").with_updates(
        **{"fleet.motion": "grid8", "fleet.allow_stay": True, "steps": 60})
    a = Simulator(sc, 3, 0, backend="numba")
    b = Simulator(sc, 3, 0, backend="numpy")
    rng = np.random.default_rng(0)
    stays = 0
    while not a.done:
        acts = np.where(rng.random(4) < 0.4, 0, rng.integers(0, 9, 4))
        xy = a.uav_xy.copy()
        a.step(acts)
        b.step(acts)
        np.testing.assert_array_equal(a.feasible(), b.feasible())
        stays += int((a.uav_xy == xy).all(axis=1).sum())
    assert_same_episode(a, b)
    d = np.hypot(*np.diff(a.rec["uav_xy"], axis=0).reshape(-1, 2).T)
    assert set(np.round(d, 9)) <= {0.0, 0.5, round(0.5 * math.sqrt(2.0), 9)}
    assert stays > 10


# --------------------------------------------------------------------------- decoders
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(GRIDS), h=st.integers(1, 8),
       stay=st.booleans())
def test_decoded_plans_are_the_simulators_path(seed, kind, h, stay):
    """Random action sequences (many stays) decoded by the planners' decoder, then flown by the
    simulator: the same positions and headings, step for step (both decoder twins)."""
    rng = np.random.default_rng(seed)
    sc = load_scenario("paper-s1").with_updates(
        **{"fleet.motion": kind, "fleet.allow_stay": stay, "steps": h, "area.margin_km": 0.0,
           "uavs": [{"start_km": [0.25 + 0.5 * int(rng.integers(0, 4)), 0.25],
                     "heading_deg": 90.0 * int(rng.integers(0, 4)), "speed_kmh": 100.0,
                     "altitude_km": 1.0, "sensors": ["camera", "mad"]}]})
    sim = Simulator(sc, seed, 0, backend="numba" if seed % 2 else "numpy")
    m = sim.model
    obs = sim.observe()
    ctx = build_context(m, obs, UtilitySpec(), h)
    raw = np.where(rng.random((5, h)) < 0.4, 0, rng.integers(0, m.n_actions, (5, h)))
    acts, pos, hid = decode_np(ctx, 0, raw)
    for x, y in zip((acts, pos, hid), decode_batch_nb(ctx, 0, raw), strict=True):
        np.testing.assert_array_equal(x, y)
    d = kin.GRID_DIRECTIONS[kind]
    d0 = int(kin.grid_direction(obs.uav_heading[0], kind))
    plan = acts[0]
    if not stay:  # the reverse twin (action 0) is the move K-1 to the simulator
        plan = np.where(plan == 0, m.n_actions - 1, plan)
    for t in range(h):
        sim.step(plan[t : t + 1])
        np.testing.assert_array_equal(sim.uav_xy[0], pos[0, t])
        direction = (d0 + (hid[0, t] - ctx.joff) // 2) % d
        assert int(kin.grid_direction(sim.uav_heading[0], kind)) == direction
    assert (sim.rec["action"][:, 0] == plan).all()  # taken as given, never repaired


def grid_context(seed, n, h, kind, stay=True):
    rng = np.random.default_rng(seed)
    model = build_model(8, 8, n, cell_km=0.5, pd=(0.89, 0.85), pf=(0.05, 0.08), margin_km=0.0,
                        motion=kind, allow_stay=stay)
    d = kin.GRID_DIRECTIONS[kind]
    xy = 0.25 + 0.5 * rng.integers(0, 8, (n, 2))
    obs = build_observation(
        model, rng.random((2, 8, 8)) * 0.3, xy, rng.integers(0, d, n) * (2 * math.pi / d),
        regions=rng.integers(0, 3, (2, 8, 8)).astype(np.int8),
        threats=np.array([[2.0, 2.0, 0.6]]),
    )
    return rng, model, obs, build_context(model, obs, UtilitySpec(), h)


def assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), h=st.integers(1, 5),
       kind=st.sampled_from(GRIDS))
def test_planner_kernels_equal_references_with_stay(seed, n, h, kind):
    """ACO (RI-MAC and plain), PSO, ABC, beam, the greedy tail and the decoder on grid contexts
    with the stay action: compiled == NumPy reference, bit for bit."""
    rng, model, obs, ctx = grid_context(seed, n, h, kind)
    k = model.n_actions
    warm = np.where(rng.random((n, h)) < 0.5, 0, rng.integers(0, k, (n, h)))
    for rimac in (False, True):
        c = cfg(ants=3, iters=2, inhibit=rimac, use_lambda=rimac, rho_adaptive=rimac,
                all_ants=rimac, rule_deposit=rimac, j_floor=utility_floor(ctx))
        mp = maps(ctx, rng.random((n, 64)) + 0.05, rng.random((n, 64)) + 0.5)
        unif = rng.random((2, n, 3, h))
        tau0 = rng.random((n, 64)) + 0.1
        t_np, t_nb = tau0.copy(), tau0.copy()
        assert_same(aco_search_np(ctx, c, mp, t_np, warm, unif),
                    aco_search_nb(ctx, c, mp, t_nb, warm, unif))
        np.testing.assert_array_equal(t_np, t_nb)
    pc = PsoConfig(4, 3, 1.0, 0.98, 2.5, 2.5, 4.0)
    args = (warm_motion(ctx, warm), random_motion(rng.random((n, 4, h))) * rng.random((n, 4, 1)),
            rng.random((3, n, 4, 2 * h)), rng.random((3, n, 4, 2 * h)), warm)
    assert_same(pso_search_np(ctx, pc, *args), pso_search_nb(ctx, pc, *args))
    ac = AbcConfig(4, 3, 1, 0.1, utility_floor(ctx))
    args = (warm_motion(ctx, warm), random_motion(rng.random((n, 4, h))),
            rng.random((3, n, 4, 2)), rng.standard_normal((3, n, 4, 2)),
            rng.random((3, n, 4, 2)), rng.standard_normal((3, n, 4, 2)),
            random_motion(rng.random((3, n, h))), warm)
    assert_same(abc_search_np(ctx, ac, *args), abc_search_nb(ctx, ac, *args))
    budget = n * (1 + beam_cost(2, h, k)) + 5
    assert_same(beam_search_np(ctx, 2, budget, warm), beam_search_nb(ctx, 2, budget, warm))
    ln = max(1, h - 1)
    acts, pos, hid = decode_np(ctx, 0, warm[:1, :ln].repeat(3, axis=0))
    out = np.empty((3, h), dtype=np.int64)
    seen = np.zeros(64, dtype=np.int64)
    greedy_tail_nb(ctx, 0, acts, pos, hid, ln, seen, out)
    np.testing.assert_array_equal(out, greedy_tail_np(ctx, 0, acts, pos, hid, h))


def test_pso_motion_vectors_ask_for_the_stay_when_short():
    _, model, obs, ctx = grid_context(1, 1, 3, "grid8")
    acts = np.array([[0, 4, 0]])  # stay, straight, stay
    x = warm_motion(ctx, acts)
    assert x[0, 0:2].tolist() == [0.0, 0.0] and x[0, 4:6].tolist() == [0.0, 0.0]
    out = np.empty((1, 3), dtype=np.int64)
    motion_actions_nb(ctx, 0, x, out)
    np.testing.assert_array_equal(out, acts)  # a plan round-trips through its motion vectors
    np.testing.assert_array_equal(motion_actions_np(ctx, 0, x), acts)
    # a unit vector pointing backwards asks for the reverse move (K-1), never the stay
    back = -warm_motion(ctx, np.array([[4, 4, 4]]))
    assert motion_actions_np(ctx, 0, back)[0, 0] == model.n_actions - 1
    motion_actions_nb(ctx, 0, back, out)
    assert out[0, 0] == model.n_actions - 1


def test_a_hover_costs_the_flight_time_of_a_move_and_no_turning():
    """E_c (eq 18) of a plan of stays equals that of a straight plan (the same flight time per
    step; a grid move turns by nothing)."""
    _, model, obs, ctx = grid_context(2, 1, 4, "grid4")
    plans = np.array([[0, 0, 0, 0], [2, 2, 2, 2]])  # hover 4 steps; straight on (repaired)
    acts, pos, hid, occ = init_incumbents_np(ctx, plans[:1])
    occ_update_np(ctx, occ, pos, hid, 0, -1)
    ra, rp, rh = decode_np(ctx, 0, plans)
    assert (ra[0] == 0).all() and (rp[0] == ctx.xy0[0]).all()
    _, terms = utility_batch_np(ctx, 0, rp, rh, ra, occ, pos, others_mask_np(ctx, 0))
    assert terms[0, 1] == terms[1, 1] == 1.0 - UtilitySpec().turn_share


# --------------------------------------------------------------------------- plan()
def _reads(planner, **kw):
    """The arguments of ``kw`` the planner reads (plan() refuses the others)."""
    reads = swarmsearch.api.plan_arguments(planner)
    return {k: v for k, v in kw.items() if k in reads}

@pytest.mark.parametrize(
    "planner", ["greedy", "beam", "ri-mac", "mac", "abc", "lawnmower", "lookahead"]
)
def test_plan_hovers_on_a_promising_cell(planner):
    """The UAV sits on the one cell with mass: looking again beats every move."""
    p = np.full((10, 10), 0.001)
    p[2, 2] = 0.9
    res = swarmsearch.plan(p, [[1.25, 1.25]], None, planner=planner, motion="grid8",
                           allow_stay=True, **_reads(planner, horizon=4, budget=400, seed=1,
                                                     pd=0.8))
    assert int(res.actions[0]) == 8  # the stay (absolute "direction" D)
    np.testing.assert_array_equal(res.next_xy, [[1.25, 1.25]])
    assert res.moves.tolist() == kin.grid_offsets("grid8").tolist() + [[0, 0]]
    np.testing.assert_allclose(np.diff(res.paths[0], axis=0), 0.5 * res.moves[res.plan[0]])


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 9), st.integers(0, 9), st.sampled_from(GRIDS), st.integers(0, 3),
       st.sampled_from(["ri-mac", "pso", "beam", "lookahead"]))
def test_plans_with_stay_are_their_moves(m, n, motion, seed, planner):
    """The plan's absolute moves fly its paths, on cell centres, on the map."""
    p = np.random.default_rng(seed).random((10, 10)) * 0.3
    res = swarmsearch.plan(p, [[m * 0.5 + 0.25, n * 0.5 + 0.25]], None, planner=planner,
                           motion=motion, allow_stay=True,
                           **_reads(planner, horizon=5, budget=200, seed=seed))
    np.testing.assert_allclose(np.diff(res.paths[0], axis=0), 0.5 * res.moves[res.plan[0]],
                               atol=1e-12)
    assert (res.paths >= 0).all() and (res.paths <= 5.0).all()
    np.testing.assert_allclose(res.paths[:, 1], res.next_xy, atol=1e-12)


def test_plan_refuses_allow_stay_with_turns_and_keeps_it_with_previous():
    p = np.full((8, 8), 0.1)
    with pytest.raises(ValueError, match="allow_stay=True applies to motion='grid4' or 'grid8'"):
        swarmsearch.plan(p, [[1.25, 1.25]], [0.0], allow_stay=True)
    with pytest.raises(ValueError, match="allow_stay must be True or False"):
        swarmsearch.plan(p, [[1.25, 1.25]], None, motion="grid4", allow_stay="yes")
    first = swarmsearch.plan(p, [[1.25, 1.25]], None, planner="greedy", motion="grid4",
                             allow_stay=True, horizon=3)
    nxt = swarmsearch.plan(p, first.next_xy, None, previous=first)  # the stay continues
    assert nxt.planner.model.allow_stay and nxt.moves.shape == (5, 2)
    plain = swarmsearch.plan(p, [[1.25, 1.25]], None, planner="greedy", motion="grid4",
                             horizon=3)
    with pytest.raises(ValueError, match="previous was planned with allow_stay=False"):
        swarmsearch.plan(p, plain.next_xy, None, previous=plain, allow_stay=True)


# --------------------------------------------------------------------------- scenarios, CLI, env
def test_scenario_refuses_allow_stay_with_turns():
    with pytest.raises(ScenarioError, match="allow_stay = true applies to motion = 'grid4'"):
        load_scenario("paper-s2").with_updates(**{"fleet.allow_stay": True})
    sc = load_scenario("paper-s2").with_updates(**{"fleet.allow_stay": False})  # a no-op
    assert SearchModel.from_scenario(sc).allow_stay is False
    assert "allow_stay" not in load_scenario("paper-s2").to_dict()["fleet"]  # digests unchanged
    grid = load_scenario("paper-s2").with_updates(
        **{"fleet.motion": "grid8", "fleet.allow_stay": True})
    m = SearchModel.from_scenario(grid)
    assert m.allow_stay and m.n_actions == 9 and m.turns[kin.STAY_ACTION] == 0.0


def test_cli_runs_a_stay_scenario_and_refuses_stay_with_turns(tmp_path):
    from click.testing import CliRunner

    from swarmsearch.cli import main

    r = CliRunner().invoke(main, ["run", "paper-s1", "--planner", "greedy", "--set",
                                  "fleet.motion=grid4", "--set", "fleet.allow_stay=true", "--set",
                                  "steps=20", "--out", str(tmp_path / "ok")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["run", "paper-s1", "--set", "fleet.allow_stay=true",
                                  "--out", str(tmp_path / "bad")])
    assert r.exit_code == 2 and "allow_stay" in r.output and "'turns'" in r.output
    assert "Traceback" not in r.output


def test_env_exposes_the_stay_action():
    from swarmsearch.env import SwarmSearchParallelEnv

    env = SwarmSearchParallelEnv(hover_scenario(pd=0.9, pf=0.05), max_steps=3)
    obs, infos = env.reset(seed=0)
    assert env.action_space("uav_0").n == 5  # stay + east, north, west, south
    assert infos["uav_0"]["action_mask"][kin.STAY_ACTION] == 1
    env.step({"uav_0": kin.STAY_ACTION})
    np.testing.assert_array_equal(env.session.sim.uav_xy[0], [6.25, 8.25])
