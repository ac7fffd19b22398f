"""Magnetic circuit of the flux-path rig: paper eqs. (1)–(12).

The equivalent circuit is the magnet's MMF ``U = U_m sin θ`` (eq. 2) driving
flux through two magnet–yoke arc gaps (permeance Λ_g each) and the yoke–ball
gaps (Λ_gj = μ0 a_p b / d_j, eq. 7), reduced by the leakage coefficients σ1,
σ2 (eq. 4). Eq. (12) then gives the lift constant and the gap compensation

    K = U_m² μ0 a_p b / (σ1⁴ σ2⁴),    Δd = 2 μ0 a_p b / Λ_g.

Two points where this module departs from the print, both reported in
``results/sun2018/paper-audit.md``:

* Eq. (5) as printed, Λ_g = μ0 α_r φ / ((r + l_g)/r), is dimensionally a
  permeance but lacks the logarithm of the concentric-cylinder formula
  Λ_g = μ0 α_r φ / ln((r + l_g)/r), which reduces to μ0 (α_r r φ)/l_g for a thin
  gap. The logarithmic form is the default; ``arc_permeance: printed`` keeps the
  print.
* Eq. (10) writes the gap energy as Φ²/Λ; the energy of a linear gap is
  Φ²/(2Λ). The constant K below follows the print (eqs. 11–12), so a file that
  wants the textbook force should halve ``peak_mmf_A``² accordingly.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["MU0", "arc_gap_permeance", "leakage_permeances", "ball_gap_permeance", "leakage_coefficients",
           "circuit_constants", "effective_flux", "lift_from_flux", "MagneticCircuit", "lift",
           "lift_derivatives", "equilibrium_gap"]

MU0 = 4e-7 * math.pi  # H/m


@dataclass(frozen=True)
class MagneticCircuit:
    """Geometry of the flux path (SI; arc angle in radians)."""

    magnet_radius_m: float
    magnet_axial_thickness_m: float
    arc_angle_rad: float
    yoke_gap_m: float
    yoke_thickness_m: float
    leg_width_m: float
    peak_mmf_A: float
    leakage_length_m: float
    arc_permeance: str = "logarithmic"


def lift(k, dd, theta, gap):
    """Lift force [N] of eq. (12): ``k sin²θ / (Δd + gap)²`` (array-friendly)."""
    return k * np.sin(theta) ** 2 / (dd + gap) ** 2


def lift_derivatives(k, dd, theta, gap):
    """(∂F/∂z, ∂F/∂θ) with z = −gap (up positive), analytically.

    ∂F/∂z = 2 k sin²θ / (Δd + gap)³ and ∂F/∂θ = k sin 2θ / (Δd + gap)².
    """
    s = dd + gap
    return 2 * k * np.sin(theta) ** 2 / s ** 3, k * np.sin(2 * theta) / s ** 2


def equilibrium_gap(k: float, dd: float, mass_kg: float, g: float, theta0: float) -> float:
    """Air gap d [m] at which the lift ``k sin²θ0/(Δd + d)²`` equals the weight ``m g``: sin θ0 sqrt(k/(m g)) − Δd."""
    return math.sin(theta0) * math.sqrt(k / (mass_kg * g)) - dd


def arc_gap_permeance(mc: MagneticCircuit) -> float:
    """Λ_g [H] of one magnet–yoke arc gap (eq. 5)."""
    ratio = (mc.magnet_radius_m + mc.yoke_gap_m) / mc.magnet_radius_m
    denom = math.log(ratio) if mc.arc_permeance == "logarithmic" else ratio
    return MU0 * mc.magnet_axial_thickness_m * mc.arc_angle_rad / denom


def leakage_permeances(mc: MagneticCircuit) -> tuple[float, float, float]:
    """(Λ1, Λ2, Λ3) [H]: arc-side leakage (eq. 6), leg edge (eq. 8) and leg side (eq. 9)."""
    lc, lg = mc.leakage_length_m, mc.yoke_gap_m
    lam1 = 2 * MU0 * mc.magnet_radius_m * mc.arc_angle_rad / math.pi * math.log(
        1 + (2 * lc + 2 * math.sqrt(lc * lc + lc * lg)) / lg)
    perimeter = 2 * mc.yoke_thickness_m + 2 * mc.leg_width_m
    lam2 = 0.52 * MU0 * perimeter
    lam3 = 2 * math.log(2) * MU0 * perimeter / math.pi
    return lam1, lam2, lam3


def ball_gap_permeance(mc: MagneticCircuit, gap_m: float) -> float:
    """Λ_gj [H] between a yoke leg and its ball at air gap d_j (eq. 7)."""
    return MU0 * mc.yoke_thickness_m * mc.leg_width_m / gap_m


def leakage_coefficients(mc: MagneticCircuit, gaps_m: Sequence[float]) -> tuple[float, float]:
    """(σ1, σ2) of eq. (4); σ2 depends on the ball gaps, evaluated at ``gaps_m``."""
    lam_g = arc_gap_permeance(mc)
    lam1, lam2, lam3 = leakage_permeances(mc)
    lam_balls = sum(ball_gap_permeance(mc, d) for d in gaps_m)
    return (lam_g + lam1) / lam_g, (lam_balls + lam2 + lam3) / lam_balls


def circuit_constants(mc: MagneticCircuit, gaps_m: Sequence[float]) -> tuple[float, float]:
    """(K [N·m²], Δd [m]) of eq. (12), with σ2 evaluated at the stated gaps."""
    s1, s2 = leakage_coefficients(mc, gaps_m)
    area = mc.yoke_thickness_m * mc.leg_width_m
    k = mc.peak_mmf_A ** 2 * MU0 * area / (s1 ** 4 * s2 ** 4)
    dd = 2 * MU0 * area / arc_gap_permeance(mc)
    return k, dd


def effective_flux(mc: MagneticCircuit, theta_rad: float, gaps_m: Sequence[float]) -> float:
    """Φ_g [Wb] of eq. (3) for the magnet angle θ and the ball gaps (σ's held at ``gaps_m``)."""
    s1, s2 = leakage_coefficients(mc, gaps_m)
    reluctance = 2 / arc_gap_permeance(mc) + sum(1 / ball_gap_permeance(mc, d) for d in gaps_m)
    return mc.peak_mmf_A * math.sin(theta_rad) / (s1 ** 2 * s2 ** 2 * reluctance)


def lift_from_flux(mc: MagneticCircuit, flux_wb: float) -> float:
    """F_gj [N] of eq. (11) for the flux Φ_g: −Φ²/Λ_gj² ∂Λ_gj/∂d_j = Φ²/(μ0 a_p b)."""
    return flux_wb ** 2 / (MU0 * mc.yoke_thickness_m * mc.leg_width_m)
