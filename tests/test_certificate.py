"""Binomial statements about the rig as built (tuner.sim.certificate), against independent computations."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binom

from tuner.sim.certificate import certificate, clopper_pearson, rigs_needed, scenario_epsilon


@given(st.integers(1, 400), st.data())
def test_clopper_pearson_ends_are_where_the_binomial_tails_are_alpha_over_two(n, data):
    """Independent check with the binomial CDF: at the lower end P(X >= k) = α/2, at the upper end P(X <= k) = α/2."""
    k = data.draw(st.integers(0, n))
    lo, hi = clopper_pearson(k, n, 0.95)
    assert 0 <= lo <= k / n <= hi <= 1
    if k > 0:
        assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-6, abs=1e-12)
    if k < n:
        assert binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-6, abs=1e-12)


def test_the_scenario_bound_of_the_issue():
    """299 passes of 299 give P(fail) <= 1 % at 95 %; (1 - ε)^N = β exactly; the simulation of 200k binomial runs at
    p = ε sees N successes in about β of them."""
    eps = scenario_epsilon(299, 0.05)
    assert eps < 0.01 < scenario_epsilon(298, 0.05) and rigs_needed(0.01, 0.05) == 299
    assert (1 - eps) ** 299 == pytest.approx(0.05, rel=1e-12)
    assert eps <= math.log(1 / 0.05) / 299
    rng = np.random.default_rng(0)
    all_pass = np.mean(rng.binomial(299, 1 - eps, size=200_000) == 299)
    assert all_pass == pytest.approx(0.05, abs=0.003)


def test_certificate_states_the_scenario_only_when_every_rig_passed():
    assert certificate(299, 299)["scenario"]["epsilon"] < 0.01
    c = certificate(58, 1000)
    assert c["scenario"] is None and c["interval"][0] < 0.058 < c["interval"][1]


def test_validate_spec_certifies_each_drawn_rig_as_the_single_rig_check_does(capsys):
    """validate --spec over 4 box draws: each rig's verdict is the one check_disturbance_spec gives that rig alone
    (the batch does not couple trials), and the certificate is the count's Clopper-Pearson record."""
    import json
    from pathlib import Path

    import tuner
    from tuner.cli import main
    from tuner.sim.batch import plant_set
    from tuner.sim.survival import check_disturbance_spec
    root = Path(__file__).resolve().parents[1]
    params = str(root / "problems" / "sun2018.yaml")
    design = str(root / "results" / "sun2018" / "gains" / "full-default.yaml")
    assert main(["validate", params, "--controller", design, "--trials", "4", "--seed", "5", "--spec", "--phases", "1",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    rig = tuner.load_design(design, tuner.load_rig(params)).apply(tuner.load_rig(params))
    d = tuner.load_design(design, rig)
    ps = plant_set(rig, draws=4, seed=5, nominal=False)
    alone = [check_disturbance_spec(rig, d.gains, phases=1, plants=ps.take([p]))["passed"] for p in range(4)]
    assert rep["levitated"] == sum(alone) and rep["certificate"]["passed"] == sum(alone)
    assert rep["certificate"]["interval"] == list(clopper_pearson(sum(alone), 4))
