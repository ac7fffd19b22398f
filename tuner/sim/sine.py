"""The sine of the lift law: one polynomial, the same bits in the compiled kernel and in the numpy loop.

The plant's lift is ``k sin²(θ + δ) / gap²``; in the compiled simulation a library ``math.sin`` per
trial was about two thirds of an RK4 step, because a call into libm keeps LLVM from making a SIMD
loop of it. Here the sine is written out as arithmetic that vectorises, and the numpy reference loop
runs the same arithmetic on arrays, so that the two engines stay bit-identical to each other (and the
result no longer depends on which libm or numpy SIMD kernel a machine has).

The method (fdlibm's, from its published description and coefficients):

* **Reduction.** n = round(x · 2/π) (round half to even, by adding and subtracting 1.5 · 2^52), then
  r = x − n·P1 − n·P2 − n·P3 with π/2 = P1 + P2 + P3 split into 33-, 33- and 53-bit parts (Cody and
  Waite): n·P1 and n·P2 are exact for |n| < 2^20, so r is x − n·π/2 to about 2^-85 relative to
  π/2, and |r| ≤ π/4.
* **Kernels** on |r| ≤ π/4 (z = r²): sin r = r + r z (S1 + z (S2 + … + z S6)) and
  cos r = w + ((1 − w) − z/2 + z² (C1 + z (C2 + … + z C6))), w = 1 − z/2, fdlibm's minimax
  polynomials (error below 2^-58 on the interval).
* **Quadrant** q = n mod 4: sin r, cos r, −sin r, −cos r, chosen by selects, not branches.

Only the four IEEE operations, with no fused multiply-add (numba without fastmath, numpy's ufuncs),
and the selects: each operation rounds the same in a SIMD lane, a scalar register and a numpy ufunc.
NaN and ±inf give NaN, as ``math.sin``. Accuracy (``tests/test_sine.py`` measures it against mpmath
and ``numpy.sin``): within 1 ulp of the true sine for |x| ≤ 1e5 rad (measured at most 0.72 ulp there,
and 0.69 ulp within ±2π; about 3 % of results are 1 ulp from the correctly rounded value, which libm
and ``numpy.sin`` miss for about 0.2 %), which holds the simulator's angles with room (they stay within
±2π: the schema bounds the servo and magnet limits to ±360° and the offset to ±10°). Beyond it the
error grows slowly (1.1 ulp measured near 8e5 rad), and beyond 2^19 π/2 the reduction is no longer
exact.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sin_scalar", "sin_array", "kernels", "SIN_ULP_DOMAIN"]

_TWO_OVER_PI = 6.36619772367581382433e-01
_ROUND = 6755399441055744.0          # 1.5 · 2^52: (v + _ROUND) − _ROUND rounds v to an integer, half to even
_P1 = 1.57079632673412561417e+00     # π/2: the first 33 bits
_P2 = 6.07710050630396597660e-11     # the next 33 bits
_P3 = 2.02226624879595063154e-21     # the rest, to 53 bits
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

#: |x| [rad] up to which the error is within 1 ulp (the module docstring; tests/test_sine.py checks it)
SIN_ULP_DOMAIN = 1e5


def kernels(x):
    """(sin r, cos r, q) of the module docstring for x [rad], a scalar or an array: the reduction r = x − n π/2 and
    the two polynomials, plain arithmetic that runs the same on either (q = n − 4·round(n/4), in {−2, …, 2})."""
    n = (x * _TWO_OVER_PI + _ROUND) - _ROUND
    t = x - n * _P1
    u = n * _P2
    r = t - u
    y = ((t - r) - u) - n * _P3                 # r + y = x − n π/2 (the tail r's rounding dropped)
    z = r * r
    v = z * r
    ps = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    s = r - ((z * (0.5 * y - v * ps) - y) - v * _S1)
    pc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * pc - r * y))
    n4 = (n * 0.25 + _ROUND) - _ROUND          # n/4 rounded: q = n − 4 n4 is n mod 4, as below
    return s, c, n - 4.0 * n4


def sin_scalar(x: float) -> float:
    """sin x [x in rad] as the polynomial of the module docstring (a scalar; numba compiles it into the kernel, with
    :func:`kernels` registered as jitable there)."""
    s, c, q = kernels(x)
    odd = q == 1.0 or q == -1.0                # quadrants 1 and 3: the cosine
    neg = q == 2.0 or q == -2.0 or q == -1.0   # quadrants 2 and 3: negated
    out = c if odd else s
    return -out if neg else out


def sin_array(x: np.ndarray) -> np.ndarray:
    """sin x for an array [rad]: :func:`sin_scalar`'s operations, in the same order, elementwise (the same bits)."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(invalid="ignore"):           # ±inf: inf − inf, NaN as math.sin's
        s, c, q = kernels(x)
    odd = (q == 1.0) | (q == -1.0)
    neg = (q == 2.0) | (q == -2.0) | (q == -1.0)
    out = np.where(odd, c, s)
    return np.where(neg, -out, out)
