"""The committed numbers in results/ still hold (regenerate with `python -m tuner.results`)."""
from __future__ import annotations

import json
import math
from pathlib import Path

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


def test_committed_tuned_designs_still_verify(paper_rig):
    """Every committed design still meets its spec by eigenvalues, with the committed metrics."""
    from tuner.plant import linearise, operating_point
    from tuner.stability import Gains
    from tuner.tuning import problem_from_rig
    from tuner.tuning.problem import metrics

    committed = _load("tuning")
    for name, d in committed["designs"].items():
        if not d["gains"]:
            assert d["status"] != "optimal" and d["reason"]      # infeasible only with a proof (tests/test_status.py)
            continue
        prob = problem_from_rig(paper_rig, model=d["spec"]["model"], **{k: v for k, v in {
            "objective": d["spec"]["objective"], "min_damping": d["spec"]["min_damping"],
            "min_decay": d["spec"]["min_decay_1_s"],
            "max_static_sensitivity": d["spec"]["max_static_sensitivity"] or math.inf}.items() if v is not None})
        g = Gains.from_vector(d["gains"])
        m = metrics(linearise(operating_point(paper_rig)), g, d["spec"]["model"])
        assert m["decay_rate_1_s"] == pytest.approx(d["decay_rate"], rel=1e-6), name
        assert m["min_damping"] == pytest.approx(d["min_damping"], rel=1e-6), name
        for lin in prob.plants():
            mm = metrics(lin, g, prob.model)
            assert mm["decay_rate_1_s"] > 0
            if prob.objective in ("decay", "robust"):
                assert mm["min_damping"] >= prob.min_damping - 1e-6, name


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
