"""Inverse search: which initial conditions of the prior reproduce what was found at the scene?

``inverse_search(observation, space, budget=N, method=...)`` simulates ``budget`` falls drawn
from the prior (the sweep config's ``space`` table, plus the nuisance parameters below),
scores each against the observation (fallsweep.inverse.discrepancy), and returns the ranked
matches, the posterior with credible intervals (per mode too), the evidence and posterior
probability of each fall mode with its Bayes factor, and whether any fall explains the evidence
at all (:class:`InverseResult`; the rules: fallsweep.inverse.posterior).

Nuisance parameters (``nuisance=True``, the default): what the scene measures imperfectly or
not at all is searched with the initial conditions and marginalised in the answer, unless the
prior already names it (then the prior's spec is kept, a fixed value included):

* ``stature_m``: truncated normal about the subject's stature, sd NUISANCE_STATURE_SD_M =
  0.02 m (a body measured lying: cadaver length exceeds living stature by about 2.5 cm,
  Trotter & Gleser 1952, and a reported stature is itself uncertain by a few cm), +-3 sd;
* ``mass_kg``: truncated normal about the subject's mass, sd NUISANCE_MASS_SD_KG = 3 kg, +-3 sd
  (the 2-3 cm / 3 kg mismatch issue 17 found enough to turn a supine rest prone);
* ``friction``: uniform 0.35-0.65 about the contact law's 0.5 (fallsweep.body.contacts,
  decision C3; no measured human body-to-ground friction was found, injury-dummy-contact.md
  section 5);
* ``ground_stiffness_scale``: uniform 0.5-2 on the environment stiffness (the head-drop fit
  = 1, 49 CFR 572.32; floors and soft tissue differ from the certification plate).

``nuisance=False`` searches the prior as written; a table {parameter: spec} replaces the
defaults.

This module is the search loop: where the chunks run (:class:`Placement`: every local device,
or a Ray cluster), :func:`evaluate` (the engine's chunks of one fixed batch size), the rounds
and the run record.  Its parts, one job each:

* fallsweep.inverse.proposal: the methods (cem, sobol, random, grid), the prior, the CEM
  proposals and the importance weights;
* fallsweep.inverse.posterior: ranking, the ABC posterior (the rule) and credible intervals;
* fallsweep.inverse.case: case files, the search options and the inputs of a call;
* fallsweep.space.modes: the fall-mode rules (which parameters act in which mode), applied
  before anything is simulated.

The names tests and notebooks import from here (rank_candidates, abc_posterior, load_case,
check_options, apply_mode_semantics, FLAGGED_STATUS, ...) are re-exported.  Nothing here runs
inside a trace; the physics is fallsweep.engine.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import json
import math
import weakref
import sys
import time
import uuid
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np
import pandas as pd

from fallsweep import results as results_io
from fallsweep import scaleout
from fallsweep import space as space_mod
from fallsweep.config import SweepConfig
from fallsweep.engine import GPU_CHUNK_MAX, Engine
from fallsweep.scenario import Scenario
from fallsweep.errors import InputError
from fallsweep.inverse.discrepancy import discrepancy
from fallsweep.inverse.case import (CASE_KEYS, CASE_OPTIONS, METHODS, Case, check_int,
                                    check_mode_labels, check_options, check_search, load_case,
                                    resolve_config, resolve_observation)
from fallsweep.inverse.posterior import (ESS_TARGET, FLAGGED_STATUS, MIN_ACCEPTED, QUANTILES,
                                         abc_posterior, credible_intervals, fit_check,
                                         likelihood_posterior, mode_evidence, rank_candidates,
                                         ranking_check, usable_rows)
from fallsweep.inverse.proposal import (MAX_ROUNDS, MIN_ELITES, Marginal, Proposal, Stratified,
                                        grid_specs, log_weights, prior_state, refit,
                                        round_sizes)
from fallsweep.space import MODE_INACTIVE, active_mask, apply_mode_semantics, parameter, spec_kind
from fallsweep.space.modes import check_modes

__all__ = ["inverse_search", "InverseResult", "evaluate", "Placement", "CPU_BATCH",
           # re-exported from the parts (fallsweep.space, inverse.case, .posterior, .proposal)
           "apply_mode_semantics", "active_mask", "MODE_INACTIVE", "rank_candidates",
           "abc_posterior", "credible_intervals", "FLAGGED_STATUS", "MIN_ACCEPTED", "QUANTILES",
           "load_case", "check_options", "Case", "CASE_KEYS", "CASE_OPTIONS", "METHODS",
           "MAX_ROUNDS", "MIN_ELITES", "NUISANCE", "nuisance_specs", "search_config",
           "FitWarning", "RankingWarning"]

#: falls per batched call on a CPU when the config's chunk_size is "auto"
CPU_BATCH = 32
#: nuisance parameters' uncertainties (module docstring)
NUISANCE_STATURE_SD_M = 0.02
NUISANCE_MASS_SD_KG = 3.0
NUISANCE_FRICTION = (0.35, 0.65)
NUISANCE_STIFFNESS_SCALE = (0.5, 2.0)
#: the nuisance parameters searched by default
NUISANCE = ("stature_m", "mass_kg", "friction", "ground_stiffness_scale")


class FitWarning(UserWarning):
    """No simulated fall explains the evidence (fallsweep.inverse.posterior.fit_check)."""


class RankingWarning(UserWarning):
    """The most probable mode does not lead by more than the Monte Carlo error of the mode
    probabilities (fallsweep.inverse.posterior.ranking_check)."""


def nuisance_specs(cfg: SweepConfig, nuisance=True) -> dict:
    """The space specs the search adds for ``nuisance`` (True: the defaults of the module
    docstring; False/None: none; a table {parameter: spec}: those), leaving out every
    parameter the config's prior already names."""
    if nuisance is False or nuisance is None:
        return {}
    if nuisance is True:
        s, m = cfg.subject.stature_m, cfg.subject.mass_kg
        sd_s, sd_m = NUISANCE_STATURE_SD_M, NUISANCE_MASS_SD_KG

        def span(name, mean, sd):            # +-3 sd, kept inside the parameter's bounds
            p = parameter(name)
            return [round(max(p.lo, mean - 3 * sd), 6), round(min(p.hi, mean + 3 * sd), 6)]

        out = {"stature_m": {"dist": "truncnormal", "mean": s, "sd": sd_s,
                             "range": span("stature_m", s, sd_s)},
               "mass_kg": {"dist": "truncnormal", "mean": m, "sd": sd_m,
                           "range": span("mass_kg", m, sd_m)},
               "friction": {"range": list(NUISANCE_FRICTION)},
               "ground_stiffness_scale": {"range": list(NUISANCE_STIFFNESS_SCALE)}}
    else:
        out = {str(k): v for k, v in nuisance.items()}
    return {k: v for k, v in out.items() if k not in cfg.space}


def search_config(cfg: SweepConfig, nuisance=True) -> SweepConfig:
    """The config the search runs: ``cfg`` with the nuisance specs added to its prior (its hash
    names the result; ``fallsweep inverse`` checks the destination with it)."""
    extra = nuisance_specs(cfg, nuisance)
    if not extra:
        return cfg
    from fallsweep.config import load_config
    raw = cfg.to_dict()
    raw["space"] = {**raw["space"], **extra}
    try:
        return load_config(raw)
    except ValueError as exc:
        raise type(exc)(f"nuisance: {exc}") from None


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------

_ENGINES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def evaluate(engine, params: pd.DataFrame, n_steps: int, batch: int) -> pd.DataFrame:
    """Simulate the falls of ``params`` (one row each, parameter names as columns, optional
    ``sample_id``) and return their rows of the results table (fallsweep.results.
    results_frame), in order.

    engine: a :class:`Placement` (an Engine and where its chunks run), a fallsweep.engine.
    Engine or a fallsweep.scenario.Scenario (this process's default device).  The mode semantics are applied first.  Rows are
    simulated in chunks of exactly ``batch`` falls (the last one padded by repeating its last
    row, the padding dropped), so one compiled program (per scenario static and ``batch``)
    serves every call, on every device and Ray worker."""
    rows = apply_mode_semantics(params).reset_index(drop=True)
    if "sample_id" not in rows.columns:
        rows.insert(0, "sample_id", np.arange(len(rows), dtype=np.int64))
    if batch < 1:
        raise ValueError(f"batch_size: expected an integer >= 1, got {batch!r}")
    if isinstance(engine, Scenario):       # a bare scenario: its engine, built once
        engine = _ENGINES.setdefault(engine, Engine(engine))
    place = engine if isinstance(engine, Placement) else Placement(engine)
    n_chunks = -(-len(rows) // batch)
    done = {}
    chunks = scaleout.iter_chunks(place.engine, rows, batch, int(n_steps), range(n_chunks),
                                  place.devices, place.cluster)
    try:
        for i, df, _info in chunks:
            done[i] = df
    finally:
        chunks.close()
    return pd.concat([done[i] for i in range(n_chunks)], ignore_index=True)


@dataclass
class Placement:
    """Where the inverse search's chunks run: ``engine`` (fallsweep.engine.Engine) on the local
    ``devices`` (fallsweep.scaleout.resolve_devices), or on the Ray ``cluster``
    (fallsweep.scaleout.RayExecutor, built for the search's config and number of steps)."""

    engine: Any
    devices: Any = None
    cluster: Any = None


_SCENARIOS: dict[str, Any] = {}


def _engine(cfg: SweepConfig) -> Engine:
    """Engine of the config, built once per process for each scene (subject, environment,
    time step, ROM set, locked DoFs, backend)."""
    d = cfg.to_dict()
    key = json.dumps({"subject": d["subject"], "environment": d["environment"],
                      "dt": d["simulation"]["dt_s"], "rom": d["simulation"]["rom_set"],
                      "locked": d["simulation"]["locked_dofs"], "backend": d["backend"],
                      "platform": d["space"].get("platform_height_m")}, sort_keys=True)
    if key not in _SCENARIOS:
        if len(_SCENARIOS) >= 4:
            _SCENARIOS.pop(next(iter(_SCENARIOS)))
        _SCENARIOS[key] = Engine.of(cfg)
    return _SCENARIOS[key]


def _scenario(cfg: SweepConfig):
    """The Scenario of the config's engine (built once per scene)."""
    return _engine(cfg).scenario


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

    @property
    def evidence(self) -> pd.DataFrame:
        """One row per mode: prior, posterior, ln evidence, 2 ln Bayes factor against the
        other modes and its strength, ESS (fallsweep.inverse.posterior.mode_evidence)."""
        return pd.DataFrame(self.record["inverse"].get("evidence") or [])

    @property
    def fit(self) -> dict:
        """The goodness-of-fit check (fallsweep.inverse.posterior.fit_check)."""
        return dict(self.record["inverse"].get("fit") or {})

    @property
    def ranking(self) -> dict:
        """Whether the top mode leads by more than the Monte Carlo error of the mode
        probabilities (fallsweep.inverse.posterior.ranking_check; {} with one mode)."""
        return dict(self.record["inverse"].get("ranking") or {})

    @property
    def explained(self) -> bool:
        """Whether the best simulated fall explains the evidence (the fit check)."""
        return bool(self.fit.get("explained", False))

    def save(self, directory, *, overwrite: bool = False) -> Path:
        """Write all / ranked / posterior / intervals as Parquet (the record in each file's
        metadata) and ``inverse.json`` (record, mode probabilities, intervals, best matches)
        into ``directory``, as one set: each file atomically, all five carrying one
        ``result_set`` id in their record (``inverse.json`` last), so readers tell a complete
        result from the remains of an interrupted save (fallsweep.results.check_result_set).
        Temporary files a killed save left are removed.  A folder holding the result of
        another observation or config is refused (fallsweep.results.ResultsError) unless
        ``overwrite``; the same observation and config are rewritten.  Returns the folder."""
        d = Path(directory)
        check_destination(d, self.record.get("config_hash"),
                          self.record.get("inverse", {}).get("observation"), overwrite=overwrite)
        d.mkdir(parents=True, exist_ok=True)
        with results_io.folder_lock(d):
            results_io.remove_orphans(d, [n.replace(".", r"\.") for n in RESULT_FILES])
            meta = {**_jsonable(self.record),
                    "result_set": {"id": uuid.uuid4().hex, "files": list(RESULT_FILES)}}
            for name in RESULT_FILES[:-1]:
                results_io.write_table_atomic(getattr(self, name.split(".")[0]), d / name, meta)
            show = [c for c in self.ranked.columns
                    if c in ("search.rank", "sample_id", "disc.total", "status")
                    or c.startswith(("param.", "disc."))]
            summary = {"record": meta, "mode_probabilities": self.mode_probabilities,
                       "fit": self.fit, "evidence": self.evidence.to_dict("records"),
                       "categorical_probabilities": self.categorical_probabilities,
                       "intervals": self.intervals.to_dict("records"),
                       "ranked": self.ranked[show].to_dict("records")}
            results_io.write_json_atomic(_jsonable(summary), d / "inverse.json")
        return d


#: the files of an inverse-search result folder, written as a set (inverse.json last)
RESULT_FILES = ("all.parquet", "ranked.parquet", "posterior.parquet", "intervals.parquet",
                "inverse.json")


def _normal(obj):
    """``obj`` as its JSON text gives it back (how a saved record compares)."""
    return json.loads(results_io._dumps(_jsonable(obj)))


def check_destination(directory, config_hash, observation, *, overwrite: bool = False) -> None:
    """Refuse (fallsweep.results.ResultsError, one line) to write an inverse result into
    ``directory`` when it holds a sweep's run, or the result of another observation or config
    (``config_hash``: SweepConfig.hash(); ``observation``: Observation.to_dict() or an
    Observation) unless ``overwrite``.  A missing or empty folder, or one holding the result of
    the same observation and config, passes.  ``fallsweep inverse`` calls it before searching."""
    d = Path(directory)
    if hasattr(observation, "to_dict"):
        observation = observation.to_dict()
    if d.exists() and not d.is_dir():
        raise results_io.ResultsError(f"{d}: not a folder; give another case name or "
                                      f"--output-dir")
    if (d / "run.json").exists() or (d / "chunks").is_dir() or (d / "results.parquet").exists():
        raise results_io.ResultsError(
            f"{d}: holds a sweep's run (run.json, chunks or results.parquet): an inverse result "
            f"is not written into it; use another case name or --output-dir")
    present = [n for n in RESULT_FILES if (d / n).is_file()]
    if not present or overwrite:
        return
    old = None
    for name in ("inverse.json", *RESULT_FILES[:-1]):
        if name not in present:
            continue
        try:
            old = (json.loads((d / name).read_text(encoding="utf-8"))["record"]
                   if name.endswith(".json") else results_io.read_record(d / name))
        except (OSError, ValueError, KeyError, TypeError, results_io.ResultsError):
            continue
        if isinstance(old, dict) and "config_hash" in old:
            break
        old = None
    how = ("use another case name or --output-dir, or --overwrite (overwrite=True) to replace "
           "it")
    if old is None:
        raise results_io.ResultsError(
            f"{d}: holds an inverse result ({', '.join(present)}) whose observation and config "
            f"cannot be read, so it is not replaced silently; {how}")
    if old.get("config_hash") != config_hash:
        raise results_io.ResultsError(
            f"{d}: holds the inverse result of another config ({old.get('config_hash')}, this "
            f"search is {config_hash}); refusing to overwrite it: {how}")
    if _normal((old.get("inverse") or {}).get("observation")) != _normal(observation):
        raise results_io.ResultsError(
            f"{d}: holds the inverse result of another observation (config {config_hash} is "
            f"the same); refusing to overwrite it: {how}")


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

def _default_batch(cfg: SweepConfig, falls: int, rounds: int = 1) -> int:
    """The config's chunk_size; for "auto": CPU_BATCH on a CPU, else up to GPU_CHUNK_MAX, and
    never more than one round's share of ``falls`` (``rounds`` CEM rounds: a GPU batch as large
    as the budget would leave the refinement a single round)."""
    if isinstance(cfg.chunk_size, int):
        return cfg.chunk_size
    cap = CPU_BATCH if jax.default_backend() == "cpu" else GPU_CHUNK_MAX
    return max(1, min(cap, -(-falls // max(1, rounds))))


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
                   accept_threshold: float | None = None, posterior: str = "likelihood",
                   ess_target: float = ESS_TARGET, nuisance=True, progress: bool = False,
                   devices="all", ray_address: str | None = None) -> InverseResult:
    """Search the prior for the falls that best reproduce ``observation``.

    observation: an Observation, its table (dict) or a file (fallsweep.inverse.observation).
    space: the prior: a SweepConfig, a config file, preset name or config dict whose ``space``
        table is the prior and whose subject/environment/simulation are the scene; or, when
        ``config`` is given, a bare space table {parameter: spec} that replaces the config's.
    budget: total number of simulated falls.  method: "cem", "sobol", "random" or "grid"
    (fallsweep.inverse.proposal).  seed: seed of every sampling step.  top_k: rows of ``ranked``.
    unknown_facing: discrepancy invariant to left/right mirroring.  batch_size: falls per
    compiled call (default: the config's chunk_size, or CPU_BATCH on a CPU).  rounds: CEM rounds
    (default: min(MAX_ROUNDS, batches)).  elite_fraction: CEM elites.  posterior:
    "likelihood" (default) or "abc" (fallsweep.inverse.posterior); ess_target: the likelihood
    rule's effective sample size; accept_fraction / accept_threshold: the ABC rule.  nuisance:
    True (default), False or a table of specs (module docstring).  A result whose best fall
    does not explain the evidence warns (FitWarning) and says so in ``fit``.
    progress: one line per round on stderr.  devices /
    ray_address: where the chunks run, as for fallsweep.sweep.run_sweep (every local device by
    default; the ranked table does not depend on it).
    Raises fallsweep.errors.InputError, a ValueError (one line naming the argument or field),
    on bad input."""
    t_start = time.perf_counter()
    obs = resolve_observation(observation)
    cfg = resolve_config(space, config)
    check_mode_labels(cfg.space, "space.mode")     # a near-miss of walk_off/push/jump: refused
    check_search(cfg, obs)          # the user's prior sweeps something (before the nuisance)
    o = check_options(dict(budget=budget, method=method, seed=seed, top_k=top_k,
                           unknown_facing=unknown_facing, batch_size=batch_size, rounds=rounds,
                           elite_fraction=elite_fraction, accept_fraction=accept_fraction,
                           accept_threshold=accept_threshold, posterior=posterior,
                           ess_target=ess_target, nuisance=nuisance))
    added = sorted(nuisance_specs(cfg, o["nuisance"]))
    cfg = search_config(cfg, o["nuisance"])
    check_modes(cfg.space, "space")         # overlapping modes, labels without rules: warned
    budget, seed, top_k = o["budget"], o["seed"], o["top_k"]
    elite_fraction, accept_fraction = o["elite_fraction"], o["accept_fraction"]
    rom = cfg.simulation.rom_set
    specs = {k: dict(v) for k, v in cfg.space.items()}
    marginals = [Marginal.of(k, v, rom) for k, v in specs.items() if spec_kind(v) != "fixed"]

    if method == "cem":
        n_rounds = MAX_ROUNDS if rounds is None else check_int("rounds", rounds)
        batch = check_int("batch_size", batch_size or _default_batch(cfg, budget, n_rounds))
        sizes = round_sizes(budget, batch, n_rounds)
    else:
        batch = check_int("batch_size", batch_size or _default_batch(cfg, budget))
        sizes = [budget]
    n_steps = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    if ray_address is not None:
        sc = Placement(None, cluster=scaleout.RayExecutor(ray_address, cfg, n_steps))
    else:
        sc = Placement(_engine(cfg), devices=scaleout.resolve_devices(devices))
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
    gauss, probs = prior_state(marginals)
    proposal = Proposal(marginals, "prior")
    mode_m = next((m for m in marginals if m.name == "mode"), None)
    stratified = method == "cem" and mode_m is not None and len(mode_m.levels) >= 2
    others = [m for m in marginals if m.name != "mode"]
    stratum = ({str(lev): Proposal(others, "gauss", *prior_state(others))
                for lev in mode_m.levels} if stratified else {})
    grid_ranges = None
    if method == "grid":
        try:
            rows0, grid_ranges = grid_specs(specs, marginals, budget, rom)
        except InputError as exc:
            if not added:
                raise
            raise InputError(f"{exc} (with the nuisance parameters {', '.join(added)}; "
                             f"nuisance = false grids the prior as written)") from None
        sizes = [len(rows0)]
        proposal = Proposal(marginals, "uniform", gauss=grid_ranges)
    try:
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
            usable = so_far[usable_rows(so_far)]
            dt = time.perf_counter() - t0
            timing.append(dt)
            if progress:
                best = usable["disc.total"].min() if len(usable) else float("nan")
                print(f"round {r + 1}/{len(sizes)}: {n_sim} falls in {dt:.1f} s, best "
                      f"D = {best:.3g}", file=sys.stderr)
            if stratified and r < len(sizes) - 1:
                for lev, prev in list(stratum.items()):
                    sub = usable[usable["param.mode"].astype(str) == lev]
                    n_el = max(min(MIN_ELITES, len(sub)), math.ceil(elite_fraction * len(sub)))
                    elites = sub.sort_values("disc.total", kind="stable").head(n_el)
                    if len(elites):
                        stratum[lev] = refit(others, prev.gauss, prev.probs, elites)
                proposal = Stratified(mode_m, stratum)
            elif method == "cem" and r < len(sizes) - 1:
                n_el = max(min(MIN_ELITES, len(usable)), math.ceil(elite_fraction * len(usable)))
                elites = usable.sort_values("disc.total", kind="stable").head(n_el)
                prev_g = gauss if proposal.kind == "prior" else proposal.gauss
                prev_p = probs if proposal.kind == "prior" else proposal.probs
                proposal = refit(marginals, prev_g, prev_p, elites) if len(elites) else proposal
    finally:
        if sc.cluster is not None:
            sc.cluster.close()

    table = pd.concat(tables, ignore_index=True)
    flagged = table["status"].isin(FLAGGED_STATUS).to_numpy()
    logw = log_weights(table, marginals, proposals, [len(t) for t in tables])
    table["search.flagged"] = flagged
    table["search.log_weight"] = logw
    if o["posterior"] == "abc":
        post, eps = abc_posterior(table, logw, accept_fraction=accept_fraction,
                                  accept_threshold=accept_threshold)
        tau = float("nan")
    else:
        post, info = likelihood_posterior(table, logw, ess_target=o["ess_target"])
        eps, tau = float("nan"), info["tau"]
    table["search.accepted"] = table["sample_id"].isin(post["sample_id"]).to_numpy()
    ranked = rank_candidates(table, top_k)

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
    evidence = []
    if mode_m is not None and o["posterior"] == "likelihood" and len(post):
        prior_m = {str(lev): float(np.exp(mode_m.prior_logpdf([lev])[0]))
                   for lev in mode_m.levels}
        evidence = mode_evidence(table, info["log_omega"], prior_m,
                                 info["mode_tau"] or tau).to_dict("records")
    fit = fit_check(table, obs)
    if not fit["explained"]:
        warnings.warn(fit["message"], FitWarning, stacklevel=2)
    ranking = ranking_check(evidence) if evidence else {}
    if ranking and not ranking["settled"] and fit["explained"]:
        warnings.warn(ranking["message"], RankingWarning, stacklevel=2)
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
            "posterior": o["posterior"],
            "accept": {**({"rule": "likelihood", "tau": tau, "ess_target": o["ess_target"],
                           "sd_scale": math.sqrt(tau) if math.isfinite(tau) else None,
                           "mode_tau": info["mode_tau"], "tau_by_mode": info["tau_by_mode"],
                           "mode_ess": info["mode_ess"]}
                          if o["posterior"] == "likelihood" else
                          {"rule": "threshold" if accept_threshold is not None else "quantile",
                           "accept_fraction": accept_fraction, "min_accepted": MIN_ACCEPTED,
                           "eps": eps}),
                       "n_accepted": int(len(post)),
                       "ess": float(w.sum() ** 2 / np.sum(w ** 2)) if w.size else 0.0},
            "evidence": evidence,
            "fit": fit,
            "ranking": ranking,
            "stratified": bool(stratified),
            "nuisance": added,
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
