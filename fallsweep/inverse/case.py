"""What an inverse search is asked: case files, the search options, and the inputs of a call.

A case file (``configs/cases/*.toml``, ``fallsweep inverse CASE``) holds ``name`` (default:
the file stem), ``[sweep]`` (a sweep config, fallsweep.config: subject, environment,
simulation, and the ``space`` table that is the prior), ``[observation]``
(fallsweep.inverse.observation) and optional ``[inverse]`` options (:data:`CASE_OPTIONS`, the
keyword arguments of fallsweep.inverse.search.inverse_search).

Bad input raises fallsweep.errors.InputError (a ValueError) with one line starting with the
dotted key, e.g. ``inverse.budget: expected an integer >= 1, got 0``.  The file is read as UTF-8
(a byte-order mark is allowed); unreadable, undecodable or invalid TOML is one line naming the
file.

Mode labels (:func:`check_mode_labels`, here and at the start of every inverse search): a
``mode`` label is a free string, and only the labels of the mode rules (fallsweep.space.modes:
walk_off, push, jump) switch parameters off.  A label that looks like one of them but is not
(``walkoff``, ``Push``, ``jumps``, ``pushed``, ``walk_off_edge``, ``puhs``) would silently switch
nothing off, so it is refused, naming the rule it resembles; a label unlike them (``slip``,
``backward``) is a mode in which every parameter acts, as documented.  Pure Python.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from fallsweep.backends import BACKEND_NAMES
from fallsweep.config import CASE_DIR, SCHEMA, SweepConfig, load_config
from fallsweep.errors import InputError, fail, file_text
from fallsweep.inverse.observation import Observation, load_document
from fallsweep.inverse.observation import _k as _key_text, _show
from fallsweep.space.modes import check_mode_labels, inactive_in
from fallsweep.space.scene import check_datum
from fallsweep.space.specs import spec_kind

__all__ = ["Case", "load_case", "check_options", "CASE_KEYS", "CASE_OPTIONS", "METHODS",
           "MAX_BUDGET", "MAX_BATCH", "BACKENDS",
           "check_int", "check_fraction", "check_mode_labels", "check_search", "resolve_config",
           "resolve_observation"]

#: search methods (fallsweep.inverse.proposal describes them)
METHODS = ("cem", "sobol", "random", "grid")
#: top-level keys of a case file
CASE_KEYS = ("name", "sweep", "observation", "inverse")
#: [inverse] options of a case file: name -> default
CASE_OPTIONS = {"budget": 256, "method": "cem", "seed": 0, "top_k": 10, "unknown_facing": False,
                "batch_size": None, "rounds": None, "elite_fraction": 0.2,
                "accept_fraction": 0.2, "accept_threshold": None, "posterior": "likelihood",
                "ess_target": 10.0, "nuisance": True, "replicates": None,
                "replicate_backends": None, "max_falls": None, "max_wall_s": None}
#: the engines a replicate may run on (``replicate_backends``; fallsweep.config's backends)
BACKENDS = BACKEND_NAMES
#: the posterior rules (fallsweep.inverse.posterior)
POSTERIORS = ("likelihood", "abc")
#: most falls one search may simulate (the sweep config's limit on n_samples)
MAX_BUDGET = 100_000_000
#: most falls per batched call (the sweep config's limit on chunk_size)
MAX_BATCH = 10_000_000
_NAME_RE = r"[A-Za-z0-9_.-]+"


def _short(v, plain: bool = False) -> str:
    """A value (or, ``plain``, a key) for a one-line message: short, no line breaks."""
    return _key_text(v) if plain else _show(v)


@dataclass(frozen=True)
class Case:
    """A forensic case: its name, the sweep config (scene and prior), the observation and the
    search options."""

    name: str
    config: SweepConfig
    observation: Observation
    options: dict


def _shipped_case(path):
    """``path``, or the shipped case file of that name (CASE_DIR/NAME.toml) where ``path`` is a
    bare name and no such file exists (an installed fallsweep has no configs/ beside it)."""
    try:
        if isinstance(path, str) and re.fullmatch(_NAME_RE, path) and not Path(path).exists():
            shipped = CASE_DIR / f"{path}.toml"
            if shipped.is_file():
                return shipped
    except OSError:             # a name too long for the file system: load_case says so
        pass
    return path


def load_case(path) -> Case:
    """Read a case TOML file: ``name`` (default: the file stem), ``[sweep]`` (a sweep config:
    subject, environment, simulation, space = the prior), ``[observation]`` and optional
    ``[inverse]`` (CASE_OPTIONS).  InputError with one line naming the key on bad input.
    ``path`` may also name a case shipped with the package (fallsweep.config.CASE_DIR, e.g.
    ``"platform_3m"``) where no such file exists."""
    path = _shipped_case(path)
    try:
        p = Path(path)
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{file_text(path)}: cannot read ({exc.strerror or exc})") from None
    except (TypeError, ValueError) as exc:       # not a path, a NUL byte in it
        raise InputError(f"{_short(path)}: cannot read ({exc})") from None
    raw = load_document(p, data, kind="TOML")
    if not isinstance(raw, Mapping):
        fail(str(p), "expected a table of case keys")
    for k in raw:
        if k not in CASE_KEYS:
            fail(_short(k, plain=True), f"unknown key of a case file; allowed: "
                                        f"{', '.join(CASE_KEYS)}")
    name = raw.get("name", p.stem)
    if not isinstance(name, str) or not re.fullmatch(_NAME_RE, name) or set(name) == {"."}:
        fail("name", f"{_short(name)} may contain only letters, digits and _ . - (and not "
                     f"only dots)")
    for k in ("sweep", "observation"):
        if not isinstance(raw.get(k), Mapping):
            fail(k, f"missing table [{k}]" if k not in raw else
                 f"expected a table [{k}], got {_short(raw[k])}")
    if "name" in raw["sweep"] and raw["sweep"]["name"] != name:
        fail("sweep.name", f"{_short(raw['sweep']['name'])} differs from the case's name "
                           f"{name!r}; the case's top-level name names the run: remove it")
    try:
        cfg = load_config({"name": name, **raw["sweep"]})
    except InputError as exc:
        raise InputError(f"sweep.{exc}") from None
    check_mode_labels(cfg.space, "sweep.space.mode")
    obs = Observation.from_dict(raw["observation"], prefix="observation.")
    check_search(cfg, obs, "sweep.", "observation.")
    opts = dict(CASE_OPTIONS)
    given = raw.get("inverse", {})
    if not isinstance(given, Mapping):
        fail("inverse", f"expected a table, got {_short(given)}")
    for k, v in given.items():
        if k not in CASE_OPTIONS:
            fail(f"inverse.{_short(k, plain=True)}",
                 f"unknown option; allowed: {', '.join(CASE_OPTIONS)}")
        opts[k] = v
    return Case(name, cfg, obs, check_options(opts, "inverse."))


def check_search(cfg: SweepConfig, obs: Observation, sweep: str = "",
                 observation: str = "") -> None:
    """What an inverse search is asked must have an answer (issue 37), checked on the user's
    prior before the search adds its nuisance parameters (they are the search's own, so they
    never make a prior that sweeps nothing searchable): the prior varies something besides
    the ``mode`` label, or its modes switch off parameters it gives (then the modes' falls
    differ); the observation's datum is in the scene (fallsweep.space.scene.check_datum).
    ``sweep`` / ``observation``: the key prefixes (``sweep.`` and ``observation.`` in a case
    file)."""
    swept = [k for k, v in cfg.space.items() if spec_kind(v) != "fixed" and k != "mode"]
    modes = cfg.space.get("mode", {}).get("values") or ()
    differ = len({tuple(sorted(set(inactive_in(m)) & set(cfg.space))) for m in modes}) > 1
    if not swept and not differ:
        what = ("names no parameter" if not cfg.space else
                "varies only the mode label, which changes no fall here" if modes else
                "gives fixed values only")
        fail(f"{sweep}space", f"nothing is swept: the prior {what}; an inverse search needs at "
                              f"least one parameter with a range, distribution, values or grid "
                              f"(the nuisance parameters it adds do not count)")
    d = cfg.to_dict()
    check_datum(obs.datum, d["environment"], d["space"], f"{observation}datum",
                f"{sweep}environment")


def check_int(key, v, lo=1, hi=None) -> int:
    """An integer >= ``lo`` (and <= ``hi``; not a bool)."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        fail(key, f"expected an integer >= {lo}, got {_short(v)}")
    if hi is not None and v > hi:
        fail(key, f"{_short(v)} exceeds the allowed maximum {hi}")
    return int(v)


def check_fraction(key, v, closed_top=True) -> float:
    """A number in (0, 1] (or (0, 1) without ``closed_top``)."""
    ok = isinstance(v, (int, float, np.floating)) and not isinstance(v, bool) and 0 < v and \
        (v <= 1 if closed_top else v < 1)
    if not ok:
        fail(key, f"expected a number in (0, 1{']' if closed_top else ')'}, got {_short(v)}")
    return float(v)


def check_options(opts: Mapping, prefix: str = "") -> dict:
    """Validated search options (keys of CASE_OPTIONS); InputError naming ``prefix + key``."""
    out = dict(opts)
    bud = out.get("budget")
    if bud is not None and bud != "auto":   # "auto": until the answer stops moving (replicates)
        if isinstance(bud, bool) or not isinstance(bud, (int, np.integer)) or bud < 1:
            fail(prefix + "budget", f"expected an integer >= 1 or \"auto\", got {_short(bud)}")
        out["budget"] = check_int(prefix + "budget", bud, 1, MAX_BUDGET)
    for k in ("top_k", "batch_size", "rounds", "replicates", "max_falls"):
        if out.get(k) is not None:
            out[k] = check_int(prefix + k, out[k], 1,
                               {"batch_size": MAX_BATCH, "max_falls": MAX_BUDGET}.get(k))
    w = out.get("max_wall_s")
    if w is not None:
        ok = isinstance(w, (int, float, np.floating)) and not isinstance(w, bool) \
            and math.isfinite(w) and w > 0
        if not ok:
            fail(f"{prefix}max_wall_s", f"expected a number of seconds > 0, got {_short(w)}")
        out["max_wall_s"] = float(w)
    if "budget" in out:                    # options that apply to one kind of budget only
        auto = out["budget"] == "auto"
        for k in ("max_falls", "max_wall_s"):
            if out.get(k) is not None and not auto:
                fail(prefix + k, f"applies to budget = \"auto\" only (the budget is "
                                 f"{out['budget']} falls)")
        if auto and out.get("rounds") is not None:
            fail(prefix + "rounds", "a fixed number of rounds and budget = \"auto\" exclude "
                                    "each other")
    b = out.get("replicate_backends")
    if b is not None:
        if isinstance(b, str) or not isinstance(b, (list, tuple)) or not b \
                or not all(isinstance(x, str) and x in BACKENDS for x in b):
            fail(f"{prefix}replicate_backends", f"expected a list of backends "
                                                f"({', '.join(BACKENDS)}), got {_short(b)}")
        out["replicate_backends"] = [str(x) for x in b]
    if out.get("seed") is not None:      # the sweep config's seed bounds (a 64-bit seed)
        out["seed"] = check_int(prefix + "seed", out["seed"], *SCHEMA["seed"].bounds)
    m = out.get("method")
    if m is not None and (not isinstance(m, str) or m not in METHODS):
        fail(f"{prefix}method", f"{_short(m)} is not allowed; allowed: {', '.join(METHODS)}")
    if "unknown_facing" in out and not isinstance(out["unknown_facing"], bool):
        fail(f"{prefix}unknown_facing",
             f"expected true or false, got {_short(out['unknown_facing'])}")
    if out.get("elite_fraction") is not None:
        out["elite_fraction"] = ef = check_fraction(prefix + "elite_fraction",
                                                    out["elite_fraction"], closed_top=False)
        b = out.get("budget")
        if (isinstance(b, (int, np.integer)) and out.get("method", "cem") in ("cem", None)
                and ef * b <= 1):
            fail(f"{prefix}elite_fraction", f"{ef:g} keeps fewer than two of the {b} falls of "
                 f"{prefix}budget (ceil({ef:g} x {b}) = {math.ceil(ef * b)}), and the CEM "
                 f"refits its proposal from them; allowed: above 1/budget = {1 / b:.3g}")
    if out.get("accept_fraction") is not None:
        out["accept_fraction"] = check_fraction(prefix + "accept_fraction",
                                                out["accept_fraction"])
    r = out.get("posterior")
    if r is not None and (not isinstance(r, str) or r not in POSTERIORS):
        fail(f"{prefix}posterior", f"{_short(r)} is not allowed; allowed: {', '.join(POSTERIORS)}")
    e = out.get("ess_target")
    if e is not None:
        ok = isinstance(e, (int, float, np.floating)) and not isinstance(e, bool) \
            and math.isfinite(e) and 1 <= e <= MAX_BUDGET
        if not ok:
            fail(f"{prefix}ess_target", f"expected a number >= 1, got {_short(e)}")
        out["ess_target"] = float(e)
    nu = out.get("nuisance", True)
    if not isinstance(nu, (bool, Mapping)):
        fail(f"{prefix}nuisance", f"expected true, false or a table of space specs "
                                  f"{{parameter: spec}}, got {_short(nu)}")
    if isinstance(nu, Mapping):
        from fallsweep.space import validate_space
        try:
            validate_space(dict(nu))
        except InputError as exc:
            raise InputError(f"{prefix}nuisance.{str(exc).removeprefix('space.')}") from None
    t = out.get("accept_threshold")
    if t is not None:
        try:
            ok = not isinstance(t, bool) and isinstance(t, (int, float, np.floating)) \
                and math.isfinite(t) and t >= 0
        except OverflowError:                      # an integer beyond float
            ok = False
        if not ok:
            fail(f"{prefix}accept_threshold", f"expected a number >= 0, got {_short(t)}")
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
    if not isinstance(obs, (str, PathLike)):
        fail("observation", f"expected an Observation, a table or a file, got {_short(obs)}")
    return Observation.from_file(obs)
