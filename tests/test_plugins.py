"""Planner plugins: the registry, entry points of installed distributions, ``module:Class`` and
``path.py:Class`` specs everywhere a planner is named, their identity in the store, workers
(a local pool and Dask) resolving the same spec, and the refusals of broken plugins.

An installed plugin is simulated the way an installer leaves it: a package directory and its
``NAME-VERSION.dist-info`` (METADATA, entry_points.txt) on ``sys.path`` (PYTHONPATH) of a
subprocess, so the test process's own registry never sees it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import swarmsearch
from swarmsearch.cli import main
from swarmsearch.experiments import open_store
from swarmsearch.planners import registry

from .conftest import loopback_dask

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "examples" / "plugin"
BIN = Path(sys.executable).parent
SWEEP = ["paper-s2", "--runs", "3", "--steps", "20", "--seed", "3",
         "--set", "planners.hotspot.explore=0.25", "-q"]
"""Every sweep of a plugin here: hotspot draws from its random stream (explore)."""


def install(site: Path, dist: str, version: str, entry_points: dict[str, str],
            packages: dict[str, Path] | None = None) -> Path:
    """Lay out ``dist`` as an installed distribution in ``site``: packages copied, a dist-info
    with METADATA and the entry points of the group swarmsearch.planners."""
    site.mkdir(parents=True, exist_ok=True)
    for name, src in (packages or {}).items():
        dst = site / name
        if src.is_dir():
            shutil.copytree(src, dst, dirs_exist_ok=True)
        else:
            shutil.copy(src, dst)
    info = site / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    eps = "".join(f"{k} = {v}\n" for k, v in entry_points.items())
    (info / "entry_points.txt").write_text(f"[swarmsearch.planners]\n{eps}")
    return info


def env_with(site: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def cli(site: Path, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``swarmsearch ARGS`` in a subprocess that sees the distributions of ``site``."""
    return subprocess.run([str(BIN / "swarmsearch"), *map(str, args)], env=env_with(site),
                          cwd=cwd, capture_output=True, text=True, timeout=900)


def invoke(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def rows(store: Path) -> list[pd.DataFrame]:
    st = open_store(store)
    assert st.status().complete
    ep = st.read_episodes(timing=False)
    ep["first_found_step"] = ep["first_found_step"].map(tuple)
    return [st.read_steps(), ep]


def assert_same_rows(a: Path, b: Path) -> None:
    for x, y in zip(rows(a), rows(b), strict=True):
        pd.testing.assert_frame_equal(x, y)


@pytest.fixture(scope="module")
def hotspot_site(tmp_path_factory) -> Path:
    """The template package of examples/plugin, installed (0.1.0) in a fresh site directory."""
    site = tmp_path_factory.mktemp("site")
    install(site, "swarmsearch-hotspot", "0.1.0",
            {"hotspot": "swarmsearch_hotspot.planner:HotspotPlanner"},
            {"swarmsearch_hotspot": TEMPLATE / "src" / "swarmsearch_hotspot"})
    return site


@pytest.fixture
def clean_registry():
    """Specs resolved by a test are forgotten afterwards (the registry is per process)."""
    registry.load_builtins()
    reg, orig = dict(registry.REGISTRY), dict(registry.ORIGINS)
    files = dict(registry._STATE.files)
    yield
    registry.REGISTRY.clear()
    registry.REGISTRY.update(reg)
    registry.ORIGINS.clear()
    registry.ORIGINS.update(orig)
    registry._STATE.files.clear()
    registry._STATE.files.update(files)


@pytest.fixture
def plugins_on_path(monkeypatch, clean_registry):
    """``plugins_on_path(site)``: this process sees the distributions of ``site`` as installed
    (sys.path, which spawned pool workers inherit) and lists the entry points afresh."""
    added: list[str] = []

    def put(site: Path) -> None:
        if str(site) not in sys.path:
            monkeypatch.syspath_prepend(str(site))
            added.append(str(site))
        for name in [n for n, o in registry.ORIGINS.items() if not o.builtin]:
            registry.REGISTRY.pop(name, None)
            registry.ORIGINS.pop(name, None)
        for mod in [m for m in sys.modules if m.startswith(("swarmsearch_hotspot", "badplug"))]:
            del sys.modules[mod]
        registry._STATE.entry_points = None
        registry._STATE.loaded_plugins.clear()
        registry._STATE.errors.clear()

    yield put
    registry._STATE.entry_points = None
    registry._STATE.loaded_plugins.clear()
    registry._STATE.errors.clear()
    for mod in [m for m in sys.modules if m.startswith(("swarmsearch_hotspot", "badplug"))]:
        del sys.modules[mod]


MINE = '''
from typing import Literal

import numpy as np
from swarmsearch.planners import Decision, Planner, PlannerParams


class MineParams(PlannerParams):
    pick: Literal["random", "first"] = "random"


class Mine(Planner):
    """A feasible action per UAV: drawn from self.rng, or the lowest index."""
    name = "mine-test"
    Params = MineParams

    def _plan(self, obs):
        out = np.zeros(self.model.n_uavs, dtype=np.int64)
        for i, f in enumerate(obs.feasible):
            ok = np.flatnonzero(f)
            if ok.size:
                out[i] = ok[0] if self.params.pick == "first" else self.rng.choice(ok)
        return Decision(out)
'''


# ---------------------------------------------------------------------- the registry
def test_base_imports_no_planner_and_keeps_its_names():
    code = textwrap.dedent("""
        import sys
        import swarmsearch.planners.base as base
        import swarmsearch.planners
        loaded = [m for m in sys.modules if m.startswith("swarmsearch.planners.")]
        assert set(loaded) <= {"swarmsearch.planners.base", "swarmsearch.planners.registry"}, loaded
        from swarmsearch.planners.base import REGISTRY, get_planner_class, register
        from swarmsearch.planners import registry
        assert register is registry.register and REGISTRY is registry.REGISTRY
        assert get_planner_class("greedy").__module__ == "swarmsearch.planners.classical"
        print("ok")
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_every_module_that_registers_a_builtin_is_a_builtin_module():
    # the registry finds built-ins by module: a new @register class in one of them needs no
    # edit, a new module of planners must be listed
    pkg = ROOT / "src" / "swarmsearch"
    registering = sorted(f"swarmsearch.{p.parent.name}.{p.stem}"
                         for p in [*(pkg / "planners").glob("*.py"), *(pkg / "env").glob("*.py")]
                         if re.search(r"^@register\b", p.read_text(), re.M))
    assert registering == sorted(registry.BUILTIN_MODULES)
    names = registry.builtin_names()
    assert {"greedy", "ri-mac", "oracle", "lookahead"} <= set(names)
    assert all(registry.ORIGINS[n].builtin for n in names)


# ---------------------------------------------------------------------- specs in-process
def test_a_file_spec_runs_everywhere_a_name_does(tmp_path, clean_registry):
    f = tmp_path / "mine.py"
    f.write_text(MINE)
    spec = f"{f}:Mine"
    assert registry.resolve(spec) == "mine-test"
    where = registry.origin("mine-test")
    assert where.kind == "file" and where.spec == spec
    assert where.sha256 == __import__("hashlib").sha256(f.read_bytes()).hexdigest()
    sc = swarmsearch.load_scenario("paper-s2").with_updates(steps=12)
    a = swarmsearch.run_episode(sc, spec, seed=2)
    b = swarmsearch.run_episode(sc, "mine-test", seed=2)
    assert a.planner == "mine-test" and np.array_equal(a.sim.uav_xy, b.sim.uav_xy)
    # its [planners.<name>] table applies (resolved above, so the name is registered)
    c = swarmsearch.run_episode(sc.with_updates(**{"planners.mine-test": {"pick": "first"}}),
                                spec, seed=2)
    assert not np.array_equal(a.sim.uav_xy, c.sim.uav_xy)
    d = swarmsearch.run_episode(sc, spec, seed=3)  # it does draw from its stream
    assert not np.array_equal(a.sim.uav_xy, d.sim.uav_xy)
    # plan() on a map of one's own
    p = np.full((20, 20), 0.01)
    res = swarmsearch.plan(p, [[3.0, 3.0], [5.0, 3.0]], [90, 90], planner=spec, seed=0)
    assert res.actions.shape == (2,)


def test_plannerpolicy_takes_a_spec(tmp_path, clean_registry):
    pytest.importorskip("pettingzoo")
    import swarmsearch.env as se

    f = tmp_path / "mine.py"
    f.write_text(MINE)
    env = se.parallel_env("paper-s2", max_steps=15)
    pol = se.PlannerPolicy(f"{f}:Mine", env)
    assert pol.name == "mine-test"
    env.reset(seed=4)
    while env.agents:
        env.step(pol())
    ref = swarmsearch.run_episode(env.scenario, "mine-test", seed=4)
    assert np.allclose(env.sim.uav_xy, ref.sim.uav_xy)


@pytest.mark.parametrize("spec, message", [
    ("nowhere/mine.py:Mine", "no such file"),
    ("no_such_module_xyz:Mine", "cannot import module 'no_such_module_xyz'"),
    ("{f}:Missing", "has no attribute 'Missing'"),
    ("{f}:np", "is not a planner class"),
    ("{f}:Nameless", "has no `name`"),
    ("{f}:Greedy2", "the name 'greedy' of a built-in planner"),
    ("{f}:Lazy", "does not implement _plan"),
    ("{f}:Raises", "failed to import: ZeroDivisionError"),
    ("a b:C", "is not a module name"),
    ("mod:", "expected module:Class"),
])
def test_bad_specs_exit_2_naming_the_spec(tmp_path, clean_registry, spec, message):
    f = tmp_path / "mine.py"
    body = MINE + textwrap.dedent('''
        from swarmsearch.planners.classical import GreedyPlanner

        class Nameless(Mine):
            name = ""

        class Greedy2(GreedyPlanner):
            """inherits the built-in's name"""

        class Lazy(Planner):
            name = "lazy"
    ''')
    if "Raises" in spec:
        body += "\n1 / 0\n"
    f.write_text(body)
    spec = spec.format(f=f)
    r = invoke("run", "paper-s2", "-p", spec, "--steps", "3", "--no-trace",
               "--out", tmp_path / "out")
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output
    assert not (tmp_path / "out").exists()
    assert "greedy" in registry.planner_names()  # the built-ins are untouched


def test_a_scenario_never_imports_the_code_it_names(tmp_path):
    marker = tmp_path / "imported"
    evil = tmp_path / "evil.py"
    evil.write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    toml = invoke("show", "paper-s2").output
    for table in (f'[planners."{evil}:Evil"]', '[planners."os:System"]',
                  "[planners.no-such-planner]"):
        f = tmp_path / "s.toml"
        f.write_text(toml + f"\n{table}\nx = 1\n")
        r = invoke("validate", f)
        assert r.exit_code == 2 and "Traceback" not in r.output, r.output
        assert ("never a module or a file" in r.output) == (":" in table)
    assert not marker.exists()


# ---------------------------------------------------------------------- installed plugins
@pytest.mark.slow
def test_installed_plugin_sweeps_on_two_workers_like_one_and_reports(hotspot_site, tmp_path):
    r = cli(hotspot_site, "planners")
    assert r.returncode == 0, r.stderr
    listed = [line.split()[0] for line in r.stdout.splitlines()]
    assert listed[:len(registry.builtin_names())] == registry.builtin_names()
    assert re.search(r"^hotspot .*\(plugin: swarmsearch-hotspot 0\.1\.0\)$", r.stdout, re.M)
    one, two = tmp_path / "one", tmp_path / "two"
    for store, w in ((one, "1"), (two, "2")):
        r = cli(hotspot_site, "sweep", *SWEEP, "--planners", "hotspot,greedy", "-w", w,
                "--store", store)
        assert r.returncode == 0, r.stderr
    assert_same_rows(one, two)
    cells = {c["planner"]: c for c in json.loads((two / "run.json").read_text())["cells"]}
    assert cells["hotspot"]["spec"] == "hotspot"
    assert cells["hotspot"]["plugin"] == {"kind": "plugin", "distribution": "swarmsearch-hotspot",
                                          "version": "0.1.0"}
    assert cells["greedy"]["spec"] == "greedy" and cells["greedy"]["plugin"] is None
    # the module spec is the same planner from the same distribution: the same store, resumed
    r = cli(hotspot_site, "sweep", *SWEEP[:-1], "--planners",
            "swarmsearch_hotspot.planner:HotspotPlanner,greedy", "-w", "2", "--store", two)
    assert r.returncode == 0 and "0 episodes computed" in r.stdout, r.stdout + r.stderr
    # a file spec where the package is not installed: another identity (the file's sha256),
    # so another store, and the same episodes (the planner's stream is keyed by its name)
    f = hotspot_site / "swarmsearch_hotspot" / "planner.py"
    three = tmp_path / "three"
    r = cli(tmp_path / "empty-site", "sweep", *SWEEP, "--planners", f"{f}:HotspotPlanner,greedy",
            "-w", "2", "--store", three)
    assert r.returncode == 0, r.stderr
    assert_same_rows(one, three)
    # installed too, the same file is another class under the plugin's name: refused
    r = cli(hotspot_site, "run", "paper-s2", "-p", f"{f}:HotspotPlanner", "--steps", "2")
    assert r.returncode == 2 and "the name 'hotspot' of the installed plugin 'hotspot'" in r.stderr
    # report reads the spec from the store and reruns the plugin's episode 0
    r = cli(hotspot_site, "report", two, "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "`hotspot` (swarmsearch-hotspot 0.1.0)" in md
    assert "all reruns reproduce the stored rows exactly" in md and "Not rerun" not in md
    # without the plugin installed the report still renders, and says what it could not rerun
    r = cli(tmp_path / "empty-site", "report", two, "--out", tmp_path / "rep2")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "rep2" / "report.md").read_text()
    assert "paper-s2 × hotspot (planner not available here" in md


def test_a_changed_plugin_version_is_refused_on_resume(hotspot_site, tmp_path, monkeypatch,
                                                      plugins_on_path):
    site = tmp_path / "site"
    shutil.copytree(hotspot_site, site)
    plugins_on_path(site)
    store = tmp_path / "s"
    args = ["sweep", *SWEEP, "--planners", "hotspot,greedy", "-w", "1", "--store", store]
    r = invoke(*args)
    assert r.exit_code == 0, r.output
    before = {p: p.read_bytes() for p in store.rglob("*") if p.is_file()}
    info = next(site.glob("swarmsearch_hotspot-*.dist-info"))
    info.rename(site / "swarmsearch_hotspot-0.2.0.dist-info")
    meta = site / "swarmsearch_hotspot-0.2.0.dist-info" / "METADATA"
    meta.write_text(meta.read_text().replace("0.1.0", "0.2.0"))
    plugins_on_path(site)  # a new process would see the new version: forget what was loaded
    r = invoke(*args, "--runs", "4")
    assert r.exit_code == 2, r.output
    assert ("paper-s2 × hotspot: the plugin changed, swarmsearch-hotspot 0.1.0 -> "
            "swarmsearch-hotspot 0.2.0") in r.output
    assert "--new" in r.output and "Traceback" not in r.output
    assert {p: p.read_bytes() for p in store.rglob("*") if p.is_file()} == before


@pytest.mark.slow
def test_plugin_and_module_spec_on_a_dask_cluster(hotspot_site, tmp_path):
    ref = tmp_path / "ref"
    r = cli(hotspot_site, "sweep", *SWEEP, "--planners", "hotspot,greedy", "-w", "1",
            "--store", ref)
    assert r.returncode == 0, r.stderr
    d = tmp_path / "dask"
    d.mkdir()
    with loopback_dask(d, env_with(hotspot_site)) as address:
        for i, planners in enumerate(("hotspot,greedy",
                                      "swarmsearch_hotspot.planner:HotspotPlanner,greedy")):
            store = tmp_path / f"dask{i}"
            r = cli(hotspot_site, "sweep", *SWEEP[:-1], "--planners", planners, "--scheduler",
                    address, "--store", store)
            assert r.returncode == 0, r.stderr
            assert "dask backend" in r.stdout
            assert_same_rows(ref, store)


BAD = '''
import numpy as np
from swarmsearch.planners import Decision, Planner


class Nameless(Planner):
    def _plan(self, obs):
        return Decision(np.zeros(self.model.n_uavs, dtype=np.int64))


class Misnamed(Nameless):
    name = "other-name"


class Infeasible(Planner):
    """An infeasible action where there is one, else the first feasible."""
    name = "infeasible"

    def _plan(self, obs):
        bad = [int(np.flatnonzero(~f)[0]) if (~f).any() else 0 for f in obs.feasible]
        return Decision(np.array(bad))


class OverBudget(Planner):
    name = "overbudget"

    def _plan(self, obs):
        acts = [int(np.flatnonzero(f)[0]) if f.any() else 0 for f in obs.feasible]
        return Decision(np.array(acts), evaluations=self.planning.budget + 1)


NotAPlanner = object
'''


def test_broken_plugins_are_named_and_never_stop_the_builtins(hotspot_site, tmp_path,
                                                             plugins_on_path):
    site = tmp_path / "site"
    shutil.copytree(hotspot_site, site)
    (site / "badplug.py").write_text(BAD)
    install(site, "bad-plugins", "1.0", {
        "broken": "no_such_module_xyz:X",
        "greedy": "swarmsearch_hotspot.planner:HotspotPlanner",
        "nameless": "badplug:Nameless",
        "misnamed": "badplug:Misnamed",
        "notaplanner": "badplug:NotAPlanner",
        "infeasible": "badplug:Infeasible",
        "overbudget": "badplug:OverBudget",
    })
    plugins_on_path(site)
    r = CliRunner().invoke(main, ["planners"])
    assert r.exit_code == 0, r.output
    listed = [line.split()[0] for line in r.stdout.splitlines()]
    assert listed == registry.builtin_names() + ["hotspot", "infeasible", "overbudget"]
    for name, why in [
        ("broken", "failed to import: ModuleNotFoundError"),
        ("greedy", "clashes with the built-in planner 'greedy'"),
        ("nameless", "has no `name`"),
        ("misnamed", "names itself 'other-name'"),
        ("notaplanner", "is not a planner class"),
    ]:
        line = next((x for x in r.stderr.splitlines() if f"plugin {name!r} (bad-plugins 1.0" in x),
                    "")
        assert line.startswith("warning: ") and why in line, (name, r.stderr)
    run = ["--steps", "8", "--no-trace", "--force", "--out", tmp_path / "run"]
    for name, why in [("broken", "failed to import"), ("nameless", "has no `name`"),
                      ("overbudget", "601 utility evaluations over the budget 600")]:
        r = invoke("run", "paper-s2", "-p", name, *run)
        assert r.exit_code == 2 and why in r.output and f"{name!r}" in r.output, r.output
        assert "Traceback" not in r.output
    r = invoke("run", "paper-s2", "-p", "greedy", *run)  # the built-in, not the clash
    assert r.exit_code == 0 and "paper-s2 greedy" in r.output, r.output
    # a contract broken inside a pool worker: exit 2 naming the planner and the episode
    r = invoke("sweep", "paper-s2", "--planners", "greedy,infeasible", "--runs", "2",
               "--steps", "10", "-w", "2", "--store", tmp_path / "s", "-q")
    assert r.exit_code == 2, r.output
    assert re.search(r"planner 'infeasible' broke the planner contract at step \d+: infeasible "
                     r"action \d for UAV \d .*\(scenario paper-s2, episode \d", r.output), r.output
    assert "Traceback" not in r.output


# ---------------------------------------------------------------------- the store's run.json
def test_a_run_json_that_is_not_utf8_exits_2_naming_the_file(tmp_path):
    store = tmp_path / "s"
    args = ["sweep", "paper-s2", "--planners", "greedy", "--runs", "2", "--steps", "5",
            "-w", "1", "-q", "--store", store]
    assert invoke(*args).exit_code == 0
    run = store / "run.json"
    bad = b"\xff\xfe" + run.read_bytes()[2:]
    run.write_bytes(bad)
    for cmd in (["report", store, "--out", tmp_path / "rep"], args):
        r = invoke(*cmd)
        assert r.exit_code == 2, r.output
        assert f"{run}: not UTF-8 text (byte 0 is 0xff)" in r.output
        assert "--new" in r.output and "Traceback" not in r.output
        assert run.read_bytes() == bad
    assert not (tmp_path / "rep").exists()


@pytest.mark.slow
def test_the_template_passes_its_own_tests(hotspot_site, tmp_path):
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "-p", "no:xdist", str(TEMPLATE / "tests")], env=env_with(hotspot_site),
                       cwd=tmp_path, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"\b\d+ passed\b", r.stdout) and "failed" not in r.stdout


@pytest.mark.slow
def test_reproduce_and_bench_take_a_spec(tmp_path, clean_registry):
    f = tmp_path / "mine.py"
    f.write_text(MINE)
    out = tmp_path / "rep"
    r = invoke("reproduce", "--runs", "2", "--s3-runs", "1", "--steps", "8", "-w", "1", "-q",
               "--planners", f"{f}:Mine,greedy", "--out", out)
    assert r.exit_code == 0, r.output
    st = open_store(out / "store")
    assert st.spec.planners_of("paper-s2") == ["mine-test", "greedy"]
    assert st.spec.cell("paper-s2", "mine-test").spec == f"{f}:Mine"
    md = (out / "report.md").read_text()
    assert "`mine-test` (sha256 " in md and "Not rerun" not in md
    r = invoke("bench", "--json", "-p", f"{f}:Mine", "--decisions", "3",
               "--reference-decisions", "0", "--no-simulator", "--no-scaling")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert [p["planner"] for p in rep["results"]] == ["mine-test"]


@pytest.mark.parametrize("motion", [{}, {"fleet.motion": "grid4", "fleet.allow_stay": True},
                                    {"fleet.motion": "grid8"}])
def test_successors_are_where_the_simulator_goes(motion):
    from swarmsearch.core.sim import Simulator
    from swarmsearch.runner import build_planner

    sc = swarmsearch.load_scenario("paper-s2").with_updates(**motion)
    sim = Simulator(sc, 0, 0, record=False)
    for _ in range(3):  # off the start, with headings of every kind
        sim.step(np.array([np.flatnonzero(f)[-1] for f in sim.feasible()]))
    pl = build_planner(sc, "greedy", 0, 0, sim=sim)
    obs = sim.observe()
    xy, heading = pl.successors(obs)
    k = pl.model.n_actions
    assert xy.shape == (pl.model.n_uavs, k, 2) and heading.shape == (pl.model.n_uavs, k)
    checked = 0
    for a in range(k):
        if not obs.feasible[:, a].all():
            continue
        nxt = Simulator(sc, 0, 0, record=False)
        for _ in range(3):
            nxt.step(np.array([np.flatnonzero(f)[-1] for f in nxt.feasible()]))
        nxt.step(np.full(pl.model.n_uavs, a))
        assert np.allclose(nxt.uav_xy, xy[:, a]), (motion, a)
        assert np.allclose(np.cos(nxt.uav_heading), np.cos(heading[:, a]))
        checked += 1
    assert checked >= 2
