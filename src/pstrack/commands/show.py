"""``pstrack show <target>``: pictures of labels. Target ``pseudo``: frames with the
points, the pseudo boxes (green) and optionally a second set to compare, e.g. naive
boxes (red), as the paper's Fig. 4; written as PNG files or one mp4 per sequence.

Python: :func:`pstrack.pseudo.show.show_pseudo` ``(data, pseudo, out, compare=None,
points=None, fmt="png", step=1, max_frames=200) -> list[Path]``.
"""

from __future__ import annotations

import argparse

from pstrack.errors import PstrackError
from pstrack.folder_kind import writing_folder
from pstrack.pseudo.show import show_pseudo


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
        inputs = {"data": args.data, "pseudo": args.pseudo, "compare": args.compare, "points": args.points}
        with writing_folder(args.out, "pictures", inputs=inputs):
            written = show_pseudo(args.data, args.pseudo, args.out, args.compare, args.points,
                                  args.fmt, args.step, args.max_frames, args.sequence)
        print(f"wrote {len(written)} file(s) under {args.out}")
        return 0
    raise PstrackError(f"unknown show target '{args.target}'")

