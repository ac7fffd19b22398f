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

from ..errors import TunerInputError
from ..model.calibration import Calibration, CalibrationData, calibrate, read_calibration_data
from ..model.rig import Rig, load_rig, read_yaml, rig_from_mapping
from .startup import analytic_impossible, speed_impossible

__all__ = ["calibrate_report", "add_parser", "run", "print_report", "precision_needed", "calibrated_yaml"]

#: the measurement precision factor is searched in [1/FACTOR_RANGE, FACTOR_RANGE] × the data file's
FACTOR_RANGE = 1e4
#: bisection steps of the factor (on its logarithm)
FACTOR_BISECTIONS = 30


def precision_needed(rig: Rig, data: CalibrationData, coverage: float, impossible=analytic_impossible,
                     bisections: int = FACTOR_BISECTIONS) -> dict:
    """The largest factor f on both standard uncertainties of ``data`` (the same points) for which every vertex of the
    calibrated box is possible by ``impossible``'s bound: the precision the measurements need."""
    def bad(f: float) -> bool:
        return impossible(calibrate(rig, data.scaled(f), coverage).rig(rig))

    lo, hi = math.log(1 / FACTOR_RANGE), math.log(FACTOR_RANGE)
    if bad(math.exp(lo)):
        return {"factor": None, "reason": "even 1e-4 of the stated uncertainties leaves a vertex impossible: the "
                "masses' or θ0's tolerance (not calibrated here) is too wide on its own"}
    if not bad(math.exp(hi)):
        return {"factor": None, "reason": "every vertex stays possible up to 1e4 times the stated uncertainties"}
    for _ in range(bisections):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if bad(math.exp(mid)) else (mid, hi)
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
    data["uncertainty"] = {"mass_rel": cal.mass_rel, "force_constant_rel": cal.force_constant_rel,
                           "gap_compensation_rel": cal.gap_compensation_rel, "theta0_rel": cal.theta0_rel}
    body = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    rig_from_mapping(yaml.safe_load(body), source="the calibrated file")      # never write a file load_rig refuses
    head = (f"# Calibrated by `{command}` (tuner {__version__}) from {params}: force constants and gap\n"
            f"# compensations fitted to the data file's equilibrium points; the uncertainty box is {cal.coverage:g}\n"
            "# standard uncertainties of the fit (the masses' and theta0's tolerances as stated). The comments of the\n"
            "# original file are not kept.\n")
    return head + body


def calibrate_report(params: str | Path, data_path: str | Path, *, coverage: float = 3.0, speed: bool = False) -> dict:
    """The report of ``tuner calibrate`` (no file written)."""
    if isinstance(coverage, bool) or not (isinstance(coverage, (int, float)) and math.isfinite(coverage)
                                          and 0 < coverage <= 10):
        raise TunerInputError("--coverage", "coverage", "must be a number in (0, 10] (standard uncertainties)",
                              coverage)
    rig = load_rig(params)
    data = read_calibration_data(data_path, rig)
    cal = calibrate(rig, data, coverage)
    cal_rig = cal.rig(rig)
    balls = []
    for b, f, nb in zip(rig.balls, cal.balls, cal_rig.balls):
        balls.append({"name": f.name, "points": f.points,
                      "force_constant_N_m2": nb.force_constant_N_m2, "force_constant_rel_sd": f.force_constant_rel_sd,
                      "gap_compensation_m": f.gap_compensation_m, "gap_compensation_rel_sd": f.gap_compensation_rel_sd,
                      "correlation": f.correlation, "residual_rms_m": f.residual_rms_m,
                      "chi2_reduced": f.chi2_reduced,
                      "file_force_constant_N_m2": b.force_constant_N_m2,
                      "file_gap_compensation_m": b.gap_compensation_m})
    from ..model.plants import box_vertices
    from .startup import _worst_vertex_fraction
    rep: dict = {
        "params": str(params), "data": str(data_path), "coverage": float(coverage),
        "angle_sd_deg": math.degrees(data.angle_sd_rad), "gap_sd_m": data.gap_sd_m,
        "balls": balls,
        "uncertainty": {"mass_rel": cal.mass_rel, "force_constant_rel": cal.force_constant_rel,
                        "gap_compensation_rel": cal.gap_compensation_rel, "theta0_rel": cal.theta0_rel},
        "file_uncertainty": dict(rig.uncertainty.__dict__),
        "startup": {"vertices": box_vertices(cal_rig).trials,
                    "worst_window_fraction": _worst_vertex_fraction(cal_rig),
                    "any_command_possible": not analytic_impossible(cal_rig)},
        "precision_needed": {"any_command": precision_needed(rig, data, coverage)},
    }
    if speed and rig.servo is not None and rig.servo.max_speed_rad_s:
        rep["startup"]["speed_limited_possible"] = not speed_impossible(cal_rig)
        rep["precision_needed"]["speed_limited"] = precision_needed(rig, data, coverage, speed_impossible,
                                                                    bisections=12)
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
              f"(file {b['file_gap_compensation_m'] * 1e3:.6g}) +- {_pct(b['gap_compensation_rel_sd'])}; "
              f"{b['points']} points, correlation {b['correlation']:.3f}, residual {b['residual_rms_m'] * 1e6:.3g} um"
              + chi)
    u = rep["uncertainty"]
    print("  calibrated box: " + ", ".join(f"{k.replace('_rel', '')} {_pct(v)}" for k, v in u.items()))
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
        "calibrate", help="fit force constants and gap compensations to lift-off angles or a levitation log",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Each point of DATA is a ball in equilibrium at a gap and a servo angle: the angle at which it "
        "lifts off a stop at a known gap (measurable before anything levitates), or a rest point of a levitation "
        "log. The lift law k sin^2(theta)/(gap_compensation + gap)^2 = m g is linear in sqrt(k/(m g)) and the gap "
        "compensation, fitted per ball by weighted least squares with the data file's measurement uncertainties. "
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
    sp.add_argument("--force", action="store_true", help="replace an existing --out file (never an input)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def run(args, argv: list[str]) -> dict:
    """The CLI's ``calibrate``: the target is checked first and written last, after the file validates."""
    from ..fileio import atomic_write_text, check_target

    inputs = (args.params, args.data)
    if args.out:
        check_target(args.out, force=args.force, option="--out", inputs=inputs)
    rep = calibrate_report(args.params, args.data, coverage=args.coverage, speed=args.speed)
    if args.out:
        rig = load_rig(args.params)
        cal = calibrate(rig, read_calibration_data(args.data, rig), args.coverage)
        text = calibrated_yaml(args.params, cal, rig, "tuner " + " ".join(a for a in argv if a != "--json"))
        atomic_write_text(args.out, text, force=args.force, option="--out", inputs=inputs)
        rep["out"] = str(args.out)
    return rep
