"""Falls that end at rest (issue 33, docs/decisions.md T10): a fall whose body is at rest ends
there, on both engines, and its table row is what running on to ``duration_s`` gives: the
same status and posture label, final positions within 1 mm, every reduction equal (the resting
contact forces to 1 N); a lane refilled after a rest end gives the row of the same fall run in
its own chunk."""

import numpy as np
import pandas as pd
import pytest

from fallsweep import space as space_mod
from fallsweep.config import load_config
from fallsweep.engine import Engine, chunk_rows
from fallsweep.physics import reductions as red
from fallsweep.results import results_frame
from fallsweep.scenario import scenario_of

#: reductions compared exactly; the peak forces (a resting segment's force may creep by a
#: fraction of a newton after the end) to RESTING_FORCE_N
EXACT = ("status", "first_contact", "contact_speed", "contact_vz", "first_segment",
         "head_peak_acc_g", "hic15", "hic36", "head_peak_w", "bric", "rest_time", "max_depth",
         "max_speed", "landing_time", "landing_pos")
RESTING_FORCE_N = 1.0


def _compare(ended: dict, run_on: dict, duration_s: float, lanes=None, rtol=0.0):
    """The rest-ended results against running on (both dicts of a backend's reductions), on
    ``lanes`` (default every lane); ``rtol``: the reductions' relative tolerance (0: equal)."""
    early = ended["time_end"] < duration_s - 1e-6
    assert early.any(), "no fall ended at rest: the test exercises nothing"
    assert np.all(run_on["time_end"] >= duration_s - 1e-6)
    assert np.all(ended["status"][early] == red.STATUS.index("ok"))
    at = np.arange(len(early)) if lanes is None else lanes
    moved = np.linalg.norm(ended["xipos"][at] - run_on["xipos"][at], axis=-1).max(axis=-1)
    assert moved.max() < 1e-3, moved
    for k in EXACT:
        np.testing.assert_allclose(ended[k][at], run_on[k][at], rtol=rtol, atol=1e-6 if rtol else 0,
                                   err_msg=k)
    np.testing.assert_allclose(ended["peak_force"][at], run_on["peak_force"][at], rtol=1e-4,
                               atol=RESTING_FORCE_N)
    return early


def test_native_rest_end_equals_running_on():
    """Twelve of the quickstart's pushed falls, 4.5 s, native (float64)."""
    cfg = load_config("quickstart", ["n_samples=12", "chunk_size=12", "backend=native",
                                     "simulation.duration_s=4.5"])
    sc = scenario_of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    n = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    from fallsweep.physics.native import rollouts_native
    inputs = sc.inputs(rows)
    ended = rollouts_native(sc.static, sc.model, inputs, n, sc.head, sc.torso)
    run_on = rollouts_native(sc.static._replace(rest_end=False), sc.model, inputs, n, sc.head,
                             sc.torso)
    early = _compare(ended, run_on, n * cfg.simulation.dt_s)
    # the rest end saves the steps after it
    assert (ended["steps_accepted"][early] < run_on["steps_accepted"][early]).all()
    # the table: labels and the end time recorded
    a, b = results_frame(rows, ended, sc), results_frame(rows, run_on, sc)
    assert (a["final.label"] == b["final.label"]).all()
    assert (a["sim.end_time_s"] <= b["sim.end_time_s"]).all()
    e = a[early]           # ended at rest: later than the last move by the status window
    assert (e["sim.end_time_s"] > e["rest.time_s"] + red.REST_WINDOW_S).all()
    assert (e["status"] == "ok").all()


#: two bodies lying on their backs (they rest within a second) and two tipped standing bodies
#: (they fall and are still moving at the end): MJX on the CPU, chunks of 2
LIE_AND_FALL = {
    "name": "rest", "plan": "grid", "n_samples": 4, "chunk_size": 2, "backend": "mjx",
    "simulation": {"duration_s": 2.5},
    "space": {"pitch_deg": {"values": [-90.0, -88.0, 6.0, 9.0]}},
}


@pytest.fixture(scope="module")
def lie_and_fall():
    cfg = load_config(LIE_AND_FALL)
    eng = Engine.of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    n = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    return eng, rows, n, n * cfg.simulation.dt_s


def test_mjx_rest_end_equals_running_on(lie_and_fall):
    eng, rows, n, dur = lie_and_fall
    sc = eng.scenario
    from fallsweep.physics import batch
    inputs = sc.inputs(rows)
    mx = eng.device_model()
    ended = {k: np.asarray(v) for k, v in
             batch.rollouts(sc.static, mx, inputs, n, sc.head, sc.torso).items()}
    run_on = {k: np.asarray(v) for k, v in
              batch.rollouts(sc.static._replace(rest_end=False), mx, inputs, n, sc.head,
                             sc.torso).items()}
    # with and without the end are two compiled programs: their float32 bits differ (the
    # reductions by about 1e-6 relative), so the falls still moving at the end part
    # chaotically; the falls that ended are compared (the lying bodies, not the falling ones)
    early = _compare(ended, run_on, dur, lanes=np.arange(2), rtol=1e-4)
    assert early[:2].all() and not early[2:].any()


def test_a_lane_refilled_after_a_rest_end_gives_the_fall_alone(lie_and_fall):
    """Two lanes, the lying bodies' chunk first: their lanes end at rest and take the tipped
    bodies' falls (lane refill); every row is bit for bit the row of its chunk in one call."""
    eng, rows, n, dur = lie_and_fall
    alone = pd.concat([eng.run_chunk(chunk_rows(rows, i, 2), 2, n) for i in (0, 1)],
                      ignore_index=True)
    assert (alone["sim.end_time_s"].iloc[:2] < dur - 1e-6).all()
    queue = [(0, chunk_rows(rows, 0, 2)), (1, chunk_rows(rows, 1, 2))]
    got = {i: eng.fetch(r, res) for i, r, res in
           eng.refill(lambda: queue.pop(0) if queue else None, 2, n)}
    pd.testing.assert_frame_equal(pd.concat([got[0], got[1]], ignore_index=True), alone,
                                  check_exact=True)
