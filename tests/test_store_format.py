"""A store written before the `detected` columns (format version 1) is refused clearly."""

from __future__ import annotations

import json

from click.testing import CliRunner

from swarmsearch.cli import main
from swarmsearch.experiments import open_store
from swarmsearch.experiments.spec import FORMAT_VERSION


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_old_format_store_is_refused_naming_the_version(tmp_path):
    store = tmp_path / "s"
    base = ["sweep", "paper-s1", "--planners", "random", "--runs", "1", "--steps", "5",
            "--store", store, "--workers", "1", "-q"]
    assert invoke(*base).exit_code == 0
    st = open_store(store)
    assert {"detected", "found"} <= set(st.read_steps().columns)
    assert "first_detected_step" in st.read_episodes().columns
    run = json.loads((store / "run.json").read_text())
    assert run["format_version"] == FORMAT_VERSION == 3
    run["format_version"], run["config_hash"] = 1, "0" * 64  # what version 1 wrote
    (store / "run.json").write_text(json.dumps(run))
    r = invoke(*base)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "store format version 1 is not 3" in r.output and "--new" in r.output
    r = invoke("report", store, "--out", tmp_path / "out", "--no-examples")
    assert r.exit_code == 2 and "store format version 1 is not 3" in r.output
    assert invoke(*base, "--new").exit_code == 0
    assert open_store(store).status().complete
