"""CasADi/IPOPT backend on the Routh entries of the whole closed-loop polynomial (``--formulation routh``).

The default formulation is the factored one (:mod:`.factor_backend`), which is one to two orders of
magnitude faster at the coalescing-pole optima these problems have; this one is its fallback when no
factored start verifies, because its phases say which constraint could not be met and how close the
starts came (the reason of an infeasible result), and an independent cross-check in the tests.

In scaled variables (gains K = K̃ ⊙ k_scale, frequencies in units of ω_ref, so
that the coefficients of p(σ) = p(ω_ref σ)/ω_ref^n are O(1)) the problem is::

    maximise   t
    subject to Routh(p(σ − α̃))             > 0  (α̃ = t for decay/robust, α_min/ω_ref for damping)
               Routh(p(e^{jφ}σ) p(e^{−jφ}σ)) > 0  (φ = asin ζ_min, or φ = t for damping)
               Routh(disk map of p, ω_max/ω_ref) > 0                 (if ω_max is given)
               S_max (−1)^N (1 − Σ kp_l b_l/a_l) ± (b_j/a_j) kp_i > 0   (if S_max is given)
               box on K
    on the nominal plant, or on every vertex of the uncertainty box (robust).

Routh entries are rational in the gains and blow up where a pivot crosses zero,
so an infeasible-start method that leaves the feasible set is lost. The solve
therefore follows a strictly feasible path:

1. **phases**: from a start that meets no spec yet, barrier solves first push
   the decay rate up until the loop is stable, then the damping up to ζ_min,
   then the natural frequency down to ω_max and the static sensitivity down to
   S_max, each keeping what the earlier phases reached (the Routh entries enter
   as −μ Σ log r_k; a trial step that leaves the region evaluates to NaN and
   IPOPT cuts it back);
2. **objective**: a barrier continuation μ = 10⁻¹ … 10⁻⁸ on the objective;
3. **polish**: IPOPT with the Routh entries as explicit constraints r_k ≥ 0,
   started at the barrier optimum; kept when it verifies and improves.

No eigenvalue appears in any NLP; eigenvalues only verify the answers. The
optimum is nonsmooth in K (poles coalesce); the multi-start records how many
starts reach the best value.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from ...analysis.routh import routh_column
from ...model.closed_loop import Gains, closed_loop_basis
from ..polynomial import disk_map, scale_frequency, sector_product, shift
from ..problem import TuningProblem, TuningResult, best_point, limits, metrics, verify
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

__all__ = ["solve_casadi"]

_MARGIN = 1e-6        # relative safety margin on every spec, so that the verified result meets it
HESS = "exact"  # exact Hessians of the barrier; tested faster and more reliable here than L-BFGS
_MUS = (1e-1, 1e-3, 1e-5, 1e-7, 1e-9)
_MUS_FINE = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)   # robust: many plants, a rougher landscape
_IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 400,
          "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-8, "error_on_fail": False,
          "ipopt.hessian_approximation": HESS, "show_eval_warnings": False,
          # start exactly where the phase starts: a pushed start could leave the region
          "ipopt.bound_push": 1e-12, "ipopt.bound_frac": 1e-12, "ipopt.mu_init": 1e-3}


class _Formulation:
    """Symbolic Routh entries of every D-region polynomial, with each region's parameter free or = t.

    ``modes`` maps a region ("decay", "damping", "disk", "sens") to "t" (the
    optimised scalar) or "p" (a fixed parameter).
    """

    def __init__(self, problem: TuningProblem, omega: float, kscale: np.ndarray, modes: dict, deadline: float):
        self.problem = problem
        n_k = kscale.size
        self.Ks = ca.SX.sym("K", n_k)
        self.t = ca.SX.sym("t")
        self.par = ca.SX.sym("par", 6)          # fixed α̃, φ, R̃, S, β (disk margin / 2), noise bound [rad]
        K = self.Ks * ca.DM(kscale)
        val = {r: (self.t if modes.get(r) == "t" else self.par[i])
               for i, r in enumerate(("decay", "damping", "disk", "sens", "dmargin", "noise"))}
        entries, names = [], []
        for idx, lin in enumerate(problem.plants()):
            basis = closed_loop_basis(lin, problem.model)
            c = [float(basis.p0[k]) + ca.dot(K, ca.DM(basis.Q[:, k])) for k in range(basis.degree + 1)]
            c = scale_frequency(c, omega)
            tag = "" if idx == 0 else f"@vertex{idx}"
            if "decay" in modes:
                entries += routh_column(shift(c, val["decay"]))
                names += [f"decay{tag}"] * basis.degree
            if "damping" in modes:
                entries += routh_column(sector_product(c, val["damping"], cos=ca.cos))
                names += [f"damping{tag}"] * (2 * basis.degree)
            if "disk" in modes:
                entries += routh_column(disk_map(c, val["disk"]))
                names += [f"natural_frequency{tag}"] * basis.degree
            e, nm = gain_only_entries(problem, idx, lin, basis, K, c, omega,
                                      {k: (val[k] if k in modes else None) for k in ("sens", "dmargin", "noise")})
            entries += e
            names += nm
        self.g = ca.vertcat(*entries)
        self.names = names
        self.scale = ca.SX.sym("gscale", self.g.numel())
        self.mu = ca.SX.sym("mu")
        self.sign = 1.0 if modes.get("objective_sign", 1) > 0 else -1.0
        self.g_fun = ca.Function("g", [self.Ks, self.t, self.par], [self.g])
        x = ca.vertcat(self.Ks, self.t)
        p = ca.vertcat(self.par, self.mu, self.scale)
        gn = self.g / self.scale
        barrier = -self.sign * self.t - self.mu * ca.sum1(ca.log(gn))
        opts, self._cb_barrier = ipopt_options(_IPOPT, deadline, x.numel(), 0, p.numel())
        self.barrier = ca.nlpsol("barrier", "ipopt", {"x": x, "p": p, "f": barrier}, opts)
        opts, self._cb_polish = ipopt_options({**_IPOPT, "ipopt.max_iter": 30}, deadline, x.numel(), gn.numel(),
                                              p.numel())
        self.polish = ca.nlpsol("polish", "ipopt", {"x": x, "p": p, "f": -self.sign * self.t, "g": gn}, opts)

    def values(self, ks, t, par) -> np.ndarray:
        return np.array(self.g_fun(ks, t, par)).ravel()


def _solve_phase(form: _Formulation, ks, t, par, lbx, ubx, deadline: float, statuses: list | None = None):
    """Barrier continuation from a strictly feasible (ks, t); returns (ks, t, ok, iterations).

    The robust problem (every uncertainty vertex) follows a finer μ schedule: with the
    coarse one its starts scatter over several local optima. The IPOPT return status of every
    barrier solve is appended to ``statuses`` (when given); a start past the deadline adds
    "Maximum_WallTime_Exceeded".
    """
    statuses = [] if statuses is None else statuses
    g0 = form.values(ks, t, par)
    if not np.all(np.isfinite(g0)) or np.any(g0 <= 0):
        statuses.append("phase_failed")
        return ks, t, False, 0
    scale = np.maximum(np.abs(g0), 1e-12)
    x = np.concatenate([ks, [t]])
    iters = 0
    for mu in (_MUS_FINE if form.problem.robust else _MUS):
        if time.perf_counter() > deadline:
            statuses.append("Maximum_WallTime_Exceeded")
            break
        sol = form.barrier(x0=x, p=np.concatenate([par, [mu], scale]), lbx=lbx, ubx=ubx)
        st = form.barrier.stats()
        statuses.append(st.get("return_status", "unknown"))
        iters += int(st.get("iter_count", 0))
        xn = np.array(sol["x"]).ravel()
        gv = form.values(xn[:-1], xn[-1], par)
        if np.all(np.isfinite(gv)) and np.all(gv > 0):
            x = xn
    return x[:-1], float(x[-1]), True, iters


def _polish(form: _Formulation, ks, t, par, lbx, ubx):
    g0 = form.values(ks, t, par)
    scale = np.maximum(np.abs(g0), 1e-12)
    sol = form.polish(x0=np.concatenate([ks, [t]]), p=np.concatenate([par, [0.0], scale]), lbx=lbx, ubx=ubx,
                      lbg=0.0, ubg=np.inf)
    st = form.polish.stats()
    x = np.array(sol["x"]).ravel()
    return x[:-1], float(x[-1]), st.get("return_status", "unknown"), int(st.get("iter_count", 0))


def solve_casadi(problem: TuningProblem, starts: list[np.ndarray], progress=None,
                 deadline: float | None = None) -> TuningResult:
    """Multi-start phased barrier + polish; the best verified local optimum is returned.

    ``deadline`` (time.perf_counter() seconds; default: now + the problem's time limit) ends the
    multi-start and, through IPOPT's wall-time limit and an iteration callback, every solve.
    """
    t_begin, deadline = clock(problem, deadline)
    p = problem
    nominal = p.nominal()
    omega, kscale = reference_scaling(p, np.asarray(starts[0], dtype=float))
    kb = np.tile([p.kp_bound, p.kd_bound], nominal.n_balls) / kscale
    lim = limits(nominal, p.model, p.max_natural_frequency)
    phi_min = math.asin(min(p.min_damping * (1 + _MARGIN), 0.999999)) if p.min_damping > 0 else 0.0
    alpha_min = p.min_decay * (1 + _MARGIN) / omega
    R = p.max_natural_frequency / omega * (1 - _MARGIN) if p.max_natural_frequency else None
    S = p.max_static_sensitivity * (1 - _MARGIN) if p.max_static_sensitivity else None

    def modes(**kw):
        return kw

    def F(mode):
        return _Formulation(p, omega, kscale, mode, deadline)

    # the disk condition holds on a frequency grid: ask 1 % more so that the dense check passes
    B = p.min_disk_margin / 2 * 1.01 if p.min_disk_margin else None
    Z = p.max_noise_rad * (1 - _MARGIN) if p.max_noise_rad else None
    extra = {k: "p" for k, v in (("disk", R), ("sens", S), ("dmargin", B), ("noise", Z)) if v is not None}
    forms = {
        "stabilise": F(modes(decay="t")),
        "damp": F(modes(decay="p", damping="t")) if phi_min > 0 else None,
        "disk": F(modes(decay="p", damping="p", disk="t", objective_sign=-1)
                             if phi_min > 0 else modes(decay="p", disk="t", objective_sign=-1)) if R else None,
        "sens": F({**({"damping": "p"} if phi_min > 0 else {}), "decay": "p",
                                                **({"disk": "p"} if R else {}), "sens": "t",
                                                "objective_sign": -1}) if S else None,
    }
    if Z is not None:
        forms["noise"] = F({"decay": "p", **({"damping": "p"} if phi_min > 0 else {}),
                                                         **{k: v for k, v in extra.items() if k not in ("noise",
                                                                                                      "dmargin")},
                                                         "noise": "t", "objective_sign": -1})
    if B is not None:
        forms["dmargin"] = F({"decay": "p", **({"damping": "p"} if phi_min > 0 else {}),
                                                           **{k: v for k, v in extra.items() if k != "dmargin"},
                                                           "dmargin": "t"})
    if p.objective == "damping":
        forms["objective"] = F({"decay": "p", "damping": "t", **extra})
    elif p.objective == "margin":
        forms["objective"] = F({"decay": "p", **({"damping": "p"} if phi_min > 0
                                                                              else {}), **extra, "dmargin": "t"})
    else:
        forms["objective"] = F({"decay": "t", **({"damping": "p"} if phi_min > 0 else {}), **extra})
    plants = p.plants()

    def worst(ks_):
        """Worst metrics over the problem's plants (the nominal one, or every vertex)."""
        ms = [metrics(lin, Gains.from_vector(ks_ * kscale), p.model) for lin in plants]
        return {"decay_rate_1_s": min(m["decay_rate_1_s"] for m in ms),
                "min_damping": min(m["min_damping"] for m in ms),
                "max_natural_frequency_rad_s": max(m["max_natural_frequency_rad_s"] for m in ms),
                "static_sensitivity": max(m["static_sensitivity"] for m in ms)}

    reached = {"decay_rate_1_s": -np.inf, "min_damping": -np.inf, "max_natural_frequency_rad_s": np.inf,
               "static_sensitivity": np.inf}

    def run_start(s):
        """Phases, objective and polish from one start: the run's record."""
        sts = []                    # the IPOPT return status of every solve of this start
        ks = s / kscale
        m = worst(ks)
        par = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])   # α̃, φ, R̃, S, β, noise
        iters = 0
        ok = True
        # phase 1: decay up to max(α_min, a little above zero)
        a0 = m["decay_rate_1_s"] / omega - 0.05
        target = max(alpha_min, 1e-3)
        if a0 < target:
            ks, a, ok, it = _solve_phase(forms["stabilise"], ks, a0, par, np.concatenate([-kb, [a0]]),
                                         np.concatenate([kb, [target * 1.01]]), deadline, sts)
            iters += it
            ok = ok and a >= target
        else:
            a = min(a0, 10 * target + a0)
        par[0] = min(a, max(target * 1.01, alpha_min))
        # phase 2: damping up to ζ_min
        if ok and forms["damp"] is not None:
            zeta = worst(ks)["min_damping"]
            f0 = math.asin(max(min(zeta, 0.999), 1e-3)) - 1e-3
            if f0 < phi_min:
                ks, f, ok, it = _solve_phase(forms["damp"], ks, f0, par, np.concatenate([-kb, [f0]]),
                                             np.concatenate([kb, [phi_min * 1.0001]]), deadline, sts)
                iters += it
                ok = ok and f >= phi_min
            par[1] = phi_min
        # phase 3 and 4: natural frequency down to ω_max, static sensitivity down to S_max
        for key, idx, target_v in (("disk", 2, R), ("sens", 3, S)):
            if ok and forms[key] is not None:
                mm = worst(ks)
                v0 = (mm["max_natural_frequency_rad_s"] / omega if key == "disk" else mm["static_sensitivity"]) * 1.01
                if v0 > target_v:
                    ks, v, ok, it = _solve_phase(forms[key], ks, v0, par, np.concatenate([-kb, [target_v * 0.9999]]),
                                                 np.concatenate([kb, [v0]]), deadline, sts)
                    iters += it
                    ok = ok and v <= target_v
                par[idx] = target_v
        if ok and Z is not None:
            from ...analysis.robustness import noise_angle_rms as _noise
            nz = _noise(p.rig, Gains.from_vector(ks * kscale))["value_rad"] * 1.01
            if nz > Z:
                ks, v_, ok, it = _solve_phase(forms["noise"], ks, nz, par, np.concatenate([-kb, [Z * 0.9999]]),
                                              np.concatenate([kb, [nz]]), deadline, sts)
                iters += it
                ok = ok and v_ <= Z
            par[5] = Z
        if ok and B is not None:
            from ...analysis.robustness import margins as _margins
            dm = min((_margins(lin, Gains.from_vector(ks * kscale), p.model)["disk_margin"] or 0.0) for lin in plants)
            if dm / 2 < B:
                f0 = max(0.45 * dm, 1e-4)
                ks, b_, ok, it = _solve_phase(forms["dmargin"], ks, f0, par, np.concatenate([-kb, [f0]]),
                                              np.concatenate([kb, [B * 1.0001]]), deadline, sts)
                iters += it
                ok = ok and b_ >= B
            par[4] = B
        if not ok:
            w = worst(ks)
            for k2, better in (("decay_rate_1_s", max), ("min_damping", max), ("max_natural_frequency_rad_s", min),
                               ("static_sensitivity", min)):
                reached[k2] = better(reached[k2], w[k2])
            return {"status": "phase_failed", "iterations": iters, "ipopt_return_status": sts,
                    "reached": ks * kscale}
        # objective
        form = forms["objective"]
        if p.objective == "margin":
            from ...analysis.robustness import margins as _margins
            par[0], par[1] = max(alpha_min, 1e-9), phi_min
            dm = min((_margins(lin, Gains.from_vector(ks * kscale), p.model)["disk_margin"] or 0.0)
                     for lin in plants)
            t0 = max(0.45 * dm, 1e-4)
            lbt, ubt = 0.0, 0.999
        elif p.objective == "damping":
            par[0] = alpha_min
            zeta = worst(ks)["min_damping"]
            t0 = max(math.asin(max(min(zeta, 0.999), 1e-4)) - 1e-4, 1e-5)
            lbt, ubt = 0.0, math.pi / 2 - 1e-6
        else:
            par[1] = phi_min
            cur = worst(ks)["decay_rate_1_s"] / omega
            t0 = max(par[0], 0.95 * cur)
            lbt, ubt = par[0], (lim.max_decay / omega if lim.max_decay else 1e3)
        lbx, ubx = np.concatenate([-kb, [lbt]]), np.concatenate([kb, [ubt]])
        ks, t, ok, it = _solve_phase(form, ks, t0, par, lbx, ubx, deadline, sts)
        iters += it
        run = {"status": "barrier", "t": t, "gains": ks * kscale, "iterations": iters, "ipopt_return_status": sts}
        ks2, t2, st2, it2 = _polish(form, ks, t, par, lbx, ubx)
        sts.append(st2)
        run["iterations"] += it2
        run["polish"] = st2
        if IPOPT_STATUS.get(st2) == "optimal" and t2 > t:
            run["polished"] = {"t": t2, "gains": ks2 * kscale}
        return run

    def at_limit(runs) -> bool:
        """A start that reaches the structural limit is a proof of global optimality: stop there."""
        if "t" not in runs[-1] or not (lim.max_decay and p.objective in ("decay", "robust") and len(runs) >= 2):
            return False
        best_t = max(r.get("polished", r)["t"] for r in runs if "t" in r)
        return best_t * omega >= lim.max_decay * (1 - 1e-7)

    runs, cut_short, stopped_at_limit = multistart(starts, run_start, deadline=deadline, progress=progress,
                                                   stop=at_limit)
    wall = time.perf_counter() - t_begin

    def value(t):
        if p.objective == "margin":
            return 2 * t
        return t * omega if p.objective != "damping" else math.sin(t)

    candidates = []
    for r in runs:
        r["outcome"] = start_outcome(r["ipopt_return_status"])
        if "gains" not in r:
            continue
        for key in ("polished", None):
            src = r.get(key) if key else r
            if src:
                res = verify(TuningResult(status="optimal", problem=p, gains=Gains.from_vector(src["gains"]),
                                          objective_value=value(src["t"]), method="casadi"))
                if res.ok:
                    candidates.append(res)
                    r["outcome"] = "optimal"
                    break
    stats = {"solver": "ipopt (casadi), barrier continuation + polish", "formulation": "routh", "starts": len(runs),
             "starts_planned": len(starts), "wall_time_s": wall, "time_limit_s": p.time_limit_s,
             "time_limit_reached": cut_short or any(r["outcome"] == "time_limit" for r in runs),
             "omega_ref_rad_s": omega, "iterations": [r["iterations"] for r in runs],
             "polish_statuses": sorted({r.get("polish", "") for r in runs} - {""}),
             "phase_failures": sum(r["status"] == "phase_failed" for r in runs),
             "runs": [{"start": k, "outcome": r["outcome"], "ipopt_return_status": r["ipopt_return_status"]}
                      for k, r in enumerate(runs)],
             "stopped_at_limit": stopped_at_limit}
    lim_json = {"max_decay_rate_1_s": lim.max_decay, "reason": lim.reason}
    if not candidates:
        status = failed_status([r["outcome"] for r in runs], cut_short)
        reason = (f"no start reached a verified point meeting the specification "
                  f"({len(runs)} of {len(starts)} starts run in {wall:.3g} s of the {p.time_limit_s:g} s limit; "
                  f"{stats['phase_failures']} failed to meet a constraint)")
        return TuningResult(status=status, problem=p, method="casadi",
                            reason=reason + (_which(p, reached, lim) if runs else ""), solver_stats=stats,
                            limits=lim_json, best_point=best_point(p, [r.get("reached", r.get("gains"))
                                                                       for r in runs]))
    best = best_of(candidates, len(runs), stats, lim, stopped_at_limit)
    top = best.verified_value
    form = forms["objective"]
    ks = best.design_gains.vector / kscale
    t = {"damping": math.asin(min(top, 1.0)), "margin": top / 2}.get(p.objective, top / omega)
    par = np.array([alpha_min if p.objective in ("damping", "margin") else 0.0, phi_min, R or 0.0, S or 0.0,
                    B or 0.0, Z or 0.0])
    g = form.values(ks, t, par)
    cert: dict[str, float] = {}
    for name, v in zip(form.names, g):
        cert[name] = min(cert.get(name, np.inf), float(v))
    best = replace(best, certificate={"kind": "Routh first columns of the D-region polynomials at the optimum "
                                              "(minimum per region; > 0 holds, ≈ 0 is an active region)",
                                      "routh_min": cert})
    return best


def _which(p: TuningProblem, reached: dict, lim) -> str:
    """Which constraint the failed starts could not meet, and the best value they reached (worst plant)."""
    where = " over the uncertainty vertices" if p.robust else ""
    if lim.max_decay is not None and p.min_decay >= lim.max_decay:
        return f"; min decay {p.min_decay} 1/s is beyond the limit ({lim.reason})"
    parts = []
    if reached["decay_rate_1_s"] < max(p.min_decay, 0.0) + 1e-12:
        parts.append(f"stability/decay: best worst-case decay {reached['decay_rate_1_s']:.6g} 1/s{where}")
    elif p.min_damping and reached["min_damping"] < p.min_damping:
        parts.append(f"damping ζ ≥ {p.min_damping}: best worst-case ζ {reached['min_damping']:.6g}{where}")
    elif p.max_natural_frequency and reached["max_natural_frequency_rad_s"] > p.max_natural_frequency:
        parts.append(f"natural frequency ≤ {p.max_natural_frequency} rad/s: best reached "
                     f"{reached['max_natural_frequency_rad_s']:.6g}{where}")
    elif p.max_static_sensitivity and reached["static_sensitivity"] > p.max_static_sensitivity:
        parts.append(f"static sensitivity ≤ {p.max_static_sensitivity}: best reached "
                     f"{reached['static_sensitivity']:.6g}{where}")
    return ("; failing constraint: " + "; ".join(parts)) if parts else ""
