"""What a fall is reduced to, computed online in the scan carry (never from a stored trajectory).

Per fall (G = 15 segments, in fallsweep.body.segments.TREE_ORDER):

* impacts: per-segment peak environment contact force and its time; first-contact time of every
  segment that was not part of the initial support (what touches in the first 10 ms), and its
  CoM speed at that instant;
* head: peak contact force, peak resultant linear acceleration (the head CoM's proper
  acceleration, what an accelerometer reads: a - g, in g), HIC15 and HIC36, peak angular speed
  and the peak angular velocity components in the head frame for BrIC;
* final posture: qpos, segment CoM positions, upper-torso orientation (label in
  fallsweep.posture);
* landing: the first floor contact of a segment that was not on the floor at t = 0, its time
  and the head and pelvis CoM positions at that instant;
* rest and status: last time any segment CoM moved faster than REST_SPEED_MPS; largest
  penetration; non-finite or runaway states; still in the air at the end (:func:`status_code`,
  from the last step's contact depths, which the callers pass to :func:`finalize`: the scan
  carry is not changed by it).

Variable steps (fallsweep.physics.stepping): every quantity is folded per accepted step, with
the step's own time (the fall's clock, integer ticks); nothing assumes a constant step.

HIC (Versace 1971 / FMVSS 208 form, reference file validation-data.md section 5):
HIC = max over t1 < t2, t2 - t1 <= W, of (t2 - t1) [ (1/(t2 - t1)) int_t1^t2 a dt ]^2.5, a in g.
The head acceleration is the mean over each step actually taken (velocity difference over the
step's length), so its running integral I(t) is exact and piecewise linear on the real time
axis.  I is sampled on a fixed grid (stepping.hic_grid_ticks: dt_max / 4, 122 us at the
default step, wherever the steps fall; a step crossing several grid points gives each its
exact value) and a ring buffer holds it at the last 36 ms of grid points; every window between
two grid points, up to 15 ms / 36 ms, is evaluated as each grid point is reached - HIC of the
exact integral, window end points on the grid, as for test data sampled at that rate.  The
carry stays O(1) in the number of steps (tests/test_reductions.py: a half-sine pulse on random
steps against its closed form).

BrIC (Takhounts et al. 2013): sqrt((wx/66.25)^2 + (wy/56.45)^2 + (wz/42.87)^2), w the peak
absolute head angular velocity components (rad/s) about the head's anatomical axes (x anterior,
y left, z up; the head frame of the model at standing).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fallsweep.physics.status import STATUS  # noqa: F401  (the status codes set here)

G0 = 9.81                       #: m/s^2, acceleration unit g
REST_SPEED_MPS = 0.1            #: a fall is at rest once every segment CoM is slower than this
UNSTABLE_SPEED_MPS = 100.0      #: a segment faster than this is a numerical blow-up
PENETRATION_LIMIT_M = 0.03      #: deeper than this into the environment = flagged
SUPPORT_WINDOW_S = 0.01         #: contacts made in the first 10 ms are the initial support
REST_WINDOW_S = 0.05            #: moving in the last 50 ms = not at rest
BRIC_CRIT_RADPS = (66.25, 56.45, 42.87)   #: Takhounts et al. (2013)



class Carry(NamedTuple):
    peak_force: jax.Array        # (G,)
    peak_time: jax.Array         # (G,)
    first_contact: jax.Array     # (G,) inf until the first contact
    contact_speed: jax.Array     # (G,) CoM speed at first contact
    touching0: jax.Array         # (G,) bool, in contact at t = 0
    head_vel_prev: jax.Array     # (3,)
    head_peak_acc_g: jax.Array
    hic_ring: jax.Array          # (W36,) running integral of a (g s) at the last W36 grid points
    hic_int: jax.Array           # running integral of a (g s) at the last sample
    hic_k: jax.Array             # int32: the next grid point to reach
    ticks_prev: jax.Array        # int32: clock of the last sample
    hic15: jax.Array
    hic36: jax.Array
    head_peak_w: jax.Array       # peak |w|
    head_peak_w_axes: jax.Array  # (3,) peak |w_i| in the head frame
    last_moving: jax.Array
    max_depth: jax.Array
    max_speed: jax.Array
    floor0: jax.Array            # (G,) bool, on the floor at t = 0
    landing_time: jax.Array      # inf until the first floor landing
    landing_pos: jax.Array       # (2, 3) head, pelvis CoM at landing
    step: jax.Array


class Grid(NamedTuple):
    """The HIC sampling grid of a static configuration (hashable)."""

    quantum: float    #: seconds per clock tick
    ticks: int        #: ticks between grid points
    n15: int          #: grid intervals in the longest 15 ms window
    n36: int          #: ... and 36 ms window
    per_step: int     #: most grid points one step can cross


def grid_of(static) -> Grid:
    """The HIC grid of a dynamics.Static (stepping.hic_grid_ticks, hic_ring_size)."""
    from fallsweep.physics import stepping
    levels = static.n_levels
    gt = stepping.hic_grid_ticks(levels) if levels else 1
    dt_grid = gt * static.quantum
    n15 = max(1, int(np.floor(0.015 / dt_grid + 1e-9)))
    n36 = max(1, int(np.floor(0.036 / dt_grid + 1e-9)))
    return Grid(float(static.quantum), int(gt), n15, n36, max(1, (2 ** levels) // gt))


def init(n36: int, dtype=jnp.float32) -> Carry:
    G = 15
    z = lambda *s: jnp.zeros(s, dtype)
    return Carry(
        peak_force=z(G), peak_time=z(G), first_contact=jnp.full((G,), jnp.inf, dtype),
        contact_speed=z(G), touching0=jnp.zeros((G,), bool), head_vel_prev=z(3),
        head_peak_acc_g=z(), hic_ring=z(n36), hic_int=z(), hic_k=jnp.ones((), jnp.int32),
        ticks_prev=jnp.zeros((), jnp.int32), hic15=z(), hic36=z(),
        head_peak_w=z(), head_peak_w_axes=z(3), last_moving=z(), max_depth=z(), max_speed=z(),
        floor0=jnp.zeros((G,), bool), landing_time=jnp.asarray(jnp.inf, dtype),
        landing_pos=z(2, 3), step=jnp.zeros((), jnp.int32))


def segment_velocities(cvel, xipos, subtree_com_root):
    """(G, 3) CoM linear velocities and (G, 3) angular velocities (world)."""
    w, v = cvel[:, :3], cvel[:, 3:]
    return v + jnp.cross(w, xipos - subtree_com_root), w


def hic_fold(ring, hic_int, hic_k, hic15, hic36, a_g, ticks_prev, ticks, grid: Grid):
    """Fold a step [ticks_prev, ticks] of constant head acceleration ``a_g`` (g) into the HIC
    ring: each grid point it reaches gets the exact integral and closes every window ending
    there.  Returns (ring, integral at ticks, next grid point, hic15, hic36)."""
    dtype = ring.dtype
    q = grid.quantum
    n36 = ring.shape[0]
    j = jnp.arange(n36, 0, -1)                   # ring[i] is the grid point (n36 - i) back
    width = (j * grid.ticks).astype(dtype) * q
    for m in range(grid.per_step):
        k = hic_k + m
        tk = k * grid.ticks
        ok = (tk <= ticks) & (tk > ticks_prev)
        I_k = hic_int + a_g * ((tk - ticks_prev).astype(dtype) * q)
        valid = (k - j) >= 0
        avg = jnp.maximum(I_k - ring, 0.0) / width
        hic = jnp.where(valid, width * avg ** 2.5, 0.0)
        hic36 = jnp.where(ok, jnp.maximum(hic36, jnp.max(hic)), hic36)
        hic15 = jnp.where(ok, jnp.maximum(hic15, jnp.max(jnp.where(j <= grid.n15, hic, 0.0))),
                          hic15)
        ring = jnp.where(ok, jnp.concatenate([ring[1:], I_k[None]]), ring)
    reached = jnp.maximum(ticks // grid.ticks + 1, hic_k)
    return ring, hic_int + a_g * ((ticks - ticks_prev).astype(dtype) * q), reached, hic15, hic36


def update(c: Carry, ticks, head: int, pelvis: int, env_force, env_depth, floor_depth, com_pos,
           com_vel, ang_vel, head_xmat, grid: Grid) -> Carry:
    """Fold one accepted step's start (clock ``ticks``, int32) into the carry.  env_force/depth,
    floor_depth (G,), com_pos/vel, ang_vel (G, 3) at that time."""
    ticks = jnp.asarray(ticks).astype(jnp.int32)
    t = ticks.astype(env_force.dtype) * grid.quantum
    first = c.step == 0
    in_contact = env_depth > 0.0
    # the body starts settled on its support (zero penetration); whatever touches within the
    # first SUPPORT_WINDOW_S is the initial support, not an impact
    support = t < SUPPORT_WINDOW_S
    touching0 = jnp.where(support, c.touching0 | in_contact, c.touching0)
    new_peak = env_force > c.peak_force
    peak_force = jnp.where(new_peak, env_force, c.peak_force)
    peak_time = jnp.where(new_peak, t, c.peak_time)
    speed = jnp.linalg.norm(com_vel, axis=-1)
    hit = in_contact & ~touching0 & jnp.isinf(c.first_contact) & ~support
    first_contact = jnp.where(hit, t, c.first_contact)
    contact_speed = jnp.where(hit, speed, c.contact_speed)

    # head proper acceleration: the mean over the step that ended now (velocity difference over
    # its length), in g
    vh = com_vel[head]
    h_prev = jnp.maximum(ticks - c.ticks_prev, 1).astype(vh.dtype) * grid.quantum
    acc = (vh - c.head_vel_prev) / h_prev - jnp.array([0.0, 0.0, -G0], vh.dtype)
    a_g = jnp.where(first, 0.0, jnp.linalg.norm(acc) / G0)
    ring, hic_int, hic_k, hic15, hic36 = hic_fold(
        c.hic_ring, c.hic_int, c.hic_k, c.hic15, c.hic36, a_g, c.ticks_prev, ticks, grid)

    on_floor = floor_depth > 0.0
    floor0 = jnp.where(support, c.floor0 | on_floor, c.floor0)
    lands = jnp.any(on_floor & ~floor0) & jnp.isinf(c.landing_time) & ~support
    landing_time = jnp.where(lands, t, c.landing_time)
    landing_pos = jnp.where(lands, jnp.stack([com_pos[head], com_pos[pelvis]]), c.landing_pos)

    w_local = head_xmat.T @ ang_vel[head]
    moving = jnp.max(speed) > REST_SPEED_MPS
    return Carry(
        peak_force=peak_force, peak_time=peak_time, first_contact=first_contact,
        contact_speed=contact_speed, touching0=touching0, head_vel_prev=vh,
        head_peak_acc_g=jnp.maximum(c.head_peak_acc_g, a_g), hic_ring=ring, hic_int=hic_int,
        hic_k=hic_k, ticks_prev=ticks, hic15=hic15, hic36=hic36,
        head_peak_w=jnp.maximum(c.head_peak_w, jnp.linalg.norm(ang_vel[head])),
        head_peak_w_axes=jnp.maximum(c.head_peak_w_axes, jnp.abs(w_local)),
        last_moving=jnp.where(moving, t, c.last_moving),
        max_depth=jnp.maximum(c.max_depth, jnp.max(env_depth)),
        max_speed=jnp.maximum(c.max_speed, jnp.max(speed)),
        floor0=floor0, landing_time=landing_time, landing_pos=landing_pos,
        step=c.step + 1)


def airborne(c: Carry, xipos, last_env_depth):
    """Still in the air at the end: no segment touched the environment (floor, platform, wall,
    railing) at the last step (``last_env_depth`` (G,) all 0), the body never reached the floor
    after its initial support (no landing), and every segment CoM is above the floor (z > 0).
    A fall off a platform still in flight, or a jump not yet come down; not a bounce after
    the landing (docs/decisions.md S1)."""
    return ((c.step > 0) & jnp.all(last_env_depth <= 0.0) & jnp.isinf(c.landing_time)
            & jnp.all(xipos[:, 2] > 0.0))


def status_code(c: Carry, t_end, qpos, xipos, last_env_depth=None):
    """The fall's status code (fallsweep.physics.status.STATUS), the first that applies: 1
    unstable (non-finite state or a segment faster than UNSTABLE_SPEED_MPS), 2 penetration
    (deeper than PENETRATION_LIMIT_M), 4 airborne (:func:`airborne`; only with
    ``last_env_depth``), 3 not_at_rest (moving in the last REST_WINDOW_S), else 0 ok.  The one
    status rule of both backends: MJX passes its state's last step sample
    (fallsweep.physics.batch.finish), the native backend the last step of its C record
    (fallsweep.physics.native), both fold the same carry and call this."""
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.isfinite(c.max_speed)
    unstable = (~finite) | (c.max_speed > UNSTABLE_SPEED_MPS)
    not_at_rest = jnp.where(c.last_moving >= t_end - REST_WINDOW_S, 3, 0)
    if last_env_depth is not None:
        not_at_rest = jnp.where(airborne(c, xipos, last_env_depth), 4, not_at_rest)
    return jnp.where(unstable, 1, jnp.where(c.max_depth > PENETRATION_LIMIT_M, 2, not_at_rest))


def finalize(c: Carry, t_end, qpos, xipos, torso_xmat, last_env_depth=None):
    """Per-fall results (a flat dict of arrays) from the final carry and state;
    ``last_env_depth``: the (G,) environment contact depths of the last step (the airborne
    status; without it a fall in flight is not_at_rest, as before it existed)."""
    crit = jnp.asarray(BRIC_CRIT_RADPS, c.head_peak_w_axes.dtype)
    bric = jnp.sqrt(jnp.sum((c.head_peak_w_axes / crit) ** 2))
    status = status_code(c, t_end, qpos, xipos, last_env_depth)
    first_seg = jnp.argmin(c.first_contact)
    return dict(
        status=status.astype(jnp.int32),
        peak_force=c.peak_force, peak_time=c.peak_time, first_contact=c.first_contact,
        contact_speed=c.contact_speed, first_segment=jnp.where(jnp.isinf(c.first_contact[first_seg]), -1, first_seg),
        head_peak_acc_g=c.head_peak_acc_g, hic15=c.hic15, hic36=c.hic36,
        head_peak_w=c.head_peak_w, bric=bric, rest_time=c.last_moving, max_depth=c.max_depth,
        max_speed=c.max_speed, qpos=qpos, xipos=xipos, torso_xmat=torso_xmat,
        landing_time=c.landing_time, landing_pos=c.landing_pos)
