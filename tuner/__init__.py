"""tuner — optimisation-based PD tuning for flux-path permanent-magnet suspension rigs.

Typical use from a notebook::

    import tuner
    rig = tuner.load_rig("problems/sun2018.yaml")
    op = tuner.operating_point(rig, at="equilibrium")
    lin = tuner.linearise(op)
    report = tuner.analyse(lin, tuner.Gains(kp=(-3e3, 4e3), kd=(-40.0, 45.0)), model="servo")
    res = tuner.tune(tuner.problem_from_rig(rig))              # imports the tuning stage on first use
    sim = tuner.simulate(rig, tuner.controller_config(rig, res.gains), duration_s=1.0)
    content = tuner.build_export(rig, res.gains)               # tuner.export is the module
    design = res.design                                        # gains + the τ they were tuned with + prefilter
    rig_d = design.apply(rig)                                  # the rig that runs the design

The stages, in pipeline order (each folder's ``__init__`` says what it holds): :mod:`tuner.model`
(rig, operating point, linear model, closed-loop polynomial), :mod:`tuner.analysis` (stability,
robustness, region), :mod:`tuner.rigside` (the discrete control law that runs on the rig),
:mod:`tuner.sim` (nonlinear simulation, Monte Carlo, survival), :mod:`tuner.tuning` (problem,
solve, backends), :mod:`tuner.export` (the controller file), :mod:`tuner.report` (plots and report
builders), :mod:`tuner.study` (design studies on Dask) and :mod:`tuner.cli`. docs/api.md lists the public API.
"""
from __future__ import annotations

from .analysis.stability import analyse, classify
from .errors import GainsError, ParameterError, TunerError, TunerInputError, UncontrollableError
from .model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix, parse_gains
from .model.design import Design
from .model.gainsfile import dump_design, load_design
from .model.plant import LinearModel, OperatingPoint, equilibrium_gaps, linearise, operating_point
from .model.rig import Rig, load_rig, rig_from_mapping
from .provenance import __version__

_LAZY_NAMES = ("tune", "problem_from_rig", "TuningProblem", "TuningResult", "simulate", "controller_config",
                "monte_carlo", "Step", "validate_design", "survival_envelope", "build_export", "write_export",
                "verify_file", "read_controller", "export", "run_study", "load_study")

__all__ = [
    "GainsError", "ParameterError", "TunerError", "TunerInputError", "UncontrollableError",
    "Rig", "load_rig", "rig_from_mapping", "LinearModel", "OperatingPoint", "equilibrium_gaps", "linearise",
    "operating_point", "Gains", "Design", "load_design", "dump_design", "analyse", "classify", "closed_loop_basis",
    "closed_loop_matrix", "parse_gains",
    "linear_model", "__version__", *_LAZY_NAMES,
]


# The later stages, reachable from ``import tuner`` but imported only when first used, so that
# ``import tuner`` loads no solver, no plot library and no python-control (tests/test_layout.py).
_LAZY = {
    "tune": ("tuning", "tune"), "problem_from_rig": ("tuning", "problem_from_rig"),
    "TuningProblem": ("tuning", "TuningProblem"), "TuningResult": ("tuning", "TuningResult"),
    "simulate": ("sim.simulate", "simulate"), "controller_config": ("sim.simulate", "controller_config"),
    "monte_carlo": ("sim.simulate", "monte_carlo"), "Step": ("sim.simulate", "Step"),
    "validate_design": ("sim.validation", "validate_design"),
    "survival_envelope": ("sim.survival", "survival_envelope"),
    "build_export": ("export", "build_export"), "write_export": ("export", "write_export"),
    "verify_file": ("export", "verify_file"), "read_controller": ("export", "read_controller"),
    "run_study": ("study", "run_study"), "load_study": ("study", "load_study"),
    "export": ("export", None),          # the module: tuner.export.build_export, … (a submodule keeps its name)
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        mod = importlib.import_module(f".{module}", __name__)
        value = mod if attr is None else getattr(mod, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'tuner' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def linear_model(path, at: str = "equilibrium") -> LinearModel:
    """Load a parameter file and return its linear model at ``at`` ("equilibrium" or "stated").

    (``tuner.model`` is the subpackage :mod:`tuner.model`: the rig and its linear model.)"""
    return linearise(operating_point(load_rig(path), at=at))
