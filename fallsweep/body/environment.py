"""The scene: floor, optional platform (ledge, balcony, scaffold), optional wall and railing.

MJX cannot collide ellipsoids with boxes or meshes, so fallsweep represents the scene by convex
sets whose contact with an ellipsoid it computes exactly in JAX (fallsweep.physics.contact):

* floor: the half-space z <= 0 (world frame);
* platform: the quarter-space {x <= edge_x, z <= height} - a slab of the given height whose front
  edge is the line x = edge_x, z = height, infinite to the back and sideways.  Falls go toward +x;
* wall: the half-space x >= wall_x (a facade or wall in front of / behind the subject);
* railing: a horizontal bar, a cylinder of radius r along y through (x, z).

Every dimension is a traced, sweepable number; a feature is switched off by its flag (0.0/1.0)
so one compiled program serves scenes with and without it.

How deep each set reaches into the body's contact ellipsoids at the start of a fall (NumPy,
the same support-function geometry as fallsweep.physics.contact): :func:`wall_depth`,
:func:`railing_depth`; with :func:`railing_in_platform` for the bar against the slab.  A set is
clear of the start when it reaches at most SCENE_TOL_M into every ellipsoid; the scene check
(fallsweep.scene) refuses the scenes where it does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .contacts import ENVIRONMENT_CONTACT, ContactLaw

#: how far an environment body may reach into a contact ellipsoid of the body at its start and
#: still be clear of it (m): above the static sink of a standing body on the rigid law of its
#: feet (0.3 mm, fallsweep.body.contacts), far below any overlap that is not a contact
#: (docs/decisions.md S6)
SCENE_TOL_M = 1e-3


class SceneParams(NamedTuple):
    """Traced scene parameters (all scalars).  Units: metres, flags 0/1."""

    platform_on: float
    platform_height_m: float
    platform_edge_x_m: float
    wall_on: float
    wall_x_m: float
    railing_on: float
    railing_x_m: float
    railing_z_m: float
    railing_radius_m: float


@dataclass(frozen=True)
class Environment:
    """What the subject stands on and may hit.

    platform_height_m: height of the platform top above the floor; None = no platform (the
    subject stands on the floor).  platform_edge_x_m: x of the platform's front edge (the body
    starts behind it, at x = 0).  wall_x_m: x of a wall face, or None.  railing: (x, z, radius)
    of a horizontal bar, or None.
    """

    platform_height_m: float | None = None
    platform_edge_x_m: float = 0.3
    wall_x_m: float | None = None
    railing: tuple[float, float, float] | None = None
    contact: ContactLaw = field(default=ENVIRONMENT_CONTACT)

    def __post_init__(self):
        if self.platform_height_m is not None and not (0.0 < self.platform_height_m <= 100.0):
            raise ValueError(
                f"Environment.platform_height_m = {self.platform_height_m} is out of range; "
                "allowed (0, 100] m or None")
        if self.railing is not None and (len(self.railing) != 3 or self.railing[2] <= 0):
            raise ValueError("Environment.railing must be (x_m, z_m, radius_m) with radius > 0")

    @property
    def standing_height_m(self) -> float:
        """Height of the surface the subject starts on."""
        return float(self.platform_height_m or 0.0)

    def scene_params(self) -> SceneParams:
        rx, rz, rr = self.railing if self.railing is not None else (0.0, -10.0, 0.01)
        return SceneParams(
            platform_on=float(self.platform_height_m is not None),
            platform_height_m=float(self.platform_height_m or 0.0),
            platform_edge_x_m=float(self.platform_edge_x_m),
            wall_on=float(self.wall_x_m is not None),
            wall_x_m=float(self.wall_x_m if self.wall_x_m is not None else 1e3),
            railing_on=float(self.railing is not None),
            railing_x_m=float(rx), railing_z_m=float(rz), railing_radius_m=float(rr),
        )


# --------------------------------------------------------------------------------------------
# How deep the scene's sets reach into the body (NumPy; fallsweep.body.pose.StartPose)
# --------------------------------------------------------------------------------------------

#: directions of the full circle in the x-z plane on which the railing's depth is taken
#: (0.25 deg apart: below 1e-5 m of error for segment-sized ellipsoids)
_RAIL_DIRS = np.linspace(0.0, 2 * np.pi, 1440, endpoint=False)


def wall_depth(pose, wall_x_m: float) -> np.ndarray:
    """(n, 15) how far the wall, the half-space x >= wall_x_m, reaches into each ellipsoid of
    ``pose`` (fallsweep.body.pose.StartPose); <= 0: clear of it by that much."""
    return pose.support((1.0, 0.0, 0.0)) - float(wall_x_m)


def railing_depth(pose, railing) -> np.ndarray:
    """(n, 15) how far the railing, a cylinder along y through (x, z) of radius r, reaches into
    each ellipsoid of ``pose``: min over directions u of the x-z plane of h_E(u) - u.(x, z) + r
    (the penetration depth of two convex sets, fallsweep.physics.contact); -inf where their
    bounding boxes are apart (clear)."""
    x, z, r = (float(v) for v in railing)
    hx, hz = pose.support((1.0, 0.0, 0.0)), pose.support((0.0, 0.0, 1.0))
    lx, lz = -pose.support((-1.0, 0.0, 0.0)), -pose.support((0.0, 0.0, -1.0))
    out = np.full(hx.shape, -np.inf)
    near = np.nonzero((hx >= x - r) & (lx <= x + r) & (hz >= z - r) & (lz <= z + r))
    u = np.stack([np.cos(_RAIL_DIRS), np.zeros_like(_RAIL_DIRS), np.sin(_RAIL_DIRS)], -1)
    disc = u[:, 0] * x + u[:, 2] * z - r                          # (d,) -h_disc(-u)
    for k in range(0, len(near[0]), 256):                          # 256 ellipsoids at a time
        i, g = near[0][k:k + 256], near[1][k:k + 256]
        c, R, a = pose.centre[i, g], pose.rot[i, g], pose.semi[i, g]
        local = np.einsum("dj,mji->mdi", u, R)                     # R^T u, (m, d, 3)
        h = c @ u.T + np.sqrt(np.einsum("mdi,mi->md", local ** 2, a ** 2))
        out[i, g] = np.min(h - disc, axis=1)
    return out


def railing_in_platform(railing, height_m: float, edge_x_m: float) -> float:
    """How far the railing's bar reaches into the platform, the quarter-space {x <= edge,
    z <= height} (m; <= 0: clear of it)."""
    x, z, r = (float(v) for v in railing)
    if x <= edge_x_m and z <= height_m:                  # its axis inside the slab
        return r + min(edge_x_m - x, height_m - z)
    return r - float(np.hypot(max(x - edge_x_m, 0.0), max(z - height_m, 0.0)))
