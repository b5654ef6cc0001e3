"""Friction with an anchor (decision C9, fallsweep.physics.contact.stick_friction): a contact
holds under a steady tangential load below the Coulomb limit instead of creeping, slides above
it, and a sliding body stops after about v^2 / (2 mu g).  Native backend (float64); the law
itself, C against JAX with anchors: tests/test_native_forces.py."""

import numpy as np

from conftest import lying_supine_qpos
from fallsweep.body.contacts import SEGMENT_ENVIRONMENT_LAW
from fallsweep.physics import dynamics, native
from test_native import _inputs

G = native.G
GRAVITY = 9.81


def _lying(model, ctrl=None, qvel=None):
    q0 = lying_supine_qpos(model)
    ctrl = dynamics.no_controls(q0[7:]) if ctrl is None else ctrl
    inp = _inputs(model, q0, np.zeros(32) if qvel is None else qvel, ctrl=ctrl, settle=True)
    return inp._replace(start_z=np.zeros(1, np.float32))


def _final_xipos(model, inp, duration_s):
    static = dynamics.static_of(model)
    n = int(round(duration_s / static.dt))
    head, torso = model.segment_index("head"), model.segment_index("upper_torso")
    out = native.rollouts_native(static, model, inp, n, head, torso)
    return np.asarray(out["xipos"][0]), out


def _push(model, force_x_N, t0_s, duration_s):
    q0 = lying_supine_qpos(model)
    c = dynamics.no_controls(q0[7:])
    return c._replace(push_segment=np.asarray(model.segment_index("central_torso"), np.int32),
                      push_force_N=np.array([force_x_N, 0.0, 0.0]),
                      push_t0_s=np.asarray(t0_s), push_duration_s=np.asarray(duration_s))


def test_a_steady_load_below_the_coulomb_limit_does_not_creep(floor_model):
    """A lying body pushed along its length with 100 N (about a quarter of mu m g) from 1 s to
    4 s: the anchor springs stretch once, by under 1.5 mm, and then hold (under 0.1 mm more
    between 2.5 s and 4 s).  Before C9 the friction's viscous cap (C7) let the torso creep at
    a steady 1.9 mm/s: 3.2 mm by 2.5 s and 6.0 mm by 4 s (measured, the same states)."""
    inp = _lying(floor_model, ctrl=_push(floor_model, 100.0, 1.0, 3.0))
    torso = floor_model.segment_index("central_torso")
    x = [_final_xipos(floor_model, inp, t)[0][torso, 0] for t in (1.0, 2.5, 4.0)]
    assert 0.0 < x[2] - x[0] < 1.5e-3, x
    assert abs(x[2] - x[1]) < 1.0e-4, x


def test_a_load_above_the_coulomb_limit_slides(floor_model):
    """The same push at 1.6 x mu m g: the body slides (the anchor spring saturates at mu F_n
    and the anchor moves with the contact), by at least a tenth of the frictionless
    0.5 (F/m) t^2 net of the Coulomb force."""
    mass = float(floor_model.table["mass_kg"].sum())
    mu = SEGMENT_ENVIRONMENT_LAW["central_torso"].mu
    force = 1.6 * mu * mass * GRAVITY
    inp = _lying(floor_model, ctrl=_push(floor_model, force, 1.0, 0.5))
    at_start, _ = _final_xipos(floor_model, inp, 1.0)
    at_end, _ = _final_xipos(floor_model, inp, 1.5)
    pelvis = floor_model.segment_index("lower_torso")
    moved = at_end[pelvis, 0] - at_start[pelvis, 0]
    net = 0.5 * (force - mu * mass * GRAVITY) / mass * 0.5 ** 2
    assert moved > 0.1 * net, (moved, net)


def test_a_sliding_body_stops_after_the_coulomb_distance(floor_model):
    """A lying body sliding along its length at 1.5 m/s stops after v^2 / (2 mu g) within
    25 % (the segments' loads shift as it slides), and then stays where it stopped."""
    mu = SEGMENT_ENVIRONMENT_LAW["central_torso"].mu
    v0 = 1.5
    qvel = np.zeros(32)
    qvel[0] = v0
    inp = _lying(floor_model, qvel=qvel)
    pelvis = floor_model.segment_index("lower_torso")
    x0 = float(lying_supine_qpos(floor_model)[0])
    at_1, _ = _final_xipos(floor_model, inp, 1.0)
    at_2, out = _final_xipos(floor_model, inp, 2.0)
    expected = v0 ** 2 / (2 * mu * GRAVITY)
    slid = at_2[pelvis, 0] - x0
    assert abs(slid - expected) < 0.25 * expected, (slid, expected)
    assert abs(at_2[pelvis, 0] - at_1[pelvis, 0]) < 2.0e-3
