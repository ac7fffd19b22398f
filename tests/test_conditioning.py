"""The tolerances of figures derived from a matrix follow its conditioning (tuner.analysis.conditioning)."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tuner.analysis.conditioning import ETA, figure_tolerances, match_poles, within


def test_a_double_pole_gets_the_square_root_of_the_perturbation():
    """A pole of multiplicity 2 moves by ~sqrt(η), a simple well-separated one by ~η. (Zero entries are structural,
    exact in every computation, and not perturbed: the Jordan block is shown in a full basis.)"""
    S = np.array([[1.0, 0.3], [0.2, 1.0]])
    jordan = S @ np.array([[-1.0, 1.0], [0.0, -1.0]]) @ np.linalg.inv(S)
    simple = S @ np.diag([-1.0, -3.0]) @ np.linalg.inv(S)
    tj, ts = figure_tolerances(jordan), figure_tolerances(simple)
    assert np.all(tj.poles > 0.3 * np.sqrt(ETA)) and tj.decay_rate > 0.3 * np.sqrt(ETA)
    assert np.all(ts.poles < 100 * ETA) and ts.decay_rate < 100 * ETA


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(2, 6))
def test_a_recomputation_perturbed_ten_times_less_stays_inside(seed, n):
    """Independent check: eigenvalues of the matrix perturbed at η/10 (another draw than the tolerance's) match the
    reference within the per-pole tolerance, and the decay rate within its own."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    if seed % 3 == 0:                   # a nearly defective pair: the hard case
        S = rng.normal(size=(n, n)) + 3 * np.eye(n)
        J = np.diag(rng.normal(size=n))
        J[0, 0], J[1, 1], J[0, 1] = -1.0, -1.0 + 1e-9, 1.0
        A = S @ J @ np.linalg.inv(S)
    tol = figure_tolerances(A)
    for k in range(3):
        Ap = A * (1 + ETA / 10 * np.random.default_rng(seed + 1000 + k).uniform(-1, 1, A.shape))
        lam = np.linalg.eigvals(Ap)
        assert within(lam, tol)[0]
        assert abs(-np.max(lam.real) + np.max(tol.reference.real)) <= tol.decay_rate


def test_match_poles_pairs_nearest():
    a = np.array([1 + 1j, 1 - 1j, -2.0])
    b = np.array([-2.0 + 1e-9, 1 - 1j, 1 + 1j])
    assert np.allclose(b[match_poles(a, b)], a, atol=1e-8)
