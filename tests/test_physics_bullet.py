"""pybullet's banner is kept off stderr only while pybullet imports: importing worldgen.physics leaves fd 2 alone."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from worldgen.physics.bullet import stderr_silenced

SCRIPT = """
import os, sys
import worldgen.physics as physics
assert "pybullet" not in sys.modules, "importing worldgen.physics imported pybullet"
os.write(2, b"fd2-after-import\\n")
world = physics.World(physics.PhysicsSettings())  # pybullet is imported here, quietly
world.close()
os.write(2, b"fd2-after-world\\n")
sys.stderr.write("python-stderr\\n")
"""


def test_stderr_works_after_importing_physics_and_the_banner_stays_hidden():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stderr.decode().splitlines() == ["fd2-after-import", "fd2-after-world", "python-stderr"]


def test_stderr_silenced_restores_fd_2_when_the_block_raises(capfd):
    with pytest.raises(RuntimeError):
        with stderr_silenced():
            os.write(2, b"hidden\n")
            raise RuntimeError("inside")
    os.write(2, b"shown\n")
    assert capfd.readouterr().err == "shown\n"


def test_collision_shapes_keep_nothing_they_are_given():
    """pybullet 3.2.7 keeps two references to a ``vertices``/``indices`` list and to each vertex in it, so every
    collision mesh a worker built stayed in memory; ``create_collision_shape`` releases them, and the shape is the
    same (the same AABB as the plain call's)."""
    import numpy as np

    from worldgen.physics.bullet import pb
    from worldgen.physics.shapes import _owned, create_collision_shape

    cid = pb.connect(pb.DIRECT)
    try:
        rng = np.random.default_rng(0)
        vertices = rng.normal(size=(300, 3)).tolist()
        indices = rng.integers(0, 300, size=900).tolist()
        cases = [
            (pb.GEOM_MESH, {"vertices": vertices}),
            (pb.GEOM_MESH, {"vertices": vertices, "indices": indices, "flags": pb.GEOM_FORCE_CONCAVE_TRIMESH}),
            (pb.GEOM_BOX, {"halfExtents": [0.1, 0.2, 0.3], "collisionFramePosition": rng.normal(size=3).tolist()}),
        ]
        for geometry, kwargs in cases:
            given = [o for v in kwargs.values() if isinstance(v, list) for o in _owned(v)]
            before = [sys.getrefcount(o) for o in given]
            ours = create_collision_shape(cid, geometry, **kwargs)
            after = [sys.getrefcount(o) for o in given]
            assert after == before, geometry
            plain = pb.createCollisionShape(geometry, physicsClientId=cid, **kwargs)
            bodies = [pb.createMultiBody(0, s, physicsClientId=cid) for s in (ours, plain)]
            assert pb.getAABB(bodies[0], physicsClientId=cid) == pb.getAABB(bodies[1], physicsClientId=cid)
    finally:
        pb.disconnect(cid)


def test_simulating_a_scene_again_leaves_no_objects_behind(tiny_spec_path):
    """The same pile scene generated again and again: Python's live objects stay as many (1,294 more per scene
    before, the leaked vertex lists)."""
    import gc

    from worldgen.generators import generate_scene
    from worldgen.spec import load_spec

    spec = load_spec(tiny_spec_path)
    for _ in range(2):
        generate_scene(spec, 0)  # caches warm
    gc.collect()
    start = len(gc.get_objects())
    for _ in range(4):
        generate_scene(spec, 0)
    gc.collect()
    assert len(gc.get_objects()) - start < 4 * 20
