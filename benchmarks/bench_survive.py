"""Wall time of one design's full survival envelope (issue 14).

Run: .venv/bin/python benchmarks/bench_survive.py [--tolerance 0.02] [--repeat 1]

The design of issue 14 (results/sun2018/gains/full-default.yaml) on problems/sun2018.yaml: 4 kinds ×
2 balls × 2 signs at 2 %, every case in one vectorised simulation per round (tuner.sim.survival). Prints
the machine and the BLAS, the wall time (median of --repeat), the rounds, the trials and the simulated
trial-seconds, and the linear predictor's share. Target (issue 14): ≤ 3 s for the envelope.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import tuner  # noqa: E402
from tuner.model.closed_loop import Gains  # noqa: E402
from tuner.sim.survival import linear_peaks, survival_envelope  # noqa: E402

from _env import describe  # noqa: E402

DESIGN = Gains(kp=(-3372.39, 4125.44), kd=(-36.9985, 40.191))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tolerance", type=float, default=0.02)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    print(describe())
    rig = tuner.load_rig(ROOT / "problems" / "sun2018.yaml")
    times, env = [], None
    for _ in range(a.repeat):
        t = time.perf_counter()
        env = survival_envelope(rig, DESIGN, tolerance=a.tolerance)
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    linear_peaks(rig, DESIGN)
    t_lin = time.perf_counter() - t
    print(f"full envelope ({len(env.cases)} cases, tolerance {a.tolerance:g}): {statistics.median(times):.2f} s wall "
          f"(median of {a.repeat}); {env.rounds} rounds, {env.trials_simulated} trials, "
          f"{env.trial_seconds:g} simulated trial-seconds ({env.duration_s:g} s each at "
          f"{rig.controller.sample_time_s:g} s); linear predictors {t_lin:.2f} s of it; target ≤ 3 s")
    for e in env.entries():
        print(f"  {e['kind']:<10}{e['ball']:<7}{e['sign']} {e['max_magnitude']:.4g} {e['unit']:<4} "
              f"pred {e['predicted_max_magnitude']:.4g}  {e['failure_mode']} ({e['bound_by']})")


if __name__ == "__main__":
    main()
