"""The sampled-data model against an independent assembly of the loop the rig runs.

The reference here is built from the physics, not from :mod:`tuner.discrete`: the servo in its
natural states (θ, θ̇) with the impulse kd3·Δθ_ref at each command jump (as :mod:`tuner.simulate`
steps it), scipy's ``cont2discrete`` for the hold, and the controller's difference equations per
ball (one filter state and one previous-measurement state per ball, as ``RigController`` keeps them).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

import tuner
from conftest import PROBLEMS, placed_gains, random_gains, rigs
from tuner.analysis import discrete
from tuner.model.closed_loop import Gains
from tuner.model.plant import linearise, operating_point
from tuner.model.rig import ControllerSpec

# the decay design of problems/sun2018-decay.yaml (its tuning spec: full model, ζ ≥ 0.3, S ≤ 50;
# results/sun2018/gains/decay-full-S50.yaml)
DESIGN = (-3372.39, -36.9985, 4125.44, 40.191)


def reference_loop(rig, gains, T=None, tau=None, D=None):
    """Φ of the sampled loop, state [z, ż …, θ, θ̇, held command, v_j …, z_j[k−1] …, pending (D)]."""
    lin = linearise(operating_point(rig))
    c = rig.controller
    T = c.sample_time_s if T is None else T
    tau = c.derivative_filter_s if tau is None else tau
    D = c.computation_delay_samples if D is None else D
    sv = rig.servo
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    N = rig.n_balls
    nb = 2 * N
    nc = nb + 2
    Ac = np.zeros((nc, nc))
    Bc = np.zeros((nc, 1))
    for j in range(N):
        Ac[2 * j, 2 * j + 1] = 1.0
        Ac[2 * j + 1, 2 * j] = lin.a[j]
        Ac[2 * j + 1, 2 * j + 1] = -lin.gamma[j]
        Ac[2 * j + 1, nb] = lin.b[j]
    Ac[nb, nb + 1] = 1.0
    Ac[nb + 1, nb] = -kp3 / J          # between samples θ̇_ref = 0: J θ̈ = kp3(θ_ref − θ) − kd3 θ̇
    Ac[nb + 1, nb + 1] = -kd3 / J
    Bc[nb + 1, 0] = kp3 / J
    Ad, Bd, *_ = cont2discrete((Ac, Bc, np.eye(nc), np.zeros((nc, 1))), T, method="zoh")
    i_h = nc
    i_v = nc + 1
    i_p = i_v + N
    i_d = i_p + N
    n = i_d + D
    kp, kd = np.asarray(gains.kp), np.asarray(gains.kd)
    a, b = tau / (tau + T), 1.0 / (tau + T)
    # linear maps of the state at sample k
    Z = np.zeros((N, n))
    for j in range(N):
        Z[j, 2 * j] = 1.0
    V = a * np.eye(N, n, i_v) + b * (Z - np.eye(N, n, i_p))        # v[k]
    U = -(kp @ Z + kd @ V)                                          # u[k]
    applied = np.eye(1, n, i_d)[0] if D else U
    X = np.eye(nc, n)                                               # x[k]
    jump = np.zeros((nc, n))
    if sv.derivative_on == "error":
        jump[nb + 1] = (kd3 / J) * (applied - np.eye(1, n, i_h)[0])   # θ̇ += (kd3/J)(θ_ref[k] − θ_ref[k−1])
    Phi = np.zeros((n, n))
    Phi[:nc] = Ad @ (X + jump) + Bd @ applied[None, :]
    Phi[i_h] = applied
    Phi[i_v:i_v + N] = V
    Phi[i_p:i_p + N] = Z
    if D:
        Phi[i_d] = U
    return Phi


def _match(roots, eig, tol):
    """Every root has an eigenvalue within tol·max(|z|, 1), each eigenvalue used once."""
    eig = list(eig)
    for r in roots:
        d = [abs(r - e) for e in eig]
        k = int(np.argmin(d))
        assert d[k] <= tol * max(abs(r), 1.0), (r, eig[k], d[k])
        eig.pop(k)
    return np.array(eig)


def _paper():
    return tuner.load_rig(PROBLEMS / "sun2018-decay.yaml")


@settings(max_examples=40)
@given(rigs(servo=True, controller=True, damping=True), st.integers(0, 2 ** 32 - 1))
def test_poles_equal_the_independent_sampled_loop(rig, seed):
    lin = linearise(operating_point(rig))
    g = random_gains(np.random.default_rng(seed), lin, scale=0.3)
    ref = np.linalg.eigvals(reference_loop(rig, g))
    z_mat = discrete.poles_z(lin, g)
    z_poly = discrete.discrete_basis(lin).z_roots(g.vector)
    T = rig.controller.sample_time_s
    # the reference has 2N more states: N − 1 copies each of the filter pole a and of 0, and the held
    # command (0); the eigenvalues of the minimal loop are the rest
    rest = _match(z_mat, ref, 1e-6)
    a = rig.controller.derivative_filter_s / (rig.controller.derivative_filter_s + T)
    assert np.all(np.minimum(np.abs(rest), np.abs(rest - a)) < 1e-5)
    # the polynomial's roots are those eigenvalues (its coefficients are the conditioning limit)
    _match(z_poly, z_mat, 1e-6)
    assert discrete.decay_rate(z_mat, T) == pytest.approx(-math.log(np.max(np.abs(ref))) / T, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("D", [0, 1])
@pytest.mark.parametrize("T", [2e-5, 1e-4, 5e-4])
@pytest.mark.parametrize("tau", [0.0, 3e-4])
def test_paper_rig_sweep(D, T, tau):
    rig = _paper()
    rig = dataclasses.replace(rig, controller=ControllerSpec(T, tau, D))
    lin = linearise(operating_point(rig))
    g = Gains.from_vector(DESIGN)
    ref = np.linalg.eigvals(reference_loop(rig, g))
    z = discrete.poles_z(lin, g)
    _match(z, ref, 1e-7)
    _match(discrete.discrete_basis(lin).z_roots(g.vector), z, 1e-7)
    stable = bool(np.max(np.abs(ref)) < 1)
    assert bool(discrete.classify_discrete(discrete.discrete_basis(lin), g.vector[None])[0]) == stable
    assert discrete.analyse_discrete(lin, g).stable == stable


def test_classify_agrees_with_batched_eigenvalues():
    rig = _paper()
    lin = linearise(operating_point(rig))
    rng = np.random.default_rng(3)
    K = np.asarray(DESIGN) * (1 + 0.01 * rng.standard_normal((400, 4)))
    Phis = np.array([reference_loop(rig, Gains.from_vector(k)) for k in K])
    rho = np.max(np.abs(np.linalg.eigvals(Phis)), axis=1)
    T = rig.controller.sample_time_s
    for alpha in (-10.0, 0.0, 10.0, 20.0):
        for engine in ("numpy", "numba"):      # (400 points: "auto" runs numpy; the compiled kernel too)
            got = discrete.classify_discrete(discrete.discrete_basis(lin, decay_rate=alpha), K, engine=engine)
            want = rho < math.exp(-alpha * T)
            near = np.abs(np.log(rho) / T + alpha) < 1e-6     # on the boundary to round-off: either verdict
            assert np.all((got == want) | near)
            assert 0 < want.sum() < len(want)
    # the batch matrices are the one-at-a-time ones
    M = discrete.closed_loop_matrices(lin, K[:5])
    for k, m in zip(K[:5], M):
        assert np.allclose(m, discrete.closed_loop_matrix(lin, Gains.from_vector(k)), rtol=1e-13, atol=1e-13)


@settings(max_examples=30)
@given(rigs(servo=True, controller=True, damping=True), st.integers(0, 2 ** 32 - 1), st.sampled_from([0.0, 15.0]))
def test_compiled_classifier_gives_the_numpy_verdicts(rig, seed, alpha):
    """The kernel (every degree 5 … 10: N = 1 … 4, D = 0, 1) against the numpy path, point by point, on gains
    spread across the stability boundary, a block boundary (64) and chunk boundary (8192) included; and
    the degenerate points: NaN gains, a leading coefficient ≤ 0."""
    lin = linearise(operating_point(rig))
    basis = discrete.discrete_basis(lin, decay_rate=alpha)
    rng = np.random.default_rng(seed)
    w0 = math.sqrt(float(np.max(lin.a)))
    g = placed_gains(lin, -w0 * (1 + 0.1 * np.arange(2 * lin.n_balls))).vector     # often stable, not always
    K = g * (1 + 0.3 * rng.standard_normal((8192 + 77, g.size)))
    K[:50] = rng.standard_normal((50, g.size)) * np.abs(g) * 30           # far out: many with c_0 ≤ 0
    K[50, 0] = np.nan
    K[51] = 0.0
    want = discrete.classify_discrete(basis, K, engine="numpy")
    got = discrete.classify_discrete(basis, K, engine="numba")
    assert np.array_equal(got, want)
    assert np.array_equal(discrete.classify_discrete(basis, K), want)                # auto: the kernel at this size
    assert np.array_equal(discrete.classify_discrete(basis, K[:100], engine="numba"), want[:100])
    assert not got[50]


@pytest.mark.parametrize("D,tau", [(1, 5e-3), (0, 5e-3), (1, 0.0)])
@pytest.mark.parametrize("alpha", [0.0, 25.0])
def test_compiled_classifier_on_the_paper_rig(D, tau, alpha):
    """The points of benchmarks/bench_discrete.py (the decay design perturbed by 1 %: about half stable) on three
    controllers."""
    rig = dataclasses.replace(_paper(), controller=ControllerSpec(1e-4, tau, D))
    basis = discrete.discrete_basis(linearise(operating_point(rig)), decay_rate=alpha)
    K = np.asarray(DESIGN) * (1 + 0.01 * np.random.default_rng(1).standard_normal((100_000, 4)))
    want = discrete.classify_discrete(basis, K, engine="numpy")
    assert 0.005 < want.mean() < 0.995          # (hundreds of points of each verdict)
    assert np.array_equal(discrete.classify_discrete(basis, K, engine="numba"), want)


def test_classify_engine_is_checked():
    lin = linearise(operating_point(_paper()))
    with pytest.raises(tuner.TunerInputError, match="engine"):
        discrete.classify_discrete(discrete.discrete_basis(lin), np.asarray(DESIGN)[None], engine="fortran")


def test_done_when_figure_and_check_cli():
    """The sampled loop of the decay design decays at ≈ 27.8 1/s, not the Padé model's 29.3; `tuner check
    --model discrete` reports the same."""
    rig = _paper()
    g = Gains.from_vector(DESIGN)
    T = rig.controller.sample_time_s
    want = math.log(np.max(np.abs(np.linalg.eigvals(reference_loop(rig, g))))) / T
    assert want == pytest.approx(-27.8, abs=0.05)
    out = subprocess.run([sys.executable, "-m", "tuner", "check", str(PROBLEMS / "sun2018-decay.yaml"),
                          "--gains=" + ",".join(map(str, DESIGN)), "--model", "discrete", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["model"] == "discrete" and rep["stable"] and rep["eigenvalues_agree"]
    assert rep["spectral_abscissa"] == pytest.approx(want, rel=5e-3)
    assert rep["spectral_abscissa"] == pytest.approx(want, rel=1e-8)
    assert max(math.hypot(*p) for p in rep["z_poles"]) < 1


def test_full_converges_to_discrete_as_the_sample_time_shrinks():
    from tuner.analysis.stability import spectral_abscissa
    from tuner.model.closed_loop import closed_loop_matrix

    base = _paper()
    g = Gains.from_vector(DESIGN)
    gaps = []
    for T in (1e-4, 2.5e-5, 6.25e-6, 1.5625e-6):
        rig = dataclasses.replace(base, controller=ControllerSpec(T, base.controller.derivative_filter_s, 1))
        lin = linearise(operating_point(rig))
        full = spectral_abscissa(np.linalg.eigvals(closed_loop_matrix(lin, g, "full")))
        disc = math.log(np.max(np.abs(np.linalg.eigvals(reference_loop(rig, g))))) / T
        assert discrete.analyse_discrete(lin, g).spectral_abscissa == pytest.approx(disc, rel=1e-7)
        gaps.append(abs(full - disc))
    assert all(b < a / 3 for a, b in zip(gaps, gaps[1:])), gaps     # at least O(T): 3x or more per quartering
    assert gaps[-1] < 0.005


def test_small_signal_simulation_decays_at_the_discrete_rate():
    """The nonlinear simulation (no quantisation) of a tiny impulse follows the sampled linear loop."""
    from tuner.sim.simulate import Step, controller_config, simulate

    rig = _paper()
    lin = linearise(operating_point(rig))
    g = Gains.from_vector(DESIGN)
    T = rig.controller.sample_time_s
    imp = 1e-7 * rig.balls[0].mass_kg        # Δż = 0.1 µm/s: z stays below 0.05 µm (small signal)
    n = 6000
    res = simulate(rig, controller_config(rig, g), steps=[Step("impulse", 0, imp, time_s=0.0)], duration_s=n * T,
                   quantise=False, record=True)
    z_sim = res.z[:, 0]
    Phi = reference_loop(rig, g)
    w = np.zeros(Phi.shape[0])
    w[1] = imp / rig.balls[0].mass_kg
    z_lin = np.empty(n)
    for k in range(n):
        w = Phi @ w
        z_lin[k] = w[0]           # simulate records z after the sample's flow: z[(k+1)T]
    assert np.max(np.abs(z_sim - z_lin)) < 1e-3 * np.max(np.abs(z_lin))
    # the modes fitted to the late simulated response (linear prediction, 1 ms steps over 0.1–0.6 s:
    # one real pole and two complex pairs remain) decay at the discrete model's rate, not the Padé one
    x = z_sim[int(0.1 / T) - 1:int(0.6 / T):10]
    order = 5
    A = np.column_stack([x[order - i - 1:len(x) - i - 1] for i in range(order)])
    c = np.linalg.lstsq(A, x[order:], rcond=None)[0]
    s = np.log(np.roots(np.concatenate([[1.0], -c])).astype(complex)) / (10 * T)
    fitted = -np.max(s.real)
    rate = -discrete.analyse_discrete(lin, g).spectral_abscissa
    assert fitted == pytest.approx(rate, rel=2e-3)
    assert abs(fitted - rate) < abs(fitted - 29.31) / 10


def test_discrete_needs_the_controller_section(paper_rig):
    rig = dataclasses.replace(paper_rig, controller=None)
    with pytest.raises(tuner.TunerInputError, match="controller"):
        discrete.discrete_basis(linearise(operating_point(rig)))


# ---------------------------------------------------------------- export and verify
BAD = (-3346.6788, -36.2736, 4150.599, 38.8959)   # stable on the Padé model, unstable sampled (found by sampling)


def test_bad_gains_are_stable_on_pade_but_not_sampled():
    rig = _paper()
    from tuner.analysis.stability import spectral_abscissa
    from tuner.model.closed_loop import closed_loop_matrix
    lin = linearise(operating_point(rig))
    g = Gains.from_vector(BAD)
    assert spectral_abscissa(np.linalg.eigvals(closed_loop_matrix(lin, g, "full"))) < 0
    assert np.max(np.abs(np.linalg.eigvals(reference_loop(rig, g)))) > 1


@pytest.fixture(scope="module")
def export_content():
    from tuner.export import build_export
    return build_export(_paper(), Gains.from_vector(DESIGN), timestamp="t")


def test_export_checks_and_records_the_sampled_loop(export_content, tmp_path):
    from tuner.export import verify_file, write_export
    rig = _paper()
    v = export_content["validation"]
    want = -math.log(np.max(np.abs(np.linalg.eigvals(reference_loop(rig, Gains.from_vector(DESIGN)))))) / 1e-4
    assert v["model"] == "discrete" and v["decay_rate_1_s"] == pytest.approx(want, rel=1e-8)
    assert export_content["stability_recheck"]["model"] == "discrete"
    import jsonschema
    jsonschema.validate(json.loads(json.dumps(export_content)),
                        json.loads((PROBLEMS.parent / "docs" / "export-schema.json").read_text()))
    path = tmp_path / "ctl.yaml"
    write_export(export_content, path)
    assert verify_file(path, rig=rig)["ok"]


def _with_gains(content, gains, recheck_model):
    import copy

    from tuner.export import _determined, canonical_checksum
    c = copy.deepcopy(content)
    for b, kp, kd in zip(c["balls"], gains[0::2], gains[1::2]):
        b["kp_rad_per_m"], b["kd_rad_s_per_m"] = kp, kd
    c["stability_recheck"] = _determined(_paper(), Gains.from_vector(gains), recheck_model)["stability_recheck"]
    del c["checksum"]
    c["checksum"] = {"algorithm": "sha256", "over": content["checksum"]["over"], "value": canonical_checksum(c)}
    return c


def test_verify_refuses_a_file_stable_on_pade_but_not_sampled(export_content, tmp_path):
    from tuner.export import ExportRefused, build_export, verify_file
    rig = _paper()
    with pytest.raises(ExportRefused, match="discrete"):
        build_export(rig, Gains.from_vector(BAD), timestamp="t")
    # a file in today's form: its own re-check (the w-polynomial, |z| < 1 − margin) refuses it
    new = tmp_path / "new.yaml"
    new.write_text(json.dumps(_with_gains(export_content, BAD, "discrete")))
    out = verify_file(new)
    assert not out["ok"] and any("stability re-check fails" in r and "|z|" in r for r in out["reasons"])
    # a file whose re-check is the Padé model (as written before): its own rule passes, the parameter file refuses
    old = tmp_path / "old.yaml"
    old.write_text(json.dumps(_with_gains(export_content, BAD, "full")))
    assert verify_file(old)["ok"]
    out = verify_file(old, rig=rig)
    assert not out["ok"] and any("sampled loop" in r for r in out["reasons"])
    # the good design in the old form still verifies against the parameter file
    good = tmp_path / "good.yaml"
    c = _with_gains(export_content, DESIGN, "full")
    good.write_text(json.dumps(c))
    assert verify_file(good, rig=rig)["ok"], verify_file(good, rig=rig)["reasons"]


# ---------------------------------------------------------------- bad input
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "tuner", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("old,new,key", [
    ("sample_time_s: 1.0e-4", "sample_time_s: 0", "sample_time_s"),
    ("sample_time_s: 1.0e-4", "sample_time_s: -1.0e-4", "sample_time_s"),
    ("computation_delay_samples: 1", "computation_delay_samples: 2", "computation_delay_samples"),
    ("computation_delay_samples: 1", "computation_delay_samples: 0.5", "computation_delay_samples"),
    ("computation_delay_samples: 1", "computation_delay_samples: -1", "computation_delay_samples"),
    ("derivative_filter_s: ", "derivative_filter_s: -1.0e-4 #", "derivative_filter_s"),
])
def test_bad_controller_section_is_one_line_exit_2(tmp_path, old, new, key):
    text = (PROBLEMS / "sun2018-decay.yaml").read_text()
    assert old in text
    p = tmp_path / "bad.yaml"
    p.write_text(text.replace(old, new, 1))
    out = _cli("check", p, "--gains=" + ",".join(map(str, DESIGN)), "--model", "discrete")
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in out.stderr


def test_model_discrete_without_a_controller_section_exits_2(tmp_path):
    import yaml
    data = yaml.safe_load((PROBLEMS / "sun2018-decay.yaml").read_text())
    del data["controller"]
    data.get("tuning", {}).pop("model", None)
    p = tmp_path / "noctl.yaml"
    p.write_text(yaml.safe_dump(data))
    for args in (("check", p, "--gains=" + ",".join(map(str, DESIGN))), ("tune", p), ("region", p)):
        out = _cli(*args, "--model", "discrete")
        assert out.returncode == 2, args
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and "controller" in lines[0] and "discrete" in lines[0], (args, out.stderr)


# ---------------------------------------------------------------- tuning: the z-plane regions per factor
def _z_of(factor, h):
    """z-plane roots of a frequency-scaled w-factor (σ-roots · h = u, z = (1 + u)/(1 − u))."""
    u = np.roots(factor).astype(complex) * h
    return (1 + u) / (1 - u)


@settings(max_examples=300)
@given(re=st.floats(-3, 3), im=st.floats(0, 3), re2=st.floats(-3, 3), real=st.booleans(),
       alpha=st.floats(-1, 2), zeta=st.floats(0.05, 0.95), h=st.sampled_from([1e-3, 0.05, 0.3, 0.6]))
def test_factor_conditions_are_the_z_plane_regions(re, im, re2, real, alpha, zeta, h):
    """Decay: exact for every factor; damping: exact for complex pairs, sufficient for real ones."""
    roots = np.array([re, re2]) if real else np.array([re + 1j * im, re - 1j * im])
    assume(np.all(np.abs(roots) > 1e-6) and np.all(np.abs(np.abs(roots * h) - 1) > 1e-6))
    f = list(np.real(np.poly(roots)))
    z = _z_of(f, h)
    T = 2 * h          # ω = 1
    cond = discrete.factor_conditions(f, h=h, alpha=alpha, zeta=zeta)
    decay_ok = bool(np.all(np.abs(z) < math.exp(-alpha * T)))
    margin = abs(np.max(np.abs(z)) - math.exp(-alpha * T))
    if margin > 1e-9:
        assert all(x > 0 for x in cond["decay"]) == decay_ok, (z, cond["decay"])
    s = np.log(z) / T
    zeta_true = float(np.min(-s.real / np.abs(s)))
    damp_ok = all(x >= 0 for x in cond["damping"])
    stable = bool(np.all(np.abs(z) < 1))
    if not real and im > 1e-6 and stable and abs(zeta_true - zeta) > 1e-6:
        assert damp_ok == (zeta_true >= zeta), (z, zeta_true, cond["damping"])
    if damp_ok and stable:
        assert zeta_true >= zeta - 1e-9            # never a false "meets the damping"
    lin_cond = discrete.factor_conditions([1.0, -re], h=h, alpha=alpha, zeta=zeta)
    zl = _z_of([1.0, -re], h)
    if abs(abs(zl[0]) - math.exp(-alpha * T)) > 1e-9:
        assert all(x > 0 for x in lin_cond["decay"]) == bool(abs(zl[0]) < math.exp(-alpha * T))


def test_tune_on_the_sampled_loop_beats_the_pade_design():
    """tune --model discrete: verified on an independent sampled loop, better there than the Padé design."""
    out = _cli("tune", PROBLEMS / "sun2018-decay.yaml", "--model", "discrete", "--no-simulate", "--starts", "4",
               "--json")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["status"] == "optimal" and rep["model"] == "discrete"
    rig = _paper()
    g = Gains.from_vector(rep["gains"])
    z = np.linalg.eigvals(reference_loop(rig, g))
    z = z[np.abs(z) > 1e-12]
    T = rig.controller.sample_time_s
    rate = -math.log(np.max(np.abs(z))) / T
    s = np.log(z) / T
    # the decay optimum crowds two pole pairs together (|z| within 5e-8 of each other): their moduli move by
    # ~1e-8 with the rounding of the two ZOH constructions, and the rate −ln|z|/T multiplies that by 1/T = 1e4,
    # so the two agree to ~3e-6 (scipy 1.17), not to 1e-6
    assert rate == pytest.approx(rep["decay_rate"], rel=1e-5)
    assert np.min(-s.real / np.abs(s)) >= 0.3 * (1 - 1e-6)
    pade = -math.log(np.max(np.abs(np.linalg.eigvals(reference_loop(rig, Gains.from_vector(DESIGN)))))) / T
    assert rate > pade + 0.5          # 28.94 against 27.83 1/s (the Padé design on the loop that runs)


def test_design_table_and_the_largest_sample_time():
    rig = _paper()
    g = Gains.from_vector(DESIGN)
    from tuner.report.discrete import design_table

    (row,) = design_table(rig, {"default": g})
    T = rig.controller.sample_time_s
    assert row["discrete"]["decay_rate_1_s"] == pytest.approx(
        -math.log(np.max(np.abs(np.linalg.eigvals(reference_loop(rig, g))))) / T, rel=1e-8)
    from tuner.model.closed_loop import closed_loop_matrix
    lam = np.linalg.eigvals(closed_loop_matrix(linearise(operating_point(rig)), g, "full"))
    assert row["full"]["decay_rate_1_s"] == pytest.approx(-np.max(lam.real), rel=1e-12)
    assert row["decay_difference_1_s"] < -1       # the Padé model overstates the decay of the loop that runs
    t_max = row["max_sample_time_s"]
    assert T < t_max < 1e-2
    for f, stable in ((0.999, True), (1.001, False)):
        z = np.linalg.eigvals(reference_loop(rig, g, T=f * t_max))
        assert bool(np.max(np.abs(z)) < 1) == stable


def test_gain_margins_of_the_sampled_loop():
    """L is linear in the gains, so k·L is the loop of the gains k·K: the margins bracket the independent loop's
    stability boundary."""
    rig = _paper()
    lin = linearise(operating_point(rig))
    g = Gains.from_vector(DESIGN)
    m = discrete.discrete_margins(lin, g)
    lo, hi = m["gain_margin"]
    for k, stable in ((lo * (1 - 1e-6), False), (lo * (1 + 1e-6), True), (hi * (1 - 1e-6), True),
                      (hi * (1 + 1e-6), False)):
        z = np.linalg.eigvals(reference_loop(rig, Gains.from_vector(k * np.asarray(DESIGN))))
        assert bool(np.max(np.abs(z)) < 1) == stable, k
    # Ms from the independent loop: the command enters through one row, so 1 + L(z) = det(zI − Φ(K))/det(zI − Φ(0))
    T = rig.controller.sample_time_s
    P1, P0 = reference_loop(rig, g), reference_loop(rig, Gains.from_vector(np.zeros(4)))
    w = np.linspace(1e-3, math.pi / T, 40000)[::50]
    w = np.union1d(w, np.linspace(80, 130, 4001))       # and densely around the crossover (≈ 105 rad/s)
    I = np.eye(P1.shape[0])
    S = [np.linalg.det(np.exp(1j * x * T) * I - P0) / np.linalg.det(np.exp(1j * x * T) * I - P1) for x in w]
    assert m["sensitivity_peak"] == pytest.approx(np.max(np.abs(S)), rel=2e-3)
    assert 0 < m["disk_margin"] < 1 and m["phase_margin_deg"] > 0


def test_zplane_plot_is_written(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    from tuner.report.discrete import plot_zplane
    rig = _paper()
    lin = linearise(operating_point(rig))
    out = plot_zplane(lin, {"default": Gains.from_vector(DESIGN)}, tmp_path / "z.png", min_decay=20.0,
                      min_damping=0.3)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------- ω_max: |s| ≤ ω_max mapped by s = ln(z)/T
@settings(max_examples=400)
@given(re=st.floats(-4, 4), im=st.floats(0, 4), re2=st.floats(-4, 4), real=st.booleans(),
       radius=st.floats(0.1, 6), h=st.sampled_from([1e-3, 0.05, 0.3, 0.6, 1.5]))
def test_natural_frequency_conditions_are_the_mapped_disc(re, im, re2, real, radius, h):
    """|ln z| ≤ ω_max T per factor: exact for complex pairs and positive real roots (either side of the change
    from one to the other), and a negative real z (|ln z| ≥ π) is refused."""
    roots = np.array([re, re2]) if real else np.array([re + 1j * im, re - 1j * im])
    u = roots * h
    assume(np.all(np.abs(np.abs(u) - 1) > 1e-6))
    f = list(np.real(np.poly(roots)))
    z = _z_of(f, h)
    R = 2 * h * radius            # ω_max T, ω = 1
    worst = float(np.max(np.abs(np.log(z.astype(complex)))))
    ok = all(x >= 0 for x in discrete.factor_conditions(f, h=h, radius=radius)["natural_frequency"])
    negative = bool(np.any((np.abs(z.imag) < 1e-6 * np.abs(z)) & (z.real < 0)))
    if negative:
        assume(abs(z[0] - z[1]) > 1e-6 * abs(z[0]))     # (a double negative root is the boundary 1 + cos φ = 0)
        assert not ok
    elif abs(worst - R) > 1e-7 * max(R, 1.0):
        assert ok == (worst <= R), (z, worst, R)
    zl = _z_of([1.0, -re], h)[0]
    lin_ok = all(x >= 0 for x in discrete.factor_conditions([1.0, -re], h=h, radius=radius)["natural_frequency"])
    if zl.real < 0:
        assert not lin_ok
    elif abs(abs(math.log(zl.real)) - R) > 1e-9:
        assert lin_ok == (abs(math.log(zl.real)) <= R)


def _one_ball_rig(tmp_path):
    """The paper's left ball alone, with no computation delay (so no pole near z = 0): 2 gains, 5 states."""
    import yaml
    data = yaml.safe_load((PROBLEMS / "sun2018-decay.yaml").read_text())
    data["balls"] = data["balls"][:1]
    data["controller"]["computation_delay_samples"] = 0
    p = tmp_path / "one.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _reference_poles(rig, K, strict=True):
    """z-poles of the independent loop for many gain vectors (Φ is affine in the gains), without the eigenvalues
    of its 2N non-minimal states: N + 1 at z = 0 (the held command, the previous measurements) and N − 1 copies
    of the filter pole a (see test_poles_equal_the_independent_sampled_loop). ``strict=False``: a genuine pole
    may be as near 0 as those (then one of them stands in for it)."""
    K = np.atleast_2d(K)
    n_k, N = K.shape[1], rig.n_balls
    base = reference_loop(rig, Gains.from_vector(np.zeros(n_k)))
    steps = np.array([reference_loop(rig, Gains.from_vector(np.eye(n_k)[k])) - base for k in range(n_k)])
    z = np.linalg.eigvals(base[None] + np.einsum("mk,kij->mij", K, steps))
    z = np.take_along_axis(z, np.argsort(np.abs(z), axis=1), axis=1)
    assert not strict or np.all(np.abs(z[:, :N + 1]) < 1e-9)
    z = z[:, N + 1:]
    c = rig.controller
    a = c.derivative_filter_s / (c.derivative_filter_s + c.sample_time_s)
    z = np.take_along_axis(z, np.argsort(np.abs(z - a), axis=1), axis=1)
    assert np.all(np.abs(z[:, :N - 1] - a) < 1e-6)
    return z[:, N - 1:]


@pytest.mark.slow
def test_tune_with_max_natural_frequency_on_the_sampled_loop(tmp_path):
    """ω_max = 250 rad/s below the free optimum's 320: met by every z-pole (|ln z|/T of an independent loop), active,
    and no point of a grid over the whole gain box (log-spaced, then refined) is feasible and better."""
    path = _one_ball_rig(tmp_path)
    free = json.loads(_cli("tune", path, "--model", "discrete", "--no-simulate", "--starts", "4", "--json").stdout)
    out = _cli("tune", path, "--model", "discrete", "--no-simulate", "--starts", "4", "--json",
               "--max-natural-frequency", "250")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["status"] == "optimal" and rep["spec"]["max_natural_frequency_rad_s"] == 250
    rig = tuner.load_rig(path)
    T = rig.controller.sample_time_s
    s_free = np.log(_reference_poles(rig, np.array(free["gains"])).astype(complex)) / T
    assert np.max(np.abs(s_free)) > 300                     # the bound is needed
    s = np.log(_reference_poles(rig, np.array(rep["gains"]))[0].astype(complex)) / T
    assert np.max(np.abs(s)) <= 250 * (1 + 1e-6)
    assert np.max(np.abs(s)) >= 250 * (1 - 1e-4)           # and active
    assert rep["max_natural_frequency_rad_s"] == pytest.approx(np.max(np.abs(s)), rel=1e-8)
    assert rep["decay_rate"] == pytest.approx(-np.max(s.real), rel=1e-8)
    assert rep["decay_rate"] < free["decay_rate"] - 1

    lin = linearise(operating_point(rig))
    ratio = float(lin.b[0] / lin.a[0])

    def value(K):
        s = np.log(_reference_poles(rig, K).astype(complex)) / T
        decay = -np.max(s.real, axis=1)
        feasible = ((decay > 0) & (np.min(-s.real / np.abs(s), axis=1) >= 0.3) & (np.max(np.abs(s), axis=1) <= 250)
                    & (np.abs(ratio * K[:, 0] / (1 - ratio * K[:, 0])) <= 50)
                    & (np.abs(K[:, 0]) <= 2e5) & (np.abs(K[:, 1]) <= 4e3))
        return np.where(feasible, decay, -np.inf)

    def axis(hi, n):
        side = np.logspace(-2, math.log10(hi), n)
        return np.concatenate([-side[::-1], [0.0], side])

    kp, kd = np.meshgrid(axis(2e5, 300), axis(4e3, 300), indexing="ij")
    K = np.stack([kp.ravel(), kd.ravel()], axis=1)
    v = value(K)
    best = K[int(np.argmax(v))]
    assert np.isfinite(v.max())
    for it in range(5):
        g = np.linspace(-1, 1, 161)
        span = np.abs(best) * 0.2 / 3 ** it
        kp, kd = np.meshgrid(best[0] + span[0] * g, best[1] + span[1] * g, indexing="ij")
        K = np.stack([kp.ravel(), kd.ravel()], axis=1)
        v = value(K)
        best = K[int(np.argmax(v))]
    assert v.max() <= rep["decay_rate"] * (1 + 1e-4)
    assert v.max() >= rep["decay_rate"] * (1 - 1e-2)       # the grid reached the optimum's neighbourhood


def test_max_natural_frequency_on_the_sampled_loop_is_no_longer_refused(tmp_path):
    path = _one_ball_rig(tmp_path)
    out = _cli("tune", path, "--model", "discrete", "--no-simulate", "--starts", "2", "--json",
               "--max-natural-frequency", "300")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["status"] == "optimal" and rep["max_natural_frequency_rad_s"] <= 300 * (1 + 1e-6)
    for bad in ("0", "-250", "nan"):
        out = _cli("tune", path, "--model", "discrete", "--no-simulate", "--max-natural-frequency=" + bad)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, (bad, out.stderr)
        assert "max_natural_frequency" in out.stderr


# ---------------------------------------------------------------- check: the hints of the sampled loop
def _check_json(gains):
    out = _cli("check", PROBLEMS / "sun2018.yaml", "--gains=" + ",".join(map(str, gains)), "--json")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["model"] == "discrete"          # the default with a controller section
    return rep


def _stable_ref(rig, gains, T=None):
    return bool(np.max(np.abs(np.linalg.eigvals(reference_loop(rig, Gains.from_vector(gains), T=T)))) < 1)


def test_check_hints_when_sampling_destabilises():
    """BAD: stable on the Padé model, not sampled. The hints say so and give the largest sample time it
    tolerates, bracketed by the independent loop."""
    from tuner.model.closed_loop import closed_loop_matrix
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    rep = _check_json(BAD)
    assert not rep["stable"] and not _stable_ref(rig, BAD)
    lin = linearise(operating_point(rig))
    pade = float(np.max(np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(BAD), "full")).real))
    assert pade < 0 and rep["full_model"]["stable"] is True
    assert rep["full_model"]["spectral_abscissa_1_s"] == pytest.approx(pade, rel=1e-6)
    assert any("full model" in a and "calls these gains stable" in a for a in rep["advice"])
    t_max = rep["max_sample_time_s"]
    T = rig.controller.sample_time_s
    assert 0.9 * T < t_max < T
    assert _stable_ref(rig, BAD, T=0.999 * t_max) and not _stable_ref(rig, BAD, T=1.001 * t_max)
    assert any(f"{t_max:.4g} s only" in a and "sample faster" in a for a in rep["advice"])
    # the failed w-plane condition is named, as the continuous models name theirs
    failed = [c["name"] for c in rep["conditions"] if not c["ok"]]
    assert failed and all(any(a.startswith(f"{n} = ") for a in rep["advice"]) for n in failed)


def test_check_hints_when_the_gains_are_wrong_whatever_the_sample_time():
    """kp1 of the wrong sign: the ideal-actuator conditions that fail (as `check --model full` prints them),
    unstable on full too, and at every sample time."""
    gains = (-DESIGN[0],) + DESIGN[1:]
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    rep = _check_json(gains)
    assert not rep["stable"] and not _stable_ref(rig, gains)
    full = json.loads(_cli("check", PROBLEMS / "sun2018.yaml", "--gains=" + ",".join(map(str, gains)),
                           "--model", "full", "--json").stdout)
    ideal_lines = [a for a in full["advice"] if "ideal-model value" in a]
    assert ideal_lines and all(a in rep["advice"] for a in ideal_lines)
    assert rep["full_model"]["stable"] is False and full["stable"] is False
    assert rep["max_sample_time_s"] is None
    for T in (1e-7, 1e-6, 1e-5):
        assert not _stable_ref(rig, gains, T=T)
    assert any("also at a sample time of 1e-07 s" in a and "change the gains" in a for a in rep["advice"])


def test_check_hints_for_stable_gains():
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    rep = _check_json(DESIGN)
    assert rep["stable"] and rep["full_model"]["stable"] is True
    t_max = rep["max_sample_time_s"]
    assert _stable_ref(rig, DESIGN, T=0.999 * t_max) and not _stable_ref(rig, DESIGN, T=1.001 * t_max)
    assert any(f"largest sample time these gains tolerate is {t_max:.4g} s" in a for a in rep["advice"])


def test_max_natural_frequency_out_of_reach_is_proved_infeasible():
    """With the one-sample delay a pole stays near z = 0: the product of the poles (det Φ, affine in the gains)
    is small over the whole gain box, so a low ω_max is infeasible, with the proof; checked on the corners of
    the box with the independent loop's poles."""
    rig = _paper()
    T = rig.controller.sample_time_s
    kb = np.tile([2e5, 4e3], 2)                   # the file's gain box
    corners = np.array([[sk * b for sk, b in zip(signs, kb)] for signs in itertools.product((-1, 1), repeat=4)])
    prod = np.abs(np.prod(_reference_poles(rig, corners, strict=False), axis=1))
    most, n = discrete.pole_product_bound(linearise(operating_point(rig)), 2e5, 4e3)
    assert n == 8 and most == pytest.approx(np.max(prod), rel=1e-6)
    inside = np.random.default_rng(5).uniform(-1, 1, (200, 4)) * kb
    assert np.all(np.abs(np.prod(_reference_poles(rig, inside, strict=False), axis=1)) <= most * (1 + 1e-9))
    w_max = 500.0
    assert most < math.exp(-n * w_max * T)
    out = _cli("tune", PROBLEMS / "sun2018-decay.yaml", "--model", "discrete", "--no-simulate", "--starts", "2",
               "--max-natural-frequency", str(w_max), "--json")
    assert out.returncode == 3, out.stderr
    rep = json.loads(out.stdout)
    assert rep["status"] == "infeasible" and rep["proof"] is True
    assert rep["certificate"]["max_abs_pole_product"] == pytest.approx(most, rel=1e-9)
    assert "det Phi(K)" in rep["reason"]


def test_natural_frequency_conditions_are_smooth_where_roots_turn_complex():
    """The NLP's entries (CasADi) equal the numpy ones and have finite derivatives that match finite differences
    through b² = 4c (a double real root turning into a complex pair) and at a negative real pair."""
    import casadi as ca
    b, c = ca.SX.sym("b"), ca.SX.sym("c")
    h, radius = 0.05, 3.0
    e = ca.vertcat(*discrete.factor_conditions([1.0, b, c], h=h, radius=radius, ops=ca)["natural_frequency"])
    F = ca.Function("F", [b, c], [e, ca.jacobian(e, ca.vertcat(b, c))])
    for bb, cc in [(2.0, 1.0), (2.0, 1.0 + 1e-12), (2.0, 1.0 - 1e-12), (3.0, 2.25), (1.0, 5.0), (4.0, 1.0),
                   (-90.0, 2000.0)]:
        val, jac = (np.array(x) for x in F(bb, cc))
        assert np.all(np.isfinite(val)) and np.all(np.isfinite(jac)), (bb, cc)
        np.testing.assert_allclose(val.ravel(), discrete.factor_conditions([1.0, bb, cc], h=h, radius=radius)
                                   ["natural_frequency"], rtol=1e-12, atol=1e-12)
        d = 1e-6
        fd = np.column_stack([(np.array(F(bb + d, cc)[0]) - np.array(F(bb - d, cc)[0])).ravel() / (2 * d),
                              (np.array(F(bb, cc + d)[0]) - np.array(F(bb, cc - d)[0])).ravel() / (2 * d)])
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6)
