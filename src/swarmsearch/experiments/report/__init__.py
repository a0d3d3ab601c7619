"""``swarmsearch report``: the paper's tables and figures, and ours beside them, from a store.

The package is split by what it builds:

* :mod:`.tables`: pure, the store's rows -> every table of the report (:func:`compute_tables`);
* :mod:`.prose`: pure, tables + figure paths -> ``report.md`` text (:func:`render_markdown`);
* :mod:`.figures`: which figures a report holds (drawn by :mod:`swarmsearch.experiments.figures`),
  and the example reruns with the flight recorder (trajectory figures, prior maps);
* :func:`write_report` (here): the I/O: reads the store, computes the tables, draws the figures,
  writes ``report.md``, ``figures/*.png`` and ``tables/*.csv`` into the output directory.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd

from ..spec import safe_name
from ..store import Store, StoreError
from .comms import COMMS_CSV, COMMS_FIGURE, comms_report
from .figures import (
    Examples,
    draw_job,
    example_parts,
    examples_job,
    figure_jobs,
    merge_examples,
)
from .prose import (
    bound_statements,
    differences,
    effect_statements,
    match_statement,
    md_table,
    render_markdown,
    rules_md_steps,
)
from .tables import (
    BOUND_STEPS,
    COUNTS,
    EFFECT_STEPS,
    TOTALS,
    ReportTables,
    compute_tables,
    paper_match,
    paper_match_by_step,
    table_steps,
)

__all__ = [
    "BOUND_STEPS",
    "COUNTS",
    "EFFECT_STEPS",
    "TOTALS",
    "Examples",
    "ReportTables",
    "bound_statements",
    "compute_tables",
    "differences",
    "effect_statements",
    "match_statement",
    "md_table",
    "paper_match",
    "paper_match_by_step",
    "render_markdown",
    "rules_md_steps",
    "table_steps",
    "write_report",
]


def _csv(df: pd.DataFrame) -> bytes:
    return df.to_csv(index=False, float_format="%.10g").encode()


def write_tables(tables: ReportTables, out: Path) -> None:
    """Every table of ``tables`` as CSV into ``out/tables``."""
    from .figures import _write

    for name, d in tables.discovery.items():
        _write(out / f"tables/discovery_{safe_name(name)}.csv", _csv(d))
    for name, d in tables.discovery_detected.items():
        _write(out / f"tables/discovery_detected_{safe_name(name)}.csv", _csv(d))
    _write(out / "tables/discovery_curves.csv", _csv(tables.curves))
    _write(out / "tables/discovery_curves_detected.csv", _csv(tables.curves_detected))
    _write(out / "tables/rules_effect.csv", _csv(tables.rules_effect))
    _write(out / "tables/bounds.csv", _csv(tables.bounds))
    _write(out / "tables/rules_by_class.csv", _csv(tables.rules_by_class))
    _write(out / "tables/fitness.csv", _csv(tables.fitness))
    _write(out / "tables/time_to_all.csv", _csv(tables.time_to_all))
    _write(out / "tables/totals.csv", _csv(tables.totals))
    _write(out / "tables/paired_tests.csv", _csv(tables.paired))
    _write(out / "tables/convergence.csv", _csv(tables.convergence))
    _write(out / "tables/rules.csv", _csv(tables.rules))
    _write(out / "tables/rules_tests.csv", _csv(tables.rules_tests))
    _write(out / "tables/km.csv", _csv(tables.km))
    _write(out / "tables/km_summary.csv", _csv(tables.km_summary))
    _write(out / "tables/calibration.csv", _csv(tables.calibration))


@contextmanager
def report_pool(workers: int | None) -> Iterator[Any]:
    """A pool of ``workers`` processes for the report's figures and reruns (default 2, or 1
    on a one-core machine), or None: one worker, or a platform without ``fork`` (a spawned
    process re-runs the caller's main module, which a script without a ``__main__`` guard
    cannot survive).  The workers are forked before the store is read."""
    n = min(2, os.cpu_count() or 1) if workers is None else int(workers)
    if n <= 1 or sys.platform != "linux":
        yield None
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("fork")) as pool:
        pool.submit(int).result()  # fork every worker now (before the store is read)
        yield pool


def _job(pool: Any, fn: Callable[..., Any], *args: Any) -> Future:
    """``fn(*args)`` in ``pool`` (its future), or, without a pool, here and now (a future that
    holds the result)."""
    if pool is not None:
        return pool.submit(fn, *args)
    done: Future = Future()
    done.set_result(fn(*args))
    return done


def write_report(store: Store, out: str | Path, *, partial: bool = False,
                 examples: bool = True, extra_sections: Sequence[str] = (),
                 workers: int | None = None) -> Path:
    """Read ``store``, compute every table, draw every figure, write the report into ``out``.

    Args:
        store: an opened store.
        out: output directory (created; files of an earlier report are replaced).
        partial: allow an incomplete store (the report says so at the top).
        examples: rerun episode 0 of each scenario × planner for the trajectory figures and the
            prior maps (they need the planners registered).
        extra_sections: Markdown sections added by other commands (see
            :func:`~.prose.render_markdown`).
        workers: processes that draw the figures and rerun the examples while this one
            computes the tables (default: 2, or 1 on a one-core machine; 1 draws everything
            here).  The files are the same for any number.

    Returns:
        The path of ``report.md``.

    Raises:
        StoreError: the store is incomplete and ``partial`` is False, or holds no episode.
    """
    from .. import figures as F
    from .figures import _write

    status = store.status()
    if not status.complete and not partial:
        raise StoreError(
            f"{store.root}: incomplete store: {status.n_missing} of {status.n_expected} episodes "
            f"missing ({status.describe_missing()}); rerun the sweep to finish it, or pass "
            "--partial to report on the finished episodes"
        )
    if status.n_done == 0:
        raise StoreError(f"{store.root}: the store holds no finished episode yet")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = store.spec
    colours = F.colour_map(spec.planners)
    with report_pool(workers) as pool:
        steps = store.read_steps()
        episodes = store.read_episodes()
        conv = store.read_convergence()
        ex_args = (spec, steps[steps["episode"] == 0], out, colours)
        # in the workers the reruns (a job per scenario) start while the tables are computed,
        # and the figures' jobs queue behind them; the results are taken in the report's order
        ex_jobs = [_job(pool, examples_job, *ex_args, part)
                   for part in (example_parts(spec) if examples else [])]
        tables = compute_tables(spec, steps, episodes, conv)
        fig_jobs = [_job(pool, draw_job, spec, tables, out, colours, job)
                    for job in figure_jobs(spec, tables)]
        ex, figs = merge_examples([j.result() for j in ex_jobs])
        for j in fig_jobs:  # after the examples' figures
            figs.update(j.result())
    write_tables(tables, out)
    ctab, cpng, ctext = comms_report(spec, episodes, colours, md_table)
    if ctext:  # own beliefs in the store (docs/comms.md)
        _write(out / COMMS_CSV, _csv(ctab))
        if cpng is not None:
            _write(out / COMMS_FIGURE, cpng)
        extra_sections = [ctext, *extra_sections]
    text = render_markdown(spec, store.run, str(store.root), status, tables, figs, ex,
                           extra_sections)
    path = out / "report.md"
    _write(path, text.encode())
    return path
