"""The start-up bound (tuner/analysis/startup.py, tuner/tuning/startup.py, tuner startup).

Checked against computations that do not use its formulas: the linear closed loop of a pole-placed state
feedback integrated by scipy (the weighted average of every bounded trajectory equals X), another LP solver,
a finer discretisation, and the nonlinear simulation of the shipped controller (no rig it levitates is one the
bound calls impossible; its weighted average matches X up to the linearisation).
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tuner
from conftest import PROBLEMS, rigs
from tuner.analysis.startup import start_bound, weighted_average
from tuner.cli import main
from tuner.model.plants import box_vertices, nominal_sample, sample_uncertainty
from tuner.model.rig import Uncertainty


def _linear_trajectory(rig, P, i, angle, t_end=3.0, n=300001):
    """z (N, n) from the setpoints, of the rig ``i`` of ``P`` linearised (numerical derivatives of the lift law)
    about its equilibrium at the magnet angle ``angle``, under a pole-placed state feedback, started at rest at
    the setpoints."""
    import control
    from scipy.integrate import solve_ivp

    g = rig.gravity_m_s2
    th = float(angle)
    m, k, dd, c = P.mass_kg[i], P.force_constant_N_m2[i], P.gap_compensation_m[i], P.damping_N_s_per_m[i]
    d0 = tuner.equilibrium_gaps(rig)
    N = len(m)
    eq = np.sqrt(k * math.sin(th) ** 2 / (m * g)) - dd
    zE = d0 - eq

    def lift(z, angle):
        return k * math.sin(angle) ** 2 / (dd + d0 - z) ** 2

    h = 1e-9
    a = (lift(zE + h, th) - lift(zE - h, th)) / (2 * h) / m
    b = (lift(zE, th + 1e-7) - lift(zE, th - 1e-7)) / 2e-7 / m
    A = np.zeros((2 * N, 2 * N))
    B = np.zeros((2 * N, 1))
    for j in range(N):
        A[2 * j, 2 * j + 1] = 1
        A[2 * j + 1, 2 * j] = a[j]
        A[2 * j + 1, 2 * j + 1] = -c[j] / m[j]
        B[2 * j + 1, 0] = b[j]
    rate = math.sqrt(float(np.max(a)))
    K = control.place(A, B, -rate * np.linspace(0.6, 1.4, 2 * N))
    x0 = np.zeros(2 * N)
    x0[0::2] = -zE
    sol = solve_ivp(lambda _t, x: (A - B @ K) @ x, (0, t_end), x0, rtol=1e-11, atol=1e-15, dense_output=True,
                    method="DOP853")
    t = np.linspace(0, t_end, n)
    return t, sol.sol(t)[0::2] + zE[:, None]


def _with_damping(P, c):
    return dataclasses.replace(P, damping_N_s_per_m=np.tile(np.asarray(c, float), (P.trials, 1)))


def test_nominal_rig_has_nothing_to_reach(shipped_rig):
    sb = start_bound(shipped_rig, nominal_sample(shipped_rig))
    assert sb.fraction.max() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(sb.target_m, 0.0, atol=1e-15)


def test_a_theta_offset_alone_moves_the_rig_along_its_equilibria(shipped_rig):
    """θ0's offset keeps the setpoints an equilibrium pair (of another angle): nothing to reach for any command,
    while the speed-limited programme, whose magnet starts off that equilibrium, needs room that grows with it."""
    from tuner.tuning.startup import speed_limited_bound

    frac = []
    for rel in (0.01, 0.05):
        r = shipped_rig.with_uncertainty(0.0, theta0_rel=rel)
        V = box_vertices(r)
        assert start_bound(r, V).window_fraction.max() < 1e-12
        frac.append(float(np.max(speed_limited_bound(r, V, [0, V.trials - 1]).fraction)))
    assert 0 < frac[0] < frac[1]


@pytest.mark.parametrize("vertex", [3, 77, 100])
def test_identity_on_the_linear_closed_loop(shipped_rig, vertex):
    """∫ p e^{−pt} z_i dt of a stabilised linear trajectory equals X_i (with damping, on box vertices)."""
    P = _with_damping(box_vertices(shipped_rig), [0.02, 0.05])
    sb = start_bound(shipped_rig, P)
    t, z = _linear_trajectory(shipped_rig, P, vertex, sb.angle_rad[vertex])
    for i in range(2):
        avg = weighted_average(t, z[i], sb.rate_1_s[vertex, i])
        assert avg == pytest.approx(sb.target_m[vertex, i], rel=1e-6)
        # and the ball passes X on its side
        assert (z[i].max() >= sb.target_m[vertex, i]) if sb.target_m[vertex, i] > 0 else \
            (z[i].min() <= sb.target_m[vertex, i])
    # linearised about another equilibrium (the servo's θ0 + δθ), X moves only at second order
    t, z = _linear_trajectory(shipped_rig, P, vertex, shipped_rig.magnet.theta0_rad + P.theta_offset_rad[vertex])
    for i in range(2):
        assert weighted_average(t, z[i], sb.rate_1_s[vertex, i]) == pytest.approx(sb.target_m[vertex, i], rel=0.02)


@settings(max_examples=15)
@given(rigs(damping=True),
       st.integers(0, 2 ** 31 - 1))
def test_identity_on_random_rigs(rig, seed):
    """Property: on random rigs (1–4 balls, damping) and a random draw from a ±3 % box, every ball's weighted
    average of the stabilised linear trajectory equals X for its reported partner."""
    if rig.n_balls < 2:
        sb = start_bound(rig, nominal_sample(rig))
        assert np.all(sb.fraction == 0) and np.all(np.isnan(sb.target_m))
        return
    a = 2 * rig.gravity_m_s2 / np.array([b.gap_compensation_m + tuner.equilibrium_gaps(rig)[j]
                                         for j, b in enumerate(rig.balls)])
    if np.min(np.abs(np.subtract.outer(a, a)) + np.eye(len(a)) * 1e9) < 0.05 * a.max():
        return                                    # nearly uncontrollable: the placement is ill-posed
    r = rig.replace(uncertainty=Uncertainty(0.01, 0.03, 0.03, 0.01))
    P = sample_uncertainty(r, 1, seed)
    sb = start_bound(r, P)
    if not np.all(np.isfinite(sb.target_m)):
        return
    t, z = _linear_trajectory(r, P, 0, sb.angle_rad[0], t_end=40 / math.sqrt(a.min()), n=200001)
    for i in range(r.n_balls):
        avg = weighted_average(t, z[i], sb.rate_1_s[0, i])
        assert avg == pytest.approx(sb.target_m[0, i], rel=1e-5, abs=1e-12)


def test_nonlinear_simulation_never_beats_the_bound(shipped_rig):
    """The shipped controller on 300 box draws: no rig it levitates is one that either bound calls impossible,
    and where it levitates at a small box its nonlinear weighted average is X within the linearisation."""
    from tuner.export import read_controller
    from tuner.sim.simulate import simulate
    from tuner.tuning.startup import speed_limited_bound

    cfg = read_controller(PROBLEMS.parent / "results/sun2018/controller.yaml").config
    P = sample_uncertainty(shipped_rig, 300, 11)
    res = simulate(shipped_rig, cfg, plant=P, duration_s=1.0, record=False)
    lev = np.flatnonzero(res.levitated)
    assert lev.size > 5
    sb = start_bound(shipped_rig, P)
    assert not np.any(sb.impossible[lev])
    assert sb.impossible.sum() > 5               # the bound does find impossible rigs in the file's box
    lp = speed_limited_bound(shipped_rig, P, lev[:20])
    assert not np.any(lp.impossible)
    small = shipped_rig.with_uncertainty(0.15)
    Q = sample_uncertainty(small, 6, 3)
    sq = start_bound(small, Q)
    checked = 0
    for i in range(Q.trials):
        one = Q.take(i)
        r = simulate(small, cfg, plant=one, duration_s=1.0, record=True)
        if not r.levitated[0]:
            continue
        t = np.r_[0.0, r.t + cfg.sample_time_s]
        for b in range(2):
            avg = weighted_average(t, np.r_[0.0, r.z[:, b]], sq.rate_1_s[i, b])
            assert avg == pytest.approx(sq.target_m[i, b], rel=0.1)
        checked += 1
    assert checked >= 2


def test_speed_limited_programme_is_converged_and_solver_independent(shipped_rig):
    """A finer step and another solver (HiGHS) give the same value; it is never below the analytic bound."""
    import cvxpy as cp

    from tuner.tuning import startup as lp

    small = shipped_rig.with_uncertainty(0.15)
    Q = sample_uncertainty(small, 4, 3)
    base = lp.speed_limited_bound(small, Q)
    fine = lp.speed_limited_bound(small, Q, step_s=lp.STEP_S / 2)
    np.testing.assert_allclose(fine.fraction, base.fraction, rtol=5e-3)
    analytic = start_bound(small, Q).window_fraction
    assert np.all(base.fraction >= analytic * (1 - 1e-3))
    if "HIGHS" in cp.installed_solvers():
        orig = cp.Problem.solve

        def highs(self, *a, **kw):
            kw["solver"] = "HIGHS"
            return orig(self, *a, **kw)

        cp.Problem.solve = highs
        try:
            other = lp.speed_limited_bound(small, Q)
        finally:
            cp.Problem.solve = orig
        np.testing.assert_allclose(other.fraction, base.fraction, rtol=1e-4)
    # a ten times faster servo needs less room, never more
    fast = small.replace(servo=dataclasses.replace(small.servo, max_speed_rad_s=small.servo.max_speed_rad_s * 10))
    assert np.all(lp.speed_limited_bound(fast, Q).fraction <= base.fraction * (1 + 1e-6))


def test_largest_scale_is_the_edge(shipped_rig):
    from tuner.report.startup import largest_scale, worst_vertex_fraction

    s = largest_scale(shipped_rig)
    assert s is not None and 0 < s < 1
    assert worst_vertex_fraction(shipped_rig.with_uncertainty(s)) < 1 <= \
        worst_vertex_fraction(shipped_rig.with_uncertainty(s * (1 + 1e-9)))


def test_with_uncertainty(shipped_rig):
    r = shipped_rig.with_uncertainty(0.5, theta0_rel=0.2)
    assert r.uncertainty.force_constant_rel == pytest.approx(0.025)
    assert r.uncertainty.theta0_rel == 0.2
    with pytest.raises(TypeError):
        shipped_rig.with_uncertainty(1.0, stiffness_rel=0.1)


def test_cli_json_and_markdown(tmp_path, capsys):
    md = tmp_path / "s.md"
    code = main(["startup", str(PROBLEMS / "sun2018.yaml"), "--rigs", "50", "--speed-rigs", "5", "--markdown",
                 str(md), "--controller", str(PROBLEMS.parent / "results/sun2018/controller.yaml"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("setpoints_m", "window_m", "vertices", "draws", "largest_box_scale", "largest_tolerance_alone",
                "speed_limited", "nominal_window_fraction"):
        assert key in out
    assert out["vertices"]["rigs"] == 128 and out["draws"]["rigs"] == 50
    assert out["speed_limited"]["draws"]["rigs"] == 5
    c = out["controller"]
    assert c["rigs"] == 50 and c["levitated_but_impossible"] == 0 and c["levitated_but_speed_impossible"] == 0
    assert md.read_text().startswith("# Start-up bound")
    # an existing target is refused before anything runs, and left alone
    md.write_text("keep")
    code = main(["startup", str(PROBLEMS / "sun2018.yaml"), "--markdown", str(md)])
    err = capsys.readouterr().err
    assert code == 2 and md.read_text() == "keep" and err.count("\n") == 1


@pytest.mark.parametrize("args", [["--rigs", "-1"], ["--rigs", "300000"], ["--box-scale", "nan"],
                                  ["--box-scale", "-1"], ["--speed-rigs", "2000"], ["--seed", "-3"]])
def test_cli_bad_input_is_one_line(args, capsys, tmp_path):
    md = tmp_path / "never.md"
    code = main(["startup", str(PROBLEMS / "sun2018.yaml"), *args, "--markdown", str(md)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not md.exists()
