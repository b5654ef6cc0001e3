"""The stepping scheme's constants (pure Python, no JAX: the config reads its bounds).

Each constant's reason is given where it is set; the scheme itself is fallsweep.physics.stepping
(docs/decisions.md T1-T6).
"""

from __future__ import annotations

import math

#: Step levels below dt_max: the finest step is dt_max / 512 (7.6 us at the default 3.9 ms).
LEVELS = 9
#: The default maximum step: 2^-8 s = 3.9 ms (decision T13: at rest and in slow motion the error
#: control takes it once the friction is integrated implicitly (T11); before, 2^-11 s, which
#: every fall took at rest); a power of two, so that the tick of 2^-17 s = 7.63 us and every
#: step are exact binary fractions of a second.
DT_MAX_S = 2.0 ** -8
#: Allowed maximum steps (s): below 0.12 ms the adaptive scheme gains nothing; above 2^-8 s the
#: friction anchors' springs (up to about 600 rad/s on a loaded foot) are no longer resolved
#: (docs/decisions.md T5, T13).
DT_MAX_RANGE_S = (1.0e-4, 2.0 ** -8)
#: Default local error tolerance (m, or rad at 1 m): bench/convergence.py.
TOLERANCE_M = 3.0e-7
#: looser tolerances move the head peak of the 6 m platform fall by more than 2 % (1e-6: +3.2 %;
#: bench/RESULTS.md)
TOLERANCE_RANGE_M = (1.0e-9, 3.0e-7)
#: fixed steps (scheme = "fixed", references): at most 20 us (head peak within 0.5 % of the
#: extrapolated limit in scenario 4; 18 % low at 0.49 ms)
FIXED_DT_RANGE_S = (1.0e-6, 2.0e-5)
#: theta of the linearly implicit step (1/2: average acceleration, no numerical damping of a
#: resolved oscillation; 1: the earlier backward-Euler-like step, 18 % low head peaks at 0.5 ms).
THETA = 0.5
SAFETY = 0.9
#: coarsen when doubling the step (error x 8) would still keep e <= SAFETY x tol
COARSEN = SAFETY / 8.0
#: the reference step of the explicit friction's viscous cap (DAMPING_CAP m / FRICTION_DT_S):
#: a constant of the friction law, not the step taken, so the law does not change with the step
FRICTION_DT_S = 5.0e-4


#: the step during environment impacts (contact.ContactOutput.impact): the scheme's linearly
#: implicit step uses an approximate Jacobian (normal contact stiffness and damping, hard stops;
#: not the joint laws' elasticity nor the contact geometry), so it converges at first order in
#: impacts whatever the error estimate says; 2^-16 s keeps the head peak and HIC15 of the
#: reference falls within 1 % of the extrapolated limit (bench/RESULTS.md)
IMPACT_DT_S = 2.0 ** -16
#: a segment approaching a surface faster than 1 m/s takes steps of at most its gap / (1.5 x its
#: approach speed) (decision T12): the gap shrinks by a third or more a step, so the step
#: falls geometrically to IMPACT_DT_S as it arrives (a few steps, whatever the largest step)
#: and the impact itself starts at the impact step; the earlier rule (IMPACT_DT_S within 1.5
#: largest steps of the surface) took n x 1.5 dt_max / IMPACT_DT_S fine steps per approach
IMPACT_HORIZON = 1.5


def impact_level(dt_max: float, levels: int) -> int:
    """The level whose step is at most IMPACT_DT_S."""
    return int(min(levels, max(0, math.ceil(math.log2(dt_max / IMPACT_DT_S) - 1e-9))))
