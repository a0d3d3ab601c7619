"""The registry of planners: built-ins, installed plugins and ``module:Class`` specs, lazily.

Where a planner comes from (:class:`Origin`):

* **built-in**: the modules of :data:`BUILTIN_MODULES`; each registers its own classes with
  :func:`register` when it is imported, so a new ``@register`` class in one of them needs no
  edit here.  They are imported on the first lookup, never when this module is.
* **plugin**: an entry point of the group :data:`GROUP` (``swarmsearch.planners``) of an
  installed distribution, ``name = "package.module:Class"``: the planner is registered under
  ``name``.  Entry points are listed on the first lookup and a plugin is imported only when it
  is asked for by name (or when every planner is listed).  A plugin that cannot be imported,
  has no ``name``, names itself otherwise, or takes a built-in's name is refused with a message
  naming it and its distribution; the built-ins keep working.
* **spec**: ``package.module:Class`` (an importable module) or ``path/to/file.py:Class`` (a
  file), given wherever a planner name is accepted (command line, :func:`swarmsearch.plan`,
  :class:`~swarmsearch.env.PlannerPolicy`).  The class is registered under its own ``name``
  in this process; a sweep sends the spec to its workers, which resolve it the same way.

A scenario's ``[planners.X]`` tables name registered planners only
(:func:`validate_planner_tables`): reading a scenario never imports a module or file it names.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, ScenarioError
from ..core.model import SearchModel
from .base import Planner, PlannerParams

GROUP = "swarmsearch.planners"
"""The entry-point group of planner plugins."""

BUILTIN_MODULES: tuple[str, ...] = (
    "swarmsearch.env.learned",
    "swarmsearch.planners.aco",
    "swarmsearch.planners.beam",
    "swarmsearch.planners.bee_colony",
    "swarmsearch.planners.classical",
    "swarmsearch.planners.lookahead",
    "swarmsearch.planners.pso",
)
"""Modules whose ``@register`` classes are the built-in planners (``swarmsearch.env.learned``, the
trained policy, plays through the RL env's observation: it needs the ``rl`` extra, and is left
out of the registry, with the reason kept for a lookup by name, where that is not installed)."""

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,63}$")
_MODULE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
_ATTR = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


@dataclass(frozen=True)
class Origin:
    """Where a registered planner's class comes from (recorded in a sweep's store).

    Attributes:
        kind: ``builtin``, ``plugin`` (an entry point), ``module`` or ``file`` (a spec).
        spec: what resolves the planner again in another process: the name of a built-in or
            a plugin, ``module:Class``, or ``/absolute/path.py:Class``.
        distribution, version: the installed distribution that provides the class (plugins,
            and module specs inside an installed package).
        sha256: the source file's checksum (a file spec, or a module not in a distribution).
    """

    kind: str
    spec: str
    distribution: str | None = None
    version: str | None = None
    sha256: str | None = None

    @property
    def builtin(self) -> bool:
        return self.kind == "builtin"

    def identity(self) -> dict[str, Any]:
        """What determines the class's behaviour (in a sweep's configuration hash): the
        distribution and version, or the source's checksum; never the spelling of the spec."""
        if self.builtin:
            return {}
        if self.distribution is not None:
            return {"distribution": self.distribution, "version": self.version}
        return {"sha256": self.sha256}

    def describe(self) -> str:
        """``plugin my-pkg 0.1.0``, ``file /x/mine.py``... (for messages and listings)."""
        if self.builtin:
            return "built-in"
        if self.distribution is not None:
            return f"{self.distribution} {self.version}"
        return f"{self.spec.rsplit(':', 1)[0]} (sha256 {str(self.sha256)[:12]})"

    def to_json(self) -> dict[str, Any] | None:
        if self.builtin:
            return None
        return {k: v for k, v in {
            "kind": self.kind, "distribution": self.distribution, "version": self.version,
            "sha256": self.sha256,
        }.items() if v is not None}


BUILTIN = "builtin"


@dataclass
class _State:
    builtins_loaded: bool = False
    entry_points: dict[str, list[metadata.EntryPoint]] | None = None
    loaded_plugins: set[str] = field(default_factory=set)
    errors: dict[str, str] = field(default_factory=dict)
    files: dict[str, Any] = field(default_factory=dict)


REGISTRY: dict[str, type[Planner]] = {}
"""Registered planners by name (filled lazily: use :func:`planner_names`)."""
ORIGINS: dict[str, Origin] = {}
_STATE = _State()


class PluginError(ScenarioError):
    """A plugin or spec cannot be used (exit 2 from the CLI)."""

    def __init__(self, what: str, message: str):
        super().__init__("planner", [("planner", what, message)])
        self.what = what
        self.message = message


# ---------------------------------------------------------------------- registration
def register(cls: type[Planner]) -> type[Planner]:
    """Class decorator: add a planner to the registry under ``cls.name``.

    Raises:
        ValueError: the class has no ``name``, an invalid one, or another class is registered
            under it (a plugin cannot take a built-in's name).
    """
    problem = _class_problem(cls)
    if problem:
        raise ValueError(f"{cls.__module__}.{cls.__qualname__}: {problem}")
    builtin = cls.__module__ in BUILTIN_MODULES
    if not builtin:
        load_builtins()  # a plugin's name is checked against every built-in
    old = REGISTRY.get(cls.name)
    if old is not None and not _same_class(old, cls):
        whose = "a built-in planner" if ORIGINS[cls.name].builtin else (
            f"{old.__module__}.{old.__qualname__}")
        raise ValueError(
            f"{cls.__module__}.{cls.__qualname__}: the name {cls.name!r} is taken by {whose}; "
            "give the class another `name`"
        )
    REGISTRY[cls.name] = cls
    if cls.name not in ORIGINS:
        ORIGINS[cls.name] = (Origin(BUILTIN, cls.name) if builtin
                             else _module_origin(cls, f"{cls.__module__}:{cls.__qualname__}"))
    return cls


def _same_class(a: type, b: type) -> bool:
    return a is b or (a.__module__ == b.__module__ and a.__qualname__ == b.__qualname__
                      and a.__module__ in BUILTIN_MODULES)


def _class_problem(cls: Any) -> str | None:
    if not (inspect.isclass(cls) and issubclass(cls, Planner)):
        return f"is not a planner class (a subclass of swarmsearch.planners.Planner): {cls!r}"
    if cls is Planner:
        return "is the abstract Planner itself"
    name = getattr(cls, "name", "")
    if not isinstance(name, str) or not name:
        return "has no `name` (set the class attribute name = \"my-planner\")"
    if not _NAME.match(name):
        return (f"has the name {name!r}: use letters, digits and . _ + - (at most 64, no ':' "
                "or spaces)")
    params = getattr(cls, "Params", None)
    if not (inspect.isclass(params) and issubclass(params, PlannerParams)):
        return "has a `Params` that is not a subclass of swarmsearch.planners.PlannerParams"
    if not isinstance(getattr(cls, "needs_truth", False), bool):
        return "has a `needs_truth` that is not True or False"
    if cls._plan is Planner._plan:
        return "does not implement _plan(self, obs) -> Decision"
    return None


def load_builtins() -> None:
    """Import the modules of the built-in planners (each registers its own classes)."""
    if _STATE.builtins_loaded:
        return
    _STATE.builtins_loaded = True
    for mod in BUILTIN_MODULES:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            if mod not in OPTIONAL_BUILTINS:
                raise
            name = OPTIONAL_BUILTINS[mod]
            _STATE.errors[name] = f"planner {name!r} is not available: {exc}"


OPTIONAL_BUILTINS = {"swarmsearch.env.learned": "learned"}
"""Built-in modules that need an optional extra (the module and its planner's name): without
it the planner is not registered, and asking for it names the missing extra."""


# ---------------------------------------------------------------------- entry points
def _entry_points() -> dict[str, list[metadata.EntryPoint]]:
    if _STATE.entry_points is None:
        found: dict[str, list[metadata.EntryPoint]] = {}
        for ep in metadata.entry_points(group=GROUP):
            found.setdefault(ep.name, [])
            if not any(_dist_name(e) == _dist_name(ep) for e in found[ep.name]):
                found[ep.name].append(ep)
        _STATE.entry_points = found
    return _STATE.entry_points


def _dist_name(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return str(dist.name) if dist is not None else "?"


def _dist_version(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return str(dist.version) if dist is not None else "?"


def plugin_label(name: str) -> str:
    """``plugin 'x' (my-pkg 0.1.0, my_pkg.mod:Class)`` for messages."""
    eps = _entry_points().get(name, [])
    if not eps:
        return f"planner {name!r}"
    where = "; ".join(f"{_dist_name(e)} {_dist_version(e)}, {e.value}" for e in eps)
    return f"plugin {name!r} ({where})"


def _load_plugin(name: str) -> None:
    """Import the entry point ``name`` and register its class (errors kept, never raised)."""
    if name in _STATE.loaded_plugins:
        return
    _STATE.loaded_plugins.add(name)
    load_builtins()
    eps = _entry_points().get(name, [])
    if not eps:
        return
    label = plugin_label(name)
    if name in REGISTRY and ORIGINS[name].builtin:
        _STATE.errors[name] = (f"{label} clashes with the built-in planner {name!r}; the "
                               "built-in is kept: rename the entry point and its class")
        return
    if len(eps) > 1:
        _STATE.errors[name] = (f"{label}: two distributions declare this planner; uninstall "
                               "one of them")
        return
    ep = eps[0]
    try:
        obj = ep.load()
    except Exception as exc:  # a plugin's import may raise anything
        _STATE.errors[name] = f"{label} failed to import: {type(exc).__name__}: {exc}"
        return
    problem = _class_problem(obj)
    if problem is None and obj.name != name:
        problem = (f"names itself {obj.name!r}: the entry point's name and the class's `name` "
                   "must be the same")
    if problem is not None:
        _STATE.errors[name] = f"{label}: {ep.value} {problem}"
        return
    origin = Origin("plugin", name, _dist_name(ep), _dist_version(ep))
    old = REGISTRY.get(name)
    if old is not None and old is not obj:
        _STATE.errors[name] = (f"{label}: the name {name!r} is already taken by "
                               f"{old.__module__}.{old.__qualname__}")
        return
    REGISTRY[name] = obj
    ORIGINS[name] = origin


def load_plugins() -> None:
    """Import every installed plugin (a broken one is recorded in :func:`plugin_errors`)."""
    for name in sorted(_entry_points()):
        _load_plugin(name)


def plugin_errors() -> dict[str, str]:
    """Why each refused plugin was refused, by entry-point name (after :func:`load_plugins`)."""
    return dict(_STATE.errors)


# ---------------------------------------------------------------------- specs
def is_spec(ref: str) -> bool:
    """True for ``module:Class`` or ``path.py:Class`` (a registered name has no ``:``)."""
    return ":" in ref


def _spec_error(spec: str, message: str) -> PluginError:
    return PluginError(spec, message)


def _module_origin(cls: type, spec: str) -> Origin:
    top = cls.__module__.split(".")[0]
    dists = metadata.packages_distributions().get(top, [])
    for d in dists:
        try:
            return Origin("module", spec, d, metadata.version(d))
        except metadata.PackageNotFoundError:
            continue
    src = getattr(sys.modules.get(cls.__module__), "__file__", None)
    return Origin("module", spec, sha256=_file_sha(Path(src)) if src else None)


def _file_sha(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _load_file(path: Path, spec: str) -> Any:
    key = str(path)
    if key in _STATE.files:
        return _STATE.files[key]
    if not path.is_file():
        raise _spec_error(spec, f"no such file: {path}")
    modname = "swarmsearch_plugin_" + hashlib.sha256(key.encode()).hexdigest()[:16]
    loader_spec = importlib.util.spec_from_file_location(modname, path)
    if loader_spec is None or loader_spec.loader is None:
        raise _spec_error(spec, f"{path} cannot be imported as Python")
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[modname] = module
    try:
        loader_spec.loader.exec_module(module)
    except Exception as exc:
        sys.modules.pop(modname, None)
        raise _spec_error(spec, f"{path} failed to import: {type(exc).__name__}: {exc}") from None
    _STATE.files[key] = module
    return module


def _resolve_spec(spec: str) -> str:
    """Import a spec's class, register it under its name; returns the name."""
    left, _, attr = spec.rpartition(":")
    if not left or not _ATTR.match(attr):
        raise _spec_error(spec, "expected module:Class or path/to/file.py:Class")
    load_builtins()
    if left.endswith(".py") or "/" in left:
        path = Path(left).expanduser().resolve()
        module = _load_file(path, spec)
        canonical = f"{path}:{attr}"
        origin_kind = "file"
    else:
        if not _MODULE.match(left):
            raise _spec_error(spec, f"{left!r} is not a module name (expected package.module)")
        try:
            module = importlib.import_module(left)
        except Exception as exc:
            raise _spec_error(
                spec, f"cannot import module {left!r}: {type(exc).__name__}: {exc} (is it "
                "installed, or on PYTHONPATH?  For a file write path/to/file.py:Class)"
            ) from None
        canonical = f"{left}:{attr}"
        origin_kind = "module"
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise _spec_error(spec, f"{left} has no attribute {part!r}")
        obj = getattr(obj, part)
    problem = _class_problem(obj)
    if problem:
        raise _spec_error(spec, f"{attr} {problem}")
    name = obj.name
    old = REGISTRY.get(name)
    if old is not None and old is not obj:
        if ORIGINS[name].builtin:
            raise _spec_error(spec, f"{attr} has the name {name!r} of a built-in planner; give "
                              "it its own `name`")
        raise _spec_error(spec, f"{attr} has the name {name!r}, already taken by "
                          f"{old.__module__}.{old.__qualname__} ({ORIGINS[name].describe()})")
    if name in _entry_points() and old is None:
        _load_plugin(name)
        if REGISTRY.get(name) is not None and REGISTRY[name] is not obj:
            raise _spec_error(spec, f"{attr} has the name {name!r} of the installed "
                              f"{plugin_label(name)}")
    if origin_kind == "file":
        origin = Origin("file", canonical, sha256=_file_sha(Path(canonical.rsplit(":", 1)[0])))
    else:
        origin = _module_origin(obj, canonical)
    if name in ORIGINS and not ORIGINS[name].builtin and ORIGINS[name].kind == "plugin":
        origin = ORIGINS[name]
    REGISTRY[name] = obj
    ORIGINS[name] = origin
    return name


# ---------------------------------------------------------------------- lookups
def resolve(ref: str) -> str:
    """The registered name of a planner reference (a name or a spec), loading what it needs.

    Raises:
        ScenarioError: unknown name, a broken plugin, or a spec that cannot be used.
    """
    if not isinstance(ref, str) or not ref.strip():
        raise ScenarioError("planner", [("planner", ref, "expected a planner name")])
    ref = ref.strip()
    if is_spec(ref):
        return _resolve_spec(ref)
    load_builtins()
    if ref in REGISTRY:
        return ref
    _load_plugin(ref)
    if ref in _STATE.errors:
        raise PluginError(ref, _STATE.errors[ref])
    if ref in REGISTRY:
        return ref
    raise ScenarioError(
        "planner", [("planner", ref, f"unknown planner; registered: {planner_names()} (or give "
                     "module:Class or path/to/file.py:Class)")]
    )


def origin(name: str) -> Origin:
    """Where the registered planner ``name`` comes from."""
    return ORIGINS[resolve(name)]


def planner_names() -> list[str]:
    """Every usable planner: built-ins, installed plugins (broken ones left out) and specs
    resolved in this process."""
    load_builtins()
    load_plugins()
    return sorted(REGISTRY)


def builtin_names() -> list[str]:
    """The built-in planners only (no plugin is imported)."""
    load_builtins()
    return sorted(n for n in REGISTRY if ORIGINS[n].builtin)


def get_planner_class(ref: str) -> type[Planner]:
    """The class of a planner name or spec (see :func:`resolve`)."""
    return REGISTRY[resolve(ref)]


def make_planner(
    name: str,
    scenario: Scenario,
    model: SearchModel,
    rng: np.random.Generator,
    overrides: Mapping[str, Any] | None = None,
) -> Planner:
    """Build a planner from the scenario's ``[planners.<name>]`` table + overrides (``name``
    may be a spec: the table is the one of the class's registered name)."""
    cls = get_planner_class(name)
    params = dict(scenario.planners.get(cls.name, {}))
    params.update(overrides or {})
    return cls(model, params, scenario.planning, rng)


def validate_planner_tables(scenario: Scenario) -> None:
    """Check every ``[planners.X]`` table of a scenario: X registered, parameters valid.

    X must be a registered name (a built-in, an installed plugin, or a spec this process was
    given on its command line); a table named like a module or a file is refused unread.
    """
    problems: list[tuple[str, Any, str]] = []
    load_builtins()
    for name, table in scenario.planners.items():
        if is_spec(name):
            problems.append((f"planners.{name}", table, "a scenario names registered planners "
                             "only, never a module or a file (give module:Class on the command "
                             "line and its table as [planners.<its name>])"))
            continue
        if name not in REGISTRY:
            _load_plugin(name)
        if name in _STATE.errors:
            problems.append((f"planners.{name}", table, _STATE.errors[name]))
            continue
        if name not in REGISTRY:
            problems.append(
                (f"planners.{name}", table, f"unknown planner; registered: {planner_names()}")
            )
            continue
        try:
            REGISTRY[name].parse_params(table)
        except ScenarioError as exc:
            problems.extend(exc.problems)
    if problems:
        raise ScenarioError(scenario.name, problems)
