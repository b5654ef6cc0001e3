"""Where one attempted step's time goes on a GPU (issue 33 item 3).

    python bench/attempt_profile.py --batch 32768 --warm 1500 --reps 20 --out prof.json

Builds the quickstart scenario's chunk of ``--batch`` falls, advances it ``--warm`` attempts (the
falls are then in flight or landing, a typical mix), then times, each as its own jitted vmapped
program called ``--reps`` times on that state (the mean per call, after one warm-up call):

* ``attempt``: one whole attempt (``dynamics.mjx_step``) and the reductions' update;
* ``kinematics``: mjx.fwd_position + mjx.fwd_velocity;
* ``forces``: ``dynamics.applied_forces`` (joint laws, contact geometry and law, Jacobians, K, C);
* ``contact``: ``contact.evaluate`` alone;
* ``solve``: mjx.fwd_acceleration + mjx.full_m + the Cholesky solve of the step matrix;
* ``reductions``: ``reductions.update``;
* ``advance_k``: the sweep's advance program (``batch.chunk_advance``) for ``--reps`` attempts
  in one call (the while loop), per attempt.

Also counts the advance program's HLO: fusions, custom calls, while loops (kernels per
attempt), and, where the installed JAX can read its own traces, the top GPU kernels of a
jax.profiler trace of the advance program.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--warm", type=int, default=1500)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--trace-dir", default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()

    from mujoco import mjx
    from fallsweep import space as space_mod
    from fallsweep.config import load_config
    from fallsweep.physics import batch as B, contact as C, dynamics as D, reductions as red
    from fallsweep.scenario import scenario_of

    cfg = load_config(str(Path(__file__).resolve().parents[1] / "configs" / "quickstart.toml"),
                      [f"n_samples={a.batch}", f"chunk_size={a.batch}"])
    sc = scenario_of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    inp = jax.device_put(sc.inputs(rows))
    mx = mjx.put_model(sc.model.mj_model)
    st = sc.static
    n_steps = int(round(a.duration / st.dt))
    out = {"batch": a.batch, "device": str(jax.devices()[0]), "jax": jax.__version__}
    t0 = time.perf_counter()
    state = B.chunk_start(st, mx, inp, sc.head)
    state = B.advance_chunk(st, mx, inp, state, a.warm, n_steps, sc.head)
    jax.block_until_ready(state)
    out["warm_s"] = time.perf_counter() - t0
    end = B.end_ticks(st, n_steps)

    def timed(name, fn, *args):
        f = jax.jit(fn)
        t0 = time.perf_counter()
        r = f(*args)
        jax.block_until_ready(r)
        comp = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(a.reps):
            r = f(*args)
        jax.block_until_ready(r)
        dt = (time.perf_counter() - t0) / a.reps
        out[name] = {"ms": dt * 1e3, "compile_s": comp}
        print(f"{name:12s} {dt * 1e3:9.3f} ms   (compile {comp:.1f} s)", flush=True)
        return r

    def per_lane(f):
        return jax.vmap(f)

    def attempt(inp, s):
        m = B.with_body(mx, inp.body)
        d, o, acc, clock, anchor = D.mjx_step(st, m, s.d, inp.params, inp.ctrl, s.clock, end, s.anchor)
        return d.qpos, clock.ticks, anchor

    def kin(inp, s):
        m = B.with_body(mx, inp.body)
        d = mjx.fwd_velocity(m, mjx.fwd_position(m, s.d))
        return d

    dk = timed("kinematics", per_lane(kin), inp, state)

    def forces(inp, s, d):
        m = B.with_body(mx, inp.body)
        return D.applied_forces(st, inp.params, inp.ctrl, d.time, d.qpos, d.qvel, d.geom_xpos,
                                d.geom_xmat, m.geom_size, m.body_mass, d.xpos, d.xmat, d.xipos,
                                d.cvel, d.subtree_com, d.cdof, s.clock.ticks, None, s.anchor)

    qf = timed("forces", per_lane(forces), inp, state, dk)

    def contact(inp, s, d):
        m = B.with_body(mx, inp.body)
        g = jnp.asarray(st.geom_ids)
        b = jnp.asarray(st.body_ids)
        return C.evaluate(d.geom_xpos[g], d.geom_xmat[g].reshape(-1, 3, 3), m.geom_size[g],
                          m.body_mass[b], d.xipos[b], d.cvel[b], d.subtree_com[1],
                          inp.params.scene, inp.params.env_law, inp.params.self_law,
                          jnp.asarray(st.pairs), 5e-4, inp.params.pair_offset_m,
                          inp.params.env_mask, 1e-3, s.anchor)

    timed("contact", per_lane(contact), inp, state, dk)

    def solve(inp, d, qfrc, xfrc, K, Cm):
        m = B.with_body(mx, inp.body)
        d = mjx.fwd_acceleration(m, d.replace(qfrc_applied=qfrc, xfrc_applied=xfrc))
        h = 2.0 ** -13
        M = mjx.full_m(m, d) + jnp.diag(0.5 * h * m.dof_damping) + 0.5 * h * Cm + 0.25 * h * h * K
        rhs = d.qfrc_smooth - 0.5 * h * (K @ d.qvel)
        return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), rhs)

    timed("solve", per_lane(solve), inp, dk, qf[0], qf[1], qf[3], qf[4])

    def reduce(s, out_):
        return red.update(s.c, s.clock.ticks, sc.head, 0, out_.env_force_N, out_.env_depth_m,
                          out_.floor_depth_m, s.last.xipos, s.last.com_vel, s.last.ang_vel,
                          s.last.head_xmat, red.grid_of(st), 0.0)

    timed("reductions", per_lane(reduce), state, qf[2])
    timed("attempt", per_lane(attempt), inp, state)

    # the advance program itself, reps attempts in one call
    s2 = jax.tree_util.tree_map(lambda x: x.copy(), state)
    t0 = time.perf_counter()
    s2 = B.advance_chunk(st, mx, inp, s2, a.reps, n_steps, sc.head)
    jax.block_until_ready(s2)
    t1 = time.perf_counter()
    s2 = B.advance_chunk(st, mx, inp, s2, 10 * a.reps, n_steps, sc.head)
    jax.block_until_ready(s2)
    dt = (time.perf_counter() - t1) / (10 * a.reps)
    out["advance_k"] = {"ms_per_attempt": dt * 1e3, "first_call_s": t1 - t0}
    print(f"advance_k    {dt * 1e3:9.3f} ms per attempt", flush=True)

    try:
        hlo = B.lower_rollouts(st, mx, inp, sc.head).compile().as_text()
        out["hlo"] = {"fusion": hlo.count(" fusion("), "custom_call": hlo.count("custom-call("),
                      "while": hlo.count(" while("), "chars": len(hlo)}
        import re
        out["hlo"]["custom_call_targets"] = sorted(set(re.findall(r'custom_call_target="([^"]+)"', hlo)))
        print("hlo", out["hlo"], flush=True)
    except Exception as e:  # pragma: no cover
        out["hlo"] = repr(e)

    if a.trace_dir:
        try:
            jax.profiler.start_trace(a.trace_dir)
            s2 = B.advance_chunk(st, mx, inp, s2, a.reps, n_steps, sc.head)
            jax.block_until_ready(s2)
            jax.profiler.stop_trace()
            from jax._src.lib import _profile_data  # noqa: F401
            pd_ = jax.profiler.ProfileData.from_file(str(next(Path(a.trace_dir).rglob("*.xplane.pb"))))
            agg = {}
            for plane in pd_.planes:
                if "GPU" not in plane.name:
                    continue
                for line in plane.lines:
                    for ev in line.events:
                        k = ev.name[:80]
                        n_, tot = agg.get(k, (0, 0.0))
                        agg[k] = (n_ + 1, tot + ev.duration_ns)
            top = sorted(agg.items(), key=lambda kv: -kv[1][1])[:40]
            out["kernels"] = [{"name": k, "count": n_, "ms": t / 1e6} for k, (n_, t) in top]
            out["kernels_total"] = {"distinct": len(agg), "launches": sum(v[0] for v in agg.values()),
                                    "ms": sum(v[1] for v in agg.values()) / 1e6}
            for r in out["kernels"][:25]:
                print(f"  {r['ms']:9.2f} ms {r['count']:6d}x {r['name']}")
            print("kernels", out["kernels_total"])
        except Exception as e:
            out["trace_error"] = repr(e)
            print("trace:", repr(e))
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
