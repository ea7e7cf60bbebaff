"""JRDB 2D tracking: sequences and their box labels.

Layout of a JRDB download (``train_dataset_with_activity/``, or the test set's folder)::

    <root>/images/image_stitched/<seq>/000000.jpg ...     the 3760x480 panorama
    <root>/images/image_<cam>/<seq>/000000.jpg ...        cameras 0, 2, 4, 6, 8 (752x480)
    <root>/labels/labels_2d_stitched/<seq>.json           boxes on the panorama
    <root>/labels/labels_2d/<seq>_image<cam>.json         boxes per camera

(``labels_2d_stitched/`` may also sit directly under ``<root>``.) A label file is
``{"labels": {"000000.jpg": [{"label_id": "pedestrian:N", "box": [x, y, w, h],
"attributes": {"occlusion": ..., "truncated": ..., "no_eval": ..., "interpolated": ...,
"area": ...}}, ...], ...}}`` with boxes in top-left xywh pixels.

pstrack numbers frames from 1 (MOT files): image ``000000.jpg`` is frame 1, so a JRDB frame
``k`` (0-based, as the toolkit's KITTI-style files count) is pstrack frame ``k + 1``. The
track id is the number after ``pedestrian:``.

:func:`read_jrdb_labels` gives a :class:`~pstrack.data.motio.MotTable` whose ``extra``
columns hold the attributes (indices :data:`COL_CLASS` ...): class (1, pedestrian),
occlusion level (Fully_visible 0, Mostly_visible 1, Severely_occluded 2, Fully_occluded 3,
the toolkit's order), no_eval, truncated and interpolated (0/1). Column 7 (conf) is 0 for
no_eval and fully occluded boxes, 1 otherwise, so ``read_gt(seq, evaluated_only=True)``
keeps the boxes a point-supervised run should click. Scoring applies the toolkit's own
rules (:mod:`pstrack.eval.benchmarks`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from pstrack.data.motio import MAX_EXACT_INT, MotTable
from pstrack.errors import PstrackError

OCCLUSION_LEVELS = ("Fully_visible", "Mostly_visible", "Severely_occluded", "Fully_occluded")
FULLY_OCCLUDED = 3
COL_CLASS, COL_OCCLUSION, COL_NO_EVAL, COL_TRUNCATED, COL_INTERPOLATED = range(5)
STITCHED_SIZE = (3760, 480)     # width, height of the panorama
CAMERA_SIZE = (752, 480)
FPS = 15.0
CAMERAS = ("image_0", "image_2", "image_4", "image_6", "image_8")


def _labels_dir(root: Path) -> Path:
    return root / "labels" if (root / "labels").is_dir() else root


def is_jrdb_root(root: str | Path) -> bool:
    """True when ``root`` holds JRDB's ``labels_2d_stitched/`` or ``images/image_stitched/``."""
    root = Path(root)
    return root.is_dir() and ((_labels_dir(root) / "labels_2d_stitched").is_dir()
                              or (root / "images" / "image_stitched").is_dir())


def _flag(value, path: Path, key: str, name: str) -> int:
    if isinstance(value, bool) or value in (0, 1):
        return int(bool(value))
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return int(value.strip().lower() == "true")
    raise PstrackError(f"JRDB label of {key}: attribute '{name}' is {value!r}, not true/false", path)


def read_jrdb_labels(path: str | Path) -> MotTable:
    """Boxes of one JRDB label file (``labels_2d_stitched/<seq>.json`` or a per-camera
    ``labels_2d/`` file) as a MotTable: 1-based frames, top-left xywh pixels, attributes in
    ``extra`` (see the module docstring). ``line`` holds the 1-based position of the box in
    the file's box order (JSON has no useful line numbers once parsed); errors name the
    image key."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise PstrackError("JRDB label file not found", path) from None
    except json.JSONDecodeError as exc:
        raise PstrackError(f"malformed JRDB label file: {exc.msg}", path, exc.lineno) from None
    labels = doc.get("labels") if isinstance(doc, dict) else None
    if not isinstance(labels, dict):
        raise PstrackError("JRDB label file has no 'labels' object", path)
    rows: list[list[float]] = []
    for key in sorted(labels):
        stem = Path(key).stem
        if not stem.isdigit():
            raise PstrackError(f"JRDB label key '{key}' is not a numbered image name", path)
        frame = int(stem) + 1
        boxes = labels[key]
        if not isinstance(boxes, list):
            raise PstrackError(f"JRDB labels of {key} are not a list", path, frame=frame)
        for obj in boxes:
            try:
                tid = int(str(obj["label_id"]).rsplit(":", 1)[-1])
                x, y, w, h = (float(v) for v in obj["box"])
                attrs = obj.get("attributes", {})
                occ_name = attrs.get("occlusion", "Fully_visible")
            except (KeyError, TypeError, ValueError):
                raise PstrackError(f"malformed JRDB box in {key}: need 'label_id' "
                                   "('pedestrian:N') and 'box' [x, y, w, h]", path, frame=frame) from None
            if occ_name not in OCCLUSION_LEVELS:
                raise PstrackError(f"JRDB box in {key} has occlusion {occ_name!r} (known: "
                                   f"{', '.join(OCCLUSION_LEVELS)})", path, frame=frame)
            if not all(math.isfinite(v) for v in (x, y, w, h)) or abs(tid) > MAX_EXACT_INT:
                raise PstrackError(f"JRDB box in {key} has a non-finite coordinate or an id out of range",
                                   path, frame=frame)
            if w < 0 or h < 0:
                raise PstrackError(f"JRDB box in {key} has a negative width or height", path, frame=frame)
            occ = OCCLUSION_LEVELS.index(occ_name)
            no_eval = _flag(attrs.get("no_eval", False), path, key, "no_eval")
            trunc = _flag(attrs.get("truncated", False), path, key, "truncated")
            interp = _flag(attrs.get("interpolated", False), path, key, "interpolated")
            conf = 0.0 if (no_eval or occ == FULLY_OCCLUDED) else 1.0
            rows.append([frame, tid, x, y, w, h, conf, 1, occ, no_eval, trunc, interp])
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 12)
    return MotTable(frame=a[:, 0].astype(np.int64), id=a[:, 1].astype(np.int64),
                    xywh=a[:, 2:6].astype(np.float32), score=a[:, 6].astype(np.float32),
                    extra=a[:, 7:], line=np.arange(1, len(a) + 1, dtype=np.int64), path=path)


def _label_file(root: Path, seq: str, view: str) -> Path:
    lab = _labels_dir(root)
    if view == "stitched":
        return lab / "labels_2d_stitched" / f"{seq}.json"
    return lab / "labels_2d" / f"{seq}_{view.replace('_', '')}.json"


def _image_dir(root: Path, seq: str, view: str) -> Path:
    return root / "images" / ("image_stitched" if view == "stitched" else view) / seq


def jrdb_sequences(root: str | Path, view: str | None = None, frames_required: bool = True):
    """The JRDB sequences under ``root`` (sorted by name), as
    :class:`~pstrack.data.sequence.Sequence` objects whose ``gt_path`` is the label file.

    Args:
        view: ``"stitched"`` (default: the panorama) or one camera, ``"image_0"`` ...
            ``"image_8"``; per-camera sequences are named ``<seq>_image<cam>`` (as their
            label files are).
        frames_required: with ``False`` a sequence whose images are absent opens labels-only
            (enough to score), its length the last labelled frame.
    """
    from pstrack.data.sequence import ImageFolderSource, NoFrames, Sequence

    root = Path(root)
    view = view or "stitched"
    if view != "stitched" and view not in CAMERAS:
        raise PstrackError(f"unknown JRDB view '{view}' (known: stitched, {', '.join(CAMERAS)})", root)
    names = set()
    img_root = root / "images" / ("image_stitched" if view == "stitched" else view)
    if img_root.is_dir():
        names |= {p.name for p in img_root.iterdir() if p.is_dir()}
    lab = _labels_dir(root) / ("labels_2d_stitched" if view == "stitched" else "labels_2d")
    suffix = "" if view == "stitched" else "_" + view.replace("_", "")
    if lab.is_dir():
        names |= {p.stem[: len(p.stem) - len(suffix)] for p in lab.glob(f"*{suffix}.json")}
    if not names:
        raise PstrackError(f"no JRDB sequences for view '{view}' (no {img_root} or {lab})", root)
    seqs = []
    default_size = STITCHED_SIZE if view == "stitched" else CAMERA_SIZE
    for name in sorted(names):
        gt = _label_file(root, name, view)
        gt_path = gt if gt.is_file() else None
        source = ImageFolderSource(_image_dir(root, name, view), ".jpg", offset=1)
        if source.files:
            first = cv2.imread(str(next(iter(source.files.values()))), cv2.IMREAD_COLOR)
            if first is None:
                raise PstrackError("unreadable frame image", next(iter(source.files.values())))
            h, w = first.shape[:2]
            length = max(source.files)
        elif frames_required:
            raise PstrackError(f"no frames: {_image_dir(root, name, view)} holds no '*.jpg' images",
                               root)
        else:
            if gt_path is None:
                continue
            w, h = default_size
            length = int(read_jrdb_labels(gt_path).frame.max(initial=1))
            source = NoFrames(_image_dir(root, name, view), length)
        seq_name = name if view == "stitched" else f"{name}{suffix}"
        seqs.append(Sequence(seq_name, _image_dir(root, name, view), w, h, FPS, length, gt_path, source))
    return seqs
