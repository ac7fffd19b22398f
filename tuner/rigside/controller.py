"""The rig's discrete PD controller, exactly as the real-time hardware runs it.

Needs only numpy: the hardware side must not pull in the optimisation stack.
The nonlinear simulation steps this same class, so what is validated is what
ships (the exported YAML is loaded into it by :mod:`tuner.export`).

Per sample k (period T), for each ball j, with the measured gap y_j[k]::

    z_j[k]  = d_j0 − y_j[k]                                (measured up-positive displacement from the setpoint)
    v_j[k]  = (τ v_j[k−1] + z_j[k] − z_j[k−1]) / (τ + T)    (filtered derivative, backward Euler of s/(τs+1))
    ρ_j[k]  = (τ_r ρ_j[k−1] + T r_j[k]) / (τ_r + T)        (reference prefilter 1/(τ_r s + 1), ρ_j[−1] = r_j[0];
                                                           τ_r = 0: ρ_j = r_j)
    u[k]    = −Σ_j (kp_j (z_j[k] − ρ_j[k]) + kd_j v_j[k])  − Q[k]
    Q[k]    = Q[k−1] + T Σ_j ki_j (z_j[k] − ρ_j[k])          (structure ``pid`` only, Q[−1] = 0; ``pd``: Q = 0)
    θ_ref   = clip(θ0 + u[k − D], θ_min, θ_max)            (D = computation delay, 0 or 1 sample)

**Structures.** ``pd`` is the paper's law. ``pid`` adds **one** integrator on the combination Σ_j ki_j (z_j − ρ_j)
of the ball errors: one angle can null one combination of the gaps at DC, and this one is chosen by the integral
gains ki_j [rad/(m·s)] (rad of command per metre-second of error). The integrator does not integrate a sample
whose raw command θ0 + u lies at or beyond an angle limit when its increment would drive the command further
that way (conditional integration: no wind-up while the servo is saturated).

**Trip rule** (the file's ``safety``): the controller trips when a measured gap leaves
the trip window (``gap_window_m`` ∩ ``sensor_range_m``), or when the raw command
θ0 + u[k] lies at or beyond an end of the angle limits for more than
``trip_saturated_samples`` consecutive samples. A trip is latched: from that sample on
the command is 0 rad (no flux through the balls), with no computation delay.

r_j is the ball's reference (up-positive, m). The derivative acts on the
measurement only, so a reference step does not kick the magnet (a derivative of
the error would turn a 2 µm step into a 0.5 rad command spike at these gains);
the closed-loop poles are the same either way. The first sample initialises
z[−1] = z[0] (no derivative kick at start-up). The reference prefilter (``reference_filter_s``,
τ_r) is outside the loop: it leaves the poles alone and spreads a reference step over τ_r, so that
the proportional term's jump kp_j·Δr, which the servo's derivative on the error turns into a speed
kick (kd3/J)·kp_j·Δr, becomes kp_j·Δr·T/(τ_r + T) (docs/survival.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controllaw import TRIP_NONE, law_for, trip_reason

__all__ = ["ControllerConfig", "RigController", "DISCRETISATION", "TRIP_SATURATED_SAMPLES", "config_from_content"]

#: the trip rule's default: more than this many consecutive saturated samples trips the controller
TRIP_SATURATED_SAMPLES = 50

DISCRETISATION = "backward-euler filtered difference: v[k] = (tau*v[k-1] + z[k] - z[k-1]) / (tau + T)"


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the discrete controller needs (SI units, radians)."""

    sample_time_s: float
    kp_rad_per_m: tuple[float, ...]
    kd_rad_s_per_m: tuple[float, ...]
    derivative_filter_s: float
    computation_delay_samples: int
    setpoint_gaps_m: tuple[float, ...]
    theta0_rad: float
    angle_limits_rad: tuple[float, float]
    #: trip when a measured gap leaves [lo, hi] (None: no gap trip)
    trip_gap_window_m: tuple[float, float] | None = None
    #: trip when the command stays saturated for more than this many consecutive samples (None: never)
    trip_saturated_samples: int | None = None
    #: time constant τ_r of the reference prefilter 1/(τ_r s + 1) [s] (0: none)
    reference_filter_s: float = 0.0
    #: the ``pid`` structure's integral gains ki_j [rad/(m·s)], one per ball (None: the PD law)
    integral_gains_rad_per_m_s: tuple[float, ...] | None = None

    @property
    def n_balls(self) -> int:
        return len(self.kp_rad_per_m)

    @property
    def structure(self) -> str:
        """``pd`` or ``pid`` (the law in the module docstring)."""
        return "pd" if self.integral_gains_rad_per_m_s is None else "pid"


def config_from_content(content: dict) -> ControllerConfig:
    """The controller an exported file's content runs (its keys mapped, nothing checked).

    The one reading of a ``tuner-controller`` file into a config, shared by :func:`tuner.export.read_controller`
    (which checks the file first) and the C generator (:mod:`tuner.rigside.codegen`). The trip window is
    ``gap_window_m`` ∩ ``sensor_range_m``; a 1.0 file's trip rule is the 50 samples its text states, a file
    before 1.2 has no reference prefilter (τ_r = 0), and only a 1.3 file carries integral gains.
    """
    b = content["balls"]
    sf = content["safety"]
    gw, sr = sf["gap_window_m"], sf["sensor_range_m"]
    n_sat = sf.get("trip_saturated_samples", TRIP_SATURATED_SAMPLES)
    ki = tuple(float(x["ki_rad_per_m_s"]) for x in b) if content.get("format_version") == 1.3 else None
    lo, hi = (float(x) for x in sf["angle_range_rad"])
    return ControllerConfig(
        integral_gains_rad_per_m_s=ki,
        sample_time_s=float(content["sample_time_s"]),
        kp_rad_per_m=tuple(float(x["kp_rad_per_m"]) for x in b),
        kd_rad_s_per_m=tuple(float(x["kd_rad_s_per_m"]) for x in b),
        derivative_filter_s=float(content["derivative_filter"]["time_constant_s"]),
        reference_filter_s=float((content.get("reference_filter") or {}).get("time_constant_s", 0.0)),
        computation_delay_samples=int(content["servo"]["computation_delay_samples"]),
        setpoint_gaps_m=tuple(float(x["setpoint_gap_m"]) for x in b),
        theta0_rad=float(content["operating_point"]["theta0_rad"]),
        angle_limits_rad=(lo, hi),
        trip_gap_window_m=(max(float(gw[0]), float(sr[0])), min(float(gw[1]), float(sr[1]))),
        trip_saturated_samples=None if n_sat is None else int(n_sat))


class RigController:
    """Vectorised over ``trials`` independent controllers (one per Monte Carlo trial).

    ``kp``, ``kd``, ``ki`` (shape (trials, N)) and ``derivative_filter_s`` (shape (trials,)) optionally
    give every trial its own gains and filter τ (a survival envelope of many designs in one run);
    the rest of ``config`` is shared. Without them every trial runs ``config``'s gains. ``ki`` needs the
    ``pid`` structure in ``config``.
    """

    def __init__(self, config: ControllerConfig, trials: int = 1, *, kp=None, kd=None, derivative_filter_s=None,
                 ki=None):
        self.config = config
        self.trials = int(trials)
        n = config.n_balls
        # ball-major (N, trials), as tuner.rigside.controllaw.pd_law takes them
        kp_ = np.asarray(config.kp_rad_per_m if kp is None else kp, float)
        kd_ = np.asarray(config.kd_rad_s_per_m if kd is None else kd, float)
        self._kp = np.broadcast_to(kp_, (self.trials, n)).T.copy()
        self._kd = np.broadcast_to(kd_, (self.trials, n)).T.copy()
        self._tau = np.broadcast_to(np.asarray(config.derivative_filter_s if derivative_filter_s is None
                                               else derivative_filter_s, float), (self.trials,)).copy()
        self._integral = config.integral_gains_rad_per_m_s is not None
        if ki is not None and not self._integral:
            raise ValueError("per-trial integral gains need the pid structure (config.integral_gains_rad_per_m_s)")
        ki_ = np.asarray(config.integral_gains_rad_per_m_s if ki is None else ki, float) if self._integral \
            else np.zeros(n)
        self._ki = np.broadcast_to(ki_, (self.trials, n)).T.copy()
        self._d0 = np.asarray(config.setpoint_gaps_m, float)
        self.reset()

    def reset(self) -> None:
        n = self.config.n_balls
        self._z_prev = np.zeros((n, self.trials))
        self._r_f = np.zeros((n, self.trials))
        self._v = np.zeros((n, self.trials))
        self._first = True
        self._pending = np.full(self.trials, self.config.theta0_rad)
        self._saturated = np.zeros(self.trials, np.int64)
        self._trip_code = np.zeros(self.trials, np.int64)
        self._q_int = np.zeros(self.trials)
        self._acc = np.zeros((4, self.trials))          # the law's scratch
        self.tripped = np.zeros(self.trials, bool)
        self.trip_reason: list[str | None] = [None] * self.trials

    def step(self, measured_gaps_m: np.ndarray, reference_m: np.ndarray | None = None) -> np.ndarray:
        """One sample: measured gaps (trials, N) [m] → angle command θ_ref (trials,) [rad]."""
        c = self.config
        y = np.asarray(measured_gaps_m, float).reshape(self.trials, c.n_balls)
        ref = np.zeros_like(y) if reference_m is None else np.broadcast_to(np.asarray(reference_m, float), y.shape)
        window = c.trip_gap_window_m if c.trip_gap_window_m is not None else (-np.inf, np.inf)
        trip_n = -1 if c.trip_saturated_samples is None else int(c.trip_saturated_samples)
        out = np.empty(self.trials)
        law_for(self.trials)(np.ascontiguousarray(y.T), np.ascontiguousarray(ref.T), self._d0, self._kp, self._kd,
                             self._tau, float(c.sample_time_s), float(c.theta0_rad), float(c.angle_limits_rad[0]),
                             float(c.angle_limits_rad[1]), float(window[0]), float(window[1]), trip_n,
                             int(c.computation_delay_samples), self._first, self._z_prev, self._v, self._pending,
                             self._saturated, self._trip_code, float(c.reference_filter_s), self._r_f, self._ki,
                             self._integral, self._q_int, out, self._acc)
        self._first = False
        self.sync_trips()
        return out

    def sync_trips(self) -> None:
        """Update ``tripped`` and ``trip_reason`` from the law's trip codes (also after a compiled run)."""
        now = self._trip_code != TRIP_NONE
        for i in np.flatnonzero(now & ~self.tripped):
            self.trip_reason[i] = trip_reason(int(self._trip_code[i]), self.config.trip_saturated_samples)
        self.tripped = now
