"""Case files and search options (fallsweep.inverse.case): the worked case loads, every bad
input fails with one line (fallsweep.errors.InputError) naming the key, and the inputs of a
search resolve as documented."""

from pathlib import Path

import pytest

from fallsweep.config import load_config
from fallsweep.errors import InputError
from fallsweep.inverse.case import (CASE_OPTIONS, check_options, load_case, resolve_config,
                                    resolve_observation)
from fallsweep.inverse.observation import Observation

CASES = Path(__file__).resolve().parents[1] / "configs/cases"
GOOD = ('[sweep]\n[sweep.environment]\nplatform_height_m = 1.0\n'
        '[sweep.space]\nvx_mps = { range = [0.0, 1.0] }\n'
        '[observation]\nlabel = "prone"\n')


def test_worked_case_file_loads():
    case = load_case(CASES / "platform_3m.toml")
    assert case.name == "platform_3m"
    assert case.config.environment.platform_height_m == 3.0
    assert case.config.environment.platform_edge_x_m == 0.3
    assert case.config.simulation.duration_s == 5.0
    assert set(case.config.space["mode"]["values"]) == {"walk_off", "push"}
    assert set(case.observation.positions) == {"head", "lower_torso"}
    assert all(0.1 <= lm.sd_m[0] <= 0.2 for lm in case.observation.positions.values())
    assert case.observation.label.value == "supine" and case.observation.head_impact.present
    assert case.options["budget"] == 256 and case.options["method"] == "cem"


def test_a_minimal_case_takes_the_defaults(tmp_path):
    p = tmp_path / "minimal.toml"
    p.write_text(GOOD)
    case = load_case(p)
    assert case.name == "minimal" and case.options == CASE_OPTIONS
    assert case.config.name == "minimal" and case.observation.label.value == "prone"


def test_replicate_and_auto_budget_options_of_a_case_file(tmp_path):
    p = tmp_path / "auto.toml"
    p.write_text(GOOD + '[inverse]\nbudget = "auto"\nmax_falls = 512\nmax_wall_s = 120\n'
                        'replicates = 3\nreplicate_backends = ["mjx", "native"]\n')
    o = load_case(p).options
    assert (o["budget"], o["max_falls"], o["max_wall_s"], o["replicates"]) == ("auto", 512,
                                                                              120.0, 3)
    assert o["replicate_backends"] == ["mjx", "native"]


def test_bad_observation_in_a_case_file_names_the_table(tmp_path):
    p = tmp_path / "case.toml"
    p.write_text('[sweep]\n[observation.positions]\nhead = { x_m = 1.0, sd_m = -1.0 }\n')
    with pytest.raises(ValueError, match=r"^observation\.positions\.head\.sd_m: "):
        load_case(p)
    with pytest.raises(ValueError, match=r"^observation\.positions\.head\.sd_m: "):
        Observation.from_file(p)


BAD_CASES = [
    ('colour = 1\n' + GOOD, "colour", "unknown key of a case file"),
    ('name = "a b"\n' + GOOD, "name", "letters, digits"),
    ('[sweep]\n', "observation", "missing table [observation]"),
    (GOOD.replace("[0.0, 1.0]", "[0.0, 99.0]"), "sweep.space.vx_mps.range", "exceeds the allowed"),
    (GOOD + '[inverse]\nbudget = 0\n', "inverse.budget", "integer >= 1"),
    (GOOD + '[inverse]\nmethod = "anneal"\n', "inverse.method", "allowed: cem"),
    (GOOD + '[inverse]\nbudget = "lots"\n', "inverse.budget", 'integer >= 1 or "auto"'),
    (GOOD + '[inverse]\nbudget = "auto"\nrounds = 2\n', "inverse.rounds", "exclude each other"),
    (GOOD + '[inverse]\nbudget = 64\nmax_falls = 512\n', "inverse.max_falls",
     'applies to budget = "auto" only'),
    (GOOD + '[inverse]\nreplicates = 0\n', "inverse.replicates", "integer >= 1"),
    (GOOD + '[inverse]\nreplicate_backends = ["gpu"]\n', "inverse.replicate_backends",
     "mjx, native"),
    (GOOD + '[inverse]\nbudgte = 5\n', "inverse.budgte", "unknown option"),
    (GOOD + '[inverse]\naccept_fraction = 1.5\n', "inverse.accept_fraction", "(0, 1]"),
    (GOOD + '[inverse]\nelite_fraction = 1.0\n', "inverse.elite_fraction", "(0, 1)"),
    (GOOD + '[inverse]\nunknown_facing = 1\n', "inverse.unknown_facing", "true or false"),
    (GOOD + '[inverse]\naccept_threshold = -1\n', "inverse.accept_threshold", ">= 0"),
    # issue 18
    (GOOD + '[inverse]\nbudget = 1000000000\n', "inverse.budget", "exceeds the allowed maximum"),
    (GOOD + '[inverse]\naccept_threshold = nan\n', "inverse.accept_threshold", ">= 0"),
    (GOOD.replace("vx_mps = {", 'mode = "walkoff"\nvx_mps = {'), "sweep.space.mode",
     "looks like 'walk_off'"),
    (GOOD.replace("vx_mps = {", 'mode = { values = ["slip", "Jump"] }\nvx_mps = {'),
     "sweep.space.mode.values[1]", "looks like 'jump'"),
    ('name = ".."\n' + GOOD, "name", "not only dots"),
    (GOOD.replace("[sweep]\n", '[sweep]\nname = "other"\n'), "sweep.name", "differs"),
    (GOOD + '[observation.positions]\nhead = { x_m = 1e308, sd_m = 0.1 }\n',
     "observation.positions.head.x_m", "exceeds the allowed"),
    ('sweep = 5\n[observation]\nlabel = "prone"\n', "sweep", "expected a table"),
    # issue 17: the posterior rule, its ESS target, the nuisance parameters
    (GOOD + '[inverse]\nposterior = "kernel"\n', "inverse.posterior", "allowed: likelihood, abc"),
    (GOOD + '[inverse]\ness_target = 0.5\n', "inverse.ess_target", "number >= 1"),
    (GOOD + '[inverse]\nnuisance = "yes"\n', "inverse.nuisance", "true, false or a table"),
    (GOOD + '[inverse.nuisance]\nfriction = { range = [0.3, 9.0] }\n',
     "inverse.nuisance.friction.range", "exceeds the allowed"),
]


@pytest.mark.parametrize("text,key,words", BAD_CASES, ids=[b[1] for b in BAD_CASES])
def test_bad_case_fails_in_one_line_naming_the_key(tmp_path, text, key, words):
    p = tmp_path / "case.toml"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        load_case(p)
    msg = str(exc.value)
    assert msg.startswith(key + ": ") and "\n" not in msg and words in msg, msg


def test_unreadable_case_files(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_case(tmp_path / "missing.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[sweep\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_case(p)
    # encodings: one line naming the file; a byte-order mark is fine
    p.write_bytes(GOOD.encode("utf-16"))
    with pytest.raises(InputError, match=r"broken\.toml: not UTF-8 text"):
        load_case(p)
    p.write_bytes(GOOD.encode("utf-8-sig"))
    assert load_case(p).observation.label.value == "prone"
    with pytest.raises(InputError, match="cannot read"):
        load_case(str(tmp_path / "a\0b.toml"))


def test_check_options_normalises_and_names_the_prefix():
    out = check_options({"budget": 64, "seed": 0, "accept_fraction": 1, "rounds": None})
    assert out["budget"] == 64 and out["accept_fraction"] == 1.0 and out["rounds"] is None
    with pytest.raises(InputError, match=r"^seed: expected an integer >= 0"):
        check_options({"seed": -1})
    with pytest.raises(InputError, match=r"^budget: "):
        check_options({"budget": True})


def test_inputs_of_a_search_resolve():
    scene = {"environment": {"platform_height_m": 1.0}, "space": {"vx_mps": 0.5}}
    cfg = resolve_config({"pitch_deg": {"range": [0, 5]}}, scene)
    assert dict(cfg.space) == {"pitch_deg": {"dist": "uniform", "range": (0.0, 5.0)}}
    assert cfg.environment.platform_height_m == 1.0
    assert resolve_config(None, scene) == load_config(scene) == resolve_config(scene, None)
    with pytest.raises(InputError, match=r"^space: with config given"):
        resolve_config(["vx_mps"], scene)
    obs = Observation(label="prone")
    assert resolve_observation(obs) is obs and resolve_observation({"label": "prone"}) == obs
