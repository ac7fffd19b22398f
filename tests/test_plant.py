"""Operating point and linear model: paper reproduction, AD cross-check, invariants, controllability."""
from __future__ import annotations

import math

import casadi as ca
import control
import numpy as np
import pytest
from hypothesis import given

import tuner
from conftest import PROBLEMS, degenerate_rig, rigs
from tuner.model.plant import equilibrium_gaps, lift, linearise, operating_point

PRINTED = {"a21": 4782.8, "a43": 5427.1, "b1": 23.9, "b2": 23.3}


def test_stated_gaps_reproduce_printed_coefficients(paper_rig):
    lin = linearise(operating_point(paper_rig, "stated"))
    assert lin.a[0] == pytest.approx(PRINTED["a21"], abs=0.05)
    assert lin.a[1] == pytest.approx(PRINTED["a43"], abs=0.05)
    assert lin.b[0] == pytest.approx(PRINTED["b1"], abs=0.05)
    assert lin.b[1] == pytest.approx(PRINTED["b2"], abs=0.05)


def test_stated_gaps_are_not_an_equilibrium(paper_rig):
    op = operating_point(paper_rig, "stated")
    # lift at the stated gaps: left ball +2.4 % too strong, right ball -0.4 % too weak (F = k sin²θ0/(Δd + d)²)
    th = paper_rig.magnet.theta0_rad
    for j, b in enumerate(paper_rig.balls):
        expect = b.force_constant_N_m2 * math.sin(th) ** 2 / (b.gap_compensation_m + b.gap_m) ** 2 \
            / (b.mass_kg * paper_rig.gravity_m_s2) - 1
        assert op.equilibrium_mismatch[j] == pytest.approx(expect, rel=1e-9)
    assert op.equilibrium_mismatch[0] == pytest.approx(0.02384, abs=1e-4)        # the figures quoted above
    assert op.equilibrium_mismatch[1] == pytest.approx(-0.00420, abs=1e-4)
    eq = operating_point(paper_rig, "equilibrium")
    np.testing.assert_allclose(eq.lift_N, eq.weight_N, rtol=1e-12)


def _casadi_derivatives(k, dd, theta0, gap):
    z, th = ca.SX.sym("z"), ca.SX.sym("theta")
    F = k * ca.sin(th) ** 2 / (dd + gap - z) ** 2      # z up-positive: the gap shrinks as the ball rises
    J = ca.Function("J", [z, th], [ca.jacobian(F, ca.vertcat(z, th))])
    return np.array(J(0.0, theta0)).ravel()


@given(rigs(damping=True))
def test_linear_coefficients_match_casadi_ad(rig):
    for at in ("stated", "equilibrium"):
        lin = linearise(operating_point(rig, at))
        for j, b in enumerate(rig.balls):
            dz, dth = _casadi_derivatives(b.force_constant_N_m2, b.gap_compensation_m, rig.magnet.theta0_rad,
                                          lin.op.gaps_m[j])
            assert lin.a[j] == pytest.approx(dz / b.mass_kg, rel=1e-12)
            assert lin.b[j] == pytest.approx(dth / b.mass_kg, rel=1e-12)


@given(rigs(damping=True))
def test_equilibrium_invariants(rig):
    lin = linearise(operating_point(rig, "equilibrium"))
    g, th = rig.gravity_m_s2, rig.magnet.theta0_rad
    s = np.array([b.gap_compensation_m for b in rig.balls]) + lin.op.gaps_m
    np.testing.assert_allclose(lin.op.lift_N, lin.op.weight_N, rtol=1e-12)        # lift = weight
    np.testing.assert_allclose(lin.a * s, 2 * g, rtol=1e-12)                        # a_j s_j = 2g
    np.testing.assert_allclose(lin.b, 2 * g / math.tan(th), rtol=1e-12)             # b_j = 2g cot θ0
    # the gap ratios do not depend on θ0: the family of equilibria is one curve
    other = equilibrium_gaps(rig, th * 0.7)
    s_other = np.array([b.gap_compensation_m for b in rig.balls]) + other
    np.testing.assert_allclose(s_other / s_other[0], s / s[0], rtol=1e-12)


@pytest.mark.parametrize("name,n", [("sun2018", 2), ("sun2018-swapped", 2), ("three-balls", 3)])
def test_reference_rigs_are_controllable(name, n):
    lin = tuner.linear_model(PROBLEMS / f"{name}.yaml")
    assert lin.n_balls == n
    assert lin.controllable and lin.controllability_rank() == 2 * n


def test_single_ball_rig(paper_rig):
    rig = paper_rig.replace(balls=paper_rig.balls[:1])
    lin = linearise(operating_point(rig))
    assert lin.A.shape == (2, 2) and lin.controllable
    assert lin.a[0] == pytest.approx(2 * 9.81 / (rig.balls[0].gap_compensation_m + lin.op.gaps_m[0]))


def test_equal_a_is_uncontrollable():
    lin = linearise(operating_point(degenerate_rig()))
    assert not lin.controllable
    assert lin.controllability_rank() < 4
    assert lin.paper_det_pc() == pytest.approx(0.0, abs=1e-6)


@given(rigs(damping=True))
def test_controllability_closed_form_agrees_with_rank(rig):
    lin = linearise(operating_point(rig))
    assert lin.controllable == (lin.controllability_rank() == 2 * lin.n_balls)


@given(rigs(n_balls=2))
def test_paper_eq20_holds_without_damping(rig):
    lin = linearise(operating_point(rig))
    det = np.linalg.det(lin.controllability_matrix())
    assert lin.paper_det_pc() == pytest.approx(det, rel=1e-7)


def test_paper_eq20_fails_with_unequal_damping(paper_rig):
    # the printed form differs from the true determinant by 2 a1 b1² b2² γ2 (γ1 − γ2)
    balls = tuple(b.__class__(**{**b.__dict__, "damping_N_s_per_m": c}) for b, c in zip(paper_rig.balls, (0.3, 0.1)))
    lin = linearise(operating_point(paper_rig.replace(balls=balls)))
    det = np.linalg.det(lin.controllability_matrix())
    a1, a2 = lin.a
    g1, g2 = lin.gamma
    corrected = ((a2 - a1) ** 2 + (g1 - g2) * (a1 * g2 - a2 * g1)) * lin.b[0] ** 2 * lin.b[1] ** 2
    assert corrected == pytest.approx(det, rel=1e-9)
    assert abs(lin.paper_det_pc() - det) > 1e-3 * abs(det)


@pytest.mark.parametrize("derivative_on", ["error", "measurement"])
def test_servo_realisation_transfer_function(paper_rig, derivative_on):
    sv = paper_rig.servo.__class__(**{**paper_rig.servo.__dict__, "derivative_on": derivative_on})
    lin = linearise(operating_point(paper_rig.replace(servo=sv)))
    ss = lin.statespace("servo")
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    num = [kd3, kp3] if derivative_on == "error" else [kp3]
    expected = control.tf(num, [J, kd3, kp3]) * control.tf([lin.b[0]], [1, 0, -lin.a[0]])
    for w in (1.0, 37.0, 900.0):
        got = control.evalfr(ss[0, 0], 1j * w)
        assert got == pytest.approx(complex(control.evalfr(expected, 1j * w)), rel=1e-9)


def test_statespace_ideal_matches_paper_structure(paper_rig):
    lin = linearise(operating_point(paper_rig, "stated"))
    ss = lin.statespace("ideal")
    np.testing.assert_array_equal(ss.A[0], [0, 1, 0, 0])
    assert ss.A[1, 0] == lin.a[0] and ss.A[3, 2] == lin.a[1]
    np.testing.assert_array_equal(np.ravel(ss.B), [0, lin.b[0], 0, lin.b[1]])


def test_lift_law_is_vectorised():
    out = lift(np.array([1e-5, 2e-5]), 1e-3, math.radians(40), np.array([1e-3, 2e-3]))
    assert out.shape == (2,) and np.all(out > 0)


@pytest.mark.parametrize("T", [5e-324, 1e-9, 9.99e-7])
def test_a_sample_time_below_a_microsecond_is_one_line(tmp_path, T):
    """A subnormal or sub-microsecond sample time made the sampled model's matrices singular (an internal error,
    exit 1): the parameter file refuses it, naming the key, the rule and the value."""
    import re
    import subprocess
    import sys

    text = (PROBLEMS / "sun2018.yaml").read_text()
    (tmp_path / "p.yaml").write_text(re.sub(r"sample_time_s: .*", f"sample_time_s: {T!r}", text, count=1))
    p = subprocess.run([sys.executable, "-m", "tuner", "check", "p.yaml", "--gains=-3407,-32,4196,35"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr == f"tuner: error: p.yaml: controller.sample_time_s must be >= 1e-06; got {T!r}\n"
