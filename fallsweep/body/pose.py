"""The body's contact ellipsoids where a fall starts: joint angles, whole-body orientation and
the settle onto the start surface, in NumPy (no MuJoCo), for many start poses at once.

This is the start that fallsweep.scenario gives the physics (its conventions, repeated here
only as what the numbers mean): segment frames at their proximal joint centres, aligned with
the world at straight standing (fallsweep.body.anthropometry); each hinge of a segment turns it
about its axis (fallsweep.body.joints.DOFS, in their order: MuJoCo composes the hinges of one
body that way); the whole body is rotated by R = Rz(yaw) Ry(pitch) Rx(roll) about the point
of the floor below the mid-hip point; then it is moved vertically so that its lowest point is
on the start surface plus ``root_height_offset_m`` (fallsweep.physics.batch.initial_data).
tests/test_scene.py checks the ellipsoids against MuJoCo's kinematics of the built model.

Used by the scene check (fallsweep.scene) to test the scene against the body at its start.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fallsweep.body.anthropometry import standing_ellipsoids
from fallsweep.body.joints import DOFS
from fallsweep.body.segments import PARENT, SEGMENTS

__all__ = ["StartPose", "start_poses", "rotation"]

_SEG = {s: i for i, s in enumerate(SEGMENTS)}
#: segments parent-first (fallsweep.body.segments.TREE_ORDER), as indices into SEGMENTS
_ORDER = [_SEG[s] for s in ("lower_torso", "central_torso", "upper_torso", "neck", "head",
                            "r_upper_arm", "r_lower_arm", "l_upper_arm", "l_lower_arm",
                            "r_upper_leg", "r_lower_leg", "r_foot", "l_upper_leg",
                            "l_lower_leg", "l_foot")]
_PARENT = {_SEG[s]: (None if p is None else _SEG[p]) for s, (p, _) in PARENT.items()}
#: (segment index, DoF index, axis) of every hinge, in DOFS order
_HINGES = [(_SEG[d.segment], k, np.asarray(d.axis, float)) for k, d in enumerate(DOFS)]


class StartPose(NamedTuple):
    """Contact ellipsoids of n start poses, segments in fallsweep.body.segments.SEGMENTS
    order: ``centre`` (n, 15, 3) m, ``rot`` (n, 15, 3, 3) each ellipsoid's axes (columns) in
    the world, ``semi`` (n, 15, 3) its semi-axes (m)."""

    centre: np.ndarray
    rot: np.ndarray
    semi: np.ndarray

    def support(self, u) -> np.ndarray:
        """(n, 15) the largest u . p over each ellipsoid (its support function in the
        world direction ``u``, (3,) or (n, 3) or (n, 15, 3))."""
        u = np.broadcast_to(np.asarray(u, float), self.centre.shape)
        local = np.einsum("ngji,ngj->ngi", self.rot, u)          # R^T u
        return np.einsum("ngi,ngi->ng", self.centre, u) + np.sqrt(
            np.einsum("ngi,ngi->ng", local ** 2, self.semi ** 2))


def rotation(axis, angle) -> np.ndarray:
    """(n, 3, 3) rotations by ``angle`` (n,) rad about the unit ``axis`` (3,) (right hand)."""
    a = np.asarray(angle, float)
    x, y, z = axis
    c, s = np.cos(a), np.sin(a)
    t = 1.0 - c
    return np.stack([
        np.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s], -1),
        np.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s], -1),
        np.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t], -1)], -2)


def start_poses(subjects, joints_deg, pitch_deg, roll_deg, yaw_deg, surface_z_m,
                offset_m) -> StartPose:
    """The contact ellipsoids of n starts: ``subjects`` (n Subjects; the body's dimensions),
    ``joints_deg`` (n, 26) joint angles in DOFS order, the whole-body orientation (n,) deg, the
    start surface height (n,) m (platform top or 0) and ``offset_m`` (n,), the
    ``root_height_offset_m`` above it."""
    subjects = list(subjects)
    n = len(subjects)
    q = np.deg2rad(np.asarray(joints_deg, float).reshape(n, len(DOFS)))
    body = {}
    for s in dict.fromkeys(subjects):
        body[s] = standing_ellipsoids(s)
    prox = np.stack([body[s][0] for s in subjects])              # (n, 15, 3)
    ell = np.stack([body[s][1] for s in subjects])
    semi = np.stack([body[s][2] for s in subjects])
    origin = np.zeros((n, 15, 3))
    rot = np.zeros((n, 15, 3, 3))
    for g in _ORDER:
        p = _PARENT[g]
        if p is None:
            origin[:, g], R = prox[:, g], np.broadcast_to(np.eye(3), (n, 3, 3))
        else:
            origin[:, g] = origin[:, p] + np.einsum("nij,nj->ni", rot[:, p],
                                                    prox[:, g] - prox[:, p])
            R = rot[:, p]
        for seg, k, axis in _HINGES:
            if seg == g:
                R = R @ rotation(axis, q[:, k])
        rot[:, g] = R
    centre = origin + np.einsum("ngij,ngj->ngi", rot, ell - prox)
    W = _whole_body(np.deg2rad(yaw_deg), np.deg2rad(pitch_deg), np.deg2rad(roll_deg), n)
    centre = np.einsum("nij,ngj->ngi", W, centre)                # about the floor below the hips
    rot = np.einsum("nij,ngjk->ngik", W, rot)
    pose = StartPose(centre, rot, semi)
    lowest = -pose.support((0.0, 0.0, -1.0)).max(axis=1)        # (n,) the body's lowest point
    lift = np.asarray(surface_z_m, float) + np.asarray(offset_m, float) - lowest
    centre = centre + np.stack([np.zeros(n), np.zeros(n), lift], -1)[:, None, :]
    return StartPose(centre, rot, semi)


def _whole_body(yaw, pitch, roll, n) -> np.ndarray:
    """(n, 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll) (rad)."""
    b = lambda a: np.broadcast_to(np.asarray(a, float), (n,))  # noqa: E731
    return (rotation((0.0, 0.0, 1.0), b(yaw)) @ rotation((0.0, 1.0, 0.0), b(pitch))
            @ rotation((1.0, 0.0, 0.0), b(roll)))
