"""The one disturbance batch (tuner/sim/batch.py): a batch over many plants runs in chunks of plants, with the one
call's numbers."""
from __future__ import annotations

import numpy as np
import pytest

import tuner
from conftest import PROBLEMS
from tuner.model.plants import plant_set
from tuner.sim import batch
from tuner.sim.simulate import controller_config

GAINS = np.array([[-3407.312114, -32.18385829, 4196.810648, 35.663006], [-3300.0, -31.0, 4100.0, 34.0]])


def _batch(rig, plants, **kw):
    g = tuner.Gains.from_vector(GAINS[0])
    K = GAINS.reshape(2, 2, 2)
    runs = [(0, "sensor", 0, 1e-5), (1, "reference", 1, -1e-5), (1, "sensor", 1, 2e-5)]
    return batch.run_batch(rig, controller_config(rig, g), K[:, :, 0], K[:, :, 1], np.array([0.0037, 0.004]), runs,
                           plants, phases=2, duration_s=0.3, **kw)


@pytest.mark.parametrize("jitter", [False, True], ids=["with-rest-trials", "jitter-given"])
def test_a_batch_in_chunks_of_plants_is_the_one_call_bit_for_bit(monkeypatch, jitter):
    """7 plants of the box, 2 designs, 3 runs at 2 phases: in one call, and in 4 chunks of plants (the limit
    lowered to 2 plants' trials), every verdict, rest record, index and per-trial number is the same, in the same
    trial order."""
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
    assert calls == [2, 2, 1, 2]                  # 7 plants in 4 balanced chunks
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


@pytest.mark.parametrize("chunked", [False, True], ids=["one-call", "in-chunks"])
def test_a_long_batch_reports_its_progress_and_the_same_numbers(monkeypatch, chunked):
    """A batch of many trial-seconds (`survive --rigs 10000`) reported nothing inside a round: past
    PROGRESS_TRIAL_SECONDS it reports fractions that rise to 1 (chunk by chunk when it runs in chunks), with the
    numbers of the batch run without a reporter; below it, nothing (a short batch adds no kernel calls)."""
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    plants = plant_set(rig, draws=6, seed=3)
    quiet = _batch(rig, plants)
    if chunked:
        monkeypatch.setattr(batch, "MAX_BATCH_TRIALS", 2 * (2 * batch.REST_TRIALS + 3 * 2))
    seen: list = []
    _batch(rig, plants, progress=seen.append)
    assert seen == []                                   # 7 × 22 trials × 0.3 s: below the threshold
    monkeypatch.setattr(batch, "PROGRESS_TRIAL_SECONDS", 1.0)
    told = _batch(rig, plants, progress=seen.append)
    assert len(seen) >= (8 if chunked else 2) and seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
    assert np.array_equal(told.survived, quiet.survived) and told.rest == quiet.rest
    assert np.array_equal(told.result.final_span_m, quiet.result.final_span_m, equal_nan=True)


def test_chunks_sent_elsewhere_come_back_as_the_one_call(monkeypatch):
    """Inside chunks_run_by, a batch over 7 plants is cut into 3 balanced chunks that the mapper runs (here: in
    reverse order, as a cluster may finish them); the merged result is the one call's."""
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    plants = plant_set(rig, draws=6, seed=3)
    one = _batch(rig, plants)
    seen = []

    def mapper(fn, jobs):
        seen.append([j["plants"].size for j in jobs])
        return [fn(**j) for j in jobs[::-1]][::-1]

    with batch.chunks_run_by(mapper, 3):
        sent = _batch(rig, plants)
    assert seen == [[2, 3, 2]] and batch._RUNNER["map"] is None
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


@pytest.mark.parametrize("argv, fragment", [
    (["survive", "P", "--gains", "G", "--workers", "2"], "--workers: workers goes with --rigs or --vertices"),
    (["validate", "P", "--gains", "G", "--trials", "3", "--workers", "2"], "--workers: workers goes with --spec"),
    (["tune", "P", "--workers", "2"], "--workers: workers goes with --robust-rigs"),
    (["survive", "P", "--gains", "G", "--rigs", "3", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
     "--workers: workers goes with the local cluster only"),
    (["survive", "P", "--gains", "G", "--rigs", "3", "--workers", "-1"], "must be an integer from 0 (serial) to 1024"),
    (["survive", "P", "--gains", "G", "--rigs", "3", "--connect-timeout", "5"], "goes with --scheduler"),
], ids=["survive-nominal", "validate-no-spec", "tune-not-robust", "workers-and-scheduler", "negative", "timeout"])
def test_cluster_options_that_cannot_act_are_one_line(capsys, argv, fragment):
    from tuner.cli import main

    gains = "-3407.312114,-32.18385829,4196.810648,35.663006"
    argv = [str(PROBLEMS / "sun2018.yaml") if a == "P" else gains if a == "G" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err


@pytest.mark.slow       # a 2-worker LocalCluster
def test_survive_over_rigs_on_a_cluster_prints_the_serial_report(tmp_path):
    """`tuner survive --rigs 3 --workers 2 --json` prints the serial run's report (its provenance and wall time
    aside)."""
    import json
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "tuner", "survive", str(PROBLEMS / "sun2018.yaml"),
           "--gains=-3407.312114,-32.18385829,4196.810648,35.663006", "--kinds", "sensor", "--rigs", "3",
           "--tolerance", "0.1", "--json"]
    serial = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    cluster = subprocess.run(cmd + ["--workers", "2"], capture_output=True, text=True, cwd=tmp_path)
    assert serial.returncode == cluster.returncode == 0, cluster.stderr
    a, b = json.loads(serial.stdout), json.loads(cluster.stdout)
    for rep in (a, b):
        rep.pop("provenance", None), rep.pop("wall_time_s")
    assert a == b


def test_designs_on_their_own_plants_in_chunks_of_designs_are_the_one_call(monkeypatch):
    """The envelope's batches pair each design with one plant (design_plant): 5 units (2 designs x plants) cut into
    chunks of units by the mapper give the one call's verdicts, rest records and per-trial numbers."""
    rig = tuner.load_rig(PROBLEMS / "sun2018.yaml")
    plants = plant_set(rig, draws=4, seed=3)
    g = tuner.Gains.from_vector(GAINS[0])
    K = np.repeat(GAINS.reshape(2, 2, 2), [3, 2], axis=0)
    tau = np.array([0.0037] * 3 + [0.004] * 2)
    pair = np.array([0, 2, 4, 1, 3])
    runs = [(0, "sensor", 0, 1e-5), (3, "reference", 1, -1e-5), (4, "sensor", 1, 2e-5), (1, "sensor", 0, -1e-5)]

    def go():
        return batch.run_batch(rig, controller_config(rig, g), K[:, :, 0], K[:, :, 1], tau, runs, plants, phases=2,
                               duration_s=0.3, design_plant=pair)
    one = go()
    seen = []

    def mapper(fn, jobs):
        seen.append([len(j["kp"]) for j in jobs])
        return [fn(**j) for j in jobs]

    with batch.chunks_run_by(mapper, 3):
        sent = go()
    assert seen == [[2, 1, 2]]
    assert np.array_equal(sent.survived, one.survived) and np.array_equal(sent.trial, one.trial)
    assert sent.rest == one.rest and np.array_equal(sent.jitter, one.jitter)
    assert sent.result.failure == one.result.failure
    for name in ("levitated", "failure_time_s", "final_span_m", "max_displacement_m"):
        assert np.array_equal(getattr(sent.result, name), getattr(one.result, name), equal_nan=True), name
