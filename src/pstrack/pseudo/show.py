"""Pictures of pseudo labels: frames with the points, the pseudo boxes (green) and optionally a
second set to compare, e.g. naive boxes (red), as the paper's Fig. 4; PNG files or one mp4
per sequence (``pstrack show pseudo``)."""

from __future__ import annotations

from pathlib import Path

from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError
from pstrack.labels.points import load_sequence_points
from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
from pstrack.viz import GREEN, RED, FrameWriter, draw_boxes, draw_points


def show_pseudo(data, pseudo, out, compare=None, points=None, fmt: str = "png", step: int = 1,
                max_frames: int = 200, sequences=None) -> list[Path]:
    """Draw pseudo boxes on frames. Boxes are read as xywh pixels and drawn as xyxy;
    points are yellow dots (drawn only when a ``points`` folder is given). Per sequence: ``<out>/<seq>/<frame:06d>.png`` or
    ``<out>/<seq>.mp4``. Returns the files written."""
    if step < 1 or max_frames < 1:
        raise PstrackError("--step and --max-frames must be at least 1")
    out = Path(out)
    written: list[Path] = []
    for seq in find_sequences(data):
        if sequences and seq.name not in sequences:
            continue
        path = pseudo_path(pseudo, seq.name)
        if not path.is_file():
            continue
        green = _checked(path, seq)
        red = _checked(pseudo_path(compare, seq.name), seq) if compare else None
        pts = load_sequence_points(points, seq) if points else None
        frames = sorted(set(green.frame.tolist()))[::step][:max_frames]
        target = out / seq.name if fmt == "png" else out / f"{seq.name}.mp4"
        with FrameWriter(target, fmt, fps=seq.fps) as writer:
            for k in frames:
                img = seq.frame(k)
                if red is not None:
                    r = red.select(red.frame == k)
                    img = draw_boxes(img, r.xyxy, RED, thickness=2)
                g = green.select(green.frame == k)
                img = draw_boxes(img, g.xyxy, GREEN, ids=g.id, thickness=2)
                if pts is not None:
                    img = draw_points(img, pts.in_frame(k).xy)
                writer.write(k, img)
        written.extend(sorted(target.glob("*.png")) if fmt == "png" else [target])
    if not written:
        raise PstrackError("no sequence has a pseudo-box file here", pseudo)
    return written


def _checked(path: Path, seq):
    """A pseudo-box file read and checked against ``seq``'s frames (a box wholly off the
    frame, or on a frame without image, is refused naming its line)."""
    table = read_pseudo(path)
    seq.check_labelled_boxes(table.frame, table.xywh, table.line, path, "pseudo-box")
    return table
