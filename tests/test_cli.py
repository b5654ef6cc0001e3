"""The command line a newcomer meets first: help texts, overrides on every command that
simulates, the demo, and the README's walkthrough (issue 13)."""

import re
import shlex
from pathlib import Path

import pytest

from fallsweep.cli import main
from fallsweep.config import PARAMETERS, PRESETS, load_config
from fallsweep.demo import DEMO_CONFIG, STATUS_MEANING, run_demo
from fallsweep.results import read_table

ROOT = Path(__file__).resolve().parent.parent


def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_top_level_help_is_plain_text(capsys):
    text = _help(["--help"], capsys)
    assert "``" not in text
    for cmd in ("run", "inverse", "replay", "plot", "validate", "demo", "export-mjcf"):
        assert cmd in text


def test_run_help_lists_presets_and_keys(capsys):
    text = _help(["run", "--help"], capsys)
    for name in PRESETS:
        assert name in text
    for key in ("simulation.dt_s", "subject.stature_m", "environment.platform_height_m",
                "backend", "joint.<dof>_deg", "r_knee_flexion", *PARAMETERS):
        assert key in text, key


def test_validate_full_has_help(capsys):
    text = _help(["validate", "--help"], capsys)
    assert re.search(r"--full\s+\S", text), text


def test_inverse_takes_set_and_backend(capsys):
    case = str(ROOT / "configs" / "cases" / "platform_3m.toml")
    assert main(["inverse", case, "--set", "simulation.dt_s=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "simulation.dt_s" in err and "allowed" in err
    text = _help(["inverse", "--help"], capsys)
    assert "--set" in text and "--backend" in text


def test_demo_writes_a_table_pictures_and_a_record_naming_its_backend(tmp_path, capsys):
    out = run_demo(["n_samples=4", "simulation.duration_s=0.6"], output_dir=str(tmp_path))
    text = capsys.readouterr().out
    df, rec = read_table(out["table"])
    assert len(df) == 4 and out["table"] == tmp_path / "demo" / "results.parquet"
    assert rec["backend"] == "native" == rec["config"]["backend"] and rec["platform"] == "cpu"
    for status in df["status"].unique():      # every status printed is explained
        assert STATUS_MEANING[status] in text
    assert out["files"]["ground_plan"].stat().st_size > 10_000
    assert "reproduces the table bit for bit" in text
    assert out["files"]["final_posture"].stat().st_size > 10_000


def _readme_commands() -> list[list[str]]:
    """Every `fallsweep ...` shell line of the README's code blocks, in order."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    cmds = []
    for block in re.findall(r"```(?:bash|sh)?\n(.*?)```|((?:^    .*\n)+)", text, re.S | re.M):
        for line in "".join(block).splitlines():
            line = line.strip()
            if line.startswith("fallsweep "):
                cmds.append(shlex.split(line, comments=True)[1:])
    return cmds


def _run_folder(argv: list[str]) -> tuple[str, str] | None:
    """(run folder, config hash) a README `fallsweep run|demo` line writes, else None."""
    if argv[0] not in ("run", "demo"):
        return None
    sets, it = [], iter(argv[1:])
    target = None
    for a in it:
        if a == "--set":
            sets.append(next(it))
        elif a == "--backend":
            sets.append(f"backend={next(it)}")
        elif not a.startswith("-"):
            target = a
    if argv[0] == "run" and target not in PRESETS and not (ROOT / target).is_file():
        return None          # an example of a user's own file (big.toml)
    cfg = load_config(DEMO_CONFIG if argv[0] == "demo" else target, sets)
    return f"{cfg.output_dir}/{cfg.name}", cfg.hash()


def test_readme_commands_never_collide_and_only_read_what_was_made():
    """The walkthrough in order: no two lines write one run folder with different configs
    (a sweep refuses to resume another config), and replay / plot / report read a folder an
    earlier line (or `make demo`) wrote."""
    cmds = _readme_commands()
    assert len(cmds) >= 8
    made = {_run_folder(["demo"])[0]: _run_folder(["demo"])[1]}
    for argv in cmds:
        folder = _run_folder(argv)
        if folder is not None:
            name, h = folder
            assert made.setdefault(name, h) == h, f"{' '.join(argv)} collides with {name}"
        elif argv[0] in ("replay", "plot", "report"):
            target = argv[1].split("/ranked.parquet")[0].split("/results.parquet")[0]
            if target.startswith("results/") and target.count("/") == 1:
                inverse = {f"results/{Path(a[1]).stem}" for a in cmds if a[0] == "inverse"}
                assert target in made or target in inverse, f"{' '.join(argv)}: nothing made it"


def test_a_sweep_refuses_a_mode_label_that_is_a_near_miss_of_a_rule(tmp_path, capsys):
    """Issue 18 class 10: `mode = "Push"` switched nothing off in `fallsweep run`."""
    assert main(["run", "quickstart", "--set", "space.mode=Push", "--backend", "native",
                 "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "space.mode" in err[0] and "'push'" in err[0]
    assert not (tmp_path / "quickstart").exists()
