"""Operating point and linear model of the flux-path suspension.

Lift law (paper eq. 12, one gap per ball)::

    F_j(θ, d_j) = k_j sin²θ / (Δd_j + d_j)²

Ball dynamics with z_j the upward displacement (the gap shrinks as the ball
rises, d_j = d_j0 − z_j), eq. (13)::

    m_j z̈_j = F_j − m_j g − c_j ż_j

**Equilibria.** With one input θ there is a one-parameter family of
equilibria, parametrised by θ0: for each angle every ball has exactly one gap at
which its lift equals its weight,

    s_j(θ0) = Δd_j + d_j = sin θ0 · sqrt(k_j / (m_j g)),

so the stated gaps of a parameter file are an equilibrium only if they lie on
this curve. At any true equilibrium the linear coefficients obey the
invariants (proved in the docstring of :func:`linearise`)

    a_j = 2 g / s_j,    b_j = 2 g cot θ0 (the same for every ball),
    a_j s_j = 2 g,      s_1 / s_2 = sqrt(k_1 m_2 / (k_2 m_1)) for every θ0.

**Linear model** (eqs. 16–18, with the sign of the damping term corrected)::

    z̈_j = a_j z_j − γ_j ż_j + b_j Δθ,
    a_j = ∂F_j/∂z_j / m_j = 2 F_j / (m_j s_j),  b_j = ∂F_j/∂θ / m_j = k_j sin 2θ0 / (m_j s_j²),
    γ_j = c_j / m_j.

The paper prints a22 = c1/m1; the damping enters as −c_j ż_j, so the state
matrix entry is −c_j/m_j.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import TunerInputError
from .magnetics import equilibrium_gap, lift, lift_derivatives
from .rig import Rig

__all__ = [
    "lift", "lift_derivatives", "equilibrium_gaps", "OperatingPoint", "LinearModel", "operating_point",
    "linearise", "AT_CHOICES",
]

AT_CHOICES = ("equilibrium", "stated")


def equilibrium_gaps(rig: Rig, theta0: float | None = None) -> np.ndarray:
    """Air gaps d_j [m] at which every ball's lift equals its weight, for the servo at θ0 [rad] (default the file's;
    the lift law sees θ0 + the magnet's offset)."""
    th = (rig.magnet.theta0_rad if theta0 is None else theta0) + rig.magnet.offset_rad
    return np.array([equilibrium_gap(b.force_constant_N_m2, b.gap_compensation_m, b.mass_kg, rig.gravity_m_s2, th)
                     for b in rig.balls])


@dataclass(frozen=True)
class OperatingPoint:
    """Where the model is linearised.

    Attributes
    ----------
    at : "equilibrium" or "stated"
    theta0_rad : the servo's operating angle θ0 [rad] (the magnet's is ``lift_angle_rad``, θ0 + offset)
    gaps_m : air gap d_j of each ball [m]
    lift_N : lift of each ball at ``gaps_m`` [N]
    weight_N : m_j g [N]
    equilibrium_gaps_m : the true equilibrium gaps for θ0 [m]
    stated_gaps_m : the file's gaps (NaN where not given) [m]
    equilibrium_mismatch : (F_j(stated) − m_j g)/(m_j g) per ball (NaN where no gap is stated)
    """

    rig: Rig
    at: str
    theta0_rad: float
    gaps_m: np.ndarray
    lift_N: np.ndarray
    weight_N: np.ndarray
    equilibrium_gaps_m: np.ndarray
    stated_gaps_m: np.ndarray
    equilibrium_mismatch: np.ndarray

    @property
    def lift_angle_rad(self) -> float:
        """The magnet's angle θ0 + δ [rad], the angle of the lift law."""
        return self.theta0_rad + self.rig.magnet.offset_rad

    @property
    def residual_force_N(self) -> np.ndarray:
        """Net force F_j − m_j g at the operating point (zero at a true equilibrium)."""
        return self.lift_N - self.weight_N


def operating_point(rig: Rig, at: str = "equilibrium") -> OperatingPoint:
    """The operating point at the true equilibrium of θ0 (``at="equilibrium"``) or at the file's stated gaps
    (``"stated"``); anything else is refused (:class:`~tuner.errors.TunerInputError`)."""
    if at not in AT_CHOICES:
        raise TunerInputError("--at", "at", f"must be one of {', '.join(AT_CHOICES)}", at)
    th = rig.magnet.lift_angle_rad
    k = np.array([b.force_constant_N_m2 for b in rig.balls])
    dd = np.array([b.gap_compensation_m for b in rig.balls])
    m = np.array([b.mass_kg for b in rig.balls])
    weight = m * rig.gravity_m_s2
    eq = equilibrium_gaps(rig)
    stated = np.array([np.nan if b.gap_m is None else b.gap_m for b in rig.balls])
    mismatch = lift(k, dd, th, stated) / weight - 1.0
    if at == "stated":
        missing = [b.name for b in rig.balls if b.gap_m is None]
        if missing:
            raise TunerInputError(rig.source, f"balls[{rig.ball_names.index(missing[0])}].gap_m",
                                  "is required to linearise at the stated gaps (--at stated)", show_value=False)
        gaps = stated
    else:
        gaps = eq
    return OperatingPoint(rig=rig, at=at, theta0_rad=rig.magnet.theta0_rad, gaps_m=gaps, lift_N=lift(k, dd, th, gaps),
                          weight_N=weight, equilibrium_gaps_m=eq, stated_gaps_m=stated,
                          equilibrium_mismatch=mismatch)


@dataclass(frozen=True)
class LinearModel:
    """Linearised ball dynamics ``z̈_j = a_j z_j − γ_j ż_j + b_j Δθ`` (SI, Δθ in rad).

    Attributes
    ----------
    a : a_j [1/s²] (paper a21, a43, …)
    b : b_j [m/(s²·rad)] (paper b1, b2, …)
    gamma : γ_j = c_j/m_j [1/s]
    """

    op: OperatingPoint
    a: np.ndarray
    b: np.ndarray
    gamma: np.ndarray
    names: tuple[str, ...] = field(default=())

    @property
    def rig(self) -> Rig:
        return self.op.rig

    @property
    def n_balls(self) -> int:
        return len(self.a)

    @property
    def A(self) -> np.ndarray:
        """State matrix for x = [z1, ż1, …, zN, żN] (2N × 2N)."""
        n = self.n_balls
        A = np.zeros((2 * n, 2 * n))
        for j in range(n):
            A[2 * j, 2 * j + 1] = 1.0
            A[2 * j + 1, 2 * j] = self.a[j]
            A[2 * j + 1, 2 * j + 1] = -self.gamma[j]
        return A

    @property
    def B(self) -> np.ndarray:
        """Input matrix for u = Δθ (2N × 1)."""
        B = np.zeros((2 * self.n_balls, 1))
        B[1::2, 0] = self.b
        return B

    @property
    def C(self) -> np.ndarray:
        """Output matrix: the ball displacements z_j (N × 2N)."""
        C = np.zeros((self.n_balls, 2 * self.n_balls))
        for j in range(self.n_balls):
            C[j, 2 * j] = 1.0
        return C

    def open_loop(self, model: str = "ideal") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of the open loop from Δθ_ref to z, in numpy (the realisation of :meth:`statespace`)."""
        A, B, C = self.A, self.B, self.C
        D = np.zeros((self.n_balls, 1))
        if model == "ideal":
            return A, B, C, D
        if model != "servo":
            raise TunerInputError("--model", "model", "must be 'ideal' or 'servo' for the open-loop state space",
                                  model)
        As, Bs, Cs = servo_realisation(self.rig)
        n = A.shape[0]
        Aa = np.zeros((n + 2, n + 2))
        Aa[:n, :n] = A
        Aa[:n, n:] = B @ Cs          # the ball states see Δθ = Cs·(servo states)
        Aa[n:, n:] = As
        Ba = np.vstack([np.zeros((n, 1)), Bs])
        Ca = np.hstack([C, np.zeros((self.n_balls, 2))])
        return Aa, Ba, Ca, D

    def statespace(self, model: str = "ideal"):
        """python-control ``StateSpace`` of the open loop from Δθ_ref to z.

        ``ideal``: states [z1, ż1, …, zN, żN], input Δθ. ``servo``: the PD3 loop
        appended. With derivative on the measurement its states are (Δθ, Δθ̇);
        with derivative on the error the transfer (kd3 s + kp3)/(J s² + kd3 s + kp3)
        has a zero, and the second servo state is ξ = Δθ̇ − (kd3/J) Δθ_ref so
        that the realisation stays proper.
        """
        import control

        return control.ss(*self.open_loop(model))

    def controllability_matrix(self) -> np.ndarray:
        """P_c = [B, AB, …, A^{2N−1}B] (eq. 19) of the ideal-actuator model."""
        A, B = self.A, self.B
        cols = [B]
        for _ in range(A.shape[0] - 1):
            cols.append(A @ cols[-1])
        return np.hstack(cols)

    def controllability_rank(self) -> int:
        """Numerical rank of P_c after scaling the states to a common magnitude."""
        P = self.controllability_matrix()
        # Rows of z and ż differ by powers of sqrt(a); normalise rows and columns before the SVD.
        P = P / np.linalg.norm(P, axis=1, keepdims=True)
        P = P / np.linalg.norm(P, axis=0, keepdims=True)
        return int(np.linalg.matrix_rank(P, tol=1e-9))

    @property
    def controllable(self) -> bool:
        """True when every pair of balls has distinct open-loop dynamics and every b_j ≠ 0.

        Decided exactly from the ball polynomials D_j(s) = s² + γ_j s − a_j: the
        pair (A, B) is controllable iff every b_j ≠ 0 and the D_j are pairwise
        coprime (a common root is a mode that Δθ moves in both balls in the same
        ratio, which no single input can separate). Tested against the rank.
        """
        if np.any(self.b == 0):
            return False
        roots = [np.roots([1.0, g, -a]) for a, g in zip(self.a, self.gamma)]
        scale = max(1.0, float(np.max(np.abs(np.concatenate(roots)))))
        for i in range(self.n_balls):
            for j in range(i + 1, self.n_balls):
                if np.min(np.abs(roots[i][:, None] - roots[j][None, :])) <= 1e-9 * scale:
                    return False
        return True

    def paper_det_pc(self) -> float:
        """det P_c by the paper's closed form (eq. 20), N = 2 only, with a22 = −γ1, a44 = −γ2."""
        if self.n_balls != 2:
            raise TunerInputError("api", "n_balls", "must be 2 for the paper's closed-form det(P_c)", self.n_balls)
        a21, a43 = self.a
        a22, a44 = -self.gamma
        b1, b2 = self.b
        return ((a43 - a21) ** 2 + (a21 * a44 + a22 * a43) * (a44 - a22)) * b1 ** 2 * b2 ** 2


def integral_gains(lin_or_rig) -> np.ndarray | None:
    """The integral gains ki_j [rad/(m·s)] of the rig's ``pid`` structure (None: the PD law).

    A file that asks for ``structure: pid`` without integral gains has nothing to analyse yet: refused
    (:class:`TunerInputError`, exit 2), with how to get them.
    """
    rig = getattr(lin_or_rig, "rig", lin_or_rig)
    c = rig.controller
    if c is None or c.structure != "pid":
        return None
    if c.integral_gains_rad_per_m_s is None:
        raise TunerInputError(rig.source, "controller.integral_gains_rad_per_m_s", "is required for structure pid "
                              "(give them, or let tuner tune --objective survive choose them)", show_value=False)
    return np.asarray(c.integral_gains_rad_per_m_s, float)


def servo_realisation(rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_s, B_s, C_s) of the servo loop from Δθ_ref to Δθ (see :meth:`LinearModel.statespace`)."""
    sv = rig.servo
    if sv is None:
        raise TunerInputError(rig.source, "servo", "is required for the servo model", show_value=False)
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    As = np.array([[0.0, 1.0], [-kp3 / J, -kd3 / J]])
    if sv.derivative_on == "error":
        # θ̇ = ξ + (kd3/J) u,  ξ̇ = −(kp3/J) θ − (kd3/J) ξ + (kp3/J − (kd3/J)²) u
        Bs = np.array([[kd3 / J], [kp3 / J - (kd3 / J) ** 2]])
    else:
        Bs = np.array([[0.0], [kp3 / J]])
    Cs = np.array([[1.0, 0.0]])
    return As, Bs, Cs


def linearise(op: OperatingPoint) -> LinearModel:
    """a_j, b_j, γ_j at the operating point, from the analytic derivatives of the lift law.

    At a true equilibrium F_j = m_j g and s_j = sin θ0 sqrt(k_j/(m_j g)), so
    a_j = 2 F_j/(m_j s_j) = 2g/s_j and b_j = k_j sin 2θ0/(m_j s_j²) =
    2 cos θ0 sin θ0 · g/sin²θ0 = 2 g cot θ0: the invariants in the module docstring.
    """
    rig = op.rig
    k = np.array([b.force_constant_N_m2 for b in rig.balls])
    dd = np.array([b.gap_compensation_m for b in rig.balls])
    m = np.array([b.mass_kg for b in rig.balls])
    c = np.array([b.damping_N_s_per_m for b in rig.balls])
    dFdz, dFdth = lift_derivatives(k, dd, op.lift_angle_rad, op.gaps_m)
    return LinearModel(op=op, a=dFdz / m, b=dFdth / m, gamma=c / m, names=rig.ball_names)
