"""Owned randomness: independent generators per purpose, derived from the episode's identity.

Every random draw in swarmsearch comes from a generator made here.  A stream is identified by
``(seed, world_key, episode, purpose, extra)``: the world streams (targets, prior, sensor, threat)
do not depend on the planner, so every planner sees the same episodes (common random numbers);
planners get their own stream keyed by their name.  Nothing depends on which worker runs it.
"""

from __future__ import annotations

import zlib

import numpy as np

PURPOSES: dict[str, int] = {
    "targets": 1,
    "prior": 2,
    "sensor": 3,
    "threat": 4,
    "planner": 5,
    "comms": 6,
}


def name_key(name: str) -> int:
    """A stable 32-bit key of a name (CRC-32), for keying streams by planner or scenario."""
    return zlib.crc32(name.encode("utf-8")) & 0xFFFFFFFF


def stream(
    seed: int, world_key: int, episode: int, purpose: str, extra: int = 0
) -> np.random.Generator:
    """The generator for one purpose of one episode.

    Args:
        seed: the run's root seed (``swarmsearch run --seed``; a sweep's ``--seed``).
        world_key: :meth:`Scenario.world_key`.
        episode: the episode index within the run (0 for a single run).
        purpose: one of :data:`PURPOSES`.
        extra: a further key, e.g. :func:`name_key` of the planner.
    """
    if seed < 0 or episode < 0:
        raise ValueError(f"seed and episode must be >= 0 (got seed={seed}, episode={episode})")
    ss = np.random.SeedSequence([int(seed), int(world_key), int(episode), PURPOSES[purpose], extra])
    return np.random.Generator(np.random.PCG64(ss))


def counter_key(seed: int, world_key: int, episode: int, purpose: str) -> np.ndarray:
    """[2] uint64 key of a counter-based stream (:mod:`swarmsearch.core.counter_rng`), derived
    from the same identity as :func:`stream` (so it too depends on no worker or planner)."""
    if seed < 0 or episode < 0:
        raise ValueError(f"seed and episode must be >= 0 (got seed={seed}, episode={episode})")
    ss = np.random.SeedSequence([int(seed), int(world_key), int(episode), PURPOSES[purpose], 0])
    return ss.generate_state(2, dtype=np.uint64)
