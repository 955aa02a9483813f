"""The car's street task: the rover on a seeded Helsinki street, driven by the depth policy or straight on."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from flybench.agents import CAR_FORWARD, Driver, Goal, drive
from flybench.episode import fly
from flybench.runner import vehicle_seed
from flybench.world import CAR_RADIUS, TaskWorld, camera_pose
from worldgen.pipeline import generate_scene
from worldgen.spec import load_spec

CITY = Path(__file__).resolve().parents[3] / "scenespecs" / "city.toml"
# the README's street task: the street camera at 0.5 m, 12 m along its road, parked cars (frame 0)
STREET = [
    'generator.city.camera.preset="street"',
    "generator.city.camera.street.eye_height=0.5",
    "generator.city.camera.street.speed=1.0",
    "generator.city.camera.street.pitch=0",
    "dataset.frames=13",
    "dataset.fps=1",
    "generator.city.radius=150",
    "generator.city.vehicles=50",
    "camera.resolution=[64,48]",
    "dataset.scenes=20",
]
OPEN_STREET = 4  # its 12 m are clear of obstacles (min clearance 2.4 m straight on)
STREET_TIMEOUT = 40.0  # simulated s: 12 m at 0.8 m/s and the way around (the README's --timeout 40)


K64 = np.array([[45.7, 0.0, 32.0], [0.0, 45.7, 24.0], [0.0, 0.0, 1.0]])  # 64x48 at 70 degrees


def _goal_at(right: float, ahead: float, K=K64) -> Goal:
    """A goal ``right`` and ``ahead`` metres of a level camera (OpenCV frame), as TaskWorld.goal_seen gives it."""
    position = np.array([right, 0.0, ahead])
    pixel = (K @ position)[:2] / ahead if ahead > 0 else K[:2, 2].copy()
    return Goal(pixel, position, K)


def test_drive_turns_towards_a_goal_behind_or_beside_it_and_slows_into_the_goal_circle():
    far = np.full((48, 64), 20.0, np.float32)
    for right in (2.0, -2.0):  # goal behind, to the right / left: turn towards it, in place
        sticks, _ = drive(far, _goal_at(right, -3.0))
        assert np.sign(sticks[3]) == np.sign(right) and abs(sticks[3]) > 0.5 and sticks[1] == 0.0
    sticks, _ = drive(far, _goal_at(3.0, 0.5))  # abeam, out of the 70 degree view: a hard turn, barely driving
    assert sticks[3] > 0.5 and sticks[1] < 0.2 * CAR_FORWARD
    near, _ = drive(far, _goal_at(0.0, 1.2))  # straight ahead, nearly there: slower than on the open road
    assert 0 < near[1] < 0.7 * CAR_FORWARD and abs(near[3]) < 0.05
    # the steering is damped: a goal 20 degrees off asks for less than full stick (the old P law saturated)
    assert 0.1 < drive(far, _goal_at(math.tan(math.radians(20)) * 10, 10.0))[0][3] < 0.5


def test_drive_remembers_an_obstacle_that_has_left_its_view_beside_it():
    def ahead_of(pose):  # a goal 10 m straight ahead of the camera at pose
        position = (np.linalg.inv(pose) @ np.append(pose[:3, 3] + 10 * pose[:3, 2], 1.0))[:3]
        return Goal(K64[:2, 2].copy(), position, K64, pose)

    far = np.full((48, 64), 20.0, np.float32)
    seen = far.copy()
    seen[:24, 56:] = 1.0  # a parked car at the right edge of the view, 1 m ahead
    before = camera_pose(np.array([0.0, 0.0, 0.5]), 0.0)
    after = camera_pose(np.array([0.6, 0.0, 0.5]), math.radians(-15))  # 0.6 m on, turned 15 degrees right
    car = Driver()
    car({"depth": seen}, ahead_of(before), 0.125)
    # now it is beside the car, 38-45 degrees right (out of the 70 degree view) and in its way: stop
    assert car({"depth": far}, ahead_of(after), 0.125)[0][1] == 0.0
    assert drive(far, ahead_of(after))[0][1] == pytest.approx(CAR_FORWARD)  # what the view alone would do
    # ... and it turns away from it, left, in place, though the view says straight on (no dead-lock)
    assert car({"depth": far}, ahead_of(after), 0.125)[0][3] < -0.3


def test_drive_steers_away_from_the_near_side_and_slows_by_clearance():
    far = np.full((48, 64), 20.0, np.float32)
    goal = _goal_at(0.0, 12.0)
    sticks, point = drive(far, goal)
    assert sticks[1] == pytest.approx(CAR_FORWARD) and abs(sticks[3]) < 0.05  # open street: on, straight
    blocked = far.copy()
    blocked[:30, 10:36] = 1.2  # a parked car left of centre, above the horizon (and on the road below it)
    sticks, point = drive(blocked, goal)
    assert sticks[3] > 0.3 and point[0] > 36  # steers right, into the free columns
    assert 0 < sticks[1] < CAR_FORWARD  # slower: the corridor ahead is only 1.2 m clear
    below = far.copy()
    below[30:] = 0.5  # the road below the horizon is never an obstacle
    assert drive(below, goal)[0][1] == pytest.approx(CAR_FORWARD)
    wall = np.full((48, 64), 0.4, np.float32)
    assert drive(wall, goal)[0][1] == 0.0  # nothing clear: stop (and turn)


def _parked_ahead(spec, index: int, metres: int):
    """The street of scene ``index`` with one of its parked cars moved onto the rover's lane ``metres`` ahead."""
    scene = generate_scene(spec, index)
    route = np.stack([P[:3, 3] for P in scene.cameras[0].poses])
    car = next(o for o in scene.objects if o.name.startswith("vehicle_"))
    t = route[metres + 1] - route[metres - 1]
    yaw = math.atan2(t[1], t[0])
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    pose[:3, 3] = (*route[metres, :2], 0.03)
    moved = dataclasses.replace(car, poses=np.repeat(pose[None], scene.frames, 0))
    return dataclasses.replace(scene, objects=[moved if o is car else o for o in scene.objects]), car.instance_id


def test_the_depth_policy_drives_around_a_parked_car_that_straight_on_hits():
    spec = load_spec(CITY, STREET)
    scene, car_id = _parked_ahead(spec, OPEN_STREET, 6)
    world = TaskWorld(scene)
    assert world.kind == "street" and world.vehicle == "car" and world.robot_radius == CAR_RADIUS
    assert 11.5 < np.linalg.norm(world.goal - world.start) <= 12.0 + 1e-6
    seed = vehicle_seed(spec, OPEN_STREET)
    straight = fly(world, "gt", "straight", seed, timeout=STREET_TIMEOUT)
    assert straight.outcome == "collision" and straight.hit_id == car_id
    ep = fly(world, "gt", "drive", seed, timeout=STREET_TIMEOUT)
    assert ep.outcome == "goal", (ep.outcome, ep.hit_id)
    tr = ep.trajectory
    assert np.all(tr[:, 0] >= 0) and np.allclose(tr[:, 3], world.start[2])  # no take-off: on the ground
    assert tr[:, 8].min() > 0
    assert ep.metrics["path_length"] > np.linalg.norm(world.goal[:2] - world.start[:2]) - 1.0
    assert np.abs(ep.decisions[:, 4]).max() > 0.3  # it steered (the rover's yaw stick)
    assert np.all(ep.decisions[:, 2] == 0) and ep.decisions[:, 3].max() > 0  # forward on the throttle


def test_the_shipped_street_spec_tows_a_car_parked_on_the_goal():
    from worldgen.collision import CollisionWorld

    spec = load_spec(CITY.parent / "street.toml")
    scene = generate_scene(spec, 15)  # its 20 m route ends inside a parked car
    world = TaskWorld(scene)
    assert world.kind == "street" and 19.0 < sum(np.linalg.norm(np.diff(world.route, axis=0), axis=1)) < 21.0
    before = CollisionWorld.from_scene(scene, 0, exclude=world.exclude).nearest(world.goal, CAR_RADIUS)[0][0]
    after = CollisionWorld.from_scene(world.scene, 0, exclude=world.exclude).nearest(world.goal, CAR_RADIUS)[0][0]
    assert before < 0 < after and len(world.scene.objects) < len(scene.objects)


def test_a_city_view_that_is_not_a_street_is_refused():
    spec = load_spec(CITY, [*STREET[1:], 'generator.city.camera.preset="drone"'])
    with pytest.raises(ValueError, match="generator.city.camera.preset: the car's street task needs"):
        TaskWorld(generate_scene(spec, 0))


@pytest.mark.slow
def test_a_street_benchmark_writes_its_episode_summary_and_map(tmp_path):
    import cv2

    from flybench.runner import run_benchmark

    spec = load_spec(CITY, [*STREET[:-1], "dataset.scenes=1"])
    summary = run_benchmark(spec, tmp_path, "gt", "drive", timeout=STREET_TIMEOUT, progress=False)
    assert summary["task"] == "street" and summary["episodes"] == 1
    row = summary["per_episode"][0]
    assert row["outcome"] in ("goal", "collision", "timeout") and row["safe_point_error"] is None
    img = cv2.imdecode(np.frombuffer((tmp_path / "paths.png").read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    # drawn in the episode's own frame (start at 0, heading +x): metres across, not the whole city
    assert img is not None and img.shape[1] < 60 * 25 and img.shape[0] < 60 * 20
