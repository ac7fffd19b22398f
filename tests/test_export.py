"""Controller export: round trip, bit-for-bit simulation, every kind of damage refused, units."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import PROBLEMS, PUBLISHED, ROOT
from tuner.cli import main
from tuner.export import (
    UNITS,
    ExportRefused,
    build_export,
    canonical_checksum,
    check_against_rig,
    load_rig_controller,
    read_controller,
    verify_file,
    write_export,
)
from tuner.model.closed_loop import Gains
from tuner.rigside.controller import RigController
from tuner.sim.simulate import Step, controller_config, simulate

DESIGN = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "sun2018" / "controller.yaml"


@pytest.fixture(scope="module")
def exported(tmp_path_factory, paper_rig):
    path = tmp_path_factory.mktemp("exp") / "ctl.yaml"
    write_export(build_export(paper_rig, DESIGN, timestamp="2026-01-01T00:00:00Z"), path)
    return path


def test_round_trip_and_units(exported, paper_rig):
    ec = read_controller(exported, paper_rig.sha256)
    assert ec.config == controller_config(paper_rig, DESIGN)
    assert ec.content["units"] == UNITS and ec.content["validation"]["simulation"]["passed"]
    # rig units: degrees per volt; converting back gives the SI gains
    ru = ec.content["rig_units"]
    for g, kp, kd in zip(ru["gains"], DESIGN.kp, DESIGN.kd):
        assert g["kp"] * ru["sensor_V_per_m"] / ru["angle_command_per_rad"] == pytest.approx(kp, rel=1e-12)
        assert g["kd"] * ru["sensor_V_per_m"] / ru["angle_command_per_rad"] == pytest.approx(kd, rel=1e-12)
    assert ru["gain_units"] == {"kp": "deg/V", "kd": "deg*s/V"}


def test_the_reference_prefilter_ships_and_a_pre_1_2_file_reads_as_none(tmp_path, paper_rig):
    from dataclasses import replace as dc_replace
    rig = paper_rig.replace(controller=dc_replace(paper_rig.controller, reference_filter_s=0.02))
    path = tmp_path / "ctl.yaml"
    write_export(build_export(rig, DESIGN, timestamp="t"), path)
    ec = read_controller(path)
    assert ec.config.reference_filter_s == 0.02 and ec.config == controller_config(rig, DESIGN)
    assert ec.content["format_version"] == 1.2 and ec.content["reference_filter"]["time_constant_s"] == 0.02
    old = build_export(paper_rig, DESIGN, timestamp="t")
    del old["reference_filter"]
    old["format_version"] = 1.1
    old["checksum"]["value"] = canonical_checksum({k: v for k, v in old.items() if k != "checksum"})
    write_export(old, tmp_path / "old.yaml")
    assert read_controller(tmp_path / "old.yaml").config.reference_filter_s == 0.0
    assert check_against_rig(old, paper_rig) == []            # right for a rig without a prefilter
    assert any("reference_filter" in r for r in check_against_rig(old, rig))     # not for one with


def test_export_is_reproducible(paper_rig):
    a = build_export(paper_rig, DESIGN, timestamp="t")
    b = build_export(paper_rig, DESIGN, timestamp="t")
    assert a == b and a["checksum"]["value"] == canonical_checksum(a)


def test_loaded_controller_simulates_bit_for_bit(exported, paper_rig):
    steps = [Step("reference", 0, 2e-6, 0.05)]
    cfg = controller_config(paper_rig, DESIGN)
    mem = simulate(paper_rig, cfg, steps=steps, duration_s=0.3)
    ctl = load_rig_controller(exported)
    assert isinstance(ctl, RigController)
    shipped = simulate(paper_rig, ctl.config, steps=steps, duration_s=0.3, controller=ctl)
    assert np.array_equal(mem.z, shipped.z) and np.array_equal(mem.theta_ref, shipped.theta_ref)


def _damaged(exported, tmp_path, edit):
    text = exported.read_text()
    data = yaml.safe_load(text)
    out = tmp_path / "damaged.yaml"
    result = edit(data, text)
    out.write_text(result if isinstance(result, str) else yaml.safe_dump(data, sort_keys=False))
    return verify_file(out)


@pytest.mark.parametrize("name,edit,fragment", [
    ("edited gain", lambda d, t: d["balls"][0].__setitem__("kp_rad_per_m", -3000.0), "checksum mismatch"),
    ("truncated", lambda d, t: t[: len(t) // 2], ""),
    ("wrong version", lambda d, t: d.__setitem__("format_version", 2), "format_version is 2"),
    ("missing key", lambda d, t: d.pop("safety"), "missing keys: safety"),
    ("unknown key", lambda d, t: d.__setitem__("extra", 1), "unknown keys: extra"),
    ("NaN", lambda d, t: d.__setitem__("sample_time_s", float("nan")), "non-finite number at sample_time_s"),
    ("units changed", lambda d, t: d["units"].__setitem__("kp", "deg/mm"), "unit names differ"),
    ("not a controller", lambda d, t: "just: text\n", "format is None"),
])
def test_every_damage_is_refused_with_its_reason(exported, tmp_path, name, edit, fragment):
    rep = _damaged(exported, tmp_path, edit)
    assert rep["ok"] is False and rep["reasons"], name
    assert any(fragment in r for r in rep["reasons"]), (name, rep["reasons"])


def test_unstable_gains_with_a_recomputed_checksum_are_refused(exported, tmp_path):
    data = yaml.safe_load(exported.read_text())
    for b, (kp, kd) in zip(data["balls"], np.reshape(PUBLISHED, (2, 2))):
        b["kp_rad_per_m"], b["kd_rad_s_per_m"] = float(kp), float(kd)
    data["checksum"]["value"] = canonical_checksum(data)
    out = tmp_path / "forged.yaml"
    out.write_text(yaml.safe_dump(data))
    rep = verify_file(out)
    assert not rep["ok"] and any("stability re-check fails" in r for r in rep["reasons"])


def test_parameter_file_changed_since_export(exported, tmp_path):
    rep = verify_file(exported, params_sha256="0" * 64)
    assert not rep["ok"] and any("parameter file changed" in r for r in rep["reasons"])


def test_unstable_gains_are_not_exported(paper_rig):
    with pytest.raises(ExportRefused, match="unstable"):
        build_export(paper_rig, Gains.from_vector(PUBLISHED), timestamp="t")


def test_export_cli(tmp_path, capsys):
    gains = tmp_path / "g.yaml"
    gains.write_text("format: tuner-gains/1\ngains:\n  left: {kp_rad_per_m: -3372.39, kd_rad_s_per_m: -36.9984}\n"
                     "  right: {kp_rad_per_m: 4125.44, kd_rad_s_per_m: 40.1909}\n")
    out = tmp_path / "c.yaml"
    params = str(PROBLEMS / "sun2018-decay.yaml")
    assert main(["export", params, str(gains), "--out", str(out), "--timestamp", "x", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    assert main(["export", params, str(gains), "--out", str(out)]) == 2            # exists, no --force
    assert "already exists" in capsys.readouterr().err
    assert main(["verify", str(out), "--params", params, "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep == {"ok": True, "reasons": [], "file": str(out), "checked": "integrity and the parameter file",
                   "validation_passed": True, "forced": False, "failed_checks": [],
                   "notes": [], "rerun": {"simulation_passed": True}}
    bad = tmp_path / "bad.yaml"
    assert main(["export", params, "--gains", ",".join(map(str, PUBLISHED)), "--out", str(bad)]) == 3
    assert not bad.exists() and list(tmp_path.glob(".*.tmp")) == []
    assert main(["export", params, str(gains), "--out", "/no/such/dir/c.yaml"]) == 2
    capsys.readouterr()
    assert main(["simulate", params, "--controller", str(out), "--duration", "0.2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["levitated"] is True


def test_committed_controller_file_verifies(shipped_rig):
    rep = verify_file(COMMITTED, rig=shipped_rig)
    assert {k: rep[k] for k in ("ok", "reasons", "checked", "notes")} == {
        "ok": True, "reasons": [], "checked": "integrity and the parameter file", "notes": []}


def _perturbed_expm(monkeypatch, rel):
    """Every matrix exponential the recomputation takes, perturbed entry by entry at ``rel`` (seeded): the
    rounding of another BLAS kernel or CPU, magnified ~10^5 times."""
    import scipy.linalg

    exact = scipy.linalg.expm
    rng = np.random.default_rng(7)
    monkeypatch.setattr(scipy.linalg, "expm", lambda M: (E := exact(M)) * (1 + rel * rng.uniform(-1, 1, E.shape)))


def test_committed_controller_file_verifies_when_the_recomputation_rounds_otherwise(monkeypatch, shipped_rig):
    """Another machine's expm differs in the last digits; the shipped file must still verify, compared with
    tolerances that follow the conditioning (the backward error of the re-check polynomial, the measured
    sensitivity of each pole), while a bitwise comparison of the re-check matrix would refuse it."""
    from tuner.export import _determined
    from tuner.model.closed_loop import Gains as G

    content = yaml.safe_load(COMMITTED.read_text())
    gains = G(kp=tuple(b["kp_rad_per_m"] for b in content["balls"]),
              kd=tuple(b["kd_rad_s_per_m"] for b in content["balls"]))
    _perturbed_expm(monkeypatch, 1e-10)
    from tuner.export import _with_file_filter
    Q = np.asarray(_determined(_with_file_filter(shipped_rig, content), gains)["stability_recheck"]["Q"])
    assert not np.allclose(Q, content["stability_recheck"]["Q"], rtol=1e-12, atol=0), "the perturbation shows"
    assert verify_file(COMMITTED, rig=shipped_rig)["ok"] is True


@pytest.mark.parametrize("edit,fragment", [
    (lambda v: v.__setitem__("decay_rate_1_s", v["decay_rate_1_s"] * (1 + 1e-3)), "validation.decay_rate_1_s"),
    (lambda v: v.__setitem__("min_damping", v["min_damping"] + 1e-3), "validation.min_damping"),
    (lambda v: v["poles_1_s"][-1].__setitem__(0, v["poles_1_s"][-1][0] * (1 + 1e-3)), "validation.poles_1_s"),
], ids=["decay +0.1 %", "damping +0.001", "slowest pole +0.1 %"])
def test_a_small_forged_figure_is_still_refused(tmp_path, shipped_rig, edit, fragment):
    """The tolerances are not loose: a figure forged by a part in a thousand is outside them."""
    forged = _forge(COMMITTED, tmp_path, lambda d: edit(d["validation"]))
    rep = verify_file(forged, rig=shipped_rig)
    assert rep["ok"] is False and any(fragment in r for r in rep["reasons"]), rep["reasons"]


@pytest.mark.parametrize("path", sorted((ROOT / "results").rglob("*controller*.yaml")),
                         ids=lambda p: p.relative_to(ROOT / "results").as_posix())
def test_every_committed_controller_matches_the_json_schema_and_its_reader(path):
    """Every controller file in results/ (pd 1.2 and pid 1.3): the schema and the reader both accept it."""
    import jsonschema

    schema = json.loads((ROOT / "docs" / "export-schema.json").read_text())
    jsonschema.validate(yaml.safe_load(path.read_text()), schema)
    assert verify_file(path)["ok"] is True


# ---------------------------------------------------------------- the shipped controller is the simulated one
def _edited_params(tmp_path, old, new):
    text = (PROBLEMS / "sun2018-decay.yaml").read_text()
    assert old in text
    path = tmp_path / "sun2018-edited.yaml"
    path.write_text(text.replace(old, new))
    return str(path)


@pytest.mark.parametrize("command", ["simulate", "validate"])
def test_simulate_controller_refuses_an_edited_parameter_file(exported, tmp_path, capsys, command):
    # the export was made at T = 0.1 ms; the edited file says 0.2 ms
    params = _edited_params(tmp_path, "sample_time_s: 1.0e-4", "sample_time_s: 2.0e-4")
    extra = ["--trials", "2"] if command == "validate" else []
    code = main([command, params, "--controller", str(exported), "--duration", "0.2", "--json", *extra])
    cap = capsys.readouterr()
    assert code == 2 and cap.out == ""
    assert len(cap.err.strip().splitlines()) == 1 and "Traceback" not in cap.err
    assert "parameter file changed since export" in cap.err
    # and tuner verify refuses the same pair
    assert main(["verify", str(exported), "--params", params]) == 3


def test_simulate_controller_runs_the_file_itself(exported, paper_rig, capsys):
    params = str(PROBLEMS / "sun2018-decay.yaml")
    assert main(["simulate", params, "--controller", str(exported), "--duration", "0.3", "--step",
                 "reference:left:2e-6", "--step-time", "0.05", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    cfg = yaml.safe_load(exported.read_text())
    assert rep["sample_time_s"] == cfg["sample_time_s"] == 1e-4
    assert rep["controller"]["source"].startswith("exported controller file")
    direct = simulate(paper_rig, read_controller(exported).config, steps=[Step("reference", 0, 2e-6, 0.05)],
                      duration_s=0.3)
    assert rep["final_displacement_m"] == {n: float(x) for n, x in zip(paper_rig.ball_names,
                                                                        direct.final_displacement_m[0])}


# ---------------------------------------------------------------- the file's own validation
def test_failed_monte_carlo_refuses_the_export_unless_forced(paper_rig, monkeypatch):
    # a 10-trial Monte Carlo over the file's box: the design levitates in few of them
    content = build_export(paper_rig, DESIGN, timestamp="t", trials=10, seed=2018, allow_failed_validation=True)
    monkeypatch.setattr("tuner.sim.simulate.monte_carlo", lambda rig, cfg, trials, seed, **kw: {
        k: content["validation"]["monte_carlo"][k] for k in ("trials", "seed", "levitated_fraction", "failures")})
    with pytest.raises(ExportRefused, match="monte_carlo") as exc:      # the same finding, not forced
        build_export(paper_rig, DESIGN, timestamp="t", trials=10, seed=2018)
    reason = str(exc.value)
    v = content["validation"]
    mc = [c for c in v["checks"] if c["name"] == "monte_carlo"][0]
    frac = v["monte_carlo"]["levitated_fraction"]
    assert mc["value"] == frac and frac < 0.95 and mc["passed"] is False and ">= 0.95" in mc["criterion"]
    assert v["passed"] is False and v["forced"] is True
    assert {c["name"] for c in v["checks"]} == {"stability", "nonlinear_simulation", "monte_carlo"}
    assert all(set(c) >= {"name", "criterion", "value", "passed"} for c in v["checks"])
    assert "levitated fraction" in reason and "--allow-failed-validation" in reason
    assert content["checksum"]["value"] == canonical_checksum(content)


def test_passing_validation_is_not_forced(exported):
    v = yaml.safe_load(exported.read_text())["validation"]
    assert v["passed"] is True and v["forced"] is False and all(c["passed"] for c in v["checks"])
    assert v["not_checked"] == ["monte_carlo: not run (export --trials N runs it)"]


def test_export_cli_refuses_a_failed_validation(tmp_path, capsys, monkeypatch):
    import tuner.sim.simulate

    # the real Monte Carlo is exercised by mc_export; here a stand-in finds 1 of 4 trials levitated
    monkeypatch.setattr(tuner.sim.simulate, "monte_carlo", lambda rig, cfg, trials, seed, **kw: {
        "trials": trials, "seed": seed, "levitated_fraction": 0.25, "levitated": 1, "failures": {"lost": 3}})
    params = str(PROBLEMS / "sun2018-decay.yaml")
    g = ",".join(map(str, DESIGN.vector))
    out = tmp_path / "c.yaml"
    assert main(["export", params, "--gains", g, "--out", str(out), "--trials", "4", "--seed", "2018"]) == 3
    assert "monte_carlo" in capsys.readouterr().err and not out.exists()
    assert main(["export", params, "--gains", g, "--out", str(out), "--trials", "4", "--seed", "2018",
                 "--allow-failed-validation", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["forced"] is True and rep["validation_passed"] is False
    assert [c["value"] for c in rep["checks"] if c["name"] == "monte_carlo"] == [0.25]
    assert yaml.safe_load(out.read_text())["validation"]["forced"] is True
    assert main(["verify", str(out), "--params", params]) == 0


# ---------------------------------------------------------------- verify: integrity only, or against the rig
def test_verify_without_params_says_integrity_only(exported, capsys):
    assert main(["verify", str(exported), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["checked"] == "integrity only"
    assert main(["verify", str(exported)]) == 0
    assert "integrity only" in capsys.readouterr().out


def _forge(path: Path, tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(path.read_text())
    edit(data)
    data["checksum"]["value"] = canonical_checksum(data)
    out = tmp_path / "forged.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def _stable_p0_q_for(data):
    """p0, Q under which the file's own re-check passes whatever its gains: Q = 0, p0 = (s + 1)^n."""
    n = len(data["stability_recheck"]["p0"]) - 1
    data["stability_recheck"]["p0"] = np.poly(-np.ones(n)).tolist()
    data["stability_recheck"]["Q"] = np.zeros_like(np.asarray(data["stability_recheck"]["Q"])).tolist()


def _set(*keys, value=None, scale=None):
    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = d[keys[-1]] * scale if scale is not None else value
    return edit


def _unstable_forged(d):
    for b, (kp, kd) in zip(d["balls"], np.reshape(PUBLISHED, (2, 2))):
        b["kp_rad_per_m"], b["kd_rad_s_per_m"] = float(kp), float(kd)
    _stable_p0_q_for(d)


def _rename(d):
    d["balls"][0]["name"] = "middle"
    d["rig"]["ball_order"][0] = "middle"


# (what is tampered, edit, fragment the reason must contain)
TAMPER = [
    ("sample time ×100", _set("sample_time_s", scale=100), "sample_time_s"),
    ("filter τ = 0", _set("derivative_filter", "time_constant_s", value=0.0), "derivative_filter.time_constant_s"),
    ("delay", _set("servo", "computation_delay_samples", value=0), "servo.computation_delay_samples"),
    ("reference filter", _set("reference_filter", "time_constant_s", value=0.05), "reference_filter.time_constant_s"),
    ("servo kp3", _set("servo", "kp3_N_m_per_rad", scale=2), "servo.kp3_N_m_per_rad"),
    ("servo derivative", _set("servo", "derivative_on", value="measurement"), "servo.derivative_on"),
    ("θ0", lambda d: d["operating_point"].update(theta0_rad=0.75, theta0_deg=math.degrees(0.75)),
     "operating_point.theta0_rad"),
    ("setpoint moved", lambda d: (d["balls"][0].__setitem__("setpoint_gap_m", 2.5e-3),
                                  d["operating_point"]["equilibrium_gaps_m"].__setitem__(0, 2.5e-3)),
     "balls[0].setpoint_gap_m"),
    ("equilibrium gaps", lambda d: (d["operating_point"]["equilibrium_gaps_m"].__setitem__(1, 1e-3),
                                    d["balls"][1].__setitem__("setpoint_gap_m", 1e-3)),
     "operating_point.equilibrium_gaps_m[1]"),
    ("ball order", lambda d: d["rig"]["ball_order"].reverse(), "rig.ball_order"),
    ("ball name", _rename, "balls[0].name"),
    ("angle limits ±100 rad", _set("safety", "angle_range_rad", value=[-100.0, 100.0]), "safety.angle_range_rad"),
    ("rate limit", _set("safety", "max_rate_rad_s", scale=10), "safety.max_rate_rad_s"),
    ("gap window", _set("safety", "gap_window_m", value=[0.0, 0.01]), "safety.gap_window_m"),
    ("sensor range", _set("safety", "sensor_range_m", value=[0.0, 0.01]), "safety.sensor_range_m"),
    ("trip samples", _set("safety", "trip_saturated_samples", value=5000), "safety.trip_saturated_samples"),
    ("p0 forged", _stable_p0_q_for, "stability_recheck.p0[1]"),
    ("Q forged", lambda d: d["stability_recheck"]["Q"][0].__setitem__(3, 0.0), "stability_recheck.Q[0][3]"),
    ("recheck model", _set("stability_recheck", "model", value="ideal"), "stability_recheck.model"),
    ("unstable gains, forged p0/Q", _unstable_forged, "rebuilt from the parameter file"),
    ("rig-unit gain", lambda d: d["rig_units"]["gains"][1].__setitem__("kp", 1.0), "rig_units.gains[1].kp"),
    ("rig-unit scale", _set("rig_units", "sensor_V_per_m", value=1000.0), "rig_units.sensor_V_per_m"),
    ("rig-unit command", _set("rig_units", "angle_command_per_rad", value=1.0), "rig_units.angle_command_per_rad"),
    ("validation decay", _set("validation", "decay_rate_1_s", scale=3), "validation.decay_rate_1_s"),
    ("validation damping", _set("validation", "min_damping", value=0.99), "validation.min_damping"),
    ("validation poles", lambda d: d["validation"]["poles_1_s"][0].__setitem__(0, -1e3), "validation.poles_1_s"),
    ("validation model", _set("validation", "model", value="ideal"), "validation.model"),
    ("phase margin", lambda d: d["validation"]["margins"].__setitem__(
        "phase_margin_deg", d["validation"]["margins"]["phase_margin_deg"] * 1.001), "validation.margins.phase_margin"),
    ("disk margin", lambda d: d["validation"]["margins"].__setitem__("disk_margin", 0.5), "validation.margins.disk"),
    ("another rig", _set("rig", "name", value="sun2019"), "rig.name"),
    ("ball count", lambda d: (d["balls"].pop(), d["rig"]["ball_order"].pop(), _stable_p0_q_for(d),
                              d["operating_point"]["equilibrium_gaps_m"].pop(),
                              d["stability_recheck"].__setitem__("Q", d["stability_recheck"]["Q"][:2])),
     "balls has 1 ball(s)"),
]


# (what is forged, edit, fragment of the reason): the reader alone refuses each, checksum recomputed or not
FORGED_BY_ITS_OWN_RULES = [
    ("sample time a boolean", _set("sample_time_s", value=True), "sample_time_s is True, expected a number > 0"),
    ("gain a boolean", lambda d: d["balls"][0].__setitem__("kp_rad_per_m", False), "balls[0].kp_rad_per_m is False"),
    ("gain a text", lambda d: d["balls"][1].__setitem__("kd_rad_s_per_m", "35.6"), "balls[1].kd_rad_s_per_m is '35.6'"),
    ("negative filter", _set("derivative_filter", "time_constant_s", value=-1e-3), "expected a number >= 0"),
    ("angle range reversed", _set("safety", "angle_range_rad", value=[1.5, 0.0]), "low < high"),
    ("rate limit a boolean", _set("safety", "max_rate_rad_s", value=True), "safety.max_rate_rad_s is True"),
    ("Q holds a boolean", lambda d: d["stability_recheck"]["Q"][0].__setitem__(0, True), "a list of numbers"),
    ("θ0 in degrees alone", _set("operating_point", "theta0_deg", value=45.0), "operating_point.theta0_deg is 45.0"),
    ("a setpoint alone", lambda d: d["balls"][0].__setitem__("setpoint_gap_m", 2.5e-3), "equilibrium_gaps_m differ"),
    ("trip rule", _set("safety", "trip_rule", value="never trips"), "safety.trip_rule is not what the exporter"),
    ("filter's text", _set("derivative_filter", "discretisation", value="forward Euler"), "derivative_filter.disc"),
    ("prefilter's text", _set("reference_filter", "discretisation", value="none"), "reference_filter.disc"),
    ("setpoint's text", _set("operating_point", "setpoint", value="0"), "operating_point.setpoint"),
    ("rig units' note", _set("rig_units", "note", value="volts = gap"), "rig_units.note"),
]


@pytest.mark.parametrize("name,edit,fragment", FORGED_BY_ITS_OWN_RULES, ids=[t[0] for t in FORGED_BY_ITS_OWN_RULES])
def test_the_reader_alone_refuses_values_and_texts_outside_its_rules(exported, tmp_path, name, edit, fragment):
    """A value the law runs that is no real number (a YAML boolean would run as 1), out of its range, a figure that
    disagrees with the value it restates, or a text beside the numbers that is not the exporter's: refused by the
    reader alone, although the checksum was recomputed."""
    rep = verify_file(_forge(exported, tmp_path, edit))
    assert rep["ok"] is False and any(fragment in r for r in rep["reasons"]), rep["reasons"]


@pytest.mark.parametrize("name,edit,fragment", TAMPER, ids=[t[0] for t in TAMPER])
def test_verify_params_refuses_every_tampered_field(exported, tmp_path, capsys, name, edit, fragment):
    forged = _forge(exported, tmp_path, edit)
    assert verify_file(forged)["ok"] is True, "integrity alone passes: the checksum was recomputed"
    params = str(PROBLEMS / "sun2018-decay.yaml")
    assert main(["verify", str(forged), "--params", params, "--json"]) == 3
    rep = json.loads(capsys.readouterr().out)
    assert rep["ok"] is False and rep["checked"] == "integrity and the parameter file"
    assert any(fragment in r for r in rep["reasons"]), rep["reasons"]


def test_untampered_file_verifies_against_its_parameter_file(exported, capsys):
    assert main(["verify", str(exported), "--params", str(PROBLEMS / "sun2018-decay.yaml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True


@pytest.mark.parametrize("other,fragment", [("sun2018-swapped.yaml", "another rig"),
                                            ("three-balls.yaml", "balls has 2 ball(s), rig 'three-balls' has 3")])
def test_controller_file_for_another_rig_is_refused(exported, capsys, other, fragment):
    params = str(PROBLEMS / other)
    assert main(["verify", str(exported), "--params", params, "--json"]) == 3
    assert any(fragment in r for r in json.loads(capsys.readouterr().out)["reasons"])
    assert main(["simulate", params, "--controller", str(exported), "--duration", "0.2"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and fragment in err


def test_export_monte_carlo_reports_progress(paper_rig):
    """A long export (--trials) reports its Monte Carlo's progress, ending at 1."""
    seen = []
    content = build_export(paper_rig, DESIGN, timestamp="t", trials=3, seed=1, allow_failed_validation=True,
                           progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0) and seen == sorted(seen)
    assert content["validation"]["monte_carlo"]["trials"] == 3


# ---------------------------------------------------------------- the file says what it is (hostile round 2)
def _add(*path, value=True):
    def edit(d):
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value
    return edit


@pytest.mark.parametrize("edit,where", [
    (_add("safety", "disable_trip"), "safety.disable_trip"),
    (_add("balls", 0, "ki_rad_per_m", value=10.0), "balls[0].ki_rad_per_m"),
    (_add("servo", "max_torque_N_m", value=1.0), "servo.max_torque_N_m"),
    (_add("derivative_filter", "order", value=2), "derivative_filter.order"),
    (_add("stability_recheck", "skip", value=True), "stability_recheck.skip"),
    (_add("validation", "checks", 0, "waived", value=True), "validation.checks[0].waived"),
    (_add("provenance", "git_commit", value={"hidden": 1}), "provenance.git_commit"),
], ids=["safety.disable_trip", "balls[0].ki", "servo.max_torque", "filter.order", "recheck.skip", "check.waived",
        "a mapping in a value slot"])
def test_an_unknown_key_at_any_depth_is_refused_by_the_reader_and_the_schema(exported, tmp_path, capsys, edit,
                                                                             where):
    """A key the reader does not know changes nothing it runs, so a file holding one is not the file the exporter
    wrote: refused by the integrity check (the checksum recomputed), by simulate --controller and by the schema."""
    import jsonschema

    forged = _forge(exported, tmp_path, edit)
    rep = verify_file(forged)
    assert rep["ok"] is False and any(where in r and "unknown keys" in r for r in rep["reasons"]), rep["reasons"]
    assert main(["simulate", str(PROBLEMS / "sun2018-decay.yaml"), "--controller", str(forged), "--duration",
                 "0.1"]) == 2
    assert where in capsys.readouterr().err
    schema = json.loads((Path(__file__).resolve().parents[1] / "docs" / "export-schema.json").read_text())
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(yaml.safe_load(forged.read_text()), schema)


def test_edited_difference_equations_are_refused(exported, tmp_path):
    forged = _forge(exported, tmp_path, lambda d: d["difference_equations"].__setitem__(3, "z = 0"))
    rep = verify_file(forged)
    assert rep["ok"] is False and any("difference_equations[3]" in r for r in rep["reasons"]), rep["reasons"]


def test_a_forced_file_says_so_in_the_first_line_and_in_json(capsys):
    """The shipped file failed its own Monte Carlo and was written forced: verify says so first, also when it
    accepts the file."""
    params = str(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    assert main(["verify", str(COMMITTED), "--params", params, "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["ok"] is True and rep["forced"] is True and rep["validation_passed"] is False
    assert any(c.startswith("monte_carlo") for c in rep["failed_checks"]), rep
    assert main(["verify", str(COMMITTED), "--params", params]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "FORCED" in first and "failed its own validation" in first.lower() and "monte_carlo" in first


@pytest.mark.parametrize("edit,fragment", [
    (lambda v: (v.__setitem__("passed", True), v.__setitem__("forced", False)), "validation.passed"),
    (lambda v: v["checks"][-1].__setitem__("passed", True), "validation.checks"),
    (lambda v: v.__setitem__("checks", [c for c in v["checks"] if c["name"] != "monte_carlo"]), "monte_carlo"),
    (lambda v: v["checks"][0].__setitem__("value", -1e-3), "validation.checks[0]"),
    (lambda v: (v["monte_carlo"].update(min_levitated_fraction=0.05, passed=True),
                v["checks"][-1].__setitem__("passed", True), v.update(passed=True, forced=False)), "monte_carlo"),
    (lambda v: (v["checks"][1].update(passed=False), v.update(passed=False, forced=True)), "nonlinear_simulation"),
], ids=["passed and forced flipped", "a failed check marked passed", "the failed check removed",
        "stability figure forged", "Monte Carlo threshold lowered in the record only", "simulation verdict flipped"])
def test_a_forced_files_verdicts_must_agree_with_its_checks(tmp_path, shipped_rig, edit, fragment):
    """Editing passed/forced/checks of a forced file (checksum recomputed) is refused: the verdicts must agree with
    the checks' own values, failures and criteria (the Monte Carlo criterion is rebuilt from its record), and with
    --params the stability figure is recomputed. (Anyone can still write a self-consistent file: the simulation and
    the Monte Carlo are not re-run by verify; `tuner validate --controller FILE` runs them.)"""
    forged = _forge(COMMITTED, tmp_path, lambda d: edit(d["validation"]))
    rep = verify_file(forged, rig=shipped_rig)
    assert rep["ok"] is False and any(fragment in r for r in rep["reasons"]), rep["reasons"]


def test_a_parameter_file_differing_by_a_comment_verifies_and_says_so(tmp_path, capsys):
    """The SHA-256 is of bytes; a comment or a trailing newline changes no value: accepted, with a note that the
    bytes differ and every value the controller depends on matches. A changed value is refused, named."""
    src = Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml"
    p = tmp_path / "sun2018.yaml"
    p.write_text(src.read_text() + "\n# a comment added after export\n")
    assert main(["verify", str(COMMITTED), "--params", str(p), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["ok"] is True and any("bytes differ" in n for n in rep["notes"]), rep
    text = src.read_text()
    assert "force_constant_rel: 0.05" in text               # a value the controller does not depend on
    p.write_text(text.replace("force_constant_rel: 0.05", "force_constant_rel: 0.5"))
    assert main(["verify", str(COMMITTED), "--params", str(p), "--json"]) == 3
    rep = json.loads(capsys.readouterr().out)
    assert any("its values changed" in r for r in rep["reasons"]), rep["reasons"]
    assert "kp3_N_m_per_rad: 47.56" in text
    p.write_text(text.replace("kp3_N_m_per_rad: 47.56", "kp3_N_m_per_rad: 47.0"))
    assert main(["verify", str(COMMITTED), "--params", str(p), "--json"]) == 3
    rep = json.loads(capsys.readouterr().out)
    assert any("servo.kp3_N_m_per_rad" in r for r in rep["reasons"]), rep["reasons"]


def test_the_schema_knows_exactly_the_keys_the_reader_knows():
    """docs/export-schema.json and the reader's key tree (tuner.export._TREE) name the same keys at every depth,
    and the schema refuses any other (additionalProperties false) wherever the reader does."""
    from tuner.export import _RECORD, _TREE

    schema = json.loads((Path(__file__).resolve().parents[1] / "docs" / "export-schema.json").read_text())

    def walk(node, tree, path):
        if tree is None or tree == _RECORD:
            return
        if isinstance(tree, list):
            return walk(node["items"], tree[0], path + "[]")
        obj = next((a for a in node.get("oneOf", []) if "properties" in a), node)
        assert set(obj["properties"]) == set(tree), path
        assert obj.get("additionalProperties") is False, path
        for k, sub in tree.items():
            walk(obj["properties"][k], sub, f"{path}.{k}")
    walk(schema, _TREE, "")


def test_a_format_1_0_file_still_reads(exported, tmp_path):
    """1.0 files had no trip samples, no prefilter and a validation summary without checks (margins_reason)."""
    def to_1_0(d):
        d["format_version"] = 1
        del d["reference_filter"], d["safety"]["trip_saturated_samples"]
        for k in ("passed", "forced", "checks", "not_checked"):
            del d["validation"][k]
        d["validation"]["margins_reason"] = "margins not computed"
        d["difference_equations"] = [e for e in d["difference_equations"] if not e.startswith("rho")]
    old = _forge(exported, tmp_path, to_1_0)
    rep = verify_file(old)
    assert rep["ok"] is True, rep["reasons"]


def _pass_the_monte_carlo(d):
    """A forgery that keeps the file consistent with itself: the failed Monte Carlo becomes a pass, every verdict
    with it (checksum recomputed by _forge)."""
    v = d["validation"]
    v["monte_carlo"].update(levitated_fraction=0.97, passed=True, failures={"lost": 6})
    for c in v["checks"]:
        if c["name"] == "monte_carlo":
            c.update(value=0.97, passed=True)
    v.update(passed=True, forced=False)


def _fail_the_simulation(d):
    v = d["validation"]
    v["simulation"]["passed"] = False
    for c in v["checks"]:
        if c["name"] == "nonlinear_simulation":
            c.update(passed=False, failures=["sensor +1e-05 m on left (phase 0/4): lost"], value=32 / 33)


@pytest.mark.parametrize("edit, fragment", [
    (_pass_the_monte_carlo, "validation.monte_carlo.levitated_fraction is 0.97; re-run from the parameter file"),
    (_fail_the_simulation, "validation.simulation.passed is False; re-run from the parameter file: True"),
], ids=["monte-carlo-passed", "simulation-failed"])
def test_a_validation_forged_consistently_is_refused_by_its_rerun(tmp_path, shipped_rig, capsys, edit, fragment):
    """The shipped file (its Monte Carlo fails: forced) with its validation rewritten consistently and the checksum
    recomputed: integrity alone accepts it, and so does every comparison with the parameter file; re-running the
    recorded validation (the simulation check, the Monte Carlo with the recorded trials and seed) refuses it."""
    forged = _forge(ROOT / "results" / "sun2018" / "controller.yaml", tmp_path, edit)
    assert verify_file(forged)["ok"] is True
    assert verify_file(forged, rig=shipped_rig, rerun=False)["ok"] is True
    rep = verify_file(forged, rig=shipped_rig)
    assert rep["ok"] is False and any(r.startswith(fragment) for r in rep["reasons"]), rep["reasons"]
    assert main(["verify", str(forged), "--params", str(PROBLEMS / "sun2018.yaml")]) == 3


def test_the_shipped_file_survives_its_rerun(shipped_rig):
    """The re-run of the shipped file's validation agrees with what it records (the Monte Carlo's fraction within
    the stated tolerance, which a machine's rounding of a chaotic run stays inside)."""
    rep = verify_file(ROOT / "results" / "sun2018" / "controller.yaml", rig=shipped_rig)
    assert rep["ok"] is True and rep["rerun"]["simulation_passed"] is True
    assert abs(rep["rerun"]["monte_carlo_levitated_fraction"] - 0.07) <= rep["rerun"]["monte_carlo_tolerance"]


@pytest.mark.parametrize("edit", [
    lambda d: d["balls"][0].__setitem__("ki_rad_per_m_s", 1.0),
    lambda d: d["safety"].__setitem__("max_rate_rad_s", True),
    lambda d: d["servo"].__setitem__("kp3_N_m_per_rad", "47.56"),
    lambda d: d["operating_point"].__setitem__("theta0_rad", False),
    lambda d: d["safety"].__setitem__("gap_window_m", [0.0]),
], ids=["ki-in-a-1.2-file", "rate-a-boolean", "servo-gain-a-text", "theta0-a-boolean", "window-one-number"])
def test_the_schema_refuses_what_the_reader_refuses(exported, tmp_path, edit):
    """docs/export-schema.json says what the reader enforces: ki only in a 1.3 file, every number a number."""
    import jsonschema

    forged = _forge(exported, tmp_path, edit)
    assert verify_file(forged)["ok"] is False
    schema = json.loads((ROOT / "docs" / "export-schema.json").read_text())
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(yaml.safe_load(forged.read_text()), schema)


def test_commands_that_run_a_forced_file_say_it_failed_its_validation(tmp_path, capsys):
    """The shipped file was written FORCED (its Monte Carlo fails): simulate, validate and survive --controller say so
    in their text and JSON (controller.file_validation), codegen in its line and JSON (forced, note)."""
    shipped = str(ROOT / "results" / "sun2018" / "controller.yaml")
    params = str(PROBLEMS / "sun2018.yaml")
    assert main(["simulate", params, "--controller", shipped, "--duration", "0.2", "--json"]) == 0
    fv = json.loads(capsys.readouterr().out)["controller"]["file_validation"]
    checks = yaml.safe_load(Path(shipped).read_text())["validation"]["checks"]
    recorded = [c for c in checks if not c.get("passed", True)]
    assert fv["forced"] is True and fv["failed_checks"][0].startswith("monte_carlo: ") and recorded
    assert main(["validate", params, "--controller", shipped, "--trials", "2", "--duration", "0.2"]) == 0
    assert "note: the controller file FAILED its own validation and was written FORCED" in capsys.readouterr().out
    assert main(["codegen", shipped, "--out", str(tmp_path / "c"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["forced"] is True and "FAILED its own validation" in rep["note"]
    assert main(["simulate", params, "--gains=-3407.312114,-32.18385829,4196.810648,35.663006", "--duration", "0.2",
                 "--json"]) == 0
    assert "file_validation" not in json.loads(capsys.readouterr().out)["controller"]     # no file: nothing to say


# hostile round 2, second audit: what the first fixes left open (checksum recomputed in every case)
@pytest.mark.parametrize("edit,fragment,reader_alone", [
    (lambda d: d["rig_units"]["gains"][0].__setitem__("ki", 1.0), "rig_units: an integral gain", True),
    (lambda d: d["rig_units"]["gain_units"].__setitem__("ki", "deg/(V*s)"), "rig_units: an integral gain", True),
    (lambda d: d["validation"].__setitem__("monte_carlo", {"trials": 1}), "validation.monte_carlo.seed is missing",
     True),
    (lambda d: d["validation"]["monte_carlo"].__setitem__("levitated_fraction", 7), "levitated_fraction is 7", True),
    (lambda d: d["validation"]["checks"][1].__setitem__("value", 0.0), "its value 0.0", True),
    (lambda d: d["validation"]["checks"][0].__setitem__("criterion", "nothing"), "checks (stability)", True),
    (lambda d: d["validation"].__setitem__("not_checked", ["everything"]), "validation.not_checked", True),
    (lambda d: d["validation"]["checks"][1].__setitem__("criterion", "nothing"), "its criterion is not the check",
     False),
    (lambda d: d["validation"]["simulation"]["rest"]["rest_jitter_m"].__setitem__("left", 1e-6),
     "validation.simulation.rest.rest_jitter_m", False),
    (lambda d: d["validation"]["simulation"]["rest"].__setitem__("levitated", False),
     "validation.simulation.rest.levitated", False),
    (lambda d: (d["validation"]["checks"][-1].update(value=0.97, passed=True),
                d["validation"].update(passed=True, forced=False,
                                       monte_carlo={"note": "not run (export --trials N runs it)"})),
     "is the \"not run\" note", True),
    (lambda d: d["validation"]["monte_carlo"].__setitem__("min_levitated_fraction", "0.95"),
     "min_levitated_fraction is '0.95'", True),
    (lambda d: d["validation"]["simulation"]["rest"].__setitem__("rest_trials", 15), "rest.rest_trials", False),
    (lambda d: d["validation"]["simulation"]["rest"]["rest_jitter_m"].__setitem__(
        "left", -d["validation"]["simulation"]["rest"]["rest_jitter_m"]["left"]), "rest.rest_jitter_m", False),
], ids=["rig-unit ki in a pd file", "rig-unit ki unit", "Monte Carlo record cut", "fraction 7", "simulation value 0",
        "stability criterion", "not_checked", "simulation criterion", "rest jitter", "rest verdict",
        "Monte Carlo whitewashed as not run", "minimum a text", "rest count", "negative jitter"])
def test_the_second_audits_forgeries_are_refused(tmp_path, shipped_rig, capsys, edit, fragment, reader_alone):
    forged = _forge(COMMITTED, tmp_path, edit)
    rep = verify_file(forged, rig=shipped_rig)
    assert rep["ok"] is False and any(fragment in r for r in rep["reasons"]), rep["reasons"]
    if reader_alone:
        assert verify_file(forged)["ok"] is False
    params = str(ROOT / "problems" / "sun2018.yaml")
    assert main(["verify", str(forged), "--params", params]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 1
