"""``fallsweep validate [--full]``: the validation table and its checks.

1. Seed Table 6 (fallsweep.validation.table6) on the certified floor: the ground contact of the
   49 CFR 572.32 head drop, the same for all five scenarios, nothing tuned to Table 6
   (``TABLE6_GROUND_STIFFNESS_SCALE`` = 1, decision V3, which withdrew V1's 0.5).
2. Head drop of 49 CFR 572.32 (376 mm, 225-275 g) with the default ground contact.
3. Convergence (``--full``): scenario 4's nominal fall on the adaptive step against fixed steps
   of 2^-16 s; MJX vs MuJoCo C on it (the seven-fall study is bench/convergence.py).
4. Falls from 3 m (seed Fig. 6) and 6 m: a gait step leaving the edge by toe-catch (the feet at
   the edge, the body pitching over it) and by step-off (the swing leg into the void), both on
   the anchored-stance start (fallsweep.body.stance), and the unbalanced start: landing
   distance, first impact, final posture, against the ballistic estimate d = v sqrt(2h/g) (Cross 2008); the
   launch speed inferred from the landing against the band below 2 m/s where an accident cannot
   be told from a push (Cross 2006).
5. Human checks (issue 16): the default human body's backward and sideways standing falls on
   the default floor against real falls: vertical impact speeds of the pelvis and the head
   (Choi, Wakeling & Robinovitch 2015) and the hip impact force of sideways falls (Lim & Choi
   2020); :data:`HUMAN_REFERENCE`.
6. Neck pendulum of 49 CFR 572.33 (fallsweep.physics.neck_pendulum): the model's human neck
   (seed Table 3, decision D6) in the Hybrid III 50th male's flexion and extension
   certification, against its corridors (decision V5): what Table 6 compares when it puts this
   neck against a dummy's.
Writes ``results/validation/``: table6.csv, head_drop.json, neck_pendulum.csv, height.csv,
human.csv, convergence.csv and a figure per check: table6.png, head_drop.png,
neck_pendulum.png, height.png, human.png.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from fallsweep.validation.table6 import TABLE6, mean_abs_error_pct, run_table6, stale_run_removed

#: V3 (issue 16): Table 6 runs on the certified floor, 1 x K of
#: fallsweep.body.contacts.ENVIRONMENT_CONTACT, the stiffness the 49 CFR 572.32 head drop fixes
#: (240 g, corridor 225-275 g).  V1's 0.5 x K, tuned once against Table 6, gave the very head
#: drop that fixed K 171-173 g, outside its corridor: a floor fitted to one test that fails
#: another it touches is not a result.
TABLE6_GROUND_STIFFNESS_SCALE = 1.0

#: Human checks (``human_falls``): (quantity, unit, published mean, SD, source, which falls).
#: Choi, Wakeling & Robinovitch (2015) J Biomech 48(6):911-920: 25 real falls of older adults in
#: long-term care on video, vertical impact velocity pelvis 2.14 +- 0.63 m/s, head 2.91 +- 0.86
#: m/s (directions pooled; the falls' own protective responses included).  Lim & Choi (2020)
#: Osteoporos Int: hip impact force of sideways falls on concrete 4.0 +- 1.7 kN (fall direction
#: had no effect).  Copied from shared/reference/validation-data.md section 4.
HUMAN_REFERENCE = (
    ("pelvis vertical impact speed", "m/s", 2.14, 0.63, "Choi et al. 2015", "backward+sideways"),
    ("head vertical impact speed", "m/s", 2.91, 0.86, "Choi et al. 2015", "backward+sideways"),
    ("hip impact force", "kN", 4.0, 1.7, "Lim & Choi 2020", "sideways"),
)

#: What a body without protective responses reaches in the same falls, per quantity of
#: :data:`HUMAN_REFERENCE` (None where no source gives one).  Choi, Wakeling & Robinovitch 2015
#: (abstract): the measured vertical impact velocities "are 38 %, 28 %, and 4 % lower,
#: respectively [pelvis, head, hand], than predictions from an inverted pendulum model"
#: (``PASSIVE_SHORTFALL``), so the passive pendulum of their falls gives pelvis 2.14 / 0.62 =
#: 3.45 m/s and head 2.91 / 0.72 = 4.04 m/s (computed).  The published means include the
#: fallers' own responses, which a passive model lacks (decision V6).
PASSIVE_SHORTFALL = (0.38, 0.28, None)
PASSIVE_PREDICTION = tuple(None if short is None else mean / (1 - short)
                           for (_, _, mean, *_), short in zip(HUMAN_REFERENCE, PASSIVE_SHORTFALL))
HUMAN_CONFIGS = ("human_backward", "human_sideways")

G = 9.81


def head_drop(plot_path: Path | None = None) -> dict:
    """The 49 CFR 572.32 head drop; ``plot_path``: also draw its acceleration pulse there."""
    from fallsweep.body.anthropometry import Subject
    from fallsweep.physics.segment_drop import drop

    h = drop(Subject(1.753, 78.2, "male"), "head", 0.376, dt=1e-4, duration_s=0.02)
    acc_g = np.linalg.norm(h.force_N, axis=1) / h.mass_kg / G
    peak = float(acc_g.max())
    if plot_path is not None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3))
        ax.plot(np.asarray(h.time_s) * 1e3, acc_g, label="fallsweep head")
        ax.axhspan(225, 275, color="C2", alpha=0.2, label="corridor 225-275 g")
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("contact force / head mass (g)")
        ax.set_title("49 CFR 572.32 head drop, 376 mm", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(plot_path, dpi=120)
        plt.close(fig)
    return dict(test="49 CFR 572.32 head drop, 376 mm", peak_g=peak, corridor_g=[225, 275],
                passed=bool(225 <= peak <= 275), head_mass_kg=h.mass_kg)


def neck_pendulum(plot_path: Path | None = None) -> pd.DataFrame:
    """The 49 CFR 572.33 neck pendulum test on the model's (human, seed Table 3) neck, against
    the Hybrid III 50th male's certification corridors (fallsweep.physics.neck_pendulum): one
    row per direction and bounded quantity.  ``plot_path``: rotation and moment histories with
    the corridors of their peaks."""
    from fallsweep.physics import neck_pendulum as npd

    rows, hist = [], {}
    for direction in npd.CORRIDORS:
        hist[direction] = h = npd.run(direction)
        for k, (v, lo, hi, inside) in npd.check(direction, history=h).items():
            rows.append(dict(direction=direction, quantity=k, model=v, corridor_lo=lo,
                             corridor_hi=hi, inside=inside))
    table = pd.DataFrame(rows)
    if plot_path is not None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Rectangle

        fig, axes = plt.subplots(2, 2, figsize=(8, 5), sharex=True)
        for j, direction in enumerate(npd.CORRIDORS):
            h, c = hist[direction], npd.CORRIDORS[direction]
            s = 1.0 if direction == "flexion" else -1.0
            for i, (y, key, unit) in enumerate(((s * h.rotation_deg, "rotation", "deg"),
                                                (h.moment_Nm, "moment", "N m"))):
                ax = axes[i, j]
                ax.plot(h.time_s * 1e3, y, label="fallsweep neck (seed Table 3)")
                (t0, t1), (v0, v1) = c[f"{key}_ms"], c[f"{key}_deg" if key == "rotation" else "moment_Nm"]
                ax.add_patch(Rectangle((t0, v0), t1 - t0, v1 - v0, color="C2", alpha=0.3,
                                       label="Hybrid III corridor of the peak"))
                ax.axhline(0.0, color="0.6", lw=0.5)
                ax.set_ylabel(f"{key} ({unit})" if key == "moment" else f"Plane D {key} ({unit})")
                if i == 0:
                    ax.set_title(f"49 CFR 572.33 neck pendulum, {direction}", fontsize=9)
                    ax.legend(fontsize=6)
                else:
                    ax.set_xlabel("time (ms)")
        fig.tight_layout()
        fig.savefig(plot_path, dpi=120)
        plt.close(fig)
    return table


#: how each falls-from-height run leaves the platform, for the printout and the figure
_STARTS = {"gait_step": "toe-catch", "step_off": "step-off", "unbalanced": "unbalanced"}


def _start_name(scenario: str) -> str:
    """``height_gait_step_6m`` -> ``toe-catch``."""
    n = scenario.replace("height_", "").replace("_6m", "")
    return _STARTS.get(n, n.replace("_", " "))


def plot_height(height: pd.DataFrame, path: Path) -> None:
    """Landing distances of the falls from height against the ballistic estimate."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(height))
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.bar(x, height["landing_pelvis_m"], 0.5, yerr=height["landing_pelvis_sd_m"],
           label="fallsweep pelvis landing")
    ax.plot(x, height["ballistic_pelvis_m"], "k_", markersize=24, mew=2,
            label="ballistic, launch speed only")
    names = [_start_name(s) for s in height["scenario"]]
    ax.set_xticks(x, [f"{n}\n{h:g} m" for n, h in zip(names, height["platform_m"])], fontsize=7)
    ax.set_ylabel("distance beyond the edge (m)")
    ax.set_title("Falls from 3 m and 6 m", fontsize=9)
    ax.legend(fontsize=7, loc="lower center")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


#: the falls from height: (config, platform height; None = the config's 3 m)
HEIGHT_RUNS = (("height_gait_step", None), ("height_step_off", None), ("height_unbalanced", None),
               ("height_gait_step", 6.0), ("height_step_off", 6.0), ("height_unbalanced", 6.0))
#: below about 2 m/s of horizontal launch speed a jump, push, throw, dive and accidental fall may
#: be indistinguishable (Cross 2006, J Forensic Sci 51:93; shared/reference/validation-data.md 3)
ACCIDENT_BAND_MPS = 2.0


def _sweep(name: str, n_samples, output_dir, overrides, extra=()):
    """(config, results table) of configs/validation/<name>.toml, ``n_samples`` falls in one
    chunk (None: the file's), the overrides then ``extra`` applied."""
    from fallsweep.config import load_config
    from fallsweep.sweep import run_sweep
    from fallsweep.validation.table6 import CONFIG_DIR

    ov = list(overrides)
    if n_samples is not None:
        ov += [f"n_samples={n_samples}", f"chunk_size={n_samples}"]
    cfg = load_config(CONFIG_DIR / f"{name}.toml", ov + list(extra))
    stale_run_removed(output_dir, cfg)
    return cfg, run_sweep(cfg, output_dir=output_dir, progress=False)



def falls_from_height(n_samples=None, output_dir=None, overrides=()) -> pd.DataFrame:
    from fallsweep.config import load_config
    from fallsweep.validation.table6 import CONFIG_DIR

    rows = []
    for name, height in HEIGHT_RUNS:
        extra = ()
        if height is not None:           # the same start from another height, its own run
            base = load_config(CONFIG_DIR / f"{name}.toml").name
            extra = (f"name={base}_{height:g}m", f"environment.platform_height_m={height}",
                     "simulation.duration_s=2.5")
        cfg, df = _sweep(name, n_samples, output_dir, overrides, extra)
        h = cfg.environment.platform_height_m
        vx = df.get("param.vx_mps", pd.Series(np.zeros(len(df))))
        t_fall = math.sqrt(2 * (h + 0.94) / G)               # pelvis drops ~ h + its height
        ballistic = vx * t_fall
        # the launch speed a forensic engineer would infer from the landing (Cross 2008), and
        # whether it stays in the band where an accident cannot be told from a push (< 2 m/s,
        # Cross 2006; walking speeds reach 1.4 m/s)
        inferred = df["landing.pelvis.distance_m"] / t_fall
        rows.append(dict(
            scenario=name if height is None else f"{name}_{height:g}m", n_falls=len(df),
            platform_m=h, inferred_launch_mps=float(inferred.mean()),
            inferred_within_accident_band=bool(inferred.mean() < ACCIDENT_BAND_MPS),
            launch_speed_mean_mps=float(vx.mean()),
            landing_pelvis_m=float(df["landing.pelvis.distance_m"].mean()),
            landing_pelvis_sd_m=float(df["landing.pelvis.distance_m"].std()),
            final_pelvis_m=float(df["final.pelvis.distance_m"].mean()),
            ballistic_pelvis_m=float(ballistic.mean()),
            first_impact=df["impact.first_segment"].mode().iat[0],
            final_label=df["final.label"].mode().iat[0],
            head_peak_kN=float(df["injury.head.peak_force_N"].mean() / 1e3),
            flagged=int((~df["status"].isin(["ok", "not_at_rest"])).sum())))
    return pd.DataFrame(rows)


def human_falls(n_samples=None, output_dir=None, overrides=()) -> pd.DataFrame:
    """The human checks: one row per :data:`HUMAN_REFERENCE` quantity, the model's mean +- SD
    over the falls where it is defined (the segment hit the floor; flagged falls left out) and
    whether the model mean lies within the published mean +- 1 SD."""
    falls = {}
    for name in HUMAN_CONFIGS:
        _, df = _sweep(name, n_samples, output_dir, overrides)
        falls[name.split("_", 1)[1]] = df[df["status"].isin(["ok", "not_at_rest"])]
    both = pd.concat(falls.values(), ignore_index=True)
    values = (both["impact.lower_torso.vertical_speed_mps"],
              both["impact.head.vertical_speed_mps"],
              falls["sideways"]["impact.lower_torso.peak_force_N"] / 1e3)
    rows = []
    for (quantity, unit, mean, sd, source, which), passive, v in zip(
            HUMAN_REFERENCE, PASSIVE_PREDICTION, values):
        v = v.dropna().to_numpy(float)
        m = float(v.mean()) if len(v) else float("nan")
        rows.append(dict(quantity=quantity, unit=unit, falls=which, n=len(v), model_mean=m,
                         model_sd=float(v.std(ddof=1)) if len(v) > 1 else float("nan"),
                         published_mean=mean, published_sd=sd, source=source,
                         within_1sd=bool(len(v) and abs(m - mean) <= sd),
                         passive_prediction=float("nan") if passive is None else passive))
    return pd.DataFrame(rows)


def plot_human(human: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(human), figsize=(3.0 * len(human), 3.0))
    for ax, (_, r) in zip(np.atleast_1d(axes), human.iterrows()):
        ax.errorbar([0], [r.published_mean], yerr=[r.published_sd], fmt="o", capsize=6,
                    label=r.source)
        ax.errorbar([1], [r.model_mean], yerr=[0 if np.isnan(r.model_sd) else r.model_sd],
                    fmt="s", capsize=6, color="C3", label=f"fallsweep (n={r.n})")
        ticks = ["published", "fallsweep"]
        if np.isfinite(r.passive_prediction):
            ax.plot([2], [r.passive_prediction], "^", color="C2",
                    label="passive pendulum (Choi 2015)")
            ticks.append("passive\npendulum")
        ax.set_xticks(range(len(ticks)), ticks, fontsize=7)
        ax.set_xlim(-0.6, len(ticks) - 0.4)
        ax.set_ylabel(f"{r.quantity} ({r.unit})", fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle("Human checks: standing falls of the default body", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def convergence(output_dir=None, overrides=()) -> pd.DataFrame:
    """Scenario 4 nominal fall on the adaptive step against fixed steps of 2^-16 s (the
    reference of bench/convergence.py); MJX vs MuJoCo C on fixed steps (short horizon)."""
    from fallsweep.config import load_config
    from fallsweep.sweep import run_sweep
    from fallsweep.validation.table6 import config_path

    rows = []
    base = ["plan=grid", "space.pitch_deg=2.0", "space.wy_radps=0.8", "chunk_size=1",
            f"space.ground_stiffness_scale={TABLE6_GROUND_STIFFNESS_SCALE}"]
    ref = None
    mjx_vs_c = list(base)
    base = base + list(overrides)
    for label, extra in (("fixed 2^-16 s (reference)", ["simulation.scheme=fixed",
                                                         f"simulation.dt_s={2.0 ** -16}"]),
                         ("adaptive (default)", [])):
        cfg = load_config(config_path(4), base + extra + [
            f"name=conv_{'fixed' if extra else 'adaptive'}"])
        stale_run_removed(output_dir, cfg)
        df = run_sweep(cfg, output_dir=output_dir, progress=False).iloc[0]
        pos = df[[c for c in df.index if c.startswith("final.") and c.endswith(("x_m", "y_m", "z_m"))
                  and not c.startswith("final.root")]].to_numpy(float)
        row = dict(setting=label, head_peak_kN=df["injury.head.peak_force_N"] / 1e3,
                   hic15=df["injury.hic15"], final_label=df["final.label"],
                   steps=int(df["steps.accepted"]) + int(df["steps.rejected"]))
        if ref is None:
            ref = (row, pos)
        else:
            row["head_peak_change_pct"] = 100 * (row["head_peak_kN"] / ref[0]["head_peak_kN"] - 1)
            row["hic15_change_pct"] = 100 * (row["hic15"] / ref[0]["hic15"] - 1)
            row["max_final_position_change_m"] = float(np.abs(pos - ref[1]).max())
        rows.append(row)
    rows.append(engines_agreement(mjx_vs_c))
    return pd.DataFrame(rows)


#: the fixed step of the engines' identity check (the earlier largest step, 2^-11 s)
ENGINES_DT_S = 2.0 ** -11


def engines_agreement(base_overrides, horizon_s: float = 1.5) -> dict:
    """MJX vs MuJoCo C (same laws, fallsweep.physics.reference_c) on scenario 4's nominal fall,
    on the same fixed steps of ENGINES_DT_S (an engine identity check, not a converged
    result): max |qpos| difference over the first ``horizon_s`` and the head peak force of
    each."""
    import jax
    from mujoco import mjx

    from fallsweep import space as space_mod
    from fallsweep.config import load_config
    from fallsweep.physics import dynamics
    from fallsweep.physics.batch import initial_data, rollout_recorded, with_body
    from fallsweep.physics.reference_c import CStepper
    from fallsweep.scenario import scenario_of
    from fallsweep.validation.table6 import config_path

    cfg = load_config(config_path(4), base_overrides)
    sc = scenario_of(cfg)
    # fixed steps of ENGINES_DT_S: an identity check needs a step that resolves the contacts
    # on both engines (the adaptive scheme's largest step, 2^-8 s, does not, decision T13)
    static = sc.static._replace(adaptive=False, dt=ENGINES_DT_S)
    rows = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    inp = dynamics.canonical(jax.tree_util.tree_map(lambda a: a[0], sc.inputs(rows)))
    mx = mjx.put_model(sc.model.mj_model)
    n = int(round(horizon_s / ENGINES_DT_S))
    res, tr = rollout_recorded(static, mx, inp, n, 1, sc.head, sc.torso)
    d0 = initial_data(static, with_body(mx, inp.body), inp)
    st = CStepper(sc.model, inp.params, inp.ctrl, static)
    st.reset(np.asarray(d0.qpos, float), np.asarray(d0.qvel, float))
    q_c, peak_c = [], 0.0
    for _ in range(n):
        q_c.append(st.d.qpos.copy())
        out = st.step()
        peak_c = max(peak_c, float(np.asarray(out.env_force_N)[sc.head]))
    err = float(np.abs(np.array(q_c) - np.asarray(tr.qpos, float)).max())
    return dict(setting=f"MJX vs MuJoCo C, first {horizon_s:g} s", max_qpos_diff=err,
                head_peak_kN=float(np.asarray(res["peak_force"])[sc.head]) / 1e3,
                head_peak_C_kN=peak_c / 1e3)


def plot_table6(summary: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(summary))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(x - 0.27, summary["experiment_kN"], 0.27, yerr=summary["experiment_sd_kN"], label="experiment (Hybrid III)")
    ax.bar(x, summary["seed_model_kN"], 0.27, label="seed model")
    ax.bar(x + 0.27, summary["fallsweep_kN"], 0.27, yerr=summary["fallsweep_sd_kN"], label="fallsweep")
    ax.set_xticks(x, [f"S{n}" for n in summary["scenario"]])
    ax.set_ylabel("peak head force (kN)")
    ax.legend(fontsize=8)
    ax.set_title("Seed Table 6: standing falls")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def validate(full: bool = False, output_dir="results", n_samples=None,
             backend: str | None = None) -> dict:
    """The validation suite into ``<output_dir>/validation/``; its sweeps run on ``backend``
    ("mjx" or "native"; None: the scenario files', mjx) under ``validation/runs/<backend>/``
    (one run folder per backend, so that switching never meets a refused resume)."""
    out = Path(output_dir) / "validation"
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs" / (backend or "mjx")
    bk = [f"backend={backend}"] if backend else []
    n = n_samples if n_samples is not None else (16 if full else 4)
    summary, _ = run_table6(n_samples=n, output_dir=runs, overrides=bk + [
        f"space.ground_stiffness_scale={TABLE6_GROUND_STIFFNESS_SCALE}"])
    summary.to_csv(out / "table6.csv", index=False)
    plot_table6(summary, out / "table6.png")
    drop = head_drop(out / "head_drop.png")
    (out / "head_drop.json").write_text(json.dumps(drop, indent=2))
    neck = neck_pendulum(out / "neck_pendulum.png")
    neck.to_csv(out / "neck_pendulum.csv", index=False)
    height = falls_from_height(n_samples=n, output_dir=runs, overrides=bk)
    height.to_csv(out / "height.csv", index=False)
    plot_height(height, out / "height.png")
    human = human_falls(n_samples=n, output_dir=runs, overrides=bk)
    human.to_csv(out / "human.csv", index=False)
    plot_human(human, out / "human.png")
    report = dict(table6=summary, mae_pct=mean_abs_error_pct(summary),
                  mae_head_alone_pct=mean_abs_error_pct(summary, "head_alone_error_pct"),
                  worst_pct=float(np.max(np.abs(summary["fallsweep_error_pct"]))),
                  head_drop=drop, neck=neck, height=height, human=human)
    if full:
        conv = convergence(output_dir=runs, overrides=bk)
        conv.to_csv(out / "convergence.csv", index=False)
        report["convergence"] = conv
    return report


def print_report(rep: dict) -> None:
    s = rep["table6"]
    print("Seed Table 6, peak head force (kN): experiment | seed model | fallsweep | error %")
    for _, r in s.iterrows():
        print(f"  S{r.scenario} {r.description:38s} {r.experiment_kN:5.1f} +- {r.experiment_sd_kN:3.1f} | "
              f"{r.seed_model_kN:5.2f} ({r.seed_error_pct:+5.1f} %) | {r.fallsweep_kN:5.1f} +- "
              f"{r.fallsweep_sd_kN:4.1f} ({r.fallsweep_error_pct:+6.1f} %) {'within 1 SD' if r.within_1sd else ''}")
    print(f"  mean |error| {rep['mae_pct']:.1f} % (seed 5.3 %), worst {rep['worst_pct']:.1f} % (seed 11 %)")
    if "mae_head_alone_pct" in rep:
        print(f"  if every head met the floor alone at its fall's speed: mean |error| "
              f"{rep['mae_head_alone_pct']:.1f} % (the most a neck that passes no axial load "
              f"could change, decision V6)")
    print("  the same as head mass x peak acceleration (kN): "
          + ", ".join(f"S{r.scenario} {r.fallsweep_ma_kN:.1f} ({r.fallsweep_ma_error_pct:+.0f} %)"
                      for _, r in s.iterrows())
          + f"; mean |error| {np.mean(np.abs(s['fallsweep_ma_error_pct'])):.1f} %")
    if "head_alone_kN" in s.columns:
        print("  the head alone at the same vertical impact speed (kN; a fall above it loads the "
              "head through the neck): " + ", ".join(
                  f"S{r.scenario} {r.head_alone_kN:.1f} at {r.head_vertical_speed_mps:.2f} m/s"
                  for _, r in s.iterrows()))
    d = rep["head_drop"]
    print(f"Head drop 376 mm: {d['peak_g']:.0f} g (corridor 225-275 g): {'pass' if d['passed'] else 'FAIL'}")
    if "neck" in rep:
        print("Neck pendulum, 49 CFR 572.33 (the model's human neck against the Hybrid III "
              "corridors):")
        for direction, g in rep["neck"].groupby("direction", sort=False):
            print(f"  {direction:9s} " + ", ".join(
                f"{r.quantity} {r.model:.1f} ({r.corridor_lo:g}..{r.corridor_hi:g}"
                f"{'' if r.inside else ' OUT'})" for _, r in g.iterrows()))
    print("Falls from 3 m and 6 m:")
    for _, r in rep["height"].iterrows():
        print(f"  {r.scenario:22s} {_start_name(r.scenario):10s} {r.platform_m:g} m  landing (pelvis) {r.landing_pelvis_m:.2f} +- {r.landing_pelvis_sd_m:.2f} m "
              f"from the edge (ballistic {r.ballistic_pelvis_m:.2f}), inferred launch "
              f"{r.inferred_launch_mps:.2f} m/s ({'< ' if r.inferred_within_accident_band else '>= '}"
              f"{ACCIDENT_BAND_MPS:g}, Cross 2006), first impact {r.first_impact}, "
              f"final {r.final_label}, head {r.head_peak_kN:.1f} kN")
    if "human" in rep:
        print("Human checks (default body and floor, standing falls):")
        for _, r in rep["human"].iterrows():
            print(f"  {r.quantity:30s} {r.model_mean:5.2f} +- {r.model_sd:4.2f} {r.unit} "
                  f"(n={r.n}, {r.falls}) | {r.source} {r.published_mean:.2f} +- "
                  f"{r.published_sd:.2f}: {'within 1 SD' if r.within_1sd else 'OUTSIDE'}"
                  + (f" (passive pendulum of the same falls, Choi 2015: {r.passive_prediction:.2f})"
                     if np.isfinite(r.passive_prediction) else ""))
    if "convergence" in rep:
        print("Convergence (scenario 4 nominal):")
        print(rep["convergence"].to_string(index=False))
