"""Lint and types as habits: ruff (pycodestyle, pyflakes, isort, pyupgrade) on the package, the tests, the
benchmarks and the scripts, and mypy on the package, with their configuration in pyproject.toml; both run here,
so the README's test command runs them."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _run(tool: str, *args: str) -> subprocess.CompletedProcess:
    exe = BIN / tool
    if not exe.exists():
        pytest.fail(f"{tool} is not installed beside {sys.executable}: pip install -e '.[test]'")
    return subprocess.run([str(exe), *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_ruff_passes_on_the_package():
    # the package and the code around it, in one run (scripts/independent/ is excluded in pyproject.toml)
    r = _run("ruff", "check", "--no-cache", "tuner", "tests", "benchmarks", "scripts")
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow      # ~12 s
def test_mypy_passes_on_the_package():
    r = _run("mypy")                           # files = ["tuner"] in pyproject.toml
    assert r.returncode == 0, r.stdout + r.stderr


#: the ceiling of every function and method of the package: cyclomatic complexity (radon) and length in lines
MAX_COMPLEXITY, MAX_LINES = 20, 80
#: the functions over the ceiling today, each at its measured (complexity, lines): the debt, paid down by splitting
#: them; an entry may only shrink, and one that fits the ceiling must leave this table
OVER_THE_CEILING = {
    "tuner/analysis/routhkernel.py::_stable": (24, 58),
    "tuner/export.py::build_export": (24, 114),
    "tuner/export.py::check_content": (43, 70),
    "tuner/export.py::_compare": (21, 39),
    "tuner/export.py::_validation_consistency": (31, 50),
    "tuner/export.py::check_against_rig": (33, 76),
    "tuner/model/calibration.py::parse_calibration_data": (26, 60),
    "tuner/model/calibration.py::calibrate": (25, 68),
    "tuner/model/gainsfile.py::design_from_mapping": (28, 55),
    "tuner/model/rig.py::rig_from_mapping": (43, 130),
    "tuner/model/schema.py::validate_value": (21, 38),
    "tuner/report/calibrate.py::plan_report": (30, 66),
    "tuner/report/parsers.py::build_parser": (3, 185),
    "tuner/report/startup.py::startup_report": (23, 72),
    "tuner/report/text.py::print_tune": (57, 98),
    "tuner/sim/batch.py::_one_batch": (24, 58),
    "tuner/sim/simkernel.py::_advance": (22, 111),
    "tuner/sim/simkernel.py::run_compiled": (22, 98),
    "tuner/sim/simulate.py::simulate": (41, 227),
    "tuner/sim/survival.py::survival_envelope": (51, 175),
    "tuner/sim/survival.py::linear_peaks": (26, 91),
    "tuner/sim/survival.py::check_disturbance_spec": (27, 72),
    "tuner/study/run.py::_prepare_out": (22, 35),
    "tuner/study/spec.py::_axis": (21, 31),
    "tuner/study/spec.py::study_from_mapping": (38, 75),
    "tuner/study/summary.py::sensitivity_ranking": (23, 43),
    "tuner/study/summary.py::make_plots": (31, 52),
    "tuner/study/summary.py::render_summary": (44, 81),
    "tuner/tuning/backends/casadi_backend.py::solve_casadi": (48, 227),
    "tuner/tuning/backends/factor_backend.py::solve_factor": (20, 207),
    "tuner/tuning/problem.py::verify": (29, 54),
    "tuner/tuning/problem.py::_validate": (44, 61),
    "tuner/tuning/solve.py::_tune": (28, 90),
    "tuner/tuning/survive.py::solve_survive": (101, 269),
}


def test_functions_fit_the_complexity_ceiling():
    """radon's cyclomatic complexity and each function's length: a new function over the ceiling fails, a function
    of the debt table that grows fails, and one that has come under the ceiling must be struck from the table."""
    from radon.complexity import cc_visit

    seen, fits, over, grew = set(), set(), [], []
    for path in sorted((ROOT / "tuner").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for block in cc_visit(path.read_text()):
            if block.letter not in "FM":           # functions and methods (a class is the sum of its methods)
                continue
            key, got = f"{rel}::{block.fullname}", (block.complexity, block.endline - block.lineno + 1)
            if key in OVER_THE_CEILING:
                seen.add(key)
                cc, lines = OVER_THE_CEILING[key]
                if got[0] > cc or got[1] > lines:
                    grew.append((key, got, (cc, lines)))
                if got[0] <= MAX_COMPLEXITY and got[1] <= MAX_LINES:
                    fits.add(key)
            elif got[0] > MAX_COMPLEXITY or got[1] > MAX_LINES:
                over.append((key, got))
    assert not over, f"over the ceiling (complexity {MAX_COMPLEXITY}, {MAX_LINES} lines): {over}"
    assert not grew, f"grew beyond their entry in OVER_THE_CEILING: {grew}"
    paid = [k for k in OVER_THE_CEILING if k not in seen or k in fits]
    assert not paid, f"gone or now within the ceiling: strike them from OVER_THE_CEILING: {paid}"
