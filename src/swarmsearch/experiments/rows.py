"""Flat rows of a finished episode, and the Arrow schemas of the store's tables.

A sweep turns every (scenario, planner, episode) into rows of three tables (see
docs/experiments.md for every column):

* ``steps``: one row per step t = 1..T: targets found (a declared true contact) and first
  detected (a true detection reading on the target's cell) and false contacts after step t, the
  utility (fitness) of the decision taken before it, evaluations spent on it, and the map's
  calibration log scores after it (``log_score``, ``log_score_empty``; NaN in stores written
  before they were recorded);
* ``episodes``: one row per episode with its totals;
* ``convergence``: one row per optimiser iteration of the episode's mean convergence curve (only
  for planners whose decisions return ``Decision.convergence``).

All columns are deterministic functions of (scenario, planner, root seed, episode) except
:data:`TIMING_COLUMNS` (wall-clock planning times), which identity comparisons leave out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from ..config import CLASSES
from ..runner import EpisodeResult

KEY_COLUMNS: tuple[str, ...] = ("scenario", "planner", "episode")
"""Columns that identify an episode; every table starts with them."""

TIMING_COLUMNS: tuple[str, ...] = ("plan_ms_mean", "plan_ms_median", "plan_ms_max")
"""Wall-clock columns of the episodes table: machine- and load-dependent, so they are excluded
when stores are compared for identity (:meth:`Store.read_episodes` with ``timing=False``)."""

COMMS_COLUMNS: tuple[str, ...] = (
    "messages_per_uav_step", "bytes_per_uav_step", "disagreement_mean", "staleness_mean",
    "staleness_max", "uav_declarations", "merged_declarations",
)
"""Episode columns of own beliefs (``[comms] belief = "own"``, docs/model.md,
"Communication"): messages and bytes sent per UAV per step, the maps' mean disagreement and the
mean and largest staleness, every UAV's declarations and those merged as one fleet contact;
NaN under the shared belief and in stores written before them.  The steps table's
``disagreement`` and ``staleness`` are the per-step series."""

STEPS_SCHEMA = pa.schema(
    [
        ("scenario", pa.string()),
        ("planner", pa.string()),
        ("episode", pa.int64()),
        ("step", pa.int64()),
        ("found", pa.int64()),
        ("detected", pa.int64()),
        ("false_contacts", pa.int64()),
        ("fitness", pa.float64()),
        ("evaluations", pa.int64()),
        ("log_score", pa.float64()),
        ("log_score_empty", pa.float64()),
        ("disagreement", pa.float64()),
        ("staleness", pa.float64()),
    ]
)

EPISODES_SCHEMA = pa.schema(
    [
        ("scenario", pa.string()),
        ("planner", pa.string()),
        ("episode", pa.int64()),
        ("seed", pa.int64()),
        ("steps", pa.int64()),
        ("n_targets", pa.int64()),
        ("found", pa.int64()),
        *[(f"found_{c}", pa.int64()) for c in CLASSES],
        ("first_found_step", pa.list_(pa.int64())),
        ("first_target_step", pa.int64()),
        ("all_found_step", pa.int64()),
        ("detected", pa.int64()),
        *[(f"detected_{c}", pa.int64()) for c in CLASSES],
        ("first_detected_step", pa.list_(pa.int64())),
        ("all_detected_step", pa.int64()),
        ("target_class", pa.list_(pa.int64())),
        ("false_contacts", pa.int64()),
        ("duplicate_contacts", pa.int64()),
        ("contacts", pa.int64()),
        ("rule_events", pa.int64()),
        ("path_km", pa.float64()),
        ("separation_violations", pa.int64()),
        ("comm_violations", pa.int64()),
        ("airspace_violations", pa.int64()),
        ("violations", pa.int64()),
        ("min_separation_km", pa.float64()),
        ("uavs_lost", pa.int64()),
        ("steps_in_threat", pa.int64()),
        ("budget", pa.int64()),
        ("horizon", pa.int64()),
        ("evaluations_mean", pa.float64()),
        ("evaluations_max", pa.int64()),
        ("fitness_mean", pa.float64()),
        ("fitness_final", pa.float64()),
        *[(c, pa.float64()) for c in COMMS_COLUMNS],
        *[(c, pa.float64()) for c in TIMING_COLUMNS],
    ]
)

CONVERGENCE_SCHEMA = pa.schema(
    [
        ("scenario", pa.string()),
        ("planner", pa.string()),
        ("episode", pa.int64()),
        ("iteration", pa.int64()),
        ("fitness", pa.float64()),
        ("decisions", pa.int64()),
    ]
)

SCHEMAS: dict[str, pa.Schema] = {
    "steps": STEPS_SCHEMA,
    "episodes": EPISODES_SCHEMA,
    "convergence": CONVERGENCE_SCHEMA,
}
"""The store's tables and their schemas, in the order a task's files are committed (the
episodes file last: it is the commit marker)."""

TABLE_ORDER: tuple[str, ...] = ("convergence", "steps", "episodes")

SORT_KEYS: dict[str, tuple[str, ...]] = {
    "steps": ("scenario", "planner", "episode", "step"),
    "episodes": ("scenario", "planner", "episode"),
    "convergence": ("scenario", "planner", "episode", "iteration"),
}


def mean_convergence(curves: list[np.ndarray]) -> np.ndarray:
    """The mean of an episode's per-decision convergence curves (best utility per iteration).

    Curves of different lengths are padded with their last value (best-so-far stays put once
    an optimiser stops), so every decision counts at every iteration.

    Args:
        curves: one 1-D array per decision that returned a curve.

    Returns:
        [I] mean curve, I the longest curve's length; empty when there are no curves.
    """
    curves = [np.asarray(c, dtype=float).reshape(-1) for c in curves if np.size(c)]
    if not curves:
        return np.zeros(0)
    n = max(len(c) for c in curves)
    padded = np.stack([np.concatenate([c, np.full(n - len(c), c[-1])]) for c in curves])
    return padded.mean(axis=0)


def _per_step(a: np.ndarray, n: int) -> list[float]:
    """A per-step array as a list of n floats (NaN where the episode did not record it)."""
    a = np.asarray(a, dtype=float).reshape(-1)
    out = np.full(n, np.nan)
    out[: min(n, a.size)] = a[:n]
    return out.tolist()


def comms_columns(res: EpisodeResult) -> dict[str, float]:
    """The :data:`COMMS_COLUMNS` of an episode (NaN under the shared belief)."""
    own = res.sim.own
    if own is None:
        return {c: float("nan") for c in COMMS_COLUMNS}
    s = own.summary(res.sim.steps)
    return {
        "messages_per_uav_step": float(s["messages_per_uav_step"]),
        "bytes_per_uav_step": float(s["bytes_per_uav_step"]),
        "disagreement_mean": float(s["disagreement_mean"]),
        "staleness_mean": float(s["staleness_mean"]),
        "staleness_max": float(s["staleness_max"]),
        "uav_declarations": float(sum(s["declarations"])),
        "merged_declarations": float(s["merged_declarations"]),
    }


def episode_rows(res: EpisodeResult, scenario: str) -> dict[str, dict[str, list[Any]]]:
    """The rows of one finished episode as columns, one mapping per table.

    Args:
        res: the finished episode (``record=False`` is enough).
        scenario: the scenario's name in the sweep.

    Returns:
        ``{"steps": {...}, "episodes": {...}, "convergence": {...}}``, each a column -> list
        mapping matching :data:`SCHEMAS`.
    """
    sim = res.sim
    sc = sim.scenario
    n = sim.steps
    ep = int(sim.episode)
    first = np.asarray(sim.first_found, dtype=np.int64)
    steps = {
        "scenario": [scenario] * n,
        "planner": [res.planner] * n,
        "episode": [ep] * n,
        "step": list(range(1, n + 1)),
        "found": sim.found_series[1:].astype(np.int64).tolist(),
        "detected": sim.detected_series[1:].astype(np.int64).tolist(),
        "false_contacts": sim.false_series[1:].astype(np.int64).tolist(),
        "fitness": np.asarray(res.utility, dtype=float).tolist(),
        "evaluations": np.asarray(res.evaluations, dtype=np.int64).tolist(),
        "log_score": _per_step(res.log_score, n),
        "log_score_empty": _per_step(res.log_score_empty, n),
        "disagreement": (sim.own.disagreement[1:n + 1].tolist() if sim.own is not None
                         else [float("nan")] * n),
        "staleness": (sim.own.staleness[1:n + 1].tolist() if sim.own is not None
                      else [float("nan")] * n),
    }
    util = np.asarray(res.utility, dtype=float)
    fin = util[np.isfinite(util)]
    cls = np.asarray(sim.targets.cls)
    found_mask = first >= 0
    first_det = np.asarray(sim.first_detected, dtype=np.int64)
    det_mask = first_det >= 0
    kinds = [c.kind for c in sim.contacts]
    viol = int(sim.separation_violations + sim.comm_violations + sim.airspace_violations)
    plan_ms = np.asarray(res.plan_ms, dtype=float)
    row: dict[str, Any] = {
        "scenario": scenario,
        "planner": res.planner,
        "episode": ep,
        "seed": int(sim.seed),
        "steps": int(n),
        "n_targets": int(len(first)),
        "found": int(found_mask.sum()),
        **{f"found_{c}": int((found_mask & (cls == k)).sum()) for k, c in enumerate(CLASSES)},
        "first_found_step": first.tolist(),
        "first_target_step": int(first[found_mask].min()) if found_mask.any() else -1,
        "all_found_step": int(first.max()) if found_mask.all() and len(first) else -1,
        "detected": int(det_mask.sum()),
        **{f"detected_{c}": int((det_mask & (cls == k)).sum()) for k, c in enumerate(CLASSES)},
        "first_detected_step": first_det.tolist(),
        "all_detected_step": int(first_det.max()) if det_mask.all() and len(first_det) else -1,
        "target_class": cls.astype(np.int64).tolist(),
        "false_contacts": int(sim.false_contacts),
        "duplicate_contacts": int(sim.duplicate_contacts),
        "contacts": int(len(kinds)),
        "rule_events": int(len(sim.rule_events)),
        "path_km": float(np.sum(sim.path_km)),
        "separation_violations": int(sim.separation_violations),
        "comm_violations": int(sim.comm_violations),
        "airspace_violations": int(sim.airspace_violations),
        "violations": viol,
        "min_separation_km": (
            float(sim.min_separation) if np.isfinite(sim.min_separation) else float("nan")
        ),
        "uavs_lost": int(sim.uavs_lost),
        "steps_in_threat": int(sim.steps_in_threat),
        "budget": int(sc.planning.budget),
        "horizon": int(sc.planning.horizon),
        "evaluations_mean": float(np.mean(res.evaluations)) if n else 0.0,
        "evaluations_max": int(np.max(res.evaluations)) if n else 0,
        "fitness_mean": float(fin.mean()) if fin.size else float("nan"),
        "fitness_final": float(fin[-1]) if fin.size else float("nan"),
        **comms_columns(res),
        "plan_ms_mean": float(plan_ms.mean()) if n else 0.0,
        "plan_ms_median": float(np.median(plan_ms)) if n else 0.0,
        "plan_ms_max": float(plan_ms.max()) if n else 0.0,
    }
    episodes = {k: [v] for k, v in row.items()}
    curve = mean_convergence(res.convergence)
    m = len(curve)
    convergence = {
        "scenario": [scenario] * m,
        "planner": [res.planner] * m,
        "episode": [ep] * m,
        "iteration": list(range(m)),
        "fitness": curve.tolist(),
        "decisions": [len([c for c in res.convergence if np.size(c)])] * m,
    }
    return {"steps": steps, "episodes": episodes, "convergence": convergence}


def merge_columns(parts: list[dict[str, list[Any]]], schema: pa.Schema) -> pa.Table:
    """Concatenate column mappings into one Arrow table of ``schema``."""
    cols: dict[str, list[Any]] = {name: [] for name in schema.names}
    for p in parts:
        for name in schema.names:
            cols[name].extend(p[name])
    return pa.table(cols, schema=schema)
