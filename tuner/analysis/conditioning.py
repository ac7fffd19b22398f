"""How far a figure computed from a matrix may move between two correct computations of it.

Another BLAS kernel, CPU or library release rounds a matrix exponential or an eigenvalue solver
differently: the entries of a closed-loop matrix differ in their last digits, and what is derived
from it moves by the conditioning of the derivation. A simple pole moves by about the entries'
error times its condition number; a pole of multiplicity m by about that error to the power 1/m
(a double pole at 1e-15 relative moves by ~3e-8). Comparing such figures bitwise, or at one fixed
relative tolerance, refuses a correct file on another machine; comparing them loosely accepts a
forged one.

The tolerance here is **measured**: the figure is recomputed on ``samples`` componentwise relative
perturbations of the matrix (every non-zero entry scaled by 1 + η·u, u uniform in [−1, 1], zero
entries kept: the structure is exact in every computation), and the tolerance is ``factor`` times
the largest change seen, plus a floor of a few ulps of the figure. With the default
η = :data:`ETA` = 1e-9 (about 10⁷ ulps of an entry) the tolerance covers any rounding a correct
recomputation can differ by, and the tests check that a recomputation perturbed at 1e-10 stays
inside it; a forged figure (a pole moved by a part in 10⁶ of a well-conditioned pole) does not.
The perturbations are seeded: the tolerance of one matrix is a deterministic function of it.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..model.poles import min_damping, spectral_abscissa

if TYPE_CHECKING:
    from ..model.closed_loop import Gains
    from ..model.plant import LinearModel

__all__ = ["ETA", "FigureTolerances", "figure_tolerances", "model_tolerances", "match_poles", "within"]

#: the componentwise relative perturbation of the matrix the tolerances cover
ETA = 1e-9
#: the absolute error in z a sampled loop's pole is allowed besides (a matrix exponential's rounding is absolute on
#: its unit-scale blocks: a fast pole, |z| ~ 1e-6, moves in s = ln(z)/T by far more than its entries' relative
#: error says; it sets no verdict, since the slowest poles set the decay and damping)
Z_ABS = 1e-10
#: ulps of a figure always allowed (a figure that no perturbation moves still rounds)
_ULPS = 64.0


@dataclass(frozen=True)
class FigureTolerances:
    """Tolerances of the figures derived from one closed-loop matrix (units of the figures).

    ``poles`` [1/s] is per pole, in the order of ``reference`` (the poles of the unperturbed matrix);
    ``decay_rate`` [1/s] of −max Re s; ``min_damping`` of min ζ; ``eta`` the perturbation covered.
    """
    reference: np.ndarray
    poles: np.ndarray
    decay_rate: float
    min_damping: float
    eta: float


def match_poles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The permutation ``p`` with ``b[p]`` nearest to ``a`` (minimum total distance; same sizes; a non-finite pole,
    s = ln 0 / T, is matched as a very distant one)."""
    from scipy.optimize import linear_sum_assignment

    a, b = np.asarray(a, complex), np.asarray(b, complex)
    cost = np.nan_to_num(np.abs(a[:, None] - b[None, :]), nan=1e300, posinf=1e300)
    _, col = linear_sum_assignment(cost)
    return col


def figure_tolerances(A: np.ndarray, to_s: Callable[[np.ndarray], np.ndarray] | None = None, *, eta: float = ETA,
                      samples: int = 16, factor: float = 4.0, seed: int = 0) -> FigureTolerances:
    """Tolerances of the poles, decay rate and minimum damping derived from the matrix ``A``.

    ``to_s`` maps the eigenvalues of ``A`` to the continuous poles s [1/s] the figures are of
    (identity for a continuous model; ``ln(z)/T`` for the sampled loop's Φ). The decay rate is
    −max Re s, the damping min ζ over s (:mod:`tuner.model.poles`).
    """
    A = np.asarray(A, float)
    to_s = to_s or (lambda lam: np.asarray(lam, complex))
    s0 = to_s(np.linalg.eigvals(A))
    d0, z0 = -spectral_abscissa(s0), _damping(s0)
    rng = np.random.default_rng(seed)
    dp = np.zeros(s0.shape)
    dd = dz = 0.0
    for _ in range(samples):
        Ap = A * (1.0 + eta * rng.uniform(-1.0, 1.0, A.shape))
        s = to_s(np.linalg.eigvals(Ap))
        with np.errstate(invalid="ignore"):
            dp = np.maximum(dp, np.nan_to_num(np.abs(s[match_poles(s0, s)] - s0), nan=0.0))
        dd = max(dd, abs(-spectral_abscissa(s) - d0))
        dz = max(dz, abs(_damping(s) - z0))
    ulp = np.finfo(float).eps * _ULPS
    return FigureTolerances(reference=s0, poles=factor * dp + ulp * np.maximum(np.abs(s0), 1.0),
                            decay_rate=factor * dd + ulp * max(abs(d0), 1.0),
                            min_damping=factor * dz + ulp, eta=eta)


def _damping(s: np.ndarray) -> float:
    """min ζ over the finite poles (a pole at z = 0 maps to s = −inf: ζ = 1, as the sampled loop's figure has it)."""
    s = np.asarray(s, complex)
    f = s[np.isfinite(s)]
    return min_damping(f) if f.size else 1.0


def within(claimed: np.ndarray, tol: FigureTolerances) -> tuple[bool, float]:
    """Do the ``claimed`` poles match the reference poles within their tolerances? (ok, worst ratio)"""
    claimed = np.asarray(claimed, complex)
    if claimed.shape != tol.reference.shape:
        return False, float("inf")
    p = match_poles(tol.reference, claimed)
    ratio = np.abs(claimed[p] - tol.reference) / tol.poles
    worst = float(np.max(ratio)) if ratio.size else 0.0
    return bool(worst <= 1.0), worst


def model_tolerances(lin: LinearModel, gains: Gains, model: str, **kw) -> FigureTolerances:
    """:func:`figure_tolerances` of the closed loop that :func:`tuner.analysis.stability.analyse` takes its poles
    from: Φ of the sampled loop (``discrete``, poles ln(z)/T), else the continuous state matrix of ``model``."""
    if model == "discrete":
        from ..model import discrete

        T = discrete._params(lin, None, None, None)[0]
        Phi = discrete.closed_loop_matrix(lin, gains)
        tol = figure_tolerances(Phi, lambda z: discrete.z_to_s(z, T), **kw)
        z = np.exp(tol.reference * T)              # the poles in z, in the order of the reference
        with np.errstate(divide="ignore"):
            fast = np.where(np.abs(z) > 0, Z_ABS / (np.abs(z) * T), np.inf)
        return replace(tol, poles=np.maximum(tol.poles, fast))
    from ..model.closed_loop import closed_loop_matrix

    return figure_tolerances(closed_loop_matrix(lin, gains, model), **kw)
