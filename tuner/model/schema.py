"""Validation written as data: the fields of every section of the parameter file.

Each :class:`Field` declares a key, its unit, what it must be and what it means.
:func:`validate_section` applies the declarations to a parsed YAML mapping and
raises :class:`~tuner.errors.ParameterError` naming the file, the key, the rule
and the value on the first violation. The same declarations generate the
reference table in ``docs/parameter-file.md`` (``python -m tuner.model.schema``), so
the documentation cannot drift from the code.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .. import limits
from ..errors import ParameterError

__all__ = ["Field", "Section", "validate_section", "SECTIONS", "render_markdown"]

_MISSING = object()


@dataclass(frozen=True)
class Field:
    """One key of a section.

    kind is one of ``"number"``, ``"int"``, ``"str"``, ``"pair"`` (two numbers
    ``[low, high]`` with low < high), ``"choice"``, ``"list"`` or ``"section"``.
    """

    key: str
    kind: str
    unit: str = ""
    doc: str = ""
    required: bool = False
    default: Any = _MISSING
    low: float | None = None          # bound for numbers (and both ends of a pair)
    high: float | None = None
    low_open: bool = False            # True: value must be > low (else >= low)
    high_open: bool = False
    choices: Sequence[Any] = ()
    min_items: int = 0
    max_items: int | None = None

    def rule_text(self) -> str:
        parts = []
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "list":
            return f"{self.min_items} to {self.max_items} items" if self.max_items else \
                (f"at least {self.min_items} item(s)" if self.min_items else "")
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return " and ".join(parts)


@dataclass(frozen=True)
class Section:
    """A mapping of the parameter file with a fixed set of keys."""

    name: str
    doc: str
    fields: tuple[Field, ...] = field(default_factory=tuple)

    def field(self, key: str) -> Field:
        for f in self.fields:
            if f.key == key:
                return f
        raise KeyError(key)

    def default(self, key: str) -> Any:
        """The default of ``key``, as declared here (the one declaration the dataclasses take theirs from)."""
        return self.field(key).default


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_number(source: str, path: str, f: Field, v: Any) -> float:
    if not _is_number(v):
        raise ParameterError(source, path, "must be a number" + (f" in {f.unit}" if f.unit else ""), v)
    x = float(v)
    if not math.isfinite(x):
        raise ParameterError(source, path, "must be finite", v)
    if f.low is not None and (x <= f.low if f.low_open else x < f.low):
        raise ParameterError(source, path, f"must be {'>' if f.low_open else '>='} {f.low:g}", v)
    if f.high is not None and (x >= f.high if f.high_open else x > f.high):
        raise ParameterError(source, path, f"must be {'<' if f.high_open else '<='} {f.high:g}", v)
    return x


def validate_value(source: str, path: str, f: Field, v: Any) -> Any:
    """Check one value against its declaration and return it normalised."""
    if f.kind == "number":
        return _check_number(source, path, f, v)
    if f.kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            raise ParameterError(source, path, "must be an integer", v)
        _check_number(source, path, f, v)
        return int(v)
    if f.kind == "str":
        if not isinstance(v, str) or not v.strip():
            raise ParameterError(source, path, "must be a non-empty string", v)
        return v.strip()
    if f.kind == "choice":
        if v not in f.choices:
            raise ParameterError(source, path, "must be " + f.rule_text(), v)
        return v
    if f.kind == "pair":
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ParameterError(source, path, f"must be a list [low, high] in {f.unit}", v)
        lo = _check_number(source, f"{path}[0]", f, v[0])
        hi = _check_number(source, f"{path}[1]", f, v[1])
        if not lo < hi:
            raise ParameterError(source, path, "must have low < high", v)
        return (lo, hi)
    if f.kind == "list":
        if not isinstance(v, list):
            raise ParameterError(source, path, "must be a list", v)
        if len(v) < f.min_items:
            raise ParameterError(source, path, f"must have at least {f.min_items} item(s)", len(v))
        if f.max_items is not None and len(v) > f.max_items:
            raise ParameterError(source, path, f"must have at most {f.max_items} items", len(v))
        return v
    if f.kind == "section":
        if not isinstance(v, dict):
            raise ParameterError(source, path, "must be a mapping", v)
        return v
    raise AssertionError(f"unknown field kind {f.kind}")  # programming error, not user input


def validate_section(source: str, path: str, section: Section, data: Any,
                     extra_check: Callable[[dict], None] | None = None) -> dict:
    """Validate ``data`` against ``section``; return a dict with defaults filled in.

    Unknown keys, missing required keys and values that break their rule raise
    :class:`ParameterError`.
    """
    where = path or "top level"
    if not isinstance(data, Mapping):
        raise ParameterError(source, where, "must be a mapping", data if not isinstance(data, str) else data[:40])
    known = {f.key for f in section.fields}
    for k in data:
        if k not in known:
            raise ParameterError(source, f"{path}.{k}" if path else str(k),
                                 f"is not a known key of {section.name} (known: {', '.join(sorted(known))})",
                                 show_value=False)
    out: dict[str, Any] = {}
    for f in section.fields:
        p = f"{path}.{f.key}" if path else f.key
        if f.key in data and data[f.key] is not None:
            out[f.key] = validate_value(source, p, f, data[f.key])
        elif f.required:
            raise ParameterError(source, p, "is required" + (f" ({f.unit})" if f.unit else ""), show_value=False)
        else:
            out[f.key] = None if f.default is _MISSING else f.default
    if extra_check is not None:
        extra_check(out)
    return out


def N(key, unit, doc, **kw) -> Field:  # noqa: N802 - short constructor for the tables below
    return Field(key, "number", unit, doc, **kw)


RIG = Section("the rig (top level)", "The whole parameter file.", (
    Field("name", "str", "", "Rig name, used in reports and exports.", required=True),
    N("gravity_m_s2", "m/s²", "Gravitational acceleration (0.1 … 100: the Moon's to beyond Jupiter's).", default=9.81,
      low=0.1, high=100),
    Field("balls", "list", "", "The balls, in order; this order is the gain order kp1, kd1, kp2, kd2, …",
          required=True, min_items=1, max_items=limits.MAX_BALLS),
    Field("magnet", "section", "", "The rotating permanent magnet.", required=True),
    Field("servo", "section", "", "The servo that turns the magnet; absent means an ideal actuator (θ = θ_ref)."),
    Field("sensor", "section", "", "The displacement sensors (one per ball)."),
    Field("controller", "section", "", "The discrete-time PD controller."),
    Field("uncertainty", "section", "", "Relative uncertainty of the physical parameters."),
    Field("magnetic_circuit", "section", "",
          "Derive every ball's force constant and gap compensation from geometry (paper eqs. 1–12)."),
    Field("tuning", "section", "", "Defaults for the gain search and the region maps."),
    Field("rig_units", "section", "", "What the hardware reads and writes; the export converts the gains."),
))

RIG_UNITS = Section("rig_units", "Units of the real-time hardware's signals (used by `tuner export`).", (
    N("sensor_V_per_m", "V/m", "Sensor output per metre of gap.", required=True, low=0, low_open=True),
    Field("angle_command", "choice", "", "Unit of the angle command the servo drive takes.", default="rad",
          choices=("rad", "deg", "counts")),
    N("counts_per_rad", "counts/rad", "Encoder counts per radian (required for `counts`).", low=0, low_open=True),
))

BALL = Section("a ball", "One entry of `balls`.", (
    Field("name", "str", "", "Ball name; unique.", required=True),
    N("mass_kg", "kg", "Ball mass m_j (1 mg … 1 t).", required=True, low=1e-6, high=1e3),
    N("force_constant_N_m2", "N·m²", "Force constant k_j of the lift law F_j = k_j sin²θ / (Δd_j + d_j)². "
      "Required unless `magnetic_circuit` is given.", low=0, low_open=True),
    N("gap_compensation_m", "m", "Gap compensation Δd_j. Required unless `magnetic_circuit` is given.", low=0),
    N("gap_m", "m", "Stated air gap d_j at the operating point (optional; needed for `--at stated`; within the "
      "sensor's range when the file has a sensor).", low=0, low_open=True, high=1.0),
    N("damping_N_s_per_m", "N·s/m", "Air damping c_j (at most 1e3).", default=0.0, low=0, high=1e3),
    N("stop_gap_m", "m", "Gap at which the ball rests on its mechanical stop with the magnet off (optional): where "
      "`simulate --lift-off` and `validate --lift-off` start it.", low=0, low_open=True, high=1.0),
))

MAGNET = Section("magnet", "The rotating magnet.", (
    N("theta0_deg", "deg", "Operating angle θ0; must lie in (0°, 90°).", required=True,
      low=0, high=90, low_open=True, high_open=True),
    Field("angle_range_deg", "pair", "deg", "Allowed magnet angle range [low, high].", default=(0.0, 90.0),
          low=-360, high=360),
    N("offset_deg", "deg", "The magnet's angle offset δ against the servo: the lift law sees the magnet at θ + δ "
      "when the servo is at θ (tuner calibrate fits it; θ0 + δ must lie in (0°, 90°)).", default=0.0,
      low=-10, high=10),
))

SERVO = Section("servo", "Servo loop J θ̈ = kp3 e + kd3 ė with e = θ_ref − θ (or ė → −θ̇).", (
    N("inertia_kg_m2", "kg·m²", "Moment of inertia J at the magnet shaft (1e-9 … 10).", required=True, low=1e-9,
      high=10),
    N("kp3_N_m_per_rad", "N·m/rad", "Proportional gain of the angle loop (PD3; at most 1e6).", required=True, low=0,
      low_open=True, high=1e6),
    N("kd3_N_m_s_per_rad", "N·m·s/rad", "Derivative gain of the angle loop (PD3; at most 1e4).", required=True, low=0,
      high=1e4),
    Field("derivative_on", "choice", "", "`error`: kd3 acts on ė = θ̇_ref − θ̇; `measurement`: on −θ̇ only.",
          default="error", choices=("error", "measurement")),
    N("max_speed_rpm", "r/min", "Maximum magnet speed.", low=0, low_open=True),
    N("max_torque_N_m", "N·m", "Maximum servo torque (optional).", low=0, low_open=True),
    Field("angle_limits_deg", "pair", "deg", "Mechanical angle limits [low, high]; default: the magnet's range.",
          low=-360, high=360),
))

SENSOR = Section("sensor", "Displacement sensor measuring each ball's air gap.", (
    Field("range_m", "pair", "m", "Measurable gap range [low, high].", required=True, low=0),
    N("resolution_m", "m", "Resolution (quantisation step; at least 1e-12 m: finer is not a sensor, and a subnormal "
      "step overflows the quantised reading).", required=True, low=1e-12),
))

CONTROLLER = Section("controller", "The digital controller Δθ = −Σ (kp_j z_j + kd_j ż_j) (− Q: the pid structure's "
                     "integrator).", (
    N("sample_time_s", "s", "Sample time T (1 µs … 0.1 s: a levitation loop samples in milliseconds; below a "
      "microsecond the sampled model's matrices are no longer computable).", required=True, low=1e-6, high=0.1),
    N("derivative_filter_s", "s", "Time constant τ of the first-order derivative filter s/(τs + 1): 0 (no filter) "
      "or 1 ns … 1 s (a levitation loop's derivative filter is a few samples long).", required=True, low=0, high=1),
    Field("computation_delay_samples", "int", "samples", "Computation delay: 0 or 1 sample.", default=1,
          low=0, high=1),
    N("reference_filter_s", "s", "Time constant τ_r of the reference prefilter 1/(τ_r s + 1) (backward Euler), "
      "outside the loop: it smooths a reference step so that the P term does not kick the servo; 0: none.",
      default=0.0, low=0, high=10),
    Field("structure", "choice", "", "The control law: pd (the paper's) or pid (pd plus one integrator Q on "
          "Σ_j ki_j (z_j − r_j), subtracted from the command, with anti-windup; one angle can null one combination "
          "of the gap errors at DC). tune --structure overrides it.", default="pd", choices=("pd", "pid")),
    Field("integral_gains_rad_per_m_s", "list", "rad/(m*s)", "The pid structure's integral gains ki_j, one per "
          "ball in ball order (absent: tune --objective survive chooses them; every other command needs them).",
          default=None, min_items=1),
))

UNCERTAINTY = Section("uncertainty", "Relative half-widths: each value lies in nominal·[1 − r, 1 + r].", (
    N("mass_rel", "1", "Ball masses.", default=0.0, low=0, high=1, high_open=True),
    N("force_constant_rel", "1", "Force constants k_j.", default=0.0, low=0, high=1, high_open=True),
    N("gap_compensation_rel", "1", "Gap compensations Δd_j.", default=0.0, low=0, high=1, high_open=True),
    N("theta0_rel", "1", "Operating angle θ0.", default=0.0, low=0, high=1, high_open=True),
    N("equilibrium_gap_rel", "1", "Each ball's equilibrium gap at the commanded θ0, varied instead of Δd_j "
      "(gap_compensation_rel must then be 0; Δd_j follows from k_j, m_j, θ0 and the gap): the box of a calibrated "
      "rig (tuner calibrate), whose fit knows the rest gap far better than k_j and Δd_j apart.",
      default=0.0, low=0, high=1, high_open=True),
))

MAGNETIC_CIRCUIT = Section("magnetic_circuit", "Geometry of the flux path (paper eqs. 1–12).", (
    N("magnet_radius_m", "m", "Disk magnet radius r.", required=True, low=0, low_open=True),
    N("magnet_axial_thickness_m", "m", "Axial thickness α_r of the radially magnetised disk.", required=True,
      low=0, low_open=True),
    N("arc_angle_deg", "deg", "Arc angle φ of the magnet–yoke gap.", required=True, low=0, high=360,
      low_open=True),
    N("yoke_gap_m", "m", "Radial gap l_g between magnet and yoke.", required=True, low=0, low_open=True),
    N("yoke_thickness_m", "m", "Yoke thickness a_p.", required=True, low=0, low_open=True),
    N("leg_width_m", "m", "Yoke leg width b.", required=True, low=0, low_open=True),
    N("peak_mmf_A", "A", "Peak magnetomotive force U_m of the equivalent magnet.", required=True,
      low=0, low_open=True),
    N("leakage_length_m", "m", "Radial leakage length l_c of eq. (6); default l_g as in the paper.",
      low=0, low_open=True),
    Field("arc_permeance", "choice", "", "`logarithmic`: Λ_g = μ0 α_r φ / ln((r + l_g)/r) (concentric "
          "cylinders); `printed`: eq. (5) as printed, without the logarithm.", default="logarithmic",
          choices=("logarithmic", "printed")),
))

TUNING = Section("tuning", "Defaults of `tuner tune` (each overridable on the command line) and the gain box.", (
    N("kp_bound_rad_per_m", "rad/m", "Gain box |kp_j| ≤ bound (default 50·max a_j / min b_j).", default=None,
      low=0, low_open=True),
    N("kd_bound_rad_s_per_m", "rad·s/m", "Gain box |kd_j| ≤ bound (default 50·sqrt(max a_j) / min b_j).",
      default=None, low=0, low_open=True),
    Field("objective", "choice", "", "decay: max α s.t. ζ ≥ ζ_min; damping: max ζ s.t. α ≥ α_min; robust: decay "
          "on every vertex of the uncertainty box; center: Chebyshev centre of the kp slice; margin: max disk margin "
          "s.t. ζ ≥ ζ_min and α ≥ α_min; radius: max the box ρ on m, k, θ0 whose vertices meet the spec; survive: "
          "max the worst survivable magnitude of the `disturbances` kinds (gains and derivative filter, "
          "docs/survival.md).",
          default="decay", choices=("decay", "damping", "robust", "center", "margin", "radius", "survive")),
    Field("model", "choice", "", "Model tuned on and checked (default: discrete, the sampled loop, with a "
          "controller section; else servo when the file has one, else ideal).",
          default=None, choices=("ideal", "servo", "full", "discrete")),
    Field("at", "choice", "", "Operating point.", default="equilibrium", choices=("equilibrium", "stated")),
    N("min_damping", "1", "ζ_min: every closed-loop pole has damping ratio ≥ ζ_min.", default=0.5, low=0, high=1,
      high_open=True),
    N("min_decay_1_s", "1/s", "α_min: every closed-loop pole has Re λ ≤ −α_min.", default=0.0, low=0),
    N("max_natural_frequency_rad_s", "rad/s", "ω_max: every closed-loop pole has |λ| ≤ ω_max (optional; omit it "
      "for no bound).", default=None, low=0, low_open=True, high=limits.MAX_SPEC_BOUND),
    N("max_static_sensitivity", "m/m", "Bound on every ball's steady-state displacement per metre of sensor "
      "offset (or reference step) on any ball (optional; omit it for no bound).", default=None, low=0, low_open=True,
      high=limits.MAX_SPEC_BOUND),
    Field("starts", "int", "", "Multi-start count of the NLP.", default=24, low=1, high=10000),
    N("time_limit_s", "s", "Wall-time limit of one tuning run.", default=120.0, low=0, low_open=True),
    Field("disturbances", "list", "", "The disturbances a design must survive, each with both signs, in the "
          "nonlinear simulation: the acceptance check of `tune` and `export` (entries: `tuning.disturbances[]`). "
          "Absent: the check is rest plus a one-resolution reference step on each ball (5 % rest band).",
          default=None, min_items=1),
    N("max_rest_jitter_m", "m", "Bound on every ball's rest jitter (peak-to-peak at rest under quantisation, last "
      "10 % of a 1 s run); checked with `disturbances`, and the rest band of the survival envelope: a disturbed "
      "run has come back to rest when every ball's peak-to-peak is within it (docs/survival.md; optional; absent: "
      "no bound, and the band is 3 × the design's own rest jitter).", default=None,
      low=0, low_open=True),
    Field("robust_rigs", "int", "", "The survive objective's robust mode when > 0 (docs/robust.md): the score is "
          "the worst over a training set of plants, grown from the nominal by the plants that an adversary finds "
          "failing `disturbances` among the uncertainty box's vertices and this many seeded draws; 0: the nominal "
          "rig only.", default=0, low=0, high=limits.MAX_PLANTS),
    Field("certificate_rigs", "int", "", "Fresh draws from the box on which the robust mode certifies its winner "
          "(299 that all pass: P(fail) ≤ 1 % with confidence 95 %).", default=299, low=1, high=limits.MAX_PLANTS),
))

DISTURBANCE = Section("tuning.disturbances[]", "One disturbance of the acceptance check: applied at 0.1 s of a 1 s "
                      "nominal-rig simulation with each sign; survived means levitated, not tripped and back at rest "
                      "(every ball's peak-to-peak over the last 10 % within max(5 % of the smallest gap or 10 "
                      "resolutions, 3 × the design's rest jitter), as `tuner survive`. Give exactly the magnitude "
                      "key of the kind's unit.", (
    Field("kind", "choice", "", "sensor: sensor offset; reference: reference step; force: force step; impulse: "
          "momentum change.", required=True, choices=("sensor", "reference", "force", "impulse")),
    Field("ball", "str", "", "A ball name, or `each` (every ball in turn).", required=True),
    N("magnitude_m", "m", "Magnitude of a sensor offset or reference step.", low=0, low_open=True),
    N("magnitude_n", "N", "Magnitude of a force step.", low=0, low_open=True),
    N("magnitude_n_s", "N·s", "Magnitude of an impulse.", low=0, low_open=True),
))

SECTIONS: dict[str, Section] = {
    "": RIG, "balls[]": BALL, "magnet": MAGNET, "servo": SERVO, "sensor": SENSOR,
    "controller": CONTROLLER, "uncertainty": UNCERTAINTY, "magnetic_circuit": MAGNETIC_CIRCUIT,
    "tuning": TUNING, "tuning.disturbances[]": DISTURBANCE, "rig_units": RIG_UNITS,
}


def render_markdown() -> str:
    """The key reference of the parameter file, generated from the declarations."""
    lines = []
    for path, sec in SECTIONS.items():
        title = path or "top level"
        lines += [f"### `{title}`", "", sec.doc, "", "| key | unit | required | default | rule | meaning |",
                  "|---|---|---|---|---|---|"]
        for f in sec.fields:
            default = "" if f.default is _MISSING or f.default is None else repr(f.default)
            lines.append(f"| `{f.key}` | {f.unit} | {'yes' if f.required else 'no'} | {default} | "
                         f"{f.rule_text()} | {f.doc} |")
        lines.append("")
    return "\n".join(lines)


DOC_HEADER = """# Parameter file reference

Generated from `tuner/model/schema.py` by `python -m tuner.model.schema > docs/parameter-file.md`; a test checks
that this file is current.

A parameter file is YAML, read with a safe loader only (no object construction). Unknown keys are
errors. Every key carries its unit in its name (`_kg`, `_m`, `_deg`, `_s`, …); inside the package
every quantity is SI with angles in radians. Floats may be written `2e5` or `2.0e-3`.

The balls are listed in order; that order is the gain order `kp1, kd1, kp2, kd2, …` everywhere.
Either every ball gives `force_constant_N_m2` and `gap_compensation_m`, or the file has a
`magnetic_circuit` section and neither (they are then derived from the geometry, paper eqs. 1–12,
the same for every ball, with the leakage σ2 evaluated at the stated gaps, so each ball needs
`gap_m`).

Besides each key's own rule: ball names are unique; θ0 lies inside `magnet.angle_range_deg`; at the
equilibrium of θ0 every ball has a positive air gap, d_j = sin θ0 · sqrt(k_j/(m_j g)) − Δd_j > 0.

Operating points: with one input the equilibria form a one-parameter family (one set of gaps per
θ0). `--at equilibrium` (default) linearises at the true equilibrium of θ0; `--at stated` at the
file's `gap_m` values, as the paper does, where lift and weight differ slightly.

"""


def docs_text() -> str:
    """The whole of ``docs/parameter-file.md``."""
    return DOC_HEADER + render_markdown() + "\n" + limits.render_markdown()


if __name__ == "__main__":  # pragma: no cover
    print(docs_text(), end="")
