"""Wall time of one sweep run locally against the same sweep through a Ray cluster.

    python bench/ray_overhead.py                         # 2-CPU cluster on 127.0.0.1
    python bench/ray_overhead.py --falls 32,128 --chunk 16 --duration 0.5 --repeats 2

Each timed run is the user's command in a fresh process, ``fallsweep run CONFIG`` against
``fallsweep run CONFIG --ray ADDRESS``, into a fresh output folder; both load the compiled chunk
program from the same persistent compilation cache (warmed first, not timed), so the difference
is what Ray adds: connecting, starting worker processes that import JAX and MuJoCo and build the
scenario, shipping rows and tables.  The cluster (one node, ``ray start --head`` on 127.0.0.1,
started once, its start time reported apart) has as many CPUs as the host's cores; every task
takes one CPU.  Appends a section to bench/RESULTS.md (date, machine, command, table, ratios).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fallsweep import _jaxenv  # noqa: E402,F401
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from ray_harness import local_cluster  # noqa: E402  (the tests' one-node cluster)

CONFIG = """\
name = "ray_overhead"
plan = "sobol"
n_samples = {falls}
seed = 5
chunk_size = {chunk}

[simulation]
duration_s = {duration}

[space]
push_force_N = {{ range = [150.0, 450.0] }}
push_azimuth_deg = {{ range = [-20.0, 20.0] }}
push_segment = "upper_torso"
push_t0_s = 0.0
push_duration_s = 0.2
"""


def _run(cfg: Path, out: Path, ray: str | None) -> float:
    cmd = [sys.executable, "-m", "fallsweep.cli", "run", str(cfg), "--output-dir", str(out), "--quiet"]
    if ray:
        cmd += ["--ray", ray]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr[-3000:]}")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--falls", default="32,128", help="sweep sizes, comma-separated")
    ap.add_argument("--chunk", type=int, default=16)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cpus", type=int, default=os.cpu_count() or 2, help="CPUs of the cluster")
    ap.add_argument("--results", default=str(ROOT / "bench" / "RESULTS.md"))
    args = ap.parse_args(argv)
    import pandas as pd
    import ray

    sizes = [int(x) for x in args.falls.split(",")]
    work = Path(tempfile.mkdtemp(prefix="ray-overhead-"))
    rows = []
    t0 = time.perf_counter()
    with local_cluster(num_cpus=args.cpus) as address:
        t_cluster = time.perf_counter() - t0
        for n in sizes:
            cfg = work / f"cfg{n}.toml"
            cfg.write_text(CONFIG.format(falls=n, chunk=args.chunk, duration=args.duration))
            _run(cfg, work / f"warm{n}", None)                     # compile once, cache it
            for r in range(args.repeats):
                local = _run(cfg, work / f"local{n}-{r}", None)
                remote = _run(cfg, work / f"ray{n}-{r}", address)
                a = pd.read_parquet(work / f"local{n}-{r}" / "ray_overhead" / "results.parquet")
                b = pd.read_parquet(work / f"ray{n}-{r}" / "ray_overhead" / "results.parquet")
                pd.testing.assert_frame_equal(a, b)
                rows.append({"falls": n, "chunk": args.chunk, "repeat": r, "local_s": round(local, 2),
                             "ray_s": round(remote, 2), "overhead_s": round(remote - local, 2),
                             "ratio": round(remote / local, 2), "identical": True})
                print(rows[-1], flush=True)
    table = pd.DataFrame(rows).to_string(index=False)
    cmd = "python bench/ray_overhead.py " + " ".join(argv if argv is not None else sys.argv[1:])
    import jax
    machine = (f"{platform.node()}: {os.cpu_count()} CPU cores, JAX {jax.__version__} on "
               f"{jax.default_backend()}, Ray {ray.__version__}")
    best = pd.DataFrame(rows).groupby("falls")[["local_s", "ray_s"]].min()
    best["overhead_s"] = best["ray_s"] - best["local_s"]
    best["ratio"] = best["ray_s"] / best["local_s"]
    lines = [f"\n## Ray overhead, {dt.date.today().isoformat()}\n",
             f"- machine: {machine}",
             f"- command: `{cmd.strip()}`",
             f"- sweep: push sweep, {args.duration} s falls (dt 0.5 ms), chunks of {args.chunk}; "
             f"local = `fallsweep run CONFIG`, ray = `fallsweep run CONFIG --ray ADDRESS` on a "
             f"one-node cluster on 127.0.0.1 with {args.cpus} CPUs (one task per CPU), each a "
             f"fresh process, compiled program from the persistent cache; tables identical",
             f"- cluster start (`ray start --head`, not in the figures): {t_cluster:.1f} s",
             "", "```", table, "```",
             "Best of the repeats (each column's fastest run): " + "; ".join(
                 f"{n} falls: local {r.local_s:.1f} s, Ray {r.ray_s:.1f} s "
                 f"({r.overhead_s:+.1f} s, x{r.ratio:.2f})" for n, r in best.iterrows()), ""]
    text = "\n".join(lines)
    print(text)
    with open(args.results, "a", encoding="utf-8") as fh:
        fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
