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
    monkeypatch.setattr(batch, "_one_batch", lambda **k: calls.append(k["plants"].size) or real(**k))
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


def test_chunks_sent_elsewhere_come_back_as_the_one_call(monkeypatch):
    """Inside chunks_run_by, a batch over 7 plants is cut into 3 chunks that the mapper runs (here: in reverse order,
    as a cluster may finish them); the merged result is the one call's."""
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    plants = plant_set(rig, draws=6, seed=3)
    one = _batch(rig, plants)
    seen = []

    def mapper(fn, jobs):
        seen.append([j["plants"].size for j in jobs])
        return [fn(**j) for j in jobs[::-1]][::-1]

    with batch.chunks_run_by(mapper, 3):
        sent = _batch(rig, plants)
    assert seen == [[3, 3, 1]] and batch._RUNNER["map"] is None
    assert np.array_equal(sent.survived, one.survived) and sent.rest == one.rest
    assert sent.result.failure == one.result.failure
    assert np.array_equal(sent.result.final_span_m, one.result.final_span_m, equal_nan=True)


@pytest.mark.slow       # a 2-worker LocalCluster starts in ~5 s
def test_the_acceptance_check_on_a_cluster_is_the_serial_one():
    """check_disturbance_spec over 12 box rigs (rest and the file's 32 runs each, 4 phases) on a LocalCluster of 2
    workers: the same verdicts, failures and rest figures as serially, bit for bit."""
    from tuner.sim.survival import check_disturbance_spec
    from tuner.study.batches import batches_on_cluster

    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    g = tuner.Gains.from_vector(GAINS[0])
    ps = plant_set(rig.with_uncertainty(force_constant_rel=0.002, gap_compensation_rel=0.002), draws=12, seed=5)
    serial = check_disturbance_spec(rig, g, plants=ps)
    with batches_on_cluster(None, 2, 30.0) as n:
        on_cluster = check_disturbance_spec(rig, g, plants=ps)
    assert n == 2 and on_cluster == serial
