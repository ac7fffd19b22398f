"""The factored NLP: its per-factor Hurwitz conditions, its start factorisation, and agreement with the Routh NLP."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from conftest import rigs
from tuner.analysis.routh import routh_column
from tuner.cli import main
from tuner.tuning import problem_from_rig
from tuner.tuning import tune as _tune
from tuner.tuning.backends.factor_backend import factor_conditions, factorise
from tuner.tuning.polynomial import disk_map, poly_mul, sector_product, shift

INF = math.inf


def tune(problem, **kw):
    return _tune(problem, simulate=False, **kw)


def _holds(conds) -> bool:
    return all(v > 0 for v in conds)


def _margin(conds) -> float:
    return min(abs(v) for v in conds)


coef = st.floats(-6, 6, allow_nan=False)


@given(b=coef, c=coef, alpha=st.floats(0, 2), zeta=st.floats(0.05, 0.95), radius=st.floats(0.3, 5))
def test_quadratic_conditions_are_the_hurwitz_tests_of_the_transformed_factor(b, c, alpha, zeta, radius):
    q = [1.0, b, c]
    conds = factor_conditions(q, alpha=alpha, zeta=zeta, radius=radius)
    roots = np.roots(q)
    # decay: the closed form, the Routh column of q(s − α) and the roots say the same
    assume(_margin(conds["decay"]) > 1e-6)
    in_half_plane = bool(np.all(roots.real < -alpha))
    assert _holds(conds["decay"]) == in_half_plane == _holds(routh_column(shift(q, alpha)))
    # damping (with stability, as in the NLP where the decay row holds too)
    stable = factor_conditions(q, alpha=0.0)["decay"]
    assume(_margin(conds["damping"]) > 1e-6 and _margin(stable) > 1e-6)
    in_sector = bool(np.all(roots.real < 0) and np.all(-roots.real / np.abs(roots) > zeta))
    assert (_holds(conds["damping"]) and _holds(stable)) == in_sector
    assert in_sector == _holds(routh_column(sector_product(q, math.asin(zeta))))
    # disk
    assume(_margin(conds["natural_frequency"]) > 1e-6)
    in_disk = bool(np.all(np.abs(roots) < radius))
    assert _holds(conds["natural_frequency"]) == in_disk == _holds(routh_column(disk_map(q, radius)))


@given(a=coef, alpha=st.floats(0, 2), zeta=st.floats(0.05, 0.95), radius=st.floats(0.3, 5))
def test_linear_factor_conditions(a, alpha, zeta, radius):
    conds = factor_conditions([1.0, a], alpha=alpha, zeta=zeta, radius=radius)
    assume(min(abs(a - alpha), abs(a), abs(radius - a), abs(radius + a)) > 1e-9)
    assert _holds(conds["decay"]) == (-a < -alpha)
    assert _holds(conds["damping"]) == (-a < 0)          # a real stable root has ζ = 1
    assert _holds(conds["natural_frequency"]) == (abs(a) < radius)


@given(roots_re=st.lists(st.floats(-5, 5), min_size=1, max_size=8),
       imag=st.lists(st.floats(0, 4), min_size=8, max_size=8))
def test_factorise_multiplies_back(roots_re, imag):
    roots = []
    for i, r in enumerate(roots_re):
        if imag[i] > 0.5 and i % 2 == 0:
            roots += [complex(r, imag[i]), complex(r, -imag[i])]
        else:
            roots.append(complex(r, 0.0))
    coeffs = np.real(np.poly(roots))
    factors = factorise(coeffs)
    prod = [1.0]
    for f in factors:
        prod = poly_mul(prod, f)
    assert sum(len(f) - 1 for f in factors) == len(roots)
    np.testing.assert_allclose(prod, coeffs, atol=1e-6 * max(1.0, np.max(np.abs(coeffs))))


def test_factor_and_routh_formulations_agree(paper_rig):
    kw = dict(max_static_sensitivity=INF, model="servo", objective="decay", min_damping=0.7, starts=2)
    fac = tune(problem_from_rig(paper_rig, formulation="factor", **kw))
    rou = tune(problem_from_rig(paper_rig, formulation="routh", **kw))
    assert fac.ok and rou.ok
    assert fac.solver_stats["formulation"] == "factor" and rou.solver_stats["formulation"] == "routh"
    a_f, a_r = fac.metrics["decay_rate_1_s"], rou.metrics["decay_rate_1_s"]
    assert a_f == pytest.approx(a_r, rel=1e-5) and a_f >= a_r * (1 - 1e-7)
    np.testing.assert_allclose(fac.gains.vector, rou.gains.vector, rtol=2e-3)
    cert = fac.certificate["factor_conditions"]
    assert cert["factorisation_residual"] < 1e-8
    assert min(v for k, v in cert.items() if k != "factorisation_residual") > -1e-8
    assert abs(cert["decay"]) < 1e-6 and abs(cert["damping"]) < 1e-6       # both regions active at the corner


def test_damping_objective_agrees_across_formulations(paper_rig):
    kw = dict(max_static_sensitivity=INF, model="servo", objective="damping", min_decay=20.0, starts=2)
    fac = tune(problem_from_rig(paper_rig, formulation="factor", **kw))
    rou = tune(problem_from_rig(paper_rig, formulation="routh", **kw))
    assert fac.ok and rou.ok
    assert fac.objective_value == pytest.approx(rou.objective_value, rel=1e-5)
    assert fac.metrics["decay_rate_1_s"] >= 20.0 * (1 - 1e-6)


def test_auto_falls_back_to_routh_for_the_infeasibility_reason(paper_rig):
    res = tune(problem_from_rig(paper_rig, max_static_sensitivity=INF, model="servo", objective="robust",
                                min_damping=0.5, starts=2))
    assert res.status == "no_solution_found"          # two starts that fail prove nothing
    assert res.solver_stats["formulation"] == "routh"
    assert res.solver_stats["factor_attempt"]["status"] == "no_solution_found"
    assert "damping ζ ≥ 0.5" in res.reason and "uncertainty vertices" in res.reason


def test_cli_formulation_option(capsys):
    from conftest import PROBLEMS

    code = main(["tune", str(PROBLEMS / "sun2018-decay.yaml"), "--model", "servo", "--min-damping", "0.7",
                 "--max-static-sensitivity", "1e9", "--starts", "2", "--formulation", "factor", "--no-simulate",
                 "--json"])
    import json
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["solver_stats"]["formulation"] == "factor"
    # golden: the ζ ≥ 0.7 optimum, regenerate with `tuner tune problems/sun2018-decay.yaml --model servo
    # --min-damping 0.7 --max-static-sensitivity 1e9 --no-simulate --json` (scipy's differential evolution reaches
    # 26.188, see benchmarks/bench_tune.py)
    assert out["decay_rate"] == pytest.approx(26.195, rel=1e-4)
    assert main(["tune", str(PROBLEMS / "sun2018-decay.yaml"), "--formulation", "eigen"]) == 2
    assert "--formulation" in capsys.readouterr().err


@settings(max_examples=20)
@given(rigs(n_balls=2, servo=True), st.integers(0, 2 ** 32 - 1))
def test_factored_optimum_on_random_rigs_beats_its_neighbourhood(rig, seed):
    from tuner.model.closed_loop import Gains, closed_loop_matrix

    prob = problem_from_rig(rig, model="servo", objective="decay", min_damping=0.6, starts=3,
                            max_static_sensitivity=INF, formulation="factor")
    res = tune(prob)
    assume(res.ok)                    # (nearly alike balls: no pole-placement start inside the default gain box)
    lin = prob.nominal()
    alpha = res.metrics["decay_rate_1_s"]
    assert alpha <= res.limits["max_decay_rate_1_s"] * (1 + 1e-9)
    # the tuner meets every bound with a stated relative margin (and may cap t just below a degenerate
    # optimum): its neighbours are held to the same tightened bound. On random rigs the coalesced
    # optimum is reached to about 1e-4 relative (measured shortfalls 2e-5 … 1.1e-4), not to IPOPT's
    # tolerance: held here to 1e-3 (a stationary point that is no optimum falls short by far more)
    margin = res.certificate["relative_margin_on_bounds"]
    cap = res.certificate["relative_cap_below_the_nlp_optimum"]
    rng = np.random.default_rng(seed)
    best_neighbour = -np.inf
    for scale in (0.05, 0.005):
        for _ in range(300):
            k = res.gains.vector * (1 + scale * rng.standard_normal(4))
            lam = np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(k), "servo"))
            if np.min(-lam.real / np.abs(lam)) >= 0.6 * (1 + margin):
                best_neighbour = max(best_neighbour, -np.max(lam.real))
    assert best_neighbour <= alpha * (1 + 1e-3) / (1 - cap)
