"""Sampling plans over a parameter space: the table of falls a sweep simulates.

``sample(space_specs, plan, n_samples, seed)`` returns one row per fall with ``sample_id``
(0..N-1) and one column per parameter of the space (fixed parameters as constant columns),
the fall-mode rules applied (fallsweep.space.modes: the parameters a row's ``mode`` switches
off hold their defaults), so the table is the falls simulated.

Plans
-----
* ``grid``: full factorial of every ``values`` and ``grid = [lo, hi, n]`` (numpy.linspace) spec,
  first parameter varying slowest; ``n_samples`` is ignored; distributions are refused.
* ``random``: independent uniforms from ``numpy.random.default_rng(seed)``.
* ``sobol``: scrambled Sobol' points (``scipy.stats.qmc.Sobol``, Owen scrambling, seeded).
* ``lhs``: scrambled Latin hypercube (``scipy.stats.qmc.LatinHypercube``, seeded).

For random/sobol/lhs each non-fixed parameter takes one dimension of the unit hypercube (in
sorted name order, so the draws do not depend on the order of the file) and is mapped through
its inverse CDF: uniform on ``range``; normal (truncated at the parameter's physical bounds,
which the config keeps beyond mean +- 4 sd); truncnormal on ``range`` (``scipy.stats.truncnorm``).
``values`` (numbers or strings) and ``grid`` specs are sampled uniformly by index.

Columns are float64 for numeric parameters and strings for categorical ones.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from fallsweep.errors import fail
from fallsweep.space.modes import apply_mode_semantics
from fallsweep.space.registry import parameter
from fallsweep.space.specs import spec_kind, validate_space

__all__ = ["sample", "PLANS", "grid_size"]

PLANS = ("grid", "random", "sobol", "lhs")


def _canonical(space_specs: Mapping, plan: str, rom_set: str) -> dict:
    """Accept raw or canonical specs (a SweepConfig.space works as is) and validate them."""
    plain = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in space_specs.items()}
    return validate_space(plain, plan=plan, rom_set=rom_set)


def _levels(spec: Mapping) -> list:
    k = spec_kind(spec)
    if k == "fixed":
        return [spec["value"]]
    if k == "values":
        return list(spec["values"])
    if k == "grid":
        lo, hi, n = spec["grid"]
        return [float(x) for x in np.linspace(lo, hi, int(n))]
    raise AssertionError(k)  # pragma: no cover - validate_space refuses it


def grid_size(space_specs: Mapping) -> int:
    """Number of rows of the full-factorial grid of canonical specs."""
    return math.prod(len(_levels(s)) for s in space_specs.values())


def _unit_points(plan: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1)."""
    if d == 0:
        return np.empty((n, 0))
    if plan == "random":
        return np.random.default_rng(seed).random((n, d))
    from scipy.stats import qmc

    if plan == "sobol":
        eng = qmc.Sobol(d, scramble=True, rng=np.random.default_rng(seed))
        m = max(0, math.ceil(math.log2(n)))
        return eng.random_base2(m)[:n]          # balanced 2^m points, first n kept
    eng = qmc.LatinHypercube(d, scramble=True, rng=np.random.default_rng(seed))
    return eng.random(n)


def _map(name: str, spec: Mapping, u: np.ndarray, rom_set: str) -> np.ndarray:
    """Inverse CDF of one spec at the uniforms ``u`` (shape (n,))."""
    kind = spec_kind(spec)
    if kind in ("values", "grid"):
        levels = _levels(spec)
        idx = np.minimum((u * len(levels)).astype(np.int64), len(levels) - 1)
        if isinstance(levels[0], str):
            return np.asarray(levels, dtype=object)[idx]
        return np.asarray(levels, dtype=float)[idx]
    # open interval keeps ppf finite and away from the exclusive bounds
    u = np.clip(u, np.finfo(float).tiny, 1.0 - np.finfo(float).eps / 2)
    if kind == "uniform":
        lo, hi = spec["range"]
        return lo + (hi - lo) * u
    from scipy import stats

    m, sd = spec["mean"], spec["sd"]
    if kind == "normal":
        p = parameter(name, rom_set)
        lo, hi = p.lo, p.hi
    else:
        lo, hi = spec["range"]
    return stats.truncnorm((lo - m) / sd, (hi - m) / sd, loc=m, scale=sd).ppf(u)


def sample(space_specs: Mapping, plan: str = "random", n_samples: int | None = None,
           seed: int = 0, rom_set: str = "seed") -> pd.DataFrame:
    """One row per fall: ``sample_id`` then one column per parameter (in the given order).

    space_specs: raw or canonical specs ({name: spec}, e.g. ``SweepConfig.space``).
    n_samples: rows for random/sobol/lhs (required there); ignored by grid.
    Deterministic given ``seed``.  The mode rules (fallsweep.space.modes) are applied.
    Raises fallsweep.errors.InputError (one line naming the key)."""
    if plan not in PLANS:
        fail("plan", f"{plan!r} is not allowed; allowed: {', '.join(PLANS)}")
    specs = _canonical(space_specs, plan, rom_set)
    names = list(specs)
    if plan == "grid":
        levels = [_levels(specs[k]) for k in names]
        rows = list(itertools.product(*levels))
        n = len(rows)
        cols = {k: [r[i] for r in rows] for i, k in enumerate(names)}
    else:
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) \
                or n_samples < 1:
            fail("n_samples", f"expected an integer >= 1 for plan = \"{plan}\", "
                 f"got {n_samples!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            fail("seed", f"expected an integer >= 0, got {seed!r}")
        n = int(n_samples)
        random_dims = sorted(k for k in names if spec_kind(specs[k]) != "fixed")
        u = _unit_points(plan, n, len(random_dims), int(seed))
        cols = {}
        for k in names:
            if spec_kind(specs[k]) == "fixed":
                cols[k] = [specs[k]["value"]] * n
            else:
                cols[k] = _map(k, specs[k], u[:, random_dims.index(k)], rom_set)
    out = {"sample_id": np.arange(n, dtype=np.int64)}
    for k in names:
        p = parameter(k, rom_set)
        out[k] = np.asarray(cols[k], dtype=object if p.categorical else float)
    return apply_mode_semantics(pd.DataFrame(out), copy=False)
