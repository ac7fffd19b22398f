"""The sampled loop in the results: Padé vs sampled figures per design (:func:`design_table`) and the
z-plane poles with the unit circle and the mapped D-region (:func:`plot_zplane`)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["design_table", "plot_zplane"]


def plot_zplane(lin, designs: dict, path: str | Path, *, min_decay: float | None = None,
                min_damping: float | None = None, title: str = "", derivative_filter_s: dict | None = None,
                **write) -> Path:
    """z-plane poles of each named design (``{name: Gains}``) on the sampled loop of ``lin``.

    Left: the whole unit disc. Right: the neighbourhood of z = 1, where the slow poles are.
    Both panels show the decay circle |z| = e^{−αT} and the damping spiral z = e^{sT} with
    ζ(s) = ζ_min, as dashed lines, when those are given. ``write`` goes to
    :func:`tuner.plots.save_figure`. ``derivative_filter_s``: ``{name: τ [s]}`` for designs that do not use
    the file's τ.
    """
    import matplotlib.pyplot as plt

    from ..model.discrete import poles_z
    from .plots import save_figure

    T = lin.rig.controller.sample_time_s
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    t = np.linspace(0, 2 * math.pi, 721)
    taus = derivative_filter_s or {}
    zs = {name: poles_z(lin, g, derivative_filter_s=taus.get(name)) for name, g in designs.items()}
    slow = np.concatenate([z[np.abs(z - 1) < 0.2] for z in zs.values()] or [np.ones(1)])
    span = max(1.2 * float(np.max(np.abs(slow - 1))), 1e-3)
    for k, ax in enumerate(axes):
        ax.plot(np.cos(t), np.sin(t), "k-", lw=1, label="|z| = 1")
        if min_decay:
            r = math.exp(-min_decay * T)
            ax.plot(r * np.cos(t), r * np.sin(t), "g--", lw=1, label=f"|z| = exp(-{min_decay:g}·T)")
        if min_damping:
            zeta = min_damping
            wn = np.linspace(0, math.pi / (T * math.sqrt(1 - zeta * zeta)), 2000)
            s = wn * (-zeta + 1j * math.sqrt(1 - zeta * zeta))
            z = np.exp(s * T)
            ax.plot(z.real, z.imag, "m--", lw=1, label=f"ζ = {zeta:g}")
            ax.plot(z.real, -z.imag, "m--", lw=1)
        for name, z in zs.items():
            ax.plot(z.real, z.imag, "x", ms=7, label=name)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        if k == 1:
            ax.set_xlim(1 - span, 1 + span / 4)
            ax.set_ylim(-span * 0.6, span * 0.6)
            ax.set_title(f"near z = 1 (T = {T * 1e3:g} ms)")
        else:
            ax.set_xlim(-1.1, 1.1)
            ax.set_ylim(-1.1, 1.1)
            ax.set_title(title or "sampled loop: z-plane poles")
    axes[0].legend(loc="lower left", fontsize=7)
    return save_figure(fig, path, **write)


def design_table(rig, designs, *, at: str = "equilibrium") -> list[dict]:
    """For each named design (``{name: Gains}``): decay and damping on ``full`` (Padé) and on the sampled
    loop, their difference, and the largest sample time it tolerates (:func:`max_sample_time`).

    Each row: ``design``, ``full`` and ``discrete`` as ``{"stable", "decay_rate_1_s", "min_damping"}``
    (eigenvalues; discrete: s = ln(z)/T), ``decay_difference_1_s`` (discrete − full), ``sample_time_s``
    (the file's) and ``max_sample_time_s`` (None: unstable already at 0.1 µs; 0.1 s: no limit found).
    For ``scripts/make_results.py`` (which writes the table; nothing is written here).
    """
    from ..analysis.discrete import max_sample_time
    from ..analysis.stability import min_damping as md
    from ..analysis.stability import spectral_abscissa
    from ..model.closed_loop import closed_loop_matrix
    from ..model.discrete import check_discrete, decay_rate, min_damping, poles_z
    from ..model.plant import linearise, operating_point

    lin = linearise(operating_point(rig, at))
    check_discrete(lin)
    T = rig.controller.sample_time_s
    rows = []
    for name, g in designs.items():
        p = np.linalg.eigvals(closed_loop_matrix(lin, g, "full"))
        z = poles_z(lin, g)
        full = {"stable": bool(spectral_abscissa(p) < 0), "decay_rate_1_s": -spectral_abscissa(p),
                "min_damping": md(p)}
        disc = {"stable": bool(np.max(np.abs(z)) < 1), "decay_rate_1_s": decay_rate(z, T),
                "min_damping": min_damping(z, T)}
        rows.append({"design": name, "full": full, "discrete": disc,
                     "decay_difference_1_s": disc["decay_rate_1_s"] - full["decay_rate_1_s"],
                     "sample_time_s": T, "max_sample_time_s": max_sample_time(lin, g)})
    return rows
