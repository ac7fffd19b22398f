"""``tuner calibrate``: a calibrated parameter file from lift-off angles or a levitation log, and how precise the
measurements must be.

The fit is :mod:`tuner.model.calibration`; whether every rig of the calibrated box can be lifted from the
setpoints is the start-up bound (:mod:`tuner.analysis.startup`, and within the servo's speed limit
:mod:`tuner.tuning.startup`). Exports :func:`calibrate_report`, :func:`add_parser`, :func:`run`,
:func:`print_report`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import ParameterError, TunerInputError
from ..model.calibration import Calibration, CalibrationData, calibrate, read_calibration_data
from ..model.rig import Rig, load_rig, read_yaml, rig_from_mapping
from .startup import analytic_impossible, speed_impossible, worst_vertex_fraction

__all__ = ["calibrate_report", "add_parser", "run", "print_report", "precision_needed", "calibrated_yaml",
           "plan_report"]

#: the measurement precision factor is searched in [1/FACTOR_RANGE, FACTOR_RANGE] × the data file's
FACTOR_RANGE = 1e4
#: bisection steps of the factor (on its logarithm)
FACTOR_BISECTIONS = 30


def precision_needed(rig: Rig, data: CalibrationData, coverage: float, impossible=analytic_impossible,
                     bisections: int = FACTOR_BISECTIONS, progress=None, fit_offset: bool | None = None) -> dict:
    """The largest factor f on both standard uncertainties of ``data`` (the same points) for which every vertex of the
    calibrated box is possible by ``impossible``'s bound: the precision the measurements need. The box at f is
    the stated uncertainties' (f × σ carried through the fit), not the points' scatter, which f does not change."""
    from ..model.rig import check_box

    def bad(f: float) -> bool:
        cal_rig = calibrate(rig, data.scaled(f), coverage, by_scatter=False, fit_offset=fit_offset).rig(rig)
        try:
            check_box(cal_rig)          # a box the file could not state (a half-width >= 1, a rig without Δd > 0)
        except ParameterError:
            return True                 # holds rigs that are no rig: too wide
        return impossible(cal_rig)

    lo, hi = math.log(1 / FACTOR_RANGE), math.log(FACTOR_RANGE)
    if bad(math.exp(lo)):
        return {"factor": None, "reason": "even 1e-4 of the stated uncertainties leaves a vertex impossible: the "
                "masses' or θ0's tolerance (not calibrated here) is too wide on its own"}
    if not bad(math.exp(hi)):
        return {"factor": None, "reason": "every vertex stays possible up to 1e4 times the stated uncertainties"}
    for step in range(bisections):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if bad(math.exp(mid)) else (mid, hi)
        if progress is not None:
            progress((step + 1) / bisections)
    f = math.exp(lo)
    return {"factor": f, "angle_sd_deg": math.degrees(data.angle_sd_rad) * f, "gap_sd_m": data.gap_sd_m * f}


def calibrated_yaml(params: str | Path, cal: Calibration, rig: Rig, command: str) -> str:
    """The parameter file with the calibrated force constants, gap compensations and uncertainty box (its other
    keys as they were; comments are not kept, the header says where it came from); validated before it is returned."""
    import yaml

    from ..provenance import __version__

    data = read_yaml(params)
    cal_rig = cal.rig(rig)
    for b, fit in zip(data["balls"], cal_rig.balls):
        b["force_constant_N_m2"] = float(fit.force_constant_N_m2)
        b["gap_compensation_m"] = float(fit.gap_compensation_m)
    data.pop("magnetic_circuit", None)
    data["magnet"]["offset_deg"] = math.degrees(cal.offset_rad)
    data["uncertainty"] = {"mass_rel": cal.mass_rel, "force_constant_rel": cal.force_constant_rel,
                           "equilibrium_gap_rel": cal.equilibrium_gap_rel, "theta0_rel": cal.theta0_rel}
    body = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    rig_from_mapping(yaml.safe_load(body), source="the calibrated file")      # never write a file load_rig refuses
    if cal.offset_fitted:
        offset = ("the magnet's offset against the servo fitted (magnet.offset_deg) and theta0_rel its\n"
                  f"# {cal.coverage:g} standard uncertainties (at most the original file's tolerance)")
    else:
        offset = ("the magnet's offset kept at the original file's (not fitted: no theta0\n"
                  "# tolerance to start from, or --fix-offset)")
    head = (f"# Calibrated by `{command}` (tuner {__version__}) from {params}: force constants and gap\n"
            f"# compensations fitted to the data file's equilibrium points; the uncertainty box is {cal.coverage:g}\n"
            "# standard uncertainties of the fit in the force constants and the equilibrium gaps at theta0 (the\n"
            "# gap compensations follow from them), the masses' tolerance as stated; " + offset + ".\n"
            "# The comments of the original file are not kept.\n")
    return head + body


def _fit_files(params, data_path, coverage, fit_offset: bool | None = None) -> tuple[Rig, CalibrationData, Calibration]:
    if isinstance(coverage, bool) or not (isinstance(coverage, (int, float)) and math.isfinite(coverage)
                                          and 0 < coverage <= 10):
        raise TunerInputError("--coverage", "coverage", "must be a number in (0, 10] (standard uncertainties)",
                              coverage)
    rig = load_rig(params)
    data = read_calibration_data(data_path, rig)
    return rig, data, calibrate(rig, data, coverage, fit_offset=fit_offset)


def calibrate_report(params: str | Path, data_path: str | Path, *, coverage: float = 3.0, speed: bool = False,
                     progress=None, fitted: tuple[Rig, CalibrationData, Calibration] | None = None,
                     fit_offset: bool | None = None) -> dict:
    """The report of ``tuner calibrate`` (no file written); ``progress(fraction)`` through the speed-limited
    search (minutes); ``fitted``: the (rig, data, calibration) of these files, already computed."""
    rig, data, cal = fitted or _fit_files(params, data_path, coverage, fit_offset)
    fit_offset = cal.offset_fitted
    cal_rig = cal.rig(rig)
    th = rig.magnet.theta0_rad
    balls = []
    for b, f, nb in zip(rig.balls, cal.balls, cal_rig.balls):
        balls.append({"name": f.name, "points": f.points,
                      "force_constant_N_m2": nb.force_constant_N_m2, "force_constant_rel_sd": f.force_constant_rel_sd,
                      "gap_compensation_m": f.gap_compensation_m, "gap_compensation_rel_sd": f.gap_compensation_rel_sd,
                      "equilibrium_gap_m": f.equilibrium_gap_m(th),
                      "equilibrium_gap_rel_sd": f.equilibrium_gap_sd_m(th) / f.equilibrium_gap_m(th),
                      "correlation": f.correlation, "residual_rms_m": f.residual_rms_m,
                      "chi2_reduced": f.chi2_reduced,
                      "file_force_constant_N_m2": b.force_constant_N_m2,
                      "file_gap_compensation_m": b.gap_compensation_m})
    from ..model.plants import box_vertices
    rep: dict = {
        "params": str(params), "data": str(data_path), "coverage": float(coverage),
        "angle_sd_deg": math.degrees(data.angle_sd_rad), "gap_sd_m": data.gap_sd_m,
        "balls": balls,
        "magnet_offset": {"fitted": cal.offset_fitted, "offset_deg": math.degrees(cal.offset_rad),
                          "sd_deg": math.degrees(cal.offset_sd_rad),
                          "prior_sd_deg": math.degrees(rig.uncertainty.theta0_rel * rig.magnet.theta0_rad)
                          / math.sqrt(3) if cal.offset_fitted else None,
                          "file_offset_deg": math.degrees(rig.magnet.offset_rad)},
        "chi2_reduced": cal.chi2_reduced,
        "uncertainty": dict(cal_rig.uncertainty.__dict__),
        "file_uncertainty": dict(rig.uncertainty.__dict__),
        "startup": {"vertices": box_vertices(cal_rig).trials,
                    "worst_window_fraction": worst_vertex_fraction(cal_rig),
                    "any_command_possible": not analytic_impossible(cal_rig)},
        "precision_needed": {"any_command": precision_needed(rig, data, coverage, fit_offset=fit_offset)},
    }
    if speed and rig.servo is not None and rig.servo.max_speed_rad_s:
        rep["startup"]["speed_limited_possible"] = not speed_impossible(cal_rig)
        rep["precision_needed"]["speed_limited"] = precision_needed(rig, data, coverage, speed_impossible,
                                                                    bisections=12, progress=progress,
                                                                    fit_offset=fit_offset)
    return rep


def _pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def print_report(rep: dict) -> None:
    print(f"calibrated from {rep['data']} (angles to {rep['angle_sd_deg']:.3g} deg, gaps to "
          f"{rep['gap_sd_m'] * 1e6:.3g} um, 1 sigma; box = {rep['coverage']:g} sigma):")
    for b in rep["balls"]:
        chi = "" if b["chi2_reduced"] is None else f", reduced chi2 {b['chi2_reduced']:.3g}"
        print(f"  {b['name']}: k = {b['force_constant_N_m2']:.6g} N m2 (file {b['file_force_constant_N_m2']:.6g}) "
              f"+- {_pct(b['force_constant_rel_sd'])}, gap compensation {b['gap_compensation_m'] * 1e3:.6g} mm "
              f"(file {b['file_gap_compensation_m'] * 1e3:.6g}) +- {_pct(b['gap_compensation_rel_sd'])}, "
              f"equilibrium gap {b['equilibrium_gap_m'] * 1e3:.6g} mm +- {_pct(b['equilibrium_gap_rel_sd'])}; "
              f"{b['points']} points, correlation {b['correlation']:.3f}, residual {b['residual_rms_m'] * 1e6:.3g} um"
              + chi)
    mo = rep["magnet_offset"]
    if mo["fitted"]:
        print(f"  magnet offset: {mo['offset_deg']:.4g} deg +- {mo['sd_deg']:.3g} deg (prior from the file's theta0 "
              f"tolerance: {mo['file_offset_deg']:g} +- {mo['prior_sd_deg']:.3g} deg)")
    else:
        print(f"  magnet offset: kept at the file's {mo['file_offset_deg']:g} deg (not fitted)")
    u = rep["uncertainty"]
    print("  calibrated box: " + ", ".join(f"{k.replace('_rel', '')} {_pct(v)}" for k, v in u.items() if v))
    s = rep["startup"]
    print(f"  start-up bound on its {s['vertices']} vertices: worst window fraction {s['worst_window_fraction']:.3g}"
          f" ({'every vertex possible' if s['any_command_possible'] else 'some vertex impossible'} for any command"
          + ("" if "speed_limited_possible" not in s else
             f"; {'possible' if s['speed_limited_possible'] else 'some vertex impossible'} within the speed limit")
          + ")")
    for name, p in rep["precision_needed"].items():
        label = name.replace("_", " ")
        if p["factor"] is None:
            print(f"  precision needed ({label}): {p['reason']}")
        else:
            print(f"  precision needed ({label}): with these points, angles to {p['angle_sd_deg']:.3g} deg and gaps "
                  f"to {p['gap_sd_m'] * 1e6:.3g} um (1 sigma), {p['factor']:.3g} x the stated")
    if rep.get("out"):
        print(f"wrote {rep['out']}")



def add_parser(sub) -> None:
    import argparse

    sp = sub.add_parser(
        "calibrate", help="fit force constants, gap compensations and the magnet offset to lift-off angles or a log",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Each point of DATA is a ball in equilibrium at a gap and a servo angle: the angle at which it "
        "lifts off a stop at a known gap (measurable before anything levitates), or a rest point of a levitation "
        "log. The lift law k sin^2(theta + offset)/(gap_compensation + gap)^2 = m g gives gap = C sin(theta + offset) "
        "- gap_compensation with C = sqrt(k/(m g)) per ball and the magnet's offset shared by every ball, fitted by "
        "weighted least squares with the data file's measurement uncertainties (the offset only when the parameter "
        "file gives theta0 a tolerance, its prior; points over a wide range of angles determine it). "
        "--out writes the parameter file with the calibrated values and an uncertainty box of --coverage standard "
        "uncertainties. The report says whether every rig of that box can be lifted from the setpoints (the "
        "start-up bound of tuner startup) and how precise the same measurements must be for that.",
        epilog="DATA (YAML, units in the keys):\n"
               "  format: tuner-calibration/1\n  angle_sd_deg: 0.01\n  gap_sd_m: 2.0e-6\n"
               "  points:\n    - {ball: left, gap_m: 3.0e-3, angle_deg: 45.31}\n    - ...\n"
               "(at least 2 points at different gaps for every ball; tuner/model/calibration.py)")
    sp.add_argument("params", help="parameter file (YAML)")
    sp.add_argument("data", help="calibration data (YAML, format tuner-calibration/1)")
    sp.add_argument("--out", metavar="FILE.yaml", help="write the calibrated parameter file")
    sp.add_argument("--coverage", type=float, default=3.0, metavar="K",
                    help="half-width of the calibrated box in standard uncertainties (default 3)")
    sp.add_argument("--speed", action="store_true",
                    help="also judge the calibrated box and the precision within the servo's speed limit (minutes)")
    sp.add_argument("--fix-offset", action="store_true",
                    help="keep the file's magnet offset instead of fitting it (by default it is fitted when the file "
                         "gives theta0 a tolerance, which is the fit's prior on it)")
    sp.add_argument("--force", action="store_true", help="replace an existing --out file (never an input)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def run(args, argv: list[str], progress=None) -> dict:
    """The CLI's ``calibrate``: the target is checked first and written last, after the file validates."""
    from ..fileio import atomic_write_text, check_target

    inputs = (args.params, args.data)
    if args.out:
        check_target(args.out, force=args.force, option="--out", inputs=inputs)
    fitted = _fit_files(args.params, args.data, args.coverage, False if args.fix_offset else None)
    rep = calibrate_report(args.params, args.data, coverage=args.coverage, speed=args.speed, progress=progress,
                           fitted=fitted)
    if args.out:
        rig, _, cal = fitted
        text = calibrated_yaml(args.params, cal, rig, "tuner " + " ".join(a for a in argv if a != "--json"))
        atomic_write_text(args.out, text, force=args.force, option="--out", inputs=inputs)
        rep["out"] = str(args.out)
    return rep


def plan_report(params: str | Path, design_path: str | Path, *, stops_m, angle_sd_deg: float, gap_sd_m: float,
                rigs: int = 299, seed: int = 0, phases: int = 4, coverage: float = 3.0, progress=None) -> dict:
    """``tuner calibrate-plan``: the procedure "measure each ball's lift-off angle at the stop gaps ``stops_m`` to
    the stated precision, calibrate, run the design with the calibrated rig's setpoints" on ``rigs`` fresh rigs
    drawn from the file's box (seeded), each judged by the file's disturbance specification at ``phases``
    quantisation phases (at rest and disturbed, as ``validate --spec``); beside it the same design with the
    file's nominal setpoints on the same rigs. The measurement errors are simulated (Gaussian, seeded per rig)."""
    from .. import limits
    from ..model.calibration import liftoff_points, parse_calibration_data
    from ..model.gainsfile import load_design
    from ..model.plants import PlantSet, sample_uncertainty
    from ..sim.certificate import certificate
    from ..sim.simulate import controller_config
    from ..sim.survival import check_disturbance_spec, check_phases, require_sections

    rig = load_rig(params)
    require_sections(rig)
    if not rig.tuning.disturbances:
        raise TunerInputError(rig.source, "tuning.disturbances", "are required (the disturbances each rig must "
                              "survive after calibration)", show_value=False)
    if isinstance(rigs, bool) or not isinstance(rigs, int) or not 1 <= rigs <= limits.MAX_PLANTS:
        raise TunerInputError("--rigs", "rigs", f"must be a whole number in 1 … {limits.MAX_PLANTS}", rigs)
    if isinstance(seed, bool) or not (isinstance(seed, int) and 0 <= seed < 2 ** 32):
        raise TunerInputError("--seed", "seed", "must be a whole number in [0, 2^32)", seed)
    stops = [float(s) for s in stops_m]
    if len(stops) < 2 or len(set(stops)) < 2 or not all(math.isfinite(s) and 0 < s <= 0.1 for s in stops):
        raise TunerInputError("--stops", "stops", "must be at least two different gaps in (0, 0.1] m", stops_m)
    phases = check_phases(phases)
    design = load_design(design_path, rig)
    P = sample_uncertainty(rig, rigs, seed)
    nominal_cfg = controller_config(design.apply(rig), design.gains)
    rows = []
    for i in range(rigs):
        one = PlantSet(P.take(i), (f"draw {i} (seed {seed})",))
        raw = liftoff_points(rig, one.sample, stops, angle_sd_deg, gap_sd_m, seed=seed * 100_003 + i)
        data = parse_calibration_data(raw, rig, source="--stops/--angle-sd/--gap-sd")
        cal_rig = design.apply(calibrate(rig, data, coverage).rig(rig))
        cfg = controller_config(cal_rig, design.gains)
        cal = check_disturbance_spec(cal_rig, design.gains, config=cfg, phases=phases, plants=one)
        base = check_disturbance_spec(design.apply(rig), design.gains, config=nominal_cfg, phases=phases, plants=one)
        first = (cal["failures"] or [None])[0]
        unstable = None
        if first is not None and first.startswith("at rest"):
            from ..analysis.stability import analyse
            from ..model.plant import linearise, operating_point
            unstable = not analyse(linearise(operating_point(cal_rig)), design.gains, "discrete").stable
        rows.append((cal["passed"], base["passed"], first,
                     float(np.max(np.abs(np.subtract(cfg.setpoint_gaps_m, nominal_cfg.setpoint_gaps_m)))), unstable))
        if progress is not None:
            progress((i + 1) / rigs)
    ok = np.array([r[0] for r in rows])
    ok0 = np.array([r[1] for r in rows])
    rest = np.array([not (r[2] or "").startswith("at rest") for r in rows])
    reasons: dict = {}
    for r in rows:
        if r[2]:
            key = "at rest" if r[2].startswith("at rest") else r[2].rsplit(": ", 1)[-1]
            reasons[key] = reasons.get(key, 0) + 1
    return {"params": str(params), "design": str(design_path), "rigs": rigs, "seed": seed, "phases": phases,
            "stops_m": stops, "angle_sd_deg": float(angle_sd_deg), "gap_sd_m": float(gap_sd_m),
            "spec": [f"{d.kind}:{d.ball}:{d.magnitude:g}" for d in rig.tuning.disturbances],
            "calibrated": {"passed": int(ok.sum()), "certificate": certificate(int(ok.sum()), rigs),
                           "at_rest": certificate(int(rest.sum()), rigs), "failures": reasons,
                           "lost_at_rest_unstable": int(sum(1 for r in rows if r[4]))},
            "uncalibrated": {"passed": int(ok0.sum()), "certificate": certificate(int(ok0.sum()), rigs)},
            "setpoint_shift_max_m": float(max(r[3] for r in rows))}



def _floats(text: str, option: str) -> list[float]:
    from ..model.closed_loop import plain_numbers
    values = plain_numbers(text.rstrip().rstrip(","))
    if values is None:
        raise TunerInputError(option, option.lstrip("-"), "must be comma-separated plain decimal numbers in m", text)
    return values


def add_plan_parser(sub) -> None:
    import argparse

    sp = sub.add_parser(
        "calibrate-plan", help="will a calibration make a design hold the rigs of the box? (simulated procedure)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="For --rigs fresh rigs drawn from the file's uncertainty box: simulate measuring each ball's "
        "lift-off angle at the --stops gaps with Gaussian errors of --angle-sd and --gap-sd, calibrate (as tuner "
        "calibrate), and run the design with the calibrated rig's setpoints, judged by the file's disturbance "
        "specification at rest and disturbed at --phases quantisation phases (as validate --spec). Beside it, the "
        "same design with the file's own setpoints on the same rigs. Reports the passing counts with their "
        "Clopper-Pearson intervals and, when every rig passes, the scenario bound (299 rigs: P(fail) <= 1 % at "
        "95 %).",
        epilog="example:\n  tuner calibrate-plan problems/sun2018.yaml results/sun2018/gains/full-default.yaml "
               "--stops 3e-3,2e-3,1.2e-3 --angle-sd 0.01 --gap-sd 2e-6 --rigs 299")
    sp.add_argument("params", help="parameter file (YAML) with an uncertainty section and tuning.disturbances")
    sp.add_argument("design", help="design file (tuner-gains/2, e.g. from tune --out)")
    sp.add_argument("--stops", required=True, metavar="S1,S2,…", help="stop gaps of the lift-off measurement in m")
    sp.add_argument("--angle-sd", type=float, required=True, metavar="DEG",
                    help="standard uncertainty of each lift-off angle in degrees")
    sp.add_argument("--gap-sd", type=float, required=True, metavar="M", help="standard uncertainty of each stop gap "
                    "in m")
    sp.add_argument("--rigs", type=int, default=299, metavar="N", help="rigs drawn from the box (default 299)")
    from ..limits import seed_arg
    sp.add_argument("--seed", type=seed_arg, default=0, metavar="S", help="seed of the rigs and the errors (default 0)")
    sp.add_argument("--phases", type=int, default=4, metavar="P", help="quantisation phases (default 4)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def run_plan(args, progress=None) -> dict:
    for name, v in (("--angle-sd", args.angle_sd), ("--gap-sd", args.gap_sd)):
        if not (math.isfinite(v) and v > 0):
            raise TunerInputError(name, name.lstrip("-"), "must be > 0", v)
    return plan_report(args.params, args.design, stops_m=_floats(args.stops, "--stops"),
                       angle_sd_deg=args.angle_sd, gap_sd_m=args.gap_sd, rigs=args.rigs, seed=args.seed,
                       phases=args.phases, progress=progress)


def print_plan(rep: dict) -> None:
    c, u = rep["calibrated"], rep["uncalibrated"]
    lo, hi = c["certificate"]["interval"]
    print(f"{rep['rigs']} rigs from {rep['params']}'s box (seed {rep['seed']}), design {rep['design']}, spec "
          f"{', '.join(rep['spec'])} at {rep['phases']} phases:")
    print(f"  calibrated (lift-off at {', '.join(f'{s * 1e3:g}' for s in rep['stops_m'])} mm, angles to "
          f"{rep['angle_sd_deg']:g} deg, gaps to {rep['gap_sd_m'] * 1e6:g} um): {c['passed']} of {rep['rigs']} pass "
          f"({100 * lo:.3g}-{100 * hi:.3g} %); {c['at_rest']['passed']} levitate at rest")
    if c["failures"]:
        print("    first failures: " + ", ".join(f"{k} {v}" for k, v in c["failures"].items()))
    if c["certificate"]["scenario"]:
        print("    " + c["certificate"]["scenario"]["statement"])
    print(f"  the file's setpoints: {u['passed']} of {rep['rigs']} pass")


def findings(cal: dict, plan: dict | None) -> list[str]:
    """README bullets from ``calibration.json`` and ``calibration-plan.json`` (rendered, never typed)."""
    a = cal["precision_needed"]["any_command"]
    sl = cal["precision_needed"].get("speed_limited")
    b0 = cal["balls"][0]
    out = [f"- Calibration (`tuner calibrate`, `results/rig-as-built/`): lift-off angles at {b0['points']} stop gaps "
           f"a ball, angles to {cal['angle_sd_deg']:g}° and gaps to {cal['gap_sd_m'] * 1e6:g} µm (1σ), fix k to "
           + ", ".join(f"{100 * b['force_constant_rel_sd']:.2g} %" for b in cal["balls"]) + " and Δd to "
           + ", ".join(f"{100 * b['gap_compensation_rel_sd']:.2g} %" for b in cal["balls"]) + " (1σ, per ball)"
           + (", the rest gap at θ0 to " + ", ".join(
               f"{b['equilibrium_gap_rel_sd'] * b['equilibrium_gap_m'] * 1e6:.2g} µm" for b in cal["balls"])
              + " (k and Δd are correlated; the box varies k and the rest gap)" if "equilibrium_gap_m" in b0 else "")
           + (f"; for every vertex of the ±{cal['coverage']:g}σ box to stay possible the same points need angles "
              f"to {a['angle_sd_deg']:.2g}° (any command)" if a.get("factor") else "")
           + (f" and {sl['angle_sd_deg']:.2g}° with gaps to {sl['gap_sd_m'] * 1e6:.2g} µm within the speed limit"
              if sl and sl.get("factor") else "") + "."]
    if plan:
        c, u = plan["calibrated"], plan["uncalibrated"]
        lost = plan["rigs"] - c["at_rest"]["passed"]
        out.append(f"- Calibrate, then run the main job's gains with the calibrated setpoints (`tuner "
                   f"calibrate-plan`, {plan['rigs']} rigs from the box, the ±10 µm spec at {plan['phases']} phases): "
                   f"{c['at_rest']['passed']} of {plan['rigs']} levitate at rest and {c['passed']} pass the spec, "
                   f"against {u['passed']} with the file's setpoints; {c['lost_at_rest_unstable']} of the {lost} "
                   "still lost at rest are rigs on which the shipped gains are unstable (the sampled loop's "
                   "verdict on the calibrated rig): the gains need retuning for the rig as calibrated.")
    return out
