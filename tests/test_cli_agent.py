"""``rpbc-dist agent`` (rpbc_dist.cli.agent): input checks before any Zenoh session."""

from __future__ import annotations

from pathlib import Path

import pytest

from rpbc_dist.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml"


def test_unknown_agent_id_is_invalid_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["agent", str(PAPER), "--id", "9", "--connect", "tcp/127.0.0.1:1", "--run", "r"]) == 2
    )
    assert capsys.readouterr().err == f"--id: agent 9 is not in {PAPER} (ids: [0, 1, 2])\n"


def test_invalid_scenario_is_invalid_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "agent",
                str(tmp_path / "none.yaml"),
                "--id",
                "0",
                "--connect",
                "tcp/x:1",
                "--run",
                "r",
            ]
        )
    assert exc.value.code == 2
    assert "none.yaml: no such file, and not a built-in scenario" in capsys.readouterr().err
