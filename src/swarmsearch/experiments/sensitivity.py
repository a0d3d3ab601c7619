"""Sensitivity of an outcome to a scenario's values: one factor at a time, or Morris screening.

A *factor* is any dotted key that ``--set`` accepts (``tpm.confirm_threshold``,
``fleet.max_turn_deg``, ``formations.0.members.1.distance_km``, ...) with its levels.  Each
design point is the scenario with some factors changed; every point is one scenario of an
ordinary sweep (:func:`~swarmsearch.experiments.sweep.execute_sweep`), so it runs in the same
resumable store, on local workers or a Dask cluster, and costs what a sweep of its size costs.

Common random numbers: every point flies the same episodes 0..N-1 under the same root seed, and
its world streams are pinned to its baseline scenario's (:attr:`Scenario.world_stream`), so a
factor that is part of the world (the prior's noise, a submarine's stand-off) changes what the
draws mean, not the draws.  The outcome of an episode is a planner's count (declared ``found`` or
first ``detected``) after a step; with two scenarios A and B it is the paired difference
A - B of the same episode (e.g. paper-s2 - paper-s1: the rules' effect); with ``versus`` it is
the planner minus the best (highest mean) of the ``versus`` planners at that point.

Designs:

* ``oat`` (one at a time): each level of each factor against the scenario's own value, paired
  per episode: the mean of the per-episode differences, its Student-t 95 % CI, and the Wilcoxon
  signed-rank p with Holm's correction over every (factor, level) of one planner, count and step
  (:mod:`.stats`);
* ``morris``: SALib's Morris trajectories over ranges (``KEY=LO:HI``) or lists of choices; per
  factor the elementary effects' signed mean mu, absolute mean mu* and spread sigma (SALib), the
  t CI of mu over the trajectories and the Holm-corrected signed-rank p of the effects against 0.
  An effect is the change of the outcome per whole range of the factor.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import resources
from ..config import Scenario, ScenarioError
from ..planners import validate_planner_tables
from .reproduce import REPORTING_SEED
from .spec import SweepSpec
from .stats import holm, mean_ci, wilcoxon_paired

DESIGNS = ("oat", "morris")
COUNTS: dict[str, str] = {"declared": "found", "detected": "detected"}
"""The two counts and their steps-table columns."""
MAX_POINTS = 5000
"""Most design points (scenarios) one sensitivity accepts."""

CSV_COLUMNS = ["design", "scenario", "planner", "versus", "factor", "level", "baseline", "count",
               "step", "n", "mean", "mean_lo", "mean_hi", "diff", "ci_lo", "ci_hi", "p_raw", "p",
               "mu_star", "sigma", "mu_star_conf"]


class SensitivityError(ValueError):
    """A factor, level or design the sensitivity refuses (before any work)."""


# ---------------------------------------------------------------------- factors
@dataclass(frozen=True)
class Factor:
    """One ``--factor KEY=...``: a list of levels (``V1,V2,...``) or a range (``LO:HI``)."""

    key: str
    levels: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None

    @property
    def is_range(self) -> bool:
        return self.low is not None

    @property
    def keys(self) -> list[str]:
        """The keys a level sets: one, or several joined by ``&`` (a combination)."""
        return [k.strip() for k in self.key.split("&")]

    def changes(self, value: Any) -> dict[str, Any]:
        """What a level changes: ``{key: value}``, or each key its entry of the level's list."""
        ks = self.keys
        if len(ks) == 1:
            return {ks[0]: value}
        return dict(zip(ks, value, strict=True))

    def describe(self) -> str:
        if self.is_range:
            return f"{_fmt(self.low)}:{_fmt(self.high)}"
        return ",".join(_fmt(v) for v in self.levels)

    def value(self, u: float, integer: bool = False) -> Any:
        """The factor's value at ``u`` in [0, 1] (Morris' unit space)."""
        if self.is_range:
            assert self.low is not None and self.high is not None
            v = self.low + float(u) * (self.high - self.low)
            return int(round(v)) if integer else float(v)
        k = len(self.levels)
        return self.levels[min(k - 1, int(math.floor(float(u) * k + 1e-9)))]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ",".join(_fmt(x) for x in v) + "]"
    return str(v)


def _toml_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def split_top(text: str) -> list[str]:
    """Split on commas outside brackets: ``[1.0,2.5],[0.5,1]`` -> two items."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [s.strip() for s in out]


_RANGE = re.compile(r"^\s*([-+0-9.eE]+)\s*:\s*([-+0-9.eE]+)\s*$")


def parse_factor(text: str) -> Factor:
    """``KEY=V1,V2,...`` (values read as TOML, bare words as strings) or ``KEY=LO:HI``.

    Raises:
        SensitivityError: no ``=``, an empty key or level, a level given twice, a bad range.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise SensitivityError(f"--factor: expected KEY=V1,V2,... or KEY=LO:HI, got {text!r}")
    m = _RANGE.match(raw)
    if m:
        try:
            lo, hi = float(m.group(1)), float(m.group(2))
        except ValueError:
            raise SensitivityError(f"--factor {key}: {raw!r} is not a range LO:HI") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise SensitivityError(f"--factor {key}: range {raw!r} needs finite LO < HI")
        return Factor(key, low=lo, high=hi)
    items = split_top(raw)
    if any(not s for s in items):
        raise SensitivityError(f"--factor {key}: empty level in {raw!r}")
    levels = tuple(_toml_value(s) for s in items)
    n_keys = len(key.split("&"))
    if n_keys > 1:
        if any(not k.strip() for k in key.split("&")):
            raise SensitivityError(f"--factor {key}: empty key in the combination")
        bad = [v for v in levels if not isinstance(v, list) or len(v) != n_keys]
        if bad:
            raise SensitivityError(
                f"--factor {key}: a combination of {n_keys} keys takes levels that are lists of "
                f"{n_keys} values, one per key, e.g. [{','.join(['V'] * n_keys)}]; got "
                f"{_fmt(bad[0])}")
    seen: list[Any] = []
    for v in levels:
        if v in seen:
            raise SensitivityError(f"--factor {key}: level {_fmt(v)} is given twice")
        seen.append(v)
    return Factor(key, levels=levels)


def get_path(data: Mapping[str, Any], key: str) -> Any:
    """The value at a dotted path of a scenario's data, or None where it is unset (a ``*``
    stands for the first entry it matches, see :func:`expand_key`)."""
    if "*" in key.split("."):
        keys = expand_key(data, key)
        return get_path(data, keys[0]) if keys else None
    node: Any = data
    for p in key.split("."):
        if isinstance(node, list) and p.isdigit() and int(p) < len(node):
            node = node[int(p)]
        elif isinstance(node, Mapping) and p in node:
            node = node[p]
        else:
            return None
    return node


def own_value(data: Mapping[str, Any], f: Factor) -> Any:
    """A scenario's own value of a factor (a list of values for a combination; None: unset)."""
    vals = [get_path(data, k) for k in f.keys]
    return vals[0] if len(vals) == 1 else vals


def expand_key(data: Mapping[str, Any], key: str) -> list[str]:
    """``formations.*.members.1.distance_km`` -> one key per list entry the rest of the path
    exists in (``*`` stands for every index of a list); a key without ``*`` is itself."""
    if "*" not in key.split("."):
        return [key]
    parts = key.split(".")
    i = parts.index("*")
    node = get_path(data, ".".join(parts[:i])) if i else data
    if not isinstance(node, list):
        return []
    out: list[str] = []
    for j in range(len(node)):
        k = ".".join([*parts[:i], str(j), *parts[i + 1:]])
        if "*" in parts[i + 1:]:
            out += expand_key(data, k)
        elif get_path(data, k) is not None:
            out.append(k)
    return out


def expand_changes(data: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in changes.items():
        for kk in expand_key(data, k):
            out[kk] = v
    return out


# ---------------------------------------------------------------------- the design
@dataclass(frozen=True)
class Point:
    """One design point: the changes it makes to every base scenario."""

    label: str
    changes: Mapping[str, Any]
    factor: str = ""
    level: Any = None


@dataclass
class Design:
    """Everything a sensitivity computes: base scenarios, factors, points, their scenarios."""

    kind: str
    bases: list[Scenario]
    factors: list[Factor]
    points: list[Point]
    scenarios: dict[tuple[str, str], Scenario]
    """(base name, point label) -> the point's scenario (its name in the store)."""
    planners: list[str]
    runs: int
    seed: int
    at: list[int]
    versus: list[str] = field(default_factory=list)
    unit: np.ndarray | None = None
    """Morris: the points in unit space, shape (points, factors)."""
    morris_levels: int = 4

    @property
    def outcome_name(self) -> str:
        """The primary outcome's scenario: ``A``, or ``A - B``."""
        return " - ".join(b.name for b in self.bases)

    @property
    def outcome_labels(self) -> list[str]:
        """Every outcome scenario of the table: ``A``; or ``A - B``, ``A`` and ``B``."""
        names = [b.name for b in self.bases]
        return names if len(names) == 1 else [self.outcome_name, *names]

    def spec(self) -> SweepSpec:
        scs: dict[str, Scenario] = {}
        for sc in self.scenarios.values():
            scs.setdefault(sc.name, sc)
        return SweepSpec.build(self.seed, [(list(scs.values()), self.planners, self.runs)])

    def to_json(self) -> dict[str, Any]:
        return {
            "design": self.kind,
            "scenarios": [b.name for b in self.bases],
            "planners": self.planners,
            "versus": self.versus,
            "runs": self.runs,
            "seed": self.seed,
            "at": self.at,
            "factors": [{"key": f.key, "levels": f.describe()} for f in self.factors],
            "points": [
                {"label": p.label, "factor": p.factor, "level": _fmt(p.level),
                 "changes": {k: v for k, v in p.changes.items()},
                 "store_scenarios": [self.scenarios[(b.name, p.label)].name for b in self.bases]}
                for p in self.points
            ],
        }


def _level_scenario(base: Scenario, label: str, changes: Mapping[str, Any],
                    factor_text: str) -> Scenario:
    """The base scenario with ``changes``, renamed and pinned to the base's world streams."""
    if not changes:
        return base
    name = f"{base.name}+{label}"
    if len(name) > 100:
        raise SensitivityError(f"--factor {factor_text}: scenario name {name!r} is too long")
    try:
        sc = base.with_updates(**expand_changes(base.to_dict(), changes))
        if sc.digest() == base.digest():
            return base  # the scenario's own value: the baseline itself
        sc = sc.with_updates(name=name, world_stream=base.world_key(),
                             description=f"{base.name} with " + ", ".join(
                                 f"{k}={_fmt(v)}" for k, v in changes.items()))
        validate_planner_tables(sc)
        resources.check(sc, record=False)
    except ScenarioError as exc:
        raise SensitivityError(f"--factor {factor_text}: makes {base.name} invalid: {exc}"
                               ) from None
    return sc


def _check_keys(bases: Sequence[Scenario], factors: Sequence[Factor]) -> None:
    keys = [f.key for f in factors]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise SensitivityError(f"--factor: {dup[0]!r} is given twice; name each factor once")
    for f in factors:
        for key in f.keys:
            if key in ("name", "world_stream"):
                raise SensitivityError(f"--factor {key}: not a factor (it names the scenario or "
                                       "its random streams)")
            for b in bases:
                keys = expand_key(b.to_dict(), key)
                if not keys:
                    raise SensitivityError(f"--factor {key}: '*' matches no entry of {b.name}")
                own = get_path(b.to_dict(), keys[0])
                if isinstance(own, Mapping):
                    raise SensitivityError(f"--factor {key}: is a table of {b.name}; name one "
                                           f"of its values ({', '.join(sorted(own)[:6])})")


def build_design(
    scenarios: Sequence[Scenario],
    planners: Sequence[str],
    factors: Sequence[Factor],
    runs: int,
    *,
    design: str = "oat",
    seed: int = REPORTING_SEED,
    steps: int | None = None,
    at: Sequence[int] | None = None,
    versus: Sequence[str] = (),
    trajectories: int = 10,
    morris_levels: int = 4,
) -> Design:
    """Resolve and validate every design point before any episode runs.

    Args:
        scenarios: one base scenario, or two (the outcome is A - B per episode).
        planners: planners to fly (the ``versus`` planners among them).
        factors: parsed ``--factor`` values.
        runs: paired episodes per design point.
        design: ``oat`` or ``morris``.
        seed: root seed.
        steps: override every scenario's steps.
        at: the steps whose counts are the outcomes (default every 20 steps and the last).
        versus: the outcome of each other planner is it minus the best of these.
        trajectories: Morris trajectories r (points: r (k + 1)).
        morris_levels: Morris grid levels p (even; SALib's ``num_levels``).

    Raises:
        SensitivityError: a bad factor, level, range, design or step (naming it).
        ScenarioError: an invalid planner table or scenario.
    """
    if design not in DESIGNS:
        raise SensitivityError(f"--design: {design!r} is not one of {', '.join(DESIGNS)}")
    if not 1 <= len(scenarios) <= 2:
        raise SensitivityError(f"SCENARIO: one or two scenarios, got {len(scenarios)}")
    if len(scenarios) == 2 and scenarios[0].name == scenarios[1].name:
        raise SensitivityError(f"SCENARIO: {scenarios[0].name!r} is given twice")
    if not factors:
        raise SensitivityError("--factor: give at least one factor, e.g. "
                               "--factor tpm.confirm_threshold=0.5,0.7")
    bases = [sc.with_updates(steps=steps) if steps is not None else sc for sc in scenarios]
    T = min(b.steps for b in bases)
    if at is None:
        at_steps = sorted({s for s in range(20, T + 1, 20)} | {T})
    else:
        at_steps = sorted(set(int(s) for s in at))
        bad = [s for s in at_steps if not 1 <= s <= T]
        if bad:
            raise SensitivityError(f"--at: step {bad[0]} is outside 1..{T} (the episodes' length)")
    versus = list(versus)
    for v in versus:
        if v not in planners:
            raise SensitivityError(f"--versus: {v!r} is not among --planners")
    if versus and not [p for p in planners if p not in versus]:
        raise SensitivityError("--versus: every planner is a rival; name at least one planner "
                               "in --planners that is not in --versus")
    _check_keys(bases, factors)
    points: list[Point] = [Point("base", {})]
    unit = None
    if design == "oat":
        for fi, f in enumerate(factors):
            if f.is_range:
                raise SensitivityError(f"--factor {f.key}={f.describe()}: a range is for "
                                       "--design morris; oat takes a list of levels V1,V2,...")
            for li, v in enumerate(f.levels):
                points.append(Point(f"f{fi}l{li}", f.changes(v), f.key, v))
    else:
        if trajectories < 2:
            raise SensitivityError(f"--trajectories: {trajectories} is fewer than 2")
        if morris_levels < 2 or morris_levels % 2:
            raise SensitivityError(f"--levels: {morris_levels} must be even and >= 2")
        for f in factors:
            if len(f.keys) > 1:
                raise SensitivityError(f"--factor {f.key}: a combination is for --design oat")
            if not f.is_range and len(f.levels) < 2:
                raise SensitivityError(f"--factor {f.key}: Morris needs a range LO:HI or at "
                                       "least two choices")
        unit = morris_sample(len(factors), trajectories, morris_levels, seed)
        integer = [all(isinstance(get_path(b.to_dict(), f.key), int)
                       and not isinstance(get_path(b.to_dict(), f.key), bool) for b in bases)
                   for f in factors]
        points = []
        for j, row in enumerate(unit):
            ch = {f.key: f.value(u, integer[i]) for i, (f, u) in enumerate(zip(factors, row,
                                                                               strict=True))}
            points.append(Point(f"m{j:04d}", ch))
        # every corner of every factor, checked one at a time, names the factor at fault
        for i, f in enumerate(factors):
            for u in (0.0, 1.0):
                for b in bases:
                    _level_scenario(b, "check", {f.key: f.value(u, integer[i])},
                                    f"{f.key}={_fmt(f.value(u, integer[i]))}")
    if len(points) * len(bases) > MAX_POINTS:
        raise SensitivityError(f"the design has {len(points) * len(bases)} scenarios, more than "
                               f"{MAX_POINTS}; use fewer factors, levels or trajectories")
    scs: dict[tuple[str, str], Scenario] = {}
    for p in points:
        text = ", ".join(f"{k}={_fmt(v)}" for k, v in p.changes.items()) or "base"
        for b in bases:
            scs[(b.name, p.label)] = _level_scenario(b, p.label, p.changes, text)
    return Design(design, bases, list(factors), points, scs, list(planners), int(runs),
                  int(seed), at_steps, versus, unit, morris_levels)


def morris_sample(k: int, trajectories: int, levels: int, seed: int) -> np.ndarray:
    """SALib's Morris trajectories in the unit cube, shape (r (k + 1), k); seeded by ``seed``."""
    from SALib.sample import morris as ms

    problem = {"num_vars": k, "names": [f"x{i}" for i in range(k)], "bounds": [[0.0, 1.0]] * k}
    return np.asarray(ms.sample(problem, trajectories, num_levels=levels,
                                seed=int(seed) % (2**32)), dtype=float)


# ---------------------------------------------------------------------- analysis
Key = tuple[str, str, str, str, int]
"""(outcome scenario, point label, planner, count, step)."""


def _outcomes(design: Design, steps: pd.DataFrame) -> tuple[dict[Key, pd.Series], dict[Key, str]]:
    """Per-episode outcomes per key, and the rival chosen for each key (``versus``).

    The outcome scenarios are A alone, or A - B (first), A and B; with ``versus`` each other
    planner's outcome is it minus the best (highest mean) rival at that point, and the rivals'
    own outcomes are dropped."""
    steps = steps[steps["step"].isin(design.at)]
    wide: dict[tuple[str, str, str], pd.DataFrame] = {}  # (scenario, planner, column)
    for (scn, planner), g in steps.groupby(["scenario", "planner"], sort=False):
        for col in COUNTS.values():
            wide[(scn, planner, col)] = g.pivot(index="episode", columns="step",
                                                values=col).astype(float)
    out: dict[Key, pd.Series] = {}
    labels = design.outcome_labels
    for p in design.points:
        for planner in design.planners:
            names = [design.scenarios[(b.name, p.label)].name for b in design.bases]
            present = [(names[i], planner, "found") in wide for i in range(len(names))]
            for b, scn, ok in zip(design.bases, names, present, strict=True):
                if not ok:
                    continue
                for count, col in COUNTS.items():
                    w = wide[(scn, planner, col)]
                    for s in design.at:
                        if s in w.columns:
                            out[(b.name, p.label, planner, count, s)] = w[s].dropna()
            frames = present
            if len(design.bases) == 2 and all(frames):
                for count in COUNTS:
                    for s in design.at:
                        ya = out[(design.bases[0].name, p.label, planner, count, s)]
                        yb = out[(design.bases[1].name, p.label, planner, count, s)]
                        out[(labels[0], p.label, planner, count, s)] = (ya - yb).dropna()
    if not design.versus:
        return out, {}
    rel: dict[Key, pd.Series] = {}
    rivals: dict[Key, str] = {}
    for sc in labels:
        for p in design.points:
            for count in COUNTS:
                for s in design.at:
                    cand = [(float(out[(sc, p.label, v, count, s)].mean()), v)
                            for v in design.versus if (sc, p.label, v, count, s) in out]
                    if not cand:
                        continue
                    best = max(cand)[1]
                    for planner in design.planners:
                        key = (sc, p.label, planner, count, s)
                        if planner in design.versus or key not in out:
                            continue
                        rel[key] = (out[key] - out[(sc, p.label, best, count, s)]).dropna()
                        rivals[key] = best
    return rel, rivals


def _paired(a: pd.Series, b: pd.Series) -> tuple[int, float, float, float, float]:
    idx = a.index.intersection(b.index)
    x, y = a.loc[idx].to_numpy(float), b.loc[idx].to_numpy(float)
    n, m, _s, lo, hi = mean_ci(x - y)
    _stat, p = wilcoxon_paired(x, y)
    return n, m, lo, hi, p


def _mean(y: pd.Series) -> dict[str, float]:
    """The outcome's mean at a level with its Student-t 95% CI (columns mean, mean_lo, mean_hi)."""
    _n, m, _s, lo, hi = mean_ci(y.to_numpy(float))
    return {"mean": m, "mean_lo": lo, "mean_hi": hi}


def _frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    out = pd.DataFrame(rows)
    for c in CSV_COLUMNS:
        if c not in out:
            out[c] = math.nan
    return out[CSV_COLUMNS]


def _contestants(design: Design) -> list[str]:
    return [p for p in design.planners if p not in design.versus]


def analyse_oat(design: Design, steps: pd.DataFrame) -> pd.DataFrame:
    """The OAT rows: every level of every factor against the base on paired episodes."""
    y, rivals = _outcomes(design, steps)
    rows: list[dict[str, Any]] = []
    base_data = design.bases[0].to_dict()
    for sc in design.outcome_labels:
        for planner in _contestants(design):
            for count in COUNTS:
                for s in design.at:
                    key0 = (sc, "base", planner, count, s)
                    if key0 not in y:
                        continue
                    y0 = y[key0]
                    fam: list[dict[str, Any]] = []
                    for f in design.factors:
                        own = own_value(base_data, f)
                        common = dict(design="oat", scenario=sc, planner=planner, count=count,
                                      step=int(s), factor=f.key)
                        rows.append({**common, "versus": rivals.get(key0, ""),
                                     "level": f"{_fmt(own)} (own)" if own is not None else
                                     "(own)", "baseline": True, "n": len(y0),
                                     **_mean(y0),
                                     "diff": 0.0, "ci_lo": 0.0, "ci_hi": 0.0, "p_raw": math.nan,
                                     "p": math.nan})
                        for p in design.points:
                            key = (sc, p.label, planner, count, s)
                            if p.factor != f.key or key not in y:
                                continue
                            if all(design.scenarios[(b.name, p.label)] is b
                                   for b in design.bases):
                                continue  # the scenario's own value: the baseline row above
                            n, d, lo, hi, pv = _paired(y[key], y0)
                            r = {**common, "versus": rivals.get(key, ""),
                                 "level": _fmt(p.level), "baseline": False, "n": n,
                                 **_mean(y[key]), "diff": d, "ci_lo": lo,
                                 "ci_hi": hi, "p_raw": pv, "p": math.nan}
                            fam.append(r)
                            rows.append(r)
                    for r, q in zip(fam, holm([r["p_raw"] for r in fam]), strict=True):
                        r["p"] = float(q)
    return _frame(rows)


def elementary_effects(unit: np.ndarray, values: np.ndarray, k: int) -> np.ndarray:
    """Elementary effects per trajectory and factor, shape (r, k): (y' - y) / (x' - x) between the
    consecutive points of a trajectory that differ in that factor (unit-space steps)."""
    r = unit.shape[0] // (k + 1)
    ee = np.full((r, k), np.nan)
    for t in range(r):
        X = unit[t * (k + 1):(t + 1) * (k + 1)]
        Y = values[t * (k + 1):(t + 1) * (k + 1)]
        for j in range(k):
            dx = X[j + 1] - X[j]
            i = int(np.flatnonzero(np.abs(dx) > 1e-12)[0])
            ee[t, i] = (Y[j + 1] - Y[j]) / dx[i]
    return ee


def analyse_morris(design: Design, steps: pd.DataFrame) -> pd.DataFrame:
    """The Morris rows: per factor, mu (with its t CI and Holm-corrected p), mu*, sigma."""
    from SALib.analyze import morris as ma

    assert design.unit is not None
    y, rivals = _outcomes(design, steps)
    k = len(design.factors)
    problem = {"num_vars": k, "names": [f.key for f in design.factors],
               "bounds": [[0.0, 1.0]] * k}
    rows: list[dict[str, Any]] = []
    for sc in design.outcome_labels:
        for planner in _contestants(design):
            for count in COUNTS:
                for s in design.at:
                    keys = [(sc, p.label, planner, count, s) for p in design.points]
                    if any(kk not in y for kk in keys):
                        continue
                    # paired: every point on the episodes that all points have
                    idx = y[keys[0]].index
                    for kk in keys[1:]:
                        idx = idx.intersection(y[kk].index)
                    vals = np.array([float(y[kk].loc[idx].mean()) for kk in keys])
                    res = ma.analyze(problem, design.unit, vals,
                                     num_levels=design.morris_levels, conf_level=0.95,
                                     print_to_console=False, seed=design.seed)
                    ee = elementary_effects(design.unit, vals, k)
                    chosen = sorted({rivals[kk] for kk in keys if kk in rivals})
                    fam: list[dict[str, Any]] = []
                    for i, f in enumerate(design.factors):
                        _n, mu, _sd, lo, hi = mean_ci(ee[:, i])
                        _st, pv = wilcoxon_paired(ee[:, i], np.zeros(len(ee)))
                        fam.append({
                            "design": "morris", "scenario": sc, "planner": planner,
                            "versus": ",".join(chosen), "factor": f.key,
                            "level": f.describe(), "baseline": False, "count": count,
                            "step": int(s), "n": int(len(idx)), "mean": float(vals.mean()),
                            "diff": mu, "ci_lo": lo, "ci_hi": hi, "p_raw": pv, "p": math.nan,
                            "mu_star": float(res["mu_star"][i]), "sigma": float(res["sigma"][i]),
                            "mu_star_conf": float(res["mu_star_conf"][i])})
                    for r, q in zip(fam, holm([r["p_raw"] for r in fam]), strict=True):
                        r["p"] = float(q)
                    rows += fam
    return _frame(rows)


def analyse(design: Design, steps: pd.DataFrame) -> pd.DataFrame:
    """The sensitivity table (``sensitivity.csv``) from the store's steps table."""
    return analyse_oat(design, steps) if design.kind == "oat" else analyse_morris(design, steps)


# ---------------------------------------------------------------------- the run
@dataclass
class SensitivityResult:
    design: Design
    table: pd.DataFrame
    computed: int
    already: int
    paths: dict[str, Path]


def run_sensitivity(
    scenarios: Sequence[Scenario | str],
    planners: Sequence[str],
    factors: Sequence[Factor | str],
    runs: int,
    store: str | Path,
    out: str | Path,
    *,
    design: str = "oat",
    seed: int = REPORTING_SEED,
    steps: int | None = None,
    at: Sequence[int] | None = None,
    versus: Sequence[str] = (),
    trajectories: int = 10,
    morris_levels: int = 4,
    workers: int | None = None,
    scheduler: str | None = None,
    new: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
) -> SensitivityResult:
    """Build the design, run its sweep into ``store`` (resuming), write ``out``.

    ``out`` gets ``sensitivity.csv``, ``sensitivity.json`` (the design), ``sensitivity.md`` and
    ``figures/tornado_<count>_step<T>.png``.  A rerun of the same call computes only what the
    store is missing (after a kill, too) and rewrites the outputs from the store.

    Raises:
        SensitivityError, ScenarioError: bad input, before any episode runs.
        StoreError, SweepError, BackendError, SweepInterrupted: as
            :func:`~swarmsearch.experiments.sweep.execute_sweep`.
    """
    from ..config import load_scenario
    from .store import open_store
    from .sweep import execute_sweep

    scs = [load_scenario(s) if isinstance(s, str) else s for s in scenarios]
    facs = [parse_factor(f) if isinstance(f, str) else f for f in factors]
    d = build_design(scs, planners, facs, runs, design=design, seed=seed, steps=steps, at=at,
                     versus=versus, trajectories=trajectories, morris_levels=morris_levels)
    spec = d.spec()
    outcome = execute_sweep(spec, store, workers=workers, scheduler=scheduler, new=new,
                            progress=progress, log=log)
    table = analyse(d, open_store(store).read_steps())
    paths = write_outputs(d, table, out, command=command)
    return SensitivityResult(d, table, outcome.computed, outcome.already, paths)


def write_outputs(design: Design, table: pd.DataFrame, out: str | Path,
                  command: str | None = None) -> dict[str, Path]:
    """sensitivity.csv, sensitivity.json, the tornado figures and sensitivity.md."""
    from ..io import atomic_write_bytes
    from .sensitivity_page import page, tornado

    root = Path(out)
    (root / "figures").mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    csv = root / "sensitivity.csv"
    atomic_write_bytes(csv, table.to_csv(index=False, float_format="%.6g").encode())
    paths["csv"] = csv
    js = root / "sensitivity.json"
    atomic_write_bytes(js, (json.dumps(design.to_json(), indent=1, default=str) + "\n").encode())
    paths["json"] = js
    figs: list[tuple[str, int, str]] = []
    for count in COUNTS:
        for s in figure_steps(design.at):
            png = tornado(table, design, count, s)
            if png is None:
                continue
            name = f"figures/tornado_{count}_step{s}.png"
            atomic_write_bytes(root / name, png)
            figs.append((count, s, name))
    md = root / "sensitivity.md"
    atomic_write_bytes(md, page(design, table, figs, command).encode())
    paths["md"] = md
    return paths


def figure_steps(at: Sequence[int]) -> list[int]:
    """The steps that get a tornado figure: at most four of ``at``, the last among them."""
    at = sorted(at)
    if len(at) <= 4:
        return at
    pick = {at[-1]}
    for q in (0.25, 0.5, 0.75):
        pick.add(at[int(round(q * (len(at) - 1)))])
    return sorted(pick)
