"""Research for #14 part 4/5: how large a sensor offset / reference step can a PD design on sun2018 survive?

Stage `grid`: NLP designs (decay objective of the file's spec, damping objective at lower decay targets) at
several derivative filters τ, all scored in one vectorised survival envelope (sensor + reference, both balls,
both signs). Stage `cma`: CMA-ES over (kp1, kd1, kp2, kd2, log τ) from the best of them, one generation = one
vectorised envelope (tuner.tuning.survive). Stage `verify`: the full envelope (1 s, 2 %) of given designs.

    .venv/bin/python scripts/survival_search.py grid --taus 2e-3,5e-3,10e-3,20e-3 --decays 5,10,20
    .venv/bin/python scripts/survival_search.py cma --generations 20 --popsize 12
    .venv/bin/python scripts/survival_search.py verify --design "kp1,kd1,kp2,kd2,tau"

Findings on problems/sun2018.yaml (2026-12-13, loaded 2-core machine; worst case over both balls and signs,
verified by the full envelope: 2 %, 1 s runs):

    design                                  α 1/s   ζ      S     τ ms   sensor µm  reference µm  rest jitter µm
    decay, file spec (ζ≥0.3, S≤50)          29.31  0.311  50.0  5.00     4.63       6.05         65 / 61
    CMA, ζ≥0.2, α≥25, no S bound            25.14  0.207  57.8  5.09     8.59       8.30         95 / 88
    CMA, ζ≥0.15, no S bound                 28.58  0.288  82.4  4.46     9.60       9.27         64 / 59
    CMA, ζ≥0.15, no S bound (restart)       21.58  0.324  75.0  3.95    10.22       9.93         59 / 54
    tune --objective survive (ζ≥0.2 file)   16.91  0.282  68.2  4.11    10.54      10.37         41 / 37

τ sweep at the gains of the 3.95 ms design (sensor / reference µm): 2 ms 6.5/6.4, 3 ms 9.8/9.8,
3.5 ms 9.7/9.8, 3.95 ms 10.4/9.8, 4.5 ms 10.3/9.6, 5 ms 9.0/9.2, 6 ms 7.7/7.7. Every limit is reached after
the servo hits its speed limit (180 rpm): the worst case is always the right ball. The file's S ≤ 50 excludes
every design found above 9 µm (S = 68 … 82); ζ ≥ 0.3 does not (0.32 at 9.9 µm) but leaves CMA-ES few feasible
candidates (6 % simulated against 83 % at ζ ≥ 0.2).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from tuner.model.rig import load_rig
from tuner.sim.survival import survival_envelope
from tuner.tuning import problem_from_rig
from tuner.tuning.solve import optimise
from tuner.tuning.survive import (
    _nlp_starts,
    default_variants,
    eigen_check,
    population_envelope,
    solve_survive,
)

KINDS = ("sensor", "reference")


def describe(rig, K, T, env, i, res):
    m = res.metrics
    w = env.worst(i)
    return {"gains": [float(x) for x in K], "tau_s": float(T), "decay_1_s": m["decay_rate_1_s"],
            "min_damping": m["min_damping"], "S": m["static_sensitivity"],
            "worst_um": {k: (e["max_magnitude"] or 0) * 1e6 for k, e in w.items()},
            "worst_case": {k: f"{e['ball']}{e['sign']} {e['failure_mode']} / {e['bound_by']}" for k, e in w.items()},
            "rest_jitter_um": {n: v * 1e6 for n, v in env.rest[i]["rest_jitter_m"].items()}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("stage", choices=("grid", "cma", "verify"))
    ap.add_argument("--params", default="problems/sun2018.yaml")
    ap.add_argument("--taus", default="5e-3,4e-3,3e-3")
    ap.add_argument("--decays", default="5,10,20")
    ap.add_argument("--min-damping", type=float, default=None)
    ap.add_argument("--min-decay", type=float, default=None)
    ap.add_argument("--max-static-sensitivity", type=float, default=None)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--tolerance", type=float, default=0.05)
    ap.add_argument("--generations", type=int, default=20)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--time-limit", type=float, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fixed-filter", action="store_true")
    ap.add_argument("--design", action="append", default=[])
    ap.add_argument("--out")
    ap.add_argument("--max-rest-jitter", type=float, default=None)
    ap.add_argument("--spec-um", type=float, default=None, help="tuning.disturbances: sensor and reference, each")
    a = ap.parse_args()
    rig = load_rig(a.params)
    if a.spec_um:                       # the recommended tuning.disturbances: sensor and reference on each ball
        import dataclasses

        from tuner.model.rig import Disturbance
        rig = rig.replace(tuning=dataclasses.replace(rig.tuning, disturbances=(
            Disturbance("sensor", "each", a.spec_um * 1e-6), Disturbance("reference", "each", a.spec_um * 1e-6))))
    if a.max_rest_jitter is not None:
        import dataclasses
        rig = rig.replace(tuning=dataclasses.replace(rig.tuning, max_rest_jitter_m=a.max_rest_jitter))
    prob = problem_from_rig(rig, min_damping=a.min_damping, min_decay=a.min_decay,
                            max_static_sensitivity=a.max_static_sensitivity, time_limit_s=a.time_limit, seed=a.seed)
    t0 = time.perf_counter()
    out = {}
    if a.stage == "grid":
        taus = [float(x) for x in a.taus.split(",")]
        decays = [float(x) for x in a.decays.split(",") if x]  # noqa: F841  (parsed, never used: kept as it was)
        starts = _nlp_starts(prob, taus, default_variants(prob), time.perf_counter() + a.time_limit, optimise)
        print(f"{len(starts)} NLP designs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        K = np.array([s[0] for s in starts])
        T = np.array([s[1] for s in starts])
        ok, res, _ = eigen_check(prob, K, T)
        env = population_envelope(rig, K, T, KINDS, tolerance=a.tolerance, duration_s=a.duration)
        rows = []
        for i, s in enumerate(starts):
            d = describe(rig, K[i], T[i], env, i, res[i])
            d["label"] = s[2]
            rows.append(d)
            print(f"{s[2]:28s} α={d['decay_1_s']:6.2f} ζ={d['min_damping']:.3f} S={d['S']:6.1f} "
                  f"sensor {d['worst_um']['sensor']:6.2f} µm ({d['worst_case']['sensor']}), reference "
                  f"{d['worst_um']['reference']:6.2f} µm ({d['worst_case']['reference']}), jitter "
                  + ", ".join(f"{v:.0f}" for v in d["rest_jitter_um"].values()) + " µm")
        out = {"stage": "grid", "rows": rows, "envelope_wall_s": env.wall_time_s, "trials": env.trials_simulated}
    elif a.stage == "cma":
        prob2 = prob if a.min_damping is not None else prob
        r = solve_survive(prob2, fixed_filter=a.fixed_filter, popsize=a.popsize, generations=a.generations, kinds=KINDS,
                          nlp=optimise,
                          start_taus_s=[float(x) for x in a.taus.split(",") if x] if a.taus else (),
                          extra_starts=[(np.array([float(x) for x in d.split(",")][:4]), float(d.split(",")[4]),
                                         "given") for d in a.design],
                          search_duration_s=a.duration,
                          progress=lambda i, n: print(f"gen {i}/{n} {time.perf_counter() - t0:.0f} s",
                                                      file=sys.stderr))
        out = {"stage": "cma", "status": r.status, "reason": r.reason, "objective_um": (r.objective_value or 0) * 1e6,
               "gains": None if r.gains is None else r.gains.vector.tolist(),
               "metrics": {k: v for k, v in r.metrics.items() if k != "static_sensitivity_matrix"},
               "solver_stats": r.solver_stats}
        print(json.dumps(out, default=str, indent=1)[:6000])
    else:
        D = np.array([[float(x) for x in d.split(",")] for d in a.design])
        K, T = D[:, :4], D[:, 4]
        ok, res, _ = eigen_check(prob, K, T)
        env = survival_envelope(rig, K, kinds=KINDS, tolerance=0.02, derivative_filter_s=T, predict=True)
        rows = [describe(rig, K[i], T[i], env, i, res[i]) | {"entries": env.entries(i)} for i in range(len(K))]
        for d in rows:
            print(json.dumps({k: v for k, v in d.items() if k != "entries"}))
            for e in d["entries"]:
                print("   ", e["kind"], e["ball"], e["sign"], e["max_magnitude"], e["failure_mode"], e["bound_by"],
                      e.get("predicted_max_magnitude"), e.get("predicted_bound_by"))
        out = {"stage": "verify", "rows": rows}
    out["wall_s"] = time.perf_counter() - t0
    print(f"wall {out['wall_s']:.1f} s", file=sys.stderr)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, default=str, indent=1)


if __name__ == "__main__":
    main()
