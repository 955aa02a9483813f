"""Deterministic rigid-body simulation with Bullet (pybullet, headless DIRECT).

Each :class:`World` owns a private physics client (always disconnected), so simulations are
independent within one process and across worker processes, and the same input gives
bit-identical poses. One Bullet step advances ``timestep`` seconds in ``substeps`` internal
steps, exactly as the spec says; frames are sampled on whole steps, so recorded times are exact.

Beyond gravity a simulation may have force fields (:mod:`worldgen.forcefields`, evaluated once
per step and held over its substeps), scripted impulses (:class:`Push`), kinematic bodies that
follow a path (``RigidBody.path``: pushers for nudging experiments), and may start recording
only once every dynamic body has settled (:class:`Settle`). :func:`run` takes an ``on_step``
hook that may add or remove bodies mid-run (fragmentation does).

The package, by concern: :mod:`.model` (what a simulation takes and gives), :mod:`.world` (a private
Bullet world and its step), :mod:`.runner` (warmup, settling, frame sampling, pushes),
:mod:`.shapes` (collision shapes and inertia), :mod:`.vhacd` (convex decomposition and its cache),
:mod:`.bullet` (pybullet, imported on first use).
"""

from .model import (
    COLLISION_SHAPES,
    HULL_MARGIN,
    KinematicPath,
    PhysicsError,
    PhysicsSettings,
    Push,
    RigidBody,
    Settle,
    SimResult,
)
from .runner import run, simulate
from .vhacd import VHACD_RESOLUTION, convex_decomposition
from .world import World

__all__ = [
    "COLLISION_SHAPES",
    "HULL_MARGIN",
    "KinematicPath",
    "PhysicsError",
    "PhysicsSettings",
    "Push",
    "RigidBody",
    "Settle",
    "SimResult",
    "World",
    "run",
    "simulate",
    "convex_decomposition",
    "VHACD_RESOLUTION",
]
