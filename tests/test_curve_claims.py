"""examples/curve_claims.py: a planner's paired claim over the whole curve, read from a real store.

The expected numbers are computed here by hand from the store's steps table (per-episode
differences, their mean and a Student-t interval), not through the example's helpers."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats as sps

from swarmsearch.cli import main
from swarmsearch.experiments import open_store

PATH = Path(__file__).resolve().parents[1] / "examples" / "curve_claims.py"


def _module():
    spec = importlib.util.spec_from_file_location("curve_claims", PATH)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cc") / "store"
    r = CliRunner().invoke(main, ["sweep", "paper-s2", "-p", "greedy,random,oracle", "--runs", "4",
                                  "--steps", "30", "--seed", "11", "-w", "1", "-q",
                                  "--store", str(out)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return out


def test_the_printed_claims_are_the_paired_differences(store, capsys, monkeypatch):
    steps = open_store(store).read_steps()
    s = steps[steps.scenario == "paper-s2"]
    a = s[(s.planner == "greedy") & (s.step == 20)].set_index("episode")["found"]
    b = s[(s.planner == "random") & (s.step == 20)].set_index("episode")["found"]
    d = (a - b.reindex(a.index)).to_numpy(float)
    half = sps.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    monkeypatch.setattr(sys, "argv", ["curve_claims.py", str(store), "--planner", "greedy",
                                      "--steps", "10,20", "--auc-to", "30"])
    _module().main()
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.strip().startswith("vs random"))
    # the step label, the two means and the paired difference with its CI, as printed
    want = f"step 20: {a.mean():.2f} vs {b.mean():.2f}, {d.mean():+.2f}"
    assert want in line, (want, line)
    if np.isfinite(half):
        assert f"[{d.mean() - half:+.2f}, {d.mean() + half:+.2f}]" in line
    assert "AUC 1..30 / 30" in line
    assert "_AtIndexer" not in out
    # a bound is a row of its own, never a rival
    assert "vs oracle" not in out and "bound oracle, declared" in out
