"""The sampled-data ``discrete`` model: the loop the rig runs, sample by sample.

**Plant.** Balls and servo from θ_ref to z (``LinearModel.A``, :func:`tuner.plant.servo_realisation`),
x' = A_c x + B_c θ_ref, discretised exactly for a zero-order hold at the controller's sample time T
(matrix exponential of the augmented matrix): x[k+1] = A_d x[k] + B_d θ_ref[k]. With the PD3
derivative on the error the servo state is ξ = θ̇ − (kd3/J)θ_ref, so the staircase command enters
without impulses and the hold is exact (θ̇ jumps by (kd3/J)Δθ_ref at each sample, as in
:mod:`tuner.simulate`).

**Controller** (:class:`tuner.controller.RigController`), per ball j, a = τ/(τ+T), b = 1/(τ+T)::

    v_j[k] = a v_j[k−1] + b (z_j[k] − z_j[k−1]),   u[k] = −Σ_j (kp_j z_j[k] + kd_j v_j[k]),
    θ_ref[k] = u[k − D]   (D = computation delay, 0 or 1)

The filter is the same for every ball, so one state carries it: with s[k] = Σ kd_j z_j[k] and
q[k] = a V[k−1] − b s[k−1] (V = Σ kd_j v_j), V[k] = q[k] + b s[k] and
q[k+1] = a q[k] − b(1 − a) s[k]. The closed loop has the states [x (2N+2), q, pending (D)], order
n = 2N + 3 + D (:func:`closed_loop_matrix`). The first-sample rule (z[−1] = z[0]) and the initial
pending command θ0 set the initial state only: they do not move the poles.

**Characteristic polynomial.** With d(z) = det(zI − A_d), n_j(z) = C_j adj(zI − A_d) B_d::

    p(z) = z^D (z − a) d(z) + Σ_j [kp_j (z − a) + kd_j b (z − 1)] n_j(z)

affine in the gains. At T = 0.1 ms every root lies within 0.1 of z = 1 and the coefficients of p(z)
are too ill-conditioned to carry them. The basis is therefore written in the bilinear (Tustin)
variable w [1/s], z = (1 + wT/2)/(1 − wT/2) — an exact change of variable, not an approximation:
P(w) = (1 − wT/2)^n p(z(w)) has the roots w_i = (2/T)(z_i − 1)/(z_i + 1), |z_i| < 1 ⟺ Re w_i < 0, and
its coefficients are as well conditioned as those of the continuous models. The leading coefficient
of P is (−T/2)^n p(−1)·(−1)^n up to a positive factor; it depends on the gains, so P is not monic:
a root reaches z = −1 (w = ∞) where it vanishes. Stability: the leading coefficient and every Routh
entry of P/P_lead are positive (the existing Routh core, :func:`_routh_stable_rows`).

**D-regions.** |z| < r = e^{−αT} (decay rate α): the same construction on p(r z'), i.e. with A_d/r,
a/r, 1/r (:func:`discrete_basis` ``decay_rate``), exact. Damping and natural frequency of a z-pole
are those of s = ln(z)/T (principal branch).

Reported figures: decay = −ln(max|z|)/T [1/s], spectral abscissa = −decay, damping = min ζ(ln z/T).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .errors import TunerInputError
from .plant import LinearModel, servo_realisation

__all__ = ["MODEL", "DiscreteBasis", "check_discrete", "sampled_plant", "discrete_basis", "closed_loop_matrix",
           "closed_loop_matrices", "classify", "poles_z", "z_to_s", "decay_rate", "min_damping", "analyse",
           "loop_statespace", "margins", "max_sample_time"]

MODEL = "discrete"


def check_discrete(lin: LinearModel) -> None:
    """Refuse the discrete model on a file without the servo or the controller section (exit 2)."""
    rig = lin.rig
    if rig.controller is None:
        raise TunerInputError(rig.source, "controller", "is required for --model discrete (sample time, derivative "
                              "filter, computation delay; the file has no controller section)", show_value=False)
    if rig.servo is None:
        raise TunerInputError(rig.source, "servo", "is required for --model discrete (the sampled loop holds the "
                              "command into the servo; the file has no servo section)", show_value=False)
    c = rig.controller
    if not (math.isfinite(c.sample_time_s) and c.sample_time_s > 0):
        raise TunerInputError(rig.source, "controller.sample_time_s", "must be > 0 s", c.sample_time_s)
    if not (math.isfinite(c.derivative_filter_s) and c.derivative_filter_s >= 0):
        raise TunerInputError(rig.source, "controller.derivative_filter_s", "must be >= 0 s", c.derivative_filter_s)
    if c.computation_delay_samples not in (0, 1) or isinstance(c.computation_delay_samples, bool):
        raise TunerInputError(rig.source, "controller.computation_delay_samples", "must be 0 or 1 (samples)",
                              c.computation_delay_samples)


def _params(lin: LinearModel, sample_time_s: float | None, derivative_filter_s: float | None,
            delay: int | None) -> tuple[float, float, int]:
    check_discrete(lin)
    c = lin.rig.controller
    T = c.sample_time_s if sample_time_s is None else float(sample_time_s)
    tau = c.derivative_filter_s if derivative_filter_s is None else float(derivative_filter_s)
    D = c.computation_delay_samples if delay is None else int(delay)
    if not (math.isfinite(T) and T > 0):
        raise TunerInputError("api", "sample_time_s", "must be > 0 s", T)
    if not (math.isfinite(tau) and tau >= 0):
        raise TunerInputError("api", "derivative_filter_s", "must be >= 0 s", tau)
    if D not in (0, 1):
        raise TunerInputError("api", "computation_delay_samples", "must be 0 or 1 (samples)", D)
    return T, tau, D


def sampled_plant(lin: LinearModel, sample_time_s: float, forces: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_d, B_d, C_z): balls + servo from θ_ref to z, exact zero-order hold at T (state [z, ż, …, θ, ξ]).

    ``forces``: B_d has N more columns, a held external force f_j [N] on each ball (m_j z̈_j = … + f_j).
    """
    from scipy.linalg import expm

    As, Bs, Cs = servo_realisation(lin.rig)
    N = lin.n_balls
    n = 2 * N
    m = n + 2
    k = 1 + (N if forces else 0)
    M = np.zeros((m + k, m + k))
    M[:n, :n] = lin.A
    M[:n, n:m] = lin.B @ Cs
    M[n:m, n:m] = As
    M[n:m, m] = Bs[:, 0]
    if forces:
        for j, ball in enumerate(lin.rig.balls):
            M[2 * j + 1, m + 1 + j] = 1.0 / ball.mass_kg
    E = expm(M * sample_time_s)
    Cz = np.zeros((N, m))
    Cz[np.arange(N), 2 * np.arange(N)] = 1.0
    return E[:m, :m], E[:m, m:], Cz


@dataclass(frozen=True)
class DiscreteBasis:
    """P(w; K) = p0(w) + Σ_k K_k q_k(w) in the bilinear variable w [1/s], descending powers.

    p0 is monic; the rows of Q (gain order kp1, kd1, …) have a leading entry too, so P is monic only at
    K = 0. Roots: z = r (1 + wT/2)/(1 − wT/2), r = e^{−αT} (``decay_rate`` α; r = 1 for plain stability).
    """

    model: str
    p0: np.ndarray
    Q: np.ndarray
    sample_time_s: float
    decay_rate: float = 0.0

    @property
    def degree(self) -> int:
        return len(self.p0) - 1

    def coefficients(self, K: np.ndarray) -> np.ndarray:
        return self.p0 + np.asarray(K, dtype=float) @ self.Q

    def z_roots(self, K: np.ndarray) -> np.ndarray:
        """z-plane roots for one gain vector, from the w-polynomial."""
        w = np.roots(self.coefficients(np.asarray(K, float)[None, :])[0])
        h = self.sample_time_s / 2
        return math.exp(-self.decay_rate * self.sample_time_s) * (1 + h * w) / (1 - h * w)


def _lin(h: float, c1: float, c0: float) -> np.ndarray:
    """(1 + hw)·c1 − (1 − hw)·c0 as [coefficient of w, constant]."""
    return np.array([h * (c1 + c0), c1 - c0])


def discrete_basis(lin: LinearModel, *, decay_rate: float = 0.0, sample_time_s: float | None = None,
                   derivative_filter_s: float | None = None, delay: int | None = None) -> DiscreteBasis:
    """The affine-in-gains characteristic polynomial of the sampled loop in w (module docstring).

    ``decay_rate`` α > 0 gives the polynomial of p(e^{−αT} z'): stable in w iff every z-pole has
    |z| < e^{−αT}, i.e. the equivalent continuous decay rate exceeds α. Sample time, filter and
    delay default to the file's controller section.
    """
    from scipy.signal import ss2tf

    T, tau, D = _params(lin, sample_time_s, derivative_filter_s, delay)
    r = math.exp(-float(decay_rate) * T)
    h = T / 2
    Ad, Bd, Cz = sampled_plant(lin, T)
    Ad = Ad / r
    m = Ad.shape[0]
    a, b = tau / (tau + T), 1.0 / (tau + T)
    W = np.eye(m) + Ad
    Aw = np.linalg.solve(W, Ad - np.eye(m)) / h           # Cayley transform: eigenvalues (2/T) tanh(λT/2)
    Bw = np.linalg.solve(h * W, Bd)
    nums, chi = ss2tf(Aw, Bw, Cz, np.zeros((lin.n_balls, 1)))
    chi = np.real(chi)
    nums = np.real(np.atleast_2d(nums))
    one_plus = np.array([h, 1.0])                         # (1 + hw)
    one_minus = np.array([-h, 1.0])                       # (1 − hw)
    ctl_kp = _lin(h, 1.0, a / r)                          # (1 − hw)(z' − a/r)
    ctl_kd = b * _lin(h, 1.0, 1.0 / r)                    # (1 − hw)·b(z' − 1/r)
    first = r ** (D + 1) * np.polymul(ctl_kp, chi)
    for _ in range(D):
        first = np.polymul(first, one_plus)
    tail = one_minus
    for _ in range(D):
        tail = np.polymul(tail, one_minus)                # (1 − hw)^(D+1)
    n1 = len(first)
    rows = []
    for j in range(lin.n_balls):
        nj = np.polymul(tail, nums[j])
        for ctl in (ctl_kp, ctl_kd):
            q = np.polymul(ctl, nj)
            rows.append(np.concatenate([np.zeros(n1 - len(q)), q])[-n1:])
    Q = np.array(rows)
    lead = first[0]
    return DiscreteBasis(model=MODEL, p0=first / lead, Q=Q / lead, sample_time_s=T, decay_rate=float(decay_rate))


def _loop_blocks(lin: LinearModel, T: float, tau: float, D: int):
    """Open-loop pieces: the state w = [x, q, pending], its update without the command, and how the gains act."""
    Ad, Bd, Cz = sampled_plant(lin, T)
    m = Ad.shape[0]
    N = lin.n_balls
    a, b = tau / (tau + T), 1.0 / (tau + T)
    n = m + 1 + D
    iq = m
    Phi0 = np.zeros((n, n))
    Phi0[:m, :m] = Ad
    Phi0[iq, iq] = a
    # the command u[k] = −(kp + b kd)·z − (gain-free) q, and q[k+1] = a q − b(1 − a) kd·z
    col_u = np.zeros(n)          # where u[k] enters the next state
    if D:
        Phi0[:m, m + 1] = Bd[:, 0]
        col_u[m + 1] = 1.0
    else:
        col_u[:m] = Bd[:, 0]
    # state rows of the gain terms: u = −Σ_k K_k r_k·w − q  (r_kp_j = Cz_j, r_kd_j = b Cz_j)
    Rrows = np.zeros((2 * N, n))
    Qrows = np.zeros((2 * N, n))    # q[k+1] gets −b(1 − a) kd_j z_j
    for j in range(N):
        Rrows[2 * j, :m] = Cz[j]
        Rrows[2 * j + 1, :m] = b * Cz[j]
        Qrows[2 * j + 1, :m] = -b * (1 - a) * Cz[j]
    Phi0[:, iq] -= col_u          # the −q in u
    return Phi0, col_u, Rrows, Qrows, iq


def closed_loop_matrices(lin: LinearModel, K: np.ndarray, *, sample_time_s: float | None = None,
                         derivative_filter_s: float | None = None, delay: int | None = None) -> np.ndarray:
    """Closed-loop transition matrices Φ(K) (M, n, n) for gain vectors K (M, 2N): w[k+1] = Φ w[k]."""
    T, tau, D = _params(lin, sample_time_s, derivative_filter_s, delay)
    Phi0, col_u, R, Qr, iq = _loop_blocks(lin, T, tau, D)
    K = np.atleast_2d(np.asarray(K, float))
    gain_row = K @ R                                       # (M, n): u = −gain_row·w − q
    out = np.broadcast_to(Phi0, (K.shape[0],) + Phi0.shape).copy()
    out -= col_u[None, :, None] * gain_row[:, None, :]
    out[:, iq, :] += K @ Qr
    return out


def closed_loop_matrix(lin: LinearModel, gains, **kw) -> np.ndarray:
    """Φ for one :class:`~tuner.stability.Gains` (see :func:`closed_loop_matrices`)."""
    return closed_loop_matrices(lin, np.asarray(gains.vector, float)[None, :], **kw)[0]


def classify(basis: DiscreteBasis, K: np.ndarray, chunk: int = 1 << 13) -> np.ndarray:
    """Stable (every |z| < e^{−αT}) or not, for a batch of gain vectors K (M, 2N); vectorised.

    The leading coefficient must be positive (else a root is at or beyond z = −1), and the Routh
    recursion of the normalised rows (:func:`tuner.stability._routh_stable_rows`) must pass; a zero
    pivot gives inf/NaN, which counts as not stable.
    """
    from .stability import _one_blas_thread, _routh_stable_rows

    K = np.atleast_2d(np.asarray(K, dtype=float))
    Qt = np.ascontiguousarray(basis.Q.T)
    p = basis.p0[:, None]
    out = np.empty(K.shape[0], dtype=bool)
    with _one_blas_thread(), np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for s in range(0, K.shape[0], chunk):
            C = Qt @ K[s:s + chunk].T
            C += p
            # no positivity pre-filter: compacting the passing columns costs more than the recursion saves
            C[1:] /= C[0]
            out[s:s + chunk] = (C[0] > 0) & _routh_stable_rows(C[1:])
    return out


def poles_z(lin: LinearModel, gains, **kw) -> np.ndarray:
    """z-plane closed-loop poles: eigenvalues of Φ, sorted by |z| then angle."""
    z = np.linalg.eigvals(closed_loop_matrix(lin, gains, **kw))
    return z[np.lexsort((np.angle(z), np.abs(z)))]


def z_to_s(z: np.ndarray, sample_time_s: float) -> np.ndarray:
    """Equivalent continuous poles s = ln(z)/T (principal branch) [1/s]."""
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(z, complex)) / sample_time_s


def decay_rate(z: np.ndarray, sample_time_s: float) -> float:
    """−ln(max|z|)/T [1/s]: the equivalent continuous decay rate (negative when unstable)."""
    with np.errstate(divide="ignore"):
        return float(-math.log(float(np.max(np.abs(z)))) / sample_time_s) if np.max(np.abs(z)) > 0 else math.inf


def min_damping(z: np.ndarray, sample_time_s: float) -> float:
    """min ζ over the poles mapped by s = ln(z)/T (a pole at z = 0 counts as ζ = 1)."""
    from .stability import min_damping as md

    z = np.asarray(z, complex)
    z = z[np.abs(z) > 0]
    return md(z_to_s(z, sample_time_s)) if z.size else 1.0


def analyse(lin: LinearModel, gains):
    """The :class:`~tuner.stability.StabilityReport` of the sampled loop.

    ``conditions`` are the Routh/Hurwitz conditions of the w-polynomial (its leading coefficient,
    then those of the normalised polynomial); ``poles`` are s = ln(z)/T [1/s] of the eigenvalues of
    Φ; the z-plane poles and the verdict from them are in ``robustness``-style extra JSON keys.
    """
    from .stability import Condition, StabilityReport, check_gain_magnitude, hurwitz_conditions

    check_gain_magnitude(gains)
    basis = discrete_basis(lin)
    T = basis.sample_time_s
    c = basis.coefficients(np.asarray(gains.vector, float)[None, :])[0]
    lead = float(c[0])
    conds = [Condition("w_lead", lead, bool(lead > 0), "leading coefficient of the bilinear image P(w) (zero: a "
                       "pole at z = -1)")]
    if lead != 0:
        conds += [Condition(x.name, x.value, x.ok, x.meaning.replace("s^", "w^") + " of P(w)/P_lead")
                  for x in hurwitz_conditions(c / lead)]
    stable = all(x.ok for x in conds)
    z = poles_z(lin, gains)
    s = z_to_s(z, T)
    rate = decay_rate(z, T)
    zmax = float(np.max(np.abs(z)))
    if stable:
        advice = ["every root of the sampled loop lies inside the unit circle: the discrete closed loop is stable"]
    else:
        advice = [f"{x.name} = {x.value:.6g} must be > 0 ({x.meaning})" for x in conds if not x.ok]
        advice.append(f"largest |z| = {zmax:.9g} >= 1: the sampled loop is unstable")
    extra = {"z_poles": [[float(p.real), float(p.imag)] for p in z], "max_abs_z": zmax,
             "sample_time_s": T, "decay_rate_1_s": rate,
             "pole_map": "poles are s = ln(z)/T of the z-plane eigenvalues; spectral_abscissa = ln(max|z|)/T",
             "bilinear_polynomial": {"variable": "w [1/s], z = (1 + w T/2)/(1 - w T/2)",
                                     "coefficients": [float(x) for x in c]}}
    return StabilityReport(model=MODEL, at=lin.op.at, gains=gains, stable=stable, eig_stable=bool(zmax < 1),
                           conditions=tuple(conds), coefficients=c, poles=s, spectral_abscissa=-rate,
                           min_damping=min_damping(z, T), advice=tuple(advice), robustness=extra)


def loop_statespace(lin: LinearModel, gains):
    """python-control discrete ``StateSpace`` (dt = T) of the loop broken at the command u[k].

    Input: the command entering the hold/delay; output: the controller's command −(its law), so that
    the closed loop is the unit negative feedback of this system (1 + L = 0).
    """
    import control

    T, tau, D = _params(lin, None, None, None)
    Phi0, col_u, R, Qr, iq = _loop_blocks(lin, T, tau, D)
    K = np.asarray(gains.vector, float)
    n = Phi0.shape[0]
    A = Phi0.copy()
    A[:, iq] += col_u                         # the open loop: u is the input, not −q
    A[iq, :] += K @ Qr
    B = col_u[:, None]
    Cl = (K @ R)[None, :].copy()
    Cl[0, iq] += 1.0                          # L's output: gain_row·w + q = −u_controller
    return control.ss(A, B, Cl, np.zeros((1, 1)), dt=T)


def margins(lin: LinearModel, gains) -> dict:
    """Loop margins of the sampled loop from python-control (``stability_margins``, ``disk_margins``)."""
    import control

    rep = analyse(lin, gains)
    if not rep.stable:
        return {"disk_margin": None, "gain_margin": None, "phase_margin_deg": None, "delay_margin_s": None,
                "sensitivity_peak": None, "reason": "the closed loop is unstable: margins are undefined"}
    L = loop_statespace(lin, gains)
    T = L.dt
    w = np.linspace(1e-3, math.pi / T, 40000)
    resp = L(np.exp(1j * w * T))
    Lw = np.ravel(resp)
    S = 1 / (1 + Lw)
    Tc = Lw * S
    with warnings.catch_warnings():     # its tf conversion of a fast-sampled loop warns; frd is used
        warnings.simplefilter("ignore")
        gm, pm, _, wpc, wgc, _ = control.stability_margins(L, method="frd")
    # gain margins as the factors (low, high) on L for which the loop stays stable (Jury/Routh on the basis)
    from .robustness import gain_margins

    basis = discrete_basis(lin)
    num = np.asarray(gains.vector, float) @ basis.Q
    lo, hi = gain_margins(num, basis.p0.copy())
    pm = None if not np.isfinite(pm) else float(pm)
    return {"disk_margin": float(2 / np.max(np.abs(S - Tc))), "sensitivity_peak": float(np.max(np.abs(S))),
            "phase_margin_deg": pm, "crossover_rad_s": None if not np.isfinite(wgc) else float(wgc),
            "delay_margin_s": None if pm is None or not wgc else float(math.radians(pm % 360.0) / wgc),
            "gain_margin": [lo, hi],
            "loop": "sampled loop broken at the command (python-control, dt = sample time); gain margins are factors "
                    "on L"}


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


# ---------------------------------------------------------------- D-regions for the factored NLP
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


# ---------------------------------------------------------------- results: Padé vs sampled, per design
def design_table(rig, designs, *, at: str = "equilibrium") -> list[dict]:
    """For each named design (``{name: Gains}``): decay and damping on ``full`` (Padé) and on the sampled
    loop, their difference, and the largest sample time it tolerates (:func:`max_sample_time`).

    Each row: ``design``, ``full`` and ``discrete`` as ``{"stable", "decay_rate_1_s", "min_damping"}``
    (eigenvalues; discrete: s = ln(z)/T), ``decay_difference_1_s`` (discrete − full), ``sample_time_s``
    (the file's) and ``max_sample_time_s`` (None: unstable already at 0.1 µs; 0.1 s: no limit found).
    For ``scripts/make_results.py`` (which writes the table; nothing is written here).
    """
    from .plant import linearise, operating_point
    from .stability import closed_loop_matrix, min_damping as md, spectral_abscissa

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
