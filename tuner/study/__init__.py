"""Design studies: many rigs, each a full pipeline run (equilibrium → tune → metrics), on Dask (docs/studies.md).

- :mod:`.spec` — the study file: base parameter file, swept keys, tuning spec, metrics; the points and their keys;
- :mod:`.run` — :func:`run_study`: every point a Dask task (or serial), the tidy table, resume;
- :mod:`.summary` — the markdown summary and the plots of a study's table.

A study sits above the tuning, simulation and report stages and below the CLI.
"""
from __future__ import annotations

from .run import evaluate_point, run_study
from .spec import Study, load_study, point_key, study_from_mapping

__all__ = ["run_study", "evaluate_point", "Study", "load_study", "study_from_mapping", "point_key"]
