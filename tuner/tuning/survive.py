"""Tune for survival: maximise the worst disturbance the nonlinear rig survives (``--objective survive``).

The objective of a design (gains and derivative filter τ) is the **worst survivable magnitude** of
the target disturbance kinds: for each kind, the smallest :func:`tuner.survival.survival_envelope`
``max_magnitude`` over every target ball and both signs; over several kinds, the smallest of those
relative to each kind's reference magnitude (the file's ``tuning.disturbances`` magnitude of that
kind, else the ``--survive`` magnitude, else the envelope's first guess), reported in SI when every
kind has the same unit. Target kinds: ``tuning.disturbances``'s kinds of the parameter file, else
``--survive``'s, else sensor offsets (every ball, both signs).

**Constraints**: the problem's other bounds (damping ζ_min, decay α_min, ω_max, static
sensitivity, gain box, disk margin, noise) checked by eigenvalues (:func:`tuner.tuning.problem.verify`)
on the model of the problem with the candidate's τ, and every ``--survive KIND:MAGNITUDE`` constraint
(each ball, both signs, simulated). A candidate that fails the eigenvalue check is not simulated.

**Search** (decision variables: the gains, and τ unless ``fixed_filter``):

1. NLP starts (CasADi, the existing backends): the ``decay`` design of the problem's spec, the
   ``damping`` designs at lower decay targets, each at the file's τ and at longer ones; with the
   shipped design's own constraints. They are scored in one vectorised envelope.
2. CMA-ES (the ``cma`` package) from the best starts: gains scaled by the start's magnitudes, log τ;
   each generation is **one** vectorised envelope of every candidate that passes the eigenvalue check
   (unstable or out of spec: penalty below any feasible value). The search envelope is coarse
   (``search_tolerance``, ``search_duration_s``); the winner is re-verified by the full envelope at
   ``tolerance`` (bisection, 1 s runs as ``tuner survive``) at every integration step of
   ``VERIFY_SUBSTEPS`` (RK4 steps per controller sample), and scored by the smallest of them: near
   a limit the step moves the failing pockets by up to ~10 % (``docs/survival.md``, "How far to
   trust an envelope"), so a design is only as good as its worst step. A winner whose verified value
   falls below a verified runner-up yields to it.

**The same design on every machine.** The survival score is chaotic in the design: two designs a part in
10^14 apart can survive different magnitudes. What feeds it must therefore be the same number everywhere, and
two inputs are not: the NLP start designs (an IPOPT solve on a matrix exponential rounds differently with
another BLAS kernel or CPU) and the CMA-ES samples (its covariance's eigendecomposition is LAPACK's). Every
design the search simulates is therefore rounded to :data:`DESIGN_DIGITS` significant decimal digits (gains and
τ, by Python's correctly rounded decimal conversion, the same on every platform) before it is scored; a start
design to :data:`START_DIGITS` (NLP designs differ by up to ~3e-11 relative between two BLAS kernels; CMA-ES
samples by ~1e-16). Two machines then score the same designs unless a number differs across a rounding
boundary (about 1e-4 a number for a start, 1e-6 for a sample), and the search, its winner and the reported
design are the same (``docs/reproducibility.md``).

Reproducible with ``problem.seed`` (start points and CMA-ES) as long as the search ends by its budget:
``generations`` (``problem.survive_generations``; default: up to 40 a start, three starts, cut by the
clock) in all, at most max(40, ⌈generations/3⌉) a start; honours ``problem.time_limit_s`` (status
``time_limit`` when no verified design meets the constraints before it), which ends a search that has
no budget, or too large a one, at a machine-dependent generation.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import TunerInputError
from ..model.closed_loop import Gains
from .problem import SurviveConstraint, parse_survive

__all__ = ["SurviveConstraint", "parse_survive", "with_filter", "eigen_check", "target_kinds", "score_envelope",
           "population_envelope", "survive_check", "solve_survive", "TAU_BOUNDS_S"]

#: candidates (the best of the search) verified by the full envelope
VERIFY_CANDIDATES = 6
#: RK4 steps per controller sample at which every candidate's envelope is verified; its verified value is
#: the smallest over them (the first is ``tuner survive``'s default, whose envelope the result reports)
VERIFY_SUBSTEPS = (2, 4)
#: the pid structure: the integral time T_i [s] of the default start (:func:`default_integral_gains`), the range of
#: the integral gains relative to the start's largest, and their initial step relative to the gains' steps
INTEGRAL_TIME_S = 0.3
INTEGRAL_RANGE = 20.0
INTEGRAL_STD = 1.0
#: the range of the derivative filter τ the search explores [s]
TAU_BOUNDS_S = (2.0e-4, 5.0e-2)
#: significant decimal digits of every design the search scores (gains, τ), and of a start design
DESIGN_DIGITS = 10
START_DIGITS = 7


def round_significant(x, digits: int) -> np.ndarray:
    """``x`` rounded to ``digits`` significant decimal digits, elementwise, by Python's correctly rounded decimal
    conversion (no libm or SIMD function is involved: the same result on every machine)."""
    a = np.asarray(x, float)
    return np.array([float(f"{v:.{digits - 1}e}") if math.isfinite(v) else v for v in a.ravel()]).reshape(a.shape)


def with_filter(rig, tau: float):
    """The rig with the derivative filter τ [s] (the file's other controller settings kept)."""
    return rig.with_derivative_filter(tau)


def design_rig(rig, tau: float, ki=None):
    """The rig that runs one candidate: its τ and, for the ``pid`` structure, its integral gains ``ki``."""
    return with_filter(rig, tau).with_integral_gains(ki)


def default_integral_gains(problem, k: np.ndarray, integral_time_s: float | None = None) -> np.ndarray:
    """A start for the ``pid`` structure's integral gains on the PD gains k: equal weights, so that the
    integrator nulls the sum of the gap errors, with the sign and size that put the integrator's slow pole at
    −1/T_i at DC (T_i = ``integral_time_s``, default :data:`INTEGRAL_TIME_S`).

    At rest the PD loop responds to the integrator's command −Q with z_j = (b_j/a_j) Q / (1 − Σ kp_l b_l/a_l)
    (:func:`tuner.tuning.problem.static_sensitivity`'s den), so Q̇ = Σ ki_j z_j = Q Σ ki_j (b_j/a_j) / den:
    ki_j = −den / (T_i Σ_l b_l/a_l).
    """
    lin = problem.rig.with_structure("pd") if problem.rig.controller is not None else problem.rig
    from ..model.plant import linearise, operating_point
    L = linearise(operating_point(lin))
    ratio = L.b / L.a
    den = 1.0 - float(np.dot(np.asarray(k, float)[0::2], ratio))
    ti = INTEGRAL_TIME_S if integral_time_s is None else float(integral_time_s)
    return np.full(problem.rig.n_balls, -den / (ti * float(np.sum(ratio))))


def eigen_check(problem, K: np.ndarray, tau: np.ndarray, KI: np.ndarray | None = None
                ) -> tuple[np.ndarray, list, np.ndarray]:
    """Per candidate (gains K (P, 2N), τ (P,), and for the ``pid`` structure integral gains KI (P, N)): passes the
    problem's eigenvalue checks, the verified result, and a violation measure (0 when it passes; the search's
    penalty grows with it).

    The check is :func:`tuner.tuning.problem.verify` of the problem with the candidate's τ, with the
    damping bound of the ``decay`` objective (``survive`` keeps ζ ≥ ζ_min as a constraint). The
    violation sums the relative shortfalls of stability, decay, damping, static sensitivity and box.
    """
    from .problem import TuningResult, metrics, verify
    ok = np.zeros(len(K), bool)
    viol = np.zeros(len(K))
    res = []
    base = replace(problem, objective="decay")
    box = np.tile([problem.kp_bound, problem.kd_bound], problem.rig.n_balls)
    for i, (k, t) in enumerate(zip(K, tau)):
        p = replace(base, rig=design_rig(problem.rig, t, None if KI is None else KI[i]))
        with np.errstate(all="ignore"):
            r = verify(TuningResult(status="optimal", problem=p, gains=Gains.from_vector(k)))
            ok[i] = r.ok and np.all(np.isfinite(k))
            if not ok[i]:
                m = metrics(p.nominal(), Gains.from_vector(k), p.model)
                a, z, S = m["decay_rate_1_s"], m["min_damping"], m["static_sensitivity"]
                v = 1e-3 + max(0.0, -a) / 10 + (1.0 if a <= 0 else 0.0)
                v += max(0.0, p.min_decay - a) / max(p.min_decay, 1.0) + max(0.0, p.min_damping - z)
                if p.max_static_sensitivity:
                    v += max(0.0, (S if math.isfinite(S) else 1e9) / p.max_static_sensitivity - 1)
                v += float(np.sum(np.maximum(0.0, np.abs(k) / box - 1)))
                viol[i] = min(v, 1e3) if math.isfinite(v) else 1e3
        res.append(r)
    return ok, res, viol


def target_kinds(rig, constraints=()) -> tuple[str, ...]:
    """The kinds the objective maximises: the file's ``tuning.disturbances``, else ``--survive``'s, else sensor."""
    kinds = [d.kind for d in rig.tuning.disturbances] or [c.kind for c in constraints] or ["sensor"]
    return tuple(dict.fromkeys(kinds))


def reference_magnitudes(rig, kinds, constraints=()) -> np.ndarray:
    """Per kind, the magnitude the objective is measured against (see the module docstring)."""
    from ..sim.survival import first_guess
    out = []
    for k in kinds:
        m = [d.magnitude for d in rig.tuning.disturbances if d.kind == k] + [c.magnitude for c in constraints
                                                                             if c.kind == k]
        out.append(max(m) if m else min(first_guess(rig, k, j) for j in range(rig.n_balls)))
    return np.array(out)


def score_envelope(env, kinds, ref: np.ndarray) -> np.ndarray:
    """Objective per design: the smallest worst-magnitude/reference over ``kinds``, times the first reference
    when every kind has the same unit (then it is a magnitude in that unit)."""
    from ..sim.survival import UNITS
    W = env.worst_magnitudes(list(kinds))                 # (designs, kinds)
    rel = np.min(W / ref[None, :], axis=1)
    same_unit = len({UNITS[k] for k in kinds}) == 1
    return rel * (ref[0] if same_unit else 1.0)


def population_envelope(rig, K: np.ndarray, tau: np.ndarray, kinds, *, tolerance: float = 0.05,
                        duration_s: float = 1.0, check_below: float = 0.8, points: int = 6, max_rounds: int = 12):
    """One vectorised :func:`tuner.survival.survival_envelope` of every design (rows of K, τ per design)."""
    from ..sim.survival import survival_envelope
    return survival_envelope(rig, np.asarray(K, float), kinds=kinds, tolerance=tolerance, duration_s=duration_s,
                             derivative_filter_s=np.asarray(tau, float), check_below=check_below, points=points,
                             max_rounds=max_rounds, predict=False)


def survive_check(rig, K: np.ndarray, tau: np.ndarray, constraints, *, duration_s: float = 1.0,
                  step_time_s: float = 0.1, phases: int | None = None, plants=None, ki=None
                  ) -> tuple[np.ndarray, list]:
    """Per design: survives every ``--survive`` constraint (each ball, both signs, every plant; one batch)?

    Same rule as :func:`tuner.survival.check_disturbance_spec` (rest jitter from 8 rest trials,
    survived = levitated and at rest), through :func:`tuner.sim.batch.run_batch`. Returns (passes (D,),
    failures per design).
    """
    from ..sim.batch import run_batch
    from ..sim.simulate import controller_config
    from ..sim.survival import PHASES, _mode
    phases = PHASES if phases is None else phases
    K = np.atleast_2d(np.asarray(K, float))
    D, N = K.shape[0], rig.n_balls
    tau = np.broadcast_to(np.asarray(tau, float), (D,))
    runs, labels = [], []
    for d in range(D):
        for c in constraints:
            for j in range(N):
                for s in (1, -1):
                    runs.append((d, c.kind, j, s * c.magnitude))
                    labels.append(f"{c.kind} {'+' if s > 0 else '-'}{c.magnitude:g} on {rig.ball_names[j]}")
    b = run_batch(rig, controller_config(rig, Gains.from_vector(K[0])), K[:, 0::2], K[:, 1::2], tau, runs, plants,
                  phases=phases, step_time_s=step_time_s, duration_s=duration_s, ki=ki)
    names = plants.labels if plants is not None else ("nominal",)
    many = len(names) > 1
    passes = np.array([bool(all(x["levitated"] for x in b.rest_runs[d])) for d in range(D)])
    fails = [[] if passes[d] else ["at rest: lost"] for d in range(D)]
    for i, (d, *_rest) in enumerate(runs):
        for p in range(len(names)):
            for q in range(phases):
                if not b.survived[i, p, q]:
                    f = b.result.failure[b.trial[i, p, q]]
                    passes[d] = False
                    fails[d].append((f"{names[p]}: " if many else "") + labels[i]
                                    + (f" (phase {q}/{phases})" if phases > 1 else "") + ": "
                                    + (_mode(f) if f else "still moving at the end"))
    return passes, fails


def ladder_scores(rig, K: np.ndarray, tau: np.ndarray, kinds, ref: np.ndarray, *, ladder=None,
                  duration_s: float = 0.6, step_time_s: float = 0.1, phases: int = 1,
                  plants=None, graded: bool = False, ki=None) -> tuple[np.ndarray, dict]:
    """The search's cheap objective: survival on a fixed geometric ladder of magnitudes, one batch.

    For every design, kind, ball and sign the magnitudes ``ref_k · ladder`` are simulated together
    with the design's 8 rest trials (the same rule as :func:`tuner.survival.survival_envelope`:
    levitated and at rest within the rest band of the design's own rest jitter), on every plant of
    ``plants`` (default the nominal rig). A case's value is the largest ladder magnitude with every
    ladder magnitude up to it survived on every plant; the design's value, relative to ``ref``, is
    the smallest over its cases and kinds, plus a tie-break ``0.01 · (fraction of all its ladder
    trials survived)`` so that the search sees progress between rungs. Each rung runs at ``phases``
    quantisation phases and counts only when all of them survive. A design that does not levitate at
    rest on every plant scores 0; with ``graded`` (the robust search, whose new plants every design of the
    last round may drop) it scores −0.05 − 0.35 × the mean over the plants of its largest rest-trial
    displacement relative to the smallest setpoint gap (capped at 1): still below every design that holds
    every plant, but a slope the search can climb. Returns (values (D,), details).
    """
    from ..sim.batch import run_batch
    from ..sim.simulate import controller_config
    from ..sim.survival import _worst_rest_of
    ladder = np.asarray(LADDER if ladder is None else ladder, float)
    K = np.atleast_2d(np.asarray(K, float))
    D, N = K.shape[0], rig.n_balls
    cases = [(ki, k, j, s) for ki, k in enumerate(kinds) for j in range(N) for s in (1, -1)]
    runs = [(d, k, j, s * float(m * ref[ki])) for d in range(D) for ki, k, j, s in cases for m in ladder]
    b = run_batch(rig, controller_config(rig, Gains.from_vector(K[0])), K[:, 0::2], K[:, 1::2],
                  np.broadcast_to(np.asarray(tau, float), (D,)), runs, plants, phases=phases,
                  step_time_s=step_time_s, duration_s=duration_s, ki=ki)
    P = b.jitter.shape[1]
    ok = b.survived.all(axis=2).reshape(D, len(cases), len(ladder), P).transpose(0, 3, 1, 2)   # (D, P, cases, L)
    run = np.cumprod(ok, axis=3)                          # survived every rung up to this one
    top = np.where(run.any(axis=3), ladder[np.maximum(run.sum(axis=3) - 1, 0)], 0.0).min(axis=1)   # (D, cases)
    vals = top.min(axis=1) + 0.01 * ok.mean(axis=(1, 2, 3))
    rest_ok = np.array([all(x["levitated"] for x in b.rest_runs[d]) for d in range(D)])
    if graded:
        from ..model.plant import equilibrium_gaps
        R = b.rest_trials
        disp = b.result.max_displacement_m[:D * P * R].reshape(D, P, R).max(axis=2)
        disp = np.where(np.isfinite(disp), disp, np.inf)
        lost = -0.05 - 0.35 * np.minimum(disp / float(np.min(equilibrium_gaps(rig))), 1.0).mean(axis=1)
        vals = np.where(rest_ok, vals, lost)
    else:
        vals = np.where(rest_ok, vals, 0.0)
    rest = [_worst_rest_of(b.rest_runs[d]) for d in range(D)]
    return vals, {"trials": b.trials, "trial_seconds": b.trials * duration_s, "rest": rest, "case_top": top}


#: rungs of the search's ladder, relative to the reference magnitude of each kind: coarse below it (a
#: candidate far below is only graded), fine above it (the margin over the specification is what the
#: search maximises)
LADDER = np.array([0.3, 0.5, 0.7, 0.85, 0.93, 1.0, 1.04, 1.08, 1.16, 1.25, 1.35, 1.5, 1.7, 2.0])


# ---------------------------------------------------------------- the search
def _nlp_starts(problem, taus, variants, deadline, nlp, progress=None) -> list[tuple[np.ndarray, float, str]]:
    """Verified NLP designs (gains, τ, label): per τ, the problem's decay design and ``variants`` of it.

    A variant is a dict of TuningProblem overrides (e.g. a higher ζ_min), each at least as strict as
    the problem, so every start meets the problem's constraints. ``nlp(problem, method)`` solves one
    (the orchestrator's optimisation, :func:`tuner.tuning.solve.optimise`; passed in, so that this
    module does not import the orchestrator that calls it). ``progress(i, n)`` before solve i of n and after
    the last.
    """
    _tune = nlp
    out: list = []
    total = len(taus) * (1 + len(variants))
    for t, tau in enumerate(taus):
        rig = with_filter(problem.rig, tau)
        for v, kw in enumerate([dict[str, Any]()] + list(variants)):
            if progress is not None:
                progress(t * (1 + len(variants)) + v, total)
            left = deadline - time.perf_counter()
            if left <= 1:
                return out
            p = replace(problem, rig=rig, objective="decay", starts=min(problem.starts, 8),
                        time_limit_s=min(left, 60.0), **kw)
            try:
                r = _tune(p, "auto")
            except TunerInputError:
                continue
            if r.ok:
                label = "decay" + "".join(f" {k}={v:g}" for k, v in kw.items()) + f" τ={tau * 1e3:g} ms"
                out.append((round_significant(r.gains.vector, START_DIGITS), float(tau), label))
    if progress is not None and total:
        progress(total, total)
    return out


def default_variants(problem) -> list[dict]:
    """Start variants: stricter damping (ζ_min + 0.1, + 0.2), a tighter static sensitivity (0.6×)."""
    v = [{"min_damping": min(problem.min_damping + 0.1, 0.95)}, {"min_damping": min(problem.min_damping + 0.2, 0.95)}]
    if problem.max_static_sensitivity:
        v.append({"max_static_sensitivity": 0.6 * problem.max_static_sensitivity})
    return v


def solve_survive(problem, *, constraints=(), fixed_filter: bool = False, popsize: int = 12,
                  generations: int | None = None, search_duration_s: float = 0.6, search_phases: int = 2,
                  sigma0: float = 0.02,
                  tolerance: float = 0.02, variants=None, start_taus_s=None, extra_starts=(),
                  progress=None, seed: int | None = None, kinds=None, nlp=None, plants=None,
                  search_only: bool = False, spec_plants=None, start_progress=None):
    """Maximise the worst survivable magnitude (module docstring); returns a verified TuningResult.

    ``nlp``: the NLP solver of the start designs (:func:`tuner.tuning.solve.optimise`); None: no NLP
    starts (only ``extra_starts`` and the file's gains-free starts of the search). ``plants``: the training
    set (a :class:`~tuner.model.plants.PlantSet`; default the nominal rig): every score, constraint and
    verification is the worst over it (:mod:`.robust` grows it). ``search_only``: skip the verification and
    return ``(candidates, stats)``, the distinct feasible designs of the search as (value, gains, τ), best first.
    ``spec_plants``: the plants of the file's acceptance check that the verification prefers its passers by
    (default ``plants``; the robust mode's adversary's pool). ``start_progress(i, n)``: NLP start design i of n.
    """
    import cma

    from ..sim.survival import UNITS, require_sections, survival_envelope
    from .problem import TuningResult, best_point

    t0 = time.perf_counter()
    deadline = t0 + problem.time_limit_s
    # the winner's verification (full envelope of a few candidates) needs time after the search
    search_deadline = deadline - min(0.25 * problem.time_limit_s, 60.0)
    rig = problem.rig
    require_sections(rig)
    pid = rig.controller.structure == "pid"
    constraints = parse_survive(constraints)
    kinds = target_kinds(rig, constraints) if kinds is None else tuple(kinds)
    ref = reference_magnitudes(rig, kinds, constraints)
    unit = ref[0] if len({UNITS[k] for k in kinds}) == 1 else 1.0
    jitter_bound = rig.tuning.max_rest_jitter_m
    tau0 = rig.controller.derivative_filter_s
    seed = problem.seed if seed is None else seed
    N = rig.n_balls
    n_eval = 0
    stats = {"kinds": list(kinds), "reference_magnitudes": ref.tolist(), "start_designs": [], "generations": 0,
             "candidates_evaluated": 0, "candidates_simulated": 0, "simulate_calls": 0, "trial_seconds": 0.0,
             "fixed_filter": fixed_filter, "popsize": popsize, "seed": seed}
    # -- 1. NLP starts
    if start_taus_s is not None and len(start_taus_s) == 0:
        taus = []                                         # only the given starts
    elif fixed_filter:
        taus = [tau0]
    else:
        taus = list(start_taus_s or (tau0, 0.8 * tau0, 0.6 * tau0))
    starts = [(np.asarray(k, float), tau0 if fixed_filter else float(t), lab, *ki_) for k, t, lab, *ki_
              in extra_starts]
    if nlp is not None:
        nlp_problem = replace(problem, rig=rig.with_structure("pd")) if pid else problem   # PD starts, then ki
        starts += _nlp_starts(nlp_problem, taus, default_variants(problem) if variants is None else variants,
                              search_deadline, nlp, progress=start_progress)
    if pid:     # every start gets integral gains: its own, the file's, or the default on its PD gains
        given = rig.controller.integral_gains_rad_per_m_s
        starts = [(k, t, lab, np.asarray(rest[0], float) if rest and rest[0] is not None else
                   round_significant(np.asarray(given, float) if given is not None
                                     else default_integral_gains(problem, np.asarray(k, float)), START_DIGITS))
                  for k, t, lab, *rest in starts]
        rig = rig.with_integral_gains(starts[0][3]) if starts else rig
        problem = replace(problem, rig=rig)       # every later analysis of the problem runs a pid loop
    else:
        starts = [(k, t, lab, None) for k, t, lab, *_ in starts]
    if not starts:
        out_of_time = time.perf_counter() + 1 >= search_deadline        # _nlp_starts stops 1 s before it
        return TuningResult(status="time_limit" if out_of_time else "no_solution_found",
                            problem=problem, method="survive (NLP starts + CMA-ES)",
                            reason=("time limit: --time-limit ran out before an NLP start design was found"
                                    if out_of_time else "no solution found: no NLP start design verified for the "
                                    "problem's constraints"), solver_stats=stats)
    K0 = np.array([s[0] for s in starts])
    T0 = np.array([s[1] for s in starts])
    I0 = np.array([s[3] for s in starts]) if pid else None
    ok0, _, _ = eigen_check(problem, K0, T0, I0)
    keep = np.flatnonzero(ok0)
    best = {"value": -math.inf, "K": None, "tau": None, "label": None}
    history = []           # (value, K, tau) of every feasible simulated candidate

    def evaluate(K, T, KI, label=None):
        nonlocal n_eval
        K, T = round_significant(K, DESIGN_DIGITS), round_significant(T, DESIGN_DIGITS)
        KI = None if KI is None else round_significant(KI, DESIGN_DIGITS)
        ok, _, viol = eigen_check(problem, K, T, KI)
        viol = round_significant(viol, 6)      # CMA-ES ranks the infeasible by it: no rounding noise in the order
        vals = -1.0 - viol             # out of spec: below every feasible value, graded by the violation
        stats["candidates_evaluated"] += len(K)
        idx = np.flatnonzero(ok)
        if idx.size:
            KIi = None if KI is None else KI[idx]
            v, det = ladder_scores(rig, K[idx], T[idx], kinds, ref, duration_s=search_duration_s,
                                   phases=search_phases, plants=plants, graded=plants is not None, ki=KIi)
            v = v * unit
            raw = v.copy()
            if jitter_bound:            # tuning.max_rest_jitter_m: a design more restless is out of spec
                jit = np.array([max(x["rest_jitter_m"].values()) for x in det["rest"]])
                v = np.where((jit <= jitter_bound) | (v < 0), v, -0.5 - np.minimum(jit / jitter_bound - 1, 0.4))
            stats["simulate_calls"] += 1
            stats["candidates_simulated"] += idx.size
            stats["trial_seconds"] += det["trial_seconds"]
            if constraints:
                passes, _ = survive_check(rig, K[idx], T[idx], constraints, duration_s=search_duration_s,
                                          phases=search_phases, plants=plants, ki=KIi)
                v = np.where(passes, v, np.minimum(v, 0.0) - 0.5)     # infeasible: below any feasible value
            vals[idx] = v
            for i, vi, ri in zip(idx, v, raw):
                history.append((float(vi), K[i].copy(), float(T[i]), float(ri), None if KI is None else KI[i].copy()))
                if vi > best["value"]:
                    best.update(value=float(vi), K=K[i].copy(), tau=float(T[i]), label=label)
        n_eval += len(K)
        return vals, ok

    if keep.size:
        v0, _ = evaluate(K0[keep], T0[keep], None if I0 is None else I0[keep], "start")
        for i, v in zip(keep, v0):
            stats["start_designs"].append({"label": starts[i][2], "gains": K0[i].tolist(), "derivative_filter_s": T0[i],
                                           "integral_gains": None if I0 is None else I0[i].tolist(),
                                           "start_value": float(v), "best_value": float(v)})
    if progress is not None:
        progress(0, generations or 0)
    # -- 2. CMA-ES from the best starts (restarts while time is left)
    order = sorted(range(len(stats["start_designs"])), key=lambda i: -stats["start_designs"][i]["start_value"])
    gen_total = 0
    rng_seed = int(seed) % (2 ** 31 - 2) + 1
    box = np.tile([problem.kp_bound, problem.kd_bound], N)
    budget = generations
    # up to 40 generations a start (three starts); a larger budget spreads over them: generations=120 is the
    # search without a budget, ended by its count instead of the clock
    per_start = 40 if budget is None else max(40, -(-budget // 3))
    for rank, si in enumerate(order[:3]):
        if time.perf_counter() > search_deadline or (budget is not None and gen_total >= budget):
            break
        st = stats["start_designs"][si]
        k0, t_start = np.asarray(st["gains"]), float(st["derivative_filter_s"])
        scale = np.maximum(np.abs(k0), 1e-9)
        x0 = list(k0 / scale) + ([] if fixed_filter else [math.log10(t_start)])
        lo = list(-box / scale) + ([] if fixed_filter else [math.log10(TAU_BOUNDS_S[0])])
        hi = list(box / scale) + ([] if fixed_filter else [math.log10(TAU_BOUNDS_S[1])])
        nt = len(x0)
        if pid:               # the integral gains, relative to the start's (one scale: their ratio is the combination)
            i0 = np.asarray(st["integral_gains"], float)
            iscale = max(float(np.max(np.abs(i0))), 1e-9)
            x0 += list(i0 / iscale)
            lo += [-INTEGRAL_RANGE] * N
            hi += [INTEGRAL_RANGE] * N
        sig = sigma0
        opts = {"seed": rng_seed + rank, "popsize": popsize, "bounds": [lo, hi], "verbose": -9, "tolflatfitness": 5,
                "CMA_stds": [1.0] * (2 * N) + ([] if fixed_filter else [1.5]) + ([INTEGRAL_STD] * N if pid else [])}
        es = cma.CMAEvolutionStrategy(x0, sig, opts)
        best_here = st["start_value"]
        while not es.stop():
            if time.perf_counter() > search_deadline or (budget is not None and gen_total >= budget):
                break
            X = np.array(es.ask())
            K = X[:, :2 * N] * scale
            T = np.full(len(X), t_start) if fixed_filter else 10.0 ** X[:, 2 * N]
            vals, _ = evaluate(K, T, X[:, nt:] * iscale if pid else None, st["label"])
            es.tell(list(X), list(-vals))
            best_here = max(best_here, float(np.max(vals)))
            gen_total += 1
            stats["generations"] = gen_total
            if progress is not None:
                progress(gen_total, budget or 0)
            if gen_total >= per_start * (rank + 1):
                break
        st["best_value"] = best_here
    stats["evaluations"] = n_eval
    stats["time_limit_reached"] = time.perf_counter() > search_deadline
    # -- 3. verify the best few by the full envelope at the stated tolerance
    hist = sorted(history, key=lambda h: -h[0])
    cands, seen = [], set()
    for v, K, T, _, KI in hist:
        key = (tuple(np.round(K, 6)), round(T, 9), None if KI is None else tuple(np.round(KI, 6)))
        if v > 0 and key not in seen:
            seen.add(key)
            cands.append((v, K, T, KI))
        if len(cands) >= VERIFY_CANDIDATES:
            break
    if search_only:
        stats["wall_time_s"] = time.perf_counter() - t0
        stats["best_search_objective"] = max((h[3] for h in history), default=None)
        return cands, stats
    method = "survive (NLP starts + CMA-ES" + (", fixed filter" if fixed_filter else "") + ")"
    if not cands:
        bp = best_point(problem, [best["K"]] if best["K"] is not None else [])
        if bp:
            bp["meets_spec"] = False
            bp["survivable"] = {"search_objective": max((h[3] for h in history), default=None)}
        st = "time_limit" if stats["time_limit_reached"] else "no_solution_found"
        why = ("no design meets the --survive constraints (" + ", ".join(c.label() for c in constraints)
               + f"); best worst-case magnitude reached {_best_reached(history)}") if constraints else \
            "no candidate survived any disturbance"
        stats["wall_time_s"] = time.perf_counter() - t0
        return TuningResult(status=st, problem=problem, method=method, reason=f"no solution found: {why}",
                            solver_stats=stats, best_point=bp)
    Kc = np.array([c[1] for c in cands])
    Tc = np.array([c[2] for c in cands])
    Ic = np.array([c[3] for c in cands]) if pid else None
    n0 = VERIFY_SUBSTEPS[0]
    env = survival_envelope(rig, Kc, kinds=kinds, tolerance=tolerance, derivative_filter_s=Tc, predict=False,
                            substeps=n0, plants=plants, integral_gains=Ic)
    stats["trial_seconds"] += env.trial_seconds
    passes = np.ones(len(Kc), bool)
    if constraints:
        passes, fails = survive_check(rig, Kc, Tc, constraints, plants=plants, ki=Ic)
    spec_ok = spec_passers(rig, Kc, Tc, Ic, spec_plants or plants)
    prefer = spec_ok | ~np.any(spec_ok)

    def ranked(v, q):
        """A candidate's value as the choice ranks it: −1 when it fails a --survive constraint, at most 0 when it
        fails the file's spec and another candidate passes it."""
        v = np.where(passes[q], v, -1.0)
        return np.where(prefer[q], v, np.minimum(v, 0.0))

    by_step = [{n0: float(x)} for x in score_envelope(env, kinds, ref)]
    step_env: list[dict] = [{n0: (env, q)} for q in range(len(Kc))]
    upper = ranked(np.array([b[n0] for b in by_step]), np.arange(len(Kc)))   # the other steps can only lower it
    vv = upper.copy()
    done = np.full(len(Kc), len(VERIFY_SUBSTEPS) == 1)
    # the other steps, best first, two candidates a batch; a candidate whose value at the first step is no
    # better than a fully verified one's cannot win, and is not run at the others (its value is left an upper
    # bound, reported as such)
    while not done.all():
        bar = max(0.0, float(np.max(vv[done]))) if done.any() else 0.0
        todo = [int(q) for q in np.argsort(-upper, kind="stable") if not done[q] and upper[q] > bar]
        if not todo:
            break
        batch = todo[:2]
        for n in VERIFY_SUBSTEPS[1:]:
            e = survival_envelope(rig, Kc[batch], kinds=kinds, tolerance=tolerance, derivative_filter_s=Tc[batch],
                                  predict=False, substeps=n, plants=plants,
                                  integral_gains=None if Ic is None else Ic[batch])
            stats["trial_seconds"] += e.trial_seconds
            for b, (q, x) in enumerate(zip(batch, score_envelope(e, kinds, ref))):
                by_step[q][n] = float(x)
                step_env[q][n] = (e, b)
        for q in batch:
            vv[q] = ranked(min(by_step[q].values()), q)
            done[q] = True
    win = int(np.argmax(np.where(done, vv, -np.inf))) if done.any() else int(np.argmax(vv))
    stats["verify_substeps"] = list(VERIFY_SUBSTEPS)
    stats["verified"] = [{"search_value": c[0], "verified_value": float(vv[q]), "gains": c[1].tolist(),
                          "derivative_filter_s": c[2], "integral_gains": None if c[3] is None else c[3].tolist(),
                          "passes_file_spec": bool(spec_ok[q]),
                          "value_by_substeps": {str(n): x for n, x in by_step[q].items()},
                          "every_step_run": bool(done[q])}
                         for q, c in enumerate(cands)]
    stats["wall_time_s"] = time.perf_counter() - t0
    if vv[win] <= 0:
        bp = best_point(problem, [Kc[0]])
        return TuningResult(status="no_solution_found", problem=problem, method=method,
                            reason="no solution found: the best candidates fail the --survive constraints in the "
                                   f"verifying runs; best worst-case magnitude reached {_best_reached(history)}",
                            solver_stats=stats, best_point=bp)
    K, T = Kc[win], float(Tc[win])
    KIw = None if Ic is None else Ic[win]
    _, res, _ = eigen_check(problem, K[None, :], np.array([T]), None if KIw is None else KIw[None, :])
    r = res[0]
    survival = {"kinds": list(kinds), "objective": float(vv[win]),
                "worst": {k: e for k, e in env.worst(win).items()},
                "envelope": env.entries(win), "rest": env.rest[win], "tolerance": tolerance, "phases": env.phases,
                "substeps": env.substeps,
                "worst_by_substeps": {str(n): e.worst(b) for n, (e, b) in step_env[win].items()},
                "below_spec": below_spec(rig, env.entries(win))}
    return replace(r, problem=problem, objective_value=float(vv[win]), method=method, solver_stats=stats,
                   metrics={**r.metrics, "derivative_filter_s": None if fixed_filter else T, "survival": survival,
                            **({} if KIw is None else {"integral_gains_rad_per_m_s": [float(x) for x in KIw]})},
                   certificate={**r.certificate, "survival": {
                       "envelope_tolerance": tolerance, "duration_s": env.duration_s,
                       "constraints": [c.label() for c in constraints]}})


def spec_passers(rig, K: np.ndarray, tau: np.ndarray, KI: np.ndarray | None, plants) -> np.ndarray:
    """Which designs pass the file's acceptance check (``tuning.disturbances``, the check `tune` runs again) on
    ``plants``: the verification prefers them. All, when the file states no disturbances."""
    if not rig.tuning.disturbances:
        return np.ones(len(K), bool)
    from ..sim.survival import check_disturbance_spec
    return np.array([check_disturbance_spec(design_rig(rig, t, None if KI is None else KI[q]), Gains.from_vector(k),
                                            plants=plants)["passed"] for q, (k, t) in enumerate(zip(K, tau))])


def below_spec(rig, entries) -> list[dict]:
    """The envelope entries whose limit is below the magnitude ``tuning.disturbances`` asks of their kind and ball:
    a failure was found at a smaller magnitude than the specification's, even when the runs at exactly the
    specification's magnitude survive (survival is not monotone near the edge)."""
    out = []
    for d in rig.tuning.disturbances:
        for e in entries:
            if e["kind"] == d.kind and (d.ball == "each" or e["ball"] == d.ball) and e["max_magnitude"] is not None \
                    and e["max_magnitude"] < d.magnitude:
                out.append({**e, "spec_magnitude": d.magnitude})
    return out


def _best_reached(history) -> str:
    if not history:
        return "none (no candidate was simulated)"
    v = max(h[3] for h in history)
    return f"{v:.4g} (search ladder, 0.6 s runs)"


def reject_unsurvived(problem, res):
    """``--survive`` as a constraint of another objective: the verified design must survive every constraint.

    A design that fails is rejected: ``no_solution_found`` (not a proof) with the design as the best
    point and, per constraint kind, the worst magnitude it survives (its envelope at 10 %).
    """
    from ..sim.survival import UNITS, require_sections, survival_envelope
    from .problem import best_point
    require_sections(problem.rig)
    rig = problem.rig
    tau = res.metrics.get("derivative_filter_s") or rig.controller.derivative_filter_s
    K = res.gains.vector[None, :]
    passes, fails = survive_check(rig, K, np.array([tau]), problem.survive)
    rec = {"constraints": [c.label() for c in problem.survive], "passed": bool(passes[0]), "failures": fails[0]}
    if passes[0]:
        return replace(res, certificate={**res.certificate, "survive": rec})
    kinds = tuple(dict.fromkeys(c.kind for c in problem.survive))
    env = survival_envelope(rig, K, kinds=kinds, tolerance=0.1, derivative_filter_s=np.array([tau]), predict=False,
                            check_below=0.8, points=6)
    worst = {k: float(v) for k, v in zip(kinds, env.worst_magnitudes(list(kinds))[0])}
    rec["best_magnitude_reached"] = worst
    bp = best_point(problem, [res.gains.vector])
    bp["meets_spec"] = False
    bp["fails"] = bp.get("fails", []) + [f"--survive: {f}" for f in fails[0]]
    bp["survivable"] = worst
    text = ", ".join(f"{k} {v:.3g} {UNITS[k]}" for k, v in worst.items())
    return replace(res, status="no_solution_found", gains=None, best_point=bp,
                   certificate={**res.certificate, "survive": rec},
                   reason=f"no solution found: the {problem.objective} design fails the --survive constraints ("
                          + "; ".join(fails[0][:4]) + (" …" if len(fails[0]) > 4 else "")
                          + f"); best magnitude reached (its worst case): {text}")
