"""The user's path against the engine, same process, same program (issue 14 item 6).

For N quickstart falls in chunks of ``--chunk`` (default N: one chunk): (a) the rollouts alone
(one chunk: Engine.dispatch of inputs built beforehand, blocked on; several: Engine.refill over
the chunks, the lanes refilled as in a sweep; warm: after a first call), (b) ``run_sweep`` of the same falls
in this process (sampling, inputs by columns, rollouts, results table, Parquet; warm program),
(c) ``fallsweep run`` of the same config as a whole fresh process with a warm persistent
compilation cache.  Reports steps/s of each and the ratios to (a).

    python bench/end_to_end.py --falls 8192 --duration 1.0          # appends to bench/RESULTS.md
    python bench/end_to_end.py --falls 256 --duration 0.2 --no-write
    python bench/end_to_end.py --falls 32768 --chunk 8192 --duration 2.5 --no-write
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fallsweep import _jaxenv  # noqa: E402,F401

import jax  # noqa: E402

from fallsweep import space as space_mod  # noqa: E402
from fallsweep.config import load_config  # noqa: E402
from fallsweep.engine import Engine, chunk_rows  # noqa: E402
from fallsweep.sweep import run_sweep  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--falls", type=int, default=8192)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--chunk", type=int, default=0, help="falls per chunk (0: all in one)")
    ap.add_argument("--backend", default="mjx", choices=("mjx", "native"))
    ap.add_argument("--repeats", type=int, default=2, help="timed runs of each path (best of)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    n = args.falls
    chunk = args.chunk or n
    sets = [f"n_samples={n}", f"chunk_size={chunk}", f"simulation.duration_s={args.duration}",
            f"backend={args.backend}"]
    cfg = load_config("quickstart", sets)
    n_steps = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    steps = n * n_steps
    out = Path(tempfile.mkdtemp(prefix="fs-e2e-"))

    eng = Engine.of(cfg)
    rows = space_mod.sample(cfg.space, cfg.plan, n, cfg.seed, cfg.simulation.rom_set)
    n_chunks = -(-n // chunk)

    def rollouts_alone(ns):
        if n_chunks == 1:
            jax.block_until_ready(eng.dispatch(rows, n, ns))
            return
        queue = [(i, chunk_rows(rows, i, chunk)) for i in range(n_chunks)]
        for _ in eng.refill(lambda: queue.pop(0) if queue else None, chunk, ns):
            pass

    t0 = time.perf_counter()
    rollouts_alone(n_steps)                                    # compile + first run
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        rollouts_alone(n_steps)
        best = min(best, time.perf_counter() - t0)
    t_inputs = time.perf_counter()
    eng.scenario.inputs(rows)
    inputs_s = time.perf_counter() - t_inputs
    rollouts_sps = steps / best

    sweep_s = float("inf")
    for k in range(args.repeats):
        t0 = time.perf_counter()
        run_sweep(cfg, output_dir=out / f"inproc{k}", progress=False)
        sweep_s = min(sweep_s, time.perf_counter() - t0)

    cmd = [sys.executable, "-m", "fallsweep.cli", "run", "quickstart", "--quiet",
           "--output-dir", str(out / "cli")] + [a for s in sets for a in ("--set", s)]
    cli_s = float("inf")
    for k in range(args.repeats):
        shutil.rmtree(out / "cli", ignore_errors=True)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)})
        cli_s = min(cli_s, time.perf_counter() - t0)
    shutil.rmtree(out, ignore_errors=True)

    dev = str(jax.devices()[0]) if args.backend == "mjx" else f"native, {os.cpu_count()} cores"
    lines = [
        f"## End to end vs rollouts, {dt.date.today().isoformat()}",
        "",
        f"- machine: {platform.node()}, {os.cpu_count()} CPU cores, {dev}, JAX "
        f"{jax.__version__} on {jax.default_backend()}",
        f"- command: `python bench/end_to_end.py --falls {n} --chunk {chunk} --duration "
        f"{args.duration} --backend {args.backend} --repeats {args.repeats}`",
        f"- falls: {n} quickstart pushes, {n_chunks} chunk(s) of {chunk}, {n_steps} largest steps each "
        f"({steps:.3g} steps); first call incl. compile {compile_s:.1f} s (not counted)",
        "",
        "| path | wall s | steps/s | x rollouts |",
        "|---|---|---|---|",
        f"| rollouts alone ({'Engine.dispatch' if n_chunks == 1 else 'Engine.refill'}, warm, best of {args.repeats}) | {best:.2f} | {rollouts_sps:.3g} | 1 |",
        f"| run_sweep in process (warm program, best of {args.repeats}) | {sweep_s:.2f} | {steps / sweep_s:.3g} | "
        f"{best / sweep_s:.2f} |",
        f"| `fallsweep run` whole process (warm cache, best of {args.repeats}) | {cli_s:.2f} | {steps / cli_s:.3g} | "
        f"{best / cli_s:.2f} |",
        "",
        f"Inputs of the {n} falls built by columns in {inputs_s:.3f} s.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    print(json.dumps({"rollouts_s": best, "run_sweep_s": sweep_s, "cli_s": cli_s,
                      "inputs_s": inputs_s, "compile_s": compile_s}))
    if not args.no_write:
        with open(ROOT / "bench" / "RESULTS.md", "a") as fh:
            fh.write("\n" + text)


if __name__ == "__main__":
    main()
