"""COCO JSON with video fields (the CocoVID / TAO layout trackers train from).

The COCO layout (``<out>/annotations/instances_default.json``, images under
``<out>/images/default/``), one file for all sequences: ``videos`` (``id, name, width,
height, fps, length``), ``images`` (``id, file_name, width, height, video_id, frame_id``;
``frame_id`` is 0-based, MOT frame minus one; ``file_name`` is ``<seq>/<frame:06d>.jpg``,
relative to ``images/default/``),
``annotations`` (``id, image_id, video_id, category_id, track_id, instance_id, bbox``
top-left xywh pixels, ``area, iscrowd, score``) and ``categories``. ``track_id`` is
unique over the whole file (``instance_id`` likewise); the sequence's own id is kept in
``mot_track_id``. Only frames that hold boxes are listed for pseudo boxes (a frame
without clicks is unlabelled, not empty); every frame for tracks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pstrack.formats.boxes import BoxSet
from pstrack.fsutil import atomic_write_text

# The subset name in the file and folder names (CVAT's and Datumaro's default).
COCO_SUBSET = "default"


def coco_video_dict(seqs: list, boxes: dict[str, BoxSet], image_path, all_frames: bool) -> dict:
    """The COCO dict; ``image_path(seq, k)`` gives each image's ``file_name``."""
    names = sorted({c for b in boxes.values() for c in b.classes()})
    cat_id = {n: i + 1 for i, n in enumerate(names)}
    out = {"info": {"description": "pstrack export", "version": "1.0"}, "licenses": [],
           "categories": [{"id": cat_id[n], "name": n, "supercategory": "object"} for n in names],
           "videos": [], "images": [], "annotations": []}
    image_id = ann_id = track_base = 0
    for vid, seq in enumerate(seqs, start=1):
        b = boxes[seq.name]
        out["videos"].append({"id": vid, "name": seq.name, "width": seq.width, "height": seq.height,
                              "fps": seq.fps, "length": seq.length})
        frames = seq.frame_numbers if all_frames else sorted(set(b.frame.tolist()))
        ids = np.unique(b.id)
        global_track = {int(t): track_base + i + 1 for i, t in enumerate(ids)}
        track_base += len(ids)
        for k in frames:
            image_id += 1
            out["images"].append({"id": image_id, "file_name": image_path(seq, k), "width": seq.width,
                                  "height": seq.height, "video_id": vid, "frame_id": int(k) - 1})
            for r in b.in_frame(k):
                ann_id += 1
                x, y, w, h = (round(float(v), 2) for v in b.xywh[r])
                tid = int(b.id[r])
                out["annotations"].append({
                    "id": ann_id, "image_id": image_id, "video_id": vid,
                    "category_id": cat_id[b.label(tid)], "track_id": global_track[tid],
                    "instance_id": global_track[tid], "mot_track_id": tid, "bbox": [x, y, w, h],
                    "area": round(w * h, 2), "iscrowd": 0, "segmentation": [],
                    "score": round(float(b.score[r]), 4)})
    return out


def write_coco_video(path: str | Path, seqs: list, boxes: dict[str, BoxSet], image_path,
                     all_frames: bool) -> Path:
    """Write :func:`coco_video_dict` to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(coco_video_dict(seqs, boxes, image_path, all_frames)) + "\n")
