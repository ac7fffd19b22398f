"""Optimisation-based tuning: problem in, verified result out.

    from . import problem_from_rig, tune
    prob = problem_from_rig(rig, objective="decay", min_damping=0.7, model="servo")
    res = tune(prob)            # res.status, res.gains, res.metrics, res.poles, res.certificate

Methods: ``casadi`` (IPOPT, multi-start; any model), ``cvxpy`` (Clarabel LMI
synthesis; ideal model), ``auto`` (casadi, seeded with the LMI design when the
model is ideal). The casadi NLP is the factored one (:mod:`.backends.factor_backend`), or
the Routh barrier continuation (:mod:`.backends.casadi_backend`) with
``problem.formulation = "routh"``; ``"auto"`` falls back to Routh when no factored
start verifies. Every returned result has been verified by eigenvalues. Statuses are those of
:data:`STATUS_TABLE`: ``infeasible`` only with a proof, the other failures with their reason and
the best point reached; the time limit holds for the whole run (LMI seed, both formulations).

The stage: :mod:`.problem` (the problem, the result, the status vocabulary, verification),
:mod:`.solve` (the orchestration, :func:`tune`), :mod:`.polynomial` (polynomial transforms for the
NLPs), :mod:`.backends` (one module per formulation; the only place CasADi and CVXPY are imported).

Exports: :func:`tune`, :func:`problem_from_rig`, :class:`TuningProblem`, :class:`TuningResult`,
:func:`start_points`, :func:`metrics`, :func:`verify`, the vocabularies :data:`OBJECTIVES`,
:data:`FORMULATIONS`, :data:`METHODS`, :data:`STATUSES`, :data:`STATUS_TABLE`.
"""
from __future__ import annotations

from .problem import (
                      FORMULATIONS,
                      OBJECTIVES,
                      STATUS_TABLE,
                      STATUSES,
                      TuningProblem,
                      TuningResult,
                      limits,
                      metrics,
                      problem_from_rig,
                      static_sensitivity,
                      uncertainty_vertices,
                      verify,
)
from .solve import METHODS, solve_lmi_checked, start_points, tune

__all__ = ["OBJECTIVES", "FORMULATIONS", "STATUSES", "STATUS_TABLE", "METHODS", "TuningProblem", "TuningResult",
           "problem_from_rig", "tune", "start_points", "limits", "metrics", "static_sensitivity",
           "uncertainty_vertices",
           "verify", "solve_lmi_checked"]
