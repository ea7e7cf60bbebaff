"""Exporting boxes: pseudo boxes or tracks -> a labelling tool or a training format.

:func:`export_boxes` loads the boxes (:func:`~pstrack.formats.boxes.load_boxes`) and writes
them as ``cvat-video`` (:mod:`.cvat`), ``label-studio`` (:mod:`.label_studio`), ``coco``
(:mod:`.coco`), ``yolo`` (:mod:`.yolo`) or ``mot`` (:mod:`.mot`), with the frames (:mod:`.media`)
the export names.

An export folder holds one export: :data:`MANIFEST` lists the files it wrote. Exporting
into a folder that holds an earlier export is refused unless ``overwrite``, which first
removes the earlier export's files (so that no sequence, label or image link of it stays
behind); a folder that is not empty and holds no export is refused too.
"""

from __future__ import annotations

import json
from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.folder_kind import EXPORT_LIST as MANIFEST
from pstrack.folder_kind import check_folder_kind
from pstrack.formats import EXPORT_FORMATS
from pstrack.locks import LOCK_NAME


def _listing(out: Path) -> set[str]:
    """Relative paths of the files and links under ``out``."""
    if not out.is_dir():
        return set()
    return {p.relative_to(out).as_posix() for p in out.rglob("*")
            if (p.is_file() or p.is_symlink()) and p.name != LOCK_NAME}


def _clear_earlier_export(out: Path, overwrite: bool) -> set[str]:
    """Check ``out`` may take an export (see the module docstring); with ``overwrite``
    remove the files of the export it holds. Returns what stays in it."""
    if out.exists() and not out.is_dir():
        raise PstrackError("--out is a file, not a folder", out)
    if not out.is_dir() or not [p for p in out.iterdir() if p.name != LOCK_NAME]:
        return set()
    check_folder_kind(out, "export")          # never into points, pseudo boxes, tracks or a run
    manifest = out / MANIFEST
    if not manifest.is_file():
        if not overwrite:
            raise PstrackError("--out is not empty and holds no pstrack export: choose an empty or new "
                               "folder (--overwrite writes into it, keeping its other files)", out)
        return _listing(out)
    try:
        old = json.loads(manifest.read_text())
        files, what = list(old["files"]), f"{old['format']} of {old['data']}"
        if not all(isinstance(f, str) for f in files):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError):
        raise PstrackError("unreadable export list: move the folder away or remove it", manifest) from None
    if not overwrite:
        raise PstrackError(f"--out holds an earlier export ({what}); pass --overwrite to replace it "
                           "(its files are removed first) or choose another folder", out)
    for rel in files:
        parts = Path(rel).parts
        if not parts or Path(rel).is_absolute() or ".." in parts:
            raise PstrackError(f"export list names {rel!r}, outside the folder", manifest)
        target = out / rel
        target.unlink(missing_ok=True)
        for parent in target.parents:
            if parent == out or not parent.is_dir() or any(parent.iterdir()):
                break
            parent.rmdir()
    manifest.unlink()
    return _listing(out)


def _video_name(seq) -> str:
    """The video a CVAT / Label Studio task shows: ``<seq>.mp4`` (``--write-video`` writes it
    from the very frames pstrack read, so that task frame k is MOT frame k)."""
    return f"{seq.name}.mp4"


def export_boxes(fmt: str, data, out, pseudo=None, tracks=None, classes=None, split: str | None = None,
                 images: bool = True, write_video: bool = False, media_url: str = "",
                 overwrite: bool = False) -> dict:
    """Export boxes (see the module docstring). Returns ``{"files": [...], "boxes": {seq: n},
    "dropped": {seq: failed pseudo boxes left out}}``."""
    from pstrack.data.sequence import find_sequences
    from pstrack.formats.boxes import load_boxes
    from pstrack.fsutil import atomic_write_text

    if fmt not in EXPORT_FORMATS:
        raise PstrackError(f"unknown export format '{fmt}' (one of {', '.join(EXPORT_FORMATS)})")
    all_seqs = find_sequences(data, split=split)
    boxes = load_boxes(all_seqs, pseudo, tracks, classes)
    seqs = [s for s in all_seqs if s.name in boxes]
    out = Path(out)
    kept = _clear_earlier_export(out, overwrite)
    try:
        files = _write(fmt, out, seqs, boxes, tracks is not None, images, write_video, media_url)
    finally:        # also after a failure: a rerun with --overwrite then removes what was written
        listing = {"format": fmt, "data": str(Path(data).resolve()),
                   "boxes": str(Path(pseudo if pseudo is not None else tracks).resolve()),
                   "files": sorted(_listing(out) - kept - {MANIFEST})}
        if listing["files"]:
            atomic_write_text(out / MANIFEST, json.dumps(listing, indent=1) + "\n")
    return {"files": files, "boxes": {s.name: len(boxes[s.name]) for s in seqs},
            "dropped": {s.name: boxes[s.name].dropped for s in seqs}}


def _write(fmt: str, out: Path, seqs, boxes, all_frames: bool, images: bool, write_video: bool,
           media_url: str) -> list[Path]:
    """Write the export files of ``fmt`` under ``out``; returns the main ones."""
    from pstrack.formats.media import frame_image, sequence_video
    from pstrack.fsutil import atomic_write_text

    files: list[Path] = []
    if fmt == "cvat-video":
        from pstrack.formats.cvat import write_cvat_video

        files += [write_cvat_video(out / f"{s.name}.xml", s, boxes[s.name]) for s in seqs]
    elif fmt == "label-studio":
        from pstrack.formats.label_studio import label_config, write_label_studio_video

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
    return files
