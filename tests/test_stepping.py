"""The adaptive step (fallsweep.physics.stepping, docs/decisions.md T1-T6) against fine fixed
steps, engine against engine in float64, and the refused steps.

Cheap versions of bench/convergence.py (which runs the seven reference falls against 2^-16 and
2^-17 s with Richardson extrapolation): a head impact (seed Table 6 scenario 4's nominal fall)
and a flat back impact, adaptive against a fixed 2^-16 s step, on the native backend."""

import os
import pickle
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from conftest import lying_supine_qpos
from fallsweep import space as space_mod
from fallsweep.config import ConfigError, load_config
from fallsweep.engine import Engine
from fallsweep.physics import dynamics, native, rollout, stepping
from fallsweep.physics.batch import FallInputs

ROOT = Path(__file__).resolve().parents[1]
S4 = ROOT / "configs" / "validation" / "scenario4.toml"
S4_NOMINAL = ["plan=grid", "n_samples=1", "chunk_size=1", "backend=native",
              "space.pitch_deg=2.0", "space.wy_radps=0.8", "space.ground_stiffness_scale=0.5",
              "simulation.duration_s=1.0"]
H16 = 2.0 ** -16


def _s4(*extra):
    cfg = load_config(S4, S4_NOMINAL + list(extra))
    eng = Engine.of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    n = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    return eng.run_chunk(rows, 1, n).iloc[0]


@pytest.fixture(scope="module")
def s4():
    return _s4(), _s4("simulation.scheme=fixed", f"simulation.dt_s={H16}")


def test_head_impact_matches_a_fine_fixed_step(s4):
    """Head peak within 1 %, HIC15 within 2 %, head impact speed within 1 % of the 2^-16 s
    fixed step (measured: +0.25 %, +0.6 %, 0.0 %), in under a quarter of its steps."""
    ad, fx = s4
    assert fx["injury.head.peak_force_N"] > 10e3                  # a real head impact
    assert ad["injury.head.peak_force_N"] == pytest.approx(fx["injury.head.peak_force_N"], rel=0.01)
    assert ad["injury.hic15"] == pytest.approx(fx["injury.hic15"], rel=0.02)
    assert ad["impact.head.speed_mps"] == pytest.approx(fx["impact.head.speed_mps"], rel=0.01)
    assert fx["steps.accepted"] == round(1.0 / H16) and fx["steps.rejected"] == 0
    assert ad["steps.accepted"] < 0.25 * fx["steps.accepted"]


def test_fixed_half_millisecond_step_is_what_the_adaptive_step_corrects(s4):
    """The earlier scheme (theta = 1, fixed 2^-11 s) reads the same head impact low, by several
    times the adaptive step's error: the error the adaptive step removes (docs/decisions.md
    T1).  Measured with the static friction of C9 (2026-12-17): -2.6 % against the adaptive
    step's -0.4 %; on the laws before C9 the same scheme read it 10-25 % low."""
    from fallsweep.scenario import scenario_of
    cfg = load_config(S4, S4_NOMINAL)
    sc = scenario_of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    old = sc.static._replace(adaptive=False, theta=1.0, dt=2.0 ** -11)
    r = native.rollouts_native(old, sc.model, sc.inputs(rows), 2048, sc.head, sc.torso)
    fine = s4[1]["injury.head.peak_force_N"]
    old_err = float(r["peak_force"][0, sc.head]) / fine - 1.0
    new_err = s4[0]["injury.head.peak_force_N"] / fine - 1.0
    assert -0.3 < old_err < -0.015 and abs(old_err) > 3.0 * abs(new_err), (old_err, new_err)


def test_flat_back_impact_matches_a_fine_fixed_step(floor_model):
    """A body lying face up dropped flat from 0.25 m: the upper and lower torso peaks within
    1 % of the 2^-16 s fixed step."""
    model = floor_model
    q = lying_supine_qpos(model)
    q[2] += 0.25
    inp = FallInputs(qpos=q, qvel=np.zeros(32), start_z=0.0, settle=0.0,
                     ctrl=dynamics.no_controls(q[7:]), params=dynamics.default_params(model),
                     body=rollout.model_body_fields(model))
    inp = jax.tree_util.tree_map(lambda a: np.asarray(a)[None], dynamics.canonical(inp))
    head, torso = model.segment_index("head"), model.segment_index("upper_torso")
    st = dynamics.static_of(model)
    fixed = st._replace(dt=H16, adaptive=False)
    a = native.rollouts_native(st, model, inp, int(round(0.5 / st.dt)), head, torso)
    f = native.rollouts_native(fixed, model, inp, int(round(0.5 / H16)), head, torso)
    for seg in ("upper_torso", "lower_torso"):
        g = model.segment_index(seg)
        assert f["peak_force"][0, g] > 1000.0
        assert a["peak_force"][0, g] == pytest.approx(f["peak_force"][0, g], rel=0.01), seg
    assert np.abs(a["xipos"][0] - f["xipos"][0]).max() < 0.005


_F64 = r"""
import pickle, sys
import jax, numpy as np
assert jax.config.jax_enable_x64
from mujoco import mjx
from fallsweep.physics.batch import rollout
job = pickle.load(open(sys.argv[1], "rb"))
inp = jax.tree_util.tree_map(lambda a: np.asarray(a, np.float64)
                             if np.issubdtype(np.asarray(a).dtype, np.floating) else a, job["inp"])
mx = mjx.put_model(job["model"])
res, _ = jax.jit(lambda m, i: rollout(job["static"], m, i, job["n"], 0, job["head"], job["torso"]))(mx, inp)
pickle.dump({k: np.asarray(v) for k, v in res.items()}, open(sys.argv[2], "wb"))
"""


def test_mjx_float64_and_native_take_the_same_adaptive_steps(tmp_path):
    """Scenario 4's nominal fall (head impact at 0.83 s) over 1.0 s: MJX in float64 and the C
    backend take the same steps and report the same head peak, HIC15 and final positions.
    Measured on the development VM: equal step counts, 1e-6 relative / 1e-6 m.  Two float64
    engines may still round differently (XLA's kernels against -ffp-contract=off C, and
    another CPU's), and an error estimate that lands on the tolerance can then flip one
    accept/reject decision, so the bounds allow a few different steps and their effect."""
    from fallsweep.scenario import scenario_of
    cfg = load_config(S4, S4_NOMINAL)
    sc = scenario_of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    inputs = sc.inputs(rows)
    n = int(round(1.0 / sc.static.dt))
    c = native.rollouts_native(sc.static, sc.model, inputs, n, sc.head, sc.torso)
    one = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], inputs)
    job, out = tmp_path / "job.pkl", tmp_path / "out.pkl"
    with open(job, "wb") as f:
        pickle.dump(dict(inp=one, model=sc.model.mj_model, static=sc.static, n=n, head=sc.head,
                         torso=sc.torso), f)
    env = dict(os.environ, JAX_ENABLE_X64="1", JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", _F64, str(job), str(out)], check=True, env=env, cwd=ROOT)
    with open(out, "rb") as f:
        j = pickle.load(f)
    assert abs(int(j["steps_accepted"]) - int(c["steps_accepted"][0])) <= 10
    assert abs(int(j["steps_rejected"]) - int(c["steps_rejected"][0])) <= 10
    assert float(j["peak_force"][sc.head]) == pytest.approx(float(c["peak_force"][0, sc.head]),
                                                            rel=1e-3)
    assert float(j["hic15"]) == pytest.approx(float(c["hic15"][0]), rel=3e-3)
    assert np.abs(np.asarray(j["xipos"]) - c["xipos"][0]).max() < 1e-3


@pytest.mark.parametrize("overrides, key", [
    (["simulation.dt_s=5e-3"], "simulation.dt_s"),
    (["simulation.dt_s=5e-5"], "simulation.dt_s"),
    (["simulation.scheme=fixed", "simulation.dt_s=5e-4"], "simulation.dt_s"),
    (["simulation.tolerance_m=1e-5"], "simulation.tolerance_m"),
    (["simulation.scheme=rk4"], "simulation.scheme"),
])
def test_steps_that_cannot_resolve_the_contacts_are_refused(overrides, key):
    with pytest.raises(ConfigError) as e:
        load_config(S4, overrides)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(key) and "allowed" in msg, msg


def test_event_ticks_are_the_same_in_float32_and_float64():
    """An event on a tick is on it in both precisions; off a tick, the next tick."""
    q = stepping.quantum(stepping.DT_MAX_S, stepping.LEVELS)
    for t in (0.0, 0.05, 0.1, 0.2, 0.3, 1.0 / 3.0, 12800 * q, 12800.5 * q):
        k32 = int(stepping.event_tick(np.float32(t), q))
        k64 = int(np.ceil(t / q - 1e-3))
        assert k32 == k64, t
