"""The exported MJCF (fallsweep export-mjcf, the replay's candidate.xml): joint limits at the
simulation's range of motion in radians, keyframes written exactly, and a body that bends when
it falls in plain MuJoCo (issue 13: the limits came out 57.3x too tight, degrees taken for
radians, and the exported body fell as one rigid piece).  MuJoCo C only, no JAX."""

import mujoco
import numpy as np
import pytest

from fallsweep import Environment, Subject, build_model
from fallsweep.body.builder import build_spec, export_mjcf, spec_to_xml

SUBJECT = Subject(1.753, 78.2)
#: MuJoCo writes 6 significant digits: a range below 10 rad reads back within 5e-6 rad
RANGE_ATOL_RAD = 1e-5


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "body.xml"
    export_mjcf(SUBJECT, str(path))
    return mujoco.MjModel.from_xml_path(str(path))


@pytest.mark.parametrize("env", [Environment(), Environment(platform_height_m=3.0, wall_x_m=2.0)],
                         ids=["floor", "platform"])
def test_exported_joint_ranges_are_the_simulation_ranges(tmp_path, env):
    path = tmp_path / "body.xml"
    export_mjcf(SUBJECT, str(path), env)
    m = mujoco.MjModel.from_xml_path(str(path))
    sim = build_model(SUBJECT, env).mj_model
    assert [m.joint(i).name for i in range(m.njnt)] == [sim.joint(i).name for i in range(sim.njnt)]
    assert not m.jnt_limited[0] and m.jnt_limited[1:].all()       # free root, limited hinges
    np.testing.assert_allclose(m.jnt_range, sim.jnt_range, rtol=0, atol=RANGE_ATOL_RAD)
    # e.g. shoulder flexion -50..180 deg (seed Table 3), not -0.87..3.14 deg
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "r_shoulder_flexion")
    np.testing.assert_allclose(np.degrees(m.jnt_range[j]), [-50.0, 180.0], atol=1e-3)


def test_exported_body_bends_in_a_plain_mujoco_fall(exported):
    m = exported
    d = mujoco.MjData(m)
    d.qvel[4] = -0.5                               # a small backward pitch from standing
    bent = np.zeros(m.nv - 6)
    for _ in range(int(round(1.5 / m.opt.timestep))):
        mujoco.mj_step(m, d)
        bent = np.maximum(bent, np.abs(d.qpos[7:]))
    assert np.all(np.isfinite(d.qpos)) and d.qpos[2] < 0.5   # it fell and lies on the floor
    # 57.3x too tight limits held every joint within 8 deg over 2.5 s
    assert np.degrees(bent).max() > 20.0, np.degrees(bent).round(1)


def test_keyframes_are_written_exactly():
    spec, _ = build_spec(SUBJECT, native_contacts=True)
    m0 = spec.compile()
    rng = np.random.default_rng(3)
    q = (m0.qpos0 + rng.normal(0.0, 0.3, m0.nq)).astype(np.float32)   # a float32 state
    q[3:7] /= np.linalg.norm(q[3:7])
    v = rng.normal(0.0, 1.0, m0.nv).astype(np.float32)
    t = float(np.float32(1.2))
    spec.add_key(name="start", qpos=q.tolist(), qvel=v.tolist(), time=0.0)
    spec.add_key(name="final", qpos=(q * 1.01).tolist(), time=t)
    spec.compile()
    xml = spec_to_xml(spec)
    m = mujoco.MjModel.from_xml_string(xml)
    lin = np.r_[0:3, 7:m.nq]
    np.testing.assert_array_equal(m.key_qpos[0, lin], np.float64(q[lin]))
    np.testing.assert_array_equal(m.key_qpos[1, lin], (q * 1.01).astype(np.float64)[lin])
    for k, quat in enumerate((q[3:7], q[3:7] * 1.01)):   # MuJoCo normalises key quaternions
        quat = np.float64(quat)
        np.testing.assert_allclose(m.key_qpos[k, 3:7], quat / np.linalg.norm(quat), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m.key_qvel[0], np.float64(v))
    assert m.key_time[1] == t
    # only the keyframes change: the rest is MuJoCo's own text
    plain = spec.to_xml().splitlines()
    exact = xml.splitlines()
    assert len(plain) == len(exact)
    assert [i for i, (a, b) in enumerate(zip(plain, exact)) if a != b] == \
        [i for i, a in enumerate(plain) if a.lstrip().startswith("<key ")]
