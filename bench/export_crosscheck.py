"""Read pstrack's exports with Datumaro and the Label Studio SDK, and print what they see.

These two readers cannot be installed beside pstrack: Datumaro 1.13 and label-studio-sdk
2.1 require ``opencv-python-headless<5``, pstrack ``opencv-python`` 5, and two OpenCV
distributions overwrite each other's ``cv2``. So this script runs in a separate venv and
only reads files (it imports nothing from pstrack)::

    python3 -m venv /tmp/xcheck && /tmp/xcheck/bin/pip install datumaro label-studio-sdk
    pstrack export --pseudo P --data D --to cvat-video --out EX/cvat      # and coco, yolo, mot, label-studio
    /tmp/xcheck/bin/python bench/export_crosscheck.py EX

It prints, per format found under EX (``cvat``, ``coco``, ``yolo``, ``mot``, ``ls``), the
items and boxes the reader loaded (CVAT also counts the ``outside`` rows, which are not
boxes) and, for Label Studio, whether ``LabelInterface.validate_annotation`` accepts each
task's result under the exported ``label_config.xml``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def datumaro_counts(path: Path, fmt: str) -> str:
    import datumaro as dm
    from datumaro.components.annotation import AnnotationType

    ds = dm.Dataset.import_from(str(path), fmt)
    boxes = [a for it in ds for a in it.annotations if a.type == AnnotationType.bbox]
    outside = sum(bool(a.attributes.get("outside")) for a in boxes)
    return f"{len(ds)} items, {len(boxes) - outside} boxes" + (f" (+{outside} outside rows)" if outside else "")


def main(root: Path) -> int:
    for name, fmt in (("cvat", "cvat"), ("coco", "coco_instances"), ("yolo", "yolo"), ("mot", "mot_seq")):
        if not (root / name).exists():
            continue
        paths = sorted((root / name).glob("*.xml")) if name == "cvat" else \
            sorted(p for p in (root / name).iterdir() if p.is_dir()) if name == "mot" else [root / name]
        for p in paths:
            print(f"datumaro {fmt:15s} {p.relative_to(root)}: {datumaro_counts(p, fmt)}")
    ls = root / "ls"
    if ls.is_dir():
        from label_studio_sdk.label_interface import LabelInterface

        li = LabelInterface((ls / "label_config.xml").read_text())
        for p in sorted(ls.glob("*.json")):
            for task in json.loads(p.read_text()):
                res = task["annotations"][0]["result"]
                ok = li.validate_annotation({"result": res})
                n = sum(len(r["value"]["sequence"]) for r in res)
                print(f"label-studio-sdk {p.relative_to(root)}: {len(res)} videorectangle tracks, {n} keyframes, "
                      f"validate_annotation={ok}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else ".")))
