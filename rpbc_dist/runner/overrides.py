"""Scenario overrides by dotted key (``rpbc-dist sweep --set KEY=VALUE`` and ``--vary KEY=GRID``).

Key syntax:

* ``cmm.redundancy``, ``network.rate_hz``, ``origin`` — a dotted path into the scenario
  document (scenario-scoped: the first name is a top-level field of the scenario);
* ``agents[0].plant.payload_kg`` — list elements by selector: ``[N]`` (index in the file, as
  ``rpbc-dist validate`` names them), ``[*]`` (every element), ``[id=N]`` (the agent with id N),
  ``[kind=K]`` (every agent of kind K); ``origin[2]`` sets one element of a list;
* ``plant.payload_kg``, ``eta`` — agent-scoped: a key whose first name is not a scenario field
  applies to every agent whose kind has that field (``plant.payload_kg``: every arm;
  ``plant.slip``: every differential-drive robot; ``eta``: every agent).  It is an error if no
  agent of the scenario has it.

The document is re-validated after the change, so a wrong value is reported with its field
path (``agents[0].plant.payload_kg: Input should be greater than or equal to 0``).
"""

from __future__ import annotations

import re
import types
import typing
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from rpbc_dist.schemas.agents import DiffDriveAgent, PointMassAgent, UrdfArmAgent
from rpbc_dist.schemas.scenario import Scenario, parse_scenario

__all__ = ["agent_scoped", "apply_overrides", "model_has", "set_path", "split_key"]

_SEGMENT = re.compile(r"^([A-Za-z_]\w*)(?:\[([^\[\]]+)\])?$")
_KINDS: dict[str, type[BaseModel]] = {
    "point_mass": PointMassAgent,
    "urdf_arm": UrdfArmAgent,
    "diff_drive": DiffDriveAgent,
}


def split_key(key: str) -> list[tuple[str, str | None]]:
    """``a.b[sel].c`` → [(a, None), (b, sel), (c, None)]; ValueError on a malformed key."""
    out = []
    for part in key.split("."):
        m = _SEGMENT.match(part.strip())
        if m is None:
            raise ValueError(
                f"{key!r}: bad segment {part!r} (use name, name[N], name[*], name[id=N] or "
                "name[kind=K], joined by dots)"
            )
        out.append((m.group(1), m.group(2)))
    return out


def _scenario_fields() -> set[str]:
    names = set(Scenario.model_fields)
    names.update(f.alias for f in Scenario.model_fields.values() if f.alias)
    return names


def _nested_model(annotation: Any) -> tuple[type[BaseModel] | None, bool]:
    """(model class inside ``annotation``, whether it sits in a dict's values)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, False
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is dict and len(args) == 2:
        inner, _ = _nested_model(args[1])
        return inner, True
    if origin in (typing.Union, types.UnionType, typing.Annotated) or origin is None:
        for a in args:
            inner, in_dict = _nested_model(a)
            if inner is not None:
                return inner, in_dict
    return None, False


def model_has(cls: type[BaseModel], names: list[str]) -> bool:
    """True if the dotted field path ``names`` exists in model ``cls`` (through nested models
    and dict values)."""
    cur: type[BaseModel] | None = cls
    k = 0
    while k < len(names):
        if cur is None:
            return False
        fields = {n: f for n, f in cur.model_fields.items()}
        fields.update({f.alias: f for f in cur.model_fields.values() if f.alias})
        f = fields.get(names[k])
        if f is None:
            return False
        cur, in_dict = _nested_model(f.annotation)
        k += 2 if in_dict else 1  # a dict's key is the next name
    return True


def agent_scoped(key: str) -> bool:
    """True if ``key`` names an agent field (its first name is no scenario field)."""
    return split_key(key)[0][0] not in _scenario_fields()


def _select(items: list, sel: str, key: str) -> list[int]:
    """Indices of ``items`` chosen by selector ``sel``."""
    if sel == "*":
        return list(range(len(items)))
    if "=" in sel:
        field, _, want = sel.partition("=")
        field, want = field.strip(), want.strip()
        chosen = [
            n for n, it in enumerate(items) if isinstance(it, dict) and str(it.get(field)) == want
        ]
        if not chosen:
            raise ValueError(f"{key!r}: no element with {field} = {want}")
        return chosen
    try:
        n = int(sel)
    except ValueError:
        raise ValueError(f"{key!r}: bad selector [{sel}]") from None
    if not -len(items) <= n < len(items):
        raise ValueError(f"{key!r}: index [{n}] out of range (the list has {len(items)})")
    return [n % len(items)]


def _set(node: Any, segs: list[tuple[str, str | None]], value: Any, key: str) -> None:
    name, sel = segs[0]
    if not isinstance(node, dict):
        raise ValueError(f"{key!r}: {name!r} is inside a value that is not a mapping")
    last = len(segs) == 1
    if sel is None:
        if last:
            node[name] = value
            return
        nxt = node.get(name)
        if nxt is None:
            nxt = node[name] = {}
        _set(nxt, segs[1:], value, key)
        return
    items = node.get(name)
    if isinstance(items, tuple):
        items = node[name] = list(items)
    if not isinstance(items, list):
        raise ValueError(f"{key!r}: {name!r} is not a list")
    for n in _select(items, sel, key):
        if last:
            items[n] = value
        else:
            _set(items[n], segs[1:], value, key)


def set_path(doc: dict, key: str, value: Any) -> None:
    """Set ``key`` (module docstring) to ``value`` in the scenario document ``doc``, in place."""
    segs = split_key(key)
    if segs[0][0] in _scenario_fields():
        _set(doc, segs, value, key)
        return
    names = [n for n, _ in segs]
    hit = False
    for agent in doc.get("agents", []):
        cls = _KINDS.get(agent.get("kind", ""))
        if cls is not None and model_has(cls, names):
            _set(agent, segs, value, key)
            hit = True
    if not hit:
        kinds = sorted({a.get("kind", "?") for a in doc.get("agents", [])})
        raise ValueError(
            f"{key!r}: neither a scenario field nor a field of any agent here "
            f"(kinds: {', '.join(kinds)})"
        )


def apply_overrides(base: Scenario, sets: Mapping[str, Any]) -> Scenario:
    """The scenario with every ``key: value`` of ``sets`` applied, re-validated (ValueError for
    a bad key, ScenarioError naming the field for a bad value)."""
    if not sets:
        return base
    doc = base.model_dump(by_alias=True, exclude_none=True)
    for key, value in sets.items():
        set_path(doc, key, value)
    return parse_scenario(doc, source=base._source)
