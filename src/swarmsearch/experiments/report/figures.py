"""The report's figures: which figures a report holds, drawn from its tables and reruns.

The drawing itself (one function per kind of figure, PNG bytes out) is
:mod:`swarmsearch.experiments.figures`; this module decides what to draw from a store and
writes the PNGs into the report's ``figures/`` directory.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ...io import atomic_write_bytes
from .. import paper as P
from ..spec import SweepSpec, safe_name
from .tables import COUNT_BOUND, ReportTables, own_bound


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


def example_parts(spec: SweepSpec) -> list[str | None]:
    """The example reruns as independent jobs, in the report's order: None (the prior maps),
    then one per scenario (episode 0 of each of its planners, its trajectory figure)."""
    return [None, *spec.scenarios]


def examples_job(spec: SweepSpec, steps: pd.DataFrame, out: Path, colours: Mapping[str, str],
                 part: str | None) -> tuple[Examples, dict[str, str]]:
    """One part of :func:`example_parts`, in a worker process or here: (its Examples, its
    ``figs`` entries).  ``steps`` needs only episode 0's rows."""
    from ...core.sim import Simulator
    from ...io import trace_arrays
    from ...runner import run_episode
    from .. import figures as F

    ex, figs = Examples(), {}
    if part is None:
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
        return ex, figs
    name, sc = part, spec.scenarios[part]
    traces = {}
    for p in spec.planners_of(name):
        why = spec.cell(name, p).unavailable()  # resolves the stored spec (a plugin too)
        if why:
            ex.skipped.append(f"{name} × {p} ({why})")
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
    return ex, figs


def merge_examples(parts: Sequence[tuple[Examples, dict[str, str]]]
                   ) -> tuple[Examples, dict[str, str]]:
    """The results of :func:`examples_job` for every part, in the parts' order, as one."""
    ex, figs = Examples(), {}
    for e, f in parts:
        ex.checked += e.checked
        ex.skipped += e.skipped
        figs.update(f)
    return ex, figs


def _bound_curves(spec: SweepSpec, frames: Mapping[str, pd.DataFrame], scenario: str
                  ) -> dict[str, tuple[str, pd.DataFrame | None]]:
    """count -> (its own bound's name, the bound's rows of ``frames[count]`` in ``scenario``,
    or None when that bound is not in the scenario's planners)."""
    out: dict[str, tuple[str, pd.DataFrame | None]] = {}
    for count, fr in frames.items():
        b = own_bound(spec, scenario, count)
        rows = fr[(fr["scenario"] == scenario) & (fr["planner"] == b)] if b else None
        out[count] = (COUNT_BOUND[count], rows)
    return out


def figure_jobs(spec: SweepSpec, tables: ReportTables) -> list[tuple[str, ...]]:
    """The report's figures from its tables as independent jobs (:func:`draw_job`), in the
    report's order: one per scenario (``("scenario", name)``: its discovery, convergence,
    Kaplan-Meier and calibration figures) and one per rules-on / rules-off pair
    (``("rules", off, on)``).

    The discovery, rules and Kaplan-Meier figures are small multiples: a panel per contestant
    and count, the bounds drawn as grey bands in every panel of their count."""
    jobs: list[tuple[str, ...]] = [("scenario", name) for name in spec.scenarios]
    jobs += [("rules", off, on) for off, on in tables.rules_pairs]
    return jobs


def draw_job(spec: SweepSpec, tables: ReportTables, out: Path, colours: Mapping[str, str],
             job: tuple[str, ...]) -> dict[str, str]:
    """Draw one job of :func:`figure_jobs`; returns its ``figs`` entries (key -> path)."""
    from .. import figures as F

    figs: dict[str, str] = {}
    bounds = set(COUNT_BOUND.values()) | {c.planner for c in spec.cells if c.bound}
    frames = {"declared": tables.curves, "detected": tables.curves_detected}
    if job[0] == "scenario":
        name = job[1]
        sc = spec.scenarios[name]
        contestants = [p for p in spec.planners_of(name) if p not in bounds]
        ptab = P.DISCOVERY_TABLES.get(name, (None, {}))[1]
        paper_pts = {p: [(s, v) for s, v in zip(P.TABLE_STEPS, vals, strict=True)
                         if s <= sc.steps] for p, vals in ptab.items()}
        if contestants:
            rel = f"figures/discovery_{safe_name(name)}.png"
            here = {c: f[f["scenario"] == name] for c, f in frames.items()}
            _write(out / rel, F.discovery_panels(
                here, contestants, sc.n_targets,
                f"{name}: targets declared and first detected ({sc.n_targets} targets)",
                _bound_curves(spec, frames, name), paper_pts))
            figs[f"disc:discovery {name}"] = rel
        cv = tables.convergence[tables.convergence["scenario"] == name]
        if len(cv):
            rel = f"figures/convergence_{safe_name(name)}.png"
            _write(out / rel, F.convergence_curves(
                cv, spec.planners_of(name), colours, f"{name}: fitness convergence"))
            figs[f"conv:convergence {name}"] = rel
        km = tables.km[tables.km["scenario"] == name] if len(tables.km) else tables.km
        if len(km) and contestants:
            kb = {c: (COUNT_BOUND[c],
                      km[(km["planner"] == b) & (km["count"] == c) & (km["class"] == "all")]
                      if (b := own_bound(spec, name, c)) else None)
                  for c in ("declared", "detected")}
            rel = f"figures/km_{safe_name(name)}.png"
            _write(out / rel, F.km_panels(
                km, contestants, f"{name}: time to each count (Kaplan-Meier, 95% band)", kb))
            figs[f"km:{name}"] = rel
        cal = tables.calibration
        cal = cal[(cal["scenario"] == name) & (cal["n"] > 0)] if len(cal) else cal
        with_cal = [p for p in spec.planners_of(name) if (cal["planner"] == p).any()] \
            if len(cal) else []
        if with_cal:
            rel = f"figures/calibration_{safe_name(name)}.png"
            _write(out / rel, F.calibration_panels(
                cal, with_cal, f"{name}: mean log score of the true targets' cells"))
            figs[f"cal:{name}"] = rel
        return figs
    off, on = job[1], job[2]
    common = [p for p in spec.planners_of(on) if p in spec.planners_of(off)
              and p not in bounds]
    if not common:
        return figs
    rel = f"figures/rules_{safe_name(on)}_vs_{safe_name(off)}.png"
    n_t = spec.scenarios[on].n_targets
    s3_pts = {k: v for k, v in P.S3_POINTS.items() if k in (on, off)}
    eff = tables.rules_effect
    eff = eff[(eff["on"] == on) & (eff["off"] == off)]
    here = {c: f[f["scenario"].isin([on, off])] for c, f in frames.items()}
    _write(out / rel, F.rules_panels(
        here, eff, off, on, common, n_t,
        f"rules on ({on}) against off ({off}), per planner",
        _bound_curves(spec, frames, on), s3_pts or None))
    figs[f"rules:rules {on} vs {off}"] = rel
    return figs
