"""Classification throughput on the sampled-data ``discrete`` model vs batched eigenvalues of its Φ.

Run: .venv/bin/python benchmarks/bench_discrete.py [--points 10000000] [--eig 200000] [--repeat 5]
     [--load both|idle|busy]

Both methods classify the *same* gain sets in the same run (the decay design of problems/sun2018-decay.yaml,
results/sun2018/gains/decay-full-S50.yaml, with 1 % Gaussian perturbations, so that both verdicts occur):

* ``tuner.discrete.classify_discrete`` — the Routh test on the bilinear image of the z-polynomial (for a batch this
  large the compiled kernel, :mod:`tuner.analysis.routhkernel`);
* the same test on the numpy path (``engine="numpy"``, chunks of 8192 points: the path ``classify`` takes
  for batches under 8192 points), with its verdicts compared point by point;
* the fair baseline — ``numpy.linalg.eigvals`` of the stacked discrete closed-loop matrices Φ(K) of the
  first ``--eig`` points in one call (built beforehand, not timed; verdict max |z| < 1).

Median of ``--repeat`` runs, idle and/or with one other core busy. Targets: ≥ 3e7 points/s and
≥ 100× batched eigvals. Disagreements are reported with their distance |ln max|z|| / T from the boundary.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import busy_core, describe, median_time  # noqa: E402

import tuner  # noqa: E402
from tuner.analysis import discrete  # noqa: E402

DESIGN = np.array([-3372.39, -36.9985, 4125.44, 40.191])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--eig", type=int, default=200_000, help="points for the batched-eigenvalue baseline")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--load", choices=("both", "idle", "busy"), default="idle")
    args = ap.parse_args()
    print(describe())
    lin = tuner.linear_model(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    basis = discrete.discrete_basis(lin)
    T = basis.sample_time_s
    K = DESIGN * (1 + 0.01 * np.random.default_rng(1).standard_normal((args.points, DESIGN.size)))
    Phi = discrete.closed_loop_matrices(lin, K[:args.eig])
    loads = ("idle", "busy") if args.load == "both" else (args.load,)
    for load in loads:
        with busy_core(load == "busy"):
            discrete.classify_discrete(basis, K[:1 << 13])      # compiled (or loaded from the cache) outside the timing
            t_fast, c_fast, verdict = median_time(lambda: discrete.classify_discrete(basis, K), args.repeat)
            t_np, c_np, verdict_np = median_time(lambda: discrete.classify_discrete(basis, K, engine="numpy"),
                                                 args.repeat)
            t_eig, c_eig, lam = median_time(lambda: np.linalg.eigvals(Phi), max(1, args.repeat // 2 + 1))
        fast, eig = args.points / t_fast, args.eig / t_eig
        rho = np.max(np.abs(lam), axis=1)
        dis = np.flatnonzero((rho < 1) != verdict[:args.eig])
        worst = float(np.max(np.abs(np.log(rho[dis])) / T)) if dis.size else 0.0
        label = "busy (one other core busy)" if load == "busy" else load
        print(f"[discrete, {label}] classify: {fast:.3e} points/s (median of {args.repeat}, {args.points} points, "
              f"{verdict.mean():.1%} stable; {args.points / c_fast:.3e} per CPU second) | numpy path: "
              f"{args.points / t_np:.3e} points/s ({args.points / c_np:.3e} per CPU second), kernel/numpy "
              f"{t_np / t_fast:.2f}x, verdicts identical on {int(np.sum(verdict == verdict_np))}/{args.points} "
              f"| batched numpy eigvals: "
              f"{eig:.3e} points/s ({args.eig} matrices {Phi.shape[1]}x{Phi.shape[2]} in one call; "
              f"{args.eig / c_eig:.3e} per CPU second), ratio {fast / eig:.0f}x, per CPU second "
              f"{(args.points / c_fast) / (args.eig / c_eig):.0f}x | agreement {args.eig - dis.size}/{args.eig}, "
              f"worst disagreement {worst:.1e} 1/s from the boundary")


if __name__ == "__main__":
    main()
