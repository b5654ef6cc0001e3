"""Seed Table 6: peak head impact force of five Hybrid III standing falls.

Experiment: Hajiaghamemar, Seidi, Ferguson, Caccese (2015) Ann Biomed Eng 43:2143, as tabulated by
the seed (Pascoletti et al. 2019, Table 6), mean +- SD in kN; seed model values from the same
table.  Each scenario is a small sweep around its nominal set-up (configs/validation/*.toml), so
the simulated value is a mean +- SD comparable with the experiment's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fallsweep.config import VALIDATION_DIR

#: the validation set-ups, shipped inside the package (fallsweep/presets/validation/*.toml,
#: the repository's configs/validation/; decision K1)
CONFIG_DIR = VALIDATION_DIR


@dataclass(frozen=True)
class Scenario6:
    number: int
    name: str
    exp_mean_kN: float
    exp_sd_kN: float
    seed_model_kN: float


#: seed Table 6 (experimental values from Hajiaghamemar et al. 2015).
TABLE6 = (
    Scenario6(1, "backward, hip flexion", 22.8, 2.1, 22.9),
    Scenario6(2, "backward, no hip flexion", 14.9, 4.6, 14.83),
    Scenario6(3, "forward, knee flexion", 20.3, 3.7, 21.46),
    Scenario6(4, "forward, no knee flexion", 21.6, 6.1, 24.0),
    Scenario6(5, "lateral, left upper arm deactivated", 17.1, 2.2, 18.6),
)


def config_path(n: int) -> Path:
    return CONFIG_DIR / f"scenario{n}.toml"


def run_table6(n_samples: int | None = None, duration_s: float | None = None, output_dir=None,
               overrides=(), progress: bool = False) -> tuple[pd.DataFrame, dict]:
    """Run the five scenarios; returns (summary table, {scenario: results table})."""
    from fallsweep.body.anthropometry import Subject, segment_table
    from fallsweep.config import load_config
    from fallsweep.sweep import run_sweep

    rows, tables = [], {}
    for sc in TABLE6:
        ov = list(overrides)
        if n_samples is not None:
            ov += [f"n_samples={n_samples}", f"chunk_size={n_samples}"]
        if duration_s is not None:
            ov += [f"simulation.duration_s={duration_s}"]
        cfg = load_config(config_path(sc.number), ov)
        stale_run_removed(output_dir, cfg)
        df = run_sweep(cfg, output_dir=output_dir, progress=progress)
        tables[sc.number] = df
        good = df[df["status"].isin(["ok", "not_at_rest"])]
        f = good["injury.head.peak_force_N"].to_numpy() / 1e3
        # the other reading of "peak head force" (Hajiaghamemar et al. do not say which they
        # measured, shared/reference/injury-dummy-contact.md 6): head mass x its peak proper
        # acceleration, i.e. the peak of every non-gravity force on the head (floor and neck)
        s = cfg.subject
        m_head = float(segment_table(Subject(s.stature_m, s.mass_kg, s.sex)).loc["head", "mass_kg"])
        ma = m_head * 9.81 * good["injury.head.peak_acc_g"].to_numpy() / 1e3
        v_head = good["impact.head.vertical_speed_mps"].to_numpy(float)
        mean, sd = float(np.mean(f)) if f.size else np.nan, float(np.std(f, ddof=1)) if f.size > 1 else np.nan
        err = 100.0 * (mean - sc.exp_mean_kN) / sc.exp_mean_kN
        rows.append(dict(
            scenario=sc.number, description=sc.name,
            experiment_kN=sc.exp_mean_kN, experiment_sd_kN=sc.exp_sd_kN,
            seed_model_kN=sc.seed_model_kN,
            seed_error_pct=100.0 * (sc.seed_model_kN - sc.exp_mean_kN) / sc.exp_mean_kN,
            fallsweep_kN=mean, fallsweep_sd_kN=sd, fallsweep_error_pct=err,
            fallsweep_ma_kN=float(np.mean(ma)) if ma.size else np.nan,
            fallsweep_ma_error_pct=(100.0 * (float(np.mean(ma)) - sc.exp_mean_kN) / sc.exp_mean_kN
                                    if ma.size else np.nan),
            within_1sd=bool(abs(mean - sc.exp_mean_kN) <= sc.exp_sd_kN),
            first_impact=good["impact.first_segment"].mode().iat[0] if len(good) else "none",
            head_impact_speed_mps=float(good["impact.head.speed_mps"].mean()) if len(good) else np.nan,
            head_vertical_speed_mps=float(np.mean(v_head)) if len(good) else np.nan,
            head_alone_kN=head_alone_kN(m_head, float(np.mean(v_head))) if len(good) else np.nan,
            hic15=float(good["injury.hic15"].mean()) if len(good) else np.nan,
            n_falls=len(df), n_flagged=int((~df["status"].isin(["ok", "not_at_rest"])).sum()),
        ))
    summary = pd.DataFrame(rows)
    summary["head_alone_error_pct"] = (100.0 * (summary["head_alone_kN"] - summary["experiment_kN"])
                                       / summary["experiment_kN"])
    return summary, tables


def head_alone_kN(m_head_kg: float, v_mps: float) -> float:
    """Peak force (kN) of the head alone, a free mass ``m_head_kg`` meeting the floor at the
    vertical speed ``v_mps`` on the head's environment law (the 49 CFR 572.32 head-drop law,
    fallsweep.body.contacts.ENVIRONMENT_CONTACT; fallsweep.physics.segment_drop
    .point_mass_impact, 2 us steps).  Where a fall's head peak exceeds it, the rest of the body
    loaded the head through the neck during the head's own impact (bench/RESULTS.md "Where
    the Table 6 error comes from")."""
    from fallsweep.body.contacts import ENVIRONMENT_CONTACT
    from fallsweep.physics.segment_drop import point_mass_impact

    if not np.isfinite(v_mps) or v_mps <= 0:
        return float("nan")
    _, f, _, _ = point_mass_impact(ENVIRONMENT_CONTACT, m_head_kg, v_mps, dt=2e-6, t_max=0.02)
    return float(np.max(f)) / 1e3


def mean_abs_error_pct(summary: pd.DataFrame, column: str = "fallsweep_error_pct") -> float:
    """Mean |error| (%) over the scenarios of ``column``: the fall's head peak
    (``fallsweep_error_pct``), or ``head_alone_error_pct``, the table if every head met the floor
    alone at the model's mean vertical head speed.  The latter is what a neck that passes no
    axial load during the head's impact would give at unchanged head speeds: the most an
    axially compliant neck could change (decision V6)."""
    return float(np.mean(np.abs(summary[column])))


def stale_run_removed(output_dir, cfg) -> bool:
    """Validation checks the code that runs: a run folder of this suite (``<output_dir>/<name>``)
    left by another config, another source commit, uncommitted source or other package
    versions is removed (it would be refused, or resumed with stale rows), so the sweep starts
    afresh.  Returns whether it removed one."""
    import json
    import shutil
    from pathlib import Path

    from fallsweep.results import run_record

    if output_dir is None:
        return False
    run_dir = Path(output_dir).expanduser() / cfg.name
    if not run_dir.exists():
        return False
    now = run_record(cfg)
    try:
        old = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        old = None
    src_old, src_now = (old or {}).get("source") or {}, now.get("source") or {}
    stale = (not isinstance(old, dict) or old.get("config_hash") != now["config_hash"]
             or old.get("versions") != now["versions"]
             or src_old.get("commit") != src_now.get("commit")
             or bool(src_old.get("dirty")) or bool(src_now.get("dirty")))
    if stale:
        shutil.rmtree(run_dir)
    return stale
