"""The search methods as strategies: ``init / ask / tell`` over explicit state.

The interface is evosax's (Lange 2022, "evosax: JAX-based evolution strategies",
arXiv:2212.04180), the ask-and-tell interface of Collette et al. (2013, "Object-oriented
programming of optimization algorithms using the ask-and-tell interface"): a strategy holds
only what does not change during a search (the prior, the method's settings); everything a
search learns lives in its :class:`SearchState`, which ``init`` makes from a seed and ``ask``
and ``tell`` return anew::

    state = strategy.init(seed)
    rows, state = strategy.ask(state, n)        # the next round's candidates (a DataFrame)
    state = strategy.tell(state, scored)        # their scored falls (param.*, status, disc.total)

so R replicate searches are R states of one strategy (fallsweep.inverse.search runs them, and
simulates their candidates of one round together).  The methods and their rules are those of
fallsweep.inverse.proposal (its docstring):

* :class:`PriorSampling` ("sobol", "random"): the prior; round 1 the plan's draws with the
  search seed, every later round (``budget = "auto"``) the plan again with the round's seed;
* :class:`GridSearch` ("grid"): the densest grid of the budget, one round (proposal.grid_specs);
* :class:`CEM` ("cem" without a swept mode): round 1 Sobol draws of the prior, later rounds the
  proposal refit from the elites of all falls told so far (proposal.refit);
* :class:`StratifiedCEM` ("cem" with ``mode`` swept): every later round split equally between
  the modes, each from its own proposal refit from its own elites (proposal.Stratified).

With one state and the seed of a search before issue 34, the strategies draw the same falls the
earlier loop drew (round 1: fallsweep.space.sample with the seed; round r > 1: a NumPy
generator seeded [seed, r]).  Pure NumPy/pandas; nothing here simulates.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np
import pandas as pd

from fallsweep import space as space_mod
from fallsweep.inverse.posterior import usable_rows
from fallsweep.inverse.proposal import (MIN_ELITES, Marginal, Proposal, Stratified, grid_specs,
                                        prior_state, refit)
from fallsweep.space import parameter, spec_kind, validate_space

__all__ = ["SearchSpace", "SearchState", "Strategy", "PriorSampling", "GridSearch", "CEM",
           "StratifiedCEM", "make_strategy", "round_seed", "elites_of"]


def round_seed(seed: int, r: int) -> int:
    """The integer seed of round ``r`` of a prior-sampling plan: ``seed`` itself in round 0 (the
    draws of a search before issue 34), else a word of NumPy's SeedSequence([seed, r])
    (independent streams for distinct entropy, O'Neill 2015's PCG seeding as NumPy uses it)."""
    if r == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(r)]).generate_state(1)[0])


@dataclass(frozen=True)
class SearchSpace:
    """The prior of a search: its specs {parameter: spec} (fixed ones included; made
    canonical, fallsweep.space.validate_space), the ROM set, and the swept parameters as
    :class:`fallsweep.inverse.proposal.Marginal`."""

    specs: Mapping
    rom_set: str = "seed"

    def __post_init__(self):
        object.__setattr__(self, "specs", validate_space(
            {k: dict(v) if isinstance(v, Mapping) else v for k, v in self.specs.items()},
            rom_set=self.rom_set))

    @property
    def names(self) -> list[str]:
        return list(self.specs)

    @cached_property
    def marginals(self) -> list[Marginal]:
        return [Marginal.of(k, v, self.rom_set) for k, v in self.specs.items()
                if spec_kind(v) != "fixed"]

    @property
    def mode(self) -> Marginal | None:
        return next((m for m in self.marginals if m.name == "mode"), None)

    def frame(self, cols: Mapping, n: int) -> pd.DataFrame:
        """Candidates: one column per parameter (``cols`` for the drawn ones, the fixed value
        for the others), floats, or objects for the categorical ones."""
        out = {}
        for k in self.names:
            v = cols[k] if k in cols else [self.specs[k]["value"]] * n
            cat = parameter(k, self.rom_set).categorical
            out[k] = np.asarray(v, dtype=object if cat else float)
        return pd.DataFrame(out)

    def prior_rows(self, plan: str, n: int, seed: int) -> pd.DataFrame:
        """``n`` draws of the prior by ``plan`` (fallsweep.space.sample: the mode rules
        applied), without their sample_id."""
        return space_mod.sample(dict(self.specs), plan, n, seed,
                                self.rom_set).drop(columns="sample_id")


@dataclass(frozen=True)
class SearchState:
    """What one search has learnt: its ``seed``, the rounds asked (``round``), the proposal
    the next round draws from, one proposal per mode (``strata``, stratified CEM), the
    proposal and size of every round asked (``proposals``, ``sizes``: the importance weights'
    mixture, fallsweep.inverse.proposal.log_weights) and the usable falls told so far
    (``pool``: their param.* and disc.total, where the elites come from)."""

    seed: int
    round: int = 0
    proposal: Any = None
    strata: Mapping | None = None
    proposals: tuple = ()
    sizes: tuple = ()
    pool: pd.DataFrame | None = None
    done: bool = False

    def told(self, scored: pd.DataFrame) -> "SearchState":
        """The state with the usable rows of ``scored`` added to the pool."""
        keep = scored[usable_rows(scored)]
        keep = keep[[c for c in keep.columns if c.startswith("param.") or c == "disc.total"]]
        pool = keep if self.pool is None else pd.concat([self.pool, keep], ignore_index=True)
        return replace(self, pool=pool.reset_index(drop=True))


def elites_of(pool: pd.DataFrame | None, elite_fraction: float) -> pd.DataFrame:
    """The best ``elite_fraction`` of ``pool`` by disc.total (at least MIN_ELITES, when there
    are that many; ties in the order told)."""
    if pool is None or not len(pool):
        return pd.DataFrame()
    n_el = max(min(MIN_ELITES, len(pool)), math.ceil(elite_fraction * len(pool)))
    return pool.sort_values("disc.total", kind="stable").head(n_el)


@dataclass(frozen=True)
class Strategy:
    """A search method (module docstring): ``init(seed)``, ``ask(state, n)``,
    ``tell(state, scored)``.  ``ranges``: the prior range of each numeric parameter for the
    intervals' width shares (the grid's own ranges for the grid)."""

    space: SearchSpace
    name: str = "prior"

    @property
    def marginals(self) -> list[Marginal]:
        return self.space.marginals

    @property
    def ranges(self) -> dict:
        return {m.name: ((m.lo, m.hi) if m.kind == "continuous" else
                         (min(m.levels), max(m.levels)))
                for m in self.marginals if not m.categorical}

    @property
    def stratified(self) -> bool:
        return False

    def init(self, seed: int) -> SearchState:
        return SearchState(seed=int(seed), proposal=Proposal(self.marginals, "prior"))

    def draw(self, state: SearchState, n: int) -> tuple[pd.DataFrame, Any]:
        """(``n`` candidates, the proposal they were drawn from) of round ``state.round``."""
        raise NotImplementedError

    def ask(self, state: SearchState, n: int) -> tuple[pd.DataFrame, SearchState]:
        """The next round's ``n`` candidates (one column per parameter, no sample_id) and the
        state that has asked them (its round, proposal and size recorded)."""
        rows, q = self.draw(state, int(n))
        rows = rows.reset_index(drop=True)
        return rows, replace(state, round=state.round + 1, proposals=state.proposals + (q,),
                             sizes=state.sizes + (len(rows),))

    def tell(self, state: SearchState, scored: pd.DataFrame) -> SearchState:
        """The state after the round's scored falls (``param.*``, ``status``, ``disc.total``):
        the pool grown; refit where the method refits."""
        return state.told(scored)


@dataclass(frozen=True)
class PriorSampling(Strategy):
    """The prior by a plan ("sobol" or "random"); equal importance weights."""

    plan: str = "sobol"

    def draw(self, state, n):
        return (self.space.prior_rows(self.plan, n, round_seed(state.seed, state.round)),
                Proposal(self.marginals, "prior"))


@dataclass(frozen=True)
class GridSearch(Strategy):
    """The densest full-factorial grid whose distinct falls fit ``budget`` (one round; a grid
    has no seed: its replicates would repeat it); the proposal flat over the grid's ranges."""

    budget: int = 0
    grid: Any = None                 # (rows, ranges) of proposal.grid_specs, made once

    @classmethod
    def of(cls, space: SearchSpace, budget: int) -> "GridSearch":
        rows, ranges = grid_specs(dict(space.specs), space.marginals, int(budget),
                                  space.rom_set)
        return cls(space, "grid", int(budget), (rows.drop(columns="sample_id"), ranges))

    @property
    def ranges(self) -> dict:
        return {**super().ranges, **self.grid[1]}

    def init(self, seed):
        return SearchState(seed=int(seed),
                           proposal=Proposal(self.marginals, "uniform", gauss=self.grid[1]))

    def draw(self, state, n):
        if state.round > 0:
            return self.grid[0].iloc[:0], state.proposal
        return self.grid[0], state.proposal

    def ask(self, state, n):
        rows, state = super().ask(state, n)
        return rows, replace(state, done=True)


@dataclass(frozen=True)
class CEM(Strategy):
    """The cross-entropy method (Rubinstein 1999; proposal.refit): round 1 Sobol draws of the
    prior, then truncated Gaussians / level frequencies refit from the elites, the best
    ``elite_fraction`` of all usable falls told so far, smoothed with the previous proposal."""

    elite_fraction: float = 0.2

    def draw(self, state, n):
        if state.round == 0:
            return self.space.prior_rows("sobol", n, state.seed), Proposal(self.marginals,
                                                                           "prior")
        rng = np.random.default_rng([state.seed, state.round])
        return self.space.frame(state.proposal.sample(n, rng), n), state.proposal

    def tell(self, state, scored):
        state = state.told(scored)
        elites = elites_of(state.pool, self.elite_fraction)
        if not len(elites):
            return state
        q = state.proposal
        g0, p0 = prior_state(self.marginals) if q.kind == "prior" else (q.gauss, q.probs)
        return replace(state, proposal=refit(self.marginals, g0, p0, elites))


@dataclass(frozen=True)
class StratifiedCEM(CEM):
    """CEM stratified by mode (proposal.Stratified, decision P4): after round 1 every round
    gives each mode an equal share, drawn from the mode's own proposal over the other
    parameters, refit from the mode's own elites."""

    @property
    def stratified(self) -> bool:
        return True

    @property
    def others(self) -> list[Marginal]:
        return [m for m in self.marginals if m.name != "mode"]

    def init(self, seed):
        others = self.others
        strata = {str(lev): Proposal(others, "gauss", *prior_state(others))
                  for lev in self.space.mode.levels}
        return replace(super().init(seed), strata=strata)

    def draw(self, state, n):
        if state.round == 0:
            return super().draw(state, n)
        q = Stratified(self.space.mode, state.strata)      # a fresh one: sample() sets counts
        rng = np.random.default_rng([state.seed, state.round])
        return self.space.frame(q.sample(n, rng), n), q

    def tell(self, state, scored):
        state = state.told(scored)
        pool = state.pool
        strata = dict(state.strata)
        for lev, prev in strata.items():
            sub = pool[pool["param.mode"].astype(str) == lev] if len(pool) else pool
            elites = elites_of(sub, self.elite_fraction)
            if len(elites):
                strata[lev] = refit(self.others, prev.gauss, prev.probs, elites)
        return replace(state, strata=strata,
                       proposal=Stratified(self.space.mode, strata))


def make_strategy(method: str, space: SearchSpace, *, budget: int,
                  elite_fraction: float = 0.2) -> Strategy:
    """The strategy of ``method`` ("cem", "sobol", "random", "grid"; fallsweep.inverse.case.
    METHODS): CEM is stratified when ``mode`` is swept over two levels or more."""
    if method == "grid":
        return GridSearch.of(space, budget)
    if method in ("sobol", "random"):
        return PriorSampling(space, method, plan=method)
    mode = space.mode
    if mode is not None and len(mode.levels) >= 2:
        return StratifiedCEM(space, "cem", elite_fraction=elite_fraction)
    return CEM(space, "cem", elite_fraction=elite_fraction)
