"""Fuzz the parameter file: hypothesis over its numeric leaves, with extremes.

Every mutated file either runs (exit 0) or is refused with exit 2 and one line on stderr; never a traceback, never
the catch-all's exit 1 ("a bug in tuner"). The command is ``check`` on the discrete model (the operating point,
the linear model and the sampled loop's verdict: every stage a parameter reaches before any long computation),
and, for a third of the cases, ``validate --trials 2`` (the nonlinear simulation of the rig drawn from the box).
"""
from __future__ import annotations

import copy
import math

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PROBLEMS
from tuner.cli import main

BASE = yaml.safe_load((PROBLEMS / "sun2018.yaml").read_text())
GAINS = "-3372.39,-36.9985,4125.44,40.191"


def _leaves(x, path=()):
    """Paths of every numeric leaf (bools excluded), lists included."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _leaves(v, path + (i,))
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield path


LEAVES = sorted(_leaves(BASE), key=str)
EXTREMES = [0, -0.0, 1, -1, 5e-324, -5e-324, 1e-300, 1e300, -1e300, 2 ** 63, -(2 ** 63), 10 ** 400,
            math.nan, math.inf, -math.inf, 1e-9, 1e9, 0.5, 2.0, "1e3", None, True, [1, 2], {"a": 1}]


def _set(d, path, v):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = v


MUTATIONS = st.lists(st.tuples(st.sampled_from(LEAVES), st.one_of(st.sampled_from(EXTREMES),
                                                                 st.floats(allow_nan=True, allow_infinity=True),
                                                                 st.integers(-10 ** 30, 10 ** 30))),
                     min_size=1, max_size=3)


def _run(tmp_path_factory, capsys, changes, which):
    d = copy.deepcopy(BASE)
    for path, v in changes:
        _set(d, path, v)
    p = tmp_path_factory.mktemp("fuzz") / "p.yaml"
    try:
        text = yaml.safe_dump(d, sort_keys=False)
    except (OverflowError, ValueError):
        return
    p.write_text(text)
    argv = (["validate", str(p), "--gains", GAINS, "--trials", "2", "--json"] if which == 0 else
            ["check", str(p), "--gains", GAINS, "--model", "discrete", "--json"])
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code in (0, 2, 3), (changes, code, err)
    if code == 2:
        assert err and "\n" not in err and "Traceback" not in err, (changes, err)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(MUTATIONS, st.integers(0, 2))
def test_mutated_parameter_files_exit_0_or_2_with_one_line(tmp_path_factory, capsys, changes, which):
    _run(tmp_path_factory, capsys, changes, which)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(MUTATIONS, st.integers(0, 2))
def test_many_mutated_parameter_files(tmp_path_factory, capsys, changes, which):
    _run(tmp_path_factory, capsys, changes, which)
