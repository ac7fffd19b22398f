#!/usr/bin/env python3
"""Independent check of an exported tuner-controller v1.3 "pid" file (one integrator) on a given set of rigs.

What it checks (imports nothing from `tuner`; simulator: ../sim.py's `simulate`, whose integrator option `ki=`
implements the format-1.3 law, plus its `theta_offset=` option for a magnet angle offset). The parameter file's
magnet.offset_deg (default 0; the magnet's angle offset delta against the servo, F = k sin^2(theta + delta)/(dd + gap)^2
with theta the servo angle) sets the nominal rest gaps (the setpoints), the linearisation and the nominal rig's lift;
a verdict rig's theta_offset_rad is its whole offset against the servo (absent: the file's):

1. The file: format / version / structure, the SHA-256 checksum over the canonical JSON of every key except
   `checksum` (sorted keys, separators (",", ":")), that its `difference_equations`, `integral.anti_windup`
   and the filters' discretisation strings are the law simulated here (text compared with the law below), its
   values against the parameter file (T, D, theta0, servo, limits, sensor range, trip samples), its rig-unit
   gains against the SI gains, and the nominal setpoints.
2. The law: a plain per-sample Python implementation of the file's difference equations (`ref_law`, written
   from the file's lines, with the trip rule of `safety.trip_rule`) is fed the measured gaps that sim.simulate
   recorded in a run, and must reproduce sim.simulate's servo references sample by sample (incl. runs where the
   anti-windup acts).
       z_j[k] = setpoint_j - y_j[k]
       v_j[k] = (tau v_j[k-1] + z_j[k] - z_j[k-1]) / (tau + T),  v_j[-1] = 0, z_j[-1] = z_j[0]
       rho_j[k] = (tau_r rho_j[k-1] + T r_j[k]) / (tau_r + T),   rho_j[-1] = r_j[0]
       Q[k] = Q[k-1] + T sum_j ki_j (z_j[k] - rho_j[k]),  Q[-1] = 0; kept (Q[k] = Q[k-1]) when theta0 + u[k]
              computed with the update lies at/beyond an angle limit and the update drives it further
       u[k] = -sum_j (kp_j (z_j[k] - rho_j[k]) + kd_j v_j[k]) - Q[k]
       theta_ref[k + D] = clip(theta0 + u[k], limits)
3. The linearised sampled loop (exact ZOH discretisation of the linearised rig with the servo and its
   derivative kick, delay D = 1, the filter and Q): its poles with and without the integrator, against the
   file's `validation.poles_1_s` and its `stability_recheck` polynomial.
4. The verdicts: every rig of tuner-verdicts.json (per-ball mass, force constant, gap compensation and magnet
   angle offset; the rest from the parameter file) and the parameter file's nominal rig, judged by certify.py's
   acceptance rule: 8 rest runs (quantisation phases q/8 of a resolution) and every tuning.disturbances entry
   on each ball, both signs, at 4 phases p/4, 1 s runs, disturbance at 0.1 s; pass = no strike, no
   sensor-range exit, no trip, finite, and every ball's peak-to-peak over the last 10 % <= max_rest_jitter_m.
   Every run starts at rest at the controller's setpoint gaps, servo at theta0, Q = 0. Compared per rig with
   `tuner_passed`.

Run (single thread):
    export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1
    .venv/bin/python scripts/independent/pid/check_pid.py --substeps 2 --out scripts/independent/pid/check-substeps2.json
    .venv/bin/python scripts/independent/pid/check_pid.py --substeps 4 --out scripts/independent/pid/check-substeps4.json
"""
import argparse
import hashlib
import json
import math
import os
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np
import scipy.linalg
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
import sim  # scripts/independent/sim.py

REPO = os.path.abspath(os.path.join(HERE, "..", "..", ".."))

# the law as simulated here, in the file's own words (format 1.3); the file must say exactly this
EXPECTED_EQUATIONS = [
    "z_j[k] = setpoint_gap_m_j - y_j[k]            (y: measured gap, m; z up-positive)",
    "v_j[k] = (tau*v_j[k-1] + z_j[k] - z_j[k-1]) / (tau + T)   (v_j[-1] = 0, z_j[-1] = z_j[0])",
    "rho_j[k] = (tau_r*rho_j[k-1] + T*r_j[k]) / (tau_r + T)   (r: reference, m; rho_j[-1] = r_j[0]; "
    "tau_r = reference_filter.time_constant_s, 0: rho = r)",
    "Q[k] = Q[k-1] + T*sum_j ki_j*(z_j[k] - rho_j[k])   (Q[-1] = 0; not updated when theta0 + u[k] computed with "
    "the update would lie at or beyond an angle limit and the update drives it further: anti-windup)",
    "u[k] = -sum_j (kp_j*(z_j[k] - rho_j[k]) + kd_j*v_j[k]) - Q[k]",
    "theta_ref[k + D] = clip(theta0 + u[k], angle_min, angle_max)  (D = computation_delay_samples)",
]


def checksum(cf):
    body = {k: v for k, v in cf.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class PerTrial:
    """A (nb,) rig parameter that sim.simulate reads as arr[:, None]: returns the (nb, N) per-trial array."""

    def __init__(self, arr):
        self.arr = np.asarray(arr, float)

    def __getitem__(self, idx):
        if idx != (slice(None), None):
            raise RuntimeError("unexpected use of a per-trial parameter: %r" % (idx,))
        return self.arr


# ----------------------------------------------------------------------------- 1. the file
def read_controller(params_path, ctrl_path):
    with open(params_path) as fh:
        p = yaml.safe_load(fh)
    with open(ctrl_path) as fh:
        cf = yaml.safe_load(fh)
    rig = sim.Rig(params_path)
    names = rig.names
    by = {b["name"]: b for b in cf["balls"]}
    C = {
        "kp": np.array([float(by[n]["kp_rad_per_m"]) for n in names]),
        "kd": np.array([float(by[n]["kd_rad_s_per_m"]) for n in names]),
        "ki": np.array([float(by[n]["ki_rad_per_m_s"]) for n in names]),
        "sp": np.array([float(by[n]["setpoint_gap_m"]) for n in names]),
        "tau": float(cf["derivative_filter"]["time_constant_s"]),
        "tau_r": float(cf["reference_filter"]["time_constant_s"]),
        "T": float(cf["sample_time_s"]),
        "D": int(cf["servo"]["computation_delay_samples"]),
        "th0": float(cf["operating_point"]["theta0_rad"]),
        "amin": float(cf["safety"]["angle_range_rad"][0]), "amax": float(cf["safety"]["angle_range_rad"][1]),
        "srange": [float(x) for x in cf["safety"]["sensor_range_m"]],
        "gwin": [float(x) for x in cf["safety"]["gap_window_m"]],
        "ntrip": int(cf["safety"]["trip_saturated_samples"]),
    }
    sf, sv, op, ig = cf["safety"], cf["servo"], cf["operating_point"], cf["integral"]
    ru = cf["rig_units"]
    vpm, apr = float(ru["sensor_V_per_m"]), float(ru["angle_command_per_rad"])
    rgu = {g["name"]: g for g in ru["gains"]}
    eqs = list(cf["difference_equations"])
    checks = {
        "format": cf.get("format") == "tuner-controller" and str(cf.get("format_version")) == "1.3",
        "structure_pid": ig.get("structure") == "pid",
        "checksum_algorithm_sha256": cf["checksum"].get("algorithm") == "sha256",
        "checksum": checksum(cf) == cf["checksum"]["value"],
        "ball_order": cf["rig"]["ball_order"] == names,
        "difference_equations_are_the_simulated_law": eqs == EXPECTED_EQUATIONS,
        "integral_initial_state_0": float(ig.get("initial_state", 1)) == 0.0,
        "anti_windup_conditional_integration": "conditional integration" in ig.get("anti_windup", "")
                                               and "keeps Q[k] = Q[k-1]" in ig.get("anti_windup", ""),
        "derivative_filter_backward_euler": "v[k] = (tau*v[k-1] + z[k] - z[k-1]) / (tau + T)"
                                            in cf["derivative_filter"]["discretisation"],
        "reference_filter_backward_euler": "rho[k] = (tau_r*rho[k-1] + T*r[k]) / (tau_r + T), rho[-1] = r[0]"
                                           in cf["reference_filter"]["discretisation"],
        "provenance_ki_equals_balls_ki": np.allclose(cf["provenance"]["objective_and_constraints"]
                                                     ["integral_gains_rad_per_m_s"], C["ki"], rtol=0, atol=0),
        "sample_time": math.isclose(rig.T, C["T"]),
        "delay": rig.D == C["D"] == 1,
        "theta0": math.isclose(rig.theta0, C["th0"], rel_tol=1e-12),
        "theta0_deg": math.isclose(float(op["theta0_deg"]) * math.pi / 180, C["th0"], rel_tol=1e-12),
        "kp3": math.isclose(rig.kp3, float(sv["kp3_N_m_per_rad"])),
        "kd3": math.isclose(rig.kd3, float(sv["kd3_N_m_s_per_rad"])),
        "derivative_on_error": rig.deriv_on_error == (sv["derivative_on"] == "error"),
        "angle_range": np.allclose(rig.angle_range, sf["angle_range_rad"], rtol=1e-12, atol=0),
        "max_rate": math.isclose(rig.max_speed, float(sf["max_rate_rad_s"]), rel_tol=1e-12),
        "sensor_range": np.allclose(rig.sensor_range, C["srange"]),
        "gap_window_equals_sensor_range": C["gwin"] == C["srange"],
        "trip_samples": C["ntrip"] == sim.TRIP_SAT_SAMPLES,
        "setpoints_equal_equilibrium_gaps_listed": np.allclose(C["sp"], op["equilibrium_gaps_m"], rtol=0, atol=0),
        "setpoints_are_nominal_equilibrium": bool(np.allclose(C["sp"], rig.d_eq, rtol=1e-12, atol=0)),
        "derivative_filter_in_provenance": math.isclose(C["tau"], float(cf["provenance"]["objective_and_constraints"]
                                                                          ["derivative_filter_s"])),
        "rig_unit_gains": all(
            math.isclose(float(rgu[n]["kp"]), C["kp"][j] * apr / vpm, rel_tol=1e-9)
            and math.isclose(float(rgu[n]["kd"]), C["kd"][j] * apr / vpm, rel_tol=1e-9)
            and math.isclose(float(rgu[n]["ki"]), C["ki"][j] * apr / vpm, rel_tol=1e-9) for j, n in enumerate(names)),
        "angle_command_per_rad": math.isclose(apr, 180 / math.pi, rel_tol=1e-12),
    }
    notes = {"checks": checks, "difference_equations": eqs, "anti_windup_text": ig.get("anti_windup"),
             "checksum_computed": checksum(cf), "checksum_stated": cf["checksum"]["value"],
             "setpoint_minus_nominal_equilibrium_m": (C["sp"] - rig.d_eq).tolist()}
    return p, cf, rig, C, notes


# ----------------------------------------------------------------------------- 2. the law, sample by sample
def ref_law(C, y, r):
    """The file's difference equations and trip rule, one sample at a time, from measured gaps y[k, j] and
    references r[k, j]. Returns theta_ref applied over [kT, (k+1)T) (D = 1; 0 rad once tripped) and the
    number of samples at which the anti-windup kept Q."""
    nb = len(C["kp"])
    T, tau, tau_r = C["T"], C["tau"], C["tau_r"]
    v = [0.0] * nb
    zprev = [C["sp"][j] - y[0][j] for j in range(nb)]
    rho = [r[0][j] for j in range(nb)]
    Q = 0.0
    pending = C["th0"]
    tripped = False
    sat = 0
    out = []
    held = 0
    for k in range(len(y)):
        z = [C["sp"][j] - y[k][j] for j in range(nb)]
        for j in range(nb):
            v[j] = (tau * v[j] + z[j] - zprev[j]) / (tau + T)
            rho[j] = (tau_r * rho[j] + T * r[k][j]) / (tau_r + T) if tau_r > 0 else r[k][j]
        zprev = z
        pd = 0.0
        for j in range(nb):
            pd += C["kp"][j] * (z[j] - rho[j]) + C["kd"][j] * v[j]
        dQ = 0.0
        for j in range(nb):
            dQ += C["ki"][j] * (z[j] - rho[j])
        dQ *= T
        raw_new = C["th0"] + (-pd - (Q + dQ))
        # "drives it further": u has -Q, so dQ > 0 lowers the command, dQ < 0 raises it
        if (raw_new >= C["amax"] and -dQ > 0) or (raw_new <= C["amin"] and -dQ < 0):
            held += 0 if tripped else 1      # counted before the trip only
        else:
            Q = Q + dQ
        raw = C["th0"] + (-pd - Q)
        cmd = min(max(raw, C["amin"]), C["amax"])
        sat = sat + 1 if (raw <= C["amin"] or raw >= C["amax"]) else 0
        outside = any(y[k][j] < C["srange"][0] or y[k][j] > C["srange"][1]
                      or y[k][j] < C["gwin"][0] or y[k][j] > C["gwin"][1] for j in range(nb))
        if outside or sat > C["ntrip"]:
            tripped = True
        applied = 0.0 if tripped else pending
        pending = cmd
        out.append(applied)
    return np.array(out), held


def law_test(rig, C, substeps, ki_scale=1.0, kind=None, ball=0, mag=0.0, duration=0.3):
    ki = C["ki"] * ki_scale
    Rn = nominal_sim_rig(rig, C, 1)
    out = sim.simulate(Rn, C["kp"][:, None], C["kd"][:, None], C["tau"], kind=[kind], ball=[ball], mag=[mag],
                       phase=[0.0], duration=duration, t_dist=0.1, substeps=substeps, record=True,
                       ki=ki[:, None])
    tr = out["trace"]
    y = tr["y"]                                     # (nsamp, nb) as recorded before each control update
    nsamp = len(y)
    r = np.zeros((nsamp, rig.nb))
    if kind == "reference":
        r[int(round(0.1 / C["T"])):, ball] = mag
    C2 = dict(C, ki=ki)
    mine, held = ref_law(C2, y.tolist(), r.tolist())
    d = np.abs(mine - tr["thref"])
    return {"run": "%s %+g m on %s, ki x %g, %g s" % (kind or "rest", mag, rig.names[ball], ki_scale, duration),
            "samples": int(nsamp), "max_abs_diff_rad": float(d.max()), "anti_windup_samples": int(held),
            "sim_outcome": sim.FAIL_NAMES[int(out["fail"][0])], "ok": bool(d.max() < 1e-9)}


# ----------------------------------------------------------------------------- 3. linear poles
def linear_poles(rig, C, with_integrator=True):
    """Eigenvalues (as s = ln(lambda)/T) of the sampled linearised loop at the nominal equilibrium."""
    nb = rig.nb
    T = C["T"]
    th0 = C["th0"]
    thm = th0 + rig.offset          # the magnet's angle at rest: servo theta0 + the file's offset (magnet.offset_deg)
    G = rig.G
    a = 2 * rig.k * math.sin(thm) ** 2 / (G ** 3 * rig.m)
    b = rig.k * math.sin(2 * thm) / (G ** 2 * rig.m)
    n = 2 * nb + 2
    A = np.zeros((n, n)); B = np.zeros((n, 1))
    for j in range(nb):
        A[2 * j, 2 * j + 1] = 1; A[2 * j + 1, 2 * j] = a[j]; A[2 * j + 1, 2 * nb] = b[j]
        A[2 * j + 1, 2 * j + 1] = -rig.c[j] / rig.m[j]
    A[2 * nb, 2 * nb + 1] = 1
    A[2 * nb + 1, 2 * nb] = -rig.kp3 / rig.J; A[2 * nb + 1, 2 * nb + 1] = -rig.kd3 / rig.J
    B[2 * nb + 1, 0] = rig.kp3 / rig.J
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * T)
    Ad, Bd = E[:n, :n], E[:n, n:]
    kick = rig.kd3 / rig.J if rig.deriv_on_error else 0.0
    # state: x (n), v (nb), zprev (nb), Q, pending, oldref
    iv, izp, iQ, ipe, iol = n, n + nb, n + 2 * nb, n + 2 * nb + 1, n + 2 * nb + 2
    S = n + 2 * nb + 3
    M = np.zeros((S, S))
    tau = C["tau"]
    ki = C["ki"] if with_integrator else np.zeros(nb)
    # controller at sample k, from x[k] (z_c = z, no quantisation)
    Z = np.zeros((nb, S))
    for j in range(nb):
        Z[j, 2 * j] = 1.0
    V = np.zeros((nb, S))
    for j in range(nb):
        V[j, iv + j] = tau / (tau + T); V[j] += Z[j] / (tau + T); V[j, izp + j] -= 1 / (tau + T)
    Qn = np.zeros(S); Qn[iQ] = 1.0
    for j in range(nb):
        Qn += T * ki[j] * Z[j]
    U = -Qn.copy()
    for j in range(nb):
        U -= C["kp"][j] * Z[j] + C["kd"][j] * V[j]
    newref = np.zeros(S); newref[ipe] = 1.0
    # plant over the interval, after the kick by newref - oldref
    X = np.zeros((n, S)); X[:, :n] = np.eye(n)
    X[2 * nb + 1] += kick * (newref - np.eye(S)[iol])
    M[:n] = Ad @ X + Bd @ newref[None, :]
    M[iv:iv + nb] = V
    M[izp:izp + nb] = Z
    M[iQ] = Qn if with_integrator else 0.0     # no integrator: Q stays 0 (its row would be a spurious lambda = 1)
    M[ipe] = U
    M[iol] = newref
    lam = np.linalg.eigvals(M)
    lam = lam[np.abs(lam) > 1e-9]
    s = np.log(lam.astype(complex)) / T
    return sorted(s, key=lambda x: (x.real, x.imag)), float(np.max(np.abs(lam)))


def dc_loop_gain(rig, C):
    """S = sum_j kp_j b_j / a_j: the PD loop's static gain from delta theta back to the command (S = 1: the PD
    loop alone has a pole at s = 0, a line of equilibria, which only the integrator fixes)."""
    thm = C["th0"] + rig.offset     # the magnet's angle at rest (servo theta0 + magnet.offset_deg)
    G = rig.G
    a = 2 * rig.k * math.sin(thm) ** 2 / (G ** 3 * rig.m)
    b = rig.k * math.sin(2 * thm) / (G ** 2 * rig.m)
    return float(np.sum(C["kp"] * b / a)), float(np.sum(C["ki"] * b / a))


def recheck_poles(cf, C):
    sr = cf["stability_recheck"]
    g = np.array([C["kp"][0], C["kd"][0], C["kp"][1], C["kd"][1]])
    c = np.array(sr["p0"], float) + g @ np.array(sr["Q"], float)
    w = np.roots(c)
    T = C["T"]
    zz = (1 + w * T / 2) / (1 - w * T / 2)
    return sorted(np.log(zz.astype(complex)) / T, key=lambda x: (x.real, x.imag)), float(np.max(np.abs(zz))), float(c[0])


# ----------------------------------------------------------------------------- 4. verdicts
def nominal_sim_rig(rig, C, N, m=None, k=None, dd=None):
    """sim.Rig stand-in: z measured from the controller's setpoint (true gap = setpoint - z), per-trial rig."""
    nb = rig.nb
    m = np.repeat(rig.m[:, None], N, 1) if m is None else m
    k = np.repeat(rig.k[:, None], N, 1) if k is None else k
    dd = np.repeat(rig.dd[:, None], N, 1) if dd is None else dd
    S = np.repeat(C["sp"][:, None], N, 1)
    R = sim.Rig.__new__(sim.Rig)
    R.__dict__.update(rig.__dict__)
    R.m, R.k, R.c = PerTrial(m), PerTrial(k), PerTrial(np.repeat(rig.c[:, None], N, 1))
    R.G = PerTrial(dd + S)
    R.d_eq = PerTrial(S)
    R.tau_r = C["tau_r"]
    R.T = C["T"]
    R.theta0 = C["th0"]
    return R


def trial_list(p, rig):
    res = rig.res
    trials = [("rest phase %d/8" % q, None, 0, 0.0, q / 8 * res) for q in range(8)]
    for d in p["tuning"]["disturbances"]:
        mag = float(d["magnitude_m"])
        balls = range(rig.nb) if d["ball"] == "each" else [rig.names.index(d["ball"])]
        for j in balls:
            for sg in (+1, -1):
                for ph in range(4):
                    trials.append(("%s %+g m on %s (phase %d/4)" % (d["kind"], sg * mag, rig.names[j], ph),
                                   d["kind"], j, sg * mag, ph / 4 * res))
    return trials


def judge(rig, C, rigs, trials, band, substeps):
    nb, nt, nr = rig.nb, len(trials), len(rigs)
    N = nt * nr
    M = np.repeat(np.array([r["mass_kg"] for r in rigs], float).T, nt, 1)
    K = np.repeat(np.array([r["force_constant_N_m2"] for r in rigs], float).T, nt, 1)
    DD = np.repeat(np.array([r["gap_compensation_m"] for r in rigs], float).T, nt, 1)
    # each rig's whole magnet offset against the servo; a rig that states none has the parameter file's
    off = np.repeat(np.array([float(r.get("theta_offset_rad", rig.offset)) for r in rigs]), nt)
    R = nominal_sim_rig(rig, C, N, M, K, DD)
    out = sim.simulate(R, np.repeat(C["kp"][:, None], N, 1), np.repeat(C["kd"][:, None], N, 1), C["tau"],
                       kind=[t[1] for t in trials] * nr, ball=np.array([t[2] for t in trials] * nr),
                       mag=np.array([t[3] for t in trials] * nr), phase=np.array([t[4] for t in trials] * nr),
                       duration=1.0, t_dist=0.1, substeps=substeps, ki=np.repeat(C["ki"][:, None], N, 1),
                       theta_offset=None if (not np.any(off) and rig.offset == 0.0) else off)
    fail = out["fail"].reshape(nr, nt)
    tfail = out["tfail"].reshape(nr, nt)
    pp = out["pp"].reshape(nb, nr, nt)
    res = []
    for i, r in enumerate(rigs):
        bad = []
        for t in range(nt):
            f = int(fail[i, t])
            if f:
                bad.append({"run": trials[t][0], "how": sim.FAIL_NAMES[f], "t_s": round(float(tfail[i, t]), 5)})
            elif np.any(pp[:, i, t] > band):
                bad.append({"run": trials[t][0], "how": "still moving at the end", "pp_m": pp[:, i, t].tolist()})
        okpp = np.where(fail[i][None, :] == 0, pp[:, i, :], np.nan)
        res.append({"label": r["label"], "passed": not bad, "first_failure": bad[0] if bad else None,
                    "failed_runs": len(bad), "failures": ["%s: %s" % (b["run"], b["how"]) for b in bad],
                    "max_rest_window_pp_m": float(np.nanmax(okpp)) if np.any(fail[i] == 0) else None,
                    "max_rest_window_pp_at_rest_m": float(np.nanmax(okpp[:, :8])) if np.any(fail[i, :8] == 0) else None})
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default=os.path.join(REPO, "results/rig-as-built/sun2018-calibrated.yaml"))
    ap.add_argument("--controller", default=os.path.join(HERE, "pid-example-controller.yaml"))
    ap.add_argument("--verdicts", default=os.path.join(HERE, "tuner-verdicts.json"))
    ap.add_argument("--substeps", type=int, default=2, help="RK4 steps a controller sample")
    ap.add_argument("--batch", type=int, default=15, help="rigs per vectorised simulation")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    t0 = time.time()
    p, cf, rig, C, notes = read_controller(a.params, a.controller)
    bad = [k for k, v in notes["checks"].items() if not v]
    print("file checks: %d of %d hold%s" % (len(notes["checks"]) - len(bad), len(notes["checks"]),
                                            "; FAILED: %s" % bad if bad else ""), flush=True)
    band = float(p["tuning"]["max_rest_jitter_m"])
    # 2. the law
    lt = [law_test(rig, C, a.substeps),
          law_test(rig, C, a.substeps, kind="reference", ball=1, mag=1e-5),
          law_test(rig, C, a.substeps, kind="sensor", ball=0, mag=-1e-5),
          law_test(rig, C, a.substeps, kind="sensor", ball=0, mag=4e-4, duration=0.2),
          law_test(rig, C, a.substeps, ki_scale=300.0, kind="sensor", ball=1, mag=-4e-4, duration=0.2),
          law_test(rig, C, a.substeps, ki_scale=-300.0, kind="sensor", ball=1, mag=4e-4, duration=0.2)]
    for x in lt:
        print("law test %-45s max |diff| %.2e rad, anti-windup held Q at %d samples, %s" %
              (x["run"], x["max_abs_diff_rad"], x["anti_windup_samples"], x["sim_outcome"]), flush=True)
    # 3. poles
    s_pid, rho_pid = linear_poles(rig, C, True)
    s_pd, rho_pd = linear_poles(rig, C, False)
    s_rc, rho_rc, c0 = recheck_poles(cf, C)
    file_poles = sorted((complex(x[0], x[1]) for x in cf["validation"]["poles_1_s"]), key=lambda x: (x.real, x.imag))
    fmt = lambda L: [[round(x.real, 4), round(x.imag, 4)] for x in L]
    poles = {"pid_loop_1_s": fmt(s_pid), "pid_spectral_radius": rho_pid, "pid_spectral_abscissa_1_s": max(x.real for x in s_pid),
             "pd_loop_without_integrator_1_s": fmt(s_pd), "pd_spectral_abscissa_1_s": max(x.real for x in s_pd),
             "file_validation_poles_1_s": fmt(file_poles),
             "file_stability_recheck_poles_1_s": fmt(s_rc), "file_stability_recheck_radius": rho_rc,
             "file_stability_recheck_c0": c0,
             "derivative_filter_pole_1_s": -math.log(1 + C["T"] / C["tau"]) / C["T"],
             "pd_static_loop_gain_S": dc_loop_gain(rig, C)[0], "sum_ki_b_over_a": dc_loop_gain(rig, C)[1]}
    print("linear loop: spectral abscissa with Q %.4f 1/s, without %.4f 1/s; file %.4f 1/s; recheck poly %.4f 1/s"
          % (poles["pid_spectral_abscissa_1_s"], poles["pd_spectral_abscissa_1_s"],
             float(cf["validation"]["checks"][0]["value"]), max(x.real for x in s_rc)), flush=True)
    print("PD static loop gain S = sum kp b/a = %.12f; sum ki b/a = %.6g 1/s" % dc_loop_gain(rig, C), flush=True)
    # 4. verdicts
    with open(a.verdicts) as fh:
        V = json.load(fh)
    trials = trial_list(p, rig)
    nom_rig = {"label": "nominal (parameter file)", "mass_kg": rig.m.tolist(), "force_constant_N_m2": rig.k.tolist(),
               "gap_compensation_m": rig.dd.tolist(), "theta_offset_rad": rig.offset}
    nominal = judge(rig, C, [nom_rig], trials, band, a.substeps)[0]
    print("nominal rig: passed=%s %s (largest rest-window p-p %.1f um, at rest %.1f um)" % (
        nominal["passed"], nominal["failures"][:2], 1e6 * (nominal["max_rest_window_pp_m"] or np.nan),
        1e6 * (nominal["max_rest_window_pp_at_rest_m"] or np.nan)), flush=True)
    rigs = V["rigs"]
    results = []
    for b0 in range(0, len(rigs), a.batch):
        tb = time.time()
        results += judge(rig, C, rigs[b0:b0 + a.batch], trials, band, a.substeps)
        print("rigs %d-%d: %.0f s" % (b0, b0 + len(rigs[b0:b0 + a.batch]) - 1, time.time() - tb), flush=True)
    dis = []
    for r, t in zip(results, rigs):
        r["tuner_passed"] = bool(t["tuner_passed"])
        r["tuner_failures"] = t["tuner_failures"]
        r["agree"] = r["passed"] == r["tuner_passed"]
        r["same_failed_runs"] = sorted(r["failures"]) == sorted(t["tuner_failures"])
        if not r["agree"]:
            dis.append({"label": r["label"], "mine_passed": r["passed"], "my_first_failure": r["first_failure"],
                        "my_failures": r["failures"], "tuner_passed": r["tuner_passed"],
                        "tuner_failures": t["tuner_failures"], "max_rest_window_pp_m": r["max_rest_window_pp_m"]})
    npass = sum(r["passed"] for r in results)
    nagree = sum(r["agree"] for r in results)
    nsame = sum(r["same_failed_runs"] for r in results)
    rep = {"params": os.path.relpath(a.params, REPO), "controller": os.path.relpath(a.controller, REPO),
           "verdicts": os.path.relpath(a.verdicts, REPO), "substeps": a.substeps, "rest_band_m": band,
           "numpy": np.__version__, "controller_values": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                                          for k, v in C.items()},
           "file": notes, "law_tests": lt, "linear_poles": poles, "nominal": nominal,
           "rigs": len(results), "passed": npass, "tuner_passed": sum(r["tuner_passed"] for r in results),
           "agree": nagree, "same_failed_run_lists": nsame, "disagreements": dis,
           "wall_s": time.time() - t0, "per_rig": results}
    print("passed %d of %d (tuner: %d); verdicts agree on %d of %d; identical failed-run lists on %d; %d RK4 steps; %.0f s"
          % (npass, len(results), rep["tuner_passed"], nagree, len(results), nsame, a.substeps, rep["wall_s"]))
    for d in dis:
        print("  DISAGREE %s: mine %s (first: %s), tuner %s %s" % (d["label"], d["mine_passed"], d["my_first_failure"],
                                                                  d["tuner_passed"], d["tuner_failures"]))
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(rep, fh, indent=1)
    return rep


if __name__ == "__main__":
    main()
