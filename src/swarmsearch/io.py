"""Writing an episode's results: ``summary.json`` and the ``trace.npz`` flight recorder.

Files are written to a temporary name and renamed into place, so an interrupted run never leaves
a half-written file under the final name.  Result files hold data only (no pickles).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .runner import EpisodeResult

CONTACT_KINDS = ("true", "duplicate", "false")
"""Codes of ``contact_kind`` in the trace."""

TRACE_KEYS = (
    "uav_xy",
    "uav_heading",
    "uav_alive",
    "target_xy",
    "tpm",
    "tpm_predicted",
    "sensed",
    "reading",
    "rule_update",
    "rule_id",
    "action",
    "regions",
)
OWN_TRACE_KEYS = ("tpm_uav", "regions_uav", "heard", "links", "messages", "bytes")
"""Under own beliefs (``[comms] belief = "own"``): every UAV's map and rule regions, what it has
heard, the delivered messages and what each UAV sent (docs/cli.md, trace.npz)."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode())


def trace_arrays(res: EpisodeResult) -> dict[str, Any]:
    """The trace's arrays (docs/cli.md lists each with its shape and units); the scalars
    (``cell_km``, ``dt_s``, ...) are NumPy scalars."""
    sim = res.sim
    if not sim.record:
        raise ValueError("the episode was run with record=False: no flight recorder")
    m = sim.model
    out: dict[str, Any] = {k: sim.rec[k] for k in TRACE_KEYS}
    if sim.own is not None:
        out.update({k: sim.rec[k] for k in OWN_TRACE_KEYS})
        out["uav_first_found_step"] = sim.own.uav_first_found.copy()
        out["disagreement"] = sim.own.disagreement.copy()
        out["staleness"] = sim.own.staleness.copy()
    out["target_class"] = sim.targets.cls.copy()
    out["cell_km"] = np.float64(m.cell_km)
    out["dt_s"] = np.float64(m.dt_s)
    out["speed_kmh"] = m.speed_kmh.copy()
    out["target_speed_kmh"] = sim.targets.speed_kmh.copy()
    out["max_turn_rad"] = np.float64(m.max_turn_rad)
    out["turns_rad"] = m.turns.copy()
    out["airspace_km"] = np.array(m.airspace, dtype=float)
    out["pd"] = m.pd.copy()
    out["pf"] = m.pf.copy()
    out["exclusion_cells"] = np.int64(sim._exclusion)
    out["carries"] = m.carries.copy()
    out["found_by_step"] = sim.found_series.copy()
    out["first_found_step"] = sim.first_found.copy()
    out["detected_by_step"] = sim.detected_series.copy()
    out["first_detected_step"] = sim.first_detected.copy()
    out["reports_km"] = sim.reports.copy()
    out["plan_ms"] = res.plan_ms.copy()
    if res.compile_ms is not None:
        out["compile_ms"] = res.compile_ms.copy()
    out["evaluations"] = res.evaluations.copy()
    out["utility"] = res.utility.copy()
    contacts = sim.contacts
    out["contact_cell"] = np.array([c.cell for c in contacts], dtype=np.int64).reshape(-1, 2)
    out["contact_class"] = np.array([c.cls for c in contacts], dtype=np.int64)
    out["contact_step"] = np.array([c.step for c in contacts], dtype=np.int64)
    out["contact_target"] = np.array([c.target for c in contacts], dtype=np.int64)
    out["contact_kind"] = np.array([CONTACT_KINDS.index(c.kind) for c in contacts], dtype=np.int64)
    if res.convergence and len({len(c) for c in res.convergence}) == 1:
        out["convergence"] = np.stack(res.convergence)
    paths = [p for p in res.paths if p is not None]
    if paths and len(paths) == len(res.paths) and len({p.shape for p in paths}) == 1:
        out["planned_paths"] = np.stack(paths)
    return out


def write_trace(path: Path, res: EpisodeResult) -> None:
    import io as _io

    buf = _io.BytesIO()
    np.savez_compressed(buf, **trace_arrays(res))
    atomic_write_bytes(path, buf.getvalue())


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
