#!/usr/bin/env python3
"""Independent check of results/rig-as-built/truth.json / truth.md (the rig behind problems/sun2018-liftoff.yaml).

What it checks, without importing or reading the `tuner` package:

1. The mismatch between the true rig (masses, force constants, gap compensations and magnet angle offset of
   truth.json's mismatch.rig, cross-checked against the 6-digit header of problems/sun2018-liftoff.yaml) and
   the calibrated model results/rig-as-built/sun2018-calibrated.yaml (--calibrated), recomputed from the lift law
   F = k sin^2(theta + offset) / (dd + gap)^2, theta the servo angle, offset the magnet's angle offset against
   the servo (the rig's: mismatch.rig.theta_offset_rad; the model's: the file's magnet.offset_deg, default 0):
     rest gap at the commanded theta0   s = sin(theta0 + offset) sqrt(k/(m g)) - dd
     distance                            G = dd + s
     angle-gain factor                   b_model/b_rig - 1 = tan(theta0 + off_cal)/tan(theta0 + off_rig) - 1
                                         (b = 2 g cot(theta0 + offset))
   (also by finite differences of the lift law), compared with mismatch.balls[].rest_gap_rel, distance_rel
   and mismatch.angle_gain_rel; and the calibrated box (the file's uncertainty: per ball m (mass_rel), k
   (force_constant_rel), rest gap s = s_nom (1 +- equilibrium_gap_rel), one offset off_cal +- theta0 theta0_rel
   for the rig, dd = sin(theta0 + offset) sqrt(k/(m g)) - s), over its 2^(3 nb + 1) vertices (2^(3 nb) without a
   theta0 tolerance): the ranges of s/s_cal - 1, G/G_cal - 1 and tan(theta0 + off_cal)/tan(theta0 + offset) - 1,
   the offset's half-width theta0 theta0_rel, and whether the rig lies inside each, compared with
   mismatch.calibrated_offset_deg, offset_box_deg, offset_inside, angle_gain_box_rel, angle_gain_inside and
   balls[].rest_gap_box_rel, distance_box_rel, rest_gap_inside, distance_inside (when truth.json has them; an
   older truth.json without them is still checked on the rest). As side checks: the rig lies in
   problems/sun2018.yaml's uncertainty box, and both the rig and the calibrated model reproduce the lift-off
   points of the data file (residuals in units of the stated standard uncertainties).

2. Each design of truth.json "designs" on the true rig, with certify.py's acceptance rule: 8 undisturbed rest
   runs at quantisation phases q/8 of a resolution, plus every tuning.disturbances entry of the design's
   parameter file on each ball, both signs, at 4 phases p/4 (1 s runs, disturbance at 0.1 s). A run passes if
   no strike, no sensor-range exit, no trip, finite, and every ball's peak-to-peak over the last 10 % is
   <= tuning.max_rest_jitter_m. The simulator is scripts/independent/sim.py's `simulate`, unchanged, with its
   `theta_offset=` (lift only) and `ki=` (tuner-gains/3) options. The controller (setpoints = the parameter
   file's nominal equilibrium gaps at theta0 with its magnet.offset_deg, servo, sensor, limits, T, D) comes from the
   parameter file, the
   gains and time constants from the design file; the physics (m, k, dd, offset) is the true rig's. z is
   measured from the setpoint (sim's G = dd_true + setpoint, d_eq = setpoint), so every run starts with the
   balls at rest at the setpoints and the servo at theta0. Run at 2 and 4 RK4 steps a sample. A design whose
   design or parameter file does not exist (a truth.json older than the tree) is skipped with a note, and the
   report's "complete" is then false.

Run (about 1 min, single thread):
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 \
        .venv/bin/python scripts/independent/truth/check_truth.py \
        [--substeps 2 4] [--out scripts/independent/truth/check_truth.json] [--no-controls]
        [--truth results/rig-as-built/truth.json] [--calibrated results/rig-as-built/sun2018-calibrated.yaml]
(controls, 2 RK4 steps: each design on the true rig with the offset set to 0 and to 3x.)
"""
import argparse
import json
import math
import os
import re
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
import sim  # scripts/independent/sim.py

REPO = os.path.abspath(os.path.join(HERE, "..", "..", ".."))
DEG = math.pi / 180
CAL = "results/rig-as-built/sun2018-calibrated.yaml"


def rp(path):
    return os.path.join(REPO, path)


def yload(path):
    with open(rp(path)) as fh:
        return yaml.safe_load(fh)


# ----------------------------------------------------------------------------- part 1
def header_rig(path):
    """The rig as printed (6 digits) in the lift-off data file's header."""
    txt = open(rp(path)).read()
    out = {}
    for name in ("left", "right"):
        mo = re.search(r"#\s+%s: mass ([0-9.eE+-]+) kg, force constant ([0-9.eE+-]+) N m2, gap compensation "
                       r"([0-9.eE+-]+) mm" % name, txt)
        out[name] = {"m": float(mo.group(1)), "k": float(mo.group(2)), "dd": float(mo.group(3)) * 1e-3}
    mo = re.search(r"magnet angle offset ([0-9.eE+-]+) deg", txt)
    out["offset_deg"] = float(mo.group(1))
    return out


def box_vertices(cal, th0, g):
    """The calibrated file's box at its vertices (own code, from the box's definition): per ball m = m0 (1 +- mass_rel),
    k = k0 (1 +- force_constant_rel), rest gap s = s_nom (1 +- equilibrium_gap_rel) with s_nom = sin(theta0 + off0)
    sqrt(k0/(m0 g)) - dd0 the file's nominal rest gap, one offset off = off0 +- theta0 theta0_rel for the rig (a factor
    only when theta0_rel > 0), dd = sin(theta0 + off) sqrt(k/(m g)) - s. Returns (off (V,), s (V, nb), G (V, nb))."""
    import itertools
    u = cal.get("uncertainty") or {}
    assert float(u.get("gap_compensation_rel", 0.0)) == 0.0
    rm, rk, rs, rt = (float(u.get(x, 0.0)) for x in ("mass_rel", "force_constant_rel", "equilibrium_gap_rel",
                                                      "theta0_rel"))
    off0 = float(cal["magnet"].get("offset_deg", 0.0)) * DEG
    m0 = np.array([b["mass_kg"] for b in cal["balls"]], float)
    k0 = np.array([b["force_constant_N_m2"] for b in cal["balls"]], float)
    dd0 = np.array([b["gap_compensation_m"] for b in cal["balls"]], float)
    nb = len(m0)
    s_nom = math.sin(th0 + off0) * np.sqrt(k0 / (m0 * g)) - dd0
    offs, S, G = [], [], []
    for sg in itertools.product((-1.0, 1.0), repeat=3 * nb + (1 if rt else 0)):
        sg = np.array(sg)
        m = m0 * (1 + rm * sg[:nb]); k = k0 * (1 + rk * sg[nb:2 * nb]); s = s_nom * (1 + rs * sg[2 * nb:3 * nb])
        off = off0 + th0 * rt * sg[3 * nb] if rt else off0
        dd = math.sin(th0 + off) * np.sqrt(k / (m * g)) - s
        # the vertex's rest gap at the servo's theta0 and its distance, from the lift law (not from s directly)
        Gv = math.sin(th0 + off) * np.sqrt(k / (m * g))
        offs.append(off); S.append(Gv - dd); G.append(Gv)
    return np.array(offs), np.array(S), np.array(G)


def part1(truth, cal_path=CAL):
    mm = truth["mismatch"]
    r = mm["rig"]
    cal = yload(cal_path)
    nom = yload("problems/sun2018.yaml")
    g = float(cal["gravity_m_s2"])
    th0 = float(cal["magnet"]["theta0_deg"]) * DEG
    off_c = float(cal["magnet"].get("offset_deg", 0.0)) * DEG      # the calibrated model's magnet offset
    names = [b["name"] for b in cal["balls"]]
    m_r, k_r, dd_r = (np.array(r[x], float) for x in ("mass_kg", "force_constant_N_m2", "gap_compensation_m"))
    off = float(r["theta_offset_rad"])
    m_c = np.array([b["mass_kg"] for b in cal["balls"]], float)
    k_c = np.array([b["force_constant_N_m2"] for b in cal["balls"]], float)
    dd_c = np.array([b["gap_compensation_m"] for b in cal["balls"]], float)

    # rest gaps, distances
    s_r = math.sin(th0 + off) * np.sqrt(k_r / (m_r * g)) - dd_r
    s_c = math.sin(th0 + off_c) * np.sqrt(k_c / (m_c * g)) - dd_c
    G_r, G_c = dd_r + s_r, dd_c + s_c
    # angle gain: analytic and by central differences of the lift law, b = dF/dtheta / m at the rest gap
    gain_an = math.tan(th0 + off_c) / math.tan(th0 + off) - 1
    hth = 1e-6

    def b_fd(m, k, dd, s, o):
        F = lambda th: k * math.sin(th + o) ** 2 / (dd + s) ** 2
        return (F(th0 + hth) - F(th0 - hth)) / (2 * hth) / m

    def a_fd(m, k, dd, s, o):   # stiffness: -dF/dgap / m ... gap up => force down; a = 2 g / G
        hz = 1e-9
        F = lambda x: k * math.sin(th0 + o) ** 2 / (dd + x) ** 2
        return -(F(s + hz) - F(s - hz)) / (2 * hz) / m

    b_r = np.array([b_fd(m_r[j], k_r[j], dd_r[j], s_r[j], off) for j in range(2)])
    b_c = np.array([b_fd(m_c[j], k_c[j], dd_c[j], s_c[j], off_c) for j in range(2)])
    a_r = np.array([a_fd(m_r[j], k_r[j], dd_r[j], s_r[j], off) for j in range(2)])
    a_c = np.array([a_fd(m_c[j], k_c[j], dd_c[j], s_c[j], off_c) for j in range(2)])
    # equilibrium force check
    F_r = k_r * math.sin(th0 + off) ** 2 / G_r ** 2 - m_r * g
    F_c = k_c * math.sin(th0 + off_c) ** 2 / G_c ** 2 - m_c * g
    # the calibrated box at its vertices
    v_off, v_s, v_G = box_vertices(cal, th0, g)
    rest_box = [[float(v_s[:, j].min() / s_c[j] - 1), float(v_s[:, j].max() / s_c[j] - 1)] for j in range(len(names))]
    dist_box = [[float(v_G[:, j].min() / G_c[j] - 1), float(v_G[:, j].max() / G_c[j] - 1)] for j in range(len(names))]
    gain_v = math.tan(th0 + off_c) / np.tan(th0 + v_off) - 1
    gain_box = [float(gain_v.min()), float(gain_v.max())]
    th_rel_c = float((cal.get("uncertainty") or {}).get("theta0_rel", 0.0))
    off_box = th0 * th_rel_c

    def close(mine, tv, rel=1e-6, ab=1e-9):
        if isinstance(mine, (list, tuple)):
            return all(close(a, b, rel, ab) for a, b in zip(mine, tv)) and len(mine) == len(tv)
        return abs(mine - tv) <= ab + rel * abs(tv)

    missing = []

    def cmp_new(mine, d, key, kind="num"):
        """compare with truth.json's key when present (None: absent, an older truth.json)."""
        if key not in d:
            missing.append(key)
            return {"mine": mine, "truth": None, "agree": None}
        tv = d[key]
        if kind == "bool":
            ok = bool(mine) == bool(tv)
        elif kind == "deg":
            ok = math.isclose(mine, tv, rel_tol=1e-12, abs_tol=1e-15)
        else:
            ok = close(mine, tv)
        return {"mine": mine, "truth": tv, "agree": bool(ok)}

    balls = []
    for j, n in enumerate(names):
        tb = mm["balls"][j]
        assert tb["ball"] == n
        mine = {"rest_gap_m": {"rig": s_r[j], "calibrated": s_c[j]},
                "rest_gap_rel": s_r[j] / s_c[j] - 1,
                "distance_m": {"rig": G_r[j], "calibrated": G_c[j]},
                "distance_rel": G_r[j] / G_c[j] - 1,
                "angle_gain_rel_finite_difference": b_r[j] / b_c[j] - 1,
                "stiffness_rel_finite_difference (a = 2g/G)": a_r[j] / a_c[j] - 1,
                "stiffness_rel_from_G": G_c[j] / G_r[j] - 1,
                "residual_force_at_rest_N": {"rig": F_r[j], "calibrated": F_c[j]},
                "residual_force_at_rest_rel": {"rig": F_r[j] / (m_r[j] * g), "calibrated": F_c[j] / (m_c[j] * g)},
                "rest_gap_box_rel": rest_box[j], "distance_box_rel": dist_box[j],
                "rest_gap_inside": bool(rest_box[j][0] <= s_r[j] / s_c[j] - 1 <= rest_box[j][1]),
                "distance_inside": bool(dist_box[j][0] <= G_r[j] / G_c[j] - 1 <= dist_box[j][1])}
        cmp = {}
        for key in ("rest_gap_rel", "distance_rel"):
            cmp[key] = {"mine": mine[key], "truth": tb[key], "abs_diff": abs(mine[key] - tb[key]),
                        "agree": abs(mine[key] - tb[key]) <= 1e-9 + 1e-6 * abs(tb[key])}
        for key in ("rig", "calibrated"):
            cmp["rest_gap_m_" + key] = {"mine": mine["rest_gap_m"][key], "truth": tb["rest_gap_m"][key],
                                        "agree": math.isclose(mine["rest_gap_m"][key], tb["rest_gap_m"][key],
                                                              rel_tol=1e-9)}
            cmp["distance_m_" + key] = {"mine": mine["distance_m"][key], "truth": tb["distance_m"][key],
                                        "agree": math.isclose(mine["distance_m"][key], tb["distance_m"][key],
                                                              rel_tol=1e-9)}
        for key in ("rest_gap_box_rel", "distance_box_rel"):
            cmp[key] = cmp_new(mine[key], tb, key)
        for key in ("rest_gap_inside", "distance_inside"):
            cmp[key] = cmp_new(mine[key], tb, key, "bool")
        balls.append({"ball": n, "mine": mine, "compare": cmp})

    gain_cmp = {"mine": gain_an, "truth": mm["angle_gain_rel"], "abs_diff": abs(gain_an - mm["angle_gain_rel"]),
                "agree": abs(gain_an - mm["angle_gain_rel"]) <= 1e-9}
    off_cmp = {"mine_deg": off / DEG, "truth_deg": mm["magnet_offset_deg"],
               "agree": math.isclose(off / DEG, mm["magnet_offset_deg"], rel_tol=1e-12)}
    # the calibrated model's offset and the box in the offset and the angle gain (truth.json's newer keys)
    new_cmp = {"calibrated_offset_deg": cmp_new(off_c / DEG, mm, "calibrated_offset_deg", "deg"),
               "offset_box_deg": cmp_new(off_box / DEG, mm, "offset_box_deg", "deg"),
               "offset_inside": cmp_new(bool(abs(off - off_c) <= off_box), mm, "offset_inside", "bool"),
               "angle_gain_box_rel": cmp_new(gain_box, mm, "angle_gain_box_rel"),
               "angle_gain_inside": cmp_new(bool(gain_box[0] <= gain_an <= gain_box[1]), mm, "angle_gain_inside",
                                            "bool")}
    cu0 = cal.get("uncertainty") or {}
    box_mine = {"equilibrium_gap_rel": float(cu0.get("equilibrium_gap_rel", 0.0)),
                "force_constant_rel": float(cu0.get("force_constant_rel", 0.0)),
                "distance_rel_from_k": math.sqrt(1 + float(cu0.get("force_constant_rel", 0.0))) - 1,
                "theta0_rel": th_rel_c}
    tbox = mm.get("box") or {}
    new_cmp["box"] = {k: cmp_new(v, tbox, k) for k, v in box_mine.items()}

    # header of the data file vs truth.json's rig (6 significant digits)
    hdr = header_rig("problems/sun2018-liftoff.yaml")
    hdr_ok = {}
    for j, n in enumerate(names):
        for key, arr in (("m", m_r), ("k", k_r), ("dd", dd_r)):
            hdr_ok["%s.%s" % (n, key)] = {"header": hdr[n][key], "truth_json": float(arr[j]),
                                         "agree_6_digits": math.isclose(hdr[n][key], float(arr[j]), rel_tol=6e-6)}
    hdr_ok["offset_deg"] = {"header": hdr["offset_deg"], "truth_json": off / DEG,
                            "agree_4_digits": abs(hdr["offset_deg"] - off / DEG) < 6e-5}

    # inside problems/sun2018.yaml's box?
    u = nom["uncertainty"]
    m_n = np.array([b["mass_kg"] for b in nom["balls"]]); k_n = np.array([b["force_constant_N_m2"] for b in nom["balls"]])
    dd_n = np.array([b["gap_compensation_m"] for b in nom["balls"]])
    th_n = float(nom["magnet"]["theta0_deg"]) * DEG
    box = {"mass_rel": (m_r / m_n - 1).tolist(), "mass_bound": u["mass_rel"],
           "force_constant_rel": (k_r / k_n - 1).tolist(), "force_constant_bound": u["force_constant_rel"],
           "gap_compensation_rel": (dd_r / dd_n - 1).tolist(), "gap_compensation_bound": u["gap_compensation_rel"],
           "theta_rel": (off - float(nom["magnet"].get("offset_deg", 0.0)) * DEG) / th_n, "theta_bound": u["theta0_rel"]}
    box["inside"] = bool(np.all(np.abs(box["mass_rel"]) <= u["mass_rel"]) and
                         np.all(np.abs(box["force_constant_rel"]) <= u["force_constant_rel"]) and
                         np.all(np.abs(box["gap_compensation_rel"]) <= u["gap_compensation_rel"]) and
                         abs(box["theta_rel"]) <= u["theta0_rel"])

    # lift-off points: predicted angle theta = asin((dd + gap) sqrt(m g / k)) - offset
    data = yload("problems/sun2018-liftoff.yaml")
    sd = float(data["angle_sd_deg"])
    gsd = float(data["gap_sd_m"])
    pts = []
    for pt in data["points"]:
        j = names.index(pt["ball"])
        x = float(pt["gap_m"])
        rec = {"ball": pt["ball"], "gap_m": x, "angle_deg": pt["angle_deg"]}
        for lab, mj, kj, ddj, oj in (("rig", m_r[j], k_r[j], dd_r[j], off),
                                     ("calibrated", m_c[j], k_c[j], dd_c[j], off_c)):
            v = (ddj + x) * math.sqrt(mj * g / kj)
            th = (math.asin(v) - oj) / DEG
            # combined standard uncertainty of the angle: its own sd and the gap's sd through d theta / d gap
            sdc = math.hypot(sd, math.sqrt(mj * g / kj) / math.sqrt(1 - v * v) * gsd / DEG)
            rec[lab + "_residual_deg"] = pt["angle_deg"] - th
            rec[lab + "_residual_combined_sd"] = (pt["angle_deg"] - th) / sdc
        pts.append(rec)

    def tolist(d):
        if isinstance(d, dict):
            return {k: tolist(v) for k, v in d.items()}
        if isinstance(d, (list, tuple)):
            return [tolist(v) for v in d]
        if isinstance(d, (np.floating, np.integer, np.bool_)):
            return d.item()
        return d

    # the calibrated box (3 sd of the fit) for the truth.md comparison: G = sin(theta0 + offset) sqrt(k/(m g))
    # (the "from_k..." bounds leave the offset's tolerance out; "vertex_ranges" has it)
    cu = dict(cal["uncertainty"]); cu.setdefault("theta0_rel", 0.0)
    cbox = {"rest_gap_rel_bound": cu["equilibrium_gap_rel"],
            "distance_rel_from_k_only": [math.sqrt(1 - cu["force_constant_rel"]) - 1,
                                         math.sqrt(1 + cu["force_constant_rel"]) - 1],
            "distance_rel_from_k_and_m": [math.sqrt((1 - cu["force_constant_rel"]) / (1 + cu["mass_rel"])) - 1,
                                          math.sqrt((1 + cu["force_constant_rel"]) / (1 - cu["mass_rel"])) - 1],
            "theta0_rel": cu["theta0_rel"], "truth_json_box": mm["box"],
            "calibrated_offset_deg": off_c / DEG, "offset_half_width_deg": off_box / DEG,
            "vertices": int(len(v_off)),
            "vertex_ranges": {"rest_gap_rel": rest_box, "distance_rel": dist_box, "angle_gain_rel": gain_box}}
    cbox["rest_gaps_inside"] = bool(all(abs(b["mine"]["rest_gap_rel"]) <= cu["equilibrium_gap_rel"] for b in balls))
    cbox["distances_inside_k_and_m"] = bool(all(cbox["distance_rel_from_k_and_m"][0] <= b["mine"]["distance_rel"]
                                                <= cbox["distance_rel_from_k_and_m"][1] for b in balls))
    cbox["inside_every_quantity_vertices"] = bool(
        all(b["mine"]["rest_gap_inside"] and b["mine"]["distance_inside"] for b in balls)
        and new_cmp["offset_inside"]["mine"] and new_cmp["angle_gain_inside"]["mine"])
    out = {"theta0_deg": th0 / DEG, "calibrated_file": cal_path, "calibrated_box": cbox, "magnet_offset": off_cmp,
           "angle_gain_rel": gain_cmp, "balls": balls,
           "liftoff_header_vs_truth_json": hdr_ok, "rig_in_sun2018_box": box, "liftoff_points": pts,
           "calibrated_box_compare": new_cmp, "truth_json_keys_missing": sorted(set(missing))}
    flat = [c for b in balls for c in b["compare"].values()] + \
        [c for k, c in new_cmp.items() if k != "box"] + list(new_cmp["box"].values())
    out["all_agree"] = bool(gain_cmp["agree"] and off_cmp["agree"] and
                            all(c["agree"] for c in flat if c["agree"] is not None))
    return tolist(out)


# ----------------------------------------------------------------------------- part 2
def trial_list(p, names, res):
    trials = [("rest phase %d/8" % q, None, 0, 0.0, q / 8 * res) for q in range(8)]
    for d in p["tuning"]["disturbances"]:
        mag = float(d["magnitude_m"])
        balls = range(len(names)) if d["ball"] == "each" else [names.index(d["ball"])]
        for j in balls:
            for sg in (+1, -1):
                for ph in range(4):
                    trials.append(("%s %+g m on %s (phase %d/4)" % (d["kind"], sg * mag, names[j], ph),
                                   d["kind"], j, sg * mag, ph / 4 * res))
    return trials


def judge_design(des, truth_rig, substeps):
    p = yload(des["parameter_file"])
    gf = yload(des["design_file"])
    rig = sim.Rig(rp(des["parameter_file"]))            # servo, sensor, limits, T, D, setpoints (nominal eq.)
    names = rig.names
    fmt = gf["format"]
    assert fmt in ("tuner-gains/2", "tuner-gains/3"), fmt
    assert gf.get("rig", rig.name) == rig.name
    kp = np.array([float(gf["gains"][n]["kp_rad_per_m"]) for n in names])
    kd = np.array([float(gf["gains"][n]["kd_rad_s_per_m"]) for n in names])
    ki = np.array([float(gf["gains"][n]["ki_rad_per_m_s"]) for n in names]) if fmt == "tuner-gains/3" else None
    tau = float(gf.get("derivative_filter_s", rig.tau))
    tau_r = float(gf.get("reference_filter_s", rig.tau_r))
    setp = rig.d_eq.copy()
    band = float(p["tuning"]["max_rest_jitter_m"])
    # the true rig's physics, measured from the controller's setpoint
    m_t = np.array(truth_rig["mass_kg"], float)
    k_t = np.array(truth_rig["force_constant_N_m2"], float)
    dd_t = np.array(truth_rig["gap_compensation_m"], float)
    off = float(truth_rig["theta_offset_rad"])
    R = sim.Rig.__new__(sim.Rig)
    R.__dict__.update(rig.__dict__)
    R.m, R.k, R.G, R.d_eq, R.tau_r = m_t, k_t, dd_t + setp, setp, tau_r
    s_true = math.sin(rig.theta0 + off) * np.sqrt(k_t / (m_t * rig.g)) - dd_t
    trials = trial_list(p, names, rig.res)
    N = len(trials)
    t0 = time.time()
    out = sim.simulate(R, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau,
                       kind=[t[1] for t in trials], ball=np.array([t[2] for t in trials]),
                       mag=np.array([t[3] for t in trials]), phase=np.array([t[4] for t in trials]),
                       duration=1.0, t_dist=0.1, substeps=substeps,
                       ki=None if ki is None else np.repeat(ki[:, None], N, 1),
                       theta_offset=np.full(N, off))
    wall = time.time() - t0
    runs = []
    for i, t in enumerate(trials):
        f = int(out["fail"][i])
        pp = out["pp"][:, i]
        how = sim.FAIL_NAMES[f] if f else ("still moving" if np.any(pp > band) else None)
        runs.append({"run": t[0], "failed": how is not None, "how": how,
                     "t_fail_s": None if not f else float(out["tfail"][i]),
                     "pp_m": pp.tolist() if not f else None})
    nfail = sum(r["failed"] for r in runs)
    nrest_fail = sum(r["failed"] for r in runs[:8])
    ndist_fail = nfail - nrest_fail
    ok_pp = [max(r["pp_m"]) for r in runs if r["pp_m"] is not None]
    return {"design": des["design"], "parameter_file": des["parameter_file"], "design_file": des["design_file"],
            "format": fmt, "substeps": substeps, "kp": kp.tolist(), "kd": kd.tolist(),
            "parameter_file_magnet_offset_rad": rig.offset, "true_magnet_offset_rad": off,
            "ki": None if ki is None else ki.tolist(), "tau_s": tau, "tau_r_s": tau_r,
            "setpoints_m": setp.tolist(), "true_rest_gaps_m": s_true.tolist(),
            "setpoint_minus_true_rest_gap_m": (setp - s_true).tolist(), "band_m": band,
            "runs": len(runs), "failed_runs": nfail, "failed_rest_runs": nrest_fail,
            "failed_disturbed_runs": ndist_fail,
            "failed_runs_counting_rest_as_one": (1 if nrest_fail else 0) + ndist_fail,
            "passed": nfail == 0, "largest_pp_of_unfailed_runs_m": max(ok_pp) if ok_pp else None,
            "failure_modes": {k: sum(1 for r in runs if r["how"] == k) for k in set(r["how"] for r in runs) if k},
            "failure_time_range_s": [min(r["t_fail_s"] for r in runs if r["t_fail_s"] is not None),
                                     max(r["t_fail_s"] for r in runs if r["t_fail_s"] is not None)]
            if any(r["t_fail_s"] is not None for r in runs) else None,
            "wall_s": wall, "per_run": runs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--truth", default="results/rig-as-built/truth.json")
    ap.add_argument("--substeps", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--out", default=os.path.join(HERE, "check_truth.json"))
    ap.add_argument("--no-controls", action="store_true", help="skip the offset-0 / offset-x3 control runs")
    ap.add_argument("--calibrated", default=CAL,
                    help="the calibrated parameter file part 1 compares the rig with (default %s); the designs use "
                         "the parameter files truth.json names" % CAL)
    a = ap.parse_args(argv)
    with open(rp(a.truth)) as fh:
        truth = json.load(fh)
    rep = {"truth_file": a.truth, "numpy": np.__version__}
    rep["part1_mismatch"] = p1 = part1(truth, a.calibrated)
    print("part 1: offset %.6f deg, angle gain %.6e (truth %.6e), all agree: %s"
          % (p1["magnet_offset"]["mine_deg"], p1["angle_gain_rel"]["mine"], p1["angle_gain_rel"]["truth"],
             p1["all_agree"]), flush=True)
    nc = p1["calibrated_box_compare"]
    print("  calibrated offset %.6f deg (truth %s), box +-%.4g deg (truth %s), rig inside: offset %s, angle gain %s "
          "(box %s, truth %s)" % (nc["calibrated_offset_deg"]["mine"], nc["calibrated_offset_deg"]["truth"],
                                  nc["offset_box_deg"]["mine"], nc["offset_box_deg"]["truth"],
                                  nc["offset_inside"]["mine"], nc["angle_gain_inside"]["mine"],
                                  ["%.6e" % x for x in nc["angle_gain_box_rel"]["mine"]], nc["angle_gain_box_rel"]["truth"]),
          flush=True)
    if p1["truth_json_keys_missing"]:
        print("  truth.json lacks %s (an older truth.json): not compared" % p1["truth_json_keys_missing"], flush=True)
    for b in p1["balls"]:
        print("  %-5s rest_gap_rel %.6e (truth %.6e)  distance_rel %.6e (truth %.6e)" % (
            b["ball"], b["compare"]["rest_gap_rel"]["mine"], b["compare"]["rest_gap_rel"]["truth"],
            b["compare"]["distance_rel"]["mine"], b["compare"]["distance_rel"]["truth"]), flush=True)
        print("        box (vertices): rest gap %s, inside %s; distance %s, inside %s; agree with truth.json: %s" % (
            ["%.6e" % x for x in b["mine"]["rest_gap_box_rel"]], b["mine"]["rest_gap_inside"],
            ["%.6e" % x for x in b["mine"]["distance_box_rel"]], b["mine"]["distance_inside"],
            [b["compare"][k]["agree"] for k in ("rest_gap_box_rel", "distance_box_rel", "rest_gap_inside",
                                                "distance_inside")]), flush=True)

    def missing_files(des):
        return [f for f in (des["parameter_file"], des["design_file"]) if not os.path.exists(rp(f))]

    designs = []
    skipped = []
    for des in truth["designs"]:
        rec = {"design": des["design"], "parameter_file": des["parameter_file"], "design_file": des["design_file"],
               "truth": {"passed": des["passed"], "failed_runs": des["failed_runs"]}, "by_substeps": {}}
        gone = missing_files(des)
        if gone:
            rec["skipped"] = "not run: %s does not exist (truth.json names a file the tree no longer has)" % ", ".join(gone)
            rec["passed_agrees"] = rec["failed_runs_agree_exact"] = rec["failed_runs_agree_rest_counted_once"] = None
            skipped.append(des["design"])
            print("design '%s': SKIPPED, %s" % (des["design"], rec["skipped"]), flush=True)
            designs.append(rec)
            continue
        for ns in a.substeps:
            r = judge_design(des, truth["mismatch"]["rig"], ns)
            rec["by_substeps"][str(ns)] = r
            print("design '%s' (%d RK4 steps): passed %s, failed runs %d of %d (rest %d, disturbed %d; "
                  "rest counted once: %d)  truth: passed %s, failed_runs %d  [%.1f s] modes %s"
                  % (des["design"], ns, r["passed"], r["failed_runs"], r["runs"], r["failed_rest_runs"],
                     r["failed_disturbed_runs"], r["failed_runs_counting_rest_as_one"], des["passed"],
                     des["failed_runs"], r["wall_s"], r["failure_modes"]), flush=True)
        rec["passed_agrees"] = all(r["passed"] == des["passed"] for r in rec["by_substeps"].values())
        rec["failed_runs_agree_exact"] = all(r["failed_runs"] == des["failed_runs"] for r in rec["by_substeps"].values())
        rec["failed_runs_agree_rest_counted_once"] = all(r["failed_runs_counting_rest_as_one"] == des["failed_runs"]
                                                         for r in rec["by_substeps"].values())
        designs.append(rec)
    rep["part2_designs"] = designs
    rep["skipped_designs"] = skipped
    rep["complete"] = not skipped
    if not a.no_controls:
        # controls (2 RK4 steps): the same designs on the true rig with the magnet offset left out, and the
        # robust design with the offset tripled, to see how much the offset decides and that the harness fails
        ctl = []
        for des in truth["designs"]:
            if missing_files(des):
                continue
            for lab, fac in (("true rig, offset 0", 0.0), ("true rig, offset x3", 3.0)):
                tr = dict(truth["mismatch"]["rig"]); tr["theta_offset_rad"] = fac * tr["theta_offset_rad"]
                r = judge_design(des, tr, 2)
                ctl.append({"design": des["design"], "control": lab, "passed": r["passed"],
                            "failed_runs": r["failed_runs"], "failure_modes": r["failure_modes"],
                            "largest_pp_of_unfailed_runs_m": r["largest_pp_of_unfailed_runs_m"],
                            "setpoint_minus_true_rest_gap_m": r["setpoint_minus_true_rest_gap_m"]})
                print("control '%s' / %s: passed %s, failed %d, modes %s, largest pp %s" % (
                    des["design"], lab, r["passed"], r["failed_runs"], r["failure_modes"],
                    r["largest_pp_of_unfailed_runs_m"]), flush=True)
        rep["controls_substeps2"] = ctl
    with open(a.out, "w") as fh:
        json.dump(rep, fh, indent=1)
    if skipped:
        print("INCOMPLETE: %d design(s) skipped (files missing): %s" % (len(skipped), skipped), flush=True)
    print("wrote", a.out)
    return rep


if __name__ == "__main__":
    main()
