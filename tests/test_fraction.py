"""The failing fraction and its mean limit (tuner.sim.fraction): the statistics against hand counts, the runs
against the envelope's own batch, the lattice, the CLI option and its refusals. The claim that the integrated limit
is well-conditioned in the design is measured in results/sun2018/conditioning.md and checked by
tests/test_conditioning_results.py."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import PROBLEMS
from tuner.cli import main
from tuner.model.closed_loop import Gains
from tuner.sim.batch import run_batch
from tuner.sim.fraction import FailingFraction, failing_fraction, fraction_grid, lattice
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
    ratio = (mags[:, -1] / mags[:, 0]) ** (1 / 6)
    np.testing.assert_allclose(se, np.hypot([np.std(f, ddof=1) / np.sqrt(10) for f in first],
                                            mean * (ratio - 1) / np.sqrt(12 * 10)), rtol=1e-12)
    area, area_se = ff.integrated_limit()
    alive = 1.0 - failed.reshape(3, 7, 10)
    by_hand = np.array([[mags[c, 0] + sum(0.5 * (alive[c, i, r] + alive[c, i + 1, r]) * (mags[c, i + 1] - mags[c, i])
                                          for i in range(6)) for r in range(10)] for c in range(3)])
    np.testing.assert_allclose(area, by_hand.mean(axis=1), rtol=1e-14)
    np.testing.assert_allclose(area_se, np.hypot(by_hand.std(axis=1, ddof=1) / np.sqrt(10),
                                                 area * (ratio - 1) / np.sqrt(12 * 10)), rtol=1e-12)
    assert area[2] == pytest.approx(mags[2, -1], rel=1e-14)           # a case that never fails: the grid's end
    e = ff.entries()
    assert ff.runs == 10 and e[2]["censored_runs"] == 10 and e[2]["onset"] is None and e[2]["unit"] == "N"
    for c in range(2):
        frac = failed[c].reshape(7, -1).mean(axis=1)
        assert e[c]["fraction"] == pytest.approx(frac.tolist(), abs=0)
        assert e[c]["onset"] == mags[c][np.flatnonzero(frac > 0)[0]]
        assert e[c]["censored_runs"] == int((~failed[c].reshape(7, -1).any(axis=0)).sum())
        assert e[c]["fail_at_lowest"] == int(failed[c, 0].sum())
    assert e[1]["ball"] == "b" and e[1]["sign"] == "-"


def test_grid_is_a_fixed_lattice_reaching_past_the_envelope():
    guess = np.array([1e-5, 1e-5, 0.02])
    g = fraction_grid(guess, np.array([4e-6, 3e-5, 0.0]), np.array([5e-6, 1e-4, 0.01]), 12)
    k = np.log2(g) * 12
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)            # every point on the lattice 2^(k/12)
    np.testing.assert_allclose(np.diff(k, axis=1), 1, atol=1e-9)
    assert np.all(g[:, 0] <= np.fmin(guess / 8, 0.5 * np.array([4e-6, 3e-5, 0.01])))
    assert np.all(g[:, -1] >= np.fmax(4 * guess, 2 * np.array([5e-6, 1e-4, 0.01])))
    g2 = fraction_grid(guess, np.array([4.1e-6, 3.2e-5, 0.0]), np.array([5.2e-6, 1.1e-4, 0.01]), 12)
    assert set(g2[0]) & set(g[0]) and set(g2[1]) & set(g[1])         # a nearby envelope: the same points
    assert lattice(np.array([12, 24]), 12).tolist() == [2.0, 4.0]
    with pytest.raises(ValueError, match="no grid"):
        fraction_grid(np.array([0.0]), np.array([0.0]), np.array([0.0]), 12)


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
                 "sensor", "--tolerance", "0.2", "--phases", "1", "--fraction-phases", "2",
                 "--fraction-per-octave", "2", "--plot", str(plot), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    ff = rep["failing_fraction"]
    assert ff["status"] == "measured" and ff["phases"] == 2 and ff["per_octave"] == 2 and ff["runs_per_magnitude"] == 2
    assert [(e["ball"], e["sign"]) for e in ff["entries"]] == [(e["ball"], e["sign"]) for e in rep["envelope"]]
    for e, env in zip(ff["entries"], rep["envelope"]):
        assert e["magnitudes"][0] <= 0.5 * env["max_magnitude"] and e["magnitudes"][-1] >= 2 * env["failing_magnitude"]
        assert len(e["magnitudes"]) == ff["points"] and e["unit"] == "m"
        assert e["magnitudes"][0] <= e["integrated_limit"] <= e["magnitudes"][-1]
        assert e["magnitudes"][0] <= e["mean_limit"] <= e["magnitudes"][-1]
    assert plot.stat().st_size > 0


@pytest.mark.parametrize("args, needle", [
    (["--fraction-per-octave", "5"], "goes with --fraction-phases"),
    (["--fraction-phases", "65"], "--fraction-phases"),
    (["--fraction-phases", "4", "--fraction-per-octave", "0"], "--fraction-per-octave"),
    (["--fraction-phases", "64", "--fraction-per-octave", "48", "--rigs", "100"], "more than 1000000"),
])
def test_cli_refuses_bad_fraction_options(capsys, args, needle):
    assert main(["survive", str(PROBLEMS / "sun2018.yaml"), "--gains=" + ",".join(map(str, BASE)), "--kinds",
                 "sensor", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
