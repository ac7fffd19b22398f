"""Gains files: a YAML mapping of ball names to PD gains, units in the key names.

Format (``docs/gains-file.md``)::

    format: tuner-gains/1          # required
    rig: sun2018                   # optional, informational
    gains:                         # one entry per ball of the rig, any order
      left:  {kp_rad_per_m: -91745.97, kd_rad_s_per_m: -1326.62}
      right: {kp_rad_per_m: 117989.58, kd_rad_s_per_m: 1601.62}
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .errors import GainsError
from .rig import Rig, read_yaml
from .stability import Gains

__all__ = ["GAINS_FORMAT", "load_gains", "gains_from_mapping", "dump_gains"]

GAINS_FORMAT = "tuner-gains/1"
_KEYS = ("kp_rad_per_m", "kd_rad_s_per_m")


def gains_from_mapping(data: Any, rig: Rig, source: str = "api") -> Gains:
    """Validate a parsed gains mapping against the rig's ball names."""
    if not isinstance(data, dict):
        raise GainsError(source, "top level", "must be a mapping", type(data).__name__)
    unknown = set(data) - {"format", "rig", "gains"}
    if unknown:
        raise GainsError(source, sorted(unknown)[0], "is not a known key (format, rig, gains)", show_value=False)
    if data.get("format") != GAINS_FORMAT:
        raise GainsError(source, "format", f"must be {GAINS_FORMAT!r}", data.get("format"))
    g = data.get("gains")
    if not isinstance(g, dict):
        raise GainsError(source, "gains", "must be a mapping of ball name to {kp_rad_per_m, kd_rad_s_per_m}", g)
    for name in g:
        if name not in rig.ball_names:
            raise GainsError(source, f"gains.{name}", f"must be a ball of rig {rig.name} "
                             f"({', '.join(rig.ball_names)})", show_value=False)
    kp, kd = [], []
    for name in rig.ball_names:
        if name not in g:
            raise GainsError(source, f"gains.{name}", "is required (one entry per ball)", show_value=False)
        e = g[name]
        if not isinstance(e, dict) or set(e) != set(_KEYS):
            raise GainsError(source, f"gains.{name}", f"must have exactly the keys {', '.join(_KEYS)}", e)
        vals = []
        for k in _KEYS:
            v = e[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise GainsError(source, f"gains.{name}.{k}", "must be a finite number", v)
            vals.append(float(v))
        kp.append(vals[0])
        kd.append(vals[1])
    return Gains(kp=tuple(kp), kd=tuple(kd))


def load_gains(path: str | Path, rig: Rig) -> Gains:
    """Read a gains file; raise :class:`GainsError` naming the file and key on any problem."""
    try:
        data = read_yaml(path)
    except Exception as exc:  # ParameterError from read_yaml: re-type for the gains file
        raise GainsError(str(path), "file", str(exc).split(": ", 2)[-1], show_value=False) from None
    return gains_from_mapping(data, rig, source=str(path))


def dump_gains(gains: Gains, rig: Rig) -> str:
    """YAML text of a gains file for ``rig``."""
    lines = [f"format: {GAINS_FORMAT}", f"rig: {rig.name}", "gains:  # kp in rad/m, kd in rad*s/m"]
    for n, p, d in zip(rig.ball_names, gains.kp, gains.kd):
        lines.append(f"  {n}: {{kp_rad_per_m: {p!r}, kd_rad_s_per_m: {d!r}}}")
    return "\n".join(lines) + "\n"
