"""What an inverse search is asked: case files, the search options, and the inputs of a call.

A case file (``configs/cases/*.toml``, ``fallsweep inverse CASE``) holds ``name`` (default:
the file stem), ``[sweep]`` (a sweep config, fallsweep.config: subject, environment,
simulation, and the ``space`` table that is the prior), ``[observation]``
(fallsweep.inverse.observation) and optional ``[inverse]`` options (:data:`CASE_OPTIONS`, the
keyword arguments of fallsweep.inverse.search.inverse_search).

Bad input raises fallsweep.errors.InputError (a ValueError) with one line starting with the
dotted key, e.g. ``inverse.budget: expected an integer >= 1, got 0``.  Pure Python.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fallsweep.config import SweepConfig, load_config
from fallsweep.errors import InputError, fail
from fallsweep.inverse.observation import Observation

__all__ = ["Case", "load_case", "check_options", "CASE_KEYS", "CASE_OPTIONS", "METHODS",
           "check_int", "check_fraction", "resolve_config", "resolve_observation"]

#: search methods (fallsweep.inverse.proposal describes them)
METHODS = ("cem", "sobol", "random", "grid")
#: top-level keys of a case file
CASE_KEYS = ("name", "sweep", "observation", "inverse")
#: [inverse] options of a case file: name -> default
CASE_OPTIONS = {"budget": 256, "method": "cem", "seed": 0, "top_k": 10, "unknown_facing": False,
                "batch_size": None, "rounds": None, "elite_fraction": 0.2,
                "accept_fraction": 0.2, "accept_threshold": None}
_NAME_RE = r"[A-Za-z0-9_.-]+"


@dataclass(frozen=True)
class Case:
    """A forensic case: its name, the sweep config (scene and prior), the observation and the
    search options."""

    name: str
    config: SweepConfig
    observation: Observation
    options: dict


def load_case(path) -> Case:
    """Read a case TOML file: ``name`` (default: the file stem), ``[sweep]`` (a sweep config:
    subject, environment, simulation, space = the prior), ``[observation]`` and optional
    ``[inverse]`` (CASE_OPTIONS).  InputError with one line naming the key on bad input."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    for k in raw:
        if k not in CASE_KEYS:
            fail(k, f"unknown key of a case file; allowed: {', '.join(CASE_KEYS)}")
    name = raw.get("name", p.stem)
    if not isinstance(name, str) or not re.fullmatch(_NAME_RE, name):
        fail("name", f"{name!r} may contain only letters, digits and _ . -")
    for k in ("sweep", "observation"):
        if not isinstance(raw.get(k), Mapping):
            fail(k, f"missing table [{k}]")
    try:
        cfg = load_config({"name": name, **raw["sweep"]})
    except InputError as exc:
        raise InputError(f"sweep.{exc}") from None
    obs = Observation.from_dict(raw["observation"], prefix="observation.")
    opts = dict(CASE_OPTIONS)
    given = raw.get("inverse", {})
    if not isinstance(given, Mapping):
        fail("inverse", "expected a table")
    for k, v in given.items():
        if k not in CASE_OPTIONS:
            fail(f"inverse.{k}", f"unknown option; allowed: {', '.join(CASE_OPTIONS)}")
        opts[k] = v
    return Case(name, cfg, obs, check_options(opts, "inverse."))


def check_int(key, v, lo=1) -> int:
    """An integer >= ``lo`` (not a bool)."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        fail(key, f"expected an integer >= {lo}, got {v!r}")
    return int(v)


def check_fraction(key, v, closed_top=True) -> float:
    """A number in (0, 1] (or (0, 1) without ``closed_top``)."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v and \
        (v <= 1 if closed_top else v < 1)
    if not ok:
        fail(key, f"expected a number in (0, 1{']' if closed_top else ')'}, got {v!r}")
    return float(v)


def check_options(opts: Mapping, prefix: str = "") -> dict:
    """Validated search options (keys of CASE_OPTIONS); InputError naming ``prefix + key``."""
    out = dict(opts)
    for k in ("budget", "top_k", "batch_size", "rounds"):
        if out.get(k) is not None:
            out[k] = check_int(prefix + k, out[k])
    if out.get("seed") is not None:
        out["seed"] = check_int(prefix + "seed", out["seed"], lo=0)
    if out.get("method") is not None and out["method"] not in METHODS:
        fail(f"{prefix}method", f"{out['method']!r} is not allowed; allowed: "
                                f"{', '.join(METHODS)}")
    if "unknown_facing" in out and not isinstance(out["unknown_facing"], bool):
        fail(f"{prefix}unknown_facing", f"expected true or false, got {out['unknown_facing']!r}")
    if out.get("elite_fraction") is not None:
        out["elite_fraction"] = check_fraction(prefix + "elite_fraction", out["elite_fraction"],
                                               closed_top=False)
    if out.get("accept_fraction") is not None:
        out["accept_fraction"] = check_fraction(prefix + "accept_fraction",
                                                out["accept_fraction"])
    t = out.get("accept_threshold")
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                          or not math.isfinite(t) or t < 0):
        fail(f"{prefix}accept_threshold", f"expected a number >= 0, got {t!r}")
    return out


def resolve_config(space, config) -> SweepConfig:
    """The search's config: ``space`` (a SweepConfig, config file, preset name or dict) alone,
    or ``config`` with the bare space table ``space`` {parameter: spec} (or None) as its
    prior."""
    if config is None:
        return space if isinstance(space, SweepConfig) else load_config(space)
    cfg = config if isinstance(config, SweepConfig) else load_config(config)
    if space is None:
        return cfg
    if not isinstance(space, Mapping):
        fail("space", "with config given, space must be a space table {parameter: spec} "
                      "(or None)")
    raw = cfg.to_dict()
    raw["space"] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in space.items()}
    return load_config(raw)


def resolve_observation(obs) -> Observation:
    """An Observation, its table (dict) or a file (TOML/JSON)."""
    if isinstance(obs, Observation):
        return obs
    if isinstance(obs, Mapping):
        return Observation.from_dict(obs)
    return Observation.from_file(obs)
