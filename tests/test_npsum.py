"""The compiled sums add as ``ndarray.sum`` does, bit for bit (core/npsum.py)."""

from __future__ import annotations

import numpy as np

from swarmsearch.core.npsum import np_sum_nb, np_sum_prefix_nb


def test_np_sum_nb_adds_as_numpy() -> None:
    rng = np.random.default_rng(5)
    for n in [*range(0, 40), 127, 128, 129, 255, 256, 257, 1000, 4099]:
        for _ in range(3):
            a = rng.random(n) * rng.choice([1e-4, 1.0, 1e6], n)
            assert np_sum_nb(a) == a.sum(), n


def test_np_sum_prefix_nb_sums_the_first_n_as_numpy() -> None:
    rng = np.random.default_rng(6)
    buf = rng.random(300) * rng.choice([1e-5, 1.0, 1e7], 300)
    for n in [0, 1, 2, 7, 8, 9, 15, 16, 17, 100, 128, 129, 300]:
        assert np_sum_prefix_nb(buf, n) == buf[:n].sum(), n
    # a sequential sum differs from NumPy's on such data: the test can tell the orders apart
    differ = 0
    for _ in range(50):
        a = rng.random(64) * rng.choice([1e-5, 1.0, 1e7], 64)
        seq = 0.0
        for v in a:
            seq += v
        differ += seq != a.sum()
        assert np_sum_prefix_nb(a, 64) == a.sum()
    assert differ > 0
