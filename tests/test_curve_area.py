"""The area under a discovery curve and the paired planner difference (issue 20, item 0),
against hand-computed values."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from swarmsearch.experiments import stats


def steps_table(curves: dict[tuple[str, int], list[int]], column: str = "found") -> pd.DataFrame:
    rows = [{"scenario": "s", "planner": p, "episode": e, "step": t, column: v}
            for (p, e), c in curves.items() for t, v in enumerate(c, start=1)]
    return pd.DataFrame(rows)


def test_area_sums_the_count_over_steps_one_to_upto():
    # planner a, episode 0: found at steps 1..4 = 0, 1, 1, 2 -> area to step 4 = 4, to step 2 = 1
    st = steps_table({("a", 0): [0, 1, 1, 2], ("a", 1): [1, 2, 2, 2], ("b", 0): [0, 0, 0, 1]})
    full = stats.area_under_curve(st).set_index(["planner", "episode"])["area"]
    assert full.to_dict() == {("a", 0): 4.0, ("a", 1): 7.0, ("b", 0): 1.0}
    two = stats.area_under_curve(st, upto=2).set_index(["planner", "episode"])["area"]
    assert two.to_dict() == {("a", 0): 1.0, ("a", 1): 3.0, ("b", 0): 0.0}
    # the identity: sum over targets of (upto + 1 - step counted): a/0 counts targets at 2, 4
    assert full[("a", 0)] == (4 + 1 - 2) + (4 + 1 - 4)


def test_area_refuses_a_curve_with_a_missing_step():
    st = steps_table({("a", 0): [0, 1, 1, 2]})
    st = st[st.step != 3]
    with pytest.raises(ValueError, match="episode 0 of a on s has 3 of the steps 1..4"):
        stats.area_under_curve(st)
    with pytest.raises(ValueError, match="wanted 1..5"):
        stats.area_under_curve(steps_table({("a", 0): [0, 1, 1, 2]}), upto=5)


def test_planner_difference_is_paired_by_episode_with_a_t_interval():
    t = pd.DataFrame({"scenario": "s", "planner": ["a", "a", "a", "b", "b"],
                      "episode": [0, 1, 2, 0, 1], "v": [3.0, 5.0, 9.0, 2.0, 2.0]})
    d = stats.planner_difference(t, "s", "a", "b", "v")
    # shared episodes 0, 1: differences 1 and 3 -> mean 2, sd sqrt(2), t(0.975, 1) = 12.7062
    assert d["n"] == 2 and d["mean_a"] == 4.0 and d["mean_b"] == 2.0 and d["diff"] == 2.0
    assert d["std"] == pytest.approx(math.sqrt(2.0))
    assert d["ci_low"] == pytest.approx(2.0 - 12.7062047, abs=1e-6)
    assert d["ci_high"] == pytest.approx(2.0 + 12.7062047, abs=1e-6)
    none = stats.planner_difference(t, "s", "a", "c", "v")
    assert none["n"] == 0 and math.isnan(none["diff"])
