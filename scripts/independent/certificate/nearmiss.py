#!/usr/bin/env python3
"""Re-run one rig of a certify.py report and print every run's rest-window peak-to-peak (which run is closest
to the band).  Usage: nearmiss.py REPORT.json DRAW [--substeps N ...]"""
import json, os, sys
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
import numpy as np
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE); sys.path.insert(0, os.path.dirname(HERE))
import sim, certify

rep = json.load(open(sys.argv[1])); draw = int(sys.argv[2])
subs = [int(x) for x in sys.argv[3:]] or [rep["substeps"]]
p, cf, rig, kp, kd, setp, tau, tau_r, _ = certify.load(rep["params"], rep["controller"])
rigs, _ = certify.draw_rigs(p, rig, draw + 1, rep["seed"], rep["scale"])
r = rigs[draw]
trials = certify.trial_list(p, rig)
for n in subs:
    N = len(trials)
    R = sim.Rig.__new__(sim.Rig); R.__dict__.update(rig.__dict__)
    S = np.repeat(setp[:, None], N, 1)
    R.m = certify.PerTrial(np.repeat(r["m"][:, None], N, 1)); R.k = certify.PerTrial(np.repeat(r["k"][:, None], N, 1))
    R.c = certify.PerTrial(np.zeros((rig.nb, N))); R.G = certify.PerTrial(np.repeat(r["dd"][:, None], N, 1) + S)
    R.d_eq = certify.PerTrial(S); R.tau_r = tau_r
    out = sim.simulate(R, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau,
                       kind=[t[1] for t in trials], ball=np.array([t[2] for t in trials]),
                       mag=np.array([t[3] for t in trials]), phase=np.array([t[4] for t in trials]), substeps=n,
                       ki=None if not rep.get("integrator") else
                       np.repeat(np.asarray(rep["integrator"]["ki_rad_per_m_s"], float)[:, None], N, 1),
                       theta_offset=None if (r["offset"] == 0.0 and rig.offset == 0.0) else np.full(N, r["offset"]))
    print("draw %d, %d RK4 steps: m %s k %s s_eq %s" % (draw, n, r["m"], r["k"], r["s_eq"]))
    order = np.argsort(-out["pp"].max(0))
    for t in order[:5]:
        print("  %-45s fail=%s pp(um)=%s" % (trials[t][0], sim.FAIL_NAMES[int(out["fail"][t])],
                                              np.round(out["pp"][:, t] * 1e6, 1)))
