"""The crash-safe, resumable result store of a sweep.

Layout of a store directory ``DIR``::

    DIR/run.json                      what the sweep computes (SweepSpec.to_json) and its hash
    DIR/manifest.jsonl                one line per committed task: its files' rows, bytes, sha256
    DIR/episodes/<task>.parquet       one row per episode
    DIR/steps/<task>.parquet          one row per episode step
    DIR/convergence/<task>.parquet    optimiser convergence (only planners that report it)
    DIR/.lock                         held (flock) by the one sweep writing to DIR

Only the driver writes.  Each finished task is written table by table, each file to a temporary
name beginning with ``.`` (which Parquet readers skip), fsynced and renamed into place, then the
directory is fsynced; the episodes file goes last, then one line naming the task's files with
their row counts, sizes and SHA-256 checksums is appended to ``manifest.jsonl`` and fsynced: a
task is *committed* exactly when the manifest lists it.  A kill at any moment leaves finished
tasks committed, at worst a temporary file, files of a task the manifest does not list (an
orphan) or a torn last manifest line; readers ignore all three and the next sweep deletes them
before it starts.  Which episodes are done is read from the data (the episodes table of the
committed tasks), so a rerun computes exactly the missing ones, whatever the task grouping.

The manifest makes damage visible: a committed file that is missing, truncated or changed (its
size or checksum differs) marks its task *damaged*.  :meth:`Store.status` lists damaged tasks and
counts their episodes as missing, readers skip them, ``swarmsearch report`` refuses the store
naming the files, and the next sweep deletes the damaged tasks' files and recomputes exactly
their episodes, so the repaired store equals an undamaged one.  Stores written before the
manifest existed (no ``manifest.jsonl``) are read as before (a task is committed when its
episodes file exists, and each file must be readable Parquet); a sweep that resumes one writes
its manifest first.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io as _io
import json
import os
import shutil
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..io import atomic_write_bytes, write_json
from .rows import SCHEMAS, SORT_KEYS, TABLE_ORDER, TIMING_COLUMNS
from .spec import SweepSpec, describe_differences

RUN_JSON = "run.json"
MANIFEST = "manifest.jsonl"
LOCK = ".lock"
TABLES: tuple[str, ...] = tuple(SCHEMAS)


class StoreError(Exception):
    """A store cannot be used as asked (changed configuration, foreign directory, in use...)."""


@dataclass
class StoreStatus:
    """How far a store is: expected, committed and missing episodes per (scenario, planner)."""

    expected: dict[tuple[str, str], int]
    done: dict[tuple[str, str], list[int]] = field(default_factory=dict)
    missing: dict[tuple[str, str], list[int]] = field(default_factory=dict)
    orphans: list[Path] = field(default_factory=list)
    temporaries: list[Path] = field(default_factory=list)
    damaged: list[Damage] = field(default_factory=list)
    """Committed files that are missing, truncated or changed (their episodes count as missing)."""

    @property
    def n_expected(self) -> int:
        return sum(self.expected.values())

    @property
    def n_missing(self) -> int:
        return sum(len(v) for v in self.missing.values())

    @property
    def n_done(self) -> int:
        return self.n_expected - self.n_missing

    @property
    def complete(self) -> bool:
        return self.n_missing == 0

    def describe_damage(self, limit: int = 5) -> str:
        """The damaged files, one per line (empty if none)."""
        lines = [f"  {d.path}: {d.reason}" for d in self.damaged[:limit]]
        if len(self.damaged) > limit:
            lines.append(f"  ... and {len(self.damaged) - limit} more")
        return "\n".join(lines)

    def describe_missing(self, limit: int = 4) -> str:
        parts = []
        for (s, p), eps in self.missing.items():
            if eps:
                parts.append(f"{s} × {p}: {len(eps)} (first {eps[0]})")
        more = f", +{len(parts) - limit} more" if len(parts) > limit else ""
        return "; ".join(parts[:limit]) + more


@dataclass(frozen=True)
class Damage:
    """A committed file of task ``stem`` that no longer matches the manifest."""

    stem: str
    path: Path
    reason: str


def file_record(data: bytes, rows: int) -> dict[str, Any]:
    """The manifest's record of one file: rows, bytes and SHA-256 of its contents."""
    return {"rows": int(rows), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _parquet_bytes(table: pa.Table) -> bytes:
    buf = _io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return buf.getvalue()


def _committed_files(d: Path) -> list[Path]:
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))


class Store:
    """A store directory with a ``run.json``.  Open one with :func:`open_store` (read) or
    :func:`open_for_sweep` (write)."""

    def __init__(self, root: Path, run: Mapping[str, Any]):
        self.root = Path(root)
        self.run = dict(run)
        self.repaired: list[Damage] = []
        """Damaged tasks deleted by :func:`open_for_sweep` (to be recomputed)."""
        self._checked: tuple[Any, list[Damage]] | None = None
        try:
            self.spec = SweepSpec.from_json(self.run)
        except (ValueError, KeyError, TypeError) as exc:
            raise StoreError(f"{self.root}: {RUN_JSON} cannot be used: {exc}") from None

    @classmethod
    def create(cls, root: Path, spec: SweepSpec) -> Store:
        """Write ``run.json`` and an empty manifest for ``spec`` in ``root`` (lock held)."""
        atomic_write_bytes(Path(root) / MANIFEST, b"")
        write_json(Path(root) / RUN_JSON, spec.to_json())
        _fsync_dir(Path(root))
        return cls(root, spec.to_json())

    # ------------------------------------------------------------------ manifest
    @property
    def has_manifest(self) -> bool:
        return (self.root / MANIFEST).is_file()

    def manifest(self) -> dict[str, dict[str, Any]]:
        """Committed tasks: stem -> ``{table: {"rows", "bytes", "sha256"}}``.

        A line that is not complete JSON (a kill while appending) is ignored: its task is not
        committed.  Without a manifest (an older store), each episodes file commits its task.
        """
        if not self.has_manifest:
            return {p.stem: {} for p in _committed_files(self.table_dir("episodes"))}
        out: dict[str, dict[str, Any]] = {}
        try:
            text = (self.root / MANIFEST).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise StoreError(f"{self.root}: cannot read {MANIFEST}: {exc}") from None
        for line in text.splitlines(keepends=True):
            if not line.endswith("\n"):
                continue  # torn last line
            try:
                rec = json.loads(line)
                stem, files = str(rec["task"]), dict(rec["files"])
            except (ValueError, KeyError, TypeError):
                continue
            out[stem] = files
        return out

    def _append_manifest(self, stem: str, files: Mapping[str, Any]) -> None:
        line = json.dumps({"task": stem, "files": files}, sort_keys=True, allow_nan=False) + "\n"
        with open(self.root / MANIFEST, "ab") as fh:
            fh.write(line.encode())
            fh.flush()
            os.fsync(fh.fileno())

    def _write_manifest(self, entries: Mapping[str, Mapping[str, Any]]) -> None:
        lines = [
            json.dumps({"task": k, "files": dict(v)}, sort_keys=True, allow_nan=False) + "\n"
            for k, v in sorted(entries.items())
        ]
        atomic_write_bytes(self.root / MANIFEST, "".join(lines).encode())
        _fsync_dir(self.root)

    def verify(self) -> list[Damage]:
        """Committed files that are missing or differ from the manifest (size, then SHA-256).

        Checksums are computed once per state of the files (cached on their sizes and times).
        Without a manifest, each committed file must be readable Parquet.
        """
        entries = self.manifest()
        paths = {
            (stem, name): self.table_dir(name) / f"{stem}.parquet"
            for stem, files in entries.items()
            for name in (files or {"episodes": None})
        }
        if not self.has_manifest:  # older store: every file of a committed task is checked
            paths = {
                (stem, name): self.table_dir(name) / f"{stem}.parquet"
                for stem in entries
                for name in TABLES
                if name == "episodes" or (self.table_dir(name) / f"{stem}.parquet").exists()
            }
        sig = []
        for p in paths.values():
            try:
                st = p.stat()
                sig.append((str(p), st.st_size, st.st_mtime_ns))
            except OSError:
                sig.append((str(p), -1, -1))
        key = (self.has_manifest, tuple(sig), json.dumps(entries, sort_keys=True))
        if self._checked is not None and self._checked[0] == key:
            return list(self._checked[1])
        damaged: list[Damage] = []
        for (stem, name), p in paths.items():
            rec = entries[stem].get(name) if entries[stem] else None
            if not p.is_file():
                damaged.append(Damage(stem, p, "missing (listed in the manifest)"
                                      if rec else "missing"))
            elif rec is None:
                try:
                    pq.read_metadata(p)
                except (OSError, pa.ArrowException) as exc:
                    damaged.append(Damage(stem, p, f"not readable Parquet ({exc})"))
            elif p.stat().st_size != rec.get("bytes"):
                damaged.append(Damage(
                    stem, p, f"{p.stat().st_size} bytes, the manifest says {rec.get('bytes')} "
                    "(truncated or overwritten)"))
            elif _sha256(p) != rec.get("sha256"):
                damaged.append(Damage(stem, p, "contents changed (SHA-256 differs from the "
                                      "manifest)"))
        self._checked = (key, damaged)
        return list(damaged)

    def _healthy(self) -> set[str]:
        bad = {d.stem for d in self.verify()}
        return {s for s in self.manifest() if s not in bad}

    def repair(self) -> list[Damage]:
        """Delete the files of damaged tasks and drop them from the manifest (their episodes
        become missing and the sweep recomputes them); write the manifest of an older store.
        The caller holds the lock."""
        damaged = self.verify()
        bad = {d.stem for d in damaged}
        for stem in sorted(bad):
            for name in TABLES:
                with contextlib.suppress(FileNotFoundError):
                    (self.table_dir(name) / f"{stem}.parquet").unlink()
        entries = self.manifest()
        if not self.has_manifest:  # adopt the healthy tasks of an older store
            entries = {
                stem: {
                    name: file_record((self.table_dir(name) / f"{stem}.parquet").read_bytes(),
                                      pq.read_metadata(self.table_dir(name) / f"{stem}.parquet")
                                      .num_rows)
                    for name in TABLES
                    if (self.table_dir(name) / f"{stem}.parquet").is_file()
                }
                for stem in entries
                if stem not in bad
            }
            self._write_manifest(entries)
        elif bad or self._manifest_untidy():
            self._write_manifest({k: v for k, v in entries.items() if k not in bad})
        self._checked = None
        return damaged

    def _manifest_untidy(self) -> bool:
        """True if the manifest holds a torn, malformed or superseded line."""
        try:
            lines = (self.root / MANIFEST).read_text().splitlines(keepends=True)
        except (OSError, UnicodeDecodeError):
            return True
        return len(lines) != len(self.manifest()) or any(not x.endswith("\n") for x in lines)

    # ------------------------------------------------------------------ state
    @property
    def config_hash(self) -> str:
        return str(self.run.get("config_hash", ""))

    def table_dir(self, name: str) -> Path:
        return self.root / name

    def committed(self) -> list[str]:
        """Stems of the committed tasks (listed in the manifest), sorted."""
        return sorted(self.manifest())

    def status(self) -> StoreStatus:
        """Committed and missing episodes, orphans, temporaries and damaged files (reads the
        episodes keys of the healthy committed tasks)."""
        st = StoreStatus(self.spec.expected())
        committed = set(self.committed())
        st.damaged = self.verify()
        keys = self._read("episodes", columns=["scenario", "planner", "episode"], sort=False)
        done: dict[tuple[str, str], list[int]] = {}
        if len(keys):
            dup = keys.duplicated()
            if dup.any():
                row = keys[dup].iloc[0]
                raise StoreError(
                    f"{self.root}: episode {row['episode']} of {row['scenario']} × "
                    f"{row['planner']} is stored twice; the store is corrupt"
                )
            for (s, p), g in keys.groupby(["scenario", "planner"], sort=False):
                done[(str(s), str(p))] = sorted(int(e) for e in g["episode"])
        for key, runs in st.expected.items():
            have = set(done.get(key, []))
            st.done[key] = sorted(e for e in have if e < runs)
            st.missing[key] = [e for e in range(runs) if e not in have]
        for name in TABLES:
            d = self.table_dir(name)
            if not d.is_dir():
                continue
            for p in d.iterdir():
                if p.name.startswith("."):
                    st.temporaries.append(p)
                elif p.suffix == ".parquet" and p.stem not in committed:
                    st.orphans.append(p)
        st.temporaries += [p for p in self.root.glob(f".{RUN_JSON}.*")]
        st.temporaries += [p for p in self.root.glob(f".{MANIFEST}.*")]
        return st

    # ------------------------------------------------------------------ reading
    def _read(
        self, name: str, columns: list[str] | None = None, sort: bool = True
    ) -> pd.DataFrame:
        schema = SCHEMAS[name]
        committed = self._healthy()  # damaged tasks are never read (status() lists them)
        files = [p for p in _committed_files(self.table_dir(name)) if p.stem in committed]
        if columns is not None:
            schema = pa.schema([schema.field(c) for c in columns])
        if not files:
            return schema.empty_table().to_pandas()
        tables = [pq.read_table(p, columns=schema.names, schema=SCHEMAS[name]) for p in files]
        table = pa.concat_tables(tables)
        df = table.to_pandas()
        if sort:
            keys = [k for k in SORT_KEYS[name] if k in df.columns]
            df = df.sort_values(keys, kind="mergesort").reset_index(drop=True)
        return df

    def read_steps(self) -> pd.DataFrame:
        """The steps table of the committed tasks, sorted by (scenario, planner, episode, step)."""
        return self._read("steps")

    def read_episodes(self, timing: bool = True) -> pd.DataFrame:
        """The episodes table, sorted by (scenario, planner, episode).

        Args:
            timing: keep the wall-clock :data:`~swarmsearch.experiments.rows.TIMING_COLUMNS`
                (False for identity comparisons).
        """
        df = self._read("episodes")
        if not timing:
            df = df.drop(columns=list(TIMING_COLUMNS))
        return df

    def read_convergence(self) -> pd.DataFrame:
        """Mean optimiser convergence curves per episode (empty if no planner reports them)."""
        return self._read("convergence")

    # ------------------------------------------------------------------ writing (driver only)
    def commit(self, stem: str, tables: Mapping[str, pa.Table]) -> None:
        """Write one finished task's tables, the episodes file last, then its manifest line
        (the commit marker)."""
        records: dict[str, Any] = {}
        for name in TABLE_ORDER:
            table = tables.get(name)
            if table is None or (name == "convergence" and table.num_rows == 0):
                continue
            d = self.table_dir(name)
            d.mkdir(parents=True, exist_ok=True)
            data = _parquet_bytes(table)
            atomic_write_bytes(d / f"{stem}.parquet", data)
            _fsync_dir(d)
            records[name] = file_record(data, table.num_rows)
        if self.has_manifest:
            self._append_manifest(stem, records)

    def clean(self, status: StoreStatus | None = None) -> int:
        """Delete temporaries and orphans (files of tasks that never committed)."""
        st = status or self.status()
        n = 0
        for p in st.temporaries + st.orphans:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                n += 1
        return n

    def write_run(self, spec: SweepSpec) -> None:
        self.run = spec.to_json()
        self.spec = spec
        write_json(self.root / RUN_JSON, self.run)
        _fsync_dir(self.root)


# ---------------------------------------------------------------------- opening
def _load_run(root: Path) -> dict[str, Any]:
    path = root / RUN_JSON
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise StoreError(f"{root}: cannot read {RUN_JSON}: {exc}") from None
    try:
        run = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise StoreError(
            f"{path}: not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}): the file is "
            "damaged or was overwritten; restore it from a copy, or rerun the sweep with --new "
            "(discarding this store's results) or into another directory"
        ) from None
    except json.JSONDecodeError as exc:
        raise StoreError(f"{root}: cannot read {RUN_JSON}: {exc}") from None
    if not isinstance(run, dict):
        raise StoreError(f"{path}: not a swarmsearch store description (a JSON "
                         f"{type(run).__name__}, not an object)")
    return run


def open_store(root: str | Path) -> Store:
    """Open an existing store for reading.

    Raises:
        StoreError: ``root`` is not a store.
    """
    root = Path(root)
    if not (root / RUN_JSON).is_file():
        raise StoreError(f"{root}: not a swarmsearch store (no {RUN_JSON})")
    return Store(root, _load_run(root))


def _is_foreign(root: Path) -> list[str]:
    """Entries of ``root`` that a store does not own."""
    own = {RUN_JSON, MANIFEST, LOCK, *TABLES}
    tmp = (f".{RUN_JSON}.", f".{MANIFEST}.")
    return sorted(
        p.name for p in root.iterdir() if p.name not in own and not p.name.startswith(tmp)
    )


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[None]:
    fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise StoreError(
                    f"{root}: another sweep is writing to this store; wait for it to finish"
                ) from None
            raise
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def open_for_sweep(root: str | Path, spec: SweepSpec, new: bool = False) -> Iterator[Store]:
    """Open (or create) the store a sweep writes to, locked for the duration.

    * no directory, or an empty one: a new store with ``spec``;
    * a store with the same configuration hash: resumed; asking for more runs extends it;
    * a store with another configuration: refused unless ``new`` (its tables are deleted);
    * a directory that is not a store and holds anything: refused (a store's directory may
      hold other things, e.g. its ``report/``; ``new`` deletes only the store's own files).

    Temporaries and orphans of a killed sweep are deleted before the store is handed out.

    Raises:
        StoreError: the store cannot be used as asked; nothing has been changed.
    """
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise StoreError(f"{root}: exists and is not a directory")
    if root.is_dir() and not (root / RUN_JSON).is_file():
        foreign = _is_foreign(root)
        if foreign:
            raise StoreError(
                f"{root}: not a swarmsearch store (holds {', '.join(foreign[:5])}); "
                "choose an empty or new directory"
            )
    root.mkdir(parents=True, exist_ok=True)
    with _locked(root):
        if (root / RUN_JSON).is_file():
            run = _load_run(root)
            same = run.get("config_hash") == spec.config_hash()
            if not same and not new:
                diffs = describe_differences(run, spec)
                raise StoreError(
                    f"{root} holds a sweep with another configuration:\n  "
                    + "\n  ".join(diffs)
                    + "\npass --new to discard its results and start again, or choose another "
                    "store directory"
                )
            if same and not new:
                store = Store(root, run)
                stored = store.spec.expected()
                fewer = [
                    (k, stored[k], r) for k, r in spec.expected().items() if r < stored.get(k, 0)
                ]
                if fewer:
                    (s, p), have, want = fewer[0]
                    raise StoreError(
                        f"--runs: {want} is fewer than the {have} runs of {s} × {p} in {root}; "
                        f"rerun with --runs {have} to resume, or pass --new"
                    )
                if spec.expected() != stored or store.spec.cells != spec.cells:
                    store.write_run(spec)
            else:
                for name in TABLES:
                    shutil.rmtree(root / name, ignore_errors=True)
                (root / RUN_JSON).unlink()
                (root / MANIFEST).unlink(missing_ok=True)
                store = Store.create(root, spec)
        else:
            stray = [str(p) for name in TABLES for p in _committed_files(root / name)]
            if stray:
                raise StoreError(
                    f"{root}: holds result tables ({stray[0]}, ...) but no {RUN_JSON}; "
                    "refusing to guess what they are: choose another store directory"
                )
            store = Store.create(root, spec)
        for name in TABLES:
            (root / name).mkdir(exist_ok=True)
        store.repaired = store.repair()
        store.clean()
        yield store
