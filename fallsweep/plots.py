"""Plots of sweeps, inverse searches and replayed falls (matplotlib, headless).

* ``distributions(df)``: landing distance, head peak force and HIC15 over a sweep;
* ``ground_plan(df)``: final positions on the ground plan (top view), coloured by fall mode
  (``param.mode`` when the table has one, else the final posture label), with the platform
  edge;
* ``posture_overlay(candidates, observation)``: the observed landmark positions over the final
  postures (segment CoMs joined along the body tree) of the best candidates, top and side view;
* ``posterior_marginals(result)``: the ABC posterior's weighted marginals of the swept
  parameters, with the 5-95 % credible intervals (and the truth, when known);
* ``contact_forces(replay)``: environment contact force of every segment over a replayed fall.

Every function returns a matplotlib Figure; ``save_figure`` writes it as PNG atomically and
``figure_has_data`` says whether any axes of a figure hold plotted data (what the notebook
tests check, together with the pixels of the PNGs).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402  (headless: matplotlib falls back to Agg itself)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from fallsweep.body.segments import PARENT, TREE_ORDER  # noqa: E402

FLAGGED = ("unstable", "penetration")


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG at ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def figure_has_data(fig) -> bool:
    """True when some axes of ``fig`` hold data: a line with points, a non-empty collection,
    an image, or bars."""
    for ax in fig.axes:
        if ax.images or any(len(ln.get_xdata()) for ln in ax.lines):
            return True
        if any(len(c.get_offsets()) for c in ax.collections):
            return True
        if any(p.get_height() > 0 for p in ax.patches if hasattr(p, "get_height")):
            return True
    return False


def _usable(df: pd.DataFrame) -> pd.DataFrame:
    return df[~df["status"].isin(FLAGGED)] if "status" in df.columns else df


def distributions(df: pd.DataFrame, bins: int = 30):
    """Histograms of landing distance, head peak force (kN) and HIC15 of the usable falls
    (flagged falls left out, their number in the title)."""
    ok = _usable(df)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    items = [("landing.pelvis.distance_m", "pelvis landing distance (m)", 1.0),
             ("injury.head.peak_force_N", "head peak contact force (kN)", 1e-3),
             ("injury.hic15", "HIC15", 1.0)]
    for ax, (col, label, scale) in zip(axes, items):
        v = ok[col].to_numpy(float) * scale if col in ok.columns else np.array([])
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=min(bins, max(5, v.size // 2)), color="#4C72B0", alpha=0.85)
            ax.axvline(np.median(v), color="k", lw=1, ls="--", label=f"median {np.median(v):.3g}")
            ax.legend(fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("falls")
    fig.suptitle(f"{len(ok)} falls ({len(df) - len(ok)} flagged, not shown)", fontsize=10)
    fig.tight_layout()
    return fig


def _mode_column(df: pd.DataFrame) -> str:
    """The first of fall mode, posture label, first-impact segment that tells falls apart."""
    for c in ("param.mode", "final.label", "impact.first_segment"):
        if c in df.columns and df[c].nunique() > 1:
            return c
    return "final.label" if "final.label" in df.columns else "status"


def ground_plan(df: pd.DataFrame, color_by: str | None = None, edge_x_m: float | None = None,
                segment: str = "lower_torso"):
    """Top view of the final positions (pelvis CoM by default, the head as a small mark),
    coloured by ``color_by`` (default: fall mode, else final posture label, else the segment
    that hit first, whichever first varies)."""
    ok = _usable(df)
    col = color_by or _mode_column(ok)
    fig, ax = plt.subplots(figsize=(6.5, 5.2))
    cats = sorted(ok[col].astype(str).unique())
    cmap = plt.get_cmap("tab10")
    for i, c in enumerate(cats):
        sel = ok[ok[col].astype(str) == c]
        ax.scatter(sel[f"final.{segment}.x_m"], sel[f"final.{segment}.y_m"], s=18,
                   color=cmap(i % 10), label=f"{c} ({len(sel)})", alpha=0.8)
        ax.scatter(sel["final.head.x_m"], sel["final.head.y_m"], s=5, color=cmap(i % 10),
                   alpha=0.4, marker="x")
    if edge_x_m is None and "param.platform_edge_x_m" in ok.columns:
        edge_x_m = float(ok["param.platform_edge_x_m"].median())
    if edge_x_m is not None:
        ax.axvline(edge_x_m, color="0.3", lw=1.5, ls="-", label="platform edge")
    ax.plot([0], [0], marker="*", ms=12, color="k", ls="none", label="start")
    ax.set_xlabel("x (m), falls toward +x")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title=col, title_fontsize=8, loc="best")
    ax.set_title(f"final {segment} positions (dots) and head (x), top view", fontsize=10)
    fig.tight_layout()
    return fig


_BONES = [(seg, PARENT[seg][0]) for seg in TREE_ORDER if PARENT[seg][0] is not None]


def _skeleton(ax, row, i, j, label=None, **kw):
    for n, (a, b) in enumerate(_BONES):
        ax.plot([row[f"final.{a}.{i}_m"], row[f"final.{b}.{i}_m"]],
                [row[f"final.{a}.{j}_m"], row[f"final.{b}.{j}_m"]],
                label=label if n == 0 else None, **kw)


def posture_overlay(candidates: pd.DataFrame, observation=None, k: int = 5, segment_labels=True):
    """Final postures (segment CoMs joined along the body tree) of the ``k`` first rows of
    ``candidates`` (e.g. ``InverseResult.ranked``), top and side view, with the observed
    landmark positions and their 1-sd extent."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    rows = candidates.head(k)
    cmap = plt.get_cmap("viridis")
    for n, (_, r) in enumerate(rows.iterrows()):
        color = cmap(n / max(1, len(rows) - 1) * 0.85)
        rank = r.get("search.rank", n + 1)
        disc = r.get("disc.total", np.nan)
        lab = f"#{int(rank)}" + (f"  D={disc:.3g}" if np.isfinite(disc) else "")
        for ax, (i, j) in zip(axes, (("x", "y"), ("x", "z"))):
            _skeleton(ax, r, i, j, color=color, lw=2.0 if n == 0 else 1.0,
                      alpha=1.0 if n == 0 else 0.6, label=lab if ax is axes[0] else None)
            ax.scatter([r[f"final.{s}.{i}_m"] for s in TREE_ORDER],
                       [r[f"final.{s}.{j}_m"] for s in TREE_ORDER], s=8, color=color)
    if observation is not None:
        for seg, lm in observation.positions.items():
            vals = {a: (v, s) for a, v, s in lm.axes()}
            for ax, (i, j) in zip(axes, (("x", "y"), ("x", "z"))):
                if i in vals and j in vals:
                    (xi, si), (xj, sj) = vals[i], vals[j]
                    ax.errorbar([xi], [xj], xerr=[si], yerr=[sj], color="crimson", marker="o",
                                ms=7, capsize=3, lw=1.5,
                                label=f"observed {seg}" if ax is axes[0] else None)
                    if segment_labels:
                        ax.annotate(seg, (xi, xj), textcoords="offset points", xytext=(5, 5),
                                    color="crimson", fontsize=8)
    for ax, (i, j) in zip(axes, (("x", "y"), ("x", "z"))):
        ax.set_xlabel(f"{i} (m)")
        ax.set_ylabel(f"{j} (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].set_title("top view", fontsize=10)
    axes[1].set_title("side view", fontsize=10)
    axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def posterior_marginals(result, truth: dict | None = None, bins: int = 20):
    """Weighted histograms of the posterior of every swept numeric parameter of an
    InverseResult, with its 5-95 % interval; categorical parameters as bar charts of their
    posterior probabilities."""
    post = result.posterior
    w = post["search.weight"].to_numpy(float) if "search.weight" in post.columns else None
    allp = result.all
    params = [c for c in post.columns if c.startswith("param.") and allp[c].nunique() > 1]
    n = max(1, len(params))
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.2))
    axes = np.atleast_1d(axes)
    iv = getattr(result, "intervals", None)
    for ax, c in zip(axes, params):
        name = c[len("param."):]
        v = post[c]
        if not pd.api.types.is_numeric_dtype(v):
            probs = pd.Series(w if w is not None else np.ones(len(v)), index=v.values)
            probs = probs.groupby(level=0).sum() / probs.sum()
            ax.bar(probs.index.astype(str), probs.values, color="#55A868")
            ax.set_ylim(0, 1)
            ax.set_ylabel("posterior probability")
        else:
            x = v.to_numpy(float)
            ax.hist(x, bins=bins, weights=w, density=True, color="#4C72B0", alpha=0.8)
            prior = allp[c].to_numpy(float)
            ax.hist(prior, bins=bins, density=True, histtype="step", color="0.4",
                    label="all simulated")
            if iv is not None and len(iv):
                row = iv[(iv["parameter"] == name) & (iv["given_mode"] == "any")]
                if len(row):
                    ax.axvspan(float(row["q05"].iloc[0]), float(row["q95"].iloc[0]),
                               color="orange", alpha=0.2, label="5-95 %")
            if truth and name in truth:
                ax.axvline(truth[name], color="crimson", lw=2, label="truth")
            ax.set_ylabel("density")
            ax.legend(fontsize=7)
        ax.set_xlabel(name)
    fig.suptitle("posterior marginals (ABC, accepted falls weighted)", fontsize=10)
    fig.tight_layout()
    return fig


def contact_forces(rp, top: int = 5):
    """Environment contact force over time of the ``top`` segments with the largest peaks."""
    t = rp.traj["time_s"]
    f = rp.traj["env_force_N"]
    order = np.argsort(-f.max(axis=0))[:top]
    fig, ax = plt.subplots(figsize=(8, 3.4))
    for g in order:
        ax.plot(t, f[:, g] / 1e3, label=TREE_ORDER[g], lw=1.2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("contact force (kN)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("environment contact forces (trajectory sampled every "
                 f"{(t[1] - t[0]) * 1e3:.1f} ms; peaks in the table are per step)", fontsize=9)
    fig.tight_layout()
    return fig
