"""Fuzz test of observations and case files (issue 18): thousands of generated inputs, fixed
seed, a few seconds.  Every bad one must raise a ValueError (fallsweep.errors.InputError) with
a one-line message that starts with the field it names (or the file, for a file that cannot
be parsed); none may be accepted silently, none may end in another exception (a traceback);
every valid one must be accepted with the values given.

Generated inputs: from a valid observation, one change each: a leaf replaced by a value of the
wrong type, a non-finite or out-of-range magnitude (positions, standard deviations, joint
angles beyond the range of motion, thresholds, confidences), a table replaced by a scalar, an
unknown key (misspellings, empty, line breaks, 300 characters, non-ASCII), a required key
removed, a landmark or DoF given twice (alias, ``_deg``); valid changes with values drawn
inside the bounds (NumPy scalars among them).  Files: the same as JSON and TOML, plus
duplicate JSON keys, truncation, UTF-16, NUL bytes, a byte-order mark and random byte flips.
Case files: observation changes, bad [inverse] options, mode labels that look like a mode
rule's (walk_off, push, jump) but are not, bad names and tables.  Issue 37: head-impact
thresholds below a resting head's weight, items given as None, search seeds beyond 2^63 - 1,
elite fractions that keep fewer than two falls, priors that sweep nothing (no space, fixed
values, mode labels alone) and a platform-edge datum in a scene without a platform."""

import json
import math
import random
import time

import numpy as np
import pytest

from fallsweep.body.joints import DOF_NAMES
from fallsweep.body.segments import SEGMENTS
from fallsweep.errors import InputError
from fallsweep.inverse.case import MAX_BATCH, MAX_BUDGET, load_case
from fallsweep.inverse.observation import (LANDMARK_ALIASES, MAX_HEIGHT_M, OBSERVABLE_LABELS,
                                           POSITION_LIMIT_M, SD_MAX_DEG, SD_MAX_M, SD_MIN_DEG,
                                           SD_MIN_M, THRESHOLD_MAX_N, THRESHOLD_MIN_N,
                                           Observation,
                                           joint_angle_bounds)

SEED = 18
N_DICTS = 5000
N_FILES = 2000
N_CASES = 2000
TIME_LIMIT_S = 30.0

BASE = {
    "datum": "world",
    "note": "fuzz",
    "positions": {"head": {"x_m": 2.0, "y_m": 0.1, "z_m": 0.1, "sd_m": 0.15},
                  "pelvis": {"x_m": 1.4, "sd_m": [0.2, 0.2, 0.1]}},
    "label": {"value": "left_side", "confidence": 0.9},
    "joints": {"r_knee_flexion": {"angle_deg": 40.0, "sd_deg": 10.0}},
    "landing": {"pelvis": {"distance_m": 1.1, "sd_m": 0.3}},
    "head_impact": {"present": True, "threshold_N": 5000.0, "confidence": 0.8},
    "first_impact": {"segment": "l_hand", "confidence": 0.7},
}
#: (path, kind) of every leaf of BASE
LEAVES = [
    (("positions", "head", "x_m"), "x"), (("positions", "head", "y_m"), "y"),
    (("positions", "head", "z_m"), "z"), (("positions", "head", "sd_m"), "sd_m"),
    (("positions", "pelvis", "x_m"), "x"), (("positions", "pelvis", "sd_m"), "sd_list"),
    (("joints", "r_knee_flexion", "angle_deg"), "angle"),
    (("joints", "r_knee_flexion", "sd_deg"), "sd_deg"),
    (("landing", "pelvis", "distance_m"), "dist"), (("landing", "pelvis", "sd_m"), "sd_m"),
    (("label", "value"), "label"), (("label", "confidence"), "conf5"),
    (("head_impact", "present"), "bool"), (("head_impact", "threshold_N"), "thr"),
    (("head_impact", "confidence"), "conf2"),
    (("first_impact", "segment"), "seg"), (("first_impact", "confidence"), "conf15"),
    (("datum",), "datum"), (("note",), "note"),
]
KNEE = joint_angle_bounds("r_knee_flexion")
NOT_A_NUMBER = ["1.0", "", True, False, [], {}, [1.0], {"v": 1}, math.nan, math.inf, -math.inf,
                10 ** 400, -10 ** 400, None]
BAD = {
    "x": [v for v in NOT_A_NUMBER if v is not None] + [
        POSITION_LIMIT_M * 1.0001, -POSITION_LIMIT_M * 1.0001, 1e308, -1e308, 1e4],
    "z": [v for v in NOT_A_NUMBER if v is not None] + [
        MAX_HEIGHT_M + 0.01, 1e308, -0.31, -1e308, -5.0],
    "sd_m": NOT_A_NUMBER + [0, 0.0, -0.1, 5e-324, 1e-4, SD_MIN_M * 0.999, SD_MAX_M * 1.001, 1e6,
                            1e308],
    "sd_list": [[0.1, 0.1], [0.1] * 4, [], [0.1, 0.1, 0], [0.1, "a", 0.1], [0.1, 0.1, 1e-9],
                [0.1, 0.1, 11.0], [0.1, None, 0.1], [0.1, 0.1, math.nan], "0.1", True],
    "angle": NOT_A_NUMBER + [KNEE[0] - 0.01, KNEE[1] + 0.01, 4000.0, -4000.0, 1e308],
    "sd_deg": NOT_A_NUMBER + [0, -1.0, SD_MIN_DEG * 0.99, SD_MAX_DEG + 0.01, 720.0],
    "dist": NOT_A_NUMBER + [POSITION_LIMIT_M + 0.1, -1e9, 1e308],
    "label": ["face_down", "", "PRONE", "upright", 1, None, ["prone"], {"value": "prone"},
              "prone\n", True],
    "conf5": NOT_A_NUMBER + [0, 1, 1.0, 1.5, -0.1, 0.2, 0.1],
    "bool": ["yes", "true", 1, 0, None, [], 1.0],
    "thr": NOT_A_NUMBER + [0, -1.0, THRESHOLD_MAX_N * 1.01, 1e300,
                           # below a resting head's weight (issue 37)
                           1e-300, 5e-324, 1.0, THRESHOLD_MIN_N * 0.999],
    "conf2": NOT_A_NUMBER + [0.5, 0.3, 1.0, 0],
    "seg": ["tail", "", 3, None, "HEAD", ["head"], "head\n", "pelvis ", True],
    "conf15": NOT_A_NUMBER + [1 / 15, 0.05, 1],
    "datum": ["wall", "", 1, None, ["world"], "World", True],
    "note": [1, None, ["x"], {"a": 1}, 1.5, True],
}
BAD["y"] = BAD["x"]
VALID_SEGMENTS = set(SEGMENTS) | set(LANDMARK_ALIASES)
VALID_DOFS = set(DOF_NAMES) | {f"{d}_deg" for d in DOF_NAMES}
WEIRD_KEYS = ["", " ", "a\nb", "x" * 300, "é", "\u0000", "sd", "x", "x_mm", "posture"]


def _deep(d):
    return json.loads(json.dumps(d))


def _get(d, path):
    for k in path[:-1]:
        d = d[k]
    return d


def _misspell(rng: random.Random, name: str, valid) -> str:
    for _ in range(20):
        i = rng.randrange(len(name))
        how = rng.randrange(4)
        if how == 0:
            out = name[:i] + name[i + 1:]
        elif how == 1:
            out = name[:i] + name[i] + name[i:]
        elif how == 2:
            out = name[:i] + rng.choice("abcxyz_") + name[i + 1:]
        else:
            out = name[:i] + name[i:].upper()
        if out and out not in valid:
            return out
    return name + "_zz"


def _plain(k) -> bool:
    return isinstance(k, str) and 0 < len(k) <= 64 and all(
        c.isascii() and (c.isalnum() or c in "_.+-") for c in k)


# ------------------------------------------------------------------------------ generators

def bad_observation(rng: random.Random):
    """(raw dict, field the error must start with)."""
    raw = _deep(BASE)
    kind = rng.choices(["leaf", "table", "unknown_key", "missing", "twice", "empty"],
                       [60, 8, 14, 10, 4, 1])[0]
    if kind == "leaf":
        path, leaf = rng.choice(LEAVES)
        _get(raw, path)[path[-1]] = rng.choice(BAD[leaf])
        return raw, ".".join(path)
    if kind == "table":
        path = rng.choice([("positions",), ("positions", "head"), ("joints",),
                           ("joints", "r_knee_flexion"), ("landing",), ("landing", "pelvis"),
                           ("label",), ("head_impact",), ("first_impact",)])
        bad = rng.choice([5, 1.5, True, [1, 2], ["x"]] +
                         ([] if path[0] in ("label", "first_impact") and len(path) == 1
                          else ["text"]) +
                         [None])                  # None drops nothing silently (issue 37)
        _get(raw, path)[path[-1]] = bad
        return raw, ".".join(path)
    if kind == "unknown_key":
        where = rng.choice(["", "positions", "positions.head", "joints", "joints.r_knee_flexion",
                            "landing", "landing.pelvis", "label", "head_impact", "first_impact"])
        if where in ("positions", "joints", "landing"):
            valid = {"positions": VALID_SEGMENTS, "joints": VALID_DOFS,
                     "landing": {"head", "pelvis"}}[where]
            base = rng.choice(sorted(valid))
            key = rng.choice([_misspell(rng, base, valid)] * 3 + WEIRD_KEYS)
            value = {"positions": {"x_m": 1.0, "sd_m": 0.1},
                     "joints": {"angle_deg": 10.0, "sd_deg": 5.0},
                     "landing": {"distance_m": 1.0, "sd_m": 0.2}}[where]
        else:
            table = _get(raw, where.split(".") + ["_"]) if where else raw
            key = rng.choice([_misspell(rng, rng.choice(sorted(table)), set(table))] * 3
                             + WEIRD_KEYS)
            if key in table:
                key = key + "_zz"
            value = rng.choice([1.0, "x", True])
        table = _get(raw, where.split(".") + ["_"]) if where else raw
        table[key] = value
        prefix = f"{where}." if where else ""
        return raw, prefix + (key if _plain(key) else "")
    if kind == "missing":
        path = rng.choice([("positions", "head", "sd_m"), ("joints", "r_knee_flexion", "sd_deg"),
                           ("joints", "r_knee_flexion", "angle_deg"),
                           ("landing", "pelvis", "distance_m"), ("landing", "pelvis", "sd_m"),
                           ("head_impact", "threshold_N"), ("head_impact", "present"),
                           ("label", "value"), ("first_impact", "segment"),
                           ("positions", "pelvis", "x_m")])
        del _get(raw, path)[path[-1]]
        if path == ("positions", "pelvis", "x_m"):       # its only axis: nothing measured
            return raw, "positions.pelvis"
        return raw, ".".join(path)
    if kind == "twice":
        if rng.random() < 0.5:
            raw["positions"]["lower_torso"] = {"z_m": 0.1, "sd_m": 0.1}
            return raw, "positions.lower_torso"
        raw["joints"]["r_knee_flexion_deg"] = {"angle_deg": 10.0, "sd_deg": 5.0}
        return raw, "joints.r_knee_flexion_deg"
    return rng.choice([{}, {"datum": "world"}, {"note": "x"}]), "observation"


def _valid_value(rng: random.Random, leaf: str):
    lo_hi = {"x": (-POSITION_LIMIT_M, POSITION_LIMIT_M), "y": (-POSITION_LIMIT_M,
                                                               POSITION_LIMIT_M),
             "z": (-0.3, MAX_HEIGHT_M), "angle": KNEE, "dist": (-POSITION_LIMIT_M,
                                                                POSITION_LIMIT_M)}
    if leaf in lo_hi:
        v = rng.uniform(*lo_hi[leaf])
    elif leaf in ("sd_m", "sd_deg"):
        lo, hi = (SD_MIN_M, SD_MAX_M) if leaf == "sd_m" else (SD_MIN_DEG, SD_MAX_DEG)
        v = math.exp(rng.uniform(math.log(lo), math.log(hi)))
    elif leaf == "sd_list":
        return [math.exp(rng.uniform(math.log(SD_MIN_M), math.log(SD_MAX_M))) for _ in "xyz"]
    elif leaf == "thr":
        v = rng.uniform(THRESHOLD_MIN_N, THRESHOLD_MAX_N)
    elif leaf.startswith("conf"):
        k = {"conf5": 5, "conf2": 2, "conf15": 15}[leaf]
        v = rng.uniform(1 / k + 1e-3, 1 - 1e-3)
    elif leaf == "label":
        return rng.choice(OBSERVABLE_LABELS)
    elif leaf == "bool":
        return rng.random() < 0.5
    elif leaf == "seg":
        return rng.choice(sorted(VALID_SEGMENTS))
    elif leaf == "datum":
        return "world"
    else:
        return rng.choice(["", "found at 07:10", "é\nnew line", "x" * 1000])
    how = rng.randrange(4)
    whole = leaf in ("x", "y", "z", "angle", "dist", "thr")
    if how == 0:
        return np.float64(v)
    if how == 1 and whole:
        return float(round(v))                 # whole numbers, as ints below
    if how == 2 and whole and abs(v) > 1:
        return int(v)
    return v


def valid_observation(rng: random.Random):
    raw = _deep(BASE)
    changed = {}
    for _ in range(rng.randrange(1, 5)):
        path, leaf = rng.choice(LEAVES)
        v = _valid_value(rng, leaf)
        _get(raw, path)[path[-1]] = v
        changed[path] = (path, leaf, v)
    if rng.random() < 0.2:
        del raw[rng.choice(["label", "joints", "landing", "head_impact", "first_impact"])]
    return raw, list(changed.values())


def _check_valid(obs: Observation, raw, changed):
    """The parsed observation holds the changed values."""
    for path, leaf, v in changed:
        if path[0] not in raw or path[0] == "positions" and path[1] not in raw["positions"]:
            continue
        if leaf in ("x", "y", "z"):
            seg = "lower_torso" if path[1] == "pelvis" else path[1]
            assert getattr(obs.positions[seg], path[2]) == float(v)
        elif leaf == "angle":
            assert obs.joints["r_knee_flexion"].value == float(v)
        elif leaf == "label":
            assert obs.label.value == v
        elif leaf == "thr":
            assert obs.head_impact.threshold_N == float(v)


# ------------------------------------------------------------------------------ files

def _toml_key(k: str) -> str:
    return k if _plain(k) and "." not in k and "+" not in k else json.dumps(k)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()
                                if x is not None) + " }"
    raise TypeError(type(v))


def toml_document(d: dict, table: str = "") -> str:
    """Top-level scalars, then one [table] per mapping (inline tables below it)."""
    lines = [f"[{table}]"] if table else []
    for k, v in d.items():
        if v is None or isinstance(v, dict):
            continue
        lines.append(f"{_toml_key(k)} = {toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            name = f"{table}.{_toml_key(k)}" if table else _toml_key(k)
            lines.append(f"[{name}]")
            for kk, vv in v.items():
                if vv is not None:
                    lines.append(f"{_toml_key(kk)} = {toml_value(vv)}")
    return "\n".join(lines) + "\n"


def _has_none(v) -> bool:
    if v is None:
        return True
    if isinstance(v, dict):
        return any(_has_none(x) for x in v.values())
    if isinstance(v, list):
        return any(_has_none(x) for x in v)
    return False


def _json_safe(v) -> bool:
    try:
        json.dumps(v, allow_nan=True, default=float)
        return True
    except (TypeError, ValueError):
        return False


# ------------------------------------------------------------------------------ the checks

class Tally:
    def __init__(self):
        self.n = 0
        self.tracebacks, self.silent, self.wrong_field, self.bad_message, self.rejected = \
            [], [], [], [], []

    def bad(self, label, fn, field):
        self.n += 1
        try:
            fn()
        except ValueError as exc:
            msg = str(exc)
            if "\n" in msg or len(msg) > 500:
                self.bad_message.append((label, msg[:300]))
            elif not msg.startswith(field):
                self.wrong_field.append((label, field, msg[:300]))
        except Exception as exc:  # noqa: BLE001 - a traceback is what this counts
            self.tracebacks.append((label, f"{type(exc).__name__}: {str(exc)[:200]}"))
        else:
            self.silent.append((label, field))

    def good(self, label, fn, check=None):
        self.n += 1
        try:
            out = fn()
        except ValueError as exc:
            self.rejected.append((label, str(exc)[:300]))
        except Exception as exc:  # noqa: BLE001
            self.tracebacks.append((label, f"{type(exc).__name__}: {str(exc)[:200]}"))
        else:
            if check is not None:
                check(out)

    def assert_clean(self):
        report = {"tracebacks": self.tracebacks, "silently accepted": self.silent,
                  "wrong field": self.wrong_field, "not one short line": self.bad_message,
                  "valid rejected": self.rejected}
        bad = {k: v[:5] for k, v in report.items() if v}
        assert not bad, f"{sum(len(v) for v in report.values())} of {self.n}: {bad}"


def test_fuzzed_observation_dicts():
    rng = random.Random(SEED)
    t = Tally()
    for i in range(N_DICTS):
        if rng.random() < 0.75:
            raw, field = bad_observation(rng)
            t.bad(f"dict {i}: {field}", lambda: Observation.from_dict(raw), field)
        else:
            raw, changed = valid_observation(rng)
            t.good(f"dict {i}", lambda: Observation.from_dict(raw),
                   lambda o: _check_valid(o, raw, changed))
    t.assert_clean()
    assert t.n == N_DICTS


def test_fuzzed_observation_files(tmp_path):
    rng = random.Random(SEED + 1)
    t = Tally()
    t0 = time.perf_counter()
    for i in range(N_FILES):
        bad = rng.random() < 0.7
        raw, field = bad_observation(rng) if bad else (valid_observation(rng)[0], None)
        as_json = _has_none(raw) or rng.random() < 0.5
        if as_json and not _json_safe(raw):
            as_json = False
        wrap = rng.random() < 0.3
        p = tmp_path / f"o{i}.{'json' if as_json else 'toml'}"
        if as_json:
            text = json.dumps({"observation": raw} if wrap else raw, default=float)
        else:
            text = toml_document(raw, "observation" if wrap else "")
        if field is not None and wrap:
            field = "observation." + field if field != "observation" else "observation"
        corrupt = rng.choices(["none", "dup", "trunc", "utf16", "nul", "bom", "flip"],
                              [60, 8, 8, 5, 5, 7, 7])[0]
        data = text.encode()
        if corrupt == "dup" and as_json and text.startswith("{") and len(text) > 2:
            key = "observation" if wrap else rng.choice(sorted(raw) or ["label"])
            data = ("{" + json.dumps(key) + ": 1, " + text[1:]).encode() if (
                wrap or key in raw) else data
            if data != text.encode():
                field, bad = str(p), True
        elif corrupt == "trunc" and as_json:
            data, field, bad = text[: len(text) // 2].encode(), str(p), True
        elif corrupt == "utf16":
            data, field, bad = text.encode("utf-16"), str(p), True
        elif corrupt == "nul":
            j = rng.randrange(len(text) + 1)
            data, field, bad = (text[:j] + "\0" + text[j:]).encode(), str(p), True
        elif corrupt == "bom":
            data = text.encode("utf-8-sig")
        elif corrupt == "flip":
            b = bytearray(data)
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data, field, bad = bytes(b), None, None
        p.write_bytes(data)
        if bad is None:                          # anything but a traceback or a long message
            t.bad(f"file {i} flipped", lambda: Observation.from_file(p), "")
            if t.silent and t.silent[-1][0] == f"file {i} flipped":
                t.silent.pop()
        elif bad:
            t.bad(f"file {i} ({corrupt}): {field}", lambda: Observation.from_file(p), field)
        else:
            t.good(f"file {i} ({corrupt})", lambda: Observation.from_file(p))
    t.assert_clean()
    assert time.perf_counter() - t0 < TIME_LIMIT_S


# ------------------------------------------------------------------------------ case files

SWEEP = {"environment": {"platform_height_m": 1.0},
         "space": {"vx_mps": {"range": [0.0, 1.0]}, "mode": {"values": ["walk_off", "push"]}}}
OPTIONS = {"budget": 64, "method": "cem", "seed": 0, "batch_size": 32}
BAD_OPTIONS = {
    "budget": [0, -1, 1.5, "8", True, MAX_BUDGET + 1, 10 ** 30, math.nan],
    "batch_size": [0, MAX_BATCH + 1, "4", 2.0],
    "rounds": [0, 2.5, "2"],
    "top_k": [0, -3, "10"],
    "seed": [-1, 1.5, "0", True, 2 ** 63, 2 ** 70],
    "method": ["anneal", "", 1, "CEM", ["cem"]],
    "unknown_facing": [1, "yes", 0, "true"],
    "elite_fraction": [0, 1, 1.5, -0.2, math.nan, "0.2",
                       1e-9, 0.01, 1 / 64],       # fewer than two of the 64 falls (issue 37)
    "accept_fraction": [0, 1.01, math.nan, math.inf, "0.2"],
    "accept_threshold": [-1, math.nan, math.inf, "0", True, -10 ** 400],
    "replicates": [0, -2, 1.5, "2", True],
    "replicate_backends": ["mjx", [], ["gpu"], ["native", 1], 2],
    "max_falls": [0, 1.5, "100", 100],          # 100: with a fixed budget, auto's cap is refused
    "max_wall_s": [0, -1.0, math.nan, math.inf, "60", 60],
}
RULES = ("walk_off", "push", "jump")
GOOD_MODES = ["slip", "backward", "trip", "stumble", "faint", "lateral", "bump", "rush",
              "walk_off", "push", "jump"]


def mode_typo(rng: random.Random) -> str:
    r = rng.choice(RULES)
    how = rng.randrange(6)
    if how == 0:
        return rng.choice([r.upper(), r.capitalize(), r.title()])
    if how == 1:
        return r.replace("_", rng.choice(["-", " ", "", "__"])) if "_" in r else r + "_"
    if how == 2:
        i = rng.randrange(len(r))
        out = r[:i] + r[i + 1:]
        return out if out.replace("_", "") else r + "s"
    if how == 3:
        i = rng.randrange(len(r) - 1)
        out = r[:i] + r[i + 1] + r[i] + r[i + 2:]
        return out if out != r else r + "ed"
    if how == 4:
        return r + rng.choice(["ed", "s", "ing", "_edge", "_x", "2"])
    return rng.choice(["pushed_from_behind", "walk", "jmup", "puhs", "wlak_off", "ush",
                       "no_jump", " push"])


def case_text(sweep, obs, inverse, top=None) -> str:
    parts = []
    for k, v in (top or {}).items():
        parts.append(f"{_toml_key(k)} = {toml_value(v)}")
    parts.append(toml_document({k: v for k, v in sweep.items() if not isinstance(v, dict)},
                               "sweep").rstrip())
    for k, v in sweep.items():
        if isinstance(v, dict):
            parts.append(toml_document(v, f"sweep.{k}").rstrip())
    parts.append(toml_document(obs, "observation").rstrip())
    if inverse is not None:
        parts.append(toml_document(inverse, "inverse").rstrip())
    return "\n".join(parts) + "\n"


def test_fuzzed_case_files(tmp_path):
    rng = random.Random(SEED + 2)
    t = Tally()
    t0 = time.perf_counter()
    for i in range(N_CASES):
        sweep, obs, opts, top = _deep(SWEEP), _deep(BASE), dict(OPTIONS), {}
        kind = rng.choices(["obs", "option", "unknown_option", "mode", "name", "tables", "space",
                            "prior", "datum", "good", "good_mode", "good_datum", "file"],
                           [25, 18, 4, 15, 6, 5, 4, 8, 4, 12, 8, 3, 3])[0]
        field, good, data = None, False, None
        if kind == "obs":
            o, f = bad_observation(rng)
            if _has_none(o):
                o, f = _deep(BASE), "label.value"
                o["label"]["value"] = "nope"
            obs = o if o else {"note": "x"}
            field = "observation." + f if f != "observation" else "observation"
        elif kind == "option":
            k = rng.choice(sorted(BAD_OPTIONS))
            opts[k] = rng.choice(BAD_OPTIONS[k])
            field = f"inverse.{k}"
        elif kind == "unknown_option":
            k = rng.choice(["budgte", "Budget", "seed_", "top-k", "batch"])
            opts[k] = 1
            field = f"inverse.{k}"
        elif kind == "mode":
            typo = mode_typo(rng)
            if rng.random() < 0.5:
                sweep["space"]["mode"] = typo
                field = "sweep.space.mode"
            else:
                j = rng.randrange(3)
                labels = [m for m in GOOD_MODES if m != typo][:2]
                labels.insert(j, typo)
                sweep["space"]["mode"] = {"values": labels}
                field = f"sweep.space.mode.values[{j}]"
        elif kind == "name":
            top["name"] = rng.choice([".", "..", "...", "a b", "", "x/y", 5, "a\nb", "é"])
            field = "name"
        elif kind == "tables":
            which = rng.choice(["sweep", "observation", "inverse", "extra", "sweep_name"])
            if which == "extra":
                top["colour"] = 1
                field = "colour"
            elif which == "sweep_name":
                sweep["name"] = "other"
                field = "sweep.name"
            elif which == "inverse":
                opts = None
                top["inverse"] = rng.choice([5, "x", [1]])
                field = "inverse"
            else:
                top[which] = rng.choice([5, "x", [1]])
                field = which
        elif kind == "space":
            if rng.random() < 0.5:
                sweep["space"]["vx"] = 1.0
                field = "sweep.space.vx"
            else:
                sweep["space"]["vx_mps"] = {"range": [0.0, 99.0]}
                field = "sweep.space.vx_mps.range"
        elif kind == "prior":           # a prior that sweeps nothing (issue 37)
            sweep["space"] = rng.choice([
                None, {"mode": "push"}, {"vx_mps": 0.5},
                {"vx_mps": 0.5, "pitch_deg": 2.0, "mode": rng.choice(GOOD_MODES)},
                {"mode": {"values": rng.sample(GOOD_MODES, 3)}},
                {"mode": {"values": ["slip", "trip"]}, "push_force_N": 300.0}])
            if sweep["space"] is None:
                del sweep["space"]
            field = "sweep.space"
        elif kind == "datum":           # x from a platform edge the scene does not have
            del sweep["environment"]
            obs["datum"] = "platform_edge"
            field = "observation.datum"
        elif kind == "good_datum":
            obs["datum"] = "platform_edge"
            if rng.random() < .5:               # the platform swept, not set
                del sweep["environment"]
                sweep["space"]["platform_height_m"] = {"range": [0.5, 3.0]}
            good = True
        elif kind == "good":
            obs, _ = valid_observation(rng)
            good = True
        elif kind == "good_mode":
            sweep["space"]["mode"] = {"values": rng.sample(GOOD_MODES, 3)}
            if rng.random() < .3:               # modes alone, whose rules make falls differ
                sweep["space"] = {"mode": {"values": ["walk_off", "push"]},
                                  "push_force_N": 300.0}
            good = True
        else:
            text = case_text(sweep, obs, opts)
            how = rng.choice(["utf16", "nul", "bom"])
            if how == "utf16":
                data, field = text.encode("utf-16"), "case"
            elif how == "nul":
                j = rng.randrange(len(text))
                data, field = (text[:j] + "\0" + text[j:]).encode(), "case"
            else:
                data, good = text.encode("utf-8-sig"), True
        p = tmp_path / f"case{i}.toml"
        if data is None:
            if "sweep" in top or "observation" in top:
                body = case_text(sweep, obs, opts).split("\n")
                keep, skip = [], False
                for line in body:              # drop the replaced table
                    if line.startswith("["):
                        name = line.strip("[]").split(".")[0]
                        skip = name in top
                    if not skip:
                        keep.append(line)
                text = "\n".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in top.items()) \
                    + "\n" + "\n".join(keep)
            else:
                text = case_text(sweep, obs, opts, top)
            data = text.encode()
        p.write_bytes(data)
        if field == "case":
            field = str(p)
        if good:
            t.good(f"case {i} ({kind})", lambda: load_case(p))
        else:
            t.bad(f"case {i} ({kind}): {field}", lambda: load_case(p), field)
    t.assert_clean()
    assert time.perf_counter() - t0 < TIME_LIMIT_S


def test_the_generators_make_what_they_say():
    """The bad inputs are bad for the reason given (spot checks), the valid ones valid."""
    rng = random.Random(0)
    kinds = {bad_observation(rng)[1].split(".")[0] for _ in range(500)}
    assert {"positions", "joints", "landing", "label", "head_impact", "first_impact", "datum",
            "note", "observation"} <= kinds
    assert all(mode_typo(rng) not in RULES for _ in range(500))
    with pytest.raises(InputError):
        Observation.from_dict({"positions": {"head": {"x_m": 1.0, "sd_m": 5e-324}}})
