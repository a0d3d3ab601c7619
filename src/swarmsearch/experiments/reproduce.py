"""``swarmsearch reproduce``: the paper's three experiments in one store, then the report.

* ``paper-s1`` and ``paper-s2`` with every registered planner (the paper's RI-MAC, MAC, ABC and
  PSO when registered, and the classical references), 500 runs by default;
* ``paper-s3`` and its rules-off twin ``paper-s3-norules`` (Fig. 9) with RI-MAC when registered,
  else greedy, our ``lookahead`` (the paper's planner against ours on 20 targets) and the two
  bounds, ``oracle`` (declared count) and ``oracle-detect`` (first-detected count), which the
  report sets beside the paper's "all 20 by step 120", 150 runs by default.

Every scenario gets both bounds.  The episodes come from the **reporting** root seed
:data:`REPORTING_SEED`, never the **tuning** one (:data:`TUNING_SEED`) on which the planners'
parameters were chosen (docs/experiments.md, *Tuning and reporting seeds*).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..config import Scenario, load_scenario

# the reproduction's defaults are the built-in planners (the same store on every machine); an
# installed plugin enters through --planners
from ..planners.registry import builtin_names as planner_names
from .spec import SweepSpec

PLANNER_ORDER: tuple[str, ...] = (
    "ri-mac", "mac", "abc", "pso", "lawnmower", "greedy", "random", "oracle", "oracle-detect",
)
"""The paper's four, then the classical references, then the bounds; other registered planners
follow in name order."""

BOUNDS: tuple[str, ...] = ("oracle", "oracle-detect")
"""The bound of each count (declared, first detected), run on every scenario."""

TUNING_SEED = 0
"""The root seed whose episodes the planners were tuned on (lookahead's parameters, the
utility's weights, the swarm planners' settings): ``sweep``'s default, for development."""

REPORTING_SEED = 11
"""The root seed the reproduction and every claim in the README and docs are reported on; never
used to choose a parameter (docs/experiments.md says why this one)."""

S12: tuple[str, ...] = ("paper-s1", "paper-s2")
S3: tuple[str, ...] = ("paper-s3", "paper-s3-norules")

RUNS = 500
S3_RUNS = 150
QUICK_RUNS = 30
"""The quick form: a few dozen runs of everything (the README's main job)."""


def reproduce_planners(available: Sequence[str] | None = None) -> list[str]:
    """Every registered planner, the paper's first."""
    names = list(available if available is not None else planner_names())
    known = [p for p in PLANNER_ORDER if p in names]
    return known + sorted(p for p in names if p not in PLANNER_ORDER)


def s3_planner(available: Sequence[str] | None = None) -> str:
    """RI-MAC for scenario 3 when registered, else greedy."""
    names = list(available if available is not None else planner_names())
    return "ri-mac" if "ri-mac" in names else "greedy"


def default_s3_planners(available: Sequence[str] | None = None) -> list[str]:
    """Scenario 3's planners: :func:`s3_planner`, then ``lookahead`` and the two bounds when
    registered."""
    names = list(available if available is not None else planner_names())
    return [s3_planner(names)] + [p for p in ("lookahead", *BOUNDS) if p in names]


def missing_paper_planners(available: Sequence[str] | None = None) -> list[str]:
    names = set(available if available is not None else planner_names())
    return [p for p in PLANNER_ORDER if p not in names]


def _scenario(name: str, steps: int | None) -> Scenario:
    sc = load_scenario(name)
    return sc.with_updates(steps=steps) if steps is not None else sc


def reproduce_spec(
    runs: int = RUNS,
    s3_runs: int | None = None,
    seed: int = REPORTING_SEED,
    steps: int | None = None,
    planners: Sequence[str] | None = None,
    s3_planners: Sequence[str] | None = None,
) -> SweepSpec:
    """The sweep of the reproduction.

    Args:
        runs: episodes per planner of paper-s1 and paper-s2.
        s3_runs: episodes of paper-s3 and its twin; default min(150, runs).
        seed: root seed; default the reporting seed :data:`REPORTING_SEED`.
        steps: shorten every episode (tests); default the scenarios' own 200.
        planners: planners for s1/s2; default :func:`reproduce_planners`.
        s3_planners: planners for s3; default :func:`default_s3_planners`.
    """
    p12 = list(planners) if planners else reproduce_planners()
    p3 = list(s3_planners) if s3_planners else default_s3_planners()
    n3 = s3_runs if s3_runs is not None else min(S3_RUNS, runs)
    blocks = [
        ([_scenario(n, steps) for n in S12], p12, runs),
        ([_scenario(n, steps) for n in S3], p3, n3),
    ]
    return SweepSpec.build(seed, blocks)
