"""The ``swarmsearch`` command line: a thin layer over the library.

Every command reports bad input (a malformed scenario, an unknown planner, an impossible
parameter) as a message naming the field and the value, with exit code 2 and no traceback.
Subcommands live in the modules of this package and are registered below.
"""

from __future__ import annotations

import sys

import click

from .. import __version__
from .common import SwarmGroup


@click.group(cls=SwarmGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="swarmsearch")
def main() -> None:
    """Cooperative multi-UAV search over a rule-driven target probability map.

    Start with `swarmsearch scenarios`, then `swarmsearch run paper-s2 --planner ri-mac --view`
    (the paper's planner; open the replay.html it writes).
    """


# Each subcommand lives in its own module of this package.
from . import bench as _bench  # noqa: E402
from . import report as _report  # noqa: E402
from . import reproduce as _reproduce  # noqa: E402
from . import run as _run  # noqa: E402
from . import scenarios as _scenarios  # noqa: E402
from . import sensitivity as _sensitivity  # noqa: E402
from . import sweep as _sweep  # noqa: E402
from . import train as _train  # noqa: E402
from . import view as _view  # noqa: E402

main.add_command(_scenarios.scenarios)
main.add_command(_scenarios.show)
main.add_command(_scenarios.validate)
main.add_command(_scenarios.planners)
main.add_command(_run.run)
main.add_command(_bench.bench)
main.add_command(_view.view)
main.add_command(_sweep.sweep)
main.add_command(_report.report)
main.add_command(_reproduce.reproduce)
main.add_command(_sensitivity.sensitivity)
main.add_command(_train.train)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
