"""The sweep engine: determinism, resume, batched vs single, online reductions vs a stored
trajectory, behaviour (push from behind -> prone; higher platform -> further landing).

All sweeps here share one compiled program: duration 2.0 s, chunks of 4 (the direct rollouts
run N_STEPS largest steps, the sweeps 2.0 s / 2^-11 s; the number is an argument of the same
program)."""

import jax
import numpy as np
import pandas as pd
import pytest
from mujoco import mjx

from fallsweep import space
from fallsweep.cli import main
from fallsweep.config import ConfigError, load_config
from fallsweep.physics.batch import rollout_recorded, rollouts
from fallsweep.physics.reductions import G0
from fallsweep.scenario import scenario_of
from fallsweep.sweep import SweepInterrupted, run_sweep

N_STEPS = 4000

PUSH = {
    "name": "push", "plan": "sobol", "n_samples": 8, "seed": 11, "chunk_size": 4,
    "simulation": {"duration_s": 2.0},
    "space": {"push_force_N": {"range": [150.0, 450.0]}, "push_azimuth_deg": {"range": [-20.0, 20.0]},
              "push_segment": "upper_torso", "push_t0_s": 0.05, "push_duration_s": 0.25},
}
LEDGE = {
    "name": "ledge", "plan": "grid", "chunk_size": 4, "simulation": {"duration_s": 2.0},
    "environment": {"platform_height_m": 1.0, "platform_edge_x_m": 0.25},
    "space": {"platform_height_m": {"values": [1.0, 4.0]}, "vx_mps": {"values": [0.8, 1.2]},
              "pitch_deg": 8.0},
}


@pytest.fixture(scope="module")
def push_table(tmp_path_factory):
    return run_sweep(PUSH, output_dir=tmp_path_factory.mktemp("a"), progress=False)


def test_same_config_and_seed_give_an_identical_table(push_table, tmp_path):
    again = run_sweep(PUSH, output_dir=tmp_path, progress=False)
    pd.testing.assert_frame_equal(push_table, again)
    assert (tmp_path / "push" / "results.parquet").exists()
    other = run_sweep({**PUSH, "seed": 12}, output_dir=tmp_path / "b", progress=False)
    assert not np.allclose(other["param.push_force_N"], push_table["param.push_force_N"])


def test_interrupted_sweep_resumes_to_the_same_table(push_table, tmp_path):
    with pytest.raises(SweepInterrupted):
        run_sweep(PUSH, output_dir=tmp_path, progress=False, stop_after_chunks=1)
    chunks = sorted((tmp_path / "push" / "chunks").glob("*.parquet"))
    assert len(chunks) == 1 and not (tmp_path / "push" / "results.parquet").exists()
    resumed = run_sweep(PUSH, output_dir=tmp_path, progress=False)
    pd.testing.assert_frame_equal(push_table, resumed)
    assert resumed["sample_id"].is_unique and len(resumed) == 8
    # a changed config is refused in the same folder
    with pytest.raises(RuntimeError, match="refusing to resume"):
        run_sweep({**PUSH, "seed": 5}, output_dir=tmp_path, progress=False)


def test_push_from_behind_lands_prone(push_table):
    # face down, or rolled onto a side (the chest-breadth torso, A11c, rolls; 7 of these 8
    # end prone): never on the back
    assert (push_table["final.label"] == "prone").mean() >= 0.75
    assert not (push_table["final.label"] == "supine").any()
    assert (push_table["final.upper_torso.x_m"] > 0.5).all()   # fell forward
    assert (push_table["status"] != "unstable").all()


def test_higher_platform_moves_the_landing_point_further(tmp_path):
    df = run_sweep(LEDGE, output_dir=tmp_path, progress=False)
    assert len(df) == 4
    for vx in (0.8, 1.2):
        low = df[(df["param.platform_height_m"] == 1.0) & (df["param.vx_mps"] == vx)].iloc[0]
        high = df[(df["param.platform_height_m"] == 4.0) & (df["param.vx_mps"] == vx)].iloc[0]
        assert high["landing.pelvis.distance_m"] > low["landing.pelvis.distance_m"] + 0.1
        for row in (low, high):   # both ended on the floor, not on the platform
            assert row["final.lower_torso.z_m"] < 1.0 and row["final.lower_torso.x_m"] > 0.25
        assert high["injury.head.peak_force_N"] > 0 or high["impact.lower_torso.peak_force_N"] > 0


@pytest.fixture(scope="module")
def single(push_table):
    cfg = load_config(PUSH)
    samples = space.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    sc = scenario_of(cfg)
    mx = mjx.put_model(sc.model.mj_model)
    rows = samples.iloc[:4]
    inputs = sc.inputs(rows)
    batched = rollouts(sc.static, mx, inputs, N_STEPS, sc.head, sc.torso)
    one = jax.tree_util.tree_map(lambda a: a[2], inputs)
    res, traj = rollout_recorded(sc.static, mx, one, N_STEPS, 1, sc.head, sc.torso)
    return sc, mx, samples, batched, res, traj


@pytest.fixture(scope="module")
def single_fixed(single):
    """The same fall on fixed steps, every step recorded (the reductions fold every step)."""
    sc, mx, samples, _, _, _ = single
    one = jax.tree_util.tree_map(lambda a: a[2], sc.inputs(samples.iloc[:4]))
    res, traj = rollout_recorded(sc.static._replace(adaptive=False), mx, one, N_STEPS, 1,
                                 sc.head, sc.torso)
    return sc, res, traj


def test_batched_lanes_are_independent(single):
    sc, mx, samples, batched, _, _ = single
    alone = sc.inputs(pd.concat([samples.iloc[[2]]] * 4, ignore_index=True))
    r = rollouts(sc.static, mx, alone, N_STEPS, sc.head, sc.torso)
    for k in ("qpos", "peak_force", "first_contact", "hic15", "hic36", "bric", "status"):
        np.testing.assert_array_equal(np.asarray(r[k])[0], np.asarray(batched[k])[2], err_msg=k)
        np.testing.assert_array_equal(np.asarray(r[k])[3], np.asarray(batched[k])[2], err_msg=k)


def test_batched_equals_one_at_a_time(single):
    """The unbatched program is compiled differently; float32 rounding then grows through the
    impacts (chaotic dynamics): agreement to 2 % on peaks and 3 cm on final positions."""
    _, _, _, batched, res, _ = single
    b = {k: np.asarray(v)[2] for k, v in batched.items()}
    np.testing.assert_allclose(b["qpos"][:3], np.asarray(res["qpos"])[:3], atol=0.03)
    np.testing.assert_allclose(b["xipos"], np.asarray(res["xipos"]), atol=0.03)
    peak = np.asarray(res["peak_force"])
    np.testing.assert_allclose(b["peak_force"], peak, atol=0.02 * peak.max())
    for k in ("hic15", "bric", "head_peak_acc_g"):
        np.testing.assert_allclose(b[k], np.asarray(res[k]), rtol=0.02, err_msg=k)
    assert int(b["status"]) == int(res["status"]) or {int(b["status"]), int(res["status"])} <= {0, 3}


def _hic_brute(a_g, dt, n_max):
    best = 0.0
    c = np.concatenate([[0.0], np.cumsum(a_g * dt)])
    n = len(a_g)
    for w in range(1, n_max + 1):
        area = c[w:] - c[:-w]
        val = w * dt * (np.maximum(area, 0) / (w * dt)) ** 2.5
        best = max(best, float(val.max()))
    return best


def test_online_reductions_equal_trajectory_reductions(single_fixed):
    sc, res, tr = single_fixed
    dt = sc.model.dt
    f = np.asarray(tr.env_force_N, float)
    t = np.asarray(tr.time_s, float)
    np.testing.assert_allclose(np.asarray(res["peak_force"]), f.max(axis=0), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(res["peak_time"]), t[f.argmax(axis=0)], atol=1e-6)
    depth = np.asarray(tr.env_depth_m)
    support = t < 0.01
    touching0 = (depth[support] > 0).any(axis=0)
    for g in range(15):
        hits = np.flatnonzero((depth[:, g] > 0) & ~support)
        if touching0[g] or not hits.size:
            assert np.isinf(res["first_contact"][g]) or touching0[g]
        else:
            assert float(res["first_contact"][g]) == pytest.approx(t[hits[0]], abs=1e-6)
    # landing: first floor contact of a segment not on the floor at t = 0
    fd = np.asarray(tr.floor_depth_m) > 0
    new = fd & ~fd[support].any(axis=0)[None, :] & ~support[:, None]
    k_land = int(np.flatnonzero(new.any(axis=1))[0])
    assert float(res["landing_time"]) == pytest.approx(t[k_land], abs=1e-6)
    np.testing.assert_allclose(np.asarray(res["landing_pos"])[1], np.asarray(tr.xipos)[k_land, 0], atol=1e-6)
    # HIC against the brute-force sliding window on the stored head acceleration
    v = np.asarray(tr.com_vel, float)[:, sc.head]
    acc = np.diff(v, axis=0) / dt - np.array([0, 0, -G0])
    a_g = np.concatenate([[0.0], np.linalg.norm(acc, axis=1) / G0])
    assert a_g.max() == pytest.approx(float(res["head_peak_acc_g"]), rel=1e-3)
    hic15 = _hic_brute(a_g, dt, int(round(0.015 / dt)))
    hic36 = _hic_brute(a_g, dt, int(round(0.036 / dt)))
    assert hic15 > 10.0
    assert float(res["hic15"]) == pytest.approx(hic15, rel=2e-3)
    assert float(res["hic36"]) == pytest.approx(hic36, rel=2e-3)
    # BrIC from the peak head-frame angular velocity components (Takhounts et al. 2013)
    w = np.asarray(tr.ang_vel, float)[:, sc.head]
    R = np.asarray(tr.head_xmat, float)
    wl = np.abs(np.einsum("tji,tj->ti", R, w)).max(axis=0)
    bric = np.sqrt(np.sum((wl / np.array([66.25, 56.45, 42.87])) ** 2))
    assert float(res["bric"]) == pytest.approx(bric, rel=1e-4)


def test_bad_configs_are_one_line_errors(capsys, tmp_path):
    with pytest.raises(ConfigError, match=r"^space\.push_force: "):
        load_config({**PUSH, "space": {"push_force": 100.0}})
    assert main(["run", "quickstart", "--set", "simulation.dt_s=1.0", "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "simulation.dt_s" in err[0]
    assert not any(tmp_path.iterdir())


def test_subject_dimensions_are_swept_in_the_same_compiled_program(push_table, tmp_path):
    """stature_m / mass_kg change mjx.Model fields inside the vmapped rollout: no recompile."""
    before = rollouts._cache_size()
    cfg = {**PUSH, "name": "bodies", "plan": "grid",
           "space": {**PUSH["space"], "push_force_N": 300.0, "push_azimuth_deg": 0.0,
                     "stature_m": {"values": [1.55, 1.95]}, "mass_kg": {"values": [55.0, 95.0]}}}
    df = run_sweep(cfg, output_dir=tmp_path, progress=False)
    assert rollouts._cache_size() == before                  # same program as the push sweep
    assert len(df) == 4 and (df["status"] != "unstable").all()
    # the dimensions reach the physics: a taller head falls from higher, so it meets the floor
    # faster and harder (native, this push: 4.34 / 4.03 m/s and 31 / 32 kN at 1.55 m and 55 /
    # 95 kg, 4.78 / 4.72 m/s and 64 / 60 kN at 1.95 m); the mass changes every fall (whether a
    # heavier body's head lands harder depends on how it falls: at 1.95 m it lands 5 % softer
    # since the static friction of C9, 2026-12-17)
    by = df.set_index(["param.stature_m", "param.mass_kg"])
    peak, speed = by["injury.head.peak_force_N"], by["impact.head.speed_mps"]
    for m in (55.0, 95.0):
        assert speed[(1.95, m)] > speed[(1.55, m)] and peak[(1.95, m)] > peak[(1.55, m)]
    for h in (1.55, 1.95):
        assert abs(peak[(h, 95.0)] / peak[(h, 55.0)] - 1.0) > 0.01
    assert (df["final.label"] == "prone").all()


def test_lane_refill_rows_are_the_one_call_chunks(push_table, single):
    """The sweep of two chunks on one device ran with lane refill (fallsweep.engine): each row
    is bit for bit the row of its chunk run in one call (the same programs at the same batch;
    advancing in rounds is advancing once, decision T7)."""
    from fallsweep.engine import Engine, chunk_rows

    sc, _, samples, _, _, _ = single
    eng = Engine(sc)
    n = int(round(PUSH["simulation"]["duration_s"] / load_config(PUSH).simulation.dt_s))
    one_call = pd.concat([eng.run_chunk(chunk_rows(samples, i, 4), 4, n) for i in (0, 1)],
                         ignore_index=True)
    pd.testing.assert_frame_equal(push_table[one_call.columns], one_call, check_exact=True)
    # uneven chunks (4 lanes: chunks of 4, 3 and 1 falls), lanes freed mid-queue and idle at
    # the end: the same rows
    queue = [(0, chunk_rows(samples, 0, 4)), (1, samples.iloc[4:7].reset_index(drop=True)),
             (2, samples.iloc[7:8].reset_index(drop=True))]
    got = {i: eng.fetch(rows, res)
           for i, rows, res in eng.refill(lambda: queue.pop(0) if queue else None, 4, n)}
    assert sorted(got) == [0, 1, 2] and [len(got[i]) for i in range(3)] == [4, 3, 1]
    pd.testing.assert_frame_equal(pd.concat([got[i] for i in range(3)], ignore_index=True),
                                  one_call, check_exact=True)
    # cancelled: ends after the round in flight, no partial chunk yielded
    queue = [(0, chunk_rows(samples, 0, 4)), (1, chunk_rows(samples, 1, 4))]
    assert list(eng.refill(lambda: queue.pop(0) if queue else None, 4, n,
                           cancel=lambda: True)) == []
    # the native backend has no lanes: its refill runs the queue's chunks one after the other
    # (fallsweep.backends.Backend.refill), the same rows as one chunk at a time
    nat = Engine.of(load_config({**PUSH, "backend": "native"}))
    queue = [(0, chunk_rows(samples, 0, 4)), (1, samples.iloc[4:7].reset_index(drop=True))]
    got = {i: nat.fetch(rows, res) for i, rows, res in nat.refill(
        lambda: queue.pop(0) if queue else None, 4, n)}
    pd.testing.assert_frame_equal(got[1], nat.run_chunk(samples.iloc[4:7].reset_index(drop=True),
                                                        4, n), check_exact=True)
    assert list(nat.refill(lambda: None, 4, n)) == []
