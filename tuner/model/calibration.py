"""Calibration: the force constants and gap compensations of a rig as built, from points where a ball is in
equilibrium.

A **point** is a ball in equilibrium at a known gap s and servo angle θ: the angle at which the ball lifts off a
mechanical stop at gap s (turn the magnet slowly up from 0 with the ball resting on the stop; before anything
levitates), or a rest point of a levitation log (gap and angle while it levitates, averaged: give it its own
``angle_sd_deg``/``gap_sd_m``). At such a point the lift equals the weight, k sin²(θ + δ)/(Δd + s)² = m g, that is

    s = C sin(θ + δ) − Δd,      C = √(k/(m g))  [m]

with δ the magnet's angle offset against the servo, shared by every ball (``magnet.offset_deg``). The unknowns are
(C_j, Δd_j) per ball and δ; they are fitted by weighted least squares with the measurement model of the data file:
each angle with standard uncertainty σ_θ, each gap with σ_s, so a point's residual has variance
σ_s² + (C cos(θ + δ) σ_θ)². δ is fitted when the parameter file gives θ0 a tolerance (``uncertainty.theta0_rel``):
that tolerance, a uniform δ ∈ offset ± θ0·theta0_rel, enters as a Gaussian prior of the same standard deviation
(one more residual), so two points a ball still determine the fit and more points, over a wide range of angles
(δ shows in the curvature of sin), sharpen δ. Without a θ0 tolerance δ stays the file's and each ball is a line
in (C, Δd), as before δ was an unknown; a fit that keeps δ at 0 when the rig has an offset absorbs it into C and
Δd and misses the angle gain (``results/rig-as-built/truth.md``). When the points scatter more than stated
(reduced χ² > 1, over the whole fit) the covariance is scaled by χ², the scatter being the better estimate.

What the lift law fixes is C² = k/m (the dynamics only ever see k/m); the calibrated file keeps the masses the
parameter file states and sets k = C² m g and ``magnet.offset_deg`` = δ. The calibrated uncertainty box has, for
every ball, the force constant to ``coverage`` × its standard uncertainty (2 σ_C/C, relative), the **equilibrium
gap** at the commanded θ0, s₀ = C sin(θ0 + δ) − Δd, to ``coverage`` × its standard uncertainty (the largest over
the balls: the box has one relative half-width per quantity; ``uncertainty.equilibrium_gap_rel``, the gap
compensations following from k, m, δ and s₀), and δ to ``coverage`` × its standard uncertainty
(``uncertainty.theta0_rel``, relative to θ0; never wider than the file's own). C and Δd come out correlated by
about 0.98 (reported), and a box of C and Δd apart would put a rig's rest gap tens of µm from where the fit knows
it to about a µm. The masses keep the parameter file's tolerance unless the data file states one.

The data file (YAML)::

    format: tuner-calibration/1
    angle_sd_deg: 0.01        # standard uncertainty of each angle reading [deg]
    gap_sd_m: 2.0e-6          # of each gap [m]
    mass_rel: 0.001           # optional: relative half-width of the masses for the calibrated box
    points:
      - {ball: left, gap_m: 3.0e-3, angle_deg: 45.31, source: lift-off}   # source: optional, any text
      - {ball: left, gap_m: 2.31e-3, angle_deg: 32.40, source: log, angle_sd_deg: 0.001, gap_sd_m: 1.0e-7}
      - …                                                                  # a point's own σ (optional)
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
_POINT = {"ball", "gap_m", "angle_deg", "source", "angle_sd_deg", "gap_sd_m"}


@dataclass(frozen=True)
class CalibrationData:
    """Validated points (SI, radians): ``ball`` index, ``gap_m``, ``angle_rad`` per point; the file's standard
    uncertainties, and per point (NaN: the file's) a point's own (a levitation log's averaged rest point beside
    lift-off angles)."""

    source: str
    angle_sd_rad: float
    gap_sd_m: float
    mass_rel: float | None
    ball: np.ndarray
    gap_m: np.ndarray
    angle_rad: np.ndarray
    point_angle_sd_rad: np.ndarray | None = None
    point_gap_sd_m: np.ndarray | None = None

    def point_sds(self) -> tuple[np.ndarray, np.ndarray]:
        """(σ_θ [rad], σ_s [m]) of every point."""
        n = self.ball.size
        a = np.full(n, self.angle_sd_rad) if self.point_angle_sd_rad is None else \
            np.where(np.isnan(self.point_angle_sd_rad), self.angle_sd_rad, self.point_angle_sd_rad)
        g = np.full(n, self.gap_sd_m) if self.point_gap_sd_m is None else \
            np.where(np.isnan(self.point_gap_sd_m), self.gap_sd_m, self.point_gap_sd_m)
        return a, g

    def scaled(self, factor: float) -> CalibrationData:
        """The same points with every standard uncertainty multiplied by ``factor`` (a measurement design study)."""
        from dataclasses import replace

        def times(v):
            return None if v is None else v * factor
        return replace(self, angle_sd_rad=self.angle_sd_rad * factor, gap_sd_m=self.gap_sd_m * factor,
                       point_angle_sd_rad=times(self.point_angle_sd_rad), point_gap_sd_m=times(self.point_gap_sd_m))


@dataclass(frozen=True)
class BallFit:
    """One ball's fit: C [m] and Δd [m] with standard uncertainties, their correlation, the residuals; the shared
    magnet offset δ [rad] and ``cov``, the covariance of (C, Δd, δ) (δ's row and column zero when δ is fixed)."""

    name: str
    points: int
    C_m: float
    gap_compensation_m: float
    C_sd_m: float
    gap_compensation_sd_m: float
    correlation: float
    residual_rms_m: float
    chi2_reduced: float | None          # of the whole fit; None with no degree of freedom left to check against
    offset_rad: float = 0.0
    cov: np.ndarray | None = None

    def force_constant_N_m2(self, mass_kg: float, g: float) -> float:
        return self.C_m ** 2 * mass_kg * g

    @property
    def force_constant_rel_sd(self) -> float:
        return 2 * self.C_sd_m / self.C_m

    @property
    def gap_compensation_rel_sd(self) -> float:
        return self.gap_compensation_sd_m / self.gap_compensation_m

    def equilibrium_gap_m(self, theta0_rad: float) -> float:
        """The fitted equilibrium gap with the servo at θ0 [m]: C sin(θ0 + δ) − Δd."""
        return self.C_m * math.sin(theta0_rad + self.offset_rad) - self.gap_compensation_m

    def equilibrium_gap_sd_m(self, theta0_rad: float) -> float:
        """Its standard uncertainty [m], with the fit's correlations of C, Δd and δ (far below either's: the
        points bracket the rest gap, so the fit pins the line there)."""
        a = theta0_rad + self.offset_rad
        grad = np.array([math.sin(a), -1.0, self.C_m * math.cos(a)])
        cov = self.cov if self.cov is not None else np.diag([self.C_sd_m ** 2, self.gap_compensation_sd_m ** 2, 0.0])
        return math.sqrt(max(float(grad @ cov @ grad), 0.0))


@dataclass(frozen=True)
class Calibration:
    """Every ball's fit, the shared magnet offset δ and the calibrated box (relative half-widths, ``theta0_rel``
    the offset's ``coverage`` × standard uncertainty over θ0, capped at the file's own θ0 tolerance)."""

    balls: tuple[BallFit, ...]
    coverage: float
    force_constant_rel: float
    equilibrium_gap_rel: float
    mass_rel: float
    offset_rad: float = 0.0
    offset_sd_rad: float = 0.0
    offset_fitted: bool = False
    theta0_rel: float = 0.0
    chi2_reduced: float | None = None

    def rig(self, rig: Rig) -> Rig:
        """``rig`` with the calibrated force constants, gap compensations, magnet offset and uncertainty box."""
        from dataclasses import replace

        from .rig import Uncertainty
        balls = tuple(replace(b, force_constant_N_m2=f.force_constant_N_m2(b.mass_kg, rig.gravity_m_s2),
                              gap_compensation_m=f.gap_compensation_m) for b, f in zip(rig.balls, self.balls))
        return rig.replace(balls=balls, magnetic_circuit=None, magnet=replace(rig.magnet, offset_rad=self.offset_rad),
                           uncertainty=Uncertainty(mass_rel=self.mass_rel, force_constant_rel=self.force_constant_rel,
                                                   equilibrium_gap_rel=self.equilibrium_gap_rel,
                                                   theta0_rel=self.theta0_rel))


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
    ball, gap, ang, psd_a, psd_g = [], [], [], [], []
    for i, p in enumerate(pts):
        where = f"points[{i}]"
        if not isinstance(p, Mapping):
            raise ParameterError(source, where, "must be a mapping {ball, gap_m, angle_deg}", type(p).__name__)
        for key in p:
            if key not in _POINT:
                raise ParameterError(source, f"{where}.{key}", "is not a key of a point (ball, gap_m, angle_deg, "
                                     "source, angle_sd_deg, gap_sd_m; the unit is in each key's name)",
                                     show_value=False)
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
        psd_a.append(math.nan if p.get("angle_sd_deg") is None else
                     math.radians(_number(source, f"{where}.angle_sd_deg", p["angle_sd_deg"], 0.0, 5.0, unit="deg")))
        psd_g.append(math.nan if p.get("gap_sd_m") is None else
                     _number(source, f"{where}.gap_sd_m", p["gap_sd_m"], 0.0, 1e-3, unit="m"))
    b = np.array(ball)
    g = np.array(gap)
    for j, name in enumerate(rig.ball_names):
        distinct = np.unique(g[b == j]).size
        if distinct < 2:
            raise ParameterError(source, "points", f"need at least 2 points at different gaps for ball {name} "
                                 "(two unknowns: its force constant and gap compensation)",
                                 f"{int(np.sum(b == j))} point(s), {distinct} gap(s)")
    own_a, own_g = np.array(psd_a), np.array(psd_g)
    return CalibrationData(source, math.radians(sd_deg), sd_gap, mass_rel, b, g, np.array(ang),
                           None if np.all(np.isnan(own_a)) else own_a, None if np.all(np.isnan(own_g)) else own_g)


def read_calibration_data(path: str | Path, rig: Rig) -> CalibrationData:
    return parse_calibration_data(read_yaml(path), rig, str(path))


def _solve(b: np.ndarray, th: np.ndarray, s: np.ndarray, sd_th: np.ndarray, sd_s: np.ndarray, n_balls: int,
           prior: tuple[float, float] | None, fixed_offset: float):
    """Weighted least squares of s_i = C_j sin(θ_i + δ) − Δd_j over every point i (ball j = b_i) in the unknowns
    x = (C_1, Δd_1, …, C_N, Δd_N[, δ]); δ is an unknown when ``prior`` = (mean, sd) is given (one more residual,
    (δ − mean)/sd), else it is ``fixed_offset``. Each point's residual has variance σ_s² + (C cos(θ + δ) σ_θ)²,
    its weight fixed at the previous estimate (two passes after an unweighted start at δ = the prior's mean).
    Returns (x, the weighted Jacobian at x, the weighted residuals at x)."""
    from scipy.optimize import least_squares

    N = n_balls
    free = prior is not None
    mean, sd = prior if prior is not None else (fixed_offset, 1.0)
    delta0 = mean
    x = np.empty(2 * N + (1 if free else 0))
    for j in range(N):                                    # the start: each ball's line at δ0 (exact with δ fixed)
        sel = b == j
        A = np.column_stack([np.sin(th[sel] + delta0), -np.ones(int(sel.sum()))])
        x[2 * j:2 * j + 2] = np.linalg.lstsq(A, s[sel], rcond=None)[0]
    if free:
        x[-1] = delta0

    def unpack(x):
        return x[0:2 * N:2][b], x[1:2 * N:2][b], (x[-1] if free else fixed_offset)

    def weighted(x, w):
        C, D, d = unpack(x)
        r = (s - (C * np.sin(th + d) - D)) * w
        return np.append(r, (x[-1] - mean) / sd) if free else r

    def jac(x, w):
        C, D, d = unpack(x)
        J = np.zeros((s.size + (1 if free else 0), x.size))
        rows = np.arange(s.size)
        J[rows, 2 * b] = -np.sin(th + d) * w
        J[rows, 2 * b + 1] = w
        if free:
            J[rows, -1] = -C * np.cos(th + d) * w
            J[-1, -1] = 1.0 / sd
        return J

    for _ in range(2):
        C, _D, d = unpack(x)
        w = 1.0 / np.sqrt(sd_s ** 2 + (C * np.cos(th + d) * sd_th) ** 2)
        if free:
            x = least_squares(weighted, x, jac=jac, args=(w,), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        else:
            for j in range(N):                            # linear: each ball's weighted line
                sel = b == j
                A = np.column_stack([np.sin(th[sel] + d), -np.ones(int(sel.sum()))]) * w[sel, None]
                x[2 * j:2 * j + 2] = np.linalg.lstsq(A, s[sel] * w[sel], rcond=None)[0]
    return x, jac(x, w), weighted(x, w)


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


def calibrate(rig: Rig, data: CalibrationData, coverage: float = 3.0, by_scatter: bool = True,
              fit_offset: bool | None = None) -> Calibration:
    """Fit every ball and the shared magnet offset δ (module docstring) and build the calibrated box; a fit the lift
    law cannot give (C ≤ 0 or Δd ≤ 0) is a :class:`ParameterError` naming the ball. ``by_scatter=False``: the
    covariance from the stated uncertainties alone, never scaled by the points' scatter (a measurement plan at
    another precision). ``fit_offset``: None fits δ when the parameter file gives θ0 a tolerance (its prior), else
    keeps the file's offset; False keeps it; True fits it (refused when the file's θ0 has no tolerance to start
    from)."""
    if not (math.isfinite(coverage) and 0 < coverage <= 10):
        raise ParameterError("api", "coverage", "must be in (0, 10] standard uncertainties", coverage)
    u, th0 = rig.uncertainty, rig.magnet.theta0_rad
    width = u.theta0_rel * th0                         # the file's δ range: offset ± width (uniform)
    if fit_offset is None:
        fit_offset = width > 0
    if fit_offset and not width > 0:
        raise ParameterError(rig.source, "uncertainty.theta0_rel", "must be > 0 to fit the magnet's offset (the "
                             "file's tolerance of θ0 is the fit's prior on it)", u.theta0_rel)
    prior = (rig.magnet.offset_rad, width / math.sqrt(3)) if fit_offset else None
    sd_th, sd_s = data.point_sds()
    N = rig.n_balls
    x, J, r = _solve(data.ball, data.angle_rad, data.gap_m, sd_th, sd_s, N, prior, rig.magnet.offset_rad)
    n_unknown = x.size
    dof = data.ball.size + (1 if fit_offset else 0) - n_unknown
    chi2 = float(r @ r / dof) if dof > 0 else None
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)    # (JᵀJ)⁻¹ without squaring J's condition (σ ≪ 1e-9 m)
    cov = (Vt.T / sv ** 2) @ Vt
    if by_scatter and chi2 is not None and chi2 > 1:
        cov = cov * chi2
    delta = float(x[-1]) if fit_offset else rig.magnet.offset_rad
    delta_sd = math.sqrt(cov[-1, -1]) if fit_offset else 0.0
    fits = []
    for j, name in enumerate(rig.ball_names):
        sel = data.ball == j
        C, D = float(x[2 * j]), float(x[2 * j + 1])
        idx = [2 * j, 2 * j + 1] + ([n_unknown - 1] if fit_offset else [])
        c3 = np.zeros((3, 3))
        c3[:len(idx), :len(idx)] = cov[np.ix_(idx, idx)]
        sdC, sdD = math.sqrt(c3[0, 0]), math.sqrt(c3[1, 1])
        resid = data.gap_m[sel] - (C * np.sin(data.angle_rad[sel] + delta) - D)
        f = BallFit(name=name, points=int(sel.sum()), C_m=C, gap_compensation_m=D, C_sd_m=sdC,
                    gap_compensation_sd_m=sdD, correlation=float(c3[0, 1] / (sdC * sdD)),
                    residual_rms_m=float(np.sqrt(np.mean(resid ** 2))), chi2_reduced=chi2, offset_rad=delta, cov=c3)
        if not (f.C_m > 0 and f.gap_compensation_m > 0):
            raise ParameterError(data.source, "points", f"give ball {name} no rig the lift law allows "
                                 f"(C = {f.C_m:.4g} m, gap compensation {f.gap_compensation_m * 1e3:.4g} mm; both must "
                                 "be > 0): check the units of gap_m and angle_deg and that each point is an "
                                 "equilibrium", show_value=False)
        ball = rig.balls[j]
        eq = f.equilibrium_gap_m(th0)
        if not eq > 0:
            raise ParameterError(data.source, "points", f"give ball {name} no equilibrium at the file's θ0 = "
                                 f"{math.degrees(th0):g}° (its equilibrium gap would be "
                                 f"{eq * 1e3:.4g} mm, fitted gap compensation {f.gap_compensation_m * 1e3:.4g} mm "
                                 f"against the file's {ball.gap_compensation_m * 1e3:.4g} mm): check that each point "
                                 "is an equilibrium of that ball",
                                 show_value=False)
        fits.append(f)
    if fit_offset and not 0 < th0 + delta < math.pi / 2:
        raise ParameterError(data.source, "points", f"give the magnet an offset of {math.degrees(delta):.4g}°, which "
                             f"puts its angle at θ0 outside (0°, 90°): check that each point is an equilibrium",
                             show_value=False)
    return Calibration(balls=tuple(fits), coverage=float(coverage),
                       force_constant_rel=max(coverage * f.force_constant_rel_sd for f in fits),
                       equilibrium_gap_rel=max(coverage * f.equilibrium_gap_sd_m(th0) / f.equilibrium_gap_m(th0)
                                               for f in fits),
                       mass_rel=u.mass_rel if data.mass_rel is None else data.mass_rel,
                       offset_rad=delta, offset_sd_rad=delta_sd, offset_fitted=bool(fit_offset),
                       theta0_rel=min(coverage * delta_sd, width) / th0 if fit_offset else 0.0, chi2_reduced=chi2)
