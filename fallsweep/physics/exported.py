"""The chunk programs as serialized ``jax.export`` artifacts, so a warm process does not re-trace.

Tracing MJX's batched programs costs seconds (about 4 s for the start program and 8 s for the
advance program on a CPU), before JAX's persistent compilation cache can even be asked; running
a small chunk costs well under a second.  :func:`call` runs a function of pytrees through its
exported form on every path:

* cold (no artifact): trace the function once for the arguments' abstract values
  (``jax.export.export`` of the jitted, flattened function), serialize it to
  ``$JAX_COMPILATION_CACHE_DIR/fallsweep-export/<key>.jaxexport``, deserialize it and call that;
* warm: deserialize the artifact and call it.

Either way the program that runs is the deserialized one, called under ``jax.jit`` (the
``donate`` arguments donated), so XLA's persistent cache serves its compile and a cold run and a
warm run execute the same executable.  The key hashes everything the trace depends on: the
function's name and static arguments, the arguments' tree structure (with the MJX model's
static NumPy fields), shapes, dtypes and placements, the jax / jaxlib / mujoco / mujoco-mjx
versions, the sources of fallsweep/physics and fallsweep/body (what the physics imports) and
the backend platform.  ``TRACES`` counts the
traces of this process (tests: a warm process traces nothing).
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import hashlib
import os
import pickle
import tempfile
from importlib import metadata
from pathlib import Path

import jax
import numpy as np

__all__ = ["call", "lower", "out_shapes", "TRACES", "cache_dir", "programs"]

#: traces of the chunk programs in this process, by program name
TRACES: dict[str, int] = {}

_FORMAT = 1
_PACKAGE = Path(__file__).resolve().parents[1]
#: the sources a chunk program's trace reads: fallsweep/physics and what it imports of
#: fallsweep (fallsweep/body: joints, contact laws, scene parameters)
_SOURCES = (_PACKAGE / "physics", _PACKAGE / "body")
_memo: dict = {}
_fixed_key: str | None = None


def cache_dir() -> Path | None:
    """Where the artifacts live (None: no JAX cache directory, nothing is written)."""
    root = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    return Path(root) / "fallsweep-export" if root else None


def programs(name: str) -> int:
    """How many distinct programs called ``name`` this process has loaded or built."""
    return sum(1 for k in _memo if k[0] == name)


def _fixed() -> str:
    """The part of the key that is the same for every call of a process: versions, sources."""
    global _fixed_key
    if _fixed_key is None:
        h = hashlib.sha256()
        for dist in ("jax", "jaxlib", "mujoco", "mujoco-mjx"):
            try:
                v = metadata.version(dist)
            except metadata.PackageNotFoundError:  # pragma: no cover
                v = "-"
            h.update(f"{dist}={v};".encode())
        for p in sorted(f for d in _SOURCES for f in d.rglob("*.py")):
            h.update(p.relative_to(_PACKAGE).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
        for opt in ("jax_enable_x64", "jax_default_matmul_precision", "jax_numpy_dtype_promotion",
                    "jax_default_prng_impl", "jax_threefry_partitionable"):
            h.update(f"{opt}={getattr(jax.config, opt, None)!r};".encode())
        _fixed_key = h.hexdigest()
    return _fixed_key


def _canon(obj, h) -> None:
    """Feed a process-independent description of a tree node's static data to ``h``: NumPy
    arrays by dtype, shape and bytes (also inside MJX's hash wrappers), containers item by
    item, anything else by its repr (which must not be an object's address)."""
    arr = getattr(obj, "array", obj) if type(obj).__name__ == "_NumPyArrayHashWrapper" else obj
    if isinstance(arr, np.ndarray):
        h.update(f"nd{arr.dtype.str}{arr.shape}".encode() + np.ascontiguousarray(arr).tobytes())
    elif isinstance(arr, (tuple, list)):
        h.update(f"{type(arr).__name__}{len(arr)}(".encode())
        for x in arr:
            _canon(x, h)
        h.update(b")")
    elif isinstance(arr, dict):
        h.update(f"dict{len(arr)}(".encode())
        for k in sorted(arr, key=repr):
            _canon(k, h)
            _canon(arr[k], h)
        h.update(b")")
    else:
        r = repr(arr)
        if " at 0x" in r:
            raise TypeError(f"no stable key for {type(arr).__name__}")
        h.update(f"{type(arr).__module__}.{type(arr).__qualname__}:{r};".encode())


def _tree_key(tree, h) -> None:
    """Feed the structure of a PyTreeDef (node types and static data) to ``h``."""
    if jax.tree_util.treedef_is_leaf(tree):
        h.update(b"*" if tree.num_leaves == 1 else b"N")
        return
    typ, data = tree.node_data()
    h.update(f"{typ.__module__}.{typ.__qualname__}[".encode())
    _canon(data, h)
    h.update(b"](")
    for child in tree.children():
        _tree_key(child, h)
    h.update(b")")


def _aval(x):
    if isinstance(x, jax.ShapeDtypeStruct):
        return (tuple(x.shape), np.dtype(x.dtype).str, bool(x.weak_type))
    a = jax.typeof(x) if hasattr(jax, "typeof") else jax.core.get_aval(x)
    return (tuple(a.shape), np.dtype(a.dtype).str, bool(getattr(a, "weak_type", False)))


def _placement(leaves) -> tuple[str, tuple]:
    """(platform, a device-free description of the leaves' placements): a NumPy array, an
    abstract value and an array on any one device in its default memory are all ``1``, the
    program being the same; anything else is described by its sharding's type, devices and
    memory kind."""
    desc, platform = [], None
    for x in leaves:
        s = getattr(x, "sharding", None) if isinstance(x, jax.Array) else None
        if s is None:
            desc.append(1)
            continue
        dev = next(iter(s.device_set))
        platform = platform or dev.platform
        mk = getattr(s, "memory_kind", None)
        try:
            default = dev.default_memory().kind
        except Exception:  # pragma: no cover - backends without memory kinds
            default = mk
        if len(s.device_set) == 1 and mk in (None, default):
            desc.append(1)
        else:
            desc.append((type(s).__name__, len(s.device_set), mk, repr(getattr(s, "spec", None))))
    return platform or jax.default_backend(), tuple(desc)


def _load(path: Path, avals):
    try:
        blob = pickle.loads(path.read_bytes())
        if blob.get("format") != _FORMAT:
            return None
        exp = jax.export.deserialize(bytearray(blob["exported"]))
        got = tuple((tuple(a.shape), np.dtype(a.dtype).str, bool(a.weak_type))
                    for a in exp.in_avals)
        if got != tuple(avals):
            return None
        return exp, pickle.loads(blob["out_tree"])
    except Exception:  # a truncated or foreign file: build it again
        return None


def _save(path: Path, exported: bytes, out_tree) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = pickle.dumps({"format": _FORMAT, "exported": bytes(exported),
                             "out_tree": pickle.dumps(out_tree)})
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError:  # pragma: no cover - a read-only cache: the run goes on without it
        pass


def _lowering_platform(platform: str) -> str:
    """The lowering platform jax.export names for a device platform: a device's platform is
    "gpu" for CUDA and ROCm alike, an export's "cuda" or "rocm" (JAX's default export platform
    on this host)."""
    if platform == "gpu":
        return jax.export.default_export_platform()
    return platform


def _build(name, fn, static, in_tree, avals, platform):
    """Trace + export ``fn(*args, **static)``: (the Exported, deserialized from its serialized
    bytes like a cached one, those bytes, the output tree structure)."""
    out_tree = []

    def flat(*leaves):
        TRACES[name] = TRACES.get(name, 0) + 1
        out = fn(*jax.tree_util.tree_unflatten(in_tree, leaves), **static)
        out_leaves, tree = jax.tree_util.tree_flatten(out)
        out_tree.append(tree)
        return tuple(out_leaves)

    sds = [jax.ShapeDtypeStruct(s, np.dtype(d), weak_type=w) for s, d, w in avals]
    exp = jax.export.export(jax.jit(flat), platforms=(_lowering_platform(platform),))(*sds)
    try:
        blob = exp.serialize()
    except ImportError:  # no flatbuffers: the in-memory artifact, nothing cached on disk
        return exp, None, out_tree[-1]
    return jax.export.deserialize(bytearray(blob)), blob, out_tree[-1]


def _program(name: str, fn, static: dict, args: tuple, donate: tuple):
    """(the jitted call of the exported program, its output tree, the Exported, the flat
    arguments) for ``fn(*args, **static)``; built or loaded once per process and key."""
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    avals = tuple(_aval(x) for x in leaves)
    platform, placement = _placement(leaves)
    skey = tuple(sorted(static.items()))
    mkey = (name, skey, in_tree, avals, placement, platform, tuple(donate))
    hit = _memo.get(mkey)
    if hit is None:
        h = hashlib.sha256()
        for part in (str(_FORMAT), _fixed(), name, repr(skey), repr(avals), repr(placement),
                     platform):
            h.update(part.encode() + b"\0")
        root = cache_dir()
        try:
            _tree_key(in_tree, h)
        except TypeError:  # a tree without a stable description: no artifact on disk
            root = None
        path = root / f"{name}-{h.hexdigest()[:40]}.jaxexport" if root else None
        got = _load(path, avals) if path is not None and path.exists() else None
        if got is None:
            exp, blob, out_tree = _build(name, fn, static, in_tree, avals, platform)
            if path is not None and blob is not None:
                _save(path, blob, out_tree)
            got = exp, out_tree
        exp, out_tree = got
        starts = np.cumsum([0] + [len(jax.tree_util.tree_leaves(a)) for a in args])
        donated = tuple(i for p in donate for i in range(starts[p], starts[p + 1]))
        hit = (jax.jit(exp.call, donate_argnums=donated), out_tree, exp)
        _memo[mkey] = hit
    return hit + (leaves,)


def call(name: str, fn, static: dict, args: tuple, donate: tuple = ()):
    """``fn(*args, **static)`` through its exported program (see the module docstring);
    ``static``: hashable keyword arguments fixed at trace time; ``donate``: positions in
    ``args`` whose buffers are donated."""
    run, out_tree, _, leaves = _program(name, fn, static, args, donate)
    return jax.tree_util.tree_unflatten(out_tree, run(*leaves))


def lower(name: str, fn, static: dict, args: tuple, donate: tuple = ()):
    """The ``jax.stages.Lowered`` of what :func:`call` runs (``args`` may be abstract:
    ``jax.ShapeDtypeStruct`` leaves)."""
    run, _, _, leaves = _program(name, fn, static, args, donate)
    return run.lower(*leaves)


def out_shapes(name: str, fn, static: dict, args: tuple):
    """The abstract result of :func:`call` (``jax.ShapeDtypeStruct`` leaves), without running
    the program (nor tracing it when its artifact is cached)."""
    _, out_tree, exp, _ = _program(name, fn, static, args, ())
    return jax.tree_util.tree_unflatten(
        out_tree, [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type)
                   for a in exp.out_avals])
