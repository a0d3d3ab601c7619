"""Shared fixtures: small scenarios built from plain data."""

from __future__ import annotations

import contextlib
import copy
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import settings

from swarmsearch.config import Scenario, scenario_from_dict

# CI (which sets CI=true) replays the same examples every run and never fails on a slow shared
# machine's timing; locally hypothesis explores new examples each run.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def builtin_dict(name: str = "paper-s2") -> dict:
    text = resources.files("swarmsearch.scenarios").joinpath(f"{name}.toml").read_text()
    return tomllib.loads(text)


def small_dict(nx: int = 12, steps: int = 30, rules: bool = True) -> dict:
    """A 6 km x 6 km, 12 x 12 scenario with 2 UAVs and one warship-submarine formation."""
    d = copy.deepcopy(builtin_dict("paper-s2"))
    cell = 0.5
    d["name"] = "small"
    d["steps"] = steps
    d["area"] = {
        "width_km": nx * cell,
        "height_km": nx * cell,
        "nx": nx,
        "ny": nx,
        "margin_km": 1.0,
    }
    d["uavs"] = d["uavs"][:2]
    d["formations"] = [d["formations"][0]]
    d["formations"][0]["start_km"] = [nx * cell / 2, nx * cell / 2]
    d["association"]["enabled"] = rules
    return d


@pytest.fixture
def small() -> Scenario:
    return scenario_from_dict(small_dict())


# ---------------------------------------------------------------------- Dask on loopback
def stop_process_group(proc: subprocess.Popen) -> None:
    """SIGTERM the process group of ``proc`` (started with ``start_new_session``), then KILL."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=20)


@contextlib.contextmanager
def loopback_dask(d: Path, env: Mapping[str, str] | None = None, workers: int = 2) -> Iterator[str]:
    """`dask scheduler` and `dask worker --nworkers N --nthreads 1` on 127.0.0.1, in directory
    ``d`` with environment ``env`` (default: this one); yields the scheduler's address."""
    dask = Path(sys.executable).parent / "dask"
    if not dask.exists():
        pytest.skip("the dask command line is not installed")
    pytest.importorskip("distributed")
    sched_file = d / "scheduler.json"
    log = open(d / "dask.log", "wb")  # noqa: SIM115 - closed below
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)],
            cwd=d, start_new_session=True, stdout=log, stderr=subprocess.STDOUT, env=env))
        deadline = time.monotonic() + 60
        address = None
        while address is None and time.monotonic() < deadline:
            try:  # the scheduler may not have finished writing it
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        assert address is not None, (d / "dask.log").read_text()
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [str(dask), "worker", address, "--nworkers", str(workers), "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "0",
             "--local-directory", str(d / "work")],
            cwd=d, start_new_session=True, stdout=log, stderr=subprocess.STDOUT, env=env))
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(workers, timeout=120)
        yield address
    finally:
        for proc in reversed(procs):
            stop_process_group(proc)
        log.close()
