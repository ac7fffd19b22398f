"""Magnetic circuit (paper eqs. 1–12): internal consistency and the parameter-file route."""
from __future__ import annotations

import math

import casadi as ca
import pytest

from tuner import rig_from_mapping
from tuner.model.magnetics import (
    MU0,
    MagneticCircuit,
    arc_gap_permeance,
    ball_gap_permeance,
    circuit_constants,
    effective_flux,
    lift_from_flux,
)

GEOMETRY = dict(magnet_radius_m=10e-3, magnet_axial_thickness_m=10e-3, arc_angle_deg=120.0, yoke_gap_m=0.5e-3,
                yoke_thickness_m=5e-3, leg_width_m=5e-3, peak_mmf_A=900.0)


def _mc(**kw):
    g = {**GEOMETRY, **kw}
    return MagneticCircuit(g["magnet_radius_m"], g["magnet_axial_thickness_m"], math.radians(g["arc_angle_deg"]),
                           g["yoke_gap_m"], g["yoke_thickness_m"], g["leg_width_m"], g["peak_mmf_A"],
                           g["yoke_gap_m"], g.get("arc_permeance", "logarithmic"))


def test_thin_arc_gap_is_a_parallel_plate():
    mc = _mc(yoke_gap_m=1e-6)
    plate = MU0 * mc.magnet_axial_thickness_m * mc.magnet_radius_m * mc.arc_angle_rad / mc.yoke_gap_m
    assert arc_gap_permeance(mc) == pytest.approx(plate, rel=1e-3)
    # the printed eq. (5) lacks the logarithm and is ~r/l_g times smaller: not a gap permeance
    printed = arc_gap_permeance(_mc(yoke_gap_m=1e-6, arc_permeance="printed"))
    assert printed < 1e-3 * plate


def test_eq12_follows_from_eqs_3_and_11_with_gaps_in_series():
    mc = _mc()
    gaps = [2.2e-3, 1.8e-3]
    k, dd = circuit_constants(mc, gaps)
    th = math.radians(40)
    f = lift_from_flux(mc, effective_flux(mc, th, gaps))
    # eqs. (3), (7), (11) give the series sum Δd + d1 + d2 in the denominator (the print's Σd_j)
    assert f == pytest.approx(k * math.sin(th) ** 2 / (dd + sum(gaps)) ** 2, rel=1e-12)


def test_eq11_is_the_gap_derivative_of_the_eq10_energy():
    mc = _mc()
    d = ca.SX.sym("d")
    flux = 1e-5
    lam = MU0 * mc.yoke_thickness_m * mc.leg_width_m / d
    W = flux ** 2 / lam                       # eq. (10) as printed (the textbook energy is Φ²/(2Λ))
    dW = ca.Function("dW", [d], [ca.jacobian(W, d)])
    assert float(dW(1.7e-3)) == pytest.approx(lift_from_flux(mc, flux), rel=1e-12)
    assert ball_gap_permeance(mc, 1e-3) == pytest.approx(MU0 * 25e-6 / 1e-3)


def test_parameter_file_with_magnetic_circuit():
    data = {"name": "circuit", "magnet": {"theta0_deg": 40}, "magnetic_circuit": dict(GEOMETRY),
            "balls": [{"name": "a", "mass_kg": 0.02, "gap_m": 2e-3}, {"name": "b", "mass_kg": 0.03, "gap_m": 1.5e-3}]}
    rig = rig_from_mapping(data)
    k, dd = circuit_constants(rig.magnetic_circuit, [2e-3, 1.5e-3])
    assert all(b.force_constant_N_m2 == k and b.gap_compensation_m == dd for b in rig.balls)
    assert k > 0 and 0 < dd < 1e-2


@pytest.mark.parametrize("change,fragment", [
    ({"balls": [{"name": "a", "mass_kg": 0.02}]}, "balls[0].gap_m is required with magnetic_circuit"),
    ({"balls": [{"name": "a", "mass_kg": 0.02, "gap_m": 2e-3, "force_constant_N_m2": 1e-5}]},
     "must not be given with magnetic_circuit"),
])
def test_magnetic_circuit_rules(change, fragment):
    data = {"name": "circuit", "magnet": {"theta0_deg": 40}, "magnetic_circuit": dict(GEOMETRY), **change}
    with pytest.raises(ValueError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        rig_from_mapping(data)
