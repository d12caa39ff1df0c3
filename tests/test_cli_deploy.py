"""``rpbc-dist deploy acl`` / ``deploy certs`` (rpbc_dist.cli.deploy), in-process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rpbc_dist.cli import main
from rpbc_dist.runtime.deploy import dump_json5

ROOT = Path(__file__).resolve().parents[1]
PAPER_HOSTS = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper_hosts.yaml"


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["deploy", "acl", str(PAPER_HOSTS)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("//")
    assert json.loads(text[text.index("{") :])["access_control"]["default_permission"] == "deny"
    assert main(["deploy", "acl", str(PAPER_HOSTS), "--run", "x y"]) == 2
    assert main(["deploy", "certs", str(PAPER_HOSTS), str(tmp_path / "c")]) == 0
    assert (tmp_path / "c" / "router.json5").exists()
    with pytest.raises(SystemExit) as exc:  # load_scenario_or_exit
        main(["deploy", "acl", str(tmp_path / "missing.yaml")])
    assert exc.value.code == 2
    assert "missing.yaml: no such file" in capsys.readouterr().err
    assert "// a\n{" in dump_json5({}, "a")


def test_acl_to_a_file_and_certs_reuse(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "acl.json5"
    assert (
        main(
            [
                "deploy",
                "acl",
                str(PAPER_HOSTS),
                "-o",
                str(out),
                "--subjects",
                "usernames",
                "--run",
                "r1",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert err.startswith(f"wrote {out}: ") and "subjects" in err
    acl = json.loads(out.read_text()[out.read_text().index("{") :])["access_control"]
    assert all("usernames" in s for s in acl["subjects"])
    d = tmp_path / "c"
    assert main(["deploy", "certs", str(PAPER_HOSTS), str(d)]) == 0
    first = capsys.readouterr().out
    assert "CA created" in first and "issued: router, netem, launcher" in first
    assert main(["deploy", "certs", str(PAPER_HOSTS), str(d)]) == 0
    again = capsys.readouterr().out
    assert "CA reused" in again and "kept:" in again and "issued:" not in again
