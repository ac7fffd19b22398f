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

__all__ = ["PlantSample", "nominal_sample", "sample_uncertainty", "PlantSet", "plant_set", "box_vertices"]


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
                       col("damping_N_s_per_m"), np.zeros(trials))


def sample_uncertainty(rig: Rig, trials: int, seed: int = 0) -> PlantSample:
    """Uniform draws from the file's uncertainty box (every ball and θ0 independently), seeded."""
    rng = np.random.default_rng(seed)
    u = rig.uncertainty
    nom = nominal_sample(rig, trials)
    n = rig.n_balls

    def draw(rel, shape):
        return 1 + rel * (2 * rng.random(shape) - 1)
    return PlantSample(nom.mass_kg * draw(u.mass_rel, (trials, n)),
                       nom.force_constant_N_m2 * draw(u.force_constant_rel, (trials, n)),
                       nom.gap_compensation_m * draw(u.gap_compensation_rel, (trials, n)),
                       nom.damping_N_s_per_m,
                       rig.magnet.theta0_rad * (draw(u.theta0_rel, trials) - 1))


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
    parts, labels = [], []
    if nominal:
        parts.append(nominal_sample(rig, 1))
        labels.append("nominal")
    if vertices:
        v = box_vertices(rig)
        parts.append(v)
        labels += [f"vertex {i}" for i in range(v.trials)]
    if draws:
        parts.append(sample_uncertainty(rig, draws, seed))
        labels += [f"draw {i} (seed {seed})" for i in range(draws)]
    if not parts:
        raise ValueError("an empty plant set")
    cat = [np.concatenate([getattr(p, f) for p in parts]) for f in
           ("mass_kg", "force_constant_N_m2", "gap_compensation_m", "damping_N_s_per_m", "theta_offset_rad")]
    return PlantSet(PlantSample(*cat), tuple(labels))


def box_vertices(rig: Rig):
    """Every vertex of the file's uncertainty box (a :class:`PlantSample`): each ball's m, k
    and Δd and θ0 at −rel or +rel, in binary order (the last factor fastest)."""
    u, n = rig.uncertainty, rig.n_balls
    nom = nominal_sample(rig, 1)
    rows = []
    for signs in itertools.product((-1.0, 1.0), repeat=3 * n + 1):
        s = np.array(signs)
        rows.append((nom.mass_kg[0] * (1 + u.mass_rel * s[0:n]),
                     nom.force_constant_N_m2[0] * (1 + u.force_constant_rel * s[n:2 * n]),
                     nom.gap_compensation_m[0] * (1 + u.gap_compensation_rel * s[2 * n:3 * n]),
                     rig.magnet.theta0_rad * u.theta0_rel * s[3 * n]))
    V = len(rows)
    return PlantSample(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                       np.tile(nom.damping_N_s_per_m[0], (V, 1)), np.array([r[3] for r in rows]))
