#!/usr/bin/env python3
"""Probe the one rig of pid-x0.25-seed20240917-substeps2.json that fails (draw 163): the failing run
(sensor +10 um on right) at 32 quantisation phases and 2/4/8 RK4 steps, and the same run on rigs between draw 163
and the nominal rig (fraction f of its offset from nominal). Usage: pid_draw163.py [OUT.json]"""
import json, os, sys
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
import numpy as np
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE); sys.path.insert(0, os.path.dirname(HERE))
import sim, certify

P = os.path.join(certify.REPO, "results/rig-as-built/sun2018-calibrated.yaml")
C = os.path.join(certify.REPO, "results/rig-as-built/robust-controller-pid-x0.25.yaml")
p, cf, rig, kp, kd, setp, tau, tau_r, notes = certify.load(P, C)
ki = np.array(notes["file_ki_rad_per_m_s"])
rigs, _ = certify.draw_rigs(p, rig, 164, 20240917, 0.25)
r = rigs[163]
res = rig.res


def run(m, k, dd, kind, ball, mag, phases, substeps, off=rig.offset):
    N = len(phases)
    R = sim.Rig.__new__(sim.Rig); R.__dict__.update(rig.__dict__)
    S = np.repeat(setp[:, None], N, 1)
    R.m = certify.PerTrial(np.repeat(m[:, None], N, 1)); R.k = certify.PerTrial(np.repeat(k[:, None], N, 1))
    R.c = certify.PerTrial(np.zeros((rig.nb, N))); R.G = certify.PerTrial(np.repeat(dd[:, None], N, 1) + S)
    R.d_eq = certify.PerTrial(S); R.tau_r = tau_r
    out = sim.simulate(R, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau, kind=[kind] * N,
                       ball=np.full(N, ball), mag=np.full(N, mag), phase=np.asarray(phases), substeps=substeps,
                       ki=np.repeat(ki[:, None], N, 1),
                       theta_offset=None if (off == 0.0 and rig.offset == 0.0) else np.full(N, off))
    return [sim.FAIL_NAMES[int(f)] for f in out["fail"]], out["pp"]


rep = {"draw": 163, "m": r["m"].tolist(), "k": r["k"].tolist(), "s_eq": r["s_eq"].tolist(), "dd": r["dd"].tolist()}
ph32 = np.arange(32) / 32 * res
for n in (2, 4, 8):
    for kind, b, mag in (("sensor", 1, 1e-5), ("sensor", 1, -1e-5), ("sensor", 0, 1e-5), ("sensor", 0, -1e-5),
                         ("reference", 1, 1e-5), ("reference", 1, -1e-5)):
        f, pp = run(r["m"], r["k"], r["dd"], kind, b, mag, ph32, n, r["offset"])
        key = "%s %+g on %s, %d steps" % (kind, mag, rig.names[b], n)
        nf = sum(x is not None for x in f) + sum(1 for i, x in enumerate(f) if x is None and pp[:, i].max() > 1.5e-4)
        rep[key] = {"failed_of_32_phases": nf, "fails": [x for x in f if x]}
        print(key, "failed at %d of 32 phases" % nf, sorted(set(x for x in f if x)), flush=True)
frac = {}
for fr in (0.0, 0.25, 0.5, 0.75, 0.9, 1.0, 1.1):
    m = rig.m + fr * (r["m"] - rig.m); k = rig.k + fr * (r["k"] - rig.k); s = rig.d_eq + fr * (r["s_eq"] - rig.d_eq)
    off = rig.offset + fr * (r["offset"] - rig.offset)
    dd = np.sin(rig.theta0 + off) * np.sqrt(k / (m * rig.g)) - s
    f, pp = run(m, k, dd, "sensor", 1, 1e-5, ph32, 2, off)
    frac[fr] = sum(x is not None for x in f)
    print("fraction %.2f of draw 163's offset: sensor +10 um on right fails at %d of 32 phases (2 steps)" % (fr, frac[fr]),
          flush=True)
rep["fraction_of_offset_failed_of_32_phases_substeps2"] = frac
if len(sys.argv) > 1:
    json.dump(rep, open(sys.argv[1], "w"), indent=1)
