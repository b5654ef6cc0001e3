"""Issue 18, the config side: every bad config file, key, name, path, size or encoding is a
one-line error naming the key (or the file) and what is allowed; NumPy values are numbers.

Classes (the issue's numbering): 1 ``~`` in output_dir, 2 nothing swept, 5 unsafe names and
paths, 6 size limits, 7 encodings and messages, 13 NumPy values.  The chunk-by-chunk sampler of
class 6 is tested bit for bit in test_space.py; the fuzz test is test_fuzz_config.py.

Issue 37 (the last section): scenes that cannot exist (a wall, railing or platform edge
against the body at its start, contact-less support, timelines past the end, drives without
targets), keys given twice or in two forms, the root folder as output_dir and paths of any
length; the geometry is tested in test_scene.py."""

import codecs
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fallsweep import space
from fallsweep.config import (CONFIG_DIR, NAME_MAX, PRESETS, ConfigError, check_name,
                              check_output_dir, load_config)
from fallsweep.body.segments import SEGMENTS
from fallsweep.errors import InputError, key_text, show

GOOD = 'name = "t"\n[space]\npush_force_N = { range = [100.0, 500.0] }\n'


def one_line(exc_info, starts: str, *words: str) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg and len(msg) < 600, msg
    assert msg.startswith(starts), msg
    for w in words:
        assert w in msg, msg
    return msg


def write(tmp_path, text, name="c.toml", encoding="utf-8") -> Path:
    p = tmp_path / name
    p.write_bytes(text.encode(encoding) if isinstance(text, str) else text)
    return p


# --------------------------------------------------------------------------------------------
# 1. ~ in output_dir: expanded, once, where the config is validated
# --------------------------------------------------------------------------------------------

def test_tilde_in_output_dir_is_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    cfg = load_config("quickstart", ["output_dir=~/results"])
    assert cfg.output_dir == str(tmp_path / "results")           # every reader sees the home
    assert load_config(cfg.to_dict()) == cfg                     # stable through run.json
    assert check_output_dir("~/other") == tmp_path / "other"    # run_sweep(output_dir=...) too
    assert check_output_dir(Path("~") / "x") == tmp_path / "x"
    assert load_config("quickstart").output_dir == "results"    # no ~: untouched, relative
    with pytest.raises(ConfigError) as exc:
        load_config("quickstart", ["output_dir=~no_such_user_fallsweep/results"])
    one_line(exc, "output_dir: ", "cannot expand ~no_such_user_fallsweep")


# --------------------------------------------------------------------------------------------
# 2. nothing swept: an empty file, no [space], an empty [space]
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text", ["", "\n\n   \n", "# only a comment\n# and another\n"],
                         ids=["empty", "blank", "comments"])
def test_an_empty_config_file_is_an_error_naming_the_file(tmp_path, text):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    one_line(exc, f"{p}: the file is empty", "nothing is swept", "[space]")
    with pytest.raises(ConfigError):                     # overrides do not fill an empty file
        load_config(p, ["space.push_force_N=300"])


def test_dev_null_is_an_empty_file():
    with pytest.raises(ConfigError) as exc:
        load_config("/dev/null")
    one_line(exc, "/dev/null: the file is empty")


def test_a_file_without_space_or_with_an_empty_one(tmp_path):
    p = write(tmp_path, 'name = "t"\nn_samples = 8\n')
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    one_line(exc, f"{p}: no [space] table, so nothing is swept", "push_force_N")
    # ... unless an override names what is swept
    assert dict(load_config(p, ["space.pitch_deg=3"]).space) == {"pitch_deg": {"value": 3.0}}
    # a bad key still gets its own message first
    with pytest.raises(ConfigError, match=r"^n_samples: "):
        load_config(p, ["n_samples=0"])
    for text in ('name = "t"\n[space]\n', 'name = "t"\n[space]\n[space.joint]\n',
                 'name = "t"\nspace = {}\n'):
        with pytest.raises(ConfigError) as exc:
            load_config(write(tmp_path, text))
        one_line(exc, "space: the table is empty, so nothing is swept")
    with pytest.raises(ConfigError, match=r"^space: the table is empty"):
        load_config({"space": {}})
    with pytest.raises(ConfigError, match=r"^space: name a parameter"):
        load_config("quickstart", [("space", {})])


def test_a_dict_without_space_loads_but_cannot_be_sampled():
    """The Python API: a scene without a space (resolve_config's ``config``, a base for
    overrides) loads; sampling it is the error, so no run starts a default sweep."""
    cfg = load_config({"environment": {"platform_height_m": 1.0}})
    assert dict(cfg.space) == {}
    assert load_config(cfg, ["seed=2"]).seed == 2                 # re-validated: still loads
    with pytest.raises(InputError) as exc:
        space.SamplePlan(cfg.space, cfg.plan, cfg.n_samples, cfg.seed)
    one_line(exc, "space: nothing is swept")


def test_a_space_of_fixed_values_is_allowed(tmp_path):
    """Explicitly given fixed values are one fall (grid) or n_samples copies of it: a
    deliberate repeat, as the presets' and tests' fixed-only spaces are."""
    cfg = load_config(write(tmp_path, 'plan = "grid"\n[space]\npitch_deg = 5.0\n'))
    assert cfg.n_falls == 1 and len(space.SamplePlan(cfg.space, "grid")) == 1
    cfg = load_config({"n_samples": 3, "space": {"vx_mps": 0.5}})
    assert space.sample(cfg.space, cfg.plan, cfg.n_samples)["vx_mps"].tolist() == [0.5] * 3


def test_every_shipped_config_still_loads():
    for path in sorted(CONFIG_DIR.glob("*.toml")) + sorted((CONFIG_DIR / "validation").glob("*.toml")):
        cfg = load_config(path)
        assert cfg.space, path
    from fallsweep.inverse.case import load_case
    for path in sorted((CONFIG_DIR / "cases").glob("*.toml")):
        assert load_case(path).config.space
    assert PRESETS


# --------------------------------------------------------------------------------------------
# 5. names and paths: the run folder is always a folder inside output_dir
# --------------------------------------------------------------------------------------------

BAD_NAMES = ["..", ".", "...", ".hidden", "-rf", "a" * (NAME_MAX + 1), "a" * 300, "a\0b",
             "a/b", "../x", "a b", "", "é", "a\nb", 7, None]


@pytest.mark.parametrize("name", BAD_NAMES, ids=[show(n, 12) for n in BAD_NAMES])
def test_unsafe_names_are_refused(name):
    with pytest.raises(ConfigError) as exc:
        load_config("quickstart", [("name", name)])
    one_line(exc, "name: ")
    with pytest.raises(ConfigError):
        check_name("name", name)


def test_good_names_stay_inside_output_dir(tmp_path):
    for name in ("a", "run_1", "a..b", "v1.2-rc", "_x", "9", "a" * NAME_MAX, "conv_dt_0.0005"):
        assert load_config("quickstart", [("name", name)]).name == name
        run = check_output_dir(tmp_path / "out", name=name) / name
        assert run.resolve().parent == (tmp_path / "out").resolve()


@pytest.mark.parametrize("where,words", [
    ("/dev/null", "exists and is not a folder"),
    ("/dev/shm/../null", "exists and is not a folder"),
    ("/proc/self", "is in /proc, a system folder"),
    ("/proc/self/fallsweep", "is in /proc, a system folder"),
    ("/sys/kernel", "is in /sys, a system folder"),
    ("/dev", "is in /dev, a system folder"),
])
def test_system_folders_are_refused_as_output_dir(where, words):
    with pytest.raises(ConfigError) as exc:
        check_output_dir(where)
    one_line(exc, "output_dir: ", words)


def test_output_dir_paths(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for where, words in ((f, "exists and is not a folder"), (f / "sub", "is a file"),
                         ("a\0b", "control character"), ("a\nb", "control character"),
                         ("", "is empty"), ("x" * 1001, "at most 1000"),
                         ("x/" + "y" * 256, "255 bytes"), (5, "expected a folder path")):
        with pytest.raises(ConfigError) as exc:
            check_output_dir(where)
        one_line(exc, "output_dir: ", words)
    # the lexical checks are the key's own (at load), the file system's where a run writes
    with pytest.raises(ConfigError, match=r"^output_dir: .*control character"):
        load_config("quickstart", [("output_dir", "res\0ults")])
    assert load_config("quickstart", [("output_dir", "/proc/self")]).output_dir == "/proc/self"
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "quickstart").write_text("not a folder")
    with pytest.raises(ConfigError) as exc:
        check_output_dir(tmp_path / "out", name="quickstart")
    one_line(exc, "name: ", "exists and is not a folder")
    assert check_output_dir("/dev/shm/fallsweep-test") == Path("/dev/shm/fallsweep-test")
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()                      # a check creates nothing
    if os.geteuid() != 0:                                       # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(ConfigError, match=r"^output_dir: .*not writable"):
            check_output_dir(ro / "x")


def test_run_sweep_refuses_a_bad_output_dir_before_compiling(tmp_path):
    from fallsweep.sweep import run_sweep

    for where in ("/dev/null", "/proc/self"):
        with pytest.raises(ConfigError, match=r"^output_dir: "):
            run_sweep("quickstart", output_dir=where, progress=False)
    with pytest.raises(ConfigError, match=r"^output_dir: "):
        run_sweep("quickstart", ["output_dir=/dev/null"], progress=False)


# --------------------------------------------------------------------------------------------
# 6. size limits: n_samples and the rows of a grid
# --------------------------------------------------------------------------------------------

def test_the_fall_limit_applies_to_grids_too():
    big = {k: {"grid": [0, 10, 1000]} for k in ("pitch_deg", "roll_deg", "yaw_deg")}
    with pytest.raises(ConfigError) as exc:
        load_config({"plan": "grid", "space": big})
    one_line(exc, "space: ", 'plan = "grid" gives 1e9 falls (1000 x 1000 x 1000)',
             "more than the allowed 1e8")
    ok = {"pitch_deg": {"grid": [0, 10, 10000]}, "roll_deg": {"grid": [0, 10, 10000]}}
    assert load_config({"plan": "grid", "space": ok}).n_falls == space.MAX_FALLS
    values = {"push_segment": {"values": ["head", "upper_torso"]}, **ok}
    with pytest.raises(ConfigError, match=r"^space: plan = \"grid\" gives 2e8 falls"):
        load_config({"plan": "grid", "space": values})
    assert load_config("quickstart", [f"n_samples={space.MAX_FALLS}"]).n_falls == 10 ** 8
    with pytest.raises(ConfigError, match=r"^n_samples: 100000001 is outside"):
        load_config("quickstart", [f"n_samples={space.MAX_FALLS + 1}"])


# --------------------------------------------------------------------------------------------
# 7. encodings and messages
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("encoding,words", [
    ("utf-16", "the file is UTF-16"), ("utf-32", "the file is UTF-32"),
    ("utf-16-le", "NUL byte at line 1 (UTF-16 without a byte-order mark?)"),
    ("latin-1", "not UTF-8 (byte 0xe9 at line 2, column 8)"),
    ("cp1252", "not UTF-8 (byte 0xe9 at line 2, column 8)"),
])
def test_a_file_that_is_not_utf8_is_named(tmp_path, encoding, words):
    p = write(tmp_path, 'name = "t"\n# a café\n[space]\npitch_deg = 3.0\n', encoding=encoding)
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    one_line(exc, f"{p}: ", words, "must be UTF-8")


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    p = write(tmp_path, codecs.BOM_UTF8 + GOOD.encode())
    assert load_config(p) == load_config(write(tmp_path, GOOD, "plain.toml"))


def test_long_integers_values_and_keys_are_cut_in_messages(tmp_path):
    p = write(tmp_path, f'name = "t"\nseed = {"9" * 5000}\n[space]\npitch_deg = 3.0\n')
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    one_line(exc, f"{p}: line 2: an integer of 5000 digits", "at most 4300")
    with pytest.raises(ConfigError) as exc:
        load_config("quickstart", ["seed=" + "9" * 5000])
    one_line(exc, "seed: an integer of 5000 digits")
    with pytest.raises(ConfigError) as exc:                  # hex: read, too long to print
        load_config("quickstart", ["seed=0x" + "f" * 5000])
    one_line(exc, "seed: an integer of about 6021 digits is outside the allowed")
    with pytest.raises(ConfigError) as exc:
        load_config("quickstart", [("subject.stature_m", 10 ** 400)])
    one_line(exc, "subject.stature_m: ", "far outside the allowed")
    big = "x" * 100_000
    for override, key in ((f"name={big}", "name: "), (f"space.mode='{big}'", "space.mode: "),
                          (f"subject.sex={big}", "subject.sex: "),
                          (f"space.push_force_N.values=['{big}']", "space.push_force_N.values[0]"),
                          (f"{big}=1", "x" * 100 + "..."), (f"space.{big}=1", "space.xxx")):
        with pytest.raises(ConfigError) as exc:
            load_config("quickstart", [override])
        one_line(exc, key, "characters)")


def test_deep_nesting_is_an_error_not_a_recursion_traceback(tmp_path):
    deep = "{a = " * 500 + "1" + "}" * 500
    p = write(tmp_path, f'name = "t"\n[space]\npitch_deg = {deep}\n')
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    one_line(exc, f"{p}: nested too deeply")
    with pytest.raises(ConfigError) as exc:
        load_config("quickstart", [f"space.pitch_deg={deep}"])
    one_line(exc, "space.pitch_deg: nested too deeply")
    with pytest.raises(ConfigError) as exc:
        load_config("quickstart", [f"space.pitch_deg.values={'[' * 500}1{']' * 500}"])
    one_line(exc, "space.pitch_deg.values: nested too deeply")
    nested: dict = {}
    node = nested
    for _ in range(500):
        node["a"] = {}
        node = node["a"]
    with pytest.raises(ConfigError) as exc:
        load_config({"space": {"pitch_deg": nested}})
    one_line(exc, "space.pitch_deg.a.a.", "nested more than 16 levels deep")
    with pytest.raises(ConfigError, match=r"^space\.pitch_deg(\.a)+: nested more"):
        space.validate_space({"pitch_deg": nested})
    with pytest.raises(ConfigError, match=r"^a\.a\..*\(999 characters\): too many parts"):
        load_config("quickstart", [".".join(["a"] * 500) + "=1"])


def test_override_syntax(tmp_path):
    for bad, starts, words in (
            (["seed=1\nname='x'"], "seed: ", "line break"),
            (["space..pitch_deg=1"], "space..pitch_deg: ", "empty part"),
            ("seed=1", "overrides: ", "one string"),
            ([5], "overrides: ", "KEY=VALUE strings or (key, value) pairs"),
            ([("seed",)], "overrides: ", "pairs"),
            (5, "overrides: ", "expected a list")):
        with pytest.raises(ConfigError) as exc:
            load_config("quickstart", bad)
        one_line(exc, starts, words)


def test_a_text_key_takes_the_override_as_written():
    """``--set name=2024`` is the name "2024" (TOML would read a number): keys that take a
    string take the text; elsewhere the type is checked as before."""
    cfg = load_config("quickstart", ["name=2024", "output_dir=1e3", "space.mode=1"])
    assert (cfg.name, cfg.output_dir, dict(cfg.space["mode"])) == ("2024", "1e3", {"value": "1"})
    with pytest.raises(ConfigError, match=r"^subject\.sex: '1' is not allowed; allowed: male"):
        load_config("quickstart", ["subject.sex=1"])
    with pytest.raises(ConfigError, match=r"^name: expected a string, got 2024"):
        load_config("quickstart", [("name", 2024)])              # the Python API: as given
    with pytest.raises(ConfigError, match=r"^seed: expected an integer, got 'x'"):
        load_config("quickstart", ["seed=x"])


def test_pick_of_a_non_numeric_column_is_one_line(tmp_path):
    from fallsweep import results as results_io
    from fallsweep.viz.replay import ReplayError, pick_row

    df = pd.DataFrame({"sample_id": [0, 1, 2], "status": ["ok", "ok", "unstable"],
                       "final.label": ["prone", "supine", "prone"],
                       "final.at_rest": [True, False, True],
                       "injury.head.peak_force_N": [1.0, 3.0, 9.0]})
    p = results_io.write_table_atomic(df, tmp_path / "results.parquet",
                                      {"config": load_config("quickstart").to_dict()})
    assert pick_row(p, "injury.head.peak_force_N") == 1           # the unflagged largest
    for col, words in (("final.label", "(text, e.g. 'prone')"), ("final.at_rest", "true/false")):
        with pytest.raises(ReplayError) as exc:
            pick_row(p, col)
        one_line(exc, f"pick: column {col!r} is not numeric", words, "numeric column",
                 "injury.head.peak_force_N")


# --------------------------------------------------------------------------------------------
# 13. NumPy numbers and arrays through the Python API
# --------------------------------------------------------------------------------------------

def test_numpy_numbers_and_arrays_are_numbers():
    raw = {"n_samples": np.int64(16), "seed": np.uint32(3), "chunk_size": np.int32(8),
           "name": np.str_("np_run"),
           "subject": {"stature_m": np.float32(1.8), "mass_kg": np.float64(70.0)},
           "simulation": {"duration_s": np.float32(1.5)},
           "environment": {"railing": np.array([1.0, 1.1, 0.02])},
           "space": {"pitch_deg": {"range": np.array([0.0, 5.0])},
                     "push_force_N": {"values": np.array([100, 200])},
                     "vx_mps": {"grid": [np.float64(0), np.int16(1), np.int64(3)]},
                     "friction": {"dist": "normal", "mean": np.float32(0.5), "sd": np.float16(0.1)},
                     "push_segment": np.array(["head", "upper_torso"])[0]}}
    cfg = load_config(raw)
    plain = load_config({"n_samples": 16, "seed": 3, "chunk_size": 8, "name": "np_run",
                         "subject": {"stature_m": float(np.float32(1.8)), "mass_kg": 70.0},
                         "simulation": {"duration_s": 1.5},
                         "environment": {"railing": [1.0, 1.1, 0.02]},
                         "space": {"pitch_deg": {"range": [0.0, 5.0]},
                                   "push_force_N": {"values": [100, 200]},
                                   "vx_mps": {"grid": [0.0, 1.0, 3]},
                                   "friction": {"dist": "normal", "mean": float(np.float32(0.5)),
                                                "sd": float(np.float16(0.1))},
                                   "push_segment": "head"}})
    assert cfg == plain and cfg.hash() == plain.hash()
    assert type(cfg.n_samples) is int and type(cfg.subject.stature_m) is float
    assert cfg.subject.stature_m == pytest.approx(1.8, abs=1e-6)  # the float32 value, as given
    assert load_config("quickstart", [("n_samples", np.int64(10))]).n_samples == 10
    df = space.sample({"pitch_deg": {"range": np.array([0, 5])}}, "sobol", np.int64(4),
                      np.int64(1))
    assert len(df) == 4
    # a NumPy bool is a bool, not a number; a wrong-length array is still wrong
    with pytest.raises(ConfigError, match=r"^n_samples: expected an integer"):
        load_config({"n_samples": np.bool_(True), "space": {"pitch_deg": 1.0}})
    with pytest.raises(ConfigError, match=r"^space\.pitch_deg\.range: expected \[lo, hi\]"):
        load_config({"space": {"pitch_deg": {"range": np.zeros(3)}}})
    with pytest.raises(ConfigError, match=r"^space\.pitch_deg: a list needs a key"):
        load_config({"space": {"pitch_deg": np.zeros(2)}})


# --------------------------------------------------------------------------------------------
# Issue 37: scenes that cannot exist, keys given twice, paths of any length
# --------------------------------------------------------------------------------------------

PUSH = {"push_force_N": {"range": [100.0, 300.0]}}
SCENES = [
    # geometry against the body at its start (its toes reach x = 0.19 m at 1.75 m)
    ({"environment": {"wall_x_m": 0.0}}, "environment.wall_x_m", "into the body at its start"),
    ({"environment": {"wall_x_m": 0.05}}, "environment.wall_x_m", "allowed from 0.19"),
    ({"environment": {"wall_x_m": -0.05}}, "environment.wall_x_m", "r_foot reaches x = 0.19"),
    ({"environment": {"wall_x_m": 0.6}, "space": {"pitch_deg": {"range": [0.0, 30.0]}}},
     "environment.wall_x_m", "with space.pitch_deg = 30"),
    ({"environment": {"wall_x_m": 0.4},
      "space": {"joint.r_shoulder_flexion_deg": {"range": [0.0, 120.0]}}},
     "environment.wall_x_m", "space.joint.r_shoulder_flexion_deg = 120"),
    ({"environment": {"railing": [1.0, -0.5, 0.05]}}, "environment.railing", "below the floor"),
    ({"environment": {"railing": [0.0, 1.0, 0.05]}}, "environment.railing",
     "deep through lower_torso"),
    ({"environment": {"platform_height_m": 2.0, "railing": [-1.0, 1.5, 0.05]}},
     "environment.railing", "inside the platform"),
    ({"environment": {"platform_height_m": 2.0, "platform_edge_x_m": -0.5}},
     "environment.platform_edge_x_m", "behind the body at its start"),
    ({"environment": {"platform_height_m": 2.0},
      "space": {"platform_edge_x_m": {"range": [-1.0, 0.3]}}},
     "space.platform_edge_x_m", "behind the body"),
    ({"space": {"platform_edge_x_m": {"range": [0.0, 0.3]}}}, "space.platform_edge_x_m",
     "a platform the scene does not have"),
    ({"space": {"edge_exit": "step_off"}}, "space.edge_exit", "a platform the scene does not"),
    ({"space": {"root_height_offset_m": -0.3}}, "space.root_height_offset_m",
     "below the allowed -0.001 to 2 m"),
    # contact with the environment
    ({"environment": {"no_contact_segments": list(SEGMENTS)}},
     "environment.no_contact_segments", "lists every segment"),
    ({"environment": {"no_contact_segments": ["l_foot", "r_foot"]}},
     "environment.no_contact_segments", "the body stands on r_foot, l_foot at its start"),
    # timelines inside [0, duration_s)
    ({"simulation": {"duration_s": 1.0}, "space": {"push_t0_s": 0.5, "push_duration_s": 3.0}},
     "space.push_duration_s", "ends at 3.5 s, after the end of the simulation"),
    ({"simulation": {"duration_s": 1.0}, "space": {"push_t0_s": 1.0}}, "space.push_t0_s",
     "not before the end"),
    ({"space": {"drive_duration_s": 0.3}}, "space.drive_duration_s", "no target"),
    ({"space": {"drive.r_hip_flexion_deg": 30.0}}, "space.drive.r_hip_flexion_deg",
     "no space.drive_duration_s"),
    ({"simulation": {"locked_dofs": ["r_hip"]},
      "space": {"drive.r_hip_flexion_deg": 30.0, "drive_duration_s": 0.2}},
     "space.drive.r_hip_flexion_deg", "locked_dofs holds"),
    # given twice or in two forms: both places named
    ({"space": {"joint.r_knee_flexion_deg": 10.0, "joint": {"r_knee_flexion_deg": 20.0}}},
     "space.joint.r_knee_flexion_deg", 'given twice (flat and nested): also as '
                                       'space."joint.r_knee_flexion_deg"'),
    ({"simulation": {"locked_dofs": ["lumbar", "r_knee_flexion", "lumbar"]}},
     "simulation.locked_dofs[2]", "also as simulation.locked_dofs[0]"),
    ({"simulation": {"locked_dofs": ["lumbar_flexion", "lumbar"]}},
     "simulation.locked_dofs[1]", "a DoF of the joint 'lumbar'"),
    ({"environment": {"no_contact_segments": ["head", "head"]}},
     "environment.no_contact_segments[1]", "also as environment.no_contact_segments[0]"),
]


@pytest.mark.parametrize("raw,key,words", SCENES, ids=[f"{s[1]}-{i}" for i, s in
                                                       enumerate(SCENES)])
def test_scenes_that_cannot_exist_are_refused(raw, key, words):
    raw = {**raw, "space": {**PUSH, **raw.get("space", {})}}
    with pytest.raises(ConfigError) as exc:
        load_config(raw)
    one_line(exc, key + ": ", words)


def test_possible_scenes_near_the_impossible_ones_load():
    """Just clear of the body: a wall ahead of the toes, a railing above the head or in front
    of a balcony's edge, a platform edge ahead of the heels, a push that ends at the end, one
    foot without contact, a lean away from the wall; every shipped config (above)."""
    for raw in ({"environment": {"wall_x_m": 0.2}},
                {"environment": {"railing": [0.0, 1.86, 0.05]}},
                {"environment": {"platform_height_m": 2.0, "platform_edge_x_m": 0.5,
                                 "railing": [0.56, 3.0, 0.03]}},
                {"environment": {"platform_height_m": 2.0, "platform_edge_x_m": -0.05}},
                {"simulation": {"duration_s": 1.0}, "space": {"push_t0_s": 0.8,
                                                              "push_duration_s": 0.2}},
                {"environment": {"no_contact_segments": ["r_foot"]}},
                {"environment": {"wall_x_m": 0.6}, "space": {"pitch_deg": {"range": [-30, 5]}}},
                {"environment": {"platform_height_m": 2.0, "platform_edge_x_m": -0.5},
                 "space": {"edge_exit": "step_off", "start_velocity": "stance"}}):
        load_config({**raw, "space": {**PUSH, **raw.get("space", {})}})


def test_an_impossible_scene_runs_nothing_and_writes_nothing(tmp_path, capsys):
    from fallsweep import cli

    p = write(tmp_path, 'name = "wall"\n[environment]\nwall_x_m = 0.05\n[space]\n'
                        'push_force_N = { range = [100.0, 300.0] }\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(p), "--backend", "native", "--output-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fallsweep: error: environment.wall_x_m: ")
    assert not out.exists()


def test_the_root_folder_is_not_an_output_dir(tmp_path):
    for where in ("/", "//", "/tmp/.."):
        with pytest.raises(ConfigError) as exc:
            check_output_dir(where)
        one_line(exc, "output_dir: ", "the root of the file system")


@pytest.mark.parametrize("path", ["x" * 5000, "/tmp/" + "é" * 300 + "/c.toml",
                                  "/tmp/" + "a/" * 3000 + "c.toml", "\udcff" * 300])
def test_paths_of_any_length_and_characters_are_one_line_errors(path, capsys):
    from fallsweep import cli

    with pytest.raises(ConfigError) as exc:
        load_config(path)
    one_line(exc, key_text(path)[:20], "cannot read" if len(path) > 250 else "no such file")
    assert cli.main(["run", path]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 600 and "Traceback" not in err
