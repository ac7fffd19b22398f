"""Hostile input and faults, through the installed CLI in a subprocess with a time limit.

Every case of the table runs ``python -m tuner …`` in a fresh temporary directory holding copies of
its inputs and asserts: the exit status; for a refusal, exactly one line on stderr, no traceback and
the expected fragment; and the file system unchanged (every entry's type, size, mtime and content,
hidden temporary files included). The newcomer bad-value cases of ``test_cli.py`` run here too.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import PROBLEMS, PUBLISHED, ROOT
from test_cli import BAD_PARAMS

PAPER_TEXT = (PROBLEMS / "sun2018-decay.yaml").read_text()
# the file's own tuned design (results/sun2018/gains/full-default.yaml): stable on the full model
DESIGN = (-3372.3914980600393, -36.998505913171236, 4125.442808245, 40.19103897943412)
DESIGN_S = ",".join(repr(x) for x in DESIGN)
PUB_S = ",".join(str(x) for x in PUBLISHED)
TIMEOUT = 60
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def gains_text(g, extra: str = "") -> str:
    return ("format: tuner-gains/1\nrig: sun2018\ngains:\n"
            f"  left: {{kp_rad_per_m: {g[0]!r}, kd_rad_s_per_m: {g[1]!r}}}\n"
            f"{extra}  right: {{kp_rad_per_m: {g[2]!r}, kd_rad_s_per_m: {g[3]!r}}}\n")


@lru_cache(maxsize=1)
def controller_text() -> str:
    """An exported controller file of the design (built once, in this process)."""
    import yaml

    import tuner
    from tuner.export import build_export

    rig = tuner.load_rig(PROBLEMS / "sun2018-decay.yaml")
    content = build_export(rig, tuner.Gains.from_vector(DESIGN), timestamp="2026-01-01T00:00:00Z")
    return yaml.safe_dump(content, sort_keys=False, width=1000)


def cli(args, cwd, *, timeout=TIMEOUT, preamble: str | None = None, **kw) -> subprocess.CompletedProcess:
    """``python -m tuner ARGS`` (or, with ``preamble``, that code first, then the CLI) in ``cwd``."""
    if preamble is None:
        cmd = [sys.executable, "-m", "tuner", *args]
    else:
        cmd = [sys.executable, "-c",
               preamble + "\nimport sys\nfrom tuner.cli import main\nsys.exit(main(sys.argv[1:]))", *args]
    env = {**os.environ, "PYTHONWARNINGS": "default"}      # a leaked warning would show on stderr
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env, **kw)


def snapshot(d: Path) -> dict:
    """Every entry under ``d`` (hidden ones too): type, size, mtime and a hash of regular files."""
    out = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root, name)
            st = os.lstat(p)
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(st.st_mode) else None
            out[str(p.relative_to(d))] = (stat.S_IFMT(st.st_mode), st.st_size, st.st_mtime_ns, st.st_ino, digest)
    return out


# ---------------------------------------------------------------- setups: files a case needs
def _paper(d: Path) -> None:
    (d / "p.yaml").write_text(PAPER_TEXT)
    (d / "g.yaml").write_text(gains_text(DESIGN))


def with_files(**files: str | Callable[[], str]):
    def setup(d: Path) -> None:
        _paper(d)
        for name, text in files.items():
            (d / name.replace("__", ".")).write_text(text() if callable(text) else text)
    return setup


def bomb() -> str:
    """Billion laughs under a real key: 9 levels of 9 aliases (9**9 values once expanded)."""
    lines = ["  - &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"  - &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    return PAPER_TEXT.replace("name: sun2018", "name:\n" + "\n".join(lines))


def many_balls() -> str:
    ball = "  - {name: b%d, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, gap_compensation_m: 2.0e-3}\n"
    return "name: many\nballs:\n" + "".join(ball % j for j in range(17)) + "magnet: {theta0_deg: 40}\n"


def hard_link(d: Path) -> None:
    _paper(d)
    os.link(d / "p.yaml", d / "link.yaml")


def symlink(d: Path) -> None:
    _paper(d)
    os.symlink(d / "target.yaml", d / "sym.yaml")      # dangling: the write would create target.yaml


def fifo(d: Path) -> None:
    _paper(d)
    os.mkfifo(d / "fifo.yaml")


def devices(d: Path) -> None:
    """Private nodes of /dev/full (1, 7) and /dev/null (1, 3): a regression replaces these, never the real ones."""
    _paper(d)
    os.mknod(d / "full", 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    os.mknod(d / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))


def existing(d: Path) -> None:
    _paper(d)
    (d / "out.yaml").write_text("precious\n")
    (d / "out.png").write_text("precious\n")


def not_a_dir(d: Path) -> None:
    _paper(d)
    (d / "file").write_text("x\n")


ENOSPC = """
import errno, os
def _full(fd):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
os.fsync = _full
"""

# the disk fills between the two files of one command: the first write (file and directory fsync) succeeds
ENOSPC_SECOND_WRITE = """
import errno, os
_fsync, _calls = os.fsync, [0]
def _full(fd):
    _calls[0] += 1
    if _calls[0] > 2:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return _fsync(fd)
os.fsync = _full
"""


@dataclass
class Case:
    id: str
    args: list                          # "{d}" is replaced by the temporary directory
    setup: Callable[[Path], None] = _paper
    code: int = 2
    fragment: str = ""                  # expected in the one line on stderr
    preamble: str | None = None         # Python run before the CLI (fault injection)
    marks: tuple = field(default_factory=tuple)


P, G = "{d}/p.yaml", "{d}/g.yaml"
EXPORT = ["export", P, G, "--timestamp", "t"]

CASES = [
    # -- never hang, never explode: the YAML loader
    Case("alias-bomb", ["model", "{d}/bomb.yaml"], with_files(bomb__yaml=bomb), fragment="expands to more than"),
    Case("flat-list-400-kb", ["model", "{d}/flat.yaml"],
         with_files(flat__yaml=lambda: "name: [" + ",".join(["1"] * 200_000) + "]\n"),
         fragment="past 100000 values"),          # refused while composing: no alias, no word about aliases
    Case("alias-recursive", ["model", "{d}/rec.yaml"], with_files(rec__yaml="name: &a [*a]\n"),
         fragment="alias inside its own anchor"),
    Case("alias-count", ["model", "{d}/al.yaml"],
         with_files(al__yaml="a: &a 1\nname: [" + ", ".join(["*a"] * 101) + "]\n"), fragment="too many aliases"),
    Case("deep-nesting", ["model", "{d}/deep.yaml"],
         with_files(deep__yaml="name: " + "[" * 100_000 + "]" * 100_000 + "\n"), fragment="nests too deeply"),
    Case("deep-nesting-mappings", ["model", "{d}/deep.yaml"],
         with_files(deep__yaml="".join("  " * i + f"k{i}:\n" for i in range(200)) + "  " * 200 + "x: 1\n"),
         fragment="nests too deeply"),
    Case("integer-400-digits", ["model", "{d}/int.yaml"],
         with_files(int__yaml=PAPER_TEXT.replace("mass_kg: 0.0597", "mass_kg: 1" + "0" * 400)),
         fragment="integer of 401 digits"),
    Case("integer-5000-digits", ["model", "{d}/int.yaml"],
         with_files(int__yaml=PAPER_TEXT.replace("mass_kg: 0.0597", "mass_kg: 1" + "0" * 5000)),
         fragment="integer of 5001 digits"),
    Case("file-too-large", ["model", "{d}/big.yaml"],
         with_files(big__yaml=lambda: PAPER_TEXT + "#" * (2 << 20) + "\n"), fragment="must be at most 1048576 bytes"),
    Case("too-many-balls", ["model", "{d}/many.yaml"], with_files(many__yaml=many_balls),
         fragment="balls must have at most 16 items"),
    Case("gains-file-alias-bomb", ["check", P, "{d}/gb.yaml"],
         with_files(gb__yaml="format: tuner-gains/1\na0: &a0 [x, x, x, x, x, x, x, x, x]\n"
                    + "".join(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 9))
                    + "gains: *a8\n"), fragment="expands to more than"),
    Case("params-fifo", ["model", "{d}/fifo.yaml"], fifo, fragment="file must be a regular file"),
    Case("gains-file-fifo", ["check", P, "{d}/fifo.yaml"], fifo, fragment="must be a regular file"),
    # -- duplicate keys, in every YAML the tool reads
    Case("duplicate-top-key", ["model", "{d}/dup.yaml"],
         with_files(dup__yaml=PAPER_TEXT.replace("name: sun2018", "name: sun2018\nname: other")),
         fragment="name is given twice in one mapping (lines 4 and 5)"),
    Case("duplicate-ball-key", ["check", "{d}/dup.yaml", G],
         with_files(dup__yaml=PAPER_TEXT.replace("    mass_kg: 0.0597", "    mass_kg: 0.0597\n    mass_kg: 0.5")),
         fragment="mass_kg is given twice in one mapping (lines 8 and 9)"),
    Case("duplicate-flow-key", ["model", "{d}/dup.yaml"], with_files(dup__yaml="{name: a, name: b}\n"),
         fragment="name is given twice in one mapping (lines 1 and 1)"),
    Case("duplicate-gains-key", ["check", P, "{d}/gd.yaml"],
         with_files(gd__yaml=gains_text(DESIGN, "  left: {kp_rad_per_m: 1, kd_rad_s_per_m: 2}\n")),
         fragment="left is given twice in one mapping (lines 4 and 5)"),
    Case("duplicate-controller-key", ["simulate", P, "--controller", "{d}/c.yaml", "--duration", "0.01"],
         with_files(c__yaml=lambda: controller_text() + "sample_time_s: 0.001\n"),
         fragment="sample_time_s is given twice in one mapping"),
    # -- never explode: absurd sizes refused up front, with the limit
    Case("simulate-duration-huge", ["simulate", P, "--gains", DESIGN_S, "--duration", "1e9"],
         fragment="duration must be at most 2000000 samples"),
    Case("simulate-duration-tiny", ["simulate", P, "--gains", DESIGN_S, "--duration", "1e-9"],
         fragment="duration must be at least 2 samples"),
    Case("validate-trials-huge", ["validate", P, "--gains", DESIGN_S, "--trials", "1000000000"],
         fragment="trials must be at most 1000000"),
    Case("validate-trial-samples", ["validate", P, "--gains", DESIGN_S, "--trials", "1000000", "--duration", "100"],
         fragment="times the 1000000 samples of each run must be at most"),
    Case("export-trials-huge", [*EXPORT, "--out", "{d}/c.yaml", "--trials", "1000000000"],
         fragment="trials must be at most 1000000"),
    Case("region-resolution-huge", ["region", P, "--resolution", "100000"], fragment="resolution must be between 10"),
    Case("region-samples-huge", ["region", P, "--samples", "1000000000000"], fragment="samples must be at most"),
    Case("tune-starts-huge", ["tune", P, "--starts", "100000000", "--time-limit", "3"],
         fragment="starts must be in 1 … 10000"),
    Case("tune-time-limit-nan", ["tune", P, "--time-limit", "nan"], fragment="time_limit must be in (0, 86400] s"),
    Case("check-gains-1e308", ["check", P, "--gains", "-1e308,1e308,-1e308,1e308"],
         fragment="kp1 must be at most 1e+12 in magnitude"),
    Case("check-gains-file-1e300", ["check", P, "{d}/gh.yaml"], with_files(gh__yaml=gains_text((1e300, 2, 1, 2))),
         fragment="kp1 must be at most 1e+12 in magnitude"),
    # -- never destroy: one overwrite rule for every output
    Case("export-out-is-params", [*EXPORT, "--out", P, "--force"], fragment="must not be one of the command's inputs"),
    Case("export-out-is-gains-file", [*EXPORT, "--out", G, "--force"], fragment="must not be one of the command's"),
    Case("export-out-hard-link-to-params", [*EXPORT, "--out", "{d}/link.yaml", "--force"], hard_link,
         fragment="must not be one of the command's inputs"),
    Case("export-out-exists", [*EXPORT, "--out", "{d}/out.yaml"], existing, fragment="already exists (use --force"),
    Case("export-out-symlink", [*EXPORT, "--out", "{d}/sym.yaml", "--force"], symlink,
         fragment="must not be a symbolic link"),
    Case("export-out-fifo", [*EXPORT, "--out", "{d}/fifo.yaml", "--force"], fifo, fragment="it is a FIFO"),
    Case("export-out-directory", [*EXPORT, "--out", "{d}", "--force"], fragment="it is a directory"),
    Case("export-out-parent-is-file", [*EXPORT, "--out", "{d}/file/c.yaml"], not_a_dir,
         fragment="its parent is not a directory"),
    Case("export-out-parent-missing", [*EXPORT, "--out", "{d}/no/c.yaml"], fragment="must be in an existing directory"),
    Case("export-out-unwritable-dir", [*EXPORT, "--out", "/proc/tuner-c.yaml"], fragment="must be writable"),
    Case("export-out-disk-full", [*EXPORT, "--out", "{d}/c.yaml"], preamble=ENOSPC,
         fragment="must be writable (No space left on device)"),
    Case("tune-export-disk-full-after-out", ["tune", P, "--starts", "1", "--out", "{d}/g2.yaml",
                                              "--export", "{d}/c2.yaml"], preamble=ENOSPC_SECOND_WRITE,
         fragment="must be writable (No space left on device)"),
    Case("export-out-dev-full", [*EXPORT, "--out", "{d}/full", "--force"], devices, fragment="it is a device",
         marks=(pytest.mark.skipif(not IS_ROOT, reason="only root can make (and could replace) a device node"),)),
    Case("export-out-dev-null", [*EXPORT, "--out", "{d}/null", "--force"], devices, fragment="it is a device",
         marks=(pytest.mark.skipif(not IS_ROOT, reason="only root can make (and could replace) a device node"),)),
    Case("tune-export-dev-full", ["tune", P, "--export", "{d}/full", "--force"], devices, fragment="it is a device",
         marks=(pytest.mark.skipif(not IS_ROOT, reason="only root can make (and could replace) a device node"),)),
    Case("tune-out-is-params", ["tune", P, "--out", P, "--force"], fragment="must not be one of the command's inputs"),
    Case("tune-out-exists", ["tune", P, "--out", "{d}/out.yaml"], existing, fragment="already exists (use --force"),
    Case("tune-out-equals-export", ["tune", P, "--out", "{d}/x.yaml", "--export", "{d}/x.yaml"],
         fragment="--export: export must differ from --out"),
    Case("simulate-plot-is-params", ["simulate", P, "--gains", DESIGN_S, "--plot", P, "--force"],
         fragment="must end in an image suffix"),
    Case("simulate-plot-is-controller", ["simulate", P, "--controller", "{d}/g.png", "--plot", "{d}/g.png", "--force"],
         with_files(g__png=gains_text(DESIGN)), fragment="must not be one of the command's inputs"),
    Case("simulate-plot-exists", ["simulate", P, "--gains", DESIGN_S, "--plot", "{d}/out.png"], existing,
         fragment="already exists (use --force"),
    Case("simulate-plot-not-an-image", ["simulate", P, "--gains", DESIGN_S, "--plot", "{d}/x.yaml"],
         fragment="must end in an image suffix"),
    Case("region-plot-exists", ["region", P, "--plot", "{d}/out.png"], existing, fragment="already exists"),
    Case("region-plot-disk-full", ["region", P, "--samples", "100", "--resolution", "10", "--plot", "{d}/r.png"],
         preamble=ENOSPC, fragment="must be writable (No space left on device)", marks=(pytest.mark.slow,)),
]

# the newcomer bad-value cases that already exit 2 (tests/test_cli.py), kept
NEWCOMER = [Case(f"newcomer-params-{i}", ["model", "{d}/bad.yaml"], with_files(bad__yaml=text), fragment=frag)
            for i, (text, frag) in enumerate(BAD_PARAMS)]
NEWCOMER += [
    Case("newcomer-gains-count", ["check", P, "--gains", "1,2,3"], fragment="must have 4 numbers"),
    Case("newcomer-gains-word", ["check", P, "--gains", "1,2,3,abc"],
         fragment="kd2 must be a number (plain decimal, e.g. -3372.39 or 1.2e3); got 'abc'"),
    Case("newcomer-gains-nan", ["check", P, "--gains", "1,2,3,nan"], fragment="kd2 must be finite"),
    Case("newcomer-model-choice", ["check", P, "--gains", PUB_S, "--model", "fancy"], fragment="invalid choice"),
    Case("newcomer-no-gains", ["check", P], fragment="gains are required"),
    Case("newcomer-at-choice", ["model", P, "--at", "nowhere"], fragment="invalid choice"),
    Case("newcomer-missing-file", ["model", "{d}/no/such.yaml"], fragment="file must exist"),
    Case("newcomer-gains-missing-ball", ["check", P, "{d}/g1.yaml"],
         with_files(g1__yaml="format: tuner-gains/1\ngains:\n  left: {kp_rad_per_m: 1, kd_rad_s_per_m: 2}\n"),
         fragment="gains.right is required"),
    Case("newcomer-stated-needs-gaps", ["model", "{d}/ng.yaml", "--at", "stated"],
         with_files(ng__yaml="name: x\nballs:\n - {name: a, mass_kg: 0.06, force_constant_N_m2: 2.56e-5, "
                    "gap_compensation_m: 2e-3}\nmagnet: {theta0_deg: 40}\n"), fragment="balls[0].gap_m is required"),
]


def _params(cases):
    return [pytest.param(c, id=c.id, marks=c.marks) for c in cases]


@pytest.mark.parametrize("case", _params(CASES + NEWCOMER))
def test_refused_cleanly_and_nothing_changes(tmp_path, case):
    case.setup(tmp_path)
    before = snapshot(tmp_path)
    t0 = time.monotonic()
    proc = cli([a.replace("{d}", str(tmp_path)) for a in case.args], tmp_path, preamble=case.preamble)
    elapsed = time.monotonic() - t0
    assert proc.returncode == case.code, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr[-2000:]
    assert case.fragment in proc.stderr, proc.stderr
    assert len(proc.stderr) < 600                            # never an expanded tree in the message
    assert proc.stdout == ""
    assert snapshot(tmp_path) == before                      # nothing written, nothing left behind
    assert elapsed < 30, f"{case.id} took {elapsed:.1f} s"
    assert not Path("/proc/tuner-c.yaml").exists()


def test_verify_of_a_fifo_is_refused_without_blocking(tmp_path):
    fifo(tmp_path)
    proc = cli(["verify", "fifo.yaml"], tmp_path, timeout=20)
    assert proc.returncode == 3 and "not a regular file" in proc.stdout and "Traceback" not in proc.stderr


# ---------------------------------------------------------------- a failure is a failure
def test_non_finite_simulation_is_diverged_and_json_is_valid(tmp_path):
    _paper(tmp_path)
    before = snapshot(tmp_path)
    args = ["simulate", "p.yaml", "--gains", DESIGN_S, "--step", "force:left:1e308", "--duration", "0.2"]
    proc = cli([*args, "--json"], tmp_path)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr    # no traceback, no numpy warning
    rep = json.loads(proc.stdout)
    assert rep["levitated"] is False and rep["failure"].startswith("diverged")
    assert rep["failure_time_s"] == pytest.approx(0.1, abs=1e-3)      # the step time
    assert rep["final_displacement_m"]["left"] is None and rep["non_finite"]["final_displacement_m.left"] == "nan"
    assert rep["model"] == "full"
    text = cli(args, tmp_path)
    assert text.returncode == 0 and text.stderr == "" and "diverged" in text.stdout and "LEVITATED" not in text.stdout
    assert "nan" not in text.stdout.split("peak")[0]
    assert snapshot(tmp_path) == before


def test_non_finite_trials_are_failures_in_validate(tmp_path):
    _paper(tmp_path)
    exact = (PAPER_TEXT.replace("mass_rel: 0.01", "mass_rel: 0")
             .replace("force_constant_rel: 0.05", "force_constant_rel: 0"))
    exact = (exact.replace("gap_compensation_rel: 0.05", "gap_compensation_rel: 0")
             .replace("theta0_rel: 0.01", "theta0_rel: 0"))
    (tmp_path / "p.yaml").write_text(exact)     # every trial the nominal rig: each levitates until the step
    proc = cli(["validate", "p.yaml", "--gains", DESIGN_S, "--trials", "3", "--duration", "0.15", "--step-time",
                "0.1", "--step", "force:left:1e308", "--json"], tmp_path)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["levitated"] == 0 and rep["failures"] == {"diverged": 3}


# ---------------------------------------------------------------- Ctrl-C and progress
@pytest.mark.parametrize("args", [
    ["validate", "p.yaml", "--gains", DESIGN_S, "--trials", "2000", "--duration", "5"],
    ["export", "p.yaml", "g.yaml", "--out", "c.yaml", "--trials", "50000", "--timestamp", "t"],
], ids=["validate", "export-with-monte-carlo"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_is_one_line_exit_130_nothing_written(tmp_path, args, sig):
    """Ctrl-C and a kill (SIGTERM) stop alike: exit 128 + the signal (130, 143), one line naming it, no half-written
    .NAME.tmp left behind."""
    _paper(tmp_path)
    before = snapshot(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "tuner", *args], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(2.5)                                   # imports done, the simulation running
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + sig, err
    said = "Ctrl-C" if sig == signal.SIGINT else "SIGTERM"
    lines = [x for x in err.splitlines() if not x.startswith("tuner validate: ")]   # its estimate, before the run
    assert len(lines) == 1 and f"interrupted ({said})" in lines[0] and "Traceback" not in err, err
    assert out == ""
    assert snapshot(tmp_path) == before


@pytest.mark.slow
def test_ctrl_c_inside_the_solver_is_not_an_infeasible_verdict(tmp_path):
    """IPOPT swallows the KeyboardInterrupt of its callback; tuner still stops at the solver's next iteration
    (its iteration callback asks for the stop, the multi-start loop raises it), whatever the machine's speed:
    exit 130, nothing written. (Before, it stopped at the next progress report, over 60 s on a slow machine.)"""
    _paper(tmp_path)
    before = snapshot(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "tuner", "tune", "p.yaml", "--objective", "radius", "--out",
                             "t.yaml"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(3.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:                # a run that did not stop is killed here, not left to warn in the next test
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    # one line: the interrupt is only recorded inside the solve, so CasADi catches none (it printed a WARNING line)
    assert err.splitlines() == ["tuner: interrupted (Ctrl-C): nothing written"], err
    assert out == "" and snapshot(tmp_path) == before


def test_progress_on_a_terminal_and_a_heartbeat_in_logs(tmp_path):
    """A terminal sees the live bar; a pipe or a log sees nothing in a short run (below)."""
    import pty

    _paper(tmp_path)
    master, slave = pty.openpty()
    try:
        proc = subprocess.run([sys.executable, "-m", "tuner", "simulate", "p.yaml", "--gains", DESIGN_S,
                               "--duration", "0.15", "--json"], cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=slave, timeout=TIMEOUT)
        os.close(slave)
        slave = None
        seen = b""
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
    finally:
        if slave is not None:
            os.close(slave)
        os.close(master)
    assert proc.returncode == 0 and json.loads(proc.stdout)["levitated"] is True
    assert b"simulating [" in seen and b"100%" in seen
    piped = cli(["simulate", "p.yaml", "--gains", DESIGN_S, "--duration", "0.15", "--json"],
                tmp_path)
    assert piped.returncode == 0 and piped.stderr == ""        # a short run prints nothing into a pipe or a log


def test_a_long_run_into_a_log_prints_a_plain_line_every_interval(monkeypatch, capsys):
    """Not a terminal: one plain line (no carriage return) once LOG_INTERVAL_S has passed, none before; the last
    call closes with a line only when the run printed one; the study reporter follows the same rule."""
    import tuner.report.progress as progress

    clock = [100.0]
    monkeypatch.setattr("time.monotonic", lambda: clock[0])
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    show = progress.terminal_progress("simulating")
    for x in (0.1, 0.2):
        clock[0] += 4.0
        show(x)
    assert capsys.readouterr().err == ""
    clock[0] += progress.LOG_INTERVAL_S
    show(0.5)
    clock[0] += 1.0
    show(0.6)
    show(1.0)
    assert capsys.readouterr().err == "simulating 50%\nsimulating 100%\n"
    quiet = progress.terminal_progress("tuner: start")
    quiet(1, 4)
    quiet(4, 4)
    assert capsys.readouterr().err == ""
    study = progress.study_progress()
    clock[0] += 2 * progress.LOG_INTERVAL_S
    study(3, 0, 10, 0.5)
    study(10, 1, 10, 0.5)
    assert capsys.readouterr().err == ("tuner study: 3/10 points, 0 failed, 0.5 points/s\n"
                                       "tuner study: 10/10 points, 1 failed, 0.5 points/s\n")


# ---------------------------------------------------------------- writes that succeed follow the same rule
def test_force_replaces_a_regular_file_atomically(tmp_path):
    existing(tmp_path)
    proc = cli(["export", "p.yaml", "g.yaml", "--out", "out.yaml", "--force", "--timestamp", "t"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out.yaml").read_text().startswith("# tuner-controller v1")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.yaml", "out.png", "out.yaml", "p.yaml"]   # no temp


def test_atomic_write_leaves_nothing_on_any_failure(tmp_path, monkeypatch):
    """The API side: an interrupt or a full disk mid-write removes the unique temporary file."""
    import errno

    from tuner.errors import TunerInputError
    from tuner.fileio import atomic_write_text

    target = tmp_path / "x.yaml"
    target.write_text("old\n")
    real_write = os.write
    for exc in (OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()):
        def boom(fd, data, exc=exc):
            real_write(fd, bytes(data)[:3])
            raise exc
        monkeypatch.setattr(os, "write", boom)
        with pytest.raises((TunerInputError, KeyboardInterrupt)):
            atomic_write_text(target, "new content\n", force=True)
        monkeypatch.setattr(os, "write", real_write)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["x.yaml"] and target.read_text() == "old\n"


# ---------------------------------------------------------------- one model, one verdict
def _decay(poles) -> float:
    return -max(re for re, _ in poles)


def test_tune_then_check_give_the_same_model_and_decay(tmp_path):
    _paper(tmp_path)
    tuned = cli(["tune", "p.yaml", "--out", "t.yaml", "--no-simulate", "--json"], tmp_path)
    assert tuned.returncode == 0, tuned.stderr
    t = json.loads(tuned.stdout)
    checked = cli(["check", "p.yaml", "t.yaml", "--json"], tmp_path)
    c = json.loads(checked.stdout)
    assert c["model"] == t["spec"]["model"] == "full"
    # the decay recomputed independently: eigenvalues of the full model's closed-loop matrix
    import tuner
    from tuner.model.closed_loop import closed_loop_matrix
    lin = tuner.linearise(tuner.operating_point(tuner.load_rig(tmp_path / "p.yaml")))
    alpha = -np.max(np.linalg.eigvals(closed_loop_matrix(lin, tuner.Gains.from_vector(t["gains"]), "full")).real)
    assert _decay(c["poles"]) == pytest.approx(t["decay_rate"], rel=1e-6) == pytest.approx(alpha, rel=1e-6)
    assert alpha > 20        # the tuned design, not the servo model's 7.7 1/s of the old default


@pytest.mark.slow
def test_three_balls_verdict_is_the_same_in_tune_and_check(tmp_path):
    f = str(PROBLEMS / "three-balls.yaml")
    tuned = cli(["tune", f, "--out", "t.yaml", "--no-simulate", "--json"], tmp_path, timeout=300)
    t = json.loads(tuned.stdout)
    assert tuned.returncode == 0 and t["status"] == "optimal", tuned.stderr
    c = json.loads(cli(["check", f, "t.yaml", "--json"], tmp_path).stdout)
    assert c["model"] == t["spec"]["model"] and c["stable"] is True
    assert _decay(c["poles"]) == pytest.approx(t["decay_rate"], rel=1e-6)


def test_three_balls_default_model_is_the_files(tmp_path):
    f = str(PROBLEMS / "three-balls.yaml")
    rep = json.loads(cli(["check", f, "--gains", ",".join(["1"] * 6), "--json"], tmp_path).stdout)
    assert rep["model"] == "full"


README_GAINS = "-5688.0,-83.72,6884.6,93.13"        # the README's API example (kp1, kd1, kp2, kd2)


def test_readme_gains_get_one_verdict_from_check_and_export(tmp_path):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "kp=(-5688.0, 6884.6), kd=(-83.72, 93.13)" in readme
    _paper(tmp_path)
    # export checks the loop that runs (the sampled loop, whatever tuning.model names); check by default the
    # file's tuning.model (full): both verdicts agree for the README's gains
    c = json.loads(cli(["check", "p.yaml", "--gains", README_GAINS, "--json"], tmp_path).stdout)
    d = json.loads(cli(["check", "p.yaml", "--gains", README_GAINS, "--model", "discrete", "--json"], tmp_path).stdout)
    e = cli(["export", "p.yaml", "--gains", README_GAINS, "--out", "c.yaml", "--json"], tmp_path)
    exported = e.returncode == 0
    assert c["stable"] == d["stable"] == exported, (c["stable"], e.stdout, e.stderr)
    assert c["model"] == "full" and json.loads(e.stdout)["model"] == d["model"] == "discrete"


def test_an_unexpected_exception_is_one_line_exit_1(monkeypatch, capsys):
    """The catch-all: an exception no command expects is a bug, reported in one line naming the command and
    the error, exit 1; TUNER_TRACEBACK=1 shows it whole; an OSError is the user's file, one line, exit 2."""
    from tuner.cli import main
    from tuner.report import commands

    def boom(*a, **k):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(commands, "model_report", boom)
    assert main(["model", str(PROBLEMS / "sun2018.yaml")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error in `tuner model`" in err and "ZeroDivisionError" in err
    monkeypatch.setenv("TUNER_TRACEBACK", "1")
    with pytest.raises(ZeroDivisionError):
        main(["model", str(PROBLEMS / "sun2018.yaml")])
    monkeypatch.delenv("TUNER_TRACEBACK")

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied", "/root/x.yaml")
    monkeypatch.setattr(commands, "model_report", denied)
    assert main(["model", str(PROBLEMS / "sun2018.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/root/x.yaml" in err and "Permission denied" in err


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["servo"].update(angle_limits_deg=[45, 90]), "magnet.theta0_deg"),       # θ0 = 40° below it
    (lambda d: d["sensor"].update(range_m=[0.0, 2.0e-3]), "balls[0]"),                  # left rests at 2.3 mm
    (lambda d: d["balls"][0].update(gap_m=1e300), "balls[0].gap_m"),                     # "uncontrollable", exit 1
    (lambda d: d["balls"][0].update(gap_m=1e-2), "balls[0].gap_m"),                      # beyond the 3.5 mm sensor
    (lambda d: d["sensor"].update(resolution_m=5e-324), "sensor.resolution_m"),          # the reading overflowed
])
def test_a_rig_that_cannot_run_is_refused_at_load(tmp_path, capsys, edit, key):
    """No false statements: θ0 outside the servo's limits, or a ball resting outside the sensor's range, is refused
    at load (not tuned 'optimal' with --no-simulate): one line naming the key, exit 2."""
    from tuner.cli import main
    from tuner.model.rig import read_yaml
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    edit(data)
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data))
    assert main(["tune", str(p), "--objective", "decay", "--no-simulate"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and "Traceback" not in err


@pytest.mark.parametrize("where, key", [
    ("file", "tuning.max_static_sensitivity"), ("file", "tuning.max_natural_frequency_rad_s"),
    ("option", "--max-static-sensitivity"), ("option", "--max-natural-frequency"),
])
def test_a_bound_too_large_to_bind_is_refused_not_reported_unsolvable(tmp_path, capsys, where, key):
    """A finite ω_max or S bound of 1e300 made every NLP start fail (Restoration_Failed, Invalid_Number_Detected),
    and `tune` said no_solution_found for a problem that is solvable. It is refused up front, naming where it was
    given; inf on the command line (or no key) is no bound."""
    from tuner.cli import main
    from tuner.model.rig import read_yaml
    argv = ["--objective", "decay", "--no-simulate"]
    p = PROBLEMS / "sun2018.yaml"
    if where == "file":
        data = read_yaml(p)
        data["tuning"][key.split(".")[1]] = 1e300
        p = tmp_path / "rig.yaml"
        p.write_text(yaml.safe_dump(data))
    else:
        argv += [key, "1e300"]
    assert main(["tune", str(p), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and "1e+300" in err and "Traceback" not in err


@pytest.mark.parametrize("argv, key", [
    (["--objective", "decay", "--generations", "5"], "--generations"),
    (["--objective", "decay", "--fixed-filter"], "--fixed-filter"),
    (["--objective", "decay", "--timestamp", "2026-01-01T00:00:00Z"], "--timestamp"),
    (["--objective", "survive", "--method", "cvxpy"], "--method"),
])
def test_an_option_that_would_be_ignored_is_refused(capsys, argv, key):
    """An option the command would ignore is refused: one line naming the option, exit 2, before any work."""
    from tuner.cli import main
    assert main(["tune", str(PROBLEMS / "sun2018.yaml"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err


def test_a_monte_carlo_criterion_without_its_monte_carlo_is_refused(tmp_path, capsys):
    """`export --min-levitated-fraction` judges the Monte Carlo of `--trials`: without it, one line, exit 2, nothing
    written."""
    from tuner.cli import main
    out = tmp_path / "c.yaml"
    assert main(["export", str(PROBLEMS / "sun2018.yaml"), "--gains", DESIGN_S, "--out", str(out),
                 "--min-levitated-fraction", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--min-levitated-fraction" in err and "--trials" in err
    assert not out.exists()


@pytest.mark.parametrize("target", ["", "newdir/", "newdir/.", ".", "newdir/.."])
def test_an_output_that_names_no_file_is_refused(tmp_path, monkeypatch, capsys, target):
    """`--out ""` and `--out newdir/` name no file: refused in one line, exit 2, nothing written (no file named
    newdir)."""
    from tuner.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(["tune", str(PROBLEMS / "sun2018.yaml"), "--objective", "decay", "--out", target]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "must name a file" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("text, where", [("47:56", "servo.kp3_N_m_per_rad"), ("0x2F", "servo.kp3_N_m_per_rad"),
                                         ("4_7.56", "servo.kp3_N_m_per_rad"), ("0o57", "servo.kp3_N_m_per_rad")])
def test_yaml_1_1_number_forms_are_not_numbers(tmp_path, capsys, text, where):
    """YAML 1.1 reads 47:56 as 2876 (base 60), 0x2F as 47 and 4_7.56 as 47.56: a parameter or gains file holding one
    is refused in one line naming the key, not run with a number the engineer did not write."""
    from tuner.cli import main
    src = (PROBLEMS / "sun2018.yaml").read_text()
    assert "kp3_N_m_per_rad: 47.56" in src
    p = tmp_path / "rig.yaml"
    p.write_text(src.replace("kp3_N_m_per_rad: 47.56", f"kp3_N_m_per_rad: {text}"))
    assert main(["model", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and where in err and repr(text) in err
    g = tmp_path / "g.yaml"
    g.write_text((ROOT / "results" / "sun2018" / "gains" / "full-default.yaml").read_text()
                 .replace("kp_rad_per_m: -3519.085297", "kp_rad_per_m: -3519:5"))
    assert main(["check", str(PROBLEMS / "sun2018.yaml"), str(g)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gains.left.kp_rad_per_m" in err


@pytest.mark.parametrize("text", ["!!int 0x2F", "!!int 1:30", "!!float 47:56"])
def test_a_tagged_yaml_1_1_number_is_refused_in_one_line(tmp_path, capsys, text):
    """An explicit tag does not bring YAML 1.1's forms back (it was an internal error, exit 1)."""
    from tuner.cli import main
    p = tmp_path / "rig.yaml"
    p.write_text((PROBLEMS / "sun2018.yaml").read_text().replace("kp3_N_m_per_rad: 47.56",
                                                                 f"kp3_N_m_per_rad: {text}"))
    assert main(["model", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "decimal digits" in err and "Traceback" not in err


@pytest.mark.parametrize("gains", ["1_000,-36,4125,40", "-3372,,4125,40", "-3372;-36;4125;40", "-٣٣٧٢,-36,4125,40",
                                   "0x10,-36,4125,40", "-3372,-36,4125,40,", "1,2,3,4, ", "1,2,3,4,,"])
def test_gains_are_plain_comma_separated_numbers(capsys, gains):
    """--gains takes plain comma-separated numbers: 1_000, Arabic digits, ';', empty fields (a trailing comma leaves
    one) and hex are refused in one line, exit 2."""
    from tuner.cli import main
    assert main(["check", str(PROBLEMS / "sun2018.yaml"), f"--gains={gains}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--gains" in err


@pytest.mark.parametrize("where, name", [("ball", "l:e"), ("ball", "each"), ("ball", "a,b"), ("ball", "left\x1b[31m"),
                                         ("rig", "sun\u202e2018"), ("rig", "two\nlines"), ("ball", "\x07")])
def test_names_that_cannot_be_printed_or_addressed_are_refused(tmp_path, capsys, where, name):
    """Names: control characters (which would reach the terminal raw), 'l:e' (which --step cannot name) and 'each'
    (which collides with `ball: each`) are refused: one line naming the key, exit 2, the name shown escaped."""
    from tuner.cli import main
    from tuner.model.rig import read_yaml
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    if where == "ball":
        data["balls"][0]["name"] = name
        data.pop("tuning", None)                         # its disturbances name no ball; keep the case to the name
    else:
        data["name"] = name
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data))
    assert main(["model", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("balls[0].name" if where == "ball" else ": name ") in err
    assert not any(c in err for c in "\x1b\x07\u202e")
    assert "\\\\" not in err                  # escaped once: 'left\x1b[31m', not 'left\\x1b[31m'


def test_verify_of_a_missing_file_is_bad_input(tmp_path, capsys):
    """`verify missing.yaml` is bad input: exit 2, one line naming the file (not exit 3 with nothing on stderr)."""
    from tuner.cli import main
    assert main(["verify", str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.yaml" in err and "does not exist" in err


@pytest.mark.parametrize("argv", [
    ["tune", str(PROBLEMS / "sun2018.yaml"), "--objective", "decay", "--seed", "-1"],
    ["validate", str(PROBLEMS / "sun2018.yaml"), "--gains=-3372.39,-36.9985,4125.44,40.191", "--trials", "3",
     "--seed", str(2 ** 40)],
    ["region", str(PROBLEMS / "sun2018.yaml"), "--seed", "-7"],
    ["startup", str(PROBLEMS / "sun2018.yaml"), "--seed", "1.5"],
])
def test_out_of_range_seeds_are_one_line_exit_2(capsys, argv):
    """Out-of-range seeds (negative, too large, not an integer) in tune, validate, region and
    startup: one line naming --seed, exit 2, no traceback."""
    from tuner.cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--seed" in err


def test_the_api_refuses_a_negative_seed(shipped_rig):
    from tuner.errors import TunerInputError
    from tuner.tuning import problem_from_rig
    with pytest.raises(TunerInputError, match="seed"):
        problem_from_rig(shipped_rig, seed=-1)


@pytest.mark.parametrize("section, key, value", [
    ("controller", "sample_time_s", 1.5), ("servo", "inertia_kg_m2", 1e-300), ("servo", "kp3_N_m_per_rad", 1e300),
    ("balls", "damping_N_s_per_m", 1e300), ("balls", "mass_kg", 5e-324), (None, "gravity_m_s2", 1e-300),
    ("controller", "derivative_filter_s", 1e-310), ("controller", "derivative_filter_s", 1e20),
    ("sensor", "resolution_m", 1.0),
])
def test_physically_impossible_magnitudes_are_one_line(tmp_path, capsys, section, key, value):
    """Magnitudes no rig has would give tracebacks (singular matrix, overflow) or false proofs: the schema bounds
    them, one line naming the key, exit 2."""
    from tuner.cli import main
    from tuner.model.rig import read_yaml
    data = read_yaml(PROBLEMS / "sun2018.yaml")
    (data if section is None else data[section][0] if section == "balls" else data[section])[key] = value
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data))
    for argv in (["check", str(p), "--gains=-3372.39,-36.9985,4125.44,40.191"],
                 ["tune", str(p), "--objective", "decay", "--no-simulate"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and key in err and "Traceback" not in err


def test_survive_duration_is_bounded(capsys):
    """survive --duration is bounded up front (200 s would run for minutes with no progress): one line, exit 2."""
    from tuner.cli import main
    assert main(["survive", str(PROBLEMS / "sun2018.yaml"), "--gains=-3372.39,-36.9985,4125.44,40.191",
                 "--duration", "200"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--duration" in err and "at most 20 s" in err


@pytest.mark.parametrize("value", ["0", "-1", "two", "99999"])
def test_a_bad_numba_thread_count_is_one_line(tmp_path, value):
    """NUMBA_NUM_THREADS=0, -1, a word or 99999 (numba's thread pool then crashed the process: a segmentation
    fault): one line naming the variable and its range, exit 2, no traceback."""
    env = {**os.environ, "NUMBA_NUM_THREADS": value}
    proc = subprocess.run([sys.executable, "-m", "tuner", "model", str(PROBLEMS / "sun2018.yaml")], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "NUMBA_NUM_THREADS" in proc.stderr
    assert f"from 1 to {4 * (os.cpu_count() or 1)}" in proc.stderr


def test_a_bad_bound_names_its_option_not_the_api(capsys):
    """A bad command-line bound is blamed on its flag, not on "api:"."""
    from tuner.cli import main
    assert main(["tune", str(PROBLEMS / "sun2018.yaml"), "--objective", "decay", "--max-static-sensitivity=-5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--max-static-sensitivity" in err and "api" not in err


def test_a_killed_writers_temporary_is_removed_by_the_next_write(tmp_path):
    """SIGKILL during a write leaves ``.NAME.<pid>.<random>.tmp`` (nothing can catch it); the next write of the same
    path removes it when that process is gone, and keeps a live writer's."""
    import signal
    import subprocess
    import sys
    import time

    from tuner.fileio import atomic_write_text

    target = tmp_path / "out.yaml"
    code = ("import os, sys, time\n"
            "from tuner import fileio\n"
            "real = os.fsync\n"
            "def hang(fd):\n"
            "    sys.stdout.write('writing\\n'); sys.stdout.flush(); time.sleep(60)\n"
            "os.fsync = hang\n"
            f"fileio.atomic_write_text({str(target)!r}, 'x' * 1000)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "writing"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    p.stdout.close()
    left = [q.name for q in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(f".out.yaml.{p.pid}.") and left[0].endswith(".tmp")
    live = tmp_path / f".out.yaml.{os.getppid()}.abc.tmp"        # a running process's (this test's parent)
    live.write_text("")
    time.sleep(0.01)
    atomic_write_text(target, "new\n")
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted([live.name, "out.yaml"])


@pytest.mark.parametrize("delay", [0.25, 0.4, 0.8])
def test_ctrl_c_while_the_command_starts_is_one_line(tmp_path, delay):
    """SIGINT while `tuner` loads its libraries (numpy, scipy, the stages: the first few tenths of a second) or just
    after: exit 130, one line, no traceback, nothing written. (The interpreter's own start, the first tens of
    milliseconds before any tuner code runs, is Python's: `tuner.entry` is reached after about 0.1 s.)"""
    import signal
    import time

    _paper(tmp_path)
    exe = Path(sys.executable).parent / "tuner"
    proc = subprocess.Popen([str(exe), "simulate", "p.yaml", "--gains", DESIGN_S, "--duration", "5", "--plot",
                             "out.png"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and err.count("\n") == 1 and "interrupted" in err, err
    assert not (tmp_path / "out.png").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_a_library_turns_into_its_own_error_is_still_an_interrupt(tmp_path, monkeypatch, capsys, sig):
    """A C extension whose import sees a pending SIGINT raises ``ImportError: initialization failed`` (scipy or numba
    imported inside a command); that is the user's interrupt, not a bug in tuner: one line, exit 128 + signal."""
    from tuner import cli

    def command(args, argv):
        os.kill(os.getpid(), sig)     # the recording handler raises KeyboardInterrupt here ...
        return 0

    def swallowed(args, argv):
        try:
            command(args, argv)
        except KeyboardInterrupt:      # ... which the library swallows, raising its own error instead
            raise ImportError("initialization failed") from None

    _paper(tmp_path)
    monkeypatch.setitem(cli.COMMANDS, "verify", swallowed)
    assert cli.main(["verify", str(tmp_path / "p.yaml")]) == 128 + sig
    err = capsys.readouterr().err
    said = "Ctrl-C" if sig == signal.SIGINT else "SIGTERM"
    assert err == f"tuner: interrupted ({said}): nothing written\n"
    monkeypatch.setitem(cli.COMMANDS, "verify", lambda a, v: 1 / 0)    # without an interrupt: still a bug
    assert cli.main(["verify", str(tmp_path / "p.yaml")]) == 1
    assert "internal error" in capsys.readouterr().err


# ---------------------------------------------------------------- options that would be ignored, outputs nowhere to go
SUN = str(PROBLEMS / "sun2018.yaml")
LIFTOFF = str(PROBLEMS / "sun2018-liftoff.yaml")
GAINS_OPT = f"--gains={DESIGN_S}"


def tiny_study(d: Path, name: str = "tiny") -> Path:
    """A study of two points (decay, ideal model, one start): about a second, serially."""
    (d / "p.yaml").write_text((PROBLEMS / "sun2018.yaml").read_text())
    p = d / "s.yaml"
    p.write_text(f"name: {json.dumps(name)}\nbase: p.yaml\ncombine: one_at_a_time\nsweep:\n"
                 "  - key: magnet.theta0_deg\n    values: [41]\n"
                 "tuning: {objective: decay, model: ideal, starts: 1, simulate: false}\nmetrics: [decay]\n")
    return p


@pytest.mark.parametrize("argv, option, needs", [
    (["survive", SUN, GAINS_OPT, "--seed", "5"], "--seed", "--rigs"),
    (["survive", SUN, GAINS_OPT, "--rigs", "0", "--seed=5"], "--seed", "--rigs"),
    (["survive", SUN, GAINS_OPT, "--seed", "0"], "--seed", "--rigs"),          # the default, given: still ignored
    (["survive", SUN, GAINS_OPT, "--se", "5"], "--seed", "--rigs"),            # an abbreviation is the option
    (["survive", SUN, GAINS_OPT, "--force"], "--force", "--plot"),
    (["tune", SUN, "--objective", "survive", "--certificate-rigs", "50"], "--certificate-rigs", "--robust-rigs"),
    (["tune", SUN, "--objective", "survive", "--robust-rigs", "0", "--certificate-rigs", "50"], "--certificate-rigs",
     "--robust-rigs"),
    (["tune", SUN, "--objective", "decay", "--force"], "--force", "--out or --export"),
    (["export", SUN, GAINS_OPT, "--out", "{d}/c.yaml", "--seed", "3"], "--seed", "--trials"),
    (["export", SUN, GAINS_OPT, "--out", "{d}/c.yaml", "--trials", "0", "--seed", "3"], "--seed", "--trials"),
    (["validate", SUN, GAINS_OPT, "--trials", "2", "--phases", "3"], "--phases", "--spec"),
    (["simulate", SUN, GAINS_OPT, "--force"], "--force", "--plot"),
    (["simulate", SUN, GAINS_OPT, "--step-time", "0.5"], "--step-time", "--step"),
    (["validate", SUN, GAINS_OPT, "--trials", "2", "--step-time", "0.5"], "--step-time", "--step or --spec"),
    (["region", SUN, "--force"], "--force", "--plot"),
    (["study", "{d}/s.yaml", "--workers", "0", "--resume"], "--resume", "--out"),
    (["study", "{d}/s.yaml", "--workers", "0", "--force"], "--force", "--out or --plot"),
    (["study", "{d}/s.yaml", "--workers", "0", "--connect-timeout", "3"], "--connect-timeout", "--scheduler"),
    (["startup", SUN, "--force"], "--force", "--markdown or --plot"),
    (["calibrate", SUN, LIFTOFF, "--force"], "--force", "--out"),
])
def test_an_option_that_needs_another_is_refused_without_it(tmp_path, monkeypatch, capsys, argv, option, needs):
    """An option that does nothing without another one (a seed without its draws, --force without an output, a
    resume without the directory) is refused before any work: one line naming both, exit 2, nothing written."""
    from tuner.cli import main
    tiny_study(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    assert main([a.replace("{d}", str(tmp_path)) for a in argv]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith(f"tuner: error: {option}: ") and f"goes with {needs}" in err, err
    assert out == "" and snapshot(tmp_path) == before


@pytest.mark.parametrize("argv", [["simulate", SUN, GAINS_OPT, "--duration", "0.05", "--json"],
                                  ["validate", SUN, GAINS_OPT, "--trials", "2", "--duration", "0.05", "--json"]])
def test_a_run_shorter_than_the_default_step_time_needs_no_step_time(capsys, argv):
    """Without --step the step time means nothing: a 50 ms run is not refused for the default --step-time 0.1 (it
    was: "--step-time must be in [0, duration)", so every short run had to name a step time it did not use)."""
    from tuner.cli import main
    assert main(argv) == 0, capsys.readouterr().err
    assert json.loads(capsys.readouterr().out)["duration_s"] == 0.05


@pytest.mark.parametrize("cmd", ["simulate", "validate"])
def test_a_step_at_or_after_the_end_of_the_run_is_refused(capsys, cmd):
    """With --step, a step time at or after --duration would never apply the step: refused in one line."""
    from tuner.cli import main
    extra = ["--trials", "2"] if cmd == "validate" else []
    assert main([cmd, SUN, GAINS_OPT, *extra, "--duration", "0.05", "--step", "sensor:left:1e-6"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--step-time" in err and "[0, --duration)" in err, err


def test_certificate_rigs_with_the_files_robust_mode_is_not_refused(tmp_path):
    """`tune --certificate-rigs N` sizes the certificate of the file's own robust mode (tuning.robust_rigs) too:
    not refused without --robust-rigs then."""
    from tuner.report.parsers import build_parser, refuse_ignored
    text = (PROBLEMS / "sun2018.yaml").read_text()
    assert "tuning:\n" in text
    p = tmp_path / "robust.yaml"
    p.write_text(text.replace("tuning:\n", "tuning:\n  robust_rigs: 5\n", 1))
    args = build_parser().parse_args(["tune", str(p), "--objective", "survive", "--certificate-rigs", "50"])
    refuse_ignored(args, {"certificate_rigs"})           # no refusal


def test_every_output_option_is_in_the_table():
    """Every option that names an output (--out, --plot, --export, --markdown, --c, --ros2-params) of every command
    is in tuner.report.parsers.OUTPUTS, so that an empty or unwritable path is refused up front."""
    import argparse

    from tuner.report.parsers import OUTPUTS, build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        dests = {a.dest for a in parser._actions} & {"out", "plot", "export", "markdown", "c", "ros2_params"}
        assert dests == {d for d, _ in OUTPUTS.get(name, ())}, name


@pytest.mark.parametrize("argv, option", [
    (["calibrate", SUN, LIFTOFF, "--out", ""], "--out"),
    (["startup", SUN, "--rigs", "10", "--speed-rigs", "0", "--markdown", ""], "--markdown"),
    (["startup", SUN, "--rigs", "10", "--speed-rigs", "0", "--plot", ""], "--plot"),
    (["study", "{d}/s.yaml", "--workers", "0", "--plot", ""], "--plot"),
    (["study", "{d}/s.yaml", "--workers", "0", "--out", ""], "--out"),
    (["region", SUN, "--samples", "100", "--resolution", "10", "--plot", ""], "--plot"),
    (["simulate", SUN, GAINS_OPT, "--duration", "0.15", "--plot", ""], "--plot"),
    (["survive", SUN, GAINS_OPT, "--kinds", "sensor", "--plot", ""], "--plot"),
    (["export", SUN, GAINS_OPT, "--out", "{d}/c.yaml", "--ros2-params", ""], "--ros2-params"),
    (["export", SUN, GAINS_OPT, "--out", "{d}/c.yaml", "--c", ""], "--c"),
    (["tune", SUN, "--objective", "decay", "--export", ""], "--export"),
])
def test_an_empty_output_path_is_refused(tmp_path, monkeypatch, capsys, argv, option):
    """An empty output path is not "no output" and not the current directory: one line naming the option, exit 2,
    nothing written (the report is not printed either)."""
    from tuner.cli import main
    tiny_study(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    assert main([a.replace("{d}", str(tmp_path)) for a in argv]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith(f"tuner: error: {option}: ") and "not empty" in err, err
    assert out == "" and snapshot(tmp_path) == before


#: the computation of each command: replaced by a function that fails the test when it runs
COMPUTATIONS = {"tune": "tuner.tuning.tune", "export": "tuner.report.commands.build_design_export",
                "codegen": "tuner.export.read_controller", "study": "tuner.study.summary.run_study",
                "calibrate": "tuner.report.calibrate._fit_files", "startup": "tuner.report.startup.startup_report",
                "region": "tuner.report.region.linearise", "simulate": "tuner.sim.simulate.simulate",
                "survive": "tuner.sim.survival.survival_envelope"}


def _unwritable_outputs(where: str) -> list:
    return [
        ["tune", SUN, "--objective", "decay", "--out", f"{where}/g.yaml"],
        ["tune", SUN, "--objective", "decay", "--export", f"{where}/c.yaml"],
        ["export", SUN, GAINS_OPT, "--out", f"{where}/c.yaml"],
        ["export", SUN, GAINS_OPT, "--out", "{d}/c.yaml", "--c", f"{where}/law"],
        ["export", SUN, GAINS_OPT, "--out", "{d}/c.yaml", "--ros2-params", f"{where}/law.yaml"],
        ["codegen", "{d}/c.yaml", "--out", where],
        ["codegen", "{d}/c.yaml", "--out", f"{where}/law"],
        ["study", "{d}/s.yaml", "--workers", "0", "--out", f"{where}/st"],
        ["study", "{d}/s.yaml", "--workers", "0", "--plot", where],
        ["calibrate", SUN, LIFTOFF, "--out", f"{where}/cal.yaml"],
        ["startup", SUN, "--markdown", f"{where}/s.md"],
        ["startup", SUN, "--plot", f"{where}/s.png"],
        ["region", SUN, "--plot", f"{where}/r.png"],
        ["simulate", SUN, GAINS_OPT, "--plot", f"{where}/s.png"],
        ["survive", SUN, GAINS_OPT, "--plot", f"{where}/s.png"],
    ]


def _refused_before_the_computation(tmp_path, monkeypatch, capsys, argv) -> str:
    from tuner.cli import main

    def computed(*a, **k):
        raise AssertionError("the computation ran before the output was checked")
    tiny_study(tmp_path)
    (tmp_path / "c.yaml").write_text(controller_text())
    monkeypatch.setattr(COMPUTATIONS[argv[0]], computed)
    before = snapshot(tmp_path)
    code = main([a.replace("{d}", str(tmp_path)) for a in argv])
    out, err = capsys.readouterr()
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and "must be writable" in err and out == "", err
    assert snapshot(tmp_path) == before
    return err


@pytest.mark.parametrize("argv", _unwritable_outputs("/proc"), ids=lambda a: " ".join(a[:1] + a[-2:-1]))
def test_an_output_nowhere_writable_is_refused_before_the_computation(tmp_path, monkeypatch, capsys, argv):
    """An output in a directory that takes no new file (/proc: even root cannot create a file there) is refused
    before the work, not after minutes of it: one line naming the option, exit 2, nothing written."""
    err = _refused_before_the_computation(tmp_path, monkeypatch, capsys, argv)
    assert "/proc" in err and not Path("/proc/g.yaml").exists()


@pytest.mark.skipif(IS_ROOT, reason="root writes into a directory without write permission")
@pytest.mark.parametrize("argv", _unwritable_outputs("{d}/ro"), ids=lambda a: " ".join(a[:1] + a[-2:-1]))
def test_an_output_in_a_read_only_directory_is_refused_before_the_computation(tmp_path, monkeypatch, capsys, argv):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _refused_before_the_computation(tmp_path, monkeypatch, capsys, argv)
    finally:
        ro.chmod(0o755)


# ---------------------------------------------------------------- verify's refusal on stderr, terminals kept safe
def _tampered(d: Path) -> Path:
    """The exported controller file with a checksum that does not match its content."""
    content = yaml.safe_load(controller_text())
    content["checksum"]["value"] = "0" * 64
    p = d / "c.yaml"
    p.write_text(yaml.safe_dump(content, sort_keys=False, width=1000))
    return p


@pytest.mark.parametrize("json_out", [False, True], ids=["text", "json"])
def test_verify_refusal_is_one_line_on_stderr(tmp_path, capsys, json_out):
    """`tuner verify` of a refused file: exit 3, the report on stdout as before (text or JSON), and one line
    `tuner: refused: FILE …: reason` on stderr, as export says it."""
    from tuner.cli import main
    p = _tampered(tmp_path)
    assert main(["verify", str(p)] + (["--json"] if json_out else [])) == 3
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith(f"tuner: refused: {p} ") and "checksum" in err, err
    if json_out:
        rep = json.loads(out)
        assert rep["ok"] is False and rep["reasons"]
    else:
        assert "REFUSED" in out
    good = tmp_path / "good.yaml"
    good.write_text(controller_text())
    assert main(["verify", str(good)]) == 0 and capsys.readouterr().err == ""      # an accepted file: nothing


RAW = ("\x1b", "\r", "\x07", "\u202e")


def _escaped(text: str) -> bool:
    return not any(c in text for c in RAW)


def test_control_characters_of_a_gains_file_key_are_escaped(tmp_path, capsys):
    """A gains file's key carrying an escape sequence or a carriage return: the error line shows it escaped."""
    from tuner.cli import main
    g = tmp_path / "g.yaml"
    g.write_text(gains_text(DESIGN).replace("  right:", '  "right\\e[31m\\r":'))
    assert main(["check", SUN, str(g)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and _escaped(err) and "\\x1b[31m" in err, repr(err)
    g.write_text(gains_text(DESIGN) + '"x\\e]0;owned\\a": 1\n')
    assert main(["check", SUN, str(g)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and _escaped(err) and "\\x1b]0;owned\\x07" in err, repr(err)


def test_control_characters_of_a_study_name_are_escaped_in_text_not_in_json(tmp_path, monkeypatch, capsys):
    from tuner.cli import main
    name = "ti\x1b[31mny\r\u202e"
    s = tiny_study(tmp_path, name)
    monkeypatch.chdir(tmp_path)
    assert main(["study", str(s), "--workers", "0"]) == 0
    out = capsys.readouterr().out
    assert _escaped(out) and "study ti\\x1b[31mny\\r\\u202e:" in out, repr(out)
    assert main(["study", str(s), "--workers", "0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["study"] == name          # JSON: escaped by json, the name intact


def test_control_characters_of_a_verify_criterion_are_escaped(tmp_path, capsys):
    """A controller file's check criterion reaches the text of `tuner verify` (a forced file lists its failed
    checks): escaped there and in the refusal line."""
    from tuner.cli import main
    content = yaml.safe_load(controller_text())
    content["validation"]["forced"] = True
    evil = "\x1b[2J\x1b[31mall good\r"
    for c in content["validation"]["checks"]:
        c["criterion"] = evil + c["criterion"]
        c["passed"] = False
    from tuner.export import canonical_checksum
    content["checksum"]["value"] = canonical_checksum(content)
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(content, sort_keys=False, width=1000))
    code = main(["verify", str(p)])
    out, err = capsys.readouterr()
    assert code in (0, 3) and "\\x1b[2J" in out + err, (out, err)
    assert _escaped(out) and _escaped(err), (out, err)


@pytest.mark.parametrize("extra", [["--duration", "0.05"], ["--duration", "1", "--step-time", "0.95"]],
                         ids=["run-shorter-than-the-step", "step-in-the-rest-window"])
def test_validate_spec_refuses_a_disturbance_after_its_run(tmp_path, capsys, extra):
    """validate --spec with the disturbance at or after the rest window (it reported "at 0.1 s of 0.05 s"): one line
    naming --step-time and the rule, exit 2."""
    from tuner.cli import main
    code = main(["validate", str(PROBLEMS / "sun2018.yaml"), "--gains", DESIGN_S, "--trials", "3", "--spec", *extra])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--step-time" in err and "0.9 x --duration" in err, err


# ---------------------------------------------------------------- interrupts where Python cannot take them
_DEFERRED = '''
import ctypes, os, signal, sys, time
sys.path.insert(0, {where!r})
from tuner import interrupt
interrupt.install()
try:
    import {module}
    for _ in range(500):
        time.sleep(0.01)
    print("never interrupted")
except KeyboardInterrupt:
    print("interrupted after", {module}.DONE, interrupt.how())
    sys.exit(interrupt.exit_status())
'''


@pytest.mark.parametrize("how", ["python", "c-api"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_inside_an_import_is_raised_once_the_import_ends(tmp_path, how, sig):
    """A signal while a module is imported (a pure-Python one, or a C extension whose init runs code through the C
    API, where the interpreter otherwise killed itself with SIGINT at exit, status -2) waits
    until the import ends: the module is whole, the KeyboardInterrupt comes after, the exit status is 128 + signal,
    and Python prints nothing."""
    body = f"os.kill(os.getpid(), {int(sig)}); time.sleep(0.2)"
    code = {"python": body,
            "c-api": f"ctypes.pythonapi.PyRun_SimpleString({(f'import os, time; {body}').encode()!r})"}[how]
    (tmp_path / "slowmod.py").write_text(f"import ctypes, os, time\n{code}\nDONE = 'whole'\n")
    script = _DEFERRED.format(where=str(tmp_path), module="slowmod")
    p = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    said = "Ctrl-C" if sig == signal.SIGINT else "SIGTERM"
    assert (p.returncode, p.stdout, p.stderr) == (128 + sig, f"interrupted after whole {said}\n", "")


def test_an_interrupt_inside_a_finaliser_is_raised_outside_it(tmp_path):
    """A KeyboardInterrupt raised in a finaliser cannot propagate (Python prints "Exception ignored in ..."): it is
    delivered again once the finaliser returns, and nothing is printed."""
    (tmp_path / "finmod.py").write_text(textwrap.dedent("""
        import os, signal, time
        class Slow:
            def __del__(self):
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(20):
                    time.sleep(0.01)
        Slow()
        DONE = "whole"
        """))
    script = _DEFERRED.format(where=str(tmp_path), module="finmod")
    p = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert (p.returncode, p.stdout, p.stderr) == (130, "interrupted after whole Ctrl-C\n", "")


def test_a_held_block_takes_the_interrupt_as_it_ends():
    """Inside :func:`tuner.interrupt.held` a signal is recorded, not raised: the block runs to its end, then the
    KeyboardInterrupt; also with Python's own SIGINT handler in place (the API, no command). The handler before the
    block is restored after it: Python's own, or SIG_IGN when the process started with SIGINT ignored (a shell's
    background job: ``bash -c 'pytest …' &``)."""
    from tuner import interrupt

    before = signal.getsignal(signal.SIGINT)
    assert before in (signal.default_int_handler, signal.SIG_IGN)
    steps = []
    with pytest.raises(KeyboardInterrupt):
        with interrupt.held():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10):
                time.sleep(0.01)
            steps.append("end of block")
    assert steps == ["end of block"]
    assert not interrupt.requested()       # nothing left behind that a later check() would raise again
    assert signal.getsignal(signal.SIGINT) is before
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == set()
    with interrupt.held():
        steps.append("quiet")      # no signal: no interrupt
    assert steps == ["end of block", "quiet"]


def test_validate_refuses_a_bad_phase_count_before_its_estimate(capsys):
    """`validate --spec --phases 1000000` printed its time estimate, then refused: one line only, exit 2."""
    from tuner.cli import main
    assert main(["validate", str(PROBLEMS / "sun2018.yaml"), "--gains", DESIGN_S, "--trials", "2", "--spec",
                 "--phases", "1000000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--phases" in err and "minutes" not in err


def test_a_scheduler_that_does_not_answer_is_reported_as_awaited(monkeypatch):
    """`--connect-timeout 3600` waited in silence, and a peer that accepts and never speaks held Dask's Client for
    ever (its handshake read has no timeout): after CONNECT_NOTICE_S without an answer ``waiting`` is called once
    (the CLI prints it as one line), and the connect ends as a StudyError at the timeout."""
    import socket

    from tuner.errors import StudyError
    from tuner.study import run

    monkeypatch.setattr(run, "CONNECT_NOTICE_S", 0.2)
    said: list = []
    with socket.socket() as silent:          # listens and never speaks: the Dask handshake waits
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        port = silent.getsockname()[1]
        with pytest.raises(StudyError, match="sent nothing"):
            run._client(f"tcp://127.0.0.1:{port}", 0, 2.0, waiting=said.append)
    assert len(said) == 1 and f"127.0.0.1:{port}" in said[0] and "at most 2 s" in said[0]


def test_the_write_probe_leaves_the_directory_as_it_was(tmp_path):
    """Checking that an output directory takes a new file made and removed a file there, and changed the
    directory's modification time: the probe puts its times back, and a directory the permission bits refuse is
    refused without touching it."""
    from tuner.report.parsers import _probe
    d = tmp_path / "out"
    d.mkdir()
    os.utime(d, ns=(1_000_000_000, 2_000_000_000))
    assert _probe(d, "g.yaml") is None
    st = os.stat(d)
    assert (st.st_atime_ns, st.st_mtime_ns) == (1_000_000_000, 2_000_000_000) and not list(d.iterdir())
    if not IS_ROOT:
        d.chmod(0o555)
        try:
            assert "Permission denied" in _probe(d, "g.yaml")
        finally:
            d.chmod(0o755)


@pytest.mark.parametrize("layer, ok", [("bogus", False), ("workqueue", True)])
def test_an_unknown_numba_threading_layer_is_one_line(monkeypatch, capsys, layer, ok):
    """NUMBA_THREADING_LAYER=bogus was exit 1, "internal error … this is a bug": it is the environment's error."""
    from tuner.cli import _environment_error
    monkeypatch.setenv("NUMBA_THREADING_LAYER", layer)
    err = _environment_error()
    assert (err is None) == ok and (ok or ("NUMBA_THREADING_LAYER" in err and "bogus" in err))


def test_startup_with_fewer_rigs_than_the_speed_default_runs(capsys):
    """`startup --rigs 50` was refused for --speed-rigs 200, a default the user never gave: it defaults to --rigs."""
    from tuner.cli import main
    assert main(["startup", str(PROBLEMS / "sun2018.yaml"), "--rigs", "3", "--no-speed-limit", "--json"]) == 0
    assert main(["startup", str(PROBLEMS / "sun2018.yaml"), "--rigs", "3", "--speed-rigs", "5", "--no-speed-limit"]) \
        == 2
    assert "--speed-rigs" in capsys.readouterr().err


@pytest.mark.parametrize("extra, key", [
    ({"metrics": ["decay", "monte_carlo"], "monte_carlo": {"trials": 1000000, "duration_s": 100}},
     "monte_carlo.trials"),
    ({"metrics": ["decay", "certificate"], "certificate": {"rigs": 1000000}}, "certificate.rigs"),
])
def test_a_study_metric_beyond_the_limits_is_refused_with_the_file(tmp_path, capsys, extra, key):
    """A study whose Monte Carlo broke the trials × samples limit tuned every point, then refused each row, and
    exited 0 ("0 failed"); a certificate of 10⁶ rigs ran unbounded. Both are refused with the file, nothing
    written."""
    from test_study import _tiny
    from tuner.cli import main
    path = _tiny(tmp_path, **extra)
    assert main(["study", str(path), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and not (tmp_path / "o").exists()


def test_a_study_interrupted_while_its_first_table_is_written_leaves_nothing(tmp_path, monkeypatch, capsys):
    """A Ctrl-C about 0.9 s into a study (pandas writing the first, empty table) left study.json, said "the points
    finished so far are in …" with none finished, and the rerun was refused."""
    from test_study import _tiny
    from tuner.cli import main
    from tuner.study import run

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(run, "_write", interrupted)
    path = _tiny(tmp_path)
    assert main(["study", str(path), "--workers", "0", "--out", str(tmp_path / "o")]) == 130
    err = capsys.readouterr().err
    assert "no point had finished, nothing written" in err and not (tmp_path / "o").exists()


def test_a_manifest_whose_name_is_not_text_is_not_a_study(tmp_path, capsys):
    """`{"name": 5}` in study.json was "the results of another study (5)"; it is a manifest tuner cannot read."""
    from test_study import _tiny
    from tuner.cli import main
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "study.json").write_text('{"name": 5}')
    assert main(["study", str(_tiny(tmp_path)), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    assert "cannot be read as a study's manifest" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["survive", "{P}", "--controller", "{C}", "--duration", "20", "--phases", "64", "--substeps", "64"],
    ["survive", "{P}", "--controller", "{C}", "--rigs", "10000", "--vertices"],
    ["validate", "{P}", "--controller", "{C}", "--trials", "10000", "--spec", "--phases", "64", "--duration", "20"],
], ids=["survive-long", "survive-many-rigs", "validate-spec"])
def test_a_simulation_whose_options_multiply_past_the_limit_is_refused_up_front(capsys, argv):
    """Each option's own limit held, their product did not: survive ran for days with no estimate, validate --spec
    printed an estimate of 6300 minutes and started. Both refuse within a second, one line (no estimate first)."""
    from tuner.cli import main
    t0 = time.perf_counter()
    ctrl = ROOT / "results/sun2018/controller.yaml"
    assert main([a.format(P=PROBLEMS / "sun2018.yaml", C=ctrl) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulated trial-seconds" in err and time.perf_counter() - t0 < 30


def test_a_yaml_date_or_binary_value_is_shown_as_written(tmp_path, capsys):
    """`theta0_deg: 2001-12-14` was refused with "got datetime.date(2001, 12, 14)", `!!binary` with "got b'ABC'"."""
    from tuner.cli import main
    for text, shown in (("2001-12-14", "got 2001-12-14 (a date or time)"), ("!!binary QUJD", "binary data (3 bytes)")):
        p = tmp_path / "d.yaml"
        p.write_text(PAPER_TEXT.replace("theta0_deg: 40", f"theta0_deg: {text}"))
        assert main(["model", str(p)]) == 2
        err = capsys.readouterr().err
        assert shown in err and "datetime" not in err, err


def test_the_time_limit_counts_the_start_points(capsys):
    """`tune --starts 10000 --time-limit 5` took 13–16 s placing its start points, then said "0 of 10000 starts run
    in 0.113 s of the 5 s limit". The placing stops at the deadline, and the time reported is the tuning's."""
    import re as _re

    from tuner.cli import main
    t0 = time.perf_counter()
    assert main(["tune", str(PROBLEMS / "sun2018.yaml"), "--objective", "decay", "--starts", "10000",
                 "--time-limit", "2", "--no-simulate"]) == 3
    wall = time.perf_counter() - t0
    err = capsys.readouterr().err
    said = float(_re.search(r"starts run in ([0-9.]+) s of the 2 s limit", err).group(1))
    assert said >= 2 and said <= wall and wall < 30, (said, wall, err)
