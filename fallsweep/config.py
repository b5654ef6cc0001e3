"""Sweep configuration: TOML files, named presets, dotted overrides and validation.

A sweep configuration says which subject falls (nominal stature, mass, sex), onto what scene
(floor, platform, wall, railing), how it is simulated (duration, time step, ROM set) and which
initial conditions, pushes, set-up motions and model fields are swept (the ``space`` table)
with which sampling plan (``fallsweep.space``).

Everything is checked once, here, before anything is compiled: an unknown key, a wrong type, a
value outside the physical bounds of its parameter, or a parameter name without its unit suffix
raises :class:`ConfigError` whose one-line message starts with the dotted key, e.g.::

    space.push_force_N.range: upper bound 1e+07 exceeds the allowed 0-20000 N

Sources of truth (one place each):

* :data:`SCHEMA` - every top-level and section key, with type, default, unit and allowed range.
* :data:`PARAMETERS` - every sweepable parameter, with unit and physical bounds; the
  ``joint.<dof>_deg`` and ``drive.<dof>_deg`` families take their bounds from the DoF's range of
  motion (fallsweep.body.joints, seed Table 3) in the configured ``simulation.rom_set``.
* :data:`PRESETS` - named configurations read from the repository's ``configs/*.toml``.

Overrides (``--set`` on the command line) use the same dotted keys as the file::

    load_config("configs/quickstart.toml", ["subject.stature_m=1.80",
                                            "space.push_force_N.values=[100, 200]"])

The value after ``=`` is read as a TOML value (number, string, array, inline table, boolean);
anything TOML cannot read is taken as a bare string.  Optional keys (``environment.*``) take
``none`` to unset them.

This module is pure Python (stdlib + the pure-Python DoF and segment tables); it never imports
JAX or MuJoCo.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from fallsweep.body.joints import DOFS, DOF_NAMES
from fallsweep.body.segments import SEGMENTS

__all__ = [
    "ConfigError", "Field", "SCHEMA", "Param", "PARAMETERS", "PARAMETER_FAMILIES", "PRESETS",
    "SweepConfig", "load_config", "parse_override", "apply_overrides", "parameter",
    "validate_space", "spec_kind", "spec_support", "CONFIG_DIR", "NORMAL_SD_MARGIN",
    "SimulationConfig", "SubjectConfig", "EnvironmentConfig",
]


class ConfigError(ValueError):
    """Invalid configuration; the message is one line starting with the dotted key."""


# --------------------------------------------------------------------------------------------
# Schema of the top level and the fixed sections
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Field:
    """One configuration key.

    kind: "int", "float", "str", "choice", "int_or_auto", "float_or_none", "railing_or_none",
    "names" (a list of strings, each one of ``choices``).
    bounds: (lo, hi) inclusive for numbers; ``lo_open`` makes the lower bound exclusive.
    """

    kind: str
    default: Any
    doc: str
    unit: str = ""
    bounds: tuple[float, float] | None = None
    lo_open: bool = False
    choices: tuple[str, ...] = ()
    pattern: str | None = None


_NAME_RE = r"[A-Za-z0-9_.-]+"
_JOINT_NAMES = tuple(dict.fromkeys(d.joint for d in DOFS))

#: The whole configuration schema.  A value that is a dict is a section.
SCHEMA: dict[str, Any] = {
    "name": Field("str", "sweep", "run name, used for the run folder (letters, digits, _ . -)",
                  pattern=_NAME_RE),
    "seed": Field("int", 0, "seed of the sampling plan (random, sobol, lhs)",
                  bounds=(0, 2 ** 63 - 1)),
    "n_samples": Field("int", 256, "number of falls for random/sobol/lhs plans (ignored by grid)",
                       bounds=(1, 100_000_000)),
    "plan": Field("choice", "random", "sampling plan of the space (fallsweep.space)",
                  choices=("grid", "random", "sobol", "lhs")),
    "chunk_size": Field("int_or_auto", "auto",
                        "falls per batched call, or \"auto\" to size it to the device",
                        bounds=(1, 10_000_000)),
    "backend": Field("choice", "mjx",
                     "simulation back end: \"mjx\" (JAX on MuJoCo MJX: CPU or GPU, float32) or "
                     "\"native\" (MuJoCo C with the same laws compiled, float64, all CPU cores; "
                     "fallsweep.physics.native)", choices=("mjx", "native")),
    "output_dir": Field("str", "results", "folder under which the run folder is created"),
    "simulation": {
        "duration_s": Field("float", 3.0, "simulated time of each fall", "s", (0.05, 30.0)),
        "dt_s": Field("float", 5.0e-4, "integration time step (fallsweep.body.builder)", "s",
                      (1.0e-5, 5.0e-3)),
        "rom_set": Field("choice", "seed",
                         "range-of-motion set of seed Table 3: \"seed\" or the bracketed "
                         "\"restricted\" values (fallsweep.body.joints, decision D3)",
                         choices=("seed", "restricted")),
        "locked_dofs": Field("names", (),
                             "DoFs (or whole joints, e.g. \"lumbar\") held at their initial "
                             "angle for the whole fall, as the seed constrains the upper torso "
                             "in its scenario 1", choices=tuple(DOF_NAMES) + _JOINT_NAMES),
    },
    "subject": {
        "stature_m": Field("float", 1.75, "nominal stature (space.stature_m overrides it)", "m",
                           (1.0, 2.2)),
        "mass_kg": Field("float", 75.0, "nominal body mass (space.mass_kg overrides it)", "kg",
                         (20.0, 200.0)),
        "sex": Field("choice", "male", "anthropometric tables (de Leva 1996)",
                     choices=("male", "female")),
    },
    "environment": {
        "platform_height_m": Field("float_or_none", None,
                                   "platform top above the floor; absent = subject on the floor",
                                   "m", (0.0, 100.0), lo_open=True),
        "platform_edge_x_m": Field("float", 0.3, "x of the platform's front edge (body at x=0)",
                                   "m", (-10.0, 10.0)),
        "wall_x_m": Field("float_or_none", None, "x of a wall face; absent = no wall", "m",
                          (-50.0, 50.0)),
        "railing": Field("railing_or_none", None,
                         "horizontal bar [x_m, z_m, radius_m] along y; absent = no railing",
                         "m", (-100.0, 100.0)),
        "no_contact_segments": Field("names", (),
                                     "segments without environment contact (the seed's "
                                     "\"deactivated\" left upper arm in its scenario 5)",
                                     choices=tuple(SEGMENTS)),
    },
    "space": "table of parameter name -> spec (see PARAMETERS and validate_space)",
}

_RAILING_RADIUS_M = (0.0, 1.0)  # exclusive lower bound


# --------------------------------------------------------------------------------------------
# Registry of sweepable parameters
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Param:
    """A sweepable parameter: unit, physical bounds (inclusive unless ``lo_open``) and meaning.

    categorical parameters take strings; ``choices`` empty means free labels."""

    name: str
    unit: str
    lo: float
    hi: float
    doc: str
    lo_open: bool = False
    categorical: bool = False
    choices: tuple[str, ...] = ()


def _p(name, unit, lo, hi, doc, **kw) -> Param:
    return Param(name, unit, float(lo), float(hi), doc, **kw)


_CAT = dict(categorical=True)

#: The fixed sweepable parameters (the joint./drive. families are in PARAMETER_FAMILIES).
PARAMETERS: dict[str, Param] = {p.name: p for p in (
    _p("root_height_offset_m", "m", -0.5, 2.0,
       "vertical offset of the whole body from standing on its support (>0 starts airborne)"),
    _p("pitch_deg", "deg", -180, 180,
       "initial rotation of the whole body about world y (right-hand rule: + leans it "
       "forward, toward +x)"),
    _p("roll_deg", "deg", -180, 180, "initial rotation of the whole body about world x"),
    _p("yaw_deg", "deg", -180, 180, "initial heading about world z (0 = facing +x)"),
    _p("vx_mps", "m/s", -10, 10, "initial root linear velocity, world x (forward)"),
    _p("vy_mps", "m/s", -10, 10, "initial root linear velocity, world y (to the left)"),
    _p("vz_mps", "m/s", -10, 10, "initial root linear velocity, world z (up)"),
    _p("wx_radps", "rad/s", -20, 20, "initial root angular velocity about world x"),
    _p("wy_radps", "rad/s", -20, 20,
       "initial root angular velocity about world y (+ = pitching forward)"),
    _p("wz_radps", "rad/s", -20, 20, "initial root angular velocity about world z"),
    _p("push_force_N", "N", 0, 20000, "magnitude of the external push"),
    _p("push_azimuth_deg", "deg", -360, 360,
       "push direction in the horizontal plane, 0 = +x (forward), 90 = +y (to the left)"),
    _p("push_elevation_deg", "deg", -90, 90, "push direction above the horizontal plane"),
    Param("push_segment", "", 0.0, 0.0, "segment the push acts on (fallsweep.body.segments)",
          categorical=True, choices=SEGMENTS),
    _p("push_height_frac", "", 0, 1,
       "push point along the segment, 0 = proximal joint, 1 = distal end"),
    _p("push_t0_s", "s", 0, 30, "push onset time (must fall inside simulation.duration_s)"),
    _p("push_duration_s", "s", 0, 5, "push duration (rectangular pulse)"),
    _p("drive_duration_s", "s", 0, 5,
       "duration of the prescribed set-up motion toward the drive.* targets, then released"),
    _p("platform_height_m", "m", 0, 100, "platform top above the floor", lo_open=True),
    _p("platform_edge_x_m", "m", -10, 10, "x of the platform's front edge"),
    _p("friction", "", 0, 2, "Coulomb friction coefficient body-environment"),
    _p("ground_stiffness_scale", "", 0.1, 10,
       "factor on the environment contact stiffness (49 CFR 572.32 head-drop fit = 1)"),
    _p("stature_m", "m", 1.0, 2.2, "subject stature"),
    _p("mass_kg", "kg", 20, 200, "subject body mass"),
    Param("mode", "", 0.0, 0.0,
          "label of the fall mode (free strings, e.g. slip, walk_off, jump, push)", **_CAT),
)}

#: Families of parameters with one member per DoF: prefix -> description.  Members are named
#: ``<prefix>.<dof name>_deg`` for the 26 DoF names of fallsweep.body.joints.DOF_NAMES.
PARAMETER_FAMILIES: dict[str, str] = {
    "joint": "initial angle of the DoF (deg); bounds = its ROM in simulation.rom_set",
    "drive": "target angle of the prescribed set-up motion (deg); bounds = its ROM",
}

_DOF = {d.name: d for d in DOFS}


def parameter(name: str, rom_set: str = "seed") -> Param | None:
    """The registered parameter ``name`` (with the ROM of ``rom_set`` for joint./drive.), or
    None when the name is not registered."""
    if name in PARAMETERS:
        return PARAMETERS[name]
    prefix, dot, rest = name.partition(".")
    if dot and prefix in PARAMETER_FAMILIES and rest.endswith("_deg") and rest[:-4] in _DOF:
        d = _DOF[rest[:-4]]
        lo, hi = d.rom_deg if rom_set == "seed" else d.rom_restricted_deg
        what = "initial angle" if prefix == "joint" else "set-up motion target"
        return Param(name, "deg", float(lo), float(hi), f"{what} of {d.name} ({d.source})")
    return None


def _all_parameter_names() -> list[str]:
    names = list(PARAMETERS)
    for prefix in PARAMETER_FAMILIES:
        names += [f"{prefix}.{n}_deg" for n in DOF_NAMES]
    return names


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------

_SUFFIXES = ("_m", "_deg", "_mps", "_radps", "_N", "_s", "_kg", "_frac", "_rad", "_cm", "_mm",
             "_kN", "_ms", "_g", "_lb", "_ft")


def _stem(name: str) -> str:
    for suf in sorted(_SUFFIXES, key=len, reverse=True):
        if name.endswith(suf) and len(name) > len(suf):
            return name[: -len(suf)]
    return name


def _suggest(name: str, candidates) -> str:
    """'; did you mean X' for a name that differs only by its unit suffix, or a close spelling."""
    candidates = list(candidates)
    stem = _stem(name)
    for c in candidates:
        if c != name and (_stem(c) == name or _stem(c) == stem) and c.startswith(stem):
            return f"; did you mean {c} (the unit suffix is part of the name)?"
    close = difflib.get_close_matches(name, candidates, n=1, cutoff=0.75)
    return f"; did you mean {close[0]}?" if close else ""


def _num(x: float) -> str:
    """Compact number: 20000, 0.0005, 1e7 (not 1e+07)."""
    text = f"{x:g}"
    if "e" in text:
        mant, exp = text.split("e")
        text = f"{mant}e{int(exp)}"
    return text


def _allowed(lo: float, hi: float, unit: str, lo_open: bool = False) -> str:
    u = f" {unit}" if unit else ""
    if lo_open:
        return f"{_num(lo)} (exclusive) to {_num(hi)}{u}"
    a, b = _num(lo), _num(hi)
    sep = "-" if lo >= 0 and "e" not in a + b else " to "
    return f"{a}{sep}{b}{u}"


def _fail(key: str, msg: str):
    raise ConfigError(f"{key}: {msg}")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_number(key: str, v, lo: float, hi: float, unit: str, lo_open=False,
                  what: str | None = None) -> float:
    """A finite number within [lo, hi] (or (lo, hi]); returns it as float."""
    if not _is_number(v):
        _fail(key, f"expected a number, got {v!r} ({type(v).__name__})")
    v = float(v)
    if not math.isfinite(v):
        _fail(key, f"{v!r} is not finite")
    label = f"{what} {_num(v)}" if what else _num(v)
    if v > hi:
        _fail(key, f"{label} exceeds the allowed {_allowed(lo, hi, unit, lo_open)}")
    if lo_open and v <= lo:
        _fail(key, f"{label} is not above the allowed {_allowed(lo, hi, unit, lo_open)}")
    if v < lo:
        _fail(key, f"{label} is below the allowed {_allowed(lo, hi, unit, lo_open)}")
    return v


# --------------------------------------------------------------------------------------------
# Fixed sections
# --------------------------------------------------------------------------------------------

def _check_field(key: str, f: Field, v):
    if f.kind == "int" or (f.kind == "int_or_auto" and v != "auto"):
        if isinstance(v, bool) or not isinstance(v, int):
            extra = ' or "auto"' if f.kind == "int_or_auto" else ""
            _fail(key, f"expected an integer{extra}, got {v!r}")
        lo, hi = f.bounds
        if not lo <= v <= hi:
            _fail(key, f"{v} is outside the allowed {_allowed(lo, hi, f.unit)}")
        return v
    if f.kind == "int_or_auto":
        return v
    if f.kind == "float" or (f.kind == "float_or_none" and v is not None):
        return _check_number(key, v, *f.bounds, f.unit, f.lo_open)
    if f.kind == "float_or_none":
        return None
    if f.kind in ("str", "choice"):
        if not isinstance(v, str):
            _fail(key, f"expected a string, got {v!r}")
        if f.kind == "choice" and v not in f.choices:
            _fail(key, f"{v!r} is not allowed; allowed: {', '.join(f.choices)}"
                       f"{_suggest(v, f.choices)}")
        if f.pattern and not re.fullmatch(f.pattern, v):
            _fail(key, f"{v!r} may contain only letters, digits and _ . -")
        return v
    if f.kind == "railing_or_none":
        if v is None:
            return None
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            _fail(key, f"expected [x_m, z_m, radius_m], got {v!r}")
        x = _check_number(f"{key}[0]", v[0], *f.bounds, "m")
        z = _check_number(f"{key}[1]", v[1], *f.bounds, "m")
        r = _check_number(f"{key}[2]", v[2], *_RAILING_RADIUS_M, "m", lo_open=True)
        return (x, z, r)
    if f.kind == "names":
        if isinstance(v, str) or not isinstance(v, (list, tuple)):
            _fail(key, f"expected a list of names, got {v!r}")
        for x in v:
            if not isinstance(x, str) or x not in f.choices:
                _fail(key, f"{x!r} is not allowed; allowed: {', '.join(f.choices)}"
                           f"{_suggest(str(x), f.choices)}")
        return tuple(v)
    raise AssertionError(f.kind)  # pragma: no cover


_NONE_STRINGS = ("none", "null")


def _check_section(prefix: str, schema: dict, raw) -> dict:
    if not isinstance(raw, Mapping):
        _fail(prefix, f"expected a table, got {raw!r}")
    for k in raw:
        if k not in schema:
            _fail(f"{prefix}.{k}", f"unknown key; allowed: {', '.join(schema)}"
                                   f"{_suggest(k, schema)}")
    out = {}
    for k, f in schema.items():
        v = raw.get(k, f.default)
        if f.kind.endswith("_or_none") and isinstance(v, str) and v.lower() in _NONE_STRINGS:
            v = None
        out[k] = _check_field(f"{prefix}.{k}", f, v)
    return out


# --------------------------------------------------------------------------------------------
# The space table
# --------------------------------------------------------------------------------------------

_SPEC_KEYS = ("value", "values", "range", "dist", "mean", "sd", "grid")
_DISTS = ("uniform", "normal", "truncnormal")
#: normal specs must keep mean +- this many sd inside the parameter's bounds (samples are
#: truncated at the bounds; at 4 sd that cuts < 1e-4 of the mass).
NORMAL_SD_MARGIN = 4.0


def spec_kind(spec: Mapping) -> str:
    """Kind of a validated (canonical) spec: fixed, values, grid, uniform, normal, truncnormal."""
    if "value" in spec:
        return "fixed"
    if "values" in spec:
        return "values"
    if "grid" in spec:
        return "grid"
    return spec["dist"]


def _flatten_space(raw) -> dict:
    """``space.joint.<dof>_deg`` written as a nested TOML table -> flat ``joint.<dof>_deg``."""
    if not isinstance(raw, Mapping):
        _fail("space", f"expected a table of parameter specs, got {raw!r}")
    out = {}
    for k, v in raw.items():
        if k in PARAMETER_FAMILIES and isinstance(v, Mapping) and not (set(v) & set(_SPEC_KEYS)):
            for sub, spec in v.items():
                out[f"{k}.{sub}"] = spec
        else:
            out[k] = v
    return out


def _check_categorical(key: str, p: Param, v) -> str:
    if not isinstance(v, str):
        _fail(key, f"{p.name} is categorical; expected a string, got {v!r}")
    if p.choices and v not in p.choices:
        _fail(key, f"{v!r} is not allowed; allowed: {', '.join(p.choices)}"
                   f"{_suggest(v, p.choices)}")
    return v


def _check_spec(key: str, p: Param, spec) -> dict:
    """Validate one spec; return its canonical form (floats for numeric parameters)."""
    num = lambda k, v, what=None: _check_number(k, v, p.lo, p.hi, p.unit, p.lo_open, what)  # noqa
    if not isinstance(spec, Mapping):
        if isinstance(spec, (list, tuple)):
            _fail(key, "a list needs a key: write {values = [...]} or {range = [lo, hi]}")
        if p.categorical:
            return {"value": _check_categorical(key, p, spec)}
        return {"value": num(key, spec)}
    for k in spec:
        if k not in _SPEC_KEYS:
            _fail(f"{key}.{k}", f"unknown spec key; allowed: {', '.join(_SPEC_KEYS)}"
                                f"{_suggest(k, _SPEC_KEYS)}")
    given = set(spec)
    heads = [k for k in ("value", "values", "grid") if k in given]
    if len(heads) > 1 or (heads and given & {"range", "dist", "mean", "sd"}):
        _fail(key, f"give one of value, values, grid or a distribution; got "
                   f"{' and '.join(sorted(given))}")
    if p.categorical and not given <= {"value", "values"}:
        _fail(key, f"{p.name} is categorical; use a string or {{values = [...]}}")
    if "value" in spec:
        return _check_spec(f"{key}.value", p, spec["value"])
    if "values" in spec:
        vals = spec["values"]
        if not isinstance(vals, (list, tuple)) or not vals:
            _fail(f"{key}.values", f"expected a non-empty list, got {vals!r}")
        chk = (lambda i, v: _check_categorical(f"{key}.values[{i}]", p, v)) if p.categorical \
            else (lambda i, v: num(f"{key}.values[{i}]", v))
        out = [chk(i, v) for i, v in enumerate(vals)]
        if len(set(out)) != len(out):
            _fail(f"{key}.values", "contains duplicates")
        return {"values": out}
    if "grid" in spec:
        g = spec["grid"]
        if not isinstance(g, (list, tuple)) or len(g) != 3:
            _fail(f"{key}.grid", f"expected [lo, hi, n], got {g!r}")
        lo = num(f"{key}.grid", g[0], "lower bound")
        hi = num(f"{key}.grid", g[1], "upper bound")
        n = g[2]
        if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 1_000_000:
            _fail(f"{key}.grid", f"n = {n!r} must be an integer from 2 to 1000000")
        if not lo < hi:
            _fail(f"{key}.grid", f"lower bound {_num(lo)} is not below upper bound {_num(hi)}")
        return {"grid": [lo, hi, n]}
    dist = spec.get("dist", "uniform" if "range" in spec else None)
    if dist is None:
        _fail(key, "expected a number, {values = [...]}, {grid = [lo, hi, n]}, "
                   "{range = [lo, hi]} or {dist = ..., ...}")
    if dist not in _DISTS:
        _fail(f"{key}.dist", f"{dist!r} is not allowed; allowed: {', '.join(_DISTS)}"
                             f"{_suggest(str(dist), _DISTS)}")
    need = {"uniform": {"range"}, "normal": {"mean", "sd"},
            "truncnormal": {"mean", "sd", "range"}}[dist]
    have = given - {"dist"}
    if need - have:
        _fail(key, f"dist = \"{dist}\" needs {', '.join(sorted(need - have))}")
    if have - need:
        extra = ', '.join(sorted(have - need))
        hint = "; use dist = \"truncnormal\" for a bounded normal" if dist == "normal" else ""
        _fail(key, f"dist = \"{dist}\" does not take {extra}{hint}")
    out: dict[str, Any] = {"dist": dist}
    if "range" in need:
        r = spec["range"]
        if not isinstance(r, (list, tuple)) or len(r) != 2:
            _fail(f"{key}.range", f"expected [lo, hi], got {r!r}")
        lo = num(f"{key}.range", r[0], "lower bound")
        hi = num(f"{key}.range", r[1], "upper bound")
        if not lo < hi:
            _fail(f"{key}.range", f"lower bound {_num(lo)} is not below upper bound {_num(hi)}")
        out["range"] = [lo, hi]
    if "mean" in need:
        m = spec["mean"]
        if not _is_number(m) or not math.isfinite(m):
            _fail(f"{key}.mean", f"expected a finite number, got {m!r}")
        sd = spec["sd"]
        if not _is_number(sd) or not math.isfinite(sd) or sd <= 0:
            _fail(f"{key}.sd", f"expected a positive number, got {sd!r}")
        m, sd = float(m), float(sd)
        if dist == "normal":
            num(f"{key}.mean", m)
            a, b = m - NORMAL_SD_MARGIN * sd, m + NORMAL_SD_MARGIN * sd
            if a < p.lo or b > p.hi:
                _fail(key, f"mean {_num(m)} +- {NORMAL_SD_MARGIN:g} sd spans {_num(a)} to "
                           f"{_num(b)}, beyond the allowed {_allowed(p.lo, p.hi, p.unit)}; "
                           f"use dist = \"truncnormal\" with a range")
        out["mean"], out["sd"] = m, sd
    return out


def spec_support(spec: Mapping, p: Param) -> tuple[float, float]:
    """Smallest and largest value a canonical numeric spec can produce."""
    k = spec_kind(spec)
    if k == "fixed":
        return spec["value"], spec["value"]
    if k == "values":
        return min(spec["values"]), max(spec["values"])
    if k == "grid":
        return spec["grid"][0], spec["grid"][1]
    if k == "normal":
        return max(p.lo, spec["mean"] - NORMAL_SD_MARGIN * spec["sd"]), \
            min(p.hi, spec["mean"] + NORMAL_SD_MARGIN * spec["sd"])
    return tuple(spec["range"])


def validate_space(raw, plan: str = "random", rom_set: str = "seed",
                   duration_s: float | None = None) -> dict[str, dict]:
    """Validate a ``space`` table; returns {parameter name: canonical spec} in the given order.

    Canonical specs: {"value": v}, {"values": [...]}, {"grid": [lo, hi, n]},
    {"dist": "uniform", "range": [lo, hi]}, {"dist": "normal", "mean": m, "sd": s},
    {"dist": "truncnormal", "mean": m, "sd": s, "range": [lo, hi]}.
    """
    out = {}
    for name, spec in _flatten_space(raw).items():
        if not isinstance(name, str):
            _fail("space", f"parameter names must be strings, got {name!r}")
        key = f"space.{name}"
        p = parameter(name, rom_set)
        if p is None:
            prefix, dot, rest = name.partition(".")
            if dot and prefix in PARAMETER_FAMILIES:
                hint = _suggest(name, [f"{prefix}.{n}_deg" for n in DOF_NAMES])
                _fail(key, "unknown DoF" + (hint or f"; DoF names: {', '.join(DOF_NAMES)}"))
            _fail(key, f"unknown parameter{_suggest(name, _all_parameter_names())}"
                       " (registry: fallsweep.config.PARAMETERS)")
        c = _check_spec(key, p, spec)
        kind = spec_kind(c)
        if plan == "grid" and kind in _DISTS:
            _fail(key, f"dist = \"{kind}\" cannot be sampled by plan = \"grid\"; "
                       "use values or grid = [lo, hi, n]")
        if duration_s is not None and name in ("push_t0_s", "drive_duration_s"):
            lo, hi = spec_support(c, p)
            if hi >= duration_s:
                _fail(key, f"{_num(hi)} s is not before the end of the simulation "
                           f"(simulation.duration_s = {_num(duration_s)} s)")
        out[name] = c
    return out


# --------------------------------------------------------------------------------------------
# The validated configuration
# --------------------------------------------------------------------------------------------

def _section_class(name: str, schema: dict):
    cls = dataclasses.make_dataclass(
        name, [(k, Any) for k in schema], frozen=True, namespace={
            "__doc__": f"Validated [{name.lower().removesuffix('config')}] section: "
                       + "; ".join(f"{k} ({f.unit or f.kind}): {f.doc}" for k, f in schema.items())
        })
    cls.__module__ = __name__
    return cls


SimulationConfig = _section_class("SimulationConfig", SCHEMA["simulation"])
SubjectConfig = _section_class("SubjectConfig", SCHEMA["subject"])
EnvironmentConfig = _section_class("EnvironmentConfig", SCHEMA["environment"])
_SECTIONS = {"simulation": SimulationConfig, "subject": SubjectConfig,
             "environment": EnvironmentConfig}


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep configuration (build it with :func:`load_config`).

    ``space`` maps parameter names to canonical specs (see :func:`validate_space`), read-only.
    """

    name: str
    seed: int
    n_samples: int
    plan: str
    chunk_size: int | str
    backend: str
    output_dir: str
    simulation: Any
    subject: Any
    environment: Any
    space: Mapping[str, Mapping[str, Any]]

    def to_dict(self) -> dict:
        """Plain nested dict (JSON-able; railing as a list); ``load_config`` of it is equal."""
        d = {k: getattr(self, k) for k in SCHEMA if not isinstance(SCHEMA[k], (dict, str))}
        for sec in _SECTIONS:
            d[sec] = dataclasses.asdict(getattr(self, sec))
        if d["environment"]["railing"] is not None:
            d["environment"]["railing"] = list(d["environment"]["railing"])
        d["space"] = {k: _thaw(v) for k, v in self.space.items()}
        return d

    def canonical_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"),
                          allow_nan=False)

    def hash(self) -> str:
        """First 16 hex digits of the sha256 of the canonical JSON of :meth:`to_dict`."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:16]

    @property
    def n_falls(self) -> int:
        """Rows of the sampling plan: n_samples, or the full-factorial size for plan = "grid"."""
        if self.plan != "grid":
            return self.n_samples
        return math.prod(1 if spec_kind(v) == "fixed" else
                         len(v["values"]) if "values" in v else v["grid"][2]
                         for v in self.space.values())

    def swept(self) -> tuple[str, ...]:
        """Names of the parameters that vary (not fixed), in file order."""
        return tuple(k for k, v in self.space.items() if spec_kind(v) != "fixed")


def _validate(raw: Mapping) -> SweepConfig:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"config: expected a table, got {type(raw).__name__}")
    for k in raw:
        if k not in SCHEMA:
            _fail(k, f"unknown key; allowed: {', '.join(SCHEMA)}{_suggest(k, SCHEMA)}")
    top = {}
    for k, f in SCHEMA.items():
        if isinstance(f, Field):
            top[k] = _check_field(k, f, raw.get(k, f.default))
    secs = {s: _check_section(s, SCHEMA[s], raw.get(s, {})) for s in _SECTIONS}
    space = validate_space(raw.get("space", {}), top["plan"], secs["simulation"]["rom_set"],
                           secs["simulation"]["duration_s"])
    return SweepConfig(
        **top, **{s: _SECTIONS[s](**v) for s, v in secs.items()},
        space=MappingProxyType({k: _freeze(v) for k, v in space.items()}))


def _freeze(spec: dict) -> Mapping:
    """Read-only canonical spec: lists become tuples."""
    return MappingProxyType({k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()})


def _thaw(spec: Mapping) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in spec.items()}


# --------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------

def parse_override(text: str) -> tuple[str, Any]:
    """``"a.b=VALUE"`` -> ("a.b", value read as TOML, else the bare string)."""
    key, eq, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not eq or not key:
        raise ConfigError(f"{text!r}: an override is KEY=VALUE, e.g. subject.stature_m=1.80")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key, parsed


_DIST_FIELDS = ("range", "dist", "mean", "sd")


def _set_space(space: dict, parts: list[str], key: str, value):
    if parts and parts[0] in PARAMETER_FAMILIES and len(parts) >= 2:
        parts = [f"{parts[0]}.{parts[1]}", *parts[2:]]
    if not parts:
        raise ConfigError(f"{key}: name a parameter, e.g. space.push_force_N=300")
    name, rest = parts[0], parts[1:]
    if not rest:
        space[name] = value
        return
    if len(rest) > 1:
        raise ConfigError(f"{key}: too many parts after the parameter name")
    field = rest[0]
    old = space.get(name)
    is_dist = isinstance(old, Mapping) and not (set(old) & {"value", "values", "grid"})
    if field in _DIST_FIELDS and is_dist:
        space[name] = {**old, field: value}     # refine the distribution
    else:
        space[name] = {field: value}            # a new spec replaces the old one


def apply_overrides(raw: Mapping, overrides=()) -> dict:
    """Apply dotted overrides to a raw (unvalidated) config dict; returns a new dict.

    ``space.<name>.<field>`` replaces the parameter's spec, except that range/dist/mean/sd
    refine an existing distribution spec (so ``space.pitch_deg.sd=3`` keeps its mean)."""
    out = copy.deepcopy(dict(raw))
    if "space" in out:
        out["space"] = _flatten_space(out["space"])
    for text in overrides:
        key, value = parse_override(text) if isinstance(text, str) else text
        parts = key.split(".")
        if parts[0] == "space":
            space = out.setdefault("space", {})
            if not isinstance(space, dict):
                raise ConfigError("space: expected a table")
            _set_space(space, parts[1:], key, value)
            continue
        node = out
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{'.'.join(parts[:i + 1])}: is a value, not a table "
                                  f"(override {key})")
            node = nxt
        node[parts[-1]] = value
    return out


# --------------------------------------------------------------------------------------------
# Files and presets
# --------------------------------------------------------------------------------------------

#: The repository's preset folder (absent in a non-editable install: PRESETS is then empty).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None


def _load_presets(folder: Path) -> dict[str, dict]:
    if not folder.is_dir():
        return {}
    return {p.stem: _read_toml(p) for p in sorted(folder.glob("*.toml"))}


#: Named presets: file stem of configs/*.toml -> raw config dict (validate with load_config).
PRESETS: Mapping[str, dict] = MappingProxyType(_load_presets(CONFIG_DIR))


def load_config(path_or_dict, overrides=()) -> SweepConfig:
    """Load, override and validate a sweep configuration.

    path_or_dict: a TOML file path, a preset name (a key of PRESETS), a raw dict, or a
    SweepConfig (re-validated from its dict).  overrides: "dotted.key=VALUE" strings or
    (key, value) pairs, applied in order.  Raises ConfigError (one line naming the key)."""
    if isinstance(path_or_dict, SweepConfig):
        raw = path_or_dict.to_dict()
    elif isinstance(path_or_dict, Mapping):
        raw = path_or_dict
    else:
        p = Path(path_or_dict)
        if not p.exists() and str(path_or_dict) in PRESETS:
            raw = PRESETS[str(path_or_dict)]
        elif not p.exists():
            raise ConfigError(f"{path_or_dict}: no such file, and no preset of that name "
                              f"(presets: {', '.join(PRESETS) or 'none'})")
        else:
            raw = _read_toml(p)
    return _validate(apply_overrides(raw, list(overrides)))


# --------------------------------------------------------------------------------------------
# Help text (``fallsweep run --help``)
# --------------------------------------------------------------------------------------------

def _preset_summary(name: str) -> str:
    """First comment line of a preset file (its description), or ''."""
    path = CONFIG_DIR / f"{name}.toml"
    try:
        for line in path.read_text(encoding="utf-8").splitlines():
            text = line.lstrip("# ").strip()
            if line.startswith("#") and text:
                return text
    except OSError:
        pass
    return ""


def keys_help(width: int = 96) -> str:
    """Plain-text list of the presets, every config key (with default, unit and allowed range)
    and every sweepable parameter, for ``fallsweep run --help``; generated from SCHEMA,
    PARAMETERS and PRESETS so it cannot drift from what the validator accepts."""
    import textwrap

    out = ["presets (fallsweep run NAME, files in configs/):"]
    for name in PRESETS:
        out.append(f"  {name:22s} " + textwrap.shorten(_preset_summary(name), width - 25,
                                                         placeholder=" ..."))
    out.append("")
    out.append("config keys (in the file, or --set KEY=VALUE):")

    def field_line(key: str, f: Field) -> str:
        rng = ""
        if f.choices and f.kind == "choice":
            rng = " | ".join(f.choices)
        elif f.bounds is not None:
            rng = _allowed(*f.bounds, f.unit, f.lo_open)
        default = "none" if f.default is None else f.default
        return f"  {key:34s} default {default!s:8s} {rng}"

    for k, f in SCHEMA.items():
        if isinstance(f, Field):
            out.append(field_line(k, f))
    for sec, fields in SCHEMA.items():
        if isinstance(fields, dict):
            for k, f in fields.items():
                out.append(field_line(f"{sec}.{k}", f))
    out.append("")
    out.append("space parameters (space.NAME = value | {values=[...]} | {range=[lo, hi]} | "
               "{grid=[lo, hi, n]} | {dist=\"normal\"|\"truncnormal\", ...}):")
    for p in PARAMETERS.values():
        rng = ("one of the segments" if p.choices else "free labels") if p.categorical else \
            _allowed(p.lo, p.hi, p.unit, p.lo_open)
        out.append(textwrap.fill(f"{p.name:24s} {rng:22s} {p.doc}", width, initial_indent="  ",
                                 subsequent_indent=" " * 50))
    for prefix, doc in PARAMETER_FAMILIES.items():
        out.append(f"  {prefix + '.<dof>_deg':24s} {doc}")
    out.append(textwrap.fill("<dof>: " + ", ".join(DOF_NAMES), width, initial_indent="  ",
                             subsequent_indent="    "))
    return "\n".join(out)
