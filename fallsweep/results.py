"""Results tables: Parquet files carrying their run record, written atomically, and the
resumable chunk store of a sweep.

Layout of a run folder::

    <run_dir>/run.json                  run record (config, config hash, versions, ...)
    <run_dir>/chunks/chunk-00000.parquet one file per finished chunk of falls
    <run_dir>/results.parquet           all chunks in order, written by ChunkStore.assemble

Every file is written to a temporary file in its own folder and moved into place with
``os.replace`` (atomic on POSIX and Windows), so a crash never leaves a half-written table under
the final name: a chunk either exists complete or not at all, and a resumed run simply skips the
chunks that exist.  The run record is stored in each Parquet schema's metadata under the key
``b"fallsweep"`` as JSON, next to pandas' own metadata.

Pure Python (pyarrow, pandas); never imports JAX or MuJoCo (versions are read with
importlib.metadata).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import re
import socket
import tempfile
from collections.abc import Mapping
from importlib import metadata as _metadata
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["METADATA_KEY", "ResultsError", "write_table_atomic", "read_table",
           "write_json_atomic", "run_record", "source_revision", "table_summary", "ChunkStore"]

#: Schema-metadata key of the run record in every Parquet file fallsweep writes.
METADATA_KEY = b"fallsweep"

_CHUNK_RE = re.compile(r"chunk-(\d{5,})\.parquet")
_VERSIONED = ("fallsweep", "mujoco", "mujoco-mjx", "jax", "jaxlib", "numpy", "pandas", "pyarrow",
              "scipy")


class ResultsError(RuntimeError):
    """A run folder or table that cannot be used; one line naming the file."""


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (Path, _dt.datetime, _dt.date)):
        return str(o)
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    if isinstance(o, Mapping):
        return dict(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _dumps(obj) -> str:
    return json.dumps(obj, default=_json_default, sort_keys=True)


def _atomic(path, write) -> Path:
    """Call ``write(tmp_path)``, then move tmp onto ``path``; remove tmp on any failure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def write_table_atomic(df: pd.DataFrame, path, metadata: Mapping | None = None) -> Path:
    """Write ``df`` (index dropped) as Parquet at ``path`` with ``metadata`` (JSON) in the schema
    metadata under b"fallsweep"; atomic: the final name appears only when the file is complete."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[METADATA_KEY] = _dumps(dict(metadata or {})).encode()
    table = table.replace_schema_metadata(meta)
    return _atomic(path, lambda tmp: pq.write_table(table, tmp))


def read_table(path) -> tuple[pd.DataFrame, dict]:
    """(DataFrame, run-record dict) of a Parquet file written by :func:`write_table_atomic`
    ({} when the file carries no fallsweep metadata)."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise ResultsError(f"{path}: cannot read as Parquet ({exc})") from None
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    return table.to_pandas(), (json.loads(raw) if raw else {})


def write_json_atomic(obj, path) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    text = json.dumps(obj, default=_json_default, sort_keys=True, indent=2) + "\n"
    return _atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def _version(dist: str) -> str | None:
    try:
        return _metadata.version(dist)
    except _metadata.PackageNotFoundError:
        return None


def run_record(config, extra: Mapping | None = None) -> dict:
    """The record of a run: validated config, its hash, the number of falls (``n_samples``:
    rows of the plan, the factorial size for grids), package versions (read from the installed
    metadata, JAX is not imported), seeds, UTC creation time and host name.

    config: a SweepConfig, or anything fallsweep.config.load_config accepts.  ``extra`` keys are
    added last (e.g. devices, chunk size chosen by "auto", per-chunk seeds)."""
    from fallsweep.config import SweepConfig, load_config

    cfg = config if isinstance(config, SweepConfig) else load_config(config)
    rec = {
        "config": cfg.to_dict(),
        "config_hash": cfg.hash(),
        "name": cfg.name,
        "n_samples": cfg.n_falls,
        "seeds": {"plan": cfg.seed},
        "versions": {**{d: _version(d) for d in _VERSIONED},
                     "python": platform.python_version()},
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "hostname": socket.gethostname(),
        "source": source_revision(),
    }
    rec.update(dict(extra or {}))
    return rec


#: the columns ``table_summary`` shows of each fall
SUMMARY_COLUMNS = ("sample_id", "status", "final.label", "impact.first_segment",
                   "injury.head.peak_force_N", "injury.hic15", "injury.bric",
                   "landing.pelvis.distance_m")


def table_summary(df: pd.DataFrame, path, rows: int = 10) -> str:
    """The first ``rows`` rows of a results table (SUMMARY_COLUMNS), its status counts and
    where it is, as printable text (``fallsweep run``, the demo)."""
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        head = df[list(SUMMARY_COLUMNS)].head(rows).to_string(index=False)
    counts = df["status"].value_counts().to_dict()
    return f"{head}\n{len(df)} falls, status {counts}; table: {path}"


def source_revision() -> dict | None:
    """The git commit of the fallsweep source that runs (``commit``, and ``dirty``: uncommitted
    changes to tracked files), or None outside a git checkout (an installed wheel: then the
    version in ``versions`` is what identifies it).  Read with ``git`` in a subprocess, never
    fatal."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                text=True, timeout=10)
        if commit.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=10)
        return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return None


class ChunkStore:
    """Resumable chunked output of one run in ``run_dir``.

    ChunkStore(run_dir, config_hash, record): a new folder gets ``run.json`` = ``record``
    (default ``{"config_hash": config_hash}``); an existing one is resumed only when its
    recorded hash equals ``config_hash`` (else ResultsError).  ``config_hash=None`` opens an
    existing run without that check (to assemble or inspect it).
    """

    def __init__(self, run_dir, config_hash: str | None = None, record: Mapping | None = None):
        self.run_dir = Path(run_dir)
        self.chunk_dir = self.run_dir / "chunks"
        self.record_path = self.run_dir / "run.json"
        self.results_path = self.run_dir / "results.parquet"
        if record is not None and config_hash is None:
            config_hash = record.get("config_hash")
        if record is not None and record.get("config_hash", config_hash) != config_hash:
            raise ResultsError(f"{self.record_path}: record's config_hash "
                               f"{record.get('config_hash')} differs from {config_hash}")
        if self.record_path.exists():
            try:
                self.record = json.loads(self.record_path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise ResultsError(f"{self.record_path}: unreadable run record ({exc})") from None
            old = self.record.get("config_hash")
            if config_hash is not None and old != config_hash:
                raise ResultsError(
                    f"{self.record_path}: refusing to resume: the run was made with config "
                    f"{old}, this config is {config_hash}; use a new output folder or remove "
                    f"{self.run_dir}")
        elif config_hash is None:
            raise ResultsError(f"{self.record_path}: no run record; give the config hash to "
                               f"start a run here")
        else:
            self.record = {**dict(record or {}), "config_hash": config_hash}
            write_json_atomic(self.record, self.record_path)
        self.config_hash = self.record["config_hash"]

    def chunk_path(self, i: int) -> Path:
        return self.chunk_dir / f"chunk-{i:05d}.parquet"

    def done_chunks(self) -> set[int]:
        """Indices of the chunks already written (complete by construction)."""
        if not self.chunk_dir.is_dir():
            return set()
        return {int(m.group(1)) for p in self.chunk_dir.iterdir()
                if (m := _CHUNK_RE.fullmatch(p.name))}

    def write_chunk(self, i: int, df: pd.DataFrame, metadata: Mapping | None = None) -> Path:
        """Write chunk ``i`` atomically (the table must have a ``sample_id`` column)."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0:
            raise ResultsError(f"chunk index {i!r}: expected an integer >= 0")
        if "sample_id" not in df.columns:
            raise ResultsError(f"{self.chunk_path(int(i))}: the table has no sample_id column")
        meta = {**dict(metadata or {}), "chunk": int(i), "config_hash": self.config_hash}
        return write_table_atomic(df, self.chunk_path(int(i)), meta)

    def assemble(self, metadata: Mapping | None = None, n_samples: int | None = None
                 ) -> pd.DataFrame:
        """Concatenate the chunks in index order, check that every sample_id 0..N-1 occurs
        exactly once (N = ``n_samples``, else the record's ``n_samples``, else max id + 1),
        write ``results.parquet`` atomically and return the table."""
        done = sorted(self.done_chunks())
        if not done:
            raise ResultsError(f"{self.chunk_dir}: no chunks to assemble")
        frames = [read_table(self.chunk_path(i))[0] for i in done]
        df = pd.concat(frames, ignore_index=True)
        ids = df["sample_id"].to_numpy()
        n = n_samples if n_samples is not None else self.record.get("n_samples")
        n = int(n) if n is not None else int(ids.max()) + 1
        counts = np.bincount(ids[(ids >= 0) & (ids < n)].astype(np.int64), minlength=n)
        dup = np.flatnonzero(counts > 1)
        missing = np.flatnonzero(counts == 0)
        outside = ids[(ids < 0) | (ids >= n)]
        if dup.size:
            raise ResultsError(f"{self.chunk_dir}: sample_id duplicated: {_ids(dup)}")
        if missing.size:
            raise ResultsError(f"{self.chunk_dir}: sample_id missing: {_ids(missing)}")
        if outside.size:
            raise ResultsError(f"{self.chunk_dir}: sample_id outside 0..{n - 1}: "
                               f"{_ids(np.unique(outside))}")
        meta = {**self.record, **dict(metadata or {}), "config_hash": self.config_hash,
                "chunks": len(done)}
        write_table_atomic(df, self.results_path, meta)
        return df


def _ids(a: np.ndarray, k: int = 5) -> str:
    head = ", ".join(str(int(x)) for x in a[:k])
    return head + (f" (+{a.size - k} more)" if a.size > k else "")
