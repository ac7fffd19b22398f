"""The pid structure (``controller.structure: pid``): the law, its linear models, its files.

Each claim is checked against a computation that does not share the code it checks: the law against its
difference equations written out here sample by sample; the polynomial bases against the state matrices
(and both against a loop assembled here from the physics with scipy's ``cont2discrete``); the static
sensitivity against the steady state of that loop; the simulation's integrator against what it must
reach at rest (the combination Σ ki_j z_j nulled on a rig whose equilibrium is off the setpoints).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

import tuner
from conftest import PROBLEMS, random_gains, rigs
from test_discrete import _match
from tuner.errors import TunerInputError
from tuner.model import discrete
from tuner.model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix
from tuner.model.plant import linearise, operating_point
from tuner.rigside.controller import ControllerConfig, RigController
from tuner.tuning.problem import static_sensitivity

DESIGN = Gains(kp=(-3255.610278, 4048.720012), kd=(-29.52484046, 32.9615799))
KI = (-250.0, -120.0)


def pid_rig(ki=KI, name="sun2018.yaml"):
    return tuner.load_rig(PROBLEMS / name).with_integral_gains(ki)


# ---------------------------------------------------------------- the law
def _config(ki, limits=(-1.0, 1.0)):
    return ControllerConfig(sample_time_s=1e-3, kp_rad_per_m=(30.0, -20.0), kd_rad_s_per_m=(0.5, -0.3),
                            derivative_filter_s=2e-3, computation_delay_samples=0, setpoint_gaps_m=(3e-3, 2e-3),
                            theta0_rad=0.6, angle_limits_rad=limits, reference_filter_s=0.0,
                            integral_gains_rad_per_m_s=ki)


def _by_hand(cfg, ys, refs):
    """The difference equations of docs/export-format.md (format 1.3), one sample at a time, in plain Python."""
    T, tau = cfg.sample_time_s, cfg.derivative_filter_s
    kp, kd, ki = cfg.kp_rad_per_m, cfg.kd_rad_s_per_m, cfg.integral_gains_rad_per_m_s
    lo, hi = cfg.angle_limits_rad
    z_prev, v, Q, out, held = None, [0.0, 0.0], 0.0, [], 0
    for y, r in zip(ys, refs):
        z = [d - yj for d, yj in zip(cfg.setpoint_gaps_m, y)]
        if z_prev is None:
            z_prev = z
        v = [(tau * vj + zj - zp) / (tau + T) for vj, zj, zp in zip(v, z, z_prev)]
        z_prev = z
        e = [zj - rj for zj, rj in zip(z, r)]
        step = T * sum(k * x for k, x in zip(ki, e))
        pd = sum(p * x + d * vj for p, d, x, vj in zip(kp, kd, e, v))
        raw = cfg.theta0_rad - (pd + Q + step)
        if not ((raw >= hi and step < 0) or (raw <= lo and step > 0)):
            Q += step
        else:
            held += 1
        out.append(min(max(cfg.theta0_rad - (pd + Q), lo), hi))
    return np.array(out), held


@pytest.mark.parametrize("limits", [(-1.0, 1.0), (0.585, 0.605)])     # the second saturates: the anti-windup acts
def test_law_is_its_difference_equations(limits):
    rng = np.random.default_rng(4)
    cfg = _config((-2500.0, -1200.0), limits)
    ys = np.array(cfg.setpoint_gaps_m) + 2e-4 * np.cumsum(rng.standard_normal((300, 2)), axis=0) / 10
    refs = np.where(np.arange(300)[:, None] > 150, [[2e-5, 0.0]], 0.0)
    ctl = RigController(cfg, trials=1)
    got = np.array([ctl.step(y[None, :], r[None, :])[0] for y, r in zip(ys, refs)])
    want, held = _by_hand(cfg, ys, refs)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    if limits[1] < 1:
        assert held > 5 and np.any(got == limits[1]) and np.any(got == limits[0])     # the case does saturate


def test_pd_structure_is_the_pd_law_bit_for_bit():
    rng = np.random.default_rng(5)
    ys = 3e-3 + 1e-4 * rng.standard_normal((50, 2))
    a = RigController(_config(None), 3)
    b = RigController(dataclasses.replace(_config(None)), 3)
    for y in ys:
        np.testing.assert_array_equal(a.step(np.tile(y, (3, 1))), b.step(np.tile(y, (3, 1))))
    assert a._q_int.tolist() == [0.0, 0.0, 0.0] and _config(None).structure == "pd" and _config(KI).structure == "pid"


def test_per_trial_integral_gains_need_the_pid_structure():
    with pytest.raises(ValueError, match="pid structure"):
        RigController(_config(None), 2, ki=np.ones((2, 2)))


# ---------------------------------------------------------------- the linear models
@pytest.mark.parametrize("model", ["ideal", "servo", "full"])
def test_continuous_basis_roots_are_the_matrix_eigenvalues(model):
    lin = linearise(operating_point(pid_rig()))
    B = closed_loop_basis(lin, model)
    roots = np.sort_complex(np.roots(B.coefficients(DESIGN.vector[None, :])[0]))
    eig = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(lin, DESIGN, model)))
    pd = closed_loop_basis(linearise(operating_point(pid_rig().with_structure("pd"))), model)
    assert B.degree == pd.degree + 1          # one more state: the integrator
    np.testing.assert_allclose(roots, eig, rtol=1e-8, atol=1e-8)


def reference_loop_pid(rig, gains, ki):
    """Φ of the sampled pid loop from the physics (as tests/test_discrete.py's reference_loop), plus the
    integrator: state [balls, θ, θ̇, held command, v_j, z_j[k−1], Q[k−1], pending (D)]."""
    lin = linearise(operating_point(rig.with_structure("pd")))
    c, sv = rig.controller, rig.servo
    T, tau, D = c.sample_time_s, c.derivative_filter_s, c.computation_delay_samples
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    N = rig.n_balls
    nb, nc = 2 * N, 2 * N + 2
    Ac, Bc = np.zeros((nc, nc)), np.zeros((nc, 1))
    for j in range(N):
        Ac[2 * j, 2 * j + 1] = 1.0
        Ac[2 * j + 1, 2 * j] = lin.a[j]
        Ac[2 * j + 1, 2 * j + 1] = -lin.gamma[j]
        Ac[2 * j + 1, nb] = lin.b[j]
    Ac[nb, nb + 1] = 1.0
    Ac[nb + 1, nb], Ac[nb + 1, nb + 1], Bc[nb + 1, 0] = -kp3 / J, -kd3 / J, kp3 / J
    Ad, Bd, *_ = cont2discrete((Ac, Bc, np.eye(nc), np.zeros((nc, 1))), T, method="zoh")
    i_h, i_v = nc, nc + 1
    i_p = i_v + N
    i_q = i_p + N
    i_d = i_q + 1
    n = i_d + D
    kp, kd, ki = np.asarray(gains.kp), np.asarray(gains.kd), np.asarray(ki, float)
    a, b = tau / (tau + T), 1.0 / (tau + T)
    Z = np.zeros((N, n))
    for j in range(N):
        Z[j, 2 * j] = 1.0
    V = a * np.eye(N, n, i_v) + b * (Z - np.eye(N, n, i_p))
    Qk = np.eye(1, n, i_q)[0] + T * (ki @ Z)                       # Q[k]
    U = -(kp @ Z + kd @ V) - Qk
    applied = np.eye(1, n, i_d)[0] if D else U
    jump = np.zeros((nc, n))
    if sv.derivative_on == "error":
        jump[nb + 1] = (kd3 / J) * (applied - np.eye(1, n, i_h)[0])
    Phi = np.zeros((n, n))
    Phi[:nc] = Ad @ (np.eye(nc, n) + jump) + Bd @ applied[None, :]
    Phi[i_h] = applied
    Phi[i_v:i_v + N] = V
    Phi[i_p:i_p + N] = Z
    Phi[i_q] = Qk
    if D:
        Phi[i_d] = U
    return Phi


def test_sampled_loop_against_the_physics():
    rig = pid_rig()
    lin = linearise(operating_point(rig))
    ref = np.linalg.eigvals(reference_loop_pid(rig, DESIGN, KI))
    z = discrete.poles_z(lin, DESIGN)
    rest = _match(z, ref, 1e-7)
    a = rig.controller.derivative_filter_s / (rig.controller.derivative_filter_s + rig.controller.sample_time_s)
    assert np.all(np.minimum(np.abs(rest), np.abs(rest - a)) < 1e-6)     # the reference's redundant states
    _match(discrete.discrete_basis(lin).z_roots(DESIGN.vector), z, 1e-7)
    _match(discrete.discrete_basis(lin, decay_rate=5.0).z_roots(DESIGN.vector), z, 1e-7)
    assert np.max(np.abs(z)) < 1                  # a stable design: the test is not of an unstable loop


@settings(max_examples=25, deadline=None)
@given(rigs(servo=True, controller=True, damping=True), st.integers(0, 2 ** 32 - 1))
def test_random_rigs_basis_matrix_and_physics_agree(rig, seed):
    rng = np.random.default_rng(seed)
    lin0 = linearise(operating_point(rig))
    g = random_gains(rng, lin0, scale=0.3)
    ki = tuple(rng.normal(0, 5 * float(np.max(lin0.a) / np.min(np.abs(lin0.b))), rig.n_balls))
    r = rig.with_integral_gains(ki)
    lin = linearise(operating_point(r))
    z = discrete.poles_z(lin, g)
    _match(z, np.linalg.eigvals(reference_loop_pid(r, g, ki)), 1e-6)
    _match(discrete.discrete_basis(lin).z_roots(g.vector), z, 1e-6)
    for model in ("ideal", "servo", "full"):
        roots = np.roots(closed_loop_basis(lin, model).coefficients(g.vector[None, :])[0])
        eig = np.linalg.eigvals(closed_loop_matrix(lin, g, model))
        _match(roots, eig, 1e-5)


def test_static_sensitivity_is_the_steady_state_of_the_loop():
    """S from the formula against the DC solution of the ideal loop with a sensor offset n_i (a state matrix
    built here: balls, integrator q̇ = Σ ki (z + n); u = −Σ kp (z + n) − kd ż − q)."""
    rig = pid_rig()
    lin = linearise(operating_point(rig))
    N = rig.n_balls
    kp, kd, ki = np.array(DESIGN.kp), np.array(DESIGN.kd), np.array(KI)
    n = 2 * N + 1
    A = np.zeros((n, n))
    for j in range(N):
        A[2 * j, 2 * j + 1] = 1.0
        A[2 * j + 1, 2 * j] = lin.a[j]
        A[2 * j + 1, 2 * j + 1] = -lin.gamma[j]
        for i in range(N):
            A[2 * j + 1, 2 * i] -= lin.b[j] * kp[i]
            A[2 * j + 1, 2 * i + 1] -= lin.b[j] * kd[i]
        A[2 * j + 1, n - 1] = -lin.b[j]
        A[n - 1, 2 * j] = ki[j]
    assert np.max(np.linalg.eigvals(A).real) < 0
    S = static_sensitivity(lin, DESIGN)
    for i in range(N):
        Bn = np.zeros(n)
        for j in range(N):
            Bn[2 * j + 1] = -lin.b[j] * kp[i]
        Bn[n - 1] = ki[i]
        x = -np.linalg.solve(A, Bn)
        np.testing.assert_allclose(S[:, i], x[0::2][:N], rtol=1e-9)
    # independent of kp, kd and far below the PD's on the same gains
    S_pd = static_sensitivity(linearise(operating_point(rig.with_structure("pd"))), DESIGN)
    assert np.max(np.abs(S)) < 1 < 50 < np.max(np.abs(S_pd))


# ---------------------------------------------------------------- the simulation
def test_integrator_nulls_the_combination_on_a_rig_off_its_setpoints():
    """Force constants 0.1 % and 0.2 % off (k_1·f, k_2/f): the PD rests S·e away (about 0.5 mm at 0.1 %) and drops a
    ball at 0.2 %; the pid levitates both with the integrator's combination Σ ki_j z_j at zero and µm offsets."""
    from tuner.model.plants import PlantSample
    from tuner.sim.simulate import controller_config, simulate
    rig = pid_rig().replace(sensor=None)        # no quantisation: the rest value is exact
    b = rig.balls
    m = np.array([[x.mass_kg for x in b]])
    out = {}
    for f in (1.001, 1.002):
        plant = PlantSample(m, np.array([[b[0].force_constant_N_m2 * f, b[1].force_constant_N_m2 / f]]),
                            np.array([[x.gap_compensation_m for x in b]]), np.zeros((1, 2)), np.zeros(1))
        for r in (rig, rig.with_structure("pd")):
            res = simulate(r, controller_config(r, DESIGN), duration_s=3.0, plant=plant, record=True)
            out[f, r.controller.structure] = (bool(res.levitated[0]), res.z[-1])
    for f in (1.001, 1.002):
        ok, z = out[f, "pid"]
        assert ok and abs(float(np.dot(KI, z))) < 1e-3 * float(np.max(np.abs(KI)) * np.max(np.abs(z)))
        assert np.max(np.abs(z)) < 10e-6
    assert out[1.001, "pd"][0] and np.min(np.abs(out[1.001, "pd"][1])) > 300e-6
    assert not out[1.002, "pd"][0]


def test_kernel_and_numpy_agree_for_pid():
    """The compiled kernel runs the same law: per-trial integral gains, disturbances, box rigs, saturation."""
    from tuner.model.plants import sample_uncertainty
    from tuner.sim.simulate import Step, controller_config, simulate
    rig = pid_rig()
    cfg = controller_config(rig, DESIGN)
    M = 6
    rng = np.random.default_rng(11)
    ki = np.array(KI) * (1 + 0.5 * rng.standard_normal((M, 2)))
    ki[0] *= 40                                   # one trial integrates hard enough to saturate and trip
    steps = [Step("sensor", 0, 1e-5, 0.02, trial=1), Step("reference", 1, -2e-5, 0.05, trial=2),
             Step("force", 0, 0.05, 0.03, trial=3)]
    out = []
    for engine in ("numpy", "numba"):
        ctl = RigController(cfg, trials=M, ki=ki)
        r = simulate(rig, cfg, controller=ctl, engine=engine, steps=steps, duration_s=0.15,
                     plant=sample_uncertainty(rig, M, seed=3), record=True)
        out.append((r, ctl))
    (a, ca), (b, cb) = out
    np.testing.assert_allclose(b.z, a.z, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.theta_ref, a.theta_ref, rtol=0, atol=1e-9)
    assert a.failure == b.failure
    np.testing.assert_allclose(cb._q_int, ca._q_int, rtol=1e-9, atol=1e-12)
    assert np.any(ca._q_int != 0) and len(set(np.round(ca._q_int, 12))) == M     # per trial, integrating


# ---------------------------------------------------------------- files
def _pid_file(tmp_path, extra):
    text = (PROBLEMS / "sun2018.yaml").read_text().replace("controller:\n", "controller:\n" + extra, 1)
    p = tmp_path / "pid.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("extra, key, rule", [
    ("  structure: pid\n  integral_gains_rad_per_m_s: [1.0]\n", "controller.integral_gains_rad_per_m_s",
     "one integral gain per ball"),
    ("  structure: pid\n  integral_gains_rad_per_m_s: [0, 0]\n", "controller.integral_gains_rad_per_m_s",
     "all zero"),
    ("  integral_gains_rad_per_m_s: [1, 2]\n", "controller.integral_gains_rad_per_m_s", "structure: pid"),
    ("  structure: pid\n  integral_gains_rad_per_m_s: [1, .nan]\n", "controller.integral_gains_rad_per_m_s[1]",
     "finite"),
    ("  structure: pidd\n", "controller.structure", "one of"),
])
def test_bad_pid_files_are_refused(tmp_path, extra, key, rule):
    with pytest.raises(tuner.errors.ParameterError) as e:
        tuner.load_rig(_pid_file(tmp_path, extra))
    assert e.value.key == key and rule in str(e.value)


def test_pid_without_integral_gains_is_refused_by_analysis(tmp_path):
    rig = tuner.load_rig(_pid_file(tmp_path, "  structure: pid\n"))
    with pytest.raises(TunerInputError, match="integral_gains_rad_per_m_s is required for structure pid"):
        tuner.analyse(linearise(operating_point(rig)), DESIGN, "discrete")


def test_gains_file_version_3_round_trip():
    from tuner.model.design import Design
    from tuner.model.gainsfile import design_from_mapping, dump_design
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    d = Design(DESIGN, 0.004, 0.02, KI)
    data = yaml.safe_load(dump_design(d, rig))
    assert data["format"] == "tuner-gains/3" and data["gains"]["left"]["ki_rad_per_m_s"] == KI[0]
    back = design_from_mapping(data, rig)
    assert back == d and back.apply(rig).controller.integral == KI
    data["format"] = "tuner-gains/2"
    with pytest.raises(tuner.errors.GainsError, match="tuner-gains/3"):
        design_from_mapping(data, rig)
    pd = yaml.safe_load(dump_design(Design(DESIGN, 0.004, 0.02), rig))
    assert pd["format"] == "tuner-gains/2"           # a pd design is still version 2


def test_export_format_1_3_round_trip_and_refusals(tmp_path):
    from tuner.export import build_export, check_against_rig, read_controller, write_export
    rig = pid_rig().with_derivative_filter(0.0034)
    content = build_export(rig, DESIGN, timestamp="t", spec={"integral_gains_rad_per_m_s": list(KI),
                                                              "derivative_filter_s": 0.0034},
                           allow_failed_validation=True)
    assert content["format_version"] == 1.3 and content["units"]["ki"] == "rad/(m*s)"
    assert [b["ki_rad_per_m_s"] for b in content["balls"]] == list(KI)
    p = write_export(content, tmp_path / "c.yaml")
    ctl = read_controller(p)
    assert ctl.config.integral_gains_rad_per_m_s == KI
    # checked against the pd parameter file: the file's provenance declares the integral gains (a design variable)
    base = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    assert check_against_rig(content, base) == []
    undeclared = {**content, "provenance": {**content["provenance"], "objective_and_constraints": {
        "derivative_filter_s": 0.0034}}}
    assert any("neither the parameter file nor" in r for r in check_against_rig(undeclared, base))
    pd_content = build_export(base, DESIGN, timestamp="t", allow_failed_validation=True)
    assert pd_content["format_version"] == 1.2 and "integral" not in pd_content
    assert any("integral is missing" in r for r in check_against_rig(pd_content, pid_rig()))
    # tampering: a ball without ki, a 1.2 file with ki (an older reader would drop the integrator)
    bad = yaml.safe_load(p.read_text())
    del bad["balls"][0]["ki_rad_per_m_s"]
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(tuner.export.ControllerRefused, match="ki_rad_per_m_s"):
        read_controller(tmp_path / "b.yaml")
    bad = yaml.safe_load(p.read_text())
    bad["format_version"] = 1.2
    (tmp_path / "c12.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(tuner.export.ControllerRefused, match="needs format_version 1.3"):
        read_controller(tmp_path / "c12.yaml")


def test_structure_and_integral_gains_in_the_tune_json(tmp_path):
    """tune --structure pid --objective decay on a file with integral gains: the NLP designs kp, kd around them."""
    import json
    import subprocess
    import sys
    p = _pid_file(tmp_path, "  structure: pid\n  integral_gains_rad_per_m_s: [-250, -120]\n")
    out = subprocess.run([sys.executable, "-m", "tuner", "tune", str(p), "--json", "--no-simulate", "--objective",
                          "decay", "--time-limit", "60", "--starts", "4"], capture_output=True, text=True, timeout=300)
    rep = json.loads(out.stdout)
    assert rep["structure"] == "pid" and rep["integral_gains"] == [-250.0, -120.0]
    if rep["status"] == "optimal":
        g = Gains.from_vector(rep["gains"])
        lin = linearise(operating_point(tuner.load_rig(p)))
        assert np.max(np.abs(discrete.poles_z(lin, g))) < 1
    out = subprocess.run([sys.executable, "-m", "tuner", "tune", str(_pid_file(tmp_path, "  structure: pid\n")),
                          "--json", "--no-simulate", "--objective", "decay"], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 2 and "integral_gains_rad_per_m_s is required" in out.stderr


def test_default_integral_gains_have_the_sign_the_loop_needs():
    """The search's start (equal weights, the DC pole at −1/T_i): stable by the sampled loop's eigenvalues for a slow
    integrator, and the opposite sign unstable (the sign follows den = 1 − Σ kp b/a, not kp)."""
    from tuner.tuning.survive import default_integral_gains

    class P:
        rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    for T_i in (1.0, 0.3):
        ki = default_integral_gains(P, DESIGN.vector, T_i)
        assert ki[0] == ki[1] and ki[0] < 0
        for sign, stable in ((1, True), (-1, False)):
            lin = linearise(operating_point(P.rig.with_integral_gains(sign * ki)))
            assert (np.max(np.abs(discrete.poles_z(lin, DESIGN))) < 1) == stable, (T_i, sign)
