"""MJX (float32) against native (float64) on the quickstart's falls, what users read (issue 15).

    python bench/engines_agreement.py [--n 256] [--out bench/engines_agreement.json]

Both engines run the same sampled falls (configs/quickstart.toml) on their default stepping;
per fall the relative difference of the head peak force and HIC15 (falls with a head impact
above 1 kN), and the agreement of the final posture label and status; median and 90th
percentile.  Falls are chaotic after impacts, so single falls may part; the distributions
(mean, 5/50/95 % quantiles of the head peak) are compared too.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fallsweep import space as space_mod  # noqa: E402
from fallsweep.config import load_config  # noqa: E402
from fallsweep.engine import Engine  # noqa: E402


def _table(n: int, backend: str):
    p = Path(__file__).resolve().parents[1] / "configs" / "quickstart.toml"
    cfg = load_config(p, [f"n_samples={n}", f"chunk_size={n}", f"backend={backend}"])
    eng = Engine.of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    t0 = time.perf_counter()
    df = eng.run_chunk(rows, n, int(round(cfg.simulation.duration_s / cfg.simulation.dt_s)))
    return df, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--out", default=str(Path(__file__).with_name("engines_agreement.json")))
    a = ap.parse_args(argv)
    m, tm = _table(a.n, "mjx")
    c, tc = _table(a.n, "native")
    hit = (c["injury.head.peak_force_N"] > 1e3) & (m["injury.head.peak_force_N"] > 1e3)
    rel = lambda col: np.abs(m[col][hit] / c[col][hit] - 1.0) * 100  # noqa: E731
    q = lambda x: {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),  # noqa: E731
                   "max": float(np.max(x))}
    dist = lambda df: {k: float(v) for k, v in zip(  # noqa: E731
        ("mean", "q5", "q50", "q95"),
        [df["injury.head.peak_force_N"].mean()]
        + list(df["injury.head.peak_force_N"].quantile([0.05, 0.5, 0.95])))}
    out = dict(n=a.n, n_head_impacts=int(hit.sum()), wall_s=dict(mjx=tm, native=tc),
               head_peak_rel_diff_pct=q(rel("injury.head.peak_force_N")),
               hic15_rel_diff_pct=q(rel("injury.hic15")),
               label_agreement=float((m["final.label"] == c["final.label"]).mean()),
               status_agreement=float((m["status"] == c["status"]).mean()),
               head_peak_dist_N=dict(mjx=dist(m), native=dist(c)),
               steps_accepted_median=dict(mjx=float(m["steps.accepted"].median()),
                                          native=float(c["steps.accepted"].median())))
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
