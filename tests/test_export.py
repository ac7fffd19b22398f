"""Controller export: round trip, bit-for-bit simulation, every kind of damage refused, units."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tuner.cli import main
from tuner.controller import RigController
from tuner.export import (UNITS, ControllerRefused, ExportRefused, build_export, canonical_checksum,
                          load_rig_controller, read_controller, verify_file, write_export)
from tuner.simulate import Step, controller_config, simulate
from tuner.stability import Gains

from conftest import PROBLEMS, PUBLISHED

DESIGN = Gains.from_vector([-3372.39, -36.9984, 4125.44, 40.1909])
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "sun2018" / "controller.yaml"


@pytest.fixture(scope="module")
def exported(tmp_path_factory, paper_rig):
    path = tmp_path_factory.mktemp("exp") / "ctl.yaml"
    write_export(build_export(paper_rig, DESIGN, timestamp="2026-01-01T00:00:00Z"), path)
    return path


def test_round_trip_and_units(exported, paper_rig):
    ec = read_controller(exported, paper_rig.sha256)
    assert ec.config == controller_config(paper_rig, DESIGN)
    assert ec.content["units"] == UNITS and ec.content["validation"]["simulation"]["passed"]
    # rig units: degrees per volt; converting back gives the SI gains
    ru = ec.content["rig_units"]
    for g, kp, kd in zip(ru["gains"], DESIGN.kp, DESIGN.kd):
        assert g["kp"] * ru["sensor_V_per_m"] / ru["angle_command_per_rad"] == pytest.approx(kp, rel=1e-12)
        assert g["kd"] * ru["sensor_V_per_m"] / ru["angle_command_per_rad"] == pytest.approx(kd, rel=1e-12)
    assert ru["gain_units"] == {"kp": "deg/V", "kd": "deg*s/V"}


def test_export_is_reproducible(paper_rig):
    a = build_export(paper_rig, DESIGN, timestamp="t")
    b = build_export(paper_rig, DESIGN, timestamp="t")
    assert a == b and a["checksum"]["value"] == canonical_checksum(a)


def test_loaded_controller_simulates_bit_for_bit(exported, paper_rig):
    steps = [Step("reference", 0, 2e-6, 0.05)]
    cfg = controller_config(paper_rig, DESIGN)
    mem = simulate(paper_rig, cfg, steps=steps, duration_s=0.3)
    ctl = load_rig_controller(exported)
    assert isinstance(ctl, RigController)
    shipped = simulate(paper_rig, ctl.config, steps=steps, duration_s=0.3, controller=ctl)
    assert np.array_equal(mem.z, shipped.z) and np.array_equal(mem.theta_ref, shipped.theta_ref)


def _damaged(exported, tmp_path, edit):
    text = exported.read_text()
    data = yaml.safe_load(text)
    out = tmp_path / "damaged.yaml"
    result = edit(data, text)
    out.write_text(result if isinstance(result, str) else yaml.safe_dump(data, sort_keys=False))
    return verify_file(out)


@pytest.mark.parametrize("name,edit,fragment", [
    ("edited gain", lambda d, t: d["balls"][0].__setitem__("kp_rad_per_m", -3000.0), "checksum mismatch"),
    ("truncated", lambda d, t: t[: len(t) // 2], ""),
    ("wrong version", lambda d, t: d.__setitem__("format_version", 2), "format_version is 2"),
    ("missing key", lambda d, t: d.pop("safety"), "missing keys: safety"),
    ("unknown key", lambda d, t: d.__setitem__("extra", 1), "unknown keys: extra"),
    ("NaN", lambda d, t: d.__setitem__("sample_time_s", float("nan")), "non-finite number at sample_time_s"),
    ("units changed", lambda d, t: d["units"].__setitem__("kp", "deg/mm"), "unit names differ"),
    ("not a controller", lambda d, t: "just: text\n", "format is None"),
])
def test_every_damage_is_refused_with_its_reason(exported, tmp_path, name, edit, fragment):
    rep = _damaged(exported, tmp_path, edit)
    assert rep["ok"] is False and rep["reasons"], name
    assert any(fragment in r for r in rep["reasons"]), (name, rep["reasons"])


def test_unstable_gains_with_a_recomputed_checksum_are_refused(exported, tmp_path):
    data = yaml.safe_load(exported.read_text())
    for b, (kp, kd) in zip(data["balls"], np.reshape(PUBLISHED, (2, 2))):
        b["kp_rad_per_m"], b["kd_rad_s_per_m"] = float(kp), float(kd)
    data["checksum"]["value"] = canonical_checksum(data)
    out = tmp_path / "forged.yaml"
    out.write_text(yaml.safe_dump(data))
    rep = verify_file(out)
    assert not rep["ok"] and any("stability re-check fails" in r for r in rep["reasons"])


def test_parameter_file_changed_since_export(exported, tmp_path):
    rep = verify_file(exported, params_sha256="0" * 64)
    assert not rep["ok"] and any("parameter file changed" in r for r in rep["reasons"])


def test_unstable_gains_are_not_exported(paper_rig):
    with pytest.raises(ExportRefused, match="unstable"):
        build_export(paper_rig, Gains.from_vector(PUBLISHED), timestamp="t")


def test_export_cli(tmp_path, capsys):
    gains = tmp_path / "g.yaml"
    gains.write_text("format: tuner-gains/1\ngains:\n  left: {kp_rad_per_m: -3372.39, kd_rad_s_per_m: -36.9984}\n"
                     "  right: {kp_rad_per_m: 4125.44, kd_rad_s_per_m: 40.1909}\n")
    out = tmp_path / "c.yaml"
    params = str(PROBLEMS / "sun2018.yaml")
    assert main(["export", params, str(gains), "--out", str(out), "--timestamp", "x", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    assert main(["export", params, str(gains), "--out", str(out)]) == 2            # exists, no --force
    assert "already exists" in capsys.readouterr().err
    assert main(["verify", str(out), "--params", params, "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"ok": True, "reasons": [], "file": str(out),
                                                   "checked": "integrity and the parameter file"}
    bad = tmp_path / "bad.yaml"
    assert main(["export", params, "--gains", ",".join(map(str, PUBLISHED)), "--out", str(bad)]) == 3
    assert not bad.exists() and list(tmp_path.glob(".*.tmp")) == []
    assert main(["export", params, str(gains), "--out", "/no/such/dir/c.yaml"]) == 2
    capsys.readouterr()
    assert main(["simulate", params, "--controller", str(out), "--duration", "0.2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["levitated"] is True


def test_committed_controller_file_verifies(paper_rig):
    rep = verify_file(COMMITTED, paper_rig.sha256)
    assert rep == {"ok": True, "reasons": []}


def test_committed_controller_matches_the_json_schema():
    import jsonschema

    schema = json.loads((Path(__file__).resolve().parents[1] / "docs" / "export-schema.json").read_text())
    jsonschema.validate(yaml.safe_load(COMMITTED.read_text()), schema)
