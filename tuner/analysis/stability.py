"""Closed-loop stability: Hurwitz conditions, the verdict with advice, vectorised classification.

The polynomial p = p0 + Σ K_k q_k of each model is :mod:`tuner.model.closed_loop`; the Routh
recursion is :mod:`tuner.analysis.routh`.

Stability verdict: Hurwitz's criterion. For the monic p(s) = s^n + c1 s^{n−1}
+ … + cn, the loop is stable iff every coefficient and every Hurwitz
determinant Δ_2 … Δ_{n−1} is positive. Δ_k is evaluated as a product of the
Routh array's first column (Δ_k = r_1 ⋯ r_k), which is also the vectorised
classifier.
"""
from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import GainsError, TunerInputError
from ..model import discrete as _sampled
from ..model.closed_loop import (
    ClosedLoopBasis,
    Gains,
    _check_model,
    check_gain_magnitude,
    closed_loop_basis,
    closed_loop_matrix,
    default_model,
)
from ..model.plant import LinearModel
from ..model.poles import min_damping, spectral_abscissa
from .routh import routh_first_column, routh_stable_rows

__all__ = [
    "hurwitz_conditions", "Condition", "StabilityReport", "analyse", "classify",
    "n2_ideal_conditions", "spectral_abscissa", "min_damping",
]


@functools.cache
def _blas_controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _one_blas_thread():
    """Context in which the BLAS libraries loaded so far run on one thread (restored on exit).

    The coefficient product in :func:`classify` is a (n × 2N)·(2N × chunk) product, far too thin
    for BLAS threads to pay: with two OpenBLAS threads on a 2-core machine, one busy core
    made classification 5–10× slower (the threads wait for each other). The limit is
    process-wide while it holds.
    """
    return _blas_controller().limit(limits=1, user_api="blas")


def classify(basis: ClosedLoopBasis, K: np.ndarray, chunk: int = 1 << 15, threads: int | None = None) -> np.ndarray:
    """Stable (True) or not, for a batch of gain vectors K (M, 2N) [rad/m, rad·s/m].

    Parameters
    ----------
    basis : ClosedLoopBasis
        The affine closed-loop polynomial of one model (:func:`~tuner.model.closed_loop.closed_loop_basis`).
    K : ndarray (M, 2N)
        Gain vectors kp1, kd1, kp2, kd2, …
    chunk : int
        Points per batch (bounds the memory).
    threads : int, optional
        Worker threads (default 1).

    Returns
    -------
    ndarray of bool (M,)

    Notes
    -----
    Chunked (memory bounded by ``chunk``, independent of M), optionally spread over
    ``threads`` worker threads (numpy releases the GIL in its vector kernels). Points
    with a non-positive coefficient are rejected before the Routh recursion (a
    necessary condition). NaN in a Routh entry (a zero pivot) counts as not stable.
    BLAS runs single-threaded inside (see :func:`_one_blas_thread`).
    """
    if getattr(basis, "model", None) == "discrete":
        return classify_discrete(basis, K, chunk=min(chunk, 1 << 13))  # type: ignore[arg-type]
    with _one_blas_thread():
        return _classify(basis, K, chunk, threads)


def _classify(basis: ClosedLoopBasis, K: np.ndarray, chunk: int, threads: int | None) -> np.ndarray:
    from concurrent.futures import ThreadPoolExecutor

    K = np.atleast_2d(np.asarray(K, dtype=float))
    Qt = np.ascontiguousarray(basis.Q[:, 1:].T)
    p = basis.p0[1:, None]
    out = np.empty(K.shape[0], dtype=bool)

    def work(s: int) -> None:
        C = Qt @ K[s:s + chunk].T
        C += p
        # every coefficient > 0 is necessary: run the Routh recursion only on the points that pass
        idx = np.flatnonzero(np.all(C > 0, axis=0))
        res = np.zeros(C.shape[1], dtype=bool)
        if idx.size:
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                res[idx] = routh_stable_rows(np.ascontiguousarray(C[:, idx]))
        out[s:s + chunk] = res

    starts = range(0, K.shape[0], chunk)
    # one thread by default: measured faster than two on this 2-core machine (the kernels are
    # memory-bound and short; see benchmarks/README.md)
    threads = threads or 1
    if threads == 1 or len(starts) == 1:
        for s in starts:
            work(s)
    else:
        with ThreadPoolExecutor(threads) as ex:
            list(ex.map(work, starts))
    return out


@dataclass(frozen=True)
class Condition:
    """One named Hurwitz condition: ``value > 0`` is required."""

    name: str
    value: float
    ok: bool
    meaning: str = ""


def hurwitz_conditions(coeffs: np.ndarray) -> list[Condition]:
    """Named conditions for one monic polynomial: c_k > 0 (k = 1…n) and Δ_k > 0 (k = 2…n−1)."""
    c = np.asarray(coeffs, dtype=float)
    n = len(c) - 1
    conds = [Condition(f"c{k}", float(c[k]), bool(c[k] > 0), f"coefficient of s^{n - k}") for k in range(1, n + 1)]
    r = routh_first_column(c[None, :])[0]
    delta = np.cumprod(r)
    for k in range(2, n):
        val = float(delta[k - 1]) if np.isfinite(delta[k - 1]) else float(_hurwitz_det(c, k))
        conds.append(Condition(f"Delta{k}", val, bool(val > 0), f"Hurwitz determinant of order {k}"))
    return conds


def _hurwitz_det(c: np.ndarray, k: int) -> float:
    n = len(c) - 1
    H = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            idx = 2 * (j + 1) - (i + 1)
            if 0 <= idx <= n:
                H[i, j] = c[idx]
    return float(np.linalg.det(H))


@dataclass(frozen=True)
class StabilityReport:
    """Everything ``tuner check`` reports for one gain set."""

    model: str
    at: str
    gains: Gains
    stable: bool
    eig_stable: bool
    conditions: tuple[Condition, ...]
    coefficients: np.ndarray
    poles: np.ndarray
    spectral_abscissa: float
    min_damping: float
    advice: tuple[str, ...]

    robustness: dict | None = None

    def to_json(self, names: Sequence[str]) -> dict:
        return {
            "model": self.model, "at": self.at,
            "gains": [float(x) for x in self.gains.vector],
            "gain_units": {"kp": "rad/m", "kd": "rad*s/m"},
            "stable": self.stable,
            "eigenvalues_agree": self.stable == self.eig_stable,
            "conditions": [{"name": c.name, "value": c.value, "ok": c.ok, "meaning": c.meaning}
                           for c in self.conditions],
            "characteristic_polynomial": [float(x) for x in self.coefficients],
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "pole_units": "1/s",
            "spectral_abscissa": self.spectral_abscissa,
            "min_damping": self.min_damping,
            "advice": list(self.advice),
            **(self.robustness or {}),
        }


def n2_ideal_conditions(lin: LinearModel, gains: Gains) -> list[Condition]:
    """Closed-form conditions for N = 2, ideal actuator, no damping (signs and ratios).

    With x_j = b_j kd_j, y_j = b_j kp_j and a_s < a_l the smaller and the larger of
    a_1, a_2 (ball s has the larger equilibrium gap, since a_j = 2g/s_j):

    * kd_s < 0 < kd_l and a_s/a_l < −x_s/x_l < 1 (from c3 > 0 and c1 > 0, the
      coefficients of s and s³ of the monic quartic s⁴ + c1 s³ + c2 s² + c3 s + c4);
    * the kp pair lies in the wedge  a_l y_s + a_s y_l < a_s a_l  (c4 > 0) and
      Δ3 > 0, both linear in kp at fixed kd; these imply
      kp_s < −a_s²/(b_s (a_l − a_s)) < 0 and kp_l > a_l²/(b_l (a_l − a_s)) > 0.

    Together the conditions are equivalent to the Hurwitz test (tested).
    """
    if lin.n_balls != 2 or np.any(lin.gamma != 0):
        raise TunerInputError("api", "rig", "closed-form conditions need N = 2 balls without damping",
                              f"N={lin.n_balls}")
    a, b = lin.a, lin.b
    s, l = (0, 1) if a[0] < a[1] else (1, 0)
    if a[0] == a[1]:
        return [Condition("distinct_a", 0.0, False, "a_1 = a_2: uncontrollable, no gains stabilise")]
    x = b * np.asarray(gains.kd)
    y = b * np.asarray(gains.kp)
    kds, kdl = gains.kd[s], gains.kd[l]
    ratio = -x[s] / x[l] if x[l] != 0 else -np.inf
    # monic quartic s⁴ + c1 s³ + c2 s² + c3 s + c4 (Hurwitz naming; the paper calls them a3, a2, a1, a0)
    c1 = x[0] + x[1]
    c3 = -(a[1] * x[0] + a[0] * x[1])
    c4 = a[0] * a[1] - a[1] * y[0] - a[0] * y[1]
    c2 = y[0] + y[1] - a[0] - a[1]
    d3 = c3 * (c1 * c2 - c3) - c4 * c1 ** 2
    kps_max = -a[s] ** 2 / (b[s] * (a[l] - a[s]))
    kpl_min = a[l] ** 2 / (b[l] * (a[l] - a[s]))
    S, L = s + 1, l + 1
    return [
        Condition(f"kd{S}<0", float(-kds), bool(kds < 0), f"ball {S} has the smaller a: its kd is negative"),
        Condition(f"kd{L}>0", float(kdl), bool(kdl > 0), f"ball {L} has the larger a: its kd is positive"),
        Condition("kd_ratio>a_s/a_l", float(ratio - a[s] / a[l]), bool(ratio > a[s] / a[l]),
                  f"-b{S}kd{S}/(b{L}kd{L}) > a{S}/a{L} (c3 > 0, coefficient of s)"),
        Condition("kd_ratio<1", float(1 - ratio), bool(ratio < 1),
                  f"-b{S}kd{S}/(b{L}kd{L}) < 1 (c1 > 0, coefficient of s³)"),
        Condition(f"kp{S}<kp{S}_max", float(kps_max - gains.kp[s]), bool(gains.kp[s] < kps_max),
                  f"kp{S} < -a{S}²/(b{S}(a{L}-a{S})) = {kps_max:.6g} rad/m"),
        Condition(f"kp{L}>kp{L}_min", float(gains.kp[l] - kpl_min), bool(gains.kp[l] > kpl_min),
                  f"kp{L} > a{L}²/(b{L}(a{L}-a{S})) = {kpl_min:.6g} rad/m"),
        Condition("c4>0", float(c4), bool(c4 > 0), "a2 b1 kp1 + a1 b2 kp2 < a1 a2 (constant coefficient)"),
        Condition("Delta3>0", float(d3), bool(d3 > 0), "Hurwitz determinant of order 3"),
    ]


def _advice(lin: LinearModel, model: str, conds: Sequence[Condition], gains: Gains) -> list[str]:
    failed = [c for c in conds if not c.ok]
    if not failed:
        return ["all Hurwitz conditions hold: the linear closed loop is stable"]
    out = []
    if not lin.controllable:
        out.append("the rig is uncontrollable (two balls have the same dynamics, e.g. equal a_j): "
                   "no gains can stabilise it; change a gap, a mass or a force constant")
        return out
    if lin.n_balls == 2 and np.all(lin.gamma == 0):
        for c in n2_ideal_conditions(lin, gains):
            if not c.ok:
                out.append(f"{c.name} fails ({c.meaning}); ideal-model value {c.value:.6g}")
        if model != "ideal" and not out:
            out.append("the ideal-actuator conditions all hold: the servo/controller dynamics destabilise the "
                       "loop; reduce the gains' bandwidth (smaller |kp|, |kd|) or stiffen the servo loop")
    for c in failed:
        out.append(f"{c.name} = {c.value:.6g} must be > 0 ({c.meaning})")
    return out


def analyse(lin: LinearModel, gains: Gains, model: str | None = None) -> StabilityReport:
    """Hurwitz verdict, named conditions, poles (eigenvalues of the assembled closed loop) and advice.

    Parameters
    ----------
    lin : LinearModel
        The linear model (a_j [1/s²], b_j [m/(s²·rad)], γ_j [1/s]).
    gains : Gains
        kp [rad/m], kd [rad·s/m] in file order.
    model : {"ideal", "servo", "full"}, optional
        Default: :func:`~tuner.model.closed_loop.default_model` of the rig.

    Returns
    -------
    StabilityReport
        ``stable`` (Hurwitz), each condition's value, the characteristic polynomial, the poles
        [1/s], spectral abscissa [1/s], minimum damping ratio and advice.
    """
    model = model or default_model(lin)
    check_gain_magnitude(gains)
    if len(gains.kp) != lin.n_balls or len(gains.kd) != lin.n_balls:
        raise GainsError("api", "gains", f"must have {lin.n_balls} kp and kd values", len(gains.kp))
    if model == "discrete":
        _check_model(lin, model)
        return analyse_discrete(lin, gains)
    basis = closed_loop_basis(lin, model)
    c = basis.coefficients(gains.vector[None, :])[0]
    conds = hurwitz_conditions(c)
    stable = all(x.ok for x in conds)
    poles = np.linalg.eigvals(closed_loop_matrix(lin, gains, model))
    poles = poles[np.lexsort((poles.imag, poles.real))]
    return StabilityReport(model=model, at=lin.op.at, gains=gains, stable=stable,
                           eig_stable=bool(spectral_abscissa(poles) < 0), conditions=tuple(conds), coefficients=c,
                           poles=poles, spectral_abscissa=spectral_abscissa(poles), min_damping=min_damping(poles),
                           advice=tuple(_advice(lin, model, conds, gains)))


# ---------------------------------------------------------------- the sampled loop (tuner.model.discrete)
_COMPILED_FROM = 1 << 13      # batches this large go to the compiled kernel (smaller ones: no numba import)


def classify_discrete(basis: _sampled.DiscreteBasis, K: np.ndarray, chunk: int = 1 << 13,
                      engine: str = "auto") -> np.ndarray:
    """Stable (every |z| < e^{−αT}) or not, for a batch of gain vectors K (M, 2N).

    The leading coefficient must be positive (else a root is at or beyond z = −1), and the Routh
    recursion of the normalised rows (:func:`tuner.analysis.routh.routh_stable_rows`) must pass; a zero
    pivot gives inf/NaN, which counts as not stable.

    ``engine``: "numpy" (vectorised over chunks of ``chunk`` points), "numba" (the compiled block-by-block
    loop of :mod:`tuner.analysis.routhkernel`: the same arithmetic, fused, about 2× faster) or
    "auto" (numba for batches of 8192 points or more).
    """
    K = np.atleast_2d(np.asarray(K, dtype=float))
    if engine not in ("auto", "numpy", "numba"):
        raise TunerInputError("api", "engine", "must be one of auto, numpy, numba", engine)
    if engine == "numba" or (engine == "auto" and K.shape[0] >= _COMPILED_FROM):
        from .routhkernel import stable_rows
        return stable_rows(basis.Q.T, basis.p0, K)
    Qt = np.ascontiguousarray(basis.Q.T)
    p = basis.p0[:, None]
    out = np.empty(K.shape[0], dtype=bool)
    with _one_blas_thread(), np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for s in range(0, K.shape[0], chunk):
            C = Qt @ K[s:s + chunk].T
            C += p
            # no positivity pre-filter: compacting the passing columns costs more than the recursion saves
            C[1:] /= C[0]
            out[s:s + chunk] = (C[0] > 0) & routh_stable_rows(C[1:])
    return out


def analyse_discrete(lin: LinearModel, gains: Gains) -> StabilityReport:
    """The :class:`~tuner.stability.StabilityReport` of the sampled loop.

    ``conditions`` are the Routh/Hurwitz conditions of the w-polynomial (its leading coefficient,
    then those of the normalised polynomial); ``poles`` are s = ln(z)/T [1/s] of the eigenvalues of
    Φ; the z-plane poles and the verdict from them are in ``robustness``-style extra JSON keys.
    """
    check_gain_magnitude(gains)
    basis = _sampled.discrete_basis(lin)
    T = basis.sample_time_s
    c = basis.coefficients(np.asarray(gains.vector, float)[None, :])[0]
    lead = float(c[0])
    conds = [Condition("w_lead", lead, bool(lead > 0), "leading coefficient of the bilinear image P(w) (zero: a "
                       "pole at z = -1)")]
    if lead != 0:
        conds += [Condition(x.name, x.value, x.ok, x.meaning.replace("s^", "w^") + " of P(w)/P_lead")
                  for x in hurwitz_conditions(c / lead)]
    stable = all(x.ok for x in conds)
    z = _sampled.poles_z(lin, gains)
    s = _sampled.z_to_s(z, T)
    rate = _sampled.decay_rate(z, T)
    zmax = float(np.max(np.abs(z)))
    if stable:
        advice = ["every root of the sampled loop lies inside the unit circle: the discrete closed loop is stable"]
    else:
        # the failed w-plane conditions and, for N = 2 without damping, the ideal-actuator conditions that fail
        advice = _advice(lin, _sampled.MODEL, conds, gains)
        advice.append(f"largest |z| = {zmax:.9g} >= 1: the sampled loop is unstable")
    extra = {"z_poles": [[float(p.real), float(p.imag)] for p in z], "max_abs_z": zmax,
             "sample_time_s": T, "decay_rate_1_s": rate,
             "pole_map": "poles are s = ln(z)/T of the z-plane eigenvalues; spectral_abscissa = ln(max|z|)/T",
             "bilinear_polynomial": {"variable": "w [1/s], z = (1 + w T/2)/(1 - w T/2)",
                                     "coefficients": [float(x) for x in c]}}
    return StabilityReport(model=_sampled.MODEL, at=lin.op.at, gains=gains, stable=stable, eig_stable=bool(zmax < 1),
                           conditions=tuple(conds), coefficients=c, poles=s, spectral_abscissa=-rate,
                           min_damping=_sampled.min_damping(z, T), advice=tuple(advice), robustness=extra)
