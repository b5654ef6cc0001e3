"""The scan-carry reductions (fallsweep.physics.reductions) against closed forms and brute
force on synthetic signals: HIC15/HIC36 on the step grid, the head's proper acceleration,
BrIC, peaks, first contacts, landing and the status codes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fallsweep.physics import reductions as R
from fallsweep.physics.status import STATUS

G = 15
HEAD, PELVIS = 0, 2
DT = 5e-4


def _run(head_vel, *, env_force=None, env_depth=None, floor_depth=None, speed=None, w_head=None,
         head_xmat=None):
    """Fold n steps (inputs with a leading time axis) through update; returns finalize's dict."""
    n = len(head_vel)
    n15, n36 = R.hic_windows(DT)
    z = np.zeros((n, G), np.float32)
    env_force = z if env_force is None else env_force
    env_depth = z if env_depth is None else env_depth
    floor_depth = z if floor_depth is None else floor_depth
    com_vel = np.zeros((n, G, 3), np.float32)
    com_vel[:, HEAD] = head_vel
    if speed is not None:
        com_vel[:, 1, 0] = speed
    ang = np.zeros((n, G, 3), np.float32)
    if w_head is not None:
        ang[:, HEAD] = w_head
    xmat = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)) if head_xmat is None else head_xmat
    pos = np.zeros((n, G, 3), np.float32)
    pos[:, HEAD, 0] = np.arange(n) * 0.01
    t = (np.arange(n) * DT).astype(np.float32)

    def step(c, x):
        return R.update(c, *x[:1], DT, HEAD, PELVIS, *x[1:], n15, n36), None

    xs = (t, env_force, env_depth, floor_depth, pos, com_vel, ang, xmat)
    c, _ = jax.jit(lambda c, xs: jax.lax.scan(step, c, xs))(R.init(n36), tuple(map(jnp.asarray, xs)))
    qpos = jnp.zeros(33)
    return {k: np.asarray(v) for k, v in
            R.finalize(c, t[-1], qpos, jnp.zeros((G, 3)), jnp.eye(3)).items()}


def _hic_brute(a_g: np.ndarray, window_s: float) -> float:
    """HIC = max (t2-t1) [mean a over (t1, t2]]^2.5 over windows of at most window_s, a in g,
    by the running integral on the step grid (float64, every pair)."""
    cum = np.concatenate([[0.0], np.cumsum(a_g * DT)])
    w = int(round(window_s / DT))
    best = 0.0
    for j in range(1, len(cum)):
        k = np.arange(1, min(w, j) + 1)
        width = k * DT
        avg = np.maximum(cum[j] - cum[j - k], 0.0) / width
        best = max(best, float(np.max(width * avg ** 2.5)))
    return best


def _head_velocity_for(a_g: np.ndarray) -> np.ndarray:
    """Head CoM velocity whose proper acceleration (a - g) is a_g g straight up."""
    acc = (a_g - 1.0) * R.G0          # a = a_proper + g, with g = -G0 z
    v = np.zeros((len(a_g), 3))
    v[:, 2] = np.cumsum(acc) * DT
    return v.astype(np.float32)


@pytest.mark.parametrize("width_ms,peak_g", [(3.0, 200.0), (12.0, 80.0), (30.0, 60.0)])
def test_hic_on_the_step_grid_equals_brute_force(width_ms, peak_g):
    n = 240
    t = np.arange(n) * DT
    t0 = 0.02
    a = np.where((t > t0) & (t < t0 + width_ms / 1e3),
                 peak_g * np.sin(np.pi * (t - t0) / (width_ms / 1e3)), 0.0)
    out = _run(_head_velocity_for(a))
    a_seen = a.copy()
    a_seen[0] = 0.0           # no acceleration at the first step (no previous velocity)
    for key, window in (("hic15", 0.015), ("hic36", 0.036)):
        assert out[key] == pytest.approx(_hic_brute(a_seen, window), rel=2e-3), key
    assert out["head_peak_acc_g"] == pytest.approx(peak_g, rel=2e-3)
    assert out["hic36"] >= out["hic15"] > 0


def test_hic_of_a_long_square_pulse_has_its_closed_form():
    """A constant A g for longer than the window: HIC_W = W A^2.5."""
    n, A = 200, 50.0
    a = np.zeros(n)
    a[20:180] = A
    out = _run(_head_velocity_for(a))
    assert out["hic15"] == pytest.approx(0.015 * A ** 2.5, rel=2e-3)
    assert out["hic36"] == pytest.approx(0.036 * A ** 2.5, rel=2e-3)


def test_bric_uses_the_peak_components_and_the_critical_velocities():
    n = 20
    w = np.zeros((n, 3), np.float32)
    w[5] = [10.0, 0.0, 0.0]
    w[9] = [0.0, -20.0, 5.0]
    out = _run(np.zeros((n, 3), np.float32), w_head=w)
    crit = np.array(R.BRIC_CRIT_RADPS)
    assert out["bric"] == pytest.approx(np.sqrt(np.sum((np.array([10.0, 20.0, 5.0]) / crit) ** 2)),
                                        rel=1e-6)
    assert out["head_peak_w"] == pytest.approx(np.hypot(20.0, 5.0), rel=1e-6)


def test_peaks_first_contacts_and_landing():
    n = 100
    f = np.zeros((n, G), np.float32)
    depth = np.zeros((n, G), np.float32)
    floor = np.zeros((n, G), np.float32)
    depth[0:100, 14] = 1e-4          # initial support: never an impact
    floor[0:100, 14] = 1e-4
    depth[40:60, HEAD] = 1e-3
    floor[40:60, HEAD] = 1e-3
    f[40:60, HEAD] = np.linspace(0, 5000, 20)
    f[50, 3] = 7000.0
    depth[50, 3] = 1e-3
    out = _run(np.zeros((n, 3), np.float32), env_force=f, env_depth=depth, floor_depth=floor)
    assert out["peak_force"][HEAD] == pytest.approx(5000.0)
    assert out["peak_time"][HEAD] == pytest.approx(59 * DT)
    assert out["first_contact"][HEAD] == pytest.approx(40 * DT)
    assert np.isinf(out["first_contact"][14])                # the support is not a first contact
    assert out["first_segment"] == HEAD
    assert out["landing_time"] == pytest.approx(40 * DT)
    assert out["landing_pos"][0, 0] == pytest.approx(0.40, abs=1e-6)   # head x at landing


@pytest.mark.parametrize("case,status", [("rest", "ok"), ("moving", "not_at_rest"),
                                         ("deep", "penetration"), ("fast", "unstable")])
def test_status_codes(case, status):
    n = 200
    speed = np.zeros(n, np.float32)
    depth = np.zeros((n, G), np.float32)
    if case == "moving":
        speed[:] = 0.5
    if case == "fast":
        speed[100] = 2 * R.UNSTABLE_SPEED_MPS
    if case == "deep":
        depth[100, 5] = 2 * R.PENETRATION_LIMIT_M
    out = _run(np.zeros((n, 3), np.float32), speed=speed, env_depth=depth)
    assert STATUS[int(out["status"])] == status
