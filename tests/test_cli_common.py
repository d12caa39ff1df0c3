"""What the verbs share (rpbc_dist.cli.common): exit codes, scenario loading, summary lines."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from rpbc_dist.cli import common
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
GOOD = ROOT / "rpbc_dist" / "data" / "scenarios" / "point_mass_consensus.yaml"


def test_exit_codes() -> None:
    assert (
        common.EXIT_OK,
        common.EXIT_FAIL,
        common.EXIT_INVALID,
        common.EXIT_DATA_LOST,
        common.EXIT_INTERRUPTED,
    ) == (0, 1, 2, 3, 130)


def test_load_scenario_or_exit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert common.load_scenario_or_exit(str(GOOD)).name == load_scenario(GOOD).name
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nagents: []\nlambda: -1\n")
    with pytest.raises(SystemExit) as exc:
        common.load_scenario_or_exit(str(bad))
    assert exc.value.code == common.EXIT_INVALID
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and all(ln.startswith(f"{bad}: ") for ln in lines)


def test_default_run_dir() -> None:
    d = common.default_run_dir(load_scenario(GOOD), "sim")
    assert d.parent == Path("runs")
    assert re.fullmatch(r".+-sim-\d{8}-\d{6}", d.name)


def test_print_summary_and_loop_lines(capsys: pytest.CaptureFixture[str]) -> None:
    summary = {
        "converged": True,
        "passivity": {"violations": 0},
        "loop": {
            "0": {"lateness_p50_us": 1.5, "lateness_p99_us": 9, "misses": 2, "miss_fraction": 0.01}
        },
    }
    common.print_summary(summary)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "converged: true" and out[1] == "settling_time_s: null"
    assert [ln.split(":")[0] for ln in out] == list(common.SUMMARY_KEYS)
    common.print_summary(summary, ("passivity",))
    assert capsys.readouterr().out == 'passivity: {"violations": 0}\n'
    common.print_loop_lines(summary)
    assert capsys.readouterr().out == "agent 0: lateness p50 1.5 us, p99 9 us, misses 2\n"
    common.print_loop_lines(summary, miss_fraction=True)
    assert capsys.readouterr().out.endswith("misses 2 (0.01)\n")


def test_print_error(capsys: pytest.CaptureFixture[str]) -> None:
    common.print_error("deploy acl", ValueError("nope"))
    assert capsys.readouterr().err == "rpbc-dist deploy acl: nope\n"
