"""Where the inverse search draws its falls (fallsweep.inverse.proposal): the prior's
marginals and densities, round sizes, the CEM refit over the rows where a parameter acts, the
importance weights, and the grid that fits the budget."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from fallsweep.errors import InputError
from fallsweep.inverse.proposal import (MIN_LEVEL_PROBABILITY, MIN_SD_FRACTION, SMOOTHING,
                                        Marginal, Proposal, grid_specs, log_weights,
                                        prior_state, refit, round_sizes)
from fallsweep.space import validate_space

PRIOR = validate_space({"mode": {"values": ["walk_off", "push"]},
                        "vx_mps": {"range": [0.0, 1.4]},
                        "push_force_N": {"range": [100.0, 600.0]},
                        "push_azimuth_deg": {"dist": "truncnormal", "mean": 0.0, "sd": 10.0,
                                             "range": [-30.0, 30.0]},
                        "pitch_deg": {"grid": [0.0, 10.0, 3]},
                        "push_t0_s": 0.05})
MARGINALS = [Marginal.of(k, v, "seed") for k, v in PRIOR.items() if "value" not in v]


def by_name(name):
    return next(m for m in MARGINALS if m.name == name)


def test_marginals_of_each_spec_kind():
    assert [m.name for m in MARGINALS] == ["mode", "vx_mps", "push_force_N", "push_azimuth_deg",
                                           "pitch_deg"]
    mode, vx, az, pitch = by_name("mode"), by_name("vx_mps"), by_name("push_azimuth_deg"), \
        by_name("pitch_deg")
    assert mode.kind == "discrete" and mode.categorical and mode.levels == ("walk_off", "push")
    assert pitch.kind == "discrete" and pitch.levels == (0.0, 5.0, 10.0)
    assert (vx.kind, vx.lo, vx.hi) == ("continuous", 0.0, 1.4)
    assert mode.level_index(["push", "jump"]).tolist() == [1, -1]
    np.testing.assert_allclose(vx.prior_logpdf([0.7, 2.0]), [-math.log(1.4), -np.inf])
    np.testing.assert_allclose(pitch.prior_logpdf([5.0, 4.0]), [-math.log(3), -np.inf])
    tn = stats.truncnorm(-3, 3, loc=0, scale=10)
    np.testing.assert_allclose(az.prior_logpdf([5.0]), tn.logpdf([5.0]))
    assert az.prior_moments() == pytest.approx((0.0, tn.std()))
    assert vx.prior_moments() == pytest.approx((0.7, 1.4 / math.sqrt(12)))


def test_round_sizes_are_whole_batches():
    assert round_sizes(96, 32, 4) == [32, 32, 32]             # never more rounds than batches
    assert round_sizes(256, 32, 4) == [64, 64, 64, 64]
    sizes = round_sizes(100, 32, 2)
    assert sizes == [64, 36] and sum(sizes) == 100          # the last batch partial
    assert round_sizes(10, 32, 4) == [10]


def elites_frame():
    """Elites of both modes: the push force is off (0 N, azimuth 0) in the walk-offs."""
    return pd.DataFrame({
        "param.mode": ["push"] * 4 + ["walk_off"] * 6,
        "param.vx_mps": [0.0] * 4 + [1.0, 1.1, 1.2, 1.0, 1.1, 1.2],
        "param.push_force_N": [400.0, 420.0, 380.0, 400.0] + [0.0] * 6,
        "param.push_azimuth_deg": [5.0, 6.0, 4.0, 5.0] + [0.0] * 6,
        "param.pitch_deg": [5.0] * 10})


def test_refit_uses_only_the_rows_where_a_parameter_acts():
    gauss, probs = prior_state(MARGINALS)
    q = refit(MARGINALS, gauss, probs, elites_frame())
    assert q.kind == "gauss"
    mu, sd = q.gauss["push_force_N"]
    assert mu == pytest.approx(SMOOTHING * 400.0 + (1 - SMOOTHING) * 350.0)   # zeros ignored
    assert q.gauss["push_azimuth_deg"][0] == pytest.approx(SMOOTHING * 5.0)
    assert q.gauss["vx_mps"][0] == pytest.approx(SMOOTHING * 1.1 + (1 - SMOOTHING) * 0.7)
    assert q.gauss["vx_mps"][1] >= MIN_SD_FRACTION * 1.4
    p_mode = q.probs["mode"]
    assert p_mode.sum() == pytest.approx(1.0) and p_mode[0] > p_mode[1]       # 6 walk-offs
    assert q.probs["pitch_deg"].min() >= MIN_LEVEL_PROBABILITY / 1.5
    # the refit proposal samples inside the prior's support
    draws = q.sample(500, np.random.default_rng(0))
    assert draws["push_force_N"].min() >= 100 and draws["push_force_N"].max() <= 600
    assert set(draws["mode"]) <= {"walk_off", "push"} and set(draws["pitch_deg"]) <= {0, 5, 10}
    assert set(q.state()) == {"kind", "gauss", "probs"}


def table_of(cols: dict) -> pd.DataFrame:
    return pd.DataFrame({f"param.{k}": v for k, v in cols.items()})


def test_log_weights_are_zero_under_the_prior_and_bounded_under_a_mixture():
    rng = np.random.default_rng(1)
    prior = Proposal(MARGINALS, "prior")
    prior_draws = {"mode": rng.choice(["walk_off", "push"], 64),
                           "vx_mps": rng.uniform(0, 1.4, 64),
                           "push_force_N": rng.uniform(100, 600, 64),
                           "push_azimuth_deg": rng.uniform(-30, 30, 64),
                           "pitch_deg": rng.choice([0.0, 5.0, 10.0], 64)}
    t = table_of(prior_draws)
    np.testing.assert_allclose(log_weights(t, MARGINALS, [prior], [64]), 0.0, atol=1e-12)
    gauss, probs = prior_state(MARGINALS)
    q = refit(MARGINALS, gauss, probs, elites_frame())
    draws = q.sample(64, rng)
    t2 = pd.concat([t, table_of(draws)], ignore_index=True)
    lw = log_weights(t2, MARGINALS, [prior, q], [64, 64])
    assert np.isfinite(lw).all() and (np.exp(lw) <= 128 / 64 + 1e-9).all()
    # a parameter switched off in a row does not enter its weight: changing it changes nothing
    walk = t2["param.mode"].to_numpy() == "walk_off"
    t3 = t2.copy()
    t3.loc[walk, "param.push_force_N"] = 0.0                  # off: outside the prior's range
    np.testing.assert_allclose(log_weights(t3, MARGINALS, [prior, q], [64, 64]), lw)


def test_grid_fits_the_budget_in_distinct_falls():
    specs = {k: dict(v) for k, v in PRIOR.items()}
    rows, ranges = grid_specs(specs, MARGINALS, 200, "seed")
    distinct = len(rows.drop(columns="sample_id").drop_duplicates())
    assert distinct <= 200 < len(rows)                         # walk-offs share their push
    assert ranges["push_azimuth_deg"] == (-30.0, 30.0) and ranges["vx_mps"] == (0.0, 1.4)
    with pytest.raises(InputError, match=r"^budget: 8 falls cannot hold a grid"):
        grid_specs(specs, MARGINALS, 8, "seed")
