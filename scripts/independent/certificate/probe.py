#!/usr/bin/env python3
"""Probe one rig of a certify.py run (a draw or a vertex of the scaled box): every disturbance case of the
parameter file at 32 quantisation phases p/32 and 2/4/8 RK4 steps, and one case (--case, default the first failing
one) on the rigs between the nominal rig and this one (fraction f of its offset from nominal). The generalisation
of the former pid_draw163.py (which probed draw 163 of the pid x0.25 controller, a file that no longer exists).
Imports nothing from tuner.

Usage: probe.py --controller C --params P --scale S (--vertex N | --draw N --seed SEED) [--out OUT.json]
       [--case 'sensor +1e-05 right'] [--substeps 2,4,8]"""
import argparse, json, os, sys, time
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
import numpy as np
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE); sys.path.insert(0, os.path.dirname(HERE))
import sim, certify

ap = argparse.ArgumentParser()
ap.add_argument("--controller", required=True)
ap.add_argument("--params", required=True)
ap.add_argument("--scale", type=float, required=True)
g = ap.add_mutually_exclusive_group(required=True)
g.add_argument("--vertex", type=int)
g.add_argument("--draw", type=int)
ap.add_argument("--seed", type=int, default=20240917)
ap.add_argument("--case", default=None, help="'KIND +MAG BALL' for the fraction sweep, e.g. 'sensor +1e-05 right'")
ap.add_argument("--substeps", default="2,4,8")
ap.add_argument("--out", default=None)
a = ap.parse_args()

p, cf, rig, kp, kd, setp, tau, tau_r, notes = certify.load(a.params, a.controller)
ki = np.asarray(notes["file_ki_rad_per_m_s"], float) if notes.get("file_ki_rad_per_m_s") is not None else None
if a.vertex is not None:
    r = certify.vertex_rigs(p, rig, a.scale)[a.vertex]
    label = "vertex %d (signs %s)" % (a.vertex, r["signs"])
else:
    r = certify.draw_rigs(p, rig, a.draw + 1, a.seed, a.scale)[0][a.draw]
    label = "draw %d (seed %d)" % (a.draw, a.seed)
res = rig.res


def run(m, k, dd, off, kind, ball, mag, phases, substeps):
    N = len(phases)
    R = sim.Rig.__new__(sim.Rig); R.__dict__.update(rig.__dict__)
    S = np.repeat(setp[:, None], N, 1)
    R.m = certify.PerTrial(np.repeat(m[:, None], N, 1)); R.k = certify.PerTrial(np.repeat(k[:, None], N, 1))
    R.c = certify.PerTrial(np.zeros((rig.nb, N))); R.G = certify.PerTrial(np.repeat(dd[:, None], N, 1) + S)
    R.d_eq = certify.PerTrial(S); R.tau_r = tau_r
    out = sim.simulate(R, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau, kind=[kind] * N,
                       ball=np.full(N, ball), mag=np.full(N, mag), phase=np.asarray(phases), substeps=substeps,
                       ki=None if ki is None else np.repeat(ki[:, None], N, 1),
                       theta_offset=None if (off == 0.0 and rig.offset == 0.0) else np.full(N, off))
    f = [sim.FAIL_NAMES[int(x)] if int(x) else None for x in out["fail"]]
    band = float(p["tuning"].get("max_rest_jitter_m", 1.5e-4))
    f = [x if x else ("still moving" if pp.max() > band else None) for x, pp in zip(f, out["pp"].T)]
    return f, out["pp"]


cases = []
for d in p["tuning"]["disturbances"]:
    balls = range(rig.nb) if d["ball"] == "each" else [rig.names.index(d["ball"])]
    for b in balls:
        for sgn in (1, -1):
            cases.append((d["kind"], b, sgn * float(d["magnitude_m"])))
rep = {"controller": a.controller, "params": a.params, "scale": a.scale, "rig": label,
       "m": r["m"].tolist(), "k": r["k"].tolist(), "s_eq": r["s_eq"].tolist(), "dd": r["dd"].tolist(),
       "offset_rad": float(r["offset"]), "integrator_ki": None if ki is None else ki.tolist(), "phases": 32}
print(label, flush=True)
ph32 = np.arange(32) / 32 * res
first = None
t0 = time.time()
for n in [int(x) for x in a.substeps.split(",")]:
    for kind, b, mag in cases:
        f, pp = run(r["m"], r["k"], r["dd"], r["offset"], kind, b, mag, ph32, n)
        key = "%s %+g %s" % (kind, mag, rig.names[b])
        bad = [i for i, x in enumerate(f) if x]
        rep["%s, %d steps" % (key, n)] = {"failed_of_32_phases": len(bad), "failed_phases_of_32": bad,
                                          "fails": [f[i] for i in bad],
                                          "largest_pp_of_passing_m": float(max([pp[:, i].max() for i in range(32)
                                                                               if not f[i]] or [0.0]))}
        if bad and first is None:
            first = key
        print("%s, %d steps: failed at %d of 32 phases %s %s" % (key, n, len(bad), bad, sorted(set(f[i] for i in bad))),
              flush=True)
case = a.case or first
if case:
    kind, mag, ball = case.split()
    mag = float(mag); b = rig.names.index(ball)
    frac = {}
    for fr in (0.0, 0.25, 0.5, 0.75, 0.9, 1.0, 1.1):
        m = rig.m + fr * (r["m"] - rig.m); k = rig.k + fr * (r["k"] - rig.k)
        s = rig.d_eq + fr * (r["s_eq"] - rig.d_eq); off = rig.offset + fr * (r["offset"] - rig.offset)
        dd = np.sin(rig.theta0 + off) * np.sqrt(k / (m * rig.g)) - s
        f, _ = run(m, k, dd, off, kind, b, mag, ph32, 2)
        frac[str(fr)] = sum(1 for x in f if x)
        print("fraction %.2f of the rig's offset from nominal: %s fails at %d of 32 phases (2 steps)" % (fr, case, frac[str(fr)]),
              flush=True)
    rep["fraction_sweep_case"] = case
    rep["fraction_of_offset_failed_of_32_phases_substeps2"] = frac
rep["wall_time_s"] = time.time() - t0
if a.out:
    json.dump(rep, open(a.out, "w"), indent=1)
