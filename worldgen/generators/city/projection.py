"""Latitude/longitude to a local metric frame: x east, y north, metres, around a chosen centre.

The frame is a transverse Mercator projection of the WGS84 ellipsoid (PROJ via pyproj) with its
origin and central meridian at the centre and scale factor 1 there. Its point scale is
``k ≈ 1 + x² / (2 R²)`` (x the distance east of the centre), so within 5 km a projected distance
differs from the geodesic one by at most ~3e-7 (relative), far inside the 0.1 % the city needs;
tests/test_city.py checks it against pyproj.Geod (Karney's geodesic algorithm). Up is +z with
the ground at z = 0 (heights are tags, not terrain), which together with x east, y north is the
local ENU frame at the centre.
"""

from __future__ import annotations

import numpy as np
from pyproj import CRS, Transformer


class LocalFrame:
    """Forward (lon/lat degrees -> x/y metres) and inverse maps of the frame centred at (lat0, lon0)."""

    def __init__(self, lat0: float, lon0: float):
        self.lat0, self.lon0 = float(lat0), float(lon0)
        crs = CRS.from_proj4(
            f"+proj=tmerc +lat_0={self.lat0!r} +lon_0={self.lon0!r} +k_0=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        self._fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self._inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def forward(self, lonlat: np.ndarray) -> np.ndarray:
        """(N, 2) lon/lat degrees -> (N, 2) x/y metres (NaN stays NaN)."""
        return _apply(self._fwd, lonlat)

    def inverse(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) x/y metres -> (N, 2) lon/lat degrees."""
        return _apply(self._inv, xy)


def _apply(transformer: Transformer, points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) == 1:  # pyproj's scalar path: pass Python floats (it mishandles 1-element arrays)
        a, b = transformer.transform(float(p[0, 0]), float(p[0, 1]))
        return np.array([[a, b]], dtype=np.float64)
    a, b = transformer.transform(p[:, 0], p[:, 1])
    return np.stack([np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)], axis=1)
