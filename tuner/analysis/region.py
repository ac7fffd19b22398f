"""The stabilising gain region: slices, the exact kp polyhedron, volume fraction.

For N = 2 balls, the ideal actuator and no damping, the odd coefficients of
the closed-loop quartic, c1 = b1 kd1 + b2 kd2 and c3 = −(a2 b1 kd1 + a1 b2 kd2),
depend on kd only. At fixed kd the remaining Hurwitz quantities

    c2, c4 (affine in kp),  Δ2 = c1 c2 − c3 (affine),  Δ3 = c3 Δ2 − c4 c1² (affine)

are all affine in kp, so the stabilising kp set is the (open) polyhedron
{c2 > 0, c4 > 0, Δ2 > 0, Δ3 > 0}, empty unless c1 > 0 and c3 > 0. Without a
gain box it is an unbounded wedge; inside the box its vertices are computed
exactly (intersections of the boundary lines) and its Chebyshev centre — the
kp farthest from every boundary — by a linear programme in CVXPY (Clarabel).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import limits
from ..errors import TunerInputError
from ..model.closed_loop import GainBox, Gains, closed_loop_basis, gain_box
from ..model.plant import LinearModel
from .routh import routh_first_column

__all__ = ["GainBox", "gain_box", "reference_gains", "KpPolyhedron", "kp_polyhedron",
           "volume_fraction", "slice_grid"]


def reference_gains(lin: LinearModel) -> Gains:
    """A stabilising reference design for the ideal model: poles at −ω0·(1, 1.25, 1.5, …), ω0 = sqrt(max a).

    Used as the default point through which region slices are cut.
    """
    import control

    w0 = math.sqrt(float(np.max(lin.a)))
    poles = -w0 * (1 + 0.25 * np.arange(2 * lin.n_balls))
    return Gains.from_vector(np.ravel(control.place(lin.A, lin.B, poles)))


@dataclass(frozen=True)
class KpPolyhedron:
    """{kp : G kp < h} at fixed kd (inside the gain box), with named rows and its vertices."""

    kd: tuple[float, ...]
    G: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]
    vertices: np.ndarray          # (V, 2), counter-clockwise; empty when the slice is empty
    empty_reason: str | None

    @property
    def area(self) -> float:
        v = self.vertices
        if len(v) < 3:
            return 0.0
        x, y = v[:, 0], v[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _require_polyhedral(lin: LinearModel, model: str) -> None:
    if model != "ideal" or lin.n_balls != 2 or np.any(lin.gamma != 0):
        raise TunerInputError("api", "region", "the exact kp polyhedron needs N = 2, the ideal model and no "
                              "damping (otherwise the kp slice is not a polyhedron)",
                              f"N={lin.n_balls}, model={model}")


def kp_polyhedron(lin: LinearModel, kd, box: GainBox | None = None) -> KpPolyhedron:
    """The exact stabilising kp set at fixed kd (ideal model, N = 2, no damping)."""
    _require_polyhedral(lin, "ideal")
    box = box or gain_box(lin)
    kd = np.asarray(kd, float)
    basis = closed_loop_basis(lin, "ideal")
    p0, Q = basis.p0, basis.Q
    base = p0 + kd @ Q[1::2]          # kd contribution
    W = Q[0::2]                        # (2, 5): d c / d kp_j
    c1, c3 = base[1], base[3]
    # affine forms f(kp) = u + w·kp, each must be > 0
    u2, w2 = base[2], W[:, 2]
    u4, w4 = base[4], W[:, 4]
    forms = {
        "c2": (u2, w2),
        "c4": (u4, w4),
        "Delta2": (c1 * u2 - c3, c1 * w2),
        "Delta3": (c3 * (c1 * u2 - c3) - c1 ** 2 * u4, c3 * c1 * w2 - c1 ** 2 * w4),
    }
    names = list(forms)
    rows = [-w for _, w in forms.values()]
    rhs = [u for u, _ in forms.values()]
    for j in range(2):
        for sgn in (1.0, -1.0):
            row = np.zeros(2)
            row[j] = sgn
            rows.append(row)
            rhs.append(box.kp_bound)
            names.append(f"{'kp' + str(j + 1)} {'<=' if sgn > 0 else '>='} {'+' if sgn > 0 else '-'}{box.kp_bound:g}")
    G, h = np.array(rows), np.array(rhs)
    reason = None
    if not c1 > 0:
        reason = f"c1 = b1 kd1 + b2 kd2 = {c1:.6g} is not > 0 at this kd: no kp stabilises"
    elif not c3 > 0:
        reason = f"c3 = -(a2 b1 kd1 + a1 b2 kd2) = {c3:.6g} is not > 0 at this kd: no kp stabilises"
    verts = _polygon_vertices(G, h) if reason is None else np.zeros((0, 2))
    if reason is None and len(verts) < 3:
        reason = "the kp polyhedron does not meet the gain box"
    return KpPolyhedron(kd=tuple(kd), G=G, h=h, names=tuple(names), vertices=verts, empty_reason=reason)


def _polygon_vertices(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Vertices of {x ∈ R²: G x ≤ h}, by intersecting every pair of boundary lines (exact up to round-off)."""
    pts = []
    scale = np.abs(h) + np.linalg.norm(G, axis=1)
    for i in range(len(G)):
        for j in range(i + 1, len(G)):
            M = np.array([G[i], G[j]])
            det = np.linalg.det(M)
            if abs(det) < 1e-14 * np.linalg.norm(G[i]) * np.linalg.norm(G[j]):
                continue
            x = np.linalg.solve(M, [h[i], h[j]])
            if np.all(G @ x <= h + 1e-9 * scale):
                pts.append(x)
    if not pts:
        return np.zeros((0, 2))
    V = np.unique(np.round(np.array(pts), 9), axis=0)
    c = V.mean(axis=0)
    order = np.argsort(np.arctan2(V[:, 1] - c[1], V[:, 0] - c[0]))
    return V[order]


def volume_fraction(lin: LinearModel, model: str, box: GainBox, samples: int, seed: int = 0,
                    chunk: int = 1 << 18) -> dict:
    """Fraction of the gain box that stabilises, by uniform sampling, with a 95 % Wilson interval."""
    from .stability import classify

    if samples < 1:
        raise TunerInputError("--samples", "samples", "must be >= 1", samples)
    if samples > limits.MAX_REGION_SAMPLES:
        raise TunerInputError("--samples", "samples", f"must be at most {limits.MAX_REGION_SAMPLES}", samples)
    rng = np.random.default_rng(seed)
    lo, hi = box.bounds(lin.n_balls)
    basis = closed_loop_basis(lin, model)
    hits = 0
    done = 0
    while done < samples:
        m = min(chunk, samples - done)
        K = lo + (hi - lo) * rng.random((m, lo.size))
        hits += int(classify(basis, K).sum())
        done += m
    p = hits / samples
    z = 1.959963984540054
    den = 1 + z * z / samples
    centre = (p + z * z / (2 * samples)) / den
    half = z * math.sqrt(p * (1 - p) / samples + z * z / (4 * samples * samples)) / den
    return {"fraction": p, "ci95": [max(0.0, centre - half), min(1.0, centre + half)], "samples": samples,
            "stable_samples": hits, "seed": seed}


def slice_grid(lin: LinearModel, model: str, centre: Gains, axes: tuple[int, int], ranges, resolution: int):
    """Condition values on a 2-D grid through ``centre``, varying gain indices ``axes``.

    Returns (X, Y, values) where values maps condition name → (res, res) array
    and ``values["stable"]`` is the verdict.
    """
    basis = closed_loop_basis(lin, model)
    xs = np.linspace(ranges[0][0], ranges[0][1], resolution)
    ys = np.linspace(ranges[1][0], ranges[1][1], resolution)
    X, Y = np.meshgrid(xs, ys)
    K = np.tile(centre.vector, (X.size, 1))
    K[:, axes[0]] = X.ravel()
    K[:, axes[1]] = Y.ravel()
    c = basis.coefficients(K)
    lead = c[:, 0].copy()
    c = c / lead[:, None]       # 1 for the continuous models; the discrete basis is not monic in the gains
    r = routh_first_column(c)
    n = basis.degree
    vals = {f"c{k}": c[:, k].reshape(X.shape) for k in range(1, n + 1)}
    with np.errstate(over="ignore", invalid="ignore"):
        delta = np.cumprod(r, axis=1)
    for k in range(2, n):
        vals[f"Delta{k}"] = delta[:, k - 1].reshape(X.shape)
    vals["stable"] = (np.all(r > 0, axis=1) & (lead > 0)).reshape(X.shape)
    return X, Y, vals
