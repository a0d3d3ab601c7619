"""plan(): every argument takes effect for the chosen planner or is refused, naming the
parameter that does (issue 26): every registered planner x every planning argument."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import swarmsearch
from swarmsearch.api import PLAN_ARGUMENTS, plan_arguments
from swarmsearch.planners import get_planner_class, planner_names

N = 10
XY = [[2.75, 2.75], [2.75, 2.75]]  # two UAVs on cell (5, 5), grid8


def _map():
    p = np.full((N, N), 0.02)
    p[4, 6], p[6, 6] = 0.5, 0.45  # north-west and north-east of (5, 5)
    p[1:3, 7:9] = 0.3  # a blob further out
    return p


def _layer(cells, value, dtype):
    a = np.full((1, N, N), not value, dtype=dtype) if dtype is bool else np.zeros((1, N, N), dtype)
    for c in cells:
        a[(0, *c)] = value
    return a


# for each argument: (extra arguments of both calls, the argument's other value), tried in turn
VARIANTS = {
    "horizon": [({}, 3)],
    "budget": [({}, 30), ({}, 4)],
    "pd": [({}, 0.06), ({"budget": 4}, 0.06)],  # the 2nd UAV: 0.5·(1 - pd) against 0.45
    "pf": [({}, 0.4), ({"utility": {"objective": "declare"}}, 0.4)],
    "min_separation_km": [({}, 2.0)],
    "threats": [({}, [[2.25, 3.25, 0.4]]), ({}, [[2.75, 2.75, 3.0]]),
                ({}, [[3.25, 3.25, 0.5]])],  # north-east of the UAVs (learned heads north)
    "regions": [({}, _layer([(6, 6), (5, 6), (6, 5)], 1, np.int8)),
                ({}, _layer([(x, y) for x in range(N) for y in range(5)], 1, np.int8))],
    "search_mask": [({}, _layer([(4, 6)], False, bool)),
                    ({}, _layer([(4, 6), (6, 6), (5, 6)], False, bool))],
    "truth": [({}, [[0.25, 0.25]])],
    "utility": [({}, {"objective": "declare"}), ({}, {"omega1": 0.1}),
                ({"threats": [[2.25, 3.25, 0.4]]}, {"omega3": 0.0}),
                ({"horizon": 2}, {"omega1": 0.0, "omega2": 1.0})],
    "seed": [({}, 11)],
}
BASE = dict(motion="grid8", budget=120)
TURNS = {"learned": dict(motion="turns")}
"""Planners whose checkpoint flies the scenarios' three turn actions, not grid8's moves (the
UAVs then head north)."""


def _call(name, **kw):
    kw = {**TURNS.get(name, BASE), **kw}
    if get_planner_class(name).needs_truth:
        kw.setdefault("truth", [[4.75, 4.75]])
    reads = plan_arguments(name, kw.get("params"))
    kw = {k: v for k, v in kw.items() if k not in PLAN_ARGUMENTS or k in reads}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = swarmsearch.plan(_map(), XY, [90.0, 90.0] if name in TURNS else None, planner=name,
                             **kw)
    return (r.actions.tobytes(), r.plan.tobytes(), np.round(r.paths, 9).tobytes(), r.utility,
            r.evaluations)


def _tied(name, **kw):
    """An empty map: every move is worth nothing, and the planners that draw break the ties."""
    kw = {**TURNS.get(name, BASE), **kw}
    if get_planner_class(name).needs_truth:
        kw.setdefault("truth", [[4.75, 4.75]])
    reads = plan_arguments(name)
    kw = {k: v for k, v in kw.items() if k not in PLAN_ARGUMENTS or k in reads}
    p = np.zeros((N, N))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = swarmsearch.plan(p, [[2.75, 2.75]], [90.0], planner=name, **kw)
    return r.actions.tobytes(), r.plan.tobytes()


@pytest.mark.parametrize("name", planner_names())
@pytest.mark.parametrize("arg", PLAN_ARGUMENTS)
def test_every_argument_takes_effect_or_is_refused(name, arg):
    if arg not in plan_arguments(name):
        bound = get_planner_class(name).needs_truth and arg != "truth"
        base = {"truth": [[4.75, 4.75]]} if bound else {}
        value = VARIANTS[arg][0][1]
        with pytest.raises(ValueError, match=rf"^{arg} does not apply to planner '{name}': "):
            swarmsearch.plan(_map(), XY, None, planner=name, motion="grid8", **base,
                             **{arg: value})
        return
    if arg == "seed":
        tied = {_tied(name, seed=s) for s in range(8)}
        mapped = {_call(name, seed=s) for s in range(4)}
        assert len(tied) > 1 or len(mapped) > 1, f"{name}: the seed never changed a plan"
        return
    for extra, value in VARIANTS[arg]:
        for s in (0, 1):
            kw = {**extra, "seed": s}
            if _call(name, **kw) != _call(name, **{**kw, arg: value}):
                return
    pytest.fail(f"{name} reads {arg} by plan_arguments, but no variant changed its plan")


def test_lookahead_horizon_is_its_own_parameter():
    p = _map()
    with pytest.raises(ValueError, match=r"horizon does not apply to planner 'lookahead': "
                                         r"lookahead plans its own horizon: pass "
                                         r"params=\{'horizon': n\}"):
        swarmsearch.plan(p, XY, None, planner="lookahead", motion="grid8", horizon=8)
    with pytest.raises(ValueError, match="horizon does not apply"):  # the default value too
        swarmsearch.plan(p, XY, None, planner="lookahead", motion="grid8", horizon=6)
    r = swarmsearch.plan(p, XY, None, planner="lookahead", motion="grid8", params={"horizon": 8})
    assert r.plan.shape == (2, 8)
    r = swarmsearch.plan(p, XY, None, planner="ri-mac", motion="grid8", horizon=8, budget=60)
    assert r.plan.shape == (2, 8)


def test_lookahead_reads_regions_and_pf_under_its_own_parameters():
    assert "regions" not in plan_arguments("lookahead")
    assert "regions" in plan_arguments("lookahead", {"rule_terms": "weight"})
    assert "pf" in plan_arguments("lookahead", {"declare_weight": 1.0})
    a = _call("lookahead", params={"rule_terms": "weight"}, budget=600)
    assert any(_call("lookahead", params={"rule_terms": "weight"}, regions=reg, budget=600) != a
               for _, reg in VARIANTS["regions"])
    a = _call("lookahead", params={"declare_weight": 1.0}, budget=600)
    b = _call("lookahead", params={"declare_weight": 1.0}, pf=0.4, budget=600)
    assert a != b
    with pytest.raises(ValueError, match=r"pf does not apply.*'declare_weight'"):
        swarmsearch.plan(_map(), XY, None, planner="lookahead", motion="grid8", pf=0.1)


def test_a_continued_planner_refuses_what_it_does_not_read():
    r = swarmsearch.plan(_map(), XY, None, planner="random", motion="grid8", seed=3)
    with pytest.raises(ValueError, match="threats does not apply to planner 'random'"):
        swarmsearch.plan(_map(), XY, None, previous=r, threats=[[1.0, 1.0, 0.5]])
    with pytest.raises(ValueError, match="truth does not apply to planner 'ri-mac': truth is "
                                         "the oracle bounds' input"):
        swarmsearch.plan(_map(), XY, None, planner="ri-mac", motion="grid8", truth=[[1, 1]])
    with pytest.raises(swarmsearch.ScenarioError, match="unknown planner"):
        plan_arguments("nope")
