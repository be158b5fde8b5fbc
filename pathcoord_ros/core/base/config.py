"""Typed configurations of the algorithms, built once from the parameter table.

Each algorithm reads its parameters as one frozen dataclass instead of string keys: the
class names its section of :data:`.params.PARAM_SPECS` (``SECTION = "mga"``) and its fields
are the parameters' names in that section (``population`` for ``mga.population``), with
the table's types. ``params.config(MGAConfig)`` builds it from a :class:`.params.Params`
once and keeps it with those (immutable) values, so that hot paths read attributes::

    mga = params.config(MGAConfig)
    mga.population, mga.crossover_probability

A test checks that every field of every config is a parameter of the table, of its type.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

C = TypeVar("C", bound="Config")


@dataclasses.dataclass(frozen=True)
class Config:
    """Base of the typed configs: ``SECTION`` plus one field per parameter read."""

    SECTION: ClassVar[str] = ""

    @classmethod
    def parameter(cls, field: str) -> str:
        """The dotted parameter name of ``field`` (``population`` -> ``mga.population``)."""
        return f"{cls.SECTION}.{field}" if cls.SECTION else field

    @classmethod
    def from_values(cls: type[C], values: Mapping[str, Any]) -> C:
        """The config of a mapping of dotted names (a :class:`.params.Params`)."""
        return cls(**{f.name: values[cls.parameter(f.name)] for f in dataclasses.fields(cls)})
