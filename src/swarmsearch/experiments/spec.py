"""What a sweep computes: the root seed, the resolved scenarios and the (scenario, planner) cells.

A :class:`SweepSpec` is plain data; it serialises to the store's ``run.json`` and carries a
hash of everything that determines the results (root seed, resolved scenarios, planner
parameters with their defaults, swarmsearch version).  The number of runs is deliberately not
in the hash: a sweep may be extended to more episodes, which reuses every finished one.
"""

from __future__ import annotations

import hashlib
import json
import platform
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from importlib import metadata
from typing import Any

from .. import __version__
from ..config import Scenario, ScenarioError, scenario_from_dict
from ..planners import get_planner_class, origin, resolve

FORMAT = "swarmsearch-store"
FORMAT_VERSION = 3
"""3: sensor readings from counter-based uniforms (issue 10); 2: per-step `detected` and the
rule-driven prior (issue 9).  An episode of an older store is not the same episode any more (other
readings, another prior), so it cannot be mixed in."""
FORMAT_CHANGES = {
    1: "its sensor readings were drawn from another random stream, and it lacks `detected`",
    2: "its sensor readings were drawn from another random stream",
}

_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(name: str) -> str:
    """A file-name-safe form of a scenario or planner name."""
    return _SAFE.sub("_", name) or "_"


@dataclass(frozen=True)
class Cell:
    """One (scenario, planner) pair of a sweep and how many episodes (0..runs-1) it has.

    Attributes:
        scenario: the scenario's name (unique within the sweep).
        planner: registered planner name.
        runs: number of episodes.
        params: the planner's resolved parameters (its schema's defaults included).
        bound: the planner sees ground truth (the oracle): a bound, not a contestant.
        spec: what resolves the planner in a worker or a later report: its name (a built-in
            or an installed plugin), ``module:Class`` or ``/absolute/file.py:Class``.
        plugin: where a planner that is not built in comes from
            (:meth:`swarmsearch.planners.Origin.to_json`: kind, distribution and version, or the
            file's sha256); None for a built-in.
    """

    scenario: str
    planner: str
    runs: int
    params: Mapping[str, Any]
    bound: bool = False
    spec: str = ""
    plugin: Mapping[str, Any] | None = None

    def unavailable(self) -> str | None:
        """Why this cell's planner cannot be flown again in this process (None if it can):
        its stored spec does not resolve, or resolves to another plugin version."""
        try:
            name = resolve(self.spec or self.planner)
        except ScenarioError as exc:
            return f"planner not available here: {'; '.join(m for _, _, m in exc.problems)}"
        here = origin(name).to_json()
        have = Cell("", "", 1, {}, plugin=here).identity if here else {}
        if name != self.planner or have != self.identity:
            return (f"stored with {describe_plugin(self.plugin)}, here "
                    f"{describe_plugin(here) if name == self.planner else repr(name)}")
        return None

    @property
    def identity(self) -> dict[str, Any]:
        """What of a plugin determines its results (distribution and version, or sha256)."""
        if not self.plugin:
            return {}
        return {k: self.plugin[k] for k in ("distribution", "version", "sha256")
                if k in self.plugin and (k != "sha256" or "distribution" not in self.plugin)}

    @property
    def key(self) -> tuple[str, str]:
        return (self.scenario, self.planner)


@dataclass(frozen=True)
class SweepSpec:
    """A whole sweep: root seed, scenarios by name, and the cells in the user's order."""

    seed: int
    scenarios: Mapping[str, Scenario]
    cells: tuple[Cell, ...]

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        seed: int,
        blocks: Iterable[tuple[Sequence[Scenario], Sequence[str], int]],
    ) -> SweepSpec:
        """A spec from blocks of (scenarios, planners, runs): every scenario × planner of a block.

        Raises:
            ScenarioError: an unknown planner, invalid planner parameters, two different
                scenarios with one name, or a cell given twice with different runs.
        """
        if seed < 0:
            raise ScenarioError("sweep", [("seed", seed, "must be >= 0")])
        scenarios: dict[str, Scenario] = {}
        cells: dict[tuple[str, str], Cell] = {}
        safe_seen: dict[str, str] = {}
        for scs, planners, runs in blocks:
            if runs < 1:
                raise ScenarioError("sweep", [("runs", runs, "must be >= 1")])
            for sc in scs:
                old = scenarios.get(sc.name)
                if old is not None and old.digest() != sc.digest():
                    raise ScenarioError(
                        "sweep",
                        [("scenario", sc.name, "two different scenarios share this name; "
                          "give one of them another `name`")],
                    )
                other = safe_seen.setdefault(safe_name(sc.name), sc.name)
                if other != sc.name:
                    raise ScenarioError(
                        "sweep",
                        [("scenario", sc.name, f"its file name would clash with {other!r}")],
                    )
                scenarios[sc.name] = sc
                for ref in planners:
                    p = resolve(ref)
                    pcls = get_planner_class(p)
                    where = origin(p)
                    params = pcls.parse_params(sc.planners.get(p, {})).model_dump(mode="json")
                    cell = Cell(sc.name, p, int(runs), params, bool(pcls.needs_truth),
                                where.spec, where.to_json())
                    prev = cells.get(cell.key)
                    if prev is not None and prev.runs != cell.runs:
                        raise ScenarioError(
                            "sweep",
                            [("runs", runs, f"{sc.name} × {p} is asked for with "
                              f"{prev.runs} and {runs} runs")],
                        )
                    cells[cell.key] = cell
        if not cells:
            raise ScenarioError(
                "sweep", [("planners", [], "a sweep needs a scenario and a planner")]
            )
        return cls(int(seed), scenarios, tuple(cells.values()))

    # ------------------------------------------------------------------ identity
    def hash_payload(self) -> dict[str, Any]:
        """What the configuration hash covers (runs excluded; order-independent)."""
        return {
            "format_version": FORMAT_VERSION,
            "swarmsearch": __version__,
            "seed": self.seed,
            "scenarios": {n: self.scenarios[n].digest() for n in sorted(self.scenarios)},
            "cells": sorted(  # a plugin's identity only where there is one: built-in stores
                # keep the hash they had before plugins existed
                [[c.scenario, c.planner, dict(c.params)] + ([c.identity] if c.identity else [])
                 for c in self.cells],
                key=lambda x: (x[0], x[1]),
            ),
        }

    def config_hash(self) -> str:
        blob = json.dumps(self.hash_payload(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    def expected(self) -> dict[tuple[str, str], int]:
        """Runs per (scenario, planner)."""
        return {c.key: c.runs for c in self.cells}

    def cell(self, scenario: str, planner: str) -> Cell:
        for c in self.cells:
            if c.key == (scenario, planner):
                return c
        raise KeyError((scenario, planner))

    @property
    def planners(self) -> list[str]:
        """Planner names in first-seen order."""
        seen: dict[str, None] = {}
        for c in self.cells:
            seen.setdefault(c.planner)
        return list(seen)

    def planners_of(self, scenario: str) -> list[str]:
        return [c.planner for c in self.cells if c.scenario == scenario]

    def with_runs(self, runs: Mapping[tuple[str, str], int]) -> SweepSpec:
        cells = tuple(replace(c, runs=int(runs.get(c.key, c.runs))) for c in self.cells)
        return SweepSpec(self.seed, self.scenarios, cells)

    # ------------------------------------------------------------------ run.json
    def to_json(self) -> dict[str, Any]:
        """The content of ``run.json`` (plain data, no timestamps)."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "config_hash": self.config_hash(),
            "seed": self.seed,
            "cells": [
                {
                    "scenario": c.scenario,
                    "planner": c.planner,
                    "runs": c.runs,
                    "bound": c.bound,
                    "params": dict(c.params),
                    "spec": c.spec or c.planner,
                    "plugin": dict(c.plugin) if c.plugin else None,
                }
                for c in self.cells
            ],
            "scenario_digests": {n: sc.digest() for n, sc in self.scenarios.items()},
            "scenarios": {n: sc.to_dict() for n, sc in self.scenarios.items()},
            "versions": package_versions(),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> SweepSpec:
        """Rebuild a spec from ``run.json`` (scenarios re-validated).

        Raises:
            ValueError: the data is not a store description of a known format.
        """
        if data.get("format") != FORMAT:
            raise ValueError("run.json is not a swarmsearch store description")
        if data.get("format_version") != FORMAT_VERSION:
            raise ValueError(format_mismatch(data.get("format_version")))
        scenarios = {
            n: scenario_from_dict(d, source=f"run.json scenario {n}")
            for n, d in data["scenarios"].items()
        }
        cells = tuple(
            Cell(c["scenario"], c["planner"], int(c["runs"]), dict(c["params"]), bool(c["bound"]),
                 str(c.get("spec") or c["planner"]),
                 dict(c["plugin"]) if c.get("plugin") else None)
            for c in data["cells"]
        )
        return cls(int(data["seed"]), scenarios, cells)


def package_versions() -> dict[str, str]:
    """Versions of swarmsearch, Python and the packages that shape the results."""
    out = {"swarmsearch": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "numba", "scipy", "pandas", "pyarrow", "pydantic", "dask", "distributed"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    return out


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, Mapping):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    if isinstance(d, list):
        out = {}
        for i, v in enumerate(d):
            out.update(_flat(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: d}


def format_mismatch(version: Any) -> str:
    """Why a store of another format version is refused."""
    why = FORMAT_CHANGES.get(version, "written by another swarmsearch version")
    return (
        f"store format version {version!r} is not {FORMAT_VERSION} ({why}); its episodes "
        "cannot be mixed with new ones: rerun the sweep with --new (discarding them) or into "
        "another directory"
    )


def _plugin_identity(cell: Mapping[str, Any]) -> dict[str, Any]:
    plugin = cell.get("plugin")
    return Cell("", "", 1, {}, plugin=plugin).identity if plugin else {}


def describe_plugin(plugin: Mapping[str, Any] | None) -> str:
    """``my-pkg 0.1.0`` or ``sha256 0123abcd…`` (``built-in`` for None)."""
    if not plugin:
        return "built-in"
    if plugin.get("distribution"):
        return f"{plugin['distribution']} {plugin.get('version')}"
    return f"sha256 {str(plugin.get('sha256'))[:12]}"


def describe_differences(stored: Mapping[str, Any], new: SweepSpec, limit: int = 6) -> list[str]:
    """Human-readable differences between a store's ``run.json`` and a new spec."""
    out: list[str] = []
    if stored.get("format_version") != FORMAT_VERSION:
        out.append(format_mismatch(stored.get("format_version")))
    new_json = new.to_json()
    if stored.get("seed") != new.seed:
        out.append(f"seed: {stored.get('seed')} -> {new.seed}")
    sv = stored.get("versions", {}).get("swarmsearch")
    if sv != __version__:
        out.append(f"swarmsearch version: {sv} -> {__version__}")
    old_sc = stored.get("scenarios", {})
    for name in sorted(set(old_sc) | set(new.scenarios)):
        if name not in old_sc:
            out.append(f"scenario {name}: not in the store")
        elif name not in new.scenarios:
            out.append(f"scenario {name}: in the store but not asked for")
        elif stored.get("scenario_digests", {}).get(name) != new.scenarios[name].digest():
            a, b = _flat(old_sc[name]), _flat(new_json["scenarios"][name])
            keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            shown = ", ".join(f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in keys[:limit])
            more = f" (+{len(keys) - limit} more)" if len(keys) > limit else ""
            out.append(f"scenario {name} changed: {shown or 'resolved form differs'}{more}")
    old_cells = {(c["scenario"], c["planner"]): c for c in stored.get("cells", [])}
    new_cells = {c.key: c for c in new.cells}
    for key in sorted(set(old_cells) | set(new_cells)):
        if key not in old_cells:
            out.append(f"{key[0]} × {key[1]}: not in the store")
        elif key not in new_cells:
            out.append(f"{key[0]} × {key[1]}: in the store but not asked for")
        elif _plugin_identity(old_cells[key]) != new_cells[key].identity:
            out.append(
                f"{key[0]} × {key[1]}: the plugin changed, "
                f"{describe_plugin(old_cells[key].get('plugin'))} -> "
                f"{describe_plugin(new_cells[key].plugin)}; its stored episodes were flown by "
                "the old one"
            )
        elif dict(old_cells[key]["params"]) != dict(new_cells[key].params):
            out.append(
                f"{key[0]} × {key[1]}: planner parameters {old_cells[key]['params']} -> "
                f"{dict(new_cells[key].params)}"
            )
    return out or ["the configuration hash differs"]
