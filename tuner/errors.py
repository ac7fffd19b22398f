"""Typed exceptions raised by the `tuner` API.

Every error a user can cause by bad input is a :class:`TunerInputError`; its
message is one line naming the source (file or option), the key, the rule and
the offending value, so that the CLI can print it unchanged and exit with
status 2.
"""
from __future__ import annotations

__all__ = [
    "TunerError",
    "TunerInputError",
    "ParameterError",
    "GainsError",
    "StudyError",
    "UncontrollableError",
]


class TunerError(Exception):
    """Base class of every exception raised on purpose by `tuner`."""


class TunerInputError(TunerError, ValueError):
    """Bad input from a user: a file, a CLI option or an API argument.

    Parameters
    ----------
    source : str
        Where the input came from (a file path, ``"--gains"``, ``"api"``).
    key : str
        The dotted key or option that is wrong (``"balls[1].mass_kg"``).
    rule : str
        What the value must be (``"must be > 0"``).
    value : object
        The offending value, shown with ``repr``.
    """

    def __init__(self, source: str, key: str, rule: str, value: object = None, *, show_value: bool = True):
        self.source = str(source)
        self.key = str(key)
        self.rule = str(rule)
        self.value = value
        got = f"; got {_short_repr(value)}" if show_value else ""
        text = f"{self.source}: {self.key} {self.rule}{got}"
        super().__init__(" ".join(text.split()))


def _short_repr(value: object, limit: int = 100) -> str:
    """``repr`` cut to ``limit`` characters: a message never carries a whole (expanded) tree. A value of a type a
    user never writes as such (a YAML date, binary data) is shown as what was written, not as a Python repr."""
    import datetime
    if isinstance(value, (datetime.date, datetime.time)):
        return f"{value.isoformat()} (a date or time)"
    if isinstance(value, (bytes, bytearray)):
        return f"binary data ({len(value)} bytes)"
    r = repr(value)
    return r if len(r) <= limit else r[:limit - 1] + "…"


class ParameterError(TunerInputError):
    """A parameter file (rig description) is invalid."""


class GainsError(TunerInputError):
    """A gain set (string, file or array) is invalid."""


class StudyError(TunerInputError):
    """A study file (tuner.study) is invalid, or a study cannot run as asked (scheduler, output directory)."""


class UncontrollableError(TunerError):
    """The rig's linear model is not controllable: no gains can stabilise it."""
