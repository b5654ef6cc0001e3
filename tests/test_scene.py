"""The geometry of the scene check (issue 37): the body posed where its falls start
(fallsweep.body.pose) is MuJoCo's own start, and the depths of the wall and railing
(fallsweep.body.environment) are those of points on the ellipsoids.  The rules themselves are
tested in test_hardening_config.py, and fuzzed in test_fuzz_config.py."""

import copy

import mujoco
import numpy as np
import pandas as pd
import pytest

from fallsweep.body.anthropometry import Subject
from fallsweep.body.environment import (Environment, railing_depth, railing_in_platform,
                                        wall_depth)
from fallsweep.body.joints import DOFS
from fallsweep.body.pose import StartPose, start_poses
from fallsweep.body.segments import SEGMENTS


@pytest.fixture(scope="module")
def scenario():
    from fallsweep.scenario import Scenario
    return Scenario(Subject(1.75, 75.0), Environment(platform_height_m=1.2), dt=5e-4,
                    backend="native")


def test_start_poses_are_the_scenario_start(scenario):
    """Joint angles over their whole ROM, orientations, body sizes and offsets: every contact
    ellipsoid where MuJoCo's kinematics of the scenario's inputs put it, settled on the
    platform as fallsweep.physics.batch.initial_data settles it (float32 inputs: 1e-6 m)."""
    rng = np.random.default_rng(37)
    n = 8
    rows = {"pitch_deg": rng.uniform(-90, 90, n), "roll_deg": rng.uniform(-60, 60, n),
            "yaw_deg": rng.uniform(-180, 180, n), "stature_m": rng.uniform(1.2, 2.1, n),
            "mass_kg": rng.uniform(30, 150, n), "root_height_offset_m": rng.uniform(0, 0.5, n)}
    for d in DOFS:
        rows[f"joint.{d.name}_deg"] = rng.uniform(*d.rom_deg, n)
    df = pd.DataFrame(rows)
    inp = scenario.inputs(df)
    pose = start_poses([Subject(float(h), float(m)) for h, m in zip(df.stature_m, df.mass_kg)],
                       df[[f"joint.{d.name}_deg" for d in DOFS]].to_numpy(), df.pitch_deg,
                       df.roll_deg, df.yaw_deg, np.full(n, 1.2), df.root_height_offset_m)
    g = np.asarray(scenario.model.geom_ids)
    for i in range(n):
        m = copy.copy(scenario.model.mj_model)
        for k in inp.body._fields:
            getattr(m, k)[:] = np.asarray(getattr(inp.body, k))[i]
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(inp.qpos[i], float)
        mujoco.mj_kinematics(m, d)
        R = d.geom_xmat[g].reshape(-1, 3, 3)
        lowest = np.min(d.geom_xpos[g][:, 2] - np.sqrt(
            np.einsum("gj,gj->g", R[:, 2, :] ** 2, m.geom_size[g] ** 2)))
        pos = d.geom_xpos[g] + [0.0, 0.0, float(inp.start_z[i]) - lowest]
        idx = [SEGMENTS.index(m.geom(int(k)).name) for k in g]
        assert np.abs(pos - pose.centre[i, idx]).max() < 1e-6
        assert np.abs(R - pose.rot[i, idx]).max() < 1e-6
        assert np.allclose(m.geom_size[g], pose.semi[i, idx], atol=1e-7)


def _surface(pose: StartPose, i: int, g: int, k: int = 40000) -> np.ndarray:
    """k points on the surface of ellipsoid g of pose i (m)."""
    rng = np.random.default_rng(g)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return pose.centre[i, g] + (u * pose.semi[i, g]) @ pose.rot[i, g].T


def test_depths_are_those_of_points_on_the_ellipsoids():
    pose = start_poses([Subject(1.8, 80.0)], np.r_[np.zeros(20), 40.0, np.zeros(5)][None],
                       [20.0], [5.0], [10.0], [0.0], [0.0])
    for g in range(15):
        pts = _surface(pose, 0, g)
        # the wall: the foremost point
        assert wall_depth(pose, 0.5)[0, g] == pytest.approx(pts[:, 0].max() - 0.5, abs=2e-3)
        # the railing through the ellipsoid's shadow centre, one just in front of it (its
        # boxes overlap: the exact depth) and one far from it
        c, front = pose.centre[0, g], pts[:, 0].max()
        for x, z, r in ((c[0], c[2], 0.02), (front + 0.02, c[2] + 0.01, 0.05),
                        (front + 0.3, c[2] + 0.1, 0.05)):
            dist = np.hypot(pts[:, 0] - x, pts[:, 2] - z).min()
            inside = railing_depth(pose, (x, z, r))[0, g]
            if (x, z) == (c[0], c[2]):       # the axis inside: deeper than the radius
                assert inside > r
            elif np.isfinite(inside):        # outside: r - the shadow's distance to the axis
                assert inside == pytest.approx(r - dist, abs=2e-3)
            else:                            # boxes apart: clear by more than the radius
                assert dist > r
    # the bar against the slab {x <= edge, z <= height}
    assert railing_in_platform((1.0, 3.0, 0.05), 2.0, 0.5) == pytest.approx(0.05 - np.hypot(0.5, 1))
    assert railing_in_platform((0.0, 1.9, 0.05), 2.0, 0.5) == pytest.approx(0.15)
    assert railing_in_platform((0.52, 2.5, 0.05), 2.0, 0.5) < 0
