"""`tune --objective survive` and `--survive KIND:MAGNITUDE`.

Expected outcomes come from direct nonlinear simulations (tuner.simulate.simulate with the disturbance on
each ball and sign, judged by "every ball levitated"), not from the survival code under test.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from tuner.cli import main
from tuner.errors import TunerInputError
from tuner.model.closed_loop import Gains
from tuner.model.rig import load_rig
from tuner.tuning import problem_from_rig, tune
from tuner.tuning.survive import parse_survive, with_filter

ROOT = Path(__file__).resolve().parents[1]
SUN = ROOT / "problems" / "sun2018.yaml"


def levitated_under(rig, K, tau, kind, magnitude, duration_s=1.0):
    """Direct simulation: per (magnitude, ball, sign) trial of ``kind`` at 0.1 s, is every ball levitated?"""
    from tuner.rigside.controller import RigController
    from tuner.sim.simulate import Step, controller_config, nominal_sample, simulate
    K = np.asarray(K, float)
    r2 = with_filter(rig, tau)
    cfg = controller_config(r2, Gains.from_vector(K))
    steps = []
    for m in np.atleast_1d(magnitude):
        for j in range(rig.n_balls):
            for s in (1, -1):
                steps.append(Step(kind, j, s * float(m), 0.1, trial=len(steps)))
    M = len(steps)
    ctl = RigController(cfg, trials=M, kp=np.tile(K[0::2], (M, 1)), kd=np.tile(K[1::2], (M, 1)),
                        derivative_filter_s=np.full(M, tau))
    r = simulate(r2, cfg, steps=steps, duration_s=duration_s, plant=nominal_sample(rig, M), record=False,
                 controller=ctl)
    return r.levitated


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("text", ["sensor", "sensor:", "bogus:1e-6", "sensor:0", "sensor:-1e-6", "sensor:nan",
                                  "reference:inf", "force:abc", "sensor:1e-6:2"])
def test_parse_survive_refuses(text):
    with pytest.raises(TunerInputError):
        parse_survive([text])


def test_parse_survive_accepts():
    c = parse_survive(["sensor:1e-5", "impulse:0.002"])
    assert [(x.kind, x.magnitude) for x in c] == [("sensor", 1e-5), ("impulse", 0.002)]


@pytest.mark.parametrize("args", [["--survive", "bogus:1e-6"], ["--survive", "sensor:0"], ["--survive", "sensor:nan"],
                                  ["--survive", "sensor:-5e-6"], ["--survive", "sensor"],
                                  ["--objective", "survive", "--survive", "force:-1"]])
def test_cli_bad_survive_one_line_exit_2(args, capsys, tmp_path):
    out = tmp_path / "g.yaml"
    code = main(["tune", str(SUN), *args, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("tuner: error: --survive")
    assert "Traceback" not in err[0]
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-3", "100001"])
def test_cli_bad_generations_one_line_exit_2(value, capsys, tmp_path):
    out = tmp_path / "g.yaml"
    code = main(["tune", str(SUN), "--generations", value, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("tuner: error: --generations: survive_generations")
    assert value in err[0] and not out.exists()


def _stop_the_search(monkeypatch) -> dict:
    """solve_survive replaced by a stand-in that records its keywords and stops the command (exit 2)."""
    import tuner.tuning.survive as sv
    seen: dict = {}

    def fake(problem, **kw):
        seen.update(kw)
        raise TunerInputError("api", "stop", "stopped by the test", show_value=False)
    monkeypatch.setattr(sv, "solve_survive", fake)
    return seen


def test_generations_reaches_the_search(monkeypatch, capsys):
    """tune --generations G hands G to solve_survive (the budget that makes a survive tune reproducible)."""
    seen = _stop_the_search(monkeypatch)
    assert main(["tune", str(SUN), "--generations", "7"]) == 2
    assert seen["generations"] == 7


def test_objective_survive_is_registered():
    from tuner.tuning import OBJECTIVES
    assert "survive" in OBJECTIVES
    p = problem_from_rig(load_rig(SUN), objective="survive", survive=("sensor:1e-5",))
    assert p.spec()["survive"] == [{"kind": "sensor", "magnitude": 1e-5}]


# ---------------------------------------------------------------- --survive as a constraint
DECAY = [-3372.3914980600393, -36.998505913171236, 4125.442808245, 40.19103897943412]   # the file's decay design


def test_survive_check_agrees_with_direct_simulation():
    from tuner.tuning.survive import survive_check
    rig = load_rig(SUN)
    tau = rig.controller.derivative_filter_s
    lev = levitated_under(rig, DECAY, tau, "sensor", [30e-6, 1e-6], duration_s=0.6)
    assert not np.all(lev[:4]) and np.all(lev[4:])
    passes, fails = survive_check(rig, np.array([DECAY]), np.array([tau]), parse_survive(["sensor:30e-6"]),
                                  duration_s=0.6)
    assert not passes.any() and fails[0]
    passes, fails = survive_check(rig, np.array([DECAY]), np.array([tau]), parse_survive(["sensor:1e-6"]),
                                  duration_s=0.6)
    assert passes.all() and fails == [[]]


@pytest.mark.slow
def test_survive_constraint_rejects_and_accepts():
    """The decay design of the file: 30 µm of sensor offset loses a ball in a direct simulation (so the
    constraint must reject it: no_solution_found, not infeasible), 0.5 µm keeps both levitated at every quantisation
    phase (accepted; at 1 µm one of the 4 phases fails)."""
    rig = load_rig(SUN)
    base = tune(problem_from_rig(rig, objective="decay"), simulate=False)
    assert base.ok
    K = base.gains.vector
    tau = rig.controller.derivative_filter_s
    assert not np.all(levitated_under(rig, K, tau, "sensor", 30e-6))
    assert np.all(levitated_under(rig, K, tau, "sensor", 1e-6))
    bad = tune(problem_from_rig(rig, objective="decay", survive=("sensor:30e-6",)), simulate=False)
    assert bad.status == "no_solution_found" and bad.gains is None
    worst = bad.best_point["survivable"]["sensor"]
    assert 0 < worst < 30e-6
    assert "best magnitude reached" in bad.reason
    good = tune(problem_from_rig(rig, objective="decay", survive=("sensor:0.5e-6",)), simulate=False)
    assert good.ok and np.allclose(good.gains.vector, K)
    assert good.certificate["survive"]["passed"]


@pytest.mark.slow
def test_cli_survive_constraint_exit_3(capsys):
    code = main(["tune", str(SUN), "--objective", "decay", "--survive", "reference:30e-6", "--no-simulate", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 3
    assert rep["status"] == "no_solution_found" and rep["gains"] is None
    assert 0 < rep["best_point"]["survivable"]["reference"] < 30e-6
    assert rep["derivative_filter_s"] is None


# ---------------------------------------------------------------- the objective
@pytest.mark.slow
def test_objective_survive_improves_on_its_start():
    """A short CMA-ES run from the file's decay design (ζ ≥ 0.15, no static-sensitivity bound): the winner
    survives, in a direct simulation, a sensor offset on each ball and sign that the start does not."""
    from tuner.tuning.survive import solve_survive
    rig = load_rig(SUN)
    start = tune(problem_from_rig(rig, objective="decay"), simulate=False)
    prob = problem_from_rig(rig, objective="survive", min_damping=0.15, max_static_sensitivity=float("inf"),
                            time_limit_s=600, seed=3)
    res = solve_survive(prob, popsize=8, generations=6, variants=[], start_taus_s=(),
                        extra_starts=[(start.gains.vector, rig.controller.derivative_filter_s, "file decay")])
    assert res.ok, res.reason
    st = res.solver_stats
    start_value = st["start_designs"][0]["start_value"]
    assert res.objective_value > start_value
    tau = res.metrics["derivative_filter_s"]
    m = 0.98 * res.objective_value
    assert np.all(levitated_under(rig, res.gains.vector, tau, "sensor", m))
    assert not np.all(levitated_under(rig, start.gains.vector, rig.controller.derivative_filter_s, "sensor", m))


def test_cli_survive_objective_time_limit(capsys):
    code = main(["tune", str(SUN), "--objective", "survive", "--time-limit", "0.5", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 3 and rep["status"] == "time_limit" and rep["gains"] is None


# a design found by a CMA-ES survival search over (kp1, kd1, kp2, kd2, τ) (τ 3.95 ms; ζ = 0.32 on the full model)
TUNED = [-3111.885708432631, -29.585196366734994, 3854.058801220121, 32.74556224873126]
TUNED_TAU = 0.003949768330795124


def test_export_writes_the_tuned_filter_and_verify_accepts_it(tmp_path):
    from tuner.export import build_export, verify_file, write_export
    rig = load_rig(SUN)
    g = Gains.from_vector(TUNED)
    content = build_export(with_filter(rig, TUNED_TAU), g, timestamp="t", spec={"derivative_filter_s": TUNED_TAU},
                           allow_failed_validation=True)
    assert content["derivative_filter"]["time_constant_s"] == TUNED_TAU
    path = tmp_path / "c.yaml"
    write_export(content, path)
    rep = verify_file(path, rig=rig)
    assert rep["ok"], rep["reasons"]
    # the same τ without the declaration is a τ the parameter file does not determine: refused
    undeclared = build_export(with_filter(rig, TUNED_TAU), g, timestamp="t", spec={}, allow_failed_validation=True)
    p2 = tmp_path / "d.yaml"
    write_export(undeclared, p2)
    rep2 = verify_file(p2, rig=rig)
    assert not rep2["ok"] and any("derivative_filter" in r for r in rep2["reasons"])


def test_tuned_design_beats_the_decay_design_in_a_direct_simulation():
    """What the research found, checked without the survival code: at 9 µm of sensor offset (each ball, both
    signs) the decay design of the file loses a ball, the survival-tuned design keeps both."""
    rig = load_rig(SUN)
    decay = [-3372.3914980600393, -36.998505913171236, 4125.442808245, 40.19103897943412]
    assert not np.all(levitated_under(rig, decay, rig.controller.derivative_filter_s, "sensor", 9e-6))
    assert np.all(levitated_under(rig, TUNED, TUNED_TAU, "sensor", 9e-6))


@pytest.mark.parametrize("generations, want", [(None, [40, 40, 40]), (120, [40, 40, 40]), (6, [6]),
                                               (150, [50, 50, 50]), (90, [40, 40, 10])])
def test_the_generation_budget_spreads_over_the_three_starts(monkeypatch, generations, want):
    """CMA-ES generations run from each start (counted on a stand-in for cma, the simulations stubbed): without a
    budget up to 40 a start; a budget G ends the search after G in all, at most max(40, ⌈G/3⌉) a start, so
    G = 120 is the unbudgeted search ended by its count instead of the clock."""
    import cma

    import tuner.tuning.survive as survive
    asked: list[int] = []

    class FakeES:
        def __init__(self, x0, sigma, opts):
            self.n, self.pop = len(x0), opts["popsize"]
            asked.append(0)

        def stop(self):
            return False                      # never converges: only the budget and the per-start cap end a start

        def ask(self):
            asked[-1] += 1
            return [np.zeros(self.n) + 1.0 for _ in range(self.pop)]

        def tell(self, X, f):
            pass

    def fake_eigen(problem, K, tau, KI=None):
        return np.ones(len(K), bool), [], np.zeros(len(K))

    def fake_ladder(rig, K, tau, kinds, ref, **kw):
        return np.zeros(len(K)), {"rest": [{"rest_jitter_m": {n: 0.0 for n in rig.ball_names}} for _ in K],
                                  "trial_seconds": 0.0}
    monkeypatch.setattr(cma, "CMAEvolutionStrategy", FakeES)
    monkeypatch.setattr(survive, "eigen_check", fake_eigen)
    monkeypatch.setattr(survive, "ladder_scores", fake_ladder)
    rig = load_rig(SUN)
    prob = problem_from_rig(rig, objective="survive", time_limit_s=600)
    tau = rig.controller.derivative_filter_s
    starts = [(np.array(TUNED) * f, tau, f"start {f}") for f in (1.0, 0.9, 0.8)]
    res = survive.solve_survive(prob, popsize=4, generations=generations, extra_starts=starts, nlp=None)
    assert asked == want and res.solver_stats["generations"] == sum(want)


def test_the_verification_scores_a_candidate_by_its_worst_integration_step(monkeypatch, capsys):
    """The verified value of a candidate is the smallest over VERIFY_SUBSTEPS of its envelope's score (the search
    and the envelopes stubbed): the candidate best at 2 RK4 steps a sample but worst at 4 does not win; a
    candidate whose 2-step value is already below a fully verified one is not run at 4 steps and is reported as
    such; the result reports the worst case at each step."""
    import tuner.sim.survival as survival
    import tuner.tuning.survive as survive
    monkeypatch.setattr(survive, "VERIFY_SUBSTEPS", (2, 4))
    assert survival.SUBSTEPS == 2
    rig = load_rig(SUN)
    prob = problem_from_rig(rig, objective="survive", time_limit_s=600)
    tau = TUNED_TAU
    starts = [(np.array(TUNED) * f, tau, f"start {f}") for f in (1.0, 0.99, 1.01, 0.98)]
    ok, _, _ = survive.eigen_check(prob, np.array([s[0] for s in starts]), np.full(len(starts), tau))
    assert ok.all()
    # the worst magnitude [µm] of each start at each step: start 0 is best at 2 steps, start 1 at the minimum;
    # start 2 (10 µm at 2 steps) cannot beat start 1's 10.5 µm; start 3 is best at 4 steps but worst at 2
    worst = {2: [12.0, 11.0, 10.0, 9.0], 4: [9.0, 10.5, 9.5, 13.0]}
    runs = []

    def which(K):
        return [int(np.argmin([np.abs(k - s[0]).max() for s in starts])) for k in np.atleast_2d(K)]

    class FakeEnvelope:
        def __init__(self, n, kinds, rows):
            self.substeps, self.kinds, self.rows = n, kinds, rows
            self.phases, self.duration_s, self.trial_seconds = 4, 1.0, 0.0
            self.rest = [{"levitated": True}] * len(rows)

        def worst_magnitudes(self, kinds):
            return np.array([worst[self.substeps][q] for q in self.rows])[:, None] * 1e-6 * np.ones(len(kinds))

        def entries(self, i):
            return [{"kind": k, "ball": rig.ball_names[0], "sign": "+", "unit": "m", "failure_mode": "tripped",
                     "bound_by": "speed limit", "max_magnitude": worst[self.substeps][self.rows[i]] * 1e-6}
                    for k in self.kinds]

        def worst(self, i):
            return {e["kind"]: e for e in self.entries(i)}

    def fake_envelope(rig, K, kinds, substeps, **kw):
        runs.append((substeps, which(K)))
        return FakeEnvelope(substeps, list(kinds), which(K))

    def fake_ladder(rig, K, tau, kinds, ref, **kw):
        return np.array([4.0, 3.0, 2.0, 1.0])[:len(K)], {
            "rest": [{"rest_jitter_m": {n: 0.0 for n in rig.ball_names}} for _ in K], "trial_seconds": 0.0}
    monkeypatch.setattr(survive, "ladder_scores", fake_ladder)
    monkeypatch.setattr(survival, "survival_envelope", fake_envelope)
    monkeypatch.setattr(survival, "check_disturbance_spec", lambda *a, **k: {"passed": True})
    res = survive.solve_survive(prob, popsize=4, generations=0, extra_starts=starts, nlp=None)
    assert runs == [(2, [0, 1, 2, 3]), (4, [0, 1])]
    assert res.ok and np.allclose(res.gains.vector, starts[1][0])
    assert res.objective_value == pytest.approx(10.5e-6)
    ver = res.solver_stats["verified"]
    assert [v["verified_value"] for v in ver] == pytest.approx([9e-6, 10.5e-6, 10e-6, 9e-6])
    assert [v["every_step_run"] for v in ver] == [True, True, False, False]
    assert ver[0]["value_by_substeps"] == pytest.approx({"2": 12e-6, "4": 9e-6})
    assert ver[2]["value_by_substeps"] == pytest.approx({"2": 10e-6})
    surv = res.metrics["survival"]
    assert surv["substeps"] == 2 and set(surv["worst_by_substeps"]) == {"2", "4"}
    assert surv["worst_by_substeps"]["4"]["sensor"]["max_magnitude"] == pytest.approx(10.5e-6)
    assert surv["worst"]["sensor"]["max_magnitude"] == pytest.approx(11e-6)
    from tuner.report.text import print_tune
    print_tune({**res.to_json(), "file": str(SUN)})
    text = capsys.readouterr().out
    assert "sensor 11 µm" in text and "at 2 RK4 steps a sample" in text
    assert "worst case by integration step" in text and "2: sensor 11 µm" in text and "4: sensor 10.5 µm" in text


def test_the_nlp_start_phase_reports_progress():
    """The survive search's first phase (the NLP decay designs it starts from, minutes on the main job) reports
    ``progress(i, n)`` before each solve and after the last, n = τ values × (1 + variants)."""
    from types import SimpleNamespace

    import tuner.tuning.survive as sv
    prob = problem_from_rig(load_rig(SUN), objective="survive")
    calls, solved = [], []

    def nlp(p, method):
        solved.append(p.min_damping)
        return SimpleNamespace(ok=False)
    variants = [{"min_damping": 0.5}, {"min_damping": 0.6}]
    out = sv._nlp_starts(prob, [0.004, 0.003], variants, time.perf_counter() + 60, nlp,
                         progress=lambda i, n: calls.append((i, n)))
    assert out == [] and len(solved) == 6
    assert calls == [(i, 6) for i in range(7)]


def test_tune_hands_the_start_progress_to_the_survive_search(monkeypatch):
    """`tune --objective survive` reports the NLP start designs as `tuner: start i/n` (they were silent)."""
    seen = _stop_the_search(monkeypatch)
    assert main(["tune", str(SUN), "--objective", "survive"]) == 2
    assert callable(seen["start_progress"]) and callable(seen["progress"])
