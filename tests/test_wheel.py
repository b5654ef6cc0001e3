"""fallsweep outside its checkout (issue 36, decision K1): the wheel is built from the sources,
installed into a fresh virtual environment outside the checkout and run from a temporary folder
with nothing of the checkout on its path.  The installed package must carry its presets, the
validation set-ups, the worked case and the native backend's C source, and build that source.

Cost: seconds.  The wheel is built by this environment's setuptools without build isolation and
installed without dependencies or an index (no download); the fresh environment sees this one's
installed dependencies through a ``.pth`` line (its own site-packages come first, and a
``.pth`` line adds a folder without running the ``.pth`` files in it, so an editable install of
fallsweep there is not seen)."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from fallsweep.config import CASE_DIR, CONFIG_DIR, PRESETS, VALIDATION_DIR

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "fallsweep"
#: what the wheel must hold besides Python modules, relative to the package
DATA = sorted(p.relative_to(PACKAGE).as_posix()
              for pattern in ("presets/*.toml", "presets/validation/*.toml",
                              "presets/cases/*.toml", "native/*.c")
              for p in PACKAGE.glob(pattern))


def _run(cmd, cwd, env, timeout=600) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, (f"{' '.join(map(str, cmd))} exited {proc.returncode}\n"
                                  f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def _clean_env(**extra) -> dict:
    """The environment of a user's shell: no PYTHONPATH (it would put the checkout first)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "PIP_"))}
    return {**env, "PIP_DISABLE_PIP_VERSION_CHECK": "1", **extra}


def _dependency_dirs() -> list[str]:
    """The folders this interpreter finds its installed packages in (its site-packages and
    those a ``.pth`` file of theirs adds), never the checkout itself.  A virtual environment
    inside the checkout (``make``'s ``.venv``, as on CI) counts: its site-packages holds no
    fallsweep source, and its editable-install ``.pth`` is not run through a ``.pth`` line."""
    out = []
    for entry in sys.path:
        p = Path(entry or ".").resolve()
        if ((p.name in ("site-packages", "dist-packages")) and p.is_dir() and p != ROOT
                and p != PACKAGE and str(p) not in out):
            out.append(str(p))
    return out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[Path, str]:
    """The wheel built from a copy of the sources (so that the build leaves nothing in the
    checkout), and the build's output."""
    work = tmp_path_factory.mktemp("wheel-build")
    src = work / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(PACKAGE, src / "fallsweep",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so"))
    proc = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                 "--no-index", "-v", "-w", work / "dist", src], work, _clean_env())
    wheels = sorted((work / "dist").glob("fallsweep-*.whl"))
    assert len(wheels) == 1
    return wheels[0], proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> dict:
    """A fresh virtual environment outside the checkout with the wheel installed in it."""
    work = tmp_path_factory.mktemp("wheel-venv")
    assert ROOT not in work.resolve().parents
    venv = work / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], work, _clean_env())
    py = venv / "bin" / "python"
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                   work, _clean_env()).stdout.strip()
    (Path(purelib) / "_fallsweep_test_deps.pth").write_text("\n".join(_dependency_dirs()) + "\n")
    _run([py, "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", wheel[0]],
         work, _clean_env())
    home = work / "home"           # a user's folder: no configs/ beside it, nothing cached
    home.mkdir()
    env = _clean_env(FALLSWEEP_CACHE_DIR=str(work / "cache"), PATH=f"{venv / 'bin'}:"
                     f"{os.environ.get('PATH', '')}")
    return {"venv": venv, "python": py, "fallsweep": venv / "bin" / "fallsweep", "home": home,
            "cache": work / "cache", "env": env}


def test_the_wheel_carries_the_presets_validation_cases_and_c_source(wheel):
    names = set(zipfile.ZipFile(wheel[0]).namelist())
    want = {f"fallsweep/{d}" for d in DATA}
    assert want <= names, sorted(want - names)
    assert {"presets/quickstart.toml", "presets/validation/scenario1.toml",
            "presets/cases/platform_3m.toml", "native/fallsweep_native.c"} <= set(DATA)
    # and no warning of the build backend (the license table's deprecation among them)
    assert "warning" not in wheel[1].lower().replace("warning: build_py: byte-compiling is "
                                                     "disabled", "").replace(
        "warning: install_lib: byte-compiling is disabled", ""), wheel[1][-3000:]


def test_the_repository_configs_folder_is_the_shipped_one():
    """One copy of every TOML file: configs/ is a link to the package's presets folder."""
    assert (ROOT / "configs").resolve() == CONFIG_DIR.resolve() == (PACKAGE / "presets").resolve()
    assert VALIDATION_DIR == CONFIG_DIR / "validation" and CASE_DIR == CONFIG_DIR / "cases"
    assert {p.stem for p in CONFIG_DIR.glob("*.toml")} == set(PRESETS)


def test_installed_package_runs_outside_the_checkout(installed):
    py, fs, home, env = (installed[k] for k in ("python", "fallsweep", "home", "env"))
    probe = _run([py, "-c", (
        "import json, fallsweep, fallsweep.config as c, fallsweep.validation.table6 as t;"
        "print(json.dumps({'file': fallsweep.__file__, 'presets': sorted(c.PRESETS),"
        "'config_dir': str(c.CONFIG_DIR), 'scenario1': str(t.config_path(1)),"
        "'case': str(fallsweep.load_case('platform_3m').name)}))")], home, env)
    info = json.loads(probe.stdout.strip().splitlines()[-1])
    venv = installed["venv"].resolve()
    assert venv in Path(info["file"]).resolve().parents, info
    assert venv in Path(info["config_dir"]).resolve().parents, info
    assert info["presets"] == sorted(PRESETS) and "quickstart" in info["presets"]
    assert Path(info["scenario1"]).is_file() and info["case"] == "platform_3m"

    # the C source travels with the package, and nothing is compiled yet
    c_src = Path(info["file"]).parent / "native" / "fallsweep_native.c"
    assert c_src.read_bytes() == (PACKAGE / "native" / "fallsweep_native.c").read_bytes()
    assert not sorted(installed["cache"].rglob("*.so"))

    run = _run([fs, "run", "quickstart", "--set", "n_samples=4", "--set", "backend=native",
                "--quiet"], home, env)
    table = home / "results" / "quickstart" / "results.parquet"
    assert table.is_file(), run.stdout[-2000:]
    import pandas as pd
    df = pd.read_parquet(table)
    assert len(df) == 4 and df["status"].notna().all()
    # the native library was compiled from the installed source into $FALLSWEEP_CACHE_DIR
    assert sorted((installed["cache"] / "native").glob("fallsweep_native_*.so")), \
        sorted(installed["cache"].rglob("*"))

    for cmd, word in (("validate", "--full"), ("demo", "--set")):
        text = _run([fs, cmd, "--help"], home, env).stdout
        assert f"usage: fallsweep {cmd}" in text and word in text, text
    text = _run([fs, "run", "--help"], home, env).stdout
    assert "quickstart" in text and str(venv) in text.replace("\n", "")


def test_pyproject_pins_the_build_backend_and_names_the_license_by_spdx():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert meta["project"]["license"] == "Apache-2.0"
    backend = meta["build-system"]["requires"]
    assert len(backend) == 1 and backend[0].startswith("setuptools==")
    assert backend[0] in meta["project"]["optional-dependencies"]["test"]


def test_a_shipped_case_loads_by_name_from_any_folder(tmp_path, monkeypatch):
    """``fallsweep inverse platform_3m`` (and load_case) find the case shipped in the package
    where no such file is in the working folder; a path is read as a path."""
    from fallsweep.errors import InputError
    from fallsweep.inverse.case import load_case

    monkeypatch.chdir(tmp_path)
    by_name = load_case("platform_3m")
    by_path = load_case(CASE_DIR / "platform_3m.toml")
    assert by_name.name == "platform_3m" and by_name.config.hash() == by_path.config.hash()
    assert by_name.observation == by_path.observation
    with pytest.raises(InputError, match="cannot read"):
        load_case("no_such_case")
    (tmp_path / "platform_3m").write_text("name = 'x'\n")     # a file of that name wins
    with pytest.raises(InputError):
        load_case("platform_3m")
