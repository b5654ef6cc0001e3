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
``positions.head.sd_m: expected a positive number, got -0.1``.  A position below the floor
by more than FLOOR_TOLERANCE_M (0.3 m), an unknown segment, DoF or label are refused.

Pure Python; never imports JAX or MuJoCo.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fallsweep.body.joints import DOF_NAMES
from fallsweep.body.segments import SEGMENTS
from fallsweep.errors import InputError, fail, suggest

__all__ = ["Observation", "Landmark", "Measure", "Label", "HeadImpact", "FirstImpact",
           "LANDMARK_ALIASES", "OBSERVABLE_LABELS", "FLOOR_TOLERANCE_M", "DEFAULT_CONFIDENCE",
           "mirror_segment", "mirror_dof"]

#: alias -> segment of fallsweep.body.segments
LANDMARK_ALIASES: dict[str, str] = {"pelvis": "lower_torso", "l_hand": "l_lower_arm",
                                    "r_hand": "r_lower_arm"}
#: labels an investigator can report (fallsweep.posture.LABELS less "upright")
OBSERVABLE_LABELS: tuple[str, ...] = ("supine", "prone", "left_side", "right_side", "sitting")
#: a measured z below -FLOOR_TOLERANCE_M (m) is below the floor: refused
FLOOR_TOLERANCE_M = 0.3
#: confidence of a label given as a bare string
DEFAULT_CONFIDENCE = 0.9
DATUMS = ("world", "platform_edge")
_AXES = ("x", "y", "z")
_MIDLINE_SIGN_FLIP = ("_lateral", "_twist")


def _suggest(name: str, choices) -> str:
    return suggest(name, choices, cutoff=0.6)


def _number(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        fail(key, f"expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        fail(key, f"{v!r} is not finite")
    return v


def _positive(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        fail(key, f"expected a positive number, got {v!r}")
    return float(v)


def _confidence(key: str, v, n_categories: int) -> float:
    """A probability in (1/K, 1): at chance level or below a mismatch would not cost anything."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        fail(key, f"expected a probability, got {v!r}")
    v = float(v)
    if not 0.0 < v < 1.0:
        fail(key, f"{v:g} must be strictly between 0 and 1 (1 would make a mismatch "
                  f"infinitely unlikely)")
    if v <= 1.0 / n_categories:
        fail(key, f"{v:g} is not above chance (1/{n_categories} = {1.0 / n_categories:.3g})")
    return v


def _table(key: str, v) -> Mapping:
    if not isinstance(v, Mapping):
        fail(key, f"expected a table, got {v!r}")
    return v


def _keys(key: str, raw: Mapping, allowed) -> None:
    for k in raw:
        if k not in allowed:
            fail(f"{key}.{k}" if key else k,
                 f"unknown key; allowed: {', '.join(allowed)}{_suggest(k, allowed)}")


def _segment(key: str, name) -> str:
    if not isinstance(name, str):
        fail(key, f"expected a segment name, got {name!r}")
    if name in LANDMARK_ALIASES:
        return LANDMARK_ALIASES[name]
    if name not in SEGMENTS:
        hint = _suggest(name, (*SEGMENTS, *LANDMARK_ALIASES))
        fail(key, f"unknown segment {name!r}; segments: {', '.join(SEGMENTS)} (aliases: "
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
    vals = {a: (None if raw.get(f"{a}_m") is None else _number(f"{key}.{a}_m", raw[f"{a}_m"]))
            for a in _AXES}
    if all(v is None for v in vals.values()):
        fail(key, "give at least one of x_m, y_m, z_m")
    if "sd_m" not in raw:
        fail(f"{key}.sd_m", "missing: every measurement needs its standard deviation")
    sd = raw["sd_m"]
    if isinstance(sd, (list, tuple)):
        if len(sd) != 3:
            fail(f"{key}.sd_m", f"expected one number or [sd_x, sd_y, sd_z], got {sd!r}")
        sds = tuple(_positive(f"{key}.sd_m[{i}]", s) for i, s in enumerate(sd))
    else:
        sds = (_positive(f"{key}.sd_m", sd),) * 3
    if vals["z"] is not None and vals["z"] < -FLOOR_TOLERANCE_M:
        fail(f"{key}.z_m", f"{vals['z']:g} m is more than {FLOOR_TOLERANCE_M:g} m below the "
                           f"floor (z = 0)")
    return Landmark(seg, vals["x"], vals["y"], vals["z"], sds)


def _parse_measure(key: str, raw, value_key: str, sd_key: str) -> Measure:
    if isinstance(raw, Measure):
        raw = {value_key: raw.value, sd_key: raw.sd}
    raw = _table(key, raw)
    _keys(key, raw, (value_key, sd_key))
    if value_key not in raw:
        fail(f"{key}.{value_key}", "missing")
    if sd_key not in raw:
        fail(f"{key}.{sd_key}", "missing: every measurement needs its standard deviation")
    return Measure(_number(f"{key}.{value_key}", raw[value_key]),
                   _positive(f"{key}.{sd_key}", raw[sd_key]))


def _parse_label(key: str, raw) -> Label:
    if isinstance(raw, Label):
        raw = {"value": raw.value, "confidence": raw.confidence}
    if isinstance(raw, str):
        raw = {"value": raw}
    raw = _table(key, raw)
    _keys(key, raw, ("value", "confidence"))
    v = raw.get("value")
    if v not in OBSERVABLE_LABELS:
        fail(f"{key}.value", f"unknown label {v!r}; allowed: {', '.join(OBSERVABLE_LABELS)}"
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
        fail(f"{key}.present", f"expected true or false, got {p!r}")
    if "threshold_N" not in raw:
        fail(f"{key}.threshold_N", "missing: the peak head force that counts as an impact")
    conf = _confidence(f"{key}.confidence", raw.get("confidence", DEFAULT_CONFIDENCE), 2)
    return HeadImpact(p, _positive(f"{key}.threshold_N", raw["threshold_N"]), conf)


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
        fail(key, f"expected a DoF name, got {name!r}")
    base = name[:-4] if name.endswith("_deg") else name
    if base not in DOF_NAMES:
        fail(key, f"unknown DoF {name!r}{_suggest(base, DOF_NAMES)} (fallsweep.body.joints)")
    return base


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
        if self.datum not in DATUMS:
            fail(f"{pre}datum", f"{self.datum!r} is not allowed; allowed: {', '.join(DATUMS)}")
        if not isinstance(self.note, str):
            fail(f"{pre}note", f"expected a string, got {self.note!r}")
        pos = {}
        for name, raw in _table(f"{pre}positions", self.positions).items():
            lm = _parse_landmark(f"{pre}positions.{name}", name, raw)
            if lm.segment in pos:
                fail(f"{pre}positions.{name}", f"{lm.segment} is given twice")
            pos[lm.segment] = lm
        set_("positions", pos)
        joints = {}
        for name, raw in _table(f"{pre}joints", self.joints).items():
            dof = _dof(f"{pre}joints.{name}", name)
            if dof in joints:
                fail(f"{pre}joints.{name}", f"{dof} is given twice")
            joints[dof] = _parse_measure(f"{pre}joints.{name}", raw, "angle_deg", "sd_deg")
        set_("joints", joints)
        landing = {}
        for name, raw in _table(f"{pre}landing", self.landing).items():
            if name not in ("head", "pelvis"):
                fail(f"{pre}landing.{name}", "unknown landmark; allowed: head, pelvis")
            landing[name] = _parse_measure(f"{pre}landing.{name}", raw, "distance_m", "sd_m")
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
        return cls(**{k: raw[k] for k in raw}, _prefix=prefix)

    @classmethod
    def from_file(cls, path) -> "Observation":
        """Read a TOML (.toml) or JSON (.json) file; a top-level ``observation`` table (a case
        file) is used when present."""
        p = Path(path)
        try:
            text = p.read_bytes()
        except OSError as exc:
            raise InputError(f"{p}: cannot read ({exc.strerror})") from None
        try:
            raw = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text.decode())
        except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            kind = "JSON" if p.suffix.lower() == ".json" else "TOML"
            raise InputError(f"{p}: not valid {kind} ({exc})") from None
        if isinstance(raw, Mapping) and isinstance(raw.get("observation"), Mapping):
            return cls.from_dict(raw["observation"], prefix="observation.")
        return cls.from_dict(raw)

    @classmethod
    def from_result(cls, row, *, landmarks=("head", "pelvis"), axes: str = "xyz",
                    sd_m: float = 0.15, label_confidence: float | None = None,
                    head_impact_threshold_N: float | None = None,
                    head_impact_confidence: float = DEFAULT_CONFIDENCE,
                    first_impact_confidence: float | None = None, note: str = "") -> "Observation":
        """The observation an investigator would make of a simulated fall (one row of the
        results table, fallsweep.results.results_frame): the final world positions of
        ``landmarks`` on ``axes``, and optionally its label, head impact and first impact.
        Used to build synthetic cases from a known initial condition."""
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
