"""A DVS event-camera model (thesis eq. 4.1; v2e/ESIM parameters), event frames and voxel grids.

Each pixel keeps a reference log intensity ``L_ref``; with ``L = log(Y + log_eps)`` of the linear
luminance Y (Rec. 709 weights of linear rgb), it fires an ON event each time ``L - L_ref`` reaches its
threshold ``C+`` (then ``L_ref += C+``) and an OFF event each time ``L_ref - L`` reaches ``C-``. Between
two sub-frames L is taken as linear in time, so the k-th crossing gets the time where the line meets
``L_ref ± k·C`` (timestamps interpolated linearly between sub-frames, as ESIM/v2e do).

- threshold mismatch: ``C± ~ N(pos/neg_thres, sigma_thres)`` per pixel, clipped at 0.01, fixed per scene;
- refractory period: a crossing less than ``refractory_period_s`` after the pixel's last event is not
  emitted (the change it stood for is lost, as in a pixel held in reset);
- leak: ``L_ref`` drifts down by ``leak_rate_hz · C+`` per second, so a static pixel emits ON events at
  about ``leak_rate_hz``;
- shot noise: Poisson events at ``shot_noise_rate_hz`` per pixel, uniform in time, either polarity with
  probability 1/2; they do not touch the pixel state.
"""

from __future__ import annotations

import numpy as np

from ..spec.sensors import EventSpec

LUMA = np.array([0.2126, 0.7152, 0.0722])
MIN_THRESHOLD = 0.01


def log_intensity(rgb: np.ndarray, eps: float) -> np.ndarray:
    """(H, W) float64 log(Y + eps) of a linear rgb image (H, W, 3)."""
    return np.log(np.asarray(rgb, dtype=np.float64) @ LUMA + eps)


class EventSimulator:
    """Per-pixel state across the sub-frames of one camera; :meth:`step` returns the events of one sub-interval."""

    def __init__(self, params: EventSpec, L0: np.ndarray, t0: float, rng: np.random.Generator):
        self.p = params
        self.rng = rng
        shape = L0.shape
        self.cp = np.maximum(rng.normal(params.pos_thres, params.sigma_thres, shape), MIN_THRESHOLD)
        self.cn = np.maximum(rng.normal(params.neg_thres, params.sigma_thres, shape), MIN_THRESHOLD)
        self.ref = np.array(L0, dtype=np.float64)
        self.L = np.array(L0, dtype=np.float64)
        self.t = float(t0)
        self.last = np.full(shape, -np.inf)

    def step(self, L1: np.ndarray, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Events while L goes linearly from the previous sub-frame to ``L1`` at time ``t1`` (seconds).

        Returns ``x``, ``y`` (int64 pixel column/row), ``t`` (float64 seconds) and ``p`` (int8, +1/-1),
        sorted by time.
        """
        L0, t0 = self.L, self.t
        L1 = np.asarray(L1, dtype=np.float64)
        dt = t1 - t0
        if dt <= 0:
            raise ValueError(f"event sub-frames must advance in time (from {t0} to {t1})")
        W = L0.shape[1]
        if self.p.leak_rate_hz > 0:
            self.ref -= self.p.leak_rate_hz * self.cp * dt
        flat_idx, times, pols = [], [], []
        ref, last = self.ref.ravel(), self.last.ravel()  # views: updated in place
        l0, l1 = L0.ravel(), L1.ravel()
        for sign, C in ((1, self.cp.ravel()), (-1, self.cn.ravel())):
            past = sign * (l1 - ref)
            n = np.where(past >= C, np.floor(past / C), 0).astype(np.int64)
            idx = np.flatnonzero(n)
            if not idx.size:
                continue
            rise = sign * (l1[idx] - l0[idx])  # how far L moved towards the crossings
            start = sign * (ref[idx] - l0[idx])  # reference level relative to L0, same direction
            Ci, ni = C[idx], n[idx]
            for k in range(1, int(ni.max()) + 1):
                sel = np.flatnonzero(ni >= k)
                level = start[sel] + k * Ci[sel]
                frac = np.divide(level, rise[sel], out=np.ones(sel.size), where=rise[sel] > 0)
                te = t0 + np.clip(frac, 0.0, 1.0) * dt
                pix = idx[sel]
                ok = te - last[pix] >= self.p.refractory_period_s
                flat_idx.append(pix[ok])
                times.append(te[ok])
                pols.append(np.full(int(ok.sum()), sign, dtype=np.int8))
                last[pix[ok]] = te[ok]
            ref[idx] += sign * ni * Ci
        rate = self.p.shot_noise_rate_hz
        count = self.rng.poisson(rate * L0.size * dt) if rate > 0 else 0
        if count:
            flat_idx.append(self.rng.integers(0, L0.size, count))
            times.append(t0 + self.rng.random(count) * dt)
            pols.append(np.where(self.rng.random(count) < 0.5, 1, -1).astype(np.int8))
        self.L, self.t = L1, float(t1)
        if not flat_idx:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int8)
        fi, t, p = np.concatenate(flat_idx), np.concatenate(times), np.concatenate(pols)
        order = np.argsort(t, kind="stable")
        fi, t, p = fi[order], t[order], p[order]
        return fi % W, fi // W, t, p


def to_arrays(x, y, t, p) -> dict[str, np.ndarray]:
    """The NPZ form: ``events_x``/``events_y`` uint16, ``events_t`` int64 microseconds, ``events_p`` int8."""
    return {
        "events_x": np.asarray(x, np.uint16),
        "events_y": np.asarray(y, np.uint16),
        "events_t": np.round(np.asarray(t, np.float64) * 1e6).astype(np.int64),
        "events_p": np.asarray(p, np.int8),
    }


def event_frame(x, y, p, width: int, height: int) -> np.ndarray:
    """(H, W, 2) uint32 counts: channel 0 ON events, channel 1 OFF events."""
    frame = np.zeros((height, width, 2), dtype=np.uint32)
    np.add.at(frame, (np.asarray(y, np.int64), np.asarray(x, np.int64), (np.asarray(p) < 0).astype(np.int64)), 1)
    return frame


def voxel_grid(x, y, t, p, t0: float, t1: float, bins: int, width: int, height: int) -> np.ndarray:
    """(H, W, B) float32 voxel grid: each event adds its polarity to the two temporal bins around
    ``(B - 1)(t - t0)/(t1 - t0)`` with linear weights (Zhu et al. 2019)."""
    grid = np.zeros((height, width, bins), dtype=np.float64)
    if len(t):
        tn = (bins - 1) * (np.asarray(t, np.float64) - t0) / (t1 - t0) if bins > 1 else np.zeros(len(t))
        lo = np.floor(tn).astype(np.int64)
        x, y, p = np.asarray(x, np.int64), np.asarray(y, np.int64), np.asarray(p, np.float64)
        for b, w in ((lo, 1.0 - (tn - lo)), (lo + 1, tn - lo)):
            keep = (b >= 0) & (b < bins) & (w > 0)
            np.add.at(grid, (y[keep], x[keep], b[keep]), p[keep] * w[keep])
    return grid.astype(np.float32)
