"""Coarse labels of a final body position (supine, prone, left/right side, sitting), pure NumPy
(host side: the results table labels the final state the reductions carry).

Thresholds: the upper-torso anterior axis (x of its frame) pointing up within 45 deg of
vertical = supine, down = prone; otherwise the lateral axis decides the side.  Sitting: trunk
long axis within 45 deg of vertical with the pelvis below 0.35 m above its resting surface.
"""

from __future__ import annotations

import numpy as np

LABELS = ("supine", "prone", "left_side", "right_side", "sitting", "upright")


def label_code(torso_xmat, pelvis_height_m):
    """Integer index into LABELS.  torso_xmat (..., 3, 3) world rotation of the upper torso.

    Evaluated in float32 (the precision of the simulated state), as it always was."""
    torso_xmat = np.asarray(torso_xmat, np.float32)
    pelvis_height_m = np.asarray(pelvis_height_m, np.float32)
    anterior_z = torso_xmat[..., 2, 0]
    left_z = torso_xmat[..., 2, 1]
    up_z = torso_xmat[..., 2, 2]
    c45 = np.sqrt(np.float32(0.5))
    upright = up_z > c45
    code = np.where(anterior_z > c45, 0,
           np.where(anterior_z < -c45, 1,
           np.where(left_z < 0.0, 2, 3)))     # left side down: the left axis points down
    code = np.where(upright & (pelvis_height_m < 0.35), 4, np.where(upright, 5, code))
    return code
