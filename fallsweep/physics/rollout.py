"""One fall with its trajectory, for one candidate, replay and tests.

``simulate`` runs fallsweep.physics.batch.rollout_recorded (the same pure rollout the sweep
vmaps, with the reductions in the carry) and also returns a trajectory sampled every ``every``
steps.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import numpy as np
from mujoco import mjx

from fallsweep.physics.batch import BodyFields, FallInputs, rollout_recorded
from fallsweep.physics.dynamics import Controls, PhysicsParams, canonical, static_of


def put(model) -> mjx.Model:
    return mjx.put_model(model.mj_model)


def model_body_fields(model) -> BodyFields:
    m = model.mj_model
    return BodyFields(m.body_pos, m.body_ipos, m.body_mass, m.body_inertia, m.geom_pos, m.geom_size)


def simulate(model, qpos, qvel, params: PhysicsParams, ctrl: Controls, duration_s: float,
             every: int = 1, mx: mjx.Model | None = None, settle: bool = False, static=None):
    """Simulate one fall of ``model`` from (qpos, qvel) for ``duration_s``.

    Returns (results dict of the online reductions, TrajectorySample with a leading time axis:
    for every ``every`` largest steps of time, the last step taken by then; on fixed steps,
    every ``every`` steps).  ``settle`` lowers the body onto its start surface first;
    ``static``: the stepping (default ``static_of(model)``, adaptive)."""
    mx = put(model) if mx is None else mx
    n = int(round(duration_s / model.dt))
    n = (n // every) * every
    inp = FallInputs(qpos=np.asarray(qpos), qvel=np.asarray(qvel),
                     start_z=model.environment.standing_height_m, settle=float(settle),
                     ctrl=ctrl, params=params, body=model_body_fields(model))
    head, torso = model.segment_index("head"), model.segment_index("upper_torso")
    static = static_of(model) if static is None else static
    return rollout_recorded(static, mx, canonical(inp), n, every, head, torso)
