"""The committed results/ still hold (regenerate with `python scripts/make_results.py`).

Every Markdown file and the README's findings block must be what the script renders from the
committed JSON; every committed JSON file is checked against a fresh computation: cheap parts
fully, expensive parts (multi-start tunings, bisections, Monte Carlo) at the committed gains,
with the full recomputation marked slow.
"""
from __future__ import annotations

import importlib.util
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tuner.analysis.conditioning import model_tolerances

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
PROBLEMS = ROOT / "problems"


def _script():
    spec = importlib.util.spec_from_file_location("make_results", ROOT / "scripts" / "make_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


mr = _script()



@pytest.fixture(scope="module")
def paper_rig():
    """The results are computed on problems/sun2018.yaml itself (conftest's paper_rig is sun2018-decay.yaml)."""
    import tuner
    return tuner.load_rig(PROBLEMS / "sun2018.yaml")

def _load(name):
    return json.loads((RESULTS / "sun2018" / f"{name}.json").read_text())


# ---------------------------------------------------------------- rendered, not typed
def test_every_committed_json_file_is_checked_here():
    assert {p.stem for p in (RESULTS / "sun2018").glob("*.json")} == set(mr.NAMES) | {"conditioning"}  # its own test
    assert {p.name for p in (RESULTS / "rig-as-built").glob("*.json")} == {"startup.json", "calibration.json",
                                                                         "calibration-plan.json",
                                                                         "robust.json", "truth.json",
                                                                         "procedure.json",  # below
                                                                         "start-from-stops.json"}  # test_liftoff


def test_markdown_is_rendered_from_the_committed_json():
    J = mr.load_json(RESULTS)
    for name, text in mr.render_all(J).items():
        assert (RESULTS / "sun2018" / name).read_text() == text, f"{name}: rerun scripts/make_results.py --render-only"
    assert (RESULTS / "README.md").read_text() == mr.render_results_readme(J)


def test_readme_findings_block_is_rendered_from_the_committed_json():
    text = (ROOT / "README.md").read_text()
    start, end = text.index(mr.MARKERS[0]), text.index(mr.MARKERS[1]) + len(mr.MARKERS[1])
    assert text[start:end] == mr.readme_block(mr.load_json(RESULTS))


def test_renderers_follow_the_json():
    """A changed number in the JSON changes the rendered text (nothing is typed into the prose)."""
    J = mr.load_json(RESULTS)
    before = mr.render_findings(J)
    J["simulation"]["monte_carlo"]["tight"]["levitated_fraction"] = 0.123456
    f = J["simulation"]["static_sensitivity_floors"][0]
    f["floor"] = 98.7654
    after = mr.render_findings(J)
    assert after != before and "12.3 %" in after and "98.8" in after


def test_unknown_tune_statuses_are_rendered_as_they_come():
    J = mr.load_json(RESULTS)
    d = J["tuning"]["designs"]["robust-zeta0.5"]
    d.update(status="no_solution_found", cli_status="no_solution_found", gains=None, reason="budget spent")
    assert "**no_solution_found**" in mr.render_tuning(J["tuning"])
    J["tuning"]["three_balls"]["cli_status"] = "time_limit"
    assert "`time_limit`" in mr.render_findings(J)
    fd = J["tuning"]["designs"]["full-default"]
    fd.update(status="solver_failure", cli_status="solver_failure", gains=None, reason="IPOPT: restoration failed")
    J["simulation"]["experiments"]["sun2018"] = {"status": "solver_failure", "reason": "IPOPT: restoration failed",
                                                 "spec": fd["spec"]}
    J["simulation"]["monte_carlo"] = {}
    J["robustness"]["noise_check"] = None
    texts = mr.render_all(J)
    assert "`solver_failure`" in mr.render_findings(J) and "**solver_failure**" in texts["tuning.md"]
    assert "no design (solver_failure: IPOPT: restoration failed)" in texts["simulation.md"]


# ---------------------------------------------------------------- coefficients.json, published-gains.json
def test_coefficients_still_hold():
    committed = _load("coefficients")
    fresh = json.loads(json.dumps(mr.coefficients(PROBLEMS)))
    for at in ("stated", "equilibrium"):
        for k in ("a21", "a43", "b1", "b2"):
            assert fresh[at][k] == pytest.approx(committed[at][k], rel=1e-9)
    assert fresh["reproduced_at_stated"] == committed["reproduced_at_stated"]
    assert fresh["two_g_cot_theta0"] == pytest.approx(2 * 9.81 / math.tan(math.radians(40)), rel=1e-3)
    for k, v in committed["printed"].items():           # the reproduction itself, to printed precision
        assert committed["stated"][k] == pytest.approx(v, abs=0.05)


def test_published_gain_audit_still_holds():
    committed = _load("published-gains")
    fresh = json.loads(json.dumps(mr.published_audit(PROBLEMS)))
    assert fresh["any_stable"] is committed["any_stable"] is False
    assert len(fresh["rows"]) == len(committed["rows"])
    for old, new in zip(committed["rows"], fresh["rows"]):
        assert (old["reading"], old["at"], old["model"], old["stable"]) == \
               (new["reading"], new["at"], new["model"], new["stable"])
        assert new["spectral_abscissa_1_s"] == pytest.approx(old["spectral_abscissa_1_s"], rel=1e-6)
        assert new["eigenvalues_agree"]
    assert fresh["eq29_kd2_boundary_at_published_kd1"] == pytest.approx(committed["eq29_kd2_boundary_at_published_kd1"])


def test_published_gains_in_deg_per_m_have_an_unstable_complex_pair(paper_rig):
    """Independent: numpy eigenvalues of the ideal closed loop at the stated gaps, gains read in deg/m."""
    from tuner.model.plant import linearise, operating_point
    lin = linearise(operating_point(paper_rig, "stated"))
    K = np.array(mr.PUBLISHED) * math.pi / 180
    lam = np.linalg.eigvals(lin.A - lin.B @ K[None, :])
    worst = lam[np.argmax(lam.real)]
    row = mr._row(_load("published-gains"), "deg/m (angle in degrees)")
    assert abs(worst.imag) > 1 and worst.real == pytest.approx(row["spectral_abscissa_1_s"], rel=1e-6)
    assert "complex pair" in mr._unstable_poles(row["poles_1_s"])


# ---------------------------------------------------------------- paper-audit.json
def test_paper_audit_verdicts_still_hold():
    committed = _load("paper-audit")
    fresh = json.loads(json.dumps(mr.paper_audit(PROBLEMS, n_rigs=committed["rigs"],
                                                 per_rig=committed["samples_per_rig"] // 2, seed=committed["seed"])))
    for name, s in committed["statements"].items():
        f = fresh["statements"][name]
        for k in ("necessary", "sufficient", "exact_is_necessary"):
            assert f[k] == s[k], (name, k)
        for k in ("violated_by_stable", "agrees_with_exact", "disagrees_with_exact"):   # boundary round-off
            assert f[k] == pytest.approx(s[k], abs=5), (name, k)
    assert fresh["symbolic"] == committed["symbolic"]
    assert fresh["sign_rule"]["smaller_a_ball_negative_fails_on_rigs"] == 0
    assert fresh["sign_rule"]["lighter_ball_negative_fails_on_rigs"] == \
        pytest.approx(committed["sign_rule"]["lighter_ball_negative_fails_on_rigs"], abs=2)


def _dc_offset_sensitivity(lin, g, model):
    """S[j, i]: steady displacement of ball j per metre of offset on sensor i, from the assembled closed loop
    (the offset enters wherever z_i enters the control law: the column of z_i with kp_i, kd_i minus that
    column without them), solved with numpy. Independent of the closed-form b/a formula."""
    from tuner.model.closed_loop import Gains, closed_loop_matrix

    A = closed_loop_matrix(lin, g, model)
    S = np.zeros((lin.n_balls, lin.n_balls))
    for i in range(lin.n_balls):
        v = g.vector.copy()
        v[2 * i:2 * i + 2] = 0.0
        col = A[:, 2 * i] - closed_loop_matrix(lin, Gains.from_vector(v), model)[:, 2 * i]
        S[:, i] = np.linalg.solve(A, -col)[0:2 * lin.n_balls:2]
    return S


def _noise_rms_by_simulation(rig, g):
    """RMS of the angle command for uniform quantisation noise on every sensor, by running the controller."""
    from tuner.rigside.controller import ControllerConfig, RigController

    c, q = rig.controller, rig.sensor.resolution_m
    n = rig.n_balls
    cfg = ControllerConfig(c.sample_time_s, g.kp, g.kd, c.derivative_filter_s, 0, (2e-3,) * n, 0.7, (-9, 9))
    ctl, rng = RigController(cfg, trials=200), np.random.default_rng(0)
    return float(np.std(np.array([ctl.step(2e-3 + rng.uniform(-q / 2, q / 2, (200, n))) for _ in range(3000)])[500:]))


def test_eq20_verdict_by_an_independent_determinant():
    """The controllability determinant by numpy at random damped points, against the committed verdict."""
    e20 = _load("paper-audit")["symbolic"]["eq20"]
    rng = np.random.default_rng(1)

    def dets(a21, a22, a43, a44, b1=1.3, b2=0.7):
        A = np.array([[0, 1, 0, 0], [a21, a22, 0, 0], [0, 0, 0, 1], [0, 0, a43, a44]], float)
        B = np.array([0, b1, 0, b2], float)
        P = np.column_stack([B, A @ B, A @ A @ B, A @ A @ A @ B])
        printed = ((a43 - a21) ** 2 + (a21 * a44 + a22 * a43) * (a44 - a22)) * b1 ** 2 * b2 ** 2
        return np.linalg.det(P), printed
    a21, a43 = rng.uniform(1, 5, 2)
    for key, (a22, a44) in {"exact_when_a22_eq_a44": (-0.8, -0.8), "exact_when_ball1_undamped": (0.0, -0.9),
                            "exact_when_ball2_undamped": (-0.9, 0.0)}.items():
        true, printed = dets(a21, a22, a43, a44)
        assert math.isclose(true, printed, rel_tol=1e-9, abs_tol=1e-12) == e20[key], key
    assert not e20["holds"]


# ---------------------------------------------------------------- tuning.json
def test_committed_tuned_designs_still_verify(paper_rig):
    """Every committed design meets every bound of its spec, from eigenvalues computed here with numpy:
    the gain box, α ≥ α_min, ζ ≥ ζ_min, |λ| ≤ ω_max, S ≤ S_max, the disk margin and the noise where given
    (robust designs: ζ and α on every vertex), and its committed metrics are those eigenvalues'."""
    import control

    from tuner.analysis.robustness import loop_transfer
    from tuner.model.closed_loop import Gains, closed_loop_matrix
    from tuner.model.plant import linearise, operating_point
    from tuner.tuning import problem_from_rig

    def poles(lin, g, model):
        if model == "discrete":        # the sampled loop: its z-plane eigenvalues, mapped by s = ln(z)/T
            from tuner.model.discrete import closed_loop_matrix as phi
            T = lin.rig.controller.sample_time_s
            return np.log(np.linalg.eigvals(phi(lin, g)).astype(complex)) / T
        return np.linalg.eigvals(closed_loop_matrix(lin, g, model))

    committed = _load("tuning")
    checked = set()
    for name, d in committed["designs"].items():
        spec = d["spec"]
        if not d["gains"]:
            assert d["status"] != "optimal" and d["reason"], name
            continue
        model, g = spec["model"], Gains.from_vector(d["gains"])
        lin = linearise(operating_point(mr.rig_of(paper_rig, d), spec["at"]))
        lam = poles(lin, g, model)
        alpha, zeta, wn = -np.max(lam.real), np.min(-lam.real / np.abs(lam)), np.max(np.abs(lam))
        # (the sampled loop's DC gain is the continuous loop's: the hold and the filter keep DC)
        S = np.max(np.abs(_dc_offset_sensitivity(lin, g, "full" if model == "discrete" else model)))
        tol = 1e-6
        # how far these figures may move between machines: measured from the conditioning of the closed loop (a
        # design at a structural limit has a near-multiple pole, which another BLAS kernel moves by ~1e-5)
        ft = model_tolerances(lin, g, model)
        assert np.all(np.abs(g.kp) <= spec["kp_bound_rad_per_m"])
        assert np.all(np.abs(g.kd) <= spec["kd_bound_rad_s_per_m"])
        assert alpha > 0 and alpha >= spec["min_decay_1_s"] * (1 - tol) - ft.decay_rate, (name, alpha)
        assert zeta >= spec["min_damping"] - tol - ft.min_damping, (name, zeta)
        checked |= {"box", "alpha", "zeta"}
        if spec["max_natural_frequency_rad_s"] is not None:
            assert wn <= spec["max_natural_frequency_rad_s"] * (1 + tol) + float(np.max(ft.poles)), (name, wn)
            checked.add("omega_max")
        if spec["max_static_sensitivity"] is not None:
            assert S <= spec["max_static_sensitivity"] * (1 + tol), (name, S)
            checked.add("S")
        if spec["min_disk_margin"] is not None:
            L = control.tf(*loop_transfer(lin, g, model))
            assert float(control.disk_margins(L, np.logspace(-1, 5, 20000))[0]) >= spec["min_disk_margin"] * (1 - 2e-3)
            checked.add("disk_margin")
        if spec["max_noise_angle_rms_rad"] is not None:
            assert _noise_rms_by_simulation(paper_rig, g) <= spec["max_noise_angle_rms_rad"] * 1.02
            checked.add("noise")
        # the committed metrics are these eigenvalues' (and this S)
        assert d["decay_rate"] == pytest.approx(alpha, rel=1e-9, abs=ft.decay_rate), name
        assert d["min_damping"] == pytest.approx(zeta, rel=1e-9, abs=ft.min_damping), name
        assert d["max_natural_frequency_rad_s"] == pytest.approx(wn, rel=1e-9, abs=float(np.max(ft.poles))), name
        assert d["static_sensitivity"] == pytest.approx(S, rel=1e-6), name
        if spec["objective"] == "robust":
            prob = problem_from_rig(paper_rig, model=model, objective="robust", min_damping=spec["min_damping"],
                                    min_decay=spec["min_decay_1_s"], max_static_sensitivity=math.inf)
            vertex = [poles(v, g, model) for v in prob.plants()[1:]]
            assert len(vertex) == 2 ** 3
            worst = min(np.min(-p.real / np.abs(p)) for p in vertex)
            assert worst >= spec["min_damping"] - tol, (name, worst)
            assert min(-np.max(p.real) for p in vertex) >= spec["min_decay_1_s"] * (1 - tol)
            assert d["worst_vertex"]["min_damping"] == pytest.approx(worst, rel=1e-6)
            checked.add("vertices")
    assert checked >= {"box", "alpha", "zeta", "omega_max", "S", "vertices"}, checked


def _check_nonlinear(paper_rig, names):
    from tuner.model.closed_loop import Gains
    from tuner.sim.validation import validate_design

    designs = _load("tuning")["designs"]
    for name in names:
        d = designs[name]
        if not d.get("simulation"):
            assert d["cli_status"] == d["status"], name
            continue
        v = validate_design(mr.rig_of(paper_rig, d), Gains.from_vector(d["gains"]))
        assert v["passed"] == d["simulation"]["passed"], name
        assert d["cli_status"] == ("optimal" if v["passed"] else "verification_failed"), name


def test_committed_nonlinear_checks_and_cli_statuses_still_hold(paper_rig):
    """validate_design at the committed gains gives the committed verdict, hence the committed CLI status:
    one design that fails, one that passes, and every design without a simulation."""
    designs = _load("tuning")["designs"]
    _check_nonlinear(paper_rig, ["decay-zeta0.5", "full-default"] + [n for n, d in designs.items()
                                                                      if not d.get("simulation")])


@pytest.mark.slow
def test_every_committed_nonlinear_check_still_holds(paper_rig):
    _check_nonlinear(paper_rig, list(_load("tuning")["designs"]))


def test_cli_status_is_what_tune_with_simulation_reports(paper_rig):
    """The script's cli_status against tune(simulate=True), the CLI's own path, on a cheap design."""
    from tuner.tuning import problem_from_rig, tune

    prob = problem_from_rig(paper_rig, starts=2, **mr.TUNED_DESIGNS["decay-zeta0.5"])
    with_sim = tune(prob, simulate=True)
    without = tune(prob, simulate=False)
    from tuner.sim.validation import validate_design
    assert mr.cli_status(without, validate_design(paper_rig, without.gains)) == with_sim.status
    assert with_sim.status == _load("tuning")["designs"]["decay-zeta0.5"]["cli_status"]


def test_decay_design_is_reproduced(paper_rig):
    from tuner.tuning import problem_from_rig, tune

    committed = _load("tuning")["designs"]["decay-zeta0.5"]
    res = tune(problem_from_rig(paper_rig, model="servo", objective="decay", min_damping=0.5, starts=2,
                                max_static_sensitivity=math.inf), simulate=False)
    # at the structural limit (a near-triple pole pair: eigenvalues good to ~1e-5 relative)
    assert res.metrics["decay_rate_1_s"] == pytest.approx(committed["decay_rate"], rel=1e-4)


def test_servo_pole_sum_is_kd3_over_j(paper_rig):
    t = _load("tuning")
    sv = paper_rig.servo
    assert t["servo_pole_sum_1_s"] == pytest.approx(sv.kd3_N_m_s_per_rad / sv.inertia_kg_m2, rel=1e-9)


# ---------------------------------------------------------------- simulation.json
def test_one_committed_simulation_is_reproduced(paper_rig):
    """The first row of the sun2018 table, simulated again at the committed gains."""
    s = _load("simulation")
    e = s["experiments"]["sun2018"]
    row = e["rows"][0]
    rep = mr._simulate_cli(PROBLEMS / "sun2018.yaml", e["gains"], f"{row['kind']}:{row['ball']}:{row['value_m']!r}",
                           tau=e.get("derivative_filter_s"))
    assert rep["levitated"] == row["levitated"] and rep["failure"] == row["failure"]
    for b, v in row["final_displacement_m"].items():     # deterministic run: tolerance for BLAS round-off only
        assert rep["final_displacement_m"][b] == pytest.approx(v, rel=1e-6, abs=1e-10)
        assert rep["linear_final_displacement_m"][b] == pytest.approx(row["linear_final_displacement_m"][b], rel=1e-9)


def test_one_committed_filter_study_row_is_reproduced(paper_rig):
    from tuner.analysis.stability import analyse
    from tuner.model.closed_loop import Gains
    from tuner.model.plant import linearise, operating_point
    from tuner.sim.simulate import controller_config, simulate

    f = _load("simulation")["filter_study"][-1]
    rr = paper_rig.replace(controller=replace(paper_rig.controller, derivative_filter_s=f["tau_s"]))
    g = Gains.from_vector(f["gains"])
    r = simulate(rr, controller_config(rr, g), duration_s=_load("simulation")["duration_s"])
    assert bool(r.levitated[0]) == f["levitated_at_rest_with_quantisation"] and r.failure[0] == f["failure"]
    assert float(r.saturation_time_s[0]) == pytest.approx(f["servo_saturation_time_s"], abs=1e-9)
    assert analyse(linearise(operating_point(rr)), g, "full").stable == f["linear_full_model_stable"]


def test_sensitivity_floor_designs_meet_their_specs(paper_rig):
    """Each committed floor: its design meets ζ ≥ ζ_min, α > 0 by numpy eigenvalues, with S = the floor."""
    from tuner.model.closed_loop import Gains, closed_loop_matrix
    from tuner.model.plant import linearise, operating_point
    from tuner.tuning.problem import static_sensitivity

    floors = _load("simulation")["static_sensitivity_floors"]
    assert floors and all(f["floor"] is not None for f in floors)
    for f in floors:
        rr = paper_rig.replace(controller=replace(paper_rig.controller, derivative_filter_s=f["derivative_filter_s"]))
        lin = linearise(operating_point(rr))
        g = Gains.from_vector(f["gains"])
        if f["model"] == "discrete":      # the sampled loop's z-plane eigenvalues, mapped by s = ln(z)/T
            from tuner.model.discrete import closed_loop_matrix as phi
            lam = np.log(np.linalg.eigvals(phi(lin, g)).astype(complex)) / rr.controller.sample_time_s
        else:
            lam = np.linalg.eigvals(closed_loop_matrix(lin, g, f["model"]))
        assert lam.real.max() < 0
        # ζ sits on its bound, at a near-multiple pole pair: the tolerance follows the closed loop's conditioning
        ft = model_tolerances(lin, g, f["model"])
        assert np.min(-lam.real / np.abs(lam)) >= f["min_damping"] - 1e-6 - ft.min_damping
        assert np.max(np.abs(static_sensitivity(lin, g))) == pytest.approx(f["floor"], rel=1e-9)
        lo, hi = f["bracket"]
        assert lo < hi <= lo * (1 + f["rel_tol"]) and f["floor"] <= hi * (1 + 1e-6)


@pytest.mark.slow
def test_sensitivity_floor_of_the_file_spec_is_reproduced(paper_rig):
    f = _load("simulation")["static_sensitivity_floors"][0]
    fresh = mr.sensitivity_floor(paper_rig, f["model"], f["min_damping"], upper=4 * 50.0, starts=f["starts"],
                                 rel_tol=f["rel_tol"])
    assert fresh["floor"] == pytest.approx(f["floor"], rel=0.05)


@pytest.mark.slow
def test_monte_carlo_is_reproduced_at_the_committed_gains(paper_rig):
    from tuner.model.closed_loop import Gains
    from tuner.sim.simulate import controller_config, monte_carlo

    s = _load("simulation")
    g = Gains.from_vector(s["experiments"]["sun2018"]["gains"])
    rig = mr.rig_of(paper_rig, s["experiments"]["sun2018"])
    for label, mc in s["monte_carlo"].items():
        box = replace(rig.uncertainty, **{f"{k}_rel": v for k, v in mc["box_rel"].items()})
        fresh = monte_carlo(rig.replace(uncertainty=box), controller_config(rig, g), mc["trials"],
                            seed=mc["seed"], duration_s=s["duration_s"])
        assert fresh["levitated_fraction"] == pytest.approx(mc["levitated_fraction"], abs=0.005), label


# ---------------------------------------------------------------- robustness.json
def test_committed_robustness_numbers_still_hold(paper_rig):
    from tuner.analysis.robustness import margins, noise_angle_rms
    from tuner.model.closed_loop import Gains
    from tuner.model.plant import linearise, operating_point
    from tuner.tuning.problem import metrics

    committed = _load("robustness")
    tuned = _load("tuning")["designs"]
    for row in committed["rows"]:
        gv = mr.PUBLISHED if row["design"] == "published" else tuned[row["design"]]["gains"]
        g = Gains.from_vector(gv)
        rig = mr.rig_of(paper_rig, row)
        lin = linearise(operating_point(rig))
        m = metrics(lin, g, row["model"])
        ft = model_tolerances(lin, g, row["model"])        # a near-multiple pole: see the tuned designs' test
        assert m["decay_rate_1_s"] == pytest.approx(row["decay_rate_1_s"], rel=1e-9, abs=ft.decay_rate)
        assert m["static_sensitivity"] == pytest.approx(row["static_sensitivity"], rel=1e-9)
        assert noise_angle_rms(rig, g)["value_rad"] == pytest.approx(row["noise_angle_rms_rad"], rel=1e-6)
        if row["margins"]["disk_margin"] is None:
            continue
        mg = margins(lin, g, row["model"])
        assert mg["disk_margin"] == pytest.approx(row["margins"]["disk_margin"], rel=1e-6)
        assert mg["phase_margin_deg"] == pytest.approx(row["margins"]["phase_margin_deg"], rel=1e-6)


def test_results_generation_is_not_part_of_the_installed_package():
    """The package never looks for a checkout: results generation lives in scripts/, with explicit paths."""
    import importlib.util as iu
    assert iu.find_spec("tuner.results") is None
    assert mr.CHECKOUT == ROOT
    args = ["--problems", str(PROBLEMS), "--out", "/nonexistent-out", "--readme", "", "--render-only"]
    with pytest.raises(FileNotFoundError, match="nonexistent-out"):
        mr.main(args)


# ---------------------------------------------------------------- results/rig-as-built (tuner startup)
def _startup_json() -> dict:
    return json.loads((RESULTS / "rig-as-built" / "startup.json").read_text())


def test_startup_markdown_is_rendered_from_its_json():
    from tuner.report.startup import render_markdown

    J = _startup_json()
    assert (RESULTS / "rig-as-built" / "startup.md").read_text() == render_markdown(J, J["command"])


def test_startup_analytic_numbers_still_hold():
    """The analytic bound is elementwise arithmetic (no BLAS, no solver): recomputed, every count equal and every
    number to 1e-9 relative; the largest scales are bisections of a function with slope about 2.4 at the edge,
    so they follow at 1e-8."""
    from tuner.report.startup import startup_report

    J = _startup_json()
    rep = startup_report(ROOT / J["params"], rigs=J["draws"]["rigs"], seed=J["draws"]["seed"],
                         box_scale=J["box_scale"], speed_limit=False)
    for part in ("vertices", "draws"):
        assert rep[part]["impossible"] == J[part]["impossible"]
        assert rep[part]["worst"]["plant"] == J[part]["worst"]["plant"]
        assert rep[part]["worst"]["window_fraction"] == pytest.approx(J[part]["worst"]["window_fraction"], rel=1e-9)
        assert rep[part]["median_window_fraction"] == pytest.approx(J[part]["median_window_fraction"], rel=1e-9)
    assert rep["largest_box_scale"] == pytest.approx(J["largest_box_scale"], rel=1e-8)
    for k, v in J["largest_tolerance_alone"].items():
        assert rep["largest_tolerance_alone"][k] == (None if v is None else pytest.approx(v, rel=1e-8))


@pytest.mark.slow
def test_startup_speed_limited_and_controller_numbers_still_hold():
    """The linear programmes and the simulation, recomputed: an interior-point solve near fraction 1 and a
    simulation near its edge can tip a rig either way, so counts agree within 1 % of the rigs."""
    from tuner.report.startup import startup_report

    J = _startup_json()
    rep = startup_report(ROOT / J["params"], rigs=J["draws"]["rigs"], seed=J["draws"]["seed"],
                         box_scale=J["box_scale"], alone=False, speed_rigs=J["speed_limited"]["draws"]["rigs"],
                         controller=ROOT / J["controller"]["file"])
    for part in ("vertices", "draws"):
        a, b = rep["speed_limited"][part], J["speed_limited"][part]
        assert abs(a["impossible"] - b["impossible"]) <= max(1, 0.01 * b["rigs"])
    c, d = rep["controller"], J["controller"]
    assert c["levitated_but_impossible"] == 0 and c["levitated_but_speed_impossible"] == 0
    assert abs(c["levitated"] - d["levitated"]) <= max(1, 0.01 * d["rigs"])


def test_calibration_result_still_holds():
    """results/rig-as-built/calibration.json and the calibrated file: the fit is a few 2×2 least squares, recomputed
    to 1e-9; the calibrated file is what the fit gives."""
    import tuner
    from tuner.report.calibrate import calibrate_report

    J = json.loads((RESULTS / "rig-as-built" / "calibration.json").read_text())
    rep = calibrate_report(ROOT / J["params"], ROOT / J["data"], coverage=J["coverage"])
    for a, b in zip(rep["balls"], J["balls"]):
        for key in ("force_constant_N_m2", "gap_compensation_m", "force_constant_rel_sd", "gap_compensation_rel_sd",
                    "equilibrium_gap_m", "equilibrium_gap_rel_sd"):
            assert a[key] == pytest.approx(b[key], rel=1e-9)
    for key, v in J["uncertainty"].items():
        assert rep["uncertainty"][key] == pytest.approx(v, rel=1e-9)
    assert rep["precision_needed"]["any_command"]["factor"] == pytest.approx(
        J["precision_needed"]["any_command"]["factor"], rel=1e-6)
    rig = tuner.load_rig(RESULTS / "rig-as-built" / "sun2018-calibrated.yaml")
    for b, r in zip(rig.balls, J["balls"]):
        assert b.force_constant_N_m2 == pytest.approx(r["force_constant_N_m2"], rel=1e-12)


@pytest.mark.slow
def test_calibration_plan_still_holds():
    """results/rig-as-built/calibration-plan.json recomputed (299 rigs × 2 spec checks, about 90 s): the runs near
    their edge can tip, so the counts agree within 1 % of the rigs."""
    from tuner.report.calibrate import plan_report

    J = json.loads((RESULTS / "rig-as-built" / "calibration-plan.json").read_text())
    rep = plan_report(ROOT / J["params"], ROOT / J["design"], stops_m=J["stops_m"], angle_sd_deg=J["angle_sd_deg"],
                      gap_sd_m=J["gap_sd_m"], rigs=J["rigs"], seed=J["seed"], phases=J["phases"])
    tol = max(1, 0.01 * J["rigs"])
    assert abs(rep["calibrated"]["passed"] - J["calibrated"]["passed"]) <= tol
    assert abs(rep["calibrated"]["at_rest"]["passed"] - J["calibrated"]["at_rest"]["passed"]) <= tol
    assert abs(rep["uncalibrated"]["passed"] - J["uncalibrated"]["passed"]) <= tol


def _script_and_json(script: str, name: str):
    """The results script ``scripts/<script>.py`` as a module, and the JSON it committed to rig-as-built."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(script, ROOT / "scripts" / f"{script}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, json.loads((RESULTS / "rig-as-built" / name).read_text())


def _robust_results():
    return _script_and_json("robust_results", "robust.json")


def test_robust_markdown_is_rendered_from_its_json():
    rr, J = _robust_results()
    assert (RESULTS / "rig-as-built" / "robust.md").read_text() == rr.render(J)
    for e in J["scales"]:                # what each row was run on is the calibrated file's box, scaled
        rig = _load_calibrated().with_uncertainty(e["box_scale"])
        for key, v in rig.uncertainty.__dict__.items():
            assert e["uncertainty"][key] == pytest.approx(v, rel=1e-12)
        tag = f"x{e['box_scale']:g}" if rr.structure_of(e) == "pd" else f"{rr.structure_of(e)}-x{e['box_scale']:g}"
        written = RESULTS / "rig-as-built" / f"robust-controller-{tag}.yaml"
        assert written.exists() == (e["robust"]["status"] == "optimal")


def _load_calibrated():
    import tuner
    return tuner.load_rig(RESULTS / "rig-as-built" / "sun2018-calibrated.yaml")


@pytest.mark.slow
def test_robust_certificates_still_hold():
    """Each row's two counts recomputed on the certificate's 299 rigs (about 15 s a count): the robust design's
    held-out certificate and the nominal design's; runs near their edge can tip, so they agree within 1 % of the
    rigs, and a committed 299 of 299 must hold exactly (it is the claim the export makes)."""
    from tuner.model.closed_loop import Gains
    from tuner.model.gainsfile import load_design
    from tuner.tuning import robust

    _, J = _robust_results()
    nominal = load_design(ROOT / "results" / "sun2018" / "gains" / "full-default.yaml", _load_calibrated())
    for e in J["scales"]:
        rig = _load_calibrated().with_uncertainty(e["box_scale"])
        r, n = e["robust"], e["nominal_design"]
        rd = nominal.apply(rig)                          # the nominal design's own τ and prefilter
        c = robust.certify(rd, nominal.gains, rd.controller.derivative_filter_s, n["rigs"], seed=0)
        assert abs(c["passed"] - n["passed"]) <= max(1, 0.01 * n["rigs"])
        if r["certificate"] is None:
            continue
        c = robust.certify(rig, Gains.from_vector(r["gains"]), r["derivative_filter_s"] or
                           rig.controller.derivative_filter_s, r["certificate"]["rigs"], seed=0,
                           ki=r.get("integral_gains") if e.get("structure", "pd") == "pid" else None)
        if r["certificate"]["failed"] == 0:
            assert c["failed"] == 0
        else:
            assert abs(c["passed"] - r["certificate"]["passed"]) <= max(1, 0.01 * r["certificate"]["rigs"])


def _truth_results():
    return _script_and_json("truth_rig", "truth.json")


def test_truth_rig_results_still_hold():
    """truth.md is rendered from truth.json; the mismatch of the calibrated model and each design's verdict on the rig
    behind the lift-off data, recomputed (a verdict near its edge could tip on another machine: the failed-run count
    may move by one run, the passed flag of a design with a margin may not)."""
    tr, J = _truth_results()
    assert (RESULTS / "rig-as-built" / "truth.md").read_text() == tr.render(J)
    m = tr.mismatch()
    for a, b in zip(m["balls"], J["mismatch"]["balls"]):
        assert a["distance_rel"] == pytest.approx(b["distance_rel"], rel=1e-9, abs=1e-12)
        assert a["rest_gap_rel"] == pytest.approx(b["rest_gap_rel"], rel=1e-6, abs=1e-12)
    assert m["angle_gain_rel"] == pytest.approx(J["mismatch"]["angle_gain_rel"], rel=1e-9)
    rows = {r["design_file"] + r["parameter_file"]: r for r in tr.judge_all()}
    assert set(rows) == {r["design_file"] + r["parameter_file"] for r in J["designs"]}    # every committed design
    for r in J["designs"]:
        got = rows[r["design_file"] + r["parameter_file"]]
        assert abs(got["failed_runs"] - r["failed_runs"]) <= 1, r["design"]


def test_every_committed_robust_controller_verifies():
    """Each exported robust controller (pd 1.2, pid 1.3) passes `verify --params` against the calibrated file and
    states no failed validation."""
    from tuner.export import verify_file
    rr, J = _robust_results()
    files = sorted((RESULTS / "rig-as-built").glob("robust-controller-*.yaml"))
    assert {f.name for f in files} == {Path(e["robust"]["export"]).name for e in J["scales"]
                                       if e["robust"]["status"] == "optimal"}
    for f in files:
        rep = verify_file(f, rig=_load_calibrated())
        assert rep["ok"] and rep["reasons"] == [] and rep["forced"] is False, (f.name, rep["reasons"])


def _procedure_results():
    return _script_and_json("procedure_results", "procedure.json")


def test_procedure_results_still_hold():
    """procedure.md is rendered from procedure.json; the plan's fits recomputed (a few least squares, to 1e-9); each
    structure's data file is the procedure's simulated measurement, its calibrated file what `tuner calibrate` writes
    from it, the procedure the least precise one within the structure's certified scale; every exported controller
    verifies against its calibrated file."""
    import yaml

    import tuner
    from tuner.export import verify_file
    from tuner.model.calibration import calibrate, read_calibration_data
    pr, J = _procedure_results()
    assert (RESULTS / "rig-as-built" / "procedure.md").read_text() == pr.render(J)
    rr, R = _robust_results()
    assert J["certified_scales"] == {x: rr.largest_certified(R, x) for x in ("pd", "pid")}
    for a, b in zip(pr.plan(), J["plan"], strict=True):
        assert a["label"] == b["label"]
        for key, v in a["box"].items():
            assert v == pytest.approx(b["box"][key], rel=1e-9, abs=1e-15)
        assert a["scale_equivalent"] == pytest.approx(b["scale_equivalent"], rel=1e-9)
    paper = tuner.load_rig(ROOT / "problems" / "sun2018.yaml")
    for st in J["structures"]:
        if st["procedure"] is None:
            continue
        chosen = next(r for r in J["plan"] if r["scale_equivalent"] <= st["certified_scale"])
        assert st["procedure"] == chosen["label"]
        proc = next(p for p in pr.PROCEDURES if p[0] == st["procedure"])
        assert yaml.safe_load((ROOT / st["data"]).read_text()) == pr.data_of(proc)
        cal_rig = tuner.load_rig(ROOT / st["calibrated_file"])
        want = calibrate(paper, read_calibration_data(ROOT / st["data"], paper)).rig(paper)
        for key, v in want.uncertainty.__dict__.items():
            assert getattr(cal_rig.uncertainty, key) == pytest.approx(v, rel=1e-9, abs=1e-15)
        assert cal_rig.magnet.offset_rad == pytest.approx(want.magnet.offset_rad, rel=1e-9)
        export = st["robust"]["export"]
        assert (export is not None and (ROOT / export).exists()) == (st["robust"]["status"] == "optimal")
        if export:
            rep = verify_file(ROOT / export, rig=cal_rig)
            assert rep["ok"] and rep["reasons"] == [] and rep["forced"] is False, (export, rep["reasons"])


@pytest.mark.slow
def test_procedure_certificates_still_hold():
    """Each procedure design's held-out certificate recomputed on its own calibrated box (299 rigs, about 15 s); a
    committed 299 of 299 must hold exactly, other counts within 1 % of the rigs."""
    import tuner
    from tuner.model.closed_loop import Gains
    from tuner.tuning import robust
    _, J = _procedure_results()
    for st in J["structures"]:
        r = st.get("robust") or {}
        if not r.get("certificate"):
            continue
        rig = tuner.load_rig(ROOT / st["calibrated_file"])
        c = robust.certify(rig, Gains.from_vector(r["gains"]), r["derivative_filter_s"] or
                           rig.controller.derivative_filter_s, r["certificate"]["rigs"], seed=0,
                           ki=r.get("integral_gains") if st["structure"] == "pid" else None)
        if r["certificate"]["failed"] == 0:
            assert c["failed"] == 0
        else:
            assert abs(c["passed"] - r["certificate"]["passed"]) <= max(1, 0.01 * r["certificate"]["rigs"])
