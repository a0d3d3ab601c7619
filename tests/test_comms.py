"""Own beliefs (``[comms] belief = "own"``): a map per UAV fused over links of limited range.

The exactness claim (a fleet in full contact holds the shared map bit for bit, on every built-in
scenario and planner), the compiled per-UAV step against its NumPy reference, the exchange's
arithmetic by hand, late readings replayed in step order, and the measures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsearch.config import ScenarioError, builtin_names, load_scenario
from swarmsearch.core.comms import (
    HEADER_BYTES,
    READING_BYTES,
    consensus_round,
    flood,
    link_matrix,
    metropolis_weights,
)
from swarmsearch.core.sim import Simulator
from swarmsearch.planners import planner_names
from swarmsearch.runner import run_episode

FULL = {"comms.belief": "own", "comms.range_km": "inf", "comms.fusion": "readings"}


def own(name: str, **changes) -> object:
    return load_scenario(name).with_updates(**{**FULL, **changes})


# ---------------------------------------------------------------- exactness in full contact
@pytest.mark.parametrize("planner", planner_names())
@pytest.mark.parametrize("name", builtin_names())
def test_full_contact_readings_equal_the_shared_belief_bit_for_bit(name, planner):
    """range larger than the area, no loss, every step: every UAV's map is the shared map,
    and the fleet flies the shared trajectories (array_equal)."""
    steps = 14
    sc = load_scenario(name).with_updates(**{"comms.belief": "shared"})
    a = run_episode(sc, planner, seed=3, episode=1, steps=steps)
    b = run_episode(sc.with_updates(**FULL), planner, seed=3, episode=1, steps=steps)
    ra, rb = a.sim.rec, b.sim.rec
    for k in ("uav_xy", "uav_heading", "uav_alive", "sensed", "reading", "regions"):
        np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)
    for u in range(len(sc.uavs)):
        np.testing.assert_array_equal(ra["tpm"], rb["tpm_uav"][:, u], err_msg=f"uav {u}")
        np.testing.assert_array_equal(ra["regions"], rb["regions_uav"][:, u], err_msg=f"uav {u}")
    np.testing.assert_array_equal(a.sim.first_found, b.sim.first_found)
    np.testing.assert_array_equal(a.sim.first_detected, b.sim.first_detected)
    assert a.sim.contacts == b.sim.contacts
    assert a.sim.false_contacts == b.sim.false_contacts
    assert float(b.sim.own.disagreement.max()) == 0.0
    assert float(b.sim.own.staleness.max()) == 0.0


def test_full_contact_holds_over_a_whole_episode_with_declarations_and_rules():
    """200 steps of paper-s2 with lookahead: contacts are declared and the rules fire, and
    every UAV's map stays the shared one."""
    sc = load_scenario("paper-s2")
    a = run_episode(sc, "greedy", seed=0, episode=2)
    b = run_episode(sc.with_updates(**FULL), "greedy", seed=0, episode=2)
    assert a.sim.contacts and a.sim.rule_events
    np.testing.assert_array_equal(a.sim.rec["uav_xy"], b.sim.rec["uav_xy"])
    for u in range(4):
        np.testing.assert_array_equal(a.sim.rec["tpm"], b.sim.rec["tpm_uav"][:, u])
        assert b.sim.own.contacts[u] == a.sim.contacts
    assert a.sim.contacts == b.sim.contacts
    # the first detections come from own beliefs' physics-only step (none by step 14 above)
    assert (a.sim.first_detected >= 0).any()
    np.testing.assert_array_equal(a.sim.first_detected, b.sim.first_detected)
    np.testing.assert_array_equal(a.sim.detected_series, b.sim.detected_series)
    s = b.summary()["comms"]
    assert s["merged_declarations"] == 3 * len(a.sim.contacts)
    assert s["declarations"] == [len(a.sim.contacts)] * 4


# ---------------------------------------------------------------- compiled == reference
CASES = [
    ("paper-s2", {"comms.range_km": 2.0}),
    ("paper-s2", {"comms.range_km": 1.0, "comms.loss": 0.3, "comms.relay": True}),
    ("paper-s2", {"comms.range_km": 3.0, "comms.period": 3}),
    ("paper-s2", {"comms.range_km": "none"}),
    ("paper-s2", {"comms.range_km": 2.0, "comms.fusion": "consensus"}),
    ("paper-s1", {"comms.range_km": 1.5, "tpm.update": "independent",
                  "tpm.prediction": "diffusion"}),
    ("paper-s3", {"comms.range_km": 4.0, "tpm.prediction": "paper", "comms.loss": 0.5}),
]


@pytest.mark.parametrize(("name", "changes"), CASES,
                         ids=[f"{n}-{i}" for i, (n, _) in enumerate(CASES)])
def test_compiled_own_step_equals_the_numpy_reference(name, changes):
    sc = own(name, **changes)
    a = run_episode(sc, "greedy", seed=5, episode=0, steps=60)
    b = run_episode(sc, "greedy", seed=5, episode=0, steps=60, backend="numpy")
    for k in ("uav_xy", "uav_heading", "sensed", "reading", "tpm_uav", "heard", "links",
              "messages", "bytes", "regions", "tpm_predicted"):
        np.testing.assert_array_equal(a.sim.rec[k], b.sim.rec[k], err_msg=k)
    assert a.sim.contacts == b.sim.contacts
    np.testing.assert_array_equal(a.sim.first_detected, b.sim.first_detected)
    np.testing.assert_array_equal(a.sim.detected_series, b.sim.detected_series)
    for u in range(len(sc.uavs)):
        assert a.sim.own.contacts[u] == b.sim.own.contacts[u]
    assert a.summary()["comms"] == b.summary()["comms"]
    np.testing.assert_array_equal(a.sim.own.disagreement, b.sim.own.disagreement)


def test_limited_range_makes_maps_differ_and_costs_nothing_to_the_physics():
    """At 1 km the UAVs drift apart: the maps disagree, staleness grows, but the world (the
    targets, the readings a UAV takes where it flies) is the shared episode's world."""
    sc = own("paper-s2", **{"comms.range_km": 1.0})
    r = run_episode(sc, "greedy", seed=1, episode=0, steps=80)
    own_ = r.sim.own
    assert own_.disagreement[80] > 0.0
    assert own_.staleness_max.max() > 5
    shared = run_episode(load_scenario("paper-s2"), "greedy", seed=1, episode=0, steps=80)
    np.testing.assert_array_equal(r.sim.rec["target_xy"], shared.sim.rec["target_xy"])


# ---------------------------------------------------------------- late readings
def _drive(sc, steps: int, backend: str = "numba") -> Simulator:
    sim = Simulator(sc, seed=2, episode=0, steps=steps, backend=backend)
    rng = np.random.default_rng(0)
    while not sim.done:
        feas = sim.feasible()
        acts = np.array([rng.choice(np.flatnonzero(f)) if f.any() else 0 for f in feas])
        sim.step(acts)
    return sim


def test_late_readings_are_applied_once_in_step_order():
    """period 2: a UAV hears the others' odd-step readings one step late.  With the
    independent update (likelihoods multiply, in any order) and no declarations, after each
    exchange every UAV's map equals the shared map of the same flight to rounding: each
    reading counted once, none lost.  Between exchanges a UAV knows only its own readings."""
    base = load_scenario("paper-s1").with_updates(**{
        "tpm.update": "independent", "tpm.prediction": "diffusion",
        "tpm.confirm_threshold": 0.9999})
    sc = base.with_updates(**{**FULL, "comms.period": 2})
    a = _drive(base, 30)
    b = _drive(sc, 30)
    np.testing.assert_array_equal(a.rec["uav_xy"], b.rec["uav_xy"])
    for t in range(2, 31, 2):
        for u in range(4):
            np.testing.assert_allclose(b.rec["tpm_uav"][t, u], a.rec["tpm"][t], rtol=1e-10,
                                       atol=1e-15, err_msg=f"step {t} uav {u}")
    odd = b.rec["tpm_uav"][7]
    assert not np.array_equal(odd[0], odd[1])  # between exchanges the maps differ
    assert (b.rec["heard"][7][~np.eye(4, dtype=bool)] == 6).all()


# ---------------------------------------------------------------- the exchange by hand
def test_link_matrix_is_strictly_closer_than_the_range():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.5, 0.0]])
    alive = np.array([True, True, True])
    lk = link_matrix(xy, alive, 2.0)
    assert lk.tolist() == [[False, True, False], [True, False, True], [False, True, False]]
    assert not link_matrix(xy, alive, 1.0)[0, 1]  # exactly at the range: no link
    assert link_matrix(xy, alive, math.inf).sum() == 6
    assert link_matrix(xy, alive, 0.0).sum() == 0
    assert link_matrix(xy, np.array([True, False, True]), math.inf).sum() == 2


def test_flood_one_hop_and_relay_by_hand():
    """A chain 0 - 1 - 2 at step 5; UAV 0 knows itself to step 5, 1 to 5, 2 to 5, and the
    others only to step 3.  cum_reads: 2 readings per UAV per step."""
    n = 3
    heard = np.full((n, n), 3)
    np.fill_diagonal(heard, 5)
    delivered = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    cum = np.arange(6)[:, None] * 2 * np.ones((1, n), dtype=np.int64)
    plan = np.array([7, 7, 0])
    h1, msgs, nbytes = flood(heard, delivered, False, cum, plan, 2, 1600)
    # one hop: 1 hears 0 and 2 up to 5; 0 and 2 hear 1 up to 5 but not each other
    assert h1.tolist() == [[5, 5, 3], [5, 5, 5], [3, 5, 5]]
    assert msgs.tolist() == [1, 2, 1]
    # 0 -> 1: origin 0's steps 4..5 (4 readings); 1 -> 0 and 1 -> 2: origin 1's (4 each)
    hdr = HEADER_BYTES + 4 * n
    assert nbytes.tolist() == [4 * READING_BYTES + hdr + 8 * 7,
                               2 * (4 * READING_BYTES + hdr + 8 * 7),
                               4 * READING_BYTES + hdr]
    h2, msgs2, nbytes2 = flood(heard, delivered, True, cum, plan, 2, 1600)
    assert (h2 == 5).all()  # the component knows everything after the relay
    # round 2: 1 relays origin 2's readings to 0 and origin 0's to 2
    assert msgs2.tolist() == [1, 4, 1]
    assert nbytes2[1] == 2 * (4 * READING_BYTES + hdr + 8 * 7) + 2 * (4 * READING_BYTES + hdr
                                                                     + 8 * 7)


def test_metropolis_weights_by_hand():
    links = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    w = metropolis_weights(links)
    np.testing.assert_allclose(w, [[2 / 3, 1 / 3, 0], [1 / 3, 1 / 3, 1 / 3], [0, 1 / 3, 2 / 3]])


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(0, 2**31 - 1))
def test_consensus_keeps_the_mean_log_odds_and_isolated_maps(n, seed):
    rng = np.random.default_rng(seed)
    links = np.triu(rng.random((n, n)) < 0.5, 1)
    links = links | links.T
    tpm = rng.uniform(0.01, 0.99, size=(n, 2, 3, 3))
    out = consensus_round(tpm, metropolis_weights(links), np.ones(n, dtype=bool))
    lo = np.log(tpm) - np.log1p(-tpm)
    lo2 = np.log(out) - np.log1p(-out)
    np.testing.assert_allclose(lo2.mean(axis=0), lo.mean(axis=0), atol=1e-9)
    alone = ~links.any(axis=1)
    np.testing.assert_array_equal(out[alone], tpm[alone])


# ---------------------------------------------------------------- measures
def test_alone_every_uav_is_as_stale_as_the_episode_and_sends_nothing():
    sc = own("paper-s2", **{"comms.range_km": "none"})
    r = run_episode(sc, "greedy", seed=0, episode=0, steps=20)
    o = r.sim.own
    np.testing.assert_array_equal(o.staleness[1:21], np.arange(1, 21))
    s = r.summary()["comms"]
    assert s["messages_per_uav_step"] == 0 and s["bytes_per_uav_step"] == 0
    assert s["staleness_max"] == 20


def test_full_contact_message_count_and_bytes():
    """Every pair linked: N(N-1) messages per exchange; each carries the header, the
    knowledge vector, the sender's last plan and its readings of the step (two classes per
    sensed cell; UAVs 2 and 3 start in the turning margin and sense nothing at first)."""
    sc = own("paper-s2")
    r = run_episode(sc, "greedy", seed=0, episode=0, steps=10)
    o = r.sim.own
    assert (r.sim.rec["messages"] == 3).all()
    for t in range(10):
        for u in range(4):
            plan = o.plan_log[t][u]
            reads = int((r.sim.rec["reading"][t, u] >= 0).sum())
            per_msg = HEADER_BYTES + 4 * 4 + 8 * len(plan) + READING_BYTES * reads
            assert r.sim.rec["bytes"][t, u] == 3 * per_msg, (t, u)
    assert o.summary(10)["bytes_per_uav_step"] == r.sim.rec["bytes"].sum() / 40


def test_summary_and_trace_carry_the_measures():
    sc = own("paper-s2", **{"comms.range_km": 2.0})
    r = run_episode(sc, "greedy", seed=0, episode=0, steps=30)
    s = r.summary()["comms"]
    for k in ("messages_per_uav_step", "bytes_per_uav_step", "disagreement_mean",
              "staleness_mean", "staleness_max", "map_bytes_per_uav", "uav_first_found_step"):
        assert k in s
    rec = r.sim.rec
    # staleness from the trace: t - heard over ordered pairs
    t = 30
    lag = t - rec["heard"][t]
    assert s["staleness_max"] >= lag[~np.eye(4, dtype=bool)].max()
    assert rec["messages"].sum() == sum(s["messages"])
    m = rec["tpm_uav"][t]
    mean = m.mean(axis=0)
    assert r.sim.own.disagreement[t] == pytest.approx(np.abs(m - mean).sum() / 4)


def test_shared_summary_says_shared():
    r = run_episode(load_scenario("paper-s2"), "greedy", steps=3)
    assert r.summary()["comms"] == {"belief": "shared"}
    assert r.sim.own is None


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize(("key", "value", "named"), [
    ("comms.range_km", 0, "range_km"),
    ("comms.range_km", -2.0, "range_km"),
    ("comms.range_km", "far", "range_km"),
    ("comms.fusion", "vote", "fusion"),
    ("comms.loss", 1.5, "loss"),
    ("comms.loss", -0.1, "loss"),
    ("comms.period", 0, "period"),
    ("comms.belief", "mine", "belief"),
    ("comms.relay", "maybe", "relay"),
])
def test_bad_comms_values_name_the_field(key, value, named):
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-s2").with_updates(**{key: value})
    assert any(named in p for p, _, _ in info.value.problems), info.value.problems


def test_relay_with_consensus_is_refused():
    with pytest.raises(ScenarioError, match="relay"):
        load_scenario("paper-s2").with_updates(**{"comms.relay": True,
                                                  "comms.fusion": "consensus"})


def test_range_words_and_the_fleet_default():
    sc = load_scenario("paper-s2")
    assert sc.with_updates(**{"comms.belief": "own"}).comms.link_range_km(30.0) == 30.0
    assert math.isinf(sc.with_updates(**{"comms.range_km": "INF"}).comms.link_range_km(30.0))
    assert sc.with_updates(**{"comms.range_km": "none"}).comms.link_range_km(30.0) == 0.0
    assert sc.comms is None and "comms" not in sc.to_dict()  # unset: the file as before


def test_cli_refuses_bad_comms_values_exit_2_naming_the_field(tmp_path):
    from click.testing import CliRunner

    from swarmsearch.cli import main

    cases = [
        (["comms.range_km=0"], "comms.range_km"),
        (["comms.range_km=-3"], "comms.range_km"),
        (['comms.fusion="vote"'], "comms.fusion"),
        (["comms.loss=1.5"], "comms.loss"),
        (["comms.period=0"], "comms.period"),
        (['comms.fusion="consensus"', "comms.relay=true"], "relay"),
    ]
    for sets, named in cases:
        args = ["run", "paper-s2", "--steps", "2", "--out", str(tmp_path / "out")]
        for s in sets:
            args += ["--set", s]
        r = CliRunner().invoke(main, args, catch_exceptions=False)
        assert r.exit_code == 2, (sets, r.output)
        assert named in r.output and "Traceback" not in r.output, (sets, r.output)
    assert not (tmp_path / "out").exists()


def test_cli_runs_own_beliefs_and_writes_the_measures(tmp_path):
    import json

    from click.testing import CliRunner

    from swarmsearch.cli import main
    from swarmsearch.io import load_trace

    r = CliRunner().invoke(main, ["run", "paper-s2-comms", "-p", "greedy", "--steps", "12",
                                  "--out", str(tmp_path / "o")], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["comms"]["belief"] == "own" and s["comms"]["range_km"] == 5.0
    tr = load_trace(tmp_path / "o" / "trace.npz")
    assert tr["tpm_uav"].shape[:2] == (13, 4)
    assert tr["messages"].sum() == sum(s["comms"]["messages"])


def test_report_section_pairs_each_range_with_the_shared_level(tmp_path):
    """A small comms-range sensitivity, then the report: its table's paired differences are
    the per-episode differences against the shared level, computed here from the episodes."""
    from swarmsearch.experiments import open_store
    from swarmsearch.experiments.report import write_report
    from swarmsearch.experiments.report.comms import comms_table
    from swarmsearch.experiments.sensitivity import run_sensitivity

    run_sensitivity(["paper-s2-comms"], ["greedy"],
                    ["comms.belief=shared", 'comms.range_km="inf",1'], 3,
                    tmp_path / "store", tmp_path / "sens", steps=40, at=[40], workers=1)
    store = open_store(tmp_path / "store")
    ep = store.read_episodes()
    tab = comms_table(store.spec, ep)
    assert tab["level"].tolist() == ["shared", "∞", "5 km", "1 km"]
    name = {lvl: sc for lvl, sc in zip(tab["level"], tab["scenario"], strict=True)}
    base = ep[ep["scenario"] == name["shared"]].set_index("episode")
    for lvl in ("∞", "5 km", "1 km"):
        mine = ep[ep["scenario"] == name[lvl]].set_index("episode")
        row = tab[tab["level"] == lvl].iloc[0]
        for count, col in (("declared", "found"), ("detected", "detected")):
            diff = (mine[col] - base[col]).to_numpy(dtype=float)
            assert row[f"{count}_diff"] == pytest.approx(diff.mean())
            assert row[count] == pytest.approx(mine[col].mean())
    inf = tab[tab["level"] == "∞"].iloc[0]
    assert inf["declared_diff"] == 0.0 and inf["detected_diff"] == 0.0  # full contact = shared
    assert inf["disagreement_mean"] == 0.0 and inf["staleness_mean"] == 0.0
    path = write_report(store, tmp_path / "rep", examples=False)
    text = path.read_text()
    assert "## Communication range: a map per UAV" in text
    assert (tmp_path / "rep" / "figures" / "comms_range.png").stat().st_size > 1000
    assert (tmp_path / "rep" / "tables" / "comms.csv").exists()


def test_rl_envs_refuse_own_beliefs_only_where_one_map_is_needed():
    """The PettingZoo env flies own beliefs (each agent its own map, tests/test_env.py); the
    centralised views, which would need one map, refuse them naming the setting."""
    pytest.importorskip("pettingzoo")
    import swarmsearch.env as se

    env = se.parallel_env("paper-s2-comms", max_steps=3)
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents)
    with pytest.raises(ValueError, match="comms.belief = 'own'"):
        env.state()
    with pytest.raises(ValueError, match="comms.belief = 'own'"):
        se.SearchEnv("paper-s2-comms")


def test_a_uav_places_the_others_along_the_plans_they_sent():
    """period 3: between exchanges UAV 0 places each other UAV along the plan it sent with its
    last message (the plan made the step before that message; index 1 is the pose heard).
    greedy's plans are mostly flown, so the believed poses are often exact and on average
    nearer the truth than the last pose heard."""
    from swarmsearch.runner import build_planner, decide_own, own_planners

    sc = own("paper-s2", **{"comms.period": 3})
    sim = Simulator(sc, 0, 0, steps=40)
    fleet = own_planners(sim, build_planner(sc, "greedy", 0, 0, sim=sim))
    err, err_stale = [], []
    for t in range(40):
        if t % 3 and t > 3:
            obs = sim.observe(uav=0)
            heard = sim.own.heard[0, 1:]
            assert (heard == t - t % 3).all()
            stale = sim.own.pose_log[heard, [1, 2, 3], :2]
            err.append(np.abs(np.asarray(obs.uav_xy)[1:] - sim.uav_xy[1:]).max())
            err_stale.append(np.abs(stale - sim.uav_xy[1:]).max())
            np.testing.assert_array_equal(obs.uav_xy[0], sim.uav_xy[0])  # itself: exact
        sim.step(decide_own(sim, fleet, t).actions)
    assert np.mean(np.array(err) < 1e-9) > 0.3
    assert np.mean(err) < 0.7 * np.mean(err_stale)


def test_fuse_consensus_on_a_users_fleet_by_hand():
    """Two linked maps (one link each: w = 1/2) meet at the mean of their log-odds: 0.2 and
    0.8 give 0.5, 0.5 and 0.9 give logit⁻¹((0 + log 9) / 2) = 0.75; a third, unlinked map is
    untouched."""
    import swarmsearch

    a = swarmsearch.BeliefMap(np.array([[0.2, 0.5]]), pd=0.9, pf=0.05)
    b = swarmsearch.BeliefMap(np.array([[0.8, 0.9]]), pd=0.9, pf=0.05)
    c = swarmsearch.BeliefMap(np.array([[0.3, 0.3]]), pd=0.9, pf=0.05)
    links = np.array([[False, True, False], [True, False, False], [False, False, False]])
    swarmsearch.fuse_consensus([a, b, c], links)
    np.testing.assert_allclose(a.map, [[0.5, 0.75]])
    np.testing.assert_allclose(b.map, [[0.5, 0.75]])
    np.testing.assert_array_equal(c.map, [[0.3, 0.3]])
    with pytest.raises(ValueError, match="symmetric"):
        swarmsearch.fuse_consensus([a, b], np.array([[False, True], [False, False]]))
    with pytest.raises(ValueError, match="bool"):
        swarmsearch.fuse_consensus([a, b], np.ones((3, 3)))


# ---------------------------------------------------------------- a user's fleet: readings
def _fusion_world():
    """A world where the simulator's own maps change only by prediction and readings: no
    declarations (a threshold no posterior reaches here), no rules, no threats."""
    return own("paper-s2", **{"comms.range_km": 2.0, "tpm.confirm_threshold": 0.999999,
                              "association.enabled": False, "threats.enabled": False})


def _user_maps(sim: Simulator) -> list:
    import swarmsearch

    sc, m = sim.scenario, sim.model
    tp = sc.tpm
    speed = tp.diffusion_speed_kmh
    if speed is None:
        speed = max(f.speed_kmh for f in sc.formations)
    return [swarmsearch.BeliefMap(sim.prior.copy(), pd=m.pd, pf=m.pf, prediction="headings",
                                  target_speed_kmh=speed, dt_s=m.dt_s, cell_km=m.cell_km,
                                  heading_bins=tp.heading_bins,
                                  shares="float32" if sim._layers.dtype == np.float32
                                  else "float64", update="exclusive",
                                  exclusion_cells=tp.exclusion_cells)
            for _ in range(m.n_uavs)]


def _step_readings(sim: Simulator, s: int) -> tuple[list, list]:
    own_ = sim.own
    cells, reads = [], []
    for w in range(sim.model.n_uavs):
        cw, rw = own_.log_cells[s, w], own_.log_reads[s, w]
        ok = cw[:, 0] >= 0
        cells.append(cw[ok])
        reads.append(rw[ok])
    return cells, reads


def test_readings_fusion_of_a_users_fleet_equals_the_simulators_own_maps_bit_for_bit():
    """ReadingsFusion over BeliefMaps (NumPy prediction and update, the public API), fed the
    simulator's own readings and delivered links, holds each UAV's map of the compiled
    simulator at 2 km, step by step (late readings included: the links come and go)."""
    import swarmsearch

    sim = Simulator(_fusion_world(), 5, 2, record=True, steps=60)
    maps = _user_maps(sim)
    fusion = swarmsearch.ReadingsFusion(maps)
    rng = np.random.default_rng(0)
    late = 0
    for t in range(60):
        feas = sim.feasible()
        acts = np.array([rng.choice(np.flatnonzero(f)) for f in feas])
        sim.step(acts)
        cells, reads = _step_readings(sim, t + 1)
        before = fusion.heard.copy()
        fusion.step(cells, reads, links=sim.rec["links"][t])
        late += int(((fusion.heard > before) & (before + 1 < t + 1)).sum())
        for u in range(len(maps)):
            np.testing.assert_array_equal(maps[u].layers, sim.own.tpm[u], err_msg=f"{t} {u}")
        np.testing.assert_array_equal(fusion.heard, sim.own.heard)
    assert late > 0  # some readings came late, and matched
    assert not sim.contacts  # nothing declared: the maps changed by prediction and readings
    np.testing.assert_array_equal(fusion.messages, sim.own.messages)
    np.testing.assert_array_equal(fusion.bytes, sim.own.bytes)


def test_readings_fusion_by_hand_full_contact_none_and_a_late_link():
    """Full contact: every map is one BeliefMap given all readings; no links: each map its
    UAV's alone; a link at step 3 (no relay): UAV 0 applies UAV 1's steps 1 and 2 on its map as
    it stands, in order, then predicts and applies both UAVs' step 3."""
    import swarmsearch

    def fresh():
        return swarmsearch.BeliefMap(np.full((6, 6), 0.1), pd=0.9, pf=0.1, diffusion=0.2,
                                     update="exclusive")

    seq = [([[[1, 1]], [[4, 4]]], [[1], [0]]), ([[[2, 2]], [[4, 3]]], [[0], [1]]),
           ([[[3, 3]], [[0, 5]]], [[1], [1]])]
    full = ~np.eye(2, dtype=bool)
    none = np.zeros((2, 2), dtype=bool)
    # full contact
    maps = [fresh(), fresh()]
    one = fresh()
    fusion = swarmsearch.ReadingsFusion(maps)
    for cells, reads in seq:
        fusion.step(cells, reads, links=full)
        one.predict().update(np.concatenate(cells), np.concatenate(reads))
        for b in maps:
            np.testing.assert_array_equal(b.layers, one.layers)
    # no links
    maps = [fresh(), fresh()]
    solo = [fresh(), fresh()]
    fusion = swarmsearch.ReadingsFusion(maps)
    for cells, reads in seq:
        fusion.step(cells, reads, links=none)
        for u in range(2):
            solo[u].predict().update(cells[u], reads[u])
            np.testing.assert_array_equal(maps[u].layers, solo[u].layers)
    # a one-way link at step 3: 1 -> 0
    maps = [fresh(), fresh()]
    by_hand = fresh()
    fusion = swarmsearch.ReadingsFusion(maps)
    one_way = np.array([[False, False], [True, False]])
    for i, (cells, reads) in enumerate(seq):
        fusion.step(cells, reads, links=one_way if i == 2 else none)
    for i in range(2):
        by_hand.predict().update(seq[i][0][0], seq[i][1][0])
    by_hand.update(seq[0][0][1], seq[0][1][1]).update(seq[1][0][1], seq[1][1][1])
    by_hand.predict().update(np.concatenate(seq[2][0]), np.concatenate(seq[2][1]))
    np.testing.assert_array_equal(maps[0].layers, by_hand.layers)
    np.testing.assert_array_equal(fusion.heard, [[3, 3], [0, 3]])
    with pytest.raises(ValueError, match="one entry per UAV"):
        fusion.step([[[1, 1]]], [[1]], links=none)
    with pytest.raises(ValueError, match=r"\[2, 2\] bool"):
        fusion.step(seq[0][0], seq[0][1], links=np.ones((2, 2)))
    with pytest.raises(ValueError, match="readings of UAV 1"):
        fusion.step([[[1, 1]], [[2, 2]]], [[1], [1, 0]], links=none)


def test_readings_fusion_relays_over_a_chain():
    """0 - 1 - 2 in a chain at step 1: with relay, 0 holds 2's readings at once; without, only
    1's."""
    import swarmsearch

    chain = np.array([[False, True, False], [True, False, True], [False, True, False]])
    for relay, want in ((True, [1, 1, 1]), (False, [1, 1, 0])):
        maps = [swarmsearch.BeliefMap(np.full((4, 4), 0.2), pd=0.9, pf=0.1) for _ in range(3)]
        fusion = swarmsearch.ReadingsFusion(maps, relay=relay)
        fusion.step([[[0, 0]], [[1, 1]], [[3, 3]]], [[1], [1], [1]], links=chain)
        np.testing.assert_array_equal(fusion.heard[0], want)
        assert (maps[0].map[3, 3] > 0.2) == bool(want[2])


def test_trace_carries_each_uavs_rule_regions():
    """Out of contact each UAV's rules fire on its own contacts: the record keeps every UAV's
    regions (UAV 0's are the simulator's ``regions``), and they differ between UAVs."""
    sc = own("paper-s2", **{"comms.range_km": 0.5})
    r = run_episode(sc, "greedy", seed=0, episode=0, steps=160)
    rec, o = r.sim.rec, r.sim.own
    np.testing.assert_array_equal(rec["regions_uav"][:, 0], rec["regions"])
    np.testing.assert_array_equal(rec["regions_uav"][-1], o.regions)
    fired = [u for u in range(4) if rec["regions_uav"][:, u].any()]
    assert fired, "no UAV's rule fired in 160 steps"
    assert any(not np.array_equal(rec["regions_uav"][:, u], rec["regions_uav"][:, v])
               for u in range(4) for v in range(u))
