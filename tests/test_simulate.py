"""Nonlinear simulation: agreement with the linear model, failure detection, vectorisation, CLI."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import PROBLEMS, PUBLISHED
from tuner.cli import main
from tuner.model.closed_loop import Gains
from tuner.model.plant import linearise, operating_point
from tuner.rigside.controller import ControllerConfig, RigController
from tuner.sim.simulate import (
    PlantSample,
    Step,
    controller_config,
    linear_final_displacement,
    monte_carlo,
    parse_step,
    sample_uncertainty,
    simulate,
)
from tuner.sim.validation import validate_design

# a design tuned on the full model of sun2018.yaml (ζ ≥ 0.3, S ≤ 50); stable with the 5 ms filter
DESIGN = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])


def test_rest_is_an_equilibrium(paper_rig):
    r = simulate(paper_rig, controller_config(paper_rig, DESIGN), duration_s=0.2, quantise=False)
    assert r.levitated[0] and np.max(np.abs(r.z)) < 1e-12


@pytest.mark.parametrize("kind,value", [("reference", 2e-7), ("sensor", -2e-7), ("force", 1e-4)])
def test_small_steps_settle_where_the_linear_model_says(paper_rig, kind, value):
    steps = [Step(kind, 0, value, 0.05)]
    r = simulate(paper_rig, controller_config(paper_rig, DESIGN), steps=steps, duration_s=1.5, quantise=False)
    pred = linear_final_displacement(linearise(operating_point(paper_rig)), DESIGN, steps)
    assert r.levitated[0]
    np.testing.assert_allclose(r.final_displacement_m[0], pred, rtol=0.03)
    assert np.all(np.sign(r.final_displacement_m[0]) == np.sign(pred))      # both balls move the same way


def test_published_gains_drop_the_balls(paper_rig):
    cfg = controller_config(paper_rig, Gains.from_vector(PUBLISHED))
    r = simulate(paper_rig, replace(cfg, trip_saturated_samples=None),        # the plant's own failure
                 steps=[Step("reference", 0, 2e-6, 0.01)], duration_s=0.5)
    assert not r.levitated[0] and r.failure[0].split(":")[0] in ("struck yoke", "lost")
    assert 0 < r.failure_time_s[0] < 0.5
    tripped = simulate(paper_rig, cfg, steps=[Step("reference", 0, 2e-6, 0.01)], duration_s=0.5)
    assert tripped.failure[0].split(":")[0] in ("struck yoke", "lost", "tripped")
    assert tripped.failure_time_s[0] <= r.failure_time_s[0]


def test_large_force_strikes_the_yoke(paper_rig):
    cfg = controller_config(paper_rig, DESIGN)
    r = simulate(paper_rig, replace(cfg, trip_saturated_samples=None), steps=[Step("force", 1, 2.0, 0.01)],
                 duration_s=0.3)
    assert not r.levitated[0] and r.failure[0] == "struck yoke: right"
    # with the shipped trip rule the saturated command trips the controller first
    t = simulate(paper_rig, cfg, steps=[Step("force", 1, 2.0, 0.01)], duration_s=0.3)
    assert t.failure[0].startswith("tripped: angle command saturated") and t.failure_time_s[0] < r.failure_time_s[0]


def test_vectorised_trials_equal_single_runs(paper_rig):
    P = sample_uncertainty(paper_rig.replace(uncertainty=replace(paper_rig.uncertainty, force_constant_rel=0.002)),
                           3, seed=4)
    cfg = controller_config(paper_rig, DESIGN)
    batch = simulate(paper_rig, cfg, plant=P, duration_s=0.2, record=False, quantise=False)
    for i in range(3):
        one = PlantSample(*(np.asarray(getattr(P, f))[i:i + 1] for f in P.__dataclass_fields__))
        single = simulate(paper_rig, cfg, plant=one, duration_s=0.2, record=False, quantise=False)
        np.testing.assert_allclose(single.final_displacement_m[0], batch.final_displacement_m[i], rtol=1e-12)


def test_controller_difference_equation():
    cfg = ControllerConfig(1e-3, (2.0, 3.0), (0.5, 0.25), 4e-3, 0, (1e-3, 2e-3), 0.7, (0.0, 1.5))
    c = RigController(cfg)
    assert c.step(np.array([[1e-3, 2e-3]]))[0] == pytest.approx(0.7)       # at the setpoint: θ0
    y = np.array([[0.9e-3, 2e-3]])                                         # ball 1 up by 0.1 mm
    u = c.step(y)[0]
    v = (0.1e-3) / (4e-3 + 1e-3)
    assert u == pytest.approx(0.7 - (2.0 * 0.1e-3 + 0.5 * v))
    delayed = RigController(replace(cfg, computation_delay_samples=1))
    delayed.step(np.array([[1e-3, 2e-3]]))
    assert delayed.step(y)[0] == pytest.approx(0.7)                        # one sample late


def test_reference_prefilter_difference_equation():
    """ρ[k] = (τ_r ρ[k−1] + T r[k]) / (τ_r + T), ρ[−1] = r[0]; u uses ρ; τ_r = 0 is the unfiltered law."""
    T, tr, kp = 1e-3, 9e-3, (2.0, 3.0)
    cfg = ControllerConfig(T, kp, (0.0, 0.0), 4e-3, 0, (1e-3, 2e-3), 0.7, (0.0, 1.5), reference_filter_s=tr)
    c = RigController(cfg)
    at = np.array([[1e-3, 2e-3]])
    r = np.array([[0.0, 5e-5]])
    assert c.step(at, r)[0] == pytest.approx(0.7 + 3.0 * 5e-5)           # a reference held from k = 0: no ramp
    rho = 5e-5
    r2 = np.array([[1e-4, 5e-5]])
    rho1 = 0.0
    for _ in range(5):                                                      # ball 1's reference steps to 0.1 mm
        rho1 = (tr * rho1 + T * 1e-4) / (tr + T)
        assert c.step(at, r2)[0] == pytest.approx(0.7 + 2.0 * rho1 + 3.0 * rho, rel=1e-12)
    assert rho1 == pytest.approx(1e-4 * (1 - (tr / (tr + T)) ** 5))
    plain = RigController(replace(cfg, reference_filter_s=0.0))
    plain.step(at, r)
    assert plain.step(at, r2)[0] == 0.7 + (2.0 * 1e-4 + 3.0 * 5e-5)


def test_a_reference_prefilter_removes_the_servo_speed_kick(paper_rig):
    """The kick (kd3/J)·kp_j·Δr of a reference step becomes (kd3/J)·kp_j·Δr·T/(τ_r + T) with the prefilter."""
    sv = paper_rig.servo
    cfg = replace(controller_config(paper_rig, DESIGN), computation_delay_samples=0)
    T, dr = cfg.sample_time_s, 1e-6
    kick = sv.kd3_N_m_s_per_rad / sv.inertia_kg_m2 * DESIGN.kp[1] * dr
    peak = {}
    for tr in (0.0, 0.02):
        c = replace(cfg, reference_filter_s=tr)
        r = simulate(paper_rig, c, steps=[Step("reference", 1, dr, T)], duration_s=2 * T, quantise=False,
                     engine="numpy")
        peak[tr] = r.max_speed_rad_s[0]       # the first sample's kick, decayed by ~5 % over T
    assert peak[0.0] == pytest.approx(kick, rel=0.06) and peak[0.0] < kick
    assert peak[0.02] / peak[0.0] == pytest.approx(T / (0.02 + T), rel=1e-3)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_the_derivative_kick_stays_inside_the_drives_speed_limit(paper_rig, engine):
    """A 20 µm reference step without prefilter kicks the servo by (kd3/J)·kp2·Δr ≈ 2 × its speed limit: the
    drive holds the kicked speed at the limit at once, so over the sample after the kick the angle moves by at most
    ω_max·T (clipping only after the first RK4 step let it move by (kick − ω_max)·h more)."""
    sv = paper_rig.servo
    cfg = replace(controller_config(paper_rig, DESIGN), computation_delay_samples=0, reference_filter_s=0.0)
    T, dr = cfg.sample_time_s, 20e-6
    wmax = sv.max_speed_rad_s
    kick = sv.kd3_N_m_s_per_rad / sv.inertia_kg_m2 * DESIGN.kp[1] * dr
    assert kick > 1.8 * wmax
    r = simulate(paper_rig, cfg, steps=[Step("reference", 1, dr, 5 * T)], duration_s=10 * T, quantise=False,
                 engine=engine)
    moved = np.abs(np.diff(r.theta))
    assert moved.max() <= wmax * T * (1 + 1e-9)
    assert moved.max() >= 0.99 * wmax * T                   # and it does run at the limit
    assert r.max_speed_rad_s[0] <= wmax


def test_validate_design_passes_and_fails(paper_rig):
    assert validate_design(paper_rig, DESIGN)["passed"]
    bad = validate_design(paper_rig, Gains.from_vector(PUBLISHED))
    assert not bad["passed"] and bad["failures"]


def test_monte_carlo_reports(paper_rig):
    rep = monte_carlo(paper_rig, controller_config(paper_rig, DESIGN), 20, seed=3, duration_s=0.3)
    assert rep["trials"] == 20 and rep["levitated"] == round(20 * rep["levitated_fraction"])
    assert set(rep["worst_trial"]) >= {"trial", "mass_kg", "force_constant_N_m2", "failure"}
    again = monte_carlo(paper_rig, controller_config(paper_rig, DESIGN), 20, seed=3, duration_s=0.3)
    assert again == rep                                                    # seeded


@pytest.mark.parametrize("gains", [DESIGN, Gains.from_vector(PUBLISHED)], ids=["design", "published"])
def test_monte_carlo_fraction_follows_the_eigenvalues_without_uncertainty(paper_rig, gains):
    """With a zero-width box every trial is the nominal rig: all levitate if the (full-model) linear loop
    is stable by its eigenvalues, none if it is unstable."""
    from tuner.model.closed_loop import closed_loop_matrix
    from tuner.model.rig import Uncertainty

    lam = np.linalg.eigvals(closed_loop_matrix(linearise(operating_point(paper_rig)), gains, "full"))
    stable = bool(np.max(lam.real) < 0)
    exact = paper_rig.replace(uncertainty=Uncertainty(0.0, 0.0, 0.0, 0.0))
    rep = monte_carlo(exact, controller_config(paper_rig, gains), 4, seed=1, duration_s=0.5,
                      steps=[Step("reference", 0, 2e-6, 0.01)])
    assert rep["levitated_fraction"] == (1.0 if stable else 0.0), rep


def test_simulate_cli(tmp_path, capsys):
    png = tmp_path / "r.png"
    code = main(["simulate", str(PROBLEMS / "sun2018-decay.yaml"), "--gains", ",".join(map(str, DESIGN.vector)),
                 "--step", "reference:left:2e-6", "--duration", "0.4", "--plot", str(png), "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and png.stat().st_size > 10000
    for key in ("levitated", "final_displacement_m", "settling_time_s", "max_angle_excursion_rad"):
        assert key in rep
    assert set(rep["final_displacement_m"]) == {"left", "right"}


def test_validate_cli(capsys):
    code = main(["validate", str(PROBLEMS / "sun2018-decay.yaml"), "--gains", ",".join(map(str, DESIGN.vector)),
                 "--trials", "8", "--duration", "0.2", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["trials"] == 8 and "levitated_fraction" in rep


@pytest.mark.parametrize("argv,fragment", [
    (["--step", "reference:middle:1e-6"], "step ball must be a ball of rig sun2018"),
    (["--step", "wind:left:1e-6"], "step kind must be one of"),
    (["--step", "reference:left"], "must be KIND:BALL:VALUE"),
    (["--step", "reference:left:abc"], "step value must be a number"),
    (["--duration", "0"], "duration must be > 0 s"),
    (["--duration", "-1"], "duration must be > 0 s"),
])
def test_simulate_bad_input(capsys, argv, fragment):
    code = main(["simulate", str(PROBLEMS / "sun2018-decay.yaml"), "--gains", ",".join(map(str, DESIGN.vector)), *argv])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1, err


def test_simulate_needs_exactly_one_gain_source(capsys):
    assert main(["simulate", str(PROBLEMS / "sun2018-decay.yaml")]) == 2
    assert "exactly one of --gains" in capsys.readouterr().err
    assert main(["validate", str(PROBLEMS / "sun2018-decay.yaml"), "--gains", "1,2,3,4", "--trials", "0"]) == 2
    assert "trials must be >= 1" in capsys.readouterr().err


def test_parse_step(paper_rig):
    s = parse_step("force:right:0.5", paper_rig, 0.2)
    assert (s.kind, s.ball, s.value, s.time_s) == ("force", 1, 0.5, 0.2)


# ---------------------------------------------------------------- the trip rule of the exported safety section
def test_trip_after_more_than_n_saturated_samples():
    # kp = 2 rad/m, a 1 m displacement asks for θ0 − 2 rad: saturated at the lower limit every sample
    cfg = ControllerConfig(1e-3, (2.0,), (0.0,), 0.0, 0, (1.0,), 0.7, (0.0, 1.5), trip_saturated_samples=3)
    c = RigController(cfg)
    out = [float(c.step(np.array([[0.0]]))[0]) for _ in range(6)]
    # samples 0..3 are the 1st..4th saturated samples: the 4th is "more than 3" and trips
    assert out == [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] and c.tripped[0]
    c.reset()
    out = [float(c.step(np.array([[y]]))[0]) for y in (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)]
    assert not c.tripped[0] and out[3] == pytest.approx(0.7)     # the count restarts after an unsaturated sample
    hold = RigController(replace(cfg, angle_limits_rad=(0.5, 1.5)))
    seq = [float(hold.step(np.array([[0.0]]))[0]) for _ in range(5)]
    assert seq[:3] == [0.5, 0.5, 0.5] and seq[3:] == [0.0, 0.0]    # clipped at 0.5, then tripped to 0 rad


def test_trip_when_a_measured_gap_leaves_the_window():
    cfg = ControllerConfig(1e-3, (2.0, 3.0), (0.5, 0.25), 4e-3, 1, (1e-3, 2e-3), 0.7, (0.0, 1.5),
                           trip_gap_window_m=(0.0, 3.5e-3))
    c = RigController(cfg, trials=2)
    c.step(np.array([[1e-3, 2e-3], [1e-3, 2e-3]]))
    out = c.step(np.array([[1e-3, 2e-3], [1e-3, 3.6e-3]]))
    assert list(c.tripped) == [False, True] and out[1] == 0.0 and out[0] == pytest.approx(0.7)


def test_simulation_trips_when_the_rule_says(paper_rig):
    th0 = paper_rig.magnet.theta0_rad
    cfg = replace(controller_config(paper_rig, DESIGN), angle_limits_rad=(th0 - 2e-3, th0 + 2e-3),
                  computation_delay_samples=0)
    steps = [Step("reference", 0, 60e-6, 0.01)]
    free = simulate(paper_rig, replace(cfg, trip_saturated_samples=None), steps=steps, duration_s=0.1)
    # independent of the controller's counter: the first sample that ends 51 consecutive samples at a limit
    at_limit = (np.abs(free.theta_ref - (th0 - 2e-3)) < 1e-15) | (np.abs(free.theta_ref - (th0 + 2e-3)) < 1e-15)
    run = np.convolve(at_limit.astype(int), np.ones(51, int), mode="full")[:len(at_limit)]
    k = int(np.argmax(run == 51))
    assert run[k] == 51 and (free.levitated[0] or k * cfg.sample_time_s < free.failure_time_s[0])
    r = simulate(paper_rig, cfg, steps=steps, duration_s=0.1)
    assert not r.levitated[0] and r.failure[0].startswith("tripped: angle command saturated for more than 50")
    assert r.failure_time_s[0] == pytest.approx(k * cfg.sample_time_s, abs=1e-12)
    # the exported file ships the same rule
    assert controller_config(paper_rig, DESIGN).trip_saturated_samples == 50


def test_no_sensor_simulates_without_quantisation_and_says_so(paper_rig):
    rig = paper_rig.replace(sensor=None)
    r = simulate(rig, controller_config(rig, DESIGN), duration_s=0.05)
    assert "no sensor section" in r.extras["sensor"]
    v = validate_design(rig, DESIGN)
    assert v["ran"] is False and v["passed"] is None and "no sensor section" in v["reason"]
