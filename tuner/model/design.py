"""A design: the PD gains together with the controller time constants they were made for.

``tune --objective survive`` tunes the derivative filter τ with the gains, so the gains alone are not
the design: the same gains with another τ are another closed loop (another ζ, another survival
envelope). A :class:`Design` carries the gains, τ and the reference prefilter τ_r; ``None`` for a time
constant means the parameter file's own. :meth:`Design.apply` gives the rig that runs it, which every
command uses for everything it computes (model, verdict, simulation, export). The gains file
``tuner-gains/2`` (:mod:`tuner.model.gainsfile`, ``docs/gains-file.md``) holds one.

Exports: :class:`Design`, :func:`check_time_constant`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import GainsError
from .closed_loop import Gains
from .rig import Rig
from .schema import CONTROLLER

__all__ = ["Design", "check_time_constant", "check_integral_gains", "TIME_CONSTANT_KEYS"]

#: the design's time constants, named as in the parameter file's controller section (units in the names)
TIME_CONSTANT_KEYS = ("derivative_filter_s", "reference_filter_s")


def check_time_constant(value: Any, key: str, source: str = "api") -> float:
    """``value`` as a float if it is a valid ``key`` (``derivative_filter_s`` or ``reference_filter_s``).

    The rule is the parameter file's for the same key of its controller section (``tuner/model/schema.py``):
    a finite number of seconds, τ ≥ 0 (0: no filter), 0 ≤ τ_r ≤ 10 s. Raises :class:`GainsError` naming
    ``source``, ``key``, the rule and the value.
    """
    if key not in TIME_CONSTANT_KEYS:
        raise GainsError(source, key, f"is not a time constant of a design ({', '.join(TIME_CONSTANT_KEYS)})",
                         show_value=False)
    f = CONTROLLER.field(key)
    rule = f"must be a finite number of seconds {f.rule_text()} (as the parameter file's controller.{key})"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise GainsError(source, key, rule, value)
    x = float(value)
    if (f.low is not None and (x <= f.low if f.low_open else x < f.low)) or \
            (f.high is not None and (x >= f.high if f.high_open else x > f.high)):
        raise GainsError(source, key, rule, value)
    from .rig import MIN_FILTER_S
    if key == "derivative_filter_s" and 0 < x < MIN_FILTER_S:
        raise GainsError(source, key, f"must be 0 (no filter) or at least {MIN_FILTER_S:g} s (as the parameter file's "
                         f"controller.{key})", value)
    return x


def check_integral_gains(value: Any, n_balls: int, source: str = "api") -> tuple[float, ...]:
    """``value`` as a tuple of ``n_balls`` finite integral gains [rad/(m·s)], at most ``limits.MAX_GAIN`` in
    magnitude and not all zero; else :class:`GainsError`."""
    from .. import limits
    try:
        vals = [v for v in value]
    except TypeError:
        raise GainsError(source, "integral_gains", f"must be {n_balls} numbers (rad/(m*s)), one per ball",
                         value) from None
    if len(vals) != n_balls:
        raise GainsError(source, "integral_gains", f"must be {n_balls} numbers (rad/(m*s)), one per ball", value)
    out = []
    for j, v in enumerate(vals):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)) \
                or abs(float(v)) > limits.MAX_GAIN:
            raise GainsError(source, f"ki{j + 1}", f"must be a finite number, at most {limits.MAX_GAIN:g} in "
                             "magnitude (rad/(m*s))", v)
        out.append(float(v))
    if not any(out):
        raise GainsError(source, "integral_gains", "must not be all zero (that is the pd structure)", value)
    return tuple(out)


@dataclass(frozen=True)
class Design:
    """PD gains and the controller time constants they were made for.

    gains : Gains
        kp [rad/m], kd [rad·s/m] in the parameter file's ball order.
    derivative_filter_s : float or None
        τ [s] of the derivative filter s/(τs + 1); None: the parameter file's ``controller.derivative_filter_s``.
    reference_filter_s : float or None
        τ_r [s] of the reference prefilter 1/(τ_r s + 1); None: the parameter file's
        ``controller.reference_filter_s``.
    integral_gains_rad_per_m_s : tuple of float or None
        The ``pid`` structure's integral gains ki_j [rad/(m·s)], one per ball (a ``tuner-gains/3`` file); None:
        the parameter file's structure and integral gains.

    Validated on construction (:func:`check_time_constant`; a bad value raises :class:`GainsError`).
    """

    gains: Gains
    derivative_filter_s: float | None = None
    reference_filter_s: float | None = None
    integral_gains_rad_per_m_s: tuple[float, ...] | None = None

    def __post_init__(self):
        if not isinstance(self.gains, Gains):
            raise GainsError("api", "gains", "must be a tuner.Gains", type(self.gains).__name__)
        if self.integral_gains_rad_per_m_s is not None:
            ki = check_integral_gains(self.integral_gains_rad_per_m_s, len(self.gains.kp))
            object.__setattr__(self, "integral_gains_rad_per_m_s", ki)
        for key in TIME_CONSTANT_KEYS:
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, check_time_constant(v, key))

    @classmethod
    def of_rig(cls, gains: Gains, rig: Rig) -> Design:
        """The gains with ``rig``'s own time constants, written out (None without a controller section)."""
        c = rig.controller
        return cls(gains, None if c is None else c.derivative_filter_s, None if c is None else c.reference_filter_s,
                   None if c is None else c.integral)

    @property
    def structure(self) -> str | None:
        """``pid`` when the design holds integral gains, else None (the parameter file's structure)."""
        return None if self.integral_gains_rad_per_m_s is None else "pid"

    def check_rig(self, rig: Rig, source: str = "api") -> None:
        """Refuse a rig this design cannot run on: another ball count, or time constants without a controller."""
        if len(self.gains.kp) != rig.n_balls or len(self.gains.kd) != rig.n_balls:
            raise GainsError(source, "gains", f"must have one kp and one kd per ball of rig {rig.name} "
                             f"({rig.n_balls} ball(s))", f"{len(self.gains.kp)} kp, {len(self.gains.kd)} kd")
        if rig.controller is None:
            if self.integral_gains_rad_per_m_s is not None:
                raise GainsError(source, "integral_gains", f"need a controller section in the parameter file "
                                 f"{rig.source} (it has none)", show_value=False)
            for key in TIME_CONSTANT_KEYS:
                if getattr(self, key) is not None:
                    raise GainsError(source, key, f"needs a controller section in the parameter file "
                                     f"{rig.source} (it has none)", getattr(self, key))

    def apply(self, rig: Rig) -> Rig:
        """The rig that runs this design: ``rig`` with the design's τ, τ_r and integral gains (None: the rig's own
        kept)."""
        self.check_rig(rig)
        return rig.with_derivative_filter(self.derivative_filter_s).with_reference_filter(
            self.reference_filter_s).with_integral_gains(self.integral_gains_rad_per_m_s)

    def resolved(self, rig: Rig) -> Design:
        """This design with every None replaced by ``rig``'s own value (what a ``tuner-gains/2`` file writes)."""
        return Design.of_rig(self.gains, self.apply(rig))
