"""What the shipped controllers do when a rig starts as a real one does: every ball on its mechanical stop.

    .venv/bin/python scripts/start_from_stops.py          # under a minute once the kernel is compiled

Writes ``results/rig-as-built/start-from-stops.json``, ``.md`` and ``.png``. For each shipped controller file (the
main job's on ``problems/sun2018.yaml``, the two procedure designs on their calibrated files) it runs ``tuner
simulate --lift-off`` on the nominal rig of its file: both balls at rest on stops ``OFFSETS_M`` below their
setpoints (each ball's stop gap = its setpoint gap + the offset), the servo at rest at θ0 or at 0° (the magnet
turned off), the controller engaged at t = 0, 1 s. ``tests/test_liftoff.py`` re-renders the Markdown and
recomputes the JSON's outcomes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tuner.export import read_controller  # noqa: E402
from tuner.model.rig import load_rig  # noqa: E402
from tuner.provenance import provenance  # noqa: E402
from tuner.sim.simulate import Start, nominal_sample, simulate  # noqa: E402

OUT = ROOT / "results" / "rig-as-built"
RB = "results/rig-as-built"
#: name, parameter file, controller file (repository paths)
CONTROLLERS = (
    ("main job", "problems/sun2018.yaml", "results/sun2018/controller.yaml"),
    ("pid, calibrated (10 gaps)", f"{RB}/sun2018-calibrated-10gaps-0.001deg-0.2um.yaml",
     f"{RB}/procedure-controller-pid-10gaps-0.001deg-0.2um.yaml"),
    ("pd, calibrated (20 gaps)", f"{RB}/sun2018-calibrated-20gaps-0.0005deg-0.1um.yaml",
     f"{RB}/procedure-controller-pd-20gaps-0.0005deg-0.1um.yaml"),
)
#: how far below its setpoint each ball's stop is [m]
OFFSETS_M = (0.02e-3, 0.05e-3, 0.1e-3, 0.25e-3, 0.5e-3, 0.75e-3)
#: the servo's angle at rest at t = 0 [deg] (None: θ0)
START_ANGLES_DEG = (None, 0.0)
DURATION_S = 1.0
#: the run the figure shows: controller, offset, start angle
PLOTTED = (0, 0.1e-3, None)
#: the Monte Carlo over each file's own uncertainty box (`tuner validate --lift-off`): rigs, seed, offsets [m]
BOX_TRIALS, BOX_SEED, BOX_OFFSETS_M = 200, 1, (0.05e-3, 0.1e-3)


def runs(name: str, params: str, controller: str, record_one=None) -> tuple[list[dict], object]:
    """Every offset × start angle of one controller, one vectorised run (a trial each) on the nominal rig."""
    rig = load_rig(ROOT / params)
    cfg = read_controller(ROOT / controller, rig=rig).config
    rig_c = rig.with_derivative_filter(cfg.derivative_filter_s).with_reference_filter(cfg.reference_filter_s)
    setpoints = np.array(cfg.setpoint_gaps_m)
    cases = [(off, ang) for ang in START_ANGLES_DEG for off in OFFSETS_M]
    out, shown = [], None
    for off, ang in cases:          # one trial a run: each has its own start angle
        start = Start(setpoints + off, None if ang is None else math.radians(ang))
        record = record_one == (off, ang)
        r = simulate(rig_c, cfg, duration_s=DURATION_S, start=start, plant=nominal_sample(rig_c, 1), record=record)
        if record:
            shown = (rig_c, r, cfg)
        out.append({"controller": name, "params": params, "controller_file": controller, "offset_m": off,
                    "stop_gaps_m": dict(zip(rig.ball_names, map(float, setpoints + off))),
                    "start_angle_deg": math.degrees(rig.magnet.theta0_rad) if ang is None else ang,
                    "levitated": bool(r.levitated[0]), "failure": r.failure[0],
                    "failure_time_s": None if np.isnan(r.failure_time_s[0]) else float(r.failure_time_s[0]),
                    "max_angle_excursion_rad": float(r.max_angle_excursion_rad[0]),
                    "servo_saturation_time_s": float(r.saturation_time_s[0])})
    return out, shown


def summary(rows: list[dict], ang: float) -> str:
    """At one start angle: the offsets from which every controller levitates, the smallest from which none does,
    and the failure modes."""
    mine = [r for r in rows if r["start_angle_deg"] == ang]
    offsets = sorted({r["offset_m"] for r in mine})
    held = [o for o in offsets if all(r["levitated"] for r in mine if r["offset_m"] == o)]
    none_from = [o for o in offsets if not any(r["levitated"] for r in mine if r["offset_m"] >= o)]
    modes = sorted({(r["failure"] or "").split(":")[0] for r in mine if not r["levitated"]})
    return (("every controller levitates from stops " + ", ".join(f"{o * 1e3:g}" for o in held)
             + " mm below the setpoints" if held else "no offset at which every controller levitates")
            + (f"; none from {min(none_from) * 1e3:g} mm" if none_from else "")
            + (f"; the failures: {', '.join(modes)}" if modes else ""))


def findings(data: dict) -> list[str]:
    """The README's bullet."""
    rows = data["runs"]
    angles = sorted({r["start_angle_deg"] for r in rows}, reverse=True)
    names = list(dict.fromkeys(r["controller"] for r in rows))
    return [f"- Start from the mechanical stops (`results/rig-as-built/start-from-stops.md`, `simulate --lift-off`, "
            f"{len(names)} shipped controllers, nominal rig, both balls on stops below their setpoints): "
            + "; ".join(f"servo at {a:g}°: {summary(rows, a)}" for a in angles)
            + "." + _box_sentence(data.get("box") or [])
            + " Every other result starts at the setpoints; farther stops need a start-up procedure the tool does "
            "not design."]


def _box_sentence(box: list[dict]) -> str:
    if not box:
        return ""
    parts = []
    for off in sorted({b["offset_m"] for b in box}):
        parts.append(f"from stops {off * 1e3:g} mm below, " + ", ".join(
            f"{b['controller']} {b['levitated']} of {b['trials']}" for b in box if b["offset_m"] == off))
    return " On the rigs of each file's own box (servo at θ0): " + "; ".join(parts) + "."


def box_runs(name: str, params: str, controller: str) -> list[dict]:
    """``validate --lift-off --trials BOX_TRIALS`` of one controller at each of ``BOX_OFFSETS_M`` (servo at θ0): the
    same stops (the nominal setpoints + the offset) on every rig of the file's box."""
    from tuner.sim.simulate import monte_carlo
    rig = load_rig(ROOT / params)
    cfg = read_controller(ROOT / controller, rig=rig).config
    rig_c = rig.with_derivative_filter(cfg.derivative_filter_s).with_reference_filter(cfg.reference_filter_s)
    out = []
    for off in BOX_OFFSETS_M:
        mc = monte_carlo(rig_c, cfg, BOX_TRIALS, BOX_SEED, duration_s=DURATION_S,
                         start=Start(np.array(cfg.setpoint_gaps_m) + off))
        out.append({"controller": name, "offset_m": off, "trials": BOX_TRIALS, "seed": BOX_SEED,
                    "levitated": int(mc["levitated"]), "failures": mc["failures"],
                    "interval": mc["certificate"]["interval"]})
    return out


def render(data: dict) -> str:
    rows = data["runs"]
    lines = ["# The shipped controllers started from the mechanical stops", "",
             f"Made by `{data['command']}` (`scripts/start_from_stops.py`). Every other result of this project starts "
             "a run with each ball at its setpoint and the magnet at θ0. A real rig starts with the balls lying on "
             "their stops; here each shipped controller file runs `tuner simulate --lift-off` on the nominal rig of "
             "its parameter file: both balls at rest on stops the stated offset below their setpoints, the servo at "
             "rest at the stated angle, the controller engaged at t = 0, "
             f"{data['duration_s']:g} s. A ball still or again on its stop in the last 10 % has failed "
             "(`on its stop`).", ""]
    levitated = sum(r["levitated"] for r in rows)
    lines += [f"**{levitated} of {len(rows)} runs levitate.**", ""]
    angles = sorted({r["start_angle_deg"] for r in rows}, reverse=True)
    offsets = sorted({r["offset_m"] for r in rows})
    for ang in angles:
        lines += [f"## Servo at rest at {ang:g}°", "",
                  "| controller | " + " | ".join(f"{o * 1e3:g} mm below" for o in offsets) + " |",
                  "|---|" + "---|" * len(offsets)]
        for name in dict.fromkeys(r["controller"] for r in rows):
            cells = []
            for o in offsets:
                r = next(x for x in rows if x["controller"] == name and x["offset_m"] == o
                         and x["start_angle_deg"] == ang)
                cells.append("levitates" if r["levitated"] else
                             f"{r['failure'].split(' for more')[0]} at {r['failure_time_s'] * 1e3:.1f} ms")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
    box = data.get("box") or []
    if box:
        lines += ["## On the rigs of each file's box", "",
                  f"`tuner validate --lift-off --trials {box[0]['trials']} --seed {box[0]['seed']}`: the same stops "
                  "(the nominal setpoints + the offset) on every rig drawn from the file's own uncertainty box, the "
                  "servo at θ0. A rig of the box rests elsewhere than the nominal one, so the stops sit at other "
                  "distances from its own equilibrium.", "",
                  "| controller | stops below the setpoints | rigs that levitate | 95 % interval | failures |",
                  "|---|---|---|---|---|"]
        for b in box:
            fails = ", ".join(f"{v} {k}" for k, v in sorted(b["failures"].items())) or "none"
            lines.append(f"| {b['controller']} | {b['offset_m'] * 1e3:g} mm | {b['levitated']} of {b['trials']} | "
                         f"{b['interval'][0]:.3f} – {b['interval'][1]:.3f} | {fails} |")
        lines.append("")
    lines += ["## What it means", ""]
    lines += [f"- Servo at {ang:g}°: {summary(rows, ang)}." for ang in angles]
    lines += ["", "The designs are tuned and certified for the neighbourhood of the operating point. Engaged on stops "
              "farther away, a ball's error is its stop's offset, which the law's gains turn into a command the servo "
              "cannot follow (it saturates, and the controller file's trip rule ends the run) or which lifts a ball "
              "into its yoke: one angle lifts both balls, from a start far from the equilibrium pair the law holds. "
              "Starting from farther stops needs a start-up procedure of its own (for example one ball lifted while "
              "the other lies on its stop, then the other, along the rig's equilibrium family); the tool does not "
              "design one. Until it does, engage these designs with the stops set, or the balls held, within the "
              "offsets above.", "",
              "![the main job's controller from stops 0.1 mm below the setpoints](start-from-stops.png)", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--render-only", action="store_true", help="re-render the Markdown from the committed JSON")
    ap.add_argument("--no-plot", action="store_true")
    args = ap.parse_args(argv)
    if args.render_only:
        data = json.loads((OUT / "start-from-stops.json").read_text())
    else:
        all_runs, shown = [], None
        for i, (name, params, controller) in enumerate(CONTROLLERS):
            rows, sh = runs(name, params, controller, record_one=PLOTTED[1:] if i == PLOTTED[0] else None)
            all_runs += rows
            shown = sh or shown
        box = [b for name, params, controller in CONTROLLERS for b in box_runs(name, params, controller)]
        data = {"command": ".venv/bin/python scripts/start_from_stops.py", "duration_s": DURATION_S,
                "runs": all_runs, "box": box, "provenance": provenance()}
        (OUT / "start-from-stops.json").write_text(json.dumps(data, indent=1) + "\n")
        if not args.no_plot and shown is not None:
            from tuner.report.plots import plot_time_response
            plot_time_response(*shown, OUT / "start-from-stops.png", title="main job's controller, lift-off from "
                               "stops 0.1 mm below the setpoints", force=True)
    (OUT / "start-from-stops.md").write_text(render(data))
    print(f"wrote {OUT / 'start-from-stops.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
