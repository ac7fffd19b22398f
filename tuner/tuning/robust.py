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
from dataclasses import replace

import numpy as np

from ..errors import TunerInputError
from ..model.closed_loop import Gains
from ..model.plants import PlantSet, box_vertices, concat_sets, plant_set, sample_uncertainty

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


def solve_robust(problem, *, constraints=(), fixed_filter: bool = False, progress=None, nlp=None,
                 generations: int | None = None, popsize: int | None = None):
    """The robust survive search (module docstring); a TuningResult whose ``solver_stats["robust"]`` holds the
    training set, the rounds and the worst pool plant, and ``certificate["held_out"]`` the certificate."""
    from ..sim.survival import require_sections
    from .problem import TuningResult, best_point
    from .survive import solve_survive

    t0 = time.perf_counter()
    rig = problem.rig
    require_sections(rig)
    if not rig.tuning.disturbances:
        raise TunerInputError(rig.source, "tuning.disturbances", "are required by the robust mode (tuning.robust_rigs:"
                              " the acceptance check the adversary and the certificate apply)", show_value=False)
    seed = problem.seed
    pool = pool_set(rig, problem.robust_rigs, seed)
    record: dict = {"pool": {"vertices": sum(lab.startswith("vertex") for lab in pool.labels),
                             "draws": problem.robust_rigs, "seed": POOL_SEED_OFFSET + seed},
                    "certificate_rigs": problem.certificate_rigs, "rounds": [], "phases": PHASES}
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
    total = DEFAULT_GENERATIONS if generations is None else generations
    training = plant_set(rig)
    warm: list = []
    used = 0
    cands: list = []
    budget = {} if popsize is None else {"popsize": popsize}
    while True:
        left = problem.time_limit_s - (time.perf_counter() - t0)
        gens = min(ROUND_GENERATIONS, total - used)
        if left <= 10 or gens <= 0:
            break
        first = not record["rounds"]
        offset = used

        def round_progress(g, n, _o=offset):
            if progress is not None:
                progress(_o + g, total)
        p = replace(problem, time_limit_s=left)
        cands, st = solve_survive(p, constraints=constraints, fixed_filter=fixed_filter, generations=gens,
                                  extra_starts=warm, start_taus_s=None if first else [], nlp=nlp if first else None,
                                  progress=round_progress, plants=training, search_only=True, **budget)
        used += max(int(st.get("generations", 0)), 1)
        if not cands:
            break
        value, K, tau, ki = cands[0]
        per = judge(rig, Gains.from_vector(K), tau, pool, ki=ki)
        fails = [i for i, q in enumerate(per) if not q["passed"]]
        order = sorted(fails, key=lambda i: -per[i]["failed_runs"])
        new = [i for i in order if pool.labels[i] not in training.labels][:ADD_PER_ROUND]
        record["rounds"].append({"training": list(training.labels), "generations": int(st.get("generations", 0)),
                                 "search_value": float(value), "gains": K.tolist(), "derivative_filter_s": tau,
                                 "integral_gains": None if ki is None else ki.tolist(),
                                 "pool_failed": len(fails), "added": [pool.labels[i] for i in new],
                                 "worst": _plant_record(pool, order[0]) | {"failures": per[order[0]]["failures"][:3]}
                                 if order else None})
        warm = [(c[1], c[2], f"round {len(record['rounds'])} design {q}", c[3]) for q, c in enumerate(cands[:3])]
        if not fails or not new:
            break
        training = concat_sets(training, pool.take(new))
    record["training"] = [_plant_record(training, i) for i in range(training.size)]
    record["generations"] = used
    if not warm:
        return TuningResult(status="time_limit" if problem.time_limit_s - (time.perf_counter() - t0) <= 10
                            else "no_solution_found", problem=problem, method=method, solver_stats={"robust": record},
                            reason="no solution found: the robust search found no design that levitates on the "
                                   "training set" if record["rounds"] else "time limit: no round of the robust "
                                   "search ran")
    # the last round's best designs, verified on the final training set (no search: 0 generations)
    p = replace(problem, time_limit_s=max(problem.time_limit_s - (time.perf_counter() - t0), 60.0))
    res = solve_survive(p, constraints=constraints, fixed_filter=fixed_filter, generations=0, extra_starts=warm,
                        start_taus_s=[], nlp=None, plants=training, **budget)
    stats = {**(res.solver_stats or {}), "robust": record}
    if not res.ok:
        return replace(res, method=method, solver_stats=stats)
    tau = res.metrics.get("derivative_filter_s") or rig.controller.derivative_filter_s
    ki = res.metrics.get("integral_gains_rad_per_m_s")
    cert = certify(rig, res.gains, tau, problem.certificate_rigs, seed, ki=ki)
    per = judge(rig, res.gains, tau, pool, ki=ki)
    worst = max(range(len(per)), key=lambda i: per[i]["failed_runs"])
    record["pool_failed"] = sum(not q["passed"] for q in per)
    record["worst_pool_plant"] = _plant_record(pool, worst) | {"passed": per[worst]["passed"],
                                                               "failures": per[worst]["failures"][:3]}
    record["wall_time_s"] = time.perf_counter() - t0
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
