"""Calibration: the force constants and gap compensations of a rig as built, from points where a ball is in
equilibrium.

A **point** is a ball in equilibrium at a known gap s and servo angle θ: the angle at which the ball lifts off a
mechanical stop at gap s (turn the magnet slowly up from 0 with the ball resting on the stop; before anything
levitates), or a rest point of a levitation log (gap and angle while it levitates). At such a point the lift
equals the weight, k sin²θ/(Δd + s)² = m g, that is

    s = C sin θ − Δd,      C = √(k/(m g))  [m]

linear in the two unknowns (C, Δd) of each ball. Two points at different gaps determine them; more points are
fitted by weighted least squares with the measurement model of the data file: each angle with standard
uncertainty σ_θ, each gap with σ_s, so a point's residual has variance σ_s² + (C cos θ σ_θ)². When the points
scatter more than that (reduced χ² > 1) the covariance is scaled by χ², the scatter being the better estimate.

What the lift law fixes is C² = k/m (the dynamics only ever see k/m); the calibrated file keeps the masses the
parameter file states and sets k = C² m g. The calibrated uncertainty box has, for every ball, the force constant
to ``coverage`` × its standard uncertainty (2 σ_C/C, relative) and the **equilibrium gap** at the commanded θ0,
s₀ = C sin θ0 − Δd, to ``coverage`` × its standard uncertainty (the largest over the balls: the box has one
relative half-width per quantity; ``uncertainty.equilibrium_gap_rel``, the gap compensations following from
k, m and s₀). Those two are what the points determine nearly independently: C and Δd come out correlated by
about 0.98 (reported), and a box of C and Δd apart would put a rig's rest gap tens of µm from where the fit
knows it to about a µm. The masses keep the parameter file's tolerance unless the data file states one; θ0 has
none: an offset δ of the magnet against the servo turns C sin θ into C sin(θ + δ), which the fit on the servo's
angles absorbs into C and Δd (the equilibrium at the servo's θ0 is what it measures).

The data file (YAML)::

    format: tuner-calibration/1
    angle_sd_deg: 0.01        # standard uncertainty of each angle reading [deg]
    gap_sd_m: 2.0e-6          # of each gap [m]
    mass_rel: 0.001           # optional: relative half-width of the masses for the calibrated box
    points:
      - {ball: left, gap_m: 3.0e-3, angle_deg: 45.31, source: lift-off}   # source: optional, any text
      - …
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from .rig import Rig, read_yaml

__all__ = ["FORMAT", "CalibrationData", "BallFit", "Calibration", "read_calibration_data", "parse_calibration_data",
           "calibrate", "liftoff_points", "MAX_POINTS"]

FORMAT = "tuner-calibration/1"
MAX_POINTS = 10_000
_TOP = {"format", "angle_sd_deg", "gap_sd_m", "mass_rel", "points"}
_POINT = {"ball", "gap_m", "angle_deg", "source"}


@dataclass(frozen=True)
class CalibrationData:
    """Validated points (SI, radians): ``ball`` index, ``gap_m``, ``angle_rad`` per point."""

    source: str
    angle_sd_rad: float
    gap_sd_m: float
    mass_rel: float | None
    ball: np.ndarray
    gap_m: np.ndarray
    angle_rad: np.ndarray

    def scaled(self, factor: float) -> CalibrationData:
        """The same points with both standard uncertainties multiplied by ``factor`` (a measurement design study)."""
        from dataclasses import replace
        return replace(self, angle_sd_rad=self.angle_sd_rad * factor, gap_sd_m=self.gap_sd_m * factor)


@dataclass(frozen=True)
class BallFit:
    """One ball's fit: C [m] and Δd [m] with standard uncertainties, their correlation, the residuals."""

    name: str
    points: int
    C_m: float
    gap_compensation_m: float
    C_sd_m: float
    gap_compensation_sd_m: float
    correlation: float
    residual_rms_m: float
    chi2_reduced: float | None          # None with exactly two points (nothing to check against)

    def force_constant_N_m2(self, mass_kg: float, g: float) -> float:
        return self.C_m ** 2 * mass_kg * g

    @property
    def force_constant_rel_sd(self) -> float:
        return 2 * self.C_sd_m / self.C_m

    @property
    def gap_compensation_rel_sd(self) -> float:
        return self.gap_compensation_sd_m / self.gap_compensation_m

    def equilibrium_gap_m(self, theta0_rad: float) -> float:
        """The fitted equilibrium gap at the commanded angle θ0 [m]: C sin θ0 − Δd."""
        return self.C_m * math.sin(theta0_rad) - self.gap_compensation_m

    def equilibrium_gap_sd_m(self, theta0_rad: float) -> float:
        """Its standard uncertainty [m], with the fit's correlation of C and Δd (far below either's: the points
        bracket the rest gap, so the fit pins the line there)."""
        a = math.sin(theta0_rad)
        var = (a * self.C_sd_m) ** 2 + self.gap_compensation_sd_m ** 2 \
            - 2 * a * self.correlation * self.C_sd_m * self.gap_compensation_sd_m
        return math.sqrt(max(var, 0.0))


@dataclass(frozen=True)
class Calibration:
    balls: tuple[BallFit, ...]
    coverage: float
    force_constant_rel: float
    equilibrium_gap_rel: float
    mass_rel: float

    def rig(self, rig: Rig) -> Rig:
        """``rig`` with the calibrated force constants, gap compensations and uncertainty box."""
        from dataclasses import replace

        from .rig import Uncertainty
        balls = tuple(replace(b, force_constant_N_m2=f.force_constant_N_m2(b.mass_kg, rig.gravity_m_s2),
                              gap_compensation_m=f.gap_compensation_m) for b, f in zip(rig.balls, self.balls))
        return rig.replace(balls=balls, magnetic_circuit=None,
                           uncertainty=Uncertainty(mass_rel=self.mass_rel, force_constant_rel=self.force_constant_rel,
                                                   equilibrium_gap_rel=self.equilibrium_gap_rel))


def _number(source: str, key: str, v: Any, lo: float, hi: float, *, lo_open: bool = True, unit: str = "") -> float:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        rule = f"must be a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")
        raise ParameterError(source, key, rule, v)
    return float(v)


def parse_calibration_data(data: Any, rig: Rig, source: str = "api") -> CalibrationData:
    """Validate a parsed data file against ``rig`` (its ball names); one :class:`ParameterError` per problem."""
    if not isinstance(data, Mapping):
        raise ParameterError(source, "top level", "must be a mapping (format, angle_sd_deg, gap_sd_m, points)",
                             type(data).__name__ if data is not None else "empty")
    for key in data:
        if key not in _TOP:
            raise ParameterError(source, str(key), "is not a key of " + FORMAT + " (keys: "
                                 + ", ".join(sorted(_TOP)) + "; the unit is in each key's name)", show_value=False)
    if data.get("format") != FORMAT:
        raise ParameterError(source, "format", f"must be {FORMAT!r}", data.get("format"))
    for key in ("angle_sd_deg", "gap_sd_m", "points"):
        if key not in data:
            raise ParameterError(source, key, "is required", show_value=False)
    sd_deg = _number(source, "angle_sd_deg", data["angle_sd_deg"], 0.0, 5.0, unit="deg")
    sd_gap = _number(source, "gap_sd_m", data["gap_sd_m"], 0.0, 1e-3, unit="m")
    mass_rel = None if data.get("mass_rel") is None else _number(source, "mass_rel", data["mass_rel"], 0.0, 0.5,
                                                                 lo_open=False)
    pts = data["points"]
    if not isinstance(pts, list) or not pts:
        raise ParameterError(source, "points", "must be a non-empty list of {ball, gap_m, angle_deg}",
                             type(pts).__name__)
    if len(pts) > MAX_POINTS:
        raise ParameterError(source, "points", f"must have at most {MAX_POINTS} entries", len(pts))
    names = {n: j for j, n in enumerate(rig.ball_names)}
    ball, gap, ang = [], [], []
    for i, p in enumerate(pts):
        where = f"points[{i}]"
        if not isinstance(p, Mapping):
            raise ParameterError(source, where, "must be a mapping {ball, gap_m, angle_deg}", type(p).__name__)
        for key in p:
            if key not in _POINT:
                raise ParameterError(source, f"{where}.{key}", "is not a key of a point (ball, gap_m, angle_deg, "
                                     "source; the unit is in each key's name)", show_value=False)
        for key in ("ball", "gap_m", "angle_deg"):
            if key not in p:
                raise ParameterError(source, f"{where}.{key}", "is required", show_value=False)
        if p["ball"] not in names:
            raise ParameterError(source, f"{where}.ball", "must name a ball of the parameter file ("
                                 + ", ".join(rig.ball_names) + ")", p["ball"])
        gap.append(_number(source, f"{where}.gap_m", p["gap_m"], 0.0, 0.1, unit="m"))
        ang.append(math.radians(_number(source, f"{where}.angle_deg", p["angle_deg"], 0.0, 90.0,
                                        unit="deg (the lift law rises only up to 90°)")))
        ball.append(names[p["ball"]])
    b = np.array(ball)
    g = np.array(gap)
    for j, name in enumerate(rig.ball_names):
        distinct = np.unique(g[b == j]).size
        if distinct < 2:
            raise ParameterError(source, "points", f"need at least 2 points at different gaps for ball {name} "
                                 "(two unknowns: its force constant and gap compensation)",
                                 f"{int(np.sum(b == j))} point(s), {distinct} gap(s)")
    return CalibrationData(source, math.radians(sd_deg), sd_gap, mass_rel, b, g, np.array(ang))


def read_calibration_data(path: str | Path, rig: Rig) -> CalibrationData:
    return parse_calibration_data(read_yaml(path), rig, str(path))


def _fit(x: np.ndarray, th: np.ndarray, s: np.ndarray, sd_th: float, sd_s: float, name: str,
         by_scatter: bool = True) -> BallFit:
    """Weighted least squares of s = C x − Δd (x = sin θ), the weights from the measurement model at the
    current C (two passes: the first at C from the unweighted fit)."""
    A = np.column_stack([x, -np.ones_like(x)])
    C = float(np.linalg.lstsq(A, s, rcond=None)[0][0])
    for _ in range(2):
        var = sd_s ** 2 + (C * np.cos(th) * sd_th) ** 2
        w = 1.0 / np.sqrt(var)
        sol, *_ = np.linalg.lstsq(A * w[:, None], s * w, rcond=None)
        C = float(sol[0])
    r = (s - A @ sol) * w
    dof = x.size - 2
    chi2 = float(r @ r / dof) if dof > 0 else None
    cov = np.linalg.inv((A * w[:, None]).T @ (A * w[:, None]))
    if by_scatter and chi2 is not None and chi2 > 1:
        cov = cov * chi2
    sdC, sdD = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    return BallFit(name=name, points=int(x.size), C_m=C, gap_compensation_m=float(sol[1]), C_sd_m=sdC,
                   gap_compensation_sd_m=sdD, correlation=float(cov[0, 1] / (sdC * sdD)),
                   residual_rms_m=float(np.sqrt(np.mean((s - A @ sol) ** 2))), chi2_reduced=chi2)


def liftoff_points(rig: Rig, plant, gaps_m, angle_sd_deg: float, gap_sd_m: float, seed: int = 0,
                   mass_rel: float | None = None) -> dict:
    """A data file (as a mapping) of lift-off points of the rig ``plant`` (a one-rig
    :class:`tuner.model.plants.PlantSample`, servo angles with its magnet offset) at the stop gaps ``gaps_m``,
    with seeded Gaussian errors of the stated standard uncertainties: what a calibration would measure, for
    planning one (and for the tests, which know the true rig)."""
    rng = np.random.default_rng(seed)
    g = rig.gravity_m_s2
    pts = []
    for j, name in enumerate(rig.ball_names):
        C = math.sqrt(plant.force_constant_N_m2[0, j] / (plant.mass_kg[0, j] * g))
        for s in gaps_m:
            x = (plant.gap_compensation_m[0, j] + s) / C
            if not 0 < x < 1:
                raise ParameterError("api", "gaps_m", f"ball {name} cannot lift off a stop at this gap (sin θ = "
                                     f"{x:.3g})", s)
            theta = math.asin(x) - float(plant.theta_offset_rad[0])
            pts.append({"ball": name, "gap_m": float(s + rng.normal(0, gap_sd_m)),
                        "angle_deg": float(math.degrees(theta) + rng.normal(0, angle_sd_deg)), "source": "lift-off"})
    out = {"format": FORMAT, "angle_sd_deg": float(angle_sd_deg), "gap_sd_m": float(gap_sd_m)}
    if mass_rel is not None:
        out["mass_rel"] = float(mass_rel)
    out["points"] = pts
    return out


def calibrate(rig: Rig, data: CalibrationData, coverage: float = 3.0, by_scatter: bool = True) -> Calibration:
    """Fit every ball (module docstring) and build the calibrated box; a fit the lift law cannot give (C ≤ 0 or
    Δd ≤ 0) is a :class:`ParameterError` naming the ball. ``by_scatter=False``: the covariance from the stated
    uncertainties alone, never scaled by the points' scatter (a measurement plan at another precision)."""
    if not (math.isfinite(coverage) and 0 < coverage <= 10):
        raise ParameterError("api", "coverage", "must be in (0, 10] standard uncertainties", coverage)
    fits = []
    for j, name in enumerate(rig.ball_names):
        sel = data.ball == j
        th = data.angle_rad[sel]
        f = _fit(np.sin(th), th, data.gap_m[sel], data.angle_sd_rad, data.gap_sd_m, name, by_scatter)
        if not (f.C_m > 0 and f.gap_compensation_m > 0):
            raise ParameterError(data.source, "points", f"give ball {name} no rig the lift law allows "
                                 f"(C = {f.C_m:.4g} m, gap compensation {f.gap_compensation_m * 1e3:.4g} mm; both must "
                                 "be > 0): check the units of gap_m and angle_deg and that each point is an "
                                 "equilibrium", show_value=False)
        ball = rig.balls[j]
        eq = f.C_m * math.sin(rig.magnet.theta0_rad) - f.gap_compensation_m
        if not eq > 0:
            raise ParameterError(data.source, "points", f"give ball {name} no equilibrium at the file's θ0 = "
                                 f"{math.degrees(rig.magnet.theta0_rad):g}° (its equilibrium gap would be "
                                 f"{eq * 1e3:.4g} mm, fitted gap compensation {f.gap_compensation_m * 1e3:.4g} mm "
                                 f"against the file's {ball.gap_compensation_m * 1e3:.4g} mm): check that each point "
                                 "is an equilibrium of that ball",
                                 show_value=False)
        fits.append(f)
    u, th = rig.uncertainty, rig.magnet.theta0_rad
    return Calibration(balls=tuple(fits), coverage=float(coverage),
                       force_constant_rel=max(coverage * f.force_constant_rel_sd for f in fits),
                       equilibrium_gap_rel=max(coverage * f.equilibrium_gap_sd_m(th) / f.equilibrium_gap_m(th)
                                               for f in fits),
                       mass_rel=u.mass_rel if data.mass_rel is None else data.mass_rel)
