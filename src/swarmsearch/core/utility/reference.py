"""The NumPy reference of the utility, vectorised over plans (:func:`utility_batch_np`): the
same floating-point operations in the same order as the compiled kernel, so they agree exactly."""

from __future__ import annotations

import numpy as np

from .context import FOOT_CELL, OBJ_DECLARE, THREAT_HINGE, Context


def cells_np(ctx: Context, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Flat cell indices of positions, -1 outside the area (vectorised :func:`cell_index`)."""
    m = np.floor(x / ctx.cell).astype(np.int64)
    n = np.floor(y / ctx.cell).astype(np.int64)
    ok = (m >= 0) & (m < ctx.nx) & (n >= 0) & (n < ctx.ny)
    return np.where(ok, m * ctx.ny + n, -1)


def footprints_np(
    ctx: Context, i: int | np.integer, x: np.ndarray, y: np.ndarray, hid: np.ndarray
) -> np.ndarray:
    """[P, G] cells sensed at P positions (-1 where not sensed), in the kernel's order."""
    if ctx.foot_kind == FOOT_CELL:
        return cells_np(ctx, x, y)[:, None]
    cs = ctx.cell
    bm = np.floor(x / cs).astype(np.int64)
    bn = np.floor(y / cs).astype(np.int64)
    ux = ctx.cos_t[i, hid]
    uy = ctx.sin_t[i, hid]
    r = ctx.foot_r
    cols = []
    for dm in range(-r, r + 1):
        mm = bm + dm
        for dn in range(-r, r + 1):
            nn = bn + dn
            inside = (mm >= 0) & (mm < ctx.nx) & (nn >= 0) & (nn < ctx.ny)
            cx = (mm + 0.5) * cs - x
            cy = (nn + 0.5) * cs - y
            along = cx * ux + cy * uy
            across = -cx * uy + cy * ux
            sel = (np.abs(across) <= ctx.half_swath[i]) & (np.abs(along) <= cs / 2.0)
            if dm == 0 and dn == 0:
                sel = np.ones_like(sel)
            cols.append(np.where(inside & sel, mm * ctx.ny + nn, -1))
    return np.stack(cols, axis=1)


def utility_batch_np(
    ctx: Context,
    i: int | np.integer,
    pos: np.ndarray,
    hid: np.ndarray,
    acts: np.ndarray,
    occ: np.ndarray,
    opos: np.ndarray,
    oon: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Utility J_i (eq 21) of P plans of UAV i: ([P] J, [P, 4] terms J_p, E_c, C_c, W_c).

    Args as :func:`utility_many_nb`: pos [P, H, 2], hid [P, H] and
    acts [P, H].
    """
    p, h_len = pos.shape[0], pos.shape[1]
    ar = np.arange(p)
    declare = ctx.objective == OBJ_DECLARE
    ncell = ctx.nx * ctx.ny
    ncls = ctx.val.shape[0]
    counts = np.zeros((p, ctx.nx * ctx.ny), dtype=np.int64)
    rev = np.zeros(p)
    for h in range(h_len):
        cells = footprints_np(ctx, i, pos[:, h, 0], pos[:, h, 1], hid[:, h])
        for g in range(cells.shape[1]):
            c = cells[:, g]
            ok = c >= 0
            cs = np.where(ok, c, 0)
            nlook = counts[ar, cs]
            for k in range(ncls):
                if ctx.carries[i, k]:
                    if declare:
                        n0 = occ[(1 + k) * ncell + cs] + nlook
                        hi = ctx.vtab[k, cs, np.minimum(n0 + 1, ctx.n_looks)]
                        lo = ctx.vtab[k, cs, np.minimum(n0, ctx.n_looks)]
                        rev = rev + np.where(ok, hi - lo, 0.0)
                    else:
                        rev = rev + np.where(ok, ctx.val[k, cs] * ctx.disc_pow[k, nlook], 0.0)
            counts[ar[ok], cs[ok]] += 1
    m = np.clip(np.floor(pos[:, -1, 0] / ctx.cell).astype(np.int64), 0, ctx.nx - 1)
    n = np.clip(np.floor(pos[:, -1, 1] / ctx.cell).astype(np.int64), 0, ctx.ny - 1)
    tail = ctx.phi[i, m * ctx.ny + n]
    if declare:
        jp = rev + tail
    else:
        jp = (1.0 - ctx.zeta) * rev / ctx.vnorm[i] + ctx.zeta * tail
    turn = np.zeros(p)
    for h in range(h_len):
        turn = turn + ctx.turn_abs[acts[:, h]]
    ec = np.full(p, 1.0 - ctx.turn_share)
    if ctx.max_turn > 0.0:
        ec = ec + ctx.turn_share * turn / (h_len * ctx.max_turn)
    nov = np.zeros(p, dtype=np.int64)
    for h in range(0 if declare else h_len):
        c = cells_np(ctx, pos[:, h, 0], pos[:, h, 1])
        cs = np.where(c >= 0, c, 0)
        if ctx.ov_window < 0:
            near = occ[cs] > 0
        else:
            w = ctx.ov_window
            near = np.zeros(p, dtype=bool)
            for j in range(opos.shape[0]):
                if not oon[j]:
                    continue
                for h2 in range(max(0, h - w), min(opos.shape[1], h + w + 1)):
                    oc = cells_np(ctx, opos[j, h2, 0:1], opos[j, h2, 1:2])[0]
                    near |= c == oc
        nov += ((c >= 0) & ctx.ovmask[cs] & near).astype(np.int64)
    nsep = np.zeros(p, dtype=np.int64)
    n_oth = int(np.count_nonzero(oon))
    for j in range(opos.shape[0]):
        if not oon[j]:
            continue
        for h in range(h_len):
            dx = pos[:, h, 0] - opos[j, h, 0]
            dy = pos[:, h, 1] - opos[j, h, 1]
            d2 = dx * dx + dy * dy
            nsep += ((d2 < ctx.sep2) | (d2 > ctx.comm2)).astype(np.int64)
    cc = ctx.c_coll * nov / h_len + ctx.c_sep * nsep / (h_len * max(1, n_oth))
    wsum = np.zeros(p)
    nth = ctx.threats.shape[0]
    if nth > 0:
        for h in range(h_len):
            s = np.zeros(p)
            for mth in range(nth):
                dx = pos[:, h, 0] - ctx.threats[mth, 0]
                dy = pos[:, h, 1] - ctx.threats[mth, 1]
                dist = np.sqrt(dx * dx + dy * dy)
                ls = ctx.threats[mth, 2]
                if ctx.threat_form == THREAT_HINGE:
                    if ls > 0.0:
                        s = s + np.where(dist < ls, 1.0 - dist / ls, 0.0)
                elif ls > 0.0:
                    s = np.maximum(s, ls / (dist + ls))
            wsum = wsum + np.minimum(s, 1.0)
    wc = ctx.w_threat * wsum / h_len
    if declare:
        cost = ctx.omega2 * ec + ctx.omega3 * cc + ctx.omega4 * wc
        j_val = ctx.omega1 * jp - ctx.cost_scale * cost
    else:
        j_val = ctx.omega1 * jp - ctx.omega2 * ec - ctx.omega3 * cc - ctx.omega4 * wc
    return j_val, np.stack([jp, ec, cc, wc], axis=1)
