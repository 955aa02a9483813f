"""Read EXR files the way users' tools do, in a fresh interpreter: ``python other_readers.py OUT.npz FILE...``.

Writes, for file k, ``cv2_k`` (``cv2.imread(path, cv2.IMREAD_UNCHANGED)``, absent when it returns None),
``bpy_size_k`` and ``bpy_pixels_k`` (``bpy.data.images.load``: size and the flat RGBA float pixels).
OPENCV_IO_ENABLE_OPENEXR is set before cv2 is imported, as OpenCV requires.
"""

import os
import sys

os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"

import bpy  # noqa: E402
import cv2  # noqa: E402
import numpy as np  # noqa: E402

out, paths = sys.argv[1], sys.argv[2:]
arrays = {}
for k, path in enumerate(paths):
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is not None:
        arrays[f"cv2_{k}"] = img
    image = bpy.data.images.load(path)
    arrays[f"bpy_size_{k}"] = np.array(image.size)
    arrays[f"bpy_pixels_{k}"] = np.array(image.pixels[:], np.float32)
np.savez(out, **arrays)
