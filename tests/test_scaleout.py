"""Scale-out (fallsweep.scaleout, issue #8): every local device, and a Ray cluster.

All sweeps here are one tiny configuration (16 falls of 0.3 s in chunks of 4: the chunk
program of tests/test_sweep.py, the number of steps being an argument of it) so that they share
one compiled chunk program per device; the persistent compilation cache (.cache/jax) carries
it between the test process, the 4-device subprocess and the Ray workers.

What "identical" means: a chunk is the unit of work of one device; every device, local or Ray
worker, runs whole chunks of the same compiled program ``rollouts`` at batch ``chunk_size``.
The reference is the single-device sweep of the same config (same chunk size), and the tables
are compared with ``pandas.testing.assert_frame_equal`` without tolerance (the table has no
wall-clock column).  Splitting one chunk over the devices (shard_map) would not be exact: XLA
compiles the per-device batch as another program and lanes then differ in the last float32
bits (fallsweep/scaleout.py says by how much)."""

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from fallsweep.cli import main
from fallsweep.results import read_table
from fallsweep.scaleout import RUNTIME_ENV_VAR, resolve_devices
from ray_harness import fault_runtime_env, local_cluster
from fallsweep.sweep import SweepInterrupted, run_sweep

ROOT = Path(__file__).resolve().parents[1]

CONFIG = """\
name = "scale"
plan = "sobol"
n_samples = 16
seed = 3
chunk_size = 4

[simulation]
duration_s = 0.3

[space]
push_force_N = { range = [150.0, 450.0] }
push_azimuth_deg = { range = [-20.0, 20.0] }
push_segment = "upper_torso"
push_t0_s = 0.0
push_duration_s = 0.2
"""


@pytest.fixture(scope="module")
def config_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "scale.toml"
    p.write_text(CONFIG)
    return p


@pytest.fixture(scope="module")
def local_table(config_path, tmp_path_factory):
    """The single-device sweep in this (one-device) process: the reference table."""
    return run_sweep(config_path, output_dir=tmp_path_factory.mktemp("local"), progress=False)


def _chunk_devices(run_dir: Path) -> set[str]:
    return {read_table(p)[1]["device"] for p in (run_dir / "chunks").glob("chunk-*.parquet")}


# --------------------------------------------------------------------------------------------
# every device of one host
# --------------------------------------------------------------------------------------------

SHARDED = """
import sys
import jax
from fallsweep.sweep import SweepInterrupted, run_sweep
assert jax.device_count() == 2, jax.devices()
cfg, out = sys.argv[1], sys.argv[2]
run_sweep(cfg, output_dir=out + "/one", progress=False, devices=1)
run_sweep(cfg, output_dir=out + "/all", progress=False)            # default: both devices
try:                                                               # interrupted on 2 devices,
    run_sweep(cfg, output_dir=out + "/mixed", progress=False, devices=2, stop_after_chunks=1)
except SweepInterrupted:
    pass
run_sweep(cfg, output_dir=out + "/mixed", progress=False, devices=1)  # resumed on 1
# the inverse search on both devices and on one: the same tables
import pandas as pd
from fallsweep.inverse.observation import Observation
from fallsweep.inverse.search import inverse_search
obs = Observation.from_result(pd.read_parquet(out + "/one/scale/results.parquet").iloc[5],
                              landmarks=("head", "pelvis"), sd_m=0.15)
for n in (1, 2):
    res = inverse_search(obs, cfg, budget=8, method="sobol", batch_size=4, devices=n)
    res.all.to_parquet(out + f"/inverse_{n}.parquet")
"""


def test_all_local_devices_give_the_single_device_table(config_path, local_table, tmp_path):
    """2 host CPU devices (XLA_FLAGS=--xla_force_host_platform_device_count=2, set before JAX
    starts, hence the subprocess): the sweep on both, the single-device sweep there
    (devices=1), a run interrupted on 2 devices and resumed on 1, and the single-device sweep
    of this process: four bit-identical tables.  (Two devices show what four would: chunks
    are whole programs per device; every extra device costs one more compile of the chunk
    program on CI's 2 cores.)"""
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    proc = subprocess.run([sys.executable, "-c", SHARDED, str(config_path), str(tmp_path)],
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    tables = {k: read_table(tmp_path / k / "scale" / "results.parquet")
              for k in ("one", "all", "mixed")}
    one, rec_one = tables["one"]
    every, rec_all = tables["all"]
    assert rec_one["devices"] == ["cpu:0"] and len(rec_all["devices"]) == 2
    assert len(_chunk_devices(tmp_path / "all" / "scale")) == 2      # every device ran a chunk
    assert len(every) == 16 and every["sample_id"].tolist() == list(range(16))
    pd.testing.assert_frame_equal(every, one)
    pd.testing.assert_frame_equal(tables["mixed"][0], one)
    pd.testing.assert_frame_equal(every, local_table)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "inverse_2.parquet"),
                                  pd.read_parquet(tmp_path / "inverse_1.parquet"))


def test_device_count_errors_are_one_line(config_path, tmp_path, capsys):
    assert len(resolve_devices("all")) == len(resolve_devices(None)) >= 1
    with pytest.raises(ValueError, match=r'^devices: 0 is out of range; allowed: "all" or 1-'):
        resolve_devices(0)
    with pytest.raises(ValueError, match=r"^devices: 'two' is not a device count"):
        resolve_devices("two")
    assert main(["run", str(config_path), "--devices", "99", "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "devices: 99" in err[0] and "allowed" in err[0]
    assert not any(tmp_path.iterdir())


# --------------------------------------------------------------------------------------------
# a Ray cluster on 127.0.0.1
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ray_cluster():
    """A head node with 2 CPUs on 127.0.0.1, stopped by process id (ray_harness.local_cluster)."""
    pytest.importorskip("ray")
    with local_cluster(num_cpus=2) as address:
        yield address


def test_ray_cluster_resumes_a_local_run_and_survives_a_dead_worker(
        config_path, local_table, ray_cluster, tmp_path, monkeypatch, capsys):
    """A local run interrupted after 2 of 4 chunks is resumed on the cluster with ``fallsweep
    run CONFIG --ray ADDRESS`` (run_sweep(..., ray_address=...)), while the worker that runs
    chunk 3 dies on its first attempt (tests/ray_harness.py, installed in the workers through
    FALLSWEEP_RAY_RUNTIME_ENV: os._exit of the worker
    process after the chunk is computed, before it is returned); Ray retries the task on
    another worker.  The table is complete and identical to the local single-device table."""
    with pytest.raises(SweepInterrupted):
        run_sweep(config_path, output_dir=tmp_path, progress=False, stop_after_chunks=2)
    run_dir = tmp_path / "scale"
    assert len(list((run_dir / "chunks").glob("chunk-*.parquet"))) == 2
    flag = tmp_path / "killed"
    monkeypatch.setenv(RUNTIME_ENV_VAR, fault_runtime_env(flag, 3 * 4))   # chunk 3
    assert main(["run", str(config_path), "--ray", ray_cluster, "--output-dir", str(tmp_path),
                 "--quiet"]) == 0
    assert "16 falls" in capsys.readouterr().out
    killed_pid = int(flag.read_text())                           # the fault did happen ...
    table, rec = read_table(run_dir / "results.parquet")
    by_ray = [read_table(run_dir / "chunks" / f"chunk-{i:05d}.parquet")[1] for i in (2, 3)]
    assert all(m["pid"] != os.getpid() for m in by_ray)          # run by Ray workers ...
    assert by_ray[1]["pid"] != killed_pid                        # ... chunk 3 by another one
    assert rec["chunks"] == 4 and len(table) == 16
    pd.testing.assert_frame_equal(table, local_table)


def test_inverse_search_on_the_ray_cluster_gives_the_local_tables(config_path, local_table,
                                                                   ray_cluster, tmp_path, capsys):
    """``inverse_search(..., ray_address=...)`` (``fallsweep inverse --ray``) runs its chunks as
    Ray tasks of the same program: the same ranked and full tables as in this process."""
    from fallsweep.inverse.observation import Observation
    from fallsweep.inverse.search import inverse_search

    obs = Observation.from_result(local_table.iloc[5], landmarks=("head", "pelvis"), sd_m=0.15)
    kw = dict(budget=8, method="sobol", batch_size=4, seed=1)
    here = inverse_search(obs, config_path, **kw)
    there = inverse_search(obs, config_path, ray_address=ray_cluster, **kw)
    pd.testing.assert_frame_equal(there.all, here.all)
    pd.testing.assert_frame_equal(there.ranked, here.ranked)
