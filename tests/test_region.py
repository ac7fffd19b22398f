"""Region: exact kp polyhedron vs brute force, Chebyshev centre vs a global search, volume fraction."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import PROBLEMS, placed_gains, rigs
from tuner.analysis.region import GainBox, gain_box, kp_polyhedron, reference_gains, slice_grid, volume_fraction
from tuner.analysis.stability import classify
from tuner.cli import main
from tuner.model.closed_loop import closed_loop_basis
from tuner.model.plant import linearise, operating_point
from tuner.tuning.backends.cvxpy_backend import chebyshev_centre


def _inside(poly, P):
    return np.all(P @ poly.G.T < poly.h, axis=1)


@given(rigs(n_balls=2, servo=False), st.integers(0, 2 ** 32 - 1))
def test_polyhedron_is_exactly_the_stable_kp_set(rig, seed):
    lin = linearise(operating_point(rig))
    if not lin.controllable:
        return
    rng = np.random.default_rng(seed)
    g = placed_gains(lin, -np.sqrt(np.max(lin.a)) * rng.uniform(0.3, 3, 4))
    box = GainBox(kp_bound=4 * np.max(np.abs(g.kp)), kd_bound=4 * np.max(np.abs(g.kd)))
    poly = kp_polyhedron(lin, g.kd, box)
    assert poly.empty_reason is None
    kp = rng.uniform(-box.kp_bound, box.kp_bound, (5000, 2))
    K = np.column_stack([kp[:, 0], np.full(5000, g.kd[0]), kp[:, 1], np.full(5000, g.kd[1])])
    stable = classify(closed_loop_basis(lin, "ideal"), K)
    inside = _inside(poly, kp)
    # agreement except within round-off of a boundary line
    dist = np.min((poly.h - kp @ poly.G.T) / np.linalg.norm(poly.G, axis=1), axis=1)
    far = np.abs(dist) > 1e-9 * box.kp_bound
    assert np.array_equal(stable[far], inside[far])
    assert _inside(poly, np.array([g.kp]))[0]


def test_chebyshev_centre_beats_a_global_grid_search(paper_rig):
    lin = linearise(operating_point(paper_rig))
    ref = reference_gains(lin)
    poly = kp_polyhedron(lin, ref.kd, gain_box(lin))
    c, r, info = chebyshev_centre(poly)
    assert info["status"] == "optimal"
    norms = np.linalg.norm(poly.G, axis=1)
    # the disc of radius r about c is inside the polyhedron: G_i c ≤ h_i − r ‖G_i‖ for every row
    assert np.all(poly.G @ c <= poly.h - r * norms + 1e-6 * r * norms), (poly.G @ c - poly.h + r * norms) / norms
    assert np.min((poly.h - poly.G @ c) / norms) == pytest.approx(r, rel=1e-6)
    # the radius against an independent LP (scipy/HiGHS): max ρ s.t. Ĝ x + ρ ≤ ĥ (unit-norm rows, kp in units
    # of the box so that every coefficient is O(1))
    from scipy.optimize import linprog

    u = gain_box(lin).kp_bound
    Gn, hn = poly.G / norms[:, None], poly.h / norms / u
    lp = linprog([0, 0, -1], A_ub=np.column_stack([Gn, np.ones(len(Gn))]), b_ub=hn,
                 bounds=[(None, None), (None, None), (0, None)], method="highs")
    assert lp.status == 0 and u * lp.x[2] == pytest.approx(r, rel=1e-6)
    # brute force over a dense grid of the polygon's bounding box: no point is deeper than r
    v = poly.vertices
    xs = np.linspace(v[:, 0].min(), v[:, 0].max(), 600)
    ys = np.linspace(v[:, 1].min(), v[:, 1].max(), 600)
    X, Y = np.meshgrid(xs, ys)
    P = np.column_stack([X.ravel(), Y.ravel()])
    depth = np.min((poly.h - P @ poly.G.T) / norms, axis=1)
    assert depth.max() <= r * (1 + 1e-6)
    assert depth.max() >= 0.97 * r


def test_vertices_are_on_boundaries_and_inside(paper_rig):
    lin = linearise(operating_point(paper_rig))
    poly = kp_polyhedron(lin, reference_gains(lin).kd, gain_box(lin))
    for v in poly.vertices:
        slack = (poly.h - poly.G @ v) / np.linalg.norm(poly.G, axis=1)
        assert np.all(slack > -1e-6 * gain_box(lin).kp_bound)
        assert np.sum(np.abs(slack) < 1e-6 * gain_box(lin).kp_bound) >= 2


def test_empty_slice_is_reported(paper_rig):
    lin = linearise(operating_point(paper_rig, "stated"))
    poly = kp_polyhedron(lin, (-1326.62, 1601.62))        # the published kd: c3 < 0
    assert poly.empty_reason and "c3" in poly.empty_reason and len(poly.vertices) == 0
    assert chebyshev_centre(poly)[2]["status"] == "infeasible"


def test_volume_fraction_matches_a_direct_count(paper_rig):
    from scipy.stats import binomtest

    lin = linearise(operating_point(paper_rig))
    box = GainBox(2e4, 400.0)
    n, chunk = 40000, 7000
    vf = volume_fraction(lin, "ideal", box, n, seed=3, chunk=chunk)
    # the same draws (same generator, same chunks), classified by eigenvalues of A − B K in one batched call
    rng = np.random.default_rng(3)
    lo, hi = box.bounds(2)
    K = np.concatenate([lo + (hi - lo) * rng.random((min(chunk, n - s), 4)) for s in range(0, n, chunk)])
    lam = np.linalg.eigvals(lin.A[None] - lin.B[None] @ K[:, None, :])
    stable = int(np.sum(np.max(lam.real, axis=1) < 0))
    assert 0 < stable < n
    assert vf["stable_samples"] == stable and vf["fraction"] == stable / n
    ci = binomtest(stable, n).proportion_ci(confidence_level=0.95, method="wilson")    # scipy's Wilson interval
    assert vf["ci95"] == pytest.approx([ci.low, ci.high], rel=1e-9)


def test_slice_grid_verdict_matches_classify(paper_rig):
    lin = linearise(operating_point(paper_rig))
    ref = reference_gains(lin)
    X, Y, vals = slice_grid(lin, "servo", ref, (0, 2), [(-4e4, 0), (0, 4e4)], 50)
    K = np.tile(ref.vector, (X.size, 1))
    K[:, 0], K[:, 2] = X.ravel(), Y.ravel()
    assert np.array_equal(vals["stable"].ravel(), classify(closed_loop_basis(lin, "servo"), K))
    assert vals["stable"].any() and not vals["stable"].all()


def test_region_cli(tmp_path, capsys):
    png = tmp_path / "r.png"
    # --model servo: the file's default (tuning.model: full) has a far smaller stabilising fraction
    code = main(["region", str(PROBLEMS / "sun2018-decay.yaml"), "--model", "servo", "--samples", "20000",
                 "--resolution", "60", "--plot", str(png), "--mark", str(PROBLEMS / "gains" / "sun2018-published.yaml"),
                 "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and png.stat().st_size > 10000
    assert rep["kp_polyhedron"]["chebyshev_centre"] and len(rep["kp_polyhedron"]["vertices"]) >= 3
    assert 0 < rep["volume_fraction"]["fraction"] < 1e-2


@pytest.mark.parametrize("argv,fragment", [
    (["--fix", "kd9=3"], "kd9 must be one of"),
    (["--fix", "kd1"], "must be NAME=VALUE"),
    (["--plot", "/no/such/dir/x.png", "--samples", "10"], "must be in an existing directory"),
    (["--samples", "0"], "samples must be >= 1"),
])
def test_region_bad_input(capsys, argv, fragment):
    code = main(["region", str(PROBLEMS / "sun2018-decay.yaml"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1


def test_three_ball_region_has_no_polyhedron_but_a_fraction(capsys):
    code = main(["region", str(PROBLEMS / "three-balls.yaml"), "--samples", "5000", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and "kp_polyhedron" not in rep and rep["volume_fraction"]["samples"] == 5000
