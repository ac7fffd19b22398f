"""results/sun2018/conditioning.{json,md} (scripts/conditioning_results.py): the Markdown is the JSON rendered, the
claims hold in the committed numbers, and (slow) the mean limits recompute within their standard errors on this
machine."""
from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from conftest import ROOT

RESULTS = ROOT / "results" / "sun2018"


def _script():
    spec = importlib.util.spec_from_file_location("conditioning_results", ROOT / "scripts" / "conditioning_results.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def data() -> dict:
    return json.loads((RESULTS / "conditioning.json").read_text())


def test_markdown_is_the_json_rendered(data):
    assert (RESULTS / "conditioning.md").read_text() == _script().render(data) + "\n"


def test_summary_is_the_measurements_summarised(data):
    mod = _script()
    for s in data["sets"]:
        assert mod.summarise(s["measured"]) == s["summary"]
        np.testing.assert_array_equal(mod.perturbed(s["designs"][0], s["epsilon"]), s["designs"])


def test_the_mean_limit_holds_where_the_envelope_moves(data):
    """The claim of docs/survival.md, "A figure that does not move", in the committed numbers: every perturbed
    design's mean limit is within 3 combined standard errors of the unperturbed one, in every case of every set; and
    somewhere the envelope moved by more than the mean limit did (else the comparison shows nothing)."""
    for s in data["sets"]:
        assert all(r["largest_shift_in_standard_errors"] <= 3 for r in s["summary"]), s["name"]
        assert all(r["integrated_largest_shift_in_standard_errors"] <= 3 for r in s["summary"]), s["name"]
        assert max(r["integrated_limit_spread"] for r in s["summary"]) < 0.05, s["name"]
    assert max(r["envelope_spread"] - r["mean_limit_spread"] for s in data["sets"] for r in s["summary"]) > 0.1


@pytest.mark.slow
def test_mean_limits_recompute_within_their_standard_errors(data, shipped_rig):
    """Two designs of the study base point's ε = 1e-12 set, on the grids their envelopes gave (committed): the mean
    limits of every case again, within 3 combined standard errors (bit for bit on the machine that made them; the
    tolerance is the statistic's own, for a machine that rounds differently)."""
    from tuner.model.closed_loop import Gains
    from tuner.sim.fraction import failing_fraction, lattice
    from tuner.sim.simulate import controller_config
    from tuner.sim.survival import SURVIVAL_KINDS

    mod = _script()
    s = next(x for x in data["sets"] if x["name"] == "study base point" and x["epsilon"] == 1e-12)
    m = s["measured"]
    names = list(shipped_rig.ball_names)
    cases = [(k, names.index(b), 1 if sg == "+" else -1) for k, b, sg in m["cases"]]
    assert {k for k, _, _ in cases} <= set(SURVIVAL_KINDS)
    cfg = controller_config(shipped_rig, Gains.from_vector(s["designs"][0]))
    for d in (0, 2):
        g = Gains.from_vector(s["designs"][d])
        ends = np.asarray(m["grid_ends_m"][d])                 # each case's lattice: first, last, points
        N = data["per_octave"]
        k0 = np.round(N * np.log2(ends[:, 0])).astype(int)
        grid = lattice(k0[:, None] + np.arange(int(ends[0, 2]))[None, :], N)
        np.testing.assert_allclose(grid[:, -1], ends[:, 1], rtol=1e-12)
        ff = failing_fraction(shipped_rig, cfg, g.kp, g.kd, s["tau_s"], cases, grid, phases=data["fraction_phases"])
        for (got, got_se), key, key_se in ((ff.integrated_limit(), "integrated_limit_m", "integrated_standard_error_m"),
                                           (ff.mean_limit(), "mean_limit_m", "standard_error_m")):
            want, want_se = np.asarray(m[key][d]), np.asarray(m[key_se][d])
            assert np.all(np.abs(got - want) <= 3 * np.hypot(got_se, want_se)), (d, key, got, want)
    assert mod.FRACTION_PHASES == data["fraction_phases"]
