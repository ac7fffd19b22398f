"""The study file: a base parameter file, the swept keys, the tuning spec and the metrics (docs/studies.md).

A study file is YAML, read with the parameter file's bounded reader (:func:`tuner.model.rig.read_yaml`)
and validated with its declarations (:mod:`tuner.model.schema`): unknown keys, a missing base file,
a swept key that is not a key of the parameter file (or of a section the base file lacks), a range
that is not a range and a tuning spec the tuner refuses all fail up front, before any point runs.
A swept *value* is checked per point, by the parameter schema itself, when the point's parameter
mapping is built into a rig (:func:`point_rig`): a value that breaks a rule is that point's result
(status ``invalid_parameters``), and the study goes on.

A point is the base file's mapping with the swept keys set (:func:`Study.points`); its key is a
content hash of that resolved mapping and of the spec (:func:`point_key`), so the same rig under the
same spec is the same point whatever its index or the study it is in.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import limits
from ..errors import ParameterError, StudyError, TunerInputError
from ..model import schema
from ..model.rig import Rig, load_rig, read_yaml, rig_from_mapping
from ..model.schema import Field, Section
from ..sim.survival import PHASES

__all__ = ["Study", "Point", "load_study", "study_from_mapping", "point_key", "point_rig", "result_columns", "METRICS",
           "STUDY_SECTIONS", "FORMAT_VERSION", "SCALE_KEY", "CERTIFICATE_COLUMNS"]

FORMAT_VERSION = 1            # part of every point key: a change of what a point computes changes it
METRICS = ("decay", "damping", "static_sensitivity", "disk_margin", "survival", "monte_carlo", "certificate")
#: the pseudo key of a sweep that scales every tolerance of the base file's uncertainty section (1: the file's box)
SCALE_KEY = "uncertainty.scale"
#: objectives whose design reads the uncertainty box (the others tune on the nominal rig alone)
_BOX_OBJECTIVES = ("robust",)
DEFAULT_METRICS = ["decay", "damping", "static_sensitivity", "survival"]
_BOOL = (True, False)


def N(key, unit, doc, **kw) -> Field:  # noqa: N802 - as in tuner.model.schema
    return Field(key, "number", unit, doc, **kw)


STUDY = Section("a study file", "The whole study file.", (
    Field("name", "str", "", "Study name: an output directory holds the results of one study name.", required=True),
    Field("base", "str", "", "The base parameter file, relative to the study file.", required=True),
    Field("seed", "int", "", "Seed of the random draws (`random`) and default seed of the tuner and the Monte "
          "Carlo.", default=0, low=0, high=2**32 - 1),
    Field("combine", "choice", "", "product: every combination of the swept values; zip: the i-th value of every "
          "key together (equal lengths); one_at_a_time: the base rig, then each key's values alone, the others at "
          "the base file's value (a sensitivity sweep).", default="product",
          choices=("product", "zip", "one_at_a_time")),
    Field("sweep", "list", "", "The swept keys (entries: `sweep[]`).", required=True, min_items=1, max_items=16),
    Field("tuning", "section", "", "The tuning spec of every point (entries: `tuning`); absent keys take the base "
          "file's `tuning` section, as `tuner tune` does."),
    Field("metrics", "list", "", "What to record besides the tuning result: " + ", ".join(METRICS) + ".",
          default=None, min_items=1),
    Field("survival", "section", "", "Options of the survival metric (entries: `survival`)."),
    Field("monte_carlo", "section", "", "Options of the Monte Carlo metric (entries: `monte_carlo`)."),
    Field("certificate", "section", "", "Options of the certificate metric (entries: `certificate`)."),
    Field("target", "section", "", "The question's threshold (entries: `target`), drawn in the plots and "
          "answered in the summary: which points reach it, and the smallest single change that does."),
))

TARGET = Section("target", "A threshold on one column of the table.", (
    Field("column", "str", "", "A result column, e.g. survive_sensor_m.", required=True),
    N("at_least", "", "The column's value must be ≥ this (the column's unit).", required=True),
))

SWEEP = Section("sweep[]", "One swept key; give exactly one of values, linspace, logspace, random.", (
    Field("key", "str", "", "A parameter-file path: `magnet.theta0_deg`, `balls[1].gap_compensation_m`, "
          "`sensor.resolution_m`, `controller.derivative_filter_s`, `servo.derivative_on`, … (the file's units); "
          f"or `{SCALE_KEY}`, a factor on every tolerance of the base file's `uncertainty` section (1: its box).",
          required=True),
    Field("values", "list", "", "The values, as written in a parameter file.", min_items=1),
    Field("linspace", "list", "", "[first, last, count]: count evenly spaced values.", min_items=3, max_items=3),
    Field("logspace", "list", "", "[first, last, count]: count log-spaced values (first, last > 0).",
          min_items=3, max_items=3),
    Field("random", "section", "", "Seeded random draws (entries: `sweep[].random`)."),
))

RANDOM = Section("sweep[].random", "Draws from the study's seed and the key's position in `sweep`.", (
    N("low", "", "Lower end of the draws (the key's unit).", required=True),
    N("high", "", "Upper end (> low).", required=True),
    Field("count", "int", "", "Number of draws.", required=True, low=1, high=limits.MAX_STUDY_POINTS),
    Field("log", "choice", "", "Log-uniform draws (low > 0).", default=False, choices=_BOOL),
))

TUNING = Section("tuning", "The tuning spec of a study (each key overrides the base file's `tuning` section).", (
    Field("objective", "choice", "", "As `tuner tune --objective` (survive takes minutes per point; decay "
          "about a second).", choices=("decay", "damping", "robust", "center", "margin", "radius", "survive")),
    Field("model", "choice", "", "Model tuned on and checked.", choices=("ideal", "servo", "full", "discrete")),
    Field("at", "choice", "", "Operating point.", choices=("equilibrium", "stated")),
    N("min_damping", "1", "ζ_min.", low=0, high=1, high_open=True),
    N("min_decay_1_s", "1/s", "α_min.", low=0),
    N("max_natural_frequency_rad_s", "rad/s", "ω_max.", low=0, low_open=True),
    N("max_static_sensitivity", "m/m", "Bound on the static sensitivity.", low=0, low_open=True),
    N("min_disk_margin", "1", "Disk margin bound.", low=0, low_open=True, high=2, high_open=True),
    Field("starts", "int", "", "Multi-start count.", low=1, high=limits.MAX_STARTS),
    Field("seed", "int", "", "Seed of the start points (default: the study's seed).", low=0, high=2**32 - 1),
    N("time_limit_s", "s", "Wall-time limit of one point's tuning.", low=0, low_open=True,
      high=limits.MAX_TIME_LIMIT_S),
    Field("formulation", "choice", "", "As `tuner tune --formulation`.", choices=("auto", "factor", "routh")),
    Field("survive", "list", "", "`KIND:MAGNITUDE` constraints, as `tuner tune --survive`.", min_items=1),
    Field("fixed_filter", "choice", "", "The survive objective keeps the file's τ.", choices=_BOOL),
    Field("survive_generations", "int", "", "The survive objective's CMA-ES budget in generations (all starts "
          "together): a budget that ends before time_limit_s makes every point independent of the machine's speed "
          "(default: up to 40 a start, three starts, cut by time_limit_s).", low=1, high=limits.MAX_STARTS),
    Field("survive_popsize", "int", "", "The survive objective's candidates a CMA-ES generation (default 12).",
          low=2, high=limits.MAX_STARTS),
    Field("simulate", "choice", "", "Run tune's nonlinear acceptance check (false: eigenvalue verification only; "
          "the survival metric is the nonlinear verdict).", default=True, choices=_BOOL),
))

SURVIVAL = Section("survival", "The survival envelope of each point's design (`tuner survive`).", (
    Field("kinds", "list", "", "Disturbance kinds: sensor, reference, force, impulse.", default=None, min_items=1),
    N("tolerance", "1", "Relative tolerance of each limit.", default=0.05, low=0, low_open=True, high=1,
      high_open=True),
    N("duration_s", "s", "Simulated time of each run.", default=1.0, low=0, low_open=True),
    N("step_time_s", "s", "Time of the disturbance.", default=0.1, low=0),
    Field("phases", "int", "", "Quantisation phases per magnitude, every one must survive (docs/survival.md).",
          default=PHASES, low=1, high=64),
))

MONTE_CARLO = Section("monte_carlo", "Monte Carlo over the base file's uncertainty box (`tuner validate`).", (
    Field("trials", "int", "", "Trials per point.", default=200, low=1, high=limits.MAX_TRIALS),
    Field("seed", "int", "", "Seed of the draws (default: the study's seed).", low=0, high=2**32 - 1),
    N("duration_s", "s", "Simulated time of each trial.", default=1.0, low=0, low_open=True),
))

CERTIFICATE = Section("certificate", "The file's acceptance check of each point's design on fresh rigs of the "
                      "point's uncertainty box (`tuner validate --spec`): the count, its Clopper–Pearson interval and, "
                      "when every rig passes, the scenario bound.", (
    Field("rigs", "int", "", "Rigs drawn from the box (299 certify P(fail) ≤ 1 % at 95 % when all pass).", default=299,
          low=1, high=limits.MAX_PLANTS),
    Field("seed", "int", "", "Seed of the draws (default: the study's seed; the same seed draws the same rigs at "
          "every scale of the box, scaled).", low=0, high=2**32 - 1),
    Field("phases", "int", "", "Quantisation phases of every disturbed run.", default=PHASES, low=1, high=64),
))

STUDY_SECTIONS: dict[str, Section] = {"": STUDY, "sweep[]": SWEEP, "sweep[].random": RANDOM, "tuning": TUNING,
                                      "survival": SURVIVAL, "monte_carlo": MONTE_CARLO, "certificate": CERTIFICATE,
                                      "target": TARGET}

# the study's tuning keys → problem_from_rig's keywords
_PROBLEM_KEYS = {"objective": "objective", "model": "model", "at": "at", "min_damping": "min_damping",
                 "min_decay_1_s": "min_decay", "max_natural_frequency_rad_s": "max_natural_frequency",
                 "max_static_sensitivity": "max_static_sensitivity", "min_disk_margin": "min_disk_margin",
                 "starts": "starts", "seed": "seed", "time_limit_s": "time_limit_s", "formulation": "formulation",
                 "survive": "survive", "fixed_filter": "fixed_filter", "survive_generations": "survive_generations",
                 "survive_popsize": "survive_popsize"}

#: the certificate metric's numeric columns: rigs drawn, rigs that levitate at rest, rigs that pass the whole check,
#: their fraction, its 95 % Clopper–Pearson interval, and the scenario bound ε (P(fail) ≤ ε at 95 %; only when all
#: passed)
CERTIFICATE_COLUMNS = ("cert_rigs", "cert_rest_passed", "cert_passed", "cert_fraction", "cert_lower", "cert_upper",
                       "cert_epsilon")
UNIT_SUFFIX = {"sensor": "m", "reference": "m", "force": "N", "impulse": "N_s"}     # survive_<kind>_<unit>


def result_columns(spec: dict, n_balls: int) -> list[tuple[str, str]]:
    """(column, kind) of a point's results under ``spec``; kind is "float" or "str"."""
    cols = [("status", "str"), ("reason", "str")]
    cols += [(f"effective_gap{j + 1}_m", "float") for j in range(n_balls)]     # Δd_j + d_j at the equilibrium
    m = spec["metrics"]
    if "decay" in m:
        cols.append(("decay_rate_1_s", "float"))
    if "damping" in m:
        cols.append(("min_damping", "float"))
    if "static_sensitivity" in m:
        cols.append(("static_sensitivity_m_per_m", "float"))
    if "disk_margin" in m:
        cols.append(("disk_margin", "float"))
    for j in range(n_balls):
        cols += [(f"kp{j + 1}_rad_per_m", "float"), (f"kd{j + 1}_rad_s_per_m", "float")]
    if spec.get("integral_columns"):
        cols += [(f"ki{j + 1}_rad_per_m_s", "float") for j in range(n_balls)]
    cols.append(("derivative_filter_s", "float"))
    if "survival" in m:
        for k in spec["survival"]["kinds"]:
            cols += [(f"survive_{k}_{UNIT_SUFFIX[k]}", "float"), (f"survive_{k}_failure", "str")]
    if "monte_carlo" in m:
        cols.append(("mc_levitated_fraction", "float"))
    if "certificate" in m:
        cols += [(c, "float") for c in CERTIFICATE_COLUMNS] + [("cert_first_failure", "str")]
    cols.append(("compute_time_s", "float"))
    return cols



_KEY = re.compile(r"^(?:balls\[(\d+)\]\.|([a-z_]+)\.)?([A-Za-z0-9_]+)$")
_SWEEPABLE = ("number", "int", "choice", "pair", "str")


@dataclass(frozen=True)
class Axis:
    """One swept key and its values (in the parameter file's units)."""

    key: str
    values: tuple
    path: tuple          # (section or None, ball index or None, field key)

    @property
    def scales_box(self) -> bool:
        return self.key == SCALE_KEY


@dataclass(frozen=True)
class Point:
    """One point: its index, the swept values, the resolved parameter mapping and its content key."""

    index: int
    values: dict
    mapping: dict
    key: str
    changed: str = ""        # one_at_a_time: the key this point changes ("" for the base rig)
    design_key: str = ""     # points with equal design keys share one tuned design (default: the point's key)


@dataclass(frozen=True)
class Study:
    """A validated study file. Build it with :func:`load_study` or :func:`study_from_mapping`."""

    name: str
    source: str
    base_path: Path
    base_mapping: dict
    base_rig: Rig
    seed: int
    combine: str
    axes: tuple[Axis, ...]
    tuning: dict                    # the study's tuning keys (those given)
    simulate: bool
    metrics: tuple[str, ...]
    survival: dict
    monte_carlo: dict
    target: tuple | None = None     # (column, at_least)
    certificate: dict = field(default_factory=dict)
    sha256: str | None = None
    _points: list = field(default_factory=list, repr=False, compare=False)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(a.key for a in self.axes)

    def problem_overrides(self) -> dict:
        """Keywords of :func:`tuner.tuning.problem_from_rig` for every point."""
        out = {_PROBLEM_KEYS[k]: v for k, v in self.tuning.items() if k in _PROBLEM_KEYS}
        out.setdefault("seed", self.seed)
        return out

    def spec(self) -> dict:
        """What every point computes besides its rig: part of each point's content key."""
        out = {"format": FORMAT_VERSION, "tuning": self.problem_overrides(), "simulate": self.simulate,
               "metrics": list(self.metrics), "survival": self.survival, "monte_carlo": self.monte_carlo}
        if "certificate" in self.metrics:      # only then: the keys of the studies without it stay as they were
            out["certificate"] = self.certificate
        if self.may_integrate():               # likewise: the integral gains' columns only where a design has them
            out["integral_columns"] = True
        return out

    def may_integrate(self) -> bool:
        """Whether a point's design may have integral gains: the base file's structure or a swept one is pid."""
        base = self.base_rig.controller is not None and self.base_rig.controller.structure == "pid"
        return base or any(a.key == "controller.structure" and "pid" in a.values for a in self.axes)

    def design_reads_box(self) -> bool:
        """Whether a point's design depends on its uncertainty box: the robust objective (its vertices) or the
        survive objective's robust mode (``tuning.robust_rigs`` of the base file)."""
        from ..tuning import problem_from_rig
        prob = problem_from_rig(self.base_rig, **self.problem_overrides())
        return prob.objective in _BOX_OBJECTIVES or (prob.objective == "survive" and prob.robust_rigs > 0)

    def _combos(self) -> list[tuple[dict, str]]:
        """(swept values, the key a one-at-a-time point changes) of every point, in index order."""
        if self.combine == "product":
            return [(dict(zip(self.keys, vs)), "") for vs in itertools.product(*(a.values for a in self.axes))]
        if self.combine == "zip":
            return [(dict(zip(self.keys, vs)), "") for vs in zip(*(a.values for a in self.axes))]
        return [({}, "")] + [({a.key: v}, a.key) for a in self.axes for v in a.values]

    def _mapping(self, vals: dict) -> dict:
        """The base file's mapping with the swept ``vals`` set; the box's scale last (it multiplies the tolerances
        as the point has them)."""
        mapping = copy.deepcopy(self.base_mapping)
        for a in self.axes:
            if a.key in vals and not a.scales_box:
                _set(mapping, a.path, vals[a.key])
        for a in self.axes:
            if a.key in vals and a.scales_box:
                mapping["uncertainty"] = {k: v * vals[a.key] for k, v in mapping["uncertainty"].items()}
        return mapping

    def points(self) -> list[Point]:
        """Every point, in index order (built once)."""
        if self._points:
            return self._points
        spec = self.spec()
        out = []
        shared = not self.design_reads_box()
        for i, (vals, changed) in enumerate(self._combos()):
            mapping = self._mapping(vals)
            shown = {a.key: vals[a.key] if a.key in vals else (1.0 if a.scales_box else _get(self.base_mapping, a.path))
                     for a in self.axes}
            key = point_key(mapping, spec)
            design = point_key({k: v for k, v in mapping.items() if k != "uncertainty"}, spec) if shared else key
            out.append(Point(i, shown, mapping, key, changed, design))
        self._points.extend(out)
        return out


def _get(mapping: dict, path: tuple):
    section, ball, key = path
    node: Any = mapping
    if ball is not None:
        node = mapping["balls"][ball]
    elif section is not None:
        node = mapping.get(section) or {}
    return node.get(key) if isinstance(node, Mapping) else None


def _set(mapping: dict, path: tuple, value) -> None:
    section, ball, key = path
    if ball is not None:
        mapping["balls"][ball][key] = value
    elif section is not None:
        mapping[section][key] = value
    else:
        mapping[key] = value


def _plain(v):
    """JSON-stable values: numpy scalars to Python, tuples to lists."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def point_key(mapping: Mapping, spec: Mapping) -> str:
    """The content hash of one point: SHA-256 (first 16 hex digits) of the resolved parameter mapping and the spec.

    Canonical JSON (sorted keys, floats by ``repr``, so exact): equal rigs under equal specs have equal
    keys, whatever their index, order of keys or study.
    """
    text = json.dumps({"rig": _plain(mapping), "spec": _plain(spec)}, sort_keys=True, separators=(",", ":"),
                      allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def point_rig(point: Point, source: str = "study") -> Rig:
    """The point's rig, validated by the parameter schema (a bad swept value raises ParameterError)."""
    return rig_from_mapping(point.mapping, source=f"{source} point {point.index}")


def _axis(source: str, i: int, item: Any, base: dict, base_rig: Rig, seed: int) -> Axis:
    where = f"sweep[{i}]"
    d = schema.validate_section(source, where, SWEEP, item)
    key = d["key"]
    if key == SCALE_KEY:
        return _scale_axis(source, where, d, base, base_rig, seed, i)
    m = _KEY.match(key)
    if m is None:
        raise StudyError(source, f"{where}.key", "must be a parameter-file path such as magnet.theta0_deg or "
                         "balls[1].gap_compensation_m", key)
    ball_s, section, fkey = m.groups()
    ball = None if ball_s is None else int(ball_s)
    sec_name = "balls[]" if ball is not None else (section or "")
    if sec_name not in schema.SECTIONS or sec_name == "tuning.disturbances[]":
        raise StudyError(source, f"{where}.key", "must name a section of the parameter file ("
                         + ", ".join(k for k in schema.SECTIONS if k and "[]" not in k) + ", balls[i])", key)
    sec = schema.SECTIONS[sec_name]
    try:
        f = sec.field(fkey)
    except KeyError:
        raise StudyError(source, f"{where}.key", f"must be a key of {sec.name} (known: "
                         + ", ".join(x.key for x in sec.fields if x.kind in _SWEEPABLE) + ")", key) from None
    if f.kind not in _SWEEPABLE or (sec_name == "" and fkey == "name"):
        raise StudyError(source, f"{where}.key", "must be a value, not a section or list", key)
    if ball is not None and ball >= base_rig.n_balls:
        raise StudyError(source, f"{where}.key", f"must name a ball of the base file (balls[0] to "
                         f"balls[{base_rig.n_balls - 1}])", key)
    if section is not None and not isinstance(base.get(section), Mapping):
        raise StudyError(source, f"{where}.key", f"needs a {section} section in the base file", key)
    values = _axis_values(source, where, d, f.kind, seed, i)
    return Axis(key, tuple(_plain(values)), (section, ball, fkey))


def _scale_axis(source: str, where: str, d: dict, base: dict, base_rig: Rig, seed: int, i: int) -> Axis:
    """The sweep of ``uncertainty.scale``: factors > 0 on every tolerance of the base file's box."""
    if not (isinstance(base.get("uncertainty"), Mapping) and base["uncertainty"]):
        raise StudyError(source, f"{where}.key", "needs an uncertainty section in the base file", SCALE_KEY)
    values = _axis_values(source, where, d, "number", seed, i)
    for j, v in enumerate(values):
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise StudyError(source, f"{where}.values[{j}]", "must be a number > 0 (a factor on every tolerance)", v)
    return Axis(SCALE_KEY, tuple(float(v) for v in values), ("uncertainty", None, "scale"))


def _spaced(source: str, where: str, how: str, spec: list) -> list:
    """``linspace``/``logspace`` [first, last, count] of a sweep entry (``where`` names it)."""
    a, b, n = spec
    for j, x in enumerate((a, b)):
        if not (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)):
            raise StudyError(source, f"{where}[{j}]", "must be a finite number", x)
    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= limits.MAX_STUDY_POINTS):
        raise StudyError(source, f"{where}[2]", f"must be a count from 1 to {limits.MAX_STUDY_POINTS}", n)
    if how == "logspace" and not (a > 0 and b > 0):
        raise StudyError(source, where, "must have first and last > 0", [a, b])
    return (np.linspace(a, b, n) if how == "linspace" else np.geomspace(a, b, n)).tolist()


def _drawn(source: str, where: str, spec: Any, seed: int, i: int) -> list:
    """The seeded draws of a sweep entry's ``random`` section (seeded by the study's seed and the entry's index)."""
    r = schema.validate_section(source, where, RANDOM, spec)
    if not r["low"] < r["high"]:
        raise StudyError(source, where, "must have low < high", [r["low"], r["high"]])
    if r["log"] and not r["low"] > 0:
        raise StudyError(source, f"{where}.low", "must be > 0 for log draws", r["low"])
    rng = np.random.default_rng([seed, i])
    if r["log"]:
        return np.exp(rng.uniform(math.log(r["low"]), math.log(r["high"]), r["count"])).tolist()
    return rng.uniform(r["low"], r["high"], r["count"]).tolist()


def _axis_values(source: str, where: str, d: dict, kind: str, seed: int, i: int) -> list:
    """The values of one sweep entry: given, linspace, logspace or seeded random draws."""
    key = d["key"]
    given = [k for k in ("values", "linspace", "logspace", "random") if d[k] is not None]
    if len(given) != 1:
        raise StudyError(source, where, "must give exactly one of values, linspace, logspace, random",
                         given or None)
    how = given[0]
    numeric = kind in ("number", "int")
    if how != "values" and not numeric:
        raise StudyError(source, f"{where}.{how}", f"needs a numeric key ({key} is {kind}): give values", key)
    if how == "values":
        values = list(d["values"])
    elif how in ("linspace", "logspace"):
        values = _spaced(source, f"{where}.{how}", how, d[how])
    else:
        values = _drawn(source, f"{where}.random", d["random"], seed, i)
    if kind == "int" and how != "values":
        values = [int(round(v)) for v in values]
    return values


def _metric_options(source: str, top: dict, seed: int) -> tuple[dict, dict, dict]:
    """The validated ``survival``, ``monte_carlo`` and ``certificate`` sections (their seeds default to the study's)."""
    surv = schema.validate_section(source, "survival", SURVIVAL, top["survival"] or {})
    from ..sim.survival import SURVIVAL_KINDS
    surv["kinds"] = list(surv["kinds"] or ["sensor", "reference"])
    for j, k in enumerate(surv["kinds"]):
        if k not in SURVIVAL_KINDS:
            raise StudyError(source, f"survival.kinds[{j}]", "must be one of " + ", ".join(SURVIVAL_KINDS), k)
    if not surv["step_time_s"] < 0.9 * surv["duration_s"]:
        raise StudyError(source, "survival.step_time_s", "must be before the rest window (< 0.9 · duration_s)",
                         surv["step_time_s"])
    mc = schema.validate_section(source, "monte_carlo", MONTE_CARLO, top["monte_carlo"] or {})
    cert = schema.validate_section(source, "certificate", CERTIFICATE, top["certificate"] or {})
    for sec in (mc, cert):
        if sec["seed"] is None:
            sec["seed"] = seed
    return surv, mc, cert


def _check_metric_needs(source: str, metrics, mc: dict, rig) -> None:
    """Each metric's sections in the base file; a Monte Carlo metric beyond the limits of ``tuner validate`` is
    refused with the file, not point by point after every point was tuned (it was: each point's row said
    ``refused``, and the study exited 0)."""
    needs = {"survival": ("servo", "controller", "sensor"), "monte_carlo": ("controller",),
             "certificate": ("servo", "controller", "sensor")}
    for m_, secs in needs.items():
        for s in secs:
            if m_ in metrics and getattr(rig, s) is None:
                raise StudyError(source, "metrics", f"{m_} needs a {s} section in the base file", m_)
    if "monte_carlo" not in metrics or rig.controller is None:
        return
    from ..errors import TunerInputError
    from ..sim.simulate import check_trials
    try:
        check_trials(mc["trials"], mc["duration_s"], rig.controller.sample_time_s)
    except TunerInputError as exc:
        key = "monte_carlo.duration_s" if exc.key == "duration" else "monte_carlo.trials"
        raise StudyError(source, key, exc.rule, exc.value) from None


def study_from_mapping(data: Any, source: str = "api", base_dir: str | Path = ".") -> Study:
    """Validate a parsed study mapping; ``base`` is resolved against ``base_dir``.

    Raises
    ------
    StudyError, ParameterError
        One line naming the file, the key, the rule and the value (both are TunerInputError).
    """
    if not isinstance(data, Mapping):
        raise StudyError(source, "top level", "must be a mapping of keys to values",
                         "empty" if data is None else type(data).__name__)
    top = schema.validate_section(source, "", STUDY, data)
    base_path = Path(base_dir) / top["base"]
    try:
        base_rig = load_rig(base_path)
    except ParameterError as exc:
        raise StudyError(source, "base", f"must be a valid parameter file ({exc})", str(base_path),
                         show_value=False) from None
    base = read_yaml(base_path)
    seed = top["seed"]
    axes = tuple(_axis(source, i, item, base, base_rig, seed) for i, item in enumerate(top["sweep"]))
    keys = [a.key for a in axes]
    for k in keys:
        if keys.count(k) > 1:
            raise StudyError(source, "sweep", "must name each key once", k)
    combine = top["combine"]
    if combine == "zip" and len({len(a.values) for a in axes}) > 1:
        raise StudyError(source, "sweep", "must give every key the same number of values with combine: zip",
                         [len(a.values) for a in axes])
    n = (math.prod(len(a.values) for a in axes) if combine == "product" else len(axes[0].values)
         if combine == "zip" else 1 + sum(len(a.values) for a in axes))
    if n > limits.MAX_STUDY_POINTS:
        raise StudyError(source, "sweep", f"must make at most {limits.MAX_STUDY_POINTS} points", n)
    tuning = schema.validate_section(source, "tuning", TUNING, top["tuning"] or {})
    simulate = bool(tuning.pop("simulate"))
    tuning = {k: v for k, v in tuning.items() if v is not None}
    for i, ax in enumerate(axes):       # a swept tuning.* key that the study's tuning section also sets: the section
        if ax.key.startswith("tuning.") and ax.key.split(".", 1)[1] in tuning:   # would win silently on every point
            raise StudyError(source, f"sweep[{i}].key", f"sweeps {ax.key}, which the study's tuning section sets too "
                             "(it would override every swept value): sweep it or set it, not both", ax.key)
    metrics = top["metrics"] or list(DEFAULT_METRICS)
    for j, m_ in enumerate(metrics):
        if m_ not in METRICS:
            raise StudyError(source, f"metrics[{j}]", "must be one of " + ", ".join(METRICS), m_)
    surv, mc, cert = _metric_options(source, top, seed)
    _check_metric_needs(source, metrics, mc, base_rig)
    target = None
    if top["target"] is not None:
        t = schema.validate_section(source, "target", TARGET, top["target"])
        cols = [c for c, k in result_columns({"metrics": metrics, "survival": surv}, base_rig.n_balls)
                if k == "float"]
        if t["column"] not in cols:
            raise StudyError(source, "target.column", "must be a numeric result column of this study ("
                             + ", ".join(cols) + ")", t["column"])
        target = (t["column"], t["at_least"])
    study = Study(name=top["name"], source=source, base_path=base_path, base_mapping=base, base_rig=base_rig,
                  seed=seed, combine=combine, axes=axes, tuning=tuning, simulate=simulate,
                  metrics=tuple(dict.fromkeys(metrics)), survival=surv, monte_carlo=mc, target=target,
                  certificate=cert)
    # the tuning spec as the tuner reads it, once, on the base rig: a spec it refuses fails here, up front
    from ..tuning import problem_from_rig
    try:
        prob = problem_from_rig(base_rig, **study.problem_overrides())
    except TunerInputError as exc:
        raise StudyError(source, f"tuning.{exc.key}", exc.rule, exc.value) from None
    for k in ("survive_generations", "survive_popsize"):
        if k in tuning and prob.objective != "survive":
            raise StudyError(source, f"tuning.{k}", "goes with objective: survive (the study's or the base file's "
                             f"tuning objective; here {prob.objective})", tuning[k])
    return study


def load_study(path: str | os.PathLike) -> Study:
    """Load and validate a study file (docs/studies.md); the base file's path is relative to it."""
    p = Path(path)
    data = read_yaml(p)
    study = study_from_mapping(data, source=str(path), base_dir=p.parent)
    return _with_sha(study, p)


def _with_sha(study: Study, p: Path) -> Study:
    import dataclasses
    return dataclasses.replace(study, sha256=hashlib.sha256(p.read_bytes()).hexdigest(), _points=[])
