"""A short survive search, run in its own process by tests/test_reproducible.py (its environment decides the
thread count and the BLAS kernel); prints the design as JSON. ``--perturb R`` perturbs every NLP start design at
R relative (seeded), as another machine's rounding would."""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from tuner.model.closed_loop import Gains
from tuner.model.rig import load_rig
from tuner.tuning import problem_from_rig
from tuner.tuning.solve import optimise
from tuner.tuning.survive import solve_survive

ap = argparse.ArgumentParser()
ap.add_argument("--perturb", type=float, default=0.0)
ap.add_argument("--digits", type=int, default=None, help="override DESIGN_DIGITS/START_DIGITS (17: no rounding)")
a = ap.parse_args()
if a.digits:
    import tuner.tuning.survive as sv
    sv.DESIGN_DIGITS = sv.START_DIGITS = a.digits
rng = np.random.default_rng(11)


def nlp(problem, method):
    r = optimise(problem, method)
    if a.perturb and r.gains is not None:
        v = r.gains.vector * (1 + a.perturb * rng.uniform(-1, 1, r.gains.vector.shape))
        r = replace(r, gains=Gains.from_vector(v))
    return r


rig = load_rig(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
prob = problem_from_rig(rig, objective="survive", time_limit_s=900, seed=5)
res = solve_survive(prob, popsize=6, generations=4, variants=[], start_taus_s=(rig.controller.derivative_filter_s,),
                    nlp=nlp, search_duration_s=0.3)
print(json.dumps({"status": res.status, "gains": None if res.gains is None else res.gains.vector.tolist(),
                  "tau_s": res.metrics.get("derivative_filter_s") if res.metrics else None,
                  "objective": res.objective_value,
                  "starts": [s["gains"] for s in res.solver_stats["start_designs"]]}))
