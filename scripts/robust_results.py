"""Make results/rig-as-built/robust.json and robust.md: the robust design of each controller structure against the
nominal design, box by box.

Run (about 13 minutes a scale on the 2-core machine):

    .venv/bin/python scripts/robust_results.py [--structure pd|pid] [--scales 1,0.5,0.25] [--time-limit S] \
        [--robust-rigs N]
    .venv/bin/python scripts/robust_results.py --render-only
    .venv/bin/python scripts/robust_results.py --nominal-only

For each scale S of the calibrated example rig's box (results/rig-as-built/sun2018-calibrated.yaml, made by
`tuner calibrate`, see results/README.md), two commands, run as a user runs them:

    tuner tune results/rig-as-built/sun2018-calibrated.yaml --structure STRUCTURE --robust-rigs N --box-scale S \
        --json
    tuner validate results/rig-as-built/sun2018-calibrated.yaml --controller results/sun2018/gains/full-default.yaml \
        --trials 299 --seed 2000003 --spec --box-scale S --json

the robust search (docs/robust.md; its adversary's pool: the box's vertices and N draws, default 200) with its
held-out certificate on 299 fresh rigs, and the main job's nominal
design judged by the same acceptance check on the same 299 rigs (the certificate's seed). A scale whose robust
result is optimal also writes its design and its exported controller (`--out`, `--export`, fixed timestamp).
The JSON keeps each command and the fields the Markdown shows; a run replaces the rows of its structure and scales
and keeps the others (so each structure's rows come from their own recorded command); `--render-only` re-renders
the Markdown from it; `--nominal-only` re-runs only each row's validate command (the main job's design changes
whenever the main job's search does) and records that in the rows.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "rig-as-built"
CAL = "results/rig-as-built/sun2018-calibrated.yaml"
NOMINAL = "results/sun2018/gains/full-default.yaml"
TIMESTAMP = "2026-12-20T00:00:00Z"


def run(argv: list[str]) -> tuple[int, dict]:
    p = subprocess.run([sys.executable, "-m", "tuner", *argv], cwd=ROOT, capture_output=True, text=True)
    if p.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(argv)} failed ({p.returncode}): {p.stderr.strip()}")
    return p.returncode, json.loads(p.stdout)


def one_scale(s: float, structure: str = "pd", time_limit: float | None = None, draws: int = 200) -> dict:
    tag = f"x{s:g}" if structure == "pd" else f"{structure}-x{s:g}"
    # the design and the controller file are written only when the result is optimal (exit 0)
    tune = ["tune", CAL, *(["--structure", structure] if structure != "pd" else []), "--robust-rigs", str(draws),
            "--box-scale", f"{s:g}", *(["--time-limit", f"{time_limit:g}"] if time_limit else []), "--out",
            f"results/rig-as-built/robust-gains-{tag}.yaml", "--export",
            f"results/rig-as-built/robust-controller-{tag}.yaml",
            "--timestamp", TIMESTAMP, "--force", "--json"]
    code, t = run(tune)
    cert_seed = ((t.get("certificate") or {}).get("held_out") or {}).get("seed", 2_000_003)
    val = ["validate", CAL, "--controller", NOMINAL, "--trials", "299", "--seed", str(cert_seed), "--spec",
           "--box-scale", f"{s:g}", "--json"]
    _, v = run(val)
    r = t["solver_stats"]["robust"]
    held = (t.get("certificate") or {}).get("held_out")
    return {"box_scale": s, "structure": structure, "uncertainty": t["uncertainty"],
            "commands": {"tune": "tuner " + " ".join(tune),
                                                                          "validate": "tuner " + " ".join(val)},
            "robust": {"status": t["status"], "reason": t.get("reason"), "exit": code,
                       "gains": t.get("gains") or (t.get("best_point") or {}).get("gains"),
                       "derivative_filter_s": t.get("derivative_filter_s"),
                       "integral_gains": t.get("integral_gains"), "static_sensitivity": t.get("static_sensitivity"),
                       "certificate": held, "training_plants": len(r.get("training", [])),
                       "rounds": len(r.get("rounds", [])), "generations": r.get("generations"),
                       "pool_failed": r.get("pool_failed"), "pool": r.get("pool"),
                       "wall_time_s": r.get("wall_time_s"), "out": t.get("out"), "export": t.get("export")},
            "nominal_design": {"design": NOMINAL, "passed": v["levitated"], "rigs": v["trials"],
                               "interval": v["certificate"]["interval"], "failures": v["failures"]}}


def pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def _commands(J: dict) -> dict:
    """The distinct script commands that made the rows, in row order (a row records its own ``script_command``;
    rows made before that are the PD's, made by the file's ``command``)."""
    out: dict = {}
    for e in J["scales"]:
        c = e.get("script_command") or (J.get("command") if structure_of(e) == "pd" else None) \
            or J.get("commands", {}).get(structure_of(e))
        if c:
            out.setdefault(c, c)
        n = e.get("nominal_design", {}).get("script_command")
        if n:
            out.setdefault(n, n + " (the nominal design's column)")
    return out


def structure_of(e: dict) -> str:
    return e.get("structure", "pd")          # rows made before the pid structure are the PD's


def _passed(r: dict) -> str:
    c = r["certificate"]
    return f"{c['passed']} of {c['rigs']} ({pct(c['interval'][0])} – {pct(c['interval'][1])})" if c else \
        "not certified"


def render(J: dict) -> str:
    rows = sorted(J["scales"], key=lambda e: (-e["box_scale"], structure_of(e)))
    structures = sorted({structure_of(e) for e in rows}, key=lambda x: (x != "pd", x))
    scales = sorted({e["box_scale"] for e in rows}, reverse=True)
    lines = ["# Robust designs on the calibrated example rig, structure by structure", "",
             "Made by " + ", ".join(f"`{c}`" for c in _commands(J).values()) + " (about 13 minutes a scale; "
             "each row's script command and its two tuner commands are in `robust.json`). The box is "
             "`sun2018-calibrated.yaml`'s (the fit of the "
             "synthetic lift-off data at 3σ: force constants, rest gaps at θ0 and the magnet's offset, its half-width "
             "given as theta0_rel, relative to θ0; docs/calibration.md) scaled by the "
             "first column; every count is on the same 299 fresh rigs of that box (seed 2 000 003, never seen by the "
             "search), judged by the file's ±10 µm sensor and reference specification at 4 phases and rest "
             "(docs/robust.md). Structures (docs/structures.md): `pd`, the paper's law; `pid`, the PD plus one "
             "integrator on Σ ki_j (z_j − r_j).", "",
             "| box scale | k_j | rest gap | magnet offset (of θ0) | "
             + " | ".join(f"robust `{x}`: passed (95 % interval)" for x in structures)
             + " | nominal design: passed |",
             "|---|---|---|---|" + "---|" * len(structures) + "---|"]
    for sc in scales:
        at = {structure_of(e): e for e in rows if e["box_scale"] == sc}
        u = next(iter(at.values()))["uncertainty"]
        n = next(iter(at.values()))["nominal_design"]
        cells = [(_passed(at[x]["robust"]) + ("" if at[x]["robust"]["status"] == "optimal" else
                                              f", {at[x]['robust']['status']}")) if x in at else "not run"
                 for x in structures]
        lines.append(f"| ×{sc:g} | ±{pct(u['force_constant_rel'])} | ±{pct(u['equilibrium_gap_rel'])} | "
                     f"±{pct(u.get('theta0_rel', 0.0))} | " + " | ".join(cells) + f" | {n['passed']} of {n['rigs']} |")
    lines += ["", "| structure | box scale | status | training plants, rounds | the winner on the adversary's pool "
              "(vertices + draws): rigs failed | static sensitivity [m/m] | search wall time |",
              "|---|---|---|---|---|---|---|"]
    for e in rows:
        r = e["robust"]
        S = r.get("static_sensitivity")
        wall = r.get("wall_time_s")
        lines.append(f"| {structure_of(e)} | ×{e['box_scale']:g} | {r['status']} | {r['training_plants']}, "
                     f"{r['rounds']} | {_pool(r)} | {'' if S is None else f'{S:.3g}'} | "
                     f"{'' if wall is None else f'{wall / 60:.0f} min'} |")
    lines += ["", "The held-out certificate is a statement about fresh random rigs of the box (zero failures in 299 "
              "⇒ P(fail) ≤ 1 % at 95 %); it does not say that every rig of the box passes: a winner may still "
              "lose a rig of the adversary's pool, a vertex or a draw (the pool column: the verification prefers "
              "designs that pass the whole pool, and a verified winner that fails pool rigs sends the search on "
              "with them, but only while the round budget lasts; docs/robust.md)."]
    lines += ["", "Rows whose robust status is `optimal` also wrote `robust-gains-<structure>-x<scale>.yaml` and "
              "`robust-controller-<structure>-x<scale>.yaml` (no structure in the name: pd), the exported controller, "
              "validated unforced.", ""]
    for e in rows:
        r = e["robust"]
        head = f"- {structure_of(e)} ×{e['box_scale']:g}: "
        if r["certificate"] and r["certificate"].get("scenario"):
            lines.append(head + f"{r['certificate']['scenario']['statement']}.")
        elif r["reason"]:
            lines.append(head + f"{r['reason']}.")
    return "\n".join(lines) + "\n"


def _pool(r: dict) -> str:
    p, n = r.get("pool") or {}, r.get("pool_failed")
    size = (p.get("vertices") or 0) + (p.get("draws") or 0)
    return "" if n is None else f"{n} of {size}"


def largest_certified(J: dict, structure: str) -> float | None:
    ok = [e["box_scale"] for e in J["scales"] if structure_of(e) == structure and e["robust"]["status"] == "optimal"]
    return max(ok) if ok else None


def pool_draws(J: dict, structure: str) -> str:
    """The adversary's pool draws of a structure's rows: one number, or each distinct one."""
    n = sorted({(e["robust"].get("pool") or {}).get("draws", 200) for e in J["scales"] if structure_of(e) == structure})
    return " or ".join(str(x) for x in n)


def findings(J: dict) -> list[str]:
    """The README bullets of robust.json (rendered, never typed): one per structure."""
    out = []
    structures = sorted({structure_of(e) for e in J["scales"]}, key=lambda x: (x != "pd", x))
    for x in structures:
        parts = []
        for e in sorted((e for e in J["scales"] if structure_of(e) == x), key=lambda e: -e["box_scale"]):
            r, n, u = e["robust"], e["nominal_design"], e["uncertainty"]
            c = r["certificate"]
            got = f"{c['passed']} of {c['rigs']}" if c else "none certified"
            if c and not c["failed"] and r.get("pool_failed"):
                got += f" (its winner loses {_pool(r)} rigs of the adversary's pool)"
            draws = (r.get("pool") or {}).get("draws", 200)
            if pool_draws(J, x) != str(draws):
                got += f" (pool of {draws} draws)"
            parts.append(f"×{e['box_scale']:g} (k ±{pct(u['force_constant_rel'])}, rest gap "
                         f"±{pct(u['equilibrium_gap_rel'])}, magnet offset ±{pct(u.get('theta0_rel', 0.0))} of θ0): "
                         f"robust `{x}` {got}, the main job's nominal design "
                         f"{n['passed']} of {n['rigs']}")
        best = largest_certified(J, x)
        tail = (f"; the largest box certified here for the `{x}` structure is ×{best:g} (299 of 299: P(fail) ≤ 1 % "
                "at 95 %)") if best is not None else f"; no box here reaches 299 of 299 for the `{x}` structure"
        flag = "" if x == "pd" else f"--structure {x} "
        d = pool_draws(J, x)
        out.append(f"- Robust `{x}` for the rig as built (`tune {flag}--robust-rigs N`, "
                   "`results/rig-as-built/robust.md`; training set grown by an adversary over the box's vertices and "
                   f"N = {d} draws, certified on 299 fresh rigs by the ±10 µm spec at 4 phases), on the calibrated "
                   "example box scaled: " + "; ".join(parts) + tail + ".")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scales", default="1,0.5,0.25", help="box scales, comma-separated (default 1,0.5,0.25)")
    ap.add_argument("--structure", choices=("pd", "pid"), default="pd", help="the controller structure (default pd)")
    ap.add_argument("--time-limit", type=float, help="tune --time-limit [s] (default: the file's tuning.time_limit_s)")
    ap.add_argument("--robust-rigs", type=int, default=200, metavar="N",
                    help="draws of the adversary's pool, besides the box's vertices (default 200)")
    ap.add_argument("--render-only", action="store_true", help="re-render robust.md from robust.json")
    ap.add_argument("--nominal-only", action="store_true",
                    help="re-run only each row's validate command (the main job's nominal design on the row's 299 "
                         "rigs; after the main job's design changed) and re-render")
    a = ap.parse_args(argv)
    path = OUT / "robust.json"
    J = json.loads(path.read_text()) if path.exists() else {"scales": []}
    if a.nominal_only:
        done: dict = {}
        for e in J["scales"]:
            cmd = e["commands"]["validate"]
            if cmd not in done:
                print(f"{cmd} …", file=sys.stderr, flush=True)
                done[cmd] = run(cmd.split()[1:])[1]
            v = done[cmd]
            e["nominal_design"] = {"design": NOMINAL, "passed": v["levitated"], "rigs": v["trials"],
                                   "interval": v["certificate"]["interval"], "failures": v["failures"],
                                   "script_command": "python scripts/robust_results.py --nominal-only"}
        path.write_text(json.dumps(J, indent=1) + "\n")
    elif not a.render_only:
        scales = [float(x) for x in a.scales.split(",")]
        cmd = ("python scripts/robust_results.py" + ("" if a.structure == "pd" else f" --structure {a.structure}")
               + ("" if a.scales == "1,0.5,0.25" else f" --scales {a.scales}")
               + ("" if a.time_limit is None else f" --time-limit {a.time_limit:g}")
               + ("" if a.robust_rigs == 200 else f" --robust-rigs {a.robust_rigs}"))
        for s in scales:
            print(f"{a.structure} box x{s:g} …", file=sys.stderr, flush=True)
            row = one_scale(s, a.structure, a.time_limit, a.robust_rigs) | {"script_command": cmd}
            J["scales"] = [e for e in J["scales"] if (structure_of(e), e["box_scale"]) != (a.structure, s)] + [row]
            path.write_text(json.dumps(J, indent=1) + "\n")
    (OUT / "robust.md").write_text(render(J))
    print(f"wrote {OUT / 'robust.md'}" if a.render_only else f"wrote {path} and {OUT / 'robust.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
