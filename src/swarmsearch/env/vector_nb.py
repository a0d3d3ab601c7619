"""Compiled kernels of the vectorised environment (:mod:`swarmsearch.env.vector`).

* :func:`fill_views_nb` writes every agent's observation of every environment in one call: the
  15 planes of :mod:`swarmsearch.env.observations` over the whole grid or over an egocentric
  window, in float32 or quantised to uint8.  Its float32 values are those of
  :func:`~swarmsearch.env.observations.fill_agents_nb` (the same casts and operations; the
  tests compare them with the single env's observations bit for bit); the uint8 window is
  quantised as it is written (:func:`_window_planes_u8`, the same bytes as quantising the
  float32 window).
* :func:`gather_nb` copies one simulator's state after its step into the batch buffers (one
  call instead of six NumPy assignments).
* :func:`jp_rewards_nb` is eq 17's J_p of every agent of every environment, the floating-point
  operations of :func:`~swarmsearch.env.rewards.expected_revenue` in NumPy's order
  (:func:`np_sum_nb` adds as ``ndarray.sum`` does), so the rewards equal the single env's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.npsum import np_sum_nb
from .observations import pose_values_nb


@njit(cache=True, inline="always")
def _others_on(cm, cn, i, j):
    """How many UAVs but agent i are on UAV j's cell (float32 ones added in order): plane 8's
    count before its scale."""
    one = np.float32(1.0)
    cnt = np.float32(0.0)
    for j2 in range(cm.shape[0]):
        if j2 != i and cm[j2] == cm[j] and cn[j2] == cn[j]:
            cnt += one
    return cnt


@njit(cache=True, inline="always")
def _window_cols(oy, wy, ny):
    """The window's columns [w0, w1) that lie inside the area (its corner column oy)."""
    w0 = min(max(0, -oy), wy)
    return w0, max(min(wy, ny - oy), w0)


@njit(cache=True)
def _full_planes(pl, k, i, tpm, static, cm, cn, v, scale):
    """Agent i's 15 planes of env k over the whole grid into pl [15, nx, ny] float32: flat
    loops over the cells (the map cast from float64 as NumPy casts it)."""
    a_n = cm.shape[0]
    nx = tpm.shape[2]
    ny = tpm.shape[3]
    cells = nx * ny
    f = pl.reshape((pl.shape[0], cells))
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for c in range(2):
        src = tpm[k, c].reshape(cells)
        dst = f[c]
        for j in range(cells):
            dst[j] = np.float32(src[j])
    for c in range(5):
        src32 = static[k, c].reshape(cells)
        dst = f[2 + c]
        for j in range(cells):
            dst[j] = src32[j]
    for c in range(7, 9):
        dst = f[c]
        for j in range(cells):
            dst[j] = zero
    if cm[i] >= 0:
        pl[7, cm[i], cn[i]] = one
    for j in range(a_n):  # the others: their count on each cell (float32 ones) · scale
        if j == i or cm[j] < 0:
            continue
        cnt = _others_on(cm, cn, i, j)
        pl[8, cm[j], cn[j]] = cnt * scale
    for z in range(6):
        val = v[z]
        dst = f[9 + z]
        for j in range(cells):
            dst[j] = val


@njit(cache=True)
def _window_planes(pl, k, i, ox, oy, tpm, static, cm, cn, v, scale):
    """Agent i's 15 planes of env k over the window with corner (ox, oy) into pl [15, W, H]
    float32: zero outside the area on planes 0-8, row by row inside."""
    a_n = cm.shape[0]
    wx = pl.shape[1]
    wy = pl.shape[2]
    nx = tpm.shape[2]
    ny = tpm.shape[3]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    w0, w1 = _window_cols(oy, wy, ny)
    for c in range(9):
        for u in range(wx):
            row = pl[c, u]
            for w in range(wy):
                row[w] = zero
    for u in range(wx):
        m = ox + u
        if m < 0 or m >= nx:
            continue
        for c in range(2):
            src = tpm[k, c, m]
            row = pl[c, u]
            for w in range(w0, w1):
                row[w] = np.float32(src[oy + w])
        for c in range(5):
            src32 = static[k, c, m]
            row = pl[2 + c, u]
            for w in range(w0, w1):
                row[w] = src32[oy + w]
    if cm[i] >= 0:
        u = cm[i] - ox
        w = cn[i] - oy
        if 0 <= u < wx and 0 <= w < wy:
            pl[7, u, w] = one
    for j in range(a_n):  # the others: their count on each cell (float32 ones) · scale
        if j == i or cm[j] < 0:
            continue
        u = cm[j] - ox
        w = cn[j] - oy
        if not (0 <= u < wx and 0 <= w < wy):
            continue
        cnt = _others_on(cm, cn, i, j)
        pl[8, u, w] = cnt * scale
    for z in range(6):
        val = v[z]
        for u in range(wx):
            row = pl[9 + z, u]
            for w in range(wy):
                row[w] = val


@njit(cache=True, inline="always")
def _q8(x):
    """round(255 x) half up of a float32 x in [0, 1] (x >= 0: the truncating cast floors)."""
    return np.uint8(x * np.float32(255.0) + np.float32(0.5))


@njit(cache=True)
def _window_planes_u8(o, k, i, ox, oy, tpm, static, cm, cn, v, scale):
    """:func:`_window_planes` quantised as it goes, into o [15, W, H] uint8: each value is
    :func:`_q8` of the float32 value that function writes (no float32 scratch, no second
    pass)."""
    a_n = cm.shape[0]
    wx = o.shape[1]
    wy = o.shape[2]
    nx = tpm.shape[2]
    ny = tpm.shape[3]
    one = np.float32(1.0)
    zero8 = np.uint8(0)
    w0, w1 = _window_cols(oy, wy, ny)
    for u in range(wx):
        m = ox + u
        inside = 0 <= m < nx
        for c in range(9):
            row = o[c, u]
            if not inside or c >= 7:
                for w in range(wy):
                    row[w] = zero8
                continue
            for w in range(w0):
                row[w] = zero8
            for w in range(w1, wy):
                row[w] = zero8
            if c < 2:
                src = tpm[k, c, m]
                for w in range(w0, w1):
                    row[w] = _q8(np.float32(src[oy + w]))
            else:
                src32 = static[k, c - 2, m]
                for w in range(w0, w1):
                    row[w] = _q8(src32[oy + w])
    if cm[i] >= 0:
        u = cm[i] - ox
        w = cn[i] - oy
        if 0 <= u < wx and 0 <= w < wy:
            o[7, u, w] = _q8(one)
    for j in range(a_n):  # the others: their count on each cell (float32 ones) · scale
        if j == i or cm[j] < 0:
            continue
        u = cm[j] - ox
        w = cn[j] - oy
        if not (0 <= u < wx and 0 <= w < wy):
            continue
        cnt = _others_on(cm, cn, i, j)
        o[8, u, w] = _q8(cnt * scale)
    for z in range(6):
        qv = _q8(v[z])
        for u in range(wx):
            row = o[9 + z, u]
            for w in range(wy):
                row[w] = qv


@njit(cache=True)
def _planes(pl, k, i, ox, oy, tpm, static, cm, cn, v, scale, radius):
    if radius < 0:
        _full_planes(pl, k, i, tpm, static, cm, cn, v, scale)
    else:
        _window_planes(pl, k, i, ox, oy, tpm, static, cm, cn, v, scale)


@njit(cache=True)
def fill_views_nb(out, envs, tpm, static, xy, heading, alive, tfrac, lo, span, cell, radius,
                  quant):
    """Every agent's observation of the environments ``envs`` into ``out``.

    Args:
        out: [E, A, 15, W, H] float32, or uint8 with ``quant`` (round(255 · v), half up, of
            the float32 value v): W = nx, H = ny for the full view (``radius < 0``),
            W = H = 2·radius + 1 for the egocentric window.
        envs: [k] int64, the environments to fill (rows of every array below).
        tpm: [E, C, nx, ny] float64 maps.  static: [E, 5, nx, ny] float32 planes 2-6
            (:meth:`~swarmsearch.env.observations.ObservationBuilder.static_planes`).
        xy: [E, A, 2] km.  heading: [E, A] rad.  alive: [E, A] bool.  tfrac: [E] steps done /
            episode steps (capped at 1).
        lo, span: the airspace's lower corner and size (km).  cell: cell size (km).
        radius: window half-size in cells (-1: the whole grid).
        quant: ``out`` is uint8.

    The window of agent i is centred on its cell ``(floor(x / cell), floor(y / cell))``, also in
    the turning margin or once lost; where it reaches outside the area, planes 0-8 are 0 (no
    probability, no revenue, no region, no threat, no UAV) and planes 9-14, the agent's
    scalars, keep their value.
    """
    a_n = out.shape[1]
    nx = tpm.shape[2]
    ny = tpm.shape[3]
    cm = np.empty(a_n, dtype=np.int64)
    cn = np.empty(a_n, dtype=np.int64)
    v = np.empty(6, dtype=np.float32)
    scale = np.float32(1.0 / max(1, a_n - 1))
    pl = np.empty(out.shape[2:], dtype=np.float32)
    size = pl.size
    for z in range(envs.shape[0]):
        k = envs[z]
        for i in range(a_n):
            a = np.int64(math.floor(xy[k, i, 0] / cell))
            b = np.int64(math.floor(xy[k, i, 1] / cell))
            if 0 <= a < nx and 0 <= b < ny and alive[k, i]:
                cm[i] = a
                cn[i] = b
            else:
                cm[i] = -1
                cn[i] = -1
        for i in range(a_n):
            if radius < 0:
                ox = 0
                oy = 0
            else:
                ox = np.int64(math.floor(xy[k, i, 0] / cell)) - radius
                oy = np.int64(math.floor(xy[k, i, 1] / cell)) - radius
            pose_values_nb(v, xy[k, i, 0], xy[k, i, 1], heading[k, i], alive[k, i], lo, span)
            v[5] = np.float32(tfrac[k])
            if quant and radius >= 0:
                _window_planes_u8(out[k, i], k, i, ox, oy, tpm, static, cm, cn, v, scale)
                continue
            if quant:
                _planes(pl, k, i, ox, oy, tpm, static, cm, cn, v, scale, radius)
            else:
                _planes(out[k, i], k, i, ox, oy, tpm, static, cm, cn, v, scale, radius)
            if quant:  # round(255 v) half up (_q8)
                src = pl.reshape(size)
                o = out[k, i].reshape(size)
                for j in range(size):
                    o[j] = _q8(src[j])


@njit(cache=True)
def gather_nb(k, tpm_b, tpm, xy_b, xy, h_b, h, al_b, al, feas_b, feas, cells_b, cells):
    """Env k's state after its step into the batch buffers (row k of each ``*_b``)."""
    tpm_b[k] = tpm
    xy_b[k] = xy
    h_b[k] = h
    al_b[k] = al
    for i in range(feas.shape[0]):
        for j in range(feas.shape[1]):
            feas_b[k, i, j] = 1 if feas[i, j] else 0
    cells_b[k] = cells


@njit(cache=True)
def gather_poses_nb(lxy, lh, lal, lfeas, xy_b, h_b, al_b, feas_b):
    """Every env's poses, alive flags and feasible actions (typed lists of the simulators'
    own arrays) into the batch buffers."""
    for k in range(len(lxy)):
        xy_b[k] = lxy[k]
        h_b[k] = lh[k]
        al_b[k] = lal[k]
        f = lfeas[k]
        for i in range(f.shape[0]):
            for j in range(f.shape[1]):
                feas_b[k, i, j] = 1 if f[i, j] else 0


@njit(cache=True)
def jp_rewards_nb(rew, envs, tpm, static, cells, carries, pd, pf, jw):
    """``rew[k] += jw · J_p`` for the environments ``envs`` (eq 17, first sum).

    J_p of agent i = Σ_c carries[i, c] · Σ_f [(pd_c - pf_c) · p + pf_c] over its footprint
    cells f (invalid cells, -1, add 0), p = tpm[k, c, cell] where the search mask (plane
    ``static[k, c]``) is on, else 0: :func:`~swarmsearch.env.rewards.expected_revenue`'s
    operations, summed as NumPy sums them.
    """
    a_n = cells.shape[1]
    f_n = cells.shape[2]
    c_n = pd.shape[0]
    per = np.empty(f_n)
    tot = np.empty(c_n)
    for z in range(envs.shape[0]):
        k = envs[z]
        for i in range(a_n):
            for c in range(c_n):
                for f in range(f_n):
                    m = cells[k, i, f, 0]
                    if m >= 0:
                        q = cells[k, i, f, 1]
                        p = tpm[k, c, m, q] if static[k, c, m, q] != 0 else 0.0
                        per[f] = (pd[c] - pf[c]) * p + pf[c]
                    else:
                        per[f] = 0.0
                tot[c] = np_sum_nb(per) * (1.0 if carries[i, c] else 0.0)
            rew[k, i] = rew[k, i] + jw * np_sum_nb(tot)
