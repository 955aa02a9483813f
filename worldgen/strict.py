"""The strict base model of every spec table: what a number in a spec may be, decided once.

Every table rejects unknown keys, and every ``int``/``float``/``bool`` field anywhere below it
(in tuples, lists, optionals, unions) is strict and bounded: a float is finite (TOML's ``nan``
and ``inf`` are rejected with the key path), a boolean is never taken as a number nor a number
as a boolean, and an integer fits in 64 bits. The rule is applied to the generated pydantic core
schema, so it covers every field a subclass declares without per-field annotations. Randomisable
fields (:mod:`worldgen.randomness`) apply the same rules to every distribution parameter.

Kept free of other worldgen imports so :mod:`worldgen.randomness` and :mod:`worldgen.spec` can build on it.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def _strict_numbers(schema: Any) -> Any:
    """Walk a core schema in place: strict, finite floats; strict, 64-bit ints; strict bools."""
    stack = [schema]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            kind = node.get("type")
            if kind in ("int", "float", "bool"):
                node["strict"] = True  # strict int/float reject bool; strict float still takes an int
            if kind == "float":
                node["allow_inf_nan"] = False
            if kind == "int":
                node["ge"] = max(node.get("ge", INT64_MIN), INT64_MIN)
                node["le"] = min(node.get("le", INT64_MAX), INT64_MAX)
            stack.extend(v for v in node.values() if isinstance(v, (dict, list)))
        elif isinstance(node, list):
            stack.extend(v for v in node if isinstance(v, (dict, list)))
    return schema


class Strict(BaseModel):
    """A spec table: unknown keys are errors, values are frozen, numbers follow the module's rules."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    @classmethod
    def __get_pydantic_core_schema__(cls, source, handler):
        return _strict_numbers(handler(source))
