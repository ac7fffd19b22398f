"""Tuning: known optima, structural limits, verification, infeasibility reasons, CLI."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import PROBLEMS, degenerate_rig, random_gains, rigs
from tuner.analysis.routh import routh_column
from tuner.cli import main
from tuner.model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix
from tuner.model.plant import linearise, operating_point
from tuner.tuning import TuningResult, limits, problem_from_rig, static_sensitivity, verify
from tuner.tuning import tune as _tune
from tuner.tuning.polynomial import disk_map, sector_product, shift

INF = math.inf


def tune(problem, **kw):
    """The optimisation alone: these tests check optima and certificates, not the nonlinear check."""
    return _tune(problem, simulate=False, **kw)


def test_tune_runs_the_nonlinear_check(paper_rig):
    res = _tune(problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", objective="decay",
                                 min_damping=0.5, starts=2))
    # the servo-model optimum (kd ≈ 140 rad·s/m) is eigenvalue-stable but loses a ball to quantisation
    assert res.status == "verification_failed" and "nonlinear simulation failed" in res.reason
    ok = _tune(problem_from_rig(paper_rig, starts=2))          # the file's defaults: full model, S ≤ 50
    assert ok.ok and ok.certificate["simulation"]["passed"]


def _roots(rng, n):
    k = n // 2
    re = -rng.uniform(0.1, 3, k)
    im = rng.uniform(0, 3, k)
    return np.concatenate([re + 1j * im, re - 1j * im])


@given(st.integers(0, 2 ** 32 - 1), st.sampled_from([2, 4, 6]))
def test_region_transforms_match_roots(seed, n):
    rng = np.random.default_rng(seed)
    lam = _roots(rng, n)
    c = list(np.real(np.poly(lam)))
    alpha = rng.uniform(0, 3)
    assert all(r > 0 for r in routh_column(shift(c, alpha))) == bool(np.all(lam.real < -alpha))
    zeta = rng.uniform(0.05, 0.95)
    z = -lam.real / np.abs(lam)
    if abs(z.min() - zeta) > 1e-6:
        assert all(r > 0 for r in routh_column(sector_product(c, math.asin(zeta)))) == bool(z.min() > zeta)
    R = rng.uniform(0.5, 4)
    if np.min(np.abs(np.abs(lam) - R)) > 1e-6:
        assert all(r > 0 for r in routh_column(disk_map(c, R))) == bool(np.all(np.abs(lam) < R))


@given(rigs(servo=True, damping=True), st.integers(0, 2 ** 32 - 1))
def test_servo_pole_sum_does_not_depend_on_gains(rig, seed):
    lin = linearise(operating_point(rig))
    rng = np.random.default_rng(seed)
    sums = [np.sum(np.linalg.eigvals(closed_loop_matrix(lin, random_gains(rng, lin), "servo"))).real
            for _ in range(3)]
    expected = -(rig.servo.kd3_N_m_s_per_rad / rig.servo.inertia_kg_m2 + np.sum(lin.gamma))
    np.testing.assert_allclose(sums, expected, rtol=1e-6)
    lim = limits(lin, "servo")
    assert lim.max_decay == pytest.approx(-expected / (2 * lin.n_balls + 2))


@given(rigs(n_balls=2, servo=False), st.integers(0, 2 ** 32 - 1))
def test_static_sensitivity_matches_closed_loop_dc_gain(rig, seed):
    lin = linearise(operating_point(rig))
    g = random_gains(np.random.default_rng(seed), lin)
    S = static_sensitivity(lin, g)
    # independent: steady state of ẋ = (A − BK)x − B K E n, with E mapping offsets to the z states
    K = g.vector[None, :]
    A = lin.A - lin.B @ K
    if abs(np.linalg.det(A)) < 1e-12 * np.linalg.norm(A) ** 4:
        return
    E = np.zeros((4, 2))
    E[0, 0] = E[2, 1] = 1.0
    X = np.linalg.solve(A, lin.B @ K @ E)       # x_ss = A⁻¹ B K E n
    np.testing.assert_allclose(X[[0, 2], :], S, rtol=1e-7, atol=1e-12 * np.max(np.abs(S)))


def test_ideal_decay_with_a_frequency_bound(paper_rig):
    # every pole inside |λ| ≤ ω_max: α ≤ ω_max, attained by a quadruple real pole at −ω_max (which full
    # state feedback can place and which meets ζ ≥ ζ_min). That optimum is maximally degenerate: the
    # factored NLP must get within 0.5 % (the target of benchmarks/bench_tune.py), beat the LMI certificate and
    # respect the bound (its quadruple pole is ill-conditioned, so it caps t below it until the eigenvalues verify).
    prob = problem_from_rig(paper_rig, max_static_sensitivity=INF, model="ideal", objective="decay",
                            min_damping=0.7, max_natural_frequency=200.0, starts=4)
    res = tune(prob)
    assert res.ok, res.reason
    assert res.solver_stats["formulation"] == "factor"
    assert res.limits["max_decay_rate_1_s"] == pytest.approx(200.0)
    assert res.certificate["lmi"]["status"] == "optimal"
    assert res.certificate["lmi"]["alpha_certified_1_s"] < 0.995 * 200.0 <= res.metrics["decay_rate_1_s"] <= 200.0
    assert res.metrics["min_damping"] >= 0.7 - 1e-6 and res.metrics["max_natural_frequency_rad_s"] <= 200.0001
    # the NLP optimum is the quadruple pole itself, whose eigenvalues do not verify: t was capped below it
    assert res.certificate["relative_cap_below_the_nlp_optimum"] > 0
    # the bound is attainable: the placement of (s + 200)⁴ is feasible and verifies
    from tuner.tuning import verify as _verify
    lin = prob.nominal()
    K = np.ravel(control_place_quadruple(lin, 198.0))     # a quadruple root: eigenvalues spread by ~0.2
    best = _verify(TuningResult(status="optimal", problem=prob, gains=Gains.from_vector(K)))
    assert best.ok and best.metrics["decay_rate_1_s"] == pytest.approx(198.0, rel=2e-3)


def control_place_quadruple(lin, w):
    """Gains giving the closed-loop polynomial (s + w)⁴ (Ackermann on the affine map of the gains)."""
    b = closed_loop_basis(lin, "ideal")
    target = np.poly([-w] * 4)
    return np.linalg.solve(b.Q[:, 1:].T, (target - b.p0)[1:])


def test_servo_decay_reaches_the_pole_sum_limit(paper_rig):
    res = tune(problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", objective="decay",
                                min_damping=0.5, starts=4))
    assert res.ok, res.reason
    lim = res.limits["max_decay_rate_1_s"]
    assert lim == pytest.approx((0.29 / 6.3e-4) / 6)
    # the factored NLP lands on a limit design with a (near) triple complex pair, whose eigenvalues are
    # accurate to ~ε^(1/3) only: the verified α is at the bound within 1e-4, which ends the multi-start
    assert res.metrics["decay_rate_1_s"] == pytest.approx(lim, rel=1e-4) and res.metrics["decay_rate_1_s"] <= lim
    np.testing.assert_allclose(res.poles.real, -lim, rtol=1e-4)      # all six poles on one vertical line
    assert res.multistart["stopped_at_structural_limit"]


def test_damping_objective_beats_random_search(paper_rig):
    prob = problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", objective="damping", min_decay=20.0,
                            starts=4)
    res = tune(prob)
    assert res.ok, res.reason
    best = res.metrics["min_damping"]
    lin = prob.nominal()
    rng = np.random.default_rng(7)
    K = res.gains.vector * (1 + 0.05 * rng.standard_normal((3000, 4)))
    for k in K:
        lam = np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(k), "servo"))
        if np.max(lam.real) < -20.0:
            assert np.min(-lam.real / np.abs(lam)) <= best + 1e-6


def test_infeasible_decay_beyond_the_limit_has_a_reason(paper_rig):
    res = tune(problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", min_decay=80.0, starts=2))
    assert res.status == "infeasible" and res.gains is None
    assert "poles' sum is fixed" in res.reason and "76.7" in res.reason


def test_unmet_sensitivity_bound_names_the_constraint(paper_rig):
    # two starts that find nothing prove nothing: not "infeasible", and the best point is reported
    res = tune(problem_from_rig(paper_rig, model="servo", min_damping=0.5, max_static_sensitivity=5.0, starts=2))
    assert res.status == "no_solution_found" and "static sensitivity" in res.reason
    assert res.gains is None and res.best_point["meets_spec"] is False and len(res.best_point["gains"]) == 4


def test_uncontrollable_rig_is_infeasible():
    rig = degenerate_rig()
    res = tune(problem_from_rig(rig, model="ideal", starts=2, max_natural_frequency=100.0))
    assert res.status == "infeasible" and "uncontrollable" in res.reason


def test_verification_demotes_a_bad_result(paper_rig):
    prob = problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", starts=1)
    bad = TuningResult(status="optimal", problem=prob, gains=Gains.from_vector([-91745.97, -1326.62, 117989.58,
                                                                                1601.62]))
    out = verify(bad)
    assert out.status == "verification_failed" and out.gains is None and "unstable" in out.reason


def test_lmi_backend_certifies_and_refuses(paper_rig):
    prob = problem_from_rig(paper_rig, max_static_sensitivity=INF, model="ideal", objective="decay", min_damping=0.5,
                            max_natural_frequency=150.0)
    res = tune(prob, method="cvxpy")
    assert res.ok and res.metrics["decay_rate_1_s"] >= res.objective_value * (1 - 1e-6)
    assert min(res.certificate["X_eigenvalues"]) >= 1 - 1e-6
    lam = np.linalg.eigvals(closed_loop_matrix(prob.nominal(), res.gains, "ideal"))     # the certified spec
    assert -np.max(lam.real) >= res.objective_value * (1 - 1e-6) and np.max(np.abs(lam)) <= 150.0 * (1 + 1e-6)
    assert np.min(-lam.real / np.abs(lam)) >= 0.5 - 1e-6
    # Refused by the LMI itself (no structural limit applies without ω_max), for a decay rate that no gains in
    # the box reach: the poles' product is c4 = a1 a2 − a2 b1 kp1 − a1 b2 kp2 ≥ α⁴ (every |λ| ≥ α), so
    # α ≤ (a1 a2 + (|a2 b1| + |a1 b2|) kp_bound)^(1/4).
    free = replace(prob, max_natural_frequency=None)
    lin = free.nominal()
    a, b = lin.a, lin.b
    alpha_box = (a[0] * a[1] + (abs(a[1] * b[0]) + abs(a[0] * b[1])) * free.kp_bound) ** 0.25
    assert limits(lin, "ideal", None).max_decay is None
    bad = tune(replace(free, min_decay=1.05 * alpha_box), method="cvxpy")
    assert bad.status != "optimal" and bad.gains is None
    assert "cvxpy_status" in bad.solver_stats and bad.solver_stats["solver"] == "clarabel (cvxpy)", bad.solver_stats


def test_robust_design_holds_on_every_vertex(paper_rig):
    prob = problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", objective="robust", min_damping=0.2,
                            starts=3)
    res = tune(prob)
    assert res.ok, res.reason
    for lin in prob.plants():
        lam = np.linalg.eigvals(closed_loop_matrix(lin, res.gains, "servo"))
        assert np.min(-lam.real / np.abs(lam)) >= 0.2 - 1e-6
    assert len(prob.plants()) == 1 + 2 ** 3           # k/m of each ball and θ0: 8 vertices


def test_center_objective_is_inside_the_polyhedron(paper_rig):
    res = tune(problem_from_rig(paper_rig, max_static_sensitivity=INF, model="ideal", objective="center",
                                min_damping=0.5, max_natural_frequency=200.0, starts=2))
    assert res.ok and res.certificate["radius_rad_per_m"] > 0
    assert res.metrics["decay_rate_1_s"] > 0


def test_tune_cli_json_and_out(tmp_path, capsys):
    out = tmp_path / "gains.yaml"
    code = main(["tune", str(PROBLEMS / "sun2018-decay.yaml"), "--starts", "2", "--out", str(out), "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["status"] == "optimal"
    for key in ("status", "gains", "decay_rate", "min_damping", "poles", "static_sensitivity"):
        assert key in rep
    assert len(rep["gains"]) == 4 and out.exists() and "tuner-gains/2" in out.read_text()   # the design
    code = main(["check", str(PROBLEMS / "sun2018-decay.yaml"), str(out), "--json"])
    assert json.loads(capsys.readouterr().out)["stable"] is True


def test_tune_cli_infeasible_exit_3_writes_nothing(tmp_path, capsys):
    out = tmp_path / "gains.yaml"
    code = main(["tune", str(PROBLEMS / "sun2018-decay.yaml"), "--model", "servo", "--min-decay", "90",
                 "--out", str(out), "--json"])
    cap = capsys.readouterr()
    assert code == 3 and json.loads(cap.out)["status"] == "infeasible" and not out.exists()
    assert list(tmp_path.iterdir()) == [] and "poles' sum" in cap.err


@pytest.mark.parametrize("argv,fragment", [
    (["--min-damping", "1.5"], "min_damping must be in [0, 1)"),
    (["--min-decay", "-1"], "min_decay must be a finite number >= 0"),
    (["--starts", "0"], "starts must be in 1 … 10000"),
    (["--out", "/no/such/dir/g.yaml"], "must be in an existing directory"),
    (["--objective", "center"], "center needs --model ideal"),
    (["--method", "cvxpy"], "cvxpy synthesises full state feedback and needs --model ideal"),
])
def test_tune_bad_input(capsys, argv, fragment):
    code = main(["tune", str(PROBLEMS / "sun2018-decay.yaml"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1, err


def test_margin_objective_beats_the_decay_design_and_its_neighbours(paper_rig):
    from tuner.analysis.robustness import margins

    prob = problem_from_rig(paper_rig, objective="margin", starts=3)       # full model, ζ ≥ 0.3, S ≤ 50
    res = tune(prob)
    assert res.ok, res.reason
    lin = prob.nominal()
    best = margins(lin, res.gains, "full")["disk_margin"]
    assert res.objective_value == pytest.approx(best, rel=1e-3)
    decay = tune(problem_from_rig(paper_rig, objective="decay", starts=2))
    assert best > margins(lin, decay.gains, "full")["disk_margin"]
    rng = np.random.default_rng(3)
    from tuner.tuning.problem import metrics
    for _ in range(40):                     # feasible neighbours do not do better (local optimality)
        g = Gains.from_vector(res.gains.vector * (1 + 0.01 * rng.standard_normal(4)))
        m = metrics(lin, g, "full")
        if m["min_damping"] >= 0.3 and m["static_sensitivity"] <= 50 and m["decay_rate_1_s"] > 0:
            assert margins(lin, g, "full")["disk_margin"] <= best * (1 + 1e-3)


@pytest.mark.parametrize("kw,check", [
    ({"min_disk_margin": 0.065}, "disk"),
    ({"max_noise_rad": 0.008}, "noise"),
])
def test_margin_and_noise_constraints_hold_on_any_objective(paper_rig, kw, check):
    from tuner.analysis.robustness import margins, noise_angle_rms

    res = tune(problem_from_rig(paper_rig, starts=2, **kw))          # decay objective, file defaults
    assert res.ok, res.reason
    lin = linearise(operating_point(paper_rig))
    if check == "disk":
        assert margins(lin, res.gains, "full")["disk_margin"] >= 0.065
    else:
        assert noise_angle_rms(paper_rig, res.gains)["value_rad"] <= 0.008 * (1 + 1e-9)
    free = tune(problem_from_rig(paper_rig, starts=2))
    assert res.metrics["decay_rate_1_s"] <= free.metrics["decay_rate_1_s"] * (1 + 1e-6)   # a constraint costs


@pytest.mark.slow                 # ~30–55 s: eight robust designs in the bisection on ρ
def test_radius_objective_enlarges_the_certified_box(paper_rig):
    from tuner.analysis.robustness import robustness_radius

    prob = problem_from_rig(paper_rig, objective="radius", min_damping=0.05, starts=2)
    res = tune(prob)
    assert res.ok, res.reason
    rho = res.objective_value
    assert rho > 0.01
    # every vertex of the designed box meets ζ ≥ 0.05, by eigenvalues
    box = paper_rig.replace(uncertainty=paper_rig.uncertainty.__class__(rho, rho, 0.0, rho))
    from tuner.tuning import uncertainty_vertices
    for rig in uncertainty_vertices(box):
        lam = np.linalg.eigvals(closed_loop_matrix(linearise(operating_point(rig)), res.gains, "full"))
        assert np.min(-lam.real / np.abs(lam)) >= 0.05 - 1e-6
    base = tune(problem_from_rig(paper_rig, starts=2))
    assert robustness_radius(prob.nominal(), res.gains, "full", samples=2000)["value"] > \
        robustness_radius(prob.nominal(), base.gains, "full", samples=2000)["value"]


def test_radius_bisection_shares_one_time_limit(paper_rig, monkeypatch):
    """--time-limit bounds the whole bisection on ρ (each step gets what is left; it was the full limit a step,
    8 × in all): with a step that takes 40 % of the limit, two steps get 100 and 60 s, a third 20 s, then the
    bisection stops, with a time_limit status when no step verified."""
    import time

    from tuner.tuning import solve

    clock = [1000.0]
    given = []

    def fake(problem, method):
        given.append(problem.time_limit_s)
        clock[0] += 40.0
        return solve.TuningResult(status="no_solution_found", problem=problem, method="fake", reason="fake")

    monkeypatch.setattr(time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(solve, "_tune", fake)
    res = solve._radius(problem_from_rig(paper_rig, objective="radius", time_limit_s=100.0), "casadi")
    assert given == pytest.approx([100.0, 60.0, 20.0]) and res.status == "time_limit"
    assert "3 of 8 bisection steps" in res.reason


def test_the_tuning_defaults_are_declared_once_in_the_schema():
    """The parameter file's ``tuning`` keys, :class:`TuningDefaults` and :class:`TuningProblem` take one set of
    defaults, the schema's (they were typed three times); a problem field of another name maps to its key."""
    import dataclasses

    from tuner.model import schema
    from tuner.model.rig import TuningDefaults
    from tuner.tuning.problem import TuningProblem

    keys = {f.key: f.default for f in schema.TUNING.fields}
    file_fields = {f.name: f.default for f in dataclasses.fields(TuningDefaults)}
    assert set(file_fields) == set(keys)
    for k, v in file_fields.items():
        assert v == (() if k == "disturbances" else keys[k]), k
    renamed = {"min_decay": "min_decay_1_s", "max_natural_frequency": "max_natural_frequency_rad_s"}
    shared = 0
    for f in dataclasses.fields(TuningProblem):
        key = renamed.get(f.name, f.name)
        if key in keys and key not in ("kp_bound_rad_per_m", "kd_bound_rad_s_per_m", "disturbances", "model"):
            assert f.default == keys[key], f.name
            shared += 1
    assert shared == 10
