"""Standalone planning on a probability map of your own: no scenario file, no simulator.

>>> import numpy as np, swarmsearch
>>> p = np.full((40, 40), 0.001); p[20:23, 28:31] = 0.3          # a hand-made map
>>> res = swarmsearch.plan(p, uav_xy=[[2.0, 2.0], [3.0, 2.0]], uav_heading_deg=[45, 90])
>>> res.actions.shape, res.paths.shape                             # next moves, planned paths
((2,), (2, 7, 2))

Repeated calls with ``previous=res`` continue the same planner (warm start, pheromone memory),
which is how the simulator's receding-horizon loop uses it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ValidationError

from .config import CLASSES, MAX_KM, MAX_UAVS, PlanningSpec, UtilitySpec, validation_problems
from .core import kinematics as kin
from .core.model import SearchModel
from .core.state import Observation, Truth
from .planners import Planner, get_planner_class


def _number(name: str, v: Any, lo: float, hi: float, unit: str = "", *, lo_open: bool = False,
            integer: bool = False) -> float:
    """``v`` as a finite number in [lo, hi] (``(lo, hi]`` with ``lo_open``), or a ValueError
    naming the argument ``name``."""
    u = f" {unit}" if unit else ""
    ok_type = isinstance(v, int | np.integer) if integer else isinstance(v, int | float | np.number)
    if isinstance(v, bool) or not ok_type:
        what = "an integer" if integer else "a number"
        raise ValueError(f"{name} must be {what}, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number{' of' + u if u else ''}, got {v!r}")
    if (x <= lo if lo_open else x < lo) or x > hi:
        left = "(" if lo_open else "["
        top = f"{int(hi)}" if integer else f"{hi:g}"
        raise ValueError(f"{name} must be in {left}{lo:g}, {top}]{u}, got {v!r}")
    return x


def _array(name: str, v: Any, dtype: type = float) -> np.ndarray:
    try:
        a: np.ndarray = np.asarray(v, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric array data, got {type(v).__name__}") from None
    if dtype is float and not np.isfinite(a).all():
        raise ValueError(f"{name} must hold finite numbers (no NaN or infinity)")
    return a


def _check_plan_args(
    prob_map: Any, uav_xy: Any, uav_heading_deg: Any, *, cell_km: Any, speed_kmh: Any,
    max_turn_deg: Any, turn_choices: Any, margin_km: Any, horizon: Any, budget: Any, pd: Any,
    pf: Any, min_separation_km: Any, threats: Any, regions: Any, search_mask: Any, seed: Any,
    utility: Any, previous: Any, motion: Any = "turns", truth: Any = None,
    planner: Any = None, allow_stay: Any = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, UtilitySpec]:
    """Every argument of :func:`plan` checked before any work, each error naming the argument.

    Returns:
        ([C, nx, ny] map, [N, 2] positions km, [N] headings rad, the utility settings).
    """
    prob = _array("prob_map", prob_map)
    if prob.ndim == 2:
        prob = prob[None]
    if prob.ndim != 3 or prob.shape[1] < 2 or prob.shape[2] < 2:
        raise ValueError(
            f"prob_map must be [nx, ny] or [C, nx, ny] with nx, ny >= 2, got shape {prob.shape}"
        )
    c, nx, ny = prob.shape
    if c > len(CLASSES):
        raise ValueError(f"prob_map has {c} layers; at most {len(CLASSES)} ({', '.join(CLASSES)})")
    if prob.min() < 0 or prob.max() > 1:
        raise ValueError("prob_map values must be probabilities in [0, 1]")
    xy = _array("uav_xy", uav_xy)
    if xy.ndim == 1 and xy.shape == (2,):
        xy = xy[None]
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] == 0:
        raise ValueError(f"uav_xy must be [N, 2] km with N >= 1 UAVs, got shape {xy.shape}")
    n = xy.shape[0]
    if n > MAX_UAVS:
        raise ValueError(f"uav_xy holds {n} UAVs; at most {MAX_UAVS} are supported")
    if motion not in kin.MOTIONS:
        raise ValueError(f"motion must be one of {', '.join(kin.MOTIONS)}, got {motion!r}")
    if isinstance(previous, PlanResult) and motion == PLAN_DEFAULTS["motion"]:
        motion = previous.settings.get("motion", motion)
    if not isinstance(allow_stay, (bool, np.bool_)):
        raise ValueError(f"allow_stay must be True or False, got {allow_stay!r}")
    if allow_stay and motion == "turns":
        raise ValueError(
            "allow_stay=True applies to motion='grid4' or 'grid8' only (a UAV that turns and "
            "flies at constant speed cannot hover); pass motion='grid4' or 'grid8'"
        )
    if motion != "turns":
        for name, v in (("max_turn_deg", max_turn_deg), ("turn_choices", turn_choices)):
            if v != PLAN_DEFAULTS[name]:
                raise ValueError(
                    f"{name} applies to motion='turns' only; motion={motion!r} moves between "
                    f"cell centres (drop {name}, got {v!r})"
                )
    if uav_heading_deg is None:
        if motion == "turns":
            raise ValueError("uav_heading_deg is needed with motion='turns' (degrees "
                             "counter-clockwise from east); only grid motions may omit it")
        uav_heading_deg = np.zeros(n)
    hd = _array("uav_heading_deg", uav_heading_deg).reshape(-1)
    if hd.shape[0] == 1 and n > 1:
        hd = np.full(n, hd[0])
    if hd.shape[0] != n:
        raise ValueError(f"uav_heading_deg has {hd.shape[0]} values for {n} UAVs")
    cell = _number("cell_km", cell_km, 0.0, MAX_KM, "km", lo_open=True)
    margin = _number("margin_km", margin_km, 0.0, MAX_KM, "km")
    _number("max_turn_deg", max_turn_deg, 0.0, 180.0, "degrees", lo_open=True)
    _number("turn_choices", turn_choices, 2, 15, integer=True)
    _number("horizon", horizon, 1, 50, integer=True)
    _number("budget", budget, 1, 10_000_000, integer=True)
    _number("min_separation_km", min_separation_km, 0.0, MAX_KM, "km")
    _number("seed", seed, 0, 2**63 - 1, integer=True)
    sp = _array("speed_kmh", speed_kmh).reshape(-1)
    if sp.shape[0] not in (1, n):
        raise ValueError(f"speed_kmh has {sp.shape[0]} values for {n} UAVs (give 1 or {n})")
    if (sp <= 0).any() or (sp > 5000).any():
        raise ValueError(f"speed_kmh must be in (0, 5000] km/h, got {sp.tolist()}")
    sens = {}
    for name, v in (("pd", pd), ("pf", pf)):
        a = _array(name, v).reshape(-1)
        if a.shape[0] not in (1, c):
            give = "1" if c == 1 else f"1 or {c}"
            raise ValueError(f"{name} has {a.shape[0]} values for {c} map layer(s) (give {give})")
        if (a < 0).any() or (a > 1).any():
            raise ValueError(f"{name} must be a probability in [0, 1], got {_show(v)}")
        sens[name] = np.broadcast_to(a, (c,))
    bad = sens["pd"] <= sens["pf"]
    if bad.any():
        raise ValueError(
            f"pd must exceed pf for a reading to carry information, got pd={_show(pd)} "
            f"pf={_show(pf)} (pd = 1 and pf = 0, a perfect sensor, are allowed)"
        )
    w, h = nx * cell, ny * cell
    off = ~((xy[:, 0] >= -margin) & (xy[:, 0] <= w + margin)
            & (xy[:, 1] >= -margin) & (xy[:, 1] <= h + margin))
    if off.any():
        i = int(np.flatnonzero(off)[0])
        hint = ""
        off_t = ~((xy[:, 0] >= -margin) & (xy[:, 0] <= h + margin)
                  & (xy[:, 1] >= -margin) & (xy[:, 1] <= w + margin))
        if nx != ny and not off_t.any():
            hint = (
                f"; the UAVs would fit a {ny} x {nx} map: prob_map is indexed [x, y] (axis 0 "
                "east, axis 1 north), so a [row, col] image (MATLAB, imshow) needs prob_map.T, "
                "flipped if its row 0 is the north edge"
            )
        lo = 0.0 - margin + 0.0  # no "-0"
        raise ValueError(
            f"uav_xy[{i}] = {xy[i].tolist()} km is outside the airspace [{lo:g}, "
            f"{w + margin:g}] x [{lo:g}, {h + margin:g}] km (the map of {nx} x {ny} cells "
            f"of cell_km = {cell:g} plus margin_km){hint}"
        )
    if threats is not None:
        t = _array("threats", threats)
        if t.size and (t.ndim != 2 or t.shape[1] != 3):
            raise ValueError(f"threats must be [M, 3] (x km, y km, radius km), got {t.shape}")
        if t.size and (t[:, 2] < 0).any():
            raise ValueError("threats radii (column 2) must be >= 0 km")
    for name, arr, kind in (("regions", regions, int), ("search_mask", search_mask, bool)):
        if arr is None:
            continue
        a = np.asarray(arr)
        if a.shape != (c, nx, ny):
            raise ValueError(f"{name} must have the shape of prob_map's layers {(c, nx, ny)}, "
                             f"got {a.shape}")
        if kind is int and (a.dtype.kind not in "iub" or a.min() < 0 or a.max() > 3):
            raise ValueError(f"{name} must hold integer codes 0..3 (none, hp, lp, mp)")
    try:
        util = UtilitySpec(**dict(utility or {}))
    except ValidationError as exc:
        p, v, msg = validation_problems(exc, prefix="utility.")[0]
        raise ValueError(f"{p}: {msg} (got {v!r})") from None
    except TypeError:
        raise ValueError(
            f"utility must be a mapping of UtilitySpec fields, got {utility!r}"
        ) from None
    if truth is not None:
        t = _array("truth", truth)
        if t.ndim == 1 and t.shape[0] in (2, 3):
            t = t[None]
        if t.ndim != 2 or t.shape[1] not in (2, 3):
            raise ValueError(
                f"truth must be [M, 2] target positions km (or [M, 3] with the layer index), "
                f"got shape {t.shape}"
            )
        if t.shape[1] == 3 and ((t[:, 2] < 0).any() or (t[:, 2] >= c).any()
                                or (t[:, 2] != np.round(t[:, 2])).any()):
            raise ValueError(f"truth[:, 2] must be layer indices 0..{c - 1}")
    if previous is not None:
        if not isinstance(previous, PlanResult):
            raise ValueError(f"previous must be the PlanResult of an earlier call, got "
                             f"{type(previous).__name__}")
        m = previous.planner.model
        if (m.nx, m.ny) != (nx, ny) or m.n_uavs != n:
            raise ValueError(
                f"previous was planned on a {m.nx} x {m.ny} map for {m.n_uavs} UAVs; this call "
                f"has {nx} x {ny} and {n} UAVs: drop previous= to start a new planner"
            )
        now = _settings(cell_km=cell_km, speed_kmh=speed_kmh, max_turn_deg=max_turn_deg,
                        turn_choices=turn_choices, margin_km=margin_km, horizon=horizon,
                        budget=budget, pd=pd, pf=pf, min_separation_km=min_separation_km,
                        motion=motion, utility=utility, planner=planner,
                        allow_stay=allow_stay)
        base = _settings(**{k: PLAN_DEFAULTS[k] for k in now})
        # an argument left at plan()'s default continues the previous call's value
        changed = [k for k, v in now.items() if v != base[k] and previous.settings.get(k) != v]
        if changed:
            k = changed[0]
            raise ValueError(
                f"previous was planned with {k}={_fmt(previous.settings.get(k))}; this call has "
                f"{k}={_fmt(now[k])}: previous= continues the same planner, so the motion, sensor "
                "and planning arguments must not change (drop previous= to start a new one)"
            )
    return prob, xy, np.radians(hd), util


def _fmt(v: Any) -> str:
    """A value of :func:`_settings` as the user wrote it."""
    if isinstance(v, tuple) and all(isinstance(x, float) for x in v):
        return f"{v[0]:g}" if len(v) == 1 else "[" + ", ".join(f"{x:g}" for x in v) + "]"
    return repr(v)


def _show(v: Any) -> str:
    """A user's value as they gave it (a scalar stays a scalar)."""
    a = np.asarray(v, dtype=float)
    return f"{float(a):g}" if a.ndim == 0 else str(a.tolist())


def _settings(**kw: Any) -> dict[str, Any]:
    """The arguments a continued planner (``previous=``) must keep, in comparable form."""
    out: dict[str, Any] = {}
    for k, v in kw.items():
        if isinstance(v, Mapping):
            out[k] = tuple(sorted((str(a), repr(b)) for a, b in v.items()))
        elif v is None or isinstance(v, (str, bool)):
            out[k] = v
        else:
            out[k] = tuple(np.asarray(v, dtype=float).reshape(-1).tolist())
    return out


def build_model(
    nx: int,
    ny: int,
    n_uavs: int,
    *,
    cell_km: float = 0.5,
    speed_kmh: float | Sequence[float] = 100.0,
    max_turn_deg: float = 45.0,
    turn_choices: int = 3,
    margin_km: float = 1.0,
    pd: Sequence[float] | np.ndarray = (0.89,),
    pf: Sequence[float] | np.ndarray = (0.05,),
    carries: np.ndarray | None = None,
    min_separation_km: float = 0.05,
    comm_range_km: float = math.inf,
    footprint: str = "cell",
    swath_km: float | None = None,
    tau_hp: float = 1.0,
    tau_lp: float = 0.5,
    motion: str = "turns",
    allow_stay: bool = False,
) -> SearchModel:
    """A :class:`SearchModel` from plain numbers (one sensor class per entry of ``pd``).

    A step moves the fastest UAV one cell (dt = cell / v_max), as in a scenario.  With a grid
    ``motion`` the turn arguments are ignored (:func:`swarmsearch.core.kinematics.grid_motion`);
    ``allow_stay`` adds the stay action to a grid (``kinematics.STAY_ACTION``).
    """
    speeds = np.broadcast_to(np.asarray(speed_kmh, dtype=float), (n_uavs,)).copy()
    if not (speeds > 0).all():
        raise ValueError(f"speed_kmh must be > 0, got {speeds.tolist()}")
    if motion not in kin.MOTIONS:
        raise ValueError(f"motion must be one of {', '.join(kin.MOTIONS)}, got {motion!r}")
    if turn_choices < 2:
        raise ValueError(f"turn_choices must be >= 2, got {turn_choices}")
    if not 0.0 < max_turn_deg <= 180.0:
        raise ValueError(f"max_turn_deg must be in (0, 180] degrees, got {max_turn_deg!r}")
    pd_a = np.asarray(pd, dtype=float)
    pf_a = np.asarray(pf, dtype=float)
    if pd_a.shape != pf_a.shape or not ((0 <= pf_a) & (pf_a < pd_a) & (pd_a <= 1)).all():
        raise ValueError(
            f"need 0 <= pf < pd <= 1 per class, got pd={pd_a.tolist()} pf={pf_a.tolist()}"
        )
    c = pd_a.shape[0]
    car = np.ones((n_uavs, c), dtype=bool) if carries is None else np.asarray(carries, dtype=bool)
    swath = np.full(n_uavs, cell_km if swath_km is None else float(swath_km))
    return SearchModel.build(
        nx=nx,
        ny=ny,
        cell_km=cell_km,
        width_km=nx * cell_km,
        height_km=ny * cell_km,
        margin_km=margin_km,
        speed_kmh=speeds,
        altitude_km=np.ones(n_uavs),
        max_turn_rad=math.radians(max_turn_deg),
        turn_choices=turn_choices,
        pd=pd_a,
        pf=pf_a,
        carries=car,
        footprint_kind=footprint,
        swath_km=swath,
        steps=1,
        min_separation_km=min_separation_km,
        comm_range_km=comm_range_km,
        tau_hp=tau_hp,
        tau_lp=tau_lp,
        motion=motion,
        allow_stay=allow_stay,
    )


def build_observation(
    model: SearchModel,
    prob: np.ndarray,
    uav_xy: np.ndarray,
    uav_heading: np.ndarray,
    *,
    search_mask: np.ndarray | None = None,
    regions: np.ndarray | None = None,
    threats: np.ndarray | None = None,
    alive: np.ndarray | None = None,
    step: int = 0,
    truth: Truth | None = None,
) -> Observation:
    """An :class:`Observation` from arrays (headings in radians)."""
    xy = np.asarray(uav_xy, dtype=float).reshape(model.n_uavs, 2)
    hd = np.asarray(uav_heading, dtype=float).reshape(model.n_uavs)
    if model.grid:
        feas = kin.grid_feasible(xy, hd, model.step_km, model.n_actions, model.motion,
                                 model.airspace, model.allow_stay)
    else:
        feas = kin.feasible_mask(
            xy, hd, model.step_km, model.turns, model.max_turn_rad, model.airspace
        )
    return Observation(
        step=step,
        tpm=prob,
        search_mask=np.ones(prob.shape, dtype=bool)
        if search_mask is None
        else np.asarray(search_mask, bool),
        regions=np.zeros(prob.shape, dtype=np.int8)
        if regions is None
        else np.asarray(regions, np.int8),
        active_rule=-1 if regions is None or not np.any(regions) else 0,
        uav_xy=xy,
        uav_heading=hd,
        uav_alive=np.ones(model.n_uavs, bool) if alive is None else np.asarray(alive, bool),
        feasible=feas,
        threats=np.zeros((0, 3)) if threats is None else np.asarray(threats, float).reshape(-1, 3),
        truth=truth,
    )


@dataclass
class PlanResult:
    """The answer of :func:`plan`.

    Attributes:
        actions: [N] the next move of each UAV: an index into ``turns`` (``motion="turns"``), or
            the absolute grid direction (``grid4``: 0 east, 1 north, 2 west, 3 south; ``grid8``:
            0 east, 1 north-east, ..., 7 south-east; with ``allow_stay``, D (4 or 8) is the
            stay; see ``moves``).
        turn_rad: [N] the heading changes of those moves.
        next_xy: [N, 2] km and next_heading_rad: [N] after the next step.
        plan: [N, H] the whole planned action sequences (the same encoding as ``actions``).
        paths: [N, H+1, 2] planned positions (index 0 the current one).
        utility: mean normalised utility of the plan (eq 21).
        evaluations: utility evaluations spent.  convergence: best utility per iteration.
        turns: [K] the discrete heading changes the planner chooses among.
        moves: [D, 2] cell offsets of the grid directions, [D + 1, 2] with ``allow_stay`` (the
            last row (0, 0), the stay); None for ``turns``.
        planner: the planner, for ``previous=``.  settings, arguments: the arguments it was
            made with (comparable, and as given).
    """

    actions: np.ndarray
    turn_rad: np.ndarray
    next_xy: np.ndarray
    next_heading_rad: np.ndarray
    plan: np.ndarray
    paths: np.ndarray
    utility: float | None
    evaluations: int
    convergence: np.ndarray | None
    turns: np.ndarray
    planner: Planner
    moves: np.ndarray | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    arguments: dict[str, Any] = field(default_factory=dict)


PLAN_DEFAULTS: dict[str, Any] = dict(
    cell_km=0.5, speed_kmh=100.0, max_turn_deg=45.0, turn_choices=3, margin_km=0.0, horizon=6,
    budget=600, pd=0.89, pf=0.05, min_separation_km=0.05, motion="turns", utility=None,
    planner="ri-mac", allow_stay=False,
)


def plan(
    prob_map: np.ndarray,
    uav_xy: Sequence[Sequence[float]] | np.ndarray,
    uav_heading_deg: Sequence[float] | np.ndarray | None = None,
    planner: str = "ri-mac",
    *,
    motion: str = "turns",
    allow_stay: bool = False,
    cell_km: float = 0.5,
    speed_kmh: float | Sequence[float] = 100.0,
    max_turn_deg: float = 45.0,
    turn_choices: int = 3,
    margin_km: float = 0.0,
    horizon: int | None = None,
    budget: int | None = None,
    pd: float | Sequence[float] | None = None,
    pf: float | Sequence[float] | None = None,
    min_separation_km: float | None = None,
    threats: np.ndarray | None = None,
    regions: np.ndarray | None = None,
    search_mask: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    params: Mapping[str, Any] | None = None,
    utility: Mapping[str, Any] | None = None,
    seed: int | None = None,
    previous: PlanResult | None = None,
) -> PlanResult:
    """Plan the next moves of a UAV team on a probability map.

    Args:
        prob_map: [nx, ny] probability that a cell holds a target, or a stack [C, nx, ny] of
            class layers (every UAV carries a sensor for every layer).  Cell (m, n) covers
            x in [m·cell, (m+1)·cell), y in [n·cell, (n+1)·cell), km: axis 0 is x (east),
            axis 1 is y (north).  A [row, col] image is ``prob_map.T`` here.
        uav_xy: [N, 2] positions km.  uav_heading_deg: [N] headings, degrees counter-clockwise
            from +x (east); optional with a grid motion (the direction of the last move).
        planner: a registered planner name (``ri-mac``, ``mac``, ``abc``, ``pso``, ``greedy``...),
            or a ``module:Class`` / ``path/to/file.py:Class`` spec (docs/plugins.md).
        motion: ``turns`` (turn by one of ``turn_choices`` evenly spaced angles in
            [-max_turn_deg, max_turn_deg], then fly one cell at the top speed), ``grid4`` (one
            cell east, north, west or south) or ``grid8`` (king moves, diagonals √2 cells long).
            On a grid, start the UAVs at cell centres to keep them there.
        allow_stay: with a grid motion, one more move: stay (hover on the cell and sense it
            again; a step of length 0 that keeps the heading).  Refused with ``turns``.
        cell_km, speed_kmh, max_turn_deg, turn_choices: the motion limits (the turns only).
        margin_km: how far outside the map the UAVs may fly (sensing nothing there); 0, the
            default, keeps every plan on the map.
        horizon, budget: planning horizon H (steps; default 6) and utility evaluations per
            decision (default 600).
        pd, pf: detection and false-alarm probability (one value, or one per layer; default
            0.89 and 0.05); pd = 1 and pf = 0 (a perfect sensor) are allowed.
        min_separation_km: the separation eq 15 keeps between UAVs (default 0.05 km).
        threats: [M, 3] (x, y, safe radius km) threat disks (eq 20).
        regions: [C, nx, ny] int rule regions (1 hp, 2 lp) for the rule terms of eq 17.
        search_mask: [C, nx, ny] bool, False on cells whose targets are already accounted for.
        truth: [M, 2] true target positions km ([M, 3] with the layer index), for the
            ``oracle`` and ``oracle-detect`` bounds only (every target given counts as not yet
            found nor detected).
        params: the planner's parameters (its ``[planners.<name>]`` table).
        utility: the utility's parameters (``[planning.utility]``, see UtilitySpec).
        seed: seeds the planner's random generator (default 0).
        previous: the result of the previous call, to continue with the same planner (warm
            start, pheromone memory).  Arguments left at their defaults continue the previous
            call's values; changing one (the motion, the sensor, the horizon...) is refused.

    Returns:
        :class:`PlanResult` with the next actions and the planned paths.

    Every argument given takes effect for the chosen planner, or is refused: an argument the
    planner does not read (``horizon`` for lookahead, whose horizon is ``params={"horizon":
    n}``; ``threats`` for random; ``truth`` for all but the oracle...) raises a ValueError
    naming the parameter that does.  :func:`plan_arguments` lists what a planner reads.

    Raises:
        ValueError: malformed inputs, or an argument the planner does not read (the message
            names the argument).
    """
    given = {k for k, v in (("horizon", horizon), ("budget", budget), ("pd", pd), ("pf", pf),
                            ("min_separation_km", min_separation_km), ("threats", threats),
                            ("regions", regions), ("search_mask", search_mask),
                            ("truth", truth), ("utility", utility), ("seed", seed))
             if v is not None}
    horizon = PLAN_DEFAULTS["horizon"] if horizon is None else horizon
    budget = PLAN_DEFAULTS["budget"] if budget is None else budget
    pd = PLAN_DEFAULTS["pd"] if pd is None else pd
    pf = PLAN_DEFAULTS["pf"] if pf is None else pf
    if min_separation_km is None:
        min_separation_km = PLAN_DEFAULTS["min_separation_km"]
    seed = 0 if seed is None else seed
    if isinstance(allow_stay, np.bool_):
        allow_stay = bool(allow_stay)
    args: dict[str, Any] = dict(cell_km=cell_km, speed_kmh=speed_kmh, max_turn_deg=max_turn_deg,
                turn_choices=turn_choices, margin_km=margin_km, horizon=horizon, budget=budget,
                pd=pd, pf=pf, min_separation_km=min_separation_km, motion=motion,
                utility=utility, planner=planner, allow_stay=allow_stay)
    if isinstance(previous, PlanResult):  # arguments left at their defaults continue
        for k, v in previous.arguments.items():
            if _settings(**{k: args[k]}) == _settings(**{k: PLAN_DEFAULTS[k]}):
                args[k] = v
        cell_km, speed_kmh, max_turn_deg = args["cell_km"], args["speed_kmh"], \
            args["max_turn_deg"]
        turn_choices, margin_km, horizon = args["turn_choices"], args["margin_km"], \
            args["horizon"]
        budget, pd, pf = args["budget"], args["pd"], args["pf"]
        min_separation_km, motion = args["min_separation_km"], args["motion"]
        utility, planner = args["utility"], args["planner"]
        allow_stay = args.get("allow_stay", False)
    if uav_heading_deg is None and isinstance(previous, PlanResult):
        if len(previous.next_heading_rad) == np.shape(uav_xy)[0]:
            uav_heading_deg = np.degrees(previous.next_heading_rad)
    prob, xy, hd, util = _check_plan_args(
        prob_map, uav_xy, uav_heading_deg, cell_km=cell_km, speed_kmh=speed_kmh,
        max_turn_deg=max_turn_deg, turn_choices=turn_choices, margin_km=margin_km,
        horizon=horizon, budget=budget, pd=pd, pf=pf, min_separation_km=min_separation_km,
        threats=threats, regions=regions, search_mask=search_mask, seed=seed, utility=utility,
        previous=previous, motion=motion, truth=truth, planner=planner, allow_stay=allow_stay,
    )
    _refuse_unread(planner if previous is None else previous.planner, params, given)
    settings = _settings(cell_km=cell_km, speed_kmh=speed_kmh, max_turn_deg=max_turn_deg,
                         turn_choices=turn_choices, margin_km=margin_km, horizon=horizon,
                         budget=budget, pd=pd, pf=pf, min_separation_km=min_separation_km,
                         motion=motion, utility=utility, planner=planner,
                         allow_stay=allow_stay)
    n = xy.shape[0]
    c = prob.shape[0]
    pd_a = np.broadcast_to(np.asarray(pd, dtype=float), (c,))
    pf_a = np.broadcast_to(np.asarray(pf, dtype=float), (c,))
    carries = np.ones((n, len(CLASSES)), dtype=bool)
    if c < len(CLASSES):  # a single map: layer 0, with an empty layer no UAV senses
        pad = len(CLASSES) - c
        prob = np.concatenate([prob, np.zeros((pad,) + prob.shape[1:])])
        pd_a = np.concatenate([pd_a, np.full(pad, pd_a[0])])
        pf_a = np.concatenate([pf_a, np.full(pad, pf_a[0])])
        carries[:, c:] = False
        for name, arr in (("regions", regions), ("search_mask", search_mask)):
            if arr is not None and np.ndim(arr) == 2:
                raise ValueError(f"{name} must be [C, nx, ny] like prob_map's layers")
        if regions is not None:
            regions = np.concatenate(
                [np.asarray(regions), np.zeros((pad,) + prob.shape[1:], np.int8)]
            )
        if search_mask is not None:
            search_mask = np.concatenate(
                [np.asarray(search_mask, bool), np.ones((pad,) + prob.shape[1:], bool)]
            )
    if previous is not None:
        pl = previous.planner
        model = pl.model
        settings = previous.settings
    else:
        model = build_model(
            prob.shape[1],
            prob.shape[2],
            n,
            cell_km=cell_km,
            speed_kmh=speed_kmh,
            max_turn_deg=max_turn_deg,
            turn_choices=turn_choices,
            margin_km=margin_km,
            pd=pd_a,
            pf=pf_a,
            carries=carries,
            min_separation_km=min_separation_km,
            motion=motion,
            allow_stay=bool(allow_stay),
        )
        planning = PlanningSpec(horizon=horizon, budget=budget, utility=util)
        cls = get_planner_class(planner)
        _warn_cold_start(cls)
        pl = cls(model, params, planning, np.random.default_rng(seed))
        pl.reset()
    if model.grid:
        hd = np.asarray(kin.grid_direction(hd, model.motion) * (2 * math.pi / _dirs(model)),
                        dtype=float)
    obs = build_observation(
        model, prob, xy, hd, search_mask=search_mask, regions=regions, threats=threats,
        truth=_truth(truth) if truth is not None else None,
    )
    if pl.needs_truth and obs.truth is None:
        raise ValueError(
            f"planner {pl.name!r} needs ground truth: pass truth=[[x, y], ...] (the true target "
            "positions km) to draw the bound on your map"
        )
    dec = pl.plan(obs)
    acts = np.asarray(dec.actions)
    turn = model.turns[acts]
    if model.grid:
        nxy, nh = kin.grid_step(xy, hd, acts, model.step_km, model.motion, model.allow_stay)
    else:
        nxy, nh = kin.step_pose(xy, hd, turn, model.step_km)
    plan_acts = np.asarray(dec.extras.get("plan", acts[:, None]))
    paths = (
        dec.paths if dec.paths is not None else np.concatenate([xy[:, None], nxy[:, None]], axis=1)
    )
    moves = None
    if model.grid:
        hh = np.concatenate([hd[:, None], np.cumsum(model.turns[plan_acts], axis=1)[:, :-1]
                             + hd[:, None]], axis=1)
        plan_acts = kin.grid_absolute(plan_acts, hh, model.motion, model.allow_stay)
        acts = kin.grid_absolute(acts, hd, model.motion, model.allow_stay)
        moves = kin.grid_offsets(model.motion, model.allow_stay)
    return PlanResult(
        actions=acts,
        turn_rad=turn,
        next_xy=nxy,
        next_heading_rad=np.asarray(nh),
        plan=plan_acts,
        paths=paths,
        utility=dec.utility,
        evaluations=dec.evaluations,
        convergence=dec.convergence,
        turns=model.turns.copy(),
        planner=pl,
        moves=moves,
        settings=settings,
        arguments=args,
    )


PLAN_ARGUMENTS = ("horizon", "budget", "pd", "pf", "min_separation_km", "threats", "regions",
                  "search_mask", "truth", "utility", "seed")
"""The :func:`plan` arguments a planner may not read (the motion arguments, ``params`` and
``previous`` apply to every planner)."""

_TRUTH = ("truth is the oracle bounds' input (planner='oracle' or 'oracle-detect'); {name!r} "
          "never sees ground truth")


def plan_arguments(planner: str, params: Mapping[str, Any] | None = None) -> tuple[str, ...]:
    """The arguments of :func:`plan` among :data:`PLAN_ARGUMENTS` that ``planner`` (with these
    ``params``) reads; :func:`plan` refuses the others.  For a loop over planners:
    ``plan(..., **{k: v for k, v in kw.items() if k in plan_arguments(name)})``."""
    cls = get_planner_class(planner)
    unread = _unread(cls, params)
    return tuple(k for k in PLAN_ARGUMENTS if k not in unread)


def _unread(cls: type[Planner], params: Any) -> dict[str, str]:
    out = dict(cls.unread_arguments(cls.parse_params(params)))
    if not cls.needs_truth:
        out.setdefault("truth", _TRUTH.format(name=cls.name))
    return out


def _refuse_unread(planner: Any, params: Any, given: set[str]) -> None:
    """A ValueError for the first argument in ``given`` the planner does not read."""
    if isinstance(planner, Planner):
        cls, params = type(planner), planner.params
    else:
        cls = get_planner_class(planner)
    unread = _unread(cls, params)
    for k in PLAN_ARGUMENTS:
        if k in given and k in unread:
            raise ValueError(f"{k} does not apply to planner {cls.name!r}: {unread[k]} "
                             f"(drop {k}; plan_arguments({cls.name!r}) lists what it reads)")


def _dirs(model: SearchModel) -> int:
    return kin.GRID_DIRECTIONS[model.motion]


def _truth(truth: Any) -> Truth:
    t = np.asarray(truth, dtype=float)
    if t.ndim == 1:
        t = t[None]
    cls = t[:, 2].astype(np.int64) if t.shape[1] == 3 else np.zeros(len(t), dtype=np.int64)
    none = np.zeros(len(t), bool)
    return Truth(target_xy=t[:, :2].copy(), target_class=cls, found=none, detected=none.copy())


_WARNED: set[str] = set()


class CompileWarning(UserWarning):
    """The first call of a planner in a fresh install compiles its kernels."""


def _warn_cold_start(cls: type[Planner]) -> None:
    """Warn once per planner when its compiled kernels are not cached on disk yet.

    numba writes the machine code of every ``cache=True`` kernel next to its module
    (``__pycache__/*.nbi`` / ``*.nbc``); a later process loads it in about a second.  With no
    index file for the planner's module the first call compiles, which takes tens of seconds.
    """
    import importlib
    from pathlib import Path

    if cls.name in _WARNED:
        return
    _WARNED.add(cls.name)
    mod = importlib.import_module(cls.__module__)
    f = getattr(mod, "__file__", None)
    if not f:
        return
    pairs = [(Path(kin.__file__).parent, "utility"), (Path(kin.__file__).parent, "paths")]
    if "@njit" in Path(f).read_text(encoding="utf-8"):
        pairs.append((Path(f).parent, Path(f).stem))
    from numba.core import config as nb_config

    cache_dir = getattr(nb_config, "CACHE_DIR", "")
    if cache_dir:  # NUMBA_CACHE_DIR: numba mirrors the source tree under it
        have = all(any(Path(cache_dir).rglob(f"{s}.*.nbi")) for _, s in pairs)
    else:
        have = all(any((d / "__pycache__").glob(f"{s}.*.nbi")) for d, s in pairs)
    if not have:
        import warnings

        warnings.warn(
            f"swarmsearch: the first {cls.name!r} plan compiles its kernels (numba), about a "
            "minute of CPU (longer on a busy machine); they are cached on disk, so later "
            "calls and later processes start in about a second (docs/api.md, 'Cold start')",
            CompileWarning,
            stacklevel=3,
        )
