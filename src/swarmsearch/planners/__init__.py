"""Planners behind one interface (:class:`Planner`), found by name in a registry.

This is the stable public module for writing a planner of your own (docs/plugins.md):
:class:`Planner`, :class:`Decision`, :class:`PlannerParams`, :class:`PlanningError`,
:func:`register` and the :class:`Observation` a planner receives.  The registry itself is
:mod:`swarmsearch.planners.registry`; importing this package imports no planner.
"""

from ..core.state import Observation
from .base import Decision, Planner, PlannerParams, PlanningError
from .registry import (
    GROUP,
    REGISTRY,
    Origin,
    PluginError,
    get_planner_class,
    make_planner,
    origin,
    planner_names,
    plugin_errors,
    register,
    resolve,
    validate_planner_tables,
)

__all__ = [
    "GROUP",
    "REGISTRY",
    "Decision",
    "Observation",
    "Origin",
    "Planner",
    "PlannerParams",
    "PlanningError",
    "PluginError",
    "get_planner_class",
    "make_planner",
    "origin",
    "planner_names",
    "plugin_errors",
    "register",
    "resolve",
    "validate_planner_tables",
]
