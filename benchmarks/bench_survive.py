"""Wall time of one design's full survival envelope, compiled simulation vs numpy loop.

Run: .venv/bin/python benchmarks/bench_survive.py [--tolerance 0.02] [--phases 4] [--repeat 3] [--numpy-repeat 1]
     [--against REV | --no-against]

The decay design of problems/sun2018-decay.yaml (results/sun2018/gains/decay-full-S50.yaml) on
problems/sun2018.yaml: 4 kinds × 2 balls × 2 signs at 2 %, every case in one vectorised simulation per round
(tuner.sim.survival). The same envelope runs with every simulation on ``engine="numba"`` and on
``engine="numpy"`` in this run; the two envelopes must be identical. Prints the machine and the BLAS, the
wall times (medians), the ratio, the rounds, the trials and the simulated trial-seconds, and the linear
predictor's share. The first compiled call of the process (compile or disk-cache load) is timed apart and
not counted. Target: ≤ 3 s for the envelope at one quantisation phase per magnitude (``--phases 1``).
``--phases`` (default: the envelope's, 4) runs every magnitude at that many quantisation phases
(docs/survival.md). ``--against REV`` (default ``_env.BASELINE_REV``, the old kernel) times the
compiled envelope again on the package as of that git revision, in a subprocess of the same run, and prints
the speedup and whether the two envelopes agree (the sine differs by at most an ulp, which can move a
bisection's last step). Target: ≤ 1 s at 4 phases.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import BASELINE_REV, describe, package_root, run_old  # noqa: E402

sys.path.insert(0, package_root())

import tuner  # noqa: E402
import tuner.sim.simulate  # noqa: E402
from tuner.model.closed_loop import Gains  # noqa: E402
from tuner.sim.survival import PHASES, linear_peaks, survival_envelope  # noqa: E402

DESIGN = Gains(kp=(-3372.39, 4125.44), kd=(-36.9985, 40.191))


@contextmanager
def engine(name: str):
    """Every simulate() of the block runs on ``name`` (survival calls tuner.sim.simulate.simulate at run time)."""
    original = tuner.sim.simulate.simulate
    calls = []

    def forced(*args, **kw):
        calls.append(1)
        return original(*args, **{**kw, "engine": name})
    tuner.sim.simulate.simulate = forced
    try:
        yield calls
    finally:
        tuner.sim.simulate.simulate = original
    if not calls:
        raise RuntimeError("survival_envelope did not call tuner.sim.simulate.simulate: the engine was not forced")


def timed_envelope(rig, name, tolerance, repeat, phases):
    times, env = [], None
    with engine(name):
        for _ in range(repeat):
            t = time.perf_counter()
            env = survival_envelope(rig, DESIGN, tolerance=tolerance, phases=phases)
            times.append(time.perf_counter() - t)
    return statistics.median(times), env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tolerance", type=float, default=0.02)
    ap.add_argument("--phases", type=int, default=PHASES, help=f"quantisation phases (default {PHASES})")
    ap.add_argument("--repeat", type=int, default=3, help="compiled runs (median)")
    ap.add_argument("--numpy-repeat", type=int, default=1, help="numpy runs (median; about 20 s each)")
    ap.add_argument("--against", default=BASELINE_REV, metavar="REV",
                    help=f"git revision whose compiled envelope is timed in the same run (default {BASELINE_REV})")
    ap.add_argument("--no-against", dest="against", action="store_const", const=None, help="skip the old path")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    rig = tuner.load_rig(ROOT / "problems" / "sun2018.yaml")
    if a.worker:                                   # the old path's side: the compiled envelope into a JSON file
        from tuner.sim.simulate import controller_config, simulate
        simulate(rig, controller_config(rig, DESIGN), duration_s=2e-4, engine="numba")
        t_old, env_old = timed_envelope(rig, "numba", a.tolerance, a.repeat, a.phases)
        Path(a.worker).write_text(json.dumps({"wall": t_old, "entries": env_old.entries()}))
        return
    print(describe())
    import numba

    from tuner.sim import simkernel
    from tuner.sim.simulate import controller_config, simulate
    ready = simkernel.kernel_ready()
    t = time.perf_counter()
    simulate(rig, controller_config(rig, DESIGN), duration_s=2e-4, engine="numba")
    print(f"numba {numba.__version__}, threading layer {numba.threading_layer()}, {numba.get_num_threads()} threads; "
          f"first call {time.perf_counter() - t:.2f} s ({'disk-cache load' if ready else 'compile'}), not counted")
    t_nb, env = timed_envelope(rig, "numba", a.tolerance, a.repeat, a.phases)
    t_np, env_np = timed_envelope(rig, "numpy", a.tolerance, a.numpy_repeat, a.phases)
    t = time.perf_counter()
    linear_peaks(rig, DESIGN)
    t_lin = time.perf_counter() - t
    same = env.entries() == env_np.entries()
    print(f"full envelope ({len(env.cases)} cases, tolerance {a.tolerance:g}, {a.phases} phases): compiled "
          f"{t_nb:.2f} s wall (median of "
          f"{a.repeat}), numpy {t_np:.2f} s (median of {a.numpy_repeat}), ratio {t_np / t_nb:.1f}x; envelopes "
          f"{'identical' if same else 'DIFFERENT'}; {env.rounds} rounds, {env.trials_simulated} trials, "
          f"{env.trial_seconds:g} simulated trial-seconds ({env.duration_s:g} s each at "
          f"{rig.controller.sample_time_s:g} s); linear predictors {t_lin:.2f} s of it; target ≤ 3 s: "
          f"{'met' if t_nb <= 3 else 'not met'}")
    if a.against:
        old = json.loads(run_old(a.against, __file__, ["--tolerance", str(a.tolerance), "--phases", str(a.phases),
                                                       "--repeat", str(a.repeat)], ".json"))
        now = json.loads(json.dumps(env.entries()))
        differ = sum(x != y for x, y in zip(now, old["entries"]))
        print(f"old kernel ({a.against}, the same run): compiled envelope {old['wall']:.2f} s wall (median of "
              f"{a.repeat}); speedup {old['wall'] / t_nb:.2f}x; {differ} of {len(now)} entries differ; target ≤ 1 s "
              f"at 4 phases: {'met' if t_nb <= 1 else 'not met'}")
    for e in env.entries():
        print(f"  {e['kind']:<10}{e['ball']:<7}{e['sign']} {e['max_magnitude']:.4g} {e['unit']:<4} "
              f"pred {e['predicted_max_magnitude']:.4g}  {e['failure_mode']} ({e['bound_by']})")


if __name__ == "__main__":
    main()
