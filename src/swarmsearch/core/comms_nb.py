"""The compiled per-UAV belief step (``[comms] belief = "own"``), twin of :mod:`.comms`'s NumPy
reference and tested equal to it bit for bit (tests/test_comms.py).

The fleet's physics (moves, formations, footprints, readings, first detections, the feasible
actions) is the shared step's own kernel (:func:`swarmsearch.core.step_nb.sim_step_nb`, called
with its map's declarations masked off); the prediction is
:func:`~swarmsearch.core.step_nb.predict_headings_nb` on each UAV's arrays.  This module holds
what is new: the Bayes update of one UAV's map with the readings of the UAVs it has heard
(:func:`bayes_rows_nb`, the same operations in the same order as the shared step's, so a UAV
that has heard every reading of a step holds the shared map's bits), and the declarations on
that map (:func:`declare_nb`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .step_nb import exclusive_cells_nb, predict_headings_nb


@njit(cache=True)
def bayes_rows_nb(post, pred, cells, reads, rows, nrows, powers, excl, det, miss, touched, nt):
    """Bayes (eq 7, 11, or the exclusive update) of ``post`` with the readings of the UAVs
    ``rows[:nrows]`` in one step: the shared step's update restricted to those UAVs' rows.

    Args:
        post: [C, nx, ny] updated in place (the caller copies the prediction in first; ``pred``
            may be ``post`` itself for readings applied to the map as it stands).
        pred: [C, nx, ny] the prior of the independent update.
        cells: [N, F, 2], reads: [N, F, C] the step's footprints and readings (-1 unread).
        powers: [C, 4, L] :func:`~swarmsearch.core.sensing.likelihood_powers`.  excl: r.
        det, miss: [C, nx·ny] int64 scratch, zero on entry and on return.
        touched: [cap] int64, gets the (class·nx + m)·ny + n code of every reading from index
            ``nt`` on (the declarations' candidates).

    Returns:
        nt after the new codes.
    """
    ncls, nx, ny = post.shape
    ff = cells.shape[1]
    for z in range(nrows):
        i = rows[z]
        for f in range(ff):
            m = cells[i, f, 0]
            if m < 0:
                continue
            lin = m * ny + cells[i, f, 1]
            for k in range(ncls):
                r = reads[i, f, k]
                if r == 1:
                    det[k, lin] += 1
                elif r == 0:
                    miss[k, lin] += 1
                if r >= 0:
                    touched[nt] = k * nx * ny + lin
                    nt += 1
    if excl > 0:  # sequential, in m * ny + n order (sensing.exclusive_update)
        seen = np.empty(nrows * ff, dtype=np.int64)
        ns = np.int64(0)  # typed, not a literal (as in step_nb)
        for z in range(nrows):
            i = rows[z]
            for f in range(ff):
                if cells[i, f, 0] >= 0:
                    seen[ns] = cells[i, f, 0] * ny + cells[i, f, 1]
                    ns += 1
        seen = np.sort(seen[:ns])
        exclusive_cells_nb(post, seen, ns, det, miss, powers, excl)
    for z in range(nrows):
        i = rows[z]
        for f in range(ff):
            m = cells[i, f, 0]
            if m < 0:
                continue
            q = cells[i, f, 1]
            lin = m * ny + q
            for k in range(ncls):
                d = det[k, lin]
                ms = miss[k, lin]
                if d == 0 and ms == 0:
                    continue
                pk = pred[k, m, q]
                l1 = powers[k, 0, d] * powers[k, 1, ms]
                l0 = powers[k, 2, d] * powers[k, 3, ms]
                num = pk * l1
                den = num + (1.0 - pk) * l0
                v = num / den if den > 0.0 else pk
                post[k, m, q] = min(max(v, 0.0), 1.0)
                det[k, lin] = 0
                miss[k, lin] = 0
    return nt


@njit(cache=True)
def declare_nb(post, search_mask, touched, nt, thr, new_c, new_p, handoff, nho):
    """Declarations on one UAV's map: the touched cells over the threshold that its search mask
    still holds, in (class, m, n) order, each masking its 3 × 3 block (the shared step's rule).

    Writes (class, m, n) rows into ``new_c`` and their posterior into ``new_p``, appends the
    cells to ``handoff`` from row ``nho``; returns (contacts, nho after them)."""
    ncls, nx, ny = post.shape
    order = np.sort(touched[:nt])
    nnew = 0
    last = -1
    for z in range(nt):
        lin = order[z]
        if lin == last:
            continue
        last = lin
        k = lin // (nx * ny)
        m = (lin // ny) % nx
        q = lin % ny
        if not (post[k, m, q] >= thr and search_mask[k, m, q]):
            continue
        new_c[nnew, 0] = k
        new_c[nnew, 1] = m
        new_c[nnew, 2] = q
        new_p[nnew] = post[k, m, q]
        nnew += 1
        handoff[nho, 0] = k
        handoff[nho, 1] = m
        handoff[nho, 2] = q
        nho += 1
        for mm in range(max(0, m - 1), min(nx, m + 2)):
            for qq in range(max(0, q - 1), min(ny, q + 2)):
                search_mask[k, mm, qq] = False
    return nnew, nho


@njit(cache=True)
def _rows_of(h_prev, h_new, u, s, rows):
    """The UAVs whose readings of step ``s`` UAV ``u`` hears now: h_prev[u, w] < s <= h_new."""
    nr = 0
    for w in range(h_prev.shape[1]):
        if h_prev[u, w] < s <= h_new[u, w]:
            rows[nr] = w
            nr += 1
    return nr


@njit(cache=True)
def late_nb(tpm, log_cells, log_reads, t, h_prev, h_new, alive, powers, excl, det, miss,
            touched, ntouch, rows):
    """Readings heard late (of steps before ``t``), applied to each UAV's map as it stands
    (before this step's prediction), step by step in increasing step order, each step's
    readings together as the shared step would (:func:`bayes_rows_nb`)."""
    n = tpm.shape[0]
    for u in range(n):
        if not alive[u]:
            continue
        lo = t
        for w in range(n):
            lo = min(lo, h_prev[u, w])
        for s in range(lo + 1, t):
            nr = _rows_of(h_prev, h_new, u, s, rows)
            if nr:
                ntouch[u] = bayes_rows_nb(tpm[u], tpm[u], log_cells[s], log_reads[s], rows, nr,
                                          powers, excl, det, miss, touched[u], ntouch[u])


@njit(cache=True)
def predict_own_nb(tpm, layers, usum, courant, n_sub, pred, alive, step):
    """The headings prediction of every live UAV's map
    (:func:`~swarmsearch.core.step_nb.predict_headings_nb` on its arrays), in increasing UAV
    order on even steps and decreasing on odd ones: a map's shares and sums are ≈ 300 KiB on
    paper-s2, so four of them overflow a 1 MiB L2 cache, and a cyclic order would find every
    map evicted; the reversed pass starts on the maps the last one left in cache.  The maps are
    independent, so the order changes no bit."""
    n = tpm.shape[0]
    for z in range(n):
        u = z if step % 2 == 0 else n - 1 - z
        if alive[u]:
            predict_headings_nb(tpm[u], layers[u], usum[u], courant, n_sub, pred[u])


@njit(cache=True)
def current_nb(tpm, cells, reads, t, h_prev, h_new, alive, powers, excl, thr, bg,
               search_mask, handoff, nho, new_c, new_p, nnew, det, miss, touched, ntouch, rows,
               pred0, keep0):
    """This step's update of every live UAV's map **in place** (``tpm`` holds each map's
    prediction on entry): the hand-off of its last step's contacts, the Bayes update with this
    step's readings of the UAVs it has heard, and its declarations (:func:`declare_nb`) on the
    cells any reading touched this step.  With ``keep0``, ``pred0`` [C, nx, ny] gets UAV 0's
    prediction after the hand-off (the trace's ``tpm_predicted``).

    In place is exact: the exclusive update reads the map as it goes (the shared step's order),
    and the independent one reads a cell's prediction before it writes that cell, once
    (:func:`bayes_rows_nb` clears a cell's counts as it uses them).  A second buffer per UAV
    (as before) made four maps' working set overflow a 1 MiB L2 cache."""
    n, ncls, nx, ny = tpm.shape
    for u in range(n):
        nnew[u] = 0
        if not alive[u]:
            ntouch[u] = 0
            continue
        pu = tpm[u]
        for h_ in range(nho[u]):
            k, ci, cj = handoff[u, h_, 0], handoff[u, h_, 1], handoff[u, h_, 2]
            for m in range(max(0, ci - 1), min(nx, ci + 2)):
                for q in range(max(0, cj - 1), min(ny, cj + 2)):
                    pu[k, m, q] = min(pu[k, m, q], bg)
        if keep0 and u == 0:
            pred0[:] = pu
        nr = _rows_of(h_prev, h_new, u, t, rows)
        if nr:
            ntouch[u] = bayes_rows_nb(pu, pu, cells, reads, rows, nr, powers, excl, det, miss,
                                      touched[u], ntouch[u])
        nnew[u], nho[u] = declare_nb(pu, search_mask[u], touched[u], ntouch[u], thr, new_c[u],
                                     new_p[u], handoff[u], 0)
        ntouch[u] = 0


@njit(cache=True, fastmath=True)
def disagreement_nb(tpm, alive):
    """The mean over live UAVs of the L1 distance (summed over both layers' cells, in expected
    targets) between a UAV's map and the live fleet's mean map; 0 with fewer than two.

    ``fastmath``: the sums may be reordered (vectorised): a running sum over 4 × 3 200 cells in
    order waits on each addition (≈ 18 µs a step on paper-s2, against ≈ 5 µs).  It is a measure,
    not the belief: tests compare it with NumPy's to rounding."""
    n = tpm.shape[0]
    size = tpm[0].size
    flat = tpm.reshape(n, size)
    live = 0
    for u in range(n):
        if alive[u]:
            live += 1
    if live < 2:
        return 0.0
    mean = np.zeros(size)
    for u in range(n):
        if alive[u]:
            for i in range(size):
                mean[i] += flat[u, i]
    inv = 1.0 / live
    for i in range(size):
        mean[i] *= inv
    tot = 0.0
    for u in range(n):
        if alive[u]:
            for i in range(size):
                tot += abs(flat[u, i] - mean[i])
    return tot / live


# ---------------------------------------------------------------------- the exchange
READING_BYTES = 10
HEADER_BYTES = 24
CELL_BYTES = 4


@njit(cache=True)
def links_nb(xy, alive, range_km, u_loss, loss, delivered):
    """:func:`swarmsearch.core.comms.link_matrix` and the loss draws into ``delivered``."""
    n = xy.shape[0]
    r2 = range_km * range_km
    for a in range(n):
        for b in range(n):
            ok = False
            if a != b and alive[a] and alive[b] and range_km > 0.0:
                if math.isinf(range_km):
                    ok = True
                else:
                    dx = xy[a, 0] - xy[b, 0]
                    dy = xy[a, 1] - xy[b, 1]
                    ok = dx * dx + dy * dy < r2
            delivered[a, b] = ok and u_loss[a, b] >= loss


@njit(cache=True)
def flood_nb(heard, delivered, relay, cum_reads, plan_len, consensus, map_bytes, msgs, nbytes,
             src):
    """:func:`swarmsearch.core.comms.flood` in place: ``heard`` becomes the knowledge after the
    exchange (unchanged under consensus), ``msgs`` and ``nbytes`` [N] get this exchange's."""
    n = heard.shape[0]
    rounds = max(1, n - 1) if relay else 1
    hdr = HEADER_BYTES + 4 * n
    for u in range(n):
        msgs[u] = 0
        nbytes[u] = 0
    for r in range(rounds):
        src[:] = heard
        for u in range(n):
            for v in range(n):
                if not delivered[u, v]:
                    continue
                if consensus:
                    payload = map_bytes
                else:
                    payload = 0
                    for w in range(n):
                        b = src[u, w]
                        a = min(src[v, w], b)
                        payload += cum_reads[b, w] - cum_reads[a, w]
                    payload *= READING_BYTES
                if payload > 0 or r == 0:
                    msgs[u] += 1
                    nbytes[u] += payload + hdr + 8 * plan_len[u]
        if consensus:
            break
        changed = False
        for v in range(n):
            for w in range(n):
                best = -1
                for u in range(n):
                    if delivered[u, v] and src[u, w] > best:
                        best = src[u, w]
                if best > heard[v, w]:
                    heard[v, w] = best
                    changed = True
        if not changed:
            break


@njit(cache=True)
def measures_nb(tpm, alive, heard, step, dis, stal, stal_max):
    """The step's belief measures into their series: ``dis[step]`` (:func:`disagreement_nb`),
    ``stal[step]``, ``stal_max[step]`` (:func:`staleness_nb`); one call."""
    dis[step] = disagreement_nb(tpm, alive)
    stal[step], stal_max[step] = staleness_nb(heard, alive, step)


@njit(cache=True)
def staleness_nb(heard, alive, step):
    """(mean, max) over ordered live pairs (u, v), u != v, of step - heard[u, v]; (0, 0)
    with fewer than two live UAVs."""
    n = heard.shape[0]
    tot = 0
    cnt = 0
    mx = 0
    for u in range(n):
        if not alive[u]:
            continue
        for v in range(n):
            if v == u or not alive[v]:
                continue
            lag = step - heard[u, v]
            tot += lag
            cnt += 1
            mx = max(mx, lag)
    if cnt == 0:
        return 0.0, 0
    return tot / cnt, mx


@njit(cache=True)
def own_pre_nb(step, cells, reads, uav_xy, uav_h, alive, log_cells, log_reads, cum_reads,
               pose_log, alive_log, heard, h_prev, h_new, do_exchange, range_km, u_loss, loss,
               relay, readings, map_bytes, plan_len, delivered, msgs, nbytes, src,
               tpm, powers, excl, det, miss, touched, ntouch, rows,
               layers, usum, courant, n_sub, headings, msg_tot, byte_tot, links_series):
    """The compiled :meth:`swarmsearch.core.comms.OwnBeliefs.step` up to the prediction: log
    the step's readings and poses, the exchange (:func:`links_nb`, :func:`flood_nb`), the
    readings heard late (:func:`late_nb`) and, under ``headings``, every live UAV's prediction
    (:func:`predict_own_nb`, into its map: the shares' sync reads the map before the moves write
    it); adds the messages and bytes to ``msg_tot``, ``byte_tot`` and the
    delivered messages to ``links_series[step]``.  Returns the delivered messages, or, changing
    nothing, -1 when ``touched`` lacks room for the readings heard late (one row per UAV of
    N·F·C codes a step since the oldest step any UAV last heard of another): the caller grows it
    and calls again."""
    n = uav_xy.shape[0]
    ff = cells.shape[1]
    ncls = reads.shape[2]
    lo = step
    for u in range(n):
        for w in range(n):
            lo = min(lo, heard[u, w])
    if touched.shape[1] < n * ff * ncls * max(1, step - lo):
        return -1
    log_cells[step] = cells
    log_reads[step] = reads
    for u in range(n):
        c = 0
        for f in range(ff):
            for k in range(ncls):
                if reads[u, f, k] >= 0:
                    c += 1
        cum_reads[step, u] = cum_reads[step - 1, u] + c
        pose_log[step, u, 0] = uav_xy[u, 0]
        pose_log[step, u, 1] = uav_xy[u, 1]
        pose_log[step, u, 2] = uav_h[u]
        alive_log[step, u] = alive[u]
    h_prev[:] = heard
    for u in range(n):
        if alive[u]:
            heard[u, u] = step
    delivered[:] = False
    msgs[:] = 0
    nbytes[:] = 0
    if do_exchange:
        links_nb(uav_xy, alive, range_km, u_loss, loss, delivered)
        flood_nb(heard, delivered, relay, cum_reads, plan_len, not readings, map_bytes, msgs,
                 nbytes, src)
    if readings:
        h_new[:] = heard
    else:
        h_new[:] = h_prev
        for u in range(n):
            h_new[u, u] = heard[u, u]
        for u in range(n):
            for v in range(n):
                if delivered[u, v]:
                    heard[v, u] = step
    ntouch[:] = 0
    late = False
    for u in range(n):
        for w in range(n):
            if h_new[u, w] > h_prev[u, w] and h_prev[u, w] + 1 < step:
                late = True
    if late:
        late_nb(tpm, log_cells, log_reads, step, h_prev, h_new, alive, powers, excl, det, miss,
                touched, ntouch, rows)
    if headings:
        predict_own_nb(tpm, layers, usum, courant, n_sub, tpm, alive, step)
    nd = 0
    for u in range(n):
        msg_tot[u] += msgs[u]
        byte_tot[u] += nbytes[u]
        for v in range(n):
            if delivered[u, v]:
                nd += 1
    links_series[step] = nd
    return nd


@njit(cache=True)
def own_post_nb(step, tpm, cells, reads, h_prev, h_new, alive, powers, excl, thr,
                bg, search_mask, handoff, nho, new_c, new_p, nnew, det, miss, touched, ntouch,
                rows, pred0, keep0):
    """This step's readings and declarations on every live UAV's map, in place
    (:func:`current_nb`); a UAV that is not alive keeps its map.  Returns the contacts declared
    (all UAVs)."""
    current_nb(tpm, cells, reads, step, h_prev, h_new, alive, powers, excl, thr, bg,
               search_mask, handoff, nho, new_c, new_p, nnew, det, miss, touched, ntouch, rows,
               pred0, keep0)
    tot = 0
    for u in range(tpm.shape[0]):
        tot += nnew[u]
    return tot
