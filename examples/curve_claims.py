"""A planner's claim over the whole discovery curve, from a store: paired differences against
each rival at several steps and over the area under the curve, under both counts.

    swarmsearch sweep paper-s2 -p lookahead,abc,beam,pso,ri-mac,mac --runs 150 --seed 11 \
        --store runs/s2-seed11
    python examples/curve_claims.py runs/s2-seed11 --scenario paper-s2 --planner lookahead \
        --steps 40,80,120,180 --auc-to 180

For every rival R in the store and each count (declared, first detected), it prints the mean of
the planner and of R and the paired difference planner - R with its 95 % Student-t CI, over the
episodes both flew (common random numbers), at each step and for the area under the curve to
``--auc-to`` (the count summed over steps 1..T, shown divided by T: the mean count over those
steps).  Bounds (planners that see the truth) are shown as rows of their own, never as rivals.
Add ``--csv FILE`` for the table.
"""

from __future__ import annotations

import argparse

import pandas as pd

from swarmsearch.experiments import open_store
from swarmsearch.experiments.stats import area_under_curve, planner_difference
from swarmsearch.planners import get_planner_class

COUNTS = {"declared": "found", "detected": "detected"}


def claims(steps: pd.DataFrame, scenario: str, planner: str, rivals: list[str],
           at: list[int], auc_to: int) -> pd.DataFrame:
    rows = []
    for count, col in COUNTS.items():
        auc = area_under_curve(steps[steps["scenario"] == scenario], col, auc_to)
        auc["auc"] = auc["area"] / auc_to
        for r in rivals:
            for s in at:
                d = planner_difference(steps[steps["step"] == s], scenario, planner, r, col)
                rows.append({"count": count, "rival": r, "at": f"step {s}", **d})
            d = planner_difference(auc, scenario, planner, r, "auc")
            rows.append({"count": count, "rival": r, "at": f"AUC 1..{auc_to} / {auc_to}", **d})
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("store")
    ap.add_argument("--scenario", default="paper-s2")
    ap.add_argument("--planner", default="lookahead")
    ap.add_argument("--steps", default="40,80,120,180")
    ap.add_argument("--auc-to", type=int, default=180)
    ap.add_argument("--csv")
    a = ap.parse_args()
    st = open_store(a.store)
    steps = st.read_steps()
    names = sorted(set(steps[steps["scenario"] == a.scenario]["planner"]))
    bounds = [p for p in names if get_planner_class(p).needs_truth]
    rivals = [p for p in names if p != a.planner and p not in bounds]
    at = [int(s) for s in a.steps.split(",")]
    if a.planner not in names:
        raise SystemExit(f"--planner {a.planner!r}: not in the store's {a.scenario} cells "
                         f"({', '.join(names) or 'none'})")
    try:
        df = claims(steps, a.scenario, a.planner, rivals, at, a.auc_to)
    except ValueError as exc:
        raise SystemExit(f"--auc-to {a.auc_to}: {exc}") from None
    seed = st.run.get("seed", "?")
    print(f"{a.scenario}, root seed {seed}: {a.planner} minus each rival (paired, 95 % CI)")
    if not rivals:
        print("  (no rivals in the store: only bounds)")
    for count, g in (df.groupby("count", sort=False) if rivals else ()):
        print(f"\n{count}")
        for r in rivals:
            h = g[g.rival == r]
            cells = [f"{x['at']}: {x.mean_a:.2f} vs {x.mean_b:.2f}, {x['diff']:+.2f} "
                     f"[{x.ci_low:+.2f}, {x.ci_high:+.2f}]" for _, x in h.iterrows()]
            print(f"  vs {r} (n={int(h.n.min())}): " + "; ".join(cells))
    for b in bounds:
        for count, col in COUNTS.items():
            g = steps[(steps.scenario == a.scenario) & (steps.planner == b)]
            means = [f"{s}: {g[g.step == s][col].mean():.2f}" for s in at]
            print(f"bound {b}, {count}: " + ", ".join(means))
    if a.csv:
        df.to_csv(a.csv, index=False)


if __name__ == "__main__":
    main()
