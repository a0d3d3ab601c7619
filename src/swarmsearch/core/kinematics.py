"""UAV kinematics (eq 12-15) and the airspace constraint, as pure functions on arrays.

A UAV flies at constant speed and altitude (pitch 0).  Each step it changes heading by one of the
model's discrete turns (|turn| <= max_turn, eq 14's bounded angular rate) and then flies
``step_km`` along the new heading (eq 15: x += v·Δt·cos(φ + η·Δt)).  Headings are radians,
counter-clockwise from +x (east).
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi]."""
    return -((-np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi)


def step_pose(
    xy: np.ndarray, heading: np.ndarray, turn: np.ndarray, step_km: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Apply eq 15 for one step: turn, then fly ``step_km`` along the new heading.

    Args:
        xy: [..., 2] positions km.  heading: [...] rad.  turn: [...] rad.  step_km: [...] km.

    Returns:
        (new_xy, new_heading) with the heading wrapped to (-pi, pi].
    """
    h = heading + turn
    new_xy = np.empty(np.broadcast(xy[..., 0], h).shape + (2,))
    new_xy[..., 0] = xy[..., 0] + step_km * np.cos(h)
    new_xy[..., 1] = xy[..., 1] + step_km * np.sin(h)
    return new_xy, wrap_angle(h)


def inside(xy: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """True where ``xy`` lies in the closed box (xmin, xmax, ymin, ymax)."""
    x0, x1, y0, y1 = box
    return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)


def loop_steps(max_turn: float) -> int:
    """Steps of a full circle at the maximum turn rate."""
    return int(math.ceil(2.0 * math.pi / max_turn - 1e-9))


def safe(
    xy: np.ndarray,
    heading: np.ndarray,
    step_km: np.ndarray | float,
    max_turn: float,
    box: tuple[float, float, float, float],
) -> np.ndarray:
    """True where a UAV can stay in the airspace forever from this state.

    Test: the circle that the UAV flies at the maximum turn rate, to the left or to the right,
    lies inside the box.  Its vertices (the positions after each step) lie on a circle of radius
    r = step / (2 sin(max_turn / 2)) whose centre is rc = step / (2 tan(max_turn / 2)) to that side
    of the first chord's midpoint.  Flying that circle keeps the UAV on it, so every state along
    it is safe again: a planner that only takes actions leading to safe states can never be
    trapped against the airspace edge.  The compiled path decoder (``core/paths.py``) uses the
    same circle, so plans and the simulator agree on what is safe.
    """
    step_km = np.broadcast_to(np.asarray(step_km, dtype=float), np.shape(heading))
    r = step_km / (2.0 * math.sin(max_turn / 2.0))
    rc = step_km / (2.0 * math.tan(max_turn / 2.0))
    x0, x1, y0, y1 = box
    ok = np.zeros(np.shape(heading), dtype=bool)
    for side in (1.0, -1.0):
        h1 = heading + side * max_turn
        c, s = np.cos(h1), np.sin(h1)
        cx = xy[..., 0] + 0.5 * step_km * c - side * rc * s
        cy = xy[..., 1] + 0.5 * step_km * s + side * rc * c
        ok |= (x0 <= cx - r) & (cx + r <= x1) & (y0 <= cy - r) & (cy + r <= y1)
    return ok


def recoverable(
    xy: np.ndarray,
    heading: np.ndarray,
    step_km: np.ndarray | float,
    max_turn: float,
    box: tuple[float, float, float, float],
) -> np.ndarray:
    """True where some manoeuvre keeps a UAV in the airspace: fly straight on for k steps
    (k up to two full circles' worth, staying inside), then circle at the maximum rate.

    Less strict than :func:`safe` (k = 0 only): a UAV on the area's edge heading inwards with no
    margin is not safe yet, but it is recoverable.  Used to refuse impossible start states.
    """
    out = np.zeros(np.shape(heading), dtype=bool)
    pos = np.array(xy, dtype=float)
    alive = np.ones_like(out)
    step = np.broadcast_to(np.asarray(step_km, dtype=float), np.shape(heading))
    move = step[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    for _ in range(2 * loop_steps(max_turn) + 1):
        alive &= inside(pos, box)
        out |= alive & safe(pos, heading, step, max_turn, box)
        pos = pos + move
    return out


def feasible_mask(
    xy: np.ndarray,
    heading: np.ndarray,
    step_km: np.ndarray,
    turns: np.ndarray,
    max_turn: float,
    box: tuple[float, float, float, float],
) -> np.ndarray:
    """[N, K] True where action k keeps UAV i in the airspace and in a safe state."""
    new_xy, new_h = step_pose(xy[:, None, :], heading[:, None], turns[None, :], step_km[:, None])
    return inside(new_xy, box) & safe(new_xy, new_h, step_km[:, None], max_turn, box)


def fallback_action(
    xy: np.ndarray, heading: float, step_km: float, turns: np.ndarray, box: tuple[float, ...]
) -> int:
    """When no action is feasible, the one whose next position is deepest inside the box."""
    new_xy, _ = step_pose(
        np.broadcast_to(xy, (len(turns), 2)), np.full(len(turns), heading), turns, step_km
    )
    x0, x1, y0, y1 = box
    depth = np.minimum.reduce(
        [new_xy[:, 0] - x0, x1 - new_xy[:, 0], new_xy[:, 1] - y0, y1 - new_xy[:, 1]]
    )
    return int(np.argmax(depth))


def rollout_sequences(
    xy: np.ndarray, heading: float, step_km: float, turns: np.ndarray, depth: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every action sequence of length ``depth`` from one state, flown out.

    Returns:
        (seqs [K**depth, depth] action indices, pos [K**depth, depth, 2], head [K**depth, depth]).
    """
    k = len(turns)
    seqs = np.array(np.meshgrid(*[np.arange(k)] * depth, indexing="ij")).reshape(depth, -1).T
    ang = heading + np.cumsum(turns[seqs], axis=1)
    px = xy[0] + np.cumsum(step_km * np.cos(ang), axis=1)
    py = xy[1] + np.cumsum(step_km * np.sin(ang), axis=1)
    return seqs, np.stack([px, py], axis=-1), np.asarray(wrap_angle(ang))
