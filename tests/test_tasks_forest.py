"""Forest task: the solvable layout leaves a corridor (grid search on the exact collision query), masks, safe point."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from conftest import SPECS

from worldgen.collision import CollisionWorld
from worldgen.generators import generate_scene
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.spec import load_spec
from worldgen.tasks import add_task_outputs

CELL = 0.1  # metres


def _spec(*extra):
    return load_spec(SPECS / "forest.toml", ["dataset.frames=3", "camera.resolution=[64,48]", *extra])


def reachable(scene, y_half: float = 2.5, cell: float = CELL) -> bool:
    """Breadth-first search over a grid at flight height, across the field's width (|y| <= y_half): free cells
    keep the robot's sphere off every obstacle surface."""
    task = scene.task
    world = CollisionWorld.from_scene(scene, 0, exclude=(task.ground_id,))
    xs = np.arange(task.start[0], task.goal[0] + cell / 2, cell)
    ys = np.arange(-y_half, y_half + cell / 2, cell)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), np.full(X.size, task.start[2])], axis=1)
    free = (world.distance(pts, task.robot_radius) > 0).reshape(X.shape)
    i0, j0 = 0, int(np.argmin(np.abs(ys - task.start[1])))
    i1, j1 = len(xs) - 1, int(np.argmin(np.abs(ys - task.goal[1])))
    if not (free[i0, j0] and free[i1, j1]):
        return False
    seen = np.zeros_like(free)
    seen[i0, j0] = True
    queue = deque([(i0, j0)])
    while queue:
        i, j = queue.popleft()
        if (i, j) == (i1, j1):
            return True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                queue.append((a, b))
    return False


@pytest.mark.parametrize("obstacles,density", [("cylinders", 1.5), ("boxes", 1.0)])
def test_solvable_forest_leaves_a_corridor(obstacles, density):
    for seed in range(3):
        spec = _spec(
            f'generator.forest.obstacles="{obstacles}"',
            f"generator.forest.density={density}",
            f"dataset.seed={seed}",
            "generator.forest.min_spacing=0.05",
        )
        scene = generate_scene(spec, 0)
        assert len(scene.task.obstacles) >= 15
        assert reachable(scene)
        # the corridor camera itself never comes within the robot radius of an obstacle
        world = CollisionWorld.from_scene(scene, 0, exclude=(scene.task.ground_id,))
        assert np.all(world.distance(scene.cameras[0].poses[:, :3, 3], scene.task.robot_radius) > 0)


def test_grid_search_detects_a_blocked_forest():
    """Without the option, a dense field blocks some layouts: the check above can fail."""
    blocked = 0
    for seed in range(4):
        spec = _spec(
            'generator.forest.camera="spec"',
            "generator.forest.solvable=false",
            "generator.forest.density=2.0",
            "generator.forest.min_spacing=0.05",
            f"dataset.seed={seed}",
        )
        blocked += not reachable(generate_scene(spec, 0))
    assert blocked >= 1


@pytest.mark.slow
def test_solvable_trees_leave_a_corridor():
    spec = _spec('generator.forest.obstacles="trees"', "generator.forest.density=0.3", "dataset.seed=1")
    scene = generate_scene(spec, 0)
    assert len(scene.task.obstacles) >= 4 and reachable(scene, cell=0.2)


def test_trees_stand_on_uneven_ground():
    spec = _spec(
        'generator.forest.obstacles="trees"', "generator.forest.density=0.2", "generator.forest.ground_relief=0.3"
    )
    scene = generate_scene(spec, 0)
    ground = scene.objects[0].mesh
    assert np.ptp(ground.vertices[:, 2]) > 0.1
    zs = [o.position[2] for o in scene.task.obstacles]
    assert np.ptp(zs) > 0.01  # trees follow the terrain
    kinds = {len(scene.objects[o.instance_id - 1].mesh.split(only_watertight=False)) for o in scene.task.obstacles}
    assert min(kinds) >= 3  # trunk, branches and crown parts


def test_free_mask_and_safe_point():
    spec = _spec("camera.resolution=[96,72]")
    scene = generate_scene(spec, 0)
    frames = RaycastRenderer().render(scene, 0, {"depth", "instance"})
    add_task_outputs(scene, 0, frames)
    ids = [o.instance_id for o in scene.task.obstacles]
    cam = scene.cameras[0]
    for arrays in frames:
        free, depth, inst = arrays["free_mask"], arrays["depth"], arrays["instance"]
        # pinhole: range = depth * |K^-1 [u v 1]|; an obstacle pixel nearer than free_distance is never free
        jj, ii = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
        ray = np.stack([(jj - cam.K[0, 2]) / cam.K[0, 0], (ii - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(jj)], -1)
        rng = depth * np.linalg.norm(ray, axis=-1)
        near_obstacle = np.isin(inst, ids) & (rng < scene.task.free_distance)
        assert np.array_equal(free, ~near_obstacle)
        u, v = arrays["safe_point"]
        assert 0 <= u < cam.width and 0 <= v < cam.height and free[int(v), int(u)] or np.isnan(u)


def test_spec_errors_name_the_key():
    from worldgen.spec import SpecError

    with pytest.raises(SpecError, match=r"generator.forest: .*camera = 'corridor' needs solvable = true"):
        _spec("generator.forest.solvable=false")
    with pytest.raises(SpecError, match=r"\[generator.forest\] is given but generator.kind is 'gap'"):
        load_spec(SPECS / "gap.toml", ["generator.forest={}"])
    with pytest.raises(SpecError, match=r"generator.forest.obstacles"):
        _spec('generator.forest.obstacles="rocks"')
