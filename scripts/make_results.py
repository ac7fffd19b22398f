"""Regenerate everything in ``results/``: ``python -m tuner.results [--out results]``.

Each artefact is text (JSON, Markdown) or a PNG; the JSON files are checked by
``tests/test_results.py``, so a change that moves a committed number fails CI
until the results are regenerated and committed.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from .plant import linearise, operating_point
from .rig import Ball, Magnet, Rig, load_rig
from .stability import Gains, analyse, closed_loop_basis, n2_ideal_conditions

__all__ = ["coefficients", "published_audit", "paper_audit", "place_by_basis", "main"]

ROOT = Path(__file__).resolve().parents[1]
PRINTED = {"a21": 4782.8, "a43": 5427.1, "b1": 23.9, "b2": 23.3}
PUBLISHED = (-91745.97, -1326.62, 117989.58, 1601.62)
UNIT_READINGS = {  # factor that converts the printed number to rad/m (kp) and rad·s/m (kd)
    "rad/m (SI)": 1.0,
    "deg/m (angle in degrees)": math.pi / 180,
    "rad/mm (displacement in millimetres)": 1e3,
    "deg/mm (degrees and millimetres)": math.pi / 180 * 1e3,
}


def _r(x, nd=10):
    return float(f"{float(x):.{nd}g}")


def coefficients(rig: Rig) -> dict:
    """Printed a21, a43, b1, b2 beside the values at the stated gaps and at the true equilibrium."""
    out = {"printed": PRINTED, "units": {"a": "1/s^2", "b": "m/(s^2*rad)", "gap": "m"}}
    for at in ("stated", "equilibrium"):
        lin = linearise(operating_point(rig, at))
        out[at] = {"a21": _r(lin.a[0]), "a43": _r(lin.a[1]), "b1": _r(lin.b[0]), "b2": _r(lin.b[1]),
                   "gaps_m": [_r(x) for x in lin.op.gaps_m]}
    op = operating_point(rig, "stated")
    out["equilibrium_mismatch"] = {b.name: _r(m) for b, m in zip(rig.balls, op.equilibrium_mismatch)}
    out["equilibrium_gaps_m"] = {b.name: _r(d) for b, d in zip(rig.balls, op.equilibrium_gaps_m)}
    return out


def published_audit(rig: Rig) -> dict:
    """The published gains under every model, operating point and unit reading, with poles."""
    rows = []
    for reading, f in UNIT_READINGS.items():
        g = Gains.from_vector(np.array(PUBLISHED) * f)
        for at in ("stated", "equilibrium"):
            lin = linearise(operating_point(rig, at))
            for model in ("ideal", "servo", "full"):
                rep = analyse(lin, g, model)
                rows.append({"reading": reading, "at": at, "model": model, "stable": rep.stable,
                             "eigenvalues_agree": rep.stable == rep.eig_stable,
                             "spectral_abscissa_1_s": _r(rep.spectral_abscissa, 8),
                             "failed_conditions": [c.name for c in rep.conditions if not c.ok],
                             "poles_1_s": [[_r(p.real, 8), _r(p.imag, 8)] for p in rep.poles]})
    lin = linearise(operating_point(rig, "stated"))
    a1, a2 = lin.a
    b1, b2 = lin.b
    kp1, kd1, kp2, kd2 = PUBLISHED
    need = a1 * b2 / (a2 * b1)
    closed = [{"name": c.name, "ok": c.ok, "meaning": c.meaning} for c in n2_ideal_conditions(lin, Gains.from_vector(PUBLISHED))]
    return {
        "gains": dict(zip(("kp1", "kd1", "kp2", "kd2"), PUBLISHED)),
        "rows": rows,
        "any_stable": any(r["stable"] for r in rows),
        "ratio_test_at_stated": {
            "required_min_of_abs_kd1_over_kd2": _r(need), "abs_kd1_over_kd2": _r(abs(kd1) / kd2),
            "required_min_of_abs_kp1_over_kp2_for_large_gains": _r(need), "abs_kp1_over_kp2": _r(abs(kp1) / kp2),
            "note": "both conditions are homogeneous in the gains, so no uniform change of units can satisfy them",
        },
        "closed_form_conditions_stated_ideal": closed,
        "printed_eq31_satisfied": bool(_printed_31(lin.a, lin.b, np.array([PUBLISHED]))[0]),
    }


# ---------------------------------------------------------------- printed statements of section 4
def _printed(a, b, K):
    """Truth of each printed inequality (26)–(30) for gain rows K = [kp1, kd1, kp2, kd2]."""
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    return {
        "eq26": (-b2 * kd2 < b1 * kd1) & (b1 * kd1 < -(a21 / a43) * b2 * kd2),
        "eq27": (a21 + a43 - b2 * kp2 < b1 * kp1) & (b1 * kp1 < a21 + (a21 / a43) * b2 * kp2),
        "eq28": (a21 + a43 - b1 * kp1 < b2 * kp2) & (b2 * kp2 < a43 - (a43 / a21) * b1 * kp1),
        "eq29": b1 * kd1 * a43 + b2 * kd2 * a21 > 0,
        "eq30": (a21 - a43) * b1 * b2 * ((a21 - a43) * kd1 * kd2 + (b1 * kd1 + b2 * kd2) * (kd1 * kp2 - kd2 * kp1)) > 0,
        "derived_kp1_bound": kp1 < -a21 / (b2 * (a43 / a21 - 1)),
        "derived_kp2_bound": kp2 > a43 / (b2 * (a21 / a43 + 1)),
        "derived_kd1kp2_minus_kd2kp1_positive": kd1 * kp2 - kd2 * kp1 > 0,
    }


def _printed_31(a, b, K):
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    return (kp1 < 0) & (kp2 > 0) & (kd1 < 0) & (kd2 > 0) & (kd2 > -b1 * a43 * kd1 / (b2 * a21)) & (kp1 / kd1 < kp2 / kd2)


def _printed_32(a, b, K):
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    return (kp1 > 0) & (kp2 < 0) & (kd1 > 0) & (kd2 < 0) & (kd2 > -b1 * a43 * kd1 / (b2 * a21)) & (kp1 / kd1 > kp2 / kd2)


def place_by_basis(basis, poles) -> np.ndarray:
    """Gains giving the closed-loop poles ``poles`` (ideal model): solve the affine map p0 + K Q = Π(s − λ)."""
    target = np.real(np.poly(poles))
    return np.linalg.solve(basis.Q[:, 1:].T, (target - basis.p0)[1:])


def _random_rig(rng) -> Rig:
    th = math.radians(rng.uniform(15, 75))
    balls = []
    for j in range(2):
        m, dd, d = rng.uniform(0.02, 0.3), rng.uniform(0.5e-3, 3e-3), rng.uniform(0.5e-3, 3e-3)
        # stated gap off the equilibrium by up to ±10 %, as in the paper: b1 ≠ b2 at the stated gaps
        balls.append(Ball(f"b{j}", m, m * 9.81 * (dd + d) ** 2 / math.sin(th) ** 2, dd, d * rng.uniform(0.9, 1.1)))
    return Rig(name="random", balls=tuple(balls), magnet=Magnet(th))


def paper_audit(n_rigs: int = 400, per_rig: int = 60, seed: int = 2018) -> dict:
    """Check every printed statement of section 4 against the Hurwitz verdict over random rigs.

    For each rig (N = 2, ideal actuator, no damping, linearised at stated gaps
    within ±10 % of its equilibrium, as the paper does, so that b1 ≠ b2):
    ``per_rig`` stabilising gain sets by pole placement (real or complex poles
    with random decay) and ``per_rig`` random gain sets of the rig's scale.
    A printed inequality is *necessary* if it holds at every stabilising sample,
    *sufficient* if every sample that satisfies it is stable.
    """
    from .stability import classify

    rng = np.random.default_rng(seed)
    names = list(_printed(np.array([1.0, 2.0]), np.ones(2), np.zeros((1, 4))).keys()) + ["eq31_or_eq32_as_printed"]
    stats = {n: {"violated_by_stable": 0, "satisfied_by_unstable": 0, "satisfied": 0} for n in names}
    stable_total = unstable_total = 0
    sign_mass_fail = sign_gap_fail = rigs_mass_rule = 0
    for _ in range(n_rigs):
        rig = _random_rig(rng)
        lin = linearise(operating_point(rig, "stated"))
        basis = closed_loop_basis(lin, "ideal")
        w = math.sqrt(float(np.max(lin.a)))
        Ks = []
        for _k in range(per_rig):
            re = -w * rng.uniform(0.2, 3.0, 2)
            im = w * rng.uniform(0, 2.0, 2) * (rng.random(2) < 0.5)
            poles = np.concatenate([re + 1j * im, re - 1j * im])
            Ks.append(place_by_basis(basis, poles))
        Kst = np.array(Ks)
        a, b = lin.a, lin.b
        Kr = np.column_stack([rng.normal(0, 3 * w * w / b[0], per_rig), rng.normal(0, 3 * w / b[0], per_rig),
                              rng.normal(0, 3 * w * w / b[1], per_rig), rng.normal(0, 3 * w / b[1], per_rig)])
        K = np.vstack([Kst, Kr])
        st = classify(basis, K)
        stable_total += int(st.sum())
        unstable_total += int((~st).sum())
        with np.errstate(divide="ignore", invalid="ignore"):
            truth = _printed(a, b, K)
            truth["eq31_or_eq32_as_printed"] = np.where(a[0] < a[1], _printed_31(a, b, K), _printed_32(a, b, K))
        for n, t in truth.items():
            if n.startswith("derived") and not a[0] < a[1]:
                continue          # the paper derives these steps for a21 < a43 only
            stats[n]["violated_by_stable"] += int((st & ~t).sum())
            stats[n]["satisfied_by_unstable"] += int((~st & t).sum())
            stats[n]["satisfied"] += int(t.sum())
        # conclusion: "the smaller ball's gains are negative"
        light = int(np.argmin([bb.mass_kg for bb in rig.balls]))
        small_a = int(np.argmin(a))
        Kok = K[st]
        if len(Kok):
            rigs_mass_rule += 1
            neg = lambda j: np.all((Kok[:, 2 * j] < 0) & (Kok[:, 2 * j + 1] < 0))  # noqa: E731
            sign_mass_fail += int(not neg(light))
            sign_gap_fail += int(not neg(small_a))
    for n, s in stats.items():
        s["necessary"] = s["violated_by_stable"] == 0
        s["sufficient"] = s["satisfied_by_unstable"] == 0
    return {"seed": seed, "rigs": n_rigs, "samples_per_rig": 2 * per_rig, "stable_samples": stable_total,
            "unstable_samples": unstable_total, "statements": stats,
            "sign_rule": {"rigs": rigs_mass_rule,
                          "lighter_ball_negative_fails_on_rigs": sign_mass_fail,
                          "smaller_a_ball_negative_fails_on_rigs": sign_gap_fail}}


def _md_coefficients(c: dict) -> str:
    rows = ["| coefficient | printed | at stated gaps | at true equilibrium |", "|---|---|---|---|"]
    for k in ("a21", "a43", "b1", "b2"):
        rows.append(f"| {k} | {c['printed'][k]} | {c['stated'][k]:.6g} | {c['equilibrium'][k]:.6g} |")
    mm = ", ".join(f"{n}: {v * 100:+.3f} %" for n, v in c["equilibrium_mismatch"].items())
    eq = ", ".join(f"{n}: {v * 1e3:.4f} mm" for n, v in c["equilibrium_gaps_m"].items())
    return "\n".join([
        "# sun2018: linear coefficients", "",
        "Produced by `python -m tuner.results` (also: `tuner model problems/sun2018.yaml --at stated --json`).", "",
        *rows, "",
        "a in 1/s², b in m/(s²·rad). The printed values are reproduced to their printed precision at the",
        "stated gaps (2.2 mm, 1.8 mm), which is where the paper linearised.", "",
        f"The stated gaps are not an equilibrium: lift − weight at the stated gaps, relative to the weight: {mm}.",
        f"The true equilibrium gaps at θ0 = 40° are {eq}. There b1 = b2 = 2g·cot θ0 exactly and",
        "a_j = 2g/(Δd_j + d_j); the printed b1 ≠ b2 is an artefact of the off-equilibrium gaps.", ""])


def _md_published(p: dict) -> str:
    lines = ["# sun2018: audit of the published gains", "",
             "kp1 = −91 745.97, kd1 = −1 326.62, kp2 = 117 989.58, kd2 = 1 601.62 (section 5.2). "
             "Produced by `python -m tuner.results`; poles in `published-gains.json`.", "",
             "| unit reading | at | model | stable | spectral abscissa [1/s] | failed conditions |", "|---|---|---|---|---|---|"]
    for r in p["rows"]:
        lines.append(f"| {r['reading']} | {r['at']} | {r['model']} | {'yes' if r['stable'] else '**no**'} | "
                     f"{r['spectral_abscissa_1_s']:.5g} | {', '.join(r['failed_conditions'])} |")
    rt = p["ratio_test_at_stated"]
    lines += ["", "**Finding: the published gains do not stabilise the paper's own linear model under any of these",
              "readings, with or without the servo loop, at the stated gaps or at the true equilibrium.** The",
              "eigenvalues agree with the Hurwitz verdict in every row (a real pole near +40 1/s in SI).", "",
              "Why no choice of units can help: two of the exact conditions are homogeneous in the gains.",
              f"With the ideal actuator at the stated gaps, stability needs |kd1|/kd2 > a21·b2/(a43·b1) = "
              f"{rt['required_min_of_abs_kd1_over_kd2']:.4f} (coefficient of s positive) and, for gains this large,",
              f"|kp1|/kp2 > the same {rt['required_min_of_abs_kp1_over_kp2_for_large_gains']:.4f} (constant "
              f"coefficient positive). The published ratios are |kd1|/kd2 = {rt['abs_kd1_over_kd2']:.4f} and "
              f"|kp1|/kp2 = {rt['abs_kp1_over_kp2']:.4f}.", "",
              f"The published gains do satisfy the paper's printed condition set (31): {p['printed_eq31_satisfied']}. "
              "The printed (29) has the wrong sign (see `paper-audit.md`): it asks for kd2 > 1544.6 where",
              "stability needs kd2 < 1544.6 at kd1 = −1326.62 — the published kd2 = 1601.62 sits on the wrong side.",
              "The section-5.2 claim that the gains satisfy (32) is also inconsistent: with a21 < a43 the",
              "applicable set is (31).", "",
              "The rig did levitate in the experiment, so the printed gains cannot be the ones that ran in SI",
              "units on this model: a different scaling per ball or per term, a sign convention on the sensor",
              "that the paper does not state, or a transcription error are all possible; the paper does not say.", ""]
    return "\n".join(lines)


def _md_audit(a: dict) -> str:
    st = a["statements"]

    def row(key, label, printed_text, verdict):
        s = st[key]
        return (f"| {label} | {printed_text} | {'yes' if s['necessary'] else 'no'} ({s['violated_by_stable']}) | "
                f"{'yes' if s['sufficient'] else 'no'} ({s['satisfied_by_unstable']}) | {verdict} |")
    sr = a["sign_rule"]
    return "\n".join([
        "# Audit of the paper's printed formulas", "",
        "Produced by `python -m tuner.results`. Symbolic checks live in `tests/test_stability.py` and",
        "`tests/test_plant.py` (sympy, CasADi AD); the numeric check below uses "
        "(linearised, like the paper, at stated gaps within ±10 % of the equilibrium, so b1 ≠ b2) "
        f"{a['rigs']} random two-ball rigs (seed {a['seed']}), each with {a['samples_per_rig'] // 2} stabilising gain sets "
        f"(pole placement) and {a['samples_per_rig'] // 2} random ones: {a['stable_samples']} stable and "
        f"{a['unstable_samples']} unstable samples, classified by the Hurwitz test (which agrees with eigenvalues;",
        "see the tests).", "",
        "## Model (section 3)", "",
        "| item | printed | verdict |", "|---|---|---|",
        "| eq. (12) lift | F = k sin²θ/(Δd + Σd_j)² | the circuit of eqs. (3), (7), (11) does put both gaps in series "
        "(Σd = d1 + d2), but the printed a21, a43 use each ball's own gap; `tuner` uses the per-ball law, which "
        "reproduces the printed numbers |",
        "| eq. (5) arc permeance | μ0 α_r φ / ((r + l_g)/r) | missing logarithm: the concentric-gap permeance is "
        "μ0 α_r φ / ln((r + l_g)/r) (default in `tuner`; `arc_permeance: printed` keeps the print) |",
        "| eq. (10) gap energy | Φ²/Λ | the energy of a linear gap is Φ²/(2Λ); eq. (11) is the gap derivative of the "
        "printed (10) (checked with CasADi), so the printed K is twice the textbook value |",
        "| eq. (15)–(16) | −2k sin²θ0/(…)³ Δz | correct for Δz = change of *gap*; with z up-positive (the paper's own "
        "convention) the sign is +, as the printed positive a21 = k_m1/m1 implies |",
        "| eq. (18) | a22 = c1/m1 | sign: damping enters as −c_j ż_j, so a22 = −c1/m1 |",
        "| eq. (20) det P_c | ((a43 − a21)² + (a21 a44 + a22 a43)(a44 − a22)) b1² b2² | holds only when a22 = a44 "
        "(equal damping ratios c/m, e.g. c = 0 as the paper assumes). Correct: ((a43 − a21)² + (a22 − a44)(a21 a44 − "
        "a22 a43)) b1² b2² |",
        "| §3.3 claim | controllable when a21 ≠ a43 and a22 ≠ a44 | with c = 0 the condition is a21 ≠ a43 alone; "
        "a22 ≠ a44 is neither needed nor sufficient |",
        "| §5.2 a21, a43, b1, b2 | 4782.8, 5427.1, 23.9, 23.3 | reproduced at the stated gaps; see `coefficients.md` |",
        "", "## Closed loop (section 4), N = 2, ideal actuator, c = 0", "",
        "| item | printed | verdict |", "|---|---|---|",
        "| eq. (23) a3, a2, a1 | b1kd1 + b2kd2; −a21 − a43 + b1kp1 + b2kp2; −a43b1kd1 − a21b2kd2 | hold (sympy) |",
        "| eq. (23) a0 | a21a43 − a43b1kp1 + a21b2kp2 | **sign error**: a0 = a21a43 − a43b1kp1 − a21b2kp2 |",
        "| eq. (24) a2a3 − a1 | as printed | holds (sympy) |",
        "| eq. (25) a1(a2a3 − a1) − a0a3² | as printed | holds (sympy, with the correct a0) |",
        "", "Each printed inequality against the exact verdict. *Necessary*: holds at every stable sample (count of "
        "stable samples that violate it). *Sufficient*: every sample satisfying it is stable (count of unstable "
        "samples that satisfy it).", "",
        "| statement | printed | necessary | sufficient | verdict |", "|---|---|---|---|---|",
        row("eq26", "(26)", "−b2kd2 < b1kd1 < −(a21/a43) b2kd2", "correct (it is a3 > 0 and a1 > 0)"),
        row("eq27", "(27)", "a21 + a43 − b2kp2 < b1kp1 < a21 + (a21/a43) b2kp2",
            "upper bound wrong (inherits the a0 sign error): b1kp1 < a21 − (a21/a43) b2kp2"),
        row("eq28", "(28)", "a21 + a43 − b1kp1 < b2kp2 < a43 − (a43/a21) b1kp1", "correct (a2 > 0 and a0 > 0)"),
        row("eq29", "(29)", "b1kd1a43 + b2kd2a21 > 0", "**wrong sign**: a1 > 0 means b1kd1a43 + b2kd2a21 < 0"),
        row("eq30", "(30)", "(a21 − a43) b1b2((a21 − a43)kd1kd2 + (b1kd1 + b2kd2)(kd1kp2 − kd2kp1)) > 0",
            "correct (it is Δ3 > 0)"),
        row("derived_kp1_bound", "§4 step", "kp1 < −a21/(b2(a43/a21 − 1))",
            "the derivation gives b1, not b2: kp1 < −a21²/(b1(a43 − a21)) (a21 < a43); the slip is harmless at a "
            "true equilibrium (b1 = b2) and no stable sample here violated the printed form"),
        row("derived_kp2_bound", "§4 step", "kp2 > a43/(b2(a21/a43 + 1))",
            "derived from the wrong (27); it is implied by the tight bound kp2 > a43²/(b2(a43 − a21)), "
            "so it is a true but loose necessary condition"),
        row("derived_kd1kp2_minus_kd2kp1_positive", "§4 step", "kd1kp2 − kd2kp1 > 0",
            "wrong sign (a21 < a43): Δ3 > 0 forces kd1kp2 − kd2kp1 < 0; dividing by kd1kd2 < 0 then gives "
            "the printed kp1/kd1 < kp2/kd2, which is right"),
        row("eq31_or_eq32_as_printed", "(31)/(32)", "signs, kd2 > −b1a43kd1/(b2a21), ratio of kp/kd",
            "neither necessary nor sufficient: the kd2 bound comes from the wrong (29) and points the wrong way; "
            "the correct closed form is in `tuner.stability.n2_ideal_conditions`"),
        "", "Counts for (26)–(30) and (31)/(32) are over rigs of both orderings (a21 < a43 and a21 > a43; (31) applies to "
        "the first, (32) to the second); the intermediate steps, which the paper derives for a21 < a43, only over those "
        "rigs. Every statement is evaluated exactly as printed.",
        "", "## Conclusion: \"the smaller ball's gains are negative\"", "",
        f"Over the {sr['rigs']} random rigs, the lighter ball's kp and kd were *not* both negative at every stabilising "
        f"sample on {sr['lighter_ball_negative_fails_on_rigs']} rigs; the rule \"the ball with the smaller a_j has "
        f"negative kp and kd\" failed on {sr['smaller_a_ball_negative_fails_on_rigs']}.", "",
        "The sign is set by a_j, not by the mass. At a true equilibrium a_j = 2g/(Δd_j + d_j), so the ball that hangs",
        "with the larger effective gap needs the negative gains; and because Δd_j + d_j = sin θ0·sqrt(k_j/(m_j g)),",
        "that is the ball with the larger k_j/m_j — whatever θ0. On the paper's rig the small ball has",
        "k1/m1 = 4.29e−4 > k2/m2 = 3.06e−4 N·m²/kg, so the paper's observation is right for that rig, for this reason.",
        "Corrected statement: *the ball with the smaller a_j (larger equilibrium gap, larger k_j/m_j) gets negative",
        "kp and kd; with equal a_j no gains stabilise.*", ""])


TUNED_DESIGNS = {  # name → problem overrides (true equilibrium); inf removes the file's S bound
    "decay-zeta0.5": dict(model="servo", objective="decay", min_damping=0.5, max_static_sensitivity=math.inf),
    "decay-zeta0.7": dict(model="servo", objective="decay", min_damping=0.7, max_static_sensitivity=math.inf),
    "robust-zeta0.2": dict(model="servo", objective="robust", min_damping=0.2, max_static_sensitivity=math.inf),
    "robust-zeta0.5": dict(model="servo", objective="robust", min_damping=0.5, max_static_sensitivity=math.inf),
    "sensitivity-14.72-zeta0.5": dict(model="servo", objective="decay", min_damping=0.5,
                                      max_static_sensitivity=14.72),
    "damping-decay20": dict(model="servo", objective="damping", min_decay=20.0, max_static_sensitivity=math.inf),
    "full-default": dict(),        # the file's tuning section: full model, ζ ≥ 0.3, S ≤ 50
    "margin-full": dict(objective="margin"),   # max disk margin, same model and constraints
    "radius-full": dict(objective="radius", min_damping=0.05, max_static_sensitivity=math.inf),
    # a model study: full state feedback inside |λ| ≤ 200 rad/s, whose optimum is a quadruple pole at −200
    "ideal-zeta0.7-wmax200": dict(model="ideal", objective="decay", min_damping=0.7, max_natural_frequency=200.0,
                                  max_static_sensitivity=math.inf),
}


def tuning_results(rig: Rig, starts: int = 24) -> dict:
    """The tuned designs on the servo model, each verified; infeasible specs are kept with their reason."""
    from .tuning import problem_from_rig, tune
    from .tuning.problem import metrics

    from .simulate import validate_design

    out = {"at": "equilibrium", "starts": starts, "designs": {}}
    for name, kw in TUNED_DESIGNS.items():
        res = tune(problem_from_rig(rig, starts=starts, **kw), simulate=False)
        j = res.to_json()
        keep = {k: j[k] for k in ("status", "reason", "spec", "gains", "decay_rate", "min_damping",
                                  "max_natural_frequency_rad_s", "static_sensitivity", "poles", "worst_vertex",
                                  "limits", "multistart")}
        keep["multistart"] = {k: v for k, v in (j["multistart"] or {}).items() if k != "values"}
        keep["wall_time_s"] = round(float(res.solver_stats.get("wall_time_s", 0.0)), 2)
        keep["formulation"] = res.solver_stats.get("formulation")
        if "lmi" in res.certificate:
            keep["lmi_alpha_certified_1_s"] = res.certificate["lmi"].get("alpha_certified_1_s")
        if res.ok:
            v = validate_design(rig, res.gains)
            keep["simulation"] = {"passed": v["passed"], "failures": v["failures"]}
        out["designs"][name] = keep
    lin = linearise(operating_point(rig, "equilibrium"))
    m = metrics(lin, Gains.from_vector(PUBLISHED), "servo")
    out["published"] = {"gains": list(PUBLISHED), "decay_rate": m["decay_rate_1_s"], "min_damping": m["min_damping"],
                        "static_sensitivity": m["static_sensitivity"], "stable": m["decay_rate_1_s"] > 0}
    return out


def _md_tuning(t: dict) -> str:
    lines = ["# sun2018: tuned designs (true equilibrium)", "",
             f"Produced by `python -m tuner.results` ({t['starts']} starts each; `tuner tune problems/sun2018.yaml "
             "--objective … --min-damping …` gives the same). Gains in rad/m and rad·s/m (kp1, kd1, kp2, kd2); "
             "α = decay rate (−max Re λ) in 1/s; ζ = minimum damping ratio; S = largest steady-state ball "
             "displacement per metre of sensor offset on any ball.", "",
             "The last column is the nonlinear check `tuner tune` runs (rest with 2 µm quantisation, a 2 µm "
             "reference step on each ball, `tuner.simulate.validate_design`).", "",
             "| design | model | status | kp1 | kd1 | kp2 | kd2 | α [1/s] | ζ | S [m/m] | best reached / starts | "
             "nonlinear check |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in t["designs"].items():
        if d["gains"]:
            g = d["gains"]
            ms = d["multistart"]
            sim = d.get("simulation", {})
            simtxt = "passed" if sim.get("passed") else "**fails**: " + "; ".join(sim.get("failures", []))
            lines.append(f"| {name} | {d['spec']['model']} | {d['status']} | {g[0]:.6g} | {g[1]:.6g} | {g[2]:.6g} | "
                         f"{g[3]:.6g} | {d['decay_rate']:.6g} | {d['min_damping']:.4f} | "
                         f"{d['static_sensitivity']:.4g} | {ms.get('reached_best_within_1e-6')} / {ms.get('starts')} | "
                         f"{simtxt} |")
        else:
            lines.append(f"| {name} | {d['spec']['model']} | **{d['status']}** | — | — | — | — | — | — | — | — | "
                         f"{d['reason']} |")
    pb = t["published"]
    lines.append(f"| published | servo | {'stable' if pb['stable'] else '**unstable**'} | " +
                 " | ".join(f"{x:.6g}" for x in pb["gains"]) + f" | {pb['decay_rate']:.4g} | {pb['min_damping']:.3f} |"
                 f" {pb['static_sensitivity']:.4g} | — | — |")
    d5 = t["designs"]["decay-zeta0.5"]
    lim = d5["limits"]["max_decay_rate_1_s"]
    lines += ["", "## What the numbers say", "",
              f"- **Limit of the configuration.** With the servo loop the s⁵ coefficient of the closed-loop "
              f"polynomial is kd3/J = 460.3 1/s whatever the gains, so the six poles always sum to −460.3 1/s and "
              f"α ≤ 460.3/6 = {lim:.4f} 1/s. The ζ ≥ 0.5 design reaches it to {(lim - d5['decay_rate']) / lim:.1e} "
              f"(relative): all six poles have Re λ ≈ {d5['poles'][0][0]:.4f} 1/s and ζ = {d5['min_damping']:.4f} is "
              "not active, and the bound proves it global. The factored NLP lands on a limit design whose three pole "
              "pairs nearly coincide (a triple pair), and the eigenvalues of a triple root are accurate to about "
              "ε^(1/3) only: that, not the optimiser, is the gap. The set of limit designs is larger (the Routh "
              "formulation, `--formulation routh`, finds one with three distinct pairs at 76.7196 1/s).",
              f"- **How the optima are found.** Each design is a multi-start IPOPT solve of the factored NLP "
              "(`tuner/tuning/factor_backend.py`): gains and the real quadratic factors of every plant's closed-loop "
              "polynomial are the variables, the factorisation is an equality constraint and the D-region Hurwitz "
              "conditions hold factor by factor. The ζ ≥ 0.7 optimum is a double complex pair at the corner of the "
              f"sector and the decay line (poles {_pole_text(t['designs']['decay-zeta0.7'])}): a point where the "
              "Routh entries of the whole polynomial vanish to high order, but a regular point of the factored "
              "problem. Column 'best reached / starts' counts starts within 1e-6 of the best.",
              "- The damping requirement is what costs decay: ζ ≥ 0.7 leaves α = "
              f"{t['designs']['decay-zeta0.7']['decay_rate']:.4g} 1/s, and with α ≥ 20 1/s the best damping is ζ = "
              f"{t['designs']['damping-decay20']['min_damping']:.4f}: ζ = 0.7 is close to the most this servo allows.",
              "- **Robustness.** Over the file's uncertainty box (k_j ±5 %, m_j ±1 %, θ0 ±1 %: 8 vertices in "
              "k_j/m_j and θ0, the only directions that move the linear model at equilibrium) ζ ≥ 0.5 on every vertex "
              "is infeasible (the reason in the table gives the best worst-case damping the starts reached); "
              "ζ ≥ 0.2 is feasible, with the worst-vertex decay rate in `tuning.json`. The vertex conditions are "
              "necessary for robust stability of the box; `tests/test_tuning.py` re-checks them by eigenvalues.",
              "- **Static sensitivity is large on this rig**: a sensor offset on one ball moves the balls by about "
              f"{d5['static_sensitivity']:.0f}× the offset at rest (one input cannot hold both balls where told; "
              "the two balls are nearly alike, a1 ≈ a2). Bounding it below the decay-optimal value costs decay "
              "(see the sensitivity design); with ζ ≥ 0.7 the feasible set is so thin that S ≈ 213 everywhere on it.",
              "- **The nonlinear check decides.** Every servo-model design above is stable by eigenvalues, but with "
              "the sensor's 2 µm quantisation its derivative term (kd·2 µm/(τ + T) per step) kicks the servo into its "
              "speed limit and a ball is lost; the `full` model (filter τ = 5 ms, sampling delay as Padé) with "
              "S ≤ 50 gives the design that survives (`full-default`, what `tuner tune problems/sun2018.yaml` "
              "returns). See `simulation.md`.",
              "- The published gains are unstable on this model (see `published-gains.md`).", ""]
    di = t["designs"].get("ideal-zeta0.7-wmax200")
    if di and di["gains"]:
        lines[-1:-1] = [f"- **A degenerate optimum (model study).** With the ideal actuator, ζ ≥ 0.7 and |λ| ≤ 200 "
                        "rad/s, the bound α ≤ ω_max = 200 1/s is attained only by a quadruple real pole at −200. The "
                        f"factored NLP reaches α = {di['decay_rate']:.3f} 1/s "
                        f"({100 * di['decay_rate'] / di['spec']['max_natural_frequency_rad_s']:.3f} % of the "
                        "bound): a quadruple pole moves by ε^(1/4) under a coefficient error ε, so the solver caps α "
                        "just below the NLP optimum until the eigenvalues verify. The LMI synthesis (common Lyapunov matrix, "
                        f"conservative) certifies {di.get('lmi_alpha_certified_1_s') or float('nan'):.1f} 1/s, and the "
                        "Routh barrier continuation (`--formulation routh`) gets about 160 1/s."]
    return "\n".join(lines)


def _pole_text(d: dict) -> str:
    poles = sorted({(round(re, 3), round(abs(im), 3)) for re, im in d["poles"]})
    return ", ".join(f"{re:g} ± {im:g}j" for re, im in poles)


def simulation_results(out: Path, plots: bool = True, starts: int = 12) -> dict:
    """Section 5.2 reproduced in simulation, the derivative-filter study and Monte Carlo validation."""
    from dataclasses import replace as _replace

    from .simulate import Step, controller_config, linear_final_displacement, monte_carlo, simulate
    from .tuning import problem_from_rig, tune

    res: dict = {"experiments": {}, "filter_study": [], "monte_carlo": {}}
    for name in ("sun2018", "sun2018-swapped"):
        rig = load_rig(ROOT / "problems" / f"{name}.yaml")
        design = tune(problem_from_rig(rig, starts=starts))
        if not design.ok:
            res["experiments"][name] = {"status": design.status, "reason": design.reason}
            continue
        g = design.gains
        lin = linearise(operating_point(rig))
        rows = []
        for kind in ("reference", "sensor"):
            for value in (2e-6, 6e-5):
                for j, ball in enumerate(rig.ball_names):
                    st = [Step(kind, j, value, 0.1)]
                    r = simulate(rig, controller_config(rig, g), steps=st, duration_s=1.0)
                    pred = linear_final_displacement(lin, g, st)
                    rows.append({"kind": kind, "ball": ball, "value_m": value, "levitated": bool(r.levitated[0]),
                                 "failure": r.failure[0],
                                 "final_displacement_m": dict(zip(rig.ball_names, map(float, r.final_displacement_m[0]))),
                                 "linear_final_displacement_m": dict(zip(rig.ball_names, map(float, pred))),
                                 "directions": {b: ("up" if x > 0 else "down") for b, x in zip(rig.ball_names, pred)}})
                    if plots and kind == "reference":
                        from .plots import plot_time_response
                        plot_time_response(rig, r, controller_config(rig, g),
                                           out / f"step-{name}-{ball}-{value * 1e6:.0f}um.png",
                                           title=f"+{value * 1e6:.0f} µm reference step on the {ball} ball")
        res["experiments"][name] = {"gains": [float(x) for x in g.vector], "static_sensitivity":
                                    design.metrics["static_sensitivity"], "rows": rows}
    rig = load_rig(ROOT / "problems" / "sun2018.yaml")
    servo = tune(problem_from_rig(rig, model="servo", objective="decay", min_damping=0.5, starts=2,
                                  max_static_sensitivity=math.inf), simulate=False)
    full = Gains.from_vector(res["experiments"]["sun2018"]["gains"])
    for label, g in (("servo decay ζ≥0.5", servo.gains), ("full default", full)):
        for tau in (5e-4, 2e-3, 5e-3):
            rr = rig.replace(controller=_replace(rig.controller, derivative_filter_s=tau))
            r = simulate(rr, controller_config(rr, g), duration_s=1.0)
            lin_t = linearise(operating_point(rr))
            stable = analyse(lin_t, g, "full").stable
            res["filter_study"].append({"design": label, "tau_s": tau, "linear_full_model_stable": stable,
                                        "levitated_at_rest_with_quantisation": bool(r.levitated[0]),
                                        "failure": r.failure[0]})
    for label, unc in (("file box (m ±1 %, k ±5 %, Δd ±5 %, θ0 ±1 %)", rig.uncertainty),
                       ("tight box (m ±0.1 %, k ±0.2 %, Δd ±0.5 %, θ0 ±0.05 %)",
                        _replace(rig.uncertainty, mass_rel=0.001, force_constant_rel=0.002, gap_compensation_rel=0.005,
                                 theta0_rel=0.0005))):
        res["monte_carlo"][label] = monte_carlo(rig.replace(uncertainty=unc), controller_config(rig, full), 1000,
                                                seed=2018, duration_s=1.0)
    return res


def _md_simulation(s: dict) -> str:
    L = ["# sun2018: nonlinear simulation and the experiments of section 5.2", "",
         "Produced by `python -m tuner.results`. Each rig gets the design of its own file's tuning section "
         "(`tuner tune problems/<rig>.yaml`: full model, ζ ≥ 0.3, static sensitivity ≤ 50), then a step at "
         "t = 0.1 s, 1 s simulated, 2 µm quantisation. Displacements up-positive, in mm.", ""]
    for name, e in s["experiments"].items():
        if "rows" not in e:
            L += [f"## {name}: no design ({e['status']}: {e['reason']})", ""]
            continue
        L += [f"## {name} (gains {', '.join(f'{x:.5g}' for x in e['gains'])}; S = {e['static_sensitivity']:.3g})", "",
              "| step | on | size | outcome | final displacement (sim) | linear model | direction of both balls |",
              "|---|---|---|---|---|---|---|"]
        for r in e["rows"]:
            fin = ", ".join(f"{b} {v * 1e3:+.4f}" for b, v in r["final_displacement_m"].items()) if r["levitated"] else "—"
            lin = ", ".join(f"{b} {v * 1e3:+.4f}" for b, v in r["linear_final_displacement_m"].items())
            L.append(f"| {r['kind']} | {r['ball']} | {r['value_m'] * 1e6:.0f} µm | "
                     f"{'levitated' if r['levitated'] else '**' + str(r['failure']) + '**'} | {fin} | {lin} | "
                     f"{', '.join(f'{b} {d}' for b, d in r['directions'].items())} |")
        L.append("")
    L += ["## Against the paper", "",
          "- **Both balls always move the same way.** At rest a_j z_j + b_j u = 0 gives z_1/z_2 = "
          "(b1/a1)/(b2/a2) > 0 for any gains: one angle moves both balls in the same direction. The body of "
          "section 5.2 agrees (both balls move up, or both down); the abstract's claim that the left ball moves "
          "with the disturbance and the right one against it cannot happen in this model.",
          "- **Which way depends on where the step enters.** A +step of a ball's *reference* moves both balls up "
          "when it is on the ball with the negative gains (left, a21 < a43) and down when on the other; a +step "
          "*added to the sensor reading* does the opposite. The paper reports right step: both up, left step: both "
          "down, which matches a disturbance added to the measured position (our `sensor` kind), not a reference "
          "step. With the balls swapped the same rule, applied to the new ball order, reverses the outcome, as "
          "Fig. 7 reports.",
          "- **The 0.06 mm step cannot be reproduced with this model.** Every design's static sensitivity S ≥ ~44 "
          "on the full model (≈ 14.7 on the servo model, where no design survives quantisation), so a 0.06 mm "
          "step asks for a new rest ≥ 2.6 mm away — beyond the 1.8–2.2 mm gaps: the simulation strikes a yoke "
          "or loses a ball, as the linear prediction says it must. At 2 µm the same designs settle where the "
          "linear model predicts (table). Either the real rig's a1 and a2 differ more than the printed parameters "
          "give (S ≈ a_l/(a_l − a_s) grows as the balls become alike), or the step was smaller or entered "
          "elsewhere than the paper says.", "",
          "## Derivative filter and quantisation (at rest, 1 s)", "",
          "| design | τ [ms] | linear full model | nonlinear, 2 µm quantisation |", "|---|---|---|---|"]
    for f in s["filter_study"]:
        L.append(f"| {f['design']} | {f['tau_s'] * 1e3:g} | {'stable' if f['linear_full_model_stable'] else 'unstable'} "
                 f"| {'levitated' if f['levitated_at_rest_with_quantisation'] else '**' + str(f['failure']) + '**'} |")
    L += ["", "Linear stability is not enough: with τ ≤ 2 ms the quantisation steps reach the servo as angle "
          "spikes of kd·2 µm/(τ + T), the PD3 derivative on the error turns each into a speed kick beyond the "
          "180 r/min limit, and the ball is lost. This is why `problems/sun2018.yaml` uses τ = 5 ms and tunes on "
          "the `full` model.", "", "## Monte Carlo (1000 trials, seed 2018, 1 s, at rest)", "",
          "| uncertainty | levitated | failures | worst trial |", "|---|---|---|---|"]
    for label, mc in s["monte_carlo"].items():
        w = mc["worst_trial"]
        L.append(f"| {label} | {mc['levitated_fraction']:.1%} | "
                 f"{', '.join(f'{k}: {v}' for k, v in mc['failures'].items()) or '—'} | "
                 f"#{w['trial']}: {w['failure'] or 'levitated'} |")
    L += ["", "With the file's tolerances almost no trial levitates: a 5 % error in k_j shifts ball j's equilibrium "
          "gap by ~2.5 % (≈ 0.1 mm), which the PD loop, holding both balls with one angle and no integral action, "
          "amplifies by S ≈ 50 into millimetres. A PD design on this rig needs its parameters known to a few "
          "tenths of a percent (tight box), or an integral action / a reference that follows the true equilibrium "
          "(the paper's balls do settle at new gaps after each step, consistent with this).", ""]
    return "\n".join(L)


def robustness_results(tr: dict, out: Path, plots: bool = True) -> dict:
    """Every design (and the published gains) on every robustness metric, servo and full models."""
    from .robustness import loop_transfer, margins, noise_angle_rms, robustness_radius
    from .simulate import controller_config, monte_carlo
    from .tuning.problem import metrics

    rig = load_rig(ROOT / "problems" / "sun2018.yaml")
    lin = linearise(operating_point(rig))
    designs = {"published": list(PUBLISHED)}
    designs.update({n: d["gains"] for n, d in tr["designs"].items() if d["gains"]})
    rows = []
    for name, gv in designs.items():
        g = Gains.from_vector(gv)
        for model in ("servo", "full"):
            m = metrics(lin, g, model)
            mg = margins(lin, g, model)
            rr = robustness_radius(lin, g, model, samples=5000) if m["decay_rate_1_s"] > 0 else {"value": None}
            rows.append({"design": name, "model": model, "decay_rate_1_s": m["decay_rate_1_s"],
                         "min_damping": m["min_damping"], "static_sensitivity": m["static_sensitivity"],
                         "margins": {k: v for k, v in mg.items() if k not in ("crossovers", "loop")},
                         "robustness_radius": rr["value"]})
        noise = noise_angle_rms(rig, g)["value_rad"]
        for r in rows[-2:]:
            r["noise_angle_rms_rad"] = noise
    full = Gains.from_vector(tr["designs"]["full-default"]["gains"])
    from .simulate import simulate
    sim = simulate(rig, controller_config(rig, full), duration_s=1.0)
    tail = sim.theta_ref[int(0.5 * len(sim.theta_ref)):]
    check = {"predicted_rms_rad": noise_angle_rms(rig, full)["value_rad"], "simulated_rms_rad": float(np.std(tail)),
             "note": "simulated: std of the angle command over the last half of 1 s at rest (nonlinear loop)"}
    if plots:
        from .plots import plot_margins
        for name in ("full-default", "decay-zeta0.5"):
            g = Gains.from_vector(designs[name])
            model = "full" if name == "full-default" else "servo"
            num, den = loop_transfer(lin, g, model)
            plot_margins(num, den, margins(lin, g, model), out / f"margins-{name}.png",
                         title=f"sun2018, design {name}, {model} model")
    return {"rows": rows, "noise_check": check}


def _md_robustness(r: dict) -> str:
    def f(x, fmt=".3g"):
        return "—" if x is None else format(x, fmt)
    L = ["# sun2018: robustness of every design", "",
         "Produced by `python -m tuner.results` (`tuner check … --json` gives the same per design). Margins with the "
         "loop broken at the angle command; gain margin = factors on L (the open loop is unstable, so the lower one "
         "matters); ρ = largest uniform relative perturbation of masses, force constants and θ0 that keeps the loop "
         "stable (bisection on vertices and 5000 samples); noise = RMS of the angle command from the 2 µm "
         "quantisation through the discrete PD law. Undefined metrics (unstable loops) are shown as —.", "",
         "| design | model | α [1/s] | ζ | S | GM low | GM high | PM [deg] | delay margin [ms] | disk | Ms | ρ | "
         "noise [rad] |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["rows"]:
        m = x["margins"]
        gl, gh = (m["gain_margin"] or [None, None])
        L.append(f"| {x['design']} | {x['model']} | {x['decay_rate_1_s']:.4g} | {x['min_damping']:.3f} | "
                 f"{x['static_sensitivity']:.3g} | {f(gl)} | {f(gh) if m['gain_margin'] else '—'} | "
                 f"{f(m['phase_margin_deg'])} | {f(None if m['delay_margin_s'] is None else m['delay_margin_s'] * 1e3)} | "
                 f"{f(m['disk_margin'])} | {f(m['sensitivity_peak'])} | {f(x['robustness_radius'])} | "
                 f"{x['noise_angle_rms_rad']:.3g} |")
    c = r["noise_check"]
    L += ["", f"Noise check on the default design: predicted {c['predicted_rms_rad']:.3g} rad RMS, simulated "
          f"{c['simulated_rms_rad']:.3g} rad RMS ({c['note']}).", "",
          "What it says: every design here is fragile. Disk margins of 0.05–0.2 and phase margins of a few "
          "degrees mean that a few percent of actuator gain error or a millisecond of extra delay destabilise the "
          "loop, and ρ of a fraction of a percent matches the Monte Carlo of `simulation.md`. That is the price of "
          "one input for two nearly alike balls (a1 ≈ a2): the loop must separate two modes that the magnet moves "
          "almost identically. `margins-*.png` show the Nyquist and Bode plots with the margins marked.", "",
          "Tuning *for* the margin: `tuner tune --objective margin` maximises the disk margin subject to the same "
          "ζ, α and S constraints (the disk condition |P0 + N|² > β²|P0 − N|² imposed on a 240-point frequency "
          "grid in the NLP, the reported value from a dense 20 000-point check). On the full model it raises the "
          "disk margin of the default design from 0.056 to the `margin-full` row's value, at a lower decay rate. "
          "`--objective radius` maximises ρ itself: bisection on the box radius, each step the vertex (robust) "
          "design of that box; with ζ ≥ 0.05 on every vertex it certifies the `radius-full` row's box on its "
          "vertices, and the sampled ρ of the result (column ρ) confirms it. The `robust` objective stays the "
          "vertex formulation of the tuning issue (max α on the file's box).", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuner.results", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results"), help="results directory (default: results/)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    ap.add_argument("--starts", type=int, default=24, help="multi-start count of each tuned design")
    args = ap.parse_args(argv)
    out = Path(args.out) / "sun2018"
    out.mkdir(parents=True, exist_ok=True)
    rig = load_rig(ROOT / "problems" / "sun2018.yaml")
    c = coefficients(rig)
    p = published_audit(rig)
    a = paper_audit()
    tr = tuning_results(rig, starts=args.starts)
    gdir = out / "gains"
    gdir.mkdir(exist_ok=True)
    from .gainsfile import dump_gains
    for name, d in tr["designs"].items():
        if d["gains"]:
            (gdir / f"{name}.yaml").write_text(dump_gains(Gains.from_vector(d["gains"]), rig))
    sim = simulation_results(out, plots=not args.no_plots)
    rob = robustness_results(tr, out, plots=not args.no_plots)
    from .export import build_export, write_export
    full = Gains.from_vector(tr["designs"]["full-default"]["gains"])
    write_export(build_export(rig, full, timestamp="2026-12-12T00:00:00Z", spec=tr["designs"]["full-default"]["spec"],
                              trials=200, seed=2018), out / "controller.yaml", force=True)
    print(f"wrote {out / 'controller.yaml'}")
    for name, obj, md in (("coefficients", c, _md_coefficients(c)), ("published-gains", p, _md_published(p)),
                          ("paper-audit", a, _md_audit(a)), ("tuning", tr, _md_tuning(tr)),
                          ("simulation", sim, _md_simulation(sim)), ("robustness", rob, _md_robustness(rob))):
        (out / f"{name}.json").write_text(json.dumps(obj, indent=1) + "\n")
        (out / f"{name}.md").write_text(md)
        print(f"wrote {out / name}.json, .md")
    if not args.no_plots:
        from .plots import plot_region_slices
        from .region import gain_box, polyhedron_report, reference_gains

        pub = Gains.from_vector(PUBLISHED)
        lin = linearise(operating_point(rig, "equilibrium"))
        ref = reference_gains(lin)
        for model in ("ideal", "servo"):
            path = plot_region_slices(lin, model, ref, gain_box(lin), out / f"region-{model}.png",
                                      polyhedron=polyhedron_report(lin, ref.kd, gain_box(lin)),
                                      marks=[("published", pub, "r*")])
            print(f"wrote {path}")
        tuned = Gains.from_vector(tr["designs"]["decay-zeta0.5"]["gains"])
        marks = [("published", pub, "r*")] + [
            (n, Gains.from_vector(d["gains"]), st) for (n, d), st in
            zip(((n, d) for n, d in tr["designs"].items() if d["gains"]), ("bs", "m^", "cD", "yv", "ko"))]
        path = plot_region_slices(lin, "servo", tuned, gain_box(lin), out / "region-through-tuned.png", marks=marks)
        print(f"wrote {path}")
        lin_s = linearise(operating_point(rig, "stated"))
        path = plot_region_slices(lin_s, "ideal", pub, gain_box(lin_s), out / "region-through-published.png")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
