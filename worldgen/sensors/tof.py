"""A VL53L5CX-like multizone time-of-flight sensor ("L5"): 8x8 (or 4x4) zones over a 45° x 45° field of view.

How it gets its depth: the ToF is rendered as its own narrow pinhole camera (zones x samples_per_zone
square pixels, 128 x 128 by default) through the scene's renderer, depth modality only. That is exact
for any host camera (other fov, resolution, projection model, or a ToF offset/rotated on the rig),
costs ~16k rays a frame, and every zone sees exactly samples_per_zone² rays; cropping the RGB camera's
depth would only be exact when the two fields of view coincide pixel for pixel.

Per zone, every ray that hits a surface closer than ``max_range`` is one photon return at its depth
(camera-frame z of the ToF, like the depth modality), weighted by (1 m / z)² when ``inverse_square``
(a diffuse target's signal falls with the square of distance; reflectance is taken as uniform). The
histogram is the sum of return weights per ``bin_width`` bin over [0, max_range), divided by the rays
per zone. A *return* is a run of consecutive non-empty bins; the strongest return is the run of largest
total weight (the nearest on a tie), and the reported value is the weighted mean depth of that run's rays,
plus Gaussian noise, quantised to ``bin_width`` and clipped to [0, max_range].

Status follows ST's UM2884 ``target_status`` codes: 5 valid; 255 no target (fewer than ``min_returns`` of
the zone's rays return within range); 1 signal too low (simulated dropout: ``zone_dropout`` per zone,
``frame_dropout`` for the whole reading). Invalid zones report 0. The histograms stay noise-free.

The realistic model (``[sensors.realistic]``, :func:`read_realistic`) weights each ray by its surface's
reflectance and incidence (:func:`ray_gain`), turns the two strongest returns into photon counts, and from
them and the ambient light derives each target's range noise and status; it reads at the sensor's own rate
(:func:`reading_times`). The exact reading stays available as ground truth (:func:`exact_reading`).
"""

from __future__ import annotations

import numpy as np

from ..camera_models import project, unproject
from ..scene import Camera, Material
from ..spec.sensors import TofSensor

STATUS_NO_SIGNAL = 1
STATUS_VALID = 5
STATUS_NO_TARGET = 255


def zone_samples(depth: np.ndarray, zones: int) -> np.ndarray:
    """(Z, Z, S*S) the depth samples of each zone, from the ToF camera's (Z*S, Z*S) depth image."""
    n = depth.shape[0]
    if depth.shape != (n, n) or n % zones:
        raise ValueError(f"ToF depth must be square with a multiple of {zones} pixels per side, got {depth.shape}")
    s = n // zones
    return depth.reshape(zones, s, zones, s).transpose(0, 2, 1, 3).reshape(zones, zones, s * s)


def measure(
    depth: np.ndarray, tof: TofSensor, gain: np.ndarray | None = None, targets: int = 1
) -> dict[str, np.ndarray]:
    """The noise-free reading of one frame from the ToF camera's depth image.

    Returns ``histogram`` (Z, Z, bins) float32, ``value`` (Z, Z) float64 (mean depth of the strongest
    return, unquantised; 0 where no return), ``returned`` (Z, Z) fraction of rays returning in range.
    With ``gain`` (the ToF image's per-ray reflectance factor, realistic model) each return weighs
    gain / z²; ``targets`` = 2 also gives ``values`` and ``signals`` (Z, Z, 2): the two strongest returns
    (strongest first) and their summed weight per ray (0 where there is no such return).
    """
    z = zone_samples(np.asarray(depth, dtype=np.float64), tof.zones)
    Z, bins, bw = tof.zones, tof.bins, tof.bin_width
    rays = z.shape[-1]
    ok = np.isfinite(z) & (z > 0) & (z < tof.max_range)
    zz = np.where(ok, z, 1.0)
    weight = np.where(ok, 1.0 / zz**2 if tof.inverse_square else 1.0, 0.0)
    if gain is not None:
        weight = weight * zone_samples(np.asarray(gain, dtype=np.float64), Z)
        ok = ok & (weight > 0)
        weight = np.where(ok, weight, 0.0)
    b = np.clip(np.floor(zz / bw).astype(np.int64), 0, bins - 1)
    zone = np.arange(Z * Z).reshape(Z, Z, 1)
    hist = np.bincount((zone * bins + b)[ok], weights=weight[ok], minlength=Z * Z * bins).astype(np.float64)
    hist = hist.reshape(Z, Z, bins)
    hist /= rays
    occupied = hist > 0
    starts = occupied & ~np.concatenate([np.zeros((Z, Z, 1), bool), occupied[..., :-1]], axis=-1)
    run = np.where(occupied, np.cumsum(starts, axis=-1), 0)  # run id per bin, 0 = empty
    run_weight = np.bincount(
        (zone * (bins + 1) + run).ravel(), weights=hist.ravel(), minlength=Z * Z * (bins + 1)
    ).reshape(Z, Z, bins + 1)
    run_weight[..., 0] = -1.0
    sample_run = np.take_along_axis(run, b, axis=-1)
    values, signals = [], []
    for _ in range(targets):
        best = np.argmax(run_weight, axis=-1)  # first maximum: the nearest of equally strong returns
        strength = np.take_along_axis(run_weight, best[..., None], axis=-1)[..., 0]
        member = ok & (sample_run == best[..., None])
        w = weight * member
        total = w.sum(-1)
        values.append(np.divide((w * zz).sum(-1), total, out=np.zeros((Z, Z)), where=total > 0))
        signals.append(np.maximum(strength, 0.0))
        np.put_along_axis(run_weight, best[..., None], -1.0, axis=-1)  # the next target is another return
    out = {"histogram": hist.astype(np.float32), "value": values[0], "returned": ok.sum(-1) / rays}
    if targets > 1:
        out |= {"values": np.stack(values, -1), "signals": np.stack(signals, -1)}
    return out


def read(
    depth: np.ndarray,
    tof: TofSensor,
    noise_sigma: float,
    zone_dropout: float,
    frame_dropout: float,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """The sensor's output for one frame: ``tof_depth`` (Z, Z) metres, ``tof_status`` (Z, Z) uint8,
    ``tof_histogram`` (Z, Z, bins). Draws, in this order, the value noise, the zone and the frame dropout."""
    m = measure(depth, tof)
    Z = tof.zones
    noise = rng.standard_normal((Z, Z))
    zone_u = rng.random((Z, Z))
    frame_u = rng.random()
    status = np.full((Z, Z), STATUS_VALID, dtype=np.uint8)
    status[(m["returned"] < tof.min_returns) | (m["returned"] == 0)] = STATUS_NO_TARGET
    status[(zone_u < zone_dropout) & (status == STATUS_VALID)] = STATUS_NO_SIGNAL
    if frame_u < frame_dropout:
        status[:] = STATUS_NO_SIGNAL
    bw = tof.bin_width
    value = np.clip(np.round((m["value"] + noise_sigma * noise) / bw) * bw, 0.0, tof.max_range)
    value[status != STATUS_VALID] = 0.0
    return {"tof_depth": value.astype(np.float32), "tof_status": status, "tof_histogram": m["histogram"]}


STATUS_SIGMA_HIGH = 3  # UM2884 target_status 3: sigma estimator too high
TARGETS = 2  # returns reported per zone by the realistic model (strongest first)


def ray_gain(
    normals: np.ndarray, instance: np.ndarray, materials: dict[int, Material], K: np.ndarray, specular_ratio: float
) -> np.ndarray:
    """(N, N) each ToF ray's return factor at 940 nm: reflectance x incidence, 0 on background.

    Diffuse part: rho (1 - m s) cos(theta), rho = the Rec. 709 luminance of the material's linear base colour
    (its NIR reflectance proxy; textures are not sampled), m = metallic, s = ``specular_ratio``. Mirror part
    (metals): rho m s exp(-tan²(theta) / (2 a²)), a = max(roughness, 0.02): a polished surface returns
    light to the sensor only near normal incidence, so off-axis metal zones lose their target.
    """
    n = normals.shape[0]
    jj, ii = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5)
    d = np.stack([jj, ii, np.ones_like(jj)], -1) @ np.linalg.inv(K).T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    cos = np.clip(np.abs((np.asarray(normals, np.float64) * d).sum(-1)), 0.0, 1.0)
    ids = np.asarray(instance).astype(np.int64)
    top = int(max(materials, default=0))
    rho, metal, rough = np.zeros(top + 2), np.zeros(top + 2), np.ones(top + 2)
    for iid, m in materials.items():
        r, g, b = m.base_color
        rho[iid] = 0.2126 * r + 0.7152 * g + 0.0722 * b
        metal[iid], rough[iid] = m.metallic, max(m.roughness, 0.02)
    ids = np.where((ids >= 0) & (ids <= top), ids, top + 1)  # unknown ids (and 0): no return
    tan2 = (1.0 - cos**2) / np.maximum(cos, 1e-6) ** 2
    mirror = specular_ratio * metal[ids]
    gain = rho[ids] * ((1.0 - mirror) * cos + mirror * np.exp(-tan2 / (2.0 * rough[ids] ** 2)))
    return np.where(ids > 0, gain, 0.0)


def exact_reading(depth: np.ndarray, tof: TofSensor) -> dict[str, np.ndarray]:
    """The exact model without noise or dropout (the realistic model's ground truth): value and status."""
    m = measure(depth, tof)
    status = np.full(m["value"].shape, STATUS_VALID, dtype=np.uint8)
    status[(m["returned"] < tof.min_returns) | (m["returned"] == 0)] = STATUS_NO_TARGET
    bw = tof.bin_width
    value = np.clip(np.round(m["value"] / bw) * bw, 0.0, tof.max_range)
    value[status != STATUS_VALID] = 0.0
    return {"tof_exact": value.astype(np.float32), "tof_exact_status": status}


def read_realistic(
    depth: np.ndarray,
    gain: np.ndarray,
    tof: TofSensor,
    ambient: float,
    zone_dropout: float,
    frame_dropout: float,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """The realistic model's reading of one ToF frame (docs/FORMAT.md): the two strongest returns per zone.

    A return of signal weight w per ray holds N = signal_photons * w photons (a reflectance-1 plate at 1 m
    filling the zone: w = 1), with A = signal_photons * ambient ambient photons: SNR = N / sqrt(N + A),
    range noise sigma = pulse_width * sqrt(N + A) / N. Status per target: 255 when SNR < min_snr, 3 when
    sigma > max_sigma, 1 on a zone or frame dropout, else 5. Draws, in this order: the range noise of both
    targets, the zone dropout, the frame dropout.
    """
    r = tof.realistic
    m = measure(depth, tof, gain, targets=TARGETS)
    Z = tof.zones
    noise = rng.standard_normal((Z, Z, TARGETS))
    zone_u = rng.random((Z, Z))
    frame_u = rng.random()
    N = r.signal_photons * m["signals"]
    A = r.signal_photons * ambient
    spread = np.sqrt(N + A)
    snr = np.divide(N, spread, out=np.zeros_like(N), where=spread > 0)
    sigma = np.divide(r.pulse_width * spread, N, out=np.full_like(N, np.inf), where=N > 0)
    status = np.full((Z, Z, TARGETS), STATUS_VALID, dtype=np.uint8)
    status[sigma > r.max_sigma] = STATUS_SIGMA_HIGH
    status[(snr < r.min_snr) | (N <= 0)] = STATUS_NO_TARGET
    status[(zone_u < zone_dropout)[..., None] & (status == STATUS_VALID)] = STATUS_NO_SIGNAL
    if frame_u < frame_dropout:
        status[:] = STATUS_NO_SIGNAL
    bw = tof.bin_width
    spread_m = np.where(N > 0, np.minimum(sigma, tof.max_range), 0.0)  # beyond max_range the value is invalid
    value = np.clip(np.round((m["values"] + spread_m * noise) / bw) * bw, 0.0, tof.max_range)
    value[status != STATUS_VALID] = 0.0
    return {
        "tof_depth": value[..., 0].astype(np.float32),
        "tof_status": status[..., 0].copy(),
        "tof_histogram": m["histogram"],
        "tof_targets": value.astype(np.float32),
        "tof_target_status": status,
        "tof_sigma": np.where(N > 0, np.minimum(sigma, tof.max_range), 0.0).astype(np.float32),
        "tof_signal": N.astype(np.float32),
    }


def reading_times(frames: int, fps: float, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """For each camera frame f (at f / fps): the sensor's latest completed reading k (completed at k / rate,
    the first at frame 0) and the middle of its integration window [(k - 1) / rate, k / rate], clamped to
    frame 0's time. Returns (k per frame, mid time per frame), seconds since frame 0."""
    t = np.arange(frames) / fps
    k = np.floor(t * rate + 1e-9).astype(np.int64)
    mid = np.maximum((k - 0.5) / rate, 0.0)
    return k, mid


def _tof_to_host_rotation(tof_cam: Camera, host: Camera) -> np.ndarray:
    """Rotation taking ToF-frame directions into the host camera frame (constant on a rigid rig)."""
    return host.poses[0][:3, :3].T @ tof_cam.poses[0][:3, :3]


def zone_rectangles(tof: TofSensor, tof_cam: Camera, host: Camera) -> np.ndarray:
    """(Z, Z, 4) ``[u0, v0, u1, v1]``: each zone's bounding box in the host image, in pixels.

    Zone corners are mapped as directions (points at infinity): exact for a ToF at the camera's optical
    centre (the default), a parallax-free approximation for an offset one. NaN where a corner is not
    visible to the host's projection.
    """
    Z, s = tof.zones, tof.samples_per_zone
    edges = np.arange(Z + 1) * s
    uu, vv = np.meshgrid(edges, edges)
    corners = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1) @ np.linalg.inv(tof_cam.K).T
    directions = corners @ _tof_to_host_rotation(tof_cam, host).T
    uv, ok = project(getattr(host, "model", "pinhole"), host.K, directions, getattr(host, "max_angle", np.pi))
    uv[~ok] = np.nan
    uv = uv.reshape(Z + 1, Z + 1, 2)
    quad = np.stack([uv[:-1, :-1], uv[:-1, 1:], uv[1:, :-1], uv[1:, 1:]], axis=0)  # (4, Z, Z, 2)
    return np.concatenate([quad.min(0), quad.max(0)], axis=-1)


def zone_index_image(tof: TofSensor, tof_cam: Camera, host: Camera) -> np.ndarray:
    """(H, W) int64: the zone (row * Z + column) each host pixel centre looks through, -1 outside the ToF fov.

    Direction mapping as in :func:`zone_rectangles`; for a co-located ToF whose fov equals a square pinhole
    host's (the thesis's 320 x 320 at 45°), every zone is an exact (W/Z) x (H/Z) pixel patch.
    """
    H, W = host.height, host.width
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    uv = np.stack([jj.ravel(), ii.ravel()], axis=1)
    _, d_host, ok = unproject(getattr(host, "model", "pinhole"), host.K, uv, getattr(host, "max_angle", np.pi))
    d_tof = d_host @ _tof_to_host_rotation(tof_cam, host)  # R^T d
    q, front = project("pinhole", tof_cam.K, d_tof)
    n = tof_cam.width
    s = tof.samples_per_zone
    inside = ok & front & (q[:, 0] >= 0) & (q[:, 0] < n) & (q[:, 1] >= 0) & (q[:, 1] < n)
    col = np.clip(np.floor(q[:, 0] / s).astype(np.int64), 0, tof.zones - 1)
    row = np.clip(np.floor(q[:, 1] / s).astype(np.int64), 0, tof.zones - 1)
    return np.where(inside, row * tof.zones + col, -1).reshape(H, W)


def paint(values: np.ndarray, zone_index: np.ndarray) -> np.ndarray:
    """The "upsampled" reading: each zone's value over its pixels, 0 outside the fov (and where invalid)."""
    flat = np.concatenate([np.asarray(values, dtype=np.float32).ravel(), np.zeros(1, np.float32)])
    return flat[np.where(zone_index >= 0, zone_index, flat.size - 1)]
