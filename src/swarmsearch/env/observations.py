"""Observation arrays of the environments, built from the core's :class:`Observation`.

Every observation is a float32 array of planes over the grid, ``[channels, nx, ny]`` (plane
index ``[c, m, n]`` is cell (m, n): x east along axis 1, y north along axis 2), all values in
[0, 1].  Scalars (position, heading, time) are constant planes, so that a convolutional policy
sees them beside the map.

Per-agent observation (PettingZoo, one per UAV), ``AGENT_CHANNELS`` = 15 planes:

====  =====================================================================================
0-1   TPM, surface and subsurface layer (the posterior after the steps so far)
2-3   search mask per layer: 1 where revenue still counts, 0 on cells explained by a contact
4-5   region code of the selected association rule per layer / 3 (0 none, 1/3 hp, 2/3 lp, 1 mp)
6     threat: 1 on cells whose centre lies inside a threat disk (eq 20)
7     own cell: 1 on the cell under this UAV (all 0 while it is in the turning margin or lost)
8     other UAVs: number of other live UAVs over each cell / (N - 1)
9-10  own x, y: (x - xmin) / (xmax - xmin) over the airspace (area plus margin), same for y
11-12 own heading: (cos h + 1) / 2, (sin h + 1) / 2, h counter-clockwise from east
13    own alive: 1 alive, 0 lost
14    time: steps done / episode steps
====  =====================================================================================

Centralised observation (the Gymnasium env's, and the PettingZoo env's ``state()``),
``8 + 6·N`` planes: planes 0-6 as above, then for each UAV i the six planes
[cell, x, y, cos, sin, alive] (its planes 7 and 9-13 above) at ``7 + 6i ... 12 + 6i``, then
time last.

Own beliefs (``[comms] belief = "own"``, docs/model.md "Communication"): agent i's planes
0-6 come from UAV i's own belief (``sim.own``: its map, search mask, rule regions and the threat
disks around its own contacts), plane 8 counts the other UAVs where UAV i believes they are (the
pose and alive flag of the last step it heard of each, ``heard`` and ``pose_log``, moved along
the plan that UAV sent when planners note plans: :meth:`OwnBeliefs.known_pose`), and planes 7
and 9-14 are its own true state as under the shared belief.  That is, row i of
:meth:`ObservationBuilder.agents` on ``sim.observe(uav=i)`` (:meth:`agents_own_numpy`, the
reference); :meth:`ObservationBuilder.agents_own` builds all N at once (one gather for the
believed poses, the static planes cached per UAV, one compiled call).  In full contact every
UAV's belief is the shared one and the planes are the shared env's bit for bit.

Speed: the planes that change only when a contact is declared (search mask, region codes,
threat disk) are cached per episode (:meth:`ObservationBuilder.static_planes`), and the
per-agent views are filled by one compiled call (:func:`fill_agents_nb`) that writes the same
float32 values as the NumPy reference :meth:`ObservationBuilder.agents_numpy`
(tests/test_env.py checks them equal).  Every call returns new arrays: an observation kept by
a replay buffer is never overwritten by a later step.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from ..core.model import SearchModel
from ..core.rules import cell_centres
from ..core.state import Observation

if TYPE_CHECKING:
    from ..core.sim import Simulator

SHARED_CHANNELS = 7
"""Planes shared by every view: TPM (2), search mask (2), regions (2), threat (1)."""
UAV_CHANNELS = 6
"""Planes describing one UAV in the centralised view: cell, x, y, cos h, sin h, alive."""
AGENT_CHANNELS = SHARED_CHANNELS + 8
CHANNEL_NAMES: tuple[str, ...] = (
    "tpm_surface",
    "tpm_subsurface",
    "mask_surface",
    "mask_subsurface",
    "region_surface",
    "region_subsurface",
    "threat",
    "own_cell",
    "others",
    "own_x",
    "own_y",
    "own_cos",
    "own_sin",
    "own_alive",
    "time",
)


def state_channels(n_uavs: int) -> int:
    """Planes of the centralised observation for ``n_uavs`` UAVs."""
    return SHARED_CHANNELS + UAV_CHANNELS * n_uavs + 1


class ObservationBuilder:
    """Turns a core :class:`Observation` into the environment's arrays (no simulation here).

    Args:
        model: the scenario's static model.
        steps: the episode length (for the time plane).
    """

    def __init__(self, model: SearchModel, steps: int):
        self.model = model
        self.steps = int(steps)
        cx, cy = cell_centres(model.nx, model.ny, model.cell_km)
        self._cx, self._cy = cx, cy
        x0, x1, y0, y1 = model.airspace
        self._lo = np.array([x0, y0])
        self._span = np.array([x1 - x0, y1 - y0])
        self._static: np.ndarray | None = None
        self._static_key: tuple | None = None
        self._static_regions: np.ndarray | None = None
        self._own_static: np.ndarray | None = None
        self._own_key: np.ndarray | None = None
        self._own_mask: np.ndarray | None = None
        self._own_regions: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the cached static planes (a new episode starts)."""
        self._static = None
        self._static_key = None
        self._static_regions = None
        self._own_static = None
        self._own_key = None
        self._own_mask = None
        self._own_regions = None

    def static_planes(self, obs: Observation) -> np.ndarray:
        """[5, nx, ny] float32 planes 2-6 (search mask, region codes / 3, threat), cached.

        They change only when a contact is declared (which is when masks, rules and threats
        change), so the cache is keyed by the contacts and the active rule, and checked
        against the region codes (a new episode may start with the same, empty, contacts).
        Read-only: copy before writing.
        """
        key = (obs.contacts, obs.active_rule)
        if (
            self._static is None
            or self._static_regions is None
            or key != self._static_key
            or not np.array_equal(obs.regions, self._static_regions)
        ):
            m = self.model
            st = np.empty((5, m.nx, m.ny), dtype=np.float32)
            st[0:2] = obs.search_mask
            st[2:4] = obs.regions
            st[2:4] *= np.float32(1.0 / 3.0)
            st[4] = self.threat_cells(obs)
            st.flags.writeable = False
            self._static, self._static_key = st, key
            self._static_regions = np.array(obs.regions)
        return self._static

    def static_planes_own(self, sim: Simulator) -> np.ndarray:
        """[N, 5, nx, ny] float32: :meth:`static_planes` of every UAV's own belief (own
        beliefs), cached per UAV.

        A UAV's row is rebuilt when its contacts or its active rule changed, or its search
        mask or region codes differ from the cached ones (compared for all UAVs at once).
        Read-only: copy before writing.
        """
        own = sim.own
        assert own is not None
        m = self.model
        n = own.n
        key = np.array([[len(c) for c in own.contacts], own.active_rule.tolist()])
        if self._own_static is None or self._own_key is None or self._own_mask is None \
                or self._own_regions is None:
            redo = np.arange(n)
            st = np.empty((n, 5, m.nx, m.ny), dtype=np.float32)
            self._own_mask = np.array(own.search_mask)
            self._own_regions = np.array(own.regions)
        else:
            changed = (key != self._own_key).any(axis=0)
            changed |= (own.search_mask != self._own_mask).any(axis=(1, 2, 3))
            changed |= (own.regions != self._own_regions).any(axis=(1, 2, 3))
            redo = np.flatnonzero(changed)
            if not redo.size:
                return self._own_static
            st = self._own_static.copy()  # a view handed out earlier stays as it was
        for u in redo.tolist():  # only the UAVs whose declarations or rules changed
            st[u, 0:2] = own.search_mask[u]
            st[u, 2:4] = own.regions[u]
            st[u, 2:4] *= np.float32(1.0 / 3.0)
            st[u, 4] = self._threat_disks(sim.threats(own.contacts[u]))
            self._own_mask[u] = own.search_mask[u]
            self._own_regions[u] = own.regions[u]
        st.flags.writeable = False
        self._own_static, self._own_key = st, key
        return st

    # ----------------------------------------------------------------- pieces
    def shared(self, obs: Observation) -> np.ndarray:
        """[7, nx, ny] float32: TPM, search mask, region codes, threat cells."""
        m = self.model
        out = np.empty((SHARED_CHANNELS, m.nx, m.ny), dtype=np.float32)
        out[0:2] = obs.tpm
        out[2:7] = self.static_planes(obs)
        return out

    def threat_cells(self, obs: Observation) -> np.ndarray:
        """[nx, ny] bool: cells whose centre lies inside a threat disk (eq 20)."""
        return self._threat_disks(obs.threats)

    def _threat_disks(self, threats: np.ndarray) -> np.ndarray:
        th = np.asarray(threats)
        if not len(th):
            return np.zeros((self.model.nx, self.model.ny), dtype=bool)
        d2 = (self._cx[None] - th[:, 0, None, None]) ** 2 + (
            self._cy[None] - th[:, 1, None, None]
        ) ** 2
        return (d2 <= th[:, 2, None, None] ** 2).any(axis=0)

    def uav_cells(self, obs: Observation) -> np.ndarray:
        """[N, 2] cell under each UAV, -1 outside the area or lost."""
        m = self.model
        ij = np.floor(np.asarray(obs.uav_xy) / m.cell_km).astype(np.int64)
        ok = (
            (ij[:, 0] >= 0)
            & (ij[:, 0] < m.nx)
            & (ij[:, 1] >= 0)
            & (ij[:, 1] < m.ny)
            & np.asarray(obs.uav_alive)
        )
        ij[~ok] = -1
        return ij

    def uav_scalars(self, obs: Observation) -> np.ndarray:
        """[N, 5] float32: x, y (airspace-normalised), (cos h+1)/2, (sin h+1)/2, alive."""
        h = np.asarray(obs.uav_heading)
        out = np.empty((len(h), 5), dtype=np.float32)
        out[:, 0:2] = (np.asarray(obs.uav_xy) - self._lo) / self._span
        out[:, 2] = np.cos(h)
        out[:, 3] = np.sin(h)
        out[:, 2:4] += 1.0
        out[:, 2:4] *= 0.5
        out[:, 4] = obs.uav_alive
        np.clip(out, 0.0, 1.0, out=out)
        return out

    # ----------------------------------------------------------------- views
    def agents(self, obs: Observation) -> np.ndarray:
        """[N, 15, nx, ny] float32: every UAV's own observation (see the module docstring).

        One compiled call (:func:`fill_agents_nb`); equal to :meth:`agents_numpy`."""
        m = self.model
        out = np.empty((m.n_uavs, AGENT_CHANNELS, m.nx, m.ny), dtype=np.float32)
        fill_agents_nb(
            out,
            np.asarray(obs.tpm),
            self.static_planes(obs),
            np.asarray(obs.uav_xy, dtype=float),
            np.asarray(obs.uav_heading, dtype=float),
            np.asarray(obs.uav_alive, dtype=np.bool_),
            self._lo,
            self._span,
            float(m.cell_km),
            float(min(1.0, obs.step / self.steps)),
        )
        return out

    def agents_numpy(self, obs: Observation) -> np.ndarray:
        """The NumPy reference of :meth:`agents`."""
        m = self.model
        n = m.n_uavs
        base = self.shared(obs)
        cells = self.uav_cells(obs)
        scal = self.uav_scalars(obs)
        live = cells[:, 0] >= 0
        count = np.zeros((m.nx, m.ny), dtype=np.float32)
        np.add.at(count, (cells[live, 0], cells[live, 1]), 1.0)
        out = np.empty((n, AGENT_CHANNELS, m.nx, m.ny), dtype=np.float32)
        out[:, :SHARED_CHANNELS] = base
        out[:, 7] = 0.0
        out[:, 8] = count
        for i in range(n):
            if live[i]:
                out[i, 7, cells[i, 0], cells[i, 1]] = 1.0
                out[i, 8, cells[i, 0], cells[i, 1]] -= 1.0
        out[:, 8] *= np.float32(1.0 / max(1, n - 1))
        out[:, 9:14] = scal[:, :, None, None]
        out[:, 14] = np.float32(min(1.0, obs.step / self.steps))
        return out

    def believed_poses(self, sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
        """Own beliefs: ([N, N, 2] km, [N, N] bool) where UAV u believes UAV v is and whether it
        believes v alive (row u); the diagonal is the true state.

        The pose of the last step u heard of v (``pose_log[heard[u, v], v]``), or v's true
        pose where u heard v this step; gathered at once.  Where planners noted plans
        (``own.plans_noted``), the stale pairs are moved along them by
        :meth:`OwnBeliefs.known_pose` (a loop over those pairs).
        """
        own = sim.own
        assert own is not None
        t = sim.t
        heard = own.heard
        stale = heard < t
        np.fill_diagonal(stale, False)
        cols = np.arange(own.n)[None, :]
        xy = np.where(stale[..., None], own.pose_log[heard, cols, :2], sim.uav_xy[None])
        alive = np.where(stale, own.alive_log[heard, cols], sim.uav_alive[None])
        if own.plans_noted:
            for u, v in zip(*np.nonzero(stale), strict=True):
                pxy, _, palive = own.known_pose(int(u), int(v), t)
                xy[u, v], alive[u, v] = pxy, palive
        return xy, alive

    def agents_own(self, sim: Simulator) -> np.ndarray:
        """[N, 15, nx, ny] float32 under own beliefs: agent i's planes from UAV i's belief (see
        the module docstring); equal to :meth:`agents_own_numpy`.  One compiled call
        (:func:`fill_agents_own_nb`) after the gather of the believed poses."""
        own = sim.own
        assert own is not None
        m = self.model
        seen_xy, seen_alive = self.believed_poses(sim)
        out = np.empty((m.n_uavs, AGENT_CHANNELS, m.nx, m.ny), dtype=np.float32)
        fill_agents_own_nb(
            out,
            own.tpm,
            self.static_planes_own(sim),
            np.ascontiguousarray(seen_xy, dtype=float),
            np.ascontiguousarray(seen_alive, dtype=np.bool_),
            np.asarray(sim.uav_xy, dtype=float),
            np.asarray(sim.uav_heading, dtype=float),
            np.asarray(sim.uav_alive, dtype=np.bool_),
            self._lo,
            self._span,
            float(m.cell_km),
            float(min(1.0, sim.t / self.steps)),
        )
        return out

    def agents_own_numpy(self, sim: Simulator) -> np.ndarray:
        """The reference of :meth:`agents_own`: row i of :meth:`agents_numpy` on UAV i's
        observation ``sim.observe(uav=i)`` (a fresh builder: no cache shared)."""
        ref = ObservationBuilder(self.model, self.steps)
        return np.stack([ref.agents_numpy(sim.observe(uav=u))[u]
                         for u in range(self.model.n_uavs)])

    def state(self, obs: Observation) -> np.ndarray:
        """[8 + 6N, nx, ny] float32: the centralised view (see the module docstring)."""
        m = self.model
        n = m.n_uavs
        out = np.empty((state_channels(n), m.nx, m.ny), dtype=np.float32)
        out[:SHARED_CHANNELS] = self.shared(obs)
        cells = self.uav_cells(obs)
        scal = self.uav_scalars(obs)
        for i in range(n):
            b = SHARED_CHANNELS + UAV_CHANNELS * i
            out[b] = 0.0
            if cells[i, 0] >= 0:
                out[b, cells[i, 0], cells[i, 1]] = 1.0
            out[b + 1 : b + UAV_CHANNELS] = scal[i, :, None, None]
        out[-1] = np.float32(min(1.0, obs.step / self.steps))
        return out


@njit(cache=True)
def pose_values_nb(v, x, y, h, alive_i, lo, span):
    """The values of planes 9–13 of one agent into ``v`` [5] float32: its position over the
    airspace, its heading's cosine and sine mapped to [0, 1], and alive, each clipped to [0, 1]
    (shared by :func:`_pose_planes_nb` and the vectorised env's views)."""
    half = np.float32(0.5)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    v[0] = np.float32((x - lo[0]) / span[0])
    v[1] = np.float32((y - lo[1]) / span[1])
    v[2] = np.float32(np.float32(np.float32(math.cos(h)) + one) * half)
    v[3] = np.float32(np.float32(np.float32(math.sin(h)) + one) * half)
    v[4] = one if alive_i else zero
    for z in range(5):
        v[z] = min(max(v[z], zero), one)


@njit(cache=True)
def _pose_planes_nb(o, x, y, h, alive_i, lo, span, tf):
    """Planes 9–14 of one agent's observation ``o``: :func:`pose_values_nb`, then the time
    fraction (float32)."""
    v = np.empty(5, dtype=np.float32)
    pose_values_nb(v, x, y, h, alive_i, lo, span)
    for z in range(5):
        o[9 + z] = v[z]
    o[14] = tf


@njit(cache=True)
def fill_agents_nb(out, tpm, static, xy, heading, alive, lo, span, cell, tfrac):
    """Every agent's planes into ``out`` [N, 15, nx, ny] float32 (see the module docstring).

    The same float32 operations as :meth:`ObservationBuilder.agents_numpy`: scalars are computed
    in float64, stored as float32, then shifted and halved in float32 and clipped to [0, 1].
    """
    n, _, nx, ny = out.shape
    cm = np.full(n, -1, dtype=np.int64)
    cn = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        a = np.int64(math.floor(xy[i, 0] / cell))
        b = np.int64(math.floor(xy[i, 1] / cell))
        if 0 <= a < nx and 0 <= b < ny and alive[i]:
            cm[i] = a
            cn[i] = b
    scale = np.float32(1.0 / max(1, n - 1))
    one = np.float32(1.0)
    zero = np.float32(0.0)
    tf = np.float32(tfrac)
    for i in range(n):
        o = out[i]
        for k in range(2):
            for m in range(nx):
                for q in range(ny):
                    o[k, m, q] = tpm[k, m, q]
        o[2:7] = static
        o[7] = zero
        o[8] = zero
        for j in range(n):
            if j != i and cm[j] >= 0:
                o[8, cm[j], cn[j]] += one
        if cm[i] >= 0:
            o[7, cm[i], cn[i]] = one
        for m in range(nx):
            for q in range(ny):
                o[8, m, q] *= scale
        _pose_planes_nb(o, xy[i, 0], xy[i, 1], heading[i], alive[i], lo, span, tf)


@njit(cache=True)
def fill_agents_own_nb(out, tpm, static, seen_xy, seen_alive, xy, heading, alive, lo, span, cell,
                       tfrac):
    """Own beliefs: every agent's planes into ``out`` [N, 15, nx, ny] float32, agent i's from
    UAV i's map ``tpm[i]`` and static planes ``static[i]``, the others where it believes them
    (``seen_xy[i]``, ``seen_alive[i]``), its own planes from its true pose (``xy``,
    ``heading``, ``alive``): the float32 operations of :func:`fill_agents_nb`, row by row."""
    n, _, nx, ny = out.shape
    scale = np.float32(1.0 / max(1, n - 1))
    one = np.float32(1.0)
    zero = np.float32(0.0)
    tf = np.float32(tfrac)
    for i in range(n):
        o = out[i]
        for k in range(2):
            for m in range(nx):
                for q in range(ny):
                    o[k, m, q] = tpm[i, k, m, q]
        o[2:7] = static[i]
        o[7] = zero
        o[8] = zero
        for j in range(n):
            if j == i or not seen_alive[i, j]:
                continue
            a = np.int64(math.floor(seen_xy[i, j, 0] / cell))
            b = np.int64(math.floor(seen_xy[i, j, 1] / cell))
            if 0 <= a < nx and 0 <= b < ny:
                o[8, a, b] += one
        a = np.int64(math.floor(xy[i, 0] / cell))
        b = np.int64(math.floor(xy[i, 1] / cell))
        if 0 <= a < nx and 0 <= b < ny and alive[i]:
            o[7, a, b] = one
        for m in range(nx):
            for q in range(ny):
                o[8, m, q] *= scale
        _pose_planes_nb(o, xy[i, 0], xy[i, 1], heading[i], alive[i], lo, span, tf)
