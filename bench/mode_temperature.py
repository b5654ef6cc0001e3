"""Mode probabilities of an inverse-recovery survey under other temperature rules (issue 17).

Reads the scored falls that ``bench/inverse_recovery.py --tables-dir DIR`` writes (one
``<case>.parquet`` and ``<case>.json`` per case) and recomputes, on exactly those falls, the
mode probabilities of the likelihood rule (fallsweep.inverse.posterior) with the temperature
one tau across all modes chosen for an effective sample size of 10 (the rule before
decision P8, ESS_TARGET), 5 or 3, and at tau = 2 and tau = 1 (the declared uncertainties),
and the shares of the posterior table that ``likelihood_posterior`` gives by default (P8:
tau = 1 between the modes, tempered within each).  Printed per case, then per rule: the cases
whose true mode ranks first and the Brier score of the mode probabilities; then, for the
earlier rule (one tau for an ESS of 10) and the default, the 90 % intervals given the true
mode (fallsweep.inverse.posterior.credible_intervals) that contain the truth, and their
median width as a share of the prior (initial conditions; the nuisance parameters' truths are
the stated subject, friction 0.5 and stiffness scale 1, as bench/inverse_recovery.py takes them).

    python bench/mode_temperature.py DIR
"""

from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fallsweep.inverse.posterior import (credible_intervals, effective_size,  # noqa: E402
                                         likelihood_posterior, rule_shares, usable_rows)
from inverse_recovery import ACTIVE, PRIOR, SUBJECT  # noqa: E402

RULES = ("ess10", "ess5", "ess3", "tau2", "tau1", "default")


def shares(table: pd.DataFrame, levels, rule: str):
    """(tau, {mode: probability}, ESS) of ``rule`` on ``table``'s usable falls."""
    ok = usable_rows(table)
    d = table["disc.total"].to_numpy(float)
    lw = table["search.log_weight"].to_numpy(float)
    if rule == "default":
        post, info = likelihood_posterior(table, lw)
        w, lab = post["search.weight"].to_numpy(float), post["param.mode"].astype(str).to_numpy()
        return info["tau"], {m: float(w[lab == m].sum()) for m in levels}, info["mode_ess"]
    if rule.startswith("ess"):
        tau = likelihood_posterior(table, lw, ess_target=float(rule[3:]), mode_tau=None)[1]["tau"]
    else:
        tau = float(rule[3:])
    lab = table["param.mode"].astype(str).to_numpy()
    p = rule_shares(d[ok], lw[ok], lab[ok], levels, {"rule": "likelihood", "mode_tau": tau})
    return tau, p, effective_size(lw[ok] - d[ok] / (2.0 * tau))


def coverage(table: pd.DataFrame, row: dict, mode: str, mode_tau):
    """[(parameter, inside, width share or NaN)] of the 90 % intervals given ``mode``."""
    post, _ = likelihood_posterior(table, table["search.log_weight"].to_numpy(float),
                                   mode_tau=mode_tau)
    nuis = {"stature_m": row.get("stature_m", SUBJECT["stature_m"]),
            "mass_kg": row.get("mass_kg", SUBJECT["mass_kg"]),
            "friction": 0.5, "ground_stiffness_scale": 1.0}
    names = [p for p in (*ACTIVE[mode], *nuis) if f"param.{p}" in post.columns]
    ranges = {p: tuple(PRIOR[p]["range"]) for p in names if p in PRIOR}
    iv = credible_intervals(post, names, [mode], ranges).set_index(["parameter", "given_mode"])
    out = []
    for p in names:
        r = iv.loc[(p, mode)]
        if np.isfinite(r["q05"]):
            true = row.get(p, nuis.get(p))
            out.append((p, bool(r["q05"] <= true <= r["q95"]), float(r["width_share"])))
    return out


def main():
    levels = ("walk_off", "push", "jump")
    score = {r: [0, 0.0, 0] for r in RULES}
    cov = {"ess10": [], "default": []}
    for f in sorted(glob.glob(str(Path(sys.argv[1]) / "*.parquet"))):
        case = Path(f).stem
        row = json.loads(Path(f).with_suffix(".json").read_text())["truth"] or {}
        truth = row.get("mode")
        table = pd.read_parquet(f)
        for r, mt in (("ess10", None), ("default", 1.0)):
            if truth in levels:
                c = coverage(table, row, truth, mt)
                cov[r] += c
                print(f"  intervals {r}: " + " ".join(f"{p}{'+' if i else '-'}" for p, i, _ in c))
        print(case, "truth", truth)
        for r in RULES:
            tau, p, ess = shares(table, levels, r)
            print(f"  {r:6s} tau {tau:6.2f} ESS {ess:5.1f} " +
                  " ".join(f"{m} {p[m]:.3f}" for m in levels))
            if truth in levels:
                s = score[r]
                s[0] += max(p, key=p.get) == truth
                s[1] += sum((p[m] - (m == truth)) ** 2 for m in levels)
                s[2] += 1
    for r, (first, brier, n) in score.items():
        if n:
            print(f"{r:6s} true mode first {first} of {n}, Brier {brier / n:.3f}")
    for r, c in cov.items():
        if c:
            ic = [x for x in c if x[0] in PRIOR]
            print(f"intervals {r}: truth inside {sum(x[1] for x in c)} of {len(c)} "
                  f"({np.mean([x[1] for x in c]):.1%}); initial conditions "
                  f"{sum(x[1] for x in ic)} of {len(ic)}, median width "
                  f"{np.median([x[2] for x in ic]):.1%} of the prior")


if __name__ == "__main__":
    main()
