"""Make results/rig-as-built/truth.json and truth.md: the designs on the rig behind the example lift-off data.

Run (a few seconds):

    .venv/bin/python scripts/truth_rig.py [--render-only]

`problems/sun2018-liftoff.yaml` is synthetic: it was made from one rig drawn from `problems/sun2018.yaml`'s
uncertainty box, `tuner.model.plants.sample_uncertainty(rig, 1, seed=2026)` (its header; tests/test_calibration.py
rebuilds the file from that call). That rig is the example's *rig as built*, known exactly, so the whole route of
docs/calibration.md can be judged on it: calibrate, tune for the calibrated box, run on the rig itself.

Two things are recorded:

1. **How far the calibrated model is from the rig**, in the three quantities the linearised dynamics of each ball
   depend on: the rest gap at the commanded θ0 (s_j), the magnet-to-ball distance G_j = Δd_j + s_j that sets the
   open-loop stiffness a_j = 2g/G_j, and the angle gain's factor cot(θ0 + δ) (b_j = 2g cot θ; δ the magnet's offset
   against the servo). The calibrated file's box is printed beside them, as the range each quantity spans over the
   box's vertices: the fit estimates δ with the parameter file's θ0 tolerance as its prior (docs/calibration.md), and
   the box carries δ's uncertainty as its θ0 tolerance.
2. **Each design on the rig itself**: the parameter file's acceptance check (the ±10 µm sensor and reference
   specification at 4 quantisation phases, and rest), `tuner.tuning.robust.judge` on a plant set of this one rig,
   with the calibrated file's setpoints (or, for the uncalibrated row, the paper file's).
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
CAL = "results/rig-as-built/sun2018-calibrated.yaml"
SEED = 2026
DESIGNS = [  # (label, parameter file the controller is built from, design file)
    ("the main job's nominal design, the paper file's setpoints (no calibration)", PAPER,
     "results/sun2018/gains/full-default.yaml"),
    ("the main job's nominal design, calibrated setpoints", CAL, "results/sun2018/gains/full-default.yaml"),
]


def robust_designs() -> list[tuple[str, str, str]]:
    """Every robust design committed in results/rig-as-built (robust-gains-*.yaml), with the calibrated file."""
    out = []
    for p in sorted(OUT.glob("robust-gains-*.yaml")):
        tag = p.stem.removeprefix("robust-gains-")
        structure, scale = (tag.split("-", 1) if "-" in tag else ("pd", tag))
        out.append((f"robust `{structure}` design of the calibrated box {scale.replace('x', '×')}", CAL,
                    str(p.relative_to(ROOT))))
    proc = OUT / "procedure.json"                 # scripts/procedure_results.py: a finer calibration's own design
    if proc.exists():
        for s in json.loads(proc.read_text())["structures"]:
            out_file = (s.get("robust") or {}).get("out")
            if out_file and (ROOT / out_file).exists():
                out.append((f"robust `{s['structure']}` design of the calibration {s['procedure']} (its own box)",
                            s["calibrated_file"], out_file))
    return out


def truth_plant():
    import tuner
    from tuner.model.plants import sample_uncertainty
    return sample_uncertainty(tuner.load_rig(ROOT / PAPER), 1, seed=SEED)


def mismatch() -> dict:
    """Per ball: the calibrated model's s_j, G_j and cot factor against the rig's, and the box's ranges of each over
    its vertices (the rig is inside the box in a quantity when it lies in that range)."""
    import numpy as np

    import tuner
    from tuner.model.plants import box_vertices
    t = truth_plant()
    cal = tuner.load_rig(ROOT / CAL)
    th0, delta, g = cal.magnet.theta0_rad, float(t.theta_offset_rad[0]), cal.gravity_m_s2
    dcal = cal.magnet.offset_rad
    V = box_vertices(cal)
    Cv = np.sqrt(V.force_constant_N_m2 / (V.mass_kg * g))
    Gv = Cv * np.sin(th0 + V.theta_offset_rad)[:, None]          # Δd + s at each vertex
    sv = Gv - V.gap_compensation_m
    balls = []
    for j, b in enumerate(cal.balls):
        C = math.sqrt(float(t.force_constant_N_m2[0, j]) / (float(t.mass_kg[0, j]) * g))
        s_true = C * math.sin(th0 + delta) - float(t.gap_compensation_m[0, j])
        Cc = math.sqrt(b.force_constant_N_m2 / (b.mass_kg * g))
        s_cal = Cc * math.sin(th0 + dcal) - b.gap_compensation_m
        G_true, G_cal = s_true + float(t.gap_compensation_m[0, j]), s_cal + b.gap_compensation_m
        rest_box = [float(sv[:, j].min() / s_cal - 1), float(sv[:, j].max() / s_cal - 1)]
        dist_box = [float(Gv[:, j].min() / G_cal - 1), float(Gv[:, j].max() / G_cal - 1)]
        balls.append({"ball": b.name, "rest_gap_m": {"rig": s_true, "calibrated": s_cal},
                      "rest_gap_rel": s_true / s_cal - 1, "distance_m": {"rig": G_true, "calibrated": G_cal},
                      "distance_rel": G_true / G_cal - 1, "rest_gap_box_rel": rest_box, "distance_box_rel": dist_box,
                      "rest_gap_inside": rest_box[0] <= s_true / s_cal - 1 <= rest_box[1],
                      "distance_inside": dist_box[0] <= G_true / G_cal - 1 <= dist_box[1]})
    u = cal.uncertainty
    gain = math.tan(th0 + dcal) / math.tan(th0 + delta) - 1
    gain_box = [float(np.min(math.tan(th0 + dcal) / np.tan(th0 + V.theta_offset_rad)) - 1),
                float(np.max(math.tan(th0 + dcal) / np.tan(th0 + V.theta_offset_rad)) - 1)]
    return {"magnet_offset_deg": math.degrees(delta), "calibrated_offset_deg": math.degrees(dcal),
            "offset_box_deg": math.degrees(u.theta0_rel * th0),
            "offset_inside": abs(delta - dcal) <= u.theta0_rel * th0,
            "angle_gain_rel": gain, "angle_gain_box_rel": gain_box,
            "angle_gain_inside": gain_box[0] <= gain <= gain_box[1], "balls": balls,
            "box": {"equilibrium_gap_rel": u.equilibrium_gap_rel, "force_constant_rel": u.force_constant_rel,
                    "distance_rel_from_k": math.sqrt(1 + u.force_constant_rel) - 1, "theta0_rel": u.theta0_rel},
            "rig": {"mass_kg": t.mass_kg[0].tolist(), "force_constant_N_m2": t.force_constant_N_m2[0].tolist(),
                    "gap_compensation_m": t.gap_compensation_m[0].tolist(), "theta_offset_rad": delta}}


def judge_all() -> list[dict]:
    import tuner
    from tuner.model.gainsfile import load_design
    from tuner.model.plants import PlantSet
    from tuner.tuning.robust import judge
    ps = PlantSet(truth_plant(), ("the rig behind the lift-off data",))
    rows = []
    for label, params, design in DESIGNS + robust_designs():
        rig = tuner.load_rig(ROOT / params)
        d = load_design(ROOT / design, rig)
        r = d.apply(rig)
        per = judge(r, d.gains, r.controller.derivative_filter_s, ps, ki=r.controller.integral)[0]
        rows.append({"design": label, "parameter_file": params, "design_file": design,
                     "structure": r.controller.structure, "passed": per["passed"],
                     "failed_runs": 0 if per["passed"] else per["failed_runs"], "failures": per["failures"][:4]})
    return rows


def pct(x: float) -> str:
    return f"{100 * x:+.3g} %"


def render(J: dict) -> str:
    m = J["mismatch"]
    L = ["# The designs on the rig behind the example lift-off data", "",
         f"Made by `{J['command']}`. `problems/sun2018-liftoff.yaml` is synthetic: it was made from one rig drawn "
         f"from `problems/sun2018.yaml`'s uncertainty box (`sample_uncertainty(rig, 1, seed={J['seed']})`, the "
         "file's header), so that rig is known exactly: it is the example's rig as built.", "",
         "## How far the calibrated model is from it", "",
         f"The rig's magnet sits {m['magnet_offset_deg']:.4g}° off the servo's angle. The calibration fits each ball's "
         "C_j and Δd_j and the shared offset δ, with the parameter file's θ0 tolerance as δ's prior "
         f"(docs/calibration.md): it puts δ at {m['calibrated_offset_deg']:.3g}°, its box at "
         f"±{m['offset_box_deg']:.3g}° ({'inside' if m['offset_inside'] else 'outside'}). The three quantities the "
         "linearised dynamics of each ball depend on, rig against calibrated model, beside the range the box's "
         "vertices span:", "",
         "| ball | rest gap at θ0: rig − model | box | distance G = Δd + s (stiffness 2g/G): rig − model | box |",
         "|---|---|---|---|---|"]

    def rng(r):
        return f"{pct(r[0])} … {pct(r[1])}"
    for b in m["balls"]:
        L.append(f"| {b['ball']} | {pct(b['rest_gap_rel'])} | {rng(b['rest_gap_box_rel'])} | "
                 f"{pct(b['distance_rel'])} | {rng(b['distance_box_rel'])} |")
    inside = [b["rest_gap_inside"] and b["distance_inside"] for b in m["balls"]] + [m["angle_gain_inside"],
                                                                                   m["offset_inside"]]
    L += ["", f"The angle gain b_j = 2g cot(θ0 + δ) is {pct(m['angle_gain_rel'])} off on every ball (box "
          f"{rng(m['angle_gain_box_rel'])}). "
          + ("The rig lies inside the calibrated box in every quantity: the box's certificate covers it."
             if all(inside) else "The rig lies outside the calibrated box in at least one quantity (above): the box's "
             "certificate is a statement about rigs like the calibrated model, not about this rig."), "",
          "## Each design on the rig itself", "",
          "The parameter file's acceptance check (±10 µm sensor and reference steps on each ball, both signs, 4 "
          "quantisation phases, and rest), run on this one rig. Failed runs count the 32 disturbed runs and the rest "
          "runs as one more; a design that loses a ball at rest counts all 33. An independent simulator "
          "(`scripts/independent/truth/check_truth.py`, no `tuner` import) recomputes both tables from this file's "
          "JSON; its report `check_truth.json` beside it says per design whether it agrees.", "",
          "| design | structure | parameter file (setpoints) | passed | failed runs | first failures |",
          "|---|---|---|---|---|---|"]
    for r in J["designs"]:
        L.append(f"| {r['design']} (`{r['design_file']}`) | `{r['structure']}` | `{r['parameter_file']}` | "
                 f"{'yes' if r['passed'] else 'no'} | {r['failed_runs']} | "
                 f"{'; '.join(r['failures'][:2]) if r['failures'] else ''} |")
    return "\n".join(L) + "\n"


def findings(J: dict) -> list[str]:
    """The README bullet of truth.json (rendered, never typed)."""
    m = J["mismatch"]
    held = [r["design"] for r in J["designs"] if r["passed"]]
    lost = [r["design"] for r in J["designs"] if not r["passed"]]
    dist = ", ".join(pct(b["distance_rel"]) for b in m["balls"])
    inside = all(b["rest_gap_inside"] and b["distance_inside"] for b in m["balls"]) and m["angle_gain_inside"] \
        and m["offset_inside"]
    return [f"- The rig behind the example lift-off data (`results/rig-as-built/truth.md`, known exactly): the "
            f"calibration puts the magnet's offset at {m['calibrated_offset_deg']:.2g}° ± {m['offset_box_deg']:.2g}° "
            f"(the rig's: {m['magnet_offset_deg']:.3g}°); the calibrated model has its rest gaps to "
            f"{max(abs(b['rest_gap_rel']) for b in m['balls']) * 100:.2g} %, its distances G_j off by {dist} and its "
            f"angle gain by {pct(m['angle_gain_rel'])}; the rig is "
            + ("inside the calibrated box in every quantity" if inside else "outside the calibrated box in at least "
               "one quantity") + "; on the rig itself "
            + (f"the acceptance check passes {len(held)} of {len(J['designs'])} designs" +
               (f" and fails {'; '.join(lost)}" if lost else "")) + "."]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--render-only", action="store_true", help="re-render truth.md from truth.json")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    path = OUT / "truth.json"
    if a.render_only:
        J = json.loads(path.read_text())
    else:
        J = {"command": "python scripts/truth_rig.py", "seed": SEED, "mismatch": mismatch(), "designs": judge_all()}
        path.write_text(json.dumps(J, indent=1) + "\n")
    (OUT / "truth.md").write_text(render(J))
    print(f"wrote {OUT / 'truth.md'}" if a.render_only else f"wrote {path} and {OUT / 'truth.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
