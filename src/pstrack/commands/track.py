"""``pstrack track``: run a trained model plus BYTE association over sequences.

Python: :func:`pstrack.track.tracker.track_dataset`.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="training run folder (holds model.pt, config.yaml)")
    p.add_argument("--data", required=True, help="dataset root, sequence folder, video file or image folder")
    p.add_argument("--out", required=True, help="folder for <sequence>.txt tracks (and .mp4 with --render)")
    p.add_argument("--render", action="store_true", help="also write an mp4 of boxes, ids and trails")
    p.add_argument("--frames", default=None, help="only frames A-B (1-based, inclusive)")
    p.add_argument("--split", default=None, help="dataset split (e.g. val)")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--embeddings", action="store_true",
                   help="fuse the detector's identity embeddings into association (re-find lost tracks)")


def run(args: argparse.Namespace) -> int:
    from pstrack.data.clips import parse_frame_range
    from pstrack.track.tracker import track_dataset

    frames = parse_frame_range(args.frames)
    results = track_dataset(args.model, args.data, args.out, args.device, args.split, frames,
                            args.render, use_embeddings=args.embeddings)
    for name, r in results.items():
        print(f"{name}: {r.frames} frames, {len(set(r.ids.tolist()))} tracks -> {args.out}/{name}.txt | "
              f"detector {r.detector_fps:.1f} fps, association {r.association_fps:.0f} fps, "
              f"end-to-end {r.fps:.1f} fps")
    return 0
