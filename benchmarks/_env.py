"""What every benchmark prints beside its figures: the CPU, the BLAS and its threads, the load.

And ``busy_core()``: one single-threaded busy loop in another process for the duration of a
``with`` block, to measure a figure with one core taken (a user's machine is never idle).
"""
from __future__ import annotations

import contextlib
import io
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def blas() -> str:
    from threadpoolctl import threadpool_info

    libs = [i for i in threadpool_info() if i["user_api"] == "blas"]
    return "; ".join(f"{i['internal_api']} {i.get('version')} ({i.get('architecture')}, {i['num_threads']} threads, "
                     f"{os.path.basename(i['filepath'])})" for i in libs) or "none found"


def describe() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (f"machine: {cpu_model()}, {os.cpu_count()} logical CPUs, load average {load[0]:.2f} {load[1]:.2f} "
            f"{load[2]:.2f}; python {platform.python_version()}, numpy {np.__version__}; BLAS: {blas()} "
            f"(tuner.analysis.stability.classify limits BLAS to 1 thread inside)")


@contextlib.contextmanager
def busy_core(on: bool = True):
    """Keep one core busy (a `while True: pass` process) while the block runs; ends it by its pid."""
    if not on:
        yield
        return
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    time.sleep(0.5)                    # let it start spinning
    try:
        yield
    finally:
        proc.kill()
        proc.wait()


def median_time(f, repeat: int):
    """(median wall time [s], median CPU time [s], last result) of ``repeat`` calls of ``f``."""
    import statistics
    import time

    times, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = f()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(times), statistics.median(cpu), out


#: the revision whose code a benchmark's "old path" runs when it compares with an earlier version of the
#: package (bench_simulate.py: the old kernel: libm's sine per trial and one loop per stage)
BASELINE_REV = "dccb828"
ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def tree_at(rev: str):
    """The ``tuner`` package as of git revision ``rev``, extracted into a temporary directory (yields that directory:
    put it first on ``PYTHONPATH`` to import the old package). Needs the repository's history (``git archive``)."""
    try:
        blob = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "tuner"], capture_output=True,
                              check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise SystemExit(f"benchmarks: cannot extract tuner/ at revision {rev} for the old path: {e}") from None
    with tempfile.TemporaryDirectory(prefix=f"tuner-{rev}-") as d:
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            tar.extractall(d, filter="data")
        yield Path(d)


#: set in the old path's subprocess: the tree whose ``tuner`` a benchmark script imports instead of this checkout's
TREE_ENV = "TUNER_BENCH_TREE"


def package_root() -> str:
    """Where a benchmark imports ``tuner`` from: the old path's tree in its subprocess, else this checkout."""
    return os.environ.get(TREE_ENV) or str(ROOT)


def run_old(rev: str, script: str, argv: list[str], suffix: str) -> bytes:
    """Run ``script --worker OUT argv`` on the package as of ``rev`` (:func:`tree_at`) and return OUT's bytes: the
    old path of a benchmark, in the same run as the new one. Exits with the worker's error when it fails."""
    with tree_at(rev) as tree, tempfile.TemporaryDirectory() as d:
        out = Path(d) / f"old{suffix}"
        r = subprocess.run([sys.executable, script, "--worker", str(out), *argv], env={**os.environ,
                           TREE_ENV: str(tree)}, capture_output=True, text=True)
        if r.returncode != 0 or not out.exists():
            raise SystemExit(f"the old path ({rev}) failed:\n{r.stderr}")
        return out.read_bytes()
