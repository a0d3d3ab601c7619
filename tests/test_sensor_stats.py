"""The empirical detection and false-alarm rates of the readings match pd and pf."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from swarmsearch.config import load_scenario
from swarmsearch.core.model import SearchModel
from swarmsearch.core.sensing import draw_readings
from swarmsearch.runner import run_episode


def test_draw_readings_rates():
    """Readings over 20 000 steps of the counter-based uniforms (one episode key)."""
    from swarmsearch.rng import counter_key

    m = SearchModel.from_scenario(load_scenario("paper-s1"))
    key = counter_key(7, 0, 0, "sensor")
    n = 20000
    cells = np.zeros((4, 1, 2), dtype=np.int64)
    cells[:, 0] = [[3, 3], [3, 3], [10, 10], [10, 10]]
    occ = np.zeros((2, 40, 40), dtype=bool)
    occ[:, 3, 3] = True  # UAVs 0, 1 over a cell holding both classes; 2, 3 over an empty one
    hits = np.zeros((4, 2))
    for step in range(1, n // 100 * 100 + 1):
        r = draw_readings(m, cells, occ, key, step)
        hits += r[:, 0, :]
    rate = hits / (n // 100 * 100)
    tot = n // 100 * 100
    for i, p in ((0, 0.89), (1, 0.89), (2, 0.05), (3, 0.05)):
        for c in range(2):
            k = int(hits[i, c])
            assert stats.binomtest(k, tot, p).pvalue > 1e-4, (i, c, rate[i, c])


@pytest.mark.slow
def test_episode_readings_rates():
    """Over whole episodes, readings on occupied / empty cells are Bernoulli(pd) / (pf)."""
    sc = load_scenario("paper-s2")
    on = [0, 0]
    off = [0, 0]
    for seed in range(12):
        sim = run_episode(sc, "oracle", seed=seed, steps=120).sim
        tr, cls = sim.rec, sim.targets.cls
        for t in range(tr["reading"].shape[0]):
            tc = np.floor(tr["target_xy"][t + 1] / sim.model.cell_km).astype(int)
            for i in range(tr["reading"].shape[1]):
                m, n = tr["sensed"][t, i, 0]
                if m < 0:
                    continue
                for c in range(2):
                    occupied = bool(((tc == (m, n)).all(axis=1) & (cls == c)).any())
                    r = int(tr["reading"][t, i, 0, c])
                    tally = on if occupied else off
                    tally[0] += r
                    tally[1] += 1
    assert on[1] > 200 and off[1] > 5000
    assert stats.binomtest(on[0], on[1], 0.89).pvalue > 1e-4
    assert stats.binomtest(off[0], off[1], 0.05).pvalue > 1e-4
