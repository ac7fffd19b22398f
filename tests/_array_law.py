"""The control law as numpy array expressions: tuner.rigside.controllaw.pd_law as it was written before it
became loops over the trials (dccb828), kept as a second implementation that tests/test_controllaw.py compares
with the shipped one bit for bit. Not used by the package."""
from __future__ import annotations

import numpy as np

__all__ = ["pd_law"]

TRIP_NONE, TRIP_GAP_WINDOW, TRIP_SATURATED = 0, 1, 2


def pd_law(y, ref, d0, kp, kd, tau, T, theta0, cmd_lo, cmd_hi, gap_lo, gap_hi, trip_n, delay, first,
           z_prev, v, pending, saturated, trip_code, tau_r, r_f, ki, integral, q_int):
    """One sample of the law: measured gaps ``y`` (N, M) [m] → angle command θ_ref (M,) [rad].

    Ball-major: ``y``, ``ref`` (reference [m, up-positive]), ``kp``, ``kd`` (gains [rad/m,
    rad·s/m]), ``z_prev`` and ``v`` are (N, M), one row per ball, so that each operation runs over
    the trials of one ball. ``d0`` (N,) setpoint gaps [m]; ``tau`` (M,) derivative filter [s];
    ``T`` sample time [s]; ``theta0`` [rad]; ``cmd_lo``, ``cmd_hi`` the angle limits [rad];
    ``gap_lo``, ``gap_hi`` the trip window [m] (±inf: no gap trip); ``trip_n`` the
    saturated-sample limit (< 0: never); ``delay`` 0 or 1 sample; ``first``: the first sample
    (z[−1] = z[0]). ``tau_r`` [s]: the reference prefilter's time constant (0: none, the reference acts
    directly); ``r_f`` (N, M) its state, r_f[k] = (τ_r r_f[k−1] + T r[k]) / (τ_r + T), r_f[−1] = r[0].
    ``integral`` (the ``pid`` structure): ``ki`` (N, M) integral gains [rad/(m·s)] and ``q_int`` (M,) the one
    integrator, Q[k] = Q[k−1] + T Σ_j ki_j (z_j[k] − r_f_j[k]), Q[−1] = 0, subtracted from the command; a sample
    whose raw command lies at or beyond an angle limit does not integrate when its increment would drive the
    command further that way (conditional integration, the anti-windup). ``integral`` False: ``ki`` and
    ``q_int`` are not touched (the PD law, bit for bit).
    """
    N = y.shape[0]
    # a gap outside the window trips, and so does one that is no number (a NaN reading: a failed sensor) when the
    # file has a window; written as "not inside", which is the same for every number
    windowed = gap_lo > -np.inf or gap_hi < np.inf
    pe = np.zeros(0)
    pv = np.zeros(0)
    pi = np.zeros(0)
    out_of_window = np.zeros(0, np.bool_)
    for j in range(N):
        z = d0[j] - y[j]
        if first:
            z_prev[j] = z
        vj = (tau * v[j] + (z - z_prev[j])) / (tau + T)
        v[j] = vj
        z_prev[j] = z
        if tau_r > 0 and not first:
            r_f[j] = (tau_r * r_f[j] + T * ref[j]) / (tau_r + T)
        else:
            r_f[j] = ref[j]
        if windowed:                    # (inline: the compiled simulation compiles this function alone)
            outside = ~((y[j] >= gap_lo) & (y[j] <= gap_hi))
        else:
            outside = (y[j] < gap_lo) | (y[j] > gap_hi)
        if j == 0:
            pe = (z - r_f[j]) * kp[j]
            pv = vj * kd[j]
            out_of_window = outside
            if integral:
                pi = (z - r_f[j]) * ki[j]
        else:
            pe = pe + (z - r_f[j]) * kp[j]
            pv = pv + vj * kd[j]
            out_of_window = out_of_window | outside
            if integral:
                pi = pi + (z - r_f[j]) * ki[j]
    if integral:
        step = T * pi
        trial = q_int + step
        raw = theta0 + (-(pe + pv + trial))
        # anti-windup: keep Q where the new increment would push a saturated command further out
        held = ((raw >= cmd_hi) & (step < 0)) | ((raw <= cmd_lo) & (step > 0))
        q_int[:] = np.where(held, q_int, trial)
        raw = theta0 + (-(pe + pv + q_int))
    else:
        raw = theta0 + (-(pe + pv))
    cmd = np.clip(raw, cmd_lo, cmd_hi)
    # the trip codes latch (the first reason stays); written as arithmetic on the masks, one pass each
    trip_code[:] = trip_code + TRIP_GAP_WINDOW * (out_of_window & (trip_code == TRIP_NONE))
    if trip_n >= 0:
        saturated[:] = (saturated + 1) * ((raw <= cmd_lo) | (raw >= cmd_hi))
        trip_code[:] = trip_code + TRIP_SATURATED * ((saturated > trip_n) & (trip_code == TRIP_NONE))
    if delay:
        out = pending.copy()
        pending[:] = cmd
    else:
        out = cmd
    tripped = trip_code != TRIP_NONE
    if np.any(tripped):
        out = np.where(tripped, 0.0, out)
        pending[:] = np.where(tripped, 0.0, pending)
    return out
