"""Results tables: atomic Parquet with the run record, resumable chunk store."""

import json
import os

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from fallsweep import results
from fallsweep.config import load_config
from fallsweep.results import (ChunkStore, ResultsError, read_table, run_record,
                               write_table_atomic)


def _frame(ids):
    ids = np.asarray(list(ids), dtype=np.int64)
    return pd.DataFrame({"sample_id": ids, "impact.head.peak_force_N": ids * 10.0,
                         "status": ["ok"] * len(ids)})


def test_write_read_roundtrip_with_metadata(tmp_path):
    df = _frame(range(5))
    meta = {"config_hash": "abc", "n": np.int64(5), "arr": np.arange(2)}
    path = write_table_atomic(df, tmp_path / "t.parquet", meta)
    back, m = read_table(path)
    pd.testing.assert_frame_equal(back, df)
    assert m == {"config_hash": "abc", "n": 5, "arr": [0, 1]}
    raw = pq.read_schema(path).metadata
    assert json.loads(raw[b"fallsweep"])["config_hash"] == "abc"
    assert b"pandas" in raw                                # pandas' own metadata is kept
    assert sorted(os.listdir(tmp_path)) == ["t.parquet"]   # no temp files left


def test_crash_mid_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "results.parquet"
    real = pq.write_table

    def crashing(table, where, **kw):
        with open(where, "wb") as fh:
            fh.write(b"PAR1 half a file")
        raise KeyboardInterrupt("power cut")

    monkeypatch.setattr(pq, "write_table", crashing)
    with pytest.raises(KeyboardInterrupt):
        write_table_atomic(_frame(range(3)), target, {})
    assert os.listdir(tmp_path) == []
    # an existing complete file survives a crashed overwrite untouched
    monkeypatch.setattr(pq, "write_table", real)
    write_table_atomic(_frame(range(3)), target, {"v": 1})
    monkeypatch.setattr(pq, "write_table", crashing)
    with pytest.raises(KeyboardInterrupt):
        write_table_atomic(_frame(range(9)), target, {"v": 2})
    df, m = read_table(target)
    assert len(df) == 3 and m == {"v": 1}
    assert os.listdir(tmp_path) == ["results.parquet"]


def test_run_record_contents():
    cfg = load_config("quickstart")
    rec = run_record(cfg, {"devices": ["cpu"]})
    assert rec["config_hash"] == cfg.hash() and rec["config"] == cfg.to_dict()
    assert rec["seeds"] == {"plan": 0} and rec["n_samples"] == 256
    assert rec["versions"]["numpy"] == np.__version__
    assert set(rec["versions"]) >= {"fallsweep", "mujoco", "jax", "numpy"}
    assert rec["hostname"] and rec["created_utc"].endswith("+00:00")
    assert rec["devices"] == ["cpu"]
    json.dumps(rec)                                        # JSON-able as is
    grid = load_config({"plan": "grid", "space": {"friction": {"values": [0.3, 0.5, 0.7]}}})
    assert run_record(grid)["n_samples"] == 3              # the plan's rows, not n_samples


def test_chunk_store_resume_after_crash(tmp_path):
    run = tmp_path / "run"
    rec = run_record(load_config("quickstart", ["n_samples=10"]))
    store = ChunkStore(run, rec["config_hash"], rec)
    assert store.done_chunks() == set()
    store.write_chunk(0, _frame(range(0, 4)), {"chunk_seed": 1})
    store.write_chunk(2, _frame(range(8, 10)))
    # "crash": a half-written temp file of chunk 1 is left behind, the process dies
    (run / "chunks" / ".chunk-00001.parquet.x.tmp").write_bytes(b"garbage")
    del store

    again = ChunkStore(run, rec["config_hash"], rec)
    assert again.done_chunks() == {0, 2}
    with again.writing():                                       # the next writer cleans up
        assert not list((run / "chunks").glob("*.tmp"))
    assert again.record["created_utc"] == rec["created_utc"]   # the first record is kept
    with pytest.raises(ResultsError, match="missing: 4, 5, 6, 7"):
        again.assemble()
    assert not (run / "results.parquet").exists()
    again.write_chunk(1, _frame(range(4, 8)))
    df = again.assemble({"wall_s": 1.5})
    assert df["sample_id"].tolist() == list(range(10))
    on_disk, meta = read_table(run / "results.parquet")
    pd.testing.assert_frame_equal(on_disk, df)
    assert meta["config_hash"] == rec["config_hash"] and meta["chunks"] == 3
    assert meta["wall_s"] == 1.5
    _, chunk_meta = read_table(again.chunk_path(0))
    assert chunk_meta["chunk"] == 0 and chunk_meta["chunk_seed"] == 1


def test_chunk_store_refuses_changed_config(tmp_path):
    a = load_config("quickstart")
    b = load_config("quickstart", ["subject.mass_kg=90"])
    ChunkStore(tmp_path, a.hash()).write_chunk(0, _frame(range(3)))
    with pytest.raises(ResultsError) as exc:
        ChunkStore(tmp_path, b.hash())
    msg = str(exc.value)
    assert "refusing to resume" in msg and a.hash() in msg and b.hash() in msg
    assert "\n" not in msg
    assert ChunkStore(tmp_path).done_chunks() == {0}      # opening without a hash still works


def test_assemble_detects_duplicates_and_strays(tmp_path):
    store = ChunkStore(tmp_path, "h")
    store.write_chunk(0, _frame([0, 1, 2]))
    store.write_chunk(1, _frame([2, 3]))
    with pytest.raises(ResultsError, match="duplicated: 2"):
        store.assemble()
    store.write_chunk(1, _frame([3, 4]))                   # rewriting a chunk replaces it
    with pytest.raises(ResultsError, match="outside 0..3: 4"):
        store.assemble(n_samples=4)
    assert len(store.assemble(n_samples=5)) == 5


def test_chunk_store_needs_a_record_or_hash(tmp_path):
    with pytest.raises(ResultsError, match="no run record"):
        ChunkStore(tmp_path / "empty")
    with pytest.raises(ResultsError, match="no sample_id"):
        ChunkStore(tmp_path, "h").write_chunk(0, pd.DataFrame({"x": [1]}))
    assert results.METADATA_KEY == b"fallsweep"


def test_chunk_checks_name_the_reason(tmp_path):
    store = ChunkStore(tmp_path / "run", "h")
    store.write_chunk(0, _frame([0, 1]))
    store.write_chunk(1, _frame([2]))
    assert store.check_chunks({0, 1}, 2, 3) == {}
    ChunkStore(tmp_path / "other", "g").write_chunk(1, _frame([2]))
    (tmp_path / "run" / "chunks" / "chunk-00001.parquet").write_bytes(
        (tmp_path / "other" / "chunks" / "chunk-00001.parquet").read_bytes())
    store.chunk_path(3).write_bytes(store.chunk_path(0).read_bytes())
    bad = store.check_chunks(store.done_chunks(), 2, 3)
    assert set(bad) == {1, 3} and "another run (config g" in bad[1] and "beyond" in bad[3]
    assert store.check_chunk(0, n_rows=3) == "2 rows, chunk 0 of this run has 3"
    store.chunk_path(0).write_bytes(b"PAR1")
    assert store.check_chunk(0).startswith("unreadable: truncated or corrupt")
    assert store.version_changes() == []                      # a new run


def test_result_sets(tmp_path):
    for name, set_id in (("a.parquet", "1"), ("b.parquet", "1")):
        write_table_atomic(_frame([0]), tmp_path / name, {"result_set": {"id": set_id}})
    results.check_result_set(tmp_path, ["a.parquet", "b.parquet", "missing.json"])
    (tmp_path / "c.json").write_text(json.dumps({"record": {"result_set": {"id": "2"}}}))
    with pytest.raises(ResultsError, match=r"c\.json not of the same save as a\.parquet"):
        results.check_result_set(tmp_path, ["a.parquet", "b.parquet", "c.json"], "do X")
    (tmp_path / "c.json").write_text("{broken")                # left to its reader
    results.check_result_set(tmp_path, ["a.parquet", "c.json"])
