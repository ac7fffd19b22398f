"""How much one simulated run's statistics move when the sine of the lift law moves by one ulp.

    .venv/bin/python scripts/sine_conditioning.py

Runs ``tuner simulate problems/sun2018.yaml --controller results/sun2018/controller.yaml --step
reference:left:2e-6`` on the numpy engine four times, with the lift law's sine replaced by numpy.sin, by
tuner's polynomial (tuner.sim.sine, what ships), and by numpy.sin moved one ulp up and one ulp down, and
prints the final displacement, the settling time and the rest jitter of each. The quantised loop's limit
cycle is chaotic, so these single-run statistics are ill-conditioned in the last bit of any operation: a
libm of another machine moves them as much as the polynomial does. What tuner decides from (the
acceptance check over phases and disturbances, the certificates over rigs) is measured over many runs.
"""
from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tuner.cli import main  # noqa: E402
from tuner.sim import simulate as sim  # noqa: E402
from tuner.sim import sine  # noqa: E402

VARIANTS = {"numpy.sin": np.sin, "tuner polynomial": sine.sin_array,
            "numpy.sin + 1 ulp": lambda x: np.nextafter(np.sin(x), np.inf),
            "numpy.sin - 1 ulp": lambda x: np.nextafter(np.sin(x), -np.inf)}


def run(sin) -> dict:
    sim.sin_array, compiled = sin, sim._use_compiled
    sim._use_compiled = lambda *a, **k: False            # the numpy engine: the sine is replaceable there
    try:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            main(["simulate", str(ROOT / "problems/sun2018.yaml"), "--controller",
                  str(ROOT / "results/sun2018/controller.yaml"), "--step", "reference:left:2e-6", "--json"])
        return json.loads(buf.getvalue())
    finally:
        sim.sin_array, sim._use_compiled = sine.sin_array, compiled


if __name__ == "__main__":
    print(f"{'sine':<20}{'final left [µm]':>16}{'final right [µm]':>17}{'settling [s]':>13}"
          f"{'rest jitter L/R [µm]':>22}")
    for name, f in VARIANTS.items():
        d = run(f)
        fd, jit = d["final_displacement_m"], d["rest"]["rest_jitter_m"]
        print(f"{name:<20}{fd['left'] * 1e6:>16.3f}{fd['right'] * 1e6:>17.3f}{d['settling_time_s']:>13.4f}"
              f"{jit['left'] * 1e6:>11.2f}/{jit['right'] * 1e6:.2f}")
