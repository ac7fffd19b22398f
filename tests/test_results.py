"""The committed numbers in results/ still hold (regenerate with `python -m tuner.results`)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tuner.results import coefficients, paper_audit, published_audit

RESULTS = Path(__file__).resolve().parents[1] / "results" / "sun2018"


def _load(name):
    return json.loads((RESULTS / f"{name}.json").read_text())


def test_coefficients_still_hold(paper_rig):
    committed = _load("coefficients")
    fresh = json.loads(json.dumps(coefficients(paper_rig)))
    for at in ("stated", "equilibrium"):
        for k in ("a21", "a43", "b1", "b2"):
            assert fresh[at][k] == pytest.approx(committed[at][k], rel=1e-9)
    for k, v in committed["printed"].items():           # the reproduction itself, to printed precision
        assert committed["stated"][k] == pytest.approx(v, abs=0.05)


def test_published_gain_audit_still_holds(paper_rig):
    committed = _load("published-gains")
    fresh = json.loads(json.dumps(published_audit(paper_rig)))
    assert fresh["any_stable"] is committed["any_stable"] is False
    for old, new in zip(committed["rows"], fresh["rows"]):
        assert (old["reading"], old["at"], old["model"], old["stable"]) == \
               (new["reading"], new["at"], new["model"], new["stable"])
        assert new["spectral_abscissa_1_s"] == pytest.approx(old["spectral_abscissa_1_s"], rel=1e-6)
        assert new["eigenvalues_agree"]


def test_paper_audit_verdicts_still_hold():
    committed = _load("paper-audit")
    fresh = paper_audit(n_rigs=committed["rigs"], per_rig=committed["samples_per_rig"] // 2, seed=committed["seed"])
    for name, s in committed["statements"].items():
        assert fresh["statements"][name]["necessary"] == s["necessary"], name
        assert fresh["statements"][name]["sufficient"] == s["sufficient"], name
        assert fresh["statements"][name]["violated_by_stable"] == pytest.approx(s["violated_by_stable"], abs=5)
    assert fresh["sign_rule"]["smaller_a_ball_negative_fails_on_rigs"] == 0
    assert fresh["sign_rule"]["lighter_ball_negative_fails_on_rigs"] == \
        pytest.approx(committed["sign_rule"]["lighter_ball_negative_fails_on_rigs"], abs=2)


def _dc_offset_sensitivity(lin, g, model):
    """S[j, i]: steady displacement of ball j per metre of offset on sensor i, from the assembled closed loop
    (the offset enters wherever z_i enters the control law: the column of z_i with kp_i, kd_i minus that
    column without them), solved with numpy. Independent of the closed-form b/a formula."""
    from tuner.stability import Gains, closed_loop_matrix

    A = closed_loop_matrix(lin, g, model)
    S = np.zeros((lin.n_balls, lin.n_balls))
    for i in range(lin.n_balls):
        v = g.vector.copy()
        v[2 * i:2 * i + 2] = 0.0
        col = A[:, 2 * i] - closed_loop_matrix(lin, Gains.from_vector(v), model)[:, 2 * i]
        S[:, i] = np.linalg.solve(A, -col)[0:2 * lin.n_balls:2]
    return S


def _noise_rms_by_simulation(rig, g):
    """RMS of the angle command for uniform quantisation noise on every sensor, by running the controller."""
    from tuner.controller import ControllerConfig, RigController

    c, q = rig.controller, rig.sensor.resolution_m
    n = rig.n_balls
    cfg = ControllerConfig(c.sample_time_s, g.kp, g.kd, c.derivative_filter_s, 0, (2e-3,) * n, 0.7, (-9, 9))
    ctl, rng = RigController(cfg, trials=200), np.random.default_rng(0)
    return float(np.std(np.array([ctl.step(2e-3 + rng.uniform(-q / 2, q / 2, (200, n))) for _ in range(3000)])[500:]))


def test_committed_tuned_designs_still_verify(paper_rig):
    """Every committed design meets every bound of its spec, from eigenvalues computed here with numpy:
    the gain box, α ≥ α_min, ζ ≥ ζ_min, |λ| ≤ ω_max, S ≤ S_max, the disk margin and the noise where given
    (robust designs: ζ and α on every vertex), and its committed metrics are those eigenvalues'."""
    import control

    from tuner.plant import linearise, operating_point
    from tuner.robustness import loop_transfer
    from tuner.stability import Gains, closed_loop_matrix
    from tuner.tuning import problem_from_rig

    def poles(lin, g, model):
        return np.linalg.eigvals(closed_loop_matrix(lin, g, model))

    committed = _load("tuning")
    checked = set()
    for name, d in committed["designs"].items():
        spec = d["spec"]
        if not d["gains"]:
            assert d["status"] != "optimal" and d["reason"], name
            continue
        model, g = spec["model"], Gains.from_vector(d["gains"])
        lin = linearise(operating_point(paper_rig, spec["at"]))
        lam = poles(lin, g, model)
        alpha, zeta, wn = -np.max(lam.real), np.min(-lam.real / np.abs(lam)), np.max(np.abs(lam))
        S = np.max(np.abs(_dc_offset_sensitivity(lin, g, model)))
        tol = 1e-6
        assert np.all(np.abs(g.kp) <= spec["kp_bound_rad_per_m"])
        assert np.all(np.abs(g.kd) <= spec["kd_bound_rad_s_per_m"])
        assert alpha > 0 and alpha >= spec["min_decay_1_s"] * (1 - tol), (name, alpha)
        assert zeta >= spec["min_damping"] - tol, (name, zeta)
        checked |= {"box", "alpha", "zeta"}
        if spec["max_natural_frequency_rad_s"] is not None:
            assert wn <= spec["max_natural_frequency_rad_s"] * (1 + tol), (name, wn)
            checked.add("omega_max")
        if spec["max_static_sensitivity"] is not None:
            assert S <= spec["max_static_sensitivity"] * (1 + tol), (name, S)
            checked.add("S")
        if spec["min_disk_margin"] is not None:
            L = control.tf(*loop_transfer(lin, g, model))
            assert float(control.disk_margins(L, np.logspace(-1, 5, 20000))[0]) >= spec["min_disk_margin"] * (1 - 2e-3)
            checked.add("disk_margin")
        if spec["max_noise_angle_rms_rad"] is not None:
            assert _noise_rms_by_simulation(paper_rig, g) <= spec["max_noise_angle_rms_rad"] * 1.02
            checked.add("noise")
        # the committed metrics are these eigenvalues' (and this S)
        assert d["decay_rate"] == pytest.approx(alpha, rel=1e-6), name
        assert d["min_damping"] == pytest.approx(zeta, rel=1e-6), name
        assert d["max_natural_frequency_rad_s"] == pytest.approx(wn, rel=1e-6), name
        assert d["static_sensitivity"] == pytest.approx(S, rel=1e-6), name
        if spec["objective"] == "robust":
            prob = problem_from_rig(paper_rig, model=model, objective="robust", min_damping=spec["min_damping"],
                                    min_decay=spec["min_decay_1_s"], max_static_sensitivity=math.inf)
            vertex = [poles(v, g, model) for v in prob.plants()[1:]]
            assert len(vertex) == 2 ** 3
            worst = min(np.min(-p.real / np.abs(p)) for p in vertex)
            assert worst >= spec["min_damping"] - tol, (name, worst)
            assert min(-np.max(p.real) for p in vertex) >= spec["min_decay_1_s"] * (1 - tol)
            assert d["worst_vertex"]["min_damping"] == pytest.approx(worst, rel=1e-6)
            checked.add("vertices")
    assert checked >= {"box", "alpha", "zeta", "omega_max", "S", "vertices"}, checked


def test_decay_design_is_reproduced(paper_rig):
    from tuner.tuning import problem_from_rig, tune

    committed = _load("tuning")["designs"]["decay-zeta0.5"]
    res = tune(problem_from_rig(paper_rig, model="servo", objective="decay", min_damping=0.5, starts=2,
                                max_static_sensitivity=math.inf), simulate=False)
    # at the structural limit (a near-triple pole pair: eigenvalues good to ~1e-5 relative)
    assert res.metrics["decay_rate_1_s"] == pytest.approx(committed["decay_rate"], rel=1e-4)


def test_committed_robustness_numbers_still_hold(paper_rig):
    from tuner.plant import linearise, operating_point
    from tuner.robustness import margins
    from tuner.stability import Gains

    committed = _load("robustness")
    tuned = _load("tuning")["designs"]
    lin = linearise(operating_point(paper_rig))
    for row in committed["rows"]:
        if row["design"] == "published" or row["margins"]["disk_margin"] is None:
            continue
        m = margins(lin, Gains.from_vector(tuned[row["design"]]["gains"]), row["model"])
        assert m["disk_margin"] == pytest.approx(row["margins"]["disk_margin"], rel=1e-6)
        assert m["phase_margin_deg"] == pytest.approx(row["margins"]["phase_margin_deg"], rel=1e-6)
