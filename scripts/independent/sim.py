#!/usr/bin/env python3
"""Independent nonlinear simulator and survival-envelope bisection for the
flux-path-control levitation rig (Sun et al. 2018), written from the paper, the
parameter-file documentation and docs/survival.md / docs/export-format.md only.
Shares no code with the `tuner` package.

Usage:
    python sim.py PARAMS --gains kp1,kd1,kp2,kd2 [--tau S] [--kinds sensor,reference] --json
    python sim.py PARAMS --controller CONTROLLER.yaml --json      (gains and tau from the file)

Model (SI, angles in rad):
  ball j:   m_j z''_j = k_j sin^2(theta + delta) / (G_j - z_j)^2 - m_j g - c_j z'_j + f_j(t)
            G_j = dd_j + d_j (equilibrium), gap_j = d_j - z_j, z up-positive
            theta: the SERVO angle (what the controller commands; theta0, the servo and angle limits are servo
            angles); delta: the magnet's angle offset against the servo, the parameter file's
            magnet.offset_deg (default 0), seen by the lift law only
  rest:     k_j sin^2(theta0 + delta) / (dd_j + d_j)^2 = m_j g  ->  d_j = sin(theta0 + delta) sqrt(k_j/(m_j g)) - dd_j
            (the controller's setpoints; the linear coefficients a_j, b_j are taken at theta0 + delta)
  servo:    J theta'' = kp3 (theta_ref - theta) + kd3 (theta_ref' - theta')
            theta_ref a ZOH staircase: each step Delta gives theta' += kd3 Delta / J
            (derivative_on=error; none for derivative_on=measurement); speed clipped to
            +-max_speed, torque (continuous part) clipped to +-max_torque, angle clipped to
            the servo angle limits.  No servo section: theta = theta_ref.
  sensor:   y_j = res * round((gap_j - offset_j) / res), offset up-positive (reads higher)
  control:  every T:  z_j = setpoint_j - y_j ;  v_j = (tau v_j + z_j - zprev_j)/(tau + T)
            u = -sum (kp_j (z_j - rho_j) + kd_j v_j) ; theta_ref[k+D] = clip(theta0 + u, range)
            rho_j = (tau_r rho_j + T r_j)/(tau_r + T)  (reference prefilter; tau_r = 0: rho_j = r_j)
            optional integrator (simulate(..., ki=...); None: none, the PD law above bit for bit):
              q = q_prev + T sum_j ki_j (z_j - rho_j),  q_prev = 0 at k = 0
              u = -sum (kp_j (z_j - rho_j) + kd_j v_j) - q
              anti-windup (conditional integration): when theta0 + u lies at/beyond an end of the angle
              range and the sample's increment drives it further that way, the increment is undone (q = q_prev)
            (this is the law of tuner-controller format 1.3, structure "pid": Q[k] = Q[k-1] + T sum ki (z - rho),
             u = -sum(kp (z - rho) + kd v) - Q; checked line by line by pid/check_pid.py)
  magnet angle offset (simulate(..., theta_offset=...); None: the parameter file's delta = rig.offset, which for
            a file without magnet.offset_deg is 0 and runs bit for bit as before): lift uses sin^2(theta + offset),
            the offset being the rig's whole offset against the servo (not one relative to the file's delta)
  trip:     measured gap outside the sensor range (and trip window) or raw command at/beyond
            an end of the angle range for > 50 consecutive samples -> latched, command 0 rad.
"""
import argparse
import json
import math
import sys
import time

import numpy as np
import yaml

RPM = 2 * math.pi / 60.0
DEG = math.pi / 180.0
TRIP_SAT_SAMPLES = 50

FAIL_NONE, FAIL_STRUCK, FAIL_RANGE, FAIL_TRIP, FAIL_DIVERGED, FAIL_MOVING = 0, 1, 2, 3, 4, 5
FAIL_NAMES = {0: None, 1: "struck yoke", 2: "left the sensor range", 3: "tripped",
              4: "diverged", 5: "still moving"}


# ----------------------------------------------------------------------------- rig
class Rig:
    def __init__(self, path):
        with open(path) as fh:
            p = yaml.safe_load(fh)
        self.raw = p
        self.name = p.get("name", "rig")
        self.g = float(p.get("gravity_m_s2", 9.81))
        if "magnetic_circuit" in p:
            raise SystemExit("magnetic_circuit parameter files are not supported by this checker")
        balls = p["balls"]
        self.names = [b["name"] for b in balls]
        self.nb = len(balls)
        self.m = np.array([float(b["mass_kg"]) for b in balls])
        self.k = np.array([float(b["force_constant_N_m2"]) for b in balls])
        self.dd = np.array([float(b["gap_compensation_m"]) for b in balls])
        self.c = np.array([float(b.get("damping_N_s_per_m", 0.0)) for b in balls])
        self.stated_gap = [b.get("gap_m") for b in balls]
        mag = p["magnet"]
        self.theta0 = float(mag["theta0_deg"]) * DEG          # servo operating angle (the controller's bias)
        # the magnet's angle offset delta against the servo (docs/parameter-file.md magnet.offset_deg, default 0):
        # F_j = k_j sin^2(theta + delta) / (dd_j + gap_j)^2 with theta the servo angle
        self.offset = float(mag.get("offset_deg", 0.0)) * DEG
        if self.offset != 0.0 and not 0.0 < self.theta0 + self.offset < math.pi / 2:
            raise SystemExit("theta0 + magnet offset must lie in (0, 90) deg")
        ar = mag.get("angle_range_deg", [0.0, 90.0])
        self.angle_range = (float(ar[0]) * DEG, float(ar[1]) * DEG)
        sv = p.get("servo")
        self.servo = sv is not None
        if self.servo:
            self.J = float(sv["inertia_kg_m2"])
            self.kp3 = float(sv["kp3_N_m_per_rad"])
            self.kd3 = float(sv["kd3_N_m_s_per_rad"])
            self.deriv_on_error = sv.get("derivative_on", "error") == "error"
            self.max_speed = float(sv["max_speed_rpm"]) * RPM if "max_speed_rpm" in sv else math.inf
            self.max_torque = float(sv["max_torque_N_m"]) if "max_torque_N_m" in sv else math.inf
            al = sv.get("angle_limits_deg", ar)
            self.angle_limits = (float(al[0]) * DEG, float(al[1]) * DEG)
        se = p.get("sensor")
        if se is not None:
            self.sensor_range = (float(se["range_m"][0]), float(se["range_m"][1]))
            self.res = float(se["resolution_m"])
        else:
            self.sensor_range = (-math.inf, math.inf)
            self.res = 0.0
        co = p.get("controller")
        if co is None:
            raise SystemExit("this checker needs a controller section (sample time)")
        self.T = float(co["sample_time_s"])
        self.tau = float(co["derivative_filter_s"])
        # reference prefilter rho = r / (tau_r s + 1), backward Euler (added by the coordinator at stop 13)
        self.tau_r = float(co.get("reference_filter_s", 0.0))
        self.D = int(co.get("computation_delay_samples", 1))
        # operating point: k sin^2(theta0 + delta) / G^2 = m g  ->  G = sin(theta0 + delta) sqrt(k/(m g))
        # (delta = 0: theta0 + 0.0 is theta0 itself, so every number below is bit for bit as before)
        thm = self.theta0 + self.offset
        self.G = math.sin(thm) * np.sqrt(self.k / (self.m * self.g))
        self.d_eq = self.G - self.dd
        if np.any(self.d_eq <= 0):
            raise SystemExit("no positive equilibrium gap at theta0")
        # linear coefficients at the equilibrium
        self.a = 2 * self.k * math.sin(thm) ** 2 / (self.G ** 3 * self.m)
        self.b = self.k * math.sin(2 * thm) / (self.G ** 2 * self.m)

    def ball_index(self, name):
        return self.names.index(name)


# ----------------------------------------------------------------------------- simulator
def simulate(rig, kp, kd, tau, kind=None, ball=None, mag=None, phase=None,
             duration=1.0, t_dist=0.1, substeps=4, quantise=True, record=False,
             z_init=None, rest_fraction=0.1, quant_mode="round", kick_mode="impulse", ki=None,
             theta_offset=None):
    """Vectorised closed-loop simulation of N trials.

    kp, kd: (nb, N) gains; tau: (N,); kind: list of N strings in {sensor, reference,
    force, impulse, None}; ball: (N,) int; mag: (N,) signed magnitude (m, m, N, N s);
    phase: (N,) sensor offset from t = 0 in m (the quantisation phase).
    ki: None (no integrator: the PD law) or (nb, N) integral gains, rad/(m s), on the weighted error sum
    q = sum_j ki_j integral (z_j - rho_j), subtracted from u like the P term (same sign convention as kp),
    with conditional-integration anti-windup at the angle range (see the module docstring).
    theta_offset: None (the rig's own offset, rig.offset = the parameter file's magnet.offset_deg; 0 or absent:
    no offset, bit for bit as before) or (N,) magnet angle offsets, rad (each trial's whole offset against the
    servo), added to the servo angle in the lift law only: F = k sin^2(theta + offset) / (G - z)^2 (the
    controller, the limits and the servo see theta itself).
    Returns dict with fail code (N,), fail time, rest peak-to-peak (nb, N), bound_by.
    """
    nb = rig.nb
    kp = np.asarray(kp, float)
    kd = np.asarray(kd, float)
    N = kp.shape[1]
    if ki is not None:
        ki = np.broadcast_to(np.asarray(ki, float), kp.shape)
        q = np.zeros(N)               # integrator state, q[-1] = 0
    tau = np.broadcast_to(np.asarray(tau, float), (N,)).copy()
    kind = list(kind) if kind is not None else [None] * N
    ball = np.zeros(N, int) if ball is None else np.asarray(ball, int)
    mag = np.zeros(N) if mag is None else np.asarray(mag, float)
    phase = np.zeros(N) if phase is None else np.asarray(phase, float)
    T = rig.T
    h = T / substeps
    nsamp = int(round(duration / T))
    kdist = int(round(t_dist / T))
    krest = nsamp - int(round(rest_fraction * nsamp))   # samples k >= krest are the rest window

    # disturbance matrices (nb, N)
    off = np.zeros((nb, N)); ref = np.zeros((nb, N)); frc = np.zeros((nb, N)); imp = np.zeros((nb, N))
    for i in range(N):
        if kind[i] == "sensor":
            off[ball[i], i] = mag[i]
        elif kind[i] == "reference":
            ref[ball[i], i] = mag[i]
        elif kind[i] == "force":
            frc[ball[i], i] = mag[i]
        elif kind[i] == "impulse":
            imp[ball[i], i] = mag[i]
        elif kind[i] is not None:
            raise ValueError(kind[i])

    m = rig.m[:, None]; k = rig.k[:, None]; G = rig.G[:, None]; c = rig.c[:, None]
    g = rig.g
    dset = rig.d_eq[:, None]
    lo_s, hi_s = rig.sensor_range
    amin, amax = rig.angle_range
    th0 = rig.theta0
    res = rig.res if quantise else 0.0

    z = np.zeros((nb, N)) if z_init is None else np.array(z_init, float).reshape(nb, N)
    w = np.zeros((nb, N))
    th = np.full(N, th0)
    om = np.zeros(N)
    if rig.servo:
        J, kp3, kd3 = rig.J, rig.kp3, rig.kd3
        wmax, tmax = rig.max_speed, rig.max_torque
        alo, ahi = rig.angle_limits
        kick = kd3 / J if rig.deriv_on_error else 0.0

    # controller state
    zprev = None
    v = np.zeros((nb, N))
    rho = np.zeros((nb, N))           # filtered reference (the reference is 0 before the disturbance)
    tau_r = rig.tau_r
    pending = np.full(N, th0)         # command computed last sample (D = 1)
    thref = np.full(N, th0)           # reference currently applied
    satcount = np.zeros(N, int)
    tripped = np.zeros(N, bool)

    alive = np.ones(N, bool)
    fail = np.zeros(N, int)
    tfail = np.full(N, np.nan)
    zmax = np.full((nb, N), -np.inf); zmin = np.full((nb, N), np.inf)
    first_limit = np.zeros(N, int)    # 0 none, 1 speed limit, 2 angle range (after the disturbance)
    tr = {"t": [], "z": [], "y": [], "th": [], "thref": []} if record else None

    if theta_offset is None:
        _rig_off = float(getattr(rig, "offset", 0.0))
        th_off = None if _rig_off == 0.0 else np.full(N, _rig_off)
    else:
        th_off = np.broadcast_to(np.asarray(theta_offset, float), (N,)).copy()

    def acc(z, w, th, om, f):
        s2 = np.sin(th) ** 2 if th_off is None else np.sin(th + th_off) ** 2
        F = k * s2 / (G - z) ** 2
        zdd = (F - m * g - c * w + f) / m
        if rig.servo:
            tq = kp3 * (thref_c - th) - kd3 * om + spread_tq
            if math.isfinite(tmax):
                tq = np.clip(tq, -tmax, tmax)
            thdd = tq / J
        else:
            thdd = np.zeros_like(th)
        return zdd, thdd

    def mark(mask, code, t):
        new = mask & alive
        if np.any(new):
            fail[new] = code
            tfail[new] = t
            alive[new] = False

    with np.errstate(all="ignore"):
        for kk in range(nsamp + 1):
            t = kk * T
            dist_on = kk >= kdist
            if kk == kdist and np.any(imp):
                w = w + imp / m
            # --- sensor reading at t (true state)
            gap = dset - z
            o = phase[None, :] + (off if dist_on else 0.0)
            yraw = gap - o
            if res > 0:
                y = res * (np.round(yraw / res) if quant_mode == "round" else np.floor(yraw / res))
            else:
                y = yraw
            # --- rest window bookkeeping (true displacement at sample instants)
            if kk >= krest:
                zmax = np.maximum(zmax, z); zmin = np.minimum(zmin, z)
            if kk == nsamp:
                break
            # --- controller
            zc = dset - y
            if zprev is None:
                zprev = zc.copy()
            v = (tau * v + zc - zprev) / (tau + T)
            zprev = zc
            r = ref if dist_on else 0.0
            rho = (tau_r * rho + T * r) / (tau_r + T) if tau_r > 0 else r
            u = -np.sum(kp * (zc - rho) + kd * v, axis=0)
            if ki is not None:
                dq = T * np.sum(ki * (zc - rho), axis=0)
                u_pd = u
                raw = th0 + u_pd - (q + dq)
                # conditional integration: undo the increment where it drives the raw command further into saturation
                wind = ((raw >= amax) & (dq < 0)) | ((raw <= amin) & (dq > 0))
                q = np.where(wind, q, q + dq)
                u = u_pd - q
            raw = th0 + u
            cmd = np.clip(raw, amin, amax)
            sat = (raw <= amin) | (raw >= amax)
            satcount = np.where(sat, satcount + 1, 0)
            out_range = np.any((y < lo_s) | (y > hi_s), axis=0)
            trip_sat = satcount > TRIP_SAT_SAMPLES
            mark(out_range, FAIL_RANGE, t)
            mark(trip_sat, FAIL_TRIP, t)
            if dist_on:
                first_limit = np.where((first_limit == 0) & sat & alive, 2, first_limit)
            tripped |= out_range | trip_sat
            if rig.D == 0:
                new_ref = cmd
            else:
                new_ref = pending
                pending = cmd
            new_ref = np.where(tripped, 0.0, new_ref)
            if record:
                tr["t"].append(t); tr["z"].append(z[:, 0].copy()); tr["y"].append(y[:, 0].copy())
                tr["th"].append(th[0]); tr["thref"].append(new_ref[0])
            # --- servo: derivative kick of the staircase, then integrate the sample interval
            if rig.servo:
                if kick_mode == "impulse":
                    om = om + kick * (new_ref - thref)
                    spread_tq = 0.0
                else:  # theta_ref' = Delta / T spread over the sample interval
                    spread_tq = (kd3 if rig.deriv_on_error else 0.0) * (new_ref - thref) / T
                if math.isfinite(wmax):
                    hit = np.abs(om) >= wmax
                    if dist_on:
                        first_limit = np.where((first_limit == 0) & hit & alive, 1, first_limit)
                    om = np.clip(om, -wmax, wmax)
                thref = new_ref
                thref_c = thref
                f = frc if dist_on else 0.0
                for _ in range(substeps):
                    a1, b1 = acc(z, w, th, om, f)
                    z2 = z + 0.5 * h * w; w2 = w + 0.5 * h * a1; th2 = th + 0.5 * h * om; om2 = om + 0.5 * h * b1
                    a2, b2 = acc(z2, w2, th2, om2, f)
                    z3 = z + 0.5 * h * w2; w3 = w + 0.5 * h * a2; th3 = th + 0.5 * h * om2; om3 = om + 0.5 * h * b2
                    a3, b3 = acc(z3, w3, th3, om3, f)
                    z4 = z + h * w3; w4 = w + h * a3; th4 = th + h * om3; om4 = om + h * b3
                    a4, b4 = acc(z4, w4, th4, om4, f)
                    z = z + h / 6 * (w + 2 * w2 + 2 * w3 + w4)
                    w = w + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
                    th = th + h / 6 * (om + 2 * om2 + 2 * om3 + om4)
                    om = om + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                    if math.isfinite(wmax):
                        if dist_on:
                            first_limit = np.where((first_limit == 0) & (np.abs(om) >= wmax) & alive, 1, first_limit)
                        om = np.clip(om, -wmax, wmax)
                    lo_hit = th < alo; hi_hit = th > ahi
                    th = np.clip(th, alo, ahi)
                    om = np.where((lo_hit & (om < 0)) | (hi_hit & (om > 0)), 0.0, om)
                    struck = np.any(z >= dset, axis=0)
                    mark(struck, FAIL_STRUCK, t + h)
                    bad = ~(np.all(np.isfinite(z), axis=0) & np.isfinite(th))
                    mark(bad, FAIL_DIVERGED, t + h)
            else:
                thref = new_ref
                th = thref.copy()
                f = frc if dist_on else 0.0
                thref_c = thref
                for _ in range(substeps):
                    a1, _b = acc(z, w, th, om, f)
                    z2 = z + 0.5 * h * w; w2 = w + 0.5 * h * a1
                    a2, _b = acc(z2, w2, th, om, f)
                    z3 = z + 0.5 * h * w2; w3 = w + 0.5 * h * a2
                    a3, _b = acc(z3, w3, th, om, f)
                    z4 = z + h * w3; w4 = w + h * a3
                    a4, _b = acc(z4, w4, th, om, f)
                    z = z + h / 6 * (w + 2 * w2 + 2 * w3 + w4)
                    w = w + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
                    mark(np.any(z >= dset, axis=0), FAIL_STRUCK, t + h)
                    mark(~np.all(np.isfinite(z), axis=0), FAIL_DIVERGED, t + h)
            # freeze dead trials at a harmless state (they are already decided)
            if not np.all(alive):
                dead = ~alive
                z = np.where(dead[None, :], 0.0, z); w = np.where(dead[None, :], 0.0, w)
                th = np.where(dead, th0, th); om = np.where(dead, 0.0, om)
    pp = zmax - zmin
    out = {"fail": fail, "tfail": tfail, "pp": pp, "first_limit": first_limit}
    if record:
        out["trace"] = {kk: np.array(vv) for kk, vv in tr.items()}
    return out


# ----------------------------------------------------------------------------- survival
class Evaluator:
    """Runs batches of disturbance trials and applies the rest rule."""

    def __init__(self, rig, gains, tau, duration=1.0, t_dist=0.1, substeps=4, phase=0.0, ki=None):
        self.rig = rig
        self.ki = None if ki is None else np.array(ki, float)     # (nb,) integral gains, rad/(m s); None: PD
        self.kp = np.array(gains[0::2], float)
        self.kd = np.array(gains[1::2], float)
        self.tau = tau
        self.duration, self.t_dist, self.substeps = duration, t_dist, substeps
        self.nsim = 0
        self.sim_seconds = 0.0
        self.phase = phase      # quantisation phase of the disturbance runs (m)
        self.phases = 1         # phases per magnitude (--phases)

    def run(self, kind, ball, mag, phase=None):
        N = len(mag)
        t0 = time.time()
        out = simulate(self.rig, np.repeat(self.kp[:, None], N, 1), np.repeat(self.kd[:, None], N, 1),
                       self.tau, kind=kind, ball=ball, mag=mag, phase=phase,
                       duration=self.duration, t_dist=self.t_dist, substeps=self.substeps,
                       ki=None if self.ki is None else np.repeat(self.ki[:, None], N, 1))
        self.sim_seconds += time.time() - t0
        self.nsim += N
        return out

    def rest(self, override=None):
        """Rest jitter j0: 8 undisturbed runs at 8 quantisation phases."""
        rig = self.rig
        ph = np.arange(8) / 8.0 * rig.res
        out = self.run([None] * 8, np.zeros(8, int), np.zeros(8), phase=ph)
        pp = out["pp"]  # (nb, 8)
        self.j0 = np.max(pp, axis=1)
        if override is not None:
            self.j0 = np.full(rig.nb, float(override))
        base = max(0.05 * float(np.min(rig.d_eq)), 10 * rig.res)
        self.band = np.maximum(base, 3 * self.j0)
        stated = (rig.raw.get("tuning") or {}).get("max_rest_jitter_m")
        if stated is not None:       # docs/survival.md: the file's bound on rest jitter is the rest band
            self.band = np.full(rig.nb, float(stated))
        return {"phases_m": ph.tolist(),
                "peak_to_peak_m": {rig.names[j]: pp[j].tolist() for j in range(rig.nb)},
                "rest_jitter_m": {rig.names[j]: float(self.j0[j]) for j in range(rig.nb)},
                "rest_band_m": {rig.names[j]: float(self.band[j]) for j in range(rig.nb)},
                "undisturbed_failures": [FAIL_NAMES[int(f)] for f in out["fail"] if f]}

    def survive(self, kind, ball, mag):
        """Each magnitude at self.phases quantisation phases (phase + p/P resolutions); all must survive."""
        P = self.phases
        n = len(mag)
        ph = (self.phase + np.repeat(np.arange(P) / P * self.rig.res, n)) if P > 1 else np.full(n, self.phase)
        out = self.run(list(kind) * P, np.tile(np.asarray(ball), P), np.tile(np.asarray(mag), P), phase=ph)
        fail_all = out["fail"].copy()
        moving = (fail_all == 0) & np.any(out["pp"] > self.band[:, None], axis=0)
        fail_all[moving] = FAIL_MOVING
        fail_all = fail_all.reshape(P, n)
        first = np.argmax(fail_all != 0, axis=0)          # the first failing phase (0 if none)
        cols = np.arange(n)
        fail = fail_all[first, cols]
        out = {"fail": fail, "first_limit": out["first_limit"].reshape(P, n)[first, cols],
               "pp": out["pp"].reshape(self.rig.nb, P, n)[:, first, cols]}
        bound = []
        for i in range(len(mag)):
            fl = out["first_limit"][i]
            if fl == 1:
                bound.append("speed limit")
            elif fl == 2:
                bound.append("angle range")
            elif fail[i] == FAIL_STRUCK:
                bound.append("gap room")
            elif fail[i] == FAIL_RANGE:
                bound.append("sensor range")
            else:
                bound.append("rest band")
        return fail, bound, out


def envelope(ev, kinds, tol=0.02, max_rounds=40):
    rig = ev.rig
    cases = []
    for kd_ in kinds:
        for j in range(rig.nb):
            for sgn in (+1, -1):
                if kd_ in ("sensor", "reference"):
                    guess = 0.005 * rig.d_eq[j]
                elif kd_ == "force":
                    guess = 0.02 * rig.m[j] * rig.g
                else:
                    guess = rig.m[j] * 0.005 * rig.d_eq[j] * math.sqrt(rig.a[j])
                cases.append({"kind": kd_, "ball": j, "sign": sgn, "guess": guess,
                              "tested": {}, "done": False})

    def run_batch(reqs):
        # reqs: list of (case index, magnitude>0); dedupe
        reqs = [(ci, mg) for ci, mg in reqs if mg not in cases[ci]["tested"]]
        if not reqs:
            return
        kind = [cases[ci]["kind"] for ci, _ in reqs]
        ball = [cases[ci]["ball"] for ci, _ in reqs]
        mags = np.array([cases[ci]["sign"] * mg for ci, mg in reqs])
        fail, bound, _ = ev.survive(kind, ball, mags)
        for (ci, mg), f, b in zip(reqs, fail, bound):
            cases[ci]["tested"][mg] = (int(f), b)

    def state(c):
        """smallest failing magnitude and largest survived below it."""
        te = c["tested"]
        fails = sorted(m for m, (f, _) in te.items() if f)
        hi = fails[0] if fails else None
        ok = [m for m, (f, _) in te.items() if not f and (hi is None or m < hi)]
        lo = max(ok) if ok else None
        return lo, hi

    # 1. bracketing: geometric grid guess * 2^(i-4), i = 0..7, extended until bracketed
    rounds = 0
    run_batch([(ci, c["guess"] * 2.0 ** (i - 4)) for ci, c in enumerate(cases) for i in range(8)])
    rounds += 1
    while rounds < max_rounds:
        reqs = []
        for ci, c in enumerate(cases):
            lo, hi = state(c)
            if hi is None:  # everything survived: grow
                top = max(c["tested"])
                if top > 1e3 * c["guess"] * 2 ** 8:
                    continue
                reqs += [(ci, top * 2.0 ** (i + 1)) for i in range(8)]
            elif lo is None:  # everything failed: shrink
                bot = min(c["tested"])
                if bot < c["guess"] * 1e-6:
                    continue
                reqs += [(ci, bot * 2.0 ** (-(i + 1))) for i in range(8)]
        if not reqs:
            break
        run_batch(reqs)
        rounds += 1
    # 2. multisection to tol, then the check grid max*(1-tol)^k down to half the max
    while rounds < max_rounds:
        reqs = []
        for ci, c in enumerate(cases):
            lo, hi = state(c)
            if lo is None or hi is None:
                continue
            if hi / lo - 1 > tol:
                reqs += [(ci, lo * (hi / lo) ** ((i + 1) / 9.0)) for i in range(8)]
            else:
                grid = []
                kq = 1
                while lo * (1 - tol) ** kq >= 0.5 * lo:
                    mg = lo * (1 - tol) ** kq
                    if not any(abs(mg / t - 1) < 1e-12 for t in c["tested"]):
                        grid.append(mg)
                    kq += 1
                # grid values already implied by the tested set are skipped only if exactly tested
                reqs += [(ci, mg) for mg in grid]
                c.setdefault("grid_checked", []).append(lo)
        if not reqs:
            break
        run_batch(reqs)
        rounds += 1
        # a case is finished when it is at tolerance and its grid below lo was tested and survived
    result = []
    for c in cases:
        lo, hi = state(c)
        rec = {"kind": c["kind"], "ball": rig.names[c["ball"]], "sign": "+" if c["sign"] > 0 else "-",
               "max_magnitude": lo, "failing_magnitude": hi,
               "failure_mode": FAIL_NAMES[c["tested"][hi][0]] if hi is not None else None,
               "bound_by": c["tested"][hi][1] if hi is not None else None,
               "n_tested": len(c["tested"]),
               "failing_below_max": sorted(m for m, (f, _) in c["tested"].items() if f and lo is not None and m < lo)}
        # non-monotonicity record: survived magnitudes above the first failure
        rec["survived_above_failing"] = sorted(m for m, (f, _) in c["tested"].items() if not f and hi is not None and m > hi)[:10]
        result.append(rec)
    return result, rounds


# ----------------------------------------------------------------------------- CLI
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("params")
    ap.add_argument("--gains", help="kp1,kd1,kp2,kd2,... (rad/m, rad s/m)")
    ap.add_argument("--controller", help="read gains and tau from an exported tuner-controller YAML")
    ap.add_argument("--tau", type=float, help="derivative filter time constant (default: parameter file)")
    ap.add_argument("--kinds", default="sensor,reference")
    ap.add_argument("--tolerance", type=float, default=0.02)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--t-dist", type=float, default=0.1)
    ap.add_argument("--substeps", type=int, default=4, help="RK4 steps per sample (default 4)")
    ap.add_argument("--phase", type=float, default=0.0,
                    help="quantisation phase of the disturbance runs, in resolutions (default 0)")
    ap.add_argument("--phases", type=int, default=1,
                    help="run each magnitude at P quantisation phases (phase + p/P resolutions, p < P); it counts "
                         "as survived only when all survive (default 1)")
    ap.add_argument("--rest-jitter", type=float, default=None,
                    help="override the computed rest jitter j0 (m) when forming the rest band (diagnostic)")
    ap.add_argument("--ki", default=None,
                    help="ki1,ki2,... integral gains on the weighted error sum, rad/(m s) (default: none, the PD law)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rig = Rig(a.params)
    tau = rig.tau
    if a.controller:
        with open(a.controller) as fh:
            cf = yaml.safe_load(fh)
        byname = {b["name"]: b for b in cf["balls"]}
        gains = []
        for n in rig.names:
            gains += [float(byname[n]["kp_rad_per_m"]), float(byname[n]["kd_rad_s_per_m"])]
        tau = float(cf["derivative_filter"]["time_constant_s"])
        rig.tau_r = float((cf.get("reference_filter") or {}).get("time_constant_s", 0.0))
    elif a.gains:
        gains = [float(x) for x in a.gains.split(",")]
    else:
        ap.error("--gains or --controller required")
    if len(gains) != 2 * rig.nb:
        ap.error("need %d gains" % (2 * rig.nb))
    if a.tau is not None:
        tau = a.tau
    kinds = [x.strip() for x in a.kinds.split(",") if x.strip()]
    t0 = time.time()
    ki = None if a.ki is None else [float(x) for x in a.ki.split(",")]
    if ki is not None and len(ki) != rig.nb:
        ap.error("need %d integral gains" % rig.nb)
    ev = Evaluator(rig, gains, tau, duration=a.duration, t_dist=a.t_dist, substeps=a.substeps,
                   phase=a.phase * rig.res, ki=ki)
    ev.phases = a.phases
    rest = ev.rest(override=a.rest_jitter)
    env, rounds = envelope(ev, kinds, tol=a.tolerance)
    wall = time.time() - t0
    report = {
        "params": a.params, "rig": rig.name, "ball_order": rig.names,
        "gains": gains, "ki_rad_per_m_s": ki, "tau_s": tau, "sample_time_s": rig.T, "delay_samples": rig.D,
        "operating_point": {"theta0_rad": rig.theta0, "magnet_offset_rad": rig.offset,
                            "equilibrium_gaps_m": rig.d_eq.tolist(),
                            "a_1_s2": rig.a.tolist(), "b_m_s2_rad": rig.b.tolist()},
        "rest": rest, "envelope": env,
        "timing": {"wall_s": wall, "rounds": rounds, "trials": ev.nsim},
        "settings": {"duration_s": a.duration, "t_dist_s": a.t_dist, "substeps": a.substeps,
                     "tolerance": a.tolerance, "disturbance_phase_res": a.phase, "phases": a.phases,
                     "rest_jitter_override_m": a.rest_jitter},
    }
    if a.json:
        print(json.dumps(report, indent=1))
    else:
        print("rig %s  gaps %s  tau %g" % (rig.name, rig.d_eq, tau))
        print("rest jitter (m):", rest["rest_jitter_m"], " band:", rest["rest_band_m"])
        for e in env:
            mx = e["max_magnitude"]
            print("%-10s %-6s %s  max %s  fail %s at %s (%s)" % (
                e["kind"], e["ball"], e["sign"], "%.4g" % mx if mx else mx, e["failure_mode"],
                "%.4g" % e["failing_magnitude"] if e["failing_magnitude"] else None, e["bound_by"]))
        print("wall %.1f s, %d trials" % (wall, ev.nsim))


if __name__ == "__main__":
    main()
