"""One closed-loop episode: vehicle pose -> render -> perception -> policy -> RC override over MAVLink
-> simulated vehicle, on the simulation clock.

The vehicle is mavdeploy's simulated ArduCopter (on the street task its ArduRover: armed in Manual
over MAVLink, no take-off, the policy's forward stick on its throttle) on a real UDP socket on
127.0.0.1. It starts on the
ground below the task's start, facing the task; the deploy link sets LOITER and arms it (COMMAND_LONG,
confirmed by COMMAND_ACK and HEARTBEAT) and the Pilot takes off with the throttle stick to the start
height (:func:`_take_off`). The task's clock starts in that hover (trajectory rows of the take-off
have t < 0 and no clearance; the metrics leave them out). Then, in lock-step: every control tick (``RATE_HZ``) the
Pilot sends one RC_CHANNELS_OVERRIDE, the vehicle
waits until it has parsed it, and only then advances by one tick. Perception and the policy run
every ``PERCEPTION_EVERY`` ticks (8 Hz); between them the Pilot repeats the latest sticks (the
thesis's robots: perception ~8 Hz, overrides >= 10 Hz). The policy acts on the frame captured
``latency`` earlier (default 1/8 s, the thesis's ~8 Hz pipeline: a decision lags its frame by one
perception period): the camera pose and scene time of the tick ``latency`` ago are rendered.
Nothing reads the wall clock, so the trajectory is a function of (scene, perception, policy, latency,
seed) alone: the same bytes every run.

After every tick the robot sphere (the task's radius) is checked against the scene's exact
distance query (in moving scenes also at every scene frame time since the last tick); the episode
ends on the goal (forest: past the goal plane; gap: wholly behind the wall, having crossed its face
inside its outline, so through a hole — or ``around`` it past its edge), a collision
(clearance <= 0) or the timeout (dodge: the end of the scene's throws). A static scene's clearance is
sampled at the ticks (at 1 m/s, every 4.2 cm of path).
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from mavdeploy import ChannelMap, Pilot, PilotConfig, VehicleLink
from mavdeploy.sim import SimVehicle
from mavdeploy.sim.dynamics import VehicleState

from .agents import CAR_FORWARD, FORWARD, make_perception, make_policy
from .world import TaskWorld, camera_pose

RATE_HZ = 24.0  # RC overrides and vehicle steps
PERCEPTION_EVERY = 3  # ticks: 8 Hz
TIMEOUT = 20.0  # simulated seconds (forest, gap)
LATENCY = 1.0 / 8.0  # s from a frame's capture to the decision on it: the thesis's ~8 Hz pipeline
MAX_LATENCY = 2.0
TAKEOFF_GAIN = 1.5  # throttle stick per metre of height error during the take-off
TAKEOFF_TOLERANCE = 0.03  # metres
TAKEOFF_TIMEOUT = 30.0  # simulated seconds
TRAJECTORY_COLUMNS = ("t", "x", "y", "z", "yaw", "vx", "vy", "vz", "clearance")


@dataclass
class Episode:
    """What one episode produced: the trajectory at every tick, the decisions at every perception step."""

    scene: int
    task: str
    perception: str
    policy: str
    outcome: str  # "goal", "collision" or "timeout"
    trajectory: np.ndarray  # (N, 9) float64, TRAJECTORY_COLUMNS, world frame
    decisions: np.ndarray  # (M, 5) float64: t, roll, pitch, throttle, yaw sticks
    poses: np.ndarray  # (M, 4, 4): camera-to-world at each perception step
    safe_points: np.ndarray  # (M, 4): the policy's safe point (u, v), the task's ideal one (u, v); NaN: none
    captured: np.ndarray  # (M,): task time of the frame each decision acted on (its time - latency, >= 0)
    depth: list = field(default_factory=list)  # (H, W) float32 rendered depth per perception step (keep_depth)
    hit_id: int = 0  # instance id of the obstacle hit (0: none)
    timings: dict = field(default_factory=dict)  # wall s: clearance, truth (ideal safe point), render, perception,
    #                                              policy, mavlink, dynamics

    @property
    def latencies(self) -> dict:
        """Wall-clock medians (seconds) of one render and one perception step: measurements of this
        machine, kept apart from ``metrics`` (which the seed determines)."""
        return {k: float(np.median(self.timings.get(f"{k}_steps", [np.nan]))) for k in ("render", "perception")}

    @property
    def metrics(self) -> dict:
        """Of the task (the take-off's rows, t < 0, excluded): time, path length, minimum clearance."""
        tr = self.trajectory[self.trajectory[:, 0] >= 0]
        steps = np.linalg.norm(np.diff(tr[:, 1:4], axis=0), axis=1)
        return {
            "scene": self.scene,
            "task": self.task,
            "perception": self.perception,
            "policy": self.policy,
            "outcome": self.outcome,
            "success": self.outcome == ("timeout" if self.task == "dodge" else "goal"),
            "time": float(tr[-1, 0]),
            "path_length": float(steps.sum()),
            "min_clearance": float(tr[:, 8].min()),
            "hit_id": self.hit_id,
            "takeoff_time": float(-self.trajectory[0, 0]),
            "safe_point_error": self.safe_point_error,
        }

    @property
    def safe_point_error(self) -> float | None:
        """Mean pixel distance of the policy's safe point to the ideal one, over the steps that have both."""
        sp = self.safe_points
        both = np.all(np.isfinite(sp), axis=1)
        return float(np.linalg.norm(sp[both, :2] - sp[both, 2:], axis=1).mean()) if both.any() else None


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _command(sim: SimVehicle, done, call, *args) -> None:
    """A blocking link command (mode, arm) in lock-step: the vehicle handles it without advancing its
    clock (until ``done()``), then steps until its next HEARTBEAT (which confirms the command to the link): a fixed,
    seeded number of ticks, so the episode stays a function of its seed."""
    errors: list[BaseException] = []

    def run():
        try:
            call(*args)
        except BaseException as e:  # noqa: BLE001  (re-raised in the caller's thread)
            errors.append(e)

    th = threading.Thread(target=run)
    th.start()
    sim.pump(done, timeout=5)
    beats = sim.heartbeats_sent
    while sim.heartbeats_sent == beats:
        sim.step(1.0 / RATE_HZ)
    th.join(timeout=10)
    if errors:
        raise errors[0]
    if th.is_alive():
        raise RuntimeError(f"flybench: {getattr(call, '__name__', call)} not confirmed by the simulated vehicle")


def _tick(sim: SimVehicle, pilot: Pilot, dt: float, wall: dict) -> None:
    """One control tick: the Pilot's override over UDP, parsed by the vehicle, then its dynamics."""
    t0 = time.perf_counter()
    n = sim.overrides_received
    if pilot.tick() is None or not sim.pump(lambda: sim.overrides_received > n, timeout=2):
        raise RuntimeError(f"flybench: override not delivered at t={sim.time:.3f} s (pilot {pilot.mode})")
    t1 = time.perf_counter()
    sim.step(dt)
    wall["mavlink"] += t1 - t0
    wall["dynamics"] += time.perf_counter() - t1


def _take_off(sim: SimVehicle, pilot: Pilot, height: float, dt: float, wall: dict) -> list[tuple]:
    """Loiter take-off as a pilot flies it: throttle up (a P loop on the height, climb capped) until the
    vehicle hovers within ``TAKEOFF_TOLERANCE`` of ``height`` at rest; the ticks flown, (t, NED state)."""
    flown = []
    while True:
        s = sim.state
        flown.append(s)
        h = -s.pos[2]
        if abs(height - h) < TAKEOFF_TOLERANCE and abs(s.vel[2]) < 0.05 and not s.landed:
            return flown
        if s.t > TAKEOFF_TIMEOUT:
            raise RuntimeError(f"flybench: the take-off to {height:.2f} m did not settle in {TAKEOFF_TIMEOUT:g} s")
        pilot.command([0.0, 0.0, float(np.clip(TAKEOFF_GAIN * (height - h), -0.5, 0.6)), 0.0])
        _tick(sim, pilot, dt, wall)


def fly(
    world: TaskWorld,
    perception: str,
    policy: str,
    seed: int,
    timeout: float = TIMEOUT,
    keep_depth: bool = False,
    latency: float = LATENCY,
    checkpoint=None,
    tof: str = "realistic",
) -> Episode:
    """Fly one episode in ``world``; see the module docstring."""
    if not 0 <= latency <= MAX_LATENCY:
        raise ValueError(f"--latency: must be in [0, {MAX_LATENCY:g}] s, got {latency}")
    car = world.vehicle == "car"
    perceive = make_perception(perception, checkpoint, tof, seed)
    decide = make_policy(policy, forward=CAR_FORWARD if car else FORWARD)
    rig = perceive.camera(world) if hasattr(perceive, "camera") else None  # the perception's own camera
    scene_K = world.scene.cameras[0].intrinsics(0)
    duration = world.duration if world.duration is not None else timeout
    dt = 1.0 / RATE_HZ
    sim = SimVehicle(world.vehicle, f"udpin:127.0.0.1:{_free_udp_port()}", seed=seed)
    link = VehicleLink(sim.endpoint.replace("udpin", "udpout"))
    wall = {
        "clearance": 0.0,
        "truth": 0.0,
        "render": 0.0,
        "perception": 0.0,
        "policy": 0.0,
        "mavlink": 0.0,
        "dynamics": 0.0,
        "perception_steps": [],
        "render_steps": [],
    }
    try:
        connecting = threading.Thread(target=link.connect, kwargs={"timeout": 5})
        connecting.start()
        if not sim.pump(lambda: sim.gcs_heartbeat_t is not None, timeout=5):
            raise RuntimeError("flybench: the deploy link sent no heartbeat to the simulated vehicle")
        sim.step(0.0)  # t = 0: the vehicle's first heartbeat answers the link
        connecting.join()
        # on the ground below the start, facing the task; the copter in Loiter, armed and taken off over
        # MAVLink; the car in Manual (throttle: speed, steering: turn rate), armed, off from where it stands
        pos0, yaw0 = world.start_ned()
        sim.state = VehicleState(t=sim.time, pos=(pos0[0], pos0[1], 0.0), yaw=yaw0)
        channels = ChannelMap.rover() if car else ChannelMap.copter(max_speed=sim.params.loiter.speed)
        pilot = Pilot(link, channels, PilotConfig(rate_hz=RATE_HZ), clock=lambda: sim.time)
        mode = "MANUAL" if car else "LOITER"
        if sim.mode != mode:  # ArduRover boots in Manual already
            _command(sim, lambda: sim.mode == mode, link.set_mode, mode)
        _command(sim, lambda: sim.armed, link.arm)
        climb = [sim.state] if car else _take_off(sim, pilot, -pos0[2], dt, wall)
        t_start = sim.time  # the task's clock (scene time 0) starts in the hover at the start
        history = []  # (task time, world position, yaw) of every tick: the frames perception can see
        for s in climb[:-1]:
            pos, yaw = world.to_world(s.pos, s.yaw)
            history.append((s.t - t_start, pos, yaw))
        rows = [(t, *p, y, np.nan, np.nan, np.nan, np.nan) for t, p, y in history]  # take-off: no task yet
        lag = int(round(latency * RATE_HZ))  # ticks between a frame's capture and the decision on it
        decisions, poses, depths, safe_points, captured = [], [], [], [], []
        outcome, hit, k, crossed, prev = "timeout", 0, 0, None, None
        while True:
            s = sim.state
            tau = s.t - t_start
            pos, yaw = world.to_world(s.pos, s.yaw)
            history.append((tau, pos, yaw))
            tc = time.perf_counter()
            clearance, nearest = world.clearance_over(prev[0], pos, prev[1], tau) if prev else world.clearance(pos, tau)
            if prev:
                crossed = c if (c := world.crossing(prev[0], pos)) is not None else crossed
            prev = pos, tau
            wall["clearance"] += time.perf_counter() - tc
            rows.append((tau, *pos, yaw, s.vel[0], -s.vel[1], -s.vel[2], clearance))
            if clearance <= 0:
                outcome, hit = "collision", nearest
                break
            if (end := world.finished(pos, crossed)) is not None:
                outcome = end
                break
            if tau >= duration - 1e-9:
                break
            if k % PERCEPTION_EVERY == 0:
                t_frame, p_frame, y_frame = history[max(0, len(history) - 1 - lag)]
                pose = camera_pose(p_frame, y_frame)
                t_scene = max(t_frame, 0.0)
                t0 = time.perf_counter()
                if rig is None and world.seen_renderer is world.renderer:  # one ray cast serves both
                    frame = seen = world.render(pose, t_scene, {*world.truth_modalities, *perceive.modalities(world)})
                else:
                    frame = world.render(pose, t_scene, world.truth_modalities)
                    seen = world.render(pose, t_scene, perceive.modalities(world), rig, seen=True)
                tr = time.perf_counter()
                obs = perceive(seen, world)
                t1 = time.perf_counter()
                sticks, point = decide(obs, world.goal_seen(pose, rig), dt * PERCEPTION_EVERY)
                sticks = np.asarray(sticks, np.float64)
                if car:  # the rover's speed is its throttle: the policy's forward stick drives it, yaw steers
                    sticks = np.array([0.0, 0.0, sticks[1], sticks[3]])
                if rig is not None and np.isfinite(point).all():  # the same ray in the scene camera's pixels
                    ray = np.linalg.solve(rig.K, np.append(point, 1.0))
                    point = (scene_K @ ray)[:2] / (scene_K @ ray)[2]
                wall["policy"] += time.perf_counter() - t1
                wall["render"] += tr - t0
                wall["render_steps"].append(tr - t0)
                wall["perception"] += t1 - tr
                wall["perception_steps"].append(t1 - tr)
                pilot.command(sticks)
                decisions.append((tau, *sticks))
                captured.append(t_scene)
                t2 = time.perf_counter()
                safe_points.append((*point, *world.ideal_safe_point(pose, t_scene, frame)))
                wall["truth"] += time.perf_counter() - t2
                poses.append(pose)
                if keep_depth:
                    depths.append(frame["depth"])
            _tick(sim, pilot, dt, wall)
            k += 1
        return Episode(
            world.scene.index,
            world.kind,
            perception,
            policy,
            outcome,
            np.array(rows, np.float64),
            np.array(decisions, np.float64).reshape(-1, 5),
            np.array(poses, np.float64).reshape(-1, 4, 4),
            np.array(safe_points, np.float64).reshape(-1, 4),
            np.array(captured, np.float64),
            depths,
            hit,
            wall,
        )
    finally:
        link.close()
        sim.close()
