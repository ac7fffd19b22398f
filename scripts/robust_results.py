"""Make results/rig-as-built/robust.json and robust.md: the robust PD against the nominal design, box by box.

Run (about 13 minutes a scale on the 2-core machine):

    .venv/bin/python scripts/robust_results.py [--scales 1,0.5,0.25] [--render-only]

For each scale S of the calibrated example rig's box (results/rig-as-built/sun2018-calibrated.yaml, made by
`tuner calibrate`, see results/README.md), two commands, run as a user runs them:

    tuner tune results/rig-as-built/sun2018-calibrated.yaml --robust-rigs 200 --box-scale S --json
    tuner validate results/rig-as-built/sun2018-calibrated.yaml --controller results/sun2018/gains/full-default.yaml \
        --trials 299 --seed 2000003 --spec --box-scale S --json

the robust search (docs/robust.md) with its held-out certificate on 299 fresh rigs, and the main job's nominal
design judged by the same acceptance check on the same 299 rigs (the certificate's seed). A scale whose robust
result is optimal also writes its design and its exported controller (`--out`, `--export`, fixed timestamp).
The JSON keeps each command and the fields the Markdown shows; `--render-only` re-renders the Markdown from it.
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


def one_scale(s: float) -> dict:
    tag = f"x{s:g}"
    # the design and the controller file are written only when the result is optimal (exit 0)
    tune = ["tune", CAL, "--robust-rigs", "200", "--box-scale", f"{s:g}", "--out",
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
    return {"box_scale": s, "uncertainty": t["uncertainty"], "commands": {"tune": "tuner " + " ".join(tune),
                                                                          "validate": "tuner " + " ".join(val)},
            "robust": {"status": t["status"], "reason": t.get("reason"), "exit": code,
                       "gains": t.get("gains") or (t.get("best_point") or {}).get("gains"),
                       "derivative_filter_s": t.get("derivative_filter_s"),
                       "certificate": held, "training_plants": len(r.get("training", [])),
                       "rounds": len(r.get("rounds", [])), "generations": r.get("generations"),
                       "pool_failed": r.get("pool_failed"), "pool": r.get("pool"),
                       "wall_time_s": r.get("wall_time_s"), "out": t.get("out"), "export": t.get("export")},
            "nominal_design": {"design": NOMINAL, "passed": v["levitated"], "rigs": v["trials"],
                               "interval": v["certificate"]["interval"], "failures": v["failures"]}}


def pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def render(J: dict) -> str:
    lines = ["# The robust PD on the calibrated example rig", "",
             f"Made by `{J['command']}` (about 13 minutes a scale); each row's two commands are in `robust.json`. "
             "The box is `sun2018-calibrated.yaml`'s (the fit of the synthetic lift-off data at 3σ: force constants "
             "and rest gaps at θ0, docs/calibration.md) scaled by the first column; every count is on the same 299 "
             "fresh rigs of that box (seed 2 000 003, never seen by the search), judged by the file's ±10 µm sensor "
             "and reference specification at 4 phases and rest (docs/robust.md).", "",
             "| box scale | k_j | rest gap | robust PD: passed | 95 % interval | status | training plants, rounds "
             "| nominal design: passed | 95 % interval |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in J["scales"]:
        u, r, n = e["uncertainty"], e["robust"], e["nominal_design"]
        c = r["certificate"]
        rob = (f"{c['passed']} of {c['rigs']}", f"{pct(c['interval'][0])} – {pct(c['interval'][1])}") if c else \
            ("not certified", "")
        lines.append(f"| ×{e['box_scale']:g} | ±{pct(u['force_constant_rel'])} | ±{pct(u['equilibrium_gap_rel'])} "
                     f"| {rob[0]} | {rob[1]} | {r['status']} | {r['training_plants']}, {r['rounds']} "
                     f"| {n['passed']} of {n['rigs']} | {pct(n['interval'][0])} – {pct(n['interval'][1])} |")
    lines += ["", "Rows whose robust status is `optimal` also wrote `robust-gains-x<scale>.yaml` and "
              "`robust-controller-x<scale>.yaml` (the exported controller, validated unforced).", ""]
    for e in J["scales"]:
        r = e["robust"]
        if r["certificate"] and r["certificate"].get("scenario"):
            lines.append(f"- ×{e['box_scale']:g}: {r['certificate']['scenario']['statement']}.")
        elif r["reason"]:
            lines.append(f"- ×{e['box_scale']:g}: {r['reason']}.")
    return "\n".join(lines) + "\n"


def findings(J: dict) -> list[str]:
    """The README bullet of robust.json (rendered, never typed)."""
    parts = []
    for e in J["scales"]:
        r, n, u = e["robust"], e["nominal_design"], e["uncertainty"]
        c = r["certificate"]
        got = f"{c['passed']} of {c['rigs']}" if c else "none certified"
        parts.append(f"×{e['box_scale']:g} (k ±{pct(u['force_constant_rel'])}, rest gap "
                     f"±{pct(u['equilibrium_gap_rel'])}): robust PD {got}, the main job's nominal design "
                     f"{n['passed']} of {n['rigs']}")
    best = [e for e in J["scales"] if e["robust"]["status"] == "optimal"]
    tail = (f"; the largest box certified here for the PD is ×{max(e['box_scale'] for e in best):g} "
            "(299 of 299: P(fail) ≤ 1 % at 95 %)") if best else "; no box here reaches 299 of 299 for the PD"
    return ["- Robust PD for the rig as built (`tune --robust-rigs 200`, `results/rig-as-built/robust.md`; training "
            "set grown by an adversary over the box's vertices and 200 draws, certified on 299 fresh rigs by the "
            "±10 µm spec at 4 phases), on the calibrated example box scaled: " + "; ".join(parts) + tail + "."]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scales", default="1,0.5,0.25", help="box scales, comma-separated (default 1,0.5,0.25)")
    ap.add_argument("--render-only", action="store_true", help="re-render robust.md from robust.json")
    a = ap.parse_args(argv)
    path = OUT / "robust.json"
    if a.render_only:
        J = json.loads(path.read_text())
    else:
        scales = [float(x) for x in a.scales.split(",")]
        J = {"command": "python scripts/robust_results.py"
             + ("" if a.scales == "1,0.5,0.25" else f" --scales {a.scales}"), "scales": []}
        for s in scales:
            print(f"box x{s:g} …", file=sys.stderr, flush=True)
            J["scales"].append(one_scale(s))
            path.write_text(json.dumps(J, indent=1) + "\n")
    (OUT / "robust.md").write_text(render(J))
    print(f"wrote {path} and {OUT / 'robust.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
