"""Issue 18, classes 10-12: observations and case files whose magnitudes, keys or mode labels
are nonsense are one-line errors naming the field; a fall still in the air at the end is
"airborne" on both backends and never ranked; a replay checks that the row's sample_id, inputs
and recorded config are those of the run it re-simulates.

The engine runs here are cheap: two falls from a 50 m platform for 1 s on each backend, in
the chunk shape of tests/test_replay.py (chunks of 4, a platform scene: the same compiled MJX
program), and a native inverse search of 8 falls of 0.3 s.

Issue 37 (the last section): a prior that sweeps nothing is refused before the nuisance
parameters are added (case files, the CLI, inverse_search; nothing simulated), a
platform-edge datum needs a platform, search seeds and elite fractions that mean nothing,
head-impact thresholds below a resting head and items given as None."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from fallsweep.errors import InputError
from fallsweep.inverse import search as S
from fallsweep.inverse.case import check_mode_labels, load_case
from fallsweep.inverse.discrepancy import MISSING_TERM, discrepancy
from fallsweep.inverse.observation import (MAX_HEIGHT_M, POSITION_LIMIT_M, SD_MAX_M, SD_MIN_M,
                                           Observation, joint_angle_bounds)
from fallsweep.inverse.posterior import rank_candidates, usable_rows
from fallsweep.physics import native as native_mod
from fallsweep.physics import reductions as R
from fallsweep.physics.status import FLAGGED_STATUS, STATUS
from fallsweep.results import read_table, write_table_atomic
from fallsweep.sweep import run_sweep
from fallsweep.viz import replay as replay_mod
from fallsweep.viz.replay import ReplayError, replay

G = 15


def one_line_error(fn, field: str) -> str:
    """fn() raises InputError whose single-line message starts with ``field``."""
    with pytest.raises(InputError) as exc:
        fn()
    msg = str(exc.value)
    assert msg.startswith(field) and "\n" not in msg and len(msg) < 400, msg
    return msg


# --------------------------------------------------------------------------------------------
# Class 10: magnitudes, duplicate keys, mode labels
# --------------------------------------------------------------------------------------------

MAGNITUDES = [
    ({"positions": {"head": {"x_m": 1e308, "sd_m": 0.1}}}, "positions.head.x_m", "1000"),
    ({"positions": {"head": {"y_m": -2e3, "sd_m": 0.1}}}, "positions.head.y_m", "1000"),
    ({"positions": {"head": {"z_m": 500.0, "sd_m": 0.1}}}, "positions.head.z_m", "102.2"),
    ({"positions": {"head": {"x_m": 10 ** 400, "sd_m": 0.1}}}, "positions.head.x_m", "range"),
    ({"positions": {"head": {"x_m": 1.0, "sd_m": 5e-324}}}, "positions.head.sd_m", "0.001"),
    ({"positions": {"head": {"x_m": 1.0, "sd_m": 1e-4}}}, "positions.head.sd_m", "0.001"),
    ({"positions": {"head": {"x_m": 1.0, "sd_m": 1e6}}}, "positions.head.sd_m", "10 m"),
    ({"positions": {"head": {"x_m": 1.0, "sd_m": [0.1, 0.1, 5e-324]}}},
     "positions.head.sd_m[2]", "0.001"),
    ({"joints": {"r_knee_flexion": {"angle_deg": 4000.0, "sd_deg": 5.0}}},
     "joints.r_knee_flexion.angle_deg", "-30 to 180 deg"),
    ({"joints": {"lumbar_twist": {"angle_deg": -51.0, "sd_deg": 5.0}}},
     "joints.lumbar_twist.angle_deg", "-50 to 50"),
    ({"joints": {"r_knee_flexion": {"angle_deg": 40.0, "sd_deg": 1e-9}}},
     "joints.r_knee_flexion.sd_deg", "0.1 deg"),
    ({"joints": {"r_knee_flexion": {"angle_deg": 40.0, "sd_deg": 720.0}}},
     "joints.r_knee_flexion.sd_deg", "180 deg"),
    ({"landing": {"pelvis": {"distance_m": 1e9, "sd_m": 0.3}}}, "landing.pelvis.distance_m",
     "1000"),
    ({"landing": {"pelvis": {"distance_m": 1.0, "sd_m": 5e-324}}}, "landing.pelvis.sd_m",
     "0.001"),
    ({"head_impact": {"present": True, "threshold_N": 1e300}}, "head_impact.threshold_N",
     "1e6 N"),
    ({"label": {"value": "prone", "confidence": 10 ** 400}}, "label.confidence", "range"),
]


@pytest.mark.parametrize("raw,field,words", MAGNITUDES, ids=[m[1] for m in MAGNITUDES])
def test_magnitudes_beyond_physical_bounds_are_refused(raw, field, words):
    msg = one_line_error(lambda: Observation.from_dict(raw), field + ":")
    assert words in msg, msg


def test_the_bounds_themselves_are_accepted_and_documented():
    lo, hi = joint_angle_bounds("r_knee_flexion")
    assert (lo, hi) == (-30.0, 180.0)
    obs = Observation.from_dict({
        "positions": {"head": {"x_m": POSITION_LIMIT_M, "y_m": -POSITION_LIMIT_M,
                               "z_m": MAX_HEIGHT_M, "sd_m": [SD_MIN_M, SD_MAX_M, 1.0]}},
        "joints": {"r_knee_flexion": {"angle_deg": hi, "sd_deg": 0.1}},
        "landing": {"head": {"distance_m": -POSITION_LIMIT_M, "sd_m": SD_MAX_M}}})
    assert obs.positions["head"].sd_m == (SD_MIN_M, SD_MAX_M, 1.0)
    # NumPy numbers are numbers
    obs = Observation(positions={"head": {"x_m": np.float32(1.5), "sd_m": np.float64(0.1)}})
    assert obs.positions["head"].x_m == 1.5
    doc = Observation.__module__
    import sys
    assert "SD_MIN_M (1 mm)" in sys.modules[doc].__doc__


def test_a_tiny_sd_no_longer_turns_the_ranking_into_sample_order():
    """sd = 5e-324 made every term overflow to the same cap (ranking = sample order); the
    smallest allowed sd keeps every term finite and ordered by the residual."""
    sim = pd.DataFrame({"final.head.x_m": [3.0, 2.0, 1.2, 1.0], "status": "ok",
                        "sample_id": [0, 1, 2, 3]})
    raw = {"positions": {"head": {"x_m": 1.0, "sd_m": SD_MIN_M}}}
    d = discrepancy(sim, Observation.from_dict(raw))
    assert np.isfinite(d["disc.total"]).all() and (d["disc.total"] < np.inf).all()
    assert not (d["disc.total"] == MISSING_TERM).any()
    ranked = rank_candidates(pd.concat([sim, d], axis=1), 4)
    assert ranked["sample_id"].tolist() == [3, 2, 1, 0]


def test_json_duplicate_keys_are_refused_naming_the_key(tmp_path):
    for text, key in (('{"label": "prone", "label": "supine"}', "label"),
                      ('{"positions": {"head": {"x_m": 1.0, "x_m": 2.0, "sd_m": 0.1}}}', "x_m"),
                      ('{"observation": {"positions": {"head": {"x_m": 1, "sd_m": 0.1}, '
                       '"head": {"x_m": 2, "sd_m": 0.1}}}}', "head")):
        p = tmp_path / "o.json"
        p.write_text(text)
        msg = one_line_error(lambda: Observation.from_file(p), str(p))
        assert f"key '{key}' is given twice" in msg, msg
    # TOML refuses them itself, also through a case file
    p = tmp_path / "o.toml"
    p.write_text('[positions]\nhead = { x_m = 1.0, sd_m = 0.1 }\n'
                 'head = { x_m = 2.0, sd_m = 0.1 }\n')
    one_line_error(lambda: Observation.from_file(p), f"{p}: not valid TOML")


def test_unreadable_observation_files_are_one_line_errors(tmp_path):
    cases = {"big.json": ('{"positions": {"head": {"x_m": ' + "9" * 5000 + ', "sd_m": 0.1}}}',
                          "more digits"),
             "deep.json": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
             "nan.json": ('{"positions": {"head": {"x_m": NaN, "sd_m": 0.1}}}', None),
             "broken.toml": ("[positions\n", "not valid TOML")}
    for name, (text, words) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        field = "positions.head.x_m" if words is None else str(p)
        msg = one_line_error(lambda: Observation.from_file(p), field)
        assert words is None or words in msg, msg
    p = tmp_path / "u16.toml"
    p.write_bytes('label = "prone"\n'.encode("utf-16"))
    assert "not UTF-8" in one_line_error(lambda: Observation.from_file(p), str(p))
    p = tmp_path / "bom.toml"
    p.write_bytes('label = "prone"\n'.encode("utf-8-sig"))
    assert Observation.from_file(p).label.value == "prone"
    one_line_error(lambda: Observation.from_file("a\0b.toml"), "'a\\x00b.toml': cannot read")
    one_line_error(lambda: S.resolve_observation(42), "observation:")


def test_keys_with_line_breaks_or_huge_values_stay_one_line():
    msg = one_line_error(lambda: Observation.from_dict(
        {"positions": {"he\nad": {"x_m": 1.0, "sd_m": 0.1}}}), "positions.'he\\nad':")
    assert "unknown segment" in msg
    msg = one_line_error(lambda: Observation.from_dict({"datum": "x" * 100_000,
                                                        "label": "prone"}), "datum:")
    assert "100002 chars" in msg
    one_line_error(lambda: Observation.from_dict({"label": {"value": "prone", "x" * 5000: 1}}),
                   "label.'xxxx")


CASE = ('[sweep]\n[sweep.environment]\nplatform_height_m = 1.0\n'
        '[sweep.space]\nvx_mps = { range = [0.0, 1.0] }\nMODE\n'
        '[observation]\nlabel = "prone"\n')


@pytest.mark.parametrize("mode,key,rule", [
    ('mode = "walkoff"', "sweep.space.mode", "walk_off"),
    ('mode = "Push"', "sweep.space.mode", "push"),
    ('mode = "walk-off"', "sweep.space.mode", "walk_off"),
    ('mode = { values = ["walk_off", "pushed"] }', "sweep.space.mode.values[1]", "push"),
    ('mode = { values = ["jmup", "slip"] }', "sweep.space.mode.values[0]", "jump"),
    ('mode = { values = ["walk_off_edge"] }', "sweep.space.mode.values[0]", "walk_off"),
    ('mode = " "', "sweep.space.mode", None),
])
def test_mode_typos_in_a_case_file_are_refused(tmp_path, mode, key, rule):
    p = tmp_path / "case.toml"
    p.write_text(CASE.replace("MODE", mode))
    msg = one_line_error(lambda: load_case(p), key + ":")
    assert rule is None or f"looks like '{rule}'" in msg, msg


def test_mode_labels_without_rules_stay_allowed(tmp_path):
    p = tmp_path / "case.toml"
    for mode in ('mode = "slip"', 'mode = { values = ["walk_off", "push", "jump", "slip", '
                                  '"backward", "trip", "bump"] }'):
        p.write_text(CASE.replace("MODE", mode))
        assert "mode" in load_case(p).config.space


def test_inverse_search_refuses_a_mode_typo_before_simulating(monkeypatch):
    def boom(*a, **k):                                   # pragma: no cover - must not run
        raise AssertionError("simulated despite a bad mode label")

    monkeypatch.setattr(S, "evaluate", boom)
    monkeypatch.setattr(S, "_engine", boom)
    scene = {"environment": {"platform_height_m": 1.0}, "backend": "native",
             "space": {"mode": {"values": ["walk_off", "psuh"]}, "vx_mps": {"range": [0, 1]}}}
    msg = one_line_error(lambda: S.inverse_search({"label": "prone"}, scene, budget=8),
                         "space.mode.values[1]:")
    assert "'push'" in msg
    check_mode_labels({"mode": {"values": ["walk_off", "slip"]}})        # fine


# --------------------------------------------------------------------------------------------
# Class 11: airborne
# --------------------------------------------------------------------------------------------

def _carry(**kw):
    c = R.init(R.Grid(quantum=5e-4, fine=1, n_fine=8, coarse=1, n_coarse=72, per_step=1))
    base = dict(step=jnp.asarray(2000, jnp.int32), last_moving=jnp.float32(1.0),
                max_speed=jnp.float32(9.0))
    base.update(kw)
    return c._replace(**{k: jnp.asarray(v, getattr(c, k).dtype) for k, v in base.items()})


def _status(c, z=48.0, depth=0.0, t_end=1.0, pass_depth=True):
    xipos = jnp.zeros((G, 3)).at[:, 2].set(z)
    last = jnp.full((G,), depth, jnp.float32)
    out = R.finalize(c, jnp.float32(t_end), jnp.zeros(33), xipos, jnp.eye(3),
                     last if pass_depth else None)
    return STATUS[int(out["status"])]


def test_airborne_status_rule_on_synthetic_reductions():
    assert "airborne" in STATUS and "airborne" in FLAGGED_STATUS
    assert STATUS[:4] == ("ok", "unstable", "penetration", "not_at_rest")   # codes kept
    flying = _carry()
    assert _status(flying) == "airborne"
    assert _status(flying, depth=1e-4) == "not_at_rest"          # touches something at the end
    assert _status(flying, z=-0.2) == "not_at_rest"              # not above the floor
    assert _status(_carry(landing_time=0.8), z=0.15) == "not_at_rest"   # a bounce after landing
    assert _status(_carry(max_speed=2 * R.UNSTABLE_SPEED_MPS)) == "unstable"
    assert _status(_carry(max_depth=2 * R.PENETRATION_LIMIT_M)) == "penetration"
    assert _status(_carry(last_moving=0.1), depth=1e-3, z=0.1) == "ok"
    assert _status(flying, pass_depth=False) == "not_at_rest"    # old callers: as before
    assert _status(_carry(step=0)) == "not_at_rest"
    # the native backend's finalize (vmapped over lanes) gives the same codes
    cs = [_carry(), _carry(landing_time=0.8)]
    batch = jax_stack(cs)
    xipos = jnp.zeros((2, G, 3)).at[:, :, 2].set(48.0)
    out = native_mod._finalize(batch, jnp.ones(2, jnp.float32), jnp.zeros((2, 33)), xipos,
                               jnp.tile(jnp.eye(3), (2, 1, 1)), jnp.zeros((2, G), jnp.float32))
    assert [STATUS[int(s)] for s in out["status"]] == ["airborne", "not_at_rest"]


def jax_stack(carries):
    import jax
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *carries)


HIGH = {"name": "high", "plan": "sobol", "n_samples": 2, "seed": 4, "chunk_size": 4,
        "simulation": {"duration_s": 1.0},
        "environment": {"platform_height_m": 50.0, "platform_edge_x_m": 0.25},
        "space": {"vx_mps": {"range": [0.6, 1.4]}, "pitch_deg": 8.0,
                  "push_force_N": {"range": [0.0, 300.0]}, "stature_m": {"range": [1.6, 1.9]}}}


@pytest.fixture(scope="module")
def high(tmp_path_factory):
    """Two falls off a 50 m platform, 1 s, on each backend: {backend: (table, path)}."""
    out = tmp_path_factory.mktemp("high")
    tables = {}
    for backend in ("native", "mjx"):
        cfg = dict(HIGH, name=f"high_{backend}", backend=backend)
        df = run_sweep(cfg, output_dir=out, progress=False)
        tables[backend] = (df, out / cfg["name"] / "results.parquet")
    return tables


def test_a_fall_from_50_m_ends_airborne_on_both_backends(high):
    for backend, (df, _) in high.items():
        assert df["status"].tolist() == ["airborne", "airborne"], backend
        assert (df["status_code"] == STATUS.index("airborne")).all()
        assert df["landing.time_s"].isna().all()                  # never reached the floor
        assert (df["final.head.z_m"] > 40).all()
    # never ranked, never in a posterior
    df = high["native"][0]
    scored = pd.concat([df, discrepancy(df, Observation(label="prone"))], axis=1)
    assert not usable_rows(scored).any() and rank_candidates(scored).empty


# --------------------------------------------------------------------------------------------
# Class 12: replay checks the sample_id, the inputs and the recorded config
# --------------------------------------------------------------------------------------------

def _rewrite(table, tmp_path, edit=None, meta_edit=None, name="results.parquet"):
    df, rec = read_table(table)
    rec.pop("result_set", None)
    if edit is not None:
        df = edit(df.copy())
    if meta_edit is not None:
        meta_edit(rec)
    return write_table_atomic(df, tmp_path / name, rec)


def test_replay_of_a_sweep_row_checks_its_plan_and_reproduces_airborne(high, tmp_path):
    _, table = high["native"]
    rp = replay(table, 1)
    assert rp.exact, rp.mismatches
    assert rp.replayed_row["status"] == "airborne"
    assert rp.inputs_checked.startswith("plan: sample 1")


def test_replay_refuses_an_edited_config_hash(high, tmp_path):
    _, table = high["native"]
    bad = _rewrite(table, tmp_path, meta_edit=lambda r: r.update(config_hash="0" * 16))
    with pytest.raises(ReplayError, match=r"recorded config hashes to \w+, not to the recorded "
                                          r"config_hash 0{16}") as exc:
        replay(bad, 0)
    assert "\n" not in str(exc.value)
    bad = _rewrite(table, tmp_path, meta_edit=lambda r: r["config"]["simulation"].update(
        duration_s=2.0))
    with pytest.raises(ReplayError, match="hashes to"):
        replay(bad, 0)


def test_replay_refuses_rows_that_are_not_the_runs_samples(high, tmp_path):
    _, table = high["native"]

    def swap(df):
        return df.iloc[[1, 0]].reset_index(drop=True)

    with pytest.raises(ReplayError, match=r"row 0 holds sample_id 1, not 0"):
        replay(_rewrite(table, tmp_path, swap), 0)

    def renumber(df):
        df["sample_id"] = [0, 7]
        return df

    with pytest.raises(ReplayError, match="sample_id 7, not 1"):
        replay(_rewrite(table, tmp_path, renumber), 1)

    def longer(df):
        extra = df.iloc[[1]].assign(sample_id=2)
        return pd.concat([df, extra], ignore_index=True)

    with pytest.raises(ReplayError, match="plan has 2 samples"):
        replay(_rewrite(table, tmp_path, longer), 2)


def test_an_input_changed_below_float32_is_caught_by_the_plan_check(high, tmp_path, monkeypatch):
    """The limitation: inputs are float32 for both backends, so a float64 change below float32
    resolution re-simulates the same fall bit for bit; the plan check (float64) catches it."""
    _, table = high["native"]

    def nudge(df):
        v = df.loc[0, "param.vx_mps"]
        df.loc[0, "param.vx_mps"] = np.nextafter(v, 2.0)
        assert np.float32(df.loc[0, "param.vx_mps"]) == np.float32(v)
        return df

    bad = _rewrite(table, tmp_path, nudge)
    with pytest.raises(ReplayError, match=r"param\.vx_mps = .* of sample_id 0 is not the "
                                          r"recorded config's plan's"):
        replay(bad, 0)
    # without the check the results replay bit for bit: the float32 rounding hides the change
    monkeypatch.setattr(replay_mod, "_check_rows", lambda *a, **k: "")
    assert replay(bad, 0).exact
    assert "float32" in replay_mod.__doc__ and "Limitation" in replay_mod.__doc__


@pytest.fixture(scope="module")
def inverse_tables(tmp_path_factory):
    out = tmp_path_factory.mktemp("inv")
    scene = {"name": "inv_replay", "backend": "native", "chunk_size": 4,
             "simulation": {"duration_s": 0.3},
             "space": {"mode": {"values": ["push", "slip"]}, "pitch_deg": {"range": [0.0, 6.0]},
                       "push_force_N": {"range": [0.0, 200.0]}, "push_t0_s": 0.05,
                       "push_duration_s": 0.1}}
    res = S.inverse_search({"label": "prone"}, scene, budget=8, batch_size=4, method="cem",
                           seed=1)
    res.save(out / "inv")
    return res, out / "inv" / "all.parquet"


def test_replay_of_inverse_rows_checks_first_round_and_support(inverse_tables, tmp_path):
    res, table = inverse_tables
    df, _ = read_table(table)
    assert df["search.round"].tolist() == [0] * 4 + [1] * 4
    rp = replay(table, 0)
    assert rp.exact and rp.inputs_checked.startswith("plan: draw 0 of the search's first")
    rp = replay(table, 5)
    assert rp.exact and rp.inputs_checked.startswith("support")
    # the second replicate's first-round draws are its own seed's (issue 34)
    assert df["search.replicate"].tolist()[:4] == [0, 0, 1, 1]
    rp = replay(table, 2)
    assert rp.exact and rp.inputs_checked.startswith("plan: draw 2 of the search's first")

    def moved(df):
        df.loc[5, "param.pitch_deg"] = 45.0
        return df

    with pytest.raises(ReplayError, match=r"param\.pitch_deg = 45\.0 is outside the recorded "
                                          r"prior"):
        replay(_rewrite(table, tmp_path, moved, name="all.parquet"), 5)

    def first_round_edit(df):
        df.loc[1, "param.pitch_deg"] = float(df.loc[1, "param.pitch_deg"]) * (1 + 1e-12)
        return df

    with pytest.raises(ReplayError, match="first-round draw"):
        replay(_rewrite(table, tmp_path, first_round_edit, name="all.parquet"), 1)

    def duplicate(df):
        df.loc[6, "sample_id"] = df.loc[5, "sample_id"]
        return df

    with pytest.raises(ReplayError, match="appears twice"):
        replay(_rewrite(table, tmp_path, duplicate, name="all.parquet"), 5)


def test_json_observation_round_trip_keeps_bounds(tmp_path):
    obs = Observation.from_dict({"positions": {"head": {"x_m": 2.0, "sd_m": 0.15}},
                                 "joints": {"r_knee_flexion": {"angle_deg": 40.0,
                                                               "sd_deg": 10.0}}})
    p = tmp_path / "o.json"
    p.write_text(json.dumps(obs.to_dict()))
    assert Observation.from_file(p) == obs
    assert math.isclose(obs.joints["r_knee_flexion"].value, 40.0)


# --------------------------------------------------------------------------------------------
# Issue 37: a prior that sweeps nothing, a datum the scene lacks, meaningless search options
# --------------------------------------------------------------------------------------------

NOTHING = ('[sweep]\nbackend = "native"\n[sweep.simulation]\nduration_s = 0.3\nSPACE'
           '[observation]\nlabel = "supine"\n[inverse]\nbudget = 8\n')


@pytest.mark.parametrize("space,what", [
    ("", "names no parameter"),
    ('[sweep.space]\nmode = "push"\npush_force_N = 300.0\n', "gives fixed values only"),
    ('[sweep.space]\nmode = { values = ["walk_off", "push"] }\n', "varies only the mode label"),
])
def test_a_prior_that_sweeps_nothing_is_refused_before_the_nuisance(tmp_path, monkeypatch,
                                                                    capsys, space, what):
    """Issue 37's regression: the check ran after the nuisance parameters (stature, mass,
    friction, stiffness) were added, so a case with no [space] ranges searched 8 falls of a
    standing body.  Refused by load_case, the CLI and inverse_search, and nothing simulated."""
    from fallsweep import cli

    def boom(*a, **k):                                   # pragma: no cover - must not run
        raise AssertionError("simulated a prior that sweeps nothing")

    monkeypatch.setattr(S, "evaluate", boom)
    monkeypatch.setattr(S, "_engine", boom)
    p = tmp_path / "case.toml"
    p.write_text(NOTHING.replace("SPACE", space))
    msg = one_line_error(lambda: load_case(p), "sweep.space: nothing is swept")
    assert what in msg
    assert cli.main(["inverse", str(p), "--output-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err == f"fallsweep: error: {msg}\n" and not (tmp_path / "out").exists()
    scene = {"backend": "native", "simulation": {"duration_s": 0.3}}
    if space:
        import tomllib
        scene["space"] = tomllib.loads(space)["sweep"]["space"]
    msg = one_line_error(lambda: S.inverse_search({"label": "supine"}, scene, budget=8),
                         "space: nothing is swept")
    assert what in msg


def test_a_prior_whose_modes_make_different_falls_is_searchable(tmp_path):
    p = tmp_path / "case.toml"
    p.write_text(NOTHING.replace("SPACE", '[sweep.space]\nmode = { values = ["walk_off", '
                                          '"push"] }\npush_force_N = 300.0\n'))
    assert dict(load_case(p).config.space["mode"]) == {"values": ("walk_off", "push")}


def test_a_platform_edge_datum_needs_a_platform(tmp_path):
    p = tmp_path / "case.toml"
    base = '[sweep.space]\npitch_deg = { range = [0.0, 5.0] }\n[observation]\n' \
           'datum = "platform_edge"\nlabel = "supine"\n'
    p.write_text(base)
    one_line_error(lambda: load_case(p), "observation.datum: 'platform_edge' measures x "
                                         "from the platform's front edge, but the scene has "
                                         "no platform (sweep.environment.platform_height_m")
    one_line_error(lambda: S.inverse_search({"label": "supine", "datum": "platform_edge"},
                                            {"space": {"pitch_deg": {"range": [0, 5]}}},
                                            budget=8), "datum: 'platform_edge'")
    p.write_text('[sweep.environment]\nplatform_height_m = 3.0\n' + base)
    assert load_case(p).observation.datum == "platform_edge"


@pytest.mark.parametrize("option,value,words", [
    ("seed", 2 ** 70, "exceeds the allowed maximum 9223372036854775807"),
    ("seed", 2 ** 63, "exceeds the allowed maximum"),
    ("elite_fraction", 1e-9, "keeps fewer than two of the 8 falls"),
    ("elite_fraction", 0.125, "keeps fewer than two"),          # ceil(0.125 x 8) = 1
])
def test_meaningless_search_options_are_refused(tmp_path, option, value, words):
    p = tmp_path / "case.toml"
    p.write_text(NOTHING.replace("SPACE", '[sweep.space]\npitch_deg = { range = [0, 5] }\n')
                 + f"{option} = {value}\n")
    msg = one_line_error(lambda: load_case(p), f"inverse.{option}: ")
    assert words in msg
    p.write_text(NOTHING.replace("SPACE", '[sweep.space]\npitch_deg = { range = [0, 5] }\n')
                 + "elite_fraction = 0.13\n")                 # ceil(0.13 x 8) = 2: kept
    assert load_case(p).options["elite_fraction"] == 0.13


def test_head_impact_thresholds_and_none_items():
    one_line_error(lambda: Observation.from_dict(
        {"head_impact": {"present": True, "threshold_N": 1e-300}}),
        "head_impact.threshold_N: 1e-300 N is below the allowed 10 to 1e6 N")
    assert Observation.from_dict(
        {"head_impact": {"present": True, "threshold_N": 10.0}}).head_impact.threshold_N == 10
    for item in ("head_impact", "label", "first_impact", "positions"):
        one_line_error(lambda: Observation.from_dict({"label": "supine", item: None}),
                       f"{item}: is None (null)")
    one_line_error(lambda: S.inverse_search({"label": "supine", "head_impact": None},
                                            {"space": {"pitch_deg": {"range": [0, 5]}}},
                                            budget=8), "head_impact: is None")
