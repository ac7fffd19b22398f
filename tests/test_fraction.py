"""The failing fraction and its mean limit (tuner.sim.fraction): the statistics against hand counts, the runs
against the envelope's own batch, the CLI option and its refusals, and (slow) the claim that the mean limit is
well-conditioned in the design where the envelope's edge is not."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import PROBLEMS
from tuner.cli import main
from tuner.model.closed_loop import Gains
from tuner.sim.batch import run_batch
from tuner.sim.fraction import FailingFraction, failing_fraction, fraction_grid
from tuner.sim.simulate import controller_config

# results/studies/paper-rig's base point: the decay design of problems/sun2018.yaml (ζ ≥ 0.3, S ≤ 50), τ 5 ms
BASE = np.array([-3368.2456699397694, -37.0605110391752, 4120.651727932442, 40.25465140098872])


def _hand(failed: np.ndarray, mags: np.ndarray):
    """Each run's first failing magnitude by a plain loop (the grid's end when it never fails)."""
    C, n, P, Q = failed.shape
    out = np.empty((C, P * Q))
    for c in range(C):
        for r in range(P * Q):
            p, q = divmod(r, Q)
            hits = [i for i in range(n) if failed[c, i, p, q]]
            out[c, r] = mags[c, hits[0]] if hits else mags[c, -1]
    return out


def test_statistics_against_a_hand_count():
    rng = np.random.default_rng(3)
    mags = np.sort(rng.uniform(1e-6, 2e-5, (3, 7)), axis=1)
    failed = rng.random((3, 7, 2, 5)) < 0.3
    failed[2] = False                                  # one case never fails: every run censored
    ff = FailingFraction(cases=[("sensor", 0, 1), ("reference", 1, -1), ("force", 0, 1)], ball_names=("a", "b"),
                         magnitudes=mags, failed=failed, phases=5, plants=("nominal", "draw 0 (seed 1)"))
    first = _hand(failed, mags)
    np.testing.assert_array_equal(ff.first_failure(), first)
    mean, se = ff.mean_limit()
    np.testing.assert_allclose(mean, first.mean(axis=1), rtol=1e-15)
    np.testing.assert_allclose(se, [np.std(f, ddof=1) / np.sqrt(10) for f in first], rtol=1e-12)
    e = ff.entries()
    assert ff.runs == 10 and e[2]["censored_runs"] == 10 and e[2]["onset"] is None and e[2]["unit"] == "N"
    for c in range(2):
        frac = failed[c].reshape(7, -1).mean(axis=1)
        assert e[c]["fraction"] == pytest.approx(frac.tolist(), abs=0)
        assert e[c]["onset"] == mags[c][np.flatnonzero(frac > 0)[0]]
        assert e[c]["censored_runs"] == int((~failed[c].reshape(7, -1).any(axis=0)).sum())
        assert e[c]["fail_at_lowest"] == int(failed[c, 0].sum())
    assert e[1]["ball"] == "b" and e[1]["sign"] == "-"


def test_grid_spans_the_envelope_geometrically():
    g = fraction_grid(np.array([4e-6, 0.0, 5e-6]), np.array([5e-6, 3e-6, np.inf]), 5)
    np.testing.assert_allclose(g[:, 0], [2e-6, 1.5e-6, 2.5e-6])
    np.testing.assert_allclose(g[:, -1], [1e-5, 6e-6, 1e-5])
    np.testing.assert_allclose(np.diff(np.log(g), axis=1), np.diff(np.log(g), axis=1)[:, :1] * np.ones((1, 4)))
    with pytest.raises(ValueError, match="no grid"):
        fraction_grid(np.array([0.0]), np.array([0.0]), 5)       # a design that fails at rest


def test_runs_are_the_envelopes_batch(paper_rig):
    """The same runs through run_batch directly: the same verdicts, run by run (one case, 3 magnitudes, 2
    phases)."""
    g = Gains.from_vector(BASE)
    cfg = controller_config(paper_rig, g)
    mags = np.array([[2e-6, 8e-6, 3e-5]])
    ff = failing_fraction(paper_rig, cfg, g.kp, g.kd, 0.005, [("sensor", 1, 1)], mags, phases=2)
    bt = run_batch(paper_rig, cfg, np.array([g.kp]), np.array([g.kd]), np.array([0.005]),
                   [(0, "sensor", 1, float(m)) for m in mags[0]], phases=2)
    np.testing.assert_array_equal(ff.failed[0, :, 0, :], ~bt.survived[:, 0, :])
    assert not ff.failed[0, 0].any() and ff.failed[0, 2].all()      # 2 µm survives; 30 µm brings the right ball down


def test_cli_reports_the_fraction(capsys, tmp_path):
    plot = tmp_path / "ff.png"
    assert main(["survive", str(PROBLEMS / "sun2018.yaml"), "--gains=" + ",".join(map(str, BASE)), "--kinds",
                 "sensor", "--tolerance", "0.2", "--phases", "1", "--fraction-phases", "2", "--fraction-points", "4",
                 "--plot", str(plot), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    ff = rep["failing_fraction"]
    assert ff["status"] == "measured" and ff["phases"] == 2 and ff["points"] == 4 and ff["runs_per_magnitude"] == 2
    assert [(e["ball"], e["sign"]) for e in ff["entries"]] == [(e["ball"], e["sign"]) for e in rep["envelope"]]
    for e, env in zip(ff["entries"], rep["envelope"]):
        assert e["magnitudes"][0] == pytest.approx(0.5 * env["max_magnitude"], rel=1e-12)
        assert e["magnitudes"][-1] == pytest.approx(2 * env["failing_magnitude"], rel=1e-12)
        assert e["magnitudes"][0] <= e["mean_limit"] <= e["magnitudes"][-1] and e["unit"] == "m"
    assert plot.stat().st_size > 0


@pytest.mark.parametrize("args, needle", [
    (["--fraction-points", "5"], "goes with --fraction-phases"),
    (["--fraction-phases", "65"], "--fraction-phases"),
    (["--fraction-phases", "4", "--fraction-points", "1"], "--fraction-points"),
    (["--fraction-phases", "64", "--fraction-points", "200", "--rigs", "100"], "more than 1000000"),
])
def test_cli_refuses_bad_fraction_options(capsys, args, needle):
    assert main(["survive", str(PROBLEMS / "sun2018.yaml"), "--gains=" + ",".join(map(str, BASE)), "--kinds",
                 "sensor", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_mean_limit_is_well_conditioned_where_the_envelope_is_not(paper_rig):
    """docs/survival.md, "A figure that does not move": the base point's design perturbed at 1e-12 relative (the
    rounding another BLAS kernel gives an NLP's design). The mean limit over 16 phases moves by less than 3 of its
    combined standard errors in every case (the 4-phase envelope of the same cases moved by up to 49 % there:
    results/sun2018/conditioning.md)."""
    rng = np.random.default_rng(1)
    designs = [BASE] + [BASE * (1 + 1e-12 * rng.standard_normal(4)) for _ in range(5)]
    pick = [0, 2, 4]                  # the perturbations that moved the envelope most (measured: docs/survival.md)
    cases = [("sensor", 1, -1), ("reference", 1, 1)]
    mags = np.tile(np.geomspace(2e-6, 2e-5, 41), (2, 1))
    g0 = Gains.from_vector(BASE)
    cfg = controller_config(paper_rig, g0)
    stats = []
    for i in pick:
        g = Gains.from_vector(designs[i])
        ff = failing_fraction(paper_rig, cfg, g.kp, g.kd, 0.005, cases, mags, phases=16)
        assert all(e["censored_runs"] == 0 and e["fail_at_lowest"] == 0 for e in ff.entries())
        stats.append(ff.mean_limit())
    for (m0, s0), (m1, s1) in zip(stats[:1] * 2, stats[1:]):
        assert np.all(np.abs(m1 - m0) <= 3 * np.hypot(s0, s1)), (m0, m1, s0, s1)
        assert np.all(np.abs(m1 / m0 - 1) < 0.15)
