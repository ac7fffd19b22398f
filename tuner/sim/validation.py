"""The nonlinear check of a design that ``tuner tune`` and ``tuner export`` run before they report success.

Exports :func:`validate_design`: rest with quantisation and a small reference step per ball
(:func:`tuner.sim.simulate.simulate`), or the file's own disturbance spec
(:func:`tuner.sim.survival.check_disturbance_spec`). It sits beside both so that neither imports
the other back.
"""
from __future__ import annotations

import numpy as np

from ..model.rig import Rig
from .simulate import Step, controller_config, nominal_sample, settle_band, simulate
from .survival import check_disturbance_spec

__all__ = ["validate_design"]


def validate_design(rig: Rig, gains, duration_s: float = 0.6, step_resolutions: float = 1.0, progress=None) -> dict:
    """The nonlinear check ``tuner tune`` runs before it reports success.

    N trials in one vectorised run: trial j holds the rig at rest with the sensor's
    quantisation, then steps ball j's reference by ``step_resolutions`` sensor steps
    at 0.2 s. Passes when every trial stays levitated and is at rest at the end (:func:`settle_band`).
    A file with ``tuning.disturbances`` is checked against them instead
    (:func:`tuner.sim.survival.check_disturbance_spec`: each disturbance with each sign must be
    survived, and the rest jitter must meet ``tuning.max_rest_jitter_m``; ``progress(fraction)`` as a long one
    advances).
    """
    missing = [k for k in ("servo", "controller", "sensor") if getattr(rig, k) is None]
    if missing:
        return {"ran": False, "passed": None,
                "reason": f"not verified by simulation: the parameter file has no {' and no '.join(missing)} "
                          "section (the check simulates the servo, the discrete controller and the sensor's "
                          "quantisation)"}
    if rig.tuning.disturbances:      # the file's own disturbance spec (tuning.disturbances)
        return check_disturbance_spec(rig, gains, progress=progress)
    res = rig.sensor.resolution_m if rig.sensor is not None else 0.0     # present: checked above
    steps = [Step("reference", j, step_resolutions * res, 0.2, trial=j) for j in range(rig.n_balls)]
    r = simulate(rig, controller_config(rig, gains), steps=steps, duration_s=duration_s,
                 plant=nominal_sample(rig, rig.n_balls), record=False)
    ok = r.levitated & (r.final_span_m <= settle_band(rig))
    fails = [f"trial {j} ({rig.ball_names[j]} reference step): " + (r.failure[j] or "still moving at the end")
             for j in range(rig.n_balls) if not ok[j]]
    return {"ran": True, "passed": bool(ok.all()), "failures": fails, "step_m": step_resolutions * res,
            "duration_s": duration_s, "max_angle_excursion_rad": float(np.max(r.max_angle_excursion_rad)),
            "max_displacement_m": float(np.max(r.max_displacement_m))}
