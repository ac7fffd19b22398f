"""Classification throughput: the vectorised Hurwitz test vs batched eigenvalues (and python-control).

Run: .venv/bin/python benchmarks/bench_classify.py [--points 20000000] [--eig 200000] [--baseline 3000]
     [--load both|idle|busy] [--huge]

All methods classify the *same* gain sets (drawn around the stabilising region of the paper rig so that
both verdicts occur):

* ``classify`` — the vectorised Routh test on the affine closed-loop polynomial (``tuner.analysis.stability``);
* the fair baseline — ``numpy.linalg.eigvals`` over the stacked closed-loop state matrices of the first
  ``--eig`` points in one call (the matrices are built beforehand and not timed; verdict max Re λ < 0);
* the old baseline — a python-control ``StateSpace`` built per point and its ``poles()`` (first
  ``--baseline`` points), kept as a second, labelled figure.

Each figure is the median of ``--repeat`` runs, measured idle and with one other core busy (a
``while True: pass`` process started by the benchmark and ended after it), as ``--load`` asks. Prints
the CPU, the BLAS and its thread count first. Targets: ≥ 5e7 points/s on the servo
model and ≥ 100× batched eigenvalues; disagreements only within 1e-9 of the boundary. ``--huge`` also
streams 1e9 points through ``volume_fraction`` and reports its peak traced memory.
"""
from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import busy_core, describe, median_time  # noqa: E402

import tuner  # noqa: E402
from tuner.analysis.region import GainBox, reference_gains, volume_fraction  # noqa: E402
from tuner.analysis.stability import classify  # noqa: E402
from tuner.model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix


def gain_sets(lin, n, seed):
    ref = reference_gains(lin).vector
    rng = np.random.default_rng(seed)
    return ref * (1 + 0.15 * rng.standard_normal((n, ref.size)))


def closed_loop_stack(lin, model, K):
    """The closed-loop state matrices of every row of K, (M, n, n): A_cl is affine in the gains, so
    A_cl(K) = A_cl(0) + Σ_k K_k (A_cl(e_k) − A_cl(0)) with the block-assembled ``closed_loop_matrix``."""
    m = K.shape[1]
    A0 = closed_loop_matrix(lin, Gains.from_vector(np.zeros(m)), model)
    E = np.array([closed_loop_matrix(lin, Gains.from_vector(np.eye(m)[k]), model) - A0 for k in range(m)])
    A = A0 + np.tensordot(K, E, axes=1)
    np.testing.assert_allclose(A[0], closed_loop_matrix(lin, Gains.from_vector(K[0]), model), rtol=1e-12, atol=1e-9)
    return A


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=20_000_000)
    ap.add_argument("--eig", type=int, default=200_000, help="points for the batched-eigenvalue baseline")
    ap.add_argument("--baseline", type=int, default=3000, help="points for the python-control baseline")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--load", choices=("both", "idle", "busy"), default="both")
    ap.add_argument("--huge", action="store_true", help="also stream 1e9 points through volume_fraction")
    args = ap.parse_args()
    print(describe())
    lin = tuner.linear_model(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    loads = ("idle", "busy") if args.load == "both" else (args.load,)
    for model in ("ideal", "servo"):
        basis = closed_loop_basis(lin, model)
        K = gain_sets(lin, args.points, 1)
        A = closed_loop_stack(lin, model, K[:args.eig])
        Z = np.zeros((basis.degree, 1))
        for load in loads:
            with busy_core(load == "busy"):
                t_fast, c_fast, verdict = median_time(lambda: classify(basis, K), args.repeat)
                t_eig, c_eig, lam = median_time(lambda: np.linalg.eigvals(A), max(1, args.repeat // 2 + 1))
                t = time.perf_counter()
                poles = [control.ss(closed_loop_matrix(lin, Gains.from_vector(k), model), Z, Z.T, 0).poles()
                         for k in K[:args.baseline]]
                t_ctl = time.perf_counter() - t
            fast, eig, ctl = args.points / t_fast, args.eig / t_eig, args.baseline / t_ctl
            eig_stable = np.max(lam.real, axis=1) < 0
            dis = np.flatnonzero(eig_stable != verdict[:args.eig])
            rel = np.abs(np.max(lam.real, axis=1)) / np.max(np.abs(lam), axis=1)
            worst = float(np.max(rel[dis])) if dis.size else 0.0
            ctl_agree = sum((np.max(p.real) < 0) == v for p, v in zip(poles, verdict[:args.baseline]))
            label = "busy (one other core busy)" if load == "busy" else load
            print(f"[{model}, {label}] classify: {fast:.3e} points/s "
                  f"(median of {args.repeat}, {args.points} points, {verdict.mean():.1%} stable; "
                  f"{args.points / c_fast:.3e} per CPU second) | batched numpy eigvals: {eig:.3e} points/s "
                  f"({args.eig} matrices {A.shape[1]}x{A.shape[2]} in one call; {args.eig / c_eig:.3e} per CPU "
                  f"second), ratio {fast / eig:.0f}x (fair), per CPU second "
                  f"{(args.points / c_fast) / (args.eig / c_eig):.0f}x | python-control StateSpace per point: "
                  f"{ctl:.3e} points/s, "
                  f"ratio {fast / ctl:.0f}x (old) | agreement with eigvals {args.eig - dis.size}/{args.eig}, worst "
                  f"disagreement at relative distance {worst:.1e} from the boundary; with python-control "
                  f"{ctl_agree}/{args.baseline}")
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
