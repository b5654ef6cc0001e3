"""Mode probabilities of an inverse-recovery survey under other temperature rules (issue 17).

Reads the scored falls that ``bench/inverse_recovery.py --tables-dir DIR`` writes (one
``<case>.parquet`` and ``<case>.json`` per case) and recomputes, on exactly those falls, the
mode probabilities of the likelihood rule (fallsweep.inverse.posterior) with the temperature
tau chosen for an effective sample size of 10 (the default, ESS_TARGET), 5 or 3, and at
tau = 2 and tau = 1 (the declared uncertainties).  Printed per case, then per rule: the cases
whose true mode ranks first and the Brier score of the mode probabilities.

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

from fallsweep.inverse.posterior import effective_size, likelihood_posterior, usable_rows  # noqa: E402

RULES = ("ess10", "ess5", "ess3", "tau2", "tau1")


def shares(table: pd.DataFrame, levels, rule: str):
    """(tau, {mode: probability}, ESS) of ``rule`` on ``table``'s usable falls."""
    ok = usable_rows(table)
    d = table["disc.total"].to_numpy(float)
    lw = table["search.log_weight"].to_numpy(float)
    if rule.startswith("ess"):
        tau = likelihood_posterior(table, lw, ess_target=float(rule[3:]))[1]["tau"]
    else:
        tau = float(rule[3:])
    lo = np.where(ok, lw - (d - d[ok].min()) / (2.0 * tau), -np.inf)
    w = np.exp(lo - lo[ok].max())
    w /= w.sum()
    lab = table["param.mode"].astype(str).to_numpy()
    return tau, {m: float(w[lab == m].sum()) for m in levels}, effective_size(lo)


def main():
    levels = ("walk_off", "push", "jump")
    score = {r: [0, 0.0, 0] for r in RULES}
    for f in sorted(glob.glob(str(Path(sys.argv[1]) / "*.parquet"))):
        case = Path(f).stem
        truth = (json.loads(Path(f).with_suffix(".json").read_text())["truth"] or {}).get("mode")
        table = pd.read_parquet(f)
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


if __name__ == "__main__":
    main()
