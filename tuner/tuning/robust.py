"""The survive search for the rig as built: a training set grown by an adversary, a held-out certificate.

``tuning.robust_rigs: N`` (``tune --robust-rigs N``) turns ``--objective survive`` into its robust mode. The
score of a design is then the worst over a **training set** of plants (:func:`tuner.tuning.survive.solve_survive`
with ``plants``), grown as scenario methods grow theirs:

1. the training set starts with the nominal rig;
2. a round of the search (CMA-ES, :data:`ROUND_GENERATIONS` generations; the first round from the NLP starts,
   the later ones from the previous round's best designs) finds the best design on the training set;
3. the **adversary** judges that design on a **pool** — every distinct vertex of the uncertainty box and
   N seeded draws from it (seed ``POOL_SEED_OFFSET + seed``) — by the file's acceptance check
   (``tuning.disturbances`` at every quantisation phase, and rest: :func:`tuner.sim.survival.check_disturbance_spec`);
   the plants it fails worst (most failed runs; a ball lost at rest counts as every run failed) join the training
   set, :data:`ADD_PER_ROUND` a round;
4. until the pool holds no failure, or the generation budget (``--generations``, default 120 in all) or the time
   limit is spent. The best designs of the last round are then verified on the final training set as the
   nominal search verifies its winner (full envelope at every integration step of ``VERIFY_SUBSTEPS``).

The winner is **certified** on ``tuning.certificate_rigs`` (default 299) fresh draws that neither the search nor
the adversary saw (seed ``CERTIFICATE_SEED_OFFSET + seed``), by the same acceptance check: the count, its
Clopper–Pearson interval and, when every rig passes, the scenario statement (:mod:`tuner.sim.certificate`;
299 passes: P(fail) ≤ 1 % at 95 % confidence). The result is ``optimal`` only then; a winner that some
certificate rig fails is ``no_solution_found`` with the certificate, the failing rigs and the design as the
best point.

Before any search the start-up bound (:mod:`tuner.analysis.startup`, any command) screens the pool: a rig that
no controller can lift from the setpoints makes a certificate of the box unreachable for every design (a proof for
the linearised lift law), and the run ends at once with ``no_solution_found`` naming those rigs — the box must
shrink first, by calibration (``docs/calibration.md``).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import TunerInputError
from ..model.closed_loop import Gains
from ..model.plants import PlantSet, box_vertices, concat_sets, plant_set, sample_uncertainty
from .problem import TuningProblem

__all__ = ["solve_robust", "pool_set", "judge", "certify", "unique_vertices", "export_record", "ROUND_GENERATIONS",
           "ADD_PER_ROUND", "POOL_SEED_OFFSET", "CERTIFICATE_SEED_OFFSET", "DEFAULT_GENERATIONS"]

#: CMA-ES generations of one round of the search
ROUND_GENERATIONS = 24
#: generations in all when the problem states no budget
DEFAULT_GENERATIONS = 120
#: plants the adversary adds to the training set per round (its worst failures)
ADD_PER_ROUND = 2
#: the pool's draws and the certificate's draws use these seeds plus the problem's seed: never the same rigs
POOL_SEED_OFFSET = 1_000_003
CERTIFICATE_SEED_OFFSET = 2_000_003
#: quantisation phases of the adversary's and the certificate's acceptance check
PHASES = 4


def unique_vertices(rig) -> PlantSet:
    """The distinct vertices of the uncertainty box (a factor with no tolerance gives each vertex twice)."""
    V = box_vertices(rig)
    rows = np.column_stack([V.mass_kg, V.force_constant_N_m2, V.gap_compensation_m, V.theta_offset_rad])
    _, first = np.unique(rows, axis=0, return_index=True)
    idx = np.sort(first)
    return PlantSet(V.take(idx), tuple(f"vertex {i}" for i in idx))


def pool_set(rig, draws: int, seed: int) -> PlantSet:
    """The adversary's pool: the box's distinct vertices and ``draws`` draws (seed ``POOL_SEED_OFFSET + seed``)."""
    pool = unique_vertices(rig)
    if draws:
        s = POOL_SEED_OFFSET + seed
        pool = concat_sets(pool, PlantSet(sample_uncertainty(rig, draws, s),
                                      tuple(f"draw {i} (seed {s})" for i in range(draws))))
    return pool


def judge(rig, gains, tau: float, plants: PlantSet, phases: int = PHASES, ki=None) -> list[dict]:
    """Per plant, the file's acceptance check of the design (gains, τ, the pid structure's integral gains ``ki``):
    ``passed``, ``failures`` (texts) and ``failed_runs`` (the disturbed runs failed; every run when a ball is lost
    at rest)."""
    from ..sim.survival import check_disturbance_spec, spec_runs
    from .survive import design_rig
    res = check_disturbance_spec(design_rig(rig, tau, ki), gains, phases=phases, plants=plants)
    per = res.get("per_plant") or [{"plant": plants.labels[0], "passed": res["passed"], "failures": res["failures"]}]
    runs = len(spec_runs(rig)[0]) * phases
    for p in per:
        lost = any(f.startswith("at rest") for f in p["failures"])
        p["failed_runs"] = runs + 1 if lost else len(p["failures"])
    return per


def certify(rig, gains, tau: float, rigs: int, seed: int, phases: int = PHASES, ki=None) -> dict:
    """The held-out certificate: the acceptance check on ``rigs`` fresh draws (seed ``CERTIFICATE_SEED_OFFSET +
    seed``); :func:`tuner.sim.certificate.certificate` of the count, with the seed and the first failures."""
    from ..sim.certificate import certificate
    s = CERTIFICATE_SEED_OFFSET + seed
    ps = plant_set(rig, draws=rigs, seed=s, nominal=False)
    per = judge(rig, gains, tau, ps, phases, ki)
    ok = [p["passed"] for p in per]
    out = certificate(int(sum(ok)), rigs)
    out.update({"seed": s, "phases": phases,
                "test": "the parameter file's tuning.disturbances at every phase, and rest",
                "first_failures": [f"{p['plant']}: {p['failures'][0]}" for p in per if p["failures"]][:5]})
    return out


def _plant_record(ps: PlantSet, i: int) -> dict:
    s = ps.sample
    return {"label": ps.labels[i], "mass_kg": s.mass_kg[i].tolist(),
            "force_constant_N_m2": s.force_constant_N_m2[i].tolist(),
            "gap_compensation_m": s.gap_compensation_m[i].tolist(), "theta_offset_rad": float(s.theta_offset_rad[i])}


def _startup_screen(rig, pool: PlantSet) -> list[int]:
    """Pool plants that no controller can lift from the setpoints (the start-up bound, any command)."""
    from ..analysis.startup import start_bound
    return [int(i) for i in np.flatnonzero(start_bound(rig, pool.sample).impossible)]


@dataclass
class _Search:
    """The state of one robust search: the training set, the warm designs of the last round and the budget."""
    problem: TuningProblem
    pool: PlantSet
    training: PlantSet
    record: dict
    total: int
    run: dict                   # solve_survive's options: constraints, fixed_filter, popsize
    nlp: Callable | None = None
    progress: Callable[[int, int], None] | None = None
    start_progress: Callable[[int, int], None] | None = None    # the first round's NLP start designs
    t0: float = field(default_factory=time.perf_counter)
    used: int = 0
    warm: list = field(default_factory=list)

    def left_s(self) -> float:
        return self.problem.time_limit_s - (time.perf_counter() - self.t0)

    def can_search(self) -> bool:
        return self.left_s() > 10 and self.total - self.used > 0

    def worst_new(self, per: list[dict]) -> tuple[list[int], list[int]]:
        """The pool plants the judged design fails, worst first, and those of them that may join the training set
        (not in it yet, :data:`ADD_PER_ROUND` at most)."""
        fails = sorted((i for i, q in enumerate(per) if not q["passed"]), key=lambda i: -per[i]["failed_runs"])
        return fails, [i for i in fails if self.pool.labels[i] not in self.training.labels][:ADD_PER_ROUND]

    def add(self, new: list[int]) -> None:
        self.training = concat_sets(self.training, self.pool.take(new))


def _rounds(sr: _Search) -> None:
    """Search rounds until the adversary finds no pool failure of the round's best design, or none it can add, or
    the budget is spent; ``sr.warm`` holds the last round's best designs."""
    from .survive import solve_survive
    rig = sr.problem.rig
    while sr.can_search():
        first = not sr.record["rounds"]
        offset = sr.used

        def round_progress(g, n, _o=offset):
            if sr.progress is not None:
                sr.progress(_o + g, sr.total)
        p = replace(sr.problem, time_limit_s=sr.left_s())
        cands, st = solve_survive(p, generations=min(ROUND_GENERATIONS, sr.total - sr.used), extra_starts=sr.warm,
                                  start_taus_s=None if first else [], nlp=sr.nlp if first else None,
                                  start_progress=sr.start_progress if first else None, progress=round_progress,
                                  plants=sr.training, search_only=True, **sr.run)
        sr.used += max(int(st.get("generations", 0)), 1)
        if not cands:
            return
        value, K, tau, ki = cands[0]
        per = judge(rig, Gains.from_vector(K), tau, sr.pool, ki=ki)
        fails, new = sr.worst_new(per)
        sr.record["rounds"].append({
            "training": list(sr.training.labels), "generations": int(st.get("generations", 0)),
            "search_value": float(value), "gains": K.tolist(), "derivative_filter_s": tau,
            "integral_gains": None if ki is None else ki.tolist(), "pool_failed": len(fails),
            "added": [sr.pool.labels[i] for i in new],
            "worst": _plant_record(sr.pool, fails[0]) | {"failures": per[fails[0]]["failures"][:3]} if fails else None})
        sr.warm = [(c[1], c[2], f"round {len(sr.record['rounds'])} design {q}", c[3]) for q, c in enumerate(cands[:3])]
        if not fails or not new:
            return
        sr.add(new)


def _verify(sr: _Search):
    """The last round's best designs verified on the final training set (no search: 0 generations), preferring
    those that pass the file's acceptance check on the whole pool; the result and the winner's judgement on the
    pool (None when the verification found no design)."""
    from .survive import solve_survive
    p = replace(sr.problem, time_limit_s=max(sr.left_s(), 60.0))
    res = solve_survive(p, generations=0, extra_starts=sr.warm, start_taus_s=[], nlp=None, plants=sr.training,
                        spec_plants=concat_sets(sr.training, sr.pool), **sr.run)
    if not res.ok:
        return res, None, None
    tau = res.metrics.get("derivative_filter_s") or sr.problem.rig.need_controller().derivative_filter_s
    ki = res.metrics.get("integral_gains_rad_per_m_s")
    return res, (tau, ki), judge(sr.problem.rig, res.gains, tau, sr.pool, ki=ki)


def solve_robust(problem, *, constraints=(), fixed_filter: bool = False, progress=None, nlp=None,
                 generations: int | None = None, popsize: int | None = None, start_progress=None):
    """The robust survive search (module docstring); a TuningResult whose ``solver_stats["robust"]`` holds the
    training set, the rounds and the worst pool plant, and ``certificate["held_out"]`` the certificate."""
    from ..sim.survival import require_sections
    from .problem import TuningResult

    rig = problem.rig
    require_sections(rig)
    if not rig.tuning.disturbances:
        raise TunerInputError(rig.source, "tuning.disturbances", "are required by the robust mode (tuning.robust_rigs:"
                              " the acceptance check the adversary and the certificate apply)", show_value=False)
    pool = pool_set(rig, problem.robust_rigs, problem.seed)
    record: dict = {"pool": {"vertices": sum(lab.startswith("vertex") for lab in pool.labels),
                             "draws": problem.robust_rigs, "seed": POOL_SEED_OFFSET + problem.seed},
                    "certificate_rigs": problem.certificate_rigs, "rounds": [], "verifications": [], "phases": PHASES}
    method = "survive, robust (training set grown by an adversary, NLP starts + CMA-ES)"
    lost = _startup_screen(rig, pool)
    if lost:
        record["startup_impossible"] = [pool.labels[i] for i in lost]
        return TuningResult(
            status="no_solution_found", problem=problem, method=method, solver_stats={"robust": record},
            reason=f"no solution found: {len(lost)} of the {pool.size} pool rigs of the uncertainty box cannot be "
                   "lifted from the setpoints by any controller (the start-up bound for the linearised lift law, "
                   f"tuner startup; first: {pool.labels[lost[0]]}), so no design holds the box: shrink it by "
                   "calibration (tuner calibrate, docs/calibration.md)")
    sr = _Search(problem, pool, plant_set(rig), record, DEFAULT_GENERATIONS if generations is None else generations,
                 {"constraints": constraints, "fixed_filter": fixed_filter, **({} if popsize is None
                                                                               else {"popsize": popsize})},
                 nlp=nlp, progress=progress, start_progress=start_progress)
    while True:
        _rounds(sr)
        if not sr.warm:
            return _no_round(sr, method)
        res, design, per = _verify(sr)
        if per is None:
            return replace(res, method=method, solver_stats={**(res.solver_stats or {}), "robust": _close(sr)})
        fails, new = sr.worst_new(per)
        record["verifications"].append({"gains": res.gains.vector.tolist(), "pool_failed": len(fails),
                                   "added": [pool.labels[i] for i in new] if sr.can_search() else []})
        if not fails or not new or not sr.can_search():
            break
        # the verified winner fails pool rigs the round's best passed: they join the training set, the search goes on
        # from the winner and the last round's designs
        sr.add(new)
        winner = (res.gains.vector, design[0], "verified winner", None if design[1] is None else np.array(design[1]))
        sr.warm = [winner, *sr.warm]
    return _certified(sr, res, design, per, method)


def _close(sr: _Search) -> dict:
    sr.record["training"] = [_plant_record(sr.training, i) for i in range(sr.training.size)]
    sr.record["generations"] = sr.used
    return sr.record


def _no_round(sr: _Search, method: str):
    from .problem import TuningResult
    record = _close(sr)
    return TuningResult(status="time_limit" if sr.left_s() <= 10 else "no_solution_found", problem=sr.problem,
                        method=method, solver_stats={"robust": record},
                        reason="no solution found: the robust search found no design that levitates on the "
                               "training set" if record["rounds"] else "time limit: no round of the robust "
                               "search ran")


def _certified(sr: _Search, res, design, per: list[dict], method: str):
    """The verified winner's held-out certificate and its record; ``optimal`` only when every fresh rig passes."""
    from .problem import best_point
    rig, problem, pool = sr.problem.rig, sr.problem, sr.pool
    tau, ki = design
    stats = {**(res.solver_stats or {}), "robust": _close(sr)}
    record = stats["robust"]
    cert = certify(rig, res.gains, tau, problem.certificate_rigs, problem.seed, ki=ki)
    worst = max(range(len(per)), key=lambda i: per[i]["failed_runs"])
    record["pool_failed"] = sum(not q["passed"] for q in per)
    record["worst_pool_plant"] = _plant_record(pool, worst) | {"passed": per[worst]["passed"],
                                                               "failures": per[worst]["failures"][:3]}
    record["wall_time_s"] = time.perf_counter() - sr.t0
    certificate = {**res.certificate, "held_out": cert}
    if cert["failed"]:
        bp = best_point(replace(problem, rig=rig.with_integral_gains(ki)), [res.gains.vector])
        bp["meets_spec"] = False
        bp["fails"] = bp.get("fails", []) + [f"held-out certificate: {f}" for f in cert["first_failures"]]
        return replace(res, status="no_solution_found", gains=None, best_point=bp, method=method, solver_stats=stats,
                       certificate=certificate,
                       reason=f"no solution found: the robust winner fails {cert['failed']} of the "
                              f"{cert['rigs']} held-out rigs of the box (first: {cert['first_failures'][0]})")
    return replace(res, method=method, solver_stats=stats, certificate=certificate)


def export_record(result) -> dict | None:
    """What an export of a robust result records (``provenance.objective_and_constraints.robust``): the training
    set, the pool, the held-out certificate (N, failures, ε, β, seed) and the worst pool plant; None otherwise."""
    rec = (result.solver_stats or {}).get("robust")
    cert = (result.certificate or {}).get("held_out")
    if rec is None or cert is None:
        return None
    scen = cert.get("scenario") or {}
    worst = rec.get("worst_pool_plant") or {}
    return {"training_set": [t["label"] for t in rec.get("training", [])], "pool": rec["pool"],
            "held_out_certificate": {"rigs": cert["rigs"], "failed": cert["failed"], "seed": cert["seed"],
                                     "phases": cert["phases"], "epsilon": scen.get("epsilon"),
                                     "beta": scen.get("beta"), "interval": cert["interval"]},
            "worst_pool_plant": {k: worst.get(k) for k in ("label", "passed", "failures")}}
