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
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from .config import CLASSES, MAX_KM, MAX_UAVS, PlanningSpec, UtilitySpec, validation_problems
from .core import kinematics as kin
from .core.model import SearchModel
from .core.state import Observation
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
        a = np.asarray(v, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric array data, got {type(v).__name__}") from None
    if dtype is float and not np.isfinite(a).all():
        raise ValueError(f"{name} must hold finite numbers (no NaN or infinity)")
    return a


def _check_plan_args(
    prob_map: Any, uav_xy: Any, uav_heading_deg: Any, *, cell_km: Any, speed_kmh: Any,
    max_turn_deg: Any, turn_choices: Any, margin_km: Any, horizon: Any, budget: Any, pd: Any,
    pf: Any, min_separation_km: Any, threats: Any, regions: Any, search_mask: Any, seed: Any,
    utility: Any, previous: Any,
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
    hd = _array("uav_heading_deg", uav_heading_deg).reshape(-1)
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
    for name, v in (("pd", pd), ("pf", pf)):
        a = _array(name, v).reshape(-1)
        if a.shape[0] not in (1, c):
            give = "1" if c == 1 else f"1 or {c}"
            raise ValueError(f"{name} has {a.shape[0]} values for {c} map layer(s) (give {give})")
    w, h = nx * cell, ny * cell
    off = ~((xy[:, 0] >= -margin) & (xy[:, 0] <= w + margin)
            & (xy[:, 1] >= -margin) & (xy[:, 1] <= h + margin))
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"uav_xy[{i}] = {xy[i].tolist()} km is outside the airspace [{-margin:g}, "
            f"{w + margin:g}] x [{-margin:g}, {h + margin:g}] km (the map of {nx} x {ny} cells "
            f"of cell_km = {cell:g} plus margin_km)"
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
        p, v, m = validation_problems(exc, prefix="utility.")[0]
        raise ValueError(f"{p}: {m} (got {v!r})") from None
    except TypeError:
        raise ValueError(
            f"utility must be a mapping of UtilitySpec fields, got {utility!r}"
        ) from None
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
    return prob, xy, np.radians(hd), util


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
    pd: Sequence[float] = (0.89,),
    pf: Sequence[float] = (0.05,),
    carries: np.ndarray | None = None,
    min_separation_km: float = 0.05,
    comm_range_km: float = math.inf,
    footprint: str = "cell",
    swath_km: float | None = None,
    tau_hp: float = 1.0,
    tau_lp: float = 0.5,
) -> SearchModel:
    """A :class:`SearchModel` from plain numbers (one sensor class per entry of ``pd``).

    A step moves the fastest UAV one cell (dt = cell / v_max), as in a scenario.
    """
    speeds = np.broadcast_to(np.asarray(speed_kmh, dtype=float), (n_uavs,)).copy()
    if not (speeds > 0).all():
        raise ValueError(f"speed_kmh must be > 0, got {speeds.tolist()}")
    if turn_choices < 2:
        raise ValueError(f"turn_choices must be >= 2, got {turn_choices}")
    pd_a = np.asarray(pd, dtype=float)
    pf_a = np.asarray(pf, dtype=float)
    if pd_a.shape != pf_a.shape or not ((0 < pf_a) & (pf_a < pd_a) & (pd_a < 1)).all():
        raise ValueError(
            f"need 0 < pf < pd < 1 per class, got pd={pd_a.tolist()} pf={pf_a.tolist()}"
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
) -> Observation:
    """An :class:`Observation` from arrays (headings in radians)."""
    xy = np.asarray(uav_xy, dtype=float).reshape(model.n_uavs, 2)
    hd = np.asarray(uav_heading, dtype=float).reshape(model.n_uavs)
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
        feasible=kin.feasible_mask(
            xy, hd, model.step_km, model.turns, model.max_turn_rad, model.airspace
        ),
        threats=np.zeros((0, 3)) if threats is None else np.asarray(threats, float).reshape(-1, 3),
    )


@dataclass
class PlanResult:
    """The answer of :func:`plan`.

    Attributes:
        actions: [N] indices into ``turns`` for the next step.  turn_rad: [N] those heading changes.
        next_xy: [N, 2] km and next_heading_rad: [N] after the next step.
        plan: [N, H] the whole planned action sequences.  paths: [N, H+1, 2] planned positions
            (index 0 the current one).  utility: mean normalised utility of the plan (eq 21).
        evaluations: utility evaluations spent.  convergence: best utility per iteration.
        turns: [K] the discrete heading changes.  planner: the planner, for ``previous=``.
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


def plan(
    prob_map: np.ndarray,
    uav_xy: Sequence[Sequence[float]] | np.ndarray,
    uav_heading_deg: Sequence[float] | np.ndarray,
    planner: str = "ri-mac",
    *,
    cell_km: float = 0.5,
    speed_kmh: float | Sequence[float] = 100.0,
    max_turn_deg: float = 45.0,
    turn_choices: int = 3,
    margin_km: float = 1.0,
    horizon: int = 6,
    budget: int = 600,
    pd: float | Sequence[float] = 0.89,
    pf: float | Sequence[float] = 0.05,
    min_separation_km: float = 0.05,
    threats: np.ndarray | None = None,
    regions: np.ndarray | None = None,
    search_mask: np.ndarray | None = None,
    params: Mapping[str, Any] | None = None,
    utility: Mapping[str, Any] | None = None,
    seed: int = 0,
    previous: PlanResult | None = None,
) -> PlanResult:
    """Plan the next moves of a UAV team on a probability map.

    Args:
        prob_map: [nx, ny] probability that a cell holds a target, or a stack [C, nx, ny] of
            class layers (every UAV carries a sensor for every layer).  Cell (m, n) covers
            x in [m·cell, (m+1)·cell), y in [n·cell, (n+1)·cell), km.
        uav_xy: [N, 2] positions km.  uav_heading_deg: [N] headings, degrees counter-clockwise
            from +x (east).
        planner: a registered planner name (``ri-mac``, ``mac``, ``abc``, ``pso``, ``greedy``...).
        cell_km, speed_kmh, max_turn_deg, turn_choices, margin_km: motion limits: one step flies
            one cell at the top speed after a heading change among ``turn_choices`` evenly spaced
            values in [-max_turn, +max_turn]; UAVs stay within ``margin_km`` of the map.
        horizon, budget: planning horizon H (steps) and utility evaluations per decision.
        pd, pf: detection and false-alarm probability (one value, or one per layer).
        threats: [M, 3] (x, y, safe radius km) threat disks (eq 20).
        regions: [C, nx, ny] int rule regions (1 hp, 2 lp) for the rule terms of eq 17.
        search_mask: [C, nx, ny] bool, False on cells whose targets are already accounted for.
        params: the planner's parameters (its ``[planners.<name>]`` table).
        utility: the utility's parameters (``[planning.utility]``, see UtilitySpec).
        seed: seeds the planner's random generator.
        previous: the result of the previous call, to continue with the same planner.

    Returns:
        :class:`PlanResult` with the next actions and the planned paths.

    Raises:
        ValueError: malformed inputs (the message names the argument).
    """
    prob, xy, hd, util = _check_plan_args(
        prob_map, uav_xy, uav_heading_deg, cell_km=cell_km, speed_kmh=speed_kmh,
        max_turn_deg=max_turn_deg, turn_choices=turn_choices, margin_km=margin_km,
        horizon=horizon, budget=budget, pd=pd, pf=pf, min_separation_km=min_separation_km,
        threats=threats, regions=regions, search_mask=search_mask, seed=seed, utility=utility,
        previous=previous,
    )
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
        )
        planning = PlanningSpec(horizon=horizon, budget=budget, utility=util)
        pl = get_planner_class(planner)(model, params, planning, np.random.default_rng(seed))
        pl.reset()
    if pl.needs_truth:
        raise ValueError(f"planner {pl.name!r} needs ground truth; it cannot plan on a map alone")
    obs = build_observation(
        model, prob, xy, hd, search_mask=search_mask, regions=regions, threats=threats
    )
    dec = pl.plan(obs)
    acts = np.asarray(dec.actions)
    turn = model.turns[acts]
    nxy, nh = kin.step_pose(xy, hd, turn, model.step_km)
    plan_acts = dec.extras.get("plan", acts[:, None])
    paths = (
        dec.paths if dec.paths is not None else np.concatenate([xy[:, None], nxy[:, None]], axis=1)
    )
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
    )
