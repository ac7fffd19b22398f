"""Gains files: a YAML mapping of ball names to PD gains, units in the key names; version 2 holds a design.

Format (``docs/gains-file.md``)::

    format: tuner-gains/2          # required: tuner-gains/1 (gains only) or tuner-gains/2 (a design)
    rig: sun2018                   # optional; when present it must be the rig's name
    gains:                         # one entry per ball of the rig, any order
      left:  {kp_rad_per_m: -91745.97, kd_rad_s_per_m: -1326.62}
      right: {kp_rad_per_m: 117989.58, kd_rad_s_per_m: 1601.62}
    derivative_filter_s: 0.00345   # version 2, optional: τ of s/(τs + 1); absent: the parameter file's
    reference_filter_s: 0.02       # version 2, optional: τ_r of the reference prefilter; absent: the file's

Version 3 (``tuner-gains/3``) is a design of the ``pid`` structure: as version 2, and every ball's entry has
``ki_rad_per_m_s`` too (its integral gain, rad/(m·s); the file then runs the pid structure whatever the
parameter file's ``controller.structure``).

:func:`load_design` reads either version into a :class:`~tuner.model.design.Design` (a version-1 file,
or an absent key: the parameter file's own time constant); :func:`load_gains` returns its gains only.
:func:`dump_design` writes version 2 (``tune --out``), :func:`dump_gains` version 1.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import yaml

from ..errors import GainsError, TunerInputError
from .closed_loop import Gains
from .design import TIME_CONSTANT_KEYS, Design, check_time_constant
from .rig import Rig, read_yaml

__all__ = ["GAINS_FORMAT", "DESIGN_FORMAT", "PID_FORMAT", "FORMATS", "load_gains", "load_design", "gains_from_mapping",
           "design_from_mapping", "dump_gains", "dump_design"]

GAINS_FORMAT = "tuner-gains/1"
DESIGN_FORMAT = "tuner-gains/2"
PID_FORMAT = "tuner-gains/3"
#: the versions this reader reads
FORMATS = (GAINS_FORMAT, DESIGN_FORMAT, PID_FORMAT)
_KEYS = ("kp_rad_per_m", "kd_rad_s_per_m")
_PID_KEYS = (*_KEYS, "ki_rad_per_m_s")
_TOP = {GAINS_FORMAT: ("format", "rig", "gains"), DESIGN_FORMAT: ("format", "rig", "gains", *TIME_CONSTANT_KEYS),
        PID_FORMAT: ("format", "rig", "gains", *TIME_CONSTANT_KEYS)}


def gains_from_mapping(data: Any, rig: Rig, source: str = "api") -> Gains:
    """Validate a parsed gains mapping (either version) against the rig's ball names; its gains only."""
    return design_from_mapping(data, rig, source).gains


def design_from_mapping(data: Any, rig: Rig, source: str = "api") -> Design:
    """Validate a parsed gains mapping (``tuner-gains/1`` or ``/2``) against the rig; the design it holds.

    A version-1 mapping, or a version-2 one without ``derivative_filter_s`` / ``reference_filter_s``,
    leaves that time constant None: the parameter file's own.
    """
    if not isinstance(data, dict):
        raise GainsError(source, "top level", "must be a mapping", type(data).__name__)
    fmt = data.get("format")
    if not isinstance(fmt, str) or fmt not in FORMATS:
        raise GainsError(source, "format", f"must be one of {', '.join(repr(f) for f in FORMATS)}", fmt)
    allowed = _TOP[fmt]
    unknown = set(data) - set(allowed)
    if unknown:
        key = sorted(map(str, unknown))[0]
        extra = " (derivative_filter_s and reference_filter_s need format tuner-gains/2)" \
            if fmt == GAINS_FORMAT and key in TIME_CONSTANT_KEYS else ""
        raise GainsError(source, key, f"is not a known key of {fmt} ({', '.join(allowed)}){extra}",
                         show_value=False)
    if "rig" in data and data["rig"] != rig.name:
        raise GainsError(source, "rig", f"is {data['rig']!r}: the gains were made for another rig than "
                         f"{rig.name!r} (the parameter file's name)", show_value=False)
    g = data.get("gains")
    if not isinstance(g, dict):
        raise GainsError(source, "gains", "must be a mapping of ball name to {kp_rad_per_m, kd_rad_s_per_m}", g)
    for name in g:
        if name not in rig.ball_names:
            raise GainsError(source, f"gains.{name}", f"must be a ball of rig {rig.name} "
                             f"({', '.join(rig.ball_names)})", show_value=False)
    kp, kd, ki = [], [], []
    keys = _PID_KEYS if fmt == PID_FORMAT else _KEYS
    for name in rig.ball_names:
        if name not in g:
            raise GainsError(source, f"gains.{name}", "is required (one entry per ball)", show_value=False)
        e = g[name]
        if not isinstance(e, dict) or set(e) != set(keys):
            extra = " (ki_rad_per_m_s needs format tuner-gains/3)" if isinstance(e, dict) and \
                "ki_rad_per_m_s" in e and fmt != PID_FORMAT else ""
            raise GainsError(source, f"gains.{name}", f"must have exactly the keys {', '.join(keys)}{extra}", e)
        vals = []
        for k in keys:
            v = e[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise GainsError(source, f"gains.{name}.{k}", "must be a finite number", v)
            vals.append(float(v))
        kp.append(vals[0])
        kd.append(vals[1])
        ki += vals[2:]
    taus: dict[str, Any] = {k: check_time_constant(data[k], k, source) for k in TIME_CONSTANT_KEYS if k in data}
    if ki:
        from .design import check_integral_gains
        taus["integral_gains_rad_per_m_s"] = check_integral_gains(ki, rig.n_balls, source)
    design = Design(Gains(kp=tuple(kp), kd=tuple(kd)), **taus)
    design.check_rig(rig, source)
    return design


def load_design(path: str | Path, rig: Rig) -> Design:
    """Read a gains file (either version) as a design; raise :class:`GainsError` naming the file and key."""
    try:
        data = read_yaml(path)
    except TunerInputError as exc:      # the YAML reader's error, re-typed for a gains file from its fields
        raise GainsError(str(path), exc.key, exc.rule, exc.value, show_value=False) from None
    return design_from_mapping(data, rig, source=str(path))


def load_gains(path: str | Path, rig: Rig) -> Gains:
    """The gains of a gains file (either version), without its time constants: :func:`load_design` for those."""
    return load_design(path, rig).gains


class _Dumper(yaml.SafeDumper):
    """Quotes every string that is not a plain identifier, so no name reads back as anything else."""


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_./-]*\Z")


def _str(dumper: yaml.SafeDumper, text: str):
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style=None if _PLAIN.match(text) else '"')


_Dumper.add_representer(str, _str)


def _gains_entries(gains: Gains, rig: Rig) -> dict:
    return {n: {"kp_rad_per_m": float(p), "kd_rad_s_per_m": float(d)}
            for n, p, d in zip(rig.ball_names, gains.kp, gains.kd)}


def _dump(data: dict, header: str) -> str:
    return header + yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, allow_unicode=True,
                              width=10 ** 6)


def dump_gains(gains: Gains, rig: Rig) -> str:
    """YAML text of a ``tuner-gains/1`` file (gains only) for ``rig`` (a YAML emitter: valid for any name)."""
    data = {"format": GAINS_FORMAT, "rig": rig.name, "gains": _gains_entries(gains, rig)}
    return _dump(data, "# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m\n")


def dump_design(design: Design, rig: Rig) -> str:
    """YAML text of a ``tuner-gains/2`` file: the design's gains and its time constants, written out (a None
    one as ``rig``'s own value; a rig without a controller section has none to write). ``tune --out`` writes it."""
    d = design.resolved(rig)
    data: dict = {"format": DESIGN_FORMAT, "rig": rig.name, "gains": _gains_entries(d.gains, rig)}
    if d.integral_gains_rad_per_m_s is not None:          # the pid structure: version 3
        data["format"] = PID_FORMAT
        for n, k in zip(rig.ball_names, d.integral_gains_rad_per_m_s):
            data["gains"][n]["ki_rad_per_m_s"] = float(k)
    for key in TIME_CONSTANT_KEYS:
        if getattr(d, key) is not None:
            data[key] = float(getattr(d, key))
    return _dump(data, "# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, "
                 + ("ki in rad/(m*s), " if d.integral_gains_rad_per_m_s is not None else "")
                 + "derivative filter and reference prefilter time constants in s\n")
