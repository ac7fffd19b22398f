"""The JSON of the commands on the shipped files (problems/sun2018.yaml, the published gains, the shipped
controller results/sun2018/controller.yaml) stays what tests/golden/ records. The recording follows the
default model (the sampled loop) and the shipped design: simulate.json and verify_p.json change whenever
results/sun2018/controller.yaml does. New keys may appear beside the recorded ones (the JSON is an interface:
keys are added, never changed). After a deliberate change of these outputs, re-record the files and say why in
the commit."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tuner.cli import main

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).resolve().parent / "golden"
P = "problems/sun2018.yaml"
C = "results/sun2018/controller.yaml"
G = "problems/gains/sun2018-published.yaml"

CASES = {
    "model": ["model", P, "--json"],
    "model_stated": ["model", P, "--at", "stated", "--json"],
    "check": ["check", P, G, "--json"],
    "simulate": ["simulate", P, "--controller", C, "--step", "reference:left:2e-6", "--json"],
    "verify_p": ["verify", C, "--params", P, "--json"],
}


def _same(recorded, now, path="") -> list[str]:
    """Where ``now`` differs from ``recorded`` (keys only in ``now`` are allowed)."""
    if isinstance(recorded, dict):
        if not isinstance(now, dict):
            return [f"{path}: {now!r} is not an object"]
        out = []
        for k, v in recorded.items():
            out += [f"{path}.{k}: missing"] if k not in now else _same(v, now[k], f"{path}.{k}")
        return out
    if isinstance(recorded, list):
        if not isinstance(now, list) or len(now) != len(recorded):
            return [f"{path}: {now!r} != {recorded!r}"]
        return [d for i, (a, b) in enumerate(zip(recorded, now)) for d in _same(a, b, f"{path}[{i}]")]
    if isinstance(recorded, float) and isinstance(now, (int, float)) and not isinstance(now, bool):
        return [] if math.isclose(recorded, now, rel_tol=1e-9, abs_tol=1e-300) else [f"{path}: {now!r} != {recorded!r}"]
    return [] if recorded == now else [f"{path}: {now!r} != {recorded!r}"]


@pytest.mark.parametrize("name", sorted(CASES))
def test_command_json_is_unchanged(name, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)                  # the recorded "file" keys are these relative paths
    assert main(CASES[name]) == 0
    now = json.loads(capsys.readouterr().out)
    recorded = json.loads((GOLDEN / f"{name}.json").read_text())
    assert _same(recorded, now) == []
