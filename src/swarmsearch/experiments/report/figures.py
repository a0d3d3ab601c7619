"""The report's figures: which figures a report holds, drawn from its tables and reruns.

The drawing itself (one function per kind of figure, PNG bytes out) is
:mod:`swarmsearch.experiments.figures`; this module decides what to draw from a store and
writes the PNGs into the report's ``figures/`` directory.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ...io import atomic_write_bytes
from .. import paper as P
from ..spec import SweepSpec, safe_name
from .tables import ReportTables


def _write(path: Path, data: bytes) -> None:
    atomic_write_bytes(path, data)


@dataclass
class Examples:
    """What the example reruns produced (for the report's text)."""

    figures: dict[str, str] = field(default_factory=dict)
    """figure key -> relative path."""
    checked: list[tuple[str, str, bool]] = field(default_factory=list)
    """(scenario, planner, rerun matches the stored episode 0)."""
    skipped: list[str] = field(default_factory=list)


def run_examples(spec: SweepSpec, steps: pd.DataFrame, out: Path, colours: Mapping[str, str],
              figs: dict[str, str]) -> Examples:
    from ...core.sim import Simulator
    from ...io import trace_arrays
    from ...planners import planner_names
    from ...runner import run_episode
    from .. import figures as F

    ex = Examples()
    # one prior figure per distinct prior map (rules on and off share a world but, with
    # prior.subsurface_source = "rules", not the submarine layer)
    priors: dict[bytes, tuple[Any, list[str]]] = {}
    for name, sc in spec.scenarios.items():
        try:
            sim = Simulator(sc, spec.seed, 0, record=False)
        except (ValueError, OSError) as exc:
            ex.skipped.append(f"prior of {name} ({exc})")
            continue
        key = sc.world_key().to_bytes(4, "little") + sim.prior.tobytes()
        priors.setdefault(key, (sim, []))[1].append(name)
    for sim, names in priors.values():
        rel = f"figures/prior_{safe_name(names[0])}.png"
        _write(out / rel, F.prior_map(sim.prior, sim.model.cell_km, sim.reports,
                                      sim.targets.xy, sim.targets.cls,
                                      f"prior TPM, episode 0 — {', '.join(names)}"))
        figs[f"prior:prior {', '.join(names)}"] = rel
    registered = set(planner_names())
    for name, sc in spec.scenarios.items():
        traces = {}
        for p in spec.planners_of(name):
            if p not in registered:
                ex.skipped.append(f"{name} × {p} (planner not registered)")
                continue
            try:
                res = run_episode(sc, p, seed=spec.seed, episode=0, record=True)
            except Exception as exc:  # a broken planner must not cost the whole report
                ex.skipped.append(f"{name} × {p} ({type(exc).__name__}: {exc})")
                continue
            traces[p] = trace_arrays(res)
            stored = steps[(steps["scenario"] == name) & (steps["planner"] == p)
                           & (steps["episode"] == 0)].sort_values("step")
            if len(stored):
                ok = (np.array_equal(stored["found"].to_numpy(), res.sim.found_series[1:])
                      and np.array_equal(stored["detected"].to_numpy(),
                                         res.sim.detected_series[1:])
                      and np.array_equal(stored["false_contacts"].to_numpy(),
                                         res.sim.false_series[1:]))
                ex.checked.append((name, p, bool(ok)))
        if traces:
            rel = f"figures/trajectories_{safe_name(name)}.png"
            _write(out / rel, F.trajectories(traces, f"{name}: episode 0, seed {spec.seed}"))
            figs[f"traj:trajectories {name}"] = rel
    return ex


def draw_figures(spec: SweepSpec, tables: ReportTables, out: Path, colours: Mapping[str, str],
                 figs: dict[str, str]) -> None:
    """Draw the discovery, convergence and rules figures into ``out/figures`` (keys into
    ``figs``: ``"disc:..."``, ``"conv:..."``, ``"rules:..."`` -> relative path)."""
    from .. import figures as F

    for name, sc in spec.scenarios.items():
        c = tables.curves[tables.curves["scenario"] == name]
        ptab = P.DISCOVERY_TABLES.get(name, (None, {}))[1]
        paper_pts = {p: [(s, v) for s, v in zip(P.TABLE_STEPS, vals, strict=True)
                         if s <= sc.steps] for p, vals in ptab.items()}
        rel = f"figures/discovery_{safe_name(name)}.png"
        cd = tables.curves_detected[tables.curves_detected["scenario"] == name]
        _write(out / rel, F.discovery_curves(
            c, spec.planners_of(name), colours, f"{name}: targets found ({sc.n_targets} targets)",
            sc.n_targets, paper_pts, detected=cd))
        figs[f"disc:discovery {name}"] = rel
        cv = tables.convergence[tables.convergence["scenario"] == name]
        if len(cv):
            rel = f"figures/convergence_{safe_name(name)}.png"
            _write(out / rel, F.convergence_curves(
                cv, spec.planners_of(name), colours, f"{name}: fitness convergence"))
            figs[f"conv:convergence {name}"] = rel
    for off, on in tables.rules_pairs:
        common = [p for p in spec.planners_of(on) if p in spec.planners_of(off)]
        rel = f"figures/rules_{safe_name(on)}_vs_{safe_name(off)}.png"
        n_t = spec.scenarios[on].n_targets
        s3_pts = {k: v for k, v in P.S3_POINTS.items() if k in (on, off)}
        _write(out / rel, F.rules_on_off(
            tables.curves, off, on, common, colours, n_t,
            f"rules on ({on}) vs off ({off}): targets found", s3_pts or None,
            detected=tables.curves_detected))
        figs[f"rules:rules {on} vs {off}"] = rel
