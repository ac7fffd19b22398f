"""The reports of the CLI commands, as plain dicts (the content of ``tuner COMMAND --json``).

Each takes what the command line gives (a path, or the parsed ``argparse.Namespace`` of the
command) and calls the library; ``tuner.cli`` prints the result and ``scripts/make_results.py``
renders the committed results from the same functions. A ``progress`` argument is a callable of
the library's ``progress=`` keywords (the CLI passes its terminal reporter).

Exports: :func:`model_report`, :func:`check_report`, :func:`tune_report`, :func:`simulate_report`,
:func:`validate_report`, :func:`survive_report`, :func:`export_report`, :func:`verify_report`,
:func:`codegen_report` (and its pieces, which ``export --c`` shares: :func:`codegen_plan`, :func:`render_codegen`,
:func:`write_codegen`), :func:`check_outputs`; :func:`design_arg` (the design a command takes), :func:`out_text`
(what ``tune --out`` writes) and :func:`build_design_export` (the export of a design, for ``tune --export`` and
``export``).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import TunerInputError

__all__ = ["model_report", "check_report", "tune_report", "simulate_report", "validate_report", "survive_report",
           "export_report", "verify_report", "check_outputs", "design_arg", "out_text", "build_design_export",
           "codegen_report", "codegen_plan", "render_codegen", "write_codegen", "CodegenPlan"]


def _finite(x):
    return None if x is None or not math.isfinite(float(x)) else float(x)


def model_report(path: str, at: str) -> dict:
    """The content of ``tuner model --json``."""
    from ..model.plant import linearise, operating_point
    from ..model.rig import load_rig

    rig = load_rig(path)
    op = operating_point(rig, at=at)
    lin = linearise(op)
    g = rig.gravity_m_s2
    s = np.array([b.gap_compensation_m for b in rig.balls]) + op.gaps_m
    out = {
        "rig": rig.name, "file": str(path), "at": at,
        "theta0_deg": math.degrees(op.theta0_rad), "magnet_offset_deg": math.degrees(rig.magnet.offset_rad),
        "gravity_m_s2": g,
        "balls": [{
            "name": b.name, "a": float(lin.a[j]), "b": float(lin.b[j]), "gamma": float(lin.gamma[j]),
            "gap_m": float(op.gaps_m[j]), "effective_gap_m": float(s[j]),
            "equilibrium_gap_m": float(op.equilibrium_gaps_m[j]),
            "stated_gap_m": b.gap_m, "mass_kg": b.mass_kg,
            "lift_N": float(op.lift_N[j]), "weight_N": float(op.weight_N[j]),
        } for j, b in enumerate(rig.balls)],
        "units": {"a": "1/s^2", "b": "m/(s^2*rad)", "gamma": "1/s", "gap_m": "m", "A": "SI, states [z1, dz1, ...]",
                  "B": "m/(s^2*rad) rows, input dtheta [rad]"},
        "equilibrium_mismatch": [_finite(x) for x in op.equilibrium_mismatch],
        "controllable": bool(lin.controllable),
        "controllability_rank": lin.controllability_rank(),
        "n_states": 2 * lin.n_balls,
        "A": lin.A, "B": lin.B,
        "invariants": {
            "two_g_cot_theta0": 2 * g / math.tan(op.lift_angle_rad),
            "a_times_effective_gap_over_2g": [float(x) for x in lin.a * s / (2 * g)],
            "holds": bool(at == "equilibrium" or np.allclose(op.equilibrium_mismatch, 0, atol=1e-12)),
        },
    }
    if lin.n_balls == 2:
        out["det_controllability"] = float(np.linalg.det(lin.controllability_matrix()))
    if rig.servo is not None:
        A_servo, B_servo, _, _ = lin.open_loop("servo")     # numpy: no python-control import for a report
        out["servo"] = {"A": A_servo, "B": B_servo, "states": "[z1, dz1, ..., theta, xi]",
                        "derivative_on": rig.servo.derivative_on}
    return out


def _cli_derivative_filter(tau, rig) -> float:
    """The value of ``--derivative-filter`` (with ``--gains``): the parameter file's rule for τ (0, or 1 ns … 1 s),
    for a rig with a controller; a refusal names the option."""
    from ..errors import GainsError
    from ..model.design import check_time_constant

    if rig.controller is None:
        raise TunerInputError(rig.source, "controller", "is required for --derivative-filter", show_value=False)
    try:
        return check_time_constant(tau, "derivative_filter_s", "--derivative-filter")
    except GainsError as exc:
        raise TunerInputError("--derivative-filter", "derivative_filter", exc.rule, tau) from None


def _design_from_gains_option(text: str, tau, rig):
    """The design of ``--gains`` (the parameter file's time constants, or ``--derivative-filter``'s τ) and
    where it came from."""
    from ..errors import GainsError
    from ..model.closed_loop import parse_gains
    from ..model.design import Design

    if str(text).rsplit(",", 1)[-1].strip() == "":     # "1,2,3,4," or "": no field may be empty
        raise GainsError("--gains", "gains", "must not have an empty field (comma-separated numbers, no trailing "
                         "comma)", text)
    gains = parse_gains(text, rig.n_balls)
    if tau is None:
        return Design(gains), "--gains"
    tau = _cli_derivative_filter(tau, rig)
    return Design(gains, derivative_filter_s=tau), f"--gains with --derivative-filter {tau:g} s"


def _design_file_source(path, design) -> str:
    """How a gains file's design is named in a report: the file, and the time constants it carries."""
    names = (("derivative_filter_s", "derivative filter τ"), ("reference_filter_s", "reference prefilter τ_r"),
             ("integral_gains_rad_per_m_s", "pid integral gains"))
    own = [what for key, what in names if getattr(design, key) is not None]
    return f"gains file {path}" + (f" (its own {', '.join(own[:-1]) + ' and ' if len(own) > 1 else ''}{own[-1]})"
                                   if own else "")


def design_arg(args, rig):
    """(design, what it came from) of a command taking ``--gains`` [``--derivative-filter``] or a GAINS_FILE.

    A gains file (``tuner-gains/1`` or ``/2``, :func:`tuner.model.gainsfile.load_design`) is the whole design;
    ``--gains`` keeps the parameter file's time constants unless ``--derivative-filter`` gives τ.
    """
    from ..model.gainsfile import load_design

    tau = getattr(args, "derivative_filter", None)
    if args.gains is not None and args.gains_file is not None:
        raise TunerInputError("command line", "gains", "give either --gains or a GAINS_FILE, not both",
                              show_value=False)
    if args.gains is not None:
        return _design_from_gains_option(args.gains, tau, rig)
    if args.gains_file is None:
        raise TunerInputError("command line", "gains", "are required: --gains \"kp1,kd1,...\" or a GAINS_FILE",
                              show_value=False)
    if tau is not None:
        raise TunerInputError("--derivative-filter", "derivative_filter", "goes with --gains only (a GAINS_FILE "
                              "carries its own design: tuner-gains/2 has derivative_filter_s)", tau)
    design = load_design(args.gains_file, rig)
    return design, _design_file_source(args.gains_file, design)


def _design_keys(rig, source: str) -> dict:
    """The report keys of the design a command ran (the time constants of ``rig``, the rig it ran on)."""
    c = rig.controller
    return {"derivative_filter_s": None if c is None else c.derivative_filter_s,
            "reference_filter_s": None if c is None else c.reference_filter_s,
            "time_constant_units": "s", "design_source": source}


def check_report(path: str, gains_text: str | None, gains_file: str | None, model: str | None, at: str,
                 derivative_filter: float | None = None) -> dict:
    """``tuner check``: the verdict, conditions, poles, margins, noise and robustness radius of the design
    (a gains file's τ and prefilter, or ``--gains`` with the parameter file's, or ``--derivative-filter``)."""
    from ..model.rig import load_rig

    rig = load_rig(path)
    ns = argparse.Namespace(gains=gains_text, gains_file=gains_file, derivative_filter=derivative_filter)
    design, source = design_arg(ns, rig)
    rig_d = design.apply(rig)
    out = check_rig(rig_d, design.gains, model, at, path)
    out.update(_design_keys(rig_d, source))
    return out


def check_rig(rig, gains, model: str | None, at: str | None, path: str | Path | None = None) -> dict:
    """:func:`check_report` of a rig object (e.g. a rig with a tuned derivative filter τ)."""
    from ..analysis.stability import analyse
    from ..model.closed_loop import default_model
    from ..model.plant import linearise, operating_point

    lin = linearise(operating_point(rig, at=at or rig.tuning.at))
    rep = analyse(lin, gains, model or default_model(rig))
    from ..analysis.robustness import margins, noise_angle_rms, robustness_radius
    m = margins(lin, gains, rep.model)
    noise = noise_angle_rms(rig, gains)
    radius = robustness_radius(lin, gains, rep.model, samples=5000) if rep.stable else \
        {"value": None, "reason": "the closed loop is unstable"}
    hints: tuple = ()
    extra: dict = {}
    if rep.model == "discrete":
        from ..analysis.discrete import check_hints
        lines, extra = check_hints(lin, gains, rep.stable)
        hints = tuple(lines)
    rep = dataclasses.replace(rep, advice=rep.advice + hints, robustness={
        **(rep.robustness or {}), **extra, "margins": m, "noise_angle_rms_rad": noise["value_rad"], "noise": noise,
        "robustness_radius": radius["value"], "robustness": radius})
    out = rep.to_json(rig.ball_names)
    out.update({"rig": rig.name, "file": str(path if path is not None else rig.source),
                "gain_names": list(rig.gain_names)})
    return out


def _refuse_ignored_tune_options(args, prob) -> None:
    """``tune``'s options that would do nothing: ``--timestamp`` without ``--export``, ``--method`` with survive."""
    if getattr(args, "timestamp", "unspecified") != "unspecified" and not args.export:
        raise TunerInputError("--timestamp", "timestamp", "is the provenance timestamp of --export: give --export "
                              "FILE or leave it out", args.timestamp)
    if prob.objective == "survive" and getattr(args, "method", "auto") != "auto":
        raise TunerInputError("--method", "method", "does not go with the survive objective (its NLP starts and "
                              "CMA-ES search choose their own solvers): leave --method out", args.method)


def tune_report(args, progress=None, survive_progress=None) -> tuple[dict, bool]:
    """``tuner tune``: the result's JSON (plus file, export keys) and whether it succeeded.

    ``progress`` goes to the multi-start NLPs, ``survive_progress`` to the CMA-ES generations of
    ``--objective survive``.
    """
    from ..model.rig import load_rig
    from ..tuning import problem_from_rig, tune

    rig = with_structure(scaled_box(load_rig(args.params), getattr(args, "box_scale", None)),
                         getattr(args, "structure", None))
    prob = problem_from_rig(rig, objective=args.objective, min_damping=args.min_damping, min_decay=args.min_decay,
                            max_natural_frequency=args.max_natural_frequency,
                            max_static_sensitivity=args.max_static_sensitivity, model=args.model, at=args.at,
                            starts=args.starts, seed=args.seed, time_limit_s=args.time_limit,
                            min_disk_margin=args.min_disk_margin, max_noise_rad=args.max_noise,
                            formulation=args.formulation, survive=args.survive, fixed_filter=args.fixed_filter,
                            survive_generations=args.generations,
                            robust_rigs=getattr(args, "robust_rigs", None),
                            certificate_rigs=getattr(args, "certificate_rigs", None))
    from ..fileio import atomic_write_text
    _refuse_ignored_tune_options(args, prob)
    check_outputs(args, ("out", "export"), (args.params,))     # refuse before a long run
    res = tune(prob, method=args.method, progress=survive_progress if prob.objective == "survive" else progress,
               start_progress=progress, simulate=not args.no_simulate)     # (survive: its NLP start designs)
    rep = res.to_json()
    rep["file"] = str(args.params)
    rep["box_scale"] = getattr(args, "box_scale", None) or 1.0
    rep["uncertainty"] = dict(rig.uncertainty.__dict__)
    rep.setdefault("model", prob.model)
    if rig.controller is not None:
        rep["file_derivative_filter_s"] = rig.controller.derivative_filter_s
    content = refused = None
    design = res.design if res.ok else None  # the gains with the τ they were tuned with, and the prefilter
    if design is not None and args.export:  # built (and validated) before anything is written
        from ..export import ExportRefused, write_export
        try:
            from ..tuning.robust import export_record
            tau = res.metrics.get("derivative_filter_s")     # the τ the design was tuned with, written to the file
            robust = export_record(res)
            content = build_design_export(rig, design, timestamp=args.timestamp,
                                          spec=prob.spec() | ({} if tau is None else {"derivative_filter_s": tau})
                                          | ({} if robust is None else {"robust": robust})
                                          | ({} if rep["box_scale"] == 1 else {"box_scale": rep["box_scale"]}))
        except ExportRefused as exc:
            refused = str(exc)
    if refused is not None:                 # the pair is one result: a refused export writes neither file
        rep["export_refused"] = refused
        return rep, False
    out_existed = bool(args.out) and os.path.lexists(args.out)
    if design is not None and args.out:
        atomic_write_text(args.out, out_text(design, rig), force=args.force, option="--out", inputs=(args.params,))
        rep["out"] = str(args.out)
        rep["out_format"] = "tuner-gains/2"
    if content is not None:
        try:
            write_export(content, args.export, force=args.force, inputs=(args.params,), option="--export")
        except BaseException:
            # the pair is one result: a failed --export write takes back the --out file written just before
            if rep.get("out") and not out_existed:
                Path(args.out).unlink(missing_ok=True)
            raise
        rep["export"] = str(args.export)
    return rep, res.ok


def out_text(design, rig) -> str:
    """The text ``tune --out`` writes: the design as a ``tuner-gains/2`` file (its time constants written out)."""
    from ..model.gainsfile import dump_design

    return dump_design(design, rig)


def build_design_export(rig, design, *, timestamp: str, spec: dict | None = None, **kwargs) -> dict:
    """:func:`tuner.export.build_export` of a design: built and validated on the rig that runs it (the design's
    τ and prefilter), each of them that differs from the parameter file's recorded in
    ``provenance.objective_and_constraints`` (``derivative_filter_s``, ``reference_filter_s``), where
    ``tuner verify --params`` reads a design's own time constants. ``tune --export`` and ``export`` both call it.
    """
    from ..export import build_export

    rig_d = design.apply(rig)
    spec = dict(spec or {"note": "gains given by the user"})
    if rig.controller is not None and rig_d.controller is not None:
        for key in ("derivative_filter_s", "reference_filter_s"):
            if getattr(rig_d.controller, key) != getattr(rig.controller, key):
                spec[key] = getattr(rig_d.controller, key)
        ki = rig_d.controller.integral
        if ki is not None and ki != rig.controller.integral:
            spec["integral_gains_rad_per_m_s"] = list(ki)
    return build_export(rig_d, design.gains, timestamp=timestamp, spec=spec, **kwargs)


def _forced_note(content: dict) -> str:
    """What a controller file says of a failed validation of its own (empty when it passed)."""
    from ..export import validation_summary
    v = validation_summary(content)
    return (" (it FAILED its own validation and was written FORCED: " + "; ".join(v["failed_checks"]) + ")"
            if v["forced"] else "")


def _file_validation(args) -> dict:
    """With ``--controller`` an exported file: ``{"file_validation": {"forced", "failed_checks"}}``, what the file
    says of its own validation (a forced file FAILED it), for the report's ``controller``; else nothing."""
    from ..model.rig import read_yaml
    path = getattr(args, "controller", None)
    data = read_yaml(path) if path is not None else None
    if not (isinstance(data, dict) and data.get("format") == "tuner-controller"):
        return {}
    from ..export import validation_summary
    v = validation_summary(data)
    return {"file_validation": {"forced": v["forced"], "failed_checks": v["failed_checks"]}}


def _controller_from_args(args, rig):
    """(gains, controller config, what it came from, the rig it runs on) from --gains or --controller.

    --gains runs with the parameter file's time constants (or --derivative-filter's τ). --controller
    takes a gains file (``tuner-gains/1`` or ``/2``: the controller is built from the parameter file
    with the design's τ and prefilter) or an exported controller file, which then runs itself: its
    sample time, filter, delay, setpoints, limits and trip rule, read by :func:`tuner.export.read_controller`
    after the checks of ``tuner verify --params`` (a file that does not match the parameter file is refused).
    """
    from ..model.closed_loop import Gains
    from ..model.gainsfile import load_design
    from ..sim.simulate import controller_config

    if (args.gains is None) == (args.controller is None):
        raise TunerInputError("command line", "gains", "give exactly one of --gains \"kp1,kd1,...\" or --controller "
                              "FILE", show_value=False)
    tau = getattr(args, "derivative_filter", None)
    if tau is not None and args.gains is None:
        raise TunerInputError("--derivative-filter", "derivative_filter", "goes with --gains only (a --controller "
                              "file runs its own filter)", tau)
    if args.gains is not None:
        design, _ = _design_from_gains_option(args.gains, tau, rig)
        source = "--gains, controller built from the parameter file" + (
            "" if tau is None else f" with --derivative-filter {design.derivative_filter_s:g} s")
    else:
        from ..model.rig import read_yaml
        data = read_yaml(args.controller)
        if isinstance(data, dict) and data.get("format") == "tuner-controller":
            from ..export import read_controller
            exported = read_controller(args.controller, rig=rig)
            cfg = exported.config
            rig_c = rig.with_derivative_filter(cfg.derivative_filter_s).with_reference_filter(cfg.reference_filter_s)
            return (Gains(kp=cfg.kp_rad_per_m, kd=cfg.kd_rad_s_per_m), cfg,
                    f"exported controller file {args.controller}", rig_c)
        design = load_design(args.controller, rig)
        source = _design_file_source(args.controller, design) + ", controller built from the parameter file"
    rig_d = design.apply(rig)
    return design.gains, controller_config(rig_d, design.gains), source, rig_d


def _check_step_time(args, steps) -> None:
    """With --step, the steps' time must fall inside the run (else the step would never apply)."""
    if steps and not (math.isfinite(args.step_time) and 0 <= args.step_time < args.duration):
        raise TunerInputError("--step-time", "step_time", "must be in [0, --duration) (the time of the --step "
                              "disturbances)", args.step_time)


def lift_off_arg(args, rig):
    """``--lift-off [--stop-gaps G1,G2,…] [--start-angle DEG]``: (the simulator's Start or None, its JSON record)."""
    if not getattr(args, "lift_off", False):
        return None, {"from": "setpoints", "text": "each ball at its setpoint, the magnet at θ0, at rest"}
    from ..sim.simulate import Start
    if args.stop_gaps is not None:
        gaps = parse_numbers(args.stop_gaps, "--stop-gaps", "stop_gaps", rig.n_balls, "m")
    elif all(b.stop_gap_m is not None for b in rig.balls):
        gaps = [b.stop_gap_m for b in rig.balls]
    else:
        raise TunerInputError("--lift-off", "lift_off", "needs each ball's stop: give --stop-gaps G1,G2,… (m) or "
                              f"balls[].stop_gap_m in {rig.source}", show_value=False)
    theta = None if args.start_angle is None else math.radians(args.start_angle)
    record = {"from": "stops", "stop_gaps_m": dict(zip(rig.ball_names, map(float, gaps))),
              "start_angle_deg": args.start_angle if args.start_angle is not None else
              math.degrees(rig.magnet.theta0_rad),
              "text": "each ball at rest on its stop, the controller engaged at t = 0"}
    return Start(np.array(gaps, float), theta), record


def parse_numbers(text: str, option: str, key: str, n: int, unit: str) -> list[float]:
    """``"a,b,…"``: exactly ``n`` finite decimal numbers (in ``unit``), else one line naming the option."""
    from ..model.closed_loop import plain_numbers
    values = plain_numbers(text) or []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise TunerInputError(option, key, f"must be {n} finite decimal numbers in {unit}, comma-separated, in the "
                              "file's ball order", text)
    return values


def simulate_report(args, progress=None) -> dict:
    from ..model.plant import linearise, operating_point
    from ..model.rig import load_rig
    from ..sim.simulate import linear_final_displacement, parse_step, settling_metrics, simulate

    rig = load_rig(args.params)
    gains, cfg, source, rig = _controller_from_args(args, rig)     # the rig that runs the design
    steps = [parse_step(s, rig, args.step_time) for s in (args.step or [])]
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise TunerInputError("--duration", "duration", "must be > 0 s", args.duration)
    _check_step_time(args, steps)
    check_outputs(args, ("plot",), (args.params, args.controller))
    start, start_record = lift_off_arg(args, rig)
    r = simulate(rig, cfg, steps=steps, duration_s=args.duration, quantise=not args.no_quantisation,
                 progress=progress, start=start)
    from ..model.closed_loop import default_model
    lin = linearise(operating_point(rig))
    pred = linear_final_displacement(lin, gains, steps)
    res_q = rig.sensor.resolution_m if rig.sensor else 0.0
    t, z, theta_ref = r.history()
    sm = settling_metrics(t, z, r.final_displacement_m[0], args.step_time if steps else 0.0, res_q)
    tail = theta_ref[int(0.8 * len(theta_ref)):]
    out = {
        "rig": rig.name, "file": str(args.params), "gain_names": list(rig.gain_names),
        "gains": [float(x) for x in gains.vector], "model": default_model(rig),
        "steps": [{"kind": s.kind, "ball": rig.ball_names[s.ball], "value": s.value, "time_s": s.time_s}
                  for s in steps],
        "duration_s": args.duration, "sample_time_s": cfg.sample_time_s, "start": start_record,
        "controller": {"source": source, **_file_validation(args), "sample_time_s": cfg.sample_time_s,
                       "derivative_filter_s": cfg.derivative_filter_s, "reference_filter_s": cfg.reference_filter_s,
                       "computation_delay_samples": cfg.computation_delay_samples,
                       "setpoint_gaps_m": list(cfg.setpoint_gaps_m), "theta0_rad": cfg.theta0_rad,
                       "angle_limits_rad": list(cfg.angle_limits_rad),
                       "trip_saturated_samples": cfg.trip_saturated_samples},
        "sensor": r.extras.get("sensor"),
        "levitated": bool(r.levitated[0]), "failure": r.failure[0],
        "failure_time_s": None if np.isnan(r.failure_time_s[0]) else float(r.failure_time_s[0]),
        "final_displacement_m": {n: float(x) for n, x in zip(rig.ball_names, r.final_displacement_m[0])},
        "linear_final_displacement_m": {n: float(x) for n, x in zip(rig.ball_names, pred)},
        "settling_time_s": sm["settling_time_s"] if r.levitated[0] else None,
        "overshoot_percent": dict(zip(rig.ball_names, sm["overshoot_percent"])) if r.levitated[0] else None,
        "max_angle_excursion_rad": float(r.max_angle_excursion_rad[0]),
        "max_speed_rad_s": float(r.max_speed_rad_s[0]),
        "servo_saturation_time_s": float(r.saturation_time_s[0]),
        "angle_noise_rms_rad": float(np.std(tail)) if r.levitated[0] else None,
        # rest means rest: the motion left over the last 10 % of the run (tuner.sim.survival.rest_metrics)
        "rest": ({**_rest(rig, r), "window": "last 10 % of the run"} if r.levitated[0] else None),
        "units": {"displacement": "m, up-positive from the setpoint gap", "angle": "rad", "time": "s"},
    }
    if args.plot:
        from .plots import plot_time_response
        out["plot"] = str(plot_time_response(rig, r, cfg, args.plot, title=", ".join(args.step or ["at rest"]),
                                             force=args.force, inputs=(args.params, args.controller)))
    return out


def _rest(rig, r) -> dict:
    from ..sim.batch import rest_metrics
    m = rest_metrics(rig, r, [0])[0]
    for k in ("levitated", "rest_trials", "rest_jitter_median_m"):
        m.pop(k)
    return m


def with_structure(rig, structure):
    """``tune --structure``: the rig with that controller structure (None: the file's ``controller.structure``)."""
    if structure is None:
        return rig
    if rig.controller is None:
        raise TunerInputError("--structure", "structure", f"needs a controller section in {rig.source} (it has none)",
                              structure)
    return rig.with_structure(structure)


def scaled_box(rig, scale):
    """``rig`` with its uncertainty box scaled by ``--box-scale`` (None or 1: the file's box), refused with one line
    when a relative half-width would reach 1 or the scaled box leaves a rig without a gap compensation."""
    if scale is None or scale == 1:
        return rig
    widest = max(rig.uncertainty.__dict__.values())
    if isinstance(scale, bool) or not (isinstance(scale, (int, float)) and math.isfinite(scale) and 0 <= scale
                                       and scale * widest < 1):
        raise TunerInputError("--box-scale", "box_scale", "must be a number >= 0 that keeps every relative "
                              f"half-width below 1 (the widest is {widest:g})", scale)
    from ..errors import ParameterError
    from ..model.rig import check_box
    out = rig.with_uncertainty(float(scale))
    try:
        check_box(out)
    except ParameterError as exc:
        raise TunerInputError("--box-scale", "box_scale", f"gives a box the file could not state ({exc.rule})",
                              scale) from None
    return out


def validate_report(args, progress=None) -> dict:
    from ..model.rig import load_rig
    from ..sim.simulate import monte_carlo, parse_step

    rig = scaled_box(load_rig(args.params), getattr(args, "box_scale", None))
    gains, cfg, source, rig = _controller_from_args(args, rig)     # the rig that runs the design
    steps = [parse_step(s, rig, args.step_time) for s in (args.step or [])]
    _check_step_time(args, steps)
    start, start_record = lift_off_arg(args, rig)
    if getattr(args, "spec", False):
        if start is not None:
            raise TunerInputError("--lift-off", "lift_off", "does not go with --spec (the disturbance spec's runs "
                                  "start at the setpoints): leave one out", show_value=False)
        mc = _spec_certificate(rig, gains, cfg, args)
    else:
        mc = monte_carlo(rig, cfg, args.trials, args.seed, steps=steps,
                         duration_s=args.duration, progress=progress, start=start)
    from ..model.closed_loop import default_model
    mc.update({"rig": rig.name, "file": str(args.params), "gains": [float(x) for x in gains.vector],
               "controller": {"source": source, **_file_validation(args), "sample_time_s": cfg.sample_time_s,
                              "derivative_filter_s": cfg.derivative_filter_s,
                              "reference_filter_s": cfg.reference_filter_s},
               "model": default_model(rig),
               "duration_s": args.duration, "start": start_record, "uncertainty": rig.uncertainty.__dict__,
               "box_scale": getattr(args, "box_scale", None) or 1.0})
    return mc


def _plant_set_arg(args, rig):
    """The plant set of ``--rigs N --seed S --vertices`` (None: the nominal rig only)."""
    from .. import limits
    from ..sim.batch import plant_set

    n = getattr(args, "rigs", 0) or 0
    if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= limits.MAX_PLANTS:
        raise TunerInputError("--rigs", "rigs", f"must be a whole number in 0 … {limits.MAX_PLANTS}", n)
    seed = getattr(args, "seed", 0)
    if not (isinstance(seed, int) and 0 <= seed < 2 ** 63):
        raise TunerInputError("--seed", "seed", "must be a whole number in [0, 2^63)", seed)
    vertices = bool(getattr(args, "vertices", False))
    if vertices and 2 ** (3 * rig.n_balls + 1) > limits.MAX_PLANTS:
        raise TunerInputError("--vertices", "vertices", f"are 2^(3N+1) = {2 ** (3 * rig.n_balls + 1)} rigs, more "
                              f"than {limits.MAX_PLANTS}", rig.n_balls)
    if not n and not vertices:
        return None
    return plant_set(rig, draws=n, seed=seed, vertices=vertices)


def _fail_at_rest_count(env) -> int:
    """Plants on which the design loses a ball at rest (every limit 0 on that plant)."""
    return int(np.sum(np.all(env.per_plant_max_magnitude[0] == 0, axis=1)))


def _check_survive_size(cases: int, phases: int, plants, duration_s: float, substeps: int) -> None:
    """``survive``'s envelope, sized before it runs (:data:`tuner.sim.survival.TYPICAL_RUNS_PER_CASE_PHASE`)."""
    from ..sim.survival import TYPICAL_RUNS_PER_CASE_PHASE
    check_simulation_size(TYPICAL_RUNS_PER_CASE_PHASE * cases * phases * (1 if plants is None else plants.size)
                          * duration_s * substeps / 2, "--kinds, --phases, --rigs, --vertices, --duration, --substeps")


def check_simulation_size(trial_seconds: float, options: str) -> None:
    """Refuse a command whose simulation is estimated beyond ``limits.MAX_TRIAL_SECONDS`` (one line, before it
    runs; each limit of its options alone held, their product did not)."""
    from .. import limits
    if not trial_seconds <= limits.MAX_TRIAL_SECONDS:
        raise TunerInputError(options, "simulation", f"must stay within {limits.MAX_TRIAL_SECONDS:.0e} simulated "
                              f"trial-seconds together (this run: about {trial_seconds:.2g}; fewer rigs, phases, RK4 "
                              "steps or a shorter duration)", show_value=False)


def _spec_certificate(rig, gains, cfg, args) -> dict:
    """``validate --spec``: every drawn rig judged by the file's disturbance specification at rest and disturbed
    (:func:`tuner.sim.survival.check_disturbance_spec` on the plant set of the draws, one batch)."""
    from .. import limits
    from ..sim.batch import plant_set
    from ..sim.certificate import certificate
    from ..sim.survival import check_disturbance_spec, check_phases, require_sections, spec_trial_seconds

    require_sections(rig)
    if not rig.tuning.disturbances:
        raise TunerInputError(rig.source, "tuning.disturbances", "are required for validate --spec (the "
                              "disturbances each rig must survive)", show_value=False)
    if args.step:
        raise TunerInputError("--step", "step", "goes without --spec (the file's tuning.disturbances are the steps)",
                              args.step)
    n = args.trials
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= limits.MAX_PLANTS:
        raise TunerInputError("--trials", "trials", f"must be a whole number in 1 … {limits.MAX_PLANTS} with --spec",
                              n)
    phases = check_phases(args.phases)
    check_simulation_size(spec_trial_seconds(rig, n, phases, args.duration), "--trials, --phases, --duration")
    if not (math.isfinite(args.duration) and math.isfinite(args.step_time)
            and 0 <= args.step_time < 0.9 * args.duration):
        raise TunerInputError("--step-time", "step_time", f"must be in [0, 0.9 x --duration) with --spec: the "
                              f"disturbance comes before the rest window (the last 10 % of each {args.duration:g} s "
                              "run)", args.step_time)
    ps = plant_set(rig, draws=n, seed=args.seed, nominal=False)
    res = check_disturbance_spec(rig, gains, config=cfg, duration_s=args.duration, step_time_s=args.step_time,
                                 phases=phases, plants=ps)
    per = res.get("per_plant") or [{"plant": ps.labels[0], "passed": res["passed"], "failures": res["failures"]}]
    ok = np.array([p["passed"] for p in per])
    reasons: dict = {}              # rigs by their first failure: at rest, or the mode of the first failed run
    for p in per:
        if p["failures"]:
            f = p["failures"][0]
            key = "at rest" if f.startswith("at rest") else f.rsplit(": ", 1)[-1]
            reasons[key] = reasons.get(key, 0) + 1
    w = int(np.argmin(ok)) if not ok.all() else 0
    s = ps.sample
    return {"trials": n, "seed": args.seed, "levitated_fraction": float(ok.mean()), "levitated": int(ok.sum()),
            "failures": reasons,
            "worst_trial": {"trial": w, "levitated": bool(ok[w]), "failure": "; ".join(per[w]["failures"][:3]) or None,
                            "mass_kg": s.mass_kg[w].tolist(), "force_constant_N_m2": s.force_constant_N_m2[w].tolist(),
                            "gap_compensation_m": s.gap_compensation_m[w].tolist(),
                            "theta_offset_rad": float(s.theta_offset_rad[w])},
            "certificate": certificate(int(ok.sum()), n),
            "spec": {"test": res["test"], "phases": phases, "spec": res["spec"],
                     "max_rest_jitter_m": res["max_rest_jitter_m"],
                     "first_failures": [f"rig {i}: {p['failures'][0]}" for i, p in enumerate(per)
                                        if p["failures"]][:5]}}


def _round_progress(show):
    """The envelope's ``progress(round, max_rounds, open_cases[, fraction])`` as ``show(text, 0)`` of
    :func:`tuner.report.progress.terminal_progress`: "3" at a round's start, "3, 45 % of its runs" inside it."""
    def report(rnd, max_rounds, open_cases, fraction=None):
        show(f"{rnd}" if fraction is None else f"{rnd}, {int(100 * fraction):3d} % of its runs", 0)
    return report


def survive_report(args, progress=None) -> dict:
    """The content of ``tuner survive --json``: the survival envelope of one design (tuner.sim.survival)."""
    from ..model.rig import load_rig
    from ..sim.survival import (
        check_kinds,
        check_phases,
        check_substeps,
        check_tolerance,
        require_sections,
        survival_envelope,
    )

    rig = load_rig(args.params)
    kinds = check_kinds(args.kinds)
    tol = check_tolerance(args.tolerance)
    phases = check_phases(args.phases)
    substeps = check_substeps(args.substeps)
    from .. import limits
    if not (math.isfinite(args.duration) and 0 < args.duration <= limits.MAX_SURVIVE_DURATION_S):
        raise TunerInputError("--duration", "duration", "must be > 0 s and at most "
                              f"{limits.MAX_SURVIVE_DURATION_S:g} s (every case of every round runs that long)",
                              args.duration)
    if not (math.isfinite(args.step_time) and 0 <= args.step_time < 0.9 * args.duration):
        raise TunerInputError("--step-time", "step_time", "must be in [0, 0.9·duration) (before the rest window)",
                              args.step_time)
    require_sections(rig)
    check_outputs(args, ("plot",), (args.params, args.controller))
    gains, cfg, source, rig = _controller_from_args(args, rig)     # the rig that runs the design
    plants = _plant_set_arg(args, rig)
    _check_survive_size(len(kinds) * rig.n_balls * 2, phases, plants, args.duration, substeps)
    if args.fraction_phases:            # refused before the envelope runs, not after
        _check_fraction_options(args, len(kinds) * rig.n_balls * 2, plants)
    env = survival_envelope(rig, gains, kinds, tol, duration_s=args.duration, step_time_s=args.step_time,
                            progress=None if progress is None else _round_progress(progress),
                            derivative_filter_s=cfg.derivative_filter_s, config=cfg, phases=phases,
                            substeps=substeps, plants=plants)
    band = rig.tuning.max_rest_jitter_m
    per_plant = env.per_plant_max_magnitude
    if env.fails_at_rest is None or (plants is not None and per_plant is None):
        raise RuntimeError("survival_envelope returned no rest verdict or no per-plant limits (a bug)")
    out = {
        "rig": rig.name, "file": str(args.params), "gain_names": list(rig.gain_names),
        "gains": [float(x) for x in gains.vector],
        "controller": {"source": source, **_file_validation(args), "sample_time_s": cfg.sample_time_s,
                       "derivative_filter_s": cfg.derivative_filter_s, "reference_filter_s": cfg.reference_filter_s,
                       "computation_delay_samples": cfg.computation_delay_samples},
        "status": "fails_at_rest" if env.fails_at_rest[0] else "bracketed",
        "envelope": env.entries(0), "worst": env.worst(0), "rest": env.rest[0],
        "model": {"simulated": "nonlinear closed loop of tuner simulate (servo speed/torque/angle limits, "
                               "sampling, delay, derivative filter, quantisation, sensor range, trip rule), "
                               "nominal rig",
                  "predicted": "sampled linear closed loop (exact ZOH of balls and servo, the discrete PD law); "
                               "first room used up (gap, sensor range, speed limit, angle range)",
                  "survived": f"at each of the {phases} quantisation phase{'s' if phases > 1 else ''}: levitated, "
                              "not tripped, and at rest: every ball's peak-to-peak over the last 10 % of the run "
                              + (f"within the file's tuning.max_rest_jitter_m ({band:g} m)" if band is not None else
                                 "within max(5 % of the smallest gap or 10 resolutions, 3 × the design's rest "
                                 "jitter: the largest peak-to-peak of 8 rest runs at 8 phases of the quantisation)")},
        "plants": None if plants is None else {
            "count": plants.size, "draws": args.rigs, "seed": args.seed, "vertices": bool(args.vertices),
            "labels": list(plants.labels),
            "fail_at_rest": _fail_at_rest_count(env),
            "per_plant_max_magnitude": None if per_plant is None else per_plant[0].tolist()},
        "tolerance": tol, "phases": phases, "substeps": substeps, "duration_s": env.duration_s,
        "step_time_s": env.step_time_s,
        "rounds": env.rounds, "trials_simulated": env.trials_simulated,
        "simulated_trial_seconds": env.trial_seconds, "wall_time_s": env.wall_time_s,
        "units": {"sensor": "m", "reference": "m", "force": "N", "impulse": "N·s", "rest_jitter": "m",
                  "angle_noise": "rad"},
    }
    if args.fraction_phases:
        out["failing_fraction"] = _failing_fraction_of(rig, env, gains, cfg, plants, args, substeps)
    if args.plot:
        from .plots import plot_survival_envelope
        out["plot"] = str(plot_survival_envelope(rig, out["envelope"], args.plot, fraction=out.get("failing_fraction"),
                                                 title=f"{rig.name}: survival envelope", force=args.force,
                                                 inputs=(args.params, args.controller)))
    return out


def _check_fraction_options(args, cases: int, plants) -> None:
    """``--fraction-phases P --fraction-per-octave N``: each in range, and their runs over the rigs bounded."""
    from ..sim.fraction import check_per_octave
    from ..sim.survival import check_phases

    check_phases(args.fraction_phases, "--fraction-phases")
    check_per_octave(args.fraction_per_octave)
    # the least lattice: 5 octaves (guess/8 … 4·guess) and its two rounded ends; checked again on the grid the
    # envelope gives
    _fraction_runs_bounded(cases * (5 * args.fraction_per_octave + 2) * args.fraction_phases
                           * (plants.size if plants else 1), args.fraction_phases)


def _fraction_runs_bounded(n: int, phases: int) -> None:
    """The failing fraction's runs on the grid the envelope gave (it reaches past the rig's scale when the envelope
    does): at most :data:`tuner.limits.MAX_TRIALS`."""
    from .. import limits
    if n > limits.MAX_TRIALS:
        raise TunerInputError("--fraction-phases", "fraction_phases", f"with --fraction-per-octave and the rigs makes "
                              f"at least {n} runs on the lattice, more than {limits.MAX_TRIALS}: fewer phases, points "
                              "an octave or rigs", phases)


def _failing_fraction_of(rig, env, gains, cfg, plants, args, substeps: int) -> dict:
    """``survive --fraction-phases P``: the failing fraction of every envelope case on a grid around its limit, and
    its mean limit (tuner.sim.fraction); a design that fails at rest has none."""
    from ..sim.fraction import failing_fraction, fraction_grid
    from ..sim.survival import first_guess

    phases, per_octave = int(args.fraction_phases), int(args.fraction_per_octave)
    if env.fails_at_rest[0]:
        return {"phases": phases, "entries": [], "status": "fails_at_rest"}
    guess = np.array([first_guess(rig, k, j) for k, j, _ in env.cases])
    grid = fraction_grid(guess, env.max_magnitude[0], env.failing_magnitude[0], per_octave)
    _fraction_runs_bounded(grid.size * phases * (plants.size if plants else 1), phases)
    ff = failing_fraction(rig, cfg, gains.kp, gains.kd, cfg.derivative_filter_s, env.cases, grid, phases=phases,
                          plants=plants, substeps=substeps, duration_s=env.duration_s, step_time_s=env.step_time_s,
                          per_octave=per_octave)
    return {"status": "measured", **ff.report()}


def export_report(args, progress=None) -> tuple[dict, bool]:
    """``tuner export``: the controller file of the design (a gains file's τ and prefilter, or ``--gains``)."""
    from ..export import MIN_LEVITATED_FRACTION, ExportRefused, write_export
    from ..model.rig import load_rig

    rig = load_rig(args.params)
    ns = argparse.Namespace(gains=args.gains, gains_file=args.gains_file,
                            derivative_filter=getattr(args, "derivative_filter", None))
    design, source = design_arg(ns, rig)
    inputs = (args.params, args.gains_file)
    check_outputs(args, ("out",), inputs)
    plan = codegen_plan(c_dir=getattr(args, "c", None), c_option="--c", ros2_params=getattr(args, "ros2_params", None),
                        ros2_node=getattr(args, "ros2_node", None), force=args.force, inputs=inputs, others=(args.out,))
    if args.trials and rig.controller is not None:      # refuse an absurd Monte Carlo before the validation runs
        from ..sim.simulate import check_trials
        check_trials(args.trials, 1.0, rig.controller.sample_time_s)
    try:
        content = build_design_export(rig, design, timestamp=args.timestamp, trials=args.trials, seed=args.seed,
                                      min_levitated_fraction=(MIN_LEVITATED_FRACTION if args.min_levitated_fraction
                                                              is None else args.min_levitated_fraction),
                                      allow_failed_validation=args.allow_failed_validation,
                                      progress=progress)
    except ExportRefused as exc:
        return {"ok": False, "reason": str(exc), "out": None, "model": "discrete"}, False
    rendered = render_codegen(content, plan)             # before anything is written: a refusal writes nothing
    write_export(content, args.out, force=args.force, inputs=inputs)
    generated = write_codegen(rendered, plan, force=args.force, inputs=inputs)
    v = content["validation"]
    return {"ok": True, "out": str(args.out), "model": v["model"], "checksum": content["checksum"]["value"],
            "decay_rate_1_s": v["decay_rate_1_s"], "min_damping": v["min_damping"],
            "simulation_passed": v["simulation"]["passed"], "validation_passed": v["passed"],
            "forced": v["forced"], "checks": v["checks"],
            "derivative_filter_s": content["derivative_filter"]["time_constant_s"],
            "reference_filter_s": content["reference_filter"]["time_constant_s"], "time_constant_units": "s",
            "design_source": source, "generated": generated}, True


@dataclasses.dataclass(frozen=True)
class CodegenPlan:
    """What a command generates from a controller file: the C files (``tuner_law.h``, ``tuner_law.c``) into
    ``c_dir`` (given as ``c_option``), the ROS 2 parameter file ``ros2_params`` for ``ros2_node``; made by
    :func:`codegen_plan`, which checks every target."""

    c_dir: Path | None
    c_option: str
    ros2_params: Path | None
    ros2_node: str

    @property
    def targets(self) -> list[tuple[Path, str]]:
        from ..rigside.codegen import HEADER, SOURCE

        c = [(self.c_dir / n, self.c_option) for n in (HEADER, SOURCE)] if self.c_dir is not None else []
        return c + ([(self.ros2_params, "--ros2-params")] if self.ros2_params is not None else [])


def _out_dir(path: str, option: str) -> Path:
    """``path`` as an output directory: an existing directory, or a new path in an existing directory."""
    key = option.lstrip("-")
    d = Path(path)
    if not str(path):
        raise TunerInputError(option, key, "must name a directory (not empty)", path)
    if os.path.lexists(d) and not d.is_dir():
        raise TunerInputError(option, key, "must be a directory or a new path (it is not a directory)", str(path))
    if not d.is_dir() and not d.parent.is_dir():
        raise TunerInputError(option, key, "must be in an existing directory (the directory itself is created)",
                              str(d.parent))
    return d


def codegen_plan(*, c_dir: str | None, c_option: str, ros2_params: str | None, ros2_node: str | None, force: bool,
                 inputs: Sequence[str | None], others: Sequence[str | None] = ()) -> CodegenPlan:
    """The generated files of a command, each checked under the one overwrite rule (:mod:`tuner.fileio`) before
    any file is written; none may be another output (``others``) or an input."""
    from ..fileio import check_target
    from ..rigside.codegen import DEFAULT_ROS2_NODE, valid_ros2_node

    node = DEFAULT_ROS2_NODE if ros2_node is None else ros2_node
    if ros2_node is not None and ros2_params is None:
        raise TunerInputError("--ros2-node", "ros2_node", "names the node of --ros2-params: give --ros2-params FILE "
                              "or leave it out", ros2_node)
    if not valid_ros2_node(node):
        raise TunerInputError("--ros2-node", "ros2_node", "must be a ROS 2 node name ([A-Za-z_][A-Za-z0-9_]*, "
                              "optionally after /namespace/, or /**)", node)
    plan = CodegenPlan(c_dir=None if c_dir is None else _out_dir(c_dir, c_option), c_option=c_option,
                       ros2_params=None if ros2_params is None else Path(ros2_params), ros2_node=node)
    seen = [Path(o).resolve() for o in others if o is not None]
    for path, option in plan.targets:
        if option == "--ros2-params" or path.parent.is_dir():     # (a new directory holds no file yet)
            check_target(path, force=force, option=option, inputs=inputs)
        if path.resolve() in seen:
            raise TunerInputError(option, option.lstrip("-"), "must differ from the command's other outputs",
                                  str(path))
        seen.append(path.resolve())
    return plan


def render_codegen(content: dict, plan: CodegenPlan) -> dict[Path, tuple[str, str]]:
    """The text of every file of ``plan`` (path -> (text, option)), generated before any is written.

    A law the generator does not write is refused (:class:`~tuner.errors.TunerError`, exit 3)."""
    from ..errors import TunerError
    from ..rigside.codegen import CodegenRefused, generate_c, ros2_parameters

    out: dict[Path, tuple[str, str]] = {}
    try:
        if plan.c_dir is not None:
            out.update({plan.c_dir / name: (text, plan.c_option) for name, text in generate_c(content).items()})
        if plan.ros2_params is not None:
            out[plan.ros2_params] = (ros2_parameters(content, plan.ros2_node), "--ros2-params")
    except CodegenRefused as exc:
        raise TunerError(f"codegen: {exc}; nothing written") from None
    return out


def write_codegen(rendered: dict[Path, tuple[str, str]], plan: CodegenPlan, *, force: bool,
                  inputs: Sequence[str | None]) -> list[str]:
    """Write the files :func:`render_codegen` made (each atomically; the C directory created first)."""
    from ..fileio import atomic_write_text

    if plan.c_dir is not None and rendered:
        try:
            plan.c_dir.mkdir(exist_ok=True)
        except OSError as exc:
            raise TunerInputError(plan.c_option, plan.c_option.lstrip("-"), f"must be creatable ({exc.strerror})",
                                  str(plan.c_dir)) from None
    return [str(atomic_write_text(path, text, force=force, option=option, inputs=inputs))
            for path, (text, option) in rendered.items()]


def codegen_report(controller: str, *, out: str | None = None, ros2_params: str | None = None,
                   ros2_node: str | None = None, force: bool = False) -> dict:
    """``tuner codegen``: the law of an exported controller file (read and checked as ``tuner verify`` reads it)
    as C99 into ``out`` and as ROS 2 parameters into ``ros2_params``."""
    from ..export import read_controller, validation_summary
    from ..rigside.codegen import params_fnv1a64

    if out is None and ros2_params is None:
        raise TunerInputError("tuner codegen", "--out DIR", "or --ros2-params FILE is required (nothing to write)",
                              show_value=False)
    if not os.path.lexists(controller):
        raise TunerInputError(str(controller), "file", "does not exist", show_value=False)
    plan = codegen_plan(c_dir=out, c_option="--out", ros2_params=ros2_params, ros2_node=ros2_node, force=force,
                        inputs=(controller,))
    exported = read_controller(controller)
    written = write_codegen(render_codegen(exported.content, plan), plan, force=force, inputs=(controller,))
    cfg = exported.config
    return {"ok": True, "controller": str(controller), "written": written, "structure": cfg.structure,
            "n_balls": cfg.n_balls, "format_version": exported.content["format_version"],
            "controller_sha256": exported.content["checksum"]["value"],
            "params_fnv1a64": f"0x{params_fnv1a64(cfg):016x}", "ros2_node": plan.ros2_node if ros2_params else None,
            "forced": validation_summary(exported.content)["forced"], "note": _forced_note(exported.content).strip()}


def check_outputs(args, options: Sequence[str], inputs: Sequence[str | None]) -> None:
    """The one overwrite rule (:mod:`tuner.fileio`) for every output option of a command, before any work."""
    from ..fileio import check_target

    given = [(o, getattr(args, o)) for o in options if getattr(args, o, None) is not None]   # "" is refused below
    for o, path in given:
        if o == "plot":
            from .plots import check_plot_target
            check_plot_target(path, force=getattr(args, "force", False), option=f"--{o}", inputs=inputs)
        check_target(path, force=getattr(args, "force", False), option=f"--{o}", inputs=inputs)
    for i, (o, path) in enumerate(given):
        for o2, path2 in given[i + 1:]:
            if Path(path).resolve() == Path(path2).resolve():
                raise TunerInputError(f"--{o2}", o2, f"must differ from --{o}", path2)


def verify_report(args) -> dict:
    from ..export import verify_file
    from ..model.rig import load_rig

    if not os.path.lexists(args.file):              # nothing to verify: bad input (exit 2), not a refused file
        raise TunerInputError(str(args.file), "file", "does not exist", show_value=False)
    rig = load_rig(args.params) if args.params else None
    rep = verify_file(args.file, rig=rig)
    rep["file"] = str(args.file)
    return rep
