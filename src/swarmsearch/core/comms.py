"""A map per UAV, fused over links of limited range (``[comms] belief = "own"``; docs/model.md,
"Communication").

:class:`OwnBeliefs` holds what each UAV believes — its map (both layers and, under the
``headings`` prediction, its heading shares), its search mask, rule regions and contacts — and
what it has heard of the others: ``heard[u, v]`` is the last step of UAV v's that u knows
(v's readings up to that step, v's pose and plan at that step).  A step under ``own`` beliefs:

1. the fleet's physics, as in the shared step (moves, formations, footprints, readings, first
   detections; the compiled path runs the shared kernel with its own map's declarations off);
2. an exchange every ``period`` steps: the links (live pairs closer than the range), each
   message dropped with chance ``loss`` (the episode's ``comms`` stream), then ``readings``
   fusion raises ``heard`` (one hop, or to the fixpoint over the link graph with ``relay``);
3. each UAV's map: the readings it heard late (of earlier steps) applied to its map as it
   stands, step by step in step order; its prediction and hand-off; this step's readings of
   every UAV it has heard this step, together (the shared step's update restricted to those
   UAVs); its declarations on the cells those readings touched; its rules on its contacts;
4. ``consensus`` fusion (instead of readings): one round of Metropolis-weighted log-odds
   averaging over the links;
5. the fleet's declarations (a declaration of the same cell at the same step by several UAVs
   is one fleet contact), threats and separation, as in the shared step.

A fleet in full contact (every pair linked at every step, no loss, period 1) hears every reading
of a step in that step: every UAV's map is then the shared map bit for bit (tests/test_comms.py).

The NumPy reference (``backend="numpy"``) and the compiled path (:mod:`.comms_nb`) give the
same bits.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .. import rng as rngmod
from . import comms_nb as cnb
from . import kinematics as kin
from . import step_nb as nb
from .rules import Contact
from .sensing import bayes_update_sparse
from .state import Observation, Truth, readonly
from .tpm import predict_diffusion, predict_headings, predict_paper

if TYPE_CHECKING:
    from .sim import Simulator, StepInfo

READING_BYTES = cnb.READING_BYTES
"""A reading on the wire: step (4 bytes), cell (2 × 2), class (1), value (1)."""
HEADER_BYTES = cnb.HEADER_BYTES
"""A message's fixed part: sender and step (8 bytes), pose x, y, heading as float32 (12), alive
and flags (4); then 4 bytes per UAV of the knowledge vector and 8 bytes per planned position."""
CELL_BYTES = cnb.CELL_BYTES
"""``consensus``: one cell's log-odds on the wire (float32), per class."""
LOGIT_EPS = 1e-12
"""``consensus``: probabilities are clipped to [eps, 1 - eps] before the log-odds."""


def link_matrix(xy: np.ndarray, alive: np.ndarray, range_km: float) -> np.ndarray:
    """[N, N] bool: live pairs closer than ``range_km`` (strictly; squared distances, no root),
    never a UAV with itself.  ``range_km`` inf links every live pair, 0 none."""
    n = xy.shape[0]
    if range_km <= 0.0:
        return np.zeros((n, n), dtype=bool)
    both = alive[:, None] & alive[None, :]
    np.fill_diagonal(both, False)
    if math.isinf(range_km):
        return both
    dx = xy[:, None, 0] - xy[None, :, 0]
    dy = xy[:, None, 1] - xy[None, :, 1]
    return both & (dx * dx + dy * dy < range_km * range_km)


def flood(heard: np.ndarray, delivered: np.ndarray, relay: bool, cum_reads: np.ndarray,
          plan_len: np.ndarray, n_classes: int, cells: int, consensus: bool = False
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One exchange: what every UAV knows after it, and what each one sent.

    Args:
        heard: [N, N] int, ``heard[u, w]`` the last step of w's that u knows.
        delivered: [N, N] bool, the message u -> v arrives (a link, not dropped).
        relay: flood to the fixpoint (at most N - 1 rounds), else one round on the knowledge
            before the exchange.
        cum_reads: [T + 1, N] cumulative readings per UAV: w's readings of steps (a, b] are
            cum_reads[b, w] - cum_reads[a, w].
        plan_len: [N] positions in each UAV's last plan (its header carries them).
        consensus: the messages carry a map (C · cells log-odds) instead of readings.

    Returns:
        (heard after, messages sent [N], bytes sent [N]).  Every delivered link sends a message
        in the first round (the beacon: pose, plan, knowledge vector); a later round sends only
        where it carries readings the receiver lacks.
    """
    n = heard.shape[0]
    h = heard.copy()
    msgs = np.zeros(n, dtype=np.int64)
    nbytes = np.zeros(n, dtype=np.int64)
    header = HEADER_BYTES + 4 * n + 8 * plan_len
    rounds = max(1, n - 1) if relay else 1
    idx = np.arange(n)
    for r in range(rounds):
        src = h.copy()
        if consensus:
            payload = np.full((n, n), n_classes * cells * CELL_BYTES, dtype=np.int64)
        else:
            # readings u sends v: for each origin w, w's steps (src[v, w], src[u, w]]
            a = np.minimum(src[None, :, :], src[:, None, :])  # [u, v, w]: what v has (capped)
            b = src[:, None, :]  # what u has
            payload = (cum_reads[b, idx] - cum_reads[a, idx]).sum(axis=2) * READING_BYTES
        send = delivered & ((payload > 0) | (r == 0))
        msgs += send.sum(axis=1)
        nbytes += np.where(send, payload + header[:, None], 0).sum(axis=1)
        if consensus:
            break
        best = np.where(delivered[:, :, None], src[:, None, :], -1).max(axis=0)
        h = np.maximum(h, best)
        if (h == src).all():
            break
    return h, msgs, nbytes


def metropolis_weights(links: np.ndarray) -> np.ndarray:
    """[N, N] Metropolis weights of an undirected link graph: w_uv = 1 / (1 + max(d_u, d_v))
    on a link, w_uu = 1 - sum of the row (doubly stochastic: the average is kept)."""
    deg = links.sum(axis=1)
    w = np.where(links, 1.0 / (1.0 + np.maximum(deg[:, None], deg[None, :])), 0.0)
    np.fill_diagonal(w, 0.0)
    np.fill_diagonal(w, 1.0 - w.sum(axis=1))
    return w


def consensus_round(tpm: np.ndarray, w: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """One consensus round: each live UAV's map becomes the Metropolis-weighted mean of its own
    and its neighbours' log-odds, logit(p) = log p - log(1 - p) on p clipped to [eps, 1 - eps]
    (Hu, Xie, Lum and Xu 2013).  UAVs without links keep their maps bit for bit."""
    out = tpm.copy()
    has = (w > 0.0) & ~np.eye(w.shape[0], dtype=bool)
    users = np.flatnonzero(has.any(axis=1) & alive)
    if not users.size:
        return out
    p = np.clip(tpm, LOGIT_EPS, 1.0 - LOGIT_EPS)
    lo = np.log(p) - np.log1p(-p)
    for u in users.tolist():
        mix = np.tensordot(w[u], lo, axes=(0, 0))
        out[u] = 1.0 / (1.0 + np.exp(-mix))
    return out


class OwnBeliefs:
    """Every UAV's own belief and what it has heard (``[comms] belief = "own"``); the state and
    the step the :class:`~swarmsearch.core.sim.Simulator` delegates to."""

    def __init__(self, sim: Simulator):
        sc, m = sim.scenario, sim.model
        cm = sc.comms
        assert cm is not None
        self.spec = cm
        self.range_km = cm.link_range_km(m.comm_range_km)
        n, c, f, steps = m.n_uavs, m.n_classes, sim._foot, sim.steps
        self.n = n
        parts = [((n,) + sim.prior.shape, sim.prior.dtype)]
        if sc.tpm.prediction == "headings":
            parts += [((n,) + sim._layers.shape, sim._layers.dtype),
                      ((n,) + sim._usum.shape, sim._usum.dtype)]
        blk = _one_block(parts)
        self.tpm = blk[0]
        self.tpm[:] = sim.prior[None]
        """[N, C, nx, ny] each UAV's map (the posterior after its last step)."""
        self.search_mask = np.ones((n, c, m.nx, m.ny), dtype=bool)
        self.regions = np.zeros((n, c, m.nx, m.ny), dtype=np.int8)
        self.active_rule = np.full(n, -1, dtype=np.int64)
        self.contacts: list[list[Contact]] = [[] for _ in range(n)]
        """Each UAV's own declarations (its rules fire on these)."""
        self.headings = sc.tpm.prediction == "headings"
        if self.headings:
            self.layers, self.usum = blk[1], blk[2]
            self.layers[:] = sim._layers[None]
            self.usum[:] = sim._usum[None]
        cap = max(1, n * f * c)
        self.handoff = np.zeros((n, cap, 3), dtype=np.int64)
        self.n_handoff = np.zeros(n, dtype=np.int64)
        self.new_c = np.zeros((n, cap, 3), dtype=np.int64)
        self.new_p = np.zeros((n, cap))
        self.n_new = np.zeros(n, dtype=np.int64)
        self.touched = np.zeros((n, cap), dtype=np.int64)
        self.n_touched = np.zeros(n, dtype=np.int64)
        self.rows = np.zeros(n, dtype=np.int64)
        self.det = np.zeros((c, m.nx * m.ny), dtype=np.int64)
        self.miss = np.zeros((c, m.nx * m.ny), dtype=np.int64)
        self.pred0 = np.zeros((c, m.nx, m.ny))
        """UAV 0's last prediction after the hand-off (kept when recording: the trace's
        ``tpm_predicted``).  The maps are predicted and updated in place (no second buffer)."""
        # the readings log every fusion reads: step s's footprints and readings of every UAV
        self.log_cells = np.full((steps + 1, n, f, 2), -1, dtype=np.int64)
        self.log_reads = np.full((steps + 1, n, f, c), -1, dtype=np.int8)
        self.cum_reads = np.zeros((steps + 1, n), dtype=np.int64)
        self.pose_log = np.zeros((steps + 1, n, 3))
        self.alive_log = np.zeros((steps + 1, n), dtype=bool)
        self.plan_log: list[list[np.ndarray | None]] = [[None] * n for _ in range(steps + 1)]
        self.plans_noted = False
        """A plan was ever noted (:meth:`note_plans`): else :meth:`known_pose` is the pose last
        heard, which the RL observations look up without a loop."""
        self.heard = np.zeros((n, n), dtype=np.int64)
        """[N, N] the last step of UAV v's that UAV u knows (its readings, pose and plan)."""
        self.messages = np.zeros(n, dtype=np.int64)
        self.bytes = np.zeros(n, dtype=np.int64)
        self.exchanges = 0
        self.links_series = np.zeros(steps + 1, dtype=np.int64)
        """Per step, the directed links that delivered a message."""
        self.disagreement = np.zeros(steps + 1)
        """Per step, the mean L1 distance (expected targets) of a live UAV's map to the fleet's
        mean map (:func:`~swarmsearch.core.comms_nb.disagreement_nb`)."""
        self.staleness = np.zeros(steps + 1)
        """Per step, the mean over ordered live pairs (u, v) of the steps since u last heard v."""
        self.staleness_max = np.zeros(steps + 1, dtype=np.int64)
        self.uav_first_found = np.full((n, len(sim.targets.cls)), -1, dtype=np.int64)
        """[N, K] the step at which each UAV first declared each target (-1: never)."""
        self.declarations = np.zeros(n, dtype=np.int64)
        """Each UAV's declarations (every kind)."""
        self.merged = 0
        """Declarations that were another UAV's of the same cell at the same step."""
        key = sc.world_key()
        self._rng = rngmod.stream(sim.seed, key, sim.episode, "comms")
        self._u_chunk = max(1, min(256, steps // cm.period))
        self._u_block = np.zeros((0, n, n))
        self._u_next = 0
        self._no_loss = np.zeros((n, n))
        self.h_prev = np.zeros((n, n), dtype=np.int64)
        self.h_new = np.zeros((n, n), dtype=np.int64)
        self.plan_len = np.zeros(n, dtype=np.int64)
        self._delivered = np.zeros((n, n), dtype=bool)
        self._msgs = np.zeros(n, dtype=np.int64)
        self._bytes = np.zeros(n, dtype=np.int64)
        self._src = np.zeros((n, n), dtype=np.int64)
        self._msgs_now = np.zeros(n, dtype=np.int64)
        self._bytes_now = np.zeros(n, dtype=np.int64)
        self._no_c = np.zeros((1, 2))
        self._readings = cm.fusion == "readings"
        self._map_msg_bytes = c * m.nx * m.ny * CELL_BYTES
        """A consensus message's map payload."""
        self._no_layers = np.zeros((n, 1, 1, 1, 1))
        th = sc.threats
        self._kernel_separation = not (th.enabled and th.loss_prob > 0.0)
        """No UAV can be lost in a step: the physics kernel counts separations (its count is
        then the same as after the step's threats)."""
        self._hsub = 1
        if sim.backend == "numba":
            # the shared step's kernel runs in its physics-only mode for the whole episode
            # (under own beliefs the simulator never takes the shared path)
            sim._pari[nb.I_PHYS] = 1 if self._kernel_separation else 2
            self._hsub = int(sim._pari[nb.I_HSUB])
            self._dummy = np.zeros((c, m.nx, m.ny))  # the map arguments, unread
        self.last_links = np.zeros((n, n), dtype=bool)
        self._note_state(sim, 0)
        self.disagreement[0] = 0.0
        self._sync(sim)
        if sim.record:
            sim.rec["tpm_uav"] = np.zeros((steps + 1, n, c, m.nx, m.ny))
            sim.rec["tpm_uav"][0] = self.tpm
            sim.rec["regions_uav"] = np.zeros((steps + 1, n, c, m.nx, m.ny), dtype=np.int8)
            sim.rec["regions_uav"][0] = self.regions
            sim.rec["heard"] = np.zeros((steps + 1, n, n), dtype=np.int64)
            sim.rec["links"] = np.zeros((steps, n, n), dtype=bool)
            sim.rec["messages"] = np.zeros((steps, n), dtype=np.int64)
            sim.rec["bytes"] = np.zeros((steps, n), dtype=np.int64)

    # ------------------------------------------------------------------ bookkeeping
    def _note_state(self, sim: Simulator, t: int) -> None:
        self.pose_log[t, :, :2] = sim.uav_xy
        self.pose_log[t, :, 2] = sim.uav_heading
        self.alive_log[t] = sim.uav_alive
        for u in np.flatnonzero(sim.uav_alive).tolist():
            self.heard[u, u] = t

    def _sync(self, sim: Simulator) -> None:
        """The simulator's single-map attributes show UAV 0's belief (docs/model.md): views of
        UAV 0's arrays (made once: the fleet's arrays are updated in place)."""
        v = self._views0
        if v is None:
            v = self._views0 = (self.tpm[0], self.search_mask[0], self.regions[0])
        sim.tpm, sim.search_mask, sim.regions = v
        sim.active_rule = int(self.active_rule[0])

    _views0: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def note_plans(self, t: int, paths: list[np.ndarray | None]) -> None:
        """Each UAV's own planned path ([H + 1, 2] km, index 0 its position now) at step t:
        what its messages carry until it plans again."""
        self.plan_log[t] = list(paths)
        self.plans_noted = self.plans_noted or any(p is not None for p in paths)
        self.plan_len[:] = [0 if p is None else len(p) for p in paths]

    # ------------------------------------------------------------------ what a UAV sees
    def known_pose(self, u: int, v: int, t: int) -> tuple[np.ndarray, float, bool]:
        """Where UAV u believes UAV v is at step t: v's pose at the last step u heard of it,
        moved along the plan v sent with it (the plan v made the step before) while that plan
        reaches step t."""
        s = int(self.heard[u, v])
        xy = self.pose_log[s, v, :2].copy()
        h = float(self.pose_log[s, v, 2])
        alive = bool(self.alive_log[s, v])
        # the message of step s carried the plan v made at step s - 1 (index 1: its pose at s)
        plan = self.plan_log[s - 1][v] if s >= 1 else None
        k = t - s + 1
        if t > s and plan is not None and alive and k < len(plan):
            xy = np.asarray(plan[k], dtype=float).copy()
            d = xy - np.asarray(plan[k - 1], dtype=float)
            if d[0] != 0.0 or d[1] != 0.0:
                h = math.atan2(float(d[1]), float(d[0]))
        return xy, h, alive

    def observe(self, sim: Simulator, u: int, with_truth: bool = False) -> Observation:
        """UAV u's picture: its own map, mask, regions, contacts and threats; its own pose; of
        the others what it last heard (:meth:`known_pose`)."""
        t = sim.t
        n = self.n
        xy = sim.uav_xy.copy()
        hd = sim.uav_heading.copy()
        alive = sim.uav_alive.copy()
        feas = sim.feasible().copy()
        stale = [v for v in range(n) if v != u and self.heard[u, v] < t]
        if stale:
            for v in stale:
                xy[v], hd[v], alive[v] = self.known_pose(u, v, t)
            rows = np.array(stale)
            feas[rows] = _feasible(sim, rows, xy[rows], hd[rows])
        truth = None
        if with_truth:
            truth = Truth(
                readonly(sim.targets.xy.copy()),
                readonly(sim.targets.cls.copy()),
                readonly(sim.first_found >= 0),
                readonly(sim.first_detected >= 0),
            )
        return Observation(
            step=t,
            tpm=readonly(self.tpm[u]),
            search_mask=readonly(self.search_mask[u].copy()),
            regions=readonly(self.regions[u]),
            active_rule=int(self.active_rule[u]),
            uav_xy=readonly(xy),
            uav_heading=readonly(hd),
            uav_alive=readonly(alive),
            feasible=readonly(feas),
            contacts=tuple(self.contacts[u]),
            threats=readonly(sim.threats(self.contacts[u])),
            truth=truth,
        )

    # ------------------------------------------------------------------ the step
    def step(self, sim: Simulator, actions: np.ndarray) -> StepInfo:
        """One step of the fleet under own beliefs (the module's docstring)."""
        t = sim.t
        step = t + 1
        exchange = step % self.spec.period == 0
        u_loss = None  # no draws without loss: a uniform is never below 0 (the same links)
        if exchange and self.spec.loss > 0.0:
            u_loss = self._loss_draws()
        if sim.backend == "numba":
            cells, reads = self._physics_numba(sim, actions)
            self._pre_numba(sim, step, cells, reads, exchange, u_loss)
        else:
            cells, reads = self._physics_numpy(sim, actions)
            self._pre_numpy(sim, step, cells, reads, exchange, u_loss)
        delivered = self.last_links
        alive = sim.uav_alive  # the UAVs alive when they sensed (threats come after)
        if sim.backend == "numba":
            nnew = self._beliefs_numba(sim, step, alive)
        else:
            self._beliefs_numpy(sim, step, self.h_prev, self.h_new, alive)
            nnew = int(self.n_new.sum())
        info = _step_info()
        if nnew:
            self._declare(sim, step, info)
        if self.spec.fusion == "consensus" and exchange and delivered.any():
            both = delivered & delivered.T
            self.tpm[:] = consensus_round(self.tpm, metropolis_weights(both), alive)
        if sim.contacts and sim.scenario.threats.enabled:
            sim._threat_check(info)  # eq 20 on the fleet's contacts, after the declarations
        if not self._kernel_separation or sim.backend != "numba":
            sim._update_separation()
        sim.t = step
        sim.found_series[step] = sim.found_series[t] + sum(
            1 for c in info.new_contacts if c.kind == "true")
        if nnew or sim.backend != "numba":  # else the physics kernel counted them
            sim.detected_series[step] = int((sim.first_detected >= 0).sum())
        sim.false_series[step] = sim.false_contacts
        cnb.measures_nb(self.tpm, sim.uav_alive, self.heard, step, self.disagreement,
                        self.staleness, self.staleness_max)
        self._sync(sim)
        sim.sensed_cells = self.log_cells[step] if sim.backend == "numba" else cells
        if sim.record:
            r = sim.rec
            r["sensed"][t] = cells
            r["reading"][t] = reads
            r["rule_update"][t] = info.rule_update
            r["rule_id"][t] = info.rule
            r["action"][t] = self._acts
            r["tpm_predicted"][t] = self.pred0
            r["tpm_uav"][step] = self.tpm
            r["regions_uav"][step] = self.regions
            r["heard"][step] = self.heard
            r["links"][t] = delivered
            r["messages"][t] = self._msgs_now
            r["bytes"][t] = self._bytes_now
            sim._record_state(step)
        return info

    def _loss_draws(self) -> np.ndarray:
        """This exchange's [N, N] uniforms of the ``comms`` stream (drawn in blocks of
        exchanges: the same numbers as one draw per exchange)."""
        if self._u_next >= len(self._u_block):
            self._u_block = self._rng.random((self._u_chunk, self.n, self.n))
            self._u_next = 0
        u = self._u_block[self._u_next]
        self._u_next += 1
        return u

    def _pre_numpy(self, sim: Simulator, step: int, cells: np.ndarray, reads: np.ndarray,
                   exchange: bool, u_loss: np.ndarray | None) -> None:
        """The reference of :func:`~swarmsearch.core.comms_nb.own_pre_nb` up to the late
        readings (applied with the beliefs, :meth:`_beliefs_numpy`)."""
        self.log_cells[step] = cells
        self.log_reads[step] = reads
        self.cum_reads[step] = self.cum_reads[step - 1] + (reads >= 0).sum(axis=(1, 2))
        self.h_prev = self.heard.copy()
        self._note_state(sim, step)  # a live UAV knows its own readings of this step
        self._msgs_now = np.zeros(self.n, dtype=np.int64)
        self._bytes_now = np.zeros(self.n, dtype=np.int64)
        delivered = np.zeros((self.n, self.n), dtype=bool)
        if exchange:
            links = link_matrix(sim.uav_xy, sim.uav_alive, self.range_km)
            delivered = links & (u_loss >= self.spec.loss) if u_loss is not None else links
            m = sim.model
            consensus = self.spec.fusion == "consensus"
            heard, msgs, nbytes = flood(self.heard, delivered, self.spec.relay, self.cum_reads,
                                        self.plan_len, m.n_classes, m.nx * m.ny, consensus)
            if not consensus:
                self.heard = heard
            self._msgs_now, self._bytes_now = msgs, nbytes
        self._count(delivered, step, exchange)
        if self.spec.fusion == "readings":
            self.h_new = self.heard.copy()
        else:  # consensus: the maps mix, each UAV's readings stay its own
            self.h_new = self.h_prev.copy()
            np.fill_diagonal(self.h_new, np.diag(self.heard))
            for u, v in zip(*np.nonzero(delivered), strict=True):
                self.heard[v, u] = step  # a message tells its receiver the sender's pose

    def _count(self, delivered: np.ndarray, step: int, exchange: bool) -> None:
        self.last_links = delivered
        self.links_series[step] = int(delivered.sum())
        self.messages += self._msgs_now
        self.bytes += self._bytes_now
        self.exchanges += int(exchange)

    def _pre_numba(self, sim: Simulator, step: int, cells: np.ndarray, reads: np.ndarray,
                   exchange: bool, u_loss: np.ndarray | None) -> None:
        m = sim.model
        f, c = self.log_cells.shape[2], m.n_classes
        while self._own_pre(sim, step, cells, reads, exchange, u_loss) < 0:
            self._late_capacity(step, self.heard, f, c)
        self.exchanges += int(exchange)
        self.last_links = self._delivered
        if sim.record:
            self._msgs_now, self._bytes_now = self._msgs.copy(), self._bytes.copy()
            self.last_links = self._delivered.copy()

    def _own_pre(self, sim: Simulator, step: int, cells: np.ndarray, reads: np.ndarray,
                 exchange: bool, u_loss: np.ndarray | None) -> int:
        headings = self.headings
        return cnb.own_pre_nb(
            step, cells, reads, sim.uav_xy, sim.uav_heading, sim.uav_alive, self.log_cells,
            self.log_reads, self.cum_reads, self.pose_log, self.alive_log, self.heard,
            self.h_prev, self.h_new, exchange, self.range_km,
            u_loss if u_loss is not None else self._no_loss, self.spec.loss, self.spec.relay,
            self._readings, self._map_msg_bytes,
            self.plan_len, self._delivered, self._msgs, self._bytes, self._src,
            self.tpm, sim._powers, sim._exclusion, self.det, self.miss, self.touched,
            self.n_touched, self.rows,
            self.layers if headings else self._no_layers,
            self.usum if headings else self.tpm, sim._courant if headings else self._no_c,
            self._hsub, headings, self.messages, self.bytes, self.links_series)

    _msgs_now = np.zeros(0, dtype=np.int64)
    _bytes_now = np.zeros(0, dtype=np.int64)
    _acts = np.zeros(0, dtype=np.int64)

    # ------------------------------------------------------------------ physics
    def _physics_numba(self, sim: Simulator, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shared compiled step in its physics-only mode (``pari[I_PHYS]``): the moves, the
        footprints, the readings and the first detections, no map, no declarations and no
        threats; the separation counts too unless threats can down a UAV (then they come after
        the beliefs, as the shared step does them after its declarations)."""
        acts = sim._kernel_actions(actions)
        ret = nb.sim_step_nb(acts, self._dummy, self._dummy, sim._layers, sim._usum,
                             sim._threats, sim._fp, sim._ip, sim._bp)
        if ret < 0:
            raise sim._bad_actions(actions)
        cnt = sim._cnt
        cnt[nb.C_T] -= 1  # the step is finished by OwnBeliefs.step
        sim._feasible_at = int(cnt[nb.C_T]) + 1
        sim._sensed_stale = True
        self._acts = sim._acts.copy() if sim.record else sim._acts
        return sim._cells, sim._reads  # the pool's: own_pre_nb copies them into the log

    def _physics_numpy(self, sim: Simulator, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The NumPy reference step's physics (:meth:`Simulator._move_and_read_numpy`) and the
        fleet's first detections."""
        acts, cells, readings = sim._move_and_read_numpy(actions)
        sim._note_detections(cells, readings, sim.t + 1)
        self._acts = acts
        return cells, readings

    # ------------------------------------------------------------------ beliefs
    def _late_capacity(self, step: int, h_prev: np.ndarray, f: int, c: int) -> None:
        lag = int(step - h_prev.min())
        need = self.n * f * c * max(1, lag)
        if self.touched.shape[1] < need:
            self.touched = np.zeros((self.n, need), dtype=np.int64)

    def _beliefs_numba(self, sim: Simulator, step: int, alive: np.ndarray) -> int:
        """:func:`~swarmsearch.core.comms_nb.own_post_nb` (the ``paper`` and ``diffusion``
        predictions first, in NumPy into each map: the same bits as the compiled step's);
        returns the contacts declared."""
        sc = sim.scenario
        if not self.headings:
            for u in np.flatnonzero(alive).tolist():
                self.tpm[u] = self._predict_other(sim, u, step, self.h_prev, self.h_new)
        nnew = cnb.own_post_nb(
            step, self.tpm, self.log_cells[step], self.log_reads[step],
            self.h_prev, self.h_new, alive, sim._powers, sim._exclusion,
            sc.tpm.confirm_threshold, sc.prior.background, self.search_mask, self.handoff,
            self.n_handoff, self.new_c, self.new_p, self.n_new, self.det, self.miss,
            self.touched, self.n_touched, self.rows, self.pred0, sim.record)
        return int(nnew)

    def _predict_other(self, sim: Simulator, u: int, step: int, h_prev: np.ndarray,
                       h_new: np.ndarray) -> np.ndarray:
        """The ``paper`` or ``diffusion`` prediction of UAV u's map (NumPy, the same bits as
        the compiled step's); ``paper`` keeps the cells u gets a reading of this step."""
        sc = sim.scenario
        if sc.tpm.prediction == "paper":
            rows = [w for w in range(self.n) if h_prev[u, w] < step <= h_new[u, w]]
            ncls = int(self.tpm.shape[1])
            sensed = np.zeros(self.tpm.shape[1:], dtype=bool)
            for w in rows:
                cw, rw = self.log_cells[step, w], self.log_reads[step, w]
                for k in range(ncls):
                    sel = (cw[:, 0] >= 0) & (rw[:, k] >= 0)
                    sensed[k, cw[sel, 0], cw[sel, 1]] = True
            return predict_paper(self.tpm[u], sensed, sc.tpm.tau1)
        return predict_diffusion(self.tpm[u], sim._q)

    def _beliefs_numpy(self, sim: Simulator, step: int, h_prev: np.ndarray, h_new: np.ndarray,
                       alive: np.ndarray) -> None:
        """The NumPy reference of :meth:`_beliefs_numba` (the kernels of :mod:`.comms_nb`)."""
        m, sc = sim.model, sim.scenario
        nx, ny = m.nx, m.ny
        excl = sim._exclusion
        pd, pf, pw = m.pd, m.pf, sim._powers
        bg = sc.prior.background
        thr = sc.tpm.confirm_threshold
        for u in np.flatnonzero(alive).tolist():
            codes: list[int] = []

            def batch(p: np.ndarray, s: int, u: int = u, codes: list[int] = codes) -> np.ndarray:
                rows = [w for w in range(self.n) if h_prev[u, w] < s <= h_new[u, w]]
                if not rows:
                    return p
                cw, rw = self.log_cells[s, rows], self.log_reads[s, rows]
                for i, fi, k in zip(*np.nonzero(rw >= 0), strict=True):
                    codes.append(int((k * nx + cw[i, fi, 0]) * ny + cw[i, fi, 1]))
                return bayes_update_sparse(p, cw, rw, pd, pf, pw, exclusion=excl)

            p = self.tpm[u].copy()
            for s in range(int(h_prev[u].min()) + 1, step):
                p = batch(p, s)
            self.tpm[u] = p
            if self.headings:
                pred = predict_headings(self.tpm[u], self.layers[u], sim._courant)
            else:
                pred = self._predict_other(sim, u, step, h_prev, h_new)
            for h_ in range(int(self.n_handoff[u])):
                k, ci, cj = self.handoff[u, h_].tolist()
                sl = (k, slice(max(0, ci - 1), ci + 2), slice(max(0, cj - 1), cj + 2))
                pred[sl] = np.minimum(pred[sl], bg)
            post = batch(pred, step)
            if post is pred:
                post = pred.copy()
            if u == 0 and sim.record:
                self.pred0[:] = pred
            nnew = 0
            nho = 0
            mask = self.search_mask[u]
            for code in sorted(set(codes)):
                k, rest = divmod(code, nx * ny)
                i, j = divmod(rest, ny)
                if not (post[k, i, j] >= thr and mask[k, i, j]):
                    continue
                self.new_c[u, nnew] = (k, i, j)
                self.new_p[u, nnew] = post[k, i, j]
                nnew += 1
                self.handoff[u, nho] = (k, i, j)
                nho += 1
                mask[k, max(0, i - 1):i + 2, max(0, j - 1):j + 2] = False
            self.n_new[u] = nnew
            self.n_handoff[u] = nho
            self.tpm[u] = post

    # ------------------------------------------------------------------ the fleet's view
    def _declare(self, sim: Simulator, step: int, info: StepInfo) -> None:
        """The UAVs' new contacts in UAV order: one fleet contact per (class, cell) declared at
        this step (the others merged into it), judged against the truth as the shared step
        judges (true, duplicate or false); then each UAV's rules on its own map."""
        m = sim.model
        cell = m.cell_km
        rules = sim.scenario.association.enabled and sim.scenario.association.rules
        fleet_now: dict[tuple[int, int, int], Contact] = {}
        for u in range(self.n):
            for z in range(int(self.n_new[u])):
                k, i, j = (int(x) for x in self.new_c[u, z])
                p = float(self.new_p[u, z])
                self.declarations[u] += 1
                first = fleet_now.get((k, i, j))
                if first is None:
                    first = sim.judge_contact(k, i, j, step, p)
                    fleet_now[(k, i, j)] = first
                    sim.contacts.append(first)
                    info.new_contacts.append(first)
                else:
                    self.merged += 1
                contact = Contact(k, (i, j), ((i + 0.5) * cell, (j + 0.5) * cell), step, p,
                                  first.target, first.kind)
                if first.target >= 0 and self.uav_first_found[u, first.target] < 0:
                    self.uav_first_found[u, first.target] = step
                self.contacts[u].append(contact)
                if rules:
                    self._apply_rules(sim, u, contact, info)

    def _apply_rules(self, sim: Simulator, u: int, contact: Contact, info: StepInfo) -> None:
        """:meth:`Simulator.fire_rules` on UAV u's map, regions and contacts."""
        fired = sim.fire_rules(contact, info, self.contacts[u], self.tpm[u])
        if fired is None:
            return
        self.tpm[u], self.regions[u], self.active_rule[u], names = fired
        if u == 0:
            for name in names:
                sim.rule_events.append({"step": contact.step, "rule": name, "uav": u,
                                        "contact": len(self.contacts[u]) - 1})

    # ------------------------------------------------------------------ measures
    def summary(self, steps: int) -> dict:
        """The ``comms`` block of ``summary.json`` (docs/cli.md)."""
        n = self.n
        per = max(1, n * steps)
        sp = self.spec
        return {
            "belief": "own",
            "fusion": sp.fusion,
            "range_km": (None if math.isinf(self.range_km) else self.range_km),
            "relay": sp.relay,
            "loss": sp.loss,
            "period": sp.period,
            "exchanges": int(self.exchanges),
            "messages": self.messages.tolist(),
            "bytes": self.bytes.tolist(),
            "messages_per_uav_step": float(self.messages.sum() / per),
            "bytes_per_uav_step": float(self.bytes.sum() / per),
            "disagreement_mean": float(self.disagreement[1:steps + 1].mean()) if steps else 0.0,
            "disagreement_final": float(self.disagreement[steps]),
            "staleness_mean": float(self.staleness[1:steps + 1].mean()) if steps else 0.0,
            "staleness_max": int(self.staleness_max[: steps + 1].max()),
            "declarations": self.declarations.tolist(),
            "merged_declarations": int(self.merged),
            "uav_first_found_step": [[int(s) if s >= 0 else None for s in row]
                                     for row in self.uav_first_found],
            "map_bytes_per_uav": int(self.map_bytes()),
        }

    def map_bytes(self) -> int:
        """Memory of one UAV's belief: its map (predicted and updated in place), mask, regions
        and (``headings``) its heading shares and their sums."""
        n = self.n
        b = self.tpm.nbytes + self.search_mask.nbytes + self.regions.nbytes
        if self.headings:
            b += self.layers.nbytes + self.usum.nbytes
        return b // n


HUGE_PAGE = 2 << 20


def _step_info() -> StepInfo:
    """A new :class:`~swarmsearch.core.sim.StepInfo` (imported on first use: the simulator
    imports this module; an import statement in the step cost ≈ 2 µs a step)."""
    global _StepInfo
    if _StepInfo is None:
        from .sim import StepInfo as cls
        _StepInfo = cls
    return _StepInfo()


_StepInfo: type[StepInfo] | None = None


def _one_block(parts: list[tuple[tuple[int, ...], np.dtype]]) -> list[np.ndarray]:
    """Arrays of the given shapes and dtypes, back to back in one allocation that starts on a
    2 MiB boundary and spans at least 4 MiB (so NumPy asks Linux for transparent huge pages):
    the fleet's maps and heading shares (≈ 1 MiB for four UAVs on paper-s2, the size of an L2
    cache) then sit in physically contiguous memory and spread evenly over the cache's sets;
    in scattered 4 KiB pages, whether they fit depends on where the pages land, and a step's
    cost varied by 30 % from one process to the next."""
    sizes = [int(np.prod(sh)) * np.dtype(dt).itemsize for sh, dt in parts]
    total = sum((z + 63) // 64 * 64 for z in sizes)
    raw = np.empty(max(total, 4 << 20) + HUGE_PAGE, dtype=np.uint8)
    off = (-raw.ctypes.data) % HUGE_PAGE
    out = []
    for (sh, dt), z in zip(parts, sizes, strict=True):
        out.append(raw[off:off + z].view(dt).reshape(sh))
        off += (z + 63) // 64 * 64
    return out


def _feasible(sim: Simulator, rows: np.ndarray, xy: np.ndarray, hd: np.ndarray) -> np.ndarray:
    """The feasible actions of UAVs ``rows`` at poses (xy, hd): the others' as a UAV believes."""
    m = sim.model
    step = m.step_km[rows]
    if m.grid:
        return kin.grid_feasible(xy, hd, step, m.n_actions, m.motion, m.airspace, m.allow_stay)
    return kin.feasible_mask(xy, hd, step, m.turns, m.max_turn_rad, m.airspace)
