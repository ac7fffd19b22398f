"""Resident memory of one process evaluating design-study points one after another, without Dask.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/mem_point.py 120

The points of bench_study.py's 200-point study, in order, through ``tuner.study.evaluate_point`` (what a
Dask worker runs per point); every 10 points the RSS, and the RSS after ``gc.collect()`` and glibc's
``malloc_trim(0)``. Tells the pipeline's own memory over a study apart from the Dask worker's.
"""
import ctypes
import gc
import sys
import time

import psutil

sys.path.insert(0, "benchmarks")
import bench_study as b

from tuner.study import evaluate_point

st = b.study(200)
pts = st.points()
proc = psutil.Process()
libc = ctypes.CDLL("libc.so.6")
rows = []
t0 = time.time()
for i, p in enumerate(pts[:int(sys.argv[1])]):
    evaluate_point(p.mapping, st.spec(), st.base_rig.n_balls)
    if i % 10 == 9:
        r1 = proc.memory_info().rss / 1e6
        gc.collect()
        libc.malloc_trim(0)
        r2 = proc.memory_info().rss / 1e6
        print(f"{i+1:4d} points {time.time()-t0:6.0f} s: RSS {r1:.1f} MB, after gc+malloc_trim {r2:.1f} MB", flush=True)
