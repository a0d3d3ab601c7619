"""Resource bounds, checked before any work starts: memory of the flight recorder, work per step.

An episode's cost follows from the scenario alone: the recorder holds
``steps × layers × cells`` map snapshots (two float64 maps and an int8 region map per step) and
``steps × UAVs × footprint cells`` readings; a step costs the map update (about
:data:`NS_PER_CELL` per cell and layer) plus one planning decision (about
:data:`NS_PER_EVALUATION_STEP` per utility evaluation, horizon step and UAV, at the shared
budget).  :func:`estimate` computes both; :func:`check` refuses what would exhaust the machine
with a message that says how much, and which field to change.  The limits are documented in
docs/cli.md ("Limits").
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import Scenario, ScenarioError

MAX_TRACE_BYTES = 2_000_000_000
"""Largest flight recorder ``run`` keeps in memory (2 GB; writing it needs about twice that)."""
MAX_EPISODE_SECONDS = 24 * 3600.0
"""Longest estimated episode accepted (a day); longer ones are refused."""
MAX_FOOTPRINT_CELLS = 10_000_000
"""Most sensed cells per step over the fleet (UAVs × footprint cells)."""
NS_PER_CELL = 60.0
"""Measured cost of one step's map update per cell and layer (ns, paper-s2 at 400 x 400)."""
NS_PER_EVALUATION_STEP = 200.0
"""Measured planning cost per utility evaluation, horizon step and UAV (ns, ri-mac, paper-s2)."""


@dataclass(frozen=True)
class Estimate:
    """What one episode of a scenario needs.

    Attributes:
        trace_bytes: memory of the full flight recorder (``record=True``).
        footprint_cells: sensed cells per step over the fleet (UAVs × footprint capacity F).
        seconds: estimated wall time of one episode on one core.
    """

    steps: int
    cells: int
    layers: int
    uavs: int
    footprint: int
    trace_bytes: int
    footprint_cells: int
    seconds: float


def estimate(sc: Scenario) -> Estimate:
    """The memory and time one episode of ``sc`` needs (see the module docstring)."""
    from .core.model import SearchModel

    m = SearchModel.from_scenario(sc)
    t, c, n, f = sc.steps, m.n_classes, m.n_uavs, m.footprint_size
    cells = m.nx * m.ny
    k = sc.n_targets
    maps = (t + 1) * c * cells * 8 + t * c * cells * 8 + (t + 1) * c * cells  # tpm, pred, regions
    per_uav = (t + 1) * n * (2 * 8 + 8 + 1) + t * n * (f * 2 * 8 + f * c + 8)
    trace = maps + per_uav + (t + 1) * k * 2 * 8
    plan_ns = sc.planning.budget * sc.planning.horizon * n * NS_PER_EVALUATION_STEP
    step_ns = c * cells * NS_PER_CELL + n * f * c * 20.0 + plan_ns
    return Estimate(t, cells, c, n, f, int(trace), n * f, t * step_ns * 1e-9)


def human_bytes(b: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if b < 1000 or unit == "TB":
            return f"{b:.3g} {unit}"
        b /= 1000
    return f"{b:.3g} TB"  # pragma: no cover


def human_seconds(s: float) -> str:
    if s < 120:
        return f"{s:.3g} s"
    if s < 7200:
        return f"{s / 60:.3g} min"
    return f"{s / 3600:.3g} h"


def problems(sc: Scenario, record: bool) -> list[tuple[str, str, str]]:
    """``(field, value, message)`` for each bound the scenario breaks (empty: fine)."""
    e = estimate(sc)
    out: list[tuple[str, str, str]] = []
    if record and e.trace_bytes > MAX_TRACE_BYTES and e.footprint_cells <= MAX_FOOTPRINT_CELLS:
        out.append((
            "steps", f"{sc.steps} steps × {e.layers} layers × {sc.area.nx}×{sc.area.ny} cells",
            f"the flight recorder (trace.npz) would hold {human_bytes(e.trace_bytes)}, over the "
            f"limit of {human_bytes(MAX_TRACE_BYTES)}; lower steps or area.nx/area.ny, or pass "
            "--no-trace to keep only summary.json",
        ))
    if e.footprint_cells > MAX_FOOTPRINT_CELLS:
        out.append((
            "fleet.footprint", f"{e.uavs} UAVs × {e.footprint} cells",
            f"{e.footprint_cells:,} sensed cells per step, over the limit of "
            f"{MAX_FOOTPRINT_CELLS:,}; the swath (2·altitude_km·tan gamma_deg / sin alpha_deg) "
            "is far wider than the area: lower uavs.*.altitude_km or fleet.footprint.gamma_deg",
        ))
    if e.seconds > MAX_EPISODE_SECONDS and not out:
        planning = sc.planning.budget * sc.planning.horizon * e.uavs * NS_PER_EVALUATION_STEP
        field = "planning.budget" if planning > e.layers * e.cells * NS_PER_CELL else "steps"
        out.append((
            field, f"{sc.planning.budget} evaluations × horizon {sc.planning.horizon} × "
            f"{e.uavs} UAVs, {e.cells} cells, {sc.steps} steps",
            f"one episode would take about {human_seconds(e.seconds)}, over the limit of "
            f"{human_seconds(MAX_EPISODE_SECONDS)}; lower planning.budget, planning.horizon, "
            "steps or area.nx/area.ny",
        ))
    return out


def check(sc: Scenario, record: bool = False) -> Estimate:
    """Refuse a scenario whose episode would exhaust memory or time.

    Raises:
        ScenarioError: naming the field to change and how much the episode would need.
    """
    found = problems(sc, record)
    if found:
        raise ScenarioError(sc.name, list(found))
    return estimate(sc)


def describe(e: Estimate, record: bool) -> str:
    """One line: the estimate in words (``swarmsearch validate`` prints it)."""
    mem = f", trace {human_bytes(e.trace_bytes)}" if record else ""
    return f"about {human_seconds(e.seconds)} per episode on one core{mem}"


__all__ = [
    "MAX_EPISODE_SECONDS",
    "MAX_FOOTPRINT_CELLS",
    "MAX_TRACE_BYTES",
    "Estimate",
    "check",
    "describe",
    "estimate",
    "problems",
]
