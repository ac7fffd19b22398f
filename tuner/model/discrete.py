"""The sampled-data ``discrete`` model: the loop the rig runs, sample by sample.

This module holds the model (sampled plant, basis, Φ, z-plane figures); its verdicts are in
:mod:`tuner.analysis.stability` (``classify``/``analyse``), its margins in
:mod:`tuner.analysis.robustness`, the D-region conditions and the tolerated sample time in
:mod:`tuner.analysis.discrete`.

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

The ``pid`` structure adds the integrator state P[k] = Q[k−1] (:mod:`tuner.rigside.controller`): Q[k] =
P[k] + T Σ ki_j z_j[k] and u[k] gains −Q[k]; its integral gains ki_j are fixed (a design variable like τ), so
they enter Φ0 and p0, not the gain rows. Order n = 2N + 3 + D + 1.

**Characteristic polynomial.** With d(z) = det(zI − A_d), n_j(z) = C_j adj(zI − A_d) B_d::

    p(z) = z^D (z − a) d(z) + Σ_j [kp_j (z − a) + kd_j b (z − 1)] n_j(z)

and for the ``pid`` structure, with its controller term T ki_j z/(z − 1), everything times (z − 1)::

    p(z) = z^D (z − 1)(z − a) d(z) + Σ_j [kp_j (z − a)(z − 1) + kd_j b (z − 1)² + ki_j T z (z − a)] n_j(z)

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
from dataclasses import dataclass

import numpy as np

from ..errors import TunerInputError
from .plant import LinearModel, integral_gains, servo_realisation
from .poles import min_damping as _min_damping_s

__all__ = ["MODEL", "DiscreteBasis", "check_discrete", "sampled_plant", "discrete_basis", "closed_loop_matrix",
           "closed_loop_matrices", "poles_z", "z_to_s", "decay_rate", "min_damping", "loop_statespace"]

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
    assert c is not None          # check_discrete refused a file without it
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
    ki = integral_gains(lin)
    ctl_ki = None
    if ki is not None:                                    # the pid structure: everything times (z' − 1/r)
        ctl_i = _lin(h, 1.0, 1.0 / r)
        first = np.polymul(first, ctl_i)
        ctl_ki = T * np.polymul(one_plus, ctl_kp)         # (1 − hw)² T z'(z' − a/r)
        ctl_kp, ctl_kd = np.polymul(ctl_kp, ctl_i), np.polymul(ctl_kd, ctl_i)
    n1 = len(first)

    def row(ctl, nj):
        q = np.polymul(ctl, nj)
        return np.concatenate([np.zeros(n1 - len(q)), q])[-n1:]

    rows = []
    p0 = first.copy()
    for j in range(lin.n_balls):
        nj = np.polymul(tail, nums[j])
        for ctl in (ctl_kp, ctl_kd):
            rows.append(row(ctl, nj))
        if ki is not None:
            p0 = p0 + ki[j] * row(ctl_ki, nj)
    Q = np.array(rows)
    lead = first[0]
    return DiscreteBasis(model=MODEL, p0=p0 / lead, Q=Q / lead, sample_time_s=T, decay_rate=float(decay_rate))


def _loop_blocks(lin: LinearModel, T: float, tau: float, D: int):
    """Open-loop pieces: the state w = [x, q, pending (D), P (pid)], its update without the command, and how the
    gains act."""
    Ad, Bd, Cz = sampled_plant(lin, T)
    m = Ad.shape[0]
    N = lin.n_balls
    a, b = tau / (tau + T), 1.0 / (tau + T)
    ki = integral_gains(lin)
    n = m + 1 + D + (ki is not None)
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
    if ki is not None:            # u gets −Q[k] = −P[k] − T Σ ki_j z_j[k]; P[k+1] = Q[k]
        ip = n - 1
        krow = T * (ki @ Cz)
        Phi0[:, ip] -= col_u
        Phi0[:, :m] -= col_u[:, None] * krow[None, :]
        Phi0[ip, ip] += 1.0
        Phi0[ip, :m] += krow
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
    z = np.asarray(z, complex)
    z = z[np.abs(z) > 0]
    return _min_damping_s(z_to_s(z, sample_time_s)) if z.size else 1.0


def loop_statespace(lin: LinearModel, gains):
    """python-control discrete ``StateSpace`` (dt = T) of the loop broken at the command u[k].

    Input: the command entering the hold/delay; output: the controller's command −(its law), so that
    the closed loop is the unit negative feedback of this system (1 + L = 0).
    """
    import control

    T, tau, D = _params(lin, None, None, None)
    Phi0, col_u, R, Qr, iq = _loop_blocks(lin, T, tau, D)
    K = np.asarray(gains.vector, float)
    A = Phi0.copy()
    A[:, iq] += col_u                         # the open loop: u is the input, not −q
    A[iq, :] += K @ Qr
    B = col_u[:, None]
    Cl = (K @ R)[None, :].copy()
    Cl[0, iq] += 1.0                          # L's output: gain_row·w + q = −u_controller
    ki = integral_gains(lin)
    if ki is not None:                        # the integrator's part of the command, likewise
        ip = Phi0.shape[0] - 1
        m = ip - 1 - D
        _, _, Cz = sampled_plant(lin, T)
        krow = T * (ki @ Cz)
        A[:, ip] += col_u
        A[:, :m] += col_u[:, None] * krow[None, :]
        Cl[0, ip] += 1.0
        Cl[0, :m] += krow
    return control.ss(A, B, Cl, np.zeros((1, 1)), dt=T)
