"""Monte Carlo sweeps: (scenario × planner × episode) -> flat rows, on a process pool or Dask.

Episode e of scenario s under root seed R is ``run_episode(s, planner, seed=R, episode=e,
record=False)``: its world streams depend on (R, s, e) only, so every planner sees the same
episodes (common random numbers), and nothing depends on the worker that runs it.

Episodes are grouped into tasks (consecutive episodes of one scenario × planner).  A task runs
on a worker and returns plain columns; the driver alone writes them to the store
(:meth:`Store.commit`), so the store's contents are the same for one worker, many, or a Dask
cluster.  Backends:

* :class:`InlineBackend`: in the driver's process (``--workers 1``);
* :class:`ProcessPoolBackend`: a local pool of spawned processes; a worker that dies breaks the
  pool, which is rebuilt and the tasks not yet received are run again (never twice committed);
* :class:`DaskBackend`: an existing ``dask.distributed`` cluster (``--scheduler``); the
  scheduler reruns the tasks of a worker that dies.

:func:`execute_sweep` is the whole of a sweep from a :class:`SweepSpec`: it chooses and connects
the backend, opens (or resumes) the store, shows progress and computes what is missing.  The
``sweep``, ``reproduce`` and ``sensitivity`` commands are thin callers of it.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from .. import __version__
from ..config import scenario_from_dict
from ..planners import PlanningError
from ..runner import run_episode, warm_kernels
from .rows import SCHEMAS, episode_rows, merge_columns
from .spec import SweepSpec, safe_name
from .store import Store, open_for_sweep

MAX_TASK_SIZE = 20
"""Most episodes in one task: bounds the work lost to a kill and keeps the progress bar lively."""

MAX_ATTEMPTS = 3
"""A task that was running on a worker that died this many times is reported as failed (it
likely kills its worker, e.g. out of memory)."""


class SweepError(RuntimeError):
    """A task failed (a planner raised, or it kept killing its worker)."""


class BackendError(SweepError):
    """The backend cannot be started: the scheduler cannot be reached or has no workers."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a sweep; ``done`` finished episodes are safe in the store ``store_dir``."""

    def __init__(self, done: int, store_dir: str | Path):
        super().__init__(f"interrupted: {done} finished episodes are safe in {store_dir}")
        self.done = done
        self.store_dir = store_dir


@dataclass(frozen=True)
class Task:
    """Consecutive episodes of one scenario × planner, run together on one worker."""

    scenario: str
    planner: str
    episodes: tuple[int, ...]

    @property
    def stem(self) -> str:
        """The task's file name (without ``.parquet``) in every table of the store."""
        return (
            f"{safe_name(self.scenario)}__{safe_name(self.planner)}"
            f"__e{self.episodes[0]:06d}-{self.episodes[-1]:06d}"
        )


def auto_task_size(n_episodes: int, slots: int) -> int:
    """Episodes per task: about eight tasks per worker slot, at most :data:`MAX_TASK_SIZE`."""
    if n_episodes <= 0:
        return 1
    return max(1, min(MAX_TASK_SIZE, math.ceil(n_episodes / (8 * max(1, slots)))))


def plan_tasks(missing: Mapping[tuple[str, str], Sequence[int]], size: int) -> list[Task]:
    """Split the missing episodes of each cell into tasks of at most ``size`` consecutive ones.

    Tasks are ordered round-robin over the cells (first chunk of every cell, then the second,
    ...), so a partly finished sweep holds a balanced sample of every planner.
    """
    per_cell: list[list[Task]] = []
    for (scenario, planner), eps in missing.items():
        runs: list[list[int]] = []
        for e in sorted(int(e) for e in eps):
            if runs and e == runs[-1][-1] + 1:
                runs[-1].append(e)
            else:
                runs.append([e])
        chunks: list[list[int]] = []
        for r in runs:  # near-equal chunks of at most `size` consecutive episodes
            k = math.ceil(len(r) / size)
            bounds = [round(i * len(r) / k) for i in range(k + 1)]
            chunks += [r[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        per_cell.append([Task(scenario, planner, tuple(c)) for c in chunks])
    out: list[Task] = []
    depth = max((len(c) for c in per_cell), default=0)
    for i in range(depth):
        out += [c[i] for c in per_cell if i < len(c)]
    return out


def task_payload(spec: SweepSpec, task: Task) -> dict[str, Any]:
    """Everything a worker needs, as plain data (a plugin travels as its spec and identity:
    the worker imports it itself)."""
    cell = spec.cell(task.scenario, task.planner)
    return {
        "stem": task.stem,
        "scenario_name": task.scenario,
        "scenario": spec.scenarios[task.scenario].to_dict(),
        "planner": task.planner,
        "planner_spec": cell.spec or task.planner,
        "plugin": dict(cell.plugin) if cell.plugin else None,
        "seed": spec.seed,
        "episodes": list(task.episodes),
        "version": __version__,
    }


WARM_FAMILIES: dict[str, str] = {"mac": "ri-mac", "lawnmower": "oracle", "oracle-detect": "oracle"}
"""Built-in planners whose decisions run another's compiled kernels (mac the ants of ri-mac;
lawnmower and oracle-detect the oracle's manoeuvre search): warmed by one worker together."""

WARM_ORDER: tuple[str, ...] = (
    "ri-mac", "abc", "beam", "pso", "lookahead", "greedy", "myopic", "learned", "oracle",
)
"""The built-in families by what their kernels cost to compile, most first (measured on an
empty cache, docs/performance.md); other planners follow in the order the sweep meets them."""


def warm_payloads(payloads: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Compile-only tasks for a pool of workers (local, or Dask's) that share an empty numba
    cache: the simulator's step first, then one task per family of planners
    (:data:`WARM_FAMILIES`, most costly first), each one decision of its planners on the first
    scenario the sweep gives them (:func:`~swarmsearch.runner.warm_kernels`).

    Workers that start a sweep on the same planner compile the same kernels at the same time,
    each for itself; these tasks have them compile different ones, which the others then load
    from the disk cache.  On a warm cache they cost a few milliseconds each.  Empty for fewer
    than two tasks."""
    if len(payloads) < 2:
        return []
    first: dict[str, Mapping[str, Any]] = {}
    for p in payloads:
        first.setdefault(p["planner"], p)
    fam = {name: WARM_FAMILIES.get(name, name) for name in first}
    rank = {f: i for i, f in enumerate(WARM_ORDER)}
    met = list(dict.fromkeys(fam.values()))
    families = sorted(met, key=lambda f: (rank.get(f, len(rank)), met.index(f)))
    keys = ("scenario_name", "scenario", "planner", "planner_spec", "plugin")
    p0 = payloads[0]
    out = [{"stem": "warm:simulator", "warm": [{"scenario_name": p0["scenario_name"],
                                                "scenario": p0["scenario"], "planner": None}],
            "seed": p0["seed"], "version": p0["version"]}]
    for f in families:
        items = [{k: first[name].get(k) for k in keys} for name in first if fam[name] == f]
        out.append({"stem": f"warm:{f}", "warm": items, "seed": p0["seed"],
                    "version": p0["version"]})
    return out


def _run_warm(payload: Mapping[str, Any]) -> dict[str, Any]:
    """A task of :func:`warm_payloads`.  A part that fails is skipped: the sweep's own task of
    that planner reports the failure with its episode."""
    for item in payload["warm"]:
        try:
            sc = scenario_from_dict(item["scenario"], source=item["scenario_name"])
            planner = None if item["planner"] is None else resolve_task_planner(item)
            warm_kernels(sc, planner, int(payload["seed"]))
        except Exception:  # only a head start: the real task reports it
            continue
    return {"stem": payload["stem"], "warm": True}


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS and OpenMP (and torch's threads, when torch is imported) limited to one thread
    while a task runs (threadpoolctl).

    Every worker is one process per core already; OpenBLAS's own threads (one per core by
    default) would only contend with the other workers on a shared machine.  The limit is
    lifted afterwards, so the inline backend leaves the driver's process as it found it.
    """
    from threadpoolctl import ThreadpoolController

    # a new controller each task: it sees the libraries loaded since the last (torch's OpenMP
    # pool once a planner such as `learned`'s training stack is imported)
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    try:
        if torch is not None:
            torch.set_num_threads(1)
        with ThreadpoolController().limit(limits=1):
            yield
    finally:
        if torch is not None and before is not None:
            torch.set_num_threads(before)


def run_task(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Run one task's episodes (on a worker) and return their rows as columns.

    BLAS runs on one thread meanwhile (:func:`one_blas_thread`).

    Returns:
        ``{"stem": ..., "episodes": [...], "tables": {name: {column: list}}}``.

    Raises:
        SweepError: the worker runs another swarmsearch version than the driver.
    """
    if payload["version"] != __version__:
        raise SweepError(
            f"worker runs swarmsearch {__version__}, the driver {payload['version']}: "
            "install the same version on every worker"
        )
    with one_blas_thread():
        if "warm" in payload:
            return _run_warm(payload)
        return _run_task(payload)


def resolve_task_planner(payload: Mapping[str, Any]) -> str:
    """Resolve a task's planner in this process, as the driver did; refuse another version.

    Raises:
        SweepError: the planner cannot be loaded here, resolves to another name, or this
            worker has another version of its plugin than the driver.
    """
    from ..config import ScenarioError
    from ..planners import origin, resolve
    from .spec import Cell, describe_plugin

    want = payload["planner"]
    ref = payload.get("planner_spec") or want
    try:
        name = resolve(ref)
    except ScenarioError as exc:
        raise SweepError(f"planner {want!r} cannot be loaded on this worker: {exc}") from None
    if name != want:
        raise SweepError(f"planner spec {ref!r} names {name!r} on this worker, {want!r} on the "
                         "driver")
    here = origin(name).to_json()
    stored = payload.get("plugin")
    if (Cell("", "", 1, {}, plugin=here).identity if here else {}) != (
            Cell("", "", 1, {}, plugin=stored).identity if stored else {}):
        raise SweepError(f"planner {name!r}: this worker has {describe_plugin(here)}, the "
                         f"driver {describe_plugin(stored)}: install the same on every worker")
    return name


def _run_task(payload: Mapping[str, Any]) -> dict[str, Any]:
    sc = scenario_from_dict(payload["scenario"], source=payload["scenario_name"])
    planner = resolve_task_planner(payload)
    parts: dict[str, list[dict[str, list[Any]]]] = {name: [] for name in SCHEMAS}
    for e in payload["episodes"]:
        try:
            res = run_episode(sc, planner, seed=int(payload["seed"]), episode=int(e),
                              record=False)
        except PlanningError as exc:
            raise PlanningError(f"{exc} (scenario {payload['scenario_name']}, episode {e}, "
                                f"root seed {payload['seed']})") from None
        rows = episode_rows(res, payload["scenario_name"])
        for name in SCHEMAS:
            parts[name].append(rows[name])
    tables = {}
    for name, schema in SCHEMAS.items():
        cols: dict[str, list[Any]] = {c: [] for c in schema.names}
        for p in parts[name]:
            for c in schema.names:
                cols[c].extend(p[c])
        tables[name] = cols
    return {"stem": payload["stem"], "episodes": list(payload["episodes"]), "tables": tables}


def result_tables(result: Mapping[str, Any]) -> dict[str, pa.Table]:
    """A task result's columns as Arrow tables of the store's schemas."""
    return {
        name: merge_columns([result["tables"][name]], schema) for name, schema in SCHEMAS.items()
    }


def _worker_version() -> str:
    return __version__


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the driver, which stops the sweep and keeps what is done."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ---------------------------------------------------------------------- backends
class InlineBackend:
    """Runs the tasks one after another in the driver's process."""

    name = "inline"
    slots = 1

    def __enter__(self) -> InlineBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, payloads: Sequence[Mapping[str, Any]]) -> Iterator[dict[str, Any]]:
        for p in payloads:
            try:
                yield run_task(p)
            except (SweepError, PlanningError):
                raise
            except Exception as exc:
                raise SweepError(f"task {p['stem']} failed: {type(exc).__name__}: {exc}") from exc


class ProcessPoolBackend:
    """A local pool of ``workers`` spawned processes, rebuilt if a worker dies."""

    name = "process pool"

    def __init__(self, workers: int):
        self.slots = max(1, int(workers))
        self.restarts = 0

    def __enter__(self) -> ProcessPoolBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, payloads: Sequence[Mapping[str, Any]]) -> Iterator[dict[str, Any]]:
        pending = {p["stem"]: p for p in payloads}
        attempts = dict.fromkeys(pending, 0)
        ctx = mp.get_context("spawn")
        while pending:
            ex = ProcessPoolExecutor(max_workers=min(self.slots, len(pending)), mp_context=ctx,
                                     initializer=_ignore_sigint)
            try:
                futs = {ex.submit(run_task, p): stem for stem, p in pending.items()}
                waiting = set(futs)
                broken = False
                in_flight: set[str] = set()
                while waiting and not broken:
                    # the tasks a dying worker may have been running: those handed to workers
                    in_flight = {futs[f] for f in waiting if f.running()}
                    finished, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        stem = futs[fut]
                        try:
                            res = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            continue
                        except (SweepError, PlanningError):
                            raise
                        except Exception as exc:
                            raise SweepError(
                                f"task {stem} failed: {type(exc).__name__}: {exc}"
                            ) from exc
                        if stem in pending:
                            del pending[stem]
                            yield res
                if broken:
                    for fut in waiting:  # results that arrived before the pool broke
                        if fut.done() and not fut.cancelled() and fut.exception() is None:
                            stem = futs[fut]
                            if stem in pending:
                                del pending[stem]
                                yield fut.result()
                    for stem in [t for t in pending if "warm" in pending[t]]:
                        del pending[stem]  # warm_payloads': only a head start, not run again
                    if not pending:
                        break
                    self.restarts += 1
                    suspects = [t for t in pending if t in in_flight] or list(pending)
                    for stem in suspects:
                        attempts[stem] += 1
                    worst = max(suspects, key=lambda s: attempts[s])
                    if attempts[worst] >= MAX_ATTEMPTS:
                        raise SweepError(
                            f"a worker died {attempts[worst]} times while task {worst} was "
                            "pending; giving up (out of memory?)"
                        )
            finally:
                ex.shutdown(wait=False, cancel_futures=True)


class DaskBackend:
    """An existing ``dask.distributed`` cluster at ``address`` (``tcp://host:port``)."""

    name = "dask"

    def __init__(self, address: str, connect_timeout: float = 20.0, wait_workers: float = 60.0):
        self.address = address
        self.connect_timeout = connect_timeout
        self.wait_workers = wait_workers
        self.client: Any = None
        self.slots = 1

    def __enter__(self) -> DaskBackend:
        try:
            from distributed import Client
        except ImportError as exc:
            raise SweepError(
                "--scheduler needs dask.distributed: pip install 'swarmsearch[dask]'"
            ) from exc
        self.client = Client(
            self.address, timeout=self.connect_timeout, set_as_default=False
        )
        try:
            self.client.wait_for_workers(1, timeout=self.wait_workers)
        except Exception as exc:  # distributed raises its own TimeoutError
            self.client.close()
            raise SweepError(
                f"no Dask worker joined {self.address} within {self.wait_workers:g} s"
            ) from exc
        versions = self.client.run(_worker_version)
        bad = {w: v for w, v in versions.items() if v != __version__}
        if bad:
            self.client.close()
            w, v = next(iter(bad.items()))
            raise SweepError(
                f"Dask worker {w} runs swarmsearch {v}, the driver {__version__}: "
                "install the same version on every worker"
            )
        self.slots = max(1, sum(self.client.nthreads().values()))
        return self

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def run(self, payloads: Sequence[Mapping[str, Any]]) -> Iterator[dict[str, Any]]:
        from distributed import as_completed

        if not payloads:
            return
        futs = self.client.map(run_task, list(payloads), pure=False)
        stems = {f.key: p["stem"] for f, p in zip(futs, payloads, strict=True)}
        seen: set[str] = set()
        try:
            for fut in as_completed(futs, loop=self.client.loop):
                try:
                    res = fut.result()
                except (SweepError, PlanningError):
                    raise
                except Exception as exc:
                    raise SweepError(
                        f"task {stems[fut.key]} failed: {type(exc).__name__}: {exc}"
                    ) from exc
                fut.release()
                if res["stem"] not in seen:
                    seen.add(res["stem"])
                    yield res
        finally:
            for f in futs:
                f.cancel()


def make_backend(workers: int | None = None, scheduler: str | None = None):
    """The backend for ``--workers`` / ``--scheduler`` (default: one process per core)."""
    if scheduler:
        return DaskBackend(scheduler)
    n = workers if workers is not None else default_workers()
    return InlineBackend() if n <= 1 else ProcessPoolBackend(n)


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


# ---------------------------------------------------------------------- the sweep
@dataclass
class SweepOutcome:
    """What one call of :func:`run_sweep` did."""

    computed: int
    already: int
    tasks: int
    task_size: int
    backend: str


def run_sweep(
    store: Store,
    backend: Any,
    task_size: int | None = None,
    on_start: Callable[[int, int], None] | None = None,
    on_task: Callable[[int], None] | None = None,
    warm: bool = True,
) -> SweepOutcome:
    """Compute every episode the store is missing and commit it, task by task.

    Args:
        store: opened with :func:`~swarmsearch.experiments.store.open_for_sweep` (locked).
        backend: an entered backend (``with make_backend(...) as backend``): it has ``slots``
            and ``run``.
        task_size: episodes per task; default :func:`auto_task_size`.
        on_start: called with (episodes to compute, episodes already stored).
        on_task: called with the number of episodes of each committed task (progress bars).
        warm: on a backend of more than one slot, run :func:`warm_payloads` first (the
            workers of one machine share its numba cache; a worker of another machine gains
            less and loses only milliseconds).
    """
    status = store.status()
    todo = {k: v for k, v in status.missing.items() if v}
    n_todo = sum(len(v) for v in todo.values())
    size = task_size or auto_task_size(n_todo, backend.slots)
    tasks = plan_tasks(todo, size)
    if on_start is not None:
        on_start(n_todo, status.n_done)
    payloads = [task_payload(store.spec, t) for t in tasks]
    if warm and backend.slots > 1:  # compile-only tasks first; their results are not committed
        payloads = [*warm_payloads(payloads), *payloads]
    by_stem = {t.stem: t for t in tasks}
    done = 0
    for res in backend.run(payloads):
        if res.get("warm"):
            continue
        task = by_stem[res["stem"]]
        store.commit(task.stem, result_tables(res))
        done += len(task.episodes)
        if on_task is not None:
            on_task(len(task.episodes))
    return SweepOutcome(done, status.n_done, len(tasks), size, backend.name)


def execute_sweep(
    spec: SweepSpec,
    store_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    task_size: int | None = None,
    new: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run a sweep end to end: connect the backend, open the store, compute what is missing.

    A store of the same sweep is resumed (only missing episodes are computed); damaged tasks
    are deleted and recomputed (reported through ``log``).

    Args:
        spec: what to compute.
        store_dir: the store directory (created if needed).
        workers: local worker processes (default: one per core; 1 runs in this process).
        scheduler: the address of an existing Dask cluster instead of local workers.
        task_size: episodes per task; default :func:`auto_task_size`.
        new: discard the results of a different sweep in ``store_dir``.
        progress: show a progress bar (tqdm) on stderr.
        log: called with messages for the user (the repair of damaged tasks).

    Raises:
        BackendError: the scheduler cannot be reached, or no worker joined it.
        StoreError: the store refuses this configuration (another sweep, in use, foreign).
        SweepError: a task failed; finished episodes stay in the store.
        SweepInterrupted: Ctrl-C; finished episodes stay in the store.
    """
    backend = make_backend(workers, scheduler)
    bar: Any = None
    try:
        try:
            be = backend.__enter__()
        except BackendError:
            raise
        except SweepError as exc:
            raise BackendError(str(exc)) from None
        except (OSError, TimeoutError) as exc:
            raise BackendError(f"cannot reach {scheduler!r}: {exc}") from None
        with open_for_sweep(store_dir, spec, new=new) as store:
            if store.repaired and log is not None:
                stems = sorted({d.stem for d in store.repaired})
                log(f"repair: {len(stems)} damaged task(s) deleted, their episodes are "
                    "recomputed:\n" + "\n".join(f"  {d.path}: {d.reason}"
                                                 for d in store.repaired[:10]))

            def start(todo: int, already: int) -> None:
                nonlocal bar
                if progress and todo:
                    from tqdm import tqdm

                    bar = tqdm(total=todo, unit="ep", desc="episodes", file=sys.stderr,
                               dynamic_ncols=True, smoothing=0.1)

            def task(n: int) -> None:
                if bar is not None:
                    bar.update(n)

            try:
                return run_sweep(store, be, task_size, on_start=start, on_task=task)
            except KeyboardInterrupt:
                if bar is not None:
                    bar.close()
                    bar = None
                raise SweepInterrupted(store.status().n_done, store_dir) from None
    finally:
        if bar is not None:
            bar.close()
        backend.__exit__(None, None, None)
