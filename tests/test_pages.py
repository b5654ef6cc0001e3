"""The pages that say where fallsweep stands (issue 36): bench/RESULTS.md opens with the current
figure of every benchmark and its links resolve; the README's status box and validation tables
are generated from the one place of those numbers (fallsweep/validation/status.py), which the
case report reads too; the README's "Reading the numbers" says what holds now, not what changed;
docs/decisions.md reads one decision at a time.  Pure text: no simulation."""

import re
from pathlib import Path

import pytest

from fallsweep import report
from fallsweep.validation import status

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
HISTORY = sorted((ROOT / "bench" / "history").glob("*.md"))
README = ROOT / "README.md"
DECISIONS = ROOT / "docs" / "decisions.md"
LINK = re.compile(r"\[([^\]]*)\]\(([^)\s]+)\)")


def slugs(path: Path) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown file (lower case, punctuation but
    hyphens and underscores dropped, each space a hyphen, repeats numbered)."""
    out, seen = set(), {}
    in_code = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            in_code = not in_code
        m = re.match(r"^#{1,6} (.*)$", line)
        if m and not in_code:
            s = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower().replace("`", "")).replace(" ", "-")
            n = seen.get(s, 0)
            seen[s] = n + 1
            out.add(s if n == 0 else f"{s}-{n}")
    return out


def _links(path: Path):
    for text, target in LINK.findall(path.read_text(encoding="utf-8")):
        if not re.match(r"^[a-z]+:", target):          # http:, mailto: not checked here
            yield text, target


@pytest.mark.parametrize("page", [RESULTS, *HISTORY, README, DECISIONS],
                         ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_and_anchor_resolves(page):
    bad = []
    for text, target in _links(page):
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in slugs(dest):
            bad.append(f"{target}: no such heading")
    assert not bad, bad


def _current_table() -> list[list[str]]:
    text = RESULTS.read_text(encoding="utf-8")
    head, _, rest = text.partition("\n## ")
    assert head.startswith("# Benchmark results") and rest.startswith("Current figures\n")
    table = re.search(r"\n(\|.*?\|)\n\n", rest, re.S).group(1).splitlines()
    assert table[0].lower().split("|")[1:-1] == [" benchmark ", " current figure ", " machine ",
                                                " date ", " command ", " section "]
    return [[c.strip() for c in row.split("|")[1:-1]] for row in table[2:]]


def test_results_open_with_the_current_figure_of_every_benchmark():
    rows = [r for r in _current_table() if not (r[0].startswith("**") and not any(r[1:]))]
    assert len(rows) >= 20
    sections = slugs(RESULTS)
    for what, figure, machine, date, command, section in rows:
        assert figure and machine and command, what
        assert re.match(r"2026-\d\d-\d\d", date), (what, date)
        anchors = [t.partition("#")[2] for _, t in LINK.findall(section)]
        assert anchors or "README" in section, (what, section)
        # a row links to a current section of this file (a history link may come beside it)
        local = [a for _, t in LINK.findall(section) if not t.partition("#")[0]
                 for a in [t.partition("#")[2]]]
        assert all(a in sections for a in local), (what, local)
    # every section of the page is the current one: superseded ones live in bench/history/
    assert "superseded by" not in "".join(
        line.lower() for line in RESULTS.read_text().splitlines() if line.startswith("#"))


def test_history_says_what_supersedes_each_section():
    text = "".join(p.read_text(encoding="utf-8") for p in HISTORY)
    heads = re.findall(r"^(#{2,3}) (.*)\n\n(.*)", text, re.M)
    assert len(heads) >= 25
    for level, head, first in heads:
        assert (head.endswith("(superseded parts)") or first.startswith(
            ("*Superseded by*", "*Not a measurement*"))), head


# ---------------------------------------------------------------------------------------------
# one place of the validation numbers
# ---------------------------------------------------------------------------------------------

def test_the_report_and_the_readme_take_the_validation_numbers_from_one_place():
    assert report.VALIDATION is status.VALIDATION
    text = README.read_text(encoding="utf-8")
    for name, body in status.readme_blocks().items():
        m = status.block_pattern(name).search(text)
        assert m, f"README: no generated block {name!r}"
        assert m.group(1) == body, (f"README's block {name!r} differs from "
                                    f"fallsweep/validation/status.py: run `python -m "
                                    f"fallsweep.validation.status README.md`")
    assert status.rewrite_readme(text) == text
    # the figures of the prose, checked against the same numbers
    V = status.VALIDATION
    e = V["engines_agreement"]
    assert status._engines_text(e).replace("a median ", "") in " ".join(text.split())
    assert f"within {V['convergence_head_peak_pct']:g} % of the limit, HIC15 within " \
           f"{V['convergence_hic15_pct']:g} %" in " ".join(text.split())
    assert f"{V['mean_abs_error_pct']:.1f} %" in text.split("## Set-up")[0]      # the status box


def test_the_validation_numbers_agree_with_one_another():
    V = status.VALIDATION
    errs = []
    for n, desc, e, sd, s, f, err, within in V["table6"]:
        assert err == pytest.approx(100 * (f - e) / e, abs=0.35), n      # f is rounded to 0.1
        assert within == status.within_1sd(f, e, sd), n
        errs.append(abs(err))
    assert sum(errs) / len(errs) == pytest.approx(V["mean_abs_error_pct"], abs=0.05)
    assert max(errs) == V["worst_error_pct"]
    mean_acc = sum(abs(a - r[2]) / r[2] for a, r in zip(V["head_mass_acc_kN"], V["table6"])) / 5
    assert 100 * mean_acc == pytest.approx(V["head_mass_acc_mean_abs_error_pct"], abs=0.2)
    box = status.readme_blocks()["status"]
    for q, f, fsd, p, psd, unit, src in V["human_checks"]:
        if not status.within_1sd(f, p, psd) and "speed" in q:
            assert f"{f:g} against {p:g}" in box.replace("\n> ", " ")
    # a change of a number changes the generated text (the test above would then fail)
    other = {**V, "mean_abs_error_pct": 99.9}
    assert status.readme_blocks(other)["table6"] != status.readme_blocks()["table6"]


def test_reading_the_numbers_says_what_holds_now():
    text = README.read_text(encoding="utf-8")
    part = text.split("## Reading the numbers")[1].split("\n## ")[0]
    words = " ".join(part.split())
    for pattern in (r"before (C\d|issue \d|it\b|the static)", r"\bearlier\b", r"without C\d",
                    r"no longer", r"withdrawn", r"\bnow (has|gives|runs|miss)", r"\bsession \d"):
        assert not re.search(pattern, words), pattern
    box = text.split("## Set-up")[0]
    assert "passive rigid-body" in box and "indicative" in box and "Table 6" in box


# ---------------------------------------------------------------------------------------------
# decisions: one screen each, every code findable
# ---------------------------------------------------------------------------------------------

def _decisions() -> dict[str, str]:
    """code -> its text: a table row `| CODE | ... |` or a `### CODE ...` block."""
    text = DECISIONS.read_text(encoding="utf-8")
    out = {}
    for code, body in re.findall(r"^\| ([A-Z]\d+[a-z]?) \| (.*) \|$", text, re.M):
        out.setdefault(code, body)
    for code, body in re.findall(r"^### ([A-Z]\d+[a-z]?)\b(.*?)(?=^#{2,3} |\Z)", text, re.M | re.S):
        out[code] = body
    return out


def test_each_decision_reads_in_one_screen():
    rows = re.findall(r"^\| [A-Z]\d+[a-z]? \|.*$", DECISIONS.read_text(encoding="utf-8"), re.M)
    assert rows and max(map(len, rows)) <= 800, max(rows, key=len)[:80]
    for code, body in _decisions().items():
        lines = sum(max(1, -(-len(line) // 100)) for line in body.splitlines() or [body])
        assert lines <= 45, f"{code}: {lines} lines of 100 characters"


def test_every_decision_code_cited_is_in_decisions_md():
    have = set(_decisions())
    cited = set()
    files = [README, RESULTS, *HISTORY, *(ROOT / "fallsweep").rglob("*.py")]
    for p in files:
        t = p.read_text(encoding="utf-8")
        cited |= set(re.findall(r"decisions?(?:\.md)?,? ([A-Z]\d+[a-z]?)\b", t))
        cited |= set(re.findall(r"decisions?(?:\.md)? [A-Z]\d+[a-z]?(?:, ([A-Z]\d+[a-z]?))", t))
    cited -= {""}
    assert cited and cited <= have, sorted(cited - have)
