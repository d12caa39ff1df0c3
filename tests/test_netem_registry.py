"""The impairment registry (rpbc_dist.netem.registry) and the base class (rpbc_dist.netem.base)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rpbc_dist.netem.base import PASS, Effect, Impairment
from rpbc_dist.netem.registry import build_impairment, impairment_kinds, register_impairment
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import ENTRY_MODELS, IMPAIRMENT_PARAMS, BernoulliLoss, NoLoss


def test_every_parameter_model_has_an_implementation_and_back() -> None:
    kinds = impairment_kinds()
    assert set(kinds) == set(IMPAIRMENT_PARAMS)
    for kind, cls in kinds.items():
        assert cls.kind == kind and cls.params_type is IMPAIRMENT_PARAMS[kind]
        assert cls.family in ("delay", "loss", "duplicate", "down")
    assert set(impairment_kinds("loss")) == {"none", "bernoulli", "gilbert_elliott"}


def test_build_from_an_entry_takes_its_name() -> None:
    e = ENTRY_MODELS["bernoulli"](name="burst", p=0.25)
    imp = build_impairment(e, np.random.default_rng(0))
    assert (imp.name, imp.kind, imp.family, imp.params) == ("burst", "bernoulli", "loss", e)
    with pytest.raises(TypeError, match="expects BernoulliLoss"):
        build_impairment(NoLoss.model_construct(kind="bernoulli"), np.random.default_rng(0))


def test_register_checks_the_parameter_model() -> None:
    class Bad(Impairment):
        kind = "bernoulli"
        family = "loss"
        params_type = NoLoss

        @classmethod
        def from_params(
            cls, params: object, src: UniformSource, base_dir: Path | None
        ) -> Impairment:
            return cls()

        def apply(self, t_send: float) -> Effect:
            return PASS

    with pytest.raises(ValueError, match="params_type"):
        register_impairment(Bad)
    assert impairment_kinds()["bernoulli"].params_type is BernoulliLoss
