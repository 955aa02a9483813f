"""Four-direction attention (thesis eq. 5.13): infer depth only where the nearest obstacle is.

The Bee drone carries a camera pair and a VL53L5CX in each direction f, b, l, r; running TinyDepth
in all four costs four times the power, so it runs only in the direction whose ToF reading has the
smallest minimum ``L_min^i`` (ties: the first in f, b, l, r order). Zones that are not finite or not
> 0 are invalid readings; a sensor with none valid never wins unless all are invalid (then ``f``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

DIRECTIONS = ("f", "b", "l", "r")


def nearest_direction(readings) -> tuple[str, np.ndarray]:
    """(direction, L_min per direction) for readings given as a mapping f/b/l/r -> zones or a
    (4, ...) array in f, b, l, r order."""
    if isinstance(readings, Mapping):
        missing = [d for d in DIRECTIONS if d not in readings]
        if missing:
            raise ValueError(f"attention: readings for {missing} missing; need {DIRECTIONS}")
        zones = [np.asarray(readings[d], dtype=np.float64) for d in DIRECTIONS]
    else:
        arr = np.asarray(readings, dtype=np.float64)
        if arr.shape[0] != 4:
            raise ValueError(f"attention: expected 4 readings (f, b, l, r), got shape {arr.shape}")
        zones = list(arr)
    l_min = np.array([z[np.isfinite(z) & (z > 0)].min() if (np.isfinite(z) & (z > 0)).any() else np.inf for z in zones])
    return DIRECTIONS[int(np.argmin(l_min))], l_min
