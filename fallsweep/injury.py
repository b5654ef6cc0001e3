"""Injury-risk interpretation of the raw injury numbers of a results table (pure NumPy/SciPy).

The results table (fallsweep.results.results_frame) reports raw measures: ``injury.hic15``,
``injury.hic36``, ``injury.bric``, ``injury.head.peak_force_N``, ``injury.head.peak_acc_g`` and
``impact.<segment>.peak_force_N``.  This module turns them into published injury-risk figures
and reference values, with every coefficient cited below (decisions I1-I8 in
docs/decisions.md, "Injury interpretation").  Never imports JAX; reads nothing at run time.

API (other modules: results_frame, replay.json, plots, the case report)
----------------------------------------------------------------------
Curves (element-wise on arrays or scalars, float64 out, NaN in -> NaN out)::

    p_ais_hic_nhtsa(hic, level)         # level 2, 3, 4: NHTSA lognormal, applied to HIC15
    p_ais_hic_prasad_mertz(hic, level)  # level 1..6: Prasad & Mertz 1985 logistic, applied to HIC36
    p_ais_bric(bric, level)             # level 1..4: Takhounts 2013 MPS-based Weibull
    p_hip_fracture(force_N)             # P(femoral side-impact strength <= force), elderly femurs

Table columns::

    risk_columns(table) -> dict[str, np.ndarray]   # table: DataFrame or {column: array}
    risk_frame(table) -> pd.DataFrame              # the same as a DataFrame (table's index)
    RISK_COLUMNS                                   # the names, in order

+--------------------------------------+-------------------------------------------------------+
| column                               | meaning (input column)                                |
+======================================+=======================================================+
| risk.head.ais2_hic15 / ais3 / ais4   | P(AIS n+ head), NHTSA lognormal (injury.hic15)        |
| risk.head.ais2_hic36_pm / ais3 / ais4| P(AIS n+ head), Prasad & Mertz logistic (injury.hic36)|
| risk.brain.ais1_bric .. ais4_bric    | P(AIS n+ brain), Takhounts MPS Weibull (injury.bric)  |
| risk.skull_fracture.force_ratio      | head peak force / 11.9 kN (Yoganandan 1995 dynamic    |
|                                      | mean); NOT a probability                              |
| risk.skull_fracture.over_lowest      | 1.0 if head peak force >= 4.5 kN (lowest fracture     |
|                                      | force of Yoganandan 1995), else 0.0 (indicator)       |
| risk.skull_fracture.over_highest     | 1.0 if >= 14.1 kN (highest of Yoganandan 1995)        |
| risk.hip_fracture.force_N            | max of impact.{lower_torso,r_upper_leg,l_upper_leg}.  |
|                                      | peak_force_N (the force compared; N)                  |
| risk.hip_fracture.factor_of_risk     | force / 3951 N (mean side-impact femoral strength)    |
| risk.hip_fracture.p_elderly          | P(strength <= force), strength ~ N(3951, 1659) N      |
|                                      | truncated at 0 (elderly donors)                       |
+--------------------------------------+-------------------------------------------------------+

Probabilities and indicators are in [0, 1]; every column is NaN where its input is NaN (a
missing input column gives an all-NaN column).  They are deterministic, element-wise functions
of the row's own columns, so a replayed row (fallsweep.viz.replay) reproduces them bit for bit.
Rows flagged unstable / penetration keep their risk values, like their raw ones: filter on
``status`` before reading them.

Text and reference values::

    interpret(row) -> list[str]         # human-readable lines for one fall (a table row)
    row_risks(row) -> dict[str, float]  # the row's risk.* values (computed if it has none)
    THRESHOLDS                          # tuple of Threshold (key, column, value, unit, label,
                                        #   source, note)
    REFERENCE_LINES                     # {column: tuple of Threshold} for plots and reports
    reference_lines(column) -> tuple    # the same, also for impact.<segment>.peak_force_N
    thresholds_frame() -> pd.DataFrame  # THRESHOLDS as a table (case report)
    CAVEATS                             # the model caveats interpret() appends, as strings

Sources and doubts (the sourced facts are collected in the project's reference notes; "one
copy" = the value was seen in only one public copy and is not confirmed against the primary
source):

* NHTSA lognormal head curves, P = Phi((ln HIC - mu) / sigma):
  AIS3+ mu 7.45231, sigma 0.73998: NHTSA NCAP notice, 73 FR 40016 (11 July 2008), Appendix C,
  Eq. 1, applied to HIC15 (used for the H3 50M and 5F).  AIS2+ (6.96352, 0.84664) and AIS4+
  (7.65605, 0.60580): NHTSA 1999 (Eppinger et al.) / Kuppa 2004, as quoted in public code
  (pAIS.m, D. Paez 2020) - one copy.  The code copy says NHTSA used the same mu, sigma with HIC36
  (Kuppa 2004, side impact) and with HIC15 (NCAP 2008); fallsweep applies them to HIC15.
  Check values (computed): HIC15 700 -> 31.3 / 11.2 / 3.4 %, 1000 -> 47.4 / 23.1 / 10.8 %.
  The three curves were fitted separately and cross at large HIC (AIS3+/AIS4+ at about
  HIC 5300, AIS2+/AIS4+ at about 12,000), where cumulative risks would be mis-ordered;
  ``risk_columns`` takes the running minimum over the levels (P(AIS4+) <= P(AIS3+) <= P(AIS2+));
  the curve functions return the published curves unchanged (I2).
* Prasad & Mertz (1985) logistic head curves, P(AIS >= n) = 1 / (1 + exp(alpha + 200/HIC -
  beta HIC)), alpha = 1.54, 2.49, 3.39, 4.90, 7.82, 12.24 and beta = 0.00650, 0.00483, 0.00372,
  0.00351, 0.00429, 0.00565 for n = 1..6: from public code (pAIS.m cites "Prasad and Mertz";
  other copies agree on the AIS1/AIS3 pairs); the paper itself (SAE paper number not verified)
  was not retrieved.  Check (computed): HIC 1000 -> AIS2+ 90 %, AIS3+ 53 %, AIS4+ 17 %, matching
  the widely quoted "HIC 1000: 18 % severe, 55 % serious, 90 % moderate"; HIC 700 -> AIS4+ 6.1 %
  (IIHS quotes "HIC15 700 ~ 5 % AIS4+", Mertz et al. 1997, whose own coefficients were not
  found).  fallsweep applies them to HIC36, the window closer to the 1985 curves' HIC (the
  15 ms window came later) - an assumption, the curves' window is not verified (I3).  AIS5+ and
  AIS6 cross AIS4+ above HIC ~ 3700 / 3250; they are available from the function but not
  tabled.
* BrIC risk, Takhounts et al. 2013 (Stapp Car Crash J 57:243-266), MPS-based Weibull
  P = 1 - exp(-(BrIC / s)^2.84): s = 0.120 (AIS1+) and 0.602 (AIS2+) (Takhounts 2013 via the
  Elemance knowledge base); s = 0.987 (AIS3+) and 1.204 (AIS4+) - one copy, citing NHTSA
  "Injury Criteria for the THOR 50th Male ATD" rather than Takhounts 2013 itself.  The same copy
  gives 1.252 for AIS5+, not cross-checked and not used.  BrIC (fallsweep.physics.reductions)
  uses the average of the CSDM- and MPS-based critical angular velocities (66.25, 56.45,
  42.87 rad/s), as Takhounts 2013 does.  NHTSA filters the head angular rate at CFC 60; the
  model's angular velocity is unfiltered (I4).
* Skull fracture, head peak contact force (``injury.head.peak_force_N``): Yoganandan et al.
  1995 (J Neurotrauma 12(4), 12 unembalmed heads, vertex / parietal / temporal / frontal /
  occipital): failure loads 4.5-14.1 kN; mean (SE) quasistatic 6.4 (1.1) kN, dynamic
  (7.1-8.0 m/s) 11.9 (0.9) kN; the abstract says the values do not account for the loading
  site, and gives neither the number of dynamic tests nor per-site means.  Allsop, Perl,
  Warner 1991 (35th Stapp, temporo-parietal, 31 heads, flat rigid impactors): 5.0 kN with a
  5 cm2 plate, 12.5 kN with a 52 cm2 plate.  Hodgson et al. 1970 (SAE 700909, frontal, rigid
  cylinders): 3.1-7.3 kN.  No fracture *probability* is given: without the number of dynamic
  specimens the SE cannot be turned into a spread, 12 specimens at 5 sites with two loading
  rates do not make one distribution, and a normal fitted to the dynamic mean would put the
  4.5-kN fractures at essentially zero probability.  fallsweep reports the ratio to the
  dynamic mean and whether the force is past the lowest / highest observed fracture force
  (I5).
* Hip fracture: femoral strength in the sideways-fall configuration, 3951 +- 1659 N (right
  femur; left 3900 +- 1652 N; CV 42 %, test precision error about 15 %), 54-55 femur pairs of
  donors aged 79.0 +- 10.6 y: J Bone Miner Res 2004, doi:10.1359/JBMR.0301247 (authors not
  shown on the retrieved page; believed to be Eckstein et al.).  Factor of risk phi = fall
  force / femoral strength (definition as in Dufour et al. 2011, Osteoporos Int 23:513; Bouxsein
  values not found).  Reference values: 3100 N average elderly fracture threshold (van Schoor
  et al., VUmc, hip-protector comparison); < 3000 N "low femoral strength" (QCT-FE study, UC
  Berkeley, "Age-dependence of femoral strength in white women and men", where strength falls
  over adulthood by 55 % in women and 39 % in men).  P(fracture) = P(strength <= force) with
  the strength normal (3951, 1659) N truncated at 0 N (the untruncated normal gives 0.9 % to a
  zero force).  It is the risk for an *elderly* femur: a younger subject's femur is stronger,
  so it overstates a young subject's risk (I6).
  The force compared is the largest peak floor force of the pelvis (lower_torso) and the two
  upper legs: the model has no trochanter, and this force also counts impacts on the buttocks
  (backward falls), the thigh or the knee end of the thigh ellipsoid, for which the
  side-impact strength is not the relevant one.  The pelvis and thighs meet the floor through
  a soft-tissue layer fitted to hip-impact data (docs/decisions.md C8: the consensus impact of
  Robinovitch et al. 2009 gives 3.7 kN on it), so the hip forces are of the human order (a few
  kN from standing; 4.0 +- 1.7 kN on concrete, Lim & Choi 2020); before C8 the head's rigid law
  gave every segment 22-53 kN hip peaks.  How a passive body lands is the remaining doubt: a
  sideways fall of the model lands on the shoulder and arm before the hip (issue 16), so its
  hip force is low against the published one.

Model caveats that apply to all of them (I7): the curves are Hybrid III (HIC, BrIC) or
cadaver (fracture force) data applied to a rigid 15-ellipsoid multibody model; the head
forces and accelerations are converged in the time step (adaptive steps, docs/decisions.md
T1-T9: head peaks within 0.65 % of the limit, HIC15 within 2.7 %; the earlier fixed 0.5 ms
step read them up to 26 % low, issue 15); the floor is rigid (Hertz penalty law, C2; the trunk
and limbs through a soft-tissue layer, C8); head acceleration is not CFC-1000 filtered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import ndtr

from fallsweep.physics.status import FLAGGED_STATUS

# --- coefficients (each cites its source; see the module docstring for the doubts) -------------

#: NHTSA lognormal head-injury curves, {AIS level: (mu, sigma)} of ln(HIC15).
#: AIS3+: 73 FR 40016 (NCAP, 2008) App. C Eq. 1.  AIS2+, AIS4+: NHTSA 1999 (Eppinger et al.) /
#: Kuppa 2004 as quoted in pAIS.m (D. Paez 2020) - one copy.
NHTSA_HIC_LOGNORMAL: dict[int, tuple[float, float]] = {
    2: (6.96352, 0.84664),
    3: (7.45231, 0.73998),
    4: (7.65605, 0.60580),
}

#: Prasad & Mertz (1985) logistic curves, {AIS level: (alpha, beta)}:
#: P = 1 / (1 + exp(alpha + 200 / HIC - beta HIC)).  Public code (pAIS.m, "Prasad and Mertz");
#: the paper's text not retrieved.  Levels 5, 6 cross level 4 above HIC ~ 3700 / 3250.
PRASAD_MERTZ_HIC: dict[int, tuple[float, float]] = {
    1: (1.54, 0.00650),
    2: (2.49, 0.00483),
    3: (3.39, 0.00372),
    4: (4.90, 0.00351),
    5: (7.82, 0.00429),
    6: (12.24, 0.00565),
}

#: Takhounts et al. 2013 MPS-based BrIC Weibull scale, {AIS level: s}, P = 1 - exp(-(BrIC/s)^k).
#: AIS1+, AIS2+: Takhounts 2013 (Elemance knowledge base).  AIS3+, AIS4+: one copy citing NHTSA
#: "Injury Criteria for the THOR 50th Male ATD".  (AIS5+ 1.252 unverified, not used.)
BRIC_MPS_WEIBULL_SCALE: dict[int, float] = {1: 0.120, 2: 0.602, 3: 0.987, 4: 1.204}
#: Weibull shape of the MPS-based BrIC curves (Takhounts 2013; same sources as the scales).
BRIC_MPS_WEIBULL_SHAPE = 2.84

#: Yoganandan et al. 1995 (J Neurotrauma 12(4)), 12 unembalmed cadaver heads: failure loads
#: ranged 4.5-14.1 kN; dynamic (7.1-8.0 m/s) mean 11.9 kN (SE 0.9), quasistatic 6.4 kN (SE 1.1).
SKULL_FRACTURE_MIN_N = 4500.0
SKULL_FRACTURE_MAX_N = 14100.0
SKULL_FRACTURE_DYNAMIC_MEAN_N = 11900.0
SKULL_FRACTURE_QUASISTATIC_MEAN_N = 6400.0
#: Allsop, Perl, Warner 1991 (35th Stapp, pp. 269-278), temporo-parietal, flat rigid plates:
#: 5.0 kN (5 cm2 plate) and 12.5 kN (52 cm2 plate).
SKULL_FRACTURE_ALLSOP_SMALL_N = 5000.0
SKULL_FRACTURE_ALLSOP_LARGE_N = 12500.0

#: Femoral strength in the sideways-fall configuration (J Bone Miner Res 2004,
#: doi:10.1359/JBMR.0301247, believed Eckstein et al.; donors 79.0 +- 10.6 y): 3951 +- 1659 N
#: (right femur; left 3900 +- 1652 N).
FEMUR_SIDE_IMPACT_STRENGTH_MEAN_N = 3951.0
FEMUR_SIDE_IMPACT_STRENGTH_SD_N = 1659.0
#: Average elderly hip-fracture threshold used by van Schoor et al. (VUmc, hard vs soft hip
#: protectors).
HIP_FRACTURE_THRESHOLD_N = 3100.0
#: "Low femoral strength" (< 3000 N), QCT-FE study of 362 women and 317 men (UC Berkeley,
#: "Age-dependence of femoral strength in white women and men").
FEMUR_LOW_STRENGTH_N = 3000.0
#: the segments whose peak floor force is compared with the femoral strength
HIP_SEGMENTS = ("lower_torso", "r_upper_leg", "l_upper_leg")

#: FMVSS 208 (49 CFR 571.208) head-injury limits.
FMVSS208_HIC15_LIMIT = 700.0
FMVSS208_HIC36_LIMIT = 1000.0

HEAD_LEVELS = (2, 3, 4)
BRIC_LEVELS = (1, 2, 3, 4)

RISK_COLUMNS: tuple[str, ...] = (
    *(f"risk.head.ais{n}_hic15" for n in HEAD_LEVELS),
    *(f"risk.head.ais{n}_hic36_pm" for n in HEAD_LEVELS),
    *(f"risk.brain.ais{n}_bric" for n in BRIC_LEVELS),
    "risk.skull_fracture.force_ratio",
    "risk.skull_fracture.over_lowest",
    "risk.skull_fracture.over_highest",
    "risk.hip_fracture.force_N",
    "risk.hip_fracture.factor_of_risk",
    "risk.hip_fracture.p_elderly",
)

CAVEATS: tuple[str, ...] = (
    "Caveats: Hybrid III (HIC, BrIC) and cadaver (fracture force) criteria applied to a rigid "
    "15-ellipsoid multibody model; rigid floor (Hertz penalty law); head forces and "
    "accelerations converged in the time step (adaptive steps, head peaks within 0.65 %; issue 15); "
    "trunk and limbs on a soft-tissue layer fitted to hip-impact data (C8), "
    "the body passive (no protective response, issue 16); no CFC "
    "filtering.",
)


# --- curves ---------------------------------------------------------------------------------

def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _level(level, table, what) -> int:
    if level not in table:
        raise ValueError(f"{what}: AIS level {level!r} not available (one of {sorted(table)})")
    return int(level)


def p_ais_hic_nhtsa(hic, level: int):
    """P(AIS >= level) of the head from HIC15 (NHTSA lognormal, levels 2-4; coefficients in
    NHTSA_HIC_LOGNORMAL).  HIC 0 -> 0; negative or NaN HIC -> NaN."""
    mu, sigma = NHTSA_HIC_LOGNORMAL[_level(level, NHTSA_HIC_LOGNORMAL, "p_ais_hic_nhtsa")]
    h = _arr(hic)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = ndtr((np.log(h) - mu) / sigma)
    return np.where(h >= 0, p, np.nan)


def p_ais_hic_prasad_mertz(hic, level: int):
    """P(AIS >= level) of the head from HIC (Prasad & Mertz 1985 logistic, levels 1-6;
    coefficients in PRASAD_MERTZ_HIC; fallsweep feeds HIC36).  HIC 0 -> 0; negative or NaN
    HIC -> NaN."""
    alpha, beta = PRASAD_MERTZ_HIC[_level(level, PRASAD_MERTZ_HIC, "p_ais_hic_prasad_mertz")]
    h = _arr(hic)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z = alpha + 200.0 / h - beta * h
        p = 1.0 / (1.0 + np.exp(z))
    return np.where(h > 0, p, np.where(h == 0, 0.0, np.nan))


def p_ais_bric(bric, level: int):
    """P(AIS >= level) of the brain from BrIC (Takhounts 2013 MPS-based Weibull, levels 1-4;
    BRIC_MPS_WEIBULL_SCALE, BRIC_MPS_WEIBULL_SHAPE).  Negative or NaN BrIC -> NaN."""
    s = BRIC_MPS_WEIBULL_SCALE[_level(level, BRIC_MPS_WEIBULL_SCALE, "p_ais_bric")]
    b = _arr(bric)
    with np.errstate(invalid="ignore"):
        p = -np.expm1(-(np.maximum(b, 0.0) / s) ** BRIC_MPS_WEIBULL_SHAPE)
    return np.where(b >= 0, p, np.nan)


def p_hip_fracture(force_N, mean_N: float = FEMUR_SIDE_IMPACT_STRENGTH_MEAN_N,
                   sd_N: float = FEMUR_SIDE_IMPACT_STRENGTH_SD_N):
    """P(femoral strength <= force): strength normal (mean_N, sd_N) truncated at 0 N (default
    3951 +- 1659 N, side-impact tests of elderly femurs, J Bone Miner Res 2004).  Force 0 -> 0;
    negative or NaN force -> NaN."""
    f = _arr(force_N)
    p0 = ndtr(-mean_N / sd_N)
    p = (ndtr((f - mean_N) / sd_N) - p0) / (1.0 - p0)
    return np.where(f >= 0, np.clip(p, 0.0, 1.0), np.nan)


def _ordered(ps: list[np.ndarray]) -> list[np.ndarray]:
    """Running minimum over increasing AIS levels (NaN stays NaN): cumulative risks ordered."""
    out = [ps[0]]
    for p in ps[1:]:
        out.append(np.where(np.isnan(p) | np.isnan(out[-1]), np.nan, np.minimum(p, out[-1])))
    return out


def _indicator(x: np.ndarray, at: float) -> np.ndarray:
    return np.where(np.isnan(x), np.nan, (x >= at).astype(np.float64))


# --- table columns --------------------------------------------------------------------------

def _column(table, name: str, n: int) -> np.ndarray:
    if name in table:
        return np.asarray(table[name], dtype=np.float64).reshape(-1)
    return np.full(n, np.nan)


def _length(table) -> int:
    if isinstance(table, pd.DataFrame):
        return len(table)
    for v in table.values():
        return len(np.asarray(v).reshape(-1))
    return 0


def hip_force_N(table) -> np.ndarray:
    """The force compared with the femoral strength: per row the largest of
    ``impact.<lower_torso|r_upper_leg|l_upper_leg>.peak_force_N`` (NaN only if all are NaN
    or missing)."""
    n = _length(table)
    f = np.stack([_column(table, f"impact.{s}.peak_force_N", n) for s in HIP_SEGMENTS])
    allnan = np.all(np.isnan(f), axis=0)
    return np.where(allnan, np.nan, np.max(np.where(np.isnan(f), -np.inf, f), axis=0))


def risk_columns(table) -> dict[str, np.ndarray]:
    """The ``risk.*`` columns (RISK_COLUMNS, in order) of a results table: a DataFrame or a
    {column: array} mapping with the raw ``injury.*`` / ``impact.*`` columns.  Element-wise,
    deterministic; NaN where the input is NaN or missing."""
    n = _length(table)
    hic15 = _column(table, "injury.hic15", n)
    hic36 = _column(table, "injury.hic36", n)
    bric = _column(table, "injury.bric", n)
    head_f = _column(table, "injury.head.peak_force_N", n)
    out: dict[str, np.ndarray] = {}
    for lv, p in zip(HEAD_LEVELS, _ordered([p_ais_hic_nhtsa(hic15, lv) for lv in HEAD_LEVELS])):
        out[f"risk.head.ais{lv}_hic15"] = p
    for lv, p in zip(HEAD_LEVELS, _ordered([p_ais_hic_prasad_mertz(hic36, lv)
                                            for lv in HEAD_LEVELS])):
        out[f"risk.head.ais{lv}_hic36_pm"] = p
    for lv in BRIC_LEVELS:
        out[f"risk.brain.ais{lv}_bric"] = p_ais_bric(bric, lv)
    head_f = np.where(head_f >= 0, head_f, np.nan)
    out["risk.skull_fracture.force_ratio"] = head_f / SKULL_FRACTURE_DYNAMIC_MEAN_N
    out["risk.skull_fracture.over_lowest"] = _indicator(head_f, SKULL_FRACTURE_MIN_N)
    out["risk.skull_fracture.over_highest"] = _indicator(head_f, SKULL_FRACTURE_MAX_N)
    hip = hip_force_N(table)
    hip = np.where(hip >= 0, hip, np.nan)
    out["risk.hip_fracture.force_N"] = hip
    out["risk.hip_fracture.factor_of_risk"] = hip / FEMUR_SIDE_IMPACT_STRENGTH_MEAN_N
    out["risk.hip_fracture.p_elderly"] = p_hip_fracture(hip)
    assert tuple(out) == RISK_COLUMNS
    return out


def risk_frame(table) -> pd.DataFrame:
    """risk_columns as a DataFrame (the table's index where it is a DataFrame)."""
    index = table.index if isinstance(table, pd.DataFrame) else None
    return pd.DataFrame(risk_columns(table), index=index)


# --- thresholds and reference lines ---------------------------------------------------------

@dataclass(frozen=True)
class Threshold:
    """One published reference value: ``column`` is the results column it applies to,
    ``value`` in ``unit`` (the column's unit), ``label`` a short plot label, ``source`` the
    citation, ``note`` its doubts / scope."""

    key: str
    column: str
    value: float
    unit: str
    label: str
    source: str
    note: str = ""


THRESHOLDS: tuple[Threshold, ...] = (
    Threshold("hic15_fmvss208", "injury.hic15", FMVSS208_HIC15_LIMIT, "-", "FMVSS 208 HIC15 700",
              "FMVSS 208, 49 CFR 571.208 (advanced air bag rule, Docket NHTSA 00-7013)",
              "a crash-test dummy limit, not an injury threshold"),
    Threshold("hic36_fmvss208", "injury.hic36", FMVSS208_HIC36_LIMIT, "-", "FMVSS 208 HIC36 1000",
              "FMVSS 208, 49 CFR 571.208", "a crash-test dummy limit"),
    Threshold("skull_min", "injury.head.peak_force_N", SKULL_FRACTURE_MIN_N, "N",
              "skull fracture, lowest 4.5 kN",
              "Yoganandan et al. 1995, J Neurotrauma 12(4)",
              "lowest failure load of 12 cadaver heads (quasistatic and dynamic, 5 sites)"),
    Threshold("skull_allsop_small", "injury.head.peak_force_N", SKULL_FRACTURE_ALLSOP_SMALL_N,
              "N", "skull fracture 5.0 kN (5 cm2 plate)",
              "Allsop, Perl, Warner 1991, 35th Stapp Car Crash Conf. pp. 269-278",
              "temporo-parietal, small flat rigid plate"),
    Threshold("skull_dynamic_mean", "injury.head.peak_force_N", SKULL_FRACTURE_DYNAMIC_MEAN_N,
              "N", "skull fracture, dynamic mean 11.9 kN",
              "Yoganandan et al. 1995, J Neurotrauma 12(4)",
              "mean (SE 0.9 kN) of the impacts at 7.1-8.0 m/s; n of the dynamic group not known"),
    Threshold("skull_allsop_large", "injury.head.peak_force_N", SKULL_FRACTURE_ALLSOP_LARGE_N,
              "N", "skull fracture 12.5 kN (52 cm2 plate)",
              "Allsop, Perl, Warner 1991, 35th Stapp Car Crash Conf. pp. 269-278",
              "temporo-parietal, large flat rigid plate"),
    Threshold("skull_max", "injury.head.peak_force_N", SKULL_FRACTURE_MAX_N, "N",
              "skull fracture, highest 14.1 kN",
              "Yoganandan et al. 1995, J Neurotrauma 12(4)",
              "highest failure load of the 12 heads"),
    Threshold("femur_low", "risk.hip_fracture.force_N", FEMUR_LOW_STRENGTH_N, "N",
              "low femoral strength 3.0 kN",
              "QCT-FE study, 362 women / 317 men (UC Berkeley, 'Age-dependence of femoral "
              "strength in white women and men')", "definition of 'low strength' (< 3000 N)"),
    Threshold("hip_threshold", "risk.hip_fracture.force_N", HIP_FRACTURE_THRESHOLD_N, "N",
              "hip fracture threshold 3.1 kN (elderly)",
              "van Schoor et al. (VUmc), hard vs soft hip protectors",
              "average elderly fracture threshold"),
    Threshold("femur_mean", "risk.hip_fracture.force_N", FEMUR_SIDE_IMPACT_STRENGTH_MEAN_N, "N",
              "femoral strength 3.95 kN (mean, elderly)",
              "J Bone Miner Res 2004, doi:10.1359/JBMR.0301247 (believed Eckstein et al.)",
              "side-impact configuration, donors 79.0 +- 10.6 y, SD 1659 N; the model's hip "
              "contact is a soft-tissue law fitted to hip-impact data (decision C8)"),
)

REFERENCE_LINES: dict[str, tuple[Threshold, ...]] = {}
for _t in THRESHOLDS:
    REFERENCE_LINES[_t.column] = REFERENCE_LINES.get(_t.column, ()) + (_t,)
del _t


def reference_lines(column: str) -> tuple[Threshold, ...]:
    """Reference values to draw on a plot of ``column`` (empty if none): REFERENCE_LINES, plus
    the skull lines for ``impact.head.peak_force_N`` and the hip lines for the peak forces of
    the HIP_SEGMENTS."""
    if column == "impact.head.peak_force_N":
        column = "injury.head.peak_force_N"
    elif column in {f"impact.{s}.peak_force_N" for s in HIP_SEGMENTS}:
        column = "risk.hip_fracture.force_N"
    return REFERENCE_LINES.get(column, ())


def thresholds_frame() -> pd.DataFrame:
    """THRESHOLDS as a table (one row per reference value)."""
    return pd.DataFrame([t.__dict__ for t in THRESHOLDS])


# --- text -----------------------------------------------------------------------------------

def _pct(p: float) -> str:
    if not np.isfinite(p):
        return "n/a"
    q = 100.0 * p
    if q >= 99.5 and p < 1.0:
        return "> 99 %"
    if 0.0 < q < 0.5:
        return "< 1 %" if q >= 0.05 else "< 0.1 %"
    return f"{q:.0f} %"


def _get(row, key) -> float:
    try:
        v = row[key]
    except (KeyError, IndexError):
        return np.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return np.nan


def row_risks(row) -> dict[str, float]:
    """The ``risk.*`` values of one table row (pd.Series or {column: value}) as floats: the
    row's own columns, or computed from its raw columns where it has none (an older table)."""
    keys = list(row.index if isinstance(row, pd.Series) else row.keys())
    if all(c in keys for c in RISK_COLUMNS):
        return {c: _get(row, c) for c in RISK_COLUMNS}
    one = {k: np.asarray([_get(row, k)]) for k in keys
           if isinstance(k, str) and k.startswith(("injury.", "impact."))}
    one = one or {"injury.hic15": np.asarray([np.nan])}          # one row, all inputs missing
    return {k: float(v[0]) for k, v in risk_columns(one).items()}


def _levels(raw: dict, column: str, levels) -> str:
    """'P(AIS2+) 31 %, P(AIS3+) 11 %, ...' from the risk columns ``column`` (with ``{n}``)."""
    return ", ".join(f"P(AIS{n}+) {_pct(_get(raw, column.format(n=n)))}" for n in levels)


def interpret(row) -> list[str]:
    """Human-readable injury-risk lines for one fall: a row of a results table (pd.Series or
    {column: value}).  Uses the row's ``risk.*`` columns, computed from its raw columns where
    they are missing (an older table).  The last line is CAVEATS."""
    raw = {k: row[k] for k in (row.index if isinstance(row, pd.Series) else row.keys())}
    raw.update(row_risks(row))
    lines: list[str] = []
    status = raw.get("status")
    if isinstance(status, str) and status in FLAGGED_STATUS:
        lines.append(f"status {status}: the fall is flagged (diverged, penetrated or not yet "
                     "landed), the numbers below are not a result")
    hic15, hic36, bric = (_get(raw, "injury.hic15"), _get(raw, "injury.hic36"),
                          _get(raw, "injury.bric"))
    if np.isfinite(hic15):
        lim = "at or above" if hic15 >= FMVSS208_HIC15_LIMIT else "below"
        lines.append(f"HIC15 {hic15:.0f}: {_levels(raw, 'risk.head.ais{n}_hic15', HEAD_LEVELS)} "
                     f"(NHTSA lognormal curves: AIS3+ 2008 NCAP, 73 FR 40016; AIS2+/AIS4+ NHTSA "
                     f"1999); {lim} the FMVSS 208 limit 700")
    if np.isfinite(hic36):
        lim = "at or above" if hic36 >= FMVSS208_HIC36_LIMIT else "below"
        lines.append(f"HIC36 {hic36:.0f}: {_levels(raw, 'risk.head.ais{n}_hic36_pm', HEAD_LEVELS)} "
                     f"(Prasad & Mertz 1985 logistic curves); {lim} the FMVSS 208 limit 1000")
    if np.isfinite(bric):
        lines.append(f"BrIC {bric:.2f}: brain {_levels(raw, 'risk.brain.ais{n}_bric', BRIC_LEVELS)} "
                     "(Takhounts et al. 2013 MPS-based Weibull; AIS3+/AIS4+ from NHTSA THOR "
                     "criteria, unconfirmed)")
    head_f = _get(raw, "injury.head.peak_force_N")
    if np.isfinite(head_f):
        if head_f < SKULL_FRACTURE_MIN_N:
            where = "below the lowest skull fracture force 4.5 kN"
        elif head_f < SKULL_FRACTURE_MAX_N:
            where = "within the skull fracture forces 4.5-14.1 kN"
        else:
            where = "above the highest skull fracture force 14.1 kN"
        lines.append(f"head peak contact force {head_f / 1e3:.1f} kN: {where} of cadaver heads "
                     f"(Yoganandan et al. 1995), {head_f / SKULL_FRACTURE_DYNAMIC_MEAN_N:.2f} x "
                     "their dynamic mean 11.9 kN (no fracture probability: see I5)")
    hip_f = _get(raw, "risk.hip_fracture.force_N")
    if np.isfinite(hip_f):
        segs = {s: _get(raw, f"impact.{s}.peak_force_N") for s in HIP_SEGMENTS}
        seg = max(segs, key=lambda s: segs[s] if np.isfinite(segs[s]) else -np.inf)
        over = "at or above" if hip_f >= HIP_FRACTURE_THRESHOLD_N else "below"
        lines.append(f"hip peak force {hip_f / 1e3:.1f} kN ({seg}): factor of risk "
                     f"{_get(raw, 'risk.hip_fracture.factor_of_risk'):.2f} against the femoral "
                     f"side-impact strength 3951 +- 1659 N of elderly donors (JBMR 2004), "
                     f"P(fracture) {_pct(_get(raw, 'risk.hip_fracture.p_elderly'))} for an "
                     f"elderly femur; {over} the 3.1 kN elderly threshold; the hip contact "
                     "is a soft-tissue law fitted to hip-impact data (decision C8)")
    lines.extend(CAVEATS)
    return lines
