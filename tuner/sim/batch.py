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
#: a batch of fewer trial-seconds reports no progress (about 10 s on a slow 2-core machine)
PROGRESS_TRIAL_SECONDS = 3000.0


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

    @property
    def rest_runs(self) -> list:
        """``rest``, which a batch given no ``jitter`` always has (its rest trials ran)."""
        if self.rest is None:
            raise ValueError("this batch ran no rest trials (it was given the rest jitter)")
        return self.rest

    @property
    def rest_passed(self) -> np.ndarray:
        """``rest_ok``, which a batch given no ``jitter`` always has."""
        if self.rest_ok is None:
            raise ValueError("this batch ran no rest trials (it was given the rest jitter)")
        return self.rest_ok

    def run_survived(self) -> np.ndarray:
        """(runs, plants): survived at every phase."""
        return np.asarray(self.survived.all(axis=2))


def run_batch(rig: Rig, config, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray, runs: Sequence[tuple],
              plants: PlantSet | None = None, *, phases: int = 1, step_time_s: float = 0.1, duration_s: float = 1.0,
              substeps: int = 2, jitter: np.ndarray | None = None, rest_trials: int | None = None,
              design_plant: np.ndarray | None = None, ki: np.ndarray | None = None,
              progress: Callable[[float], None] | None = None) -> BatchResult:
    """Simulate ``runs`` = [(design, kind, ball, signed magnitude), …] of the designs (kp, kd (D, N), τ (D,)) on
    every plant of ``plants`` (default: the nominal rig) at ``phases`` quantisation phases, with each design's rest
    trials on each plant first, unless ``jitter`` (D, P, N) gives the rest jitter already measured (a later round
    of a search); one vectorised simulation. ``config``: the shared controller (sample time, delay, setpoints,
    limits); the gains and τ are per trial, and so are the integral gains ``ki`` (D, N) of a ``pid`` ``config``
    (None: ``config``'s own).

    ``design_plant`` (D,): instead, design d runs on the one plant ``design_plant[d]`` of the set (the plant axis
    of the result then has length 1): a search that pairs each design with a plant (the envelope over plants).

    A batch of more than :data:`MAX_BATCH_TRIALS` trials runs in chunks of plants (of designs with their own
    plants, with ``design_plant``), merged into the same result (trials are independent of the trials beside them,
    so the chunks give the one call's numbers bit for bit); inside :func:`chunks_run_by` the chunks run where its
    mapper sends them (a Dask cluster).

    ``progress(fraction)``: as the batch advances, for a batch of at least :data:`PROGRESS_TRIAL_SECONDS`
    trial-seconds run here, chunk by chunk (a smaller one ends within seconds, and its report would only add
    kernel calls); none with a mapper (the cluster's chunks come back together). The numbers do not depend on
    it."""
    P = 1 if plants is None else plants.size
    D = kp.shape[0]
    R = REST_TRIALS if rest_trials is None else rest_trials
    kw = dict(rig=rig, config=config, phases=phases, step_time_s=step_time_s, duration_s=duration_s,
              substeps=substeps, rest_trials=rest_trials)
    parts = _chunks(D, P, R, runs, phases, jitter is not None, design_plant is not None)
    if progress is not None and _trials(D, P, R, runs, phases, jitter is not None, design_plant is not None) \
            * duration_s < PROGRESS_TRIAL_SECONDS:
        progress = None
    if len(parts) == 1:
        return _one_batch(kp=kp, kd=kd, tau=tau, runs=runs, plants=plants, jitter=jitter, design_plant=design_plant,
                          ki=ki, progress=progress, **kw)
    jobs = []
    for (d0, d1), (p0, p1), ids in parts:
        jobs.append({**kw, "kp": kp[d0:d1], "kd": kd[d0:d1], "tau": tau[d0:d1], "ki": None if ki is None else
                     np.asarray(ki)[d0:d1], "runs": [(runs[i][0] - d0, *runs[i][1:]) for i in ids],
                     "plants": plants if design_plant is not None or plants is None else
                     plants.take(np.arange(p0, p1)),
                     "jitter": None if jitter is None else jitter[d0:d1, p0:p1],
                     "design_plant": None if design_plant is None else np.asarray(design_plant)[d0:d1]})
    run = _RUNNER["map"] or (lambda fn, jobs: [fn(**j, progress=None if progress is None else
                                                   (lambda x, i=i: progress((i + x) / len(jobs))))
                                                for i, j in enumerate(jobs)])
    return _merge(run(_one_batch, jobs), parts, D, 1 if design_plant is not None else P, runs, phases)


def _trials(D: int, P: int, R: int, runs: Sequence[tuple], phases: int, jitter_given: bool, paired: bool) -> int:
    """The trials of a whole batch (rest trials and phased runs)."""
    if paired:
        return D * (0 if jitter_given else R) + len(runs) * phases
    return P * ((0 if jitter_given else D * R) + len(runs) * phases)


def _chunks(D: int, P: int, R: int, runs: Sequence[tuple], phases: int, jitter_given: bool, paired: bool) -> list:
    """The chunks of a batch, ``((d0, d1), (p0, p1), run indices)`` each: whole when it fits
    :data:`MAX_BATCH_TRIALS` and no mapper is set, else consecutive plants (or, when each design runs on its own
    plant, ``paired``, consecutive designs with their runs), about ``_RUNNER["tasks"]`` chunks with a mapper."""
    everything = [((0, D), (0, P), list(range(len(runs))))]
    if paired:                              # per design: its rest trials and its runs, one plant each
        per = np.bincount([r[0] for r in runs], minlength=D) * phases + (0 if jitter_given else R)
        total, n = int(per.sum()), D
    else:
        total, n = _trials(D, P, R, runs, phases, jitter_given, False), P
    want = -(-total // MAX_BATCH_TRIALS)
    if _RUNNER["map"] is not None:
        want = max(want, _RUNNER["tasks"])
    want = min(want, n)
    if want <= 1:
        return everything
    edges = np.linspace(0, n, want + 1).round().astype(int)
    if not paired:
        return [((0, D), (int(a), int(b)), list(range(len(runs)))) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    return [((int(a), int(b)), (0, 1), [i for i, r in enumerate(runs) if a <= r[0] < b])
            for a, b in zip(edges[:-1], edges[1:]) if b > a]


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


def _merge(results: list[BatchResult], parts: list, D: int, P: int, runs: Sequence[tuple],
           phases: int) -> BatchResult:
    """The batches of the chunks ``parts`` (:func:`_chunks`) as the one batch over ``D`` designs and ``P`` plants
    (the result's plant axis): every array in the one call's trial order (rest trials design by design, plant by
    plant; then run by run, plant by plant, phase by phase)."""
    R = results[0].rest_trials

    def part(d: int, p: int) -> int:
        return next(k for k, ((d0, d1), (p0, p1), _) in enumerate(parts) if d0 <= d < d1 and p0 <= p < p1)

    local = {(k, i): n for k, (_, _, ids) in enumerate(parts) for n, i in enumerate(ids)}
    offset = np.cumsum([0, *[b.trials for b in results[:-1]]])
    take: list[int] = []
    jitter = np.zeros((D, P) + results[0].jitter.shape[2:])
    rest = None if results[0].rest is None else [[None] * P for _ in range(D)]
    rest_ok = None if results[0].rest_ok is None else np.zeros((D, P), bool)
    for d in range(D):
        for p in range(P):
            k = part(d, p)
            (d0, _), (p0, p1), _ = parts[k]
            take += [int(offset[k]) + ((d - d0) * (p1 - p0) + (p - p0)) * R + r for r in range(R)]
            jitter[d, p] = results[k].jitter[d - d0, p - p0]
            rest_k, rest_ok_k = results[k].rest, results[k].rest_ok     # None in every part or in none
            if rest is not None and rest_k is not None:
                rest[d][p] = rest_k[d - d0][p - p0]
            if rest_ok is not None and rest_ok_k is not None:
                rest_ok[d, p] = rest_ok_k[d - d0, p - p0]
    first = len(take)
    survived = np.zeros((len(runs), P, phases), bool)
    for i, run in enumerate(runs):
        for p in range(P):
            k = part(run[0], p)
            p0, n = parts[k][1][0], local[(k, i)]
            take += [int(offset[k]) + int(results[k].trial[n, p - p0, q]) for q in range(phases)]
            survived[i, p] = results[k].survived[n, p - p0]
    take_a = np.asarray(take, int)
    return BatchResult(survived=survived, rest=rest, rest_ok=rest_ok, jitter=jitter,
                       trial=first + np.arange(len(runs) * P * phases).reshape(len(runs), P, phases),
                       result=_concat_results([b.result for b in results], take_a), trials=len(take_a), rest_trials=R)


def _concat_results(results: list, take: np.ndarray) -> SimResult:
    """The per-trial fields of ``results`` concatenated, then in the order ``take`` (indices into the concatenation)."""
    from dataclasses import fields, replace

    out: dict[str, object] = {}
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
               design_plant: np.ndarray | None = None, ki: np.ndarray | None = None, progress=None) -> BatchResult:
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
    steps, design_of, plant_of = [], list[int](), list[int]()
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
    design_idx = np.asarray(design_of, int)
    plant_idx = np.asarray(plant_of, int)
    M = len(design_idx)
    s = plants.sample
    sample = PlantSample(s.mass_kg[plant_idx], s.force_constant_N_m2[plant_idx], s.gap_compensation_m[plant_idx],
                         s.damping_N_s_per_m[plant_idx], s.theta_offset_rad[plant_idx])
    ctl = RigController(config, trials=M, kp=kp[design_idx], kd=kd[design_idx], derivative_filter_s=tau[design_idx],
                        ki=None if ki is None else np.asarray(ki, float)[design_idx])
    r = simulate(rig, config, steps=steps, duration_s=duration_s, plant=sample, record=False, controller=ctl,
                 substeps=substeps, progress=progress)
    rest = rest_ok = None
    if jitter is None:
        groups = [list(range((d * P + p) * R, (d * P + p + 1) * R)) for d in range(D) for p in range(P)]
        flat = rest_metrics(rig, r, groups)
        rest = [[flat[d * P + p] for p in range(P)] for d in range(D)]
        jitter = np.array([[[rest[d][p]["rest_jitter_m"][n] for n in rig.ball_names] for p in range(P)]
                           for d in range(D)])
    ok = survivable(rig, r, jitter[design_idx, 0 if design_plant is not None else plant_idx])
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


def _resolution(rig: Rig) -> float:
    """The sensor's quantisation step [m] (the phases are fractions of it: a rig without a sensor section is refused,
    naming it)."""
    return float(rig.need_sensor("the quantisation phases of the rest and disturbed runs").resolution_m)


def rest_steps(rig: Rig, first_trial: int, n: int = REST_TRIALS) -> list:
    """n rest trials from ``first_trial`` on: sensor offsets k/n of a resolution on the first ball from t = 0.

    Each sits at another phase of the quantisation, so the group samples the limit cycle (its
    amplitude over a window varies several-fold from phase to phase).
    """
    from .simulate import Step
    res = _resolution(rig)
    return [Step("sensor", 0, k / n * res, 0.0, trial=first_trial + k) for k in range(1, n)]


def phased(rig: Rig, step, phase: int, phases: int) -> list:
    """``step`` at the quantisation phase ``phase`` of ``phases``: the step and, for phase > 0, a sensor
    offset of ``phase/phases`` of a resolution on every ball of the same trial from t = 0."""
    from .simulate import Step
    if phase == 0:
        return [step]
    off = phase / phases * _resolution(rig)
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
