"""The sparsification sheet of an ``ajna eval`` (Ilg et al. 2018's figure), drawn from its results alone.

Every method with an uncertainty score (``sparsification`` and ``oracle`` in its row of the results,
:mod:`ajna.evaluate`) is one colour: its curve solid, its oracle's dashed in a lighter shade of it; x is the
fraction of valid pixels removed (most uncertain first), y the mean EPE of the rest in pixels, from 0 to a
little above the highest curve. The legend names each method with its AUSE. Drawn with OpenCV (already a
dependency) into a PNG of :data:`SIZE`; the same results always give the same bytes, so a sheet redrawn from
the saved JSON (``ajna plot``) equals the one ``ajna eval --plot`` wrote.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from worldgen.format import png_bytes

SIZE = (800, 420)  # W, H of the sheet in pixels
PLOT_BOX = (72, 44, 520, 362)  # left, top, right, bottom of the plotting area
COLOURS = [(190, 100, 20), (40, 40, 210), (40, 150, 40), (160, 60, 160), (0, 140, 230)]  # BGR, by method order
LIGHTEN = 0.55  # an oracle's colour: its method's moved this far towards white
DASH, GAP = 7, 5  # pixels of an oracle's dashes
FONT = cv2.FONT_HERSHEY_SIMPLEX
INK, GRID, WHITE = (40, 40, 40), (225, 225, 225), (255, 255, 255)


@dataclass(frozen=True)
class Axes:
    """Data (fraction removed, EPE px) to sheet pixels: x in [0, 1], y in [0, ymax] fill :data:`PLOT_BOX`;
    y ticks every ``step``."""

    ymax: float
    step: float

    def px(self, x: float, y: float) -> tuple[int, int]:
        left, top, right, bottom = PLOT_BOX
        return round(left + x * (right - left)), round(bottom - y / self.ymax * (bottom - top))


def scored_methods(results: dict) -> dict[str, dict]:
    """The rows of ``results`` that carry curves (the zero-flow row has no score, so none)."""
    return {name: m for name, m in results["methods"].items() if "sparsification" in m}


def axes_for(results: dict) -> Axes:
    """y from 0 to the first tick of a 1-2-5 step (at most six of them) at or above 1.08 x the highest curve."""
    top = max(max(max(m["sparsification"]), max(m["oracle"])) for m in scored_methods(results).values())
    target = max(top, 1e-6) * 1.08
    step = _nice_step(target / 6)
    return Axes(ymax=step * math.ceil(target / step - 1e-9), step=step)


def _nice_step(span: float) -> float:
    """1, 2 or 5 times a power of ten, the smallest at least ``span``."""
    span = max(span, 1e-9)
    base = 10.0 ** math.floor(math.log10(span))
    return next(k * base for k in (1, 2, 5, 10) if k * base >= span * (1 - 1e-9))


def _lighter(colour: tuple[int, int, int]) -> tuple[int, int, int]:
    b, g, r = (round(c + (255 - c) * LIGHTEN) for c in colour)
    return b, g, r


def _dashed(img: np.ndarray, points: list[tuple[int, int]], colour, thickness: int) -> None:
    """A polyline as dashes of :data:`DASH` px every :data:`DASH` + :data:`GAP` px of its length."""
    p = np.asarray(points, np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    at = np.r_[0.0, np.cumsum(seg)]
    if at[-1] == 0:
        return
    for start in np.arange(0.0, at[-1], DASH + GAP):
        s = np.linspace(start, min(start + DASH, at[-1]), 6)
        xy = np.stack([np.interp(s, at, p[:, 0]), np.interp(s, at, p[:, 1])], axis=1)
        cv2.polylines(img, [np.round(xy).astype(np.int32)], False, colour, thickness, cv2.LINE_AA)


def _text(img, text: str, org: tuple[int, int], scale: float = 0.45, colour=INK) -> None:
    cv2.putText(img, text, org, FONT, scale, colour, 1, cv2.LINE_AA)


def _vertical_text(img, text: str, centre: tuple[int, int], scale: float = 0.45) -> None:
    """``text`` read bottom to top, centred on ``centre`` (OpenCV draws horizontal text only)."""
    (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
    strip = np.full((h + base + 4, w + 4, 3), 255, np.uint8)
    _text(strip, text, (2, h + 2), scale)
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    y0, x0 = centre[1] - strip.shape[0] // 2, centre[0] - strip.shape[1] // 2
    img[y0 : y0 + strip.shape[0], x0 : x0 + strip.shape[1]] = np.minimum(
        img[y0 : y0 + strip.shape[0], x0 : x0 + strip.shape[1]], strip
    )


def draw_sparsification(results: dict) -> bytes:
    """PNG bytes of the sheet of ``results`` (``ajna eval``'s, or its JSON loaded by :func:`load_results`)."""
    methods = scored_methods(results)
    if not methods:
        raise ValueError("no method has an uncertainty score, so there is no sparsification curve to draw")
    fractions = results["fractions"]
    for name, m in methods.items():
        for key in ("sparsification", "oracle"):
            if not np.all(np.isfinite(m[key])):
                raise ValueError(f"methods.{name}.{key}: not every value is finite (no valid pixels?)")
    ax = axes_for(results)
    left, top, right, bottom = PLOT_BOX
    img = np.full((SIZE[1], SIZE[0], 3), 255, np.uint8)
    for k in range(round(ax.ymax / ax.step) + 1):  # horizontal grid and y ticks
        y = k * ax.step
        cv2.line(img, ax.px(0, y), ax.px(1, y), GRID, 1)
        label = f"{y:.{max(0, -math.floor(math.log10(ax.step)))}f}"
        (w, h), _ = cv2.getTextSize(label, FONT, 0.4, 1)
        _text(img, label, (left - 6 - w, ax.px(0, y)[1] + h // 2), 0.4)
    for k in range(6):  # vertical grid and x ticks
        x = k / 5
        cv2.line(img, ax.px(x, 0), ax.px(x, ax.ymax), GRID, 1)
        label = f"{x:.1f}"
        (w, h), _ = cv2.getTextSize(label, FONT, 0.4, 1)
        _text(img, label, (ax.px(x, 0)[0] - w // 2, bottom + 8 + h), 0.4)
    cv2.rectangle(img, (left, top), (right, bottom), INK, 1)  # under the curves: one at fraction 0 stays seen
    colours = dict(zip(methods, COLOURS * (len(methods) // len(COLOURS) + 1)))
    for name, m in methods.items():  # oracles first: a method's curve is drawn over them
        _dashed(img, [ax.px(x, y) for x, y in zip(fractions, m["oracle"])], _lighter(colours[name]), 2)
    for name, m in methods.items():
        pts = np.array([ax.px(x, y) for x, y in zip(fractions, m["sparsification"])], np.int32)
        cv2.polylines(img, [pts], False, colours[name], 2, cv2.LINE_AA)
    xlabel = "fraction of pixels removed (most uncertain first)"
    (w, _), _ = cv2.getTextSize(xlabel, FONT, 0.45, 1)
    _text(img, xlabel, ((left + right - w) // 2, SIZE[1] - 20))
    _vertical_text(img, "mean EPE of the rest, px", (22, (top + bottom) // 2))
    title = f"sparsification: {Path(results['data']).name}, {results['pairs']} pairs, valid pixels"
    _text(img, title, (left, top - 16), 0.5)
    y = top + 14
    for name, m in methods.items():  # legend: each curve, its AUSE, and its oracle below it
        cv2.line(img, (right + 22, y - 4), (right + 52, y - 4), colours[name], 2, cv2.LINE_AA)
        _text(img, f"{name}: AUSE {m['ause']:.3f} px", (right + 60, y))
        _dashed(img, [(right + 22, y + 16), (right + 52, y + 16)], _lighter(colours[name]), 2)
        _text(img, "its oracle", (right + 60, y + 20), 0.4, (110, 110, 110))
        y += 48
    return png_bytes(img[..., ::-1])  # drawn in OpenCV's BGR


def load_results(path: str | Path) -> dict:
    """An ``ajna eval --json`` file, checked for what :func:`draw_sparsification` reads (one-line errors)."""
    path = Path(path)
    try:
        results = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e.msg}, line {e.lineno})") from None
    if not isinstance(results, dict) or not isinstance(results.get("methods"), dict):
        raise ValueError(f"{path}: no 'methods': not an ajna eval --json file")
    for key in ("data", "pairs", "fractions"):
        if key not in results:
            raise ValueError(f"{path}: no '{key}' (written by an ajna eval that did not record the curves? rerun it)")
    n = len(results["fractions"])
    for name, m in scored_methods(results).items():
        for key in ("sparsification", "oracle"):
            if len(m.get(key, ())) != n:
                raise ValueError(f"{path}: methods.{name}.{key}: {len(m.get(key, ()))} values, expected {n}")
        if "ause" not in m:
            raise ValueError(f"{path}: methods.{name}: no 'ause'")
    return results
