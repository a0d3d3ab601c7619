"""The :class:`Context` of one decision: every array the utility and path kernels read, built
once per decision by :func:`build_context` (the model-only parts once per model,
:func:`model_tables`), and the utility's floor."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...config import UtilitySpec
from .. import kinematics as kin
from ..model import SearchModel
from ..state import Observation
from .declare import declare_table_nb, declare_tail
from .values import explained_cells, look_values, value_to_go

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


def heading_tables(
    heading: np.ndarray, max_turn: float, n_actions: int, horizon: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """cos/sin of every heading reachable within the horizon: ([N, 2J+1], [N, 2J+1], J)."""
    joff = (horizon + 1) * (n_actions - 1)  # one spare turn each side for the safety circles
    half = max_turn / (n_actions - 1)
    ang = heading[:, None] + (np.arange(2 * joff + 1) - joff)[None, :] * half
    return np.cos(ang), np.sin(ang), joff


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
        cell_inv=exact_inverse(float(model.cell_km)),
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
