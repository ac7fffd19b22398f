"""CVXPY/Clarabel backend: D-region LMI synthesis for the ideal actuator (full state feedback).

With θ = θ_ref the four (2N) PD gains are full state feedback u = −K x, so with
X = P⁻¹ ≻ 0, Y = K X and M = A X − B Y the Chilali–Gahinet LMIs place every
closed-loop pole in

* the half-plane Re λ < −α:     M + Mᵀ + 2α X ≺ 0
* the sector ζ(λ) > ζ_min:      [[sin ϑ (M + Mᵀ), cos ϑ (M − Mᵀ)], [cos ϑ (Mᵀ − M), sin ϑ (M + Mᵀ)]] ≺ 0,
                                ϑ = acos ζ_min
* the disk |λ| < ω_max:          [[−ω_max X, M], [Mᵀ, −ω_max X]] ≺ 0

and K = Y X⁻¹, normalised by X ⪰ I. The gain box is not an LMI: a design outside
it counts as infeasible for the bisection (so without ω_max the box limits α).
(A norm bound ‖Y‖ ≤ κ would be an LMI, but the Lyapunov matrices of this nearly
uncontrollable plant are so ill-conditioned that it excludes every design.) One common (X, Y) over all the plants of the problem (the
uncertainty vertices for the robust objective) gives a quadratic-stability
certificate. α enters bilinearly (α X), so it is maximised by bisection on
feasibility problems. The synthesis is conservative (one X for all regions and
plants), exact for a single region and plant; its result certifies, and seeds
the NLP.
"""
from __future__ import annotations

import math
import time
import warnings

import numpy as np

from ..errors import TunerInputError
from ..stability import Gains
from .problem import TuningProblem, TuningResult, limits, verify

__all__ = ["solve_lmi", "lmi_feasible", "CLARABEL_STATUS"]

CLARABEL_STATUS = {"optimal": "optimal", "optimal_inaccurate": "optimal", "infeasible": "infeasible",
                   "infeasible_inaccurate": "infeasible", "unbounded": "solver_failure",
                   "user_limit": "time_limit", "solver_error": "solver_failure"}


def _scaled(lin):
    """State, time and input scaling so that the LMIs are O(1): returns Ã, B̃, ω0, D, β."""
    w0 = math.sqrt(float(np.max(lin.a)))
    n = lin.n_balls
    D = np.diag(np.tile([1.0, 1.0 / w0], n))
    beta = w0 ** 2 / float(np.max(np.abs(lin.b)))
    At = D @ lin.A @ np.linalg.inv(D) / w0
    Bt = D @ lin.B * beta / w0
    return At, Bt, w0, D, beta


def lmi_feasible(problem: TuningProblem, alpha: float, *, eps: float = 1e-6):
    """Solve the LMI feasibility problem for decay ``alpha`` [1/s]; return (status, K or None, info)."""
    import cvxpy as cp

    plants = problem.plants()
    At0, Bt0, w0, D, beta = _scaled(plants[0])
    n = At0.shape[0]
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((1, n))
    cons = [X >> np.eye(n)]
    theta = math.acos(min(problem.min_damping, 0.999999)) if problem.min_damping > 0 else None
    a_t = alpha / w0
    I = np.eye(n)
    for lin in plants:
        # the same scaling for every plant keeps one (X, Y) meaningful across vertices
        At = D @ lin.A @ np.linalg.inv(D) / w0
        Bt = D @ lin.B * beta / w0
        M = At @ X - Bt @ Y
        He = M + M.T
        cons.append(He + 2 * a_t * X << -eps * I)
        if theta is not None:
            s, c = math.sin(theta), math.cos(theta)
            cons.append(cp.bmat([[s * He, c * (M - M.T)], [c * (M.T - M), s * He]]) << -eps * np.eye(2 * n))
        if problem.max_natural_frequency:
            r = problem.max_natural_frequency / w0
            cons.append(cp.bmat([[-r * X, M], [M.T, -r * X]]) << -eps * np.eye(2 * n))
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        with warnings.catch_warnings():   # "inaccurate" is reported in the status; the result is verified anyway
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        return "solver_failure", None, {"error": str(exc)}
    status = CLARABEL_STATUS.get(prob.status, "solver_failure")
    info = {"cvxpy_status": prob.status, "solve_time_s": prob.solver_stats.solve_time,
            "iterations": prob.solver_stats.num_iters}
    if status != "optimal":
        return status, None, info
    Kt = Y.value @ np.linalg.inv(X.value)
    K = np.ravel((Kt * beta) @ D)           # back to SI: u = −K x
    info["lyapunov_X_eigs"] = np.linalg.eigvalsh(X.value).tolist()
    box = np.tile([problem.kp_bound, problem.kd_bound], plants[0].n_balls)
    if np.any(np.abs(K) > box):
        info["outside_box"] = True
        return "infeasible", None, info
    return "optimal", K, info


def solve_lmi(problem: TuningProblem, *, rel_tol: float = 1e-3) -> TuningResult:
    """Maximise α by bisection on :func:`lmi_feasible` (objectives decay and robust, ideal model)."""
    if problem.model != "ideal":
        raise TunerInputError("--method", "method", "cvxpy synthesises full state feedback and needs --model ideal "
                              "(use casadi or auto for the servo model)", problem.model)
    if problem.objective not in ("decay", "robust"):
        raise TunerInputError("--method", "method", "cvxpy supports the objectives decay and robust",
                              problem.objective)
    t0 = time.perf_counter()
    lim = limits(problem.nominal(), "ideal", problem.max_natural_frequency)
    lo = problem.min_decay
    st, K, info = lmi_feasible(problem, lo)
    calls = 1
    if st != "optimal":
        reason = (f"the LMIs are infeasible at α = {lo:g} 1/s (Clarabel: {info.get('cvxpy_status')}); with one region "
                  "and one plant this proves no gains exist, otherwise it refutes only a common Lyapunov matrix")
        return TuningResult(status=st, problem=problem, method="cvxpy", reason=reason,
                            solver_stats={"solver": "clarabel (cvxpy)", "calls": calls, **info},
                            certificate={"kind": "LMI infeasibility", "alpha_1_s": lo})
    best = (lo, K, info)
    hi = lim.max_decay or max(10.0 * math.sqrt(float(np.max(problem.nominal().a))), 2 * lo + 1)
    # grow the upper end until infeasible (no natural-frequency bound: the gain-norm bound limits α)
    while lim.max_decay is None and calls < 60:
        st, K, info = lmi_feasible(problem, hi)
        calls += 1
        if st != "optimal":
            break
        best, lo, hi = (hi, K, info), hi, 2 * hi
    while hi - lo > rel_tol * max(hi, 1.0) and calls < 80 and time.perf_counter() - t0 < problem.time_limit_s:
        mid = 0.5 * (lo + hi)
        st, K, info = lmi_feasible(problem, mid)
        calls += 1
        if st == "optimal":
            best, lo = (mid, K, info), mid
        else:
            hi = mid
    alpha, K, info = best
    res = TuningResult(status="optimal", problem=problem, gains=Gains.from_vector(K), objective_value=alpha,
                       method="cvxpy", solver_stats={"solver": "clarabel (cvxpy)", "calls": calls,
                                                     "wall_time_s": time.perf_counter() - t0, **info},
                       certificate={"kind": "common Lyapunov matrix X ≻ 0 for the D-region LMIs on every plant",
                                    "alpha_certified_1_s": alpha,
                                    "X_eigenvalues": info.get("lyapunov_X_eigs")},
                       limits={"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason})
    return verify(res)
