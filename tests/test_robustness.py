"""Margins, noise and the parametric radius against independent computations."""
from __future__ import annotations

import json

import control
import numpy as np
import pytest

from conftest import PROBLEMS, PUBLISHED
from tuner.analysis.robustness import loop_transfer, margins, noise_angle_rms, robustness_radius
from tuner.cli import main
from tuner.model.closed_loop import Gains, closed_loop_matrix
from tuner.model.plant import linearise, operating_point
from tuner.rigside.controller import ControllerConfig, RigController

FULL = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])       # the file's default design
SERVO = Gains.from_vector([-14045.66, -139.548, 15598.34, 146.09])     # servo ζ ≥ 0.5 optimum


@pytest.fixture(scope="module")
def lin(paper_rig):
    return linearise(operating_point(paper_rig))


def _stable(lin, g, model, k=1.0):
    return np.max(np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(g.vector * k), model)).real) < 0


@pytest.mark.parametrize("g,model", [(FULL, "servo"), (FULL, "full"), (SERVO, "servo"), (SERVO, "ideal")])
def test_margins_against_python_control_and_eigenvalues(lin, g, model):
    m = margins(lin, g, model)
    num, den = loop_transfer(lin, g, model)
    L = control.tf(num, den)
    dm = control.disk_margins(L, np.logspace(-1, 5, 20000))[0]
    assert m["disk_margin"] == pytest.approx(float(dm), rel=2e-3)
    _, pm, *_ = control.stability_margins(L)
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=1e-3)
    lo, hi = m["gain_margin"]
    # L scales with the gains: the loop k·L is the gain set k·K
    assert _stable(lin, g, model, lo * 1.001) and not _stable(lin, g, model, lo * 0.999)
    if hi is not None:
        assert _stable(lin, g, model, hi * 0.999) and not _stable(lin, g, model, hi * 1.001)
    # Ms = max |1/(1 + L(jω))| = 1/(python-control's stability margin, the least distance of L(jω) to −1)
    sm = control.stability_margins(L)[2]
    assert m["sensitivity_peak"] == pytest.approx(1 / sm, rel=1e-4)


def test_delay_margin_by_pade(lin):
    m = margins(lin, FULL, "servo")
    num, den = loop_transfer(lin, FULL, "servo")
    L = control.tf(num, den)
    for f, expect in ((0.9, True), (1.1, False)):
        pn, pd = control.pade(f * m["delay_margin_s"], 8)
        cl = control.feedback(L * control.tf(pn, pd), 1)
        assert (np.max(np.real(cl.poles())) < 0) == expect


def test_unstable_gains_have_no_margins(lin):
    m = margins(lin, Gains.from_vector(PUBLISHED), "servo")
    assert m["disk_margin"] is None and m["gain_margin"] is None and "unstable" in m["reason"]


def test_noise_rms_matches_a_direct_simulation_of_the_law(paper_rig):
    pred = noise_angle_rms(paper_rig, FULL)["value_rad"]
    c = paper_rig.controller
    cfg = ControllerConfig(c.sample_time_s, FULL.kp, FULL.kd, c.derivative_filter_s, 0, (2e-3, 2e-3), 0.7, (-9, 9))
    ctl = RigController(cfg, trials=200)
    q = paper_rig.sensor.resolution_m
    rng = np.random.default_rng(0)
    out = np.array([ctl.step(2e-3 + rng.uniform(-q / 2, q / 2, (200, 2))) for _ in range(3000)])[500:]
    assert np.std(out) == pytest.approx(pred, rel=0.02)


def test_radius_is_tight(paper_rig, lin):
    r = robustness_radius(lin, FULL, "full", samples=4000)
    rho = r["value"]
    assert 0 < rho < 0.1
    rng = np.random.default_rng(5)

    def worst(scale, n):
        out = []
        for _ in range(n):
            f = 1 + scale * (2 * rng.random(5) - 1)
            rig = paper_rig.perturbed(mass=list(f[:2]), force_constant=list(f[2:4]), theta0=f[4])
            l2 = linearise(operating_point(rig))
            out.append(np.max(np.linalg.eigvals(closed_loop_matrix(l2, FULL, "full")).real))
        return max(out)
    assert worst(0.5 * rho, 60) < 0                # inside: stable (m and k each within ±ρ/2 keep k/m within ±ρ)
    # just outside the radius some rig is unstable: search the extreme k/m ratios
    hit = False
    for s1 in (-1, 1):
        for s2 in (-1, 1):
            for st in (-1, 1):
                f = 1.02 * rho
                rig = paper_rig.perturbed(mass=[1 - s1 * f, 1 - s2 * f], force_constant=[1 + s1 * f, 1 + s2 * f],
                                          theta0=1 + st * f)
                l2 = linearise(operating_point(rig))
                hit |= np.max(np.linalg.eigvals(closed_loop_matrix(l2, FULL, "full")).real) >= 0
    assert hit or not r["vertices_suffice_here"]


def test_check_json_has_robustness_keys(capsys):
    code = main(["check", str(PROBLEMS / "sun2018-decay.yaml"), "--gains", ",".join(map(str, FULL.vector)), "--model",
                 "full", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["stable"]
    assert set(rep["margins"]) >= {"disk_margin", "gain_margin", "phase_margin_deg", "delay_margin_s",
                                   "sensitivity_peak"}
    assert len(rep["margins"]["gain_margin"]) == 2
    assert rep["noise_angle_rms_rad"] > 0 and 0 < rep["robustness_radius"] < 1


def test_radius_honours_the_stated_gaps(paper_rig):
    """--at stated: the perturbed rigs are linearised at the stated gaps too (checked by eigenvalues)."""
    import itertools

    from conftest import placed_gains

    lin = linearise(operating_point(paper_rig, "stated"))
    g = placed_gains(lin, [-40, -50, -60, -70])              # stable on the servo model at the stated gaps
    r = robustness_radius(lin, g, "servo", samples=2000)
    rho = r["value"]
    assert r["at"] == "stated" and 0 < rho < 0.5

    def worst(f):
        out = []
        for s in itertools.product((-1, 1), repeat=3):      # the extreme k/m ratios and θ0 of the ±f box
            rig = paper_rig.perturbed(mass=[1 - s[0] * f, 1 - s[1] * f], force_constant=[1 + s[0] * f, 1 + s[1] * f],
                                      theta0=1 + s[2] * f)
            l2 = linearise(operating_point(rig, "stated"))
            out.append(np.max(np.linalg.eigvals(closed_loop_matrix(l2, g, "servo")).real))
        return max(out)
    assert worst(0.97 * rho) < 0 < worst(1.03 * rho)


def test_gain_margins_are_none_where_no_bound_exists():
    from tuner.analysis.robustness import gain_margins

    # L = 2/(s + 1): stable for every k > −1/2, so no lower bound above 0 and no upper bound
    lo, hi = gain_margins(np.array([0.0, 2.0]), np.array([1.0, 1.0]))
    assert lo is None and hi is None
    # L = 2/(s − 1): stable iff 2k > 1, so k > 1/2 (lower margin 0.5) and no upper bound
    lo, hi = gain_margins(np.array([0.0, 2.0]), np.array([1.0, -1.0]))
    assert lo == pytest.approx(0.5, rel=1e-9) and hi is None


def test_discrete_phase_margin_is_every_crossovers_smallest_by_an_independent_dense_grid(paper_rig):
    """The sampled loop's phase margin against an independent computation: the loop's own matrices evaluated with
    numpy on a dense grid (600k points), every crossing of |L| = 1, the margin of smallest magnitude. The designs
    have two crossovers, one where |L| barely exceeds 1 (python-control's interpolating `frd` margins missed or
    invented such crossovers, and moved them with the BLAS kernel)."""
    import math

    from tuner.analysis.robustness import discrete_margins
    from tuner.model import discrete as sampled
    from tuner.model.closed_loop import Gains
    from tuner.model.plant import linearise, operating_point

    lin = linearise(operating_point(paper_rig))
    for gv in ([-3432.92238753, -33.4092625881, 4226.06267578, 37.0045455652],
               [-3372.39149806, -36.9985059132, 4125.44280825, 40.1910389794]):
        g = Gains.from_vector(gv)
        L = sampled.loop_statespace(lin, g)
        A, B, C, D = (np.asarray(x, float) for x in (L.A, L.B, L.C, L.D))
        T = L.dt
        w = np.concatenate([np.logspace(-4, 3, 400000), np.linspace(1000, math.pi / T, 200000)])
        z = np.exp(1j * w * T)
        n = A.shape[0]
        Lw = np.concatenate([(C @ np.linalg.solve(zc[:, None, None] * np.eye(n) - A,
                                                  np.broadcast_to(B, (len(zc), n, 1))))
                             [:, 0, 0] + D[0, 0] for zc in np.array_split(z, 24)])
        gap = np.abs(Lw) - 1
        idx = np.flatnonzero(np.sign(gap[:-1]) * np.sign(gap[1:]) < 0)
        pms = [(math.degrees(math.atan2(Lw[i].imag, Lw[i].real)) + 180) % 360 for i in idx]
        pms = [p - 360 if p > 180 else p for p in pms]
        want = min(pms, key=abs)
        got = discrete_margins(lin, g)
        assert got["phase_margin_deg"] == pytest.approx(want, abs=0.05)
        assert got["crossover_rad_s"] == pytest.approx(w[idx[pms.index(want)]], rel=1e-3)


def test_the_stacked_response_is_python_controls_bit_for_bit(paper_rig):
    """tuner.analysis.robustness.response (one stacked LAPACK solve) against python-control's own evaluation of the
    same state-space loop (one solve per point): equal bit for bit on the margins' grid, at a single point, and at a
    pole (python-control's inf/nan convention, through its own loop)."""
    import math

    from tuner.analysis.robustness import response
    from tuner.model import discrete as sampled

    lin = linearise(operating_point(paper_rig))
    for g in (FULL, Gains.from_vector([-3519.085297, -35.80658331, 4324.54143, 39.65512699])):
        L = sampled.loop_statespace(lin, g)
        z = np.exp(1j * np.linspace(1e-3, math.pi / L.dt, 4000) * L.dt)
        assert np.array_equal(response(L, z), np.ravel(L(z)))
        assert np.array_equal(response(L, z[7]), np.ravel(L(z[7])))
    pole = control.ss([[0.5, 0.0], [0.0, 0.25]], [[1.0], [1.0]], [[1.0, 1.0]], [[0.0]], 1e-3)
    with pytest.warns(RuntimeWarning, match="singular"):
        got = response(pole, np.array([0.5, 0.9 + 0.1j]))
    assert np.isinf(got[0].real) and got[1] == np.ravel(pole(0.9 + 0.1j))[0]
