"""COCO instance annotations: ``images/<seq>/frame_NNNN.png`` + ``annotations/instances.json`` with
run-length-encoded masks (pycocotools' compressed RLE), one annotation per visible object per image.

Categories are the dataset's semantic classes (id k = ``class_names[k]``, background left out); each
annotation carries WorldGen's ``instance_id`` and the image its (scene, camera, frame), so results can
be joined back to the shards. Masks are exact: decoding the RLE gives ``instance == instance_id``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from ..preview import rgb_to_display
from .common import open_reader, samples, sequence_name, stage_png


def annotations(instance: np.ndarray, semantic: np.ndarray, image_id: int, first_id: int) -> list[dict]:
    """One COCO annotation per instance id present in the image (ids ascending)."""
    out = []
    for k, iid in enumerate(i for i in np.unique(instance) if i != 0):
        mask = instance == iid
        rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
        classes = np.unique(semantic[mask])
        out.append(
            {
                "id": first_id + k,
                "image_id": image_id,
                "category_id": int(classes[0]),
                "segmentation": {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")},
                "area": float(mask_utils.area(rle)),
                "bbox": [float(v) for v in mask_utils.toBbox(rle)],
                "iscrowd": 0,
                "instance_id": int(iid),
            }
        )
    return out


def export(root: Path, out: Path, cameras=None, progress: bool = False) -> int:
    reader = open_reader(root, "coco", ["rgb", "instance", "semantic"], cameras)
    names = reader.meta["class_names"]
    images, anns = [], []
    for ref, s in samples(reader, progress, "coco"):
        rel = f"images/{sequence_name(ref)}/frame_{ref.frame:04d}.png"
        stage_png(out / rel, rgb_to_display(s["rgb"]))
        image_id = len(images) + 1
        h, w = s["instance"].shape
        images.append(
            {
                "id": image_id,
                "file_name": rel,
                "width": int(w),
                "height": int(h),
                "scene": ref.scene,
                "camera": ref.camera,
                "frame": ref.frame,
            }
        )
        anns += annotations(s["instance"], s["semantic"], image_id, len(anns) + 1)
    doc = {
        "info": {
            "description": f"WorldGen dataset {reader.meta['name']}",
            "version": str(reader.meta["format_version"]),
            "spec_sha256": reader.meta["spec_sha256"],
        },
        "images": images,
        "annotations": anns,
        "categories": [{"id": k, "name": n, "supercategory": "worldgen"} for k, n in enumerate(names) if k > 0],
    }
    (out / "annotations").mkdir()
    (out / "annotations" / "instances.json").write_text(json.dumps(doc) + "\n")
    return len(images)
