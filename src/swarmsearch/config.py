"""Scenario configuration: typed, frozen, validated data that serialises back to TOML.

A scenario file is TOML.  :func:`load_scenario` accepts a built-in name (``paper-s2``) or a path,
validates the whole file at once and raises :class:`ScenarioError` listing every problem with its
dotted path and the offending value.  Constructors store; validation lives here, in one place.
Unknown keys are errors everywhere (``extra="forbid"``).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

CLASSES: tuple[str, ...] = ("surface", "subsurface")
"""Target classes, in TPM layer order (layer 0 surface, layer 1 subsurface)."""

MAX_KM = 10_000.0
"""Largest length anywhere in a scenario (km): beyond it the flat km frame is meaningless."""
MAX_UAVS = 1_000
"""Largest fleet a scenario may hold (validation is linear in the fleet; planning cost too)."""
MAX_TARGETS = 1_000
"""Largest number of formation members (targets) over all formations."""

MIN_STATION_SHARE = 0.2
"""Least share of a member's (distance, bearing) range that must fall inside the area: the
episode draws a station up to 200 times (core/targets.py), so 0.8**200 ~ 1e-19 is the chance a
feasible formation fails."""
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._+-]*$"
"""A scenario name: it becomes part of file and directory names."""

UNITS: dict[str, str] = {"_kmh": "km/h", "_km": "km", "_deg": "degrees", "_s": "s"}
"""Unit of a field by the suffix of its name (the naming convention of every scenario field)."""


def unit_of(path: str) -> str:
    """The unit of a dotted field path by its name's suffix (``"uavs.0.speed_kmh"`` -> km/h)."""
    name = next((p for p in reversed(path.split(".")) if not p.isdigit()), "")
    return next((u for suffix, u in UNITS.items() if name.endswith(suffix)), "")


def finite(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    unit: str = "",
) -> AfterValidator:
    """Field metadata: a finite number in a range, with the unit in every message.

    Use as ``Annotated[float, finite(gt=0, le=MAX_KM, unit="km")]``.  (Every model of this
    module also refuses NaN and ±inf for any float, including inside tuples: ``allow_inf_nan``.)
    """
    u = f" {unit}" if unit else ""

    def check(v: float) -> float:
        if not math.isfinite(v):
            raise ValueError(f"must be a finite number{u}")
        if ge is not None and v < ge:
            raise ValueError(f"must be >= {ge:g}{u}")
        if gt is not None and v <= gt:
            raise ValueError(f"must be > {gt:g}{u}")
        if le is not None and v > le:
            raise ValueError(f"must be <= {le:g}{u}")
        if lt is not None and v >= lt:
            raise ValueError(f"must be < {lt:g}{u}")
        return v

    return AfterValidator(check)


Prob = Annotated[float, finite(ge=0.0, le=1.0)]
PosFloat = Annotated[float, finite(gt=0.0)]
NonNeg = Annotated[float, finite(ge=0.0)]
Km = Annotated[float, finite(ge=0.0, le=MAX_KM, unit="km")]
PosKm = Annotated[float, finite(gt=0.0, le=MAX_KM, unit="km")]
Coef = Annotated[float, finite(ge=0.0, le=1e6)]
"""A non-negative weight or factor (at most 10^6)."""
ClassName = Literal["surface", "subsurface"]


class ScenarioError(ValueError):
    """A scenario (or a parameter given on the command line) is malformed or impossible.

    Attributes:
        problems: list of ``(dotted_path, value, message)`` triples, one per problem found.
    """

    def __init__(self, source: str, problems: list[tuple[str, Any, str]]):
        self.source = source
        self.problems = problems
        lines = [f"{source}: {len(problems)} problem(s)"]
        for path, value, msg in problems:
            shown = "" if isinstance(value, Mapping) else f" (got {_short(value)})"
            lines.append(f"  {path or '<root>'}: {msg}{shown}")
        super().__init__("\n".join(lines))


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def refuse_bool_for_numbers(cls: type[BaseModel], v: Any, info: ValidationInfo) -> Any:
    """``true`` is not a number: pydantic would read it as 1 for an int or float field."""
    if info.field_name is None:
        return v
    items = v if isinstance(v, list | tuple) else (v,)
    if any(isinstance(x, bool) for x in items):
        ann = cls.model_fields[info.field_name].annotation
        if ann is not bool and ann is not Any and bool not in typing.get_args(ann):
            raise ValueError("expected a number or text, not a boolean (true/false)")
    return v


class _Frozen(BaseModel):
    # allow_inf_nan=False: every float of a scenario is finite, wherever it sits.
    model_config = ConfigDict(
        extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False
    )
    _no_bool = field_validator("*", mode="before")(classmethod(refuse_bool_for_numbers))


# --------------------------------------------------------------------------- area and grid
class AreaSpec(_Frozen):
    """Search area (eq 1): an ``nx`` × ``ny`` grid of square cells over width × height km."""

    width_km: PosKm = 20.0
    height_km: PosKm = 20.0
    nx: Annotated[int, Field(ge=2, le=1000)] = 40
    ny: Annotated[int, Field(ge=2, le=1000)] = 40
    margin_km: Km = 1.0
    """Turning margin around the area where UAVs may fly but sense nothing."""

    @model_validator(mode="after")
    def _square_cells(self) -> AreaSpec:
        cx, cy = self.width_km / self.nx, self.height_km / self.ny
        if not math.isclose(cx, cy, rel_tol=1e-9):
            raise ValueError(
                f"cells must be square: width_km/nx = {cx:g} km but height_km/ny = {cy:g} km"
            )
        return self

    @property
    def cell_km(self) -> float:
        return self.width_km / self.nx


# --------------------------------------------------------------------------- sensors
class SensorSpec(_Frozen):
    """A sensor model (eq 7, 11): a Bernoulli reading per sensed cell for one target class.

    The limits are exact: with pd = 1 a miss empties the cell (p' = 0), with pf = 0 a detection
    confirms it (p' = 1); a pair of readings the model calls impossible leaves the cell as it was.
    """

    target_class: ClassName = Field(alias="class")
    pd: Prob = 0.89
    pf: Prob = 0.05

    @model_validator(mode="after")
    def _informative(self) -> SensorSpec:
        if self.pd <= self.pf:
            raise ValueError(
                f"pd ({self.pd}) must exceed pf ({self.pf}) for a reading to carry information"
            )
        return self


class FootprintSpec(_Frozen):
    """Sensor footprint (eq 16). ``cell``: the cell under the UAV (the paper's 1 × 1).
    ``swath``: cells whose centres lie within d/2 = h·tanγ/sinα of the track, one cell long."""

    kind: Literal["cell", "swath"] = "cell"
    alpha_deg: Annotated[float, finite(gt=0.0, le=90.0, unit="degrees")] = 90.0
    gamma_deg: Annotated[float, finite(gt=0.0, lt=90.0, unit="degrees")] = 30.0


# --------------------------------------------------------------------------- fleet
class UAVSpec(_Frozen):
    """One UAV (Table 2): start, heading, constant speed, altitude and sensors."""

    start_km: tuple[float, float]
    heading_deg: Annotated[float, finite(ge=-360.0, le=360.0, unit="degrees")] = 0.0
    speed_kmh: Annotated[float, finite(gt=0.0, le=5000.0, unit="km/h")] = 100.0
    altitude_km: Annotated[float, finite(gt=0.0, le=30.0, unit="km")] = 1.0
    sensors: tuple[str, ...] = Field(("camera", "mad"), max_length=16)

    @field_validator("sensors")
    @classmethod
    def _distinct(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        dup = sorted({s for s in v if v.count(s) > 1})
        if dup:
            raise ValueError(f"sensor {dup[0]!r} is listed twice")
        return v


class FleetSpec(_Frozen):
    """Limits shared by the fleet (eq 13-15)."""

    max_turn_deg: Annotated[float, finite(gt=0.0, le=180.0, unit="degrees")] = 45.0
    turn_choices: Annotated[int, Field(ge=2, le=15)] = 3
    """Number of discrete heading changes evenly spread over [-max_turn, +max_turn]."""
    motion: Literal["turns", "grid4", "grid8"] | None = None
    """How a UAV moves per step: ``turns`` (unset: the default, eq 12-15: turn by one of
    ``turn_choices`` angles, fly one cell length), ``grid4`` (one cell east, north, west or
    south) or ``grid8`` (king moves, a diagonal √2 cells).  Grid motions take no turn limits."""
    allow_stay: bool | None = None
    """Grid motions only: one more move, "stay" (hover on the cell and sense it again; a step of
    length 0 that keeps the heading).  It takes action 0, which is otherwise a duplicate of the
    reverse move (``kinematics.STAY_ACTION``).  Unset means false."""
    min_separation_km: Km = 0.05
    comm_range_km: PosKm = 30.0

    @model_validator(mode="after")
    def _grid_takes_no_turns(self) -> FleetSpec:
        if self.motion in ("grid4", "grid8"):
            for name in ("max_turn_deg", "turn_choices"):
                if getattr(self, name) != type(self).model_fields[name].default:
                    raise ValueError(
                        f"{name} applies to motion = 'turns' only; motion = {self.motion!r} "
                        f"moves between cell centres (remove the field, got "
                        f"{getattr(self, name)!r})"
                    )
        elif self.allow_stay:
            raise ValueError(
                f"allow_stay = true applies to motion = 'grid4' or 'grid8' only (a UAV that "
                f"turns and flies at constant speed cannot hover); motion = "
                f"{self.motion or 'turns'!r}: set fleet.motion to a grid or drop allow_stay"
            )
        if self.motion == "grid8" and self.footprint.kind == "swath":
            raise ValueError(
                "footprint.kind = 'swath' is not supported with motion = 'grid8' yet (the "
                "planners' step tables hold the √2-long diagonal moves, not unit headings); "
                "use 'cell' or motion = 'grid4'"
            )
        return self

    @model_validator(mode="after")
    def _separation_below_range(self) -> FleetSpec:
        if self.min_separation_km >= self.comm_range_km:
            raise ValueError(
                f"min_separation_km ({self.min_separation_km:g} km) must be less than "
                f"comm_range_km ({self.comm_range_km:g} km): no spacing could satisfy both"
            )
        return self
    footprint: FootprintSpec = FootprintSpec()


# --------------------------------------------------------------------------- targets
Range = float | tuple[float, float]


class MemberSpec(_Frozen):
    """A formation member at a station (distance, bearing) from the formation's reference point.

    Distances and bearings given as ``[lo, hi]`` are drawn uniformly per episode.
    """

    target_class: ClassName = Field(alias="class")
    distance_km: Range = 0.0
    bearing_deg: Range = (0.0, 360.0)

    @field_validator("distance_km")
    @classmethod
    def _dist(cls, v: Range) -> Range:
        lo, hi = (v, v) if isinstance(v, int | float) else v
        if lo < 0 or hi < lo or hi > MAX_KM:
            raise ValueError(
                f"distance must be in [0, {MAX_KM:g}] km and [lo, hi] ordered, got {v!r}"
            )
        return v

    @field_validator("bearing_deg")
    @classmethod
    def _bear(cls, v: Range) -> Range:
        lo, hi = (v, v) if isinstance(v, int | float) else v
        if hi < lo or lo < -720.0 or hi > 720.0:
            raise ValueError(
                f"bearing must be in [-720, 720] degrees and [lo, hi] ordered, got {v!r}"
            )
        return v


class FormationSpec(_Frozen):
    """A formation (Table 3): moves rigidly at ``speed_kmh`` on a heading drawn per episode
    (``heading_deg = "random"``) or given; reflects off the area's edges."""

    name: str = ""
    start_km: tuple[float, float]
    speed_kmh: Annotated[float, finite(ge=0.0, le=1000.0, unit="km/h")] = 3.0
    heading_deg: float | Literal["random"] = "random"
    members: tuple[MemberSpec, ...] = Field(min_length=1, max_length=MAX_TARGETS)

    @field_validator("heading_deg")
    @classmethod
    def _heading(cls, v: float | str) -> float | str:
        if isinstance(v, float | int) and not -360.0 <= v <= 360.0:
            raise ValueError("must be in [-360, 360] degrees, or \"random\"")
        return v


# --------------------------------------------------------------------------- prior
class BlobSpec(_Frozen):
    """A Gaussian blob carrying ``mass`` expected targets with standard deviation ``sigma_km``."""

    mass: Annotated[float, finite(ge=0.0, le=10.0)] = 1.0
    sigma_km: PosKm = 1.0


class PriorSpec(_Frozen):
    """Prior target probability map (eq 4, Fig. 4).

    ``reports``: noisy intelligence reports of each formation's surface member (truth + N(0, σ²)
    per axis, drawn per episode) each spread as a blob per class on a low background.
    ``uniform``: the background alone.  ``file``: a ``.npy`` array [C, nx, ny] (relative paths are
    resolved against the scenario file).

    ``subsurface_source`` (``reports`` only) says where the submarine layer comes from:
    ``reports``: a ``subsurface`` blob around each warship report (the intelligence is about the
    submarines too); ``rules``: eq 4's c₀(S): with the association rules on, the rules applied
    to each reported warship (the guard ring, carrying τ_hp·min(1, surface.mass) expected
    submarines, averaged over the report's position error); with the rules off, a diffuse layer
    that knows nothing of the warships (``subsurface.mass`` per report spread evenly over the
    area).  See docs/model.md, "The prior map".
    """

    kind: Literal["reports", "uniform", "file"] = "reports"
    background: Prob = 0.001
    background_mode: Literal["fixed", "calibrated"] = "fixed"
    """``fixed``: ``background`` per cell.  ``calibrated``: the mass the reports' blobs (and
    rules) leave unplaced — the formations' member count per class minus that mass — spread
    evenly, so the map sums to the expected number of targets (``background`` is then unused)."""
    report_noise_km: Km = 0.75
    surface: BlobSpec = BlobSpec(mass=0.9, sigma_km=0.75)
    subsurface: BlobSpec = BlobSpec(mass=0.9, sigma_km=1.5)
    path: str | None = None
    subsurface_source: Literal["reports", "rules"] = "reports"

    @model_validator(mode="after")
    def _file_needs_path(self) -> PriorSpec:
        if self.kind == "file" and not self.path:
            raise ValueError("kind = 'file' needs 'path' to a .npy array of shape [2, nx, ny]")
        if self.subsurface_source == "rules" and self.kind != "reports":
            raise ValueError(
                f"subsurface_source = 'rules' needs kind = 'reports' (got kind = {self.kind!r}): "
                "the rules act on reported warships"
            )
        return self


# --------------------------------------------------------------------------- TPM
class TPMSpec(_Frozen):
    """TPM prediction and contact declaration (eq 6, Sec. 2.2 steps 1-4)."""

    prediction: Literal["headings", "diffusion", "paper"] = "headings"
    """``paper``: unsensed cells p <- tau1·p (eq 6).  ``diffusion``: a motion model matching the
    targets' speed moves probability to the 4-neighbours.  ``headings``: targets keep a heading
    the searcher does not know; each of ``heading_bins`` headings' share moves straight at the
    speed (see docs/model.md)."""
    heading_bins: Annotated[int, Field(ge=2, le=64)] = 8
    """Headings of the ``headings`` prediction (uniform on the circle)."""
    shares: Literal["float64", "float32"] | None = None
    """The number type of the ``headings`` prediction's shares (the map stays float64); unset is
    float32 since swarmsearch 0.4.0 (and omitted from the scenario's data, so scenario files
    keep their hash; stores of 0.3 are refused by version).  float32 halves the shares' memory
    traffic, so the step is about 1.3× faster on paper-s2 and the vectorised env about 1.4×, at
    a relative rounding of 6e-8 a step instead of 1e-16; ``float64`` is the earlier default, bit
    for bit (a paired sweep of both: docs/model.md, docs/performance.md)."""
    tau1: Prob = 0.999
    confirm_threshold: Annotated[float, finite(gt=0.0, lt=1.0)] = 0.9
    diffusion_speed_kmh: Annotated[float, finite(ge=0.0, le=1000.0, unit="km/h")] | None = None
    """Speed used by the diffusion and headings models; default: the fastest formation's speed."""
    update: Literal["exclusive", "independent"] = "exclusive"
    """How a cell's readings update the map.  ``independent`` (eq 7, 11 as the paper writes
    them): each sensed cell on its own.  ``exclusive``: as if at most one target of the class lay
    in the block of ``exclusion_cells`` around the sensed cell, so a miss on a hot cell raises
    its neighbours (the target has moved) and a detection lowers them (docs/model.md)."""
    exclusion_cells: Annotated[int, Field(ge=1, le=5)] = 1
    """Half-width in cells of the exclusive update's block (1: the 3 x 3 block)."""


# --------------------------------------------------------------------------- rules
class RegionSpec(_Frozen):
    """One region of an association rule (Sec. 2.2, eq 8-10).

    ``kind``: hp (eq 8), lp (eq 9) or mp (eq 10).  ``shape``: ``ring``/``disk`` around the newest
    trigger contact; ``segment``/``bisector`` for a two-contact trigger (the line between the two
    contacts and its perpendicular bisector, Fig. 2d).
    """

    kind: Literal["hp", "lp", "mp"]
    layer: Literal["surface", "subsurface", "both"] = "subsurface"
    shape: Literal["ring", "disk", "segment", "bisector"]
    inner_km: Km = 0.0
    outer_km: Km = 1.0
    width_km: PosKm = 0.5
    length_factor: Annotated[float, finite(gt=0.0, le=1000.0)] = 1.0
    """For ``bisector``: half-length as a multiple of half the distance between the contacts."""
    factor: Annotated[float, finite(ge=0.0, le=1000.0)] | None = None
    """tau_hp / tau_lp / tau2 for this region; default: the [association] value for its kind."""

    @model_validator(mode="after")
    def _ring(self) -> RegionSpec:
        if self.shape == "ring" and self.outer_km <= self.inner_km:
            raise ValueError(f"ring needs outer_km ({self.outer_km}) > inner_km ({self.inner_km})")
        return self


class RuleSpec(_Frozen):
    """An association rule S_i (eq 2-3): a trigger on declared contacts and its regions."""

    name: str
    trigger: tuple[Literal["surface", "subsurface", "any"], ...] = Field(min_length=1, max_length=2)
    """Classes of the contacts that fire the rule; the last is the newly declared contact."""
    priority: Annotated[int, Field(ge=-1000, le=1000)] = 0
    regions: tuple[RegionSpec, ...] = Field(min_length=1)

    @model_validator(mode="after")
    def _pair_shapes(self) -> RuleSpec:
        for r in self.regions:
            if r.shape in ("segment", "bisector") and len(self.trigger) != 2:
                raise ValueError(
                    f"region shape {r.shape!r} needs a two-contact trigger, "
                    f"got {list(self.trigger)}"
                )
        return self


class AssociationSpec(_Frozen):
    """The association rule base S (eq 2) and the factors of eq 8-10."""

    enabled: bool = False
    mode: Literal["mass", "paper"] = "mass"
    """``paper``: eq 8-10 literally (region cells set to factor × the contact's posterior).
    ``mass``: hp adds factor × contact posterior expected targets spread over the region;
    lp and mp scale the cell's own value (see docs/model.md)."""
    tau_hp: Annotated[float, finite(ge=0.0, le=1000.0)] = 1.0
    tau_lp: Prob = 0.5
    tau2: Prob = 0.9
    rules: tuple[RuleSpec, ...] = Field(default=(), max_length=1000)

    @field_validator("rules")
    @classmethod
    def _distinct_names(cls, v: tuple[RuleSpec, ...]) -> tuple[RuleSpec, ...]:
        names = [r.name for r in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"rule name {dup[0]!r} is used twice; rule names must be distinct")
        return v


# --------------------------------------------------------------------------- threats
class ThreatSpec(_Frozen):
    """Threats (eq 20, 29-30): each declared contact of the listed classes is a threat disk of
    radius kappa·R_T; a UAV inside may be lost with ``loss_prob`` per step."""

    enabled: bool = True
    radius_km: Km = 0.5
    kappa: Annotated[float, finite(ge=1.0, le=100.0)] = 1.2
    loss_prob: Prob = 0.0
    classes: tuple[ClassName, ...] = ("surface",)

    @field_validator("classes")
    @classmethod
    def _distinct(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(v)) != len(v):
            raise ValueError(f"a class is listed twice in {list(v)}")
        return v


# --------------------------------------------------------------------------- communication
RANGE_WORDS = ("inf", "none")
"""``comms.range_km`` in words: ``"inf"`` links every pair, ``"none"`` links no pair."""


class CommsSpec(_Frozen):
    """Who knows what (docs/model.md, "Communication"): one shared map (``shared``, the paper's
    reading and the default) or a map per UAV (``own``) fused over links of limited range.

    Under ``shared`` the other fields are ignored (a sensitivity level may set them)."""

    belief: Literal["shared", "own"] = "shared"
    """``shared``: one map that every UAV's readings update at once.  ``own``: each UAV keeps
    its own map (both layers, its own contacts, rules and search mask), fused with its
    neighbours' by ``fusion``."""
    range_km: (Annotated[float, finite(gt=0.0, le=MAX_KM, unit="km")]
               | Literal["inf", "none"] | None) = None
    """A link exists between two live UAVs closer than this (strictly).  Unset: the fleet's
    ``comm_range_km`` (eq 14's d); ``"inf"``: every pair is linked; ``"none"``: no pair is (each
    UAV searches alone)."""
    relay: bool = False
    """``readings`` only: messages pass over several hops within one exchange (a UAV hears
    everything its connected component of the link graph knows); off, a UAV hears only what its
    direct neighbours knew before the exchange."""
    fusion: Literal["readings", "consensus"] = "readings"
    """``readings`` (exact): a UAV sends each neighbour the readings it has not yet heard (step,
    cell, class, value), applied with the same Bayes update, so a fleet in full contact holds
    the shared map bit for bit.  ``consensus``: one round of log-odds averaging with Metropolis
    weights per exchange (each UAV's own readings only; approximate, a map per message)."""
    loss: Prob = 0.0
    """The chance that a message (one sender, one receiver, one exchange) is dropped, drawn from
    the episode's own ``comms`` stream."""
    period: Annotated[int, Field(ge=1, le=100_000)] = 1
    """Steps between exchanges: exchanges happen after steps period, 2·period, ..."""

    @field_validator("range_km", mode="before")
    @classmethod
    def _range_words(cls, v: Any) -> Any:
        if isinstance(v, str):
            w = v.strip().lower()
            if w in RANGE_WORDS:
                return w
            raise ValueError('must be a number of km > 0, "inf" or "none"')
        return v

    @model_validator(mode="after")
    def _relay_needs_readings(self) -> CommsSpec:
        if self.relay and self.fusion != "readings":
            raise ValueError(
                "relay = true applies to fusion = 'readings' only (consensus averages with the "
                "direct neighbours, one round per exchange); drop relay or use readings"
            )
        return self

    def link_range_km(self, fleet_range_km: float) -> float:
        """The link range in km: inf for ``"inf"``, 0 for ``"none"``, the fleet's d if unset."""
        if self.range_km is None:
            return float(fleet_range_km)
        if self.range_km == "inf":
            return math.inf
        if self.range_km == "none":
            return 0.0
        return float(self.range_km)


# --------------------------------------------------------------------------- planning
class UtilitySpec(_Frozen):
    """The multi-objective utility J = w1·J_p - w2·E_c - w3·C_c - w4·W_c (eq 17-21, Remark 1).

    One table for every planner (``[planning.utility]``), so all optimisers maximise the same
    function.  Each term is normalised to about [0, 1]; see docs/model.md, "Utility and planners".
    """

    objective: Literal["declare", "paper"] = "paper"
    """``paper`` (default) or ``declare``.  ``declare``: J_p is the expected number of targets the
    fleet's joint looks will
    *declare* (exact sequential Bayes over the possible readings, per cell), plus a share for
    first detections and a consistent value beyond the horizon, in units of targets; UAVs
    coordinate through each other's looks (time-aware, no flat overlap penalty); the costs of
    eq 18-20 are scaled by ``cost_scale``.  ``paper``: eq 17-21 as read in docs/model.md
    (normalised terms, rule weights, flat overlap cost C_c)."""
    declare_weight: Coef = 1.0
    """``declare``: value of one expected true contact declared."""
    detect_weight: Coef = 0.2
    """``declare``: value of one expected first detection reading on a target (secondary)."""
    false_weight: Coef = 1.0
    """``declare``: cost of one expected false contact (an empty cell crossing the threshold)."""
    follow_looks: Annotated[int, Field(ge=0, le=16)] = 2
    follow_share: Annotated[float, finite(ge=0.0, le=1.0)] = 0.5
    """``declare``: a look's value beyond the horizon.  A cell seen n times in the plan is worth
    (1 - share)·V(n) + share·V(n + follow_looks): the declarations n looks make now, and with
    chance ``follow_share`` the ones ``follow_looks`` later looks would make after the horizon
    (readings are exchangeable, so V(n + k) - V(n) is exactly what those later looks add)."""
    max_looks: Annotated[int, Field(ge=1, le=64)] = 8
    """``declare``: looks at one cell beyond which more looks add no value (table size)."""
    tail_weight: Coef = 0.5
    """``declare``: weight of the value beyond the horizon: the best value of ``tail_looks``
    more looks at a cell, discounted by exp(-L1 distance / tail_scale_km) from the plan's end."""
    tail_looks: Annotated[int, Field(ge=1, le=64)] = 3
    tail_kernel: Literal["max", "sum"] = "max"
    """``max``: the best cell, discounted by distance; ``sum``: the distance-discounted sum of the
    cells' values (the value of the neighbourhood a UAV would search next)."""
    tail_partition: Literal["claims", "voronoi", "none"] = "claims"
    """How the fleet's tails share the map.  ``claims``: a greedy auction per decision — the
    UAV with the best reachable cell (value x exp(-distance / tail_far_km)) claims it, its value
    and that of the cells around it (a Gaussian of sd ``tail_claim_km``) is taken out for the
    others, and so on; each UAV's tail counts the map less the other UAVs' claims.  ``voronoi``:
    only the cells nearer to the UAV than to any other.  ``none``: the whole map for each."""
    tail_claim_km: PosKm = 1.5
    tail_scale_km: PosKm = 1.0
    tail_far_km: PosKm = 10.0
    tail_far_share: Annotated[float, finite(ge=0.0, le=1.0)] = 0.5
    """``declare``: the tail is the mean of two reads of the same map, one discounted over
    ``tail_scale_km`` (come back to what was just detected), a share ``tail_far_share`` over
    ``tail_far_km`` (head for the mass across the map)."""
    explain_radius_km: Km = 2.0
    """``declare``: a declared contact explains the cells of its class within this radius plus
    the distance its target can have moved since (the TPM's target speed x elapsed time): they
    are worth nothing to the plan (the contact is tracked, not searched for again).  0: only the
    simulator's 3x3 hand-off."""
    cost_scale: Coef = 0.02
    """``declare``: targets per unit of the normalised costs (eq 18-20)."""
    omega1: Annotated[float, finite(ge=0.0, le=1.0)] = 0.8
    """Weight of the discovery revenue J_p (eq 17, 21)."""
    omega2: Annotated[float, finite(ge=0.0, le=1.0)] = 0.05
    """Weight of the execution cost E_c (eq 18)."""
    omega3: Annotated[float, finite(ge=0.0, le=1.0)] = 0.3
    """Weight of the collision / overlap cost C_c (eq 19)."""
    omega4: Annotated[float, finite(ge=0.0, le=1.0)] = 0.6
    """Weight of the threat cost W_c (eq 20)."""
    revenue: Literal["detection", "paper"] = "detection"
    """``paper``: a look is worth (pd-pf)·p + pf (eq 17 literally, the chance of a positive
    reading); ``detection``: (pd-pf)·p (the constant pf rewards false alarms)."""
    rule_terms: Literal["weight", "paper", "none"] = "weight"
    """``paper``: hp and lp cells on the path add tau_hp·(pd-pf)·p and tau_lp·(pd-pf)·p (eq 17's
    extra sums); ``weight``: hp cells count (1 + tau_hp)·, lp cells tau_lp· their value;
    ``none``: no rule terms (the rules act through the map alone)."""
    terminal_share: Annotated[float, finite(ge=0.0, le=1.0)] = 0.5
    """Share of J_p given to the value reachable beyond the horizon (a smoothed map read at the
    plan's end); 0 gives eq 17 alone."""
    terminal_scale_km: PosKm = 4.0
    """Length scale of that smoothing (an exp(-L1 distance / scale) kernel)."""
    terminal_kernel: Literal["max", "sum", "both"] = "sum"
    """``sum``: the discounted sum of all look values (the probability mass nearby, a far-field
    pull); ``max``: the best look value, discounted by exp(-distance / terminal_local_km) (a
    value to go: brings a UAV back to a cell it just detected on); ``both``: their mean."""
    terminal_local_km: PosKm = 1.0
    """Length scale of the ``max`` kernel."""
    turn_share: Annotated[float, finite(ge=0.0, le=1.0)] = 0.5
    """Share of E_c given to heading changes; the rest is flight time (eq 18), constant at
    constant speed."""
    collision_coef: Coef = 1.0
    """c of eq 19: cost per planned cell that another UAV also plans to visit (per step)."""
    overlap_window: Annotated[int, Field(ge=-1, le=50)] = 1
    """w >= 0 (default 1): a planned cell counts as overlap only when another UAV's plan visits
    it within w steps of this UAV's visit (time-aware: a cell two UAVs cross far apart in time
    is no duplicated look, and a partner coming back to confirm is not penalised); -1: at *any*
    step of the other plan (eq 19 as first read; it makes longer horizons find fewer)."""
    overlap_cells: Literal["all", "rules"] = "all"
    """``rules``: count overlap on hp/lp cells only (eq 19's L_{hp+lp} literally)."""
    separation_coef: Coef = 1.0
    """Cost per planned step closer than the minimum separation b (or beyond the comm range d)
    to another UAV's plan (eq 15), per other UAV."""
    threat_coef: Coef = 1.0
    """w of eq 20."""
    threat_form: Literal["hinge", "paper"] = "hinge"
    """``hinge``: per step max(0, 1 - L/L_safe) summed over threats (capped at 1);
    ``paper``: L_safe / (L + kappa·R_T) for the nearest threat (eq 20 read literally)."""


class PlanningSpec(_Frozen):
    """Receding-horizon planning shared by every planner (fair comparison)."""

    horizon: Annotated[int, Field(ge=1, le=50)] = 6
    budget: Annotated[int, Field(ge=1, le=10_000_000)] = 600
    """Utility evaluations per decision for every optimiser."""
    utility: UtilitySpec = UtilitySpec()
    """The utility every optimising planner maximises (eq 17-21)."""


class Scenario(_Frozen):
    """A whole search scenario.  ``Scenario.model_validate(dict)`` or :func:`load_scenario`."""

    name: Annotated[str, Field(min_length=1, max_length=100, pattern=NAME_PATTERN)]
    """Names output directories and store files: letters, digits and ``. _ + -``."""
    description: str = ""
    version: Annotated[int, Field(ge=1, le=1_000_000)] = 1
    steps: Annotated[int, Field(ge=1, le=100_000)] = 200
    area: AreaSpec = AreaSpec()
    fleet: FleetSpec = FleetSpec()
    uavs: tuple[UAVSpec, ...] = Field(min_length=1, max_length=MAX_UAVS)
    sensors: dict[str, SensorSpec] = Field(max_length=16)
    formations: tuple[FormationSpec, ...] = Field(min_length=1, max_length=MAX_TARGETS)
    prior: PriorSpec = PriorSpec()
    tpm: TPMSpec = TPMSpec()
    association: AssociationSpec = AssociationSpec()
    threats: ThreatSpec = ThreatSpec()
    comms: CommsSpec | None = None
    """``[comms]``: unset is ``belief = "shared"`` (the file, its digest and its episodes as
    before the table existed)."""
    planning: PlanningSpec = PlanningSpec()
    planners: dict[str, dict[str, Any]] = Field(default_factory=dict)
    """Per-planner parameter tables, validated by each planner's own schema."""
    world_stream: Annotated[int, Field(ge=0, le=2**32 - 1)] | None = None
    """Pins :meth:`world_key` (the key of every episode's random streams).  Unset (the default)
    it is a hash of the world's parts, so a scenario with another prior or other formations draws
    other worlds.  ``swarmsearch sensitivity`` pins each level to its baseline's key, so every
    level of a factor sees the same draws (common random numbers) even where the factor is part
    of the world (the prior's noise, a submarine's stand-off)."""

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        problems = cross_problems(self.to_dict())
        if problems:
            raise ValueError("; ".join(f"{p}: {m}" for p, _, m in problems))
        return self

    # ----------------------------------------------------------------- helpers
    @property
    def n_targets(self) -> int:
        return sum(len(f.members) for f in self.formations)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (by alias, so ``class`` keys come back as written)."""
        return self.model_dump(mode="json", by_alias=True, exclude_none=True)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    def digest(self) -> str:
        """Stable hash of the resolved scenario."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    def world_key(self) -> int:
        """A 32-bit key of the parts that define the world (area, formations, prior, sensors).

        Scenarios that share these share their episodes' world draws (common random numbers),
        e.g. ``paper-s1`` and ``paper-s2`` see the same targets for the same seed.
        :attr:`world_stream` pins it.
        """
        if self.world_stream is not None:
            return int(self.world_stream)
        d = self.to_dict()
        world = {k: d[k] for k in ("area", "formations", "prior", "sensors")}
        blob = json.dumps(world, sort_keys=True, separators=(",", ":"))
        return int.from_bytes(hashlib.sha256(blob.encode()).digest()[:4], "little")

    @property
    def own_beliefs(self) -> bool:
        """Each UAV keeps its own map (``[comms] belief = "own"``)."""
        return self.comms is not None and self.comms.belief == "own"

    def with_updates(self, **changes: Any) -> Scenario:
        """A validated copy with dotted-path changes, e.g. ``{"association.enabled": False}``
        or ``{"uavs.2.start_km": [1.0, 2.0]}`` (a number indexes a list, from 0).

        Raises:
            ScenarioError: a path does not lead anywhere, or the result is invalid.
        """
        data = self.to_dict()
        problems = []
        for key, value in changes.items():
            err = set_path(data, key, value)
            if err:
                problems.append((key, value, err))
        if problems:
            raise ScenarioError(f"{self.name} (modified)", problems)
        return scenario_from_dict(data, source=f"{self.name} (modified)")


def set_path(data: dict[str, Any], key: str, value: Any) -> str | None:
    """Set ``data[a][b][2][c] = value`` for ``key = "a.b.2.c"`` in place; tables on the way are
    created, list elements must exist.  Returns a message if the path leads nowhere."""
    parts = key.split(".")
    if not all(parts):
        return "empty part in the dotted path"
    node: Any = data
    for depth, p in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[:depth]) or "<root>"
        if isinstance(node, list):
            if not p.isdigit():
                return f"{where} is a list: index it with a number (0..{len(node) - 1})"
            i = int(p)
            if i >= len(node):
                return f"{where} has {len(node)} entries (index 0..{len(node) - 1}), not {i}"
            if last:
                node[i] = value
            else:
                node = node[i]
        elif isinstance(node, dict):
            if last:
                node[p] = value
            else:
                node = node.setdefault(p, {})
        else:
            return f"{where} is a value ({_short(node)}), not a table or list"
    return None


def _num(v: Any) -> bool:
    """A finite number (cross checks skip anything else: the field checks report it)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def cross_problems(data: Mapping[str, Any]) -> list[tuple[str, Any, str]]:
    """Checks across sections (sensors named by UAVs, starts inside the area, ...), on plain
    data, tolerant of sections that are themselves invalid, so that they can be reported
    together with field errors."""
    problems: list[tuple[str, Any, str]] = []
    area = data.get("area")
    if not isinstance(area, Mapping):
        area = {}
    w = area.get("width_km", 20.0)
    h = area.get("height_km", 20.0)
    sensors = data.get("sensors")
    if not isinstance(sensors, Mapping):
        sensors = {}
    by_class: dict[str, str] = {}
    for name, s in sensors.items():
        cls = s.get("class") if isinstance(s, Mapping) else None
        if cls in CLASSES:
            if cls in by_class:
                problems.append(
                    (
                        f"sensors.{name}.class",
                        cls,
                        f"a second sensor model for this class (already {by_class[cls]!r}); "
                        "one sensor model per class",
                    )
                )
            by_class[cls] = name

    def outside(xy: Any) -> bool:
        return (
            isinstance(xy, list | tuple)
            and len(xy) == 2
            and all(_num(v) for v in xy)
            and _num(w)
            and _num(h)
            and w > 0
            and h > 0
            and not (0.0 <= xy[0] <= w and 0.0 <= xy[1] <= h)
        )

    uavs = data.get("uavs")
    if not isinstance(uavs, list | tuple):
        uavs = []
    for i, u in enumerate(uavs):
        if not isinstance(u, Mapping):
            continue
        if outside(u.get("start_km")):
            problems.append(
                (
                    f"uavs.{i}.start_km",
                    list(u["start_km"]),
                    f"outside the area [0, {w}] x [0, {h}] km",
                )
            )
        names = u.get("sensors", ("camera", "mad"))
        if isinstance(names, list | tuple):
            for s in names:
                if isinstance(s, str) and s not in sensors:
                    problems.append(
                        (
                            f"uavs.{i}.sensors",
                            list(names),
                            f"unknown sensor {s!r} (defined: {sorted(sensors)})",
                        )
                    )
    problems += _unsafe_starts(data, area, uavs)
    forms = data.get("formations")
    if not isinstance(forms, list | tuple):
        forms = []
    for i, f in enumerate(forms):
        if not isinstance(f, Mapping):
            continue
        if outside(f.get("start_km")):
            problems.append(
                (
                    f"formations.{i}.start_km",
                    list(f["start_km"]),
                    f"outside the area [0, {w}] x [0, {h}] km",
                )
            )
        members = f.get("members")
        if not isinstance(members, list | tuple):
            members = []
        for j, m in enumerate(members):
            cls = m.get("class") if isinstance(m, Mapping) else None
            if cls in CLASSES and cls not in by_class:
                problems.append(
                    (f"formations.{i}.members.{j}.class", cls, "no sensor detects this class")
                )
    n_members = sum(len(f["members"]) for f in forms
                    if isinstance(f, Mapping) and isinstance(f.get("members"), list | tuple))
    if n_members > MAX_TARGETS:
        problems.append(("formations", f"<{n_members} members>",
                         f"at most {MAX_TARGETS} targets (members) over all formations"))
    names = [f.get("name") for f in forms if isinstance(f, Mapping) and f.get("name")]
    for name in sorted({n for n in names if names.count(n) > 1}, key=str):
        i = next(k for k, f in enumerate(forms) if isinstance(f, Mapping) and f.get("name") == name)
        problems.append((f"formations.{i}.name", name, "two formations have this name"))
    problems += _formation_problems(area, uavs, forms)
    problems += _prior_file_problems(data, area)
    return problems


def _range_samples(v: Any, n: int) -> np.ndarray | None:
    """``n`` evenly spaced values of a number or a [lo, hi] range (None if malformed)."""
    if _num(v):
        return np.array([float(v)])
    if isinstance(v, list | tuple) and len(v) == 2 and all(_num(x) for x in v):
        lo, hi = float(v[0]), float(v[1])
        if math.isfinite(lo) and math.isfinite(hi) and lo <= hi:
            return np.linspace(lo, hi, n)
    return None


def _formation_problems(
    area: Mapping[str, Any], uavs: list | tuple, forms: list | tuple
) -> list[tuple[str, Any, str]]:
    """A formation's stations must be placeable inside the area, and its step per time step
    (speed × dt) plus its spread must fit in the area, or the edge reflection cannot keep it in.
    """
    try:
        w, h = float(area.get("width_km", 20.0)), float(area.get("height_km", 20.0))
        cell = w / int(area.get("nx", 40))
        vmax = max(float(u.get("speed_kmh", 100.0)) for u in uavs if isinstance(u, Mapping))
    except (TypeError, ValueError, ZeroDivisionError, AttributeError, OverflowError):
        return []
    if not all(math.isfinite(x) and x > 0 for x in (w, h, cell, vmax)):
        return []
    dt_h = cell / vmax  # a step flies the fastest UAV one cell (core/model.py)
    out: list[tuple[str, Any, str]] = []
    for i, f in enumerate(forms):
        if not isinstance(f, Mapping):
            continue
        start = f.get("start_km")
        if not (isinstance(start, list | tuple) and len(start) == 2 and all(map(_num, start))):
            continue
        x0, y0 = float(start[0]), float(start[1])
        members = f.get("members")
        if not isinstance(members, list | tuple):
            members = []
        lo_xy = np.array([np.inf, np.inf])
        hi_xy = -lo_xy
        for j, m in enumerate(members):
            if not isinstance(m, Mapping):
                continue
            d = _range_samples(m.get("distance_km", 0.0), 9)
            b = _range_samples(m.get("bearing_deg", (0.0, 360.0)), 73)
            if d is None or b is None or not np.isfinite(d).all() or not np.isfinite(b).all():
                continue
            dd, bb = np.meshgrid(d, np.radians(b))
            ox, oy = dd * np.cos(bb), dd * np.sin(bb)
            ok = (x0 + ox >= 0) & (x0 + ox < w) & (y0 + oy >= 0) & (y0 + oy < h)
            if ok.mean() < MIN_STATION_SHARE:
                out.append((
                    f"formations.{i}.members.{j}.distance_km", m.get("distance_km", 0.0),
                    f"{100 * ok.mean():.0f}% of the stations (distance, bearing) around "
                    f"start_km {list(start)} lie inside the area [0, {w:g}] x [0, {h:g}] km "
                    f"(at least {100 * MIN_STATION_SHARE:.0f}% must, for the episode's 200 draws "
                    "of a station to succeed); move the start or shorten "
                    "the distance",
                ))
                continue
            lo_xy = np.minimum(lo_xy, [ox[ok].min(), oy[ok].min()])
            hi_xy = np.maximum(hi_xy, [ox[ok].max(), oy[ok].max()])
        speed = f.get("speed_kmh", 3.0)
        if not (_num(speed) and math.isfinite(speed) and speed > 0 and np.isfinite(lo_xy).all()):
            continue
        step = float(speed) * dt_h
        for axis, side in ((0, w), (1, h)):
            spread = float(hi_xy[axis] - lo_xy[axis])
            if 2.0 * step + spread >= side:
                fit = max(0.0, (side - spread) / 2.0) / dt_h
                out.append((
                    f"formations.{i}.speed_kmh", speed,
                    f"a step of {step:.3g} km (speed × dt = {3600 * dt_h:.3g} s) twice, plus the "
                    f"formation's spread of {spread:.3g} km, does not fit in the area's "
                    f"{'width' if axis == 0 else 'height'} of {side:g} km, so the formation "
                    f"would leave the area; use speed_kmh below {fit:.3g} km/h",
                ))
                break
    return out


def _prior_file_problems(
    data: Mapping[str, Any], area: Mapping[str, Any]
) -> list[tuple[str, Any, str]]:
    """A ``file`` prior must be a readable .npy array [2, nx, ny] of probabilities."""
    prior = data.get("prior")
    if not isinstance(prior, Mapping):
        prior = {}
    path = prior.get("path")
    if prior.get("kind") != "file" or not isinstance(path, str) or not path:
        return []
    where = "prior.path"
    p = Path(path)
    if not p.is_file():
        what = "is a directory" if p.is_dir() else "no such file"
        return [(where, path, f"{what} (relative paths are resolved against the scenario file)")]
    try:
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        return [(where, path, f"not a readable .npy array: {exc}")]
    try:
        nx, ny = int(area.get("nx", 40)), int(area.get("ny", 40))
    except (TypeError, ValueError, OverflowError):
        return []
    if not isinstance(arr, np.ndarray) or arr.shape != (len(CLASSES), nx, ny):
        shape = getattr(arr, "shape", None)
        return [(where, path, f"array shape {shape} != ({len(CLASSES)}, {nx}, {ny}) "
                 "= (classes, area.nx, area.ny)")]
    if arr.dtype.kind not in "fiu":
        return [(where, path, f"array dtype {arr.dtype} is not numeric")]
    a = np.asarray(arr, dtype=float)
    if not np.isfinite(a).all() or a.min() < 0 or a.max() > 1:
        return [(where, path, "values must be finite probabilities in [0, 1]")]
    return []


def _unsafe_starts(
    data: Mapping[str, Any], area: Mapping[str, Any], uavs: list | tuple
) -> list[tuple[str, Any, str]]:
    """UAV starts from which no manoeuvre keeps the UAV in the airspace (eq 13's constraint
    cannot be met): flying straight on for a while and then circling at the maximum turn rate
    must fit, to the left or the right (:func:`~swarmsearch.core.kinematics.recoverable`)."""
    from .core.kinematics import recoverable  # pure geometry; imports nothing of ours

    fleet = data.get("fleet")
    if not isinstance(fleet, Mapping):
        fleet = {}
    if fleet.get("motion") in ("grid4", "grid8"):
        return []  # on a grid every start inside the airspace can stay there (move back)
    try:
        w, h = float(area.get("width_km", 20.0)), float(area.get("height_km", 20.0))
        cell = w / int(area.get("nx", 40))
        margin = float(area.get("margin_km", 1.0))
        max_turn = math.radians(float(fleet.get("max_turn_deg", 45.0)))
        speeds = [float(u.get("speed_kmh", 100.0)) for u in uavs]
        starts = [(float(u["start_km"][0]), float(u["start_km"][1])) for u in uavs]
        headings = [math.radians(float(u.get("heading_deg", 0.0))) for u in uavs]
    except (TypeError, ValueError, KeyError, IndexError, ZeroDivisionError, AttributeError,
            OverflowError):
        return []  # malformed values are reported by the field checks
    if not all(math.isfinite(v) for xy in starts for v in xy):
        return []
    if not speeds or max(speeds) <= 0 or not 0 < max_turn <= math.pi or cell <= 0:
        return []
    if not all(math.isfinite(x) for x in (w, h, cell, margin, *speeds, *headings)):
        return []
    box = (-margin, w + margin, -margin, h + margin)
    steps = cell * np.array(speeds) / max(speeds)
    ok = recoverable(np.array(starts), np.array(headings), steps, max_turn, box)
    out = []
    for i, xy in enumerate(starts):
        if not ok[i]:
            out.append((
                f"uavs.{i}.heading_deg", uavs[i].get("heading_deg", 0.0),
                f"from {list(xy)} km on this heading no turn within ±{math.degrees(max_turn):g}° "
                f"per step keeps the UAV inside the airspace (area + margin_km = {margin:g} km); "
                "turn the start heading inwards or widen the margin",
            ))
    return out


# --------------------------------------------------------------------------- loading
def _format_loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc)


_UNION_TAGS = ("float", "int", "str", "bool", "tuple[", "literal[", "function-after[")


def _is_union_tag(part: Any) -> bool:
    """pydantic names the member of a union it tried in an error's location; we do not."""
    return isinstance(part, str) and (part in _UNION_TAGS or part.startswith(_UNION_TAGS[4:]))


def validation_problems(exc: ValidationError, prefix: str = "") -> list[tuple[str, Any, str]]:
    """Readable ``(dotted_path, value, message)`` triples from a pydantic error, one per field
    (the errors of a union's members are merged), each with the field's unit."""
    merged: dict[str, tuple[Any, list[str]]] = {}
    for err in exc.errors():
        loc = _format_loc(tuple(p for p in err.get("loc", ()) if not _is_union_tag(p)))
        msg = err.get("msg", "invalid")
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        kind = err.get("type")
        unit = unit_of(loc)
        if kind == "extra_forbidden":
            msg = "unknown key (check the spelling; see `swarmsearch show paper-s1`)"
        elif kind == "finite_number":
            msg = f"must be a finite number{' of ' + unit if unit else ''} (not NaN or infinity)"
        elif kind == "string_pattern_mismatch" and (err.get("ctx") or {}).get(
            "pattern"
        ) == NAME_PATTERN:
            msg = ("must start with a letter or digit and hold only letters, digits and . _ + - "
                   "(it names files and directories)")
        elif kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
            op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
                  "less_than_equal": "<="}[kind]
            bound = next(iter((err.get("ctx") or {}).values()), "")
            msg = f"must be {op} {bound}{' ' + unit if unit else ''}"
        path = f"{prefix}{loc}" if loc else prefix.rstrip(".")
        value, msgs = merged.setdefault(path, (err.get("input"), []))
        if msg not in msgs:
            msgs.append(msg)
    out = []
    for path, (value, msgs) in merged.items():
        if all(m.startswith("Input should be a valid") for m in msgs) and any(
            q.startswith(path + ".") for q in merged
        ):
            continue  # a union's scalar member refused a list whose items are reported

        # a union (number or "random", number or [lo, hi]): the finite-number complaint is the
        # one that matters if there is one
        finite_msgs = [m for m in msgs if m.startswith("must be a finite")]
        out.append((path, value, finite_msgs[0] if finite_msgs else "; or ".join(msgs)))
    return out


def scenario_from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate plain data as a scenario, or raise :class:`ScenarioError` with every problem.

    Validation is linear in the size of the scenario; lists longer than their caps
    (:data:`MAX_UAVS` UAVs, :data:`MAX_TARGETS` formations or members) are refused first.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(source, [("", data, "a scenario must be a table of keys")])
    for key, cap in (("uavs", MAX_UAVS), ("formations", MAX_TARGETS)):
        v = data.get(key)
        if isinstance(v, list | tuple) and len(v) > cap:
            raise ScenarioError(
                source, [(key, f"<{len(v)} entries>", f"at most {cap} entries are supported")]
            )
    try:
        return Scenario.model_validate(dict(data))
    except ValidationError as exc:
        problems = [q for q in validation_problems(exc) if q[0]]  # <root>: cross checks below
        seen = {p for p, _, _ in problems}
        problems += [q for q in cross_problems(data) if q[0] not in seen]
        if not problems:  # pragma: no cover - a root error without a field
            problems = [("", None, str(exc))]
        raise ScenarioError(source, problems) from None


def _value_at(data: Any, path: str) -> Any:
    node = data
    for p in path.split("."):
        try:
            node = node[int(p)] if isinstance(node, list | tuple) else node[p]
        except (KeyError, IndexError, ValueError, TypeError):
            return None
    return node


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in the package."""
    files = resources.files("swarmsearch.scenarios")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def _builtin_text(name: str) -> str:
    return resources.files("swarmsearch.scenarios").joinpath(f"{name}.toml").read_text()


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path, validated.

    Raises:
        ScenarioError: the file is missing, is not TOML, or fails validation.
    """
    text: str
    source = str(name_or_path)
    base_dir: Path | None = None
    if isinstance(name_or_path, str) and name_or_path in builtin_names():
        text = _builtin_text(name_or_path)
    else:
        path = Path(name_or_path)
        if not path.is_file():
            what = "is a directory, not a scenario file" if path.is_dir() else "no such file"
            raise ScenarioError(
                source, [("", source, f"{what}, and not a built-in scenario {builtin_names()}")]
            )
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(source, [("", source, f"cannot read: {exc}")]) from None
        base_dir = path.parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, [("", "<file>", f"not valid TOML: {exc}")]) from None
    prior = data.get("prior")
    if base_dir is not None and isinstance(prior, dict) and isinstance(prior.get("path"), str):
        p = Path(prior["path"])
        if prior["path"] and not p.is_absolute():  # relative to the scenario file
            prior["path"] = str((base_dir / p).resolve())
    return scenario_from_dict(data, source=source)
