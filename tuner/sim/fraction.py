"""The failing fraction of a disturbance, and its integrated limit: a survival figure well-conditioned in the design.

The survival envelope (:mod:`tuner.sim.survival`) bisects, per case, the largest magnitude that *every*
quantisation phase survives. Near that edge survival is chaotic: which phase fails first depends on the last
bits of the run, so the edge is the minimum of a few chaotic numbers, and a design perturbed by rounding can move
it by tens of per cent (``results/sun2018/conditioning.md``: ``scripts/conditioning_results.py``).

Here every run (one phase of the quantisation, on one plant) is tried at every magnitude of a grid on a fixed
lattice, 2^(k/12) by default (:func:`fraction_grid`: the same points for every design). Per case:

- the **failing fraction** at each magnitude: the share of the runs (phases × plants) that fail there;
- the **integrated limit**: per run, the grid's first magnitude plus the integral of its survival (1 or 0) over
  the grid, averaged over the runs, with its standard error (:func:`standard_error`). For a run that fails at
  every magnitude above a threshold this is the middle of the cell where it first fails; a failing pocket below
  the edge costs its width. It is a
  sum of many run outcomes, so one chaotic outcome moves it by one cell over the runs: the figure to compare
  designs by;
- the **mean limit**: the mean of each run's first failing magnitude (a run that never fails counts at the grid's
  end: ``censored_runs``). It is the more conservative (a pocket ends a run's count), and the less well-conditioned;
- ``onset`` (the smallest magnitude at which any run fails) and ``all_fail`` (the smallest at which all do).

The runs are one :func:`tuner.sim.batch.run_batch` call: the same runs, survival rule and rest band as the
envelope's.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import TunerInputError
from ..model.rig import Rig
from .batch import PlantSet, run_batch

__all__ = ["FailingFraction", "failing_fraction", "fraction_grid", "lattice", "check_per_octave", "standard_error",
           "FRACTION_PHASES", "PER_OCTAVE"]

#: default phases of the failing fraction (the envelope's default is 4: an average needs more)
FRACTION_PHASES = 16
#: default lattice points per octave of magnitude (2^(1/12): about 6 % apart)
PER_OCTAVE = 12
#: the most lattice points per octave
MAX_PER_OCTAVE = 48

_UNITS = {"sensor": "m", "reference": "m", "force": "N", "impulse": "N·s"}


@dataclass
class FailingFraction:
    """Per case (kind, ball, sign): which runs fail at which grid magnitude.

    ``magnitudes`` (cases, points) [SI], increasing; ``failed`` (cases, points, plants, phases); ``plants`` the
    labels of the plant set (None: the nominal rig only)."""

    cases: list
    ball_names: tuple
    magnitudes: np.ndarray
    failed: np.ndarray
    phases: int
    plants: tuple | None = None
    substeps: int = 2
    per_octave: int | None = None
    trials_simulated: int = 0
    wall_time_s: float = 0.0

    @property
    def runs(self) -> int:
        """Runs per magnitude of a case: phases × plants."""
        return int(self.failed.shape[2] * self.failed.shape[3])

    def fraction(self) -> np.ndarray:
        """(cases, points): the fraction of the runs that fail at each magnitude."""
        return self.failed.mean(axis=(2, 3))

    def first_failure(self) -> np.ndarray:
        """(cases, runs): each run's first failing magnitude; the grid's last magnitude when it never fails."""
        C, n = self.magnitudes.shape
        F = self.failed.reshape(C, n, -1)
        ever = F.any(axis=1)
        first = np.take_along_axis(self.magnitudes, np.argmax(F, axis=1), axis=1)
        return np.where(ever, first, self.magnitudes[:, -1:])

    def _standard_error(self, per_run: np.ndarray, value: np.ndarray) -> np.ndarray:
        """(cases,) the standard error of the mean of ``per_run`` (cases, runs): :func:`standard_error`."""
        C, n = self.magnitudes.shape
        sample = per_run.std(axis=1, ddof=1) / math.sqrt(per_run.shape[1]) if per_run.shape[1] > 1 else \
            np.full(C, np.nan)
        return standard_error(sample, value, self.magnitudes[:, 0], self.magnitudes[:, -1], n, per_run.shape[1])

    def mean_limit(self) -> tuple[np.ndarray, np.ndarray]:
        """(cases,) the mean of the first failing magnitudes and its standard error [SI] (:func:`standard_error`)."""
        first = self.first_failure()
        mean = first.mean(axis=1)
        return mean, self._standard_error(first, mean)

    def integrated_limit(self) -> tuple[np.ndarray, np.ndarray]:
        """(cases,) the integrated limit and its standard error [SI] (:func:`standard_error`): per run, the grid's
        first magnitude plus the integral (trapezoid rule) of its survival (1 survived, 0 failed) over the grid; the
        mean over the runs. For a run that fails at every magnitude above a threshold it is the middle of the cell
        where it first fails (half a cell below its first failure); a failing pocket below the edge takes away its
        width instead of the rest of the grid, so one chaotic run flips it by one cell over the runs, not by the
        distance to the edge."""
        C, n = self.magnitudes.shape
        alive = 1.0 - self.failed.reshape(C, n, -1)
        cells = np.diff(self.magnitudes, axis=1)[:, :, None]
        per_run = self.magnitudes[:, :1] + (0.5 * (alive[:, 1:] + alive[:, :-1]) * cells).sum(axis=1)
        mean = per_run.mean(axis=1)
        return mean, self._standard_error(per_run, mean)

    def entries(self) -> list[dict]:
        mean, se = self.mean_limit()
        area, area_se = self.integrated_limit()
        frac = self.fraction()
        C, n = self.magnitudes.shape
        F = self.failed.reshape(C, n, -1)
        out = []
        for c, (kind, ball, sign) in enumerate(self.cases):
            anyf, allf = F[c].any(axis=1), F[c].all(axis=1)
            out.append({
                "kind": kind, "ball": self.ball_names[ball], "sign": "+" if sign > 0 else "-", "unit": _UNITS[kind],
                "mean_limit": float(mean[c]), "mean_limit_standard_error": _finite(se[c]),
                "integrated_limit": float(area[c]), "integrated_limit_standard_error": _finite(area_se[c]),
                "onset": float(self.magnitudes[c][np.argmax(anyf)]) if anyf.any() else None,
                "all_fail": float(self.magnitudes[c][np.argmax(allf)]) if allf.any() else None,
                "censored_runs": int((~F[c].any(axis=0)).sum()),
                "fail_at_lowest": int(F[c][0].sum()),
                "magnitudes": [float(x) for x in self.magnitudes[c]],
                "fraction": [float(x) for x in frac[c]]})
        return out

    def report(self) -> dict:
        """The JSON object of ``tuner survive --fraction-phases``."""
        return {"phases": self.phases, "plants": None if self.plants is None else len(self.plants),
                "runs_per_magnitude": self.runs, "points": int(self.magnitudes.shape[1]),
                "per_octave": self.per_octave,
                "substeps": self.substeps, "trials_simulated": self.trials_simulated,
                "wall_time_s": self.wall_time_s, "entries": self.entries(),
                "statistic": {
                    "integrated_limit": "per run (a phase on a plant): the grid's first magnitude plus the trapezoid "
                                        "integral of its survival (1 or 0) over the grid; the mean over the runs",
                    "mean_limit": "the mean over the runs of each run's first failing magnitude (a run that never "
                                  "fails counts at the grid's end: censored)",
                    "standard_error": "the runs' sample standard deviation / √runs, and the grid's cell at the "
                                      "figure / √(12 runs), in quadrature"}}


def standard_error(sample, value, first, last, points: int, runs: int) -> np.ndarray:
    """The standard error of a mean over ``runs`` runs measured on a geometric grid of ``points`` magnitudes from
    ``first`` to ``last`` [SI]: the runs' sample standard error (``sample``: their standard deviation over √runs)
    and the grid's resolution in quadrature. Each run's figure is known only to the grid cell at ``value``,
    ``value``·(r − 1) with r the grid's ratio, as a uniform rounding: (cell/√12)/√runs. (When every run gives the
    same figure, the sample term is 0 and the cell is what is left; the conditioning test compares shifts with
    this.)"""
    ratio = (np.asarray(last, float) / np.asarray(first, float)) ** (1.0 / (points - 1))
    cell = np.asarray(value, float) * (ratio - 1.0)
    return np.hypot(np.asarray(sample, float), cell / math.sqrt(12.0 * runs))


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def check_per_octave(value, source: str = "--fraction-per-octave") -> int:
    """Lattice points per octave, an integer in [1, MAX_PER_OCTAVE], else one line naming ``source``."""
    try:
        n = int(value)
    except (TypeError, ValueError, OverflowError):
        n = None
    if n is None or n != value or not 1 <= n <= MAX_PER_OCTAVE:
        raise TunerInputError(source, "per_octave", f"must be an integer in [1, {MAX_PER_OCTAVE}]", value)
    return n


def lattice(k: np.ndarray, per_octave: int) -> np.ndarray:
    """The lattice magnitudes 2^(k/per_octave) [SI], rounded to 12 significant digits so that every platform's
    power function gives the same numbers."""
    return np.array([float(f"{math.pow(2.0, int(x) / per_octave):.12g}") for x in np.ravel(k)]).reshape(np.shape(k))


def fraction_grid(guess: np.ndarray, max_magnitude: np.ndarray, failing_magnitude: np.ndarray,
                  per_octave: int = PER_OCTAVE, *, below: float = 1 / 8, above: float = 4.0) -> np.ndarray:
    """(cases, points) grids on the fixed lattice 2^(k/per_octave) [SI], the same points for every design.

    Each case's grid runs from the lower of ``below`` × ``guess`` (the rig's own scale of the disturbance,
    :func:`tuner.sim.survival.first_guess`) and half the envelope's limit, to the higher of ``above`` × ``guess`` and
    twice its first failure; every case gets the most points any case needs (the extra ones above). Only the ends
    depend on the design's envelope, which near its edge is chaotic, and they move only into magnitudes where every
    run survives (below) or fails (above), where the integrated limit does not change: so nearby designs measure
    the same figure (``fail_at_lowest`` and ``censored_runs`` say whether the ends were far enough)."""
    g = np.asarray(guess, float)
    mm = np.asarray(max_magnitude, float)
    fm = np.asarray(failing_magnitude, float)
    edge = np.where(mm > 0, mm, fm)
    lo = np.fmin(g * below, 0.5 * edge)
    hi = np.fmax(g * above, 2.0 * np.where(np.isfinite(fm), fm, np.where(np.isfinite(mm), mm, 0.0)))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo > 0)):
        raise ValueError("a case with no finite, positive scale has no grid")
    k_lo = np.floor(per_octave * np.log2(lo)).astype(int)
    k_hi = np.ceil(per_octave * np.log2(hi)).astype(int)
    n = int((k_hi - k_lo).max()) + 1
    return lattice(k_lo[:, None] + np.arange(n)[None, :], per_octave)


def failing_fraction(rig: Rig, config, kp, kd, tau: float, cases: Sequence[tuple], magnitudes: np.ndarray, *,
                     phases: int = FRACTION_PHASES, plants: PlantSet | None = None, substeps: int = 2,
                     duration_s: float = 1.0, step_time_s: float = 0.1, ki=None,
                     per_octave: int | None = None) -> FailingFraction:
    """Run every case (kind, ball index, sign) of one design (kp, kd [rad/m, rad·s/m], τ [s]; ``ki`` the pid
    structure's integral gains) at every magnitude of its row of ``magnitudes`` (cases, points) [SI], at
    ``phases`` quantisation phases, on every plant of ``plants`` (default the nominal rig): one batch.
    ``per_octave`` only labels the result (the lattice :func:`fraction_grid` made ``magnitudes`` on)."""
    import time
    t0 = time.perf_counter()
    mags = np.asarray(magnitudes, float)
    if mags.ndim != 2 or mags.shape[0] != len(cases) or not np.all(np.diff(mags, axis=1) > 0):
        raise ValueError("magnitudes must be (cases, points), increasing along each row")
    runs = [(0, kind, j, s * float(m)) for (kind, j, s), row in zip(cases, mags) for m in row]
    bt = run_batch(rig, config, np.atleast_2d(np.asarray(kp, float)), np.atleast_2d(np.asarray(kd, float)),
                   np.array([float(tau)]), runs, plants, phases=phases, step_time_s=step_time_s,
                   duration_s=duration_s, substeps=substeps,
                   ki=None if ki is None else np.atleast_2d(np.asarray(ki, float)))
    C, n = mags.shape
    failed = ~bt.survived.reshape(C, n, bt.survived.shape[1], phases)
    return FailingFraction(cases=list(cases), ball_names=tuple(rig.ball_names), magnitudes=mags, failed=failed,
                           phases=phases, plants=None if plants is None else plants.labels, substeps=substeps,
                           per_octave=per_octave,
                           trials_simulated=bt.trials, wall_time_s=time.perf_counter() - t0)
