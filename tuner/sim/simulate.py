"""Nonlinear closed-loop simulation of the rig, vectorised over Monte Carlo trials.

Plant (per trial, per ball j; z_j up-positive displacement from the setpoint gap d_j0)::

    m_j z̈_j = k_j sin²(θ + δθ) / (Δd_j + d_j0 − z_j)² − m_j g − c_j ż_j + f_j(t)
    J θ̈     = kp3 (θ_ref − θ) + kd3 (θ̇_ref − θ̇)      (or − kd3 θ̇: derivative on the measurement)

θ_ref is held between samples (zero-order hold), so with the derivative on the
error each new sample's jump Δθ_ref gives the impulse kd3·Δθ_ref, i.e. an
instantaneous Δθ̇ = (kd3/J)·Δθ_ref — the exact continuous response to a staircase
reference. The drive's speed limit holds the kicked speed too: ω + (kd3/J)·Δθ_ref is
clipped to ±max_speed at once, before the interval is integrated (clipping it only after the
first RK4 step let the servo run above its limit for one step, a bias that grew with the step).
Between samples the state advances by fixed-step RK4 (``substeps`` per sample). Limits: the
servo speed is clipped to ±max_speed after every step, the torque (continuous part) to
±max_torque, the angle stays inside its limits. δθ is the
trial's offset of the magnetic angle from the servo's (θ0 uncertainty).

The sensor reads each gap, adds the sensor offset of the scenario, and
quantises to its resolution; a reading outside its range means the ball is
**lost**, a gap that reaches zero means it **struck** the yoke, and a controller
that trips (its safety rule, :mod:`tuner.rigside.controller`) has **tripped**: each ends
the trial as a failure. The controller is :class:`tuner.rigside.controller.RigController`,
the same object the exported YAML builds.

A file without a ``sensor`` section is simulated with an ideal sensor (no
quantisation, no range) and the result says so (``SimResult.extras["sensor"]``);
no resolution is invented. The nonlinear design check (:func:`validate_design`)
needs the sensor's resolution for its step and does not run without one.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import limits
from ..errors import TunerInputError
from ..model.plant import equilibrium_gaps
from ..model.plants import PlantSample, nominal_sample, sample_uncertainty
from ..model.rig import Rig
from ..rigside.controller import TRIP_SATURATED_SAMPLES, ControllerConfig, RigController
from .sine import sin_array

__all__ = ["Step", "Start", "ON_STOP", "parse_step", "KINDS", "PlantSample", "nominal_sample", "sample_uncertainty",
           "SimResult", "simulate", "controller_config", "linear_final_displacement", "monte_carlo", "check_samples",
           "settle_band", "check_trials", "settling_metrics"]

KINDS = ("reference", "sensor", "force", "impulse")
DIVERGED = "diverged: the state became NaN or infinite"


def check_samples(duration_s: float, sample_time_s: float, option: str = "--duration") -> int:
    """The number of controller samples of a run; refuse a run beyond ``limits.MAX_SIM_SAMPLES``."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise TunerInputError(option, "duration", "must be > 0 s", duration_s)
    n = duration_s / sample_time_s
    if not n <= limits.MAX_SIM_SAMPLES:
        raise TunerInputError(option, "duration", f"must be at most {limits.MAX_SIM_SAMPLES} samples of "
                              f"{sample_time_s:g} s, i.e. {limits.MAX_SIM_SAMPLES * sample_time_s:g} s (the limit of "
                              "one run)", duration_s)
    n = int(round(n))
    if n < 2:
        raise TunerInputError(option, "duration", f"must be at least 2 samples of {sample_time_s:g} s",
                              duration_s)
    return n


@dataclass(frozen=True)
class Step:
    """A disturbance at ``time_s``: reference or sensor offset [m, up-positive], force [N, up], impulse [N·s, up]."""

    kind: str
    ball: int
    value: float
    time_s: float = 0.05
    trial: int | None = None      # None: every trial; else only that trial of a vectorised run


@dataclass(frozen=True)
class Start:
    """A lift-off start: every ball at rest on its mechanical stop, the controller engaged at t = 0.

    ``stop_gaps_m`` (N,) or (trials, N): the gap at which each ball rests on its stop [m] (the stop is there for
    the whole run: a ball that falls lands on it, inelastically, and lies there while the lift is below its
    weight); ``theta_rad``: the servo's angle at rest at t = 0 (None: θ0, the servo holding the operating angle).
    A trial whose ball still (or again) touches its stop in the last 10 % of the run has failed: it did not lift
    off, or fell back (``"on its stop: BALL"``)."""

    stop_gaps_m: np.ndarray
    theta_rad: float | None = None


ON_STOP = "on its stop"


def _apply_start(start: Start | None, config: ControllerConfig, z: np.ndarray, th: np.ndarray,
                 th_ref: np.ndarray) -> np.ndarray:
    """The start's initial state into ``z``, ``th``, ``th_ref`` (in place); returns each ball's floor z_stop
    (trials, N) [m] (−inf: no stop, the run as without a start)."""
    if start is None:
        return np.full(z.shape, -np.inf)
    gaps = np.broadcast_to(np.asarray(start.stop_gaps_m, float), z.shape)
    if not (np.all(np.isfinite(gaps)) and np.all(gaps > 0)):
        raise TunerInputError("--stop-gaps", "stop_gaps_m", "must be finite gaps > 0 m", gaps.tolist())
    theta = config.theta0_rad if start.theta_rad is None else float(start.theta_rad)
    lo, hi = config.angle_limits_rad
    if not (math.isfinite(theta) and lo <= theta <= hi):
        raise TunerInputError("--start-angle", "start_angle", "must be within the servo's angle limits "
                              f"[{math.degrees(lo):g}°, {math.degrees(hi):g}°]", math.degrees(theta))
    z_stop = np.asarray(config.setpoint_gaps_m, float)[None, :] - gaps
    z[...] = z_stop
    th[...] = theta
    th_ref[...] = theta
    return np.ascontiguousarray(z_stop)


def _on_stops(z: np.ndarray, v: np.ndarray, z_stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A ball below its stop lands on it: z ← z_stop, ż ← 0 (selects, as the compiled kernel's)."""
    below = z < z_stop
    return np.where(below, z_stop, z), np.where(below, 0.0, v)


def _resting_on_stops(rig: Rig, z_stop: np.ndarray, tail_lo: np.ndarray, alive: np.ndarray, failure: list,
                      fail_t: np.ndarray, t_end: float) -> None:
    """A live trial with a ball on its stop in the last 10 % of the run fails (``ON_STOP``), at ``t_end``."""
    resting = alive[:, None] & (tail_lo <= z_stop)
    for idx in np.flatnonzero(resting.any(axis=1)):
        failure[idx] = f"{ON_STOP}: {rig.ball_names[int(np.argmax(resting[idx]))]}"
        fail_t[idx] = t_end
    alive &= ~resting.any(axis=1)


def _apply_steps(pending: list, t: float, ref, n_off, f_ext, v, m) -> None:
    """The disturbances due at ``t`` (popped from the sorted ``pending``), in place."""
    while pending and pending[0].time_s <= t + 1e-12:
        s = pending.pop(0)
        rows = slice(None) if s.trial is None else slice(s.trial, s.trial + 1)
        if s.kind == "reference":
            ref[rows, s.ball] += s.value
        elif s.kind == "sensor":
            n_off[rows, s.ball] += s.value
        elif s.kind == "force":
            f_ext[rows, s.ball] += s.value
        else:  # impulse: momentum change
            v[rows, s.ball] += s.value / m[rows, s.ball]


def parse_step(text: str, rig: Rig, time_s: float = 0.05) -> Step:
    """Parse ``KIND:BALL:VALUE`` (VALUE in SI: m for reference/sensor, N for force, N·s for impulse)."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise TunerInputError("--step", "step", "must be KIND:BALL:VALUE, e.g. reference:left:6e-5", text)
    kind, ball, value = (p.strip() for p in parts)
    if kind not in KINDS:
        raise TunerInputError("--step", "step kind", f"must be one of {', '.join(KINDS)}", kind)
    if ball not in rig.ball_names:
        raise TunerInputError("--step", "step ball", f"must be a ball of rig {rig.name} ({', '.join(rig.ball_names)})",
                              ball)
    try:
        v = float(value)
    except ValueError:
        raise TunerInputError("--step", "step value", "must be a number in SI units (m, N or N·s)", value) from None
    if not math.isfinite(v):
        raise TunerInputError("--step", "step value", "must be finite", value)
    return Step(kind, rig.ball_names.index(ball), v, time_s)


def _record(i: int, into: tuple[np.ndarray | None, ...], values: tuple) -> None:
    """Sample i of trial 0 into the recorded arrays (each None when the run records nothing)."""
    for arr, val in zip(into, values):
        if arr is not None:
            arr[i] = val


def _scaled(progress: Callable[[float], None] | None, done: float, frac: float) -> Callable[[float], None] | None:
    """``progress`` for one chunk: its fraction x of the chunk as done + frac·x of the whole."""
    if progress is None:
        return None
    return lambda x: progress(done + frac * x)


def controller_config(rig: Rig, gains, *, sample_time_s: float | None = None) -> ControllerConfig:
    """The discrete controller for ``gains`` on ``rig``: setpoints at the true equilibrium of θ0."""
    ctl = rig.controller
    if sample_time_s:
        T = sample_time_s
    elif ctl is not None:
        T = ctl.sample_time_s
    else:
        raise TunerInputError(rig.source, "controller", "is required for simulation (sample time, derivative filter)",
                              show_value=False)
    limits = rig.servo.angle_limits_rad if rig.servo is not None and rig.servo.angle_limits_rad \
        else rig.magnet.angle_range_rad
    window = None if rig.sensor is None else (max(0.0, float(rig.sensor.range_m[0])), float(rig.sensor.range_m[1]))
    return ControllerConfig(sample_time_s=T, kp_rad_per_m=tuple(gains.kp), kd_rad_s_per_m=tuple(gains.kd),
                            derivative_filter_s=ctl.derivative_filter_s if ctl else 0.0,
                            computation_delay_samples=ctl.computation_delay_samples if ctl else 0,
                            setpoint_gaps_m=tuple(float(x) for x in equilibrium_gaps(rig)),
                            theta0_rad=rig.magnet.theta0_rad,
                            angle_limits_rad=(float(limits[0]), float(limits[1])),
                            trip_gap_window_m=window, trip_saturated_samples=TRIP_SATURATED_SAMPLES,
                            reference_filter_s=ctl.reference_filter_s if ctl else 0.0,
                            integral_gains_rad_per_m_s=_integral(rig))


def _integral(rig: Rig):
    from ..model.closed_loop import integral_gains
    ki = integral_gains(rig)
    return None if ki is None else tuple(float(x) for x in ki)


@dataclass
class SimResult:
    """Outcome of a simulation of ``trials`` rigs (traces only when recorded)."""

    levitated: np.ndarray                 # (trials,) bool
    failure: list                         # per trial: None, "struck yoke: <ball>", "lost: <ball> left the sensor
    #                                       range" or "diverged: ..." (the state became NaN or infinite)
    failure_time_s: np.ndarray
    final_displacement_m: np.ndarray      # (trials, N), mean over the last 10 % of the run
    max_angle_excursion_rad: np.ndarray   # (trials,)
    max_speed_rad_s: np.ndarray
    saturation_time_s: np.ndarray
    max_displacement_m: np.ndarray        # (trials,) largest |z| of any ball
    final_speed_m_s: np.ndarray           # (trials,) largest |ż| over the last 10 %
    final_span_m: np.ndarray              # (trials,) largest (max − min) of any ball's z over the last 10 %
    t: np.ndarray | None = None           # (samples,) the sample instants k·T [s]
    z: np.ndarray | None = None           # (samples, N) displacement of trial 0 [m] at the end of sample k (t + T)
    theta_ref: np.ndarray | None = None   # (samples,) [rad]
    theta: np.ndarray | None = None
    extras: dict = field(default_factory=dict)

    def history(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, z, theta_ref) of trial 0; ValueError when the run kept no history (``record=False``)."""
        if self.t is None or self.z is None or self.theta_ref is None:
            raise ValueError("this simulation kept no time history (run it with record=True)")
        return self.t, self.z, self.theta_ref


def simulate(rig: Rig, config: ControllerConfig, *, steps: Sequence[Step] = (), duration_s: float = 1.0,
             plant: PlantSample | None = None, record: bool = True, substeps: int = 2, quantise: bool = True,
             progress: Callable[[float], None] | None = None, controller: RigController | None = None,
             engine: str = "auto", start: Start | None = None) -> SimResult:
    """Run the nonlinear closed loop with the rig-side controller (see the module docstring).

    Parameters
    ----------
    rig : Rig
        The parameter file (plant, servo limits, sensor range and resolution [m]).
    config : ControllerConfig
        The discrete controller, e.g. :func:`controller_config` or an exported file's.
    steps : sequence of Step
        Disturbances: reference or sensor offset [m, up-positive], force [N, up], impulse [N·s, up].
    duration_s : float
        Simulated time [s].
    plant : PlantSample, optional
        One rig per trial (default: the nominal rig, one trial).
    record : bool
        Keep the time histories (``t``, ``z``, ``theta_ref``, …).
    substeps : int
        Integration steps per controller sample.
    quantise : bool
        Quantise the measurement to the sensor's resolution.
    progress : callable, optional
        ``progress(fraction)`` as the run advances.
    controller : RigController, optional
        A controller instance to run (default: built from ``config``).
    engine : {"auto", "numba", "numpy"}
        ``"numpy"`` runs the loop below (the reference), ``"numba"`` the same loop compiled
        (:mod:`tuner.sim.simkernel`, the trials spread over the cores), ``"auto"`` numba when it
        imports, the controller is a plain :class:`RigController`, and the kernel is compiled already
        (in this process or numba's disk cache) or the run is large enough to pay for compiling it
        (``AUTO_COMPILE_TRIAL_SAMPLES``). The result is the same either way.
    start : Start, optional
        A lift-off from the mechanical stops (default: every ball at its setpoint, the magnet at θ0).

    Returns
    -------
    SimResult
        Per trial: levitated, failure and its time [s], final displacement [m], peak angle
        excursion [rad], peak speed [rad/s], servo saturation time [s]; the histories when recorded.
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise TunerInputError("--duration", "duration", "must be > 0 s", duration_s)
    if rig.servo is None:
        raise TunerInputError(rig.source, "servo", "is required for the nonlinear simulation (the rig's actuator)",
                              show_value=False)
    T = config.sample_time_s
    if not (math.isfinite(T) and T > 0):
        raise TunerInputError("controller", "sample_time_s", "must be > 0", T)
    P = plant or nominal_sample(rig)
    M, N = P.mass_kg.shape
    g = rig.gravity_m_s2
    sv = rig.servo
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    on_error = sv.derivative_on == "error"
    wmax = sv.max_speed_rad_s or np.inf
    tmax = sv.max_torque_N_m or np.inf
    th_lo, th_hi = sv.angle_limits_rad or rig.magnet.angle_range_rad
    sensor = rig.sensor
    res_q = sensor.resolution_m if (sensor is not None and quantise) else 0.0
    s_lo, s_hi = sensor.range_m if sensor is not None else (0.0, np.inf)
    d0 = np.asarray(config.setpoint_gaps_m, float)[None, :]
    m, k, dd, c = P.mass_kg, P.force_constant_N_m2, P.gap_compensation_m, P.damping_N_s_per_m
    off = P.theta_offset_rad

    n_samples = check_samples(duration_s, T)
    ctl = controller or RigController(config, trials=M)
    h = T / substeps
    # state
    z = np.zeros((M, N))
    v = np.zeros((M, N))
    th = np.full(M, config.theta0_rad)
    om = np.zeros(M)
    th_ref = np.full(M, config.theta0_rad)
    alive = np.ones(M, bool)
    failure: list[str | None] = [None] * M
    fail_t = np.full(M, np.nan)
    ref = np.zeros((M, N))
    n_off = np.zeros((M, N))
    f_ext = np.zeros((M, N))
    max_exc = np.zeros(M)
    max_w = np.zeros(M)
    sat = np.zeros(M)
    max_z = np.zeros(M)
    tail_from = int(0.9 * n_samples)
    tail_sum = np.zeros((M, N))
    tail_n = 0
    tail_v = np.zeros(M)
    tail_lo = np.full((M, N), np.inf)
    tail_hi = np.full((M, N), -np.inf)
    # first time each limit was reached (survival's bound_by) and the command's statistics at rest
    first_speed = np.full(M, np.nan)
    first_angle = np.full(M, np.nan)
    first_cmd = np.full(M, np.nan)
    cmd_lo, cmd_hi = config.angle_limits_rad
    tail_tr = np.zeros(M)
    tail_tr2 = np.zeros(M)
    tail_tr_lo = np.full(M, np.inf)
    tail_tr_hi = np.full(M, -np.inf)
    rec_z = np.empty((n_samples, N)) if record else None
    rec_tr = np.empty(n_samples) if record else None
    rec_th = np.empty(n_samples) if record else None
    z_stop = _apply_start(start, config, z, th, th_ref)
    pending = sorted(steps, key=lambda s: s.time_s)
    compiled = _use_compiled(engine, ctl, pending, M, N, n_samples)

    def deriv(z_, v_, th_, om_):
        gap = dd + d0 - z_
        lift = k * sin_array(th_ + off)[:, None] ** 2 / gap ** 2
        a = (lift - m * g - c * v_ + f_ext) / m
        torque = np.clip(kp3 * (th_ref - th_) - kd3 * om_, -tmax, tmax)
        return v_, a, om_, torque / J

    every = max(1, n_samples // 100)

    def diverge(t):
        """End every live trial whose state is no longer finite (a failure, never a levitation)."""
        finite = np.isfinite(z).all(axis=1) & np.isfinite(v).all(axis=1) & np.isfinite(th) & np.isfinite(om)
        bad = alive & ~finite
        for idx in np.flatnonzero(bad):
            failure[idx] = DIVERGED
            fail_t[idx] = t
        alive[bad] = False

    if compiled:      # the loop below, compiled: advances every array of the loop in place
        from .simkernel import run_compiled
        tail_n = run_compiled(
            ctl, pending, n_samples=n_samples, T=T, h=h, substeps=substeps, g=g, J=J, kp3=kp3, kd3=kd3,
            on_error=on_error, wmax=wmax, tmax=tmax, th_lo=th_lo, th_hi=th_hi, res_q=res_q, s_lo=s_lo, s_hi=s_hi,
            d0=d0, m=m, k=k, dd=dd, c=c, off=off, tail_from=tail_from, record=record, progress=progress,
            every=every, ball_names=rig.ball_names, failure=failure, fail_t=fail_t, diverged_text=DIVERGED, state=dict(
                z=z, v=v, z_stop=z_stop, th=th, om=om, th_ref=th_ref, alive=alive, ref=ref, n_off=n_off, f_ext=f_ext,
                max_exc=max_exc, max_w=max_w, sat=sat, max_z=max_z, tail_sum=tail_sum, tail_v=tail_v,
                tail_lo=tail_lo, tail_hi=tail_hi, first_speed=first_speed, first_angle=first_angle,
                first_cmd=first_cmd, tail_tr=tail_tr, tail_tr2=tail_tr2, tail_tr_lo=tail_tr_lo,
                tail_tr_hi=tail_tr_hi, rec_z=rec_z, rec_tr=rec_tr, rec_th=rec_th))
    # overflow and NaN are expected when a run blows up: they become the verdict "diverged", not warnings
    with np.errstate(all="ignore"):
        for i in range(0 if compiled else n_samples):
            t = i * T
            _apply_steps(pending, t, ref, n_off, f_ext, v, m)
            diverge(t)
            gap = d0 - z
            y = gap - n_off                        # an up-positive offset n on z reads as a smaller gap
            if res_q:
                y = np.round(y / res_q) * res_q
            struck = alive & np.any(gap <= 0, axis=1)
            lost = alive & ~struck & np.any((y < s_lo) | (y > s_hi), axis=1)
            for idx in np.flatnonzero(struck | lost):
                j = int(np.argmax(gap[idx] <= 0)) if struck[idx] else int(np.argmax((y[idx] < s_lo) | (y[idx] > s_hi)))
                failure[idx] = (f"struck yoke: {rig.ball_names[j]}" if struck[idx]
                                else f"lost: {rig.ball_names[j]} left the sensor range")
                fail_t[idx] = t
            alive &= ~(struck | lost)
            new_ref = ctl.step(y, ref)
            tripped = alive & getattr(ctl, "tripped", np.zeros(M, bool))
            for idx in np.flatnonzero(tripped):
                failure[idx] = f"tripped: {ctl.trip_reason[idx]}"
                fail_t[idx] = t
            alive &= ~tripped
            if on_error:                           # the kick, at once inside the drive's speed limit
                om = np.clip(om + (kd3 / J) * (new_ref - th_ref) * alive, -wmax, wmax)
            th_ref = np.where(alive, new_ref, th_ref)
            for _ in range(substeps):
                k1 = deriv(z, v, th, om)
                k2 = deriv(z + 0.5 * h * k1[0], v + 0.5 * h * k1[1], th + 0.5 * h * k1[2], om + 0.5 * h * k1[3])
                k3 = deriv(z + 0.5 * h * k2[0], v + 0.5 * h * k2[1], th + 0.5 * h * k2[2], om + 0.5 * h * k2[3])
                k4 = deriv(z + h * k3[0], v + h * k3[1], th + h * k3[2], om + h * k3[3])
                a_ = alive[:, None]
                zn, vn = _on_stops(z + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
                                   v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), z_stop)
                z, v = np.where(a_, zn, z), np.where(a_, vn, v)
                th = np.where(alive, th + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]), th)
                om = np.where(alive, om + h / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3]), om)
                om = np.clip(om, -wmax, wmax)
                hit = (th < th_lo) | (th > th_hi)
                th = np.clip(th, th_lo, th_hi)
                om = np.where(hit, 0.0, om)
            saturated = (np.abs(om) >= wmax * (1 - 1e-9)) | (th <= th_lo) | (th >= th_hi)
            sat += saturated * alive * T
            first_speed = np.where(np.isnan(first_speed) & alive & (np.abs(om) >= wmax * (1 - 1e-9)), t, first_speed)
            first_angle = np.where(np.isnan(first_angle) & alive & ((th <= th_lo) | (th >= th_hi)), t, first_angle)
            first_cmd = np.where(np.isnan(first_cmd) & alive & ((th_ref <= cmd_lo) | (th_ref >= cmd_hi)), t,
                                 first_cmd)
            max_exc = np.maximum(max_exc, np.abs(th - config.theta0_rad) * alive)
            max_w = np.maximum(max_w, np.abs(om) * alive)
            max_z = np.maximum(max_z, np.max(np.abs(z), axis=1) * alive)
            if i >= tail_from:
                tail_sum += z
                tail_n += 1
                tail_v = np.maximum(tail_v, np.max(np.abs(v), axis=1))
                tail_lo = np.minimum(tail_lo, z)
                tail_hi = np.maximum(tail_hi, z)
                tail_tr += th_ref
                tail_tr2 += th_ref ** 2
                tail_tr_lo = np.minimum(tail_tr_lo, th_ref)
                tail_tr_hi = np.maximum(tail_tr_hi, th_ref)
            if record:
                _record(i, (rec_z, rec_tr, rec_th), (z[0], th_ref[0], th[0]))
            if progress is not None and (i % every == 0 or i == n_samples - 1):
                progress((i + 1) / n_samples)
        diverge(n_samples * T)
        _resting_on_stops(rig, z_stop, tail_lo, alive, failure, fail_t, n_samples * T)
        final = tail_sum / max(tail_n, 1)
        tr_mean = tail_tr / max(tail_n, 1)
        extras = {"first_speed_limit_s": first_speed, "first_angle_limit_s": first_angle,
                  "first_command_limit_s": first_cmd, "final_span_per_ball_m": tail_hi - tail_lo,
                  "command_rms_at_end_rad": np.sqrt(np.maximum(tail_tr2 / max(tail_n, 1) - tr_mean ** 2, 0.0)),
                  "command_span_at_end_rad": tail_tr_hi - tail_tr_lo}
    return SimResult(levitated=alive.copy(), failure=failure, failure_time_s=fail_t, final_displacement_m=final,
                     max_angle_excursion_rad=max_exc, max_speed_rad_s=max_w, saturation_time_s=sat,
                     max_displacement_m=max_z, final_speed_m_s=tail_v,
                     final_span_m=np.max(tail_hi - tail_lo, axis=1),
                     t=np.arange(n_samples) * T if record else None, z=rec_z, theta_ref=rec_tr, theta=rec_th,
                     extras={**extras, "sensor": ("ideal: the file has no sensor section (no quantisation, no range)"
                                        if sensor is None else
                                        f"quantised to {sensor.resolution_m:g} m" if res_q else
                                        "not quantised (quantise=False)")})


ENGINES = ("auto", "numba", "numpy")
#: "auto" compiles the kernel (once per install: about 17 s) only for a run at least this large
#: [trial-samples]; a smaller run uses the compiled kernel only when it is already compiled or cached
AUTO_COMPILE_TRIAL_SAMPLES = 1_000_000


def _use_compiled(engine: str, ctl, steps, trials: int, n_balls: int, n_samples: int) -> bool:
    """Whether simulate() runs the compiled loop (its docstring)."""
    if engine not in ENGINES:
        raise TunerInputError("api", "engine", f"must be one of {', '.join(ENGINES)}", engine)
    if engine == "numpy":
        return False
    why = None
    if type(ctl) is not RigController:
        why = f"the controller is a {type(ctl).__name__}, not a RigController (only its law is compiled)"
    elif not all(0 <= s.ball < n_balls and (s.trial is None or 0 <= s.trial < trials) for s in steps):
        why = "a step names a ball or trial outside the run"
    else:
        try:
            from . import simkernel
        except ImportError as e:
            why = f"numba is not available ({e})"
    if why and engine == "numba":
        raise TunerInputError("api", "engine", f"numba cannot run this simulation: {why}", engine)
    if why:
        return False
    return engine == "numba" or trials * n_samples >= AUTO_COMPILE_TRIAL_SAMPLES or simkernel.kernel_ready()


def linear_final_displacement(lin, gains, steps: Sequence[Step]) -> np.ndarray:
    """Steady-state displacement [m] of each ball predicted by the linear model for the steps.

    At rest a_j z_j + b_j u + f_j/m_j = 0 and u = −Σ kp_i (z_i − r_i + n_i); solved as N + 1
    linear equations (damping, servo and derivative terms vanish at DC; impulses leave no offset).
    """
    N = lin.n_balls
    r, n, f = np.zeros(N), np.zeros(N), np.zeros(N)
    for s in steps:
        {"reference": r, "sensor": n, "force": f}.get(s.kind, np.zeros(N))[s.ball] += s.value
    kp = np.asarray(gains.kp)
    masses = np.array([b.mass_kg for b in lin.rig.balls])
    A = np.zeros((N + 1, N + 1))
    rhs = np.zeros(N + 1)
    for j in range(N):
        A[j, j] = lin.a[j]
        A[j, N] = lin.b[j]
    A[N, :N] = kp
    A[N, N] = 1.0
    with np.errstate(all="ignore"):     # an absurd step gives a non-finite prediction (reported as null), no warning
        rhs[N] = float(np.dot(kp, r - n))
        for j in range(N):
            rhs[j] = -f[j] / masses[j]
        if not np.all(np.isfinite(rhs)):
            return np.full(N, np.nan)
        return np.linalg.solve(A, rhs)[:N]


def settling_metrics(t: np.ndarray, z: np.ndarray, final: np.ndarray, t0: float, resolution: float) -> dict:
    """Settling time (2 % band of each ball's change, at least 2 sensor steps) and overshoot after t0."""
    mask = t >= t0
    tt, zz = t[mask], z[mask]
    settle, overshoot = 0.0, []
    for j in range(z.shape[1]):
        change = final[j] - zz[0, j]
        band = max(0.02 * abs(change), 2 * resolution, 1e-9)
        outside = np.flatnonzero(np.abs(zz[:, j] - final[j]) > band)
        settle = max(settle, (tt[outside[-1]] - t0 + (tt[1] - tt[0])) if outside.size else 0.0)
        if abs(change) > 2 * resolution:
            peak = np.max((zz[:, j] - zz[0, j]) * np.sign(change))
            overshoot.append(max(0.0, (peak - abs(change)) / abs(change) * 100))
        else:
            overshoot.append(0.0)
    return {"settling_time_s": settle, "overshoot_percent": overshoot}


def check_trials(trials: int, duration_s: float, sample_time_s: float) -> None:
    """Refuse a Monte Carlo run beyond ``limits.MAX_TRIALS`` trials or ``limits.MAX_TRIAL_SAMPLES`` trial-samples."""
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)):
        raise TunerInputError("--trials", "trials", "must be an integer", trials)
    if trials < 1:
        raise TunerInputError("--trials", "trials", "must be >= 1", trials)
    if trials > limits.MAX_TRIALS:
        raise TunerInputError("--trials", "trials", f"must be at most {limits.MAX_TRIALS}", trials)
    n = check_samples(duration_s, sample_time_s)
    if trials * n > limits.MAX_TRIAL_SAMPLES:
        raise TunerInputError("--trials", "trials", f"times the {n} samples of each run must be at most "
                              f"{limits.MAX_TRIAL_SAMPLES:.0e} (at most {limits.MAX_TRIAL_SAMPLES // n} trials of "
                              f"{duration_s:g} s)", trials)


def monte_carlo(rig: Rig, config: ControllerConfig, trials: int, seed: int = 0, *, steps: Sequence[Step] = (),
                duration_s: float = 1.0, chunk: int = 1000, progress: Callable[[float], None] | None = None,
                start: Start | None = None) -> dict:
    """Levitated fraction over ``trials`` rigs drawn from the uncertainty box (vectorised, in chunks).

    Parameters
    ----------
    rig : Rig
        The parameter file; its ``uncertainty`` section gives the box.
    config : ControllerConfig
        The discrete controller.
    trials, seed : int
        Number of rigs drawn, and the seed of the draws.
    steps : sequence of Step
        Disturbances of every trial (see :func:`simulate`).
    duration_s : float
        Simulated time of each trial [s].
    chunk : int
        Trials per vectorised run (memory bound).
    progress : callable, optional
        ``progress(fraction)``.
    start : Start, optional
        Every trial's start (:func:`simulate`): the lift-off from the stops (the same stops on every rig).

    Returns
    -------
    dict
        ``levitated_fraction``, ``levitated``, ``failures`` (count per reason), ``worst_trial``, and
        ``certificate`` (:func:`tuner.sim.certificate.certificate`: the fraction's 95 % Clopper–Pearson
        interval, and the scenario bound on P(fail) when every rig levitated).
    """
    check_trials(trials, duration_s, config.sample_time_s)
    P = sample_uncertainty(rig, trials, seed)
    lev = np.zeros(trials, bool)
    fails, worst = [], None
    max_z = np.zeros(trials)
    for s in range(0, trials, chunk):
        sl = slice(s, min(trials, s + chunk))
        part = PlantSample(P.mass_kg[sl], P.force_constant_N_m2[sl], P.gap_compensation_m[sl],
                           P.damping_N_s_per_m[sl], P.theta_offset_rad[sl])
        done = s / trials
        frac = (sl.stop - sl.start) / trials
        r = simulate(rig, config, steps=steps, duration_s=duration_s, plant=part, record=False,
                     progress=_scaled(progress, done, frac), start=start)
        ok = r.levitated & (r.final_span_m <= settle_band(rig))
        lev[sl] = ok
        fails += [f or ("still moving at the end" if not o else None) for f, o in zip(r.failure, ok)]
        max_z[sl] = np.where(r.levitated, r.max_displacement_m, np.inf)
    w = int(np.argmax(max_z))
    worst = {"trial": w, "levitated": bool(lev[w]), "failure": fails[w],
             "max_displacement_m": None if not np.isfinite(max_z[w]) else float(max_z[w]),
             "mass_kg": P.mass_kg[w].tolist(), "force_constant_N_m2": P.force_constant_N_m2[w].tolist(),
             "gap_compensation_m": P.gap_compensation_m[w].tolist(), "theta_offset_rad": float(P.theta_offset_rad[w])}
    reasons: dict = {}
    for f in fails:
        if f:
            key = f.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    from .certificate import certificate
    return {"trials": trials, "seed": seed, "levitated_fraction": float(lev.mean()), "levitated": int(lev.sum()),
            "failures": reasons, "worst_trial": worst, "certificate": certificate(int(lev.sum()), trials)}


def settle_band(rig: Rig) -> float:
    """At rest means every ball's z spans at most this band [m] over the last 10 % of a run.

    Quantisation keeps a PD loop in a limit cycle whose amplitude is about the static
    sensitivity times the resolution (tens of µm on the paper's rig), so the band is 5 % of
    the smallest equilibrium gap, and at least 10 sensor resolutions.
    """
    res = rig.sensor.resolution_m if rig.sensor else 0.0      # no sensor: no resolution to widen the band
    return max(10 * res, 0.05 * float(np.min(equilibrium_gaps(rig))))
