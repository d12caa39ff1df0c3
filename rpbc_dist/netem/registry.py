"""The impairment registry: kind → implementation class (parameter model: ``params_type``).

The built-in kinds are listed explicitly in :data:`BUILTIN`; every kind must also have its
parameter model in :data:`rpbc_dist.schemas.network.IMPAIRMENT_PARAMS` (same kind, same class)
so that scenarios and ``netem/set`` messages can name it.  See CONTRIBUTING.md, "Adding an
impairment kind".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rpbc_dist.netem.base import Impairment
from rpbc_dist.netem.delay import ConstantDelayProcess, RandomWalkDelayProcess, UniformDelayProcess
from rpbc_dist.netem.down import DownSchedule
from rpbc_dist.netem.duplicate import Duplicator
from rpbc_dist.netem.loss import BernoulliLossProcess, GilbertElliottLossProcess, NoLossProcess
from rpbc_dist.netem.rng import UniformSource, as_uniform_source
from rpbc_dist.netem.trace import TraceDelayProcess
from rpbc_dist.schemas.network import IMPAIRMENT_PARAMS

BUILTIN: tuple[type[Impairment], ...] = (
    ConstantDelayProcess,
    UniformDelayProcess,
    RandomWalkDelayProcess,
    TraceDelayProcess,
    NoLossProcess,
    BernoulliLossProcess,
    GilbertElliottLossProcess,
    Duplicator,
    DownSchedule,
)

_KINDS: dict[str, type[Impairment]] = {}


def register_impairment(cls: type[Impairment]) -> type[Impairment]:
    """Make ``cls`` the implementation of kind ``cls.kind`` (usable as a class decorator).

    Raises:
        ValueError: ``cls.params_type`` is not the parameter model of that kind in
            :data:`rpbc_dist.schemas.network.IMPAIRMENT_PARAMS`.
    """
    if IMPAIRMENT_PARAMS.get(cls.kind) is not cls.params_type:
        raise ValueError(
            f"impairment kind {cls.kind!r}: {cls.__name__}.params_type must be "
            f"schemas.network.IMPAIRMENT_PARAMS[{cls.kind!r}]"
        )
    _KINDS[cls.kind] = cls
    return cls


for _cls in BUILTIN:
    register_impairment(_cls)


def impairment_kinds(family: str | None = None) -> dict[str, type[Impairment]]:
    """Registered kinds → implementation classes (only those of ``family`` if given)."""
    return {k: c for k, c in _KINDS.items() if family is None or c.family == family}


def build_impairment(
    params: Any,
    rng: np.random.Generator | UniformSource,
    base_dir: str | Path | None = None,
    name: str | None = None,
) -> Impairment:
    """Build the impairment of a stack entry or parameter model ``params`` (by its ``kind``).

    ``rng`` is the impairment's stream (a generator, or a :class:`UniformSource` to continue an
    existing stream); ``base_dir`` the folder relative file paths refer to; ``name`` defaults to
    the entry's name, else the kind's family.

    Raises:
        ValueError: unknown kind, or parameters the implementation rejects (e.g. a trace file
            that cannot be read: :class:`rpbc_dist.netem.trace.TraceFileError`).
        TypeError: ``params`` is not the parameter model of its kind.
    """
    kind = getattr(params, "kind", None)
    cls = _KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown impairment kind {kind!r} (known: {sorted(_KINDS)})")
    if not isinstance(params, cls.params_type):
        raise TypeError(
            f"impairment kind {kind!r} expects {cls.params_type.__name__}, got "
            f"{type(params).__name__}"
        )
    imp = cls.from_params(
        params, as_uniform_source(rng), None if base_dir is None else Path(base_dir)
    )
    imp.name = name if name is not None else getattr(params, "name", cls.family)
    imp.params = params
    return imp
