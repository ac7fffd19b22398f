"""A design is one object: the gains with the derivative filter τ and the reference prefilter they were made for.

``tune --out`` writes a ``tuner-gains/2`` file; every command that takes gains takes the design and runs on the
rig with its τ and prefilter, so ``tune`` then ``check`` on the file agree, and ``tune --out`` then ``export``
gives the controller of ``tune --export``, which ``tuner verify --params`` accepts.
"""
from __future__ import annotations

import dataclasses
import json
import math

import pytest
import yaml

import tuner
from conftest import PROBLEMS, ROOT
from tuner.cli import main
from tuner.errors import GainsError
from tuner.model.closed_loop import default_model
from tuner.model.design import Design
from tuner.model.gainsfile import dump_gains, load_design, load_gains
from tuner.model.rig import read_yaml, rig_from_mapping
from tuner.report.commands import out_text
from tuner.tuning import TuningResult, problem_from_rig
from tuner.tuning.problem import metrics

SUN = str(PROBLEMS / "sun2018.yaml")            # the main job's file: τ = 5 ms, prefilter 20 ms, ζ ≥ 0.2
DECAY = str(PROBLEMS / "sun2018-decay.yaml")    # a cheap tune (decay objective), no prefilter

# the main job's design (tune --objective survive on sun2018.yaml, results/sun2018/tuning.json): its own τ
_MAIN = json.loads((ROOT / "results" / "sun2018" / "tuning.json").read_text())["designs"]["full-default"]
MAIN_GAINS = tuner.Gains.from_vector(_MAIN["gains"])
MAIN_TAU = float(_MAIN["derivative_filter_s"])


def _json(capsys, argv):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if cap.out.strip() else None), cap.err


def _analyse(rig, gains):
    """The verdict of ``tuner.analyse`` on ``rig`` (with whatever τ it has), on the model every command defaults to."""
    return tuner.analyse(tuner.linearise(tuner.operating_point(rig, at=rig.tuning.at)), gains, default_model(rig))


# ---------------------------------------------------------------- reading both versions
def test_version_1_reads_with_the_parameter_files_time_constants(tmp_path, shipped_rig):
    f = tmp_path / "g1.yaml"
    f.write_text("format: tuner-gains/1\nrig: sun2018\ngains:\n"
                 "  right: {kp_rad_per_m: 4226.06, kd_rad_s_per_m: 37.0045}\n"
                 "  left: {kp_rad_per_m: -3432.92, kd_rad_s_per_m: -33.4093}\n")
    d = load_design(f, shipped_rig)
    assert d == Design(tuner.Gains(kp=(-3432.92, 4226.06), kd=(-33.4093, 37.0045)))
    assert d.derivative_filter_s is None and d.reference_filter_s is None
    assert d.apply(shipped_rig) is shipped_rig                       # nothing replaced: the file's own τ and τ_r
    assert d.resolved(shipped_rig).derivative_filter_s == shipped_rig.controller.derivative_filter_s == 5e-3
    assert load_gains(f, shipped_rig) == d.gains


def test_version_2_reads_its_own_time_constants(tmp_path, shipped_rig):
    f = tmp_path / "g2.yaml"
    f.write_text("format: tuner-gains/2\ngains:\n"
                 "  left: {kp_rad_per_m: -3432.92, kd_rad_s_per_m: -33.4093}\n"
                 "  right: {kp_rad_per_m: 4226.06, kd_rad_s_per_m: 37.0045}\n"
                 "derivative_filter_s: 3.5e-3\nreference_filter_s: 0\n")
    d = load_design(f, shipped_rig)
    assert d.derivative_filter_s == 3.5e-3 and d.reference_filter_s == 0.0
    rig_d = d.apply(shipped_rig)
    assert rig_d.controller.derivative_filter_s == 3.5e-3 and rig_d.controller.reference_filter_s == 0.0
    assert rig_d.controller.sample_time_s == shipped_rig.controller.sample_time_s
    # one key only: the other stays the parameter file's
    f.write_text(f.read_text().replace("reference_filter_s: 0\n", ""))
    d = load_design(f, shipped_rig)
    assert d.reference_filter_s is None and d.apply(shipped_rig).controller.reference_filter_s == 0.02


def test_version_2_round_trips_through_the_tune_out_writer(tmp_path, shipped_rig):
    prob = problem_from_rig(shipped_rig, objective="survive")
    res = TuningResult(status="optimal", problem=prob, gains=MAIN_GAINS,
                       metrics={"derivative_filter_s": MAIN_TAU})
    assert res.design == Design(MAIN_GAINS, MAIN_TAU, 0.02)          # the tuned τ, the file's prefilter
    text = out_text(res.design, shipped_rig)
    data = yaml.safe_load(text)
    assert data["format"] == "tuner-gains/2" and data["derivative_filter_s"] == MAIN_TAU
    assert data["reference_filter_s"] == 0.02
    f = tmp_path / "d.yaml"
    f.write_text(text, encoding="utf-8")
    assert load_design(f, shipped_rig) == res.design
    # an objective that does not tune τ: the file's τ, written out
    fixed = dataclasses.replace(res, metrics={"derivative_filter_s": None})
    assert yaml.safe_load(out_text(fixed.design, shipped_rig))["derivative_filter_s"] == 5e-3
    # a hostile ball name round-trips too
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    data["balls"][0]["name"] = 'it\'s "a b" #☃'
    rig = rig_from_mapping(data, source="test")
    f.write_text(out_text(res.design, rig), encoding="utf-8")
    assert load_design(f, rig) == res.design


def test_a_rig_without_a_controller_writes_and_reads_gains_only(tmp_path):
    data = read_yaml(PROBLEMS / "sun2018-decay.yaml")
    for key in ("controller", "tuning", "rig_units"):
        data.pop(key, None)
    rig = rig_from_mapping(data, source="test")
    d = Design(MAIN_GAINS)
    text = out_text(d, rig)
    assert "derivative_filter_s" not in text and "tuner-gains/2" in text
    f = tmp_path / "d.yaml"
    f.write_text(text)
    assert load_design(f, rig) == d
    with pytest.raises(GainsError) as exc:
        Design(MAIN_GAINS, 3e-3).apply(rig)
    assert exc.value.key == "derivative_filter_s" and "controller section" in exc.value.rule


@pytest.mark.parametrize("value", [-1e-3, float("nan"), float("inf"), True, "3ms", [1]])
def test_design_refuses_a_bad_derivative_filter(value):
    with pytest.raises(GainsError) as exc:
        Design(MAIN_GAINS, derivative_filter_s=value)
    assert exc.value.source == "api" and exc.value.key == "derivative_filter_s" and "finite" in exc.value.rule


@pytest.mark.parametrize("value", [-0.1, 10.5, float("nan"), False])
def test_design_refuses_a_bad_reference_filter(value):
    with pytest.raises(GainsError) as exc:
        Design(MAIN_GAINS, reference_filter_s=value)
    assert exc.value.key == "reference_filter_s" and ">= 0 and <= 10" in exc.value.rule


_V2 = ("format: tuner-gains/2\nrig: sun2018\ngains:\n  left: {kp_rad_per_m: -3432.92, kd_rad_s_per_m: -33.4093}\n"
       "  right: {kp_rad_per_m: 4226.06, kd_rad_s_per_m: 37.0045}\n")


@pytest.mark.parametrize("text, key, fragment", [
    (_V2 + "derivative_filter_s: -1.0e-3\n", "derivative_filter_s", "-0.001"),
    (_V2 + "derivative_filter_s: .nan\n", "derivative_filter_s", "nan"),
    (_V2 + "derivative_filter_s: .inf\n", "derivative_filter_s", "inf"),
    (_V2 + "derivative_filter_s: 3 ms\n", "derivative_filter_s", "'3 ms'"),
    (_V2 + "derivative_filter_s: true\n", "derivative_filter_s", "True"),
    (_V2 + "derivative_filter_s: null\n", "derivative_filter_s", "None"),
    (_V2 + "reference_filter_s: 11\n", "reference_filter_s", "11"),
    (_V2 + "reference_filter_s: -0.02\n", "reference_filter_s", "-0.02"),
    (_V2 + "derivative_filter: 3.0e-3\n", "derivative_filter", "not a known key"),
    (_V2 + "derivative_filter_s: 3.0e-3\nderivative_filter_s: 4.0e-3\n", "derivative_filter_s", "line"),
    (_V2.replace("/2", "/1") + "derivative_filter_s: 3.0e-3\n", "derivative_filter_s", "tuner-gains/2"),
    (_V2.replace("/2", "/4"), "format", "tuner-gains/3"),
    (_V2.replace("-33.4093", ".nan"), "gains.left.kd_rad_s_per_m", "nan"),
])
def test_bad_version_2_is_refused_with_exit_2_and_one_line(tmp_path, capsys, text, key, fragment):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    out = tmp_path / "c.yaml"
    for argv in (["check", SUN, f], ["export", SUN, f, "--out", out], ["simulate", SUN, "--controller", f],
                 ["region", SUN, "--mark", f, "--samples", "100"]):
        code = main([str(a) for a in argv])
        cap = capsys.readouterr()
        assert code == 2 and cap.out == "", (argv, cap)
        line = cap.err.strip()
        assert len(line.splitlines()) == 1 and str(f) in line and key in line and fragment in line, line
    assert not out.exists()


def test_derivative_filter_option_goes_with_gains_only(tmp_path, capsys):
    f = tmp_path / "d.yaml"
    f.write_text(_V2)
    code, _, err = _json(capsys, ["check", SUN, f, "--derivative-filter", "0.003"])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--derivative-filter" in err
    code, _, err = _json(capsys, ["check", SUN, "--gains", "1,2,3,4", "--derivative-filter", "-1"])
    assert code == 2 and "finite number of seconds >= 0" in err and "--derivative-filter" in err


# ---------------------------------------------------------------- tune, then check / export on its --out file
def test_tune_then_check_agree_on_the_out_file(tmp_path, capsys):
    out = tmp_path / "design.yaml"
    code, t, _ = _json(capsys, ["tune", SUN, "--objective", "decay", "--no-simulate", "--starts", "1", "--out", out,
                                "--json"])
    assert code == 0 and t["status"] == "optimal" and t["out"] == str(out)
    assert yaml.safe_load(out.read_text())["format"] == "tuner-gains/2"
    code, c, _ = _json(capsys, ["check", SUN, out, "--json"])
    assert code == 0 and c["stable"] is True and c["model"] == t["spec"]["model"]
    assert c["gains"] == t["gains"]
    assert math.isclose(c["min_damping"], t["min_damping"], rel_tol=1e-9)
    assert math.isclose(-c["spectral_abscissa"], t["decay_rate"], rel_tol=1e-9)
    assert c["derivative_filter_s"] == 5e-3 and c["reference_filter_s"] == 0.02     # the file's, written out


def test_tune_out_then_export_is_the_controller_of_tune_export(tmp_path, capsys):
    out, ctl, ctl2 = tmp_path / "design.yaml", tmp_path / "tuned.yaml", tmp_path / "exported.yaml"
    code, t, _ = _json(capsys, ["tune", DECAY, "--no-simulate", "--starts", "1", "--out", out, "--export", ctl,
                                "--json"])
    assert code == 0 and t["export"] == str(ctl)
    code, e, _ = _json(capsys, ["export", DECAY, out, "--out", ctl2, "--json"])
    assert code == 0 and e["ok"]
    _same_controller(ctl, ctl2)
    assert main(["verify", str(ctl2), "--params", DECAY]) == 0


def _same_controller(a, b):
    ca, cb = (yaml.safe_load(p.read_text()) for p in (a, b))
    for key in ("balls", "derivative_filter", "reference_filter", "sample_time_s", "operating_point", "servo",
                "safety", "stability_recheck"):
        assert ca[key] == cb[key], key
    for key in ("decay_rate_1_s", "min_damping", "poles_1_s"):
        assert ca["validation"][key] == cb["validation"][key], key
    return ca, cb


# ---------------------------------------------------------------- the τ-carrying path (the survive objective)
@pytest.fixture()
def tuned_tau(monkeypatch, shipped_rig):
    """``tuner.tuning.tune`` replaced by the main job's result (its own τ), so tune_report's --out and --export
    paths run on a τ-carrying result without the minutes of a survive search."""
    def fake_tune(prob, method="auto", progress=None, simulate=True, start_progress=None):
        p = dataclasses.replace(prob, rig=prob.rig.with_derivative_filter(MAIN_TAU))
        m = metrics(p.nominal(), MAIN_GAINS, p.model)
        return TuningResult(status="optimal", problem=prob, gains=MAIN_GAINS, method="fake", poles=m.pop("poles"),
                            metrics={**m, "derivative_filter_s": MAIN_TAU})
    monkeypatch.setattr("tuner.tuning.tune", fake_tune)
    return shipped_rig.with_derivative_filter(MAIN_TAU)


def test_check_runs_the_design_files_own_tau(tmp_path, capsys, shipped_rig, tuned_tau):
    out = tmp_path / "design.yaml"
    code, t, _ = _json(capsys, ["tune", SUN, "--out", out, "--json"])
    assert code == 0 and t["derivative_filter_s"] == MAIN_TAU
    assert load_design(out, shipped_rig) == Design(MAIN_GAINS, MAIN_TAU, 0.02)
    code, c, _ = _json(capsys, ["check", SUN, out, "--json"])
    own = _analyse(tuned_tau, MAIN_GAINS)
    files = _analyse(shipped_rig, MAIN_GAINS)
    assert code == 0 and c["stable"] is own.stable is True and c["derivative_filter_s"] == MAIN_TAU
    assert math.isclose(c["min_damping"], own.min_damping, rel_tol=1e-12)
    assert math.isclose(c["spectral_abscissa"], own.spectral_abscissa, rel_tol=1e-12)
    assert math.isclose(c["min_damping"], t["min_damping"], rel_tol=1e-9)
    assert math.isclose(-c["spectral_abscissa"], t["decay_rate"], rel_tol=1e-9)
    # the bug this guards against: at the parameter file's τ the same gains miss the file's ζ ≥ 0.2
    assert files.min_damping < shipped_rig.tuning.min_damping <= c["min_damping"]
    code, g, _ = _json(capsys, ["check", SUN, "--gains", ",".join(repr(float(x)) for x in MAIN_GAINS.vector), "--json"])
    assert math.isclose(g["min_damping"], files.min_damping, rel_tol=1e-12) and g["derivative_filter_s"] == 5e-3
    code, g, _ = _json(capsys, ["check", SUN, "--gains", ",".join(repr(float(x)) for x in MAIN_GAINS.vector),
                                "--derivative-filter", repr(MAIN_TAU), "--json"])
    assert math.isclose(g["min_damping"], own.min_damping, rel_tol=1e-12)


def test_export_of_the_design_file_is_the_controller_of_tune_export(tmp_path, capsys, shipped_rig, tuned_tau):
    out, ctl, ctl2 = tmp_path / "design.yaml", tmp_path / "tuned.yaml", tmp_path / "exported.yaml"
    code, t, _ = _json(capsys, ["tune", SUN, "--out", out, "--export", ctl, "--json"])
    assert code == 0 and t["export"] == str(ctl)
    code, e, err = _json(capsys, ["export", SUN, out, "--out", ctl2, "--json"])
    assert code == 0 and e["ok"] and e["derivative_filter_s"] == MAIN_TAU, err
    ca, cb = _same_controller(ctl, ctl2)
    assert cb["derivative_filter"]["time_constant_s"] == MAIN_TAU and cb["reference_filter"]["time_constant_s"] == 0.02
    assert cb["provenance"]["objective_and_constraints"]["derivative_filter_s"] == MAIN_TAU
    assert math.isclose(cb["validation"]["min_damping"], _analyse(tuned_tau, MAIN_GAINS).min_damping, rel_tol=1e-12)
    for f in (ctl, ctl2):
        assert main(["verify", str(f), "--params", SUN]) == 0
    capsys.readouterr()
    # a v1 file of the same gains runs at the file's τ = 5 ms: the file's own validation refuses it (exit 3)
    v1 = tmp_path / "v1.yaml"
    v1.write_text(dump_gains(MAIN_GAINS, shipped_rig))
    assert main(["export", SUN, str(v1), "--out", str(tmp_path / "v1-ctl.yaml")]) == 3


def test_export_of_a_design_with_its_own_prefilter_verifies(tmp_path, capsys, shipped_rig):
    f = tmp_path / "d.yaml"
    f.write_text(out_text(Design(MAIN_GAINS, MAIN_TAU, 0.03), shipped_rig))
    ctl = tmp_path / "c.yaml"
    code, e, err = _json(capsys, ["export", SUN, f, "--out", ctl, "--json"])
    assert code == 0 and e["reference_filter_s"] == 0.03, err
    c = yaml.safe_load(ctl.read_text())
    assert c["reference_filter"]["time_constant_s"] == 0.03
    assert c["provenance"]["objective_and_constraints"]["reference_filter_s"] == 0.03
    assert main(["verify", str(ctl), "--params", SUN]) == 0
    # the same file with the declaration taken out is refused: a prefilter the parameter file does not give
    from tuner.export import canonical_checksum, verify_file
    del c["provenance"]["objective_and_constraints"]["reference_filter_s"]
    del c["checksum"]
    c["checksum"] = {"algorithm": "sha256", "over": "x", "value": canonical_checksum(c)}
    forged = tmp_path / "forged.yaml"
    forged.write_text(yaml.safe_dump(c, sort_keys=False))
    rep = verify_file(forged, rig=shipped_rig)
    assert not rep["ok"] and any("reference_filter" in r for r in rep["reasons"]), rep


def test_simulate_validate_survive_region_run_the_design(tmp_path, capsys, shipped_rig):
    f = tmp_path / "d.yaml"
    f.write_text(out_text(Design(MAIN_GAINS, MAIN_TAU), shipped_rig))
    code, s, _ = _json(capsys, ["simulate", SUN, "--controller", f, "--duration", "0.05", "--json"])
    assert code == 0 and s["controller"]["derivative_filter_s"] == MAIN_TAU
    assert s["controller"]["reference_filter_s"] == 0.02 and str(f) in s["controller"]["source"]
    code, v, _ = _json(capsys, ["validate", SUN, "--controller", f, "--trials", "2", "--duration", "0.05",
                                "--json"])
    assert code == 0 and v["controller"]["derivative_filter_s"] == MAIN_TAU
    code, sv, _ = _json(capsys, ["survive", SUN, "--controller", f, "--kinds", "sensor", "--tolerance", "0.5",
                                 "--phases", "1", "--duration", "0.3", "--step-time", "0.05", "--json"])
    assert code == 0 and sv["controller"]["derivative_filter_s"] == MAIN_TAU
    code, r, _ = _json(capsys, ["region", SUN, "--mark", f, "--samples", "100", "--json"])
    own = _analyse(shipped_rig.with_derivative_filter(MAIN_TAU), MAIN_GAINS)
    (m,) = r["marks"]
    assert code == 0 and m["derivative_filter_s"] == MAIN_TAU and m["own_derivative_filter"] is True
    assert m["stable"] is True and math.isclose(m["min_damping"], own.min_damping, rel_tol=1e-12)
    assert f"{MAIN_TAU * 1e3:.3g} ms" in m["label"]
