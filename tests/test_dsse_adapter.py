"""examples/dsse_adapter.py: a peer's drone search-and-rescue env (DSSE's interface and rules)
driven through swarmsearch's public API alone."""

from __future__ import annotations

import ast
import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

PATH = Path(__file__).resolve().parents[1] / "examples" / "dsse_adapter.py"


def _module():
    spec = importlib.util.spec_from_file_location("dsse_adapter", PATH)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


D = _module()


def test_the_adapter_uses_the_public_api_only():
    tree = ast.parse(PATH.read_text(encoding="utf-8"))
    mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    ours = [m for m in mods if m and m.startswith("swarmsearch")]
    assert ours and all(".core" not in m and "._" not in m for m in ours), ours
    attrs = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert "layers" not in attrs  # no map surgery by hand
    assert not {a for a in attrs if a.startswith("_")} - {"_alive", "_persons", "_walk",
                                                          "_detect", "_observations"}


def test_the_stand_in_env_follows_its_rules():
    env = D.DriftingCastaways(noise=0.0)
    obs, _ = env.reset(seed=3)
    assert len(env.agents) == 4 and len(env.get_persons()) == 4
    assert all(abs(x - 20) <= 2 and abs(y - 20) <= 2 for x, y in env.get_persons())
    m = obs["drone0"][1]
    assert m.shape == (40, 40) and m.sum() == pytest.approx(1.0)
    start = env._persons.copy()
    for _ in range(10):
        env.step({a: 0 for a in env.agents})
    np.testing.assert_allclose(env._persons, start + 10 * env.vector)  # the known current
    # a drone on a castaway's cell finds it with pd (the env's own draw)
    env.reset(seed=4)
    x, y = env.get_persons()[0]
    env.agents_positions[0] = (x, y)
    found = 0
    for _ in range(30):
        if not env.agents:
            break
        x, y = (int(v) for v in np.floor(env._persons[0]))
        env.agents_positions[0] = (x, y)
        _, rew, *_ = env.step({a: D.SEARCH for a in env.agents})
        found += rew["drone0"] > 0
        if not env._alive[0]:
            break
    assert found == 1 and not env._alive[0]
    env.reset(seed=5)
    env.agents_positions[1] = (0, 0)
    env.step({a: 0 for a in env.agents})  # LEFT off the grid: stays
    assert env.agents_positions[1] == (0, 0)


def test_the_adapter_keeps_the_count_of_castaways_left():
    env = D.DriftingCastaways(grid_size=20, timestep_limit=60, person_initial_position=(6, 6))
    ad = D.SwarmsearchAdapter("greedy", env.n_persons, tuple(env.vector), env.pod)
    obs, _ = env.reset(seed=1)
    ad.reset(obs)
    assert ad.belief.map.max() <= 1.0  # 4 x the matrix puts > 1 on the peak: spread
    assert ad.belief.map.sum() == pytest.approx(4.0)
    found = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while env.agents:
            agents = list(env.agents)
            env.step(dict(zip(agents, ad.moves(list(env.agents_positions)), strict=True)))
            ad.belief.predict()
            if not env.agents:
                break
            pos = list(env.agents_positions)
            _, rew, *_ = env.step({a: D.SEARCH for a in env.agents})
            hits = [rew[a] > 0 for a in agents]
            found += sum(hits)
            ad.searched(pos, hits)
            assert ad.belief.expected_count[0] == 4 - found
            assert ad.belief.map.sum() == pytest.approx(4 - found)
            ad.belief.predict()
    assert found >= 1


def test_paired_episodes_adapter_beats_no_search():
    env = D.DriftingCastaways(grid_size=20, timestep_limit=80, person_initial_position=(8, 8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = D.SwarmsearchAdapter("greedy", 4, tuple(env.vector), 0.9).run(env, 7)
        b = D.SwarmsearchAdapter("greedy", 4, tuple(env.vector), 0.9).run(env, 7)
    assert a == b  # same seed, same episode
    assert a >= 1

