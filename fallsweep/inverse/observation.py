"""What an investigator found at the scene: any subset of measurements, each with its own
uncertainty.

Observable items (every one optional, at least one required):

* ``positions``: world positions of segment centres of mass (landmarks) at rest, any subset of
  the axes x, y, z, with a standard deviation ``sd_m`` (one number, or one per axis).  A
  landmark is a segment name of fallsweep.body.segments or an alias: ``pelvis`` = lower_torso,
  ``l_hand`` / ``r_hand`` = the lower arm (forearm + hand, decision A3).
* ``label``: final posture label (supine, prone, left_side, right_side, sitting; the
  thresholds of fallsweep.posture) with the investigator's ``confidence`` in it.
* ``joints``: final joint angles, DoF names of fallsweep.body.joints, in degrees, with
  ``sd_deg``.
* ``landing``: landing distance of the head or pelvis (``distance_m``, ``sd_m``): the results
  table's ``landing.<head|pelvis>.distance_m``, x beyond the platform edge in a platform
  scene, else the horizontal distance from the start point.
* ``head_impact``: head injury evidence: ``present`` = true means the simulated peak head
  contact force (``injury.head.peak_force_N``) should exceed ``threshold_N``; with a
  ``confidence``.
* ``first_impact``: the segment that touched the ground first (``impact.first_segment``),
  with a ``confidence``.

Frame and datum: positions are world coordinates (x forward from the subject's start point, y
to the subject's left, z up from the floor).  In a platform scene the scene datum is the
platform's front edge, at ``environment.platform_edge_x_m`` of the sweep config: with
``datum = "platform_edge"`` the x values are measured from that edge (positive beyond it) and
are converted to world x when the discrepancy is computed; with ``datum = "world"`` (default)
they are world x already.

File format (TOML, or the same keys in JSON); in a case file the same table is
``[observation]``::

    datum = "world"
    [positions]
    head   = { x_m = 2.41, y_m = 0.05, z_m = 0.10, sd_m = 0.15 }
    pelvis = { x_m = 1.77, y_m = 0.00, sd_m = [0.2, 0.2, 0.1] }   # z not measured here
    [label]
    value = "prone"
    confidence = 0.9
    [joints]
    r_knee_flexion = { angle_deg = 40.0, sd_deg = 15.0 }
    [landing]
    pelvis = { distance_m = 1.2, sd_m = 0.3 }
    [head_impact]
    present = true
    threshold_N = 10000.0
    confidence = 0.9
    [first_impact]
    segment = "r_lower_arm"
    confidence = 0.6

Malformed or impossible input raises fallsweep.errors.InputError (a ValueError) with one line
starting with the field, e.g.
``positions.head.sd_m: expected a positive number, got -0.1``.  An unknown segment, DoF or
label is refused, and so is every magnitude no fall of the model can produce or no survey can
measure (the limits are module constants):

* positions: z from -FLOOR_TOLERANCE_M (0.3 m below the floor) to MAX_HEIGHT_M (the highest
  platform the parameter registry allows plus the tallest stature); |x|, |y| and landing
  distances up to POSITION_LIMIT_M (1 km);
* standard deviations: ``sd_m`` from SD_MIN_M (1 mm) to SD_MAX_M (10 m), ``sd_deg`` from
  SD_MIN_DEG (0.1 deg) to SD_MAX_DEG (180 deg).  Below the lower bound every residual would be
  thousands of sd (and at 5e-324 m every term overflows to the same cap, so the ranking would
  be the sample order); above the upper bound the term constrains nothing;
* joint angles within the DoF's range of motion (the seed set, fallsweep.body.joints) widened
  by JOINT_ROM_MARGIN_DEG (30 deg) on each side (the hard stops are compliant, a final angle
  can pass them a little; 4000 deg is a typo);
* ``head_impact.threshold_N`` from THRESHOLD_MIN_N (10 N) to THRESHOLD_MAX_N (1 MN): a head
  lying on the floor presses on it with its weight, 11 N for the lightest body the registry
  allows (20 kg) and about 43 N at 75 kg, so a lower threshold is met by a head at rest and
  tells no impact from none.

A table key given as None (``{"head_impact": None}`` through the Python API) is refused: it
would silently observe nothing; leave the key out instead.

A JSON file that repeats a key in one object is refused, naming the key (TOML refuses it
itself); files are read as UTF-8 (a byte-order mark is allowed).

Pure Python; never imports JAX or MuJoCo.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fallsweep.body.joints import DOF_NAMES, DOFS
from fallsweep.body.segments import SEGMENTS
from fallsweep.errors import InputError, fail, file_text, given_twice, num, suggest
from fallsweep.space.registry import PARAMETERS

__all__ = ["Observation", "Landmark", "Measure", "Label", "HeadImpact", "FirstImpact",
           "LANDMARK_ALIASES", "OBSERVABLE_LABELS", "FLOOR_TOLERANCE_M", "DEFAULT_CONFIDENCE",
           "POSITION_LIMIT_M", "MAX_HEIGHT_M", "SD_MIN_M", "SD_MAX_M", "SD_MIN_DEG", "SD_MAX_DEG",
           "JOINT_ROM_MARGIN_DEG", "THRESHOLD_MAX_N", "THRESHOLD_MIN_N", "joint_angle_bounds",
           "load_document",
           "mirror_segment",
           "mirror_dof"]

#: alias -> segment of fallsweep.body.segments
LANDMARK_ALIASES: dict[str, str] = {"pelvis": "lower_torso", "l_hand": "l_lower_arm",
                                    "r_hand": "r_lower_arm"}
#: labels an investigator can report (fallsweep.posture.LABELS less "upright")
OBSERVABLE_LABELS: tuple[str, ...] = ("supine", "prone", "left_side", "right_side", "sitting")
#: a measured z below -FLOOR_TOLERANCE_M (m) is below the floor: refused
FLOOR_TOLERANCE_M = 0.3
#: |x|, |y| of a landmark and |landing distance| (m): no fall the registry's parameters allow
#: (platforms up to 100 m, launch speeds up to 10 m/s) ends a kilometre away
POSITION_LIMIT_M = 1000.0
#: highest z of a landmark (m): the highest platform the registry allows plus the tallest
#: stature (a body standing on it)
MAX_HEIGHT_M = PARAMETERS["platform_height_m"].hi + PARAMETERS["stature_m"].hi
#: standard deviation of a position or distance (m): a tape measure's millimetre to 10 m
SD_MIN_M, SD_MAX_M = 1e-3, 10.0
#: standard deviation of a joint angle (deg)
SD_MIN_DEG, SD_MAX_DEG = 0.1, 180.0
#: an observed joint angle may lie this far outside the DoF's range of motion (deg)
JOINT_ROM_MARGIN_DEG = 30.0
#: largest head-impact threshold (N); the model's hardest head impacts are near 1e5 N
THRESHOLD_MAX_N = 1e6
#: smallest head-impact threshold (N): below the weight of the lightest head the registry
#: allows (a 20 kg body's 1.1 kg head, 11 N), a head lying still exceeds it
THRESHOLD_MIN_N = 10.0
#: confidence of a label given as a bare string
DEFAULT_CONFIDENCE = 0.9
DATUMS = ("world", "platform_edge")
_AXES = ("x", "y", "z")
_MIDLINE_SIGN_FLIP = ("_lateral", "_twist")


_JOINT_ROM = {d.name: tuple(float(x) for x in d.rom_deg) for d in DOFS}
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_.+-]{1,64}")


def joint_angle_bounds(dof: str) -> tuple[float, float]:
    """(lo, hi) deg an observed final angle of ``dof`` may take: its range of motion (seed set)
    widened by JOINT_ROM_MARGIN_DEG."""
    lo, hi = _JOINT_ROM[dof]
    return lo - JOINT_ROM_MARGIN_DEG, hi + JOINT_ROM_MARGIN_DEG


def _show(v, limit: int = 60) -> str:
    """repr of a value for a message: one line, at most ``limit`` characters."""
    try:
        text = repr(v)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not hide the message
        text = f"<{type(v).__name__}>"
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= limit else text[: limit - 13] + f"... ({len(text)} chars)"


def _clip(text: str, limit: int = 120) -> str:
    """A message (a parser's) as one line of at most ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _k(name) -> str:
    """A key as part of a field path: as written when plain, else its (short) repr."""
    return name if isinstance(name, str) and _PLAIN_KEY.fullmatch(name) else _show(name, 40)


def _suggest(name, choices) -> str:
    if not isinstance(name, str) or len(name) > 64:
        return ""
    return suggest(name, choices, cutoff=0.6)


def _real(v) -> bool:
    """A real number (Python or NumPy), not a bool."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and \
        type(v).__name__ != "bool_"


def _float(key: str, v, what: str = "a number") -> float:
    """A finite float; huge integers (JSON allows them) are out of range, not a traceback."""
    if not _real(v):
        fail(key, f"expected {what}, got {_show(v)}")
    try:
        f = float(v)
    except (OverflowError, ValueError, TypeError):
        fail(key, f"{_show(v)} is out of range")
    if not math.isfinite(f):
        fail(key, f"{_show(v)} is not finite")
    return f


def _number(key: str, v, lo: float | None = None, hi: float | None = None,
            unit: str = "") -> float:
    v = _float(key, v)
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        span = f"the allowed {num(lo)} to {num(hi)}{u}"
    else:
        span = (f"the allowed maximum {num(hi)}{u}" if lo is None else
                f"the allowed minimum {num(lo)}{u}")
    if lo is not None and v < lo:
        fail(key, f"{num(v)}{u} is below {span}")
    if hi is not None and v > hi:
        fail(key, f"{num(v)}{u} exceeds {span}")
    return v


def _positive(key: str, v, lo: float | None = None, hi: float | None = None,
              unit: str = "") -> float:
    """A positive number; with ``lo``/``hi`` within [lo, hi] (a standard deviation)."""
    if not _real(v):
        fail(key, f"expected a positive number, got {_show(v)}")
    try:
        f = float(v)
    except (OverflowError, ValueError, TypeError):
        f = math.inf
    if not math.isfinite(f) or f <= 0:
        fail(key, f"expected a positive number, got {_show(v)}")
    u = f" {unit}" if unit else ""
    if lo is not None and f < lo:
        fail(key, f"{num(f)}{u} is below the smallest allowed {num(lo)}{u} (finer than a "
                  f"scene measurement can be)")
    if hi is not None and f > hi:
        fail(key, f"{num(f)}{u} exceeds the largest allowed {num(hi)}{u}")
    return f


def _confidence(key: str, v, n_categories: int) -> float:
    """A probability in (1/K, 1): at chance level or below a mismatch would not cost anything."""
    v = _float(key, v, "a probability")
    if not 0.0 < v < 1.0:
        fail(key, f"{v:g} must be strictly between 0 and 1 (1 would make a mismatch "
                  f"infinitely unlikely)")
    if v <= 1.0 / n_categories:
        fail(key, f"{v:g} is not above chance (1/{n_categories} = {1.0 / n_categories:.3g})")
    return v


def _table(key: str, v) -> Mapping:
    if not isinstance(v, Mapping):
        fail(key, f"expected a table, got {_show(v)}")
    return v


def _keys(key: str, raw: Mapping, allowed) -> None:
    for k in raw:
        if k not in allowed:
            fail(f"{key}.{_k(k)}" if key else _k(k),
                 f"unknown key; allowed: {', '.join(allowed)}{_suggest(k, allowed)}")


def _segment(key: str, name) -> str:
    if not isinstance(name, str):
        fail(key, f"expected a segment name, got {_show(name)}")
    if name in LANDMARK_ALIASES:
        return LANDMARK_ALIASES[name]
    if name not in SEGMENTS:
        hint = _suggest(name, (*SEGMENTS, *LANDMARK_ALIASES))
        fail(key, f"unknown segment {_show(name)}; segments: {', '.join(SEGMENTS)} (aliases: "
                  f"{', '.join(LANDMARK_ALIASES)}){hint}")
    return name


def mirror_segment(seg: str) -> str:
    """l_<name> <-> r_<name>; midline segments unchanged."""
    if seg.startswith("l_"):
        return "r_" + seg[2:]
    if seg.startswith("r_"):
        return "l_" + seg[2:]
    return seg


def mirror_dof(dof: str) -> tuple[str, float]:
    """(mirrored DoF name, sign) under y -> -y (fallsweep.body.joints conventions): limb DoFs
    swap sides with the same sign; spine and neck lateral bending and twist change sign."""
    if dof.startswith(("l_", "r_")):
        return mirror_segment(dof), 1.0
    return dof, (-1.0 if dof.endswith(_MIDLINE_SIGN_FLIP) else 1.0)


def _mirror_label(label: str) -> str:
    return {"left_side": "right_side", "right_side": "left_side"}.get(label, label)


@dataclass(frozen=True)
class Landmark:
    """Measured CoM position of one segment; None = axis not measured.  sd per axis (m)."""

    segment: str
    x_m: float | None
    y_m: float | None
    z_m: float | None
    sd_m: tuple[float, float, float]

    def axes(self):
        """(axis, value, sd) of the measured axes."""
        return [(a, v, s) for a, v, s in zip(_AXES, (self.x_m, self.y_m, self.z_m), self.sd_m)
                if v is not None]


@dataclass(frozen=True)
class Measure:
    """A measured scalar and its standard deviation (same unit)."""

    value: float
    sd: float


@dataclass(frozen=True)
class Label:
    value: str
    confidence: float


@dataclass(frozen=True)
class HeadImpact:
    present: bool
    threshold_N: float
    confidence: float


@dataclass(frozen=True)
class FirstImpact:
    segment: str
    confidence: float


def _parse_landmark(key: str, name, raw) -> Landmark:
    seg = _segment(key, name)
    if isinstance(raw, Landmark):
        raw = {"x_m": raw.x_m, "y_m": raw.y_m, "z_m": raw.z_m, "sd_m": list(raw.sd_m)}
    raw = _table(key, raw)
    _keys(key, raw, ("x_m", "y_m", "z_m", "sd_m"))
    lim = {"x": (-POSITION_LIMIT_M, POSITION_LIMIT_M), "y": (-POSITION_LIMIT_M, POSITION_LIMIT_M),
           "z": (None, MAX_HEIGHT_M)}
    vals = {a: (None if raw.get(f"{a}_m") is None else
                _number(f"{key}.{a}_m", raw[f"{a}_m"], *lim[a], "m")) for a in _AXES}
    if all(v is None for v in vals.values()):
        fail(key, "give at least one of x_m, y_m, z_m")
    if "sd_m" not in raw:
        fail(f"{key}.sd_m", "missing: every measurement needs its standard deviation")
    sd = raw["sd_m"]
    if isinstance(sd, (list, tuple)):
        if len(sd) != 3:
            fail(f"{key}.sd_m", f"expected one number or [sd_x, sd_y, sd_z], got {_show(sd)}")
        sds = tuple(_positive(f"{key}.sd_m[{i}]", s, SD_MIN_M, SD_MAX_M, "m")
                    for i, s in enumerate(sd))
    else:
        sds = (_positive(f"{key}.sd_m", sd, SD_MIN_M, SD_MAX_M, "m"),) * 3
    if vals["z"] is not None and vals["z"] < -FLOOR_TOLERANCE_M:
        fail(f"{key}.z_m", f"{vals['z']:g} m is more than {FLOOR_TOLERANCE_M:g} m below the "
                           f"floor (z = 0)")
    return Landmark(seg, vals["x"], vals["y"], vals["z"], sds)


def _parse_measure(key: str, raw, value_key: str, sd_key: str, value_range: tuple,
                   sd_range: tuple, unit: str) -> Measure:
    """A value within ``value_range`` and its sd within ``sd_range`` (both in ``unit``)."""
    if isinstance(raw, Measure):
        raw = {value_key: raw.value, sd_key: raw.sd}
    raw = _table(key, raw)
    _keys(key, raw, (value_key, sd_key))
    if value_key not in raw:
        fail(f"{key}.{value_key}", "missing")
    if sd_key not in raw:
        fail(f"{key}.{sd_key}", "missing: every measurement needs its standard deviation")
    return Measure(_number(f"{key}.{value_key}", raw[value_key], *value_range, unit),
                   _positive(f"{key}.{sd_key}", raw[sd_key], *sd_range, unit))


def _parse_label(key: str, raw) -> Label:
    if isinstance(raw, Label):
        raw = {"value": raw.value, "confidence": raw.confidence}
    if isinstance(raw, str):
        raw = {"value": raw}
    raw = _table(key, raw)
    _keys(key, raw, ("value", "confidence"))
    v = raw.get("value")
    if not isinstance(v, str) or v not in OBSERVABLE_LABELS:
        fail(f"{key}.value", f"unknown label {_show(v)}; allowed: {', '.join(OBSERVABLE_LABELS)}"
                             f"{_suggest(v, OBSERVABLE_LABELS)}")
    c = _confidence(f"{key}.confidence", raw.get("confidence", DEFAULT_CONFIDENCE),
                    len(OBSERVABLE_LABELS))
    return Label(v, c)


def _parse_head_impact(key: str, raw) -> HeadImpact:
    if isinstance(raw, HeadImpact):
        raw = {"present": raw.present, "threshold_N": raw.threshold_N,
               "confidence": raw.confidence}
    raw = _table(key, raw)
    _keys(key, raw, ("present", "threshold_N", "confidence"))
    p = raw.get("present")
    if not isinstance(p, bool):
        fail(f"{key}.present", f"expected true or false, got {_show(p)}")
    if "threshold_N" not in raw:
        fail(f"{key}.threshold_N", "missing: the peak head force that counts as an impact")
    conf = _confidence(f"{key}.confidence", raw.get("confidence", DEFAULT_CONFIDENCE), 2)
    t = _positive(f"{key}.threshold_N", raw["threshold_N"], None, THRESHOLD_MAX_N, "N")
    if t < THRESHOLD_MIN_N:
        fail(f"{key}.threshold_N", f"{num(t)} N is below the allowed {num(THRESHOLD_MIN_N)} to "
                                   f"{num(THRESHOLD_MAX_N)} N: a head lying still on the floor "
                                   f"presses harder than that, so it tells no impact")
    return HeadImpact(p, t, conf)


def _parse_first_impact(key: str, raw) -> FirstImpact:
    if isinstance(raw, FirstImpact):
        raw = {"segment": raw.segment, "confidence": raw.confidence}
    if isinstance(raw, str):
        raw = {"segment": raw}
    raw = _table(key, raw)
    _keys(key, raw, ("segment", "confidence"))
    return FirstImpact(_segment(f"{key}.segment", raw.get("segment")),
                       _confidence(f"{key}.confidence", raw.get("confidence", DEFAULT_CONFIDENCE),
                                   len(SEGMENTS)))


def _dof(key: str, name) -> str:
    if not isinstance(name, str):
        fail(key, f"expected a DoF name, got {_show(name)}")
    base = name[:-4] if name.endswith("_deg") else name
    if base not in DOF_NAMES:
        fail(key, f"unknown DoF {_show(name)}{_suggest(base, DOF_NAMES)} "
                  f"(fallsweep.body.joints)")
    return base


class _DuplicateKey(ValueError):
    pass


def _no_duplicates(pairs):
    seen = {}
    for k, v in pairs:
        if k in seen:
            raise _DuplicateKey(k)
        seen[k] = v
    return seen


def load_document(path, data: bytes | None = None, kind: str | None = None) -> Any:
    """The parsed content of a TOML file, or of a JSON file (``.json``, or ``kind="JSON"``);
    UTF-8 (a byte-order mark is skipped).  ``data``: the file's bytes, if read already.  Every
    failure is an InputError naming the file: not UTF-8, not valid TOML/JSON (with the
    parser's position), a JSON object that repeats a key (naming it; TOML refuses repeated
    keys itself), numbers beyond the parser's limits, nesting too deep."""
    p = Path(path)
    where = file_text(p)
    if data is None:
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InputError(f"{where}: cannot read ({exc.strerror or exc})") from None
        except ValueError as exc:               # e.g. a NUL byte in the path
            raise InputError(f"{where}: cannot read ({exc})") from None
    kind = kind or ("JSON" if p.suffix.lower() == ".json" else "TOML")
    is_json = kind == "JSON"
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{where}: not UTF-8 text (byte {exc.start}: {exc.reason}); save it as "
                         f"UTF-8") from None
    try:
        if is_json:
            return json.loads(text, object_pairs_hook=_no_duplicates)
        return tomllib.loads(text)
    except _DuplicateKey as exc:
        raise InputError(f"{where}: not valid JSON (key {_show(exc.args[0], 40)} is given twice "
                         f"in one object)") from None
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{where}: not valid {kind} ({_clip(exc)})") from None
    except RecursionError:
        raise InputError(f"{where}: not valid {kind} (nested too deeply)") from None
    except ValueError as exc:                   # e.g. Python's limit on integer digits
        why = "a number has more digits than allowed" if "digits" in str(exc) else _clip(exc)
        raise InputError(f"{where}: not valid {kind} ({why})") from None


@dataclass(frozen=True)
class Observation:
    """The evidence of one fall (see the module docstring).

    Build it from plain values, e.g.
    ``Observation(positions={"head": {"x_m": 2.4, "z_m": 0.1, "sd_m": 0.15}}, label="prone")``,
    or with :meth:`from_file` / :meth:`from_dict` / :meth:`from_result`.  After construction the
    fields hold the parsed types: positions {segment: Landmark}, joints {dof: Measure (deg)},
    landing {"head"|"pelvis": Measure (m)}, label Label, head_impact HeadImpact, first_impact
    FirstImpact."""

    positions: Mapping[str, Any] = field(default_factory=dict)
    label: Any = None
    joints: Mapping[str, Any] = field(default_factory=dict)
    landing: Mapping[str, Any] = field(default_factory=dict)
    head_impact: Any = None
    first_impact: Any = None
    datum: str = "world"
    note: str = ""
    _prefix: str = field(default="", repr=False, compare=False)

    def __post_init__(self):
        pre = self._prefix
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if not isinstance(self.datum, str) or self.datum not in DATUMS:
            fail(f"{pre}datum", f"{_show(self.datum)} is not allowed; allowed: "
                                f"{', '.join(DATUMS)}")
        if not isinstance(self.note, str):
            fail(f"{pre}note", f"expected a string, got {_show(self.note)}")
        pos, named = {}, {}
        for name, raw in _table(f"{pre}positions", self.positions).items():
            lm = _parse_landmark(f"{pre}positions.{_k(name)}", name, raw)
            if lm.segment in pos:
                given_twice(f"{pre}positions.{_k(name)}", named[lm.segment],
                            f"{lm.segment} by its name and its alias")
            pos[lm.segment], named[lm.segment] = lm, f"{pre}positions.{_k(name)}"
        set_("positions", pos)
        joints, named = {}, {}
        for name, raw in _table(f"{pre}joints", self.joints).items():
            dof = _dof(f"{pre}joints.{_k(name)}", name)
            if dof in joints:
                given_twice(f"{pre}joints.{_k(name)}", named[dof], f"{dof} with and without _deg")
            named[dof] = f"{pre}joints.{_k(name)}"
            joints[dof] = _parse_measure(f"{pre}joints.{_k(name)}", raw, "angle_deg", "sd_deg",
                                         joint_angle_bounds(dof), (SD_MIN_DEG, SD_MAX_DEG),
                                         "deg")
        set_("joints", joints)
        landing = {}
        for name, raw in _table(f"{pre}landing", self.landing).items():
            if not isinstance(name, str) or name not in ("head", "pelvis"):
                fail(f"{pre}landing.{_k(name)}", "unknown landmark; allowed: head, pelvis")
            landing[name] = _parse_measure(f"{pre}landing.{name}", raw, "distance_m", "sd_m",
                                           (-POSITION_LIMIT_M, POSITION_LIMIT_M),
                                           (SD_MIN_M, SD_MAX_M), "m")
        set_("landing", landing)
        if self.label is not None:
            set_("label", _parse_label(f"{pre}label", self.label))
        if self.head_impact is not None:
            set_("head_impact", _parse_head_impact(f"{pre}head_impact", self.head_impact))
        if self.first_impact is not None:
            set_("first_impact", _parse_first_impact(f"{pre}first_impact", self.first_impact))
        if not (pos or joints or landing or self.label or self.head_impact or self.first_impact):
            fail(pre.rstrip(".") or "observation", "nothing observed: give at least one of "
                 "positions, label, joints, landing, head_impact, first_impact")

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_dict(cls, raw: Mapping, prefix: str = "") -> "Observation":
        """From a plain table (the file format); ``prefix`` starts every error's field name
        (``"observation."`` inside a case file)."""
        raw = _table(prefix.rstrip(".") or "observation", raw)
        _keys(prefix.rstrip("."), raw, ("positions", "label", "joints", "landing", "head_impact",
                                        "first_impact", "datum", "note"))
        for k, v in raw.items():
            if v is None:                        # the Python API: None would drop the item
                fail(f"{prefix}{k}", f"is None (null): not an observation; leave {k} out when "
                                     f"it was not observed")
        return cls(**{k: raw[k] for k in raw}, _prefix=prefix)

    @classmethod
    def from_file(cls, path) -> "Observation":
        """Read a TOML (.toml) or JSON (.json) file; a top-level ``observation`` table (a case
        file) is used when present."""
        p = Path(path)
        try:
            text = p.read_bytes()
        except OSError as exc:
            raise InputError(f"{file_text(p)}: cannot read ({exc.strerror or exc})") from None
        except ValueError as exc:               # e.g. a NUL byte in the path
            raise InputError(f"{_show(str(path))}: cannot read ({exc})") from None
        raw = load_document(p, text)
        if isinstance(raw, Mapping) and isinstance(raw.get("observation"), Mapping):
            return cls.from_dict(raw["observation"], prefix="observation.")
        return cls.from_dict(raw)

    @classmethod
    def from_result(cls, row, *, landmarks=("head", "pelvis"), axes: str = "xyz",
                    sd_m: float = 0.15, label_confidence: float | None = None,
                    head_impact_threshold_N: float | None = None,
                    head_impact_confidence: float = DEFAULT_CONFIDENCE,
                    first_impact_confidence: float | None = None,
                    landing_sd_m: float | None = None, note: str = "") -> "Observation":
        """The observation an investigator would make of a simulated fall (one row of the
        results table, fallsweep.results.results_frame): the final world positions of
        ``landmarks`` on ``axes``, and optionally its label, head impact, first impact and the
        landing distances of the head and pelvis (``landing_sd_m``: their sd; a segment that
        never landed is left out).  Used to build synthetic cases from a known initial
        condition."""
        pos = {}
        for name in landmarks:
            seg = _segment(f"landmarks.{name}", name)
            pos[name] = {**{f"{a}_m": round(float(row[f"final.{seg}.{a}_m"]), 4) for a in axes},
                         "sd_m": sd_m}
        kw: dict[str, Any] = {"positions": pos, "note": note}
        if label_confidence is not None:
            kw["label"] = {"value": str(row["final.label"]), "confidence": label_confidence}
        if head_impact_threshold_N is not None:
            kw["head_impact"] = {
                "present": bool(float(row["injury.head.peak_force_N"]) > head_impact_threshold_N),
                "threshold_N": head_impact_threshold_N, "confidence": head_impact_confidence}
        if first_impact_confidence is not None:
            kw["first_impact"] = {"segment": str(row["impact.first_segment"]),
                                  "confidence": first_impact_confidence}
        if landing_sd_m is not None:
            land = {k: {"distance_m": round(float(row[f"landing.{k}.distance_m"]), 4),
                        "sd_m": landing_sd_m}
                    for k in ("head", "pelvis")
                    if math.isfinite(float(row.get(f"landing.{k}.distance_m", math.nan)))}
            if land:
                kw["landing"] = land
        return cls(**kw)

    # ---------------------------------------------------------------- views
    def to_dict(self) -> dict:
        """The file format (round trip: ``Observation.from_dict(o.to_dict()) == o``)."""
        d: dict[str, Any] = {"datum": self.datum}
        if self.note:
            d["note"] = self.note
        if self.positions:
            d["positions"] = {}
            for seg, lm in self.positions.items():
                e = {f"{a}_m": v for a, v, _ in lm.axes()}
                e["sd_m"] = lm.sd_m[0] if len(set(lm.sd_m)) == 1 else list(lm.sd_m)
                d["positions"][seg] = e
        if self.label is not None:
            d["label"] = {"value": self.label.value, "confidence": self.label.confidence}
        if self.joints:
            d["joints"] = {k: {"angle_deg": m.value, "sd_deg": m.sd}
                           for k, m in self.joints.items()}
        if self.landing:
            d["landing"] = {k: {"distance_m": m.value, "sd_m": m.sd}
                            for k, m in self.landing.items()}
        if self.head_impact is not None:
            h = self.head_impact
            d["head_impact"] = {"present": h.present, "threshold_N": h.threshold_N,
                                "confidence": h.confidence}
        if self.first_impact is not None:
            d["first_impact"] = {"segment": self.first_impact.segment,
                                 "confidence": self.first_impact.confidence}
        return d

    def mirrored(self) -> "Observation":
        """The same evidence seen in a mirror about the sagittal plane y = 0: y -> -y, left and
        right segments, DoFs and side labels swapped (spine/neck lateral bending and twist
        change sign, fallsweep.body.joints)."""
        pos = {}
        for seg, lm in self.positions.items():
            pos[mirror_segment(seg)] = Landmark(mirror_segment(seg), lm.x_m,
                                                None if lm.y_m is None else -lm.y_m, lm.z_m,
                                                lm.sd_m)
        joints = {}
        for dof, m in self.joints.items():
            name, sign = mirror_dof(dof)
            joints[name] = Measure(sign * m.value, m.sd)
        label = None if self.label is None else Label(_mirror_label(self.label.value),
                                                      self.label.confidence)
        first = None if self.first_impact is None else FirstImpact(
            mirror_segment(self.first_impact.segment), self.first_impact.confidence)
        return Observation(positions=pos, label=label, joints=joints, landing=dict(self.landing),
                           head_impact=self.head_impact, first_impact=first, datum=self.datum,
                           note=self.note)

    @property
    def n_continuous(self) -> int:
        """Number of continuous (Gaussian) terms of the discrepancy."""
        return (sum(len(lm.axes()) for lm in self.positions.values()) + len(self.joints)
                + len(self.landing))
