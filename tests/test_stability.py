"""Closed-loop polynomial and Hurwitz verdicts, checked symbolically and against eigenvalues."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from hypothesis import given
from hypothesis import strategies as st

import tuner
from conftest import PROBLEMS, PUBLISHED, degenerate_rig, placed_gains, random_gains, rigs
from tuner.analysis.routh import routh_first_column
from tuner.analysis.stability import analyse, classify, hurwitz_conditions, n2_ideal_conditions
from tuner.errors import GainsError, TunerInputError
from tuner.model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix, parse_gains
from tuner.model.plant import linearise, operating_point


def _symbolic_ideal_poly(n):
    s = sp.Symbol("s")
    a = sp.symbols(f"a1:{n + 1}")
    g = sp.symbols(f"g1:{n + 1}")
    b = sp.symbols(f"b1:{n + 1}")
    kp = sp.symbols(f"kp1:{n + 1}")
    kd = sp.symbols(f"kd1:{n + 1}")
    # det(sI − A + BK) of the state-space model, independent of the product formula
    A = sp.zeros(2 * n, 2 * n)
    B = sp.zeros(2 * n, 1)
    K = sp.zeros(1, 2 * n)
    for j in range(n):
        A[2 * j, 2 * j + 1] = 1
        A[2 * j + 1, 2 * j] = a[j]
        A[2 * j + 1, 2 * j + 1] = -g[j]
        B[2 * j + 1] = b[j]
        K[2 * j], K[2 * j + 1] = kp[j], kd[j]
    p = (s * sp.eye(2 * n) - A + B * K).det()
    return s, a, g, b, kp, kd, sp.Poly(sp.expand(p), s)


@pytest.mark.parametrize("n", [1, 2, pytest.param(3, marks=pytest.mark.slow)])   # n = 3: ~14 s of sympy
def test_product_formula_matches_symbolic_determinant(n):
    s, a, g, b, kp, kd, P = _symbolic_ideal_poly(n)
    D = [s ** 2 + g[j] * s - a[j] for j in range(n)]
    formula = sp.prod(D) + sum(b[j] * (kp[j] + kd[j] * s) * sp.prod([D[i] for i in range(n) if i != j])
                               for j in range(n))
    assert sp.expand(formula - P.as_expr()) == 0


def test_paper_coefficients_eq23_to_25():
    s, a, g, b, kp, kd, P = _symbolic_ideal_poly(2)
    P = P.subs({g[0]: 0, g[1]: 0})
    c4, c3, c2, c1, c0 = sp.Poly(P, s).all_coeffs()
    a21, a43 = a
    b1, b2 = b
    kp1, kp2 = kp
    kd1, kd2 = kd
    assert sp.expand(c3 - (b1 * kd1 + b2 * kd2)) == 0                            # a3: as printed
    assert sp.expand(c2 - (-a21 - a43 + b1 * kp1 + b2 * kp2)) == 0                # a2: as printed
    assert sp.expand(c1 - (-a43 * b1 * kd1 - a21 * b2 * kd2)) == 0                # a1: as printed
    printed_a0 = a21 * a43 - a43 * b1 * kp1 + a21 * b2 * kp2
    assert sp.expand(c0 - printed_a0) != 0                                         # a0: sign of the last term
    assert sp.expand(c0 - (a21 * a43 - a43 * b1 * kp1 - a21 * b2 * kp2)) == 0
    d2 = sp.expand(c3 * c2 - c1)
    assert sp.expand(d2 - (b1 * kd1 * (b1 * kp1 + b2 * kp2 - a21) + b2 * kd2 * (b1 * kp1 + b2 * kp2 - a43))) == 0
    d3 = sp.expand(c1 * d2 - c0 * c3 ** 2)
    eq25 = (a21 - a43) * b1 * b2 * ((a21 - a43) * kd1 * kd2 + (b1 * kd1 + b2 * kd2) * (kd1 * kp2 - kd2 * kp1))
    assert sp.expand(d3 - eq25) == 0                                               # eq. 25 holds


@given(rigs(damping=True, controller=True), st.sampled_from(["ideal", "servo", "full"]), st.integers(0, 2 ** 32 - 1))
def test_polynomial_roots_are_the_closed_loop_eigenvalues(rig, model, seed):
    lin = linearise(operating_point(rig))
    if model in ("servo", "full") and rig.servo is None:
        with pytest.raises(TunerInputError, match="servo"):     # never a silent servo-less "full"
            closed_loop_basis(lin, model)
        model = "ideal"
    g = random_gains(np.random.default_rng(seed), lin)
    basis = closed_loop_basis(lin, model)
    c = basis.coefficients(g.vector[None, :])[0]
    Acl = closed_loop_matrix(lin, g, model)
    assert Acl.shape[0] == basis.degree
    # compare the characteristic polynomial of the assembled matrix with the formula, coefficient-wise
    charpoly = np.poly(Acl)
    scale = np.abs(c) + np.abs(charpoly)
    np.testing.assert_array_less(np.abs(charpoly - c), 1e-7 * np.maximum(scale, 1e-300) + 1e-9 * np.max(scale))


@given(rigs(damping=True, controller=True), st.sampled_from(["ideal", "servo", "full"]), st.integers(0, 2 ** 32 - 1),
       st.floats(0.05, 3.0))
def test_hurwitz_verdict_agrees_with_eigenvalues(rig, model, seed, scale):
    if model in ("servo", "full") and rig.servo is None:
        model = "ideal"
    lin = linearise(operating_point(rig))
    rng = np.random.default_rng(seed)
    # half the samples from the stabilising region (pole placement), half at random
    if seed % 2:
        poles = -np.sqrt(np.max(lin.a)) * rng.uniform(0.3, 3.0, 2 * lin.n_balls)
        g = placed_gains(lin, poles)
        g = Gains.from_vector(g.vector * (1 + 0.3 * rng.standard_normal(g.vector.size)) if seed % 4 == 3 else g.vector)
    else:
        g = random_gains(rng, lin, scale)
    rep = analyse(lin, g, model)
    lam = rep.poles
    margin = abs(rep.spectral_abscissa) / max(1.0, np.max(np.abs(lam)))
    if margin > 1e-9:
        assert rep.stable == rep.eig_stable
    batch = classify(closed_loop_basis(lin, model), g.vector[None, :])
    assert batch[0] == rep.stable


def test_batch_classification_matches_eigenvalues(paper_rig):
    lin = linearise(operating_point(paper_rig))
    rng = np.random.default_rng(1)
    K = np.column_stack([rng.uniform(-6e3, 0, 4000), rng.uniform(-120, 0, 4000),
                         rng.uniform(0, 6e3, 4000), rng.uniform(0, 120, 4000)])
    for model in ("ideal", "servo", "full"):
        verdict = classify(closed_loop_basis(lin, model), K, chunk=1000)
        eig = np.array([np.max(np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(k), model)).real) < 0
                        for k in K])
        assert 0 < verdict.sum() < len(K)          # both sides of the boundary are sampled
        assert np.array_equal(verdict, eig), model


@given(rigs(n_balls=2), st.integers(0, 2 ** 32 - 1))
def test_n2_closed_form_equivalent_to_hurwitz(rig, seed):
    lin = linearise(operating_point(rig))
    if not lin.controllable:
        return
    rng = np.random.default_rng(seed)
    for _ in range(20):
        if rng.uniform() < 0.5:
            g = placed_gains(lin, -np.sqrt(np.max(lin.a)) * rng.uniform(0.2, 3, 4))
            g = Gains.from_vector(g.vector * (1 + 0.2 * rng.standard_normal(4)))
        else:
            g = random_gains(rng, lin)
        closed = all(c.ok for c in n2_ideal_conditions(lin, g))
        assert closed == analyse(lin, g, "ideal").stable


@given(rigs(n_balls=2), st.integers(0, 2 ** 32 - 1))
def test_sign_rule_follows_the_larger_gap_not_the_mass(rig, seed):
    """Every stabilising gain set gives negative kp, kd to the ball with the smaller a_j (larger gap)."""
    lin = linearise(operating_point(rig))
    if not lin.controllable:
        return
    rng = np.random.default_rng(seed)
    g = placed_gains(lin, -np.sqrt(np.max(lin.a)) * rng.uniform(0.2, 3, 4))
    s = int(np.argmin(lin.a))
    assert g.kp[s] < 0 and g.kd[s] < 0 and g.kp[1 - s] > 0 and g.kd[1 - s] > 0


def test_published_gains_are_unstable_in_si(paper_rig):
    for at in ("stated", "equilibrium"):
        lin = linearise(operating_point(paper_rig, at))
        for model in ("ideal", "servo", "full"):
            rep = analyse(lin, Gains.from_vector(PUBLISHED), model)
            assert not rep.stable and not rep.eig_stable
            assert rep.spectral_abscissa > 30          # a real pole near +40 1/s
    lin = linearise(operating_point(paper_rig, "stated"))
    failed = {c.name for c in n2_ideal_conditions(lin, Gains.from_vector(PUBLISHED)) if not c.ok}
    assert "kd_ratio>a_s/a_l" in failed            # c1 > 0, the condition the printed eq. 29 inverts


def test_uncontrollable_rig_has_no_stabilising_gains():
    lin = linearise(operating_point(degenerate_rig()))
    rng = np.random.default_rng(0)
    K = rng.normal(0, 5e3, (20000, 4))
    K[:, 1::2] /= 50
    assert not classify(closed_loop_basis(lin, "ideal"), K).any()


def test_three_ball_rig_can_be_stabilised(three_rig):
    lin = linearise(operating_point(three_rig))
    g = placed_gains(lin, [-40, -50, -60, -70, -80, -90])
    assert analyse(lin, g, "ideal").stable
    np.testing.assert_allclose(np.sort(analyse(lin, g, "ideal").poles.real), [-90, -80, -70, -60, -50, -40],
                               rtol=1e-6)


def test_routh_column_known_polynomials():
    # (s+1)(s+2)(s+3) = s³ + 6s² + 11s + 6 : stable; s³ + s² + s + 2 : unstable (Δ2 = −1)
    assert np.all(routh_first_column(np.array([[1, 6, 11, 6.0]])) > 0)
    conds = hurwitz_conditions(np.array([1, 1, 1, 2.0]))
    assert [c.name for c in conds if not c.ok] == ["Delta2"]


@pytest.mark.parametrize("text,msg", [
    ("1,2,3", "must have 4 numbers"),
    ("1,2,x,4", "kp2 must be a number"),
    ("1,2,nan,4", "kp2 must be finite"),
    ("1,inf,3,4", "kd1 must be finite"),
])
def test_bad_gain_strings(text, msg):
    with pytest.raises(GainsError, match=msg):
        parse_gains(text, 2)


def test_unknown_model(paper_rig):
    lin = linearise(operating_point(paper_rig))
    with pytest.raises(TunerInputError, match="model must be one of"):
        analyse(lin, Gains.from_vector(PUBLISHED), "fancy")


@pytest.mark.parametrize("name", ["sun2018", "sun2018-swapped", "three-balls"])
@pytest.mark.parametrize("model", ["ideal", "servo", "full"])
def test_verdict_flips_on_both_sides_of_the_boundary(name, model):
    """From a stabilising design, walk towards the published-like unstable corner: just inside the first
    boundary crossed the verdict is stable, just outside unstable, by Hurwitz and by eigenvalues."""

    lin = tuner.linear_model(PROBLEMS / f"{name}.yaml")
    basis = closed_loop_basis(lin, model)
    ref = None
    for w in np.linspace(1.0, 0.2, 81):          # slower ideal-model pole placements until one is stable here
        import control
        poles = -w * np.sqrt(np.max(lin.a)) * (1 + 0.25 * np.arange(2 * lin.n_balls))
        cand = np.ravel(control.place(lin.A, lin.B, poles))
        if classify(basis, cand[None, :])[0]:
            ref = cand
            break
    if ref is None:
        pytest.skip(f"no pole-placement design is stable on the {model} model of {name}")
    for direction in np.eye(ref.size):
        lo, hi = 0.0, 1.0
        step = direction * np.abs(ref).max()
        while classify(basis, (ref + hi * step)[None, :])[0] and hi < 1e6:
            hi *= 2
        if hi >= 1e6:
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if classify(basis, (ref + mid * step)[None, :])[0]:
                lo = mid
            else:
                hi = mid
        inside, outside = ref + lo * step * 0.999, ref + hi * step * 1.001 + step * 1e-9
        for k, expect in ((inside, True), (outside, False)):
            assert analyse(lin, Gains.from_vector(k), model).stable == expect
            lam = np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(k), model))
            assert (np.max(lam.real) < 0) == expect


def test_classify_runs_blas_on_one_thread(paper_rig, monkeypatch):
    """BLAS threads inside classify collapse its throughput when another job holds a core: one thread
    inside, whatever the caller set, and the caller's setting back afterwards."""
    import threadpoolctl

    import tuner.analysis.stability as stability

    def blas_threads():
        return max(i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas")

    seen, real = [], stability.routh_stable_rows

    def spy(C):
        seen.append(blas_threads())
        return real(C)

    monkeypatch.setattr(stability, "routh_stable_rows", spy)
    lin = linearise(operating_point(paper_rig))
    K = placed_gains(lin, [-60, -70, -80, -90]).vector * (1 + 0.1 * np.random.default_rng(0).standard_normal((5000, 4)))
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = blas_threads()
        stable = classify(closed_loop_basis(lin, "servo"), K, chunk=1000)
        after = blas_threads()
    assert stable.any() and len(seen) == 5 and set(seen) == {1} and after == before
