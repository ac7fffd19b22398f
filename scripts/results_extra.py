"""Results sections for survival and the sampled loop, called by make_results.py.

    survival_results(problems, designs, out, plots=True) -> dict     render_survival(s) -> str
    discrete_results(problems, designs, out, plots=True) -> dict     render_discrete(d) -> str

``designs`` maps a design name to ``{"gains": [kp1, kd1, kp2, kd2] or None, "derivative_filter_s": None or τ [s],
"rig": "sun2018" | "sun2018-swapped", "decay_rate_1_s": ..., "objective": ...}``. A design with
``objective: "survive"`` (or "surviv" in its name) is a survival-optimised design: the trade-off curves are
drawn for those (if none is marked: for the design with the largest worst sensor offset of each rig).
The dicts hold SI numbers only; the renderers format every number from them.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from tuner.model.closed_loop import Gains
from tuner.sim.survival import PHASES

COMMAND = ".venv/bin/python scripts/make_results.py"
SURVIVAL_KINDS = ("sensor", "reference", "force", "impulse")   # force+impulse: +37 s on 6 designs (numpy sim)
TAUS_S = tuple(round(t, 6) for t in np.linspace(1e-3, 8e-3, 8))
RESOLUTION_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)
#: the reference prefilter time constants of the prefilter curve [s] (controller.reference_filter_s)
PREFILTERS_S = (0.0, 0.002, 0.005, 0.01, 0.02, 0.05)
STEP_60_M = 60e-6
#: rounds of the trade-off curves' envelopes: a design that fails at every magnitude (or at rest) would otherwise
#: shrink its bracket for all 16 rounds of survival_envelope; a converged limit needs about 7
CURVE_MAX_ROUNDS = 10
#: the independent check (scripts/independent/sim.py: a simulator that does not import tuner) of the shipped
#: design: both simulators' envelopes at PHASES_CHECK quantisation phases, at `tuner survive`'s default
#: (tuner.sim.survival.PHASES) and at phase 0 alone for the spread
PHASES_CHECK = 8
INDEPENDENT_SIM = Path(__file__).resolve().parent / "independent" / "sim.py"
#: the failing-fraction comparison of the two simulators: every case at FRACTION_POINTS magnitudes (evenly from
#: 0.6 × the smallest to 1.3 × the largest limit of the check) × FRACTION_PHASES quantisation phases
FRACTION_PHASES = 16
FRACTION_POINTS = 61
#: RK4 steps a sample of the independent check: the first is tuner's own (every envelope of the results runs
#: at it, and both simulators run it for the like-for-like comparison); the others show how far a limit moves
#: with the integration step
STEP_SET = (2, 4, 8)
#: quantisation phases at which the file's tuning.disturbances run exactly in both simulators
SPEC_PHASES = 64
#: the sweep below the specification: these fractions of each tuning.disturbances magnitude × SPEC_PHASES phases
BELOW_SPEC_FRACTIONS = tuple(round(x, 2) for x in np.linspace(0.5, 1.0, 26))
SHIPPED = "full-default"


# ================================================================ helpers
def _rigs(problems: Path, names) -> dict:
    from tuner.model.rig import load_rig
    return {n: load_rig(Path(problems) / f"{n}.yaml") for n in dict.fromkeys(names)}


def _usable(designs: dict) -> tuple[dict, dict]:
    """(usable designs with rig/τ filled in, skipped {name: reason})."""
    use, skipped = {}, {}
    for name, d in designs.items():
        if d.get("gains") is None:
            skipped[name] = "no gains (the design was not found)"
            continue
        use[name] = {"gains": [float(x) for x in d["gains"]], "rig": d.get("rig") or "sun2018",
                     "derivative_filter_s": d.get("derivative_filter_s"),
                     "objective": d.get("objective"), "given_decay_rate_1_s": d.get("decay_rate_1_s")}
    return use, skipped


def _tau(rig, d) -> float:
    t = d.get("derivative_filter_s")
    return float(rig.controller.derivative_filter_s if t is None else t)


def _with_tau(rig, tau: float):
    return rig.with_derivative_filter(tau)


def _decay_on_file_model(rig, gains: Gains, tau: float) -> tuple[float, str]:
    """Decay rate [1/s] of the design on the file's model (``default_model``) at its τ."""
    from tuner.analysis.stability import spectral_abscissa
    from tuner.model.closed_loop import closed_loop_matrix, default_model
    from tuner.model.discrete import decay_rate, poles_z
    from tuner.model.plant import linearise, operating_point

    model = default_model(rig)
    lin = linearise(operating_point(_with_tau(rig, tau)))
    if model == "discrete":
        return float(decay_rate(poles_z(lin, gains), rig.controller.sample_time_s)), model
    return float(-spectral_abscissa(np.linalg.eigvals(closed_loop_matrix(lin, gains, model)))), model


def _worst_of(env, kind: str) -> np.ndarray:
    return env.worst_magnitudes([kind])[:, 0]


def _run_steps(rig, gains_list, taus, steps_per_design):
    """One vectorised simulate(): per design the given Steps (trial index filled in); returns (result, owner)."""
    from tuner.rigside.controller import RigController
    from tuner.sim.simulate import Step, controller_config, nominal_sample, simulate

    cfg = controller_config(rig, gains_list[0])
    steps, design_of = [], []
    for d, sts in enumerate(steps_per_design):
        for s in sts:
            steps.append(Step(s.kind, s.ball, s.value, s.time_s, trial=len(design_of)))
            design_of.append(d)
    design_of = np.array(design_of)
    kp = np.array([g.kp for g in gains_list], float)[design_of]
    kd = np.array([g.kd for g in gains_list], float)[design_of]
    ctl = RigController(cfg, trials=len(design_of), kp=kp, kd=kd, derivative_filter_s=np.asarray(taus)[design_of])
    r = simulate(rig, cfg, steps=steps, duration_s=1.0, plant=nominal_sample(rig, len(design_of)), record=False,
                 controller=ctl)
    return r, design_of, steps


# ================================================================ survival
def survival_results(problems: Path, designs: dict[str, dict], out: Path, plots: bool = True, *,
                     kinds=SURVIVAL_KINDS, tolerance: float = 0.02, duration_s: float = 1.0,
                     taus_s=TAUS_S, resolution_factors=RESOLUTION_FACTORS, optimised=None,
                     curve_max_rounds: int = CURVE_MAX_ROUNDS, independent_phases: int = PHASES_CHECK,
                     independent_kinds=("sensor", "reference"), fraction_phases: int = FRACTION_PHASES,
                     fraction_points: int = FRACTION_POINTS, step_set=STEP_SET, spec_phases: int = SPEC_PHASES,
                     below_fractions=BELOW_SPEC_FRACTIONS) -> dict:
    """Envelopes of every design, trade-off curves of the survival-optimised ones, the 60 µm experiment.

    One :func:`tuner.sim.survival.survival_envelope` call per rig for all its designs (per-design τ); one
    call for the τ curve (the optimised designs' gains at every τ of ``taus_s``); one call per sensor
    resolution factor; one vectorised :func:`tuner.sim.simulate.simulate` for the ±60 µm reference steps
    and sensor offsets of every design on every ball. Writes PNG plots into ``out`` when ``plots``.
    """
    from tuner.sim.batch import survivable
    from tuner.sim.simulate import Step
    from tuner.sim.survival import survival_envelope

    t_all = time.perf_counter()
    out = Path(out)
    use, skipped = _usable(designs)
    rigs = _rigs(problems, [d["rig"] for d in use.values()])
    res: dict = {"command": COMMAND, "settings": {"kinds": list(kinds), "tolerance": tolerance,
                                                "duration_s": duration_s,
                                                "step_time_s": 0.1, "taus_s": list(taus_s),
                                                "resolution_factors": list(resolution_factors),
                                                "step_60_m": STEP_60_M, "curve_max_rounds": curve_max_rounds},
                 "skipped": skipped, "rigs": {}, "designs": {}, "wall_time_s": {}}
    envs = {}
    # designs unstable on the file's model do not levitate at rest: not simulated (their bisection would only
    # shrink towards 0 for max_rounds rounds)
    decays = {n: _decay_on_file_model(rigs[d["rig"]], Gains.from_vector(d["gains"]), _tau(rigs[d["rig"]], d))
              for n, d in use.items()}
    res["unstable"] = {n: {"rig": use[n]["rig"], "decay_rate_1_s": v[0], "decay_model": v[1]}
                       for n, v in decays.items() if not v[0] > 0}
    use = {n: d for n, d in use.items() if n not in res["unstable"]}
    # (a) the envelope of every design, one call per rig
    for rname, rig in rigs.items():
        names = [n for n, d in use.items() if d["rig"] == rname]
        if not names:
            continue
        gl = [Gains.from_vector(use[n]["gains"]) for n in names]
        taus = [_tau(rig, use[n]) for n in names]
        env = survival_envelope(rig, gl, kinds=kinds, tolerance=tolerance, duration_s=duration_s,
                                derivative_filter_s=taus)
        envs[rname] = (env, names, gl, taus)
        res["rigs"][rname] = {"designs": names, "wall_time_s": env.wall_time_s, "rounds": env.rounds,
                              "trials_simulated": env.trials_simulated, "file_derivative_filter_s":
                              rig.controller.derivative_filter_s, "sensor_resolution_m": rig.sensor.resolution_m}
        for i, n in enumerate(names):
            entries = env.entries(i)
            for e in entries:
                p, m = e.get("predicted_max_magnitude"), e["max_magnitude"]
                e["predicted_over_simulated"] = p / m if (p is not None and m) else None
            decay, model = decays[n]
            res["designs"][n] = {"rig": rname, "gains": use[n]["gains"], "derivative_filter_s": taus[i],
                                 "tau_is_files": use[n]["derivative_filter_s"] is None,
                                 "objective": use[n]["objective"], "decay_rate_1_s": decay, "decay_model": model,
                                 "entries": entries, "worst": env.worst(i), "rest": env.rest[i]}
    res["wall_time_s"]["envelopes"] = sum(r["wall_time_s"] for r in res["rigs"].values())
    # the linear predictor, over every entry
    pred: dict = {}
    for k in kinds:
        ratios = [e["predicted_over_simulated"] for d in res["designs"].values() for e in d["entries"]
                  if e["kind"] == k and e["predicted_over_simulated"] is not None]
        pred[k] = ({"n": len(ratios), "min": min(ratios), "median": float(np.median(ratios)), "max": max(ratios),
                    "within_factor_2": sum(0.5 <= x <= 2 for x in ratios)} if ratios else {"n": 0})
    res["predictor"] = pred
    # (c) what limits it
    res["bound_by_counts"] = {k: dict(Counter(e["bound_by"] for d in res["designs"].values() for e in d["entries"]
                                              if e["kind"] == k)) for k in kinds}
    res["failure_mode_counts"] = {k: dict(Counter(e["failure_mode"] for d in res["designs"].values()
                                                  for e in d["entries"] if e["kind"] == k)) for k in kinds}
    # which designs are the survival-optimised ones
    if optimised is None:
        optimised = [n for n, d in use.items() if d["objective"] == "survive" or "surviv" in n]
    if not optimised and "sensor" in kinds:
        for rname in rigs:
            names = [n for n in res["designs"] if res["designs"][n]["rig"] == rname]
            if names:
                optimised.append(max(names, key=lambda n: res["designs"][n]["worst"]["sensor"]["max_magnitude"] or 0))
    optimised = [n for n in optimised if n in res["designs"]]
    res["optimised"] = optimised
    # (b) trade-off curves, sensor offsets only
    t0 = time.perf_counter()
    res["tau_curve"], res["resolution_curve"] = {}, {}
    for rname, rig in rigs.items():
        opt = [n for n in optimised if res["designs"][n]["rig"] == rname]
        if not opt:
            continue
        gl = [Gains.from_vector(use[n]["gains"]) for n in opt for _ in taus_s]
        env = survival_envelope(rig, gl, kinds=("sensor",), tolerance=tolerance, duration_s=duration_s,
                                derivative_filter_s=[t for _ in opt for t in taus_s], predict=False,
                                max_rounds=curve_max_rounds)
        w = _worst_of(env, "sensor")
        for a, n in enumerate(opt):
            res["tau_curve"][n] = []
            for b, t in enumerate(taus_s):
                i = a * len(taus_s) + b
                we = env.worst(i)["sensor"]
                res["tau_curve"][n].append({"derivative_filter_s": t, "worst_sensor_m": float(w[i]),
                                            "converged": bool(env.converged[i].all()),
                                            "levitates_at_rest": env.rest[i]["levitated"],
                                            "worst_case": f"{we['ball']}{we['sign']}",
                                            "failure_mode": we["failure_mode"], "bound_by": we["bound_by"]})
        res["tau_curve_wall_time_s"] = env.wall_time_s
        for n in opt:
            res["resolution_curve"][n] = []
        for f in resolution_factors:
            r2 = rig.replace(sensor=dataclasses.replace(rig.sensor, resolution_m=rig.sensor.resolution_m * f))
            env = survival_envelope(r2, [Gains.from_vector(use[n]["gains"]) for n in opt], kinds=("sensor",),
                                    tolerance=tolerance, duration_s=duration_s,
                                    derivative_filter_s=[res["designs"][n]["derivative_filter_s"] for n in opt],
                                    predict=False, max_rounds=curve_max_rounds)
            w = _worst_of(env, "sensor")
            for a, n in enumerate(opt):
                res["resolution_curve"][n].append({"resolution_factor": f, "resolution_m": r2.sensor.resolution_m,
                                                   "worst_sensor_m": float(w[a]),
                                                   "levitates_at_rest": env.rest[a]["levitated"],
                                                   "converged": bool(env.converged[a].all()),
                                                   "rest_jitter_m": env.rest[a]["rest_jitter_m"]})
    # the reference prefilter: the optimised designs' reference envelopes at every τ_r of PREFILTERS_S
    res["prefilter_curve"] = {}
    for rname, rig in rigs.items():
        opt = [n for n in optimised if res["designs"][n]["rig"] == rname]
        if not opt:
            continue
        for n in opt:
            res["prefilter_curve"][n] = []
        for tr in PREFILTERS_S:
            r2 = rig.replace(controller=dataclasses.replace(rig.controller, reference_filter_s=tr))
            env = survival_envelope(r2, [Gains.from_vector(use[n]["gains"]) for n in opt], kinds=("reference",),
                                    tolerance=tolerance, duration_s=duration_s,
                                    derivative_filter_s=[res["designs"][n]["derivative_filter_s"] for n in opt],
                                    predict=False)
            for a, n in enumerate(opt):
                we = env.worst(a)["reference"]
                res["prefilter_curve"][n].append({"reference_filter_s": tr, "worst_reference_m": we["max_magnitude"],
                                                  "worst_case": f"{we['ball']}{we['sign']}",
                                                  "failure_mode": we["failure_mode"], "bound_by": we["bound_by"],
                                                  "converged": bool(env.converged[a].all()),
                                                  "is_files": tr == rig.controller.reference_filter_s})
    res["wall_time_s"]["curves"] = time.perf_counter() - t0
    res["decay_scatter"] = [{"design": n, "rig": d["rig"], "decay_rate_1_s": d["decay_rate_1_s"],
                             "worst_sensor_m": d["worst"]["sensor"]["max_magnitude"] if "sensor" in d["worst"]
                             else None} for n, d in res["designs"].items()]
    # (c) the paper's 60 µm experiment, simulated directly
    t0 = time.perf_counter()
    runs = []
    for rname, (env, names, gl, taus) in envs.items():
        rig = rigs[rname]
        spd = [[Step(k, j, s * STEP_60_M, 0.1) for k in ("reference", "sensor") for j in range(rig.n_balls)
                for s in (1, -1)] for _ in names]
        r, design_of, steps = _run_steps(rig, gl, taus, spd)
        jit = np.array([[env.rest[d]["rest_jitter_m"][b] for b in rig.ball_names] for d in design_of])
        ok = survivable(rig, r, jit)
        for i, st in enumerate(steps):
            runs.append({"design": names[design_of[i]], "rig": rname, "kind": st.kind,
                         "ball": rig.ball_names[st.ball], "sign": "+" if st.value > 0 else "-",
                         "magnitude_m": abs(st.value), "survived": bool(ok[i]),
                         "failure": None if ok[i] else (r.failure[i] or "still moving at the end"),
                         "failure_time_s": None if ok[i] or not math.isfinite(r.failure_time_s[i])
                         else float(r.failure_time_s[i])})
    largest: dict = {}
    for k in ("reference", "sensor"):
        if k not in kinds:
            continue
        for n, d in res["designs"].items():
            for b in {e["ball"] for e in d["entries"] if e["kind"] == k}:
                es = [e for e in d["entries"] if e["kind"] == k and e["ball"] == b]
                both = min((e["max_magnitude"] if e["max_magnitude"] is not None else math.inf) for e in es)
                key = f"{d['rig']}/{k}/{b}"
                if key not in largest or both > largest[key]["max_magnitude_both_signs"]:
                    lim = min(es, key=lambda e: e["max_magnitude"] if e["max_magnitude"] is not None else math.inf)
                    largest[key] = {"rig": d["rig"], "kind": k, "ball": b, "design": n,
                                    "max_magnitude_both_signs": both, "sign": lim["sign"],
                                    "failure_mode": lim["failure_mode"], "bound_by": lim["bound_by"]}
    any_ok = {}
    for run in runs:
        key = f"{run['rig']}/{run['kind']}/{run['ball']}"
        any_ok.setdefault(key, {"rig": run["rig"], "kind": run["kind"], "ball": run["ball"],
                                "designs_surviving_both_signs": []})
    for key, v in any_ok.items():
        for n in res["designs"]:
            rs = [x for x in runs if x["design"] == n and f"{x['rig']}/{x['kind']}/{x['ball']}" == key]
            if rs and all(x["survived"] for x in rs):
                v["designs_surviving_both_signs"].append(n)
    res["step60"] = {"magnitude_m": STEP_60_M, "runs": runs, "any_survives": any_ok,
                     "failures": dict(Counter(x["failure"].split(":")[0] for x in runs if x["failure"])),
                     "largest_survived": largest, "wall_time_s": time.perf_counter() - t0}
    res["wall_time_s"]["step60"] = res["step60"]["wall_time_s"]
    res["kick_bound"] = kick_bounds(rigs, res["designs"])
    res["independent_check"] = independent_check(problems, use.get(SHIPPED), rigs.get("sun2018"), tolerance,
                                                 kinds=independent_kinds, phases=independent_phases,
                                                 fraction_phases=fraction_phases, fraction_points=fraction_points,
                                                 step_set=step_set, spec_phases=spec_phases,
                                                 below_fractions=below_fractions)
    res["plots"] = _survival_plots(res, out) if plots else []
    res["wall_time_s"]["total"] = time.perf_counter() - t_all
    return res


def kick_bounds(rigs: dict, designs: dict) -> list[dict]:
    """Per design and ball: the reference step at which the first command's derivative kick alone reaches the
    servo's speed limit, ω_max·J / (kd3·|kp_j|) (a step Δr moves the command by kp_j·Δr at once, and the servo's
    derivative on the error turns that into Δθ̇ = (kd3/J)·kp_j·Δr), beside the simulated reference limit. With the
    file's reference prefilter τ_r the first command moves by kp_j·Δr·T/(τ_r + T): the bound grows by (τ_r + T)/T."""
    out = []
    for n, d in designs.items():
        rig = rigs[d["rig"]]
        sv = rig.servo
        if sv is None or sv.derivative_on != "error" or sv.max_speed_rad_s is None:
            continue
        T, tr = rig.controller.sample_time_s, rig.controller.reference_filter_s
        for j, b in enumerate(rig.ball_names):
            kp = abs(d["gains"][2 * j])
            lims = [e["max_magnitude"] for e in d["entries"] if e["kind"] == "reference" and e["ball"] == b
                    and e["max_magnitude"] is not None]
            out.append({"design": n, "rig": d["rig"], "ball": b, "kp_rad_per_m": kp,
                        "reference_filter_s": tr,
                        "kick_bound_m": sv.max_speed_rad_s * sv.inertia_kg_m2 / (sv.kd3_N_m_s_per_rad * kp)
                        * (tr + T) / T,
                        "reference_limit_m": min(lims) if lims else None})
    return out


def _independent_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location("independent_sim", INDEPENDENT_SIM)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def independent_check(problems: Path, design: dict | None, rig, tolerance: float,
                      kinds=("sensor", "reference"), phases: int = PHASES_CHECK,
                      fraction_phases: int = FRACTION_PHASES, fraction_points: int = FRACTION_POINTS,
                      step_set=STEP_SET, spec_phases: int = SPEC_PHASES,
                      below_fractions=BELOW_SPEC_FRACTIONS) -> dict | None:
    """The shipped design in the independent simulator and in tuner.

    On the same discretisation (both at ``step_set[0]`` RK4 steps a sample, tuner's default): each simulator's
    own bisected envelope, case by case, at ``phases`` quantisation phases, at ``tuner survive``'s default
    (:data:`tuner.sim.survival.PHASES`) and at phase 0 alone, and the failing
    fraction over ``fraction_phases`` phases trial by trial. At every other step of ``step_set``: tuner's envelope
    (how far a limit moves with the integration step, the part no implementation removes) and, at the second,
    the independent envelope too. The file's ``tuning.disturbances`` run exactly at ``spec_phases`` phases and
    every step of ``step_set`` in both simulators, and :func:`below_spec` at ``below_fractions`` of them."""
    from tuner.sim.survival import check_disturbance_spec, survival_envelope
    if design is None or rig is None:
        return None
    t0 = time.perf_counter()
    ind = _independent_module()
    irig = ind.Rig(str(Path(problems) / "sun2018.yaml"))
    tau = _tau(rig, design)
    gains = design["gains"]
    trig = _with_tau(rig, tau)
    base = step_set[0]
    out: dict = {"simulator": str(INDEPENDENT_SIM.relative_to(INDEPENDENT_SIM.parents[2])), "gains": gains,
                 "derivative_filter_s": tau, "tolerance": tolerance, "kinds": list(kinds), "phases": phases,
                 "substeps": base, "step_set": list(step_set), "by_phases": {}, "by_substeps": {}}

    def compare(P, n_sub):
        ev = ind.Evaluator(irig, gains, tau, substeps=n_sub)
        ev.phases = P
        rest = ev.rest()
        ienv, _ = ind.envelope(ev, list(kinds), tol=tolerance)
        tenv = survival_envelope(trig, Gains.from_vector(gains), kinds=kinds, tolerance=tolerance,
                                 derivative_filter_s=tau, phases=P, predict=False, substeps=n_sub)
        te = {(e["kind"], e["ball"], e["sign"]): e for e in tenv.entries()}
        rows = []
        for e in ienv:
            t = te[(e["kind"], e["ball"], e["sign"])]
            im, tm = e["max_magnitude"], t["max_magnitude"]
            rows.append({"kind": e["kind"], "ball": e["ball"], "sign": e["sign"], "independent_max_m": im,
                         "tuner_max_m": tm, "relative_difference": (tm - im) / im if im and tm else None,
                         "independent_failure_mode": e["failure_mode"], "tuner_failure_mode": t["failure_mode"],
                         "independent_failing_below_max_m": e["failing_below_max"],
                         "independent_survived_above_failing_m": e["survived_above_failing"]})
        for e, r in zip(ienv, rows):              # a disagreement beyond the tolerance: why (diagnose_disagreement)
            if r["relative_difference"] is not None and abs(r["relative_difference"]) > tolerance:
                t = te[(e["kind"], e["ball"], e["sign"])]
                low_t = r["tuner_max_m"] < r["independent_max_m"]
                r["diagnosis"] = diagnose_disagreement(
                    trig, ind, irig, gains, tau, (e["kind"], rig.ball_names.index(e["ball"]), 1 if e["sign"] == "+"
                                                  else -1), (t if low_t else e)["failing_magnitude"], P, n_sub,
                    tenv.rest[0]["rest_jitter_m"], "tuner" if low_t else "independent")
        diffs = [abs(float(r["relative_difference"])) for r in rows if r["relative_difference"] is not None]
        return {"rows": rows, "independent_substeps": ev.substeps, "tuner_substeps": n_sub,
                "independent_trials": ev.nsim, "independent_rest_jitter_m": rest["rest_jitter_m"],
                "independent_rest_band_m": rest["rest_band_m"], "tuner_rest_jitter_m": tenv.rest[0]["rest_jitter_m"],
                "within_tolerance": int(sum(d <= tolerance for d in diffs)), "cases": len(rows),
                "largest_difference": max(diffs) if diffs else None,
                "median_difference": float(np.median(diffs)) if diffs else None}

    # the check's phases, `tuner survive`'s default (what a user's envelope runs at) and phase 0 alone
    for P in dict.fromkeys((phases, PHASES, 1)):
        out["by_phases"][str(P)] = compare(P, base)
    if len(step_set) > 1:                          # the same comparison at the second step
        out["second_step"] = compare(phases, step_set[1])
    # tuner alone at every step: how far each limit moves with the integration
    base_rows = out["by_phases"][str(phases)]["rows"]
    for n_sub in step_set:
        if n_sub == base:
            lim = [r["tuner_max_m"] for r in base_rows]
        elif len(step_set) > 1 and n_sub == step_set[1]:
            lim = [r["tuner_max_m"] for r in out["second_step"]["rows"]]
        else:
            env = survival_envelope(trig, Gains.from_vector(gains), kinds=kinds, tolerance=tolerance,
                                    derivative_filter_s=tau, phases=phases, predict=False, substeps=n_sub)
            te = {(e["kind"], e["ball"], e["sign"]): e["max_magnitude"] for e in env.entries()}
            lim = [te[(r["kind"], r["ball"], r["sign"])] for r in base_rows]
        out["by_substeps"][str(n_sub)] = lim
    spread = []
    for i, r in enumerate(base_rows):
        v = [out["by_substeps"][str(n)][i] for n in step_set]
        spread.append(max(v) / min(v) - 1 if min(v) else None)
    out["step_spread"] = spread
    # the file's specification, run exactly, in both simulators, at every step
    spec = []
    cases, spec_m = _spec_cases(rig)
    for n_sub in step_set:
        code = _independent_failures(ind, irig, gains, tau, cases, spec_m[:, None], spec_phases, n_sub)[:, 0, :]
        runs = [{"kind": k, "ball": rig.ball_names[j], "sign": "+" if sg > 0 else "-", "magnitude": float(m),
                 "phases_failed": int(np.sum(c != 0)),
                 "failure_modes": sorted({ind.FAIL_NAMES[int(f)] for f in c if f})}
                for (k, j, sg), m, c in zip(cases, spec_m, code)]
        tc = check_disturbance_spec(trig, Gains.from_vector(gains), phases=spec_phases, substeps=n_sub)
        spec.append({"substeps": n_sub, "phases": spec_phases, "runs": runs,
                     "independent_runs": len(runs) * spec_phases,
                     "independent_failed": int(sum(r["phases_failed"] for r in runs)),
                     "tuner_runs": tc["runs"] - 1, "tuner_failed": tc["disturbed_runs_failed"],
                     "tuner_failures": tc["failures"][:10]})
    out["spec_check"] = spec
    out["spec_met"] = all(d["independent_failed"] == 0 and d["tuner_failed"] == 0 for d in spec)
    if below_fractions:
        out["below_spec"] = below_spec(rig, irig, ind, gains, tau, out["by_phases"][str(phases)]["tuner_rest_jitter_m"],
                                       fractions=below_fractions, phases=spec_phases, tuner_steps=step_set,
                                       independent_steps=step_set[:2])
    lims = [x for d in out["by_phases"].values() for r in d["rows"] for x in (r["tuner_max_m"], r["independent_max_m"])
            if x]
    if lims and fraction_phases:
        out["failing_fraction"] = failing_fraction(
            rig, irig, ind, gains, tau, kinds, np.linspace(0.6 * min(lims), 1.3 * max(lims), fraction_points),
            fraction_phases, out["by_phases"][str(phases)]["tuner_rest_jitter_m"], substeps=base,
            other_substeps=step_set[1] if len(step_set) > 1 else None)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def diagnose_disagreement(trig, ind, irig, gains, tau: float, case, magnitude: float, phases: int,
                          substeps: int, tuner_jitter_m: dict, lower: str) -> dict:
    """Why two bisected limits differ by more than the tolerance: the first failing magnitude of the lower one,
    run at every phase in both simulators (each with its own survival rule), and for every phase whose outcome
    differs, the two trajectories side by side: when they separate (the largest |Δz| of any ball up to 0.2 s and
    0.3 s, and the first time it exceeds a tenth of a sensor resolution) and each run's failure mode with its
    final peak-to-peak span relative to the rest band. Runs that agree to rounding until after the disturbance
    has been answered and part only at the open-loop rate are decided by rounding, not by the implementation."""
    from tuner.sim.batch import phased, rest_band, survivable
    from tuner.sim.simulate import Step, controller_config, simulate
    k, j, sg = case
    mags = np.array([[magnitude]])
    ev = ind.Evaluator(irig, gains, tau, substeps=substeps)
    ev.rest()
    a = _tuner_failures(trig, gains, tau, [case], mags, phases, tuner_jitter_m, substeps)[0, 0]
    b = _independent_failures(ind, irig, gains, tau, [case], mags, phases, substeps, ev=ev)[0, 0]
    g = Gains.from_vector(gains)
    jit = np.array([[tuner_jitter_m[n] for n in trig.ball_names]])
    band = rest_band(trig, jit)[0]
    T = trig.controller.sample_time_s
    differing = []
    for p in np.flatnonzero(a != (b != 0)):
        r = simulate(trig, controller_config(trig, g), steps=phased(trig, Step(k, j, sg * magnitude, 0.1), int(p),
                                                                    phases), duration_s=1.0, substeps=substeps)
        o = ind.simulate(irig, np.asarray(gains)[0::2][:, None], np.asarray(gains)[1::2][:, None], tau, kind=[k],
                         ball=np.array([j]), mag=np.array([sg * magnitude]), phase=np.array([p / phases * irig.res]),
                         substeps=substeps, record=True)
        zi = o["trace"]["z"]
        n = min(len(r.t), len(zi) - 1)
        d = np.max(np.abs(r.z[:n] - zi[1:n + 1]), axis=1)      # tuner's z[k] is at t[k] + T, the other's at t[k]
        t = r.t[:n] + T
        apart = np.flatnonzero(d > 0.1 * trig.sensor.resolution_m)
        span = r.extras["final_span_per_ball_m"][0]
        differing.append({
            "phase": int(p),
            "tuner_failure_mode": r.failure[0] or (None if survivable(trig, r, jit)[0] else "still moving"),
            "independent_failure_mode": ind.FAIL_NAMES[int(b[p])],
            "tuner_span_over_band": float(np.max(span / band)),
            "independent_span_over_band": float(np.max(o["pp"][:, 0] / ev.band)),
            "difference_to_0_2_s_m": float(np.max(d[t <= 0.2])), "difference_to_0_3_s_m": float(np.max(d[t <= 0.3])),
            "apart_by_a_tenth_resolution_s": float(t[apart[0]]) if apart.size else None})
    return {"magnitude_m": float(magnitude), "lower": lower, "phases": phases, "tuner_failed_phases": int(a.sum()),
            "independent_failed_phases": int(np.sum(b != 0)), "differing_phases": differing}


def diagnosis_text(dg: dict) -> str:
    """One sentence from :func:`diagnose_disagreement`'s record."""
    other = "independent" if dg["lower"] == "tuner" else "tuner"
    parts = [f"at {dg['lower']}'s first failing magnitude, {_um(dg['magnitude_m'])}, {dg['tuner_failed_phases']} of "
             f"{dg['phases']} phases fail in tuner and {dg['independent_failed_phases']} in the independent simulator"]
    for x in dg["differing_phases"]:
        mode = x[f"{dg['lower']}_failure_mode"]
        parts.append(
            f"phase {x['phase']}: {dg['lower']} {mode}"
            + (f" (final span {_g(x[dg['lower'] + '_span_over_band'], '.4g')}× the rest band)" if mode == "still moving"
               else "")
            + f", {other} {x[other + '_failure_mode'] or 'survived'} (span {_g(x[other + '_span_over_band'], '.2g')}× "
            f"the band); the two runs differ by {_g(x['difference_to_0_2_s_m'], '.1e')} m up to 0.2 s and "
            f"{_g(x['difference_to_0_3_s_m'], '.1e')} m up to 0.3 s"
            + (f", by a tenth of a resolution at {_g(x['apart_by_a_tenth_resolution_s'], '.3g')} s"
               if x["apart_by_a_tenth_resolution_s"] is not None else ", never by a tenth of a resolution"))
    if not dg["differing_phases"]:
        parts.append("every phase gives the same outcome in both: the two bisections tested different magnitudes "
                     "of a non-monotone edge")
    return "; ".join(parts) + "."


def diagnosis_brief(row: dict) -> str:
    """The README's short form of a compared row's diagnosis (:func:`diagnose_disagreement`)."""
    dg = row["diagnosis"]
    low = dg["lower"]
    runs = [f"one run at {low}'s first failing magnitude, phase {x['phase']}, fails there ({x[low + '_failure_mode']}"
            + (f", {x[low + '_span_over_band']:.4g}× the rest band" if x[low + "_failure_mode"] == "still moving"
               else "")
            + f") and not in the other, the two trajectories {x['difference_to_0_2_s_m']:.0e} m apart up to 0.2 s "
            "(rounding, amplified by the open loop)" for x in dg["differing_phases"]]
    return (f"{row['kind']} {row['ball']} {row['sign']} ({row['relative_difference'] * 100:+.2g} %): "
            + ("; ".join(runs) if runs else "the same outcome in both at its first failing magnitude (the bisections "
               "tested different magnitudes of a non-monotone edge)"))


def _cases(rig, kinds) -> list[tuple[str, int, int]]:
    return [(k, j, sg) for k in kinds for j in range(rig.n_balls) for sg in (1, -1)]


def _tuner_failures(trig, gains, tau: float, cases, mags, phases: int, jitter_m: dict, substeps: int) -> np.ndarray:
    """tuner: failed per (case, magnitude, phase), ``mags`` (cases, n) per case, through the envelope's own runner
    and survival test (one design, index 0, for every trial)."""
    from tuner.sim.batch import run_batch
    from tuner.sim.simulate import controller_config

    g = Gains.from_vector(gains)
    runs = [(0, k, j, sg * float(m)) for (k, j, sg), row in zip(cases, mags) for m in row]
    jit = np.array([[[jitter_m[b] for b in trig.ball_names]]])          # (design, plant, ball): measured already
    b = run_batch(trig, controller_config(trig, g), np.array([g.kp]), np.array([g.kd]), np.array([tau]), runs,
                  phases=phases, duration_s=1.0, substeps=substeps, jitter=jit)
    return (~b.survived[:, 0, :]).reshape(len(cases), mags.shape[1], phases)


def _independent_failures(ind, irig, gains, tau: float, cases, mags, phases: int, substeps: int,
                          ev=None) -> np.ndarray:
    """The independent simulator: its failure code per (case, magnitude, phase), 0 when the run survived (its own
    rest rule: a run that levitates but does not rest is ``FAIL_MOVING``); one batch. ``ev``: an Evaluator of the
    same design and step whose rest() has run (default: a new one)."""
    if ev is None:
        ev = ind.Evaluator(irig, gains, tau, substeps=substeps)
        ev.rest()
    C, n = mags.shape
    kinds = [k for k, _, _ in cases for _ in range(n * phases)]
    balls = np.repeat([j for _, j, _ in cases], n * phases)
    values = np.repeat(np.array([sg for _, _, sg in cases])[:, None] * mags, phases, axis=1).ravel()
    o = ev.run(kinds, balls, values, phase=np.tile(np.arange(phases) / phases * irig.res, C * n))
    code = o["fail"].copy()
    code[(code == 0) & np.any(o["pp"] > ev.band[:, None], axis=0)] = ind.FAIL_MOVING
    return code.reshape(C, n, phases)


def _spec_cases(rig) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """The file's tuning.disturbances as cases (kind, ball, sign), each ball for ``each``, and their magnitudes."""
    cases, mags = [], []
    for dist in rig.tuning.disturbances:
        for j in (range(rig.n_balls) if dist.ball == "each" else [rig.ball_names.index(dist.ball)]):
            for sg in (1, -1):
                cases.append((dist.kind, j, sg))
                mags.append(dist.magnitude)
    return cases, np.array(mags, float)


def failing_fraction(rig, irig, ind, gains, tau: float, kinds, mags, phases: int, tuner_jitter_m: dict, *,
                     substeps: int = 2, other_substeps: int | None = None) -> dict:
    """Per case (kind, ball, sign): the fraction of ``phases`` quantisation phases that fail at each magnitude of
    ``mags``, in tuner and in the independent simulator (both at ``substeps`` RK4 steps a sample), with the same
    survival test as the envelopes (each simulator's own rest band). Summaries per case and simulator:
    ``onset_m``, the smallest magnitude at which any phase fails; ``phase_mean_limit_m``, the mean over the phases
    of each phase's first failing magnitude (a phase that never fails on the grid counts at the grid's end: then
    ``censored``), the limit expected for a disturbance that arrives at a random point of the limit cycle;
    ``mean_abs_difference``, the mean over the grid of |fraction_tuner − fraction_independent|. Trial by trial:
    ``trials_differing``, the runs whose outcome differs between the simulators, and, with ``other_substeps``,
    ``trials_differing_other_step``, those whose outcome in tuner changes from ``substeps`` to ``other_substeps``."""
    t0 = time.perf_counter()
    trig = _with_tau(rig, tau)
    cases = _cases(rig, kinds)
    n, P = len(mags), phases
    M = len(cases) * n * P
    grid = np.tile(np.asarray(mags, float), (len(cases), 1))
    t_fail = _tuner_failures(trig, gains, tau, cases, grid, P, tuner_jitter_m, substeps)
    t1 = time.perf_counter()
    o_fail = _tuner_failures(trig, gains, tau, cases, grid, P, tuner_jitter_m, other_substeps) \
        if other_substeps else None
    t2 = time.perf_counter()
    i_fail = _independent_failures(ind, irig, gains, tau, cases, grid, P, substeps) != 0

    def summary(F):                      # F: (magnitudes, phases) of failures
        anyf, ever = F.any(axis=1), F.any(axis=0)
        first = np.where(ever, np.asarray(mags)[np.argmax(F, axis=0)], mags[-1])
        return {"onset_m": float(mags[np.argmax(anyf)]) if anyf.any() else None,
                "phase_mean_limit_m": float(np.mean(first)), "censored": int(np.sum(~ever))}

    rows = []
    for c, (k, j, sg) in enumerate(cases):
        ft, fi = t_fail[c].mean(axis=1), i_fail[c].mean(axis=1)
        st, si = summary(t_fail[c]), summary(i_fail[c])
        row = {"kind": k, "ball": rig.ball_names[j], "sign": "+" if sg > 0 else "-",
               "tuner_fraction": ft.tolist(), "independent_fraction": fi.tolist(),
               "tuner": st, "independent": si,
               "phase_mean_difference": st["phase_mean_limit_m"] / si["phase_mean_limit_m"] - 1,
               "mean_abs_difference": float(np.mean(np.abs(ft - fi))),
               "trials_differing": int(np.sum(t_fail[c] != i_fail[c])), "trials_failing_tuner": int(t_fail[c].sum())}
        if o_fail is not None:
            row["trials_differing_other_step"] = int(np.sum(t_fail[c] != o_fail[c]))
        rows.append(row)
    out = {"phases": P, "magnitudes_m": [float(x) for x in mags], "rows": rows, "trials_per_simulator": M,
           "substeps": substeps, "trials_differing": int(np.sum(t_fail != i_fail)),
           "wall_time_s": {"tuner": t1 - t0, "independent": time.perf_counter() - t2}}
    if o_fail is not None:
        out["other_substeps"] = other_substeps
        out["trials_differing_other_step"] = int(np.sum(t_fail != o_fail))
        out["wall_time_s"]["tuner_other_step"] = t2 - t1
    return out


def below_spec(rig, irig, ind, gains, tau: float, tuner_jitter_m: dict, *, fractions=BELOW_SPEC_FRACTIONS,
               phases: int = SPEC_PHASES, tuner_steps=STEP_SET, independent_steps=STEP_SET[:2]) -> dict:
    """Every disturbance of the file's ``tuning.disturbances`` (each ball, both signs) at ``fractions`` of its
    magnitude × ``phases`` phases, in tuner at each of ``tuner_steps`` and in the independent simulator at each of
    ``independent_steps`` RK4 steps a sample: how many runs fail at or below the specified magnitude, the smallest
    magnitude that fails, and, with no failure in n runs, the one-sided 95 % upper bound 3/n on the probability
    that a run fails (the rule of three), a disturbance arriving at a random point of the limit cycle."""
    t0 = time.perf_counter()
    trig = _with_tau(rig, tau)
    cases, spec_m = _spec_cases(rig)
    mags = spec_m[:, None] * np.asarray(fractions, float)[None, :]
    sims = [("tuner", n, lambda n=n: _tuner_failures(trig, gains, tau, cases, mags, phases, tuner_jitter_m, n))
            for n in tuner_steps]
    sims += [("independent", n, lambda n=n: _independent_failures(ind, irig, gains, tau, cases, mags, phases, n) != 0)
             for n in independent_steps]
    rows = []
    for name, n_sub, run in sims:
        t1 = time.perf_counter()
        F = run()
        runs = int(F.size)
        failed = int(F.sum())
        bad = [float(mags[c, m]) for c, m, _ in zip(*np.nonzero(F))]
        rows.append({"simulator": name, "substeps": n_sub, "runs": runs, "failed": failed,
                     "smallest_failing_m": min(bad) if bad else None,
                     "failing_cases": sorted({f"{cases[c][0]} {rig.ball_names[cases[c][1]]} "
                                              f"{'+' if cases[c][2] > 0 else '-'}" for c, _, _ in zip(*np.nonzero(F))}),
                     "upper_95_failure_probability": 3.0 / runs if not failed else None,
                     "wall_time_s": time.perf_counter() - t1})
    return {"fractions": [float(x) for x in fractions], "phases": phases, "cases": len(cases), "rows": rows,
            "wall_time_s": time.perf_counter() - t0}


def _survival_plots(s: dict, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.report.plots import save_figure

    written = []
    if s["tau_curve"]:
        fig, ax = plt.subplots(figsize=(6, 4))
        for n, pts in s["tau_curve"].items():
            ax.plot([p["derivative_filter_s"] * 1e3 for p in pts], [p["worst_sensor_m"] * 1e6 for p in pts], "o-",
                    label=n)
        ax.set_xlabel("derivative filter τ [ms]")
        ax.set_ylabel("worst survivable sensor offset [µm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        save_figure(fig, out / "survival-vs-tau.png")
        written.append("survival-vs-tau.png")
    if s["resolution_curve"]:
        fig, ax = plt.subplots(figsize=(6, 4))
        for n, pts in s["resolution_curve"].items():
            ax.plot([p["resolution_m"] * 1e6 for p in pts], [p["worst_sensor_m"] * 1e6 for p in pts], "o-", label=n)
        ax.set_xscale("log")
        ax.set_xlabel("sensor resolution [µm]")
        ax.set_ylabel("worst survivable sensor offset [µm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        save_figure(fig, out / "survival-vs-resolution.png")
        written.append("survival-vs-resolution.png")
    ff = (s.get("independent_check") or {}).get("failing_fraction")
    if ff:
        rows = ff["rows"]
        ncol = 4
        nrow = math.ceil(len(rows) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(12, 2.6 * nrow), sharex=True, sharey=True, squeeze=False)
        x = np.array(ff["magnitudes_m"]) * 1e6
        for ax, r in zip(axes.flat, rows):
            ax.step(x, r["independent_fraction"], where="mid", color="k", lw=1.2, label="independent")
            ax.step(x, r["tuner_fraction"], where="mid", color="C1", lw=1.0, ls="--", label="tuner")
            ax.set_title(f"{r['kind']} {r['ball']} {r['sign']}", fontsize=9)
            ax.grid(True, alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("magnitude [µm]")
        for ax in axes[:, 0]:
            ax.set_ylabel(f"failing fraction\nof {ff['phases']} phases")
        axes[0, 0].legend(fontsize=7)
        save_figure(fig, out / "failing-fraction.png")
        written.append("failing-fraction.png")
    pts = [p for p in s["decay_scatter"] if p["worst_sensor_m"] is not None]
    if pts:
        fig, ax = plt.subplots(figsize=(6, 4))
        for p in pts:
            ax.plot(p["decay_rate_1_s"], p["worst_sensor_m"] * 1e6, "o" if p["rig"] == "sun2018" else "s")
            ax.annotate(p["design"], (p["decay_rate_1_s"], p["worst_sensor_m"] * 1e6), fontsize=6)
        ax.set_xlabel("decay rate on the file's model [1/s] (negative: unstable)")
        ax.set_ylabel("worst survivable sensor offset [µm]")
        ax.grid(True, alpha=0.3)
        save_figure(fig, out / "survival-vs-decay.png")
        written.append("survival-vs-decay.png")
    return written


# ---------------------------------------------------------------- rendering
def _um(x) -> str:
    return "—" if x is None else f"{x * 1e6:.3g} µm"


def _mag(x, unit) -> str:
    if x is None:
        return "—"
    return _um(x) if unit == "m" else f"{x:.3g} {unit}"


def _yn(b) -> str:
    return "yes" if b else "no"


def _g(x, fmt=".3g") -> str:
    return "—" if x is None else format(x, fmt)


def _pct(x) -> str:
    return "—" if x is None else f"{x * 100:+.1f} %"


def render_independent(ic: dict | None, shipped: str = SHIPPED) -> list[str]:
    """The independent check of the shipped design (:func:`independent_check`), rendered from its dict."""
    if not ic:
        return ["", "## Independent check", "", "- No shipped design: the independent simulator was not run."]
    P = str(ic["phases"])
    steps = ic["step_set"]
    base = ic["substeps"]
    L = ["", "## Independent check of the shipped design", "",
         f"`{ic['simulator']}` (a simulator written from the paper and `docs/`, importing nothing from `tuner`) and "
         f"`tuner.sim.survival.survival_envelope`, on `{shipped}` (τ = {_g(ic['derivative_filter_s'] * 1e3, '.4g')} "
         f"ms), kinds {', '.join(ic['kinds'])}, tolerance {_g(ic['tolerance'] * 100)} %. Each simulator bisects with "
         "its own search; a magnitude counts as survived when every quantisation phase survives. Both integrate "
         f"with {base} RK4 steps per sample (tuner's default) unless a table says otherwise: near a limit the "
         "outcome of a run changes with the integration step (\"Integration step\" below), so two simulators "
         "are compared on the same discretisation.", ""]

    def table(d, title):
        out = [f"**{title}**: {d['within_tolerance']} of {d['cases']} limits agree within the tolerance; the "
               f"largest difference is {_g(d['largest_difference'] * 100)} %, the median "
               f"{_g(d['median_difference'] * 100)} %.", "",
               "| kind | ball | sign | independent | tuner | difference | independent failure | tuner failure |",
               "|---|---|---|---|---|---|---|---|"]
        for r in d["rows"]:
            out.append(f"| {r['kind']} | {r['ball']} | {r['sign']} | {_um(r['independent_max_m'])} | "
                       f"{_um(r['tuner_max_m'])} | {_pct(r['relative_difference'])} | "
                       f"{r['independent_failure_mode']} | {r['tuner_failure_mode']} |")
        out.append("")
        for r in d["rows"]:
            if r.get("diagnosis"):
                out += [f"- {r['kind']} {r['ball']} {r['sign']}: " + diagnosis_text(r["diagnosis"]), ""]
        return out

    L += table(ic["by_phases"][P], f"{P} phases, {base} RK4 steps a sample")
    if str(PHASES) in ic["by_phases"] and P != str(PHASES):
        L += table(ic["by_phases"][str(PHASES)], f"{PHASES} phases (`tuner survive`'s default), {base} RK4 steps a "
                   "sample")
    if "1" in ic["by_phases"] and P != "1":
        L += table(ic["by_phases"]["1"], f"phase 0 only (one run per magnitude), {base} RK4 steps a sample")
    if ic.get("second_step"):
        L += table(ic["second_step"], f"{P} phases, both at {ic['second_step']['tuner_substeps']} RK4 steps a sample")
    d = ic["by_phases"][P]
    pockets = [(r, x) for r in d["rows"] for x in r["independent_failing_below_max_m"]]
    above = [(r, x) for r in d["rows"] for x in r["independent_survived_above_failing_m"]]
    L += ["Rest jitter (largest of 8 rest runs): independent "
          + ", ".join(f"{n} {_um(v)}" for n, v in d["independent_rest_jitter_m"].items()) + "; tuner "
          + ", ".join(f"{n} {_um(v)}" for n, v in d["tuner_rest_jitter_m"].items()) + "; the rest band of both is "
          + ", ".join(f"{n} {_um(v)}" for n, v in d["independent_rest_band_m"].items())
          + " (the file's `tuning.max_rest_jitter_m`).", "",
          f"Non-monotone edges in the independent run at {P} phases: "
          + (f"{len(above)} magnitudes survived above a failing one (e.g. "
             + ", ".join(f"{_um(x)} {r['kind']} {r['ball']}{r['sign']}" for r, x in above[:3]) + ")"
             if above else "no magnitude survived above a failing one")
          + "; " + (f"{len(pockets)} failures below a reported limit" if pockets else "no failure below a reported "
                    "limit") + ".", ""]
    # the integration step
    rows = d["rows"]
    L += ["### Integration step", "",
          f"tuner's envelope at {P} phases with {', '.join(str(n) for n in steps)} RK4 steps a sample (the sample is "
          "0.1 ms). The limit is the edge of the first failing (phase, magnitude) pocket, and which runs fail near it "
          "changes with the step and does not settle as the step shrinks (\"Failing fraction\" below counts the runs "
          "that change): the spread is how far a limit is a property of the integration rather than of the rig.", "",
          "| kind | ball | sign | " + " | ".join(f"{n} steps" for n in steps) + " | spread |",
          "|---|---|---|" + "---|" * (len(steps) + 1)]
    for i, r in enumerate(rows):
        L.append(f"| {r['kind']} | {r['ball']} | {r['sign']} | "
                 + " | ".join(_um(ic["by_substeps"][str(n)][i]) for n in steps) + f" | {_pct(ic['step_spread'][i])} |")
    sp = [x for x in ic["step_spread"] if x is not None]
    if sp:
        L += ["", f"Largest spread {_g(max(sp) * 100)} %, median {_g(float(np.median(sp)) * 100)} %; the worst case "
              "of every step: sensor " + ", ".join(
                  _um(min(v for v, r in zip(ic["by_substeps"][str(n)], rows) if r["kind"] == "sensor" and v))
                  for n in steps) + (", reference " + ", ".join(
                  _um(min(v for v, r in zip(ic["by_substeps"][str(n)], rows) if r["kind"] == "reference" and v))
                  for n in steps) if any(r["kind"] == "reference" for r in rows) else "") + "."]
    # the specification
    sc = ic["spec_check"]
    L += ["", "### The file's specification, run exactly", "",
          f"Every disturbance of `tuning.disturbances` (each ball, both signs) at {sc[0]['phases']} quantisation "
          "phases, in both simulators, at every integration step:", "",
          "| RK4 steps a sample | independent: runs failed | tuner: runs failed |", "|---|---|---|"]
    for x in sc:
        L.append(f"| {x['substeps']} | {x['independent_failed']} of {x['independent_runs']} | {x['tuner_failed']} of "
                 f"{x['tuner_runs']} |")
    failed = [(x["substeps"], r) for x in sc for r in x["runs"] if r["phases_failed"]]
    n_all = sum(x["independent_runs"] + x["tuner_runs"] for x in sc)
    L += ["", ("Every run survived" if ic["spec_met"] else "Not every run survived") + f" ({n_all} runs in all)"
          + ("" if not failed else ": independent failures " + "; ".join(
              f"{r['kind']} {r['sign']}{_um(r['magnitude'])} on {r['ball']} at {n} steps: {r['phases_failed']} phases "
              f"({', '.join(r['failure_modes'])})" for n, r in failed)) + "."]
    bs = ic.get("below_spec")
    if bs:
        fr = bs["fractions"]
        L += ["", f"**Below the specification.** Every disturbance of `tuning.disturbances` at {len(fr)} magnitudes "
              f"from {_g(fr[0] * 100)} % to {_g(fr[-1] * 100)} % of its own (steps of {_g((fr[1] - fr[0]) * 100)} %) × "
              f"{bs['phases']} phases: a run that fails here is a disturbance no larger than the specification that "
              "the rig drops. *Bound*: with no failure in n runs, the one-sided 95 % upper bound 3/n on the "
              "probability that such a run fails.", "",
              "| simulator | RK4 steps a sample | runs | failed | smallest failing | failing cases | bound |",
              "|---|---|---|---|---|---|---|"]
        for r in bs["rows"]:
            L.append(f"| {r['simulator']} | {r['substeps']} | {r['runs']} | {r['failed']} | "
                     f"{_um(r['smallest_failing_m']) if r['smallest_failing_m'] else '–'} | "
                     f"{', '.join(r['failing_cases']) or '–'} | "
                     f"{_g(r['upper_95_failure_probability'] * 100, '.2g') + ' %' if r['failed'] == 0 else '–'} |")
        n_f = sum(r["failed"] for r in bs["rows"])
        n_r = sum(r["runs"] for r in bs["rows"])
        L += ["", f"In all: {n_f} of {n_r} runs failed."]
    ff = ic.get("failing_fraction")
    if ff:
        x = ff["magnitudes_m"]
        nt = ff["trials_per_simulator"]
        L += ["", "### Failing fraction", "",
              f"Every case at {len(x)} magnitudes from {_um(x[0])} to {_um(x[-1])} (steps of {_um(x[1] - x[0])}) × "
              f"{ff['phases']} quantisation phases, in both simulators at {ff['substeps']} RK4 steps a sample ({nt} "
              f"runs each; tuner {_g(ff['wall_time_s']['tuner'], '.1f')} s, independent "
              f"{_g(ff['wall_time_s']['independent'], '.1f')} s): the fraction of the phases that fail at each "
              "magnitude (`failing-fraction.png`). *Onset*: the smallest magnitude at which any phase fails. "
              "*Phase-mean limit*: the mean over the phases of each phase's first failing magnitude, the limit "
              "expected for a disturbance that arrives at a random point of the limit cycle. *Mean |Δ fraction|*: "
              "the mean over the grid of the difference of the two curves. *Runs differing*: the runs whose outcome "
              "differs between the two simulators"
              + (f", and in tuner between {ff['substeps']} and {ff['other_substeps']} RK4 steps a sample"
                 if "other_substeps" in ff else "") + ".", "",
              "| kind | ball | sign | onset, independent | onset, tuner | phase-mean limit, independent | "
              "phase-mean limit, tuner | difference | mean \\|Δ fraction\\| | runs failing (tuner) | runs differing"
              + (f" | runs changing at {ff['other_substeps']} steps |" if "other_substeps" in ff else " |"),
              "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if "other_substeps" in ff else "")]
        for r in ff["rows"]:
            cen = [f"{r[k]['censored']} phases of {k} never fail" for k in ("independent", "tuner") if r[k]["censored"]]
            L.append(f"| {r['kind']} | {r['ball']} | {r['sign']} | {_um(r['independent']['onset_m'])} | "
                     f"{_um(r['tuner']['onset_m'])} | {_um(r['independent']['phase_mean_limit_m'])} | "
                     f"{_um(r['tuner']['phase_mean_limit_m'])} | {_pct(r['phase_mean_difference'])} | "
                     f"{_g(r['mean_abs_difference'], '.3f')}" + (f" ({'; '.join(cen)})" if cen else "")
                     + f" | {r['trials_failing_tuner']} | {r['trials_differing']}"
                     + (f" | {r['trials_differing_other_step']} |" if "other_substeps" in ff else " |"))
        d = [abs(r["phase_mean_difference"]) for r in ff["rows"]]
        L += ["", f"Phase-mean limits within the {_g(ic['tolerance'] * 100)} % tolerance: "
              f"{sum(v <= ic['tolerance'] for v in d)} of {len(d)} (largest {_g(max(d) * 100)} %, median "
              f"{_g(float(np.median(d)) * 100)} %). Runs whose outcome differs between the two simulators: "
              f"{ff['trials_differing']} of {nt}"
              + (f"; runs whose outcome in tuner changes from {ff['substeps']} to {ff['other_substeps']} RK4 steps a "
                 f"sample: {ff['trials_differing_other_step']} of {nt}" if "other_substeps" in ff else "") + "."]
    L.append(f"Wall time of the check: {_g(ic['wall_time_s'], '.1f')} s.")
    return L


def render_survival(s: dict) -> str:
    st = s["settings"]
    L = ["# Survival envelopes", "",
         f"Computed by `{s['command']}` with `tuner.sim.survival.survival_envelope`: for every committed design, "
         f"kinds {', '.join(st['kinds'])}, every ball, both signs, bisection to a relative tolerance of "
         f"{_g(st['tolerance'])}, runs of {_g(st['duration_s'])} s with the disturbance at {_g(st['step_time_s'])} s "
         "(the nonlinear loop with the file's servo limits, sampling, delay, filter, quantisation and sensor range). "
         "All designs of one rig ran in one vectorised call with their own τ.", ""]
    for rname, r in s["rigs"].items():
        L.append(f"- `{rname}`: {len(r['designs'])} designs, {r['rounds']} rounds, {r['trials_simulated']} trial runs, "
                 f"{_g(r['wall_time_s'], '.1f')} s.")
    if s["unstable"]:
        L.append("- not simulated, unstable on the file's model (decay rate ≤ 0): " + "; ".join(
            f"`{n}` ({u['rig']}, {_g(u['decay_rate_1_s'], '.4g')} 1/s on {u['decay_model']})"
            for n, u in s["unstable"].items()) + ".")
    if s["skipped"]:
        L.append("- not simulated: " + "; ".join(f"`{n}` ({why})" for n, why in s["skipped"].items()) + ".")
    L += ["", "## Worst survivable disturbance per design", "",
          "| design | rig | τ [ms] | decay [1/s] (model) | " + " | ".join(
              f"worst {k} (case, mode, bound by)" for k in st["kinds"]) + " | rest jitter |",
          "|---|---|---|---|" + "---|" * len(st["kinds"]) + "---|"]
    for n, d in s["designs"].items():
        cells = []
        for k in st["kinds"]:
            e = d["worst"].get(k)
            cells.append("—" if e is None else f"{_mag(e['max_magnitude'], e['unit'])} ({e['ball']}{e['sign']}, "
                         f"{e['failure_mode']}, {e['bound_by']})")
        jit = (" / ".join(_um(v) for v in d["rest"]["rest_jitter_m"].values()) if d["rest"]["levitated"]
               else "does not rest")
        own = "" if d["tau_is_files"] else " (own)"
        L.append(f"| `{n}` | {d['rig']} | {_g(d['derivative_filter_s'] * 1e3)}{own} | "
                 f"{_g(d['decay_rate_1_s'], '.4g')} ({d['decay_model']}) | " + " | ".join(cells) + f" | {jit} |")
    L += ["", "## Every case, with the linear predictor", "",
          "The linear predictor (`Envelope.predicted`, the sampled linear loop's peaks against the room to the yoke, "
          "the sensor range, the speed limit and the angle range) beside the simulated limit.", "",
          "| design | kind | ball | sign | simulated max | failing at | failure mode | bound by | predicted | "
          "predicted / simulated |", "|---|---|---|---|---|---|---|---|---|---|"]
    for n, d in s["designs"].items():
        for e in d["entries"]:
            L.append(f"| `{n}` | {e['kind']} | {e['ball']} | {e['sign']} | {_mag(e['max_magnitude'], e['unit'])} | "
                     f"{_mag(e['failing_magnitude'], e['unit'])} | {e['failure_mode']} | {e['bound_by']} | "
                     f"{_mag(e.get('predicted_max_magnitude'), e['unit'])} ({e.get('predicted_bound_by')}) | "
                     f"{_g(e['predicted_over_simulated'])} |")
    L += ["", "Predicted / simulated over all cases:", ""]
    for k, p in s["predictor"].items():
        if p["n"]:
            L.append(f"- {k}: {p['n']} cases, from {_g(p['min'])} to {_g(p['max'])} (median {_g(p['median'])}); "
                     f"{p['within_factor_2']} of {p['n']} within a factor 2.")
    L += ["", "## What limits it", "", "Constraint reached first after the disturbance at the first failing magnitude "
          "(`bound_by`), counted over every case of every design:", ""]
    for k, c in s["bound_by_counts"].items():
        L.append(f"- {k}: " + ", ".join(f"{b} {v}" for b, v in sorted(c.items(), key=lambda x: -x[1])) +
                 "; failure modes " + ", ".join(
                     f"{b} {v}" for b, v in sorted(s["failure_mode_counts"][k].items(), key=lambda x: -x[1])) + ".")
    L += ["", "## Trade-offs of the survival-optimised design" + ("s" if len(s["optimised"]) != 1 else ""), ""]
    if not s["optimised"]:
        L.append("No survival-optimised design was given.")
    for n in s["optimised"]:
        L += [f"### `{n}`", "", "Worst survivable sensor offset against the derivative filter τ (its gains, one "
              "envelope call over the grid):", "",
              "| τ [ms] | worst sensor offset | case | failure mode | bound by | levitates at rest | converged |",
              "|---|---|---|---|---|---|---|"]
        for p in s["tau_curve"].get(n, []):
            L.append(f"| {_g(p['derivative_filter_s'] * 1e3)} | {_um(p['worst_sensor_m'])} | {p['worst_case']} | "
                     f"{p['failure_mode']} | {p['bound_by']} | {_yn(p['levitates_at_rest'])} | {_yn(p['converged'])} |")
        L += ["", "Against the sensor resolution (copies of the rig with the resolution scaled):", "",
              "| resolution × | resolution | worst sensor offset | levitates at rest | converged | rest jitter |",
              "|---|---|---|---|---|---|"]
        for p in s["resolution_curve"].get(n, []):
            L.append(f"| {_g(p['resolution_factor'])} | {_um(p['resolution_m'])} | {_um(p['worst_sensor_m'])} | "
                     f"{_yn(p['levitates_at_rest'])} | {_yn(p['converged'])} | "
                     + (" / ".join(_um(v) for v in p["rest_jitter_m"].values()) if p["levitates_at_rest"] else "—")
                     + " |")
        L.append("")
    L += ["Against the decay rate (every design, its decay on the file's model):", "",
          "| design | decay [1/s] | worst sensor offset |", "|---|---|---|"]
    for p in sorted(s["decay_scatter"], key=lambda p: p["decay_rate_1_s"]):
        L.append(f"| `{p['design']}` | {_g(p['decay_rate_1_s'], '.4g')} | {_um(p['worst_sensor_m'])} |")
    if s["plots"]:
        L += ["", "Plots: " + ", ".join(f"[{p}]({p})" for p in s["plots"]) + "."]
    st60 = s["step60"]
    L += ["", f"## The paper's {_um(st60['magnitude_m'])} experiment", "",
          "Every design simulated directly (`tuner.sim.simulate.simulate`, "
          f"`Step(kind, ball, ±{_um(st60['magnitude_m'])}, 0.1 s)`, the same survival criterion as the envelope):", ""]
    for v in st60["any_survives"].values():
        ok = v["designs_surviving_both_signs"]
        L.append(f"- {v['rig']}, {v['kind']} on {v['ball']}: " +
                 (("survived (both signs) by " + ", ".join(f"`{n}`" for n in ok)) if ok else "no design survives"))
    L.append("- failures of the " + str(len(st60["runs"])) + " runs: " +
             ", ".join(f"{k} {v}" for k, v in sorted(st60["failures"].items(), key=lambda x: -x[1])) + ".")
    L += ["", "Largest magnitude survived with both signs (from the envelopes), per rig, kind and ball:", "",
          "| rig | kind | ball | design | largest survived | limiting sign | failure mode | bound by |",
          "|---|---|---|---|---|---|---|---|"]
    for v in st60["largest_survived"].values():
        L.append(f"| {v['rig']} | {v['kind']} | {v['ball']} | `{v['design']}` | {_um(v['max_magnitude_both_signs'])} | "
                 f"{v['sign']} | {v['failure_mode']} | {v['bound_by']} |")
    kb = s.get("kick_bound") or []
    if kb:
        L += ["", "## The reference step against the servo's speed limit", "",
              "A reference step Δr on ball j moves the command by kp_j·Δr at once; the servo's derivative on the "
              "error turns that into a speed kick (kd3/J)·kp_j·Δr, so the kick alone reaches the speed limit at "
              "Δr = ω_max·J/(kd3·|kp_j|). The reference prefilter τ_r (`controller.reference_filter_s`) cuts the "
              "first command's jump to kp_j·Δr·T/(τ_r + T), which multiplies that bound by (τ_r + T)/T; the limit "
              "is then set by something else (the failure mode and bound of the envelope). Beside it the simulated "
              "reference limit (worse sign):", "",
              "| design | rig | ball | kp [rad/m] | τ_r [ms] | kick bound | simulated reference limit | "
              "limit / bound |",
              "|---|---|---|---|---|---|---|---|"]
        for r in kb:
            ratio = r["reference_limit_m"] / r["kick_bound_m"] if r["reference_limit_m"] is not None else None
            L.append(f"| `{r['design']}` | {r['rig']} | {r['ball']} | {_g(r['kp_rad_per_m'], '.4g')} | "
                     f"{_g(1e3 * r.get('reference_filter_s', 0.0))} | "
                     f"{_um(r['kick_bound_m'])} | {_um(r['reference_limit_m'])} | {_g(ratio)} |")
    pc = s.get("prefilter_curve") or {}
    if pc:
        L += ["", "## The reference prefilter", "",
              "The survival-optimised designs' worst reference step (both balls, both signs, every phase, "
              f"tolerance {s['settings']['tolerance']:g}) against the prefilter's time constant τ_r, the rest of the "
              "rig as in its file (the file's τ_r is marked):", "",
              "| design | τ_r [ms] | worst reference | case | failure mode | bound by |", "|---|---|---|---|---|---|"]
        for n, pts in pc.items():
            for p in pts:
                mark = " (file)" if p["is_files"] else ""
                L.append(f"| `{n}` | {_g(1e3 * p['reference_filter_s'])}{mark} | {_um(p['worst_reference_m'])} | "
                         f"{p['worst_case']} | {p['failure_mode']} | {p['bound_by']} |")
    L += render_independent(s["independent_check"])
    L += ["", "## How far to trust this", "",
          "- Near its limit the survived set is not an interval: the disturbance meets the quantisation limit "
          "cycle, which is chaotic, and the outcome at one magnitude flips with the integration step, the "
          "quantisation phase and the exact magnitude. Requiring every phase to survive makes a limit the edge "
          "of the first failing pocket found. Where the pockets fall moves with the integration step, not with "
          "rounding: on the same step the two simulators find the same pockets (\"Independent check\": the "
          "runs differing between them, against those changing with the step), so their agreement checks the "
          "implementation, and the spread over the steps (\"Integration step\") is how uncertain a limit is "
          "as a property of the rig. One phase alone is not enough: each simulator's own bisection then lands "
          "on different pockets of the same curve. Read each limit as the edge of the region where every tried "
          "phase and magnitude survived, uncertain by that spread, and give a specification margin below it. "
          "What does not move with the step is the failing fraction as a function of the magnitude (\"Failing "
          "fraction\" above): that curve, not one edge of it, is the reproducible description of a design's "
          "survival, and it can have a plateau (a fraction of the phases failing over a wide range of "
          "magnitudes) that no single-edge statistic summarises; a specification is best judged by many runs "
          "at and below it (\"The file's specification, run exactly\", \"Below the specification\").",
          f"- The disturbance arrives at {_g(st['step_time_s'])} s; the phases (a constant sensor offset of p/P of a "
          "resolution from t = 0) stand for where in its limit cycle the rig is when the disturbance comes.",
          "- A limit of 0 means the smallest magnitude tried already failed; a curve point marked not converged "
          f"stopped after {s['settings']['curve_max_rounds']} rounds (a design that does not rest, or fails at "
          "every magnitude, is not bisected further).",
          "- The linear predictor ignores the limits' nonlinearity and the quantisation: the ratio column says "
          "how far it is off; it is a screen, not a bound.", "",
          f"Wall time of this section: {_g(s['wall_time_s']['total'], '.1f')} s (envelopes "
          f"{_g(s['wall_time_s']['envelopes'], '.1f')} s, curves {_g(s['wall_time_s']['curves'], '.1f')} s, "
          f"{_um(st60['magnitude_m'])} runs {_g(s['wall_time_s']['step60'], '.1f')} s).", ""]
    return "\n".join(L)


# ================================================================ the sampled loop
def discrete_results(problems: Path, designs: dict[str, dict], out: Path, plots: bool = True) -> dict:
    """Padé (full) vs discrete decay and damping and the largest tolerated sample time, per design
    (:func:`tuner.report.discrete.design_table`, at the design's τ); z-plane plots per rig
    (:func:`tuner.report.discrete.plot_zplane`)."""
    from tuner.model.plant import linearise, operating_point
    from tuner.report.discrete import design_table, plot_zplane

    t0 = time.perf_counter()
    use, skipped = _usable(designs)
    rigs = _rigs(problems, [d["rig"] for d in use.values()])
    rows = []
    for n, d in use.items():
        rig = rigs[d["rig"]]
        tau = _tau(rig, d)
        row = design_table(_with_tau(rig, tau), {n: Gains.from_vector(d["gains"])})[0]
        row.update({"rig": d["rig"], "derivative_filter_s": tau, "tau_is_files": d["derivative_filter_s"] is None})
        rows.append(row)
    written = []
    if plots:
        import matplotlib
        matplotlib.use("Agg")
        for rname, rig in rigs.items():
            names = [n for n, d in use.items() if d["rig"] == rname]
            lin = linearise(operating_point(rig))
            plot_zplane(lin, {n: Gains.from_vector(use[n]["gains"]) for n in names}, Path(out) / f"zplane-{rname}.png",
                        min_decay=rig.tuning.min_decay_1_s or None, min_damping=rig.tuning.min_damping or None,
                        title=f"{rname}: sampled loop poles",
                        derivative_filter_s={n: _tau(rig, use[n]) for n in names})
            written.append(f"zplane-{rname}.png")
    return {"command": COMMAND, "rows": rows, "skipped": skipped, "plots": written,
            "min_decay_1_s": {r: rigs[r].tuning.min_decay_1_s for r in rigs},
            "min_damping": {r: rigs[r].tuning.min_damping for r in rigs},
            "wall_time_s": time.perf_counter() - t0}


def _st(m: dict) -> str:
    return f"{_g(m['decay_rate_1_s'], '.4g')} / {_g(m['min_damping'], '.3f')}" + ("" if m["stable"] else " (unstable)")


def render_discrete(d: dict) -> str:
    L = ["# The sampled loop against the Padé model", "",
         f"Computed by `{d['command']}` with `tuner.report.discrete.design_table`: per committed design the "
         "decay rate [1/s] and the smallest damping ratio on the continuous `full` model (first-order Padé of the "
         "delay) and on the `discrete` model (exact ZOH sampled loop, the controller's difference equations; "
         "s = ln(z)/T), at the design's derivative filter τ, and the largest sample time at which the sampled "
         "loop stays stable (bisection on T, the file's filter and delay).", "",
         "| design | rig | τ [ms] | full: decay / ζ | discrete: decay / ζ | discrete − full [1/s] | T [ms] | "
         "largest stable T [ms] |", "|---|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        mt = r["max_sample_time_s"]
        L.append(f"| `{r['design']}` | {r['rig']} | {_g(r['derivative_filter_s'] * 1e3)} | {_st(r['full'])} | "
                 f"{_st(r['discrete'])} | {_g(r['decay_difference_1_s'], '.3g')} | {_g(r['sample_time_s'] * 1e3)} | "
                 f"{'unstable at any T' if mt is None else _g(mt * 1e3, '.4g')} |")
    if d["skipped"]:
        L += ["", "Not computed: " + "; ".join(f"`{n}` ({why})" for n, why in d["skipped"].items()) + "."]
    if d["plots"]:
        L += ["", "z-plane poles with the unit circle, the decay circle |z| = exp(−αT) and the damping spiral of "
              "each file's spec (" + "; ".join(
                  f"{r}: α = {_g(d['min_decay_1_s'][r])} 1/s, ζ = {_g(d['min_damping'][r])}"
                  for r in d["min_decay_1_s"]) + "): "
              + ", ".join(f"[{p}]({p})" for p in d["plots"]) + "."]
    L += ["", "## How far to trust this", "",
          "The discrete figures are eigenvalues of the linear sampled loop at the equilibrium: no quantisation, "
          "no servo speed or angle limits, nominal parameters. The largest stable sample time keeps the file's "
          "filter τ and delay in samples, so the delay grows with T; it is found by bisection to a relative 1e-4 "
          "and reports 100 ms when no limit was found below it.", "",
          f"Wall time of this section: {_g(d['wall_time_s'], '.1f')} s.", ""]
    return "\n".join(L)
