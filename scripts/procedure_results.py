"""Make results/rig-as-built/procedure.json and procedure.md: the calibration that brings the example rig inside a
box a structure's certificate holds, and the robust design of that calibrated box.

Run (the plan in seconds; each structure's robust search a few minutes to half an hour):

    .venv/bin/python scripts/procedure_results.py [--structures pd,pid] [--time-limit S] [--robust-rigs N]
    .venv/bin/python scripts/procedure_results.py --render-only

`results/rig-as-built/robust.json` says, per controller structure, the largest scale of the example's calibrated
box (`sun2018-calibrated.yaml`, three stop gaps a ball at 0.01° and 2 µm) whose 299-rig certificate holds. This
script answers what a rig owner does with that:

1. **The plan.** For each lift-off procedure of ``PROCEDURES`` (stop gaps from 1 mm to 3.5 mm, angle and gap
   standard uncertainties) it simulates the measurement on the example's rig (the rig behind
   `problems/sun2018-liftoff.yaml`, `sample_uncertainty(problems/sun2018.yaml, 1, seed=2026)`, seeded Gaussian
   errors), calibrates as `tuner calibrate` does, and states the calibrated box's half-widths against the example
   box's: the *scale equivalent* is the largest ratio over k, the rest gap and the magnet's offset.
2. **The procedure per structure** is the least precise one of the plan whose scale equivalent is within the
   largest scale the structure's certificate holds. Its data file is written to
   `results/rig-as-built/liftoff-<label>.yaml` and calibrated by the user's command,

       tuner calibrate problems/sun2018.yaml results/rig-as-built/liftoff-<label>.yaml \\
           --out results/rig-as-built/sun2018-calibrated-<label>.yaml --force --json

3. **The design**: `tuner tune` on that calibrated file in robust mode (`--robust-rigs N`, default 200: the
   adversary's pool of the box's vertices and N draws; the held-out
   certificate on 299 fresh rigs of *its own* box, unscaled), its design and exported controller written when the
   certificate holds. `scripts/truth_rig.py` then runs it on the example's rig itself.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "rig-as-built"
PAPER = "problems/sun2018.yaml"
COARSE = "results/rig-as-built/sun2018-calibrated.yaml"
SEED = 2026            # the example's rig (problems/sun2018-liftoff.yaml's header)
NOISE_SEED = 1
TIMESTAMP = "2026-12-20T00:00:00Z"
#: (label, number of stop gaps a ball from 1 mm to 3.5 mm, angle σ [deg], gap σ [m]), least precise first
PROCEDURES = [
    ("3gaps-0.01deg-2um", 3, 0.01, 2e-6),
    ("10gaps-0.01deg-2um", 10, 0.01, 2e-6),
    ("10gaps-0.005deg-1um", 10, 0.005, 1e-6),
    ("10gaps-0.002deg-0.5um", 10, 0.002, 5e-7),
    ("10gaps-0.001deg-0.2um", 10, 0.001, 2e-7),
    ("20gaps-0.001deg-0.2um", 20, 0.001, 2e-7),
    ("10gaps-0.0005deg-0.1um", 10, 0.0005, 1e-7),
    ("20gaps-0.0005deg-0.1um", 20, 0.0005, 1e-7),
]


def gaps_of(n: int) -> list[float]:
    return [1.0e-3 + 2.5e-3 * i / (n - 1) for i in range(n)]


def data_of(proc) -> dict:
    """The lift-off data file (a mapping) of a procedure on the example's rig."""
    import tuner
    from tuner.model.calibration import liftoff_points
    from tuner.model.plants import sample_uncertainty
    rig = tuner.load_rig(ROOT / PAPER)
    _, n, sa, sg = proc
    return liftoff_points(rig, sample_uncertainty(rig, 1, SEED), gaps_of(n), sa, sg, seed=NOISE_SEED, mass_rel=0.001)


def plan() -> list[dict]:
    """Every procedure's calibrated box against the example box (module docstring, step 1)."""
    import tuner
    from tuner.model.calibration import calibrate, parse_calibration_data
    from tuner.model.plants import sample_uncertainty
    rig = tuner.load_rig(ROOT / PAPER)
    truth = sample_uncertainty(rig, 1, SEED)
    coarse = tuner.load_rig(ROOT / COARSE).uncertainty
    rows = []
    for proc in PROCEDURES:
        label, n, sa, sg = proc
        cal = calibrate(rig, parse_calibration_data(data_of(proc), rig, source=label))
        u = cal.rig(rig).uncertainty
        ratios = {"force_constant_rel": u.force_constant_rel / coarse.force_constant_rel,
                  "equilibrium_gap_rel": u.equilibrium_gap_rel / coarse.equilibrium_gap_rel,
                  "theta0_rel": u.theta0_rel / coarse.theta0_rel}
        rows.append({"label": label, "stop_gaps": n, "angle_sd_deg": sa, "gap_sd_m": sg,
                     "points": 2 * n, "box": {k: getattr(u, k) for k in ("force_constant_rel", "equilibrium_gap_rel",
                                                                        "theta0_rel", "mass_rel")},
                     "offset_deg": math.degrees(cal.offset_rad), "offset_sd_deg": math.degrees(cal.offset_sd_rad),
                     "true_offset_deg": math.degrees(float(truth.theta_offset_rad[0])),
                     "ratios": ratios, "scale_equivalent": max(ratios.values())})
    return rows


def _robust_results():
    """scripts/robust_results.py (it made robust.json; its ``run`` runs a tuner command as a user does)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("robust_results", ROOT / "scripts" / "robust_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run(argv: list[str]) -> tuple[int, dict]:
    return _robust_results().run(argv)


def largest_certified() -> dict:
    mod = _robust_results()
    J = json.loads((OUT / "robust.json").read_text())
    return {x: mod.largest_certified(J, x) for x in ("pd", "pid")}


def one_structure(structure: str, rows: list[dict], certified: float | None, time_limit: float | None,
                  draws: int = 200) -> dict:
    """Step 2 and 3 of the module docstring for one structure."""
    import yaml
    if certified is None:
        return {"structure": structure, "certified_scale": None, "procedure": None,
                "reason": "no scale of the example box is certified for this structure (robust.json)"}
    label = needed(rows, certified)
    if label is None:
        return {"structure": structure, "certified_scale": certified, "procedure": None,
                "reason": "no procedure of the plan reaches the certified scale"}
    proc = next(p for p in PROCEDURES if p[0] == label)
    data = f"results/rig-as-built/liftoff-{label}.yaml"
    head = (f"# Synthetic lift-off data (tuner-calibration/1) of the procedure {label}: made by\n"
            "# python scripts/procedure_results.py on the rig behind problems/sun2018-liftoff.yaml\n"
            f"# (sample_uncertainty(problems/sun2018.yaml, 1, seed={SEED})), {proc[1]} stop gaps a ball from 1 mm to "
            f"3.5 mm,\n# angles to {proc[2]:g} deg and gaps to {proc[3]:g} m (1 sigma), noise seed {NOISE_SEED}. NOT "
            "measured.\n")
    (ROOT / data).write_text(head + yaml.safe_dump(data_of(proc), sort_keys=False))
    cal_file = f"results/rig-as-built/sun2018-calibrated-{label}.yaml"
    cal_cmd = ["calibrate", PAPER, data, "--out", cal_file, "--force", "--json"]
    _, cal = run(cal_cmd)
    tag = f"{structure}-{label}"
    tune = ["tune", cal_file, *(["--structure", structure] if structure != "pd" else []), "--robust-rigs", str(draws),
            *(["--time-limit", f"{time_limit:g}"] if time_limit else []),
            "--out", f"results/rig-as-built/procedure-gains-{tag}.yaml",
            "--export", f"results/rig-as-built/procedure-controller-{tag}.yaml", "--timestamp", TIMESTAMP,
            "--force", "--json"]
    code, t = run(tune)
    r = t["solver_stats"]["robust"]
    return {"structure": structure, "certified_scale": certified, "procedure": label, "data": data,
            "calibrated_file": cal_file,
            "commands": {"calibrate": "tuner " + " ".join(cal_cmd), "tune": "tuner " + " ".join(tune)},
            "calibration": {"uncertainty": cal["uncertainty"], "magnet_offset": cal["magnet_offset"]},
            "robust": {"status": t["status"], "reason": t.get("reason"), "exit": code,
                       "gains": t.get("gains") or (t.get("best_point") or {}).get("gains"),
                       "derivative_filter_s": t.get("derivative_filter_s"), "integral_gains": t.get("integral_gains"),
                       "static_sensitivity": t.get("static_sensitivity"),
                       "certificate": (t.get("certificate") or {}).get("held_out"),
                       "training_plants": len(r.get("training", [])), "rounds": len(r.get("rounds", [])),
                       "pool_failed": r.get("pool_failed"), "pool": r.get("pool"),
                       "wall_time_s": r.get("wall_time_s"), "out": t.get("out"), "export": t.get("export")}}


def pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def needed(plan_rows: list[dict], scale: float) -> str | None:
    """The label of the least precise procedure whose scale equivalent is within ``scale``."""
    return next((r["label"] for r in plan_rows if r["scale_equivalent"] <= scale), None)


def render(J: dict) -> str:
    L = ["# The calibration that brings the example rig inside a certified box, and its design", "",
         "Made by " + ", ".join(f"`{c}`" for c in dict.fromkeys(s.get("script_command", J["command"])
                                                                 for s in J["structures"]) or [J["command"]])
         + ". The rig is the example's (the one behind `problems/sun2018-liftoff.yaml`); each "
         "procedure measures lift-off angles at stop gaps from 1 mm to 3.5 mm with the stated standard "
         "uncertainties (simulated, seeded), and `tuner calibrate` fits k, Δd and the magnet's offset "
         "(docs/calibration.md). The scale equivalent is the calibrated box's largest half-width ratio to the "
         "example box's (`sun2018-calibrated.yaml`, over k, rest gap and offset); `robust.md` has the largest scale "
         "each structure's certificate holds: " + ", ".join(f"`{x}` ×{s:g}" if s is not None else f"`{x}` none"
                                                            for x, s in J["certified_scales"].items()) + ".", "",
         "## The plan", "",
         "| procedure | points | angles σ | gaps σ | k | rest gap | offset (deg) | fitted offset (rig's) | scale "
         "equivalent |", "|---|---|---|---|---|---|---|---|---|"]
    for r in J["plan"]:
        b = r["box"]
        L.append(f"| {r['label']} | {r['points']} | {r['angle_sd_deg']:g}° | {r['gap_sd_m'] * 1e6:g} µm | "
                 f"±{pct(b['force_constant_rel'])} | ±{pct(b['equilibrium_gap_rel'])} | "
                 f"±{math.degrees(b['theta0_rel'] * J['theta0_rad']):.3g}° | {r['offset_deg']:.3g}° "
                 f"({r['true_offset_deg']:.3g}°) | ×{r['scale_equivalent']:.3g} |")
    L += ["", "The least precise procedure within each structure's certified scale: "
          + "; ".join(f"`{x}` (×{sc:g}): " + (needed(J["plan"], sc) or "none of the plan") if sc is not None
                      else f"`{x}`: no certified scale" for x, sc in J["certified_scales"].items()) + ".",
          "", "## The design of the calibrated box, per structure run", ""]
    for s in J["structures"]:
        if s["procedure"] is None:
            L.append(f"- `{s['structure']}`: {s['reason']}.")
            continue
        r = s["robust"]
        c = r["certificate"]
        cert = (f"{c['passed']} of {c['rigs']} fresh rigs of its own box passed (P(fail) ≤ 1 % at 95 % when all pass)"
                if c else "no certificate")
        g = ", ".join(f"{x:.6g}" for x in r["gains"]) if r["gains"] else "none"
        L.append(f"- `{s['structure']}` (certified at ×{s['certified_scale']:g}): the procedure {s['procedure']} "
                 f"(`{s['data']}`), calibrated to `{s['calibrated_file']}` (`{s['commands']['calibrate']}`); "
                 f"`{s['commands']['tune']}`: {r['status']}, gains {g}, τ {r['derivative_filter_s']:.4g} s, "
                 f"{cert}" + ("" if r["status"] == "optimal" else f"; {r['reason']}") + _worst(r) + ".")
    return "\n".join(L) + "\n"


def _worst(r: dict) -> str:
    """The winner's worst rig of the adversary's pool (the box's vertices and draws), from its exported controller
    file's provenance: a held-out certificate over random rigs does not cover every vertex."""
    import yaml
    if not r.get("export") or not (ROOT / r["export"]).exists():
        return ""
    rob = (yaml.safe_load((ROOT / r["export"]).read_text())["provenance"]["objective_and_constraints"]
           .get("robust") or {})
    w = rob.get("worst_pool_plant")
    if not w:
        return ""
    if w["passed"]:
        return "; it passes every rig of the adversary's pool"
    return (f"; its worst rig of the adversary's pool, {w['label']}, fails ({'; '.join(w['failures'][:1])}): the "
            "certificate is about random rigs of the box, not its every vertex")


def findings(J: dict) -> list[str]:
    """The README bullet of procedure.json (rendered, never typed)."""
    parts = []
    for s in J["structures"]:
        if s["procedure"] is None:
            parts.append(f"`{s['structure']}`: {s['reason']}")
            continue
        r = s["robust"]
        c = r["certificate"]
        p = next(x for x in J["plan"] if x["label"] == s["procedure"])
        parts.append(f"`{s['structure']}` with {p['stop_gaps']} gaps at {p['angle_sd_deg']:g}°, robust search "
                     f"{r['status']}" + (f", {c['passed']} of {c['rigs']} fresh rigs of its own box" if c else ""))
    want = [f"`{x}` (certified ×{sc:g}) needs {_describe(J['plan'], needed(J['plan'], sc))}"
            for x, sc in J["certified_scales"].items() if sc is not None]
    return ["- The calibration that brings the example rig inside a certified box (`results/rig-as-built/"
            "procedure.md`, lift-off data simulated on the example's rig and calibrated; " + _dominant(J["plan"])
            + "): " + "; ".join(want) + ". Tuned on such a calibrated file "
            "(`tune --robust-rigs N`, N = " + " or ".join(sorted({str((s.get("robust") or {}).get("pool", {})
                                                                    .get("draws", 200)) for s in J["structures"]
                                                                   if s["procedure"] is not None}))
            + " draws in the adversary's pool): " + "; ".join(parts) + "."]


NAMES = {"force_constant_rel": "the force constants", "equilibrium_gap_rel": "the rest gaps",
         "theta0_rel": "the magnet's offset"}


def _dominant(plan_rows: list[dict]) -> str:
    """Which tolerance sets the scale equivalent (the largest ratio) in how many procedures of the plan."""
    top = [max(r["ratios"], key=r["ratios"].get) for r in plan_rows]
    name = max(set(top), key=top.count)
    return f"{NAMES[name]} set the scale in {top.count(name)} of the {len(top)} procedures"


def _describe(plan_rows: list[dict], label: str | None) -> str:
    if label is None:
        return "a finer procedure than the plan's"
    p = next(x for x in plan_rows if x["label"] == label)
    return (f"{p['stop_gaps']} stop gaps a ball at {p['angle_sd_deg']:g}° and {p['gap_sd_m'] * 1e6:g} µm (box "
            f"×{p['scale_equivalent']:.2g} of the example's)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--structures", default="pd,pid", help="controller structures whose design is tuned on its "
                    "procedure's calibrated file (default pd,pid)")
    ap.add_argument("--time-limit", type=float, help="tune --time-limit [s] (default: the file's tuning.time_limit_s)")
    ap.add_argument("--robust-rigs", type=int, default=200, metavar="N",
                    help="draws of the robust search's adversary's pool, besides the box's vertices (default 200)")
    ap.add_argument("--render-only", action="store_true", help="re-render procedure.md from procedure.json")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    path = OUT / "procedure.json"
    if a.render_only:
        J = json.loads(path.read_text())
    else:
        import tuner
        cmd = "python scripts/procedure_results.py" + ("" if a.structures == "pd,pid" else
                                                        f" --structures {a.structures}") \
            + ("" if a.time_limit is None else f" --time-limit {a.time_limit:g}") \
            + ("" if a.robust_rigs == 200 else f" --robust-rigs {a.robust_rigs}")
        certified = largest_certified()
        rows = plan()
        run_now = a.structures.split(",")
        # the structures this run does not tune keep their entries (each records the command that made it)
        old = json.loads(path.read_text()) if path.exists() else {"structures": []}
        kept = [s | {"script_command": s.get("script_command", old["command"])} for s in old["structures"]
                if s["structure"] not in run_now and s.get("certified_scale") == certified.get(s["structure"])]
        J = {"command": cmd, "seed": SEED, "noise_seed": NOISE_SEED, "certified_scales": certified,
             "theta0_rad": tuner.load_rig(ROOT / PAPER).magnet.theta0_rad, "plan": rows, "structures": kept}
        for x in run_now:
            print(f"{x} …", file=sys.stderr, flush=True)
            J["structures"].append(one_structure(x, rows, certified.get(x), a.time_limit, a.robust_rigs)
                                   | {"script_command": cmd})
            path.write_text(json.dumps(J, indent=1) + "\n")
        path.write_text(json.dumps(J, indent=1) + "\n")
    (OUT / "procedure.md").write_text(render(J))
    print(f"wrote {OUT / 'procedure.md'}" if a.render_only else f"wrote {path} and {OUT / 'procedure.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
