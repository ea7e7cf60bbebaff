"""MOTChallenge ground-truth layout (CVAT's "MOT 1.1" import format).

Per sequence ``<out>/<seq>/gt/gt.txt`` with ``frame,id,x,y,w,h,1,class,1`` rows (1-based
frames, top-left xywh pixels; column 7 is MOT's "consider" flag, always 1; ``class`` the
1-based line of ``gt/labels.txt``; visibility 1), ``<out>/<seq>/gt/labels.txt`` (one class
a line) and ``<out>/<seq>/seqinfo.ini``. Scores are not kept (the format has no column
for them): the CVAT, Label Studio and COCO exports keep ``S_joint``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pstrack.formats.boxes import BoxSet
from pstrack.fsutil import atomic_write_text


def write_mot_gt(out: str | Path, seq, b: BoxSet, im_ext: str = ".jpg") -> Path:
    """Write one sequence's MOT 1.1 folder under ``out`` (``im_ext``: the extension of
    its ``img1/`` frames); returns its ``gt/gt.txt``."""
    folder = Path(out) / seq.name
    classes = b.classes()
    index = {n: i + 1 for i, n in enumerate(classes)}
    order = np.lexsort((b.id, b.frame))
    rows = []
    for r in order:
        x, y, w, h = (float(v) for v in b.xywh[r])
        rows.append(f"{int(b.frame[r])},{int(b.id[r])},{x:.2f},{y:.2f},{w:.2f},{h:.2f},1,"
                    f"{index[b.label(int(b.id[r]))]},1\n")
    atomic_write_text(folder / "gt" / "labels.txt", "".join(f"{n}\n" for n in classes))
    atomic_write_text(folder / "seqinfo.ini",
                      f"[Sequence]\nname={seq.name}\nimDir=img1\nframeRate={seq.fps:g}\nseqLength={seq.length}\n"
                      f"imWidth={seq.width}\nimHeight={seq.height}\nimExt={im_ext}\n")
    return atomic_write_text(folder / "gt" / "gt.txt", "".join(rows))
