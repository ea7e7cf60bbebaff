"""``pstrack show <target>``: pictures of labels. Target ``pseudo``: frames with the
points, the pseudo boxes (green) and optionally a second set to compare, e.g. naive
boxes (red), as the paper's Fig. 4; written as PNG files or one mp4 per sequence.

Python: :func:`show_pseudo` ``(data, pseudo, out, compare=None, points=None, fmt="png",
step=1, max_frames=200) -> list[Path]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pstrack.errors import PstrackError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="target", metavar="TARGET")
    sub.required = True
    q = sub.add_parser("pseudo", help="pseudo boxes (green) vs a second set (red) with the points",
                       description="frames with points, --compare boxes in red and --pseudo boxes in green")
    q.add_argument("--data", required=True, help="dataset root")
    q.add_argument("--pseudo", required=True, help="pseudo-box folder drawn in green (e.g. TFP)")
    q.add_argument("--compare", help="second pseudo-box folder drawn in red (e.g. naive)")
    q.add_argument("--points", help="points folder (default: the points of --pseudo's boxes' rows)")
    q.add_argument("--out", required=True, help="output folder")
    q.add_argument("--format", dest="fmt", choices=("png", "mp4"), default="png")
    q.add_argument("--step", type=int, default=1, help="every N-th frame")
    q.add_argument("--max-frames", type=int, default=200, help="at most this many frames per sequence")
    q.add_argument("--sequence", action="append", help="only these sequences (repeatable)")


def run(args: argparse.Namespace) -> int:
    if args.target == "pseudo":
        written = show_pseudo(args.data, args.pseudo, args.out, args.compare, args.points,
                              args.fmt, args.step, args.max_frames, args.sequence)
        print(f"wrote {len(written)} file(s) under {args.out}")
        return 0
    raise PstrackError(f"unknown show target '{args.target}'")


def show_pseudo(data, pseudo, out, compare=None, points=None, fmt: str = "png", step: int = 1,
                max_frames: int = 200, sequences=None) -> list[Path]:
    """Draw pseudo boxes on frames. Boxes are read as xywh pixels and drawn as xyxy;
    points are yellow dots (drawn only when a ``points`` folder is given). Per sequence: ``<out>/<seq>/<frame:06d>.png`` or
    ``<out>/<seq>.mp4``. Returns the files written."""
    from pstrack.data.points import load_sequence_points
    from pstrack.data.sequence import find_sequences
    from pstrack.pseudo.io import pseudo_path, read_pseudo
    from pstrack.viz import GREEN, RED, FrameWriter, draw_boxes, draw_points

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
        green = read_pseudo(path)
        red = read_pseudo(pseudo_path(compare, seq.name)) if compare else None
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
