"""Tuning problem and result objects, metrics, limits and eigenvalue verification.

A :class:`TuningProblem` says what to optimise (objective), subject to what
(minimum damping ζ_min, minimum decay rate α_min, natural-frequency bound,
static-sensitivity bound, gain box), on which model and at which operating
point, and for which set of plants (the nominal one, or every vertex of the
uncertainty box). Backends return a :class:`TuningResult` with one of the
shared statuses in :data:`STATUSES` (meanings in :data:`STATUS_TABLE`); :func:`verify`
re-checks every result by the eigenvalues of the assembled closed loop of every plant
before it is returned, and a result that fails is turned into ``verification_failed``
without gains. A result that is not ``optimal`` carries the best point reached (if any)
in ``best_point``, labelled as not meeting the specification.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..analysis.stability import min_damping, spectral_abscissa
from ..errors import TunerInputError
from ..limits import MAX_SPEC_BOUND
from ..model.closed_loop import Gains, closed_loop_matrix, default_model, gain_box
from ..model.design import Design
from ..model.plant import LinearModel, linearise, operating_point
from ..model.rig import Rig, TuningDefaults

__all__ = ["OBJECTIVES", "FORMULATIONS", "STATUSES", "STATUS_TABLE", "TuningProblem", "TuningResult", "Limits",
           "static_sensitivity", "metrics", "limits", "uncertainty_vertices", "verify", "best_point",
           "problem_from_rig"]

OBJECTIVES = ("decay", "damping", "robust", "center", "margin", "radius", "survive")
# NLP of the CasADi backend: the factored closed-loop polynomial, the Routh barrier continuation, or
# (auto) the factored one with the Routh one as fallback when no factored start verifies
FORMULATIONS = ("auto", "factor", "routh")
STATUSES = ("optimal", "infeasible", "no_solution_found", "solver_failure", "time_limit", "verification_failed")
# status -> (meaning, exit status of `tuner tune`, when it is a proof); the CLI's --help and the README show it
STATUS_TABLE = {
    "optimal": ("a design meeting every bound of the specification, verified by eigenvalues (and by the nonlinear "
                "simulation unless --no-simulate); the best of the starts, a local optimum unless it reaches the "
                "structural limit", 0, "of feasibility (the verified design); of global optimality only at the limit"),
    "infeasible": ("no gains can meet the specification", 3,
                   "always: a structural limit (α ≤ the servo's fixed pole sum / degree, α ≤ ω_max; on the "
                   "sampled loop the pole product under ω_max) or an uncontrollable rig, named in the reason; an "
                   "infeasible LMI or NLP is never taken as one"),
    "no_solution_found": ("the budget of starts (or the LMI) ended without a verified design; the specification "
                          "may still be attainable (more --starts, another --method or --formulation)", 3, "never"),
    "solver_failure": ("the solver failed (IPOPT error or iteration limit on every start, an inaccurate conic "
                       "solve, numerical trouble)", 3, "never"),
    "time_limit": ("--time-limit ran out before a verified design was found", 3, "never"),
    "verification_failed": ("the solver's design fails the eigenvalue or the nonlinear-simulation check", 3,
                            "never"),
}


@dataclass(frozen=True)
class SurviveConstraint:
    """``--survive KIND:MAGNITUDE``: survive ``magnitude`` [m, N or N·s] of ``kind`` on every ball, both signs."""

    kind: str
    magnitude: float

    def label(self) -> str:
        from ..sim.survival import UNITS
        return f"{self.kind}:{self.magnitude:g} {UNITS[self.kind]}"


def parse_survive(items, source: str = "--survive") -> tuple[SurviveConstraint, ...]:
    """Parse ``KIND:MAGNITUDE`` strings (or pass through constraints); bad input raises TunerInputError."""
    from ..sim.survival import SURVIVAL_KINDS, UNITS
    out = []
    for it in items or ():
        mag: float | str
        if isinstance(it, SurviveConstraint):
            kind, mag = it.kind, it.magnitude
        else:
            text = str(it)
            if text.count(":") != 1:
                raise TunerInputError(source, "survive", "must be KIND:MAGNITUDE (e.g. sensor:10e-6)", text)
            kind, mag = (s.strip() for s in text.split(":"))
        if kind not in SURVIVAL_KINDS:
            raise TunerInputError(source, "kind", f"must be one of {', '.join(SURVIVAL_KINDS)}", kind)
        try:
            m = float(mag)
        except (TypeError, ValueError):
            raise TunerInputError(source, f"{kind} magnitude", f"must be a number in {UNITS[kind]}", mag) from None
        if not (math.isfinite(m) and m > 0):
            raise TunerInputError(source, f"{kind} magnitude", f"must be finite and > 0 ({UNITS[kind]})", mag)
        out.append(SurviveConstraint(kind, m))
    return tuple(out)


#: the parameter file's tuning defaults (declared once, in the schema): a problem's defaults are the file's
_FILE = TuningDefaults()


@dataclass(frozen=True)
class TuningProblem:
    """What to tune. Rates in 1/s, frequencies in rad/s, gains in rad/m and rad·s/m.

    objective : "decay" (max α s.t. ζ ≥ ζ_min), "damping" (max ζ s.t. α ≥ α_min),
        "robust" (max α s.t. ζ ≥ ζ_min on every vertex of the uncertainty box),
        "center" (kp at the Chebyshev centre of the ideal-model kp slice at the kd of the decay design),
        "margin" (max the disk margin at the angle command s.t. ζ ≥ ζ_min and α ≥ α_min),
        "radius" (max the uniform relative box ρ on m, k, θ0 whose vertices all meet the spec),
        "survive" (max the worst survivable disturbance, gains and derivative filter τ, s.t. ζ ≥ ζ_min and the
        other bounds; :mod:`.survive`).
    survive : ``--survive KIND:MAGNITUDE`` constraints (:class:`.survive.SurviveConstraint`) of any objective.
    fixed_filter : the survive objective keeps the file's τ.
    survive_generations, survive_popsize : the survive objective's CMA-ES budget: generations in all (None: up to
        40 a start, three starts, cut by the time limit) and candidates a generation (None: 12). A budget that
        ends before the time limit makes the result independent of the machine's speed.
    robust_rigs : the survive objective's robust mode (:mod:`.robust`) when > 0: the adversary's pool has the
        uncertainty box's vertices and this many draws; 0: the nominal rig only.
    certificate_rigs : fresh draws of the robust mode's held-out certificate (299: P(fail) ≤ 1 % at 95 %).
    """

    rig: Rig
    model: str
    at: str = _FILE.at
    objective: str = _FILE.objective
    min_damping: float = _FILE.min_damping
    min_decay: float = _FILE.min_decay_1_s
    max_natural_frequency: float | None = _FILE.max_natural_frequency_rad_s
    max_static_sensitivity: float | None = _FILE.max_static_sensitivity
    kp_bound: float = 1e5
    kd_bound: float = 1e3
    starts: int = _FILE.starts
    seed: int = 0
    time_limit_s: float = _FILE.time_limit_s
    min_disk_margin: float | None = None
    max_noise_rad: float | None = None
    formulation: str = "auto"
    survive: tuple = ()
    fixed_filter: bool = False
    survive_generations: int | None = None
    survive_popsize: int | None = None
    robust_rigs: int = _FILE.robust_rigs
    certificate_rigs: int = _FILE.certificate_rigs

    @property
    def noise_terms(self) -> tuple[float, float, float]:
        """(h0, H, q²) of :func:`tuner.analysis.robustness.derivative_filter_response` and the quantisation step²."""
        from ..analysis.robustness import derivative_filter_response

        c = self.rig.need_controller()
        return (*derivative_filter_response(c.sample_time_s, c.derivative_filter_s),
                self.rig.need_sensor().resolution_m ** 2)

    @property
    def robust(self) -> bool:
        return self.objective == "robust"

    def plants(self) -> list[LinearModel]:
        """The nominal linear model, or (robust) the models at every vertex of the uncertainty box."""
        nominal = linearise(operating_point(self.rig, self.at))
        if not self.robust:
            return [nominal]
        return [nominal] + [linearise(operating_point(r, self.at)) for r in uncertainty_vertices(self.rig, self.at)]

    def nominal(self) -> LinearModel:
        return linearise(operating_point(self.rig, self.at))

    def spec(self) -> dict:
        return {"objective": self.objective, "model": self.model, "at": self.at, "min_damping": self.min_damping,
                "min_decay_1_s": self.min_decay, "max_natural_frequency_rad_s": self.max_natural_frequency,
                "max_static_sensitivity": self.max_static_sensitivity, "min_disk_margin": self.min_disk_margin,
                "max_noise_angle_rms_rad": self.max_noise_rad, "kp_bound_rad_per_m": self.kp_bound,
                "kd_bound_rad_s_per_m": self.kd_bound,
                "survive": [{"kind": c.kind, "magnitude": c.magnitude} for c in self.survive]}


@dataclass(frozen=True)
class TuningResult:
    """Outcome of a tuning run. ``gains`` is None unless ``status == "optimal"``.

    ``best_point`` (non-optimal results): the best gains reached, their metrics and the bounds they
    miss, ``{"gains": [...], "meets_spec": False, ...}``; empty when no point was reached.
    """

    status: str
    problem: TuningProblem
    gains: Gains | None = None
    objective_value: float | None = None
    metrics: dict = field(default_factory=dict)
    poles: np.ndarray | None = None
    method: str = ""
    reason: str = ""
    solver_stats: dict = field(default_factory=dict)
    certificate: dict = field(default_factory=dict)
    limits: dict = field(default_factory=dict)
    multistart: dict = field(default_factory=dict)
    best_point: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.poles is not None:           # a frozen result hands out a read-only copy of its poles
            poles = np.array(self.poles)
            poles.setflags(write=False)
            object.__setattr__(self, "poles", poles)

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    @property
    def verified_value(self) -> float:
        """``objective_value``, for code that holds a verified candidate (its value set from the eigenvalues)."""
        if self.objective_value is None:
            raise ValueError(f"this tuning result ({self.status}) has no objective value")
        return self.objective_value

    @property
    def design_gains(self) -> Gains:
        """``gains``, for code that holds a result with gains (optimal, or a candidate being verified)."""
        if self.gains is None:
            raise ValueError(f"this tuning result ({self.status}) has no gains")
        return self.gains

    @property
    def design(self) -> Design | None:
        """The :class:`~tuner.model.design.Design` found (None unless optimal): the gains, the derivative filter
        τ they were tuned with (``metrics["derivative_filter_s"]`` when the objective tuned it, else the parameter
        file's) and the file's reference prefilter, written out. ``tune --out`` writes it (``tuner-gains/2``)."""
        if self.gains is None:
            return None
        rig = self.problem.rig.with_derivative_filter(self.metrics.get("derivative_filter_s")).with_integral_gains(
            self.metrics.get("integral_gains_rad_per_m_s"))
        return Design.of_rig(self.gains, rig)

    def to_json(self) -> dict:
        rig = self.problem.rig
        m = self.metrics
        return {
            "status": self.status, "status_meaning": STATUS_TABLE.get(self.status, ("",))[0],
            "reason": self.reason, "method": self.method, "rig": rig.name,
            "spec": self.problem.spec(),
            "gain_names": list(rig.gain_names),
            "gains": None if self.gains is None else [float(x) for x in self.gains.vector],
            "gain_units": {"kp": "rad/m", "kd": "rad*s/m"},
            "objective_value": self.objective_value,
            "decay_rate": m.get("decay_rate_1_s"), "decay_rate_units": "1/s",
            "min_damping": m.get("min_damping"),
            "max_natural_frequency_rad_s": m.get("max_natural_frequency_rad_s"),
            "static_sensitivity": m.get("static_sensitivity"),
            "static_sensitivity_matrix": m.get("static_sensitivity_matrix"),
            "disk_margin": m.get("disk_margin"),
            "poles": None if self.poles is None else [[float(p.real), float(p.imag)] for p in self.poles],
            "pole_units": "1/s",
            "worst_vertex": m.get("worst_vertex"),
            "robustness_radius": m.get("robustness_radius"),
            "derivative_filter_s": m.get("derivative_filter_s"), "derivative_filter_units": "s",
            "structure": _structure_of(rig, m),
            "integral_gains": m.get("integral_gains_rad_per_m_s", _file_integral(rig)),
            "integral_gain_units": "rad/(m*s)",
            "survival": m.get("survival"),
            "limits": self.limits, "multistart": self.multistart,
            "solver_stats": self.solver_stats, "certificate": self.certificate,
            "proof": self.status == "infeasible", "best_point": self.best_point or None,
        }


def _file_integral(rig) -> list | None:
    ki = None if rig.controller is None else rig.controller.integral
    return None if ki is None else list(ki)


def _structure_of(rig, metrics: dict) -> str:
    """The structure of a result: ``pid`` when the design or the file has integral gains, else ``pd``."""
    return "pid" if metrics.get("integral_gains_rad_per_m_s") is not None or _file_integral(rig) else "pd"


def static_sensitivity(lin: LinearModel, gains: Gains) -> np.ndarray:
    """S[j, i] = steady-state displacement of ball j [m] per metre of sensor offset on ball i.

    With u = −Σ kp_i (z_i + n_i) and, at rest, a_j z_j + b_j u = 0 (damping and the
    servo do not act at DC): S_ji = (b_j/a_j) kp_i / (1 − Σ_l kp_l b_l/a_l). A reference
    step of +r on ball i is an offset of −r: the same matrix with the opposite sign.

    The ``pid`` structure's integrator holds Σ ki_i (z_i + n_i) = 0 at rest instead, the angle free:
    S_ji = −(b_j/a_j) ki_i / Σ_l ki_l b_l/a_l (the gains kp, kd do not enter).
    """
    from ..model.closed_loop import integral_gains
    ratio = lin.b / lin.a
    ki = integral_gains(lin)
    if ki is not None:
        return -np.outer(ratio, ki) / float(np.dot(ki, ratio))
    kp = np.asarray(gains.kp)
    den = 1.0 - float(np.dot(kp, ratio))
    return np.outer(ratio, kp) / den


def metrics(lin: LinearModel, gains: Gains, model: str) -> dict:
    """Decay rate, damping, natural frequency and static sensitivity of one closed loop (by eigenvalues).

    ``discrete``: the poles are s = ln(z)/T of the eigenvalues of the sampled loop's Φ."""
    if model == "discrete":
        from ..model.discrete import poles_z, z_to_s
        poles = z_to_s(poles_z(lin, gains), lin.rig.need_controller().sample_time_s)
    else:
        poles = np.linalg.eigvals(closed_loop_matrix(lin, gains, model))
    S = static_sensitivity(lin, gains)
    return {"decay_rate_1_s": -spectral_abscissa(poles), "min_damping": min_damping(poles),
            "max_natural_frequency_rad_s": float(np.max(np.abs(poles))),
            "static_sensitivity": float(np.max(np.abs(S))), "static_sensitivity_matrix": S.tolist(),
            "poles": poles}


@dataclass(frozen=True)
class Limits:
    """Bounds no gain set can beat, with their reasons."""

    max_decay: float | None
    reason: str


def limits(lin: LinearModel, model: str, max_natural_frequency: float | None = None) -> Limits:
    """With the servo the s^{n−1} coefficient is kd3/J + Σγ_j whatever the gains (the gains enter
    the polynomial two degrees lower), so the poles' sum is fixed and α ≤ (kd3/J + Σγ_j)/n.
    With the ideal actuator the gains place every pole; only a natural-frequency bound ω_max
    limits α (α ≤ ω_max)."""
    n = 2 * lin.n_balls
    bounds = []
    if model == "discrete" and max_natural_frequency is None:
        return Limits(None, "sampled loop: no structural bound on the decay rate is derived (the fixed pole sum "
                            "of the continuous servo models does not carry over to the z-plane)")
    if model in ("servo", "full") and lin.rig.servo is not None:
        sv = lin.rig.servo
        total = sv.kd3_N_m_s_per_rad / sv.inertia_kg_m2 + float(np.sum(lin.gamma))
        deg = n + 2
        if model == "full":
            from ..model.closed_loop import closed_loop_basis
            b = closed_loop_basis(lin, "full")
            total, deg = float(b.p0[1]), b.degree
        bounds.append((total / deg, f"the poles' sum is fixed at −{total:.6g} 1/s by the servo (gains do not "
                                    f"enter the s^{deg - 1} coefficient), so α ≤ {total:.6g}/{deg}"))
    if max_natural_frequency is not None:
        bounds.append((max_natural_frequency, "every pole inside |λ| ≤ ω_max has Re λ ≥ −ω_max"))
    if not bounds:
        return Limits(None, "ideal actuator without a natural-frequency bound: the gains place every pole, "
                            "only the gain box limits α")
    best = min(bounds, key=lambda x: x[0])
    return Limits(best[0], best[1])


def uncertainty_vertices(rig: Rig, at: str = "equilibrium") -> list[Rig]:
    """Rigs at every vertex of the uncertainty box that can change the linear model.

    Masses and force constants enter the linear model only through k_j/m_j
    (a_j = 2 k_j sin²θ0/(m_j s_j³), b_j = k_j sin 2θ0/(m_j s_j²)), so each ball
    contributes its two extreme ratios. At a true equilibrium Δd_j drops out too
    (a_j = 2g/s_j with s_j = sin θ0 sqrt(k_j/(m_j g))): it moves only the gap. At
    the stated gaps s_j = Δd_j + d_j, so Δd_j's extremes are added.
    """
    u = rig.uncertainty
    lo = (1 - u.force_constant_rel) / (1 + u.mass_rel)
    hi = (1 + u.force_constant_rel) / (1 - u.mass_rel)
    ratios = [(lo, hi) if (u.force_constant_rel or u.mass_rel) else (1.0,)] * rig.n_balls
    gaps = [(1 - u.gap_compensation_rel, 1 + u.gap_compensation_rel)
            if (at == "stated" and u.gap_compensation_rel) else (1.0,)] * rig.n_balls
    if at == "stated" and u.equilibrium_gap_rel:     # the equilibrium gap's extremes, as Δd_j factors
        from ..model.plant import equilibrium_gaps
        s = equilibrium_gaps(rig)
        gaps = [(1 + s[j] * u.equilibrium_gap_rel / b.gap_compensation_m, 1 - s[j] * u.equilibrium_gap_rel
                 / b.gap_compensation_m) for j, b in enumerate(rig.balls)]
    thetas = (1 - u.theta0_rel, 1 + u.theta0_rel) if u.theta0_rel else (1.0,)
    out = []
    n = rig.n_balls
    for combo in itertools.product(*ratios, *gaps, thetas):
        r, d, th = combo[:n], combo[n:2 * n], combo[-1]
        if all(x == 1.0 for x in combo):
            continue
        v = rig.perturbed(force_constant=list(r), gap_compensation=list(d), theta0=th)
        from ..model.plant import equilibrium_gaps
        if np.any(equilibrium_gaps(v) <= 0):
            raise TunerInputError(rig.source, "uncertainty", "must keep a positive equilibrium gap at every vertex "
                                  "of the box (a vertex puts a ball against its yoke)", show_value=False)
        out.append(v)
    return out


def verify(result: TuningResult, tol: float = 1e-6) -> TuningResult:
    """Re-check an optimal result by eigenvalues on every plant; demote it if it fails."""
    if result.status != "optimal" or result.gains is None:
        return result
    p = result.problem
    failures = []
    plants = p.plants()
    all_metrics = [metrics(lin, result.gains, p.model) for lin in plants]
    for idx, m in enumerate(all_metrics):
        where = "nominal plant" if idx == 0 else f"uncertainty vertex {idx}"
        if m["decay_rate_1_s"] <= 0:
            failures.append(f"unstable at the {where} (spectral abscissa {-m['decay_rate_1_s']:.6g} 1/s)")
        if p.objective in ("decay", "robust", "margin", "survive") and m["min_damping"] < p.min_damping - tol:
            failures.append(f"damping {m['min_damping']:.6g} < {p.min_damping} at the {where}")
        if p.objective == "center":
            continue      # the centre design promises stability (checked above) and the box, nothing more
        if m["decay_rate_1_s"] < p.min_decay * (1 - tol):
            failures.append(f"decay rate {m['decay_rate_1_s']:.6g} < {p.min_decay} 1/s at the {where}")
        if p.max_natural_frequency and m["max_natural_frequency_rad_s"] > p.max_natural_frequency * (1 + tol):
            failures.append(f"natural frequency {m['max_natural_frequency_rad_s']:.6g} > {p.max_natural_frequency}")
        if p.max_static_sensitivity and m["static_sensitivity"] > p.max_static_sensitivity * (1 + tol):
            failures.append(f"static sensitivity {m['static_sensitivity']:.6g} > {p.max_static_sensitivity}")
    dm = None
    if p.min_disk_margin or p.objective == "margin":
        from ..analysis.robustness import margins
        dm = margins(plants[0], result.gains, p.model)["disk_margin"]
        if p.min_disk_margin and (dm is None or dm < p.min_disk_margin * (1 - 1e-3)):
            failures.append(f"disk margin {dm} < {p.min_disk_margin} (dense frequency check)")
    if p.max_noise_rad:
        from ..analysis.robustness import noise_angle_rms
        nz = noise_angle_rms(p.rig, result.gains)["value_rad"]
        if nz > p.max_noise_rad * (1 + tol):
            failures.append(f"angle noise {nz:.6g} rad > {p.max_noise_rad}")
    g = result.gains.vector
    if np.any(np.abs(g[0::2]) > p.kp_bound * (1 + tol)) or np.any(np.abs(g[1::2]) > p.kd_bound * (1 + tol)):
        failures.append("gains outside the gain box")
    nominal = dict(all_metrics[0])
    poles = nominal.pop("poles")
    objective_value = result.objective_value
    if p.objective == "margin":
        nominal["disk_margin"] = dm
        if dm is not None and objective_value is not None:
            # the NLP imposes the disk condition on a frequency grid: report the dense value if lower
            objective_value = min(objective_value, dm)
    worst = min(enumerate(all_metrics), key=lambda im: im[1]["decay_rate_1_s"])
    if p.robust:
        nominal["worst_vertex"] = {"index": worst[0], "decay_rate_1_s": worst[1]["decay_rate_1_s"],
                                   "min_damping": worst[1]["min_damping"]}
    result = replace(result, poles=poles, metrics=nominal, objective_value=objective_value)
    if failures:
        return replace(result, status="verification_failed", gains=None,
                       reason="eigenvalue verification failed: " + "; ".join(failures),
                       best_point=_point(result, failures))
    return result


def _point(result: TuningResult, failures: list[str]) -> dict:
    """The ``best_point`` entry of a verified (``result.metrics``, ``result.poles``) gain set."""
    m = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)       # JSON has no inf
         for k, v in result.metrics.items() if k != "static_sensitivity_matrix"}
    return {"meets_spec": not failures, "fails": list(failures),
            "gains": [float(x) for x in result.design_gains.vector], "metrics": m,
            "poles": [[float(p.real), float(p.imag)] for p in (() if result.poles is None else result.poles)]}


def best_point(problem: TuningProblem, points) -> dict:
    """The best of ``points`` (gain vectors an unsuccessful run reached) for ``TuningResult.best_point``.

    Each point is checked as :func:`verify` checks a result; the best one misses the fewest bounds, then
    has the largest decay rate. Empty when there is no finite point.
    """
    best, key = {}, None
    for K in points:
        K = None if K is None else np.asarray(K, dtype=float)
        if K is None or K.size != 2 * problem.rig.n_balls or not np.all(np.isfinite(K)):
            continue
        with np.errstate(all="ignore"):     # a point a failed run reached may sit on 1 − Σ kp_l b_l/a_l = 0
            r = verify(TuningResult(status="optimal", problem=problem, gains=Gains.from_vector(K)))
        bp = r.best_point if not r.ok else _point(r, [])
        k = (len(bp["fails"]), -bp["metrics"]["decay_rate_1_s"])
        if key is None or k < key:
            best, key = bp, k
    return best


def problem_from_rig(rig: Rig, **overrides: Any) -> TuningProblem:
    """A problem from the parameter file's ``tuning`` section, with keyword overrides.

    Parameters
    ----------
    rig : Rig
        The parameter file.
    **overrides
        Any :class:`TuningProblem` field: objective, model, at, min_damping, min_decay [1/s],
        max_natural_frequency [rad/s], max_static_sensitivity [m/m], kp_bound [rad/m], kd_bound
        [rad·s/m], starts, seed, time_limit_s [s], min_disk_margin, max_noise_rad [rad],
        formulation, survive, fixed_filter, survive_generations, survive_popsize. None keeps the file's
        value; ``math.inf`` for a bound removes it.

    Returns
    -------
    TuningProblem
    """
    t = rig.tuning
    nominal = linearise(operating_point(rig, overrides.get("at") or t.at))
    box = gain_box(nominal)
    base: dict[str, Any] = dict(model=t.model or default_model(nominal), at=t.at, objective=t.objective,
                min_damping=t.min_damping, min_decay=t.min_decay_1_s,
                max_natural_frequency=t.max_natural_frequency_rad_s,
                max_static_sensitivity=t.max_static_sensitivity,
                kp_bound=box.kp_bound, kd_bound=box.kd_bound,
                starts=t.starts, time_limit_s=t.time_limit_s, min_disk_margin=None, max_noise_rad=None,
                robust_rigs=t.robust_rigs, certificate_rigs=t.certificate_rigs)
    for k, v in overrides.items():
        if v is not None:
            base[k] = v
    base["survive"] = parse_survive(base.get("survive"))
    for k in ("max_natural_frequency", "max_static_sensitivity"):   # inf clears a bound of the file
        if base[k] is not None and math.isinf(base[k]):
            base[k] = None
    prob = TuningProblem(rig=rig, **base)
    given = {k for k, v in overrides.items() if v is not None}
    _validate(prob, lambda field, option, key: (option, key) if field in given or field not in _FILE_KEYS
              else (rig.source, _FILE_KEYS[field]))
    return prob


#: the parameter file's key of each problem field it sets (an error in a value from the file names this key)
_FILE_KEYS = {"objective": "tuning.objective", "min_damping": "tuning.min_damping",
              "min_decay": "tuning.min_decay_1_s", "starts": "tuning.starts", "time_limit_s": "tuning.time_limit_s",
              "model": "tuning.model", "robust_rigs": "tuning.robust_rigs",
              "certificate_rigs": "tuning.certificate_rigs"}


def _validate(p: TuningProblem, source=lambda field, option, key: (option, key)) -> None:
    """Refuse a problem out of range, naming where the value came from: ``source(field, option, key)`` gives
    (source, key) of the error: the command-line option and its name, or the parameter file and its key."""
    def refuse(field, option, key, rule, value):
        raise TunerInputError(*source(field, option, key), rule, value)

    if p.objective not in OBJECTIVES:
        refuse("objective", "--objective", "objective", f"must be one of {', '.join(OBJECTIVES)}", p.objective)
    if not 0 <= p.min_damping < 1:
        refuse("min_damping", "--min-damping", "min_damping", "must be in [0, 1)", p.min_damping)
    if not (math.isfinite(p.min_decay) and p.min_decay >= 0):
        refuse("min_decay", "--min-decay", "min_decay", "must be a finite number >= 0 (1/s)", p.min_decay)
    for key, option, v in (("max_natural_frequency", "--max-natural-frequency", p.max_natural_frequency),
                           ("max_static_sensitivity", "--max-static-sensitivity", p.max_static_sensitivity)):
        if v is not None and not (math.isfinite(v) and 0 < v <= MAX_SPEC_BOUND):
            refuse(key, option, key, f"must be in (0, {MAX_SPEC_BOUND:g}] (omit it, or give inf, for none)", v)
    if p.min_disk_margin is not None and not 0 < p.min_disk_margin < 2:
        raise TunerInputError("--min-disk-margin", "min_disk_margin", "must be in (0, 2)", p.min_disk_margin)
    if p.max_noise_rad is not None and not (math.isfinite(p.max_noise_rad) and p.max_noise_rad > 0):
        raise TunerInputError("--max-noise", "max_noise", "must be > 0 rad", p.max_noise_rad)
    if p.max_noise_rad is not None and (p.rig.sensor is None or p.rig.controller is None):
        raise TunerInputError(p.rig.source, "sensor/controller", "are required for a noise bound", show_value=False)
    if p.formulation not in FORMULATIONS:
        raise TunerInputError("--formulation", "formulation", f"must be one of {', '.join(FORMULATIONS)}",
                              p.formulation)
    from .. import limits

    if not 1 <= p.starts <= limits.MAX_STARTS:
        refuse("starts", "--starts", "starts", f"must be in 1 … {limits.MAX_STARTS}", p.starts)
    if not (math.isfinite(p.time_limit_s) and 0 < p.time_limit_s <= limits.MAX_TIME_LIMIT_S):
        refuse("time_limit_s", "--time-limit", "time_limit", f"must be in (0, {limits.MAX_TIME_LIMIT_S:g}] s",
               p.time_limit_s)
    for src, key, v, low in (("--generations", "survive_generations", p.survive_generations, 1),
                             ("api", "survive_popsize", p.survive_popsize, 2)):
        if v is not None and not (isinstance(v, int) and not isinstance(v, bool) and low <= v <= limits.MAX_STARTS):
            raise TunerInputError(src, key, f"must be an integer in {low} … {limits.MAX_STARTS}", v)
    if isinstance(p.seed, bool) or not (isinstance(p.seed, int) and 0 <= p.seed < 2 ** 32):
        raise TunerInputError("--seed", "seed", "must be a whole number in [0, 2^32)", p.seed)
    for name, option, v, low in (("robust_rigs", "--robust-rigs", p.robust_rigs, 0),
                                 ("certificate_rigs", "--certificate-rigs", p.certificate_rigs, 1)):
        if not (isinstance(v, int) and not isinstance(v, bool) and low <= v <= limits.MAX_PLANTS):
            refuse(name, option, name, f"must be a whole number in {low} … {limits.MAX_PLANTS}", v)
    for name, option, used in (("survive_generations", "--generations", p.survive_generations is not None),
                               ("fixed_filter", "--fixed-filter", p.fixed_filter)):
        if used and p.objective != "survive":
            refuse(name, option, name, f"goes with objective: survive (it sets the survive search; the objective is "
                   f"{p.objective}): give --objective survive or leave it out", getattr(p, name))
    if p.robust_rigs and p.objective != "survive":
        refuse("robust_rigs", "--robust-rigs", "robust_rigs", "is the robust mode of the survive objective (the "
               f"objective is {p.objective}; the robust objective judges the box's vertices by eigenvalues)",
               p.robust_rigs)
    if p.model not in ("ideal", "servo", "full", "discrete"):
        refuse("model", "--model", "model", "must be one of ideal, servo, full, discrete", p.model)
    if p.model == "discrete":
        from ..model.discrete import check_discrete
        check_discrete(p.nominal())
        if p.formulation == "routh":
            raise TunerInputError("--formulation", "formulation", "routh is continuous-time only; --model discrete "
                                  "uses the factored formulation (auto or factor)", p.formulation)
    if p.model != "ideal" and p.rig.servo is None and p.model == "servo":
        raise TunerInputError(p.rig.source, "servo", "is required for --model servo", show_value=False)
