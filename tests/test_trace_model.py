"""For every built-in scenario and classical planner the trace obeys the model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmsearch.config import builtin_names, load_scenario
from swarmsearch.core import kinematics as kin
from swarmsearch.io import trace_arrays
from swarmsearch.runner import run_episode

CLASSICAL = ["lawnmower", "greedy", "random", "oracle"]


def check_trace(tr: dict, summary: dict) -> None:
    """The model checks of the simulator issue, on trace arrays."""
    T = tr["tpm_predicted"].shape[0]
    pd, pf = tr["pd"], tr["pf"]
    # --- Bayes (eq 7 / 11) on sensed cells, identity elsewhere, on steps without a rule update
    for t in range(T):
        if tr["rule_update"][t]:
            continue
        pred, post = tr["tpm_predicted"][t], tr["tpm"][t + 1]
        expect = pred.copy()
        cells, reads = tr["sensed"][t], tr["reading"][t]
        C = pred.shape[0]
        det = np.zeros_like(pred)
        miss = np.zeros_like(pred)
        for i in range(cells.shape[0]):
            for f in range(cells.shape[1]):
                m, n = cells[i, f]
                if m < 0:
                    continue
                for c in range(C):
                    r = reads[i, f, c]
                    if r == 1:
                        det[c, m, n] += 1
                    elif r == 0:
                        miss[c, m, n] += 1
                    else:
                        assert not tr["carries"][i, c]
        r = int(tr["exclusion_cells"])
        nx_, ny_ = pred.shape[1:]
        for c in range(C):
            # np.nonzero walks the cells in m * ny + n order, the exclusive update's order
            for m, n in zip(*np.nonzero(det[c] + miss[c]), strict=True):
                p = expect[c, m, n]
                l1 = pd[c] ** det[c, m, n] * (1 - pd[c]) ** miss[c, m, n]
                l0 = pf[c] ** det[c, m, n] * (1 - pf[c]) ** miss[c, m, n]
                z = p * l1 + (1 - p) * l0
                own = p * l1 / z
                if r:  # tpm.update = "exclusive": the block's other cells are scaled by l0 / z
                    for mm in range(max(0, m - r), min(nx_, m + r + 1)):
                        for nn in range(max(0, n - r), min(ny_, n + r + 1)):
                            expect[c, mm, nn] = min(expect[c, mm, nn] * l0 / z, 1 - own)
                expect[c, m, n] = own
        np.testing.assert_allclose(post, expect, rtol=1e-9, atol=1e-14)
    # --- UAV kinematics: speed, turn, airspace
    xy, hd, alive = tr["uav_xy"], tr["uav_heading"], tr["uav_alive"]
    step = tr["speed_kmh"] * tr["dt_s"] / 3600.0
    moved = np.hypot(*(xy[1:] - xy[:-1]).transpose(2, 0, 1))
    live = alive[:-1]
    np.testing.assert_allclose(moved[live], np.broadcast_to(step, moved.shape)[live], rtol=1e-9)
    dh = np.abs(np.asarray(kin.wrap_angle(hd[1:] - hd[:-1])))
    assert (dh[live] <= tr["max_turn_rad"] + 1e-9).all()
    assert kin.inside(xy, tuple(tr["airspace_km"])).all()
    # --- targets keep their speed
    tmove = np.hypot(*(tr["target_xy"][1:] - tr["target_xy"][:-1]).transpose(2, 0, 1))
    np.testing.assert_allclose(
        tmove,
        np.broadcast_to(tr["target_speed_kmh"] * tr["dt_s"] / 3600, tmove.shape),
        rtol=1e-9,
        atol=1e-12,
    )
    cell = float(tr["cell_km"])
    nx, ny = tr["tpm"].shape[-2:]
    assert (tr["target_xy"][..., 0] >= 0).all() and (tr["target_xy"][..., 0] < nx * cell).all()
    assert (tr["target_xy"][..., 1] >= 0).all() and (tr["target_xy"][..., 1] < ny * cell).all()
    # --- found_by_step agrees with the contacts
    fbs = np.asarray(summary["found_by_step"])
    assert len(fbs) == T + 1 and fbs[0] == 0
    true = tr["contact_target"] >= 0
    for k in range(T + 1):
        assert fbs[k] == int((tr["contact_step"][true] <= k).sum())
    for tgt, s in enumerate(summary["first_found_step"]):
        hit = tr["contact_step"][tr["contact_target"] == tgt]
        assert (s is None and hit.size == 0) or (hit.size == 1 and hit[0] == s)
    assert summary["false_contacts"] == int((tr["contact_kind"] == 2).sum())
    # a contact cell crossed the threshold at its step and lies within a cell of its target
    for (m, n), c, s, tgt in zip(
        tr["contact_cell"],
        tr["contact_class"],
        tr["contact_step"],
        tr["contact_target"],
        strict=True,
    ):
        assert tr["tpm"][s, c, m, n] >= 0.9 - 1e-12 or tr["rule_update"][s - 1]
        if tgt >= 0:
            tc = np.floor(tr["target_xy"][s, tgt] / cell)
            assert max(abs(tc[0] - m), abs(tc[1] - n)) <= 1
        # hand-off: the next prediction drops the contact's cell and neighbours to background
        if s < T:
            bg = summary["params"]["prior"]["background"]
            block = tr["tpm_predicted"][s, c, max(0, m - 1) : m + 2, max(0, n - 1) : n + 2]
            assert (block <= bg + 1e-15).all()


@pytest.mark.parametrize("planner", CLASSICAL)
@pytest.mark.parametrize("name", builtin_names())
def test_trace_obeys_model(name, planner):
    sc = load_scenario(name)
    if sc.own_beliefs:  # the trace's map is UAV 0's: it obeys the one-map model in full contact
        sc = sc.with_updates(**{"comms.range_km": "inf"})
    res = run_episode(sc, planner, seed=3, steps=60)
    check_trace(trace_arrays(res), res.summary())


@pytest.mark.slow
@pytest.mark.parametrize("planner", CLASSICAL)
def test_full_episode_paper_s2(planner):
    sc = load_scenario("paper-s2")
    for seed in (0, 1):
        res = run_episode(sc, planner, seed=seed)
        check_trace(trace_arrays(res), res.summary())


def test_paper_prediction_mode_and_swath():
    sc = load_scenario("paper-s2").with_updates(
        **{
            "tpm.prediction": "paper",
            "tpm.tau1": 0.98,
            "fleet.footprint": {"kind": "swath", "alpha_deg": 70.0, "gamma_deg": 25.0},
        }
    )
    res = run_episode(sc, "greedy", seed=2, steps=40)
    tr = trace_arrays(res)
    assert tr["sensed"].shape[2] > 1 and (tr["sensed"][:, :, 1:, 0] >= 0).any()
    check_trace(tr, res.summary())
    # eq 6: an unsensed cell is tau1 times its previous value
    t = 5
    sensed = np.zeros(tr["tpm"].shape[1:], dtype=bool)
    for m, n in tr["sensed"][t].reshape(-1, 2):
        if m >= 0:
            sensed[:, m, n] = True
    np.testing.assert_allclose(tr["tpm_predicted"][t][~sensed], 0.98 * tr["tpm"][t][~sensed])


def test_threat_loss_counts():
    sc = load_scenario("paper-s2").with_updates(
        **{"threats.loss_prob": 1.0, "threats.radius_km": 3.0}
    )
    res = run_episode(sc, "oracle", seed=0, steps=80)
    s = res.summary()
    assert s["uavs_lost"] >= 1 and s["steps_in_threat"] >= s["uavs_lost"]
    tr = trace_arrays(res)
    lost = ~tr["uav_alive"][-1]
    # a lost UAV stays where it was lost and senses nothing afterwards
    i = int(np.flatnonzero(lost)[0])
    t0 = int(np.flatnonzero(~tr["uav_alive"][:, i])[0])
    assert np.allclose(tr["uav_xy"][t0:, i], tr["uav_xy"][t0, i])
    assert (tr["sensed"][t0:, i] == -1).all()
    check_trace(tr, s)


def test_separation_counted():
    sc = load_scenario("paper-s1").with_updates(**{"fleet.min_separation_km": 0.2})
    s = run_episode(sc, "lawnmower", seed=0, steps=5).summary()
    assert s["min_separation_km"] == pytest.approx(0.1) and s["separation_violations"] >= 3
    assert math.isfinite(s["min_separation_km"])
