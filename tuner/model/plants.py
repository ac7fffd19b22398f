"""Rigs as built: the physical parameters of many rigs, drawn from or spanning a file's uncertainty box.

A :class:`PlantSample` holds the parameters of P rigs as arrays (P, N) (per rig and ball) or (P,); a
:class:`PlantSet` adds a label per rig. :func:`plant_set` makes the set a design is judged on: the
nominal rig, the box's vertices and seeded uniform draws (``uncertainty`` section of the file, relative
half-widths). The simulation (:mod:`tuner.sim`), the survival batch and the start-up bound
(:mod:`tuner.analysis.startup`) all take these values; no caller rebuilds them.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .rig import Rig

__all__ = ["PlantSample", "nominal_sample", "sample_uncertainty", "PlantSet", "plant_set", "box_vertices",
           "gap_compensations", "concat_sets"]


@dataclass(frozen=True)
class PlantSample:
    """Physical parameters of ``trials`` rigs, arrays of shape (trials, N) or (trials,)."""

    mass_kg: np.ndarray
    force_constant_N_m2: np.ndarray
    gap_compensation_m: np.ndarray
    damping_N_s_per_m: np.ndarray
    theta_offset_rad: np.ndarray

    @property
    def trials(self) -> int:
        return self.mass_kg.shape[0]

    def take(self, index) -> PlantSample:
        """The rigs ``index`` (an int or an int array) of this sample, in that order (always 2-D per ball)."""
        idx = np.atleast_1d(np.asarray(index, int))
        return PlantSample(self.mass_kg[idx], self.force_constant_N_m2[idx], self.gap_compensation_m[idx],
                           self.damping_N_s_per_m[idx], self.theta_offset_rad[idx])


def nominal_sample(rig: Rig, trials: int = 1) -> PlantSample:
    def col(attr):
        return np.tile([getattr(b, attr) for b in rig.balls], (trials, 1)).astype(float)
    return PlantSample(col("mass_kg"), col("force_constant_N_m2"), col("gap_compensation_m"),
                       col("damping_N_s_per_m"), np.full(trials, rig.magnet.offset_rad))


def sample_uncertainty(rig: Rig, trials: int, seed: int = 0) -> PlantSample:
    """Uniform draws from the file's uncertainty box (every ball and θ0 independently), seeded."""
    rng = np.random.default_rng(seed)
    u = rig.uncertainty
    nom = nominal_sample(rig, trials)
    n = rig.n_balls

    def draw(rel, shape):
        return 1 + rel * (2 * rng.random(shape) - 1)
    m = nom.mass_kg * draw(u.mass_rel, (trials, n))
    k = nom.force_constant_N_m2 * draw(u.force_constant_rel, (trials, n))
    third = draw(u.equilibrium_gap_rel or u.gap_compensation_rel, (trials, n))
    off = rig.magnet.offset_rad + rig.magnet.theta0_rad * (draw(u.theta0_rel, trials) - 1)
    dd = (gap_compensations(rig, m, k, third, off) if u.equilibrium_gap_rel else nom.gap_compensation_m * third)
    return PlantSample(m, k, dd, nom.damping_N_s_per_m, off)


def gap_compensations(rig: Rig, mass_kg, force_constant, gap_factor, theta_offset_rad) -> np.ndarray:
    """Δd_j [m] of rigs whose equilibrium gap at the commanded θ0 is the nominal one times ``gap_factor`` (P, N):
    Δd_j = sin(θ0 + δ)·sqrt(k_j/(m_j g)) − s_j (the box of ``uncertainty.equilibrium_gap_rel``)."""
    from .plant import equilibrium_gaps
    s = equilibrium_gaps(rig)[None, :] * np.asarray(gap_factor, float)
    lift = np.sin(rig.magnet.theta0_rad + np.asarray(theta_offset_rad, float))[:, None]
    return lift * np.sqrt(np.asarray(force_constant, float) / (np.asarray(mass_kg, float) * rig.gravity_m_s2)) - s


@dataclass(frozen=True)
class PlantSet:
    """The rigs a design is judged on: ``sample`` (a :class:`PlantSample` of P rigs) and a
    label per rig ("nominal", "vertex 3", "draw 17 (seed 5)")."""

    sample: PlantSample
    labels: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.labels)

    def take(self, index) -> PlantSet:
        """The plants ``index`` (an int array) of this set, in that order."""
        idx = np.asarray(index, int)
        return PlantSet(self.sample.take(idx), tuple(self.labels[i] for i in idx))


def plant_set(rig: Rig, draws: int = 0, seed: int = 0, vertices: bool = False, nominal: bool = True) -> PlantSet:
    """The nominal rig, optionally the uncertainty box's vertices (mass, force constant and gap compensation of
    every ball and θ0 at either end, 2^(3N+1) rigs), and ``draws`` seeded uniform draws from the box."""
    parts = []
    if nominal:
        parts.append(PlantSet(nominal_sample(rig, 1), ("nominal",)))
    if vertices:
        v = box_vertices(rig)
        parts.append(PlantSet(v, tuple(f"vertex {i}" for i in range(v.trials))))
    if draws:
        parts.append(PlantSet(sample_uncertainty(rig, draws, seed),
                              tuple(f"draw {i} (seed {seed})" for i in range(draws))))
    if not parts:
        raise ValueError("an empty plant set")
    return concat_sets(*parts)


def concat_sets(*sets: PlantSet) -> PlantSet:
    """The plants of ``sets``, in order, as one set."""
    fields = ("mass_kg", "force_constant_N_m2", "gap_compensation_m", "damping_N_s_per_m", "theta_offset_rad")
    return PlantSet(PlantSample(*[np.concatenate([getattr(p.sample, f) for p in sets]) for f in fields]),
                    tuple(lab for p in sets for lab in p.labels))


def box_vertices(rig: Rig):
    """Every vertex of the file's uncertainty box (a :class:`PlantSample`): each ball's m, k
    and Δd (or, with ``equilibrium_gap_rel``, its equilibrium gap) and θ0 at −rel or +rel, in binary
    order (the last factor fastest)."""
    u, n = rig.uncertainty, rig.n_balls
    nom = nominal_sample(rig, 1)
    S = np.array(list(itertools.product((-1.0, 1.0), repeat=3 * n + 1)))
    m = nom.mass_kg[0] * (1 + u.mass_rel * S[:, 0:n])
    k = nom.force_constant_N_m2[0] * (1 + u.force_constant_rel * S[:, n:2 * n])
    off = rig.magnet.offset_rad + rig.magnet.theta0_rad * u.theta0_rel * S[:, 3 * n]
    dd = (gap_compensations(rig, m, k, 1 + u.equilibrium_gap_rel * S[:, 2 * n:3 * n], off) if u.equilibrium_gap_rel
          else nom.gap_compensation_m[0] * (1 + u.gap_compensation_rel * S[:, 2 * n:3 * n]))
    return PlantSample(m, k, dd, np.tile(nom.damping_N_s_per_m[0], (len(S), 1)), off)
