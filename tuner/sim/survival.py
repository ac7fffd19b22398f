"""Survival envelope: the largest disturbance of each kind a design survives on the nonlinear rig.

For every disturbance kind (sensor offset, reference step, force step, impulse), every ball and
both signs, :func:`survival_envelope` finds the largest magnitude after which the nonlinear closed
loop of :func:`tuner.sim.simulate.simulate` (servo speed, torque and angle limits, sampling, delay,
derivative filter, quantisation, sensor range, the trip rule) keeps every ball levitated and comes
back to rest.

**Survived** means: no ball struck the yoke, no measured gap left the sensor range, the controller
did not trip, the state stayed finite, and the run ends **at rest**: over the rest window (the last
10 % of the run, the window of :class:`tuner.sim.simulate.SimResult`'s ``final_*`` fields) every ball's
peak-to-peak displacement is within its **rest band**. The rest band is the file's
``tuning.max_rest_jitter_m`` when it states one (the file's own definition of "at rest"); else
``max(settle_band(rig), 3 · j0_j)``, where ``j0_j`` is the same design's **rest jitter**: the largest
peak-to-peak of ball j over the same window among 8 rest runs of the same length (sensor offsets of 0,
1/8, …, 7/8 of a resolution from t = 0, i.e. 8 phases of the quantisation; simulated in the first
vectorised round), and ``settle_band`` is the rest band of :func:`tuner.sim.validation.validate_design`
(5 % of the smallest equilibrium gap, at least 10 sensor resolutions). The quantisation keeps a PD
loop in a limit cycle, so "at rest" is "no more restless than the rig may be at rest". (The rest jitter
is itself the peak-to-peak of a chaotic limit cycle: on sun2018 the largest of 8 rest runs moves from
about 33 to 60 µm with the integration step, which is why a stated bound is preferred.)

**Phases.** Near its edge survival is chaotic: the disturbance meets the quantisation limit cycle,
and the outcome at one magnitude flips with any detail of the run (the integration step, the
quantisation phase, the exact magnitude). So each magnitude is tried at ``phases`` quantisation phases
(a constant sensor offset of p/P of a resolution on every ball from t = 0, p = 0 … P − 1; phase 0 is
the plain run) and counts as survived only when every phase survives: a conservative limit, the edge of
the first failing (phase, magnitude) pocket the search meets. Where that pocket falls moves with the
integration step (``substeps``) by a few per cent and does not settle as the step shrinks; it does not move
with rounding (a rounding difference needs longer to reach a sensor resolution than a run near a limit takes
to fail), so two implementations on the same discretisation find the same limit. What no step changes is
the failing fraction over the phases as a function of the magnitude (``results/sun2018/survival.md``,
"Independent check", "Integration step" and "Failing fraction"; ``docs/survival.md``).

**Search.** Each case starts from a physically scaled guess (sensor and reference: 0.5 % of the
ball's equilibrium gap; force: 2 % of m_j g; impulse: the momentum m_j·v with v = 0.5 % of the gap
times sqrt(a_j), the open-loop rate), brackets by geometric growth, then narrows the bracket by
multi-section (``points`` magnitudes per case per round, geometrically spaced) until
hi/lo ≤ 1 + ``tolerance``, then checks the grid lo·(1 − tol)^k below the limit down to
``check_below``·lo (default half of it): a failure there becomes the new upper end and the search
goes on. Survival is not monotone in the magnitude (the disturbance meets the quantisation limit
cycle, which is chaotic: even rounding differences change the outcome; on sun2018 the decay design
of problems/sun2018-decay.yaml survives 4.93 and 5.38 µm of sensor offset on the right ball but trips at 4.57 µm), so
``max_magnitude`` is the largest survived magnitude below the smallest failing one found, with
every magnitude of that grid survived. Islands of failure below ``check_below``·max are not
searched for. Every case of every design advances in the same round: one vectorised
:func:`tuner.sim.simulate.simulate` per round, with per-trial disturbances and per-trial gains and
filter τ (:class:`tuner.rigside.controller.RigController`). The disturbance is applied at ``step_time_s``
(0.1 s, as ``tuner simulate``'s default): the quantisation limit cycle makes the envelope depend
on the phase it meets, so the time is part of the definition.

With each limit: ``failure_mode`` of the run at the smallest failing magnitude found (``struck
yoke``, ``left the sensor range``, ``tripped``, ``diverged``, ``still moving``), and ``bound_by``,
the constraint reached first in that run after the disturbance: ``speed limit`` (servo speed at
its maximum), ``angle range`` (magnet at a mechanical limit or the command clipped), else the one
that ended it (``gap room`` for a strike, ``sensor range`` for a lost ball or a gap trip) or
``rest band`` (no limit reached, still moving).

The linear predictors (:func:`linear_peaks`) give, per unit disturbance, the peaks of the sampled
linear closed loop and the magnitude at which the first room (gap room to the yoke, sensor range,
speed limit, angle range) would be used up.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..errors import TunerInputError
from ..model.closed_loop import Gains
from ..model.plant import equilibrium_gaps, linearise, operating_point
from ..model.rig import ControllerSpec, Rig, Sensor, Servo
from .batch import REST_TRIALS, rest_metrics, survivable

__all__ = ["SURVIVAL_KINDS", "UNITS", "SurvivalInputError", "Envelope", "survival_envelope", "survivable",
           "linear_peaks", "rest_metrics", "check_kinds", "check_tolerance", "check_phases", "check_substeps",
           "require_sections"]

SURVIVAL_KINDS = ("sensor", "reference", "force", "impulse")
UNITS = {"sensor": "m", "reference": "m", "force": "N", "impulse": "N·s"}
#: quantisation phases each disturbance magnitude is tried at (module docstring, "Phases")
PHASES = 4
#: RK4 steps per controller sample of every envelope run (``tuner simulate``'s default; module docstring, "Phases")
SUBSTEPS = 2


class SurvivalInputError(TunerInputError):
    """Bad input to the survival envelope (kind, tolerance, missing section)."""


def check_kinds(kinds, source: str = "--kinds") -> tuple[str, ...]:
    if isinstance(kinds, str):
        kinds = [k.strip() for k in kinds.split(",") if k.strip()]
    kinds = tuple(kinds)
    if not kinds:
        raise SurvivalInputError(source, "kinds", f"must name at least one of {', '.join(SURVIVAL_KINDS)}", kinds)
    for k in kinds:
        if k not in SURVIVAL_KINDS:
            raise SurvivalInputError(source, "kind", f"must be one of {', '.join(SURVIVAL_KINDS)}", k)
    return tuple(dict.fromkeys(kinds))


#: the finest relative tolerance of an envelope's bisection
MIN_TOLERANCE = 1e-3


def check_tolerance(tol, source: str = "--tolerance") -> float:
    try:
        t = float(tol)
    except (TypeError, ValueError):
        raise SurvivalInputError(source, "tolerance", "must be a number in (0, 1)", tol) from None
    if not (math.isfinite(t) and MIN_TOLERANCE <= t < 1):
        raise SurvivalInputError(source, "tolerance", f"must be in [{MIN_TOLERANCE:g}, 1) (relative; near a limit "
                                 "survival is chaotic at the per-cent level, so a finer bisection only costs rounds)",
                                 tol)
    return t


class Sections(NamedTuple):
    """The sections a survival run simulates, each present (:func:`require_sections`)."""
    servo: Servo
    controller: ControllerSpec
    sensor: Sensor


def require_sections(rig: Rig) -> Sections:
    """The envelope simulates the servo, the discrete controller and the sensor: each is required.

    Returns them, typed as present."""
    def missing(key: str, why: str) -> SurvivalInputError:
        return SurvivalInputError(rig.source, key, f"is required for the survival envelope ({why})", show_value=False)

    if rig.servo is None:
        raise missing("servo", "the actuator's speed and angle limits")
    if rig.controller is None:
        raise missing("controller", "sample time, derivative filter, delay")
    if rig.sensor is None:
        raise missing("sensor", "range and quantisation")
    return Sections(rig.servo, rig.controller, rig.sensor)


def _designs(rig: Rig, designs_or_gains, derivative_filter_s):
    """(kp (D, N), kd (D, N), tau (D,)) from Gains, a list of Gains or an array (D, 2N) of gain vectors."""
    N = rig.n_balls
    if isinstance(designs_or_gains, Gains):
        items = [designs_or_gains]
    elif isinstance(designs_or_gains, np.ndarray) or (
            isinstance(designs_or_gains, (list, tuple)) and designs_or_gains
            and not isinstance(designs_or_gains[0], Gains)):
        K = np.atleast_2d(np.asarray(designs_or_gains, float))
        if K.shape[1] != 2 * N:
            raise SurvivalInputError("api", "gains", f"must have {2 * N} columns (kp1, kd1, …)", K.shape)
        items = [Gains.from_vector(row) for row in K]
    else:
        items = list(designs_or_gains)
    if not items:
        raise SurvivalInputError("api", "designs", "must hold at least one design", designs_or_gains)
    kp = np.array([np.asarray(g.kp, float) for g in items])
    kd = np.array([np.asarray(g.kd, float) for g in items])
    if not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
        raise SurvivalInputError("api", "gains", "must be finite", show_value=False)
    tau = np.broadcast_to(np.asarray(require_sections(rig).controller.derivative_filter_s if derivative_filter_s is None
                                     else derivative_filter_s, float), (len(items),)).copy()
    if np.any(~np.isfinite(tau) | (tau < 0)):
        raise SurvivalInputError("api", "derivative_filter_s", "must be finite and >= 0", tau.tolist())
    return kp, kd, tau


def first_guess(rig: Rig, kind: str, ball: int) -> float:
    """The scale of a disturbance of ``kind`` on ``ball`` from the rig alone [SI]: 0.5 % of the ball's gap (sensor,
    reference), 2 % of its weight (force), the momentum of a 0.5 % gap change at its open-loop rate (impulse). The
    envelope's first round brackets around it; the failing fraction's lattice spans it."""
    d = float(equilibrium_gaps(rig)[ball])
    b = rig.balls[ball]
    if kind in ("sensor", "reference"):
        return 0.005 * d
    if kind == "force":
        return 0.02 * b.mass_kg * rig.gravity_m_s2
    a = float(linearise(operating_point(rig)).a[ball])
    return b.mass_kg * 0.005 * d * math.sqrt(abs(a))


def _mode(failure: str | None) -> str:
    if failure is None:
        return "still moving"
    head = failure.split(":")[0]
    return {"struck yoke": "struck yoke", "lost": "left the sensor range", "tripped": "tripped"}.get(head, head)


def _bound_by(failure: str | None, fail_t: float, t0: float, speed_t: float, angle_t: float) -> str:
    own = "rest band"
    if failure is not None:
        if failure.startswith("struck"):
            own = "gap room"
        elif failure.startswith("lost") or "gap left" in failure:
            own = "sensor range"
        elif "saturated" in failure:
            own = "angle range"
        else:
            own = "divergence"
    end = fail_t if math.isfinite(fail_t) else math.inf
    cands = [(t, name) for t, name in ((speed_t, "speed limit"), (angle_t, "angle range"))
             if math.isfinite(t) and t >= t0 - 1e-12 and t <= end]
    return min(cands)[1] if cands else own


@dataclass
class Envelope:
    """Survival envelope of ``designs`` designs: one entry per (design, kind, ball, sign) case.

    ``max_magnitude`` (designs, cases) [SI: m, N, N·s] is the largest magnitude survived (0 when the
    smallest tried failed; inf when the largest tried survived); ``failing_magnitude`` the smallest
    failing one. ``cases[i] = (kind, ball, sign)``. A design that loses a ball at rest, with no
    disturbance, is not bisected: ``fails_at_rest``, both magnitudes 0 and the mode :data:`FAILS_AT_REST`.
    """

    rig: Rig
    cases: list
    max_magnitude: np.ndarray
    failing_magnitude: np.ndarray
    failure_mode: list          # [design][case]
    bound_by: list
    rest: list                  # per design: rest_metrics dict
    tolerance: float
    duration_s: float
    step_time_s: float
    phases: int = 1
    substeps: int = SUBSTEPS
    rounds: int = 0
    trials_simulated: int = 0
    trial_seconds: float = 0.0
    wall_time_s: float = 0.0
    converged: np.ndarray | None = None       # (designs, cases): bracket within tolerance and checked below
    predicted: np.ndarray | None = None       # (designs, cases) linear prediction
    predicted_bound_by: list | None = None
    extras: dict = field(default_factory=dict)
    fails_at_rest: np.ndarray | None = None   # (designs,): loses a ball with no disturbance; every magnitude 0
    plants: tuple | None = None               # the labels of the plant set (None: the nominal rig only)
    worst_plant: list | None = None           # [design][case]: the plant whose limit is the case's
    per_plant_max_magnitude: np.ndarray | None = None     # (designs, plants, cases)

    def entries(self, design: int = 0) -> list[dict]:
        out = []
        for i, (kind, ball, sign) in enumerate(self.cases):
            mm = float(self.max_magnitude[design, i])
            e = {"kind": kind, "ball": self.rig.ball_names[ball], "sign": "+" if sign > 0 else "-",
                 "max_magnitude": mm if math.isfinite(mm) else None, "unit": UNITS[kind],
                 "failing_magnitude": _f(self.failing_magnitude[design, i]),
                 "failure_mode": self.failure_mode[design][i], "bound_by": self.bound_by[design][i],
                 "converged": self.converged is not None and bool(self.converged[design, i]),
                 "fails_at_rest": bool(self.fails_at_rest is not None and self.fails_at_rest[design])}
            if self.worst_plant is not None:
                e["worst_plant"] = self.worst_plant[design][i]
            if self.predicted is not None:
                e["predicted_max_magnitude"] = _f(self.predicted[design, i])
                e["predicted_bound_by"] = (None if self.predicted_bound_by is None
                                           else self.predicted_bound_by[design][i])
            out.append(e)
        return out

    def worst(self, design: int = 0) -> dict:
        """Per kind, the entry with the smallest ``max_magnitude``."""
        out: dict = {}
        for e, mm in zip(self.entries(design), self.max_magnitude[design]):
            k = e["kind"]
            if k not in out or mm < out[k][1]:
                out[k] = (e, mm)
        return {k: v[0] for k, v in out.items()}

    def worst_magnitudes(self, kinds: Sequence[str] | None = None) -> np.ndarray:
        """(designs, kinds) smallest ``max_magnitude`` per kind: the objective of a survival search."""
        kinds = kinds or list(dict.fromkeys(c[0] for c in self.cases))
        cols = [[i for i, c in enumerate(self.cases) if c[0] == k] for k in kinds]
        return np.stack([self.max_magnitude[:, c].min(axis=1) for c in cols], axis=1)


#: the failure mode of every case of a design that loses a ball at rest (the envelope is not bisected)
FAILS_AT_REST = "fails at rest (no disturbance)"


def _worst_rest_of(rests: list) -> dict:
    """One rest record over plants: the largest jitter and angle noise of each ball, levitated on every plant."""
    if len(rests) == 1:
        return rests[0]
    out = dict(rests[0])
    for key in ("rest_jitter_m", "rest_jitter_median_m"):
        out[key] = {n: max(r[key][n] for r in rests) for n in rests[0][key]}
    for key in ("angle_noise_rms_rad", "angle_noise_peak_to_peak_rad"):
        out[key] = max(r[key] for r in rests)
    out["levitated"] = all(r["levitated"] for r in rests)
    out["plants"] = len(rests)
    return out


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _check_count(value, source: str, key: str, most: int = 64) -> int:
    """An integer in [1, most] (2.5 is not), else one line naming ``source`` and ``key``."""
    try:
        n = int(value)
    except (TypeError, ValueError, OverflowError):
        n = None
    if n is None or n != value or not 1 <= n <= most:
        raise SurvivalInputError(source, key, f"must be an integer in [1, {most}]", value)
    return n


def check_phases(phases, source: str = "--phases") -> int:
    return _check_count(phases, source, "phases")


def check_substeps(substeps, source: str = "--substeps") -> int:
    return _check_count(substeps, source, "substeps")


def _round_magnitudes(rnd: int, lo, hi, verified, dead, guess, points: int, tolerance: float, n_check: int):
    """The magnitudes of one round of the envelope's search, ``[(unit, case, magnitudes)]``, and which cases are
    being checked below their converged limit: round 1 tries guess·2^(−3 … 4); then grow ×2^points or shrink, then
    multi-section; a converged limit checks the magnitudes just below it (the limit cycle of the quantised loop
    makes survival non-monotone near the edge)."""
    todo = []
    checking = np.zeros(lo.shape, bool)
    for d in np.flatnonzero(~dead):
        for c in range(lo.shape[1]):
            l, h = lo[d, c], hi[d, c]
            if rnd == 0:
                mags = guess[c] * 2.0 ** np.arange(-3, points - 3)
            elif math.isinf(h):
                mags = l * 2.0 ** np.arange(1, points + 1)
            elif l == 0:
                mags = h * 2.0 ** -np.arange(1, points + 1)
            elif h / l > 1 + tolerance:
                mags = l * (h / l) ** (np.arange(1, points + 1) / (points + 1))
            elif not verified[d, c]:
                mags = l * (1 - tolerance) ** np.arange(1, n_check + 1)
                checking[d, c] = True
            else:
                continue
            todo.append((d, c, mags))
    return todo, checking


#: trial-runs an envelope simulates per case (kind, ball, sign) and phase, for its whole bisection: the figure that
#: sizes a run before it starts (measured: bench_survive.py's envelope, 5236 trial-seconds for 16 cases at 4
#: phases, 2 % tolerance)
TYPICAL_RUNS_PER_CASE_PHASE = 82


def _within(progress, rnd: int, max_rounds: int, open_cases: int):
    """The envelope's ``progress`` inside round ``rnd``'s batch: ``progress(rnd, max_rounds, open_cases, x)``."""
    if progress is None:
        return None
    return lambda x: progress(rnd, max_rounds, open_cases, x)


def survival_envelope(rig: Rig, designs_or_gains, kinds: Sequence[str] = SURVIVAL_KINDS, tolerance: float = 0.02, *,
                      balls: Sequence[int] | None = None, signs: Sequence[int] = (1, -1), duration_s: float = 1.0,
                      step_time_s: float = 0.1, derivative_filter_s=None, config=None, points: int = 8,
                      check_below: float = 0.5, max_rounds: int = 16, predict: bool = True,
                      phases: int = PHASES, substeps: int = SUBSTEPS, plants=None, integral_gains=None,
                      progress=None) -> Envelope:
    """The survival envelope of one design or many (see the module docstring).

    Parameters
    ----------
    rig : Rig
        The parameter file; it needs servo, controller and sensor sections.
    designs_or_gains : Gains, list of Gains or ndarray (designs, 2N)
        Gain vectors kp1, kd1, kp2, kd2, … [rad/m, rad·s/m].
    kinds : sequence of str
        Disturbance kinds: "sensor", "reference" (offset steps [m]), "force" [N], "impulse" [N·s].
    tolerance : float
        Relative tolerance of each limit, in (0, 1).
    balls, signs : sequence of int, optional
        The balls (file order; default all) and the signs (+1 up, −1 down) disturbed.
    duration_s, step_time_s : float
        Simulated time of each run and time of the disturbance [s]; the last 10 % is the rest window.
    derivative_filter_s : float or sequence of float, optional
        None (the file's τ) or one τ per design [s].
    config : ControllerConfig, optional
        The shared discrete controller (default: built from the parameter file; an exported
        controller file's config runs that file).
    phases : int
        Quantisation phases each magnitude is tried at; it counts as survived only when every phase
        survives (module docstring, "Phases"). 1: phase 0 only.
    plants : PlantSet, optional
        The rigs each design is judged on (:func:`tuner.sim.batch.plant_set`: the nominal, the box's vertices,
        seeded draws); default the nominal rig. Each case's limit is the worst over the plants
        (``worst_plant`` names it; ``per_plant_max_magnitude`` (designs, plants, cases) holds every plant's), the
        rest record the largest jitter over them, and a design that fails at rest on any plant is
        ``fails_at_rest``.
    integral_gains : ndarray (designs, N), optional
        The ``pid`` structure's integral gains ki_j [rad/(m·s)] per design (None: the rig's own, if any).
    substeps : int
        RK4 integration steps per controller sample (default 2, as ``tuner simulate``). Near the edge
        the outcome of a run changes with it (module docstring, "Phases"): compare two values to see
        how far a limit is a property of the rig rather than of the integration.
    progress : callable, optional
        ``progress(round, max_rounds, open_cases[, fraction])`` before each round's batch, and inside a long one.

    Returns
    -------
    Envelope
        Per kind, ball and sign the largest magnitude survived (SI units of the kind), its failure
        mode, what bounds it and the linear prediction; ``worst`` per kind; the rest jitter [m].

    Raises
    ------
    SurvivalInputError
        An unknown kind, a tolerance outside (0, 1), or a file without servo, controller or sensor.
    """
    import time

    from .simulate import controller_config
    kinds, tolerance = check_kinds(kinds, "api"), check_tolerance(tolerance, "api")
    phases = check_phases(phases, "api")
    substeps = check_substeps(substeps, "api")
    require_sections(rig)
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise SurvivalInputError("--duration", "duration", "must be > 0 s", duration_s)
    if not (math.isfinite(step_time_s) and 0 <= step_time_s < 0.9 * duration_s):
        raise SurvivalInputError("api", "step_time_s", "must be in [0, 0.9·duration) (before the rest window)",
                                 step_time_s)
    t_start = time.perf_counter()
    if derivative_filter_s is None and config is not None:
        derivative_filter_s = config.derivative_filter_s        # an exported controller runs its own τ
    kp, kd, tau = _designs(rig, designs_or_gains, derivative_filter_s)
    if config is None:
        config = controller_config(rig, Gains(kp=tuple(kp[0]), kd=tuple(kd[0])))
    from .batch import run_batch
    D = kp.shape[0]
    P = 1 if plants is None else plants.size
    U = D * P                  # the search runs on units: design d on plant p is unit d·P + p
    unit_design, unit_plant = np.repeat(np.arange(D), P), np.tile(np.arange(P), D)
    kpU, kdU, tauU = kp[unit_design], kd[unit_design], tau[unit_design]
    kiU = None if integral_gains is None else np.atleast_2d(np.asarray(integral_gains, float))[unit_design]
    balls = list(range(rig.n_balls)) if balls is None else list(balls)
    cases = [(k, j, s) for k in kinds for j in balls for s in signs]
    C = len(cases)
    guess = np.array([first_guess(rig, k, j) for k, j, _ in cases])
    lo = np.zeros((U, C))
    hi = np.full((U, C), np.inf)
    mode: list[list[str | None]] = [[None] * C for _ in range(U)]
    bound: list[list[str | None]] = [[None] * C for _ in range(U)]
    # round 1 tries guess·2^(−3 … 4); then grow ×2^points or shrink, then multi-section
    if not (0 < check_below < 1):
        raise SurvivalInputError("api", "check_below", "must be in (0, 1)", check_below)
    n_check = max(1, math.ceil(math.log(check_below) / math.log(1 - tolerance)))
    survived: list[list[list[float]]] = [[[] for _ in range(C)] for _ in range(U)]
    verified = np.zeros((U, C), bool)
    rest, jit = list[dict](), None      # per unit: its rest metrics and jitter (from the first round)
    dead = np.zeros(U, bool)        # units that do not levitate at rest: no magnitude means anything for them
    rounds = trials = 0
    for rnd in range(max_rounds):
        hi_before = hi.copy()
        todo, checking = _round_magnitudes(rnd, lo, hi, verified, dead, guess, points, tolerance, n_check)
        if not todo:
            break
        if progress is not None:
            progress(rnd + 1, max_rounds, len(todo))
        runs, owner = [], []
        for d, c, mags in todo:
            kind, j, s = cases[c]
            for mval in mags:
                owner.append((d, c, float(mval)))
                runs.append((d, kind, j, s * float(mval)))
        bt = run_batch(rig, config, kpU, kdU, tauU, runs, plants, ki=kiU, phases=phases, step_time_s=step_time_s,
                       duration_s=duration_s, substeps=substeps, jitter=jit, design_plant=unit_plant,
                       progress=_within(progress, rnd + 1, max_rounds, len(todo)))
        r = bt.result
        rounds += 1
        trials += bt.trials
        if not rest:                # the rest trials of every unit ran in the first round
            rest, jit = [x[0] for x in bt.rest_runs], bt.jitter
        for (d, c, mval), run, idx in zip(owner, bt.survived[:, 0, :], bt.trial[:, 0, :]):
            i = int(idx[int(np.argmin(run))])         # the first failing phase (or phase 0)
            if run.all():
                survived[d][c].append(mval)
            elif mval < hi[d, c]:
                hi[d, c] = mval
                mode[d][c] = _mode(r.failure[i])
                bound[d][c] = _bound_by(r.failure[i], float(r.failure_time_s[i]), step_time_s,
                                        float(r.extras["first_speed_limit_s"][i]),
                                        float(np.fmin(r.extras["first_angle_limit_s"][i],
                                                      r.extras["first_command_limit_s"][i])))
        # lo: the largest survived magnitude below the smallest failing one (a survival above a
        # failure, where the response is not monotone in the magnitude, is not counted)
        for d in range(U):
            for c in range(C):
                below = [x for x in survived[d][c] if x < hi[d, c]]
                lo[d, c] = max(below) if below else 0.0
        if rnd == 0:        # the rest trials (no disturbance) judged by the rule every disturbed run is judged by
            dead = ~bt.rest_passed[:, 0]
            for d in np.flatnonzero(dead):
                lo[d], hi[d], verified[d] = 0.0, 0.0, True
                mode[d], bound[d] = [FAILS_AT_REST] * C, [None] * C
        verified |= checking & (hi == hi_before)
    maxm_u = np.where(np.isinf(hi), np.inf, lo)
    conv_u = verified & (hi <= lo * (1 + tolerance))
    # per design and case: the worst plant (the smallest survived magnitude; the first such plant)
    worst_p = maxm_u.reshape(D, P, C).argmin(axis=1)                      # (D, C)
    pick = np.arange(D)[:, None] * P + worst_p                             # the unit of each (design, case)
    maxm = np.take_along_axis(maxm_u.reshape(D, P, C), worst_p[:, None, :], axis=1)[:, 0, :]
    env = Envelope(rig=rig, cases=cases, max_magnitude=maxm,
                   failing_magnitude=np.take_along_axis(hi.reshape(D, P, C), worst_p[:, None, :], axis=1)[:, 0, :],
                   failure_mode=[[mode[pick[d, c]][c] for c in range(C)] for d in range(D)],
                   bound_by=[[bound[pick[d, c]][c] for c in range(C)] for d in range(D)],
                   rest=[_worst_rest_of(rest[d * P:(d + 1) * P]) for d in range(D)],
                   converged=np.take_along_axis(conv_u.reshape(D, P, C), worst_p[:, None, :], axis=1)[:, 0, :],
                   tolerance=tolerance,
                   duration_s=duration_s, step_time_s=step_time_s,
                   rounds=rounds, trials_simulated=trials, trial_seconds=trials * duration_s, phases=phases,
                   substeps=substeps, fails_at_rest=np.asarray(dead.reshape(D, P).any(axis=1)))
    if plants is not None:
        env.plants = plants.labels
        env.worst_plant = [[plants.labels[worst_p[d, c]] for c in range(C)] for d in range(D)]
        env.per_plant_max_magnitude = maxm_u.reshape(D, P, C)
    if predict and kiU is None and config.integral_gains_rad_per_m_s is None:   # the linear prediction is the PD law's
        pred = np.zeros((D, C))
        pb = [[None] * C for _ in range(D)]
        for d in range(D):
            lp = linear_peaks(rig, Gains(kp=tuple(kp[d]), kd=tuple(kd[d])), derivative_filter_s=float(tau[d]),
                              kinds=kinds, config=config)
            for c, (kind, j, s) in enumerate(cases):
                e = lp[(kind, j, s)]
                pred[d, c] = e["predicted_max_magnitude"]
                pb[d][c] = e["bound_by"]
        env.predicted, env.predicted_bound_by = pred, pb
    env.wall_time_s = time.perf_counter() - t_start
    return env


# ---------------------------------------------------------------- linear predictors
def _sampled_loop(rig: Rig, gains: Gains, tau: float, config):
    """Exact ZOH discretisation of balls + servo; the discrete PD law with its filter and delay closed around it.

    Returns (Phi, G_dist, out) with the loop state w = [x (plant+servo), v (filter), zm_prev, pending, ρ]
    (ρ: the reference prefilter's output of the previous sample, ``reference_filter_s``):
    ``w[k+1] = Phi w[k] + G · d`` for a constant disturbance d = [n (N), r (N), f (N)] held from k = 0.
    """
    from ..model.discrete import sampled_plant

    lin = linearise(operating_point(rig))
    N = rig.n_balls
    n = 2 * N
    nx = n + 2
    m = np.array([b.mass_kg for b in rig.balls])
    T = config.sample_time_s
    # the sampled plant of the discrete model, inputs: θ_ref, forces f_j
    Ad, Bd, Cz = sampled_plant(lin, T, forces=True)
    kp, kd = np.asarray(gains.kp, float), np.asarray(gains.kd, float)
    delay = config.computation_delay_samples
    a_f, b_f = tau / (tau + T), 1.0 / (tau + T)
    tau_r = config.reference_filter_s
    a_r, b_r = tau_r / (tau_r + T), T / (tau_r + T)      # ρ[k] = a_r ρ[k−1] + b_r r (τ_r = 0: ρ = r)
    # w = [x (nx), v (N), zp (N), p (1), ρ (N)]; zm[k] = Cz x[k] + n
    nw = nx + 3 * N + 1
    Phi = np.zeros((nw, nw))
    G = np.zeros((nw, 3 * N))
    ix, iv, iz, ip = slice(0, nx), slice(nx, nx + N), slice(nx + N, nx + 2 * N), nx + 2 * N
    ir = slice(nx + 2 * N + 1, nx + 3 * N + 1)
    # v[k] = a_f v[k-1] + b_f (zm[k] − zp)   (zp = zm[k−1])
    Vx = b_f * Cz                     # coefficient of x[k]
    Vv = a_f * np.eye(N)
    Vz = -b_f * np.eye(N)
    Vn = b_f * np.eye(N)
    # u[k] = −kp·(zm − ρ[k]) − kd·v[k], ρ[k] = a_r ρ[k−1] + b_r r
    Ux = -(kp @ Cz) - kd @ Vx
    Uv = -kd @ Vv
    Uz = -kd @ Vz
    Un = -kp - kd @ Vn
    Ur = kp
    # applied command: delay ? p : u[k]
    Bth = Bd[:, :1]
    Bf = Bd[:, 1:]
    # x[k+1] = Ad x + Bth·applied + Bf f
    Phi[ix, ix] = Ad
    if delay:
        Phi[ix, ip] = Bth[:, 0]
        Phi[ip, ix] = Ux
        Phi[ip, iv] = Uv
        Phi[ip, iz] = Uz
        Phi[ip, ir] = a_r * Ur
        G[ip, :N] = Un
        G[ip, N:2 * N] = b_r * Ur
    else:
        Phi[ix, ix] += Bth @ Ux[None, :]
        Phi[ix, iv] = Bth @ Uv[None, :]
        Phi[ix, iz] = Bth @ Uz[None, :]
        Phi[ix, ir] = Bth @ (a_r * Ur)[None, :]
        G[ix, :N] = Bth @ Un[None, :]
        G[ix, N:2 * N] = Bth @ (b_r * Ur)[None, :]
    G[ix, 2 * N:] = Bf
    Phi[iv, ix] = Vx
    Phi[iv, iv] = Vv
    Phi[iv, iz] = Vz
    G[iv, :N] = Vn
    Phi[iz, ix] = Cz
    G[iz, :N] = np.eye(N)
    Phi[ir, ir] = a_r * np.eye(N)
    G[ir, N:2 * N] = b_r * np.eye(N)
    # outputs at sample k: z, Δθ, Δθ̇ (= Cs' x + D·applied), applied command
    Cth = np.zeros(nx)
    Cth[n] = 1.0
    servo = require_sections(rig).servo
    Cw = np.zeros(nx)       # the speed: the servo's state either way; with derivative on the error, plus D·applied
    Cw[n + 1] = 1.0
    Dw = servo.kd3_N_m_s_per_rad / servo.inertia_kg_m2 if servo.derivative_on == "error" else 0.0
    return dict(Phi=Phi, G=G, nx=nx, N=N, Cz=Cz, Cth=Cth, Cw=Cw, Dw=Dw, Ux=Ux, Uv=Uv, Uz=Uz, Un=Un, Ur=Ur,
                Vx=Vx, Vv=Vv, Vz=Vz, Vn=Vn, ip=ip, iv=iv, iz=iz, ir=ir, a_r=a_r, b_r=b_r, delay=delay, m=m)


def linear_peaks(rig: Rig, gains: Gains, *, derivative_filter_s: float | None = None,
                 kinds: Sequence[str] = SURVIVAL_KINDS, duration_s: float = 1.0, config=None) -> dict:
    """Per unit disturbance (kind, ball, sign): peaks of the sampled linear closed loop and the predicted limit.

    The loop is the exact zero-order-hold discretisation of balls and servo (scipy's
    ``cont2discrete``) with the discrete PD law of :mod:`tuner.rigside.controller` (filter, delay) closed
    around it; no quantisation, no limits. Peaks are taken at the samples (the servo speed just after
    each command update, including the jump kd3/J·Δθ_ref of a derivative on the error). For sign s and
    magnitude M each response scales by s·M; the predicted survivable magnitude is the smallest ratio
    room/peak over: the gap room to the yoke (z_j < d_j0), the sensor range (the measured gap
    d_j0 − z_j − n_j within the range), the speed limit and the angle range (of the magnet angle).
    """
    from .simulate import controller_config
    kinds = check_kinds(kinds, "api")
    sections = require_sections(rig)
    if config is None:
        config = controller_config(rig, gains)
    tau = config.derivative_filter_s if derivative_filter_s is None else float(derivative_filter_s)
    L = _sampled_loop(rig, gains, tau, config)
    N, nx = L["N"], L["nx"]
    nw = L["Phi"].shape[0]
    cols = [(k, j) for k in kinds for j in range(N)]
    W = np.zeros((nw, len(cols)))
    Dv = np.zeros((3 * N, len(cols)))     # constant disturbance per column
    nv = np.zeros((N, len(cols)))
    for c, (k, j) in enumerate(cols):
        if k == "sensor":
            Dv[j, c] = 1.0
            nv[j, c] = 1.0
        elif k == "reference":
            Dv[N + j, c] = 1.0
        elif k == "force":
            Dv[2 * N + j, c] = 1.0
        else:
            W[2 * j + 1, c] = 1.0 / L["m"][j]     # impulse: the momentum change at k = 0
    GD = L["G"] @ Dv
    Phi = L["Phi"]
    n_steps = int(round(duration_s / config.sample_time_s))
    pk = {name: (np.zeros((N, len(cols))), np.zeros((N, len(cols)))) for name in ("z", "meas")}
    pk_th = [np.zeros(len(cols)), np.zeros(len(cols))]
    pk_w = np.zeros(len(cols))
    iv, iz, ip, ir = L["iv"], L["iz"], L["ip"], L["ir"]
    for _ in range(n_steps):
        x = W[:nx]
        z = L["Cz"] @ x
        zm = z + nv
        th = L["Cth"] @ x
        if L["delay"]:
            applied = W[ip]
        else:
            applied = (L["Ux"] @ x + L["Uv"] @ W[iv] + L["Uz"] @ W[iz] + L["Un"] @ nv
                       + L["Ur"] @ (L["a_r"] * W[ir] + L["b_r"] * Dv[N:2 * N]))
        w = L["Cw"] @ x + L["Dw"] * applied
        for arr, val in ((pk["z"], z), (pk["meas"], zm)):
            np.maximum(arr[0], val, out=arr[0])
            np.maximum(arr[1], -val, out=arr[1])
        np.maximum(pk_th[0], th, out=pk_th[0])
        np.maximum(pk_th[1], -th, out=pk_th[1])
        np.maximum(pk_w, np.abs(w), out=pk_w)
        W = Phi @ W + GD
    z_end = L["Cz"] @ W[:nx]
    d0 = np.asarray(config.setpoint_gaps_m, float)
    s_lo, s_hi = sections.sensor.range_m
    wmax = sections.servo.max_speed_rad_s or math.inf
    th_lo, th_hi = config.angle_limits_rad
    th0 = config.theta0_rad
    out = {}
    for c, (k, j) in enumerate(cols):
        for s in (1, -1):
            up, dn = (0, 1) if s > 0 else (1, 0)
            rooms = []
            for b in range(N):
                rooms.append(("gap room", d0[b] / pk["z"][up][b, c] if pk["z"][up][b, c] > 0 else math.inf))
                # measured gap d0 − zm must stay ≥ s_lo (zm up) and ≤ s_hi (zm down)
                rooms.append(("sensor range", (d0[b] - max(s_lo, 0.0)) / pk["meas"][up][b, c]
                              if pk["meas"][up][b, c] > 0 else math.inf))
                rooms.append(("sensor range", (s_hi - d0[b]) / pk["meas"][dn][b, c]
                              if pk["meas"][dn][b, c] > 0 else math.inf))
            rooms.append(("speed limit", wmax / pk_w[c] if pk_w[c] > 0 else math.inf))
            rooms.append(("angle range", (th_hi - th0) / pk_th[up][c] if pk_th[up][c] > 0 else math.inf))
            rooms.append(("angle range", (th0 - th_lo) / pk_th[dn][c] if pk_th[dn][c] > 0 else math.inf))
            name, val = min(rooms, key=lambda r: r[1])
            out[(k, j, s)] = {"peak_displacement_m_per_unit": {rig.ball_names[b]: float(max(pk["z"][0][b, c],
                                                                                           pk["z"][1][b, c]))
                                                               for b in range(N)},
                              "final_displacement_m_per_unit": {rig.ball_names[b]: float(z_end[b, c])
                                                                for b in range(N)},
                              "peak_angle_rad_per_unit": float(max(pk_th[0][c], pk_th[1][c])),
                              "peak_speed_rad_s_per_unit": float(pk_w[c]),
                              "predicted_max_magnitude": float(val), "bound_by": name}
    return out


# ---------------------------------------------------------------- the file's acceptance check
def spec_runs(rig: Rig, design: int = 0) -> tuple[list, list]:
    """The disturbed runs of ``tuning.disturbances`` ((design, kind, ball, signed magnitude), each on each ball for
    ``each``, both signs) and their labels."""
    runs, labels = [], []
    for dist in rig.tuning.disturbances:
        for j in (range(rig.n_balls) if dist.ball == "each" else [rig.ball_names.index(dist.ball)]):
            for s in (1, -1):
                runs.append((design, dist.kind, j, s * dist.magnitude))
                labels.append(f"{dist.kind} {'+' if s > 0 else '-'}{dist.magnitude:g} {UNITS[dist.kind]} on "
                              f"{rig.ball_names[j]}")
    return runs, labels


def spec_trial_seconds(rig: Rig, rigs: int, phases: int, duration_s: float) -> float:
    """Simulated trial-seconds of the acceptance check on ``rigs`` plants: each plant's rest trials and every
    disturbed run of :func:`spec_runs` at ``phases`` phases, ``duration_s`` each (``validate --spec``'s size)."""
    return rigs * (REST_TRIALS + len(spec_runs(rig)[0]) * phases) * duration_s


def check_disturbance_spec(rig: Rig, gains: Gains, *, config=None, duration_s: float = 1.0,
                           step_time_s: float = 0.1, phases: int = PHASES, substeps: int = SUBSTEPS,
                           plants=None, progress=None) -> dict:
    """The acceptance check of ``tuning.disturbances`` / ``tuning.max_rest_jitter_m`` (one vectorised batch,
    :func:`tuner.sim.batch.run_batch`, which calls ``progress(fraction)`` as a long one advances).

    On each plant of ``plants`` (a :class:`tuner.sim.batch.PlantSet`; default the nominal rig): the
    REST_TRIALS rest trials, then each disturbance (on each ball for ``each``) with each sign at
    ``step_time_s``, each at ``phases`` quantisation phases (:func:`phased`). Passes when every disturbed run
    survives at every phase on every plant (module docstring), every plant levitates at rest and, with
    ``max_rest_jitter_m``, every ball's rest jitter on every plant is within the bound. ``substeps``: RK4 steps
    per controller sample. With more than one plant, ``per_plant`` says which plants fail and why.
    """
    from .batch import run_batch
    from .simulate import controller_config
    require_sections(rig)
    phases = check_phases(phases, "api")
    substeps = check_substeps(substeps, "api")
    spec = rig.tuning.disturbances
    if config is None:
        config = controller_config(rig, gains)
    runs, labels = spec_runs(rig)
    kp = np.asarray(gains.kp, float)[None, :]
    kd = np.asarray(gains.kd, float)[None, :]
    tau = np.array([config.derivative_filter_s])
    b = run_batch(rig, config, kp, kd, tau, runs, plants, phases=phases, step_time_s=step_time_s,
                  duration_s=duration_s, substeps=substeps, progress=progress)
    r = b.result
    P = b.jitter.shape[1]
    names = plants.labels if plants is not None else ("nominal",)
    bound = rig.tuning.max_rest_jitter_m
    per_plant: list[dict[str, Any]] = []
    for p in range(P):
        rest = b.rest_runs[0][p]
        fails: list[str] = []
        if not rest["levitated"]:
            fails.append("at rest: " + next((r.failure[i] for i in range(p * REST_TRIALS, (p + 1) * REST_TRIALS)
                                             if r.failure[i]), "lost"))
        for i, lab in enumerate(labels):
            for q in range(phases):
                if not b.survived[i, p, q]:
                    t = b.trial[i, p, q]
                    fails.append(f"{lab}" + (f" (phase {q}/{phases})" if phases > 1 else "") + ": "
                                 + (_mode(r.failure[t]) if r.failure[t] else "still moving at the end"))
        if bound is not None:
            for n, v in rest["rest_jitter_m"].items():
                if v > bound:
                    fails.append(f"rest jitter of {n} {v:.3g} m exceeds max_rest_jitter_m {bound:g} m")
        per_plant.append({"plant": names[p], "passed": not fails, "failures": fails})
    failures = [f if P == 1 else f"{pp['plant']}: {f}" for pp in per_plant for f in pp["failures"]]
    rest = _worst_rest_of(b.rest_runs[0])          # over the plants: the largest jitter, levitated on every one
    n_dist = len(labels) * phases
    rest_ok = [r_p["levitated"] and (bound is None or max(r_p["rest_jitter_m"].values()) <= bound)
               for r_p in b.rest_runs[0][:P]]
    out = {"ran": True, "passed": not failures, "failures": failures, "step_m": None, "duration_s": duration_s,
           "runs": (n_dist + 1) * P, "runs_passed": int(np.sum(b.survived)) + int(np.sum(rest_ok)),
           "disturbed_runs_failed": int(n_dist * P - np.sum(b.survived)),
           "spec": [{"kind": d.kind, "ball": d.ball, "magnitude": d.magnitude, "unit": UNITS[d.kind]} for d in spec],
           "max_rest_jitter_m": bound, "rest": rest,
           "phases": phases,
           "test": f"the parameter file's tuning.disturbances ({n_dist} disturbed runs, each sign, "
                   f"{phases} quantisation phase{'s' if phases > 1 else ''}, at "
                   f"{step_time_s:g} s of {duration_s:g} s) and rest"
                   + f" ({REST_TRIALS} runs)" + (f" with rest jitter <= {bound:g} m" if bound is not None else "")
                   + (f", on each of {P} plants" if P > 1 else ""),
           "max_angle_excursion_rad": float(np.max(r.max_angle_excursion_rad)),
           "max_displacement_m": float(np.max(r.max_displacement_m))}
    if P > 1:
        out["plants"] = P
        out["plants_passed"] = sum(pp["passed"] for pp in per_plant)
        out["per_plant"] = per_plant
    return out
