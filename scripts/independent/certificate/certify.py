#!/usr/bin/env python3
"""Independent re-run of the held-out certificate of an exported robust controller.

Checks the claim of an exported robust controller (default results/rig-as-built/robust-controller-x0.05.yaml,
box scale 0.05; earlier the former x0.15 file): on random rigs drawn from
sun2018-calibrated.yaml's uncertainty box scaled by BOX_SCALE, every rig levitates at rest (8 undisturbed
runs at 8 quantisation phases k/8 of a resolution, each within the rest band) and survives the parameter
file's tuning.disturbances (each kind, each ball, both signs, applied at 0.1 s of a 1 s run, each at 4
quantisation phases p/4 of a resolution): no strike, no range exit, no trip, finite, and peak-to-peak of
every ball over the last 10 % within tuning.max_rest_jitter_m.

Imports nothing from `tuner`. The simulator is scripts/independent/sim.py's `simulate`, used unchanged:
the per-trial rig (masses, force constants, gap compensations) is passed through a rig object whose
parameter arrays are per trial, and the ball coordinate z is measured from the controller's setpoint
(the nominal rig's equilibrium gap): true gap = setpoint - z, lift = k sin^2(theta + delta)/(dd + setpoint - z)^2,
so z = 0 at t = 0 puts every ball at the setpoint at rest, as docs/survival.md ("What a run starts from")
says, while the rig's own equilibrium lies elsewhere. theta is the servo angle (what the controller commands);
delta is the rig's magnet angle offset against the servo (sim.simulate's theta_offset=, the lift law only).

The box (docs/parameter-file.md, docs/calibration.md): per rig, per ball, independently and uniformly,
m_j in m·[1 ± s·mass_rel], k_j in k·[1 ± s·force_constant_rel], s_j in s0·[1 ± s·equilibrium_gap_rel]
with s0 = sin(theta0 + delta0) sqrt(k/(m g)) - dd the file's nominal rest gap (delta0 = magnet.offset_deg,
default 0); one offset for the rig, delta in delta0 + theta0·[± s·theta0_rel] (theta0 in rad; theta0_rel
default 0: delta = delta0 and no number is drawn for it); then dd_j = sin(theta0 + delta) sqrt(k_j/(m_j g)) - s_j.
The rig's rest gap at the servo's theta0 is then s_j exactly. Vertices: every combination of the ± ends of
m_j, k_j, s_j of each ball and (when theta0_rel > 0) of the rig's offset, 2^(3 nb + 1) rigs (2^(3 nb) without
a theta0 tolerance, as before).

Format 1.3 (structure "pid") controller files are read too: their per-ball ki_rad_per_m_s drive sim.simulate's
`ki=` integrator (the file's difference_equations, anti_windup and trip_rule texts are compared with the law
simulated, EQUATIONS_1_3 below; the checksum is checked as for 1.2). Format 1.2 files run exactly as before.

Optional integrator (a feasibility experiment, not part of the exported controller): --ki ki1,ki2 or --ti TI
(ki_j = kp_j / TI; with --ti-equal ki_1 = ki_2 = mean(kp) / TI; --ti-sign -1 flips the sign) adds q[k] = q[k-1] + T sum_j ki_j (z_j - rho_j)
to the law, u = -sum_j (kp_j (z_j - rho_j) + kd_j v_j) - q, with conditional-integration anti-windup at the
angle range (sim.simulate's `ki`). Without these options the PD law runs exactly as before.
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
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
import sim  # scripts/independent/sim.py (independent of tuner)

REPO = os.path.abspath(os.path.join(HERE, "..", "..", ".."))


class PerTrial:
    """Stands in for a (nb,) parameter array in sim.simulate, which reads it as `arr[:, None]`:
    returns the (nb, N) per-trial array instead."""

    def __init__(self, arr):
        self.arr = np.asarray(arr, float)

    def __getitem__(self, idx):
        if idx != (slice(None), None):
            raise RuntimeError("unexpected use of a per-trial parameter: %r" % (idx,))
        return self.arr


def checksum_ok(cf):
    body = {k: v for k, v in cf.items() if k != "checksum"}
    s = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(s.encode()).hexdigest() == cf["checksum"]["value"]


def load_gains_file(params_path, gains_path):
    """A tuner-gains/2 design (docs/gains-file.md) run with the nominal setpoints (cross-check only)."""
    with open(params_path) as fh:
        p = yaml.safe_load(fh)
    with open(gains_path) as fh:
        gf = yaml.safe_load(fh)
    rig = sim.Rig(params_path)
    kp = np.array([float(gf["gains"][n]["kp_rad_per_m"]) for n in rig.names])
    kd = np.array([float(gf["gains"][n]["kd_rad_s_per_m"]) for n in rig.names])
    tau = float(gf.get("derivative_filter_s", rig.tau))
    tau_r = float(gf.get("reference_filter_s", rig.tau_r))
    return p, gf, rig, kp, kd, rig.d_eq.copy(), tau, tau_r, {"design": "gains file %s" % gains_path}


def load(params_path, ctrl_path):
    with open(params_path) as fh:
        p = yaml.safe_load(fh)
    with open(ctrl_path) as fh:
        cf = yaml.safe_load(fh)
    rig = sim.Rig(params_path)                     # nominal rig: servo, sensor, limits, T, D
    names = rig.names
    byname = {b["name"]: b for b in cf["balls"]}
    kp = np.array([float(byname[n]["kp_rad_per_m"]) for n in names])
    kd = np.array([float(byname[n]["kd_rad_s_per_m"]) for n in names])
    setp = np.array([float(byname[n]["setpoint_gap_m"]) for n in names])
    tau = float(cf["derivative_filter"]["time_constant_s"])
    tau_r = float(cf["reference_filter"]["time_constant_s"])
    notes = {"checksum_ok": checksum_ok(cf), "ball_order_matches": cf["rig"]["ball_order"] == names}
    # consistency of what sim.py reads from the parameter file with what the controller file states
    sf = cf["safety"]; sv = cf["servo"]; op = cf["operating_point"]
    checks = {
        "sample_time": math.isclose(rig.T, float(cf["sample_time_s"])),
        "delay": rig.D == int(sv["computation_delay_samples"]),
        "theta0": math.isclose(rig.theta0, float(op["theta0_rad"]), rel_tol=1e-12),
        "kp3": math.isclose(rig.kp3, float(sv["kp3_N_m_per_rad"])),
        "kd3": math.isclose(rig.kd3, float(sv["kd3_N_m_s_per_rad"])),
        "derivative_on_error": rig.deriv_on_error == (sv["derivative_on"] == "error"),
        "angle_range": np.allclose(rig.angle_range, sf["angle_range_rad"], rtol=1e-12, atol=0),
        "max_rate": math.isclose(rig.max_speed, float(sf["max_rate_rad_s"]), rel_tol=1e-12),
        "sensor_range": np.allclose(rig.sensor_range, sf["sensor_range_m"]),
        "gap_window_within_sensor_range": sf["gap_window_m"][0] <= sf["sensor_range_m"][0]
                                          and sf["gap_window_m"][1] >= sf["sensor_range_m"][1],
        "trip_samples": int(sf["trip_saturated_samples"]) == sim.TRIP_SAT_SAMPLES,
        "setpoints_are_nominal_equilibrium": bool(np.allclose(setp, rig.d_eq, rtol=1e-12, atol=0)),
    }
    notes["consistency"] = checks
    notes["setpoint_minus_nominal_equilibrium_m"] = (setp - rig.d_eq).tolist()
    if str(cf.get("format_version")) == "1.3":
        notes.update(load_integrator_13(cf, rig, kp, kd, setp))
        checks = dict(checks, **notes["format_1_3_checks"])
    if not all(checks.values()) or not notes["checksum_ok"]:
        print("WARNING: consistency check failed: %s" % json.dumps(notes), file=sys.stderr)
    return p, cf, rig, kp, kd, setp, tau, tau_r, notes


# format 1.3 (structure "pid"): the law sim.simulate(..., ki=) runs, in the file's own words. The file's
# difference_equations must be exactly these lines (the same list as pid/check_pid.py's EXPECTED_EQUATIONS).
EQUATIONS_1_3 = [
    "z_j[k] = setpoint_gap_m_j - y_j[k]            (y: measured gap, m; z up-positive)",
    "v_j[k] = (tau*v_j[k-1] + z_j[k] - z_j[k-1]) / (tau + T)   (v_j[-1] = 0, z_j[-1] = z_j[0])",
    "rho_j[k] = (tau_r*rho_j[k-1] + T*r_j[k]) / (tau_r + T)   (r: reference, m; rho_j[-1] = r_j[0]; "
    "tau_r = reference_filter.time_constant_s, 0: rho = r)",
    "Q[k] = Q[k-1] + T*sum_j ki_j*(z_j[k] - rho_j[k])   (Q[-1] = 0; not updated when theta0 + u[k] computed with "
    "the update would lie at or beyond an angle limit and the update drives it further: anti-windup)",
    "u[k] = -sum_j (kp_j*(z_j[k] - rho_j[k]) + kd_j*v_j[k]) - Q[k]",
    "theta_ref[k + D] = clip(theta0 + u[k], angle_min, angle_max)  (D = computation_delay_samples)",
]
ANTI_WINDUP_1_3 = ("conditional integration: a sample whose raw command theta0 + u[k] (with the new Q) lies at or "
                   "beyond an end of angle_range_rad keeps Q[k] = Q[k-1] when the update would drive it further "
                   "that way")
TRIP_RULE = ("trip (angle command 0 rad from that sample on, latched) when any measured gap leaves gap_window_m or "
             "sensor_range_m, or when the raw angle command theta0 + u[k] lies at or beyond an end of "
             "angle_range_rad for more than trip_saturated_samples consecutive samples")


def load_integrator_13(cf, rig, kp, kd, setp):
    """Format 1.3, structure pid: per-ball ki_rad_per_m_s (ball order of the parameter file) and checks that the
    file states the law simulated here (sim.simulate's ki=: Q[k] = Q[k-1] + T sum_j ki_j (z_j - rho_j), Q[-1] = 0,
    u = -sum_j (kp_j (z_j - rho_j) + kd_j v_j) - Q, conditional integration at the angle range)."""
    names = rig.names
    byname = {b["name"]: b for b in cf["balls"]}
    ki = np.array([float(byname[n]["ki_rad_per_m_s"]) for n in names])
    ig = cf.get("integral") or {}
    ru = cf.get("rig_units") or {}
    rgu = {g["name"]: g for g in ru.get("gains", [])}
    vpm, apr = float(ru.get("sensor_V_per_m", float("nan"))), float(ru.get("angle_command_per_rad", float("nan")))
    oc = cf["provenance"]["objective_and_constraints"]
    c = {
        "format_1_3_tuner_controller": cf.get("format") == "tuner-controller",
        "structure_pid": ig.get("structure") == "pid",
        "checksum_algorithm_sha256": cf["checksum"].get("algorithm") == "sha256",
        "difference_equations_are_the_simulated_law": list(cf.get("difference_equations", [])) == EQUATIONS_1_3,
        "anti_windup_is_conditional_integration": ig.get("anti_windup") == ANTI_WINDUP_1_3,
        "integral_initial_state_0": float(ig.get("initial_state", 1.0)) == 0.0,
        "trip_rule_text": cf["safety"].get("trip_rule") == TRIP_RULE,
        "derivative_filter_backward_euler": "v[k] = (tau*v[k-1] + z[k] - z[k-1]) / (tau + T)"
                                            in cf["derivative_filter"]["discretisation"],
        "reference_filter_backward_euler": "rho[k] = (tau_r*rho[k-1] + T*r[k]) / (tau_r + T), rho[-1] = r[0]"
                                           in cf["reference_filter"]["discretisation"],
        "ki_finite": bool(np.all(np.isfinite(ki))),
        "provenance_ki_equals_balls_ki": list(map(float, oc.get("integral_gains_rad_per_m_s", []))) == ki.tolist(),
        "setpoints_equal_listed_equilibrium_gaps": [float(x) for x in cf["operating_point"]["equilibrium_gaps_m"]]
                                                   == setp.tolist(),
        "rig_unit_gains": bool(rgu) and all(
            math.isclose(float(rgu[n]["kp"]), kp[j] * apr / vpm, rel_tol=1e-9)
            and math.isclose(float(rgu[n]["kd"]), kd[j] * apr / vpm, rel_tol=1e-9)
            and math.isclose(float(rgu[n]["ki"]), ki[j] * apr / vpm, rel_tol=1e-9) for j, n in enumerate(names)),
    }
    return {"format_version": "1.3", "file_ki_rad_per_m_s": ki.tolist(), "format_1_3_checks": c,
            "box_scale_in_file": oc.get("box_scale"),
            "held_out_certificate_in_file": (oc.get("robust") or {}).get("held_out_certificate")}


def box_rig(rig, rel, um, uk, us, uo):
    """One rig of the box from its unit coordinates (each in [-1, 1]): um, uk, us (nb,) for the masses, force
    constants and rest gaps of the balls, uo (scalar) for the rig's magnet offset. rel: the scaled box
    (mass_rel, force_constant_rel, equilibrium_gap_rel, theta0_rel). The rest gap s_j is the file's nominal rest
    gap (with its offset delta0) times (1 + equilibrium_gap_rel·us_j); the offset delta = delta0 + theta0
    theta0_rel uo; dd_j follows from the lift law balancing the weight at theta0: k_j sin^2(theta0 + delta) /
    (dd_j + s_j)^2 = m_j g."""
    m = rig.m * (1 + rel["mass_rel"] * np.asarray(um, float))
    k = rig.k * (1 + rel["force_constant_rel"] * np.asarray(uk, float))
    s = rig.d_eq * (1 + rel["equilibrium_gap_rel"] * np.asarray(us, float))   # rig.d_eq: nominal rest gap at theta0
    off = rig.offset + rig.theta0 * rel["theta0_rel"] * float(uo) if rel["theta0_rel"] else rig.offset
    dd = math.sin(rig.theta0 + off) * np.sqrt(k / (m * rig.g)) - s
    return {"m": m, "k": k, "s_eq": s, "dd": dd, "offset": off}


def box_rel(p, scale):
    u = p.get("uncertainty") or {}
    assert float(u.get("gap_compensation_rel", 0.0)) == 0.0, "a gap_compensation_rel box is not supported here"
    return {"mass_rel": scale * float(u.get("mass_rel", 0.0)),
            "force_constant_rel": scale * float(u.get("force_constant_rel", 0.0)),
            "equilibrium_gap_rel": scale * float(u.get("equilibrium_gap_rel", 0.0)),
            "theta0_rel": scale * float(u.get("theta0_rel", 0.0))}, float(u.get("theta0_rel", 0.0)) != 0.0


def draw_rigs(p, rig, n, seed, scale):
    """n rigs drawn from the scaled box. RNG numpy.random.default_rng(seed); per rig: m (nb), k (nb), s (nb)
    uniform(-1, 1), then, only when the file has a theta0 tolerance, one more uniform(-1, 1) for the rig's offset
    (so a file without one draws exactly the rigs it drew before)."""
    rel, has_th = box_rel(p, scale)
    nb = rig.nb
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        um = rng.uniform(-1, 1, nb)
        uk = rng.uniform(-1, 1, nb)
        us = rng.uniform(-1, 1, nb)
        uo = rng.uniform(-1, 1) if has_th else 0.0
        r = box_rig(rig, rel, um, uk, us, uo)
        r["draw"] = i
        out.append(r)
    box = {"mass_rel": rel["mass_rel"], "force_constant_rel": rel["force_constant_rel"],
           "equilibrium_gap_rel": rel["equilibrium_gap_rel"], "theta0_rel": rel["theta0_rel"],
           "nominal_offset_rad": rig.offset, "offset_half_width_rad": rig.theta0 * rel["theta0_rel"]}
    return out, box


def vertex_rigs(p, rig, scale):
    """Every vertex of the scaled box: itertools.product((-1, 1)) over (m_1..m_nb, k_1..k_nb, s_1..s_nb[, offset]),
    the last factor fastest; the offset factor only when the file has a theta0 tolerance (2^(3 nb + 1) rigs;
    without one 2^(3 nb), the same rigs in the same order as before)."""
    import itertools
    rel, has_th = box_rel(p, scale)
    nb = rig.nb
    out = []
    for i, sg in enumerate(itertools.product((-1.0, 1.0), repeat=3 * nb + (1 if has_th else 0))):
        sg = np.array(sg)
        r = box_rig(rig, rel, sg[0:nb], sg[nb:2 * nb], sg[2 * nb:3 * nb], sg[3 * nb] if has_th else 0.0)
        r["draw"] = i
        r["signs"] = sg.tolist()
        out.append(r)
    return out


def trial_list(p, rig):
    """(label, kind, ball, signed magnitude, phase in m) for the 8 rest runs and the disturbed runs."""
    res = rig.res
    trials = [("rest phase %d/8" % q, None, 0, 0.0, q / 8 * res) for q in range(8)]
    for d in p["tuning"]["disturbances"]:
        kind = d["kind"]
        mag = float(d["magnitude_m"])
        balls = range(rig.nb) if d["ball"] == "each" else [rig.names.index(d["ball"])]
        for j in balls:
            for sg in (+1, -1):
                for ph in range(4):
                    trials.append(("%s %+g m on %s (phase %d/4)" % (kind, sg * mag, rig.names[j], ph),
                                   kind, j, sg * mag, ph / 4 * res))
    return trials


def run_rigs(rig, kp, kd, setp, tau, tau_r, rigs, trials, band, substeps, ki=None):
    nb = rig.nb
    nt = len(trials)
    N = nt * len(rigs)
    M = np.repeat(np.stack([r["m"] for r in rigs], 1), nt, 1)          # (nb, N)
    K = np.repeat(np.stack([r["k"] for r in rigs], 1), nt, 1)
    DD = np.repeat(np.stack([r["dd"] for r in rigs], 1), nt, 1)
    S = np.repeat(setp[:, None], N, 1)
    R = sim.Rig.__new__(sim.Rig)
    R.__dict__.update(rig.__dict__)
    R.m, R.k, R.c = PerTrial(M), PerTrial(K), PerTrial(np.repeat(rig.c[:, None], N, 1))
    R.G = PerTrial(DD + S)          # lift denominator dd + gap, gap = setpoint - z
    R.d_eq = PerTrial(S)            # controller setpoint, true gap at z = 0, strike at z >= setpoint
    R.tau_r = tau_r
    OFF = np.repeat(np.array([float(r.get("offset", rig.offset)) for r in rigs]), nt)   # each rig's magnet offset
    kind = [t[1] for t in trials] * len(rigs)
    ball = np.array([t[2] for t in trials] * len(rigs))
    mag = np.array([t[3] for t in trials] * len(rigs))
    phase = np.array([t[4] for t in trials] * len(rigs))
    out = sim.simulate(R, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau,
                       kind=kind, ball=ball, mag=mag, phase=phase, duration=1.0, t_dist=0.1,
                       substeps=substeps, ki=None if ki is None else np.repeat(np.asarray(ki, float)[:, None], N, 1),
                       theta_offset=None if (not np.any(OFF) and rig.offset == 0.0) else OFF)
    fail = out["fail"].reshape(len(rigs), nt)
    tfail = out["tfail"].reshape(len(rigs), nt)
    pp = out["pp"].reshape(nb, len(rigs), nt)
    results = []
    for i, r in enumerate(rigs):
        bad = []
        for t in range(nt):
            f = int(fail[i, t])
            if f:
                bad.append({"run": trials[t][0], "how": sim.FAIL_NAMES[f], "t_s": float(tfail[i, t])})
            elif np.any(pp[:, i, t] > band):
                bad.append({"run": trials[t][0],
                            "how": ("more restless than the rest band at rest" if trials[t][1] is None
                                    else "still moving at the end"),
                            "pp_m": pp[:, i, t].tolist()})
        ok_pp = pp[:, i, :][:, fail[i] == 0]
        results.append({"draw": r["draw"], "passed": not bad, "failures": bad,
                        "m_kg": r["m"].tolist(), "k_N_m2": r["k"].tolist(), "s_eq_m": r["s_eq"].tolist(),
                        "dd_m": r["dd"].tolist(), "offset_rad": float(r.get("offset", rig.offset)),
                        "max_rest_window_pp_m": float(ok_pp.max()) if ok_pp.size else None,
                        "max_rest_window_pp_at_rest_m": float(np.nanmax(np.where(fail[i, :8] == 0, pp[:, i, :8], np.nan)))
                        if np.any(fail[i, :8] == 0) else None})
    return results


TALLY = {"struck yoke": "struck", "left the sensor range": "range", "tripped": "trip", "diverged": "diverged",
         "more restless than the rest band at rest": "still moving", "still moving at the end": "still moving"}


def tally(results, t_dist=0.1):
    """Failure reasons: of each failing rig's first failed run (trial order: rest runs first), and of every
    failed run; and where the failing rigs fail (a rest run, or only disturbed runs; and whether a failed
    disturbed run ended before the disturbance at t_dist, i.e. at start-up)."""
    first = {}; runs = {}
    where = {"fails_at_rest": 0, "only_disturbed": 0, "disturbed_runs_failed_before_disturbance": 0,
             "disturbed_runs_failed_after_disturbance": 0, "disturbed_runs_still_moving": 0}
    for r in results:
        if r["passed"]:
            continue
        k = TALLY[r["failures"][0]["how"]]
        first[k] = first.get(k, 0) + 1
        for b in r["failures"]:
            k = TALLY[b["how"]]
            runs[k] = runs.get(k, 0) + 1
            if not b["run"].startswith("rest"):
                if "t_s" not in b:
                    where["disturbed_runs_still_moving"] += 1
                elif b["t_s"] < t_dist:
                    where["disturbed_runs_failed_before_disturbance"] += 1
                else:
                    where["disturbed_runs_failed_after_disturbance"] += 1
        if any(b["run"].startswith("rest") for b in r["failures"]):
            where["fails_at_rest"] += 1
        else:
            where["only_disturbed"] += 1
    return {"first_failure_of_failing_rigs": first, "all_failed_runs": runs, "where": where}


def slim(report):
    """Drop per_rig; keep the failures (each with its first 5 failed runs and their count) and the 20 passing
    rigs whose largest rest-window peak-to-peak came closest to the band."""
    per = report.pop("per_rig")
    ok = sorted((r for r in per if r["passed"]), key=lambda r: -(r["max_rest_window_pp_m"] or 0))
    report["nearest_misses"] = ok[:20]
    for r in report["failures"]:
        r["failed_runs"] = len(r["failures"])
        r["failures"] = r["failures"][:5]
    return report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default=os.path.join(REPO, "results/rig-as-built/sun2018-calibrated.yaml"))
    ap.add_argument("--controller", default=os.path.join(REPO, "results/rig-as-built/robust-controller-x0.05.yaml"))
    ap.add_argument("--gains-file", default=None,
                    help="cross-check: run a tuner-gains/2 design (nominal setpoints) instead of --controller")
    ap.add_argument("--scale", type=float, default=0.05)
    ap.add_argument("--rigs", type=int, default=299)
    ap.add_argument("--seed", type=int, default=20240917)
    ap.add_argument("--substeps", type=int, default=2, help="RK4 steps a sample (2: the package's default)")
    ap.add_argument("--batch", type=int, default=10, help="rigs per vectorised simulation")
    ap.add_argument("--time-limit", type=float, default=None, help="stop starting batches after this many s")
    ap.add_argument("--nominal", action="store_true", help="also run the nominal rig (scale 0) first")
    ap.add_argument("--vertices", action="store_true", help="run every vertex of the scaled box instead of draws")
    ap.add_argument("--no-per-rig", action="store_true",
                    help="leave every rig's record out of the JSON (keep the failures and the 20 nearest misses)")
    ap.add_argument("--ki", default=None, help="integral gains ki1,ki2 (ball order), rad/(m s); default: none (PD)")
    ap.add_argument("--ti", type=float, default=None, help="integral time TI, s: ki_j = kp_j / TI")
    ap.add_argument("--ti-equal", action="store_true", help="with --ti: ki_1 = ki_2 = mean(kp) / TI")
    ap.add_argument("--ti-sign", type=int, default=1, choices=(1, -1),
                    help="with --ti: multiply ki by this sign (-1: the opposite sign to kp; default +1)")
    ap.add_argument("--out", default=None, help="JSON report path")
    a = ap.parse_args(argv)
    if a.ki is not None and a.ti is not None:
        ap.error("--ki or --ti, not both")
    t0 = time.time()
    if a.gains_file:
        a.controller = None
        p, cf, rig, kp, kd, setp, tau, tau_r, notes = load_gains_file(a.params, a.gains_file)
    else:
        p, cf, rig, kp, kd, setp, tau, tau_r, notes = load(a.params, a.controller)
    band = float(p["tuning"]["max_rest_jitter_m"])
    ki = None
    if a.ki is not None:
        ki = np.array([float(x) for x in a.ki.split(",")])
        if len(ki) != rig.nb:
            ap.error("need %d integral gains" % rig.nb)
    elif a.ti is not None:
        ki = a.ti_sign * (np.full(rig.nb, float(np.mean(kp)) / a.ti) if a.ti_equal else kp / a.ti)
    if "file_ki_rad_per_m_s" in notes:            # a format-1.3 pid controller: its own integrator
        if ki is not None:
            ap.error("the controller file (format 1.3) carries its own ki; --ki / --ti are for PD files")
        ki = np.array(notes["file_ki_rad_per_m_s"], float)
    trials = trial_list(p, rig)
    rigs, box = draw_rigs(p, rig, a.rigs, a.seed, a.scale)
    if a.vertices:
        rigs = vertex_rigs(p, rig, a.scale)
    report = {"vertices": a.vertices, "params": a.params, "controller": a.controller, "gains_file": a.gains_file, "scale": a.scale, "box": box, "seed": a.seed,
              "rng": "numpy.random.default_rng(seed); per rig: m (nb), k (nb), s_eq (nb) uniform(-1, 1)"
                     + (", then the magnet offset (1) uniform(-1, 1)" if box["theta0_rel"] else ""),
              "substeps": a.substeps, "rest_band_m": band, "gains": [kp.tolist(), kd.tolist()],
              "tau_s": tau, "tau_r_s": tau_r, "setpoints_m": setp.tolist(), "notes": notes,
              "runs_per_rig": len(trials), "numpy": np.__version__,
              "integrator": None if ki is None else {
                  "ki_rad_per_m_s": ki.tolist(), "ti_s": a.ti, "ti_equal": bool(a.ti_equal and a.ti is not None),
                  "ti_sign": a.ti_sign if a.ti is not None else None,
                  **({"source": "controller file (format 1.3, structure pid)"} if "file_ki_rad_per_m_s" in notes else {}),
                  "law": "q[k] = q[k-1] + T sum_j ki_j (z_j - rho_j), q[-1] = 0; u = -sum_j (kp_j (z_j - rho_j) + "
                         "kd_j v_j) - q; conditional integration: the increment is undone when theta0 + u is at/beyond "
                         "an end of the angle range and the increment drives it further"}}
    if a.nominal:
        nom = {"draw": -1, "m": rig.m.copy(), "k": rig.k.copy(), "s_eq": rig.d_eq.copy(), "dd": rig.dd.copy(),
               "offset": rig.offset}
        report["nominal"] = run_rigs(rig, kp, kd, setp, tau, tau_r, [nom], trials, band, a.substeps, ki)[0]
        print("nominal rig: passed=%s  %s" % (report["nominal"]["passed"], report["nominal"]["failures"]), flush=True)
    results = []
    for b0 in range(0, len(rigs), a.batch):
        if a.time_limit is not None and time.time() - t0 > a.time_limit:
            break
        tb = time.time()
        res = run_rigs(rig, kp, kd, setp, tau, tau_r, rigs[b0:b0 + a.batch], trials, band, a.substeps, ki)
        results += res
        npass = sum(r["passed"] for r in results)
        print("rigs %d-%d: %.1f s; so far %d of %d passed" % (b0, b0 + len(res) - 1, time.time() - tb,
                                                           npass, len(results)), flush=True)
        for r in res:
            if not r["passed"]:
                print("  FAIL draw %d: %s" % (r["draw"], r["failures"][:4]), flush=True)
    wall = time.time() - t0
    npass = sum(r["passed"] for r in results)
    report.update({"rigs_run": len(results), "passed": npass, "failed": len(results) - npass,
                   "wall_time_s": wall,
                   "largest_rest_window_pp_m": max(r["max_rest_window_pp_m"] or 0 for r in results) if results else None,
                   "failure_tally": tally(results),
                   "failures": [r for r in results if not r["passed"]], "per_rig": results})
    if len(results) and npass == len(results):
        report["scenario_epsilon_beta_0.05"] = 1 - 0.05 ** (1 / len(results))
    print("passed %d of %d rigs (seed %d, scale %g, %d RK4 steps a sample), wall %.0f s"
          % (npass, len(results), a.seed, a.scale, a.substeps, wall))
    print("failure tally: %s" % json.dumps(report["failure_tally"]))
    if a.no_per_rig:
        slim(report)
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(report, fh, indent=1)
    return report


if __name__ == "__main__":
    main()
