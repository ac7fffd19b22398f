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
    cal = calibrate(shipped_rig, data, fit_offset=False)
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
    """Over 400 seeded calibrations of one rig without offset, δ kept (two points a ball: no χ² scaling), the true
    Δd lies within one stated standard uncertainty about 68 % of the time and within two about 95 %."""
    P = _truth(shipped_rig, 11, offset=False)
    z = []
    for seed in range(400):
        data = parse_calibration_data(liftoff_points(shipped_rig, P, GAPS[::2], 0.01, 2e-6, seed), shipped_rig)
        f = calibrate(shipped_rig, data, fit_offset=False).balls[0]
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
        f = calibrate(shipped_rig, data, fit_offset=False).balls[1]
        z.append((f.equilibrium_gap_m(th) - true) / f.equilibrium_gap_sd_m(th))
        ratio.append(f.equilibrium_gap_sd_m(th) / f.gap_compensation_sd_m)
    z = np.abs(np.array(z))
    assert 0.62 < np.mean(z < 1) < 0.74
    assert 0.92 < np.mean(z < 2) < 0.98
    assert max(ratio) < 0.5


def test_the_calibrated_box_varies_the_equilibrium_gaps(shipped_rig, tmp_path, capsys):
    """The calibrated file's box: force constants and equilibrium gaps at coverage × their uncertainties, no Δd
    tolerance of its own, the fitted magnet offset with its tolerance (at most the file's), and a start-up bound far
    inside the window."""
    P = _truth(shipped_rig, 2026)
    path = _write(tmp_path, liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, seed=1, mass_rel=0.001))
    out = tmp_path / "cal.yaml"
    assert main(["calibrate", str(PROBLEMS / "sun2018.yaml"), path, "--out", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    cal_rig = tuner.load_rig(out)
    u = cal_rig.uncertainty
    assert u.gap_compensation_rel == 0 and 0 < u.theta0_rel <= shipped_rig.uncertainty.theta0_rel
    mo = rep["magnet_offset"]
    assert mo["fitted"] and math.radians(mo["offset_deg"]) == pytest.approx(cal_rig.magnet.offset_rad, rel=1e-12)
    assert u.theta0_rel == pytest.approx(min(3 * math.radians(mo["sd_deg"]), shipped_rig.magnet.theta0_rad * 0.01)
                                         / shipped_rig.magnet.theta0_rad, rel=1e-9)
    th = shipped_rig.magnet.theta0_rad + cal_rig.magnet.offset_rad
    want = max(3 * b["equilibrium_gap_rel_sd"] for b in rep["balls"])
    assert u.equilibrium_gap_rel == pytest.approx(want, rel=1e-12) and 0 < want < 0.01
    for b in rep["balls"]:
        C = math.sqrt(b["force_constant_N_m2"] / (shipped_rig.balls[rep["balls"].index(b)].mass_kg * 9.81))
        assert b["equilibrium_gap_m"] == pytest.approx(C * math.sin(th) - b["gap_compensation_m"], rel=1e-12)
    assert rep["startup"]["worst_window_fraction"] < 0.2


# --- the magnet's offset δ: a shared unknown of the fit, a parameter of the rig model --------------------------------

def _with_offset(rig, offset_deg: float, theta0_deg: float | None = None):
    """The parameter file with ``magnet.offset_deg`` (and θ0) changed, loaded through the file's own checks."""
    from tuner.model.rig import read_yaml
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    data["magnet"]["offset_deg"] = offset_deg
    if theta0_deg is not None:
        data["magnet"]["theta0_deg"] = theta0_deg
    return tuner.rig_from_mapping(data)


def test_exact_points_recover_the_offset_and_the_linear_model(shipped_rig):
    """Without noise, three gaps a ball: the joint fit returns δ, k/m and Δd of a rig with the magnet 0.3° off the
    servo, and the calibrated rig's linear model is the true rig's, built here from finite differences of the lift
    law at the magnet's angle θ0 + δ. The fit that keeps δ = 0 absorbs it and misses the angle gain b by about 1 %."""
    P = _truth(shipped_rig, 2026)
    delta = float(P.theta_offset_rad[0])
    assert abs(delta) > 1e-3
    data = parse_calibration_data(liftoff_points(shipped_rig, P, GAPS, 1e-12, 1e-15), shipped_rig)
    cal = calibrate(shipped_rig, data)
    assert cal.offset_fitted and cal.offset_rad == pytest.approx(delta, rel=1e-6)
    g = shipped_rig.gravity_m_s2
    th = shipped_rig.magnet.theta0_rad + delta
    lin = tuner.linearise(tuner.operating_point(cal.rig(shipped_rig)))
    for j, f in enumerate(cal.balls):
        k, m, dd = P.force_constant_N_m2[0, j], P.mass_kg[0, j], P.gap_compensation_m[0, j]
        assert f.C_m ** 2 * g == pytest.approx(k / m, rel=1e-8)
        assert f.gap_compensation_m == pytest.approx(dd, rel=1e-8)
        s = math.sqrt(k / (m * g)) * math.sin(th) - dd            # the true rest gap
        h = 1e-7

        def F(theta, gap):
            return k * math.sin(theta) ** 2 / (dd + gap) ** 2
        a = (F(th, s - h) - F(th, s + h)) / (2 * h) / m            # z up: the gap shrinks
        b = (F(th + h, s) - F(th - h, s)) / (2 * h) / m
        assert lin.a[j] == pytest.approx(a, rel=1e-6) and lin.b[j] == pytest.approx(b, rel=1e-6)
        assert lin.op.gaps_m[j] == pytest.approx(s, rel=1e-9)
    kept = tuner.linearise(tuner.operating_point(calibrate(shipped_rig, data, fit_offset=False).rig(shipped_rig)))
    assert abs(kept.b[0] / lin.b[0] - 1) > 5e-3


def test_the_offset_fit_agrees_with_curve_fit_in_angle_space(shipped_rig):
    """Another estimator: scipy's curve_fit of θ_i = asin((Δd_j + s_i)/C_j) − δ in (C_j, Δd_j, δ), every angle with
    the gap's uncertainty carried to it, and the prior on δ as one more observation; estimates and standard
    uncertainties agree with the joint fit in gap space."""
    from scipy.optimize import curve_fit

    P = _truth(shipped_rig, 2026)
    raw = liftoff_points(shipped_rig, P, (3.5e-3, 3.0e-3, 2.4e-3, 2.0e-3, 1.6e-3, 1.2e-3), 0.01, 2e-6, seed=5)
    data = parse_calibration_data(raw, shipped_rig)
    cal = calibrate(shipped_rig, data)
    b, s, th = data.ball, data.gap_m, data.angle_rad
    prior_sd = shipped_rig.uncertainty.theta0_rel * shipped_rig.magnet.theta0_rad / math.sqrt(3)

    def model(i, C1, D1, C2, D2, d):
        i = i.astype(int)
        C, D = np.array([C1, C2])[b], np.array([D1, D2])[b]
        pred = np.arcsin(np.clip((D + s) / C, -1, 1)) - d
        return np.where(i < s.size, pred[np.minimum(i, s.size - 1)], d)
    x0 = [cal.balls[0].C_m * 1.001, cal.balls[0].gap_compensation_m, cal.balls[1].C_m * 0.999,
          cal.balls[1].gap_compensation_m, 0.0]
    C = np.array([f.C_m for f in cal.balls])[b]
    sig = np.append(np.sqrt(math.radians(0.01) ** 2 + (2e-6 / (C * np.cos(th + cal.offset_rad))) ** 2), prior_sd)
    popt, pcov = curve_fit(model, np.arange(s.size + 1, dtype=float), np.append(th, 0.0), p0=x0, sigma=sig,
                           absolute_sigma=True)
    chi2 = max(1.0, cal.chi2_reduced or 1.0)
    assert popt[4] == pytest.approx(cal.offset_rad, abs=0.01 * cal.offset_sd_rad)     # first-order equivalent
    assert math.sqrt(pcov[4, 4] * chi2) == pytest.approx(cal.offset_sd_rad, rel=0.02)
    for j, f in enumerate(cal.balls):
        assert popt[2 * j] == pytest.approx(f.C_m, abs=0.01 * f.C_sd_m)
        assert popt[2 * j + 1] == pytest.approx(f.gap_compensation_m, abs=0.01 * f.gap_compensation_sd_m)
        assert math.sqrt(pcov[2 * j, 2 * j] * chi2) == pytest.approx(f.C_sd_m, rel=0.02)


def test_a_fitted_offset_and_rest_gap_cover_the_truth(shipped_rig):
    """Over 300 rigs drawn from the file's box (δ uniform within θ0's tolerance, the prior's range) and their own
    seeded lift-off errors, the stated standard uncertainties of δ, of C and of the rest gap cover the truth about
    68 % and 95 % of the time (δ's prior is a Gaussian of the uniform's standard deviation: its 1σ share runs a
    little low, its 2σ share high)."""
    g, th = shipped_rig.gravity_m_s2, shipped_rig.magnet.theta0_rad
    zd, zs, zc = [], [], []
    for seed in range(300):
        P = sample_uncertainty(shipped_rig, 1, seed)
        cal = calibrate(shipped_rig, parse_calibration_data(liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6,
                                                                           seed + 7), shipped_rig), by_scatter=False)
        zd.append((cal.offset_rad - P.theta_offset_rad[0]) / cal.offset_sd_rad)
        f = cal.balls[1]
        C = math.sqrt(P.force_constant_N_m2[0, 1] / (P.mass_kg[0, 1] * g))
        true = C * math.sin(th + P.theta_offset_rad[0]) - P.gap_compensation_m[0, 1]
        zs.append((f.equilibrium_gap_m(th) - true) / f.equilibrium_gap_sd_m(th))
        zc.append((f.C_m - C) / f.C_sd_m)
    for z in (zd, zs, zc):
        z = np.abs(np.array(z))
        assert 0.55 < np.mean(z < 1) < 0.78
        assert 0.91 < np.mean(z < 2) <= 1.0


def test_finer_points_over_more_gaps_sharpen_the_offset(shipped_rig):
    """δ shows only in the curvature of sin over the angles the points span: the example's three gaps at 0.01° leave
    it at its prior; ten gaps at 0.001° and 0.2 µm fix it to a few hundredths of a degree, and the calibrated box
    then shrinks with the data (not held up by an offset the model cannot represent)."""
    P = _truth(shipped_rig, 2026)
    prior_sd = shipped_rig.uncertainty.theta0_rel * shipped_rig.magnet.theta0_rad / math.sqrt(3)
    coarse = calibrate(shipped_rig, parse_calibration_data(liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, 1),
                                                           shipped_rig))
    fine_gaps = tuple(np.linspace(1.0e-3, 3.5e-3, 10))
    fine = calibrate(shipped_rig, parse_calibration_data(liftoff_points(shipped_rig, P, fine_gaps, 0.001, 2e-7, 1),
                                                         shipped_rig))
    assert coarse.offset_sd_rad > 0.8 * prior_sd
    assert fine.offset_sd_rad < 0.25 * prior_sd
    assert abs(fine.offset_rad - P.theta_offset_rad[0]) < 4 * fine.offset_sd_rad
    assert fine.force_constant_rel < 0.2 * coarse.force_constant_rel
    assert fine.equilibrium_gap_rel < 0.2 * coarse.equilibrium_gap_rel


def test_a_point_can_state_its_own_uncertainty(shipped_rig):
    """A levitation log's averaged rest point, 100× more precise than the lift-off points, pulls the fit's rest gap
    to it: that ball's rest-gap uncertainty drops at least fivefold; the per-point keys are checked like the file's."""
    P = _truth(shipped_rig, 2026)
    raw = liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, seed=1)
    base = calibrate(shipped_rig, parse_calibration_data(raw, shipped_rig))
    g, th = shipped_rig.gravity_m_s2, shipped_rig.magnet.theta0_rad
    C = math.sqrt(P.force_constant_N_m2[0, 0] / (P.mass_kg[0, 0] * g))
    rest = C * math.sin(th + P.theta_offset_rad[0]) - P.gap_compensation_m[0, 0]
    raw["points"].append({"ball": "left", "gap_m": rest, "angle_deg": math.degrees(th), "source": "log",
                          "angle_sd_deg": 1e-4, "gap_sd_m": 2e-8})
    data = parse_calibration_data(raw, shipped_rig)
    assert np.isnan(data.point_gap_sd_m[0]) and data.point_gap_sd_m[-1] == 2e-8
    logged = calibrate(shipped_rig, data).balls[0]
    assert logged.equilibrium_gap_sd_m(th) < 0.2 * base.balls[0].equilibrium_gap_sd_m(th)
    assert abs(logged.equilibrium_gap_m(th) - rest) < 3 * logged.equilibrium_gap_sd_m(th)
    raw["points"][-1]["gap_sd_m"] = -1e-8
    with pytest.raises(ParameterError, match=r"points\[6\]\.gap_sd_m"):
        parse_calibration_data(raw, shipped_rig)


def test_fix_offset_keeps_the_files_offset(shipped_rig, tmp_path, capsys):
    """`--fix-offset` is the fit of each ball's line at the file's δ: no θ0 tolerance in the calibrated box; the
    CLI refuses nothing it would not refuse otherwise."""
    P = _truth(shipped_rig, 2026)
    path = _write(tmp_path, liftoff_points(shipped_rig, P, GAPS, 0.01, 2e-6, seed=1))
    out = tmp_path / "cal.yaml"
    assert main(["calibrate", str(PROBLEMS / "sun2018.yaml"), path, "--fix-offset", "--out", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["magnet_offset"]["fitted"] is False
    rig = tuner.load_rig(out)
    assert rig.uncertainty.theta0_rel == 0 and rig.magnet.offset_rad == 0


def test_an_offset_rig_is_the_servo_shifted_rig(shipped_rig):
    """The model's offset is the magnet's angle against the servo: a rig with δ = 0.5° at θ0 = 40° has the linear
    model of the rig at θ0 = 40.5° without offset, and the nonlinear simulation of a sensor step gives both the same
    ball motion (the servo commands differ by δ, the magnet's angles not at all)."""
    from tuner.sim.simulate import Step, controller_config, simulate

    a = _with_offset(shipped_rig, 0.5)
    b = _with_offset(shipped_rig, 0.0, theta0_deg=shipped_rig.magnet.theta0_rad * 180 / math.pi + 0.5)
    la, lb = (tuner.linearise(tuner.operating_point(r)) for r in (a, b))
    np.testing.assert_allclose(la.A, lb.A, rtol=1e-12)
    np.testing.assert_allclose(la.B, lb.B, rtol=1e-12)
    gains = tuner.Gains.from_vector([-3433.0, -33.4, 4226.0, 37.0])
    ra, rb = (simulate(r, controller_config(r, gains), steps=[Step("sensor", 0, 1e-5)], duration_s=0.3, quantise=False)
              for r in (a, b))
    assert ra.levitated[0] and rb.levitated[0]
    np.testing.assert_allclose(ra.z, rb.z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ra.theta - rb.theta, math.radians(-0.5), atol=1e-12)


@pytest.mark.parametrize("offset, theta0", [(10.5, None), (-10.5, None), (9.0, 85.0)])
def test_a_bad_offset_is_one_line(shipped_rig, tmp_path, capsys, offset, theta0):
    from tuner.model.rig import read_yaml
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    data["magnet"]["offset_deg"] = offset
    if theta0 is not None:
        data["magnet"]["theta0_deg"] = theta0
        data["magnet"]["angle_range_deg"] = [0, 89.9]
        data["servo"]["angle_limits_deg"] = [0, 89.9]
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["check", str(p), "--gains", "-3433,-33.4,4226,37"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "magnet.offset_deg" in err and "Traceback" not in err
