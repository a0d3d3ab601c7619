"""``swarmsearch bench --optimality``: how close each optimiser gets to the best plan.

One UAV on static maps of 40 x 40 cells of 0.5 km, one decision of H = 19 moves, the
pure-detection utility (omega2 = omega3 = omega4 = 0, terminal_share = 0, rule_terms = "none",
revenue = "detection": the expected revenue of the plan's looks, revisits discounted), for two
turn sets: 45° / 3 turns (the paper's) and 180° / 9 turns (all 8 headings).  Each planner plans
with ``budget`` evaluations (default 10^4) from a few seeds; its utility is reported as a
fraction of the reference, the best plan ``beam`` finds at a large width (``ref_budget``
evaluations).  A second table checks the reference itself: beam against the exhaustive search
(beam at width K^(H-1)) on a shorter horizon.

The maps (:func:`optimality_maps`): ``two-gaussian`` (two blobs of different size and height),
``cluster`` (a tight cluster of the mass inside a broad prior, where greedy used to beat the
swarms) and ``uniform`` (a nearly flat map with small seeded noise).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .api import plan, plan_arguments

PURE_DETECTION: dict[str, Any] = {
    "omega2": 0.0,
    "omega3": 0.0,
    "omega4": 0.0,
    "terminal_share": 0.0,
    "rule_terms": "none",
    "revenue": "detection",
}
TURN_SETS: tuple[tuple[float, int], ...] = ((45.0, 3), (180.0, 9))
CONTESTANTS: tuple[str, ...] = ("ri-mac", "mac", "abc", "pso", "greedy", "beam")
CELL_KM = 0.5


def _gauss(x: np.ndarray, y: np.ndarray, cx: float, cy: float, sd: float) -> np.ndarray:
    return np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2.0 * sd * sd))


def optimality_maps(n: int = 40) -> dict[str, tuple[np.ndarray, tuple[float, float], float]]:
    """name -> (prob map [n, n], UAV start km, heading deg).  Deterministic."""
    c = (np.arange(n) + 0.5) * CELL_KM
    x, y = np.meshgrid(c, c, indexing="ij")
    two = 0.3 * _gauss(x, y, 6.0, 14.0, 1.5) + 0.2 * _gauss(x, y, 14.0, 7.0, 2.0)
    broad = 0.03 * _gauss(x, y, 10.0, 10.0, 5.0)
    cluster = broad + 0.35 * _gauss(x, y, 14.5, 13.0, 0.6)
    rng = np.random.default_rng(8)
    flat = 0.05 + 0.01 * rng.random((n, n))
    return {
        "two-gaussian": (np.clip(two, 0, 1), (10.0, 10.0), 90.0),
        "cluster": (np.clip(cluster, 0, 1), (5.0, 5.0), 0.0),
        "uniform": (flat, (10.0, 10.0), 90.0),
    }


def plan_utility(
    name: str,
    prob: np.ndarray,
    start: tuple[float, float],
    heading: float,
    turn: tuple[float, int],
    horizon: int,
    budget: int,
    seed: int = 0,
    params: dict[str, Any] | None = None,
) -> tuple[float, int, float]:
    """(utility of the returned plan, evaluations, seconds) of one single-UAV decision.

    ``greedy`` plans one step at a time: its plan is its H successive decisions, scored by
    :func:`score_plan`.
    """
    t0 = time.perf_counter()
    kw: dict[str, Any] = dict(
        planner=name,
        cell_km=CELL_KM,
        margin_km=1.0,  # score_plan's model (build_model's default margin)
        max_turn_deg=turn[0],
        turn_choices=turn[1],
        horizon=horizon,
        budget=budget,
        utility=PURE_DETECTION,
        params=params,
    )
    if "seed" in plan_arguments(name, params):  # beam is deterministic and refuses a seed
        kw["seed"] = seed
    res = plan(prob, [list(start)], [heading], **kw)
    if name == "greedy":
        acts = [int(res.actions[0])]
        for _ in range(horizon - 1):
            res = plan(prob, res.next_xy, np.degrees(res.next_heading_rad), previous=res)
            acts.append(int(res.actions[0]))
        dt = time.perf_counter() - t0
        return score_plan(prob, start, heading, turn, horizon, np.array([acts])), 0, dt
    dt = time.perf_counter() - t0
    assert res.utility is not None
    return float(res.utility), int(res.evaluations), dt


def score_plan(prob, start, heading, turn, horizon, acts) -> float:
    """The pure-detection utility of a given single-UAV plan [1, H] (or [1] padded straight)."""
    from .api import build_model, build_observation
    from .config import UtilitySpec
    from .core.paths import decode_np
    from .core.utility import build_context, utility_batch_np

    model = build_model(
        prob.shape[0],
        prob.shape[1],
        1,
        cell_km=CELL_KM,
        max_turn_deg=turn[0],
        turn_choices=turn[1],
        pd=(0.89, 0.89),
        pf=(0.05, 0.05),
        carries=np.array([[True, False]]),
    )
    p2 = np.stack([prob, np.zeros_like(prob)])
    obs = build_observation(model, p2, np.array([start]), np.radians([heading]))
    ctx = build_context(model, obs, UtilitySpec(**PURE_DETECTION), horizon)
    a = np.full((1, horizon), model.straight_action, dtype=np.int64)
    acts = np.asarray(acts).reshape(1, -1)[:, :horizon]
    a[:, : acts.shape[1]] = acts
    ra, pos, hid = decode_np(ctx, 0, a)
    j, _ = utility_batch_np(
        ctx, 0, pos, hid, ra, np.zeros(ctx.nx * ctx.ny, np.int64), pos, np.zeros(1, bool)
    )
    return float(j[0])


def run_optimality(
    planners: Sequence[str] = CONTESTANTS,
    budget: int = 10_000,
    ref_budget: int = 1_000_000,
    horizon: int = 19,
    seeds: int = 3,
    exact_horizons: tuple[int, ...] = (10, 6),
    maps: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The two tables: ``rows`` (planner x map x turn set: mean, min fraction of the reference
    over the seeds) and ``exact`` (beam at ``budget`` vs the exhaustive search, on the horizon
    ``exact_horizons`` gives per turn set, at most ``horizon``).

    The reference of a map and turn set is the better of beam at ``ref_budget`` and at
    ``budget`` (a beam search is not monotone in its width: a wider beam can prune a prefix a
    narrower one kept).
    """
    rows: list[dict[str, Any]] = []
    exact: list[dict[str, Any]] = []
    for mname, (prob, start, hd) in optimality_maps().items():
        if maps is not None and mname not in maps:
            continue
        for turn, exact_h in zip(TURN_SETS, exact_horizons, strict=True):
            exact_horizon = min(exact_h, horizon)
            ref, _, ref_s = plan_utility("beam", prob, start, hd, turn, horizon, ref_budget)
            ref = max(ref, plan_utility("beam", prob, start, hd, turn, horizon, budget)[0])
            for name in planners:
                fr, ev, secs = [], [], []
                for s in range(seeds if name not in ("beam", "greedy") else 1):
                    u, e, dt = plan_utility(name, prob, start, hd, turn, horizon, budget, seed=s)
                    fr.append(u / ref if ref > 0 else float("nan"))
                    ev.append(e)
                    secs.append(dt)
                rows.append(
                    {
                        "map": mname,
                        "turns": f"{turn[0]:g}/{turn[1]}",
                        "planner": name,
                        "fraction_mean": round(float(np.mean(fr)), 4),
                        "fraction_min": round(float(np.min(fr)), 4),
                        "evaluations": int(np.max(ev)),
                        "seconds": round(float(np.median(secs)), 3),
                        "reference": round(ref, 6),
                        "reference_seconds": round(ref_s, 2),
                    }
                )
            k = turn[1]
            full = 2 + sum(k * min(k**ln, k ** (exact_horizon - 1)) for ln in range(exact_horizon))
            opt, _, _ = plan_utility("beam", prob, start, hd, turn, exact_horizon, full)
            small, _, _ = plan_utility("beam", prob, start, hd, turn, exact_horizon, budget)
            exact.append(
                {
                    "map": mname,
                    "turns": f"{turn[0]:g}/{turn[1]}",
                    "horizon": exact_horizon,
                    "exhaustive": round(opt, 6),
                    "exhaustive_evaluations": full,
                    "beam_at_budget": round(small / opt, 4) if opt > 0 else None,
                }
            )
    return {
        "budget": budget,
        "ref_budget": ref_budget,
        "horizon": horizon,
        "seeds": seeds,
        "rows": rows,
        "exact": exact,
    }


def format_optimality(rep: dict[str, Any]) -> str:
    """Human-readable tables of :func:`run_optimality`."""
    lines = [
        f"fraction of the beam reference ({rep['ref_budget']} evaluations), H = {rep['horizon']},"
        f" {rep['budget']} evaluations, mean (min) over {rep['seeds']} seeds",
    ]
    maps = list(dict.fromkeys((r["map"], r["turns"]) for r in rep["rows"]))
    names = list(dict.fromkeys(r["planner"] for r in rep["rows"]))
    lines.append(f"{'planner':8s} " + " ".join(f"{m[:12] + ' ' + t:>20s}" for m, t in maps))
    for n in names:
        cells = []
        for m, t in maps:
            r = next(
                x for x in rep["rows"] if x["planner"] == n and (x["map"], x["turns"]) == (m, t)
            )
            cells.append(f"{r['fraction_mean']:.3f} ({r['fraction_min']:.3f})")
        lines.append(f"{n:8s} " + " ".join(f"{c:>20s}" for c in cells))
    lines.append("")
    lines.append("beam at the budget / exhaustive optimum (shorter horizon):")
    for e in rep["exact"]:
        lines.append(
            f"  {e['map']:13s} {e['turns']:6s} H={e['horizon']}: {e['beam_at_budget']:.4f} "
            f"(exhaustive {e['exhaustive']:.5f}, {e['exhaustive_evaluations']} evaluations)"
        )
    return "\n".join(lines)
