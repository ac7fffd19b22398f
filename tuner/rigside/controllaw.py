"""The discrete PD law of :class:`tuner.rigside.controller.RigController`, as one function of arrays.

This is the only implementation of the control law. :meth:`RigController.step` runs it (the exported
controller, the hardware side and the reference simulation: in Python for a few trials, compiled by
numba for many), and the compiled simulation (:mod:`tuner.sim.simkernel`) compiles this same function
and runs it on each block of trials. It therefore uses only what both accept: loops over balls and
trials, scalar arithmetic, conditional expressions; no ``einsum``, no matrix products (BLAS calls whose
fused multiply-adds would round differently from the compiled code), no Python objects. It needs
only numpy (for ``np.inf``).

Per sample, every argument of shape (M, N) is per trial and ball, (M,) per trial (module
docstring of :mod:`tuner.rigside.controller` for the law and the trip rule). The state arrays are updated
in place: ``z_prev``, ``v`` (the filtered derivative), ``pending`` (the delayed command),
``saturated`` (consecutive saturated samples), ``trip_code`` (0 running, else a ``TRIP_*`` code,
latched: the first reason is kept), ``r_f`` (the filtered reference) and ``q_int`` (the integrator of the
``pid`` structure, one per trial).
"""
from __future__ import annotations

import numpy as np

__all__ = ["pd_law", "law_for", "compiled_law", "COMPILED_FROM", "TRIP_NONE", "TRIP_GAP_WINDOW", "TRIP_SATURATED",
           "trip_reason"]

TRIP_NONE, TRIP_GAP_WINDOW, TRIP_SATURATED = 0, 1, 2
#: trials from which :func:`law_for` gives the compiled law (fewer: Python, which needs no compiler and, for a
#: handful of trials, is as fast as a call into compiled code)
COMPILED_FROM = 32
_COMPILED: list = []


def compiled_law():
    """:func:`pd_law` compiled by numba (cached on disk; the same function the simulation kernel compiles),
    or :func:`pd_law` itself when numba does not import. The same doubles either way (IEEE arithmetic,
    no fastmath)."""
    if not _COMPILED:
        try:
            from numba import njit
        except ImportError:                      # the hardware side needs only numpy
            _COMPILED.append(pd_law)
        else:
            from numba.extending import register_jitable
            for helper in (_ball_terms, _commands):     # callable from the compiled law, still plain Python here
                register_jitable(helper)
            try:
                _COMPILED.append(njit(cache=True, error_model="numpy")(pd_law))
            except RuntimeError:                 # numba: no writable cache locator
                _COMPILED.append(njit(cache=False, error_model="numpy")(pd_law))
    return _COMPILED[0]


def law_for(trials: int):
    """The law to run for ``trials`` controllers: :func:`pd_law` in Python for a few, compiled for many."""
    return compiled_law() if trials >= COMPILED_FROM else pd_law


def trip_reason(code: int, trip_saturated_samples) -> str | None:
    """The text of a trip code (None when running)."""
    if code == TRIP_GAP_WINDOW:
        return "a measured gap left the trip window"
    if code == TRIP_SATURATED:
        return f"angle command saturated for more than {trip_saturated_samples} samples"
    return None


def pd_law(y, ref, d0, kp, kd, tau, T, theta0, cmd_lo, cmd_hi, gap_lo, gap_hi, trip_n, delay, first,
           z_prev, v, pending, saturated, trip_code, tau_r, r_f, ki, integral, q_int, out, acc):
    """One sample of the law: measured gaps ``y`` (N, M) [m] → angle command θ_ref into ``out`` (M,) [rad].

    Ball-major: ``y``, ``ref`` (reference [m, up-positive]), ``kp``, ``kd`` (gains [rad/m,
    rad·s/m]), ``z_prev`` and ``v`` are (N, M), one row per ball, so that each loop runs over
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
    ``q_int`` are not touched (the PD law, bit for bit). ``acc`` (4, M) is scratch (the sums over the balls
    and the window flag); nothing is allocated.

    Written as loops over the trials with plain arithmetic and selects (no array expression, no
    branch on a trial's data): in Python one trial is a few dozen operations, and compiled (numba) each
    loop is a SIMD loop that allocates nothing. The sums over the balls run in the ball order
    (Σ_j = ((term_0 + term_1) + term_2) …), as the generated C does.
    """
    # a gap outside the window trips, and so does one that is no number (a NaN reading: a failed sensor) when the
    # file has a window; written as "not inside", which is the same for every number
    windowed = gap_lo > -np.inf or gap_hi < np.inf
    filtered = tau_r > 0 and not first
    for j in range(y.shape[0]):
        _ball_terms(j, y[j], ref[j], d0[j], kp[j], kd[j], ki[j], tau, T, first, filtered, tau_r, windowed, gap_lo,
                    gap_hi, z_prev[j], v[j], r_f[j], integral, acc)
    _commands(acc, T, theta0, cmd_lo, cmd_hi, trip_n, delay, integral, pending, saturated, trip_code, q_int, out)
    return out


def _ball_terms(j, y, ref, d0j, kp, kd, ki, tau, T, first, filtered, tau_r, windowed, gap_lo, gap_hi, z_prev, v,
                r_f, integral, acc):
    """Ball j's part of one sample, over the trials: its filtered derivative, reference filter and window flag, and
    its terms added to the sums in ``acc`` (ball 0 starts them)."""
    head = j == 0
    g_r = tau_r + T
    for q in range(y.size):
        yq = y[q]
        z = d0j - yq
        zp = z if first else z_prev[q]
        tq = tau[q]
        vj = (tq * v[q] + (z - zp)) / (tq + T)
        v[q] = vj
        z_prev[q] = z
        rf = (tau_r * r_f[q] + T * ref[q]) / g_r if filtered else ref[q]
        r_f[q] = rf
        inside = yq >= gap_lo and yq <= gap_hi
        outside = (not inside) if windowed else (yq < gap_lo or yq > gap_hi)
        e = z - rf
        ep = e * kp[q]
        ev = vj * kd[q]
        acc[0, q] = ep if head else acc[0, q] + ep
        acc[1, q] = ev if head else acc[1, q] + ev
        acc[3, q] = 1.0 if (outside or (not head and acc[3, q] != 0.0)) else 0.0
        if integral:
            ei = e * ki[q]
            acc[2, q] = ei if head else acc[2, q] + ei


def _commands(acc, T, theta0, cmd_lo, cmd_hi, trip_n, delay, integral, pending, saturated, trip_code, q_int, out):
    """The sample's command of each trial from the sums in ``acc``: the integrator with its anti-windup, the angle
    limits, the latched trips, the delay; into ``out``."""
    for q in range(out.size):
        pp = acc[0, q] + acc[1, q]
        if integral:
            step = T * acc[2, q]
            trial = q_int[q] + step
            raw = theta0 + (-(pp + trial))
            # anti-windup: keep Q where the new increment would push a saturated command further out
            held = (raw >= cmd_hi and step < 0) or (raw <= cmd_lo and step > 0)
            qi = q_int[q] if held else trial
            q_int[q] = qi
            raw = theta0 + (-(pp + qi))
        else:
            raw = theta0 + (-pp)
        cmd = cmd_lo if raw < cmd_lo else (cmd_hi if raw > cmd_hi else raw)      # np.clip: NaN stays NaN
        # the trip codes latch (the first reason stays)
        code = trip_code[q]
        code = TRIP_GAP_WINDOW if (acc[3, q] != 0.0 and code == TRIP_NONE) else code
        if trip_n >= 0:
            n_sat = saturated[q] + 1 if (raw <= cmd_lo or raw >= cmd_hi) else 0
            saturated[q] = n_sat
            code = TRIP_SATURATED if (n_sat > trip_n and code == TRIP_NONE) else code
        trip_code[q] = code
        o = pending[q] if delay else cmd
        p = cmd if delay else pending[q]
        tripped = code != TRIP_NONE
        out[q] = 0.0 if tripped else o
        pending[q] = 0.0 if tripped else p
