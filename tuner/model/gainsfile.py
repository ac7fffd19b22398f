"""Gains files: a YAML mapping of ball names to PD gains, units in the key names.

Format (``docs/gains-file.md``)::

    format: tuner-gains/1          # required
    rig: sun2018                   # optional; when present it must be the rig's name
    gains:                         # one entry per ball of the rig, any order
      left:  {kp_rad_per_m: -91745.97, kd_rad_s_per_m: -1326.62}
      right: {kp_rad_per_m: 117989.58, kd_rad_s_per_m: 1601.62}
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import yaml

from ..errors import GainsError, TunerInputError
from .closed_loop import Gains
from .rig import Rig, read_yaml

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
    except TunerInputError as exc:      # the YAML reader's error, re-typed for a gains file from its fields
        raise GainsError(str(path), exc.key, exc.rule, exc.value, show_value=False) from None
    return gains_from_mapping(data, rig, source=str(path))


class _Dumper(yaml.SafeDumper):
    """Quotes every string that is not a plain identifier, so no name reads back as anything else."""


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_./-]*\Z")


def _str(dumper: yaml.SafeDumper, text: str):
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style=None if _PLAIN.match(text) else '"')


_Dumper.add_representer(str, _str)


def dump_gains(gains: Gains, rig: Rig) -> str:
    """YAML text of a gains file for ``rig`` (a YAML emitter: valid for any ball or rig name)."""
    data = {"format": GAINS_FORMAT, "rig": rig.name,
            "gains": {n: {"kp_rad_per_m": float(p), "kd_rad_s_per_m": float(d)}
                      for n, p, d in zip(rig.ball_names, gains.kp, gains.kd)}}
    return "# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m\n" + yaml.dump(
        data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, allow_unicode=True, width=10 ** 6)
