"""The robust survive search (tuner/tuning/robust.py): pool, adversary, certificate, and its refusals."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import PROBLEMS, ROOT
from tuner.cli import main
from tuner.model.closed_loop import Gains
from tuner.model.rig import load_rig
from tuner.tuning import robust

CALIBRATED = ROOT / "results" / "rig-as-built" / "sun2018-calibrated.yaml"


def test_the_pool_holds_each_distinct_vertex_once_and_its_own_draws():
    fitted = load_rig(CALIBRATED)                # the magnet's offset fitted: a θ0 tolerance, 2^7 distinct vertices
    assert fitted.uncertainty.theta0_rel > 0
    pool = robust.pool_set(fitted, 10, seed=4)
    rows = np.column_stack([pool.sample.force_constant_N_m2, pool.sample.gap_compensation_m, pool.sample.mass_kg,
                            pool.sample.theta_offset_rad])
    assert len(np.unique(rows, axis=0)) == pool.size == 2 ** 7 + 10
    rig = fitted.with_uncertainty(theta0_rel=0.0)   # no θ0 tolerance: each vertex of the 2^7 appears twice
    pool = robust.pool_set(rig, 10, seed=4)
    rows = np.column_stack([pool.sample.force_constant_N_m2, pool.sample.gap_compensation_m, pool.sample.mass_kg])
    assert len(np.unique(rows, axis=0)) == pool.size == 2 ** 6 + 10
    draws = [lab for lab in pool.labels if lab.startswith("draw")]
    assert draws[0].endswith(f"(seed {robust.POOL_SEED_OFFSET + 4})")
    assert robust.POOL_SEED_OFFSET != robust.CERTIFICATE_SEED_OFFSET


def test_judge_counts_a_ball_lost_at_rest_as_every_run_failed():
    """A design of the search's first round (nominal calibrated rig) holds that rig at rest (it fails some of the
    full spec's runs there: the search scores shorter runs), and loses the left ball at rest on vertex 10 of the
    calibrated box (k 1 % apart across the balls, rest gaps 0.23 % apart: the PD's static sensitivity turns the
    few µm into a millimetre)."""
    from tuner.model.plants import plant_set
    rig = load_rig(CALIBRATED)
    pool = robust.pool_set(rig, 0, 0)
    both = robust.concat_sets(plant_set(rig), pool.take([pool.labels.index("vertex 10")]))
    design = Gains.from_vector([-2820.487001, -29.93818172, 3559.754929, 33.31278063])
    nominal, vertex = robust.judge(rig, design, 0.00309127901, both)
    runs = 8 * 4                                     # 2 kinds x 2 balls x 2 signs, 4 phases
    assert not any(f.startswith("at rest") for f in nominal["failures"])
    assert nominal["failed_runs"] == len(nominal["failures"]) < runs
    assert not vertex["passed"] and vertex["failed_runs"] == runs + 1
    assert vertex["failures"][0].startswith("at rest")


def test_the_files_own_box_ends_at_the_startup_bound_at_once(capsys):
    """problems/sun2018.yaml's ±5 % box: rigs that no controller lifts are in the pool, so the robust mode
    answers no_solution_found (exit 3) before any search, naming the start-up bound and calibration."""
    code = main(["tune", str(PROBLEMS / "sun2018.yaml"), "--robust-rigs", "20", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 3 and rep["status"] == "no_solution_found"
    assert "start-up bound" in rep["reason"] and "calibrat" in rep["reason"]
    assert rep["solver_stats"]["robust"]["startup_impossible"]


@pytest.mark.parametrize("argv, key", [
    (["--objective", "decay", "--robust-rigs", "5"], "robust_rigs"),
    (["--robust-rigs", "-1"], "robust_rigs"),
    (["--robust-rigs", "5", "--certificate-rigs", "0"], "certificate_rigs"),
])
def test_bad_robust_options_are_one_line(capsys, argv, key):
    assert main(["tune", str(CALIBRATED), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize("scale", ["nan", "-1", "200"])
def test_a_bad_box_scale_is_one_line(capsys, scale):
    code = main(["validate", str(CALIBRATED), "--gains=-3372.39,-36.9985,4125.44,40.191", "--trials", "3",
                 f"--box-scale={scale}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--box-scale" in err[0]


def test_validate_draws_from_the_scaled_box(capsys):
    """--box-scale 0.5 halves every relative half-width, and the draws stay inside the halved box."""
    rig = load_rig(CALIBRATED)
    assert main(["validate", str(CALIBRATED), "--gains=-3372.39,-36.9985,4125.44,40.191", "--trials", "3",
                 "--box-scale", "0.5", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["box_scale"] == 0.5
    for key, v in rig.uncertainty.__dict__.items():
        assert rep["uncertainty"][key] == pytest.approx(0.5 * v, rel=1e-12)


def test_a_verified_winner_that_fails_a_pool_rig_sends_the_search_on(monkeypatch):
    """The round's best design passes the pool, the verification picks another (at finer integration) that fails
    a pool rig: that rig joins the training set and the search goes on from the winner, until the verified
    winner passes the pool; the record says what each verification found. (The search, the adversary and the
    certificate are stand-ins here: this is the loop's logic; `test_robust_results` runs the real thing.)"""
    from tuner.model.plants import concat_sets
    from tuner.tuning import survive
    from tuner.tuning.problem import TuningResult, problem_from_rig

    rig = load_rig(CALIBRATED)
    problem = problem_from_rig(rig.with_uncertainty(theta0_rel=0.0), objective="survive", robust_rigs=4,
                               time_limit_s=600)
    good, bad = np.array([-2800.0, -30.0, 3500.0, 33.0]), np.array([-2900.0, -31.0, 3600.0, 34.0])
    calls = {"search": [], "verify": []}

    def fake_survive(p, *, plants, search_only=False, extra_starts=(), generations=None, spec_plants=None, **kw):
        if search_only:
            calls["search"].append((list(plants.labels), [s[2] for s in extra_starts]))
            return [(1.0, good, 0.004, None)], {"generations": generations}
        calls["verify"].append(list(plants.labels))
        assert spec_plants.size == plants.size + pool_size      # the preference looks at the whole pool
        winner = bad if len(calls["verify"]) == 1 else good
        return TuningResult(status="optimal", problem=p, gains=Gains.from_vector(winner),
                            metrics={"derivative_filter_s": 0.004}, certificate={})

    def fake_judge(rig_, gains, tau, plants, phases=4, ki=None):
        fails = np.allclose(gains.vector, bad)
        return [{"plant": lab, "passed": not (fails and lab == odd), "failures": ["x"] if fails and
                 lab == odd else [], "failed_runs": int(fails and lab == odd)} for lab in plants.labels]

    pool = robust.pool_set(problem.rig, 4, problem.seed)
    pool_size, odd = pool.size, pool.labels[3]
    monkeypatch.setattr(survive, "solve_survive", fake_survive)
    monkeypatch.setattr(robust, "judge", fake_judge)
    monkeypatch.setattr(robust, "certify", lambda *a, **k: {"rigs": 3, "failed": 0, "first_failures": []})
    monkeypatch.setattr(robust, "concat_sets", concat_sets)
    res = robust.solve_robust(problem)
    assert res.ok and np.allclose(res.gains.vector, good)
    assert [len(t) for t, _ in calls["search"]] == [1, 2]           # nominal; then nominal + vertex 3
    assert calls["search"][1][1][0] == "verified winner"            # the second round starts from the winner
    assert calls["verify"] == [["nominal"], ["nominal", odd]]
    rec = res.solver_stats["robust"]
    assert [v["pool_failed"] for v in rec["verifications"]] == [1, 0]
    assert rec["verifications"][0]["added"] == [odd] and rec["pool_failed"] == 0


@pytest.mark.parametrize("report", sorted((ROOT / "scripts" / "independent" / "certificate").glob("procedure-*.json")),
                         ids=lambda p: p.stem)
def test_independent_certificates_are_of_the_shipped_controllers(report):
    """The independent re-runs of the calibrated route's certificates (scripts/independent/certificate/README.md)
    are of the controller files as committed: the same gains, τ, setpoints and integral gains, the same box; and
    every rig passed. A re-export that changes a design makes this fail until the check is run again."""
    import yaml

    rep = json.loads(report.read_text())
    ctl = yaml.safe_load((ROOT / rep["controller"]).read_text())
    balls = ctl["balls"]
    assert rep["gains"] == [[b["kp_rad_per_m"] for b in balls], [b["kd_rad_s_per_m"] for b in balls]]
    assert rep["tau_s"] == ctl["derivative_filter"]["time_constant_s"]
    assert rep["setpoints_m"] == [b["setpoint_gap_m"] for b in balls]
    if "ki_rad_per_m_s" in balls[0]:
        assert rep["integrator"]["ki_rad_per_m_s"] == [b["ki_rad_per_m_s"] for b in balls]
    unc = load_rig(ROOT / rep["params"]).uncertainty
    assert rep["box"]["force_constant_rel"] == unc.force_constant_rel and rep["scale"] == 1
    assert rep["notes"]["checksum_ok"] and all(rep["notes"]["consistency"].values())
    assert rep["rigs_run"] == rep["passed"] == (128 if rep["vertices"] else 299) and rep["failed"] == 0
