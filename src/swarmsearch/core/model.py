"""The static search model: everything about a scenario that does not change within an episode.

:class:`SearchModel` turns a validated :class:`~swarmsearch.config.Scenario` into arrays the
kernels use (grid, time step, motion limits, sensor likelihoods, footprint geometry).  Planners
receive it once; the per-step :class:`~swarmsearch.core.state.Observation` carries what changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..config import CLASSES, Scenario
from .kinematics import STAY_ACTION, grid_motion


@dataclass(frozen=True)
class SearchModel:
    """Static arrays derived from a scenario.

    Attributes:
        nx, ny: grid size L_x, L_y (eq 1).
        cell_km: side of a square cell.
        width_km, height_km: the search area [0, width] x [0, height].
        airspace: (xmin, xmax, ymin, ymax) km, the area plus the turning margin.
        dt_s: time step; one step moves the fastest UAV one cell (cell / v).
        n_uavs: N.
        step_km: [N] distance each UAV flies in one step (v_i · dt).
        speed_kmh: [N].
        altitude_km: [N].
        max_turn_rad: bound on the heading change per step.
        turns: [K] the discrete heading changes (rad) a planner may choose, ascending.
        pd, pf: [C] detection and false-alarm probability per class.
        carries: [N, C] bool, UAV i carries a sensor for class c.
        footprint_kind: "cell" or "swath".
        swath_km: [N] swath width d of eq 16 (cell side for "cell").
        footprint_size: F, the most cells one footprint may hold.
        steps: episode length T.
    """

    nx: int
    ny: int
    cell_km: float
    width_km: float
    height_km: float
    airspace: tuple[float, float, float, float]
    dt_s: float
    n_uavs: int
    step_km: np.ndarray
    speed_kmh: np.ndarray
    altitude_km: np.ndarray
    max_turn_rad: float
    turns: np.ndarray
    pd: np.ndarray
    pf: np.ndarray
    carries: np.ndarray
    footprint_kind: str
    swath_km: np.ndarray
    footprint_size: int
    steps: int
    min_separation_km: float
    comm_range_km: float
    tau_hp: float = 1.0
    """Rule factors of the hp / lp regions (eq 8-9), read by the utility's rule terms (eq 17)."""
    tau_lp: float = 0.5
    confirm_threshold: float = 0.9
    """Posterior at which a sensed cell is declared a contact (read by the declare objective)."""
    target_speed_kmh: float = 0.0
    """Speed the TPM's motion model assumes for the targets (how far a declared contact can
    have moved since; read by the declare objective)."""
    motion: str = "turns"
    """``turns`` (eq 12-15), ``grid4`` or ``grid8`` (moves between cell centres, see
    :data:`swarmsearch.core.kinematics.MOTIONS`).  A grid motion is expressed as D + 1 turns of
    360°/D from the UAV's last move (``kinematics.grid_motion``), so actions stay indices into
    ``turns``; ``kinematics.grid_absolute`` turns them into absolute directions."""
    allow_stay: bool = False
    """A grid motion with the stay action (``kinematics.STAY_ACTION``: move 0, keep the
    heading; its entry in ``turns`` is 0)."""

    @property
    def n_classes(self) -> int:
        return len(CLASSES)

    @property
    def n_actions(self) -> int:
        return int(self.turns.shape[0])

    @property
    def footprint_radius(self) -> int:
        """Half-width r of the (2r+1)² cell square a footprint is searched in."""
        return (math.isqrt(self.footprint_size) - 1) // 2

    @property
    def footprint_cells(self) -> int:
        """The most cells one footprint can actually hold (the simulator's F); see
        :func:`compact_footprint_capacity`."""
        return compact_footprint_capacity(self.footprint_kind, self.swath_km, self.cell_km)

    @cached_property
    def straight_action(self) -> int:
        """The action index whose heading change is closest to zero (a move, never the stay).
        Worked out once per model (the planners read it several times a decision)."""
        if self.allow_stay:
            return self.n_actions // 2
        return int(np.argmin(np.abs(self.turns)))

    @classmethod
    def from_scenario(cls, sc: Scenario) -> SearchModel:
        a, f = sc.area, sc.fleet
        cell = a.cell_km
        speeds = np.array([u.speed_kmh for u in sc.uavs], dtype=float)
        pd = np.zeros(len(CLASSES))
        pf = np.zeros(len(CLASSES))
        for s in sc.sensors.values():
            c = CLASSES.index(s.target_class)
            pd[c], pf[c] = s.pd, s.pf
        carries = np.zeros((len(sc.uavs), len(CLASSES)), dtype=bool)
        for i, u in enumerate(sc.uavs):
            for name in u.sensors:
                carries[i, CLASSES.index(sc.sensors[name].target_class)] = True
        alt = np.array([u.altitude_km for u in sc.uavs], dtype=float)
        if f.footprint.kind == "swath":
            fp = f.footprint
            swath = (
                2.0
                * alt
                * math.tan(math.radians(fp.gamma_deg))
                / math.sin(math.radians(fp.alpha_deg))
            )
        else:
            swath = np.full(len(sc.uavs), cell)
        return cls.build(
            nx=a.nx,
            ny=a.ny,
            cell_km=cell,
            width_km=a.width_km,
            height_km=a.height_km,
            margin_km=a.margin_km,
            speed_kmh=speeds,
            altitude_km=alt,
            max_turn_rad=math.radians(f.max_turn_deg),
            turn_choices=f.turn_choices,
            pd=pd,
            pf=pf,
            carries=carries,
            footprint_kind=f.footprint.kind,
            swath_km=np.asarray(swath, dtype=float),
            steps=sc.steps,
            min_separation_km=f.min_separation_km,
            comm_range_km=f.comm_range_km,
            tau_hp=sc.association.tau_hp,
            tau_lp=sc.association.tau_lp,
            confirm_threshold=sc.tpm.confirm_threshold,
            motion=f.motion or "turns",
            allow_stay=bool(f.allow_stay),
            target_speed_kmh=(
                sc.tpm.diffusion_speed_kmh
                if sc.tpm.diffusion_speed_kmh is not None
                else max((fm.speed_kmh for fm in sc.formations), default=0.0)
            ),
        )

    @classmethod
    def build(
        cls,
        *,
        nx: int,
        ny: int,
        cell_km: float,
        width_km: float,
        height_km: float,
        margin_km: float,
        speed_kmh: np.ndarray,
        altitude_km: np.ndarray,
        max_turn_rad: float,
        turn_choices: int,
        pd: np.ndarray,
        pf: np.ndarray,
        carries: np.ndarray,
        footprint_kind: str,
        swath_km: np.ndarray,
        steps: int,
        min_separation_km: float,
        comm_range_km: float,
        tau_hp: float,
        tau_lp: float,
        confirm_threshold: float = 0.9,
        target_speed_kmh: float = 0.0,
        motion: str = "turns",
        allow_stay: bool = False,
    ) -> SearchModel:
        """The one place the derived arrays are made: the time step (the fastest UAV flies one
        cell, dt = cell / v_max), each UAV's step length, the airspace box, the discrete turns
        and the footprint capacity.  Used by :meth:`from_scenario` and by ``api.build_model``."""
        dt_h = cell_km / float(speed_kmh.max())
        m = margin_km
        if motion != "turns":
            max_turn_rad, turn_choices = grid_motion(motion)
        elif allow_stay:
            raise ValueError("allow_stay applies to the grid motions (grid4, grid8) only")
        turns = np.linspace(-max_turn_rad, max_turn_rad, turn_choices)
        if allow_stay:
            turns[STAY_ACTION] = 0.0  # the stay keeps the heading
        return cls(
            nx=nx,
            ny=ny,
            cell_km=cell_km,
            width_km=width_km,
            height_km=height_km,
            airspace=(-m, width_km + m, -m, height_km + m),
            dt_s=dt_h * 3600.0,
            n_uavs=int(speed_kmh.shape[0]),
            step_km=speed_kmh * dt_h,
            speed_kmh=speed_kmh,
            altitude_km=altitude_km,
            max_turn_rad=max_turn_rad,
            turns=turns,
            pd=pd,
            pf=pf,
            carries=carries,
            footprint_kind=footprint_kind,
            swath_km=swath_km,
            footprint_size=footprint_capacity(footprint_kind, swath_km, cell_km),
            steps=steps,
            min_separation_km=min_separation_km,
            comm_range_km=comm_range_km,
            tau_hp=tau_hp,
            tau_lp=tau_lp,
            confirm_threshold=confirm_threshold,
            target_speed_kmh=target_speed_kmh,
            motion=motion,
            allow_stay=allow_stay,
        )

    @property
    def grid(self) -> bool:
        """True for the grid motions (``grid4``, ``grid8``)."""
        return self.motion != "turns"


def footprint_capacity(kind: str, swath_km: np.ndarray, cell_km: float) -> int:
    """Cells of the square searched for a footprint's cells, (2r+1)² (the planners' padding)."""
    if kind == "cell":
        return 1
    half = float(swath_km.max()) / 2.0
    r = int(math.ceil((half + cell_km) / cell_km)) + 1
    return (2 * r + 1) ** 2


def compact_footprint_capacity(kind: str, swath_km: np.ndarray, cell_km: float) -> int:
    """The most cells one footprint can hold: the F of the simulator's trace arrays.

    A swath footprint (eq 16) is the cells whose centre lies in a rectangle one cell long and
    b = d / cell cells wide (in cell units), plus the cell under the UAV.  Cell centres form the
    integer lattice, and a convex set K holds at most area(K) + perimeter(K)/2 + 1 lattice
    points (Pick's theorem on the lattice polygon conv(K ∩ Z²), whose area and perimeter are at
    most K's), so at most b + (1 + b) + 1 = 2b + 2 centres, plus the cell under the UAV:
    ⌊2b + 2⌋ + 1.  A 2-cell swath (h = 1 km, α = 70°, γ = 25°): 6 cells, against 49 in the square.
    """
    if kind == "cell":
        return 1
    b = float(swath_km.max()) / cell_km
    bound = int(math.floor(2.0 * b + 2.0 + 1e-9)) + 1
    return min(bound, footprint_capacity(kind, swath_km, cell_km))
