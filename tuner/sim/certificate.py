"""What a count of simulated rigs says about the rig as built: binomial intervals and the scenario bound.

A Monte Carlo over the uncertainty box runs N rigs drawn independently from it and counts the k that
levitate (and, with a disturbance specification, survive it). Two statements follow, both exact for
independent draws from the box:

- the **Clopper–Pearson interval** of the levitated fraction p at confidence 1 − α: the p for which
  observing k or more (or k or fewer) successes is at least α/2 likely (``scipy.stats.beta``);
- the **scenario bound**, when every one of the N rigs passes: P(fail) ≤ ε with confidence 1 − β for
  ε = 1 − β^(1/N) (the one-sided Clopper–Pearson bound at k = N; ε ≤ ln(1/β)/N), so N ≥ ln(1/β)/ε
  rigs certify ε at 1 − β: 299 rigs for ε = 1 %, β = 5 %.

They are statements about the box as the parameter file states it (uniform, independent factors),
not about a rig outside it.
"""
from __future__ import annotations

import math

__all__ = ["clopper_pearson", "scenario_epsilon", "rigs_needed", "certificate"]


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The two-sided Clopper–Pearson interval (lower, upper) of a fraction with ``k`` successes in ``n`` trials."""
    from scipy.stats import beta

    if not (isinstance(n, int) and n >= 1 and isinstance(k, int) and 0 <= k <= n):
        raise ValueError(f"need 0 <= k <= n, n >= 1 (k={k!r}, n={n!r})")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def scenario_epsilon(n: int, beta: float = 0.05) -> float:
    """ε with P(fail) ≤ ε at confidence 1 − β after ``n`` passes in ``n`` independent draws: 1 − β^(1/n)."""
    return 1.0 - beta ** (1.0 / n)


def rigs_needed(epsilon: float, beta: float = 0.05) -> int:
    """The fewest passing draws that certify P(fail) ≤ ``epsilon`` at confidence 1 − ``beta``."""
    return math.ceil(math.log(beta) / math.log(1.0 - epsilon))


def certificate(passed: int, n: int, confidence: float = 0.95, beta: float = 0.05) -> dict:
    """The JSON record of a count: fraction, its interval, and the scenario statement when every rig passed."""
    lo, hi = clopper_pearson(passed, n, confidence)
    out = {"rigs": n, "passed": passed, "failed": n - passed, "fraction": passed / n,
           "interval": [lo, hi], "confidence": confidence, "method": "Clopper-Pearson (exact binomial)"}
    if passed == n:
        eps = scenario_epsilon(n, beta)
        out["scenario"] = {"epsilon": eps, "beta": beta,
                           "statement": f"every one of {n} independent draws from the box passed: P(fail) <= "
                                        f"{eps:.3g} with confidence {1 - beta:g}"}
    else:
        out["scenario"] = None
    out["rigs_for_1_percent"] = rigs_needed(0.01, beta)
    return out
