"""Robustness: loop margins at the actuator input, quantisation noise, parametric radius.

**Loop.** Broken at the angle command, the loop transfer is L(s) = N(s)/P0(s) with
P0 = p(s; K = 0) and N = K·Q from :func:`tuner.model.closed_loop.closed_loop_basis`, so that
the closed-loop polynomial is P0 + N (negative feedback, 1 + L = 0). The open loop
is unstable (the balls fall), so the *lower* gain margin matters: the loop stays
stable for a gain k·L exactly for k in (gm_low, gm_high), found on the Hurwitz test
of P0 + k N by bracketing and bisection. Phase margin and delay margin come from
the crossings |L(jω)| = 1; the (balanced, σ = 0) disk margin is
α = 2 / max_ω |S(jω) − T(jω)| with S = 1/(1 + L), T = L/(1 + L), checked in the
tests against ``control.disk_margins``; Ms = max_ω |S(jω)|.

**Noise.** Sensor quantisation q as white noise of variance q²/12 per ball and per
sample, through the discrete filtered PD law of :mod:`tuner.rigside.controller`: the RMS of
the angle command is q/√12 · sqrt(Σ_j ‖C_j‖₂²), ‖C_j‖₂² = Σ_k h_j[k]² of its impulse
response (open loop: the law alone, not the loop's reaction).

**Parametric radius.** ρ is the largest uniform relative perturbation of the masses,
force constants and θ0 for which the loop stays stable. At a true equilibrium the
linear model depends on them only through k_j/m_j and θ0 (a_j = 2g/s_j,
s_j = sin θ0 sqrt(k_j/(m_j g)), b = 2g cot θ0). The closed-loop coefficients are
multilinear in (a_1 … a_N) and affine in b, so they are computed exactly by
multilinear interpolation from the 2^(N+1) corners of the (a, b) box. Vertex
stability is *necessary* but not sufficient for a multilinear family (its value set
need not be convex), so ρ is bisected on the vertices *and* on dense uniform samples
of the box; the confidence statement is that a destabilising subset of relative
volume ε escapes n samples with probability (1 − ε)^n.
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from ..model.closed_loop import Gains, closed_loop_basis
from ..model.plant import LinearModel
from .routh import routh_stable_rows as _routh_stable_rows

__all__ = ["loop_transfer", "gain_margins", "frequency_margins", "margins", "noise_angle_rms",
           "derivative_filter_response",
           "robustness_radius"]


def loop_transfer(lin: LinearModel, gains: Gains, model: str) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) of L(s), descending powers."""
    basis = closed_loop_basis(lin, model)
    num = gains.vector @ basis.Q
    return num, basis.p0.copy()


def _stable(c: np.ndarray) -> bool:
    with np.errstate(all="ignore"):
        return bool(_routh_stable_rows(np.asarray(c[1:] / c[0], float)[:, None])[0])


def gain_margins(num: np.ndarray, den: np.ndarray, k_max: float = 1e6) -> tuple[float | None, float | None]:
    """(low, high): the loop k·L is stable for k in (low, high) ∋ 1 (None = no bound found up to k_max)."""
    def st(k):
        return _stable(den + k * num)
    if not st(1.0):
        return None, None

    def edge(k_in, k_out):
        for _ in range(200):
            mid = math.sqrt(k_in * k_out)
            if st(mid):
                k_in = mid
            else:
                k_out = mid
            if abs(math.log(k_out / k_in)) < 1e-12:
                break
        return math.sqrt(k_in * k_out)
    lo = hi = None
    k = 1.0
    while k > 1 / k_max:
        if not st(k / 2):
            lo = edge(k, k / 2)
            break
        k /= 2
    k = 1.0
    while k < k_max:
        if not st(k * 2):
            hi = edge(k, k * 2)
            break
        k *= 2
    return lo, hi


def _freqs(num, den):
    roots = np.concatenate([np.roots(den), np.roots(num) if np.any(num) else []])
    mags = np.abs(roots[np.abs(roots) > 0])
    lo = max(1e-2, mags.min() / 100) if mags.size else 1e-2
    hi = mags.max() * 100 if mags.size else 1e5
    return np.logspace(math.log10(lo), math.log10(hi), 20000)


def frequency_margins(num: np.ndarray, den: np.ndarray) -> dict:
    """Phase margin [deg], its crossover [rad/s], delay margin [s], disk margin, Ms on a dense log grid
    (crossings refined by bisection)."""
    w = _freqs(num, den)
    L = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    S = 1 / (1 + L)
    T = L * S
    ms = float(np.max(np.abs(S)))
    disk = float(2 / np.max(np.abs(S - T)))
    mag = np.abs(L) - 1
    idx = np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))
    pms, dms, wcs = [], [], []
    for i in idx:
        a, b = w[i], w[i + 1]
        for _ in range(80):
            m = math.sqrt(a * b)
            fm = abs(np.polyval(num, 1j * m) / np.polyval(den, 1j * m)) - 1
            if np.sign(fm) == np.sign(mag[i]):
                a = m
            else:
                b = m
        wc = math.sqrt(a * b)
        Lc = np.polyval(num, 1j * wc) / np.polyval(den, 1j * wc)
        pm = (math.degrees(np.angle(Lc)) + 180.0 + 180.0) % 360.0 - 180.0   # distance of ∠L from −180°
        pms.append(pm)
        wcs.append(wc)
        # a delay τ adds the lag ωτ: this crossing reaches −180° after a lag of pm mod 360°
        dms.append(math.radians(pm % 360.0 or 360.0) / wc)
    if not pms:
        return {"phase_margin_deg": None, "crossover_rad_s": None, "delay_margin_s": None, "disk_margin": disk,
                "sensitivity_peak": ms}
    k = int(np.argmin(np.abs(pms)))
    return {"phase_margin_deg": float(pms[k]), "crossover_rad_s": float(wcs[k]),
            "delay_margin_s": float(min(dms)), "disk_margin": disk, "sensitivity_peak": ms,
            "crossovers": [{"omega_rad_s": float(x), "phase_margin_deg": float(y)} for x, y in zip(wcs, pms)]}


def margins(lin: LinearModel, gains: Gains, model: str) -> dict:
    """All loop margins, or nulls with a reason when the closed loop is unstable."""
    if model == "discrete":
        return discrete_margins(lin, gains)
    num, den = loop_transfer(lin, gains, model)
    if not _stable(den + num):
        return {"disk_margin": None, "gain_margin": None, "phase_margin_deg": None, "delay_margin_s": None,
                "sensitivity_peak": None, "reason": "the closed loop is unstable: margins are undefined"}
    lo, hi = gain_margins(num, den)
    out = frequency_margins(num, den)
    out["gain_margin"] = [lo, hi]
    out["loop"] = "broken at the angle command (actuator input); gain margins are factors on L"
    return out


def derivative_filter_response(sample_time_s: float, tau_s: float) -> tuple[float, float]:
    """(h0, H): first sample and energy Σ h[k]² of the impulse response of the discrete derivative
    v[k] = (τ v[k−1] + n[k] − n[k−1])/(τ + T) of :mod:`tuner.rigside.controller`.

    With b = 1/(τ + T), a = τ/(τ + T): h[0] = b, h[1] = b(a − 1), h[k] = a h[k−1] (k ≥ 2), so
    H = b² + b²(1 − a)²/(1 − a²) = 2b²/(1 + a).
    """
    b = 1.0 / (tau_s + sample_time_s)
    a = tau_s * b
    return b, 2 * b * b / (1 + a)


def noise_angle_rms(rig, gains: Gains) -> dict:
    """RMS [rad] of the angle command from the sensor's quantisation, through the discrete PD law.

    Per ball the law's impulse response is kp·δ + kd·h, so its energy is kp² + 2 kp kd h0 + kd² H.
    """
    if rig.sensor is None or rig.controller is None:
        return {"value_rad": None, "reason": "needs the sensor and controller sections"}
    q = rig.sensor.resolution_m
    h0, H = derivative_filter_response(rig.controller.sample_time_s, rig.controller.derivative_filter_s)
    total = sum(kp * kp + 2 * kp * kd * h0 + kd * kd * H for kp, kd in zip(gains.kp, gains.kd))
    return {"value_rad": q / math.sqrt(12) * math.sqrt(total), "quantisation_m": q,
            "model": "white noise of variance q²/12 per ball and sample through the filtered PD law (open loop)"}


def _ab(lin: LinearModel, ratio: np.ndarray, theta_f: np.ndarray):
    """(a (M, N), b) at k_j/m_j scaled by ratio (M, N) and θ0 scaled by theta_f (M,).

    At the true equilibrium (``lin.op.at == "equilibrium"``) the gaps move with k/m and θ0, so
    a_j = 2g/s_j, s_j = sin θ0 sqrt(k_j/(m_j g)) and b = 2g cot θ0 is one value (M,). At the
    stated gaps (``"stated"``) the gaps stay where the file states them (s_j = Δd_j + d_j),
    so a_j = 2 (k_j/m_j) sin²θ0 / s_j³ and b_j = (k_j/m_j) sin 2θ0 / s_j², one per ball (M, N).
    """
    rig = lin.rig
    g = rig.gravity_m_s2
    th0 = rig.magnet.theta0_rad
    km = np.array([b.force_constant_N_m2 / b.mass_kg for b in rig.balls])
    th = th0 * theta_f + rig.magnet.offset_rad         # the lift law's angle: the servo's θ0 plus the magnet's offset
    if lin.op.at == "stated":
        s = np.asarray(lin.op.gaps_m, float) + np.array([b.gap_compensation_m for b in rig.balls])
        km_r = km[None, :] * ratio
        return 2 * km_r * np.sin(th)[:, None] ** 2 / s ** 3, km_r * np.sin(2 * th)[:, None] / s ** 2
    s = np.sin(th)[:, None] * np.sqrt(km[None, :] * ratio / g)
    return 2 * g / s, 2 * g / np.tan(th)


def robustness_radius(lin: LinearModel, gains: Gains, model: str, samples: int = 20000, seed: int = 0,
                      include_theta0: bool = True, tol: float = 1e-4) -> dict:
    """Largest ρ such that every rig with m, k (and θ0) within ±ρ relative stays stable (see module doc).

    Honours the operating point of ``lin``: at the true equilibrium the perturbed rig is
    linearised at its own equilibrium; at the stated gaps (``--at stated``) at the same stated
    gaps (see :func:`_ab`).
    """
    N = lin.n_balls
    if np.any(lin.gamma != 0):
        return {"value": None, "reason": "the radius assumes no air damping (c_j = 0)"}
    if not _stable(closed_loop_basis(lin, model).coefficients(gains.vector[None, :])[0]):
        return {"value": None, "reason": "the nominal closed loop is unstable"}
    rng = np.random.default_rng(seed)
    U = rng.random((samples, N + 1))

    def coeffs(a, b):
        """Closed-loop coefficients for rows of (a, b), by multilinear interpolation from box corners.

        The coefficients are multilinear in (a_1 … a_N, b_1 … b_N); with one b for every ball
        (the equilibrium) the box has N + 1 dimensions, else 2N.
        """
        X = np.hstack([a, b if b.ndim == 2 else b[:, None]])
        lo, hi = X.min(axis=0), X.max(axis=0)
        hi = np.where(hi > lo, hi, lo + 1e-9 * np.abs(lo))
        t = (X - lo) / (hi - lo)
        out = 0.0
        for corner in itertools.product((0, 1), repeat=X.shape[1]):
            v = np.where(np.array(corner) == 1, hi, lo)
            bv = v[N:] if b.ndim == 2 else np.full(N, v[N])
            lv = dataclasses.replace(lin, a=v[:N], b=bv)
            c = closed_loop_basis(lv, model).coefficients(gains.vector[None, :])[0]
            w = np.prod([t[:, j] if corner[j] else 1 - t[:, j] for j in range(X.shape[1])], axis=0)
            out = out + w[:, None] * c[None, :]
        return out

    def stable_at(rho, pts):
        lo_r, hi_r = (1 - rho) / (1 + rho), (1 + rho) / (1 - rho)
        ratio = lo_r + (hi_r - lo_r) * pts[:, :N]
        th = (1 - rho) + 2 * rho * pts[:, N] if include_theta0 else np.ones(len(pts))
        a, b = _ab(lin, ratio, th)
        c = coeffs(a, b)
        with np.errstate(all="ignore"):
            return bool(np.all(_routh_stable_rows(np.ascontiguousarray((c[:, 1:] / c[:, :1]).T))))

    vertices = np.array(list(itertools.product((0.0, 1.0), repeat=N + 1)))

    def bisect(pts):
        lo, hi = 0.0, 0.95
        if stable_at(hi, pts):
            return hi
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if stable_at(mid, pts):
                lo = mid
            else:
                hi = mid
        return lo
    rho_v = bisect(vertices)
    rho_s = bisect(np.vstack([vertices, U]))
    return {"value": rho_s, "vertex_radius": rho_v, "samples": samples, "seed": seed, "at": lin.op.at,
            "parameters": "masses and force constants" + (" and theta0" if include_theta0 else "")
                          + (" (linearised at the stated gaps)" if lin.op.at == "stated" else ""),
            "method": "bisection on the Hurwitz test at the box vertices and at uniform samples",
            "confidence": f"a destabilising subset of relative volume eps at the reported radius escapes all "
                          f"{samples} samples with probability (1 - eps)^{samples} (eps = 1e-3: "
                          f"{(1 - 1e-3) ** samples:.1e})",
            "vertices_suffice_here": bool(abs(rho_v - rho_s) <= tol)}


def response(L, z) -> np.ndarray:
    """The SISO state-space system ``L``'s response C (zI − A)⁻¹ B + D at each point of ``z``, as a 1-D complex array.

    python-control's own evaluation (``L(z)`` without slycot) solves one linear system per point in a Python loop:
    17 s of the 20 s of ``tuner check`` on a slow machine. Here the same LAPACK solve runs over the whole stack in
    one call, with the same operands, so the values are python-control's, bit for bit (tested); at a point where
    zI − A is singular (a pole on the grid) python-control's own loop gives its inf/nan convention instead.
    """
    z = np.atleast_1d(np.asarray(z, complex))
    A, B, C, D = (np.asarray(M) for M in (L.A, L.B, L.C, L.D))
    n = A.shape[0]
    if n < 2 or B.shape[1] != 1 or C.shape[0] != 1:
        return np.ravel(L(z))
    out = np.empty(len(z), complex)
    for s in range(0, len(z), 4096):      # in chunks: a few MB of stacked matrices at a time, whatever the grid
        zc = z[s:s + 4096]
        try:
            X = np.linalg.solve(zc[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (len(zc),) + B.shape))
        except np.linalg.LinAlgError:
            return np.ravel(L(z))
        out[s:s + len(zc)] = (C @ X + D)[:, 0, 0]
    return out


def discrete_margins(lin: LinearModel, gains) -> dict:
    """Loop margins of the sampled loop: its state-space response on a fixed grid (python-control evaluates it), the
    phase margin from every crossover (:func:`_phase_margin`), the gain margins from the w-polynomial."""

    from ..model import discrete as sampled
    from .stability import analyse_discrete

    rep = analyse_discrete(lin, gains)
    if not rep.stable:
        return {"disk_margin": None, "gain_margin": None, "phase_margin_deg": None, "delay_margin_s": None,
                "sensitivity_peak": None, "reason": "the closed loop is unstable: margins are undefined"}
    L = sampled.loop_statespace(lin, gains)
    T = L.dt
    w = np.linspace(1e-3, math.pi / T, 40000)
    Lw = response(L, np.exp(1j * w * T))
    S = 1 / (1 + Lw)
    Tc = Lw * S
    wx = np.logspace(-3, math.log10(w[-1]), 20000)      # the low frequencies, which the linear grid spaces coarsely
    pm, wgc, dm = _phase_margin(L, np.union1d(wx, w))
    # gain margins as the factors (low, high) on L for which the loop stays stable (Jury/Routh on the basis)
    basis = sampled.discrete_basis(lin)
    num = np.asarray(gains.vector, float) @ basis.Q
    lo, hi = gain_margins(num, basis.p0.copy())
    return {"disk_margin": float(2 / np.max(np.abs(S - Tc))), "sensitivity_peak": float(np.max(np.abs(S))),
            "phase_margin_deg": pm, "crossover_rad_s": wgc,
            "delay_margin_s": dm,
            "gain_margin": [lo, hi],
            "loop": "sampled loop broken at the command (python-control, dt = sample time); gain margins are factors "
                    "on L; the phase margin is the smallest in magnitude over every crossover |L| = 1 up to pi/T"}


def _phase_margin(L, w: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(phase margin [deg], its crossover [rad/s], delay margin [s]) of the discrete loop ``L``: every crossing of
    |L| = 1 on the grid ``w``, refined by Brent's method on the state-space response; the margin of smallest
    magnitude, as python-control defines it, and the smallest delay margin over the crossovers, (PM mod 360°)/ω.

    Not python-control's ``stability_margins(method="frd")``: it interpolates on a grid it derives from the poles,
    so that another BLAS kernel moved a crossover from 103 to 58 rad/s and the margin from 4.9 to -2.2 deg for a
    loop whose |L| only touches 1 near 44 rad/s. Here the grid is fixed and each crossover is a root of the
    response itself.
    """
    from scipy.optimize import brentq

    T = L.dt
    f = lambda x: float(abs(complex(response(L, np.exp(1j * x * T))[0]))) - 1.0
    g = np.abs(response(L, np.exp(1j * w * T))) - 1.0
    best = None
    delay = math.inf
    for i in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
        a, b = float(w[i]), float(w[i + 1])
        wc = brentq(f, a, b, xtol=1e-12, rtol=1e-14) if f(a) * f(b) < 0 else 0.5 * (a + b)
        pm = _pm_at(L, wc)
        if best is None or abs(pm) < abs(best[0]):
            best = (pm, wc)
        dm = math.radians(pm % 360.0) / wc
        delay = min(delay, dm)
    return (None, None, None) if best is None else (float(best[0]), float(best[1]), float(delay))


def _pm_at(L, wc: float) -> float:
    """Phase margin [deg] at the crossover ``wc``: 180° + ∠L, wrapped to (−180°, 180°]."""
    v = complex(response(L, np.exp(1j * wc * L.dt))[0])
    pm = (math.degrees(math.atan2(v.imag, v.real)) + 180.0) % 360.0
    return pm - 360.0 if pm > 180.0 else pm
