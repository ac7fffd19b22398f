"""The package's simulator against the independent one (``scripts/independent/sim.py``, written from the physics
without reading ``tuner``), run on the same discretisation: the same RK4 step (2 a sample, ``tuner``'s default).

What they share is the model; what they do not share is code. At the same integration step they run the same
trajectory to rounding until the quantised loop's chaos amplifies the rounding (at the open-loop rate of the
balls, about 90 1/s), they give the same survival outcome trial by trial at the edge of a limit, and their
bisected limits agree within the 2 % tolerance (``results/sun2018/survival.md``, "Independent check").
"""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import tuner
from conftest import PROBLEMS, ROOT
from tuner.sim.batch import run_batch
from tuner.sim.simulate import Step, controller_config, simulate
from tuner.sim.survival import survival_envelope

# a survival-tuned design of problems/sun2018.yaml, rounded: fixed here rather than read from
# results/sun2018/controller.yaml so that the edge probed below does not move when the results are regenerated
GAINS = (-3594.08, -35.985, 4410.70, 39.857)
TAU_S = 3.606e-3
SUN = str(PROBLEMS / "sun2018.yaml")


@pytest.fixture(scope="module")
def ind():
    spec = importlib.util.spec_from_file_location("independent_sim", ROOT / "scripts" / "independent" / "sim.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def rig():
    return tuner.load_rig(SUN).with_derivative_filter(TAU_S)


def _ind_run(ind, kind, ball, mags, phases_m, substeps=2, record=False):
    irig = ind.Rig(SUN)
    n = len(mags)
    return ind.simulate(irig, np.repeat(np.array(GAINS[0::2])[:, None], n, 1),
                        np.repeat(np.array(GAINS[1::2])[:, None], n, 1), TAU_S, kind=[kind] * n,
                        ball=np.full(n, ball), mag=np.asarray(mags, float), phase=np.asarray(phases_m, float),
                        substeps=substeps, record=record)


def test_the_two_simulators_run_the_same_trajectory_to_rounding(rig, ind):
    """A 9 µm sensor offset on the right ball at 0.1 s: the balls' positions agree to 1e-12 m up to 0.2 s, and the
    difference then grows at about the open-loop rate sqrt(2g/gap) ≈ 90 1/s (the quantised loop is open between
    two changes of a reading), so it reaches a sensor resolution a few tenths of a second later."""
    g = tuner.Gains.from_vector(GAINS)
    r = simulate(rig, controller_config(rig, g), steps=[Step("sensor", 1, 9e-6, 0.1)], duration_s=1.0)
    o = _ind_run(ind, "sensor", 1, [9e-6], [0.0], record=True)
    t_ind, z_ind = o["trace"]["t"], o["trace"]["z"]           # z at the start of each sample
    # tuner's z[k] is the state at the end of sample k's interval (t[k] + T), the independent one's at its start
    T = rig.controller.sample_time_s
    n = min(len(r.t), len(t_ind) - 1)
    assert np.allclose(r.t[:n] + T, t_ind[1:n + 1], atol=1e-12, rtol=0)
    d = np.max(np.abs(r.z[:n] - z_ind[1:n + 1]), axis=1)
    t = r.t[:n] + T
    assert np.max(d[t <= 0.2]) < 1e-12
    # the growth between 0.12 s and 0.3 s, while the difference is still far below a resolution
    a, b = np.searchsorted(t, 0.12), np.searchsorted(t, 0.3)
    rate = np.log(d[b] / d[a]) / (t[b] - t[a])
    lin = tuner.linearise(tuner.operating_point(rig))
    open_loop = float(np.sqrt(np.max(lin.a)))
    assert 0.5 * open_loop < rate < 1.5 * open_loop, (rate, open_loop)


def _edge_grid(rig, kind, ball, sign, mags, P, substeps):
    """tuner: survived per (magnitude, phase) through the one disturbance batch every judgement uses."""
    g = tuner.Gains.from_vector(GAINS)
    runs = [(0, kind, ball, sign * m) for m in mags]
    b = run_batch(rig, controller_config(rig, g), np.array([g.kp]), np.array([g.kd]), np.array([TAU_S]), runs,
                  phases=P, duration_s=1.0, substeps=substeps)
    return b.survived[:, 0, :].ravel()             # (magnitude, phase) in order


def test_the_two_simulators_agree_trial_by_trial_at_the_edge(rig, ind):
    """At the edge of the sensor-offset limit of the right ball (10–12 µm, 8 phases, 72 trials), where about a
    fifth of the runs fail: the two simulators give the same outcome in at least 97 % of the trials at the same
    integration step (measured: all 496 trials but one of a finer grid)."""
    mags = np.linspace(10e-6, 12e-6, 9)
    P = 8
    ok_t = _edge_grid(rig, "sensor", 1, 1, mags, P, 2)
    irig = ind.Rig(SUN)
    ph = np.tile(np.arange(P) / P * irig.res, len(mags))
    o = _ind_run(ind, "sensor", 1, np.repeat(mags, P), ph)
    band = rig.tuning.max_rest_jitter_m                       # the file states its rest band: both use it
    ok_i = (o["fail"] == 0) & np.all(o["pp"] <= band, axis=0)
    assert 0.1 < np.mean(~ok_t) < 0.9, np.mean(~ok_t)         # the grid does sit on the edge
    assert np.mean(ok_t == ok_i) >= 0.97, (np.mean(ok_t == ok_i), np.mean(~ok_t), np.mean(~ok_i))


@pytest.mark.slow      # ~18 s (over the 10 s of a default test)
def test_tuner_survive_agrees_with_the_independent_bisection(rig, ind):
    """On the same discretisation, the sensor-offset envelope (4 phases, the CLI's default; 2 %) of tuner and the
    independent checker's own bisection agree within the tolerance in every case."""
    env = survival_envelope(rig, tuner.Gains.from_vector(GAINS), kinds=("sensor",), tolerance=0.02,
                            derivative_filter_s=TAU_S, phases=4, predict=False)
    ev = ind.Evaluator(ind.Rig(SUN), list(GAINS), TAU_S, substeps=2)
    ev.phases = 4
    ev.rest()
    ienv, _ = ind.envelope(ev, ["sensor"], tol=0.02)
    te = {(e["kind"], e["ball"], e["sign"]): e["max_magnitude"] for e in env.entries()}
    for e in ienv:
        tm = te[(e["kind"], e["ball"], e["sign"])]
        assert tm == pytest.approx(e["max_magnitude"], rel=0.02), (e, tm)
