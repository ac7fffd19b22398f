"""What every benchmark prints beside its figures: the CPU, the BLAS and its threads, the load.

And ``busy_core()``: one single-threaded busy loop in another process for the duration of a
``with`` block, to measure a figure with one core taken (a user's machine is never idle).
"""
from __future__ import annotations

import contextlib
import os
import platform
import subprocess
import sys
import time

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
