"""The command line's parsers: every ``tuner`` subcommand, its options with their units and defaults, its help;
and the checks across options, before any command runs (:func:`check_options`).

:func:`build_parser` is what :mod:`tuner.cli` parses with; the commands whose report module owns its options
(``startup``, ``calibrate``, ``calibrate-plan``) add their own parsers (``add_parser``).

The checks, one table each:

- :data:`DEPENDS`: an option that does nothing without another one (``survive --seed`` without ``--rigs``) is
  refused, naming both, instead of being silently ignored;
- :data:`OUTPUTS`: every option that names an output file or directory; an empty path is refused, and the
  directory the output goes into must accept a new file, found before the computation (not after it).

A refusal is a :class:`~tuner.errors.TunerInputError`: one line, exit 2, nothing written.
"""
from __future__ import annotations

import argparse
import contextlib
import errno
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from ..errors import TunerInputError
from ..limits import seed_arg
from ..provenance import __version__

__all__ = ["build_parser", "check_options", "given_options", "DEPENDS", "OUTPUTS"]

#: a usage error's exit status (tuner.cli.EXIT_INPUT)
EXIT_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), as every other bad input."""

    def error(self, message: str):  # noqa: D401 - argparse API
        from .text import printable
        self.exit(EXIT_INPUT, printable(f"{self.prog}: error: {message} (see --help)") + "\n")


def _status_epilog() -> str:
    """The status table of ``tuner tune --help`` (from :data:`tuner.tuning.STATUS_TABLE`)."""
    import textwrap

    from ..tuning.problem import STATUS_TABLE

    lines = textwrap.wrap("statuses (the JSON key \"status\"; \"reason\" says why, \"solver_stats\" has every "
                          "solver return status, \"best_point\" the best gains a failed run reached, labelled as not "
                          "meeting the specification):", 100)
    for name, (meaning, code, proof) in STATUS_TABLE.items():
        lines += textwrap.wrap(f"{meaning}. Proof: {proof}.", 100, initial_indent=f"  {name:<20} exit {code}  ",
                               subsequent_indent=" " * 31)
    return "\n".join(lines) + "\nexit status: 0 optimal, 2 bad input, 3 any other status (nothing written)"


# ---------------------------------------------------------------- survive
def _add_design_source(parser, params_help: str) -> None:
    """PARAMS and the design to run (--gains or --controller) of simulate, validate and survive."""
    parser.add_argument("params", metavar="PARAMS", help=params_help)
    parser.add_argument("--gains", help='"kp1,kd1,kp2,kd2,…" in rad/m and rad·s/m')
    parser.add_argument("--controller", metavar="FILE", help="gains file (a tuner-gains/2 file runs with its own "
                        "derivative filter τ and reference prefilter), or exported controller file: that file "
                        "then runs itself (its sample time, filter, delay, setpoints, limits, trip rule), after the "
                        "checks of tuner verify --params (a mismatch is refused, exit 2)")
    _add_derivative_filter_option(parser)


def _add_derivative_filter_option(parser) -> None:
    parser.add_argument("--derivative-filter", type=float, metavar="S",
                        help="with --gains: the derivative filter time constant τ in s (default: the parameter "
                             "file's controller.derivative_filter_s), e.g. the τ that tune --objective survive "
                             "reported with the gains (a tuner-gains/2 file from tune --out carries it)")


def _add_codegen_outputs(parser) -> None:
    """The C and ROS 2 outputs of codegen and export (tuner.rigside.codegen)."""
    parser.add_argument("--ros2-params", metavar="FILE", help="also write the law's constants as a ROS 2 parameter "
                        "file (NODE: ros__parameters: …, floats in their shortest exact decimal form)")
    parser.add_argument("--ros2-node", metavar="NAME",
                        help="with --ros2-params: the node the parameters are for (default tuner_law; "
                             "/namespace/node or /** allowed)")


def _add_cluster_options(parser, what: str | None, *, description: str | None = None,
                         workers: str = "worker processes of a new local cluster (0: serially)") -> None:
    """--workers / --scheduler / --connect-timeout: of a command whose simulation batches can run on Dask (``what``
    runs as chunks of rigs), or with its own group ``description`` and ``workers`` help (``tuner study``)."""
    g = parser.add_argument_group("on a Dask cluster", description or (
        f"{what} as chunks of rigs, each a Dask task on a worker (one thread each); the same numbers as serially, "
        "bit for bit (default: serially here, the simulation on every core)"))
    g.add_argument("--workers", type=int, metavar="N", help=workers)
    g.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler (tcp://host:port)")
    g.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for --scheduler before giving up (default 10; exit 2)")


def _add_export_parser(sub) -> None:
    e = sub.add_parser("export", help="write the controller file the rig's real-time controller loads",
                       description="Validate the gains (stability of the sampled loop the rig runs, the nonlinear "
                       "simulation and, with --trials, a Monte Carlo) and write the versioned controller YAML "
                       "(docs/export-format.md) atomically, with every check's criterion and value. Exit 3 and "
                       "nothing written when the gains are unstable or a check fails (unless "
                       "--allow-failed-validation).")
    e.add_argument("params", metavar="PARAMS", help="parameter file (YAML)")
    e.add_argument("gains_file", metavar="GAINS_FILE", nargs="?", help="gains file (YAML, docs/gains-file.md): a "
                   "tuner-gains/2 file's τ and prefilter are validated and written into the controller file")
    e.add_argument("--gains", help='"kp1,kd1,kp2,kd2,…" in rad/m and rad·s/m')
    _add_derivative_filter_option(e)
    e.add_argument("--out", required=True, metavar="FILE", help="controller file to write")
    e.add_argument("--force", action="store_true", help="replace existing regular files (the controller file, the C "
                   "and ROS 2 files; never one of the inputs)")
    e.add_argument("--timestamp", default="unspecified",
                   help="provenance timestamp (caller-supplied, so that the output is reproducible)")
    e.add_argument("--trials", type=int, default=0, help="also run a Monte Carlo of N trials into the file")
    e.add_argument("--seed", type=seed_arg, default=0)
    e.add_argument("--min-levitated-fraction", type=float, default=None, metavar="F",
                   help="with --trials: the Monte Carlo criterion, at least this fraction of the trials must "
                        "levitate (default 0.95)")
    e.add_argument("--allow-failed-validation", action="store_true",
                   help="write the file although a validation check fails (the file records forced: true); "
                   "unstable gains are never written")
    e.add_argument("--c", metavar="DIR", help="also write the law in C99 (tuner_law.h, tuner_law.c; as tuner "
                   "codegen) into DIR (created; its parent must exist)")
    _add_codegen_outputs(e)
    e.add_argument("--json", action="store_true", help="print one JSON object")


def _add_codegen_parser(sub) -> None:
    cg = sub.add_parser(
        "codegen", help="write the exported law in C99 (and as ROS 2 parameters) for the rig's real-time task",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Read an exported controller file (checked as tuner verify does: integrity) and write the law "
        "it runs as freestanding C99 into --out DIR: tuner_law.h (every constant the law uses, units in the names, "
        "as exact hexadecimal doubles; the file's SHA-256 and format version; the boot check's hash of the "
        "parameter block) and tuner_law.c (tuner_law_init, tuner_law_step: measured gaps and references -> angle "
        "command, the trip rule, tuner_law_boot_check; no malloc, no libm, the state a struct the caller owns). "
        "Compiled with -ffp-contract=off on IEEE doubles it gives the commands of the reference controller bit for "
        "bit (docs/export-format.md, \"Running the law in C\"). Both structures, pd and pid.",
        epilog="exit status: 0 written, 2 bad input (an unreadable or refused controller file, an existing output "
        "without --force; nothing written), 3 a law the generator does not write (nothing written).\n"
        "example:\n  tuner codegen results/sun2018/controller.yaml --out firmware/ --ros2-params law.yaml")
    cg.add_argument("controller", metavar="CONTROLLER", help="exported controller file (tuner-controller YAML)")
    cg.add_argument("--out", metavar="DIR", help="directory of tuner_law.h and tuner_law.c (created; its parent "
                    "must exist)")
    _add_codegen_outputs(cg)
    cg.add_argument("--force", action="store_true", help="replace existing regular files (never the input)")
    cg.add_argument("--json", action="store_true", help="print one JSON object")


def _add_study_parser(sub) -> None:
    st = sub.add_parser(
        "study", help="a design study: many rigs, each tuned and measured, as tasks on Dask",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run every point of a study file (docs/studies.md: a base parameter file, swept keys, the "
        "tuning spec, the metrics) as a task on Dask distributed: a LocalCluster of --workers processes (one thread "
        "each) by default, the scheduler at --scheduler ADDRESS if given (the same code path), or serially in this "
        "process with --workers 0. The table (one row a point, units in the column names) goes to --out DIR as "
        "results.parquet and results.csv, rewritten atomically after every finished point; --resume keeps the "
        "points DIR already has (keyed by a content hash of the rig and the spec) and computes the rest. A point "
        "that fails is a row with its status and reason; the study goes on.",
        epilog="exit status: 0 the study ran (failed points are data), 2 bad input (study file, unreachable "
        "scheduler, an output directory holding another study's results), 130 interrupted (the points finished so "
        "far stay in --out: --resume continues).\n"
        "example:\n  tuner study results/studies/paper-rig/study.yaml --workers 2 --out /tmp/paper-rig")
    st.add_argument("study", metavar="STUDY", help="study file (YAML)")
    _add_cluster_options(st, None, description="Each point is a Dask task: a LocalCluster of --workers processes "
                         "(one thread each), or the scheduler at --scheduler", workers="worker processes of the "
                         "local cluster (default: the CPU count); 0: serially, here")
    st.add_argument("--out", metavar="DIR", help="output directory (created; its parent must exist)")
    st.add_argument("--resume", action="store_true", help="keep the points --out already holds for this study")
    st.add_argument("--force", action="store_true",
                    help="replace another study's results in --out (or this study's, without --resume), and plots")
    st.add_argument("--plot", metavar="DIR", help="write the study's plots (curves, heat maps, Pareto front, "
                    "sensitivity ranking) and summary.md to DIR")
    st.add_argument("--json", action="store_true", help="print one JSON object")


def _add_survive_parser(sub) -> None:
    sv = sub.add_parser(
        "survive", help="survival envelope: the largest disturbance of each kind a design survives",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="For every disturbance kind, every ball and both signs, the largest magnitude after which the "
        "nonlinear closed loop (as tuner simulate: servo limits, sampling, delay, filter, quantisation, sensor range, "
        "trip rule) keeps every ball levitated and comes back to rest, found by bracketing and bisection to the "
        "relative --tolerance, all cases in one vectorised simulation per round. Each limit comes with the failure "
        "mode just beyond it (struck yoke, left the sensor range, tripped, still moving), the constraint reached "
        "first in that run (gap room, speed limit, angle range, sensor range, rest band) and the prediction of the "
        "sampled linear loop. Also reports the rest jitter (peak-to-peak ball motion at rest under quantisation) "
        "and the angle command's noise at rest. Each magnitude runs at --phases quantisation phases (a constant "
        "sensor offset of p/P of a resolution on every ball from t = 0) and counts as survived only when every "
        "phase survives: near its edge survival is chaotic, and one phase alone gives an edge that moves by several "
        "per cent with any detail of the run.",
        epilog="kinds and units: sensor = sensor offset [m], reference = reference step [m] (both shown in µm), "
        "force = force step [N], impulse = momentum [N·s]; up-positive.\n"
        "at rest: over the last 10 % of the run every ball's peak-to-peak stays within the file's "
        "tuning.max_rest_jitter_m, or, when the file states none, within max(5 % of the smallest "
        "gap or 10 sensor resolutions, 3 × the design's own rest jitter).\n"
        "example:\n  tuner survive problems/sun2018.yaml --gains=-3372.39,-36.9985,4125.44,40.191 --kinds sensor")
    _add_design_source(sv, "parameter file (YAML) with servo, sensor and controller sections")
    sv.add_argument("--kinds", default=",".join(("sensor", "reference", "force", "impulse")),
                    help="comma-separated disturbance kinds (default: sensor,reference,force,impulse)")
    sv.add_argument("--tolerance", type=float, default=0.02, metavar="R",
                    help="relative tolerance of each limit, in [0.001, 1) (default 0.02)")
    sv.add_argument("--duration", type=float, default=1.0, metavar="S",
                    help="simulated time of each run in s (default 1; the last 10 %% is the rest window)")
    sv.add_argument("--step-time", type=float, default=0.1, metavar="S",
                    help="time of the disturbance in s (default 0.1, as tuner simulate)")
    sv.add_argument("--phases", type=int, default=4, metavar="P",
                    help="quantisation phases per magnitude, every one must survive (default 4; 1: phase 0 only)")
    sv.add_argument("--substeps", type=int, default=2, metavar="N",
                    help="RK4 steps per controller sample (default 2, as tuner simulate); near a limit the outcome "
                         "of a run changes with it, so a second value shows how much of a limit is integration")
    sv.add_argument("--rigs", type=int, default=0, metavar="N",
                    help="also judge the design on N rigs drawn from the file's uncertainty box (seeded by --seed): "
                         "each limit is the worst over the nominal rig and the draws, with the rig that set it")
    sv.add_argument("--seed", type=seed_arg, default=0, metavar="S", help="seed of the --rigs draws (default 0)")
    sv.add_argument("--vertices", action="store_true",
                    help="also judge it on every vertex of the uncertainty box (2^(3N+1) rigs)")
    sv.add_argument("--fraction-phases", type=int, default=0, metavar="P",
                    help="also run every case at P quantisation phases (on every rig of --rigs/--vertices) at every "
                         "magnitude of a fixed lattice around it (from an eighth of the rig's own scale of the "
                         "disturbance, or half the envelope's limit, to four times that scale, or twice its first "
                         "failure): the failing fraction, the integrated limit (the mean over the runs of the "
                         "magnitude each survives, with its standard error: the figure to compare designs by, where "
                         "the envelope's edge can jump) and the mean limit (of each run's first failure) "
                         "(default 0: not run; 16 is a good start)")
    sv.add_argument("--fraction-per-octave", type=int, default=12, metavar="N",
                    help="lattice points per octave of magnitude for --fraction-phases (default 12, 2^(1/12): about "
                         "6 %% apart)")
    sv.add_argument("--plot", metavar="FILE.png", help="bar chart of the envelope per kind, ball and sign (with "
                    "--fraction-phases also the failing fraction against the magnitude)")
    sv.add_argument("--force", action="store_true", help="replace an existing regular file (never one of the inputs)")
    sv.add_argument("--json", action="store_true", help="print one JSON object")
    _add_cluster_options(sv, "With --rigs or --vertices, the rigs run")


def _add_lift_off_options(sp_) -> None:
    """``simulate`` and ``validate``: the lift-off start from the mechanical stops."""
    sp_.add_argument("--lift-off", action="store_true",
                     help="start every ball at rest on its mechanical stop (the file's balls[].stop_gap_m, or "
                          "--stop-gaps), the controller engaged at t = 0, as a real rig starts; a ball still or "
                          "again on its stop at the end has failed (default: each ball at its setpoint)")
    sp_.add_argument("--stop-gaps", metavar="G1,G2,…", help="with --lift-off: the gap of each ball on its stop "
                     "in m, in the file's ball order")
    sp_.add_argument("--start-angle", type=float, metavar="DEG", help="with --lift-off: the servo's angle at "
                     "rest at t = 0 in degrees (default θ0)")


def _add_validate_options(sp_) -> None:
    """``validate``'s own options."""
    sp_.add_argument("--trials", type=int, required=True, help="number of Monte Carlo trials (rigs drawn "
                     "from the box; 299 that all pass certify P(fail) <= 1 %% at 95 %%)")
    sp_.add_argument("--seed", type=seed_arg, default=0, help="seed of the parameter draws")
    sp_.add_argument("--spec", action="store_true",
                     help="judge each drawn rig by the file's tuning.disturbances as well (each disturbance, "
                          "ball and sign at --phases quantisation phases, and the rest bound), not only at "
                          "rest: the certificate of the rig as built")
    sp_.add_argument("--phases", type=int, default=4, metavar="P",
                     help="quantisation phases of each disturbance with --spec (default 4)")
    sp_.add_argument("--box-scale", type=float, metavar="S",
                     help="draw from the file's uncertainty box scaled by S (default 1)")
    _add_cluster_options(sp_, "With --spec, the drawn rigs run")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="tuner", description="Tune PD gains of a flux-path permanent-magnet suspension rig. "
                "Units: SI inside; kp in rad/m, kd in rad·s/m; Δθ = −Σ (kp_j z_j + kd_j ż_j), z up-positive.",
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog="typical session:\n"
                       "  tuner model problems/sun2018.yaml                 # operating point, a_j, b_j\n"
                       "  tuner tune problems/sun2018.yaml --out g.yaml     # optimal, verified gains\n"
                       "  tuner check problems/sun2018.yaml g.yaml          # verdict, poles, margins\n"
                       "  tuner simulate problems/sun2018.yaml --controller g.yaml --step reference:left:2e-6 "
                       "--plot step.png\n"
                       "  tuner export problems/sun2018.yaml g.yaml --out controller.yaml\n"
                       "exit status: 0 success (an unstable verdict is data), 2 bad input, 3 refused or no design, "
                       "130 interrupted\n"
                       "every reporting command takes --json; each command has its own --help")
    p.add_argument("--version", action="version", version=f"tuner {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    m = sub.add_parser("model", help="operating point and linear model of a rig",
                       description="Solve the operating point and print the linear model (a_j, b_j, A, B).")
    m.add_argument("params", metavar="PARAMS", help="parameter file (YAML)")
    m.add_argument("--at", choices=("equilibrium", "stated"), default="equilibrium",
                   help="linearise at the true equilibrium of θ0 (default) or at the file's stated gaps")
    m.add_argument("--json", action="store_true", help="print one JSON object")

    c = sub.add_parser("check", help="exact stability verdict for a gain set",
                       description="Routh–Hurwitz verdict, each condition, the poles and what would have to change. "
                       "Exit 0 whether or not the gains are stable.")
    c.add_argument("params", metavar="PARAMS", help="parameter file (YAML)")
    c.add_argument("gains_file", metavar="GAINS_FILE", nargs="?", help="gains file (YAML, docs/gains-file.md): "
                   "a tuner-gains/2 file is a whole design (gains, derivative filter τ, reference prefilter), checked "
                   "with its own τ")
    c.add_argument("--gains", help='"kp1,kd1,kp2,kd2,…" in rad/m and rad·s/m')
    _add_derivative_filter_option(c)
    c.add_argument("--model", choices=("ideal", "servo", "full", "discrete"), default=None,
                   help="ideal: θ = θ_ref; servo: + PD3 servo loop; full: + derivative filter and sampling delay "
                   "(Padé); discrete: the sampled loop the rig runs (exact ZOH, the controller's difference "
                   "equations, poles z, reported as s = ln(z)/T). Default, as for every command: the file's "
                   "tuning.model, else the richest model the file supports (discrete with a controller section, "
                   "servo with a servo, else ideal)")
    c.add_argument("--at", choices=("equilibrium", "stated"), default=None,
                   help="operating point (default: the file's tuning.at, else equilibrium)")
    c.add_argument("--json", action="store_true", help="print one JSON object")

    r = sub.add_parser("region", help="map of the stabilising gain region",
                       description="Classify a grid of gain sets on 2-D slices, compute the exact kp polyhedron "
                       "(ideal model, N = 2) and the volume fraction of the stabilising set in the gain box.")
    r.add_argument("params", metavar="PARAMS", help="parameter file (YAML)")
    r.add_argument("--fix", help='the fixed gains of the slices, e.g. "kd1=-40,kd2=45" or "kp1=...,kp2=..."')
    r.add_argument("--model", choices=("ideal", "servo", "full", "discrete"), default=None, help="as for check")
    r.add_argument("--at", choices=("equilibrium", "stated"), default=None,
                   help="operating point (default: the file's tuning.at, else equilibrium)")
    r.add_argument("--samples", type=int, default=200_000, help="Monte Carlo samples for the volume fraction")
    r.add_argument("--seed", type=seed_arg, default=0)
    r.add_argument("--resolution", type=int, default=400, help="grid points per axis of each slice")
    r.add_argument("--plot", metavar="FILE.png", help="write the slices as a PNG")
    r.add_argument("--force", action="store_true", help="replace an existing regular file (never one of the inputs)")
    r.add_argument("--mark", metavar="GAINS_FILE", action="append",
                   help="gains file to mark on the plot (repeatable), e.g. the published or tuned gains; a design "
                        "(tuner-gains/2) whose τ differs from the parameter file's is marked with its τ, and "
                        "its own verdict on that τ is reported")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    t = sub.add_parser("tune", help="optimise the gains (CasADi/IPOPT, CVXPY/Clarabel)",
                       description="Search the stabilising region for the best damping and decay. Exit 0 when a "
                       "result meeting the specification was found (and verified by eigenvalues), 3 when none was "
                       "(with the status, the reason and the best point reached), 2 on bad input. Only the status "
                       "infeasible is a proof that no gains exist.",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_status_epilog())
    t.add_argument("params", metavar="PARAMS", help="parameter file (YAML); its tuning section gives the defaults")
    t.add_argument("--survive", action="append", metavar="KIND:MAGNITUDE",
                   help="survival constraint of any objective (repeatable): survive KIND (sensor, reference: m; "
                        "force: N; impulse: N·s) of MAGNITUDE on each ball, both signs, in the nonlinear simulation")
    t.add_argument("--fixed-filter", action="store_true",
                   help="--objective survive keeps the file's derivative filter τ (default: τ is tuned too)")
    t.add_argument("--generations", type=int, metavar="G",
                   help="--objective survive: end the CMA-ES search after G generations in all (at most "
                        "max(40, G/3) from each of its three best starts), so that the result does not depend on "
                        "the machine's speed (default: up to 40 a start, cut by --time-limit)")
    t.add_argument("--robust-rigs", type=int, metavar="N",
                   help="--objective survive, robust mode: score the worst over a training set of plants that an "
                        "adversary grows from the nominal with the rigs failing the file's tuning.disturbances among "
                        "the box's vertices and N seeded draws, then certify the winner on --certificate-rigs fresh "
                        "draws (docs/robust.md; default: the file's tuning.robust_rigs, else 0 = nominal only)")
    t.add_argument("--box-scale", type=float, metavar="S",
                   help="scale the file's uncertainty box by S before tuning (a design study: the largest tolerance "
                        "a structure holds; default 1)")
    t.add_argument("--structure", choices=("pd", "pid"),
                   help="the control law (default: the file's controller.structure, else pd): pd, the paper's; pid, "
                        "pd plus one integrator on sum_j ki_j (z_j - r_j) with anti-windup. --objective survive tunes "
                        "the integral gains with the others (start: the file's, else equal gains with a 0.3 s "
                        "integral time); the other objectives keep the file's controller.integral_gains_rad_per_m_s")
    t.add_argument("--certificate-rigs", type=int, metavar="N",
                   help="fresh draws of the robust mode's held-out certificate (default: the file's "
                        "tuning.certificate_rigs, else 299: all passing gives P(fail) <= 1 %% at 95 %%)")
    t.add_argument("--objective", choices=("decay", "damping", "robust", "center", "margin", "radius", "survive"),
                   help="decay: max α s.t. ζ ≥ ζ_min; damping: max ζ s.t. α ≥ α_min; robust: decay on every "
                   "vertex of the uncertainty box; center: Chebyshev centre of the kp slice (ideal model); margin: "
                   "max disk margin at the angle command s.t. ζ ≥ ζ_min and α ≥ α_min; radius: max the uniform "
                   "relative "
                   "uncertainty ρ of m, k, θ0 whose box vertices all meet the spec (bisection)")
    t.add_argument("--min-damping", type=float, metavar="Z", help="ζ_min (default from the file, else 0.5)")
    t.add_argument("--min-decay", type=float, metavar="A", help="α_min in 1/s (default 0)")
    t.add_argument("--max-natural-frequency", type=float, metavar="W", help="ω_max in rad/s (optional)")
    t.add_argument("--max-static-sensitivity", type=float, metavar="S",
                   help="bound on |steady-state displacement| per unit sensor offset, m/m (optional)")
    t.add_argument("--min-disk-margin", type=float, metavar="D", help="disk margin at the angle command ≥ D")
    t.add_argument("--max-noise", type=float, metavar="RAD",
                   help="RMS angle command from sensor quantisation ≤ RAD (through the discrete PD law)")
    t.add_argument("--model", choices=("ideal", "servo", "full", "discrete"), help="as for check")
    t.add_argument("--at", choices=("equilibrium", "stated"), help="operating point (default: equilibrium)")
    t.add_argument("--method", choices=("auto", "casadi", "cvxpy"), default="auto",
                   help="casadi: IPOPT multi-start (any model); cvxpy: LMI synthesis (ideal model); auto: casadi, "
                   "seeded with the LMI design on the ideal model")
    t.add_argument("--formulation", choices=("auto", "factor", "routh"), default="auto",
                   help="NLP of the casadi method: factor (the real factors of the closed-loop polynomial, each "
                   "with its Hurwitz conditions; fast, regular at coalescing poles), routh (barrier continuation "
                   "on the Routh entries of the whole polynomial; reports which constraint fails), auto: factor, "
                   "then routh if no factored start verifies")
    t.add_argument("--starts", type=int, help="multi-start count (default 24)")
    t.add_argument("--seed", type=seed_arg, default=0, help="seed of the start points")
    t.add_argument("--time-limit", type=float, metavar="S", help="wall-time limit in s of the whole search (default "
                   "120): it ends the placing of start points, the multi-start and, through IPOPT's own wall-time "
                   "limit, each solve; with --objective survive it ends the search a quarter of the limit (at most "
                   "60 s) early, and the verification of the winners in the nonlinear simulation then runs to its "
                   "end (it is not cut: a minute or more on a slow machine); status time_limit when it ran out "
                   "before a verified design")
    t.add_argument("--out", metavar="FILE", help="write the tuned design as a gains file (YAML, tuner-gains/2: the "
                   "gains, the derivative filter τ they were tuned with, the reference prefilter), atomically")
    t.add_argument("--export", metavar="FILE", help="also write the controller file for the rig (as tuner export)")
    t.add_argument("--force", action="store_true", help="replace an existing regular file (never one of the inputs)")
    t.add_argument("--no-simulate", action="store_true",
                   help="skip the nonlinear-simulation check of the result (eigenvalue verification always runs)")
    t.add_argument("--timestamp", default="unspecified", help="provenance timestamp of --export")
    t.add_argument("--json", action="store_true", help="print one JSON object")
    _add_cluster_options(t, "The robust mode's judgements over many rigs (the training set, the adversary's pool, "
                            "the held-out certificate) run")
    for name, helptext in (("simulate", "nonlinear closed-loop simulation of one rig"),
                           ("validate", "Monte Carlo over the parameter file's uncertainty box")):
        sp_ = sub.add_parser(name, help=helptext, description=helptext + ". The PD law runs as the discrete "
                             "controller (sample time, filter, delay of the file, or of an exported --controller "
                             "file, with its trip rule) with the servo's limits and the sensor's range and "
                             "quantisation. A file without a sensor section is simulated with an ideal sensor (no "
                             "quantisation, no range), and the output says so.")
        _add_design_source(sp_, "parameter file (YAML)")
        sp_.add_argument("--step", action="append", metavar="KIND:BALL:VALUE",
                         help="disturbance (repeatable): reference|sensor (m, up-positive), force (N, up), "
                         "impulse (N·s, up) on the named ball, e.g. reference:left:2e-6")
        with_ = {"simulate": "only with --step", "validate": "with --step or --spec"}[name]
        sp_.add_argument("--step-time", type=float, default=0.1,
                         help=f"time of the --step disturbances in s (default 0.1; {with_})")
        sp_.add_argument("--duration", type=float, default=1.0, help="simulated time in s (default 1)")
        _add_lift_off_options(sp_)
        sp_.add_argument("--json", action="store_true", help="print one JSON object")
        if name == "simulate":
            sp_.add_argument("--plot", metavar="FILE.png", help="ball positions, angle command and angle vs time")
            sp_.add_argument("--force", action="store_true",
                             help="replace an existing regular file (never one of the inputs)")
            sp_.add_argument("--no-quantisation", action="store_true", help="ideal sensor (no quantisation)")
        else:
            _add_validate_options(sp_)
    _add_export_parser(sub)
    _add_codegen_parser(sub)
    _add_survive_parser(sub)
    _add_study_parser(sub)
    vf = sub.add_parser("verify", help="check an exported controller file",
                        description="Refuse a file whose version, units, keys, numbers, checksum or stability "
                        "re-check is off (integrity only: the checksum detects accidents, anyone can recompute it). "
                        "With --params, also recompute from the parameter file everything it determines (rig, balls, "
                        "sample time, filter, delay, servo, θ0, setpoints, safety limits, rig units, the stability "
                        "polynomial rebuilt from the rig and the file's gains) and refuse every mismatch.")
    vf.add_argument("file", metavar="FILE", help="exported controller file")
    vf.add_argument("--params", metavar="PARAMS", help="parameter file the export must match")
    vf.add_argument("--json", action="store_true", help="print one JSON object")
    from . import calibrate as calibrate_cmd
    from . import startup as startup_cmd
    startup_cmd.add_parser(sub)
    calibrate_cmd.add_parser(sub)
    calibrate_cmd.add_plan_parser(sub)
    return p


# ---------------------------------------------------------------- checks across options
#: per command: (option, the options it needs (any one, with a value), what it does), the options by their dest;
#: the option counts as given when the command line names it, even with its default value
DEPENDS: dict[str, tuple[tuple[str, tuple[str, ...], str], ...]] = {
    "tune": (("force", ("out", "export"), "it lets an existing --out or --export file be replaced"),
             ("connect_timeout", ("scheduler",), "it is the time to wait for --scheduler"),
             ("workers", ("robust_rigs",), "only the robust mode judges designs on many rigs"),
             ("scheduler", ("robust_rigs",), "only the robust mode judges designs on many rigs"),
             ("certificate_rigs", ("robust_rigs",), "it sizes the certificate of the robust mode (--robust-rigs N > "
                                                    "0, or the file's tuning.robust_rigs)")),
    "simulate": (("force", ("plot",), "it lets an existing --plot file be replaced"),
                 ("step_time", ("step",), "it is the time of the --step disturbances"),
                 ("stop_gaps", ("lift_off",), "it places the stops the balls start on"),
                 ("start_angle", ("lift_off",), "it is the servo's angle on the stops")),
    "validate": (("phases", ("spec",), "it sets the quantisation phases of --spec"),
                 ("stop_gaps", ("lift_off",), "it places the stops the balls start on"),
                 ("start_angle", ("lift_off",), "it is the servo's angle on the stops"),
                 ("step_time", ("step", "spec"), "it is the time of the --step disturbances, or of --spec's"),
                 ("workers", ("spec",), "only --spec runs batches of rigs"),
                 ("scheduler", ("spec",), "only --spec runs batches of rigs"),
                 ("connect_timeout", ("scheduler",), "it is the time to wait for --scheduler")),
    "survive": (("seed", ("rigs",), "it seeds the draws of --rigs N"),
                ("connect_timeout", ("scheduler",), "it is the time to wait for --scheduler"),
                ("workers", ("rigs", "vertices"), "only the rigs of --rigs or --vertices run as batches of rigs"),
                ("scheduler", ("rigs", "vertices"), "only the rigs of --rigs or --vertices run as batches of rigs"),
                ("force", ("plot",), "it lets an existing --plot file be replaced"),
                ("fraction_per_octave", ("fraction_phases",), "it sets the lattice of --fraction-phases")),
    "export": (("seed", ("trials",), "it seeds the Monte Carlo of --trials N"),
               ("min_levitated_fraction", ("trials",), "it is the criterion of the Monte Carlo of --trials N")),
    "region": (("force", ("plot",), "it lets an existing --plot file be replaced"),),
    "study": (("resume", ("out",), "it keeps the points --out DIR already holds"),
              ("force", ("out", "plot"), "it lets the results in --out or the plots in --plot be replaced"),
              ("connect_timeout", ("scheduler",), "it is the time to wait for --scheduler")),
    "startup": (("force", ("markdown", "plot"), "it lets an existing --markdown or --plot file be replaced"),),
    "calibrate": (("force", ("out",), "it lets an existing --out file be replaced"),),
}

#: per command: every option naming an output, and whether it names a file or a directory
OUTPUTS: dict[str, tuple[tuple[str, str], ...]] = {
    "tune": (("out", "file"), ("export", "file")),
    "simulate": (("plot", "file"),),
    "survive": (("plot", "file"),),
    "region": (("plot", "file"),),
    "export": (("out", "file"), ("c", "directory"), ("ros2_params", "file")),
    "codegen": (("out", "directory"), ("ros2_params", "file")),
    "study": (("out", "directory"), ("plot", "directory")),
    "startup": (("markdown", "file"), ("plot", "file")),
    "calibrate": (("out", "file"),),
}


def _option(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def _file_robust_rigs(args) -> int:
    """``tune``'s robust mode: ``--robust-rigs``, else the parameter file's ``tuning.robust_rigs``."""
    if args.robust_rigs is not None:
        return args.robust_rigs
    from ..model.rig import load_rig
    return load_rig(args.params).tuning.robust_rigs


#: the value that decides whether a needed option is there, where it is not just the option's own value
EFFECTIVE: dict[str, Callable] = {"robust_rigs": _file_robust_rigs}


def _present(args, dest: str) -> bool:
    value = EFFECTIVE[dest](args) if dest in EFFECTIVE else getattr(args, dest, None)
    return value is not None and value is not False and value != 0 and value != []


def _suppress_defaults(parser: argparse.ArgumentParser) -> None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _suppress_defaults(sub)
        elif action.dest != "help":
            action.default = argparse.SUPPRESS


def given_options(argv: Sequence[str]) -> set[str]:
    """The dests the command line ``argv`` gives (its defaults left out, abbreviations and ``--opt=value`` as
    argparse reads them): the same parse with every default suppressed."""
    parser = build_parser()
    _suppress_defaults(parser)
    return set(vars(parser.parse_known_args(list(argv))[0]))


def refuse_ignored(args, given: set[str]) -> None:
    """Refuse an option of :data:`DEPENDS` given without any option it needs."""
    for dest, needs, what in DEPENDS.get(args.command, ()):
        if dest in given and not any(_present(args, n) for n in needs):
            value = getattr(args, dest)
            wanted = " or ".join(_option(n) for n in needs)
            raise TunerInputError(_option(dest), dest, f"goes with {wanted} ({what}) and does nothing without it: "
                                  f"give {wanted} or leave {_option(dest)} out", value,
                                  show_value=not isinstance(value, bool))


def _probe(directory: Path, name: str) -> str | None:
    """Why ``directory`` does not take a new file (None: it does). The permission bits are asked first
    (``os.access``, nothing touched); where they allow it, a temporary file is made there and removed, named as
    :func:`tuner.fileio.atomic_write_bytes` names its own (a leftover is removed by the next write), and the
    directory's access and modification times are put back (where the user owns it: ``os.utime``)."""
    if not os.access(directory, os.W_OK | os.X_OK):
        return os.strerror(errno.EACCES)
    before = os.stat(directory)
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.{os.getpid()}.", suffix=".tmp")
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(tmp)
    with contextlib.suppress(OSError):
        os.utime(directory, ns=(before.st_atime_ns, before.st_mtime_ns))
    return None


def check_output_paths(args) -> None:
    """Every output option of :data:`OUTPUTS`: not an empty path, and in a directory that takes a new file."""
    outputs = [(dest, kind, getattr(args, dest)) for dest, kind in OUTPUTS.get(args.command, ())
               if getattr(args, dest, None) is not None]
    for dest, kind, value in outputs:
        if not str(value):
            raise TunerInputError(_option(dest), dest, f"must name a {kind} (not empty)", value)
    for dest, kind, value in outputs:
        path = Path(value)
        where = path if kind == "directory" and path.is_dir() else path.parent
        if where.is_dir():      # a missing directory is refused by the command's own check, in its words
            why = _probe(where, path.name if kind == "file" else "tuner")
            if why is not None:
                raise TunerInputError(_option(dest), dest, f"must be writable: {where} takes no new file ({why})",
                                      str(value))


def check_options(args, argv: Sequence[str]) -> None:
    """:func:`check_output_paths` and :func:`refuse_ignored`, before the command runs."""
    check_output_paths(args)
    if args.command in DEPENDS:
        refuse_ignored(args, given_options(argv))
