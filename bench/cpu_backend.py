"""CPU backends, same process, same machine, same falls: simulated steps/s of

* ``native``: fallsweep.physics.native.rollouts_native (MuJoCo C + the seed's laws compiled,
  float64, lanes across all cores; reductions folded per block by the jitted JAX reductions),
  also on one thread;
* ``mjx``: fallsweep.physics.batch.rollouts on the CPU (float32, one compiled batch);
* ``C-rollout``: ``mujoco.rollout`` on all cores with the exported MJCF (native ellipsoid
  contacts, joint limits and linear springs instead of the seed's laws; the baseline of issue #7,
  built by bench/sweep_throughput.c_native_setup; before 2026-12-16 its joint limits were 57.3x
  too tight, issue 13);

and the agreement of native and MJX on the same falls (head peak force, final segment positions,
status; the tolerances of tests/test_native.py::test_native_matches_mjx_float32).

    python bench/cpu_backend.py                      # batch 64, 1.5 s falls
    python bench/cpu_backend.py --batch 64 --duration 1.0 --no-write

Appends a section to bench/RESULTS.md (date, machine, command, table, ratios, agreement).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
from mujoco import mjx  # noqa: E402

from fallsweep import Environment, Subject  # noqa: E402
from fallsweep.physics.batch import rollouts  # noqa: E402
from fallsweep.physics.native import rollouts_native  # noqa: E402
from fallsweep.scenario import Scenario  # noqa: E402
from sweep_throughput import machine  # noqa: E402

#: per-fall agreement tolerances (tests/test_native.py::test_native_matches_mjx_float32)
HEAD_PEAK_RTOL = 0.05
FINAL_POS_TOL_M = 0.03
#: per-fall agreement with MJX in float64 (same arithmetic up to rounding)
F64_HEAD_RTOL = 1e-4
F64_POS_TOL_M = 1e-4


def reference_falls(n: int, seed: int = 0) -> pd.DataFrame:
    """Standing falls that all reach the floor within ~1 s: a rigid tip (1.5-2.5 rad/s about a
    random horizontal axis) plus a push of 50-500 N in a random direction."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n)
    w = rng.uniform(1.5, 2.5, n)
    return pd.DataFrame(dict(
        sample_id=np.arange(n), wx_radps=-w * np.sin(az), wy_radps=w * np.cos(az),
        push_force_N=rng.uniform(50, 500, n), push_azimuth_deg=np.rad2deg(az),
        push_t0_s=0.05, push_duration_s=0.2, push_segment="upper_torso"))


def timed(fn):
    """(result, wall s, process CPU s): the CPU time of all the process's threads, a measure
    of the work that other jobs on a shared machine do not inflate as much as wall time."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def bench_mjx(sc, mx, inputs, n_steps):
    run = lambda: jax.block_until_ready(rollouts(sc.static, mx, inputs, n_steps, sc.head, sc.torso))
    _, t_first, _ = timed(run)                         # compiles
    out, wall, cpu = timed(run)
    return wall, cpu, t_first, {k: np.asarray(v) for k, v in out.items()}


def bench_native(sc, inputs, n_steps, threads):
    # build the library and compile the reductions' block (the block shape of the timed call)
    rollouts_native(sc.static, sc.model, inputs, min(200, n_steps), sc.head, sc.torso, threads=threads)
    out, wall, cpu = timed(lambda: rollouts_native(sc.static, sc.model, inputs, n_steps, sc.head,
                                                   sc.torso, threads=threads))
    return wall, cpu, out


def bench_c_rollout(subject, batch, n_steps, nthread):
    """bench/sweep_throughput.bench_c_native's baseline (same model, states and call), with the
    rollout call alone timed in wall and CPU time."""
    from mujoco import rollout
    from sweep_throughput import c_native_setup
    m, datas, state = c_native_setup(subject, batch, nthread)
    _, wall, cpu = timed(lambda: rollout.rollout(m, datas, state, nstep=n_steps))
    return wall, cpu


def agreement(res_a, res_b, head):
    """Per-fall differences of two runs of the same falls, and their mean head peaks."""
    pa, pb = res_a["peak_force"][:, head], res_b["peak_force"][:, head]
    rel = np.abs(pa - pb) / np.maximum(pb, 1.0)
    dpos = np.abs(res_a["xipos"] - res_b["xipos"]).max(axis=(1, 2))
    same = res_a["status"] == res_b["status"]
    ok = (rel <= HEAD_PEAK_RTOL) & (dpos <= FINAL_POS_TOL_M) & same
    return dict(frac_within_tol=float(ok.mean()), head_peak_rel_median=float(np.median(rel)),
                head_peak_rel_max=float(rel.max()), final_pos_median_m=float(np.median(dpos)),
                final_pos_max_m=float(dpos.max()), status_same=float(same.mean()),
                head_peak_mean_a_kN=float(pa.mean() / 1e3), head_peak_mean_b_kN=float(pb.mean() / 1e3))


def mjx_float64(sc, mx64, inputs, n_steps):
    """The MJX fall (batch.rollout: the adaptive step and the reductions) in float64 on the
    same falls: head-peak environment force and final segment positions."""
    from fallsweep.physics.batch import rollout

    def one(inp):
        res, _ = rollout(sc.static, mx64, inp, n_steps, 0, sc.head, sc.torso)
        return dict(peak_force=res["peak_force"], xipos=res["xipos"])

    assert jax.config.jax_enable_x64
    f64 = lambda a: (np.asarray(a, np.float64) if np.issubdtype(np.asarray(a).dtype, np.floating)
                     else np.asarray(a))
    out = jax.jit(jax.vmap(one))(jax.tree_util.tree_map(f64, inputs))
    return {k: np.asarray(v) for k, v in out.items()}


def run_float64_subprocess(n_ref, batch, duration):
    """mjx_float64 on the first n_ref reference falls, in a process with JAX_ENABLE_X64=1
    (jax.enable_x64 as a context manager leaks dtypes between traces in JAX 0.10)."""
    import pickle
    import subprocess
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res64.pkl"
        env = dict(os.environ, JAX_ENABLE_X64="1")
        subprocess.run([sys.executable, __file__, "--f64-worker", str(out), "--ref64", str(n_ref),
                        "--batch", str(batch), "--duration", str(duration)], check=True, env=env)
        with open(out, "rb") as f:
            return pickle.load(f)


def scenario():
    return Scenario(Subject(1.75, 75.0, "male"), Environment(), 5e-4)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--duration", type=float, default=1.5, help="simulated seconds per fall")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--ref64", type=int, default=16, help="falls also run on float64 MJX")
    ap.add_argument("--results", default=str(Path(__file__).with_name("RESULTS.md")))
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--f64-worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    sc = scenario()
    subject = sc.subject0
    n_steps = int(round(args.duration / sc.model.dt))
    if args.f64_worker:                              # child of run_float64_subprocess
        import pickle
        inputs = sc.inputs(reference_falls(args.batch)[:args.ref64])
        res = mjx_float64(sc, mjx.put_model(sc.model.mj_model), inputs, n_steps)
        with open(args.f64_worker, "wb") as f:
            pickle.dump(res, f)
        return 0
    B = args.batch
    inputs = sc.inputs(reference_falls(B))
    ncpu = len(os.sched_getaffinity(0))
    steps = B * n_steps
    load0 = os.getloadavg()[0]

    # MJX first (compile), then native and C-rollout alternately; the best of the repeats
    mx = mjx.put_model(sc.model.mj_model)
    t_mjx, cpu_mjx, t_first, res_j = bench_mjx(sc, mx, jax.device_put(inputs), n_steps)
    n_ref = min(B, args.ref64)
    t0 = time.perf_counter()
    res_64 = run_float64_subprocess(n_ref, B, args.duration) if n_ref else None
    t_64 = time.perf_counter() - t0
    runs = {"native": [], "native-1": [], "C-rollout": []}
    for _ in range(args.repeats):
        wall, cpu, res_n = bench_native(sc, inputs, n_steps, None)
        runs["native"].append((wall, cpu))
        runs["native-1"].append(bench_native(sc, inputs, n_steps, 1)[:2])
        runs["C-rollout"].append(bench_c_rollout(subject, B, n_steps, ncpu))
    best = {k: min(v) for k, v in runs.items()}
    df = pd.DataFrame([dict(backend="native", threads=ncpu, wall_s=best["native"][0], cpu_s=best["native"][1]),
                       dict(backend="native", threads=1, wall_s=best["native-1"][0], cpu_s=best["native-1"][1]),
                       dict(backend="mjx", threads=ncpu, wall_s=t_mjx, cpu_s=cpu_mjx),
                       dict(backend="C-rollout", threads=ncpu, wall_s=best["C-rollout"][0], cpu_s=best["C-rollout"][1])])
    df.insert(1, "batch", B)
    df["steps_per_s"] = steps / df["wall_s"]
    df["steps_per_cpu_s"] = steps / df["cpu_s"]
    c_roll = float(df.steps_per_s.iloc[3])
    df["x_C_rollout"] = df["steps_per_s"] / c_roll
    df["x_C_rollout_cpu"] = df["steps_per_cpu_s"] / float(df.steps_per_cpu_s.iloc[3])
    df["x_mjx"] = df["steps_per_s"] / float(df.steps_per_s.iloc[2])

    ag = agreement(res_n, res_j, sc.head)
    mean_rel = abs(ag["head_peak_mean_a_kN"] - ag["head_peak_mean_b_kN"]) / max(ag["head_peak_mean_b_kN"], 1e-9)
    ok32 = mean_rel <= HEAD_PEAK_RTOL and ag["status_same"] >= 0.9
    if res_64 is not None:
        h = sc.head
        p64 = res_64["peak_force"][:, h]
        rel64 = float(np.max(np.abs(res_n["peak_force"][:n_ref, h] - p64) / np.maximum(p64, 1.0)))
        pos64 = float(np.abs(res_n["xipos"][:n_ref] - res_64["xipos"]).max())
        ok64 = rel64 <= F64_HEAD_RTOL and pos64 <= F64_POS_TOL_M
    passed = bool(ok32 and (res_64 is None or ok64))
    cmd = "python " + " ".join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])
    fmt = lambda v: f"{v:.4g}"
    ag_txt = ", ".join(f"{k} {fmt(v)}" for k, v in ag.items())
    text = (f"\n## CPU backends: native vs MJX vs MuJoCo C, {dt.date.today().isoformat()}\n\n"
            f"- machine: {machine()} (shared with other jobs: timings are the best of "
            f"{args.repeats}, native and C-rollout alternating; 1-min load average "
            f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end)\n- command: `{cmd}`\n"
            f"- falls: {B} standing falls (rigid tip 1.5-2.5 rad/s + push 50-500 N, random "
            f"direction), {args.duration:g} s = {n_steps} steps at dt 0.5 ms, all reductions on; "
            f"same inputs for native and MJX (MJX first call incl. compile {t_first:.0f} s, not counted)\n"
            f"- baseline C-rollout: mujoco.rollout, exported MJCF with native contacts/limits/"
            f"springs, {ncpu} threads: {c_roll:,.0f} steps/s\n"
            f"- columns: wall time of the call, process CPU time (all threads), steps per wall "
            f"second and per CPU second (x_*_cpu: at equal CPU time, the fair ratio when other "
            f"jobs share the cores)\n\n"
            f"```\n{df.to_string(index=False, float_format=fmt)}\n```\n\n"
            f"- native vs MJX float32, all {B} falls (a = native, b = MJX; per fall within tol = "
            f"head peak within {HEAD_PEAK_RTOL:.0%}, final segment positions within "
            f"{FINAL_POS_TOL_M} m, same status): {ag_txt}; check mean head peak within "
            f"{HEAD_PEAK_RTOL:.0%} ({mean_rel:.2%}) and status same >= 90 %: "
            f"{'pass' if ok32 else 'FAIL'}\n")
    if res_64 is not None:
        text += (f"- native vs MJX float64 (the same mjx_step with jax x64, first {n_ref} falls, "
                 f"{t_64:.0f} s incl. compile): max head-peak difference {rel64:.2g} relative, max "
                 f"final segment position difference {pos64:.2g} m (native results are float32: "
                 f"~1e-7); check <= {F64_HEAD_RTOL:g} and <= {F64_POS_TOL_M:g} m: "
                 f"{'pass' if ok64 else 'FAIL'}\n")
    text += f"- overall: {'PASS' if passed else 'FAIL'}\n"
    print(text)
    if not args.no_write:
        with open(args.results, "a", encoding="utf-8") as f:
            f.write(text)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
