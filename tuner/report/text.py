"""Text output of every command (what the CLI prints without ``--json``): one function per command, taking the
command's report (the same mapping ``--json`` prints) and printing it for a person, units named."""
from __future__ import annotations

import math

__all__ = ["printable", "fmt", "print_model", "print_check", "print_study", "print_tune", "print_simulate",
           "print_validate", "print_verify", "print_survive", "survive_value", "rest_line", "count"]


#: the characters that never reach a terminal raw (control, format, line and paragraph separators)
_UNPRINTABLE = ("Cc", "Cf", "Zl", "Zp", "Cs")


def printable(text: str, *, newlines: bool = False) -> str:
    """``text`` safe for a terminal: every control or format character (an escape sequence's ESC, a carriage
    return, a direction override: what a user's file may carry in a key, a name or a criterion) written as its
    Python escape (``\\x1b``, ``\\r``, ``\\u202e``); with ``newlines``, a newline is kept."""
    import unicodedata

    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if (newlines and c == "\n") or unicodedata.category(c) not in _UNPRINTABLE
                   else c.encode("unicode_escape").decode("ascii") for c in text)


def fmt(x: float, digits: int = 6) -> str:
    return f"{x:.{digits}g}"


def print_model(rep: dict) -> None:
    at = "the true equilibrium" if rep["at"] == "equilibrium" else "the stated gaps (as the paper does)"
    print(f"rig {rep['rig']}: linearised at {at}, θ0 = {rep['theta0_deg']:.4f}°")
    hdr = f"{'ball':<10}{'mass [kg]':>11}{'gap [mm]':>10}{'stated [mm]':>13}{'eq. gap [mm]':>14}" \
          f"{'lift err':>10}{'a [1/s²]':>12}{'b [m/(s²·rad)]':>16}"
    print(hdr)
    for bl, mm in zip(rep["balls"], rep["equilibrium_mismatch"]):
        st = "—" if bl["stated_gap_m"] is None else f"{bl['stated_gap_m'] * 1e3:.4f}"
        err = "—" if mm is None else f"{mm * 100:+.2f} %"
        print(f"{bl['name']:<10}{bl['mass_kg']:>11.4g}{bl['gap_m'] * 1e3:>10.4f}{st:>13}"
              f"{bl['equilibrium_gap_m'] * 1e3:>14.4f}{err:>10}{bl['a']:>12.2f}{bl['b']:>16.4f}")
    print("lift err = (lift at the stated gap − weight)/weight")
    c = "yes" if rep["controllable"] else "NO — no gains can stabilise this rig (two balls share their dynamics)"
    print(f"controllable: {c} (rank {rep['controllability_rank']} of {rep['n_states']})")
    inv = rep["invariants"]
    if rep["at"] == "equilibrium":
        print(f"equilibrium invariants: b_j = 2g·cot θ0 = {inv['two_g_cot_theta0']:.4f}, a_j·(Δd_j + d_j) = 2g")
    print("one input, N balls: the equilibria form a one-parameter family (one set of gaps per θ0)")


def print_check(rep: dict) -> None:
    verdict = "STABLE" if rep["stable"] else "UNSTABLE"
    print(f"rig {rep['rig']}, model {rep['model']}, linearised at {rep['at']}: {verdict}")
    print("gains: " + ", ".join(f"{n} = {fmt(v)}" for n, v in zip(rep["gain_names"], rep["gains"]))
          + "  [kp: rad/m, kd: rad·s/m]")
    print("Hurwitz conditions (each must be > 0):")
    for c in rep["conditions"]:
        print(f"  {'ok  ' if c['ok'] else 'FAIL'} {c['name']:<8} = {c['value']:>14.6g}   {c['meaning']}")
    print("closed-loop poles [1/s]:")
    for re_, im in rep["poles"]:
        print(f"  {re_:>14.6g} {'+' if im >= 0 else '-'} {abs(im):.6g}j")
    print(f"spectral abscissa: {rep['spectral_abscissa']:.6g} 1/s;  minimum damping ratio: {rep['min_damping']:.4f}")
    if rep.get("derivative_filter_s") is not None:
        print(f"design: derivative filter τ = {rep['derivative_filter_s'] * 1e3:.4g} ms, reference prefilter "
              f"τ_r = {rep['reference_filter_s'] * 1e3:.4g} ms; from {rep['design_source']}")
    m = rep.get("margins") or {}
    if m.get("disk_margin") is not None:
        gl, gh = m["gain_margin"]
        print(f"margins at the angle command: gain ({'none' if gl is None else f'{gl:.4g}'}, "
              f"{'none' if gh is None else f'{gh:.4g}'}), phase "
              f"{m['phase_margin_deg']:.3g}° at {m['crossover_rad_s']:.4g} rad/s, "
              f"delay {m['delay_margin_s'] * 1e3:.3g} ms, "
              f"disk {m['disk_margin']:.3g}, Ms {m['sensitivity_peak']:.3g}")
    elif m:
        print(f"margins: {m.get('reason')}")
    if rep.get("noise_angle_rms_rad") is not None:
        print(f"angle noise from sensor quantisation: {rep['noise_angle_rms_rad']:.3g} rad RMS")
    if rep.get("robustness_radius") is not None:
        print(f"parametric robustness radius (m, k, θ0 within ±ρ): ρ = {rep['robustness_radius']:.4g}")
    for a in rep["advice"]:
        print(f"→ {a}")


def print_study(rep: dict) -> None:
    print(f"study {rep['study']}: {rep['points']} points ({rep['computed']} computed, {rep['reused']} kept from "
          f"the output directory), {rep['failed']} failed; swept {', '.join(rep['swept'])}")
    print("statuses: " + ", ".join(f"{k} {v}" for k, v in rep["statuses"].items()))
    w, asked = rep.get("workers"), rep.get("workers_asked")
    if w and asked and w < asked:
        print(f"ran on {w} local workers, not the {asked} asked: at most one a point to compute and one a CPU")
    for line in rep.get("best", []):
        print(f"  {line}")
    if rep.get("files"):
        print("wrote " + ", ".join(rep["files"]))
    for p_ in rep.get("plots", []):
        print(f"plot written to {p_}")


def print_tune(rep: dict) -> None:
    sp = rep["spec"]
    print(f"rig {rep['rig']}: objective {sp['objective']}, model {sp['model']}, at {sp['at']}, method {rep['method']}")
    cons = [f"ζ ≥ {sp['min_damping']}", f"α ≥ {sp['min_decay_1_s']} 1/s"]
    if sp["max_natural_frequency_rad_s"]:
        cons.append(f"|λ| ≤ {sp['max_natural_frequency_rad_s']} rad/s")
    if sp["max_static_sensitivity"]:
        cons.append(f"static sensitivity ≤ {sp['max_static_sensitivity']}")
    cons.append(f"|kp| ≤ {sp['kp_bound_rad_per_m']:g} rad/m, |kd| ≤ {sp['kd_bound_rad_s_per_m']:g} rad·s/m")
    print("constraints: " + ", ".join(cons))
    words = {"infeasible": "infeasible (proved)", "no_solution_found": "no solution found "
             "(not a proof of infeasibility)", "solver_failure": "solver failure", "time_limit": "time limit reached",
             "verification_failed": "verification failed"}
    print(f"status: {rep['status'].upper()}" + (f": {words[rep['status']]}" if rep["status"] in words else "")
          + (f" — {rep['reason']}" if rep["reason"] else ""))
    bp = rep.get("best_point")
    if bp:
        m = bp["metrics"]
        print("best point reached, NOT meeting the specification: "
              + ", ".join(f"{n} = {fmt(v)}" for n, v in zip(rep["gain_names"], bp["gains"]))
              + "  [kp: rad/m, kd: rad·s/m]")
        print(f"  its decay rate α = {m['decay_rate_1_s']:.6g} 1/s, minimum damping ζ = {m['min_damping']:.4f}, "
              f"max |λ| = {m['max_natural_frequency_rad_s']:.6g} rad/s, static sensitivity "
              + (f"{m['static_sensitivity']:.4g} m/m" if m.get("static_sensitivity") is not None else "unbounded")
              + ("; fails: " + "; ".join(bp["fails"]) if bp.get("fails") else ""))
    runs = (rep.get("solver_stats") or {}).get("runs")
    if rep["status"] == "optimal" and (rep.get("solver_stats") or {}).get("time_limit_reached") \
            and sp["objective"] != "survive":
        st = rep["solver_stats"]
        print(f"time limit: reached after {st.get('starts')} of {st.get('starts_planned', '?')} starts; the best "
              f"verified design so far is reported")
    if rep["status"] != "optimal" and runs is not None:
        st = rep["solver_stats"]
        print(f"solver: {st.get('starts')} of {st.get('starts_planned')} starts in {st.get('wall_time_s', 0):.3g} s "
              f"(limit {st.get('time_limit_s')} s); outcomes: "
              + (", ".join(f"{k}×{o}" for o, k in count(r["outcome"] for r in runs)) or "none"))
    if rep["gains"] is not None:
        print("gains: " + ", ".join(f"{n} = {fmt(v)}" for n, v in zip(rep["gain_names"], rep["gains"]))
              + "  [kp: rad/m, kd: rad·s/m]")
        print(f"decay rate α = {rep['decay_rate']:.6g} 1/s, minimum damping ζ = {rep['min_damping']:.4f}, "
              f"max |λ| = {rep['max_natural_frequency_rad_s']:.6g} rad/s, static sensitivity "
              f"{rep['static_sensitivity']:.4g} m/m")
        print("poles [1/s]: " + ", ".join(f"{r:.5g}{'+' if i >= 0 else '-'}{abs(i):.5g}j" for r, i in rep["poles"]))
        if rep.get("worst_vertex"):
            w = rep["worst_vertex"]
            print(f"worst uncertainty vertex #{w['index']}: α = {w['decay_rate_1_s']:.6g} 1/s, "
                  f"ζ = {w['min_damping']:.4f}")
    lim = rep.get("limits") or {}
    if lim.get("max_decay_rate_1_s"):
        frac = lim.get("fraction_of_limit")
        print(f"limit: α ≤ {lim['max_decay_rate_1_s']:.6g} 1/s ({lim['reason']})"
              + (f"; this design reaches {frac:.2%} of it" if frac else ""))
    ms = rep.get("multistart") or {}
    if ms:
        print(f"multi-start: {ms['verified']} of {ms['starts']} starts verified; {ms['reached_best_within_1e-6']} "
              f"reached the best value within 1e-6 (relative), {ms['reached_best_within_1e-3']} within 1e-3"
              + ("; stopped early: the structural limit is reached, so the optimum is global"
                 if ms.get("stopped_at_structural_limit") else ""))
    if rep.get("derivative_filter_s") is not None:
        print(f"derivative filter τ = {rep['derivative_filter_s'] * 1e3:.4g} ms (tuned; the file has "
              f"{rep.get('file_derivative_filter_s', 0) * 1e3:.4g} ms)")
    if rep.get("structure") == "pid" and rep.get("integral_gains"):
        print("structure pid: integral gains " + ", ".join(f"ki{j + 1} = {fmt(k)}" for j, k in
                                                        enumerate(rep["integral_gains"])) + " rad/(m·s)")
    surv = rep.get("survival")
    if surv:
        print("survives (worst case, each ball, both signs): " + ", ".join(
            f"{k} {survive_value(e['max_magnitude'], e['unit'])} ({e['ball']} {e['sign']}: {e['failure_mode']}, "
            f"{e['bound_by']})"
            for k, e in surv["worst"].items() if e["max_magnitude"] is not None)
            + (f" at {surv['substeps']} RK4 steps a sample" if surv.get("substeps") else ""))
        by_step = surv.get("worst_by_substeps") or {}
        if len(by_step) > 1:
            print("  worst case by integration step (RK4 steps a sample; the design is scored by the smallest): "
                  + "; ".join(f"{n}: " + ", ".join(f"{k} {survive_value(e['max_magnitude'], e['unit'])}"
                                                  for k, e in w.items()
                                                  if e["max_magnitude"] is not None)
                              for n, w in by_step.items()))
        for e in surv.get("below_spec") or []:
            print(f"  below the file's specification: {e['kind']} on {e['ball']} {e['sign']} survives only up to "
                  f"{survive_value(e['max_magnitude'], e['unit'])} (a failure at "
                  f"{survive_value(e['failing_magnitude'], e['unit'])}), under the "
                  f"{survive_value(e['spec_magnitude'], e['unit'])} of tuning.disturbances")
    st = rep.get("solver_stats") or {}
    if sp["objective"] == "survive" and "generations" in st:
        print(f"search: {st.get('evaluations')} candidates ({st.get('candidates_simulated')} simulated) in "
              f"{st.get('generations')} CMA-ES generations from {len(st.get('start_designs', []))} start designs, "
              f"{st.get('wall_time_s', 0):.3g} s" + ("; the time limit ended the search" if st.get("time_limit_reached")
                                                      else ""))
    sim = (rep.get("certificate") or {}).get("simulation")
    if sim and sim.get("ran"):
        print(f"nonlinear simulation: {'passed' if sim['passed'] else 'FAILED'} (" + (
            sim["test"] if sim.get("step_m") is None and sim.get("test") else f"rest with quantisation and a "
            f"{sim['step_m'] * 1e6:.3g} µm reference step on each ball, {sim['duration_s']} s") + ")")
    elif sim:
        print(f"nonlinear simulation: NOT RUN — {sim['reason']}")
    if rep.get("out"):
        print(f"design written to {rep['out']} ({rep.get('out_format', 'tuner-gains/2')}: the gains, the derivative "
              f"filter τ and the reference prefilter)")


def count(items) -> list[tuple[str, int]]:
    out: dict = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return list(out.items())


def _forced_line(controller: dict) -> None:
    """A controller file that FAILED its own validation says so, whatever command runs it."""
    fv = controller.get("file_validation") or {}
    if fv.get("forced"):
        print("  note: the controller file FAILED its own validation and was written FORCED: "
              + "; ".join(fv["failed_checks"]))


def print_simulate(rep: dict) -> None:
    print(f"rig {rep['rig']}: {'LEVITATED' if rep['levitated'] else 'FAILED — ' + str(rep['failure'])}"
          + ("" if rep["levitated"] else f" at t = {rep['failure_time_s']:.4f} s"))
    print(f"  controller: {rep['controller']['source']} (T = {rep['controller']['sample_time_s']:g} s); "
          f"sensor: {rep['sensor']}")
    _forced_line(rep["controller"])
    def mm(x):
        return "—" if x is None or not math.isfinite(x) else f"{x * 1e3:+.4f} mm"
    for n in rep["final_displacement_m"]:
        print(f"  {n:<8} final displacement {mm(rep['final_displacement_m'][n])} "
              f"(linear model {rep['model']}: {mm(rep['linear_final_displacement_m'][n])})")
    if rep["levitated"]:
        print(f"  settling time {rep['settling_time_s']:.4f} s; overshoot "
              + ", ".join(f"{k} {v:.1f} %" for k, v in rep["overshoot_percent"].items()))
        print(f"  angle noise (RMS over the last 20 %) {rep['angle_noise_rms_rad']:.3e} rad")
        print(rest_line(rep["rest"], "at rest (last 10 %)", ""))
    print(f"  peak angle excursion {rep['max_angle_excursion_rad']:.4g} rad, peak speed {rep['max_speed_rad_s']:.4g} "
          f"rad/s, servo saturated for {rep['servo_saturation_time_s']:.4f} s")
    if rep.get("plot"):
        print(f"plot written to {rep['plot']}")


def rest_line(rest: dict, label: str, note: str) -> str:
    """One text line of the rest figures of simulate and survive (jitter in µm, angle noise in rad)."""
    return (f"  {label}: jitter " + ", ".join(f"{n} {v * 1e6:.3g} µm" for n, v in rest["rest_jitter_m"].items())
            + f" peak-to-peak{note}; angle command {rest['angle_noise_rms_rad']:.3g} rad RMS, "
            f"{rest['angle_noise_peak_to_peak_rad']:.3g} rad peak-to-peak")


def print_validate(rep: dict) -> None:
    what = "rigs passed the file's disturbance specification" if rep.get("spec") else "trials levitated"
    print(f"rig {rep['rig']} (model {rep['model']}): {rep['levitated']} of {rep['trials']} {what} "
          f"({rep['levitated_fraction']:.1%}), seed {rep['seed']}, {rep['duration_s']} s each")
    print(f"  controller: {rep['controller']['source']} (T = {rep['controller']['sample_time_s']:g} s)")
    _forced_line(rep["controller"])
    if rep.get("spec"):
        print(f"  judged by the file's tuning.disturbances ({rep['spec']['test']}); failures on "
              f"{rep['certificate']['failed']} rigs" + (f", first: {rep['spec']['first_failures'][0]}"
                                                       if rep['spec']['first_failures'] else ""))
    c = rep.get("certificate")
    if c:
        lo, hi = c["interval"]
        print(f"  passing fraction {c['fraction']:.1%}, {c['confidence']:.0%} interval [{lo:.1%}, {hi:.1%}] "
              f"(Clopper-Pearson); " + (c["scenario"]["statement"] if c["scenario"] else
                                        f"a certificate needs every one of >= {c['rigs_for_1_percent']} rigs to "
                                        f"pass (P(fail) <= 1 % at 95 %)"))
    if rep["failures"]:
        print(("  rigs by first failure: " if rep.get("spec") else "  failures: ")
              + ", ".join(f"{k}: {v}" for k, v in rep["failures"].items()))
    w = rep["worst_trial"]
    print(f"  worst trial #{w['trial']}: {w['failure'] or 'levitated'}; masses {w['mass_kg']} kg, k "
          f"{w['force_constant_N_m2']} N·m², Δd {w['gap_compensation_m']} m, θ offset {w['theta_offset_rad']:.3g} rad")


def survive_value(x, unit):
    if x is None:
        return "—"
    return {"m": f"{x * 1e6:.3g} µm", "N": f"{x:.3g} N", "N·s": f"{x:.3g} N·s"}[unit]


def print_failing_fraction(ff: dict) -> None:
    """``survive --fraction-phases``: the integrated and the mean limit of every case (tuner.sim.fraction)."""
    if ff["status"] == "fails_at_rest":
        print("  failing fraction: not run (the design fails at rest)")
        return
    runs = f"{ff['phases']} phases" + (f" × {ff['plants']} rigs" if ff["plants"] else "")
    print(f"  failing fraction over {runs}, {ff['points']} magnitudes a case, {ff['per_octave']} an octave "
          f"({ff['trials_simulated']} trials, {ff['wall_time_s']:.1f} s); integrated limit = mean over the runs of the "
          "magnitude each survives, mean limit = mean of each run's first failure")
    print(f"  {'kind':<10}{'ball':<8}{'sign':<6}{'integrated':>12}{'± s.e.':>10}{'mean limit':>12}{'first fails':>13}"
          f"{'all fail':>11}")
    for e in ff["entries"]:
        flags = ([f"{e['censored_runs']} runs survive the whole grid"] if e["censored_runs"] else []) + (
            [f"{e['fail_at_lowest']} fail at its first magnitude"] if e["fail_at_lowest"] else [])
        print(f"  {e['kind']:<10}{e['ball']:<8}{e['sign']:<6}{survive_value(e['integrated_limit'], e['unit']):>12}"
              f"{survive_value(e['integrated_limit_standard_error'], e['unit']):>10}"
              f"{survive_value(e['mean_limit'], e['unit']):>12}{survive_value(e['onset'], e['unit']):>13}"
              f"{survive_value(e['all_fail'], e['unit']):>11}" + (f"  ({'; '.join(flags)})" if flags else ""))


def print_verify(rep: dict) -> None:
    forced = (" — but the file FAILED its own validation and was written FORCED (--allow-failed-validation): "
              + "; ".join(rep["failed_checks"])) if rep.get("forced") else ""
    if rep["ok"]:
        print(f"{rep['file']}: OK ({rep['checked']}"
              + (": give --params PARAMS to check it against the parameter file)" if rep["checked"] == "integrity only"
                 else ")") + forced)
    else:
        print(f"{rep['file']}: REFUSED ({rep['checked']}){forced}")
        print("\n".join(f"  - {r}" for r in rep["reasons"]))
    for n in rep.get("notes") or []:
        print(f"  note: {n}")


def print_survive(rep: dict) -> None:
    print(f"rig {rep['rig']}: survival envelope of {rep['controller']['source']} (tolerance {rep['tolerance']:.0%}, "
          f"disturbance at {rep['step_time_s']:g} s, {rep['duration_s']:g} s runs)")
    _forced_line(rep["controller"])
    if rep.get("status") == "fails_at_rest":
        pl = rep.get("plants")
        print("  the design fails at rest, with no disturbance (a ball lost, or more restless than the rest band)" + (
            f", on {pl['fail_at_rest']} of the {pl['count']} rigs" if pl else "")
            + ": no magnitude is survivable (not bisected)")
    print(f"  {'kind':<10}{'ball':<8}{'sign':<6}{'survives':>12}{'linear pred.':>14}  failure beyond (bound by)")
    for e in rep["envelope"]:
        print(f"  {e['kind']:<10}{e['ball']:<8}{e['sign']:<6}{survive_value(e['max_magnitude'], e['unit']):>12}"
              f"{survive_value(e.get('predicted_max_magnitude'), e['unit']):>14}  "
              f"{e['failure_mode'] or 'none found'} ({e['bound_by'] or '—'})"
              + (f" on {e['worst_plant']}" if e.get("worst_plant") else ""))
    if rep.get("plants"):
        pl = rep["plants"]
        print(f"  judged on {pl['count']} rigs: the nominal" + (f", {pl['draws']} draws from the uncertainty box "
              f"(seed {pl['seed']})" if pl["draws"] else "") + (", every vertex of the box" if pl["vertices"] else "")
              + f"; {pl['fail_at_rest']} of them fail at rest")
    print("  worst: " + "; ".join(f"{k} {survive_value(w['max_magnitude'], w['unit'])} ({w['ball']} {w['sign']})"
                                  for k, w in rep["worst"].items()))
    print(rest_line(rep["rest"], "at rest", f" (largest of {rep['rest']['rest_trials']} quantisation phases)"))
    if rep.get("failing_fraction"):
        print_failing_fraction(rep["failing_fraction"])
    print(f"  {rep['trials_simulated']} trials in {rep['rounds']} vectorised rounds "
          f"({rep['simulated_trial_seconds']:g} simulated trial-seconds), {rep['wall_time_s']:.1f} s")
    if rep.get("plot"):
        print(f"plot written to {rep['plot']}")
