"""Experiments at scale: resumable Monte Carlo sweeps, the result store, statistics, the report.

* :mod:`.spec`: what a sweep computes (:class:`SweepSpec`), serialised to ``run.json``;
* :mod:`.sweep`: tasks and backends (in-process, local process pool, Dask), :func:`run_sweep`,
  and :func:`execute_sweep` (a whole sweep: backend, store, progress, resume);
* :mod:`.store`: the crash-safe Parquet store (:func:`open_for_sweep`, :func:`open_store`);
* :mod:`.rows`: the flat rows of an episode and the tables' schemas;
* :mod:`.stats`: pure aggregation, confidence intervals and paired tests;
* :mod:`.report`: ``report.md``, figures and CSV tables; :mod:`.reproduce`: the paper's runs.

See docs/experiments.md.
"""

from .rows import TIMING_COLUMNS
from .spec import Cell, SweepSpec
from .store import Store, StoreError, StoreStatus, open_for_sweep, open_store
from .sweep import (
    BackendError,
    SweepError,
    SweepInterrupted,
    SweepOutcome,
    execute_sweep,
    make_backend,
    run_sweep,
)

__all__ = [
    "TIMING_COLUMNS",
    "BackendError",
    "Cell",
    "Store",
    "StoreError",
    "StoreStatus",
    "SweepError",
    "SweepInterrupted",
    "SweepOutcome",
    "SweepSpec",
    "execute_sweep",
    "make_backend",
    "open_for_sweep",
    "open_store",
    "run_sweep",
]
