"""The package layout: stages import downwards only (import-linter contracts in pyproject.toml), the
core imports no solver, no plot and no CLI, and ``import tuner`` stays light."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    if not LINT_IMPORTS.exists():
        pytest.fail(f"lint-imports is not installed beside {sys.executable}: pip install -e '.[test]'")
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env=env)


def test_import_contracts_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


@pytest.mark.parametrize("module, line, broken", [
    # an upward import: the model reaching for the report layer
    ("model/plant.py", "from ..report import plots  # noqa", "stages import downwards only"),
    # a solver in the core
    ("analysis/robustness.py", "import casadi  # noqa", "never imports a solver"),
    # a cycle inside one stage
    ("sim/simulate.py", "from . import survival  # noqa", "no two sibling modules import each other"),
])
def test_a_forbidden_import_breaks_a_contract(tmp_path, module, line, broken):
    """The contracts bite: a copy of the package with one forbidden import added fails lint-imports."""
    shutil.copytree(ROOT / "tuner", tmp_path / "tuner", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "tuner" / module
    target.write_text(target.read_text() + "\n" + line + "\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}       # the copy, not the installed package
    r = _lint(tmp_path, env)
    assert r.returncode != 0, r.stdout
    assert broken in r.stdout.split("Broken contracts", 1)[-1], r.stdout


def test_import_tuner_loads_no_heavy_library():
    """`import tuner` loads no numerical library (numpy included): every name is imported on first use."""
    code = ("import sys, tuner; print(' '.join(sorted(m for m in ('numpy', 'casadi', 'cvxpy', 'matplotlib', 'control', "
            "'scipy', 'sympy') if m in sys.modules)))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


def test_results_and_bases_are_immutable(paper_rig):
    """A TuningResult and a ClosedLoopBasis are frozen, and the arrays they hold are read-only."""
    import dataclasses

    import numpy as np

    from tuner.model.closed_loop import Gains, closed_loop_basis
    from tuner.model.plant import linearise, operating_point
    from tuner.tuning import TuningResult, problem_from_rig, verify

    lin = linearise(operating_point(paper_rig))
    basis = closed_loop_basis(lin, "ideal")
    for arr in (basis.p0, basis.Q):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    # the reference design of the start points: poles placed at −ω0·(1, 1.25, 1.5, 1.75)
    w0 = float(np.sqrt(np.max(lin.a)))
    target = np.real(np.poly(-w0 * (1 + 0.25 * np.arange(4))))
    k = np.linalg.solve(basis.Q[:, 1:].T, (target - basis.p0)[1:])
    res = verify(TuningResult(status="optimal", problem=problem_from_rig(paper_rig, model="ideal"),
                              gains=Gains.from_vector(k), objective_value=1.0))
    assert res.ok
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = "infeasible"
    with pytest.raises(ValueError):
        res.poles[0] = 0.0
    np.testing.assert_allclose(np.sort(res.poles.real), np.sort(-w0 * (1 + 0.25 * np.arange(4))), rtol=1e-6)


def test_tuner_model_needs_no_python_control():
    """`tuner model` builds its report with numpy: importing python-control (about 1 s) is for the
    commands that compute margins and frequency responses."""
    params = str(ROOT / "problems/sun2018-decay.yaml")
    code = ("import contextlib, io, sys; from tuner.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()): rc = main(['model', {params!r}, '--json'])\n"
            "print(rc, 'control' in sys.modules, 'scipy.signal' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.stdout.split() == ["0", "False", "False"], r.stdout + r.stderr


def test_the_readme_command_table_names_every_flag():
    """Each subcommand has a row in the README's command table, and the row names every long option its parser
    has (the table is the user's first reference: a flag missing there is a flag nobody finds)."""
    import argparse
    import re

    from tuner import cli

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `tuner ([a-z-]+) (.*?)` \|", readme, re.M)}
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = {}
    for name, sp in sub.choices.items():
        assert name in rows, f"no README row for tuner {name}"
        flags = {o for a in sp._actions for o in a.option_strings if o.startswith("--") and o != "--help"}
        lost = sorted(f for f in flags if not re.search(re.escape(f) + r"(?![\w-])", rows[name]))
        if lost:
            missing[name] = lost
    assert not missing, missing


def test_the_readme_file_map_names_every_module():
    """Every module of the package is named in the README's file map, in the bullet of its folder."""
    import re

    root = Path(__file__).resolve().parents[1]
    text = (root / "README.md").read_text()
    files = text[text.index("## Files"):]
    bullets = re.split(r"\n- ", files)
    missing = []
    for path in sorted((root / "tuner").rglob("*.py")):
        rel = path.relative_to(root / "tuner")
        if rel.name == "__init__.py":
            continue
        folder = "tuner/" + (str(rel.parent) + "/" if str(rel.parent) != "." else "")
        home = [b for b in bullets if b.startswith(f"`{folder}") or (folder == "tuner/" and b.startswith("`tuner/"))]
        if folder.startswith("tuner/tuning/backends"):
            home = [b for b in bullets if b.startswith("`tuner/tuning/")]
        if f"`tuner/{rel}`" not in files and not any(f"`{rel.name}`" in b or f"`{folder}{rel.name}`" in b
                                                     for b in home):
            missing.append(str(rel))
    assert not missing, missing


def test_tuner_model_is_the_subpackage():
    """No name of the public API hides a subpackage: ``tuner.model`` is the subpackage, the convenience function
    is ``tuner.linear_model``."""
    import importlib
    import types

    import tuner
    importlib.import_module("tuner.model.rig")
    assert isinstance(tuner.model, types.ModuleType) and tuner.model.rig.Rig is tuner.Rig
    for name in tuner.__all__:
        assert not (isinstance(getattr(tuner, name), types.FunctionType)
                    and importlib.util.find_spec(f"tuner.{name}") is not None), name
    lin = tuner.linear_model(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    assert lin.n_balls == 2
