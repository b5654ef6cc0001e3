"""Bad input, said in one line: the error type of configs, observations, case files and device
options, and the helpers that word its messages.

Every message starts with the dotted key of what was wrong, then a colon, e.g.::

    space.push_force_N.range: upper bound 1e7 exceeds the allowed 0-20000 N
    observation.positions.head.sd_m: expected a positive number, got -0.1

Raise it with :func:`fail`.  :class:`InputError` is a ValueError, so ``except ValueError``
catches it.  An input given twice, or in two forms (a joint angle both as a flat
``joint.<dof>_deg`` key and in a nested ``[space.joint]`` table, a locked DoF listed twice or
with its whole joint, a landmark by its name and its alias), is refused by the one rule of
:func:`given_twice`, naming both places: neither silently wins.

A message stays one short line whatever the input: :func:`show` echoes a value (truncated
past ``SHOW_LIMIT`` characters, an integer too long to print by its digit count),
:func:`key_text` a key (non-printable characters escaped, truncated), and :func:`fail` escapes
any line break left.  :func:`plain` turns an input given through the Python API into plain
Python (NumPy scalars and arrays to numbers and lists, mappings to dicts, tuples to lists) and
refuses nesting deeper than ``MAX_DEPTH`` levels, so every validator sees the same types as a
TOML file gives.  Pure Python (stdlib only; NumPy values are recognised by their ``tolist``).
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Mapping
from typing import NoReturn

__all__ = ["InputError", "fail", "given_twice", "suggest", "num", "allowed", "is_number",
           "check_number", "show", "key_text", "file_text", "plain", "SHOW_LIMIT", "MAX_DEPTH"]

#: characters of a value echoed in a message (longer ones are cut, their length said)
SHOW_LIMIT = 60
#: characters of a key in a message
KEY_LIMIT = 100
#: deepest nesting of tables and arrays an input may have (a config needs 4)
MAX_DEPTH = 16


class InputError(ValueError):
    """Invalid input; the message is one line starting with the dotted key."""


def fail(key: str, msg: str) -> NoReturn:
    """Raise InputError ``"<key>: <msg>"`` (the key through :func:`key_text`, one line)."""
    msg = str(msg).replace("\r", "\\r").replace("\n", "\\n")
    raise InputError(f"{key_text(key)}: {msg}")


def given_twice(key: str, other: str, how: str = "") -> NoReturn:
    """Refuse an input given twice or in two forms: InputError ``"<key>: given twice (<how>):
    also as <other>; give it once"`` naming both places (``key`` the second, ``other`` the
    first).  The one rule for every such case: whichever came last would otherwise win
    silently (a nested joint angle over the flat one)."""
    why = f" ({how})" if how else ""
    fail(key, f"given twice{why}: also as {key_text(other)}; give it once")


def _cut(text: str, limit: int) -> str:
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def show(v, limit: int = SHOW_LIMIT) -> str:
    """A value as a message echoes it: its repr, cut after ``limit`` characters (with the
    length said); an integer too long to print (Python converts at most 4300 digits) by its
    number of digits."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 14_000:
        return f"an integer of about {int(v.bit_length() * math.log10(2)) + 1} digits"
    try:
        text = repr(v)
    except (ValueError, RecursionError):   # an unprintable integer inside, too deep
        text = f"<a {type(v).__name__}>"
    return _cut(text, limit)


def key_text(key, limit: int = KEY_LIMIT) -> str:
    """A key as a message names it: non-printable characters escaped, cut after ``limit``."""
    key = str(key)
    if not key.isprintable():
        key = repr(key)[1:-1]
    return _cut(key, limit)


def file_text(path, limit: int = 300) -> str:
    """A file path as a message names it (its key): :func:`key_text` of the path, cut after
    ``limit`` characters, so a message stays one short line whatever the path's length and
    characters."""
    try:
        text = os.fsdecode(path)
    except TypeError:
        text = str(path)
    return key_text(text, limit)


def _is_numpy(v) -> bool:
    return type(v).__module__ == "numpy" and hasattr(v, "tolist") and hasattr(v, "dtype")


def plain(v, key: str = "config", depth: int = 0):
    """A copy of an input in plain Python: NumPy scalars and arrays become Python numbers and
    lists (``np.float32(1.8)`` -> 1.7999999523162842, the float32 value), mappings dicts (keys
    must be strings), tuples lists; nesting deeper than MAX_DEPTH is an InputError naming
    ``key``."""
    if depth > MAX_DEPTH:
        fail(key, f"nested more than {MAX_DEPTH} levels deep (tables and arrays)")
    if _is_numpy(v):
        v = v.tolist()
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            if _is_numpy(k):
                k = k.tolist()
            if not isinstance(k, str):
                fail(key or "config", f"keys must be strings, got {show(k)}")
            out[k] = plain(x, f"{key}.{k}" if key else k, depth + 1)
        return out
    if isinstance(v, (list, tuple)):
        return [plain(x, f"{key}[{i}]", depth + 1) for i, x in enumerate(v)]
    return v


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
    """An int or float, not a bool (NumPy numbers count: see :func:`plain`)."""
    if _is_numpy(v) and getattr(v, "ndim", 1) == 0:
        v = v.tolist()
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_number(key: str, v, lo: float, hi: float, unit: str, lo_open: bool = False,
                 what: str | None = None) -> float:
    """A finite number within [lo, hi] (or (lo, hi] with ``lo_open``); returns it as float."""
    if not is_number(v):
        fail(key, f"expected a number, got {show(v)} ({type(v).__name__})")
    try:
        v = float(v)
    except OverflowError:                    # an integer beyond the float range
        fail(key, f"{show(v)} is far outside the allowed {allowed(lo, hi, unit, lo_open)}")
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
