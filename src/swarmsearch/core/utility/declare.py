"""The declare objective's tables: the chance that n looks take a cell across the confirmation
threshold (exact sequential Bayes over the readings), the value of n looks per cell, and its
value beyond the horizon shared out among the fleet (Voronoi cells or greedy claims)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...config import UtilitySpec
from .values import smooth_value


@njit(cache=True)
def crossing_probs_nb(l0, a, b, thr, pd, pf, n_looks, out_pres, out_abs):
    """P(the log-odds crosses ``thr`` within n looks) for n = 0..L, given a target present
    (readings Bernoulli(pd)) and absent (Bernoulli(pf)), starting from log-odds ``l0``.

    A detection adds ``a`` = log(pd/pf), a miss ``b`` = log((1-pd)/(1-pf)); the first look after
    which the posterior reaches the threshold declares the contact (absorbing).  The readings are
    exchangeable given the state, so only the number of looks matters, not their order or time.
    """
    alive_p = np.zeros(n_looks + 1)
    alive_a = np.zeros(n_looks + 1)
    nxt_p = np.zeros(n_looks + 1)
    nxt_a = np.zeros(n_looks + 1)
    alive_p[0] = 1.0
    alive_a[0] = 1.0
    out_pres[0] = 0.0
    out_abs[0] = 0.0
    for j in range(n_looks):
        cp = 0.0
        ca = 0.0
        for d in range(j + 2):
            nxt_p[d] = 0.0
            nxt_a[d] = 0.0
        for d in range(j + 1):
            mp = alive_p[d]
            ma = alive_a[d]
            if mp == 0.0 and ma == 0.0:
                continue
            up = l0 + (d + 1) * a + (j - d) * b >= thr
            dn = l0 + d * a + (j - d + 1) * b >= thr
            if up:
                cp += mp * pd
                ca += ma * pf
            else:
                nxt_p[d + 1] += mp * pd
                nxt_a[d + 1] += ma * pf
            if dn:
                cp += mp * (1.0 - pd)
                ca += ma * (1.0 - pf)
            else:
                nxt_p[d] += mp * (1.0 - pd)
                nxt_a[d] += ma * (1.0 - pf)
        for d in range(j + 2):
            alive_p[d] = nxt_p[d]
            alive_a[d] = nxt_a[d]
        out_pres[j + 1] = out_pres[j] + cp
        out_abs[j + 1] = out_abs[j] + ca


LOG_CERTAIN = 1.0e6
"""Stands for an infinite log-likelihood ratio (a reading that is certain under one state): it
crosses any threshold in one look, and the paths that would add +inf and -inf carry zero
probability, so the crossing probabilities are the exact limits."""


@njit(cache=True)
def log_ratio_nb(num, den):
    """log(num / den) for likelihoods in [0, 1], with the certain limits ±LOG_CERTAIN."""
    if den <= 0.0:
        return LOG_CERTAIN if num > 0.0 else 0.0
    if num <= 0.0:
        return -LOG_CERTAIN
    return max(-LOG_CERTAIN, min(LOG_CERTAIN, math.log(num / den)))


@njit(cache=True)
def declare_table_nb(p, mask, pd, pf, thr, n_looks, w_decl, w_det, w_false):
    """[C, ncell, L+1]: the value of n looks at each cell under the declare objective.

    V(n) = w_decl·(p·A(n) - w_false·(1 - p)·B(n)) + w_det·p·(1 - (1 - pd)^n), with A and B of
    :func:`crossing_probs_nb`; zero where the search mask is off (explained by a contact).
    """
    ncls, ncell = p.shape
    out = np.zeros((ncls, ncell, n_looks + 1))
    ap = np.zeros(n_looks + 1)
    aa = np.zeros(n_looks + 1)
    lthr = math.log(thr / (1.0 - thr))
    for k in range(ncls):
        a = log_ratio_nb(pd[k], pf[k])
        b = log_ratio_nb(1.0 - pd[k], 1.0 - pf[k])
        for c in range(ncell):
            if not mask[k, c]:
                continue
            q = min(max(p[k, c], 1e-12), 1.0 - 1e-12)
            if q <= 1e-12:
                continue
            crossing_probs_nb(math.log(q / (1.0 - q)), a, b, lthr, pd[k], pf[k], n_looks, ap, aa)
            miss = 1.0
            for n in range(n_looks + 1):
                out[k, c, n] = (
                    w_decl * (q * ap[n] - w_false * (1.0 - q) * aa[n]) + w_det * q * (1.0 - miss)
                )
                miss *= 1.0 - pd[k]
    return out


def declare_table_np(
    p: np.ndarray,
    mask: np.ndarray,
    pd: np.ndarray,
    pf: np.ndarray,
    thr: float,
    n_looks: int,
    w_decl: float,
    w_det: float,
    w_false: float,
) -> np.ndarray:
    """NumPy reference of :func:`declare_table_nb`, vectorised over cells (for the tests)."""
    ncls, ncell = p.shape
    out = np.zeros((ncls, ncell, n_looks + 1))
    lthr = math.log(thr / (1.0 - thr))
    for k in range(ncls):
        q = np.clip(p[k], 1e-12, 1.0 - 1e-12)
        l0 = np.log(q / (1.0 - q))
        a = log_ratio_nb(pd[k], pf[k])
        b = log_ratio_nb(1.0 - pd[k], 1.0 - pf[k])
        alive_p = np.zeros((ncell, n_looks + 1))
        alive_a = np.zeros((ncell, n_looks + 1))
        alive_p[:, 0] = alive_a[:, 0] = 1.0
        big_a = np.zeros((ncell, n_looks + 1))
        big_b = np.zeros((ncell, n_looks + 1))
        for j in range(n_looks):
            nxt_p = np.zeros_like(alive_p)
            nxt_a = np.zeros_like(alive_a)
            cp = np.zeros(ncell)
            ca = np.zeros(ncell)
            for d in range(j + 1):
                up = l0 + (d + 1) * a + (j - d) * b >= lthr
                dn = l0 + d * a + (j - d + 1) * b >= lthr
                mp, ma = alive_p[:, d], alive_a[:, d]
                cp += np.where(up, mp * pd[k], 0.0) + np.where(dn, mp * (1 - pd[k]), 0.0)
                ca += np.where(up, ma * pf[k], 0.0) + np.where(dn, ma * (1 - pf[k]), 0.0)
                nxt_p[:, d + 1] += np.where(up, 0.0, mp * pd[k])
                nxt_a[:, d + 1] += np.where(up, 0.0, ma * pf[k])
                nxt_p[:, d] += np.where(dn, 0.0, mp * (1 - pd[k]))
                nxt_a[:, d] += np.where(dn, 0.0, ma * (1 - pf[k]))
            alive_p, alive_a = nxt_p, nxt_a
            big_a[:, j + 1] = big_a[:, j] + cp
            big_b[:, j + 1] = big_b[:, j] + ca
        det = 1.0 - (1.0 - pd[k]) ** np.arange(n_looks + 1)
        v = w_decl * (q[:, None] * big_a - w_false * (1 - q)[:, None] * big_b)
        v = v + w_det * q[:, None] * det[None, :]
        ok = mask[k] & (q > 1e-12)
        out[k] = np.where(ok[:, None], v, 0.0)
    return out


def declare_tail(
    vtab: np.ndarray,
    carries: np.ndarray,
    xy: np.ndarray,
    alive: np.ndarray,
    nx: int,
    ny: int,
    cell_km: float,
    spec: UtilitySpec,
) -> np.ndarray:
    """[N, ncell] the declare objective's value beyond the horizon, read at a plan's end.

    After the horizon each UAV is taken to serve the cells nearer to it than to any other living
    UAV (a Voronoi partition by the current positions, so the fleet's tails do not all claim the
    same cells) and to collect the best of them: ``tail_weight`` x the value of ``tail_looks``
    looks at a cell, discounted by exp(-L1 distance / tail_scale_km) from the plan's end.  In
    targets, like the rest of J_p.
    """
    n = xy.shape[0]
    out = np.zeros((n, nx * ny))
    if spec.tail_weight == 0.0 or n == 0:
        return out
    looks = min(spec.tail_looks, vtab.shape[2] - 1)
    cx = (np.arange(nx) + 0.5) * cell_km
    cy = (np.arange(ny) + 0.5) * cell_km
    dx = cx[None, :, None] - xy[:, 0, None, None]
    dy = cy[None, None, :] - xy[:, 1, None, None]
    d2 = dx**2 + dy**2
    d2 = np.where(alive[:, None, None], d2, np.inf).reshape(n, -1)
    gs = np.maximum(np.einsum("nk,kc->nc", carries.astype(float), vtab[:, :, looks]), 0.0)
    keep = np.ones((n, nx * ny))
    if spec.tail_partition == "voronoi":
        owner = np.argmin(d2, axis=0)
        keep = (owner[None, :] == np.arange(n)[:, None]).astype(float)
    elif spec.tail_partition == "claims":
        keep = tail_claims(gs, d2, alive, cx, cy, spec.tail_far_km, spec.tail_claim_km)
    for i in range(n):
        if not alive[i]:
            continue
        g2 = (gs[i] * keep[i]).reshape(nx, ny)
        far = spec.tail_far_share
        sm = (1.0 - far) * smooth_value(g2, cell_km, spec.tail_scale_km, spec.tail_kernel)
        if far > 0.0:
            sm = sm + far * smooth_value(g2, cell_km, spec.tail_far_km, spec.tail_kernel)
        out[i] = spec.tail_weight * sm.reshape(-1)
    return out


def tail_claims(
    g: np.ndarray,
    d2: np.ndarray,
    alive: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    reach_km: float,
    claim_km: float,
) -> np.ndarray:
    """[N, ncell] the share of each cell's value left to each UAV by the others' claims.

    A greedy auction: among the UAVs without a claim, the one whose best cell scores highest
    (value x exp(-distance / reach_km)) claims it; the claimed cell and its surroundings (a
    Gaussian of sd ``claim_km``) lose that share of their value for every later bidder.  Each UAV
    then keeps the map less the claims of all the *other* UAVs (its own claim stays its own).
    """
    n, ncell = g.shape
    dist = np.sqrt(np.where(np.isfinite(d2), d2, 0.0))
    reach = np.where(np.isfinite(d2), np.exp(-dist / reach_km), 0.0)
    px = np.repeat(cx, cy.shape[0])
    py = np.tile(cy, cx.shape[0])
    left = np.ones(ncell)
    kernels = np.zeros((n, ncell))
    todo = [i for i in range(n) if alive[i]]
    while todo:
        scores = [(g[i] * left * reach[i]) for i in todo]
        best = [float(s.max()) for s in scores]
        k = int(np.argmax(best))
        i = todo.pop(k)
        if best[k] <= 0.0:
            continue
        c = int(np.argmax(scores[k]))
        ker = np.exp(-((px - px[c]) ** 2 + (py - py[c]) ** 2) / (2.0 * claim_km**2))
        kernels[i] = ker
        left = left * (1.0 - ker)
    keep = np.ones((n, ncell))
    for i in range(n):
        for j in range(n):
            if j != i:
                keep[i] *= 1.0 - kernels[j]
    return keep
