"""What made a file: the tool's version, its git commit, and the numerical libraries' versions.

Every exported controller file and every results JSON records :func:`provenance`, so that a
number can be traced to the code and the library releases that computed it (a matrix exponential
or an IPOPT solve rounds differently with another release or BLAS kernel; ``docs/reproducibility.md``).
Only package metadata and ``git`` are read: no numerical library is imported.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

__all__ = ["__version__", "LIBRARIES", "provenance", "library_versions", "git_commit", "differences_from_pins"]

#: the package's version (``tuner.__version__``; the one place it is written besides pyproject.toml)
__version__ = "0.1.0"

#: the libraries whose release can change a computed number
LIBRARIES = ("numpy", "scipy", "casadi", "cvxpy", "clarabel", "numba", "llvmlite", "control", "cma")


def library_versions() -> dict[str, str | None]:
    """The installed version of every library in :data:`LIBRARIES` (None: not installed)."""
    from importlib import metadata  # here: importing it costs about 0.1 s, which ``tuner`` starts without

    out: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def differences_from_pins(constraints: str | Path) -> list[str]:
    """The libraries of :data:`LIBRARIES` whose installed release is not the one a constraints file pins
    (``name==version`` lines; ``#`` comments), as ``"name have (pinned want)"``; empty: the pinned set."""
    pins = dict(line.strip().split("==", 1) for line in Path(constraints).read_text().splitlines()
                if "==" in line and not line.lstrip().startswith("#"))
    return [f"{k} {v} (pinned {pins.get(k)})" for k, v in library_versions().items() if pins.get(k) != v]


@lru_cache(maxsize=1)
def git_commit() -> str:
    """The commit of the checkout this package runs from (``+dirty`` when its code, scripts, problems or
    ``pyproject.toml`` have uncommitted changes; results being written do not count), or ``"not a checkout"``
    (an installed wheel, or no git)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return "not a checkout"
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                "tuner", "scripts", "problems", "pyproject.toml"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "not a checkout"
    return head + ("+dirty" if dirty else "")


def provenance() -> dict:
    """``{"tool": "tuner", "tool_version", "git_commit", "libraries": {name: version}}``."""
    return {"tool": "tuner", "tool_version": __version__, "git_commit": git_commit(),
            "libraries": library_versions()}
