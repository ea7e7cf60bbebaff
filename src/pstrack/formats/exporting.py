"""Exporting boxes: pseudo boxes or tracks -> a labelling tool or a training format.

:func:`export_boxes` loads the boxes (:func:`~pstrack.formats.boxes.load_boxes`) and writes
them as ``cvat-video`` (:mod:`.cvat`), ``label-studio`` (:mod:`.label_studio`), ``coco``
(:mod:`.coco`), ``yolo`` (:mod:`.yolo`) or ``mot`` (:mod:`.mot`), with the frames (:mod:`.media`)
the export names.
"""

from __future__ import annotations

from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.formats import EXPORT_FORMATS


def _video_name(seq) -> str:
    """The video a CVAT / Label Studio task shows: ``<seq>.mp4`` (``--write-video`` writes it
    from the very frames pstrack read, so that task frame k is MOT frame k)."""
    return f"{seq.name}.mp4"


def export_boxes(fmt: str, data, out, pseudo=None, tracks=None, classes=None, split: str | None = None,
                 images: bool = True, write_video: bool = False, media_url: str = "") -> dict:
    """Export boxes (see the module docstring). Returns ``{"files": [...], "boxes": {seq: n},
    "dropped": {seq: failed pseudo boxes left out}}``."""
    from pstrack.data.sequence import find_sequences
    from pstrack.formats.boxes import load_boxes
    from pstrack.formats.media import frame_image, sequence_video

    if fmt not in EXPORT_FORMATS:
        raise PstrackError(f"unknown export format '{fmt}' (one of {', '.join(EXPORT_FORMATS)})")
    all_seqs = find_sequences(data, split=split)
    boxes = load_boxes(all_seqs, pseudo, tracks, classes)
    seqs = [s for s in all_seqs if s.name in boxes]
    out = Path(out)
    files: list[Path] = []
    all_frames = tracks is not None
    if fmt == "cvat-video":
        from pstrack.formats.cvat import write_cvat_video

        files += [write_cvat_video(out / f"{s.name}.xml", s, boxes[s.name]) for s in seqs]
    elif fmt == "label-studio":
        from pstrack.formats.label_studio import label_config, write_label_studio_video
        from pstrack.fsutil import atomic_write_text

        files += [write_label_studio_video(out / f"{s.name}.json", s, boxes[s.name], media_url + _video_name(s))
                  for s in seqs]
        names = sorted({c for b in boxes.values() for c in b.classes()})
        files.append(atomic_write_text(out / "label_config.xml", label_config(classes=names, fps=seqs[0].fps)))
    elif fmt == "coco":
        from pstrack.formats.coco import COCO_SUBSET, write_coco_video

        root = out / "images" / COCO_SUBSET

        def image_path(seq, k):
            if images:
                return frame_image(seq, k, root / seq.name).relative_to(root).as_posix()
            return f"{seq.name}/{int(k):06d}.jpg"

        files.append(write_coco_video(out / "annotations" / f"instances_{COCO_SUBSET}.json", seqs, boxes,
                                      image_path, all_frames))
    elif fmt == "yolo":
        from pstrack.formats.yolo import write_yolo

        files.append(write_yolo(out, seqs, boxes, all_frames,
                                (lambda s, k, d: frame_image(s, k, d)) if images else (lambda s, k, d: None)))
    elif fmt == "mot":
        from pstrack.formats.mot import write_mot_gt

        for s in seqs:
            ext = ".jpg"
            if images:
                for k in s.frame_numbers:
                    ext = frame_image(s, k, out / s.name / "img1").suffix
            files.append(write_mot_gt(out, s, boxes[s.name], ext))
    if write_video:
        files += [sequence_video(s, out / _video_name(s)) for s in seqs]
    return {"files": files, "boxes": {s.name: len(boxes[s.name]) for s in seqs},
            "dropped": {s.name: boxes[s.name].dropped for s in seqs}}
