"""The control law's loops (tuner.rigside.controllaw.pd_law) against the same law as numpy array expressions
(tests/_array_law.py, the form it had before): the same doubles, in Python and compiled, for random laws and
readings (every structure, delay, trip rule, window, reference filter, NaN readings); and nothing allocated."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _array_law import pd_law as array_law
from tuner.rigside import controllaw

numba = pytest.importorskip("numba")

STATE = ("z_prev", "v", "pending", "saturated", "trip_code", "r_f", "q_int")


def _case(seed: int):
    rng = np.random.default_rng(seed)
    N, M = int(rng.integers(1, 4)), int(rng.integers(1, 40))
    law = dict(integral=bool(rng.random() < 0.5), delay=int(rng.integers(0, 2)), trip_n=int(rng.choice([-1, 3, 20])),
               window=(-np.inf, np.inf) if rng.random() < 0.5 else (1e-3, 3e-3),
               tau_r=0.0 if rng.random() < 0.5 else float(rng.uniform(1e-3, 3e-2)),
               d0=rng.uniform(1.5e-3, 2.5e-3, N), kp=rng.normal(3000, 1000, (N, M)), kd=rng.normal(30, 10, (N, M)),
               ki=rng.normal(1e4, 3e3, (N, M)), tau=rng.uniform(1e-4, 1e-2, M))
    readings = []
    for _ in range(80):
        y = law["d0"][:, None] + rng.normal(0, 3e-4, (N, M))
        y[rng.random((N, M)) < 0.01] = np.nan                      # a failed sensor
        readings.append((y, rng.normal(0, 1e-5, (N, M))))
    return N, M, law, readings


def _state(N, M):
    return dict(z_prev=np.zeros((N, M)), v=np.zeros((N, M)), pending=np.full(M, 0.7), saturated=np.zeros(M, np.int64),
                trip_code=np.zeros(M, np.int64), r_f=np.zeros((N, M)), q_int=np.zeros(M))


def _run(N, M, law, readings, f, loops: bool):
    s = _state(N, M)
    out, acc = np.empty(M), np.empty((4, M))
    commands = []
    for k, (y, ref) in enumerate(readings):
        args = (y, ref, law["d0"], law["kp"], law["kd"], law["tau"], 1e-4, 0.7, 0.5, 0.9, *law["window"],
                law["trip_n"], law["delay"], k == 0, s["z_prev"], s["v"], s["pending"], s["saturated"],
                s["trip_code"], law["tau_r"], s["r_f"], law["ki"], law["integral"], s["q_int"])
        commands.append(np.array(f(*args, out, acc) if loops else f(*args)))
    return np.array(commands), s


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_the_loops_are_the_array_law_bit_for_bit(seed):
    N, M, law, readings = _case(seed)
    want, ws = _run(N, M, law, readings, array_law, loops=False)
    for f in (controllaw.pd_law, controllaw.compiled_law()):
        got, gs = _run(N, M, law, readings, f, loops=True)
        assert np.array_equal(got, want, equal_nan=True)
        for k in STATE:
            assert np.array_equal(gs[k], ws[k], equal_nan=True), k


def test_the_cases_reach_every_branch():
    """The random laws trip by the window and by saturation, integrate and hold the integrator."""
    seen = set()
    for seed in range(40):
        N, M, law, readings = _case(seed)
        _, s = _run(N, M, law, readings, controllaw.pd_law, loops=True)
        seen |= set(np.unique(s["trip_code"]).tolist())
    assert seen == {controllaw.TRIP_NONE, controllaw.TRIP_GAP_WINDOW, controllaw.TRIP_SATURATED}


def test_law_for_runs_python_for_a_few_trials_and_compiled_for_many():
    assert controllaw.law_for(1) is controllaw.pd_law
    assert controllaw.law_for(controllaw.COMPILED_FROM).py_func is controllaw.pd_law


ALLOCATIONS = """
import numpy as np
from numba import njit
from numba.core.runtime import rtsys
from tuner.rigside import controllaw
law = controllaw.compiled_law()


@njit
def drive(n, y, ref, d0, kp, kd, tau, z_prev, v, pending, saturated, trip_code, r_f, ki, q_int, out, acc):
    for k in range(n):
        law(y, ref, d0, kp, kd, tau, 1e-4, 0.7, 0.5, 0.9, 1e-3, 3e-3, 5, 1, k == 0, z_prev, v, pending, saturated,
            trip_code, 0.01, r_f, ki, True, q_int, out, acc)


N, M = 2, 64
a = [np.full((N, M), 2e-3), np.zeros((N, M)), np.full(N, 2e-3), np.ones((N, M)), np.ones((N, M)), np.full(M, 1e-3),
     np.zeros((N, M)), np.zeros((N, M)), np.zeros(M), np.zeros(M, np.int64), np.zeros(M, np.int64), np.zeros((N, M)),
     np.ones((N, M)), np.zeros(M), np.empty(M), np.empty((4, M))]
drive(1, *a)                                                   # compiled
counts = []
for n in (1, 1000):
    before = rtsys.get_allocation_stats()
    drive(n, *a)
    after = rtsys.get_allocation_stats()
    counts.append((after.alloc - before.alloc, after.mi_alloc - before.mi_alloc))
print(counts[1][0] - counts[0][0], counts[1][1] - counts[0][1])
"""


def test_the_compiled_law_allocates_nothing():
    """numba's runtime counts its allocations (NUMBA_NRT_STATS=1): 1000 calls of the compiled law from compiled code
    allocate as much as one (what the driver's arguments cost), so the law itself allocates nothing."""
    import os
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", ALLOCATIONS], env={**os.environ, "NUMBA_NRT_STATS": "1"},
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0", "0"]
