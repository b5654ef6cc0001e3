"""The model's validation status: THE one place of its current figures (issue 36).

The case report (fallsweep/report.py, Section 2: :data:`VALIDATION`), the README (its status box
and the tables of "Reading the numbers", generated from here) and bench/RESULTS.md's
current-figures table state these numbers, each with its source.  When ``fallsweep validate
--full`` (or bench/convergence.py, bench/engines_agreement.py) is re-run: record the run in
bench/RESULTS.md, update the numbers and their sources here, then rewrite the README's blocks::

    python -m fallsweep.validation.status README.md      # rewrites the generated blocks

tests/test_pages.py fails while a block differs from what this module generates, and checks
the README's other validation figures (convergence, engines) against these.  Pure data and
string formatting: nothing is imported but the standard library.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

__all__ = ["VALIDATION", "readme_blocks", "rewrite_readme", "within_1sd"]

VALIDATION: dict[str, Any] = {
    "seed_model": "Pascoletti G, Catelani D, Conti P, Cianetti F, Zanetti EM (2019) "
                  "A multibody simulation of a human fall: model creation and validation. "
                  "Procedia Structural Integrity 24:337-348",
    "source": "bench/RESULTS.md, sections 'What the Table 6 and human-check gaps rest on "
              "(issue 16, decision V6)' (the current `validate --full` run), 'Where the Table 6 "
              "error comes from (issue 16, decision V5)' and 'Static friction (issue 16, "
              "decision C9)', 2026-12-17; docs/decisions.md, sections Validation (V2, V3, V5, "
              "V6), Time stepping (T1-T9) and I7; README.md 'Reading the numbers'",
    "date": "2026-12-22",
    "run": "fallsweep validate --full --backend native: 16 falls per scenario, 2.0 s, adaptive "
           "step, CPU, 2026-12-22 (the contact laws of C8 and C9, the step of T10-T13; the "
           "2026-12-17 run on the earlier step gave the same table within 0.9 points)",
    "table6_source": "seed Table 6; experiment: Hajiaghamemar et al. (2015) Ann Biomed Eng "
                     "43:2143 (Hybrid III standing falls), mean +- SD",
    # scenario, description, experiment kN, experiment SD kN, seed model kN,
    # fallsweep mean kN, error % of fallsweep vs experiment, within 1 SD of the experiment
    "table6": (
        (1, "backward, hip flexion", 22.8, 2.1, 22.9, 17.0, -25.5, False),
        (2, "backward, no hip flexion", 14.9, 4.6, 14.83, 22.5, 50.8, False),
        (3, "forward, knee flexion", 20.3, 3.7, 21.46, 28.8, 42.1, False),
        (4, "forward, no knee flexion", 21.6, 6.1, 24.0, 27.3, 26.3, True),
        (5, "lateral, left upper arm deactivated", 17.1, 2.2, 18.6, 20.2, 18.3, False),
    ),
    "mean_abs_error_pct": 32.6,
    "seed_mean_abs_error_pct": 5.3,
    "target_mean_abs_error_pct": 5.0,
    "worst_error_pct": 50.8,
    "seed_worst_error_pct": 11.0,
    # the same run, every head meeting the floor alone at its fall's mean vertical head speed
    # on the head-drop law (table6.head_alone_kN): the most a neck passing no axial load could
    # change (decision V6)
    "head_alone_mean_abs_error_pct": 21.3,
    # the same run, "peak head force" read as head mass x peak acceleration (the source does not
    # say which it is; `validate` prints both): validate --full, 2026-12-22 (issue 33's step)
    "head_mass_acc_kN": (16.3, 20.6, 15.0, 13.0, 19.7),
    "head_mass_acc_mean_abs_error_pct": 29.5,
    "tuned": "Nothing was tuned against Table 6: every scenario runs on the certified floor, the "
             "ground contact of the 49 CFR 572.32 head drop (decision V3, which withdrew the "
             "earlier 0.5 x floor stiffness, V1)",
    "s5_cause": "Table 6 runs the dummy's contact (contact_tissue = \"dummy\": the head-drop law "
                "on every segment, decision C8) on the human body's geometry and masses: no "
                "Hybrid III preset exists yet (its inertias were not found); the chest-breadth "
                "upper torso (A11c) brought scenario 5 from 5 to 19 kN, the chest's depth moves "
                "the backward falls (docs/decisions.md A11c, V3); in the forward falls the "
                "head's peak is 49-63 % above that of a free head at the same speed (the trunk's "
                "momentum reaches it through the model's axially rigid neck), and the dummy's "
                "segment weights and a neck fitted to its 49 CFR 572.33 corridors make the table "
                "worse (34.4 % and 36.5 % mean abs error, decision V5)",
    "head_drop": {"test": "49 CFR 572.32 head drop, 376 mm onto a rigid plate",
                  "peak_g": 240.0, "corridor_g": (225.0, 275.0), "passed": True},
    # quantity, fallsweep mean, SD, published mean, SD, unit, published source
    # (the default human body and floor, 16 backward and 16 sideways standing falls)
    "human_checks": (
        ("pelvis vertical impact speed", 1.81, 1.14, 2.14, 0.63, "m/s",
         "Choi et al. 2015, 25 real falls"),
        ("head vertical impact speed", 4.14, 2.33, 2.91, 0.86, "m/s", "Choi et al. 2015"),
        ("hip impact force, sideways", 0.85, 0.21, 4.0, 1.7, "kN", "Lim & Choi 2020"),
    ),
    "dt_max_ms": 3.906,
    "dt_converged": True,
    "impact_step_us": 15.3,
    "convergence_head_peak_pct": 1.4,
    "convergence_hic15_pct": 3.0,
    "convergence_final_position_m": 0.024,
    "dt_source": "bench/RESULTS.md 'Falls that end at rest, friction in the step matrix, the "
                 "backend protocol (issue 33, 2026-12-22)': nine reference falls (Table 6 on "
                 "the certified floor, the human checks, 3 m and 6 m) against fixed 15 and "
                 "7.6 us steps with Richardson extrapolation; head peaks within 1.4 % (Table 6 "
                 "S2 +1.33 %), HIC15 within 3.0 % (S2 +2.98 %), final positions within 2.4 cm",
    "old_step_low_pct": 26.0,
    # float32 MJX against float64 native on the quickstart's 256 falls (bench/RESULTS.md
    # 'Static friction', bench/engines_agreement_c9.json): medians and 90th percentiles of
    # the relative differences, and the share of falls with the same status
    "engines_agreement": {"head_median_pct": 0.02, "hic15_median_pct": 0.04,
                          "head_p90_pct": 0.15, "hic15_p90_pct": 0.18, "status_same_pct": 98},
    "height_falls": "falls from 3 m: peak head forces 27 (step-off), 54 (toe-catch) and 82 kN "
                    "(unbalanced; 6 m: 35, 90 and 109 kN), fatal by any threshold: the "
                    "rigid-ellipsoid head has no skull compliance (validate --full, 2026-12-17)",
}


def within_1sd(value: float, mean: float, sd: float) -> bool:
    return abs(value - mean) <= sd


def _n(x: float) -> str:
    """A stated number as written in its source: 4.0 stays "4.0", 14.83 "14.83"."""
    return f"{x:.1f}" if float(x).is_integer() else f"{x:g}"


def _engines_text(e: dict) -> str:
    return (f"a median {e['head_median_pct']:g} % in head peak and {e['hic15_median_pct']:g} % "
            f"in HIC15 (90th percentiles {e['head_p90_pct']:g} % and {e['hic15_p90_pct']:g} %)")


VALIDATION["engines"] = (
    "float64 MJX and the native MuJoCo C backend take the same adaptive steps; on 256 quickstart "
    "falls float32 MJX and float64 native differ by "
    + _engines_text(VALIDATION["engines_agreement"])
    + ", the same posture label for every fall (README.md 'Reading the numbers', "
      "bench/RESULTS.md 'Static friction')")


def _human_phrase(row) -> str:
    q, f, fsd, p, psd, unit, src = row
    return f"{_n(f)} +- {_n(fsd)} {unit} against {_n(p)} +- {_n(psd)} {unit} ({src.split(',')[0]})"


_H = VALIDATION["human_checks"]
VALIDATION["open_issues"] = (
    "issue 16 (the human body's trunk and limbs meet the floor through a soft-tissue layer "
    "fitted to hip-impact data (C8), but the passive body lands unlike a person: in sideways "
    f"standing falls it lands on the shoulder and arm and the hip force is {_human_phrase(_H[2])}"
    f" measured in humans; the head meets the floor at {_human_phrase(_H[1])} in real falls; "
    f"the pelvis, {_n(_H[0][1])} +- {_n(_H[0][2])} against {_n(_H[0][3])} +- {_n(_H[0][4])}, is "
    f"{'within' if within_1sd(*_H[0][1:2], *_H[0][3:5]) else 'outside'} 1 SD; no Hybrid III "
    "preset)")


# --------------------------------------------------------------------------------------------
# The README's generated blocks
# --------------------------------------------------------------------------------------------

def _speed_phrase(row) -> str:
    q, f, fsd, p, psd = row[:5]
    if within_1sd(f, p, psd):
        return "at the measured speed (within 1 SD)"
    return f"{'faster' if f > p else 'slower'} ({_n(f)} against {_n(p)} {row[5]})"


def _status_box(V) -> str:
    h = {r[0].split()[0]: r for r in V["human_checks"]}
    pelvis, head, hip = h["pelvis"], h["head"], h["hip"]
    hd = V["head_drop"]
    lines = [
        "**Status.**  A *passive rigid-body* model: rigid ellipsoids on passive joints, no muscle "
        "tone, no protective response; the head has no skull compliance.  **Absolute forces are "
        "indicative**: compare falls with one another.",
        f"Validation ({V['date']}): seed Table 6's peak head forces (Hybrid III standing falls) "
        f"are off by {V['mean_abs_error_pct']:.1f} % on average, nothing tuned (the seed model, "
        f"tuned per scenario: {V['seed_mean_abs_error_pct']:.1f} %); the head drop gives "
        f"{hd['peak_g']:.0f} g (corridor {hd['corridor_g'][0]:.0f}-{hd['corridor_g'][1]:.0f} g); "
        f"in human falls the pelvis lands {_speed_phrase(pelvis)}, the head "
        f"{_speed_phrase(head)}, and the sideways hip force is {_n(hip[1])} against "
        f"{_n(hip[3])} {hip[5]}: a passive body lands unlike a person.",
        f"The time step is converged (head peaks within {V['convergence_head_peak_pct']:g} %).",
        "More: [Reading the numbers](#reading-the-numbers-injury-validation-the-engines-agreement)"
        ", [bench/RESULTS.md](bench/RESULTS.md).",
    ]
    return "\n".join("> " + line for line in _wrap_md("  ".join(lines), 94))


def _table6_block(V) -> str:
    out = ["| scenario | experiment [kN] | seed model [kN] | fallsweep [kN] | error |",
           "|---|---|---|---|---|"]
    for n, desc, e, sd, s, f, err, w in V["table6"]:
        out.append(f"| {n} {desc} | {_n(e)} +- {_n(sd)} | {_n(s)} | {f:.1f} | {err:+.0f} %"
                   f"{' (within 1 SD)' if w else ''} |")
    acc = " / ".join(_n(x) for x in V["head_mass_acc_kN"])
    out += ["", *_wrap_md(
        f"Mean |error| {V['mean_abs_error_pct']:.1f} % (the seed model, tuned per scenario: "
        f"{V['seed_mean_abs_error_pct']:.1f} %; the target "
        f"{V['target_mean_abs_error_pct']:.0f} %).  Every head meeting the floor alone at its "
        f"fall's speed would give {V['head_alone_mean_abs_error_pct']:.1f} %.  Read as head mass "
        f"x peak acceleration (the source does not say which it is; `validate` prints both): "
        f"{acc} kN, mean |error| {V['head_mass_acc_mean_abs_error_pct']:.1f} %.", 96)]
    return "\n".join(out)


def _human_block(V) -> str:
    out = ["| quantity | fallsweep | published | |", "|---|---|---|---|"]
    for q, f, fsd, p, psd, unit, src in V["human_checks"]:
        where = "within 1 SD" if within_1sd(f, p, psd) else "outside 1 SD"
        out.append(f"| {q} | {_n(f)} +- {_n(fsd)} {unit} | {_n(p)} +- {_n(psd)} {unit} ({src}) | "
                   f"{where} |")
    return "\n".join(out)


def _wrap_md(text: str, width: int) -> list[str]:
    """Greedy wrap at the spaces of ``text`` (the separators kept as written, so sentences keep
    their two spaces), no line longer than ``width`` unless one word is."""
    lines, cur = [], ""
    for word, sep in re.findall(r"(\S+)( *)", text):
        if cur and len(cur.rstrip()) + len(word) + (len(cur) - len(cur.rstrip())) > width:
            lines.append(cur.rstrip())
            cur = ""
        cur += word + sep
    if cur.strip():
        lines.append(cur.rstrip())
    return lines


def readme_blocks(V: dict | None = None) -> dict[str, str]:
    """The README's generated blocks, by name: ``status`` (the box near the top), ``table6``
    and ``human`` (the tables of "Reading the numbers")."""
    V = VALIDATION if V is None else V
    return {"status": _status_box(V), "table6": _table6_block(V), "human": _human_block(V)}


def _marker(name: str) -> tuple[str, str]:
    return (f"<!-- generated: {name} (fallsweep/validation/status.py; "
            f"python -m fallsweep.validation.status README.md) -->", f"<!-- end: {name} -->")


def block_pattern(name: str) -> re.Pattern:
    start, end = _marker(name)
    return re.compile(re.escape(start) + r"\n(?:(.*?)\n)?" + re.escape(end), re.S)


def rewrite_readme(text: str) -> str:
    """``text`` with every generated block replaced by what this module generates (a block
    must already be there, between its two markers)."""
    for name, body in readme_blocks().items():
        pat = block_pattern(name)
        if not pat.search(text):
            raise ValueError(f"README: no generated block {name!r} (markers {_marker(name)})")
        start, end = _marker(name)
        text = pat.sub(lambda _m: f"{start}\n{body}\n{end}", text, count=1)
    return text


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m fallsweep.validation.status README.md", file=sys.stderr)
        return 2
    p = Path(args[0])
    old = p.read_text(encoding="utf-8")
    new = rewrite_readme(old)
    if new != old:
        p.write_text(new, encoding="utf-8")
    print(f"{p}: {'rewritten' if new != old else 'up to date'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
