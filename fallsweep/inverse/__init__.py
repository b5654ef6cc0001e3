"""Inverse search: from what was found at the scene back to the initial conditions of the fall.

* fallsweep.inverse.observation: what an investigator measured, with its uncertainty;
* fallsweep.inverse.discrepancy: the distance of every simulated fall to that evidence;
* fallsweep.inverse.case: case files, the search options, the inputs of a search;
* fallsweep.inverse.proposal: the prior, the CEM proposals, importance weights;
* fallsweep.inverse.strategy: the methods as init / ask / tell strategies over explicit state;
* fallsweep.inverse.posterior: ranking, the posterior rules, evidence and credible intervals;
* fallsweep.inverse.replicates: replicate searches, their spread, the settled rule, the auto
  budget;
* fallsweep.inverse.search: the search loop (resolve, ask, simulate, score, tell; devices,
  Ray, the run record).

The fall-mode rules (which parameters act in which mode) are fallsweep.space.modes.  The
public names are loaded lazily, so importing the observation module stays cheap."""

_EXPORTS = {
    "Observation": "fallsweep.inverse.observation",
    "discrepancy": "fallsweep.inverse.discrepancy",
    "inverse_search": "fallsweep.inverse.search",
    "InverseResult": "fallsweep.inverse.search",
    "evaluate": "fallsweep.inverse.search",
    "load_case": "fallsweep.inverse.case",
    "Case": "fallsweep.inverse.case",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'fallsweep.inverse' has no attribute {name!r}")
