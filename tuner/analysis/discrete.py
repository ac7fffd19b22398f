"""Analysis of the sampled loop (:mod:`tuner.model.discrete`): the D-region conditions of the factored
NLP in the z-plane, and the largest sample time a design tolerates.

For convenience it re-exports the model's names and the sampled-loop verdicts, so that
``from tuner.analysis import discrete`` gives the whole discrete toolkit in one namespace.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import TunerInputError
from ..model.discrete import (
    MODEL,
    DiscreteBasis,
    check_discrete,
    closed_loop_matrices,
    closed_loop_matrix,
    decay_rate,
    discrete_basis,
    loop_statespace,
    min_damping,
    poles_z,
    sampled_plant,
    z_to_s,
)
from ..model.plant import LinearModel
from .robustness import discrete_margins as margins
from .stability import analyse_discrete as analyse
from .stability import classify_discrete as classify

__all__ = ["MODEL", "DiscreteBasis", "check_discrete", "sampled_plant", "discrete_basis", "closed_loop_matrix",
           "closed_loop_matrices", "classify", "poles_z", "z_to_s", "decay_rate", "min_damping", "analyse",
           "loop_statespace", "margins", "max_sample_time", "factor_conditions", "scaled_root_measures"]


def max_sample_time(lin: LinearModel, gains, *, lo: float = 1e-7, hi: float = 1e-1, rel: float = 1e-4) -> float | None:
    """The largest sample time (filter and delay of the file) at which ``gains`` keep the sampled loop stable.

    Stable at T ≤ this value from ``lo`` up (bisection on the stability boundary found by doubling); None
    when the loop is unstable already at ``lo``.
    """
    def ok(T):
        return bool(classify(discrete_basis(lin, sample_time_s=T), np.asarray(gains.vector, float)[None, :])[0])
    if not ok(lo):
        return None
    t_in = lo
    t_out = None
    T = lo
    while T < hi:
        T = min(2 * T, hi)
        if not ok(T):
            t_out = T
            break
        t_in = T
    if t_out is None:
        return hi
    while t_out / t_in - 1 > rel:
        mid = math.sqrt(t_in * t_out)
        if ok(mid):
            t_in = mid
        else:
            t_out = mid
    return t_in


def factor_conditions(factor, *, h: float, alpha=None, zeta=None, radius=None, ops=np) -> dict:
    """Conditions (each ≥ 0) on one real factor [1, b, c] or [1, a] of the frequency-scaled w-polynomial.

    The factor is in σ = w/ω; h = ωT/2, so that u = wT/2 = hσ and z = (1 + u)/(1 − u). Entries may
    be CasADi expressions (``ops=casadi``).

    * **decay** |z| < e^{−αT} (α = alpha·ω): the Möbius map u' = (u + τ)/(1 + τu), τ = tanh(αT/2),
      sends |z| < e^{−αT} onto Re u' < 0; the factor's image is a real quadratic (linear) in u' whose
      Hurwitz conditions are, exactly and for any real α, with ρ = τ/h::

          quadratic:  1 − bhτ + c(hτ)²,   b(1 + τ²)/2 − ρ − c hτ,   ρ² − bρ + c
          linear:     1 − ahτ,            a − ρ

    * **damping** ζ(ln z / T) ≥ ζ_min of both roots: for a complex pair z = |z|e^{±jA},
      with N± = 1 ∓ bh + ch² (= |1 ± u|²), −ln|z| = ½ ln(N−/N+) = L and cos A = (1 − ch²)/√(N+N−),
      the condition A ≤ Θ = L √(1 − ζ²)/ζ is ``1 − ch² − √(N+N−)·cos(min(Θ, π)) ≥ 0`` (exact;
      C¹ at Θ = π), together with N+ ≥ 0 and N− ≥ 0. For a pair of real roots the same entries hold when both
      z are positive (ζ = 1) and refuse a negative real z: sufficient, not necessary there. Linear:
      1 − ah ≥ 0 (z ≥ 0), and a ≥ 0.
    * **natural frequency**: not a condition here (see :func:`tuner.tuning` refusals).
    """
    out = {}
    if radius is not None:
        raise TunerInputError("tuning", "max_natural_frequency_rad_s", "is not supported with --model discrete yet "
                              "(the z-plane image of |s| <= w_max is not a polynomial region)", radius)
    if len(factor) == 3:
        b, c = factor[1], factor[2]
        if alpha is not None:
            tau = ops.tanh(alpha * h)
            rho = tau / h
            out["decay"] = [1 - b * h * tau + c * (h * tau) ** 2, b * (1 + tau * tau) / 2 - rho - c * h * tau,
                            rho * rho - b * rho + c]
        if zeta is not None:
            n_p = 1 - b * h + c * h * h
            n_m = 1 + b * h + c * h * h
            # (the guards only keep an infeasible trial point finite: there n_p ≥ 0 or n_m > 0 fails)
            theta = 0.5 * (ops.log(ops.fmax(n_m, 1e-300)) - ops.log(ops.fmax(n_p, 1e-300))) \
                * ops.sqrt(1 - zeta * zeta) / zeta
            out["damping"] = [n_p, n_m, 1 - c * h * h - ops.sqrt(ops.fmax(n_p * n_m, 1e-300))
                              * ops.cos(ops.fmin(theta, math.pi))]
    else:
        a = factor[1]
        if alpha is not None:
            tau = ops.tanh(alpha * h)
            out["decay"] = [1 - a * h * tau, a - tau / h]
        if zeta is not None:
            out["damping"] = [a, 1 - a * h]
    return out


def scaled_root_measures(sigma_roots: np.ndarray, omega: float, sample_time_s: float) -> tuple[float, float]:
    """(decay rate in units of ω, min damping) of the z-poles whose w-roots are ω·σ."""
    h = omega * sample_time_s / 2
    u = np.asarray(sigma_roots, complex) * h
    z = (1 + u) / (1 - u)
    return decay_rate(z, sample_time_s) / omega, min_damping(z, sample_time_s)
