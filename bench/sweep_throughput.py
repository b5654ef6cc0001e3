"""Falls/s and simulated steps/s of the batched MJX sweep against batch size, with the MuJoCo C
baselines measured in the same run, and device memory per fall.

    python bench/sweep_throughput.py --batches 16,64 --duration 0.5            # CPU
    python bench/sweep_throughput.py --batches 1024,4096,16384 --duration 1.0  # GPU

Baselines (same process, same host):
* ``C-same-laws``: MuJoCo C stepping the same model with the same laws (fallsweep.physics.
  reference_c, the force function jitted and called once per step, one thread);
* ``C-native``: ``mujoco.rollout`` on all cores with the exported MJCF (MuJoCo's native ellipsoid
  contacts, joint limits and linear springs in place of the seed's laws): what plain MuJoCo C
  does per core on a model of this size, an upper bound for a compiled-law C backend.  Figures
  before 2026-12-16 stepped this model with joint limits 57.3x too tight (issue 13: a body
  that fell as one rigid piece).

Since the adaptive step (issue 15) ``steps_per_s`` counts largest steps of simulated time
(``simulation.dt_s``), not the steps taken; bench/adaptive_speed.py measures falls/s of the
converged scheme against the earlier fixed step and reports the steps taken.

Appends a section to bench/RESULTS.md (date, machine, command, table, ratios).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import mujoco  # noqa: E402
from mujoco import mjx  # noqa: E402

from fallsweep import Environment, Subject  # noqa: E402
from fallsweep.body.builder import build_spec  # noqa: E402
from fallsweep.physics import dynamics  # noqa: E402
from fallsweep.physics.batch import lower_rollouts, rollouts  # noqa: E402
from fallsweep.physics.reference_c import CStepper  # noqa: E402
from fallsweep.scenario import Scenario  # noqa: E402


def samples(n, seed=0):
    rng = np.random.default_rng(seed)
    return pd.DataFrame(dict(sample_id=np.arange(n), push_force_N=rng.uniform(50, 500, n),
                             push_azimuth_deg=rng.uniform(-180, 180, n), push_t0_s=0.05,
                             push_duration_s=0.2, push_segment="upper_torso"))


def bench_mjx(sc, mx, batch, n_steps, repeats):
    inputs = sc.inputs(samples(batch))
    inputs = jax.device_put(inputs)
    t0 = time.perf_counter()
    lowered = lower_rollouts(sc.static, mx, inputs, sc.head)
    compiled = lowered.compile()
    t_compile = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    per_fall = None
    if mem is not None:
        alias = getattr(mem, "alias_size_in_bytes", 0) or 0      # the donated state, once
        per_fall = (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
                    - alias) / batch
    run = lambda: rollouts(sc.static, mx, inputs, n_steps, sc.head, sc.torso)
    out = run()                   # start/finish programs compile here; advance is cached
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = run()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    t = min(times)
    ok = float(np.mean(np.asarray(out["status"]) != 1))
    return dict(batch=batch, compile_s=t_compile, run_s=t, falls_per_s=batch / t,
                steps_per_s=batch * n_steps / t, mem_per_fall_kB=(per_fall or np.nan) / 1e3,
                stable_frac=ok)


def bench_c_same_laws(sc, n_steps):
    st = CStepper(sc.model, dynamics.canonical(sc.params0), dynamics.no_controls(),
                  sc.static._replace(adaptive=False))   # fixed steps: a per-step cost
    q = sc.model.standing_qpos()
    v = np.zeros(sc.model.mj_model.nv)
    v[4] = -1.0
    st.reset(q, v)
    st.step()                     # compile the force function
    t0 = time.perf_counter()
    for _ in range(n_steps):
        st.step()
    return n_steps / (time.perf_counter() - t0)


def c_native_setup(subject, n_batch, nthread):
    """The C-native baseline's model, per-thread data and initial states (standing, random
    root angular velocity), warmed up: what bench_c_native and bench/cpu_backend.py time."""
    from mujoco import rollout
    spec, _ = build_spec(subject, Environment(), native_contacts=True)
    m = spec.compile()
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    d = mujoco.MjData(m)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.zeros((n_batch, size))
    rng = np.random.default_rng(0)
    for i in range(n_batch):
        mujoco.mj_resetData(m, d)
        d.qvel[3:6] = rng.normal(0, 1.0, 3)
        mujoco.mj_getState(m, d, state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    rollout.rollout(m, datas, state, nstep=10)
    return m, datas, state


def bench_c_native(subject, n_batch, n_steps, nthread, repeats=1):
    """Best of ``repeats`` calls (the same initial states each time, as for MJX)."""
    from mujoco import rollout
    m, datas, state = c_native_setup(subject, n_batch, nthread)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        rollout.rollout(m, datas, state, nstep=n_steps)
        times.append(time.perf_counter() - t0)
    return n_batch * n_steps / min(times)


def cpu_model() -> str:
    """The CPU's model name (lscpu's "Model name", from /proc/cpuinfo on Linux)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine():
    dev = jax.devices()[0]
    return (f"{platform.node()}: {os.cpu_count()} CPU cores ({cpu_model()}), mujoco {mujoco.__version__}, "
            f"JAX {jax.__version__} on {jax.default_backend()} ({dev.device_kind})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", default="16,64")
    ap.add_argument("--duration", type=float, default=0.5, help="simulated seconds per fall")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--c-steps", type=int, default=2000)
    ap.add_argument("--results", default=str(Path(__file__).with_name("RESULTS.md")))
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    subject = Subject(1.75, 75.0, "male")
    sc = Scenario(subject, Environment(), 5e-4)
    mx = mjx.put_model(sc.model.mj_model)
    n_steps = int(round(args.duration / sc.model.dt))
    # baselines first, each figure printed as it comes (a run cut short still has them)
    c_same = bench_c_same_laws(sc, args.c_steps)
    print(f"C-same-laws: {c_same:,.0f} steps/s", flush=True)
    ncpu = os.cpu_count() or 1
    n_c = max(4 * ncpu, 16)
    c_native = bench_c_native(subject, n_c, n_steps, ncpu, args.repeats)
    print(f"C-native: {c_native:,.0f} steps/s ({ncpu} threads, {n_c} falls)", flush=True)
    rows = []
    for b in args.batches.split(","):
        rows.append(bench_mjx(sc, mx, int(b), n_steps, args.repeats))
        print(rows[-1], f"x_C_native {rows[-1]['steps_per_s'] / c_native:.3g}", flush=True)
    df = pd.DataFrame(rows)
    df["x_C_same_laws"] = df["steps_per_s"] / c_same
    df["x_C_native_all_cores"] = df["steps_per_s"] / c_native
    cmd = "python " + " ".join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])
    text = (f"\n## sweep throughput, {dt.date.today().isoformat()}\n\n"
            f"- machine: {machine()}\n- command: `{cmd}`\n"
            f"- model: 32 DoF, 15 ellipsoids, seed Table 5 self-contacts + floor, all reductions on; "
            f"dt 0.5 ms, {n_steps} steps per fall, float32\n"
            f"- baseline C-same-laws (MuJoCo C + the same jitted laws, 1 thread): {c_same:,.0f} steps/s\n"
            f"- baseline C-native (mujoco.rollout, native contacts/limits, {ncpu} threads, {n_c} falls, "
            f"best of {max(1, args.repeats)}): {c_native:,.0f} steps/s\n\n"
            f"```\n{df.to_string(index=False, float_format=lambda v: f'{v:.4g}')}\n```\n")
    print(text)
    if not args.no_write:
        with open(args.results, "a", encoding="utf-8") as f:
            f.write(text)


if __name__ == "__main__":
    main()
