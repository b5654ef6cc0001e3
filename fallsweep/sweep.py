"""The sweep shell: configuration -> samples -> chunks of batched falls -> results table.

``run_sweep(config)`` samples the configured space (fallsweep.space), maps each chunk of samples
to batched physics inputs (fallsweep.scenario), runs them through the one compiled batched
rollout (fallsweep.physics.batch.rollouts), turns the reductions into flat, unit-suffixed columns
and writes every chunk atomically to ``<output_dir>/<name>/chunks/`` (fallsweep.results.
ChunkStore), so an interrupted sweep resumes where it stopped; ``results.parquet`` carries the
run record (config, its hash, versions, seeds, backend, device) in its metadata.  Nothing here
runs inside a trace.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from fallsweep import results as results_io
from fallsweep import space as space_mod
from fallsweep.body.anthropometry import Subject
from fallsweep.body.environment import Environment
from fallsweep.body.segments import TREE_ORDER
from fallsweep.config import SweepConfig, load_config
from fallsweep.physics.batch import lower_rollouts
from fallsweep.physics.reductions import STATUS
from fallsweep.posture import LABELS, label_code
from fallsweep.scenario import Scenario

#: chunk size when ``chunk_size = "auto"``: a CPU keeps all its cores busy with 64 falls; on a
#: GPU the chunk is sized from the compiled program's memory (see ``auto_chunk``).
CPU_CHUNK = 64
GPU_CHUNK_MAX = 16384


def environment_of(cfg: SweepConfig) -> Environment:
    e = cfg.environment
    h = e.platform_height_m
    if h is None and "platform_height_m" in cfg.space:
        spec = cfg.space["platform_height_m"]
        h = float(spec.get("value", (spec.get("values") or spec.get("range") or spec.get("grid") or [1.0])[0]))
    return Environment(platform_height_m=h, platform_edge_x_m=e.platform_edge_x_m,
                       wall_x_m=e.wall_x_m, railing=tuple(e.railing) if e.railing else None)


def scenario_of(cfg: SweepConfig) -> Scenario:
    s = cfg.subject
    sc = Scenario(Subject(s.stature_m, s.mass_kg, s.sex), environment_of(cfg),
                  cfg.simulation.dt_s, cfg.simulation.rom_set,
                  locked_dofs=cfg.simulation.locked_dofs,
                  no_contact_segments=cfg.environment.no_contact_segments)
    sc.backend = cfg.backend
    return sc


def memory_per_fall_bytes(sc: Scenario, mx, n_steps: int, probe: int = 256) -> float | None:
    """Device memory per fall of the compiled batched rollout (XLA memory analysis of the
    advance program for a probe batch: arguments + outputs - donated (aliased) buffers +
    temporaries, divided by the batch).  O(1) in n_steps by construction: the number of steps
    is an argument of the program, and the carry holds reductions, not the trajectory."""
    import pandas as pd
    rows = pd.DataFrame({"sample_id": np.arange(probe)})
    inputs = sc.inputs(rows)
    try:
        comp = lower_rollouts(sc.static, mx, inputs, sc.head).compile()
        mem = comp.memory_analysis()
    except Exception:  # pragma: no cover - backends without memory analysis
        return None
    if mem is None:
        return None
    alias = getattr(mem, "alias_size_in_bytes", 0) or 0   # donated state: counted once
    return (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
            - alias) / probe


def auto_chunk(n_falls: int, sc: Scenario | None = None, mx=None, n_steps: int = 1) -> int:
    """CPU: CPU_CHUNK falls.  GPU: as many falls as fit in half of the device memory (from the
    compiled program's memory analysis), at most GPU_CHUNK_MAX.  Native backend: 8 falls per
    core, at least CPU_CHUNK."""
    if sc is not None and getattr(sc, "backend", "mjx") == "native":
        import os
        return max(1, min(max(CPU_CHUNK, 8 * (os.cpu_count() or 1)), n_falls))
    if jax.default_backend() == "cpu":
        return max(1, min(CPU_CHUNK, n_falls))
    chunk = GPU_CHUNK_MAX
    if sc is not None:
        per = memory_per_fall_bytes(sc, mx, n_steps)
        stats = jax.devices()[0].memory_stats() or {}
        limit = stats.get("bytes_limit")
        if per and limit:
            chunk = int(min(GPU_CHUNK_MAX, max(256, 0.5 * limit / per)))
    return max(1, min(chunk, n_falls))


def results_frame(samples: pd.DataFrame, res: dict, sc: Scenario) -> pd.DataFrame:
    """Flat, namespaced, unit-suffixed columns, one row per fall (the ``risk.*`` columns last:
    fallsweep.injury.risk_columns)."""
    n = len(samples)
    cols: dict[str, np.ndarray] = {"sample_id": samples["sample_id"].to_numpy(np.int64)}
    for k in samples.columns:
        if k != "sample_id":
            cols[f"param.{k}"] = samples[k].to_numpy()
    code = np.asarray(res["status"])
    cols["status"] = np.array([STATUS[c] for c in code], dtype=object)
    cols["status_code"] = code.astype(np.int32)
    qpos = np.asarray(res["qpos"], float)
    xipos = np.asarray(res["xipos"], float)
    for i, axis in enumerate("xyz"):
        cols[f"final.root.{axis}_m"] = qpos[:, i]
    for i, axis in enumerate(("qw", "qx", "qy", "qz")):
        cols[f"final.root.{axis}"] = qpos[:, 3 + i]
    for i, name in enumerate(sc.model.dof_names):
        cols[f"final.joint.{name}_deg"] = np.degrees(qpos[:, 7 + i])
    for g, seg in enumerate(TREE_ORDER):
        for i, axis in enumerate("xyz"):
            cols[f"final.{seg}.{axis}_m"] = xipos[:, g, i]
    env = sc.environment
    pelvis = sc.model.segment_index("lower_torso")
    head = sc.head
    on_platform = np.zeros(n, bool)
    plat_h = np.zeros(n)
    if "param.platform_height_m" in cols:
        plat_h = np.asarray(cols["param.platform_height_m"], float)
    elif env.platform_height_m is not None:
        plat_h = np.full(n, env.platform_height_m)
    edge = np.asarray(cols.get("param.platform_edge_x_m", np.full(n, env.platform_edge_x_m)), float)
    has_platform = plat_h > 0
    on_platform = has_platform & (xipos[:, pelvis, 0] < edge)
    surface = np.where(on_platform, plat_h, 0.0)
    torso_xmat = np.asarray(res["torso_xmat"], float)
    lab = np.asarray(label_code(torso_xmat, xipos[:, pelvis, 2] - surface))
    cols["final.label"] = np.array([LABELS[c] for c in lab], dtype=object)
    heading = np.degrees(np.arctan2(torso_xmat[:, 1, 2], torso_xmat[:, 0, 2]))
    cols["final.torso_long_axis_azimuth_deg"] = heading
    peak = np.asarray(res["peak_force"], float)
    tpeak = np.asarray(res["peak_time"], float)
    first = np.asarray(res["first_contact"], float)
    speed = np.asarray(res["contact_speed"], float)
    for g, seg in enumerate(TREE_ORDER):
        cols[f"impact.{seg}.peak_force_N"] = peak[:, g]
        cols[f"impact.{seg}.peak_time_s"] = tpeak[:, g]
        cols[f"impact.{seg}.first_contact_s"] = np.where(np.isinf(first[:, g]), np.nan, first[:, g])
        cols[f"impact.{seg}.speed_mps"] = np.where(np.isinf(first[:, g]), np.nan, speed[:, g])
    fs = np.asarray(res["first_segment"])
    cols["impact.first_segment"] = np.array([TREE_ORDER[i] if i >= 0 else "none" for i in fs], dtype=object)
    cols["injury.head.peak_force_N"] = peak[:, head]
    cols["injury.head.peak_acc_g"] = np.asarray(res["head_peak_acc_g"], float)
    cols["injury.hic15"] = np.asarray(res["hic15"], float)
    cols["injury.hic36"] = np.asarray(res["hic36"], float)
    cols["injury.head.peak_angvel_radps"] = np.asarray(res["head_peak_w"], float)
    cols["injury.bric"] = np.asarray(res["bric"], float)
    # landing (first floor contact of a segment not on the floor at t = 0): head and pelvis
    # positions then, as distance from the platform edge (x beyond it) or from the start point
    t_land = np.asarray(res["landing_time"], float)
    land = np.asarray(res["landing_pos"], float)
    cols["landing.time_s"] = np.where(np.isinf(t_land), np.nan, t_land)
    for j, key in enumerate(("head", "pelvis")):
        xy = np.where(np.isinf(t_land)[:, None], np.nan, land[:, j, :2])
        cols[f"landing.{key}.x_m"] = xy[:, 0]
        cols[f"landing.{key}.y_m"] = xy[:, 1]
        cols[f"landing.{key}.distance_m"] = np.where(has_platform, xy[:, 0] - edge,
                                                     np.linalg.norm(xy, axis=1))
        seg = head if key == "head" else pelvis
        fxy = xipos[:, seg, :2]
        cols[f"final.{key}.distance_m"] = np.where(has_platform, fxy[:, 0] - edge,
                                                   np.linalg.norm(fxy, axis=1))
    cols["rest.time_s"] = np.asarray(res["rest_time"], float)
    cols["sim.max_depth_m"] = np.asarray(res["max_depth"], float)
    cols["sim.max_speed_mps"] = np.asarray(res["max_speed"], float)
    # injury-risk interpretation (fallsweep.injury, decisions I1-I8): element-wise functions of
    # the columns above, so a replayed row reproduces them bit for bit
    from fallsweep.injury import risk_columns
    cols.update(risk_columns(cols))
    return pd.DataFrame(cols)


class SweepInterrupted(RuntimeError):
    """Raised by ``run_sweep(..., stop_after_chunks=k)`` (tests of resume)."""


def run_sweep(config, overrides=(), *, output_dir=None, progress: bool = True,
              stop_after_chunks: int | None = None, devices="all",
              ray_address: str | None = None) -> pd.DataFrame:
    """Run (or resume) a sweep and return its results table (also in results.parquet).

    devices: local devices that run chunks, ``"all"`` (default; one on a one-device host), N
    (the first N) or a list of jax Devices; every device runs whole chunks of the same program,
    so the table does not depend on it (fallsweep.scaleout).  ray_address: run the chunks as
    tasks on that Ray cluster (``"auto"``, ``host:port``, ``ray://...``, ``"local"``) instead."""
    from fallsweep import scaleout

    cfg = config if isinstance(config, SweepConfig) else load_config(config, overrides)
    devs = scaleout.resolve_devices(devices) if ray_address is None else None
    out_root = Path(output_dir if output_dir is not None else cfg.output_dir)
    samples = space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed, cfg.simulation.rom_set)
    n_steps = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    sc = scenario_of(cfg) if ray_address is None else None   # Ray: built in the workers
    cluster = scaleout.RayExecutor(ray_address, cfg, n_steps) if ray_address is not None else None
    try:
        return _run_chunks(cfg, out_root, samples, sc, n_steps, devs, cluster, progress,
                           stop_after_chunks)
    finally:
        if cluster is not None:
            cluster.close()


def _run_chunks(cfg, out_root, samples, sc, n_steps, devs, cluster, progress, stop_after_chunks):
    from fallsweep import scaleout

    n = len(samples)
    run_dir = out_root / cfg.name
    where = cluster.describe() if cluster is not None else {"devices": [str(d) for d in devs]}
    record = results_io.run_record(cfg, {
        "backend": cfg.backend,
        "platform": "cpu" if cfg.backend == "native" else jax.default_backend(),
        "device": "cpu (MuJoCo C, all cores)" if cfg.backend == "native" else str(jax.devices()[0]),
        "n_steps": n_steps, "dt_s": cfg.simulation.dt_s, **where})
    store = results_io.ChunkStore(run_dir, cfg.hash(), record)
    mx = __import__("mujoco").mjx.put_model(sc.model.mj_model) if sc is not None else None
    chunk = store.record.get("chunk_size_resolved")
    if chunk is None:
        if cfg.chunk_size != "auto":
            chunk = min(int(cfg.chunk_size), n)
        else:
            chunk = cluster.auto_chunk(n) if cluster is not None else auto_chunk(n, sc, mx, n_steps)
        store.record["chunk_size_resolved"] = int(chunk)
        results_io.write_json_atomic(store.record, store.record_path)
    n_chunks = -(-n // chunk)
    done = store.done_chunks()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, initial=min(len(done) * chunk, n), unit="fall", desc=cfg.name)
    written = 0
    t_start = time.perf_counter()
    todo = [i for i in range(n_chunks) if i not in done]
    chunks = (cluster.iter_chunks(samples, chunk, todo) if cluster is not None else
              scaleout.iter_local(sc, mx, samples, chunk, n_steps, todo, devs))
    try:
        for i, df, info in chunks:
            store.write_chunk(i, df, info)
            written += 1
            if bar is not None:
                bar.update(len(df))
                el = time.perf_counter() - t_start
                bar.set_postfix(steps_per_s=f"{written * chunk * n_steps / max(el, 1e-9):.3g}")
            if stop_after_chunks is not None and written >= stop_after_chunks and written < len(todo):
                if bar is not None:
                    bar.close()
                raise SweepInterrupted(f"stopped after {written} chunk(s) of {n_chunks}")
    finally:
        chunks.close()
    if bar is not None:
        bar.close()
    return store.assemble({"n_chunks": n_chunks}, n_samples=n)
