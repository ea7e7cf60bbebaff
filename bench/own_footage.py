"""A real sequence run as a user's own video: the video file alone (no seqinfo.ini, no gt), sparse
noisy clicks, the one-config pipeline; its tracks scored afterwards against the hidden gt, beside
the same pipeline given dense exact clicks (the issue-33 comparison).

Usage::

    .venv/bin/python bench/own_footage.py --work runs/own [--data ../shared/data/TUD-Campus]
        [--every 10] [--click-noise-px 4] [--epochs 15] [--threads 1] [--seed 0]

- Clicks: gt box centres of the first half of the frames (the clicked part) with
  ``--click-noise-px`` of hand error on keyframes, the frames between filled by linear
  interpolation (``pstrack propagate``, as CVAT interpolates a point track between keyframes).
  ``--keyframes track`` (default) keys each CVAT track as a labelling team does: where the
  person appears, every ``--every``-th frame after that, and where they leave (each run of
  visible frames of an identity its own track); ``--keyframes grid`` keys frames 1, 1 +
  every, ... only, so a person seen between two of them is missed there.
- *own*: a folder holding only the sequence's video file, with those clicks, through
  ``pstrack run`` with ``points_dir`` (train on the clicked frames, their last 20 % choosing the
  checkpoint and thresholds against the run's own pseudo boxes; every frame tracked). No gt is
  readable there. Its tracks are scored on the second half against the hidden gt afterwards.
- *dense*: the same pipeline and frames with exact clicks on every frame of the first half.
Prints HOTA, DetA, AssA, MOTA, IDF1 of both and own - dense (the issue's target: >= -5 HOTA).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
sys.path.insert(0, str(Path(__file__).resolve().parent))        # label_cost's keying
KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")


def track_keyframes(frames: np.ndarray, ids: np.ndarray, every: int) -> np.ndarray:
    """Which rows a labelling team keys in CVAT (a bool mask over the rows): per identity,
    each run of consecutive frames (1-based) it is visible in is one track, keyed at its
    first frame, every ``every`` frames after it and at its last frame
    (``label_cost.track_segments`` / ``label_cost.keyed``, as the cost frontier keys boxes)."""
    from label_cost import keyed, track_segments

    class Rows:
        frame, id = np.asarray(frames), np.asarray(ids)

    keep = np.zeros(len(frames), bool)
    for seg in track_segments(Rows):
        keep[seg[keyed(Rows.frame[seg], every)]] = True
    return keep


def main(argv=None) -> int:
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.motio import read_mot
    from pstrack.data.sequence import open_sequence
    from pstrack.eval.metrics import score_sequence, summarise
    from pstrack.labels.points import points_path, synthesize_points, write_points
    from pstrack.labels.propagate import propagate_points
    from pstrack.pipeline import PipelineConfig, run_pipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(SHARED / "TUD-Campus"), help="a MOTChallenge sequence folder with gt and one video file")
    ap.add_argument("--work", required=True, help="output folder (resumable)")
    ap.add_argument("--every", type=int, default=10, help="keyframe spacing of the sparse clicks, frames")
    ap.add_argument("--click-noise-px", type=float, default=4.0, help="hand error of the sparse clicks, px per axis")
    ap.add_argument("--keyframes", choices=("track", "grid"), default="track",
                    help="track: each track keyed where it appears, every --every frames and where it "
                         "leaves; grid: frames 1, 1 + every, ... only")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    seq = open_sequence(args.data)
    videos = sorted(Path(args.data).glob("*.mp4")) + sorted(Path(args.data).glob("*.avi"))
    if not videos:
        sys.exit(f"{args.data}: no video file to stand in for a user's footage")
    work = Path(args.work)
    half = seq.length // 2
    gt = read_gt(seq)
    clicked = gt.select(gt.frame <= half)

    own_data = work / "videos"
    own_data.mkdir(parents=True, exist_ok=True)
    link = own_data / f"{seq.name}{videos[0].suffix}"
    if not link.exists():
        link.symlink_to(videos[0].resolve())
    rng = np.random.default_rng(args.seed)
    sparse = synthesize_points(clicked, seq.width, seq.height, args.click_noise_px, rng)
    if args.keyframes == "grid":
        sparse = sparse.select((sparse.frame - 1) % args.every == 0)
    else:
        sparse = sparse.select(track_keyframes(sparse.frame, sparse.id, args.every))
    n_clicks = len(sparse)
    filled = propagate_points(sparse, "linear", image_size=(seq.width, seq.height))
    write_points(points_path(work / "clicks_sparse", seq.name), filled)
    write_points(points_path(work / "clicks_dense", seq.name), synthesize_points(clicked, seq.width, seq.height))

    train = {"epochs": args.epochs, "threads": args.threads, "batch_size": 4, "seed": args.seed}
    runs = {
        "own (sparse noisy clicks, no gt)": PipelineConfig(
            work=str(work / "own"), data=str(own_data), points_dir=str(work / "clicks_sparse"),
            modes=["points"], train=train, render=False, progress=False, seed=args.seed),
        "dense exact clicks": PipelineConfig(
            work=str(work / "dense"), data=str(own_data), points_dir=str(work / "clicks_dense"),
            modes=["points"], train=train, render=False, progress=False, seed=args.seed),
    }
    scores = {}
    for name, cfg in runs.items():
        run_pipeline(cfg, log=print)
        tracks = read_mot(Path(cfg.work) / "tracks_points" / f"{seq.name}.txt")
        s = summarise(score_sequence(gt, tracks, frames=(half + 1, seq.length)))
        scores[name] = {k: round(100 * s[k], 1) for k in KEYS}
    own, dense = scores.values()
    print(f"\n{seq.name}: clicks on frames 1-{half} (sparse: {n_clicks} clicks, {args.keyframes} keyframes "
          f"every {args.every}th, {args.click_noise_px:g} px, filled linearly; dense: {len(clicked)}), "
          f"scored on {half + 1}-{seq.length} against the hidden gt; {args.epochs} epochs, seed {args.seed}")
    print("| run | " + " | ".join(KEYS) + " |")
    print("|---|" + "---|" * len(KEYS))
    for name, s in scores.items():
        print(f"| {name} | " + " | ".join(f"{s[k]:.1f}" for k in KEYS) + " |")
    print(f"own - dense HOTA: {own['HOTA'] - dense['HOTA']:+.1f} (target >= -5)")
    (work / "figures.json").write_text(json.dumps(scores, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
