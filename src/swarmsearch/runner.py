"""Run a planner through a simulator episode and collect the results.

This is the glue between the core (:class:`~swarmsearch.core.sim.Simulator`) and the planners;
the CLI, sweeps and the RL adapter all call :func:`run_episode` or step a Simulator themselves.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from numba.core import event as nb_event

from . import __version__
from . import rng as rngmod
from .config import CLASSES, Scenario
from .core.model import SearchModel
from .core.npsum import np_sum_nb
from .core.sim import Simulator
from .planners import Decision, Planner, make_planner, resolve


@dataclass
class EpisodeResult:
    """One finished episode: the simulator (with its recorder) and per-decision records."""

    sim: Simulator
    planner: str
    plan_ms: np.ndarray
    evaluations: np.ndarray
    utility: np.ndarray
    convergence: list[np.ndarray] = field(default_factory=list)
    paths: list[np.ndarray | None] = field(default_factory=list)
    log_score: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """[T] per step, the mean log score of the true targets' cells under the map after the step
    (:func:`belief_log_score`)."""
    log_score_empty: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """[T] per step, the mean of log(1 - p) over the map's cells that hold no target."""
    compile_ms: np.ndarray | None = None
    """[T] ms of each decision's ``plan_ms`` spent compiling numba kernels or loading them from
    the disk cache (:func:`kernel_time`): tens of seconds on the first decision of a fresh
    install, about a second from the cache, then 0.  ``plan_ms - compile_ms`` is planning."""

    def summary(self) -> dict[str, Any]:
        return episode_summary(self)


LOG_SCORE_FLOOR = 1e-6
"""The floor of the calibration log score: a probability below it scores log(1e-6) = -13.8."""


def belief_log_score(tpm: np.ndarray, cells: np.ndarray, cls: np.ndarray,
                     floor: float = LOG_SCORE_FLOOR, backend: str = "numba"
                     ) -> tuple[float, float]:
    """The belief's calibration against the truth (docs/model.md, "Calibration").

    Args:
        tpm: [C, nx, ny] the map.  cells: [K, 2] each true target's cell.  cls: [K] its class.
        backend: ``numba`` (one compiled pass, :func:`log_score_nb`, the runner's every step)
            or ``numpy`` (the reference it is tested against: the same logs, added in the same
            order).

    Returns:
        (targets, empty): the mean over the K true targets of log max(p[cls_k, cell_k], floor)
        (0 is perfect; a map sure that a target is elsewhere scores about log(floor)), and the
        mean over the (class, cell) pairs that hold no target of log max(1 - p, floor) (0 when
        the map puts nothing where nothing is).  NaN for an empty term.
    """
    p = np.asarray(tpm, dtype=float)
    if backend == "numba":
        return log_score_nb(np.ascontiguousarray(p), np.asarray(cells, dtype=np.int64),
                            np.asarray(cls, dtype=np.int64), float(floor))
    k = len(cls)
    if k:
        hit = p[np.asarray(cls, dtype=np.int64), cells[:, 0], cells[:, 1]]
        targets = float(np.log(np.maximum(hit, floor)).mean())
    else:
        targets = float("nan")
    occ = np.zeros(p.shape, dtype=bool)
    if k:
        occ[np.asarray(cls, dtype=np.int64), cells[:, 0], cells[:, 1]] = True
    n_empty = int(p.size - occ.sum())
    if n_empty:
        miss = np.log(np.maximum(1.0 - p, floor))
        empty = float((miss.sum() - miss[occ].sum()) / n_empty)
    else:
        empty = float("nan")
    return targets, empty


@njit(cache=True)
def log_score_nb(p, cells, cls, floor):
    """:func:`belief_log_score` in one compiled pass: the same logs of the same floored values,
    each mean added in NumPy's pairwise order (:func:`~swarmsearch.core.npsum.np_sum_nb`) and
    divided by its count, the occupied (class, cell) pairs taken out in the map's order."""
    k = cls.shape[0]
    nx, ny = p.shape[1], p.shape[2]
    targets = np.nan
    occ = np.zeros(p.size, dtype=np.bool_)
    n_occ = 0  # distinct occupied (class, cell) pairs
    if k:
        t = np.empty(k)
        for j in range(k):
            v = p[cls[j], cells[j, 0], cells[j, 1]]
            t[j] = math.log(floor if v < floor else v)
            z = (cls[j] * nx + cells[j, 0]) * ny + cells[j, 1]
            if not occ[z]:
                occ[z] = True
                n_occ += 1
        targets = np_sum_nb(t) / k
    flat = p.ravel()
    miss = np.empty(p.size)
    sel = np.empty(n_occ)  # the occupied pairs' terms, in the map's order
    w = 0
    for z in range(p.size):
        q = 1.0 - flat[z]
        miss[z] = math.log(floor if q < floor else q)
        if occ[z]:
            sel[w] = miss[z]
            w += 1
    n_empty = p.size - n_occ
    empty = np.nan
    if n_empty:
        empty = (np_sum_nb(miss) - np_sum_nb(sel)) / n_empty
    return targets, empty


def planner_rng(scenario: Scenario, seed: int, episode: int, planner: str) -> np.random.Generator:
    return rngmod.stream(seed, scenario.world_key(), episode, "planner", rngmod.name_key(planner))


def build_planner(
    scenario: Scenario,
    planner: str,
    seed: int,
    episode: int = 0,
    overrides: Mapping[str, Any] | None = None,
    sim: Simulator | None = None,
) -> Planner:
    """Build a planner for one episode; ``planner`` is a name or a ``module:Class`` spec, and
    its random stream is keyed by the registered name, so a spec and the same class installed
    as a plugin fly the same episode."""
    name = resolve(planner)
    model = sim.model if sim is not None else SearchModel.from_scenario(scenario)
    p = make_planner(name, scenario, model, planner_rng(scenario, seed, episode, name), overrides)
    p.reset()
    return p


class _KernelTimer(nb_event.Listener):
    """Milliseconds spent holding numba's compiler lock (compiling or loading cached kernels)."""

    def __init__(self) -> None:
        self.ms = 0.0
        self._depth = 0
        self._t0 = 0.0

    def on_start(self, event: Any) -> None:
        if self._depth == 0:
            self._t0 = time.perf_counter()
        self._depth += 1

    def on_end(self, event: Any) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.ms += (time.perf_counter() - self._t0) * 1e3


@contextmanager
def kernel_time() -> Iterator[_KernelTimer]:
    """Measure the time the enclosed code spends compiling numba kernels (or loading them from the
    disk cache): numba's ``numba:compiler_lock`` events, which bracket both.  Only observes: what
    the code computes is unchanged."""
    timer = _KernelTimer()
    with nb_event.install_listener("numba:compiler_lock", timer):
        yield timer


def warm_kernels(scenario: Scenario, planner: str | None = None, seed: int = 0) -> None:
    """Compile (or load from numba's disk cache) the kernels an episode of ``scenario`` needs
    first, without flying it: with ``planner`` None the simulator's step and the belief's score;
    else one decision of ``planner`` (episode 0 of root seed ``seed``), not flown.

    Changes nothing but this process's compiled kernels and the disk cache, so what any
    episode computes afterwards is the same.  A sweep's workers warm different parts at once
    (:func:`~swarmsearch.experiments.sweep.warm_payloads`), so that on an empty cache
    each kernel is compiled by one of them and loaded by the others.
    """
    sim = Simulator(scenario, seed, 0, record=False, steps=2)
    if planner is None:
        sim.step(np.full(sim.model.n_uavs, sim.model.straight_action, dtype=np.int64))
        belief_log_score(sim.tpm, sim.targets_cells(), sim.targets.cls)
        return
    pl = build_planner(scenario, planner, seed, 0, None, sim)
    fleet = own_planners(sim, pl)
    if fleet:
        decide_own(sim, fleet, 0)
    else:
        pl.plan(sim.observe(with_truth=pl.needs_truth))


def run_episode(
    scenario: Scenario,
    planner: str | Planner,
    seed: int = 0,
    episode: int = 0,
    *,
    steps: int | None = None,
    record: bool = True,
    overrides: Mapping[str, Any] | None = None,
    on_step: Callable[[int], None] | None = None,
    backend: str = "numba",
) -> EpisodeResult:
    """Fly one episode: at each step the planner plans from the observation, the simulator steps.

    Args:
        scenario: validated scenario.  planner: registered name, ``module:Class`` /
            ``path.py:Class`` spec, or a built planner.
        seed, episode: identify every random stream (common random numbers across planners).
        steps: override the episode length.  record: keep the full flight recorder.
        overrides: planner parameters over the scenario's ``[planners.<name>]`` table.
        on_step: called with the step number after each step (progress bars).
        backend: the simulator's step, ``numba`` (compiled) or ``numpy`` (the reference).
    """
    sim = Simulator(scenario, seed, episode, record=record, steps=steps, backend=backend)
    if isinstance(planner, str):
        pl = build_planner(scenario, planner, seed, episode, overrides, sim)
    else:
        pl = planner
        pl.reset()
    n = sim.steps
    plan_ms = np.zeros(n)
    compile_ms = np.zeros(n)
    evals = np.zeros(n, dtype=np.int64)
    util = np.full(n, np.nan)
    conv: list[np.ndarray] = []
    paths: list[np.ndarray | None] = []
    score = np.full(n, np.nan)
    score_empty = np.full(n, np.nan)
    fleet = own_planners(sim, pl)
    dec: Decision
    with kernel_time() as kt:  # one listener for the episode; each decision reads its share
        for t in range(n):
            if fleet:  # own beliefs: each UAV plans on its own map
                dec = decide_own(sim, fleet, t)
                compile_ms[t] = dec.extras["compile_ms"]
            else:
                obs = sim.observe(with_truth=pl.needs_truth)
                before = kt.ms
                dec = pl.plan(obs)
                compile_ms[t] = min(kt.ms - before, dec.plan_ms)
            _after_decision(sim, dec, t, plan_ms, evals, util, conv, paths, score, score_empty,
                            record)
            if on_step is not None:
                on_step(t + 1)
    return EpisodeResult(sim, pl.name, plan_ms, evals, util, conv, paths, log_score=score,
                         log_score_empty=score_empty, compile_ms=compile_ms)


def _after_decision(sim: Simulator, dec: Decision, t: int, plan_ms: np.ndarray,
                    evals: np.ndarray, util: np.ndarray, conv: list[np.ndarray],
                    paths: list[np.ndarray | None], score: np.ndarray, score_empty: np.ndarray,
                    record: bool) -> None:
    """Note decision ``t`` in the episode's series, fly it, and score the belief after it."""
    plan_ms[t] = dec.plan_ms
    evals[t] = dec.evaluations
    if dec.utility is not None:
        util[t] = dec.utility
    if dec.convergence is not None:
        conv.append(np.asarray(dec.convergence, dtype=float))
    if record:
        paths.append(dec.paths)
    sim.step(dec.actions)
    score[t], score_empty[t] = belief_log_score(sim.tpm, sim.targets_cells(), sim.targets.cls)


def own_planners(sim: Simulator, planner: Planner) -> list[Planner]:
    """Under own beliefs (``[comms] belief = "own"``) one copy of the planner per UAV, each in
    the state of ``planner`` (the same parameters and the same random stream): a UAV plans the
    fleet on its own map and flies its own part, so UAVs that believe the same plan the same
    (docs/model.md, "Communication").  Empty under the shared belief."""
    if sim.own is None:
        return []
    return [planner] + [copy.deepcopy(planner) for _ in range(sim.model.n_uavs - 1)]


def decide_own(sim: Simulator, fleet: list[Planner], t: int) -> Decision:
    """Each live UAV's planner on that UAV's observation (its own map, the others as it last
    heard them, :meth:`Simulator.observe`); the fleet's actions are each UAV's own, and so are
    the paths (each UAV's plan for itself), which its next messages carry.

    ``plan_ms`` and ``compile_ms`` (in ``extras``) sum over the UAVs (the fleet's computing per
    step), ``evaluations`` is the most any UAV spent, ``utility`` and ``convergence`` those of the
    first live UAV."""
    n = sim.model.n_uavs
    acts = np.zeros(n, dtype=np.int64)
    own_paths: list[np.ndarray | None] = [None] * n
    ms = comp = 0.0
    evals = 0
    util: float | None = None
    conv = None
    first = True
    for u in range(n):
        if not sim.uav_alive[u]:
            continue
        pl = fleet[u]
        obs = sim.observe(with_truth=pl.needs_truth, uav=u)
        with kernel_time() as kt:
            dec = pl.plan(obs)
        acts[u] = dec.actions[u]
        ms += dec.plan_ms
        comp += min(kt.ms, dec.plan_ms)
        evals = max(evals, int(dec.evaluations))
        if first:
            util, conv, first = dec.utility, dec.convergence, False
        if dec.paths is not None:
            own_paths[u] = np.asarray(dec.paths[u], dtype=float).copy()
    assert sim.own is not None
    sim.own.note_plans(t, own_paths)
    stacked = None
    if all(p is not None for p in own_paths):
        stacked = np.stack([p for p in own_paths if p is not None])
    return Decision(acts, paths=stacked, convergence=conv, evaluations=evals, utility=util,
                    plan_ms=ms, extras={"compile_ms": comp})


def episode_summary(res: EpisodeResult) -> dict[str, Any]:
    """The ``summary.json`` of an episode (see docs/cli.md)."""
    sim = res.sim
    sc = sim.scenario
    first = [int(s) if s >= 0 else None for s in sim.first_found]
    fit = res.utility[np.isfinite(res.utility)]
    return {
        "scenario": sc.name,
        "planner": res.planner,
        "seed": sim.seed,
        "episode": sim.episode,
        "steps": sim.steps,
        "n_targets": int(len(sim.first_found)),
        "target_class": [CLASSES[c] for c in sim.targets.cls],
        "found_by_step": sim.found_series.tolist(),
        "first_found_step": first,
        "detected_by_step": sim.detected_series.tolist(),
        "first_detected_step": [int(s) if s >= 0 else None for s in sim.first_detected],
        "all_found_step": (
            max(s for s in first if s is not None) if all(s is not None for s in first) else None
        ),
        "false_contacts": int(sim.false_contacts),
        "duplicate_contacts": int(sim.duplicate_contacts),
        "contacts": [
            {
                "class": CLASSES[c.cls],
                "cell": list(c.cell),
                "xy_km": list(c.xy),
                "step": c.step,
                "p": c.p,
                "kind": c.kind,
                "target": c.target if c.target >= 0 else None,
            }
            for c in sim.contacts
        ],
        "rule_events": sim.rule_events,
        "uav_path_km": sim.path_km.tolist(),
        "min_separation_km": (None if not np.isfinite(sim.min_separation) else sim.min_separation),
        "separation_violations": int(sim.separation_violations),
        "comm_violations": int(sim.comm_violations),
        "airspace_violations": int(sim.airspace_violations),
        "uavs_lost": int(sim.uavs_lost),
        "steps_in_threat": int(sim.steps_in_threat),
        "budget": int(sc.planning.budget),
        "horizon": int(sc.planning.horizon),
        "evaluations_max": int(res.evaluations.max()) if len(res.evaluations) else 0,
        "fitness": (float(fit.mean()) if fit.size else None),
        "plan_ms": float(np.median(res.plan_ms)) if len(res.plan_ms) else 0.0,
        "compile_ms": float(res.compile_ms.sum()) if res.compile_ms is not None else 0.0,
        "dt_s": sim.model.dt_s,
        "prediction": sc.tpm.prediction,
        "update": sc.tpm.update,
        "rules": bool(sc.association.enabled),
        "comms": sim.own.summary(sim.steps) if sim.own is not None else {"belief": "shared"},
        "params": sc.to_dict(),
        "version": __version__,
    }
