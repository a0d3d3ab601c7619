"""UAV kinematics (eq 12-15) and the airspace constraint, as pure functions on arrays.

A UAV flies at constant speed and altitude (pitch 0).  Each step it changes heading by one of the
model's discrete turns (|turn| <= max_turn, eq 14's bounded angular rate) and then flies
``step_km`` along the new heading (eq 15: x += v·Δt·cos(φ + η·Δt)).  Headings are radians,
counter-clockwise from +x (east).
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np


@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...
@overload
def wrap_angle(a: float) -> float: ...
def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi]."""
    return -((-np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi)


def step_pose(
    xy: np.ndarray, heading: np.ndarray, turn: np.ndarray, step_km: np.ndarray | float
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
    xy: np.ndarray, heading: float, step_km: float, turns: np.ndarray, box: tuple[float, ...],
    motion: str = "turns", allow_stay: bool = False,
) -> int:
    """When no action is feasible, the one whose next position is deepest inside the box."""
    if motion != "turns":
        new_xy, _ = grid_step(
            np.broadcast_to(xy, (len(turns), 2)), np.full(len(turns), heading),
            np.arange(len(turns)), np.full(len(turns), step_km), motion, allow_stay,
        )
    else:
        new_xy, _ = step_pose(
            np.broadcast_to(xy, (len(turns), 2)), np.full(len(turns), heading), turns, step_km
        )
    x0, x1, y0, y1 = box
    depth = np.minimum.reduce(
        [new_xy[:, 0] - x0, x1 - new_xy[:, 0], new_xy[:, 1] - y0, y1 - new_xy[:, 1]]
    )
    return int(np.argmax(depth))


def rollout_sequences(
    xy: np.ndarray, heading: float, step_km: float, turns: np.ndarray, depth: int,
    motion: str = "turns", allow_stay: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every action sequence of length ``depth`` from one state, flown out.

    Returns:
        (seqs [K**depth, depth] action indices, pos [K**depth, depth, 2], head [K**depth, depth]).
    """
    k = len(turns)
    seqs = np.array(np.meshgrid(*[np.arange(k)] * depth, indexing="ij")).reshape(depth, -1).T
    if motion != "turns":
        p = np.broadcast_to(np.asarray(xy, dtype=float), (len(seqs), 2))
        hh = np.full(len(seqs), float(heading))
        pos = np.empty((len(seqs), depth, 2))
        head = np.empty((len(seqs), depth))
        for t in range(depth):
            p, hh = grid_step(p, hh, seqs[:, t], np.full(len(seqs), step_km), motion, allow_stay)
            pos[:, t], head[:, t] = p, hh
        return seqs, pos, head
    ang = heading + np.cumsum(turns[seqs], axis=1)
    px = xy[0] + np.cumsum(step_km * np.cos(ang), axis=1)
    py = xy[1] + np.cumsum(step_km * np.sin(ang), axis=1)
    return seqs, np.stack([px, py], axis=-1), np.asarray(wrap_angle(ang))


# --------------------------------------------------------------------------- motion models
MOTIONS = ("turns", "grid4", "grid8")
"""``turns``: turn by one of ``turn_choices`` evenly spaced angles in [-max_turn, max_turn], then
fly one step (eq 12-15).  ``grid4``: move one cell east, north, west or south.  ``grid8``: the
king moves, one cell along an axis or one diagonal (√2 cells long)."""

GRID_DIRECTIONS = {"grid4": 4, "grid8": 8}

STAY_ACTION = 0
"""With ``allow_stay`` on a grid, the action that hovers: a move of length 0 that keeps the
heading (the UAV senses its cell again).  It takes the slot of the -180° turn, which without
``allow_stay`` duplicates the +180° one (action K-1) and is never feasible, so the action count
stays D + 1 and every other action keeps its meaning."""


def grid_motion(kind: str) -> tuple[float, int]:
    """(max_turn rad, turn choices) that express a grid motion as turns.

    A grid move to absolute direction d (of D, counter-clockwise from east) is, from a UAV whose
    last move went in direction d0, the turn (d - d0)·360°/D.  With D + 1 evenly spaced turns in
    [-180°, 180°] every absolute direction is one turn away (±180° both reverse), so the
    planners' kernels, which accumulate heading indices, decode grid plans unchanged; only the
    step tables differ (:func:`grid_step_tables`: exact cell offsets, √2 on the diagonals).
    """
    return math.pi, GRID_DIRECTIONS[kind] + 1


def action_tables(n_actions: int, stay: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per-action heading change (in half-units of max_turn / (K-1)) and step-length factor:
    ([K] int64, [K] float).  The evenly spaced turns give 2k - (K-1) and 1; with ``stay`` the
    :data:`STAY_ACTION` gets 0 and 0 (it keeps the heading and does not move).  Every planner
    kernel moves by ``step · factor[a]`` along the heading index advanced by ``hu[a]``, so this
    one table is how the planners know a stay."""
    hu = (2 * np.arange(n_actions) - (n_actions - 1)).astype(np.int64)
    factor = np.ones(n_actions)
    if stay:
        hu[STAY_ACTION] = 0
        factor[STAY_ACTION] = 0.0
    return hu, factor


def grid_direction(heading: np.ndarray | float, kind: str) -> np.ndarray:
    """Index of the grid direction nearest to a heading (rad): 0 east, counter-clockwise."""
    d = GRID_DIRECTIONS[kind]
    return np.mod(np.rint(np.asarray(heading) / (2.0 * math.pi / d)), d).astype(np.int64)


def grid_offsets(kind: str, allow_stay: bool = False) -> np.ndarray:
    """[D, 2] cell offsets of the absolute grid directions (east first, counter-clockwise);
    with ``allow_stay`` a last row (0, 0), the stay (absolute "direction" D)."""
    d = GRID_DIRECTIONS[kind]
    ang = np.arange(d) * (2.0 * math.pi / d)
    off = np.rint(np.stack([np.cos(ang), np.sin(ang)], axis=1)).astype(np.int64)
    if allow_stay:
        off = np.concatenate([off, np.zeros((1, 2), dtype=np.int64)])
    return off


def grid_absolute(
    actions: np.ndarray, heading: np.ndarray, kind: str, allow_stay: bool = False
) -> np.ndarray:
    """Absolute directions of turn actions taken from the given (grid-aligned) headings (with
    ``allow_stay``, D for the stay action)."""
    d = GRID_DIRECTIONS[kind]
    actions = np.asarray(actions)
    out = np.mod(grid_direction(heading, kind) + actions - d // 2, d)
    if allow_stay:
        out = np.where(actions == STAY_ACTION, d, out)
    return out


def grid_step_tables(
    heading: np.ndarray, n_actions: int, joff: int, kind: str
) -> tuple[np.ndarray, np.ndarray]:
    """The heading tables of :func:`swarmsearch.core.utility.heading_tables` for a grid motion:
    entry j holds the cell offset (dx, dy) of the direction the index reaches (so a step of
    ``step_km`` moves exactly one cell, a diagonal √2 cells)."""
    d = GRID_DIRECTIONS[kind]
    off = grid_offsets(kind).astype(float)
    # K = D + 1 turns over [-pi, pi]: a heading half-unit is pi / D, half a direction step
    half_units = np.arange(2 * joff + 1) - joff
    d0 = grid_direction(heading, kind)
    idx = np.mod(d0[:, None] + np.floor_divide(half_units, 2)[None, :], d)
    return off[idx, 0], off[idx, 1]


def grid_step(
    xy: np.ndarray, heading: np.ndarray, actions: np.ndarray, step_km: np.ndarray, kind: str,
    allow_stay: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """One grid move per UAV (turn actions from grid-aligned headings): (new_xy, new_heading).
    With ``allow_stay`` the stay action leaves the position and the heading as they are."""
    dirs = grid_absolute(actions, heading, kind)
    off = grid_offsets(kind)[dirs]
    new_h = np.asarray(wrap_angle(dirs * (2.0 * math.pi / GRID_DIRECTIONS[kind])))
    if allow_stay:
        stay = np.asarray(actions) == STAY_ACTION
        off = np.where(stay[..., None], 0, off)
        new_h = np.where(stay, np.asarray(heading, dtype=float), new_h)  # kept bit for bit
    new_xy = np.asarray(xy, dtype=float) + np.asarray(step_km, dtype=float)[..., None] * off
    return new_xy, new_h


def grid_feasible(
    xy: np.ndarray, heading: np.ndarray, step_km: np.ndarray, n_actions: int, kind: str,
    box: tuple[float, float, float, float], allow_stay: bool = False,
) -> np.ndarray:
    """[N, K] True where turn action k moves UAV i to a point inside the box (on a grid every
    inside state is safe: the move back is always allowed).  The duplicate reverse (action 0,
    -180°, the same move as action K-1) is left out so that each move has one action; with
    ``allow_stay`` action 0 is the stay, feasible where the UAV is inside."""
    acts = np.arange(n_actions)
    xy = np.asarray(xy, dtype=float)
    new_xy, _ = grid_step(
        xy[:, None, :], np.asarray(heading)[:, None], acts[None, :],
        np.asarray(step_km, dtype=float)[:, None], kind, allow_stay,
    )
    ok = inside(new_xy, box)
    if not allow_stay:
        ok[:, 0] = False
    return ok
