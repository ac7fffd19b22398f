"""Gains files: any ball name round-trips through the writer and the reader; another rig's file is refused."""
from __future__ import annotations

import pytest
import yaml

from conftest import PROBLEMS
from tuner.cli import main
from tuner.errors import GainsError
from tuner.model.closed_loop import Gains
from tuner.model.gainsfile import dump_gains, load_gains
from tuner.model.rig import read_yaml, rig_from_mapping

# (names with ':' or ',', control characters or line breaks are refused by the loader: tests/test_hostile.py)
HOSTILE = ['it\'s "quoted"', "# not a comment", "ümlaut–ball ☃", "2e5", "yes", "null",
           "- dash", "{flow}", "[list]", "&anchor", "*alias", "!tag", "%", "@", "`", " padded ", ".inf", "0x1F",
           "back\\slash", "~", "|", ">", "?", "=", "a" * 300]


def _rig(names, rig_name="sun2018"):
    data = read_yaml(PROBLEMS / "sun2018-decay.yaml")
    data["name"] = rig_name
    data["balls"] = [dict(data["balls"][j % 2], name=n) for j, n in enumerate(names)]
    # keep the two ball types distinct so that every rig is valid
    return rig_from_mapping(data, source="test")


@pytest.mark.parametrize("name", HOSTILE)
def test_any_ball_name_round_trips(tmp_path, name):
    rig = _rig([name, "other"], rig_name=name)
    gains = Gains(kp=(-3372.39, 4125.44e-7), kd=(1e-300, 2.5e17))
    path = tmp_path / "g.yaml"
    text = dump_gains(gains, rig)
    path.write_text(text, encoding="utf-8")
    assert yaml.safe_load(text)["gains"][rig.ball_names[0]] == {"kp_rad_per_m": -3372.39, "kd_rad_s_per_m": 1e-300}
    assert load_gains(path, rig) == gains


def test_gains_file_for_another_rig_is_refused(tmp_path, capsys):
    path = tmp_path / "g.yaml"
    path.write_text("format: tuner-gains/1\nrig: sun2018-swapped\ngains:\n"
                    "  left: {kp_rad_per_m: -3372.39, kd_rad_s_per_m: -36.9984}\n"
                    "  right: {kp_rad_per_m: 4125.44, kd_rad_s_per_m: 40.1909}\n")
    for argv in (["check", str(PROBLEMS / "sun2018-decay.yaml"), str(path)],
                 ["simulate", str(PROBLEMS / "sun2018-decay.yaml"), "--controller", str(path)],
                 ["export", str(PROBLEMS / "sun2018-decay.yaml"), str(path), "--out", str(tmp_path / "c.yaml")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "another rig" in err and "rig" in err
    assert not (tmp_path / "c.yaml").exists()
    # ball count: three-balls has three balls, the file two
    assert main(["check", str(PROBLEMS / "three-balls.yaml"), str(path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_reader_errors_come_from_the_error_fields(tmp_path, paper_rig):
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: tuner-gains/1\ngains: {left: [1, 2\n")
    with pytest.raises(GainsError) as exc:
        load_gains(bad, paper_rig)
    assert exc.value.source == str(bad) and exc.value.key == "line 3" and "valid YAML" in exc.value.rule
    with pytest.raises(GainsError) as exc:
        load_gains(tmp_path / "missing: colon.yaml", paper_rig)      # ": " in the path must not be split on
    assert exc.value.key == "file" and exc.value.rule == "must exist"
    assert str(exc.value) == f"{tmp_path / 'missing: colon.yaml'}: file must exist"
