"""Closed-loop stability: characteristic polynomial, Hurwitz conditions, vectorised classification.

Control law (paper eq. 21, generalised to N balls)::

    Δθ_ref = −Σ_j (kp_j z_j + kd_j ż_j)

Closed-loop polynomial. With D_j(s) = s² + γ_j s − a_j, D = Π_j D_j,
M_j = Π_{i≠j} D_i, the actuator n_a/d_a (ideal: 1; servo: (kd3 s + kp3)/(J s² +
kd3 s + kp3), or kp3/(…) with derivative on the measurement), the derivative
filter s/(τ s + 1) and a first-order Padé model (1 − sT_d/2)/(1 + sT_d/2) of the
delay T_d, the loop 1 + Σ_j C_j(s) G_a(s) b_j / D_j(s) = 0 becomes::

    p(s) = d_a (τs + 1)(1 + sT_d/2) D(s)
           + n_a (1 − sT_d/2) Σ_j b_j [kp_j (τs + 1) + kd_j s] M_j(s)

which is affine in the gains: p = p0 + Σ_k K_k q_k. Every batch computation
below uses that structure (one matrix product per batch).

Stability verdict: Hurwitz's criterion. For the monic p(s) = s^n + c1 s^{n−1}
+ … + cn, the loop is stable iff every coefficient and every Hurwitz
determinant Δ_2 … Δ_{n−1} is positive. Δ_k is evaluated as a product of the
Routh array's first column (Δ_k = r_1 ⋯ r_k), which is also the vectorised
classifier.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .errors import GainsError, TunerInputError
from .plant import LinearModel, servo_realisation

__all__ = [
    "MODELS", "Gains", "parse_gains", "default_model", "ClosedLoopBasis", "closed_loop_basis",
    "closed_loop_matrix", "hurwitz_conditions", "Condition", "StabilityReport", "analyse", "classify",
    "routh_first_column", "n2_ideal_conditions", "spectral_abscissa", "min_damping",
]

MODELS = ("ideal", "servo", "full", "discrete")


@dataclass(frozen=True)
class Gains:
    """PD gains in file order. kp [rad/m], kd [rad·s/m]; Δθ = −Σ (kp_j z_j + kd_j ż_j)."""

    kp: tuple[float, ...]
    kd: tuple[float, ...]

    @property
    def vector(self) -> np.ndarray:
        """[kp1, kd1, kp2, kd2, …]."""
        return np.ravel(np.column_stack([self.kp, self.kd]))

    @classmethod
    def from_vector(cls, v: Sequence[float]) -> "Gains":
        v = np.asarray(v, dtype=float)
        return cls(kp=tuple(float(x) for x in v[0::2]), kd=tuple(float(x) for x in v[1::2]))

    def as_dict(self, names: Sequence[str]) -> dict:
        return {n: {"kp_rad_per_m": p, "kd_rad_s_per_m": d} for n, p, d in zip(names, self.kp, self.kd)}


def parse_gains(text: str, n_balls: int, source: str = "--gains") -> Gains:
    """Parse ``"kp1,kd1,kp2,kd2,…"`` (SI: rad/m, rad·s/m)."""
    parts = [p.strip() for p in str(text).replace(";", ",").split(",") if p.strip() != ""]
    if len(parts) != 2 * n_balls:
        raise GainsError(source, "gains", f"must have {2 * n_balls} numbers (kp1,kd1,…,kp{n_balls},kd{n_balls}) "
                         f"for {n_balls} ball(s)", f"{len(parts)} number(s): {text!r}", show_value=True)
    vals = []
    for i, p in enumerate(parts):
        name = f"{'kp' if i % 2 == 0 else 'kd'}{i // 2 + 1}"
        try:
            x = float(p.replace("_", ""))
        except ValueError:
            raise GainsError(source, name, "must be a number", p) from None
        if not math.isfinite(x):
            raise GainsError(source, name, "must be finite", p)
        vals.append(x)
    return check_gain_magnitude(Gains.from_vector(vals), source)


def check_gain_magnitude(gains: Gains, source: str = "gains") -> Gains:
    """Refuse a gain beyond ``limits.MAX_GAIN`` in magnitude (its polynomial would overflow); return the gains."""
    from . import limits

    for i, x in enumerate(gains.vector):
        if not abs(x) <= limits.MAX_GAIN:
            raise GainsError(source, f"{'kp' if i % 2 == 0 else 'kd'}{i // 2 + 1}",
                             f"must be at most {limits.MAX_GAIN:g} in magnitude (rad/m, rad·s/m)", float(x))
    return gains


def default_model(lin_or_rig) -> str:
    """The model every command uses when none is asked for (one rule, one verdict).

    The parameter file's ``tuning.model`` when it names one, else the richest model the file
    supports: ``discrete`` (the sampled loop; it needs the servo section too) with a controller
    section, ``servo`` with a servo section, else ``ideal``.
    Accepts a :class:`~tuner.plant.LinearModel` or a :class:`~tuner.rig.Rig`.
    """
    rig = getattr(lin_or_rig, "rig", lin_or_rig)
    tuning = getattr(rig, "tuning", None)
    if tuning is not None and tuning.model:
        return tuning.model
    if rig.controller is not None:
        return "discrete"
    return "servo" if rig.servo is not None else "ideal"


def _check_model(lin: LinearModel, model: str) -> None:
    if model not in MODELS:
        raise TunerInputError("--model", "model", f"must be one of {', '.join(MODELS)}", model)
    if model == "discrete":     # the sampled loop (tuner.discrete)
        from .discrete import check_discrete
        check_discrete(lin)
    if model == "servo" and lin.rig.servo is None:
        raise TunerInputError(lin.rig.source, "servo", "is required for --model servo (the file has no servo "
                              "section)", show_value=False)
    if model == "full" and lin.rig.servo is None:
        raise TunerInputError(lin.rig.source, "servo", "is required for --model full (the full model is the servo "
                              "model plus the derivative filter and the sampling delay; the file has no servo "
                              "section)", show_value=False)
    if model == "full" and lin.rig.controller is None:
        raise TunerInputError(lin.rig.source, "controller", "is required for --model full (sample time, "
                              "derivative filter)", show_value=False)


def _delay_s(lin: LinearModel) -> float:
    c = lin.rig.controller
    return c.sample_time_s * (0.5 + c.computation_delay_samples)  # ZOH ≈ T/2, plus the computation delay


@dataclass(frozen=True)
class ClosedLoopBasis:
    """p(s; K) = p0(s) + Σ_k K_k q_k(s), monic, coefficients in descending powers.

    p0 : (n+1,), Q : (2N, n+1) with rows in gain order kp1, kd1, kp2, kd2, …
    """

    model: str
    p0: np.ndarray
    Q: np.ndarray

    @property
    def degree(self) -> int:
        return len(self.p0) - 1

    def coefficients(self, K: np.ndarray) -> np.ndarray:
        """Coefficients for a batch of gain vectors K (M, 2N) → (M, n+1)."""
        return self.p0 + np.asarray(K, dtype=float) @ self.Q


def _pad(p: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([np.zeros(n - len(p)), p])


def closed_loop_basis(lin: LinearModel, model: str = "ideal") -> ClosedLoopBasis:
    """The affine-in-gains closed-loop polynomial for ``model`` (see module docstring).

    ``discrete``: a :class:`tuner.discrete.DiscreteBasis` in the bilinear variable w (not monic in the
    gains; :func:`classify` and :func:`analyse` dispatch on it).
    """
    _check_model(lin, model)
    if model == "discrete":
        from .discrete import discrete_basis
        return discrete_basis(lin)
    Ds = [np.array([1.0, g, -a]) for a, g in zip(lin.a, lin.gamma)]
    D = np.array([1.0])
    for d in Ds:
        D = np.polymul(D, d)
    Ms = []
    for j in range(lin.n_balls):
        M = np.array([1.0])
        for i, d in enumerate(Ds):
            if i != j:
                M = np.polymul(M, d)
        Ms.append(M)
    n_a, d_a = np.array([1.0]), np.array([1.0])
    filt, lead, lag = np.array([1.0]), np.array([1.0]), np.array([1.0])
    if model in ("servo", "full") and lin.rig.servo is not None:
        sv = lin.rig.servo
        J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
        d_a = np.array([1.0, kd3 / J, kp3 / J])
        n_a = np.array([kd3 / J, kp3 / J]) if sv.derivative_on == "error" else np.array([kp3 / J])
    if model == "full":
        tau = lin.rig.controller.derivative_filter_s
        if tau > 0:
            filt = np.array([tau, 1.0])
        td = _delay_s(lin)
        lead, lag = np.array([-td / 2, 1.0]), np.array([td / 2, 1.0])
    p0 = np.polymul(np.polymul(np.polymul(d_a, filt), lag), D)
    common = np.polymul(n_a, lead)
    rows = []
    for j in range(lin.n_balls):
        rows.append(lin.b[j] * np.polymul(np.polymul(common, filt), Ms[j]))
        rows.append(lin.b[j] * np.polymul(np.polymul(common, [1.0, 0.0]), Ms[j]))
    n = len(p0)
    Q = np.array([_pad(np.trim_zeros(r, "f") if np.any(r) else np.zeros(1), n) for r in rows])
    lc = p0[0]
    return ClosedLoopBasis(model=model, p0=p0 / lc, Q=Q / lc)


def closed_loop_matrix(lin: LinearModel, gains: Gains, model: str = "ideal") -> np.ndarray:
    """State matrix of the closed loop, assembled block by block (independent of the polynomial).

    States: balls [z_j, ż_j]; servo (θ, ξ) (see :meth:`LinearModel.statespace`);
    for ``full``: the Padé delay state, then the derivative-filter state.
    """
    _check_model(lin, model)
    if model == "discrete":
        raise TunerInputError("api", "model", "closed_loop_matrix is the continuous loop; the sampled loop's "
                              "transition matrix is tuner.discrete.closed_loop_matrix (its poles are z, not s)",
                              model)
    N = lin.n_balls
    kp, kd = np.asarray(gains.kp, float), np.asarray(gains.kd, float)
    A, B = lin.A, lin.B
    has_servo = model in ("servo", "full") and lin.rig.servo is not None
    has_delay = model == "full"
    tau = lin.rig.controller.derivative_filter_s if model == "full" else 0.0
    has_filter = tau > 0
    n = 2 * N + 2 * has_servo + has_delay + has_filter
    i_s = 2 * N
    i_d = i_s + 2 * has_servo
    i_f = i_d + has_delay
    # w = −Σ kp z − Σ kd ż_est as a row over the state
    W = np.zeros(n)
    # The filter s/(τs + 1) is the same for every ball and linear, so one state f filtering
    # Σ_j kd_j z_j is a minimal realisation: τ ḟ = Σ kd_j z_j − f, D-term = (Σ kd_j z_j − f)/τ.
    for j in range(N):
        W[2 * j] -= kp[j]
        if has_filter:
            W[2 * j] -= kd[j] / tau
        else:
            W[2 * j + 1] -= kd[j]
    if has_filter:
        W[i_f] += 1.0 / tau
    # v = delayed w
    if has_delay:
        td = _delay_s(lin)
        V = -W.copy()
        V[i_d] += 2.0
    else:
        V = W
    Acl = np.zeros((n, n))
    Acl[:2 * N, :2 * N] = A
    if has_servo:
        As, Bs, Cs = servo_realisation(lin.rig)
        Acl[:2 * N, i_s:i_s + 2] += B @ Cs
        Acl[i_s:i_s + 2, i_s:i_s + 2] += As
        Acl[i_s:i_s + 2, :] += Bs @ V[None, :]
    else:
        Acl[:2 * N, :] += B @ V[None, :]
    if has_delay:
        Acl[i_d, :] += (2.0 / td) * W
        Acl[i_d, i_d] -= 2.0 / td
    if has_filter:
        for j in range(N):
            Acl[i_f, 2 * j] += kd[j] / tau
        Acl[i_f, i_f] -= 1.0 / tau
    return Acl


def routh_first_column(c: np.ndarray) -> np.ndarray:
    """First column r_1 … r_n of the Routh array for monic coefficient rows c (M, n+1).

    r_1 = c_1 and r_k = Δ_k/Δ_{k−1}. A zero pivot yields ±inf or NaN in the
    entries after it; callers treat anything not > 0 as a failed condition.
    """
    c = np.atleast_2d(np.asarray(c, dtype=float))
    M, n1 = c.shape
    n = n1 - 1
    prev = c[:, 0::2].copy()   # row s^n: c0, c2, c4, …
    cur = c[:, 1::2].copy()    # row s^{n−1}: c1, c3, …
    width = prev.shape[1]
    cur = np.concatenate([cur, np.zeros((M, width - cur.shape[1]))], axis=1)
    out = np.empty((M, n))
    out[:, 0] = cur[:, 0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(1, n):
            piv = cur[:, :1]
            nxt = np.zeros_like(prev)
            nxt[:, :-1] = prev[:, 1:] - (prev[:, :1] / piv) * cur[:, 1:]
            prev, cur = cur, nxt
            out[:, k] = cur[:, 0]
    return out


def _routh_stable_rows(C: np.ndarray) -> np.ndarray:
    """Routh test on coefficient rows C (n, m) = c1 … cn of monic polynomials; True where stable.

    Row-major layout: every Routh entry is one contiguous 1-D array, so each step is a
    handful of cache-resident vector operations (about 20× faster than column slices).
    """
    n, m = C.shape
    prev = [np.ones(m)] + [C[k] for k in range(1, n, 2)]   # row s^n:     1, c2, c4, …
    cur = [C[k] for k in range(0, n, 2)]                   # row s^{n−1}: c1, c3, …
    ok = cur[0] > 0
    for _ in range(1, n):
        f = prev[0] / cur[0]
        nxt = [prev[i] - f * cur[i] if i < len(cur) else prev[i] for i in range(1, len(prev))]
        if not nxt:
            break
        prev, cur = cur, nxt
        ok &= cur[0] > 0
    return ok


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
    """Stable (True) or not, for a batch of gain vectors K (M, 2N).

    Chunked (memory bounded by ``chunk``, independent of M), optionally spread over
    ``threads`` worker threads (numpy releases the GIL in its vector kernels). Points
    with a non-positive coefficient are rejected before the Routh recursion (a
    necessary condition). NaN in a Routh entry (a zero pivot) counts as not stable.
    BLAS runs single-threaded inside (see :func:`_one_blas_thread`).
    """
    if getattr(basis, "model", None) == "discrete":
        from .discrete import classify as classify_discrete
        return classify_discrete(basis, K, min(chunk, 1 << 13))   # its rows fit the cache best at 8192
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
                res[idx] = _routh_stable_rows(np.ascontiguousarray(C[:, idx]))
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


def spectral_abscissa(poles: np.ndarray) -> float:
    """max Re(λ) [1/s]."""
    return float(np.max(np.real(poles)))


def min_damping(poles: np.ndarray) -> float:
    """min over poles of ζ = −Re λ / |λ| (1 for a pole at the origin is not defined: treated as 0)."""
    p = np.asarray(poles)
    mag = np.abs(p)
    z = np.where(mag > 0, -np.real(p) / np.where(mag > 0, mag, 1.0), 0.0)
    return float(np.min(z))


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
        Condition("kd_ratio<1", float(1 - ratio), bool(ratio < 1), f"-b{S}kd{S}/(b{L}kd{L}) < 1 (c1 > 0, coefficient of s³)"),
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
    """Hurwitz verdict, named conditions, poles (eigenvalues of the assembled closed loop) and advice."""
    model = model or default_model(lin)
    check_gain_magnitude(gains)
    if len(gains.kp) != lin.n_balls or len(gains.kd) != lin.n_balls:
        raise GainsError("api", "gains", f"must have {lin.n_balls} kp and kd values", len(gains.kp))
    if model == "discrete":
        _check_model(lin, model)
        from .discrete import analyse as analyse_discrete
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
