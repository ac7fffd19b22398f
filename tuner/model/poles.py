"""The two figures of a set of closed-loop poles that every model reports (continuous s, or z mapped by
s = ln(z)/T): the spectral abscissa and the smallest damping ratio."""
from __future__ import annotations

import numpy as np

__all__ = ["spectral_abscissa", "min_damping"]


def spectral_abscissa(poles: np.ndarray) -> float:
    """max Re(λ) [1/s]."""
    return float(np.max(np.real(poles)))


def min_damping(poles: np.ndarray) -> float:
    """min over poles of ζ = −Re λ / |λ| (1 for a pole at the origin is not defined: treated as 0)."""
    p = np.asarray(poles)
    mag = np.abs(p)
    z = np.where(mag > 0, -np.real(p) / np.where(mag > 0, mag, 1.0), 0.0)
    return float(np.min(z))
