"""Regenerate ``results/`` and the README's findings from one run.

    .venv/bin/python scripts/make_results.py [--problems DIR] [--out DIR] [--readme FILE]

The committed results are made with the pinned releases (every JSON records them under ``provenance``)::

    python3 -m venv .venv-pinned && .venv-pinned/bin/pip install -q -c constraints/pinned.txt -e '.[test]'
    .venv-pinned/bin/python scripts/make_results.py

Defaults are the checkout's ``problems/``, ``results/`` and ``README.md``, found relative to this
script (the script is a development tool, not part of the installed package; it needs the test
extra for sympy). Every number in the Markdown it writes, and in the README block between
``<!-- findings:start -->`` and ``<!-- findings:end -->``, is rendered from the JSON written in the
same run: the ``render_*`` functions take the JSON objects only, and ``tests/test_results.py``
re-renders them from the committed JSON and compares.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import sys
import time
from dataclasses import replace as _replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import results_extra  # noqa: E402  (scripts/results_extra.py: the survival and discrete sections)
from tuner.analysis.stability import classify
from tuner.cli import build_parser  # noqa: E402
from tuner.model.closed_loop import Gains, closed_loop_basis
from tuner.model.plant import linearise, operating_point
from tuner.model.rig import Ball, Magnet, Rig, load_rig
from tuner.report.commands import check_report, model_report, simulate_report

CHECKOUT = Path(__file__).resolve().parents[1]
PRINTED = {"a21": 4782.8, "a43": 5427.1, "b1": 23.9, "b2": 23.3}        # section 5.2 of the paper
PUBLISHED = (-91745.97, -1326.62, 117989.58, 1601.62)                    # section 5.2 of the paper
UNIT_READINGS = {  # factor that converts the printed number to rad/m (kp) and rad·s/m (kd)
    "rad/m (SI)": 1.0,
    "deg/m (angle in degrees)": math.pi / 180,
    "rad/mm (displacement in millimetres)": 1e3,
    "deg/mm (degrees and millimetres)": math.pi / 180 * 1e3,
}
PAPER_STEP_M = 6e-5                 # the step of section 5.2 (0.06 mm)
PAPER_DIRECTIONS = {"right": "up", "left": "down"}   # section 5.2: right step → both up, left step → both down
STEP_TIME_S, SIM_DURATION_S = 0.1, 1.0
MC_TRIALS, MC_SEED = 1000, 2018
TIGHT_BOX = dict(mass_rel=0.001, force_constant_rel=0.002, gap_compensation_rel=0.005, theta0_rel=0.0005)
FILTER_TAUS_S = (5e-4, 2e-3, 5e-3)
STATED_GAP_SPREAD = 0.1             # random rigs of the audit: stated gap within ±10 % of the equilibrium gap
FLOOR_STARTS, FLOOR_REL_TOL = 8, 0.01
MARKERS = ("<!-- findings:start -->", "<!-- findings:end -->")
COMMAND = "python scripts/make_results.py"


def _r(x, nd=10):
    return float(f"{float(x):.{nd}g}")


def _gains_arg(g) -> str:
    return "--gains=" + ",".join(repr(float(x)) for x in np.ravel(g))


def _check(path: Path, gains, model: str, at: str = "equilibrium") -> dict:
    """``tuner check PARAMS --gains … --model M --at A --json``, through the CLI's own report."""
    return check_report(str(path), ",".join(repr(float(x)) for x in gains), None, model, at)


# ---------------------------------------------------------------- coefficients (tuner model)
def coefficients(problems: Path) -> dict:
    """Printed a21, a43, b1, b2 beside ``tuner model --at stated`` and ``--at equilibrium``."""
    path = problems / "sun2018.yaml"
    out = {"printed": PRINTED, "units": {"a": "1/s^2", "b": "m/(s^2*rad)", "gap": "m", "theta0": "deg"}}
    reps = {at: model_report(str(path), at) for at in ("stated", "equilibrium")}
    for at, rep in reps.items():
        (b1, b2) = rep["balls"]
        out[at] = {"a21": _r(b1["a"]), "a43": _r(b2["a"]), "b1": _r(b1["b"]), "b2": _r(b2["b"]),
                   "gaps_m": [_r(b["gap_m"]) for b in rep["balls"]]}
    st, eq = reps["stated"], reps["equilibrium"]
    names = [b["name"] for b in st["balls"]]
    out["ball_names"] = names
    out["equilibrium_mismatch"] = {n: _r(m) for n, m in zip(names, st["equilibrium_mismatch"])}
    out["equilibrium_gaps_m"] = {b["name"]: _r(b["equilibrium_gap_m"]) for b in st["balls"]}
    out["theta0_deg"] = _r(eq["theta0_deg"])
    out["two_g_cot_theta0"] = _r(eq["invariants"]["two_g_cot_theta0"])
    # printed to one decimal: reproduced when within half a unit of the last printed digit
    out["reproduced_at_stated"] = {k: bool(abs(out["stated"][k] - v) <= 0.05 + 1e-12) for k, v in PRINTED.items()}
    return out


# ---------------------------------------------------------------- published gains (tuner check)
def published_audit(problems: Path) -> dict:
    """The published gains under every model, operating point and unit reading (``tuner check``)."""
    path = problems / "sun2018.yaml"
    rows = []
    for reading, f in UNIT_READINGS.items():
        for at in ("stated", "equilibrium"):
            for model in ("ideal", "servo", "full"):
                rep = _check(path, np.array(PUBLISHED) * f, model, at)
                rows.append({"reading": reading, "at": at, "model": model, "stable": rep["stable"],
                             "eigenvalues_agree": rep["eigenvalues_agree"],
                             "spectral_abscissa_1_s": _r(rep["spectral_abscissa"], 8),
                             "failed_conditions": [c["name"] for c in rep["conditions"] if not c["ok"]],
                             "poles_1_s": [[_r(re_, 8), _r(im, 8)] for re_, im in rep["poles"]]})
    rig = load_rig(path)
    lin = linearise(operating_point(rig, "stated"))
    a1, a2 = lin.a
    b1, b2 = lin.b
    kp1, kd1, kp2, kd2 = PUBLISHED
    need = a1 * b2 / (a2 * b1)
    from tuner.analysis.stability import n2_ideal_conditions
    closed = [{"name": c.name, "ok": c.ok, "meaning": c.meaning}
              for c in n2_ideal_conditions(lin, Gains.from_vector(PUBLISHED))]
    return {
        "gains": dict(zip(("kp1", "kd1", "kp2", "kd2"), PUBLISHED)),
        "rows": rows,
        "any_stable": any(r["stable"] for r in rows),
        "ratio_test_at_stated": {
            "required_min_of_abs_kd1_over_kd2": _r(need), "abs_kd1_over_kd2": _r(abs(kd1) / kd2),
            "required_min_of_abs_kp1_over_kp2_for_large_gains": _r(need), "abs_kp1_over_kp2": _r(abs(kp1) / kp2),
            "note": "both conditions are homogeneous in the gains, so no uniform change of units can satisfy them",
        },
        "a21_less_than_a43_at_stated": bool(a1 < a2),
        # eq. (29) as printed asks b1 kd1 a43 + b2 kd2 a21 > 0, i.e. kd2 > this at the published kd1 (b2 a21 > 0)
        "eq29_kd2_boundary_at_published_kd1": _r(-b1 * a2 * kd1 / (b2 * a1)),
        "closed_form_conditions_stated_ideal": closed,
        "printed_eq31_satisfied": bool(_printed_31(lin.a, lin.b, np.array([PUBLISHED]))[0]),
    }


# ---------------------------------------------------------------- printed statements of section 4
def _coeffs(a, b, K):
    """Coefficients of the monic quartic s⁴ + c3 s³ + c2 s² + c1 s + c0 (N = 2, ideal actuator, c = 0)."""
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    c3 = b1 * kd1 + b2 * kd2
    c2 = -a21 - a43 + b1 * kp1 + b2 * kp2
    c1 = -a43 * b1 * kd1 - a21 * b2 * kd2
    c0 = a21 * a43 - a43 * b1 * kp1 - a21 * b2 * kp2
    return c3, c2, c1, c0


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


def _counterparts(a, b, K, stable):
    """The exact condition each printed statement stands for (Hurwitz conditions of the true quartic)."""
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    c3, c2, c1, c0 = _coeffs(a, b, K)
    d3 = c1 * (c2 * c3 - c1) - c0 * c3 ** 2
    return {
        "eq26": (c3 > 0) & (c1 > 0),
        "eq27": (c2 > 0) & (c0 > 0),
        "eq28": (c2 > 0) & (c0 > 0),
        "eq29": c1 > 0,
        "eq30": d3 > 0,
        "derived_kp1_bound": kp1 < -a21 ** 2 / (b1 * (a43 - a21)),
        "derived_kp2_bound": kp2 > a43 ** 2 / (b2 * (a43 - a21)),
        "derived_kd1kp2_minus_kd2kp1_positive": kd1 * kp2 - kd2 * kp1 < 0,
        "eq31_or_eq32_as_printed": stable,
    }


COUNTERPART_TEXT = {
    "eq26": "c3 > 0 and c1 > 0",
    "eq27": "c2 > 0 and c0 > 0, i.e. a21 + a43 − b2kp2 < b1kp1 < a21 − (a21/a43) b2kp2",
    "eq28": "c2 > 0 and c0 > 0",
    "eq29": "c1 > 0, i.e. b1kd1a43 + b2kd2a21 < 0",
    "eq30": "Δ3 = c1(c2c3 − c1) − c0c3² > 0",
    "derived_kp1_bound": "kp1 < −a21²/(b1(a43 − a21))",
    "derived_kp2_bound": "kp2 > a43²/(b2(a43 − a21))",
    "derived_kd1kp2_minus_kd2kp1_positive": "kd1kp2 − kd2kp1 < 0",
    "eq31_or_eq32_as_printed": ("the Hurwitz verdict itself (`tuner.analysis.stability.n2_ideal_conditions` gives its "
                                "closed form)"),
}


def _printed_31(a, b, K):
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    return ((kp1 < 0) & (kp2 > 0) & (kd1 < 0) & (kd2 > 0) & (kd2 > -b1 * a43 * kd1 / (b2 * a21))
            & (kp1 / kd1 < kp2 / kd2))


def _printed_32(a, b, K):
    a21, a43 = a
    b1, b2 = b
    kp1, kd1, kp2, kd2 = K.T
    return ((kp1 > 0) & (kp2 < 0) & (kd1 > 0) & (kd2 < 0) & (kd2 > -b1 * a43 * kd1 / (b2 * a21))
            & (kp1 / kd1 > kp2 / kd2))


from tuner.tuning.solve import place_poles as place_by_basis  # noqa: E402  (the package's one pole placement)


def _random_rig(rng) -> Rig:
    th = math.radians(rng.uniform(15, 75))
    balls = []
    for j in range(2):
        m, dd, d = rng.uniform(0.02, 0.3), rng.uniform(0.5e-3, 3e-3), rng.uniform(0.5e-3, 3e-3)
        # stated gap off the equilibrium by up to ±10 %, as in the paper: b1 ≠ b2 at the stated gaps
        balls.append(Ball(f"b{j}", m, m * 9.81 * (dd + d) ** 2 / math.sin(th) ** 2, dd,
                          d * rng.uniform(1 - STATED_GAP_SPREAD, 1 + STATED_GAP_SPREAD)))
    return Rig(name="random", balls=tuple(balls), magnet=Magnet(th))


def paper_audit(problems: Path, n_rigs: int = 400, per_rig: int = 60, seed: int = 2018) -> dict:
    """Check every printed statement of section 4 against the Hurwitz verdict over random rigs.

    For each rig (N = 2, ideal actuator, no damping, linearised at stated gaps
    within ±10 % of its equilibrium, as the paper does, so that b1 ≠ b2):
    ``per_rig`` stabilising gain sets by pole placement (real or complex poles
    with random decay) and ``per_rig`` random gain sets of the rig's scale.
    A printed inequality is *necessary* if it holds at every stabilising sample,
    *sufficient* if every sample that satisfies it is stable; each is also compared,
    sample by sample, with the exact condition it stands for (``_counterparts``).
    """
    rng = np.random.default_rng(seed)
    names = list(_printed(np.array([1.0, 2.0]), np.ones(2), np.zeros((1, 4))).keys()) + ["eq31_or_eq32_as_printed"]
    zero = {"violated_by_stable": 0, "satisfied_by_unstable": 0, "satisfied": 0, "samples": 0,
            "agrees_with_exact": 0, "disagrees_with_exact": 0, "exact_violated_by_stable": 0,
            "exact_holds_printed_fails": 0, "printed_holds_exact_fails": 0}
    stats = {n: dict(zero) for n in names}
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
            exact = _counterparts(a, b, K, st)
        for n, t in truth.items():
            if n.startswith("derived") and not a[0] < a[1]:
                continue          # the paper derives these steps for a21 < a43 only
            e = exact[n]
            s = stats[n]
            s["samples"] += len(t)
            s["violated_by_stable"] += int((st & ~t).sum())
            s["satisfied_by_unstable"] += int((~st & t).sum())
            s["satisfied"] += int(t.sum())
            s["agrees_with_exact"] += int((t == e).sum())
            s["disagrees_with_exact"] += int((t != e).sum())
            s["exact_violated_by_stable"] += int((st & ~e).sum())
            s["exact_holds_printed_fails"] += int((e & ~t).sum())
            s["printed_holds_exact_fails"] += int((t & ~e).sum())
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
        s["exact_is_necessary"] = s["exact_violated_by_stable"] == 0
    paper = load_rig(problems / "sun2018.yaml")
    return {"seed": seed, "rigs": n_rigs, "samples_per_rig": 2 * per_rig, "stable_samples": stable_total,
            "stated_gap_spread_rel": STATED_GAP_SPREAD,
            "unstable_samples": unstable_total, "statements": stats,
            "exact_counterparts": {n: COUNTERPART_TEXT[n] for n in names},
            "sign_rule": {"rigs": rigs_mass_rule,
                          "lighter_ball_negative_fails_on_rigs": sign_mass_fail,
                          "smaller_a_ball_negative_fails_on_rigs": sign_gap_fail},
            "paper_rig": {"ball_names": list(paper.ball_names),
                          "mass_kg": [b.mass_kg for b in paper.balls],
                          "k_over_m_N_m2_per_kg": [_r(b.force_constant_N_m2 / b.mass_kg, 6) for b in paper.balls]},
            "symbolic": symbolic_audit(problems)}


# ---------------------------------------------------------------- sympy checks of the printed formulas
def _sym_verdict(diff, conds_of) -> dict:
    import sympy as sp
    d = sp.factor(sp.expand(diff))
    return {"holds": bool(d == 0), "printed_minus_true": "0" if d == 0 else str(d), **conds_of(d)}


def symbolic_audit(problems: Path) -> dict:
    """Section 3.3 and eqs. (20), (23)–(25) against sympy, and eq. (18) against the package's A."""
    import sympy as sp

    a21, a22, a43, a44, b1, b2, s = sp.symbols("a21 a22 a43 a44 b1 b2 s")
    kp1, kd1, kp2, kd2 = sp.symbols("kp1 kd1 kp2 kd2")
    A = sp.Matrix([[0, 1, 0, 0], [a21, a22, 0, 0], [0, 0, 0, 1], [0, 0, a43, a44]])
    B = sp.Matrix([0, b1, 0, b2])
    P = sp.Matrix.hstack(B, A * B, A ** 2 * B, A ** 3 * B)
    det = sp.factor(P.det())
    printed20 = ((a43 - a21) ** 2 + (a21 * a44 + a22 * a43) * (a44 - a22)) * b1 ** 2 * b2 ** 2
    diff20 = sp.factor(sp.expand(printed20 - det))
    # the print is exact wherever the difference vanishes: every factor that can be zero is a condition
    factors = [f for f, _m in sp.factor_list(diff20)[1] if f.free_symbols]
    exact_when = [str(sp.Eq(f, 0)) for f in factors if not f.free_symbols <= {b1, b2}]
    eq20 = {"true_det": str(det), "printed": str(sp.factor(printed20)), "printed_minus_true": str(diff20),
            "holds": bool(diff20 == 0), "exact_when": exact_when,
            "exact_when_a22_eq_a44": bool(sp.simplify(diff20.subs(a22, a44)) == 0),
            "exact_when_ball1_undamped": bool(sp.simplify(diff20.subs(a22, 0)) == 0),
            "exact_when_ball2_undamped": bool(sp.simplify(diff20.subs(a44, 0)) == 0),
            "exact_when_both_undamped": bool(sp.simplify(diff20.subs({a22: 0, a44: 0})) == 0)}
    det0 = sp.factor(det.subs({a22: 0, a44: 0}))
    # §3.3 claims "controllable when a21 ≠ a43 and a22 ≠ a44". Needed? (c = 0, a21 ≠ a43: det ≠ 0 with a22 = a44.)
    # Sufficient? Solve det = 0 for a21 at a43 = 2, a22 = −1, a44 = −3 (damped balls, a22 ≠ a44).
    ex = {a43: 2, a22: -1, a44: -3, b1: 1, b2: 1}
    roots = [float(r) for r in sp.solve(det.subs(ex), a21) if r.is_real and r != 2]
    controllable = {"det_without_damping": str(det0),
                    "det_without_damping_equals_(a43-a21)^2_b1^2_b2^2":
                        bool(sp.expand(det0 - (a43 - a21) ** 2 * b1 ** 2 * b2 ** 2) == 0),
                    "a22_ne_a44_needed": bool(det0.subs({a21: 1, a43: 2, b1: 1, b2: 1}) == 0),
                    "counterexample_to_sufficiency": {"a43": 2, "a22": -1, "a44": -3, "b1": 1, "b2": 1,
                                                      "a21_with_det_zero": [_r(r, 6) for r in roots]},
                    "claim_sufficient": not roots}
    # closed loop, ideal actuator, c = 0: u = −(kp1 z1 + kd1 ż1 + kp2 z2 + kd2 ż2)
    A0 = A.subs({a22: 0, a44: 0})
    K = sp.Matrix([[kp1, kd1, kp2, kd2]])
    poly = sp.Poly((s * sp.eye(4) - (A0 - B * K)).det(), s)
    c = dict(zip(("s4", "c3", "c2", "c1", "c0"), poly.all_coeffs()))
    printed23 = {"c3": b1 * kd1 + b2 * kd2, "c2": -a21 - a43 + b1 * kp1 + b2 * kp2,
                 "c1": -a43 * b1 * kd1 - a21 * b2 * kd2, "c0": a21 * a43 - a43 * b1 * kp1 + a21 * b2 * kp2}
    eq23 = {k: {"printed": str(v), "true": str(sp.expand(c[k])), "holds": bool(sp.expand(v - c[k]) == 0)}
            for k, v in printed23.items()}
    C3, C2, C1, C0 = (sp.Symbol(n) for n in ("C3", "C2", "C1", "C0"))
    H = sp.Matrix([[C3, C1, 0], [1, C2, C0], [0, C3, C1]])          # Hurwitz matrix of s⁴ + C3 s³ + … + C0
    cs = printed23 | {"c0": c["c0"]}
    d3 = cs["c1"] * (cs["c2"] * cs["c3"] - cs["c1"]) - cs["c0"] * cs["c3"] ** 2
    e30 = (a21 - a43) * b1 * b2 * ((a21 - a43) * kd1 * kd2 + (b1 * kd1 + b2 * kd2) * (kd1 * kp2 - kd2 * kp1))
    eq30 = {"printed_equals_true_delta3": bool(sp.expand(d3 - e30) == 0)}
    eq24 = {"printed": "a2a3 − a1", "holds": bool(sp.expand(H[:2, :2].det() - (C2 * C3 - C1)) == 0)}
    eq25 = {"printed": "a1(a2a3 − a1) − a0a3²",
            "holds": bool(sp.expand(H.det() - (C1 * (C2 * C3 - C1) - C0 * C3 ** 2)) == 0)}
    # eq. (18): the package's linear model with damping c on ball 1
    rig = load_rig(problems / "sun2018.yaml")
    c1 = 0.1
    damped = rig.replace(balls=(_replace(rig.balls[0], damping_N_s_per_m=c1), *rig.balls[1:]))
    A_pkg = linearise(operating_point(damped)).A
    eq18 = {"damping_N_s_per_m": c1, "mass_kg": rig.balls[0].mass_kg, "package_a22": _r(A_pkg[1, 1]),
            "minus_c_over_m": _r(-c1 / rig.balls[0].mass_kg),
            "printed_sign_holds": bool(np.isclose(A_pkg[1, 1], c1 / rig.balls[0].mass_kg)),
            "negative_sign_holds": bool(np.isclose(A_pkg[1, 1], -c1 / rig.balls[0].mass_kg))}
    return {"eq20": eq20, "controllability": controllable, "eq23": eq23, "eq24": eq24, "eq25": eq25, "eq30": eq30,
            "eq18": eq18}


# ---------------------------------------------------------------- tuned designs (tuner tune)
TUNED_DESIGNS = {  # name → problem overrides (true equilibrium); inf removes the file's S bound
    "decay-zeta0.5": dict(model="servo", objective="decay", min_damping=0.5, max_static_sensitivity=math.inf),
    "decay-zeta0.7": dict(model="servo", objective="decay", min_damping=0.7, max_static_sensitivity=math.inf),
    "robust-zeta0.2": dict(model="servo", objective="robust", min_damping=0.2, max_static_sensitivity=math.inf),
    "robust-zeta0.5": dict(model="servo", objective="robust", min_damping=0.5, max_static_sensitivity=math.inf),
    "sensitivity-14.72-zeta0.5": dict(model="servo", objective="decay", min_damping=0.5,
                                      max_static_sensitivity=14.72),
    "damping-decay20": dict(model="servo", objective="damping", min_decay=20.0, max_static_sensitivity=math.inf),
    "full-default": dict(),        # the file's tuning section: what `tuner tune problems/sun2018.yaml` returns
    # the decay spec the main job had before the survive objective: decay on the Padé model, ζ ≥ 0.3, S ≤ 50
    "decay-full-S50": dict(model="full", objective="decay", min_damping=0.3, max_static_sensitivity=50.0),
    "margin-full": dict(model="full", objective="margin", min_damping=0.3, max_static_sensitivity=50.0),
    "radius-full": dict(model="full", objective="radius", min_damping=0.05, max_static_sensitivity=math.inf),
    # a model study: full state feedback inside |λ| ≤ ω_max, whose optimum is a quadruple pole at −ω_max
    "ideal-zeta0.7-wmax200": dict(model="ideal", objective="decay", min_damping=0.7, max_natural_frequency=200.0,
                                  max_static_sensitivity=math.inf),
}


def cli_status(res, simulation: dict | None) -> str:
    """The status ``tuner tune`` (with its nonlinear check) reports for a result of ``tune(simulate=False)``.

    ``tune`` runs :func:`tuner.sim.validation.validate_design` on an ``optimal`` result only, and turns a
    failed check into ``verification_failed``; every other status is reported as the solver gave it.
    (``tests/test_results.py`` checks this against ``tune(simulate=True)``.)
    """
    if res.ok and simulation is not None and simulation.get("ran", True) and not simulation["passed"]:
        return "verification_failed"
    return res.status


def _keep(res) -> dict:
    j = res.to_json()
    keep = {k: j.get(k) for k in ("status", "reason", "spec", "gains", "decay_rate", "min_damping",
                                  "max_natural_frequency_rad_s", "static_sensitivity", "poles", "worst_vertex",
                                  "limits", "multistart")}
    keep["multistart"] = {k: v for k, v in (j.get("multistart") or {}).items() if k != "values"}
    keep["formulation"] = res.solver_stats.get("formulation")
    keep["derivative_filter_s"] = j.get("derivative_filter_s")      # None: the file's τ
    if j.get("survival"):
        keep["survival"] = {k: j["survival"][k] for k in ("kinds", "objective", "worst", "tolerance")}
        keep["survive_search"] = {k: res.solver_stats.get(k) for k in ("generations", "evaluations",
                                                                         "candidates_simulated", "wall_time_s",
                                                                         "start_designs", "time_limit_reached")}
    return keep


def rig_of(rig: Rig, design: dict) -> Rig:
    """The rig a design runs on: the parameter file with the design's tuned derivative filter τ, if any."""
    tau = design.get("derivative_filter_s")
    return rig.with_derivative_filter(tau)


def tuning_results(problems: Path, starts: int = 24) -> dict:
    """The tuned designs, each verified by eigenvalues and by the nonlinear check ``tuner tune`` runs."""
    from tuner.sim.validation import validate_design
    from tuner.tuning import problem_from_rig, tune
    from tuner.tuning.problem import metrics, uncertainty_vertices

    rig = load_rig(problems / "sun2018.yaml")
    lin = linearise(operating_point(rig, "equilibrium"))
    servo_basis = closed_loop_basis(lin, "servo")
    u = rig.uncertainty
    out = {"at": "equilibrium", "starts": starts, "designs": {},
           "servo_pole_sum_1_s": float(servo_basis.p0[1]), "servo_degree": servo_basis.degree,
           "rig": {"derivative_filter_s": rig.controller.derivative_filter_s,
                   "sample_time_s": rig.controller.sample_time_s,
                   "sensor_resolution_m": rig.sensor.resolution_m,
                   "uncertainty_rel": {"mass": u.mass_rel, "force_constant": u.force_constant_rel,
                                       "gap_compensation": u.gap_compensation_rel, "theta0": u.theta0_rel},
                   "uncertainty_vertices": len(uncertainty_vertices(rig))}}
    for name, kw in TUNED_DESIGNS.items():
        t0 = time.perf_counter()
        res = tune(problem_from_rig(rig, starts=starts, **kw), simulate=False)
        keep = _keep(res)
        if "lmi" in res.certificate:
            keep["lmi_alpha_certified_1_s"] = res.certificate["lmi"].get("alpha_certified_1_s")
        sim = None
        if res.ok:
            sim = validate_design(rig_of(rig, keep), res.gains)
            keep["simulation"] = {k: sim.get(k) for k in ("ran", "passed", "failures", "step_m", "duration_s")}
        keep["cli_status"] = cli_status(res, sim)
        keep["wall_time_s"] = round(time.perf_counter() - t0, 2)
        out["designs"][name] = keep
    m = metrics(lin, Gains.from_vector(PUBLISHED), "servo")
    out["published"] = {"gains": list(PUBLISHED), "decay_rate": m["decay_rate_1_s"], "min_damping": m["min_damping"],
                        "static_sensitivity": m["static_sensitivity"], "stable": m["decay_rate_1_s"] > 0}
    # the other rig of problems/: what `tuner tune problems/three-balls.yaml` (with simulation) reports
    three = load_rig(problems / "three-balls.yaml")
    res3 = tune(problem_from_rig(three), simulate=True)
    j3 = res3.to_json()
    out["three_balls"] = {"cli_status": res3.status, "reason": res3.reason, "spec": j3["spec"],
                          "static_sensitivity": j3["static_sensitivity"], "n_balls": three.n_balls}
    return out


# ---------------------------------------------------------------- static-sensitivity floors
def sensitivity_floor(rig: Rig, model: str, min_damping: float, upper: float, starts: int = FLOOR_STARTS,
                      rel_tol: float = FLOOR_REL_TOL) -> dict:
    """The smallest S bound for which ``tune`` (objective decay, ζ ≥ ζ_min) still finds a design.

    Geometric bisection on ``--max-static-sensitivity`` between 1 and ``upper`` (a bound that is
    met) until the bracket is within ``rel_tol``: an upper estimate of the floor (a bound where
    ``starts`` starts found nothing counts as below it).
    """
    from tuner.tuning import problem_from_rig, tune

    def attempt(s):
        return tune(problem_from_rig(rig, model=model, objective="decay", min_damping=min_damping,
                                     max_static_sensitivity=s, starts=starts), simulate=False)
    best = attempt(upper)
    if not best.ok:
        return {"floor": None, "reason": f"no design at S ≤ {upper:g}: {best.reason}"}
    lo, hi, evals = 1.0, min(upper, best.metrics["static_sensitivity"]), 1
    while hi / lo > 1 + rel_tol:
        mid = math.sqrt(lo * hi)
        r = attempt(mid)
        evals += 1
        if r.ok:
            hi, best = min(mid, r.metrics["static_sensitivity"]), r
        else:
            lo = mid
    return {"floor": best.metrics["static_sensitivity"], "bracket": [lo, hi], "tune_calls": evals,
            "gains": [float(x) for x in best.gains.vector], "decay_rate_1_s": best.metrics["decay_rate_1_s"],
            "achieved_min_damping": best.metrics["min_damping"]}


def sensitivity_floors(problems: Path) -> list[dict]:
    """Floors of S on the file's model: at the file's ζ and τ, at bare stability, and at other τ."""
    from tuner.sim.validation import validate_design

    rig = load_rig(problems / "sun2018.yaml")
    t = rig.tuning
    cases = [(t.min_damping, rig.controller.derivative_filter_s), (0.0, rig.controller.derivative_filter_s)]
    cases += [(t.min_damping, tau) for tau in FILTER_TAUS_S if tau != rig.controller.derivative_filter_s]
    out = []
    for zeta, tau in cases:
        rr = rig.with_derivative_filter(tau)
        f = sensitivity_floor(rr, t.model, zeta, upper=4 * (t.max_static_sensitivity or 50.0), starts=FLOOR_STARTS,
                              rel_tol=FLOOR_REL_TOL)
        row = {"rig": rig.name, "model": t.model, "min_damping": zeta, "derivative_filter_s": tau,
               "starts": FLOOR_STARTS, "rel_tol": FLOOR_REL_TOL, **f}
        if f["floor"] is not None:
            v = validate_design(rr, Gains.from_vector(f["gains"]))
            row["nonlinear_check_passed"] = v["passed"]
            row["nonlinear_check_failures"] = v["failures"]
        out.append(row)
    return out


# ---------------------------------------------------------------- simulation (tuner simulate / validate)
def _simulate_cli(path: Path, gains, step: str | None, plot: Path | None = None, tau: float | None = None) -> dict:
    """``tuner simulate PARAMS --gains … [--derivative-filter τ] [--step … --step-time …] --duration … --json``."""
    argv = ["simulate", str(path), _gains_arg(gains), "--duration", repr(SIM_DURATION_S), "--json"]
    if tau is not None:
        argv += ["--derivative-filter", repr(tau)]
    if step:
        argv += ["--step", step, "--step-time", repr(STEP_TIME_S)]
    if plot is not None:
        argv += ["--plot", str(plot), "--force"]
    return simulate_report(build_parser().parse_args(argv))


def simulation_results(problems: Path, out: Path, plots: bool = True, starts: int = 12, tr: dict | None = None) -> dict:
    """Section 5.2 reproduced in simulation, the derivative-filter study and Monte Carlo validation."""
    from tuner.analysis.stability import analyse
    from tuner.sim.simulate import controller_config, monte_carlo, simulate
    from tuner.tuning import problem_from_rig, tune

    res: dict = {"step_time_s": STEP_TIME_S, "duration_s": SIM_DURATION_S, "paper_step_m": PAPER_STEP_M,
                 "paper_directions": PAPER_DIRECTIONS, "experiments": {}, "filter_study": [], "monte_carlo": {}}
    for name in ("sun2018", "sun2018-swapped"):
        path = problems / f"{name}.yaml"
        rig = load_rig(path)
        if name == "sun2018" and tr is not None:      # what `tuner tune PARAMS` returns: tuned once, in tuning.json
            d = tr["designs"]["full-default"]
            if d["cli_status"] != "optimal":
                res["experiments"][name] = {"status": d["cli_status"], "reason": d["reason"], "spec": d["spec"]}
                continue
            g, spec, tau = Gains.from_vector(d["gains"]), d["spec"], d.get("derivative_filter_s")
            sens, status = d["static_sensitivity"], d["cli_status"]
        else:
            design = tune(problem_from_rig(rig, starts=starts))          # what `tuner tune PARAMS` returns
            spec = design.problem.spec()
            if not design.ok:
                res["experiments"][name] = {"status": design.status, "reason": design.reason, "spec": spec}
                continue
            g, tau, sens = design.gains, design.metrics.get("derivative_filter_s"), \
                design.metrics["static_sensitivity"]
            status = design.status
        rows = []
        for kind in ("reference", "sensor"):
            for value in (rig.sensor.resolution_m, PAPER_STEP_M):
                for ball in rig.ball_names:
                    plot = (out / f"step-{name}-{ball}-{value * 1e6:.0f}um.png") if plots and kind == "reference" \
                        else None
                    r = _simulate_cli(path, g.vector, f"{kind}:{ball}:{value!r}", plot, tau)
                    pred = r["linear_final_displacement_m"]
                    rows.append({"kind": kind, "ball": ball, "value_m": value, "levitated": r["levitated"],
                                 "failure": r["failure"], "final_displacement_m": r["final_displacement_m"],
                                 "linear_final_displacement_m": pred,
                                 "directions": {b: ("up" if x > 0 else "down") for b, x in pred.items()}})
        res["experiments"][name] = {"status": status, "spec": spec,
                                    "gains": [float(x) for x in g.vector], "derivative_filter_s": tau,
                                    "static_sensitivity": sens,
                                    "stated_gaps_m": [b.gap_m for b in rig.balls], "rows": rows}
    rig = load_rig(problems / "sun2018.yaml")
    res["rig"] = {"derivative_filter_s": rig.controller.derivative_filter_s,
                  "sample_time_s": rig.controller.sample_time_s,
                  "sensor_resolution_m": rig.sensor.resolution_m,
                  "servo_max_speed_rad_s": rig.servo.max_speed_rad_s,
                  "gaps_m": [b.gap_m for b in rig.balls],
                  "equilibrium_gaps_m": [float(x) for x in operating_point(rig).gaps_m],
                  "gap_compensation_m": [b.gap_compensation_m for b in rig.balls]}
    servo = tune(problem_from_rig(rig, model="servo", objective="decay", min_damping=0.5, starts=2,
                                  max_static_sensitivity=math.inf), simulate=False)
    gv = res["experiments"]["sun2018"].get("gains")
    full = Gains.from_vector(gv) if gv is not None else None
    studied = [(lb, g) for lb, g in (("servo decay ζ≥0.5", servo.gains), ("full default", full)) if g is not None]
    for label, g in studied:
        for tau in FILTER_TAUS_S:
            rr = rig.with_derivative_filter(tau)
            r = simulate(rr, controller_config(rr, g), duration_s=SIM_DURATION_S)
            stable = analyse(linearise(operating_point(rr)), g, "full").stable
            res["filter_study"].append({"design": label, "gains": [float(x) for x in g.vector], "tau_s": tau,
                                        "linear_full_model_stable": stable,
                                        "levitated_at_rest_with_quantisation": bool(r.levitated[0]),
                                        "failure": r.failure[0],
                                        "servo_saturation_time_s": float(r.saturation_time_s[0]),
                                        "max_speed_rad_s": float(r.max_speed_rad_s[0])})
    boxes = (("file", rig.uncertainty), ("tight", _replace(rig.uncertainty, **TIGHT_BOX)))
    rig_full = rig_of(rig, res["experiments"]["sun2018"])
    for label, unc in boxes if full is not None else ():
        mc = monte_carlo(rig_full.replace(uncertainty=unc), controller_config(rig_full, full), MC_TRIALS,
                         seed=MC_SEED, duration_s=SIM_DURATION_S)
        mc["box_rel"] = {"mass": unc.mass_rel, "force_constant": unc.force_constant_rel,
                         "gap_compensation": unc.gap_compensation_rel, "theta0": unc.theta0_rel}
        mc["trials"], mc["seed"] = MC_TRIALS, MC_SEED
        res["monte_carlo"][label] = mc
    res["static_sensitivity_floors"] = sensitivity_floors(problems)
    return res


# ---------------------------------------------------------------- robustness (tuner check)
def robustness_results(problems: Path, tr: dict, out: Path, plots: bool = True) -> dict:
    """Every design (and the published gains) through ``tuner check --json``, servo and full models."""
    from tuner.analysis.robustness import loop_transfer, margins, noise_angle_rms
    from tuner.sim.simulate import controller_config, simulate
    from tuner.tuning.problem import metrics

    path = problems / "sun2018.yaml"
    rig = load_rig(path)
    designs = {"published": list(PUBLISHED)}
    designs.update({n: d["gains"] for n, d in tr["designs"].items() if d["gains"]})
    taus = {n: d.get("derivative_filter_s") for n, d in tr["designs"].items()}
    from tuner.report.commands import check_rig
    rows = []
    for name, gv in designs.items():
        rig_d = rig_of(rig, {"derivative_filter_s": taus.get(name)})
        lin_d = linearise(operating_point(rig_d))
        for model in ("servo", "full", "discrete"):
            rep = check_rig(rig_d, Gains.from_vector(gv), model, "equilibrium", path)
            rob = rep["margins"]
            m = metrics(lin_d, Gains.from_vector(gv), model)
            rows.append({"design": name, "model": model, "derivative_filter_s": rig_d.controller.derivative_filter_s,
                         "decay_rate_1_s": -rep["spectral_abscissa"],
                         "min_damping": rep["min_damping"], "static_sensitivity": m["static_sensitivity"],
                         "margins": {k: v for k, v in rob.items() if k not in ("crossovers", "loop")},
                         "robustness_radius": rep["robustness_radius"],
                         "robustness_radius_samples": (rep.get("robustness") or {}).get("samples"),
                         "noise_angle_rms_rad": rep["noise_angle_rms_rad"]})
    check = None
    if designs.get("full-default") is not None:
        full = Gains.from_vector(designs["full-default"])
        rig_fd = rig_of(rig, {"derivative_filter_s": taus.get("full-default")})
        sim = simulate(rig_fd, controller_config(rig_fd, full), duration_s=SIM_DURATION_S)
        tail = sim.theta_ref[int(0.5 * len(sim.theta_ref)):]
        check = {"predicted_rms_rad": noise_angle_rms(rig_fd, full)["value_rad"],
                 "simulated_rms_rad": float(np.std(tail)), "derivative_filter_s": rig_fd.controller.derivative_filter_s,
                 "duration_s": SIM_DURATION_S, "sensor_resolution_m": rig.sensor.resolution_m,
                 "note": "simulated: std of the angle command over the last half of the run at rest (nonlinear loop)"}
    if plots:
        from tuner.report.plots import plot_margins
        for name in (n for n in ("full-default", "decay-zeta0.5") if n in designs):
            g = Gains.from_vector(designs[name])
            model = "full" if name == "full-default" else "servo"
            lin_p = linearise(operating_point(rig_of(rig, {"derivative_filter_s": taus.get(name)})))
            num, den = loop_transfer(lin_p, g, model)
            plot_margins(num, den, margins(lin_p, g, model), out / f"margins-{name}.png",
                         title=f"sun2018, design {name}, {model} model")
    return {"rows": rows, "noise_check": check}


# ================================================================ rendering: JSON → Markdown (pure functions)
def _pct(x, nd=1):
    return f"{x * 100:.{nd}f} %"


def _f(x, fmt=".3g"):
    return "—" if x is None else format(x, fmt)


def _unstable_poles(poles) -> str:
    """The poles with Re λ > 0, as text: real poles '+43.1', complex pairs '+23.1 ± 19.5j'."""
    seen, parts = set(), []
    for re_, im in sorted(poles, key=lambda p: -p[0]):
        if re_ <= 0:
            continue
        key = (round(re_, 6), round(abs(im), 6))
        if key in seen:
            continue
        seen.add(key)
        parts.append(f"a real pole at {re_:+.4g}" if im == 0 else f"a complex pair {re_:+.4g} ± {abs(im):.4g}j")
    return ", ".join(parts) or "none"


def _cond(text: str) -> str:
    """sympy's 'Eq(a22 - a44, 0)' as 'a22 = a44', 'Eq(a44, 0)' as 'a44 = 0'."""
    x = text.removeprefix("Eq(").removesuffix(", 0)")
    return " = ".join(x.split(" - ", 1)) if " - " in x else f"{x} = 0"


def _exact_when(e20: dict) -> str:
    conds = [_cond(w) for w in e20["exact_when"]]
    real = [c for c in conds if c != "a21 = 0"]        # a21 > 0 on every rig
    return " or ".join(real) + (" (or a21 = 0, which no rig has)" if len(real) < len(conds) else "")


def _row(p, reading, at="stated", model="ideal"):
    return next(r for r in p["rows"] if r["reading"] == reading and r["at"] == at and r["model"] == model)


def _ok(d) -> bool:
    return bool(d) and d.get("gains") is not None


def render_coefficients(c: dict) -> str:
    rows = ["| coefficient | printed | at stated gaps | at true equilibrium | reproduced to printed precision |",
            "|---|---|---|---|---|"]
    for k in ("a21", "a43", "b1", "b2"):
        rows.append(f"| {k} | {c['printed'][k]} | {c['stated'][k]:.6g} | {c['equilibrium'][k]:.6g} | "
                    f"{'yes' if c['reproduced_at_stated'][k] else '**no**'} |")
    mm = ", ".join(f"{n}: {v * 100:+.3f} %" for n, v in c["equilibrium_mismatch"].items())
    eq = ", ".join(f"{n}: {v * 1e3:.4f} mm" for n, v in c["equilibrium_gaps_m"].items())
    gaps = ", ".join(f"{g * 1e3:g} mm" for g in c["stated"]["gaps_m"])
    return "\n".join([
        "# sun2018: linear coefficients", "",
        f"Produced by `{COMMAND}` from `tuner model problems/sun2018.yaml --at stated --json` and `--at equilibrium`.",
        "", *rows, "",
        "a in 1/s², b in m/(s²·rad). The printed values are compared at the stated gaps "
        f"({gaps}), which is where the paper linearised.", "",
        f"The stated gaps are not an equilibrium: lift − weight at the stated gaps, relative to the weight: {mm}.",
        f"The true equilibrium gaps at θ0 = {c['theta0_deg']:g}° are {eq}. There b1 = b2 = 2g·cot θ0 = "
        f"{c['two_g_cot_theta0']:.4f} m/(s²·rad) and a_j = 2g/(Δd_j + d_j); the printed b1 ≠ b2 comes from the "
        "off-equilibrium gaps.", ""])


def render_published(p: dict) -> str:
    g = p["gains"]
    lines = ["# sun2018: audit of the published gains", "",
             ", ".join(f"{k} = {v:.2f}" for k, v in g.items()) + " (section 5.2), through `tuner check --model M "
             f"--at A --json` with each unit reading's factor applied. Produced by `{COMMAND}`; all poles in "
             "`published-gains.json`.", "",
             "| unit reading | at | model | stable | spectral abscissa [1/s] | unstable poles [1/s] | "
             "failed conditions |",
             "|---|---|---|---|---|---|---|"]
    for r in p["rows"]:
        lines.append(f"| {r['reading']} | {r['at']} | {r['model']} | {'yes' if r['stable'] else '**no**'} | "
                     f"{r['spectral_abscissa_1_s']:.5g} | {_unstable_poles(r['poles_1_s'])} | "
                     f"{', '.join(r['failed_conditions'])} |")
    rt = p["ratio_test_at_stated"]
    n_rows, n_stable = len(p["rows"]), sum(r["stable"] for r in p["rows"])
    agree = all(r["eigenvalues_agree"] for r in p["rows"])
    readings = list(dict.fromkeys(r["reading"] for r in p["rows"]))
    per_reading = "; ".join(f"{rd}: {_unstable_poles(_row(p, rd)['poles_1_s'])}" for rd in readings)
    kd2b = p["eq29_kd2_boundary_at_published_kd1"]
    lines += ["", f"**Finding: {n_stable} of the {n_rows} rows are stable.** The eigenvalues "
              f"{'agree with the Hurwitz verdict in every row' if agree else 'disagree with the Hurwitz verdict in some rows'}."  # noqa: E501
              f" Unstable poles at the stated gaps, ideal model, per reading: {per_reading}.", "",
              "Why no uniform choice of units can help: two of the exact conditions are homogeneous in the gains. "
              f"With the ideal actuator at the stated gaps, stability needs |kd1|/kd2 > a21·b2/(a43·b1) = "
              f"{rt['required_min_of_abs_kd1_over_kd2']:.4f} (coefficient of s positive) and, for gains this large, "
              f"|kp1|/kp2 > the same {rt['required_min_of_abs_kp1_over_kp2_for_large_gains']:.4f} (constant "
              f"coefficient positive). The published ratios are |kd1|/kd2 = {rt['abs_kd1_over_kd2']:.4f} and "
              f"|kp1|/kp2 = {rt['abs_kp1_over_kp2']:.4f}.", "",
              f"The published gains {'satisfy' if p['printed_eq31_satisfied'] else 'do not satisfy'} the paper's "
              f"printed condition set (31). At the published kd1 = {g['kd1']:.2f}, the printed (29) asks for "
              f"kd2 > {kd2b:.5g}, while c1 > 0 needs kd2 < {kd2b:.5g}; the published kd2 = {g['kd2']:.2f} is "
              f"{'above' if g['kd2'] > kd2b else 'below'} it (see `paper-audit.md` for (29)). "
              + ("With a21 < a43 at the stated gaps the applicable set is (31), not the (32) that section 5.2 cites."
                 if p["a21_less_than_a43_at_stated"]
                 else "With a21 > a43 at the stated gaps the applicable set is (32)."),
              "", "The rig did levitate in the experiment, so the printed gains cannot be the ones that ran under any "
              "of these readings on this model: a different scaling per ball or per term, a sign convention on the "
              "sensor that the paper does not state, or a transcription error are all possible; "
              "the paper does not say.",
              ""]
    return "\n".join(lines)


def _statement_verdict(s: dict, exact: str) -> str:
    n = s["samples"]
    if exact.startswith("the Hurwitz verdict"):
        if s["necessary"] and s["sufficient"]:
            return "correct: equivalent to the Hurwitz verdict on every sample"
        return ("**wrong**: " + ("necessary" if s["necessary"] else "not necessary") + " and "
                + ("sufficient" if s["sufficient"] else "not sufficient")
                + f" for stability ({s['violated_by_stable']} stable samples violate it, {s['satisfied_by_unstable']} "
                "unstable ones satisfy it); `tuner.analysis.stability.n2_ideal_conditions` gives the exact closed form")
    nec = f"necessary: {'yes' if s['necessary'] else 'no'} ({s['violated_by_stable']} stable samples violate it)"
    if s["agrees_with_exact"] == n:
        return f"correct: equivalent to {exact} on all {n} samples"
    if s["disagrees_with_exact"] == n:
        return f"**reversed**: the negation of {exact} on all {n} samples"
    if s["exact_is_necessary"] and not s["necessary"]:
        return (f"**wrong**: {exact} holds at every stable sample, the print is violated by "
                f"{s['violated_by_stable']} of them")
    if s["necessary"] and s["exact_holds_printed_fails"] == 0:
        return (f"true but loose: implied by {exact} on every sample; differs from it on "
                f"{s['disagrees_with_exact']} samples")
    if s["necessary"]:
        return f"holds at every stable sample, but differs from {exact} on {s['disagrees_with_exact']} samples"
    return f"{nec}; sufficient: {'yes' if s['sufficient'] else 'no'}; compared with {exact}"


def render_audit(a: dict, c: dict) -> str:
    st = a["statements"]
    sy = a["symbolic"]
    ex = a["exact_counterparts"]

    def row(key, label, printed_text):
        s = st[key]
        return (f"| {label} | {printed_text} | {'yes' if s['necessary'] else 'no'} ({s['violated_by_stable']}) | "
                f"{'yes' if s['sufficient'] else 'no'} ({s['satisfied_by_unstable']}) | "
                f"{_statement_verdict(s, ex[key])} |")
    sr = a["sign_rule"]
    e20 = sy["eq20"]
    ctl = sy["controllability"]
    e18 = sy["eq18"]
    e23 = sy["eq23"]
    reproduced = all(c["reproduced_at_stated"].values())
    when20 = _exact_when(e20)
    undamped = [n for n, k in (("ball 1", "exact_when_ball1_undamped"), ("ball 2", "exact_when_ball2_undamped"))
                if e20[k]]
    cx = ctl["counterexample_to_sufficiency"]
    names = {"c3": "a3", "c2": "a2", "c1": "a1", "c0": "a0"}
    e23_rows = [f"| eq. (23) {names[k]} | {v['printed']} | "
                + ("holds (sympy)" if v["holds"] else f"**wrong** (sympy): the true coefficient is {v['true']}") + " |"
                for k, v in e23.items()]
    kpm = a["paper_rig"]["k_over_m_N_m2_per_kg"]
    pn = a["paper_rig"]["ball_names"]
    lighter = pn[int(np.argmin(a["paper_rig"]["mass_kg"]))]
    return "\n".join([
        "# Audit of the paper's printed formulas", "",
        f"Produced by `{COMMAND}`: the symbolic verdicts below come from sympy in that script, the numeric ones "
        "from random rigs (linearised, like the paper, at stated gaps within "
        f"±{_pct(a['stated_gap_spread_rel'], 0)} of the equilibrium, so b1 ≠ b2): "
        f"{a['rigs']} random two-ball rigs (seed {a['seed']}), each with {a['samples_per_rig'] // 2} stabilising gain "
        f"sets (pole placement) and {a['samples_per_rig'] // 2} random ones: {a['stable_samples']} stable and "
        f"{a['unstable_samples']} unstable samples, classified by the Hurwitz test "
        "(`tuner.analysis.stability.classify`).", "",
        "## Model (section 3)", "",
        "| item | printed | verdict |", "|---|---|---|",
        "| eq. (12) lift | F = k sin²θ/(Δd + Σd_j)² | the printed a21, a43 use each ball's own gap: `tuner`'s per-ball "
        f"law {'reproduces' if reproduced else 'does not reproduce'} them (`coefficients.md`); not checked here: the "
        "series-gap form (tests/test_magnetics.py) |",
        "| eq. (5) arc permeance | μ0 α_r φ / ((r + l_g)/r) | not checked here: `tuner` uses the concentric-gap form "
        "μ0 α_r φ / ln((r + l_g)/r) (`arc_permeance: printed` keeps the print; tests/test_magnetics.py) |",
        "| eq. (10) gap energy | Φ²/Λ | not checked here: the energy of a linear gap is Φ²/(2Λ); "
        "tests/test_magnetics.py checks that eq. (11) is the gap derivative of the printed (10) |",
        "| eq. (15)–(16) | −2k sin²θ0/(…)³ Δz | with z up-positive the slope is positive: `tuner model` gives a21 = "
        f"{c['stated']['a21']:.6g} > 0 at the stated gaps, the sign of the printed a21; the printed − holds for Δz = "
        "change of gap |",
        f"| eq. (18) | a22 = c1/m1 | the package's A[1,1] with c1 = {e18['damping_N_s_per_m']:g} N·s/m, m1 = "
        f"{e18['mass_kg']:g} kg is {e18['package_a22']:.6g} = −c1/m1: "
        + ("the printed sign holds" if e18["printed_sign_holds"] else "**sign**: a22 = −c1/m1") + " |",
        f"| eq. (20) det P_c | ((a43 − a21)² + (a21 a44 + a22 a43)(a44 − a22)) b1² b2² | sympy: printed − true = "
        f"`{e20['printed_minus_true']}`, so the print is "
        + ("exact" if e20["holds"] else f"exact only when {when20}")
        + (f"; with an undamped {' or '.join(undamped)} it is exact" if undamped else "")
        + ("" if e20["exact_when_ball1_undamped"] else ", not when only ball 1 is undamped")
        + f". True: `{e20['true_det']}` |",
        f"| §3.3 claim | controllable when a21 ≠ a43 and a22 ≠ a44 | sympy: with c = 0 the determinant is "
        f"`{ctl['det_without_damping']}`, so a22 ≠ a44 is {'needed' if ctl['a22_ne_a44_needed'] else 'not needed'}; "
        + ("the pair of conditions is sufficient" if ctl["claim_sufficient"] else
           f"nor sufficient: a43 = {cx['a43']}, a22 = {cx['a22']}, a44 = {cx['a44']} (b = 1) give det = 0 at a21 = "
           + ", ".join(f"{x:g}" for x in cx["a21_with_det_zero"]))
        + " |",
        f"| §5.2 a21, a43, b1, b2 | {', '.join(str(c['printed'][k]) for k in ('a21', 'a43', 'b1', 'b2'))} | "
        f"{'reproduced' if reproduced else '**not reproduced**'} at the stated gaps; see `coefficients.md` |",
        "", "## Closed loop (section 4), N = 2, ideal actuator, c = 0", "",
        "| item | printed | verdict |", "|---|---|---|", *e23_rows,
        f"| eq. (24) a2a3 − a1 | as printed | {'holds' if sy['eq24']['holds'] else '**wrong**'} "
        "(sympy, Hurwitz minor) |",
        f"| eq. (25) a1(a2a3 − a1) − a0a3² | as printed | {'holds' if sy['eq25']['holds'] else '**wrong**'} "
        "(sympy, Hurwitz minor, with the true a0) |",
        f"| eq. (30) | as printed | {'equals' if sy['eq30']['printed_equals_true_delta3'] else '**differs from**'} "
        "the Hurwitz minor Δ3 with the true coefficients (sympy) |",
        "", "Each printed inequality against the exact verdict. *Necessary*: holds at every stable sample (count of "
        "stable samples that violate it). *Sufficient*: every sample satisfying it is stable (count of unstable "
        "samples that satisfy it). The verdict compares the print, sample by sample, with the exact condition it "
        "stands for (a_k: the true coefficient of s^k of the monic quartic).", "",
        "| statement | printed | necessary | sufficient | verdict |", "|---|---|---|---|---|",
        row("eq26", "(26)", "−b2kd2 < b1kd1 < −(a21/a43) b2kd2"),
        row("eq27", "(27)", "a21 + a43 − b2kp2 < b1kp1 < a21 + (a21/a43) b2kp2"),
        row("eq28", "(28)", "a21 + a43 − b1kp1 < b2kp2 < a43 − (a43/a21) b1kp1"),
        row("eq29", "(29)", "b1kd1a43 + b2kd2a21 > 0"),
        row("eq30", "(30)", "(a21 − a43) b1b2((a21 − a43)kd1kd2 + (b1kd1 + b2kd2)(kd1kp2 − kd2kp1)) > 0"),
        row("derived_kp1_bound", "§4 step", "kp1 < −a21/(b2(a43/a21 − 1))"),
        row("derived_kp2_bound", "§4 step", "kp2 > a43/(b2(a21/a43 + 1))"),
        row("derived_kd1kp2_minus_kd2kp1_positive", "§4 step", "kd1kp2 − kd2kp1 > 0"),
        row("eq31_or_eq32_as_printed", "(31)/(32)", "signs, kd2 > −b1a43kd1/(b2a21), ratio of kp/kd"),
        "", "Exact conditions use the true coefficients a0…a3 (the c0…c3 of `paper-audit.json`). Counts for "
        "(26)–(30) and (31)/(32) are over rigs of both orderings (a21 < a43 and a21 > a43; (31) applies to the first, "
        "(32) to the second); the intermediate steps, which the paper derives for a21 < a43, only over those rigs. "
        "Every statement is evaluated exactly as printed.",
        "", "## Conclusion: \"the smaller ball's gains are negative\"", "",
        f"Over the {sr['rigs']} random rigs, the lighter ball's kp and kd were *not* both negative at every "
        f"stabilising sample on {sr['lighter_ball_negative_fails_on_rigs']} rigs; the rule \"the ball with the "
        f"smaller a_j has negative kp and kd\" failed on {sr['smaller_a_ball_negative_fails_on_rigs']}.", "",
        "The sign is set by a_j, not by the mass. At a true equilibrium a_j = 2g/(Δd_j + d_j), so the ball that hangs "
        "with the larger effective gap needs the negative gains; and because Δd_j + d_j = sin θ0·sqrt(k_j/(m_j g)), "
        "that is the ball with the larger k_j/m_j, whatever θ0. On the paper's rig "
        + ", ".join(f"k/m = {v:.3g} N·m²/kg for {n}" for n, v in zip(pn, kpm))
        + f"; the lighter ball is {lighter}"
        + (", which has the larger k/m, so the paper's observation holds on that rig for this reason."
           if pn[int(np.argmax(kpm))] == lighter else ", which does not have the larger k/m.")
        + " Corrected statement: *the ball with the smaller a_j (larger equilibrium gap, larger k_j/m_j) gets "
        "negative kp and kd; with equal a_j no gains stabilise.*", ""])


def _pole_text(d: dict) -> str:
    poles = sorted({(round(re_, 3), round(abs(im), 3)) for re_, im in d["poles"]})
    return ", ".join(f"{re_:g} ± {im:g}j" if im else f"{re_:g}" for re_, im in poles)


def _spec_text(spec: dict) -> str:
    parts = [f"{spec['model']} model", f"ζ ≥ {spec['min_damping']:g}"]
    if spec.get("min_decay_1_s"):
        parts.append(f"α ≥ {spec['min_decay_1_s']:g} 1/s")
    if spec.get("max_static_sensitivity") is not None:
        parts.append(f"S ≤ {spec['max_static_sensitivity']:g}")
    if spec.get("max_natural_frequency_rad_s") is not None:
        parts.append(f"|λ| ≤ {spec['max_natural_frequency_rad_s']:g} rad/s")
    return ", ".join(parts)


def _box_text(u: dict) -> str:
    return (f"m ±{u['mass'] * 100:g} %, k ±{u['force_constant'] * 100:g} %, Δd ±{u['gap_compensation'] * 100:g} %, "
            f"θ0 ±{u['theta0'] * 100:g} %")


def render_tuning(t: dict) -> str:
    D = t["designs"]
    res_um = t["rig"]["sensor_resolution_m"] * 1e6
    lines = ["# sun2018: tuned designs (true equilibrium)", "",
             f"Produced by `{COMMAND}` ({t['starts']} starts each; `tuner tune problems/sun2018.yaml --objective … "
             "--min-damping …` gives the same). Gains in rad/m and rad·s/m (kp1, kd1, kp2, kd2); "
             "α = decay rate (−max Re λ) in 1/s; ζ = minimum damping ratio; S = largest steady-state ball "
             "displacement per metre of sensor offset on any ball.", "",
             "*Status* is what `tuner tune` reports with its nonlinear check (rest with "
             f"{res_um:g} µm quantisation, a {res_um:g} µm reference step on each ball, "
             "`tuner.sim.validation.validate_design`): a design that is optimal on its linear model but fails the "
             "check is `verification_failed`, and the CLI refuses it. Its gains and metrics are listed so that "
             "the other files can study it.", "",
             "| design | spec | status | kp1 | kd1 | kp2 | kd2 | α [1/s] | ζ | S [m/m] | best reached / starts | "
             "nonlinear check |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in D.items():
        st = d.get("cli_status", d["status"])
        stt = st if st == "optimal" else f"**{st}**"
        if _ok(d):
            g = d["gains"]
            ms = d["multistart"] or {}
            sim = d.get("simulation") or {}
            simtxt = "—" if not sim else ("passed" if sim.get("passed") else
                                          "**fails**: " + "; ".join(sim.get("failures") or []))
            lines.append(f"| {name} | {_spec_text(d['spec'])} | {stt} | {g[0]:.6g} | {g[1]:.6g} | {g[2]:.6g} | "
                         f"{g[3]:.6g} | {_f(d['decay_rate'], '.6g')} | {_f(d['min_damping'], '.4f')} | "
                         f"{_f(d['static_sensitivity'], '.4g')} | {ms.get('reached_best_within_1e-6')} / "
                         f"{ms.get('starts')} | {simtxt} |")
        else:
            lines.append(f"| {name} | {_spec_text(d['spec'])} | {stt} | — | — | — | — | — | — | — | — | "
                         f"{d['reason']} |")
    pb = t["published"]
    lines.append("| published (not tuned; `tuner check`) | servo model | "
                 f"{'stable' if pb['stable'] else '**unstable**'} | "
                 + " | ".join(f"{x:.6g}" for x in pb["gains"])
                 + f" | {pb['decay_rate']:.4g} | {pb['min_damping']:.3f} |"
                 f" {pb['static_sensitivity']:.4g} | — | — |")
    lines += ["", "## What the numbers say", ""]
    d5, d7, dd = D.get("decay-zeta0.5"), D.get("decay-zeta0.7"), D.get("damping-decay20")
    ps, deg = t["servo_pole_sum_1_s"], t["servo_degree"]
    if _ok(d5):
        lim = d5["limits"]["max_decay_rate_1_s"]
        re_ = [p[0] for p in d5["poles"]]
        up = [complex(*p) for p in d5["poles"] if p[1] > 0]
        spread = max(abs(x - y) for x, y in itertools.combinations(up, 2)) if len(up) > 1 else 0.0
        active = d5["min_damping"] <= d5["spec"]["min_damping"] + 1e-3
        lines.append(
            f"- **Limit of the configuration.** With the servo loop the s^{deg - 1} coefficient of the closed-loop "
            f"polynomial is kd3/J = {ps:.4f} 1/s whatever the gains, so the {deg} poles always sum to −{ps:.4f} 1/s "
            f"and α ≤ {ps:.4f}/{deg} = {lim:.4f} 1/s. The ζ ≥ {d5['spec']['min_damping']:g} design reaches "
            f"{d5['decay_rate']:.4f} 1/s, {(lim - d5['decay_rate']) / lim:.1e} below the bound (relative): its poles "
            f"have Re λ from {min(re_):.4f} to {max(re_):.4f} 1/s and ζ = {d5['min_damping']:.4f} "
            f"({'active' if active else 'not active'}). Its {len(up)} pole pairs lie within {spread:.3g} 1/s of each "
            "other (nearly a multiple pair), and the eigenvalues of a k-fold root are accurate to about ε^(1/k) "
            "only: that, not the optimiser, is the gap to the bound.")
    forms = {}
    for n, d in D.items():
        forms.setdefault(str(d.get("formulation")), []).append(n)
    lines.append("- **How the optima are found.** Each design is a multi-start IPOPT solve; the formulation that "
                 "produced each result (`formulation` in `tuning.json`): "
                 + "; ".join(f"{f}: {', '.join(ns)}" for f, ns in forms.items())
                 + ". Column 'best reached / starts' counts starts within 1e-6 of the best."
                 + (f" The ζ ≥ {d7['spec']['min_damping']:g} optimum has poles {_pole_text(d7)}." if _ok(d7) else ""))
    if _ok(d7) and _ok(dd):
        lines.append(f"- The damping requirement is what costs decay: ζ ≥ {d7['spec']['min_damping']:g} leaves α = "
                     f"{d7['decay_rate']:.4g} 1/s, and with α ≥ {dd['spec']['min_decay_1_s']:g} 1/s the best damping "
                     f"is ζ = {dd['min_damping']:.4f}.")
    rz = [(n, d) for n, d in D.items() if d["spec"]["objective"] == "robust"]
    if rz:
        u = t["rig"]["uncertainty_rel"]
        parts = []
        for n, d in rz:
            st = d.get("cli_status", d["status"])
            if _ok(d):
                wv = d.get("worst_vertex")
                wtxt = f", worst-vertex decay {wv['decay_rate_1_s']:.4g} 1/s" if isinstance(wv, dict) and \
                    wv.get("decay_rate_1_s") is not None else ""
                parts.append(f"ζ ≥ {d['spec']['min_damping']:g}: {st} (α = {d['decay_rate']:.4g} 1/s{wtxt})")
            else:
                parts.append(f"ζ ≥ {d['spec']['min_damping']:g}: {st} ({d['reason']})")
        lines.append(f"- **Robustness.** Over the file's uncertainty box ({_box_text(u)}; "
                     f"{t['rig']['uncertainty_vertices']} vertices in k_j/m_j and θ0, the only directions that move "
                     "the linear model at equilibrium) on every vertex: " + "; ".join(parts) + ". The vertex "
                     "conditions are necessary for robust stability of the box.")
    if _ok(d5):
        txt = (f"- **Static sensitivity is large on this rig**: at the ζ ≥ {d5['spec']['min_damping']:g} optimum a "
               f"sensor offset on one ball moves the balls by up to {d5['static_sensitivity']:.4g}× the offset at rest "
               "(one input cannot hold both balls where told; the two balls are nearly alike, a1 ≈ a2).")
        if _ok(d7):
            txt += f" The ζ ≥ {d7['spec']['min_damping']:g} optimum has S = {d7['static_sensitivity']:.4g}."
        lines.append(txt + " Bounding S costs decay (see the sensitivity design); the floors of S under each "
                     "condition are in `simulation.md`.")
    servo = [(n, d) for n, d in D.items() if _ok(d) and d["spec"]["model"] == "servo" and d.get("simulation")]
    fails = [n for n, d in servo if not d["simulation"]["passed"]]
    full = [(n, d) for n, d in D.items() if _ok(d) and d["spec"]["model"] == "full" and d.get("simulation")]
    passed = [n for n, d in full if d["simulation"]["passed"]]
    tau_ms = t["rig"]["derivative_filter_s"] * 1e3
    lines.append(f"- **The nonlinear check decides.** {len(fails)} of the {len(servo)} servo-model designs fail it "
                 f"(each is stable by eigenvalues); {len(passed)} of the {len(full)} `full`-model designs (filter "
                 f"τ = {tau_ms:g} ms, sampling delay as Padé) pass: {', '.join(passed) or 'none'}. "
                 "`full-default` is what `tuner tune problems/sun2018.yaml` returns. See `simulation.md`.")
    lines.append("- The published gains are " + ("stable" if pb["stable"] else "unstable")
                 + " on this model (see `published-gains.md`).")
    di = D.get("ideal-zeta0.7-wmax200")
    if _ok(di):
        w = di["spec"]["max_natural_frequency_rad_s"]
        lmi = di.get("lmi_alpha_certified_1_s")
        lines.append(f"- **A degenerate optimum (model study).** With the ideal actuator, ζ ≥ "
                     f"{di['spec']['min_damping']:g} and |λ| ≤ {w:g} rad/s, the bound α ≤ ω_max = {w:g} 1/s is "
                     f"attained only by a quadruple real pole at −{w:g}. "
                     f"The NLP reaches α = {di['decay_rate']:.3f} 1/s "
                     f"({100 * di['decay_rate'] / w:.3f} % of the bound): a quadruple pole moves by ε^(1/4) under a "
                     "coefficient error ε, so the solver caps α just below the optimum until the eigenvalues verify."
                     + ("" if lmi is None else f" The LMI synthesis (common Lyapunov matrix, conservative) certifies "
                        f"{lmi:.1f} 1/s."))
    lines.append("")
    return "\n".join(lines)


def _floor(s: dict, zeta: float, tau: float):
    for f in s["static_sensitivity_floors"]:
        if math.isclose(f["min_damping"], zeta) and math.isclose(f["derivative_filter_s"], tau):
            return f
    return None


def render_simulation(s: dict, t: dict) -> str:
    rig = s["rig"]
    res_um = rig["sensor_resolution_m"] * 1e6
    e0 = s["experiments"]["sun2018"]
    L = ["# sun2018: nonlinear simulation and the experiments of section 5.2", "",
         f"Produced by `{COMMAND}` through `tuner simulate … --json`. Each rig gets the design `tuner tune "
         f"problems/<rig>.yaml` returns ({_spec_text(e0['spec'])}), then a step at t = {s['step_time_s']:g} s, "
         f"{s['duration_s']:g} s simulated, {res_um:g} µm quantisation. Displacements up-positive, in mm.", ""]
    for name, e in s["experiments"].items():
        if "rows" not in e:
            L += [f"## {name}: no design ({e['status']}: {e['reason']})", ""]
            continue
        L += [f"## {name} (status {e['status']}; gains {', '.join(f'{x:.5g}' for x in e['gains'])}; "
              f"S = {e['static_sensitivity']:.3g})", "",
              "| step | on | size | outcome | final displacement (sim) | linear model | direction of both balls |",
              "|---|---|---|---|---|---|---|"]
        for r in e["rows"]:
            fin = (", ".join(f"{b} {v * 1e3:+.4f}" for b, v in r["final_displacement_m"].items())
                   if r["levitated"] else "—")
            lin = ", ".join(f"{b} {v * 1e3:+.4f}" for b, v in r["linear_final_displacement_m"].items())
            L.append(f"| {r['kind']} | {r['ball']} | {r['value_m'] * 1e6:.0f} µm | "
                     f"{'levitated' if r['levitated'] else '**' + str(r['failure']) + '**'} | {fin} | {lin} | "
                     f"{', '.join(f'{b} {d}' for b, d in r['directions'].items())} |")
        L.append("")
    rows = [r for e in s["experiments"].values() for r in e.get("rows", [])]
    same = sum(len(set(r["directions"].values())) == 1 for r in rows)
    L += ["## Against the paper", "",
          f"- **Both balls move the same way** in {same} of the {len(rows)} rows: at rest a_j z_j + b_j u = 0 gives "
          "z_1/z_2 = (b1/a1)/(b2/a2), and b_j/a_j > 0 for every ball of these rigs, so one angle moves both balls in "
          "the same direction whatever the gains. The body of section 5.2 agrees (both balls move up, or both down); "
          "the abstract's claim that the left ball moves with the disturbance and the right one against it cannot "
          "happen in this model."]
    big = [r for r in e0.get("rows", []) if math.isclose(r["value_m"], s["paper_step_m"])]
    if "rows" in e0:
        match = [k for k in ("reference", "sensor")
                 if all(set(r["directions"].values()) == {s["paper_directions"][r["ball"]]}
                        for r in big if r["kind"] == k and r["ball"] in s["paper_directions"])]
        neg = [b for b, kp in zip(("left", "right"), e0["gains"][0::2]) if kp < 0]
        ref_up = [r["ball"] for r in big if r["kind"] == "reference" and set(r["directions"].values()) == {"up"}]
        L.append(f"- **Which way depends on where the step enters.** A +step of the reference on {', '.join(ref_up)} "
                 f"(the ball{'s' if len(neg) > 1 else ''} with negative gains: {', '.join(neg)}) moves both balls up; "
                 "a +step added to the sensor reading does the opposite. The paper reports "
                 + ", ".join(f"{b} step: both {d}" for b, d in s["paper_directions"].items())
                 + ", which matches " + (" and ".join(f"the `{k}` kind" for k in match) or "neither kind")
                 + " in this table. With the balls swapped (`sun2018-swapped`) the same rule applies to the new "
                 "ball order.")
    f0 = _floor(s, e0["spec"]["min_damping"], rig["derivative_filter_s"])
    fb = _floor(s, 0.0, rig["derivative_filter_s"])
    step_mm = s["paper_step_m"] * 1e3
    gaps = rig["gaps_m"]
    if f0 and f0.get("floor"):
        txt = (f"- **The {step_mm:g} mm step of the paper, with the file's specification.** With "
               f"{_spec_text(e0['spec'] | {'max_static_sensitivity': None})} "
               f"and τ = {rig['derivative_filter_s'] * 1e3:g} ms "
               f"the smallest S for which `tuner tune` still finds a design is {f0['floor']:.3g} (bisection on "
               f"`--max-static-sensitivity`, {f0['starts']} starts per bound, to {_pct(f0['rel_tol'], 0)}), so a "
               f"{step_mm:g} mm step asks for a new rest ≥ {step_mm * f0['floor']:.2g} mm away, against gaps of "
               f"{min(gaps) * 1e3:g}–{max(gaps) * 1e3:g} mm.")
        if big:
            lost_big = sum(not r["levitated"] for r in big)
            txt += f" {lost_big} of the {len(big)} {step_mm * 1e3:g} µm rows above strike a yoke or lose a ball."
        others = []
        if fb and fb.get("floor"):
            others.append(f"bare stability (ζ ≥ 0) allows S = {fb['floor']:.3g} ({step_mm * fb['floor']:.2g} mm)")
        rd = t["designs"].get("radius-full")
        if _ok(rd):
            others.append(f"the committed radius design (ζ ≥ {rd['spec']['min_damping']:g}) has S = "
                          f"{rd['static_sensitivity']:.3g}")
        for tau in sorted({f["derivative_filter_s"] for f in s["static_sensitivity_floors"]}):
            if math.isclose(tau, rig["derivative_filter_s"]):
                continue
            ft = _floor(s, e0["spec"]["min_damping"], tau)
            if ft and ft.get("floor"):
                others.append(f"at ζ ≥ {e0['spec']['min_damping']:g} with τ = {tau * 1e3:g} ms the floor is "
                              f"{ft['floor']:.3g}")
        txt += (" That floor holds only at ζ ≥ {:g} and τ = {:g} ms: ".format(e0["spec"]["min_damping"],
                                                                          rig["derivative_filter_s"] * 1e3)
                + "; ".join(others) + ". The nonlinear check (`validate_design`) on each floor design: "
                + "; ".join(f"ζ ≥ {f['min_damping']:g}, τ = {f['derivative_filter_s'] * 1e3:g} ms: "
                            + ("passed" if f.get("nonlinear_check_passed") else "fails")
                            for f in s["static_sensitivity_floors"] if f.get("floor")) + ".")
        servo = [d for d in t["designs"].values() if _ok(d) and d["spec"]["model"] == "servo" and d.get("simulation")]
        if servo:
            sv = [d["static_sensitivity"] for d in servo]
            txt += (f" The servo-model designs have S = {min(sv):.3g}–{max(sv):.3g}, and "
                    f"{sum(not d['simulation']['passed'] for d in servo)} of {len(servo)} fail the nonlinear check.")
        L.append(txt)
    small = [r for r in rows if r["levitated"] and math.isclose(r["value_m"], rig["sensor_resolution_m"])]
    if small:
        dev = max(abs(v - r["linear_final_displacement_m"][b]) / abs(r["linear_final_displacement_m"][b])
                  for r in small for b, v in r["final_displacement_m"].items())
        L.append(f"- At {res_um:g} µm every levitated row settles within {_pct(dev, 0)} of the linear prediction. "
                 "Either the real rig's parameters differ from the printed ones, or the paper's step was smaller or "
                 "entered elsewhere than the paper says.")
    L += ["", f"## Derivative filter and quantisation (at rest, {s['duration_s']:g} s)", "",
          "| design | τ [ms] | linear full model | nonlinear, quantised | servo at its speed limit [s] |",
          "|---|---|---|---|---|"]
    for f in s["filter_study"]:
        L.append(f"| {f['design']} | {f['tau_s'] * 1e3:g} | "
                 f"{'stable' if f['linear_full_model_stable'] else 'unstable'} "
                 f"| {'levitated' if f['levitated_at_rest_with_quantisation'] else '**' + str(f['failure']) + '**'} | "
                 f"{f['servo_saturation_time_s']:.3g} |")
    lost = [f for f in s["filter_study"]
            if f["linear_full_model_stable"] and not f["levitated_at_rest_with_quantisation"]]
    vmax = rig["servo_max_speed_rad_s"]
    L += ["", f"Linear stability is not enough: {len(lost)} rows are stable on the linear full model and lose a ball "
          "at rest (" + ", ".join(f"{f['design']} at τ = {f['tau_s'] * 1e3:g} ms" for f in lost) + "). The "
          f"quantisation steps reach the servo as angle spikes of kd·{res_um:g} µm/(τ + T); the column shows how long "
          f"the servo ran at its speed limit ({vmax * 60 / (2 * math.pi):.4g} r/min). `problems/sun2018.yaml` uses "
          f"τ = {rig['derivative_filter_s'] * 1e3:g} ms and tunes on the `full` model.", ""]
    mcs = s["monte_carlo"]
    any_mc = next(iter(mcs.values()), {"trials": 0, "seed": None})
    L += [f"## Monte Carlo ({any_mc['trials']} trials, seed {any_mc['seed']}, {s['duration_s']:g} s, at rest, design "
          "`full-default`)", "", "| uncertainty box | levitated | failures | worst trial |", "|---|---|---|---|"]
    for label, mc in mcs.items():
        w = mc["worst_trial"]
        L.append(f"| {label} ({_box_text(mc['box_rel'])}) | {_pct(mc['levitated_fraction'], 1)} | "
                 f"{', '.join(f'{k}: {v}' for k, v in mc['failures'].items()) or '—'} | "
                 f"#{w['trial']}: {w['failure'] or 'levitated'} |")
    if "file" in mcs and "rows" in e0:
        k = mcs["file"]["box_rel"]["force_constant"]
        shift = math.sqrt(1 + k) - 1
        # the effective gap Δd_j + d_j = sin θ0 sqrt(k_j/(m_j g)) scales with sqrt(k); the measured gap d_j moves by
        # all of that change (Δd_j is fixed)
        eff = [d + c for d, c in zip(rig["equilibrium_gaps_m"], rig["gap_compensation_m"])]
        moves = ", ".join(f"{shift * e * 1e3:.2g} mm" for e in eff)
        L += ["", f"With the file's box {_pct(mcs['file']['levitated_fraction'], 1)} of the trials levitate: a "
              f"{_pct(k, 0)} error in k_j moves ball j's equilibrium gap by {_pct(shift, 1)} of its effective gap "
              f"Δd_j + d_j (which ∝ sqrt(k)): {moves} for the two balls, which the PD loop, holding both balls with "
              f"one angle and no integral action, amplifies by S = {e0['static_sensitivity']:.3g}."
              + (f" In the tight box {_pct(mcs['tight']['levitated_fraction'], 1)} levitate." if "tight" in mcs else "")
              + " A PD design on this rig needs its parameters known far better than the file's box, or an integral "
              "action / a reference that follows the true equilibrium."]
    L.append("")
    return "\n".join(L)


def render_robustness(r: dict, t: dict) -> str:
    rows = r["rows"]
    status = {n: d.get("cli_status", d["status"]) for n, d in t["designs"].items()}
    samples = {x["robustness_radius_samples"] for x in rows if x["robustness_radius_samples"]}
    c = r["noise_check"] or {}
    L = ["# sun2018: robustness of every design", "",
         f"Produced by `{COMMAND}` from `tuner check PARAMS --gains … --model M --json` per design. Margins with the "
         "loop broken at the angle command; gain margin = factors on L (the open loop is unstable, so the lower one "
         "matters); ρ = largest uniform relative perturbation of masses, force constants and θ0 that keeps the loop "
         f"stable (bisection on vertices and {', '.join(str(x) for x in sorted(samples)) or 'no'} samples); noise = "
         "RMS of the angle command from the sensor's quantisation through the discrete PD "
         "law. Undefined metrics (unstable loops) are shown as —.", "",
         "*Status* is what `tuner tune` reports for the design (`tuning.md`); the published gains are not tuned.", "",
         "| design | status | model | α [1/s] | ζ | S | GM low | GM high | PM [deg] | delay margin [ms] | disk | Ms | "
         "ρ | noise [rad] |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in rows:
        m = x["margins"]
        gl, gh = (m["gain_margin"] or [None, None])
        L.append(f"| {x['design']} | {status.get(x['design'], '—')} | {x['model']} | {x['decay_rate_1_s']:.4g} | "
                 f"{x['min_damping']:.3f} | "
                 f"{x['static_sensitivity']:.3g} | {_f(gl)} | {_f(gh) if m['gain_margin'] else '—'} | "
                 f"{_f(m['phase_margin_deg'])} | "
                 f"{_f(None if m['delay_margin_s'] is None else m['delay_margin_s'] * 1e3)} | "
                 f"{_f(m['disk_margin'])} | {_f(m['sensitivity_peak'])} | {_f(x['robustness_radius'])} | "
                 f"{x['noise_angle_rms_rad']:.3g} |")
    if c:
        L += ["", f"Noise check on the default design ({c['sensor_resolution_m'] * 1e6:g} µm quantisation): predicted "
              f"{c['predicted_rms_rad']:.3g} rad RMS, simulated {c['simulated_rms_rad']:.3g} rad RMS ({c['note']}, "
              f"{c['duration_s']:g} s)."]
    L.append("")
    ok = [x for x in rows if x["margins"]["disk_margin"] is not None]
    if ok:
        dm = [x["margins"]["disk_margin"] for x in ok]
        pm = [x["margins"]["phase_margin_deg"] for x in ok if x["margins"]["phase_margin_deg"] is not None]
        rho = [x["robustness_radius"] for x in ok if x["robustness_radius"] is not None]
        gl = [1 - x["margins"]["gain_margin"][0] for x in ok if x["margins"]["gain_margin"]]
        dl = [x["margins"]["delay_margin_s"] for x in ok if x["margins"]["delay_margin_s"] is not None]
        L.append(f"What it says: every design here is fragile. Over the {len(ok)} stable rows the disk margin is "
                 f"{min(dm):.3g}–{max(dm):.3g}"
                 + (f", the phase margin {min(pm):.3g}–{max(pm):.3g}°" if pm else "")
                 + (f" and ρ {_pct(min(rho), 2)}–{_pct(max(rho), 2)}" if rho else "")
                 + (f"; a loss of loop gain of {_pct(min(gl), 0)}–{_pct(max(gl), 0)} (GM low) or an extra delay of "
                    f"{min(dl) * 1e3:.2g}–{max(dl) * 1e3:.2g} ms (delay margin) destabilises the loop"
                    if gl and dl else "")
                 + ". That is the price of one input for two nearly alike balls (a1 ≈ a2). `margins-*.png` show the "
                 "Nyquist and Bode plots with the margins marked.")
    by = {(x["design"], x["model"]): x for x in rows}
    fd, mf, rf = by.get(("full-default", "full")), by.get(("margin-full", "full")), by.get(("radius-full", "full"))
    if fd and mf and fd["margins"]["disk_margin"] and mf["margins"]["disk_margin"]:
        L += ["", "Tuning *for* the margin: `tuner tune --objective margin` maximises the disk margin subject to the "
              "same ζ, α and S constraints (the disk condition imposed on a frequency grid in the NLP, the reported "
              "value from a dense check). On the full model it changes the disk margin of the default design from "
              f"{fd['margins']['disk_margin']:.3g} to {mf['margins']['disk_margin']:.3g}, with α from "
              f"{fd['decay_rate_1_s']:.4g} to {mf['decay_rate_1_s']:.4g} 1/s."
              + (f" `--objective radius` maximises ρ itself (bisection on the box radius, each step the vertex design "
                 f"of that box): the `radius-full` design has sampled ρ = {rf['robustness_radius']:.3g} against "
                 f"{fd['robustness_radius']:.3g} for the default." if rf and rf["robustness_radius"] and
                 fd["robustness_radius"] else "")]
    L.append("")
    return "\n".join(L)


def render_findings(J: dict) -> str:
    """The findings, as Markdown bullets: the README block and the results/README.md summary."""
    c, p, a, t, s = J["coefficients"], J["published-gains"], J["paper-audit"], J["tuning"], J["simulation"]
    D = t["designs"]
    mm = ", ".join(f"{n} {v * 100:+.1f} %" for n, v in c["equilibrium_mismatch"].items())
    B = [f"- The paper's printed a21, a43, b1, b2 are "
         f"{'reproduced' if all(c['reproduced_at_stated'].values()) else '**not all reproduced**'} at the stated gaps, "
         f"which are not an equilibrium (lift − weight, relative: {mm}); at the true equilibrium b1 = b2 = 2g·cot θ0 = "
         f"{c['two_g_cot_theta0']:.2f} m/(s²·rad)."]
    sy = a["symbolic"]
    wrong = [f"eq. 23's {({'c3': 'a3', 'c2': 'a2', 'c1': 'a1', 'c0': 'a0'})[k]}" for k, v in sy["eq23"].items()
             if not v["holds"]]
    labels = {"eq26": "eq. 26", "eq27": "eq. 27", "eq28": "eq. 28", "eq29": "eq. 29", "eq30": "eq. 30",
              "derived_kp1_bound": "the kp1 bound of section 4", "derived_kp2_bound": "the kp2 bound of section 4",
              "derived_kd1kp2_minus_kd2kp1_positive": "the step kd1kp2 − kd2kp1 > 0",
              "eq31_or_eq32_as_printed": "conditions 31/32"}
    for k, st in a["statements"].items():
        v = _statement_verdict(st, a["exact_counterparts"][k])
        if v.startswith("**"):
            wrong.append(f"{labels[k]} ({v.split('**')[1]})")
    e20 = sy["eq20"]
    if not e20["holds"]:
        wrong.append(f"eq. 20 (exact only when {_exact_when(e20)})")
    if not sy["eq18"]["printed_sign_holds"]:
        wrong.append("eq. 18 (sign of a22)")
    B.append("- Printed formulas that do not hold (sympy and " + f"{a['stable_samples'] + a['unstable_samples']} "
             "random samples; `results/sun2018/paper-audit.md`): " + "; ".join(wrong) + ".")
    readings = list(dict.fromkeys(r["reading"] for r in p["rows"]))
    n_stable = sum(r["stable"] for r in p["rows"])
    B.append(f"- The published gains are stable in {n_stable} of {len(p['rows'])} combinations of unit reading, "
             "model and operating point on the paper's own model; unstable poles at the stated gaps (ideal model): "
             + "; ".join(f"{rd}: {_unstable_poles(_row(p, rd)['poles_1_s'])} 1/s" for rd in readings) + ".")
    d5 = D.get("decay-zeta0.5")
    if _ok(d5):
        B.append("- With the servo loop the poles' sum is fixed by kd3/J, "
                 f"so α ≤ {d5['limits']['max_decay_rate_1_s']:.4f} "
                 f"1/s: the ζ ≥ {d5['spec']['min_damping']:g} design reaches {d5['decay_rate']:.4f} 1/s.")
    servo = [d for d in D.values() if _ok(d) and d["spec"]["model"] == "servo" and d.get("simulation")]
    fd = D.get("full-default")
    rig = s["rig"]
    e0 = s["experiments"]["sun2018"]
    f0 = _floor(s, e0["spec"]["min_damping"], rig["derivative_filter_s"])
    fb = _floor(s, 0.0, rig["derivative_filter_s"])
    taus = [f for f in s["static_sensitivity_floors"]
            if not math.isclose(f["derivative_filter_s"], rig["derivative_filter_s"]) and f.get("floor")]
    txt = ("- The nonlinear simulation is stricter than the eigenvalues: "
           f"{sum(not d['simulation']['passed'] for d in servo)}"
           f" of the {len(servo)} servo-model designs lose a ball with the {rig['sensor_resolution_m'] * 1e6:g} µm "
           f"quantisation (`tuner tune` reports them `verification_failed`)")
    if fd:
        tau_fd = fd.get("derivative_filter_s") or rig["derivative_filter_s"]
        txt += (f"; the file's design ({_spec_text(fd['spec'])}, {fd['spec']['objective']}, τ = {tau_fd * 1e3:.3g} ms) "
                f"is `{fd.get('cli_status', fd['status'])}`")
    txt += "."
    if f0 and f0.get("floor"):
        txt += (f" One input holding two nearly alike balls has a large static sensitivity: at ζ ≥ "
                f"{e0['spec']['min_damping']:g}, τ = {rig['derivative_filter_s'] * 1e3:g} ms the smallest S "
                f"`tuner tune` reaches is {f0['floor']:.3g}"
                + (f" (with bare stability, ζ ≥ 0: {fb['floor']:.3g}" if fb and fb.get("floor") else " (")
                + "".join(f"; at τ = {f['derivative_filter_s'] * 1e3:g} ms: {f['floor']:.3g}" for f in taus) + ").")
    B.append(txt)
    sv = J.get("survival") or {}
    sd = sv.get("designs") or {}

    def _worst(name):
        w = (sd.get(name) or {}).get("worst") or {}
        return ", ".join(f"{k} {e['max_magnitude'] * 1e6:.3g} µm ({e['ball']} {e['sign']}, {e['failure_mode']}, "
                         f"{e['bound_by']})" for k, e in w.items() if k in ("sensor", "reference")
                         and e.get("max_magnitude") is not None)
    if sd.get("full-default") and sd.get("decay-full-S50"):
        B.append(f"- Survival (`tuner survive`, `results/sun2018/survival.md`): the main job's design survives, worst "
                 f"case over both balls and signs, {_worst('full-default')}; the decay design of the previous "
                 f"spec survives {_worst('decay-full-S50')}.")
    ic = sv.get("independent_check") or {}
    if ic.get("spec_check"):
        d = ic["by_phases"][str(ic["phases"])]
        sc = ic["spec_check"]
        runs = sum(x["independent_runs"] + x["tuner_runs"] for x in sc)
        failed = sum(x["independent_failed"] + x["tuner_failed"] for x in sc)
        sp = [x for x in ic.get("step_spread", []) if x is not None]
        dd = ic["by_phases"].get(str(results_extra.PHASES))
        B.append(f"- Independent check (`scripts/independent/sim.py`, no code shared): on the same integration step "
                 f"({ic['substeps']} RK4 steps a sample) its bisection and `tuner survive` agree within "
                 f"{ic['tolerance'] * 100:g} % in "
                 + (f"{dd['within_tolerance']} of {dd['cases']} cases at `tuner survive`'s default of "
                    f"{results_extra.PHASES} phases (largest {dd['largest_difference'] * 100:.2g} %) and in "
                    if dd and results_extra.PHASES != ic["phases"] else "")
                 + f"{d['within_tolerance']} of {d['cases']} cases at {ic['phases']} "
                 f"phases (largest {d['largest_difference'] * 100:.2g} %)"
                 + "".join(f"; beyond it {results_extra.diagnosis_brief(r)}" for r in d["rows"] if r.get("diagnosis"))
                 + (f"; changing the step moves a limit by up to {max(sp) * 100:.2g} % (chaotic edge; worst "
                    "sensor offset " + ", ".join(
                        f"{min(v for v, r in zip(ic['by_substeps'][str(n)], d['rows']) if r['kind'] == 'sensor') * 1e6:.3g}"  # noqa: E501
                        for n in ic["step_set"])
                    + f" µm at {', '.join(str(n) for n in ic['step_set'])} steps)" if sp else "")
                 + ". The file's ±" + "/".join(f"{m * 1e6:g}" for m in sorted({r["magnitude"] for r in sc[0]["runs"]}))
                 + f" µm specification at {sc[0]['phases']} "
                 f"phases and {', '.join(str(x['substeps']) for x in sc)} steps in both simulators: {failed} of "
                 f"{runs} runs failed"
                 + (f"; from 50 to 100 % of it: {sum(r['failed'] for r in ic['below_spec']['rows'])} of "
                    f"{sum(r['runs'] for r in ic['below_spec']['rows'])}" if ic.get("below_spec") else "") + ".")
    s60 = sv.get("step60")
    if s60:
        n_ok = sum(r["survived"] for r in s60["runs"])
        B.append(f"- The paper's {s60['magnitude_m'] * 1e6:g} µm step: {n_ok} of {len(s60['runs'])} simulated runs "
                 "(every design, ball, sign, reference step and sensor offset) survive it; failures: "
                 + ", ".join(f"{k} {v}" for k, v in s60["failures"].items()) + ".")
    mcs = s["monte_carlo"]
    if "file" in mcs:
        B.append(f"- Monte Carlo over the file's uncertainty box ({_box_text(mcs['file']['box_rel'])}): "
                 f"{_pct(mcs['file']['levitated_fraction'], 1)} of {mcs['file']['trials']} trials levitate"
                 + (f"; {_pct(mcs['tight']['levitated_fraction'], 1)} in a tight box "
                    f"({_box_text(mcs['tight']['box_rel'])})"
                    if "tight" in mcs else "") + ".")
    tb = t.get("three_balls")
    if tb:
        B.append(f"- `problems/three-balls.yaml` ({tb['n_balls']} balls): `tuner tune` reports `{tb['cli_status']}`"
                 + (f" (S = {tb['static_sensitivity']:.3g} at its design)" if tb.get("static_sensitivity") else "")
                 + (f": {tb['reason']}" if tb.get("reason") else "") + ".")
    return "\n".join(B)


RESULTS_FILES = [
    ("coefficients.md`, `.json", "printed a21, a43, b1, b2 beside `tuner model` at the stated gaps and at the true "
                                 "equilibrium; the equilibrium mismatch of the stated gaps"),
    ("paper-audit.md`, `.json", "every printed formula of sections 3–4 and the conclusion's sign rule, checked with "
                                "sympy and over random rigs, with computed verdicts"),
    ("published-gains.md`, `.json", "the published gains through `tuner check` under every model, operating point "
                                    "and unit reading: verdict, unstable poles, failed conditions"),
    ("region-ideal.png`, `region-servo.png", "slices of the stabilising region through a reference design "
                                             "(`tuner.analysis.region.reference_gains`), with the exact kp polyhedron"),
    ("region-through-published.png", "the same slices through the published gains (ideal model, stated gaps)"),
    ("region-through-tuned.png", "slices (servo model) through the decay design, every tuned design marked"),
    ("tuning.md`, `.json`, `gains/*.yaml", "the tuned designs with the status `tuner tune` reports, poles, limits, "
                                           "multi-start agreement and the nonlinear check"),
    ("simulation.md`, `.json`, `step-*.png", "section 5.2 in simulation (`tuner simulate`), the derivative-filter "
                                             "study, Monte Carlo, the static-sensitivity floors"),
    ("robustness.md`, `.json`, `margins-*.png", "every design and the published gains through `tuner check`: "
                                                "margins, ρ, noise"),
    ("survival.md`, `.json`, `survival-*.png", "the survival envelope of every design (`tuner survive`), the linear "
                                               "predictor beside it, trade-off curves, the paper's 60 µm step, the "
                                               "independent simulator's check (like for like, the integration step, "
                                               "the specification at 64 phases and below it)"),
    ("discrete.md`, `.json`, `zplane.png", "every design on the Padé (full) and the sampled (discrete) loop, the "
                                           "largest sample time each tolerates, z-plane poles"),
    ("controller.yaml", "the exported controller for the default design (`tuner-controller`, timestamp fixed)"),
    ("conditioning.md`, `.json", "`python scripts/conditioning_results.py` (about 8 minutes on a slow 2-core "
     "machine; not run by this script): how far the envelope, the mean limit and the integrated limit "
     "(`survive --fraction-phases`) move when a design is perturbed at 1e-12 and 5e-8"),
]


def render_results_readme(J: dict) -> str:
    t = J["tuning"]
    L = ["# Results", "", "Everything here is produced by one command, from the repository root (it needs the test "
         "extra, for sympy):", "", "```bash", f".venv/bin/{COMMAND}", "```", "",
         "Options: `--problems DIR` (default: the checkout's `problems/`), `--out DIR` (default: `results/`), "
         "`--readme FILE` (the README whose findings block it rewrites; default: the checkout's `README.md`), "
         "`--no-plots`, `--starts N`.", "",
         "Every number in the Markdown files is rendered from the JSON written in the same run. "
         "`tests/test_results.py` re-renders the Markdown and the README block from the committed JSON and "
         "recomputes the JSON (cheap parts fully, expensive parts at the committed gains); after a change that "
         "moves them, rerun the command and commit its output.", "",
         "## sun2018/ — the paper's rig", "", "| file | what |", "|---|---|"]
    for f, what in RESULTS_FILES:
        L.append(f"| `{f}` | {what} |")
    L += ["", "Tuned designs: " + ", ".join(f"`{n}` ({_spec_text(d['spec'])}, {d['spec']['objective']})"
                                            for n, d in t["designs"].items()) + ".", "",
          "## rig-as-built/ — the rig as built, before any design", "",
          "| file | what |", "|---|---|",
          "| `startup.md`, `.json`, `.png` | the start-up bound of the file's uncertainty box: which rigs no "
          "controller lifts from the setpoints, for any command and within the servo's speed limit, the largest box "
          "and each tolerance alone, and the main job's controller against it; made by the `tuner startup` command "
          "written at the top of `startup.md` |",
          "| `calibration.json`, `sun2018-calibrated.yaml` | `tuner calibrate problems/sun2018.yaml "
          "problems/sun2018-liftoff.yaml --speed --out results/rig-as-built/sun2018-calibrated.yaml --force --json`: "
          "the fit of the synthetic lift-off data, the calibrated file, the precision the bound needs |",
          "| `calibration-plan.json` | `tuner calibrate-plan problems/sun2018.yaml "
          "results/sun2018/gains/full-default.yaml --stops 3e-3,2e-3,1.2e-3 --angle-sd 0.01 --gap-sd 2e-6 --rigs 299 "
          "--seed 1 --json`: calibrate, then run the main job's gains, on 299 rigs of the box |",
          "| `robust.json`, `robust.md`, `robust-gains-*.yaml`, `robust-controller-*.yaml` | "
          + robust_commands() + " (about 13 minutes a scale, one command per controller structure): per box scale of "
          "the calibrated file, `tune --structure S --robust-rigs 200` with its held-out certificate on 299 fresh "
          "rigs, and the main job's nominal design on the same rigs (`validate --spec`); a certified design and its "
          "exported controller where one was found (docs/robust.md, docs/structures.md) |",
          "| `procedure.json`, `procedure.md`, `liftoff-*.yaml`, `sun2018-calibrated-*.yaml`, `procedure-*.yaml` | "
          "`python scripts/procedure_results.py` (minutes to half an hour a structure): lift-off procedures "
          "simulated on the example's rig and calibrated, the least precise one within each structure's certified "
          "scale, and `tune --robust-rigs 200` on its calibrated file |",
          "| `truth.json`, `truth.md` | `python scripts/truth_rig.py` (seconds; after the two scripts above): the rig "
          "behind the synthetic lift-off data (known exactly): how far the calibrated model is from it, and every "
          "design above on it |",
          "| `start-from-stops.json`, `.md`, `.png` | `python scripts/start_from_stops.py` (seconds): each shipped "
          "controller file engaged with both balls on stops below their setpoints (`simulate --lift-off`), the "
          "servo at θ0 or at 0°: from which stops it lifts the balls and holds them |", "",
          "## Headline findings", "", render_findings(J) + startup_findings(), ""]
    return "\n".join(L)


NAMES = ("coefficients", "published-gains", "paper-audit", "tuning", "simulation", "robustness", "survival",
         "discrete")


def render_all(J: dict) -> dict[str, str]:
    """Every Markdown file of results/sun2018/ from the JSON objects alone."""
    return {"coefficients.md": render_coefficients(J["coefficients"]),
            "published-gains.md": render_published(J["published-gains"]),
            "paper-audit.md": render_audit(J["paper-audit"], J["coefficients"]),
            "tuning.md": render_tuning(J["tuning"]),
            "simulation.md": render_simulation(J["simulation"], J["tuning"]),
            "robustness.md": render_robustness(J["robustness"], J["tuning"]),
            "survival.md": results_extra.render_survival(J["survival"]),
            "discrete.md": results_extra.render_discrete(J["discrete"])}


def extra_designs(tr: dict, sim: dict) -> dict[str, dict]:
    """The designs of survival.json and discrete.json: every tuned design of sun2018 and the default design of
    sun2018-swapped, with the τ each runs with."""
    out = {n: {"gains": d["gains"], "derivative_filter_s": d.get("derivative_filter_s"), "rig": "sun2018",
               "decay_rate_1_s": d.get("decay_rate"), "objective": d["spec"]["objective"]}
           for n, d in tr["designs"].items() if d.get("gains")}
    sw = sim["experiments"].get("sun2018-swapped") or {}
    if sw.get("gains"):
        out["swapped-default"] = {"gains": sw["gains"], "derivative_filter_s": sw.get("derivative_filter_s"),
                                  "rig": "sun2018-swapped", "decay_rate_1_s": None,
                                  "objective": sw["spec"]["objective"]}
    return out


def load_json(out: Path) -> dict:
    return {n: json.loads((out / "sun2018" / f"{n}.json").read_text()) for n in NAMES}


STARTUP = CHECKOUT / "results" / "rig-as-built" / "startup.json"


def robust_commands() -> str:
    """The commands that made results/rig-as-built/robust.json, one per structure (from the JSON)."""
    robust = STARTUP.parent / "robust.json"
    if not robust.exists():
        return "`python scripts/robust_results.py`"
    import robust_results  # scripts/robust_results.py, which makes robust.json
    return " and ".join(f"`{c}`" for c in robust_results._commands(json.loads(robust.read_text())).values())


def startup_findings() -> str:
    """The bullets of results/rig-as-built/startup.json (written by the `tuner startup` command in its Markdown)."""
    from tuner.report.calibrate import findings as calibration_findings
    from tuner.report.startup import findings

    if not STARTUP.exists():
        return ""
    lines = findings(json.loads(STARTUP.read_text()))
    cal, plan = STARTUP.parent / "calibration.json", STARTUP.parent / "calibration-plan.json"
    if cal.exists():
        lines += calibration_findings(json.loads(cal.read_text()),
                                      json.loads(plan.read_text()) if plan.exists() else None)
    robust = STARTUP.parent / "robust.json"
    if robust.exists():
        import robust_results  # scripts/robust_results.py, which makes robust.json
        lines += robust_results.findings(json.loads(robust.read_text()))
    procedure = STARTUP.parent / "procedure.json"
    if procedure.exists():
        import procedure_results  # scripts/procedure_results.py, which makes procedure.json
        lines += procedure_results.findings(json.loads(procedure.read_text()))
    truth = STARTUP.parent / "truth.json"
    if truth.exists():
        import truth_rig  # scripts/truth_rig.py, which makes truth.json
        lines += truth_rig.findings(json.loads(truth.read_text()))
    stops = STARTUP.parent / "start-from-stops.json"
    if stops.exists():
        import start_from_stops  # scripts/start_from_stops.py, which makes start-from-stops.json
        lines += start_from_stops.findings(json.loads(stops.read_text()))
    return "\n" + "\n".join(lines + study_findings())


def study_findings() -> list[str]:
    """The bullet of results/studies/rig-as-built (its committed table, made by the command in its summary.md)."""
    d = STARTUP.parent.parent / "studies" / "rig-as-built"
    if not (d / "table" / "results.parquet").exists():
        return []
    import pandas as pd

    from tuner.study import load_study
    from tuner.study.summary import tolerance_held
    st = load_study(d / "study.yaml")
    df = pd.read_parquet(d / "table" / "results.parquet")
    u = st.base_rig.uncertainty
    spec = ", ".join(f"{x.kind} ±{x.magnitude * 1e6:g} µm" for x in st.base_rig.tuning.disturbances)
    groups = tolerance_held(st, df)
    rigs = sorted({p["rigs"] for g in groups for p in g["points"]})
    scales = sorted({p["scale"] for g in groups for p in g["points"]})

    def held(g) -> str:
        v = g["values"]
        name = f"`{v['controller.structure']}` at {v['servo.max_speed_rpm']:g} r/min"
        if g["held"] is None:
            best = max(p["passed"] for p in g["points"])
            return f"{name}: none (at most {best} of {rigs[0]} pass at any scale)"
        s = g["held"]
        return f"{name}: ×{s:.3g} (k ±{100 * s * u.force_constant_rel:.3g} %)"
    return [f"- Tolerance × structure × servo speed (`results/studies/rig-as-built/`, {len(df)} points on Dask: "
            f"`problems/sun2018.yaml`'s box scaled by {len(scales)} factors from ×{scales[0]:.3g} to "
            f"×{scales[-1]:.3g}; each structure's survive design of the nominal rig for each servo speed limit, with "
            f"a CMA-ES budget of {st.tuning['survive_generations']} generations; the file's acceptance check ({spec}, "
            f"each ball, both signs, {st.certificate['phases']} phases, and rest) on {rigs[0]} fresh rigs of each "
            "point's box): the largest scale up to which every rig passed — "
            + "; ".join(held(g) for g in groups) + "."]


def readme_block(J: dict) -> str:
    return f"{MARKERS[0]}\n{render_findings(J)}{startup_findings()}\n{MARKERS[1]}"


def replace_block(text: str, block: str) -> str:
    pat = re.compile(re.escape(MARKERS[0]) + ".*?" + re.escape(MARKERS[1]), re.S)
    if not pat.search(text):
        raise SystemExit(f"README has no {MARKERS[0]} … {MARKERS[1]} block")
    return pat.sub(lambda _m: block, text)


def write_markdown(out: Path, readme: Path | None) -> None:
    J = load_json(out)
    for name, text in render_all(J).items():
        (out / "sun2018" / name).write_text(text)
        print(f"wrote {out / 'sun2018' / name}")
    (out / "README.md").write_text(render_results_readme(J))
    print(f"wrote {out / 'README.md'}")
    if readme is not None:
        readme.write_text(replace_block(readme.read_text(), readme_block(J)))
        print(f"updated the findings block of {readme}")


def _json_scalar(o):
    """numpy scalars (a count summed from booleans, a bool of a comparison) as the Python number they hold."""
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    ap.add_argument("--problems", default=str(CHECKOUT / "problems"),
                    help="directory with sun2018.yaml, sun2018-swapped.yaml, three-balls.yaml "
                         "(default: the checkout's)")
    ap.add_argument("--out", default=str(CHECKOUT / "results"), help="results directory (default: the checkout's)")
    ap.add_argument("--readme", default=str(CHECKOUT / "README.md"),
                    help="README whose findings block is rewritten ('' to skip; default: the checkout's)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    ap.add_argument("--starts", type=int, default=24, help="multi-start count of each tuned design")
    ap.add_argument("--render-only", action="store_true", help="re-render the Markdown from the JSON in --out")
    args = ap.parse_args(argv)
    problems, root = Path(args.problems), Path(args.out)
    readme = Path(args.readme) if args.readme else None
    if args.render_only:
        write_markdown(root, readme)
        return 0
    out = root / "sun2018"
    out.mkdir(parents=True, exist_ok=True)
    rig = load_rig(problems / "sun2018.yaml")
    objs = {"coefficients": coefficients(problems), "published-gains": published_audit(problems),
            "paper-audit": paper_audit(problems)}
    tr = objs["tuning"] = tuning_results(problems, starts=args.starts)
    gdir = out / "gains"
    gdir.mkdir(exist_ok=True)
    from tuner.model.design import Design
    from tuner.model.gainsfile import dump_design
    for name, d in tr["designs"].items():
        if d["gains"]:       # the whole design (tuner-gains/2): with the τ it was tuned with, else its rig's own
            drig = rig_of(rig, d)
            (gdir / f"{name}.yaml").write_text(dump_design(Design.of_rig(Gains.from_vector(d["gains"]), drig), drig))
    objs["simulation"] = simulation_results(problems, out, plots=not args.no_plots, tr=tr)
    objs["robustness"] = robustness_results(problems, tr, out, plots=not args.no_plots)
    xd = extra_designs(tr, objs["simulation"])
    objs["survival"] = results_extra.survival_results(problems, xd, out, plots=not args.no_plots)
    objs["discrete"] = results_extra.discrete_results(problems, xd, out, plots=not args.no_plots)
    from tuner.export import build_export, write_export
    fd = tr["designs"]["full-default"]
    if fd["gains"] is not None and fd.get("cli_status") == "optimal":
        tau = fd.get("derivative_filter_s")        # the tuned τ goes into the file, as `tune --export` writes it
        write_export(build_export(rig_of(rig, fd), Gains.from_vector(fd["gains"]), timestamp="2026-12-12T00:00:00Z",
                                  spec=fd["spec"] | ({} if tau is None else {"derivative_filter_s": tau}), trials=200,
                                  seed=2018, allow_failed_validation=True),
                     out / "controller.yaml", force=True)
        # the default design levitates in few of the uncertainty box's Monte Carlo trials: the file records
        # that (validation.passed false, forced true) rather than being withheld from the results
        print(f"wrote {out / 'controller.yaml'}")
    else:
        print(f"no controller.yaml: full-default is {fd.get('cli_status', fd['status'])}")
    # every JSON is serialised before any is written: a value json cannot take leaves no file half-replaced
    from tuner.provenance import provenance
    prov = provenance()     # the code and the library releases that made these numbers (constraints/pinned.txt)
    texts = {name: json.dumps({**obj, "provenance": prov}, indent=1, default=_json_scalar) + "\n"
             for name, obj in objs.items()}
    for name, text in texts.items():
        (out / f"{name}.json").write_text(text)
        print(f"wrote {out / name}.json")
    write_markdown(root, readme)
    if not args.no_plots:
        from tuner.analysis.region import gain_box, reference_gains
        from tuner.report.plots import plot_region_slices
        from tuner.report.region import polyhedron_report

        pub = Gains.from_vector(PUBLISHED)
        lin = linearise(operating_point(rig, "equilibrium"))
        ref = reference_gains(lin)
        for model in ("ideal", "servo"):
            path = plot_region_slices(lin, model, ref, gain_box(lin), out / f"region-{model}.png",
                                      polyhedron=polyhedron_report(lin, ref.kd, gain_box(lin)),
                                      marks=[("published", pub, "r*")])
            print(f"wrote {path}")
        d5 = tr["designs"]["decay-zeta0.5"]["gains"]
        tuned = Gains.from_vector(d5) if d5 is not None else ref
        marks = [("published", pub, "r*")] + [
            (n, Gains.from_vector(d["gains"]), st) for (n, d), st in
            zip(((n, d) for n, d in tr["designs"].items() if d["gains"]), ("bs", "m^", "cD", "yv", "ko"))]
        path = plot_region_slices(lin, "servo", tuned, gain_box(lin), out / "region-through-tuned.png", marks=marks)
        print(f"wrote {path}")
        lin_s = linearise(operating_point(rig, "stated"))
        path = plot_region_slices(lin_s, "ideal", pub, gain_box(lin_s), out / "region-through-published.png")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
