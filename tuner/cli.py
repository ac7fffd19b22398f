"""Command-line interface: parses, calls the library, prints. Nothing else.

Exit status: 0 success (also for an unstable verdict: the verdict is data),
2 bad input (one line on stderr, nothing written), 3 a refusal or no design (a
tuning status other than optimal), 130 interrupted (Ctrl-C: one line, nothing written).
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import TunerError, TunerInputError
from .report import commands as reports
from .report import text
from .report.parsers import build_parser, check_options
from .report.progress import study_progress, terminal_progress

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_INPUT, EXIT_REFUSED, EXIT_INTERRUPTED = 0, 2, 3, 130
#: an exception tuner did not expect: a bug, reported in one line
EXIT_BUG = 1


def _plain(o, path: str, non_finite: dict):
    """Plain JSON values; a NaN or infinite number becomes null and its path goes to ``non_finite``."""
    if isinstance(o, dict):
        return {k: _plain(v, f"{path}.{k}" if path else str(k), non_finite) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v, f"{path}[{i}]", non_finite) for i, v in enumerate(o)]
    if isinstance(o, np.ndarray):
        return _plain(o.tolist(), path, non_finite)
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (np.integer, int)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        x = float(o)
        if not math.isfinite(x):
            non_finite[path] = "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
            return None
        return x
    return o


def _json(obj) -> str:
    """One JSON object; every non-finite number is written as null and named in ``non_finite``
    (path → "nan", "inf" or "-inf"), so the output is always valid JSON."""
    non_finite: dict = {}
    out = _plain(obj, "", non_finite)
    if non_finite and isinstance(out, dict):
        out["non_finite"] = non_finite
    return json.dumps(out, allow_nan=False)


# ---------------------------------------------------------------- simulate / validate
#: seconds of one simulated trial-second on one core, on a fast and on a slow machine (benchmarks/README.md,
#: bench_simulate.py: 0.231 s per 1000 on two AVX-512 cores, 3.667 s on two shared 2.0 GHz AVX2 cores)
TRIAL_SECOND_COST_S = (0.46e-3, 7.3e-3)


def _validate_estimate(args) -> None:
    """Before a long ``validate``: how much simulation it is and roughly how long, on stderr."""
    from . import limits
    from .model.rig import load_rig
    from .sim.simulate import check_trials

    try:
        rig = load_rig(args.params)
        n = int(args.trials)
        if getattr(args, "spec", False):
            from .sim.survival import check_phases
            check_phases(args.phases)       # (a bad count: refused by the command, in one line, not estimated)
            if not 1 <= n <= limits.MAX_PLANTS:
                return                      # refused by the command, in one line, before anything runs
        else:
            check_trials(n, float(args.duration), rig.controller.sample_time_s if rig.controller else 1e-4)
        if getattr(args, "spec", False):
            from .sim.survival import spec_trial_seconds
            trial_s = spec_trial_seconds(rig, n, int(args.phases), float(args.duration))
        else:
            trial_s = n * float(args.duration)
    except Exception:  # noqa: BLE001 - the command itself reports bad input in its own words
        return
    if not trial_s <= limits.MAX_TRIAL_SECONDS:
        return                              # refused by the command, in one line
    fast, slow = (trial_s * c / max(1, os.cpu_count() or 1) for c in TRIAL_SECOND_COST_S)
    if slow > 10:
        print(f"tuner validate: {trial_s:.3g} simulated trial-seconds, {_minutes(fast)} on a fast machine to "
              f"{_minutes(slow)} on a slow one (Ctrl-C stops it, nothing is written)", file=sys.stderr)


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.2g} minutes"


_VALUE_OPTIONS = ("--gains", "--fix", "--step", "--min-decay", "--min-damping")


def _glue_negative_values(argv: list[str]) -> list[str]:
    """Let ``--gains -91745.97,-1326.62,…`` work: argparse would read the value as an option."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in _VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and argv[i + 1][1:2].isdigit() | argv[i + 1][1:2].startswith("."):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


# ---------------------------------------------------------------- the commands: report, then print
def _print(args, rep, print_text) -> None:
    """The report as JSON (control characters escaped by ``json``), or as text with every control character a
    user's file may carry (a name, a key, a criterion) escaped: nothing reaches the terminal raw."""
    if args.json:
        print(_json(rep))
        return
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        print_text(rep)
    sys.stdout.write(text.printable(buf.getvalue(), newlines=True))


def _say(line: str) -> None:
    """One line on stderr (``tuner: error: …``, ``tuner: refused: …``), control characters escaped."""
    print(text.printable(line), file=sys.stderr)


def _model(args, argv) -> int:
    _print(args, reports.model_report(args.params, args.at), text.print_model)
    return EXIT_OK


def _check(args, argv) -> int:
    _print(args, reports.check_report(args.params, args.gains, args.gains_file, args.model, args.at,
                                      derivative_filter=args.derivative_filter), text.print_check)
    return EXIT_OK


def _waiting(args):
    """The notice of a scheduler that has not answered within a few seconds (one line on stderr)."""
    return lambda text: _say(f"tuner {args.command}: {text}")


def _on_cluster(args):
    """The command's simulation batches on the Dask cluster that --workers/--scheduler name (else here)."""
    if getattr(args, "scheduler", None) is None and getattr(args, "workers", None) is None:
        return contextlib.nullcontext()           # (no import of the study stage: it loads pandas)
    from .study.batches import batches_on_cluster
    return batches_on_cluster(getattr(args, "scheduler", None), getattr(args, "workers", None),
                              getattr(args, "connect_timeout", 10.0), waiting=_waiting(args))


def _tune(args, argv) -> int:
    with _on_cluster(args):
        rep, ok = reports.tune_report(args, progress=terminal_progress("tuner: start"),
                                      survive_progress=terminal_progress("tuner: CMA-ES generation"))
    if (rep.get("spec") or {}).get("objective") == "survive" and sys.stderr.isatty():
        print(file=sys.stderr)              # end the open-ended progress line
    _print(args, rep, text.print_tune)
    if ok:
        return EXIT_OK
    if rep.get("export_refused"):
        _say(f"tuner: refused: the export of the {rep['status']} design failed: {rep['export_refused']}; "
             "nothing written")
    else:
        _say(f"tuner: no gains: {rep['status']}: {rep['reason']}")
    return EXIT_REFUSED


def _simulate(args, argv) -> int:
    _print(args, reports.simulate_report(args, progress=terminal_progress("simulating")), text.print_simulate)
    return EXIT_OK


def _survive(args, argv) -> int:
    with _on_cluster(args):
        rep = reports.survive_report(args, progress=terminal_progress("survive: bisection round"))
    if sys.stderr.isatty():
        print(file=sys.stderr)              # end the open-ended progress line
    _print(args, rep, text.print_survive)
    return EXIT_OK


def _validate(args, argv) -> int:
    _validate_estimate(args)
    with _on_cluster(args):
        rep = reports.validate_report(args, progress=terminal_progress("Monte Carlo"))
    _print(args, rep, text.print_validate)
    return EXIT_OK


def _export_text(rep) -> None:
    if not rep["ok"]:
        print(f"refused: {rep['reason']}")
        return
    forced = ("; FORCED: validation failed (" + ", ".join(c["name"] for c in rep["checks"] if not c["passed"])
              + "), recorded in the file") if rep["forced"] else ""
    print(f"wrote {rep['out']} (model {rep['model']}, checksum {rep['checksum'][:16]}…)" + forced)


def _generated_text(written) -> str:
    return "wrote " + ", ".join(written)


def _export_generated(rep) -> None:
    _export_text(rep)
    if rep.get("ok") and rep.get("generated"):
        print(_generated_text(rep["generated"]))


def _codegen(args, argv) -> int:
    rep = reports.codegen_report(args.controller, out=args.out, ros2_params=args.ros2_params, ros2_node=args.ros2_node,
                                 force=args.force)
    _print(args, rep, lambda r: print(f"{_generated_text(r['written'])} (the {r['structure']} law of "
                                      f"{r['n_balls']} balls, format {r['format_version']}, file checksum "
                                      f"{r['controller_sha256'][:16]}…, parameter block FNV-1a {r['params_fnv1a64']})"
                                      + (f"; note: {r['note'][1:-1]}" if r["forced"] else "")))
    return EXIT_OK


def _export(args, argv) -> int:
    rep, ok = reports.export_report(args, progress=terminal_progress("export: validation"))
    _print(args, rep, _export_generated)
    if not ok:
        _say(f"tuner: refused: {rep['reason']}")
    return EXIT_OK if ok else EXIT_REFUSED


def _study(args, argv) -> int:
    from .study.summary import study_report
    try:
        rep = study_report(args, progress=study_progress(), waiting=_waiting(args))
    except KeyboardInterrupt:
        from . import interrupt
        if sys.stderr.isatty():
            print(file=sys.stderr)
        kept = "" if not args.out else f"; the points finished so far are in {args.out} (--resume continues)" \
            if (Path(args.out) / "study.json").exists() else ": no point had finished, nothing written"
        _say(f"tuner: interrupted ({interrupt.how()}){kept}")
        return interrupt.exit_status()
    _print(args, rep, text.print_study)
    return EXIT_OK


def _verify(args, argv) -> int:
    rep = reports.verify_report(args)
    _print(args, rep, text.print_verify)
    if not rep["ok"]:
        _say(f"tuner: refused: {rep['file']} ({rep['checked']}): " + "; ".join(rep["reasons"]))
    return EXIT_OK if rep["ok"] else EXIT_REFUSED


def _startup(args, argv) -> int:
    from .report import startup as startup_cmd
    _print(args, startup_cmd.run(args, argv, progress=terminal_progress("linear programmes")), startup_cmd.print_report)
    return EXIT_OK


def _calibrate(args, argv) -> int:
    from .report import calibrate as calibrate_cmd
    _print(args, calibrate_cmd.run(args, argv, progress=terminal_progress("speed-limited precision")),
           calibrate_cmd.print_report)
    return EXIT_OK


def _calibrate_plan(args, argv) -> int:
    from .report import calibrate as calibrate_cmd
    _print(args, calibrate_cmd.run_plan(args, progress=terminal_progress("rigs")), calibrate_cmd.print_plan)
    return EXIT_OK


def _region(args, argv) -> int:
    from .report.region import region_report
    _print(args, region_report(args), lambda rep: print(rep["summary"]))
    return EXIT_OK


#: every subcommand's handler: (parsed arguments, the argument list) -> exit status
COMMANDS = {"model": _model, "check": _check, "tune": _tune, "simulate": _simulate, "survive": _survive,
            "validate": _validate, "export": _export, "codegen": _codegen, "study": _study, "verify": _verify,
            "startup": _startup, "calibrate": _calibrate, "calibrate-plan": _calibrate_plan, "region": _region}


def _environment_error() -> str | None:
    threads = os.environ.get("NUMBA_NUM_THREADS")
    cpus = os.cpu_count() or 1
    if threads is not None and not (threads.strip().isdigit() and 1 <= int(threads) <= 4 * cpus):
        # (99999 made numba's thread pool crash the process: a segmentation fault, no message)
        return (f"environment: NUMBA_NUM_THREADS must be a whole number from 1 to {4 * cpus} (the simulation's "
                f"threads; this machine has {cpus} CPUs, more threads only time-share them); got {threads!r}")
    layer = os.environ.get("NUMBA_THREADING_LAYER")
    if layer is not None and layer not in NUMBA_THREADING_LAYERS:
        return (f"environment: NUMBA_THREADING_LAYER must be one of {', '.join(NUMBA_THREADING_LAYERS)} (numba's "
                f"threading layer; unset it for numba's default); got {layer!r}")
    return None


#: the values numba accepts for NUMBA_THREADING_LAYER (numba's documentation, "The threading layers")
NUMBA_THREADING_LAYERS = ("default", "safe", "forksafe", "threadsafe", "tbb", "omp", "workqueue")


def _interrupted() -> int:
    from . import interrupt
    if sys.stderr.isatty():
        print(file=sys.stderr)          # end a progress line
    print(f"tuner: interrupted ({interrupt.how()}): nothing written", file=sys.stderr)
    return interrupt.exit_status()


def main(argv: Sequence[str] | None = None) -> int:
    # the CLI only writes files: the non-interactive backend, chosen without importing matplotlib
    # (importing tuner.report.plots leaves a notebook's backend alone)
    if "matplotlib" in sys.modules:
        sys.modules["matplotlib"].use("Agg")
    else:
        os.environ["MPLBACKEND"] = "Agg"
    parser = build_parser()
    argv = _glue_negative_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line usage error (exit 2)
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    bad = _environment_error()
    if bad:
        _say(f"tuner: error: {bad}")
        return EXIT_INPUT
    from . import interrupt
    old_err = np.seterr(all="ignore")   # expected overflow/NaN become verdicts ("diverged", null), not warnings
    old_sigint = interrupt.install()
    try:
        check_options(args, argv)           # an option ignored without another, an output nowhere to go
        return COMMANDS[args.command](args, argv)
    except BrokenPipeError:                 # the reader went away (e.g. `| head`): stop quietly, as a pipe does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except KeyboardInterrupt:
        return _interrupted()
    except TunerInputError as exc:
        _say(f"tuner: error: {exc}")
        return EXIT_INPUT
    except TunerError as exc:
        _say(f"tuner: refused: {exc}")
        return EXIT_REFUSED
    except OSError as exc:                  # a file the command could not read or write: the user's to fix
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        _say(f"tuner: error: {args.command}: cannot use{where}: {exc.strerror or exc}")
        return EXIT_INPUT
    except Exception as exc:                # noqa: BLE001 - a bug: one line, exit 1, the traceback on request
        if interrupt.requested():           # a library turned the interrupt into its own error (a C extension's
            return _interrupted()           # import: "ImportError: initialization failed")
        if os.environ.get("TUNER_TRACEBACK"):
            raise
        said = " ".join(str(exc).split())[:300]
        _say(f"tuner: internal error in `tuner {args.command}` ({type(exc).__name__}: {said}); this is a bug in "
             "tuner, please report it (TUNER_TRACEBACK=1 shows the traceback)")
        return EXIT_BUG
    finally:
        np.seterr(**old_err)
        interrupt.restore(old_sigint)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
