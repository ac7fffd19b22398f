"""The exported controller file (``tuner-controller`` version 1): write, read, verify.

The file is what the rig's real-time controller loads; ``docs/export-format.md``
documents every key and ``docs/export-schema.json`` is its JSON Schema. The
reader side (:func:`read_controller`, :func:`verify_file`, :func:`load_rig_controller`)
needs only numpy and PyYAML: it refuses a file whose format or version, unit
names, keys, numbers, checksum or stability re-check is off, each with its own
reason. The nonlinear simulation runs the :class:`~tuner.controller.RigController`
that :func:`load_rig_controller` builds, so what is validated is what ships.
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

from .controller import DISCRETISATION, ControllerConfig, RigController
from .errors import TunerError, TunerInputError

__all__ = ["FORMAT", "VERSION", "UNITS", "ExportRefused", "build_export", "write_export", "read_controller",
           "verify_file", "load_rig_controller", "canonical_checksum", "ControllerRefused", "check_content"]

FORMAT = "tuner-controller"
VERSION = 1
#: the unit of every quantity in the file; a reader refuses a file whose units differ
UNITS = {
    "kp": "rad/m", "kd": "rad*s/m", "gap": "m", "angle": "rad", "angular_rate": "rad/s", "time": "s",
    "servo_kp3": "N*m/rad", "servo_kd3": "N*m*s/rad", "pole": "1/s", "decay_rate": "1/s",
}
_TOP_KEYS = {"format", "format_version", "rig", "units", "sample_time_s", "balls", "derivative_filter",
             "operating_point", "difference_equations", "servo", "safety", "rig_units", "provenance", "validation",
             "stability_recheck", "checksum"}


class ExportRefused(TunerError):
    """The gains must not ship: unstable, or failing the nonlinear validation (exit status 3)."""


class ControllerRefused(TunerInputError):
    """An exported file is refused by the reader; ``reasons`` lists why."""

    def __init__(self, source: str, reasons: list[str]):
        self.reasons = list(reasons)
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


def build_export(rig, gains, *, timestamp: str, spec: dict | None = None, trials: int = 0, seed: int = 0) -> dict:
    """The export content for ``gains`` on ``rig``, validated; raises :class:`ExportRefused`."""
    from . import __version__
    from .plant import linearise, operating_point
    from .simulate import controller_config, monte_carlo, validate_design
    from .stability import analyse, closed_loop_basis, default_model

    if rig.controller is None or rig.servo is None or rig.sensor is None:
        raise TunerInputError(rig.source, "controller/servo/sensor", "are all required to export a controller",
                              show_value=False)
    lin = linearise(operating_point(rig))
    model = default_model(lin)          # the one rule every command follows (tuning.model, else the richest)
    rep = analyse(lin, gains, model)
    if not rep.stable:
        raise ExportRefused(f"gains are unstable on the {model} model (spectral abscissa "
                            f"{rep.spectral_abscissa:.6g} 1/s): nothing written")
    sim = validate_design(rig, gains)
    if not sim["passed"]:
        raise ExportRefused("gains fail the nonlinear validation: " + "; ".join(sim["failures"]) + ": nothing written")
    cfg = controller_config(rig, gains)
    mc = None
    if trials:
        mc = monte_carlo(rig, cfg, trials, seed)
        mc = {"trials": mc["trials"], "seed": mc["seed"], "levitated_fraction": mc["levitated_fraction"],
              "failures": mc["failures"]}
    basis = closed_loop_basis(lin, model)
    T = cfg.sample_time_s
    sv = rig.servo
    rig_units = _rig_units(rig, gains)
    content = {
        "format": FORMAT, "format_version": VERSION,
        "rig": {"name": rig.name, "parameter_file_sha256": rig.sha256, "ball_order": list(rig.ball_names)},
        "units": dict(UNITS),
        "sample_time_s": T,
        "balls": [{"name": n, "kp_rad_per_m": float(p), "kd_rad_s_per_m": float(d), "setpoint_gap_m": float(g)}
                  for n, p, d, g in zip(rig.ball_names, gains.kp, gains.kd, cfg.setpoint_gaps_m)],
        "derivative_filter": {"time_constant_s": cfg.derivative_filter_s, "discretisation": DISCRETISATION},
        "operating_point": {"theta0_rad": cfg.theta0_rad, "theta0_deg": math.degrees(cfg.theta0_rad),
                            "equilibrium_gaps_m": list(cfg.setpoint_gaps_m),
                            "setpoint": "the equilibrium gaps: z_j = setpoint_gap_m - measured gap"},
        "difference_equations": [
            "z_j[k] = setpoint_gap_m_j - y_j[k]            (y: measured gap, m; z up-positive)",
            "v_j[k] = (tau*v_j[k-1] + z_j[k] - z_j[k-1]) / (tau + T)   (v_j[-1] = 0, z_j[-1] = z_j[0])",
            "u[k] = -sum_j (kp_j*(z_j[k] - r_j[k]) + kd_j*v_j[k])       (r: reference, m)",
            "theta_ref[k + D] = clip(theta0 + u[k], angle_min, angle_max)  (D = computation_delay_samples)",
        ],
        "servo": {"kp3_N_m_per_rad": sv.kp3_N_m_per_rad, "kd3_N_m_s_per_rad": sv.kd3_N_m_s_per_rad,
                  "derivative_on": sv.derivative_on, "computation_delay_samples": cfg.computation_delay_samples},
        "safety": {"angle_range_rad": list(cfg.angle_limits_rad),
                   "max_rate_rad_s": sv.max_speed_rad_s,
                   "gap_window_m": [0.0, float(rig.sensor.range_m[1])],
                   "sensor_range_m": list(rig.sensor.range_m),
                   "trip_rule": "trip (magnet to 0 rad) when any measured gap leaves gap_window_m or sensor_range_m, "
                                "or when the angle command saturates at angle_range_rad for more than 50 samples"},
        "rig_units": rig_units,
        "provenance": {"tool": "tuner", "tool_version": __version__, "timestamp": timestamp,
                       "objective_and_constraints": spec or {"note": "gains given by the user"}},
        "validation": {
            "model": model, "poles_1_s": [[float(p.real), float(p.imag)] for p in rep.poles],
            "decay_rate_1_s": -rep.spectral_abscissa, "min_damping": rep.min_damping,
            "margins": _margins_summary(lin, gains, model),
            "simulation": {"passed": sim["passed"], "test": f"rest with quantisation and a {sim['step_m']:.3g} m "
                           f"reference step on each ball, {sim['duration_s']} s"},
            "monte_carlo": mc or {"note": "not run (export --trials N runs it)"},
        },
        "stability_recheck": {"model": model, "p0": basis.p0.tolist(), "Q": basis.Q.tolist(),
                              "rule": "coefficients c = p0 + [kp1, kd1, kp2, kd2, ...] @ Q (descending powers); "
                                      "every root of c must have a negative real part"},
    }
    content = _clean(content)
    content["checksum"] = {"algorithm": "sha256", "over": "canonical JSON of every other key (sorted keys, no "
                           "spaces)", "value": canonical_checksum(content)}
    return content


def _margins_summary(lin, gains, model: str) -> dict:
    from .robustness import margins

    m = margins(lin, gains, model)
    return {k: m.get(k) for k in ("gain_margin", "phase_margin_deg", "crossover_rad_s", "delay_margin_s",
                                  "disk_margin", "sensitivity_peak")}


def _rig_units(rig, gains) -> dict | None:
    ru = rig.rig_units
    if ru is None:
        return None
    per_rad = {"rad": 1.0, "deg": 180.0 / math.pi, "counts": ru.counts_per_rad}[ru.angle_command]
    unit = {"rad": "rad", "deg": "deg", "counts": "counts"}[ru.angle_command]
    return {"sensor_V_per_m": ru.sensor_V_per_m, "angle_command": ru.angle_command,
            "angle_command_per_rad": per_rad,
            "gains": [{"name": n, "kp": float(p) * per_rad / ru.sensor_V_per_m,
                       "kd": float(d) * per_rad / ru.sensor_V_per_m} for n, p, d in
                      zip(rig.ball_names, gains.kp, gains.kd)],
            "gain_units": {"kp": f"{unit}/V", "kd": f"{unit}*s/V"},
            "note": "command = angle_command_per_rad * theta; sensor volts = sensor_V_per_m * gap"}


def write_export(content: dict, path: str | Path, force: bool = False, inputs=(), option: str = "--out") -> Path:
    """Write atomically under the one overwrite rule of :mod:`tuner.fileio` (``force``, never an input)."""
    from .fileio import atomic_write_text

    text = "# tuner-controller v1: generated by tuner; do not edit (the checksum covers every value)\n" + \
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


def check_content(content: Any, params_sha256: str | None = None) -> list[str]:
    """Every reason to refuse the parsed file (empty: accept)."""
    reasons: list[str] = []
    if not isinstance(content, dict):
        return ["not a mapping (truncated or not a controller file)"]
    if content.get("format") != FORMAT:
        reasons.append(f"format is {content.get('format')!r}, expected {FORMAT!r}")
    if content.get("format_version") != VERSION:
        reasons.append(f"format_version is {content.get('format_version')!r}, this reader reads {VERSION}")
    missing = sorted(_TOP_KEYS - set(content))
    unknown = sorted(set(content) - _TOP_KEYS)
    if missing:
        reasons.append("missing keys: " + ", ".join(missing))
    if unknown:
        reasons.append("unknown keys: " + ", ".join(unknown))
    if content.get("units") != UNITS:
        reasons.append("unit names differ from this reader's: " + json.dumps(content.get("units"), sort_keys=True))
    _finite_numbers(content, "", reasons)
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
        roots = np.roots(c)
        if not np.all(roots.real < 0):
            reasons.append(f"stability re-check fails: closed-loop root with real part {roots.real.max():.6g} 1/s")
    except (KeyError, TypeError, ValueError) as exc:
        reasons.append(f"stability re-check impossible ({exc.__class__.__name__}: {exc})")
    return reasons


def read_controller(path: str | Path, params_sha256: str | None = None) -> ExportedController:
    """Load and check an exported file; raise :class:`TunerInputError` listing every reason to refuse."""
    from .rig import safe_load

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
    reasons = check_content(content, params_sha256)
    if reasons:
        raise ControllerRefused(str(path), reasons)
    b = content["balls"]
    cfg = ControllerConfig(
        sample_time_s=float(content["sample_time_s"]),
        kp_rad_per_m=tuple(float(x["kp_rad_per_m"]) for x in b),
        kd_rad_s_per_m=tuple(float(x["kd_rad_s_per_m"]) for x in b),
        derivative_filter_s=float(content["derivative_filter"]["time_constant_s"]),
        computation_delay_samples=int(content["servo"]["computation_delay_samples"]),
        setpoint_gaps_m=tuple(float(x["setpoint_gap_m"]) for x in b),
        theta0_rad=float(content["operating_point"]["theta0_rad"]),
        angle_limits_rad=tuple(float(x) for x in content["safety"]["angle_range_rad"]))
    return ExportedController(content=content, config=cfg)


def load_rig_controller(path: str | Path, trials: int = 1, params_sha256: str | None = None) -> RigController:
    """The reference rig controller for an exported file (refuses a bad file)."""
    return RigController(read_controller(path, params_sha256).config, trials=trials)


def verify_file(path: str | Path, params_sha256: str | None = None) -> dict:
    """``{"ok": bool, "reasons": [...]}`` for ``tuner verify``."""
    try:
        read_controller(path, params_sha256)
        return {"ok": True, "reasons": []}
    except ControllerRefused as exc:
        return {"ok": False, "reasons": exc.reasons}
