"""Robot-task ground truth (thesis ch. 2.3, 5.3): gaps, forests and thrown obstacles.

``truth``: what a task scene carries (holes, obstacles, throws) and its NPZ keys; ``masks``: the
per-frame masks and safe point from depth and instance ids; ``holes``: hole outlines and their
clearance; ``throws``: the aim and the closest approach. The generators are
worldgen.generators.gap / forest / dodge; the collision query is worldgen.collision.
"""

from .masks import NEEDS, TASK_MODALITIES, add_task_outputs, task_frame
from .truth import DodgeTruth, ForestTruth, GapTruth, Hole, Obstacle, Throw, metadata

__all__ = [
    "NEEDS",
    "TASK_MODALITIES",
    "add_task_outputs",
    "task_frame",
    "DodgeTruth",
    "ForestTruth",
    "GapTruth",
    "Hole",
    "Obstacle",
    "Throw",
    "metadata",
]
