"""What the CasADi/IPOPT backends share: IPOPT's statuses and deadline, the scaling, the gain-only
constraints, the one multi-start driver and the choice of the best verified start.

Both NLP formulations (:mod:`.casadi_backend`, the Routh entries; :mod:`.factor_backend`, the real
factors) import this module and nothing of each other.

Exports: :data:`IPOPT_STATUS`, :func:`ipopt_outcome`, :func:`ipopt_options`, :func:`start_outcome`,
:func:`failed_status`, :func:`reference_scaling`, :func:`gain_only_entries`, :func:`multistart`,
:func:`best_of`.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import casadi as ca
import numpy as np

from ... import interrupt
from ...model.closed_loop import closed_loop_basis
from ..polynomial import scale_frequency
from ..problem import TuningProblem, TuningResult

__all__ = ["IPOPT_STATUS", "ipopt_outcome", "ipopt_options", "start_outcome", "failed_status", "reference_scaling",
           "gain_only_entries", "clock", "multistart", "best_of"]

# IPOPT return_status -> the shared status of one solve; anything else (Maximum_Iterations_Exceeded,
# Restoration_Failed, Error_In_Step_Computation, Invalid_Number_Detected, …) is a solver failure.
# IPOPT's "Infeasible_Problem_Detected" is a local infeasibility (converged to a point of minimal
# violation), not a proof that no gains exist.
IPOPT_STATUS = {
    "Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "optimal",
    "Infeasible_Problem_Detected": "no_solution_found", "Maximum_WallTime_Exceeded": "time_limit",
    "Maximum_CpuTime_Exceeded": "time_limit", "User_Requested_Stop": "time_limit",   # the deadline callback
    "verification_failed": "no_solution_found", "phase_failed": "no_solution_found",  # this package's own
}


def ipopt_outcome(status: str) -> str:
    """The shared status of one IPOPT return status (see :data:`IPOPT_STATUS`)."""
    return IPOPT_STATUS.get(status, "solver_failure")


class _Deadline(ca.Callback):
    """IPOPT iteration callback that stops the solve (User_Requested_Stop) once ``deadline`` has passed, or at the
    first iteration after a Ctrl-C (:func:`tuner.interrupt.requested`: CasADi swallows a ``KeyboardInterrupt``
    raised inside the solve, so the solve is stopped here and :func:`multistart` raises it after the solve)."""

    def __init__(self, deadline: float, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self.deadline, self.sizes = deadline, {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
        self.construct("deadline", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.sizes.get(ca.nlpsol_out(i), 0), 1)

    def eval(self, arg):
        return [1 if interrupt.requested() or time.perf_counter() > self.deadline else 0]


def ipopt_options(base: dict, deadline: float, nx: int, ng: int, np_: int) -> tuple[dict, _Deadline]:
    """``base`` with IPOPT's own wall-time and CPU-time limits set to the time left before ``deadline``
    (perf_counter seconds) and an iteration callback that stops at the deadline, so that one solve
    overruns it by at most an iteration. Keep the returned callback alive as long as the solver."""
    left = max(deadline - time.perf_counter(), 1e-3)
    cb = _Deadline(deadline, nx, ng, np_)
    return {**base, "ipopt.max_wall_time": left, "ipopt.max_cpu_time": left, "iteration_callback": cb}, cb


def start_outcome(statuses: list[str]) -> str:
    """The outcome of one start that has not (yet) verified, from the IPOPT return status of its solves."""
    outs = [ipopt_outcome(st) for st in statuses]
    if "time_limit" in outs:
        return "time_limit"
    if outs and all(o == "solver_failure" for o in outs):
        return "solver_failure"
    return "no_solution_found"


def failed_status(outcomes: list[str], timed_out: bool) -> str:
    """Status of a multi-start that found no verified design: the time limit if it cut the run short,
    a solver failure if every start failed in the solver, else no_solution_found. Never a proof."""
    if timed_out or "time_limit" in outcomes:
        return "time_limit"
    if outcomes and all(o == "solver_failure" for o in outcomes):
        return "solver_failure"
    return "no_solution_found"


def reference_scaling(problem: TuningProblem, reference: np.ndarray) -> tuple[float, np.ndarray]:
    """ω_ref (the geometric mean pole magnitude of the reference gains) and the gain scales."""
    basis = closed_loop_basis(problem.nominal(), problem.model)
    omega = float(abs(basis.coefficients(reference[None, :])[0][-1]) ** (1.0 / basis.degree))
    kscale = np.maximum(np.abs(reference), 1e-6 * np.max(np.abs(reference)))
    return omega, kscale


def gain_only_entries(problem: TuningProblem, idx: int, lin, basis, K, c, omega: float, val: dict):
    """Constraints (each > 0) that depend on the gains alone: static sensitivity, disk margin, noise.

    ``c`` are the frequency-scaled closed-loop coefficients of plant ``idx`` (expressions in K);
    ``val`` gives the bound of each ("sens", "dmargin", "noise"), None where not imposed.
    """
    entries, names = [], []
    tag = "" if idx == 0 else f"@vertex{idx}"
    if val.get("dmargin") is not None:
        # disk margin ≥ 2β  ⟺  |P0 + N|² − β² |P0 − N|² > 0 at every frequency (zero exclusion
        # for the gain disk (1 + δ)/(1 − δ), |δ| ≤ β); imposed on the grid, verified densely after
        p0 = scale_frequency([float(x) for x in basis.p0], omega)
        beta = val["dmargin"]
        n = len(c) - 1
        for w in np.logspace(-3, 3, 240):          # frequency grid, in units of ω_ref
            cr, ci, pr, pi = 0.0, 0.0, 0.0, 0.0
            for k_, (ck, pk) in enumerate(zip(c, p0)):
                power = n - k_
                re_f, im_f = [(1, 0), (0, 1), (-1, 0), (0, -1)][power % 4]
                mag = w ** power
                cr, ci = cr + ck * re_f * mag, ci + ck * im_f * mag
                pr, pi = pr + pk * re_f * mag, pi + pk * im_f * mag
            dr, di = 2 * pr - cr, 2 * pi - ci        # P0 − N = 2 P0 − (P0 + N)
            size = (1 + w * w) ** n                  # |p(jw)|² grows like w^2n: keep every entry O(1)
            entries.append((cr * cr + ci * ci - beta * beta * (dr * dr + di * di)) / size)
            names.append(f"disk_margin{tag}")
    if val.get("noise") is not None and idx == 0 and problem.rig.sensor is not None:
        # RMS² of the angle command from quantisation (open-loop PD law, see tuner.analysis.robustness):
        # q²/12 Σ_j (kp_j² + 2 kp_j kd_j h0 + kd_j² H), h0, H from the filter's impulse response
        h0, H, q2 = problem.noise_terms
        rms2 = 0
        for j in range(lin.n_balls):
            rms2 = rms2 + K[2 * j] ** 2 + 2 * K[2 * j] * K[2 * j + 1] * h0 + K[2 * j + 1] ** 2 * H
        entries.append(val["noise"] ** 2 - q2 / 12 * rms2)
        names.append("noise")
    if val.get("sens") is not None:
        kp = K[0::2]
        ratio = lin.b / lin.a
        den = (1 - ca.dot(kp, ca.DM(ratio))) * (-1) ** lin.n_balls
        for j in range(lin.n_balls):
            for i in range(lin.n_balls):
                entries += [val["sens"] * den - ratio[j] * kp[i], val["sens"] * den + ratio[j] * kp[i]]
                names += [f"static_sensitivity{tag}"] * 2
    return entries, names


def clock(problem: TuningProblem, deadline: float | None) -> tuple[float, float]:
    """(the start of the time limit, the deadline) in time.perf_counter() seconds: ``deadline`` and the time limit
    before it (the tuning began then: its start points count against the limit), by default now and now + the
    problem's time limit."""
    if deadline is not None:
        return deadline - problem.time_limit_s, deadline
    t_begin = time.perf_counter()
    return t_begin, t_begin + problem.time_limit_s


def multistart(starts: Sequence[np.ndarray], run_start: Callable[[np.ndarray], dict], *, deadline: float,
               progress=None, stop: Callable[[list], bool] | None = None) -> tuple[list[dict], bool, bool]:
    """The one multi-start loop of the NLP backends: ``run_start(start)`` for each start, in order.

    ``progress(i, n)`` is called before start i and once more at the end; no start begins after
    ``deadline`` (time.perf_counter() seconds); ``stop(runs)``, asked after each run, ends the loop
    early (e.g. at the structural limit). Returns (the runs' records, cut short by the deadline,
    stopped by ``stop``).
    """
    runs: list[dict] = []
    cut_short = stopped = False
    for i, s in enumerate(starts):
        if progress is not None:
            progress(i, len(starts))
        if time.perf_counter() > deadline:
            cut_short = True
            break
        with interrupt.recorded():  # a Ctrl-C inside the solve is only recorded: _Deadline stops IPOPT at once, and
            runs.append(run_start(s))   # no KeyboardInterrupt reaches CasADi's callbacks (its WARNING lines)
        interrupt.check()           # raised here, not at the next report
        if stop is not None and stop(runs):
            stopped = True
            break
    if progress is not None:
        progress(len(starts), len(starts))
    return runs, cut_short, stopped


def best_of(candidates: list[TuningResult], n_runs: int, stats: dict, lim, stopped_at_limit: bool) -> TuningResult:
    """The best verified candidate, with the solver statistics, the limits and the multi-start agreement."""
    best = max(candidates, key=lambda r: r.verified_value)
    top = best.verified_value
    vals = np.array([c.verified_value for c in candidates])
    limits_ = {"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason}
    if lim.max_decay:
        limits_["fraction_of_limit"] = best.metrics["decay_rate_1_s"] / lim.max_decay
    return replace(best, solver_stats=stats, limits=limits_, multistart={
                       "starts": n_runs, "verified": len(candidates), "best": top,
                       "stopped_at_structural_limit": stopped_at_limit,
                       "reached_best_within_1e-6": int(np.sum(vals >= top - 1e-6 * abs(top))),
                       "reached_best_within_1e-3": int(np.sum(vals >= top - 1e-3 * abs(top))),
                       "values": sorted((float(v) for v in vals), reverse=True)})
