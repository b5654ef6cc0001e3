"""Replay one fall of a results table: the same program, the same inputs, its full trajectory.

``replay(table, row)`` re-simulates row ``row`` (0-based position) of a results table written by
``fallsweep run`` (``results.parquet``) or by the inverse search (``all.parquet`` /
``ranked.parquet``), and checks that the replayed row equals the table's row column by column,
bit for bit.  It can, because:

* the inputs are rebuilt from the row's ``param.*`` columns (Parquet keeps the sampled float64
  values exactly) by the same ``Scenario`` of the run's recorded config;
* the fall is simulated in a batch of the run's chunk size, with the same neighbours in the same
  lanes (for a sweep table: the rows of its chunk, padded like ``run_sweep`` pads; for an
  inverse table, whose simulation order is not the table's, copies of the row: lanes are
  independent of their neighbours, which ``tests/test_sweep.py`` checks);
* the physics program is the sweep's own ``chunk_advance`` (fallsweep.physics.batch), whose
  attempt budget and stop time are arguments, so advancing to each frame time in turn and
  reading the state in between is bit-for-bit the sweep's single call (a stop never cuts a
  step: each fall's adaptive steps are the same); the trajectory is read off the carried
  state (``State.last``: the last step's sample), not from a second, differently compiled
  program; frames fall where the clock first passes each ``every`` largest steps of time.

The backend must be the run's (a CPU and a GPU disagree in the last bits, and chaos makes them
diverge after impacts); a different backend is a one-line error.

Before simulating, ``replay`` checks that the row is what it claims to be (a mismatch is a
one-line ReplayError): the table's recorded ``config_hash`` is the hash of its recorded config
(an edited record, or a fallsweep that reads the config otherwise, is refused); a sweep table's
rows are the run's samples in order (row ``r`` of the run is ``sample_id`` r, so the chunk and
its lanes are the sweep's), and their ``param.*`` values are exactly (float64) the samples the
recorded config's plan draws for those ``sample_id``s; an inverse table's ``sample_id``s are
unique, the first round's rows are exactly the prior's draws, and every row's parameters are
inside the prior, with the fixed ones at their value and the mode rules applied.

Limitation, float32 inputs: the inputs are rebuilt from the float64 ``param.*`` columns, but
the Scenario rounds every input to float32 (for the float64 native backend too: its C code
takes the same float32 leaves), so two values that round to the same float32 simulate the
same fall, and the bit-for-bit check of the results cannot see an input changed below float32
resolution (about 1e-7 relative).  The plan check above compares the float64 values and closes
that gap for sweep tables and an inverse search's first round; later inverse rounds (CEM
proposals, not re-drawn here) are checked against the prior's support only
(``Replay.inputs_checked`` says which check a row had).  Simulating the native backend's inputs
in float64 would change native tables, and is not done.  A table of the native
backend (``backend = "native"``) is replayed by it (fallsweep.physics.native.
rollouts_native_recorded: the same per-lane C stepping, the records folded in the sweep's
blocks).
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from fallsweep import results as results_io
from fallsweep.config import load_config
from fallsweep.engine import Engine, pad_rows
from fallsweep.space import apply_mode_semantics
from fallsweep.backends import BACKEND_NAMES, backend_of
from fallsweep.physics.status import FLAGGED_STATUS
from fallsweep.results import results_frame


class ReplayError(ValueError):
    """A table or row that cannot be replayed (one line naming the file or the field)."""


#: the trajectory is sampled every REPLAY_EVERY largest steps of time by default (4.9 ms)
REPLAY_EVERY = 10


@dataclass
class Replay:
    """One replayed fall.

    table_row / replayed_row: the row as stored and as replayed (same columns);
    mismatches: the columns that differ (empty: bit for bit the same);
    traj: numpy arrays with a leading time axis (``time_s``, ``qpos``, ``qvel``, ``xipos``,
    ``com_vel``, ``ang_vel``, ``head_xmat``, ``env_force_N``, ``env_depth_m``, ``self_force_N``,
    ``floor_depth_m``), the first sample being the initial state;
    scenario / config / lane_inputs: what built the fall (``lane_inputs`` are the FallInputs of
    this fall, numpy, without a batch axis)."""

    source: str
    row: int
    table_row: pd.Series
    replayed_row: pd.Series
    mismatches: list
    traj: dict
    config: object
    scenario: object
    lane_inputs: object
    dt: float
    record: dict = field(default_factory=dict)
    #: how the row's inputs were checked against its run ("plan": exactly the recorded plan's
    #: samples; "support": inside the prior, see the module docstring)
    inputs_checked: str = ""

    @property
    def exact(self) -> bool:
        return not self.mismatches

    def check(self) -> "Replay":
        """Raise ReplayError unless the replayed row equals the table's row exactly."""
        if self.mismatches:
            cols = ", ".join(self.mismatches[:5])
            raise ReplayError(f"{self.source} row {self.row}: replay differs in "
                              f"{len(self.mismatches)} column(s): {cols}")
        return self

    def frame_at(self, t_s: float) -> int:
        """Index of the trajectory sample nearest to time ``t_s`` (clipped to the record)."""
        t = self.traj["time_s"]
        if not np.isfinite(t_s):
            return len(t) - 1
        return int(np.clip(np.searchsorted(t, t_s), 0, len(t) - 1))

    def key_times(self) -> dict:
        """Times (s) of the key frames: start, first contact (the first impact of a segment
        not in the initial support), peak head force (NaN if the head never touched), rest (or
        the end of the simulation)."""
        r = self.table_row
        firsts = [float(r[c]) for c in r.index
                  if c.startswith("impact.") and c.endswith(".first_contact_s")
                  and np.isfinite(r[c])]
        t_end = float(self.traj["time_s"][-1])
        rest = float(r.get("rest.time_s", np.nan))
        return {"start": 0.0,
                "first contact": min(firsts) if firsts else np.nan,
                "peak head force": float(r.get("impact.head.peak_time_s", np.nan))
                if float(r.get("impact.head.peak_force_N", 0.0)) > 0 else np.nan,
                "rest": rest if np.isfinite(rest) and rest < t_end else t_end}


def _same(a, b) -> bool:
    if isinstance(a, (float, np.floating)) or isinstance(b, (float, np.floating)):
        try:
            fa, fb = float(a), float(b)
        except (TypeError, ValueError):
            return False
        return (np.isnan(fa) and np.isnan(fb)) or fa == fb
    return a == b


def _samples_of(df: pd.DataFrame) -> pd.DataFrame:
    """The sampling-plan rows (parameter names as columns) behind table rows."""
    cols = {"sample_id": df["sample_id"].to_numpy(np.int64)}
    for c in df.columns:
        if c.startswith("param."):
            cols[c[len("param."):]] = df[c].to_numpy()
    return pd.DataFrame(cols)


def load_table(path) -> tuple[pd.DataFrame, dict, Path]:
    """(table, run record, file) of a results table; ``path`` may be a run folder.  A table of
    an inverse result must be of one save with the other files of its folder
    (fallsweep.results.check_result_set): the remains of an interrupted save are an error."""
    p = Path(path)
    if p.is_dir():
        for name in ("results.parquet", "ranked.parquet", "all.parquet"):
            if (p / name).exists():
                p = p / name
                break
        else:
            unfinished = (p / "run.json").exists() or (p / "chunks").is_dir()
            raise ReplayError(f"{path}: no results.parquet, ranked.parquet or all.parquet in it"
                              + ("; the sweep has not finished: run it again to resume"
                                 if unfinished else ""))
    if not p.exists():
        raise ReplayError(f"{path}: no such results table")
    df, rec = results_io.read_table(p)
    if "config" not in rec:
        raise ReplayError(f"{p}: no fallsweep run record in its metadata (not a results table)")
    rs = rec.get("result_set")
    files = rs.get("files") if isinstance(rs, dict) else None
    if isinstance(files, list) and files:
        try:
            results_io.check_result_set(p.parent, [str(f) for f in files],
                                        "run `fallsweep inverse` again to rewrite it")
        except results_io.ResultsError as exc:
            raise ReplayError(str(exc)) from None
    return df, rec, p


def pick_row(table, spec: str) -> int:
    """Row of the unflagged fall with the largest ``COLUMN`` (``COLUMN:min``: smallest)."""
    df, _, path = load_table(table)
    col, _, how = spec.partition(":")
    if col not in df.columns:
        raise ReplayError(f"pick: no column {col!r} in {path}")
    if how not in ("", "max", "min"):
        raise ReplayError(f"pick: expected COLUMN, COLUMN:max or COLUMN:min, got {spec!r}")
    if not pd.api.types.is_numeric_dtype(df[col]) or pd.api.types.is_bool_dtype(df[col]):
        values = df[col].dropna()
        if pd.api.types.is_bool_dtype(df[col]):
            kind = "true/false"
        else:
            kind = f"text, e.g. {str(values.iloc[0])[:40]!r}" if len(values) else "empty"
        numeric = [c for c in ("injury.head.peak_force_N", "landing.pelvis.distance_m")
                   if c in df.columns]
        hint = f", e.g. {numeric[0]}" if numeric else ""
        raise ReplayError(f"pick: column {col!r} is not numeric ({kind}); --pick takes a "
                          f"numeric column{hint}")
    ok = df[~df["status"].isin(FLAGGED_STATUS)][col].astype(float)
    ok = ok[np.isfinite(ok)]
    if ok.empty:
        raise ReplayError(f"pick: no unflagged row with a finite {col!r} in {path}")
    return int(np.flatnonzero(df.index == (ok.idxmin() if how == "min" else ok.idxmax()))[0])


def _row_backend(df: pd.DataFrame, rec: dict, row: int) -> str | None:
    """The backend of an inverse search's replicate that simulated ``row`` (None: the
    config's; fallsweep.inverse.search, ``replicate_backends``)."""
    reps = (rec.get("inverse") or {}).get("replicates") or []
    if "search.replicate" not in df.columns or not reps:
        return None
    r = int(df["search.replicate"].iloc[row])
    return reps[r].get("backend") if 0 <= r < len(reps) else None


def replay(table, row: int, *, every: int = REPLAY_EVERY, progress: bool = False) -> Replay:
    """Re-simulate row ``row`` of the results table ``table`` (path or run folder) and return
    its :class:`Replay` (trajectory sampled every ``every`` steps)."""
    df, rec, path = load_table(table)
    if not isinstance(row, (int, np.integer)) or not 0 <= int(row) < len(df):
        raise ReplayError(f"row: expected an integer in 0..{len(df) - 1}, got {row!r}")
    if not isinstance(every, (int, np.integer)) or every < 1:
        raise ReplayError(f"every: expected an integer >= 1, got {every!r}")
    row = int(row)
    # the JAX platform the table was made on ("platform"; records before 2026-12-16 kept it
    # under "backend", beside config.backend); the native backend runs the same on any host
    platform = rec.get("platform")
    if platform is None and rec.get("backend") not in (None, *BACKEND_NAMES):
        platform = rec.get("backend")
    # an inverse search's replicate may have run on another backend (replicate_backends)
    backend = _row_backend(df, rec, row) or rec.get("config", {}).get("backend", "mjx")
    try:
        impl = backend_of(backend)
    except ValueError as exc:
        raise ReplayError(f"{path}: {exc}") from None
    if impl.platform_bound and platform is not None and platform != impl.platform():
        raise ReplayError(f"{path}: simulated with {impl.label} on {platform!r}, this process "
                          f"runs it on {impl.platform()!r}; replay on the run's platform")
    try:
        cfg = load_config(rec["config"])
    except ValueError as exc:
        raise ReplayError(f"{path}: its recorded config is not valid here ({exc})") from None
    _check_config_hash(path, rec, cfg)
    if backend != cfg.backend:
        cfg = load_config(cfg, [f"backend={backend}"])
    inverse = "inverse" in rec
    if inverse:
        chunk = int(rec["inverse"].get("batch_size", rec.get("chunk_size_resolved", 1)))
        rows = _samples_of(df.iloc[[row]])
        rows = apply_mode_semantics(rows).reset_index(drop=True)
        batch = pd.concat([rows] * chunk, ignore_index=True)
        lane = 0
    else:
        chunk = int(rec.get("chunk_size_resolved") or len(df))
        i = row // chunk
        part = _samples_of(df.iloc[i * chunk:(i + 1) * chunk]).reset_index(drop=True)
        batch = pad_rows(part, chunk)
        rows = part
        lane = row - i * chunk
    checked = _check_rows(path, df, rec, cfg, row, inverse, chunk)
    n_steps = int(rec.get("n_steps") or round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    engine = Engine.of(cfg)
    sc = engine.scenario
    inputs = sc.inputs(batch)
    lane_inputs = jax.tree_util.tree_map(lambda a: np.asarray(a)[lane], inputs)
    dt = float(cfg.simulation.dt_s)
    res, out = engine.recorded(inputs, n_steps, lane, every, progress)
    res = {k: np.asarray(v)[: len(rows)] for k, v in res.items()}
    frame = results_frame(rows.reset_index(drop=True), res, sc)
    replayed = frame.iloc[lane]
    stored = df.iloc[row]
    cols = [c for c in frame.columns if c in df.columns and c != "sample_id"]
    mismatches = [c for c in cols if not _same(stored[c], replayed[c])]

    return Replay(str(path), row, stored, replayed, mismatches, out, cfg, sc, lane_inputs, dt,
                  rec, checked)


def _check_config_hash(path, rec: dict, cfg) -> None:
    """The table's recorded config_hash is its recorded config's (ReplayError otherwise)."""
    recorded = rec.get("config_hash")
    if not isinstance(recorded, str):
        raise ReplayError(f"{path}: its run record has no config_hash; cannot tell which config "
                          f"made the table")
    if cfg.hash() != recorded:
        made_by = (rec.get("versions") or {}).get("fallsweep")
        raise ReplayError(f"{path}: its recorded config hashes to {cfg.hash()}, not to the "
                          f"recorded config_hash {recorded}: the record was edited, or this "
                          f"fallsweep reads the config otherwise than the one that made it"
                          + (f" ({made_by})" if made_by else ""))


def _py(x):
    """A NumPy scalar as the Python value it holds (for messages)."""
    return x.item() if isinstance(x, np.generic) else x


def _plan_rows(cfg, a: int, b: int) -> pd.DataFrame:
    """Rows a..b-1 of the recorded config's sampling plan, as run_sweep draws them."""
    from fallsweep import space as space_mod

    args = (cfg.space, cfg.plan, cfg.n_samples, cfg.seed, cfg.simulation.rom_set)
    plan = getattr(space_mod, "SamplePlan", None)
    if plan is not None:                     # chunk by chunk, without the rows before a
        return plan(*args).rows(a, b).reset_index(drop=True)
    return space_mod.sample(*args).iloc[a:b].reset_index(drop=True)


def _same_params(path, where: str, got: pd.DataFrame, want: pd.DataFrame, what: str) -> None:
    """``got`` (a table's rows, param.* columns) holds exactly ``want``'s parameters."""
    names = [c for c in want.columns if c != "sample_id"]
    extra = sorted(c[len("param."):] for c in got.columns
                   if c.startswith("param.") and c[len("param."):] not in names)
    missing = [n for n in names if f"param.{n}" not in got.columns]
    if extra or missing:
        raise ReplayError(f"{path} {where}: its parameters ({', '.join(extra + missing)}) are "
                          f"not those of {what}")
    for n in names:
        a, b = got[f"param.{n}"].to_numpy(), want[n].to_numpy()
        if a.dtype == object or b.dtype == object:
            bad = np.flatnonzero(a.astype(str) != b.astype(str))
        else:
            a, b = a.astype(np.float64), b.astype(np.float64)
            bad = np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))))
        if bad.size:
            j = int(bad[0])
            sid = int(got["sample_id"].iloc[j])
            raise ReplayError(f"{path} {where}: param.{n} = {_py(a[j])!r} of sample_id {sid} "
                              f"is not {what}'s {_py(b[j])!r}: the row is not of this run")


def _check_rows(path, df: pd.DataFrame, rec: dict, cfg, row: int, inverse: bool,
                chunk: int) -> str:
    """The row's sample_id and inputs are those of its run (module docstring); returns
    Replay.inputs_checked."""
    from fallsweep import space as space_mod

    if "sample_id" not in df.columns:
        raise ReplayError(f"{path}: no sample_id column (not a fallsweep results table)")
    ids = df["sample_id"].to_numpy()
    sid = int(ids[row])
    where = f"row {row} (sample_id {sid})"
    if not inverse:
        i = row // chunk
        a, b = i * chunk, min((i + 1) * chunk, len(df))
        expect = np.arange(a, b)
        if not np.array_equal(ids[a:b], expect):
            j = int(np.flatnonzero(ids[a:b] != expect)[0])
            raise ReplayError(f"{path} {where}: row {a + j} holds sample_id {int(ids[a + j])}, "
                              f"not {a + j}: the table is not the sweep's own in sample order "
                              f"(filtered, sorted or merged); replay the run's results.parquet")
        n_plan = cfg.n_falls
        if b > n_plan:
            raise ReplayError(f"{path} {where}: the recorded config's plan has {n_plan} "
                              f"samples, the table {len(df)} rows: the table is not of this run")
        _same_params(path, where, df.iloc[a:b], _plan_rows(cfg, a, b),
                     "the recorded config's plan")
        return f"plan: sample {sid} of the recorded config's plan (float64, exact)"
    if len(np.unique(ids)) != len(ids):
        raise ReplayError(f"{path}: sample_id {sid} or another appears twice: not the rows of "
                          f"one inverse search")
    inv = rec.get("inverse") or {}
    specs = {k: dict(v) for k, v in cfg.space.items()}
    one = df.iloc[[row]]
    sizes = inv.get("round_sizes") or []
    method = inv.get("method")
    if sizes and method in ("cem", "sobol", "random") and sid < int(sizes[0]):
        plan = "sobol" if method in ("cem", "sobol") else "random"
        # the first round: each replicate's own draws in turn, on its own seed (records
        # before issue 34: one search on the seed)
        start, seed, n0 = 0, int(inv.get("seed", 0)), int(sizes[0])
        for a in inv.get("replicates") or []:
            n_r = int((a.get("round_sizes") or [0])[0])
            if sid < start + n_r:
                seed, n0 = int(a["seed"]), n_r
                break
            start += n_r
        first = space_mod.sample(specs, plan, n0, seed, cfg.simulation.rom_set)
        _same_params(path, where, one, first.iloc[[sid - start]].reset_index(drop=True),
                     "the prior's first-round draw")
        return f"plan: draw {sid} of the search's first round (float64, exact)"
    samples = _samples_of(one).reset_index(drop=True)
    ruled = apply_mode_semantics(samples)
    _same_params(path, where, one, ruled, "the mode rules applied to it")
    off = space_mod.inactive_in(samples["mode"].iloc[0]) if "mode" in samples.columns else ()
    for name, spec in specs.items():
        if name in off:
            continue                           # at its default: checked with the mode rules
        v = samples[name].iloc[0] if name in samples.columns else None
        kind = space_mod.spec_kind(spec)
        ok = v is not None
        if ok and kind == "fixed":
            ok = v == spec["value"]
        elif ok and kind == "values":
            ok = v in spec["values"]
        elif ok:
            p = space_mod.parameter(name, cfg.simulation.rom_set)
            lo, hi = space_mod.spec_support(spec, p)
            ok = not isinstance(v, str) and lo <= float(v) <= hi
        if not ok:
            raise ReplayError(f"{path} {where}: param.{name} = {_py(v)!r} is outside the "
                              f"recorded prior ({spec}): the row is not of this search")
    return "support: inside the recorded prior, mode rules applied (a CEM proposal's draw)"


def write_outputs(rp: Replay, out_dir, *, video: str | None = "gif") -> dict:
    """Everything ``fallsweep replay`` writes for one replayed fall, into ``out_dir``:
    ``final.png`` (side and top view), ``keyframes.png``, ``fall.gif`` / ``fall.mp4``,
    ``forces.png``, ``candidate.xml`` (MJCF with keyframes start / final),
    ``trajectory.parquet`` and ``replay.json`` (source, row, exact, mismatching columns, and
    ``injury_risk``: injury_summary of the row).  Returns {name: path}."""
    from fallsweep.viz import plots, render

    out = Path(out_dir)
    files = {"final": render.final_posture(rp, out / "final.png"),
             "keyframes": render.key_frames(rp, out / "keyframes.png")}
    if video:
        files["animation"] = render.animation(rp, out / f"fall.{video}")
    import matplotlib.pyplot as plt

    fig = plots.contact_forces(rp)
    files["forces"] = plots.save_figure(fig, out / "forces.png")
    plt.close(fig)
    files["mjcf"] = render.write_mjcf(rp, out / "candidate.xml")
    files["trajectory"] = results_io.write_table_atomic(trajectory_frame(rp),
                                                        out / "trajectory.parquet",
                                                        {"source": rp.source, "row": rp.row})
    summary = {"source": rp.source, "row": rp.row, "sample_id": int(rp.table_row["sample_id"]),
               "exact": rp.exact, "mismatches": rp.mismatches,
               "key_times_s": rp.key_times(), "files": {k: str(v) for k, v in files.items()},
               "injury_risk": injury_summary(rp.table_row)}
    results_io.write_json_atomic(summary, out / "replay.json")
    files["summary"] = out / "replay.json"
    return files


def injury_summary(row: pd.Series) -> dict:
    """The injury-risk interpretation of a table row for replay.json: ``lines`` (printable,
    fallsweep.injury.interpret) and ``values`` (its ``risk.*`` columns; null where NaN)."""
    from fallsweep import injury

    vals = injury.row_risks(row)
    return {"lines": injury.interpret(row),
            "values": {k: (v if np.isfinite(v) else None) for k, v in vals.items()}}


def trajectory_frame(rp: Replay) -> pd.DataFrame:
    """The replayed trajectory as a flat table: time, root, joint angles (deg), segment CoM
    positions and environment contact forces."""
    from fallsweep.body.segments import TREE_ORDER

    tr = rp.traj
    cols = {"time_s": tr["time_s"]}
    for i, a in enumerate("xyz"):
        cols[f"root.{a}_m"] = tr["qpos"][:, i]
    for i, a in enumerate(("qw", "qx", "qy", "qz")):
        cols[f"root.{a}"] = tr["qpos"][:, 3 + i]
    for i, name in enumerate(rp.scenario.model.dof_names):
        cols[f"joint.{name}_deg"] = np.degrees(tr["qpos"][:, 7 + i])
    for g, seg in enumerate(TREE_ORDER):
        for i, a in enumerate("xyz"):
            cols[f"{seg}.{a}_m"] = tr["xipos"][:, g, i]
        cols[f"{seg}.env_force_N"] = tr["env_force_N"][:, g]
    return pd.DataFrame(cols)
