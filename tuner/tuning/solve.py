"""Orchestration of the tuning stage: objective dispatch, start points, the LMI seed, verification.

:func:`tune` is the entry point (re-exported by :mod:`tuner.tuning`); the formulations themselves
are in :mod:`tuner.tuning.backends`.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ..analysis.stability import classify
from ..errors import TunerError, TunerInputError
from ..model.closed_loop import Gains, closed_loop_basis
from .problem import TuningProblem, TuningResult, best_point, limits, verify

__all__ = ["METHODS", "NoStartError", "tune", "start_points", "solve_lmi_checked", "place_poles", "optimise"]

METHODS = ("auto", "casadi", "cvxpy")


class NoStartError(TunerError):
    """:func:`start_points` found no start inside the gain box (not bad input, and not a proof of infeasibility:
    :func:`tune` reports it as ``no_solution_found``)."""


def place_poles(basis, poles) -> np.ndarray:
    """The gains K [rad/m, rad·s/m] that give the closed loop of ``basis`` the poles ``poles`` [1/s].

    The one pole placement of the package: solve the affine map p0 + K·Q = Π(s − λ) (the ideal model
    has exactly 2N free coefficients). Equal to ``control.acker`` on the ideal model to 1e-15 relative;
    used instead so that tuning does not import python-control (about 1 s).
    """
    target = np.real(np.poly(poles))
    return np.linalg.solve(basis.Q[:, 1:].T, (target - basis.p0)[1:])


def _pd_model(lin):
    from ..model.plant import linearise
    return linearise(dataclasses.replace(lin.op, rig=lin.rig.with_structure("pd")))


def start_points(problem: TuningProblem, extra: list[np.ndarray] | None = None,
                 deadline: float | None = None) -> list[np.ndarray]:
    """Diverse starting gains: ideal-model pole placements at random speeds and damping, seeded.

    The first start is the reference design (poles at −ω0·(1, 1.25, 1.5, …), ω0 = sqrt(max a)).
    Starts outside the gain box are dropped; for the servo model, stable starts come first. Raises
    :class:`NoStartError` when none is left. No more candidates are placed after ``deadline``
    (time.perf_counter() seconds: 10 000 starts took 13 s to place, past a 5 s limit).
    """
    lin = problem.nominal()
    # placed on the PD law's ideal model (2N gains, 2N free coefficients); with the pid structure the integrator's
    # fixed gains then move the poles a little, and the stability ordering below is on the problem's own loop
    basis = closed_loop_basis(lin if lin.rig.controller is None or lin.rig.controller.integral is None else
                              _pd_model(lin), "ideal")
    w0 = math.sqrt(float(np.max(lin.a)))
    n = 2 * lin.n_balls
    rng = np.random.default_rng(problem.seed)
    cands = [place_poles(basis, -w0 * (1 + 0.25 * np.arange(n)))] + list(extra or [])
    if problem.max_natural_frequency and problem.model == "ideal":
        # the decay optimum inside a disk crowds every pole near −ω_max: start some runs there
        wm = problem.max_natural_frequency
        for r in (0.9, 0.8, 0.6):
            cands.append(place_poles(basis, -wm * r * (1 - 0.02 * np.arange(n))))
    tries = 0
    while len(cands) < 6 * problem.starts and tries < 50 * problem.starts:
        if deadline is not None and tries % 64 == 63 and time.perf_counter() > deadline:
            break
        tries += 1
        k = n // 2
        re = -w0 * rng.uniform(0.3, 2.5, k)
        im = -re * np.tan(rng.uniform(0, math.acos(max(problem.min_damping, 0.05)), k))
        poles = np.concatenate([re + 1j * im, re - 1j * im])
        cands.append(place_poles(basis, poles))
    box = np.tile([problem.kp_bound, problem.kd_bound], lin.n_balls)
    cands = [c for c in cands if np.all(np.abs(c) <= box)]
    if not cands:
        raise NoStartError("no pole-placement start lies inside the gain box (|kp| <= "
                           f"{problem.kp_bound:g} rad/m, |kd| <= {problem.kd_bound:g} rad·s/m); enlarge "
                           "tuning.kp_bound_rad_per_m / kd_bound_rad_s_per_m")
    if problem.model != "ideal":
        ok = classify(closed_loop_basis(lin, problem.model), np.array(cands))
        cands = [c for c, s in zip(cands, ok) if s] + [c for c, s in zip(cands, ok) if not s]
    return [cands[0]] + cands[1:problem.starts]


def _center(problem: TuningProblem, method: str) -> TuningResult:
    """kp at the Chebyshev centre of the ideal-model kp slice, at the kd of the decay-optimal ideal design."""
    from ..analysis.region import kp_polyhedron
    from ..model.closed_loop import GainBox
    from .backends.cvxpy_backend import chebyshev_centre

    lin = problem.nominal()
    if problem.model != "ideal":
        raise TunerInputError("--objective", "objective", "center needs --model ideal: the kp slice is a polyhedron "
                              "only for the ideal actuator (with the servo it is not, and its Chebyshev centre "
                              "in the gain box is not a stabilising design)", problem.model)
    if lin.n_balls != 2 or np.any(lin.gamma != 0):
        raise TunerInputError("--objective", "objective", "center needs N = 2 balls without damping (the kp slice "
                              "is a polyhedron only then)", f"N={lin.n_balls}")
    decay = _tune(replace(problem, objective="decay"), method=method)
    if not decay.ok:
        return replace(decay, problem=problem, reason="center: the decay design that fixes kd failed: " + decay.reason)
    kd = decay.design_gains.kd
    poly = kp_polyhedron(lin, kd, GainBox(problem.kp_bound, problem.kd_bound))
    c, r, info = chebyshev_centre(poly)
    if poly.empty_reason or not np.all(np.isfinite(c)):
        # the verified decay design's kp lies in this polyhedron: empty or no centre is numerical trouble
        return TuningResult(status="solver_failure", problem=problem, method="cvxpy",
                            reason="solver failure: " + (poly.empty_reason or "Chebyshev LP failed")
                                   + " although the decay design's kp lies in the kp polyhedron",
                            solver_stats=info, best_point=best_point(problem, [decay.design_gains.vector]))
    g = Gains(kp=tuple(c), kd=kd)
    res = TuningResult(status="optimal", problem=problem, gains=g, objective_value=r, method="cvxpy (LP)",
                       solver_stats=info, certificate={"kind": "Chebyshev disc inside the exact kp polyhedron",
                                                       "radius_rad_per_m": r, "vertices": poly.vertices.tolist(),
                                                       "kd_from_decay_design": list(kd)},
                       limits=decay.limits)
    return verify(res)


def _radius(problem: TuningProblem, method: str, progress=None, iterations: int = 8) -> TuningResult:
    """Maximise ρ: the largest box m, k, θ0 ∈ nominal·[1 − ρ, 1 + ρ] whose vertices all meet the spec.

    Bisection on ρ; each step is the robust (vertex) design of the box. The vertices are
    necessary for the whole box (see :mod:`tuner.analysis.robustness`); the returned metrics carry the
    sampled radius of the final gains as the check.
    """

    import time

    from ..analysis.robustness import robustness_radius
    from ..model.rig import Uncertainty

    deadline = time.monotonic() + problem.time_limit_s      # the whole bisection's budget, not each step's
    lo, hi, best, steps = 0.0, 0.5, None, 0
    for i in range(iterations):
        left = deadline - time.monotonic()
        if left <= 0:
            break
        rho = 0.5 * (lo + hi) if best is not None or i else 0.05
        rig = problem.rig.replace(uncertainty=Uncertainty(mass_rel=rho, force_constant_rel=rho, theta0_rel=rho))
        res = _tune(replace(problem, rig=rig, objective="robust", time_limit_s=left), method)
        if progress is not None:
            progress(i + 1, iterations)
        if res.ok:
            best, lo = (rho, res), rho
        elif res.status == "time_limit":
            break                   # cut short by the shared budget: no verdict on this ρ, the bracket stays
        else:
            hi = rho
        steps += 1
    timed_out = steps < iterations
    if best is None:
        return TuningResult(status="time_limit" if timed_out else "no_solution_found", problem=problem,
                            method="casadi (bisection on the vertex design)",
                            reason=(f"--time-limit ({problem.time_limit_s:g} s) ran out after {steps} of {iterations} "
                                    "bisection steps with no robust design verified" if timed_out else
                                    "no solution found (not a proof of infeasibility): no robust design verified "
                                    f"for any box radius tried (the smallest {hi:.3g})"))
    rho, res = best
    sampled = robustness_radius(problem.nominal(), res.design_gains, problem.model, samples=5000)
    return replace(res, problem=problem, objective_value=rho, method="casadi (bisection on the vertex design)",
                   metrics={**res.metrics, "robustness_radius": sampled["value"], "vertex_radius_designed": rho},
                   certificate={**res.certificate, "radius": {
                       "designed_on_vertices": rho, "bisection_bracket": [lo, hi], "sampled": sampled,
                       "bisection_steps": steps, "stopped_by_time_limit": timed_out}})


def tune(problem: TuningProblem, method: str = "auto", simulate: bool = True, progress=None,
         start_progress=None) -> TuningResult:
    """Solve a tuning problem and return a verified :class:`TuningResult`.

    Parameters
    ----------
    problem : TuningProblem
        From :func:`~tuner.tuning.problem_from_rig`: objective, model, bounds (ζ, α [1/s], ω [rad/s],
        static sensitivity [m/m]), gain box [rad/m, rad·s/m], starts, time limit [s].
    method : {"auto", "casadi", "cvxpy"}
        casadi: IPOPT multi-start (any model); cvxpy: LMI synthesis (ideal model); auto: casadi,
        seeded with the LMI design on the ideal model.
    simulate : bool
        Also require an optimal result to pass the nonlinear simulation of
        :func:`tuner.sim.validation.validate_design` (rest with quantisation, a small reference step
        on each ball); else it is returned as ``verification_failed`` without gains.
    progress : callable, optional
        ``progress(i, n)`` before start i of n and at the end; for ``objective: survive``, after each CMA-ES
        generation (n = 0: open-ended).
    start_progress : callable, optional
        For ``objective: survive``: ``start_progress(i, n)`` before NLP start design i of n and after the last
        (the decay designs the search begins from: the search's first minutes).

    Returns
    -------
    TuningResult
        Frozen. ``status`` from :data:`~tuner.tuning.STATUS_TABLE`; ``gains`` (only when optimal),
        ``metrics`` (decay rate [1/s], damping, …), ``poles`` [1/s], ``certificate``,
        ``solver_stats``, ``best_point`` (a failed run). Every optimal result is verified by the
        eigenvalues of the closed loop on every plant.
    """
    res = _tune(problem, method, progress, start_progress)
    tau = res.metrics.get("derivative_filter_s") if res.ok else None
    if res.ok and problem.survive and problem.objective != "survive":
        from .survive import reject_unsurvived
        res = reject_unsurvived(problem, res)
    if res.ok and not simulate:
        res = replace(res, certificate={**res.certificate, "simulation": {
            "ran": False, "passed": None, "reason": "not verified by simulation: skipped on request (--no-simulate)"}})
    elif res.ok:
        from ..sim.validation import validate_design
        from .survive import with_filter
        rig_v = problem.rig if tau is None else with_filter(problem.rig, tau)     # the design's own τ
        rig_v = rig_v.with_integral_gains(res.metrics.get("integral_gains_rad_per_m_s"))   # and integral gains
        v = validate_design(rig_v, res.gains)      # ran: False with the reason when a section is missing
        res = replace(res, certificate={**res.certificate, "simulation": v})
        if v["ran"] and not v["passed"]:
            point = best_point(problem, [res.design_gains.vector])
            point["fails"] = point.get("fails", []) + ["nonlinear simulation: " + "; ".join(v["failures"])]
            point["meets_spec"] = False
            return replace(res, status="verification_failed", gains=None, best_point=point,
                            reason="nonlinear simulation failed: " + "; ".join(v["failures"]))
    return res


def _tune(problem: TuningProblem, method: str = "auto", progress=None, start_progress=None) -> TuningResult:
    """The optimisation itself (no simulation)."""
    if method not in METHODS:
        raise TunerInputError("--method", "method", f"must be one of {', '.join(METHODS)}", method)
    deadline = time.perf_counter() + problem.time_limit_s
    nominal = problem.nominal()
    if not nominal.controllable:
        return TuningResult(status="infeasible", problem=problem, method=method,
                            reason="infeasible (proof: the linear model is uncontrollable): two balls share their "
                                   "dynamics (e.g. equal a_j), so no gains can stabilise the rig",
                            certificate={"kind": "proof of infeasibility", "proof": "uncontrollable linear model"})
    lim = limits(nominal, problem.model, problem.max_natural_frequency)
    if lim.max_decay is not None and problem.min_decay > lim.max_decay:
        return TuningResult(status="infeasible", problem=problem, method=method,
                            reason=f"infeasible (proof: structural limit): min decay {problem.min_decay:g} 1/s "
                                   f"cannot be reached: {lim.reason} = {lim.max_decay:.6g} 1/s",
                            limits={"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason},
                            certificate={"kind": "proof of infeasibility", "proof": "structural limit",
                                         "max_decay_rate_1_s": lim.max_decay, "reason": lim.reason})
    if problem.model == "discrete" and problem.max_natural_frequency and problem.objective != "survive":
        # every pole with |ln z| ≤ ω_max T has |z| ≥ e^{−ω_max T}, so |Π z| ≥ e^{−n ω_max T} (survive moves τ: no proof)
        from ..analysis.discrete import pole_product_bound
        most, n = pole_product_bound(nominal, problem.kp_bound, problem.kd_bound)
        need = math.exp(-n * problem.max_natural_frequency * nominal.rig.need_controller().sample_time_s)
        if most * (1 + 1e-6) < need:          # (a margin for the rounding of the determinants)
            why = (f"every pole inside |ln z|/T <= w_max = {problem.max_natural_frequency:g} rad/s has |z| >= "
                   f"exp(-w_max T), so the product of the {n} poles, det Phi(K), must be >= {need:.4g} in magnitude; "
                   f"det Phi(K) = (-1)^n p(0) is affine in the gains and at most {most:.4g} over the gain box")
            return TuningResult(status="infeasible", problem=problem, method=method,
                                reason=f"infeasible (proof: structural limit): {why}",
                                certificate={"kind": "proof of infeasibility", "proof": "pole product",
                                             "max_abs_pole_product": most, "required_pole_product": need,
                                             "poles": n, "reason": why})
    if problem.objective == "center":
        return _center(problem, method)
    if problem.objective == "radius":
        return _radius(problem, method, progress)
    if problem.objective == "survive":
        from .survive import solve_survive
        budget: dict[str, Any] = {"generations": problem.survive_generations}
        if problem.survive_popsize is not None:
            budget["popsize"] = problem.survive_popsize
        if problem.robust_rigs:
            from .robust import solve_robust
            return solve_robust(problem, constraints=problem.survive, fixed_filter=problem.fixed_filter,
                                progress=progress, nlp=optimise, generations=problem.survive_generations,
                                popsize=problem.survive_popsize, start_progress=start_progress)
        return solve_survive(problem, constraints=problem.survive, fixed_filter=problem.fixed_filter,
                             progress=progress, nlp=optimise, start_progress=start_progress, **budget)
    if method == "cvxpy":
        res = solve_lmi_checked(problem, deadline)
        if not res.ok:
            res = replace(res, reason=res.reason + "; --method auto or casadi lets the NLP try")
        return res
    from .backends.casadi_backend import solve_casadi

    extra = []
    lmi = None
    if problem.model == "ideal" and problem.objective in ("decay", "robust"):
        # only a seed: whatever the LMI says (its infeasibility is never a proof, see cvxpy_backend), the NLP tries
        lmi = solve_lmi_checked(problem, deadline)
        if lmi.ok:
            extra.append(lmi.design_gains.vector)
    try:
        starts = start_points(problem, extra, deadline)
    except NoStartError as exc:              # the search had nowhere to begin: no design, and no proof either
        return TuningResult(status="no_solution_found", problem=problem, method=method,
                            reason=f"no solution found (not a proof of infeasibility): {exc}")
    if problem.formulation == "routh":
        res = solve_casadi(problem, starts, progress=progress, deadline=deadline)
    else:
        from .backends.factor_backend import solve_factor
        res = solve_factor(problem, starts, progress=progress, deadline=deadline)
        # (the Routh formulation's regions are continuous: no fallback for the sampled loop)
        if not res.ok and problem.formulation == "auto" and problem.model != "discrete" \
                and time.perf_counter() <= deadline:
            first = res
            res = solve_casadi(problem, starts, progress=progress, deadline=deadline)
            res = replace(res, solver_stats={**res.solver_stats, "factor_attempt": {
                "status": first.status, "reason": first.reason, "wall_time_s": first.solver_stats.get("wall_time_s"),
                "runs": first.solver_stats.get("runs")}})
            if not res.ok and not res.best_point:
                res = replace(res, best_point=first.best_point)
    if lmi is not None:
        res = replace(res, certificate={**res.certificate, "lmi": {
                          "status": lmi.status, "alpha_certified_1_s": lmi.objective_value, "reason": lmi.reason}},
                      solver_stats={**res.solver_stats, "lmi_seed": {
                          "status": lmi.status, "reason": lmi.reason,
                          "solver_statuses": lmi.solver_stats.get("solver_statuses")}})
    return res


#: the optimisation without the nonlinear check (the NLP starts of ``--objective survive`` call it)
optimise = _tune


def solve_lmi_checked(problem: TuningProblem, deadline: float | None = None) -> TuningResult:
    from .backends.cvxpy_backend import solve_lmi
    return solve_lmi(problem, deadline=deadline)
