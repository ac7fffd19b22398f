"""Wall time of a 299-rig certificate of one design against the same check on the nominal rig alone.

Run: .venv/bin/python benchmarks/bench_certificate.py [--rigs 299] [--repeat 3] [--workers 2]

The certificate (tuner.tuning.robust.certify, as `validate --spec` and the robust tune's held-out check) of the
main job's design (results/sun2018/gains/full-default.yaml, its τ and prefilter): on
``--rigs`` fresh draws of results/rig-as-built/sun2018-calibrated.yaml's box, 8 rest trials and the file's
±10 µm sensor and reference disturbances (each ball, both signs) at 4 quantisation phases, 1 s each, one
vectorised batch. The baseline in the same run: the same acceptance check on the nominal rig only (one plant,
what `tune` checks without the robust mode). Prints the machine, the medians, the per-rig cost against the
baseline's (1.0 = the batch costs no more per rig than one rig alone), the simulated trial-seconds and the
certificate's count. Target: ≤ 60 s for 299 rigs on this 2-core machine.

With ``--workers W``, the same certificate again on a Dask LocalCluster (tuner.study.batches: the batch as chunks
of rigs on the workers, one thread each; each cluster started off the clock) of 1 worker and of W workers: their
medians, the speedup of W workers over 1 and over the serial run, and whether the certificates are identical.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _env import describe  # noqa: E402

import tuner  # noqa: E402
from tuner.model.gainsfile import load_design  # noqa: E402
from tuner.model.plants import plant_set  # noqa: E402
from tuner.tuning import robust  # noqa: E402


def median_of(f, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=299)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--workers", type=int, default=0, help="also on a LocalCluster of 1 and of W workers")
    a = ap.parse_args()
    print(describe())
    rig0 = tuner.load_rig(ROOT / "results" / "rig-as-built" / "sun2018-calibrated.yaml")
    design = load_design(ROOT / "results" / "sun2018" / "gains" / "full-default.yaml", rig0)   # the main job's
    rig = design.apply(rig0)
    DESIGN, tau = design.gains, rig.controller.derivative_filter_s
    robust.judge(rig, DESIGN, tau, plant_set(rig))            # compile / load the kernel off the clock
    t_nom, _ = median_of(lambda: robust.judge(rig, DESIGN, tau, plant_set(rig)), a.repeat)
    t_cert, cert = median_of(lambda: robust.certify(rig, DESIGN, tau, a.rigs, seed=0), a.repeat)
    runs = 8 + 8 * 4                                          # rest trials + 2 kinds x 2 balls x 2 signs x 4 phases
    print(f"nominal rig only: {t_nom:.3f} s ({runs} runs of 1 s); {a.rigs}-rig certificate: {t_cert:.2f} s "
          f"({runs * a.rigs} runs, {runs * a.rigs} trial-seconds); median of {a.repeat}")
    print(f"per rig: {t_cert / a.rigs:.4f} s vs {t_nom:.4f} s alone, ratio {t_cert / a.rigs / t_nom:.3f}; "
          f"certificate {cert['passed']} of {cert['rigs']} passed (seed {cert['seed']})")
    print(f"target <= 60 s for 299 rigs: {'met' if t_cert * 299 / a.rigs <= 60 else 'NOT met'} "
          f"({t_cert * 299 / a.rigs:.1f} s scaled to 299)")
    if a.workers:
        from tuner.study.batches import batches_on_cluster
        timed = {}
        for w in sorted({1, a.workers}):
            with batches_on_cluster(None, w, 60.0) as n:
                robust.certify(rig, DESIGN, tau, 8, seed=1)     # the workers load the kernel off the clock
                timed[n] = median_of(lambda: robust.certify(rig, DESIGN, tau, a.rigs, seed=0), a.repeat)
        for n, (t, c) in timed.items():
            print(f"LocalCluster of {n} worker(s): {t:.2f} s; same certificate as serial: {c == cert}")
        if len(timed) == 2:
            (_, (t1, _)), (wn, (tw, _)) = sorted(timed.items())
            print(f"speedup of {wn} workers: {t1 / tw:.2f}x over 1 worker, {t_cert / tw:.2f}x over the serial run "
                  f"(target >= 1.8x over 1)")


if __name__ == "__main__":
    main()
