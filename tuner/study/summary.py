"""What a study's table answers: the report of ``tuner study``, the sensitivity ranking, the plots and
the markdown summary (every number read from the table, none typed).

The sensitivity ranking (:func:`sensitivity_ranking`) reads a one-at-a-time sweep (``combine:
one_at_a_time``): per swept key, the change of a metric per unit *relative* change of the key from the
base file's value (so keys of different units compare), the best value the key's sweep reached, and
the smallest relative change that reaches the study's target.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..errors import StudyError
from .run import FAILED, run_study
from .spec import Study, load_study

__all__ = ["study_report", "sensitivity_ranking", "render_summary", "make_plots", "main_metric", "tolerance_held",
           "tolerance_sentence"]


def main_metric(study: Study) -> str | None:
    """The column the plots and the ranking are about: the target's, else the first survival kind's, else decay."""
    if study.target is not None:
        return study.target[0]
    if "certificate" in study.metrics:
        return "cert_fraction"
    if "survival" in study.metrics:
        from .spec import UNIT_SUFFIX
        k = study.survival["kinds"][0]
        return f"survive_{k}_{UNIT_SUFFIX[k]}"
    return "decay_rate_1_s" if "decay" in study.metrics else None


def _num(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def sensitivity_ranking(study: Study, df, metric: str) -> list[dict]:
    """Per swept key of a one-at-a-time table: the best gain in ``metric`` per unit relative change, the best
    value reached, and the smallest relative change that reaches the target; sorted by the gain, best first.

    A point without a design counts as ``metric`` = 0 (it survives nothing). Keys with a non-numeric value
    (a choice such as ``servo.derivative_on``) report the change of the metric, with no per-unit gain.
    """
    if study.combine != "one_at_a_time" or metric not in df.columns:
        return []
    base = df[df["changed"] == ""]
    if base.empty:
        return []
    def value(r):
        v = _num(r[metric])
        return v if v is not None and r["status"] == "optimal" else 0.0
    m0 = value(base.iloc[0])
    out = []
    for key in study.keys:
        rows = df[df["changed"] == key]
        v0 = _num(base.iloc[0][key])
        best_gain = best_value = best_at = None
        smallest = None
        for _, r in rows.iterrows():
            m = value(r)
            v = _num(r[key])
            rel = None if v is None or v0 is None or v0 == 0 else (v - v0) / abs(v0)
            gain = (m - m0) / abs(rel) if rel else None
            if gain is not None and (best_gain is None or gain > best_gain):
                best_gain = gain
            if best_value is None or m > best_value:
                best_value, best_at = m, r[key]
            if study.target is not None and m >= study.target[1]:
                size = abs(rel) if rel is not None else math.inf
                if smallest is None or size < smallest[0]:
                    smallest = (size, r[key], m)
        out.append({"key": key, "base_value": base.iloc[0][key], "gain_per_unit_change": best_gain,
                    "best_value": best_value, "best_at": best_at, "base_metric": m0,
                    "reaches_target": smallest is not None,
                    "smallest_change_to_target": None if smallest is None else
                    {"value": smallest[1], "relative_change": None if math.isinf(smallest[0]) else smallest[0],
                     "metric": smallest[2]}})
    out.sort(key=lambda r: (r["gain_per_unit_change"] is None, -(r["gain_per_unit_change"] or 0.0)))
    return out


def tolerance_held(study: Study, df) -> list[dict]:
    """Per combination of the swept keys other than ``uncertainty.scale`` (a *group*, in the table's order): the
    certificate at every scale, and the largest scale up to which every certificate passed every rig (``held``:
    None when the smallest scale already fails). Empty unless the study sweeps the scale with the certificate
    metric."""
    from .spec import SCALE_KEY
    if SCALE_KEY not in study.keys or "certificate" not in study.metrics or not len(df):
        return []
    others = [k for k in study.keys if k != SCALE_KEY]
    out = []
    for combo, sub in (df.groupby(others, sort=False) if others else [((), df)]):
        combo = combo if isinstance(combo, tuple) else (combo,)
        sub = sub.sort_values(SCALE_KEY)
        pts, held, broken = [], None, False
        for _, r in sub.iterrows():
            pts.append(_cert_point(r, SCALE_KEY))
            ok = pts[-1]["rigs"] is not None and pts[-1]["passed"] == pts[-1]["rigs"] and r["status"] == "optimal"
            if ok and not broken:
                held = float(r[SCALE_KEY])
            broken = broken or not ok
        label = ", ".join(f"{k} {_fmt(k, v)}" for k, v in zip(others, combo)) or "the base rig"
        out.append({"values": dict(zip(others, combo)), "label": label, "held": held, "points": pts})
    return out


def make_plots(study: Study, df, plot_dir: str | Path, *, force: bool = False) -> list[str]:
    """The study's figures in ``plot_dir``: per swept key its curves (1 key, or one-at-a-time), the heat map of
    the main metric (2 keys, product), the Pareto front (survival vs decay) and the sensitivity ranking."""
    import pandas as pd

    from ..report import studyplots as sp

    d = Path(plot_dir)
    if not d.is_dir():
        raise StudyError("--plot", "plot", "must be an existing directory", str(plot_dir))
    metric = main_metric(study)
    if metric is not None and (metric not in df.columns or not df[metric].notna().any()):
        # nothing to map (e.g. no point has a surviving design): map what the designs do have
        metric = next((c for c in ("static_sensitivity_m_per_m", "decay_rate_1_s")
                       if c in df.columns and df[c].notna().any()), metric)
    ys = [c for c in ("survive_sensor_m", "survive_reference_m", "survive_force_N", "survive_impulse_N_s",
                      "decay_rate_1_s", "static_sensitivity_m_per_m", "disk_margin", "mc_levitated_fraction")
          if c in df.columns]
    out = []
    w = {"force": force}
    if study.combine == "one_at_a_time":
        base = df[df["changed"] == ""]
        for key in study.keys:
            sub = df[df["changed"] == key]
            if key in df.columns and df[key].dtype.kind == "f":
                sub = pd.concat([sub, base])
                name = key.replace(".", "_").replace("[", "").replace("]", "")
                out.append(str(sp.plot_curves(sub, key, ys, d / f"curve_{name}.png", title=f"{study.name}: {key} "
                                              "alone (the others at the base file)", target=study.target, **w)))
    elif len(study.keys) == 1 and df[study.keys[0]].dtype.kind == "f":
        key = study.keys[0]
        name = key.replace(".", "_").replace("[", "").replace("]", "")
        out.append(str(sp.plot_curves(df, key, ys, d / f"curve_{name}.png", title=f"{study.name}: {key}",
                                      target=study.target, **w)))
    elif len(study.keys) >= 2 and study.combine == "product" and metric is not None:
        x, y = study.keys[0], study.keys[1]
        if df[x].dtype.kind == "f" and df[y].dtype.kind == "f":
            out.append(str(sp.plot_heatmap(df, x, y, metric, d / "heatmap.png", title=f"{study.name}: {metric}",
                                           target=study.target, **w)))
    gaps = [c for c in df.columns if c.startswith("effective_gap")]
    if len(gaps) == 2 and any(k.startswith("balls[") for k in study.keys) and study.combine != "one_at_a_time":
        d2 = df.assign(effective_gap_ratio=df[gaps[1]] / df[gaps[0]])      # what k_j/m_j set: (Δd2+d2)/(Δd1+d1)
        out.append(str(sp.plot_curves(d2[d2["effective_gap_ratio"].notna()], "effective_gap_ratio", ys,
                                      d / "curve_effective_gap_ratio.png", title=f"{study.name}: against the "
                                      "ratio of the equilibrium gaps (Δd2 + d2)/(Δd1 + d1)", target=study.target,
                                      **w)))
    for y in ("survive_sensor_m", "survive_reference_m"):
        if y in df.columns and "decay_rate_1_s" in df.columns and df[y].notna().any():
            out.append(str(sp.plot_pareto(df, "decay_rate_1_s", y, d / f"pareto_{y}.png",
                                          title=f"{study.name}: {y} against decay rate", **w)))
            break
    return out + _ranked_plots(study, df, metric, d, w)


def _ranked_plots(study: Study, df, metric: str | None, d: Path, w: dict) -> list[str]:
    """certificate.png (a tolerance sweep) and sensitivity.png (a one-at-a-time sweep), where the table has them."""
    from ..report import studyplots as sp
    out = []
    held = tolerance_held(study, df)
    if held:
        from .spec import SCALE_KEY
        out.append(str(sp.plot_certificate(held, SCALE_KEY, d / "certificate.png", title=f"{study.name}: the "
                                           "acceptance check on fresh rigs of the scaled box (95 % intervals)", **w)))
    if metric is not None:
        ranking = sensitivity_ranking(study, df, metric)
        if any(r["gain_per_unit_change"] is not None for r in ranking):
            out.append(str(sp.plot_sensitivity(ranking, metric, d / "sensitivity.png",
                                               title=f"{study.name}: what buys {metric}", **w)))
    return out


def _fmt(column: str | None, v) -> str:
    """``v`` in the unit its column name ends in (``_m`` in mm or µm, ``_s`` in ms); None: a plain number."""
    x = _num(v)
    if x is None:
        return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)
    column = column or ""
    if column.endswith("_m") and not column.endswith("_per_m"):
        return f"{x * 1e3:.4g} mm" if abs(x) >= 1e-3 else f"{x * 1e6:.4g} µm"
    if column.endswith("_s") and not column.endswith("_1_s") and not column.endswith("_N_s"):
        return f"{x * 1e3:.4g} ms"
    return f"{x:.4g}"


def _best_lines(study: Study, df, metric: str | None) -> list[str]:
    """The summary's *Best points* table: the five best rows by ``metric``."""
    if metric is None or metric not in df.columns or not df[metric].notna().any():
        return []
    ok = df[df[metric].notna()].sort_values(metric, ascending=False)
    lines = [f"## Best points by `{metric}`", "", "| point | " + " | ".join(f"`{k}`" for k in study.keys)
             + f" | `{metric}` | decay α [1/s] | S [m/m] |", "|---" * (len(study.keys) + 4) + "|"]
    for _, r in ok.head(5).iterrows():
        lines.append(f"| {r['point']} | " + " | ".join(_fmt(k, r[k]) for k in study.keys)
                     + f" | {_fmt(metric, r[metric])} | {_fmt('x', r.get('decay_rate_1_s'))} | "
                     f"{_fmt('x', r.get('static_sensitivity_m_per_m'))} |")
    return lines + [""]


def render_summary(study: Study, df, command: str = "") -> str:
    """A markdown summary of the table: statuses, the best points, the target, the Pareto front, the ranking."""
    from ..report.studyplots import pareto_mask

    metric = main_metric(study)
    lines = [f"# Study `{study.name}`", "", "Rendered from `results.parquet` by `tuner study … --plot` (numbers "
             "from the table, none typed).", ""]
    if command:
        lines += ["```bash", command, "```", ""]
    counts = df["status"].value_counts().to_dict()
    lines += [f"Base file `{Path(study.base_path).name}`; swept {', '.join(f'`{k}`' for k in study.keys)} "
              f"({study.combine}), {len(df)} points; tuning {study.problem_overrides()}, nonlinear check "
              f"{'on' if study.simulate else 'off'}; metrics {', '.join(study.metrics)}.", "",
              "Statuses: " + ", ".join(f"{k} {v}" for k, v in counts.items()) + ".", ""]
    failed = df[df["status"].isin(FAILED)]
    if len(failed):
        lines += [f"{len(failed)} point(s) failed (each with its reason in the table), e.g.: "
                  f"{failed.iloc[0]['reason'][:160]}", ""]
    by_scale = bool(tolerance_held(study, df))     # a tolerance sweep: the Tolerance held table ranks it
    if not by_scale:
        lines += _best_lines(study, df, metric)
    if len(df) <= 40:
        gaps = [c for c in df.columns if c.startswith("effective_gap")]
        cols = [c for c in (metric, "survive_reference_m", "decay_rate_1_s", "static_sensitivity_m_per_m",
                            "derivative_filter_s") if c is not None and c in df.columns]
        cols = list(dict.fromkeys(cols))
        ratio = len(gaps) == 2
        lines += ["## Every point", "", "| point | " + " | ".join(f"`{k}`" for k in study.keys) + " | status | "
                  + " | ".join(f"`{c}`" for c in gaps + cols) + (" | gap ratio (Δd2+d2)/(Δd1+d1) |" if ratio
                                                                 else " |"),
                  "|---" * (len(study.keys) + 2 + len(gaps) + len(cols) + ratio) + "|"]
        for _, r in df.iterrows():
            rr = "" if not ratio else (f" {r[gaps[1]] / r[gaps[0]]:.4f} |" if r[gaps[0]] == r[gaps[0]] else " — |")
            lines.append(f"| {r['point']} | " + " | ".join(_fmt(k, r[k]) for k in study.keys) + f" | {r['status']} | "
                         + " | ".join(_fmt(c, r[c]) for c in gaps + cols) + " |" + rr)
        lines.append("")
    if study.target is not None:
        col, lim = study.target
        hit = df[(df[col] >= lim) & (df["status"] == "optimal")] if col in df.columns else df.iloc[:0]
        best = df[col].max() if col in df.columns and df[col].notna().any() else None
        lines += [f"## Target: `{col}` ≥ {_fmt(col, lim)}", "",
                  f"{len(hit)} of {len(df)} points reach it; the largest `{col}` in the table is "
                  f"{_fmt(col, best)}.", ""]
    if not by_scale and "decay_rate_1_s" in df.columns and metric in df.columns and metric != "decay_rate_1_s":
        a, b = df["decay_rate_1_s"].to_numpy(float), df[metric].to_numpy(float)
        front = df[pareto_mask(a, b)].sort_values("decay_rate_1_s")
        if len(front):
            lines += [f"## Pareto front (`{metric}` against the decay rate)", "",
                      "| point | " + " | ".join(f"`{k}`" for k in study.keys) + f" | decay α [1/s] | `{metric}` |",
                      "|---" * (len(study.keys) + 3) + "|"]
            for _, r in front.iterrows():
                lines.append(f"| {r['point']} | " + " | ".join(_fmt(k, r[k]) for k in study.keys)
                             + f" | {_fmt('x', r['decay_rate_1_s'])} | {_fmt(metric, r[metric])} |")
            lines.append("")
    lines += _tolerance_lines(study, df)
    ranking = sensitivity_ranking(study, df, metric) if metric else []
    if ranking:
        lines += [f"## Sensitivity ranking: what one change buys in `{metric}`", "",
                  f"From the base rig ({_fmt(metric, ranking[0]['base_metric'])}), each key changed alone; gain "
                  "per unit relative change (e.g. 0.5 = +50 %), best first. A point without a design counts as 0.",
                  "", "| key | base value | gain per unit change | best value | at | smallest change to target |",
                  "|---|---|---|---|---|---|"]
        for r in ranking:
            sm = r["smallest_change_to_target"]
            smt = "—" if sm is None else f"{_fmt(r['key'], sm['value'])}" + (
                "" if sm["relative_change"] is None else f" ({sm['relative_change'] * 100:+.3g} %)".replace("+", ""))
            g = r["gain_per_unit_change"]
            lines.append(f"| `{r['key']}` | {_fmt(r['key'], r['base_value'])} | "
                         f"{'—' if g is None else _fmt(metric, g)} | {_fmt(metric, r['best_value'])} | "
                         f"{_fmt(r['key'], r['best_at'])} | {smt} |")
        lines.append("")
        if study.target is not None:
            reach = [r for r in ranking if r["reaches_target"]]
            if reach:
                r = min(reach, key=lambda r: (r["smallest_change_to_target"]["relative_change"] or math.inf))
                sm = r["smallest_change_to_target"]
                lines += [f"Smallest single change that reaches the target: `{r['key']}` = "
                          f"{_fmt(r['key'], sm['value'])} ({_fmt(study.target[0], sm['metric'])}).", ""]
            else:
                lines += ["No single change in this sweep reaches the target.", ""]
    return "\n".join(lines)


def _int(v) -> int | None:
    x = _num(v)
    return None if x is None else int(x)


def _cert_point(r, scale_key: str) -> dict:
    """One row's certificate, as :func:`tolerance_held` lists it."""
    return {"scale": float(r[scale_key]), "passed": _int(r["cert_passed"]), "rest_passed": _int(r["cert_rest_passed"]),
            "rigs": _int(r["cert_rigs"]), "fraction": _num(r["cert_fraction"]), "lower": _num(r["cert_lower"]),
            "upper": _num(r["cert_upper"]), "epsilon": _num(r["cert_epsilon"]), "status": r["status"]}


def tolerance_sentence(study: Study, df) -> str:
    """One sentence of what the table holds: per design (the swept keys other than the scale), the largest box scale
    up to which every certificate rig passed ("none": not even the smallest). Empty without such a sweep."""
    groups = tolerance_held(study, df)
    if not groups:
        return ""
    rigs = sorted({p["rigs"] for g in groups for p in g["points"] if p["rigs"] is not None})
    scales = sorted({p["scale"] for g in groups for p in g["points"]})
    parts = [f"{g['label']}: " + ("none" if g["held"] is None else f"×{g['held']:.3g}") for g in groups]
    return (f"the largest scale of the box up to which all of {'/'.join(map(str, rigs))} fresh rigs passed, of "
            f"{len(scales)} scales from ×{scales[0]:.3g} to ×{scales[-1]:.3g} — " + "; ".join(parts))


def _tolerance_lines(study: Study, df) -> list[str]:
    """The summary's *Tolerance held* section: per group the largest scale every rig passed, and each certificate."""
    groups = tolerance_held(study, df)
    if not groups:
        return []
    from .spec import SCALE_KEY
    scales = sorted({p["scale"] for g in groups for p in g["points"]})
    rigs = sorted({p["rigs"] for g in groups for p in g["points"] if p["rigs"] is not None})
    lines = [f"## Tolerance held: the acceptance check on fresh rigs of the box × `{SCALE_KEY}`", "",
             f"Each cell: rigs that pass the base file's acceptance check (its `tuning.disturbances` at "
             f"{study.certificate['phases']} phases, and rest) of {'/'.join(map(str, rigs))} drawn from the box "
             f"scaled (seed {study.certificate['seed']}: the same draws, scaled, in every column); in brackets the "
             "rigs that levitate at rest. *Held up to*: the largest scale up to which every rig of every "
             "certificate passed.", "",
             "| design | held up to | " + " | ".join(f"×{s:.3g}" for s in scales) + " |",
             "|---|---|" + "---|" * len(scales)]
    for g in groups:
        by = {p["scale"]: p for p in g["points"]}
        cells = []
        for s in scales:
            p = by.get(s)
            if p is None or p["passed"] is None:
                cells.append("—" if p is None else p["status"])
            else:
                cells.append(f"{p['passed']} ({p['rest_passed']})")
        held = "none" if g["held"] is None else f"×{g['held']:.3g}"
        lines.append(f"| {g['label']} | {held} | " + " | ".join(cells) + " |")
    return lines + [""]


def study_report(args, progress=None, waiting=None) -> dict:
    """The content of ``tuner study --json`` (``waiting``: see :func:`tuner.study.run.run_study`)."""
    study = load_study(args.study)
    if args.plot is not None and not Path(args.plot).is_dir():
        raise StudyError("--plot", "plot", "must be an existing directory", str(args.plot))
    df = run_study(study, scheduler=args.scheduler, workers=args.workers, out=args.out, resume=args.resume,
                   progress=progress, force=args.force, connect_timeout_s=args.connect_timeout, waiting=waiting)
    counts = {str(k): int(v) for k, v in df["status"].value_counts().items()}
    rep = {"study": study.name, "file": str(args.study), "base": str(study.base_path), "points": df.attrs["points"],
           "computed": df.attrs["computed"], "reused": df.attrs["reused"], "failed": df.attrs["failed"],
           "statuses": counts, "swept": list(study.keys), "combine": study.combine,
           "workers": df.attrs.get("workers"), "workers_asked": df.attrs.get("workers_asked"),
           "out": None if args.out is None else str(args.out),
           "files": [] if args.out is None else [str(Path(args.out) / f) for f in ("results.parquet", "results.csv")],
           "columns": list(df.columns),
           "rows": [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                    for r in df.to_dict("records")]}
    metric = main_metric(study)
    best = []
    if metric is not None and metric in df.columns and df[metric].notna().any():
        r = df.loc[df[metric].idxmax()]
        best.append(f"best {metric}: {_fmt(metric, r[metric])} at point {r['point']} ("
                    + ", ".join(f"{k} = {r[k]}" for k in study.keys) + ")")
    rep["best"] = best
    if args.plot is not None:
        from ..fileio import atomic_write_text
        rep["plots"] = make_plots(study, df, args.plot, force=args.force)
        cmd = f"tuner study {args.study}" + (f" --out {args.out}" if args.out else "") + f" --plot {args.plot}"
        p = atomic_write_text(Path(args.plot) / "summary.md", render_summary(study, df, cmd) + "\n",
                              force=args.force, option="--plot")
        rep["summary"] = str(p)
    return rep

