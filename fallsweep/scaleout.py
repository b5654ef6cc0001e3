"""Scale-out of a sweep: every device of one host (JAX), and clusters (Ray).

A sweep is cut into chunks of ``chunk_size`` falls (fallsweep.sweep.run_sweep); a chunk is the
unit of work of one device and one compiled program, ``rollouts`` at batch ``chunk_size``.
This module only decides *where* the chunks run; it schedules nothing itself:

* :func:`iter_local` - all (or the first N) devices of this host.  Each device gets a feeding
  thread that takes the next chunk index from a shared queue, places the chunk's inputs on its
  device (``jax.device_put`` with the device's ``SingleDeviceSharding``) and keeps two chunks in
  flight there (JAX's asynchronous dispatch: chunk i+1 is dispatched before chunk i's results
  are pulled to the host), so no device idles while the host builds inputs or tables.  The
  driver writes each finished chunk; ``ChunkStore.assemble`` puts them in sample order.
* :class:`RayExecutor` - a Ray cluster: every chunk is a Ray task (one GPU when the cluster has
  GPUs) that builds the scenario in its worker (once per worker process), runs the chunk and
  returns its table; Ray retries a task whose worker died (``max_retries``); the driver writes
  the chunks as they complete (``ray.wait``), so an interrupted cluster run resumes like a
  local one.

Why one chunk per device and not one chunk split over the devices (``shard_map`` of the batch
axis over a ``Mesh``): XLA compiles a chunk's vmapped program differently for another batch
size and for a partitioned module, and the float32 results of a lane then differ in the last
bits (measured 2026-12 on 4 host CPU devices, 0.3 s falls: qpos up to 5e-6, peak forces up to
0.02 N, for per-device batch 2 under shard_map against plain ``rollouts`` at batch 2 and 8).
Giving every device whole chunks of the one program keeps the table of any number of devices,
and of any Ray cluster of the same platform, bit-identical to the single-device table, and a
run resumes on another number of devices without mixing two programs' results.

JAX must be configured before it is first imported (fallsweep._jaxenv): this module imports it
first, so a Ray worker that unpickles a task of this module gets the same XLA flags and the same
persistent compilation cache as the driver (its directory is passed in the task's runtime_env),
and loads the compiled chunk program instead of compiling it again.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401  (before jax, in every process)

import collections
import json
import os
import queue
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from fallsweep.config import ConfigError, load_config
from fallsweep.engine import Engine, chunk_rows

__all__ = ["resolve_devices", "iter_local", "iter_chunks", "RayExecutor", "RAY_MAX_RETRIES",
           "RUNTIME_ENV_VAR"]

#: Ray retries of a chunk whose worker died (system failures; a Python error is not retried).
RAY_MAX_RETRIES = 3
#: JSON of extra Ray runtime_env fields for the workers (env_vars are merged with fallsweep's
#: own), e.g. ``{"env_vars": {"OMP_NUM_THREADS": "1"}}`` or a ``worker_process_setup_hook``
RUNTIME_ENV_VAR = "FALLSWEEP_RAY_RUNTIME_ENV"

_DEPTH = 2   # chunks in flight per device


# --------------------------------------------------------------------------------------------
# one chunk on one device
# --------------------------------------------------------------------------------------------

def resolve_devices(devices=None) -> list:
    """The local devices a sweep runs on: ``None`` or ``"all"``: every device of JAX's default
    backend (one on a one-device host, so the default is the single-device sweep); an integer
    N (or its string): the first N; a sequence of jax Devices: those."""
    avail = jax.local_devices()
    allowed = f'allowed: "all" or 1-{len(avail)} (this host has {len(avail)} ' \
              f'{jax.default_backend()} device{"s" if len(avail) > 1 else ""})'
    if devices is None or devices == "all":
        return list(avail)
    if isinstance(devices, str):
        if not devices.strip().isdigit():
            raise ConfigError(f"devices: {devices!r} is not a device count; {allowed}")
        devices = int(devices)
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= devices <= len(avail):
            raise ConfigError(f"devices: {devices} is out of range; {allowed}")
        return list(avail[:int(devices)])
    if isinstance(devices, Sequence) and devices and all(isinstance(d, jax.Device) for d in devices):
        return list(devices)
    raise ConfigError(f"devices: {devices!r} is not a device count; {allowed}")


# --------------------------------------------------------------------------------------------
# every local device
# --------------------------------------------------------------------------------------------

_DONE = object()


def iter_chunks(engine: Engine, samples: pd.DataFrame, chunk: int, n_steps: int,
                todo: Sequence[int], devices=None, cluster: "RayExecutor | None" = None
                ) -> Iterator[tuple[int, pd.DataFrame, dict]]:
    """The chunks ``todo`` of ``samples`` on the Ray ``cluster`` when given, else on the local
    ``devices``; yields ``(chunk index, table, info)`` as each finishes."""
    if cluster is not None:
        return cluster.iter_chunks(samples, chunk, todo)
    return iter_local(engine, samples, chunk, n_steps, todo, devices)


def iter_local(engine: Engine, samples: pd.DataFrame, chunk: int, n_steps: int,
               todo: Sequence[int], devices=None) -> Iterator[tuple[int, pd.DataFrame, dict]]:
    """Run the chunks ``todo`` on the local ``devices`` (see :func:`resolve_devices`) and yield
    ``(chunk index, table, info)`` as each finishes (info: the device that ran it).

    One feeding thread per device pulls chunk indices from a shared queue (a device that is
    done early takes the next chunk) and keeps ``_DEPTH`` chunks in flight on its device; on
    the MJX backend, with more chunks than devices, a device instead keeps its ``chunk`` lanes
    busy across the chunks it takes (lane refill, fallsweep.engine: a chunk no longer waits
    for its slowest fall; the rows are the same bits).
    Closing the generator early (an interrupted or failed run) stops the threads from taking
    new chunks; the chunks already on a device finish there and are dropped, and the close
    returns once they have (a process must not exit with device work running: XLA aborts)."""
    devs = resolve_devices(devices)
    devs = engine.impl.local_devices(devs)   # native: one, its threads take every core
    default = len(devs) == 1 and devs[0] == jax.devices()[0]
    work: queue.SimpleQueue = queue.SimpleQueue()
    for i in todo:
        work.put(int(i))
    out: queue.Queue = queue.Queue()
    stop = threading.Event()

    refill = engine.impl.keeps_lanes_busy and len(todo) > len(devs)

    def next_chunk():
        if stop.is_set():
            return None
        try:
            i = work.get_nowait()
        except queue.Empty:
            return None
        return i, chunk_rows(samples, i, chunk)

    def feed_refill(dev, place):
        lanes = engine.refill(next_chunk, chunk, n_steps, place, cancel=stop.is_set)
        try:
            for j, rows, res in lanes:
                out.put((j, engine.fetch(rows, res), {"device": str(dev)}))
        finally:
            lanes.close()     # waits for the round in flight

    def feed_chunks(dev, place, pending):
        while not stop.is_set():
            item = next_chunk()
            if item is not None:
                i, rows = item
                pending.append((i, rows, engine.dispatch(rows, chunk, n_steps, place)))
                if len(pending) < _DEPTH:
                    continue
            if not pending:
                break
            j, rows, res = pending.popleft()
            out.put((j, engine.fetch(rows, res), {"device": str(dev)}))

    def feed(dev):
        pending: collections.deque = collections.deque()
        try:
            # the single default device keeps the exact call of the one-device sweep
            place = None if default else dev
            if refill:
                feed_refill(dev, place)
            else:
                feed_chunks(dev, place, pending)
        except BaseException as exc:  # noqa: BLE001 - handed to the driver thread
            out.put(exc)
        finally:
            # chunks dropped on a stop still finish on their device before the thread ends:
            # no computation may be left running when the process exits (XLA aborts then)
            for _, _, res in pending:
                try:
                    jax.block_until_ready(res)
                except Exception:  # noqa: BLE001 - a dropped chunk's failure is not reported
                    pass
            out.put(_DONE)

    threads = [threading.Thread(target=feed, args=(d,), name=f"fallsweep-{d}", daemon=True)
               for d in devs]
    for t in threads:
        t.start()
    running = len(threads)
    try:
        while running:
            item = out.get()
            if item is _DONE:
                running -= 1
            elif isinstance(item, BaseException):
                raise item
            else:
                yield item
    finally:
        stop.set()
        for t in threads:         # an interrupted run returns once its chunks in flight end
            t.join()


# --------------------------------------------------------------------------------------------
# Ray clusters
# --------------------------------------------------------------------------------------------

_WORKER: dict = {}


def _worker_engine(cfg_json: str) -> Engine:
    """The Engine of a config, built once per worker process (the last config)."""
    if cfg_json not in _WORKER:
        _WORKER.clear()
        _WORKER[cfg_json] = Engine.of(load_config(json.loads(cfg_json)))
    return _WORKER[cfg_json]


def _ray_chunk(cfg_json: str, i: int, rows: pd.DataFrame, chunk: int, n_steps: int):
    """Ray task: chunk ``i`` (its sample rows) -> (i, table, info)."""
    import socket

    t0 = time.perf_counter()
    engine = _worker_engine(cfg_json)
    t1 = time.perf_counter()
    df = engine.run_chunk(rows, chunk, n_steps)
    return i, df, {"device": str(jax.devices()[0]), "host": socket.gethostname(),
                   "pid": os.getpid(), "setup_s": round(t1 - t0, 3),
                   "run_s": round(time.perf_counter() - t1, 3)}


def _ray_auto_chunk(cfg_json: str, n: int, n_steps: int) -> int:
    """Ray task: ``chunk_size = "auto"`` resolved on a worker (its device, its memory)."""
    return int(_worker_engine(cfg_json).auto_chunk(n, n_steps))


def _extra_runtime_env() -> dict:
    """The user's extra runtime_env (RUNTIME_ENV_VAR), checked: a JSON object."""
    raw = os.environ.get(RUNTIME_ENV_VAR)
    if not raw:
        return {}
    try:
        extra = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{RUNTIME_ENV_VAR}: not valid JSON ({exc.msg}); allowed: a JSON "
                          f"object of Ray runtime_env fields") from None
    if not isinstance(extra, dict) or not isinstance(extra.get("env_vars", {}), dict):
        raise ConfigError(f"{RUNTIME_ENV_VAR}: expected a JSON object of Ray runtime_env "
                          f"fields (env_vars an object)")
    return extra


class RayExecutor:
    """Chunks of one sweep as Ray tasks on the cluster at ``address`` (``"auto"``, ``host:port``
    of a running cluster, ``ray://host:10001`` for Ray Client, or ``"local"`` to start one in
    this process).  Connects on construction unless Ray is already initialised (then uses that
    connection and leaves it open); :meth:`close` disconnects what it connected.

    Workers need the same fallsweep and JAX install as the driver.  Tasks ask for one GPU each
    when the cluster reports GPUs, else ``num_cpus`` CPUs (default 1, or the environment's
    ``FALLSWEEP_RAY_CPUS_PER_TASK``: Ray runs that many JAX threads per task, and one task per
    that many CPUs of a node, each a process of about 1 GB); the workers' persistent compilation
    cache is the driver's directory (``JAX_COMPILATION_CACHE_DIR``) unless
    ``FALLSWEEP_RAY_CACHE_DIR`` names another one (e.g. on a shared file system); further
    runtime_env fields come from ``FALLSWEEP_RAY_RUNTIME_ENV`` (JSON)."""

    def __init__(self, address: str, cfg, n_steps: int, *, num_cpus: float | None = None,
                 max_retries: int = RAY_MAX_RETRIES):
        try:
            import ray
        except ImportError:
            raise ConfigError("--ray: Ray is not installed; pip install 'fallsweep[ray]'") from None
        if num_cpus is None:
            raw = os.environ.get("FALLSWEEP_RAY_CPUS_PER_TASK", "1")
            try:
                num_cpus = float(raw)
                assert num_cpus > 0
            except (ValueError, AssertionError):
                raise ConfigError(f"FALLSWEEP_RAY_CPUS_PER_TASK: {raw!r} is not a number of "
                                  f"CPUs; allowed: a number > 0") from None
        self.ray = ray
        self.address = address
        self.cfg_json = json.dumps(cfg.to_dict(), sort_keys=True)
        self.n_steps = int(n_steps)
        self._owns = not ray.is_initialized()
        if self._owns:
            ray.init(address=None if address == "local" else address,
                     logging_level="WARNING", log_to_driver=False, configure_logging=True)
        res = ray.cluster_resources()
        self.n_gpus = int(res.get("GPU", 0))
        self.n_cpus = int(res.get("CPU", 0))
        cache = os.environ.get("FALLSWEEP_RAY_CACHE_DIR") or os.environ["JAX_COMPILATION_CACHE_DIR"]
        cache = str(Path(cache).expanduser().resolve())
        env = {"FALLSWEEP_CACHE_DIR": cache, "JAX_COMPILATION_CACHE_DIR": cache}
        runtime_env = _extra_runtime_env()
        runtime_env["env_vars"] = {**runtime_env.get("env_vars", {}), **env}
        resources = {"num_gpus": 1, "num_cpus": 0} if self.n_gpus else {"num_cpus": num_cpus}
        opts = dict(runtime_env=runtime_env, **resources)
        self.slots = self.n_gpus or max(1, int(self.n_cpus // max(num_cpus, 1e-9)))
        # max_calls=0: a worker keeps its scenario and compiled program between tasks (Ray's
        # default for GPU tasks is a new process per task)
        self._chunk = ray.remote(max_calls=0)(_ray_chunk).options(
            max_retries=max_retries, retry_exceptions=False, **opts)
        self._auto = ray.remote(max_calls=0)(_ray_auto_chunk).options(max_retries=max_retries, **opts)

    def describe(self) -> dict:
        return {"executor": "ray", "ray_address": self.address, "ray_gpus": self.n_gpus,
                "ray_cpus": self.n_cpus}

    def auto_chunk(self, n: int) -> int:
        return int(self.ray.get(self._auto.remote(self.cfg_json, n, self.n_steps)))

    def iter_chunks(self, samples: pd.DataFrame, chunk: int, todo: Sequence[int]
                    ) -> Iterator[tuple[int, pd.DataFrame, dict]]:
        """Submit the chunks ``todo`` (at most twice the cluster's task slots at a time) and
        yield ``(chunk index, table, info)`` in completion order."""
        ray = self.ray
        todo = list(todo)[::-1]
        limit = max(2, 2 * self.slots)
        pending: list = []
        try:
            while todo or pending:
                while todo and len(pending) < limit:
                    i = todo.pop()
                    pending.append(self._chunk.remote(self.cfg_json, i, chunk_rows(samples, i, chunk),
                                                      chunk, self.n_steps))
                ready, pending = ray.wait(pending, num_returns=1)
                yield ray.get(ready[0])
        finally:
            for ref in pending:
                try:
                    ray.cancel(ref)
                except Exception:  # pragma: no cover - already finished or gone
                    pass

    def close(self) -> None:
        if self._owns and self.ray.is_initialized():
            self.ray.shutdown()
            self._owns = False
