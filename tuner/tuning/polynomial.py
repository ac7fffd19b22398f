"""Polynomial transforms whose Hurwitz conditions encode D-regions.

Coefficients are Python lists in *descending* powers, monic or not, whose
entries may be floats or CasADi symbols: the same code builds the numeric
check and the NLP constraints.

* half-plane Re λ < −α      ⟺  p(s − α) is Hurwitz                  (:func:`shift`)
* sector ζ(λ) ≥ ζ_min       ⟺  p(e^{jφ}s)·p(e^{−jφ}s) is Hurwitz,   (:func:`sector_product`)
                               φ = asin ζ_min (both rotations of every root stay in the open LHP)
* disk |λ| < R              ⟺  (1 − w)^n p(R(1 + w)/(1 − w)) is Hurwitz in w  (:func:`disk_map`)
Their Hurwitz conditions are the entries of :func:`tuner.analysis.routh.routh_column`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["poly_mul", "poly_add", "shift", "sector_product", "disk_map", "scale_frequency"]


def poly_mul(p: Sequence[Any], q: Sequence[Any]) -> list:
    out = [0.0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] = out[i + j] + a * b
    return out


def poly_add(p: Sequence[Any], q: Sequence[Any]) -> list:
    n = max(len(p), len(q))
    p = [0.0] * (n - len(p)) + list(p)
    q = [0.0] * (n - len(q)) + list(q)
    return [a + b for a, b in zip(p, q)]


def shift(c: Sequence[Any], alpha: Any) -> list:
    """Coefficients of p(s − α) by Horner's scheme: q = ((c0 (s−α) + c1)(s−α) + c2) …"""
    q: list = [c[0]]
    lin = [1.0, -alpha]
    for ck in c[1:]:
        q = poly_add(poly_mul(q, lin), [ck])
    return q


def sector_product(c: Sequence[Any], phi: Any, cos=math.cos) -> list:
    """Real coefficients of p(e^{jφ}s)·p(e^{−jφ}s), degree 2n.

    With u_i the coefficient of s^i, the coefficient of s^m is Σ_{i+l=m} u_i u_l cos(φ(i − l)).
    ``cos`` may be ``casadi.cos`` when φ is symbolic.
    """
    n = len(c) - 1
    u = list(reversed(list(c)))
    out = []
    for m in range(2 * n, -1, -1):
        acc = 0.0
        for i in range(max(0, m - n), min(n, m) + 1):
            acc = acc + u[i] * u[m - i] * cos(phi * (i - (m - i)))
        out.append(acc)
    return out


def disk_map(c: Sequence[Any], radius: Any) -> list:
    """Coefficients in w of (1 − w)^n p(R(1 + w)/(1 − w)); Hurwitz iff every root of p has |λ| < R."""
    n = len(c) - 1
    out: list = [0.0]
    for k, ck in enumerate(c):          # c_k multiplies s^{n−k}
        term = [ck * radius ** (n - k)]
        for _ in range(n - k):
            term = poly_mul(term, [1.0, 1.0])
        for _ in range(k):
            term = poly_mul(term, [-1.0, 1.0])
        out = poly_add(out, term)
    return out


def scale_frequency(c: Sequence[Any], omega: float) -> list:
    """p(ω σ)/ω^n as a polynomial in σ (roots divided by ω), for numerical conditioning."""
    return [ck / omega ** k for k, ck in enumerate(c)]
