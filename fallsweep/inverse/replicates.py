"""Replicate searches: the search noise in the answer, the settled rule and the "auto" budget.

Issue 34: the same question, budget and seed gave opposite verdicts on two machines (another
backend and batch: other CEM rounds, float32 against float64), each with a confident band.  The
bootstrap band of a mode probability (fallsweep.inverse.posterior.mode_bootstrap) resamples the
falls that were simulated; it cannot see the regions the search never reached.  The search
noise is measured as Monte Carlo practice measures it, by independent replicates: R searches
from distinct seeds, the between-replicate spread of their estimates beside the within-run
error (Gelman & Rubin 1992, several independent sequences compared with each other; Vehtari
et al. 2021, the same for rank-normalised R-hat; Owen 2013, "Monte Carlo theory, methods and
examples", ch. 2: independent replicates as the honest error of a complex estimate).

Rules (pure functions of scored tables; fallsweep.inverse.search applies them):

* **Seeds** (:func:`replicate_seeds`): replicate 0 runs on the user's seed (one replicate is the
  search before issue 34), replicate r >= 1 on a word of NumPy's ``SeedSequence(seed,
  spawn_key=(r,))``, the spawned child streams NumPy documents as independent.
* **Replicates' answers** (:func:`replicate_answers`): each replicate's falls weighed by its
  own proposals alone (its own deterministic mixture, fallsweep.inverse.proposal.log_weights),
  under the search's posterior rule: the answer that replicate would have given on its own.
* **Pooled answer**: every fall of every replicate, weighed by the mixture of all their
  proposals (the balance heuristic over every replicate's rounds and strata; multiple
  importance sampling, Veach & Guibas 1995, Owen & Zhou 2000): the point estimates and their
  bootstrap bands as before, on R times the falls.
* **Bands** (:func:`pool_modes`, :func:`pool_intervals`): each mode probability carries the
  replicates' range (``replicate_min`` - ``replicate_max``) beside its bootstrap 5-95 %; the
  answer's band (``band_lo`` - ``band_hi``) is the smallest interval that holds both.  Each
  credible interval likewise: the answer's 90 % band runs from the smallest 5 % quantile of
  the pooled and replicate posteriors to the largest 95 %.  With few replicates the range of
  their estimates is the conservative measure of spread (no distribution is assumed for it).
* **Settled** (:func:`convergence_check`): the mode ranking is settled only when (a) there are
  at least two replicates, (b) every replicate ranks the pooled top mode first, and (c) the
  top mode's band lies above every other mode's band.  Otherwise the search has not
  converged, and the message gives the replicates' first modes and the spread.  Replicates that
  disagree about the first mode are never settled, however narrow each one's bootstrap band.
* **Auto budget** (:func:`auto_verdict`, :func:`stop_reason`): rounds are added until, after
  at least AUTO_MIN_ROUNDS rounds, (1) every replicate's probability of every mode lies within
  AGREE = +-0.05 of the pooled one, and (2) the pooled top mode is the one of the round
  before and its best D fell by less than D_STALL = 2 over the last round: a likelihood ratio
  below e (2 ln B < 2, "not worth more than a bare mention" on Kass & Raftery's 1995 scale);
  or until the next round would pass the cap in falls or in wall time.  The record says which.

Defaults (docs/decisions.md P9, P10): REPLICATES_GPU = 4 replicates on a GPU (the issue's
floor), REPLICATES_CPU = 2 on a CPU, where the budget is small and every replicate must keep
enough falls per round and mode for its CEM to refit (MIN_ELITES); two replicates already
measure disagreement about the first mode, the failure issue 34 measured.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from fallsweep.inverse.posterior import (abc_posterior, credible_intervals, likelihood_posterior,
                                         ranking_check, rule_shares, usable_rows)
from fallsweep.inverse.proposal import log_weights

__all__ = ["REPLICATES_GPU", "REPLICATES_CPU", "AGREE", "D_STALL", "AUTO_MIN_ROUNDS",
           "AUTO_ROUND_FALLS", "AUTO_MAX_FALLS", "AUTO_MAX_WALL_S", "default_replicates",
           "replicate_seeds", "replicate_answers", "mode_spread", "pool_modes",
           "pool_intervals", "convergence_check", "round_summary", "auto_verdict",
           "stop_reason"]

#: replicates by default: on a GPU, and on a CPU (module docstring; decision P9)
REPLICATES_GPU = 4
REPLICATES_CPU = 2
#: the auto budget (decision P10): agreement of the replicates' mode probabilities with the
#: pooled ones, the top mode's best D no longer falling by 2 a round, after this many rounds
AGREE = 0.05
D_STALL = 2.0
AUTO_MIN_ROUNDS = 3
#: falls per replicate and round of the auto budget (rounded up to whole batches of all
#: replicates together)
AUTO_ROUND_FALLS = 64
#: the auto budget's caps unless given: falls (the CPU survey's budget of bench/RESULTS.md; the
#: issue's GPU survey size) and wall time (s)
AUTO_MAX_FALLS = {"cpu": 2048, "gpu": 65536}
AUTO_MAX_WALL_S = {"cpu": 1800.0, "gpu": 600.0}


def default_replicates(platform: str) -> int:
    """REPLICATES_CPU on "cpu", else REPLICATES_GPU."""
    return REPLICATES_CPU if platform == "cpu" else REPLICATES_GPU


def replicate_seeds(seed: int, n: int) -> list[int]:
    """The search seeds of ``n`` replicates (module docstring): ``seed`` first."""
    return [int(seed)] + [int(np.random.SeedSequence(int(seed), spawn_key=(r,))
                              .generate_state(1)[0]) for r in range(1, int(n))]


def _shares(table: pd.DataFrame, lw: np.ndarray, levels, accept: Mapping) -> dict:
    ok = usable_rows(table)
    return rule_shares(table["disc.total"].to_numpy(float)[ok], np.asarray(lw, float)[ok],
                       table["param.mode"].astype(str).to_numpy()[ok], levels, accept)


def _best_by_mode(table: pd.DataFrame, levels) -> dict:
    ok = usable_rows(table)
    d = table["disc.total"].to_numpy(float)
    if not levels:
        return {"any": float(d[ok].min()) if ok.any() else math.inf}
    lab = table["param.mode"].astype(str).to_numpy()
    return {lev: float(d[ok & (lab == lev)].min()) if (ok & (lab == lev)).any() else math.inf
            for lev in levels}


def replicate_answers(table: pd.DataFrame, marginals, states: Sequence, levels, accept: Mapping,
                      *, intervals: dict | None = None) -> list[dict]:
    """Each replicate's own answer (module docstring): ``table`` every scored fall with its
    ``search.replicate``; ``states`` the replicates' SearchStates (fallsweep.inverse.strategy:
    their proposals and round sizes); ``levels`` the modes ([] without a swept mode);
    ``accept`` the posterior rule as the record gives it (``rule`` likelihood with
    ``mode_tau``, or the ABC rule).  ``intervals`` {"names", "ranges", "ess_target",
    "accept_fraction", "accept_threshold"}: also each replicate's credible intervals.

    Returns one dict a replicate: ``replicate``, ``seed``, ``n``, ``n_usable``,
    ``mode_probabilities`` {mode: p} ({} without modes), ``top`` (its first mode, None
    without), ``best_disc`` {mode: smallest D} and ``intervals`` (a DataFrame, when asked)."""
    levels = [str(v) for v in levels]
    rep = table["search.replicate"].to_numpy()
    out = []
    for r, st in enumerate(states):
        sub = table[rep == r].reset_index(drop=True)
        lw = log_weights(sub, marginals, st.proposals, st.sizes) if len(sub) else np.zeros(0)
        probs = _shares(sub, lw, levels, accept) if levels and len(sub) else {}
        finite = {k: v for k, v in probs.items() if math.isfinite(v)}
        a = {"replicate": r, "seed": int(st.seed), "n": int(len(sub)),
             "n_usable": int(usable_rows(sub).sum()) if len(sub) else 0,
             "mode_probabilities": probs,
             "top": max(finite, key=finite.get) if finite else None,
             "best_disc": _best_by_mode(sub, levels) if len(sub) else {}}
        if intervals is not None:
            if accept.get("rule") == "likelihood":
                post, _ = likelihood_posterior(sub, lw, ess_target=intervals["ess_target"])
            else:
                post, _ = abc_posterior(sub, lw, accept_fraction=intervals["accept_fraction"],
                                        accept_threshold=intervals["accept_threshold"])
            a["intervals"] = credible_intervals(post, intervals["names"], levels,
                                                intervals["ranges"])
        out.append(a)
    return out


def mode_spread(reps: Sequence[Mapping], levels) -> dict:
    """{mode: [smallest, largest] of the replicates' probabilities} (finite ones)."""
    out = {}
    for lev in (str(v) for v in levels):
        v = np.asarray([a["mode_probabilities"].get(lev, np.nan) for a in reps], float)
        v = v[np.isfinite(v)]
        out[lev] = [float(v.min()), float(v.max())] if v.size else [math.nan, math.nan]
    return out


def pool_modes(evidence: Sequence[Mapping], reps: Sequence[Mapping]) -> list[dict]:
    """The evidence rows (fallsweep.inverse.posterior.mode_evidence) with the replicates'
    range ``replicate_min`` / ``replicate_max`` and the answer's band ``band_lo`` /
    ``band_hi`` (the bootstrap band and that range together)."""
    spread = mode_spread(reps, [e["mode"] for e in evidence])
    out = []
    for e in evidence:
        lo, hi = spread[str(e["mode"])]
        q05, q95 = float(e["posterior_q05"]), float(e["posterior_q95"])
        out.append({**e, "replicate_min": lo, "replicate_max": hi,
                    "band_lo": float(np.nanmin([q05, lo])), "band_hi": float(np.nanmax([q95, hi]))})
    return out


def pool_intervals(pooled: pd.DataFrame, reps: Sequence[Mapping]) -> pd.DataFrame:
    """The pooled credible intervals with the replicates' spread (``rep_q05_min``,
    ``rep_q50_min``, ``rep_q50_max``, ``rep_q95_max``: over the replicates' own posteriors)
    and the answer's 90 % band ``band_lo`` / ``band_hi`` holding the pooled interval and
    every replicate's."""
    out = pooled.copy()
    key = ["parameter", "given_mode"]
    ivs = [a["intervals"].set_index(key) for a in reps if a.get("intervals") is not None]
    idx = pd.MultiIndex.from_frame(out[key])

    def stack(col):
        if not ivs:
            return np.full((1, len(out)), np.nan)
        return np.stack([iv[col].reindex(idx).to_numpy(float) for iv in ivs])

    q05, q50, q95 = stack("q05"), stack("q50"), stack("q95")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # all-NaN columns give NaN
        out["rep_q05_min"] = np.nanmin(q05, axis=0)
        out["rep_q50_min"] = np.nanmin(q50, axis=0)
        out["rep_q50_max"] = np.nanmax(q50, axis=0)
        out["rep_q95_max"] = np.nanmax(q95, axis=0)
        out["band_lo"] = np.nanmin(np.stack([out["q05"].to_numpy(float),
                                             out["rep_q05_min"].to_numpy(float)]), axis=0)
        out["band_hi"] = np.nanmax(np.stack([out["q95"].to_numpy(float),
                                             out["rep_q95_max"].to_numpy(float)]), axis=0)
    return out


def _fmt_tops(tops) -> str:
    counts: dict = {}
    for t in tops:
        counts[str(t)] = counts.get(str(t), 0) + 1
    return ", ".join(f"{k} {v}" for k, v in counts.items())


def convergence_check(evidence: Sequence[Mapping], reps: Sequence[Mapping]) -> dict:
    """The settled rule (module docstring) on the pooled evidence rows with their bands
    (:func:`pool_modes`) and the replicates' answers.  Returns fallsweep.inverse.posterior.
    ranking_check's keys (``top``, ``probability``, ``band`` now the answer's band,
    ``rival``, ``rival_q95`` now the rival's band top, ``settled``, ``message``) and
    ``replicates`` (R), ``replicate_tops``, ``replicates_agree``, ``bands_separate``,
    ``bootstrap_band``, ``spread`` {mode: [min, max]}; {} without two modes."""
    base = ranking_check(evidence)
    if not base:
        return {}
    ev = pd.DataFrame(evidence)
    top = base["top"]
    tops = [a.get("top") for a in reps]
    agree = len(reps) >= 1 and all(t == top for t in tops)
    row = ev[ev["mode"].astype(str) == top].iloc[0]
    others = ev[ev["mode"].astype(str) != top]
    hi = np.where(np.isfinite(others["band_hi"].to_numpy(float)),
                  others["band_hi"].to_numpy(float), 0.0)
    j = int(np.argmax(hi))
    rival, rival_hi = str(others["mode"].iloc[j]), float(hi[j])
    lo, up = float(row["band_lo"]), float(row["band_hi"])
    separate = bool(math.isfinite(lo) and lo > rival_hi)
    n = len(reps)
    settled = bool(n >= 2 and agree and separate)
    spread = mode_spread(reps, ev["mode"].astype(str).tolist())
    r_lo, r_hi = spread[top]
    p = float(row["posterior"])
    what = (f"{top} {p:.2f} (band {lo:.2f}-{up:.2f}: bootstrap {row['posterior_q05']:.2f}-"
            f"{row['posterior_q95']:.2f}, {n} replicate{'s' if n != 1 else ''} "
            f"{r_lo:.2f}-{r_hi:.2f})")
    if settled:
        msg = (f"the mode ranking holds over {n} replicates and the bootstrap: {what}; "
               f"{rival} at most {rival_hi:.2f}")
    else:
        why = []
        if n < 2:
            why.append("one replicate: the search noise is not measured (replicates >= 2)")
        elif not agree:
            why.append(f"the replicates rank different modes first ({_fmt_tops(tops)})")
        if not separate:
            why.append(f"{rival}'s band reaches {rival_hi:.2f}")
        msg = (f"the mode ranking is not settled: the search has not converged, "
               f"{'; '.join(why)}: {what} (raise the budget or use budget = \"auto\", or add "
               f"evidence)")
    return {**base, "band": [lo, up], "rival": rival, "rival_q95": rival_hi,
            "bootstrap_band": [float(row["posterior_q05"]), float(row["posterior_q95"])],
            "settled": settled, "replicates": n, "replicate_tops": tops,
            "replicates_agree": bool(agree and n >= 2), "bands_separate": separate,
            "spread": spread, "message": msg}


def round_summary(pooled: Mapping, reps: Sequence[Mapping], pooled_best: Mapping) -> dict:
    """What the auto rule reads after a round: the pooled mode probabilities ``pooled``
    ({} without modes), the replicates' answers (:func:`replicate_answers`) and the pooled
    best D by mode (``pooled_best`` {mode or "any": D}).  Returns ``top``, ``top_best_disc``,
    ``max_deviation`` (the largest |replicate - pooled| over modes and replicates; 0 without
    modes), ``replicates`` (each one's probabilities) and ``pooled``."""
    finite = {k: v for k, v in pooled.items() if math.isfinite(v)}
    top = max(finite, key=finite.get) if finite else None
    dev = 0.0
    for a in reps:
        for m, p in pooled.items():
            q = a["mode_probabilities"].get(m, math.nan)
            dev = max(dev, abs(q - p) if math.isfinite(q) and math.isfinite(p) else math.inf)
    best = pooled_best.get(top if top is not None else "any", math.inf)
    return {"top": top, "top_best_disc": float(best), "max_deviation": float(dev),
            "pooled": dict(pooled), "replicates": [dict(a["mode_probabilities"]) for a in reps]}


def auto_verdict(history: Sequence[Mapping], *, agree: float = AGREE, d_stall: float = D_STALL,
                 min_rounds: int = AUTO_MIN_ROUNDS) -> tuple[bool, str]:
    """(converged, why) after the rounds of ``history`` (one :func:`round_summary` a round,
    in order): converged when there are at least ``min_rounds`` rounds, every replicate's
    mode probabilities lie within ``agree`` of the pooled ones, and the top mode, the same as
    the round before, lowered its best D by less than ``d_stall`` over the last round."""
    if len(history) < min_rounds:
        return False, f"{len(history)} of at least {min_rounds} rounds"
    now, before = history[-1], history[-2]
    if not now["max_deviation"] <= agree:
        return False, (f"the replicates' mode probabilities differ from the pooled ones by up "
                       f"to {now['max_deviation']:.3f} (> {agree:g})")
    if now["top"] != before["top"]:
        return False, f"the top mode changed ({before['top']} -> {now['top']})"
    drop = float(before["top_best_disc"]) - float(now["top_best_disc"])
    if not (math.isfinite(now["top_best_disc"]) and drop < d_stall):
        return False, f"the top mode's best D fell by {drop:.3g} (>= {d_stall:g})"
    return True, (f"converged: the replicates' mode probabilities within {agree:g} of the "
                  f"pooled ones (largest difference {now['max_deviation']:.3f}) and the best D "
                  f"of {now['top'] or 'the search'} fell by {max(drop, 0.0):.3g} (< {d_stall:g})"
                  f" in the last round")


def stop_reason(history: Sequence[Mapping], *, falls: int, next_falls: int, max_falls: int,
                elapsed_s: float, last_round_s: float, max_wall_s: float,
                agree: float = AGREE, d_stall: float = D_STALL,
                min_rounds: int = AUTO_MIN_ROUNDS) -> str | None:
    """Why the auto budget stops after the rounds of ``history`` (None: add a round of
    ``next_falls``): "converged: ..." (:func:`auto_verdict`), or the cap in falls (the next
    round would pass ``max_falls``), or the cap in wall time (``elapsed_s`` plus the last
    round's ``last_round_s`` would pass ``max_wall_s``)."""
    ok, why = auto_verdict(history, agree=agree, d_stall=d_stall, min_rounds=min_rounds)
    if ok:
        return why
    if next_falls < 1 or falls + next_falls > max_falls:
        return (f"cap in falls: {falls} simulated, the next round would pass {max_falls} "
                f"(not converged: {why})")
    if elapsed_s + last_round_s > max_wall_s:
        return (f"cap in wall time: {elapsed_s:.0f} s, the next round would pass "
                f"{max_wall_s:g} s (not converged: {why})")
    return None
