"""The exported law in C (``tuner codegen``, ``tuner export --c``): generated, compiled, and proven equal.

The generated source is compiled with the system C compiler (C99, ``-ffp-contract=off -Wall -Wextra -Werror``,
-O2), loaded through cffi (ABI mode, the shared library built in pytest's tmp_path) and run beside
:class:`~tuner.rigside.controller.RigController` on the same measured gaps and references: closed-loop traces
recorded from the nonlinear simulation (rest, each disturbance kind, a trip from the gap window, a trip from
saturation) and gaps written here (first samples, a saturating walk through the anti-windup, a NaN reading).
Every command is compared bit for bit, as 64-bit patterns: equal doubles, not close ones (a NaN command, from a
NaN reading only, is compared as a NaN: :func:`_assert_same`). One compile per
structure (``pd``, the committed paper controller; ``pid``, exported here with ``--c``), shared by the module.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

import tuner
from conftest import PROBLEMS, ROOT
from tuner.cli import main
from tuner.export import canonical_checksum, read_controller
from tuner.model.plants import nominal_sample
from tuner.rigside import codegen
from tuner.rigside.controller import RigController
from tuner.sim.simulate import Step, simulate

cffi = pytest.importorskip("cffi")

PD_FILE = ROOT / "results" / "sun2018" / "controller.yaml"
PID_GAINS = "--gains=-3255.610278,-29.52484046,4048.720012,32.9615799"
KI = (-250.0, -120.0)
FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-pedantic")
#: the closed-loop traces: one vectorised simulation, one trial a trace (name, disturbance or None)
TRACES = (
    ("rest", None),
    ("reference step", ("reference", 0, 1e-5)),
    ("sensor offset", ("sensor", 0, 1e-5)),
    ("force step", ("force", 0, 0.002)),
    ("impulse", ("impulse", 1, 2e-5)),
    ("trip: gap window", ("sensor", 0, -2e-3)),      # the left gap reads 2 mm larger: outside the 3.5 mm window
    ("trip: saturation", ("force", 1, -0.5)),         # the right ball pulled down: the command saturates
)
DURATION_S, STEP_TIME_S = 0.2, 0.02


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@pytest.fixture(scope="module")
def cc():
    found = _compiler()
    if found is None:
        pytest.skip("no C compiler found (CC, cc, gcc, clang): the generated C cannot be compiled here")
    return found


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def _compile(cc: str, src: Path, lib: Path) -> None:
    r = subprocess.run([cc, *FLAGS, "-fPIC", "-shared", str(src / codegen.SOURCE), "-o", str(lib)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def _cdef(header: str) -> str:
    """The API of the header as cffi declares it: the state struct and the functions, N substituted."""
    n = re.search(r"#define TUNER_LAW_N_BALLS (\d+)", header).group(1)
    api = header[header.index("typedef struct tuner_law_state"):header.index("#endif /* TUNER_LAW_H */")]
    return re.sub(r"/\*.*?\*/", "", api, flags=re.S).replace("TUNER_LAW_N_BALLS", n)


class Law:
    """The compiled C law of one controller file, loaded through cffi."""

    def __init__(self, cc: str, src: Path, build: Path):
        build.mkdir(parents=True, exist_ok=True)
        self.header = (src / codegen.HEADER).read_text()
        _compile(cc, src, build / "libtuner_law.so")
        self.ffi = cffi.FFI()
        self.ffi.cdef(_cdef(self.header))
        self.lib = self.ffi.dlopen(str(build / "libtuner_law.so"))

    def run(self, gaps, refs=None):
        """Commands [rad] of a fresh state over the samples ``gaps`` (K, N) and ``refs`` (K, N; None: NULL)."""
        state = self.ffi.new("tuner_law_state *")
        self.lib.tuner_law_init(state)
        n = int(re.search(r"#define TUNER_LAW_N_BALLS (\d+)", self.header).group(1))
        assert np.shape(gaps)[1:] == (n,) and (refs is None or np.shape(refs) == np.shape(gaps))   # C reads N each
        out = np.empty(len(gaps))
        null = self.ffi.NULL
        for k, y in enumerate(np.ascontiguousarray(gaps, float)):
            r = null if refs is None else self.ffi.from_buffer("double[]", np.ascontiguousarray(refs[k], float))
            out[k] = self.lib.tuner_law_step(state, self.ffi.from_buffer("double[]", y), r)
        return out, state


def _python(config, gaps, refs=None):
    ctl = RigController(config, trials=1)
    out = np.array([ctl.step(y[None, :], None if refs is None else refs[k][None, :])[0]
                    for k, y in enumerate(np.asarray(gaps, float))])
    return out, ctl


def _bits(x) -> np.ndarray:
    return np.ascontiguousarray(x, np.float64).view(np.uint64)


def _assert_same(c_out, py_out, c_state, ctl, label):
    """Every command the same 64 bits; a NaN command a NaN in both (IEEE 754 leaves the sign and payload of a
    NaN result to the implementation: GCC computes theta0 + (-x) as theta0 - x, numpy negates, and the two NaNs
    differ in their sign bit only)."""
    assert len(c_out) == len(py_out) > 0, label
    nan = np.isnan(c_out) & np.isnan(py_out)
    differ = np.flatnonzero((_bits(c_out) != _bits(py_out)) & ~nan)
    assert differ.size == 0, (f"{label}: {differ.size} of {len(c_out)} commands differ, first at sample {differ[0]}: "
                              f"C {c_out[differ[0]]!r}, Python {py_out[differ[0]]!r}")
    assert c_state.trip_code == int(ctl._trip_code[0]), label
    assert _bits([c_state.q_rad]) == _bits([ctl._q_int[0]]), label


# ---------------------------------------------------------------- the two controller files, generated and compiled
@pytest.fixture(scope="module")
def pid_export(tmp_path_factory):
    """A pid (format 1.3) controller exported with --c and --ros2-params: the export path of the generator."""
    d = tmp_path_factory.mktemp("pid")
    params = d / "pid.yaml"
    params.write_text((PROBLEMS / "sun2018.yaml").read_text().replace(
        "controller:\n", f"controller:\n  structure: pid\n  integral_gains_rad_per_m_s: [{KI[0]}, {KI[1]}]\n", 1))
    rc, out, err = _run(["export", params, PID_GAINS, "--allow-failed-validation", "--out", d / "controller.yaml",
                         "--c", d / "c", "--ros2-params", d / "params.yaml", "--ros2-node", "/maglev/controller"])
    assert rc == 0, err
    assert f"wrote {d / 'c' / 'tuner_law.h'}, {d / 'c' / 'tuner_law.c'}, {d / 'params.yaml'}" in out
    return {"params": params, "file": d / "controller.yaml", "c": d / "c", "ros2": d / "params.yaml"}


@pytest.fixture(scope="module")
def pd_codegen(tmp_path_factory):
    """The committed paper controller (pd, format 1.2) through tuner codegen."""
    d = tmp_path_factory.mktemp("pd")
    rc, out, err = _run(["codegen", PD_FILE, "--out", d / "c", "--ros2-params", d / "params.yaml"])
    assert rc == 0, err
    return {"params": PROBLEMS / "sun2018.yaml", "file": PD_FILE, "c": d / "c", "ros2": d / "params.yaml"}


#: the structures compiled and run here (test_every_structure_is_generated: every structure there is)
STRUCTURES = ("pd", "pid")


@pytest.fixture(scope="module", params=STRUCTURES)
def law(request, cc, tmp_path_factory):
    files = request.getfixturevalue("pd_codegen" if request.param == "pd" else "pid_export")
    config = read_controller(files["file"]).config
    assert config.structure == request.param
    built = Law(cc, files["c"], tmp_path_factory.mktemp(f"build-{request.param}"))
    return {**files, "structure": request.param, "config": config, "law": built}


class _Recording(RigController):
    """The reference controller of a simulation, keeping the gaps and references it was given (every trial)."""

    def __init__(self, config, trials):
        super().__init__(config, trials=trials)
        self.gaps, self.refs, self.commands = [], [], []

    def step(self, measured_gaps_m, reference_m=None):
        out = super().step(measured_gaps_m, reference_m)
        self.gaps.append(np.array(measured_gaps_m, float))
        self.refs.append(np.array(reference_m, float))
        self.commands.append(out.copy())
        return out


@pytest.fixture(scope="module")
def closed_loop(law):
    """The traces of :data:`TRACES`, recorded in one simulation of the nominal rig (numpy engine)."""
    rig = tuner.load_rig(law["params"])
    steps = [Step(kind, ball, value, STEP_TIME_S, trial=i) for i, (_, dist) in enumerate(TRACES) if dist
             for kind, ball, value in [dist]]
    rec = _Recording(law["config"], len(TRACES))
    res = simulate(rig, law["config"], steps=steps, duration_s=DURATION_S, plant=nominal_sample(rig, len(TRACES)),
                   controller=rec, record=False, engine="numpy")
    return {"gaps": np.stack(rec.gaps, 1), "refs": np.stack(rec.refs, 1), "commands": np.stack(rec.commands, 1),
            "failure": res.failure, "trip_code": rec._trip_code.copy()}


# ---------------------------------------------------------------- proven equal
@pytest.mark.parametrize("trace", range(len(TRACES)), ids=[t[0] for t in TRACES])
def test_closed_loop_commands_are_equal_bit_for_bit(law, closed_loop, trace):
    name = TRACES[trace][0]
    gaps, refs = closed_loop["gaps"][trace], closed_loop["refs"][trace]
    c_out, state = law["law"].run(gaps, refs)
    py_out, ctl = _python(law["config"], gaps, refs)
    # the recording is the closed loop's own controller; a fresh one on the same inputs gives the same commands
    assert _bits(py_out).tolist() == _bits(closed_loop["commands"][trace]).tolist()
    _assert_same(c_out, py_out, state, ctl, f"{law['structure']}, {name}")
    assert len(c_out) == round(DURATION_S / law["config"].sample_time_s)
    failure = closed_loop["failure"][trace]
    if name == "trip: gap window":
        assert state.trip_code == 1 and "sensor range" in failure
    elif name == "trip: saturation":
        assert state.trip_code == 2 and failure.startswith("tripped: angle command saturated")
    else:
        assert state.trip_code == 0 and failure is None, failure
        if name != "rest":                       # the disturbance moved the command
            assert np.ptp(c_out[int(STEP_TIME_S / law["config"].sample_time_s):]) > 1e-4
    if law["structure"] == "pid" and name == "reference step":
        assert state.q_rad != 0.0                # the integrator ran


def test_first_samples_are_equal(law):
    """The first sample from many states (z[-1] = z[0], rho[-1] = r[0], the pending theta0), with and without
    a reference (NULL: r = 0)."""
    cfg, rng = law["config"], np.random.default_rng(31)
    d0 = np.asarray(cfg.setpoint_gaps_m)
    for i in range(40):
        y = (d0 + 3e-4 * rng.standard_normal(d0.size))[None, :]
        r = None if i % 2 else 5e-5 * rng.standard_normal((1, d0.size))
        c_out, state = law["law"].run(y, r)
        py_out, ctl = _python(cfg, y, r)
        _assert_same(c_out, py_out, state, ctl, f"first sample {i}")
    two = np.tile(d0 + 1e-4, (2, 1))
    c_out, _ = law["law"].run(two)
    py_out, _ = _python(cfg, two)
    assert _bits(c_out).tolist() == _bits(py_out).tolist()
    if cfg.computation_delay_samples:        # the delay convention: the first call returns theta0
        assert c_out[0] == cfg.theta0_rad


def test_a_saturating_walk_is_equal_through_the_anti_windup(law):
    """Gaps written here: a random walk that drives the command into both limits (and trips by saturation once
    the walk stays there), with a moving reference; for pid the integrator is held on some samples."""
    cfg, rng = law["config"], np.random.default_rng(2018)
    d0 = np.asarray(cfg.setpoint_gaps_m)
    K = 1500
    gaps = d0 + np.cumsum(2.5e-6 * rng.standard_normal((K, d0.size)), axis=0)
    gaps = np.clip(gaps, 1e-4, 3.4e-3)
    refs = np.where(np.arange(K)[:, None] > K // 3, 2e-5 * np.sin(np.arange(K) / 50)[:, None] * [1.0, -0.5], 0.0)
    c_out, state = law["law"].run(gaps, refs)
    py_out, ctl = _python(cfg, gaps, refs)
    _assert_same(c_out, py_out, state, ctl, "saturating walk")
    lo, hi = cfg.angle_limits_rad
    assert np.any(c_out == lo) or np.any(c_out == hi)          # it does reach a limit
    if cfg.structure == "pid":                                  # and the integrator is held there on some samples
        ref_ctl, q = RigController(cfg, trials=1), []
        for y, r in zip(gaps, refs):
            ref_ctl.step(y[None, :], r[None, :])
            q.append(float(ref_ctl._q_int[0]))
        assert np.sum(np.diff(q) == 0) > 10


def test_a_nan_reading_trips_in_both(law):
    """A NaN gap (a failed sensor) is not inside the trip window: both implementations trip on it (code 1, the gap
    window), with the same commands on every sample."""
    cfg = law["config"]
    gaps = np.tile(np.asarray(cfg.setpoint_gaps_m), (6, 1))
    gaps[3, 0] = np.nan
    c_out, state = law["law"].run(gaps)
    py_out, ctl = _python(cfg, gaps)
    _assert_same(c_out, py_out, state, ctl, "NaN reading")
    assert state.trip_code == 1 and ctl._trip_code[0] == 1


# ---------------------------------------------------------------- the header, the boot check, ROS 2
def _defines(header: str) -> dict[str, str]:
    return dict(re.findall(r"^#define (TUNER_LAW_\w+) (\S+)", header, re.M))


def test_the_header_holds_the_file_s_values_exactly(law):
    """Every constant of the parameter block is in the header as the exact double (hex literal) of the file,
    with the file's checksum and format version; the C boot hash is the Python one."""
    cfg, header, lib = law["config"], law["law"].header, law["law"].lib
    d = _defines(header)
    content = yaml.safe_load(law["file"].read_text())
    for c in codegen.parameter_block(cfg):
        values = c.value if c.per_ball else (c.value,)
        names = [f"TUNER_LAW_{c.name.upper()}" + (f"_{j}" if c.per_ball else "") for j in range(len(values))]
        for name, v in zip(names, values):
            text = d[name].strip("()")
            got = float.fromhex(text) if c.kind == "double" else int(text)
            assert struct.pack("<d", float(got)) == struct.pack("<d", float(v)), name
    assert d["TUNER_LAW_CONTROLLER_SHA256"] == f'"{content["checksum"]["value"]}"'
    assert d["TUNER_LAW_FORMAT_VERSION"] == f'"{content["format_version"]}"'
    assert d["TUNER_LAW_STRUCTURE"] == f'"{law["structure"]}"'
    for line in content["difference_equations"]:             # the law's text rides along as comments
        assert f" *   {line}" in header
    assert lib.tuner_law_params_fnv1a64() == codegen.params_fnv1a64(cfg) == int(d["TUNER_LAW_PARAMS_FNV1A64"][9:-1],
                                                                                16)
    assert lib.tuner_law_boot_check() == 0


def test_the_boot_check_fails_when_one_constant_changes(law, tmp_path, cc):
    """One ulp off one gain in the header: the compiled parameter block no longer hashes to the header's hash."""
    src = tmp_path / "edited"
    shutil.copytree(law["c"], src)
    header = (src / codegen.HEADER).read_text()
    kp0 = law["config"].kp_rad_per_m[0]
    old = f"#define TUNER_LAW_KP_RAD_PER_M_0 ({kp0.hex()})"
    assert old in header
    (src / codegen.HEADER).write_text(header.replace(old, f"#define TUNER_LAW_KP_RAD_PER_M_0 "
                                                          f"({math.nextafter(kp0, math.inf).hex()})"))
    edited = Law(cc, src, tmp_path / "build")
    assert edited.lib.tuner_law_boot_check() == -1
    assert edited.lib.tuner_law_params_fnv1a64() != codegen.params_fnv1a64(law["config"])
    assert law["law"].lib.tuner_law_boot_check() == 0                # the unedited one still passes


def test_the_c_is_freestanding(law, cc, tmp_path):
    """Compiled -ffreestanding, the object needs no library symbol (no malloc, no libm, no libc) beyond what GCC
    may call for a block copy; the source includes only the freestanding headers."""
    obj = tmp_path / "law.o"
    r = subprocess.run([cc, *FLAGS, "-ffreestanding", "-c", str(law["c"] / codegen.SOURCE), "-o", str(obj)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for f in (codegen.HEADER, codegen.SOURCE):
        includes = re.findall(r"^#include [<\"]([^>\"]+)", (law["c"] / f).read_text(), re.M)
        assert set(includes) <= {"stdint.h", "float.h", codegen.HEADER}, includes
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("no nm: the object's symbols cannot be listed")
    symbols = [line.split() for line in subprocess.run([nm, str(obj)], capture_output=True, text=True,
                                                       timeout=60).stdout.splitlines()]
    undefined = {s[-1] for s in symbols if s[-2] == "U"}
    assert undefined <= {"memcpy", "memset", "memmove", "memcmp"}, undefined
    writable = [s for s in symbols if s[-2] in "BbDdCcGgSs"]             # .bss, .data, common: mutable storage
    assert not writable, writable
    assert {"tuner_law_init", "tuner_law_step", "tuner_law_boot_check"} <= {s[-1] for s in symbols if s[-2] == "T"}


def test_ros2_parameters_read_back_exactly(law):
    data = yaml.safe_load(law["ros2"].read_text())
    node = "/maglev/controller" if law["structure"] == "pid" else codegen.DEFAULT_ROS2_NODE
    assert list(data) == [node] and list(data[node]) == ["ros__parameters"]
    p = data[node]["ros__parameters"]
    cfg = law["config"]
    for c in codegen.parameter_block(cfg):
        want = list(c.value) if c.per_ball else c.value
        got = p[c.name]
        assert got == want and (type(got) is type(want) if not c.per_ball else all(type(x) is float for x in got))
    assert p["params_fnv1a64"] == f"0x{codegen.params_fnv1a64(cfg):016x}"
    assert p["structure"] == law["structure"] and p["ball_names"] == ["left", "right"]
    content = yaml.safe_load(law["file"].read_text())
    assert p["controller_sha256"] == content["checksum"]["value"] and p["format_version"] == str(
        content["format_version"])


def test_canonical_floats_round_trip():
    for x in (1e-05, 1e16, -0.0, 0.1 + 0.2, 5e-324, 1.7976931348623157e308, 3.0):
        text = codegen._yaml_scalar(x)
        assert yaml.safe_load(f"v: {text}")["v"] == x and "." in text and float(text) == x


# ---------------------------------------------------------------- the commands
def test_codegen_of_the_exported_file_is_what_export_wrote(pid_export, tmp_path):
    rc, _, err = _run(["codegen", pid_export["file"], "--out", tmp_path / "again", "--ros2-params",
                       tmp_path / "p.yaml", "--ros2-node", "/maglev/controller"])
    assert rc == 0, err
    for name in (codegen.HEADER, codegen.SOURCE):
        assert (tmp_path / "again" / name).read_text() == (pid_export["c"] / name).read_text()
    assert (tmp_path / "p.yaml").read_text() == pid_export["ros2"].read_text()


def test_codegen_overwrites_only_with_force(tmp_path):
    out = tmp_path / "c"
    rc, _, err = _run(["codegen", PD_FILE, "--out", out])
    assert rc == 0, err
    (out / codegen.SOURCE).write_text("kept")
    rc, _, err = _run(["codegen", PD_FILE, "--out", out, "--ros2-params", tmp_path / "p.yaml"])
    assert rc == 2 and "--force" in err and len(err.strip().splitlines()) == 1
    assert (out / codegen.SOURCE).read_text() == "kept" and not (tmp_path / "p.yaml").exists()   # nothing written
    rc, _, err = _run(["codegen", PD_FILE, "--out", out, "--force"])
    assert rc == 0 and (out / codegen.SOURCE).read_text() != "kept"
    rc, _, err = _run(["codegen", PD_FILE])
    assert rc == 2 and "--out DIR or --ros2-params FILE is required" in err
    rc, _, err = _run(["codegen", PD_FILE, "--out", out, "--ros2-params", out / codegen.HEADER, "--force"])
    assert rc == 2 and "must differ" in err


def _rewritten(tmp_path: Path, change) -> Path:
    content = yaml.safe_load(PD_FILE.read_text())
    change(content)
    content["checksum"]["value"] = canonical_checksum(content)
    p = tmp_path / "changed.yaml"
    p.write_text(yaml.safe_dump(content, sort_keys=False))
    return p


def test_codegen_refuses_in_one_line_and_writes_nothing(tmp_path):
    damaged = tmp_path / "damaged.yaml"
    text = PD_FILE.read_text()
    changed = re.sub(r"kp_rad_per_m: (-?[0-9.]+)", lambda m: f"kp_rad_per_m: {float(m.group(1)) + 0.01:.6f}", text,
                     count=1)
    assert changed != text
    damaged.write_text(changed)
    rc, _, err = _run(["codegen", damaged, "--out", tmp_path / "c1"])
    assert rc == 2 and "checksum mismatch" in err and len(err.strip().splitlines()) == 1
    # a law no reader runs: a two-sample delay (the law holds one pending command); the reader refuses the file
    two = _rewritten(tmp_path, lambda c: c["servo"].update(computation_delay_samples=2))
    rc, _, err = _run(["codegen", two, "--out", tmp_path / "c2", "--ros2-params", tmp_path / "p.yaml"])
    assert rc == 2 and "computation_delay_samples is 2" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c1").exists() and not (tmp_path / "c2").exists() and not (tmp_path / "p.yaml").exists()
    rc, _, err = _run(["codegen", PD_FILE, "--ros2-params", tmp_path / "p.yaml", "--ros2-node", "no spaces"])
    assert rc == 2 and "--ros2-node" in err and not (tmp_path / "p.yaml").exists()
    rc, _, err = _run(["codegen", PD_FILE, "--out", tmp_path / "c3", "--ros2-node", "controller"])
    assert rc == 2 and "give --ros2-params FILE" in err and not (tmp_path / "c3").exists()


def test_every_structure_is_generated():
    """Each structure a parameter file (and so the exporter) can hold has a generator, and the module compiles and
    runs each (the ``law`` fixture's parameters); the parsers' help states the generator's default node."""
    from tuner.model.schema import CONTROLLER

    assert codegen.STRUCTURES == tuple(CONTROLLER.field("structure").choices) == tuple(STRUCTURES)
    sub = next(a for a in tuner.cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for cmd in ("codegen", "export"):
        node = next(a for a in sub.choices[cmd]._actions if a.dest == "ros2_node")
        assert f"default {codegen.DEFAULT_ROS2_NODE};" in node.help


def test_the_documented_c_loop_compiles(cc, pd_codegen, tmp_path):
    """The minimal real-time loop of docs/export-format.md compiles against a generated header."""
    doc = (ROOT / "docs" / "export-format.md").read_text()
    section = doc[doc.index("## Running the law in C"):]
    code = re.search(r"```c\n(.*?)```", section, re.S).group(1)
    (tmp_path / "loop.c").write_text(code)
    r = subprocess.run([cc, *FLAGS, "-I", str(pd_codegen["c"]), "-c", str(tmp_path / "loop.c"), "-o",
                        str(tmp_path / "loop.o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
