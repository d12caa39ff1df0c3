"""The ``netem`` / ``netem-set`` command line (rpbc_dist.cli.netem), without a network."""

from __future__ import annotations

import argparse

import pytest

from rpbc_dist.cli.netem import add_commands, build_request, parse_params


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_commands(p.add_subparsers(dest="command", required=True))
    return p.parse_args(list(argv))


def test_commands_are_registered_with_their_functions() -> None:
    a = _parse("netem", "s.yaml", "--connect", "tcp/x:1", "--run", "r")
    assert a.func.__name__ == "cmd_netem" and a.max_delay == 60.0
    b = _parse("netem-set", "--run", "r", "--connect", "e", "--channel", "0-1", "--loss", "0.3")
    assert b.func.__name__ == "cmd_netem_set" and b.verb == "set"
    with pytest.raises(SystemExit):
        _parse("netem", "s.yaml", "--connect", "e", "--run", "r", "--max-delay", "inf")
    with pytest.raises(SystemExit):
        _parse("netem-set", "--run", "r", "--connect", "e", "--channel", "0_1")


def test_requests_of_the_verbs() -> None:
    common = ("--run", "r", "--connect", "e")
    assert build_request(_parse("netem-set", *common, "--channel", "0-1", "--loss", "0.3")) == {
        "op": "set",
        "channel": "0-1",
        "model": {"loss": {"kind": "bernoulli", "p": 0.3}},
    }
    add = build_request(
        _parse(
            "netem-set",
            "add",
            *common,
            "--channel",
            "*-2",
            "--name",
            "b",
            "--kind",
            "bernoulli",
            "--param",
            "p=0.5",
            "--index",
            "0",
        )
    )
    assert add == {
        "op": "add",
        "channel": "*-2",
        "index": 0,
        "impairment": {"p": 0.5, "kind": "bernoulli", "name": "b"},
    }
    upd = build_request(
        _parse(
            "netem-set",
            *common,
            "update",
            "--channel",
            "00-1",
            "--name",
            "loss",
            "--json",
            '{"p": 0.1}',
            "--param",
            'kind="none"',
        )
    )
    assert upd == {
        "op": "update",
        "channel": "0-1",
        "name": "loss",
        "params": {"p": 0.1, "kind": "none"},
    }
    rm = build_request(_parse("netem-set", "remove", *common, "--channel", "*", "--name", "x"))
    assert rm == {"op": "remove", "channel": "*", "name": "x"}
    with pytest.raises(ValueError, match="impairment.p"):
        build_request(
            _parse(
                "netem-set",
                "add",
                *common,
                "--channel",
                "0-1",
                "--name",
                "b",
                "--kind",
                "bernoulli",
                "--param",
                "p=2",
            )
        )


def test_parse_params() -> None:
    assert parse_params(["p=0.5", "loop=true", "path=a.csv", 'windows=[{"start_s": 1}]']) == {
        "p": 0.5,
        "loop": True,
        "path": "a.csv",
        "windows": [{"start_s": 1}],
    }
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_params(["p"])
