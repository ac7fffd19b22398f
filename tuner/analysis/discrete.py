"""Analysis of the sampled loop (:mod:`tuner.model.discrete`): the D-region conditions of the factored
NLP in the z-plane, and the largest sample time a design tolerates.

For convenience it re-exports the model's names and the sampled-loop verdicts, so that
``from tuner.analysis import discrete`` gives the whole discrete toolkit in one namespace.
"""
from __future__ import annotations

import math

import numpy as np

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
from .robustness import discrete_margins
from .stability import analyse_discrete, classify_discrete

__all__ = ["MODEL", "DiscreteBasis", "check_discrete", "sampled_plant", "discrete_basis", "closed_loop_matrix",
           "closed_loop_matrices", "classify_discrete", "poles_z", "z_to_s", "decay_rate", "min_damping",
           "analyse_discrete", "loop_statespace", "discrete_margins", "max_sample_time", "check_hints",
           "pole_product_bound", "factor_conditions", "scaled_root_measures"]


def max_sample_time(lin: LinearModel, gains, *, lo: float = 1e-7, hi: float = 1e-1, rel: float = 1e-4) -> float | None:
    """The largest sample time (filter and delay of the file) at which ``gains`` keep the sampled loop stable.

    Stable at T ≤ this value from ``lo`` up (bisection on the stability boundary found by doubling); None
    when the loop is unstable already at ``lo``.
    """
    def ok(T):
        K = np.asarray(gains.vector, float)[None, :]
        return bool(classify_discrete(discrete_basis(lin, sample_time_s=T), K)[0])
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


def pole_product_bound(lin: LinearModel, kp_bound: float, kd_bound: float) -> tuple[float, int]:
    """(max over the gain box |kp_j| ≤ kp_bound, |kd_j| ≤ kd_bound of |Π z_i| = |det Φ(K)|, the number n of poles).

    det Φ(K) = (−1)^n p(0) is the constant term of the characteristic polynomial, affine in the gains, so its
    largest magnitude over the box is |det Φ(0)| + Σ_k |∂det/∂K_k|·bound_k (the slopes from one determinant
    at each gain's bound). With a one-sample delay det Φ(0) = 0 and the slopes are small: a pole stays near 0.
    """
    bounds = np.tile([float(kp_bound), float(kd_bound)], lin.n_balls)
    Phi = closed_loop_matrices(lin, np.vstack([np.zeros(bounds.size), np.diag(bounds)]))
    dets = np.linalg.det(Phi)
    return float(abs(dets[0]) + np.sum(np.abs(dets[1:] - dets[0]))), int(Phi.shape[1])


def check_hints(lin: LinearModel, gains, stable: bool) -> tuple[list[str], dict]:
    """What ``tuner check`` adds for the sampled loop: the continuous ``full`` model's verdict on the same gains
    and the largest sample time they tolerate (:func:`max_sample_time`; filter and delay of the file).

    Returns (advice lines, JSON entries ``max_sample_time_s`` [s] and ``full_model``).
    """
    from .stability import analyse as analyse_any

    check_discrete(lin)
    assert lin.rig.controller is not None          # check_discrete refused a file without it
    T = lin.rig.controller.sample_time_s
    full = analyse_any(lin, gains, "full")
    t_max = max_sample_time(lin, gains)
    sa = full.spectral_abscissa
    lines = []
    if not stable:
        if full.stable:
            lines.append(f"the continuous full model (filter, Padé delay; no sampling, no hold) calls these gains "
                         f"stable (spectral abscissa {sa:.4g} 1/s), the sampled loop does not: the sampling and "
                         f"the hold destabilise them")
        else:
            failed = ", ".join(c.name for c in full.conditions if not c.ok)
            lines.append(f"the continuous full model calls them unstable too (spectral abscissa {sa:.4g} 1/s; "
                         f"failed: {failed}; `tuner check --model full` for its conditions)")
    where = "filter and delay of the file; the search doubles T from 1e-07 s, then bisects"
    if t_max is None:
        lines.append(f"stable at the file's T = {T:g} s but not at 1e-07 s: the stable sample times do not reach "
                     f"down to 0 here" if stable else
                     "unstable also at a sample time of 1e-07 s, near the continuous limit (filter and delay of the "
                     "file): change the gains, not the sample time")
    elif t_max >= 0.1:
        lines.append(f"stable at every sample time the search tried up to 0.1 s ({where})")
    elif stable and t_max >= T:
        lines.append(f"the largest sample time these gains tolerate is {t_max:.4g} s ({t_max / T:.3g}× the file's "
                     f"T = {T:g} s; {where})")
    elif stable:
        lines.append(f"stable at the file's T = {T:g} s, but the search lost stability above {t_max:.4g} s: the "
                     f"stable sample times are not one interval here ({where})")
    elif t_max < T:
        lines.append(f"these gains tolerate sample times up to {t_max:.4g} s only ({t_max / T:.3g}× the file's "
                     f"T = {T:g} s; {where}): sample faster than that, or retune on the sampled loop "
                     f"(`tuner tune --model discrete`)")
    else:
        lines.append(f"stable up to {t_max:.4g} s as far as the search went, yet unstable at the file's T = {T:g} s: "
                     f"the stable sample times are not one interval here ({where})")
    return lines, {"max_sample_time_s": t_max,
                   "full_model": {"stable": full.stable, "spectral_abscissa_1_s": sa}}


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
    * **natural frequency** |ln z| ≤ R = ω_max T (R = 2h·radius, ω_max = radius·ω), the disc |s| ≤ ω_max mapped
      by s = ln(z)/T with the principal log (for R < π a closed curve inside the unit circle). The roots x_i =
      ln z_i/(ωT) of a quadratic factor are those of x² + β x + γ with β = −ln(z1 z2)/(2h) = −ln(N+/N−)/(2h) and
      γ = ln z1 · ln z2/(2h)²: symmetric in the roots, hence real and smooth in (b, c) across the change from a
      complex pair (γ = ((ln r)² + φ²)/(2h)², z = r e^{±jφ}) to two real roots (γ = ln z1 ln z2/(2h)²). With ln
      z1 ln z2 = ¼ ln²(N+/N−) + g, g = arccos²(cos φ), cos φ = (1 − ch²)/√(N+N−), continued past cos φ = 1 as
      −arccosh² (a power series in 1 − cos φ = h²(4c − b²)/(√(N+N−)(√(N+N−) + 1 − ch²))).
      The conditions are those of the continuous disc on the real quadratic x² + βx + γ, exact for it::

          radius² − β radius + γ,   radius² − γ,   radius² + β radius + γ,   N+,   N−,   1 − ch² + √(N+N−)

      The last three refuse a negative real z (N± < 0: one root negative; 1 + cos φ < 0: both): exact for
      R < π, where |ln z| ≥ π > R there; above the Nyquist frequency (ω_max ≥ π/T) sufficient, not necessary,
      for a negative real z. Linear: z = (1 − ah)/(1 + ah) is in the region iff 0 < z and |ln z| ≤ R, i.e.
      |ah| ≤ tanh(R/2): tanh(R/2)/h − a and tanh(R/2)/h + a (the same caveat for a negative z).
    """
    out = {}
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
        if radius is not None:
            n_p = 1 - b * h + c * h * h
            n_m = 1 + b * h + c * h * h
            root = ops.sqrt(ops.fmax(n_p * n_m, 1e-300))
            log_g = ops.log(ops.fmax(n_p, 1e-300)) - ops.log(ops.fmax(n_m, 1e-300))     # ln(z1 z2)
            cos_phi = (1 - c * h * h) / root
            one_minus = h * h * (4 * c - b * b) / ops.fmax(root * (root + 1 - c * h * h), 1e-300)
            beta = -log_g / (2 * h)
            gamma = (log_g * log_g / 4 + _acos_squared(cos_phi, one_minus, ops)) / (4 * h * h)
            out["natural_frequency"] = [radius * radius - beta * radius + gamma, radius * radius - gamma,
                                        radius * radius + beta * radius + gamma, n_p, n_m, 1 - c * h * h + root]
    else:
        a = factor[1]
        if alpha is not None:
            tau = ops.tanh(alpha * h)
            out["decay"] = [1 - a * h * tau, a - tau / h]
        if zeta is not None:
            out["damping"] = [a, 1 - a * h]
        if radius is not None:
            edge = ops.tanh(radius * h) / h          # tanh(R/2)/h, R = 2h·radius
            out["natural_frequency"] = [edge - a, edge + a]
    return out


# arccos²(1 − e) = 2 Σ_{n≥1} (2e)^n / (n² C(2n, n)), convergent for |e| ≤ 2; used for |e| ≤ 0.5 (ratio ≤ 1/4)
_ACOS2_SERIES = tuple(2.0 * 2.0 ** n / (n * n * math.comb(2 * n, n)) for n in range(1, 28))
_ACOS2_SERIES_RANGE = 0.5


def _acos_squared(c, e, ops):
    """arccos(c)² for c ≤ 1 and its analytic continuation −arccosh(c)² for c > 1; e = 1 − c, accurate where
    |1 − c| ≤ 0.5 (the only place it is used).

    Near c = 1 (a double real root, where the pair turns complex) the power series in e, elsewhere the closed
    forms; c < −1 (a negative real pair) is held at π². Entries may be CasADi expressions (``ops=casadi``).
    """
    series = 0.0
    # kept finite outside its range (where it is not used); the clamp is wider, so no kink where it is used
    e_in = ops.fmin(ops.fmax(e, -1.5 * _ACOS2_SERIES_RANGE), 1.5 * _ACOS2_SERIES_RANGE)
    for k in reversed(_ACOS2_SERIES):
        series = (series + k) * e_in
    if ops is np:
        c, e = np.asarray(c, float), np.asarray(e, float)
        with np.errstate(invalid="ignore"):
            far = np.where(c < 1, np.arccos(np.clip(c, -1.0, 1.0)) ** 2, -np.arccosh(np.maximum(c, 1.0)) ** 2)
        out = np.where(np.abs(1 - c) <= _ACOS2_SERIES_RANGE, series, far)
        return float(out) if out.ndim == 0 else out
    # nested so that no selected branch differentiates acos at ±1 or acosh at 1 (inf · 0 would give NaN)
    inner = ops.if_else(c > -1, ops.acos(ops.fmin(ops.fmax(c, -1.0), 1.0)) ** 2, math.pi ** 2)
    far = ops.if_else(c < 1, inner, -ops.acosh(ops.fmax(c, 1.0)) ** 2)
    return ops.if_else(ops.fabs(1 - c) <= _ACOS2_SERIES_RANGE, series, far)


def scaled_root_measures(sigma_roots: np.ndarray, omega: float, sample_time_s: float) -> tuple[float, float]:
    """(decay rate in units of ω, min damping) of the z-poles whose w-roots are ω·σ."""
    h = omega * sample_time_s / 2
    u = np.asarray(sigma_roots, complex) * h
    z = (1 + u) / (1 - u)
    return decay_rate(z, sample_time_s) / omega, min_damping(z, sample_time_s)
