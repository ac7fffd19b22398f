"""Monte Carlo throughput: the vectorised simulation vs a per-trial scipy solve_ivp loop.

Run: .venv/bin/python benchmarks/bench_simulate.py [--trials 1000] [--baseline 3] [--repeat 3]

1000 trials × 1 s of rig time at a 0.1 ms sample time (the paper rig, the file's default design, the
file's uncertainty box, no quantisation so that both integrators see the same smooth problem). The
baseline integrates the same continuous model with solve_ivp (RK45, rtol 1e-9) between samples, one
trial at a time, with the same RigController; it runs on --baseline trials and is scaled to the full
count. Prints the wall time (median of --repeat), the ratio, and the largest difference between the
two trajectories. Targets (issue 5): ≤ 10 s, ≥ 100× the per-trial loop.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import tuner  # noqa: E402
from tuner.controller import RigController  # noqa: E402
from tuner.simulate import PlantSample, controller_config, sample_uncertainty, simulate  # noqa: E402
from tuner.stability import Gains  # noqa: E402

DESIGN = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])


def ivp_trial(rig, cfg, P, i, duration):
    """One trial with solve_ivp between samples; returns z of every sample (samples, N)."""
    sv = rig.servo
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    m, k, dd = P.mass_kg[i], P.force_constant_N_m2[i], P.gap_compensation_m[i]
    off = P.theta_offset_rad[i]
    d0 = np.asarray(cfg.setpoint_gaps_m)
    g = rig.gravity_m_s2
    wmax = sv.max_speed_rad_s or np.inf
    N = len(m)
    ctl = RigController(cfg, 1)
    x = np.concatenate([np.zeros(2 * N), [cfg.theta0_rad, 0.0]])
    th_ref = cfg.theta0_rad
    T = cfg.sample_time_s
    out = []

    def f(_t, s):
        z, v, th, om = s[:N], s[N:2 * N], s[2 * N], s[2 * N + 1]
        lift = k * np.sin(th + off) ** 2 / (dd + d0 - z) ** 2
        return np.concatenate([v, (lift - m * g) / m, [om, (kp3 * (th_ref - th) - kd3 * om) / J]])

    for _ in range(int(round(duration / T))):
        y = d0 - x[:N]
        new = ctl.step(y[None, :])[0]
        x[2 * N + 1] += (kd3 / J) * (new - th_ref)
        th_ref = new
        sol = solve_ivp(f, (0, T), x, rtol=1e-9, atol=1e-12)
        x = sol.y[:, -1]
        x[2 * N + 1] = np.clip(x[2 * N + 1], -wmax, wmax)
        out.append(x[:N].copy())
    return np.array(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--baseline", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=1.0)
    args = ap.parse_args()
    rig = tuner.load_rig(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    rig = rig.replace(uncertainty=rig.uncertainty.__class__(0.001, 0.002, 0.005, 0.0005))  # a box that levitates
    cfg = controller_config(rig, DESIGN)
    P = sample_uncertainty(rig, args.trials, seed=1)
    times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        r = simulate(rig, cfg, plant=P, duration_s=args.duration, record=False, quantise=False)
        times.append(time.perf_counter() - t)
    fast = statistics.median(times)
    t = time.perf_counter()
    worst = 0.0
    for i in range(args.baseline):
        zi = ivp_trial(rig, cfg, P, i, args.duration)
        one = PlantSample(*(np.asarray(getattr(P, f))[i:i + 1] for f in P.__dataclass_fields__))
        ri = simulate(rig, cfg, plant=one, duration_s=args.duration, record=True, quantise=False)
        worst = max(worst, float(np.max(np.abs(ri.z - zi))))
    slow_per_trial = (time.perf_counter() - t) / args.baseline
    slow = slow_per_trial * args.trials
    print(f"vectorised: {args.trials} trials × {args.duration} s at {cfg.sample_time_s * 1e3:g} ms in {fast:.2f} s "
          f"(median of {args.repeat}); {r.levitated.mean():.1%} levitated")
    print(f"solve_ivp per-trial loop: {slow_per_trial:.2f} s per trial (on {args.baseline}, includes one vectorised "
          f"single-trial run for the comparison), {slow:.0f} s scaled to {args.trials} trials")
    print(f"ratio {slow / fast:.0f}x; largest trajectory difference {worst * 1e6:.3g} µm "
          f"(tolerance 1 µm = half the sensor resolution)")


if __name__ == "__main__":
    main()
