"""Targets and formations (Sec. 2.1, 4.1, Table 3): rigid formations at constant speed.

Each formation has a reference point (its start) moving at ``speed_kmh`` on a heading drawn per
episode; members keep their stations (distance, bearing drawn per episode, fixed in the world
frame) so every member moves with the formation's velocity and so at its speed.  A formation
reflects off the area's edges: when a step would take any member outside, the offending
velocity component is reversed first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import CLASSES, Range, Scenario


@dataclass
class TargetState:
    """Mutable truth of one episode.

    Attributes:
        ref_xy: [G, 2] formation reference points km.  vel: [G, 2] km/h.
        offset: [K, 2] member stations relative to their formation.  group: [K] formation index.
        cls: [K] class index (0 surface, 1 subsurface).  speed_kmh: [K].
    """

    ref_xy: np.ndarray
    vel: np.ndarray
    offset: np.ndarray
    group: np.ndarray
    cls: np.ndarray
    speed_kmh: np.ndarray

    @property
    def xy(self) -> np.ndarray:
        """[K, 2] member positions km."""
        return self.ref_xy[self.group] + self.offset

    def lead_surface_xy(self) -> np.ndarray:
        """[R, 2] the first surface member of each formation that has one (the report subjects)."""
        rows = [
            self.xy[np.flatnonzero((self.group == g) & (self.cls == 0))[0]]
            for g in range(self.ref_xy.shape[0])
            if ((self.group == g) & (self.cls == 0)).any()
        ]
        return np.array(rows, dtype=float).reshape(-1, 2)

    def copy(self) -> TargetState:
        return TargetState(
            self.ref_xy.copy(),
            self.vel.copy(),
            self.offset.copy(),
            self.group.copy(),
            self.cls.copy(),
            self.speed_kmh.copy(),
        )


def _draw(rng: np.random.Generator, v: Range) -> float:
    if isinstance(v, int | float):
        return float(v)
    return float(rng.uniform(v[0], v[1]))


def init_targets(sc: Scenario, rng: np.random.Generator, max_tries: int = 200) -> TargetState:
    """Draw headings and stations for every formation from the targets stream.

    Raises:
        ValueError: a formation's stations cannot be placed inside the area.
    """
    w, h = sc.area.width_km, sc.area.height_km
    refs, vels, offs, group, cls, speed = [], [], [], [], [], []
    for g, f in enumerate(sc.formations):
        hd = (
            rng.uniform(0.0, 2 * math.pi)
            if f.heading_deg == "random"
            else math.radians(f.heading_deg)
        )
        refs.append(f.start_km)
        vels.append((f.speed_kmh * math.cos(hd), f.speed_kmh * math.sin(hd)))
        for j, m in enumerate(f.members):
            for _ in range(max_tries):
                d = _draw(rng, m.distance_km)
                b = math.radians(_draw(rng, m.bearing_deg))
                o = (d * math.cos(b), d * math.sin(b))
                x, y = f.start_km[0] + o[0], f.start_km[1] + o[1]
                if 0.0 <= x < w and 0.0 <= y < h:
                    break
            else:
                raise ValueError(
                    f"formations.{g}.members.{j}: no station inside the area "
                    f"after {max_tries} draws"
                )
            offs.append(o)
            group.append(g)
            cls.append(CLASSES.index(m.target_class))
            speed.append(f.speed_kmh)
    return TargetState(
        np.array(refs, float),
        np.array(vels, float),
        np.array(offs, float),
        np.array(group, np.int64),
        np.array(cls, np.int64),
        np.array(speed, float),
    )


def move_targets(ts: TargetState, dt_h: float, width_km: float, height_km: float) -> None:
    """Advance every formation one step in place, reflecting at the area's edges."""
    eps = 1e-9
    for g in range(ts.ref_xy.shape[0]):
        members = ts.offset[ts.group == g]
        for axis, hi in ((0, width_km), (1, height_km)):
            new = ts.ref_xy[g, axis] + ts.vel[g, axis] * dt_h + members[:, axis]
            if (new < 0.0).any() or (new >= hi - eps).any():
                ts.vel[g, axis] = -ts.vel[g, axis]
        ts.ref_xy[g] += ts.vel[g] * dt_h


def member_cells(ts: TargetState, cell_km: float, nx: int, ny: int) -> np.ndarray:
    """[K, 2] the cell of each member (members never leave the area; the clip guards the edge).
    The clip as np.maximum and np.minimum in place: the same integers, without np.clip's
    conversions of its bounds (~4 µs of every step's log score)."""
    ij = np.floor(ts.xy / cell_km).astype(np.int64)
    np.maximum(ij, 0, out=ij)
    np.minimum(ij, (nx - 1, ny - 1), out=ij)
    return ij


def occupancy(ts: TargetState, cell_km: float, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """([C, nx, ny] bool occupancy, [K, 2] member cells)."""
    ij = member_cells(ts, cell_km, nx, ny)
    occ = np.zeros((len(CLASSES), nx, ny), dtype=bool)
    occ[ts.cls, ij[:, 0], ij[:, 1]] = True
    return occ, ij
