"""From scored falls to the answer (fallsweep.inverse.posterior): ranking without flagged
falls, the ABC acceptance rule, weighted quantiles, and credible intervals over the rows where
a parameter acts (the mode rules)."""

import math

import numpy as np
import pandas as pd
import pytest

from fallsweep.inverse.posterior import (FLAGGED_STATUS, MIN_ACCEPTED, abc_posterior,
                                         credible_intervals, rank_candidates, usable_rows,
                                         weighted_quantiles)


def test_rank_candidates_drops_flagged_and_undefined():
    table = pd.DataFrame({"sample_id": np.arange(7),
                          "status": ["unstable", "penetration", "ok", "not_at_rest", "ok", "ok",
                                     "airborne"],
                          "disc.total": [0.0, 0.1, 3.0, 1.0, np.nan, 2.0, 0.05]})
    ranked = rank_candidates(table, top_k=10)
    assert ranked["sample_id"].tolist() == [3, 5, 2]
    assert ranked["search.rank"].tolist() == [1, 2, 3]
    post, eps = abc_posterior(table, accept_fraction=0.5)
    assert set(post["sample_id"]) <= {2, 3, 5}
    assert post["search.weight"].sum() == pytest.approx(1.0)
    assert usable_rows(table).tolist() == [False, False, True, True, False, True, False]
    assert set(FLAGGED_STATUS) == {"unstable", "penetration", "airborne"}


def scored(n=50, seed=0):
    rng = np.random.default_rng(seed)
    return pd.DataFrame({"sample_id": np.arange(n), "status": "ok",
                         "disc.total": rng.permutation(n).astype(float)})


def test_abc_rule_quantile_threshold_and_weights():
    t = scored(50)
    post, eps = abc_posterior(t, accept_fraction=0.2)
    assert len(post) == max(MIN_ACCEPTED, math.ceil(0.2 * 50)) and eps == 9.0
    assert post["disc.total"].is_monotonic_increasing
    np.testing.assert_allclose(post["search.weight"], 1.0 / len(post))
    post, eps = abc_posterior(t, accept_threshold=2.5)
    assert eps == 2.5 and post["disc.total"].tolist() == [0.0, 1.0, 2.0]
    # importance weights are normalised over the accepted falls
    lw = np.log(np.where(t["disc.total"] < 5, 2.0, 1.0))
    post, _ = abc_posterior(t, lw, accept_fraction=0.2)
    w = post.set_index("disc.total")["search.weight"]
    assert w[0.0] == pytest.approx(2 * w[9.0]) and w.sum() == pytest.approx(1.0)
    # nothing usable: an empty posterior
    post, eps = abc_posterior(t.assign(status="unstable"))
    assert len(post) == 0 and math.isnan(eps)


def test_weighted_quantiles():
    x = np.arange(1.0, 6.0)
    assert weighted_quantiles(x, np.ones(5), [0.5]) == [3.0]
    # midpoint rule: two equal weights put the median halfway, the tails at the ends
    assert weighted_quantiles(np.array([10.0, 0.0]), np.ones(2), [0.05, 0.5, 0.95]) == \
        [0.0, 5.0, 10.0]
    # a heavier value pulls the median toward it
    assert weighted_quantiles(np.array([0.0, 10.0]), np.array([3.0, 1.0]), [0.5])[0] < 5.0


def test_credible_intervals_use_only_the_rows_where_a_parameter_acts():
    post = pd.DataFrame({"param.mode": ["push"] * 4 + ["walk_off"] * 6,
                         "param.push_force_N": [200.0, 300.0, 400.0, 500.0] + [0.0] * 6,
                         "param.push_azimuth_deg": [10.0] * 4 + [0.0] * 6,
                         "param.vx_mps": [0.0] * 4 + [0.5, 0.6, 0.7, 0.8, 0.9, 1.0],
                         "search.weight": np.full(10, 0.1)})
    iv = credible_intervals(post, ["push_force_N", "push_azimuth_deg", "vx_mps"],
                            ["push", "walk_off"], {"push_force_N": (100.0, 600.0)})
    iv = iv.set_index(["parameter", "given_mode"])
    f = iv.loc[("push_force_N", "any")]
    assert f["n"] == 4 and f["mean"] == pytest.approx(350.0) and f["mass"] == pytest.approx(0.4)
    assert (f["prior_lo"], f["prior_hi"]) == (100.0, 600.0)
    assert iv.loc[("push_force_N", "walk_off"), "n"] == 0       # switched off there: no data
    assert iv.loc[("push_azimuth_deg", "any"), "mean"] == pytest.approx(10.0)
    v = iv.loc[("vx_mps", "any")]
    assert v["n"] == 6 and v["mean"] == pytest.approx(0.75)
    assert iv.loc[("vx_mps", "push"), "n"] == 0


def test_likelihood_rule_tempers_only_to_reach_the_effective_sample_size():
    from fallsweep.inverse.posterior import effective_size, likelihood_posterior
    n = 200
    t = pd.DataFrame({"sample_id": np.arange(n), "status": "ok",
                      "disc.total": np.linspace(0.0, 400.0, n)})
    t.loc[0, "status"] = "unstable"                              # flagged: never weighted
    post, info = likelihood_posterior(t, ess_target=10)
    assert 0 not in set(post["sample_id"]) and np.isinf(info["log_omega"][0])
    # D spaced 2.01 apart: at tau = 1 the weights fall by e each step (ESS about 2), so tau
    # rises until the ESS is 10 (10 % of 199 usable falls caps it at 19.9)
    assert info["tau"] > 1 and info["ess"] == pytest.approx(10, rel=0.01)
    w = post.set_index("sample_id")["search.weight"]
    d = t.set_index("sample_id")["disc.total"]
    assert w[2] / w[1] == pytest.approx(math.exp(-(d[2] - d[1]) / (2 * info["tau"])))
    assert effective_size(np.log(post["search.weight"])) == pytest.approx(info["ess"], rel=1e-6)
    # a flat enough likelihood keeps tau = 1
    flat = t.assign(**{"disc.total": np.linspace(0.0, 2.0, n)})
    _, info = likelihood_posterior(flat, ess_target=10)
    assert info["tau"] == 1.0 and info["ess"] >= 10


def test_null_quantile_is_the_measurement_models():
    from fallsweep.inverse.observation import Observation
    from fallsweep.inverse.posterior import null_quantile
    two = Observation(positions={"head": {"x_m": 1.0, "y_m": 0.0, "sd_m": 0.1}})
    # chi-square with 2 degrees of freedom: P(D > d) = exp(-d / 2)
    assert null_quantile(two, 0.999) == pytest.approx(-2 * math.log(1e-3), rel=0.03)
    assert null_quantile(two, 0.5) == pytest.approx(-2 * math.log(0.5), rel=0.02)
