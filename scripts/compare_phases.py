"""The shipped design's envelope in tuner and in the independent simulator at several phase counts.

    .venv/bin/python scripts/compare_phases.py [--phases 8 16 32] [--controller results/sun2018/controller.yaml]

Per phase count P: ``tuner.sim.survival.survival_envelope(..., phases=P)`` and
``scripts/independent/sim.py``'s bisection at P phases, kinds sensor and reference, 2 %; prints each case's
two limits and their difference, and how many agree within the tolerance. A diagnostic of how the
survival edge's chaotic pockets (docs/survival.md, "How far to trust an envelope") move the comparison
as phases are added; not part of scripts/make_results.py (it takes about 3 minutes at 16 and 32 phases).
"""
from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

import tuner
from tuner.export import read_controller
from tuner.sim.survival import survival_envelope

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phases", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--controller", default=str(ROOT / "results" / "sun2018" / "controller.yaml"))
    ap.add_argument("--params", default=str(ROOT / "problems" / "sun2018.yaml"))
    ap.add_argument("--tolerance", type=float, default=0.02)
    ap.add_argument("--substeps", type=int, default=4,
                    help="the independent simulator's RK4 steps per sample (tuner: 2; default 4, its own default)")
    a = ap.parse_args()
    spec = importlib.util.spec_from_file_location("independent_sim", ROOT / "scripts" / "independent" / "sim.py")
    ind = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ind)
    cfg = read_controller(a.controller).config
    gains = [x for pair in zip(cfg.kp_rad_per_m, cfg.kd_rad_s_per_m) for x in pair]
    tau = cfg.derivative_filter_s
    rig = tuner.load_rig(a.params).with_derivative_filter(tau)
    for P in a.phases:
        t0 = time.perf_counter()
        env = survival_envelope(rig, tuner.Gains.from_vector(gains), kinds=("sensor", "reference"),
                                tolerance=a.tolerance, phases=P, predict=False)
        t1 = time.perf_counter()
        ev = ind.Evaluator(ind.Rig(a.params), gains, tau, substeps=a.substeps)
        ev.phases = P
        ev.rest()
        ienv, _ = ind.envelope(ev, ["sensor", "reference"], tol=a.tolerance)
        t2 = time.perf_counter()
        te = {(e["kind"], e["ball"], e["sign"]): e["max_magnitude"] for e in env.entries(0)}
        rows = [(e["kind"], e["ball"], e["sign"], e["max_magnitude"], te[(e["kind"], e["ball"], e["sign"])])
                for e in ienv]
        d = [abs(r[4] / r[3] - 1) for r in rows]
        print(f"{P} phases, independent at {a.substeps} RK4 steps a sample "
              f"(tuner {t1 - t0:.0f} s, independent {t2 - t1:.0f} s): "
              f"{sum(x <= a.tolerance for x in d)} of {len(d)} within {100 * a.tolerance:g} %, "
              f"median {100 * np.median(d):.2f} %, largest {100 * max(d):.1f} %")
        for k, b, s, im, tm in rows:
            print(f"  {k:9s} {b:6s} {s}  independent {im * 1e6:6.2f} µm  tuner {tm * 1e6:6.2f} µm  "
                  f"{100 * (tm / im - 1):+5.1f} %")


if __name__ == "__main__":
    main()
