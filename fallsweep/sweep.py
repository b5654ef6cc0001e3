"""The sweep shell: configuration -> samples -> chunks of batched falls -> results table.

``run_sweep(config)`` samples the configured space (fallsweep.space), runs it chunk by chunk
through the engine (fallsweep.engine: padded inputs, the backend's rollouts, the chunk's table)
on the local devices or a Ray cluster (fallsweep.scaleout) and writes every chunk atomically to ``<output_dir>/<name>/chunks/`` (fallsweep.results.
ChunkStore), so an interrupted sweep resumes where it stopped; ``results.parquet`` carries the
run record (config, its hash, versions, seeds, backend, device) in its metadata.  Nothing here
runs inside a trace.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import datetime as _dt
import socket
import time
import warnings

import jax
import pandas as pd

from fallsweep import results as results_io
from fallsweep import scaleout
from fallsweep import space as space_mod
from fallsweep.config import SweepConfig, check_output_dir, load_config
from fallsweep.backends import backend_of
from fallsweep.engine import Engine


class SweepInterrupted(RuntimeError):
    """Raised by ``run_sweep(..., stop_after_chunks=k)`` (tests of resume)."""


def run_sweep(config, overrides=(), *, output_dir=None, progress: bool = True,
              stop_after_chunks: int | None = None, devices="all",
              ray_address: str | None = None, repair: bool = False) -> pd.DataFrame:
    """Run (or resume) a sweep and return its results table (also in results.parquet).

    devices: local devices that run chunks, ``"all"`` (default; one on a one-device host), N
    (the first N) or a list of jax Devices; every device runs whole chunks of the same program,
    so the table does not depend on it (fallsweep.scaleout).  ray_address: run the chunks as
    tasks on that Ray cluster (``"auto"``, ``host:port``, ``ray://...``, ``"local"``) instead.

    A resumed run checks the chunks it finds (fallsweep.results.ChunkStore.check_chunks): one
    that is truncated, corrupt or of another run is a one-line ResultsError naming it, unless
    ``repair``: then every chunk that fails the (full) check is removed and recomputed, with a
    ResultsWarning naming them.  Resuming under other package versions or another source
    commit than the run's first chunks is a ResultsWarning; each chunk records its versions
    (the table's record lists the groups under ``chunk_versions``)."""
    cfg = config if isinstance(config, SweepConfig) else load_config(config, overrides)
    space_mod.check_mode_labels(cfg.space)    # a near-miss of walk_off/push/jump would switch nothing off
    space_mod.check_modes(cfg.space)          # overlapping modes, labels without rules: warned
    devs = scaleout.resolve_devices(devices) if ray_address is None else None
    out_root = check_output_dir(output_dir if output_dir is not None else cfg.output_dir, name=cfg.name)
    samples = space_mod.SamplePlan(cfg.space, cfg.plan, cfg.n_samples, cfg.seed, cfg.simulation.rom_set)
    n_steps = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    engine = Engine.of(cfg) if ray_address is None else None   # Ray: built in the workers
    cluster = scaleout.RayExecutor(ray_address, cfg, n_steps) if ray_address is not None else None
    try:
        return _run_chunks(cfg, out_root, samples, engine, n_steps, devs, cluster, progress,
                           stop_after_chunks, repair)
    finally:
        if cluster is not None:
            cluster.close()


def _run_chunks(cfg, out_root, samples, engine, n_steps, devs, cluster, progress,
                stop_after_chunks, repair=False):
    run_dir = out_root / cfg.name
    where = cluster.describe() if cluster is not None else {"devices": [str(d) for d in devs]}
    record = results_io.run_record(cfg, {
        **backend_of(cfg.backend).describe(),
        "n_steps": n_steps, "dt_s": cfg.simulation.dt_s, **where})
    store = results_io.ChunkStore(run_dir, cfg.hash(), record)
    with store.writing():
        return _write_chunks(store, cfg, samples, engine, n_steps, devs, cluster, progress,
                             stop_after_chunks, repair)


def _write_chunks(store, cfg, samples, engine, n_steps, devs, cluster, progress,
                  stop_after_chunks, repair):
    """The chunks of ``samples`` not yet in ``store`` (whose lock the caller holds), then the
    assembled table."""
    n = len(samples)
    chunk = store.record.get("chunk_size_resolved")
    if chunk is None:
        if cfg.chunk_size != "auto":
            chunk = min(int(cfg.chunk_size), n)
        else:
            chunk = cluster.auto_chunk(n) if cluster is not None else engine.auto_chunk(n, n_steps)
        store.record["chunk_size_resolved"] = int(chunk)
        results_io.write_json_atomic(store.record, store.record_path)
    n_chunks = -(-n // chunk)
    done = store.done_chunks()
    bad = store.check_chunks(done, chunk, n, full=repair)
    if bad and not repair:
        i, why = next(iter(bad.items()))
        more = f" (and {len(bad) - 1} more chunk(s))" if len(bad) > 1 else ""
        raise results_io.ResultsError(f"{store.chunk_path(i)}: {why}{more}; "
                                      f"{results_io.REPAIR_HINT}")
    if bad:
        for i in bad:
            store.chunk_path(i).unlink()
        done -= set(bad)
        warnings.warn(results_io.ResultsWarning(
            f"{store.chunk_dir}: recomputing {len(bad)} damaged chunk(s): " + "; ".join(
                f"{store.chunk_path(i).name} ({why})" for i, why in list(bad.items())[:3])
            + (f"; +{len(bad) - 3} more" if len(bad) > 3 else "")), stacklevel=3)
    todo = [i for i in range(n_chunks) if i not in done]
    if store.resumed and todo:
        changes = store.version_changes()
        if changes:
            warnings.warn(results_io.ResultsWarning(
                f"{store.run_dir}: resuming under other versions than the run's first chunks "
                f"({', '.join(changes)}): the table will hold chunks of both, each recording "
                f"its versions (the table's record lists them under chunk_versions); for a "
                f"table of one program, run it into another --output-dir"), stacklevel=3)
        store.record.setdefault("resumes", []).append({
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "hostname": socket.gethostname(), "chunks": len(todo),
            "versions": store.current["versions"], "source": store.current["source"]})
        results_io.write_json_atomic(store.record, store.record_path)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, initial=min(len(done) * chunk, n), unit="fall", desc=cfg.name)
    written = 0
    t_start = time.perf_counter()
    chunks = scaleout.iter_chunks(engine, samples, chunk, n_steps, todo, devs, cluster)
    try:
        for i, df, info in chunks:
            store.write_chunk(i, df, info)
            written += 1
            if bar is not None:
                bar.update(len(df))
                el = time.perf_counter() - t_start
                bar.set_postfix(steps_per_s=f"{written * chunk * n_steps / max(el, 1e-9):.3g}")
            if stop_after_chunks is not None and written >= stop_after_chunks and written < len(todo):
                raise SweepInterrupted(f"stopped after {written} chunk(s) of {n_chunks}")
    finally:
        chunks.close()
        if bar is not None:
            bar.close()     # also on Ctrl-C: the message that follows starts on its own line
    return store.assemble({"n_chunks": n_chunks}, n_samples=n)
