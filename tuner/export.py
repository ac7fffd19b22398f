"""The exported controller file (``tuner-controller`` version 1.1): write, read, verify.

The file is what the rig's real-time controller loads; ``docs/export-format.md``
documents every key and ``docs/export-schema.json`` is its JSON Schema. The
reader side (:func:`read_controller`, :func:`verify_file`, :func:`load_rig_controller`)
needs only numpy and PyYAML: it refuses a file whose format or version, unit
names, keys, numbers, checksum or stability re-check is off, each with its own
reason. The checksum only detects accidents (anyone can recompute it), so given
the parameter file (:func:`check_against_rig`) every value the parameter file
determines is recomputed and compared, and the stability polynomial is rebuilt
from the rig and the file's gains. The nonlinear simulation runs the
:class:`~tuner.rigside.controller.RigController` that :func:`load_rig_controller` builds,
so what is validated is what ships.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import TunerError, TunerInputError
from .rigside.controller import DISCRETISATION, ControllerConfig, RigController, config_from_content

__all__ = ["FORMAT", "VERSION", "READS", "UNITS", "ExportRefused", "build_export", "write_export",
           "read_controller", "verify_file", "load_rig_controller", "canonical_checksum", "ControllerRefused",
           "check_content", "check_against_rig", "MIN_LEVITATED_FRACTION"]

FORMAT = "tuner-controller"
#: 1.1 adds safety.trip_saturated_samples (the trip rule is run by the controller) and validation.checks;
#: 1.2 adds reference_filter (the reference prefilter; older files have none: τ_r = 0);
#: 1.3 adds the pid structure (balls[].ki_rad_per_m_s, the integral section, its difference equations). A pd
#: controller is still written as 1.2 (every 1.2 reader runs it); only a pid one needs 1.3.
VERSION = 1.3
PD_VERSION = 1.2
#: the versions this reader reads (a 1.0 file's trip rule is read as 50 saturated samples, as its text says)
READS = (1, 1.1, 1.2, 1.3)
REFERENCE_DISCRETISATION = ("backward-euler first-order lag: rho[k] = (tau_r*rho[k-1] + T*r[k]) / (tau_r + T), "
                            "rho[-1] = r[0]; tau_r = 0: rho = r")
#: the Monte Carlo check's default criterion: at least this fraction of the uncertainty box's trials levitate
MIN_LEVITATED_FRACTION = 0.95
#: the unit of every quantity in the file; a reader refuses a file whose units differ
UNITS = {
    "kp": "rad/m", "kd": "rad*s/m", "gap": "m", "angle": "rad", "angular_rate": "rad/s", "time": "s",
    "servo_kp3": "N*m/rad", "servo_kd3": "N*m*s/rad", "pole": "1/s", "decay_rate": "1/s",
}
#: a format 1.3 (pid) file's units: the integral gain's too
UNITS_PID = {**UNITS, "ki": "rad/(m*s)"}
_TOP_KEYS = {"format", "format_version", "rig", "units", "sample_time_s", "balls", "derivative_filter",
             "operating_point", "difference_equations", "servo", "safety", "rig_units", "provenance", "validation",
             "stability_recheck", "checksum"}
#: a record the reader never runs (provenance, the validation's simulation and Monte Carlo records): any keys
_RECORD = "record"
#: every key the reader knows, at every depth (a mapping: its keys; a one-entry list: the shape of every item;
#: None: a value). A key outside it is refused: it changes nothing the controller runs, so the file holding it is
#: not the file the exporter wrote (``docs/export-schema.json`` says the same, tests/test_export.py checks both).
_TREE: dict = {
    "format": None, "format_version": None, "sample_time_s": None, "difference_equations": None,
    "rig": {"name": None, "parameter_file_sha256": None, "parameter_values_sha256": None, "ball_order": None},
    "units": {k: None for k in UNITS_PID},
    "balls": [{"name": None, "kp_rad_per_m": None, "kd_rad_s_per_m": None, "ki_rad_per_m_s": None,
               "setpoint_gap_m": None}],
    "integral": {"structure": None, "combination": None, "initial_state": None, "anti_windup": None},
    "derivative_filter": {"time_constant_s": None, "discretisation": None},
    "reference_filter": {"time_constant_s": None, "discretisation": None},
    "operating_point": {"theta0_rad": None, "theta0_deg": None, "equilibrium_gaps_m": None, "setpoint": None},
    "servo": {"kp3_N_m_per_rad": None, "kd3_N_m_s_per_rad": None, "derivative_on": None,
              "computation_delay_samples": None},
    "safety": {"angle_range_rad": None, "max_rate_rad_s": None, "gap_window_m": None, "sensor_range_m": None,
               "trip_saturated_samples": None, "trip_rule": None},
    "rig_units": {"sensor_V_per_m": None, "angle_command": None, "angle_command_per_rad": None,
                  "gains": [{"name": None, "kp": None, "kd": None, "ki": None}],
                  "gain_units": {"kp": None, "kd": None, "ki": None},
                  "note": None},
    "provenance": {"tool": None, "tool_version": None, "git_commit": None, "libraries": _RECORD, "timestamp": None,
                   "objective_and_constraints": _RECORD},
    "validation": {"passed": None, "forced": None, "not_checked": None, "model": None, "poles_1_s": None,
                   "decay_rate_1_s": None, "min_damping": None, "margins_reason": None,      # (1.0 files)
                   "checks": [{"name": None, "criterion": None, "value": None, "passed": None, "failures": None}],
                   "margins": {"gain_margin": None, "phase_margin_deg": None, "crossover_rad_s": None,
                               "delay_margin_s": None, "disk_margin": None, "sensitivity_peak": None},
                   "simulation": _RECORD, "monte_carlo": _RECORD},
    "stability_recheck": {"model": None, "p0": None, "Q": None, "margin": None, "rule": None},
    "checksum": {"algorithm": None, "over": None, "value": None},
}
#: the difference equations of the law, as the exporter writes them (format 1.2); ``docs/export-format.md``
DIFFERENCE_EQUATIONS = (
    "z_j[k] = setpoint_gap_m_j - y_j[k]            (y: measured gap, m; z up-positive)",
    "v_j[k] = (tau*v_j[k-1] + z_j[k] - z_j[k-1]) / (tau + T)   (v_j[-1] = 0, z_j[-1] = z_j[0])",
    "rho_j[k] = (tau_r*rho_j[k-1] + T*r_j[k]) / (tau_r + T)   (r: reference, m; rho_j[-1] = r_j[0]; "
    "tau_r = reference_filter.time_constant_s, 0: rho = r)",
    "u[k] = -sum_j (kp_j*(z_j[k] - rho_j[k]) + kd_j*v_j[k])",
    "theta_ref[k + D] = clip(theta0 + u[k], angle_min, angle_max)  (D = computation_delay_samples)",
)
#: the pid structure's (format 1.3): the integrator Q and its anti-windup
DIFFERENCE_EQUATIONS_PID = (
    *DIFFERENCE_EQUATIONS[:3],
    "Q[k] = Q[k-1] + T*sum_j ki_j*(z_j[k] - rho_j[k])   (Q[-1] = 0; not updated when theta0 + u[k] computed with "
    "the update would lie at or beyond an angle limit and the update drives it further: anti-windup)",
    "u[k] = -sum_j (kp_j*(z_j[k] - rho_j[k]) + kd_j*v_j[k]) - Q[k]",
    DIFFERENCE_EQUATIONS[4],
)
ANTI_WINDUP = ("conditional integration: a sample whose raw command theta0 + u[k] (with the new Q) lies at or beyond "
               "an end of angle_range_rad keeps Q[k] = Q[k-1] when the update would drive it further that way")


COMBINATION = "Q integrates T*sum_j ki_j*(z_j - rho_j): at rest that combination of the ball errors is zero"
SETPOINT = "the equilibrium gaps: z_j = setpoint_gap_m - measured gap"
TRIP_RULE = ("trip (angle command 0 rad from that sample on, latched) when any measured gap leaves gap_window_m or "
             "sensor_range_m, or when the raw angle command theta0 + u[k] lies at or beyond an end of angle_range_rad "
             "for more than trip_saturated_samples consecutive samples")
RIG_UNITS_NOTE = "command = angle_command_per_rad * theta; sensor volts = sensor_V_per_m * gap"
#: the texts beside the numbers, as the exporter writes them (format 1.2 and 1.3): the law they describe is the one
#: the reader runs, so another text is refused like an edited number (``stability_recheck.rule`` is checked
#: against :func:`_recheck`'s)
PROSE = {("derivative_filter", "discretisation"): DISCRETISATION,
         ("reference_filter", "discretisation"): REFERENCE_DISCRETISATION,
         ("operating_point", "setpoint"): SETPOINT, ("safety", "trip_rule"): TRIP_RULE,
         ("rig_units", "note"): RIG_UNITS_NOTE, ("integral", "combination"): COMBINATION,
         ("integral", "anti_windup"): ANTI_WINDUP, ("integral", "structure"): "pid",
         ("integral", "initial_state"): 0.0}


def difference_equations(version) -> tuple[str, ...]:
    """The law's text the exporter writes for ``version`` (1.3: the pid structure's)."""
    return DIFFERENCE_EQUATIONS_PID if version == 1.3 else DIFFERENCE_EQUATIONS


def _unknown_keys(x, tree, path: str, out: list[str]) -> None:
    """Every key of ``x`` outside ``tree`` (see :data:`_TREE`), as paths (a mapping where a value belongs counts:
    its keys are unknown too)."""
    if tree == _RECORD:
        return
    if tree is None:
        if isinstance(x, dict) or (isinstance(x, list) and any(isinstance(v, dict) for v in x)):
            out.append(f"{path} (a mapping where a value belongs)")
        return
    if isinstance(tree, list):
        if isinstance(x, list):
            for i, v in enumerate(x):
                _unknown_keys(v, tree[0], f"{path}[{i}]", out)
        return
    if isinstance(x, dict):
        for k, v in x.items():
            sub = f"{path}.{k}" if path else str(k)
            if k not in tree:
                out.append(sub)
            else:
                _unknown_keys(v, tree[k], sub, out)


class ExportRefused(TunerError):
    """The gains must not ship: unstable, or failing the nonlinear validation (exit status 3)."""


class ControllerRefused(TunerInputError):
    """An exported file is refused by the reader; ``reasons`` lists why."""

    def __init__(self, source: str, reasons: list[str], content: Any = None):
        self.reasons = list(reasons)
        self.content = content          # the parsed file, when it parsed (what it says of itself)
        super().__init__(source, "controller", "is refused: " + "; ".join(reasons), show_value=False)


def _clean(x: Any) -> Any:
    """Plain Python types only (YAML and the checksum see the same values)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, (np.integer, int)) and not isinstance(x, bool):
        return int(x)
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def canonical_checksum(content: dict) -> str:
    """SHA-256 of the canonical JSON of everything but the ``checksum`` key."""
    body = {k: v for k, v in content.items() if k != "checksum"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: the export's model: the sampled loop the rig runs (tuner.discrete); files before it recorded "full"
EXPORT_MODEL = "discrete"
#: the stated margin of the discrete re-check: every root must have |z| < 1 - DISCRETE_MARGIN
DISCRETE_MARGIN = 1e-9


def _recheck(basis, model: str, integral: bool = False) -> dict:
    pid = ("; the integral gains ki_j are fixed inside p0 (the pid structure), so the recheck holds for this file's "
           "ki only") if integral else ""
    if model == "full":
        return {"model": "full", "p0": basis.p0.tolist(), "Q": basis.Q.tolist(),
                "rule": "coefficients c = p0 + [kp1, kd1, kp2, kd2, ...] @ Q (descending powers); "
                        "every root of c must have a negative real part" + pid}
    return {"model": "discrete", "p0": basis.p0.tolist(), "Q": basis.Q.tolist(), "margin": DISCRETE_MARGIN,
            "rule": "coefficients c = p0 + [kp1, kd1, kp2, kd2, ...] @ Q (descending powers of w) of the sampled "
                    "loop's characteristic polynomial in the bilinear variable w, z = (1 + w T/2)/(1 - w T/2) with "
                    "T = sample_time_s; c[0] must be > 0 and every root z must have |z| < 1 - margin" + pid}


def _determined(rig, gains, model: str = EXPORT_MODEL) -> dict:
    """Every key of the file that the parameter file determines (with the file's gains), as written.

    ``model`` is the model of ``stability_recheck`` ("full" for files written before the discrete model).
    """
    from .model.closed_loop import closed_loop_basis
    from .model.plant import linearise, operating_point
    from .sim.simulate import controller_config

    cfg = controller_config(rig, gains)
    basis = closed_loop_basis(linearise(operating_point(rig)), model)
    sv = rig.servo
    ki = cfg.integral_gains_rad_per_m_s
    balls = [{"name": n, "kp_rad_per_m": float(p), "kd_rad_s_per_m": float(d), "setpoint_gap_m": float(g)}
             for n, p, d, g in zip(rig.ball_names, gains.kp, gains.kd, cfg.setpoint_gaps_m)]
    integral = None
    if ki is not None:
        balls = [{**b, "ki_rad_per_m_s": float(k)} for b, k in zip(balls, ki)]
        integral = {"structure": "pid", "combination": COMBINATION, "initial_state": 0.0, "anti_windup": ANTI_WINDUP}
    return _clean({
        "rig": {"name": rig.name, "parameter_file_sha256": rig.sha256, "parameter_values_sha256": rig.values_sha256,
                "ball_order": list(rig.ball_names)},
        "sample_time_s": cfg.sample_time_s,
        "balls": balls,
        **({} if integral is None else {"integral": integral}),
        "derivative_filter": {"time_constant_s": cfg.derivative_filter_s, "discretisation": DISCRETISATION},
        "reference_filter": {"time_constant_s": cfg.reference_filter_s, "discretisation": REFERENCE_DISCRETISATION},
        "operating_point": {"theta0_rad": cfg.theta0_rad, "theta0_deg": math.degrees(cfg.theta0_rad),
                            "equilibrium_gaps_m": list(cfg.setpoint_gaps_m),
                            "setpoint": SETPOINT},
        "servo": {"kp3_N_m_per_rad": sv.kp3_N_m_per_rad, "kd3_N_m_s_per_rad": sv.kd3_N_m_s_per_rad,
                  "derivative_on": sv.derivative_on, "computation_delay_samples": cfg.computation_delay_samples},
        "safety": {"angle_range_rad": list(cfg.angle_limits_rad),
                   "max_rate_rad_s": sv.max_speed_rad_s,
                   "gap_window_m": [0.0, float(rig.sensor.range_m[1])],
                   "sensor_range_m": list(rig.sensor.range_m),
                   "trip_saturated_samples": cfg.trip_saturated_samples,
                   "trip_rule": TRIP_RULE},
        "rig_units": _rig_units(rig, gains),
        "stability_recheck": _recheck(basis, model, ki is not None),
    })


def build_export(rig, gains, *, timestamp: str, spec: dict | None = None, trials: int = 0, seed: int = 0,
                 min_levitated_fraction: float = MIN_LEVITATED_FRACTION,
                 allow_failed_validation: bool = False, progress=None) -> dict:
    """The export content for ``gains`` on ``rig``, validated (write it with :func:`write_export`).

    Parameters
    ----------
    rig : Rig
        The parameter file the controller is built from (sample time [s], filter τ [s], delay, limits).
    gains : Gains
        kp [rad/m], kd [rad·s/m] in file order.
    timestamp : str
        Provenance timestamp, supplied by the caller so that the output is reproducible.
    spec : dict, optional
        The tuning specification to record (``TuningProblem.spec()``).
    trials, seed : int
        With ``trials`` > 0, a Monte Carlo of that many rigs over the uncertainty box, seeded.
    min_levitated_fraction : float
        Monte Carlo criterion, in [0, 1].
    allow_failed_validation : bool
        Write even when a check fails (recorded as ``validation.forced: true``); never for unstable gains.
    progress : callable, optional
        ``progress(fraction)`` as the acceptance check of a long disturbance spec advances, then as the Monte
        Carlo does (each from 0 to 1).

    Returns
    -------
    dict
        The file's content (docs/export-format.md), with its checksum.

    Raises
    ------
    ExportRefused
        Unstable gains on the full model, or a failed check without ``allow_failed_validation``.

    Notes
    -----
    The validation runs the checks it records in ``validation.checks`` (name, criterion, value,
    passed): the full model's Hurwitz test (never waived: unstable gains are not written), the
    nonlinear simulation check and, with ``trials``, a Monte Carlo over the uncertainty box
    (levitated fraction ≥ ``min_levitated_fraction``). When a check fails the export is refused
    unless ``allow_failed_validation``; the file then records ``validation.forced: true``.
    """
    from .analysis.stability import analyse
    from .model.plant import linearise, operating_point
    from .provenance import provenance
    from .sim.simulate import controller_config, monte_carlo
    from .sim.validation import validate_design

    if rig.controller is None or rig.servo is None or rig.sensor is None:
        raise TunerInputError(rig.source, "controller/servo/sensor", "are all required to export a controller",
                              show_value=False)
    if not (isinstance(min_levitated_fraction, (int, float)) and 0 <= min_levitated_fraction <= 1):
        raise TunerInputError("--min-levitated-fraction", "min_levitated_fraction", "must be in [0, 1]",
                              min_levitated_fraction)
    lin = linearise(operating_point(rig))
    model = EXPORT_MODEL
    rep = analyse(lin, gains, model)
    if not rep.stable:
        raise ExportRefused(f"gains are unstable on the {model} model (spectral abscissa "
                            f"{rep.spectral_abscissa:.6g} 1/s): nothing written")
    checks = [{"name": "stability", "criterion": _stability_criterion(model),
               "value": rep.spectral_abscissa, "passed": True}]
    sim = validate_design(rig, gains, progress=progress)
    n_sim = rig.n_balls
    checks.append({"name": "nonlinear_simulation", "criterion": _simulation_criterion(sim, n_sim),
                   "value": (n_sim - len(sim["failures"])) / n_sim if "spec" not in sim else
                   sim["runs_passed"] / sim["runs"], "passed": bool(sim["passed"]),
                   "failures": sim["failures"]})
    cfg = controller_config(rig, gains)
    mc = None
    not_checked = []
    if trials:
        mc = monte_carlo(rig, cfg, trials, seed, progress=progress)
        ok = mc["levitated_fraction"] >= min_levitated_fraction
        mc = {"trials": mc["trials"], "seed": mc["seed"], "levitated_fraction": mc["levitated_fraction"],
              "failures": mc["failures"], "min_levitated_fraction": float(min_levitated_fraction), "passed": ok}
        checks.append({"name": "monte_carlo", "criterion": _mc_criterion(min_levitated_fraction, trials, seed),
                       "value": mc["levitated_fraction"], "passed": ok})
    else:
        not_checked.append(NOT_RUN_MC)
    failed = [c for c in checks if not c["passed"]]
    if failed and not allow_failed_validation:
        raise ExportRefused("the file's own validation fails: " + "; ".join(_failed_text(c) for c in failed)
                            + ": nothing written (--allow-failed-validation writes it, marked forced)")
    version = PD_VERSION if cfg.integral_gains_rad_per_m_s is None else VERSION
    content = {
        "format": FORMAT, "format_version": version,
        "units": dict(UNITS if version == PD_VERSION else UNITS_PID),
        "difference_equations": list(difference_equations(version)),
        "provenance": {**provenance(), "timestamp": timestamp,
                       "objective_and_constraints": spec or {"note": "gains given by the user"}},
        "validation": {
            "passed": not failed, "forced": bool(failed),
            "checks": checks, "not_checked": not_checked,
            "model": model, "poles_1_s": [[float(p.real), float(p.imag)] for p in rep.poles],
            "decay_rate_1_s": -rep.spectral_abscissa, "min_damping": rep.min_damping,
            "margins": _margins_summary(lin, gains, model),
            "simulation": {"passed": sim["passed"], "test": sim.get("test") or f"rest with quantisation and a "
                           f"{sim['step_m']:.3g} m reference step on each ball, {sim['duration_s']} s",
                           **({"spec": sim["spec"], "rest": sim["rest"]} if "spec" in sim else {})},
            "monte_carlo": mc or {"note": "not run (export --trials N runs it)"},
        },
    }
    content.update(_determined(rig, gains))
    order = ["format", "format_version", "rig", "units", "sample_time_s", "balls", "integral", "derivative_filter",
             "reference_filter", "operating_point", "difference_equations", "servo", "safety", "rig_units",
             "provenance", "validation", "stability_recheck"]
    content = _clean({k: content[k] for k in order if k in content})
    content["checksum"] = {"algorithm": "sha256", "over": "canonical JSON of every other key (sorted keys, no "
                           "spaces)", "value": canonical_checksum(content)}
    return content


def _mc_criterion(min_fraction: float, trials: int, seed: int) -> str:
    """The Monte Carlo check's criterion, as the exporter writes it (and a reader rebuilds it from the record)."""
    return (f"levitated fraction >= {min_fraction:g} over {trials} trials drawn from the parameter file's uncertainty "
            f"box (seed {seed}, 1 s at rest)")


def _failed_text(check: dict) -> str:
    if check.get("failures"):
        return f"{check['name']}: " + "; ".join(check["failures"])
    return f"{check['name']}: {check['value']:.4g} does not meet {check['criterion']}"


def _margins_summary(lin, gains, model: str) -> dict:
    from .analysis.robustness import margins

    m = margins(lin, gains, model)
    return {k: m.get(k) for k in ("gain_margin", "phase_margin_deg", "crossover_rad_s", "delay_margin_s",
                                  "disk_margin", "sensitivity_peak")}


def _rig_units(rig, gains) -> dict | None:
    from .model.closed_loop import integral_gains
    ru = rig.rig_units
    if ru is None:
        return None
    ki = integral_gains(rig)
    per_rad = {"rad": 1.0, "deg": 180.0 / math.pi, "counts": ru.counts_per_rad}[ru.angle_command]
    unit = {"rad": "rad", "deg": "deg", "counts": "counts"}[ru.angle_command]
    return {"sensor_V_per_m": ru.sensor_V_per_m, "angle_command": ru.angle_command,
            "angle_command_per_rad": per_rad,
            "gains": [{"name": n, "kp": float(p) * per_rad / ru.sensor_V_per_m,
                       "kd": float(d) * per_rad / ru.sensor_V_per_m,
                       **({} if ki is None else {"ki": float(ki[j]) * per_rad / ru.sensor_V_per_m})}
                      for j, (n, p, d) in enumerate(zip(rig.ball_names, gains.kp, gains.kd))],
            "gain_units": {"kp": f"{unit}/V", "kd": f"{unit}*s/V", **({} if ki is None else {"ki": f"{unit}/(V*s)"})},
            "note": RIG_UNITS_NOTE}


def write_export(content: dict, path: str | Path, force: bool = False, inputs=(), option: str = "--out") -> Path:
    """Write atomically under the one overwrite rule of :mod:`tuner.fileio` (``force``, never an input)."""
    from .fileio import atomic_write_text

    text = f"# tuner-controller v{content.get('format_version', VERSION)}: generated by tuner; do not edit (the " \
        "checksum covers every value)\n" + \
        yaml.safe_dump(content, sort_keys=False, default_flow_style=False, width=1000, allow_unicode=True)
    return atomic_write_text(path, text, force=force, inputs=inputs, option=option)


# ---------------------------------------------------------------- the reader (numpy and PyYAML only)
@dataclass(frozen=True)
class ExportedController:
    content: dict
    config: ControllerConfig


def _finite_numbers(x, path, reasons):
    if isinstance(x, dict):
        for k, v in x.items():
            _finite_numbers(v, f"{path}.{k}", reasons)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            _finite_numbers(v, f"{path}[{i}]", reasons)
    elif isinstance(x, float) and not math.isfinite(x):
        reasons.append(f"non-finite number at {path.lstrip('.')}")


def _sample_count_reasons(content: dict) -> list[str]:
    """The whole numbers of samples the law runs: the saturation trip's count and the computation delay."""
    out = []
    sf = content.get("safety")
    n_sat = sf.get("trip_saturated_samples") if isinstance(sf, dict) else None
    if n_sat is not None and (isinstance(n_sat, bool) or not isinstance(n_sat, int) or n_sat < 0):
        out.append(f"safety.trip_saturated_samples is {n_sat!r}, expected a whole number of samples >= 0 or null")
    sv = content.get("servo")
    delay = sv.get("computation_delay_samples") if isinstance(sv, dict) else None
    if isinstance(delay, bool) or delay not in (0, 1):
        out.append(f"servo.computation_delay_samples is {delay!r}, expected 0 or 1 (the delays the law runs)")
    return out


def _real(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


#: what each number the law runs must be (a YAML boolean is no number: ``true`` would run as 1)
_RULES = {"number": lambda x: True, "number > 0": lambda x: x > 0, "number >= 0": lambda x: x >= 0}


def _law_values(c: dict, fv):
    """(path, value, rule) of every number the reader's law runs, and of the figures that restate them."""
    def sec(k):
        return c.get(k) if isinstance(c.get(k), dict) else {}
    yield "sample_time_s", c.get("sample_time_s"), "number > 0"
    balls: list = c["balls"] if isinstance(c.get("balls"), list) else []
    keys = (("kp_rad_per_m", "number"), ("kd_rad_s_per_m", "number"), ("setpoint_gap_m", "number > 0"))
    for i, b in enumerate(balls):
        for k, rule in keys + ((("ki_rad_per_m_s", "number"),) if fv == 1.3 else ()):
            yield f"balls[{i}].{k}", b.get(k) if isinstance(b, dict) else None, rule
    yield "derivative_filter.time_constant_s", sec("derivative_filter").get("time_constant_s"), "number >= 0"
    if fv in (1.2, 1.3):
        yield "reference_filter.time_constant_s", sec("reference_filter").get("time_constant_s"), "number >= 0"
    for k in ("theta0_rad", "theta0_deg"):
        yield f"operating_point.{k}", sec("operating_point").get(k), "number"
    for k in ("kp3_N_m_per_rad", "kd3_N_m_s_per_rad"):
        yield f"servo.{k}", sec("servo").get(k), "number"
    yield "safety.max_rate_rad_s", sec("safety").get("max_rate_rad_s"), "number > 0"
    for k in ("angle_range_rad", "gap_window_m", "sensor_range_m"):
        pair = sec("safety").get(k)
        yield f"safety.{k}", pair, "pair"
    yield "operating_point.equilibrium_gaps_m", sec("operating_point").get("equilibrium_gaps_m"), "numbers"
    for k in ("p0", "Q"):
        yield f"stability_recheck.{k}", sec("stability_recheck").get(k), "numbers"


def _value_reasons(content: dict, fv) -> list[str]:
    """Every number the law runs is a real number within its rule (not a boolean, not a text), the figures that
    restate one agree with it (θ0 in degrees, the equilibrium gaps), the sample counts are whole numbers and, in the
    formats whose texts are fixed (1.2, 1.3), every text beside the numbers is the exporter's (:data:`PROSE`)."""
    out = _sample_count_reasons(content)
    for path, x, rule in _law_values(content, fv):
        if rule == "pair":
            ok = isinstance(x, list) and len(x) == 2 and all(map(_real, x)) and x[0] < x[1]
            rule = "two numbers [low, high] with low < high"
        elif rule == "numbers":
            ok = _numbers(x)
            rule = "a list of numbers"
        else:
            ok = _real(x) and _RULES[rule](x)
            rule = "a " + rule
        if not ok:
            said = repr(_shown(x))
            out.append(f"{path} is {said if len(said) <= 60 else said[:57] + '...'}, expected {rule}")
    if out:
        return out
    op = content["operating_point"]
    if not math.isclose(op["theta0_deg"], math.degrees(op["theta0_rad"]), rel_tol=1e-12, abs_tol=1e-12):
        out.append(f"operating_point.theta0_deg is {op['theta0_deg']!r}, but theta0_rad {op['theta0_rad']!r} is "
                   f"{math.degrees(op['theta0_rad'])!r} deg")
    if op["equilibrium_gaps_m"] != [b["setpoint_gap_m"] for b in content["balls"]]:
        out.append("operating_point.equilibrium_gaps_m differ from the balls' setpoint_gap_m (the exporter writes the "
                   "same gaps)")
    if fv in (1.2, 1.3):
        for (section, key), text in PROSE.items():
            if (section != "integral" or fv == 1.3) and isinstance(content.get(section), dict) \
                    and content[section].get(key) != text:
                out.append(f"{section}.{key} is not what the exporter writes (the reader runs the law that text "
                           "states)")
    return out


def _rig_units_version(ru: Any, fv) -> list[str]:
    """An integral gain among the rig-unit gains of a file that is not format 1.3 (the pid structure's)."""
    ru = ru if isinstance(ru, dict) else {}
    ru_gains = ru["gains"] if isinstance(ru.get("gains"), list) else []
    if fv != 1.3 and (any(isinstance(g, dict) and "ki" in g for g in ru_gains) or
                      (isinstance(ru.get("gain_units"), dict) and "ki" in ru["gain_units"])):
        return [f"rig_units: an integral gain (gains[].ki, gain_units.ki) needs format_version 1.3 (a {fv} "
                "reader runs the law without its integrator)"]
    return []


def check_content(content: Any, params_sha256: str | None = None) -> list[str]:
    """Every reason to refuse the parsed file (empty: accept)."""
    reasons: list[str] = []
    if not isinstance(content, dict):
        return ["not a mapping (truncated or not a controller file)"]
    if content.get("format") != FORMAT:
        reasons.append(f"format is {content.get('format')!r}, expected {FORMAT!r}")
    fv = content.get("format_version")
    if isinstance(fv, bool) or fv not in READS:
        reasons.append(f"format_version is {fv!r}, this reader reads {', '.join(map(str, READS))}")
    keys = _TOP_KEYS | ({"reference_filter"} if fv in (1.2, 1.3) else set()) | ({"integral"} if fv == 1.3 else set())
    missing = sorted(keys - set(content))
    unknown = sorted(set(content) - keys)
    if missing:
        reasons.append("missing keys: " + ", ".join(missing))
    if unknown:
        reasons.append("unknown keys: " + ", ".join(unknown))
    deep: list[str] = []
    _unknown_keys({k: v for k, v in content.items() if k in keys}, _TREE, "", deep)
    if deep:
        reasons.append("unknown keys (the reader runs nothing of them, so the exporter did not write this file): "
                       + ", ".join(deep))
    de = content.get("difference_equations")
    if fv in (1.2, 1.3) and de != list(difference_equations(fv)):
        i = next((i for i, (a, b) in enumerate(zip(de, difference_equations(fv))) if a != b), None) \
            if isinstance(de, list) else None
        where = f"difference_equations[{i}]" if i is not None else "difference_equations"
        reasons.append(f"{where} is not the text the exporter writes for format {fv} (the law it documents is the one "
                       f"the reader runs)")
    balls_ = content.get("balls")
    if fv == 1.3 and isinstance(balls_, list) and not all(isinstance(b, dict) and "ki_rad_per_m_s" in b
                                                         for b in balls_):
        reasons.append("balls: every ball of a format 1.3 (pid) file needs ki_rad_per_m_s")
    elif fv != 1.3 and isinstance(balls_, list) and any(isinstance(b, dict) and "ki_rad_per_m_s" in b
                                                        for b in balls_):
        reasons.append(f"balls: ki_rad_per_m_s needs format_version 1.3 (a {fv} reader would run the law without "
                       "its integrator)")
    reasons += _rig_units_version(content.get("rig_units"), fv) + (   # a 1.0 file records no checks (its validation
        _validation_consistency(content.get("validation")) if fv != 1 else [])  # is the older summary)
    if content.get("units") != (UNITS_PID if fv == 1.3 else UNITS):
        reasons.append("unit names differ from this reader's: " + json.dumps(content.get("units"), sort_keys=True))
    _finite_numbers(content, "", reasons)
    reasons += _value_reasons(content, fv)
    if reasons:
        return reasons
    ck = content.get("checksum") or {}
    try:
        actual = canonical_checksum(content)
    except ValueError:
        return ["cannot checksum the content"]
    if ck.get("algorithm") != "sha256" or ck.get("value") != actual:
        reasons.append("checksum mismatch: the content was changed after export")
    if params_sha256 is not None and content["rig"].get("parameter_file_sha256") != params_sha256:
        reasons.append("parameter file changed since export (its SHA-256 differs from the one recorded)")
    try:
        balls = content["balls"]
        K = np.ravel([[b["kp_rad_per_m"], b["kd_rad_s_per_m"]] for b in balls])
        rc = content["stability_recheck"]
        c = np.asarray(rc["p0"], float) + K @ np.asarray(rc["Q"], float)
        if rc.get("model", "full") == "discrete":
            bad = _discrete_recheck(c, float(content["sample_time_s"]), float(rc["margin"]))
            if bad:
                reasons.append("stability re-check fails: " + bad)
        else:
            roots = np.roots(c)
            if not np.all(roots.real < 0):
                reasons.append(f"stability re-check fails: closed-loop root with real part {roots.real.max():.6g} 1/s")
    except (KeyError, TypeError, ValueError) as exc:
        reasons.append(f"stability re-check impossible ({exc.__class__.__name__}: {exc})")
    return reasons


def read_controller(path: str | Path, params_sha256: str | None = None, rig=None) -> ExportedController:
    """Load and check an exported file; raise :class:`ControllerRefused` listing every reason to refuse.

    With ``rig`` (the parameter file, loaded) the file is also checked against it as
    ``tuner verify --params`` does (:func:`check_against_rig`); that check needs the rest of
    the package, the plain reader only numpy and PyYAML.
    """
    from .model.rig import safe_load

    p = Path(path)
    if p.exists() and not p.is_file():      # a FIFO or a device would block or never end
        raise ControllerRefused(str(path), ["not a regular file"])
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ControllerRefused(str(path), [f"not a readable file ({exc.__class__.__name__})"]) from None
    try:
        content = safe_load(text)
    except yaml.YAMLError as exc:       # a refused limit or duplicate key says which (rig.YAMLRefused)
        raise ControllerRefused(str(path), [getattr(exc, "rule", None) and str(exc)
                                            or "not valid YAML (truncated or damaged)"]) from None
    reasons = check_content(content, None if rig is not None else params_sha256)
    if not reasons and rig is not None:
        reasons = check_against_rig(content, rig)
    if reasons:
        raise ControllerRefused(str(path), reasons, content)
    try:
        cfg = config_from_content(content)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ControllerRefused(str(path), [f"cannot build the controller ({exc.__class__.__name__}: {exc})"]) \
            from None
    return ExportedController(content=content, config=cfg)


#: prose the tool writes beside the numbers; not compared against the parameter file
_PROSE = {"discretisation", "setpoint", "trip_rule", "rule", "note"}
#: keys a 1.0 file does not have (the reader then uses the value its text states)
_OPTIONAL = {"safety.trip_saturated_samples"}


def _numbers(x) -> bool:
    return isinstance(x, list) and len(x) > 0 and all(
        (isinstance(v, (int, float)) and not isinstance(v, bool)) or _numbers(v) for v in x)


def _differs(got, want) -> bool:
    if isinstance(want, bool) or isinstance(got, bool) or isinstance(want, str) or want is None:
        return got != want or type(got) is not type(want)
    if isinstance(want, (int, float)):
        return not (isinstance(got, (int, float)) and math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-300))
    return True


#: sections the parameter file determines key by key: a key it does not give is refused there (the rig-unit gains
#: the hardware reads: an integral gain in a pd rig's file, say)
_CLOSED = {"rig_units"}


def _a_mapping(got, want: dict, path: str, reasons: list[str]) -> bool:
    """Whether ``got`` is a mapping (else a reason); in a section of :data:`_CLOSED` also every key of it the
    parameter file does not determine (a reason each)."""
    if not isinstance(got, dict):
        reasons.append(f"{path} is not a mapping; the parameter file determines it")
        return False
    for k in got if path.split(".")[0].split("[")[0] in _CLOSED else ():
        if k not in want and k not in _PROSE:
            reasons.append(f"{f'{path}.{k}' if path else k} is in the file, but the parameter file determines no "
                           "such value (the exporter writes none for this rig)")
    return True


def _compare(got, want, path: str, reasons: list[str]) -> None:
    if isinstance(want, dict):
        if not _a_mapping(got, want, path, reasons):
            return
        for k, w in want.items():
            sub = f"{path}.{k}" if path else k
            if k in _PROSE:
                continue
            if k not in got:
                if sub not in _OPTIONAL:
                    reasons.append(f"{sub} is missing; the parameter file gives {json.dumps(w)}")
                continue
            _compare(got[k], w, sub, reasons)
    elif _numbers(want):
        w = np.asarray(want, float)
        try:
            g = np.asarray(got, float)
        except (TypeError, ValueError):
            reasons.append(f"{path} is not an array of numbers; the parameter file determines it")
            return
        if g.shape != w.shape:
            reasons.append(f"{path} has shape {g.shape}, the parameter file gives {w.shape}")
            return
        bad = ~np.isclose(g, w, rtol=1e-12, atol=0.0)
        if bad.any():
            at = tuple(int(x) for x in np.argwhere(bad)[0])
            idx = "".join(f"[{x}]" for x in at)
            reasons.append(f"{path}{idx} is {float(g[at])!r}, the parameter file gives {float(w[at])!r}"
                           + (f" ({int(bad.sum())} entries differ)" if bad.sum() > 1 else ""))
    elif isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            reasons.append(f"{path} has {len(got) if isinstance(got, list) else 'no'} entries, the parameter file "
                           f"gives {len(want)}")
            return
        for i, (g_, w_) in enumerate(zip(got, want)):
            _compare(g_, w_, f"{path}[{i}]", reasons)
    elif _differs(got, want):
        reasons.append(f"{path} is {_shown(got)!r}, the parameter file gives {_shown(want)!r}")


def _shown(x):
    """A value as a reason shows it: numpy scalars as the Python number they hold (no ``np.float64(…)``)."""
    return x.item() if isinstance(x, np.generic) else x


#: the largest componentwise backward error of the file's re-check polynomial at its gains (relative to the
#: magnitude of the terms summed, |p0| + |K|·|Q|, coefficient by coefficient) that still counts as the one the
#: parameter file determines. Another BLAS kernel gives about 5e-12 on the paper's rig (the entries of Q
#: themselves differ by up to 2e-8 relative: they are differences of nearly equal terms of an expm).
RECHECK_BACKWARD_ERROR = 1e-8


def _compare_recheck(got, want: dict, K: np.ndarray, reasons: list[str]) -> None:
    """``stability_recheck`` against the one rebuilt from the parameter file: the same model and margin, and
    p0, Q equal up to :data:`RECHECK_BACKWARD_ERROR` in the backward-error sense at the file's gains."""
    path = "stability_recheck"
    if not isinstance(got, dict):
        reasons.append(f"{path} is not a mapping; the parameter file determines it")
        return
    _compare({k: v for k, v in got.items() if k not in ("p0", "Q")},
             {k: v for k, v in want.items() if k not in ("p0", "Q")}, path, reasons)
    p0w, Qw = np.asarray(want["p0"], float), np.asarray(want["Q"], float)
    try:
        p0g, Qg = np.asarray(got.get("p0"), float), np.asarray(got.get("Q"), float)
    except (TypeError, ValueError):
        reasons.append(f"{path}.p0/Q are not arrays of numbers; the parameter file determines them")
        return
    for name, g, w in (("p0", p0g, p0w), ("Q", Qg, Qw)):
        if g.shape != w.shape:
            reasons.append(f"{path}.{name} has shape {g.shape}, the parameter file gives {w.shape}")
            return
    scale = np.abs(p0w) + np.abs(K) @ np.abs(Qw)          # the magnitude of the terms of each coefficient
    for name, g, w, err in (("p0", p0g, p0w, np.abs(p0g - p0w) / scale),
                            ("Q", Qg, Qw, np.abs(K)[:, None] * np.abs(Qg - Qw) / scale[None, :])):
        bad = ~(err <= RECHECK_BACKWARD_ERROR)
        if bad.any():
            i = tuple(int(x) for x in np.argwhere(bad)[0])
            idx = "".join(f"[{x}]" for x in i)
            reasons.append(f"{path}.{name}{idx} is {float(g[i])!r}, the parameter file gives {float(w[i])!r} "
                           f"(backward error {float(err[i]):.3g} at the file's gains, allowed "
                           f"{RECHECK_BACKWARD_ERROR:g}" + (f"; {int(bad.sum())} entries differ)" if bad.sum() > 1
                                                             else ")"))


def _checks_as_written(v: dict, checks: list, names: list) -> list[str]:
    """The checks' values and texts as the exporter writes them: the simulation check's value (the share of its
    runs that passed: 1 exactly when it passed), the stability criterion, ``not_checked``, the Monte Carlo record."""
    out = []
    if "nonlinear_simulation" in names:
        c = checks[names.index("nonlinear_simulation")]
        val = c.get("value")
        if not (isinstance(val, (int, float)) and not isinstance(val, bool) and 0 <= val <= 1) or \
                (val == 1) is not (c.get("passed") is True):
            out.append(f"validation.checks (nonlinear_simulation): its value {val!r} (the share of runs that passed) "
                       f"does not agree with its verdict passed {c.get('passed')!r}")
    if "stability" in names and v.get("model") in ("full", "discrete") and \
            checks[names.index("stability")].get("criterion") != _stability_criterion(v["model"]):
        out.append("validation.checks (stability): its criterion is not the exporter's for the model "
                   f"{v['model']!r}")
    if "not_checked" in v and v.get("not_checked") != ([] if "monte_carlo" in names else [NOT_RUN_MC]):
        out.append(f"validation.not_checked is {v.get('not_checked')!r}: the exporter lists exactly what it did not "
                   "run")
    mc = v.get("monte_carlo")
    if "monte_carlo" in names and isinstance(mc, dict) and "trials" not in mc:
        out.append("validation.monte_carlo is the \"not run\" note, but validation.checks holds a monte_carlo check "
                   "(the exporter writes the record of the run it checked)")
    return out + _mc_record_shape(mc)


def _validation_consistency(v: Any) -> list[str]:
    """Why the file's validation verdicts disagree with its own checks (empty: they agree).

    ``passed`` is true exactly when every check passed, ``forced`` exactly when one failed; each check's verdict
    follows from its value where the criterion is a number (the stability check: spectral abscissa < 0; the
    Monte Carlo: levitated fraction ≥ its minimum); the Monte Carlo record and its check say the same.
    """
    if not isinstance(v, dict) or not isinstance(v.get("checks"), list) or \
            not all(isinstance(c, dict) for c in v["checks"]):
        return ["validation.checks must be a list of checks"]
    out, checks = [], v["checks"]
    ok = [c.get("passed") is True for c in checks]
    if v.get("passed") is not all(ok) or v.get("forced") is not (not all(ok)):
        out.append(f"validation.passed is {v.get('passed')!r} and validation.forced {v.get('forced')!r}, but "
                   f"{sum(not x for x in ok)} of its {len(checks)} checks failed")
    mc, least = _mc_record_and_minimum(v)
    for i, c in enumerate(checks):
        val = c.get("value")
        if not isinstance(val, (int, float)) or isinstance(val, bool):
            continue
        want = {"stability": val < 0, "monte_carlo": val >= least}.get(c.get("name"))
        if want is not None and c.get("passed") is not want:
            out.append(f"validation.checks[{i}] ({c.get('name')}) says passed {c.get('passed')!r} for the value "
                       f"{val!r}: its criterion gives {want}")
    names = [c.get("name") for c in checks]
    if "monte_carlo" in names and "passed" in mc:      # the check restates its record: criterion, value, verdict
        c = checks[names.index("monte_carlo")]
        try:
            text = _mc_criterion(float(mc["min_levitated_fraction"]), int(mc["trials"]), int(mc["seed"]))
            same = c.get("criterion") == text and c.get("value") == mc.get("levitated_fraction") and \
                mc["passed"] is (float(mc["levitated_fraction"]) >= float(mc["min_levitated_fraction"]))
        except (KeyError, TypeError, ValueError):
            same = False
        if not same:
            out.append("validation.monte_carlo and its check in validation.checks disagree (criterion, fraction or "
                       "verdict)")
    if "nonlinear_simulation" in names:
        c = checks[names.index("nonlinear_simulation")]
        sim: dict = v["simulation"] if isinstance(v.get("simulation"), dict) else {}
        if (c.get("passed") is True) is not (not c.get("failures")) or sim.get("passed") is not c.get("passed"):
            out.append("validation.checks (nonlinear_simulation): its verdict, its failures and validation.simulation "
                       "disagree")
    out += _checks_as_written(v, checks, names)       # values and texts as the exporter writes them
    if "passed" in mc and ("monte_carlo" not in names or mc["passed"] is not ok[names.index("monte_carlo")]):
        out.append(f"validation.monte_carlo says passed {mc['passed']!r}, its check in validation.checks "
                   + ("is missing" if "monte_carlo" not in names else f"says {ok[names.index('monte_carlo')]}"))
    if "stability" not in names:
        out.append("validation.checks has no stability check (the export never waives it)")
    return out


#: the check the export did not run without --trials (``validation.not_checked``)
NOT_RUN_MC = "monte_carlo: not run (export --trials N runs it)"
#: the Monte Carlo record's keys and what each must be (a record without ``trials`` is the "not run" note)
_MC_RECORD = {"trials": "a whole number >= 1", "seed": "a whole number >= 0",
              "levitated_fraction": "a number in [0, 1]", "min_levitated_fraction": "a number in [0, 1]",
              "passed": "true or false", "failures": "a mapping of failure modes to counts"}


def _simulation_criterion(sim: dict, n_balls: int) -> str:
    """The nonlinear simulation check's criterion, as the exporter writes it (from :func:`validate_design`'s
    result)."""
    return sim.get("test") or (f"all {n_balls} trials levitated and at rest at the end (trial j: rest with "
                               f"quantisation, a {sim['step_m']:.3g} m reference step on ball j at 0.2 s, "
                               f"{sim['duration_s']} s)")


def _stability_criterion(model: str) -> str:
    return f"spectral abscissa of the {model} model < 0 1/s"


def _mc_record_and_minimum(v: dict) -> tuple[dict, float]:
    """``validation.monte_carlo`` (a mapping, else empty) and its minimum levitated fraction (the default when it
    states none; NaN, which no fraction meets, when it states one that is no number in [0, 1]: its shape check
    names it)."""
    mc: dict = v["monte_carlo"] if isinstance(v.get("monte_carlo"), dict) else {}
    least = mc.get("min_levitated_fraction", MIN_LEVITATED_FRACTION)
    return mc, float(least) if _mc_value_ok("min_levitated_fraction", least) else math.nan


def _mc_value_ok(key: str, x: Any) -> bool:
    """A Monte Carlo record's value of its kind (:data:`_MC_RECORD`)."""
    whole = isinstance(x, int) and not isinstance(x, bool)
    if key in ("trials", "seed"):
        return whole and x >= (1 if key == "trials" else 0)
    if key in ("levitated_fraction", "min_levitated_fraction"):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and 0 <= x <= 1
    if key == "passed":
        return isinstance(x, bool)
    return isinstance(x, dict) and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in x.values())


def _mc_record_shape(mc: Any) -> list[str]:
    """Why ``validation.monte_carlo`` is not a record the exporter writes (empty: it is one): the "not run" note, or
    every key of :data:`_MC_RECORD` with a value of its kind."""
    if not isinstance(mc, dict):
        return ["validation.monte_carlo must be a mapping"]
    if "trials" not in mc:
        return [] if set(mc) == {"note"} else ["validation.monte_carlo without trials must be the exporter's "
                                               "\"not run\" note"]
    out = []
    for key, rule in _MC_RECORD.items():
        ok = _mc_value_ok(key, mc.get(key))
        if not ok:
            out.append(f"validation.monte_carlo.{key} is {'missing' if key not in mc else repr(_shown(mc[key]))}, "
                       f"expected {rule}")
    return out + _extra_keys_reason(mc, _MC_RECORD, "validation.monte_carlo", "the exporter does not write")


def _extra_keys_reason(record: dict, known, where: str, why: str) -> list[str]:
    """One reason naming the keys of ``record`` outside ``known`` (empty: none)."""
    extra = sorted(map(str, set(record) - set(known)))
    return [f"{where} has keys {why}: " + ", ".join(extra)] if extra else []


def validation_summary(content: dict) -> dict:
    """What the file says of its own validation: ``validation_passed``, ``forced`` and the failed checks."""
    v = content.get("validation") if isinstance(content, dict) else None
    v = v if isinstance(v, dict) else {}
    failed = [_failed_text(c) for c in v.get("checks") or [] if isinstance(c, dict) and c.get("passed") is not True]
    return {"validation_passed": v.get("passed") is True, "forced": v.get("forced") is True, "failed_checks": failed}


def _discrete_recheck(c: np.ndarray, sample_time_s: float, margin: float) -> str | None:
    """Why the w-polynomial c of the sampled loop is not stable with the margin (None: it is)."""
    if not (sample_time_s > 0 and 0 <= margin < 1):
        return f"sample_time_s {sample_time_s!r} or margin {margin!r} out of range"
    if not c[0] > 0:
        return f"leading coefficient {c[0]:.6g} <= 0 (a root at or beyond z = -1)"
    w = np.roots(c)
    h = sample_time_s / 2
    zmax = float(np.max(np.abs((1 + h * w) / (1 - h * w))))
    if not zmax < 1 - margin:
        return (f"sampled closed loop has a root with |z| = {zmax:.12g} (must be < 1 - {margin:g}; decay rate "
                f"{-math.log(zmax) / sample_time_s:.6g} 1/s)")
    return None


def check_against_rig(content: dict, rig) -> list[str]:
    """Every reason the file does not match the parameter file (empty: it matches).

    Recomputes from ``rig`` and the file's gains everything the parameter file determines — rig
    name, ball order and names, sample time, filter, delay, servo gains, θ0, setpoint gaps,
    safety limits, the rig-unit conversion and the stability polynomial — compares each value
    with the file's, and rebuilds the full model's closed-loop polynomial from the rig (not
    from the file) to check that the file's gains are stable on it.
    """
    from .model.closed_loop import Gains

    if not isinstance(content.get("rig"), dict) or not isinstance(content.get("balls"), list):
        return ["rig must be a mapping and balls a list"]
    reasons: list[str] = []
    sha_differs = rig.sha256 is not None and content["rig"].get("parameter_file_sha256") != rig.sha256
    names = [b.get("name") if isinstance(b, dict) else None for b in content["balls"]]
    if content["rig"].get("name") != rig.name:
        reasons.append(f"rig.name is {content['rig'].get('name')!r}: the file was made for another rig than "
                       f"{rig.name!r}")
    if len(names) != rig.n_balls:
        reasons.append(f"balls has {len(names)} ball(s), rig {rig.name!r} has {rig.n_balls}: made for another rig")
        return reasons + (["parameter file changed since export (its SHA-256 differs from the one recorded)"]
                          if sha_differs else [])
    if names != list(rig.ball_names):
        reasons.append(f"balls names are {names}, rig {rig.name!r} has {list(rig.ball_names)} (in this order)")
    if rig.controller is None or rig.servo is None or rig.sensor is None:
        reasons.append(f"{rig.source}: the parameter file has no controller/servo/sensor section to check against")
        return reasons
    try:
        gains = Gains(kp=tuple(float(b["kp_rad_per_m"]) for b in content["balls"]),
                      kd=tuple(float(b["kd_rad_s_per_m"]) for b in content["balls"]))
    except (KeyError, TypeError, ValueError) as exc:
        return reasons + [f"balls: gains unreadable ({exc.__class__.__name__})"]
    rig = _with_file_filter(rig, content)      # τ is a design variable (tune --objective survive), like the gains
    rc = content.get("stability_recheck")
    rc_model: str = rc["model"] if isinstance(rc, dict) and rc.get("model") in ("full", "discrete") else EXPORT_MODEL
    want = _determined(rig, gains, rc_model)
    del want["rig"]["name"], want["rig"]["parameter_file_sha256"]   # reported above / by check_content
    del want["rig"]["parameter_values_sha256"]                        # reported below
    if "reference_filter" not in content and want["reference_filter"]["time_constant_s"] == 0:
        del want["reference_filter"]          # a file from before 1.2 runs no prefilter: right for a rig without one
    if ("integral" in content) != ("integral" in want):
        reasons.append("integral: the file runs the pid structure, but neither the parameter file nor the file's "
                       "provenance (objective_and_constraints.integral_gains_rad_per_m_s) gives its integral gains"
                       if "integral" in content else "integral is missing: the parameter file runs the pid structure "
                       "(controller.structure), the file the pd law")
    recheck = want.pop("stability_recheck")
    for key, w in want.items():
        _compare(content.get(key), w, key, reasons)
    _compare_recheck(content.get("stability_recheck"), recheck, gains.vector, reasons)
    from .model.closed_loop import closed_loop_basis
    from .model.plant import linearise, operating_point

    lin = linearise(operating_point(rig))
    c = closed_loop_basis(lin, "full").coefficients(gains.vector[None, :])[0]
    roots = np.roots(c)
    if rc_model == "full" and not np.all(roots.real < 0):     # a file from before the discrete model
        reasons.append(f"stability: the closed-loop polynomial rebuilt from the parameter file and the file's gains "
                       f"has a root with real part {roots.real.max():.6g} 1/s (unstable)")
    # the loop that runs: the sampled loop rebuilt from the parameter file, whatever model the file states
    bad = _discrete_recheck(closed_loop_basis(lin, "discrete").coefficients(gains.vector[None, :])[0],
                            rig.controller.sample_time_s, DISCRETE_MARGIN)
    if bad:
        reasons.append("stability: the sampled loop rebuilt from the parameter file and the file's gains is not "
                       "stable: " + bad)
    reasons += _check_validation_figures(content.get("validation"), lin, gains)
    recorded = content["rig"].get("parameter_values_sha256")
    if sha_differs and recorded is not None and rig.values_sha256 is not None and recorded != rig.values_sha256:
        reasons.append("parameter file changed since export: its values changed (the SHA-256 of its parsed values "
                       "differs from the one recorded" + (", besides the values above)" if reasons else
                                             "; the controller's own values all match, so what changed is elsewhere: "
                                             "the uncertainty box, the tuning section, …)"))
    elif sha_differs and reasons:   # bytes and values differ: the parameter file was changed (or is another one)
        reasons.append("parameter file changed since export (its SHA-256 differs from the one recorded, and so do "
                       "the values above)")
    return list(dict.fromkeys(reasons))


def _with_file_filter(rig, content):
    """The rig with the file's derivative filter τ, reference prefilter τ_r and (pid) integral gains where the file
    declares them part of the design (else the rig's own).

    ``tune --objective survive`` tunes τ with the gains; its export records the τ in
    ``provenance.objective_and_constraints.derivative_filter_s``, and the export of a design
    (``tuner-gains/2``) records its τ and τ_r there the same way (``reference_filter_s``). Any other τ or τ_r
    than the parameter file's is compared against the parameter file (and refused).
    """
    for section, key in (("derivative_filter", "derivative_filter_s"), ("reference_filter", "reference_filter_s")):
        try:
            tau = float(content[section]["time_constant_s"])
            declared = float(content["provenance"]["objective_and_constraints"][key])
        except (KeyError, TypeError, ValueError):
            continue
        if math.isfinite(tau) and tau >= 0 and tau == declared:
            rig = rig.with_derivative_filter(tau) if section == "derivative_filter" else rig.with_reference_filter(tau)
    try:                 # the pid structure's integral gains, a design variable recorded the same way
        ki = [float(b["ki_rad_per_m_s"]) for b in content["balls"]]
        declared_ki = [float(x) for x in
                       content["provenance"]["objective_and_constraints"]["integral_gains_rad_per_m_s"]]
    except (KeyError, TypeError, ValueError):
        return rig
    if ki == declared_ki and all(math.isfinite(x) for x in ki) and any(ki) and len(ki) == rig.n_balls:
        rig = rig.with_integral_gains(ki)
    return rig


def _number(x: Any) -> float:
    """``float(x)`` of a file's value (TypeError for None or a mapping, ValueError for text: the caller's refusal)."""
    return float(x)


def _items(x: Any) -> list:
    """The entries of a file's list (TypeError when it is none)."""
    if not isinstance(x, (list, tuple)):
        raise TypeError("not a list")
    return list(x)


def _check_validation_figures(v: Any, lin, gains) -> list[str]:
    """The validation's eigenvalue figures (model, decay, damping, poles), recomputed from the rig and the
    file's gains. The simulation and Monte Carlo records are not re-run here (that is `tuner validate`)."""
    from .analysis.conditioning import model_tolerances, within
    from .analysis.stability import analyse

    if not isinstance(v, dict):
        return ["validation is not a mapping"]
    if v.get("model") not in ("full", "discrete"):
        return [f"validation.model is {v.get('model')!r}; the export checks the discrete (before it: the full) model"]
    rep = analyse(lin, gains, v["model"])
    tol = model_tolerances(lin, gains, v["model"])
    out = []
    stab = [(i, c) for i, c in enumerate(v.get("checks") or []) if isinstance(c, dict) and c.get("name") == "stability"]
    for i, c in stab:            # the stability check's figure: the spectral abscissa of the validation's model
        try:
            ok = abs(_number(c.get("value")) - rep.spectral_abscissa) <= tol.decay_rate
        except (TypeError, ValueError):
            ok = False
        if not ok:
            out.append(f"validation.checks[{i}] (stability) has the value {c.get('value')!r}; recomputed from the "
                       f"parameter file and the file's gains: {rep.spectral_abscissa:.12g} 1/s")
    want = {"decay_rate_1_s": (-rep.spectral_abscissa, tol.decay_rate), "min_damping": (rep.min_damping,
                                                                                        tol.min_damping)}
    for key, (w, t) in want.items():
        try:
            ok = abs(_number(v.get(key)) - w) <= t
        except (TypeError, ValueError):
            ok = False
        if not ok:
            out.append(f"validation.{key} is {v.get(key)!r}; recomputed from the parameter file and the file's "
                       f"gains: {w:.12g} (tolerance {t:.3g}, from the conditioning of the closed loop)")
    try:
        same, _ = within(np.array([complex(re, im) for re, im in _items(v.get("poles_1_s"))]), tol)
    except (TypeError, ValueError):
        same = False
    if not same:
        out.append("validation.poles_1_s differ from the poles recomputed from the parameter file and the file's gains "
                   "(beyond each pole's tolerance from the conditioning of the closed loop)")
    if isinstance(v.get("margins"), dict):
        out += _margin_reasons(v["margins"], _margins_summary(lin, gains, v["model"]))
    return out


#: the relative tolerance of a recomputed stability margin: the margins come from the sampled loop's frequency
#: response (an expm that another BLAS kernel rounds at ~1e-8 relative) and a root search to ~1e-12; a forged
#: margin moves by far more
MARGIN_RTOL = 1e-5


def _margin_reasons(got: dict, want: dict) -> list[str]:
    """Each of ``validation.margins`` recomputed from the parameter file and the file's gains (None where the loop
    has no such crossing), within :data:`MARGIN_RTOL`."""
    out = []
    for key, w in want.items():
        g = got.get(key)
        ws, gs = np.atleast_1d(np.asarray(w if w is not None else [], float)), None
        try:
            gs = np.atleast_1d(np.asarray(g if g is not None else [], float))
            ok = gs.shape == ws.shape and bool(np.all(np.isclose(gs, ws, rtol=MARGIN_RTOL, atol=1e-12)
                                                      | (np.isinf(gs) & np.isinf(ws) & (np.sign(gs) == np.sign(ws)))))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            out.append(f"validation.margins.{key} is {_shown(g)!r}; recomputed from the parameter file and the file's "
                       f"gains: {_shown(w)!r} (relative tolerance {MARGIN_RTOL:g})")
    return out


def load_rig_controller(path: str | Path, trials: int = 1, params_sha256: str | None = None,
                        rig=None) -> RigController:
    """The reference rig controller for an exported file (refuses a bad file)."""
    return RigController(read_controller(path, params_sha256, rig).config, trials=trials)


#: how far a re-run Monte Carlo's levitated fraction may lie from the recorded one (another machine's sine or
#: compiler can flip a trial whose rig sits at the edge of the box that holds; a forged verdict moves it by far
#: more): the larger of three trials' worth and three binomial standard deviations
def _mc_tolerance(p: float, trials: int) -> float:
    return max(3.0 / trials, 3.0 * math.sqrt(max(p * (1 - p), 0.0) / trials))


def rerun_validation(content: dict, rig) -> tuple[list[str], dict]:
    """Re-run the file's nonlinear validation from the parameter file (``tuner verify --params``): the simulation
    check (the file's ``tuning.disturbances`` or the rest-and-step check) and, when the file records one, its Monte
    Carlo with the recorded trials and seed. Returns the reasons the records disagree with the re-run (a verdict,
    the disturbance spec, or a levitated fraction beyond :func:`_mc_tolerance`) and what the re-run found."""
    from .model.closed_loop import Gains
    from .sim.simulate import controller_config, monte_carlo
    from .sim.validation import validate_design

    rig = _with_file_filter(rig, content)
    gains = Gains(kp=tuple(float(b["kp_rad_per_m"]) for b in content["balls"]),
                  kd=tuple(float(b["kd_rad_s_per_m"]) for b in content["balls"]))
    v = content["validation"]
    rec = v.get("simulation") if isinstance(v.get("simulation"), dict) else {}
    sim = validate_design(rig, gains)
    out: list[str] = []
    found: dict = {"simulation_passed": bool(sim["passed"])}
    if rec.get("passed") is not bool(sim["passed"]):
        first = (sim.get("failures") or ["none"])[0]
        out.append(f"validation.simulation.passed is {rec.get('passed')!r}; re-run from the parameter file: "
                   f"{bool(sim['passed'])} (first failure: {first})")
    if "spec" in sim and (rec.get("spec") != _clean(sim["spec"]) or rec.get("test") != sim.get("test")):
        out.append("validation.simulation's spec and test are not the parameter file's tuning.disturbances")
    out += _simulation_check_differs(v, sim, rig.n_balls)
    out += _rest_record_differs(rec.get("rest"), sim.get("rest"))
    mc = v.get("monte_carlo") if isinstance(v.get("monte_carlo"), dict) else {}
    if "trials" in mc:
        trials, seed = int(mc["trials"]), int(mc["seed"])
        got = monte_carlo(rig, controller_config(rig, gains), trials, seed)["levitated_fraction"]
        tol = _mc_tolerance(got, trials)
        found.update(monte_carlo_levitated_fraction=got, monte_carlo_tolerance=tol)
        if abs(float(mc["levitated_fraction"]) - got) > tol:
            out.append(f"validation.monte_carlo.levitated_fraction is {mc['levitated_fraction']!r}; re-run from the "
                       f"parameter file ({trials} trials, seed {seed}): {got!r} (tolerance {tol:.3g})")
        elif abs(got - float(mc["min_levitated_fraction"])) > tol and \
                mc.get("passed") is not (got >= float(mc["min_levitated_fraction"])):
            out.append(f"validation.monte_carlo.passed is {mc.get('passed')!r}; the re-run's fraction {got!r} "
                       f"against its minimum {mc['min_levitated_fraction']!r} says otherwise")
    return out, found


def _simulation_check_differs(v: dict, sim: dict, n_balls: int) -> list[str]:
    """Why the nonlinear simulation check of ``validation.checks`` is not the re-run's (criterion; value 1 when the
    re-run passed)."""
    checks = [c for c in v.get("checks", []) if isinstance(c, dict) and c.get("name") == "nonlinear_simulation"]
    if not checks:
        return []
    out = []
    if checks[0].get("criterion") != _simulation_criterion(sim, n_balls):
        out.append("validation.checks (nonlinear_simulation): its criterion is not the check the parameter file "
                   "gives (re-run: " + _simulation_criterion(sim, n_balls) + ")")
    if sim["passed"] and checks[0].get("value") != 1.0:
        out.append(f"validation.checks (nonlinear_simulation): its value is {checks[0].get('value')!r}; the re-run "
                   "passed every run (1.0)")
    return out


#: how far a recorded rest figure may lie from the re-run's, as a factor: a largest peak-to-peak over a few runs of
#: the quantised limit cycle is a chaotic statistic (docs/survival.md) that a change of the simulation's last bits
#: moves by tens of per cent (a committed controller's angle noise: 0.051 rad recorded, 0.073 re-run), so it is a
#: plausibility check only: a figure forged by more than this factor either way is caught
REST_FIGURE_FACTOR = 2.0


def _rest_record_differs(rec: Any, rerun: Any) -> list[str]:
    """Why the recorded rest metrics of the simulation check are not the re-run's (within
    :data:`REST_FIGURE_FACTOR`; the levitated verdict and the count of rest runs exactly)."""
    if rerun is None:
        return [] if rec is None else ["validation.simulation.rest is recorded, but the parameter file's check has "
                                       "no rest runs"]
    if not isinstance(rec, dict):
        return ["validation.simulation.rest is missing or not a mapping; the re-run has rest metrics"]
    out = []

    def close(a, b) -> bool:
        if not isinstance(a, (int, float)) or isinstance(a, bool) or not math.isfinite(a) or a < 0:
            return False
        if isinstance(b, int):
            return a == b                   # a count (rest_trials): exactly
        a, b = float(a), float(b)
        return abs(a - b) <= 1e-15 or (a > 0 and b > 0 and 1 / REST_FIGURE_FACTOR <= a / b <= REST_FIGURE_FACTOR)

    for key, want in rerun.items():
        got = rec.get(key)
        if isinstance(want, dict):
            bad = [n for n, w in want.items() if isinstance(w, (int, float)) and not isinstance(w, bool)
                   and not close((got or {}).get(n) if isinstance(got, dict) else None, w)]
            if bad or not isinstance(got, dict) or set(got) != set(want):
                out.append(f"validation.simulation.rest.{key} differs from the re-run's {json.dumps(_clean(want))}")
        elif isinstance(want, bool) or not isinstance(want, (int, float)):
            if got != want:
                out.append(f"validation.simulation.rest.{key} is {_shown(got)!r}; the re-run gives {_shown(want)!r}")
        elif not close(got, want):
            out.append(f"validation.simulation.rest.{key} is {_shown(got)!r}; the re-run gives {_shown(want)!r} "
                       f"(compared to a factor of {REST_FIGURE_FACTOR:g}: a chaotic statistic)")
    return out + _extra_keys_reason(rec, rerun, "validation.simulation.rest", "the re-run does not")


def verify_file(path: str | Path, params_sha256: str | None = None, rig=None, rerun: bool = True) -> dict:
    """``{"ok", "reasons", "checked", "validation_passed", "forced", "failed_checks", "notes"}`` for ``tuner verify``.

    ``validation_passed``/``forced``/``failed_checks`` say what the file records of its own validation (an
    accepted file can be one written with ``--allow-failed-validation``); ``notes`` what was accepted and why
    (a parameter file whose bytes differ from the exported one's but whose values all match). With ``rig`` and
    ``rerun`` the validation is re-run from the parameter file (:func:`rerun_validation`; ``rerun``: what it found,
    else None), so a forged verdict with a recomputed checksum is refused too.
    """
    checked = "integrity only" if rig is None and params_sha256 is None else \
        "integrity and the parameter file's SHA-256" if rig is None else "integrity and the parameter file"
    notes: list[str] = []
    found = None
    try:
        content = read_controller(path, params_sha256, rig).content
        ok = True
        reasons: list[str] = []
        if rig is not None and rig.sha256 is not None and content["rig"].get("parameter_file_sha256") != rig.sha256:
            notes.append("the parameter file's bytes differ from the exported one's (its SHA-256: comments or "
                         "layout), " + ("and its parsed values are the exported ones (their SHA-256 matches)"
                                        if content["rig"].get("parameter_values_sha256") else
                                        "and every value the controller depends on matches; the file records no "
                                        "hash of the parameter values (written before it did), so the values it "
                                        "does not depend on (uncertainty box, tuning section) are not compared"))
        if rig is not None and rerun:
            reasons, found = rerun_validation(content, rig)
            ok = not reasons
    except ControllerRefused as exc:
        ok, reasons, content = False, exc.reasons, exc.content
    return {"ok": ok, "reasons": reasons, "checked": checked, **validation_summary(content), "notes": notes,
            "rerun": found}
