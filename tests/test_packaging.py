"""What a user installs: the wheel's package list, the pinned dependencies, the slow marker, the plot backend."""
from __future__ import annotations

import subprocess
import sys
import warnings

import tomllib

from conftest import ROOT


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_wheel_contains_every_package_directory():
    """setuptools' own reading of pyproject.toml (what `pip wheel` builds) lists every directory
    under tuner/ that has an __init__.py, including packages added later (no hand-kept list)."""
    from setuptools.config.pyprojecttoml import read_configuration

    declared = _pyproject()["tool"]["setuptools"]["packages"]
    assert isinstance(declared, dict) and "find" in declared, "a fixed package list misses new subpackages"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # setuptools calls [tool.setuptools] "beta"
        packages = read_configuration(ROOT / "pyproject.toml", expand=True)["tool"]["setuptools"]["packages"]
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "tuner").rglob("__init__.py")}
    assert {"tuner", "tuner.tuning"} <= on_disk
    assert on_disk <= set(packages), sorted(on_disk - set(packages))


def test_python_control_is_pinned_to_a_version_with_disk_margins():
    import control

    dep = next(d for d in _pyproject()["project"]["dependencies"] if d.split(">")[0].strip() == "control")
    assert tuple(int(x) for x in dep.split(">=")[1].split(".")) >= (0, 10, 2)  # disk_margins is new in 0.10.2
    assert hasattr(control, "disk_margins")


def test_slow_tests_are_marked_and_deselected_by_default():
    import test_tuning

    marks = getattr(test_tuning.test_radius_objective_enlarges_the_certified_box, "pytestmark", [])
    assert "slow" in {m.name for m in marks}
    opts = _pyproject()["tool"]["pytest"]["ini_options"]
    assert "-m 'not slow'" in opts["addopts"] and any(m.startswith("slow:") for m in opts["markers"])


def test_importing_the_plots_does_not_switch_the_backend():
    """A notebook user's backend survives `import tuner.report.plots`; only the CLI selects Agg."""
    code = ("import matplotlib; matplotlib.use('svg'); import tuner.report.plots, tuner.cli; "
            "print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "svg", out.stdout + out.stderr


def test_differences_from_pins_names_each_library_off_its_pin(tmp_path):
    """What .ci/run and the pinned marker decide by: the libraries whose installed release is not the pinned one."""
    from tuner.provenance import LIBRARIES, differences_from_pins, library_versions

    have = library_versions()
    same = tmp_path / "same.txt"
    same.write_text("# a comment==1\n" + "".join(f"{k}=={v}\n" for k, v in have.items() if v))
    assert differences_from_pins(same) == [f"{k} None (pinned None)" for k, v in have.items() if v is None]
    other = tmp_path / "other.txt"
    other.write_text("".join(f"{k}=={v}\n" for k, v in have.items() if v).replace(f"numpy=={have['numpy']}",
                                                                                     "numpy==0.0.1"))
    assert differences_from_pins(other) == [f"numpy {have['numpy']} (pinned 0.0.1)"] + \
        [f"{k} None (pinned None)" for k in LIBRARIES if have[k] is None]
