"""Plots on synthetic tables (no simulation): one palette in every plot whatever subset of
labels / modes / statuses it shows, flagged falls in the ground plan's legend with their
counts, no invented fall direction, the injury reference values of fallsweep.injury on the
distributions."""

from types import SimpleNamespace

import matplotlib
import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from fallsweep import injury
from fallsweep.viz import plots
from fallsweep.body.segments import TREE_ORDER
from fallsweep.physics.reductions import STATUS
from fallsweep.posture import LABELS

matplotlib.use("Agg")


def table(labels, statuses=("ok",), modes=None, n=40, seed=0):
    """A results table with the columns the plots read (random values)."""
    rng = np.random.default_rng(seed)
    d = {"status": np.resize(np.asarray(statuses, dtype=object), n),
         "final.label": np.resize(np.asarray(labels, dtype=object), n),
         "impact.first_segment": rng.choice(["head", "r_lower_arm"], n),
         "landing.pelvis.distance_m": rng.normal(1.2, 0.3, n),
         "injury.head.peak_force_N": rng.lognormal(np.log(8000), 0.6, n),
         "injury.hic15": rng.lognormal(np.log(600), 0.8, n),
         "param.vx_mps": rng.uniform(0.5, 1.5, n)}
    for k, seg in enumerate(TREE_ORDER):
        d[f"final.{seg}.x_m"] = rng.normal(1.5 + 0.05 * k, 0.3, n)
        d[f"final.{seg}.y_m"] = rng.normal(0.0, 0.3, n)
        d[f"final.{seg}.z_m"] = rng.uniform(0.05, 0.3, n)
    if modes is not None:
        d["param.mode"] = np.resize(np.asarray(modes, dtype=object), n)
    return pd.DataFrame(d)


def legend_colors(ax) -> dict:
    """{legend label: RGBA} of an axes' legend entries (scatter, bars, lines)."""
    out = {}
    handles, labels = ax.get_legend_handles_labels()
    for h, lab in zip(handles, labels):
        if hasattr(h, "patches"):                       # BarContainer of a histogram
            c = h.patches[0].get_facecolor()
        elif hasattr(h, "get_facecolor") and not isinstance(h, plt.Line2D):
            c = np.atleast_2d(h.get_facecolor())[0]
        else:
            c = h.get_color()
        out[lab] = tuple(mcolors.to_rgba(c)[:3])
    return out


def color_of_entry(colors: dict, category: str):
    """The colour of the legend entry that names ``category`` ('prone (12)', '#1 prone D=..')."""
    hits = [c for lab, c in colors.items() if category in lab.replace("(", " ").split()]
    assert hits, (category, list(colors))
    return hits[0]


def test_palette_names_every_label_mode_and_status_with_distinct_colours():
    assert plots.STATUSES == STATUS
    named = [*LABELS, *plots.MODES, *STATUS]
    assert all(k in plots.PALETTE for k in named)
    assert len({plots.PALETTE[k].lower() for k in named}) == len(named)
    # a category the palette does not name still gets one colour, the same every time
    assert plots.color_of("stumble") == plots.color_of("stumble")
    assert plots.color_of(float("nan")) == plots.color_of(None)


def test_a_label_has_the_same_colour_in_every_plot_whatever_the_subset():
    rgb = lambda k: mcolors.to_rgb(plots.color_of(k))
    # ground plan with {supine, prone}; distributions with {prone, sitting}: different subsets
    # in a different order would shift a colour cycle
    gp = plots.ground_plan(table(["supine", "prone"]))
    dist = plots.distributions(table(["sitting", "prone"], seed=1))
    ov = plots.posture_overlay(table(["left_side", "prone", "sitting"], seed=2), k=3)
    c_gp, c_d, c_ov = (legend_colors(f.axes[0]) for f in (gp, dist, ov))
    for cols, labels in ((c_gp, ("supine", "prone")), (c_d, ("sitting", "prone")),
                         (c_ov, ("left_side", "prone", "sitting"))):
        for lab in labels:
            assert color_of_entry(cols, lab) == pytest.approx(rgb(lab)), lab
    assert color_of_entry(c_gp, "prone") == color_of_entry(c_d, "prone") \
        == color_of_entry(c_ov, "prone")
    # fall modes: the ground plan colours by mode when it varies, the posterior by its levels
    gp2 = plots.ground_plan(table(["prone"], modes=["push", "walk_off"]))
    assert color_of_entry(legend_colors(gp2.axes[0]), "push") == pytest.approx(rgb("push"))
    plt.close("all")


def test_posterior_marginals_use_the_palette_for_modes():
    rng = np.random.default_rng(3)
    n = 60
    allp = pd.DataFrame({"param.mode": rng.choice(["jump", "push", "walk_off"], n),
                         "param.push_force_N": rng.uniform(0, 500, n)})
    post = allp.iloc[:30].assign(**{"search.weight": rng.uniform(0.1, 1.0, 30)})
    res = SimpleNamespace(posterior=post, all=allp, intervals=pd.DataFrame(
        {"parameter": ["push_force_N"], "given_mode": ["any"], "q05": [50.0], "q95": [450.0]}))
    fig = plots.posterior_marginals(res)
    ax_mode = next(ax for ax in fig.axes if ax.get_xlabel() == "mode")
    bars = {t.get_text(): p.get_facecolor()[:3]
            for t, p in zip(ax_mode.get_xticklabels(), ax_mode.patches)}
    assert set(bars) == set(allp["param.mode"].iloc[:30])
    for level, c in bars.items():
        assert c == pytest.approx(mcolors.to_rgb(plots.color_of(level)))
    ax_f = next(ax for ax in fig.axes if ax.get_xlabel() == "push_force_N")
    cols = legend_colors(ax_f)                        # stacked by mode, mode colours
    assert cols["push"] == pytest.approx(mcolors.to_rgb(plots.color_of("push")))
    plt.close("all")


def test_flagged_falls_have_a_legend_entry_with_their_count():
    df = table(["prone", "supine"], statuses=["ok", "ok", "not_at_rest", "ok", "unstable",
                                              "ok", "penetration", "not_at_rest"], n=40)
    counts = df["status"].value_counts()
    texts = [t.get_text() for t in plots.ground_plan(df).axes[0].get_legend().get_texts()]
    for st in ("not_at_rest", "unstable", "penetration"):
        hits = [t for t in texts if t.startswith(f"{st} ({counts[st]})")]
        assert hits, (st, texts)
    # the category counts are of the plotted (not unstable / penetrating) falls
    shown = df[~df["status"].isin(["unstable", "penetration"])]
    for lab in ("prone", "supine"):
        assert f"{lab} ({(shown['final.label'] == lab).sum()})" in texts
    clean = [t.get_text() for t in
             plots.ground_plan(table(["prone"])).axes[0].get_legend().get_texts()]
    assert not any(t.startswith(("not_at_rest", "unstable", "penetration")) for t in clean)
    # the distributions' title counts them too
    title = plots.distributions(df)._suptitle.get_text()
    assert f"{counts['not_at_rest']} not_at_rest" in title and f"{counts['unstable']} unstable" \
        in title
    plt.close("all")


def test_ground_plan_states_directions_only_from_the_parameters():
    df = table(["prone"])
    rng = np.random.default_rng(4)
    df["param.push_force_N"] = 300.0
    df["param.push_azimuth_deg"] = rng.uniform(90, 270, len(df))    # pushes toward -x
    ax = plots.ground_plan(df, edge_x_m=0.3).axes[0]
    text = " ".join([ax.get_xlabel(), ax.get_ylabel(), ax.get_title()]
                    + [t.get_text() for t in ax.get_legend().get_texts()])
    assert "toward +x" not in text
    lo, hi = df["param.push_azimuth_deg"].min(), df["param.push_azimuth_deg"].max()
    assert f"push azimuth {lo:.0f}..{hi:.0f} deg" in ax.get_title()
    assert "platform edge, x = 0.30 m" in text
    assert ax.get_xlabel() == "x (m)"
    # without push the caption says nothing about pushes
    assert "push" not in plots.ground_plan(table(["prone"])).axes[0].get_title()
    plt.close("all")


def test_distributions_draw_the_injury_reference_values():
    fig = plots.distributions(table(["prone", "supine"]))
    ax_f = next(ax for ax in fig.axes if "head peak" in ax.get_xlabel())
    ax_h = next(ax for ax in fig.axes if ax.get_xlabel() == "HIC15")
    xs = lambda ax: {round(float(ln.get_xdata()[0]), 6) for ln in ax.lines}
    hic = injury.reference_lines("injury.hic15")
    assert hic and {round(t.value, 6) for t in hic} <= xs(ax_h)
    force = {t.key: t.value for t in injury.reference_lines("injury.head.peak_force_N")}
    assert force
    lines = {k: v for k, v in force.items() if k not in ("skull_min", "skull_max")}
    assert {round(v * 1e-3, 6) for v in lines.values()} <= xs(ax_f)
    # the range of the fracture forces as a band (lowest-highest)
    bands = [p for p in ax_f.patches if "range" in str(p.get_label())]
    assert len(bands) == 1
    x0, x1 = bands[0].get_x(), bands[0].get_x() + bands[0].get_width()
    assert (x0, x1) == pytest.approx((force["skull_min"] * 1e-3, force["skull_max"] * 1e-3))
    labels = ax_h.get_legend_handles_labels()[1]
    assert any(t.label == lab for t in hic for lab in labels)
    # reference lines are not data: an empty table still makes an empty figure
    assert not plots.figure_has_data(plots.distributions(table(["prone"]).iloc[:0]))
    plt.close("all")
