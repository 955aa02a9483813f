"""One closed-loop episode: vehicle pose -> render -> perception -> policy -> RC override over MAVLink
-> simulated vehicle, on the simulation clock.

The vehicle is mavdeploy's simulated ArduCopter on a real UDP socket on 127.0.0.1, in Loiter, in
lock-step: every control tick (``RATE_HZ``) the Pilot sends one RC_CHANNELS_OVERRIDE, the vehicle
waits until it has parsed it, and only then advances by one tick. Perception and the policy run
every ``PERCEPTION_EVERY`` ticks (8 Hz); between them the Pilot repeats the latest sticks (the
thesis's robots: perception ~8 Hz, overrides >= 10 Hz). Nothing reads the wall clock, so the
trajectory is a function of (scene, perception, policy, seed) alone: the same bytes every run.

After every tick the robot sphere (the task's radius) is checked against the scene's exact
distance query (in moving scenes also at every scene frame time since the last tick); the episode ends on the goal (forest: past the goal plane; gap: wholly behind the wall, having crossed its face inside its outline, so through a hole — or ``around`` it past its edge), a collision
(clearance <= 0) or the timeout (dodge: the end of the scene's throws). A static scene's clearance is
sampled at the ticks (at 1.5 m/s, every 6.3 cm of path).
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

from .agents import make_perception, make_policy
from .world import TaskWorld, camera_pose

RATE_HZ = 24.0  # RC overrides and vehicle steps
PERCEPTION_EVERY = 3  # ticks: 8 Hz
TIMEOUT = 20.0  # simulated seconds (forest)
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
        tr = self.trajectory
        steps = np.linalg.norm(np.diff(tr[:, 1:4], axis=0), axis=1)
        return {"scene": self.scene, "task": self.task, "perception": self.perception, "policy": self.policy,
                "outcome": self.outcome, "success": self.outcome == ("timeout" if self.task == "dodge" else "goal"),
                "time": float(tr[-1, 0]), "path_length": float(steps.sum()),
                "min_clearance": float(tr[:, 8].min()), "hit_id": self.hit_id,
                "safe_point_error": self.safe_point_error}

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


def fly(world: TaskWorld, perception: str, policy: str, seed: int, timeout: float = TIMEOUT,
        keep_depth: bool = False) -> Episode:
    """Fly one episode in ``world``; see the module docstring."""
    perceive, decide = make_perception(perception), make_policy(policy)
    duration = world.duration if world.duration is not None else timeout
    dt = 1.0 / RATE_HZ
    sim = SimVehicle("copter", f"udpin:127.0.0.1:{_free_udp_port()}", seed=seed)
    link = VehicleLink(sim.endpoint.replace("udpin", "udpout"))
    wall = {"clearance": 0.0, "truth": 0.0, "render": 0.0, "perception": 0.0, "policy": 0.0, "mavlink": 0.0, "dynamics": 0.0, "perception_steps": [], "render_steps": []}
    try:
        connecting = threading.Thread(target=link.connect, kwargs={"timeout": 5})
        connecting.start()
        if not sim.pump(lambda: sim.gcs_heartbeat_t is not None, timeout=5):
            raise RuntimeError("flybench: the deploy link sent no heartbeat to the simulated vehicle")
        sim.step(0.0)  # t = 0: the vehicle's first heartbeat answers the link
        connecting.join()
        # airborne at the start, in Loiter (the task starts in flight; take-off is not benchmarked)
        pos0, yaw0 = world.start_ned()
        sim.state = VehicleState(pos=pos0, yaw=yaw0, landed=False, hold=(0.0, 0.0))
        sim.mode, sim.armed = "LOITER", True
        pilot = Pilot(link, ChannelMap.copter(max_speed=sim.params.loiter.speed), PilotConfig(rate_hz=RATE_HZ),
                      clock=lambda: sim.time)
        rows, decisions, poses, depths, safe_points = [], [], [], [], []
        outcome, hit, k, crossed = "timeout", 0, 0, None
        while True:
            s = sim.state
            pos, yaw = world.to_world(s.pos, s.yaw)
            tc = time.perf_counter()
            clearance, nearest = world.clearance_over(prev[0], pos, prev[1], s.t) if rows else world.clearance(pos, s.t)
            if rows:
                crossed = c if (c := world.crossing(prev[0], pos)) is not None else crossed
            prev = pos, s.t
            wall["clearance"] += time.perf_counter() - tc
            rows.append((s.t, *pos, yaw, s.vel[0], -s.vel[1], -s.vel[2], clearance))
            if clearance <= 0:
                outcome, hit = "collision", nearest
                break
            if (end := world.finished(pos, crossed)) is not None:
                outcome = end
                break
            if s.t >= duration - 1e-9:
                break
            if k % PERCEPTION_EVERY == 0:
                pose = camera_pose(pos, yaw)
                t0 = time.perf_counter()
                frame = world.render(pose, s.t, {*world.truth_modalities, *perceive.modalities(world)})
                tr = time.perf_counter()
                obs = perceive(frame, world)
                t1 = time.perf_counter()
                sticks, point = decide(obs, world.goal_pixel(pose), dt * PERCEPTION_EVERY)
                sticks = np.asarray(sticks, np.float64)
                wall["policy"] += time.perf_counter() - t1
                wall["render"] += tr - t0
                wall["render_steps"].append(tr - t0)
                wall["perception"] += t1 - tr
                wall["perception_steps"].append(t1 - tr)
                pilot.command(sticks)
                decisions.append((s.t, *sticks))
                t2 = time.perf_counter()
                safe_points.append((*point, *world.ideal_safe_point(pose, s.t, frame)))
                wall["truth"] += time.perf_counter() - t2
                poses.append(pose)
                if keep_depth:
                    depths.append(frame["depth"])
            t0 = time.perf_counter()
            n = sim.overrides_received
            if pilot.tick() is None or not sim.pump(lambda: sim.overrides_received > n, timeout=2):
                raise RuntimeError(f"flybench: override not delivered at t={s.t:.3f} s (pilot {pilot.mode})")
            t1 = time.perf_counter()
            sim.step(dt)
            wall["mavlink"] += t1 - t0
            wall["dynamics"] += time.perf_counter() - t1
            k += 1
        return Episode(world.scene.index, world.kind, perception, policy, outcome,
                       np.array(rows, np.float64), np.array(decisions, np.float64).reshape(-1, 5),
                       np.array(poses, np.float64).reshape(-1, 4, 4), np.array(safe_points, np.float64).reshape(-1, 4),
                       depths, hit, wall)
    finally:
        link.close()
        sim.close()
