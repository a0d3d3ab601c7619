"""Sums added in NumPy's order, inside compiled code.

``ndarray.sum`` of a float64 array is NumPy's pairwise sum: runs of up to 128 values added in
eight interleaved partial sums, longer runs split in two.  numba's ``np.sum`` adds one value after
the other, which differs in the last bits once there are eight or more.  A compiled kernel that
must give the numbers a NumPy expression gives (the vectorised env's rewards, the planners'
scores of a footprint, the runner's calibration score) adds with :func:`np_sum_nb` or
:func:`np_sum_prefix_nb`; tests/test_npsum.py compares them with ``ndarray.sum`` bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _block_nb(a, lo, n):
    """NumPy's ``pairwise_sum`` of a[lo : lo + n] for n <= 128 (no split)."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[lo + j]
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[lo + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_nb(a, lo, n):
    """NumPy's ``pairwise_sum`` of a[lo : lo + n]: blocks of at most 128 summed by
    :func:`_block_nb`, longer runs split in two halves (a multiple of 8 first) and added, the
    recursion written with explicit stacks (numba compiles no recursion here)."""
    if n <= 128:
        return _block_nb(a, lo, n)
    seg_lo = np.empty(128, dtype=np.int64)
    seg_n = np.empty(128, dtype=np.int64)
    state = np.empty(128, dtype=np.int64)
    vals = np.empty(128)
    sp = 1
    vp = 0
    seg_lo[0] = lo
    seg_n[0] = n
    state[0] = 0
    while sp > 0:
        top = sp - 1
        sl = seg_lo[top]
        sn = seg_n[top]
        if sn <= 128:
            sp -= 1
            vals[vp] = _block_nb(a, sl, sn)
            vp += 1
            continue
        n2 = sn // 2
        n2 -= n2 % 8
        if state[top] == 0:
            state[top] = 1
            seg_lo[sp], seg_n[sp], state[sp] = sl, n2, 0
            sp += 1
        elif state[top] == 1:
            state[top] = 2
            seg_lo[sp], seg_n[sp], state[sp] = sl + n2, sn - n2, 0
            sp += 1
        else:
            sp -= 1
            vals[vp - 2] = vals[vp - 2] + vals[vp - 1]
            vp -= 1
    return vals[0]


@njit(cache=True)
def np_sum_nb(a):
    """``a.sum()`` of a contiguous 1-d float64 array, added as NumPy adds it (its pairwise
    sum over the whole array; tested against ``ndarray.sum``)."""
    if a.shape[0] == 0:
        return 0.0
    return _pairwise_nb(a, np.int64(0), a.shape[0])


@njit(cache=True)
def np_sum_prefix_nb(a, n):
    """``a[:n].sum()`` of a float64 buffer (NumPy's pairwise order; 0.0 for n = 0)."""
    if n == 0:
        return 0.0
    return _pairwise_nb(a, np.int64(0), n)

