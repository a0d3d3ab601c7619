"""``swarmsearch bench``: the report's shape (figures are measured, never asserted)."""

from __future__ import annotations

import json

from click.testing import CliRunner

from swarmsearch.cli import main


def test_bench_json_is_one_object_with_machine_and_results():
    out = CliRunner().invoke(
        main,
        [
            "bench",
            "--json",
            "-p",
            "pso",
            "-p",
            "ri-mac",
            "--decisions",
            "3",
            "--reference-decisions",
            "1",
            "--no-simulator",
            "--no-scaling",
        ],
    )
    assert out.exit_code == 0, out.output
    rep = json.loads(out.output)
    assert set(rep) == {"machine", "results"}
    assert {"cpu", "cores", "python", "numpy", "numba"} <= set(rep["machine"])
    assert [r["planner"] for r in rep["results"]] == ["pso", "ri-mac"]
    for r in rep["results"]:
        for key in ("ms_median", "ms_p90", "ns_per_path_step", "speedup_vs_reference"):
            assert isinstance(r[key], float) and r[key] > 0


def test_bench_table_and_bad_planner():
    out = CliRunner().invoke(
        main, ["bench", "-p", "mac", "--decisions", "2", "--reference-decisions", "0",
               "--no-simulator", "--no-scaling"]
    )
    assert out.exit_code == 0 and "mac" in out.output and "machine:" in out.output
    bad = CliRunner().invoke(main, ["bench", "-p", "nope"])
    assert bad.exit_code == 2 and "nope" in bad.output


def test_bench_simulator_section_json():
    out = CliRunner().invoke(main, ["bench", "--json", "--no-planners", "--no-scaling"])
    assert out.exit_code == 0, out.output
    rep = json.loads(out.output)
    assert rep["results"] == [] and "scaling" not in rep
    sim = rep["simulator"]
    assert sim["scenario"] == "paper-s2" and sim["uavs"] == 4 and sim["grid"] == [40, 40]
    assert sim["us_per_step"] > 0 and sim["steps_per_s"] > 0
    assert sim["numpy_reference_us_per_step"] > 0 and sim["speedup_vs_reference"] > 0
    # paper-s2 predicts with the heading shares: float32 by default, float64 timed beside it
    assert sim["float64_shares_us_per_step"] > 0 and "float32_shares_us_per_step" not in sim
    env = rep["env"]
    assert env["parallel_env_steps_per_s"] > 0 and env["gym_env_steps_per_s"] > 0


def test_bench_scaling_rows_and_table():
    from swarmsearch.bench import bench_scaling, format_report, machine, scaled_scenario

    sc = scaled_scenario("paper-s2", 80, 6)
    assert (sc.area.nx, sc.area.ny, len(sc.uavs)) == (80, 80, 6)
    assert sc.area.cell_km == 0.5 and sc.area.width_km == 40.0
    rows = bench_scaling(grids=(40, 80), uavs=(1, 3), steps=3, repeats=1)
    assert [(r["grid"], r["uavs"]) for r in rows] == [(40, 1), (40, 3), (80, 1), (80, 3)]
    assert all(r["us_per_step"] > 0 and r["ns_per_cell"] > 0 for r in rows)
    assert all(r["float64_shares_us_per_step"] > 0 for r in rows)
    text = format_report({"machine": machine(), "results": [], "scaling": rows})
    assert "80²" in text and "grid (rows) × UAVs (columns)" in text
    assert "µs per step, float64 shares: grid (rows)" in text


def test_bench_optimality_reports_fractions_of_the_beam_reference():
    out = CliRunner().invoke(
        main,
        [
            "bench",
            "--optimality",
            "--json",
            "-p",
            "pso",
            "-p",
            "beam",
            "-p",
            "greedy",
            "--budget",
            "300",
            "--ref-budget",
            "3000",
            "--horizon",
            "4",
            "--seeds",
            "1",
        ],
    )
    assert out.exit_code == 0, out.output
    rep = json.loads(out.output)
    assert {r["planner"] for r in rep["rows"]} == {"pso", "beam", "greedy"}
    assert len(rep["rows"]) == 3 * 3 * 2  # planners x maps x turn sets
    for r in rep["rows"]:
        assert r["fraction_mean"] > 0.0 and r["evaluations"] <= 300
        if r["planner"] == "beam":  # the reference is the better of beam's two runs
            assert r["fraction_mean"] <= 1.0
    for e in rep["exact"]:
        assert e["horizon"] == 4 and 0.0 < e["beam_at_budget"] <= 1.0 + 1e-12
    table = CliRunner().invoke(
        main, ["bench", "--optimality", "-p", "beam", "--budget", "200", "--ref-budget",
               "400", "--horizon", "3", "--seeds", "1"],
    )
    assert table.exit_code == 0 and "fraction of the beam reference" in table.output


def test_bench_comms_section_and_the_memory_per_uav_map():
    """One UAV's belief on paper-s2 (40², 2 classes, 8 heading bins), by hand: the map,
    predicted and updated in place (2 × 1600 float64), the mask and regions (2 × 3200 bytes),
    the heading shares, moved in place (2 × 8 × 1600 float32, the default since 0.4.0) and
    their sums (2 × 1600 float32)."""
    from swarmsearch.bench import COMMS_VARIANTS, bench_comms, format_comms

    rep = bench_comms(steps=3, repeats=1, scaling_grid=40, scaling_uavs=(2,), scaling_steps=2)
    cells = 2 * 40 * 40
    assert rep["map_bytes_per_uav"] == cells * 8 + 2 * cells + 8 * cells * 4 + cells * 4
    assert set(rep["us_per_step"]) == set(COMMS_VARIANTS)
    assert rep["ratio_to_shared"]["shared"] == 1.0
    row = rep["scaling"][0]
    assert row["uavs"] == 2 and row["own_us_per_step"] > 0 and row["shared_us_per_step"] > 0
    assert row["map_bytes_per_uav"] == rep["map_bytes_per_uav"]
    assert "KiB" in format_comms(rep)


def test_cold_reproduction_runs_the_tiny_reproduction_twice_on_one_new_cache(monkeypatch):
    """The plumbing of ``bench --cold``'s whole-package cold start (the command itself takes
    minutes: its figures are in docs/performance.md): a fresh process of the CLI with the
    reproduction's tiny form, cold then warm on one new cache, each into its own directory."""
    import os
    import subprocess

    from swarmsearch import bench

    calls = []

    def fake_run(cmd, env, **kw):
        calls.append((cmd, env["NUMBA_CACHE_DIR"]))
        assert kw.get("check") is True

    monkeypatch.setattr(subprocess, "run", fake_run)
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/the/users/cache")
    got = bench.bench_cold_reproduce()
    assert [c[0][3:11] for c in calls] == [["reproduce", "--runs", "2", "--s3-runs", "2",
                                            "--steps", "5", "--quiet"]] * 2
    (cold, cache1), (warm, cache2) = calls
    assert cache1 == cache2 != "/the/users/cache" and not os.path.exists(cache1)  # removed
    assert cold[-2] == warm[-2] == "--out" and cold[-1] != warm[-1]
    assert set(got) == {"cold_reproduce_s", "warm_reproduce_s", "compile_reproduce_s"}
    assert got["compile_reproduce_s"] == round(got["cold_reproduce_s"] - got["warm_reproduce_s"],
                                               1)
    text = bench.format_report({"machine": {"cpu": "x", "cores": 2, "python": "3", "numpy": "2",
                                            "numba": "0"}, "results": [],
                                "cold_start": {"cold_import_s": 1.0, "cold_first_step_s": 20.0,
                                               "warm_import_s": 1.0, "warm_first_step_s": 0.1,
                                               **got}})
    assert "cold reproduction (`swarmsearch reproduce --runs 2 --s3-runs 2 --steps 5" in text
