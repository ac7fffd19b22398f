"""Plant sets (tuner/model/plants.py): the box of equilibrium gaps (``uncertainty.equilibrium_gap_rel``).

The equilibrium gap of every drawn rig is recomputed from its parameters by the lift law directly
(k sin²(θ0 + δ)/(Δd + s)² = m g solved for s), not by the function that built Δd.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from conftest import PROBLEMS
from tuner.cli import main
from tuner.errors import ParameterError
from tuner.model.plants import box_vertices, plant_set, sample_uncertainty
from tuner.model.rig import load_rig, read_yaml, rig_from_mapping


def _equilibrium_box_rig(rel=0.002, theta0_rel=0.01):
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    data["uncertainty"] = {"mass_rel": 0.001, "force_constant_rel": 0.01, "equilibrium_gap_rel": rel,
                           "theta0_rel": theta0_rel}
    return rig_from_mapping(data, source="test")


def _rest_gaps(rig, P):
    """s at which k sin²(θ0 + δ)/(Δd + s)² = m g, per rig and ball (the lift law solved by hand)."""
    g = rig.gravity_m_s2
    th = rig.magnet.theta0_rad + P.theta_offset_rad[:, None]
    return np.sin(th) * np.sqrt(P.force_constant_N_m2 / (P.mass_kg * g)) - P.gap_compensation_m


def test_draws_vary_the_equilibrium_gap_within_its_box_and_k_within_its_own():
    rig = _equilibrium_box_rig()
    nominal = np.array([math.sin(rig.magnet.theta0_rad) * math.sqrt(b.force_constant_N_m2 / (b.mass_kg * 9.81))
                        - b.gap_compensation_m for b in rig.balls])
    P = sample_uncertainty(rig, 4000, seed=3)
    s = _rest_gaps(rig, P)
    ratio = s / nominal
    assert np.all(np.abs(ratio - 1) <= 0.002 + 1e-12)
    assert np.max(np.abs(ratio - 1)) > 0.0019                 # the box is filled, not just its centre
    k = P.force_constant_N_m2 / np.array([b.force_constant_N_m2 for b in rig.balls])
    assert np.all(np.abs(k - 1) <= 0.01 + 1e-12) and np.max(np.abs(k - 1)) > 0.0099
    # the gap compensations follow and vary far more than the gaps they leave (k and Δd move together)
    dd = P.gap_compensation_m / np.array([b.gap_compensation_m for b in rig.balls])
    assert np.std(dd - 1) > 2 * np.std(ratio - 1)


def test_vertices_sit_at_the_corners_of_the_equilibrium_box():
    rig = _equilibrium_box_rig(theta0_rel=0.0)
    V = box_vertices(rig)
    assert V.trials == 2 ** 7
    nominal = _rest_gaps(rig, plant_set(rig).sample)[0]
    ratio = _rest_gaps(rig, V) / nominal
    np.testing.assert_allclose(np.abs(ratio - 1), 0.002, rtol=1e-9)


def test_a_box_without_it_draws_as_before():
    """The file's Δd box: the same draws as the formula of the box (uniform factors, m, k, Δd, θ0 in that order)."""
    rig = load_rig(PROBLEMS / "sun2018.yaml")
    P = sample_uncertainty(rig, 5, seed=9)
    rng = np.random.default_rng(9)
    u = rig.uncertainty
    f = [1 + r * (2 * rng.random((5, 2)) - 1) for r in (u.mass_rel, u.force_constant_rel, u.gap_compensation_rel)]
    np.testing.assert_array_equal(P.gap_compensation_m, np.array([b.gap_compensation_m for b in rig.balls]) * f[2])


@pytest.mark.parametrize("change, key", [
    (lambda u: u.update(gap_compensation_rel=0.01), "uncertainty.equilibrium_gap_rel"),
    (lambda u: u.update(equilibrium_gap_rel=0.9), "uncertainty.equilibrium_gap_rel"),
])
def test_refused_boxes_name_the_key(tmp_path, capsys, change, key):
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    data["uncertainty"] = {"force_constant_rel": 0.01, "equilibrium_gap_rel": 0.002}
    change(data["uncertainty"])
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ParameterError, match=key.replace(".", r"\.")):
        load_rig(p)
    assert main(["model", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "Traceback" not in err[0]


def test_with_uncertainty_scales_it():
    rig = _equilibrium_box_rig()
    assert rig.with_uncertainty(0.5).uncertainty.equilibrium_gap_rel == pytest.approx(0.001)
