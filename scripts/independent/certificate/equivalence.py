#!/usr/bin/env python3
"""Check that certify.py's per-trial rig reproduces sim.simulate on the plain nominal rig (same runs),
and that the per-trial parameters act (a rig with a visibly different rest gap settles elsewhere)."""
import os, sys
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
import numpy as np
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE); sys.path.insert(0, os.path.dirname(HERE))
import sim, certify

p, cf, rig, kp, kd, setp, tau, tau_r, notes = certify.load(
    os.path.join(certify.REPO, "results/rig-as-built/sun2018-calibrated.yaml"),
    os.path.join(certify.REPO, "results/rig-as-built/robust-controller-x0.05.yaml"))
trials = certify.trial_list(p, rig)
N = len(trials)
kind = [t[1] for t in trials]; ball = np.array([t[2] for t in trials]); mag = np.array([t[3] for t in trials])
phase = np.array([t[4] for t in trials])
rig.tau_r = tau_r
a = sim.simulate(rig, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau, kind=kind, ball=ball,
                 mag=mag, phase=phase, substeps=2)
nom = {"draw": -1, "m": rig.m, "k": rig.k, "s_eq": rig.d_eq, "dd": rig.dd}
band = float(p["tuning"]["max_rest_jitter_m"])
# re-run through the per-trial path
R = sim.Rig.__new__(sim.Rig); R.__dict__.update(rig.__dict__)
S = np.repeat(setp[:, None], N, 1)
R.m, R.k, R.c = certify.PerTrial(np.repeat(rig.m[:, None], N, 1)), certify.PerTrial(np.repeat(rig.k[:, None], N, 1)), \
    certify.PerTrial(np.repeat(rig.c[:, None], N, 1))
R.G = certify.PerTrial(np.repeat(rig.dd[:, None], N, 1) + S); R.d_eq = certify.PerTrial(S)
b = sim.simulate(R, np.repeat(kp[:, None], N, 1), np.repeat(kd[:, None], N, 1), tau, kind=kind, ball=ball,
                 mag=mag, phase=phase, substeps=2)
print("G plain - G per-trial (m):", rig.G - (rig.dd + setp))
print("fail codes equal:", np.array_equal(a["fail"], b["fail"]), " max |pp diff| (m):", np.max(np.abs(a["pp"] - b["pp"])),
      " max pp (m):", a["pp"].max())
# a rig whose rest gap is 20 um below the setpoint on the left ball: final mean position must differ
s_eq = rig.d_eq * np.array([1 - 20e-6 / rig.d_eq[0], 1.0])
dd = np.sin(rig.theta0 + rig.offset) * np.sqrt(rig.k / (rig.m * rig.g)) - s_eq   # offset: magnet.offset_deg
res = certify.run_rigs(rig, kp, kd, setp, tau, tau_r, [{"draw": 0, "m": rig.m, "k": rig.k, "s_eq": s_eq, "dd": dd}],
                       trials[:1], band, 2)
print("rig with left rest gap -20 um, rest run:", res[0]["passed"], res[0]["failures"])
