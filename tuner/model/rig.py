"""The rig: a frozen, validated description read from a parameter file.

A parameter file is YAML (loaded with ``yaml.safe_load`` only). Every key names
its unit; inside the package every quantity is SI with angles in radians. See
``docs/parameter-file.md`` for the full key reference.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .. import limits
from ..errors import ParameterError
from . import schema
from .magnetics import MagneticCircuit, circuit_constants, equilibrium_gap

__all__ = [
    "Ball", "Magnet", "Servo", "Sensor", "ControllerSpec", "Uncertainty", "MagneticCircuit",
    "TuningDefaults", "Disturbance", "RigUnits", "Rig", "load_rig", "rig_from_mapping", "read_yaml", "safe_load",
    "YAMLRefused",
]

RPM = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class Ball:
    """One levitated ball (SI units).

    The lift is ``F = force_constant_N_m2 * sin(θ)**2 / (gap_compensation_m + gap)**2``.
    """

    name: str
    mass_kg: float
    force_constant_N_m2: float
    gap_compensation_m: float
    gap_m: float | None = None
    damping_N_s_per_m: float = 0.0
    stop_gap_m: float | None = None       # where it rests on its mechanical stop (the lift-off start)


@dataclass(frozen=True)
class Magnet:
    """Operating angle θ0 (the servo's), allowed angle range, and the magnet's angle offset δ against the servo,
    in radians: the lift law sees the magnet at θ + δ when the servo is at θ (0 unless a calibration measured it)."""

    theta0_rad: float
    angle_range_rad: tuple[float, float] = (0.0, math.pi / 2)
    offset_rad: float = 0.0

    @property
    def lift_angle_rad(self) -> float:
        """The magnet's angle θ0 + δ at the operating point: the angle of the lift law."""
        return self.theta0_rad + self.offset_rad


@dataclass(frozen=True)
class Servo:
    """Angle loop ``J θ̈ = kp3 (θ_ref − θ) + kd3 (θ̇_ref − θ̇)`` (or ``− kd3 θ̇``)."""

    inertia_kg_m2: float
    kp3_N_m_per_rad: float
    kd3_N_m_s_per_rad: float
    derivative_on: str = "error"
    max_speed_rad_s: float | None = None
    max_torque_N_m: float | None = None
    angle_limits_rad: tuple[float, float] | None = None


@dataclass(frozen=True)
class Sensor:
    """Gap sensor: measurable gap range [m] and resolution [m]."""

    range_m: tuple[float, float]
    resolution_m: float


@dataclass(frozen=True)
class ControllerSpec:
    """Digital controller: sample time [s], derivative filter time constant [s], delay [samples],
    reference prefilter time constant [s] (0: none), structure (``pd``, or ``pid``: one integrator on
    Σ_j ki_j (z_j − r_j), :mod:`tuner.rigside.controller`) and the ``pid`` structure's integral gains
    ki_j [rad/(m·s)] (None: not given; the PD law runs until a design sets them)."""

    sample_time_s: float
    derivative_filter_s: float
    computation_delay_samples: int = 1
    reference_filter_s: float = 0.0
    structure: str = "pd"
    integral_gains_rad_per_m_s: tuple[float, ...] | None = None

    @property
    def integral(self) -> tuple[float, ...] | None:
        """The integral gains the loop runs: the ``pid`` structure's when given, else None (the PD law)."""
        return self.integral_gains_rad_per_m_s if self.structure == "pid" else None


@dataclass(frozen=True)
class Uncertainty:
    """Relative half-widths of the uncertainty box (0 means exactly known)."""

    mass_rel: float = 0.0
    force_constant_rel: float = 0.0
    gap_compensation_rel: float = 0.0
    theta0_rel: float = 0.0
    #: relative half-width of each ball's equilibrium gap at the commanded θ0, varied **instead of** Δd_j
    #: (then ``gap_compensation_rel`` is 0 and Δd_j = sin(θ0 + δ)·sqrt(k_j/(m_j g)) − s_j follows from the
    #: drawn k_j, m_j, θ0 offset δ and gap s_j): the box of a calibrated rig, whose fit knows the rest gap far
    #: better than k_j and Δd_j apart (``tuner calibrate``)
    equilibrium_gap_rel: float = 0.0


_TUNING = schema.TUNING.default


@dataclass(frozen=True)
class TuningDefaults:
    """The ``tuning`` section: gain box (None: derived from the rig) and tuner defaults. Every default is the
    schema's (:data:`tuner.model.schema.TUNING`, declared once; ``disturbances``: none given is the empty tuple)."""

    kp_bound_rad_per_m: float | None = _TUNING("kp_bound_rad_per_m")
    kd_bound_rad_s_per_m: float | None = _TUNING("kd_bound_rad_s_per_m")
    objective: str = _TUNING("objective")
    model: str | None = _TUNING("model")
    at: str = _TUNING("at")
    min_damping: float = _TUNING("min_damping")
    min_decay_1_s: float = _TUNING("min_decay_1_s")
    max_natural_frequency_rad_s: float | None = _TUNING("max_natural_frequency_rad_s")
    max_static_sensitivity: float | None = _TUNING("max_static_sensitivity")
    starts: int = _TUNING("starts")
    time_limit_s: float = _TUNING("time_limit_s")
    #: the acceptance check's disturbances (empty: the one-step check); see :class:`Disturbance`
    disturbances: tuple = ()
    max_rest_jitter_m: float | None = _TUNING("max_rest_jitter_m")
    #: the survive objective's robust mode (tuner.tuning.robust): pool draws; 0 = the nominal rig only
    robust_rigs: int = _TUNING("robust_rigs")
    certificate_rigs: int = _TUNING("certificate_rigs")


@dataclass(frozen=True)
class Disturbance:
    """One entry of ``tuning.disturbances``: kind, ball name (or ``"each"``), magnitude [m, N or N·s]."""

    kind: str
    ball: str
    magnitude: float


_MAGNITUDE_KEY = {"sensor": "magnitude_m", "reference": "magnitude_m", "force": "magnitude_n",
                  "impulse": "magnitude_n_s"}


def _disturbances(source: str, items, ball_names) -> tuple:
    out = []
    for i, item in enumerate(items or ()):
        path = f"tuning.disturbances[{i}]"
        d = schema.validate_section(source, path, schema.DISTURBANCE, item)
        if d["ball"] != "each" and d["ball"] not in ball_names:
            raise ParameterError(source, f"{path}.ball", f"must be a ball name ({', '.join(ball_names)}) or each",
                                 d["ball"])
        key = _MAGNITUDE_KEY[d["kind"]]
        given = [k for k in set(_MAGNITUDE_KEY.values()) if d[k] is not None]
        if given != [key]:
            raise ParameterError(source, f"{path}.{key}", f"is required for kind {d['kind']} (and the only magnitude "
                                 "key)", sorted(given) or None)
        out.append(Disturbance(d["kind"], d["ball"], float(d[key])))
    return tuple(out)


@dataclass(frozen=True)
class RigUnits:
    """Hardware signal units: sensor volts per metre, angle command unit (and counts per radian)."""

    sensor_V_per_m: float
    angle_command: str = "rad"
    counts_per_rad: float | None = None


@dataclass(frozen=True)
class Rig:
    """A validated rig description. Build it with :func:`load_rig` or :func:`rig_from_mapping`."""

    name: str
    balls: tuple[Ball, ...]
    magnet: Magnet
    gravity_m_s2: float = 9.81
    servo: Servo | None = None
    sensor: Sensor | None = None
    controller: ControllerSpec | None = None
    uncertainty: Uncertainty = Uncertainty()
    magnetic_circuit: MagneticCircuit | None = None
    tuning: TuningDefaults = TuningDefaults()
    rig_units: RigUnits | None = None
    source: str = "api"
    sha256: str | None = None           # of the file's bytes
    values_sha256: str | None = None    # of its parsed values (canonical JSON): the same for another layout or comment

    @property
    def n_balls(self) -> int:
        return len(self.balls)

    @property
    def ball_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.balls)

    @property
    def gain_names(self) -> tuple[str, ...]:
        """``("kp1", "kd1", "kp2", "kd2", …)`` in file order."""
        return tuple(f"{k}{j + 1}" for j in range(self.n_balls) for k in ("kp", "kd"))

    def need_controller(self, why: str = "the sample time and the derivative filter") -> ControllerSpec:
        """The controller section, for code that cannot run without it: :class:`ParameterError` naming it if absent."""
        if self.controller is None:
            raise ParameterError(self.source, "controller", f"is required here ({why})", show_value=False)
        return self.controller

    def need_sensor(self, why: str = "its range and quantisation") -> Sensor:
        """The sensor section (:meth:`need_controller`'s rule)."""
        if self.sensor is None:
            raise ParameterError(self.source, "sensor", f"is required here ({why})", show_value=False)
        return self.sensor

    def need_servo(self, why: str = "the actuator's speed and angle limits") -> Servo:
        """The servo section (:meth:`need_controller`'s rule)."""
        if self.servo is None:
            raise ParameterError(self.source, "servo", f"is required here ({why})", show_value=False)
        return self.servo

    def replace(self, **changes: Any) -> Rig:
        """A copy with fields replaced (the copy is not re-validated against a file)."""
        return dataclasses.replace(self, **changes)

    def with_derivative_filter(self, tau_s: float | None) -> Rig:
        """A copy whose controller runs the derivative filter τ = ``tau_s`` [s] (None: this rig).

        τ is a design variable of ``tune --objective survive``; every stage that runs a design with its
        own τ (simulation, export, verify, the results) builds its rig here.
        """
        if tau_s is None or self.controller is None or float(tau_s) == self.controller.derivative_filter_s:
            return self
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller,
                                                                        derivative_filter_s=float(tau_s)))

    def with_integral_gains(self, ki: Any) -> Rig:
        """A copy whose controller runs the ``pid`` structure with the integral gains ``ki`` [rad/(m·s)], one per
        ball (None: this rig). The integral gains are design variables, as τ is (:meth:`with_derivative_filter`)."""
        if ki is None or self.controller is None:
            return self
        k = tuple(float(x) for x in ki)
        if self.controller.structure == "pid" and k == self.controller.integral_gains_rad_per_m_s:
            return self
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller, structure="pid",
                                                                        integral_gains_rad_per_m_s=k))

    def with_structure(self, structure: str | None) -> Rig:
        """A copy whose controller has the structure ``structure`` (``pd``/``pid``; None: this rig); ``pd`` drops the
        integral gains."""
        if structure is None or self.controller is None or structure == self.controller.structure:
            return self
        ki = self.controller.integral_gains_rad_per_m_s if structure == "pid" else None
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller, structure=structure,
                                                                        integral_gains_rad_per_m_s=ki))

    def with_uncertainty(self, scale: float = 1.0, **rel: float) -> Rig:
        """A copy whose uncertainty box is this one's scaled by ``scale``, then with the relative half-widths
        named in ``rel`` (``mass_rel``, ``force_constant_rel``, ``gap_compensation_rel``, ``theta0_rel``,
        ``equilibrium_gap_rel``) set."""
        u = self.uncertainty
        new = {f.name: getattr(u, f.name) * float(scale) for f in dataclasses.fields(u)}
        unknown = set(rel) - set(new)
        if unknown:
            raise TypeError(f"unknown uncertainty field(s): {', '.join(sorted(unknown))}")
        new.update({key: float(v) for key, v in rel.items()})
        return dataclasses.replace(self, uncertainty=Uncertainty(**new))

    def with_reference_filter(self, tau_r_s: float | None) -> Rig:
        """A copy whose controller runs the reference prefilter τ_r = ``tau_r_s`` [s] (None: this rig).

        The prefilter is part of a design (:class:`tuner.model.design.Design`, a ``tuner-gains/2`` file),
        as the derivative filter is (:meth:`with_derivative_filter`).
        """
        if tau_r_s is None or self.controller is None or float(tau_r_s) == self.controller.reference_filter_s:
            return self
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller,
                                                                        reference_filter_s=float(tau_r_s)))

    def perturbed(self, mass=1.0, force_constant=1.0, gap_compensation=1.0, theta0=1.0) -> Rig:
        """A copy with every ball's mass, k_j, Δd_j and θ0 multiplied by the given factors.

        Each factor may be a scalar or a sequence with one entry per ball (θ0: scalar only).
        """
        def per_ball(f, j):
            return f[j] if hasattr(f, "__len__") else f
        balls = tuple(dataclasses.replace(
            b, mass_kg=b.mass_kg * per_ball(mass, j),
            force_constant_N_m2=b.force_constant_N_m2 * per_ball(force_constant, j),
            gap_compensation_m=b.gap_compensation_m * per_ball(gap_compensation, j))
            for j, b in enumerate(self.balls))
        return dataclasses.replace(self, balls=balls,
                                   magnet=dataclasses.replace(self.magnet, theta0_rad=self.magnet.theta0_rad * theta0))


class YAMLRefused(yaml.YAMLError):
    """A YAML document refused before it is used: beyond a limit of :mod:`tuner.limits`, or a duplicate key.

    ``rule`` is the one-line reason; ``key`` what it is about (a key name or ``line N``).
    """

    def __init__(self, key: str, rule: str, mark=None):
        self.key, self.rule, self.problem_mark = key, rule, mark
        super().__init__(f"{key} {rule}")


def _line(node) -> int:
    return node.start_mark.line + 1


#: the shortest derivative filter τ [s] other than 0 (no filter): 1/τ stays a representable pole
MIN_FILTER_S = 1e-9


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2's decimal numbers: ``2e5`` and ``1.0E+3`` are floats, as engineers write them, and
    YAML 1.1's base-60, hex, octal and underscored forms are not numbers (:data:`_INT`, :data:`_FLOAT`).

    It also refuses, while composing and before any value is built: nesting deeper than
    ``MAX_YAML_DEPTH``, more than ``MAX_YAML_ALIASES`` aliases, an alias inside its own anchor, a
    document of more than ``MAX_YAML_NODES`` values once every alias is expanded, integer literals
    of more than ``MAX_INT_DIGITS`` digits and duplicate keys (:class:`YAMLRefused`).
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0
        self._nodes = 0

    def compose_node(self, parent, index):
        mark = self.peek_event().start_mark
        self._nodes += 1
        if self._nodes > limits.MAX_YAML_NODES:       # before the rest is scanned: a long flat list ends here
            raise YAMLRefused(f"line {mark.line + 1}", f"brings the file past {limits.MAX_YAML_NODES} values (at "
                              f"most {limits.MAX_YAML_NODES} per file)", mark)
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > limits.MAX_YAML_ALIASES:
                raise YAMLRefused(f"line {mark.line + 1}", f"has too many aliases (at most "
                                  f"{limits.MAX_YAML_ALIASES} per file)", mark)
        self._depth += 1
        try:
            if self._depth > limits.MAX_YAML_DEPTH:
                raise YAMLRefused(f"line {mark.line + 1}", f"nests too deeply (at most {limits.MAX_YAML_DEPTH} "
                                  "levels of mappings and lists)", mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self):
        node = super().get_single_node()
        if node is not None:
            _check_expansion(node)
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge" or not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    continue            # an unhashable key: SafeConstructor refuses it below
                if first is not None:
                    raise YAMLRefused(str(key)[:60], f"is given twice in one mapping (lines {first} and "
                                      f"{_line(key_node)}); give each key once", key_node.start_mark)
                seen[key] = _line(key_node)
        return super().construct_mapping(node, deep)


def _children(node):
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [n for kv in node.value for n in kv]
    return ()


def _check_expansion(root) -> None:
    """Refuse an alias inside its own anchor and a document that expands to too many values (iterative)."""
    size: dict[int, int] = {}
    grey: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        k = id(node)
        if done:
            n = 1 + sum(size[id(c)] for c in _children(node))
            if n > limits.MAX_YAML_NODES:
                raise YAMLRefused(f"line {_line(node)}", f"expands to more than {limits.MAX_YAML_NODES} values "
                                  "through its aliases", node.start_mark)
            size[k] = n
            grey.discard(k)
            continue
        if k in size:
            continue
        if k in grey:
            raise YAMLRefused(f"line {_line(node)}", "uses an alias inside its own anchor (a recursive value)",
                              node.start_mark)
        grey.add(k)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node))


#: YAML 1.2's core schema, decimal only: an integer is digits with an optional sign, a float digits with a point
#: and/or an exponent (or .inf/.nan). YAML 1.1's other number forms (base 60 ``47:56`` = 2876, ``0x2F``, ``0o17``,
#: ``1_000``, a leading zero read as octal) are not numbers here: they stay text, which every numeric key refuses.
_INT = re.compile(r"^[-+]?[0-9]+$")
_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9]+[eE][-+]?[0-9]+
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)


def _construct_int(loader, node):
    text = str(node.value)
    if not _INT.match(text):            # an explicit !!int tag on another form (0x1, 1:30, 1_0)
        raise YAMLRefused(f"line {_line(node)}", f"has {text[:30]!r} tagged as an integer; write integers in "
                          "decimal digits", node.start_mark)
    digits = sum(ch.isdigit() for ch in text)
    if digits > limits.MAX_INT_DIGITS:
        raise YAMLRefused(f"line {_line(node)}", f"has an integer of {digits} digits (at most "
                          f"{limits.MAX_INT_DIGITS})", node.start_mark)
    return int(text, 10)          # decimal, a leading zero included (YAML 1.1 would read 010 as 8)


_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, list("-+0123456789"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)


def _construct_float(loader, node):
    text = str(node.value)
    if not (_FLOAT.match(text) or _INT.match(text)):     # an explicit !!float tag on another form (1:30, 1_0.5)
        raise YAMLRefused(f"line {_line(node)}", f"has {text[:30]!r} tagged as a number; write numbers in decimal "
                          "digits", node.start_mark)
    return yaml.SafeLoader.construct_yaml_float(loader, node)


_Loader.add_constructor("tag:yaml.org,2002:float", _construct_float)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` with YAML 1.2 floats and the limits of :mod:`tuner.limits` (no object construction).

    Raises a :class:`yaml.YAMLError` (:class:`YAMLRefused` for a refused limit or a duplicate key).
    """
    if len(text) > limits.MAX_FILE_BYTES:
        raise YAMLRefused("file", f"is too large (at most {limits.MAX_FILE_BYTES} bytes)")
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader derives from SafeLoader
    except RecursionError:
        raise YAMLRefused("file", f"nests too deeply (at most {limits.MAX_YAML_DEPTH} levels)") from None


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file safely; raise :class:`ParameterError` for a missing, malformed or refused file."""
    p = Path(path)
    if not p.exists():
        raise ParameterError(str(path), "file", "must exist", str(path), show_value=False)
    if not p.is_file():
        raise ParameterError(str(path), "file", "must be a regular file", show_value=False)
    try:
        if p.stat().st_size > limits.MAX_FILE_BYTES:
            raise ParameterError(str(path), "file", f"must be at most {limits.MAX_FILE_BYTES} bytes",
                                 p.stat().st_size)
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(str(path), "file", f"must be readable UTF-8 text ({exc.__class__.__name__})",
                             show_value=False) from None
    try:
        return safe_load(text)
    except YAMLRefused as exc:
        raise ParameterError(str(path), exc.key, exc.rule, show_value=False) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "file"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ParameterError(str(path), where, f"must be valid YAML ({problem})", show_value=False) from None


def load_rig(path: str | Path) -> Rig:
    """Load and validate a parameter file.

    Parameters
    ----------
    path : str or Path
        A YAML parameter file (docs/parameter-file.md: SI keys, the unit in each key's name).

    Returns
    -------
    Rig
        Frozen; angles in rad, lengths in m.

    Raises
    ------
    ParameterError
        With one line naming the file, the key, the rule and the value.
    """
    data = read_yaml(path)
    raw = Path(path).read_bytes()
    rig = rig_from_mapping(data, source=str(path))
    return dataclasses.replace(rig, sha256=hashlib.sha256(raw).hexdigest(), values_sha256=values_sha256(data))


def values_sha256(data) -> str:
    """SHA-256 of the canonical JSON of a parsed YAML mapping (sorted keys, no spaces; a non-JSON scalar, e.g. a
    date, as its text): two files with the same values in another layout, order or with other comments agree."""
    import json

    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str, allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _deg_pair(p):
    return None if p is None else (math.radians(p[0]), math.radians(p[1]))


def rig_from_mapping(data: Any, source: str = "api") -> Rig:
    """Validate a parsed parameter mapping and build a :class:`Rig`.

    The checks go beyond each key's own rule: ball names must be unique; a ball
    needs ``force_constant_N_m2`` and ``gap_compensation_m`` unless the file has
    a ``magnetic_circuit``; θ0 must lie inside the magnet's angle range; every
    ball must have a positive gap at the equilibrium of θ0.
    """
    if not isinstance(data, Mapping):
        kind = "empty" if data is None else type(data).__name__
        raise ParameterError(source, "top level", "must be a mapping of keys to values", kind)
    top = schema.validate_section(source, "", schema.RIG, data)
    sec = {}
    for key in ("magnet", "servo", "sensor", "controller", "uncertainty", "magnetic_circuit", "tuning", "rig_units"):
        if top[key] is not None:
            sec[key] = schema.validate_section(source, key, schema.SECTIONS[key], top[key])

    mc = None
    if "magnetic_circuit" in sec:
        m = sec["magnetic_circuit"]
        mc = MagneticCircuit(
            magnet_radius_m=m["magnet_radius_m"], magnet_axial_thickness_m=m["magnet_axial_thickness_m"],
            arc_angle_rad=math.radians(m["arc_angle_deg"]), yoke_gap_m=m["yoke_gap_m"],
            yoke_thickness_m=m["yoke_thickness_m"], leg_width_m=m["leg_width_m"], peak_mmf_A=m["peak_mmf_A"],
            leakage_length_m=m["leakage_length_m"] or m["yoke_gap_m"], arc_permeance=m["arc_permeance"])

    raw_balls = []
    names: set[str] = set()
    for j, item in enumerate(top["balls"]):
        b = schema.validate_section(source, f"balls[{j}]", schema.BALL, item)
        if b["name"] in names:
            raise ParameterError(source, f"balls[{j}].name", "must be unique", b["name"])
        _check_name(source, f"balls[{j}].name", b["name"], ball=True)
        names.add(b["name"])
        for key in ("force_constant_N_m2", "gap_compensation_m"):
            if mc is None and b[key] is None:
                raise ParameterError(source, f"balls[{j}].{key}", "is required when there is no magnetic_circuit",
                                     show_value=False)
            if mc is not None and b[key] is not None:
                raise ParameterError(source, f"balls[{j}].{key}",
                                     "must not be given with magnetic_circuit (it is derived from the geometry)",
                                     b[key])
        raw_balls.append(b)

    if mc is not None:
        for j, b in enumerate(raw_balls):
            if b["gap_m"] is None:
                raise ParameterError(source, f"balls[{j}].gap_m",
                                     "is required with magnetic_circuit (the leakage σ2 is evaluated at the stated "
                                     "gaps)",
                                     show_value=False)
        k, dd = circuit_constants(mc, [b["gap_m"] for b in raw_balls])
        for b in raw_balls:
            b["force_constant_N_m2"], b["gap_compensation_m"] = k, dd

    balls = tuple(Ball(name=b["name"], mass_kg=b["mass_kg"], force_constant_N_m2=b["force_constant_N_m2"],
                       gap_compensation_m=b["gap_compensation_m"], gap_m=b["gap_m"],
                       damping_N_s_per_m=b["damping_N_s_per_m"], stop_gap_m=b["stop_gap_m"]) for b in raw_balls)

    mg = sec["magnet"]
    magnet = Magnet(theta0_rad=math.radians(mg["theta0_deg"]), angle_range_rad=_deg_pair(mg["angle_range_deg"]),
                    offset_rad=math.radians(mg["offset_deg"]))
    lo, hi = magnet.angle_range_rad
    if not lo < magnet.theta0_rad < hi:
        raise ParameterError(source, "magnet.theta0_deg", f"must lie inside magnet.angle_range_deg "
                             f"({mg['angle_range_deg'][0]:g}, {mg['angle_range_deg'][1]:g})", mg["theta0_deg"])
    if not 0 < magnet.lift_angle_rad < math.pi / 2:
        raise ParameterError(source, "magnet.offset_deg", "must leave the magnet's angle θ0 + offset inside (0°, 90°), "
                             f"where the lift rises (θ0 = {mg['theta0_deg']:g}°)", mg["offset_deg"])

    servo = None
    if "servo" in sec:
        s = sec["servo"]
        servo = Servo(inertia_kg_m2=s["inertia_kg_m2"], kp3_N_m_per_rad=s["kp3_N_m_per_rad"],
                      kd3_N_m_s_per_rad=s["kd3_N_m_s_per_rad"], derivative_on=s["derivative_on"],
                      max_speed_rad_s=None if s["max_speed_rpm"] is None else s["max_speed_rpm"] * RPM,
                      max_torque_N_m=s["max_torque_N_m"],
                      angle_limits_rad=_deg_pair(s["angle_limits_deg"]) or magnet.angle_range_rad)
    sensor = None
    if "sensor" in sec:
        sensor = Sensor(range_m=sec["sensor"]["range_m"], resolution_m=sec["sensor"]["resolution_m"])
    controller = None
    if "controller" in sec:
        c = sec["controller"]
        controller = ControllerSpec(sample_time_s=c["sample_time_s"], derivative_filter_s=c["derivative_filter_s"],
                                    computation_delay_samples=c["computation_delay_samples"],
                                    reference_filter_s=c["reference_filter_s"], structure=c["structure"],
                                    integral_gains_rad_per_m_s=_integral_gains(
                                        source, c["integral_gains_rad_per_m_s"], len(balls), c["structure"]))
    unc = Uncertainty(**sec["uncertainty"]) if "uncertainty" in sec else Uncertainty()
    if "tuning" in sec:
        sec["tuning"]["disturbances"] = _disturbances(source, sec["tuning"]["disturbances"],
                                                      [b.name for b in balls])
    tuning = TuningDefaults(**sec["tuning"]) if "tuning" in sec else TuningDefaults()
    rig_units = None
    if "rig_units" in sec:
        ru = sec["rig_units"]
        if ru["angle_command"] == "counts" and ru["counts_per_rad"] is None:
            raise ParameterError(source, "rig_units.counts_per_rad", "is required when angle_command is counts",
                                 show_value=False)
        rig_units = RigUnits(**ru)

    _check_name(source, "name", top["name"])
    rig = Rig(name=top["name"], balls=balls, magnet=magnet, gravity_m_s2=top["gravity_m_s2"], servo=servo,
              sensor=sensor, controller=controller, uncertainty=unc, magnetic_circuit=mc, tuning=tuning,
              rig_units=rig_units, source=source)

    # Every ball must hang below its yoke with a positive gap at the equilibrium of θ0.
    gaps = [equilibrium_gap(b.force_constant_N_m2, b.gap_compensation_m, b.mass_kg, rig.gravity_m_s2,
                            magnet.lift_angle_rad) for b in balls]
    for j, d in enumerate(gaps):
        if not d > 0:
            raise ParameterError(source, f"balls[{j}]", "must have a positive air gap at the equilibrium of "
                                 f"theta0 (k sin²θ0/(m g) must exceed Δd²); its equilibrium gap would be {d:.6g} m",
                                 show_value=False)
    _check_operation(source, rig, gaps)
    _check_equilibrium_box(rig, gaps)
    return rig


def _check_operation(source: str, rig: Rig, gaps) -> None:
    """What the sections say together about a rig that can run: a derivative filter τ a model can hold, θ0 inside
    the servo's limits, a sensor resolution below its range, every ball resting inside that range."""
    if rig.controller is not None and 0 < rig.controller.derivative_filter_s < MIN_FILTER_S:
        raise ParameterError(source, "controller.derivative_filter_s", f"must be 0 (no filter) or at least "
                             f"{MIN_FILTER_S:g} s (a shorter τ puts a pole beyond any floating-point model)",
                             rig.controller.derivative_filter_s)
    if rig.servo is not None and rig.servo.angle_limits_rad is not None:
        lo, hi = rig.servo.angle_limits_rad
        if not lo < rig.magnet.theta0_rad < hi:
            raise ParameterError(source, "magnet.theta0_deg", f"must lie inside servo.angle_limits_deg "
                                 f"({math.degrees(lo):g}, {math.degrees(hi):g}): the servo cannot hold the operating "
                                 "angle", round(math.degrees(rig.magnet.theta0_rad), 9))
    if rig.sensor is not None:
        lo, hi = rig.sensor.range_m
        if not rig.sensor.resolution_m < hi - lo:
            raise ParameterError(source, "sensor.resolution_m", f"must be smaller than the width of sensor.range_m "
                                 f"({hi - lo:g} m): a reading would not resolve the gap", rig.sensor.resolution_m)
        for j, d in enumerate(gaps):
            if not lo < d < hi:
                raise ParameterError(source, f"balls[{j}]", f"must rest inside sensor.range_m ({lo:g}, {hi:g}) m: "
                                     "the controller could not read the ball at its equilibrium; equilibrium gap "
                                     f"is {d:.6g} m", show_value=False)
        _check_stated_gaps(source, rig, lo, hi)


def _check_stated_gaps(source: str, rig: Rig, lo: float, hi: float) -> None:
    """A stated gap (``balls[].gap_m``, the operating point of ``--at stated``) the sensor cannot read is refused:
    the linear model there would describe a rig no controller of this sensor could hold (at 1e300 m its model was
    an "uncontrollable" proof that was not one)."""
    for j, b in enumerate(rig.balls):
        if b.gap_m is not None and not lo < b.gap_m < hi:
            raise ParameterError(source, f"balls[{j}].gap_m", f"must lie inside sensor.range_m ({lo:g}, {hi:g}) m "
                                 "(the operating point of --at stated must be readable)", b.gap_m)


def _integral_gains(source: str, v: Any, n_balls: int, structure: str) -> tuple[float, ...] | None:
    """The controller's ``integral_gains_rad_per_m_s``: one finite number per ball, not all zero; only with
    ``structure: pid``."""
    key = "controller.integral_gains_rad_per_m_s"
    if v is None:
        return None
    if structure != "pid":
        raise ParameterError(source, key, "goes with controller.structure: pid (the pd structure has no integrator)",
                             v)
    if len(v) != n_balls:
        raise ParameterError(source, key, f"must have one integral gain per ball ({n_balls}), in ball order", v)
    out = []
    for i, x in enumerate(v):
        ok = isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) \
            and abs(x) <= limits.MAX_GAIN
        if not ok:
            raise ParameterError(source, f"{key}[{i}]", f"must be a finite number of rad/(m*s), at most "
                                 f"{limits.MAX_GAIN:g} in magnitude", x)
        out.append(float(x))
    if not any(out):
        raise ParameterError(source, key, "must not be all zero (that is the pd structure)", v)
    return tuple(out)


def _check_name(source: str, key: str, name: str, ball: bool = False) -> None:
    """A rig or ball name is printed and (a ball's) addressed on the command line: printable, no control or
    direction-override characters; a ball's without ``:`` or ``,`` (the separators of ``--step`` and ``--gains``)
    and not ``each`` (the word for every ball in ``tuning.disturbances``)."""
    import unicodedata
    if not name.strip() or any(unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") for c in name):
        raise ParameterError(source, key, "must be printable text (no control, format or line-break characters)",
                             name)          # (repr escapes the control characters, once)
    if ball and (set(name) & {":", ","} or name == "each"):
        raise ParameterError(source, key, "must not contain ':' or ',' nor be 'each' (they address balls on the "
                             "command line and in tuning.disturbances)", name)


def check_box(rig: Rig) -> None:
    """The checks of the ``uncertainty`` section that the loader makes (a box scaled after loading needs them too):
    a :class:`ParameterError` naming the key."""
    u = rig.uncertainty
    for key, v in u.__dict__.items():
        if not 0 <= v < 1:
            raise ParameterError(rig.source, f"uncertainty.{key}", "must be in [0, 1)", v)
    gaps = [equilibrium_gap(b.force_constant_N_m2, b.gap_compensation_m, b.mass_kg, rig.gravity_m_s2,
                            rig.magnet.lift_angle_rad) for b in rig.balls]
    _check_equilibrium_box(rig, gaps)


def _check_equilibrium_box(rig: Rig, gaps) -> None:
    """An ``equilibrium_gap_rel`` box replaces the Δd box and must give every rig of it a positive Δd_j."""
    u = rig.uncertainty
    if not u.equilibrium_gap_rel:
        return
    if u.gap_compensation_rel:
        raise ParameterError(rig.source, "uncertainty.equilibrium_gap_rel", "varies the equilibrium gaps instead "
                             "of the gap compensations: give it or gap_compensation_rel, not both; "
                             "gap_compensation_rel is", u.gap_compensation_rel)
    th = rig.magnet.theta0_rad * (1 - u.theta0_rel) + rig.magnet.offset_rad   # the smallest lift of the box
    for j, (b, s) in enumerate(zip(rig.balls, gaps)):
        C = math.sqrt(b.force_constant_N_m2 * (1 - u.force_constant_rel) / (b.mass_kg * (1 + u.mass_rel)
                                                                              * rig.gravity_m_s2))
        dd = math.sin(th) * C - s * (1 + u.equilibrium_gap_rel)
        if not dd > 0:
            raise ParameterError(rig.source, "uncertainty.equilibrium_gap_rel", f"must leave ball {b.name} a "
                                 "positive gap compensation at every vertex of the box (weakest lift, widest gap); "
                                 f"its smallest gap compensation would be {dd:.6g} m",
                                 show_value=False)
