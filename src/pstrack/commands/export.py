"""``pstrack export``: pseudo boxes or tracks -> a labelling tool or a training format.

``pstrack export --pseudo DIR | --tracks DIR --data ROOT --to FORMAT --out PATH`` with
FORMAT one of ``cvat-video`` (``<PATH>/<seq>.xml``), ``label-studio`` (``<PATH>/<seq>.json``
plus ``label_config.xml``), ``coco`` (``<PATH>/annotations/instances_default.json``,
images in ``<PATH>/images/default/``), ``yolo``
(``<PATH>/labels/``, ``data.yaml``), ``mot`` (``<PATH>/<seq>/gt/gt.txt``, ``seqinfo.ini``).
COCO, YOLO and MOT exports get the frames they name under ``PATH`` (links to the image
files, or JPEGs decoded from a video) unless ``--no-images``; ``--write-video`` writes an
H.264 ``<PATH>/<seq>.mp4`` of each sequence for CVAT or Label Studio to annotate.

Python: :func:`pstrack.formats.exporting.export_boxes` ``(fmt, data, out, pseudo=None, tracks=None, ...) -> dict``.
"""

from __future__ import annotations

import argparse

from pstrack.formats import EXPORT_FORMATS
from pstrack.formats.exporting import export_boxes
from pstrack.locks import folder_lock, refuse_input_as_output


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pseudo", help="pseudo-box folder (pstrack pseudo); failed boxes are left out")
    src.add_argument("--tracks", help="tracks folder (pstrack track)")
    p.add_argument("--data", required=True, help="dataset root (frame sizes, frame rate, frames)")
    p.add_argument("--to", dest="fmt", required=True, choices=EXPORT_FORMATS, help="output format")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--classes", help="classes.json (track id -> class per sequence); default: the one "
                                     "pstrack import wrote into the points folder")
    p.add_argument("--split", help="dataset split (e.g. train)")
    p.add_argument("--no-images", action="store_true", help="coco/yolo/mot: do not put the frames beside the labels")
    p.add_argument("--write-video", action="store_true",
                   help="also write <out>/<seq>.mp4 (H.264, every frame at the sequence's frame rate), "
                        "the video to create the CVAT / Label Studio task from")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the earlier export in --out (its files are removed first); without it an "
                        "--out that is not empty is refused")
    p.add_argument("--media-url", default="",
                   help="label-studio: prefix of the video URL in each task (e.g. /data/local-files/?d=videos/)")


def run(args: argparse.Namespace) -> int:
    refuse_input_as_output(args.out, {"data": args.data, "pseudo-box": args.pseudo, "tracks": args.tracks})
    with folder_lock(args.out, "export folder"):
        result = export_boxes(args.fmt, args.data, args.out, args.pseudo, args.tracks, args.classes, args.split,
                              not args.no_images, args.write_video, args.media_url, args.overwrite)
    for name, n in result["boxes"].items():
        dropped = result["dropped"][name]
        note = f" ({dropped} failed pseudo boxes left out)" if dropped else ""
        print(f"{name}: {n} boxes{note}")
    print(f"wrote {len(result['files'])} file(s) under {args.out}")
    return 0
