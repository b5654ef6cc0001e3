"""Native (MuJoCo C, float64) backend: the same physics as the MJX path.

* against reference_c.CStepper (MuJoCo C + the JAX laws, both float64): the laws are ported
  exactly -> max |qpos| difference over 0.2 s below QPOS_TOL_C;
* against the float32 MJX rollout over 1.5 s: head peak force within 5 %, final segment
  positions within 0.03 m, the same status (test_native_matches_mjx_float32);
* lanes of different statures in one batch, block size, and the missing-compiler error;
* the buffer layouts shared with the C code are Python's tables, checked against the compiled
  library; the build cache is a user cache directory, keyed by source and compiler, atomic.
(The forces, law by law: tests/test_native_forces.py.)
"""

import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import jax
import mujoco
import numpy as np
import pandas as pd
import pytest

from conftest import TEST_DURATION_S, TEST_EVERY, lying_supine_qpos
from fallsweep import Environment, Subject
from fallsweep import native as native_lib
from fallsweep.body.contacts import ENVIRONMENT_CONTACT
from fallsweep.physics import dynamics, native, rollout
from fallsweep.physics.batch import FallInputs
from fallsweep.scenario import Scenario

#: native vs CStepper, float64 both, same laws: max |qpos| difference over 0.2 s (m, rad)
QPOS_TOL_C = 1e-8


def _inputs(model, qpos, qvel, params=None, ctrl=None, settle=False):
    """Batched (1 fall) FallInputs as rollout.simulate builds them (float32 leaves)."""
    params = dynamics.default_params(model) if params is None else params
    ctrl = dynamics.no_controls() if ctrl is None else ctrl
    inp = FallInputs(qpos=np.asarray(qpos), qvel=np.asarray(qvel),
                     start_z=model.environment.standing_height_m, settle=float(settle),
                     ctrl=ctrl, params=params, body=rollout.model_body_fields(model))
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[None], dynamics.canonical(inp))


def _stack(*inps):
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *inps)


_ORACLE = r"""
import pickle, sys, types
import mujoco, numpy as np
import jax
from fallsweep.physics.reference_c import CStepper
job = pickle.load(open(sys.argv[1], "rb"))
assert jax.config.jax_enable_x64
out = []
for lane in job["lanes"]:
    m = mujoco.MjModel.from_binary_path(lane["mjb"])
    to64 = lambda a: jax.numpy.asarray(a)
    st = CStepper(types.SimpleNamespace(mj_model=m), jax.tree_util.tree_map(to64, lane["params"]),
                  jax.tree_util.tree_map(to64, lane["ctrl"]), job["static"])
    st.reset(lane["qpos"], lane["qvel"])
    q = [st.d.qpos.copy()]
    for _ in range(job["n_steps"]):
        st.step()
        q.append(st.d.qpos.copy())
    out.append(np.array(q))
pickle.dump(out, open(sys.argv[2], "wb"))
"""


def _cstepper_float64(nb, inputs, static, n_steps, tmp_path):
    """qpos trajectories (B x (T + 1, nq)) of reference_c.CStepper in float64, each lane on its
    own model (the native batch's MjModel copy with the lane's BodyFields).  Run in a
    subprocess with JAX_ENABLE_X64=1: jax.enable_x64 as a context manager leaks int64 into
    later float32 traces in this JAX version (0.10)."""
    lanes = []
    for i in range(nb.n):
        one = jax.tree_util.tree_map(lambda a: np.asarray(a)[i], inputs)
        f64 = lambda a: a.astype(np.float64) if np.issubdtype(a.dtype, np.floating) else a
        path = tmp_path / f"lane{i}.mjb"
        mujoco.mj_saveModel(nb.models[i], str(path), None)
        lanes.append(dict(mjb=str(path), params=jax.tree_util.tree_map(f64, one.params),
                          ctrl=jax.tree_util.tree_map(f64, one.ctrl), qpos=nb.qpos[i],
                          qvel=nb.qvel[i]))
    job, res = tmp_path / "job.pkl", tmp_path / "out.pkl"
    with open(job, "wb") as f:
        pickle.dump(dict(lanes=lanes, static=static, n_steps=n_steps), f)
    env = dict(os.environ, JAX_ENABLE_X64="1", JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", _ORACLE, str(job), str(res)], check=True, env=env,
                   cwd=Path(__file__).resolve().parents[1])
    with open(res, "rb") as f:
        return pickle.load(f)


def _compare_with_cstepper(model_for_static, static, inputs, n_steps, head, tmp_path):
    """Max |qpos| difference per lane between the native batch and CStepper (float64), each
    CStepper on the lane's own model fields; also the largest contact forces seen."""
    nb = native.NativeBatch(static, model_for_static, inputs, head)
    q_ref = _cstepper_float64(nb, inputs, static, n_steps, tmp_path)
    q_native = [nb.qpos]
    recs = []
    for _ in range(n_steps):
        recs.append(nb.split(nb.step(1)))
        q_native.append(nb.qpos)
    q_native = np.array(q_native)                        # (T + 1, B, nq)
    errs = np.array([np.abs(q_ref[i] - q_native[:, i]).max() for i in range(nb.n)])
    env = np.max([r["env_force"][:, 0] for r in recs], axis=0)       # (B, G)
    self_f = np.max([r["self_force"][:, 0] for r in recs], axis=0)
    return errs, env, self_f


def test_native_matches_cstepper_float64(floor_model, platform_model, tmp_path):
    """Contacts of every kind (platform, floor, wall, railing, self-contact), a push and a
    set-up drive: native and CStepper agree to QPOS_TOL_C over 0.2 s."""
    n = int(round(0.2 / floor_model.dt))
    static = dynamics.static_of(platform_model, adaptive=False)
    torso = platform_model.segment_index("upper_torso")
    dof = {name: i for i, name in enumerate(platform_model.dof_names)}
    # A: standing on the platform, pushed forward, right arm driven up, left knee bent
    q0 = platform_model.standing_qpos()
    target = q0[7:].copy()
    target[dof["r_shoulder_flexion"]] = np.deg2rad(80.0)
    target[dof["l_knee_flexion"]] = np.deg2rad(40.0)
    mask = np.zeros(26)
    mask[[dof["r_shoulder_flexion"], dof["l_knee_flexion"]]] = 1.0
    ctrl = dynamics.no_controls(q0[7:])._replace(
        push_segment=torso, push_force_N=np.array([400.0, 50.0, 0.0]),
        push_point_m=np.array([0.0, 0.0, 0.1]), push_t0_s=0.02, push_duration_s=0.1,
        drive_mask=mask, drive_target_rad=target, drive_duration_s=0.12)
    a = _inputs(platform_model, q0, np.zeros(32), ctrl=ctrl, settle=True)
    # B: lying face up just above the floor, dropping onto it, arms driven into the torso
    # (self-contact), with the left hip locked
    qb = lying_supine_qpos(floor_model)
    qb[2] += 0.03
    vb = np.zeros(32)
    vb[2] = -0.8
    tb = qb[7:].copy()
    mb = np.zeros(26)
    for s in ("r_", "l_"):
        tb[dof[s + "shoulder_abduction"]] = np.deg2rad(-25.0)
        mb[dof[s + "shoulder_abduction"]] = 1.0
    lock = np.zeros(26)
    lock[dof["l_hip_flexion"]] = 1.0
    ctrl_b = dynamics.no_controls(qb[7:])._replace(drive_mask=mb, drive_target_rad=tb,
                                                   drive_duration_s=0.2, lock_mask=lock)
    b = _inputs(floor_model, qb, vb, ctrl=ctrl_b)
    # C, D: tipping forward into a wall, into a railing (scene params are per fall)
    # (the feet hold on the floor, decision C9: the railing lane tips faster to hit hard)
    lanes = []
    for scene, pitch_rate in ((dict(wall_on=1.0, wall_x_m=0.32), 2.5),
                              (dict(railing_on=1.0, railing_x_m=0.22, railing_z_m=1.05,
                                    railing_radius_m=0.03), 3.5)):
        vc = np.zeros(32)
        vc[4] = pitch_rate
        pc = dynamics.default_params(floor_model, env_law=ENVIRONMENT_CONTACT)  # rigid: a hard hit
        pc = pc._replace(scene=pc.scene._replace(**scene))
        lanes.append(_inputs(floor_model, floor_model.standing_qpos(), vc, params=pc))
    inputs = _stack(a, b, *lanes)
    errs, env, self_f = _compare_with_cstepper(platform_model, static, inputs, n,
                                               platform_model.segment_index("head"), tmp_path)
    # the contacts the test means to cover did act
    assert env[0].max() > 300.0                 # feet on the platform
    assert env[1].max() > 1000.0                # the back on the floor
    assert self_f[1].max() > 1.0                # arms against the torso
    assert env[2, floor_model.segment_index("head")] > 1000.0       # head on the wall
    assert env[3, floor_model.segment_index("central_torso")] > 1000.0  # chest on the railing
    assert errs.max() < QPOS_TOL_C, errs


def test_native_matches_mjx_float32(floor_model):
    """Float32 MJX vs float64 native, three standing falls (forward, backward, sideways) with a
    head impact, over TEST_DURATION_S = 1.5 s (one MJX compile, shared with test_engines).
    Tolerances: head peak force within 5 % relative, final segment CoM positions within 0.03 m,
    the same status, and over the first 0.1 s max |qpos| difference below 5e-4 (m, rad).
    Measured (2026-12, CPU): 0.3 %, 0.6 mm and 4e-5 before the friction entered the step matrix
    (decision T11), 1.2e-4 since (a forward fall whose feet slip and stick in the first
    50 ms; float64 MJX and C agree to 1e-6 over the same steps, tests/test_stepping.py);
    float32 and float64 trajectories separate chaotically after impacts in general, so the
    margins are wide and the check is on what a sweep reports."""
    model = floor_model
    static = dynamics.static_of(model)
    fixed = dynamics.static_of(model, adaptive=False)
    head, torso = model.segment_index("head"), model.segment_index("upper_torso")
    params = dynamics.default_params(model)
    rng = np.random.default_rng(11)
    cases = []
    for wy, wx in ((2.0, 0.0), (-1.8, 0.3), (0.4, 1.6)):     # forward, backward, sideways
        v = np.zeros(32)
        v[3], v[4] = wx, wy
        v[6:] = rng.normal(0, 0.2, 26)
        cases.append(v)
    n = int(round(TEST_DURATION_S / model.dt))
    n = (n // TEST_EVERY) * TEST_EVERY
    q0 = model.standing_qpos()
    inputs = _stack(*[_inputs(model, q0, v, params, settle=True) for v in cases])
    res_n = native.rollouts_native(static, model, inputs, n, head, torso)
    # the early trajectories on the same fixed steps (the adaptive engines are compared by
    # what they report, below)
    nb = native.NativeBatch(fixed, model, inputs, head)
    early = int(round(0.1 / model.dt)) // TEST_EVERY
    q_early = []
    for _ in range(early):
        q_early.append(nb.qpos)
        nb.step(TEST_EVERY, record=False)
    for i, v in enumerate(cases):
        res_j, _ = rollout.simulate(model, q0, v, params, dynamics.no_controls(),
                                    TEST_DURATION_S, every=TEST_EVERY, settle=True)
        _, traj = rollout.simulate(model, q0, v, params, dynamics.no_controls(),
                                   0.1, every=TEST_EVERY, settle=True, static=fixed)
        qj = np.asarray(traj.qpos, float)[:early]
        assert np.abs(qj - np.array(q_early)[:, i]).max() < 5e-4
        pj, pn = float(res_j["peak_force"][head]), float(res_n["peak_force"][i, head])
        assert pj > 1000.0 and pn > 1000.0, (pj, pn)          # the head did hit the floor
        assert abs(pn - pj) <= 0.05 * pj, (i, pn, pj)
        dpos = np.abs(np.asarray(res_j["xipos"]) - res_n["xipos"][i]).max()
        assert dpos < 0.03, (i, dpos)
        assert int(res_j["status"]) == int(res_n["status"][i])
        assert res_n["qpos"].shape[1:] == np.shape(res_j["qpos"])


def test_lanes_with_different_statures(tmp_path):
    """Falls of 1.55 m / 50 kg and 1.95 m / 100 kg subjects in one batch: each lane steps its
    own BodyFields (CStepper on those fields agrees to QPOS_TOL_C over 0.05 s), a lane gives
    the same results alone as in the batch, and the results follow the statures."""
    sc = Scenario(Subject(1.75, 75.0, "male"), Environment(), 5e-4)
    rows = pd.DataFrame([dict(stature_m=1.55, mass_kg=50.0, push_force_N=300.0, push_t0_s=0.0,
                              push_duration_s=0.1, pitch_deg=3.0),
                         dict(stature_m=1.95, mass_kg=100.0, push_force_N=300.0, push_t0_s=0.0,
                              push_duration_s=0.1, pitch_deg=3.0)])
    inputs = sc.inputs(rows)
    errs, _, _ = _compare_with_cstepper(sc.model, sc.static._replace(adaptive=False), inputs,
                                        100, sc.head, tmp_path)
    assert errs.max() < QPOS_TOL_C, errs
    n = 600
    both = native.rollouts_native(sc.static, sc.model, inputs, n, sc.head, sc.torso)
    alone = native.rollouts_native(sc.static, sc.model,
                                   jax.tree_util.tree_map(lambda a: a[1:], inputs), n, sc.head,
                                   sc.torso)
    for k in ("qpos", "xipos", "peak_force", "head_peak_acc_g", "status"):
        np.testing.assert_array_equal(both[k][1], alone[k][0])
    z_head = both["xipos"][:, sc.head, 2]
    assert z_head[1] - z_head[0] > 0.3            # 0.4 m taller, still near upright at 0.3 s


def test_block_size_does_not_change_results(floor_model):
    model = floor_model
    static = dynamics.static_of(model)
    head, torso = model.segment_index("head"), model.segment_index("upper_torso")
    v = np.zeros(32)
    v[4] = 2.0
    inputs = _inputs(model, model.standing_qpos(), v, settle=True)
    a = native.rollouts_native(static, model, inputs, 450, head, torso, block=200)
    b = native.rollouts_native(static, model, inputs, 450, head, torso, block=450)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_missing_compiler_is_a_one_line_error(monkeypatch, tmp_path, floor_model):
    monkeypatch.setenv("FALLSWEEP_CACHE_DIR", str(tmp_path))    # nothing cached there
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(native_lib.shutil, "which", lambda name: None)
    monkeypatch.setattr(native_lib, "_LIBS", {})
    inputs = _inputs(floor_model, floor_model.standing_qpos(), np.zeros(32))
    with pytest.raises(native_lib.NativeBuildError) as e:
        native.NativeBatch(dynamics.static_of(floor_model), floor_model, inputs, 0)
    msg = str(e.value)
    assert "\n" not in msg and "no C compiler" in msg


def test_native_sweep_table_and_its_replay_are_exact(tmp_path):
    """backend = "native" runs the sweep on the C backend (run record says so), and replaying
    a row of that table reproduces it bit for bit with the native stepping."""
    from fallsweep.viz.replay import replay
    from fallsweep.sweep import run_sweep

    cfg = {"name": "native_sweep", "plan": "sobol", "n_samples": 5, "seed": 2, "chunk_size": 4,
           "backend": "native", "simulation": {"duration_s": 0.6},
           "space": {"push_force_N": {"range": [200.0, 500.0]}, "push_segment": "upper_torso"}}
    df = run_sweep(cfg, output_dir=tmp_path, progress=False)
    table = tmp_path / "native_sweep" / "results.parquet"
    from fallsweep.results import read_table
    assert read_table(table)[1]["backend"] == "native"
    assert len(df) == 5 and set(df["status"]) <= {"ok", "not_at_rest"}
    rp = replay(table, 4, every=7)
    assert rp.exact, rp.mismatches
    assert np.float32(rp.traj["qpos"][-1][0]) == df.iloc[4]["final.root.x_m"]
    from fallsweep.config import load_config
    dt = load_config(cfg).simulation.dt_s          # the largest step: the fall's end is on it
    assert rp.traj["time_s"][-1] <= round(0.6 / dt) * dt + 1e-9
    assert rp.traj["time_s"][-1] == pytest.approx(df.iloc[4]["sim.end_time_s"], abs=1e-6)


def _lane_spec(model):
    return native._lane_spec(_inputs(model, model.standing_qpos(), np.zeros(32)))


def test_layouts_are_pythons_and_checked_against_the_compiled_library(floor_model, monkeypatch):
    """fs_static, fs_lane and the record are laid out by native.py's tables alone (the C source
    defines none of them), the compiled library reports the same offsets, and check_layout
    names the field where Python and C disagree."""
    src = native_lib.SOURCE.read_text()
    assert not re.search(r"#define\s+(G|NH|NVMAX|NPMAX|R_\w+|FS_MAX_\w+)\b", src)
    assert not re.search(r"}\s*fs_(static|lane)\s*;", src)
    spec = _lane_spec(floor_model)
    lib = native.library(spec)                       # checks the layouts
    assert native.compiled_layout(lib) == native.expected_layout(spec)
    assert native.compiled_layout(lib)["record"][-1] == native.RECORD_SIZE
    # Python's side changed after the build: the check fails and says where
    swapped = dict(native.RECORD)
    swapped["env_depth"], swapped["floor_depth"] = swapped["floor_depth"], swapped["env_depth"]
    monkeypatch.setattr(native, "RECORD", swapped)
    with pytest.raises(RuntimeError, match="layout of record .*env_depth"):
        native.check_layout(lib, spec)
    monkeypatch.undo()
    short = tuple((n, 1 if n == "env_mask" else k) for n, k in spec)
    with pytest.raises(RuntimeError, match="layout of fs_lane"):
        native.check_layout(lib, short)
    moved = tuple(f for f in native._STATIC_SPEC if f[0] != "dt") + (("dt", "double", None),)
    monkeypatch.setattr(native, "_STATIC_SPEC", moved)
    native._static_ctype.cache_clear()
    try:
        with pytest.raises(RuntimeError, match="layout of fs_static"):
            native.check_layout(lib, spec)
    finally:
        monkeypatch.undo()
        native._static_ctype.cache_clear()
    native.check_layout(lib, spec)


def test_native_cache_is_a_user_cache_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("FALLSWEEP_CACHE_DIR", str(tmp_path / "fs"))
    assert native_lib.cache_dir() == tmp_path / "fs" / "native"
    monkeypatch.delenv("FALLSWEEP_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert native_lib.cache_dir() == tmp_path / "xdg" / "fallsweep" / "native"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/is/ignored")     # XDG base directory spec
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert native_lib.cache_dir() == tmp_path / "home" / ".cache" / "fallsweep" / "native"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert native_lib.cache_dir() == tmp_path / "home" / ".cache" / "fallsweep" / "native"
    checkout = Path(native_lib.__file__).resolve().parents[2]
    assert checkout not in native_lib.cache_dir().parents


def _fake_compilers(tmp_path):
    """Two executables that print different --version lines (never run as compilers)."""
    ccs = []
    for i in (1, 2):
        cc = tmp_path / f"cc{i}"
        cc.write_text(f"#!/bin/sh\necho fake-cc {i}\n")
        cc.chmod(0o755)
        ccs.append(str(cc))
    return ccs


def test_native_cache_is_keyed_by_source_and_compiler(tmp_path):
    cc1, cc2 = _fake_compilers(tmp_path)
    src = native_lib.SOURCE.read_text()
    a = native_lib.library_path(src, "3.3.0", cc1)
    assert native_lib.library_path(src, "3.3.0", cc1) == a
    assert native_lib.library_path(src + "\n", "3.3.0", cc1) != a        # source changed
    assert native_lib.library_path(src, "3.3.1", cc1) != a                # mujoco changed
    assert native_lib.library_path(src, "3.3.0", cc2) != a                # compiler changed


def test_native_build_is_atomic_and_reused(monkeypatch, tmp_path):
    """The library is compiled under a temporary name in the cache directory and renamed into
    place; a second build of the same source compiles nothing; without a compiler the cached
    build is used, and a changed source then fails with the no-compiler error."""
    monkeypatch.setenv("FALLSWEEP_CACHE_DIR", str(tmp_path / "cache"))
    cc1, _ = _fake_compilers(tmp_path)
    monkeypatch.setenv("CC", cc1)
    real_run = subprocess.run
    calls = []

    def fake_run(cmd, **kw):
        if cmd[-1] == "--version":
            return real_run(cmd, **kw)
        out = Path(cmd[cmd.index("-o") + 1])
        calls.append(out)
        assert out.parent.parent == native_lib.cache_dir() and out.parent.name.startswith(".")
        assert not (native_lib.cache_dir() / out.name).exists()    # the target: not yet
        out.write_bytes(b"built")
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(native_lib.subprocess, "run", fake_run)
    path = native_lib.build("/* header */")
    assert path.read_bytes() == b"built" and len(calls) == 1
    assert [p.name for p in native_lib.cache_dir().iterdir()] == [path.name]   # no leftovers
    assert native_lib.build("/* header */") == path and len(calls) == 1
    monkeypatch.delenv("CC")
    monkeypatch.setattr(native_lib.shutil, "which", lambda name: None)
    assert native_lib.build("/* header */") == path
    with pytest.raises(native_lib.NativeBuildError, match="no C compiler"):
        native_lib.build("/* another header */")


def test_a_lying_body_comes_to_rest_and_stays_at_rest(floor_model):
    """Rest (decision S5): a body laid face up on the floor (it settles: limbs and head drop
    onto the floor) is reported at rest, and between 1.5 s and 2.5 s no segment CoM moves by more
    than a few millimetres (float64, the native backend)."""
    static = dynamics.static_of(floor_model)
    q0 = lying_supine_qpos(floor_model)
    inp = _inputs(floor_model, q0, np.zeros(32), ctrl=dynamics.no_controls(q0[7:]), settle=True)
    inp = inp._replace(start_z=np.zeros(1, np.float32))
    head, torso = floor_model.segment_index("head"), floor_model.segment_index("upper_torso")
    out = {}
    for dur in (1.5, 2.5):       # the soft-tissue trunk (decision C8) settles in about 0.7 s
        n = int(round(dur / static.dt))
        out[dur] = native.rollouts_native(static, floor_model, inp, n, head, torso)
        assert int(out[dur]["status"][0]) == 0, dur                         # "ok"
        assert float(out[dur]["rest_time"][0]) < dur - 0.5
    moved = np.abs(np.asarray(out[2.5]["xipos"][0]) - np.asarray(out[1.5]["xipos"][0])).max()
    assert moved < 0.005
