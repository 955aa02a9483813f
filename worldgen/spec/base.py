"""Building blocks every spec table uses: the strict base model, vector and unit types, the error."""

from __future__ import annotations

import json
from typing import Any

from ..randomness import Num
from ..strict import Strict

__all__ = ["SpecError", "Strict", "Vec3", "Unit", "canonical_json"]


class SpecError(ValueError):
    """A spec problem the user can fix; ``str()`` is a single line."""


Vec3 = tuple[Num(), Num(), Num()]  # type: ignore[misc]  # a run-time type (see pyproject's [tool.mypy])
Unit = Num(ge=0.0, le=1.0)


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
