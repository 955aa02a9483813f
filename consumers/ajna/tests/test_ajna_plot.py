"""The sparsification sheet: its size, curves drawn where their values say, and the same bytes from the JSON."""

import json

import cv2
import numpy as np
import pytest

from ajna.evaluate import FRACTIONS, metrics
from ajna.plot import COLOURS, SIZE, _lighter, axes_for, draw_sparsification, load_results


@pytest.fixture(scope="module")
def results():
    """Three methods whose errors are 1, 0.6 and 0.3 times one draw, each ranked by a noisy copy of its error."""
    rng = np.random.default_rng(0)
    n = 4000
    epe, valid, bnd = rng.exponential(1.0, n), rng.random(n) > 0.05, rng.random(n) > 0.9
    methods = {}
    for name, scale in (("ajna", 1.0), ("dis_medium", 0.6), ("farneback", 0.3)):
        methods[name] = metrics(epe * scale, np.ones(n), valid, bnd, epe * scale + rng.normal(0, 0.5 * scale, n))
    methods["zero_flow"] = metrics(np.ones(n), np.ones(n), valid, bnd, None)
    return {"data": "/somewhere/pile_heldout", "pairs": 42, "fractions": FRACTIONS.tolist(), "methods": methods}


def _decode(png: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


def test_curves_are_drawn_where_their_values_say(results):
    img = _decode(draw_sparsification(results))
    assert img.shape == (SIZE[1], SIZE[0], 3)
    ax = axes_for(results)
    assert ax.ymax >= max(results["methods"]["ajna"]["sparsification"])
    for name, colour in zip(("ajna", "dis_medium", "farneback"), COLOURS):
        m = results["methods"][name]
        for k in (0, 10, 25, 40):  # the curve's vertices: its colour
            x, y = ax.px(FRACTIONS[k], m["sparsification"][k])
            assert np.abs(img[y, x].astype(int) - colour).max() <= 40, (name, k, img[y, x])
        # the oracle, dashed in the lighter shade: along its stretch between fractions 0.3 and 0.5 (more than a
        # dash and a gap long), some pixels have that colour
        (x0, y0), (x1, y1) = (ax.px(FRACTIONS[k], m["oracle"][k]) for k in (15, 25))
        line = [img[round(y0 + t * (y1 - y0)), round(x0 + t * (x1 - x0))] for t in np.linspace(0, 1, 200)]
        close = [np.abs(p.astype(int) - _lighter(colour)).max() <= 40 for p in line]
        assert 0.2 < np.mean(close) < 0.9  # dashes, not a solid line
    x, y = ax.px(0.5, ax.ymax * 0.97)  # near the top of the plot, above every curve, off the grid: white
    assert (img[y, x] == 255).all()


def test_json_round_trip_gives_the_same_sheet(tmp_path, results):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(results, indent=2))
    loaded = load_results(path)
    assert loaded == results
    assert draw_sparsification(loaded) == draw_sparsification(results)


def test_bad_results_are_one_line_errors(tmp_path, results):
    cases = {
        "not json": "{",
        "no fractions": json.dumps({k: v for k, v in results.items() if k != "fractions"}),
        "short curve": json.dumps(results | {"methods": {"ajna": results["methods"]["ajna"] | {"oracle": [1.0, 0.5]}}}),
    }
    for what, text in cases.items():
        path = tmp_path / "bad.json"
        path.write_text(text)
        with pytest.raises(ValueError, match=str(path)) as e:
            load_results(path)
        assert "\n" not in str(e.value), what
    with pytest.raises(ValueError, match="no method has an uncertainty score"):
        draw_sparsification(results | {"methods": {"zero_flow": results["methods"]["zero_flow"]}})
