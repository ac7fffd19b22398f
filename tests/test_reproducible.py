"""The same design from the same input, whatever the machine's rounding (docs/reproducibility.md)."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tuner.tuning.survive import round_significant

HERE = Path(__file__).resolve().parent


@given(st.floats(allow_nan=False, allow_infinity=False, width=64), st.integers(1, 17))
def test_round_significant_is_the_decimal_rounding(x, digits):
    """Independent computation: Python's decimal module, rounding half to even on the exact binary value."""
    got = float(round_significant(np.array([x]), digits)[0])
    want = float(Decimal(x).normalize().__format__(f".{digits - 1}e")) if x != 0 else 0.0
    assert got == want


def _search(env_extra: dict, *args: str) -> dict:
    env = {**os.environ, **env_extra}
    out = subprocess.run([sys.executable, str(HERE / "_survive_search.py"), *args], env=env, capture_output=True,
                         text=True, timeout=900, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_short_survive_search_gives_the_same_design_on_one_thread_and_with_perturbed_starts():
    """Once as usual; once on one numba thread, with every NLP start perturbed at 1e-13 relative and (on x86) with
    another OpenBLAS kernel: the same design, bit for bit. Without the rounding of the searched designs the
    perturbation alone changes the reported survival figure (seen: 1.25 -> 1.06 µm)."""
    a = _search({})
    other = {"NUMBA_NUM_THREADS": "1"}
    if platform.machine() in ("x86_64", "AMD64"):
        other["OPENBLAS_CORETYPE"] = "Sandybridge"
    b = _search(other, "--perturb", "1e-13")
    assert a["status"] == b["status"] == "optimal"
    assert a["starts"] == b["starts"]
    assert (a["gains"], a["tau_s"], a["objective"]) == (b["gains"], b["tau_s"], b["objective"])
