"""The compiled Routh classifier of the sampled loop (numba): the hot loop of
:func:`tuner.analysis.stability.classify_discrete`, fused, with no temporaries beyond one block.

For each gain vector K_i it forms the w-polynomial's coefficients c = p0 + Qᵀ K_i, refuses c_0 ≤ 0, divides
c_1 … c_n by c_0 and runs the Routh recursion of :func:`tuner.analysis.routh.routh_entries` on the monic
row; stable iff every entry is > 0. The points go in blocks of :data:`BLOCK` (64), one point per column of
the block's Routh rows, so every step is a loop over the block that the compiler vectorises, and the rows
stay in the L1 cache (the numpy path instead streams every entry of 8192 points through memory).

The arithmetic of the numpy path, in the same order (fastmath off, numpy's error model: a zero pivot
gives inf/NaN, which is not > 0): the Routh steps are the same operations on the same numbers; only the
coefficient sums (here in gain order) may differ from BLAS's in the last bit, so the verdicts may differ
only for a point within rounding of the boundary. ``tests/test_discrete.py`` holds both paths against
each other and against eigenvalues. One thread: the machine is shared, and one core meets the target
(benchmarks/README.md). Compiled code is cached on disk (``cache=True``), as :mod:`tuner.sim.simkernel` does.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["stable_rows"]


def _jit(f):
    try:
        return njit(cache=True, error_model="numpy")(f)
    except RuntimeError:          # numba: "cannot cache function …: no locator available"
        return njit(cache=False, error_model="numpy")(f)


BLOCK = 64       # points per block (fastest of 16 … 4096 on this machine, benchmarks/README.md)


@_jit
def _stable(Qt, p0, K, out, block):
    n1, m = Qt.shape
    h = (n1 + 1) // 2
    prev = np.empty((h, block))          # the Routh rows of a block: prev (the row above) and cur, one point
    cur = np.empty((h, block))           # per column, so that every step is a loop over points (SIMD)
    f = np.empty(block)
    lead = np.empty(block)
    kt = np.empty((m, block))
    ok = np.empty(block, dtype=np.bool_)
    for s0 in range(0, K.shape[0], block):
        nb = min(block, K.shape[0] - s0)
        for b in range(nb):
            for j in range(m):
                kt[j, b] = K[s0 + b, j]
        # c = p0 + Qᵀ K (the sum in gain order), then the monic row 1, c1/c0, …, cn/c0 as
        # prev = (1, c2, c4, …) and cur = (c1, c3, …)
        for k in range(n1):
            row = lead if k == 0 else (cur[k // 2] if k % 2 else prev[k // 2])
            q0 = Qt[k, 0]
            for b in range(nb):
                row[b] = q0 * kt[0, b]
            for j in range(1, m):
                qj = Qt[k, j]
                for b in range(nb):
                    row[b] = row[b] + qj * kt[j, b]
            pk = p0[k]
            if k == 0:
                for b in range(nb):
                    row[b] = row[b] + pk
                    ok[b] = row[b] > 0
            else:
                for b in range(nb):
                    row[b] = (row[b] + pk) / lead[b]
        for b in range(nb):
            prev[0, b] = 1.0
        n_prev, n_cur = h, n1 // 2
        for b in range(nb):
            ok[b] &= cur[0, b] > 0
        for _ in range(n1 - 2):
            n_next = n_prev - 1
            if n_next == 0:
                break
            for b in range(nb):
                f[b] = prev[0, b] / cur[0, b]
            # nxt[k − 1] = prev[k] − f·cur[k] (k < len(cur)), else prev[k]: written over prev (prev[0] is used up)
            for k in range(1, n_prev):
                if k < n_cur:
                    for b in range(nb):
                        prev[k - 1, b] = prev[k, b] - f[b] * cur[k, b]
                else:
                    for b in range(nb):
                        prev[k - 1, b] = prev[k, b]
            prev, cur = cur, prev
            n_prev, n_cur = n_cur, n_next
            for b in range(nb):
                ok[b] &= cur[0, b] > 0
        for b in range(nb):
            out[s0 + b] = ok[b]


def stable_rows(Qt: np.ndarray, p0: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Stable (c_0 > 0 and every Routh entry of c/c_0 > 0) for each row of K (M, m); c = p0 + Qt·K_i.

    Qt (n + 1, m) and p0 (n + 1,) in descending powers, as :class:`tuner.model.discrete.DiscreteBasis` holds them.
    """
    out = np.empty(K.shape[0], dtype=np.bool_)
    _stable(np.ascontiguousarray(Qt, dtype=float), np.ascontiguousarray(p0, dtype=float),
            np.ascontiguousarray(K, dtype=float), out, BLOCK)
    return out
