"""Survival envelope: bisection against independent scalar runs, rest metrics, the file's
disturbance spec, the linear predictors, the CLI's bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest

import tuner
from conftest import PROBLEMS, ROOT
from tuner.cli import main
from tuner.model.closed_loop import Gains
from tuner.model.plant import linearise, operating_point
from tuner.model.rig import read_yaml
from tuner.rigside.controller import RigController
from tuner.sim.simulate import Step, controller_config, linear_final_displacement, simulate
from tuner.sim.survival import SurvivalInputError, linear_peaks, survival_envelope
from tuner.sim.validation import validate_design

# the decay design of problems/sun2018-decay.yaml (its tuning spec: full model, ζ ≥ 0.3, S ≤ 50;
# results/sun2018/gains/decay-full-S50.yaml): a sensor offset of about 6 µm on the right ball brings it down
REFERENCE = Gains(kp=(-3372.39, 4125.44), kd=(-36.9985, 40.191))
GAINS_ARG = "--gains=-3372.39,-36.9985,4125.44,40.191"


def _scalar(rig, kind, ball, value):
    """One trial through the plain simulate() path (the file's controller, no per-trial gains)."""
    return simulate(rig, controller_config(rig, REFERENCE), steps=[Step(kind, ball, value, 0.1)], duration_s=1.0,
                    record=False)


def test_envelope_fast_check(paper_rig):
    """The default run's envelope test: one case at 10 %, single-trial simulate() at (1 − tol) and (1 + 2 tol)."""
    tol = 0.1
    env = survival_envelope(paper_rig, REFERENCE, kinds=("sensor",), tolerance=tol, balls=[1], signs=(1,),
                            predict=False, phases=1)       # phase 0 only: the scalar runs below are phase 0
    e = env.entries()[0]
    m = e["max_magnitude"]
    assert 4.0e-6 < m < 6.3e-6          # coarse: the edge is fuzzy (chaotic limit cycle)
    assert e["failing_magnitude"] <= m * (1 + tol)
    assert _scalar(paper_rig, "sensor", 1, m * (1 - tol)).levitated[0]
    first = _scalar(paper_rig, "sensor", 1, e["failing_magnitude"])
    assert not first.levitated[0]
    assert {"struck": "struck yoke", "lost": "left the sensor range", "tripped": "tripped"}[
        first.failure[0].split(":")[0].split()[0]] == e["failure_mode"]


@pytest.mark.slow
def test_envelope_agrees_with_independent_scalar_runs(paper_rig):
    """Bisection (5 %) on one case, checked by single-trial simulate() calls at (1 − tol) and (1 + 2 tol)."""
    tol = 0.05
    env = survival_envelope(paper_rig, REFERENCE, kinds=("sensor",), tolerance=tol, balls=[1], signs=(1,),
                            predict=False, phases=1)
    e = env.entries()[0]
    assert e["converged"] and e["unit"] == "m"
    m = e["max_magnitude"]
    assert 5.2e-6 < m < 6.2e-6          # the largest survived sensor offset is 5.7 µm
    below = _scalar(paper_rig, "sensor", 1, m * (1 - tol))
    above = _scalar(paper_rig, "sensor", 1, m * (1 + 2 * tol))
    assert below.levitated[0] and below.failure[0] is None
    assert not above.levitated[0]
    first = _scalar(paper_rig, "sensor", 1, e["failing_magnitude"])
    assert e["failing_magnitude"] <= m * (1 + tol)
    # the failure mode of the envelope is that of the plain run at its failing magnitude (here: tripped, the angle
    # command saturated; struck yoke is accepted too)
    assert e["failure_mode"] in ("struck yoke", "tripped") and first.failure[0].startswith(e["failure_mode"])
    assert e["bound_by"] == "speed limit" and first.extras["first_speed_limit_s"][0] < first.failure_time_s[0]


@pytest.mark.slow
def test_reference_design_at_two_percent(paper_rig):
    """The reference design at 2 %, one phase, with the servo's kick inside its speed limit: the search finds the
    first failure of a sensor offset on the right ball at 4.56 µm (struck yoke): an island below the 5.6 µm edge
    the 5 % search of the test above reaches, which is how far one-phase edges move (docs/survival.md, "How far to
    trust")."""
    env = survival_envelope(paper_rig, REFERENCE, kinds=("sensor", "reference"), balls=[1], signs=(1,),
                            predict=False, phases=1)
    sensor, reference = env.entries()
    assert sensor["max_magnitude"] == pytest.approx(4.54e-6, rel=0.03)
    assert sensor["failure_mode"] == "struck yoke"
    for e in (sensor, reference):
        assert e["failing_magnitude"] <= e["max_magnitude"] * 1.02 + 1e-18
        r = _scalar(paper_rig, e["kind"], 1, e["max_magnitude"] * 0.98)
        assert r.levitated[0]


def test_per_trial_gains_match_a_hand_computed_control_law(paper_rig):
    """RigController with per-trial kp, kd, τ: u = −Σ kp (z − r) − kd v, v the backward-Euler filter, by hand."""
    cfg = controller_config(paper_rig, REFERENCE)
    rng = np.random.default_rng(1)
    kp, kd, tau = rng.normal(0, 4e3, (3, 2)), rng.normal(0, 40, (3, 2)), np.array([0.0, 1e-3, 5e-3])
    ctl = RigController(cfg._replace() if hasattr(cfg, "_replace") else cfg, trials=3, kp=kp, kd=kd,
                        derivative_filter_s=tau)
    d0 = np.array(cfg.setpoint_gaps_m)
    T = cfg.sample_time_s
    y0 = d0 + rng.normal(0, 2e-6, (3, 2))
    y1 = d0 + rng.normal(0, 2e-6, (3, 2))
    ctl.step(y0)
    out = ctl.step(y1)                          # the delay: out is the command of sample 0
    z0 = d0 - y0
    np.testing.assert_allclose(out, np.clip(cfg.theta0_rad - np.sum(kp * z0, axis=1), *cfg.angle_limits_rad))
    z1 = d0 - y1
    v1 = (z1 - z0) / (tau[:, None] + T)
    out2 = ctl.step(y1)
    np.testing.assert_allclose(out2, np.clip(cfg.theta0_rad - np.sum(kp * z1 + kd * v1, axis=1),
                                             *cfg.angle_limits_rad))


def test_designs_in_one_run_are_independent(paper_rig):
    """Two designs advancing together give what each gives alone (rows do not interact)."""
    other = Gains(kp=(-3000.0, 3800.0), kd=(-35.0, 38.0))
    both = survival_envelope(paper_rig, [REFERENCE, other], kinds=("impulse",), balls=[0], signs=(1,),
                             tolerance=0.3, duration_s=0.6, predict=False, max_rounds=2)
    alone = survival_envelope(paper_rig, other, kinds=("impulse",), balls=[0], signs=(1,), tolerance=0.3,
                              duration_s=0.6, predict=False, max_rounds=2)
    assert both.max_magnitude[1, 0] == alone.max_magnitude[0, 0]
    assert both.worst_magnitudes().shape == (2, 1)


def test_rest_metrics_are_the_trace_statistics(paper_rig):
    r = simulate(paper_rig, controller_config(paper_rig, REFERENCE), duration_s=0.3, record=True)
    tail = slice(int(0.9 * len(r.t)), None)
    np.testing.assert_allclose(r.extras["final_span_per_ball_m"][0], np.ptp(r.z[tail], axis=0))
    np.testing.assert_allclose(r.extras["command_span_at_end_rad"][0], np.ptp(r.theta_ref[tail]))
    np.testing.assert_allclose(r.extras["command_rms_at_end_rad"][0], np.std(r.theta_ref[tail]), rtol=1e-6)
    assert np.all(r.extras["final_span_per_ball_m"][0] > 0)      # quantisation: the balls never stop


def test_simulate_cli_reports_rest(capsys):
    assert main(["simulate", str(PROBLEMS / "sun2018-decay.yaml"), GAINS_ARG, "--duration", "0.3", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert set(rep["rest"]["rest_jitter_m"]) == {"left", "right"}
    assert rep["rest"]["angle_noise_rms_rad"] > 0 and rep["rest"]["angle_noise_peak_to_peak_rad"] > 0
    assert "angle_noise_rms_rad" in rep                           # the existing key stays
    assert main(["simulate", str(PROBLEMS / "sun2018-decay.yaml"), GAINS_ARG, "--duration", "0.3"]) == 0
    assert "at rest (last 10 %): jitter left" in capsys.readouterr().out


# ---------------------------------------------------------------- linear predictors
def test_linear_final_value_is_the_static_solution(paper_rig):
    """The sampled loop's end value per unit offset equals the N + 1 static equations (linear_final_displacement)."""
    lp = linear_peaks(paper_rig, REFERENCE, kinds=("sensor", "force"), duration_s=3.0)
    lin = linearise(operating_point(paper_rig))
    for kind in ("sensor", "force"):
        for j in range(2):
            exp = linear_final_displacement(lin, REFERENCE, [Step(kind, j, 1.0)])
            got = lp[(kind, j, 1)]["final_displacement_m_per_unit"]
            np.testing.assert_allclose([got["left"], got["right"]], exp, rtol=1e-3)


def test_linear_peak_matches_an_unquantised_small_impulse(paper_rig):
    """Far from every limit and without quantisation the nonlinear peak is the linear peak × magnitude."""
    P = 1e-7
    lp = linear_peaks(paper_rig, REFERENCE, kinds=("impulse",), duration_s=0.5)
    r = simulate(paper_rig, controller_config(paper_rig, REFERENCE), steps=[Step("impulse", 0, P, 0.05)],
                 duration_s=0.55, quantise=False, record=False)
    peak = max(lp[("impulse", 0, 1)]["peak_displacement_m_per_unit"].values()) * P
    assert r.max_displacement_m[0] == pytest.approx(peak, rel=0.02)
    assert r.max_speed_rad_s[0] == pytest.approx(lp[("impulse", 0, 1)]["peak_speed_rad_s_per_unit"] * P, rel=0.1)


@pytest.mark.parametrize("tau_r", [0.0, 0.02])
def test_linear_reference_response_matches_an_unquantised_small_step(paper_rig, tau_r):
    """The predictor's reference path (through the prefilter when there is one): peaks of a small step."""
    from dataclasses import replace as dc_replace
    rig = paper_rig.replace(controller=dc_replace(paper_rig.controller, reference_filter_s=tau_r))
    P = 1e-7
    lp = linear_peaks(rig, REFERENCE, kinds=("reference",), duration_s=0.5)[("reference", 1, 1)]
    r = simulate(rig, controller_config(rig, REFERENCE), steps=[Step("reference", 1, P, 0.05)],
                 duration_s=0.55, quantise=False, record=False, engine="numpy")
    assert r.max_displacement_m[0] == pytest.approx(max(lp["peak_displacement_m_per_unit"].values()) * P, rel=0.02)
    assert r.max_speed_rad_s[0] == pytest.approx(lp["peak_speed_rad_s_per_unit"] * P, rel=0.1)
    if tau_r:       # the prefilter takes the kick out: the peak speed is a fraction of the unfiltered one
        plain = linear_peaks(paper_rig, REFERENCE, kinds=("reference",), duration_s=0.5)[("reference", 1, 1)]
        assert lp["peak_speed_rad_s_per_unit"] < 0.5 * plain["peak_speed_rad_s_per_unit"]


@pytest.mark.slow
def test_predictor_against_the_simulated_envelope_on_committed_designs(paper_rig, capsys):
    """How well the linear prediction predicts the simulated envelope (all committed designs, one run).

    Reported, not bounded tightly: the prediction is the first room used up (mostly the speed limit),
    which the nonlinear loop can exceed and survive, or fail before (the quantisation limit cycle).
    """
    from tuner.model.gainsfile import load_gains
    files = sorted((ROOT / "results" / "sun2018" / "gains").glob("*.yaml"))
    designs = [load_gains(f, paper_rig) for f in files]
    stable = [i for i, g in enumerate(designs) if tuner.analyse(linearise(operating_point(paper_rig)), g,
                                                                "full").stable]
    env = survival_envelope(paper_rig, [designs[i] for i in stable], kinds=("sensor", "reference", "force", "impulse"))
    with np.errstate(divide="ignore", invalid="ignore"):      # a limit of 0: failed at the smallest magnitude tried
        ratio = env.predicted / env.max_magnitude
    ok = np.isfinite(ratio) & (env.max_magnitude > 0)
    with capsys.disabled():
        print(f"\npredicted/simulated over {ok.sum()} entries of {len(stable)} designs: "
              f"{np.min(ratio[ok]):.3g} … {np.max(ratio[ok]):.3g} (median {np.median(ratio[ok]):.3g})")
        for k in ("sensor", "reference", "force", "impulse"):
            cols = [c for c, case in enumerate(env.cases) if case[0] == k]
            rk = ratio[:, cols][ok[:, cols]]
            print(f"  {k}: {np.min(rk):.3g} … {np.max(rk):.3g}")
    assert ok.any() and np.all(ratio[ok] > 0)


# ---------------------------------------------------------------- the file's disturbance spec
def _spec_rig(tmp_path, disturbances, jitter=None):
    data = read_yaml(PROBLEMS / "sun2018-decay.yaml")
    data["tuning"]["disturbances"] = disturbances
    if jitter is not None:
        data["tuning"]["max_rest_jitter_m"] = jitter
    import yaml
    p = tmp_path / "spec.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_disturbance_spec_drives_validate_design(tmp_path):
    ok = tuner.load_rig(_spec_rig(tmp_path, [{"kind": "sensor", "ball": "each", "magnitude_m": 3e-6}]))
    v = validate_design(ok, REFERENCE)
    from tuner.sim.survival import PHASES
    # 2 balls × 2 signs, each at every quantisation phase, and the rest runs counted as one
    assert v["passed"] and v["phases"] == PHASES and v["runs"] == 4 * PHASES + 1 and v["spec"][0]["ball"] == "each"
    bad = tuner.load_rig(_spec_rig(tmp_path, [{"kind": "sensor", "ball": "right", "magnitude_m": 9e-6}]))
    v = validate_design(bad, REFERENCE)
    assert not v["passed"] and any("on right" in f for f in v["failures"])
    tight = tuner.load_rig(_spec_rig(tmp_path, [{"kind": "force", "ball": "left", "magnitude_n": 1e-4}], jitter=1e-6))
    v = validate_design(tight, REFERENCE)
    assert not v["passed"] and any("rest jitter" in f for f in v["failures"])


def test_without_spec_validate_design_is_unchanged(paper_rig):
    assert "spec" not in validate_design(paper_rig, REFERENCE)


@pytest.mark.parametrize("entry,key", [
    ({"kind": "bump", "ball": "each", "magnitude_m": 1e-6}, "tuning.disturbances[0].kind"),
    ({"kind": "sensor", "ball": "middle", "magnitude_m": 1e-6}, "tuning.disturbances[0].ball"),
    ({"kind": "sensor", "ball": "each", "magnitude_n": 1e-6}, "tuning.disturbances[0].magnitude_m"),
    ({"kind": "force", "ball": "each", "magnitude_n": 0.0}, "tuning.disturbances[0].magnitude_n"),
    ({"kind": "impulse", "ball": "each", "magnitude_n_s": float("nan")}, "tuning.disturbances[0].magnitude_n_s"),
    ({"kind": "sensor", "ball": "each", "magnitude_m": 1e-6, "sign": "+"}, "tuning.disturbances[0].sign"),
])
def test_bad_disturbance_spec_exits_2(tmp_path, capsys, entry, key):
    p = _spec_rig(tmp_path, [entry])
    assert main(["model", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert key in err and len(err.splitlines()) == 1


# ---------------------------------------------------------------- CLI
def _without(tmp_path, section):
    import yaml
    data = read_yaml(PROBLEMS / "sun2018-decay.yaml")
    data.pop(section)
    if section == "controller":
        data["tuning"].pop("model")
    p = tmp_path / f"no-{section}.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("args,needle", [
    (["--kinds", "sensor,bump"], "kind must be one of"),
    (["--kinds", ""], "kinds must name"),
    (["--tolerance", "0"], "tolerance must be in [0.001, 1)"),
    (["--tolerance", "1"], "tolerance must be in [0.001, 1)"),
    (["--tolerance", "nan"], "tolerance must be in [0.001, 1)"),
    (["--tolerance", "1e-6"], "tolerance must be in [0.001, 1)"),   # unbounded rounds and memory below it
    (["--tolerance", "1e-300"], "tolerance must be in [0.001, 1)"),
    (["--duration", "-1"], "duration must be > 0"),
])
def test_survive_bad_options_exit_2(capsys, args, needle):
    assert main(["survive", str(PROBLEMS / "sun2018-decay.yaml"), GAINS_ARG, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("section", ["servo", "controller", "sensor"])
def test_survive_needs_servo_controller_sensor(tmp_path, capsys, section):
    assert main(["survive", str(_without(tmp_path, section)), GAINS_ARG]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{section} is required" in err and len(err.splitlines()) == 1
    with pytest.raises(SurvivalInputError):
        survival_envelope(tuner.load_rig(_without(tmp_path, section)), REFERENCE)


def test_api_rejects_bad_kind_and_tolerance(paper_rig):
    with pytest.raises(SurvivalInputError):
        survival_envelope(paper_rig, REFERENCE, kinds=("sensor", "wind"))
    with pytest.raises(SurvivalInputError):
        survival_envelope(paper_rig, REFERENCE, tolerance=1.5)
    assert tuner.survival_envelope is survival_envelope


@pytest.mark.slow
def test_survive_cli_runs_the_exported_controller(tmp_path, capsys):
    ctl = ROOT / "results" / "sun2018" / "controller.yaml"
    png = tmp_path / "env.png"
    assert main(["survive", str(PROBLEMS / "sun2018.yaml"), "--controller", str(ctl), "--kinds", "sensor",
                 "--tolerance", "0.2", "--plot", str(png), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["controller"]["source"].startswith("exported controller file")
    assert len(rep["envelope"]) == 4 and set(rep["worst"]) == {"sensor"}
    w = rep["worst"]["sensor"]
    assert w["max_magnitude"] == min(e["max_magnitude"] for e in rep["envelope"])
    for e in rep["envelope"]:
        assert {"kind", "ball", "sign", "max_magnitude", "unit", "failure_mode", "bound_by",
                "predicted_max_magnitude"} <= set(e)
    assert set(rep["rest"]["rest_jitter_m"]) == {"left", "right"} and "model" in rep
    assert png.stat().st_size > 0
    assert main(["survive", str(PROBLEMS / "sun2018.yaml"), "--controller", str(ctl), "--kinds", "sensor",
                 "--tolerance", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "µm" in out and "worst: sensor" in out


def test_export_records_the_spec_it_met(tmp_path):
    from tuner.export import build_export
    rig = tuner.load_rig(_spec_rig(tmp_path, [{"kind": "reference", "ball": "each", "magnitude_m": 2e-6}]))
    content = build_export(rig, REFERENCE, timestamp="t")
    sim = content["validation"]["simulation"]
    assert sim["passed"] and sim["spec"] == [{"kind": "reference", "ball": "each", "magnitude": 2e-6, "unit": "m"}]
    assert "tuning.disturbances" in sim["test"] and set(sim["rest"]["rest_jitter_m"]) == {"left", "right"}
    check = next(c for c in content["validation"]["checks"] if c["name"] == "nonlinear_simulation")
    assert check["passed"] and check["value"] == 1.0


def test_envelope_runs_the_filter_of_the_given_controller(paper_rig):
    """An exported controller with its own τ (tune --objective survive writes one) is enveloped with that τ,
    not the parameter file's: config alone gives the same envelope as the τ given explicitly."""
    import dataclasses
    g = REFERENCE
    short = paper_rig.replace(controller=dataclasses.replace(paper_rig.controller, derivative_filter_s=2e-3))
    kw = dict(kinds=("sensor",), tolerance=0.1, predict=False, balls=[1], signs=(1,), duration_s=0.6, max_rounds=3,
              check_below=0.9)
    by_config = survival_envelope(paper_rig, g, config=controller_config(short, g), **kw)
    explicit = survival_envelope(paper_rig, g, derivative_filter_s=2e-3, **kw)
    files = survival_envelope(paper_rig, g, **kw)
    assert by_config.max_magnitude.tolist() == explicit.max_magnitude.tolist()
    assert files.max_magnitude.tolist() != explicit.max_magnitude.tolist()     # τ matters for this case


def test_simulate_derivative_filter_option(capsys):
    args = ["simulate", str(PROBLEMS / "sun2018-decay.yaml"), GAINS_ARG, "--duration", "0.3",
            "--step", "sensor:right:4e-6", "--json"]
    assert main(args) == 0
    own = json.loads(capsys.readouterr().out)
    assert main(args + ["--derivative-filter", "0.002"]) == 0
    short = json.loads(capsys.readouterr().out)
    assert "--derivative-filter 0.002 s" in short["controller"]["source"]
    assert short["final_displacement_m"] != own["final_displacement_m"]
    # a simulation at that τ built by hand gives the same final displacement
    import dataclasses
    rig = tuner.load_rig(PROBLEMS / "sun2018-decay.yaml")
    rig2 = rig.replace(controller=dataclasses.replace(rig.controller, derivative_filter_s=0.002))
    r = simulate(rig2, controller_config(rig2, REFERENCE), steps=[Step("sensor", 1, 4e-6, 0.1)],
                 duration_s=0.3)
    assert short["final_displacement_m"]["right"] == pytest.approx(float(r.final_displacement_m[0, 1]), rel=1e-9)
    for bad, needle in ((["--derivative-filter", "-1"], "must be a finite number of seconds"),):
        assert main(args + bad) == 2
        assert needle in capsys.readouterr().err


def _phase_run(rig, value, phases):
    """One plain simulate() run per quantisation phase: the step plus p/P of a resolution on every ball from t = 0."""
    from tuner.sim.simulate import nominal_sample
    res = rig.sensor.resolution_m
    steps = [Step("sensor", 1, value, 0.1, trial=p) for p in range(phases)]
    steps += [Step("sensor", j, p / phases * res, 0.0, trial=p) for p in range(1, phases) for j in range(rig.n_balls)]
    return simulate(rig, controller_config(rig, REFERENCE), steps=steps, duration_s=1.0, record=False,
                    plant=nominal_sample(rig, phases))


def test_phases_every_phase_survives_below_the_limit_and_one_fails_at_it(paper_rig):
    """With phases = 3 the limit is survived at all 3 phases (checked by plain runs with the offsets written out
    here), and at the failing magnitude at least one phase fails (not levitated, or outside the rest band)."""
    from tuner.model.plant import equilibrium_gaps
    tol, P = 0.1, 3
    env = survival_envelope(paper_rig, REFERENCE, kinds=("sensor",), tolerance=tol, balls=[1], signs=(1,),
                            predict=False, phases=P)
    e = env.entries()[0]
    assert env.phases == P and e["converged"]
    jit = np.array([env.rest[0]["rest_jitter_m"][n] for n in paper_rig.ball_names])
    floor = max(0.05 * float(np.min(equilibrium_gaps(paper_rig))), 10 * paper_rig.sensor.resolution_m)
    band = np.maximum(3 * jit, floor)
    for value, survives in ((e["max_magnitude"], True), (e["failing_magnitude"], False)):
        r = _phase_run(paper_rig, value, P)
        ok = r.levitated & np.all(r.extras["final_span_per_ball_m"] <= band, axis=1)
        assert ok.all() if survives else not ok.all(), (value, r.failure)


def test_rest_band_is_the_files_bound_when_it_states_one(paper_rig, shipped_rig):
    from tuner.sim.batch import rest_band
    from tuner.sim.simulate import settle_band
    assert shipped_rig.tuning.max_rest_jitter_m == 1.5e-4
    jit = np.array([[1e-5, 9e-5], [2e-4, 3e-5]])
    assert np.array_equal(rest_band(shipped_rig, jit), np.full((2, 2), 1.5e-4))
    assert paper_rig.tuning.max_rest_jitter_m is None
    assert np.allclose(rest_band(paper_rig, jit), np.maximum(settle_band(paper_rig), 3 * jit))


@pytest.mark.parametrize("bad", ["0", "65", "2.5", "x"])
@pytest.mark.parametrize("option", ["--phases", "--substeps"])
def test_survive_bad_phases_or_substeps_exit_2(capsys, option, bad):
    try:
        code = main(["survive", str(PROBLEMS / "sun2018.yaml"), GAINS_ARG, option, bad, "--kinds", "sensor"])
    except SystemExit as ex:
        code = ex.code
    assert code == 2
    err = capsys.readouterr().err
    assert option[2:] in err and "Traceback" not in err and len(err.strip().splitlines()) <= 2


def test_the_envelope_runs_at_the_integration_step_it_is_given(paper_rig, monkeypatch):
    """substeps reaches every simulation of the envelope and of the acceptance check, and is recorded."""
    import tuner.sim.simulate as simmod
    seen = []
    real = simmod.simulate

    def spy(*a, **k):
        seen.append(k.get("substeps"))
        return real(*a, **k)
    monkeypatch.setattr(simmod, "simulate", spy)
    env = survival_envelope(paper_rig, REFERENCE, kinds=("sensor",), tolerance=0.1, balls=[1], signs=(1,),
                            predict=False, phases=1, substeps=4)
    assert env.substeps == 4 and seen and set(seen) == {4}
    seen.clear()
    from tuner.sim.survival import check_disturbance_spec
    check_disturbance_spec(paper_rig, REFERENCE, phases=1, substeps=3)
    assert seen == [3]
    with pytest.raises(SurvivalInputError):
        survival_envelope(paper_rig, REFERENCE, kinds=("sensor",), substeps=0)


def test_a_design_that_fails_at_rest_is_not_bisected(capsys):
    """No number means nothing: a design whose rest runs (no disturbance) already fail gets a status, every magnitude
    0 and the mode 'fails at rest', in one round, instead of a limit bisected down to ~1e-36 m; the shipped design
    is bracketed as before."""
    from pathlib import Path

    from tuner.cli import main

    params = str(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    g = "-1626.407191770122,-18.96537387153522,2153.5605324321427,21.98518810791598"     # damping-decay20
    assert main(["survive", params, "--gains", g, "--kinds", "sensor", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["status"] == "fails_at_rest" and rep["rounds"] == 1
    assert all(e["max_magnitude"] == 0 and e["failing_magnitude"] == 0 and e["fails_at_rest"] for e in rep["envelope"])
    shipped = str(Path(__file__).resolve().parents[1] / "results" / "sun2018" / "controller.yaml")
    assert main(["survive", params, "--controller", shipped, "--kinds", "sensor", "--tolerance", "0.2", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["status"] == "bracketed" and all(e["max_magnitude"] > 1e-6 for e in rep["envelope"])


# ---------------------------------------------------------------- rigs as built: the envelope over a plant set
MAIN = [-3407.312114, -32.18385829, 4196.810648, 35.663006]
MAIN_TAU = 0.003711167176


def test_the_envelope_over_plants_is_the_worst_plant_and_its_nominal_entry_is_the_plain_envelope(shipped_rig):
    """Over the nominal rig and 3 box draws: the nominal plant's limits are bit for bit the plain envelope's; each
    case's limit is the smallest over the plants, naming it; a plant on which every limit is 0 loses a ball at
    rest, which a direct simulation of that plant with no disturbance confirms (independent of the batch)."""
    from tuner.sim.batch import plant_set
    from tuner.sim.simulate import controller_config, simulate

    rig = shipped_rig.with_derivative_filter(MAIN_TAU)
    g = Gains.from_vector(MAIN)
    ps = plant_set(rig, draws=3, seed=1)
    env = survival_envelope(rig, g, kinds=("sensor",), tolerance=0.1, predict=False, plants=ps)
    plain = survival_envelope(rig, g, kinds=("sensor",), tolerance=0.1, predict=False)
    per = env.per_plant_max_magnitude[0]                        # (plants, cases)
    assert np.array_equal(per[0], plain.max_magnitude[0])
    assert np.array_equal(env.max_magnitude[0], per.min(axis=0))
    assert [e["worst_plant"] for e in env.entries(0)] == [ps.labels[i] for i in per.argmin(axis=0)]
    dead = np.flatnonzero(np.all(per == 0, axis=1))
    assert dead.size and env.fails_at_rest[0]
    for p in dead:
        one = ps.take([p] * 8)
        from tuner.sim.simulate import Step
        steps = [Step("sensor", 0, k / 8 * rig.sensor.resolution_m, 0.0, trial=k) for k in range(1, 8)]
        r = simulate(rig, controller_config(rig, g), steps=steps, duration_s=1.0, plant=one.sample, record=False)
        band = rig.tuning.max_rest_jitter_m
        at_rest = r.levitated & np.all(r.extras["final_span_per_ball_m"] <= band, axis=1)
        assert not at_rest.all(), p


@pytest.mark.parametrize("args, fragment", [(["--rigs", "-1"], "--rigs"), (["--rigs", "10001"], "--rigs"),
                                            (["--rigs", "2", "--seed", "-3"], "--seed")])
def test_survive_bad_plant_set_exit_2(capsys, args, fragment):
    from pathlib import Path

    from tuner.cli import main

    params = str(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    assert main(["survive", params, "--gains", ",".join(map(str, MAIN)), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err


def test_the_envelope_reports_each_round_to_its_progress_callback():
    """survival_envelope(progress=...) is called once a round, before its batch, with the round, the largest number
    of rounds and the cases still open (`tuner survive` shows it as its progress line)."""
    import tuner
    from tuner.sim.survival import survival_envelope

    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    seen = []
    env = survival_envelope(rig, tuner.Gains.from_vector([-3407.312114, -32.18385829, 4196.810648, 35.663006]),
                            ["sensor"], 0.1, balls=[0], signs=[1], duration_s=0.5, step_time_s=0.1, predict=False,
                            phases=1, progress=lambda r, n, k: seen.append((r, n, k)))
    assert [r for r, _, _ in seen] == list(range(1, len(seen) + 1)) and all(n == 16 and k >= 1 for _, n, k in seen)
    assert len(seen) == env.rounds
