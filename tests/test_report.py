"""Case report (fallsweep.report, ``fallsweep report``): one self-contained, well-formed HTML page
of an inverse-search folder, its numbers equal to the tables', its figures embedded PNGs, the
fit check, the one-line error on a folder that is not a result, and (when chromium is
installed) the page as a browser's DOM.

One tiny search of the worked case (configs/cases/platform_3m.toml) on the native backend is
shared by the module: 64 falls, 2 CEM rounds of 32 (about 10 s on 2 CPU cores)."""

import base64
import html
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fallsweep.inverse.observation import Observation

from fallsweep import report as R
from fallsweep import results as results_io
from fallsweep.cli import main
from fallsweep.config import load_config
from fallsweep.inverse.observation import Observation
from fallsweep.inverse.search import inverse_search, load_case

CASE = Path(__file__).resolve().parents[1] / "configs" / "cases" / "platform_3m.toml"
BUDGET = 64
NOTE = 'synthetic <script>alert("x")</script> & <b>bold</b>'
VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
        "track", "wbr"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    case = load_case(CASE)
    raw = case.config.to_dict()
    raw["backend"] = "native"
    cfg = load_config(raw)
    obs = Observation.from_dict({**case.observation.to_dict(), "note": NOTE})
    res = inverse_search(obs, cfg, budget=BUDGET, method="cem", seed=0, top_k=10, batch_size=32)
    d = tmp_path_factory.mktemp("report") / case.name
    res.save(d)
    return d


@pytest.fixture(scope="module")
def page(case_dir):
    path = R.write_report(case_dir, k=3)
    return path, path.read_text(encoding="utf-8")


class _Tree(HTMLParser):
    """Checks nesting (every non-void tag closed, in order) and collects ids, tables, images."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.errors, self.ids, self.imgs, self.tags = [], [], [], [], []
        self.urls = []
        self.tables: dict[str, list] = {}
        self._table = None
        self._row = None
        self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        if "id" in a:
            self.ids.append(a["id"])
        for k in ("src", "href"):
            if k in a:
                self.urls.append(a[k])
        if tag == "img":
            self.imgs.append(a)
        if tag == "table":
            self._table = a.get("id")
            self.tables[self._table] = []
        if tag == "tr" and self._table is not None:
            self._row = []
        if tag in ("td", "th") and self._row is not None:
            self._cell = {"text": "", "value": None}
        if tag == "span" and self._cell is not None and "data-value" in a:
            self._cell["value"] = a["data-value"]
        if tag not in VOID:
            self.stack.append((tag, self.getpos()))

    def handle_startendtag(self, tag, attrs):
        if tag not in VOID:
            self.errors.append(f"self-closed non-void <{tag}/> at {self.getpos()}")
        self.handle_starttag(tag, attrs)
        if tag not in VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        if tag in VOID:
            self.errors.append(f"end tag of void </{tag}> at {self.getpos()}")
            return
        if not self.stack or self.stack[-1][0] != tag:
            self.errors.append(f"</{tag}> at {self.getpos()} closes "
                               f"{self.stack[-1] if self.stack else 'nothing'}")
            return
        self.stack.pop()
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(self._cell)
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell["text"] += data


def parse(text: str) -> _Tree:
    t = _Tree()
    t.feed(text)
    t.close()
    assert not t.errors, t.errors[:5]
    assert not t.stack, f"unclosed: {t.stack[:5]}"
    return t


def column(tree, table_id, header):
    rows = tree.tables[table_id]
    heads = [c["text"] for c in rows[0]]
    i = heads.index(header)
    return [r[i] for r in rows[1:]]


# --------------------------------------------------------------------------------------------

def test_page_is_well_formed_self_contained_and_has_every_section(page):
    path, text = page
    assert path.name == "report.html" and text.startswith("<!DOCTYPE html>")
    tree = parse(text)
    ids = tree.ids
    assert [i for i in ids if i in dict(R.SECTIONS)] == [i for i, _ in R.SECTIONS]
    for sid, heading in R.SECTIONS:
        assert re.search(rf'<section id="{sid}"><h2>{re.escape(heading)}</h2>', text)
    assert len(ids) == len(set(ids)), "duplicate ids"
    assert "script" not in tree.tags and "link" not in tree.tags
    assert all(u.startswith("data:") for u in tree.urls), [u[:40] for u in tree.urls]
    assert not re.search(r"https?://", "".join(tree.urls))
    # figures: overlay and marginals, each a PNG data URI that decodes to a PNG
    assert len(tree.imgs) >= 2
    for img in tree.imgs:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == PNG_MAGIC and png[12:16] == b"IHDR"
        w, h = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
        assert w > 200 and h > 100
        assert img.get("alt")
    assert {"fig-overlay", "fig-marginals"} <= set(ids)


def test_text_is_escaped(page):
    _, text = page
    assert "<script" not in text and "<b>bold</b>" not in text
    assert html_escaped(NOTE) in text


def html_escaped(s):
    import html

    return html.escape(s, quote=True)


def test_mode_probabilities_match_the_tables(page, case_dir):
    _, text = page
    tree = parse(text)
    summary = json.loads((case_dir / "inverse.json").read_text())
    probs = summary["mode_probabilities"]
    modes = [c["text"] for c in column(tree, "mode-table", "mode")]
    shown = column(tree, "mode-table", "posterior probability")
    assert sorted(modes) == sorted(probs)
    for m, c in zip(modes, shown):
        assert float(c["value"]) == pytest.approx(probs[m], abs=1e-12)
        assert c["text"] == f"{probs[m]:.3f}"
    lo = column(tree, "mode-table", "bootstrap 5 %")
    hi = column(tree, "mode-table", "bootstrap 95 %")
    for m, a, b in zip(modes, lo, hi):
        assert 0.0 <= float(a["value"]) <= float(b["value"]) <= 1.0
    # the evidence table: each mode's 2 ln B as the search recorded it
    ev = {e["mode"]: e for e in json.loads((case_dir / "inverse.json").read_text())["evidence"]}
    bf = column(tree, "evidence-table", "2 ln B against the other modes")
    for m, c in zip([c["text"] for c in column(tree, "evidence-table", "mode")], bf):
        if ev[m]["two_ln_bf"] is not None:
            assert float(c["value"]) == pytest.approx(ev[m]["two_ln_bf"])
    # the report's rule reproduces the search's mode probabilities exactly
    all_, rec = results_io.read_table(case_dir / "all.parquet")
    boot = R.mode_bootstrap(all_, rec, list(probs), resamples=20)
    for m, p in probs.items():
        assert boot[m][0] == pytest.approx(p, abs=1e-12)
    acc = rec["inverse"]["accept"]
    assert f"effective sample size {R._fmt(acc['ess'])}" in text
    # the mode probabilities are taken at the declared uncertainties (decision P8)
    assert acc["mode_tau"] == 1.0
    assert f"weight at tau = {R._fmt(acc['mode_tau'])}" in text
    assert f"effective sample size {R._fmt(acc['mode_ess'])}" in text
    # the ranking check's verdict, as the search recorded it
    ranking = rec["inverse"]["ranking"]
    assert ranking and html.escape(ranking["message"]) in text
    # the replicates (issue 34): each one's answer, and the band holding theirs and the
    # bootstrap's; the summary gives the convergence verdict
    reps = rec["inverse"]["replicates"]
    assert len(tree.tables["replicates-table"]) - 1 == len(reps) == rec["inverse"]["n_replicates"]
    assert [int(c["text"]) for c in column(tree, "replicates-table", "seed")] == \
        [a["seed"] for a in reps]
    b_lo, b_hi = column(tree, "mode-table", "band low"), column(tree, "mode-table", "band high")
    for m, a, b, c, d in zip(modes, lo, hi, b_lo, b_hi):
        ps = [r["mode_probabilities"][m] for r in reps]
        assert float(c["value"]) <= min(float(a["value"]), *ps) + 1e-12
        assert float(d["value"]) >= max(float(b["value"]), *ps) - 1e-12
    verdict = "Ranking settled: " if ranking["settled"] else "Search NOT CONVERGED"
    assert verdict in text.split('id="summary"')[1].split("</div>")[0]


def test_intervals_and_ranked_numbers_match_the_tables(page, case_dir):
    _, text = page
    tree = parse(text)
    iv = pd.read_parquet(case_dir / "intervals.parquet")
    rows = tree.tables["intervals-table"][1:]
    assert len(rows) == len(iv)
    heads = [c["text"] for c in tree.tables["intervals-table"][0]]
    for (_, r), cells in zip(iv.iterrows(), rows):
        assert cells[0]["text"] == r["parameter"] and cells[2]["text"] == r["given_mode"]
        for q, h in (("q05", "5 %"), ("q50", "median"), ("q95", "95 %"),
                     ("band_lo", "band low"), ("band_hi", "band high")):
            v = cells[heads.index(h)]["value"]
            if np.isfinite(r[q]):
                assert float(v) == r[q]
            else:
                assert v == ""
        if np.isfinite(r["q05"]):           # the answer's band holds the pooled interval
            assert r["band_lo"] <= r["q05"] and r["band_hi"] >= r["q95"]
    ranked = pd.read_parquet(case_dir / "ranked.parquet")
    d = column(tree, "candidates-table", "D")
    assert len(d) == 3                                                    # k = 3
    assert [float(c["value"]) for c in d] == ranked["disc.total"].head(3).tolist()
    assert [int(c["text"]) for c in column(tree, "candidates-table", "sample_id")] == \
        ranked["sample_id"].head(3).tolist()
    heads = [c["text"] for c in tree.tables["injury-table"][0]]
    kn = [float(r[heads.index("head peak force (kN)")]["value"])
          for r in tree.tables["injury-table"][1:]]
    assert kn == pytest.approx((ranked["injury.head.peak_force_N"].head(3) / 1e3).tolist())
    # replay commands for every shown candidate
    for i in range(3):
        assert f"fallsweep replay {case_dir}/ranked.parquet --row {i}" in text


def test_injury_risks_when_the_module_exists(page, case_dir):
    _, text = page
    tree = parse(text)
    try:
        from fallsweep import injury
    except ImportError:
        assert "fallsweep.injury absent" in text
        return
    ranked = pd.read_parquet(case_dir / "ranked.parquet").head(3)
    risks = injury.risk_columns(ranked)
    rows = {r[0]["text"]: r[1:] for r in tree.tables["injury-table-risk"][1:]}
    assert list(rows) == [c for c in risks if c.startswith("risk.")]
    for c, cells in rows.items():
        want = np.asarray(risks[c], float)
        got = np.array([float(x["value"]) if x["value"] else np.nan for x in cells])
        np.testing.assert_array_equal(got, want)
    assert "injury-table-interpretation" in tree.ids


def test_fit_check_and_model_status(page, case_dir):
    from scipy import stats

    _, text = page
    tree = parse(text)
    ranked = pd.read_parquet(case_dir / "ranked.parquet")
    fit = {r[0]["text"]: r[1] for r in tree.tables["fit-table"]}
    assert float(fit["best discrepancy D"]["value"]) == ranked["disc.total"].iloc[0]
    # the search's rule: the 99.9 % quantile of D for the scene's own fall, chi-square(6) plus
    # the label and head-impact penalties (confidence 0.9 each) in 10 % of scenes each
    thr = float(fit["threshold (99.9%)"]["value"])
    assert stats.chi2.ppf(0.999, 6) < thr < stats.chi2.ppf(0.999, 6) + 7.2 + 4.4
    rec = json.loads((case_dir / "inverse.json").read_text())
    assert thr == pytest.approx(rec["fit"]["threshold"])
    assert int(fit["continuous observed items"]["text"]) == 6               # 2 landmarks x 3
    passed = ranked["disc.total"].iloc[0] <= thr
    assert fit["passed"]["text"] == ("yes" if passed else "no")
    # the validation numbers, from the one place they are kept
    V = R.VALIDATION
    assert f"{V['mean_abs_error_pct']:.1f} %" in text and f"{V['seed_mean_abs_error_pct']:.1f} %" in text
    assert "Time step: converged" in text and f"within {V['convergence_head_peak_pct']:g} %" in text
    s5 = tree.tables["table6"][5]
    assert s5[0]["text"] == "S5" and float(s5[6]["value"]) == V["table6"][4][6]
    assert "Pascoletti" in text and V["source"].split(",")[0] in text


def test_a_failing_fit_says_so(case_dir, tmp_path):
    bad = tmp_path / "bad_fit"
    shutil.copytree(case_dir, bad)
    for name in ("ranked", "all"):
        df, meta = results_io.read_table(bad / f"{name}.parquet")
        df["disc.total"] = df["disc.total"] + 100.0
        results_io.write_table_atomic(df, bad / f"{name}.parquet", meta)
    text = R.write_report(bad, tmp_path / "r.html").read_text()
    parse(text)
    assert "No simulated fall explains the evidence" in text
    assert 'class="box fail" id="fit-verdict"' in text
    obs = Observation.from_dict(json.loads((bad / "inverse.json").read_text())
                                ["record"]["inverse"]["observation"])
    fc = R.fit_check(pd.read_parquet(bad / "ranked.parquet"), pd.read_parquet(bad / "all.parquet"),
                     obs)
    assert not fc["passed"] and fc["n_within"] == 0 and fc["p_value"] < 1e-3
    # categorical reports only: a report right with confidence 0.9 is wrong in 10 % of scenes,
    # so one mismatch (penalty 2 log(0.9 * 4 / 0.1) = 7.17) is still explained
    cats = Observation(label={"value": "prone", "confidence": 0.9})
    ok = R.fit_check(pd.DataFrame({"disc.total": [7.0], "status": ["ok"]}),
                     pd.DataFrame({"disc.total": [7.0, 9.0], "status": ["ok", "ok"]}), cats)
    assert ok["passed"] and ok["threshold"] == pytest.approx(7.167, abs=1e-3)


@pytest.mark.parametrize("make", ["missing", "file", "empty", "partial", "other"])
def test_not_a_result_is_a_one_line_error(case_dir, tmp_path, make):
    target = tmp_path / "x"
    if make == "file":
        target.write_text("hello")
    elif make == "empty":
        target.mkdir()
    elif make == "partial":
        target.mkdir()
        shutil.copy(case_dir / "ranked.parquet", target / "ranked.parquet")
    elif make == "other":
        target.mkdir()
        (target / "notes.txt").write_text("hello")
    with pytest.raises(ValueError) as exc:
        R.write_report(target)
    msg = str(exc.value)
    assert "\n" not in msg and str(target) in msg and "inverse-search" in msg
    assert not (target / "report.html").exists() if target.is_dir() else True


def test_cli(case_dir, tmp_path, capsys):
    out = tmp_path / "cli.html"
    assert main(["report", str(case_dir), "-o", str(out), "--top", "2"]) == 0
    assert out.read_text().startswith("<!DOCTYPE html>")
    assert f"wrote {out}" in capsys.readouterr().out
    assert main(["report", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fallsweep: error: ") and "\n" not in err and "nope" in err
    with pytest.raises(ValueError, match="k: expected an integer"):
        R.write_report(case_dir, tmp_path / "k.html", k=0)


def test_atomic_write_leaves_no_temporary(case_dir, tmp_path):
    out = tmp_path / "sub" / "a.html"
    R.write_report(case_dir, out, k=1)
    assert [p.name for p in out.parent.iterdir()] == ["a.html"]


def test_sweep_folder_reduced_report(tmp_path):
    from fallsweep.sweep import run_sweep

    cfg = load_config({"name": "tiny", "backend": "native", "n_samples": 8, "chunk_size": 8,
                       "plan": "sobol", "simulation": {"duration_s": 1.0},
                       "space": {"push_force_N": {"range": [100.0, 400.0]},
                                 "push_segment": "upper_torso", "push_t0_s": 0.05,
                                 "push_duration_s": 0.2}})
    run_sweep(cfg, output_dir=tmp_path, progress=False)
    text = R.write_report(tmp_path / "tiny", k=3).read_text()
    tree = parse(text)
    assert [i for i in tree.ids if i in dict(R.SWEEP_SECTIONS)] == [i for i, _ in R.SWEEP_SECTIONS]
    assert len(tree.imgs) == 2
    df = pd.read_parquet(tmp_path / "tiny" / "results.parquet")
    counts = {r[0]["text"]: int(r[1]["text"]) for r in tree.tables["status-table"][1:]}
    assert counts == df["status"].value_counts().to_dict()


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed")
def test_chromium_renders_the_page(page, tmp_path):
    path, _ = page
    cmd = ["chromium", "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking", "--user-data-dir=" + str(tmp_path / "profile"),
           "--dump-dom", path.resolve().as_uri()]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    dom = out.stdout
    for sid, heading in R.SECTIONS:
        assert f'id="{sid}"' in dom and heading in dom
    assert dom.count('src="data:image/png;base64,') >= 2
    assert "No simulated fall" in dom or "The evidence is explained" in dom


def test_render_embeds_the_replayed_best_candidate(case_dir, tmp_path):
    text = R.write_report(case_dir, tmp_path / "render.html", k=1, render=True).read_text()
    tree = parse(text)
    assert "fig-render" in tree.ids
    img = next(i for i in tree.imgs if "best candidate" in i["alt"])
    assert base64.b64decode(img["src"].split(",", 1)[1])[:8] == PNG_MAGIC
    assert html_escaped("reproduces every column of the table's row bit for bit") in text
