"""The exported chunk programs (fallsweep.physics.exported): a process with a warm artifact
cache traces nothing and gives the cold process's results bit for bit, which are the direct
``jax.jit`` results of the same bodies bit for bit; keys follow static arguments and shapes;
donation survives."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fallsweep.physics import exported

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys
import jax, numpy as np
from fallsweep.config import load_config
from fallsweep.engine import Engine
from fallsweep import space
from fallsweep.physics import batch, exported
cfg = load_config("quickstart", ["n_samples=3", "chunk_size=4", "seed=5"])
eng = Engine.of(cfg)
sc = eng.scenario
rows = space.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed, cfg.simulation.rom_set)
res = {k: np.asarray(v) for k, v in eng.dispatch(rows, 4, 40).items()}
np.savez(sys.argv[1], **res)
out = {"traces": dict(exported.TRACES)}
if sys.argv[2] == "oracle":        # the direct-jit programs of the same bodies, same inputs
    from fallsweep.engine import pad_rows
    inp = sc.inputs(pad_rows(rows, 4))
    mx = eng.device_model()
    start = jax.jit(batch.start_batch, static_argnames=("static", "head"))
    adv = jax.jit(batch.advance_batch, static_argnames=("static", "head"), donate_argnums=(2,))
    fin = jax.jit(batch.finish_batch, static_argnames=("static", "torso"))
    st = start(mx, inp, static=sc.static, head=sc.head)
    i32 = jax.numpy.int32
    st = adv(mx, inp, st, i32(batch.attempt_budget(40)), i32(40), i32(40 * 2 ** sc.static.n_levels),
             static=sc.static, head=sc.head)
    ref = fin(st, static=sc.static, torso=sc.torso)
    out["equal"] = sorted(k for k in ref if np.asarray(ref[k]).tobytes() == res[k].tobytes())
    out["keys"] = sorted(ref)
print(json.dumps(out))
"""


def _child(cache, npz, mode):
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache), "FALLSWEEP_CACHE_DIR": str(cache)}
    proc = subprocess.run([sys.executable, "-c", CHILD, str(npz), mode], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_warm_process_traces_nothing_and_gives_the_same_bits(tmp_path):
    cold = _child(tmp_path / "cache", tmp_path / "cold.npz", "oracle")
    assert cold["traces"] == {"start": 1, "advance": 1, "finish": 1}
    assert cold["equal"] == cold["keys"]                  # exported == direct jit, every bit
    files = sorted(p.name.split("-")[0]
                   for p in (tmp_path / "cache" / "fallsweep-export").iterdir())
    assert files == ["advance", "finish", "start"]
    warm = _child(tmp_path / "cache", tmp_path / "warm.npz", "plain")
    assert warm["traces"] == {}                            # nothing traced: all deserialized
    a, b = np.load(tmp_path / "cold.npz"), np.load(tmp_path / "warm.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k


def _scaled(x, y, *, scale):
    return {"out": x * scale + y["b"]}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(exported, "_memo", {})
    monkeypatch.setattr(exported, "TRACES", {})
    return tmp_path / "fallsweep-export"


def _traces():
    return exported.TRACES.get("toy", 0)


def test_keys_follow_static_arguments_and_shapes_and_a_fresh_memo_reloads(cache, monkeypatch):
    x, y = jnp.arange(3.0), {"b": jnp.ones(3)}
    r = exported.call("toy", _scaled, {"scale": 2.0}, (x, y))
    assert np.array_equal(r["out"], np.arange(3.0) * 2 + 1) and _traces() == 1
    exported.call("toy", _scaled, {"scale": 2.0}, (x + 1, y))        # same program
    assert _traces() == 1 and exported.programs("toy") == 1
    exported.call("toy", _scaled, {"scale": 3.0}, (x, y))            # another static value
    exported.call("toy", _scaled, {"scale": 2.0}, (jnp.arange(4.0), {"b": jnp.ones(4)}))
    assert _traces() == 3 and len(list(cache.iterdir())) == 3
    monkeypatch.setattr(exported, "_memo", {})                       # as a new process
    r = exported.call("toy", _scaled, {"scale": 3.0}, (x, y))
    assert _traces() == 3 and np.array_equal(r["out"], np.arange(3.0) * 3 + 1)
    assert jax.tree_util.tree_structure(r) == jax.tree_util.tree_structure({"out": 0})


def test_a_corrupt_artifact_is_rebuilt(cache, monkeypatch):
    x, y = jnp.arange(3.0), {"b": jnp.ones(3)}
    exported.call("toy", _scaled, {"scale": 2.0}, (x, y))
    (path,) = cache.iterdir()
    path.write_bytes(b"not an artifact")
    monkeypatch.setattr(exported, "_memo", {})
    r = exported.call("toy", _scaled, {"scale": 2.0}, (x, y))
    assert _traces() == 2 and np.array_equal(r["out"], np.arange(3.0) * 2 + 1)
    assert path.stat().st_size > 100


def test_donated_arguments_are_donated(cache):
    if jax.default_backend() not in ("cpu", "gpu", "cuda", "rocm", "tpu"):  # pragma: no cover
        pytest.skip("backend without donation")
    x, y = jnp.arange(3.0), {"b": jnp.ones(3)}
    exported.call("toy", _scaled, {"scale": 2.0}, (x, y), donate=(1,))
    assert y["b"].is_deleted() and not x.is_deleted()


def test_lowered_and_abstract_results_come_without_running(cache):
    x, y = jax.ShapeDtypeStruct((5,), jnp.float32), {"b": jax.ShapeDtypeStruct((5,), jnp.float32)}
    shapes = exported.out_shapes("toy", _scaled, {"scale": 2.0}, (x, y))
    assert shapes["out"].shape == (5,) and shapes["out"].dtype == jnp.float32
    exported.lower("toy", _scaled, {"scale": 2.0}, (x, y)).compile()
    exported.call("toy", _scaled, {"scale": 2.0}, (jnp.zeros(5), {"b": jnp.zeros(5)}))
    assert _traces() == 1                                            # one program for all three
