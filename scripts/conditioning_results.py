"""How far each survival figure moves when the design moves by rounding: the envelope's edge against the mean limit.

    .venv/bin/python scripts/conditioning_results.py          # about 8 minutes on a slow 2-core machine

Writes ``results/sun2018/conditioning.json`` and ``conditioning.md``. For each design of ``SETS`` (the main job's
shipped design and the base point of ``results/studies/paper-rig``), it perturbs the gains at a relative size ε
(five seeded draws: K·(1 + ε·u), u standard normal; ε = 10⁻¹² is what another BLAS kernel does to an NLP's
design, 5·10⁻⁸ what rounding it to 7 digits does) and measures, for the design and every perturbation, what
``tuner survive --kinds sensor,reference --fraction-phases 16`` reports: the 4-phase envelope (bisected to 2 %)
and the mean and integrated limits over 16 phases on the fixed lattice ``tuner survive --fraction-phases`` uses, with
their standard errors. ``tests/test_conditioning_results.py`` re-renders the Markdown and recomputes a part of the JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tuner.model.closed_loop import Gains  # noqa: E402
from tuner.model.rig import load_rig  # noqa: E402
from tuner.provenance import provenance  # noqa: E402
from tuner.sim.fraction import PER_OCTAVE, failing_fraction, fraction_grid  # noqa: E402
from tuner.sim.simulate import controller_config  # noqa: E402
from tuner.sim.survival import first_guess, survival_envelope  # noqa: E402

OUT = ROOT / "results" / "sun2018"
KINDS = ("sensor", "reference")
PHASES, FRACTION_PHASES, TOLERANCE, DRAWS, SEED = 4, 16, 0.02, 5, 1
#: name, what, gains (kp1, kd1, kp2, kd2) [rad/m, rad·s/m], τ [s], perturbation sizes
SETS = (
    ("main job", "the main job's design (results/sun2018/gains/full-default.yaml)",
     (-3519.085297, -35.80658331, 4324.54143, 39.65512699), 0.003482179252, (1e-12,)),
    ("study base point", "the decay design of results/studies/paper-rig's base point (ζ ≥ 0.3, S ≤ 50)",
     (-3368.2456699397694, -37.0605110391752, 4120.651727932442, 40.25465140098872), 0.005, (1e-12, 5e-8)),
)


def perturbed(K, eps: float) -> np.ndarray:
    """The design and its DRAWS perturbations (rows)."""
    rng = np.random.default_rng(SEED)
    K = np.asarray(K, float)
    return np.array([K] + [K * (1 + eps * rng.standard_normal(K.size)) for _ in range(DRAWS)])


def measure(rig, designs: np.ndarray, tau: float) -> dict:
    """The envelope of every design in one call, then each design's failing fraction on its own grid."""
    env = survival_envelope(rig, designs, KINDS, TOLERANCE, derivative_filter_s=[tau] * len(designs),
                            phases=PHASES, predict=False)
    cfg = controller_config(rig, Gains.from_vector(designs[0]))
    guess = np.array([first_guess(rig, k, j) for k, j, _ in env.cases])
    means, ses, grids, areas, area_ses = [], [], [], [], []
    for d, K in enumerate(designs):
        g = Gains.from_vector(K)
        grid = fraction_grid(guess, env.max_magnitude[d], env.failing_magnitude[d], PER_OCTAVE)
        ff = failing_fraction(rig, cfg, g.kp, g.kd, tau, env.cases, grid, phases=FRACTION_PHASES)
        m, s = ff.mean_limit()
        a, sa = ff.integrated_limit()
        means.append(m.tolist())
        ses.append(s.tolist())
        areas.append(a.tolist())
        area_ses.append(sa.tolist())
        grids.append([[float(grid[c, 0]), float(grid[c, -1]), int(grid.shape[1])] for c in range(len(env.cases))])
    return {"cases": [[k, rig.ball_names[j], "+" if s > 0 else "-"] for k, j, s in env.cases],
            "envelope_m": env.max_magnitude.tolist(), "mean_limit_m": means, "standard_error_m": ses,
            "integrated_limit_m": areas, "integrated_standard_error_m": area_ses,
            "grid_ends_m": grids}


def _spread(x: np.ndarray) -> float:
    return float((x.max() - x.min()) / x[0])


def _shift(x: np.ndarray, se: np.ndarray) -> float | None:
    """The largest |x_i − x_0| in combined standard errors (0 where nothing moved, inf where a figure with no spread
    over its runs moved)."""
    d, s = np.abs(x[1:] - x[0]), np.hypot(se[0], se[1:])
    with np.errstate(divide="ignore", invalid="ignore"):
        z = float(np.where(d == 0, 0.0, d / s).max())
    return z if np.isfinite(z) else None          # None: moved, with no spread over the runs to measure it by


def summarise(m: dict) -> list[dict]:
    env, mean, se, area, area_se = (np.asarray(m[k]) for k in (
        "envelope_m", "mean_limit_m", "standard_error_m", "integrated_limit_m", "integrated_standard_error_m"))
    return [{"case": case, "envelope_spread": _spread(env[:, c]), "mean_limit_spread": _spread(mean[:, c]),
             "largest_shift_in_standard_errors": _shift(mean[:, c], se[:, c]),
             "integrated_limit_spread": _spread(area[:, c]),
             "integrated_largest_shift_in_standard_errors": _shift(area[:, c], area_se[:, c])}
            for c, case in enumerate(m["cases"])]


def _z(x: float | None) -> str:
    return "∞ (no spread over the runs)" if x is None else f"{x:.2f}"


def _um(x: float) -> str:
    return f"{x * 1e6:.3g} µm"


def render(data: dict) -> str:
    lines = ["# Which survival figure moves when the design moves by rounding", "",
             f"Made by `{data['command']}`. Each design's gains are perturbed at a relative size ε ({data['draws']} "
             f"seeded draws, K·(1 + ε·u), u standard normal, seed {data['seed']}); ε = 10⁻¹² is what another BLAS "
             "kernel does to an NLP's design, 5·10⁻⁸ what rounding it to 7 digits does. Every design and every "
             "perturbation is measured as `tuner survive --kinds sensor,reference --fraction-phases "
             f"{data['fraction_phases']}` measures it (`docs/survival.md`, \"A figure that does not move\"):",
             "",
             f"- the **envelope**: the largest magnitude all {data['phases']} phases survive, bisected to "
             f"{data['tolerance']:.0%};",
             f"- the **mean limit**: over {data['fraction_phases']} phases, the mean of each phase's first failing "
             f"magnitude on the lattice 2^(k/{data['per_octave']}), from an eighth of the rig's scale of the "
             "disturbance (or half the envelope's limit) to four times it (or twice the first failure);",
             "- the **integrated limit**: on the same runs, the lattice's first magnitude plus the integral of each "
             "run's survival over it, averaged over the runs (`tuner.sim.fraction`): the mean limit where every run "
             "fails above a threshold, but a failing pocket below the edge costs its width, not the rest of the "
             "grid.",
             "",
             "Spread = (largest − smallest) / the unperturbed value, over the design and its perturbations; shift = "
             "the largest |figure − the unperturbed one| in combined standard errors (the runs' spread and the "
             "lattice's cell, `tuner.sim.fraction.standard_error`).",
             ""] + ([f"Standard errors: {data['standard_errors']}.", ""] if data.get("standard_errors") else [])
    for s in data["sets"]:
        lines += [f"## {s['name']}, ε = {s['epsilon']:g}", "", s["what"] + ".", "",
                  "| case | envelope | spread | mean limit (± s.e.) | spread | shift | integrated limit (± s.e.) | "
                  "spread | shift |", "|---|---|---|---|---|---|---|---|---|"]
        m = s["measured"]
        for c, r in enumerate(s["summary"]):
            kind, ball, sign = r["case"]
            lines.append(f"| {kind} {ball} {sign} | {_um(m['envelope_m'][0][c])} | {r['envelope_spread']:.1%} | "
                         f"{_um(m['mean_limit_m'][0][c])} (± {_um(m['standard_error_m'][0][c])}) | "
                         f"{r['mean_limit_spread']:.1%} | {_z(r['largest_shift_in_standard_errors'])} | "
                         f"{_um(m['integrated_limit_m'][0][c])} (± {_um(m['integrated_standard_error_m'][0][c])}) | "
                         f"{r['integrated_limit_spread']:.1%} | "
                         f"{_z(r['integrated_largest_shift_in_standard_errors'])} |")
        worst = {k: max((r[k] for r in s["summary"]), key=lambda v: np.inf if v is None else v)
                 for k in s["summary"][0] if k != "case"}
        lines += ["", f"Largest spread: envelope {worst['envelope_spread']:.1%}, mean limit "
                  f"{worst['mean_limit_spread']:.1%}, integrated limit {worst['integrated_limit_spread']:.1%}; "
                  f"largest shift: mean limit {_z(worst['largest_shift_in_standard_errors'])}, integrated limit "
                  f"{_z(worst['integrated_largest_shift_in_standard_errors'])} combined standard errors.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--render-only", action="store_true",
                    help="re-summarise and re-render the JSON in --out from its measurements (no simulation)")
    args = ap.parse_args(argv)
    if args.render_only:
        data = json.loads((args.out / "conditioning.json").read_text())
        for s in data["sets"]:
            s["summary"] = summarise(s["measured"])
        _write(args.out, data)
        return 0
    rig = load_rig(ROOT / "problems" / "sun2018.yaml")
    t0 = time.perf_counter()
    sets = []
    for name, what, K, tau, epsilons in SETS:
        for eps in epsilons:
            print(f"{name}, eps {eps:g} ...", file=sys.stderr, flush=True)
            designs = perturbed(K, eps)
            m = measure(rig, designs, tau)
            sets.append({"name": name, "what": what, "epsilon": eps, "tau_s": tau, "designs": designs.tolist(),
                         "measured": m, "summary": summarise(m)})
    data = {"command": "python scripts/conditioning_results.py", "phases": PHASES, "fraction_phases": FRACTION_PHASES,
            "per_octave": PER_OCTAVE, "tolerance": TOLERANCE, "draws": DRAWS, "seed": SEED, "sets": sets,
            "wall_time_s": time.perf_counter() - t0, "provenance": provenance()}
    _write(args.out, data)
    return 0


def _write(out: Path, data: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "conditioning.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    (out / "conditioning.md").write_text(render(data) + "\n")
    print(render(data))


if __name__ == "__main__":
    raise SystemExit(main())
