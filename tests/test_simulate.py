"""Nonlinear simulation: agreement with the linear model, failure detection, vectorisation, CLI."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from tuner.cli import main
from tuner.controller import ControllerConfig, RigController
from tuner.plant import linearise, operating_point
from tuner.simulate import (PlantSample, Step, controller_config, linear_final_displacement, monte_carlo,
                            nominal_sample, parse_step, sample_uncertainty, simulate, validate_design)
from tuner.stability import Gains

from conftest import PROBLEMS, PUBLISHED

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
    r = simulate(paper_rig, controller_config(paper_rig, Gains.from_vector(PUBLISHED)),
                 steps=[Step("reference", 0, 2e-6, 0.01)], duration_s=0.5)
    assert not r.levitated[0] and r.failure[0].split(":")[0] in ("struck yoke", "lost")
    assert 0 < r.failure_time_s[0] < 0.5


def test_large_force_strikes_the_yoke(paper_rig):
    r = simulate(paper_rig, controller_config(paper_rig, DESIGN), steps=[Step("force", 1, 2.0, 0.01)],
                 duration_s=0.3)
    assert not r.levitated[0] and r.failure[0] == "struck yoke: right"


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
    from tuner.rig import Uncertainty
    from tuner.stability import closed_loop_matrix

    lam = np.linalg.eigvals(closed_loop_matrix(linearise(operating_point(paper_rig)), gains, "full"))
    stable = bool(np.max(lam.real) < 0)
    exact = paper_rig.replace(uncertainty=Uncertainty(0.0, 0.0, 0.0, 0.0))
    rep = monte_carlo(exact, controller_config(paper_rig, gains), 4, seed=1, duration_s=0.5,
                      steps=[Step("reference", 0, 2e-6, 0.01)])
    assert rep["levitated_fraction"] == (1.0 if stable else 0.0), rep


def test_simulate_cli(tmp_path, capsys):
    png = tmp_path / "r.png"
    code = main(["simulate", str(PROBLEMS / "sun2018.yaml"), "--gains", ",".join(map(str, DESIGN.vector)),
                 "--step", "reference:left:2e-6", "--duration", "0.4", "--plot", str(png), "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and png.stat().st_size > 10000
    for key in ("levitated", "final_displacement_m", "settling_time_s", "max_angle_excursion_rad"):
        assert key in rep
    assert set(rep["final_displacement_m"]) == {"left", "right"}


def test_validate_cli(capsys):
    code = main(["validate", str(PROBLEMS / "sun2018.yaml"), "--gains", ",".join(map(str, DESIGN.vector)),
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
    code = main(["simulate", str(PROBLEMS / "sun2018.yaml"), "--gains", ",".join(map(str, DESIGN.vector)), *argv])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1, err


def test_simulate_needs_exactly_one_gain_source(capsys):
    assert main(["simulate", str(PROBLEMS / "sun2018.yaml")]) == 2
    assert "exactly one of --gains" in capsys.readouterr().err
    assert main(["validate", str(PROBLEMS / "sun2018.yaml"), "--gains", "1,2,3,4", "--trials", "0"]) == 2
    assert "trials must be >= 1" in capsys.readouterr().err


def test_parse_step(paper_rig):
    s = parse_step("force:right:0.5", paper_rig, 0.2)
    assert (s.kind, s.ball, s.value, s.time_s) == ("force", 1, 0.5, 0.2)
