"""CLI: JSON interfaces, exit codes and the bad-input table (one line, exit 2, no traceback)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import PROBLEMS, PUBLISHED
from tuner.cli import main

PAPER = str(PROBLEMS / "sun2018-decay.yaml")
GAINS = ",".join(str(x) for x in PUBLISHED)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_model_json_keys(capsys):
    code, out, _ = run(capsys, "model", PAPER, "--at", "stated", "--json")
    assert code == 0
    rep = json.loads(out)
    for key in ("balls", "theta0_deg", "controllable", "A", "B", "equilibrium_mismatch"):
        assert key in rep
    assert {"name", "a", "b", "gap_m"} <= set(rep["balls"][0])
    # the paper's printed a21 and b2 (from its table 1 and eqs. 16, 18)
    assert rep["balls"][0]["a"] == pytest.approx(4782.8, abs=0.05)
    assert rep["balls"][1]["b"] == pytest.approx(23.3, abs=0.05)
    assert rep["theta0_deg"] == 40.0 and rep["controllable"] is True
    assert len(rep["A"]) == 4 and len(rep["B"]) == 4 and rep["servo"]["A"]


def test_model_table(capsys):
    code, out, _ = run(capsys, "model", PAPER)
    assert code == 0 and "true equilibrium" in out and "2g·cot θ0" in out


def test_check_json_unstable_is_exit_0(capsys):
    code, out, _ = run(capsys, "check", PAPER, "--gains", GAINS, "--model", "ideal", "--json")
    assert code == 0
    rep = json.loads(out)
    assert rep["stable"] is False and rep["spectral_abscissa"] > 0
    assert all(set(c) >= {"name", "value", "ok"} for c in rep["conditions"])
    assert len(rep["poles"]) == 4 and all(len(p) == 2 for p in rep["poles"])
    assert "min_damping" in rep


def test_check_gains_file_and_table(capsys):
    code, out, _ = run(capsys, "check", PAPER, str(PROBLEMS / "gains" / "sun2018-published.yaml"))
    assert code == 0 and "UNSTABLE" in out and "FAIL" in out and "model full" in out   # the file's tuning.model


def test_check_stable_gains(capsys):
    # full-state-feedback gains placing the ideal poles at −40…−70 1/s
    code, out, _ = run(capsys, "check", PAPER, "--gains", "-5688.02,-83.7195,6884.58,93.1283", "--model", "ideal",
                       "--json")
    rep = json.loads(out)
    assert code == 0 and rep["stable"] is True and rep["spectral_abscissa"] < 0


BAD_PARAMS = [
    # (yaml text, expected fragment of the one-line message)
    ("[1, 2]", "top level must be a mapping"),
    ("", "top level must be a mapping"),
    ("name: x\nballs: []\nmagnet: {theta0_deg: 40}\n", "balls must have at least 1 item"),
    ("name: x\nmagnet: {theta0_deg: 40}\n", "balls is required"),
    ("name: x\nballs:\n - {name: a, mass_kg: -0.1, force_constant_N_m2: 2e-5, gap_compensation_m: 1e-3}\n"
     "magnet: {theta0_deg: 40}\n", "balls[0].mass_kg must be >= 1e-06; got -0.1"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0, force_constant_N_m2: 2e-5, gap_compensation_m: 1e-3}\n"
     "magnet: {theta0_deg: 40}\n", "balls[0].mass_kg must be >= 1e-06; got 0"),
    ("name: x\nballs:\n - {name: a, mass_kg: .nan, force_constant_N_m2: 2e-5, gap_compensation_m: 1e-3}\n"
     "magnet: {theta0_deg: 40}\n", "balls[0].mass_kg must be finite"),
    ("name: x\nballs:\n - {name: a, mass_kg: heavy, force_constant_N_m2: 2e-5, gap_compensation_m: 1e-3}\n"
     "magnet: {theta0_deg: 40}\n", "balls[0].mass_kg must be a number in kg"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 95}\n", "magnet.theta0_deg must be < 90; got 95"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 0}\n", "magnet.theta0_deg must be > 0; got 0"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     " - {name: a, mass_kg: 0.1, force_constant_N_m2: 4e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 40}\n", "balls[1].name must be unique; got 'a'"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 9e-3}\n"
     "magnet: {theta0_deg: 40}\n", "balls[0] must have a positive air gap at the equilibrium"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3, "
     "colour: red}\nmagnet: {theta0_deg: 40}\n", "balls[0].colour is not a known key"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5}\nmagnet: {theta0_deg: 40}\n",
     "balls[0].gap_compensation_m is required"),
    ("name: x\nbals: []\n", "bals is not a known key"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 40}\nservo: {inertia_kg_m2: 6e-4, kp3_N_m_per_rad: 47, kd3_N_m_s_per_rad: 0.3, "
     "derivative_on: both}\n", "servo.derivative_on must be one of 'error', 'measurement'; got 'both'"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 40}\nsensor: {range_m: [3e-3, 1e-3], resolution_m: 2e-6}\n",
     "sensor.range_m must have low < high"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 40}\ncontroller: {sample_time_s: -1e-4, derivative_filter_s: 0}\n",
     "controller.sample_time_s must be >= 1e-06"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 40}\ncontroller: {sample_time_s: 1e-4, derivative_filter_s: 0, reference_filter_s: -0.02}\n",
     "controller.reference_filter_s must be >= 0"),
    ("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2e-3}\n"
     "magnet: {theta0_deg: 40}\ncontroller: {sample_time_s: 1e-4, derivative_filter_s: 0, reference_filter_s: .nan}\n",
     "controller.reference_filter_s must be"),
    ("name: x\nballs: [\n", "must be valid YAML"),
    ("!!python/object:os.system {}\n", "must be valid YAML"),
]


@pytest.mark.parametrize("text,fragment", BAD_PARAMS)
def test_bad_parameter_files(tmp_path, capsys, text, fragment):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    before = sorted(tmp_path.iterdir())
    code, out, err = run(capsys, "model", str(f))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(f) in err and fragment in err, err
    assert sorted(tmp_path.iterdir()) == before          # nothing written


def test_missing_file(capsys):
    code, _, err = run(capsys, "model", "no/such/file.yaml")
    assert code == 2 and "no/such/file.yaml: file must exist" in err


def test_stated_needs_gaps(tmp_path, capsys):
    f = tmp_path / "nogap.yaml"
    f.write_text("name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, "
                 "gap_compensation_m: 2e-3}\nmagnet: {theta0_deg: 40}\n")
    code, _, err = run(capsys, "model", str(f), "--at", "stated")
    assert code == 2 and "balls[0].gap_m is required" in err


@pytest.mark.parametrize("argv,fragment", [
    (["check", PAPER, "--gains", "1,2,3"], "must have 4 numbers"),
    (["check", PAPER, "--gains", "1,2,3,abc"],
     "kd2 must be a number (plain decimal, e.g. -3372.39 or 1.2e3); got 'abc'"),
    (["check", PAPER, "--gains", "1,2,3,nan"], "kd2 must be finite"),
    (["check", PAPER, "--gains", GAINS, "--model", "fancy"], "invalid choice: 'fancy'"),
    (["check", PAPER], "gains are required"),
    (["model", PAPER, "--at", "nowhere"], "invalid choice"),
])
def test_bad_cli_input(capsys, argv, fragment):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and err.count("\n") == 1 and fragment in err, err


def test_bad_gains_file(tmp_path, capsys):
    f = tmp_path / "g.yaml"
    f.write_text("format: tuner-gains/1\ngains:\n  left: {kp_rad_per_m: 1, kd_rad_s_per_m: 2}\n")
    code, _, err = run(capsys, "check", PAPER, str(f))
    assert code == 2 and "gains.right is required" in err
    f.write_text("format: tuner-gains/1\ngains:\n  left: {kp_rad_per_m: 1, kd_rad_s_per_m: 2}\n"
                 "  middle: {kp_rad_per_m: 1, kd_rad_s_per_m: 2}\n")
    code, _, err = run(capsys, "check", PAPER, str(f))
    assert code == 2 and "gains.middle must be a ball of rig sun2018" in err


def test_installed_command_runs():
    exe = Path(sys.executable).with_name("tuner")
    proc = subprocess.run([str(exe), "model", PAPER, "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["rig"] == "sun2018"
    proc = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "check" in proc.stdout and "rad/m" in proc.stdout


def test_parameter_docs_are_generated_from_the_schema():
    from tuner.model.schema import docs_text
    assert (Path(__file__).resolve().parents[1] / "docs" / "parameter-file.md").read_text() == docs_text()


# ---------------------------------------------------------------- no silent substitutes
def _without(tmp_path, *sections):
    import yaml

    data = yaml.safe_load(Path(PAPER).read_text())
    for s in sections:
        data.pop(s)
    path = tmp_path / ("sun2018-no-" + "-".join(sections) + ".yaml")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def test_full_model_without_servo_is_refused(tmp_path, capsys):
    params = _without(tmp_path, "servo")
    for argv in (["check", params, "--gains", GAINS, "--model", "full"],
                 ["tune", params, "--model", "full", "--starts", "1"]):
        code, out, err = run(capsys, *argv)
        assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
        assert "servo" in err and "--model full" in err


def test_tune_says_when_it_did_not_verify_by_simulation(tmp_path, capsys):
    params = _without(tmp_path, "sensor")
    code, out, _ = run(capsys, "tune", params, "--model", "ideal", "--starts", "1", "--json")
    sim = json.loads(out)["certificate"]["simulation"]
    assert code == 0 and sim["ran"] is False and "not verified by simulation" in sim["reason"]
    assert "sensor" in sim["reason"]
    code, out, _ = run(capsys, "tune", params, "--model", "ideal", "--starts", "1")
    assert code == 0 and "NOT RUN" in out and "not verified by simulation" in out
    code, out, _ = run(capsys, "tune", PAPER, "--model", "ideal", "--starts", "1", "--no-simulate", "--json")
    sim = json.loads(out)["certificate"]["simulation"]
    assert sim["ran"] is False and "--no-simulate" in sim["reason"]


def test_simulate_without_sensor_says_so(tmp_path, capsys):
    params = _without(tmp_path, "sensor")
    code, out, _ = run(capsys, "simulate", params, "--gains", "-3372.39,-36.9984,4125.44,40.1909", "--duration",
                       "0.2", "--json")
    assert code == 0 and "no sensor section" in json.loads(out)["sensor"]


@pytest.mark.parametrize("extra, source", [([], "tuning.time_limit_s"), (["--time-limit", "1e9"], "--time-limit")])
def test_an_out_of_range_tuning_value_names_where_the_user_wrote_it(tmp_path, capsys, extra, source):
    """A value from the parameter file is the file's key; the same rule broken on the command line is the option."""
    params = tmp_path / "p.yaml"
    text = (Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml").read_text()
    assert "time_limit_s: 900" in text
    params.write_text(text.replace("time_limit_s: 900", "time_limit_s: 100000"))
    assert main(["tune", str(params), "--objective", "decay", "--no-simulate", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and source in err[0] and ("--time-limit" in err[0]) == (source == "--time-limit"), err


def test_a_long_validate_says_how_long_before_it_runs(capsys):
    import argparse

    from tuner.cli import _validate_estimate
    _validate_estimate(argparse.Namespace(params=str(PROBLEMS / "sun2018.yaml"), trials=10_000, duration=1.0,
                                          spec=True, phases=4))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trial-seconds" in err and "minutes" in err
    _validate_estimate(argparse.Namespace(params=str(PROBLEMS / "sun2018.yaml"), trials=10, duration=1.0,
                                          spec=False, phases=4))
    assert capsys.readouterr().err == ""
    for trials in (10 ** 9, 0):             # refused by the command itself: no estimate before its one line
        _validate_estimate(argparse.Namespace(params=str(PROBLEMS / "sun2018.yaml"), trials=trials, duration=1.0,
                                              spec=False, phases=4))
        assert capsys.readouterr().err == ""


def test_a_refused_export_writes_neither_file_and_says_why(tmp_path, capsys, monkeypatch):
    """tune --out X --export Y: the pair is one result; a refused export leaves no X and names its reason."""
    import tuner.report.commands as commands
    from tuner.export import ExportRefused

    def refuse(*a, **kw):
        raise ExportRefused(["monte_carlo: 6 % of 1000 rigs levitate, the file asks for 90 %"])

    monkeypatch.setattr(commands, "build_design_export", refuse)
    out, ctl = tmp_path / "g.yaml", tmp_path / "c.yaml"
    code = main(["tune", str(PROBLEMS / "sun2018-decay.yaml"), "--objective", "decay", "--starts", "2",
                 "--no-simulate", "--out", str(out), "--export", str(ctl)])
    err = capsys.readouterr().err
    assert code == 3 and not out.exists() and not ctl.exists()
    assert "6 % of 1000 rigs" in err and "nothing written" in err and err.count("\n") == 1
