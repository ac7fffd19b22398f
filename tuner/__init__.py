"""tuner — optimisation-based PD tuning for flux-path permanent-magnet suspension rigs.

Typical use from a notebook::

    import tuner
    rig = tuner.load_rig("problems/sun2018.yaml")
    op = tuner.operating_point(rig, at="equilibrium")
    lin = tuner.linearise(op)
    report = tuner.analyse(lin, tuner.Gains(kp=(-3e3, 4e3), kd=(-40.0, 45.0)), model="servo")
"""
from __future__ import annotations

from .errors import GainsError, ParameterError, TunerError, TunerInputError, UncontrollableError
from .model.rig import Rig, load_rig, rig_from_mapping
from .model.plant import LinearModel, OperatingPoint, equilibrium_gaps, linearise, operating_point
from .model.closed_loop import Gains, closed_loop_basis, closed_loop_matrix, parse_gains
from .analysis.stability import analyse, classify

__version__ = "0.1.0"

__all__ = [
    "GainsError", "ParameterError", "TunerError", "TunerInputError", "UncontrollableError",
    "Rig", "load_rig", "rig_from_mapping", "LinearModel", "OperatingPoint", "equilibrium_gaps", "linearise",
    "operating_point", "Gains", "analyse", "classify", "closed_loop_basis", "closed_loop_matrix", "parse_gains",
    "model", "survival_envelope", "__version__",
]


def __getattr__(name):  # lazy: the survival envelope pulls in the simulation only when asked for
    if name == "survival_envelope":
        from .sim.survival import survival_envelope
        return survival_envelope
    raise AttributeError(f"module 'tuner' has no attribute {name!r}")


def model(path, at: str = "equilibrium") -> LinearModel:
    """Load a parameter file and return its linear model at ``at`` ("equilibrium" or "stated")."""
    return linearise(operating_point(load_rig(path), at=at))
