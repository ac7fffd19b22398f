"""One disturbance batch: designs × plants × (disturbed runs × phases) → one vectorised simulation → verdicts.

Every judgement of a design in the nonlinear simulation is built from the same pieces: a design's
**rest trials** (``REST_TRIALS`` runs with no disturbance, at as many phases of the quantisation:
its rest jitter, the rest band of its disturbed runs, and whether it levitates at all), and its
**disturbed runs** (a disturbance of one kind on one ball at ``step_time_s``, each at ``phases``
quantisation phases, survived only when every phase survives; :func:`tuner.sim.survival.survivable`).
:func:`run_batch` runs all of them for many designs and many plants (rigs as built: the nominal, the
uncertainty box's vertices, seeded draws; :class:`PlantSet`) in one call of
:func:`tuner.sim.simulate.simulate`; the survival envelope, the acceptance check of
``tuning.disturbances``, the survive search's ladder and the results all use it.

A run is given as ``(design, kind, ball, magnitude)`` with a signed magnitude (SI, up-positive), and
is simulated on every plant of the set: the verdict arrays are indexed ``[run, plant, phase]``, the
rest ones ``[design, plant]``.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..model.plants import PlantSample, PlantSet, box_vertices, plant_set
from ..model.rig import Rig
from .simulate import SimResult

__all__ = ["PlantSet", "BatchResult", "run_batch", "plant_set", "box_vertices", "rest_metrics", "rest_steps",
           "phased", "rest_band", "survivable", "REST_TRIALS", "REST_JITTER_FACTOR"]

#: rest trials of a design (each at another phase of the quantisation)
REST_TRIALS = 8
#: the rest band is this many times the design's own rest jitter (unless the file states a bound)
REST_JITTER_FACTOR = 3.0
#: trials of one vectorised simulation; a batch over more plants runs in chunks of plants (about 3 kB a trial
#: with its step list: 50 000 trials stay near 150 MB, where 10 000 plants in one call took 1.3 GB)
MAX_BATCH_TRIALS = 50_000


@dataclass
class BatchResult:
    """What one batch found.

    ``survived`` (runs, plants, phases): the run survived at that phase on that plant; ``rest`` [design][plant]:
    :func:`tuner.sim.survival.rest_metrics` of the rest trials (None when the caller gave the jitter);
    ``rest_ok`` (designs, plants): every rest trial survived by the same rule as a disturbed run (levitated and
    within the rest band of the design's own jitter); ``jitter`` (designs, plants, N) [m]; ``trial``
    (runs, plants, phases): the index of each disturbed run's trial in ``result`` (its failure, failure time and
    extras); ``result`` the :class:`~tuner.sim.simulate.SimResult`.
    """

    survived: np.ndarray
    rest: list | None
    rest_ok: np.ndarray | None
    jitter: np.ndarray
    trial: np.ndarray
    result: SimResult
    trials: int
    #: rest trials of each design on each plant (the first trials of ``result``, design by design, plant by plant)
    rest_trials: int = REST_TRIALS

    def run_survived(self) -> np.ndarray:
        """(runs, plants): survived at every phase."""
        return self.survived.all(axis=2)


def run_batch(rig: Rig, config, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray, runs: Sequence[tuple],
              plants: PlantSet | None = None, *, phases: int = 1, step_time_s: float = 0.1, duration_s: float = 1.0,
              substeps: int = 2, jitter: np.ndarray | None = None, rest_trials: int | None = None,
              design_plant: np.ndarray | None = None, ki: np.ndarray | None = None) -> BatchResult:
    """Simulate ``runs`` = [(design, kind, ball, signed magnitude), …] of the designs (kp, kd (D, N), τ (D,)) on
    every plant of ``plants`` (default: the nominal rig) at ``phases`` quantisation phases, with each design's rest
    trials on each plant first, unless ``jitter`` (D, P, N) gives the rest jitter already measured (a later round
    of a search); one vectorised simulation. ``config``: the shared controller (sample time, delay, setpoints,
    limits); the gains and τ are per trial, and so are the integral gains ``ki`` (D, N) of a ``pid`` ``config``
    (None: ``config``'s own).

    ``design_plant`` (D,): instead, design d runs on the one plant ``design_plant[d]`` of the set (the plant axis
    of the result then has length 1): a search that pairs each design with a plant (the envelope over plants).

    A batch of more than :data:`MAX_BATCH_TRIALS` trials runs in chunks of plants, merged into the same result
    (trials are independent of the trials beside them, so the chunks give the one call's numbers bit for bit);
    inside :func:`chunks_run_by` the chunks run where its mapper sends them (a Dask cluster)."""
    P = 1 if plants is None else plants.size
    per_plant = (0 if jitter is not None else kp.shape[0] * (REST_TRIALS if rest_trials is None else rest_trials)) \
        + len(runs) * phases
    chunk = max(1, MAX_BATCH_TRIALS // max(per_plant, 1))
    if _RUNNER["map"] is not None and design_plant is None:
        chunk = min(chunk, -(-P // _RUNNER["tasks"]))
    kw = dict(rig=rig, config=config, kp=kp, kd=kd, tau=tau, runs=runs, phases=phases, step_time_s=step_time_s,
              duration_s=duration_s, substeps=substeps, rest_trials=rest_trials, ki=ki)
    if design_plant is not None or P <= chunk:
        return _one_batch(**kw, plants=plants, jitter=jitter, design_plant=design_plant)
    assert plants is not None
    jobs = [{**kw, "plants": plants.take(np.arange(a, min(a + chunk, P))),
             "jitter": None if jitter is None else jitter[:, a:a + chunk]} for a in range(0, P, chunk)]
    run = _RUNNER["map"] or (lambda fn, jobs: [fn(**j) for j in jobs])
    return _merge(run(_one_batch, jobs), kp.shape[0], len(runs), phases)


#: where the chunks of a batch run: ``map`` None, here one after another; else ``map(fn, jobs)`` runs ``fn(**job)``
#: for every job (anywhere, in any order: a Dask cluster, :mod:`tuner.study.cluster`) and returns the results in the
#: jobs' order; ``tasks``: the chunks a batch over many plants is cut into then
_RUNNER: dict = {"map": None, "tasks": 1}


@contextlib.contextmanager
def chunks_run_by(mapper: Callable, tasks: int):
    """Inside the block every batch over more than one plant is cut into about ``tasks`` chunks of plants that
    ``mapper`` runs (see :data:`_RUNNER`); the merged result is the one call's, bit for bit."""
    old = dict(_RUNNER)
    _RUNNER.update(map=mapper, tasks=max(1, int(tasks)))
    try:
        yield
    finally:
        _RUNNER.update(old)


def _merge(parts: list[BatchResult], D: int, n_runs: int, phases: int) -> BatchResult:
    """The batches of consecutive chunks of plants as the one batch over all of them: every array in the one call's
    trial order (rest trials design by design, plant by plant; then run by run, plant by plant, phase by phase)."""
    R = parts[0].rest_trials
    sizes = [b.survived.shape[1] for b in parts]
    P = sum(sizes)
    first, take = _merged_order(parts, sizes, D, R, n_runs, phases)
    res = _concat_results([b.result for b in parts], take)
    trial = first + np.arange(n_runs * P * phases).reshape(n_runs, P, phases)
    rest = None if parts[0].rest is None else [[x for b in parts for x in b.rest[d]] for d in range(D)]
    rest_ok = None if parts[0].rest_ok is None else np.concatenate([b.rest_ok for b in parts], axis=1)
    return BatchResult(survived=np.concatenate([b.survived for b in parts], axis=1), rest=rest, rest_ok=rest_ok,
                       jitter=np.concatenate([b.jitter for b in parts], axis=1), trial=trial, result=res,
                       trials=len(take), rest_trials=R)


def _merged_order(parts, sizes, D: int, R: int, n_runs: int, phases: int) -> tuple[int, np.ndarray]:
    """The rest trials' count and, for each trial of the merged order, its index in the parts' concatenation."""
    rest_pos = [(k, (d * n + p) * R + r) for d in range(D) for k, n in enumerate(sizes) for p in range(n)
                for r in range(R)]
    run_pos = [(k, int(parts[k].trial[i, p, q])) for i in range(n_runs) for k, n in enumerate(sizes)
               for p in range(n) for q in range(phases)]
    offset = np.cumsum([0, *[b.trials for b in parts[:-1]]])
    return len(rest_pos), np.array([offset[k] + t for k, t in rest_pos + run_pos], int)


def _concat_results(results: list, take: np.ndarray) -> SimResult:
    """The per-trial fields of ``results`` concatenated, then in the order ``take`` (indices into the concatenation)."""
    from dataclasses import fields, replace

    out = {}
    for f in fields(SimResult):
        vals = [getattr(r, f.name) for r in results]
        if f.name == "failure":
            flat = [x for v in vals for x in v]
            out[f.name] = [flat[t] for t in take]
        elif f.name == "extras":
            out[f.name] = {k: (np.concatenate([v[k] for v in vals])[take] if isinstance(vals[0][k], np.ndarray)
                               else vals[0][k]) for k in vals[0]}
        elif isinstance(vals[0], np.ndarray) and f.name not in ("t", "z", "theta_ref", "theta"):
            out[f.name] = np.concatenate(vals)[take]
        else:
            out[f.name] = vals[0]
    return replace(results[0], **out)


def _one_batch(rig: Rig, config, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray, runs: Sequence[tuple],
               plants: PlantSet | None = None, *, phases: int = 1, step_time_s: float = 0.1, duration_s: float = 1.0,
               substeps: int = 2, jitter: np.ndarray | None = None, rest_trials: int | None = None,
               design_plant: np.ndarray | None = None, ki: np.ndarray | None = None) -> BatchResult:
    """:func:`run_batch` in one vectorised simulation."""
    from ..model.plants import nominal_sample
    from ..rigside.controller import RigController
    from .simulate import Step, simulate

    R = REST_TRIALS if rest_trials is None else rest_trials
    plants = plants or PlantSet(nominal_sample(rig, 1), ("nominal",))
    D = kp.shape[0]
    if design_plant is not None:      # each design on its own plant: a set of one plant per design
        pick = np.asarray(design_plant, int)
        P = 1
        plant_index = lambda d, p: pick[d]          # noqa: E731
    else:
        P = plants.size
        plant_index = lambda d, p: p                # noqa: E731
    steps, design_of, plant_of = [], [], []
    if jitter is None:
        for d in range(D):
            for p in range(P):
                steps += rest_steps(rig, len(design_of), R)
                design_of += [d] * R
                plant_of += [plant_index(d, p)] * R
    first = len(design_of)
    trial = np.zeros((len(runs), P, phases), int)
    for i, (d, kind, ball, mag) in enumerate(runs):
        for p in range(P):
            for q in range(phases):
                t = len(design_of)
                trial[i, p, q] = t
                steps += phased(rig, Step(kind, ball, float(mag), step_time_s, trial=t), q, phases)
                design_of.append(d)
                plant_of.append(plant_index(d, p))
    design_of = np.asarray(design_of, int)
    plant_of = np.asarray(plant_of, int)
    M = len(design_of)
    s = plants.sample
    sample = PlantSample(s.mass_kg[plant_of], s.force_constant_N_m2[plant_of], s.gap_compensation_m[plant_of],
                         s.damping_N_s_per_m[plant_of], s.theta_offset_rad[plant_of])
    ctl = RigController(config, trials=M, kp=kp[design_of], kd=kd[design_of], derivative_filter_s=tau[design_of],
                        ki=None if ki is None else np.asarray(ki, float)[design_of])
    r = simulate(rig, config, steps=steps, duration_s=duration_s, plant=sample, record=False, controller=ctl,
                 substeps=substeps)
    rest = rest_ok = None
    if jitter is None:
        groups = [list(range((d * P + p) * R, (d * P + p + 1) * R)) for d in range(D) for p in range(P)]
        flat = rest_metrics(rig, r, groups)
        rest = [[flat[d * P + p] for p in range(P)] for d in range(D)]
        jitter = np.array([[[rest[d][p]["rest_jitter_m"][n] for n in rig.ball_names] for p in range(P)]
                           for d in range(D)])
    ok = survivable(rig, r, jitter[design_of, 0 if design_plant is not None else plant_of])
    if rest is not None:
        rest_ok = ok[:first].reshape(D, P, R).all(axis=2) & np.array([[x["levitated"] for x in row] for row in rest])
    return BatchResult(survived=ok[trial], rest=rest, rest_ok=rest_ok, jitter=jitter, trial=trial, result=r,
                       trials=M, rest_trials=R if rest is not None else 0)


# ---------------------------------------------------------------- the rest trials and the verdict of a run
def rest_metrics(rig: Rig, result, rows=None) -> list[dict]:
    """Rest jitter and angle noise of each group of rest trials (a group: one design's rest trials).

    ``rows``: a list of trial indices (one group each) or of lists of indices. Per group: the rest
    jitter of each ball, the largest peak-to-peak over the rest window among the group's trials [m]
    (and the median); the angle command's RMS (median over the trials) and peak-to-peak (largest) there
    [rad].
    """
    span = result.extras["final_span_per_ball_m"]
    rms = result.extras["command_rms_at_end_rad"]
    p2p = result.extras["command_span_at_end_rad"]
    rows = range(span.shape[0]) if rows is None else rows
    out = []
    for g in rows:
        g = np.atleast_1d(np.asarray(g, int))
        out.append({"rest_jitter_m": {n: float(np.max(span[g, j])) for j, n in enumerate(rig.ball_names)},
                    "rest_jitter_median_m": {n: float(np.median(span[g, j])) for j, n in enumerate(rig.ball_names)},
                    "angle_noise_rms_rad": float(np.median(rms[g])),
                    "angle_noise_peak_to_peak_rad": float(np.max(p2p[g])),
                    "rest_trials": int(g.size), "levitated": bool(np.all(result.levitated[g]))})
    return out


def rest_steps(rig: Rig, first_trial: int, n: int = REST_TRIALS) -> list:
    """n rest trials from ``first_trial`` on: sensor offsets k/n of a resolution on the first ball from t = 0.

    Each sits at another phase of the quantisation, so the group samples the limit cycle (its
    amplitude over a window varies several-fold from phase to phase).
    """
    from .simulate import Step
    res = rig.sensor.resolution_m
    return [Step("sensor", 0, k / n * res, 0.0, trial=first_trial + k) for k in range(1, n)]


def phased(rig: Rig, step, phase: int, phases: int) -> list:
    """``step`` at the quantisation phase ``phase`` of ``phases``: the step and, for phase > 0, a sensor
    offset of ``phase/phases`` of a resolution on every ball of the same trial from t = 0."""
    from .simulate import Step
    if phase == 0:
        return [step]
    off = phase / phases * rig.sensor.resolution_m
    return [step] + [Step("sensor", j, off, 0.0, trial=step.trial) for j in range(rig.n_balls)]


def rest_band(rig: Rig, jitter_m: np.ndarray) -> np.ndarray:
    """The rest band [m] per ball for a design whose rest jitter is ``jitter_m`` (module docstring):
    the file's ``tuning.max_rest_jitter_m`` when it states one, else ``max(settle_band, 3 · jitter)``."""
    from .simulate import settle_band
    jitter_m = np.asarray(jitter_m, float)
    bound = rig.tuning.max_rest_jitter_m
    if bound is not None:
        return np.full(jitter_m.shape, float(bound))
    return np.maximum(settle_band(rig), REST_JITTER_FACTOR * jitter_m)


def survivable(rig: Rig, result, jitter_m: np.ndarray) -> np.ndarray:
    """Per trial: survived (levitated and at rest); ``jitter_m`` (trials, N): its design's rest jitter."""
    span = result.extras["final_span_per_ball_m"]
    return result.levitated & np.all(np.isfinite(span) & (span <= rest_band(rig, jitter_m)), axis=1)
