"""Sweeps: identical stores on 1 worker, 2 workers and a Dask cluster; kill -9 and resume; a dead
worker; refusal of a changed configuration; a crashed store is never read as complete."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from swarmsearch.cli import main
from swarmsearch.experiments import open_store
from swarmsearch.experiments.rows import TIMING_COLUMNS

from .conftest import loopback_dask

BIN = Path(sys.executable).parent
SWEEP = ["paper-s1", "paper-s2", "--planners", "greedy,random,oracle", "--runs", "12",
         "--steps", "40", "--seed", "7"]
"""The sweep every comparison in this file uses: 72 short episodes."""
N_EPISODES = 72


def invoke(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def committed(store: Path) -> int:
    """Committed tasks: the complete lines of the store's manifest."""
    try:
        text = (store / "manifest.jsonl").read_text()
    except FileNotFoundError:
        return 0
    return sum(1 for line in text.splitlines(keepends=True) if line.endswith("\n"))


def tables(store: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    st = open_store(store)
    assert st.status().complete
    ep = st.read_episodes(timing=False)
    ep["first_found_step"] = ep["first_found_step"].map(tuple)
    return st.read_steps(), ep, st.read_convergence()


def assert_same(a: Path, b: Path) -> None:
    for x, y in zip(tables(a), tables(b), strict=True):
        pd.testing.assert_frame_equal(x, y)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted sweep, in the driver's process (--workers 1)."""
    store = tmp_path_factory.mktemp("ref") / "store"
    r = invoke("sweep", *SWEEP, "--store", store, "--workers", "1")
    assert r.exit_code == 0, r.output
    assert f"{N_EPISODES} episodes computed" in r.output
    return store


def test_reference_store_layout_and_rows(reference):
    run = json.loads((reference / "run.json").read_text())
    assert run["seed"] == 7 and len(run["config_hash"]) == 64
    assert set(run["scenarios"]) == {"paper-s1", "paper-s2"}
    assert run["scenarios"]["paper-s1"]["steps"] == 40
    assert {c["planner"] for c in run["cells"]} == {"greedy", "random", "oracle"}
    assert [c["bound"] for c in run["cells"] if c["planner"] == "oracle"] == [True, True]
    assert "numpy" in run["versions"] and "pyarrow" in run["versions"]
    steps = pd.read_parquet(reference / "steps")  # plain pandas reads the datasets
    episodes = pd.read_parquet(reference / "episodes")
    assert len(steps) == N_EPISODES * 40 and len(episodes) == N_EPISODES
    assert not episodes.duplicated(["scenario", "planner", "episode"]).any()
    last = steps[steps.step == 40].sort_values(["scenario", "planner", "episode"])
    ep = episodes.sort_values(["scenario", "planner", "episode"])
    assert last.found.to_list() == ep.found.to_list()
    assert set(TIMING_COLUMNS) <= set(episodes.columns)
    assert steps.fitness.isna().all()  # no planner here computes a utility
    assert (episodes.found <= episodes.n_targets).all()


def test_two_local_workers_give_the_same_store(reference, tmp_path):
    store = tmp_path / "w2"
    r = invoke("sweep", *SWEEP, "--store", store, "--workers", "2")
    assert r.exit_code == 0, r.output
    assert "process pool" in r.output
    assert_same(reference, store)
    assert committed(store) != committed(reference)  # other task grouping, same tables


def test_rerun_computes_nothing_and_more_runs_extend(reference, tmp_path):
    store = tmp_path / "ext"
    small = [a if a != "12" else "5" for a in SWEEP]
    assert invoke("sweep", *small, "--store", store, "--workers", "1").exit_code == 0
    r = invoke("sweep", *small, "--store", store, "--workers", "1")
    assert r.exit_code == 0 and "0 episodes computed" in r.output
    r = invoke("sweep", *SWEEP, "--store", store, "--workers", "1")
    assert r.exit_code == 0 and f"{N_EPISODES - 30} episodes computed" in r.output
    assert_same(reference, store)


def _sweep_process(store: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(BIN / "swarmsearch"), "sweep", *SWEEP, "--store", str(store), "--quiet", *extra],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )


def _wait_for_commits(p: subprocess.Popen, store: Path, n: int, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while committed(store) < n and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)


def test_sigkill_part_way_then_rerun_gives_the_uninterrupted_tables(reference, tmp_path):
    store = tmp_path / "killed"
    p = _sweep_process(store, "--workers", "2", "--task-size", "1")
    try:
        _wait_for_commits(p, store, 3)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)  # the driver and its workers, at once
        p.wait(timeout=30)
    st = open_store(store).status()
    assert not st.complete, "the sweep finished before it could be killed"
    assert st.n_done >= 3
    r = invoke("report", store, "--out", tmp_path / "rep")
    assert r.exit_code == 2 and "incomplete" in r.output
    assert not (tmp_path / "rep" / "report.md").exists()
    r = invoke("sweep", *SWEEP, "--store", store, "--workers", "2")
    assert r.exit_code == 0, r.output
    assert f"{st.n_done} were already stored" in r.output
    assert_same(reference, store)


@pytest.mark.slow
def test_a_dead_local_worker_is_replaced_and_its_episodes_rerun(reference, tmp_path):
    store = tmp_path / "deadworker"
    p = _sweep_process(store, "--workers", "2", "--task-size", "1")
    killed = None
    try:
        _wait_for_commits(p, store, 2)
        children = Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()
        for c in children:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
            if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
                os.kill(int(c), signal.SIGKILL)
                killed = int(c)
                break
        p.wait(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert killed is not None, "no worker process found to kill"
    assert p.returncode == 0, p.stderr.read().decode() if p.stderr else ""
    assert_same(reference, store)


# ---------------------------------------------------------------------- Dask on loopback
@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """`dask scheduler` and `dask worker --nworkers 2 --nthreads 1` on 127.0.0.1."""
    with loopback_dask(tmp_path_factory.mktemp("dask")) as address:
        yield address


def test_dask_cluster_gives_the_same_store(reference, dask_cluster, tmp_path):
    store = tmp_path / "dask"
    r = invoke("sweep", *SWEEP, "--store", store, "--scheduler", dask_cluster)
    assert r.exit_code == 0, r.output
    assert "dask backend" in r.output
    assert_same(reference, store)


# ---------------------------------------------------------------------- refusals
def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_changed_configuration_is_refused_and_nothing_changes(tmp_path):
    store = tmp_path / "s"
    base = ["sweep", "paper-s1", "--planners", "random", "--runs", "2", "--steps", "10",
            "--store", store, "--workers", "1", "-q"]
    assert invoke(*base).exit_code == 0
    before = _snapshot(store)
    cases = {
        ("--steps", "11"): "steps: 10 -> 11",
        ("--set", "tpm.confirm_threshold=0.8"): "tpm.confirm_threshold: 0.9 -> 0.8",
        ("--seed", "3"): "seed: 0 -> 3",
        ("--no-rules",): None,  # rules already off in paper-s1: the same sweep, accepted
    }
    for extra, needle in cases.items():
        args = list(base)
        if extra[0] == "--steps":
            args[args.index("--steps") + 1] = extra[1]
        else:
            args += list(extra)
        r = invoke(*args)
        if needle is None:
            assert r.exit_code == 0, r.output
            continue
        assert r.exit_code == 2, r.output
        assert needle in r.output and "--new" in r.output and "Traceback" not in r.output
        assert _snapshot(store) == before
    args = list(base)
    args[args.index("random")] = "random,greedy"
    r = invoke(*args)
    assert r.exit_code == 2 and "paper-s1 × greedy: not in the store" in r.output
    args = list(base)
    args[args.index("--runs") + 1] = "1"
    r = invoke(*args)
    assert r.exit_code == 2 and "--runs: 1 is fewer than the 2 runs" in r.output
    assert _snapshot(store) == before
    args = list(base)
    args[args.index("--steps") + 1] = "11"
    r = invoke(*args, "--new")
    assert r.exit_code == 0, r.output
    assert json.loads((store / "run.json").read_text())["scenarios"]["paper-s1"]["steps"] == 11
    assert open_store(store).read_steps()["step"].max() == 11


def test_bad_input_exits_2_naming_the_field(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    r = invoke("sweep", "paper-s1", "--planners", "random", "--runs", "1", "--store", foreign)
    assert r.exit_code == 2 and "not a swarmsearch store" in r.output
    assert (foreign / "notes.txt").read_text() == "mine" and not (foreign / "run.json").exists()
    store = tmp_path / "s"
    r = invoke("sweep", "paper-s1", "--planners", "random,nope", "--runs", "1", "--store", store)
    assert r.exit_code == 2 and "'nope'" in r.output and not store.exists()
    r = invoke("sweep", "paper-s1", "--planners", " , ", "--runs", "1", "--store", store)
    assert r.exit_code == 2 and "--planners" in r.output
    r = invoke("sweep", "paper-s1", "--planners", "random", "--store", store,
               "--scheduler", "localhost 8786")
    assert r.exit_code == 2 and "--scheduler" in r.output and "'localhost 8786'" in r.output
    r = invoke("sweep", "paper-s1", "--planners", "random", "--store", store,
               "--scheduler", "tcp://127.0.0.1:8786", "--workers", "2")
    assert r.exit_code == 2 and "--workers" in r.output
    r = invoke("sweep", "no-such-scenario", "--planners", "random", "--store", store)
    assert r.exit_code == 2 and "no-such-scenario" in r.output
    assert not store.exists() and "Traceback" not in r.output


def test_crashed_store_is_never_read_as_complete(reference, tmp_path):
    store = tmp_path / "crashed"
    shutil.copytree(reference, store)
    victim = sorted((store / "episodes").glob("*.parquet"))[3]
    lost = len(pd.read_parquet(victim))
    victim.unlink()  # killed between the steps file's rename and the episodes file's,
    manifest = store / "manifest.jsonl"  # so before the task's manifest line
    lines = manifest.read_text().splitlines(keepends=True)
    manifest.write_text("".join(x for x in lines if victim.stem not in x))
    for name in ("steps", "episodes"):
        (store / name / f".half-written.parquet.{name}").write_bytes(b"PAR1 garbage")
    st = open_store(store).status()
    assert not st.complete and st.n_missing == lost
    assert [p.name for p in st.orphans] == [victim.name]
    assert len(st.temporaries) == 2
    steps = open_store(store).read_steps()
    assert len(steps) == (N_EPISODES - lost) * 40  # the orphan steps file is not read
    assert len(pd.read_parquet(store / "episodes")) == N_EPISODES - lost
    r = invoke("report", store, "--out", tmp_path / "rep")
    assert r.exit_code == 2 and f"{lost} of {N_EPISODES} episodes missing" in r.output
    r = invoke("sweep", *SWEEP, "--store", store, "--workers", "1")
    assert r.exit_code == 0 and f"{lost} episodes computed" in r.output
    st = open_store(store).status()
    assert st.complete and not st.orphans and not st.temporaries
    assert_same(reference, store)


def test_a_second_sweep_on_a_locked_store_is_refused(tmp_path):
    import fcntl

    store = tmp_path / "locked"
    args = ["sweep", "paper-s1", "--planners", "random", "--runs", "1", "--steps", "5",
            "--store", store, "--workers", "1", "-q"]
    assert invoke(*args).exit_code == 0
    fd = os.open(store / ".lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        r = invoke(*args)
        assert r.exit_code == 2 and "another sweep is writing" in r.output
    finally:
        os.close(fd)


def test_tasks_run_with_one_blas_thread(monkeypatch):
    """A task's episodes see BLAS limited to one thread; the limit is lifted afterwards."""
    from threadpoolctl import threadpool_info

    import swarmsearch.experiments.sweep as sw

    seen: list[list[int]] = []
    real = sw.run_episode

    def spy(*args, **kwargs):
        seen.append([lib["num_threads"] for lib in threadpool_info()])
        return real(*args, **kwargs)

    before = [lib["num_threads"] for lib in threadpool_info()]
    monkeypatch.setattr(sw, "run_episode", spy)
    from swarmsearch.config import load_scenario
    from swarmsearch.experiments.spec import SweepSpec

    sc = load_scenario("paper-s2").with_updates(steps=3)
    spec = SweepSpec.build(0, [([sc], ["greedy"], 2)])
    task = sw.plan_tasks({(sc.name, "greedy"): [0, 1]}, 2)[0]
    sw.run_task(sw.task_payload(spec, task))
    assert before, "NumPy's BLAS should be loaded and seen by threadpoolctl"
    assert len(seen) == 2 and all(n == [1] * len(before) for n in seen)
    assert [lib["num_threads"] for lib in threadpool_info()] == before


def test_store_of_the_previous_format_is_refused_clearly(tmp_path):
    """A format-1 store (readings from the old random stream) is neither resumed nor reported;
    --new replaces it."""
    store = tmp_path / "old"
    base = ["sweep", "paper-s1", "--planners", "random", "--runs", "1", "--steps", "3",
            "--store", store]
    assert invoke(*base).exit_code == 0
    run = json.loads((store / "run.json").read_text())
    run["format_version"] = 1
    (store / "run.json").write_text(json.dumps(run))
    for args in (base, ["report", store, "--out", tmp_path / "rep"]):
        r = invoke(*args)
        assert r.exit_code == 2, r.output
        assert "store format version 1 is not 3" in r.output and "--new" in r.output
        assert "random stream" in r.output and "Traceback" not in r.output
    assert json.loads((store / "run.json").read_text())["format_version"] == 1
    assert invoke(*base, "--new").exit_code == 0
    assert json.loads((store / "run.json").read_text())["format_version"] == 3


# ---------------------------------------------------------------------- the library entry point
def test_execute_sweep_is_the_whole_sweep_from_the_library(reference, tmp_path):
    """`execute_sweep` (what `sweep`, `reproduce` and `sensitivity` call) builds the same store
    as the CLI, resumes, reports repairs through `log`, and names an unreachable scheduler."""
    from swarmsearch.config import load_scenario
    from swarmsearch.experiments import BackendError, SweepSpec, execute_sweep
    from swarmsearch.experiments.store import StoreError

    scs = [load_scenario(n).with_updates(steps=40) for n in ("paper-s1", "paper-s2")]
    spec = SweepSpec.build(7, [(scs, ["greedy", "random", "oracle"], 12)])
    store = tmp_path / "lib"
    out = execute_sweep(spec, store, workers=1)
    assert (out.computed, out.already, out.backend) == (N_EPISODES, 0, "inline")
    assert_same(reference, store)
    victim = sorted((store / "steps").glob("*.parquet"))[2]
    victim.write_bytes(victim.read_bytes()[:-7])  # damaged: its task is recomputed
    said: list[str] = []
    out = execute_sweep(spec, store, workers=1, log=said.append)
    assert out.already + out.computed == N_EPISODES and 0 < out.computed < N_EPISODES
    assert len(said) == 1 and "repair: 1 damaged task" in said[0] and victim.name in said[0]
    assert_same(reference, store)
    other = SweepSpec.build(8, [(scs, ["greedy", "random", "oracle"], 12)])
    with pytest.raises(StoreError, match="seed: 7 -> 8"):
        execute_sweep(other, store, workers=1)
    with pytest.raises(BackendError, match="127.0.0.1:9"):
        execute_sweep(spec, tmp_path / "never", scheduler="tcp://127.0.0.1:9")
    assert not (tmp_path / "never").exists()


# ---------------------------------------------------------------------- warming the kernels
def _payloads(*cells: tuple[str, str]) -> list[dict]:
    from swarmsearch.config import load_scenario
    from swarmsearch.experiments.spec import SweepSpec
    from swarmsearch.experiments.sweep import Task, task_payload

    names = list(dict.fromkeys(s for s, _ in cells))
    spec = SweepSpec.build(5, [([load_scenario(s) for s in names],
                                sorted({p for _, p in cells}), 2)])
    return [task_payload(spec, Task(s, p, (0, 1))) for s, p in cells]


def test_warm_tasks_put_the_step_first_then_one_task_per_family_most_costly_first():
    from swarmsearch.experiments.sweep import warm_payloads

    cells = [("paper-s1", "random"), ("paper-s1", "mac"), ("paper-s2", "oracle-detect"),
             ("paper-s2", "abc"), ("paper-s2", "ri-mac"), ("paper-s1", "lawnmower")]
    warm = warm_payloads(_payloads(*cells))
    assert [w["stem"] for w in warm] == ["warm:simulator", "warm:ri-mac", "warm:abc",
                                         "warm:oracle", "warm:random"]
    assert warm[0]["warm"] == [{"scenario_name": "paper-s1", "scenario": warm[0]["warm"][0][
        "scenario"], "planner": None}]
    got = {w["stem"]: [(i["scenario_name"], i["planner"]) for i in w["warm"]] for w in warm}
    # mac runs the ants of ri-mac, lawnmower and oracle-detect the oracle's manoeuvres: each
    # family is warmed by one worker, each planner on the first scenario the sweep gives it
    assert got["warm:ri-mac"] == [("paper-s1", "mac"), ("paper-s2", "ri-mac")]
    assert got["warm:oracle"] == [("paper-s2", "oracle-detect"), ("paper-s1", "lawnmower")]
    assert all(w["seed"] == 5 and w["version"] for w in warm)
    assert warm_payloads(_payloads(("paper-s1", "abc"))) == []  # one task: nothing to share


def test_a_warm_task_compiles_its_part_only_and_skips_what_fails():
    """In a fresh process (the disk cache may be warm: loading fills the dispatchers too)."""
    code = """
import json
from swarmsearch.config import load_scenario
from swarmsearch.core.step_nb import sim_step_nb
from swarmsearch.experiments.sweep import run_task, warm_payloads, task_payload, Task
from swarmsearch.experiments.spec import SweepSpec
from swarmsearch.planners.classical import manoeuvre_nb
sc = load_scenario("paper-s2")
spec = SweepSpec.build(5, [([sc], ["oracle", "random"], 2)])
warm = warm_payloads([task_payload(spec, Task("paper-s2", p, (0,))) for p in ("oracle", "random")])
bad = dict(warm[1], warm=[dict(warm[1]["warm"][0], planner="no-such-planner")] + warm[1]["warm"])
out = run_task(bad)
got = [out["warm"], len(manoeuvre_nb.signatures), len(sim_step_nb.signatures)]
run_task(warm[0])
print(json.dumps(got + [len(sim_step_nb.signatures)]))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    warmed, manoeuvres, steps_before, steps_after = json.loads(r.stdout.strip().splitlines()[-1])
    assert warmed is True
    assert manoeuvres >= 1 and steps_before == 0  # the oracle's decision, not the step
    assert steps_after == 1  # the simulator's task compiles the step
