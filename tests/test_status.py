"""Statuses that mean what they say: one test per status of ``tuner tune``, through the CLI where it matters.

``infeasible`` only with a proof; a time-out, a budget of starts that found nothing, a solver failure or an
LMI the solver could not satisfy are ``time_limit``, ``no_solution_found`` or ``solver_failure``, exit 3,
with the reason, the solver's own statuses and the best point reached.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from conftest import PROBLEMS, PUBLISHED
from tuner.cli import main
from tuner.model.closed_loop import Gains
from tuner.model.plant import linearise, operating_point
from tuner.tuning import STATUSES, TuningResult, problem_from_rig, tune, verify

SUN = str(PROBLEMS / "sun2018-decay.yaml")
INF = math.inf
# ζ ≥ 0.5, ω_max = 150 rad/s, α ≥ 149 1/s on the ideal model: attainable (see test_lmi_case_is_attainable)
THIN = dict(model="ideal", min_damping=0.5, max_natural_frequency=150.0, min_decay=149.0)
THIN_ARGS = ["--model", "ideal", "--min-damping", "0.5", "--max-natural-frequency", "150", "--min-decay", "149"]


def _cli(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, json.loads(cap.out), cap.err


def _placed(poles):
    """Gains placing the ideal closed loop's poles (Ackermann, numpy only) and the open-loop model."""
    from tuner.model.rig import load_rig
    lin = linearise(operating_point(load_rig(SUN)))
    A, B = lin.A, lin.B
    n = A.shape[0]
    C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    target = np.real(np.poly(poles))
    pA = sum(c * np.linalg.matrix_power(A, n - k) for k, c in enumerate(target))
    K = (np.eye(n)[-1:] @ np.linalg.solve(C, pA)).ravel()
    return K, lin


def test_lmi_case_is_attainable():
    """Independent check: gains placing a quadruple pole at −149.5 1/s meet ζ ≥ 0.5, |λ| ≤ 150, α ≥ 149, the
    file's S ≤ 50 and its gain box (numpy eigenvalues of A − B K, S from its closed-form DC gain)."""
    K, lin = _placed([-149.5] * 4)
    lam = np.linalg.eigvals(lin.A - lin.B @ K[None, :])
    assert -np.max(lam.real) >= 149.0 and np.max(np.abs(lam)) <= 150.0
    assert np.min(-lam.real / np.abs(lam)) >= 0.5
    kp, kd = K[0::2], K[1::2]
    ratio = lin.b / lin.a
    S = np.outer(ratio, kp) / (1 - kp @ ratio)
    assert np.max(np.abs(S)) <= 50 and np.all(np.abs(kp) <= 2e5) and np.all(np.abs(kd) <= 4e3)


def test_time_limit_through_the_cli_in_a_subprocess():
    """Today: `infeasible … (0 starts)` with the factored formulation; a time-out proves nothing."""
    for formulation in ("factor", "auto"):
        p = subprocess.run([sys.executable, "-c", "import sys; from tuner.cli import main; sys.exit(main())",
                            "tune", SUN, "--time-limit", "0.001", "--formulation", formulation, "--json"],
                           capture_output=True, text=True, timeout=300)
        rep = json.loads(p.stdout)
        assert p.returncode == 3, p.stderr
        assert rep["status"] == "time_limit" and rep["gains"] is None and not rep["proof"]
        assert rep["solver_stats"]["time_limit_reached"] is True and rep["solver_stats"]["starts"] == 0
        assert "0 of 24 starts" in rep["reason"] and "time_limit" in p.stderr
        assert "factor_attempt" not in rep["solver_stats"]    # no Routh fallback after the deadline


def test_time_limit_stops_a_running_ipopt_solve(paper_rig):
    """IPOPT's own limit and the deadline callback end a solve that is running, not only between starts."""
    from tuner.tuning.backends.casadi_common import ipopt_outcome
    from tuner.tuning.backends.factor_backend import _FactorNLP

    prob = problem_from_rig(paper_rig, starts=1)
    log = []
    nlp = _FactorNLP(prob, 100.0, np.abs(np.array(PUBLISHED)), {"zeta", "sens"}, time.perf_counter() - 1.0, log)
    x0, a0, _ = nlp.start(np.array(PUBLISHED))
    x, status, iters = nlp.solve(np.concatenate([x0, [a0]]), np.zeros(len(nlp.KEYS)), -np.inf, np.inf)
    assert status == "User_Requested_Stop" and iters == 0 and log == [status]
    assert ipopt_outcome(status) == "time_limit"
    # a whole run with a short limit: the limit is recorded, and the run ends near it
    t0 = time.perf_counter()
    res = tune(problem_from_rig(paper_rig, time_limit_s=0.5), simulate=False)
    assert time.perf_counter() - t0 < 0.5 + 3.0
    assert res.solver_stats["time_limit_reached"] is True and res.solver_stats["time_limit_s"] == 0.5
    assert all("ipopt_return_status" in r for r in res.solver_stats["runs"])


def test_no_solution_found_for_an_attainable_spec_is_not_infeasible(capsys):
    """One start of the Routh barrier does not reach the thin ideal-model spec, which is attainable."""
    code, rep, err = _cli(["tune", SUN, *THIN_ARGS, "--method", "casadi", "--formulation", "routh",
                           "--starts", "1", "--no-simulate", "--json"], capsys)
    assert code == 3 and rep["status"] == "no_solution_found" and not rep["proof"]
    assert rep["gains"] is None
    bp = rep["best_point"]
    assert bp["meets_spec"] is False and bp["fails"] and len(bp["gains"]) == 4
    # the best point's metrics are its own (numpy eigenvalues of the ideal closed loop)
    _, lin = _placed([-100.0] * 4)
    lam = np.linalg.eigvals(lin.A - lin.B @ np.array(bp["gains"])[None, :])
    assert bp["metrics"]["decay_rate_1_s"] == pytest.approx(-np.max(lam.real), rel=1e-9)
    runs = rep["solver_stats"]["runs"]
    assert len(runs) == 1 and runs[0]["ipopt_return_status"] and runs[0]["outcome"] == "no_solution_found"


def test_a_gain_box_without_a_start_is_no_solution_found_exit_3(tmp_path, capsys):
    """A gain box too small for every pole-placement start: the search had nowhere to begin, which is no proof
    (a stabilising design may still lie inside the box) and no bad input (the file is valid): exit 3, not 2."""
    with open(SUN) as f:
        doc = yaml.safe_load(f)
    doc["tuning"]["kp_bound_rad_per_m"] = 10.0          # the reference start needs |kp| of order 1e4 rad/m
    path = tmp_path / "tiny-box.yaml"
    path.write_text(yaml.safe_dump(doc))
    code, rep, err = _cli(["tune", str(path), "--model", "ideal", "--no-simulate", "--json"], capsys)
    assert code == 3 and rep["status"] == "no_solution_found" and not rep["proof"], (code, rep.get("reason"))
    assert "gain box" in rep["reason"] and "not a proof" in rep["reason"] and rep["gains"] is None
    assert "Traceback" not in err


def test_infeasible_only_with_a_proof_that_the_reason_names(paper_rig, capsys):
    """Servo model: the s^5 coefficient is kd3/J + Σγ_j whatever the gains, so α ≤ kd3/(J·6)."""
    with open(SUN) as f:
        servo = yaml.safe_load(f)["servo"]
    limit = servo["kd3_N_m_s_per_rad"] / servo["inertia_kg_m2"] / 6          # γ_j = 0 in this file
    code, rep, err = _cli(["tune", SUN, "--model", "servo", "--min-decay", f"{limit * 1.01:.6g}", "--json"], capsys)
    assert code == 3 and rep["status"] == "infeasible" and rep["proof"] is True
    assert "proof: structural limit" in rep["reason"] and "poles' sum is fixed" in rep["reason"]
    assert rep["certificate"]["proof"] == "structural limit"
    assert rep["limits"]["max_decay_rate_1_s"] == pytest.approx(limit, rel=1e-9)
    # at the bound itself nothing is proved (a pole placement on the limit is not excluded by the argument)
    res = tune(problem_from_rig(paper_rig, model="servo", max_static_sensitivity=INF, min_decay=limit, starts=1),
               simulate=False)
    assert res.status != "infeasible"


def test_solver_failure_when_ipopt_fails_on_every_start(monkeypatch, capsys):
    from tuner.tuning.backends import factor_backend

    monkeypatch.setitem(factor_backend._IPOPT, "ipopt.max_iter", 0)
    code, rep, err = _cli(["tune", SUN, "--model", "servo", "--max-static-sensitivity", "inf", "--starts", "2",
                           "--formulation", "factor", "--json"], capsys)
    assert code == 3 and rep["status"] == "solver_failure" and not rep["proof"]
    runs = rep["solver_stats"]["runs"]
    assert len(runs) == 2
    for r in runs:
        assert r["outcome"] == "solver_failure" and set(r["ipopt_return_status"]) == {"Maximum_Iterations_Exceeded"}


def test_lmi_case_is_no_longer_infeasible(capsys):
    """Clarabel says infeasible_inaccurate for the thin spec: an inaccurate solve, not a proof."""
    code, rep, err = _cli(["tune", SUN, *THIN_ARGS, "--method", "cvxpy", "--json"], capsys)
    assert code == 3 and rep["status"] in ("solver_failure", "no_solution_found") and not rep["proof"]
    statuses = rep["solver_stats"]["solver_statuses"]
    assert statuses and statuses[0]["cvxpy_status"] == rep["solver_stats"]["cvxpy_status"]
    assert rep["solver_stats"]["cvxpy_status"] in rep["reason"]
    # auto mode lets the NLP try, and it meets the spec (by eigenvalues; the ideal-model design is not simulated)
    code, rep, err = _cli(["tune", SUN, *THIN_ARGS, "--no-simulate", "--json"], capsys)
    assert code == 0 and rep["status"] == "optimal" and rep["decay_rate"] >= 149.0
    assert rep["solver_stats"]["lmi_seed"]["status"] in ("solver_failure", "no_solution_found")


def test_clean_lmi_infeasibility_of_a_feasible_problem_is_not_a_proof(paper_rig):
    """With ζ_min = 0 Clarabel answers a clean "infeasible" for a region that the placement above meets: its
    certificate only bounds the Lyapunov matrix, so the status is no_solution_found."""
    K, lin = _placed([-149.5] * 4)
    lam = np.linalg.eigvals(lin.A - lin.B @ K[None, :])
    assert -np.max(lam.real) >= 149.0 and np.max(np.abs(lam)) <= 150.0
    res = tune(problem_from_rig(paper_rig, **{**THIN, "min_damping": 0.0}), method="cvxpy", simulate=False)
    assert res.status in ("no_solution_found", "solver_failure") and res.gains is None
    chk = res.certificate.get("check", {})
    assert res.solver_stats["cvxpy_status"] != "infeasible" or chk["excludes_norm_X_plus_Y_below"] > 0


def test_verification_failed_keeps_the_failing_point(paper_rig):
    prob = problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", starts=1)
    out = verify(TuningResult(status="optimal", problem=prob, gains=Gains.from_vector(PUBLISHED)))
    assert out.status == "verification_failed" and out.gains is None
    assert out.best_point["gains"] == list(PUBLISHED) and out.best_point["meets_spec"] is False
    assert any("unstable" in f for f in out.best_point["fails"])
    assert json.dumps(out.to_json()["best_point"], allow_nan=False)


def test_status_table_in_help_and_readme(capsys):
    from conftest import ROOT

    assert main(["tune", "--help"]) == 0
    help_text = capsys.readouterr().out
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Tuning statuses"):]
    assert set(STATUSES) == {"optimal", "infeasible", "no_solution_found", "solver_failure", "time_limit",
                             "verification_failed"}
    for s in STATUSES:
        assert f"  {s} " in help_text and f"| `{s}` |" in section
