"""Monte Carlo throughput: the compiled simulation vs the numpy loop vs a per-trial scipy solve_ivp loop.

Run: .venv/bin/python benchmarks/bench_simulate.py [--trials 1000] [--baseline 3] [--repeat 3] [--no-ivp]
     [--no-fresh-compile] [--against REV | --no-against]

The kernel against its earlier version: the same compiled timing runs in a subprocess on the ``tuner``
package as of git revision ``--against`` (default ``_env.BASELINE_REV``, the old kernel:
libm's sine once per trial and stage, one loop per stage and array), extracted with ``git archive``, in the
same run, and the script prints the speedups on both cores and on one, and the largest difference between
the two versions' runs (the sine differs by at most an ulp, so the smooth runs agree to rounding).

Compiled vs numpy: the same 1000 trials through ``simulate(engine="numba")`` (tuner.sim.simkernel,
the trials spread over every core numba may use) and ``simulate(engine="numpy")`` (the reference loop),
medians of --repeat each, the ratio, the compiled run on one thread too, and the largest difference
between the two runs: trial 0's whole trajectory (recorded) and every trial's peak, mean-at-end and last
displacement. Compilation is not in those times: the first call of the process (which compiles, or
loads numba's disk cache) is timed apart, and a compile from nothing is timed in a subprocess with an
empty NUMBA_CACHE_DIR. Targets: ≤ 0.2 s on both cores and ≥ 3.5× the old kernel (printed with the
old path), trajectories equal to the numpy loop's to 1e-9 m.

1000 trials × 1 s of rig time at a 0.1 ms sample time (the paper rig, the decay design of
problems/sun2018-decay.yaml, a small uncertainty box, no quantisation so that both integrators see the
same smooth problem). The baseline integrates the same continuous model with solve_ivp (RK45) between
samples (the zero-order hold changes the input at every sample, so each sample is one solve_ivp call), one
trial at a time, with the same RigController; it runs on --baseline trials and is scaled to the full count.

The baseline's tolerance matches the vectorised run's accuracy: on trial 0 a reference trajectory is
computed with DOP853 at rtol 1e-12; the vectorised run's error is its largest |z − z_ref|; the
baseline uses the loosest rtol of 1e-3, 1e-4, … whose own error against the reference is no larger
(atol = rtol × the largest magnitude of each state component), so it is neither more accurate (and
slower) nor less accurate than the run it is compared with. Prints the machine and the BLAS, the
wall time (median of --repeat), the calibration, the ratio, and the largest difference between the
two trajectories. Targets: ≤ 10 s, ≥ 100× the per-trial loop (the numpy loop's figures).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

# the old path's subprocess imports tuner from the tree this script extracted (TUNER_BENCH_TREE), else this checkout
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import BASELINE_REV, describe, median_time, package_root, run_old  # noqa: E402

sys.path.insert(0, package_root())

import tuner  # noqa: E402
from tuner.model.closed_loop import Gains  # noqa: E402
from tuner.rigside.controller import RigController  # noqa: E402
from tuner.sim.simulate import PlantSample, controller_config, sample_uncertainty, simulate  # noqa: E402

DESIGN = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])


def ivp_trial(rig, cfg, P, i, duration, rtol, atol, method="RK45"):
    """One trial with solve_ivp between samples; returns the state after every sample (samples, 2N + 2)."""
    sv = rig.servo
    J, kp3, kd3 = sv.inertia_kg_m2, sv.kp3_N_m_per_rad, sv.kd3_N_m_s_per_rad
    m, k, dd = P.mass_kg[i], P.force_constant_N_m2[i], P.gap_compensation_m[i]
    off = P.theta_offset_rad[i]
    d0 = np.asarray(cfg.setpoint_gaps_m)
    g = rig.gravity_m_s2
    wmax = sv.max_speed_rad_s or np.inf
    N = len(m)
    ctl = RigController(cfg, 1)
    x = np.concatenate([np.zeros(2 * N), [cfg.theta0_rad, 0.0]])
    th_ref = cfg.theta0_rad
    T = cfg.sample_time_s
    out = []

    def f(_t, s):
        z, v, th, om = s[:N], s[N:2 * N], s[2 * N], s[2 * N + 1]
        lift = k * np.sin(th + off) ** 2 / (dd + d0 - z) ** 2
        return np.concatenate([v, (lift - m * g) / m, [om, (kp3 * (th_ref - th) - kd3 * om) / J]])

    for _ in range(int(round(duration / T))):
        y = d0 - x[:N]
        new = ctl.step(y[None, :])[0]
        x[2 * N + 1] += (kd3 / J) * (new - th_ref)
        th_ref = new
        sol = solve_ivp(f, (0, T), x, method=method, rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        x[2 * N + 1] = np.clip(x[2 * N + 1], -wmax, wmax)
        out.append(x.copy())
    return np.array(out)


def single(P, i):
    return PlantSample(*(np.asarray(getattr(P, f))[i:i + 1] for f in P.__dataclass_fields__))


def calibrate(rig, cfg, P, duration):
    """The loosest RK45 rtol whose trial-0 error is at most the vectorised run's; returns (rtol, atol, report)."""
    N = rig.n_balls
    rough = ivp_trial(rig, cfg, P, 0, duration, 1e-6, 1e-12)
    scale = np.maximum(np.max(np.abs(rough), axis=0), 1e-300)
    ref = ivp_trial(rig, cfg, P, 0, duration, 1e-12, 1e-12 * scale, method="DOP853")
    vec = simulate(rig, cfg, plant=single(P, 0), duration_s=duration, record=True, quantise=False).z
    err_vec = float(np.max(np.abs(vec - ref[:, :N])))
    ladder = []
    for e in range(3, 13):
        rtol = 10.0 ** -e
        t = time.perf_counter()
        z = ivp_trial(rig, cfg, P, 0, duration, rtol, rtol * scale)[:, :N]
        ladder.append((rtol, float(np.max(np.abs(z - ref[:, :N]))), time.perf_counter() - t))
        if ladder[-1][1] <= err_vec:
            break
    rtol = ladder[-1][0]
    report = (f"calibration on trial 0 against DOP853 at rtol 1e-12: vectorised error {err_vec:.2e} m; RK45 error "
              + ", ".join(f"{e:.1e} m at rtol {r:.0e} ({dt:.1f} s)" for r, e, dt in ladder)
              + f" -> baseline rtol {rtol:.0e}" + ("" if ladder[-1][1] <= err_vec else " (the tightest tried: none "
                                                  "matched the vectorised run's accuracy)"))
    return rtol, rtol * scale, report


def timed(fn, repeat):
    """(median wall, median CPU, last result) of ``repeat`` calls (:func:`_env.median_time`)."""
    return median_time(fn, repeat)


FRESH_COMPILE = """
import time, tuner
from tuner.sim.simulate import controller_config, simulate
from tuner.model.closed_loop import Gains
rig = tuner.load_rig({path!r})
t = time.perf_counter()
simulate(rig, controller_config(rig, Gains(kp=(-3372.39, 4125.44), kd=(-36.9985, 40.191))), duration_s=2e-4,
         engine="numba")
print(time.perf_counter() - t)
"""


def compiled_vs_numpy(rig, cfg, P, args):
    """The compiled-vs-numpy comparison: engine="numba" vs engine="numpy" on the same trials, in this run."""
    import numba

    from tuner.sim import simkernel
    ROOT = Path(__file__).resolve().parents[1]
    ready = simkernel.kernel_ready()
    t = time.perf_counter()
    simulate(rig, cfg, plant=single(P, 0), duration_s=2e-4, engine="numba")
    first = time.perf_counter() - t
    print(f"numba {numba.__version__}, threading layer {numba.threading_layer()}, {numba.get_num_threads()} threads; "
          f"first call of this process {first:.2f} s ({'loaded from the disk cache' if ready else 'compiled'})")
    if args.fresh_compile:
        with tempfile.TemporaryDirectory() as d:
            env = {**os.environ, "NUMBA_CACHE_DIR": d}
            out = subprocess.run([sys.executable, "-c",
                                  FRESH_COMPILE.format(path=str(ROOT / "problems" / "sun2018.yaml"))],
                                 env=env, capture_output=True, text=True, cwd=ROOT, check=True).stdout
        print(f"compile from an empty cache (subprocess, NUMBA_CACHE_DIR empty): {float(out):.1f} s wall")

    def run(engine):
        return lambda: simulate(rig, cfg, plant=P, duration_s=args.duration, record=True, quantise=False,
                                engine=engine, controller=RigController(cfg, P.trials))
    k = kernel_times(rig, cfg, P, args)
    t_nb, c_nb, t_1, c_1, r_nb, threads = k["wall"], k["cpu"], k["wall1"], k["cpu1"], k["result"], k["threads"]
    t_np, c_np, r_np = timed(run("numpy"), args.repeat)
    diff = max(float(np.max(np.abs(r_nb.z - r_np.z))),
               float(np.max(np.abs(r_nb.max_displacement_m - r_np.max_displacement_m))),
               float(np.max(np.abs(r_nb.final_displacement_m - r_np.final_displacement_m))))
    same = (r_nb.failure == r_np.failure and np.array_equal(r_nb.failure_time_s, r_np.failure_time_s, equal_nan=True))
    n = f"{P.trials} trials × {args.duration:g} s at {cfg.sample_time_s * 1e3:g} ms"
    print(f"compiled (numba, {threads} threads): {n} in {t_nb:.3f} s wall (median of {args.repeat}; {c_nb:.2f} s of "
          f"CPU); on 1 thread {t_1:.3f} s ({c_1:.2f} s of CPU)")
    print(f"numpy loop: {t_np:.2f} s wall (median of {args.repeat}; {c_np:.2f} s of CPU); {r_np.levitated.mean():.1%} "
          f"levitated")
    print(f"ratio numpy/compiled {t_np / t_nb:.1f}x ({t_np / t_1:.1f}x on 1 thread); largest difference "
          f"{diff:.2e} m (trial 0's trajectory, every trial's peak and final displacement; target 1e-9 m); "
          f"failures and failure times {'identical' if same else 'DIFFERENT'}")
    if args.against:
        against_old(args, k)
    return t_np


def kernel_times(rig, cfg, P, args) -> dict:
    """The compiled run's medians on every thread and on one (the figures the old path repeats)."""
    import numba

    def run():
        return simulate(rig, cfg, plant=P, duration_s=args.duration, record=True, quantise=False, engine="numba",
                        controller=RigController(cfg, P.trials))
    simulate(rig, cfg, plant=single(P, 0), duration_s=2e-4, engine="numba")        # compiled or loaded: not timed
    wall, cpu, result = timed(run, args.repeat)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    wall1, cpu1, _ = timed(run, args.repeat)
    numba.set_num_threads(threads)
    return dict(wall=wall, cpu=cpu, wall1=wall1, cpu1=cpu1, result=result, threads=threads)


def against_old(args, new: dict) -> None:
    """The same kernel timing on the package as of ``--against``, in a subprocess; the speedups and the difference."""
    import io
    argv = ["--trials", str(args.trials), "--repeat", str(args.repeat), "--duration", str(args.duration)]
    old = np.load(io.BytesIO(run_old(args.against, __file__, argv, ".npz")))
    res = new["result"]
    diff = max(float(np.max(np.abs(res.z - old["z"]))), float(np.max(np.abs(res.final_displacement_m - old["final"]))))
    same = np.array_equal(res.levitated, old["levitated"])
    print(f"old kernel ({args.against}, the same run): {float(old['wall']):.3f} s wall on {new['threads']} threads "
          f"({float(old['cpu']):.2f} s of CPU), {float(old['wall1']):.3f} s on 1 thread; speedup "
          f"{float(old['wall']) / new['wall']:.2f}x ({float(old['wall1']) / new['wall1']:.2f}x on 1 thread); largest "
          f"difference new vs old {diff:.2e} m (trial 0's trajectory, every trial's final displacement), verdicts "
          f"{'identical' if same else 'DIFFERENT'}; target ≤ 0.2 s and ≥ 3.5x: "
          f"{'met' if new['wall'] <= 0.2 and float(old['wall']) / new['wall'] >= 3.5 else 'not met'}")


def worker(args, rig, cfg, P) -> None:
    """The old path's side (run by against_old with TUNER_BENCH_TREE set): kernel_times into an npz."""
    k = kernel_times(rig, cfg, P, args)
    r = k["result"]
    np.savez(args.worker, wall=k["wall"], cpu=k["cpu"], wall1=k["wall1"], cpu1=k["cpu1"], z=r.z,
             final=r.final_displacement_m, levitated=r.levitated)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--baseline", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--no-ivp", dest="ivp", action="store_false",
                    help="skip the solve_ivp baseline (the numpy loop vs a per-trial solve_ivp loop)")
    ap.add_argument("--no-fresh-compile", dest="fresh_compile", action="store_false",
                    help="skip timing a compile from an empty cache")
    ap.add_argument("--against", default=BASELINE_REV, metavar="REV",
                    help=f"git revision of the old kernel timed in the same run (default {BASELINE_REV}: before "
                         "the vectorisable sine)")
    ap.add_argument("--no-against", dest="against", action="store_const", const=None,
                    help="skip the old kernel")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not args.worker:
        print(describe())
    rig = tuner.load_rig(Path(__file__).resolve().parents[1] / "problems" / "sun2018.yaml")
    rig = rig.replace(uncertainty=rig.uncertainty.__class__(0.001, 0.002, 0.005, 0.0005))  # a box that levitates
    cfg = controller_config(rig, DESIGN)
    P = sample_uncertainty(rig, args.trials, seed=1)
    if args.worker:
        return worker(args, rig, cfg, P)
    fast = compiled_vs_numpy(rig, cfg, P, args)
    if not args.ivp:
        return
    rtol, atol, report = calibrate(rig, cfg, P, args.duration)
    print(report)
    worst, t_ivp, t_old = 0.0, 0.0, 0.0
    for i in range(args.baseline):
        t = time.perf_counter()
        zi = ivp_trial(rig, cfg, P, i, args.duration, rtol, atol)[:, :rig.n_balls]
        t_ivp += time.perf_counter() - t
        ri = simulate(rig, cfg, plant=single(P, i), duration_s=args.duration, record=True, quantise=False)
        worst = max(worst, float(np.max(np.abs(ri.z - zi))))
    t = time.perf_counter()
    ivp_trial(rig, cfg, P, 0, args.duration, 1e-9, 1e-12)        # the old baseline's tolerance, one trial
    t_old = time.perf_counter() - t
    slow_per_trial = t_ivp / args.baseline
    slow = slow_per_trial * args.trials
    print(f"solve_ivp per-trial loop (RK45, rtol {rtol:.0e}): {slow_per_trial:.2f} s per trial "
          f"(mean of {args.baseline}), "
          f"{slow:.0f} s scaled to {args.trials} trials; old baseline (rtol 1e-9, atol 1e-12): {t_old:.2f} s per trial "
          f"(trial 0)")
    print(f"ratio numpy loop vs solve_ivp {slow / fast:.0f}x (fair), {t_old * args.trials / fast:.0f}x (old, rtol "
          f"1e-9); largest trajectory difference {worst * 1e6:.3g} µm (tolerance 1 µm = half the sensor resolution)")


if __name__ == "__main__":
    main()
