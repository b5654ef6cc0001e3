"""Stepping: MJX vs MuJoCo C, standing equilibrium, rest, energy, the contact law, platform.

All MJX rollouts share one compiled program (conftest.TEST_DURATION_S / TEST_EVERY)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from conftest import TEST_DURATION_S, TEST_EVERY, lying_supine_qpos
from fallsweep.body.contacts import ENVIRONMENT_CONTACT, ContactLaw
from fallsweep.physics import dynamics, passive, rollout
from fallsweep.physics.reference_c import CStepper
from fallsweep.physics.segment_drop import drop


def _sim(model, qpos, qvel, params=None, ctrl=None):
    params = dynamics.default_params(model) if params is None else params
    ctrl = dynamics.no_controls() if ctrl is None else ctrl
    return rollout.simulate(model, qpos, qvel, params, ctrl, TEST_DURATION_S, every=TEST_EVERY)


def _forces_at(model, qpos, qvel, params):
    m = model.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_fwdVelocity(m, d)
    st = dynamics.static_of(model)
    return dynamics.applied_forces(st, dynamics.canonical(params), dynamics.no_controls(), 0.0,
                                   d.qpos, d.qvel, d.geom_xpos, d.geom_xmat, m.geom_size,
                                   m.body_mass, d.xpos, d.xmat, d.xipos, d.cvel, d.subtree_com,
                                   d.cdof)


def test_standing_is_in_equilibrium_at_t0(floor_model):
    params = dynamics.default_params(floor_model)
    qfrc, xfrc, out, k_imp, _ = _forces_at(floor_model, floor_model.standing_qpos(), np.zeros(32), params)
    assert np.abs(np.asarray(k_imp)).max() == 0.0            # no stop engaged at standing
    assert np.abs(np.asarray(qfrc)).max() < 1e-6        # zero-compensated laws (seed section 3)
    assert np.abs(np.asarray(out.self_force_N)).max() < 1e-6
    feet = [floor_model.segment_index(s) for s in ("r_foot", "l_foot")]
    depth = np.asarray(out.env_depth_m)
    assert np.all(np.delete(depth, feet) == 0.0)        # only the feet touch the floor


def test_mjx_matches_mujoco_c_over_short_horizon(floor_model):
    model = floor_model
    params = dynamics.default_params(model)
    rng = np.random.default_rng(7)
    qpos = model.standing_qpos()
    qpos[2] -= 0.0005                                   # feet 0.5 mm into the floor: contact
    qvel = np.zeros(32)
    qvel[6:] = rng.normal(0, 0.5, 26)
    qvel[4] = -0.8
    fixed = dynamics.static_of(model, adaptive=False)
    _, traj = rollout.simulate(model, qpos, qvel, params, dynamics.no_controls(), 0.1,
                               every=TEST_EVERY, static=fixed)
    st = CStepper(model, dynamics.canonical(params), dynamics.no_controls(), fixed)
    st.reset(qpos, qvel)
    n_cmp = (int(round(0.1 / model.dt)) // TEST_EVERY) * TEST_EVERY   # 100 ms, 200 steps
    qs = []
    for k in range(n_cmp):
        if k % TEST_EVERY == 0:
            qs.append(st.d.qpos.copy())
        st.step()
    q_c = np.array(qs)
    q_j = np.asarray(traj.qpos)[: len(q_c)]
    err = np.abs(q_c - q_j).max()
    # float32 JAX vs float64 C, same laws: agree to better than 1 mm / 1 mrad over 100 ms
    assert err < 1e-3, err


def test_body_at_rest_on_floor_stays_at_rest(floor_model):
    q0 = lying_supine_qpos(floor_model)
    res, traj = _sim(floor_model, q0, np.zeros(32))
    qpos, qvel, t = np.asarray(traj.qpos), np.asarray(traj.qvel), np.asarray(traj.time_s)
    # the limbs settle first: the elbows, free of torque mid-range (J7), still turn at 0.07
    # rad/s at 1.0 s (damping alone brings them to rest), 0.01 rad/s at 1.5 s
    late = t >= 1.25
    assert np.all(np.isfinite(qpos))
    assert np.abs(qvel[late]).max() < 0.05
    drift = np.abs(qpos[late][-1, :3] - qpos[late][0, :3]).max()
    assert drift < 2e-3, drift
    assert float(res['qpos'][2]) > 0.05                       # resting on the torso, not sunk


def test_energy_does_not_grow_without_contacts_and_damping(hybrid3):
    from fallsweep import Environment, build_model
    from fallsweep.body.contacts import SELF_CONTACT

    model = build_model(hybrid3, Environment())
    model.mj_model.dof_damping[:] = 0.0
    coupled = [i for i, n in enumerate(model.dof_names) if "hip_flexion" in n or "knee" in n]
    base = dynamics.default_params(model, self_law=SELF_CONTACT._replace(K=0.0, C_max=0.0))
    scale = np.ones(26)
    scale[coupled] = 0.0                                # keep laws with a potential: uncoupled
    params = base._replace(law=base.law._replace(scale=jnp.asarray(scale, jnp.float32)))
    q0 = model.standing_qpos()
    q0[2] = 50.0                                        # in the air: no contact for 1.5 s
    rng = np.random.default_rng(3)
    v0 = np.zeros(32)
    v0[6:] = rng.normal(0, 1.0, 26)
    v0[3:6] = rng.normal(0, 0.5, 3)
    _, traj = _sim(model, q0, v0, params)
    qpos, qvel = np.asarray(traj.qpos, float), np.asarray(traj.qvel, float)
    # elastic potential of the uncoupled laws: U_i(q_i) = -int_0^q_i tau_i
    law = dynamics.canonical(params.law)
    tau_fn = jax.jit(jax.vmap(lambda q: passive.elastic_torque(q, law)))

    def potential(q):
        s = np.linspace(0.0, 1.0, 401)[:, None]
        taus = np.asarray(tau_fn(jnp.asarray(s * q[None, :], jnp.float32)), float)
        dq = q[None, :]
        return -np.sum(np.trapezoid(taus * dq, s[:, 0], axis=0))

    m, d = model.mj_model, mujoco.MjData(model.mj_model)
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    energies = []
    for k in range(0, len(qpos), 5):
        d.qpos[:], d.qvel[:] = qpos[k], qvel[k]
        mujoco.mj_forward(m, d)
        energies.append(d.energy[0] + d.energy[1] + potential(qpos[k, 7:]))
    e = np.array(energies)
    ke0 = 0.5 * v0 @ (np.eye(32) @ v0)
    assert np.all(np.isfinite(e))
    # semi-implicit Euler: bounded oscillation, no growth (within 2 % of the initial energy
    # relative to the kinetic energy scale)
    assert e.max() - e[0] < 0.02 * max(abs(e[0]), 1.0) + 0.05 * ke0, (e[0], e.max())


def test_segment_drop_force_follows_eq1(hybrid3):
    law = ENVIRONMENT_CONTACT
    h = drop(hybrid3, "head", 0.376, dt=1e-4, duration_s=0.02)
    inside = h.depth_m > 0
    assert inside.sum() > 10
    g, gdot = h.depth_m[inside], -h.lowest_vz_mps[inside]
    u = np.clip(g / law.d_max, 0, 1)
    expected = np.maximum(law.K * g ** law.e + law.C_max * u * u * (3 - 2 * u) * gdot, 0.0)  # Eq. (1)
    measured = h.normal_N[inside]
    assert np.max(np.abs(measured - expected)) < 0.01 * measured.max() + 1.0
    # and the force acts on the segment: its CoM acceleration is F/m + g
    a_pred = h.force_N[inside] / h.mass_kg + np.array([0, 0, -9.81])
    np.testing.assert_allclose(h.com_acc_mps2[inside][:-1], a_pred[:-1], rtol=1e-3, atol=0.5)


def test_head_drop_certification_corridor(hybrid3):
    """49 CFR 572.32: 376 mm onto a rigid plate, peak resultant 225-275 g."""
    h = drop(hybrid3, "head", 0.376, dt=1e-4, duration_s=0.02)
    peak_g = np.linalg.norm(h.force_N, axis=1).max() / h.mass_kg / 9.81
    assert 225.0 <= peak_g <= 275.0, peak_g


def test_platform_keeps_a_standing_body_and_a_push_sends_it_to_the_floor(platform_model):
    model = platform_model
    h = model.environment.platform_height_m
    edge = model.environment.platform_edge_x_m
    q0 = model.standing_qpos()
    res, traj = _sim(model, q0, np.zeros(32))
    xi, t = np.asarray(traj.xipos), np.asarray(traj.time_s)
    # the passive body stands on the top, then folds (knees and hips give way within a second:
    # no muscles; the knee's mid-range torque is the published near-zero one, J7) and sits
    # back, its legs swinging out over the edge; the platform carries the pelvis throughout (its
    # CoM stays above the top: it sits on its soft tissue, decision C8, the feet held, C9)
    assert xi[t <= 0.5][:, :, 2].min() > h - 0.01       # every segment above the top at first
    pelvis = model.segment_index("lower_torso")
    assert xi[:, pelvis, 2].min() > h and xi[:, pelvis, 0].max() < edge
    torso = model.segment_index("upper_torso")
    ctrl = dynamics.no_controls()._replace(
        push_segment=torso, push_force_N=np.array([400.0, 0, 0]), push_t0_s=0.0, push_duration_s=0.3)
    res, traj = _sim(model, q0, np.zeros(32), ctrl=ctrl)
    xi = np.asarray(traj.xipos)
    pelvis = model.segment_index("lower_torso")
    assert xi[-1, pelvis, 2] < 0.5 and xi[-1, pelvis, 0] > edge   # landed on the floor beyond the edge
    assert np.asarray(traj.env_force_N).max() > 1e3
