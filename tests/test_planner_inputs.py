"""Each planner's inputs pinned through the planner itself, on hand-made maps.

The kernel tests build their own tables (a detection table, a context) and check a kernel
against them; a planner that hands its kernel the wrong table (``model.pf`` read as pd, a weight
dropped, a region factor swapped) passes them all.  Here the planner is run as a user runs it
(``Planner.plan`` on an observation) and what it reports about its chosen plans (the terms
J_p, E_c, C_c, W_c and the utility of eq 17-21 for the swarm planners and beam; the expected
first detections for lookahead; the chosen move for greedy and myopic) is recomputed by hand
from the plan's positions and the model's own pd, pf, tau_hp, tau_lp and the utility weights,
in plain Python loops written from the equations (docs/model.md), not from the kernels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmsearch.api import build_model, build_observation
from swarmsearch.config import PlanningSpec, UtilitySpec
from swarmsearch.planners.base import get_planner_class

PD, PF = 0.7, 0.2  # far apart, and 1 - pd != pf: a swap of pd and pf changes every number
TAU_HP, TAU_LP = 0.7, 0.3
NX = NY = 6
CELL = 1.0


def world(n_uavs: int = 2, seed: int = 0, sep_km: float = 1.2):
    """A 6 x 6 map of 1 km cells with an hp and an lp patch and two threat disks."""
    model = build_model(
        NX, NY, n_uavs, cell_km=CELL, speed_kmh=100.0, pd=(PD,), pf=(PF,), tau_hp=TAU_HP,
        tau_lp=TAU_LP, min_separation_km=sep_km,
    )
    rng = np.random.default_rng(seed)
    p = rng.random((1, NX, NY)) * 0.3
    p[0, 4, 2] = 0.6
    p[0, 1, 4] = 0.5
    regions = np.zeros((1, NX, NY), dtype=np.int8)
    regions[0, 3:5, 1:4] = 1  # hp
    regions[0, 0:2, 3:6] = 2  # lp
    threats = np.array([[1.5, 1.5, 1.4], [2.8, 2.2, 2.5]])  # UAV 0 starts inside the second
    xy = np.array([[2.5, 2.5], [3.2, 3.7], [2.0, 4.5]])[:n_uavs]
    heading = np.array([0.0, math.pi / 2, -math.pi / 4])[:n_uavs]
    obs = build_observation(model, p, xy, heading, regions=regions, threats=threats)
    return model, obs, p[0], regions[0], threats


def cell_of(x: float, y: float) -> int:
    m, n = math.floor(x / CELL), math.floor(y / CELL)
    return m * NY + n if 0 <= m < NX and 0 <= n < NY else -1


def look_value(p, regions, spec: UtilitySpec) -> np.ndarray:
    """eq 17's summand per cell, written from the equation with the model's pd, pf, taus."""
    out = np.zeros(NX * NY)
    for m in range(NX):
        for n in range(NY):
            r = regions[m, n]
            w = 1.0
            if spec.rule_terms != "none":
                if r == 1:
                    w = 1.0 + TAU_HP
                elif r == 2:
                    w = (1.0 + TAU_LP) if spec.rule_terms == "paper" else TAU_LP
            v = (PD - PF) * p[m, n] * w
            if spec.revenue == "paper":
                sums = 2 if (spec.rule_terms == "paper" and r in (1, 2)) else 1
                v += PF * sums
            out[m * NY + n] = v
    return out


def hand_terms(i, paths, plans, alive, turns, max_turn, p, regions, threats, spec, sep_km):
    """(J, [J_p, E_c, C_c, W_c]) of UAV i's plan against the others' plans, by hand."""
    h_len = plans.shape[1]
    v = look_value(p, regions, spec)
    vnorm = h_len * max(v.max(), 1e-12)
    cells = [[cell_of(*paths[j, 1 + h]) for h in range(h_len)] for j in range(paths.shape[0])]
    looks: dict[int, int] = {}
    rev = 0.0
    for c in cells[i]:
        if c < 0:
            continue
        rev += v[c] * (1.0 - PD) ** looks.get(c, 0)  # the earlier looks all missed
        looks[c] = looks.get(c, 0) + 1
    jp = rev / vnorm  # terminal_share = 0
    turn = sum(abs(turns[a]) for a in plans[i])
    ec = (1.0 - spec.turn_share) + spec.turn_share * turn / (h_len * max_turn)
    others = [j for j in range(paths.shape[0]) if j != i and alive[j]]
    nov = 0
    for h, c in enumerate(cells[i]):
        if c < 0:
            continue
        w = spec.overlap_window
        steps = range(h_len) if w < 0 else range(max(0, h - w), min(h_len, h + w + 1))
        if any(cells[j][h2] == c for j in others for h2 in steps):
            nov += 1
    nsep = 0
    for j in others:
        for h in range(h_len):
            d = math.dist(paths[i, 1 + h], paths[j, 1 + h])
            nsep += d < sep_km
    cc = spec.collision_coef * nov / h_len + spec.separation_coef * nsep / (
        h_len * max(1, len(others))
    )
    wsum = 0.0
    for h in range(h_len):
        s = 0.0
        for tx, ty, ls in threats:
            d = math.dist(paths[i, 1 + h], (tx, ty))
            if d < ls:
                s += 1.0 - d / ls
        wsum += min(s, 1.0)
    wc = spec.threat_coef * wsum / h_len
    j_val = spec.omega1 * jp - spec.omega2 * ec - spec.omega3 * cc - spec.omega4 * wc
    return j_val, np.array([jp, ec, cc, wc])


SPECS = {
    "detection-weight-w1": UtilitySpec(terminal_share=0.0, turn_share=0.4, overlap_window=1),
    "paper-paper-any": UtilitySpec(
        terminal_share=0.0, turn_share=0.3, revenue="paper", rule_terms="paper",
        overlap_window=-1, omega1=0.7, omega2=0.2, omega3=0.4, omega4=0.5, collision_coef=0.8,
        separation_coef=0.6, threat_coef=0.9,
    ),
}


@pytest.mark.parametrize("spec_name", sorted(SPECS))
@pytest.mark.parametrize("name", ["ri-mac", "mac", "abc", "pso", "beam"])
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_swarm_planners_report_eq17_21_of_their_plans_by_hand(name, backend, spec_name):
    spec = SPECS[spec_name]
    sep = 1.2
    model, obs, p, regions, threats = world(3, sep_km=sep)
    planning = PlanningSpec(horizon=4, budget=240, utility=spec)
    cls = get_planner_class(name)
    planner = cls(model, {"backend": backend}, planning, np.random.default_rng(5))
    planner.reset()
    dec = planner.plan(obs)
    plans = dec.extras["plan"]
    terms = dec.extras["terms"]
    alive = np.asarray(obs.uav_alive, bool)
    js = []
    for i in range(model.n_uavs):
        j_val, t = hand_terms(i, dec.paths, plans, alive, model.turns, model.max_turn_rad, p,
                              regions, threats, spec, sep)
        np.testing.assert_allclose(terms[i], t, rtol=1e-12, atol=1e-12,
                                   err_msg=f"{name} UAV {i}: [J_p, E_c, C_c, W_c]")
        js.append(j_val)
    assert dec.utility == pytest.approx(float(np.mean(js)), rel=1e-12, abs=1e-12)
    # the terms are not trivially zero on this map: each one is pinned by something
    assert (terms[:, 0] > 0).all() and (terms[:, 1] > 0).all()


def test_the_hand_made_map_exercises_every_term():
    """Guard of the test above: on this map and budget the plans overlap, come close, cross the
    threat disk and revisit (so a dropped term, a swapped weight or a wrong revisit discount
    shows in the numbers)."""
    spec = SPECS["paper-paper-any"]
    model, obs, *_ = world(3)
    planning = PlanningSpec(horizon=4, budget=240, utility=spec)
    seen = np.zeros(4, dtype=bool)
    for name in ["ri-mac", "mac", "abc", "pso", "beam"]:
        planner = get_planner_class(name)(model, {}, planning, np.random.default_rng(5))
        planner.reset()
        seen |= (planner.plan(obs).extras["terms"] > 0).any(axis=0)
    assert seen.all()


# --------------------------------------------------------------------------- lookahead
def lookahead_score_by_hand(i, paths, alive, p, threats, params, h_len):
    """lookahead's score of UAV i's plan: sum_t gamma^t sum_looks p·pd·(1 - pd)^(looks before),
    the looks before being the plan's earlier ones and the other UAVs' looks at steps <= t,
    less the threat penalty per step in a disk, plus gamma^H x the tail (tail_weight x the
    residual first-look value summed through exp(-L1 / tail_km), less the plan's own looks)."""
    pv = p.reshape(-1)
    gamma = params["discount"]
    cells = [[cell_of(*paths[j, 1 + t]) for t in range(h_len)] for j in range(paths.shape[0])]
    others = [j for j in range(paths.shape[0]) if j != i and alive[j]]
    centres = [((m + 0.5) * CELL, (n + 0.5) * CELL) for m in range(NX) for n in range(NY)]
    in_threat = [any(math.dist(ce, (tx, ty)) <= r for tx, ty, r in threats) for ce in centres]
    score = 0.0
    own: list[tuple[int, float]] = []
    for t, c in enumerate(cells[i]):
        g = 0.0
        if c >= 0:
            n_before = sum(1 for c2, _ in own if c2 == c)
            n_before += sum(1 for j in others for t2 in range(t + 1) if cells[j][t2] == c)
            gain = pv[c] * PD * (1.0 - PD) ** n_before
            g += gain
            own.append((c, gain))
            if in_threat[c]:
                g -= params["threat_penalty"]
        score += gamma**t * g
    lam = params["tail_weight"]
    ce = cells[i][-1]
    if lam > 0 and ce >= 0:
        r = math.exp(-CELL / params["tail_km"])
        ex, ey = divmod(ce, NY)
        tail = 0.0
        for c in range(NX * NY):
            n_oth = sum(1 for j in others for t2 in range(h_len) if cells[j][t2] == c)
            cx, cy = divmod(c, NY)
            tail += PD * pv[c] * (1.0 - PD) ** n_oth * r ** (abs(cx - ex) + abs(cy - ey))
        for c, gain in own:
            cx, cy = divmod(c, NY)
            tail -= gain * r ** (abs(cx - ex) + abs(cy - ey))
        score += gamma**h_len * lam * tail
    return score


@pytest.mark.parametrize("tail_weight", [0.0, 0.5])
@pytest.mark.parametrize("n_uavs", [1, 2])
def test_lookahead_scores_its_plan_with_the_models_pd(n_uavs, tail_weight):
    """The first look at a cell gains p·pd (model.pd, not a table the test builds), a later one
    p·pd·(1 - pd)^n; the last UAV's score is against the others' final plans."""
    model, obs, p, _, threats = world(n_uavs)
    params = {"horizon": 5, "discount": 0.9, "tail_weight": tail_weight, "tail_km": 3.0,
              "allocation": "none", "threat_penalty": 0.05, "warm": False}
    planning = PlanningSpec(horizon=4, budget=600)
    planner = get_planner_class("lookahead")(model, params, planning, np.random.default_rng(0))
    planner.reset()
    dec = planner.plan(obs)
    alive = np.asarray(obs.uav_alive, bool)
    i = n_uavs - 1
    want = lookahead_score_by_hand(i, dec.paths, alive, p, threats, params, 5)
    assert dec.extras["score"][i] == pytest.approx(want, rel=1e-12, abs=1e-14)
    assert want > 0.0


def test_lookahead_first_look_gain_is_p_times_pd():
    """One UAV, one step, one hot cell straight ahead: its score is p·pd exactly."""
    model = build_model(NX, NY, 1, cell_km=CELL, speed_kmh=100.0, pd=(PD,), pf=(PF,))
    p = np.zeros((1, NX, NY))
    p[0, 3, 2] = 0.4  # the cell one step east of (2.5, 2.5)
    obs = build_observation(model, p, np.array([[2.5, 2.5]]), np.array([0.0]))
    params = {"horizon": 1, "tail_weight": 0.0, "allocation": "none", "warm": False}
    cls = get_planner_class("lookahead")
    planner = cls(model, params, PlanningSpec(), np.random.default_rng(0))
    planner.reset()
    dec = planner.plan(obs)
    assert dec.actions[0] == model.straight_action
    assert dec.extras["score"][0] == pytest.approx(0.4 * PD, rel=1e-15)


# --------------------------------------------------------------------------- greedy, myopic
def test_myopic_takes_the_best_p_pd_and_discounts_claimed_cells_by_1_minus_pd():
    """Two UAVs side by side facing east, both one step from a hot cell A (p = 0.5); UAV 1 can
    also reach B.  The first UAV takes A; the second takes A again only if (1 - pd)·p_A beats
    p_B: with pd = 0.7, (1 - pd)·0.5 = 0.15 < p_B = 0.2 < (1 - pf)·0.5 = 0.4.  (Two sensor
    classes: myopic loops over every class of the model; the second layer is empty.)"""
    model = build_model(NX, NY, 2, cell_km=CELL, speed_kmh=100.0, pd=(PD, 0.6), pf=(PF, 0.1))
    p = np.zeros((2, NX, NY))
    p[0] = 0.001
    xy = np.array([[2.5, 2.5], [2.5, 3.5]])
    heading = np.array([0.0, 0.0])
    obs0 = build_observation(model, p, xy, heading)
    planner = get_planner_class("myopic")(model, {}, PlanningSpec(), np.random.default_rng(0))
    # where each UAV lands after each action (the simulator's own motion)
    from swarmsearch.planners.classical import candidate_moves

    new_xy, _ = candidate_moves(model, obs0)
    land = [[cell_of(*new_xy[i, a]) for a in range(model.n_actions)] for i in range(2)]
    a_shared = next(c for c in land[0] if c in land[1])
    b_only = next(c for c in land[1] if c not in land[0])
    pm = p.copy().reshape(2, -1)
    pm[0, a_shared] = 0.5
    pm[0, b_only] = 0.2
    obs = build_observation(model, pm.reshape(2, NX, NY), xy, heading)
    dec = planner.plan(obs)
    assert land[0][dec.actions[0]] == a_shared
    assert land[1][dec.actions[1]] == b_only


def test_myopic_gains_by_hand_per_class_pd_and_feasibility():
    """myopic_gains_nb on a hand-made 3 × 3 two-layer map, three moves: move 0 lands on (0, 0)
    (class 0 p = 0.3, class 1 p = 0.1), move 1 on (1, 1) (class 1 p = 0.4), move 2 off the map.
    With pd = (0.9, 0.5): 0.9·0.3 + 0.5·0.1 = 0.32, 0.5·0.4 = 0.2, and 0 for no cell; an
    infeasible move is -inf unless no move is feasible; an uncarried class counts nothing."""
    from swarmsearch.planners.classical import myopic_claim_nb, myopic_gains_nb

    value = np.zeros((2, 3, 3))
    value[0, 0, 0], value[1, 0, 0], value[1, 1, 1] = 0.3, 0.1, 0.4
    claimed = np.ones_like(value)
    cells = np.full((3, 2, 2), -1, dtype=np.int64)
    cells[0, 0] = (0, 0)
    cells[1, 1] = (1, 1)  # a padded slot first: only valid cells count
    pd = np.array([0.9, 0.5])
    both = np.array([True, True])
    g, ties, first = myopic_gains_nb(value, claimed, cells, both, pd, np.array([True, True, False]))
    assert g[0] == pytest.approx(0.32, rel=1e-15) and g[1] == pytest.approx(0.2, rel=1e-15)
    assert g[2] == -np.inf and (ties, first) == (1, 0)
    g, _, _ = myopic_gains_nb(value, claimed, cells, both, pd, np.zeros(3, dtype=bool))
    assert g.tolist() == pytest.approx([0.32, 0.2, 0.0], rel=1e-15)  # none feasible: all scored
    g, _, first = myopic_gains_nb(value, claimed, cells, np.array([False, True]), pd,
                                  np.ones(3, dtype=bool))
    assert g.tolist() == pytest.approx([0.05, 0.2, 0.0], rel=1e-15) and first == 1
    myopic_claim_nb(claimed, cells[0], both, pd)  # a look at (0, 0) leaves (1 - pd_c) of it
    assert claimed[:, 0, 0].tolist() == pytest.approx([0.1, 0.5], rel=1e-15)
    assert claimed.sum() == pytest.approx(18 - 0.9 - 0.5, rel=1e-15)
    g, _, _ = myopic_gains_nb(value, claimed, cells, both, pd, np.ones(3, dtype=bool))
    assert g[0] == pytest.approx(0.9 * 0.3 * 0.1 + 0.5 * 0.1 * 0.5, rel=1e-15)
    # ties within 1e-15: counted, the first reported
    value[1, 1, 1] = 0.32 / 0.5
    g, ties, first = myopic_gains_nb(value, np.ones_like(value), cells, both, pd,
                                     np.ones(3, dtype=bool))
    assert (ties, first) == (2, 0)


def test_steering_breaks_exact_ties_by_the_smaller_turn():
    """steer_nb: the feasible move whose landing point is nearest the goal; two moves landing on
    the same point tie and the smaller |turn| wins; infeasible moves never; none: straight."""
    from swarmsearch.planners.classical import steer_nb

    turns = np.array([-0.6, -0.3, 0.0, 0.3, 0.6])
    land = np.array([[0.0, 1.0], [3.0, 0.0], [2.0, 0.0], [5.0, 5.0], [0.0, 1.0]])
    ok = np.ones(5, dtype=bool)
    assert steer_nb(land, 0.0, 0.0, ok, turns, 2) == 0  # (0, 1) nearest; -0.6 the first of a tie
    land[0] = [9.0, 9.0]
    land[4] = [2.0, 0.0]  # moves 2 and 4 land together: the straight move wins
    assert steer_nb(land, 2.0, 0.1, ok, turns, 2) == 2
    assert steer_nb(land, 2.0, 0.1, np.array([True, True, False, True, True]), turns, 2) == 4
    assert steer_nb(land, 2.0, 0.1, np.zeros(5, dtype=bool), turns, 7) == 7


def test_greedy_in_one_call_plans_as_its_uav_by_uav_loop_ties_included():
    """greedy_fleet_nb (the whole decision in one compiled call, back in Python only for a tie)
    against the loop it replaced: each live UAV scored by greedy_scores_nb, the tie drawn by the
    planner's generator, the winner committed by greedy_commit_nb.  Paper-s2 has exact ties
    (about six an episode), so the tie path runs."""
    from swarmsearch.config import load_scenario
    from swarmsearch.core.sim import Simulator
    from swarmsearch.core.utility import build_context
    from swarmsearch.planners.classical import (
        continuations,
        greedy_commit_nb,
        greedy_fleet_nb,
        greedy_scores_nb,
        init_incumbents_nb,
    )

    sc = load_scenario("paper-s2")
    sim = Simulator(sc, 11, 0, record=False)
    m = sim.model
    new = get_planner_class("greedy")(m, {}, sc.planning, np.random.default_rng(5))
    new.reset()
    rng = np.random.default_rng(5)
    ties = 0
    for _ in range(140):
        obs = sim.observe()
        dec = new.plan(obs)
        h = sc.planning.horizon
        ctx = build_context(m, obs, sc.planning.utility, h, m.tau_hp, m.tau_lp)
        acts, pos, hid, occ = init_incumbents_nb(
            ctx, np.full((m.n_uavs, h), m.straight_action, dtype=np.int64))
        every = continuations(m.n_actions, h, m.straight_action)
        for i in range(m.n_uavs):
            if not ctx.alive[i]:
                continue
            a, p, hh, j = greedy_scores_nb(ctx, i, every, occ, pos, hid)
            best = np.flatnonzero(j >= j.max() - 1e-15)
            ties += best.size > 1
            b = int(best[rng.integers(best.size)]) if best.size > 1 else int(best[0])
            greedy_commit_nb(ctx, occ, acts, pos, hid, i, a[b], p[b], hh[b])
        np.testing.assert_array_equal(dec.extras["plan"], acts)
        # the kernel's own state: the same plans, positions and occupancy counts
        acts2, pos2, hid2, occ2 = init_incumbents_nb(
            ctx, np.full((m.n_uavs, h), m.straight_action, dtype=np.int64))
        i, pick, draws = 0, -1, np.random.default_rng(9)
        while True:
            i, j = greedy_fleet_nb(ctx, every, occ2, acts2, pos2, hid2, i, pick)
            if i < 0:
                break
            best = np.flatnonzero(j >= j.max() - 1e-15)
            pick = int(best[draws.integers(best.size)])
        occ3 = init_incumbents_nb(ctx, acts2)[3]  # the occupancy of the chosen plans, afresh
        np.testing.assert_array_equal(occ2, occ3)
        sim.step(dec.actions)
    assert ties > 0
    # resuming after a tie (here forced, the fleet inside the area): the UAV's incumbent left
    # the occupancy when it was scored, the pick joins it once
    obs = sim.observe()
    ctx = build_context(m, obs, sc.planning.utility, h, m.tau_hp, m.tau_lp)
    acts, pos, hid, occ = init_incumbents_nb(
        ctx, np.full((m.n_uavs, h), m.straight_action, dtype=np.int64))
    a, _, _, j = greedy_scores_nb(ctx, 1, every, occ, pos, hid)  # as a tie at UAV 1 leaves it
    pick = int(np.argsort(j)[-2])  # not the best: the pick is what counts
    assert greedy_fleet_nb(ctx, every, occ, acts, pos, hid, 1, pick)[0] == -1
    np.testing.assert_array_equal(acts[1], a[pick])
    assert (occ > 0).any()
    np.testing.assert_array_equal(occ, init_incumbents_nb(ctx, acts)[3])


def test_myopic_plans_on_a_single_class_model():
    """A model with one sensor class (one pd, carries [N, 1], a one-layer map): myopic scores
    that class only.  (It looped over the model's two class names and read carries[i, 1]:
    an IndexError.)  Same two UAVs as above: UAV 0 takes the hot cell A, UAV 1 the cell B,
    because (1 - pd)·p_A = 0.15 < p_B = 0.2."""
    model = build_model(NX, NY, 2, cell_km=CELL, speed_kmh=100.0, pd=(PD,), pf=(PF,))
    assert np.asarray(model.carries).shape == (2, 1)
    xy = np.array([[2.5, 2.5], [2.5, 3.5]])
    heading = np.array([0.0, 0.0])
    p = np.full((1, NX, NY), 0.001)
    from swarmsearch.planners.classical import candidate_moves

    new_xy, _ = candidate_moves(model, build_observation(model, p, xy, heading))
    land = [[cell_of(*new_xy[i, a]) for a in range(model.n_actions)] for i in range(2)]
    a_shared = next(c for c in land[0] if c in land[1])
    b_only = next(c for c in land[1] if c not in land[0])
    pm = p.reshape(1, -1).copy()
    pm[0, a_shared] = 0.5
    pm[0, b_only] = 0.2
    obs = build_observation(model, pm.reshape(1, NX, NY), xy, heading)
    planner = get_planner_class("myopic")(model, {}, PlanningSpec(), np.random.default_rng(0))
    dec = planner.plan(obs)
    assert land[0][dec.actions[0]] == a_shared
    assert land[1][dec.actions[1]] == b_only


def test_greedy_chooses_the_continuation_whose_hand_computed_utility_is_best():
    """One UAV: greedy's chosen path has the best eq 21 value, by hand, of all its candidate
    continuations (each first move, then straight or the same turn held)."""
    from swarmsearch.core.utility import build_context
    from swarmsearch.planners.classical import continuations, decode_batch_nb

    spec = SPECS["detection-weight-w1"]
    model, obs, p, regions, threats = world(1)
    planning = PlanningSpec(horizon=4, budget=600, utility=spec)
    planner = get_planner_class("greedy")(model, {}, planning, np.random.default_rng(0))
    dec = planner.plan(obs)
    ctx = build_context(model, obs, spec, 4, model.tau_hp, model.tau_lp)
    every = continuations(model.n_actions, 4, model.straight_action)
    acts, pos, _ = decode_batch_nb(ctx, 0, every)
    xy0 = np.asarray(obs.uav_xy, float)
    alive = np.ones(1, bool)
    scores = []
    for r in range(acts.shape[0]):
        paths = np.concatenate([xy0[:, None], pos[r : r + 1]], axis=1)
        scores.append(hand_terms(0, paths, acts[r : r + 1], alive, model.turns,
                                 model.max_turn_rad, p, regions, threats, spec, 1.2)[0])
    chosen = hand_terms(0, dec.paths, dec.extras["plan"], alive, model.turns, model.max_turn_rad,
                        p, regions, threats, spec, 1.2)[0]
    assert chosen == pytest.approx(max(scores), rel=1e-12)
    assert sorted(scores)[-1] - sorted(scores)[-2] > 1e-6  # the map makes the choice unique
