"""The adaptive clock of one fall: step sizes, the local error estimate, accept / reject.

Scheme (docs/decisions.md T1-T7).  Each fall keeps its own clock, an integer number of ticks of
``quantum = dt_max / 2**LEVELS``, and its own step level j (step ``dt_max / 2**j``, j = 0 the
coarsest, j = LEVELS the finest).  A step:

0. is at most IMPACT_DT_S (2^-16 s) while a segment hits the environment faster than 1 m/s or
   is about to (contact.ContactOutput.impact; T3: the step is first order in impacts, which
   the estimate below does not see);
1. is cut to end at the fall's end and at the next switching event (push on / off, release of
   the set-up drive: :func:`event_tick`), so a switch always falls on a step boundary;
2. solves the linearly implicit average-acceleration (trapezoidal, theta = 1/2) step of
   fallsweep.physics.dynamics for its mean acceleration a*;
3. estimates its local position error with the Zienkiewicz & Xie (1991) estimator of the
   Newmark average-acceleration rule, e = h^2 (beta - 1/6) |a_{n+1} - a_n| with beta = 1/4,
   written with the mean accelerations of this and the previous step (a*_n - a*_{n-1} spans
   (h_n + h_{n-1}) / 2, hence the factor 2 h / (h + h_prev)); max norm over the DoFs, metres
   for the root translation and radians (a metre at 1 m) for the rotations;
4. is rejected (state unchanged, level raised so that the predicted error is below ``SAFETY``
   of the tolerance, local error ~ h^3) when e > tol, except at the finest level, which always
   accepts (counted); an accepted step coarsens one level when the error of a step twice as
   long would still be within SAFETY x tol (e <= COARSEN tol).

The first step of a fall and a step that starts on a switching event carry no estimate (no
previous acceleration of the same forces); a fall starts at the finest level and coarsens a
level per step.  Integer clocks make every time exact in float32 and float64 alike, so both
engines see the same step sizes and event ticks, and time never drifts over 10^5 steps.

Fixed stepping (``adaptive = False``) is the same code with one level: every step is dt_max
(the reference runs of the convergence study, bench/convergence.py).

C twin: ``lane_step`` in fallsweep/native/fallsweep_native.c (event_tick, the controller).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fallsweep.physics.scheme import (COARSEN, DT_MAX_RANGE_S, DT_MAX_S, FIXED_DT_RANGE_S,  # noqa: F401
                                      FRICTION_DT_S, IMPACT_DT_S, IMPACT_HORIZON, LEVELS,
                                      SAFETY, THETA, TOLERANCE_M, TOLERANCE_RANGE_M,
                                      impact_level)


class Clock(NamedTuple):
    """One fall's clock (all traced)."""

    ticks: jnp.ndarray      # int32: time = ticks * quantum
    level: jnp.ndarray      # int32: step = dt_max / 2**level
    have: jnp.ndarray       # bool: a_prev is the previous accepted step's acceleration
    h_prev: jnp.ndarray     # size of the previous accepted step (s)
    a_prev: jnp.ndarray     # (nv,) its mean acceleration
    n_accepted: jnp.ndarray  # int32
    n_rejected: jnp.ndarray  # int32
    n_floor: jnp.ndarray    # int32: accepted at the finest level above tolerance
    err_max: jnp.ndarray    # largest accepted error estimate


def quantum(dt_max: float, levels: int) -> float:
    return float(dt_max) / 2 ** int(levels)


def start_clock(nv: int, levels: int, dtype=jnp.float32) -> Clock:
    z = lambda: jnp.zeros((), jnp.int32)
    return Clock(ticks=z(), level=jnp.asarray(levels, jnp.int32), have=jnp.zeros((), bool),
                 h_prev=jnp.zeros((), dtype), a_prev=jnp.zeros((nv,), dtype), n_accepted=z(),
                 n_rejected=z(), n_floor=z(), err_max=jnp.zeros((), dtype))


def contact_level(impact, approach_dt, dt_max: float, floor: int):
    """The finest level the contacts ask for (decisions T3, T12): ``floor`` (IMPACT_DT_S) in an
    impact, else the coarsest level whose step is at most ``approach_dt`` (0 where it is inf),
    at most ``floor``.  C twin: ``contact_level`` in fallsweep_native.c."""
    need = jnp.ceil(jnp.log2(dt_max / approach_dt))
    need = jnp.clip(jnp.where(jnp.isfinite(need), need, 0.0), 0, floor).astype(jnp.int32)
    return jnp.where(impact, jnp.int32(floor), need)


def event_tick(t_event, q: float):
    """The first tick at or after ``t_event`` (1e-3 tick tolerance: an event on a tick is on it
    in float32 and float64 alike); int32, clipped to +-2^30."""
    k = jnp.ceil(t_event / q - 1e-3)
    return jnp.clip(k, -2.0 ** 30, 2.0 ** 30).astype(jnp.int32)


def step_ticks(clock: Clock, end_ticks, events, levels: int):
    """(ticks of the step at the clock's level, cut to the end and to the next event;
    whether the step starts on an event)."""
    room = end_ticks - clock.ticks
    ahead = jnp.where(events > clock.ticks, events - clock.ticks, room)   # events: (E,) ticks
    room = jnp.minimum(room, jnp.min(ahead))
    nt = jnp.left_shift(jnp.int32(1), jnp.int32(levels) - clock.level)
    return jnp.minimum(nt, room), jnp.any(events == clock.ticks)


def local_error(clock: Clock, a, h, at_event):
    """Zienkiewicz & Xie (1991) local error estimate of the step (see the module docstring)."""
    d = jnp.max(jnp.abs(a - clock.a_prev))
    e = h * h / 12.0 * d * (2.0 * h / (h + clock.h_prev))
    e = jnp.where(jnp.isfinite(e), e, jnp.inf)
    return jnp.where(clock.have & ~at_event, e, 0.0)


def control(clock: Clock, err, tol: float, levels: int, adaptive: bool):
    """(accept, new level) for a step of error ``err`` at the clock's level."""
    level = clock.level
    if not adaptive:
        return jnp.ones((), bool), level
    reject = (err > tol) & (level < levels)
    r = jnp.cbrt(err / tol) / SAFETY
    up = jnp.clip(jnp.ceil(jnp.log2(jnp.maximum(r, 1.0))).astype(jnp.int32), 1, levels - level)
    coarsen = (level > 0) & (err <= tol * COARSEN)
    new = jnp.where(reject, level + up, jnp.where(coarsen, level - 1, level))
    return ~reject, new


def advance_clock(clock: Clock, accept, tried, level, nt, h, a, err, tol: float,
                  adaptive: bool) -> Clock:
    """The clock after an attempt (accepted: time moves, a_prev = a; ``tried`` False: the
    fall was at its end, nothing counted).  As the C twin counts: a rejection is a tried
    attempt not accepted; steps at the floor only on the adaptive scheme."""
    w = lambda new, old: jnp.where(accept, new, old)
    floor = accept & (err > tol) if adaptive else jnp.zeros((), bool)
    return Clock(ticks=w(clock.ticks + nt, clock.ticks), level=level,
                 have=w(jnp.ones((), bool), clock.have), h_prev=w(h, clock.h_prev),
                 a_prev=w(a.astype(clock.a_prev.dtype), clock.a_prev),
                 n_accepted=clock.n_accepted + accept.astype(jnp.int32),
                 n_rejected=clock.n_rejected + (tried & ~accept).astype(jnp.int32),
                 n_floor=clock.n_floor + floor.astype(jnp.int32),
                 err_max=w(jnp.maximum(clock.err_max, err), clock.err_max))
