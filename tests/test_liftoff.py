"""The lift-off start (tuner.sim.simulate.Start): every ball at rest on its mechanical stop, the controller engaged at
t = 0. The stop is an inelastic floor, in the numpy loop and the compiled kernel alike; a ball still or again on its
stop at the end has failed."""
from __future__ import annotations

import math

import numpy as np
import pytest

import tuner
from conftest import PROBLEMS
from tuner.model.closed_loop import Gains
from tuner.model.gainsfile import load_design
from tuner.rigside.controller import RigController
from tuner.sim.simulate import ON_STOP, Start, Step, controller_config, sample_uncertainty, simulate

ROOT = PROBLEMS.parent
ZERO = Gains(kp=(0.0, 0.0), kd=(0.0, 0.0))


@pytest.fixture(scope="module")
def rig():
    return tuner.load_rig(PROBLEMS / "sun2018.yaml")


def test_a_ball_whose_lift_is_below_its_weight_lies_on_its_stop_exactly(rig):
    """No command (zero gains: the magnet stays at θ0) and stops below the setpoints (larger gaps): the lift is
    below the weight, so each ball lies on its stop for the whole run, z = z_stop and ż = 0 to the bit, and the
    run has failed, "on its stop"."""
    cfg = controller_config(rig, ZERO)
    gaps = np.array([3.0e-3, 2.6e-3])
    r = simulate(rig, cfg, duration_s=0.05, start=Start(gaps), engine="numpy")
    z_stop = np.array(cfg.setpoint_gaps_m) - gaps
    assert np.all(r.z == z_stop) and np.all(r.theta == cfg.theta0_rad)
    assert not r.levitated[0] and r.failure[0] == f"{ON_STOP}: left" and r.failure_time_s[0] == pytest.approx(0.05)


def test_a_ball_kicked_off_its_stop_flies_and_lands_inelastically(rig):
    """The left ball on its stop at 3 mm gets an upward impulse: it rises and falls back under the net force
    m g − F(stop) (nearly constant over the 0.1 µm it flies), lands at the flight time 2 v0 / a of a throw, within
    a sample, never goes below the stop, and lies still on it after."""
    cfg = controller_config(rig, ZERO)
    gaps = np.array([3.0e-3, 2.6e-3])
    b = rig.balls[0]
    J = 1e-4                                          # N·s
    t0 = 0.01
    r = simulate(rig, cfg, duration_s=0.08, start=Start(gaps), steps=[Step("impulse", 0, J, t0)], engine="numpy")
    z_stop = cfg.setpoint_gaps_m[0] - gaps[0]
    z = r.z[:, 0]
    lift = b.force_constant_N_m2 * math.sin(cfg.theta0_rad) ** 2 / (b.gap_compensation_m + gaps[0]) ** 2
    a = rig.gravity_m_s2 - lift / b.mass_kg
    v0 = J / b.mass_kg
    flight = 2 * v0 / a
    up = np.flatnonzero(z > z_stop)
    assert z.min() == z_stop and up.size > 0
    T = cfg.sample_time_s
    landed = r.t[up[-1]] + T                      # the first sample end back on the stop
    assert abs(landed - (t0 + flight)) <= 2 * T
    peak = z.max() - z_stop
    assert peak == pytest.approx(v0 ** 2 / (2 * a), rel=0.02)
    assert np.all(z[up[-1] + 1:] == z_stop)


@pytest.mark.parametrize("gaps", [(3.0e-3, 3.0e-3), (2.35e-3, 1.95e-3), (2.0e-3, 1.7e-3)],
                         ids=["far-below", "near", "above"])
def test_the_engines_agree_from_the_stops(rig, gaps):
    """From the stops the compiled kernel is the numpy loop: 6 rigs of the box with their own gains, at and off
    the shipped design (tripped, struck, resting on the stop, levitated), every verdict, time and statistic."""
    from test_simkernel import assert_same
    design = load_design(ROOT / "results/sun2018/gains/full-default.yaml", rig)
    rig_d = design.apply(rig)
    cfg = controller_config(rig_d, design.gains)
    M = 6
    plant = sample_uncertainty(rig_d, M, 7)
    scale = np.linspace(0.0, 1.2, M)[:, None]
    kp, kd = np.array(design.gains.kp) * scale, np.array(design.gains.kd) * scale
    out = []
    for engine in ("numpy", "numba"):
        ctl = RigController(cfg, trials=M, kp=kp, kd=kd)
        out.append((simulate(rig_d, cfg, duration_s=0.12, plant=plant, controller=ctl, engine=engine,
                             start=Start(np.array(gaps), math.radians(45.0))), ctl))
    (a, ca), (b, cb) = out
    assert_same(a, b, ca, cb)
    np.testing.assert_array_equal(a.z, b.z)
    assert len({(f or "levitated").split(":")[0] for f in a.failure}) >= 2     # more than one outcome


def test_the_shipped_design_does_not_lift_off_from_the_stops(rig):
    """What a user learns from `simulate --lift-off`: the shipped PD, engaged with the balls on stops 0.75 mm and
    1.2 mm below their setpoints, saturates its command and trips within 5 ms; from stops 0.1 mm below it lifts
    the balls and strikes the yoke (results/rig-as-built/start-from-stops.md)."""
    import contextlib
    import io
    import json

    from tuner.cli import main
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["simulate", str(PROBLEMS / "sun2018.yaml"), "--controller",
                     str(ROOT / "results/sun2018/controller.yaml"), "--lift-off", "--stop-gaps", "3e-3,3e-3",
                     "--duration", "0.2", "--json"]) == 0
    rep = json.loads(buf.getvalue())
    assert rep["levitated"] is False and rep["failure"].startswith("tripped: angle command saturated")
    assert rep["start"]["from"] == "stops" and rep["start"]["stop_gaps_m"] == {"left": 3e-3, "right": 3e-3}


@pytest.mark.parametrize("argv, fragment", [
    (["--lift-off"], "needs each ball's stop"),
    (["--stop-gaps", "3e-3,3e-3"], "goes with --lift-off"),
    (["--lift-off", "--stop-gaps", "3e-3"], "must be 2 finite decimal numbers"),
    (["--lift-off", "--stop-gaps", "3e-3,-1e-3"], "must be finite gaps > 0 m"),
    (["--lift-off", "--stop-gaps", "3e-3,3e-3", "--start-angle", "120"], "within the servo's angle limits"),
])
def test_a_bad_lift_off_is_one_line(capsys, argv, fragment):
    from tuner.cli import main
    assert main(["simulate", str(PROBLEMS / "sun2018.yaml"), "--gains", "-3519,-35.8,4324,39.6", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err


def test_the_committed_start_from_stops_results_hold():
    """results/rig-as-built/start-from-stops.md is the rendering of its JSON, and the main job's twelve runs and its
    two Monte Carlo runs over the box recomputed give the committed verdicts, failure modes, times and counts (the
    kernel's arithmetic has no BLAS and no fused operations: the same on any machine)."""
    import importlib.util
    import json
    spec = importlib.util.spec_from_file_location("start_from_stops", ROOT / "scripts/start_from_stops.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    data = json.loads((ROOT / "results/rig-as-built/start-from-stops.json").read_text())
    assert (ROOT / "results/rig-as-built/start-from-stops.md").read_text() == mod.render(data)
    name, params, controller = mod.CONTROLLERS[0]
    again, _ = mod.runs(name, params, controller)
    committed = [r for r in data["runs"] if r["controller"] == name]
    assert len(again) == len(committed) == len(mod.OFFSETS_M) * len(mod.START_ANGLES_DEG)
    for a, c in zip(again, committed):
        assert (a["offset_m"], a["start_angle_deg"], a["levitated"], a["failure"]) == \
            (c["offset_m"], c["start_angle_deg"], c["levitated"], c["failure"])
        assert (a["failure_time_s"] is None) == (c["failure_time_s"] is None)
        if a["failure_time_s"] is not None:
            assert a["failure_time_s"] == pytest.approx(c["failure_time_s"], abs=1e-9)
    box = mod.box_runs(name, params, controller)           # 2 × 200 rigs of its box, from the stops
    assert box == [b for b in data["box"] if b["controller"] == name]
