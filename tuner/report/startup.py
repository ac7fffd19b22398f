"""``tuner startup``: can any controller lift the rigs of the file's uncertainty box from the setpoints?

Built on :mod:`tuner.analysis.startup` (the bound and its derivation): per rig, the point each ball must
reach on its way to levitation whatever the controller, as a fraction of the room the ball has before it
strikes its yoke or leaves the sensor range. Over the box's vertices and seeded draws this gives the
share of rigs that **no controller** lifts from a start at the setpoints (linearised rig), the largest
scale of the box for which every vertex is still possible, and how precisely each quantity must be
known on its own (the calibration it asks for). Exports :func:`startup_report`, :func:`add_parser`,
:func:`print_report`, :func:`render_markdown`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import limits
from ..analysis.startup import StartBound, start_bound
from ..errors import TunerInputError
from ..model.plants import PlantSample, box_vertices, nominal_sample, sample_uncertainty
from ..model.rig import Rig, load_rig

__all__ = ["startup_report", "add_parser", "print_report", "render_markdown", "largest_scale", "worst_vertex_fraction",
           "analytic_impossible", "speed_impossible", "GROUPS", "groups"]

#: the uncertainty fields, in the file's order, and how a user names them
GROUPS = (("force_constant_rel", "force constants k_j"), ("gap_compensation_rel", "gap compensations Δd_j"),
          ("mass_rel", "masses m_j"), ("theta0_rel", "θ0 (the magnet's angle against the servo's)"))
#: the group of a box that varies the equilibrium gaps instead of Δd_j (``uncertainty.equilibrium_gap_rel``)
EQUILIBRIUM_GROUP = ("equilibrium_gap_rel", "equilibrium gaps s_j")


def groups(rig: Rig) -> tuple:
    """The uncertainty fields of ``rig``'s box: :data:`GROUPS`, with the equilibrium gaps in place of the gap
    compensations when the box varies those."""
    if not rig.uncertainty.equilibrium_gap_rel:
        return GROUPS
    return tuple(EQUILIBRIUM_GROUP if name == "gap_compensation_rel" else (name, text) for name, text in GROUPS)
#: the largest relative tolerance searched for one quantity alone
MAX_ALONE = 0.5
#: bisection steps of a largest scale (relative resolution 2^-40)
BISECTIONS = 40
#: bisection steps of a speed-limited largest scale (each step solves up to one programme per vertex)
SPEED_BISECTIONS = 12


def worst_vertex_fraction(rig: Rig) -> float:
    """The largest window fraction over the vertices of ``rig``'s uncertainty box (≥ 1: some vertex impossible)."""
    return float(np.max(start_bound(rig, box_vertices(rig)).window_fraction))


def _unique_vertices(rig: Rig) -> PlantSample:
    """The box's distinct vertices (a tolerance of 0 makes many coincide), hardest first by the analytic bound."""
    V = box_vertices(rig)
    rows = np.column_stack([V.mass_kg, V.force_constant_N_m2, V.gap_compensation_m, V.theta_offset_rad])
    _, first = np.unique(rows, axis=0, return_index=True)
    idx = np.sort(first)
    frac = start_bound(rig, V).window_fraction[idx]
    return V.take(idx[np.argsort(-frac, kind="stable")])


def analytic_impossible(rig: Rig) -> bool:
    """Some vertex of the box cannot be lifted by any command (:mod:`tuner.analysis.startup`)."""
    return worst_vertex_fraction(rig) >= 1.0


def speed_impossible(rig: Rig) -> bool:
    """Some vertex of the box cannot be lifted within the servo's speed limit (:mod:`tuner.tuning.startup`):
    the vertices are tried hardest first and the search stops at the first one that fails."""
    from ..tuning.startup import speed_limited_bound

    if analytic_impossible(rig):
        return True
    V = _unique_vertices(rig)
    for i in range(V.trials):
        if bool(speed_limited_bound(rig, V, [i]).impossible[0]):
            return True
    return False


def largest_scale(rig: Rig, upper: float | None = None, impossible=analytic_impossible, bisections: int = BISECTIONS,
                  alone: str | None = None) -> float | None:
    """The largest factor s of the box (or, with ``alone`` naming an uncertainty field, the largest relative
    tolerance of that one quantity, the others 0) for which no vertex is ``impossible``; None when even ``upper`` has
    none (default: the largest scale at which every quantity stays positive, below 64)."""
    if upper is None:
        widest = max(rig.uncertainty.__dict__.values()) if not alone else 1.0
        upper = min(64.0, 0.999 / widest) if widest > 0 else 64.0
    def scaled(s: float) -> Rig:
        if alone:
            return rig.with_uncertainty(0.0, **{alone: s})
        return rig.with_uncertainty(s)

    if not impossible(scaled(upper)):
        return None
    lo, hi = 0.0, upper
    for _ in range(bisections):
        mid = (lo + hi) / 2
        if impossible(scaled(mid)):
            hi = mid
        else:
            lo = mid
    return lo


def _plant_row(P: PlantSample, i: int) -> dict:
    return {"mass_kg": P.mass_kg[i].tolist(), "force_constant_N_m2": P.force_constant_N_m2[i].tolist(),
            "gap_compensation_m": P.gap_compensation_m[i].tolist(),
            "damping_N_s_per_m": P.damping_N_s_per_m[i].tolist(),
            "theta_offset_rad": float(P.theta_offset_rad[i])}


def _worst(sb: StartBound, P: PlantSample, rig: Rig, label: str) -> dict:
    i = int(np.argmax(sb.window_fraction))
    ball = int(np.argmax(sb.fraction[i]))
    return {"plant": label.format(i=i), "index": i, "window_fraction": float(sb.window_fraction[i]),
            "ball": rig.ball_names[ball], "partner": rig.ball_names[int(sb.partner[i, ball])],
            "target_m": float(sb.target_m[i, ball]), "equilibrium_offset_m": sb.equilibrium_offset_m[i].tolist(),
            "average_time_constant_s": float(1.0 / sb.rate_1_s[i, ball]), "parameters": _plant_row(P, i)}


def _set_summary(sb: StartBound, P: PlantSample, rig: Rig, label: str) -> dict:
    from ..sim.certificate import clopper_pearson

    n = P.trials
    bad = int(np.sum(sb.impossible))
    lo, hi = clopper_pearson(bad, n)
    return {"rigs": n, "impossible": bad, "impossible_fraction": bad / n, "impossible_interval": [lo, hi],
            "confidence": 0.95, "median_window_fraction": float(np.median(sb.window_fraction)),
            "worst": _worst(sb, P, rig, label)}


def check_rigs(rigs, seed) -> None:
    if isinstance(rigs, bool) or not isinstance(rigs, int) or not 0 <= rigs <= limits.MAX_STARTUP_RIGS:
        raise TunerInputError("--rigs", "rigs", f"must be a whole number in 0 … {limits.MAX_STARTUP_RIGS}", rigs)
    if isinstance(seed, bool) or not (isinstance(seed, int) and 0 <= seed < 2 ** 63):
        raise TunerInputError("--seed", "seed", "must be a whole number in [0, 2^63)", seed)


def _speed_summary(rig: Rig, P: PlantSample, index, progress=None, keep: dict | None = None) -> dict:
    from ..sim.certificate import clopper_pearson
    from ..tuning.startup import speed_limited_bound

    b = speed_limited_bound(rig, P, index, progress=progress)
    if keep is not None:
        keep["bound"] = b
    n = len(b.fraction)
    bad = int(np.sum(b.impossible))
    lo, hi = clopper_pearson(bad, n)
    med = float(np.median(b.fraction)) if not np.isnan(b.fraction).any() else None
    return {"rigs": n, "impossible": bad, "impossible_fraction": bad / n, "impossible_interval": [lo, hi],
            "confidence": 0.95, "unanswered": b.unanswered, "inaccurate": b.status.count("optimal_inaccurate"),
            "median_window_fraction": med}


def _controller_summary(rig: Rig, path, D: PlantSample, sb: StartBound | None, speed, file_rig: Rig) -> dict:
    """The exported controller ``path`` on the draws ``D`` (nonlinear simulation, 1 s from the setpoints): how many
    it levitates, that none of them is one a bound calls impossible (``sb``, the bound on ``D``), and its peak against
    the programme's least."""
    if sb is None:
        raise ValueError("the controller summary needs the start-up bound of its draws")
    from ..export import read_controller
    from ..sim.certificate import clopper_pearson
    from ..sim.simulate import simulate

    cfg = read_controller(path, rig=file_rig).config        # checked against the parameter file as verify does
    res = simulate(rig, cfg, plant=D, duration_s=1.0, record=False)
    lev = np.asarray(res.levitated, bool)
    n = int(lev.size)
    k = int(lev.sum())
    lo, hi = clopper_pearson(k, n)
    out: dict = {"file": str(path), "rigs": n, "levitated": k, "levitated_fraction": k / n,
                 "levitated_interval": [lo, hi], "levitated_but_impossible": int(np.sum(lev & sb.impossible)),
                 "duration_s": 1.0}
    if speed is not None:
        m = speed.fraction.size
        possible = ~speed.impossible & ~np.isnan(speed.fraction)
        both = lev[:m] & possible
        out["speed_rigs"] = m
        out["possible_within_speed_limit"] = int(possible.sum())
        out["levitated_of_possible"] = int(np.sum(lev[:m] & possible))
        out["levitated_but_speed_impossible"] = int(np.sum(lev[:m] & speed.impossible))
        ratio = res.max_displacement_m[:m][both] / np.max(speed.peak_m[both], axis=1) if both.any() else np.array([])
        out["peak_over_least_median"] = float(np.median(ratio)) if ratio.size else None
        out["peak_over_least_min"] = float(np.min(ratio)) if ratio.size else None
    return out


def startup_report(params: str | Path, *, rigs: int = 1000, seed: int = 0, box_scale: float = 1.0,
                   alone: bool = True, speed_limit: bool = True, speed_rigs: int = 200, speed_scales: bool = False,
                   controller: str | Path | None = None, progress=None) -> dict:
    """The report of ``tuner startup`` (module docstring) for the parameter file ``params``: the nominal rig, the
    box's vertices, ``rigs`` seeded draws, the largest box scale and (``alone``) each quantity's largest tolerance;
    with ``speed_limit`` also the speed-limited bound (:mod:`tuner.tuning.startup`) on the vertices and the first
    ``speed_rigs`` draws, and with ``speed_scales`` its largest box scale and tolerances alone (minutes); with
    ``controller`` (an exported controller file) that controller simulated on the same draws."""
    check_rigs(rigs, seed)
    if isinstance(speed_rigs, bool) or not isinstance(speed_rigs, int) or not 0 <= speed_rigs <= rigs:
        raise TunerInputError("--speed-rigs", "speed_rigs", f"must be a whole number in 0 … --rigs ({rigs})",
                              speed_rigs)
    if not (isinstance(box_scale, (int, float)) and math.isfinite(box_scale) and 0 <= box_scale <= 100):
        raise TunerInputError("--box-scale", "box_scale", "must be a number in [0, 100] (1: the file's box)",
                              box_scale)
    rig0 = load_rig(params)
    if rig0.n_balls > limits.MAX_STARTUP_BALLS:
        raise TunerInputError(rig0.source, "balls", f"must be at most {limits.MAX_STARTUP_BALLS} for tuner startup "
                              f"(its box has 2^(3N+1) vertices)", rig0.n_balls)
    rig = rig0.with_uncertainty(box_scale)
    nom = nominal_sample(rig)
    sb_nom = start_bound(rig, nom)
    V = box_vertices(rig)
    rep: dict = {
        "params": str(params), "rig": rig.name, "balls": list(rig.ball_names),
        "model": "the rig linearised about its equilibrium nearest the setpoints, started at rest at the setpoints; "
                 "any command theta(t) (no servo, delay, sampling or angle limit: each only restricts it); "
                 "speed_limited: |dtheta/dt| <= the servo's maximum speed inside its angle range",
        "setpoints_m": sb_nom.setpoints_m.tolist(), "window_m": sb_nom.window_m.tolist(),
        "box_scale": float(box_scale), "uncertainty": dict(rig.uncertainty.__dict__),
        "nominal_window_fraction": float(sb_nom.window_fraction[0]),
        "stiffness_ratio": _stiffness_ratio(rig),
        "vertices": _set_summary(start_bound(rig, V), V, rig, "vertex {i}"),
    }
    D = sb_D = None
    if rigs:
        D = sample_uncertainty(rig, rigs, seed)
        sb_D = start_bound(rig, D)
        rep["draws"] = {"seed": seed, **_set_summary(sb_D, D, rig, f"draw {{i}} (seed {seed})")}
    else:
        rep["draws"] = None
    rep["largest_box_scale"] = largest_scale(rig0)
    rep["largest_tolerance_alone"] = ({name: largest_scale(rig0, upper=MAX_ALONE, alone=name)
                                       for name, _ in groups(rig0)} if alone else None)
    rep["max_tolerance_searched"] = MAX_ALONE
    rep["speed_limited"] = None
    if speed_limit and rig.servo is not None and rig.servo.max_speed_rad_s:
        from ..tuning import startup as lp

        sl: dict = {"max_speed_rad_s": float(rig.servo.max_speed_rad_s), "horizon_s": lp.HORIZON_S,
                    "step_s": lp.STEP_S, "cap": lp.CAP,
                    "vertices": _speed_summary(rig, V, None, progress)}
        keep: dict = {}
        sl["draws"] = (_speed_summary(rig, D, np.arange(speed_rigs), progress, keep)
                       if D is not None and speed_rigs else None)
        if speed_scales:
            widest = max(rig0.uncertainty.__dict__.values())
            sl["largest_box_scale"] = largest_scale(rig0, upper=min(4.0, 0.999 / widest) if widest else 4.0,
                                                    impossible=speed_impossible, bisections=SPEED_BISECTIONS)
            sl["largest_tolerance_alone"] = {
                name: largest_scale(rig0, upper=MAX_ALONE, impossible=speed_impossible, bisections=SPEED_BISECTIONS,
                                    alone=name) for name, _ in groups(rig0)}
            sl["bisections"] = SPEED_BISECTIONS
        rep["speed_limited"] = sl
    rep["controller"] = None
    if controller is not None:
        if D is None:
            raise TunerInputError("--controller", "controller", "needs draws to run on (--rigs > 0)", str(controller))
        sl_ = rep["speed_limited"]
        rep["controller"] = _controller_summary(rig, controller, D, sb_D,
                                                keep.get("bound") if sl_ and sl_.get("draws") else None, rig0)
    return rep


def _stiffness_ratio(rig: Rig) -> list[float]:
    """a_j/a_1 at the nominal equilibrium: √(k_1 m_j/(k_j m_1)), the same at every θ."""
    k = np.array([b.force_constant_N_m2 for b in rig.balls])
    m = np.array([b.mass_kg for b in rig.balls])
    return np.sqrt(k[0] * m / (k * m[0])).tolist()


def _um(x: float) -> str:
    return f"{x * 1e3:.3g} mm"


def _pct(x: float | None) -> str:
    return f"no limit up to {100 * MAX_ALONE:g} %" if x is None else f"{100 * x:.3g} %"


def summary_items(rep: dict) -> list[tuple[str, str]]:
    """The findings as (label, text) pairs: the CLI prints "label: text", the Markdown a table row each."""
    v = rep["vertices"]
    w = v["worst"]
    items = [("start", "at rest at the setpoints " + ", ".join(
                 f"{b} {d * 1e3:.4g} mm" for b, d in zip(rep["balls"], rep["setpoints_m"]))
              + f"; uncertainty box x{rep['box_scale']:g} of the file's"),
             ("any command, vertices", f"{v['impossible']} of {v['rigs']} cannot be lifted by any controller; worst "
              f"{w['plant']}: ball {w['ball']} must reach {_um(w['target_m'])} from its setpoint, "
              f"{w['window_fraction']:.3g} x its room")]
    d = rep.get("draws")
    if d:
        lo, hi = d["impossible_interval"]
        items.append(("any command, draws", f"{d['impossible']} of {d['rigs']} rigs (seed {d['seed']}) cannot be "
                      f"lifted by any controller ({100 * d['impossible_fraction']:.3g} %, 95 % interval "
                      f"{100 * lo:.3g}-{100 * hi:.3g} %); median {d['median_window_fraction']:.3g} x the room"))
    s = rep["largest_box_scale"]
    items.append(("any command, largest box", "every vertex possible up to " + (
        "any box scale searched" if s is None else f"x{s:.3g} of the file's box (" + ", ".join(
            f"{k.replace('_rel', '')} {100 * val * s:.3g} %" for k, val in rep["uncertainty"].items() if val) + ")")))
    names = dict(GROUPS + (EQUILIBRIUM_GROUP,))
    if rep.get("largest_tolerance_alone"):
        items.append(("any command, each alone", "every vertex possible up to " + "; ".join(
            f"{names[k]} {_pct(val)}" for k, val in rep["largest_tolerance_alone"].items())))
    sl = rep.get("speed_limited")
    if sl:
        head = f"speed limit {sl['max_speed_rad_s'] * 60 / (2 * math.pi):.4g} r/min"
        for name in ("vertices", "draws"):
            x = sl.get(name)
            if x:
                lo, hi = x["impossible_interval"]
                extra = (f"; {x['unanswered']} without an answer from the solver" if x["unanswered"] else "")
                items.append((f"{head}, {name}", f"{x['impossible']} of {x['rigs']} cannot be lifted by any "
                              f"controller ({100 * x['impossible_fraction']:.3g} %, 95 % interval {100 * lo:.3g}-"
                              f"{100 * hi:.3g} %)" + extra))
        if "largest_box_scale" in sl:
            s = sl["largest_box_scale"]
            items.append((f"{head}, largest box", "every vertex possible up to " + (
                "any box scale searched" if s is None else f"x{s:.3g} of the file's box (" + ", ".join(
                    f"{k.replace('_rel', '')} {100 * val * s:.3g} %" for k, val in rep["uncertainty"].items()
                    if val) + ")")))
            items.append((f"{head}, each alone", "every vertex possible up to " + "; ".join(
                f"{names[k]} {_pct(val)}" for k, val in sl["largest_tolerance_alone"].items())))
    c = rep.get("controller")
    if c:
        lo, hi = c["levitated_interval"]
        text = (f"levitates {c['levitated']} of {c['rigs']} draws ({100 * lo:.3g}-{100 * hi:.3g} %), "
                f"{c['levitated_but_impossible']} of them impossible by the bound")
        if "speed_rigs" in c:
            text += (f"; of the first {c['speed_rigs']}, {c['possible_within_speed_limit']} are possible within the "
                     f"speed limit and it holds {c['levitated_of_possible']}")
            if c["peak_over_least_median"] is not None:
                text += (f"; its peak excursion is {c['peak_over_least_median']:.3g} x the least possible (median, "
                         f"at least {c['peak_over_least_min']:.3g} x)")
        items.append((f"controller {c['file']}", text))
    items.append(("reading", "a fraction >= 1 proves no controller lifts that rig from the setpoints (linearised "
                  "lift law); below 1 it is necessary, not sufficient"))
    return items


def findings(rep: dict, where: str = "results/rig-as-built/startup.md") -> list[str]:
    """The headline findings as Markdown bullets (the README's findings block), rendered from a report."""
    v, d, sl, c = rep["vertices"], rep.get("draws"), rep.get("speed_limited"), rep.get("controller")
    out = [f"- Start-up bound (`tuner startup`, `{where}`): from rest at the setpoints, {v['impossible']} of "
           f"{v['rigs']} vertices" + (f" and {100 * d['impossible_fraction']:.3g} % of {d['rigs']} draws" if d else "")
           + " of the file's uncertainty box cannot be lifted by any controller (a proof for the linearised lift law: "
           "each ball must first pass a point set by the rig's equilibrium offset, amplified by a_j/(a_j − a_i))"]
    if sl and sl.get("draws"):
        x = sl["draws"]
        text = (f"; within the servo's {sl['max_speed_rad_s'] * 60 / (2 * math.pi):.4g} r/min speed limit "
                f"{sl['vertices']['impossible']} of {sl['vertices']['rigs']} vertices and "
                f"{100 * x['impossible_fraction']:.3g} % of {x['rigs']} draws cannot (a linear programme over the "
                "angle trajectories the servo allows, to its 1 ms step)")
        out[0] += text
    s = rep["largest_box_scale"]
    if s is not None:
        out[0] += f". Every vertex stays possible up to x{s:.3g} of the box for any command"
        if sl and sl.get("largest_box_scale") is not None:
            alone = sl["largest_tolerance_alone"]
            out[0] += (f", x{sl['largest_box_scale']:.3g} within the speed limit (each quantity alone: " + ", ".join(
                f"{k.replace('_rel', '').replace('_', ' ')} {_pct(val)}" for k, val in alone.items()) + ")")
    out[0] += "."
    if c and "speed_rigs" in c:
        share = c["levitated_of_possible"] / c["possible_within_speed_limit"] if c["possible_within_speed_limit"] \
            else float("nan")
        out.append(f"- The main job's controller levitates {c['levitated']} of those {c['rigs']} draws, none that a "
                   f"bound calls impossible; {c['possible_within_speed_limit']} of the first {c['speed_rigs']} are "
                   f"possible within the speed limit, so it holds {100 * share:.3g} % of what physics allows from "
                   "this start" + (f", with peak excursions {c['peak_over_least_median']:.3g} x the least possible "
                                   "(median)" if c["peak_over_least_median"] is not None else "") + ".")
    return out


def print_report(rep: dict) -> None:
    print(f"{rep['rig']}: start-up bound")
    for label, text in summary_items(rep):
        print(f"{label}: {text}")


def render_markdown(rep: dict, command: str) -> str:
    """The report as Markdown, with the command that produced it."""
    v, d = rep["vertices"], rep.get("draws")
    out = ["# Start-up bound: can any controller lift the rig as built from its setpoints?", "",
           f"Produced by `{command}` (the derivation: `tuner/analysis/startup.py`, `tuner/tuning/startup.py`).", "",
           "Every run starts with the balls at rest at the controller's setpoint gaps (the nominal rig's "
           "equilibrium for θ0) and the servo at θ0. On a rig as built that is not an equilibrium, and one angle "
           "cannot move two balls independently: on its way to levitation each ball must pass a point X, for "
           "every controller, because an exponentially weighted average of its displacement over the first "
           "few 1/p (p = the partner's unstable root) equals X on every trajectory that stays bounded "
           "(exact for the lift law linearised about the rig's equilibrium nearest the setpoints; *any command*: "
           "the servo, the delay, the sampling and the angle limits only restrict the command further). The "
           "*speed limit* rows solve a linear programme over the angle trajectories the servo's speed and angle "
           "range allow (the first 0.3 s, the speed held over 1 ms steps). The *window fraction* is X over "
           "the room the ball has on that side before it strikes its yoke (gap 0) or leaves the sensor range "
           "(the controller trips).", "",
           "| | finding |", "|---|---|"]
    out += [f"| {label} | {text} |" for label, text in summary_items(rep)]
    out += ["", "## Worst rigs", "",
            "| set | rig | ball | must reach | room fraction | equilibrium offset (per ball) |",
            "|---|---|---|---|---|---|"]
    for name, s in (("vertices", v), ("draws", d)):
        if s:
            w = s["worst"]
            out.append(f"| {name} | {w['plant']} | {w['ball']} | {w['target_m'] * 1e3:.4g} mm | "
                       f"{w['window_fraction']:.4g} | "
                       + ", ".join(f"{x * 1e3:.4g} mm" for x in w["equilibrium_offset_m"]) + " |")
    c = rep.get("controller")
    if c and "speed_rigs" in c:
        out += ["", "## The controller against the bound", "",
                f"`{c['file']}` runs 1 s from the setpoints on the same draws (the nonlinear simulation: servo, "
                f"sampling, delay, quantisation, trip rule). It levitates {c['levitated']} of {c['rigs']}; "
                f"{c['levitated_but_impossible']} of those are rigs the bound calls impossible and "
                f"{c['levitated_but_speed_impossible']} are impossible within the speed limit (a check of the bound: "
                f"both must be 0). Of the first {c['speed_rigs']} draws {c['possible_within_speed_limit']} are "
                f"possible within the speed limit; the controller holds {c['levitated_of_possible']} of them. Where it "
                f"levitates, its largest excursion is " + (
                    f"{c['peak_over_least_median']:.3g} times the least the speed limit allows (median; at least "
                    f"{c['peak_over_least_min']:.3g} times)" if c["peak_over_least_median"] is not None else "n/a")
                + ": the room between what this controller holds and what physics allows from this start."]
    ratio = rep["stiffness_ratio"]
    out += ["", "## Why", "",
            "Eliminating the common angle leaves one unstable mode per extra ball that only the difference of the "
            "balls' open-loop stiffnesses a_j = 2g/(Δd_j + d_j) can steer; at any equilibrium a_j/a_1 = "
            "√(k_1 m_j/(k_j m_1)) = " + ", ".join(f"{r:.4g}" for r in ratio) + " here, so an equilibrium offset "
            "across the balls is amplified by about a_j/(a_j − a_1) before the rig can reach its own equilibrium. "
            "A fraction ≥ 1 is a proof for the linearised rig; below 1 the bound is necessary only (a real loop "
            "with its servo and delay needs more room). What the file's box needs instead: a start that is not "
            "the nominal setpoints (a lift-off from the stops, a setpoint that follows the rig's equilibrium), "
            "or a rig calibrated into the box that the *each alone* rows allow.", ""]
    return "\n".join(out)



def add_parser(sub) -> None:
    import argparse

    sp = sub.add_parser(
        "startup", help="whether any controller can lift the rigs of the uncertainty box from the setpoints",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="For the nominal rig, every vertex of the file's uncertainty box and seeded draws from it: the "
        "point each ball must pass on its way to levitation, whatever the controller, when the run starts at rest "
        "at the setpoint gaps (as tuner simulate, survive and validate do), as a fraction of the ball's room before "
        "it strikes its yoke or leaves the sensor range. A fraction >= 1 proves that no controller (any structure, "
        "any gains) lifts that rig from the setpoints, for the lift law linearised about the rig's own equilibrium. "
        "Also the largest scale of the box for which every vertex stays possible, and how precisely each quantity "
        "must be known on its own. Analytic: runs in well under a minute.",
        epilog="units: gaps and displacements in mm (JSON: m), tolerances in %% (JSON: relative).\n"
        "example:\n  tuner startup problems/sun2018.yaml --rigs 1000 --seed 1")
    sp.add_argument("params", help="parameter file (YAML) with an uncertainty section")
    sp.add_argument("--rigs", type=int, default=1000, metavar="N",
                    help=f"draws from the box (default 1000, at most {limits.MAX_STARTUP_RIGS}; 0: vertices only)")
    sp.add_argument("--seed", type=limits.seed_arg, default=0, metavar="S", help="seed of the draws (default 0)")
    sp.add_argument("--box-scale", type=float, default=1.0, metavar="S",
                    help="scale the file's uncertainty box by S (default 1; 0.5 halves every tolerance)")
    sp.add_argument("--speed-rigs", type=int, default=None, metavar="N",
                    help="draws (the first N of --rigs) also judged within the servo's speed limit, one linear "
                         "programme each, about 0.1 s (default 200, or --rigs if fewer; 0: vertices only)")
    sp.add_argument("--no-speed-limit", action="store_true",
                    help="skip the speed-limited bound (only the analytic one, for any command)")
    sp.add_argument("--speed-scales", action="store_true",
                    help="also the largest box scale and each tolerance alone within the speed limit (bisection, "
                         "minutes)")
    sp.add_argument("--controller", metavar="FILE",
                    help="also simulate this exported controller on the draws (1 s from the setpoints): how many it "
                         "levitates, and its peak excursion against the least the speed limit allows")
    sp.add_argument("--markdown", metavar="FILE.md", help="also write the report as Markdown")
    sp.add_argument("--plot", metavar="FILE.png", help="window fraction of the worst vertex against the box scale")
    sp.add_argument("--force", action="store_true", help="replace existing output files")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def run(args, argv: list[str], progress=None) -> dict:
    """The CLI's ``startup``: check every target first, compute, then write (nothing written on a refusal)."""
    from ..fileio import atomic_write_text, check_target
    from .plots import check_plot_target

    inputs = tuple(x for x in (args.params, args.controller) if x)
    if args.markdown:
        check_target(args.markdown, force=args.force, option="--markdown", inputs=inputs)
    if args.plot:
        check_plot_target(args.plot, force=args.force, option="--plot", inputs=inputs)
    command = "tuner " + " ".join(a for a in argv if a != "--json")
    rep = startup_report(args.params, rigs=args.rigs, seed=args.seed, box_scale=args.box_scale,
                         speed_limit=not args.no_speed_limit,
                         speed_rigs=min(200, max(args.rigs, 0)) if args.speed_rigs is None else args.speed_rigs,
                         speed_scales=args.speed_scales, controller=args.controller, progress=progress)
    rep["command"] = command
    if args.plot:
        plot_scale(load_rig(args.params), rep, args.plot, force=args.force, inputs=inputs)
        rep["plot"] = str(args.plot)
    if args.markdown:
        text = render_markdown(rep, command)
        atomic_write_text(args.markdown, text, force=args.force, option="--markdown", inputs=inputs)
        rep["markdown"] = str(args.markdown)
    return rep


def plot_scale(rig: Rig, rep: dict, path, *, force: bool, inputs=()) -> None:
    """Worst-vertex window fraction and the share of impossible draws against the box scale."""
    import matplotlib.pyplot as plt

    from .plots import save_figure

    scales = np.linspace(0.0, max(2.0, 1.5 * rep["box_scale"]), 81)
    worst = [worst_vertex_fraction(rig.with_uncertainty(s)) for s in scales]
    draws: dict = rep.get("draws") or {}
    share = []
    if draws:
        for s in scales:
            r = rig.with_uncertainty(s)
            share.append(float(np.mean(start_bound(r, sample_uncertainty(r, draws["rigs"], draws["seed"])).impossible)))
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(scales, worst, label="worst vertex: window fraction")
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("scale of the file's uncertainty box")
    ax.set_ylabel("window fraction (>= 1: no controller)")
    if rep["largest_box_scale"] is not None:
        ax.axvline(rep["largest_box_scale"], color="tab:green", lw=0.8, ls="--",
                   label=f"largest possible scale x{rep['largest_box_scale']:.3g}")
    if share:
        ax2 = ax.twinx()
        ax2.plot(scales, 100 * np.array(share), color="tab:red",
                 label=f"draws ({draws['rigs']}) no controller can lift")
        ax2.set_ylabel("draws impossible [%]", color="tab:red")
        ax2.set_ylim(0, 100)
        ax2.legend(loc="lower right", fontsize=8)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{rep['rig']}: start-up bound over the uncertainty box")
    fig.tight_layout()
    save_figure(fig, path, force=force, inputs=inputs)
