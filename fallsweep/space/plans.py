"""Sampling plans over a parameter space: the table of falls a sweep simulates.

``sample(space_specs, plan, n_samples, seed)`` returns one row per fall with ``sample_id``
(0..N-1) and one column per parameter of the space (fixed parameters as constant columns),
the fall-mode rules applied (fallsweep.space.modes: the parameters a row's ``mode`` switches
off hold their defaults), so the table is the falls simulated.

:class:`SamplePlan` is the same table made chunk by chunk: ``SamplePlan(...).rows(a, b)`` (or
``.iloc[a:b]``, so it stands in for the frame where chunks are cut from it) is bit for bit
``sample(...).iloc[a:b]``, computed from rows ``a..b-1`` alone, so a sweep of 10^8 falls does
not build its 10^8 samples before the first fall.  How each plan gets there:

* ``grid``: row ``r`` is the multi-index ``numpy.unravel_index(r, shape)`` of the levels;
* ``random``: the generator is advanced past the ``a * d`` uniforms before the chunk
  (``PCG64.advance``: one 64-bit draw per double);
* ``sobol``: the sequence is fast-forwarded to point ``a`` (from the nearest point already
  reached, so chunks in order cost one pass over the sequence in all);
* ``lhs``: a Latin hypercube is a property of all N points: each dimension's permutation of
  1..N is drawn once (on the first chunk) and kept, 4 bytes per fall and swept dimension
  (int32; 400 MB per dimension at 10^8 falls: prefer sobol for very large N); the jitter
  uniforms of a chunk are reached by advancing the generator as for ``random``.

Plans
-----
* ``grid``: full factorial of every ``values`` and ``grid = [lo, hi, n]`` (numpy.linspace) spec,
  first parameter varying slowest; ``n_samples`` is ignored; distributions are refused; at most
  MAX_FALLS rows (fallsweep.space.specs).
* ``random``: independent uniforms from ``numpy.random.default_rng(seed)``.
* ``sobol``: scrambled Sobol' points (``scipy.stats.qmc.Sobol``, Owen scrambling, seeded); the
  first N points of the sequence (a balanced 2^m set when N is a power of two).
* ``lhs``: scrambled Latin hypercube (``scipy.stats.qmc.LatinHypercube``, seeded).

For random/sobol/lhs each non-fixed parameter takes one dimension of the unit hypercube (in
sorted name order, so the draws do not depend on the order of the file) and is mapped through
its inverse CDF: uniform on ``range``; normal (truncated at the parameter's physical bounds,
which the config keeps beyond mean +- 4 sd); truncnormal on ``range`` (``scipy.stats.truncnorm``).
``values`` (numbers or strings) and ``grid`` specs are sampled uniformly by index.

A space that names no parameter is refused (``space: nothing is swept``); one of fixed values
only is N copies of one fall (one row for ``grid``).

Columns are float64 for numeric parameters and strings for categorical ones.
"""

from __future__ import annotations

import copy
import math
import threading
from collections.abc import Mapping

import numpy as np
import pandas as pd

from fallsweep.errors import fail, show
from fallsweep.space.modes import apply_mode_semantics
from fallsweep.space.registry import parameter
from fallsweep.space.specs import spec_kind, validate_space

__all__ = ["sample", "SamplePlan", "PLANS", "grid_size"]

PLANS = ("grid", "random", "sobol", "lhs")
#: Sobol' engines kept at the points chunks reached (the next chunk starts from the nearest)
_SOBOL_MARKS = 8


def _canonical(space_specs: Mapping, plan: str, rom_set: str) -> dict:
    """Accept raw or canonical specs (a SweepConfig.space works as is) and validate them."""
    if not isinstance(space_specs, Mapping):
        fail("space", f"expected a table of parameter specs, got {show(space_specs)}")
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


def _count(key: str, v, what: str, lo: int) -> int:
    if hasattr(v, "dtype") and hasattr(v, "tolist") and getattr(v, "ndim", 1) == 0:
        v = v.tolist()                       # a NumPy integer
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        fail(key, f"expected an integer >= {lo}{what}, got {show(v)}")
    return int(v)


class _ILoc:
    """``plan.iloc[a:b]``: rows a..b-1 (a slice with step 1, as ``DataFrame.iloc``)."""

    def __init__(self, plan: "SamplePlan"):
        self._plan = plan

    def __getitem__(self, item):
        if not isinstance(item, slice) or item.step not in (None, 1):
            raise TypeError("SamplePlan.iloc takes a slice a:b")
        a, b, _ = item.indices(len(self._plan))
        return self._plan.rows(a, max(a, b))


class SamplePlan:
    """The falls of ``sample(space_specs, plan, n_samples, seed, rom_set)``, made chunk by
    chunk: :meth:`rows` (``a..b-1``), :meth:`chunk` (chunk ``i`` of ``size``), ``iloc[a:b]``,
    ``len()``; :meth:`frame` is the whole table.  Validates like :func:`sample` (one-line
    InputError naming the key) when built; thread-safe."""

    def __init__(self, space_specs: Mapping, plan: str = "random", n_samples: int | None = None,
                 seed: int = 0, rom_set: str = "seed"):
        if not isinstance(plan, str) or plan not in PLANS:
            fail("plan", f"{show(plan)} is not allowed; allowed: {', '.join(PLANS)}")
        specs = _canonical(space_specs, plan, rom_set)
        if not specs:
            fail("space", "nothing is swept: the space names no parameter; give at least one, "
                          "e.g. push_force_N = {range = [100, 500]} (a fixed value, e.g. "
                          "pitch_deg = 5, for one fall)")
        self.plan, self.rom_set, self.specs = plan, rom_set, specs
        self.names = list(specs)
        self._categorical = {k: parameter(k, rom_set).categorical for k in self.names}
        self._lock = threading.Lock()
        if plan == "grid":
            levels = [_levels(specs[k]) for k in self.names]
            self._shape = tuple(len(lv) for lv in levels)
            self._levels = [np.asarray(lv, dtype=object if self._categorical[k] else float)
                            for k, lv in zip(self.names, levels)]
            self.n = math.prod(self._shape)
            self.seed = None
            return
        self.n = _count("n_samples", n_samples, f' for plan = "{plan}"', 1)
        self.seed = _count("seed", seed, "", 0)
        self._dims = sorted(k for k in self.names if spec_kind(specs[k]) != "fixed")
        self._d = len(self._dims)
        self._perms = None                   # lhs: (d, n) permutations, on first use
        self._marks: dict[int, object] = {}  # sobol: engines at the points reached

    def __len__(self) -> int:
        return self.n

    @property
    def iloc(self) -> _ILoc:
        return _ILoc(self)

    def chunk(self, i: int, size: int) -> pd.DataFrame:
        """Chunk ``i`` (0-based) of ``size`` rows (the last may be shorter)."""
        a = min(int(i) * int(size), self.n)
        return self.rows(a, min(a + int(size), self.n))

    def frame(self) -> pd.DataFrame:
        """The whole table (``sample``)."""
        return self.rows(0, self.n)

    # ---------------------------------------------------------------------------------------
    def rows(self, a: int, b: int) -> pd.DataFrame:
        """Rows ``a..b-1`` (index ``a..b-1``), bit for bit those of the whole table."""
        a, b = int(a), int(b)
        if not 0 <= a <= b <= self.n:
            raise IndexError(f"rows {a}..{b} outside 0..{self.n}")
        k = b - a
        if k == 0:          # no rows: the columns (and dtypes) of a one-row table
            return self.rows(0, 1).iloc[0:0].set_axis(pd.RangeIndex(a, a))
        cols = {}
        if self.plan == "grid":
            idx = np.unravel_index(np.arange(a, b, dtype=np.int64), self._shape)
            for j, name in enumerate(self.names):
                cols[name] = self._levels[j][idx[j]]
        else:
            u = self._unit(a, b)
            for name in self.names:
                spec = self.specs[name]
                if spec_kind(spec) == "fixed":
                    cols[name] = [spec["value"]] * k
                else:
                    cols[name] = _map(name, spec, u[:, self._dims.index(name)], self.rom_set)
        out = {"sample_id": np.arange(a, b, dtype=np.int64)}
        for name in self.names:
            out[name] = np.asarray(cols[name], dtype=object if self._categorical[name] else float)
        df = pd.DataFrame(out, index=pd.RangeIndex(a, b))
        return apply_mode_semantics(df, copy=False)

    # the unit-hypercube points of rows a..b-1, (b - a, d) in [0, 1) --------------------------
    def _unit(self, a: int, b: int) -> np.ndarray:
        d = self._d
        if d == 0:
            return np.empty((b - a, 0))
        if self.plan == "random":
            rng = np.random.default_rng(self.seed)
            rng.bit_generator.advance(a * d)
            return rng.random((b - a, d))
        if self.plan == "sobol":
            return self._sobol(a, b)
        return self._lhs(a, b)

    def _sobol(self, a: int, b: int) -> np.ndarray:
        from scipy.stats import qmc

        with self._lock:
            if not self._marks:
                self._marks[0] = qmc.Sobol(self._d, scramble=True,
                                           rng=np.random.default_rng(self.seed))
            at = max(p for p in self._marks if p <= a)
            eng = copy.deepcopy(self._marks[at])
        if a > at:
            eng.fast_forward(a - at)
        if a == 0:       # the first point apart: random(n) of a fresh engine, without the
            u = eng.random(1)                # warning about n not being a power of two
            if b > 1:
                u = np.concatenate([u, eng.random(b - 1)])
        else:
            u = eng.random(b - a)
        with self._lock:
            self._marks[b] = eng
            if len(self._marks) > _SOBOL_MARKS:
                for p in sorted(self._marks)[1:len(self._marks) - _SOBOL_MARKS + 1]:
                    del self._marks[p]
        return u

    def _lhs(self, a: int, b: int) -> np.ndarray:
        # scipy's LatinHypercube(d, scramble=True).random(n): n x d jitter uniforms, then one
        # shuffle of 1..n per dimension, from the engine's own (spawned) generator
        from scipy.stats import qmc

        n, d = self.n, self._d
        base = qmc.LatinHypercube(d, scramble=True, rng=np.random.default_rng(self.seed)).rng
        with self._lock:
            if self._perms is None:
                rng = copy.deepcopy(base)
                rng.bit_generator.advance(n * d)
                perms = np.empty((d, n), dtype=np.int32 if n < 2 ** 31 else np.int64)
                for i in range(d):
                    perms[i] = np.arange(1, n + 1, dtype=perms.dtype)
                    rng.shuffle(perms[i, :])
                self._perms = perms
        rng = copy.deepcopy(base)
        rng.bit_generator.advance(a * d)
        jitter = rng.uniform(size=(b - a, d))
        return (self._perms[:, a:b].T - jitter) / n


def sample(space_specs: Mapping, plan: str = "random", n_samples: int | None = None,
           seed: int = 0, rom_set: str = "seed") -> pd.DataFrame:
    """One row per fall: ``sample_id`` then one column per parameter (in the given order).

    space_specs: raw or canonical specs ({name: spec}, e.g. ``SweepConfig.space``).
    n_samples: rows for random/sobol/lhs (required there); ignored by grid.
    Deterministic given ``seed``.  The mode rules (fallsweep.space.modes) are applied.
    The whole table at once; :class:`SamplePlan` makes it chunk by chunk.
    Raises fallsweep.errors.InputError (one line naming the key)."""
    return SamplePlan(space_specs, plan, n_samples, seed, rom_set).frame()
