"""Sweep configuration: TOML files, named presets, dotted overrides and validation.

A sweep configuration says which subject falls (nominal stature, mass, sex), onto what scene
(floor, platform, wall, railing), how it is simulated (duration, time step, ROM set) and which
initial conditions, pushes, set-up motions and model fields are swept (the ``space`` table)
with which sampling plan (``fallsweep.space``).

Everything is checked once, here, before anything is compiled: an unknown key, a wrong type, a
value outside the physical bounds of its parameter, or a parameter name without its unit suffix
raises :class:`ConfigError` (fallsweep.errors.InputError, the same class) whose one-line message
starts with the dotted key, e.g.::

    space.push_force_N.range: upper bound 1e7 exceeds the allowed 0-20000 N

Sources of truth (one place each):

* :data:`SCHEMA` - every top-level and section key of the file, with type, default, unit and
  allowed range; a scene or subject key that is also a sweepable parameter
  (``environment.platform_height_m``, ``environment.platform_edge_x_m``, ``subject.stature_m``,
  ``subject.mass_kg``) takes its unit and bounds from the parameter and is checked by the same
  function (fallsweep.space.check_value).
* fallsweep.space - every sweepable parameter (unit, bounds, default), the spec grammar of the
  ``space`` table and the fall-mode rules; :data:`PARAMETERS`, :func:`parameter`,
  :func:`validate_space`, :func:`spec_kind` and :func:`spec_support` are re-exported here.
* :data:`PRESETS` - named configurations read from the repository's ``configs/*.toml``.

Overrides (``--set`` on the command line) use the same dotted keys as the file::

    load_config("configs/quickstart.toml", ["subject.stature_m=1.80",
                                            "space.push_force_N.values=[100, 200]"])

The value after ``=`` is read as a TOML value (number, string, array, inline table, boolean);
anything TOML cannot read is taken as a bare string.  Optional keys (``environment.*``) take
``none`` to unset them.

This module is pure Python (stdlib, the pure-Python DoF and segment tables, fallsweep.space); it
never imports JAX or MuJoCo.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import re
import textwrap
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from fallsweep.body.joints import DOFS, DOF_NAMES
from fallsweep.body.segments import SEGMENTS
from fallsweep.errors import InputError, allowed as _allowed, check_number as _check_number
from fallsweep.errors import fail as _fail, num as _num, suggest as _suggest
from fallsweep.space import (MODE_INACTIVE, NORMAL_SD_MARGIN, PARAMETER_FAMILIES, PARAMETERS,
                             Param, check_value, flatten_space, parameter, spec_kind,
                             spec_support, validate_space)

__all__ = [
    "ConfigError", "Field", "SCHEMA", "PRESETS", "SweepConfig", "load_config", "parse_override",
    "apply_overrides", "CONFIG_DIR", "SimulationConfig", "SubjectConfig", "EnvironmentConfig",
    "keys_help",
    # re-exported from fallsweep.space (the parameter space lives there)
    "Param", "PARAMETERS", "PARAMETER_FAMILIES", "parameter", "validate_space", "spec_kind",
    "spec_support", "NORMAL_SD_MARGIN",
]


#: Invalid configuration: fallsweep.errors.InputError itself (one type for configs,
#: observations, case files and device options), under the name the config's users know.
ConfigError = InputError


# --------------------------------------------------------------------------------------------
# Schema of the top level and the fixed sections
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Field:
    """One configuration key.

    kind: "int", "float", "str", "choice", "int_or_auto", "float_or_none", "railing_or_none",
    "names" (a list of strings, each one of ``choices``).
    bounds: (lo, hi) inclusive for numbers; ``lo_open`` makes the lower bound exclusive.
    param: the sweepable parameter (fallsweep.space.PARAMETERS) the key sets for the whole
    sweep; unit and bounds are the parameter's and its value is checked as the parameter's
    (build such a field with :func:`_param_field`).
    """

    kind: str
    default: Any
    doc: str
    unit: str = ""
    bounds: tuple[float, float] | None = None
    lo_open: bool = False
    choices: tuple[str, ...] = ()
    pattern: str | None = None
    param: str | None = None


def _param_field(name: str, kind: str, default, doc: str) -> Field:
    """A key that sets the sweepable parameter ``name`` for the whole sweep (its unit and
    bounds registered once, in fallsweep.space)."""
    p = PARAMETERS[name]
    return Field(kind, default, doc, p.unit, (p.lo, p.hi), p.lo_open, param=name)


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
        "stature_m": _param_field("stature_m", "float", 1.75,
                                  "nominal stature (space.stature_m overrides it)"),
        "mass_kg": _param_field("mass_kg", "float", 75.0,
                                "nominal body mass (space.mass_kg overrides it)"),
        "sex": Field("choice", "male", "anthropometric tables (de Leva 1996)",
                     choices=("male", "female")),
    },
    "environment": {
        "platform_height_m": _param_field("platform_height_m", "float_or_none", None,
                                          "platform top above the floor; absent = subject on "
                                          "the floor"),
        "platform_edge_x_m": _param_field("platform_edge_x_m", "float", 0.3,
                                          "x of the platform's front edge (body at x=0)"),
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
    "space": "table of parameter name -> spec (fallsweep.space: PARAMETERS, validate_space)",
}

_RAILING_RADIUS_M = (0.0, 1.0)  # exclusive lower bound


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
        if f.param is not None:
            return check_value(key, PARAMETERS[f.param], v)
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
        _fail("config", f"expected a table, got {type(raw).__name__}")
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
        _fail(repr(text), "an override is KEY=VALUE, e.g. subject.stature_m=1.80")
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
        _fail(key, "name a parameter, e.g. space.push_force_N=300")
    name, rest = parts[0], parts[1:]
    if not rest:
        space[name] = value
        return
    if len(rest) > 1:
        _fail(key, "too many parts after the parameter name")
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
        out["space"] = flatten_space(out["space"])
    for text in overrides:
        key, value = parse_override(text) if isinstance(text, str) else text
        parts = key.split(".")
        if parts[0] == "space":
            space = out.setdefault("space", {})
            if not isinstance(space, dict):
                _fail("space", "expected a table")
            _set_space(space, parts[1:], key, value)
            continue
        node = out
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                _fail('.'.join(parts[:i + 1]), f"is a value, not a table (override {key})")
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
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None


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
            _fail(str(path_or_dict), f"no such file, and no preset of that name "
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
        default = (f"; default: {p.default_from}" if p.default_from else
                   f"; default {p.default if isinstance(p.default, str) else _num(p.default)}"
                   if p.default is not None else "")
        out.append(textwrap.fill(f"{p.name:24s} {rng:22s} {p.doc}{default}", width,
                                 initial_indent="  ", subsequent_indent=" " * 50))
    for prefix, doc in PARAMETER_FAMILIES.items():
        out.append(f"  {prefix + '.<dof>_deg':24s} {doc}")
    out.append(textwrap.fill("<dof>: " + ", ".join(DOF_NAMES), width, initial_indent="  ",
                             subsequent_indent="    "))
    out.append("")
    out.append("fall modes (space.mode; fallsweep.space.modes): a mode switches off, at their "
               "defaults,")
    for mode, names in MODE_INACTIVE.items():
        out.append(textwrap.fill(f"{mode:24s} {', '.join(names)}", width, initial_indent="  ",
                                 subsequent_indent=" " * 27))
    out.append("  other labels switch nothing off")
    return "\n".join(out)
