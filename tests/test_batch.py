"""The one disturbance batch (tuner/sim/batch.py): a batch over many plants runs in chunks of plants, with the one
call's numbers."""
from __future__ import annotations

import numpy as np
import pytest

import tuner
from tuner.model.plants import plant_set
from tuner.sim import batch
from tuner.sim.simulate import controller_config

from conftest import PROBLEMS

GAINS = np.array([[-3407.312114, -32.18385829, 4196.810648, 35.663006], [-3300.0, -31.0, 4100.0, 34.0]])


def _batch(rig, plants, **kw):
    g = tuner.Gains.from_vector(GAINS[0])
    K = GAINS.reshape(2, 2, 2)
    runs = [(0, "sensor", 0, 1e-5), (1, "reference", 1, -1e-5), (1, "sensor", 1, 2e-5)]
    return batch.run_batch(rig, controller_config(rig, g), K[:, :, 0], K[:, :, 1], np.array([0.0037, 0.004]), runs,
                           plants, phases=2, duration_s=0.3, **kw)


@pytest.mark.parametrize("jitter", [False, True], ids=["with-rest-trials", "jitter-given"])
def test_a_batch_in_chunks_of_plants_is_the_one_call_bit_for_bit(monkeypatch, jitter):
    """7 plants of the box, 2 designs, 3 runs at 2 phases: in one call, and in chunks of 2 plants (the limit
    lowered), every verdict, rest record, index and per-trial number is the same, in the same trial order."""
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    plants = plant_set(rig, draws=6, seed=3)
    one = _batch(rig, plants)
    kw = {"jitter": one.jitter} if jitter else {}
    one = _batch(rig, plants, **kw) if jitter else one
    per_plant = (0 if jitter else 2 * batch.REST_TRIALS) + 3 * 2
    monkeypatch.setattr(batch, "MAX_BATCH_TRIALS", 2 * per_plant)
    calls = []
    real = batch._one_batch
    monkeypatch.setattr(batch, "_one_batch", lambda *a, **k: calls.append(a[6].size) or real(*a, **k))
    parts = _batch(rig, plants, **kw)
    assert calls == [2, 2, 2, 1]
    assert np.array_equal(parts.survived, one.survived) and np.array_equal(parts.trial, one.trial)
    assert np.array_equal(parts.jitter, one.jitter) and parts.trials == one.trials
    assert parts.rest == one.rest and (parts.rest_ok is None) == (one.rest_ok is None)
    if one.rest_ok is not None:
        assert np.array_equal(parts.rest_ok, one.rest_ok)
    a, b = parts.result, one.result
    assert a.failure == b.failure
    for name in ("levitated", "failure_time_s", "final_displacement_m", "max_angle_excursion_rad", "max_displacement_m",
                 "final_span_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    for k, v in b.extras.items():
        assert np.array_equal(a.extras[k], v, equal_nan=True) if isinstance(v, np.ndarray) else a.extras[k] == v
