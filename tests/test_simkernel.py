"""The compiled simulation (tuner.sim.simkernel, engine="numba") against the numpy loop (engine="numpy").

The numpy loop is the reference: every scenario runs through both engines, and the trajectories
must agree to 1e-9 m (the target of benchmarks/bench_simulate.py), the verdicts (levitated, failure mode and
time) exactly, and the statistics and the controller's final state to rounding. The scenarios are random (hypothesis
seeds): every disturbance kind, per-trial gains and filters, saturated servo speed, torque and
angle, quantisation, computation delay, derivative on the error or the measurement, and each
failure mode, which the targeted tests below force one by one.
"""
from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tuner
from conftest import PROBLEMS
from tuner.model.closed_loop import Gains
from tuner.rigside.controller import RigController
from tuner.sim.simulate import Step, controller_config, nominal_sample, sample_uncertainty, simulate

numba = pytest.importorskip("numba")

DESIGN = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])
FIELDS = ("max_angle_excursion_rad", "max_speed_rad_s", "saturation_time_s", "max_displacement_m",
          "final_speed_m_s", "final_span_m", "final_displacement_m")
EXTRAS = ("first_speed_limit_s", "first_angle_limit_s", "first_command_limit_s", "final_span_per_ball_m",
          "command_rms_at_end_rad", "command_span_at_end_rad")


def both(rig, cfg, *, kp=None, kd=None, tau=None, trials=1, **kw):
    """(numpy result, numba result, numpy controller, numba controller) of one scenario."""
    out = []
    for engine in ("numpy", "numba"):
        ctl = RigController(cfg, trials=trials, kp=kp, kd=kd, derivative_filter_s=tau)
        out.append((simulate(rig, cfg, controller=ctl, engine=engine, **kw), ctl))
    (a, ca), (b, cb) = out
    return a, b, ca, cb


def assert_same(a, b, ca=None, cb=None):
    if a.z is not None:
        np.testing.assert_allclose(b.z, a.z, rtol=0, atol=1e-9)              # the agreement target, 1e-9 m
        np.testing.assert_allclose(b.theta_ref, a.theta_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(b.t, a.t)
    assert b.failure == a.failure
    np.testing.assert_array_equal(b.failure_time_s, a.failure_time_s)        # NaN where levitated, both
    np.testing.assert_array_equal(b.levitated, a.levitated)
    for f in FIELDS:
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=1e-9, atol=1e-12, err_msg=f)
    for f in EXTRAS:
        np.testing.assert_allclose(b.extras[f], a.extras[f], rtol=1e-9, atol=1e-12, err_msg=f)
    assert b.extras["sensor"] == a.extras["sensor"]
    assert set(b.extras) == set(a.extras) and set(vars(b)) == set(vars(a))
    if ca is not None:                     # the controller was advanced as if stepped sample by sample
        assert list(cb.tripped) == list(ca.tripped) and cb.trip_reason == ca.trip_reason
        np.testing.assert_allclose(cb._z_prev, ca._z_prev, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cb._v, ca._v, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(cb._r_f, ca._r_f, rtol=1e-9, atol=1e-15)
        np.testing.assert_array_equal(cb._pending, ca._pending)
        np.testing.assert_array_equal(cb._saturated, ca._saturated)
        assert cb._first == ca._first


RANGES = {"reference": (1e-7, 3e-4), "sensor": (1e-7, 3e-4), "force": (1e-4, 3.0), "impulse": (1e-6, 3e-3)}


def scenario(seed: int, rig_file: str = "sun2018-decay.yaml"):
    """A random closed loop, its trials and its disturbances (deterministic in ``seed``)."""
    rng = np.random.default_rng(seed)
    rig = tuner.load_rig(PROBLEMS / rig_file)
    N = rig.n_balls
    th0 = rig.magnet.theta0_rad
    sv = rig.servo
    lims = None if rng.random() < 0.5 else (th0 - rng.uniform(0.02, 0.3), th0 + rng.uniform(0.02, 0.3))
    sv = replace(sv, derivative_on=str(rng.choice(["error", "measurement"])),
                 max_speed_rad_s=None if rng.random() < 0.25 else float(rng.uniform(3.0, 30.0)),
                 max_torque_N_m=None if rng.random() < 0.5 else float(rng.uniform(0.05, 2.0)),
                 angle_limits_rad=lims)
    sensor = replace(rig.sensor, resolution_m=float(rng.uniform(0.5e-6, 4e-6)))
    ctl = replace(rig.controller, computation_delay_samples=int(rng.integers(0, 2)))
    rig = rig.replace(servo=sv, sensor=sensor, controller=ctl,
                      uncertainty=replace(rig.uncertainty, mass_rel=0.01, force_constant_rel=0.01,
                                          gap_compensation_rel=0.01, theta0_rel=0.002))
    base = np.array(DESIGN.kp if N == 2 else (-3000.0, 4000.0, -800.0)[:N]), \
        np.array(DESIGN.kd if N == 2 else (-30.0, 40.0, -8.0)[:N])
    cfg = controller_config(rig, Gains(kp=tuple(base[0]), kd=tuple(base[1])))
    trip_n = [None, 50, int(rng.integers(3, 60))][int(rng.integers(0, 3))]
    window = None if rng.random() < 0.6 else (float(rng.uniform(0, 2e-3)), float(rng.uniform(2.5e-3, 3.5e-3)))
    cfg = replace(cfg, trip_saturated_samples=trip_n, trip_gap_window_m=window)
    M = int(rng.integers(3, 24))
    kp = base[0] * (1 + 0.25 * rng.standard_normal((M, N)))
    kd = base[1] * (1 + 0.25 * rng.standard_normal((M, N)))
    tau = rng.uniform(2e-4, 8e-3, M)
    duration = float(rng.uniform(0.03, 0.12))
    steps = []
    for _ in range(int(rng.integers(1, 8))):
        kind = str(rng.choice(list(RANGES)))
        lo, hi = RANGES[kind]
        value = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) * (1 if rng.random() < 0.5 else -1)
        trial = None if rng.random() < 0.4 else int(rng.integers(0, M))
        steps.append(Step(kind, int(rng.integers(0, N)), value, float(rng.uniform(0, 0.7 * duration)), trial))
    quantise, substeps = bool(rng.random() < 0.8), int(rng.integers(1, 4))
    # drawn last, so that the draws above (and the verdicts the fixed seeds reach) stay as they were
    cfg = replace(cfg, reference_filter_s=0.0 if rng.random() < 0.5 else float(rng.uniform(1e-3, 3e-2)))
    return dict(rig=rig, cfg=cfg, kp=kp, kd=kd, tau=tau, trials=M, steps=steps, duration_s=duration,
                plant=sample_uncertainty(rig, M, seed=seed), quantise=quantise, substeps=substeps)


def run_scenario(sc):
    return both(sc["rig"], sc["cfg"], kp=sc["kp"], kd=sc["kd"], tau=sc["tau"], trials=sc["trials"],
                steps=sc["steps"], duration_s=sc["duration_s"], plant=sc["plant"], quantise=sc["quantise"],
                substeps=sc["substeps"])


@settings(max_examples=14)
@given(st.integers(0, 2 ** 31 - 1))
def test_random_scenarios_agree(seed):
    a, b, ca, cb = run_scenario(scenario(seed))
    assert_same(a, b, ca, cb)


@settings(max_examples=3)
@given(st.integers(0, 2 ** 31 - 1))
def test_random_three_ball_scenarios_agree(seed):
    a, b, ca, cb = run_scenario(scenario(seed, "three-balls.yaml"))
    assert_same(a, b, ca, cb)


def test_the_random_scenarios_reach_every_failure_and_limit():
    """The scenario generator is not tame: over a fixed set of seeds it hits every verdict and limit."""
    modes, limits = set(), set()
    for seed in range(12):
        sc = scenario(seed)
        r = simulate(sc["rig"], sc["cfg"], controller=RigController(sc["cfg"], sc["trials"], kp=sc["kp"],
                                                                     kd=sc["kd"], derivative_filter_s=sc["tau"]),
                     steps=sc["steps"], duration_s=sc["duration_s"], plant=sc["plant"], record=False,
                     engine="numba")
        modes |= {f.split(":")[0] if f else "levitated" for f in r.failure}
        limits |= {name for name in ("first_speed_limit_s", "first_angle_limit_s", "first_command_limit_s")
                   if np.any(np.isfinite(r.extras[name]))}
    assert {"levitated", "struck yoke", "lost", "tripped"} <= modes
    assert limits == {"first_speed_limit_s", "first_angle_limit_s", "first_command_limit_s"}


@pytest.mark.parametrize("case", ["struck", "lost", "tripped-saturated", "tripped-window", "diverged", "torque"])
def test_each_failure_mode_agrees(paper_rig, case):
    rig, cfg = paper_rig, controller_config(paper_rig, DESIGN)
    M = 4
    steps = [Step("sensor", 0, 0.5e-6 * k, 0.0, trial=k) for k in range(1, M)]     # four phases of the quantiser
    if case == "struck":
        cfg = replace(cfg, trip_saturated_samples=None)
        steps += [Step("force", 1, 2.0, 0.01, trial=1), Step("force", 0, 3.0, 0.02, trial=2)]
        expect = "struck yoke"
    elif case == "lost":
        steps += [Step("sensor", 0, 4e-3, 0.01, trial=1), Step("reference", 1, -2e-4, 0.0, trial=2)]
        expect = "lost"
    elif case == "tripped-saturated":
        steps += [Step("force", 1, 2.0, 0.01, trial=1)]
        expect = "tripped: angle command saturated"
    elif case == "tripped-window":
        cfg = replace(cfg, trip_gap_window_m=(float(cfg.setpoint_gaps_m[0]) - 2e-5, 3.5e-3))
        steps += [Step("reference", 0, 1e-4, 0.01, trial=1)]
        expect = "tripped: a measured gap left the trip window"
    elif case == "diverged":
        steps += [Step("impulse", 0, 1e308, 0.01, trial=1)]
        expect = "diverged"
    else:                                  # a weak servo: torque and speed limits, still levitating
        rig = rig.replace(servo=replace(rig.servo, max_torque_N_m=0.05, max_speed_rad_s=3.0))
        steps += [Step("reference", 0, 2e-5, 0.01)]
        expect = None
    a, b, ca, cb = both(rig, cfg, trials=M, steps=steps, duration_s=0.15, plant=nominal_sample(rig, M))
    assert_same(a, b, ca, cb)
    if expect:
        assert any(f and f.startswith(expect) for f in a.failure), a.failure
    else:
        assert np.all(np.isfinite(a.extras["first_speed_limit_s"][:1]))


def test_plant_uncertainty_shared_gains_and_record(paper_rig):
    """The configuration's own gains (no per-trial arrays), θ0 offsets, a recorded trial 0 that fails."""
    rig = paper_rig.replace(uncertainty=replace(paper_rig.uncertainty, force_constant_rel=0.01))
    cfg = controller_config(rig, DESIGN)
    P = sample_uncertainty(rig, 30, seed=3)
    steps = [Step("reference", 0, 6e-6, 0.02), Step("force", 1, 2.0, 0.04, trial=0)]
    a, b, ca, cb = both(rig, cfg, trials=30, steps=steps, duration_s=0.1, plant=P)
    assert not a.levitated[0] and a.z is not None
    assert_same(a, b, ca, cb)


def test_progress_is_reported_at_the_same_samples(paper_rig):
    cfg = controller_config(paper_rig, DESIGN)
    seen = {}
    for engine in ("numpy", "numba"):
        calls = []
        simulate(paper_rig, cfg, duration_s=0.0123, engine=engine, progress=calls.append)
        seen[engine] = calls
    assert seen["numba"] == seen["numpy"] and seen["numpy"][-1] == 1.0 and len(seen["numpy"]) > 50


def test_steps_at_and_between_samples(paper_rig):
    """A step is applied at the first sample at or after its time (1e-12 s slack), in time order."""
    cfg = controller_config(paper_rig, DESIGN)
    T = cfg.sample_time_s
    steps = [Step("reference", 0, 1e-6, 3 * T), Step("reference", 0, 1e-6, 3 * T - 5e-13),
             Step("sensor", 1, 1e-6, 7.5 * T), Step("force", 0, 1e-3, 0.0), Step("impulse", 1, 1e-6, -1.0),
             Step("reference", 1, 1e-6, 10.0), Step("sensor", 0, 1e-6, float("nan")), Step("force", 1, 1e-3, 2 * T)]
    a, b, ca, cb = both(paper_rig, cfg, trials=1, steps=steps, duration_s=0.01)
    assert_same(a, b, ca, cb)


def test_engine_choice(paper_rig):
    cfg = controller_config(paper_rig, DESIGN)

    class Custom(RigController):
        pass
    from tuner.errors import TunerInputError
    with pytest.raises(TunerInputError, match="engine"):
        simulate(paper_rig, cfg, duration_s=0.001, engine="fortran")
    with pytest.raises(TunerInputError, match="not a RigController"):
        simulate(paper_rig, cfg, duration_s=0.001, engine="numba", controller=Custom(cfg))
    r = simulate(paper_rig, cfg, duration_s=0.001, controller=Custom(cfg))          # auto: numpy
    assert r.levitated[0]


def test_rig_controller_runs_the_shared_law(monkeypatch):
    """One implementation: RigController.step calls tuner.rigside.controllaw.pd_law (in Python for a few trials,
    compiled for many), the function the kernel compiles."""
    from tuner.rigside import controllaw
    from tuner.sim import simkernel
    assert simkernel._law.py_func is controllaw.pd_law
    assert simkernel._law is controllaw.compiled_law()
    calls = []

    def spy(*args):
        calls.append(args)
        return controllaw.compiled_law().py_func(*args)
    monkeypatch.setattr(controllaw, "pd_law", spy)
    cfg = controller_config(tuner.load_rig(PROBLEMS / "sun2018-decay.yaml"), DESIGN)
    c = RigController(cfg, trials=3)
    c.step(np.full((3, 2), 5e-3))
    assert len(calls) == 1
    n = controllaw.COMPILED_FROM
    many, few = RigController(cfg, trials=n), RigController(cfg, trials=1)
    for y in 5e-3 + 1e-4 * np.random.default_rng(1).standard_normal((20, 2)):
        np.testing.assert_array_equal(many.step(np.tile(y, (n, 1))), np.repeat(few.step(y), n))
    assert len(calls) == 21                  # the one trial ran in Python, the many compiled


def test_without_numba_auto_runs_numpy(paper_rig, monkeypatch):
    cfg = controller_config(paper_rig, DESIGN)
    want = simulate(paper_rig, cfg, duration_s=0.005, steps=[Step("reference", 0, 2e-6, 0.001)], engine="numpy")
    monkeypatch.setitem(sys.modules, "tuner.sim.simkernel", None)        # import tuner.sim.simkernel now fails
    monkeypatch.delattr(tuner.sim, "simkernel", raising=False)
    got = simulate(paper_rig, cfg, duration_s=0.005, steps=[Step("reference", 0, 2e-6, 0.001)])
    assert_same(want, got)
    from tuner.errors import TunerInputError
    with pytest.raises(TunerInputError, match="numba is not available"):
        simulate(paper_rig, cfg, duration_s=0.005, engine="numba")


def test_no_cache_locator_compiles_in_memory(monkeypatch):
    """With no writable cache dir numba refuses cache=True at decoration; _jit then compiles without a cache."""
    from numba.core import caching

    from tuner.sim import simkernel

    def refuse(cls, py_func, py_file):
        return None
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl")
    for cls in impl._locator_classes:
        monkeypatch.setattr(cls, "from_function", classmethod(refuse))
    with pytest.raises(RuntimeError, match="no locator"):
        numba.njit(cache=True)(lambda x: x)
    f = simkernel._jit()(lambda x: x + 1.0)
    assert f(1.0) == 2.0 and f._cache.__class__.__name__ == "NullCache"


@pytest.mark.slow
@pytest.mark.parametrize("edited", ["rigside/controllaw.py", "sim/sine.py"])
def test_kernel_cache_goes_stale_when_the_law_changes(tmp_path, edited):
    """numba stamps a cache with the kernel's own file; editing controllaw.py or sine.py must make it stale too."""
    import shutil
    shutil.copytree(Path(tuner.__file__).parent, tmp_path / "tuner", ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)
    warm = ("import tuner; from tuner.sim.simulate import simulate, controller_config; "
            "from tuner.model.closed_loop import Gains; "
            f"rig = tuner.load_rig({str(PROBLEMS / 'sun2018-decay.yaml')!r}); "
            "simulate(rig, controller_config(rig, Gains(kp=(-3372.39, 4125.44), kd=(-36.9985, 40.191))), "
            "duration_s=2e-4, engine='numba')")
    ready = "from tuner.sim import simkernel; print(simkernel.kernel_ready())"

    def run(code):
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600,
                           cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()
    assert run(ready) == "False"
    run(warm)
    assert run(ready) == "True"                       # found in the copy's __pycache__
    law = tmp_path / "tuner" / edited
    law.write_text(law.read_text() + "\n# edited\n")
    assert run(ready) == "False"


@pytest.mark.slow      # ~14 s
def test_a_trial_does_not_depend_on_the_trials_beside_it(paper_rig):
    """The law has no BLAS call: a trial's run is the same alone or among others, on either engine.

    Before, ``e @ kp`` went to BLAS, which rounds a (1, N) product differently from an (M, N) one;
    the quantised limit cycle amplified that into a different final displacement (8.25e-5 m alone,
    8.38e-5 m among two trials, for this step on the committed design).
    """
    cfg = controller_config(paper_rig, Gains.from_vector([-3372.39, -36.9985, 4125.44, 40.191]))
    steps = [Step("reference", 0, 2e-6, 0.1)]
    runs = [simulate(paper_rig, cfg, steps=steps, duration_s=1.0, plant=nominal_sample(paper_rig, M), record=False,
                     engine=engine) for M, engine in ((1, "numpy"), (3, "numpy"), (1, "numba"), (5, "numba"))]
    for r in runs:
        np.testing.assert_array_equal(r.final_displacement_m, np.repeat(runs[0].final_displacement_m[:1],
                                                                         r.final_displacement_m.shape[0], axis=0))


def test_a_batch_of_many_trials_returns_often_with_the_same_numbers(paper_rig, monkeypatch):
    """The kernel returns after at most CHUNK_TRIAL_SAMPLES trial-samples (a SIGTERM waited 29 s for a 10 000-rig
    survive on a slow machine): chunked finely, a run gives the numbers of one chunk, bit for bit."""
    from tuner.sim import simkernel

    cfg = controller_config(paper_rig, DESIGN)
    P = sample_uncertainty(paper_rig, 12, seed=5)
    steps = [Step("sensor", 1, 8e-6, 0.01)]
    runs = []
    for per_call in (10 ** 9, 12 * 37):              # one chunk; 37-sample chunks
        monkeypatch.setattr(simkernel, "CHUNK_TRIAL_SAMPLES", per_call)
        ctl = RigController(cfg, trials=12)
        runs.append(simulate(paper_rig, cfg, controller=ctl, steps=steps, duration_s=0.05, plant=P, engine="numba"))
    a, b = runs
    np.testing.assert_array_equal(a.levitated, b.levitated)
    assert a.failure == b.failure
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
