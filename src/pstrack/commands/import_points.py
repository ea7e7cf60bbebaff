"""``pstrack import``: clicks from a labelling tool -> a points folder.

``pstrack import --from cvat-video|label-studio|csv FILE [FILE ...] --data ROOT --out DIR``
writes ``<DIR>/<sequence>.txt`` (``frame,id,x,y[,conf]``, pixels, 1-based frames) for
every sequence the files label, ``<DIR>/classes.json`` (each track's label, its class)
and ``<DIR>/config.yaml``. The formats are described in :mod:`pstrack.formats`.

Python: :func:`pstrack.formats.importing.import_points` ``(fmt, files, data, out, ...) -> dict``.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from pstrack.folder_kind import writing_folder
from pstrack.formats import IMPORT_FORMATS
from pstrack.formats.importing import import_points
from pstrack.locks import refuse_input_as_output


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="exported annotation file(s)")
    p.add_argument("--from", dest="fmt", required=True, choices=IMPORT_FORMATS,
                   help="cvat-video: CVAT for video 1.1 XML or its export zip; label-studio: JSON export "
                        "of keypoint tasks; csv: frame,id,x,y[,conf,label,sequence] with a header")
    p.add_argument("--data", required=True, help="dataset root (the sequences the clicks label)")
    p.add_argument("--out", required=True, help="points folder to write <sequence>.txt to")
    p.add_argument("--sequence", help="the sequence a file labels when its content and name do not tell")
    p.add_argument("--split", help="dataset split (e.g. train)")
    p.add_argument("--frame-offset", type=int, default=0,
                   help="CVAT: add N to every frame (a task cut from a later part of the video); default 0")
    p.add_argument("--keyframes-only", action="store_true",
                   help="CVAT: keep only the frames a person clicked (keyframe=1), dropping CVAT's "
                        "interpolation, for 'pstrack propagate'")
    p.add_argument("--overwrite", action="store_true",
                   help="replace points files (and their classes) already in --out that hold other points "
                        "(without it, such a file is refused, never replaced)")


@contextlib.contextmanager
def _no_annotation_server(points_dir):
    """Hold the lock ``pstrack annotate`` holds on a points folder it serves (refused while
    a server runs there: it would overwrite the import on its next change)."""
    if not (Path(points_dir) / "annotate").is_dir():
        yield
        return
    from pstrack.annotate.store import FolderLock

    lock = FolderLock(points_dir)
    try:
        yield
    finally:
        lock.release()


def run(args: argparse.Namespace) -> int:
    refuse_input_as_output(args.out, {"data": args.data})
    with writing_folder(args.out, "points"), _no_annotation_server(args.out):
        summary = import_points(args.fmt, args.files, args.data, args.out, args.sequence, args.split,
                                args.frame_offset, args.keyframes_only, args.overwrite)
    for name, s in summary.items():
        extra = f", {s['interpolated']} with conf < 1 (interpolated or occluded)" if s["interpolated"] else ""
        if s["drawn"]:
            extra += f", {s['drawn']} drawn boxes -> {Path(args.out) / 'drawn' / (name + '.txt')}"
        print(f"{name}: {s['points']} points, {s['tracks']} tracks, frames {s['frames'][0]}-{s['frames'][1]}, "
              f"classes {', '.join(s['classes'])}{extra} -> {Path(args.out) / (name + '.txt')}")
    return 0
