"""``swarmsearch bench``: how fast the planners are, on this machine.

For each planner: the median and 90th-percentile wall time of a planning decision for the
4 UAVs of ``paper-s2`` on its 40 x 40 grid at the scenario's default budget; the time per
candidate-path step (decision time / (evaluations x H)); and the speed-up of the compiled kernels
over the NumPy reference on the same decisions (same seed, so the same observations and the same
random numbers).  ``episode_s`` is the wall time of a whole 200-step episode (simulator included).

Numba compiles each kernel once per machine (cached on disk); a warm-up episode before timing
keeps that out of the figures.

The simulator (:func:`bench_simulator`): CPU time of ``Simulator.step`` (record off, random
actions drawn beforehand, infeasible ones repaired by the step), the compiled step against the
NumPy reference on the same episodes; the PettingZoo and Gymnasium environments' step rates
(:func:`bench_env`); the cost per step as the grid grows from 40² to 320² cells and the fleet
from 1 to 64 UAVs (:func:`bench_scaling`); and, on request, the cold start: a fresh process
with an empty numba cache compiling the simulator's kernels (:func:`bench_cold_start`), and the
tiny reproduction that compiles every kernel, cold and warm (:func:`bench_cold_reproduce`).
The vectorised env (:func:`bench_vector`, ``--vector``): agent-steps per second of
:class:`~swarmsearch.env.vector.VectorSearchEnv`, observations included, for the full and the
compact observation as the number of envs grows, in one process and in two.
Figures are medians of interleaved repeats (CPU time, so other work on a shared machine
disturbs them little).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .config import Scenario, load_scenario
from .core.sim import Simulator
from .planners import get_planner_class
from .runner import build_planner, run_episode

SWARM = ("ri-mac", "mac", "abc", "pso")
BENCH_DEFAULT = (*SWARM, "lookahead")
"""The planners ``swarmsearch bench`` times by default: the paper's four and ours."""


def cpu_model() -> str:
    """The processor's name (Linux /proc/cpuinfo, else the platform's)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    import numba

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "numba": numba.__version__,
    }


def bench_planner(
    name: str,
    scenario: str = "paper-s2",
    decisions: int = 60,
    reference_decisions: int = 8,
    seed: int = 0,
    episode: bool = True,
) -> dict[str, Any]:
    """Time one planner; see the module docstring for the figures."""
    sc = load_scenario(scenario)
    horizon = build_planner(sc, name, seed).plan_horizon()  # its own (lookahead) or H
    if "backend" not in get_planner_class(name).Params.model_fields:  # no NumPy twin
        reference_decisions = 0
    run_episode(sc, name, seed=seed, steps=2, record=False)  # compile / load the kernel cache
    res = run_episode(sc, name, seed=seed, steps=decisions, record=False)
    ms = np.asarray(res.plan_ms)
    steps = float(np.sum(res.evaluations)) * horizon
    out: dict[str, Any] = {
        "planner": name,
        "ms_median": round(float(np.median(ms)), 4),
        "ms_p90": round(float(np.percentile(ms, 90)), 4),
        "ns_per_path_step": round(float(ms.sum() * 1e6 / steps), 1) if steps else None,
        "speedup_vs_reference": None,
    }
    if reference_decisions > 0:
        ref = run_episode(
            sc,
            name,
            seed=seed,
            steps=reference_decisions,
            record=False,
            overrides={"backend": "numpy"},
        )
        fast = np.median(ms[:reference_decisions])
        out["speedup_vs_reference"] = round(float(np.median(ref.plan_ms) / fast), 1)
    if episode:
        t0 = time.perf_counter()
        run_episode(sc, name, seed=seed + 1, record=False)
        out["episode_s"] = round(time.perf_counter() - t0, 3)
    out["budget"] = sc.planning.budget
    out["horizon"] = horizon
    return out


# ---------------------------------------------------------------------- the simulator
def _step_cost(
    sc: Scenario, backend: str, steps: int, episode: int, acts: np.ndarray
) -> float:
    """CPU seconds per step of one episode of ``steps`` steps with the given actions."""
    sim = Simulator(sc, 0, episode, record=False, steps=steps, backend=backend)
    t0 = time.process_time()
    for a in acts:
        sim.step(a)
    return (time.process_time() - t0) / steps


def _actions(sc: Scenario, steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, sc.fleet.turn_choices, (steps, len(sc.uavs)))


def _other_shares(sc: Scenario) -> tuple[str, Scenario] | None:
    """With the ``headings`` prediction: the other number type of the heading shares than
    ``sc`` flies (unset is float32) and ``sc`` with it, which the benchmarks time beside it."""
    if sc.tpm.prediction != "headings":
        return None
    other = "float32" if sc.tpm.shares == "float64" else "float64"
    return other, sc.with_updates(**{"tpm.shares": other})


def bench_simulator(
    scenario: str | Scenario = "paper-s2", steps: int = 200, repeats: int = 9,
    reference_repeats: int = 3,
) -> dict[str, Any]:
    """``Simulator.step`` per step, compiled and NumPy reference (medians of interleaved
    repeats, each a fresh episode of ``steps`` steps with random actions); with the
    ``headings`` prediction also the compiled step with the other share type
    (``float64_shares_us_per_step`` beside the default float32, or the reverse)."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    alt = _other_shares(sc)
    sc_alt = None if alt is None else alt[1]
    acts = _actions(sc, steps, 0)
    _step_cost(sc, "numba", 2, 0, acts[:2])  # load the compiled kernels
    if sc_alt is not None:
        _step_cost(sc_alt, "numba", 2, 0, acts[:2])
    fast, ref, alt_t = [], [], []
    for r in range(max(repeats, reference_repeats)):
        if r < repeats:
            fast.append(_step_cost(sc, "numba", steps, r, acts))
            if sc_alt is not None:
                alt_t.append(_step_cost(sc_alt, "numba", steps, r, acts))
        if r < reference_repeats:
            ref.append(_step_cost(sc, "numpy", steps, r, acts))
    us = float(np.median(fast)) * 1e6
    us_ref = float(np.median(ref)) * 1e6 if ref else None
    us_alt = float(np.median(alt_t)) * 1e6 if alt_t else None
    return {
        "scenario": sc.name,
        "uavs": len(sc.uavs),
        "grid": [sc.area.nx, sc.area.ny],
        "us_per_step": round(us, 2),
        "steps_per_s": round(1e6 / us),
        "numpy_reference_us_per_step": None if us_ref is None else round(us_ref, 1),
        "speedup_vs_reference": None if us_ref is None else round(us_ref / us, 1),
        f"{alt[0] if alt else 'other'}_shares_us_per_step":
            None if us_alt is None else round(us_alt, 2),
    }


def bench_env(scenario: str = "paper-s2", episodes: int = 5) -> dict[str, Any] | None:
    """Steps per second of the PettingZoo ParallelEnv and the Gymnasium env (random actions
    drawn beforehand; the median episode of ``episodes``).  None without the ``rl`` extra."""
    try:
        from .env import SearchEnv, parallel_env
    except ImportError:
        return None
    sc = load_scenario(scenario)
    acts = _actions(sc, sc.steps, 1)
    par = parallel_env(sc)
    names = list(par.possible_agents)
    dicts = [{a: int(x) for a, x in zip(names, row, strict=True)} for row in acts]

    def par_episode(seed: int) -> float:
        par.reset(seed=seed)
        n, t0 = 0, time.process_time()
        while par.agents:
            par.step(dicts[n])
            n += 1
        return (time.process_time() - t0) / n

    gym = SearchEnv(sc)

    def gym_episode(seed: int) -> float:
        gym.reset(seed=seed)
        n, done, t0 = 0, False, time.process_time()
        while not done:
            _, _, term, trunc, _ = gym.step(acts[n])
            done = term or trunc
            n += 1
        return (time.process_time() - t0) / n

    par_episode(0)
    gym_episode(0)
    p, g = [], []
    for e in range(1, episodes + 1):
        p.append(par_episode(e))
        g.append(gym_episode(e))
    return {
        "scenario": sc.name,
        "parallel_env_steps_per_s": round(1.0 / float(np.median(p))),
        "gym_env_steps_per_s": round(1.0 / float(np.median(g))),
    }


def scaled_scenario(base: str, cells: int, uavs: int) -> Scenario:
    """``base`` on a ``cells`` × ``cells`` grid of the same cell size, with ``uavs`` UAVs in a
    row across the lower quarter heading north (the benchmark's scaling cases)."""
    sc = load_scenario(base)
    w = cells * sc.area.cell_km
    u0 = sc.uavs[0].model_dump(mode="json")
    fleet = [
        {**u0, "start_km": (w * (i + 0.5) / uavs, 0.25 * w), "heading_deg": 90.0}
        for i in range(uavs)
    ]
    return sc.with_updates(
        **{"area.width_km": w, "area.height_km": w, "area.nx": cells, "area.ny": cells,
           "uavs": fleet}
    )


def bench_scaling(
    base: str = "paper-s2",
    grids: Sequence[int] = (40, 80, 160, 320),
    uavs: Sequence[int] = (1, 4, 16, 64),
    steps: int = 40,
    repeats: int = 3,
) -> list[dict[str, Any]]:
    """µs per compiled step for every grid × fleet size (median of ``repeats`` episodes), and
    with the ``headings`` prediction also with ``tpm.shares = "float32"`` (interleaved)."""
    rows = []
    for g in grids:
        for n in uavs:
            sc = scaled_scenario(base, g, n)
            variants = [sc]
            alt = _other_shares(sc)
            if alt is not None:
                variants.append(alt[1])
            acts = _actions(sc, steps, 2)
            for v in variants:
                _step_cost(v, "numba", 1, 0, acts[:1])
            t: list[list[float]] = [[] for _ in variants]
            for r in range(repeats):
                for j, v in enumerate(variants):
                    t[j].append(_step_cost(v, "numba", steps, r, acts))
            us = float(np.median(t[0])) * 1e6
            row = {
                "grid": g,
                "uavs": n,
                "us_per_step": round(us, 1),
                "ns_per_cell": round(us * 1e3 / (2 * g * g), 3),
            }
            if alt is not None:
                row[f"{alt[0]}_shares_us_per_step"] = round(float(np.median(t[1])) * 1e6, 1)
            rows.append(row)
    return rows


_COLD = """
import time
t0 = time.perf_counter()
import numpy as np
from swarmsearch.config import load_scenario
from swarmsearch.core.sim import Simulator
t1 = time.perf_counter()
sim = Simulator(load_scenario({scenario!r}), 0, 0, record=False)
sim.step(np.full(sim.model.n_uavs, sim.model.straight_action))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def bench_cold_start(scenario: str = "paper-s2") -> dict[str, float]:
    """A fresh process with an empty numba cache: import time, and the first simulator step
    (compiling its kernels); then the same with the cache it wrote (the warm start)."""
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            res = subprocess.run(
                [sys.executable, "-c", _COLD.format(scenario=scenario)],
                env=env, capture_output=True, text=True, check=True,
            )
            imp, first = (float(x) for x in res.stdout.split())
            out[f"{label}_import_s"] = round(imp, 2)
            out[f"{label}_first_step_s"] = round(first, 2)
    return out


COLD_REPRODUCE: tuple[str, ...] = ("reproduce", "--runs", "2", "--s3-runs", "2", "--steps", "5",
                                   "--quiet")
"""The cold start's whole-package command: every planner and scenario of the reproduction (so
every kernel it compiles), almost no episodes, and its report."""


def bench_cold_reproduce() -> dict[str, float]:
    """``swarmsearch reproduce`` (:data:`COLD_REPRODUCE`) in a fresh process with an empty numba
    cache, then again on the cache it filled: the wall seconds of each, and their difference
    (what compiling costs; the warm run is mostly the report)."""
    code = "from swarmsearch.cli import main; main()"
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as work:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code, *COLD_REPRODUCE, "--out",
                            os.path.join(work, label)], env=env, capture_output=True, text=True,
                           check=True)
            out[f"{label}_reproduce_s"] = round(time.perf_counter() - t0, 1)
    out["compile_reproduce_s"] = round(out["cold_reproduce_s"] - out["warm_reproduce_s"], 1)
    return out


def run_bench(
    planners: Sequence[str] = BENCH_DEFAULT,
    scenario: str = "paper-s2",
    decisions: int = 60,
    reference_decisions: int = 8,
    seed: int = 0,
    simulator: bool = True,
    scaling: bool = True,
    cold: bool = False,
) -> dict[str, Any]:
    """The whole report: ``{"machine": {...}, "results": [one dict per planner]}`` plus, when
    asked, ``"simulator"``, ``"env"``, ``"scaling"`` and ``"cold_start"``."""
    rep: dict[str, Any] = {
        "machine": machine(),
        "results": [
            bench_planner(p, scenario, decisions, reference_decisions, seed) for p in planners
        ],
    }
    if simulator:
        rep["simulator"] = bench_simulator(scenario)
        rep["env"] = bench_env(scenario)
    if scaling:
        rep["scaling"] = bench_scaling(scenario)
    if cold:
        rep["cold_start"] = {**bench_cold_start(scenario), **bench_cold_reproduce()}
    return rep


def format_report(rep: dict[str, Any]) -> str:
    """A human-readable table of :func:`run_bench`'s report."""
    m = rep["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores; python {m['python']}, numpy {m['numpy']}, "
        f"numba {m['numba']}",
        f"{'planner':10s} {'ms median':>10s} {'ms p90':>8s} {'ns/step':>8s} {'x ref':>7s} "
        f"{'episode s':>10s}",
    ]
    for r in rep["results"]:
        sp = r.get("speedup_vs_reference")
        ns = r["ns_per_path_step"]  # None: the planner scores no paths (learned, random)
        lines.append(
            f"{r['planner']:10s} {r['ms_median']:10.3f} {r['ms_p90']:8.3f} "
            f"{(f'{ns:.1f}' if ns else '-'):>8s} {(f'{sp:.1f}' if sp else '-'):>7s} "
            f"{r.get('episode_s', float('nan')):10.3f}"
        )
    sim = rep.get("simulator")
    if sim:
        ref = sim["numpy_reference_us_per_step"]
        lines.append(
            f"Simulator.step on {sim['scenario']} ({sim['uavs']} UAVs, "
            f"{sim['grid'][0]}x{sim['grid'][1]}, record off): {sim['us_per_step']:.1f} µs "
            f"({sim['steps_per_s']} steps/s)"
            + (f"; NumPy reference {ref:.0f} µs ({sim['speedup_vs_reference']}x)" if ref else "")
            + "".join(f"; {t} shares {sim[f'{t}_shares_us_per_step']:.1f} µs"
                      for t in ("float64", "float32") if sim.get(f"{t}_shares_us_per_step"))
        )
    env = rep.get("env")
    if env:
        lines.append(
            f"PettingZoo ParallelEnv {env['parallel_env_steps_per_s']} steps/s, "
            f"Gymnasium env {env['gym_env_steps_per_s']} steps/s"
        )
    rows = rep.get("scaling")
    if rows:
        grids = sorted({r["grid"] for r in rows})
        fleets = sorted({r["uavs"] for r in rows})
        for key, title in (("us_per_step", ""),
                           ("float64_shares_us_per_step", ", float64 shares"),
                           ("float32_shares_us_per_step", ", float32 shares")):
            cell = {(r["grid"], r["uavs"]): r.get(key) for r in rows}
            if any(v is None for v in cell.values()):
                continue
            lines.append(f"µs per step{title}: grid (rows) × UAVs (columns)")
            lines.append(f"{'grid':>6s}" + "".join(f"{n:>9d}" for n in fleets))
            for g in grids:
                lines.append(f"{g:>4d}²" + " " + "".join(f"{cell[(g, n)]:9.1f}" for n in fleets))
    cold = rep.get("cold_start")
    if cold:
        lines.append(
            f"cold start (empty numba cache): import {cold['cold_import_s']:.1f} s, first step "
            f"{cold['cold_first_step_s']:.1f} s; warm: {cold['warm_import_s']:.1f} s, "
            f"{cold['warm_first_step_s']:.2f} s"
        )
        if "cold_reproduce_s" in cold:
            lines.append(
                f"cold reproduction (`swarmsearch {' '.join(COLD_REPRODUCE)}`, empty numba "
                f"cache): {cold['cold_reproduce_s']:.1f} s; warm: {cold['warm_reproduce_s']:.1f}"
                f" s (compiling {cold['compile_reproduce_s']:.1f} s)"
            )
    return "\n".join(lines)


# ---------------------------------------------------------------------- own beliefs (comms)
COMMS_VARIANTS: dict[str, dict[str, Any]] = {
    "shared": {},
    "own, readings, ∞": {"comms.belief": "own", "comms.range_km": "inf"},
    "own, readings, 2 km": {"comms.belief": "own", "comms.range_km": 2.0},
    "own, consensus, 2 km": {"comms.belief": "own", "comms.range_km": 2.0,
                             "comms.fusion": "consensus"},
}
"""The fleet's beliefs ``swarmsearch bench --comms`` times (docs/performance.md)."""


def bench_comms(
    scenario: str = "paper-s2",
    steps: int = 200,
    repeats: int = 7,
    scaling_grid: int = 160,
    scaling_uavs: Sequence[int] = (1, 4, 16, 64),
    scaling_steps: int = 40,
) -> dict[str, Any]:
    """``Simulator.step`` under own beliefs against the shared map (docs/model.md,
    "Communication"): µs per compiled step of each :data:`COMMS_VARIANTS` entry on
    ``scenario`` (medians of interleaved repeats, random actions drawn beforehand, the same for
    every variant) with the ratio to the shared step, the memory of one UAV's belief, and the
    scaling in the fleet on a ``scaling_grid``² grid (shared and own-readings-∞)."""
    base = load_scenario(scenario)
    scs = {k: base.with_updates(**v) if v else base for k, v in COMMS_VARIANTS.items()}
    acts = _actions(base, steps, 0)
    for sc in scs.values():
        _step_cost(sc, "numba", 2, 0, acts[:2])
    t: dict[str, list[float]] = {k: [] for k in scs}
    for r in range(repeats):
        for k, sc in scs.items():
            t[k].append(_step_cost(sc, "numba", steps, r, acts))
    us = {k: float(np.median(v)) * 1e6 for k, v in t.items()}
    own_sc = scs["own, readings, ∞"]
    sim = Simulator(own_sc, 0, 0, record=False, steps=2)
    assert sim.own is not None
    rows = []
    for n in scaling_uavs:
        sc = scaled_scenario(scenario, scaling_grid, n)
        own = sc.with_updates(**COMMS_VARIANTS["own, readings, ∞"])
        a = _actions(sc, scaling_steps, 2)
        row: dict[str, Any] = {"grid": scaling_grid, "uavs": n}
        for label, s in (("shared", sc), ("own", own)):
            _step_cost(s, "numba", 1, 0, a[:1])
            row[f"{label}_us_per_step"] = round(float(np.median(
                [_step_cost(s, "numba", scaling_steps, r, a) for r in range(3)])) * 1e6, 1)
        row["ratio"] = round(row["own_us_per_step"] / row["shared_us_per_step"], 2)
        big = Simulator(own, 0, 0, record=False, steps=2)
        assert big.own is not None
        row["map_bytes_per_uav"] = big.own.map_bytes()
        rows.append(row)
    return {
        "scenario": base.name,
        "uavs": len(base.uavs),
        "us_per_step": {k: round(v, 1) for k, v in us.items()},
        "ratio_to_shared": {k: round(v / us["shared"], 2) for k, v in us.items()},
        "map_bytes_per_uav": sim.own.map_bytes(),
        "scaling": rows,
    }


def format_comms(rep: dict[str, Any]) -> str:
    """A human-readable table of :func:`bench_comms`."""
    lines = [f"Simulator.step under own beliefs on {rep['scenario']} ({rep['uavs']} UAVs, record "
             f"off; one UAV's belief {rep['map_bytes_per_uav'] / 1024:.0f} KiB):"]
    for k, v in rep["us_per_step"].items():
        lines.append(f"  {k:24s} {v:9.1f} µs  ({rep['ratio_to_shared'][k]:.2f}x shared)")
    lines.append(f"{'UAVs':>6s} {'shared µs':>10s} {'own µs':>10s} {'ratio':>6s} "
                 f"{'KiB per UAV':>12s}  ({rep['scaling'][0]['grid']}² grid)")
    for r in rep["scaling"]:
        lines.append(f"{r['uavs']:6d} {r['shared_us_per_step']:10.1f} {r['own_us_per_step']:10.1f}"
                     f" {r['ratio']:6.2f} {r['map_bytes_per_uav'] / 1024:12.0f}")
    return "\n".join(lines)


# ---------------------------------------------------------------------- the vectorised env
VECTOR_VARIANTS: dict[str, dict[str, Any]] = {
    "full float32": {"observation": "full"},
    "window float32": {"observation": "window"},
    "window uint8": {"observation": "window", "dtype": "uint8"},
}
"""The observations ``swarmsearch bench --vector`` times (the window is 11 x 11)."""


def _vector_run(sc: Scenario, n_envs: int, workers: int, calls: int, inner: int,
                opts: dict[str, Any]) -> tuple[float, float, float]:
    """Wall seconds of ``calls`` steps from just after a reset (every env's episode ends and
    restarts once inside them when ``calls`` > the episode), the wall seconds of the first
    ``inner`` of them (no reset), and this process's CPU seconds over all."""
    from .env.vector import VectorSearchEnv

    env = VectorSearchEnv(sc, n_envs, workers=workers, copy=False, **opts)
    try:
        acts = np.random.default_rng(3).integers(0, sc.fleet.turn_choices,
                                                 (calls + 2, n_envs, len(sc.uavs)))
        env.reset(seed=0)
        env.step(acts[0])
        env.step(acts[1])
        c0, t0 = time.process_time(), time.perf_counter()
        t_inner = t0
        for j in range(calls):
            env.step(acts[j + 2])
            if j + 1 == inner:
                t_inner = time.perf_counter()
        t1 = time.perf_counter()
        return t1 - t0, t_inner - t0, time.process_time() - c0
    finally:
        env.close()


def bench_vector(
    scenario: str = "paper-s2",
    envs: Sequence[int] = (1, 4, 16, 64),
    workers: Sequence[int] = (1, 2),
    repeats: int = 2,
) -> dict[str, Any] | None:
    """Agent-steps per second of the vectorised env (None without the ``rl`` extra).

    For each observation of :data:`VECTOR_VARIANTS`, each number of envs and of worker
    processes: the best of ``repeats`` runs of one whole episode per env (the scenario's steps
    + 1 calls after a reset and two warm-up calls, random actions drawn beforehand,
    ``copy=False``): ``agent_steps_per_s`` counts every returned agent transition over the
    wall time, the auto-reset of every env included; ``in_episode_agent_steps_per_s`` is the
    same over the first three quarters of the calls (no reset); ``us_per_agent_step`` is the
    inverse of the first.  Beside them, for where the time goes: ``Simulator.step`` alone
    (µs per step and as agent-steps per second) and a new episode's ``Simulator`` (ms)."""
    try:
        from .env.vector import VectorSearchEnv  # noqa: F401
    except ImportError:
        return None
    sc = load_scenario(scenario)
    a = len(sc.uavs)
    calls = sc.steps + 1
    inner = (3 * sc.steps) // 4
    rows = []
    for label, opts in VECTOR_VARIANTS.items():
        _vector_run(sc, 1, 1, 3, 1, opts)  # compile / load the kernels
        for n in envs:
            for w in workers:
                if w > n:
                    continue
                runs = [_vector_run(sc, n, w, calls, inner, opts) for _ in range(repeats)]
                wall, wall_in, cpu = min(runs)
                steps = n * a * calls
                rows.append({
                    "observation": label, "envs": n, "workers": w,
                    "agent_steps_per_s": round(steps / wall),
                    "in_episode_agent_steps_per_s": round(n * a * inner / wall_in),
                    "us_per_agent_step": round(wall * 1e6 / steps, 2),
                    "cpu_share_of_this_process": round(cpu / wall, 2),
                })
    sim = bench_simulator(sc, steps=sc.steps, repeats=3, reference_repeats=0)
    t0 = time.process_time()
    for e in range(10):
        Simulator(sc, 0, 1000 + e, record=False)
    new_ms = (time.process_time() - t0) / 10 * 1e3
    return {
        "scenario": sc.name,
        "uavs": a,
        "grid": [sc.area.nx, sc.area.ny],
        "episode_steps": sc.steps,
        "window": 11,
        "rows": rows,
        "simulator_step_us": sim["us_per_step"],
        "simulator_agent_steps_per_s": round(a * 1e6 / sim["us_per_step"]),
        "new_episode_ms": round(new_ms, 2),
    }


def format_vector(rep: dict[str, Any]) -> str:
    """A human-readable table of :func:`bench_vector`."""
    lines = [
        f"vectorised env on {rep['scenario']} ({rep['uavs']} UAVs, {rep['grid'][0]}x"
        f"{rep['grid'][1]}, {rep['episode_steps']}-step episodes, window {rep['window']}²): "
        "agent-steps/s (wall, auto-resets included; in-episode without them)",
        f"{'observation':16s} {'envs':>5s} {'workers':>8s} {'agent-steps/s':>14s} "
        f"{'in-episode':>11s} {'µs/agent-step':>14s}",
    ]
    for r in rep["rows"]:
        lines.append(
            f"{r['observation']:16s} {r['envs']:5d} {r['workers']:8d} "
            f"{r['agent_steps_per_s']:14d} {r['in_episode_agent_steps_per_s']:11d} "
            f"{r['us_per_agent_step']:14.2f}")
    lines.append(
        f"for comparison: Simulator.step alone {rep['simulator_step_us']:.1f} µs "
        f"({rep['simulator_agent_steps_per_s']} agent-steps/s on one core); a new episode's "
        f"Simulator {rep['new_episode_ms']:.2f} ms")
    return "\n".join(lines)
