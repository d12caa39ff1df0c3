"""Scenario overrides by dotted key (rpbc_dist.runner.overrides): --set and --vary keys."""

from __future__ import annotations

from pathlib import Path

import pytest

from rpbc_dist.runner.overrides import (
    agent_scoped,
    apply_overrides,
    model_has,
    set_path,
    split_key,
)
from rpbc_dist.schemas.agents import DiffDriveAgent, UrdfArmAgent
from rpbc_dist.schemas.scenario import ScenarioError, load_scenario

PAPER = Path(__file__).resolve().parents[1] / "rpbc_dist" / "data" / "scenarios" / "paper.yaml"


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


def test_split_key_and_errors() -> None:
    assert split_key("agents[id=2].plant.slip") == [
        ("agents", "id=2"),
        ("plant", None),
        ("slip", None),
    ]
    assert split_key("origin[2]") == [("origin", "2")]
    for bad in ("a..b", "agents[0", "x[]", "1abc"):
        with pytest.raises(ValueError, match="bad segment"):
            split_key(bad)


def test_model_has_walks_nested_models_and_dicts() -> None:
    assert model_has(UrdfArmAgent, ["plant", "payload_kg"])
    assert not model_has(DiffDriveAgent, ["plant", "payload_kg"])
    assert model_has(DiffDriveAgent, ["plant", "slip"])
    assert model_has(UrdfArmAgent, ["leader", "z", "gain"])  # through dict values
    assert not model_has(UrdfArmAgent, ["eta", "x"])
    assert agent_scoped("plant.payload_kg") and agent_scoped("eta")
    assert not agent_scoped("cmm.redundancy") and not agent_scoped("lambda")


def test_scenario_scoped_and_selected_agents(paper) -> None:
    s = apply_overrides(
        paper,
        {
            "cmm.redundancy": 1,
            "lambda": 2.0,
            "origin[2]": 0.25,
            "agents[0].eta": 0.02,
            "agents[id=2].gamma": 0.07,
            "agents[kind=diff_drive].plant.wheel_lag_s": 0.03,
        },
    )
    assert s.cmm.redundancy == 1 and s.lambda_ == 2.0 and s.origin == (*paper.origin[:2], 0.25)
    assert s.agent(0).eta == 0.02 and s.agent(1).eta == paper.agent(1).eta
    assert s.agent(2).gamma == 0.07 and s.agent(1).gamma == paper.agent(1).gamma
    assert s.agent(1).plant.wheel_lag_s == s.agent(2).plant.wheel_lag_s == 0.03
    assert paper.agent(0).eta == 0.015  # the base is not modified


def test_agent_scoped_key_applies_to_every_agent_that_has_it(paper) -> None:
    s = apply_overrides(paper, {"plant.payload_kg": 0.5, "plant.slip": 0.1, "gamma": 0.06})
    assert s.agent(0).plant.payload_kg == 0.5
    assert s.agent(1).plant.slip == s.agent(2).plant.slip == [0.1]
    assert all(a.gamma == 0.06 for a in s.agents)
    with pytest.raises(ValueError, match="neither a scenario field nor a field of any agent"):
        apply_overrides(paper, {"plant.nope": 1})


def test_bad_values_name_the_field_and_bad_selectors_the_key(paper) -> None:
    with pytest.raises(ScenarioError) as e:
        apply_overrides(paper, {"plant.payload_kg": -1})
    assert any(p.startswith("agents[0].plant.payload_kg:") for p in e.value.problems)
    with pytest.raises(ScenarioError) as e:
        apply_overrides(paper, {"agents[*].plant.slip": 0.1})  # the arm has no slip
    assert "agents[0].plant.slip: unknown field" in e.value.problems
    with pytest.raises(ValueError, match=r"index \[5\] out of range"):
        apply_overrides(paper, {"agents[5].eta": 1.0})
    with pytest.raises(ValueError, match="no element with id = 9"):
        apply_overrides(paper, {"agents[id=9].eta": 1.0})
    doc = {"cmm": 3}
    with pytest.raises(ValueError, match="not a mapping"):
        set_path(doc, "cmm.redundancy", 1)
