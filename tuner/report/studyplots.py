"""Figures of a design study's table (tuner.study): curves, heat maps, the Pareto front, the sensitivity ranking.

Each takes the table (a pandas DataFrame, one row a point, units in the column names) and writes one image
atomically (:func:`tuner.report.plots.save_figure`). A point is *feasible* when its tuning status is
``optimal`` (a verified design exists); a target (``column ≥ value``) is drawn where one is given.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .plots import save_figure

__all__ = ["plot_curves", "plot_heatmap", "plot_pareto", "plot_sensitivity", "plot_certificate", "axis_label",
           "pareto_mask"]

_SCALE = {"_m": (1e6, "µm"), "_s": (1e3, "ms")}


def axis_label(column: str, values=None) -> tuple[float, str]:
    """(scale, label) of a column: metres shown in µm (in mm from 1 mm up) and seconds in ms, the unit named."""
    for suffix, (scale, unit) in _SCALE.items():
        if column.endswith(suffix) and not column.endswith("_1_s") and not column.endswith("_m_per_m") \
                and not column.endswith("_N_s"):
            if suffix == "_m" and values is not None:
                v = np.abs(np.asarray(values, dtype=float))
                if np.isfinite(v).any() and np.nanmax(v) >= 1e-3:
                    scale, unit = 1e3, "mm"
            return scale, f"{column} [{unit}]"
    return 1.0, column


def _feasible(df) -> np.ndarray:
    return (df["status"] == "optimal").to_numpy()


def plot_curves(df, x: str, ys, path, *, title: str = "", target=None, **write) -> Path:
    """One panel per metric in ``ys`` against the swept key ``x``; points without a design marked ×."""
    ys = [y for y in ys if y in df.columns]
    fig, axes = plt.subplots(len(ys), 1, figsize=(6.4, 2.4 * len(ys) + 0.6), sharex=True, squeeze=False)
    d = df.sort_values(x)
    xs, xl = axis_label(x, d[x])
    ok = _feasible(d)
    for ax, y in zip(axes[:, 0], ys):
        s, yl = axis_label(y, d[y])
        v = d[y].to_numpy(dtype=float) * s
        ax.plot(d[x].to_numpy(dtype=float)[ok] * xs, v[ok], "o-", ms=3)
        bad = ~ok
        if bad.any():
            ax.plot(d[x].to_numpy(dtype=float)[bad] * xs, np.zeros(bad.sum()), "x", color="C3",
                    label="no design (status ≠ optimal)")
            ax.legend(fontsize=7)
        if target is not None and target[0] == y:
            ax.axhline(target[1] * s, color="C2", ls="--", lw=1, label="target")
        ax.set_ylabel(yl, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel(xl)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, **write)


def plot_heatmap(df, x: str, y: str, z: str, path, *, title: str = "", target=None, **write) -> Path:
    """``z`` over the grid of the swept keys ``x`` and ``y``; the feasible boundary (a design exists) drawn in
    white, the target's boundary (``z ≥ value``) dashed."""
    xs_, xl = axis_label(x, df[x])
    ys_, yl = axis_label(y, df[y])
    zs, zl = axis_label(z, df[z])
    xv = np.unique(df[x].to_numpy(dtype=float))
    yv = np.unique(df[y].to_numpy(dtype=float))
    Z = np.full((len(yv), len(xv)), np.nan)
    F = np.zeros((len(yv), len(xv)))
    for _, r in df.iterrows():
        i, j = np.searchsorted(yv, float(r[y])), np.searchsorted(xv, float(r[x]))
        Z[i, j] = float(r[z]) * zs if r[z] == r[z] else np.nan
        F[i, j] = float(r["status"] == "optimal")
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.set_facecolor("0.8")                    # grey: no value (no design, or a refused point)
    m = ax.pcolormesh(xv * xs_, yv * ys_, np.ma.masked_invalid(Z), shading="nearest", cmap="viridis")
    fig.colorbar(m, ax=ax, label=zl)
    if len(xv) > 1 and len(yv) > 1:
        if 0 < F.sum() < F.size:
            ax.contour(xv * xs_, yv * ys_, F, levels=[0.5], colors="black", linewidths=1.5)
        if target is not None and target[0] == z:
            T = np.where(np.isnan(Z), 0.0, (Z >= target[1] * zs).astype(float))
            if 0 < T.sum() < T.size:
                ax.contour(xv * xs_, yv * ys_, T, levels=[0.5], colors="red", linestyles="--", linewidths=1.2)
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_title(title + ("\nblack: feasible boundary (a verified design exists); grey: no value" if F.any() else
                          "\nno point has a verified design (status optimal)"), fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, **write)


def pareto_mask(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Points no other point beats in both ``a`` and ``b`` (both maximised); NaN is never on the front."""
    ok = np.isfinite(a) & np.isfinite(b)
    front = np.zeros(len(a), bool)
    for i in np.flatnonzero(ok):
        dominated = ok & (a >= a[i]) & (b >= b[i]) & ((a > a[i]) | (b > b[i]))
        front[i] = not dominated.any()
    return front


def plot_pareto(df, x: str, y: str, path, *, title: str = "", **write) -> Path:
    """Every design's ``y`` (e.g. the survivable sensor offset) against ``x`` (e.g. the decay rate); the
    non-dominated front joined."""
    xs, xl = axis_label(x, df[x])
    ys, yl = axis_label(y, df[y])
    a, b = df[x].to_numpy(dtype=float), df[y].to_numpy(dtype=float)
    front = pareto_mask(a, b)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(a * xs, b * ys, "o", ms=3, alpha=0.5, label="designs")
    order = np.argsort(a[front])
    ax.plot(a[front][order] * xs, b[front][order] * ys, "o-", color="C3", ms=5, label="Pareto front")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, **write)


def plot_sensitivity(ranking: list[dict], metric: str, path, *, title: str = "", **write) -> Path:
    """Bars: per swept key, the largest gain in ``metric`` per unit relative change of the key."""
    s, ml = axis_label(metric)
    rows = [r for r in ranking if r.get("gain_per_unit_change") is not None]
    fig, ax = plt.subplots(figsize=(6.4, 0.45 * max(len(rows), 1) + 1.4))
    ax.barh([r["key"] for r in rows][::-1], [r["gain_per_unit_change"] * s for r in rows][::-1], color="C0")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel(f"gain in {ml}\nper unit relative change of the key (from the base value)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return save_figure(fig, path, **write)


def plot_certificate(groups: list[dict], scale_key: str, path, *, title: str = "", **write) -> Path:
    """The certificate's passing fraction against the box's scale, one line per group (the other swept keys), with
    its 95 % Clopper–Pearson interval as a band; ``groups`` as :func:`tuner.study.summary.tolerance_held` gives."""
    fig, ax = plt.subplots(figsize=(7.2, 4.4 + 0.18 * ((len(groups) + 1) // 2)))
    styles = ["-", "--", ":", "-."]
    for i, g in enumerate(groups):
        pts = g["points"]
        x = np.array([p["scale"] for p in pts], float)
        f = np.array([np.nan if p["fraction"] is None else p["fraction"] for p in pts], float)
        lo = np.array([np.nan if p["lower"] is None else p["lower"] for p in pts], float)
        hi = np.array([np.nan if p["upper"] is None else p["upper"] for p in pts], float)
        line, = ax.plot(x, 100 * f, styles[(i // 10) % len(styles)], marker="o", ms=3, label=g["label"])
        ax.fill_between(x, 100 * lo, 100 * hi, color=line.get_color(), alpha=0.12, lw=0)
    ax.set_xscale("log")
    ax.set_xlabel(f"{scale_key} (factor on every tolerance of the base file's box)")
    ax.set_ylabel("rigs that pass the file's acceptance check [%]")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.14))     # below: the curves stay clear
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, **write)
