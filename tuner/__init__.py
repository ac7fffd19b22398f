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

from typing import TYPE_CHECKING

from .errors import GainsError, ParameterError, TunerError, TunerInputError, UncontrollableError
from .provenance import __version__

if TYPE_CHECKING:       # every other name is imported on first use (below): ``import tuner`` loads no numpy
    from .analysis.stability import analyse, classify
    from .model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix, parse_gains
    from .model.design import Design
    from .model.gainsfile import dump_design, load_design
    from .model.plant import LinearModel, OperatingPoint, equilibrium_gaps, linearise, operating_point
    from .model.rig import Rig, load_rig, rig_from_mapping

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


# Every stage, reachable from ``import tuner`` but imported only when first used, so that ``import tuner`` loads
# no numerical library at all (tests/test_layout.py), and ``tuner`` on the command line can turn a Ctrl-C during
# its imports into one line (tuner/entry.py).
_LAZY = {
    "analyse": ("analysis.stability", "analyse"), "classify": ("analysis.stability", "classify"),
    "Gains": ("model.closed_loop", "Gains"), "closed_loop_basis": ("model.closed_loop", "closed_loop_basis"),
    "closed_loop_matrix": ("model.closed_loop", "closed_loop_matrix"),
    "parse_gains": ("model.closed_loop", "parse_gains"), "Design": ("model.design", "Design"),
    "dump_design": ("model.gainsfile", "dump_design"), "load_design": ("model.gainsfile", "load_design"),
    "LinearModel": ("model.plant", "LinearModel"), "OperatingPoint": ("model.plant", "OperatingPoint"),
    "equilibrium_gaps": ("model.plant", "equilibrium_gaps"), "linearise": ("model.plant", "linearise"),
    "operating_point": ("model.plant", "operating_point"), "Rig": ("model.rig", "Rig"),
    "load_rig": ("model.rig", "load_rig"), "rig_from_mapping": ("model.rig", "rig_from_mapping"),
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
    import importlib
    try:                                # a stage by its name: tuner.model, tuner.sim, …
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
    raise AttributeError(f"module 'tuner' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def linear_model(path, at: str = "equilibrium") -> LinearModel:
    """Load a parameter file and return its linear model at ``at`` ("equilibrium" or "stated").

    (``tuner.model`` is the subpackage :mod:`tuner.model`: the rig and its linear model.)"""
    from .model.plant import linearise, operating_point
    from .model.rig import load_rig
    return linearise(operating_point(load_rig(path), at=at))
