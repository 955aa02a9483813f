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
