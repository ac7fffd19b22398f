"""scripts/results_extra.py: the survival and discrete results sections return their keys, reproduce a direct
API call, and their Markdown carries the numbers of the dict."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


def _module():
    spec = importlib.util.spec_from_file_location("results_extra", ROOT / "scripts" / "results_extra.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _designs():
    from tuner.model.gainsfile import load_gains
    from tuner.model.rig import load_rig

    rig = load_rig(PROBLEMS / "sun2018.yaml")
    g = list(load_gains(ROOT / "results" / "sun2018" / "gains" / "full-default.yaml", rig).vector)
    bad = list(load_gains(ROOT / "results" / "sun2018" / "gains" / "decay-zeta0.5.yaml", rig).vector)
    return rig, {"full-default": {"gains": g},
                 "own-tau": {"gains": g, "derivative_filter_s": 4e-3, "objective": "survive"},
                 "decay-zeta0.5": {"gains": bad},
                 "missing": {"gains": None}}


#: the plumbing at its smallest: the failing-fraction grid with 3 magnitudes × 2 phases (its defaults, 61 × 16 runs of
#: the independent simulator, took 10 of this module's 10.5 minutes on a slow machine)
SMALL = dict(kinds=("sensor",), tolerance=0.1, duration_s=0.3, taus_s=(5e-3,), resolution_factors=(1.0,),
             independent_phases=2, independent_kinds=("sensor",), step_set=(2, 4), spec_phases=2,
             below_fractions=(0.9, 1.0), fraction_phases=2, fraction_points=3)


@pytest.fixture(scope="module")
def survival():
    rx = _module()
    rig, designs = _designs()
    return rx, rig, designs, rx.survival_results(PROBLEMS, designs, Path("."), plots=False, **SMALL)


@pytest.mark.slow
def test_survival_keys_and_envelope_equal_direct_call(survival):
    from tuner.model.closed_loop import Gains
    from tuner.sim.survival import survival_envelope

    rx, rig, designs, s = survival
    for key in ("command", "settings", "rigs", "designs", "unstable", "skipped", "predictor", "bound_by_counts",
                "optimised", "tau_curve", "resolution_curve", "decay_scatter", "step60", "plots", "wall_time_s",
                "independent_check"):
        assert key in s
    assert set(s["designs"]) == {"full-default", "own-tau"}
    assert "decay-zeta0.5" in s["unstable"] and s["unstable"]["decay-zeta0.5"]["decay_rate_1_s"] < 0
    assert "missing" in s["skipped"]
    assert s["optimised"] == ["own-tau"]
    g = Gains.from_vector(designs["full-default"]["gains"])
    env = survival_envelope(rig, [g, g], kinds=("sensor",), tolerance=0.1, duration_s=0.3,
                            derivative_filter_s=[rig.controller.derivative_filter_s, 4e-3])
    for i, name in enumerate(("full-default", "own-tau")):
        got = [e["max_magnitude"] for e in s["designs"][name]["entries"]]
        assert got == [e["max_magnitude"] for e in env.entries(i)]
        assert s["designs"][name]["worst"]["sensor"]["max_magnitude"] == env.worst(i)["sensor"]["max_magnitude"]
        for e in s["designs"][name]["entries"]:
            assert e["predicted_over_simulated"] == pytest.approx(e["predicted_max_magnitude"] / e["max_magnitude"])
    # the resolution curve at ×1 is the design itself (same τ, same rig)
    assert s["resolution_curve"]["own-tau"][0]["worst_sensor_m"] == s["designs"]["own-tau"]["worst"]["sensor"][
        "max_magnitude"]
    # 60 µm: one run per design, kind, ball, sign
    assert len(s["step60"]["runs"]) == 2 * 2 * 2 * 2


@pytest.mark.slow
def test_render_survival_carries_the_numbers(survival):
    from tuner.sim.survival import PHASES
    rx, _, _, s = survival
    md = rx.render_survival(s)
    assert rx.COMMAND in md and "How far to trust this" in md
    for d in s["designs"].values():
        for e in d["entries"]:
            assert rx._um(e["max_magnitude"]) in md
            assert rx._g(e["predicted_over_simulated"]) in md
        for v in d["rest"]["rest_jitter_m"].values():
            assert rx._um(v) in md
    for p in s["tau_curve"]["own-tau"]:
        assert rx._um(p["worst_sensor_m"]) in md
    assert rx._g(s["unstable"]["decay-zeta0.5"]["decay_rate_1_s"], ".4g") in md
    ic = s["independent_check"]
    assert ic["phases"] == 2 and set(ic["by_phases"]) == {"2", str(PHASES), "1"}
    for d in ic["by_phases"].values():
        assert d["cases"] == 4 and len(d["rows"]) == 4        # sensor: 2 balls × 2 signs
        for r in d["rows"]:
            assert rx._um(r["independent_max_m"]) in md and rx._um(r["tuner_max_m"]) in md
    assert [x["substeps"] for x in ic["spec_check"]] == [2, 4] and set(ic["by_substeps"]) == {"2", "4"}
    for x in ic["spec_check"]:
        assert len(x["runs"]) == 8 and x["independent_runs"] == x["tuner_runs"] == 16   # 8 disturbances × 2 phases
        assert f"| {x['substeps']} | {x['independent_failed']} of 16 | {x['tuner_failed']} of 16 |" in md
    assert ("Every run survived" in md) == ic["spec_met"]
    bs = ic["below_spec"]
    assert [(r["simulator"], r["substeps"]) for r in bs["rows"]] == [("tuner", 2), ("tuner", 4), ("independent", 2),
                                                                       ("independent", 4)]
    for r in bs["rows"]:
        assert r["runs"] == 8 * 2 * 2 and f"| {r['simulator']} | {r['substeps']} | {r['runs']} | {r['failed']} |" in md
        assert (r["upper_95_failure_probability"] is None) == (r["failed"] > 0)
    # the like-for-like comparison runs both simulators at tuner's step, and the second step too
    assert ic["by_phases"]["2"]["independent_substeps"] == ic["by_phases"]["2"]["tuner_substeps"] == 2
    assert ic["second_step"]["independent_substeps"] == ic["second_step"]["tuner_substeps"] == 4
    assert [r["tuner_max_m"] for r in ic["by_phases"]["2"]["rows"]] == ic["by_substeps"]["2"]
    for key, v in s["step60"]["largest_survived"].items():
        assert rx._um(v["max_magnitude_both_signs"]) in md


def test_discrete_rows_use_each_designs_tau(tmp_path):
    from tuner.model.discrete import closed_loop_matrices
    from tuner.model.plant import linearise, operating_point

    rx = _module()
    rig, designs = _designs()
    d = rx.discrete_results(PROBLEMS, designs, tmp_path, plots=True)
    for key in ("command", "rows", "skipped", "plots", "wall_time_s"):
        assert key in d
    assert (tmp_path / "zplane-sun2018.png").stat().st_size > 0
    rows = {r["design"]: r for r in d["rows"]}
    assert set(rows) == {"full-default", "own-tau", "decay-zeta0.5"} and "missing" in d["skipped"]
    lin = linearise(operating_point(rig))
    T = rig.controller.sample_time_s
    K = np.asarray(designs["full-default"]["gains"])[None, :]
    for name, tau in (("full-default", None), ("own-tau", 4e-3)):
        z = np.linalg.eigvals(closed_loop_matrices(lin, K, derivative_filter_s=tau)[0])
        assert rows[name]["discrete"]["decay_rate_1_s"] == pytest.approx(-np.log(np.max(np.abs(z))) / T, rel=1e-9)
    assert rows["own-tau"]["discrete"]["decay_rate_1_s"] != pytest.approx(rows["full-default"]["discrete"]
                                                                          ["decay_rate_1_s"], rel=1e-6)
    assert not rows["decay-zeta0.5"]["discrete"]["stable"]
    md = rx.render_discrete(d)
    assert rx.COMMAND in md and "How far to trust this" in md
    for r in d["rows"]:
        assert rx._g(r["discrete"]["decay_rate_1_s"], ".4g") in md
        assert rx._g(r["full"]["decay_rate_1_s"], ".4g") in md
        assert rx._g(r["decay_difference_1_s"], ".3g") in md


@pytest.mark.slow      # ~12 s
def test_committed_independent_check_still_holds():
    """results/sun2018/survival.json, "independent check": tuner's limit of the worst sensor case at the committed
    phases and step is reproduced exactly, and so is every committed diagnosis of a disagreement (the runs at the
    lower simulator's first failing magnitude, in both simulators)."""
    import json

    from tuner.model.closed_loop import Gains
    from tuner.model.rig import load_rig
    from tuner.sim.survival import PHASES, survival_envelope
    rx = _module()
    ic = json.loads((ROOT / "results" / "sun2018" / "survival.json").read_text())["independent_check"]
    rig = load_rig(PROBLEMS / "sun2018.yaml")
    trig = rx._with_tau(rig, ic["derivative_filter_s"])
    assert set(ic["by_phases"]) == {str(ic["phases"]), str(PHASES), "1"}       # the check's, the CLI's, phase 0
    for P, dp in ic["by_phases"].items():
        row = min((r for r in dp["rows"] if r["kind"] == "sensor"), key=lambda r: r["tuner_max_m"])
        env = survival_envelope(trig, Gains.from_vector(ic["gains"]), kinds=["sensor"], balls=[rig.ball_names.index(
            row["ball"])], signs=[1 if row["sign"] == "+" else -1], tolerance=ic["tolerance"], phases=int(P),
            substeps=ic["substeps"], predict=False)
        assert env.entries(0)[0]["max_magnitude"] == pytest.approx(row["tuner_max_m"], rel=1e-12), P
    d = ic["by_phases"][str(ic["phases"])]
    ind = rx._independent_module()
    irig = ind.Rig(str(PROBLEMS / "sun2018.yaml"))
    for r in d["rows"]:
        dg = r.get("diagnosis")
        if dg:
            got = rx.diagnose_disagreement(trig, ind, irig, ic["gains"], ic["derivative_filter_s"],
                                           (r["kind"], rig.ball_names.index(r["ball"]), 1 if r["sign"] == "+" else -1),
                                           dg["magnitude_m"], dg["phases"], ic["substeps"], d["tuner_rest_jitter_m"],
                                           dg["lower"])
            assert _close(got, dg), (got, dg)


def _close(a, b) -> bool:
    """Equal JSON-like values, floats to 1e-9 (relative)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return a is not None and b is not None and abs(a - b) <= 1e-9 * max(abs(a), abs(b)) + 1e-300
    return a == b


@pytest.mark.slow
def test_committed_agreement_at_the_cli_default_still_holds():
    """The agreement survival.json records, as a user meets it: at `tuner survive`'s default phases and step, the
    independent simulator's own bisection of the shipped design's sensor offsets gives the committed limits, within
    the tolerance of tuner's."""
    import json

    from tuner.sim.survival import PHASES
    rx = _module()
    ic = json.loads((ROOT / "results" / "sun2018" / "survival.json").read_text())["independent_check"]
    d = ic["by_phases"][str(PHASES)]
    ind = rx._independent_module()
    ev = ind.Evaluator(ind.Rig(str(PROBLEMS / "sun2018.yaml")), ic["gains"], ic["derivative_filter_s"],
                       substeps=ic["substeps"])
    ev.phases = PHASES
    ev.rest()
    got = {(e["kind"], e["ball"], e["sign"]): e["max_magnitude"] for e in ind.envelope(ev, ["sensor"],
                                                                                       tol=ic["tolerance"])[0]}
    rows = [r for r in d["rows"] if r["kind"] == "sensor"]
    assert len(rows) == len(got) == 4
    for r in rows:
        assert got[(r["kind"], r["ball"], r["sign"])] == pytest.approx(r["independent_max_m"], rel=1e-12)
        assert r["tuner_max_m"] == pytest.approx(r["independent_max_m"], rel=ic["tolerance"])
