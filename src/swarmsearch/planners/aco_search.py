"""Multi-colony ant search (Section 3, eq 22-30): the compiled kernel and its NumPy reference.

One sub-colony per UAV.  Colony i keeps a pheromone map tau_i over the cells.  An ant of colony
i builds an H-step plan move by move; from its current pose the K next cells U_K are the
allowed moves, chosen with probability (eq 23)::

    p(o) ∝ tau_i(o)^alpha · eta(o)^beta · phi_i(o)^(-gamma) · lambda(o)^sigma

phi_i(o) = mean_{j≠i} tau_j(o) / tau_i(o) is how much more the other colonies like the cell than
colony i does (clipped to [phi_min, phi_max]); with gamma > 0 it inhibits (the paper: "the larger
gamma is, the stronger the inhibitory effect").  Dividing by tau_i makes the shared prior-shaped
initialisation cancel, so only what the other colonies have learned inhibits.  lambda is the rule
enhancement (1 + tau_hp on hp cells, tau_lp on lp cells).  eta^beta is discounted by
(1 - pd)^beta per earlier visit of the cell by the same ant.  ``inhibit``/``use_lambda`` off give
MAC's classic tau^alpha·eta^beta.

After its ants, colony i updates its map: evaporation (1 - rho) (eq 25), deposit on the cells of
the ants' plans r·Q·delta0·f/H, plus r·Q·delta1·f/L_hp on their hp cells while a rule is active
(eq 27-28; f = J - the iteration's worst J with ``rel_deposit``, else J - J_floor, the utility
made non-negative by its lower bound), the threat decrement tau <- tau - dtau·tau on threatened
cells, which receive no deposit (eq 29-30), and the [tau_min, tau_max] bounds.  With
``rho_adaptive`` rho follows eq 26 read as rho(t+1) = (T/(T + s(t)))^exp(1 - rho(t)), s(t) the
distinct hp/lp cells the colony's ants visited, clipped to [rho_min, rho_max].  ``all_ants``
off: only the iteration-best ant deposits (MAC).

Both implementations consume the same uniforms ``unif[T, N, M, H]`` and perform the same
floating-point operations in the same order.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..core.paths import (
    deep_box,
    deepest_action,
    inside_box,
    inside_np,
    later_ok,
    later_ok_np,
)
from ..core.utility import (
    FOOT_SWATH,
    OBJ_DECLARE,
    THREAT_HINGE,
    Context,
    cell_at,
    cell_of,
    cells_np,
    clamped_of,
    clear_bits_nb,
    njit_norc,
    others_bits_nb,
    plan_utility,
    step_overlap,
    step_sep,
    step_threat,
    utility_batch_np,
    utility_many_nb,
    utility_scratch,
)
from .fleet import (
    final_pass_nb,
    final_pass_np,
    init_incumbents_nb,
    init_incumbents_np,
    is_stale,
    occ_add_nb,
    occ_update_np,
    others_mask_np,
    others_masks_nb,
    rescore_nb,
    score_one_np,
)


class AcoConfig(NamedTuple):
    """Numbers of one decision's ant search (see the module docstring)."""

    ants: int
    iters: int
    alpha: float
    beta: float
    gamma: float
    inhibit: bool
    use_lambda: bool
    rho0: float
    rho_adaptive: bool
    rho_min: float
    rho_max: float
    q: float
    r: float
    delta0: float
    delta1: float
    all_ants: bool
    rule_deposit: bool
    tau_min: float
    tau_max: float
    phi_min: float
    phi_max: float
    j_floor: float
    rel_deposit: bool
    scale_deposit: bool
    elite: float


_KINDS = {"int": int, "float": float, "bool": bool}
_FIELD_KIND = [
    _KINDS[str(getattr(t, "__forward_arg__", t))] for t in AcoConfig.__annotations__.values()
]
_TYPED: dict[tuple, AcoConfig] = {}


def typed_config(cfg: AcoConfig) -> AcoConfig:
    """The config with every field of its declared type (one compiled signature for all);
    a planner makes the same few configs again and again, so they are kept."""
    key = tuple((type(v), v) for v in cfg)  # 1 and 1.0 (and True) are equal keys otherwise
    got = _TYPED.get(key)
    if got is None:
        got = AcoConfig(*[kind(v) for kind, v in zip(_FIELD_KIND, cfg, strict=True)])
        if len(_TYPED) < 4096:
            _TYPED[key] = got
    return got


class AcoMaps(NamedTuple):
    """Per-decision maps of the transition rule."""

    eta_b: np.ndarray  # [N, ncell] eta^beta
    eta_margin_b: float  # eta^beta of a position in the turning margin
    disc_eta: np.ndarray  # [L] ((1 - pd)^beta)^n
    lam_s: np.ndarray  # [N, ncell] lambda^sigma
    thr_cells: np.ndarray  # [Q] threatened cells
    thr_fac: np.ndarray  # [Q] decrement fraction (eq 30)
    thr_mask: np.ndarray  # [ncell] bool


@njit(cache=True)
def pw(x, e):
    """x**e with the common exponents exact and cheap (the reference uses the same branches)."""
    if e == 1.0:
        return x
    if e == 2.0:
        return x * x
    if e == 0.0:
        return 1.0
    if e == -1.0:
        return 1.0 / x
    if e == 0.5:
        return math.sqrt(x)
    return x**e


def pw_np(x: np.ndarray, e: float) -> np.ndarray:
    if e == 1.0:
        return x
    if e == 2.0:
        return x * x
    if e == 0.0:
        return np.ones_like(x)
    if e == -1.0:
        return 1.0 / x
    if e == 0.5:
        return np.sqrt(x)
    return x**e


def next_rho(rho: float, s: int, iters: int, lo: float, hi: float) -> float:
    """Eq 26 read as rho(t+1) = (T / (T + s))^exp(1 - rho(t)), clipped to [lo, hi]."""
    x = iters / (iters + s)
    return min(max(x ** math.exp(1.0 - rho), lo), hi)


next_rho_nb = njit(cache=True)(next_rho)


# --------------------------------------------------------------------------- compiled kernel
class PrefixScratch(NamedTuple):
    """The moves after each short prefix of an ant's plan (:func:`construct_ants_nb`)."""

    f: np.ndarray  # [3, nodes, K] weight, x, y of each move
    c: np.ndarray  # [nodes, K] its cell (-2: not computed)
    w: np.ndarray  # [nodes] the weights' sum
    ok: np.ndarray  # [nodes] the call (token) that filled the node
    off: np.ndarray  # [D] first node of each depth: (K^h - 1) / (K - 1)


@njit(cache=True)
def prefix_scratch(kk, h_len):
    """Zeroed :class:`PrefixScratch` for the prefixes of up to 3 steps (at most 12 ants share
    longer ones rarely enough)."""
    depth = min(3, h_len)
    off = np.zeros(max(1, depth), dtype=np.int64)
    nodes = 0
    width = 1
    for h in range(depth):
        off[h] = nodes
        nodes += width
        width *= kk
    nodes = max(1, nodes)
    return PrefixScratch(np.zeros((3, nodes, kk)), np.zeros((nodes, kk), dtype=np.int64),
                         np.zeros(nodes), np.zeros(nodes, dtype=np.int64), off[:depth])


@njit_norc  # allocates nothing: no reference counts
def construct_ants_nb(ctx, cfg, maps, tau, i, u, acts, pos, hid, cells, vis, kbuf, kc, pre,
                      wcache, stamp, token, score, occ, opos, oon, out_j, out_t):
    """The M ants of colony i build their plans with the uniforms u [M, H] (roulette, eq 23);
    ``cells`` [M, H] receives their cells (-1 in the turning margin).  ``kbuf`` [3, K] and
    ``kc`` [K] are scratch: each move's weight, position and cell at the current step.  Ants
    whose first moves are the same stand at the same pose with the same visits, so they see
    the same next moves: for the first steps these are kept per prefix in ``pre``
    (:func:`prefix_scratch`) and computed once.

    A cell's weight depends on the pheromone (fixed while the ants run) and on how often the
    ant has been there, so its parts are computed once per call at the first ant that looks at
    it: ``wcache`` [3, ncell] holds tau^alpha·eta^beta, the inhibition factor and the weight of
    an unvisited cell, valid where ``stamp`` [ncell] == ``token`` (a number the caller never
    repeats within a decision).  The weight is the same product in the same order as before,
    ((tau^alpha·eta^beta·disc(n))·phi^-gamma)·lambda^sigma, so the ants make the same choices.

    ``score``: each plan is also scored as it grows (eq 17-21, the cell footprint and the paper
    objective only) into ``out_j`` [M] and ``out_t`` [M, 4], against the others' plans ``opos``
    as :func:`~swarmsearch.core.utility.utility_many_nb` scores them (``occ``, ``oon``, and for
    the time-aware overlap the caller's :func:`~swarmsearch.core.utility.others_bits_nb` in
    ``vis``): the same sums in the same order, through the same helpers, without flying each
    plan out again.
    """
    n_ants, h_len = u.shape
    kk = ctx.n_actions
    hu = ctx.hu
    cos_r = ctx.cos_t[i]
    sin_r = ctx.sin_t[i]
    feas = ctx.feasible0[i]
    st = ctx.step[i]
    sa = ctx.step_a[i]
    x0, x1, y0, y1 = ctx.x0, ctx.x1, ctx.y0, ctx.y1
    cell, nx, ny = ctx.cell, ctx.nx, ctx.ny
    inv = ctx.cell_inv
    eta_b = maps.eta_b[i]
    lam_s = maps.lam_s[i]
    disc = maps.disc_eta
    alive = ctx.alive
    n_col = tau.shape[0]
    margin_w = pw(cfg.tau_min, cfg.alpha) * maps.eta_margin_b
    rr = ctx.loop_r[i]
    rc = ctx.loop_rc[i]
    km = ctx.kmax
    dx0, dx1, dy0, dy1 = deep_box(st, rr, rc, x0, x1, y0, y1)
    n_o = 0
    for j in range(n_col):
        if j != i and alive[j]:
            n_o += 1
    inhibit = cfg.inhibit and n_o > 0
    use_lam = cfg.use_lambda
    alpha = cfg.alpha
    gamma = cfg.gamma
    wts = kbuf[0]
    kx = kbuf[1]
    ky = kbuf[2]
    # the moves seen after each prefix of the first n_pre steps (node pre_off[h] + the prefix
    # in base K), valid where pre_ok == token
    pre_f = pre.f
    pre_c = pre.c
    pre_w = pre.w
    pre_ok = pre.ok
    pre_off = pre.off
    n_pre = min(pre_off.shape[0], h_len)
    base = wcache[0]
    inh = wcache[1]
    w0 = wcache[2]
    # the scoring's constants (read only with ``score``)
    val = ctx.val
    dpow = ctx.disc_pow
    carr = ctx.carries[i]
    ncls = val.shape[0]
    phi_i = ctx.phi[i]
    turn_abs = ctx.turn_abs
    ovmask = ctx.ovmask
    th = ctx.threats
    nth = th.shape[0]
    hinge = ctx.threat_form == THREAT_HINGE
    w_ov = ctx.ov_window
    timed = w_ov >= 0
    ncell = nx * ny
    o_len = opos.shape[1]
    sep2 = ctx.sep2
    comm2 = ctx.comm2
    n_oth = np.int64(0)
    for j in range(oon.shape[0]):
        if oon[j]:
            n_oth += 1
    for a in range(n_ants):
        x = ctx.xy0[i, 0]
        y = ctx.xy0[i, 1]
        hidx = ctx.joff
        code = 0  # the ant's moves so far, in base K (while they are a kept prefix)
        rev = 0.0
        turn = 0.0
        nov = np.int64(0)  # typed, not a literal: one plan_utility specialisation
        nsep = np.int64(0)
        wthr = 0.0  # eq 20's sum (wsum is the roulette's)
        for h in range(h_len):
            wsum = 0.0
            node = -1
            if h < n_pre:  # ants with the same first moves see the same next moves
                node = pre_off[h] + code
            if node >= 0 and pre_ok[node] == token:
                for k in range(kk):
                    wts[k] = pre_f[0, node, k]
                    kx[k] = pre_f[1, node, k]
                    ky[k] = pre_f[2, node, k]
                    kc[k] = pre_c[node, k]
                wsum = pre_w[node]
            else:
                # the allowed moves; at later steps, failing that, the inside ones
                for level in range(2):
                    if level == 1 and (h == 0 or wsum > 0.0):
                        break
                    for k in range(kk):
                        nh = hidx + hu[k]
                        cx = x + sa[k] * cos_r[nh]
                        cy = y + sa[k] * sin_r[nh]
                        kx[k] = cx
                        ky[k] = cy
                        wk = 0.0
                        if h == 0:
                            ok = feas[k]
                        elif level == 0:
                            ok = (dx0 < cx and cx < dx1 and dy0 < cy and cy < dy1) or later_ok(
                                cx, cy, nh, km, cos_r, sin_r, st, rr, rc, x0, x1, y0, y1
                            )
                        else:
                            ok = inside_box(cx, cy, x0, x1, y0, y1)
                        c = -2  # not computed
                        if ok:
                            c = cell_of(cx, cy, cell, inv, nx, ny)
                            if c < 0:
                                wk = margin_w
                            else:
                                if stamp[c] != token:  # this cell's parts, once per call
                                    stamp[c] = token
                                    t = tau[i, c]
                                    b0 = pw(t, alpha) * eta_b[c]
                                    base[c] = b0
                                    wv = b0 * disc[0]
                                    if inhibit:
                                        sj = 0.0
                                        for j in range(n_col):
                                            if j != i and alive[j]:
                                                sj += tau[j, c]
                                        phi = min(max(sj / (n_o * t), cfg.phi_min), cfg.phi_max)
                                        f = pw(phi, -gamma)
                                        inh[c] = f
                                        wv = wv * f
                                    if use_lam:
                                        wv = wv * lam_s[c]
                                    w0[c] = wv
                                nv = vis[c]
                                if nv == 0:
                                    wk = w0[c]
                                else:
                                    wk = base[c] * disc[nv]
                                    if inhibit:
                                        wk = wk * inh[c]
                                    if use_lam:
                                        wk = wk * lam_s[c]
                        wts[k] = wk
                        kc[k] = c
                        wsum += wk
                if node >= 0:  # kept for the other ants with this prefix (the same numbers)
                    for k in range(kk):
                        pre_f[0, node, k] = wts[k]
                        pre_f[1, node, k] = kx[k]
                        pre_f[2, node, k] = ky[k]
                        pre_c[node, k] = kc[k]
                    pre_w[node] = wsum
                    pre_ok[node] = token
            chosen = -1
            if wsum > 0.0:
                target = u[a, h] * wsum
                acc = 0.0
                last = -1
                for k in range(kk):
                    acc += wts[k]
                    if wts[k] > 0.0:
                        last = k
                        if acc >= target:
                            chosen = k
                            break
                if chosen < 0:
                    chosen = last
            else:  # nothing allowed: stay deepest inside, like the simulator
                chosen = deepest_action(x, y, sa, hidx, hu, cos_r, sin_r, x0, x1, y0, y1)
            # the chosen candidate's position and cell, as computed above (the same numbers)
            hidx = hidx + hu[chosen]
            x = kx[chosen]
            y = ky[chosen]
            acts[a, h] = chosen
            if h + 1 < n_pre:
                code = code * kk + chosen
            pos[a, h, 0] = x
            pos[a, h, 1] = y
            hid[a, h] = hidx
            c = kc[chosen]
            if c == -2:
                c = cell_of(x, y, cell, inv, nx, ny)
            cells[a, h] = c
            if score:  # this step's share of the plan's utility (utility_many_nb's order)
                if c >= 0:
                    nlook = vis[c]
                    for k in range(ncls):
                        if carr[k]:
                            rev += val[k, c] * dpow[k, nlook]
                turn += turn_abs[chosen]
                nov += step_overlap(c, h, w_ov, timed, ovmask, occ, vis, ncell, o_len)
                nsep += step_sep(x, y, h, opos, oon, sep2, comm2)
                if nth > 0:
                    wthr += step_threat(x, y, th, hinge)
            if c >= 0:
                vis[c] += 1
        for h in range(h_len):
            c = cells[a, h]
            if c >= 0:
                vis[c] = 0
        if score:
            tail = phi_i[clamped_of(x, y, cell, inv, nx, ny)]
            jj, jp, ec, cc, wc = plan_utility(ctx, i, rev, tail, turn, nov, nsep, wthr, h_len,
                                              n_oth)
            out_j[a] = jj
            out_t[a, 0] = jp
            out_t[a, 1] = ec
            out_t[a, 2] = cc
            out_t[a, 3] = wc


@njit_norc  # allocates nothing: no reference counts
def update_pheromone_nb(ctx, cfg, maps, tau, i, ant_cells, ant_j, rho, j_best, inc_cells):
    """Eq 25-30 for colony i after its ants (cells -1 mark margin positions); ``j_best`` is
    the colony's incumbent utility (the deposit's unit with ``scale_deposit``) and
    ``inc_cells`` [H] its plan's cells (the elitist deposit)."""
    ncell = tau.shape[1]
    h_len = ant_cells.shape[1]
    hpcell = ctx.hpcell
    thr_mask = maps.thr_mask
    for c in range(ncell):
        tau[i, c] = tau[i, c] * (1.0 - rho)
    m = ant_cells.shape[0]
    best = 0
    worst = 0
    for a in range(1, m):
        if ant_j[a] > ant_j[best]:
            best = a
        if ant_j[a] < ant_j[worst]:
            worst = a
    ref = ant_j[worst] if cfg.rel_deposit else cfg.j_floor
    unit = 1.0
    if cfg.scale_deposit and j_best - ref > 0.0:
        unit = j_best - ref
    share = unit * m if cfg.scale_deposit and cfg.all_ants else unit  # per ant: 1/M of the unit
    for a in range(m):
        if not cfg.all_ants and a != best:
            continue
        amt = cfg.r * cfg.q * cfg.delta0 * ((ant_j[a] - ref) / share) / h_len
        for h in range(h_len):
            c = ant_cells[a, h]
            if c >= 0 and not thr_mask[c]:
                tau[i, c] += amt
    if cfg.elite > 0.0:
        amt = cfg.r * cfg.q * cfg.delta0 * cfg.elite * ((j_best - ref) / unit) / h_len
        if amt > 0.0:
            for h in range(h_len):
                c = inc_cells[h]
                if c >= 0 and not thr_mask[c]:
                    tau[i, c] += amt
    if cfg.rule_deposit:
        for a in range(m):
            if not cfg.all_ants and a != best:
                continue
            n_hp = 0
            for h in range(h_len):
                c = ant_cells[a, h]
                if c >= 0 and hpcell[c]:
                    n_hp += 1
            if n_hp == 0:
                continue
            amt = cfg.r * cfg.q * cfg.delta1 * ((ant_j[a] - ref) / share) / n_hp
            for h in range(h_len):
                c = ant_cells[a, h]
                if c >= 0 and hpcell[c] and not thr_mask[c]:
                    tau[i, c] += amt
    for qq in range(maps.thr_cells.shape[0]):
        c = maps.thr_cells[qq]
        tau[i, c] = tau[i, c] - maps.thr_fac[qq] * tau[i, c]
    for c in range(ncell):
        tau[i, c] = min(max(tau[i, c], cfg.tau_min), cfg.tau_max)


@njit(cache=True)
def aco_search_nb(ctx, cfg, maps, tau, warm, unif):
    """The whole ant search of one decision; ``tau`` [N, ncell] is updated in place.

    Returns (plan [N, H], pos [N, H, 2], J [N], terms [N, 4], convergence [T], evaluations).
    """
    n, h_len = warm.shape
    m = cfg.ants
    acts, pos, hid, occ = init_incumbents_nb(ctx, warm)
    inc_j = np.full(n, -np.inf)
    vis = utility_scratch(ctx, ctx.horizon)
    seen = np.zeros(ctx.nx * ctx.ny, dtype=np.int64)
    buf = np.empty(max(1, ctx.foot_size), dtype=np.int64)
    kbuf = np.empty((3, ctx.n_actions))
    kc = np.empty(ctx.n_actions, dtype=np.int64)
    pre = prefix_scratch(ctx.n_actions, h_len)
    # the cell footprint and the paper objective: the ants score their plans as they grow
    timed = ctx.ov_window >= 0
    fuse = (ctx.foot_kind != FOOT_SWATH and ctx.objective != OBJ_DECLARE
            and not (timed and h_len > 62))
    ocl = np.empty(n * h_len, dtype=np.int64)
    wcache = np.empty((3, ctx.nx * ctx.ny))
    stamp = np.zeros(ctx.nx * ctx.ny, dtype=np.int64)
    one_j = np.empty(1)
    one_t = np.empty((1, 4))
    a_acts = np.empty((m, h_len), dtype=np.int64)
    a_pos = np.empty((m, h_len, 2))
    a_hid = np.empty((m, h_len), dtype=np.int64)
    a_cells = np.empty((m, h_len), dtype=np.int64)
    inc_cells = np.empty(h_len, dtype=np.int64)
    a_j = np.empty(m)
    a_t = np.empty((m, 4))
    rho = np.full(n, cfg.rho0)
    conv = np.zeros(cfg.iters)
    evals = 0
    n_alive = 0
    for i in range(n):
        if ctx.alive[i]:
            n_alive += 1
    oon = others_masks_nb(ctx.alive)
    tick = 0
    changed = np.zeros(n, dtype=np.int64)
    scored = np.full(n, -1, dtype=np.int64)
    for t in range(cfg.iters):
        for i in range(n):
            if not ctx.alive[i]:
                continue
            if is_stale(changed, scored, i):
                inc_j[i] = rescore_nb(ctx, i, acts, pos, hid, occ, oon[i], vis, buf, one_j, one_t)
                scored[i] = tick
            else:  # the others' plans are those it was scored against: the same number
                occ_add_nb(ctx, occ, pos, hid, i, np.int64(-1), buf)
            evals += 1
            tok = t * n + i + 1
            # fused: each ant's plan scored as it is built.  One call with the runtime flag:
            # a literal True / False would compile the construction twice (2.3 s, cold cache)
            if fuse and timed:
                others_bits_nb(pos, oon[i], ctx.cell, ctx.cell_inv, ctx.nx, ctx.ny, vis, ocl)
            construct_ants_nb(ctx, cfg, maps, tau, i, unif[t, i], a_acts, a_pos, a_hid, a_cells,
                              vis, kbuf, kc, pre, wcache, stamp, tok, fuse, occ, pos, oon[i],
                              a_j, a_t)
            if fuse and timed:
                clear_bits_nb(vis, ctx.nx * ctx.ny, ocl, n * h_len)
            elif not fuse:
                utility_many_nb(ctx, i, a_pos, a_hid, a_acts, occ, pos, oon[i], vis, buf, a_j,
                                a_t)
            evals += m
            best = -1
            for a in range(m):
                if a_j[a] > inc_j[i] and (best < 0 or a_j[a] > a_j[best]):
                    best = a
            if best >= 0:
                inc_j[i] = a_j[best]
                acts[i, :] = a_acts[best]
                pos[i, :, :] = a_pos[best]
                hid[i, :] = a_hid[best]
                tick += 1
                changed[i] = tick
                scored[i] = tick
            occ_add_nb(ctx, occ, pos, hid, i, np.int64(1), buf)
            for h in range(h_len):
                inc_cells[h] = cell_at(pos[i, h, 0], pos[i, h, 1], ctx.cell, ctx.nx, ctx.ny)
            update_pheromone_nb(
                ctx, cfg, maps, tau, i, a_cells, a_j, rho[i], inc_j[i], inc_cells
            )
            if cfg.rho_adaptive:
                s = 0
                for a in range(m):
                    for h in range(h_len):
                        c = a_cells[a, h]
                        if c >= 0 and ctx.rulecell[c] and seen[c] == 0:
                            seen[c] = 1
                            s += 1
                for a in range(m):
                    for h in range(h_len):
                        c = a_cells[a, h]
                        if c >= 0:
                            seen[c] = 0
                rho[i] = next_rho_nb(rho[i], s, cfg.iters, cfg.rho_min, cfg.rho_max)
        tot = 0.0
        for i in range(n):
            if ctx.alive[i]:
                tot += inc_j[i]
        conv[t] = tot / max(1, n_alive)
    util, terms = final_pass_nb(ctx, acts, pos, hid, occ, vis, buf)
    evals += n_alive
    return acts, pos, util, terms, conv, evals


# --------------------------------------------------------------------------- NumPy reference
def ant_weights_np(ctx: Context, cfg: AcoConfig, maps: AcoMaps, tau, i, c, nvis):
    """Vectorised :func:`ant_weight_nb` over any shape of cells ``c`` (-1: margin)."""
    ok = c >= 0
    cs = np.where(ok, c, 0)
    t = tau[i, cs]
    w = pw_np(t, cfg.alpha) * maps.eta_b[i, cs] * maps.disc_eta[nvis]
    if cfg.inhibit:
        others = [j for j in range(tau.shape[0]) if j != i and ctx.alive[j]]
        if others:
            s = np.zeros_like(t)
            for j in others:
                s = s + tau[j, cs]
            phi = np.minimum(np.maximum(s / (len(others) * t), cfg.phi_min), cfg.phi_max)
            w = w * pw_np(phi, -cfg.gamma)
    if cfg.use_lambda:
        w = w * maps.lam_s[i, cs]
    margin = pw(cfg.tau_min, cfg.alpha) * maps.eta_margin_b
    return np.where(ok, w, margin)


def construct_ants_np(ctx: Context, cfg: AcoConfig, maps: AcoMaps, tau, i, u):
    """M ants of colony i at once (u [M, H]): (acts [M, H], pos [M, H, 2], hid [M, H])."""
    m, h_len = u.shape
    kk = ctx.n_actions
    rows = np.arange(m)
    x = np.full(m, ctx.xy0[i, 0])
    y = np.full(m, ctx.xy0[i, 1])
    hidx = np.full(m, ctx.joff, dtype=np.int64)
    counts = np.zeros((m, ctx.nx * ctx.ny), dtype=np.int64)
    acts = np.empty((m, h_len), dtype=np.int64)
    pos = np.empty((m, h_len, 2))
    hid = np.empty((m, h_len), dtype=np.int64)
    for h in range(h_len):
        nh = hidx[:, None] + ctx.hu[None, :]
        cx = x[:, None] + ctx.step_a[i][None, :] * ctx.cos_t[i, nh]
        cy = y[:, None] + ctx.step_a[i][None, :] * ctx.sin_t[i, nh]
        c = cells_np(ctx, cx, cy)
        nv = np.where(c >= 0, counts[rows[:, None], np.where(c >= 0, c, 0)], 0)
        raw = ant_weights_np(ctx, cfg, maps, tau, i, c, nv)
        if h == 0:
            wts = np.where(np.broadcast_to(ctx.feasible0[i][None, :], (m, kk)), raw, 0.0)
        else:  # the allowed moves; where none has weight, the moves that stay inside
            wts = np.where(later_ok_np(ctx, i, cx, cy, nh), raw, 0.0)
            empty = ~(np.cumsum(wts, axis=1)[:, -1] > 0.0)
            wts = np.where(empty[:, None] & inside_np(ctx, cx, cy), raw, wts)
        cum = np.cumsum(wts, axis=1)
        wsum = cum[:, -1]
        target = u[:, h] * wsum
        hit = (wts > 0.0) & (cum >= target[:, None])
        pos_w = wts > 0.0
        last = kk - 1 - np.argmax(pos_w[:, ::-1], axis=1)
        chosen = np.where(hit.any(axis=1), np.argmax(hit, axis=1), last)
        none = ~(wsum > 0.0)
        if none.any():
            depth = np.minimum(
                np.minimum(cx - ctx.x0, ctx.x1 - cx), np.minimum(cy - ctx.y0, ctx.y1 - cy)
            )
            chosen = np.where(none, np.argmax(depth, axis=1), chosen)
        hidx = nh[rows, chosen]
        x = cx[rows, chosen]
        y = cy[rows, chosen]
        acts[:, h] = chosen
        pos[:, h, 0] = x
        pos[:, h, 1] = y
        hid[:, h] = hidx
        cc = cells_np(ctx, x, y)
        counts[rows[cc >= 0], cc[cc >= 0]] += 1
    return acts, pos, hid


def update_pheromone_np(
    ctx: Context, cfg: AcoConfig, maps: AcoMaps, tau, i, ant_cells, ant_j, rho, j_best, inc_cells
):
    """Vectorised :func:`update_pheromone_nb` (np.add.at keeps the kernel's order)."""
    m, h_len = ant_cells.shape
    tau[i] = tau[i] * (1.0 - rho)
    best = int(np.argmax(ant_j))
    ref = float(ant_j[int(np.argmin(ant_j))]) if cfg.rel_deposit else cfg.j_floor
    unit = j_best - ref if cfg.scale_deposit and j_best - ref > 0.0 else 1.0
    share = unit * m if cfg.scale_deposit and cfg.all_ants else unit
    ants = range(m) if cfg.all_ants else [best]
    idx, amt = [], []
    for a in ants:
        v = cfg.r * cfg.q * cfg.delta0 * ((ant_j[a] - ref) / share) / h_len
        for h in range(h_len):
            c = ant_cells[a, h]
            if c >= 0 and not maps.thr_mask[c]:
                idx.append(c)
                amt.append(v)
    np.add.at(tau[i], np.asarray(idx, dtype=np.int64), np.asarray(amt, dtype=float))
    if cfg.elite > 0.0:
        v = cfg.r * cfg.q * cfg.delta0 * cfg.elite * ((j_best - ref) / unit) / h_len
        if v > 0.0:
            ok = (inc_cells >= 0) & ~maps.thr_mask[np.where(inc_cells >= 0, inc_cells, 0)]
            np.add.at(tau[i], inc_cells[ok], np.full(int(ok.sum()), v))
    if cfg.rule_deposit:
        idx, amt = [], []
        for a in ants:
            cells = ant_cells[a]
            n_hp = int(sum(1 for c in cells if c >= 0 and ctx.hpcell[c]))
            if n_hp == 0:
                continue
            v = cfg.r * cfg.q * cfg.delta1 * ((ant_j[a] - ref) / share) / n_hp
            for c in cells:
                if c >= 0 and ctx.hpcell[c] and not maps.thr_mask[c]:
                    idx.append(c)
                    amt.append(v)
        np.add.at(tau[i], np.asarray(idx, dtype=np.int64), np.asarray(amt, dtype=float))
    tc = maps.thr_cells
    tau[i, tc] = tau[i, tc] - maps.thr_fac * tau[i, tc]
    tau[i] = np.minimum(np.maximum(tau[i], cfg.tau_min), cfg.tau_max)


def aco_search_np(ctx: Context, cfg: AcoConfig, maps: AcoMaps, tau, warm, unif):
    """NumPy reference of :func:`aco_search_nb` (same inputs, same results)."""
    n, h_len = warm.shape
    acts, pos, hid, occ = init_incumbents_np(ctx, warm)
    inc_j = np.full(n, -np.inf)
    rho = np.full(n, cfg.rho0)
    conv = np.zeros(cfg.iters)
    evals = 0
    alive = np.flatnonzero(ctx.alive)
    for t in range(cfg.iters):
        for i in alive:
            inc_j[i], _ = score_one_np(ctx, i, acts, pos, hid, occ)
            evals += 1
            a_acts, a_pos, a_hid = construct_ants_np(ctx, cfg, maps, tau, i, unif[t, i])
            a_j, _ = utility_batch_np(
                ctx, i, a_pos, a_hid, a_acts, occ, pos, others_mask_np(ctx, i)
            )
            evals += cfg.ants
            a_cells = cells_np(ctx, a_pos[..., 0], a_pos[..., 1])
            better = np.flatnonzero(a_j > inc_j[i])
            if better.size:
                b = int(better[np.argmax(a_j[better])])
                inc_j[i] = a_j[b]
                acts[i], pos[i], hid[i] = a_acts[b], a_pos[b], a_hid[b]
            occ_update_np(ctx, occ, pos, hid, i, 1)
            inc_cells = cells_np(ctx, pos[i, :, 0], pos[i, :, 1])
            update_pheromone_np(ctx, cfg, maps, tau, i, a_cells, a_j, rho[i], inc_j[i], inc_cells)
            if cfg.rho_adaptive:
                vis = a_cells[a_cells >= 0]
                s = int(np.unique(vis[ctx.rulecell[vis]]).size)
                rho[i] = next_rho(rho[i], s, cfg.iters, cfg.rho_min, cfg.rho_max)
        tot = 0.0
        for i in alive:
            tot += inc_j[i]
        conv[t] = tot / max(1, alive.size)
    util, terms = final_pass_np(ctx, acts, pos, hid, occ)
    evals += alive.size
    return acts, pos, util, terms, conv, evals
