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
uncontrollable plant are so ill-conditioned that it excludes every design.) One common (X, Y) over all the
plants of the problem (the
uncertainty vertices for the robust objective) gives a quadratic-stability
certificate. α enters bilinearly (α X), so it is maximised by bisection on
feasibility problems. The result certifies, and seeds the NLP.

An infeasible LMI is never reported as ``infeasible`` (a proof). For one plant the LMIs are exact
in exact arithmetic (the intersection of LMI regions is an LMI region, a matrix has its poles in
one iff some X ≻ 0 satisfies its LMI, Chilali & Gahinet 1996, Thm 2.2, and Y = K X is exact for
state feedback), and on the ideal model of a controllable rig they are always feasible (the gains
place every pole). But a design crowded into a thin region (poles near a multiple pole, whose
eigenvectors are ill-conditioned) needs a very ill-conditioned X. For ζ ≥ 0.5, ω_max = 150 rad/s,
α ≥ 149 1/s on sun2018 (met by the gains that place four poles near −149.5 1/s), the X = V Vᵀ of
distinct poles at −149.2 … −149.8 1/s has cond(X) ≈ 4e18, and Clarabel answers "infeasible_inaccurate"
(``solver_failure``); with ζ_min = 0 it even answers a clean "infeasible". Its dual certificate,
checked here (Z_i ⪰ 0 and Σ⟨Z_i, F_i(X, Y)⟩ = c0 + ⟨g, (X, Y)⟩ with c0 < 0), only excludes the
(X, Y) with ‖X‖_F + ‖Y‖_F < −c0/‖g‖ (≈ 3e7 there, X ⪰ I): it is reported as that bound, with
``no_solution_found``. For several plants (robust) a common X is only sufficient anyway.
"""
from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from ...analysis.region import KpPolyhedron
from ...errors import TunerInputError
from ...model.closed_loop import Gains
from ..problem import TuningProblem, TuningResult, limits, verify

__all__ = ["solve_lmi", "lmi_feasible", "chebyshev_centre", "CLARABEL_STATUS"]

# CVXPY status of a Clarabel solve -> the shared status (never "infeasible": see the module docstring). An
# inaccurate infeasibility is a solver failure; an inaccurate solution is kept, since every design is verified
# by eigenvalues anyway.
CLARABEL_STATUS = {"optimal": "optimal", "optimal_inaccurate": "optimal", "infeasible": "no_solution_found",
                   "infeasible_inaccurate": "solver_failure", "unbounded": "solver_failure",
                   "unbounded_inaccurate": "solver_failure", "user_limit": "time_limit",
                   "solver_error": "solver_failure"}


def _scaled(lin):
    """State, time and input scaling so that the LMIs are O(1): returns Ã, B̃, ω0, D, β."""
    w0 = math.sqrt(float(np.max(lin.a)))
    n = lin.n_balls
    D = np.diag(np.tile([1.0, 1.0 / w0], n))
    beta = w0 ** 2 / float(np.max(np.abs(lin.b)))
    At = D @ lin.A @ np.linalg.inv(D) / w0
    Bt = D @ lin.B * beta / w0
    return At, Bt, w0, D, beta


def _check_certificate(cons, X, Y) -> dict:
    """What the duals of an infeasible solve prove. With Z_i the duals projected onto the PSD cone and
    Σ⟨Z_i, F_i(X, Y)⟩ = c0 + ⟨g, v⟩ (F_i ⪰ 0 the constraints, v the entries X_ii, X_ij (i < j), Y_k), every
    feasible point has c0 + ⟨g, v⟩ ≥ 0; with c0 < 0 none has ‖X‖_F + ‖Y‖_F < −c0/‖g‖ (scaled units).
    An exact certificate (g = 0) would be a proof; in floating point it is that bound."""
    duals = [c.dual_value for c in cons]
    if any(d is None for d in duals):
        return {"certificate": False, "why": "no dual certificate returned"}
    Zs = [np.atleast_2d(np.asarray(d, dtype=float)) for d in duals]
    zmax = max(float(np.max(np.abs(Z))) for Z in Zs)
    min_eig = min(float(np.min(np.linalg.eigvalsh(0.5 * (Z + Z.T)))) for Z in Zs)

    def psd(Z):
        w, U = np.linalg.eigh(0.5 * (Z + Z.T))
        return (U * np.maximum(w, 0.0)) @ U.T

    Zs = [psd(Z) for Z in Zs]

    def f(Xv, Yv):
        X.value, Y.value = Xv, Yv
        return sum(float(np.sum(Z * np.asarray(c.args[0].value))) for Z, c in zip(Zs, cons))

    n = X.shape[0]
    X0, Y0 = np.zeros((n, n)), np.zeros((1, n))
    c0 = f(X0, Y0)
    coef = []
    for i in range(n):
        for j in range(i, n):
            E = np.zeros((n, n))
            E[i, j] = E[j, i] = 1.0
            coef.append(f(E, Y0) - c0)
        E = np.zeros((1, n))
        E[0, i] = 1.0
        coef.append(f(X0, E) - c0)
    X.value, Y.value = None, None
    gnorm = float(np.linalg.norm(coef))
    bound = (-c0 / gnorm if gnorm > 0 else None) if c0 < 0 else 0.0      # None: no bound (exact certificate)
    return {"certificate": bool(c0 < 0), "constant": c0, "linear_coefficient_norm": gnorm,
            "min_dual_eigenvalue_rel_before_projection": min_eig / max(zmax, 1e-300),
            "excludes_norm_X_plus_Y_below": bound, "is_proof": bool(c0 < 0 and gnorm == 0.0)}


def lmi_feasible(problem: TuningProblem, alpha: float, *, eps: float = 1e-6, time_limit_s: float | None = None):
    """Solve the LMI feasibility problem for decay ``alpha`` [1/s]; return (status, K or None, info).

    status is "optimal" (K from the LMI solution, not yet verified), "no_solution_found" (Clarabel:
    infeasible, with what its checked certificate excludes in ``info["certificate_check"]``; or a design
    outside the gain box), "solver_failure" (inaccurate or failed solve) or "time_limit".
    ``info["cvxpy_status"]`` is Clarabel's own status.
    """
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
            prob.solve(solver=cp.CLARABEL, **({} if time_limit_s is None else {"time_limit": max(time_limit_s, 1e-3)}))
    except cp.error.SolverError as exc:
        return "solver_failure", None, {"cvxpy_status": "solver_error", "error": str(exc)}
    status = CLARABEL_STATUS.get(prob.status, "solver_failure")
    info: dict[str, Any] = {"cvxpy_status": prob.status, "solve_time_s": prob.solver_stats.solve_time,
            "iterations": prob.solver_stats.num_iters, "exact": len(plants) == 1}
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        info["certificate_check"] = _check_certificate(cons, X, Y)
    if status != "optimal":
        return status, None, info
    Xv, Yv = np.asarray(X.value), np.asarray(Y.value)          # solved: both set
    Kt = Yv @ np.linalg.inv(Xv)
    K = np.ravel((Kt * beta) @ D)           # back to SI: u = −K x
    info["lyapunov_X_eigs"] = np.linalg.eigvalsh(Xv).tolist()
    box = np.tile([problem.kp_bound, problem.kd_bound], plants[0].n_balls)
    if np.any(np.abs(K) > box):
        info["outside_box"] = True            # another X might give gains inside the box: not a proof
        return "no_solution_found", None, info
    return "optimal", K, info


def solve_lmi(problem: TuningProblem, *, rel_tol: float = 1e-3, deadline: float | None = None) -> TuningResult:
    """Maximise α by bisection on :func:`lmi_feasible` (objectives decay and robust, ideal model).

    ``deadline`` (time.perf_counter() s; default now + the problem's time limit) ends the bisection and
    bounds each Clarabel solve. Every Clarabel status is recorded in ``solver_stats["solver_statuses"]``.
    """
    if problem.model != "ideal":
        raise TunerInputError("--method", "method", "cvxpy synthesises full state feedback and needs --model ideal "
                              "(use casadi or auto for the servo model)", problem.model)
    if problem.objective not in ("decay", "robust"):
        raise TunerInputError("--method", "method", "cvxpy supports the objectives decay and robust",
                              problem.objective)
    t0 = time.perf_counter()
    deadline = t0 + problem.time_limit_s if deadline is None else deadline
    lim = limits(problem.nominal(), "ideal", problem.max_natural_frequency)
    log = []

    def feasible(p, alpha):
        st_, K_, info_ = lmi_feasible(p, alpha, time_limit_s=deadline - time.perf_counter())
        log.append({"alpha_1_s": alpha, "cvxpy_status": info_.get("cvxpy_status"), "status": st_})
        return st_, K_, info_

    lo = problem.min_decay
    st, K, info = feasible(problem, lo)
    if st != "optimal":
        clar = info.get("cvxpy_status")
        chk = info.get("certificate_check") or {}
        bound = (f"; its dual certificate, checked, only excludes Lyapunov matrices with ‖X‖_F + ‖Y‖_F < "
                 f"{chk['excludes_norm_X_plus_Y_below']:.3g} (scaled units, X ⪰ I), while designs with poles near "
                 f"a multiple pole need a far more ill-conditioned X"
                 if chk.get("certificate") and chk.get("excludes_norm_X_plus_Y_below") else "")
        why = {"no_solution_found": f"the LMIs gave no design at α = {lo:g} 1/s (Clarabel: {clar})"
                                    + ("; its design is outside the gain box, another Lyapunov matrix may not be"
                                       if info.get("outside_box") else
                                       "; a common Lyapunov matrix for several plants is only sufficient"
                                       if not info.get("exact") else "") + bound,
               "solver_failure": f"Clarabel returned {clar} at α = {lo:g} 1/s; an inaccurate or failed conic solve "
                                 f"proves nothing" + bound,
               "time_limit": f"the time limit ran out in the LMI solve at α = {lo:g} 1/s (Clarabel: {clar})"}[st]
        cert = {"kind": "LMI infeasibility (not a proof)", "alpha_1_s": lo, "is_proof": False,
                **({"check": chk} if chk else {})}
        return TuningResult(status=st, problem=problem, method="cvxpy", reason=why,
                            solver_stats={"solver": "clarabel (cvxpy)", "calls": len(log), "solver_statuses": log,
                                          "wall_time_s": time.perf_counter() - t0, **info},
                            certificate=cert, limits={"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason})
    best = (lo, K, info)
    hi = lim.max_decay or max(10.0 * math.sqrt(float(np.max(problem.nominal().a))), 2 * lo + 1)
    # grow the upper end until infeasible (no natural-frequency bound: the gain-norm bound limits α)
    while lim.max_decay is None and len(log) < 60 and time.perf_counter() < deadline:
        st, K, info = feasible(problem, hi)
        if st != "optimal":
            break
        best, lo, hi = (hi, K, info), hi, 2 * hi
    while hi - lo > rel_tol * max(hi, 1.0) and len(log) < 80 and time.perf_counter() < deadline:
        mid = 0.5 * (lo + hi)
        st, K, info = feasible(problem, mid)
        if st == "optimal":
            best, lo = (mid, K, info), mid
        else:
            hi = mid
    alpha, K, info = best
    res = TuningResult(status="optimal", problem=problem, gains=Gains.from_vector(K), objective_value=alpha,
                       method="cvxpy", solver_stats={"solver": "clarabel (cvxpy)", "calls": len(log),
                                                     "solver_statuses": log,
                                                     "time_limit_reached": time.perf_counter() >= deadline,
                                                     "wall_time_s": time.perf_counter() - t0, **info},
                       certificate={"kind": "common Lyapunov matrix X ≻ 0 for the D-region LMIs on every plant",
                                    "alpha_certified_1_s": alpha,
                                    "X_eigenvalues": info.get("lyapunov_X_eigs")},
                       limits={"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason})
    return verify(res)


def chebyshev_centre(poly: KpPolyhedron) -> tuple[np.ndarray, float, dict]:
    """Centre and radius [rad/m] of the largest disc inside the kp polyhedron (LP, CVXPY + Clarabel).

    The radius is measured in kp units; rows are normalised so that each
    constraint's slack is a Euclidean distance.
    """
    import cvxpy as cp

    if poly.empty_reason is not None:
        return np.full(2, np.nan), 0.0, {"status": "infeasible", "reason": poly.empty_reason}
    # Scale for the solver: unit-norm rows (slack = distance) and kp in units of the vertex spread.
    norms = np.linalg.norm(poly.G, axis=1)
    Gn, hn = poly.G / norms[:, None], poly.h / norms
    scale = float(np.max(np.abs(poly.vertices)))
    x = cp.Variable(2)
    r = cp.Variable()
    prob = cp.Problem(cp.Maximize(r), [Gn @ x + r <= hn / scale, r >= 0])
    prob.solve(solver=cp.CLARABEL)
    info = {"status": prob.status, "solver": "CLARABEL", "solve_time_s": prob.solver_stats.solve_time}
    if prob.status != "optimal":
        return np.full(2, np.nan), 0.0, info
    return scale * np.asarray(x.value, float), scale * float(np.asarray(r.value)), info
