"""The rig's discrete PD controller, exactly as the real-time hardware runs it.

Needs only numpy: the hardware side must not pull in the optimisation stack.
The nonlinear simulation steps this same class, so what is validated is what
ships (the exported YAML is loaded into it by :mod:`tuner.export`).

Per sample k (period T), for each ball j, with the measured gap y_j[k]::

    z_j[k]  = d_j0 − y_j[k]                                (measured up-positive displacement from the setpoint)
    v_j[k]  = (τ v_j[k−1] + z_j[k] − z_j[k−1]) / (τ + T)    (filtered derivative, backward Euler of s/(τs+1))
    u[k]    = −Σ_j (kp_j (z_j[k] − r_j[k]) + kd_j v_j[k])
    θ_ref   = clip(θ0 + u[k − D], θ_min, θ_max)            (D = computation delay, 0 or 1 sample)

r_j is the ball's reference (up-positive, m). The derivative acts on the
measurement only, so a reference step does not kick the magnet (a derivative of
the error would turn a 2 µm step into a 0.5 rad command spike at these gains);
the closed-loop poles are the same either way. The first sample initialises
z[−1] = z[0] (no derivative kick at start-up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ControllerConfig", "RigController", "DISCRETISATION"]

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

    @property
    def n_balls(self) -> int:
        return len(self.kp_rad_per_m)


class RigController:
    """Vectorised over ``trials`` independent controllers (one per Monte Carlo trial)."""

    def __init__(self, config: ControllerConfig, trials: int = 1):
        self.config = config
        self.trials = int(trials)
        self._kp = np.asarray(config.kp_rad_per_m, float)
        self._kd = np.asarray(config.kd_rad_s_per_m, float)
        self._d0 = np.asarray(config.setpoint_gaps_m, float)
        self.reset()

    def reset(self) -> None:
        n = self.config.n_balls
        self._z_prev = np.zeros((self.trials, n))
        self._v = np.zeros((self.trials, n))
        self._first = True
        self._pending = np.full(self.trials, self.config.theta0_rad)

    def step(self, measured_gaps_m: np.ndarray, reference_m: np.ndarray | None = None) -> np.ndarray:
        """One sample: measured gaps (trials, N) [m] → angle command θ_ref (trials,) [rad]."""
        c = self.config
        y = np.asarray(measured_gaps_m, float).reshape(self.trials, c.n_balls)
        z = self._d0 - y
        if self._first:
            self._z_prev = z.copy()
            self._first = False
        self._v = (c.derivative_filter_s * self._v + (z - self._z_prev)) / (c.derivative_filter_s + c.sample_time_s)
        self._z_prev = z
        e = z if reference_m is None else z - np.asarray(reference_m, float)
        u = -(e @ self._kp + self._v @ self._kd)
        cmd = np.clip(c.theta0_rad + u, *c.angle_limits_rad)
        if c.computation_delay_samples:
            out, self._pending = self._pending, cmd
            return out
        return cmd
