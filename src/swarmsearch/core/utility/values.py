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
