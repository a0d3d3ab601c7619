"""First true detections: the count the paper's curves most likely use (issue 9)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsearch.config import load_scenario
from swarmsearch.io import trace_arrays
from swarmsearch.runner import run_episode


@pytest.mark.parametrize("planner", ["greedy", "oracle"])
def test_first_detection_is_a_detection_on_the_target_cell(planner):
    sc = load_scenario("paper-s2")
    res = run_episode(sc, planner, seed=3, episode=1, steps=80)
    tr = trace_arrays(res)
    det, found = tr["detected_by_step"], tr["found_by_step"]
    assert (np.diff(det) >= 0).all() and (np.diff(found) >= 0).all()
    assert (det >= found).all()
    cell = sc.area.width_km / sc.area.nx
    first_det, first_found = tr["first_detected_step"], tr["first_found_step"]
    assert det[-1] == (first_det >= 0).sum()
    for k, s in enumerate(first_det):
        if s < 0:
            assert first_found[k] < 0
            continue
        if first_found[k] >= 0:
            assert s <= first_found[k]
        # step s's readings: a detection of the target's class on the cell it occupied at s
        ij = np.floor(tr["target_xy"][s, k] / cell).astype(int)
        cls = int(tr["target_class"][k])
        cells, reads = tr["sensed"][s - 1], tr["reading"][s - 1]
        hit = (cells[..., 0] == ij[0]) & (cells[..., 1] == ij[1]) & (reads[..., cls] == 1)
        assert hit.any() or s == first_found[k]
        # and none earlier
        for t in range(s - 1):
            ij_t = np.floor(tr["target_xy"][t + 1, k] / cell).astype(int)
            c_t, r_t = tr["sensed"][t], tr["reading"][t]
            assert not (
                (c_t[..., 0] == ij_t[0]) & (c_t[..., 1] == ij_t[1]) & (r_t[..., cls] == 1)
            ).any()


def test_summary_carries_both_counts():
    s = run_episode(load_scenario("paper-s1"), "greedy", seed=0, steps=30).summary()
    assert len(s["detected_by_step"]) == len(s["found_by_step"]) == 31
    assert len(s["first_detected_step"]) == s["n_targets"]
