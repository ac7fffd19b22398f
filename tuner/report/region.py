"""The report of ``tuner region``: slices, the kp polyhedron and the volume fraction of one rig.

Built from :mod:`tuner.analysis.region` (the computations); the plot from :mod:`tuner.report.plots`.
Exports :func:`region_report`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .. import limits
from ..analysis.region import GainBox, gain_box, kp_polyhedron, reference_gains, volume_fraction
from ..errors import TunerInputError
from ..model.closed_loop import Gains, default_model
from ..model.gainsfile import load_design
from ..model.plant import LinearModel, linearise, operating_point
from ..model.rig import load_rig
from ..tuning.backends.cvxpy_backend import chebyshev_centre

__all__ = ["region_report", "polyhedron_report"]


def _marks(files, rig, at: str, model: str) -> list[tuple[dict, Gains]]:
    """Each ``--mark`` file read as a design (``tuner-gains/1`` or ``/2``): its report entry and its gains.

    The map is of the parameter file's time constants; a design with its own τ is labelled with it, and its
    ``stable`` is its verdict on the rig that runs it (its own τ), which the map's colour at its gains is not.
    """
    from ..analysis.stability import analyse

    out = []
    for f in files:
        d = load_design(f, rig)
        rig_d = d.apply(rig)
        c, cd = rig.controller, rig_d.controller
        own = c is not None and cd is not None and cd.derivative_filter_s != c.derivative_filter_s
        label = Path(f).stem + (f" (τ = {cd.derivative_filter_s * 1e3:.3g} ms)" if own and cd is not None else "")
        rep = analyse(linearise(operating_point(rig_d, at=at)), d.gains, model)
        out.append(({"file": str(f), "label": label, "gains": [float(x) for x in d.gains.vector],
                     "derivative_filter_s": None if cd is None else cd.derivative_filter_s,
                     "reference_filter_s": None if cd is None else cd.reference_filter_s,
                     "own_derivative_filter": bool(own), "stable": bool(rep.stable),
                     "min_damping": rep.min_damping}, d.gains))
    return out


def _mark_line(m: dict) -> str:
    verdict = "stable" if m["stable"] else "UNSTABLE"
    tau = "" if m["derivative_filter_s"] is None else (
        f" with its own τ = {m['derivative_filter_s'] * 1e3:.4g} ms (the map is of the parameter file's τ)"
        if m["own_derivative_filter"] else f" at the parameter file's τ = {m['derivative_filter_s'] * 1e3:.4g} ms")
    return f"mark {m['label']}: {verdict}{tau}, minimum damping {m['min_damping']:.4f}"


def _parse_fix(text: str | None, lin: LinearModel, base: Gains) -> Gains:
    v = base.vector.copy()
    if not text:
        return base
    names = [f"{k}{j + 1}" for j in range(lin.n_balls) for k in ("kp", "kd")]
    for item in text.split(","):
        if not item.strip():
            continue
        if "=" not in item:
            raise TunerInputError("--fix", "fix", "must be NAME=VALUE pairs like kd1=-40,kd2=45", item)
        k, val = (s.strip() for s in item.split("=", 1))
        if k not in names:
            raise TunerInputError("--fix", k, f"must be one of {', '.join(names)}", k)
        try:
            x = float(val)
        except ValueError:
            raise TunerInputError("--fix", k, "must be a number", val) from None
        if not math.isfinite(x):
            raise TunerInputError("--fix", k, "must be finite", val)
        v[names.index(k)] = x
    return Gains.from_vector(v)


_MARK_STYLES = ("r*", "bs", "m^", "cD", "yv", "ko")



def polyhedron_report(lin: LinearModel, kd, box: GainBox) -> dict:
    """JSON-ready description of the kp polyhedron at ``kd`` and its Chebyshev centre."""
    poly = kp_polyhedron(lin, kd, box)
    cc, rad, info = chebyshev_centre(poly)
    return {"model": "ideal", "kd": list(poly.kd), "vertices": poly.vertices.tolist(), "area_rad2_per_m2": poly.area,
            "halfspaces": [{"name": n, "G": g.tolist(), "h": float(hh)}
                           for n, g, hh in zip(poly.names, poly.G, poly.h)],
            "empty_reason": poly.empty_reason,
            "chebyshev_centre": None if not np.all(np.isfinite(cc)) else cc.tolist(),
            "chebyshev_radius_rad_per_m": rad, "solver": info}


def region_report(args) -> dict:
    """``tuner region``: JSON-ready report (and the optional plot)."""
    rig = load_rig(args.params)
    at = args.at or rig.tuning.at
    if args.samples > limits.MAX_REGION_SAMPLES:     # before any work (volume_fraction checks it too)
        raise TunerInputError("--samples", "samples", f"must be at most {limits.MAX_REGION_SAMPLES}", args.samples)
    inputs = (args.params, *(args.mark or []))
    if args.plot:                           # refuse before the work
        from .plots import check_plot_target
        check_plot_target(args.plot, force=args.force, inputs=inputs)
    if rig.n_balls < 2:
        raise TunerInputError(args.params, "balls", "must have at least 2 balls for region slices", rig.n_balls)
    if not 10 <= args.resolution <= limits.MAX_REGION_RESOLUTION:
        raise TunerInputError("--resolution", "resolution", f"must be between 10 and {limits.MAX_REGION_RESOLUTION}",
                              args.resolution)
    lin = linearise(operating_point(rig, at=at))
    model = args.model or default_model(rig)
    box = gain_box(lin)
    centre = _parse_fix(args.fix, lin, reference_gains(lin))
    out: dict[str, Any] = {"rig": rig.name, "model": model, "at": at, "gain_names": list(rig.gain_names),
                           "slice_point": [float(x) for x in centre.vector],
                           "box": {"kp_bound_rad_per_m": box.kp_bound, "kd_bound_rad_s_per_m": box.kd_bound}}
    lines = [f"rig {rig.name}, model {model}, at {at}; slices through "
             + ", ".join(f"{n}={v:.6g}" for n, v in zip(rig.gain_names, centre.vector))]
    if rig.n_balls == 2 and np.all(lin.gamma == 0):
        out["kp_polyhedron"] = polyhedron_report(lin, centre.kd, box)
        poly = kp_polyhedron(lin, centre.kd, box)
        cc = out["kp_polyhedron"]["chebyshev_centre"]
        rad = out["kp_polyhedron"]["chebyshev_radius_rad_per_m"]
        if poly.empty_reason:
            lines.append(f"kp slice (ideal model) at kd={poly.kd}: empty — {poly.empty_reason}")
        else:
            lines.append(f"kp slice (ideal model) at kd = ({poly.kd[0]:.6g}, {poly.kd[1]:.6g}) rad·s/m: polygon with "
                         f"{len(poly.vertices)} vertices inside the box, Chebyshev centre kp = ({cc[0]:.6g}, "
                         f"{cc[1]:.6g}) rad/m, radius {rad:.6g} rad/m")
    marks = _marks(args.mark or [], rig, at, model)
    if marks:
        out["marks"] = [m for m, _ in marks]
        lines += [_mark_line(m) for m, _ in marks]
    vf = volume_fraction(lin, model, box, args.samples, args.seed)
    out["volume_fraction"] = vf
    lines.append(f"stabilising fraction of the box |kp| ≤ {box.kp_bound:g} rad/m, |kd| ≤ {box.kd_bound:g} rad·s/m: "
                 f"{vf['fraction']:.3e} (95 % CI {vf['ci95'][0]:.3e} … {vf['ci95'][1]:.3e}, {vf['samples']} samples)")
    if args.plot:
        from .plots import plot_region_slices
        path = plot_region_slices(lin, model, centre, box, args.plot, resolution=args.resolution,
                                  polyhedron=out.get("kp_polyhedron"),
                                  marks=[(m["label"], g, st) for (m, g), st in zip(marks, _MARK_STYLES)],
                                  force=args.force, inputs=inputs)
        out["plot"] = str(path)
        lines.append(f"plot written to {path}")
    out["summary"] = "\n".join(lines)
    return out
