"""The :class:`Context` of one decision: every array the utility and path kernels read, built
once per decision by :func:`build_context` (the model-only parts once per model,
:func:`model_tables`), and the utility's floor."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...config import UtilitySpec
from .. import kinematics as kin
from ..model import SearchModel
from ..state import Observation
from .declare import declare_table_nb, declare_tail
from .values import explained_cells, look_tables_nb, look_weights, value_to_go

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
    cell_inv: float  # 1 / cell when cell is a power of two (x·cell_inv == x / cell exactly), else 0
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
    turn_thr: np.ndarray  # [K-1, 2] cos, sin of the heading changes between actions (or [0, 2])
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
    vraw: np.ndarray  # [N, ncell] the same without rule weights, on the observation's mask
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


def heading_tables(
    heading: np.ndarray, max_turn: float, n_actions: int, horizon: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """cos/sin of every heading reachable within the horizon: ([N, 2J+1], [N, 2J+1], J).

    Compiled (:func:`heading_tables_nb`); :func:`heading_tables_np` is the NumPy reference."""
    joff = (horizon + 1) * (n_actions - 1)  # one spare turn each side for the safety circles
    half = max_turn / (n_actions - 1)
    cos_t, sin_t = heading_tables_nb(np.ascontiguousarray(heading, dtype=float), joff, half)
    return cos_t, sin_t, joff


@njit(cache=True)
def heading_tables_nb(heading, joff, half):
    """The tables of :func:`heading_tables`: heading + (j − J)·half for j in 0..2J, the
    reference's operations in its order (the integer offset to float, times half, added)."""
    n = heading.shape[0]
    w = 2 * joff + 1
    cos_t = np.empty((n, w))
    sin_t = np.empty((n, w))
    for i in range(n):
        for j in range(w):
            a = heading[i] + float(j - joff) * half
            cos_t[i, j] = math.cos(a)
            sin_t[i, j] = math.sin(a)
    return cos_t, sin_t


def heading_tables_np(
    heading: np.ndarray, max_turn: float, n_actions: int, horizon: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """NumPy reference of :func:`heading_tables`."""
    joff = (horizon + 1) * (n_actions - 1)
    half = max_turn / (n_actions - 1)
    ang = heading[:, None] + (np.arange(2 * joff + 1) - joff)[None, :] * half
    return np.cos(ang), np.sin(ang), joff


def turn_thresholds(max_turn: float, n_actions: int) -> np.ndarray:
    """[K-1, 2] the cos and sin of θ_j = max_turn·((2j − 1)/(K − 1) − 1), j = 1..K−1: the heading
    changes at which :func:`~swarmsearch.core.paths.to_action_nb` of d / max_turn moves from
    action j − 1 to j, so that the action nearest a change d is the number of θ_j below it.
    Empty ([0, 2]: decode with ``atan2``) unless every |θ_j| is below 90°, where the sign of a
    cross product orders two angles of the front half-plane (:func:`~swarmsearch.planners.motion.
    motion_actions_nb`)."""
    if n_actions < 2 or not max_turn > 0.0:
        return np.zeros((0, 2))
    th = max_turn * ((2.0 * np.arange(1, n_actions) - 1.0) / (n_actions - 1) - 1.0)
    if np.abs(th).max() >= math.pi / 2 - 1e-6:
        return np.zeros((0, 2))
    return np.ascontiguousarray(np.stack([np.cos(th), np.sin(th)], axis=1))


def exact_inverse(cell: float) -> float:
    """1 / cell when cell is a power of two, so that x · (1 / cell) is x / cell exactly for every
    x (a power of two scales without rounding); else 0 (the kernels then divide)."""
    return 1.0 / cell if cell > 0.0 and math.frexp(cell)[0] == 0.5 else 0.0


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
    pd: np.ndarray  # [C] float
    pf: np.ndarray  # [C] float
    static: dict  # (spec, horizon, C, nx, ny) -> a Context's fields that do not change
    zeros: dict  # (C, N, ncell) -> the value maps of a Context without values
    all_cells: dict  # ncell -> [ncell] True (the overlap mask of every cell)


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
        pd=np.ascontiguousarray(model.pd, dtype=float),
        pf=np.ascontiguousarray(model.pf, dtype=float),
        static={},
        zeros={},
        all_cells={},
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
    values: bool = True,
) -> Context:
    """Gather the arrays of one decision (NumPy; shared by the kernels and the reference).

    ``values`` False: the kinematics and the grid only, the value maps zeros (a planner that
    computes its own values, lookahead, saves their ~30 µs)."""
    tb = model_tables(model)
    k = tb.k
    n = model.n_uavs
    tpm = np.asarray(obs.tpm, dtype=float)
    c, nx, ny = tpm.shape
    if values:
        vflat, vsum, vraw, hpcell, rulecell, vmax, vnorm, vtab, phi = _value_fields(
            model, tb, obs, spec, horizon, tau_hp, tau_lp, tpm
        )
    else:  # the kinematics only (lookahead): zeros of the right shapes, kept
        z = tb.zeros.get((c, n, nx * ny))
        if z is None:
            z = tb.zeros.setdefault((c, n, nx * ny), (
                np.zeros((c, nx * ny)), np.zeros((n, nx * ny)), np.zeros(nx * ny, dtype=bool),
                np.zeros(n), np.ones(n), np.zeros((c, 1, 1)),
            ))
        vflat, vsum, hpcell, vmax, vnorm, vtab = z
        vraw = phi = vsum
        rulecell = hpcell
    ovmask = rulecell if spec.overlap_cells == "rules" else tb.all_cells.get(nx * ny)
    if ovmask is None:
        ovmask = tb.all_cells.setdefault(nx * ny, np.ones(nx * ny, dtype=bool))
    heading = np.asarray(obs.uav_heading, dtype=float)
    cos_t, sin_t, joff = heading_tables(heading, model.max_turn_rad, k, horizon)
    if tb.grid:  # exact cell offsets (√2 on a diagonal); a grid move costs no turning
        cos_t, sin_t = kin.grid_step_tables(heading, k, joff, model.motion)
    vals = list(_static_fields(model, tb, spec, horizon, c, nx, ny))
    for f, v in (
        (_XY0, np.ascontiguousarray(np.asarray(obs.uav_xy, dtype=float))),
        (_COS, cos_t),
        (_SIN, sin_t),
        (_FEAS, np.ascontiguousarray(np.asarray(obs.feasible, dtype=bool))),
        (_ALIVE, np.asarray(obs.uav_alive, dtype=bool).copy()),
        (_VAL, vflat),
        (_VNORM, vnorm),
        (_PHI, phi),
        (_VSUM, vsum),
        (_VRAW, vraw),
        (_VMAX, vmax),
        (_RULE, rulecell),
        (_HP, hpcell),
        (_OVMASK, ovmask),
        (_THREATS, np.ascontiguousarray(np.asarray(obs.threats, dtype=float).reshape(-1, 3))),
        (_VTAB, np.ascontiguousarray(vtab)),
    ):
        vals[f] = v
    return Context._make(vals)


def _value_fields(
    model: SearchModel,
    tb: ModelTables,
    obs: Observation,
    spec: UtilitySpec,
    horizon: int,
    tau_hp: float,
    tau_lp: float,
    tpm: np.ndarray,
) -> tuple:
    """The value maps of a decision's Context: (val, vsum, vraw, hpcell, rulecell, vmax,
    vnorm, vtab, phi)."""
    n = model.n_uavs
    c, nx, ny = tpm.shape
    mask_raw = np.asarray(obs.search_mask, dtype=bool)
    mask = mask_raw
    regions = np.asarray(obs.regions)
    if spec.objective == "declare" and spec.explain_radius_km > 0 and obs.contacts:
        mask = mask & ~explained_cells(model, obs, spec.explain_radius_km, c, nx, ny)
    carries = tb.carries[:, :c]
    w_hp, w_lp, two_sums = look_weights(spec, tau_hp, tau_lp)
    vflat, vsum, vraw, hpcell, rulecell, vmax, vnorm = look_tables_nb(
        tpm.reshape(c, -1),
        mask.reshape(c, -1),
        mask_raw.reshape(c, -1),
        regions.reshape(c, -1),
        tb.pd[:c],
        tb.pf[:c],
        tb.carries_f[:, :c],
        w_hp,
        w_lp,
        two_sums,
        spec.revenue == "paper",
        horizon * tb.cells_across,
    )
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
    return vflat, vsum, vraw, hpcell, rulecell, vmax, vnorm, vtab, phi


_FIELD = {f: j for j, f in enumerate(Context._fields)}
_XY0, _COS, _SIN = (_FIELD[f] for f in ("xy0", "cos_t", "sin_t"))
_FEAS, _ALIVE = _FIELD["feasible0"], _FIELD["alive"]
_VAL, _VNORM, _PHI, _VSUM, _VRAW = (_FIELD[f] for f in ("val", "vnorm", "phi", "vsum", "vraw"))
_VMAX, _RULE, _HP, _OVMASK = (_FIELD[f] for f in ("vmax", "rulecell", "hpcell", "ovmask"))
_THREATS, _VTAB = _FIELD["threats"], _FIELD["vtab"]


def _static_fields(
    model: SearchModel, tb: ModelTables, spec: UtilitySpec, horizon: int, c: int, nx: int, ny: int
) -> tuple:
    """The fields of a decision's :class:`Context` that do not change between decisions (the
    model's, the utility's, the horizon's; the rest None), kept on the model's tables: building
    them is ~60 conversions, a tenth of a swarm decision (issue 25)."""
    key = (spec, horizon, c, nx, ny)
    got = tb.static.get(key)
    if got is not None:
        return got
    k = tb.k
    declare = spec.objective == "declare"
    disc_pow = tb.disc_pow.get((horizon, c))
    if disc_pow is None:
        pd = np.asarray(model.pd, dtype=float)[:c]
        looks = horizon * model.footprint_size + 1
        disc_pow = np.ascontiguousarray((1.0 - pd)[:, None] ** np.arange(looks)[None, :])
        tb.disc_pow[(horizon, c)] = disc_pow
    x0, x1, y0, y1 = model.airspace
    comm = model.comm_range_km
    fields = dict.fromkeys(Context._fields)
    fields.update(
        nx=nx,
        ny=ny,
        cell=float(model.cell_km),
        cell_inv=exact_inverse(float(model.cell_km)),
        x0=float(x0),
        x1=float(x1),
        y0=float(y0),
        y1=float(y1),
        horizon=int(horizon),
        n_uavs=model.n_uavs,
        n_actions=k,
        joff=(horizon + 1) * (k - 1),
        hu=tb.hu,
        stay_action=kin.STAY_ACTION if tb.stay else -1,
        turn_abs=tb.turn_abs,
        max_turn=float(model.max_turn_rad),
        turn_thr=turn_thresholds(float(model.max_turn_rad), k),
        kmax=k - 1,
        step=tb.step,
        step_a=tb.step_a,
        loop_r=tb.loop_r,
        loop_rc=tb.loop_rc,
        carries=np.ascontiguousarray(tb.carries[:, :c]),
        disc_pow=disc_pow,
        ov_window=int(spec.overlap_window),
        foot_kind=FOOT_CELL if model.footprint_kind == "cell" else FOOT_SWATH,
        foot_r=(int(math.isqrt(model.footprint_size)) - 1) // 2,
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
        threat_form=THREAT_HINGE if spec.threat_form == "hinge" else THREAT_PAPER,
        w_threat=float(spec.threat_coef),
        objective=OBJ_DECLARE if declare else OBJ_PAPER,
        n_looks=int(spec.max_looks) if declare else 1,
        cost_scale=float(spec.cost_scale),
        occ_len=nx * ny * (1 + c),
    )
    got = tuple(fields.values())
    tb.static[key] = got
    return got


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
