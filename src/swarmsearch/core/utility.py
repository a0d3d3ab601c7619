"""The multi-objective utility of Section 2.5 (eq 17-21, Remark 1), shared by every planner.

For UAV i with a candidate plan of H steps (positions s_i(k+1..k+H), headings, turns), and the
other UAVs' current plans::

    J_i = w1·J_p - w2·E_c - w3·C_c - w4·W_c                                   (eq 21)

with every term normalised to about [0, 1] (Remark 1):

* J_p (eq 17): the expected detection revenue of the cells the plan senses, with the rule
  regions of the selected association rule (hp / lp) weighted by tau_hp / tau_lp, only for the
  classes the UAV carries, zero on cells explained by a declared contact.  A cell looked at
  again within the same plan counts (1 - pd)^n of its value after n earlier looks (the chance
  the earlier looks all missed a target there), so revisits are never counted twice at full
  value.  A share ``terminal_share`` goes to the value reachable beyond the horizon: the map
  smoothed by an exp(-L1 distance / scale) kernel, read at the plan's last cell.  Normalised by
  H x the best single look anywhere on the map (and the smoothed map by its maximum).
* E_c (eq 18): flight time / (H·dt), constant at constant speed, plus a share ``turn_share``
  for the heading changes, sum |turn| / (H·max_turn).
* C_c (eq 19): c x the fraction of planned steps whose cell another UAV also plans to visit,
  plus ``separation_coef`` x the fraction of (step, other UAV) pairs closer than the minimum
  separation b or farther than the communication range d (eq 15).
* W_c (eq 20): w x the mean over steps of the threat penalty with L_safe = kappa·R_T.

The arrays a decision needs are gathered once by :func:`build_context` (NumPy) into a
:class:`Context`; the evaluation itself exists twice, as a compiled kernel
(:func:`utility_many_nb`) and as a NumPy reference vectorised over paths
(:func:`utility_batch_np`).  Both perform the same floating-point operations in the same order,
so they agree exactly; the tests check it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..config import UtilitySpec
from . import kinematics as kin
from .model import SearchModel
from .state import Observation

FOOT_CELL, FOOT_SWATH = 0, 1
THREAT_HINGE, THREAT_PAPER = 0, 1
OBJ_PAPER, OBJ_DECLARE = 0, 1


class Context(NamedTuple):
    """Everything the utility and path kernels read during one decision (read-only arrays).

    Cells are flattened, c = m·ny + n.  ``hid`` heading indices address ``cos_t``/``sin_t``:
    the heading after a plan prefix is h0 + (hid - joff)·max_turn/(K-1), exact for the evenly
    spaced turns of the model.
    """

    nx: int
    ny: int
    cell: float
    x0: float
    x1: float
    y0: float
    y1: float
    horizon: int
    n_uavs: int
    n_actions: int
    joff: int
    hu: np.ndarray  # [K] int64, heading change of each action in half-units
    stay_action: int  # the grid's stay action (kinematics.STAY_ACTION), -1 without one
    turn_abs: np.ndarray  # [K] |turn| rad
    max_turn: float
    kmax: int  # half-units of the largest turn (K - 1)
    step: np.ndarray  # [N] km per step
    step_a: np.ndarray  # [N, K] km each action moves: step, 0 for a grid's stay (action_tables)
    loop_r: np.ndarray  # [N] radius of the circle flown at the largest turn
    loop_rc: np.ndarray  # [N] distance from a chord's midpoint to that circle's centre
    xy0: np.ndarray  # [N, 2]
    cos_t: np.ndarray  # [N, 2·joff+1]
    sin_t: np.ndarray
    feasible0: np.ndarray  # [N, K] bool, first actions allowed
    alive: np.ndarray  # [N] bool
    carries: np.ndarray  # [N, C] bool
    val: np.ndarray  # [C, ncell] value of a first look per class (eq 17 terms)
    disc_pow: np.ndarray  # [C, L] (1 - pd)^n
    vnorm: np.ndarray  # [N] normaliser of the in-horizon revenue
    phi: np.ndarray  # [N, ncell] smoothed value beyond the horizon, max 1
    vsum: np.ndarray  # [N, ncell] value of a look summed over carried classes
    vmax: np.ndarray  # [N] max of vsum
    rulecell: np.ndarray  # [ncell] bool, hp or lp in a layer some UAV carries
    hpcell: np.ndarray  # [ncell] bool, hp
    ovmask: np.ndarray  # [ncell] bool, cells where overlap counts
    ov_window: int  # -1: overlap at any step; w: only within w steps of the other UAV's visit
    foot_kind: int
    foot_r: int
    foot_size: int
    half_swath: np.ndarray  # [N]
    zeta: float
    turn_share: float
    omega1: float
    omega2: float
    omega3: float
    omega4: float
    c_coll: float
    c_sep: float
    sep2: float
    comm2: float
    threats: np.ndarray  # [M, 3] x, y, L_safe
    threat_form: int
    w_threat: float
    objective: int  # OBJ_PAPER or OBJ_DECLARE
    vtab: np.ndarray  # [C, ncell, L+1] declare: value of n looks at a cell (n >= L: L)
    n_looks: int  # L
    cost_scale: float
    occ_len: int  # ncell·(1 + C): centre-cell counts, then looks per class


# --------------------------------------------------------------------------- building
def region_weights(
    regions: np.ndarray, tau_hp: float, tau_lp: float, rule_terms: str
) -> np.ndarray:
    """[C, nx, ny] multiplier of (pd - pf)·p per cell for the rule terms of eq 17.

    ``paper``: an hp cell on the path is in R_in and in the hp sum, so it counts 1 + tau_hp;
    an lp cell 1 + tau_lp.  ``weight``: hp 1 + tau_hp, lp tau_lp (eq 9's reduction factor: the
    rule says a target is unlikely there, so it is not rewarded).
    """
    w = np.ones(regions.shape, dtype=float)
    if rule_terms == "none":
        return w
    w[regions == 1] = 1.0 + tau_hp
    w[regions == 2] = (1.0 + tau_lp) if rule_terms == "paper" else tau_lp
    return w


def look_values(
    model: SearchModel,
    tpm: np.ndarray,
    search_mask: np.ndarray,
    regions: np.ndarray,
    spec: UtilitySpec,
    tau_hp: float,
    tau_lp: float,
    weighted: bool = True,
) -> np.ndarray:
    """[C, nx, ny] value of one look at each cell per class (eq 17's summand).

    (pd - pf)·p times the region weight, plus pf in the ``paper`` revenue reading; zero where the
    search mask is off (cells explained by a declared contact).
    """
    pd = model.pd[:, None, None]
    pf = model.pf[:, None, None]
    w = region_weights(regions, tau_hp, tau_lp, spec.rule_terms) if weighted else 1.0
    v = (pd - pf) * tpm * w
    if spec.revenue == "paper":
        # each of eq 17's sums carries its own +pf: an hp/lp cell appears in two of them
        n_sums = 1.0
        if weighted and spec.rule_terms == "paper":
            n_sums = 1.0 + ((regions == 1) | (regions == 2))
        v = v + pf * n_sums
    return np.where(search_mask, v, 0.0)


def smooth_value(
    vsum: np.ndarray, cell_km: float, scale_km: float, kernel: str = "sum"
) -> np.ndarray:
    """The value map seen through exp(-(|dx| + |dy|) / scale): [nx, ny].

    ``sum``: the convolution, sum_c' v(c')·k(c - c').  ``max``: max_c' v(c')·k(c - c'), the best
    value reachable discounted by its distance.  The L1 kernel factorises per axis and both sum
    and max distribute over the non-negative factors, and along one axis r^|i-j| is a
    first-order recursion forwards and backwards: O(cells), no matrix products (and so no BLAS
    threads).  :func:`smooth_value_dense` is the plain reference the tests compare it with.
    """
    r = math.exp(-cell_km / scale_km)
    v = np.ascontiguousarray(vsum, dtype=float)
    return smooth_l1_nb(v, r, kernel == "max")


@njit(cache=True)
def smooth_rows_nb(v, r, use_max):
    """Filter every row of v by r^|j - j'| (sum or max), a forward and a backward recursion."""
    nx, ny = v.shape
    out = np.empty((nx, ny))
    fwd = np.empty(ny)
    for m in range(nx):
        acc = 0.0
        for n in range(ny):
            acc = max(v[m, n], r * acc) if use_max else v[m, n] + r * acc
            fwd[n] = acc
        acc = 0.0
        for n in range(ny - 1, -1, -1):
            acc = max(v[m, n], r * acc) if use_max else v[m, n] + r * acc
            out[m, n] = max(fwd[n], acc) if use_max else fwd[n] + acc - v[m, n]
    return out


@njit(cache=True)
def smooth_l1_nb(v, r, use_max):
    """:func:`smooth_value`'s two-pass filter: along y, then along x."""
    along_y = smooth_rows_nb(v, r, use_max)
    return smooth_rows_nb(np.ascontiguousarray(along_y.T), r, use_max).T.copy()


def smooth_value_dense(
    vsum: np.ndarray, cell_km: float, scale_km: float, kernel: str = "sum"
) -> np.ndarray:
    """Reference of :func:`smooth_value` by explicit kernel matrices (O(nx³); tests only)."""
    nx, ny = vsum.shape
    kx = np.exp(-np.abs(np.arange(nx)[:, None] - np.arange(nx)[None, :]) * cell_km / scale_km)
    ky = np.exp(-np.abs(np.arange(ny)[:, None] - np.arange(ny)[None, :]) * cell_km / scale_km)
    if kernel == "sum":
        return kx @ vsum @ ky.T
    rows = (ky[None, :, :] * vsum[:, None, :]).max(axis=2)  # [nx, ny]: best along y
    return (kx[:, :, None] * rows[None, :, :]).max(axis=1)


def value_to_go(v: np.ndarray, cell_km: float, spec: UtilitySpec) -> np.ndarray:
    """[nx, ny] the value beyond the horizon read at a plan's end, max 1 (see UtilitySpec)."""

    def norm(a: np.ndarray) -> np.ndarray:
        top = a.max()
        return a / top if top > 0 else a

    if spec.terminal_share == 0.0:
        return np.zeros_like(v)
    if spec.terminal_kernel == "sum":
        return norm(smooth_value(v, cell_km, spec.terminal_scale_km, "sum"))
    near = norm(smooth_value(v, cell_km, spec.terminal_local_km, "max"))
    if spec.terminal_kernel == "max":
        return near
    return 0.5 * (norm(smooth_value(v, cell_km, spec.terminal_scale_km, "sum")) + near)


def heading_tables(
    heading: np.ndarray, max_turn: float, n_actions: int, horizon: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """cos/sin of every heading reachable within the horizon: ([N, 2J+1], [N, 2J+1], J)."""
    joff = (horizon + 1) * (n_actions - 1)  # one spare turn each side for the safety circles
    half = max_turn / (n_actions - 1)
    ang = heading[:, None] + (np.arange(2 * joff + 1) - joff)[None, :] * half
    return np.cos(ang), np.sin(ang), joff


# --------------------------------------------------------------------------- declare objective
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


def explained_cells(
    model: SearchModel, obs: Observation, radius_km: float, ncls: int, nx: int, ny: int
) -> np.ndarray:
    """[C, nx, ny] cells a declared contact of that class explains: within ``radius_km`` plus
    the distance its target can have covered since the declaration (from the declared position
    and time only, never the truth)."""
    out = np.zeros((ncls, nx, ny), dtype=bool)
    cx = (np.arange(nx) + 0.5) * model.cell_km
    cy = (np.arange(ny) + 0.5) * model.cell_km
    for ct in obs.contacts:
        if ct.cls >= ncls:
            continue
        moved = model.target_speed_kmh * max(0, obs.step - ct.step) * model.dt_s / 3600.0
        r = radius_km + moved
        d2 = (cx[:, None] - ct.xy[0]) ** 2 + (cy[None, :] - ct.xy[1]) ** 2
        out[ct.cls] |= d2 <= r * r
    return out


def evenly_spaced(v: np.ndarray) -> bool:
    """np.allclose(np.diff(v), v[1] - v[0]) for a short vector, without allclose's overhead
    (~50 µs a decision)."""
    d = v[1] - v[0]
    tol = 1e-8 + 1e-5 * abs(d)
    return all(abs((b - a) - d) <= tol for a, b in zip(v[:-1], v[1:], strict=True))


class ModelTables(NamedTuple):
    """The parts of a decision's :class:`Context` that depend on the model only (and, for
    ``disc_pow``, on the horizon): built once per model and kept on it (a frozen dataclass's
    instance dictionary, like ``functools.cached_property``)."""

    k: int
    carries: np.ndarray  # [N, C] bool
    carries_f: np.ndarray  # [N, C] float
    cells_across: np.ndarray
    hu: np.ndarray
    step: np.ndarray
    step_a: np.ndarray
    loop_r: np.ndarray
    loop_rc: np.ndarray
    turn_abs: np.ndarray
    half_swath: np.ndarray
    grid: bool
    stay: bool
    disc_pow: dict  # horizon -> [C, looks]


def model_tables(model: SearchModel) -> ModelTables:
    """:class:`ModelTables` of ``model``, computed on first use."""
    cached = model.__dict__.get("_context_tables")
    if cached is not None:
        return cached
    turns = np.asarray(model.turns, dtype=float)
    k = turns.shape[0]
    stay = bool(getattr(model, "allow_stay", False))
    even = turns[1:] if stay else turns  # the stay's turn is 0
    if even.shape[0] >= 2 and not evenly_spaced(even):
        raise ValueError("the planners need evenly spaced turns (model.turns = linspace)")
    carries = np.ascontiguousarray(np.asarray(model.carries, dtype=bool))
    cells_across = np.maximum(1.0, np.round(np.asarray(model.swath_km) / model.cell_km))
    if model.footprint_kind == "cell":
        cells_across = np.ones(model.n_uavs)
    grid = getattr(model, "motion", "turns") != "turns"
    hu, step_factor = kin.action_tables(k, stay)
    step = np.asarray(model.step_km, dtype=float)
    tables = ModelTables(
        k=k,
        carries=carries,
        carries_f=carries.astype(float),
        cells_across=cells_across,
        hu=hu,
        step=step,
        step_a=np.ascontiguousarray(step[:, None] * step_factor[None, :]),
        loop_r=step / (2.0 * math.sin(model.max_turn_rad / 2.0)),
        loop_rc=step / (2.0 * math.tan(model.max_turn_rad / 2.0))
        if model.max_turn_rad < math.pi
        else np.zeros(model.n_uavs),
        turn_abs=np.zeros(k) if grid else np.abs(turns),
        half_swath=np.asarray(model.swath_km, dtype=float) / 2.0,
        grid=grid,
        stay=stay,
        disc_pow={},
    )
    model.__dict__["_context_tables"] = tables
    return tables


def build_context(
    model: SearchModel,
    obs: Observation,
    spec: UtilitySpec,
    horizon: int,
    tau_hp: float = 1.0,
    tau_lp: float = 0.5,
) -> Context:
    """Gather the arrays of one decision (NumPy; shared by the kernels and the reference)."""
    tb = model_tables(model)
    k = tb.k
    n = model.n_uavs
    tpm = np.asarray(obs.tpm, dtype=float)
    c, nx, ny = tpm.shape
    mask = np.asarray(obs.search_mask, dtype=bool)
    regions = np.asarray(obs.regions)
    if spec.objective == "declare" and spec.explain_radius_km > 0 and obs.contacts:
        mask = mask & ~explained_cells(model, obs, spec.explain_radius_km, c, nx, ny)
    val = look_values(model, tpm, mask, regions, spec, tau_hp, tau_lp)
    carries = tb.carries[:, :c]
    vflat = val.reshape(c, -1)
    vsum = np.einsum("nk,kc->nc", tb.carries_f[:, :c], vflat).reshape(n, -1)  # no BLAS
    vmax = vsum.max(axis=1) if vsum.size else np.zeros(n)
    vnorm = horizon * tb.cells_across * np.maximum(vmax, 1e-12)
    declare = spec.objective == "declare"
    n_looks = int(spec.max_looks) if declare else 1
    if declare:
        pd_c = np.asarray(model.pd, dtype=float)[:c]
        pf_c = np.asarray(model.pf, dtype=float)[:c]
        k_follow = int(spec.follow_looks)
        v_now = declare_table_nb(
            np.ascontiguousarray(tpm.reshape(c, -1)),
            np.ascontiguousarray(mask.reshape(c, -1)),
            pd_c,
            pf_c,
            float(model.confirm_threshold),
            n_looks + max(k_follow, spec.tail_looks),
            float(spec.declare_weight),
            float(spec.detect_weight),
            float(spec.false_weight),
        )
        share = float(spec.follow_share) if k_follow > 0 else 0.0
        vtab = (1.0 - share) * v_now[:, :, : n_looks + 1] + share * v_now[
            :, :, k_follow : k_follow + n_looks + 1
        ]
    else:
        vtab = np.zeros((c, 1, 1))
    if declare:
        phi = declare_tail(
            v_now,
            carries,
            np.asarray(obs.uav_xy, dtype=float),
            np.asarray(obs.uav_alive, dtype=bool),
            nx,
            ny,
            model.cell_km,
            spec,
        )
    else:
        phi = np.zeros((n, nx * ny))
        cache: dict[bytes, np.ndarray] = {}
        for i in range(n):
            key = carries[i].tobytes()
            if key not in cache:
                cache[key] = value_to_go(vsum[i].reshape(nx, ny), model.cell_km, spec).reshape(-1)
            phi[i] = cache[key]
    disc_pow = tb.disc_pow.get((horizon, c))
    if disc_pow is None:
        pd = np.asarray(model.pd, dtype=float)[:c]
        looks = horizon * model.footprint_size + 1
        disc_pow = np.ascontiguousarray((1.0 - pd)[:, None] ** np.arange(looks)[None, :])
        tb.disc_pow[(horizon, c)] = disc_pow
    carried_layers = carries.any(axis=0)
    reg_c = regions[carried_layers] if carried_layers.any() else regions[:0]
    hpcell = (reg_c == 1).any(axis=0).reshape(-1) if reg_c.size else np.zeros(nx * ny, bool)
    rulecell = ((reg_c == 1) | (reg_c == 2)).any(axis=0).reshape(-1) if reg_c.size else hpcell
    ovmask = rulecell.copy() if spec.overlap_cells == "rules" else np.ones(nx * ny, dtype=bool)
    cos_t, sin_t, joff = heading_tables(
        np.asarray(obs.uav_heading, dtype=float), model.max_turn_rad, k, horizon
    )
    grid = tb.grid
    stay = tb.stay
    hu = tb.hu
    if grid:  # exact cell offsets (√2 on a diagonal); a grid move costs no turning
        cos_t, sin_t = kin.grid_step_tables(
            np.asarray(obs.uav_heading, dtype=float), k, joff, model.motion
        )
    x0, x1, y0, y1 = model.airspace
    th = np.asarray(obs.threats, dtype=float).reshape(-1, 3)
    fk = FOOT_CELL if model.footprint_kind == "cell" else FOOT_SWATH
    r = (int(math.isqrt(model.footprint_size)) - 1) // 2
    comm = model.comm_range_km
    return Context(
        nx=nx,
        ny=ny,
        cell=float(model.cell_km),
        x0=float(x0),
        x1=float(x1),
        y0=float(y0),
        y1=float(y1),
        horizon=int(horizon),
        n_uavs=n,
        n_actions=k,
        joff=joff,
        hu=hu,
        stay_action=kin.STAY_ACTION if stay else -1,
        turn_abs=tb.turn_abs,
        max_turn=float(model.max_turn_rad),
        kmax=k - 1,
        step=tb.step,
        step_a=tb.step_a,
        loop_r=tb.loop_r,
        loop_rc=tb.loop_rc,
        xy0=np.ascontiguousarray(np.asarray(obs.uav_xy, dtype=float)),
        cos_t=cos_t,
        sin_t=sin_t,
        feasible0=np.ascontiguousarray(np.asarray(obs.feasible, dtype=bool)),
        alive=np.asarray(obs.uav_alive, dtype=bool).copy(),
        carries=np.ascontiguousarray(carries),
        val=np.ascontiguousarray(vflat),
        disc_pow=disc_pow,
        vnorm=vnorm.astype(float),
        phi=phi,
        vsum=np.ascontiguousarray(vsum),
        vmax=vmax.astype(float),
        rulecell=np.ascontiguousarray(rulecell),
        hpcell=np.ascontiguousarray(hpcell),
        ovmask=ovmask,
        ov_window=int(spec.overlap_window),
        foot_kind=fk,
        foot_r=r,
        foot_size=int(model.footprint_size),
        half_swath=tb.half_swath,
        zeta=float(spec.terminal_share),
        turn_share=float(spec.turn_share),
        omega1=float(spec.omega1),
        omega2=float(spec.omega2),
        omega3=float(spec.omega3),
        omega4=float(spec.omega4),
        c_coll=float(spec.collision_coef),
        c_sep=float(spec.separation_coef),
        sep2=float(model.min_separation_km) ** 2,
        comm2=(float(comm) ** 2 if math.isfinite(comm) else math.inf),
        threats=np.ascontiguousarray(th),
        threat_form=THREAT_HINGE if spec.threat_form == "hinge" else THREAT_PAPER,
        w_threat=float(spec.threat_coef),
        objective=OBJ_DECLARE if declare else OBJ_PAPER,
        vtab=np.ascontiguousarray(vtab),
        n_looks=n_looks,
        cost_scale=float(spec.cost_scale),
        occ_len=nx * ny * (1 + c),
    )


def utility_floor(ctx: Context) -> float:
    """The lowest utility any plan can have (every cost at its normalised maximum)."""
    if ctx.objective == OBJ_DECLARE:
        looks = ctx.horizon * max(1, ctx.foot_size) * ctx.val.shape[0]
        costs = ctx.omega2 + ctx.omega3 * ctx.c_sep + ctx.omega4 * ctx.w_threat
        return ctx.omega1 * looks * min(0.0, _min_step(ctx)) - ctx.cost_scale * costs
    return -(ctx.omega2 + ctx.omega3 * (ctx.c_coll + ctx.c_sep) + ctx.omega4 * ctx.w_threat)


def _min_step(ctx: Context) -> float:
    """The most negative value one more look at a cell can add (a false-contact risk)."""
    if ctx.vtab.shape[2] < 2:
        return 0.0
    return float(np.diff(ctx.vtab, axis=2).min(initial=0.0))


# --------------------------------------------------------------------------- compiled kernel
# Inner helpers take scalars only: numba reference-counts every array argument of a call, which
# would cost more than the arithmetic here.  Arrays are read into locals once per batch.
@njit(cache=True)
def cell_at(x, y, cell, nx, ny):
    """Flat cell index of a position, -1 outside the search area (the turning margin)."""
    m = math.floor(x / cell)
    n = math.floor(y / cell)
    if m < 0 or m >= nx or n < 0 or n >= ny:
        return -1
    return m * ny + n


@njit(cache=True)
def cell_index(ctx, x, y):
    """:func:`cell_at` with the grid of a context (for code outside the hot loops)."""
    return cell_at(x, y, ctx.cell, ctx.nx, ctx.ny)


@njit(cache=True)
def clamped_at(x, y, cell, nx, ny):
    """Flat index of the area cell nearest to a position (for reading the smoothed map)."""
    m = min(max(math.floor(x / cell), 0), nx - 1)
    n = min(max(math.floor(y / cell), 0), ny - 1)
    return m * ny + n


@njit(cache=True)
def swath_cells(x, y, ux, uy, cell, nx, ny, r, half_swath, buf):
    """Cells of the swath footprint (eq 16) at (x, y), heading (ux, uy), into ``buf``.

    Same selection as :func:`swarmsearch.core.sensing.footprints`; returns how many.
    """
    bm = math.floor(x / cell)
    bn = math.floor(y / cell)
    nf = 0
    for dm in range(-r, r + 1):
        mm = bm + dm
        for dn in range(-r, r + 1):
            nn = bn + dn
            if mm < 0 or mm >= nx or nn < 0 or nn >= ny:
                continue
            cx = (mm + 0.5) * cell - x
            cy = (nn + 0.5) * cell - y
            along = cx * ux + cy * uy
            across = -cx * uy + cy * ux
            if (abs(across) <= half_swath and abs(along) <= cell / 2.0) or (dm == 0 and dn == 0):
                buf[nf] = mm * ny + nn
                nf += 1
    return nf


@njit(cache=True)
def utility_many_nb(ctx, i, pos, hid, acts, occ, opos, oon, vis, buf, out_j, out_t):
    """Utility J_i (eq 21) of P plans of UAV i into out_j [P]; terms J_p, E_c, C_c, W_c into
    out_t [P, 4].

    Args:
        pos: [P, H, 2] planned positions.  hid: [P, H] heading indices.  acts: [P, H] actions.
        occ: [ncell] how many (UAV, step) entries of the other UAVs' plans fall in each cell.
        opos: [N, H, 2] the other UAVs' planned positions; oon: [N] which of them count.
        vis: [ncell] zeros (scratch, left zero).  buf: [F] scratch.
    """
    n_p, h_len = acts.shape
    cell = ctx.cell
    nx = ctx.nx
    ny = ctx.ny
    val = ctx.val
    disc = ctx.disc_pow
    carr = ctx.carries[i]
    ncls = val.shape[0]
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    swath = ctx.foot_kind == FOOT_SWATH
    r = ctx.foot_r
    hs = ctx.half_swath[i]
    phi = ctx.phi[i]
    vnorm = ctx.vnorm[i]
    zeta = ctx.zeta
    turn_abs = ctx.turn_abs
    ovmask = ctx.ovmask
    th = ctx.threats
    nth = th.shape[0]
    hinge = ctx.threat_form == THREAT_HINGE
    declare = ctx.objective == OBJ_DECLARE
    vtab = ctx.vtab
    nl = ctx.n_looks
    ncell = nx * ny
    n_oth = 0
    for j in range(oon.shape[0]):
        if oon[j]:
            n_oth += 1
    for q in range(n_p):
        # J_p: eq 17's revenue of every sensed cell, discounted by earlier looks within the plan;
        # declare: the change in expected declarations (and first detections) this plan's looks
        # make on top of the other UAVs' planned looks at the same cells
        rev = 0.0
        for h in range(h_len):
            x = pos[q, h, 0]
            y = pos[q, h, 1]
            if swath:
                nf = swath_cells(x, y, cos_r[hid[q, h]], sin_r[hid[q, h]], cell, nx, ny, r, hs, buf)
            else:
                c = cell_at(x, y, cell, nx, ny)
                nf = 0
                if c >= 0:
                    buf[0] = c
                    nf = 1
            for f in range(nf):
                c = buf[f]
                nlook = vis[c]
                for k in range(ncls):
                    if carr[k]:
                        if declare:
                            n0 = occ[(1 + k) * ncell + c] + nlook
                            rev += vtab[k, c, min(n0 + 1, nl)] - vtab[k, c, min(n0, nl)]
                        else:
                            rev += val[k, c] * disc[k, nlook]
                vis[c] = nlook + 1
        for h in range(h_len):  # leave the scratch clean for the next plan
            x = pos[q, h, 0]
            y = pos[q, h, 1]
            if swath:
                nf = swath_cells(x, y, cos_r[hid[q, h]], sin_r[hid[q, h]], cell, nx, ny, r, hs, buf)
                for f in range(nf):
                    vis[buf[f]] = 0
            else:
                c = cell_at(x, y, cell, nx, ny)
                if c >= 0:
                    vis[c] = 0
        tail = phi[clamped_at(pos[q, h_len - 1, 0], pos[q, h_len - 1, 1], cell, nx, ny)]
        if declare:
            jp = rev + tail
        else:
            jp = (1.0 - zeta) * rev / vnorm + zeta * tail
        # E_c, eq 18: flight time (constant at constant speed) and turning
        turn = 0.0
        for h in range(h_len):
            turn += turn_abs[acts[q, h]]
        ec = 1.0 - ctx.turn_share
        if ctx.max_turn > 0.0:
            ec += ctx.turn_share * turn / (h_len * ctx.max_turn)
        # C_c, eq 19: cells the others also plan to visit; separation / comm range (eq 15)
        nov = 0
        if not declare and ctx.ov_window < 0:  # declare: coordination is in J_p
            for h in range(h_len):
                c = cell_at(pos[q, h, 0], pos[q, h, 1], cell, nx, ny)
                if c >= 0 and ovmask[c] and occ[c] > 0:
                    nov += 1
        elif not declare:
            w = ctx.ov_window
            for h in range(h_len):
                c = cell_at(pos[q, h, 0], pos[q, h, 1], cell, nx, ny)
                if c < 0 or not ovmask[c]:
                    continue
                hit = False
                for j in range(opos.shape[0]):
                    if not oon[j]:
                        continue
                    for h2 in range(max(0, h - w), min(opos.shape[1], h + w + 1)):
                        if cell_at(opos[j, h2, 0], opos[j, h2, 1], cell, nx, ny) == c:
                            hit = True
                            break
                    if hit:
                        break
                if hit:
                    nov += 1
        nsep = 0
        for j in range(opos.shape[0]):
            if not oon[j]:
                continue
            for h in range(h_len):
                dx = pos[q, h, 0] - opos[j, h, 0]
                dy = pos[q, h, 1] - opos[j, h, 1]
                d2 = dx * dx + dy * dy
                if d2 < ctx.sep2 or d2 > ctx.comm2:
                    nsep += 1
        cc = ctx.c_coll * nov / h_len + ctx.c_sep * nsep / (h_len * max(1, n_oth))
        # W_c, eq 20: threat disks of radius L_safe = kappa·R_T
        wsum = 0.0
        if nth > 0:
            for h in range(h_len):
                s = 0.0
                for m in range(nth):
                    dx = pos[q, h, 0] - th[m, 0]
                    dy = pos[q, h, 1] - th[m, 1]
                    dist = math.sqrt(dx * dx + dy * dy)
                    ls = th[m, 2]
                    if hinge:
                        if ls > 0.0 and dist < ls:
                            s += 1.0 - dist / ls
                    elif ls > 0.0:
                        s = max(s, ls / (dist + ls))
                wsum += min(s, 1.0)
        wc = ctx.w_threat * wsum / h_len
        out_t[q, 0] = jp
        out_t[q, 1] = ec
        out_t[q, 2] = cc
        out_t[q, 3] = wc
        if declare:
            cost = ctx.omega2 * ec + ctx.omega3 * cc + ctx.omega4 * wc
            out_j[q] = ctx.omega1 * jp - ctx.cost_scale * cost
        else:
            out_j[q] = ctx.omega1 * jp - ctx.omega2 * ec - ctx.omega3 * cc - ctx.omega4 * wc


@njit(cache=True)
def utility_batch_nb(ctx, i, pos, hid, acts, occ, opos, oon):
    """Compiled twin of :func:`utility_batch_np`: ([P] J, [P, 4] terms)."""
    p = pos.shape[0]
    out = np.empty(p)
    terms = np.empty((p, 4))
    vis = np.zeros(ctx.nx * ctx.ny, dtype=np.int64)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    utility_many_nb(ctx, i, pos, hid, acts, occ, opos, oon, vis, buf, out, terms)
    return out, terms


# --------------------------------------------------------------------------- NumPy reference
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
