"""Design studies (tuner.study, `tuner study`): the study file's validation, the point keys, the table,
serial against Dask (a scheduler and two workers started as separate processes), resume, the output
directory's rules, an unreachable scheduler, the plots and the summary."""
from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tuner
from tuner.cli import main
from tuner.errors import ParameterError, StudyError, TunerInputError
from tuner.study import load_study, point_key, run_study, study_from_mapping

ROOT = Path(__file__).resolve().parents[1]
DECAY = ROOT / "problems" / "sun2018-decay.yaml"
BIN = Path(sys.executable).parent
CHEAP = {"objective": "decay", "model": "ideal", "starts": 2, "simulate": False, "min_damping": 0.5}
# the decay design of the sampled loop (ζ ≥ 0.3, S ≤ 50: results/studies/paper-rig's spec): it levitates
BOX_TUNING = {"objective": "decay", "model": "discrete", "starts": 2, "simulate": False, "min_damping": 0.3,
              "max_static_sensitivity": 50}


def _write(path: Path, data: dict) -> Path:
    import yaml
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _tiny(tmp_path: Path, name: str = "tiny", **extra) -> Path:
    """Six cheap points (ideal-model decay tuning): θ0 × resolution, one resolution refused by the schema."""
    shutil.copy(DECAY, tmp_path / "base.yaml")
    data = {"name": name, "base": "base.yaml", "seed": 1,
            "sweep": [{"key": "magnet.theta0_deg", "values": [36.0, 40.0, 44.0]},
                      {"key": "sensor.resolution_m", "values": [2.0e-6, -1.0e-6]}],
            "tuning": CHEAP, "metrics": ["decay", "damping", "static_sensitivity"], **extra}
    return _write(tmp_path / f"{name}.yaml", data)


def _cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def _values(df):
    """The table without its timing column (the only column that differs between two runs)."""
    return df.drop(columns=["compute_time_s"]).reset_index(drop=True)


# ---------------------------------------------------------------- the study file
@pytest.mark.parametrize("change, key, rule", [
    ({"sweep": [{"key": "magnet.theta_deg", "values": [40]}]}, "sweep[0].key", "must be a key of magnet"),
    ({"sweep": [{"key": "balls[2].mass_kg", "values": [0.1]}]}, "sweep[0].key", "must name a ball"),
    ({"sweep": [{"key": "yoke.gap_m", "values": [1e-3]}]}, "sweep[0].key", "must name a section"),
    ({"sweep": [{"key": "magnetic_circuit.yoke_gap_m", "values": [1e-3]}]}, "sweep[0].key",
     "needs a magnetic_circuit section"),
    ({"sweep": [{"key": "magnet.theta0_deg", "linspace": [30, 40]}]}, "sweep[0].linspace", "at least 3"),
    ({"sweep": [{"key": "magnet.theta0_deg", "linspace": [30, 40, 0]}]}, "sweep[0].linspace[2]", "count"),
    ({"sweep": [{"key": "magnet.theta0_deg", "values": [40], "linspace": [30, 40, 3]}]}, "sweep[0]",
     "exactly one of"),
    ({"sweep": [{"key": "servo.derivative_on", "linspace": [0, 1, 3]}]}, "sweep[0].linspace", "numeric key"),
    ({"combine": "zip", "sweep": [{"key": "magnet.theta0_deg", "values": [38, 40]},
                                  {"key": "sensor.resolution_m", "values": [1e-6]}]}, "sweep", "same number"),
    ({"tuning": {"objective": "fastest"}}, "tuning.objective", "must be one of"),
    ({"tuning": {"min_damping": 1.5}}, "tuning.min_damping", "must be < 1"),
    ({"tuning": {"objective": "survive", "survive_generations": 0}}, "tuning.survive_generations", "must be >= 1"),
    ({"tuning": {"objective": "survive", "survive_generations": 2.5}}, "tuning.survive_generations",
     "must be an integer"),
    ({"tuning": {"objective": "survive", "survive_popsize": 1}}, "tuning.survive_popsize", "must be >= 2"),
    ({"tuning": {**CHEAP, "survive_generations": 3}}, "tuning.survive_generations", "goes with objective: survive"),
    ({"sweep": [{"key": "tuning.min_damping", "values": [0.1, 0.9]}]}, "sweep[0].key",       # CHEAP sets it
     "which the study's tuning section sets too"),
    ({"metrics": ["decay", "beauty"]}, "metrics[1]", "must be one of"),
    ({"target": {"column": "survive_sensor_m", "at_least": 6e-5}}, "target.column", "numeric result column"),
    ({"colour": "red"}, "colour", "is not a known key"),
    ({"base": "missing.yaml"}, "base", "must be a valid parameter file"),
])
def test_bad_study_file_is_one_line_naming_file_key_and_rule(tmp_path, change, key, rule):
    path = _tiny(tmp_path)
    import yaml
    data = yaml.safe_load(path.read_text())
    data.update(change)
    _write(path, data)
    with pytest.raises(TunerInputError) as exc:
        load_study(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: {key} ") and rule in msg, msg
    rc, out, err = _cli("study", path, "--workers", "0")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and key in err and str(path) in err and "Traceback" not in err, err


def test_unknown_swept_key_fails_before_any_point_runs(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr("tuner.study.run.evaluate_design", lambda *a, **k: calls.append(a))
    path = _tiny(tmp_path)
    import yaml
    data = yaml.safe_load(path.read_text())
    data["sweep"].append({"key": "sensor.resolution", "values": [1e-6]})
    _write(path, data)
    with pytest.raises(StudyError, match=r"sweep\[2\]\.key must be a key of sensor"):
        run_study(path, workers=0, out=tmp_path / "out")
    assert calls == [] and not (tmp_path / "out").exists()


def test_ranges_and_seeded_random_draws(tmp_path):
    shutil.copy(DECAY, tmp_path / "base.yaml")
    data = {"name": "r", "base": "base.yaml", "seed": 7, "combine": "product", "tuning": CHEAP,
            "sweep": [{"key": "magnet.theta0_deg", "linspace": [36, 44, 5]},
                      {"key": "controller.sample_time_s", "logspace": [1e-5, 1e-3, 3]},
                      {"key": "balls[1].gap_compensation_m", "random": {"low": 1.6e-3, "high": 2.0e-3, "count": 4}}]}
    s1 = study_from_mapping(data, "s.yaml", tmp_path)
    ax = {a.key: a.values for a in s1.axes}
    np.testing.assert_allclose(ax["magnet.theta0_deg"], [36, 38, 40, 42, 44])
    np.testing.assert_allclose(ax["controller.sample_time_s"], [1e-5, 1e-4, 1e-3], rtol=1e-12)
    draws = ax["balls[1].gap_compensation_m"]
    assert len(draws) == 4 and all(1.6e-3 <= d <= 2.0e-3 for d in draws) and len(set(draws)) == 4
    assert study_from_mapping(data, "s.yaml", tmp_path).axes == s1.axes           # same seed: same draws
    assert study_from_mapping({**data, "seed": 8}, "s.yaml", tmp_path).axes[2].values != draws
    pts = s1.points()
    assert len(pts) == 5 * 3 * 4
    assert pts[-1].mapping["balls"][1]["gap_compensation_m"] == draws[-1]
    assert pts[-1].mapping["magnet"]["theta0_deg"] == 44.0
    # one at a time: the base rig, then each key alone
    oat = study_from_mapping({**data, "combine": "one_at_a_time"}, "s.yaml", tmp_path).points()
    assert len(oat) == 1 + 5 + 3 + 4 and oat[0].changed == "" and oat[1].changed == "magnet.theta0_deg"
    assert oat[6].mapping["magnet"]["theta0_deg"] == 40 and oat[6].mapping["controller"]["sample_time_s"] == 1e-5


def test_point_key_is_a_content_hash_of_the_rig_and_the_spec():
    import copy

    import yaml
    rig = yaml.safe_load(DECAY.read_text())
    spec = {"tuning": {"objective": "decay"}, "metrics": ["decay"]}
    k = point_key(rig, spec)
    shuffled = {key: rig[key] for key in reversed(list(rig))}                   # key order does not matter
    assert point_key(shuffled, spec) == k
    other = copy.deepcopy(rig)
    other["magnet"]["theta0_deg"] = math.nextafter(40.0, 41.0)                  # one ulp is another rig
    assert point_key(other, spec) != k
    assert point_key(rig, {**spec, "metrics": ["decay", "damping"]}) != k        # another spec: another point
    # the key is the SHA-256 of the canonical JSON of both (recomputed here by hand)
    import hashlib
    text = json.dumps({"rig": rig, "spec": spec}, sort_keys=True, separators=(",", ":"))
    assert k == hashlib.sha256(text.encode()).hexdigest()[:16]


# ---------------------------------------------------------------- the table
def _ideal_decay(mapping: dict, kp, kd) -> float:
    """−max Re λ of the ideal closed loop built here from the paper's model (numpy only):
    z̈_j = a_j z_j + b_j Δθ, Δθ = −Σ(kp z + kd ż), a_j = 2g/(Δd_j + d_j), b_j = 2g cot θ0 at equilibrium."""
    g = mapping["gravity_m_s2"]
    th = math.radians(mapping["magnet"]["theta0_deg"])
    A = np.zeros((4, 4))
    for j, b in enumerate(mapping["balls"]):
        s = math.sin(th) * math.sqrt(b["force_constant_N_m2"] / (b["mass_kg"] * g))     # Δd_j + d_j
        A[2 * j, 2 * j + 1] = 1.0
        A[2 * j + 1, 2 * j] = 2 * g / s
    bvec = np.array([0, 2 * g / math.tan(th), 0, 2 * g / math.tan(th)])
    k = np.array([kp[0], kd[0], kp[1], kd[1]])
    return float(-np.max(np.linalg.eigvals(A - np.outer(bvec, k)).real))


def test_serial_table_one_row_a_point_units_in_names_refused_values_recorded(tmp_path):
    study = load_study(_tiny(tmp_path))
    df = run_study(study, workers=0, out=tmp_path / "out")
    assert list(df["point"]) == list(range(6)) and df.attrs["computed"] == 6 and df.attrs["failed"] == 3
    bad = df[df["sensor.resolution_m"] < 0]
    assert set(bad["status"]) == {"invalid_parameters"}
    assert all("sensor.resolution_m must be >= 1e-12" in r for r in bad["reason"])
    good = df[df["sensor.resolution_m"] > 0]
    assert set(good["status"]) == {"optimal"}
    for _, r in good.iterrows():           # the swept θ0 reached the rig: the decay rate of its gains, by numpy
        p = study.points()[r["point"]]
        want = _ideal_decay(p.mapping, (r["kp1_rad_per_m"], r["kp2_rad_per_m"]),
                            (r["kd1_rad_s_per_m"], r["kd2_rad_s_per_m"]))
        # the decay optimum makes the poles coalesce, where an eigenvalue moves by ~eps^(1/4) (1e-4)
        assert r["decay_rate_1_s"] == pytest.approx(want, rel=2e-3)
        g, th = p.mapping["gravity_m_s2"], math.radians(p.mapping["magnet"]["theta0_deg"])
        for j, b in enumerate(p.mapping["balls"]):       # Δd_j + d_j = sin θ0 · sqrt(k_j/(m_j g)) at equilibrium
            assert r[f"effective_gap{j + 1}_m"] == pytest.approx(
                math.sin(th) * math.sqrt(b["force_constant_N_m2"] / (b["mass_kg"] * g)), rel=1e-12)
    assert good["decay_rate_1_s"].nunique() == 3
    assert good["decay_rate_1_s"].max() / good["decay_rate_1_s"].min() > 1.05     # θ0 matters more than that
    import pandas as pd
    on_disk = pd.read_parquet(tmp_path / "out" / "results.parquet")
    pd.testing.assert_frame_equal(on_disk, df, check_like=False)
    csv = pd.read_csv(tmp_path / "out" / "results.csv")
    assert list(csv.columns) == list(df.columns)
    np.testing.assert_allclose(csv["decay_rate_1_s"], df["decay_rate_1_s"], rtol=1e-12)
    man = json.loads((tmp_path / "out" / "study.json").read_text())
    assert man["name"] == "tiny" and man["points"] == 6


def test_a_failing_point_records_its_error_and_the_study_goes_on(tmp_path, monkeypatch):
    import tuner.tuning as tuning
    real = tuning.tune

    def flaky(prob, **kw):
        if abs(prob.rig.magnet.theta0_rad - math.radians(40)) < 1e-9:
            raise RuntimeError("solver exploded")
        if abs(prob.rig.magnet.theta0_rad - math.radians(44)) < 1e-9:
            raise TunerInputError("tuning", "gain box", "contains no stabilising start")
        return real(prob, **kw)
    monkeypatch.setattr(tuning, "tune", flaky)
    df = run_study(_tiny(tmp_path), workers=0)
    row = df[(df["magnet.theta0_deg"] == 40) & (df["sensor.resolution_m"] > 0)].iloc[0]
    assert row["status"] == "error" and row["reason"] == "RuntimeError: solver exploded"
    row = df[(df["magnet.theta0_deg"] == 44) & (df["sensor.resolution_m"] > 0)].iloc[0]
    assert row["status"] == "refused" and "no stabilising start" in row["reason"]       # a verdict on the rig
    assert (df["status"] == "optimal").sum() == 1 and df.attrs["failed"] == 3 + 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _separate_scheduler(tmp_path: Path, workers: int = 2):
    """`dask scheduler` and ``workers`` `dask worker` processes (one thread each) on a free port; yields the
    address once every worker is connected; ends the processes it started, by their handles."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = str(BIN / "dask")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(workers):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nthreads", "1", "--no-dashboard",
                                           "--local-directory", str(tmp_path)],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(addr, timeout=30) as c:
            c.wait_for_workers(workers, timeout=60)
        yield addr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_a_separately_started_scheduler_and_two_workers_give_the_serial_table(tmp_path):
    """`dask scheduler` and two `dask worker` processes on free ports; the study against the address equals
    the serial run (rows by point index, every value but the timing)."""
    with _separate_scheduler(tmp_path) as addr:
        path = _tiny(tmp_path)
        dask_df = run_study(path, scheduler=addr, out=tmp_path / "dask")
        serial = run_study(path, workers=0)
        assert dask_df.attrs["computed"] == 6
        import pandas as pd
        pd.testing.assert_frame_equal(_values(dask_df), _values(serial))
        # the CLI, the same address: exit 0 and the same table
        rc, out, err = _cli("study", path, "--scheduler", addr, "--json")
        assert rc == 0, err
        rows = json.loads(out)["rows"]
        assert [r["decay_rate_1_s"] for r in rows] == [None if math.isnan(x) else x for x in serial["decay_rate_1_s"]]


@pytest.mark.slow      # ~12 s
def test_the_local_cluster_gives_the_serial_table(tmp_path):
    path = _tiny(tmp_path)
    import pandas as pd
    pd.testing.assert_frame_equal(_values(run_study(path, workers=2)), _values(run_study(path, workers=0)))


def test_the_local_clusters_workers_keep_no_profile_history():
    """The worker's profiler keeps a profile tree per second for 1000 s (memory that grows over a study,
    benchmarks/bench_study.py): the study's workers run without it, and a worker busy for 2.5 s records none."""
    import time

    from distributed import Client

    from tuner.study.run import local_cluster

    def busy(seconds):
        t = time.perf_counter()
        while time.perf_counter() - t < seconds:
            pass
        return True

    with local_cluster(1) as cluster, Client(cluster) as client:
        assert client.submit(busy, 2.5, pure=False).result()
        cfg = client.run(lambda: __import__("dask").config.get("distributed.worker.profile.enabled"))
        history = client.run(lambda dask_worker: len(dask_worker.profile_history))
        sigint = client.run(lambda: int(__import__("signal").getsignal(__import__("signal").SIGINT)))
    assert list(cfg.values()) == [False]
    assert list(history.values()) == [0]
    # and a terminal's Ctrl-C is the parent's: each worker printed its own KeyboardInterrupt traceback before
    assert list(sigint.values()) == [int(signal.SIG_IGN)]


def test_an_unreachable_scheduler_is_one_line_and_exit_2_within_the_connect_timeout(tmp_path):
    path = _tiny(tmp_path)
    port = _free_port()                     # nothing listens there
    t0 = time.perf_counter()
    rc, out, err = _cli("study", path, "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "2",
                        "--out", tmp_path / "out")
    took = time.perf_counter() - t0
    assert rc == 2 and out == "" and err.count("\n") == 1 and "--scheduler" in err and "2 s" in err, err
    assert took < 2 + 8, took
    assert not (tmp_path / "out").exists()      # nothing written: a rerun on a working cluster is not refused
    with pytest.raises(StudyError, match="a Dask scheduler's address.*missing port"):
        run_study(path, scheduler="not an address", connect_timeout_s=1)      # named as the address it is


# ---------------------------------------------------------------- resume and the output directory
def test_a_killed_study_resumes_without_recomputing_what_it_has(tmp_path, monkeypatch):
    path = _tiny(tmp_path)
    out = tmp_path / "out"
    import tuner.study.run as run
    real = run.evaluate_design
    calls = []

    def counted(*a, **k):
        calls.extend(m["magnet"]["theta0_deg"] for m in a[0])
        return real(*a, **k)
    monkeypatch.setattr(run, "evaluate_design", counted)

    def kill_after(k):
        def progress(done, failed, total, rate):
            if done >= k:
                raise KeyboardInterrupt
        return progress
    with pytest.raises(KeyboardInterrupt):
        run_study(path, workers=0, out=out, progress=kill_after(4))
    import pandas as pd
    kept = pd.read_parquet(out / "results.parquet")
    assert len(kept) == 4 and len(calls) == 4              # written as the points finished
    calls.clear()
    with pytest.raises(StudyError, match="already holds results of this study"):
        run_study(path, workers=0, out=out)                 # neither --resume nor --force
    df = run_study(path, workers=0, out=out, resume=True)
    assert len(calls) == 2 and {k: df.attrs[k] for k in ("computed", "reused", "failed", "points")} == {
        "computed": 2, "reused": 4, "failed": 3, "points": 6}
    calls.clear()
    again = run_study(path, workers=0, out=out, resume=True)
    assert calls == [] and again.attrs["computed"] == 0
    fresh = run_study(path, workers=0)
    pd.testing.assert_frame_equal(_values(df), _values(fresh))
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), df)


def test_an_output_directory_with_another_studys_results_is_refused_without_force(tmp_path):
    out = tmp_path / "out"
    run_study(_tiny(tmp_path, "first"), workers=0, out=out)
    second = _tiny(tmp_path, "second")
    rc, stdout, err = _cli("study", second, "--workers", "0", "--out", out)
    assert rc == 2 and err.count("\n") == 1 and "another study ('first')" in err and "--force" in err, err
    assert json.loads((out / "study.json").read_text())["name"] == "first"          # untouched
    with pytest.raises(StudyError):
        run_study(second, workers=0, out=out, resume=True)
    rc, stdout, err = _cli("study", second, "--workers", "0", "--out", out, "--force", "--json")
    assert rc == 0, err
    assert json.loads(stdout)["computed"] == 6 and json.loads((out / "study.json").read_text())["name"] == "second"
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(StudyError, match="must be empty"):
        run_study(second, workers=0, out=tmp_path / "busy")


# ---------------------------------------------------------------- plots and the summary
def test_one_at_a_time_plots_ranking_and_summary_from_the_table(tmp_path):
    shutil.copy(DECAY, tmp_path / "base.yaml")
    path = _write(tmp_path / "oat.yaml", {
        "name": "oat", "base": "base.yaml", "combine": "one_at_a_time", "tuning": CHEAP,
        "sweep": [{"key": "magnet.theta0_deg", "values": [36.0, 44.0]},
                  {"key": "balls[0].mass_kg", "values": [0.055, 0.065]}],
        "metrics": ["decay", "damping", "static_sensitivity"],
        "target": {"column": "decay_rate_1_s", "at_least": 1.0}})
    plots = tmp_path / "plots"
    plots.mkdir()
    rc, out, err = _cli("study", path, "--workers", "0", "--out", tmp_path / "out", "--plot", plots, "--json")
    assert rc == 0, err
    rep = json.loads(out)
    names = sorted(Path(p).name for p in rep["plots"])
    assert names == ["curve_balls0_mass_kg.png", "curve_magnet_theta0_deg.png", "sensitivity.png"]
    for p in rep["plots"]:
        assert Path(p).stat().st_size > 1000
    import pandas as pd
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    from tuner.study.summary import sensitivity_ranking
    ranking = sensitivity_ranking(load_study(path), df, "decay_rate_1_s")
    base = df[df["changed"] == ""].iloc[0]
    th = df[df["changed"] == "magnet.theta0_deg"]
    # the per-unit gain of θ0, recomputed from the table: max over its values of Δα / |Δθ0/θ0|
    want = max((r["decay_rate_1_s"] - base["decay_rate_1_s"]) / abs((r["magnet.theta0_deg"] - 40.0) / 40.0)
               for _, r in th.iterrows())
    got = next(r for r in ranking if r["key"] == "magnet.theta0_deg")["gain_per_unit_change"]
    assert got == pytest.approx(want, rel=1e-12)
    text = (plots / "summary.md").read_text()
    assert f"{df['decay_rate_1_s'].max():.4g}" in text and "Sensitivity ranking" in text


def test_import_tuner_loads_no_dask_and_run_study_is_public():
    code = "import sys, tuner; print(any(m in sys.modules for m in ('dask', 'distributed', 'pandas')))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "False", r.stderr
    assert tuner.run_study is run_study and issubclass(StudyError, TunerInputError)
    assert not issubclass(StudyError, ParameterError)


@pytest.mark.slow
@pytest.mark.pinned
def test_the_committed_paper_rig_study_is_reproduced(tmp_path):
    """results/studies/paper-rig: the committed table, recomputed on a LocalCluster of 2 workers (about a minute on
    a fast machine, ten on a slow one): every value but the timing, exactly where the design is reproduced bit for
    bit (:func:`_same_up_to_the_kernel`). With the pinned releases only: its survival columns are chaotic in the
    design, which another release's NLP moves in the last digits (docs/reproducibility.md). That a separately
    started scheduler gives the serial table is tested on a small study (``test_a_separately_started_scheduler_…``):
    the committed one is recomputed once, not once per kind of cluster."""
    import pandas as pd
    study_dir = ROOT / "results" / "studies" / "paper-rig"
    committed = pd.read_parquet(study_dir / "table" / "results.parquet")
    df = run_study(study_dir / "study.yaml", out=tmp_path / "out", workers=2)
    assert df.attrs["computed"] == len(committed) > 0
    _same_up_to_the_kernel(_values(df), _values(committed))


def _same_up_to_the_kernel(df, committed) -> None:
    """A recomputed study table against the committed one, as far as another machine can reproduce it (the same
    releases: the caller is marked pinned).

    Where the point's design is the committed one bit for bit, every column must be equal. Another BLAS kernel moves
    an IPOPT optimum in its last digits (measured: 1 of 30 paper-rig points by 1.4e-11 relative on an AVX2 machine
    against the AVX-512 one that made the table); such a row must keep its design to 1e-8 relative, and its
    survival columns, chaotic in the design (docs/reproducibility.md), are not compared. At most 10 % of rows may
    move."""
    import pandas as pd
    design = [c for c in committed.columns if c.startswith(("kp", "kd", "ki")) or c == "derivative_filter_s"]
    chaotic = [c for c in committed.columns if c.startswith("survive_") or c.startswith("cert_")]
    same = ((df[design] == committed[design]) | (df[design].isna() & committed[design].isna())).all(axis=1)
    moved = committed.index[~same]
    assert len(moved) <= 0.1 * len(committed), list(moved)
    for i in moved:
        np.testing.assert_allclose(df.loc[i, design].to_numpy(float), committed.loc[i, design].to_numpy(float),
                                   rtol=1e-8, err_msg=f"point {i}")
    keep = [c for c in committed.columns if c not in chaotic]
    linear = [c for c in keep if committed[c].dtype.kind == "f"]
    pd.testing.assert_frame_equal(df.loc[same], committed.loc[same])
    pd.testing.assert_frame_equal(df.loc[~same, [c for c in keep if c not in linear]],
                                  committed.loc[~same, [c for c in keep if c not in linear]])
    # the decay rate and damping of a design within 1e-8 move as a pole of multiplicity up to 3 does: (1e-8)^(1/3)
    for i in moved:
        np.testing.assert_allclose(df.loc[i, linear].to_numpy(float), committed.loc[i, linear].to_numpy(float),
                                   rtol=1e-8 ** (1 / 3), err_msg=f"point {i}")


# ---------------------------------------------------------------- the survive objective's budget
def test_the_survive_budget_of_a_study_reaches_the_search(tmp_path, monkeypatch):
    """tuning.survive_generations and survive_popsize go, through the point's TuningProblem, to solve_survive."""
    import tuner.tuning.survive as survive
    seen = {}

    class Stop(Exception):
        pass

    def fake(problem, **kw):
        seen.update(kw)
        raise Stop
    monkeypatch.setattr(survive, "solve_survive", fake)
    shutil.copy(ROOT / "problems" / "sun2018.yaml", tmp_path / "base.yaml")
    path = _write(tmp_path / "s.yaml", {"name": "s", "base": "base.yaml",
                                        "sweep": [{"key": "magnet.theta0_deg", "values": [40.0]}],
                                        "tuning": {"survive_generations": 3, "survive_popsize": 5, "simulate": False},
                                        "metrics": ["decay"]})
    study = load_study(path)
    assert study.spec()["tuning"]["survive_generations"] == 3
    from tuner.tuning import problem_from_rig, tune
    prob = problem_from_rig(study.base_rig, **study.problem_overrides())
    with pytest.raises(Stop):
        tune(prob, simulate=False)
    assert seen["generations"] == 3 and seen["popsize"] == 5
    seen.clear()
    with pytest.raises(Stop):                       # no budget given: the search's own defaults
        tune(problem_from_rig(study.base_rig), simulate=False)
    assert seen["generations"] is None and "popsize" not in seen
    # another budget is another point (the spec is part of the point's key)
    other = study_from_mapping({**__import__("yaml").safe_load(path.read_text()),
                                "tuning": {"survive_generations": 4, "simulate": False}}, "s.yaml", tmp_path)
    assert other.points()[0].key != study.points()[0].key


@pytest.mark.slow
def test_a_survive_objective_study_with_a_generation_budget_is_the_same_serially_and_on_dask(tmp_path):
    """Two rigs tuned by the survive objective (2 CMA-ES generations of 4): serial and a LocalCluster of 2 workers
    give the same table, every value but the timing (the search ends by its budget, not by the clock)."""
    shutil.copy(ROOT / "problems" / "sun2018.yaml", tmp_path / "base.yaml")
    path = _write(tmp_path / "surv.yaml", {
        "name": "surv", "base": "base.yaml", "combine": "one_at_a_time",
        "sweep": [{"key": "magnet.theta0_deg", "values": [41.0]}],
        "tuning": {"survive_generations": 2, "survive_popsize": 4, "starts": 2, "fixed_filter": True,
                   "time_limit_s": 600, "simulate": False},
        "metrics": ["decay", "survival"],
        "survival": {"kinds": ["sensor"], "tolerance": 0.2, "duration_s": 0.5, "phases": 1}})
    import pandas as pd
    serial = run_study(path, workers=0)
    dask_df = run_study(path, workers=2)
    assert list(serial["status"]) == ["optimal", "optimal"]
    assert serial["survive_sensor_m"].notna().all() and serial["kp1_rad_per_m"].nunique() == 2
    pd.testing.assert_frame_equal(_values(dask_df), _values(serial))


@pytest.mark.parametrize("argv, key", [
    (["--workers", "-1"], "--workers"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
    (["--connect-timeout", "0", "--scheduler", "tcp://127.0.0.1:1"], "--connect-timeout"),
    (["--connect-timeout", "1e9", "--scheduler", "tcp://127.0.0.1:1"], "--connect-timeout"),   # would hang
])
def test_bad_run_options_are_one_line_and_exit_2(tmp_path, argv, key):
    rc, out, err = _cli("study", _tiny(tmp_path), *argv, "--out", tmp_path / "out")
    assert rc == 2 and out == "" and err.count("\n") == 1 and err.startswith(f"tuner: error: {key}"), err
    assert not (tmp_path / "out").exists()          # refused before the output directory is made


def test_local_workers_are_capped_at_the_points_and_the_cpus():
    import os

    from tuner.study.run import local_workers
    cpus = os.cpu_count() or 1
    assert local_workers(99, 4) == min(4, cpus)
    assert local_workers(None, 1000) == cpus
    assert local_workers(1, 1000) == 1
    assert local_workers(8, 0) == 1


def test_a_corrupt_manifest_is_named_as_such(tmp_path):
    """A study.json that is not a manifest is named as such (not as "another study (None)"): one line, exit 2."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "study.json").write_text("{not json")
    rc, stdout, err = _cli("study", _tiny(tmp_path), "--workers", "0", "--out", out)
    assert rc == 2 and err.count("\n") == 1 and "cannot be read as a study's manifest" in err and "None" not in err


@pytest.mark.slow       # four studies, each interrupted while its 2-worker LocalCluster starts or just after
@pytest.mark.parametrize("delay", [1.0, 2.0, 3.0, 4.5])
def test_ctrl_c_while_the_cluster_starts_is_one_line(tmp_path, delay):
    """SIGINT while the LocalCluster's workers start (Dask's exit hook then met a half-started cluster and printed a
    traceback after tuner's line): one line, exit 130, at any moment of the start."""
    import signal

    text = (ROOT / "results" / "studies" / "paper-rig" / "study.yaml").read_text()
    (tmp_path / "s.yaml").write_text(text.replace("base: ../../../problems/", f"base: {ROOT / 'problems'}/"))
    p = subprocess.Popen([sys.executable, "-m", "tuner", "study", "s.yaml", "--workers", "2", "--out", "o"],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130 and err.count("\n") == 1 and "interrupted (Ctrl-C)" in err, err
    assert "Traceback" not in err


def test_a_run_interrupted_before_any_point_leaves_nothing(tmp_path, monkeypatch):
    """Ctrl-C before the first point finished left a study.json and an empty table, so the rerun was refused
    ("already holds results"): now the run removes what it wrote (and the directory it made), says so in its one
    line, and the rerun starts as the first did. A run that finished a point keeps it (--resume continues)."""
    from tuner.study import run

    study = _tiny(tmp_path)
    out = tmp_path / "o"

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(run, "evaluate_design", interrupted)
    rc, _, err = _cli("study", study, "--workers", "0", "--out", out)
    assert rc == 130 and err.count("\n") == 1 and "nothing written" in err and not out.exists()
    out.mkdir()                                        # a directory the user made is kept, empty
    rc, _, err = _cli("study", study, "--workers", "0", "--out", out)
    assert rc == 130 and out.is_dir() and list(out.iterdir()) == []
    monkeypatch.undo()
    rc, _, err = _cli("study", study, "--workers", "0", "--out", out)
    assert rc == 0, err
    assert (out / "study.json").exists()


def test_the_cluster_client_pair_comes_back_in_order(monkeypatch):
    """``_client`` returns (client, cluster) for a new LocalCluster (a swap passed every default test and failed
    every cluster test of the slow suite); the cheap check, with stand-ins for Dask's two objects."""
    import distributed

    from tuner.study import run

    class FakeCluster:
        def close(self):
            pass

    class FakeClient:
        def __init__(self, cluster):
            self.cluster = cluster

        def close(self):
            pass
    monkeypatch.setattr(run, "local_cluster", lambda workers: FakeCluster())
    monkeypatch.setattr(distributed, "Client", FakeClient)
    client, cluster = run._client(None, 2, 10.0)
    assert isinstance(client, FakeClient) and isinstance(cluster, FakeCluster) and client.cluster is cluster


# ---------------------------------------------------------------- the box's scale, shared designs, the certificate
def _box_study(tmp_path: Path, **extra) -> Path:
    """θ0 × the box's scale, the decay design on the ideal model; the base file with a small disturbance spec."""
    import yaml
    base = yaml.safe_load(DECAY.read_text())
    base["tuning"]["disturbances"] = [{"kind": "sensor", "ball": "each", "magnitude_m": 2.0e-6}]
    _write(tmp_path / "base.yaml", base)
    data = {"name": "box", "base": "base.yaml", "seed": 3,
            "sweep": [{"key": "magnet.theta0_deg", "values": [40.0, 43.0]},
                      {"key": "uncertainty.scale", "values": [0.003, 0.3]}],
            "tuning": BOX_TUNING, "metrics": ["decay", "certificate"], "certificate": {"rigs": 4, "phases": 1},
            **extra}
    return _write(tmp_path / "box.yaml", data)


def test_the_box_scale_multiplies_every_tolerance_and_shares_the_design(tmp_path):
    import yaml
    st = load_study(_box_study(tmp_path))
    base_u = yaml.safe_load((tmp_path / "base.yaml").read_text())["uncertainty"]
    pts = st.points()
    assert [p.values["uncertainty.scale"] for p in pts] == [0.003, 0.3, 0.003, 0.3]
    for p in pts:
        assert p.mapping["uncertainty"] == {k: v * p.values["uncertainty.scale"] for k, v in base_u.items()}
        assert p.mapping["magnet"]["theta0_deg"] == p.values["magnet.theta0_deg"]
    assert len({p.key for p in pts}) == 4
    assert pts[0].design_key == pts[1].design_key != pts[2].design_key == pts[3].design_key
    # a design that reads the box (the robust objective's vertices) is never shared
    robust = load_study(_box_study(tmp_path, tuning={**BOX_TUNING, "objective": "robust"}))
    assert len({p.design_key for p in robust.points()}) == 4
    # one at a time: the base point shows the file's own box, scale 1
    one = load_study(_box_study(tmp_path, combine="one_at_a_time"))
    assert one.points()[0].values["uncertainty.scale"] == 1.0
    assert one.points()[0].mapping["uncertainty"] == base_u


@pytest.mark.parametrize("change, key, rule", [
    ({"sweep": [{"key": "uncertainty.scale", "values": [0.5, 0.0]}]}, "sweep[0].values[1]", "must be a number > 0"),
    ({"sweep": [{"key": "uncertainty.scale", "values": [True]}]}, "sweep[0].values[0]", "must be a number > 0"),
    ({"sweep": [{"key": "uncertainty.scale", "logspace": [0.1, 1.0, 3]}], "certificate": {"rigs": 0}},
     "certificate.rigs", ">= 1"),
    ({"certificate": {"phases": 65}}, "certificate.phases", "<= 64"),
    ({"certificate": {"bogus": 1}}, "certificate.bogus", "is not a known key of certificate"),
])
def test_bad_scale_or_certificate_is_one_line(tmp_path, change, key, rule):
    path = _box_study(tmp_path, **change)
    with pytest.raises(TunerInputError) as exc:
        load_study(path)
    assert f"{key} " in str(exc.value) and rule in str(exc.value), str(exc.value)


def test_the_scale_needs_an_uncertainty_section(tmp_path):
    import yaml
    path = _box_study(tmp_path)
    base = yaml.safe_load((tmp_path / "base.yaml").read_text())
    del base["uncertainty"]
    _write(tmp_path / "base.yaml", base)
    with pytest.raises(StudyError, match=r"sweep\[1\]\.key needs an uncertainty section"):
        load_study(path)


def test_shared_designs_are_tuned_once_and_every_row_is_the_row_of_the_point_alone(tmp_path, monkeypatch):
    import tuner.tuning as tuning
    from tuner.study import evaluate_point
    real, calls = tuning.tune, []

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)
    monkeypatch.setattr(tuning, "tune", counted)
    st = load_study(_box_study(tmp_path))
    df = run_study(st, workers=0)
    assert len(df) == 4 and len(calls) == 2 and df.attrs["designs"] == 2
    for p in st.points():
        alone = evaluate_point(p.mapping, st.spec(), st.base_rig.n_balls)
        row = df.iloc[p.index]
        for c, v in alone.items():
            if c != "compute_time_s":
                assert row[c] == v or (v is None and (row[c] == "" or math.isnan(row[c]))), (c, row[c], v)
    assert set(df["status"]) == {"optimal"} and (df["cert_rigs"] == 4).all()
    assert ((df["cert_passed"] <= df["cert_rest_passed"]) & (df["cert_lower"] <= df["cert_fraction"])
            & (df["cert_fraction"] <= df["cert_upper"])).all()
    assert (df["cert_epsilon"].notna() == (df["cert_passed"] == 4)).all()
    assert df["cert_rest_passed"].max() > 0 and df["cert_passed"].max() > df["cert_passed"].min()    # not trivial


def test_the_certificate_column_is_what_validate_spec_says(tmp_path):
    """The study's count against `tuner validate --spec` of the point's design on the point's box (its own code
    path: the CLI's design, config and plant set)."""
    st = load_study(_box_study(tmp_path))
    df = run_study(st, workers=0)
    for p in st.points():
        row = df.iloc[p.index]
        _write(tmp_path / f"p{p.index}.yaml", p.mapping)
        gains = ",".join(repr(float(row[c])) for c in ("kp1_rad_per_m", "kd1_rad_s_per_m", "kp2_rad_per_m",
                                                        "kd2_rad_s_per_m"))
        rc, out, err = _cli("validate", tmp_path / f"p{p.index}.yaml", "--gains", gains, "--spec", "--trials", "4",
                            "--seed", "3", "--phases", "1", "--json")
        assert rc in (0, 3), err
        rep = json.loads(out)
        assert rep["certificate"]["passed"] == row["cert_passed"], (p.index, rep["certificate"], row.to_dict())


def test_tolerance_held_reads_the_largest_scale_every_rig_passed(tmp_path):
    import pandas as pd

    from tuner.study.summary import make_plots, render_summary, tolerance_held
    st = load_study(_box_study(tmp_path, sweep=[{"key": "magnet.theta0_deg", "values": [40.0, 43.0]},
                                                 {"key": "uncertainty.scale", "values": [0.01, 0.1, 1.0]}]))
    passed = {(40.0, 0.01): 4, (40.0, 0.1): 4, (40.0, 1.0): 1, (43.0, 0.01): 3, (43.0, 0.1): 4, (43.0, 1.0): 0}
    rows = []
    for p in st.points():
        t, s = p.values["magnet.theta0_deg"], p.values["uncertainty.scale"]
        k = passed[(t, s)]
        rows.append({"point": p.index, "status": "optimal", "magnet.theta0_deg": t, "uncertainty.scale": s,
                     "cert_rigs": 4.0, "cert_passed": float(k), "cert_rest_passed": 4.0, "cert_fraction": k / 4,
                     "cert_lower": 0.0, "cert_upper": 1.0, "cert_epsilon": 0.53 if k == 4 else float("nan"),
                     "decay_rate_1_s": 1.0})
    df = pd.DataFrame(rows)
    groups = tolerance_held(st, df)
    assert [g["values"] for g in groups] == [{"magnet.theta0_deg": 40.0}, {"magnet.theta0_deg": 43.0}]
    assert groups[0]["held"] == 0.1                  # 4/4 at 0.01 and 0.1, 1/4 at 1
    assert groups[1]["held"] is None                 # the smallest scale already fails (4/4 at 0.1 does not count)
    assert [p["passed"] for p in groups[1]["points"]] == [3, 4, 0]
    text = render_summary(st, df)
    assert "## Tolerance held" in text and "| magnet.theta0_deg 40 | ×0.1 | 4 (4) | 4 (4) | 1 (4) |" in text, text
    assert "| magnet.theta0_deg 43 | none |" in text
    assert any(f.endswith("certificate.png") for f in make_plots(st, df, tmp_path))


def test_a_study_that_may_tune_pid_records_the_integral_gains(tmp_path):
    st = load_study(_box_study(tmp_path, sweep=[{"key": "controller.structure", "values": ["pd", "pid"]}]))
    assert st.spec()["integral_columns"] is True
    assert "integral_columns" not in load_study(_box_study(tmp_path)).spec()      # other studies' keys unchanged
    cols = [c for c, _ in __import__("tuner.study.spec", fromlist=["x"]).result_columns(st.spec(), 2)]
    assert cols.index("ki1_rad_per_m_s") == cols.index("kd2_rad_s_per_m") + 1 and "ki2_rad_per_m_s" in cols


@pytest.mark.slow
def test_the_committed_rig_as_built_study_holds(tmp_path):
    """results/studies/rig-as-built: each committed design's certificate, recomputed from the table's design (gains,
    τ, integral gains) on the point's own box, at the scale it holds up to and the first scale it fails. Counts of
    passing rigs are pass/fail outcomes of chaotic runs, so a rig near its boundary may flip on another machine:
    within 3 rigs (5 % of 60). The designs themselves are not re-tuned (the survive search is chaotic across machines,
    docs/reproducibility.md)."""
    import pandas as pd

    from tuner.model.closed_loop import Gains
    from tuner.study.run import point_certificate
    from tuner.study.spec import point_rig
    from tuner.study.summary import tolerance_held
    study_dir = ROOT / "results" / "studies" / "rig-as-built"
    st = load_study(study_dir / "study.yaml")
    committed = pd.read_parquet(study_dir / "table" / "results.parquet")
    assert len(committed) == len(st.points()) >= 200 and set(committed["point_key"]) == {p.key for p in st.points()}
    points = {p.index: p for p in st.points()}
    checked = 0
    for g in tolerance_held(st, committed)[::3]:           # every third design: pd and pid, slow and fast servos
        pts = g["points"]
        i = next((j for j, p in enumerate(pts) if p["passed"] != p["rigs"]), len(pts))
        for p in pts[max(i - 1, 0):i + 1]:
            row = committed[(committed["uncertainty.scale"] == p["scale"])
                            & (committed["controller.structure"] == g["values"]["controller.structure"])
                            & (committed["servo.max_speed_rpm"] == g["values"]["servo.max_speed_rpm"])].iloc[0]
            if row["status"] != "optimal":
                continue
            rig = point_rig(points[int(row["point"])])
            ki = [row["ki1_rad_per_m_s"], row["ki2_rad_per_m_s"]]
            rig = rig.with_derivative_filter(row["derivative_filter_s"]).with_integral_gains(
                None if any(math.isnan(k) for k in ki) else ki)
            gains = Gains(kp=(row["kp1_rad_per_m"], row["kp2_rad_per_m"]), kd=(row["kd1_rad_s_per_m"],
                                                                            row["kd2_rad_s_per_m"]))
            again = point_certificate(rig, gains, st.certificate)
            assert abs(again["cert_passed"] - row["cert_passed"]) <= 3, (g["label"], p["scale"], again, row.to_dict())
            assert abs(again["cert_rest_passed"] - row["cert_rest_passed"]) <= 3
            checked += 1
    assert checked >= 4


def test_shared_designs_on_dask_give_the_serial_table(tmp_path):
    """A design task, then one metrics task a point that takes its result: the separately started scheduler's table
    equals the serial one, and each design is tuned once there too (the scheduler ran 2 design tasks)."""
    import pandas as pd
    path = _box_study(tmp_path)
    serial = run_study(path, workers=0)
    with _separate_scheduler(tmp_path) as addr:
        df = run_study(path, scheduler=addr)
        from distributed import Client
        with Client(addr, timeout=10) as c:
            keys = c.run_on_scheduler(lambda dask_scheduler: [str(k) for k in dask_scheduler.task_prefixes])
    assert df.attrs["designs"] == 2 and df.attrs["computed"] == 4
    pd.testing.assert_frame_equal(_values(df), _values(serial))
    assert any(k.startswith("tuner-design") for k in keys) and any(k.startswith("tuner-point") for k in keys), keys
