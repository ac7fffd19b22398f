"""Lint and types as habits: ruff (pycodestyle, pyflakes, isort, pyupgrade) and mypy on the package,
with their configuration in pyproject.toml; both run here, so the README's test command runs them."""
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
    r = _run("ruff", "check", "--no-cache", "tuner")
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow      # ~12 s
def test_mypy_passes_on_the_package():
    r = _run("mypy")                           # files = ["tuner"] in pyproject.toml
    assert r.returncode == 0, r.stdout + r.stderr
