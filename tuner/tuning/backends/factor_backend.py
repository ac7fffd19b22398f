"""CasADi/IPOPT on the factored closed-loop polynomial: a smooth NLP at a nonsmooth optimum.

The decay-optimal design typically has coalescing poles (a double complex pair at the
corner of the damping sector and the decay line, or every pole on Re λ = −α). There the
Routh entries of the whole polynomial vanish to high order in the gains and any barrier
on them crawls (see :mod:`.casadi_backend`). Written in the coefficients of the real
factors of p instead, the same optimum is a regular point of a smooth problem.

Variables (frequencies in units of ω_ref, gains scaled by k_scale): the gains K, for every
plant the factors of its closed-loop polynomial p(σ) = Π_i (σ² + b_i σ + c_i) [·(σ + a)],
and the optimised scalar t. Constraints:

* **factorisation** (equalities): the coefficients of the product equal p0 + Qᵀ K of that
  plant, so the factors are those of the closed loop the gains make;
* **D-region, factor by factor**: p(σ − α) is Hurwitz iff every shifted factor is, and a
  quadratic is Hurwitz iff its two coefficients are positive — the Hurwitz conditions of
  each shifted, rotated and disk-mapped factor, in closed form:

  ===============  =======================================  ===========
  region           quadratic σ² + bσ + c                     linear σ + a
  ===============  =======================================  ===========
  Re λ < −α        b − 2α > 0,  α² − bα + c > 0              a − α > 0
  ζ(λ) ≥ ζ_min     b ≥ 0,  b² − 4ζ_min² c ≥ 0                a ≥ 0
  |λ| < R          R² ∓ bR + c > 0,  R² − c > 0              R ∓ a > 0
  ===============  =======================================  ===========

  (the sector row is the Hurwitz test of q(e^{jφ}σ)q(e^{−jφ}σ), φ = asin ζ_min, for a
  quadratic; ``tests/test_tuning.py`` checks every row against the Routh column of the
  transformed polynomial);
* the gain-only constraints of :mod:`.casadi_backend` (static sensitivity, disk margin on a
  frequency grid, quantisation noise) and the gain box.

Every IPOPT solve is bounded by the time left (``ipopt.max_wall_time``/``max_cpu_time`` and an
iteration callback, :func:`.casadi_backend.ipopt_options`) and its ``return_status`` is recorded
per start in ``solver_stats["runs"]``; a run without a verified start is ``time_limit``,
``solver_failure`` (IPOPT failed on every start) or ``no_solution_found``, never ``infeasible``.

IPOPT may start infeasible (every function is a polynomial, defined everywhere), so there
are no phases; starts are factorisations of the multi-start gains, and a start IPOPT loses
is stabilised first (max α with no other constraint) and tried again. Every answer is
verified by eigenvalues like every other result.

At a multiple pole the eigenvalues of the returned gains are only accurate to about ε^(1/m)
(ε: the factorisation residual), so they can miss a bound or fall short of t. Then t is
capped at 10⁻⁵ … 10⁻² (relative) below the NLP optimum and the start solved again, keeping
the best verified design; as a last resort every bound is moved inwards.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np

from ...model.closed_loop import Gains, closed_loop_basis
from ..polynomial import poly_mul, scale_frequency
from ..problem import TuningProblem, TuningResult, best_point, limits, verify
from .casadi_common import (
    IPOPT_STATUS,
    best_of,
    clock,
    failed_status,
    gain_only_entries,
    ipopt_options,
    multistart,
    reference_scaling,
    start_outcome,
)

__all__ = ["solve_factor", "factor_conditions", "factorise"]

_MARGINS = (1e-6, 1e-4, 1e-3, 1e-2)   # relative margins on every bound: the first always, the rest last
_BACKOFF = (1e-5, 1e-4, 1e-3, 1e-2)   # relative caps on t below a degenerate optimum (see solve_factor)
_STABLE = 0.05       # decay rate (units of ω_ref) the stabilising retry of a lost start aims for
_AT_LIMIT = 1e-4     # a verified decay rate this close (relative) to the structural bound ends the multi-start
_IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 300,
          "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10, "ipopt.acceptable_tol": 1e-8,
          "ipopt.acceptable_constr_viol_tol": 1e-9, "error_on_fail": False, "show_eval_warnings": False}


_POLISH = 3          # restarts of a converged start from its own gains (see solve_factor)


def factor_conditions(factor, alpha=None, zeta=None, radius=None) -> dict:
    """Hurwitz conditions (each ≥ 0) of one real factor [1, b, c] or [1, a] for each region asked.

    Returns {"decay": [...], "damping": [...], "natural_frequency": [...]}; entries may be
    CasADi expressions.
    """
    out = {}
    if len(factor) == 3:
        b, c = factor[1], factor[2]
        if alpha is not None:
            out["decay"] = [b - 2 * alpha, alpha * alpha - b * alpha + c]
        if zeta is not None:
            out["damping"] = [b, b * b - 4 * zeta * zeta * c]
        if radius is not None:
            out["natural_frequency"] = [radius * radius - b * radius + c, radius * radius - c,
                                        radius * radius + b * radius + c]
    else:
        a = factor[1]
        if alpha is not None:
            out["decay"] = [a - alpha]
        if zeta is not None:
            out["damping"] = [a]
        if radius is not None:
            out["natural_frequency"] = [radius - a, radius + a]
    return out


def factorise(coefficients: np.ndarray) -> list[list[float]]:
    """Real factors [1, b, c] (and one [1, a] for odd degree) of a monic polynomial, for a start point.

    Complex pairs give their quadratic; real roots are paired in order of their real part.
    """
    return _factors_of_roots(np.roots(coefficients))


def _factors_of_roots(roots: np.ndarray) -> list[list[float]]:
    pairs = sorted((z for z in roots if z.imag > 1e-9 * max(1.0, abs(z))), key=lambda z: z.real)
    reals = sorted(float(z.real) for z in roots if abs(z.imag) <= 1e-9 * max(1.0, abs(z)))
    out = [[1.0, -2 * z.real, abs(z) ** 2] for z in pairs]
    while len(reals) >= 2:
        r1, r2 = reals.pop(), reals.pop()
        out.append([1.0, -(r1 + r2), r1 * r2])
    if reals:
        out.append([1.0, -reals.pop()])
    return out


class _FactorNLP:
    """One NLP for a problem and a choice of the optimised scalar ``t`` (decay, damping or margin)."""

    KEYS = ("alpha", "zeta", "radius", "sens", "dmargin", "noise")

    def __init__(self, problem: TuningProblem, omega: float, kscale: np.ndarray, imposed: set, deadline: float,
                 log: list | None = None):
        """``imposed``: the spec keys (of :attr:`KEYS`) with a bound; their values are NLP parameters.
        Every solve ends by ``deadline`` (perf_counter s) and appends its IPOPT return status to ``log``."""
        self.log = [] if log is None else log
        self.problem, self.omega, self.kscale = problem, omega, kscale
        self.plants = problem.plants()
        n_k = kscale.size
        Ks, t = ca.SX.sym("K", n_k), ca.SX.sym("t")
        par = ca.SX.sym("spec", len(self.KEYS))
        K = Ks * ca.DM(kscale)
        spec = {k: (par[i] if k in imposed else None) for i, k in enumerate(self.KEYS)}
        alpha = t if problem.objective in ("decay", "robust") else spec["alpha"]
        zeta = t if problem.objective == "damping" else spec["zeta"]
        val = {"sens": spec["sens"], "dmargin": t if problem.objective == "margin" else spec["dmargin"],
               "noise": spec["noise"]}
        xs, eqs, ineqs, names = [Ks], [], [], []
        self.bases = []
        # the sampled loop: factors of its w-polynomial (normalised by its gain-dependent leading
        # coefficient) with the exact z-plane regions of tuner.discrete.factor_conditions
        self.discrete = problem.model == "discrete"
        if self.discrete:
            from ...analysis import discrete as dsc
            self.sample_time_s = problem.rig.need_controller().sample_time_s
            h = omega * self.sample_time_s / 2
        for idx, lin in enumerate(self.plants):
            basis = closed_loop_basis(lin, problem.model)
            n = basis.degree
            m, odd = divmod(n, 2)
            fv = ca.SX.sym(f"f{idx}", 2 * m + odd)
            xs.append(fv)
            self.bases.append(basis)
            factors = [[1.0, fv[2 * i], fv[2 * i + 1]] for i in range(m)] + ([[1.0, fv[2 * m]]] if odd else [])
            prod = [1.0]
            for f in factors:
                prod = poly_mul(prod, f)
            c = [float(basis.p0[k]) + ca.dot(K, ca.DM(basis.Q[:, k])) for k in range(n + 1)]
            c = scale_frequency(c, omega)
            c_raw = c
            tag = "" if idx == 0 else f"@vertex{idx}"
            if self.discrete:
                c = [ck / c_raw[0] for ck in c_raw]
                ineqs.append(c_raw[0])
                names.append(f"w_lead{tag}")
            eqs += [prod[k] - c[k] for k in range(1, n + 1)]
            for f in factors:
                conds = dsc.factor_conditions(f, h=h, alpha=alpha, zeta=zeta, radius=spec.get("radius"), ops=ca) \
                    if self.discrete else factor_conditions(f, alpha=alpha, zeta=zeta, radius=spec.get("radius"))
                for region, entries in conds.items():
                    ineqs += entries
                    names += [f"{region}{tag}"] * len(entries)
            e, nm = gain_only_entries(problem, idx, lin, basis, K, c_raw, omega, val)
            ineqs += e
            names += nm
        self.names = names
        self.n_eq = len(eqs)
        x = ca.vertcat(*xs, t)
        g = ca.vertcat(*eqs, *ineqs)
        self.x_size = x.numel()
        self.g_fun = ca.Function("g", [x, par], [g])
        opts, self._deadline_cb = ipopt_options(_IPOPT, deadline, x.numel(), g.numel(), par.numel())
        self.solver = ca.nlpsol("factor", "ipopt", {"x": x, "p": par, "f": -t, "g": g}, opts)
        self.lbg = np.concatenate([np.zeros(len(eqs)), np.zeros(len(ineqs))])
        self.ubg = np.concatenate([np.zeros(len(eqs)), np.full(len(ineqs), np.inf)])

    def start(self, K: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Start vector without t, and the worst scaled decay rate and damping of the start gains."""
        parts = [K / self.kscale]
        alpha, zeta = np.inf, np.inf
        for basis in self.bases:
            roots = np.roots(scale_frequency(list(basis.coefficients(K[None, :])[0]), self.omega))
            parts.append([v for f in _factors_of_roots(roots) for v in f[1:]])
            if self.discrete:
                from ...analysis.discrete import scaled_root_measures
                a_, z_ = scaled_root_measures(roots, self.omega, self.sample_time_s)
                alpha, zeta = min(alpha, a_), min(zeta, z_)
                continue
            alpha = min(alpha, float(-np.max(roots.real)))
            zeta = min(zeta, float(np.min(-roots.real / np.abs(roots))))
        return np.concatenate(parts), alpha, zeta

    def solve(self, x0, spec: np.ndarray, lbx, ubx):
        sol = self.solver(x0=x0, p=spec, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        self.log.append(st.get("return_status", "unknown"))
        return np.array(sol["x"]).ravel(), st.get("return_status", "unknown"), int(st.get("iter_count", 0))

    def certificate(self, x, spec: np.ndarray) -> dict:
        g = np.array(self.g_fun(x, spec)).ravel()
        out = {"factorisation_residual": float(np.max(np.abs(g[:self.n_eq]))) if self.n_eq else 0.0}
        for name, v in zip(self.names, g[self.n_eq:]):
            out[name] = min(out.get(name, np.inf), float(v))
        return out


def solve_factor(problem: TuningProblem, starts: list[np.ndarray], progress=None,
                 deadline: float | None = None) -> TuningResult:
    """Multi-start IPOPT on the factored formulation; the best verified local optimum is returned.

    ``deadline`` (time.perf_counter() seconds; default: now + the problem's time limit) ends the
    multi-start and, through IPOPT's wall-time limit and an iteration callback, every solve.
    """
    t_begin, deadline = clock(problem, deadline)
    log: list[str] = []          # IPOPT return status of every solve of the current start
    p = problem
    nominal = p.nominal()
    omega, kscale = reference_scaling(p, starts[0])
    lim = limits(nominal, p.model, p.max_natural_frequency)
    bounds = {"alpha": (alpha := max(p.min_decay, 1e-9 * omega) / omega), "zeta": p.min_damping or None,
              "radius": p.max_natural_frequency / omega if p.max_natural_frequency else None,
              "sens": p.max_static_sensitivity, "dmargin": p.min_disk_margin / 2 * 1.01 if p.min_disk_margin else None,
              "noise": p.max_noise_rad}
    tighten = {"alpha": 1, "zeta": 1, "dmargin": 1, "radius": -1, "sens": -1, "noise": -1}

    def spec(margin: float) -> np.ndarray:
        """Every bound moved inwards by the relative ``margin`` (so that the verified result meets it)."""
        out = [(b * (1 + tighten[k] * margin) if (b := bounds[k]) is not None else 0.0) for k in _FactorNLP.KEYS]
        out[1] = min(out[1], 0.999999)
        return np.array(out)

    nlp = _FactorNLP(p, omega, kscale, {k for k, v in bounds.items() if v is not None}, deadline, log)
    kb = np.tile([p.kp_bound, p.kd_bound], nominal.n_balls) / kscale
    if p.objective in ("decay", "robust"):
        # no upper bound at the structural limit: where it holds it follows from the factorisation, and a
        # bound on t as well would make the active constraints there linearly dependent
        t_lo, t_hi = bounds["alpha"], np.inf
    elif p.objective == "damping":
        t_lo, t_hi = 0.0, 0.999999
    else:                                     # margin: β = disk margin / 2
        t_lo, t_hi = 0.0, 0.999
    lbx = np.full(nlp.x_size, -np.inf)
    ubx = np.full(nlp.x_size, np.inf)
    lbx[:kb.size], ubx[:kb.size] = -kb, kb
    lbx[-1], ubx[-1] = t_lo, t_hi

    pre = None
    if p.objective == "margin":
        pre = _FactorNLP(replace(p, objective="decay"), omega, kscale,
                         {k for k, v in bounds.items() if v is not None} - {"dmargin"}, deadline, log)
        pre_lbx, pre_ubx = lbx.copy(), ubx.copy()
        pre_lbx[-1], pre_ubx[-1] = bounds["alpha"], np.inf

    def value(res: TuningResult) -> float:
        m = res.metrics
        if p.objective == "damping":
            return m["min_damping"]
        if p.objective == "margin":
            return res.verified_value
        return m["worst_vertex"]["decay_rate_1_s"] if p.robust else m["decay_rate_1_s"]

    stab = None          # the stabilising NLP, built when a start first needs it
    stab_lbx, stab_ubx = lbx.copy(), ubx.copy()
    stab_lbx[-1], stab_ubx[-1] = -np.inf, max(2 * alpha, _STABLE)

    def objective(t: float) -> float:
        return {"damping": t, "margin": 2 * t}.get(p.objective, t * omega)

    def check(x) -> TuningResult | None:
        """The verified result at x (its objective value from the eigenvalues), or None."""
        r = verify(TuningResult(status="optimal", problem=p, gains=Gains.from_vector(x[:kb.size] * kscale),
                                objective_value=objective(float(x[-1])), method="casadi"))
        if not r.ok:
            return None
        return replace(r, objective_value=value(r))

    def attempt(x0, alpha0, zeta0):
        """One start: (result or None, last IPOPT status, iterations, x, (bound margin, cap on t) used)."""
        iters = 0
        if pre is not None:
            # the disk-margin grid makes a poor start crawl: first the decay design of the same spec, then
            # the margin from there, starting at half the disk margin it has
            from ...analysis.robustness import margins
            xp, st_pre, iters = pre.solve(np.concatenate([x0, [max(alpha0, pre_lbx[-1])]]), spec(_MARGINS[0]),
                                          pre_lbx, pre_ubx)
            if IPOPT_STATUS.get(st_pre) != "optimal":
                return None, st_pre, iters, None, None
            x0 = xp[:-1]
            t0 = 0.5 * (margins(nominal, Gains.from_vector(xp[:kb.size] * kscale), p.model)["disk_margin"] or 0.0)
        else:
            t0 = {"decay": alpha0, "robust": alpha0, "damping": zeta0}[p.objective]
        x0 = np.concatenate([x0, [min(max(t0, t_lo), t_hi if math.isfinite(t_hi) else t0)]])
        x, status, it = nlp.solve(x0, spec(_MARGINS[0]), lbx, ubx)
        iters += it
        if IPOPT_STATUS.get(status) != "optimal":
            return None, status, iters, x, None
        res = check(x)
        t_star = float(x[-1])
        if res is not None and (p.objective == "margin"       # (its dense check is below the grid's value)
                                or res.objective_value >= objective(t_star) * (1 - 1e-6)):
            return res, status, iters, x, (_MARGINS[0], 0.0)
        # A multiple pole at the optimum is ill-conditioned (a coefficient error ε moves it by ε^(1/m)),
        # so its eigenvalues miss a bound or fall short of t. Cap t just below the optimum: the optimal
        # face then has an interior, where the interior-point solver lands, away from the coalescence.
        found = [(res, x, (_MARGINS[0], 0.0))] if res is not None else []
        for backoff in _BACKOFF:
            cap = t_star * (1 - backoff)
            if cap <= t_lo:
                break
            ub = ubx.copy()
            ub[-1] = cap
            x2, st2, it2 = nlp.solve(x, spec(_MARGINS[0]), lbx, ub)
            iters += it2
            r2 = check(x2) if IPOPT_STATUS.get(st2) == "optimal" else None
            if r2 is not None:
                found.append((r2, x2, (_MARGINS[0], backoff)))
                if p.objective == "margin" or r2.objective_value >= objective(cap) * (1 - 1e-6):
                    break
        if not found:
            # last resort: every bound moved further in, from the best point so far
            for margin in _MARGINS[1:]:
                x, status, it = nlp.solve(x, spec(margin), lbx, ubx)
                iters += it
                if IPOPT_STATUS.get(status) != "optimal":
                    break
                res = check(x)
                if res is not None:
                    found.append((res, x, (margin, 0.0)))
                    break
        if not found:
            return None, "verification_failed", iters, x, None
        res, x, used = max(found, key=lambda f: f[0].objective_value)
        return res, "Solve_Succeeded", iters, x, used

    candidates, reached = [], []
    hit_limit = [False]

    def run_start(s):
        """IPOPT from one start (stabilised first if it got lost, then polished): the run's record."""
        nonlocal stab
        log.clear()
        x0, alpha0, zeta0 = nlp.start(s)
        res, status, iters, x, used = attempt(x0, alpha0, zeta0)
        run = {"status": status, "iterations": iters, "stabilised": False}
        if res is None and status != "verification_failed" and time.perf_counter() <= deadline:
            # IPOPT got lost from this start (typically an unstable one, far from the spec): first
            # stabilise it (max α with no other constraint, from t = its own α, which is feasible), retry
            if stab is None:
                stab = _FactorNLP(replace(p, objective="robust" if p.robust else "decay", min_damping=0.0,
                                          max_natural_frequency=None, max_static_sensitivity=None,
                                          min_disk_margin=None, max_noise_rad=None), omega, kscale, set(),
                                 deadline, log)
            xs, st_s, it_s = stab.solve(np.concatenate([x0, [alpha0]]), spec(_MARGINS[0]), stab_lbx, stab_ubx)
            run["iterations"] += it_s
            if IPOPT_STATUS.get(st_s) == "optimal":
                x0, alpha0, zeta0 = nlp.start(xs[:kb.size] * kscale)
                res, status, iters, x, used = attempt(x0, alpha0, zeta0)
                run.update(status=status, stabilised=True)
                run["iterations"] += iters
        run["ipopt_return_status"] = list(log) + (["verification_failed"] if status == "verification_failed" else [])
        run["outcome"] = "optimal" if res is not None else start_outcome(run["ipopt_return_status"])
        if res is None:
            if x is not None:
                reached.append(x[:kb.size] * kscale)
            return run
        # an interior-point run can stop at a degenerate KKT point of the factored NLP (e.g. a double real
        # pole on the decay line) that is not a local optimum in the gains: restart from its gains with
        # a fresh factorisation and barrier until the restart no longer improves (at most _POLISH times)
        for _ in range(_POLISH):
            if time.perf_counter() > deadline:
                break
            res2, _st, it2, x2, used2 = attempt(*nlp.start(res.gains.vector))
            run["iterations"] += it2
            if res2 is None or res2.objective_value <= res.objective_value * (1 + 1e-6):
                break
            run["polished"] = run.get("polished", 0) + 1
            res, x, used = res2, x2, used2
        bound_margin, cap = used
        res = replace(res, certificate={"x": x, "spec": spec(bound_margin), "bound_margin": bound_margin, "cap": cap})
        candidates.append(res)
        # the structural bound is reached: a proof of global optimality
        hit_limit[0] = bool(lim.max_decay and p.objective in ("decay", "robust")
                            and res.objective_value >= lim.max_decay * (1 - _AT_LIMIT))
        return run

    runs, cut_short, stopped_at_limit = multistart(starts, run_start, deadline=deadline, progress=progress,
                                                   stop=lambda runs: hit_limit[0])
    wall = time.perf_counter() - t_begin
    stats: dict[str, Any] = {"solver": "ipopt (casadi), factored closed-loop polynomial", "formulation": "factor",
             "starts": len(runs), "starts_planned": len(starts), "wall_time_s": wall, "time_limit_s": p.time_limit_s,
             "time_limit_reached": cut_short or any(r["outcome"] == "time_limit" for r in runs),
             "omega_ref_rad_s": omega, "iterations": [r["iterations"] for r in runs],
             "statuses": sorted({r["status"] for r in runs}), "stopped_at_limit": stopped_at_limit,
             "stabilised_retries": sum(r["stabilised"] for r in runs),
             "runs": [{"start": k, "outcome": r["outcome"], "ipopt_return_status": r["ipopt_return_status"]}
                      for k, r in enumerate(runs)]}
    lim_json = {"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason}
    if not candidates:
        status = failed_status([r["outcome"] for r in runs], cut_short)
        return TuningResult(status=status, problem=p, method="casadi",
                            reason=f"no start of the factored NLP reached a verified point "
                                   f"meeting the specification ({len(runs)} of {len(starts)} starts run in "
                                   f"{wall:.3g} s of the {p.time_limit_s:g} s limit; IPOPT statuses "
                                   f"{', '.join(stats['statuses']) or 'none'})", solver_stats=stats,
                            limits=lim_json, best_point=best_point(p, reached))
    best = best_of(candidates, len(runs), stats, lim, stopped_at_limit)
    best = replace(best, certificate={"kind": "real factors of the closed-loop polynomial of every plant, with the "
                                "Hurwitz conditions of each shifted/rotated/disk-mapped factor (minimum per "
                                "region; ≥ 0 holds, ≈ 0 is an active region) and the factorisation residual",
                        "factor_conditions": nlp.certificate(best.certificate["x"], best.certificate["spec"]),
                        "relative_margin_on_bounds": best.certificate["bound_margin"],
                        "relative_cap_below_the_nlp_optimum": best.certificate["cap"]})
    return best
