"""The bad-input corpus: every scenario field mutated (types, NaN, ±inf, negatives, huge values),
malformed files, damaged stores and malformed ``plan()`` arguments.  Each case must be refused
with the documented exception (ScenarioError / ValueError, exit 2 on the command line) naming the
field, never a traceback, and a refused command writes nothing.

Most cases go through the library (fast); a representative subset through the CLI.
"""

from __future__ import annotations

import copy
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarmsearch
from swarmsearch import resources
from swarmsearch.cli import main
from swarmsearch.config import ScenarioError, load_scenario, scenario_from_dict, set_path
from swarmsearch.core.sim import Simulator
from swarmsearch.experiments import open_store
from swarmsearch.planners import validate_planner_tables

NAN, INF = math.nan, math.inf


def cli(*args: Any):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def base_data() -> dict[str, Any]:
    """paper-s2 (rules on) with every optional number present."""
    d = load_scenario("paper-s2").to_dict()
    d["tpm"]["diffusion_speed_kmh"] = 3.0
    d["association"]["rules"][0]["regions"][0]["factor"] = 1.0
    d["formations"][0]["heading_deg"] = 30.0
    return d


def numeric_leaves(x: Any, path: str = "") -> list[str]:
    """Dotted paths of every number (and of every number inside a list of numbers)."""
    out: list[str] = []
    if isinstance(x, dict):
        for k, v in x.items():
            out += numeric_leaves(v, f"{path}.{k}" if path else k)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out += numeric_leaves(v, f"{path}.{i}")
    elif isinstance(x, int | float) and not isinstance(x, bool):
        out.append(path)
    return out


BASE = base_data()
LEAVES = numeric_leaves(BASE)


def mutate(path: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    assert set_path(d, path, value) is None
    return d


def leaf_name(path: str) -> str:
    return next(p for p in reversed(path.split(".")) if not p.isdigit())


def assert_refused_naming(path: str, value: Any) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(mutate(path, value), source="mutant")
    named = [p for p, _, m in info.value.problems if leaf_name(path) in p or leaf_name(path) in m]
    assert named, f"{path} = {value!r}: problems name other fields: {info.value.problems}"
    assert "Traceback" not in str(info.value)
    return info.value


def test_the_corpus_covers_every_section():
    sections = {p.split(".")[0] for p in LEAVES}
    assert {"area", "fleet", "uavs", "sensors", "formations", "prior", "tpm", "association",
            "threats", "planning", "steps", "version"} <= sections
    assert len(LEAVES) > 90


@pytest.mark.parametrize("value", [NAN, INF, -INF, 1e300, -1e300, "abc", True, [1.0]],
                         ids=["nan", "inf", "-inf", "huge", "-huge", "text", "bool", "list"])
def test_every_numeric_field_refuses_non_finite_huge_and_wrong_types(value):
    for path in LEAVES:
        assert_refused_naming(path, value)


def test_negative_values_are_refused_or_valid_never_a_crash():
    for path in LEAVES:
        for value in (-1, -1e-9, 0):
            try:
                sc = scenario_from_dict(mutate(path, value), source="mutant")
            except ScenarioError as exc:
                assert exc.problems and all(p for p, _, _ in exc.problems), (path, exc)
                continue
            # an accepted scenario must build, estimate and start an episode without error
            resources.estimate(sc)
            Simulator(sc, seed=0, episode=0, record=False)


def test_messages_carry_the_unit():
    assert "km/h" in str(assert_refused_naming("uavs.0.speed_kmh", -5.0))
    assert "km" in str(assert_refused_naming("area.margin_km", INF))
    assert "degrees" in str(assert_refused_naming("fleet.max_turn_deg", 720.0))


def test_issue_cases_are_refused_before_any_work():
    sc = load_scenario("paper-s2")
    cases = {
        "area.margin_km": INF, "prior.surface.sigma_km": INF, "prior.report_noise_km": INF,
        "tpm.diffusion_speed_kmh": INF, "fleet.min_separation_km": INF, "threats.kappa": INF,
        "threats.radius_km": INF, "association.tau_hp": INF, "uavs.2.altitude_km": INF,
        "formations.0.speed_kmh": 1e6, "formations.1.heading_deg": NAN,
        "formations.0.members.1.bearing_deg": INF, "formations.1.members.1.distance_km": NAN,
        "formations.0.members.0.distance_km": INF,
    }
    for key, value in cases.items():
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            sc.with_updates(**{key: value})
    with pytest.raises(ScenarioError, match=r"planners\.ri-mac\.alpha"):
        validate_planner_tables(sc.with_updates(**{"planners.ri-mac": {"alpha": INF}}))


def test_set_reaches_list_elements_and_names_bad_indices():
    sc = load_scenario("paper-s2").with_updates(**{"uavs.0.speed_kmh": 90.0,
                                                     "uavs.2.start_km": [0.0, 1.5]})
    assert sc.uavs[0].speed_kmh == 90.0 and sc.uavs[2].start_km == (0.0, 1.5)
    for key, msg in (("uavs.7.speed_kmh", "4 entries"), ("uavs.x.speed_kmh", "a list"),
                     ("steps.x", "is a value"), ("uavs..speed_kmh", "empty part")):
        with pytest.raises(ScenarioError, match=msg) as info:
            load_scenario("paper-s2").with_updates(**{key: 1.0})
        assert info.value.problems[0][0] == key


def test_formation_that_would_leave_the_area_or_cannot_be_placed():
    sc = load_scenario("paper-s2")
    with pytest.raises(ScenarioError, match="would leave the area"):
        sc.with_updates(**{"formations.0.speed_kmh": 999.0,
                           "formations.0.members.1.distance_km": [6.0, 6.5]})
    with pytest.raises(ScenarioError, match="inside the area"):
        sc.with_updates(**{"formations.0.members.1.distance_km": [40.0, 50.0]})
    # the fastest formation accepted stays inside the area for a whole episode
    fast = sc.with_updates(**{"formations.0.speed_kmh": 700.0, "steps": 60})
    xy = swarmsearch.run_episode(fast, "random", seed=1, record=True).sim.rec["target_xy"]
    assert (xy >= 0).all() and (xy[..., 0] < 20).all() and (xy[..., 1] < 20).all()


def test_duplicates_are_refused():
    sc = load_scenario("paper-s2")
    with pytest.raises(ScenarioError, match="listed twice"):
        sc.with_updates(**{"uavs.0.sensors": ["mad", "mad"]})
    with pytest.raises(ScenarioError, match="used twice"):
        sc.with_updates(**{"association.rules.1.name": sc.association.rules[0].name})
    with pytest.raises(ScenarioError, match="two formations"):
        sc.with_updates(**{"formations.1.name": sc.formations[0].name})


def test_fleet_cap_is_checked_first_and_validation_is_linear():
    d = copy.deepcopy(BASE)
    d["uavs"] = [dict(d["uavs"][0], start_km=[10.0, 10.0])] * 100_000
    with pytest.raises(ScenarioError, match="at most 1000"):
        scenario_from_dict(d)
    d["uavs"] = d["uavs"][:1000]
    assert len(scenario_from_dict(d).uavs) == 1000  # vectorised start checks: well under 1 s


# --------------------------------------------------------------------------- property test
JUNK = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.booleans(),
    st.text(max_size=4), st.none(), st.lists(st.floats(-100, 100), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(LEAVES + ["area", "uavs.1", "formations.0.members",
                                                    "prior.kind", "tpm.prediction"]), JUNK),
                min_size=1, max_size=4))
def test_any_mutation_is_refused_cleanly_or_gives_a_finite_round_tripping_scenario(changes):
    d = copy.deepcopy(BASE)
    for path, value in changes:
        set_path(d, path, value)
    try:
        sc = scenario_from_dict(d)
    except ScenarioError as exc:
        assert exc.problems and all(isinstance(p, str) for p, _, _ in exc.problems)
        return
    data = sc.to_dict()
    assert all(math.isfinite(float(v)) for v in _numbers(data))
    assert scenario_from_dict(data) == sc


def _numbers(x: Any):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, int | float) and not isinstance(x, bool):
        yield x


# --------------------------------------------------------------------------- malformed files
@pytest.mark.parametrize("content,msg", [
    (b"name = \n", "not valid TOML"), (b"\xff\xfe\x00garbage", "cannot read"),
    (b"", "name"), (b"uavs = 3\nname = 'x'\n", "uavs"),
    (b"name = 'x'\n[area]\nwidth_km = nan\n", "area.width_km"),
])
def test_malformed_scenario_files(tmp_path, content, msg):
    f = tmp_path / "bad.toml"
    f.write_bytes(content)
    with pytest.raises(ScenarioError, match=msg):
        load_scenario(str(f))


def test_a_directory_is_not_reported_as_missing(tmp_path):
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(str(tmp_path))


def _with_prior_file(tmp_path: Path, arr: Any, name: str = "prior.npy", **save: Any) -> Path:
    p = tmp_path / name
    if isinstance(arr, bytes):
        p.write_bytes(arr)
    else:
        np.save(p, arr, **save)
    d = copy.deepcopy(BASE)
    d["prior"] = {"kind": "file", "path": name}
    f = tmp_path / "sc.toml"
    import tomli_w

    f.write_text(tomli_w.dumps(d))
    return f


@pytest.mark.parametrize("arr,msg", [
    (np.full((2, 40, 40), 0.01), None), (np.full((2, 30, 40), 0.01), "shape"),
    (np.full((2, 40, 40), np.nan), "finite"), (np.full((2, 40, 40), 2.0), r"\[0, 1\]"),
    (b"not an npy file", "readable"), (np.array([{"a": 1}], dtype=object), "readable"),
])
def test_prior_files_are_checked_when_the_scenario_is_loaded(tmp_path, arr, msg):
    f = _with_prior_file(tmp_path, arr, allow_pickle=True) if not isinstance(arr, bytes) \
        else _with_prior_file(tmp_path, arr)
    if msg is None:
        assert load_scenario(str(f)).prior.path == str(tmp_path / "prior.npy")
        return
    with pytest.raises(ScenarioError, match=msg) as info:
        load_scenario(str(f))
    assert info.value.problems[0][0] == "prior.path"


# --------------------------------------------------------------------------- the CLI
def test_cli_refusals_exit_2_name_the_field_and_write_nothing(tmp_path):
    (tmp_path / "afile").write_text("mine")
    cases = [
        (["run", "paper-s2", "--set", "uavs.0.speed_kmh=nan"], "uavs.0.speed_kmh"),
        (["run", "paper-s2", "--set", "formations.0.heading_deg=inf"], "heading_deg"),
        (["run", "paper-s2", "--set", "planners.ri-mac.alpha=inf", "-p", "ri-mac"], "alpha"),
        (["run", "paper-s2", "--set", "uavs.9.speed_kmh=10"], "uavs.9"),
        (["run", "paper-s2", "--set", "area.nx=1000", "--set", "area.ny=1000"], "--no-trace"),
        (["run", "paper-s2", "--set", "planning.budget=10000000", "--set", "planning.horizon=50",
          "--set", "steps=100000", "--no-trace"], "planning.budget"),
        (["run", str(tmp_path)], "is a directory"),
        (["run", "paper-s2", "--set", "name=../../escape"], "name: must start with"),
        (["run", "paper-s2", "--seed", str(2**64)], "--seed"),
        (["sweep", "paper-s1", "--planners", "random", "--runs", str(10**11), "--store",
          tmp_path / "s"], "--runs"),
        (["sweep", "paper-s1", "--planners", "greedy,greedy", "--store", tmp_path / "s"],
         "'greedy' is given twice"),
        (["sweep", "paper-s1", "paper-s1", "--planners", "greedy", "--store", tmp_path / "s"],
         "given twice"),
        (["sweep", "paper-s1", "--planners", "greedy", "--store", tmp_path / "afile" / "s"],
         "--store"),
        (["report", tmp_path / "nostore"], "not a swarmsearch store"),
    ]
    for args, named in cases:
        out = ["--out", tmp_path / "out"] if args[0] == "run" else []
        r = cli(*args, *out)
        assert r.exit_code == 2, (args, r.output)
        assert named in r.output, (args, r.output)
    r = cli("run", "paper-s2", "--steps", "3", "--out", tmp_path / "afile" / "sub")
    assert r.exit_code == 2 and "is a file" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing written


def test_run_without_trace_for_a_large_grid(tmp_path):
    out = tmp_path / "big"
    r = cli("run", "paper-s2", "--set", "area.nx=400", "--set", "area.ny=400", "--steps", "2",
            "--no-trace", "-q", "--out", out)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_cli_subprocess_has_no_traceback(tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), "swarmsearch")
    for args in (["run", "paper-s2", "--set", "threats.kappa=inf", "--out", str(tmp_path / "o")],
                 ["sweep", "paper-s1", "--planners", "random", "--set", "fleet.max_turn_deg=nan",
                  "--store", str(tmp_path / "s")]):
        p = subprocess.run([exe, *args], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and "Traceback" not in p.stderr and "error:" in p.stderr
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- plan()
P = np.full((20, 20), 0.01)
GOOD = {"prob_map": P, "uav_xy": [[2.0, 2.0], [3.0, 2.0]], "uav_heading_deg": [45.0, 90.0],
        "planner": "greedy", "budget": 50, "horizon": 2}


@pytest.mark.parametrize("changes,named", [
    ({"uav_xy": [[NAN, 2.0], [3.0, 2.0]]}, "uav_xy"), ({"uav_heading_deg": [INF, 0.0]},
                                                        "uav_heading_deg"),
    ({"cell_km": NAN}, "cell_km"), ({"cell_km": 0.0}, "cell_km"), ({"cell_km": -1.0}, "cell_km"),
    ({"uav_xy": [[40.0, 2.0], [3.0, 2.0]]}, "outside the airspace"),
    ({"max_turn_deg": 0.0}, "max_turn_deg"), ({"max_turn_deg": 720.0}, "max_turn_deg"),
    ({"margin_km": -1.0}, "margin_km"), ({"margin_km": NAN}, "margin_km"),
    ({"threats": [[1.0, 1.0, NAN]]}, "threats"), ({"threats": [[1.0, 1.0]]}, "threats"),
    ({"uav_xy": np.zeros((0, 2)), "uav_heading_deg": []}, "N >= 1"),
    ({"pd": [0.9, 0.8, 0.7]}, "pd"), ({"speed_kmh": [100.0, 100.0, 100.0]}, "speed_kmh"),
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"horizon": 0}, "horizon"),
    ({"budget": True}, "budget"), ({"turn_choices": 1}, "turn_choices"),
    ({"utility": {"omega1": NAN}}, "utility.omega1"), ({"utility": {"bogus": 1}}, "bogus"),
    ({"params": {"bogus": 1}}, "bogus"), ({"planner": "nope"}, "nope"),
    ({"regions": np.ones((20, 20))}, "regions"), ({"search_mask": np.ones((1, 5, 5))},
                                                 "search_mask"),
    ({"prob_map": np.full((3, 4, 4), 0.1)}, "prob_map"), ({"prob_map": [[0.5]]}, "prob_map"),
    ({"prob_map": "map"}, "prob_map"), ({"min_separation_km": INF}, "min_separation_km"),
])
def test_plan_refuses_malformed_arguments_naming_them(changes, named):
    with pytest.raises(ValueError, match=named):
        swarmsearch.plan(**{**GOOD, **changes})


def test_plan_refuses_previous_from_another_map():
    first = swarmsearch.plan(**GOOD)
    again = swarmsearch.plan(**GOOD, previous=first)
    assert again.actions.shape == (2,)
    with pytest.raises(ValueError, match="previous"):
        swarmsearch.plan(**{**GOOD, "prob_map": np.full((30, 30), 0.01)}, previous=first)
    with pytest.raises(ValueError, match="previous"):
        swarmsearch.plan(**GOOD, previous="not a result")


# --------------------------------------------------------------------------- damaged stores
SWEEP = ["paper-s1", "--planners", "random,greedy", "--runs", "3", "--steps", "6",
         "--task-size", "1", "--workers", "1", "-q"]


@pytest.fixture(scope="module")
def clean_store(tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("bad") / "store"
    r = CliRunner().invoke(main, ["sweep", *SWEEP, "--store", str(store)],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return store


def _tables(store: Path) -> list[pd.DataFrame]:
    st = open_store(store)
    ep = st.read_episodes(timing=False)
    ep["first_found_step"] = ep["first_found_step"].map(tuple)
    return [st.read_steps(), ep]


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip(p: Path) -> None:
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


@pytest.mark.parametrize("table,damage", [("episodes", _truncate), ("steps", Path.unlink),
                                          ("steps", _flip), ("episodes", Path.unlink)],
                         ids=["truncated-episodes", "deleted-steps", "flipped-steps",
                              "deleted-episodes"])
def test_a_damaged_store_is_refused_then_repaired_to_the_undamaged_tables(
        clean_store, tmp_path, table, damage):
    store = tmp_path / "store"
    shutil.copytree(clean_store, store)
    victim = sorted((store / table).glob("*.parquet"))[2]
    damage(victim)
    status = open_store(store).status()
    assert [d.path.name for d in status.damaged] == [victim.name]
    assert not status.complete and status.n_missing == 1  # tasks of one episode
    for extra in ([], ["--partial"]):
        r = cli("report", store, "--no-examples", "--out", tmp_path / "rep", *extra)
        assert r.exit_code == 2 and "damaged store" in r.output and victim.name in r.output
    assert not (tmp_path / "rep").exists()
    r = CliRunner().invoke(main, ["sweep", *SWEEP[:-1], "--store", str(store)],
                                           catch_exceptions=False)
    assert r.exit_code == 0 and "1 episodes computed" in r.output, r.output
    assert "repair: 1 damaged task" in r.stderr and victim.name in r.stderr
    assert not open_store(store).status().damaged
    for a, b in zip(_tables(clean_store), _tables(store), strict=True):
        pd.testing.assert_frame_equal(a, b)


def test_torn_manifest_line_and_older_store_without_manifest(clean_store, tmp_path):
    store = tmp_path / "torn"
    shutil.copytree(clean_store, store)
    m = store / "manifest.jsonl"
    m.write_text(m.read_text()[:-20])  # a kill while appending the last line
    st = open_store(store).status()
    assert not st.damaged and st.n_missing == 1 and len(st.orphans) >= 1
    r = cli("sweep", *SWEEP, "--store", store)
    assert r.exit_code == 0
    old = tmp_path / "old"
    shutil.copytree(clean_store, old)
    (old / "manifest.jsonl").unlink()
    assert open_store(old).status().complete  # read as before the manifest existed
    _truncate(sorted((old / "steps").glob("*.parquet"))[0])
    assert len(open_store(old).status().damaged) == 1
    r = cli("sweep", *SWEEP, "--store", old)
    assert r.exit_code == 0 and (old / "manifest.jsonl").is_file()
    for a, b in zip(_tables(clean_store), _tables(old), strict=True):
        pd.testing.assert_frame_equal(a, b)
