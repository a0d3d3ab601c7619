"""Decoding action sequences into feasible planned paths (eq 13-15 by construction).

A plan of UAV i is H indices into ``model.turns``.  Decoding flies it out from the current pose
with the kinematics of eq 15 (turn, then one step along the new heading), using the heading
tables of :class:`~swarmsearch.core.utility.Context`: action a advances the heading index by
``hu[a]`` and moves ``step_a[i, a]`` along it (0 for a grid's stay, which keeps the heading).
The first action must be one the simulator allows (``obs.feasible``: inside the airspace and
able to stay there); a later action must keep the UAV inside the airspace.  An action that
breaks this is repaired to the nearest allowed one (by index, the smaller index on a tie); when
none is allowed the move that stays deepest inside the airspace is taken, as the simulator's
own fallback does.

Compiled kernels (``*_nb``) sit beside a NumPy reference (``*_np``) that performs the same
operations, vectorised over plans; the tests check they agree exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .utility import Context, njit_norc


# Helpers take scalars only (numba reference-counts array arguments at every call).
@njit(cache=True)
def circle_inside(x, y, c, s, st, r, rc, side, x0, x1, y0, y1):
    """True when the circle flown from (x, y) at the largest turn lies inside the box.

    (c, s) is the direction of that circle's first chord (the heading turned by the largest
    turn to the ``side``: +1 left, -1 right); its centre lies rc from the chord's midpoint.
    """
    cx = x + 0.5 * st * c - side * rc * s
    cy = y + 0.5 * st * s + side * rc * c
    return x0 <= cx - r and cx + r <= x1 and y0 <= cy - r and cy + r <= y1


@njit(cache=True)
def later_ok(x, y, nh, kmax, cos_r, sin_r, st, r, rc, x0, x1, y0, y1):
    """A later plan step is allowed when it ends inside the airspace in a safe state: a full
    circle at the largest turn, left or right, stays inside (so the plan can always go on; a
    sufficient form of kinematics.safe)."""
    if not inside_box(x, y, x0, x1, y0, y1):
        return False
    # deep inside: every circle from here lies inside, whatever the heading.  Its centre is at
    # most 0.5·st + rc from (x, y) (|c|, |s| <= 1), so a depth above that plus r (and 1e-9 km
    # for rounding) answers as the exact test below would, without its two tests
    deep = 0.5 * st + rc + r + 1e-9
    if x - x0 > deep and x1 - x > deep and y - y0 > deep and y1 - y > deep:
        return True
    if circle_inside(x, y, cos_r[nh + kmax], sin_r[nh + kmax], st, r, rc, 1.0, x0, x1, y0, y1):
        return True
    return circle_inside(x, y, cos_r[nh - kmax], sin_r[nh - kmax], st, r, rc, -1.0, x0, x1, y0, y1)


@njit(cache=True)
def deep_box(st, r, rc, x0, x1, y0, y1):
    """The box inside which :func:`later_ok` is true whatever the heading (its deep-inside
    shortcut, with the depth added to the bounds once instead of at every test)."""
    deep = 0.5 * st + rc + r + 1e-9
    return x0 + deep, x1 - deep, y0 + deep, y1 - deep


@njit(cache=True)
def inside_box(x, y, x0, x1, y0, y1):
    """True where (x, y) lies in the closed airspace box."""
    return x0 <= x and x <= x1 and y0 <= y and y <= y1


@njit(cache=True)
def depth_in_box(x, y, x0, x1, y0, y1):
    """Distance from (x, y) to the nearest airspace edge (negative outside)."""
    return min(x - x0, x1 - x, y - y0, y1 - y)


@njit(cache=True)
def deepest_action(x, y, sa, hidx, hu, cos_r, sin_r, x0, x1, y0, y1):
    """The action whose next position is deepest inside the box (when none is allowed), like
    the simulator's fallback; ``sa`` [K] the length each action moves (``Context.step_a``)."""
    best_d = -np.inf
    chosen = 0
    for k in range(hu.shape[0]):
        nh = hidx + hu[k]
        dd = depth_in_box(x + sa[k] * cos_r[nh], y + sa[k] * sin_r[nh], x0, x1, y0, y1)
        if dd > best_d:
            best_d = dd
            chosen = k
    return chosen


@njit_norc  # allocates nothing: no reference counts
def decode_many_nb(ctx, i, acts_in, acts_out, pos, hid):
    """Fly P plans [P, H] of UAV i out, repairing as needed, into acts_out, pos [P, H, 2], hid.

    Repair: the nearest allowed action (the smaller index on a tie); at later steps, failing
    that, the nearest one that stays inside; failing that, the deepest inside.
    """
    n_p, h_len = acts_in.shape
    kk = ctx.n_actions
    hu = ctx.hu
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    feas = ctx.feasible0[i]
    st = ctx.step[i]
    sa = ctx.step_a[i]
    rr = ctx.loop_r[i]
    rc = ctx.loop_rc[i]
    km = ctx.kmax
    x0, x1, y0, y1 = ctx.x0, ctx.x1, ctx.y0, ctx.y1
    dx0, dx1, dy0, dy1 = deep_box(st, rr, rc, x0, x1, y0, y1)
    for q in range(n_p):
        x = ctx.xy0[i, 0]
        y = ctx.xy0[i, 1]
        hidx = ctx.joff
        for h in range(h_len):
            a = acts_in[q, h]
            chosen = -1
            for level in range(2):
                if level == 1 and h == 0:
                    break
                for d in range(kk):
                    for side in range(2):
                        b = a - d if side == 0 else a + d
                        if b < 0 or b >= kk or (side == 1 and d == 0):
                            continue
                        nh = hidx + hu[b]
                        cx = x + sa[b] * cos_r[nh]
                        cy = y + sa[b] * sin_r[nh]
                        if h == 0:
                            ok = feas[b]
                        elif level == 0:
                            ok = (dx0 < cx and cx < dx1 and dy0 < cy and cy < dy1) or later_ok(
                                cx, cy, nh, km, cos_r, sin_r, st, rr, rc, x0, x1, y0, y1
                            )
                        else:
                            ok = inside_box(cx, cy, x0, x1, y0, y1)
                        if ok:
                            chosen = b
                            break
                    if chosen >= 0:
                        break
                if chosen >= 0:
                    break
            if chosen < 0:  # nothing allowed: stay deepest inside, like the simulator
                chosen = deepest_action(x, y, sa, hidx, hu, cos_r, sin_r, x0, x1, y0, y1)
            hidx = hidx + hu[chosen]
            x = x + sa[chosen] * cos_r[hidx]
            y = y + sa[chosen] * sin_r[hidx]
            acts_out[q, h] = chosen
            pos[q, h, 0] = x
            pos[q, h, 1] = y
            hid[q, h] = hidx


@njit(cache=True)
def to_action_nb(u, kk):
    """Nearest of kk evenly spaced actions to a heading change u in units of max_turn."""
    a = math.floor((u + 1.0) * (kk - 1) / 2.0 + 0.5)
    return min(max(a, 0), kk - 1)


@njit(cache=True)
def decode_batch_nb(ctx, i, acts):
    """Compiled twin of :func:`decode_np`."""
    p, h_len = acts.shape
    out = np.empty_like(acts)
    pos = np.empty((p, h_len, 2))
    hid = np.empty((p, h_len), dtype=np.int64)
    decode_many_nb(ctx, i, acts, out, pos, hid)
    return out, pos, hid


# --------------------------------------------------------------------------- NumPy reference
def decode_np(
    ctx: Context, i: int | np.integer, acts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode P plans of UAV i: (repaired actions [P, H], positions [P, H, 2], hid [P, H])."""
    acts = np.asarray(acts, dtype=np.int64)
    p, h_len = acts.shape
    kk = ctx.n_actions
    ks = np.arange(kk)
    x = np.full(p, ctx.xy0[i, 0])
    y = np.full(p, ctx.xy0[i, 1])
    hidx = np.full(p, ctx.joff, dtype=np.int64)
    out = np.empty_like(acts)
    pos = np.empty((p, h_len, 2))
    hid = np.empty((p, h_len), dtype=np.int64)
    for h in range(h_len):
        nh = hidx[:, None] + ctx.hu[None, :]
        cx = x[:, None] + ctx.step_a[i][None, :] * ctx.cos_t[i, nh]
        cy = y[:, None] + ctx.step_a[i][None, :] * ctx.sin_t[i, nh]
        a = acts[:, h]
        rank = np.abs(ks[None, :] - a[:, None]) * (kk + 1) + ks[None, :]
        big = np.iinfo(np.int64).max
        if h == 0:
            ok = np.broadcast_to(ctx.feasible0[i][None, :], (p, kk))
            rank = np.where(ok, rank, big)
        else:
            ok_in = inside_np(ctx, cx, cy)
            ok = later_ok_np(ctx, i, cx, cy, nh)
            # strict first, then inside only (ranks offset past every strict rank)
            rank = np.where(ok, rank, np.where(ok_in, rank + kk * (kk + 1), big))
            ok = ok_in
        chosen = np.argmin(rank, axis=1)
        none = ~ok.any(axis=1)
        if none.any():
            depth = np.minimum(
                np.minimum(cx - ctx.x0, ctx.x1 - cx), np.minimum(cy - ctx.y0, ctx.y1 - cy)
            )
            chosen = np.where(none, np.argmax(depth, axis=1), chosen)
        rows = np.arange(p)
        hidx = nh[rows, chosen]
        x = cx[rows, chosen]
        y = cy[rows, chosen]
        out[:, h] = chosen
        pos[:, h, 0] = x
        pos[:, h, 1] = y
        hid[:, h] = hidx
    return out, pos, hid


def inside_np(ctx: Context, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return (ctx.x0 <= x) & (x <= ctx.x1) & (ctx.y0 <= y) & (y <= ctx.y1)


def circle_inside_np(ctx, x, y, c, s, st, r, rc, side):
    cx = x + 0.5 * st * c - side * rc * s
    cy = y + 0.5 * st * s + side * rc * c
    return (ctx.x0 <= cx - r) & (cx + r <= ctx.x1) & (ctx.y0 <= cy - r) & (cy + r <= ctx.y1)


def later_ok_np(
    ctx: Context, i: int | np.integer, x: np.ndarray, y: np.ndarray, nh: np.ndarray
) -> np.ndarray:
    """Vectorised :func:`later_ok`."""
    st, r, rc, km = ctx.step[i], ctx.loop_r[i], ctx.loop_rc[i], ctx.kmax
    cr, sr = ctx.cos_t[i], ctx.sin_t[i]
    left = circle_inside_np(ctx, x, y, cr[nh + km], sr[nh + km], st, r, rc, 1.0)
    right = circle_inside_np(ctx, x, y, cr[nh - km], sr[nh - km], st, r, rc, -1.0)
    return inside_np(ctx, x, y) & (left | right)


def to_action_np(u: np.ndarray, kk: int) -> np.ndarray:
    """Vectorised :func:`to_action_nb`."""
    a = np.floor((u + 1.0) * (kk - 1) / 2.0 + 0.5).astype(np.int64)
    return np.clip(a, 0, kk - 1)
