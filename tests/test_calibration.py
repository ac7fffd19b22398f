"""tuner calibrate (tuner/model/calibration.py, tuner/report/calibrate.py).

The fit is checked against the true rig behind synthetic lift-off points, against scipy's curve_fit on the lift
law itself (another estimator, another parametrisation), and its stated uncertainties by their coverage over
seeded repetitions; bad data is one line, exit 2, nothing written.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import tuner
from conftest import PROBLEMS
from tuner.cli import main
from tuner.errors import ParameterError
from tuner.model.calibration import calibrate, liftoff_points, parse_calibration_data
from tuner.model.plants import sample_uncertainty

GAPS = (3.0e-3, 2.0e-3, 1.2e-3)


def _truth(rig, seed, offset=True):
    P = sample_uncertainty(rig, 1, seed)
    return P if offset else dataclasses.replace(P, theta_offset_rad=np.zeros(1))


@settings(max_examples=25)
@given(st.integers(0, 2 ** 31 - 1))
def test_exact_points_recover_the_rig(shipped_rig, seed):
    """Property: without noise (and without a magnet offset) the fit returns each ball's k/m and Δd exactly."""
    P = _truth(shipped_rig, seed, offset=False)
    data = parse_calibration_data(liftoff_points(shipped_rig, P, GAPS[:2], 1e-15, 1e-18, seed), shipped_rig)
    cal = calibrate(shipped_rig, data)
    for j, f in enumerate(cal.balls):
        kom = P.force_constant_N_m2[0, j] / P.mass_kg[0, j]
        assert f.C_m ** 2 * shipped_rig.gravity_m_s2 == pytest.approx(kom, rel=1e-9)
        assert f.gap_compensation_m == pytest.approx(P.gap_compensation_m[0, j], rel=1e-9)


def test_a_magnet_offset_is_absorbed_where_it_matters(shipped_rig):
    """With the magnet 0.3° off the servo, the fitted rig (servo angles, no offset) puts its equilibrium at the
    servo's θ0 where the true rig's is, within a micrometre: what the start-up and the controller see."""
    P = _truth(shipped_rig, 2026)
    assert abs(P.theta_offset_rad[0]) > 1e-3
    data = parse_calibration_data(liftoff_points(shipped_rig, P, GAPS, 1e-15, 1e-18), shipped_rig)
    cal_rig = calibrate(shipped_rig, data).rig(shipped_rig)
    g = shipped_rig.gravity_m_s2
    th = shipped_rig.magnet.theta0_rad
    true = np.sqrt(P.force_constant_N_m2[0] / (P.mass_kg[0] * g)) * math.sin(th + P.theta_offset_rad[0]) \
        - P.gap_compensation_m[0]
    np.testing.assert_allclose(tuner.equilibrium_gaps(cal_rig), true, atol=1e-6)


def test_the_fit_agrees_with_curve_fit_on_the_lift_law(shipped_rig):
    """Another estimator: scipy's curve_fit of θ(s) = asin(√(m g/k)(Δd + s)) in (k, Δd) with the same
    per-point uncertainty; estimates and standard uncertainties agree."""
    from scipy.optimize import curve_fit

    P = _truth(shipped_rig, 7, offset=False)
    raw = liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, seed=3)
    data = parse_calibration_data(raw, shipped_rig)
    cal = calibrate(shipped_rig, data)
    g = shipped_rig.gravity_m_s2
    for j, b in enumerate(shipped_rig.balls):
        pts = [p for p in raw["points"] if p["ball"] == b.name]
        s = np.array([p["gap_m"] for p in pts])
        th = np.radians([p["angle_deg"] for p in pts])
        m = b.mass_kg

        def model(s_, k, dd):
            return np.arcsin(np.sqrt(m * g / k) * (dd + s_))

        f = cal.balls[j]
        k0 = f.force_constant_N_m2(m, g)
        # the angle's own uncertainty and the gap's, carried to the angle: (dθ/ds) σ_s
        sig = np.sqrt(math.radians(0.01) ** 2 + (2e-6 / (f.C_m * np.cos(th))) ** 2)
        popt, pcov = curve_fit(model, s, th, p0=[k0 * 1.01, f.gap_compensation_m * 0.99], sigma=sig,
                               absolute_sigma=True)
        assert popt[0] == pytest.approx(k0, rel=1e-5)
        assert popt[1] == pytest.approx(f.gap_compensation_m, rel=1e-5)
        chi2 = max(1.0, f.chi2_reduced or 1.0)
        assert math.sqrt(pcov[0, 0] * chi2) / popt[0] == pytest.approx(f.force_constant_rel_sd, rel=0.02)
        assert math.sqrt(pcov[1, 1] * chi2) / popt[1] == pytest.approx(f.gap_compensation_rel_sd, rel=0.02)


def test_stated_uncertainties_cover_the_truth(shipped_rig):
    """Over 400 seeded calibrations of one rig (two points a ball: no χ² scaling), the true Δd lies within one
    stated standard uncertainty about 68 % of the time and within two about 95 %."""
    P = _truth(shipped_rig, 11, offset=False)
    z = []
    for seed in range(400):
        data = parse_calibration_data(liftoff_points(shipped_rig, P, GAPS[::2], 0.01, 2e-6, seed), shipped_rig)
        f = calibrate(shipped_rig, data).balls[0]
        z.append((f.gap_compensation_m - P.gap_compensation_m[0, 0]) / f.gap_compensation_sd_m)
    z = np.abs(np.array(z))
    assert 0.62 < np.mean(z < 1) < 0.74
    assert 0.92 < np.mean(z < 2) < 0.98


def _write(tmp_path, data) -> str:
    p = tmp_path / "data.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(p)


def test_cli_writes_a_calibrated_file_that_loads(shipped_rig, tmp_path, capsys):
    P = _truth(shipped_rig, 2026)
    path = _write(tmp_path, liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, seed=1, mass_rel=0.001))
    out = tmp_path / "cal.yaml"
    code = main(["calibrate", str(PROBLEMS / "sun2018.yaml"), path, "--out", str(out), "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["out"] == str(out)
    for key in ("balls", "uncertainty", "startup", "precision_needed", "coverage"):
        assert key in rep
    rig = tuner.load_rig(out)
    assert rig.uncertainty.mass_rel == 0.001
    assert rig.uncertainty.force_constant_rel == pytest.approx(rep["uncertainty"]["force_constant_rel"])
    for b, r in zip(rig.balls, rep["balls"]):
        assert b.force_constant_N_m2 == pytest.approx(r["force_constant_N_m2"])
    assert rig.tuning == shipped_rig.tuning and rig.controller == shipped_rig.controller
    assert out.read_text().startswith("# Calibrated by `tuner calibrate")
    # the precision it asks for is the edge: at it every vertex is possible, a little beyond not
    from tuner.report.startup import analytic_impossible
    p = rep["precision_needed"]["any_command"]
    with open(path) as fh:
        data = parse_calibration_data(yaml.safe_load(fh), shipped_rig)
    at = calibrate(shipped_rig, data.scaled(p["factor"]), by_scatter=False).rig(shipped_rig)
    beyond = calibrate(shipped_rig, data.scaled(p["factor"] * 1.001), by_scatter=False).rig(shipped_rig)
    assert not analytic_impossible(at) and analytic_impossible(beyond)
    # an existing target is kept
    code = main(["calibrate", str(PROBLEMS / "sun2018.yaml"), path, "--out", str(out)])
    assert code == 2 and "exists" in capsys.readouterr().err


def _good():
    return {"format": "tuner-calibration/1", "angle_sd_deg": 0.01, "gap_sd_m": 2e-6,
            "points": [{"ball": "left", "gap_m": 3e-3, "angle_deg": 45.3}, {"ball": "left", "gap_m": 1.2e-3,
                                                                            "angle_deg": 33.5},
                       {"ball": "right", "gap_m": 3e-3, "angle_deg": 50.1}, {"ball": "right", "gap_m": 1.2e-3,
                                                                             "angle_deg": 37.4}]}


def _bad(change):
    d = _good()
    change(d)
    return d


BAD = {
    "one point for a ball": lambda d: d["points"].pop(),
    "same gap twice": lambda d: d["points"][1].update(gap_m=3e-3),
    "NaN gap": lambda d: d["points"][0].update(gap_m=float("nan")),
    "angle beyond 90 deg": lambda d: d["points"][0].update(angle_deg=95.0),
    "negative angle": lambda d: d["points"][0].update(angle_deg=-3.0),
    "gap in mm": lambda d: d["points"][0].update(gap_mm=3.0) or d["points"][0].pop("gap_m"),
    "gap in millimetres, no unit": lambda d: d["points"][0].update(gap_m=3.0),
    "unknown ball": lambda d: d["points"][0].update(ball="middle"),
    "unknown top key": lambda d: d.update(angle_sd_rad=0.001),
    "wrong format": lambda d: d.update(format="tuner-calibration/9"),
    "zero uncertainty": lambda d: d.update(gap_sd_m=0.0),
    "string angle": lambda d: d["points"][0].update(angle_deg="45"),
    "points not a list": lambda d: d.update(points={"ball": "left"}),
    "no equilibrium the law allows": lambda d: d["points"][1].update(angle_deg=45.2),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_data_is_one_line_and_nothing_written(name, tmp_path, capsys):
    path = _write(tmp_path, _bad(BAD[name]))
    out = tmp_path / "never.yaml"
    code = main(["calibrate", str(PROBLEMS / "sun2018.yaml"), path, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, (name, err)
    assert err.count("\n") == 1 and "Traceback" not in err and "data.yaml" in err
    assert not out.exists()


def test_good_data_parses(shipped_rig):
    data = parse_calibration_data(_good(), shipped_rig)
    assert data.ball.tolist() == [0, 0, 1, 1]
    with pytest.raises(ParameterError):
        calibrate(shipped_rig, data, coverage=0)


def test_calibrate_plan_small(capsys):
    code = main(["calibrate-plan", str(PROBLEMS / "sun2018.yaml"),
                 str(PROBLEMS.parent / "results/sun2018/gains/full-default.yaml"), "--stops", "3e-3,2e-3,1.2e-3",
                 "--angle-sd", "0.01", "--gap-sd", "2e-6", "--rigs", "3", "--seed", "1", "--phases", "1", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0
    assert rep["rigs"] == 3 and set(rep["calibrated"]) >= {"passed", "certificate", "at_rest", "failures"}
    assert rep["calibrated"]["at_rest"]["passed"] >= rep["calibrated"]["passed"]
    assert 0 < rep["setpoint_shift_max_m"] < 1e-3


@pytest.mark.parametrize("args", [["--stops", "3e-3"], ["--stops", "3e-3,3e-3"], ["--stops", "a,b"],
                                  ["--stops", "3e-3,2e-3", "--angle-sd", "0"], ["--stops", "3e-3,2e-3", "--rigs", "0"],
                                  ["--stops", "3e-3,-2e-3"]])
def test_calibrate_plan_bad_input(args, capsys):
    argv = ["calibrate-plan", str(PROBLEMS / "sun2018.yaml"),
            str(PROBLEMS.parent / "results/sun2018/gains/full-default.yaml"), "--angle-sd", "0.01", "--gap-sd", "2e-6",
            *args]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err


def test_example_data_file_is_what_its_header_says(shipped_rig):
    """problems/sun2018-liftoff.yaml is rebuilt from the call its header gives."""
    P = sample_uncertainty(shipped_rig, 1, 2026)
    want = liftoff_points(shipped_rig, P, [3.0e-3, 2.0e-3, 1.2e-3], 0.01, 2e-6, seed=1, mass_rel=0.001)
    assert yaml.safe_load((PROBLEMS / "sun2018-liftoff.yaml").read_text()) == want


def test_the_equilibrium_gap_uncertainty_covers_the_truth(shipped_rig):
    """The equilibrium gap at θ0 that the calibrated box varies: over 400 seeded calibrations (two points a ball)
    the true rest gap lies within its stated standard uncertainty about 68 % of the time, and that uncertainty is
    far below what Δd's alone would give (the fit's C and Δd are correlated, the gap between the stops is not)."""
    P = _truth(shipped_rig, 11, offset=False)
    th = shipped_rig.magnet.theta0_rad
    g = shipped_rig.gravity_m_s2
    true = math.sqrt(P.force_constant_N_m2[0, 1] / (P.mass_kg[0, 1] * g)) * math.sin(th) - P.gap_compensation_m[0, 1]
    z, ratio = [], []
    for seed in range(400):
        data = parse_calibration_data(liftoff_points(shipped_rig, P, GAPS[::2], 0.01, 2e-6, seed), shipped_rig)
        f = calibrate(shipped_rig, data).balls[1]
        z.append((f.equilibrium_gap_m(th) - true) / f.equilibrium_gap_sd_m(th))
        ratio.append(f.equilibrium_gap_sd_m(th) / f.gap_compensation_sd_m)
    z = np.abs(np.array(z))
    assert 0.62 < np.mean(z < 1) < 0.74
    assert 0.92 < np.mean(z < 2) < 0.98
    assert max(ratio) < 0.5


def test_the_calibrated_box_varies_the_equilibrium_gaps(shipped_rig, tmp_path, capsys):
    """The calibrated file's box: force constants and equilibrium gaps at coverage × their uncertainties, no Δd
    or θ0 tolerance of its own (the offset is inside the fit), and a start-up bound far inside the window."""
    P = _truth(shipped_rig, 2026)
    path = _write(tmp_path, liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, seed=1, mass_rel=0.001))
    out = tmp_path / "cal.yaml"
    assert main(["calibrate", str(PROBLEMS / "sun2018.yaml"), path, "--out", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    u = tuner.load_rig(out).uncertainty
    assert u.gap_compensation_rel == 0 and u.theta0_rel == 0
    th = shipped_rig.magnet.theta0_rad
    want = max(3 * b["equilibrium_gap_rel_sd"] for b in rep["balls"])
    assert u.equilibrium_gap_rel == pytest.approx(want, rel=1e-12) and 0 < want < 0.01
    for b in rep["balls"]:
        C = math.sqrt(b["force_constant_N_m2"] / (shipped_rig.balls[rep["balls"].index(b)].mass_kg * 9.81))
        assert b["equilibrium_gap_m"] == pytest.approx(C * math.sin(th) - b["gap_compensation_m"], rel=1e-12)
    assert rep["startup"]["worst_window_fraction"] < 0.2
