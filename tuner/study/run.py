"""Running a study: every point a task on Dask distributed (or serially), the results a tidy table.

:func:`run_study` evaluates each point (:func:`evaluate_point`: rig → tune → metrics) on a
``distributed.LocalCluster`` of worker processes (one thread each), on any running scheduler
(``scheduler=ADDRESS``, the same code path through a ``distributed.Client``), or in this process
(``workers=0``). Each point runs its simulations on one thread (numba), so the points, not the
trials, are what is spread over the cores.

The table has one row per point (sorted by point index) and the unit in every column name. With an
output directory it is written as ``results.parquet`` and ``results.csv`` after every finished point,
each atomically (:mod:`tuner.fileio`), beside ``study.json`` (the study's name and spec). Points are
keyed by :func:`tuner.study.spec.point_key`; ``resume=True`` keeps every row already there whose key
the study still has and computes only the others. A point that fails (a swept value the parameter
schema refuses, an exception, a lost worker) is a row with its status and error; the study goes on. A rig the
tuner refuses (a TunerInputError after the rig was built, e.g. an objective the rig's model does not admit) has
status ``refused``: a result about that rig, not a failure of the point.
"""
from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import interrupt
from ..errors import StudyError, TunerInputError
from ..fileio import atomic_write_bytes, atomic_write_text
from .spec import UNIT_SUFFIX as _UNIT
from .spec import Study, load_study, result_columns

__all__ = ["run_study", "evaluate_point", "evaluate_design", "design_task", "metrics_task", "point_certificate",
           "local_cluster", "RESULT_FILES", "CONNECT_TIMEOUT_S", "FAILED", "WORKER_CONFIG"]

CONNECT_TIMEOUT_S = 10.0              # default: a scheduler that does not answer within it is an input error
#: the longest --connect-timeout [s] (a larger one only hides a scheduler that is not there)
MAX_CONNECT_TIMEOUT_S = 3600.0
#: a scheduler that has not answered within this many seconds is reported as awaited (``waiting=``)
CONNECT_NOTICE_S = 5.0
#: Dask settings of the LocalCluster's workers. The worker's statistical profiler (on by default, a sample
#: every 10 ms) keeps one profile tree per second of the last 1000 s: with it a worker grew by about 0.3 MB a
#: point over its first 50 points of the paper rig's study, without it not (benchmarks/README.md, "Worker
#: memory"). The study reads no profiles, so its workers run without the profiler.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 # a worker ignores a terminal's Ctrl-C: the parent takes it and closes the cluster (workersignals.py)
                 "distributed.worker.preload": ["tuner.study.workersignals"]}
RESULT_FILES = ("results.parquet", "results.csv", "study.json")
_WALL = re.compile(r" in [0-9.eE+-]+ s of the ([0-9.eE+-]+ s limit)")
FAILED = ("invalid_parameters", "error")      # statuses counted as failed points (no tuning ran to an end)


def _blank(spec: dict, n_balls: int, status: str, reason: str) -> dict:
    row: dict[str, Any] = {c: (None if k == "float" else "") for c, k in result_columns(spec, n_balls)}
    row.update(status=status, reason=reason)
    return row


@contextlib.contextmanager
def _one_thread(threads: int | None):
    """The simulation kernel on ``threads`` threads inside the block (None: as configured)."""
    if threads is None:
        yield
        return
    import numba
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, old)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def evaluate_point(mapping: dict, spec: dict, n_balls: int, threads: int | None = 1,
                   label: str = "study point") -> dict:
    """One point: the rig of ``mapping`` → tune under ``spec`` → the metrics; never raises for the point's own
    failure (a refused parameter value, a refused spec, an exception): its status and reason say it."""
    return evaluate_design([mapping], spec, n_balls, threads, [label])[0]


def evaluate_design(mappings: list[dict], spec: dict, n_balls: int, threads: int | None = 1,
                    labels: list[str] | None = None) -> list[dict]:
    """Points that share one design (:attr:`tuner.study.spec.Point.design_key`: their rigs differ only where the
    tuning does not look, e.g. the uncertainty box of a nominal objective): tuned once, on the first mapping, then
    each point's metrics on its own rig. Each row is the row :func:`evaluate_point` gives that point alone; its
    ``compute_time_s`` is its metrics' time plus an equal share of the tuning's. (On Dask the study runs the same
    two steps as separate tasks: :func:`design_task`, then one :func:`metrics_task` a point.)"""
    labels = labels or [f"study point {i}" for i in range(len(mappings))]
    tuned = design_task(mappings[0], spec, n_balls, threads, labels[0])
    return [metrics_task(tuned, m, spec, n_balls, threads, label, share=len(mappings))
            for m, label in zip(mappings, labels)]


class _Tuned:
    """A design of a study: the tuning result, its problem, the row of what tuning alone decides, and the tuning's
    compute time; or (``res`` None) the finished row of a point that has no design to measure."""

    def __init__(self, res, prob, row: dict, seconds: float):
        self.res, self.prob, self.row, self.seconds = res, prob, row, seconds


def design_task(mapping: dict, spec: dict, n_balls: int, threads: int | None = 1,
                label: str = "study point") -> _Tuned:
    """The design of the rig of ``mapping`` under ``spec`` (the first step of :func:`evaluate_design`); never
    raises for the point's own failure."""
    t0 = time.perf_counter()
    with _one_thread(threads), np.errstate(all="ignore"):
        try:
            tuned = _tune(mapping, spec, n_balls, label)
        except Exception as exc:  # noqa: BLE001 - a point's failure is its result, never the study's end
            tuned = _failed(exc, spec, n_balls)
    if isinstance(tuned, dict):
        return _Tuned(None, None, tuned, time.perf_counter() - t0)
    tuned.seconds = time.perf_counter() - t0
    return tuned


def metrics_task(tuned: _Tuned, mapping: dict, spec: dict, n_balls: int, threads: int | None = 1,
                 label: str = "study point", share: int = 1) -> dict:
    """One point's row from its design (the second step of :func:`evaluate_design`): the metrics on the point's own
    rig; ``compute_time_s`` is their time plus 1/``share`` of the tuning's."""
    t0 = time.perf_counter()
    with _one_thread(threads), np.errstate(all="ignore"):
        try:
            row = dict(tuned.row) if tuned.res is None else _metrics(tuned, mapping, spec, n_balls, label)
        except Exception as exc:  # noqa: BLE001 - as above
            row = _failed(exc, spec, n_balls)
    row["compute_time_s"] = time.perf_counter() - t0 + tuned.seconds / share
    return row


def _failed(exc: Exception, spec: dict, n_balls: int) -> dict:
    if isinstance(exc, TunerInputError):       # the tuner refuses this rig (e.g. an objective its model does not admit)
        return _blank(spec, n_balls, "refused", str(exc))
    return _blank(spec, n_balls, "error", f"{exc.__class__.__name__}: {exc}"[:500])


def _tune(mapping: dict, spec: dict, n_balls: int, label: str) -> _Tuned | dict:
    """The design of ``mapping`` (a :class:`_Tuned`), or the finished row when there is nothing more to measure."""
    from ..model.plant import equilibrium_gaps
    from ..model.rig import rig_from_mapping
    from ..tuning import problem_from_rig, tune

    try:
        rig = rig_from_mapping(mapping, source=label)
    except TunerInputError as exc:             # the parameter schema refuses a swept value
        return _blank(spec, n_balls, "invalid_parameters", str(exc))
    gaps = [float(d) + b.gap_compensation_m for d, b in zip(equilibrium_gaps(rig), rig.balls)]
    prob = problem_from_rig(rig, **spec["tuning"])
    res = tune(prob, simulate=spec["simulate"])
    # the tuner's reason quotes the wall time of its starts: dropped, so that the table is reproducible
    reason = _WALL.sub(r" within the \1", res.reason or "")
    row = _blank(spec, n_balls, res.status, reason)
    row.update({f"effective_gap{j + 1}_m": g for j, g in enumerate(gaps)})
    m = spec["metrics"]
    if res.gains is None:
        bp = res.best_point or {}
        if res.status == "verification_failed" and bp.get("gains"):
            # a design that meets the linear spec but fails the nonlinear check: its linear figures and gains
            # (they say why, e.g. a static sensitivity of 1e4), no survival (it fails at rest)
            _linear(row, m, bp.get("metrics") or {}, bp["gains"], n_balls)
        return row
    _linear(row, m, res.metrics, res.gains.vector, n_balls)
    ki = res.metrics.get("integral_gains_rad_per_m_s")
    if ki is None and rig.controller is not None:                # the file's own, when the objective kept them
        ki = rig.controller.integral
    if spec.get("integral_columns") and ki is not None:         # the pid structure's integral gains, in file order
        row.update({f"ki{j + 1}_rad_per_m_s": float(k) for j, k in enumerate(ki)})
    return _Tuned(res, prob, row, 0.0)


def _metrics(tuned: _Tuned, mapping: dict, spec: dict, n_balls: int, label: str) -> dict:
    """The row of one point that shares ``tuned``'s design: its own rig (the design's τ and integral gains on it)."""
    from ..model.rig import rig_from_mapping
    res, row, m = tuned.res, dict(tuned.row), spec["metrics"]
    met = res.metrics
    rig = rig_from_mapping(mapping, source=label)
    design_rig = rig.with_derivative_filter(met.get("derivative_filter_s")).with_integral_gains(
        met.get("integral_gains_rad_per_m_s"))
    if design_rig.controller is not None:
        row["derivative_filter_s"] = design_rig.controller.derivative_filter_s
    if "disk_margin" in m:
        from ..analysis.robustness import margins
        from ..model.plant import linearise, operating_point
        dm = margins(linearise(operating_point(design_rig, tuned.prob.at)), res.gains, tuned.prob.model)
        row["disk_margin"] = dm.get("disk_margin")
    if "survival" in m:
        from ..sim.survival import survival_envelope
        s = spec["survival"]
        env = survival_envelope(design_rig, res.gains, s["kinds"], s["tolerance"], duration_s=s["duration_s"],
                                step_time_s=s["step_time_s"], predict=False, phases=s["phases"])
        for k, e in env.worst(0).items():
            row[f"survive_{k}_{_UNIT[k]}"] = e["max_magnitude"]
            row[f"survive_{k}_failure"] = e["failure_mode"] or ""
    if "monte_carlo" in m:
        from ..sim.simulate import controller_config, monte_carlo
        c = spec["monte_carlo"]
        mc = monte_carlo(design_rig, controller_config(design_rig, res.gains), c["trials"], c["seed"],
                         duration_s=c["duration_s"])
        row["mc_levitated_fraction"] = mc["levitated_fraction"]
    if "certificate" in m:
        row.update(point_certificate(design_rig, res.gains, spec["certificate"]))
    return row


def point_certificate(design_rig, gains, c: dict) -> dict:
    """The certificate metric's columns of one design (``design_rig``: the rig with the design's τ and integral
    gains; ``c``: the study's ``certificate`` options): the file's acceptance check on ``c["rigs"]`` draws of the
    rig's box (seed ``c["seed"]``)."""
    from ..model.plants import plant_set
    from ..sim.certificate import certificate
    from ..tuning.robust import judge
    ps = plant_set(design_rig, draws=c["rigs"], seed=c["seed"], nominal=False)
    per = judge(design_rig, gains, design_rig.controller.derivative_filter_s, ps, c["phases"],
                design_rig.controller.integral)
    rest = sum(not any(f.startswith("at rest") for f in p["failures"]) for p in per)
    cert = certificate(int(sum(p["passed"] for p in per)), c["rigs"])
    first = next((f"{p['plant']}: {p['failures'][0]}" for p in per if p["failures"]), "")
    return {"cert_rigs": cert["rigs"], "cert_rest_passed": rest, "cert_passed": cert["passed"],
            "cert_fraction": cert["fraction"], "cert_lower": cert["interval"][0], "cert_upper": cert["interval"][1],
            "cert_epsilon": (cert["scenario"] or {}).get("epsilon"), "cert_first_failure": first[:300]}


def _linear(row: dict, m, met: dict, vector, n_balls: int) -> None:
    """The linear figures and the gains (kp1, kd1, kp2, …) of one design into its row."""
    if "decay" in m:
        row["decay_rate_1_s"] = met.get("decay_rate_1_s")
    if "damping" in m:
        row["min_damping"] = met.get("min_damping")
    if "static_sensitivity" in m:
        row["static_sensitivity_m_per_m"] = met.get("static_sensitivity")
    for j in range(n_balls):
        row[f"kp{j + 1}_rad_per_m"] = float(vector[2 * j])
        row[f"kd{j + 1}_rad_s_per_m"] = float(vector[2 * j + 1])


# ---------------------------------------------------------------- the output directory and the table
def _manifest_name(manifest: Path) -> str | None:
    """The study name a ``study.json`` records (None: not readable as a study's manifest; ``{"name": 5}`` neither)."""
    try:
        name = json.loads(manifest.read_text(encoding="utf-8")).get("name")
    except (OSError, ValueError, AttributeError):
        return None
    return name if isinstance(name, str) else None


def _prepare_out(out, study: Study, resume: bool, force: bool) -> Path | None:
    """Check (and create) the output directory before any point runs; refuse another study's results."""
    if out is None:
        return None
    d = Path(out)
    if os.path.lexists(d) and not d.is_dir():
        raise StudyError("--out", "out", "must be a directory (or a new path in an existing one)", str(out))
    if not d.exists():
        if not d.parent.is_dir():
            raise StudyError("--out", "out", "must be in an existing directory", str(d.parent))
        d.mkdir()
        return d
    manifest = d / "study.json"
    ours = [f for f in RESULT_FILES if (d / f).exists()]
    if manifest.exists():
        name = _manifest_name(manifest)
        if name is None and not force:
            raise StudyError("--out", "out", "holds a study.json that cannot be read as a study's manifest (corrupt "
                             "or not tuner's); use --force to replace the results there", str(out))
        if name != study.name and not force:
            raise StudyError("--out", "out", f"holds the results of another study ({name!r}); use --force to "
                             "replace them", str(out))
        if name == study.name and not resume and not force:
            raise StudyError("--out", "out", "already holds results of this study (--resume continues them, "
                             "--force starts again)", str(out))
    elif any(d.iterdir()) and not force:
        raise StudyError("--out", "out", "must be empty or hold this study's results (use --force to write "
                         "beside what is there)", str(out))
    if force and not resume:
        for f in ours:
            (d / f).unlink()
    return d


def _done_rows(d: Path | None, study: Study) -> dict:
    """key → result row of a previous run of this study (resume)."""
    if d is None or not (d / "results.parquet").exists():
        return {}
    import pandas as pd
    try:
        df = pd.read_parquet(d / "results.parquet")
    except Exception as exc:  # noqa: BLE001 - a damaged table is refused, never half-used
        raise StudyError("--out", "out", f"must hold a readable results.parquet to resume ({exc.__class__.__name__})",
                         str(d)) from None
    cols = [c for c, _ in result_columns(study.spec(), study.base_rig.n_balls)]
    if "point_key" not in df.columns or any(c not in df.columns for c in cols):
        raise StudyError("--out", "out", "holds a table of another spec (its columns differ); use --force", str(d))
    out = {}
    for rec in df[["point_key", *cols]].to_dict("records"):
        key = rec.pop("point_key")
        out[key] = {c: (None if isinstance(v, float) and math.isnan(v) else v) for c, v in rec.items()}
    return out


def _frame(study: Study, done: dict):
    import pandas as pd
    spec = study.spec()
    cols = result_columns(spec, study.base_rig.n_balls)
    rows = []
    for p in study.points():
        if p.key not in done:
            continue
        rows.append({"point": p.index, "point_key": p.key, "changed": p.changed, **p.values, **done[p.key]})
    names = ["point", "point_key", "changed", *study.keys, *(c for c, _ in cols)]
    df = pd.DataFrame(rows, columns=names)
    df["point"] = df["point"].astype("int64")
    for c, kind in cols:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64") if kind == "float" else \
            df[c].fillna("").astype(str)
    for k in study.keys:
        num = pd.to_numeric(df[k], errors="coerce")
        if len(df) and num.notna().all():
            df[k] = num.astype("float64")
        else:
            df[k] = df[k].astype(str)
    for c in ("point_key", "changed"):
        df[c] = df[c].astype(str)
    return df.reset_index(drop=True)


def _write(d: Path, df) -> None:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(d / "results.parquet", buf.getvalue(), force=True, option="--out")
    atomic_write_text(d / "results.csv", df.to_csv(index=False), force=True, option="--out")


def _manifest(d: Path, study: Study) -> None:
    from ..provenance import provenance

    text = json.dumps({"format": "tuner-study-results", "name": study.name, "study_file": study.source,
                       "study_sha256": study.sha256, "base": str(study.base_path), "points": len(study.points()),
                       "swept": list(study.keys), "combine": study.combine, "spec": study.spec(),
                       "provenance": provenance()}, indent=1)
    atomic_write_text(d / "study.json", text + "\n", force=True, option="--out")


# ---------------------------------------------------------------- the run
def _answers(scheduler: str, timeout_s: float) -> None:
    """A ``tcp://`` scheduler must send its first byte within ``timeout_s``, else TimeoutError.

    A Dask scheduler writes its handshake as soon as it accepts a connection, and the client reads it with no
    timeout (``distributed.comm.core.connect``, distributed 2025.x): a peer that accepts and never speaks (a proxy,
    another service on the port, a stopped process) held ``Client(…, timeout=…)`` for ever. Other protocols (tls,
    ws, ucx) are left to Dask's own timeout."""
    import socket

    from distributed.comm import parse_address, parse_host_port

    protocol, loc = parse_address(scheduler)
    if protocol != "tcp":
        return
    host, port = parse_host_port(loc)
    with socket.create_connection((host, port), timeout=timeout_s) as sock:
        sock.settimeout(timeout_s)
        try:
            first = sock.recv(1)
        except TimeoutError:
            raise TimeoutError("it accepted the connection and sent nothing (not a Dask scheduler?)") from None
    if not first:
        raise ConnectionError("it closed the connection without a word (not a Dask scheduler?)")


def _client(scheduler: str | None, workers: int, connect_timeout_s: float,
            waiting: Callable[[str], None] | None = None):
    """(client, cluster): a Client of the scheduler at ``scheduler`` or of a new LocalCluster of processes.
    ``waiting(text)`` is called once if the scheduler has not answered within :data:`CONNECT_NOTICE_S`."""
    from distributed import Client

    if scheduler is not None:
        notice = None
        if waiting is not None and connect_timeout_s > CONNECT_NOTICE_S:
            import threading
            notice = threading.Timer(CONNECT_NOTICE_S, waiting, (f"waiting for the scheduler at {scheduler} (at most "
                                                                 f"{connect_timeout_s:g} s, --connect-timeout)",))
            notice.daemon = True
            notice.start()
        try:
            _answers(scheduler, connect_timeout_s)
            return Client(scheduler, timeout=connect_timeout_s), None
        except (ValueError, TypeError) as exc:   # the address itself: no port, an unknown or unconfigured protocol
            why = " ".join(str(exc).split())[:160]
            raise StudyError("--scheduler", "scheduler", f"must be a Dask scheduler's address, e.g. "
                             f"tcp://HOST:8786 ({why})", scheduler) from None
        except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError: all one line
            why = " ".join(str(exc).split())[:160] or exc.__class__.__name__
            raise StudyError("--scheduler", "scheduler", f"must be a reachable Dask scheduler (no connection "
                             f"within the {connect_timeout_s:g} s connect timeout: {why})", scheduler) from None
        finally:
            if notice is not None:
                notice.cancel()
    # a Ctrl-C while the cluster starts would leave a half-started one that Dask's exit hook fails to close (a
    # traceback after tuner's own line): the interrupt waits until the cluster and its client exist, and is then
    # raised, the cluster closed first
    made: list = []
    try:
        with interrupt.held():
            made.append(local_cluster(workers))
            made.append(Client(made[0]))
    except BaseException:
        for thing in reversed(made):
            thing.close()
        raise
    cluster, client = made
    return client, cluster


def check_cluster_options(scheduler: str | None, workers: int | None, connect_timeout_s: float) -> None:
    """The rules of --scheduler, --workers and --connect-timeout (``tuner study`` and the batches of ``tune``,
    ``survive`` and ``validate``): one :class:`StudyError` naming the option."""
    if scheduler is not None and workers is not None:
        raise StudyError("--workers", "workers", "goes with the local cluster only (the scheduler has its own "
                         "workers)", workers)
    if workers is not None and not (isinstance(workers, int) and 0 <= workers <= 1024):
        raise StudyError("--workers", "workers", "must be an integer from 0 (serial) to 1024", workers)
    if not (math.isfinite(connect_timeout_s) and 0 < connect_timeout_s <= MAX_CONNECT_TIMEOUT_S):
        raise StudyError("--connect-timeout", "connect_timeout", f"must be in (0, {MAX_CONNECT_TIMEOUT_S:g}] s",
                         connect_timeout_s)


def local_workers(asked: int | None, points: int) -> int:
    """The local cluster's size: what was asked (default: the CPUs), at most the points to compute and the CPUs
    (more processes than cores only time-share them, and each worker costs a process and its semaphores)."""
    cpus = os.cpu_count() or 1
    want = cpus if asked is None else asked
    return max(1, min(want, points, cpus))


def local_cluster(workers: int, **kwargs):
    """A ``distributed.LocalCluster`` of ``workers`` processes with one thread each, no dashboard, the
    scheduler's HTTP routes on a free port (not 8787, which another cluster may hold), and the workers'
    settings :data:`WORKER_CONFIG` (a Nanny hands the configuration of its creation to its worker)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(WORKER_CONFIG):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                            scheduler_kwargs={"dashboard_address": ":0"}, silence_logs=logging.ERROR, **kwargs)


def _submit(client, groups: dict[str, list], source: str, spec: dict, n_balls: int) -> dict:
    """Per design one task that tunes, then per point one task that measures, taking the design's result (so that
    one design's points spread over the workers): future → point key."""
    futures = {}
    for dk, ps in groups.items():
        tuned = client.submit(design_task, ps[0].mapping, spec, n_balls, 1, f"{source} point {ps[0].index}",
                              key=f"tuner-design-{dk}", pure=False)
        for p in ps:
            futures[client.submit(metrics_task, tuned, p.mapping, spec, n_balls, 1, f"{source} point {p.index}",
                                  len(ps), key=f"tuner-point-{p.key}", pure=False)] = p.key
    return futures


def run_study(study: Study | str | os.PathLike, scheduler: str | None = None, workers: int | None = None,
              out: str | os.PathLike | None = None, resume: bool = False, progress: Callable | None = None, *,
              force: bool = False, connect_timeout_s: float = CONNECT_TIMEOUT_S,
              waiting: Callable[[str], None] | None = None):
    """Run every point of a study and return its table (pandas DataFrame, one row per point, by index).

    Parameters
    ----------
    study : Study or path
        A study (:func:`tuner.study.load_study`) or the path of a study file.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:port``); default: a new LocalCluster.
    workers : int, optional
        Worker processes of the LocalCluster (default: the CPU count); 0 runs the points here, serially.
    out : path, optional
        Output directory (created if new; its parent must exist): results.parquet, results.csv, study.json.
    resume : bool
        Keep the rows ``out`` already holds for this study and compute only the missing points.
    progress : callable, optional
        ``progress(done, failed, total, rate_points_per_s)`` after every finished point.
    force : bool
        Replace the results of another study (or of this one, without ``resume``) in ``out``.
    connect_timeout_s : float
        A scheduler that does not answer within it raises StudyError.
    waiting : callable, optional
        ``waiting(text)``, once, when the scheduler has not answered within ``CONNECT_NOTICE_S`` (5 s).

    Returns
    -------
    pandas.DataFrame
        ``attrs``: ``computed`` (points evaluated in this call), ``reused`` (kept from ``out``), ``failed``.

    Raises
    ------
    StudyError, ParameterError
        Bad study file, unreachable scheduler, an output directory holding another study's results.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    check_cluster_options(scheduler, workers, connect_timeout_s)
    # a scheduler is reached first: one that is not there is refused before the output directory is touched
    pre = _client(scheduler, 0, connect_timeout_s, waiting) if scheduler is not None else None
    created = out is not None and not os.path.lexists(out)
    try:
        d = _prepare_out(out, study, resume, force)
    except BaseException:
        if pre is not None:
            pre[0].close()
        raise
    done = _done_rows(d, study) if resume else {}
    points = study.points()
    keys = {p.key for p in points}
    done = {k: v for k, v in done.items() if k in keys}
    reused = len(done)
    todo: dict[str, Any] = {}
    for p in points:
        if p.key not in done and p.key not in todo:
            todo[p.key] = p
    spec, n_balls = study.spec(), study.base_rig.n_balls
    state = {"computed": 0, "failed": 0, "t0": time.perf_counter()}
    try:
        if d is not None:      # (inside: a Ctrl-C while the first table is written leaves no manifest behind)
            _manifest(d, study)
            _write(d, _frame(study, done))
        _compute(study, todo, done, reused, keys, spec, n_balls, d, scheduler, workers, connect_timeout_s, pre, state,
                 progress)
    except BaseException:          # interrupted or failed before any point finished: leave nothing of this run
        if d is not None and state["computed"] == 0 and not reused:
            _remove_own(d, created)
        raise
    df = _frame(study, done)
    df.attrs.update(computed=state["computed"], reused=reused, workers=state.get("workers"),
                    designs=state["designs"],
                    workers_asked=workers,
                    failed=int(df["status"].isin(FAILED).sum()) if len(df) else 0, points=len(points))
    return df


def _remove_own(d: Path, created: bool) -> None:
    """The files a run wrote before any point finished (its manifest, its empty table), and the directory if the run
    made it: a rerun then starts as the first did."""
    for f in RESULT_FILES:
        with contextlib.suppress(FileNotFoundError):
            (d / f).unlink()
    if created:
        with contextlib.suppress(OSError):
            d.rmdir()


def _compute(study, todo, done, reused, keys, spec, n_balls, d, scheduler, workers, connect_timeout_s, pre, state,
             progress) -> None:
    """Compute the points of ``todo`` (serially, or as Dask tasks), each written into ``d`` as it finishes."""

    def finished(key: str, row: dict) -> None:
        done[key] = row
        state["computed"] += 1
        state["failed"] += row["status"] in FAILED
        if d is not None:
            _write(d, _frame(study, done))
        if progress is not None:
            rate = state["computed"] / max(time.perf_counter() - state["t0"], 1e-9)
            progress(state["computed"] + reused, state["failed"], len(keys), rate)

    if pre is not None and not todo:
        pre[0].close()
    groups: dict[str, list] = {}            # design key → the points to compute that share its design
    for key, p in todo.items():
        groups.setdefault(p.design_key or key, []).append(p)
    state["designs"] = len(groups)

    if todo and scheduler is None and workers == 0:
        for ps in groups.values():
            rows = evaluate_design([p.mapping for p in ps], spec, n_balls, 1,
                                   [f"{study.source} point {p.index}" for p in ps])
            for p, row in zip(ps, rows):
                finished(p.key, row)
    elif todo:
        from distributed import as_completed
        local = local_workers(workers, len(todo)) if scheduler is None else 0
        state["workers"] = local
        client, cluster = pre if pre is not None else _client(None, local, connect_timeout_s)
        try:
            futures = _submit(client, groups, study.source, spec, n_balls)
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - a lost worker or a task error: that point's result
                    row = _blank(spec, n_balls, "error", f"{exc.__class__.__name__}: {exc}"[:500])
                finished(futures[fut], row)
                fut.release()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
