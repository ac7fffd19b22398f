"""The lift law's sine (tuner.sim.sine): its accuracy against mpmath and numpy.sin, and the same bits everywhere.

The compiled kernel and the numpy loop must agree bit for bit, so the scalar form (compiled by numba into
the kernel), the scalar form run by Python, and the array form must give the same double for every input;
and the polynomial must stay within the error bound its module docstring states (1 ulp for |x| ≤ 1e5 rad;
measured 0.72 ulp).
"""
from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tuner.sim.sine import SIN_ULP_DOMAIN, sin_array, sin_scalar

numba = pytest.importorskip("numba")


def _inputs(seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    near = np.array([k * np.pi / 2 + d for k in range(-8, 9) for d in (-1e-9, -1e-300, 0.0, 1e-12, 3e-7)])
    quarter = np.pi / 4 * np.array([-1.0, 1.0]) + np.array([[-1e-16], [0.0], [1e-16]])
    return np.concatenate([rng.uniform(-np.pi / 4, np.pi / 4, 3000), rng.uniform(-2 * np.pi, 2 * np.pi, 3000),
                           rng.uniform(-100, 100, 1000), rng.uniform(-1e5, 1e5, 500), near, quarter.ravel(),
                           [0.0, -0.0, 5e-324, 1e-200, 1.0, -1.0, 0.7, 1.5707963267948966]])


def _ulp_error(x: np.ndarray, got: np.ndarray) -> np.ndarray:
    """|got − sin x| in units of the last place of the correctly rounded sin x (mpmath at 120 bits)."""
    with mpmath.workprec(120):
        out = []
        for xi, gi in zip(x.tolist(), got.tolist()):
            exact = mpmath.sin(mpmath.mpf(xi))
            ulp = math.ulp(float(exact)) if float(exact) != 0 else 5e-324
            out.append(float(abs(mpmath.mpf(gi) - exact) / ulp))
    return np.array(out)


def test_within_one_ulp_of_the_true_sine():
    x = _inputs()
    err = _ulp_error(x, sin_array(x))
    assert err.max() < 0.75                      # measured 0.69 ulp; fdlibm's bound is below 1 ulp
    assert np.mean(err > 0.5) < 0.06             # correctly rounded for most inputs (measured 3 % are not)


def test_against_numpy_sin():
    """numpy.sin (the machine's libm or SIMD kernel) is itself within about 1 ulp: the two differ by ≤ 1 ulp, rarely."""
    x = _inputs(11)
    ours, theirs = sin_array(x), np.sin(x)
    diff = np.abs(ours - theirs) / np.spacing(np.maximum(np.abs(theirs), 1e-300))
    assert diff.max() <= 1.0
    assert np.mean(ours != theirs) < 0.06


def test_scalar_array_and_compiled_give_the_same_bits():
    x = _inputs(3)
    from tuner.sim import simkernel
    compiled = simkernel._sin                         # sin_scalar compiled (sine.kernels registered as jitable)
    assert compiled.py_func is sin_scalar
    a = sin_array(x)
    assert np.array_equal(a, np.array([sin_scalar(v) for v in x.tolist()]))
    assert np.array_equal(a, np.array([compiled(v) for v in x.tolist()]))


def test_the_kernels_vectorised_loop_gives_the_same_bits():
    """The kernel's sines (a SIMD loop over the trials) against the array form, on the simulator's angle range."""
    from tuner.sim import simkernel
    rng = np.random.default_rng(5)
    th = rng.uniform(-2 * np.pi, 2 * np.pi, 4099)
    off = rng.uniform(-0.2, 0.2, th.size)
    sn = np.empty((4, th.size))
    om = np.zeros(th.size)
    simkernel._servo_rk4(th.copy(), om, th.copy(), off, sn, np.ones(th.size, bool), False, 0.0, 0.0, 0.0, 1.0, 0.0,
                         np.inf, 1.0, np.inf, -np.inf, np.inf)
    assert np.array_equal(sn[0], sin_array(th + off))


def test_non_finite_inputs_give_nan():
    for v in (np.nan, np.inf, -np.inf):
        assert math.isnan(sin_scalar(v)) and np.isnan(sin_array(np.array([v]))[0])


@settings(max_examples=200, deadline=None)
@given(st.floats(-SIN_ULP_DOMAIN, SIN_ULP_DOMAIN, allow_nan=False))
def test_property_within_one_ulp_and_the_same_bits(x):
    got = sin_scalar(x)
    assert got == float(sin_array(np.array([x]))[0])
    assert _ulp_error(np.array([x]), np.array([got]))[0] < 1.0
