"""Run folders (rpbc_dist.cli.rundir): unique defaults, another run's folder refused."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from rpbc_dist.cli import rundir
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
GOOD = ROOT / "rpbc_dist" / "data" / "scenarios" / "point_mass_consensus.yaml"


def test_default_run_dir_has_time_and_pid() -> None:
    d = rundir.default_run_dir(load_scenario(GOOD), "sim")
    assert d.parent == Path("runs")
    assert re.fullmatch(rf"point_mass_consensus-sim-\d{{8}}-\d{{6}}-{os.getpid()}", d.name)


def test_two_defaults_in_the_same_second_get_two_folders(tmp_path: Path) -> None:
    # issue 11: two runs started in the same second shared runs/<name>-run-<time>
    base = tmp_path / "runs" / "x-run-20250101-120000-1"
    a = rundir.claim_run_dir(None, base, "run")
    b = rundir.claim_run_dir(None, base, "run")
    assert a == base and b == base.with_name(base.name + "-2")
    assert (a / rundir.LOCK).exists() and (b / rundir.LOCK).exists()
    rundir.release_run_dir(a)
    assert not (a / rundir.LOCK).exists()
    assert rundir.claim_run_dir(None, base, "run").name.endswith("-3")  # a is still taken


@pytest.mark.parametrize("name", ["summary.json", "agent-0.mcap", "router.log", "run.json"])
def test_a_folder_with_another_runs_files_is_refused(tmp_path: Path, name: str) -> None:
    d = tmp_path / "out"
    d.mkdir()
    (d / name).write_text("x")
    with pytest.raises(rundir.RunDirError, match=f"holds the files of another run .*{name}"):
        rundir.claim_run_dir(d, tmp_path / "unused", "sim")
    assert not (d / rundir.LOCK).exists() and not (tmp_path / "unused").exists()


def test_an_empty_or_new_folder_is_claimed_and_locked(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("mine")
    for d in (tmp_path / "empty", tmp_path / "new" / "deeper"):
        assert rundir.claim_run_dir(d, tmp_path / "unused", "run") == d
        assert (d / rundir.LOCK).exists()
        with pytest.raises(rundir.RunDirError, match="another"):  # a second command
            rundir.claim_run_dir(d, tmp_path / "unused", "run")
        rundir.release_run_dir(d)
        rundir.release_run_dir(d)  # twice is fine
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(rundir.RunDirError, match="not a folder"):
        rundir.claim_run_dir(f, tmp_path / "unused", "run")


def test_run_files() -> None:
    assert rundir.run_files(Path("/nonexistent")) == []
