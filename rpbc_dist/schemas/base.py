"""Pieces shared by the scenario models: the strict pydantic base model and the task axes."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

__all__ = ["AXES", "Axis", "StrictModel"]

AXES = ("x", "y", "z")
Axis = Literal["x", "y", "z"]


class StrictModel(BaseModel):
    """A model that rejects unknown fields and accepts both field names and aliases."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)
