"""Inverse search: which initial conditions of the prior reproduce what was found at the scene?

``inverse_search(observation, space, budget=N, method=...)`` simulates ``budget`` falls drawn
from the prior (the sweep config's ``space`` table), scores each against the observation
(fallsweep.inverse.discrepancy), and returns the ranked matches, an approximate posterior with
credible intervals, and the posterior probability of each fall mode.

Methods
-------
* ``"random"`` / ``"sobol"``: ``budget`` falls of the prior (fallsweep.space.sample, plans
  random and sobol); the proposal is the prior.
* ``"grid"``: a full-factorial grid of at most ``budget`` falls: every ``values``/``grid``
  spec at its levels, every distribution on ``n`` evenly spaced levels over its range (mean
  +- 3 sd for a normal), ``n`` the largest that keeps the grid's distinct falls within the
  budget; the proposal is taken as uniform over those ranges.  Grid points that differ only in
  a parameter their mode switches off are one fall, simulated once: ``all`` lists every grid
  point, the record's ``n_simulated`` the falls simulated.
* ``"cem"`` (default): the cross-entropy method (Rubinstein 1999) in a few rounds of whole
  batches.  Round 1 samples the prior (sobol).  After every round the elites, the best
  ``elite_fraction`` of all unflagged falls simulated so far, refit the proposal: for each
  continuous parameter a Gaussian truncated to the prior's range, mean and sd of the elites
  in which the parameter acts (see the mode semantics), smoothed with the previous proposal
  (weight SMOOTHING on the new fit) and kept at least MIN_SD_FRACTION of the range wide; for
  each categorical or discrete parameter the elites' level frequencies, smoothed the same way
  and floored at MIN_LEVEL_PROBABILITY so that no level (no mode) is ever ruled out by the
  proposal alone.  Every round reuses the one compiled batched rollout: all falls are
  simulated in batches of one fixed size with one ``n_steps``.

Mode semantics
--------------
The space format has no conditional parameters.  A ``mode`` categorical parameter is sampled
like any other, together with every other parameter, and :func:`apply_mode_semantics` (called
by :func:`evaluate`) switches off, by setting them to 0, the parameters that the mode excludes
(MODE_INACTIVE):

* ``walk_off``: walks off the edge: no push (``push_force_N`` = 0) and no vertical launch
  (``vz_mps`` = 0);
* ``push``: stands still and is pushed: no own velocity (``vx_mps``, ``vy_mps``, ``vz_mps``
  = 0);
* ``jump``: launches itself: no push (``push_force_N`` = 0).

Any other mode label switches nothing off.  The ``param.*`` columns of every table hold the
values actually simulated (after the mapping).  A parameter switched off in a row carries no
information about it, so the proposal fits, the importance weights and the credible
intervals of that parameter use only the rows where it acts.

Posterior (the rule)
--------------------
ABC rejection (Pritchard et al. 1999; threshold as a quantile of the simulated distances,
Beaumont et al. 2002): of all simulated falls that are not flagged (status unstable or
penetration are dropped and counted), accept those with ``disc.total <= eps``, where ``eps``
is the discrepancy of the ``ceil(accept_fraction * n)``-th best of the n unflagged falls
(``accept_fraction`` = 0.2 by default; at least MIN_ACCEPTED falls; ties included), or
``accept_threshold`` when given (e.g. a chi-square quantile of ``Observation.n_continuous``
degrees of freedom).  Every accepted fall is weighted by
prior / proposal density with the deterministic-mixture (balance heuristic) denominator over
all rounds, as in AMIS (Cornuet et al. 2012)::

    w_i = prior(theta_i) / sum_r (n_r / N) q_r(theta_i)

with ``q_r`` the proposal of round r (the prior for round 1 and for random/sobol, so their
weights are all 1) and the densities taken over the parameters that act in row i.  Since
round 1 samples the prior, w_i <= N / n_1.  The result reports the weighted mean, sd and 5 %,
50 %, 95 % quantiles of every swept numeric parameter (over all accepted falls where it acts,
and per mode), the posterior probability of each mode (weight share), and the effective
sample size (sum w)^2 / sum w^2.  The ABC posterior is the prior restricted to the falls
within ``eps`` of the observation: it widens with a larger ``accept_fraction``, and its
intervals express the ambiguity the evidence leaves, not the model's own error.

Nothing here runs inside a trace; the physics is fallsweep.physics.batch.rollouts.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import math
import sys
import time
import tomllib
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fallsweep import results as results_io
from fallsweep import space as space_mod
from fallsweep.config import ConfigError, SweepConfig, load_config, parameter, spec_kind
from fallsweep.inverse.discrepancy import discrepancy
from fallsweep.inverse.observation import Observation

__all__ = ["inverse_search", "InverseResult", "evaluate", "apply_mode_semantics",
           "active_mask", "rank_candidates", "abc_posterior", "credible_intervals",
           "load_case", "check_options", "Case", "METHODS", "MODE_INACTIVE", "FLAGGED_STATUS"]

METHODS = ("cem", "sobol", "random", "grid")
#: statuses that never count as a match (fallsweep.physics.reductions.STATUS)
FLAGGED_STATUS = ("unstable", "penetration")
#: mode label -> parameters it switches off (set to 0); see the module docstring
MODE_INACTIVE: dict[str, tuple[str, ...]] = {
    "walk_off": ("push_force_N", "vz_mps"),
    "push": ("vx_mps", "vy_mps", "vz_mps"),
    "jump": ("push_force_N",),
}
#: falls per batched call on a CPU when the config's chunk_size is "auto"
CPU_BATCH = 32
MAX_ROUNDS = 4
SMOOTHING = 0.7
MIN_SD_FRACTION = 0.05
MIN_LEVEL_PROBABILITY = 0.05
MIN_ELITES = 5
MIN_ACCEPTED = 10
QUANTILES = (0.05, 0.5, 0.95)


# --------------------------------------------------------------------------------------------
# Mode semantics and evaluation
# --------------------------------------------------------------------------------------------

def apply_mode_semantics(params: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``params`` (one row per fall, parameter names as columns) in which the
    parameters each row's ``mode`` switches off (MODE_INACTIVE) are 0."""
    out = params.copy()
    if "mode" not in out.columns:
        return out
    mode = out["mode"].astype(str).to_numpy()
    for label, names in MODE_INACTIVE.items():
        rows = mode == label
        if rows.any():
            for name in names:
                if name in out.columns:
                    out.loc[rows, name] = 0.0
    return out


def active_mask(modes, name: str) -> np.ndarray:
    """(n,) bool: the rows (given by their mode labels) in which parameter ``name`` acts."""
    modes = np.asarray(modes, dtype=object).astype(str)
    off = [m for m, names in MODE_INACTIVE.items() if name in names]
    return ~np.isin(modes, off)


_MX: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _device_model(scenario):
    mx = _MX.get(scenario)
    if mx is None:
        from mujoco import mjx

        mx = _MX[scenario] = mjx.put_model(scenario.model.mj_model)
    return mx


def evaluate(scenario, params: pd.DataFrame, n_steps: int, batch: int) -> pd.DataFrame:
    """Simulate the falls of ``params`` (one row each, parameter names as columns, optional
    ``sample_id``) and return their rows of the results table (fallsweep.sweep.results_frame),
    in order.

    The mode semantics are applied first.  Rows are simulated in batches of exactly ``batch``
    falls (the last one padded by repeating its last row, the padding dropped), so one
    compiled program (per scenario static, ``n_steps`` and ``batch``) serves every call."""
    from fallsweep.physics.batch import rollouts
    from fallsweep.sweep import results_frame

    rows = apply_mode_semantics(params).reset_index(drop=True)
    if "sample_id" not in rows.columns:
        rows.insert(0, "sample_id", np.arange(len(rows), dtype=np.int64))
    if batch < 1:
        raise ValueError(f"batch_size: expected an integer >= 1, got {batch!r}")
    mx = _device_model(scenario)
    frames = []
    for start in range(0, len(rows), batch):
        part = rows.iloc[start:start + batch].reset_index(drop=True)
        pad = batch - len(part)
        full = pd.concat([part] + [part.iloc[[-1]]] * pad, ignore_index=True) if pad else part
        if getattr(scenario, "backend", "mjx") == "native":
            from fallsweep.physics.native import rollouts_native
            res = rollouts_native(scenario.static, scenario.model, scenario.inputs(full),
                                  int(n_steps), scenario.head, scenario.torso)
        else:
            res = rollouts(scenario.static, mx, scenario.inputs(full), int(n_steps),
                           scenario.head, scenario.torso)
        res = {k: np.asarray(v)[: len(part)] for k, v in res.items()}
        frames.append(results_frame(part, res, scenario))
    return pd.concat(frames, ignore_index=True)


_SCENARIOS: dict[str, Any] = {}


def _scenario(cfg: SweepConfig):
    """Scenario of the config, built once per process for each scene (subject, environment,
    time step, ROM set, locked DoFs)."""
    import json

    from fallsweep.sweep import scenario_of

    d = cfg.to_dict()
    key = json.dumps({"subject": d["subject"], "environment": d["environment"],
                      "dt": d["simulation"]["dt_s"], "rom": d["simulation"]["rom_set"],
                      "locked": d["simulation"]["locked_dofs"], "backend": d["backend"],
                      "platform": d["space"].get("platform_height_m")}, sort_keys=True)
    if key not in _SCENARIOS:
        if len(_SCENARIOS) >= 4:
            _SCENARIOS.pop(next(iter(_SCENARIOS)))
        _SCENARIOS[key] = scenario_of(cfg)
    return _SCENARIOS[key]


# --------------------------------------------------------------------------------------------
# Prior and proposals
# --------------------------------------------------------------------------------------------

@dataclass
class _Marginal:
    """One swept parameter of the prior: continuous on [lo, hi] or discrete on ``levels``."""

    name: str
    spec: Mapping
    kind: str                       # "continuous" | "discrete"
    lo: float = 0.0
    hi: float = 0.0
    levels: tuple = ()
    categorical: bool = False

    @classmethod
    def of(cls, name: str, spec: Mapping, rom_set: str) -> "_Marginal":
        p = parameter(name, rom_set)
        k = spec_kind(spec)
        if k == "values":
            return cls(name, spec, "discrete", levels=tuple(spec["values"]),
                       categorical=p.categorical)
        if k == "grid":
            lo, hi, n = spec["grid"]
            levels = tuple(float(x) for x in np.linspace(lo, hi, n))
            return cls(name, spec, "discrete", levels=levels)
        if k == "normal":
            return cls(name, spec, "continuous", lo=p.lo, hi=p.hi)
        lo, hi = spec["range"]
        return cls(name, spec, "continuous", lo=float(lo), hi=float(hi))

    def level_index(self, x) -> np.ndarray:
        """(n,) index of each value among the levels, -1 when it is none of them."""
        x = np.asarray(x, dtype=object if self.categorical else float)
        idx = np.full(len(x), -1)
        for i, lev in enumerate(self.levels):
            hit = (x == lev) if self.categorical else np.isclose(x.astype(float), lev)
            idx[(idx < 0) & hit] = i
        return idx

    def prior_logpdf(self, x) -> np.ndarray:
        if self.kind == "discrete":
            idx = self.level_index(x)
            return np.where(idx >= 0, -math.log(len(self.levels)), -np.inf)
        x = np.asarray(x, float)
        k = spec_kind(self.spec)
        if k == "uniform":
            inside = (x >= self.lo) & (x <= self.hi)
            return np.where(inside, -math.log(self.hi - self.lo), -np.inf)
        return _truncnorm_logpdf(x, self.spec["mean"], self.spec["sd"], self.lo, self.hi)

    def prior_moments(self) -> tuple[float, float]:
        k = spec_kind(self.spec)
        if k == "uniform":
            return 0.5 * (self.lo + self.hi), (self.hi - self.lo) / math.sqrt(12.0)
        from scipy import stats

        m, sd = self.spec["mean"], self.spec["sd"]
        d = stats.truncnorm((self.lo - m) / sd, (self.hi - m) / sd, loc=m, scale=sd)
        return float(d.mean()), float(d.std())


def _truncnorm_logpdf(x, mean, sd, lo, hi) -> np.ndarray:
    from scipy import stats

    return stats.truncnorm((lo - mean) / sd, (hi - mean) / sd, loc=mean, scale=sd).logpdf(x)


class _Proposal:
    """Product proposal over the swept parameters.  ``gauss`` {name: (mean, sd)} truncated to
    the prior range; ``probs`` {name: level probabilities}; ``uniform`` (grid method) = flat
    over each continuous range; ``prior`` = the prior itself."""

    def __init__(self, marginals: list[_Marginal], kind: str = "prior", gauss=None, probs=None):
        self.marginals = marginals
        self.kind = kind
        self.gauss = dict(gauss or {})
        self.probs = dict(probs or {})

    def logpdf(self, m: _Marginal, x) -> np.ndarray:
        if self.kind == "prior":
            return m.prior_logpdf(x)
        if m.kind == "discrete":
            if self.kind == "uniform":
                return m.prior_logpdf(x)
            idx = m.level_index(x)
            p = np.asarray(self.probs[m.name])
            return np.where(idx >= 0, np.log(p[np.maximum(idx, 0)]), -np.inf)
        if self.kind == "uniform":
            lo, hi = self.gauss[m.name]
            x = np.asarray(x, float)
            return np.where((x >= lo) & (x <= hi), -math.log(hi - lo), -np.inf)
        mu, sd = self.gauss[m.name]
        return _truncnorm_logpdf(np.asarray(x, float), mu, sd, m.lo, m.hi)

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        from scipy import stats

        out = {}
        for m in self.marginals:
            if m.kind == "discrete":
                idx = rng.choice(len(m.levels), size=n, p=np.asarray(self.probs[m.name]))
                out[m.name] = np.asarray(m.levels, dtype=object if m.categorical else float)[idx]
            else:
                mu, sd = self.gauss[m.name]
                out[m.name] = stats.truncnorm((m.lo - mu) / sd, (m.hi - mu) / sd, loc=mu,
                                              scale=sd).rvs(size=n, random_state=rng)
        return out

    def state(self) -> dict:
        """JSON-able description (for the run record)."""
        return {"kind": self.kind,
                "gauss": {k: [float(a), float(b)] for k, (a, b) in self.gauss.items()},
                "probs": {k: [float(p) for p in v] for k, v in self.probs.items()}}


def _prior_state(marginals) -> tuple[dict, dict]:
    gauss = {m.name: m.prior_moments() for m in marginals if m.kind == "continuous"}
    probs = {m.name: np.full(len(m.levels), 1.0 / len(m.levels))
             for m in marginals if m.kind == "discrete"}
    return gauss, probs


def _refit(marginals, prev_gauss, prev_probs, elites: pd.DataFrame) -> _Proposal:
    modes = elites["param.mode"].to_numpy() if "param.mode" in elites.columns else None
    gauss, probs = {}, {}
    for m in marginals:
        x = elites[f"param.{m.name}"].to_numpy()
        if modes is not None:
            x = x[active_mask(modes, m.name)]
        if m.kind == "continuous":
            mu0, sd0 = prev_gauss[m.name]
            floor = MIN_SD_FRACTION * (m.hi - m.lo)
            if len(x) >= 2:
                mu = SMOOTHING * float(np.mean(x)) + (1 - SMOOTHING) * mu0
                sd = SMOOTHING * float(np.std(x)) + (1 - SMOOTHING) * sd0
            else:
                mu, sd = mu0, sd0
            gauss[m.name] = (min(max(mu, m.lo), m.hi), max(sd, floor))
        else:
            p0 = np.asarray(prev_probs[m.name], float)
            idx = m.level_index(x)
            idx = idx[idx >= 0]
            if len(idx):
                freq = np.bincount(idx, minlength=len(m.levels)) / len(idx)
                p = SMOOTHING * freq + (1 - SMOOTHING) * p0
            else:
                p = p0
            p = np.maximum(p, MIN_LEVEL_PROBABILITY)
            probs[m.name] = p / p.sum()
    return _Proposal(marginals, "gauss", gauss, probs)


def _log_weights(table: pd.DataFrame, marginals, proposals, round_sizes) -> np.ndarray:
    """log prior/q_mix of every row over its acting parameters (balance heuristic)."""
    n = len(table)
    modes = table["param.mode"].to_numpy() if "param.mode" in table.columns else None
    acts = {m.name: (np.ones(n, bool) if modes is None else active_mask(modes, m.name))
            for m in marginals}
    log_prior = np.zeros(n)
    for m in marginals:
        lp = m.prior_logpdf(table[f"param.{m.name}"].to_numpy())
        log_prior += np.where(acts[m.name], lp, 0.0)
    total = float(sum(round_sizes))
    comps = []
    for q, n_r in zip(proposals, round_sizes):
        lq = np.full(n, math.log(n_r / total))
        for m in marginals:
            lq += np.where(acts[m.name], q.logpdf(m, table[f"param.{m.name}"].to_numpy()), 0.0)
        comps.append(lq)
    from scipy.special import logsumexp

    return log_prior - logsumexp(np.stack(comps), axis=0)


def _round_sizes(budget: int, batch: int, rounds: int) -> list[int]:
    """Falls per round: whole batches, extra batches to the first rounds, the last batch of the
    last round partial when the budget is not a multiple of the batch."""
    n_batches = -(-budget // batch)
    rounds = max(1, min(rounds, n_batches))
    per = [n_batches // rounds + (1 if r < n_batches % rounds else 0) for r in range(rounds)]
    sizes = [p * batch for p in per]
    sizes[-1] -= n_batches * batch - budget
    return sizes


def _grid_specs(specs: Mapping, marginals, budget: int, rom_set: str) -> tuple[pd.DataFrame, dict]:
    """The densest full-factorial grid whose distinct falls (after the mode semantics) fit in
    ``budget``: ``values``/``grid`` specs at their levels, each distribution on n levels over
    its range (mean +- 3 sd for a normal), the same n for all.  Returns (rows, ranges)."""
    cont = [m for m in marginals if m.kind == "continuous"]
    ranges = {}
    for m in cont:
        if spec_kind(m.spec) == "normal":
            ranges[m.name] = (max(m.lo, m.spec["mean"] - 3 * m.spec["sd"]),
                              min(m.hi, m.spec["mean"] + 3 * m.spec["sd"]))
        else:
            ranges[m.name] = (m.lo, m.hi)

    def grid(n):
        g = {k: dict(v) for k, v in specs.items()}
        for m in cont:
            g[m.name] = {"grid": [*ranges[m.name], n]}
        rows = space_mod.sample(g, "grid", None, 0, rom_set)
        eff = apply_mode_semantics(rows).drop(columns="sample_id")
        return rows, int((~eff.duplicated()).sum())

    rows, distinct = grid(2)
    if distinct > budget:
        raise ValueError(f"budget: {budget} falls cannot hold a grid of the space (the "
                         f"smallest has {distinct} distinct falls: every discrete level and 2 "
                         f"levels per continuous parameter)")
    n = 2
    while cont and len(rows) < 64 * budget:
        bigger, d = grid(n + 1)
        if d > budget:
            break
        rows, n = bigger, n + 1
    return rows, ranges


# --------------------------------------------------------------------------------------------
# Ranking and posterior (pure functions of a scored table)
# --------------------------------------------------------------------------------------------

def _usable(table: pd.DataFrame) -> np.ndarray:
    return (~table["status"].isin(FLAGGED_STATUS).to_numpy()
            & np.isfinite(table["disc.total"].to_numpy(float)))


def rank_candidates(table: pd.DataFrame, top_k: int = 10) -> pd.DataFrame:
    """The ``top_k`` falls of smallest ``disc.total``, flagged falls (FLAGGED_STATUS) and
    non-finite discrepancies excluded, with ``search.rank`` 1..k (ties by sample_id)."""
    ok = table[_usable(table)]
    ranked = ok.sort_values(["disc.total", "sample_id"], kind="stable").head(int(top_k)).copy()
    ranked.insert(0, "search.rank", np.arange(1, len(ranked) + 1))
    return ranked.reset_index(drop=True)


def abc_posterior(table: pd.DataFrame, log_weights=None, *, accept_fraction: float = 0.2,
                  accept_threshold: float | None = None) -> tuple[pd.DataFrame, float]:
    """(accepted falls with normalised ``search.weight``, eps): the ABC rule of the module
    docstring over the unflagged rows of ``table``."""
    ok = _usable(table)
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


def _weighted_quantiles(x: np.ndarray, w: np.ndarray, qs) -> list[float]:
    order = np.argsort(x, kind="stable")
    x, w = x[order], w[order]
    cdf = (np.cumsum(w) - 0.5 * w) / w.sum()
    return [float(np.interp(q, cdf, x)) for q in qs]


def _summary(x: np.ndarray, w: np.ndarray) -> dict:
    if len(x) == 0 or w.sum() <= 0:
        return {"mean": np.nan, "sd": np.nan, **{f"q{int(q * 100):02d}": np.nan for q in QUANTILES},
                "n": 0, "ess": 0.0}
    wn = w / w.sum()
    mean = float(np.sum(wn * x))
    sd = float(np.sqrt(np.sum(wn * (x - mean) ** 2)))
    qs = _weighted_quantiles(x, wn, QUANTILES)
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
                         **_summary(x_all[sel], w_all[sel]),
                         "mass": float(w_all[sel].sum()), "prior_lo": lo, "prior_hi": hi})
    cols = ["parameter", "given_mode", "mean", "sd", "q05", "q50", "q95", "n", "ess", "mass",
            "prior_lo", "prior_hi"]
    return pd.DataFrame(rows, columns=cols)


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------

@dataclass
class InverseResult:
    """Outcome of :func:`inverse_search`.

    ranked: the ``top_k`` best unflagged falls (``search.rank``, ``disc.*``, ``resid.*``,
    ``param.*`` and the simulated values compared); posterior: the accepted falls with their
    ``search.weight``; intervals: per parameter (and mode) posterior summaries;
    mode_probabilities: {mode: posterior probability}; categorical_probabilities: the same
    for every categorical parameter; record: the run record; all: every simulated fall,
    scored, with ``search.round``, ``search.flagged``, ``search.accepted``,
    ``search.log_weight``."""

    ranked: pd.DataFrame
    posterior: pd.DataFrame
    intervals: pd.DataFrame
    mode_probabilities: dict
    record: dict
    all: pd.DataFrame
    categorical_probabilities: dict = field(default_factory=dict)

    @property
    def best(self) -> pd.Series:
        return self.ranked.iloc[0]

    def save(self, directory) -> Path:
        """Write all / ranked / posterior / intervals as Parquet (the record in each file's
        metadata) and ``inverse.json`` (record, mode probabilities, intervals, best matches),
        each file atomically.  Returns the folder."""
        d = Path(directory)
        meta = _jsonable(self.record)
        for name in ("all", "ranked", "posterior", "intervals"):
            results_io.write_table_atomic(getattr(self, name), d / f"{name}.parquet", meta)
        show = [c for c in self.ranked.columns
                if c in ("search.rank", "sample_id", "disc.total", "status")
                or c.startswith(("param.", "disc."))]
        summary = {"record": self.record, "mode_probabilities": self.mode_probabilities,
                   "categorical_probabilities": self.categorical_probabilities,
                   "intervals": self.intervals.to_dict("records"),
                   "ranked": self.ranked[show].to_dict("records")}
        results_io.write_json_atomic(_jsonable(summary), d / "inverse.json")
        return d


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return None if not math.isfinite(float(o)) else float(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


# --------------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------------

def _check_int(key, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{key}: expected an integer >= {lo}, got {v!r}")
    return int(v)


def _check_fraction(key, v, closed_top=True):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v and \
        (v <= 1 if closed_top else v < 1)
    if not ok:
        raise ValueError(f"{key}: expected a number in (0, 1{']' if closed_top else ')'}, "
                         f"got {v!r}")
    return float(v)


def _resolve(space, config) -> SweepConfig:
    if config is None:
        return space if isinstance(space, SweepConfig) else load_config(space)
    cfg = config if isinstance(config, SweepConfig) else load_config(config)
    if space is None:
        return cfg
    if not isinstance(space, Mapping):
        raise ValueError("space: with config given, space must be a space table "
                         "{parameter: spec} (or None)")
    raw = cfg.to_dict()
    raw["space"] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in space.items()}
    return load_config(raw)


def _observation(obs) -> Observation:
    if isinstance(obs, Observation):
        return obs
    if isinstance(obs, Mapping):
        return Observation.from_dict(obs)
    return Observation.from_file(obs)


def _default_batch(cfg: SweepConfig, falls: int) -> int:
    """The config's chunk_size; for "auto": CPU_BATCH on a CPU, else up to GPU_CHUNK_MAX; never
    more than ``falls``."""
    if isinstance(cfg.chunk_size, int):
        return cfg.chunk_size
    import jax

    from fallsweep.sweep import GPU_CHUNK_MAX

    cap = CPU_BATCH if jax.default_backend() == "cpu" else GPU_CHUNK_MAX
    return max(1, min(cap, falls))


def _simulate(sc, rows: pd.DataFrame, n_steps: int, batch: int) -> tuple[pd.DataFrame, int]:
    """evaluate() of the distinct falls of ``rows`` only (rows equal after the mode semantics,
    e.g. grid points that differ only in a parameter their mode switches off, are simulated
    once and copied); returns (results in the order of ``rows``, falls simulated)."""
    eff = apply_mode_semantics(rows).reset_index(drop=True)
    key = pd.util.hash_pandas_object(eff.drop(columns="sample_id"), index=False).to_numpy()
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if len(first) == len(rows):
        return evaluate(sc, rows.reset_index(drop=True), n_steps, batch), len(rows)
    first_sorted = np.sort(first)
    res = evaluate(sc, rows.iloc[first_sorted].reset_index(drop=True), n_steps, batch)
    where = {int(f): i for i, f in enumerate(first_sorted)}
    out = res.iloc[[where[int(first[j])] for j in inverse.ravel()]].reset_index(drop=True)
    out["sample_id"] = rows["sample_id"].to_numpy()
    return out, len(first)


def inverse_search(observation, space=None, *, budget: int, method: str = "cem", seed: int = 0,
                   top_k: int = 10, config=None, unknown_facing: bool = False,
                   batch_size: int | None = None, rounds: int | None = None,
                   elite_fraction: float = 0.2, accept_fraction: float = 0.2,
                   accept_threshold: float | None = None, progress: bool = False
                   ) -> InverseResult:
    """Search the prior for the falls that best reproduce ``observation``.

    observation: an Observation, its table (dict) or a file (fallsweep.inverse.observation).
    space: the prior: a SweepConfig, a config file, preset name or config dict whose ``space``
        table is the prior and whose subject/environment/simulation are the scene; or, when
        ``config`` is given, a bare space table {parameter: spec} that replaces the config's.
    budget: total number of simulated falls.  method: "cem", "sobol", "random" or "grid"
    (module docstring).  seed: seed of every sampling step.  top_k: rows of ``ranked``.
    unknown_facing: discrepancy invariant to left/right mirroring.  batch_size: falls per
    compiled call (default: the config's chunk_size, or CPU_BATCH on a CPU).  rounds: CEM rounds
    (default: min(MAX_ROUNDS, batches)).  elite_fraction: CEM elites.  accept_fraction /
    accept_threshold: the ABC rule.  progress: one line per round on stderr.
    Raises ValueError (one line naming the argument or field) on bad input."""
    t_start = time.perf_counter()
    obs = _observation(observation)
    cfg = _resolve(space, config)
    o = check_options(dict(budget=budget, method=method, seed=seed, top_k=top_k,
                           unknown_facing=unknown_facing, batch_size=batch_size, rounds=rounds,
                           elite_fraction=elite_fraction, accept_fraction=accept_fraction,
                           accept_threshold=accept_threshold))
    budget, seed, top_k = o["budget"], o["seed"], o["top_k"]
    elite_fraction, accept_fraction = o["elite_fraction"], o["accept_fraction"]
    rom = cfg.simulation.rom_set
    specs = {k: dict(v) for k, v in cfg.space.items()}
    marginals = [_Marginal.of(k, v, rom) for k, v in specs.items() if spec_kind(v) != "fixed"]
    if not marginals:
        raise ValueError("space: nothing is swept; the prior needs at least one parameter "
                         "with a range, distribution, values or grid")

    if method == "cem":
        n_rounds = MAX_ROUNDS if rounds is None else _check_int("rounds", rounds)
        batch = _check_int("batch_size", batch_size or _default_batch(cfg, budget))
        sizes = _round_sizes(budget, batch, n_rounds)
    else:
        batch = _check_int("batch_size", batch_size or _default_batch(cfg, budget))
        sizes = [budget]
    sc = _scenario(cfg)
    n_steps = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    edge_x = cfg.environment.platform_edge_x_m
    names = list(specs)
    categorical = {k for k in names if parameter(k, rom).categorical}

    def frame(cols: Mapping, n: int, offset: int) -> pd.DataFrame:
        out = {"sample_id": np.arange(offset, offset + n, dtype=np.int64)}
        for k in names:
            v = cols[k] if k in cols else [specs[k]["value"]] * n
            out[k] = np.asarray(v, dtype=object if k in categorical else float)
        return pd.DataFrame(out)

    tables, proposals, timing, simulated = [], [], [], []
    gauss, probs = _prior_state(marginals)
    proposal = _Proposal(marginals, "prior")
    grid_ranges = None
    if method == "grid":
        rows0, grid_ranges = _grid_specs(specs, marginals, budget, rom)
        sizes = [len(rows0)]
        proposal = _Proposal(marginals, "uniform", gauss=grid_ranges)
    offset = 0
    for r, n_r in enumerate(sizes):
        t0 = time.perf_counter()
        if method == "grid":
            rows = rows0
        elif r == 0:
            plan = "sobol" if method in ("cem", "sobol") else "random"
            rows = space_mod.sample(specs, plan, n_r, seed, rom)
        else:
            rows = frame(proposal.sample(n_r, np.random.default_rng([seed, r])), n_r, offset)
        rows = rows.assign(sample_id=np.arange(offset, offset + len(rows), dtype=np.int64))
        res, n_sim = _simulate(sc, rows, n_steps, batch)
        simulated.append(n_sim)
        scored = pd.concat([res, discrepancy(res, obs, unknown_facing=unknown_facing,
                                             datum_x_m=edge_x)], axis=1)
        scored.insert(1, "search.round", r)
        tables.append(scored)
        proposals.append(proposal)
        offset += len(rows)
        so_far = pd.concat(tables, ignore_index=True)
        usable = so_far[_usable(so_far)]
        dt = time.perf_counter() - t0
        timing.append(dt)
        if progress:
            best = usable["disc.total"].min() if len(usable) else float("nan")
            print(f"round {r + 1}/{len(sizes)}: {n_sim} falls in {dt:.1f} s, best "
                  f"D = {best:.3g}", file=sys.stderr)
        if method == "cem" and r < len(sizes) - 1:
            n_el = max(min(MIN_ELITES, len(usable)), math.ceil(elite_fraction * len(usable)))
            elites = usable.sort_values("disc.total", kind="stable").head(n_el)
            prev_g = gauss if proposal.kind == "prior" else proposal.gauss
            prev_p = probs if proposal.kind == "prior" else proposal.probs
            proposal = _refit(marginals, prev_g, prev_p, elites) if len(elites) else proposal

    table = pd.concat(tables, ignore_index=True)
    flagged = table["status"].isin(FLAGGED_STATUS).to_numpy()
    logw = _log_weights(table, marginals, proposals, [len(t) for t in tables])
    table["search.flagged"] = flagged
    table["search.log_weight"] = logw
    post, eps = abc_posterior(table, logw, accept_fraction=accept_fraction,
                              accept_threshold=accept_threshold)
    table["search.accepted"] = table["sample_id"].isin(post["sample_id"]).to_numpy()
    ranked = rank_candidates(table, top_k)

    mode_m = next((m for m in marginals if m.name == "mode"), None)
    mode_levels = list(mode_m.levels) if mode_m is not None else []
    numeric = [m.name for m in marginals if not m.categorical]
    ranges = {m.name: ((grid_ranges or {}).get(m.name) or
                       ((m.lo, m.hi) if m.kind == "continuous" else (min(m.levels), max(m.levels))))
              for m in marginals if not m.categorical}
    intervals = credible_intervals(post, numeric, mode_levels, ranges)
    cat_probs = {}
    for m in marginals:
        if m.categorical:
            w = post["search.weight"].to_numpy(float)
            v = post[f"param.{m.name}"].astype(str).to_numpy()
            cat_probs[m.name] = {str(lev): float(w[v == str(lev)].sum()) for lev in m.levels}
    if "mode" in specs and spec_kind(specs["mode"]) == "fixed":
        cat_probs["mode"] = {specs["mode"]["value"]: 1.0}
    mode_probs = cat_probs.get("mode", {})

    import jax

    wall = time.perf_counter() - t_start
    w = post["search.weight"].to_numpy(float)
    statuses = table["status"].value_counts().to_dict()
    record = results_io.run_record(cfg, {
        "n_samples": int(len(table)),
        "seeds": {"plan": cfg.seed, "search": seed},
        "backend": cfg.backend,
        "platform": "cpu" if cfg.backend == "native" else jax.default_backend(),
        "device": str(jax.devices()[0]),
        "n_steps": n_steps, "dt_s": cfg.simulation.dt_s,
        "inverse": {
            "method": method, "budget": budget, "seed": seed, "top_k": top_k,
            "batch_size": batch, "round_sizes": [len(t) for t in tables],
            "n_simulated": int(sum(simulated)),
            "unknown_facing": bool(unknown_facing), "elite_fraction": elite_fraction,
            "accept": {"rule": "threshold" if accept_threshold is not None else "quantile",
                       "accept_fraction": accept_fraction, "min_accepted": MIN_ACCEPTED,
                       "eps": eps, "n_accepted": int(len(post)),
                       "ess": float(w.sum() ** 2 / np.sum(w ** 2)) if w.size else 0.0},
            "flagged": {s: int(statuses.get(s, 0)) for s in FLAGGED_STATUS},
            "status_counts": {str(k): int(v) for k, v in statuses.items()},
            "proposals": [q.state() for q in proposals],
            "observation": obs.to_dict(),
            "best": {"sample_id": int(ranked["sample_id"].iloc[0]) if len(ranked) else None,
                     "disc_total": float(ranked["disc.total"].iloc[0]) if len(ranked) else None},
        },
        "timing": {"wall_s": wall, "rounds_s": timing, "simulate_s": float(sum(timing)),
                   "falls_per_s": float(sum(simulated) / max(sum(timing), 1e-9)),
                   "note": "round 1 includes the compile unless the program was compiled "
                           "or cached before"},
    })
    return InverseResult(ranked, post, intervals, mode_probs, record, table, cat_probs)


# --------------------------------------------------------------------------------------------
# Case files
# --------------------------------------------------------------------------------------------

CASE_KEYS = ("name", "sweep", "observation", "inverse")
#: [inverse] options of a case file: name -> default
CASE_OPTIONS = {"budget": 256, "method": "cem", "seed": 0, "top_k": 10, "unknown_facing": False,
                "batch_size": None, "rounds": None, "elite_fraction": 0.2,
                "accept_fraction": 0.2, "accept_threshold": None}


@dataclass(frozen=True)
class Case:
    """A forensic case: its name, the sweep config (scene and prior), the observation and the
    search options."""

    name: str
    config: SweepConfig
    observation: Observation
    options: dict


def load_case(path) -> Case:
    """Read a case TOML file: ``name`` (default: the file stem), ``[sweep]`` (a sweep config:
    subject, environment, simulation, space = the prior), ``[observation]`` and optional
    ``[inverse]`` (CASE_OPTIONS).  ValueError with one line naming the key on bad input."""
    import re

    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: not valid TOML ({exc})") from None
    for k in raw:
        if k not in CASE_KEYS:
            raise ValueError(f"{k}: unknown key of a case file; allowed: {', '.join(CASE_KEYS)}")
    name = raw.get("name", p.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ValueError(f"name: {name!r} may contain only letters, digits and _ . -")
    for k in ("sweep", "observation"):
        if not isinstance(raw.get(k), Mapping):
            raise ValueError(f"{k}: missing table [{k}]")
    try:
        cfg = load_config({"name": name, **raw["sweep"]})
    except ConfigError as exc:
        raise ConfigError(f"sweep.{exc}") from None
    obs = Observation.from_dict(raw["observation"], prefix="observation.")
    opts = dict(CASE_OPTIONS)
    given = raw.get("inverse", {})
    if not isinstance(given, Mapping):
        raise ValueError("inverse: expected a table")
    for k, v in given.items():
        if k not in CASE_OPTIONS:
            raise ValueError(f"inverse.{k}: unknown option; allowed: {', '.join(CASE_OPTIONS)}")
        opts[k] = v
    return Case(name, cfg, obs, check_options(opts, "inverse."))


def check_options(opts: Mapping, prefix: str = "") -> dict:
    """Validated search options (keys of CASE_OPTIONS); ValueError naming ``prefix + key``."""
    out = dict(opts)
    for k in ("budget", "top_k", "batch_size", "rounds"):
        if out.get(k) is not None:
            out[k] = _check_int(prefix + k, out[k])
    if out.get("seed") is not None:
        out["seed"] = _check_int(prefix + "seed", out["seed"], lo=0)
    if out.get("method") is not None and out["method"] not in METHODS:
        raise ValueError(f"{prefix}method: {out['method']!r} is not allowed; allowed: "
                         f"{', '.join(METHODS)}")
    if "unknown_facing" in out and not isinstance(out["unknown_facing"], bool):
        raise ValueError(f"{prefix}unknown_facing: expected true or false, "
                         f"got {out['unknown_facing']!r}")
    if out.get("elite_fraction") is not None:
        out["elite_fraction"] = _check_fraction(prefix + "elite_fraction", out["elite_fraction"],
                                                closed_top=False)
    if out.get("accept_fraction") is not None:
        out["accept_fraction"] = _check_fraction(prefix + "accept_fraction",
                                                 out["accept_fraction"])
    t = out.get("accept_threshold")
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                          or not math.isfinite(t) or t < 0):
        raise ValueError(f"{prefix}accept_threshold: expected a number >= 0, got {t!r}")
    return out
