"""Classification throughput: vectorised Hurwitz test vs python-control per-point poles.

Run: .venv/bin/python benchmarks/bench_classify.py [--points 20000000] [--baseline 3000] [--huge]

Both classify the *same* gain sets (drawn around the stabilising region of the paper rig so that
both verdicts occur). Prints points/s of each (median of --repeat runs), the ratio, the agreement
count on the baseline subset, and the largest relative distance to the boundary (spectral abscissa /
spectral radius) among disagreements. Targets (issue 3): ≥ 5e7 points/s, ≥ 4000× the baseline,
every disagreement within 1e-9 of the boundary; --huge also streams 1e9 points through
`volume_fraction` and reports its peak traced memory.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import tuner  # noqa: E402
from tuner.region import GainBox, reference_gains, volume_fraction  # noqa: E402
from tuner.stability import Gains, classify, closed_loop_basis, closed_loop_matrix  # noqa: E402


def gain_sets(lin, n, seed):
    ref = reference_gains(lin).vector
    rng = np.random.default_rng(seed)
    return ref * (1 + 0.15 * rng.standard_normal((n, ref.size)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=20_000_000)
    ap.add_argument("--baseline", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--huge", action="store_true", help="also stream 1e9 points through volume_fraction")
    args = ap.parse_args()
    lin = tuner.model(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    for model in ("ideal", "servo"):
        basis = closed_loop_basis(lin, model)
        K = gain_sets(lin, args.points, 1)
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            verdict = classify(basis, K)
            times.append(time.perf_counter() - t)
        fast = args.points / statistics.median(times)
        sub = K[: args.baseline]
        t = time.perf_counter()
        Z = np.zeros((basis.degree, 1))
        poles = [control.ss(closed_loop_matrix(lin, Gains.from_vector(k), model), Z, Z.T, 0).poles() for k in sub]
        slow = args.baseline / (time.perf_counter() - t)
        eig = np.array([np.max(p.real) < 0 for p in poles])
        dis = np.flatnonzero(eig != verdict[: args.baseline])
        worst = max((abs(np.max(poles[i].real)) / np.max(np.abs(poles[i])) for i in dis), default=0.0)
        print(f"[{model}] vectorised: {fast:.3e} points/s (median of {args.repeat}, {args.points} points, "
              f"{verdict.mean():.1%} stable) | python-control poles: {slow:.3e} points/s | ratio {fast / slow:.0f}x | "
              f"agreement {args.baseline - len(dis)}/{args.baseline}, worst disagreement at relative distance "
              f"{worst:.1e} from the boundary")
    if args.huge:
        box = GainBox(2e5, 4e3)
        tracemalloc.start()
        t = time.perf_counter()
        vf = volume_fraction(lin, "ideal", box, 1_000_000_000, seed=0)
        dt = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"[1e9 points] volume fraction {vf['fraction']:.4e} (95 % CI {vf['ci95'][0]:.4e}…{vf['ci95'][1]:.4e}) "
              f"in {dt:.1f} s, {1e9 / dt:.3e} points/s including sampling; peak traced memory {peak / 2**20:.0f} MiB")


if __name__ == "__main__":
    main()
