"""Test harness for Ray: a local one-node cluster stopped by process id, and fault injection
in its workers (tests/test_scaleout.py, bench/ray_overhead.py).  Not part of the package."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

#: ``"<flag file>:<sample id>"`` in a worker's environment: the first attempt of the chunk that
#: starts with that sample ends its worker process (os._exit) after computing the chunk and
#: before returning it; the flag file (created atomically) holds the killed pid
FAULT_ENV = "FALLSWEEP_TEST_KILL_WORKER"


def fault_runtime_env(flag: Path, first_sample_id: int) -> str:
    """JSON for fallsweep.scaleout.RUNTIME_ENV_VAR: workers import this module at start (its
    folder on PYTHONPATH) and :func:`install` the fault."""
    here = str(Path(__file__).resolve().parent)
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    # Ray applies runtime_env["worker_process_setup_hook"] only to a job's runtime_env (ray.init);
    # for a task's runtime_env its worker reads the hook from this variable (Ray 2.x,
    # ray._private.ray_constants.WORKER_PROCESS_SETUP_HOOK_ENV_VAR)
    return json.dumps({"env_vars": {"PYTHONPATH": path, FAULT_ENV: f"{flag}:{first_sample_id}",
                                    "__RAY_WORKER_PROCESS_SETUP_HOOK_ENV_VAR":
                                        "ray_harness.install"}})


def install() -> None:
    """Ray worker set-up hook: wrap fallsweep.engine.Engine.run_chunk (what a Ray task runs) so
    that the first attempt of the chunk named in FAULT_ENV kills this worker after computing
    it."""
    from fallsweep.engine import Engine

    real = Engine.run_chunk

    def run_chunk_then_maybe_die(self, rows, chunk, n_steps, device=None):
        out = real(self, rows, chunk, n_steps, device)
        flag, _, which = os.environ.get(FAULT_ENV, ":-1").rpartition(":")
        if len(rows) and int(rows["sample_id"].iloc[0]) == int(which):
            try:
                fd = os.open(flag, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return out            # the retry: run normally
            os.write(fd, f"{os.getpid()}\n".encode())
            os.close(fd)
            os._exit(1)
        return out

    Engine.run_chunk = run_chunk_then_maybe_die


def _descendants(pid: int) -> list[int]:
    """Process ids below ``pid`` (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


@contextlib.contextmanager
def local_cluster(num_cpus: int = 2, timeout_s: float = 120.0):
    """A one-node Ray cluster on 127.0.0.1 for tests and benchmarks: ``ray start --head
    --block`` in its own session, its temporary folder under /tmp; yields its address.  On exit
    the processes it started (and their descendants) are stopped by process id, nothing else
    (``ray stop`` would stop every Ray cluster of the machine).  Linux only."""
    import shutil
    import signal
    import socket
    import subprocess
    import sys
    import tempfile
    import time

    ray_bin = shutil.which("ray", path=str(Path(sys.executable).parent)) or "ray"
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    temp = Path(tempfile.mkdtemp(prefix="fsray-", dir="/tmp"))
    log_path = temp / "ray-start.log"
    address = f"127.0.0.1:{port}"
    with open(log_path, "w") as log:
        head = subprocess.Popen(
            [ray_bin, "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
             f"--num-cpus={num_cpus}", "--num-gpus=0", "--disable-usage-stats",
             "--include-dashboard=false", f"--temp-dir={temp}"],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                st = subprocess.run([ray_bin, "status", f"--address={address}"],
                                    capture_output=True, text=True, timeout=timeout_s)
                if st.returncode == 0 and "CPU" in st.stdout:
                    break
                if head.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"ray start on {address} failed: "
                                       + log_path.read_text()[-2000:].replace("\n", " | "))
                time.sleep(1.0)
            yield address
        finally:
            procs = _descendants(head.pid)
            head.send_signal(signal.SIGTERM)
            try:
                head.wait(timeout=30)
            except subprocess.TimeoutExpired:
                head.kill()
                head.wait()
            for pid in procs + _descendants(head.pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            shutil.rmtree(temp, ignore_errors=True)
