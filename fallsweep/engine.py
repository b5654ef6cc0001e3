"""The chunk runner: a chunk of sampled falls -> padded batched inputs -> the backend's rollouts
-> the chunk's results table.  One engine under the sweep, the scale-out (devices, Ray), the
inverse search, the replay and the validation.

An :class:`Engine` is one scenario (fallsweep.scenario.Scenario: subject, scene, time step,
ROM set, locks) on its backend:

* ``"mjx"`` - fallsweep.physics.batch.rollouts, the one compiled batched program per
  (scenario static, chunk size); the number of steps is an argument, so every call of one
  chunk size shares it.  Its programs are exported once and deserialized by later processes
  (fallsweep.physics.exported: a warm process does not trace them).  The MJX model is put on a
  device when it is first needed;
* ``"native"`` - fallsweep.physics.native.rollouts_native, MuJoCo C with the same laws over all
  CPU cores (no MJX model is ever built).

A chunk of fewer than ``chunk`` rows is padded by repeating its last row and the padding is
dropped from the table, so every chunk of a run is the same program; lanes are independent of
their neighbours (tests/test_sweep.py), so a fall's row does not depend on the chunk it is in
beyond the program itself.  Where the chunks run (which devices, which Ray workers) is
fallsweep.scaleout's business.

Lane refill (MJX, :meth:`Engine.refill`): a device given several chunks keeps ``chunk`` lanes
of the one program busy across them.  The falls of one chunk end at different times (the
adaptive step: 9,665 / 11,082 / 12,273 attempts at the 5 / 50 / 95 % quantiles of 3 s
quickstart falls, bench/RESULTS.md), and a batched while loop runs until its slowest lane ends,
so a chunk costs its maximum.  Refill advances the lanes in rounds of ``round_attempts(n)``
attempts, collects each lane whose fall has ended, and starts the next fall of the queue in
it: the device then pays about the mean.  A fall's row is bit for bit the row of the one-call
chunk: the start, advance and finish programs are the same ones at the same batch, lanes are
independent, and advancing in rounds is advancing once (decision T7).
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import collections
import os
from collections.abc import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from fallsweep.config import SweepConfig
from fallsweep.physics import batch
from fallsweep.physics.batch import lower_rollouts, rollouts
from fallsweep.physics.native import rollouts_native
from fallsweep.results import results_frame
from fallsweep.scenario import Scenario, scenario_of

__all__ = ["Engine", "chunk_rows", "pad_rows", "round_attempts", "CPU_CHUNK", "GPU_CHUNK_MAX"]

#: chunk size when ``chunk_size = "auto"``: a CPU keeps all its cores busy with 64 falls; on a
#: GPU the chunk is sized from the compiled program's memory (see ``Engine.auto_chunk``).
CPU_CHUNK = 64
GPU_CHUNK_MAX = 16384


def round_attempts(n_steps: int) -> int:
    """Attempts per refill round for falls of ``n_steps`` largest steps: n_steps / 16 (at
    least 32).  A fall takes about 1.7 n_steps attempts (bench/RESULTS.md), so a lane whose
    fall ends inside a round idles for about 2 % of a fall; each round costs the host one
    small transfer (the lanes' clocks)."""
    return max(32, int(n_steps) // 16)


def _lane_mask(m, x):
    return m.reshape(m.shape + (1,) * (x.ndim - 1))


@jax.jit
def _merge_lanes(fresh_mask, fresh, state, idle_mask, end):
    """The lanes' state after a refill: ``fresh`` where a new fall starts, the old state
    elsewhere; a lane left without a fall is put at its end (its clock at ``end`` ticks), so
    the advance loop skips it."""
    st = jax.tree_util.tree_map(lambda a, b: jnp.where(_lane_mask(fresh_mask, a), a, b),
                                fresh, state)
    ticks = jnp.where(idle_mask, end, st.clock.ticks)
    return st._replace(clock=st.clock._replace(ticks=ticks))


def _set_rows(lanes, at, rows):
    """Numpy FallInputs ``lanes`` with rows ``at`` replaced by ``rows`` (in place)."""
    for a, b in zip(jax.tree_util.tree_leaves(lanes), jax.tree_util.tree_leaves(rows)):
        a[at] = b


def _take_rows(inputs, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], inputs)


class _Chunk:
    """A chunk in the lanes: its rows, their inputs, how many falls are still running, and the
    reductions of those that ended (NumPy, filled row by row)."""

    __slots__ = ("rows", "inputs", "left", "res")

    def __init__(self, rows: pd.DataFrame, inputs):
        self.rows, self.inputs, self.left, self.res = rows, inputs, len(rows), None

    def keep(self, j: int, res: dict, lane: int) -> bool:
        """Row ``j``'s reductions from ``lane`` of ``res``; whether the chunk is complete."""
        if self.res is None:
            self.res = {k: np.empty((len(self.rows),) + v.shape[1:], v.dtype)
                        for k, v in res.items()}
        for k, v in res.items():
            self.res[k][j] = v[lane]
        self.left -= 1
        return self.left == 0


def chunk_rows(samples: pd.DataFrame, i: int, chunk: int) -> pd.DataFrame:
    """Rows of chunk ``i`` (0-based) of ``samples`` in chunks of ``chunk``."""
    return samples.iloc[i * chunk:(i + 1) * chunk].reset_index(drop=True)


def pad_rows(rows: pd.DataFrame, chunk: int) -> pd.DataFrame:
    """``rows`` padded to ``chunk`` rows by repeating its last row."""
    pad = chunk - len(rows)
    return pd.concat([rows] + [rows.iloc[[-1]]] * pad, ignore_index=True) if pad > 0 else rows


class Engine:
    """A scenario on its backend, run chunk by chunk (see the module docstring)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self._mx: dict = {}

    @classmethod
    def of(cls, cfg: SweepConfig) -> "Engine":
        return cls(scenario_of(cfg))

    @property
    def backend(self) -> str:
        return self.scenario.backend

    def device_model(self, device=None):
        """The scenario's mjx.Model, on ``device`` (None: JAX's default device), built once."""
        if self.backend == "native":
            raise ValueError("backend: the native backend has no MJX model")
        if device not in self._mx:
            from mujoco import mjx

            mx = mjx.put_model(self.scenario.model.mj_model)
            if device is not None:
                mx = jax.device_put(mx, jax.sharding.SingleDeviceSharding(device))
            self._mx[device] = mx
        return self._mx[device]

    def dispatch(self, rows: pd.DataFrame, chunk: int, n_steps: int, device=None):
        """Start one chunk (``rows``, padded to ``chunk``): the reductions as device arrays,
        not waited for (MJX); native runs synchronously.  ``device``: place the inputs and the
        model there; None: JAX's default device, without an explicit placement."""
        sc = self.scenario
        inputs = sc.inputs(pad_rows(rows, chunk))
        if self.backend == "native":
            return rollouts_native(sc.static, sc.model, inputs, n_steps, sc.head, sc.torso)
        if device is not None:
            inputs = jax.device_put(inputs, jax.sharding.SingleDeviceSharding(device))
        return rollouts(sc.static, self.device_model(device), inputs, n_steps, sc.head, sc.torso)

    def refill(self, next_chunk: Callable[[], tuple[int, pd.DataFrame] | None], chunk: int,
               n_steps: int, device=None, cancel: Callable[[], bool] | None = None
               ) -> Iterator[tuple[int, pd.DataFrame, dict]]:
        """Run chunks on ``chunk`` lanes with lane refill (MJX; see the module docstring):
        ``next_chunk()`` gives the next ``(index, rows)`` of the queue, or None when it is
        empty; yields ``(index, rows, reductions as NumPy arrays)`` as each chunk completes.
        The next round is on the device while the caller handles a completed chunk; closing
        the generator, or ``cancel()`` turning true (checked every round), ends it once the
        round in flight is done (no device work outlives it; unfinished chunks are dropped)."""
        if self.backend == "native":
            raise ValueError("backend: lane refill is for the mjx backend (the native backend "
                             "gives each core its own falls)")
        sc = self.scenario
        mx = self.device_model(device)
        put = ((lambda x: x) if device is None else
               (lambda x: jax.device_put(x, jax.sharding.SingleDeviceSharding(device))))
        end = sc.static.end_ticks(n_steps)
        k = round_attempts(n_steps)
        budget = batch.attempt_budget(n_steps)
        queue: collections.deque = collections.deque()    # (chunk index, row in chunk)
        book: dict[int, _Chunk] = {}                       # the chunks in the lanes
        owner = np.full((chunk, 2), -1, np.int64)          # (chunk index, row) of each lane
        spent = np.zeros(chunk, np.int64)                  # attempts given to the lane's fall
        lanes = None
        state = None
        completed: list = []

        def assign(free):
            """Start queued falls in the ``free`` lanes; the lanes that got one."""
            got = []
            for lane in free:
                if not queue:
                    item = next_chunk()
                    if item is not None:
                        i, rows = item
                        book[i] = _Chunk(rows, sc.inputs(rows))
                        queue.extend((i, j) for j in range(len(rows)))
                if not queue:
                    break
                owner[lane] = queue.popleft()
                got.append(lane)
            return np.asarray(got, np.int64)

        try:
            while True:
                free = np.flatnonzero(owner[:, 0] < 0)
                new = assign(free)
                if len(new):
                    if lanes is None:      # every lane holds some fall's inputs from the start
                        first = book[owner[new[0], 0]].inputs
                        lanes = _take_rows(first, np.full(chunk, owner[new[0], 1]))
                    for i in np.unique(owner[new, 0]):
                        at = new[owner[new, 0] == i]
                        _set_rows(lanes, at, _take_rows(book[i].inputs, owner[at, 1]))
                    spent[new] = 0
                    lanes_dev = put(lanes)
                    fresh = batch.chunk_start(sc.static, mx, lanes_dev, sc.head)
                    fresh_mask = np.zeros(chunk, bool)
                    fresh_mask[new] = True
                    idle = owner[:, 0] < 0
                    state = fresh if state is None else state
                    state = _merge_lanes(fresh_mask, fresh, state, idle, np.int32(end))
                if (owner[:, 0] < 0).all():
                    break
                state = batch.advance_chunk(sc.static, mx, lanes_dev, state, k, n_steps, sc.head)
                spent[owner[:, 0] >= 0] += k
                while completed:                 # the device is busy with the round
                    yield completed.pop(0)
                ticks = np.asarray(state.clock.ticks)
                if cancel is not None and cancel():
                    return
                done = np.flatnonzero((owner[:, 0] >= 0) & ((ticks >= end) | (spent >= budget)))
                if not len(done):
                    continue
                res = {key: np.asarray(v) for key, v in
                       batch.chunk_finish(sc.static, state, sc.torso).items()}
                for ln in done:
                    i, j = owner[ln]
                    if book[i].keep(j, res, ln):
                        c = book.pop(i)
                        completed.append((int(i), c.rows, c.res))
                    owner[ln] = -1
            while completed:
                yield completed.pop(0)
        finally:
            if state is not None:
                jax.block_until_ready(state)

    def fetch(self, rows: pd.DataFrame, res) -> pd.DataFrame:
        """Wait for a dispatched chunk; its table (the padding dropped)."""
        res = {k: np.asarray(v)[: len(rows)] for k, v in res.items()}
        return results_frame(rows, res, self.scenario)

    def run_chunk(self, rows: pd.DataFrame, chunk: int, n_steps: int, device=None) -> pd.DataFrame:
        """One chunk, start to table."""
        return self.fetch(rows, self.dispatch(rows, chunk, n_steps, device))

    def memory_per_fall_bytes(self, n_steps: int, probe: int = 256) -> float | None:
        """Device memory per fall of the compiled batched rollout (XLA memory analysis of the
        advance program for a probe batch: arguments + outputs - donated (aliased) buffers +
        temporaries, divided by the batch).  O(1) in n_steps by construction: the number of
        steps is an argument of the program, and the carry holds reductions, not the
        trajectory."""
        sc = self.scenario
        inputs = sc.inputs(pd.DataFrame({"sample_id": np.arange(probe)}))
        try:
            comp = lower_rollouts(sc.static, self.device_model(), inputs, sc.head).compile()
            mem = comp.memory_analysis()
        except Exception:  # pragma: no cover - backends without memory analysis
            return None
        if mem is None:
            return None
        alias = getattr(mem, "alias_size_in_bytes", 0) or 0   # donated state: counted once
        return (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
                - alias) / probe

    def auto_chunk(self, n_falls: int, n_steps: int = 1) -> int:
        """``chunk_size = "auto"``.  Native backend: 8 falls per core, at least CPU_CHUNK.  MJX
        on a CPU: CPU_CHUNK falls.  MJX on a GPU: as many falls as fit in half of the device
        memory (from the compiled program's memory analysis), at most GPU_CHUNK_MAX."""
        if self.backend == "native":
            return max(1, min(max(CPU_CHUNK, 8 * (os.cpu_count() or 1)), n_falls))
        if jax.default_backend() == "cpu":
            return max(1, min(CPU_CHUNK, n_falls))
        chunk = GPU_CHUNK_MAX
        per = self.memory_per_fall_bytes(n_steps)
        limit = (jax.devices()[0].memory_stats() or {}).get("bytes_limit")
        if per and limit:
            chunk = int(min(GPU_CHUNK_MAX, max(256, 0.5 * limit / per)))
        return max(1, min(chunk, n_falls))
