"""``rpbc-dist validate`` / ``schema`` (rpbc_dist.cli.scenario) as real commands."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_scenario import BASE  # tests/ is on sys.path (rootdir import mode)

from rpbc_dist.schemas.scenario import Scenario, ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
CLI = Path(sys.executable).parent / "rpbc-dist"


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    exe = [str(CLI)] if CLI.exists() else [sys.executable, "-m", "rpbc_dist.cli"]
    return subprocess.run([*exe, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_cli_validate_bad_file(tmp_path: Path) -> None:
    d = copy.deepcopy(BASE)
    d["lambda"] = -1.0
    d["graph"]["b"] = 0.0
    d["agents"][1]["kind"] = "blimp"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    expected = info.value.problems
    p = _cli("validate", str(bad))
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr and "Traceback" not in p.stdout
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == len(expected) == 3, lines
    for field in ("lambda", "graph.b", "agents[1].kind"):
        assert sum(field in ln for ln in lines) == 1, (field, lines)
    for ln in lines:
        assert ln.startswith(f"{bad}: ")


def test_cli_validate_semantic_problems(tmp_path: Path) -> None:
    d = copy.deepcopy(BASE)
    d["agents"][1]["control_rate_hz"] = 150
    d["agents"][0]["leader"] = {"z": {"ref": 0.3}}
    bad = tmp_path / "bad2.yaml"
    bad.write_text(yaml.safe_dump(d))
    p = _cli("validate", str(bad))
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 2
    assert any("agents[1].control_rate_hz" in ln for ln in lines)
    assert any("agents[0].leader.z" in ln for ln in lines)


def test_cli_validate_bad_yaml(tmp_path: Path) -> None:
    bad = tmp_path / "bad3.yaml"
    bad.write_text("name: x\nagents: [\n")
    p = _cli("validate", str(bad))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "line" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_cli_validate_good_file() -> None:
    p = _cli("validate", str(ROOT / "rpbc_dist/data/scenarios/point_mass_consensus.yaml"))
    assert p.returncode == 0, p.stderr
    assert "5 agents, 5 edges, 10 directed channels" in p.stdout


def test_cli_schema_is_json() -> None:
    p = _cli("schema")
    assert p.returncode == 0, p.stderr
    schema = json.loads(p.stdout)
    assert schema["type"] == "object"
    props = schema["properties"]
    assert {"agents", "lambda", "network", "graph", "formation", "cmm"} <= set(props)
    assert "lambda_" not in props  # by alias
    assert schema == Scenario.model_json_schema(by_alias=True)
