"""The step loop: move -> predict -> sense -> Bayes -> declare -> rules -> threats -> record.

:class:`Simulator` owns one episode's state and its random streams.  It does not plan: each
:meth:`Simulator.step` takes the fleet's actions (indices into ``model.turns``) from whatever
drives it (a planner through :mod:`swarmsearch.runner`, or an RL policy through
:mod:`swarmsearch.env`), so nothing is simulated twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import rng as rngmod
from ..config import CLASSES, Scenario
from . import kinematics as kin
from . import step_nb as nb
from .comms import OwnBeliefs
from .model import SearchModel
from .rules import Contact, apply_rule, merge_codes, rule_regions, select_rules
from .sensing import bayes_update_sparse, draw_readings, footprints, likelihood_powers
from .state import Observation, Truth, readonly
from .targets import init_targets, member_cells, move_targets, occupancy
from .tpm import (
    build_prior,
    diffusion_rate,
    heading_courant,
    heading_substeps,
    predict_diffusion,
    predict_headings,
    predict_paper,
)

BACKENDS = ("numba", "numpy")
"""``numba``: the compiled step (:mod:`swarmsearch.core.step_nb`), one call per step.
``numpy``: the NumPy reference step it is tested equal to."""


def _counter(index: int, doc: str) -> property:
    def get(self: Simulator) -> int:
        return int(self._cnt[index])

    def put(self: Simulator, value: int) -> None:
        self._cnt[index] = value

    return property(get, put, doc=doc)


@dataclass
class StepInfo:
    """What one step produced."""

    new_contacts: list[Contact] = field(default_factory=list)
    rule: int = -1
    """The last (highest-priority) rule fired this step, -1 if none."""
    rules: list[int] = field(default_factory=list)
    """Every rule fired this step, in the order applied."""
    rule_update: bool = False
    lost: list[int] = field(default_factory=list)


_WORLD_KEYS: dict[int, tuple[Scenario, int]] = {}


def _world_key(sc: Scenario) -> int:
    """``sc.world_key()``, kept per scenario object (a frozen model: the key cannot change;
    hashing its JSON is a tenth of a new episode's simulator)."""
    got = _WORLD_KEYS.get(id(sc))
    if got is not None and got[0] is sc:
        return got[1]
    if len(_WORLD_KEYS) >= 64:
        _WORLD_KEYS.clear()
    key = _WORLD_KEYS[id(sc)] = (sc, sc.world_key())  # holding sc keeps its id from reuse
    return key[1]


class Simulator:
    """One episode of a scenario.

    Args:
        scenario: a validated scenario.
        seed: the root seed; with ``episode`` it identifies every random stream (see
            :mod:`swarmsearch.rng`).
        episode: the episode index under that seed.
        record: keep the full flight recorder (TPM every step etc.); off for fast sweeps.
        steps: override the scenario's episode length.
        backend: ``numba`` (the compiled step, default) or ``numpy`` (the reference step);
            both give the same episode (tests/test_step_kernel.py).
    """

    t = _counter(nb.C_T, "steps done")
    false_contacts = _counter(nb.C_FALSE, "declared contacts with no target within one cell")
    duplicate_contacts = _counter(nb.C_DUP, "declared contacts of an already found target")
    steps_in_threat = _counter(nb.C_INTHREAT, "UAV-steps inside a threat disk (eq 20)")
    uavs_lost = _counter(nb.C_LOST, "UAVs lost to threats")
    separation_violations = _counter(nb.C_SEP, "UAV pair-steps closer than the separation b")
    comm_violations = _counter(nb.C_COMM, "UAV pair-steps beyond the communication range")
    airspace_violations = _counter(nb.C_AIR, "UAV-steps that ended outside the airspace")

    @property
    def min_separation(self) -> float:
        """Closest distance between two live UAVs so far (inf with fewer than two)."""
        return float(self._min_sep[0])

    @min_separation.setter
    def min_separation(self, value: float) -> None:
        self._min_sep[0] = value

    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        episode: int = 0,
        *,
        record: bool = True,
        steps: int | None = None,
        backend: str = "numba",
    ):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)} (got {backend!r})")
        self.backend = backend
        self._cnt = np.zeros(len(nb.CNT), dtype=np.int64)
        self._min_sep = np.full(1, np.inf)
        self.scenario = scenario
        self.model = SearchModel.from_scenario(scenario)
        self.seed, self.episode = int(seed), int(episode)
        self.steps = int(steps if steps is not None else scenario.steps)
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1 (got {self.steps})")
        self.record = record
        key = _world_key(scenario)
        self._rng_targets = rngmod.stream(seed, key, episode, "targets")
        self._rng_prior = rngmod.stream(seed, key, episode, "prior")
        # readings: counter-based uniforms keyed by (episode, step, UAV, class, cell)
        self._sensor_key = rngmod.counter_key(seed, key, episode, "sensor")
        self._rng_threat = rngmod.stream(seed, key, episode, "threat")
        # the threat stream's draws, n per step in order (as drawn step by step before)
        self._threat_u = self._rng_threat.random((self.steps, len(scenario.uavs)))
        m = self.model
        sc = scenario
        self.targets = init_targets(sc, self._rng_targets)
        surface_ref = self.targets.lead_surface_xy()
        self.prior, self.reports = build_prior(sc, m, surface_ref, self._rng_prior)
        self.tpm = self.prior.copy()
        self.uav_xy = np.array([u.start_km for u in sc.uavs], dtype=float)
        self.uav_heading = np.asarray(
            kin.wrap_angle(np.radians([u.heading_deg for u in sc.uavs])), dtype=float
        )
        self.uav_alive = np.ones(m.n_uavs, dtype=bool)
        c = m.n_classes
        self.search_mask = np.ones((c, m.nx, m.ny), dtype=bool)
        self.regions = np.zeros((c, m.nx, m.ny), dtype=np.int8)
        self.active_rule = -1
        self.contacts: list[Contact] = []
        self._feasible_at = -1
        self._feasible = np.zeros((0, 0), dtype=bool)
        self._handoff: list[tuple[int, int, int]] = []
        k = len(self.targets.cls)
        self.first_found = np.full(k, -1, dtype=np.int64)
        # first true detection: a detection reading of a target's class on the cell it is in
        # (the paper's likely count; a declared contact implies one, see _declare)
        self.first_detected = np.full(k, -1, dtype=np.int64)
        self.t = 0
        tp = sc.tpm
        speed = tp.diffusion_speed_kmh
        if speed is None:
            speed = max((f.speed_kmh for f in sc.formations), default=0.0)
        self._q = diffusion_rate(speed, m.dt_s, m.cell_km)
        self._exclusion = tp.exclusion_cells if tp.update == "exclusive" else 0
        if tp.prediction == "headings":  # the per-heading shares and their Courant numbers
            self._courant = heading_courant(speed, m.dt_s, m.cell_km, tp.heading_bins)
            dtype = np.float64 if tp.shares == "float64" else np.float32  # unset: float32
            self._layers = np.repeat(self.tpm[:, None] / tp.heading_bins, tp.heading_bins,
                                     axis=1).astype(dtype)
            # the compiled prediction's last sums (NaN: every cell is synced at the first step)
            self._usum = np.full(self.tpm.shape, np.nan, dtype=dtype)
        self._foot = m.footprint_cells
        # a cell is listed at most once per UAV footprint: at most N looks per cell and step
        self._powers = likelihood_powers(m.pd, m.pf, m.n_uavs)
        self.path_km = np.zeros(m.n_uavs)
        self._sensed_stale = False
        self.sensed_cells = np.full((m.n_uavs, self._foot, 2), -1, dtype=np.int64)
        self.found_series = np.zeros(self.steps + 1, dtype=np.int64)
        self.detected_series = np.zeros(self.steps + 1, dtype=np.int64)
        self.false_series = np.zeros(self.steps + 1, dtype=np.int64)
        self.rule_events: list[dict] = []
        self._update_separation()
        if backend == "numba":
            self._alloc_kernel()
        if record:
            self._alloc_recorder()
        self.own: OwnBeliefs | None = OwnBeliefs(self) if scenario.own_beliefs else None
        """``[comms] belief = "own"``: every UAV's map and what it heard (:mod:`.comms`);
        ``tpm``, ``search_mask`` and ``regions`` then show UAV 0's."""

    def _alloc_kernel(self) -> None:
        """The compiled step's pools (:func:`swarmsearch.core.step_nb.build_pools`): the state
        arrays become views of them, so the step changes them in place."""
        m, sc = self.model, self.scenario
        n, c, f, k = m.n_uavs, m.n_classes, self._foot, len(self.targets.cls)
        th = sc.threats
        x0, x1, y0, y1 = m.airspace
        headings = sc.tpm.prediction == "headings"
        cap = n * f * c
        parf = {
            "cell": m.cell_km, "width": m.width_km, "height": m.height_km,
            "x0": x0, "x1": x1, "y0": y0, "y1": y1, "dt_h": m.dt_s / 3600.0, "q": self._q,
            "tau1": sc.tpm.tau1, "thr": sc.tpm.confirm_threshold, "bg": sc.prior.background,
            "min_sep": m.min_separation_km, "comm": m.comm_range_km,
            "max_turn": m.max_turn_rad, "loss_prob": th.loss_prob,
            "threat_r": th.kappa * th.radius_km,
        }
        pari = {
            "nx": m.nx, "ny": m.ny, "paper_pred": int(sc.tpm.prediction == "paper"),
            "swath": int(m.footprint_kind == "swath"), "foot_r": m.footprint_radius,
            "foot_f": f, "threats_on": int(th.enabled),
            "grid": kin.GRID_DIRECTIONS.get(m.motion, 0), "stay": int(m.allow_stay),
            "excl": self._exclusion, "headings": int(headings),
            "hsub": heading_substeps(self._courant) if headings else 1,
            "n": n, "nact": m.n_actions, "ngroups": self.targets.ref_xy.shape[0], "ntargets": k,
            "cap": cap, "steps": self.steps, "npow": self._powers.shape[-1],
            "record": int(self.record), "physics_only": 0,
        }
        tg = self.targets
        feas = np.zeros((n, m.n_actions), dtype=bool)
        nb.feasible_nb(self.uav_xy, self.uav_heading, m.step_km, m.turns,
                       np.array([parf[x] for x in nb.PAR_F], dtype=float), feas,
                       pari["grid"], pari["stay"])
        fparts = {
            "parf": np.array([parf[x] for x in nb.PAR_F], dtype=float), "turns": m.turns,
            "step_km": m.step_km, "half_swath": np.asarray(m.swath_km, dtype=float) / 2.0,
            "powers": self._powers,
            "courant": self._courant if headings else np.zeros((0, 2)),
            "uav_xy": self.uav_xy, "uav_h": self.uav_heading, "path_km": self.path_km,
            "tgt_ref": tg.ref_xy, "tgt_vel": tg.vel, "tgt_off": tg.offset,
            "min_sep": self._min_sep, "new_p": np.zeros(cap), "threat_u": self._threat_u,
            "pred": np.zeros_like(self.tpm),
        }
        iparts = {
            "pari": np.array([pari[x] for x in nb.PAR_I], dtype=np.int64), "cnt": self._cnt,
            "key": self._sensor_key, "tgt_group": tg.group, "tgt_cls": tg.cls,
            "first_found": self.first_found, "first_detected": self.first_detected,
            "handoff": np.zeros((cap, 3), dtype=np.int64),
            "found_s": self.found_series, "det_s": self.detected_series,
            "false_s": self.false_series, "acts": np.zeros(n, dtype=np.int64),
            "cells": np.full((n, f, 2), -1, dtype=np.int64),
            "new_c": np.zeros((cap, 5), dtype=np.int64), "tcell": np.zeros((k, 2), dtype=np.int64),
            "det": np.zeros((c, m.nx * m.ny), dtype=np.int64),
            "miss": np.zeros((c, m.nx * m.ny), dtype=np.int64),
        }
        bparts = {
            "carries": m.carries, "threat_cls": np.array([x in th.classes for x in CLASSES]),
            "alive": self.uav_alive, "search_mask": self.search_mask, "feas": feas,
            "lost": np.zeros(n, dtype=bool), "reads": np.full((n, f, c), -1, dtype=np.int8),
        }
        self._fp, self._ip, self._bp, v, self._pool_kinds = nb.build_pools(fparts, iparts, bparts)
        self._bind_pools(v)
        if not headings:  # the kernel's unused shares arguments
            self._layers, self._usum = np.zeros((1, 1, 1, 1)), np.zeros((1, 1, 1))
        self._cap_new = cap
        self._threats = np.zeros((4 * cap, 3))
        self._feasible_at = self.t

    def _bind_pools(self, v: dict) -> None:
        """Point the state arrays at the pools' views ``v`` (the compiled step updates them)."""
        tg = self.targets
        self.uav_xy, self.uav_heading, self.path_km = v["uav_xy"], v["uav_h"], v["path_km"]
        tg.ref_xy, tg.vel, tg.offset = v["tgt_ref"], v["tgt_vel"], v["tgt_off"]
        tg.group, tg.cls = v["tgt_group"], v["tgt_cls"]
        self._min_sep, self._cnt = v["min_sep"], v["cnt"]
        self._pari, self._parf = v["pari"], v["parf"]
        self.first_found, self.first_detected = v["first_found"], v["first_detected"]
        self.found_series, self.detected_series = v["found_s"], v["det_s"]
        self.false_series = v["false_s"]
        self.uav_alive, self.search_mask, self._feasible = v["alive"], v["search_mask"], v["feas"]
        self._pred, self._acts, self._cells = v["pred"], v["acts"], v["cells"]
        self._reads = v["reads"]
        self._new_c, self._new_p, self._lost = v["new_c"], v["new_p"], v["lost"]

    def __setstate__(self, state: dict) -> None:
        # a pickle (or deepcopy) copies the views apart from their pools: point them back
        self.__dict__.update(state)
        if self.backend == "numba":
            self._bind_pools(nb.pool_views(self._fp, self._ip, self._bp, self._pool_kinds))

    # ----------------------------------------------------------------- recorder
    def _alloc_recorder(self) -> None:
        m, T, k = self.model, self.steps, len(self.targets.cls)
        n, c, f = m.n_uavs, m.n_classes, self._foot
        self.rec = {
            "uav_xy": np.zeros((T + 1, n, 2)),
            "uav_heading": np.zeros((T + 1, n)),
            "uav_alive": np.zeros((T + 1, n), dtype=bool),
            "target_xy": np.zeros((T + 1, k, 2)),
            "tpm": np.zeros((T + 1, c, m.nx, m.ny)),
            "tpm_predicted": np.zeros((T, c, m.nx, m.ny)),
            "sensed": np.full((T, n, f, 2), -1, dtype=np.int64),
            "reading": np.full((T, n, f, c), -1, dtype=np.int8),
            "rule_update": np.zeros(T, dtype=bool),
            "rule_id": np.full(T, -1, dtype=np.int64),
            "action": np.zeros((T, n), dtype=np.int64),
            "regions": np.zeros((T + 1, c, m.nx, m.ny), dtype=np.int8),
        }
        self._record_state(0)

    def _record_state(self, t: int) -> None:
        r = self.rec
        r["uav_xy"][t] = self.uav_xy
        r["uav_heading"][t] = self.uav_heading
        r["uav_alive"][t] = self.uav_alive
        r["target_xy"][t] = self.targets.xy
        r["tpm"][t] = self.tpm
        r["regions"][t] = self.regions

    # ----------------------------------------------------------------- queries
    @property
    def done(self) -> bool:
        return self.t >= self.steps

    @property
    def n_found(self) -> int:
        return int((self.first_found >= 0).sum())

    @property
    def n_detected(self) -> int:
        return int((self.first_detected >= 0).sum())

    @property
    def all_found(self) -> bool:
        return bool((self.first_found >= 0).all())

    def threats(self, contacts: list[Contact] | None = None) -> np.ndarray:
        """[M, 3] threat disks (x, y, radius) around declared contacts of the threat classes
        (``contacts``: these instead of the simulator's)."""
        th = self.scenario.threats
        if not th.enabled:
            return np.zeros((0, 3))
        cls = {CLASSES.index(c) for c in th.classes}
        rad = th.kappa * th.radius_km
        rows = [(c.xy[0], c.xy[1], rad) for c in (self.contacts if contacts is None else contacts)
                if c.cls in cls]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def feasible(self) -> np.ndarray:
        """[N, K] feasible actions at the current step (computed once per step)."""
        if self._feasible_at != self.t:
            m = self.model
            if m.grid:
                self._feasible = kin.grid_feasible(
                    self.uav_xy, self.uav_heading, m.step_km, m.n_actions, m.motion, m.airspace,
                    m.allow_stay,
                )
            else:
                self._feasible = kin.feasible_mask(
                    self.uav_xy, self.uav_heading, m.step_km, m.turns, m.max_turn_rad,
                    m.airspace
                )
            self._feasible_at = self.t
        return self._feasible

    def observe(self, with_truth: bool = False, uav: int | None = None) -> Observation:
        """The read-only picture a planner plans from; under own beliefs UAV ``uav``'s (its
        map, and the others as it last heard them; UAV 0's when None)."""
        if self.own is not None:
            return self.own.observe(self, 0 if uav is None else int(uav), with_truth)
        truth = None
        if with_truth:
            truth = Truth(
                readonly(self.targets.xy.copy()),
                readonly(self.targets.cls.copy()),
                readonly(self.first_found >= 0),
                readonly(self.first_detected >= 0),
            )
        return Observation(
            step=self.t,
            tpm=readonly(self.tpm),
            search_mask=readonly(self.search_mask.copy()),
            regions=readonly(self.regions),
            active_rule=self.active_rule,
            uav_xy=readonly(self.uav_xy.copy()),
            uav_heading=readonly(self.uav_heading.copy()),
            uav_alive=readonly(self.uav_alive.copy()),
            feasible=readonly(self.feasible().copy()),
            contacts=tuple(self.contacts),
            threats=readonly(self.threats()),
            truth=truth,
        )

    # ----------------------------------------------------------------- the step
    def step(self, actions: np.ndarray) -> StepInfo:
        """Advance one step with the fleet's actions ([N] indices into ``model.turns``).

        An action that is not feasible for a UAV (see :meth:`feasible`) is replaced by a
        feasible one closest to it, or by the deepest-inside fallback when none is, and the
        replacement is counted in ``airspace_violations`` only if the UAV then leaves the
        airspace.  Planners registered in swarmsearch never return infeasible actions.
        """
        if self.done:
            raise RuntimeError("episode is over")
        if self.own is not None:
            return self.own.step(self, actions)
        if self.backend == "numba":
            return self._step_numba(actions)
        return self._step_numpy(actions)

    def _bad_actions(self, actions: np.ndarray) -> ValueError:
        m = self.model
        a = np.asarray(actions).reshape(-1)
        if a.shape[0] != m.n_uavs:
            return ValueError(f"expected {m.n_uavs} actions, got {a.shape[0]}")
        return ValueError(f"actions must be in [0, {m.n_actions}), got {a.tolist()}")

    def _kernel_actions(self, actions: np.ndarray) -> np.ndarray:
        """The actions as the compiled step takes them ([N] int64; no copy when they are),
        or the ValueError of :meth:`_bad_actions` for a wrong count."""
        acts = actions
        if type(acts) is not np.ndarray or acts.dtype != np.int64 or acts.ndim != 1:
            acts = np.asarray(actions)
            if acts.dtype != np.int64:
                acts = acts.astype(np.int64)
            acts = acts.reshape(-1)
        if acts.shape[0] != self.model.n_uavs:
            raise self._bad_actions(actions)
        return acts

    def _step_numba(self, actions: np.ndarray) -> StepInfo:
        """The compiled step (:func:`swarmsearch.core.step_nb.sim_step_nb`); rules in Python."""
        acts = self._kernel_actions(actions)
        t = int(self._cnt[nb.C_T])
        post = np.empty_like(self.tpm)
        ret = nb.sim_step_nb(acts, self.tpm, post, self._layers, self._usum, self._threats,
                             self._fp, self._ip, self._bp)
        return self._finish_numba(ret, acts, post, t, actions)

    def _grow_threats(self, acts: np.ndarray, post: np.ndarray) -> int:
        """Room for this step's threat disks, then the compiled step again (it changed nothing
        when it asked for the room); its return value."""
        ret = nb.GROW_THREATS
        while ret == nb.GROW_THREATS:
            grown = np.zeros((2 * self._threats.shape[0] + self._cap_new, 3))
            grown[: self._threats.shape[0]] = self._threats
            self._threats = grown
            ret = nb.sim_step_nb(acts, self.tpm, post, self._layers, self._usum, self._threats,
                                 self._fp, self._ip, self._bp)
        return ret

    def _took_step(self, post: np.ndarray, t: int) -> None:
        """After the compiled step from state ``t``: ``post`` is the map, and the feasible
        actions (in the pool) and the footprints (copied when read) are the new state's."""
        self.tpm = post
        self._feasible_at = t + 1
        self._sensed_stale = True

    def _finish_numba(self, ret: int, acts: np.ndarray, post: np.ndarray, t: int,
                      actions: np.ndarray) -> StepInfo:
        """The Python part of a compiled step that returned ``ret`` from state ``t`` into map
        ``post``: the new map, the contacts and their rules, the losses and the record."""
        if ret == nb.GROW_THREATS:
            ret = self._grow_threats(acts, post)
        if ret < 0:
            raise self._bad_actions(actions)
        self._took_step(post, t)
        info = StepInfo()
        nnew = ret & (nb.LOST_BIT - 1)
        if nnew:
            m = self.model
            rules = self.scenario.association.enabled and self.scenario.association.rules
            cell = m.cell_km
            for row, p in zip(self._new_c[:nnew].tolist(), self._new_p[:nnew].tolist(),
                              strict=True):
                c, i, j, target, kind = row
                contact = Contact(c, (i, j), ((i + 0.5) * cell, (j + 0.5) * cell), t + 1, p,
                                  target, nb.KINDS[kind])
                self.contacts.append(contact)
                info.new_contacts.append(contact)
                if rules:
                    self._apply_rules(contact, info)
        if ret >= nb.LOST_BIT:
            info.lost = np.flatnonzero(self._lost).tolist()
        if self.record:
            r = self.rec
            r["tpm_predicted"][t] = self._pred
            r["sensed"][t] = self._cells
            r["reading"][t] = self._reads
            r["rule_update"][t] = info.rule_update
            r["rule_id"][t] = info.rule
            r["action"][t] = self._acts
            self._record_state(t + 1)
        return info

    @property
    def sensed_cells(self) -> np.ndarray:
        """[N, F, 2] the cells each UAV sensed in the last step (-1 padded)."""
        if self._sensed_stale:  # the compiled step's cells, copied when first asked for
            self._sensed = self._cells.copy()
            self._sensed_stale = False
        return self._sensed

    @sensed_cells.setter
    def sensed_cells(self, value: np.ndarray) -> None:
        self._sensed = value
        self._sensed_stale = False

    def _move_and_read_numpy(self, actions: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The NumPy reference step's physics: repair the actions, move the UAVs (eq 15) and
        the formations, list the footprints (eq 16) and draw the readings; returns (the actions
        flown, cells [N, F, 2], readings [N, F, C]).  Also the physics of own beliefs
        (:mod:`.comms`)."""
        m = self.model
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        if actions.shape[0] != m.n_uavs:
            raise ValueError(f"expected {m.n_uavs} actions, got {actions.shape[0]}")
        if (actions < 0).any() or (actions >= m.n_actions).any():
            raise ValueError(f"actions must be in [0, {m.n_actions}), got {actions.tolist()}")
        feas = self.feasible()
        acts = actions.copy()
        for i in range(m.n_uavs):
            if not feas[i, acts[i]]:
                ok = np.flatnonzero(feas[i])
                if ok.size:
                    acts[i] = ok[np.argmin(np.abs(ok - acts[i]))]
                else:
                    acts[i] = kin.fallback_action(
                        self.uav_xy[i], self.uav_heading[i], m.step_km[i], m.turns, m.airspace,
                        m.motion, m.allow_stay,
                    )
        alive = self.uav_alive
        turn = np.where(alive, m.turns[acts], 0.0)
        dist = np.where(alive, m.step_km, 0.0)
        if m.grid:
            new_xy, new_h = kin.grid_step(
                self.uav_xy, self.uav_heading, np.where(alive, acts, m.n_actions // 2), dist,
                m.motion, m.allow_stay,
            )
        else:
            new_xy, new_h = kin.step_pose(self.uav_xy, self.uav_heading, turn, dist)
        self.airspace_violations += int((~kin.inside(new_xy, m.airspace) & alive).sum())
        self.path_km += np.hypot(*(new_xy - self.uav_xy).T)
        self.uav_xy, self.uav_heading = new_xy, np.asarray(new_h, dtype=float)
        dt_h = m.dt_s / 3600.0
        move_targets(self.targets, dt_h, m.width_km, m.height_km)
        cells = footprints(m, self.uav_xy, self.uav_heading, alive, width=self._foot)
        occ, _ = occupancy(self.targets, m.cell_km, m.nx, m.ny)
        readings = draw_readings(m, cells, occ, self._sensor_key, self.t + 1)
        return acts, cells, readings

    def _step_numpy(self, actions: np.ndarray) -> StepInfo:
        """The NumPy reference step (what :mod:`swarmsearch.core.step_nb` is tested against)."""
        m, sc = self.model, self.scenario
        t = self.t
        acts, cells, readings = self._move_and_read_numpy(actions)
        info = StepInfo()

        # sense: which cells get a reading of which class
        self.sensed_cells = cells
        sensed = np.zeros((m.n_classes, m.nx, m.ny), dtype=bool)
        valid = cells[..., 0] >= 0
        for k in range(m.n_classes):
            sel = valid & m.carries[:, k][:, None]
            sensed[k, cells[..., 0][sel], cells[..., 1][sel]] = True

        # predict (eq 6 or the motion model), then Bayes (eq 7, 11)
        if sc.tpm.prediction == "paper":
            pred = predict_paper(self.tpm, sensed, sc.tpm.tau1)
        elif sc.tpm.prediction == "headings":
            pred = predict_headings(self.tpm, self._layers, self._courant)
        else:
            pred = predict_diffusion(self.tpm, self._q)
        self._hand_off(pred)
        post = bayes_update_sparse(pred, cells, readings, m.pd, m.pf, self._powers,
                                   exclusion=self._exclusion)
        self.tpm = post
        self._note_detections(cells, readings, t + 1)

        # declare contacts on sensed cells that crossed the threshold
        thr = sc.tpm.confirm_threshold
        cand = np.argwhere(sensed & (post >= thr) & self.search_mask)
        for c, i, j in cand:
            if not self.search_mask[c, i, j]:
                continue
            contact = self._declare(int(c), int(i), int(j), t + 1, float(post[c, i, j]))
            info.new_contacts.append(contact)
            if sc.association.enabled and sc.association.rules:
                self._apply_rules(contact, info)

        self._threat_check(info)
        self._update_separation()

        self.t = t + 1
        self.found_series[self.t] = self.n_found
        self.detected_series[self.t] = self.n_detected
        self.false_series[self.t] = self.false_contacts
        if self.record:
            r = self.rec
            r["tpm_predicted"][t] = pred
            r["sensed"][t] = cells
            r["reading"][t] = readings
            r["rule_update"][t] = info.rule_update
            r["rule_id"][t] = info.rule
            r["action"][t] = acts
            self._record_state(self.t)
        return info

    def _threat_check(self, info: StepInfo) -> None:
        """Threats (eq 20) after step ``t + 1``'s declarations: count the live UAVs inside a
        disk, lose each with ``loss_prob`` (this step's threat uniforms)."""
        sc = self.scenario
        u = self._threat_u[self.t]
        th = self.threats()
        if len(th) and sc.threats.enabled:
            d = np.hypot(
                self.uav_xy[:, None, 0] - th[None, :, 0], self.uav_xy[:, None, 1] - th[None, :, 1]
            )
            inside_threat = (d <= th[None, :, 2]).any(axis=1) & self.uav_alive
            self.steps_in_threat += int(inside_threat.sum())
            lost = inside_threat & (u < sc.threats.loss_prob)
            for j in np.flatnonzero(lost).tolist():
                self.uav_alive[j] = False
                self.uavs_lost += 1
                info.lost.append(j)

    def _note_detections(self, cells: np.ndarray, readings: np.ndarray, step: int) -> None:
        """Mark targets first detected this step: a detection reading (1) of the target's class
        on the cell that holds it, from any UAV."""
        todo = np.flatnonzero(self.first_detected < 0)
        if not todo.size:
            return
        tc = self.targets_cells()
        for k in todo:
            c = int(self.targets.cls[k])
            hit = (cells[..., 0] == tc[k, 0]) & (cells[..., 1] == tc[k, 1])
            if (hit & (readings[..., c] == 1)).any():
                self.first_detected[k] = step

    def _hand_off(self, pred: np.ndarray) -> None:
        """Contacts declared last step leave the search map: their cell and its neighbours drop
        to the background, so a found target's probability does not keep diffusing and drawing
        the search (the contact is handed to tracking).  Done in the prediction, so the
        recorded Bayes step stays exact."""
        bg = self.scenario.prior.background
        for c, i, j in self._handoff:
            sl = (c, slice(max(0, i - 1), i + 2), slice(max(0, j - 1), j + 2))
            pred[sl] = np.minimum(pred[sl], bg)
        self._handoff.clear()

    def _declare(self, c: int, i: int, j: int, step: int, p: float) -> Contact:
        contact = self.judge_contact(c, i, j, step, p)
        self.contacts.append(contact)
        self._handoff.append((c, i, j))
        self.search_mask[c, max(0, i - 1) : i + 2, max(0, j - 1) : j + 2] = False
        return contact

    def judge_contact(self, c: int, i: int, j: int, step: int, p: float) -> Contact:
        """A new declaration of class c on cell (i, j) against the truth: ``true`` for the
        nearest target of the class within one cell that is not found yet (now found at
        ``step``; also detected), else ``duplicate`` when such targets are all found, else
        ``false``; the counters follow."""
        m = self.model
        cell_ij = self.targets_cells()
        same = np.flatnonzero(
            (self.targets.cls == c)
            & (np.abs(cell_ij[:, 0] - i) <= 1)
            & (np.abs(cell_ij[:, 1] - j) <= 1)
        )
        centre = ((i + 0.5) * m.cell_km, (j + 0.5) * m.cell_km)
        target, kind = -1, "false"
        if same.size:
            unfound = same[self.first_found[same] < 0]
            if unfound.size:
                d = np.hypot(*(self.targets.xy[unfound] - np.array(centre)).T)
                target = int(unfound[np.argmin(d)])
                self.first_found[target] = step
                if self.first_detected[target] < 0:
                    # declared from a neighbour's readings: found implies detected
                    self.first_detected[target] = step
                kind = "true"
            else:
                kind = "duplicate"
                self.duplicate_contacts += 1
        else:
            self.false_contacts += 1
        return Contact(c, (i, j), centre, step, p, target, kind)

    def targets_cells(self) -> np.ndarray:
        m = self.model
        return member_cells(self.targets, m.cell_km, m.nx, m.ny)

    def _apply_rules(self, contact: Contact, info: StepInfo) -> None:
        """Fire the rules the new contact completes on the map (:meth:`fire_rules`)."""
        fired = self.fire_rules(contact, info, self.contacts, self.tpm)
        if fired is None:
            return
        self.tpm, self.regions, self.active_rule, names = fired
        for name in names:
            self.rule_events.append(
                {"step": contact.step, "rule": name, "contact": len(self.contacts) - 1}
            )

    def fire_rules(self, contact: Contact, info: StepInfo, contacts: list[Contact],
                   tpm: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, list[str]] | None:
        """The rules the new contact completes (eq 3's selection, see
        :func:`~swarmsearch.core.rules.select_rules`) among ``contacts``, lowest priority first,
        applied to ``tpm``: (the map after them, their merged regions, the last rule's index,
        the rules' names), or None when none fires.  ``info`` notes the rules."""
        spec = self.scenario.association
        chosen = select_rules(spec.rules, contacts, contact)
        if not chosen:
            return None
        m = self.model
        anchor = np.array(contact.xy)
        merged = np.zeros_like(self.regions)
        names: list[str] = []
        active = -1
        for idx, partner in chosen:
            rule = spec.rules[idx]
            pxy = None if partner is None else np.array(partner.xy)
            codes = rule_regions(rule, anchor, pxy, m.nx, m.ny, m.cell_km)
            p_c = contact.p if partner is None else 0.5 * (contact.p + partner.p)
            tpm = apply_rule(tpm, rule, codes, p_c, spec)
            merged = merge_codes(merged, codes)
            active = idx
            info.rule, info.rule_update = idx, True
            info.rules.append(idx)
            names.append(rule.name)
        return tpm, merged, active, names

    def _update_separation(self) -> None:
        """Separation and communication-range counts over live UAV pairs, on squared distances
        (the compiled step does the same: no square root per pair)."""
        m = self.model
        idx = np.flatnonzero(self.uav_alive)
        if idx.size < 2:
            return
        a, b = np.triu_indices(idx.size, 1)
        xy = self.uav_xy[idx]
        dx, dy = xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1]
        pair2 = dx * dx + dy * dy
        self.min_separation = min(self.min_separation, math.sqrt(float(pair2.min())))
        b2, c2 = m.min_separation_km * m.min_separation_km, m.comm_range_km * m.comm_range_km
        self.separation_violations += int((pair2 < b2).sum())
        self.comm_violations += int((pair2 > c2).sum())



class SimBatch:
    """Several compiled simulators stepped in one call
    (:func:`~.step_nb.sim_step_many_nb`): what the vectorised RL env uses instead of one
    :meth:`Simulator.step` per episode.

    The batch owns the compiled step's state of every slot: row k of its arrays (pools, heading
    shares, threat disks) *is* slot k's simulator's state (:meth:`set` moves it there; the
    simulator's arrays become views of the row, as after unpickling).  The caller owns the
    maps: ``tpm_b`` [E, C, nx, ny] holds each simulator's current map (row k equal to
    ``sims[k].tpm``), and :meth:`step` writes the new maps into ``post_b`` (a second array of
    that shape), which then *are* the simulators' maps (``sims[k].tpm`` is the view
    ``post_b[k]``; a rule's new map is copied into it).  Every step gives the same bits as
    :meth:`Simulator.step`: the same kernel on the same values, and the same Python part
    (contacts, rules, losses, record) for the simulators that need it.

    Args:
        n: the number of slots; each gets a compiled simulator (``backend="numba"``, the
            shared belief) with :meth:`set` before the first :meth:`step`.
    """

    _ROWS = ("_fp", "_ip", "_bp")

    def __init__(self, n: int):
        if n < 1:
            raise ValueError(f"a SimBatch needs at least one slot (got {n})")
        self.sims: list[Simulator | None] = [None] * n
        self._pools: list[np.ndarray] = []  # fp, ip, bp: [n, capacity] each
        self._layers = np.zeros(0)
        self._usum = np.zeros(0)
        self._threats = np.zeros((n, 0, 3))

    def set(self, k: int, sim: Simulator) -> None:
        """Slot k flies ``sim`` from now on: its compiled state moves into row k."""
        if sim.backend != "numba" or sim.own is not None:
            raise ValueError("a SimBatch steps compiled simulators of the shared belief only")
        n = len(self.sims)
        if not self._pools:
            self._pools = [np.zeros((n, getattr(sim, r).shape[0]), dtype=getattr(sim, r).dtype)
                           for r in self._ROWS]
            self._layers = np.zeros((n, *sim._layers.shape), dtype=sim._layers.dtype)
            self._usum = np.zeros((n, *sim._usum.shape), dtype=sim._usum.dtype)
        if sim._layers.shape != self._layers.shape[1:] or \
                sim._layers.dtype != self._layers.dtype:
            raise ValueError(
                "a SimBatch's simulators share the grid, the classes and the heading bins "
                f"(shares {sim._layers.shape} {sim._layers.dtype}, the batch's "
                f"{self._layers.shape[1:]} {self._layers.dtype})")
        grow = [max(p.shape[1], getattr(sim, r).shape[0]) for p, r in
                zip(self._pools, self._ROWS, strict=True)]
        if any(g > p.shape[1] for g, p in zip(grow, self._pools, strict=True)):
            new = [np.zeros((n, g), dtype=p.dtype) for g, p in zip(grow, self._pools,
                                                                   strict=True)]
            for q, p in zip(new, self._pools, strict=True):
                q[:, : p.shape[1]] = p
            self._pools = new
            for j, other in enumerate(self.sims):
                if other is not None and j != k:
                    self._adopt(j, other)
        if sim._threats.shape[0] > self._threats.shape[1]:
            self._grow_threats(sim._threats.shape[0])
        old = self.sims[k]
        if old is not None and old is not sim:
            self._detach(old)
        self.sims[k] = sim
        self._adopt(k, sim)

    @staticmethod
    def _detach(sim: Simulator) -> None:
        """Give a simulator that leaves its slot copies of its row (it stays a whole
        simulator that can step on its own, and the row is free for the next one)."""
        sim._fp, sim._ip, sim._bp = sim._fp.copy(), sim._ip.copy(), sim._bp.copy()
        sim._bind_pools(nb.pool_views(sim._fp, sim._ip, sim._bp, sim._pool_kinds))
        sim._layers, sim._usum = sim._layers.copy(), sim._usum.copy()
        sim._threats = sim._threats.copy()
        sim.tpm = sim.tpm.copy()

    def _adopt(self, k: int, sim: Simulator) -> None:
        """Copy ``sim``'s compiled state into row k and point its arrays at the row."""
        rows = []
        for p, r in zip(self._pools, self._ROWS, strict=True):
            own = getattr(sim, r)
            row = p[k, : own.shape[0]]
            if not np.may_share_memory(row, own):
                row[...] = own
            rows.append(row)
        sim._fp, sim._ip, sim._bp = rows
        sim._bind_pools(nb.pool_views(sim._fp, sim._ip, sim._bp, sim._pool_kinds))
        for name, big in (("_layers", self._layers), ("_usum", self._usum)):
            if not np.may_share_memory(big[k], getattr(sim, name)):
                big[k] = getattr(sim, name)
            setattr(sim, name, big[k])
        th = self._threats[k]
        m = sim._threats.shape[0]
        if not np.may_share_memory(th, sim._threats):
            th[:m] = sim._threats
            th[m:] = 0.0
        sim._threats = th

    def _grow_threats(self, need: int) -> None:
        """Room for at least ``need`` threat disks in every row (the rows' disks kept)."""
        n, m, _ = self._threats.shape
        grown = np.zeros((n, max(need, 2 * m), 3))
        grown[:, :m] = self._threats
        self._threats = grown
        for j, s in enumerate(self.sims):
            if s is not None:
                s._threats = grown[j]

    def step(self, envs: np.ndarray, acts: np.ndarray, tpm_b: np.ndarray, post_b: np.ndarray,
             cells_b: np.ndarray) -> list[StepInfo | None]:
        """Step slots ``envs`` ([Z] int64, each at most once) with ``acts`` [E, N] int64 (valid
        action indices, C order; row k for slot k) from ``tpm_b`` into ``post_b``; their
        footprints go to ``cells_b`` [E, N, F, 2].  A slot not stepped keeps its map in
        ``tpm_b`` only (copy it to ``post_b`` if the two then swap roles).  Returns per stepped
        slot its :class:`StepInfo`, or None when the step declared nothing and lost no UAV (and
        the simulator does not record)."""
        if any(s is None for s in self.sims):
            raise RuntimeError("every slot needs a simulator (SimBatch.set) before a step")
        fp, ip, bp = self._pools
        rets = np.empty(envs.shape[0], dtype=np.int64)
        nb.sim_step_many_nb(envs, acts, tpm_b, post_b, self._layers, self._usum,
                            self._threats, fp, ip, bp, cells_b, rets)
        out: list[StepInfo | None] = []
        for k, ret in zip(envs.tolist(), rets.tolist(), strict=True):
            sim = self.sims[k]
            assert sim is not None
            post = post_b[k]
            while ret == nb.GROW_THREATS:  # nothing changed: room, then this slot again
                self._grow_threats(self._threats.shape[1] + sim._cap_new)
                ret = nb.sim_step_nb(acts[k], tpm_b[k], post, self._layers[k], self._usum[k],
                                     self._threats[k], sim._fp, sim._ip, sim._bp)
                if ret >= 0:
                    cells_b[k] = sim._cells
            t = int(sim._cnt[nb.C_T]) - (1 if ret >= 0 else 0)
            if ret == 0 and not sim.record:  # the common case: only the new state to note
                sim._took_step(post, t)
                out.append(None)
                continue
            info = sim._finish_numba(ret, acts[k], post, t, acts[k])
            if sim.tpm is not post:  # a rule made a new map
                post[...] = sim.tpm
                sim.tpm = post
            out.append(info)
        return out
