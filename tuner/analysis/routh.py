"""The one Routh core: the first column of the Routh array, for numbers, batches and symbols.

:func:`routh_entries` is the recursion itself. Its coefficients may be floats, numpy arrays (one
array per coefficient: a batch, row-major, so each step is a few contiguous vector operations) or
CasADi symbols (the NLP constraints of :mod:`tuner.tuning.backends.casadi_backend`). The faces:

* :func:`routh_stable_rows`: stable or not, for a batch (the classifier's hot loop);
* :func:`routh_first_column`: the entries r_1 … r_n for a batch, from which the Hurwitz
  determinants are Δ_k = r_1 ⋯ r_k (:func:`tuner.analysis.stability.hurwitz_conditions`);
* :func:`routh_column`: the entries of one polynomial, normalised by its leading coefficient,
  numeric or symbolic.

A polynomial is Hurwitz iff every entry is > 0. A zero pivot yields ±inf or NaN in the entries
after it; callers treat anything not > 0 as a failed condition.

Exports: :func:`routh_entries`, :func:`routh_stable_rows`, :func:`routh_first_column`,
:func:`routh_column`.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

__all__ = ["routh_entries", "routh_first_column", "routh_stable_rows", "routh_column"]


def routh_entries(c: Sequence[Any]) -> Iterator[Any]:
    """Yield r_1 … r_n, the Routh array's first column below its first row, for c_0 … c_n.

    ``c`` in descending powers; each entry a number, an array (elementwise, a batch) or a symbol.
    """
    prev = list(c[0::2])        # row s^n:     c0, c2, c4, …
    cur = list(c[1::2])         # row s^{n−1}: c1, c3, …
    yield cur[0]
    for _ in range(1, len(c) - 1):
        f = prev[0] / cur[0]
        nxt = [prev[i] - f * cur[i] if i < len(cur) else prev[i] for i in range(1, len(prev))]
        if not nxt:
            break
        prev, cur = cur, nxt
        yield cur[0]


def routh_stable_rows(C: np.ndarray) -> np.ndarray:
    """Routh test on coefficient rows C (n, m) = c1 … cn of monic polynomials; True where stable.

    Row-major layout: every Routh entry is one contiguous 1-D array, so each step is a
    handful of cache-resident vector operations (about 20× faster than column slices).
    """
    n, m = C.shape
    entries = routh_entries([np.ones(m)] + [C[k] for k in range(n)])
    ok = next(entries) > 0
    for r in entries:
        ok &= r > 0
    return ok


def routh_first_column(c: np.ndarray) -> np.ndarray:
    """First column r_1 … r_n of the Routh array for monic coefficient rows c (M, n+1) → (M, n).

    r_1 = c_1 and r_k = Δ_k/Δ_{k−1}.
    """
    c = np.atleast_2d(np.asarray(c, dtype=float))
    rows = np.ascontiguousarray(c.T)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.stack(list(routh_entries(list(rows))), axis=1)


def routh_column(c: Sequence[Any]) -> list:
    """Routh first column r_1 … r_n of one polynomial normalised by its leading coefficient
    (r_k > 0 ∀k ⟺ Hurwitz); the coefficients may be floats or CasADi symbols."""
    lead = c[0]
    return list(routh_entries([x / lead for x in c]))
