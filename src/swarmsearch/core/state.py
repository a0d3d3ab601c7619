"""What a planner sees at a decision: :class:`Observation` (read-only arrays) and :class:`Truth`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .rules import Contact


def readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True)
class Truth:
    """Ground truth, given only to planners that declare ``needs_truth`` (the oracle bounds).

    Attributes:
        target_xy: [M, 2] true positions km.  target_class: [M] class index.
        found: [M] bool, the target has been declared (the declared count).
        detected: [M] bool, a detection reading of the target's class has been taken on its
            cell (the first-detected count); a declared target is always detected.
    """

    target_xy: np.ndarray
    target_class: np.ndarray
    found: np.ndarray
    detected: np.ndarray


@dataclass(frozen=True)
class Observation:
    """The shared picture at the start of step ``step + 1``.

    Attributes:
        step: steps completed so far (0 at the first decision).
        tpm: [C, nx, ny] the current map (posterior after ``step`` steps).
        search_mask: [C, nx, ny] bool, False on cells explained by a declared contact of that
            class (within one cell of it); revenue there does not count.
        regions: [C, nx, ny] int8 region codes of the selected rule (0 none, 1 hp, 2 lp, 3 mp).
        active_rule: index of the selected rule, -1 when none has fired.
        uav_xy: [N, 2] km.  uav_heading: [N] rad.  uav_alive: [N] bool.
        feasible: [N, K] bool, actions that keep each UAV inside the airspace and safe.
        contacts: declared contacts so far.
        threats: [M, 3] (x, y, radius km) of the threat disks (eq 20).
        truth: ground truth for planners with ``needs_truth``; None otherwise.
    """

    step: int
    tpm: np.ndarray
    search_mask: np.ndarray
    regions: np.ndarray
    active_rule: int
    uav_xy: np.ndarray
    uav_heading: np.ndarray
    uav_alive: np.ndarray
    feasible: np.ndarray
    contacts: tuple[Contact, ...] = ()
    threats: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    truth: Truth | None = None
