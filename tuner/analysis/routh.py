"""The Routh core: the first column of the Routh array, numeric (vectorised over a batch).

Exports: :func:`routh_first_column` (one entry per row, NaN/inf after a zero pivot) and
:func:`routh_stable_rows` (the fast stable/not test on row-major coefficient arrays).
"""
from __future__ import annotations

import numpy as np

__all__ = ["routh_first_column", "routh_stable_rows"]


def routh_first_column(c: np.ndarray) -> np.ndarray:
    """First column r_1 … r_n of the Routh array for monic coefficient rows c (M, n+1).

    r_1 = c_1 and r_k = Δ_k/Δ_{k−1}. A zero pivot yields ±inf or NaN in the
    entries after it; callers treat anything not > 0 as a failed condition.
    """
    c = np.atleast_2d(np.asarray(c, dtype=float))
    M, n1 = c.shape
    n = n1 - 1
    prev = c[:, 0::2].copy()   # row s^n: c0, c2, c4, …
    cur = c[:, 1::2].copy()    # row s^{n−1}: c1, c3, …
    width = prev.shape[1]
    cur = np.concatenate([cur, np.zeros((M, width - cur.shape[1]))], axis=1)
    out = np.empty((M, n))
    out[:, 0] = cur[:, 0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(1, n):
            piv = cur[:, :1]
            nxt = np.zeros_like(prev)
            nxt[:, :-1] = prev[:, 1:] - (prev[:, :1] / piv) * cur[:, 1:]
            prev, cur = cur, nxt
            out[:, k] = cur[:, 0]
    return out


def routh_stable_rows(C: np.ndarray) -> np.ndarray:
    """Routh test on coefficient rows C (n, m) = c1 … cn of monic polynomials; True where stable.

    Row-major layout: every Routh entry is one contiguous 1-D array, so each step is a
    handful of cache-resident vector operations (about 20× faster than column slices).
    """
    n, m = C.shape
    prev = [np.ones(m)] + [C[k] for k in range(1, n, 2)]   # row s^n:     1, c2, c4, …
    cur = [C[k] for k in range(0, n, 2)]                   # row s^{n−1}: c1, c3, …
    ok = cur[0] > 0
    for _ in range(1, n):
        f = prev[0] / cur[0]
        nxt = [prev[i] - f * cur[i] if i < len(cur) else prev[i] for i in range(1, len(prev))]
        if not nxt:
            break
        prev, cur = cur, nxt
        ok &= cur[0] > 0
    return ok
