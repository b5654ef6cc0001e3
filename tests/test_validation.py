"""The validation suite runs (small version, on the native backend: the MJX engine is held to
the native one in tests/test_native.py and tests/test_engines.py) and its outputs are sane and
complete.  The full version (``fallsweep validate --full``) and its numbers are in
bench/RESULTS.md."""

import json

import numpy as np
import pandas as pd
import pytest

from fallsweep.validation.suite import validate


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("v")
    return validate(full=False, output_dir=out, n_samples=4, backend="native"), out


def test_table6_is_complete_and_written(report):
    rep, out = report
    s = rep["table6"]
    assert list(s["scenario"]) == [1, 2, 3, 4, 5]
    assert np.all(np.isfinite(s["fallsweep_kN"])) and (s["fallsweep_kN"] > 0).all()
    assert (s["n_flagged"] == 0).all()
    back = pd.read_csv(out / "validation" / "table6.csv")
    assert np.allclose(back["fallsweep_kN"], s["fallsweep_kN"])
    assert (out / "validation" / "table6.png").stat().st_size > 5000
    # the error column is what it says
    np.testing.assert_allclose(s["fallsweep_error_pct"],
                               100 * (s["fallsweep_kN"] - s["experiment_kN"]) / s["experiment_kN"])


def test_scenarios_fall_the_way_they_are_set_up(report):
    rep, out = report
    runs = out / "validation" / "runs" / "native"
    label = {n: pd.read_parquet(runs / f"validation_s{n}" / "results.parquet")["final.label"] for n in range(1, 6)}
    assert (label[2] == "supine").all()                     # backward
    assert (label[4] == "prone").all()                      # forward
    s5 = pd.read_parquet(runs / "validation_s5" / "results.parquet")
    assert (s5["final.upper_torso.y_m"] > 0.3).all()        # fell to the left (+y)


def test_head_drop_and_height_falls(report):
    rep, out = report
    d = json.loads((out / "validation" / "head_drop.json").read_text())
    assert d["passed"] and 225 <= d["peak_g"] <= 275
    h = rep["height"].set_index("scenario")
    assert (h["landing_pelvis_m"] > 0).all()                # beyond the platform edge
    assert (h["flagged"] == 0).all()
