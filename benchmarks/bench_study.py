"""A design study serially in one process against the same study on 1 and 2 Dask workers, in one run.

Each point: the paper's rig (problems/sun2018-decay.yaml) with θ0 and the sensor resolution swept, tuned
(decay on the sampled loop, 4 starts), its survival envelope (sensor and reference, 5 %) and its static
sensitivity. Reported: wall time of each run (medians of ``--repeat`` runs), the speedup of 2 workers over
the serial run and over 1 worker, the overhead per point (wall × workers − Σ compute time of the points) /
Σ compute, each worker's resident memory (sampled every second) at the start, the middle (half the points
done) and the end of the study and its growth, the machine's load average at the start and the end (the
machine may be shared: a 2-worker speedup is bounded by the idle cores), that every table is equal (every
value but the timing), and a one-line verdict against the targets (≥ 1.8×, ≤ 5 %, flat memory: each
worker's growth over the second half ≤ ``--flat-percent`` of its middle RSS).

    .venv/bin/python benchmarks/bench_study.py [--points 200] [--repeat 1] [--flat-percent 2]

The cluster is started before the clock (its start-up is printed apart); the study runs through
``run_study(scheduler=ADDRESS)``, the code path of ``--scheduler`` and of the default LocalCluster, so the
benchmark can sample the workers' memory from its own client.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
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


def _load() -> str:
    a = os.getloadavg()
    return f"{a[0]:.2f} {a[1]:.2f} {a[2]:.2f}"


def _memory(samples: list[tuple[int, dict]], n: int) -> list[dict]:
    """Per worker: RSS [MB] at the first sample, at the middle of the study (the first sample with half the points
    done) and at the last, the growth over the study and over its second half."""
    per: dict = {}
    for done, s in samples:
        for w, v in s.items():
            per.setdefault(w, []).append((done, v / 2**20))
    out = []
    for v in per.values():
        mid = next((m for d, m in v if d >= n / 2), v[len(v) // 2][1])
        first, last = v[0][1], v[-1][1]
        out.append({"start_MB": round(first, 1), "middle_MB": round(mid, 1), "end_MB": round(last, 1),
                    "max_MB": round(max(m for _, m in v), 1), "growth_MB": round(last - first, 1),
                    "second_half_growth_MB": round(last - mid, 1), "samples": len(v)})
    return out


def on_cluster(st, workers: int):
    """(table, wall [s], cluster start-up [s], per-worker memory) of one run on a new LocalCluster."""
    from distributed import Client

    from tuner.study import evaluate_point, run_study
    from tuner.study.run import local_cluster

    t0 = time.perf_counter()
    cluster = local_cluster(workers)           # the LocalCluster run_study starts (its worker settings)
    client = Client(cluster)
    warm = study(1)
    p = warm.points()[0]
    client.run(evaluate_point, p.mapping, warm.spec(), warm.base_rig.n_balls)    # imports and kernel load, warm
    startup = time.perf_counter() - t0
    samples: list[tuple[int, dict]] = []
    done = [0]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            try:
                samples.append((done[0], client.run(_rss)))
            except Exception:  # noqa: BLE001 - a sample lost at the end of the run
                pass
            stop.wait(1.0)
    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t0 = time.perf_counter()
    df = run_study(st, scheduler=cluster.scheduler_address,
                   progress=lambda d, failed, total, rate: done.__setitem__(0, d))
    wall = time.perf_counter() - t0
    try:
        samples.append((done[0], client.run(_rss)))          # the end, after the last point
    except Exception:  # noqa: BLE001
        pass
    stop.set()
    th.join()
    client.close()
    cluster.close()
    return df, wall, startup, _memory(samples, len(st.points()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each configuration; the medians are reported")
    ap.add_argument("--flat-percent", type=float, default=2.0,
                    help="memory is flat when each worker grows by at most this percentage of its middle RSS over "
                         "the second half of the study")
    args = ap.parse_args()
    print(_env.describe())
    load_start = _load()
    import pandas as pd

    from tuner.study import run_study
    st = study(args.points)
    n = len(st.points())
    print(f"study: {n} points ({len(st.axes[0].values)} θ0 × {len(st.axes[1].values)} resolutions), "
          f"{args.repeat} run(s) of each configuration (medians)")
    run_study(study(1), workers=0)                 # this process's imports and kernel load, off the clock
    values = None

    def same(df) -> bool:
        nonlocal values
        v = df.drop(columns=["compute_time_s"])
        if values is None:
            values = v
            return True
        if not values.equals(v):
            pd.testing.assert_frame_equal(values, v)          # says where they differ
        return True

    walls, comps = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        serial = run_study(st, workers=0)
        walls.append(time.perf_counter() - t0)
        comps.append(float(serial["compute_time_s"].sum()))
        same(serial)
    wall_s, comp_s = statistics.median(walls), statistics.median(comps)
    over_s = (wall_s - comp_s) / comp_s
    out: dict = {"points": n, "repeat": args.repeat, "load_average_start": load_start,
                 "serial": {"wall_s": wall_s, "compute_s": comp_s, "overhead": over_s, "walls_s": walls}}
    print(f"serial (one process, one thread): {wall_s:.1f} s wall, Σ compute {comp_s:.1f} s, "
          f"overhead per point {over_s:+.2%} of its compute")
    for k in (1, 2):
        runs = [on_cluster(st, k) for _ in range(args.repeat)]
        for df, *_ in runs:
            same(df)
        wall = statistics.median(r[1] for r in runs)
        startup = statistics.median(r[2] for r in runs)
        comp = statistics.median(float(r[0]["compute_time_s"].sum()) for r in runs)
        over = statistics.median((r[1] * k - float(r[0]["compute_time_s"].sum())) / float(r[0]["compute_time_s"].sum())
                                 for r in runs)
        mem = runs[len(runs) // 2][3]
        out[f"dask_{k}"] = {"wall_s": wall, "walls_s": [r[1] for r in runs], "startup_s": startup, "compute_s": comp,
                            "overhead": over, "speedup_vs_serial": wall_s / wall, "same_table": True,
                            "worker_memory": mem}
        print(f"dask, {k} worker(s): {wall:.1f} s wall (cluster start-up {startup:.1f} s apart), Σ compute "
              f"{comp:.1f} s, overhead per point {over:+.2%} of its compute, speedup over serial "
              f"{wall_s / wall:.2f}×, same table as serial: True")
        for i, m in enumerate(mem):
            print(f"  worker {i + 1} RSS: start {m['start_MB']:.1f} MB, middle {m['middle_MB']:.1f} MB, end "
                  f"{m['end_MB']:.1f} MB (max {m['max_MB']:.1f}); growth {m['growth_MB']:+.1f} MB over the study, "
                  f"{m['second_half_growth_MB']:+.1f} MB over its second half ({m['samples']} samples)")
    w1, w2 = out["dask_1"]["wall_s"], out["dask_2"]["wall_s"]
    out["speedup_2_over_serial"] = wall_s / w2
    out["speedup_2_over_1"] = w1 / w2
    mem2 = out["dask_1"]["worker_memory"] + out["dask_2"]["worker_memory"]
    flat = bool(mem2) and all(m["second_half_growth_MB"] <= args.flat_percent / 100 * m["middle_MB"] for m in mem2)
    worst_over = max(out["dask_1"]["overhead"], out["dask_2"]["overhead"])
    out["load_average_end"] = _load()
    out["verdict"] = {"speedup_ok": out["speedup_2_over_serial"] >= 1.8, "overhead_ok": worst_over <= 0.05,
                      "memory_flat": flat, "same_tables": True}
    print(f"2 workers: {out['speedup_2_over_serial']:.2f}× over serial, {out['speedup_2_over_1']:.2f}× over 1 worker; "
          f"load average at start {load_start}, at end {out['load_average_end']} (2 workers are bounded by the idle "
          f"cores)")
    v = out["verdict"]
    print("verdict: speedup (2 workers over serial) "
          f"{out['speedup_2_over_serial']:.2f}× {'≥' if v['speedup_ok'] else '<'} 1.8× "
          f"({'met' if v['speedup_ok'] else 'NOT met'}); overhead {worst_over:+.2%} "
          f"{'≤' if v['overhead_ok'] else '>'} 5 % ({'met' if v['overhead_ok'] else 'NOT met'}); worker memory "
          f"{'flat' if flat else 'NOT flat'} (second-half growth ≤ {args.flat_percent:g} % of the middle RSS); "
          "tables equal")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
