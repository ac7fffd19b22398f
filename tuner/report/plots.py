"""Matplotlib figures. Never imported by the core; the CLI and the results scripts call it.

Importing this module leaves the matplotlib backend alone (a notebook keeps its own); the CLI
selects the non-interactive ``Agg`` backend itself before it draws.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..analysis.region import slice_grid
from ..model.closed_loop import Gains

__all__ = ["plot_region_slices", "plot_time_response", "plot_margins", "plot_survival_envelope", "save_figure",
           "check_plot_target"]

_COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def check_plot_target(path: str | Path, *, force: bool, inputs=(), option: str = "--plot") -> str:
    """Refuse a plot path before any work: an image suffix matplotlib writes, and the rule of :mod:`tuner.fileio`.

    Returns the image format.
    """
    from ..errors import TunerInputError
    from ..fileio import check_target

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    supported = plt.figure().canvas.get_supported_filetypes()
    plt.close("all")
    if fmt not in supported:
        raise TunerInputError(option, option.lstrip("-"), "must end in an image suffix ("
                              + ", ".join(f".{k}" for k in sorted(supported)) + ")", str(path))
    check_target(path, force=force, option=option, inputs=inputs)
    return fmt


def save_figure(fig, path: str | Path, *, force: bool = True, inputs=(), option: str = "--plot") -> Path:
    """Render to bytes, then write atomically (:mod:`tuner.fileio`): no half-written image is left behind."""
    import io

    from ..fileio import atomic_write_bytes

    try:
        fmt = check_plot_target(path, force=force, inputs=inputs, option=option)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=130, format=fmt)
        return atomic_write_bytes(path, buf.getvalue(), force=force, option=option, inputs=inputs)
    finally:
        plt.close(fig)


def _panel(ax, lin, model, centre, axes, ranges, resolution, names, marks, title):
    X, Y, vals = slice_grid(lin, model, centre, axes, ranges, resolution)
    ax.contourf(X, Y, vals["stable"].astype(float), levels=[0.5, 1.5], colors=["#b9e4b0"])
    handles = []
    conds = {k: np.where(np.isfinite(v), v, np.nan) for k, v in vals.items() if k != "stable"}
    failing = np.stack([~(v > 0) for v in conds.values()])
    only = failing & (failing.sum(axis=0) == 1)     # points where this condition alone fails
    i = 0
    for (name, V), alone in zip(conds.items(), only):
        if not np.nanmin(V) < 0 < np.nanmax(V):
            continue
        if alone.any() or not vals["stable"].any():   # an active boundary (or nothing is stable): labelled
            col = _COLOURS[i % len(_COLOURS)]
            i += 1
            ax.contour(X, Y, np.sign(V), levels=[0.0], colors=[col], linewidths=1.4)
            handles.append(plt.Line2D([], [], color=col, label=f"{name} = 0"))
        else:
            ax.contour(X, Y, np.sign(V), levels=[0.0], colors=["0.6"], linewidths=0.6, linestyles="dotted")
    handles.append(plt.Line2D([], [], color="0.6", ls="dotted", label="other (inactive) conditions"))
    for label, g, style in marks:
        x, y = g.vector[axes[0]], g.vector[axes[1]]
        inside = ranges[0][0] <= x <= ranges[0][1] and ranges[1][0] <= y <= ranges[1][1]
        h = ax.plot(x, y, style, ms=8, label=label + ("" if inside else " (outside view)"))[0]
        if not inside:
            h.set_visible(False)
            handles.append(plt.Line2D([], [], color=h.get_color(), marker=style[-1], ls="", label=h.get_label()))
        else:
            handles.append(h)
    handles.append(plt.Rectangle((0, 0), 1, 1, fc="#b9e4b0", label="stable"))
    ax.set_xlabel(f"{names[axes[0]]} [{'rad/m' if names[axes[0]].startswith('kp') else 'rad·s/m'}]")
    ax.set_ylabel(f"{names[axes[1]]} [{'rad/m' if names[axes[1]].startswith('kp') else 'rad·s/m'}]")
    if not vals["stable"].any():
        title += "\nno stabilising gains in this slice"
    ax.set_title(title, fontsize=9)
    ax.set_xlim(*ranges[0])
    ax.set_ylim(*ranges[1])
    ax.ticklabel_format(style="sci", scilimits=(-3, 4))
    ax.legend(handles=handles, fontsize=7, loc="best")
    ax.grid(alpha=0.3)


def plot_region_slices(lin, model: str, centre: Gains, box, path, resolution: int = 400, polyhedron=None,
                       marks=None, **write) -> Path:
    """(kp1, kp2) over the gain box and zoomed, and (kd1, kd2) around the slice point.

    ``marks``: extra (label, Gains, matplotlib style) points, e.g. the published and tuned gains.
    """
    names = list(lin.rig.gain_names)
    marks = [("slice point", centre, "k+")] + list(marks or [])
    fig, axs = plt.subplots(1, 3, figsize=(16, 5.2))
    kpB = box.kp_bound
    kp_fixed = ", ".join(f"{names[i]}={centre.vector[i]:.4g}" for i in range(len(names)) if i not in (0, 2))
    kd_fixed = ", ".join(f"{names[i]}={centre.vector[i]:.4g}" for i in range(len(names)) if i not in (1, 3))
    _panel(axs[0], lin, model, centre, (0, 2), [(-kpB, kpB), (-kpB, kpB)], resolution, names, marks,
           f"({names[0]}, {names[2]}) over the gain box at {kp_fixed}")
    if polyhedron and polyhedron.get("vertices"):
        v = np.array(polyhedron["vertices"])
        axs[0].fill(v[:, 0], v[:, 1], fill=False, ec="k", ls="--", lw=1)
        if polyhedron.get("chebyshev_centre"):
            c = polyhedron["chebyshev_centre"]
            r = polyhedron["chebyshev_radius_rad_per_m"]
            axs[0].add_patch(plt.Circle(c, r, fill=False, ec="k", lw=0.8))
            axs[0].plot(*c, "kx", ms=7)
    s0, s2 = abs(centre.vector[0]), abs(centre.vector[2])
    zx = (centre.vector[0] - 0.6 * s0, centre.vector[0] + 0.6 * s0)
    zy = (centre.vector[2] - 0.6 * s2, centre.vector[2] + 0.6 * s2)
    _panel(axs[1], lin, model, centre, (0, 2), [zx, zy], resolution, names, marks,
           f"({names[0]}, {names[2]}) around the slice point, model {model}")
    d1, d3 = abs(centre.vector[1]), abs(centre.vector[3])
    _panel(axs[2], lin, model, centre, (1, 3),
           [(centre.vector[1] - 2.5 * d1, centre.vector[1] + 2.5 * d1),
            (centre.vector[3] - 2.5 * d3, centre.vector[3] + 2.5 * d3)], resolution, names, marks,
           f"({names[1]}, {names[3]}) at {kd_fixed}")
    fig.suptitle(f"Stabilising region of {lin.rig.name}: model {model}, linearised at {lin.op.at}", fontsize=11)
    fig.tight_layout()
    return save_figure(fig, path, **write)


def plot_time_response(rig, result, config, path, title: str = "", **write) -> Path:
    """Ball displacements [mm], angle command and angle [deg] of trial 0 on shared time axes."""
    t = result.t
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for j, name in enumerate(rig.ball_names):
        a1.plot(t, result.z[:, j] * 1e3, label=f"{name} (up-positive)")
    a1.axhline(0, color="0.6", lw=0.6)
    a1.set_ylabel("ball displacement z [mm]")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(t, np.degrees(result.theta_ref), lw=0.8, label="angle command θ_ref")
    a2.plot(t, np.degrees(result.theta), lw=1.2, label="magnet angle θ")
    a2.set_ylabel("angle [deg]")
    a2.set_xlabel("time [s]")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    status = "levitated" if result.levitated[0] else f"FAILED: {result.failure[0]} at {result.failure_time_s[0]:.3f} s"
    fig.suptitle(f"{rig.name}: {title} — {status}", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, **write)


def plot_margins(num, den, m: dict, path, title: str = "", **write) -> Path:
    """Nyquist (with the −1 point, the unit circle and the disk-margin disk) and Bode of L(jω)."""
    w = np.logspace(-1, 5, 6000)
    L = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    fig = plt.figure(figsize=(13, 5.2))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(L.real, L.imag, lw=1.2, label="L(jω), ω > 0")
    ax.plot(L.real, -L.imag, lw=0.8, ls="--", color="C0", alpha=0.5, label="ω < 0")
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.7", lw=0.6, label="|L| = 1")
    ax.plot(-1, 0, "rx", ms=9, label="−1")
    if m.get("disk_margin"):
        a = m["disk_margin"]
        # balanced disk margin α: the loop tolerates every gain in the disk of diameter
        # [(1 − α/2)/(1 + α/2), (1 + α/2)/(1 − α/2)]; shown as the excluded disk around −1
        lo, hi = (1 - a / 2) / (1 + a / 2), (1 + a / 2) / (1 - a / 2)
        c, r = -(1 / lo + 1 / hi) / 2, (1 / lo - 1 / hi) / 2
        ax.add_patch(plt.Circle((c, 0), r, color="r", alpha=0.15, label=f"disk margin α = {a:.3g}"))
    ax.set_xlim(-2.0, 1.0)
    ax.set_ylim(-1.2, 1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Nyquist, loop broken at the angle command", fontsize=9)
    a1 = fig.add_subplot(2, 2, 2)
    a2 = fig.add_subplot(2, 2, 4, sharex=a1)
    a1.semilogx(w, 20 * np.log10(np.abs(L)))
    a1.axhline(0, color="0.6", lw=0.6)
    a1.set_ylabel("|L| [dB]")
    ph = np.degrees(np.unwrap(np.angle(L)))
    a2.semilogx(w, ph)
    a2.set_ylabel("∠L [deg]")
    a2.set_xlabel("ω [rad/s]")
    for c in m.get("crossovers", []):
        a1.axvline(c["omega_rad_s"], color="r", lw=0.6, ls=":")
        a2.axvline(c["omega_rad_s"], color="r", lw=0.6, ls=":")
    if m.get("phase_margin_deg") is not None:
        gl, gh = m["gain_margin"]
        gl_text = "none" if gl is None else f"{gl:.3g}"
        a1.set_title(f"PM {m['phase_margin_deg']:.3g}° at {m['crossover_rad_s']:.4g} rad/s, GM ({gl_text}, "
                     f"{'none' if gh is None else f'{gh:.3g}'}), delay margin {m['delay_margin_s'] * 1e3:.3g} ms, "
                     f"Ms {m['sensitivity_peak']:.3g}", fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, **write)


def _plot_fraction_row(axes, kinds, fraction: dict | None, scale: dict) -> None:
    """``survive --fraction-phases``: per kind, the failing fraction of each case against the magnitude."""
    fraction = fraction or {}
    for ax, kind in zip(axes, kinds):
        for i, e in enumerate(r for r in fraction["entries"] if r["kind"] == kind):
            f, unit = scale[e["unit"]]
            colour = _COLOURS[i % len(_COLOURS)]
            ax.step(np.asarray(e["magnitudes"]) * f, e["fraction"], where="post", color=colour,
                    label=f"{e['ball']} {e['sign']}")
            ax.axvline(e["integrated_limit"] * f, color=colour, ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel(f"magnitude [{unit}] (dotted: integrated limit)", fontsize=8)
        ax.set_ylabel(f"failing fraction of {fraction['runs_per_magnitude']} runs", fontsize=8)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")


def plot_survival_envelope(rig, entries, path, title: str = "", fraction: dict | None = None, **write) -> Path:
    """One panel per disturbance kind: the survived magnitude per ball and sign (bars), the linear prediction
    (marks); with ``fraction`` (``survive --fraction-phases``) a second row: the failing fraction against the
    magnitude per case, its integrated limit marked."""
    kinds = list(dict.fromkeys(e["kind"] for e in entries))
    scale = {"m": (1e6, "µm"), "N": (1.0, "N"), "N·s": (1.0, "N·s")}
    panels = 1 + bool(fraction and fraction.get("entries"))
    fig, axes = plt.subplots(panels, len(kinds), figsize=(3.2 * len(kinds) + 1, (3.8, 7.4)[panels - 1]),
                             squeeze=False)
    if panels == 2:
        _plot_fraction_row(axes[1], kinds, fraction, scale)
    for ax, kind in zip(axes[0], kinds):
        rows = [e for e in entries if e["kind"] == kind]
        f, unit = scale[rows[0]["unit"]]
        labels = [f"{e['ball']} {e['sign']}" for e in rows]
        vals = [(e["max_magnitude"] or 0.0) * f for e in rows]
        x = np.arange(len(rows))
        bars = ax.bar(x, vals, color=[_COLOURS[0] if e["sign"] == "+" else _COLOURS[1] for e in rows])
        for b, e in zip(bars, rows):
            ax.annotate(e["failure_mode"] or "", (b.get_x() + b.get_width() / 2, b.get_height()), fontsize=6,
                        ha="center", va="bottom", rotation=90, xytext=(0, 2), textcoords="offset points")
        pred = [e.get("predicted_max_magnitude") for e in rows]
        if any(p is not None for p in pred):
            ax.plot(x, [np.nan if p is None else p * f for p in pred], "k_", ms=18, mew=2, label="linear prediction")
            ax.legend(fontsize=7, loc="lower right")
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_title(kind, fontsize=9)
        ax.set_ylabel(f"largest survived [{unit}]", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title or f"{rig.name}: survival envelope", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, **write)
