"""Counter-based uniforms for the readings: one U[0, 1) per (episode, step, UAV, class, cell).

A reading's uniform is a pure function of its identity, not a draw from a stream, so

* it is computed only for the cells actually sensed (the cost scales with the looks, not with
  UAVs × classes × cells as drawing a full table per step did);
* two planners whose UAV i looks at the same cell at the same step see the same reading
  (common random numbers), whatever else either of them looks at.

The hash is SplitMix64's finaliser (Stafford's "Mix13", the output function of
``java.util.SplittableRandom``; SplitMix64 passes BigCrush) applied three times over the packed
counter: ``h = mix(mix(mix(k0 + step·γ) ^ k1) + (cell | class << 32 | uav << 40)·γ)``, with γ the
golden-ratio increment and (k0, k1) the episode's 128-bit key from
:func:`swarmsearch.rng.counter_key`; the top 53 bits of ``h`` give the uniform.  Cells up to
2^32, classes up to 2^8 and UAVs up to 2^24 are distinct counters.  Within one step the
uniforms over the counter are exactly SplitMix64's output sequence from the state
``sk = mix(mix(k0 + step·γ) ^ k1)`` (its state advances by γ, its output is mix(state)); two
steps' sequences could only overlap if their hashed states differed by a small multiple of γ
(chance ≈ counters / 2^64).

:func:`sensor_uniform` (compiled, scalar) and :func:`sensor_uniforms_np` (NumPy, vectorised)
compute the same integers and so the same doubles, bit for bit (tests/test_step_kernel.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_S11, _S32, _S40 = np.uint64(11), np.uint64(32), np.uint64(40)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def mix64(z):
    """SplitMix64's finaliser on a uint64 (wrapping arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def step_key(key, step):
    """The per-step part of the hash: mix(mix(k0 + step·γ) ^ k1)."""
    return mix64(mix64(key[0] + np.uint64(step) * _GAMMA) ^ key[1])


@njit(cache=True, inline="always")
def cell_uniform(sk, uav, cls, cell):
    """U[0, 1) of (UAV, class, cell) under a :func:`step_key`."""
    ctr = np.uint64(cell) | (np.uint64(cls) << _S32) | (np.uint64(uav) << _S40)
    h = mix64(sk + ctr * _GAMMA)
    return float(h >> _S11) * _INV53


@njit(cache=True)
def sensor_uniform(key, step, uav, cls, cell):
    """The uniform of one reading (compiled scalar twin of :func:`sensor_uniforms_np`)."""
    return cell_uniform(step_key(key, step), uav, cls, cell)


def _mix64_np(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def sensor_uniforms_np(
    key: np.ndarray, step: int, uav: np.ndarray, cls: np.ndarray | int, cell: np.ndarray
) -> np.ndarray:
    """U[0, 1) of each reading (uav, cls, cell) at ``step`` (arrays broadcast).

    Args:
        key: [2] uint64 episode key (:func:`swarmsearch.rng.counter_key`).
        step: the step being simulated (1 for the first).
        uav, cls, cell: UAV index, class index and flat cell index ``m·ny + n``.
    """
    key = np.asarray(key, dtype=np.uint64)
    with np.errstate(over="ignore"):
        k = np.array([key[0] + np.uint64(step) * _GAMMA], dtype=np.uint64)
        sk = _mix64_np(_mix64_np(k) ^ key[1])
        ctr = (
            np.asarray(cell).astype(np.uint64)
            | (np.asarray(cls).astype(np.uint64) << _S32)
            | (np.asarray(uav).astype(np.uint64) << _S40)
        )
        h = _mix64_np(sk + ctr * _GAMMA)
    return (h >> _S11).astype(np.float64) * _INV53
