"""fallsweep: batched parameter sweeps of passive multibody human falls (MuJoCo MJX + JAX) for
forensic reconstruction, after Pascoletti et al. (2019).

The public names are loaded lazily, so ``import fallsweep.config`` stays cheap."""

from fallsweep import _jaxenv  # noqa: F401  (XLA flags and compile cache before jax loads)

__version__ = "0.1.0"

_EXPORTS = {
    "Subject": "fallsweep.body.anthropometry",
    "segment_table": "fallsweep.body.anthropometry",
    "build_model": "fallsweep.body.builder",
    "export_mjcf": "fallsweep.body.builder",
    "BodyModel": "fallsweep.body.builder",
    "Environment": "fallsweep.body.environment",
    "load_config": "fallsweep.config",
    "run_sweep": "fallsweep.sweep",
    "inverse_search": "fallsweep.inverse.search",
    "load_case": "fallsweep.inverse.case",
    "Observation": "fallsweep.inverse.observation",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'fallsweep' has no attribute {name!r}")
