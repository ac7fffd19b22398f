"""Tuner vs scipy differential evolution on the same objective, in the same run.

Run: .venv/bin/python benchmarks/bench_tune.py [--repeat 3] [--de-maxiter 400] [--formulations factor,routh]

Problems: the paper rig, servo model, maximise the decay rate α subject to ζ ≥ 0.5 and (harder, a thin
feasible set) ζ ≥ 0.7, gains in the
file's box. DE minimises the eigenvalue-based penalty  −α(K) + 1e3·max(0, ζ_min − ζ(K))·ω0  over the
same box. Prints the machine, the BLAS and its threads, then the optimum each reaches, its wall time
(median of --repeat runs), the gap to the best optimum any method found, and the time ratio. Target:
within 0.5 % of the best, at ≥ 20× less wall time than DE. The tuner runs with each NLP formulation asked
(``factor`` is what ``tuner tune`` uses; ``routh`` is the barrier continuation it falls back to), each timed
the same way (the whole ``tune`` call: start points, NLP construction, multi-start, eigenvalue verification).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import describe  # noqa: E402

import tuner  # noqa: E402
from tuner.model.closed_loop import Gains, closed_loop_matrix  # noqa: E402
from tuner.tuning import problem_from_rig, tune  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--de-maxiter", type=int, default=400)
    ap.add_argument("--de-popsize", type=int, default=30)
    ap.add_argument("--formulations", default="factor,routh")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(describe())
    rig = tuner.load_rig(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    for zmin in (0.5, 0.7):
        run_case(rig, zmin, args)


def run_case(rig, zmin, args):
    tuned = {}
    for form in args.formulations.split(","):
        prob = problem_from_rig(rig, model="servo", objective="decay", min_damping=zmin, starts=args.starts,
                                max_static_sensitivity=float("inf"), formulation=form)  # without the file's S bound
        times, vals = [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = tune(prob, simulate=False)      # DE gets no simulation either
            times.append(time.perf_counter() - t)
            vals.append(res.metrics["decay_rate_1_s"] if res.ok else float("nan"))
        tuned[form] = (times, vals, res)
    lin = prob.nominal()
    w0 = float(np.sqrt(np.max(lin.a)))

    def penalty(k):
        lam = np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(k), "servo"))
        alpha = -np.max(lam.real)
        zeta = np.min(-lam.real / np.abs(lam))
        return -alpha + 1e3 * max(0.0, zmin - zeta) * w0

    box = [(-prob.kp_bound, prob.kp_bound), (-prob.kd_bound, prob.kd_bound)] * lin.n_balls
    d_times, d_vals, d_evals = [], [], []
    for seed in range(args.repeat):
        t = time.perf_counter()
        out = differential_evolution(penalty, box, seed=seed, maxiter=args.de_maxiter, popsize=args.de_popsize,
                                     tol=1e-10, polish=True)
        d_times.append(time.perf_counter() - t)
        lam = np.linalg.eigvals(closed_loop_matrix(lin, Gains.from_vector(out.x), "servo"))
        ok = np.min(-lam.real / np.abs(lam)) >= zmin - 1e-6
        d_vals.append(-np.max(lam.real) if ok else float("nan"))
        d_evals.append(out.nfev)
    best = np.nanmax(sum((v for _, v, _ in tuned.values()), []) + d_vals)
    td = statistics.median(d_times)
    print(f"[zeta >= {zmin}] differential evolution (popsize {args.de_popsize}, maxiter {args.de_maxiter}): alpha "
          "per run = " + ", ".join(f"{v:.6g}" for v in d_vals)
          + f" 1/s (best gap {(best - np.nanmax(d_vals)) / best:.2e}), "
          f"median wall {td:.2f} s, median {int(statistics.median(d_evals))} evaluations")
    for form, (times, vals, res) in tuned.items():
        tt = statistics.median(times)
        print(f"[zeta >= {zmin}] tuner ({form}, {args.starts} starts, {res.multistart.get('starts')} run): alpha = "
              f"{np.nanmedian(vals):.6g} 1/s (gap to best {(best - np.nanmedian(vals)) / best:.2e}), median wall "
              f"{tt:.3f} s over {args.repeat} runs; time ratio DE/tuner = {td / tt:.1f}x")
    print(f"[zeta >= {zmin}] structural limit (pole sum) = {res.limits['max_decay_rate_1_s']:.6g} 1/s")


if __name__ == "__main__":
    main()
