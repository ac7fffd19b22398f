"""The closed loop of every model: gains, the affine-in-gains characteristic polynomial, the state matrix.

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

The ``pid`` structure (the rig's ``controller.integral_gains_rad_per_m_s`` ki_j, fixed: a design variable like
τ, not a row of the basis) adds ki_j/s to every ball's controller; multiplied through by s::

    p(s) = s d_a (τs + 1)(1 + sT_d/2) D(s)
           + n_a (1 − sT_d/2) Σ_j b_j [s kp_j (τs + 1) + kd_j s² + ki_j (τs + 1)] M_j(s)

still affine in kp, kd, with the ki terms in p0 (one degree more).

Exports: :data:`MODELS`, :class:`Gains`, :func:`parse_gains`, :func:`check_gain_magnitude`,
:func:`default_model`, :class:`ClosedLoopBasis`, :func:`closed_loop_basis`, :func:`closed_loop_matrix`,
:class:`GainBox` and :func:`gain_box` (the default search box of the gains).
"""
from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .. import limits
from ..errors import GainsError, TunerInputError
from .plant import LinearModel, integral_gains, servo_realisation
from .rig import ControllerSpec

__all__ = [
    "MODELS", "Gains", "parse_gains", "check_gain_magnitude", "default_model", "ClosedLoopBasis",
    "closed_loop_basis", "closed_loop_matrix", "GainBox", "gain_box", "integral_gains",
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
    def from_vector(cls, v: Sequence[float] | np.ndarray) -> Gains:
        a = np.asarray(v, dtype=float)
        return cls(kp=tuple(float(x) for x in a[0::2]), kd=tuple(float(x) for x in a[1::2]))

    def as_dict(self, names: Sequence[str]) -> dict:
        return {n: {"kp_rad_per_m": p, "kd_rad_s_per_m": d} for n, p, d in zip(names, self.kp, self.kd)}


#: what ``--gains`` accepts as one gain: ASCII, optional sign, digits with an optional point, optional exponent
_PLAIN_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)


def plain_numbers(text: str) -> list[float] | None:
    """``"a,b,…"`` as floats when every field is a plain decimal number (as ``--gains`` takes them: ASCII digits, an
    optional sign, point and exponent; no ``_``, no empty field), else None."""
    parts = [p.strip() for p in str(text).split(",")]
    if not all(_PLAIN_NUMBER.fullmatch(p) for p in parts):
        return None
    return [float(p) for p in parts]


def parse_gains(text: str, n_balls: int, source: str = "--gains") -> Gains:
    """Parse ``"kp1,kd1,kp2,kd2,…"`` (SI: rad/m, rad·s/m): comma-separated plain decimal numbers (ASCII digits, an
    optional sign, point and exponent; no empty field, no ``_``, no other separator)."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) > 1 and parts[-1] == "":
        parts = parts[:-1]                        # one trailing comma is harmless
    if any(p == "" for p in parts) and len(parts) == 2 * n_balls:
        raise GainsError(source, "gains", "must not have an empty field", text)
    if len(parts) != 2 * n_balls:
        raise GainsError(source, "gains", f"must have {2 * n_balls} numbers (kp1,kd1,…,kp{n_balls},kd{n_balls}) "
                         f"for {n_balls} ball(s)", f"{len(parts)} number(s): {text!r}", show_value=True)
    vals = []
    for i, p in enumerate(parts):
        name = f"{'kp' if i % 2 == 0 else 'kd'}{i // 2 + 1}"
        if p.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise GainsError(source, name, "must be finite", p)
        if not _PLAIN_NUMBER.fullmatch(p):
            raise GainsError(source, name, "must be a number (plain decimal, e.g. -3372.39 or 1.2e3)", p)
        x = float(p)
        if not math.isfinite(x):
            raise GainsError(source, name, "must be finite", p)
        vals.append(x)
    return check_gain_magnitude(Gains.from_vector(vals), source)


def check_gain_magnitude(gains: Gains, source: str = "gains") -> Gains:
    """Refuse a gain beyond ``limits.MAX_GAIN`` in magnitude (its polynomial would overflow); return the gains."""
    for i, x in enumerate(gains.vector):
        if not abs(x) <= limits.MAX_GAIN:
            raise GainsError(source, f"{'kp' if i % 2 == 0 else 'kd'}{i // 2 + 1}",
                             f"must be at most {limits.MAX_GAIN:g} in magnitude (rad/m, rad·s/m)", float(x))
    return gains


def default_model(lin_or_rig) -> str:
    """The model every command uses when none is asked for (one rule, one verdict).

    The parameter file's ``tuning.model`` when it names one, else the richest model the file
    supports: ``discrete`` (the sampled loop) with a controller and a servo section, ``servo`` with a
    servo section, else ``ideal``.
    Accepts a :class:`~tuner.model.plant.LinearModel` or a :class:`~tuner.model.rig.Rig`.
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
    if model == "discrete":     # the sampled loop (tuner.model.discrete)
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


def _controller(lin: LinearModel) -> ControllerSpec:
    """The controller section, which :func:`_check_model` requires for the ``full`` model."""
    c = lin.rig.controller
    assert c is not None, "the full model needs a controller section (checked by _check_model)"
    return c


def _delay_s(lin: LinearModel) -> float:
    c = _controller(lin)
    return c.sample_time_s * (0.5 + c.computation_delay_samples)  # ZOH ≈ T/2, plus the computation delay


@dataclass(frozen=True)
class ClosedLoopBasis:
    """p(s; K) = p0(s) + Σ_k K_k q_k(s), monic, coefficients in descending powers.

    p0 : (n+1,), Q : (2N, n+1) with rows in gain order kp1, kd1, kp2, kd2, …
    """

    model: str
    p0: np.ndarray
    Q: np.ndarray

    def __post_init__(self):
        for name in ("p0", "Q"):             # frozen: the arrays it hands out are read-only copies
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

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

    ``discrete``: a :class:`tuner.model.discrete.DiscreteBasis` in the bilinear variable w (not monic in
    the gains; :func:`tuner.analysis.stability.classify` and ``analyse`` dispatch on it).
    """
    _check_model(lin, model)
    if model == "discrete":
        from .discrete import discrete_basis
        return discrete_basis(lin)  # type: ignore[return-value]  # duck-typed: p0, Q, degree, coefficients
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
        tau = _controller(lin).derivative_filter_s
        if tau > 0:
            filt = np.array([tau, 1.0])
        td = _delay_s(lin)
        lead, lag = np.array([-td / 2, 1.0]), np.array([td / 2, 1.0])
    p0 = np.polymul(np.polymul(np.polymul(d_a, filt), lag), D)
    common = np.polymul(n_a, lead)
    ki = integral_gains(lin)
    if ki is not None:                   # the pid structure: everything times s, the ki terms join p0
        p0 = np.polymul(p0, [1.0, 0.0])
        for j in range(lin.n_balls):
            p0 = np.polyadd(p0, ki[j] * lin.b[j] * np.polymul(np.polymul(common, filt), Ms[j]))
        common = np.polymul(common, [1.0, 0.0])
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
    for ``full``: the Padé delay state, then the derivative-filter state; for the ``pid`` structure, last,
    the integrator q̇ = Σ ki_j z_j (the command has −q).
    """
    _check_model(lin, model)
    if model == "discrete":
        raise TunerInputError("api", "model", "closed_loop_matrix is the continuous loop; the sampled loop's "
                              "transition matrix is tuner.model.discrete.closed_loop_matrix (its poles are z, not s)",
                              model)
    N = lin.n_balls
    kp, kd = np.asarray(gains.kp, float), np.asarray(gains.kd, float)
    A, B = lin.A, lin.B
    has_servo = model in ("servo", "full") and lin.rig.servo is not None
    has_delay = model == "full"
    tau = _controller(lin).derivative_filter_s if model == "full" else 0.0
    has_filter = tau > 0
    ki = integral_gains(lin)
    has_int = ki is not None
    n = 2 * N + 2 * has_servo + has_delay + has_filter + has_int
    i_s = 2 * N
    i_d = i_s + 2 * has_servo
    i_f = i_d + has_delay
    i_i = i_f + has_filter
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
    if has_int:
        W[i_i] -= 1.0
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
    if has_int:
        for j in range(N):
            Acl[i_i, 2 * j] += ki[j]  # type: ignore[index]  # has_int: ki is not None
    return Acl


@dataclass(frozen=True)
class GainBox:
    """|kp_j| ≤ kp_bound [rad/m], |kd_j| ≤ kd_bound [rad·s/m]."""

    kp_bound: float
    kd_bound: float

    def bounds(self, n_balls: int) -> tuple[np.ndarray, np.ndarray]:
        hi = np.tile([self.kp_bound, self.kd_bound], n_balls)
        return -hi, hi


def gain_box(lin: LinearModel) -> GainBox:
    """The one default gain box: the file's ``tuning`` bounds, else 50× the rig's natural scales a/b
    [rad/m] and sqrt(a)/b [rad·s/m] (a the largest a_j, b the smallest |b_j|)."""
    t = lin.rig.tuning
    a, b = float(np.max(lin.a)), float(np.min(np.abs(lin.b)))
    return GainBox(t.kp_bound_rad_per_m or 50 * a / b, t.kd_bound_rad_s_per_m or 50 * math.sqrt(a) / b)
