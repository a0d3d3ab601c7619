"""What a look at a cell is worth (eq 17's summand) and the value beyond the horizon.

:func:`look_values` is the revenue of one look per class (rule-region weights of
:func:`region_weights`, zero on cells a declared contact explains: :func:`explained_cells`);
:func:`value_to_go` the smoothed map a plan's end reads (:func:`smooth_value`, an exp(-L1 / scale)
filter in O(cells)).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...config import UtilitySpec
from ..model import SearchModel
from ..state import Observation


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


def look_weights(spec: UtilitySpec, tau_hp: float, tau_lp: float) -> tuple[float, float, bool]:
    """(hp weight, lp weight, whether a rule cell carries two of eq 17's +pf sums) of
    :func:`region_weights` and :func:`look_values`, as :func:`look_tables_nb` takes them."""
    if spec.rule_terms == "none":
        return 1.0, 1.0, False
    w_lp = (1.0 + tau_lp) if spec.rule_terms == "paper" else tau_lp
    return 1.0 + tau_hp, w_lp, spec.rule_terms == "paper"


@njit(cache=True)
def look_tables_nb(tpm, mask, mask_raw, regions, pd, pf, cf, w_hp, w_lp, two_sums, paper_rev,
                   looks):
    """One pass for a decision's look values: :func:`look_values` with its region weights
    (``val`` [C, ncell], on ``mask``), the same without them on ``mask_raw`` (the ants'
    heuristic), both summed over the classes each UAV carries (``cf`` [N, C] 0/1: ``vsum``,
    ``vraw`` [N, ncell]), the hp and rule (hp or lp) cells of the carried layers, each UAV's
    best ``vsum`` (``vmax``) and the revenue's normaliser ``vnorm`` = looks·max(vmax, 1e-12)
    (``looks`` [N]: the horizon times the cells a footprint has across).

    The same operations in the same order as the NumPy expressions they replace
    (``(pd - pf)·p·w + pf·n_sums``, then ``np.where``; the sums over classes in class order),
    without their ~20 array temporaries (issue 25)."""
    ncls, ncell = tpm.shape
    n = cf.shape[0]
    val = np.empty((ncls, ncell))
    raw = np.empty((ncls, ncell))
    carried = np.zeros(ncls, dtype=np.bool_)
    for k in range(ncls):
        for j in range(n):
            if cf[j, k] != 0.0:
                carried[k] = True
    hpcell = np.zeros(ncell, dtype=np.bool_)
    rulecell = np.zeros(ncell, dtype=np.bool_)
    wt = np.empty(4)  # by region code: none, hp, lp, mp
    ns = np.empty(4)
    for k in range(ncls):
        dpf = pd[k] - pf[k]
        wt[0] = 1.0
        wt[1] = w_hp
        wt[2] = w_lp
        wt[3] = 1.0
        ns[0] = pf[k] * 1.0
        ns[1] = pf[k] * (2.0 if two_sums else 1.0)
        ns[2] = ns[1]
        ns[3] = ns[0]
        vk = val[k]
        rk = raw[k]
        tk = tpm[k]
        gk = regions[k]
        mk = mask[k]
        mr = mask_raw[k]
        for c in range(ncell):
            g = gk[c]
            base = dpf * tk[c]
            v = base * wt[g]
            vr = base * 1.0
            if paper_rev:
                v = v + ns[g]
                vr = vr + ns[0]
            vk[c] = v if mk[c] else 0.0
            rk[c] = vr if mr[c] else 0.0
        if carried[k]:
            for c in range(ncell):
                g = gk[c]
                if g == 1:
                    hpcell[c] = True
                    rulecell[c] = True
                elif g == 2:
                    rulecell[c] = True
    vsum = np.zeros((n, ncell))
    vraw = np.zeros((n, ncell))
    for j in range(n):
        same = -1  # an earlier UAV with the same sensors has the same sums
        for j2 in range(j):
            eq = True
            for k in range(ncls):
                if cf[j2, k] != cf[j, k]:
                    eq = False
            if eq:
                same = j2
                break
        if same >= 0:
            vsum[j] = vsum[same]
            vraw[j] = vraw[same]
            continue
        a = vsum[j]
        b = vraw[j]
        for k in range(ncls):  # class order, from 0.0, as the sum over classes was
            f = cf[j, k]
            vk = val[k]
            rk = raw[k]
            for c in range(ncell):
                a[c] += f * vk[c]
                b[c] += f * rk[c]
    vmax = np.zeros(n)
    vnorm = np.empty(n)
    for j in range(n):
        if ncell > 0:
            vmax[j] = vsum[j].max()
        vnorm[j] = looks[j] * max(vmax[j], 1e-12)
    return val, vsum, vraw, hpcell, rulecell, vmax, vnorm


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


@njit(cache=True, inline="always")
def _rec(x, a, r, use_max):
    """One step of the L1 filter's recursion: max(x, r·a) or x + r·a."""
    return max(x, r * a) if use_max else x + r * a


@njit(cache=True, inline="always")
def _two_way(f, a, x, use_max):
    """The forward value f and the backward a of an element x combined: max, or f + a − x."""
    return max(f, a) if use_max else f + a - x


@njit(cache=True)
def smooth_l1_into_nb(v, r, use_max, out, tmp, acc):
    """:func:`smooth_l1_nb` into ``out`` [nx, ny] with the scratch ``tmp`` [nx, ny] and ``acc``
    [ny] (and no other allocation): :func:`smooth_rows_nb` along y into ``tmp``, then the same
    recursion down each column of ``tmp`` into ``out`` — the operations of filtering the
    transpose's rows, each element's in the same order, so the same bits.

    Each recursion is a chain (an element waits for the one before), so independent chains run
    side by side: along y four rows at a time, down the columns a whole row of columns at a
    time (contiguous, so it vectorises).  One chain at a time, 4·nx·ny dependent steps took
    2.3× as long on 40 × 40 (issue 25)."""
    nx, ny = v.shape
    m = 0
    while m < nx:
        if m + 4 <= nx:  # four rows' chains interleaved
            a0 = a1 = a2 = a3 = 0.0
            for n in range(ny):
                a0 = _rec(v[m, n], a0, r, use_max)
                a1 = _rec(v[m + 1, n], a1, r, use_max)
                a2 = _rec(v[m + 2, n], a2, r, use_max)
                a3 = _rec(v[m + 3, n], a3, r, use_max)
                out[m, n] = a0  # the forward pass, for now
                out[m + 1, n] = a1
                out[m + 2, n] = a2
                out[m + 3, n] = a3
            a0 = a1 = a2 = a3 = 0.0
            for n in range(ny - 1, -1, -1):
                a0 = _rec(v[m, n], a0, r, use_max)
                a1 = _rec(v[m + 1, n], a1, r, use_max)
                a2 = _rec(v[m + 2, n], a2, r, use_max)
                a3 = _rec(v[m + 3, n], a3, r, use_max)
                tmp[m, n] = _two_way(out[m, n], a0, v[m, n], use_max)
                tmp[m + 1, n] = _two_way(out[m + 1, n], a1, v[m + 1, n], use_max)
                tmp[m + 2, n] = _two_way(out[m + 2, n], a2, v[m + 2, n], use_max)
                tmp[m + 3, n] = _two_way(out[m + 3, n], a3, v[m + 3, n], use_max)
            m += 4
        else:
            a0 = 0.0
            for n in range(ny):
                a0 = _rec(v[m, n], a0, r, use_max)
                out[m, n] = a0
            a0 = 0.0
            for n in range(ny - 1, -1, -1):
                a0 = _rec(v[m, n], a0, r, use_max)
                tmp[m, n] = _two_way(out[m, n], a0, v[m, n], use_max)
            m += 1
    for n in range(ny):
        acc[n] = 0.0
    for m in range(nx):
        for n in range(ny):
            a = _rec(tmp[m, n], acc[n], r, use_max)
            acc[n] = a
            out[m, n] = a
    for n in range(ny):
        acc[n] = 0.0
    for m in range(nx - 1, -1, -1):
        for n in range(ny):
            a = _rec(tmp[m, n], acc[n], r, use_max)
            acc[n] = a
            out[m, n] = _two_way(out[m, n], a, tmp[m, n], use_max)
    return out


@njit(cache=True)
def smooth_l1_nb(v, r, use_max):
    """:func:`smooth_value`'s two-pass filter: along y, then along x."""
    nx, ny = v.shape
    return smooth_l1_into_nb(v, r, use_max, np.empty((nx, ny)), np.empty((nx, ny)),
                             np.empty(ny))


@njit(cache=True)
def smooth_norm_nb(v, r, use_max):
    """:func:`smooth_l1_nb` divided by its maximum (when positive): ``norm(smooth_value(...))``
    of :func:`value_to_go` in one compiled call."""
    out = smooth_l1_nb(v, r, use_max)
    top = out.max()
    if top > 0:
        out /= top
    return out


@njit(cache=True)
def blend_heuristic_nb(vrow, nx, ny, r, floor, share):
    """The ants' heuristic of :func:`swarmsearch.planners.aco.revenue_heuristic` from one UAV's
    look values ``vrow`` [ncell]: floor + (1 - share)·v/max v + share·(the ``sum`` smoothing
    divided by its maximum), in the order of its NumPy expression."""
    top = vrow.max()
    v = vrow / top if top > 0 else vrow
    if share > 0.0:
        sm = smooth_norm_nb(vrow.reshape(nx, ny), r, np.bool_(False)).reshape(-1)
    else:
        sm = np.zeros_like(v)
    out = np.empty_like(v)
    for c in range(v.shape[0]):
        out[c] = floor + (1.0 - share) * v[c] + share * sm[c]
    return out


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

    def norm_smooth(scale_km: float, use_max: bool) -> np.ndarray:
        r = math.exp(-cell_km / scale_km)
        return smooth_norm_nb(np.ascontiguousarray(v, dtype=float), r, use_max)

    if spec.terminal_share == 0.0:
        return np.zeros_like(v)
    if spec.terminal_kernel == "sum":
        return norm_smooth(spec.terminal_scale_km, False)
    near = norm_smooth(spec.terminal_local_km, True)
    if spec.terminal_kernel == "max":
        return near
    return 0.5 * (norm_smooth(spec.terminal_scale_km, False) + near)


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
