"""The start-up bound: how far a ball must travel before any controller can hold a rig that is not nominal.

A run of the rig (and of :func:`tuner.sim.simulate.simulate`) starts with the balls at rest at the
controller's setpoint gaps d0 and the servo at θ0. On the nominal rig that is an equilibrium. On a rig
as built it is not: the rig's own equilibrium for θ0 sits at other gaps, and one angle cannot move
two balls independently. This module computes, per rig, a point that each ball **must reach** on its
way to levitation, whatever the controller (any structure, any gains, any command θ(t) at all).

**The identity** (linearised rig about its equilibrium nearest the setpoints, at the magnet angle θ*; ball j:
ẑ_j'' + γ_j ẑ_j' − a_j ẑ_j = b_j Δθ, with ẑ = z − z_E the displacement from that equilibrium,
a_j = 2g/(Δd_j + g_j*), b_j = 2g cot θ*, γ_j = c_j/m_j, g_j* the equilibrium gap). For two balls
i ≠ j, eliminating the common angle with β = b_j/b_i leaves, for w = ẑ_j − β ẑ_i,

    w'' + γ_j w' − a_j w = β [(a_j − a_i) ẑ_i + (γ_i − γ_j) ẑ_i']

whose left side has the unstable root p_j = (−γ_j + √(γ_j² + 4a_j))/2 (and −q_j, q_j = p_j + γ_j).
With ζ = w' + q_j w, ζ' = p_j ζ + (right side), so w stays bounded only if
ζ(0) + ∫₀^∞ e^{−p_j t}(right side) dt = 0. The start at rest gives ζ(0) = q_j w(0), and then

    ∫₀^∞ p_j e^{−p_j t} z_i(t) dt = X_ij,
    X_ij = z_E,i − p_j [q_j w(0) − β (γ_i − γ_j) ẑ_i(0)] / (β Δ_ij),   Δ_ij = a_j − a_i + (γ_i − γ_j) p_j

(z up-positive from the setpoint, z_E the equilibrium's place in those coordinates). The weights
p_j e^{−p_j t} are positive and integrate to one: an average of z_i over the first few 1/p_j
(≈ 15 ms here), so z_i **must reach X_ij** — above it if X_ij > 0, below it if X_ij < 0 — in every
run in which the balls levitate. No assumption about the controller enters; the servo, the angle
limits, the sampling and the sensor only restrict θ(t) further, so they can only make it worse.

**What it says.** |X_ij| is the equilibrium's offset across the balls (w(0) ≈ the part of z_E that
the common angle cannot remove) amplified by about a_j/(a_j − a_i): the difference of the balls'
open-loop stiffnesses is what lets one angle steer two balls, and on the paper's rig it is 15 %
of the stiffness (a_2/a_1 ≈ 1.18 at any equilibrium; it is √(k_1 m_2/(k_2 m_1)), independent of θ).
A ball leaves its window (the gap reaches zero, or leaves the sensor range and trips the controller)
when X_ij lies beyond the window's edge: ``window_fraction`` ≥ 1 proves, for the linearised rig, that
**no controller** levitates that rig from this start. Below 1 it is a necessary condition, not a
guarantee (the bound ignores the servo and the delay; a real loop needs room beyond X).

The bound is exact for the linearised dynamics; the rig's lift law is nonlinear and the excursions
it predicts are millimetres on gaps of 4 mm, so :mod:`tuner.report.startup` shows it beside
the nonlinear simulation. A single ball (N = 1) has no bound (fraction 0).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..model.plant import equilibrium_gaps
from ..model.rig import Rig

__all__ = ["StartBound", "start_bound", "gap_window", "weighted_average"]


@dataclass(frozen=True)
class StartBound:
    """The start-up bound of P rigs with N balls (SI units; z up-positive from the setpoint gaps).

    ``target_m`` (P, N): for each ball the point X it must reach (the partner ball giving the largest
    fraction of the window; NaN for a single ball); ``partner`` (P, N): that partner's index;
    ``window_m`` (N, 2): the window [lo, hi] of z each ball must stay in; ``fraction`` (P, N): X over
    the window's edge on X's side (≥ 1: the ball cannot stay inside); ``equilibrium_offset_m`` (P, N):
    where the rig's equilibrium nearest the setpoints sits (z_E); ``rate_1_s`` (P, N): p of the average's
    weights (partner's unstable root); ``setpoints_m`` (N,).
    """

    target_m: np.ndarray
    partner: np.ndarray
    window_m: np.ndarray
    fraction: np.ndarray
    equilibrium_offset_m: np.ndarray
    rate_1_s: np.ndarray
    setpoints_m: np.ndarray
    #: (P,) the magnet angle θ* of the equilibrium linearised about (NaN: the ray has none near the setpoints)
    angle_rad: np.ndarray
    #: (P, N) a_j there [1/s²]
    stiffness_1_s2: np.ndarray

    @property
    def window_fraction(self) -> np.ndarray:
        """(P,): the largest fraction over the balls (≥ 1: no controller levitates the rig from the start)."""
        return np.max(self.fraction, axis=1)

    @property
    def impossible(self) -> np.ndarray:
        """(P,) bool: the linearised rig cannot levitate from the start under any controller."""
        return self.window_fraction >= 1.0


def gap_window(rig: Rig, setpoints_m: np.ndarray) -> np.ndarray:
    """(N, 2): the z window [lo, hi] [m] of each ball: its gap stays above 0 (else it strikes the yoke) and
    inside the sensor range (else the controller trips), as in :func:`tuner.sim.simulate.simulate`."""
    lo_gap, hi_gap = 0.0, math.inf
    if rig.sensor is not None:
        lo_gap = max(0.0, float(rig.sensor.range_m[0]))
        hi_gap = float(rig.sensor.range_m[1])
    d0 = np.asarray(setpoints_m, float)
    return np.column_stack([d0 - hi_gap, d0 - lo_gap])


def start_bound(rig: Rig, plants, setpoints_m: np.ndarray | None = None) -> StartBound:
    """The bound for every rig of ``plants`` (a :class:`tuner.model.plants.PlantSample`: m, k, Δd, c (P, N); the
    magnet's angle offset δθ does not enter, the command being free), started at rest at ``setpoints_m``
    (default: the nominal rig's equilibrium gaps for θ0, the controller's setpoints), module docstring."""
    g = rig.gravity_m_s2
    d0 = equilibrium_gaps(rig) if setpoints_m is None else np.asarray(setpoints_m, float)
    m = np.asarray(plants.mass_kg, float)
    k = np.asarray(plants.force_constant_N_m2, float)
    dd = np.asarray(plants.gap_compensation_m, float)
    gamma = np.asarray(plants.damping_N_s_per_m, float) / m
    P, N = m.shape
    # The rig's equilibria form a ray: Δd_j + g_j* = C_j sin θ, C_j = √(k_j/(m_j g)). Linearise about the one
    # nearest the setpoints (least squares in the effective gaps Δd_j + d0_j); X does not depend on the choice
    # to first order, and a ray is exactly the linearised equilibrium line, so a rig whose ray passes through the
    # setpoints (a θ0 offset alone) has X = 0.
    with np.errstate(invalid="ignore"):
        C = np.sqrt(k / (m * g))
    sin_eq = np.sum(C * (dd + d0[None, :]), axis=1) / np.sum(C * C, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        th = np.where((sin_eq > 0) & (sin_eq < 1), np.arcsin(np.clip(sin_eq, -1, 1)), np.nan)
        eff = C * np.sin(th)[:, None]                              # Δd_j + g_j*: the equilibrium's effective gap
        eq_gap = eff - dd
        zE = d0[None, :] - eq_gap
        a = 2 * g / eff
        b = np.broadcast_to((2 * g / np.tan(th))[:, None], (P, N))
    z0 = -zE                                                      # the start, from the equilibrium
    window = gap_window(rig, d0)
    target = np.full((P, N), np.nan)
    frac = np.zeros((P, N)) if N < 2 else np.full((P, N), -np.inf)
    partner = np.full((P, N), -1)
    rate = np.full((P, N), np.nan)
    for i, j in itertools.permutations(range(N), 2):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            p = (-gamma[:, j] + np.sqrt(gamma[:, j] ** 2 + 4 * a[:, j])) / 2
            q = p + gamma[:, j]
            beta = b[:, j] / b[:, i]
            w0 = z0[:, j] - beta * z0[:, i]
            delta = a[:, j] - a[:, i] + (gamma[:, i] - gamma[:, j]) * p
            x = zE[:, i] - p * (q * w0 - beta * (gamma[:, i] - gamma[:, j]) * z0[:, i]) / (beta * delta)
            f = np.where(x > 0, x / window[i, 1], np.where(x < 0, x / window[i, 0], 0.0))
        f = np.where(np.isfinite(eq_gap).all(axis=1) & (eq_gap > 0).all(axis=1) & np.isfinite(f), f, np.inf)
        better = f > frac[:, i]
        frac[:, i] = np.where(better, f, frac[:, i])
        target[:, i] = np.where(better, x, target[:, i])
        partner[:, i] = np.where(better, j, partner[:, i])
        rate[:, i] = np.where(better, p, rate[:, i])
    return StartBound(target_m=target, partner=partner, window_m=window, fraction=frac, equilibrium_offset_m=zE,
                      rate_1_s=rate, setpoints_m=d0, angle_rad=th, stiffness_1_s2=a)


def weighted_average(t_s: np.ndarray, z_m: np.ndarray, rate_1_s: float) -> float:
    """∫ p e^{−p t} z(t) dt of a sampled trajectory (trapezoids; the tail beyond the last sample is taken at
    the last value): what :func:`start_bound` says equals X for every trajectory that stays bounded."""
    t = np.asarray(t_s, float)
    z = np.asarray(z_m, float)
    w = rate_1_s * np.exp(-rate_1_s * t)
    body = float(np.sum((w[1:] * z[1:] + w[:-1] * z[:-1]) * np.diff(t)) / 2)
    return body + float(z[-1] * math.exp(-rate_1_s * t[-1]))
