"""One simulation from start to end: warmup, settling, frames sampled on whole steps, scripted pushes."""

from __future__ import annotations

import numpy as np

from .model import PhysicsError, PhysicsSettings, RigidBody, SimResult, check_body
from .world import World


def simulate(bodies: list[RigidBody], settings: PhysicsSettings, frames: int, fps: float) -> np.ndarray:
    """(len(bodies), frames, 4, 4) local-to-world poses at t = warmup + k/fps."""
    return run(bodies, settings, frames, fps).poses


def run(bodies: list[RigidBody], settings: PhysicsSettings, frames: int, fps: float, on_step=None) -> SimResult:
    """Simulate and sample ``frames`` frames at ``fps``, after warmup (and settling, if asked for).

    ``on_step(world)`` is called after every step; it may add or remove bodies. Poses of bodies
    added later follow the input ones in the result; frames where a body did not exist are NaN.
    Pushes are applied right after their frame is recorded (a push on a body removed by then does nothing).
    """
    if frames < 0 or not fps > 0:
        raise PhysicsError(f"need frames >= 0 and fps > 0, got frames={frames}, fps={fps}")
    if not settings.timestep > 0 or int(settings.substeps) < 1:
        raise PhysicsError(f"need timestep > 0 and substeps >= 1, got {settings.timestep}, {settings.substeps}")
    per_frame = _whole_steps(1.0 / fps, settings.timestep, "the frame interval 1/fps")
    warmup = _whole_steps(settings.warmup, settings.timestep, "warmup") if settings.warmup else 0
    if per_frame < 1:
        raise PhysicsError("timestep must not exceed the frame interval 1/fps")
    for p in settings.pushes:
        if not (0 <= p.body < len(bodies)) or not bodies[p.body].dynamic or bodies[p.body].path is not None:
            raise PhysicsError(f"push at frame {p.frame}: body {p.body} is not a dynamic, non-kinematic body")
    inputs = [check_body(i, b) for i, b in enumerate(bodies)]
    recorded: list[list[np.ndarray | None]] = []  # per frame, per body (None: absent)
    frame_steps = []
    settled = None
    with World(settings) as world:
        for b in bodies:
            world.add(b)

        def advance(target: int) -> None:
            while world.step_count < target:
                world.step()
                if on_step is not None:
                    on_step(world)

        advance(warmup)
        if settings.settle is not None:
            s = settings.settle
            hold = max(1, round(s.hold / settings.timestep))
            limit = warmup + round(s.timeout / settings.timestep)
            calm = 0
            while calm < hold and world.step_count < limit:
                advance(world.step_count + 1)
                calm = calm + 1 if world.settled(s.speed, s.angular_speed) else 0
            settled = calm >= hold
        start = world.step_count
        world.t0 = world.time
        pushes = sorted(settings.pushes, key=lambda p: p.frame)
        for k in range(frames):
            advance(start + k * per_frame)
            frame_steps.append(world.step_count)
            row = []
            for i in range(len(world.bodies)):
                if not world.alive(i):
                    row.append(None)
                elif world.step_count == 0 and i < len(inputs):
                    row.append(inputs[i])  # t = 0: the exact input
                else:
                    row.append(world.pose(i))
            recorded.append(row)
            for p in (p for p in pushes if p.frame == k and world.alive(p.body)):  # a removed body: no effect
                world.apply_impulse(
                    p.body, p.impulse, (world.pose(p.body) @ np.append(np.asarray(p.point, float), 1.0))[:3]
                )
        n = len(world.bodies)
    out = np.full((n, frames, 4, 4), np.nan)
    for k, row in enumerate(recorded):
        for i, T in enumerate(row):
            if T is not None:
                out[i, k] = T
    return SimResult(out, start, settled, frame_steps)


def _whole_steps(interval: float, timestep: float, what: str) -> int:
    n = interval / timestep
    steps = round(n)
    if steps < 0 or abs(n - steps) > 1e-9 * max(abs(n), 1.0):
        raise PhysicsError(f"timestep {timestep} must divide {what} ({interval} s) into whole steps")
    return steps
