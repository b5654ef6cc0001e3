"""Shared fixtures: models are built once per session and the compiled rollout is reused
(every MJX test simulates TEST_DURATION_S sampled every TEST_EVERY steps, one compile)."""

import os

os.environ.setdefault("FALLSWEEP_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".cache", "jax"))
# The suite keeps the earlier cache rule (programs compiled in under 1 s are not written): a
# clean-clone run took 21 min 19 s of tests with it and 23 min 57 s with the package's new
# default of 0 (same VM, 2026-12-17), although subsets ran faster with 0.  Users keep 0.
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fallsweep import Environment, Subject, build_model  # noqa: E402

TEST_DURATION_S = 1.5
TEST_EVERY = 10
#: the largest step of the shared models: the earlier 2^-11 s default, so that the engine
#: comparisons on fixed steps of model.dt (C against MJX, float32 against float64) keep
#: comparing on a step that resolves the contacts; the package's default is 2^-8 s (T13),
#: a largest step for the adaptive scheme only
TEST_DT = 2.0 ** -11


@pytest.fixture(scope="session")
def hybrid3():
    return Subject(1.753, 78.2, "male")


@pytest.fixture(scope="session")
def floor_model(hybrid3):
    return build_model(hybrid3, Environment(), dt=TEST_DT)


@pytest.fixture(scope="session")
def platform_model(hybrid3):
    return build_model(hybrid3, Environment(platform_height_m=1.5, platform_edge_x_m=0.25),
                       dt=TEST_DT)


def lying_supine_qpos(model, height_m=None):
    """Body rotated -90 deg about y (face up), root raised so the deepest torso ellipsoid just
    touches (the upper torso's chest depth, A11c)."""
    q = model.standing_qpos()
    ang = -np.pi / 2
    q[3:7] = [np.cos(ang / 2), 0.0, np.sin(ang / 2), 0.0]
    q[0] = 0.0
    torso = ["lower_torso", "central_torso", "upper_torso"]
    q[2] = model.table.loc[torso, "semi_x_m"].max() if height_m is None else height_m
    return q
