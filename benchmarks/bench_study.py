"""A design study serially in one process against the same study on 1 and 2 Dask workers, in one run (issue 15).

Each point: the paper's rig (problems/sun2018-decay.yaml) with θ0 and the sensor resolution swept, tuned
(decay on the sampled loop, 4 starts), its survival envelope (sensor and reference, 5 %) and its static
sensitivity. Reported: wall time of each run, the speedup of 2 workers over the serial run, the overhead
per point (wall × workers − Σ compute time of the points) / Σ compute, the workers' resident memory over
the study (sampled every second), and that the three tables are equal (every value but the timing).

    .venv/bin/python benchmarks/bench_study.py [--points 60]

The cluster is started before the clock (its start-up is printed apart); the study runs through
``run_study(scheduler=ADDRESS)``, the code path of ``--scheduler`` and of the default LocalCluster, so the
benchmark can sample the workers' memory from its own client.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def study(points: int):
    from tuner.study import study_from_mapping

    n_res = 4
    n_theta = max(1, math.ceil(points / n_res))
    return study_from_mapping({
        "name": "bench", "base": str(ROOT / "problems" / "sun2018-decay.yaml"), "seed": 0,
        "sweep": [{"key": "magnet.theta0_deg", "linspace": [37.0, 43.0, n_theta]},
                  {"key": "sensor.resolution_m", "values": [0.5e-6, 1.0e-6, 2.0e-6, 4.0e-6][:n_res]}],
        "tuning": {"objective": "decay", "model": "discrete", "starts": 4, "simulate": False},
        "metrics": ["decay", "damping", "static_sensitivity", "survival"],
        "survival": {"kinds": ["sensor", "reference"], "tolerance": 0.05}}, "bench", ROOT)


def _rss():
    import psutil
    return psutil.Process().memory_info().rss


def on_cluster(st, workers: int):
    from distributed import Client, LocalCluster

    from tuner.study import evaluate_point, run_study

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    warm = study(1)
    p = warm.points()[0]
    client.run(evaluate_point, p.mapping, warm.spec(), warm.base_rig.n_balls)    # imports and kernel load, warm
    startup = time.perf_counter() - t0
    samples: list[dict] = []
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            try:
                samples.append(client.run(_rss))
            except Exception:  # noqa: BLE001 - a sample lost at the end of the run
                pass
            stop.wait(1.0)
    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t0 = time.perf_counter()
    df = run_study(st, scheduler=cluster.scheduler_address)
    wall = time.perf_counter() - t0
    stop.set()
    th.join()
    client.close()
    cluster.close()
    per_worker: dict = {}
    for s in samples:
        for w, v in s.items():
            per_worker.setdefault(w, []).append(v / 2**20)
    mem = [{"first_MB": round(v[0], 1), "max_MB": round(max(v), 1), "last_MB": round(v[-1], 1),
            "samples": len(v)} for v in per_worker.values()]
    return df, wall, startup, mem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=60)
    args = ap.parse_args()
    print(_env.describe())
    import pandas as pd

    from tuner.study import run_study
    st = study(args.points)
    n = len(st.points())
    print(f"study: {n} points ({len(st.axes[0].values)} θ0 × {len(st.axes[1].values)} resolutions)")
    run_study(study(1), workers=0)                 # this process's imports and kernel load, off the clock
    t0 = time.perf_counter()
    serial = run_study(st, workers=0)
    wall_s = time.perf_counter() - t0
    comp_s = float(serial["compute_time_s"].sum())
    out = {"points": n, "serial": {"wall_s": wall_s, "compute_s": comp_s}}
    print(f"serial (one process, one thread): {wall_s:.1f} s wall, Σ compute {comp_s:.1f} s, "
          f"overhead {(wall_s - comp_s) / comp_s:+.2%}")
    values = serial.drop(columns=["compute_time_s"])
    for k in (1, 2):
        df, wall, startup, mem = on_cluster(st, k)
        comp = float(df["compute_time_s"].sum())
        same = values.equals(df.drop(columns=["compute_time_s"]))
        if not same:
            pd.testing.assert_frame_equal(values, df.drop(columns=["compute_time_s"]))
        over = (wall * k - comp) / comp
        out[f"dask_{k}"] = {"wall_s": wall, "startup_s": startup, "compute_s": comp, "overhead": over,
                            "speedup_vs_serial": wall_s / wall, "same_table": same, "worker_memory": mem}
        print(f"dask, {k} worker(s): {wall:.1f} s wall (cluster start-up {startup:.1f} s apart), Σ compute "
              f"{comp:.1f} s, overhead per point {over:+.2%} of its compute, speedup over serial "
              f"{wall_s / wall:.2f}×, same table: {same}; worker memory [MB] {mem}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
