"""From scored falls to the answer: the ranking, the ABC posterior and its credible intervals.

Pure functions of a scored table (the results table with the discrepancy's ``disc.*`` columns,
fallsweep.inverse.discrepancy, and the importance weights of fallsweep.inverse.proposal).

Posterior (the rule)
--------------------
ABC rejection (Pritchard et al. 1999; threshold as a quantile of the simulated distances,
Beaumont et al. 2002): of all simulated falls that are not flagged (FLAGGED_STATUS, status
unstable or penetration, are dropped and counted), accept those with ``disc.total <= eps``,
where ``eps`` is the discrepancy of the ``ceil(accept_fraction * n)``-th best of the n
unflagged falls (``accept_fraction`` = 0.2 by default; at least MIN_ACCEPTED falls; ties
included), or ``accept_threshold`` when given (e.g. a chi-square quantile of
``Observation.n_continuous`` degrees of freedom).  Every accepted fall is weighted by
prior / proposal density with the deterministic-mixture (balance heuristic) denominator over
all rounds, as in AMIS (Cornuet et al. 2012)::

    w_i = prior(theta_i) / sum_r (n_r / N) q_r(theta_i)

with ``q_r`` the proposal of round r (the prior for round 1 and for random/sobol, so their
weights are all 1) and the densities taken over the parameters that act in row i (the mode
rules, fallsweep.space.modes).  Since round 1 samples the prior, w_i <= N / n_1.  The result
reports the weighted mean, sd and 5 %, 50 %, 95 % quantiles of every swept numeric parameter
(over all accepted falls where it acts, and per mode), the posterior probability of each mode
(weight share), and the effective sample size (sum w)^2 / sum w^2.  The ABC posterior is the
prior restricted to the falls within ``eps`` of the observation: it widens with a larger
``accept_fraction``, and its intervals express the ambiguity the evidence leaves, not the
model's own error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from fallsweep.physics.status import FLAGGED_STATUS
from fallsweep.space import active_mask

__all__ = ["rank_candidates", "abc_posterior", "credible_intervals", "weighted_quantiles",
           "usable_rows", "FLAGGED_STATUS", "MIN_ACCEPTED", "QUANTILES"]

#: fewest accepted falls of the quantile rule
MIN_ACCEPTED = 10
#: quantiles of the credible intervals (columns q05, q50, q95)
QUANTILES = (0.05, 0.5, 0.95)


def usable_rows(table: pd.DataFrame) -> np.ndarray:
    """(n,) bool: the rows that may match (not flagged, finite ``disc.total``)."""
    return (~table["status"].isin(FLAGGED_STATUS).to_numpy()
            & np.isfinite(table["disc.total"].to_numpy(float)))


def rank_candidates(table: pd.DataFrame, top_k: int = 10) -> pd.DataFrame:
    """The ``top_k`` falls of smallest ``disc.total``, flagged falls (FLAGGED_STATUS) and
    non-finite discrepancies excluded, with ``search.rank`` 1..k (ties by sample_id)."""
    ok = table[usable_rows(table)]
    ranked = ok.sort_values(["disc.total", "sample_id"], kind="stable").head(int(top_k)).copy()
    ranked.insert(0, "search.rank", np.arange(1, len(ranked) + 1))
    return ranked.reset_index(drop=True)


def abc_posterior(table: pd.DataFrame, log_weights=None, *, accept_fraction: float = 0.2,
                  accept_threshold: float | None = None) -> tuple[pd.DataFrame, float]:
    """(accepted falls with normalised ``search.weight``, eps): the ABC rule of the module
    docstring over the unflagged rows of ``table``."""
    ok = usable_rows(table)
    d = table["disc.total"].to_numpy(float)
    n_ok = int(ok.sum())
    if n_ok == 0:
        return table.iloc[:0].assign(**{"search.weight": []}), float("nan")
    if accept_threshold is not None:
        eps = float(accept_threshold)
    else:
        n_acc = max(min(n_ok, MIN_ACCEPTED), math.ceil(accept_fraction * n_ok))
        eps = float(np.sort(d[ok])[n_acc - 1])
    acc = ok & (d <= eps)
    lw = np.zeros(len(table)) if log_weights is None else np.asarray(log_weights, float)
    post = table[acc].copy()
    w = np.exp(lw[acc] - lw[acc].max()) if acc.any() else np.zeros(0)
    post["search.weight"] = w / w.sum() if w.size else w
    post = post.sort_values(["disc.total", "sample_id"], kind="stable").reset_index(drop=True)
    return post, eps


def weighted_quantiles(x: np.ndarray, w: np.ndarray, qs) -> list[float]:
    """Quantiles ``qs`` of ``x`` under weights ``w`` (midpoint rule of the weighted CDF)."""
    order = np.argsort(x, kind="stable")
    x, w = x[order], w[order]
    cdf = (np.cumsum(w) - 0.5 * w) / w.sum()
    return [float(np.interp(q, cdf, x)) for q in qs]


def summary(x: np.ndarray, w: np.ndarray) -> dict:
    if len(x) == 0 or w.sum() <= 0:
        return {"mean": np.nan, "sd": np.nan, **{f"q{int(q * 100):02d}": np.nan for q in QUANTILES},
                "n": 0, "ess": 0.0}
    wn = w / w.sum()
    mean = float(np.sum(wn * x))
    sd = float(np.sqrt(np.sum(wn * (x - mean) ** 2)))
    qs = weighted_quantiles(x, wn, QUANTILES)
    return {"mean": mean, "sd": sd, **{f"q{int(q * 100):02d}": v for q, v in zip(QUANTILES, qs)},
            "n": int(len(x)), "ess": float(w.sum() ** 2 / np.sum(w ** 2))}


def credible_intervals(posterior: pd.DataFrame, names, modes=None,
                       prior_ranges: Mapping | None = None) -> pd.DataFrame:
    """Weighted mean, sd and 5/50/95 % quantiles of each numeric parameter over the accepted
    falls where it acts (``given_mode`` "any"), and per mode in ``modes``.  ``mass`` is the
    posterior weight of the rows summarised."""
    rows = []
    w_all = posterior["search.weight"].to_numpy(float)
    mode_col = posterior["param.mode"].to_numpy() if "param.mode" in posterior.columns else None
    for name in names:
        x_all = posterior[f"param.{name}"].to_numpy(float)
        act = np.ones(len(posterior), bool) if mode_col is None else active_mask(mode_col, name)
        conds = [("any", act)]
        for m in (modes or ()):
            conds.append((m, act & (mode_col.astype(str) == m)))
        for given, sel in conds:
            lo, hi = (prior_ranges or {}).get(name, (np.nan, np.nan))
            rows.append({"parameter": name, "given_mode": given,
                         **summary(x_all[sel], w_all[sel]),
                         "mass": float(w_all[sel].sum()), "prior_lo": lo, "prior_hi": hi})
    cols = ["parameter", "given_mode", "mean", "sd", "q05", "q50", "q95", "n", "ess", "mass",
            "prior_lo", "prior_hi"]
    return pd.DataFrame(rows, columns=cols)
