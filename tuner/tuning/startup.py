"""The start-up bound with the servo's speed limit: a linear programme over angle trajectories (CVXPY, Clarabel).

:mod:`tuner.analysis.startup` proves, for any command θ(t) at all, the point X each ball must reach on its way
from the setpoints to levitation. A real servo cannot move the magnet arbitrarily fast: its speed is limited
(``servo.max_speed_rpm``) and its angle stays in the angle range. This module finds the smallest fraction of
its window that some angle trajectory with |θ̇| ≤ ω_max, θ inside the range, keeps every ball in, over the
first ``horizon_s`` of the run, for the same linearised rig (about its equilibrium nearest the setpoints, θ*):

    minimise t  subject to  x[k+1] = A_h x[k] + B_h u[k],  |u[k]| ≤ ω_max,  θ_min ≤ θ[k] ≤ θ_max,
                             t·lo_j ≤ z_j[k] ≤ t·hi_j,     x[0] = the start (balls at the setpoints, at rest)

with the state [z_j, ż_j …, Δθ] (the magnet from θ*; it starts at θ0 + δθ − θ*, the servo at θ0) and the
input u = θ̇ held over steps of ``step_s`` (exact discretisation).
What it leaves out only makes the value smaller (the servo's inertia and loop, the controller's delay and
sampling, the sensor, everything after ``horizon_s``), so t ≥ 1 proves that no controller holds that rig from
this start — up to the discretisation of θ̇ (a restriction: the value converges from above as the step
shrinks; ``step_s`` and ``step_s/2`` are compared in the tests) and the linearised lift law. Below 1 it is a
necessary condition only.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..analysis.startup import start_bound
from ..model.rig import Rig

__all__ = ["SpeedBound", "speed_limited_bound", "HORIZON_S", "STEP_S", "CAP"]

#: the horizon of the programme [s]: several times the 1/p ≈ 15 ms over which the analytic bound averages
HORIZON_S = 0.3
#: the step of the angle speed's hold [s]
STEP_S = 1e-3
#: the largest window fraction the programme looks for: beyond it the balls run away exponentially and the
#: values lose their conditioning, so the programme asks only whether a trajectory within CAP × the window exists
#: (infeasible: the solver's certificate says none does, and the fraction is reported as inf)
CAP = 1.5


@dataclass(frozen=True)
class SpeedBound:
    """Per rig: ``fraction`` the smallest window fraction found (inf: none within ``CAP`` × the window, with the
    solver's certificate; NaN: the solver gave no answer), ``status`` the solver's status, ``peak_m`` (N,) each
    ball's largest |z| on that trajectory."""

    fraction: np.ndarray
    status: tuple[str, ...]
    peak_m: np.ndarray
    horizon_s: float
    step_s: float
    max_speed_rad_s: float

    @property
    def impossible(self) -> np.ndarray:
        """(P,) bool: no trajectory within the speed limit keeps the balls in their windows (a NaN is not)."""
        return self.fraction >= 1.0

    @property
    def unanswered(self) -> int:
        return int(np.sum(np.isnan(self.fraction)))


def _one(A: np.ndarray, B: np.ndarray, x0: np.ndarray, window: np.ndarray, zE: np.ndarray, servo_at_eq: float,
         th_range: tuple[float, float], wmax: float, K: int) -> tuple[str, float, np.ndarray]:
    import cvxpy as cp

    n = A.shape[0]
    N = (n - 1) // 2
    # scaled variables (mm, 10 mm/s, 10 mrad) keep the interior-point iterations well conditioned
    s = np.ones(n)
    s[0:2 * N:2] = 1e-3
    s[1:2 * N:2] = 1e-2
    s[n - 1] = 1e-2
    As = A * s[None, :] / s[:, None]
    Bs = B / s
    X = cp.Variable((n, K + 1))
    U = cp.Variable(K)
    t = cp.Variable()
    theta = X[n - 1, :] * s[n - 1] + servo_at_eq      # the servo's angle: Δθ of the state from θ* − δθ
    cons = [X[:, 0] == x0 / s, X[:, 1:] == As @ X[:, :-1] + Bs[:, None] @ U[None, :],
            cp.abs(U) <= wmax, theta >= th_range[0], theta <= th_range[1], t <= CAP]
    for j in range(N):
        z = X[2 * j, :] * s[2 * j] + zE[j]
        cons += [z <= t * window[j, 1], z >= t * window[j, 0]]
    prob = cp.Problem(cp.Minimize(t), cons)
    try:
        with warnings.catch_warnings():          # an inaccurate solve is recorded in the status instead
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver="CLARABEL")
    except cp.error.SolverError:
        return "solver_error", math.nan, np.full(N, math.nan)
    if prob.status == "infeasible":
        return "infeasible", math.inf, np.full(N, math.nan)
    if prob.status not in ("optimal", "optimal_inaccurate") or t.value is None:
        return str(prob.status), math.nan, np.full(N, math.nan)
    z = np.asarray(X.value)[0:2 * N:2, :] * s[0:2 * N:2, None] + zE[:, None]
    return str(prob.status), float(t.value), np.max(np.abs(z), axis=1)


def speed_limited_bound(rig: Rig, plants, index=None, *, horizon_s: float = HORIZON_S, step_s: float = STEP_S,
                        progress=None) -> SpeedBound:
    """The programme (module docstring) for the rigs ``index`` (default all) of ``plants`` (a
    :class:`tuner.model.plants.PlantSample`); the rig needs a servo with a speed limit."""
    from scipy.linalg import expm

    sv = rig.servo
    if sv is None or not sv.max_speed_rad_s:
        from ..errors import TunerInputError
        raise TunerInputError(rig.source, "servo.max_speed_rpm", "is required for the speed-limited start-up bound",
                              show_value=False)
    wmax = float(sv.max_speed_rad_s)
    lo_hi = sv.angle_limits_rad or rig.magnet.angle_range_rad
    th_range = (float(lo_hi[0]), float(lo_hi[1]))
    sb = start_bound(rig, plants)
    g = rig.gravity_m_s2
    idx = np.arange(plants.mass_kg.shape[0]) if index is None else np.asarray(index, int)
    N = rig.n_balls
    n = 2 * N + 1
    K = int(round(horizon_s / step_s))
    fr, st, pk = [], [], []
    for count, i in enumerate(idx):
        m, c = plants.mass_kg[i], plants.damping_N_s_per_m[i]
        th_eq = float(sb.angle_rad[i])
        if not (math.isfinite(th_eq) and np.all(np.isfinite(sb.stiffness_1_s2[i]))):
            fr.append(math.inf)
            st.append("no equilibrium near the setpoints")
            pk.append(np.full(N, math.nan))
            continue
        a = sb.stiffness_1_s2[i]
        b = 2 * g / math.tan(th_eq)
        M = np.zeros((n + 1, n + 1))
        for j in range(N):
            M[2 * j, 2 * j + 1] = 1.0
            M[2 * j + 1, 2 * j] = a[j]
            M[2 * j + 1, 2 * j + 1] = -c[j] / m[j]
            M[2 * j + 1, n - 1] = b
        M[n - 1, n] = 1.0
        E = expm(M * step_s)
        zE = sb.equilibrium_offset_m[i]
        delta = float(plants.theta_offset_rad[i])
        x0 = np.zeros(n)
        x0[0:2 * N:2] = -zE
        x0[n - 1] = rig.magnet.theta0_rad + delta - th_eq      # the magnet starts at θ0 + δθ (the servo at θ0)
        # the angle range is the servo's: servo angle = magnet angle − δθ = θ* + Δθ − δθ
        s_, f_, p_ = _one(E[:n, :n], E[:n, n], x0, sb.window_m, zE, th_eq - delta, th_range,
                          wmax, K)
        fr.append(f_)
        st.append(s_)
        pk.append(p_)
        if progress is not None:
            progress((count + 1) / len(idx))
    return SpeedBound(fraction=np.array(fr), status=tuple(st), peak_m=np.array(pk), horizon_s=horizon_s,
                      step_s=step_s, max_speed_rad_s=wmax)
