"""Bad input, said in one line: the error type of configs, observations, case files and device
options, and the helpers that word its messages.

Every message starts with the dotted key of what was wrong, then a colon, e.g.::

    space.push_force_N.range: upper bound 1e7 exceeds the allowed 0-20000 N
    observation.positions.head.sd_m: expected a positive number, got -0.1

Raise it with :func:`fail`.  :class:`InputError` is a ValueError, so ``except ValueError``
catches it.  Pure Python (stdlib only).
"""

from __future__ import annotations

import difflib
import math
from typing import NoReturn

__all__ = ["InputError", "fail", "suggest", "num", "allowed", "is_number", "check_number"]


class InputError(ValueError):
    """Invalid input; the message is one line starting with the dotted key."""


def fail(key: str, msg: str) -> NoReturn:
    """Raise InputError ``"<key>: <msg>"``."""
    raise InputError(f"{key}: {msg}")


#: unit suffixes of parameter and key names (a name without its suffix gets a hint)
UNIT_SUFFIXES = ("_m", "_deg", "_mps", "_radps", "_N", "_s", "_kg", "_frac", "_rad", "_cm",
                 "_mm", "_kN", "_ms", "_g", "_lb", "_ft")


def _stem(name: str) -> str:
    for suf in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        if name.endswith(suf) and len(name) > len(suf):
            return name[: -len(suf)]
    return name


def suggest(name: str, candidates, cutoff: float = 0.75) -> str:
    """'; did you mean X' for a name that differs only by its unit suffix, or a close spelling
    (difflib ratio >= ``cutoff``); '' when nothing is close."""
    name = str(name)
    candidates = list(candidates)
    stem = _stem(name)
    for c in candidates:
        if c != name and (_stem(c) == name or _stem(c) == stem) and c.startswith(stem):
            return f"; did you mean {c} (the unit suffix is part of the name)?"
    close = difflib.get_close_matches(name, candidates, n=1, cutoff=cutoff)
    return f"; did you mean {close[0]}?" if close else ""


def num(x: float) -> str:
    """Compact number: 20000, 0.0005, 1e7 (not 1e+07)."""
    text = f"{x:g}"
    if "e" in text:
        mant, exp = text.split("e")
        text = f"{mant}e{int(exp)}"
    return text


def allowed(lo: float, hi: float, unit: str, lo_open: bool = False) -> str:
    """An allowed range in words: "0-20000 N", "-30 to 150 deg", "0 (exclusive) to 100 m"."""
    u = f" {unit}" if unit else ""
    if lo_open:
        return f"{num(lo)} (exclusive) to {num(hi)}{u}"
    a, b = num(lo), num(hi)
    sep = "-" if lo >= 0 and "e" not in a + b else " to "
    return f"{a}{sep}{b}{u}"


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_number(key: str, v, lo: float, hi: float, unit: str, lo_open: bool = False,
                 what: str | None = None) -> float:
    """A finite number within [lo, hi] (or (lo, hi] with ``lo_open``); returns it as float."""
    if not is_number(v):
        fail(key, f"expected a number, got {v!r} ({type(v).__name__})")
    v = float(v)
    if not math.isfinite(v):
        fail(key, f"{v!r} is not finite")
    label = f"{what} {num(v)}" if what else num(v)
    if v > hi:
        fail(key, f"{label} exceeds the allowed {allowed(lo, hi, unit, lo_open)}")
    if lo_open and v <= lo:
        fail(key, f"{label} is not above the allowed {allowed(lo, hi, unit, lo_open)}")
    if v < lo:
        fail(key, f"{label} is below the allowed {allowed(lo, hi, unit, lo_open)}")
    return v
