"""Replay of a results-table row: bit for bit the table's reductions (checked, and a tampered
table is caught), the trajectory ends in the table's final state, and the pictures, animation,
MJCF and plots are written and not empty.  Same compiled chunk program as test_sweep (chunks
of 4; the number of steps is an argument of the program)."""

import json

import mujoco
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from fallsweep.viz import plots
from fallsweep.cli import main
from fallsweep.viz.replay import ReplayError, pick_row, replay, write_outputs
from fallsweep.results import read_table, write_table_atomic
from fallsweep.sweep import run_sweep

LEDGE = {
    "name": "ledge_replay", "plan": "sobol", "n_samples": 6, "seed": 4, "chunk_size": 4,
    "simulation": {"duration_s": 1.2},
    "environment": {"platform_height_m": 1.0, "platform_edge_x_m": 0.25},
    "space": {"vx_mps": {"range": [0.6, 1.4]}, "pitch_deg": 8.0,
              "push_force_N": {"range": [0.0, 300.0]}, "stature_m": {"range": [1.6, 1.9]}},
}


def content_fraction(path) -> float:
    a = np.asarray(Image.open(path).convert("RGB"), dtype=np.int16).reshape(-1, 3)
    vals, counts = np.unique(a, axis=0, return_counts=True)
    return float(np.mean(np.abs(a - vals[np.argmax(counts)]).sum(axis=1) > 30))


@pytest.fixture(scope="module")
def ledge(tmp_path_factory):
    out = tmp_path_factory.mktemp("ledge")
    df = run_sweep(LEDGE, output_dir=out, progress=False)
    return df, out / "ledge_replay" / "results.parquet"


@pytest.fixture(scope="module")
def replayed(ledge):
    df, table = ledge
    return replay(table, 5)          # second chunk, padded with copies of its last row


def test_replayed_row_equals_the_table_row_bit_for_bit(ledge, replayed):
    df, _ = ledge
    rp = replayed
    assert rp.exact, rp.mismatches
    assert rp.check() is rp
    assert len(rp.replayed_row) == len(df.columns)
    for c in df.columns:
        a, b = df.iloc[5][c], rp.replayed_row[c]
        assert (a == b) or (isinstance(a, float) and np.isnan(a) and np.isnan(b)), c
    # the kept trajectory ends in the table's final state (exactly: the same program's state)
    q = rp.traj["qpos"][-1]
    assert q[0] == np.float32(df.iloc[5]["final.root.x_m"])
    dof = rp.scenario.model.dof_names[0]
    assert np.degrees(np.float64(q[7])) == df.iloc[5][f"final.joint.{dof}_deg"]
    assert rp.traj["time_s"][-1] == pytest.approx(LEDGE["simulation"]["duration_s"], abs=1e-3)
    # every sample of the trajectory is a real state (the body falls, the head moves)
    assert np.ptp(rp.traj["xipos"][:, 0, 2]) > 0.3


def test_a_tampered_table_is_caught(ledge, tmp_path):
    df, table = ledge
    bad, rec = read_table(table)
    bad.loc[1, "injury.hic15"] = bad.loc[1, "injury.hic15"] + 1.0
    path = write_table_atomic(bad, tmp_path / "results.parquet", rec)
    rp = replay(path, 1)
    assert rp.mismatches == ["injury.hic15"]
    with pytest.raises(ReplayError, match="injury.hic15"):
        rp.check()
    assert main(["replay", str(path), "--row", "1", "--no-video",
                 "--output-dir", str(tmp_path / "out")]) == 1


def test_bad_rows_and_backends_are_one_line_errors(ledge, tmp_path):
    _, table = ledge
    with pytest.raises(ReplayError, match=r"^row: expected an integer in 0\.\.5"):
        replay(table, 6)
    df, rec = read_table(table)
    assert rec["backend"] == "mjx" and rec["platform"] == "cpu"
    for key, value in (("platform", "gpu"), ("backend", "gpu")):   # record; pre-2026-12-16 one
        old = {**rec, key: value}
        if key == "backend":
            old.pop("platform")
        other = write_table_atomic(df, tmp_path / "gpu.parquet", old)
        with pytest.raises(ReplayError, match="MJX on 'gpu'"):
            replay(other, 0)
    with pytest.raises(ReplayError, match="no such results table"):
        replay(tmp_path / "missing.parquet", 0)
    with pytest.raises(ReplayError, match="no column"):
        pick_row(table, "injury.nothing")


def test_pick_row_takes_the_largest_unflagged_value(ledge):
    df, table = ledge
    r = pick_row(table, "injury.head.peak_force_N")
    ok = df[~df["status"].isin(["unstable", "penetration"])]
    assert df.iloc[r]["injury.head.peak_force_N"] == ok["injury.head.peak_force_N"].max()
    r = pick_row(table, "landing.pelvis.distance_m:min")
    assert df.iloc[r]["landing.pelvis.distance_m"] == ok["landing.pelvis.distance_m"].min()


def test_pictures_animation_and_mjcf_are_written(replayed, tmp_path):
    files = write_outputs(replayed, tmp_path / "rp", video="gif")
    for k in ("final", "keyframes", "forces"):
        assert content_fraction(files[k]) > 0.05, k
    gif = Image.open(files["animation"])
    assert gif.n_frames >= 25      # 1.2 s at 25 frames/s
    m = mujoco.MjModel.from_xml_path(str(files["mjcf"]))
    assert m.nkey == 2 and m.nv == 32
    # keyframes are written exactly (builder.spec_to_xml): start and final states read back bit
    # for bit (float32 widened to float64; same run, no dependence on the CPU's float32 bits),
    # the root quaternion as MuJoCo normalises a keyframe's quaternion
    q, v = (np.asarray(replayed.traj[k], np.float64) for k in ("qpos", "qvel"))
    lin = np.r_[0:3, 7:m.nq]
    for key, i in ((0, 0), (1, -1)):
        np.testing.assert_array_equal(m.key_qpos[key, lin], q[i, lin])
        quat = q[i, 3:7]
        np.testing.assert_allclose(m.key_qpos[key, 3:7], quat / np.linalg.norm(quat), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m.key_qvel[0], v[0])
    assert m.key_time[1] == float(replayed.traj["time_s"][-1])
    # native joint limits at the simulation's ROM, in radians (issue 13: they were 57.3x too
    # tight); the ROM does not depend on the swept stature.  MuJoCo writes 6 digits: < 5e-6 rad
    assert m.jnt_limited[1:].all()
    np.testing.assert_allclose(m.jnt_range, replayed.scenario.model.mj_model.jnt_range, rtol=0, atol=1e-5)
    traj = pd.read_parquet(files["trajectory"])
    assert len(traj) == len(replayed.traj["time_s"]) and "head.env_force_N" in traj.columns
    summary = json.loads(files["summary"].read_text())
    assert summary["exact"] is True and summary["row"] == 5


def test_sweep_plots_hold_data(ledge, tmp_path):
    df, table = ledge
    for fig in (plots.distributions(df), plots.ground_plan(df, edge_x_m=0.25),
                plots.posture_overlay(df.head(3))):
        assert plots.figure_has_data(fig)
    empty = plots.distributions(df.iloc[:0])
    assert not plots.figure_has_data(empty)
    assert main(["plot", str(table), "--output-dir", str(tmp_path)]) == 0
    for name in ("distributions", "ground_plan"):
        assert content_fraction(tmp_path / f"{name}.png") > 0.03


def test_pictures_are_not_washed_out_and_carry_scale_start_and_edge(replayed):
    """The top view is not glare (before the lighting fix 44 % of its pixels were saturated
    white, mean 225); orthographic views put the start disc and the platform edge where their
    metric extent says; perspective views carry the 1 m scale bar; the final posture has axes
    in metres with the start and the edge."""
    import matplotlib.pyplot as plt

    from fallsweep.viz import render
    rp = replayed
    m = render.scene_model(rp)
    last = [len(rp.traj["qpos"]) - 1]
    w, h = 320, 240
    for kw in ({"follow": True}, {"orthographic": True}):
        img = render.render_frames(rp, last, "top", w, h, model=m, **kw)[0]
        saturated = float(np.mean(img.min(axis=2) >= 250))
        assert saturated < 0.05 and img.mean() < 200, (kw, saturated, img.mean())
    top = render.render_frames(rp, last, "top", w, h, model=m, orthographic=True)[0]
    bare = render.render_frames(rp, last, "top", w, h, model=m, orthographic=True,
                                markers=False)[0]
    _, _, (x0, x1, y0, y1) = render.orthographic_frame(rp, last, "top", w, h)

    def near(a, x, y, r):
        i, j = int((y1 - y) / (y1 - y0) * h), int((x - x0) / (x1 - x0) * w)
        return a[max(0, i - r): i + r + 1, max(0, j - r): j + r + 1].reshape(-1, 3).astype(int)

    yellow = lambda p: (p[:, 0] > 200) & (p[:, 1] > 180) & (p[:, 2] < 110)
    red = lambda p: (p[:, 0] > 180) & (p[:, 1] < 90) & (p[:, 2] < 90)
    assert yellow(near(top, 0.0, 0.0, 1)).all() and not yellow(near(bare, 0.0, 0.0, 1)).any()
    edge = render.environment_of(rp).platform_edge_x_m
    yc = float(np.mean(rp.traj["xipos"][last[0], :, 1]))
    assert red(near(top, edge, yc, 2)).any() and not red(near(bare, edge, yc, 2)).any()
    side = render.render_frames(rp, last, "side", w, h, model=m)[0]
    side_bare = render.render_frames(rp, last, "side", w, h, model=m, markers=False)[0]
    bar = lambda p: (p[:, 0] > 180) & (p[:, 1] > 140) & (p[:, 2] < 90)
    n_yellow = lambda a: int(bar(a.reshape(-1, 3).astype(int)).sum())
    assert n_yellow(side) > n_yellow(side_bare) + 20          # the scale bar's segments
    fig = render.final_posture_figure(rp, w, h)
    for ax, v in zip(fig.axes, ("z", "y")):
        assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", f"{v} (m)")
        labels = ax.get_legend_handles_labels()[1]
        assert "start" in labels and any(lab.startswith("platform edge") for lab in labels)
    plt.close(fig)
