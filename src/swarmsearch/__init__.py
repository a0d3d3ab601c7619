"""swarmsearch: cooperative multi-UAV search over a rule-driven target probability map.

The library's main entry points::

    from swarmsearch import load_scenario, run_episode
    sc = load_scenario("paper-s2")
    result = run_episode(sc, "lawnmower", seed=1)
    print(result.summary()["found_by_step"][-1])
"""

__version__ = "0.4.0"

from .api import PlanResult, plan  # noqa: E402
from .belief import BeliefMap, ReadingsFusion, fuse_consensus  # noqa: E402
from .config import Scenario, ScenarioError, builtin_names, load_scenario  # noqa: E402
from .core.sim import Simulator  # noqa: E402
from .runner import EpisodeResult, run_episode  # noqa: E402

__all__ = [
    "BeliefMap",
    "EpisodeResult",
    "PlanResult",
    "ReadingsFusion",
    "Scenario",
    "ScenarioError",
    "Simulator",
    "__version__",
    "builtin_names",
    "fuse_consensus",
    "load_scenario",
    "plan",
    "run_episode",
]
