"""SimBatch: several compiled simulators stepped in one call equal the NumPy reference step.

The reference is an independent implementation (``Simulator(..., backend="numpy")``, the NumPy
step), flown with the actions an oracle chose in it (so contacts are declared, the rules fire
and the threat disks grow); the batch replays those actions slot by slot."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsearch.config import load_scenario
from swarmsearch.core.sim import SimBatch, Simulator
from swarmsearch.runner import run_episode
from tests.test_step_kernel import assert_same_episode

STEPS = 50


def _references(sc, episodes, **kw):
    return [run_episode(sc, "oracle", seed=3, episode=e, steps=STEPS, backend="numpy", **kw).sim
            for e in episodes]


def _batch(sc, episodes, record):
    sims = [Simulator(sc, 3, e, steps=STEPS, record=record) for e in episodes]
    batch = SimBatch(len(sims))
    for k, s in enumerate(sims):
        s._threats = np.zeros((0, 3))  # no room: the first disk makes the step ask for more
        batch.set(k, s)
    return sims, batch


def _fly(sims, batch, refs, skip=None):
    """Replay each reference's actions through the batch; slot ``skip`` sits out every third
    call (its map carried into the next buffer, as the caller must)."""
    e = len(sims)
    maps = np.zeros((2, e, *sims[0].tpm.shape))
    for k, s in enumerate(sims):
        maps[0, k] = s.tpm
    cells = np.full((e, *sims[0]._cells.shape), -7, dtype=np.int64)
    done = [0] * e
    cur = 0
    call = 0
    events = 0
    while min(done) < STEPS:
        go = [k for k in range(e) if done[k] < STEPS and not (k == skip and call % 3 == 1)]
        acts = np.zeros((e, len(sims[0].uav_xy)), dtype=np.int64)
        for k in go:
            acts[k] = refs[k].rec["action"][done[k]]
        for k in set(range(e)) - set(go):
            maps[1 - cur, k] = maps[cur, k]
        infos = batch.step(np.array(go, dtype=np.int64), acts, maps[cur], maps[1 - cur], cells)
        for k, info in zip(go, infos, strict=True):
            done[k] += 1
            assert sims[k].tpm is not None and np.shares_memory(sims[k].tpm, maps[1 - cur, k])
            np.testing.assert_array_equal(sims[k].tpm, refs[k].rec["tpm"][done[k]])
            np.testing.assert_array_equal(cells[k], refs[k].rec["sensed"][done[k] - 1])
            np.testing.assert_array_equal(sims[k].sensed_cells, cells[k])
            if done[k] == STEPS:  # the next state's feasible actions (the reference's last)
                np.testing.assert_array_equal(sims[k].feasible(), refs[k].feasible())
            if info is not None:
                events += 1
                assert info.new_contacts or info.lost or sims[k].record
        cur = 1 - cur
        call += 1
    return events


@pytest.mark.parametrize("name", ["paper-s2", "paper-s3"])
def test_batch_equals_the_reference_recorded(name):
    sc = load_scenario(name)
    refs = _references(sc, [0, 1, 2])
    sims, batch = _batch(sc, [0, 1, 2], record=True)
    _fly(sims, batch, refs, skip=1)
    for a, b in zip(sims, refs, strict=True):
        assert_same_episode(a, b)
        assert a.contacts, "the oracle declares: contacts, rules and threat disks are tested"
        assert b.rule_events or name != "paper-s3"


def test_batch_equals_the_reference_unrecorded_fast_path():
    """Without a record, steps with no contact take the batch's short path."""
    sc = load_scenario("paper-s2")
    refs = _references(sc, [4, 5])
    sims, batch = _batch(sc, [4, 5], record=False)
    events = _fly(sims, batch, refs)
    assert 0 < events < 2 * STEPS
    for a, b in zip(sims, refs, strict=True):
        assert a.contacts == b.contacts
        assert a.t == b.t == STEPS
        for k in ("first_found", "first_detected", "found_series", "detected_series",
                  "false_series", "search_mask", "uav_xy", "uav_heading", "path_km"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
        assert a.steps_in_threat == b.steps_in_threat


def test_set_replaces_a_slot_and_bad_simulators_are_refused():
    sc = load_scenario("paper-s2")
    sims = [Simulator(sc, 0, e, record=False) for e in range(2)]
    batch = SimBatch(2)
    with pytest.raises(RuntimeError, match="every slot"):
        batch.step(np.array([0]), np.zeros((2, 4), dtype=np.int64), np.zeros((2, 2, 40, 40)),
                   np.zeros((2, 2, 40, 40)), np.zeros((2, 4, 1, 2), dtype=np.int64))
    for k, s in enumerate(sims):
        batch.set(k, s)
    new = Simulator(sc, 0, 9, record=False)
    old_map = sims[1].tpm.copy()
    batch.set(1, new)
    assert batch.sims[1] is new
    maps = np.stack([np.stack([s.tpm for s in batch.sims]), np.zeros((2, *new.tpm.shape))])
    cells = np.zeros((2, *new._cells.shape), dtype=np.int64)
    acts = np.zeros((2, len(sc.uavs)), dtype=np.int64)
    batch.step(np.array([1], dtype=np.int64), acts, maps[0], maps[1], cells)
    ref = Simulator(sc, 0, 9, record=False)
    ref.step(acts[1])
    np.testing.assert_array_equal(new.tpm, ref.tpm)
    assert sims[1].t == 0 and sims[0].t == 0  # the replaced one kept its own state
    np.testing.assert_array_equal(sims[1].tpm, old_map)
    alone = Simulator(sc, 0, 1, record=False)
    sims[1].step(acts[0])
    alone.step(acts[0])
    np.testing.assert_array_equal(sims[1].tpm, alone.tpm)
    with pytest.raises(ValueError, match="compiled"):
        batch.set(0, Simulator(sc, 0, 0, backend="numpy"))
    # another scenario on the same grid is fine (its parameters live in its own pools) ...
    batch.set(0, Simulator(load_scenario("paper-s3"), 0, 0))
    with pytest.raises(ValueError, match="heading bins"):  # ... other shares are not
        batch.set(0, Simulator(sc.with_updates(**{"tpm.heading_bins": 4}), 0, 0))
    with pytest.raises(ValueError, match="at least one"):
        SimBatch(0)
