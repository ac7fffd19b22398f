"""Wall time of the sampled loop's margins (tuner.analysis.robustness.discrete_margins, what `tuner check` and
`tune` report) against the same computation with python-control's own frequency response in the same run.

Run: .venv/bin/python benchmarks/bench_margins.py [--repeat 5]

The main job's design on problems/sun2018.yaml. The baseline evaluates the loop as python-control does without
slycot (``L(z)``: one LAPACK solve per frequency in a Python loop, over the 40,000 + 20,000 points of the grid);
the measured path, :func:`tuner.analysis.robustness.response`, one stacked solve. Prints the machine, both
medians, the ratio, and whether the two margins dictionaries are identical (they must be: the responses are
equal bit for bit).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from unittest import mock

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _env import describe, median_time  # noqa: E402

import tuner  # noqa: E402
from tuner.analysis import robustness  # noqa: E402
from tuner.model.closed_loop import Gains  # noqa: E402
from tuner.model.plant import linearise, operating_point  # noqa: E402

DESIGN = Gains.from_vector([-3519.085297, -35.80658331, 4324.54143, 39.65512699])


def _python_control(L, z):
    return np.ravel(L(np.atleast_1d(np.asarray(z, complex))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(describe())
    lin = linearise(operating_point(tuner.load_rig(ROOT / "problems" / "sun2018.yaml")))
    robustness.discrete_margins(lin, DESIGN)           # warm: imports, caches
    t_new, _, new = median_time(lambda: robustness.discrete_margins(lin, DESIGN), args.repeat)
    with mock.patch.object(robustness, "response", _python_control):
        t_old, _, old = median_time(lambda: robustness.discrete_margins(lin, DESIGN), args.repeat)
    print(f"discrete_margins, stacked response: {t_new:.3f} s (median of {args.repeat})")
    print(f"discrete_margins, python-control's response (baseline): {t_old:.3f} s (median of {args.repeat})")
    print(f"ratio baseline/stacked {t_old / t_new:.1f}x; margins identical: {new == old}")
    return 0 if new == old else 1


if __name__ == "__main__":
    raise SystemExit(main())
