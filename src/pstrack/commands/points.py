"""``pstrack points``: synthesise point labels from gt boxes (the paper's appendix B).

Python: :func:`make_points`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.labels.points import (
    annotation_cost,
    points_path,
    synthesize_points,
    write_point_files,
)
from pstrack.folder_kind import writing_folder
from pstrack.locks import refuse_input_as_output
from pstrack.commands import add_renamed


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset root or one sequence folder")
    p.add_argument("--out", required=True, help="folder to write <sequence>.txt point files to")
    add_renamed(p, "--click-noise-px", "--noise-sigma", dest="noise_sigma", type=float, default=0.0,
                help="std of Gaussian noise added to each click per axis, pixels (default 0: exact centres)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    p.add_argument("--split", default=None, help="dataset split to use (e.g. train)")
    p.add_argument("--every", type=int, default=1,
                   help="keep only the points of keyframes 1, 1+K, ... (default 1: every frame)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace points files already in --out that hold other points (without it, such a "
                        "file is refused, never replaced)")


def make_points(data: str | Path, out: str | Path, noise_sigma: float = 0.0, seed: int = 0,
                split: str | None = None, every: int = 1, overwrite: bool = False) -> dict:
    """Write ``<out>/<seq>.txt`` point files (pixels) for every sequence of ``data``.

    Each gt row with conf != 0 gives its box centre plus ``N(0, noise_sigma^2)`` pixels
    per axis, clipped into the image; with ``every = K > 1`` only frames 1, 1+K, ... keep
    their points. A file in ``out`` holding other points is an error unless ``overwrite``
    (:func:`~pstrack.labels.points.write_point_files`). Returns per-sequence counts and the
    annotation-cost estimate.
    """
    if every < 1:
        raise ValueError("every must be >= 1")
    rng = np.random.default_rng(seed)
    out = Path(out)
    per_seq, tables = {}, {}
    n_points = n_boxes = 0
    for seq in find_sequences(data, split=split):
        gt = read_gt(seq, evaluated_only=True)
        pts = synthesize_points(gt, seq.width, seq.height, noise_sigma, rng)
        if every > 1:
            pts = pts.select((pts.frame - 1) % every == 0)
        tables[seq.name] = pts
        per_seq[seq.name] = len(pts)
        n_points += len(pts)
        n_boxes += len(gt)
    write_point_files(out, tables, overwrite)
    cost = annotation_cost(n_points, n_boxes)
    return {"sequences": per_seq, "cost": cost}


def run(args: argparse.Namespace) -> int:
    refuse_input_as_output(args.out, {"data": args.data})
    with writing_folder(args.out, "points"):
        result = make_points(args.data, args.out, args.noise_sigma, args.seed, args.split, args.every,
                             args.overwrite)
    for name, n in result["sequences"].items():
        print(f"{name}: {n} points -> {points_path(args.out, name)}")
    c = result["cost"]
    print(f"annotation cost: {c['points']} points x 0.7-0.9 s = {c['point_hours_low']:.2f}-"
          f"{c['point_hours_high']:.2f} h, versus {c['boxes']} boxes x 7-10 s = "
          f"{c['box_hours_low']:.2f}-{c['box_hours_high']:.2f} h")
    return 0
