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
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import os

import jax
import numpy as np
import pandas as pd

from fallsweep.config import SweepConfig
from fallsweep.physics.batch import lower_rollouts, rollouts
from fallsweep.physics.native import rollouts_native
from fallsweep.results import results_frame
from fallsweep.scenario import Scenario, scenario_of

__all__ = ["Engine", "chunk_rows", "pad_rows", "CPU_CHUNK", "GPU_CHUNK_MAX"]

#: chunk size when ``chunk_size = "auto"``: a CPU keeps all its cores busy with 64 falls; on a
#: GPU the chunk is sized from the compiled program's memory (see ``Engine.auto_chunk``).
CPU_CHUNK = 64
GPU_CHUNK_MAX = 16384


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
